"""The per-pixel loops of :mod:`shadowlab.measure.aliasing`: the ratio map and the picture's colours.

:func:`ratio_map` computes :func:`shadowlab.measure.aliasing.aliasing_map`'s ratio one pixel
at a time (~8x faster than the NumPy passes it replaced, on one thread: no (N, 4, 4)
matrices or (N, 3) temporaries, whose page faults a fresh process paid), and :func:`colour_codes` the uint8
colours of :func:`shadowlab.measure.aliasing.aliasing_picture`. Both are
``@njit(cache=True, nogil=True, _nrt=False)`` kernels over a range of rows, run by
:func:`shadowlab.core.parallel.run_items`, beside a thin wrapper that checks what they index.

Bit for bit the NumPy formulas (tests/test_aliasing.py compares them on every light type):
every float64 operation is the same, in the same order, and Numba neither contracts
``a * b + c`` into an FMA nor reorders IEEE arithmetic. The orders NumPy uses, measured
(not assumed): ``np.sum`` and ``np.linalg.norm`` over a last axis of 3 add left to right,
``(x0 + x1) + x2``, and so do the clip coordinates, written out in ``_gradients_and_clip``
(``np.einsum`` added the first and the third term first here, ``(m0 p0 + m2 p2) + m1 p1``,
an order its SIMD loop picks per CPU); ``np.cross`` is
``a1 b2 - a2 b1``, ``a2 b0 - a0 b2``, ``a0 b1 - a1 b0``. The picture's ``log2`` stays NumPy's
(``np.log2`` may differ from libm's ``log2`` in the last bit where NumPy has SIMD loops).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..core.parallel import run_items

#: How :func:`ratio_map` picks each pixel's face: one face, a point light's cube face, a cascade.
ONE_FACE, CUBE_FACE, CASCADE = 0, 1, 2


_INLINED = dict(cache=True, nogil=True, _nrt=False, error_model="numpy", forceinline=True, no_cpython_wrapper=True,
                no_cfunc_wrapper=True)


@njit(**_INLINED)
def _clip(m, f, p0, p1, p2):
    """Clip coordinates (x, y, z, w) of world point p through ``m[f]``, summed left to right."""
    return (((m[f, 0, 0] * p0 + m[f, 0, 1] * p1) + m[f, 0, 2] * p2) + m[f, 0, 3],
            ((m[f, 1, 0] * p0 + m[f, 1, 1] * p1) + m[f, 1, 2] * p2) + m[f, 1, 3],
            ((m[f, 2, 0] * p0 + m[f, 2, 1] * p1) + m[f, 2, 2] * p2) + m[f, 2, 3],
            ((m[f, 3, 0] * p0 + m[f, 3, 1] * p1) + m[f, 3, 2] * p2) + m[f, 3, 3])


@njit(**_INLINED)
def _cells(m, f, x, y, w, n0, n1, n2, sx, sy):
    """|(g_x x g_y) . n|: grid cells per world area on the plane of normal n at the point whose
    clip coordinates through ``m[f]`` are (x w, y w, ., w), with window scales ``sx`` = 0.5
    width and ``sy`` = -0.5 height (_gradients_and_clip's gradients, then cells_per_area)."""
    a0, a1, a2 = sx * ((m[f, 0, 0] - x * m[f, 3, 0]) / w), sx * ((m[f, 0, 1] - x * m[f, 3, 1]) / w), \
        sx * ((m[f, 0, 2] - x * m[f, 3, 2]) / w)
    b0, b1, b2 = sy * ((m[f, 1, 0] - y * m[f, 3, 0]) / w), sy * ((m[f, 1, 1] - y * m[f, 3, 1]) / w), \
        sy * ((m[f, 1, 2] - y * m[f, 3, 2]) / w)
    return abs(((a1 * b2 - a2 * b1) * n0 + (a2 * b0 - a0 * b2) * n1) + (a0 * b1 - a1 * b0) * n2)


@njit(cache=True, nogil=True, _nrt=False, error_model="numpy")
def _ratio_rows(position, normal, mask, cascade, mats, camera, light_pos, toward, res, width, height,
                face_mode, directional, out, row_lo, row_hi):
    """Rows [row_lo, row_hi) of :func:`ratio_map` into ``out``: NaN at the first test a pixel
    fails (a scalar loop: on this AMD EPYC a branch-free loop that LLVM vectorised over every
    pixel ran 1.4x slower, its AVX2 divisions no faster than scalar ones)."""
    fres = np.float64(res)
    half_w, neg_half_h = 0.5 * np.float64(width), -0.5 * np.float64(height)
    on_map = face_mode != CUBE_FACE
    zero = np.int64(0)  # the camera's one matrix (a literal 0 would type _clip and _cells twice)
    for row in range(row_lo, row_hi):
        for col in range(width):
            out[row, col] = np.nan
            if not mask[row, col]:
                continue
            p0, p1, p2 = np.float64(position[row, col, 0]), np.float64(position[row, col, 1]), \
                np.float64(position[row, col, 2])
            # The face (masks.cube_faces' ties for a point light).
            face = zero
            if face_mode == CUBE_FACE:
                d0, d1, d2 = p0 - light_pos[0], p1 - light_pos[1], p2 - light_pos[2]
                a0, a1, a2 = abs(d0), abs(d1), abs(d2)
                face = 4 if d2 >= 0.0 else 5
                if a1 >= a2:
                    face = 2 if d1 >= 0.0 else 3
                if a0 >= a1 and a0 >= a2:
                    face = 0 if d0 >= 0.0 else 1
            elif face_mode == CASCADE:
                face = np.int64(cascade[row, col])
                if face < 0:
                    continue
            # The receiver: in front of the face, in its depth range and map (_texel_footprint).
            c0, c1, c2, w = _clip(mats, face, p0, p1, p2)
            if not w > 0.0:
                continue
            depth = 0.5 * c2 / w + 0.5
            if not (depth >= 0.0 and depth <= 1.0):
                continue
            x, y = c0 / w, c1 / w
            if on_map:
                u, v = (x + 1.0) * 0.5 * fres, (1.0 - y) * 0.5 * fres
                if not (u >= 0.0 and u < fres and v >= 0.0 and v < fres):
                    continue
            # ... facing the light (masks.to_light).
            n0, n1, n2 = np.float64(normal[row, col, 0]), np.float64(normal[row, col, 1]), \
                np.float64(normal[row, col, 2])
            if directional:
                l0, l1, l2 = toward[0], toward[1], toward[2]
            else:
                d0, d1, d2 = light_pos[0] - p0, light_pos[1] - p1, light_pos[2] - p2
                length = math.sqrt((d0 * d0 + d1 * d1) + d2 * d2)
                if not length > 0.0:
                    length = 1.0
                l0, l1, l2 = d0 / length, d1 / length, d2 / length
            if not (n0 * l0 + n1 * l1) + n2 * l2 > 0.0:
                continue
            # The texel's and the pixel's footprints (texel_footprint, pixel_footprint).
            area = 1.0 / _cells(mats, face, x, y, w, n0, n1, n2, 0.5 * fres, -0.5 * fres)
            if not np.isfinite(area):
                continue
            e0, e1, _, ew = _clip(camera, zero, p0, p1, p2)
            if not ew > 0.0:
                continue
            ratio = area / (1.0 / _cells(camera, zero, e0 / ew, e1 / ew, ew, n0, n1, n2, half_w, neg_half_h))
            if np.isfinite(ratio):
                out[row, col] = ratio


def _c_array(a, dtype=None) -> np.ndarray:
    """``a`` C-contiguous; float32/float64 and bool/int8 arrays keep their dtype (no copy)."""
    return np.ascontiguousarray(a if dtype is None else np.asarray(a, dtype=dtype))


def ratio_map(position, normal, mask, cascade, mats, camera, light_pos, toward, res: int, face_mode: int,
              directional: bool) -> np.ndarray:
    """The aliasing ratio of every pixel: (H, W) float64, NaN where there is no receiver.

    Args:
        position, normal: (H, W, 3) float32 (or float64) world points and geometric normals.
        mask: (H, W) bool covered pixels.
        cascade: (H, W) int8 (or int64) face of each pixel, -1 none, for ``face_mode`` CASCADE
            (values checked by the caller), else ignored.
        mats: (F, 4, 4) light clip_from_world per face; camera: (4, 4) camera clip_from_world.
        light_pos: (3,) the light's position; toward: (3,) unit direction to a directional light.
        res: the map's side in texels; face_mode: ONE_FACE (a spot or directional light's
        map), CUBE_FACE (a point light's: no (u, v) bounds) or CASCADE (a directional light's
        cascades); directional: n . l with ``toward``, else towards ``light_pos``.
    """
    mask = _c_array(mask, bool)
    height, width = mask.shape
    position, normal = _c_array(position), _c_array(normal)
    if not position.dtype == normal.dtype == np.float32:  # the G-buffer's; any other pair as float64
        position, normal = position.astype(np.float64, copy=False), normal.astype(np.float64, copy=False)
    if position.shape != (height, width, 3) or normal.shape != (height, width, 3):
        raise ValueError(f"position and normal must be {(height, width, 3)}, got {position.shape}, {normal.shape}")
    mats = _c_array(mats, np.float64)
    if mats.ndim != 3 or mats.shape[1:] != (4, 4) or mats.shape[0] < 1:
        raise ValueError(f"mats must be (F, 4, 4), got {mats.shape}")
    if face_mode == CASCADE:
        cascade = _c_array(cascade)
        if cascade.shape != (height, width):
            raise ValueError(f"cascade must be {(height, width)}, got {cascade.shape}")
        cascade = cascade.astype(np.int8 if mats.shape[0] <= 127 else np.int64, copy=False)
    else:
        if mats.shape[0] != (6 if face_mode == CUBE_FACE else 1):
            raise ValueError(f"{'a cube has 6 faces' if face_mode == CUBE_FACE else 'one face'}, got {mats.shape[0]}")
        cascade = np.zeros((1, 1), dtype=np.int8)
    out = np.empty((height, width), dtype=np.float64)
    camera = _c_array(camera, np.float64)
    if camera.shape != (4, 4):
        raise ValueError(f"camera must be (4, 4), got {camera.shape}")
    run_items(_ratio_rows, height, position, normal, mask, cascade, mats, camera.reshape(1, 4, 4),
              _c_array(light_pos, np.float64).reshape(3), _c_array(toward, np.float64).reshape(3), np.int64(res),
              np.int64(width), np.int64(height), np.int64(face_mode), np.bool_(directional), out)
    return out


@njit(cache=True, nogil=True, _nrt=False, error_model="numpy")
def _colour_rows(ratio, lg, scale, cold, neutral, warm, none, out, row_lo, row_hi):
    """Rows [row_lo, row_hi) of :func:`colour_codes` (aliasing._colour and _encode8's expressions)."""
    for row in range(row_lo, row_hi):
        for col in range(ratio.shape[1]):
            t = lg[row, col] / scale if np.isfinite(ratio[row, col]) else np.nan
            if not np.isfinite(t):
                for k in range(3):
                    out[row, col, k] = none[k]
                continue
            t = min(max(t, -1.0), 1.0)
            for k in range(3):
                c = neutral[k] + (neutral[k] - cold[k]) * t if t < 0.0 else neutral[k] + (warm[k] - neutral[k]) * t
                out[row, col, k] = np.uint8(min(max(c, 0.0), 1.0) * 255.0 + 0.5)


def colour_codes(ratio, scale: float, cold, neutral, warm, none, out) -> None:
    """The picture's colour of every pixel of ``ratio`` ((H, W) float64) into ``out`` ((>= H,
    >= W, 3) uint8, C-contiguous; its first H rows and W columns are written): t = log2(ratio)
    / ``scale`` clipped to [-1, 1] interpolates ``cold`` (-1), ``neutral`` (0), ``warm`` (+1),
    (3,) linear colours, encoded as clip(c, 0, 1) * 255 + 0.5 truncated; ``none`` ((3,) uint8)
    where t is not finite. The log2 is NumPy's (libm's, which a kernel would call, may differ
    in the last bit where NumPy has SIMD loops), of the finite ratios only."""
    ratio = _c_array(ratio, np.float64)
    if ratio.ndim != 2 or out.dtype != np.uint8 or out.ndim != 3 or out.shape[2] != 3 or \
            out.shape[0] < ratio.shape[0] or out.shape[1] < ratio.shape[1] or not out.flags.c_contiguous:
        raise ValueError(f"colour_codes: (H, W) float64 into a C-contiguous (>= H, >= W, 3) uint8, got "
                         f"{ratio.shape} into {out.dtype} {out.shape}")
    lg = np.empty_like(ratio)  # read only where the ratio is finite
    with np.errstate(divide="ignore", invalid="ignore"):
        np.log2(ratio, out=lg, where=np.isfinite(ratio))
    colours = [_c_array(c, np.float64).reshape(3) for c in (cold, neutral, warm)]
    run_items(_colour_rows, ratio.shape[0], ratio, lg, np.float64(scale), *colours,
              _c_array(none, np.uint8).reshape(3), out)


__all__ = ["ratio_map", "colour_codes", "ONE_FACE", "CUBE_FACE", "CASCADE"]
