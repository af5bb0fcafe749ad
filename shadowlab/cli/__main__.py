"""``python -m shadowlab.cli``: the same as the ``shadowlab`` command."""
from . import run

run()
