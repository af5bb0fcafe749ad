"""Shading: Lambert times visibility plus a small ambient term, and image encoding.

``shade`` returns linear RGB; ``to_srgb8`` gamma-encodes it for PNG files; ``depth_to_gray8``
draws a depth buffer. Each is a Numba kernel over rows or chunks run on threads
(core.parallel.run_items) beside the wrapper that checks its inputs, with the same float64
operations in the same order as the NumPy formulas they replaced (tests/naive.py holds
those, and the tests compare them bit for bit): 7-14x faster at 1280 x 720.
"""
from __future__ import annotations

import functools
import numbers

import numpy as np
from numba import njit

from ..vocab.constants import LIGHT_TYPES
from ..vocab.errors import ParameterError, show
from .buffers import SHADE_BAND_ROWS, GBuffer
from .parallel import run_items
from .scene import Scene

# Fraction of the albedo seen in full shadow, so shadowed shapes stay readable.
AMBIENT = 0.15
BACKGROUND_RGB = (0.05, 0.05, 0.07)


def light_directions(light, position: np.ndarray) -> np.ndarray:
    """(H, W, 3) unit vectors from each world position towards the light."""
    if light.type == "directional":
        _, _, forward = light.basis()
        return np.broadcast_to(-forward, position.shape).astype(np.float64)
    to_light = np.asarray(light.position, dtype=np.float64) - position.astype(np.float64)
    length = np.linalg.norm(to_light, axis=-1, keepdims=True)
    return to_light / np.where(length > 0, length, 1.0)


def _check_shade(scene, gb, vis, ambient):
    light = getattr(scene, "light", None)
    if not isinstance(getattr(light, "type", None), str) or light.type not in LIGHT_TYPES:
        raise ParameterError(f"shade needs a scene whose light type is one of {', '.join(LIGHT_TYPES)}, got "
                             f"{show(getattr(light, 'type', None))}")
    if not isinstance(getattr(light, "intensity", None), numbers.Real) or not np.isfinite(light.intensity):
        raise ParameterError(f"the light's intensity must be a finite number, got {show(light.intensity)}")
    if not isinstance(gb, GBuffer):
        raise ParameterError(f"expected a GBuffer, got {type(gb).__name__}")
    if isinstance(scene, Scene) and gb.scene_digest is not None and gb.scene_digest != scene.digest:
        raise ParameterError("the G-buffer was rendered from another scene than the one given to shade")
    mask = gb.mask
    if not isinstance(mask, np.ndarray) or mask.ndim != 2 or mask.dtype != np.bool_:
        raise ParameterError(f"GBuffer.mask must be an (H, W) bool array, got {show(getattr(mask, 'shape', mask))}")
    for name in ("position", "normal", "albedo"):
        a = getattr(gb, name)
        if not isinstance(a, np.ndarray) or a.shape != mask.shape + (3,) or a.dtype.kind != "f":
            raise ParameterError(f"GBuffer.{name} must be an {mask.shape + (3,)} float array, got "
                                 f"{getattr(a, 'dtype', type(a).__name__)} {np.shape(a)}")
    if not isinstance(vis, np.ndarray) and not isinstance(vis, (list, tuple)):
        raise ParameterError(f"visibility must be an (H, W) array, got {type(vis).__name__}")
    vis = np.asarray(vis)
    if vis.shape != mask.shape:
        raise ParameterError(f"visibility has shape {vis.shape}, the G-buffer {mask.shape}")
    if vis.dtype.kind not in "fiub":
        raise ParameterError(f"visibility must be numbers, got dtype {vis.dtype}")
    if isinstance(ambient, (bool, np.bool_)) or not isinstance(ambient, numbers.Real) or not 0.0 <= ambient <= 1.0:
        raise ParameterError(f"ambient must be in [0, 1], got {show(ambient)}")
    return vis


def shade(scene, gb, vis: np.ndarray, ambient: float = AMBIENT) -> np.ndarray:
    """Lambert shading of the G-buffer under the scene's light, times ``vis``.

    Returns (H, W, 3) float32 linear RGB: albedo * (ambient + intensity * max(n.l, 0) * vis),
    and BACKGROUND_RGB where nothing was drawn. Computed in float64 and rounded once to
    float32 (:func:`_shade_kernel`), with :func:`light_directions`' unit vectors.
    """
    vis = _check_shade(scene, gb, vis, ambient)
    light = scene.light
    if light.type == "directional":
        _, _, forward = light.basis()
        towards = -np.asarray(forward, dtype=np.float64)
    else:
        towards = np.asarray(light.position, dtype=np.float64)
    constants = np.array([float(ambient), float(light.intensity), float(light.type == "directional"), *towards,
                          *BACKGROUND_RGB])
    surface = [np.asarray(getattr(gb, name)) for name in ("position", "normal", "albedo")]
    if any(a.dtype != np.float32 for a in surface):  # the maths is float64 either way: exact
        surface = [a.astype(np.float64) for a in surface]
    height = gb.mask.shape[0]
    out = np.empty(gb.mask.shape + (3,), dtype=np.float32)
    bad = np.zeros((height, 2), dtype=np.uint8)
    run_items(_shade_kernel, height, (*surface, gb.mask), np.asarray(vis, dtype=np.float64), constants, out, bad)
    if bad.any():
        # The first band of SHADE_BAND_ROWS rows with a problem is named (as the checks in bands did).
        r0 = int(np.flatnonzero(bad.any(axis=1))[0]) // SHADE_BAND_ROWS * SHADE_BAND_ROWS
        rows = f"{r0}..{min(r0 + SHADE_BAND_ROWS, height) - 1}"
        if bad[r0:r0 + SHADE_BAND_ROWS, 0].any():
            raise ParameterError(f"visibility must be in [0, 1] (1 = lit); rows {rows} are not")
        raise ParameterError(f"the G-buffer's position, normal or albedo is not finite on a covered pixel of rows "
                             f"{rows}")
    return out


@njit(cache=True, nogil=True, _nrt=False, error_model="numpy")
def _shade_kernel(surface, vis, constants, out, bad, row_lo, row_hi):
    """Rows [row_lo, row_hi) of :func:`shade`.

    ``surface``: (position, normal, albedo, mask), (H, W, 3) float32 or float64 world-space
    arrays and the (H, W) bool mask; ``vis`` (H, W) float64; ``constants`` float64: ambient,
    intensity, 1.0 for a directional light, then the light's position (for a directional
    light the unit vector towards it), then BACKGROUND_RGB. ``out`` (H, W, 3) float32. A row
    of ``bad`` (H, 2) uint8 gets a 1 in column 0 for a visibility outside [0, 1] (NaN too),
    in column 1 for a covered pixel whose colour is not finite. The float64 operations and
    their order are NumPy's in :func:`light_directions` and the formula (a sum of three
    terms is ((a + b) + c), as np.sum's and np.linalg.norm's along the last axis).
    """
    position, normal, albedo, mask = surface
    ambient, intensity, directional = constants[0], constants[1], constants[2] != 0.0
    for row in range(row_lo, row_hi):
        for col in range(out.shape[1]):
            v = vis[row, col]
            if not (v >= 0.0 and v <= 1.0):
                bad[row, 0] = 1
            if not mask[row, col]:
                for c in range(3):
                    out[row, col, c] = np.float32(constants[6 + c])
                continue
            if directional:
                lx, ly, lz = constants[3], constants[4], constants[5]
            else:
                lx = constants[3] - np.float64(position[row, col, 0])
                ly = constants[4] - np.float64(position[row, col, 1])
                lz = constants[5] - np.float64(position[row, col, 2])
                length = np.sqrt(lx * lx + ly * ly + lz * lz)
                if not length > 0.0:
                    length = 1.0
                lx, ly, lz = lx / length, ly / length, lz / length
            n_dot_l = (np.float64(normal[row, col, 0]) * lx + np.float64(normal[row, col, 1]) * ly
                       + np.float64(normal[row, col, 2]) * lz)
            if n_dot_l < 0.0:  # np.clip(x, 0, None): NaN stays NaN
                n_dot_l = 0.0
            radiance = ambient + intensity * n_dot_l * v
            for c in range(3):
                colour = np.float64(albedo[row, col, c]) * radiance
                if not np.isfinite(colour):
                    bad[row, 1] = 1
                out[row, col, c] = np.float32(colour)


#: Elements per work item of the encoding kernels (run_items's items are chunks of the
#: flattened array).
ENCODE_CHUNK = 65536


def _flat(values) -> np.ndarray:
    """``values`` as a contiguous 1-D float32 or float64 array (other dtypes to float64: exact
    for every dtype the encoders accept)."""
    a = np.asarray(values)
    if a.dtype not in (np.float32, np.float64):
        a = a.astype(np.float64)
    return np.ascontiguousarray(a).reshape(-1)


def _chunks(n: int) -> int:
    return -(-n // ENCODE_CHUNK)


def to_srgb8(linear: np.ndarray) -> np.ndarray:
    """Encode linear values in [0, 1] (any shape) with the sRGB transfer curve to uint8.

    The result is, element by element, exactly :func:`srgb8_formula` (clip to [0, 1] in
    float64, the sRGB curve, round to the nearest of 0..255), found without evaluating the
    curve: the code is the number of the curve's 255 steps at or below the value
    (:func:`srgb8_steps`), looked up in a table of SRGB_CELLS equal cells with at most one
    step each (:func:`_srgb8_kernel`). NaN gives what the formula gives.
    """
    linear = np.asarray(linear)
    if linear.dtype.kind not in "fiub":
        raise ParameterError(f"to_srgb8 needs numbers, got dtype {linear.dtype}")
    return _encode_srgb8(linear, np.zeros(0, dtype=np.bool_), np.zeros(7)).reshape(linear.shape)


def channel_srgb8(values: np.ndarray, mask: np.ndarray, lo=None, span=None) -> np.ndarray:
    """The sRGB picture (H, W, 3) uint8 of an (H, W, 3) G-buffer channel, 0 where ``mask``
    is False. Without ``lo``: unit vectors, ``values * 0.5 + 0.5`` in the values' dtype;
    with ``lo`` and ``span`` ((3,) float64): ``(values - lo) / span`` in float64 (points in
    a box). Then :func:`to_srgb8`: the same codes as ``to_srgb8(np.where(mask[..., None],
    remapped, 0.0))``, without its (H, W, 3) temporaries."""
    values, mask = np.asarray(values), np.asarray(mask)
    if values.dtype.kind != "f" or values.ndim != 3 or values.shape[2] != 3 or mask.shape != values.shape[:2]:
        raise ParameterError(f"channel_srgb8 needs (H, W, 3) floats and an (H, W) mask, got {values.dtype} "
                             f"{values.shape} and {mask.shape}")
    remap = np.zeros(7)
    if lo is None:
        remap[0] = UNIT_VECTOR
    else:
        remap[0], remap[1:4], remap[4:7] = IN_BOX, np.asarray(lo, dtype=np.float64), np.asarray(span, dtype=np.float64)
    return _encode_srgb8(values, np.ascontiguousarray(mask, dtype=np.bool_).reshape(-1), remap).reshape(values.shape)


#: How :func:`_srgb8_kernel` maps a value before the curve: as is, a unit vector's
#: component (v * 0.5 + 0.5), a point's coordinate in a box ((v - lo) / span).
AS_IS, UNIT_VECTOR, IN_BOX = 0.0, 1.0, 2.0


def _encode_srgb8(values, mask, remap) -> np.ndarray:
    flat = _flat(values)
    out = np.empty(flat.shape, dtype=np.uint8)
    base, step = _srgb8_table()
    run_items(_srgb8_kernel, _chunks(len(flat)), flat, mask, remap, base, step, _srgb8_nan_code(), out)
    return out


@njit(cache=True, nogil=True, _nrt=False, error_model="numpy")
def _srgb8_kernel(linear, mask, remap, base, step, nan_code, out, chunk_lo, chunk_hi):
    """Elements of chunks [chunk_lo, chunk_hi) (ENCODE_CHUNK each) of :func:`to_srgb8` /
    :func:`channel_srgb8`: ``base``/``step`` the table (:func:`_srgb8_table`), ``nan_code``
    the formula's code of NaN; ``remap`` = (mode, lo[3], span[3]) and ``mask`` (one per
    pixel of 3 components) for channel_srgb8, else mode AS_IS and an empty mask."""
    mode = remap[0]
    for i in range(chunk_lo * ENCODE_CHUNK, min(chunk_hi * ENCODE_CHUNK, len(linear))):
        if mode == AS_IS:
            x = np.float64(linear[i])
        elif not mask[i // 3]:
            x = 0.0
        elif mode == UNIT_VECTOR:
            x = np.float64(linear[i] * np.float32(0.5) + np.float32(0.5))  # float32 maths for float32 values
        else:
            c = i % 3
            x = (np.float64(linear[i]) - remap[1 + c]) / remap[4 + c]
        if np.isnan(x):
            out[i] = nan_code
            continue
        x = min(max(x, 0.0), 1.0)
        cell = np.int64(x * SRGB_CELLS)  # exact: a power of two times a value in [0, 1]
        out[i] = base[cell] + np.uint8(x >= step[cell])


def srgb8_formula(linear) -> np.ndarray:
    """The sRGB encoding by its formula (IEC 61966-2-1), float64, to uint8: the definition
    :func:`to_srgb8` reproduces."""
    x = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)
    return np.round(srgb * 255.0).astype(np.uint8)


#: Cells of the sRGB lookup table over [0, 1] (a power of two, so a value's cell
#: floor(x * SRGB_CELLS) is exact); narrower than the closest two steps of the curve
#: (1 / (255 * 12.92), at the dark end), so a cell holds at most one step.
SRGB_CELLS = 4096


@functools.lru_cache(maxsize=1)
def srgb8_steps() -> np.ndarray:
    """(255,) float64: step k-1 is the smallest float64 x in [0, 1] whose
    :func:`srgb8_formula` code is >= k (a bisection over the bit patterns of the positive
    doubles, which are ordered like the doubles; the formula is monotone)."""
    lo = np.zeros(255, dtype=np.int64)  # code(lo) < k
    hi = np.full(255, np.float64(1.0).view(np.int64))  # code(hi) >= k
    k = np.arange(1, 256)
    while np.any(hi - lo > 1):
        mid = lo + (hi - lo) // 2
        above = srgb8_formula(mid.view(np.float64)) >= k
        hi = np.where(above, mid, hi)
        lo = np.where(above, lo, mid)
    return hi.view(np.float64)


@functools.lru_cache(maxsize=1)
def _srgb8_table():
    """Per cell (SRGB_CELLS + 1, the last for x = 1): the code at the cell's start and the
    step inside it (+inf if none)."""
    steps = srgb8_steps()
    cells = np.floor(steps * SRGB_CELLS).astype(np.int64)
    if np.any(np.diff(cells) == 0):
        raise AssertionError("two sRGB steps share a lookup cell: SRGB_CELLS is too small")
    base = np.searchsorted(cells, np.arange(SRGB_CELLS + 1), side="left").astype(np.uint8)
    step = np.full(SRGB_CELLS + 1, np.inf)
    step[cells] = steps
    return base, step


@functools.lru_cache(maxsize=1)
def _srgb8_nan_code() -> np.uint8:
    """:func:`srgb8_formula`'s code of NaN (what NumPy's cast of NaN to uint8 gives here)."""
    with np.errstate(invalid="ignore"):
        return srgb8_formula(np.full(1, np.nan))[0]


def depth_to_gray8(depth: np.ndarray, empty=1.0) -> np.ndarray:
    """A viewable picture of a depth buffer: drawn depths stretched to [0, 220], empty = white.

    A depth is drawn when it is finite and not ``empty``. In float64, gray =
    round(220 (d - lo) / span), rounded half to even, over the drawn depths' range [lo, hi]
    (span = hi - lo, or 1 when lo == hi); 255 where not drawn (:func:`_gray8_kernel`).
    """
    d = np.asarray(depth)
    flat = _flat(d)
    n_chunks = _chunks(len(flat))
    empty = np.float64(empty)
    ranges = np.empty((max(n_chunks, 1), 2))
    run_items(_drawn_range_kernel, n_chunks, flat, empty, ranges)
    lo, hi = (float(ranges[:n_chunks, 0].min()), float(ranges[:n_chunks, 1].max())) if n_chunks else (np.inf, -np.inf)
    if lo > hi:  # nothing drawn
        return np.full(d.shape, 255, dtype=np.uint8)
    out = np.empty(flat.shape, dtype=np.uint8)
    run_items(_gray8_kernel, n_chunks, flat, empty, np.array([lo, hi - lo if hi > lo else 1.0]), out)
    return out.reshape(d.shape)


@njit(cache=True, nogil=True, _nrt=False, error_model="numpy")
def _drawn_range_kernel(depth, empty, ranges, chunk_lo, chunk_hi):
    """Per chunk c in [chunk_lo, chunk_hi) of :func:`depth_to_gray8`: ``ranges[c]`` = the
    float64 (min, max) of its drawn depths, (inf, -inf) if none."""
    for c in range(chunk_lo, chunk_hi):
        lo, hi = np.inf, -np.inf
        for i in range(c * ENCODE_CHUNK, min((c + 1) * ENCODE_CHUNK, len(depth))):
            x = np.float64(depth[i])
            if np.isfinite(x) and x != empty:
                lo = min(lo, x)
                hi = max(hi, x)
        ranges[c, 0], ranges[c, 1] = lo, hi


@njit(cache=True, nogil=True, _nrt=False, error_model="numpy")
def _gray8_kernel(depth, empty, stretch, out, chunk_lo, chunk_hi):
    """Codes of chunks [chunk_lo, chunk_hi) of :func:`depth_to_gray8`; ``stretch`` = (lo, span)."""
    lo, span = stretch[0], stretch[1]
    for i in range(chunk_lo * ENCODE_CHUNK, min(chunk_hi * ENCODE_CHUNK, len(depth))):
        x = np.float64(depth[i])
        if np.isfinite(x) and x != empty:
            out[i] = np.uint8(np.rint(220.0 * (x - lo) / span))
        else:
            out[i] = 255
