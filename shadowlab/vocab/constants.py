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
SOFT_TECHNIQUES = ("pcf", "pcss", "vsm", "esm", "evsm2", "evsm4", "msm")
# Filterable techniques: a warped depth map prefiltered once, then fetched bilinearly (the
# moment family of docs/moments.md).
FILTERABLE_TECHNIQUES = ("vsm", "esm", "evsm2", "evsm4", "msm")
BIASED_TECHNIQUES = ("hard", "bias", "pcf")

# Depth formats of a shadow map (``light.depth_format``): how a GPU depth buffer stores window
# depth. unorm<n> rounds d to k / (2^n - 1); float32_reversed stores 1 - d computed in reversed
# form (near -> 1, far -> 0, compared with GL_GREATER; empty texels 0).
DEPTH_FORMATS = ("float32", "unorm24", "unorm16", "float32_reversed")
UNORM_BITS = {"unorm24": 24, "unorm16": 16}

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
# Triangle ids are int32: no scene may have more triangles than this (memory usually binds first).
MAX_TRIANGLES = 2**31 - 1

# Scene documents. World coordinates and lengths (positions, distances, sizes, vertices after
# their transform) are at most this in magnitude: squares and cross products stay finite in
# float64, positions representable in the float32 G-buffer, and far below it nothing degenerates.
MAX_COORDINATE = 1e12
# Smallest field of view, degrees: below it the projection's scale (1 / tan) overflows the
# interpolation's products.
MIN_FOV_DEG = 0.01
# Smallest half width of a directional light's box (world units), for the same reason.
MIN_HALF_EXTENT = 1e-6
# Largest far / near of a perspective camera or light: window depth is stored in float32
# (24-bit mantissa), which separates depths only up to about 1.7e7 near; beyond, a surface's
# depth rounds to 1.0, the empty depth, and it vanishes from the buffer.
MAX_DEPTH_RATIO = 1e6
# Largest transform scale factor and |matrix entry|; largest |rotation| in degrees.
MAX_SCALE = 1e9
MAX_ANGLE_DEG = 1e6
# A scene file is small (meshes are separate files): refuse reading a larger one.
MAX_SCENE_FILE_BYTES = 64 * 2**20
# Deepest nesting of lists and tables a scene document may have (a transform matrix is 5 deep).
MAX_DOCUMENT_DEPTH = 32

# Upper bound of every technique parameter in texels (disk radius, normal offset, PCSS regions):
# a filter wider than this is no longer a neighbourhood of the receiver's texel.
MAX_TEXELS = 1024.0
# Upper bound of world-unit technique parameters (light size, linear-depth biases).
MAX_WORLD = MAX_COORDINATE
# Seeds of the ray-traced reference's jitter hash are unsigned 64-bit integers.
MAX_REFERENCE_SEED = 2**64 - 1
# Light samples per pixel of the ray-traced reference: 2**16 keeps a pixel's rays (2 MiB of
# ray buffers) far inside the memory bound and its visible fraction count / n exact in float32.
MAX_REFERENCE_SAMPLES = 2**16

# Cascaded shadow maps of a directional light (docs/cascades.md): split schemes, fits of each
# cascade's box to its slice of the view frustum, how a pixel picks its cascade, and the count.
CASCADE_SPLITS = ("uniform", "log", "pssm")
CASCADE_FITS = ("sphere", "box")
CASCADE_SELECTS = ("depth", "projection")
MAX_CASCADES = 8
# Engine filters (technique files, shadowlab.core.engine_filter): the modes of an engine's
# shadow lookup, in the order of their kernel codes. compare: "nearest" compares the nearest
# texel's depth; "linear" interpolates the 2 x 2 depths, then compares; "bilinear" weights
# the 2 x 2 comparisons (hardware PCF). address: what a tap off a spot/directional map reads.
ENGINE_COMPARE_MODES = ("nearest", "linear", "bilinear")
ENGINE_ADDRESS_MODES = ("clamp", "border_lit", "border_shadow", "repeat")
ENGINE_SLOPE_FORMS = ("one_minus_ndotl", "tan")
ENGINE_BIAS_COMBINES = ("sum", "max")
ENGINE_TAP_LAYOUTS = ("grid", "list", "vogel")
# Per-pixel rotation of an engine filter's taps: none, or by Jimenez's interleaved gradient
# noise of the fragment's window position (Godot 4's quick_hash(gl_FragCoord.xy)), or by
# Babylon's getRand of the receiver's light clip-space x, y (its PCSS).
ENGINE_ROTATIONS = ("none", "interleaved_gradient_noise", "babylon_get_rand")
# An engine PCSS ([pcss]): how the blocker search reads depths, and the light size's unit
# (texels, or a fraction of the map side).
ENGINE_SEARCH_FILTERS = ("nearest", "linear")
ENGINE_LIGHT_SIZE_UNITS = ("texels", "map")
# Units of an engine filter's normal offset, and its scaling by the angle to the light.
ENGINE_OFFSET_UNITS = ("world", "texels")
ENGINE_OFFSET_SCALES = ("none", "sin_theta")
# Which faces (winding as seen from the light; counter-clockwise = front, as glTF) the light
# pass of an engine draws into its shadow map.
CASTER_FACES = ("both", "front", "back")
# Largest grid side and tap count of an engine filter's lookup.
MAX_ENGINE_GRID = 33
