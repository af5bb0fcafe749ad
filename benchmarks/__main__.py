"""``python -m benchmarks [--out DIR] [--quick] ...``: the shadowlab vs llvmpipe benchmark."""
import sys

from shadowlab.peers.bench import main

sys.exit(main())
