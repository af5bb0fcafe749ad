"""``python -m shadowlab.cli``: the same as the ``shadowlab`` command."""
import sys

from . import main

sys.exit(main())
