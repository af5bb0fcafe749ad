"""Depth-comparison techniques: hard, bias and percentage-closer filtering, in one kernel.

A receiver is lit at a tap when ``receiver_depth - bias <= stored_depth`` (window depth; for a
reversed-Z map, ``(1 - receiver_depth) + bias >= stored_depth``, GL_GREATER, see ``depth_test``).
``hard`` is one comparison without bias; ``bias`` adds constant, slope-scaled and
normal-offset bias; ``pcf`` averages comparisons over a box, disk or 2 x 2 bilinear kernel,
optionally against the receiver's tangent plane (receiver-plane depth bias).

Under a light with one face (spot, directional), the single comparison and the box are
computed by rows: a row's receivers (and tangent planes) first, in one loop LLVM vectorises
(:func:`receiver.one_face_receivers`), then each pixel's taps. The same operations in the
same order as the per-pixel kernels, which point lights and the disk and bilinear patterns use.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from ...vocab.constants import KERNEL_CODES, LIGHT_TYPE_CODES, POINT
from ...vocab.patterns import pixel_hash, poisson_disk, vogel_disk
from ..lightspace import light_space, receiver_depth_at_tap, resolve_texel
from ..depthformat import is_reversed
from ..parallel import run_items
from ..prefetch import prefetch
from .receiver import (BiasSettings, bilinear_blend, bilinear_footprint, depth_test, flat_surfaces, key_passes,
                       one_face_plane_receivers, one_face_receivers, plane_gradient, plane_receiver_row, receiver_at,
                       receiver_bias, receiver_row, surfaces)
from .rows import row_function


class ComparisonSettings(NamedTuple):
    """kernel: a KERNEL_CODES value; size: box side (odd); rotate/seed: per-pixel rotation of
    disk taps; use_plane: compare with the receiver's tangent plane; reversed_z: the map holds
    reversed-Z depth (compare with GL_GREATER)."""

    kernel: int
    size: int
    rotate: bool
    seed: int
    use_plane: bool
    reversed_z: bool


@njit(cache=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _compare_off_face(depth_map, light, r, u, v, bias, use_plane, reversed_z):
    """``_compare`` for a tap off the receiver's face: lit off a spot/directional map, the
    neighbouring face of a cube map (with the receiver's depth in that face)."""
    tap_face, row, col, ok = resolve_texel(light, r.face, u, v)
    if not ok:
        return 1.0
    d = receiver_depth_at_tap(light, r.face, u, v, tap_face, r.q, r.n, use_plane, False)
    if d != d:  # NaN: not comparable in that face
        return 1.0
    return 1.0 if depth_test(min(d, 1.0), bias, depth_map[tap_face, row, col], reversed_z) else 0.0


@njit(cache=True, inline="always")
def _compare(depth_map, light, r, u, v, bias, use_plane, ddu, ddv, reversed_z):
    """1.0 if receiver ``r`` is lit at map position (u, v), judged by the texel there.

    With ``use_plane`` the receiver's depth at the tap follows its tangent plane: window depth
    is affine in (u, v), with gradient (ddu, ddv) per texel from (r.u, r.v); it is taken at
    the centre of the tap's texel, where the stored depth was sampled.
    """
    if 0.0 <= u < light.resolution and 0.0 <= v < light.resolution:
        # The tangent plane extrapolated past the far plane must not be shadowed by empty
        # texels (depth 1.0): the receiver's depth at a tap is at most 1.
        d = min(r.depth + (math.floor(u) + 0.5 - r.u) * ddu + (math.floor(v) + 0.5 - r.v) * ddv, 1.0) \
            if use_plane else r.depth
        return 1.0 if depth_test(d, bias, depth_map[r.face, int(v), int(u)], reversed_z) else 0.0
    return _compare_off_face(depth_map, light, r, u, v, bias, use_plane, reversed_z)


@njit(cache=True, inline="always")
def _box(depth_map, light, r, bias, use_plane, ddu, ddv, half, column_terms, reversed_z):
    """Mean of the (2 half + 1)^2 comparisons centred on the receiver's texel (the lecture's PCF).

    column_terms: scratch of at least 2 half + 1 floats for the plane's per-column part."""
    cu = math.floor(r.u) + 0.5
    cv = math.floor(r.v) + 0.5
    iu, iv = int(cu), int(cv)
    resolution = light.resolution
    acc = 0.0
    if half <= iu < resolution - half and half <= iv < resolution - half:
        # The whole window is on the face: plain loops over rows of texels (the same
        # arithmetic as _compare, without its per-tap bounds checks). The plane's depth at a
        # tap is (depth + du * ddu) + dv * ddv: its first sum depends on the column only.
        side = 2 * half + 1
        for i in range(side):
            column_terms[i] = r.depth + (cu + (i - half) - r.u) * ddu if use_plane else r.depth
        for j in range(-half, half + 1):
            dv_term = (cv + j - r.v) * ddv if use_plane else 0.0
            texels = depth_map[r.face, iv + j]
            for i in range(side):
                dt = min(column_terms[i] + dv_term, 1.0) if use_plane else r.depth
                acc += 1.0 if depth_test(dt, bias, texels[iu - half + i], reversed_z) else 0.0
    else:
        for j in range(-half, half + 1):
            for i in range(-half, half + 1):
                acc += _compare(depth_map, light, r, cu + i, cv + j, bias, use_plane, ddu, ddv, reversed_z)
    side = 2 * half + 1
    return acc / (side * side)


@njit(cache=True, inline="always")
def _receiver_terms(surf, light, row, col, bias_settings, use_plane):
    """The receiver at pixel (row, col), its bias and (with ``use_plane``) its plane's depth
    gradient (ddu, ddv); bias and gradient are 0 when it is not inside the light's frustum."""
    r = receiver_at(surf, light, row, col, bias_settings.normal_offset)
    bias, ddu, ddv = 0.0, 0.0, 0.0
    if r.inside:
        bias = receiver_bias(light, r, bias_settings)
        if use_plane:
            ddu, ddv = plane_gradient(light, r, False)
    return r, bias, ddu, ddv


# One kernel per tap pattern (KERNEL_CODES), over rows [row_lo, row_hi), so a technique
# compiles only its own pattern; comparison_visibility runs them with parallel.run_items.
# Pixels off the mask or outside the light's frustum are lit. The pixel loops run without
# Numba's reference counting (_nrt=False: see parallel.py), so they allocate nothing.

@njit(cache=True, nogil=True, _nrt=False)
def _single_kernel(surf, light, depth_map, taps, settings, bias_settings, out, row_lo, row_hi):
    """One comparison at the receiver's own map position (hard, bias)."""
    use_plane, rz = settings.use_plane, settings.reversed_z
    for row in range(row_lo, row_hi):
        for col in range(out.shape[1]):
            r, bias, ddu, ddv = _receiver_terms(surf, light, row, col, bias_settings, use_plane)
            out[row, col] = _compare(depth_map, light, r, r.u, r.v, bias, use_plane, ddu, ddv, rz) if r.inside \
                else 1.0


# The one-face kernel's texel this many pixels on is prefetched while a pixel is compared:
# a camera row crosses the map's rows, so most of its texel reads miss the cache.
PREFETCH_AHEAD = 16


@row_function
def _one_face_comparisons(depth_texels, rec, reversed_z, row, out):
    """Row ``row`` of ``out``: the comparison of each receiver in ``rec`` with its texel
    (``depth_texels``: the one face's depths, raveled)."""
    width = out.shape[1]
    for col in range(width):
        prefetch(depth_texels, max(rec.texel[min(col + PREFETCH_AHEAD, width - 1)], 0))
        t = rec.texel[col]
        out[row, col] = 1.0 if t < 0 or key_passes(rec.key[col], depth_texels[t], reversed_z) else 0.0


@njit(cache=True, nogil=True, _nrt=False)
def _one_face_rows(flat, light, depth_texels, settings, bias_settings, out, row_lo, row_hi, rec):
    """:func:`_one_face_kernel` over rows [row_lo, row_hi) with its scratch."""
    for row in range(row_lo, row_hi):
        one_face_receivers(flat, light, bias_settings, settings.reversed_z, row, rec)
        _one_face_comparisons(depth_texels, rec, settings.reversed_z, row, out)


@njit(cache=True, nogil=True)
def _one_face_kernel(surf, light, depth_map, taps, settings, bias_settings, out, row_lo, row_hi):
    """:func:`_single_kernel` for a light with one face (spot, directional) and no receiver
    plane: a row's receivers are computed first, vectorised, then compared with their texels."""
    _one_face_rows(flat_surfaces(surf), light, depth_map.reshape(depth_map.size), settings, bias_settings, out, row_lo, row_hi,
                   receiver_row(out.shape[1]))


@row_function
def _one_face_boxes(depth_texels, rec, settings, resolution, row, out, column_terms):
    """Row ``row`` of ``out``: :func:`_box` of each receiver in ``rec`` (a PlaneReceiverRow)
    under a one-face light, by the same operations in the same order (``depth_texels``: the
    face's depths, raveled; ``column_terms``: scratch of ``settings.size`` floats)."""
    use_plane, rz = settings.use_plane, settings.reversed_z
    half = (settings.size - 1) // 2
    side = 2 * half + 1
    for col in range(out.shape[1]):
        t = rec.texel[col]
        if t < 0:
            out[row, col] = 1.0
            continue
        u, v, depth, bias, ddu, ddv = rec.u[col], rec.v[col], rec.depth[col], rec.bias[col], rec.ddu[col], \
            rec.ddv[col]
        cu = math.floor(u) + 0.5
        cv = math.floor(v) + 0.5
        iu, iv = int(cu), int(cv)
        acc = 0.0
        for i in range(side):
            column_terms[i] = depth + (cu + (i - half) - u) * ddu if use_plane else depth
        if half <= iu < resolution - half and half <= iv < resolution - half:
            for j in range(-half, half + 1):
                dv_term = (cv + j - v) * ddv if use_plane else 0.0
                first = (iv + j) * resolution + iu - half
                for i in range(side):
                    dt = min(column_terms[i] + dv_term, 1.0) if use_plane else depth
                    acc += 1.0 if depth_test(dt, bias, depth_texels[first + i], rz) else 0.0
        else:
            for j in range(-half, half + 1):
                dv_term = (cv + j - v) * ddv if use_plane else 0.0
                for i in range(side):
                    tu, tv = iu - half + i, iv + j
                    if 0 <= tu < resolution and 0 <= tv < resolution:
                        dt = min(column_terms[i] + dv_term, 1.0) if use_plane else depth
                        acc += 1.0 if depth_test(dt, bias, depth_texels[tv * resolution + tu], rz) else 0.0
                    else:
                        acc += 1.0  # off a one-face map: lit (_compare_off_face)
        out[row, col] = acc / (side * side)


@njit(cache=True, nogil=True, _nrt=False)
def _one_face_box_rows(flat, light, depth_texels, settings, bias_settings, out, row_lo, row_hi, rec, column_terms):
    """:func:`_one_face_box_kernel` over rows [row_lo, row_hi) with its scratch."""
    for row in range(row_lo, row_hi):
        one_face_plane_receivers(flat, light, bias_settings, settings.use_plane, row, rec)
        _one_face_boxes(depth_texels, rec, settings, light.resolution, row, out, column_terms)


@njit(cache=True, nogil=True)
def _one_face_box_kernel(surf, light, depth_map, taps, settings, bias_settings, out, row_lo, row_hi):
    """:func:`_box_kernel` for a light with one face (spot, directional): a row's receivers and
    planes are computed first, vectorised, then filtered."""
    _one_face_box_rows(flat_surfaces(surf), light, depth_map.reshape(depth_map.size), settings, bias_settings, out, row_lo, row_hi,
                       plane_receiver_row(out.shape[1]), np.empty(max(settings.size, 1)))


@njit(cache=True, nogil=True, _nrt=False)
def _box_rows(surf, light, depth_map, settings, bias_settings, out, row_lo, row_hi, column_terms):
    """:func:`_box_kernel` over rows [row_lo, row_hi) with its scratch."""
    use_plane, rz = settings.use_plane, settings.reversed_z
    half = (settings.size - 1) // 2
    for row in range(row_lo, row_hi):
        for col in range(out.shape[1]):
            r, bias, ddu, ddv = _receiver_terms(surf, light, row, col, bias_settings, use_plane)
            out[row, col] = _box(depth_map, light, r, bias, use_plane, ddu, ddv, half, column_terms, rz) \
                if r.inside else 1.0


@njit(cache=True, nogil=True)
def _box_kernel(surf, light, depth_map, taps, settings, bias_settings, out, row_lo, row_hi):
    """The mean over a box of ``settings.size``^2 texels (the lecture's PCF)."""
    column_terms = np.empty(max(settings.size, 1))  # the box's per-column plane terms
    _box_rows(surf, light, depth_map, settings, bias_settings, out, row_lo, row_hi, column_terms)


@njit(cache=True, nogil=True, _nrt=False)
def _bilinear_kernel(surf, light, depth_map, taps, settings, bias_settings, out, row_lo, row_hi):
    """GPU hardware PCF: the four nearest texel centres, bilinearly weighted."""
    use_plane, rz = settings.use_plane, settings.reversed_z
    for row in range(row_lo, row_hi):
        for col in range(out.shape[1]):
            r, bias, ddu, ddv = _receiver_terms(surf, light, row, col, bias_settings, use_plane)
            if not r.inside:
                out[row, col] = 1.0
                continue
            iu, iv, fu, fv = bilinear_footprint(r.u, r.v)
            out[row, col] = bilinear_blend(
                _compare(depth_map, light, r, iu + 0.5, iv + 0.5, bias, use_plane, ddu, ddv, rz),
                _compare(depth_map, light, r, iu + 1.5, iv + 0.5, bias, use_plane, ddu, ddv, rz),
                _compare(depth_map, light, r, iu + 0.5, iv + 1.5, bias, use_plane, ddu, ddv, rz),
                _compare(depth_map, light, r, iu + 1.5, iv + 1.5, bias, use_plane, ddu, ddv, rz), fu, fv)


@njit(cache=True, nogil=True, _nrt=False)
def _disk_kernel(surf, light, depth_map, taps, settings, bias_settings, out, row_lo, row_hi):
    """The mean over disk taps (texel offsets), optionally rotated per pixel."""
    use_plane, rz = settings.use_plane, settings.reversed_z
    for row in range(row_lo, row_hi):
        for col in range(out.shape[1]):
            r, bias, ddu, ddv = _receiver_terms(surf, light, row, col, bias_settings, use_plane)
            if not r.inside:
                out[row, col] = 1.0
                continue
            angle = 2.0 * math.pi * pixel_hash(row, col, settings.seed) if settings.rotate else 0.0
            ca, sa = math.cos(angle), math.sin(angle)
            acc = 0.0
            for k in range(taps.shape[0]):
                tu = taps[k, 0] * ca - taps[k, 1] * sa
                tv = taps[k, 0] * sa + taps[k, 1] * ca
                acc += _compare(depth_map, light, r, r.u + tu, r.v + tv, bias, use_plane, ddu, ddv, rz)
            out[row, col] = acc / taps.shape[0]


# The kernel of each KERNEL_CODES value (every other code is a disk of taps).
_KERNELS = {0: _single_kernel, 1: _box_kernel, 4: _bilinear_kernel}


def comparison_visibility(gb, sm, kernel="single", size=1, taps=None, rotate=False, seed=0, constant_bias=0.0,
                          slope_bias=0.0, slope_mode="one_minus_ndotl", max_bias=0.01, normal_offset=0.0,
                          receiver_plane=False) -> np.ndarray:
    """(H, W) float32 visibility by depth comparisons; ``kernel`` one of KERNEL_CODES, ``taps``
    (N, 2) texel offsets for the disk kernels; bias parameters as TECHNIQUE_PARAMS['bias']."""
    out = np.empty(gb.mask.shape, dtype=np.float32)
    taps = np.zeros((1, 2)) if taps is None else np.ascontiguousarray(taps, dtype=np.float64)
    bias = BiasSettings(float(constant_bias), float(slope_bias), slope_mode == "tan", float(max_bias),
                        float(normal_offset))
    settings = ComparisonSettings(KERNEL_CODES[kernel], int(size), bool(rotate), int(seed), bool(receiver_plane),
                                  is_reversed(sm.depth_format))
    kernel = _KERNELS.get(settings.kernel, _disk_kernel)
    one_face = LIGHT_TYPE_CODES[sm.light_type] != POINT
    if kernel is _single_kernel and one_face and not settings.use_plane:
        kernel = _one_face_kernel
    elif kernel is _box_kernel and one_face:
        kernel = _one_face_box_kernel
    run_items(kernel, out.shape[0], surfaces(gb), light_space(sm), sm.depth, taps, settings, bias, out)
    return out


def hard(gb, sm):
    """The plain two-pass shadow test of the lecture: lit iff receiver depth <= stored depth (no bias)."""
    return comparison_visibility(gb, sm, "single")


def bias(gb, sm, constant_bias, slope_bias, slope_mode, max_bias, normal_offset):
    """Hard shadows with constant, slope-scaled and normal-offset bias (combinable)."""
    return comparison_visibility(gb, sm, "single", constant_bias=constant_bias, slope_bias=slope_bias,
                                 slope_mode=slope_mode, max_bias=max_bias, normal_offset=normal_offset)


def pcf(gb, sm, kernel, size, radius, samples, rotate, seed, receiver_plane, constant_bias, slope_bias,
        slope_mode, max_bias, normal_offset):
    """Percentage-closer filtering: the mean of the depth *comparisons* over a kernel of texels."""
    taps = None
    if kernel == "poisson":
        taps = poisson_disk(samples, radius)
    elif kernel == "vogel":
        taps = vogel_disk(samples, radius)
    if kernel in ("poisson", "vogel") and radius == 0:
        kernel = "single"
    if kernel == "box" and size == 1:
        kernel = "single"
    return comparison_visibility(gb, sm, kernel, size=size, taps=taps, rotate=rotate, seed=seed,
                                 constant_bias=constant_bias, slope_bias=slope_bias, slope_mode=slope_mode,
                                 max_bias=max_bias, normal_offset=normal_offset, receiver_plane=receiver_plane)
