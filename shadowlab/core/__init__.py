"""Layer 1, the core: scene, rasterizer, the two passes' buffers, light-space lookups,
techniques, shading, and the atomic file writers.

May import: ``shadowlab.vocab`` and ``shadowlab.core``; never measurement or front ends.
"""
