"""``python -m shadowlab.peers.bench``: the benchmark harness (also ``python -m benchmarks``)."""
import sys

from . import main

sys.exit(main())
