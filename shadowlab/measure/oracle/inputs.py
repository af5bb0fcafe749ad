"""Their inputs besides the buffer: the don't-care mask and visibility derived from colour.

* :func:`load_mask`: ``--mask FILE`` (any buffer file :func:`~.files.load_buffer` reads;
  non-zero in any channel = defined), stored like their buffer (same size, same row order).
* :func:`parse_encoding` / :func:`to_linear`: the colour encoding of a shaded image
  (``srgb``, ``linear`` or ``gamma=G``).
* :func:`visibility_from_shaded`: visibility = lit / unlit in linear radiance, per pixel,
  with the channel that carries the most light, and the per-pixel uncertainty of that ratio
  from the files' rounding; undefined where the unshadowed value is too dark to carry a
  ratio (:data:`MAX_RATIO_UNCERTAINTY`) or where the light does not reach (unlit = 0).
"""
from __future__ import annotations

import math

import numpy as np

from ...vocab.errors import ParameterError, closest
from .files import BufferFileError, LoadedBuffer

ENCODINGS = ("srgb", "linear", "gamma=G")
# A ratio whose rounding uncertainty, were the pixel fully lit, exceeds this (visibility
# units) cannot tell lit from half-lit: the pixel is undefined. For 8-bit files (sRGB,
# linear) this is an unshadowed value below 5/255 (docs/oracle.md, "Shaded input").
MAX_RATIO_UNCERTAINTY = 0.25
# Below this linear radiance the unshadowed value is black: the light does not reach.
BLACK = 1e-12


def load_mask(source, shape: tuple, load, fit=lambda a: a, what: str = "--mask") -> np.ndarray:
    """The don't-care mask, True = defined, of the shape ``shape`` their buffer has (without
    channels), from ``source`` (a file, read with ``load`` = :func:`~.files.load_buffer`, or
    an array). Non-zero in any channel = defined; ``fit`` puts cube faces in a strip into
    (6, R, R) as their buffer's layout is. A mask of another shape is a BufferFileError."""
    if isinstance(source, (np.ndarray, list, tuple)):
        data, where = np.asarray(source), f"{what} array"
        if data.dtype.kind not in "biuf":
            raise ParameterError(f"{what} must be a numeric or boolean array, got dtype {data.dtype}")
    else:
        loaded = load(source, kind="visibility", max_values=int(np.prod(shape)) * 4)
        data, where = loaded.data, f"{what} {loaded.path}"
    data = fit(np.nan_to_num(np.asarray(data, dtype=np.float64)))
    if data.ndim == len(shape) + 1 and data.shape[:-1] == tuple(shape) and data.shape[-1] <= 4:
        data = (data != 0).any(axis=-1)
    if data.shape != tuple(shape):
        raise BufferFileError(f"{where}: shape {data.shape} does not match their buffer's {tuple(shape)}")
    return data != 0


def parse_encoding(text) -> tuple:
    """``--encoding`` -> ('srgb',), ('linear',) or ('gamma', G) with a finite G > 0."""
    t = str(text).strip().lower()
    if t in ("srgb", "linear"):
        return (t,)
    if t.startswith("gamma="):
        try:
            g = float(t.split("=", 1)[1])
        except ValueError:
            g = math.nan
        if not (math.isfinite(g) and g > 0):
            raise ParameterError(f"--encoding gamma=G needs a finite G > 0, got '{text}'")
        return ("gamma", g)
    raise ParameterError(f"unknown --encoding '{text}'{closest(t, ('srgb', 'linear'))}; choose srgb, linear or "
                         f"gamma=G")


def encoding_name(encoding: tuple) -> str:
    return encoding[0] if len(encoding) == 1 else f"gamma={encoding[1]:g}"


def to_linear(encoded: np.ndarray, encoding: tuple) -> np.ndarray:
    """Encoded colour values (in [0, 1] after loading) -> linear radiance."""
    e = np.asarray(encoded, dtype=np.float64)
    if encoding[0] == "linear":
        return e.copy()
    if encoding[0] == "gamma":
        return np.sign(e) * np.abs(e) ** encoding[1]
    # The sRGB transfer curve (IEC 61966-2-1), as shadowlab.core.shading.to_srgb8 encodes it.
    a = np.abs(e)
    return np.sign(e) * np.where(a <= 0.04045, a / 12.92, ((a + 0.055) / 1.055) ** 2.4)


def _colour(data: np.ndarray) -> np.ndarray:
    """(H, W, C) colour channels of a loaded image (alpha dropped; grey -> one channel)."""
    if data.ndim == 2:
        return data[..., None]
    if data.ndim != 3 or data.shape[-1] > 4:
        raise BufferFileError(f"a shaded image must be (H, W) or (H, W, C) with C <= 4, got shape {data.shape}")
    c = data.shape[-1]
    return data[..., :1] if c in (1, 2) else data[..., :3]


def _rounding(encoded: np.ndarray, quantum: float, encoding: tuple) -> np.ndarray:
    """Half the width, in linear radiance, of the rounding interval of each encoded value."""
    if quantum <= 0:
        return np.zeros(encoded.shape)
    lo = to_linear(np.clip(encoded - 0.5 * quantum, 0.0, None), encoding)
    hi = to_linear(encoded + 0.5 * quantum, encoding)
    return 0.5 * (hi - lo)


def visibility_from_shaded(lit: LoadedBuffer, unlit: LoadedBuffer, encoding: tuple) -> dict:
    """Visibility from a shaded pair (the same view rendered with and without shadows).

    Per pixel, the colour channel with the most unshadowed linear radiance gives
    ``visibility = lit / unlit``; its ``uncertainty`` is the ratio's worst error from the
    two files' rounding (0 for float files). Returns {visibility (H, W) float64 with NaN
    where undefined, uncertainty (H, W), too_dark (H, W) bool, dark_count}.
    """
    a, b = _colour(lit.data), _colour(unlit.data)
    if a.shape != b.shape:
        raise BufferFileError(f"--theirs {lit.path} {lit.data.shape} and --unshadowed {unlit.path} "
                              f"{unlit.data.shape}: the shaded pair must have the same size and channels")
    la, lb = to_linear(a, encoding), to_linear(b, encoding)
    pick = np.argmax(np.nan_to_num(lb, nan=-1.0), axis=-1)[..., None]
    num = np.take_along_axis(la, pick, axis=-1)[..., 0]
    den = np.take_along_axis(lb, pick, axis=-1)[..., 0]
    ea = np.take_along_axis(_rounding(a, lit.quantum, encoding), pick, axis=-1)[..., 0]
    eb = np.take_along_axis(_rounding(b, unlit.quantum, encoding), pick, axis=-1)[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = num / den
        # |d(n/d)| <= (e_n + ratio e_d) / (d - e_d): the worst error of the ratio.
        uncertainty = (ea + np.abs(ratio) * eb) / np.maximum(den - eb, 0.0)
        # Too dark: even fully lit (lit = unlit) the ratio would be this uncertain; a floor
        # on the unshadowed value alone (5/255 for 8-bit sRGB or linear files).
        lit_as_unlit = 2.0 * eb / np.maximum(den - eb, 0.0)
    too_dark = ~(den > BLACK) | ~(lit_as_unlit <= MAX_RATIO_UNCERTAINTY)
    too_dark &= np.isfinite(den) & np.isfinite(num)  # NaN is undefined on its own account
    vis = np.where(too_dark, np.nan, ratio)
    return {"visibility": vis, "uncertainty": np.where(too_dark, 0.0, np.nan_to_num(uncertainty)),
            "too_dark": too_dark, "dark_count": int(too_dark.sum())}


def eight_bit_floor(encoding: tuple) -> int:
    """The smallest 8-bit unshadowed code (of 255) that carries a ratio (fully lit, lit = unlit)."""
    q = 1.0 / 255.0
    for code in range(256):
        e = np.array([code * q])
        r = _rounding(e, q, encoding)
        den = to_linear(e, encoding)
        with np.errstate(divide="ignore", invalid="ignore"):
            u = (r + r) / np.maximum(den - r, 0.0)
        if den[0] > BLACK and u[0] <= MAX_RATIO_UNCERTAINTY:
            return code
    return 256
