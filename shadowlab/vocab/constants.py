"""The project's vocabulary: every name and limit that more than one module uses, defined once.

Light types and their kernel codes, PCF kernel codes, technique groups, size limits and
the cube-face order. Nothing here imports from shadowlab.
"""
from __future__ import annotations

__version__ = "0.1.0"

# Light types, in the order of their kernel codes (Numba kernels take the integer code).
LIGHT_TYPES = ("spot", "directional", "point")
SPOT, DIRECTIONAL, POINT = 0, 1, 2
LIGHT_TYPE_CODES = {"spot": SPOT, "directional": DIRECTIONAL, "point": POINT}
# Shadow-map faces of each light type: a point light renders a cube map.
LIGHT_FACES = {"spot": 1, "directional": 1, "point": 6}

# GL cube-map face order of point-light shadow maps.
CUBE_FACE_NAMES = ("+X", "-X", "+Y", "-Y", "+Z", "-Z")

# Technique groups. Hard techniques are judged against the one-ray (hard) reference, soft
# ones against the area-light reference; biased ones take the depth-bias parameters.
HARD_TECHNIQUES = ("hard", "bias", "second_depth")
SOFT_TECHNIQUES = ("pcf", "pcss", "vsm", "esm")
BIASED_TECHNIQUES = ("hard", "bias", "pcf")

# Kernel codes of the depth-comparison kernel (hard, bias and every PCF kernel shape).
KERNEL_CODES = {"single": 0, "box": 1, "poisson": 2, "vogel": 3, "bilinear": 4}

# Largest image or shadow-map side in pixels, everywhere (scene files, CLI overrides and
# rasterize()); well inside the rasterizer's fixed-point range.
MAX_SIDE = 16384
# Icosphere subdivisions beyond this give > 20 M triangles.
MAX_SUBDIVISIONS = 8
# Upper bounds of integer technique parameters: beyond them a render would take hours or an
# integer would not fit the kernels' int64/uint32 arithmetic.
MAX_TAPS = 4096
MAX_KERNEL_SIDE = 255
MAX_SEED = 2**31 - 1
# Refuse a render whose buffers would need more than this fraction of the available memory.
MEMORY_FRACTION = 0.8
