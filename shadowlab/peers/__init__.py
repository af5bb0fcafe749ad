"""Independent peer renderers used by tests and benchmarks to cross-check shadowlab.

``llvmpipe`` (Mesa's rasterizer through moderngl) and ``llvmpipe_shadows`` (a GLSL port of
the techniques) are the peers; ``gl`` holds their shared GL plumbing; ``bench`` is the
benchmark harness (``python -m benchmarks``). moderngl is imported only where a GL context
is created, so importing this package needs no GL extra.

A front end: may import from every layer (vocab, core, measure).
"""
