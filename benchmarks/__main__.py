"""``python -m benchmarks [--out DIR] [--quick] ...``: the shadowlab vs llvmpipe benchmark."""
import sys

from shadowlab.bench import main

sys.exit(main())
