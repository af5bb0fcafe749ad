"""Layer 2, measurement: the ray-traced reference, metrics and masks, reports and plots, the oracle.

May import: ``shadowlab.vocab``, ``shadowlab.core`` and ``shadowlab.measure``; never front ends
(``shadowlab.pipeline``, ``shadowlab.cli``, ``shadowlab.peers``, the package's ``__init__``).
"""
