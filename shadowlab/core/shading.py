"""Shading: Lambert times visibility plus a small ambient term, and image encoding.

``shade`` returns linear RGB; ``to_srgb8`` gamma-encodes it for PNG files. Both work in bands
of SHADE_BAND_ROWS rows, so their float64 scratch stays small whatever the image size (the
result is the same element by element).
"""
from __future__ import annotations

import functools
import numbers

import numpy as np

from ..vocab.constants import LIGHT_TYPES
from ..vocab.errors import ParameterError, show
from .buffers import SHADE_BAND_ROWS, GBuffer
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
    and BACKGROUND_RGB where nothing was drawn.
    """
    vis = _check_shade(scene, gb, vis, ambient)
    out = np.empty(gb.mask.shape + (3,), dtype=np.float32)
    for r0 in range(0, out.shape[0], SHADE_BAND_ROWS):
        rows = slice(r0, r0 + SHADE_BAND_ROWS)
        band = vis[rows]
        if not np.all((band >= 0) & (band <= 1)):
            raise ParameterError(f"visibility must be in [0, 1] (1 = lit); rows {r0}..{r0 + len(band) - 1} are not")
        with np.errstate(invalid="ignore", over="ignore"):
            l_dir = light_directions(scene.light, gb.position[rows])
            n_dot_l = np.clip(np.sum(gb.normal[rows] * l_dir, axis=-1), 0.0, None)
            radiance = ambient + scene.light.intensity * n_dot_l * band
            image = gb.albedo[rows] * radiance[..., None]
        covered = gb.mask[rows]
        if not np.all(np.isfinite(image[covered])):
            raise ParameterError(f"the G-buffer's position, normal or albedo is not finite on a covered pixel of rows "
                                 f"{r0}..{r0 + len(band) - 1}")
        image[~covered] = BACKGROUND_RGB
        out[rows] = image
    return out


def to_srgb8(linear: np.ndarray) -> np.ndarray:
    """Encode linear values in [0, 1] (any shape) with the sRGB transfer curve to uint8.

    The result is, element by element, exactly :func:`srgb8_formula` (clip to [0, 1] in
    float64, the sRGB curve, round to the nearest of 0..255), found without evaluating the
    curve: the code is the number of the curve's 255 steps at or below the value
    (:func:`srgb8_steps`), looked up in a table of SRGB_CELLS equal cells with at most one
    step each. NaN gives what the formula gives.
    """
    linear = np.asarray(linear)
    if linear.dtype.kind not in "fiub":
        raise ParameterError(f"to_srgb8 needs numbers, got dtype {linear.dtype}")
    out = np.empty(linear.shape, dtype=np.uint8)
    if linear.ndim < 2:
        out[...] = _srgb8_lookup(linear)
        return out
    for r0 in range(0, linear.shape[0], SHADE_BAND_ROWS):
        out[r0:r0 + SHADE_BAND_ROWS] = _srgb8_lookup(linear[r0:r0 + SHADE_BAND_ROWS])
    return out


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


def _srgb8_lookup(linear) -> np.ndarray:
    """:func:`srgb8_formula` of one band by the lookup table."""
    base, step = _srgb8_table()
    x = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)  # exact for every dtype to_srgb8 accepts
    nan = np.isnan(x)
    has_nan = nan.any()
    if has_nan:
        x[nan] = 0.0
    cell = (x * SRGB_CELLS).astype(np.intp)  # exact: a power of two times a value in [0, 1]
    code = base[cell]
    code += x >= step[cell]
    if has_nan:
        code[nan] = srgb8_formula(np.full(1, np.nan))[0]
    return code


def depth_to_gray8(depth: np.ndarray, empty=1.0) -> np.ndarray:
    """A viewable picture of a depth buffer: drawn depths stretched to [0, 220], empty = white.

    Band by band of SHADE_BAND_ROWS rows (float64 scratch in cache, no full-size temporaries of
    a 2048^2 map): the drawn depths' range first, then each band's codes, the same codes as
    stretching only the drawn depths.
    """
    d = np.asarray(depth)
    bands = [d[r0:r0 + SHADE_BAND_ROWS] for r0 in range(0, len(d), SHADE_BAND_ROWS)] if d.ndim >= 2 else [d]
    lo, hi, drawn = np.inf, -np.inf, []
    for band in bands:
        band = np.asarray(band, dtype=np.float64)
        mask = np.isfinite(band) & (band != empty)
        drawn.append(mask)
        lo = min(lo, np.min(band, where=mask, initial=np.inf))
        hi = max(hi, np.max(band, where=mask, initial=-np.inf))
    out = np.full(d.shape, 255, dtype=np.uint8)
    if not any(mask.any() for mask in drawn):
        return out
    span = hi - lo if hi > lo else 1.0
    r0 = 0
    for band, mask in zip(bands, drawn):
        with np.errstate(invalid="ignore", over="ignore"):
            scaled = np.round(220.0 * (np.asarray(band, dtype=np.float64) - lo) / span)
        scaled[~mask] = 255.0
        if d.ndim >= 2:
            out[r0:r0 + len(band)] = scaled.astype(np.uint8)
            r0 += len(band)
        else:
            out[...] = scaled.astype(np.uint8)
    return out
