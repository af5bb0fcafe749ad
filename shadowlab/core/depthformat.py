"""Depth formats: the shadow map stored as a GPU depth buffer of ``light.depth_format`` stores it.

The rasterizer gives float32 window depth d (GL_LESS, empty 1.0) and the linear depth of the
nearest surface, the rounding of the exact (float64) plane value. :func:`store_depth` turns
them into what a depth texture of the format holds and what a shader reads back from it:

* ``float32``: unchanged (the bit-identical default).
* ``unorm24`` / ``unorm16``: d_q = round(d (2^n - 1)) / (2^n - 1) (ties to even), read back as
  float32; empty texels stay 1.0. The second depth is quantised the same way.
* ``float32_reversed``: reversed-Z, d_r = 1 - d (near -> 1, far -> 0, empty 0.0, compared with
  GL_GREATER). d_r is computed in reversed form, in float64 from the surface's linear depth,
  then rounded to float32: near the far plane d_r is small and float32 keeps its relative
  precision there, the precision distribution of a real reversed-Z buffer. (The second depth
  has no linear depth of its own: it is 1 - d of the float32 forward value.)

Every technique reads the stored map: the comparison techniques compare window depths in the
format's direction (:func:`is_reversed`), and ``linear_depth`` (read by PCSS and the filterable
techniques, which derive their moments from the depth texture) is recovered from the stored
window depth through the light's projection, so quantisation reaches every technique.
"""
from __future__ import annotations

import numpy as np

from ..vocab.constants import DEPTH_FORMATS, UNORM_BITS
from ..vocab.errors import ParameterError, show


def check_depth_format(depth_format) -> str:
    """``depth_format`` if it is one of DEPTH_FORMATS, else ParameterError naming it."""
    if not isinstance(depth_format, str) or depth_format not in DEPTH_FORMATS:
        raise ParameterError(f"unknown depth format {show(depth_format)}; choose one of {', '.join(DEPTH_FORMATS)}")
    return depth_format


def is_reversed(depth_format: str) -> bool:
    """True for reversed-Z formats: near 1, far 0, empty 0, lit when receiver >= stored."""
    return depth_format == "float32_reversed"


def quantize_unorm(depth: np.ndarray, bits: int) -> np.ndarray:
    """Window depth in [0, 1] stored as an n-bit unorm and read back: round(d (2^n - 1)) / (2^n - 1),
    float32 of the same shape."""
    steps = float(2 ** bits - 1)
    return (np.rint(np.asarray(depth, dtype=np.float64) * steps) / steps).astype(np.float32)


def window_from_linear(linear: np.ndarray, proj: np.ndarray, reversed_z: bool = False) -> np.ndarray:
    """Window depth (float64) of linear depth ``linear`` (distance along the view axis, world units)
    through the (4, 4) clip_from_view ``proj``; with ``reversed_z``, 1 - d computed as
    (1 - z_ndc) / 2 so that small reversed depths keep their relative precision."""
    z_view = -np.asarray(linear, dtype=np.float64)
    z_ndc = (proj[2, 2] * z_view + proj[2, 3]) / (proj[3, 2] * z_view + proj[3, 3])
    return 0.5 - 0.5 * z_ndc if reversed_z else 0.5 * z_ndc + 0.5


def linear_from_window(depth: np.ndarray, proj: np.ndarray, reversed_z: bool = False) -> np.ndarray:
    """Linear depth (float64, world units) of window depth ``depth`` (reversed with ``reversed_z``)."""
    d = np.asarray(depth, dtype=np.float64)
    z_ndc = 1.0 - 2.0 * d if reversed_z else 2.0 * d - 1.0
    # z_ndc = (P22 z + P23) / (P32 z + P33) solved for the view-space z.
    z_view = (z_ndc * proj[3, 3] - proj[2, 3]) / (proj[2, 2] - z_ndc * proj[3, 2])
    return -z_view


def store_depth(depth, second_depth, linear_depth, triangle_id, proj, depth_format: str):
    """(depth, second_depth, linear_depth) as stored in ``depth_format`` and read back (float32
    arrays of the input shape; the inputs themselves for float32). ``triangle_id`` < 0 marks
    empty texels (linear depth +inf)."""
    check_depth_format(depth_format)
    if depth_format == "float32":
        return depth, second_depth, linear_depth
    proj = np.asarray(proj, dtype=np.float64)
    empty = np.asarray(triangle_id) < 0
    reversed_z = is_reversed(depth_format)
    if reversed_z:
        with np.errstate(invalid="ignore", divide="ignore"):
            stored = np.where(empty, 0.0, window_from_linear(linear_depth, proj, True))
        stored = np.clip(stored, 0.0, 1.0).astype(np.float32)
        second = (1.0 - second_depth.astype(np.float64)).astype(np.float32)
    else:
        bits = UNORM_BITS[depth_format]
        stored = quantize_unorm(depth, bits)
        second = quantize_unorm(second_depth, bits)
    with np.errstate(invalid="ignore", divide="ignore"):
        linear = np.where(empty, np.inf, linear_from_window(stored, proj, reversed_z))
    linear = np.where(empty, np.inf, np.maximum(linear, 0.0)).astype(np.float32)
    return stored, second, linear
