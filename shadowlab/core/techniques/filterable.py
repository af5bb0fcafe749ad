"""Filterable shadow maps: VSM (Chebyshev bound on blurred depth moments) and ESM (blurred exp(c z)).

The map's linear depth is normalised to t = (z - near) / (far - near) in [0, 1] (empty
texels 1), warped (z, z^2 for VSM; exp(c (z - 1)) for ESM), blurred by a separable box or
Gaussian prefilter, and fetched bilinearly at the receiver.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from ...vocab.constants import LIGHT_TYPE_CODES, POINT
from ..lightspace import light_space, locate_texel
from ..parallel import run_items
from .receiver import (bilinear_blend, bilinear_footprint, flat_surfaces, footprint_corner, footprint_on_face,
                       linear_receiver_row, one_face_linear_receivers, receiver_at, surfaces)
from .rows import cold_function, device_function, row_function

VSM, ESM = 0, 1
# Channel indices as int64, not literals (a literal argument compiles its own specialisation).
CHANNEL_0, CHANNEL_1, CHANNEL_2, CHANNEL_3 = (np.int64(c) for c in range(4))


class FilterableSettings(NamedTuple):
    """method: VSM or ESM; min_variance (normalised depth^2) and bleed (light-bleed reduction
    in [0, 1)) of VSM; exponent c of ESM."""

    method: int
    min_variance: float
    bleed: float
    exponent: float


@row_function
def _blur_line(src, dst, weights, axis, fi):
    """Row ``fi % n`` of face ``fi // n`` (``fi`` int64) of :func:`_blur_axis`."""
    n = src.shape[1]
    f, i = fi // n, fi % n
    half = weights.shape[0] // 2
    if axis == 2:
        for j in range(n):
            acc = 0.0
            for k in range(weights.shape[0]):
                acc += weights[k] * src[f, i, min(max(j + k - half, 0), n - 1)]
            dst[f, i, j] = acc
    else:
        for j in range(n):
            dst[f, i, j] = 0.0
        for k in range(weights.shape[0]):
            o = min(max(i + k - half, 0), n - 1)
            w = weights[k]
            for j in range(n):
                dst[f, i, j] += w * src[f, o, j]


@njit(cache=True, nogil=True, _nrt=False)
def _blur_axis(src, dst, weights, axis, line_lo, line_hi):
    """Separable 1D filter of lines [line_lo, line_hi) (line = face * R + row) of every face along
    ``axis`` (2 = columns, 1 = rows), edge-clamped, by :func:`_blur_line`.

    Both passes walk memory contiguously: along a row for axis 2; for axis 1, whole source
    rows are weighted into each destination row.
    """
    for fi in range(line_lo, line_hi):
        _blur_line(src, dst, weights, axis, fi)


def prefilter(maps: np.ndarray, width: int, shape: str) -> np.ndarray:
    """Blur (F, R, R) maps with a separable box or Gaussian (sigma = width / 6) of odd ``width``."""
    if width <= 1:
        return maps.astype(np.float64)
    k = np.arange(width) - width // 2
    weights = np.ones(width) if shape == "box" else np.exp(-0.5 * (k / (width / 6.0)) ** 2)
    weights = weights / weights.sum()
    src = np.ascontiguousarray(maps, dtype=np.float64)
    tmp = np.empty_like(src)
    out = np.empty_like(src)
    lines = src.shape[0] * src.shape[1]
    run_items(_blur_axis, lines, src, tmp, weights, 2)
    run_items(_blur_axis, lines, tmp, out, weights, 1)
    return out


def normalized_depth(sm) -> np.ndarray:
    """Linear light depth mapped to [0, 1] by (z - near) / (far - near); empty texels = 1."""
    z = (sm.linear_depth.astype(np.float64) - sm.near) / (sm.far - sm.near)
    return np.where(np.isfinite(z), np.clip(z, 0.0, 1.0), 1.0)


@cold_function
def _bilinear_across_faces(maps, light, face, iu, iv, fu, fv, channel):
    """Bilinear fetch of a footprint that leaves the face: edge-clamped off a spot/directional
    map, continued on the neighbouring face of a cube map."""
    acc = 0.0
    total = 0.0
    resolution = light.resolution
    for corner in range(4):
        cu, cv, w = footprint_corner(corner, iu, iv, fu, fv)
        f, r, c, ok = locate_texel(light, face, cu, cv)
        if not ok:
            # Off a spot/directional map: clamp to the edge texel.
            f, r, c = face, min(max(int(cv), 0), resolution - 1), min(max(int(cu), 0), resolution - 1)
        acc += w * maps[channel, f, r, c]
        total += w
    return acc / total


@njit(cache=True, inline="always")
def _bilinear(maps, light, face, u, v, channel):
    """Bilinear fetch of channel ``channel`` (int64) of (C, F, R, R) maps at map position (u, v)."""
    iu, iv, fu, fv = bilinear_footprint(u, v)
    if footprint_on_face(iu, iv, light.resolution):
        c0, r0 = int(iu), int(iv)
        return bilinear_blend(maps[channel, face, r0, c0], maps[channel, face, r0, c0 + 1],
                              maps[channel, face, r0 + 1, c0], maps[channel, face, r0 + 1, c0 + 1], fu, fv)
    return _bilinear_across_faces(maps, light, face, iu, iv, fu, fv, channel)


# The fetch every filterable kernel shares (the moment family's too).
bilinear_fetch = _bilinear


@njit(cache=True)
def chebyshev_upper_bound(mean, second, t, min_variance, bleed):
    """One-sided Chebyshev bound P(z >= t) <= s^2 / (s^2 + (t - mean)^2) for t > mean (else 1),
    s^2 = max(second - mean^2, min_variance), then the light-bleeding reduction by ``bleed``."""
    if t <= mean:
        return 1.0
    variance = max(second - mean * mean, min_variance)
    delta = t - mean
    p = variance / (variance + delta * delta)
    return min(max((p - bleed) / (1.0 - bleed), 0.0), 1.0)


@njit(cache=True, inline="always")
def _esm_visibility(settings, t, e):
    """ESM visibility at normalised depth ``t``: the map stores e = exp(c (z_occ - 1)), so
    vis = exp(c (z_occ - t)), clamped to 1."""
    return min(e * math.exp(settings.exponent * (1.0 - t)), 1.0)


@row_function
def _filterable_row(surf, light, maps, settings, row, out):
    """VSM or ESM visibility of pixel row ``row`` (int64) into ``out[row]``."""
    width = surf.mask.shape[1]
    near, far = light.near, light.far
    for col in range(width):
        r = receiver_at(surf, light, row, col, 0.0)
        if not r.inside:
            out[row, col] = 1.0
            continue
        t = min(max((r.linear - near) / (far - near), 0.0), 1.0)
        if settings.method == VSM:
            vis = chebyshev_upper_bound(_bilinear(maps, light, r.face, r.u, r.v, CHANNEL_0),
                                        _bilinear(maps, light, r.face, r.u, r.v, CHANNEL_1), t, settings.min_variance,
                                        settings.bleed)
        else:
            vis = _esm_visibility(settings, t, _bilinear(maps, light, r.face, r.u, r.v, CHANNEL_0))
        out[row, col] = vis


@njit(cache=True, nogil=True, _nrt=False)
def _filterable_kernel(surf, light, maps, settings, out, row_lo, row_hi):
    """VSM or ESM visibility of rows [row_lo, row_hi) from the prefiltered (C, F, R, R) ``maps``,
    by :func:`_filterable_row` (shadowlab.core.techniques.rows)."""
    for row in range(row_lo, row_hi):
        _filterable_row(surf, light, maps, settings, row, out)


@device_function
def one_face_bilinear(texels, channel, resolution, u, v):
    """:func:`_bilinear` on a one-face light's map, ``texels`` (C, R R) its channels raveled:
    a footprint partly off the map takes each corner's nearest edge texel, as
    :func:`_bilinear_across_faces` does there, with the same weights in the same order."""
    iu, iv, fu, fv = bilinear_footprint(u, v)
    if footprint_on_face(iu, iv, resolution):
        t = int(iv) * resolution + int(iu)
        return bilinear_blend(texels[channel, t], texels[channel, t + 1], texels[channel, t + resolution],
                              texels[channel, t + resolution + 1], fu, fv)
    acc = 0.0
    total = 0.0
    for corner in range(4):
        cu, cv, w = footprint_corner(corner, iu, iv, fu, fv)
        acc += w * texels[channel, min(max(int(cv), 0), resolution - 1) * resolution +
                          min(max(int(cu), 0), resolution - 1)]
        total += w
    return acc / total


@row_function
def _one_face_filterable_row(texels, rec, settings, near, far, resolution, row, out):
    """:func:`_filterable_row` of a one-face light from the row's receivers ``rec``
    (:class:`~.receiver.LinearReceiverRow`) and the maps' channels raveled (``texels``)."""
    for col in range(out.shape[1]):
        if not rec.inside[col]:
            out[row, col] = 1.0
            continue
        u, v = rec.u[col], rec.v[col]
        t = min(max((rec.linear[col] - near) / (far - near), 0.0), 1.0)
        if settings.method == VSM:
            vis = chebyshev_upper_bound(one_face_bilinear(texels, CHANNEL_0, resolution, u, v),
                                        one_face_bilinear(texels, CHANNEL_1, resolution, u, v), t,
                                        settings.min_variance, settings.bleed)
        else:
            vis = _esm_visibility(settings, t, one_face_bilinear(texels, CHANNEL_0, resolution, u, v))
        out[row, col] = vis


@njit(cache=True, nogil=True, _nrt=False)
def _one_face_filterable_rows(flat, light, texels, settings, out, row_lo, row_hi, rec):
    """:func:`_one_face_filterable_kernel` over rows [row_lo, row_hi) with its scratch."""
    for row in range(row_lo, row_hi):
        one_face_linear_receivers(flat, light, row, rec)
        _one_face_filterable_row(texels, rec, settings, light.near, light.far, light.resolution, row, out)


@njit(cache=True, nogil=True)
def _one_face_filterable_kernel(surf, light, maps, settings, out, row_lo, row_hi):
    """:func:`_filterable_kernel` for a light with one face (spot, directional): a row's
    receivers first, vectorised (receiver.one_face_linear_receivers), then their fetches. It
    compiles none of the cube-face crossing the per-pixel kernel carries."""
    _one_face_filterable_rows(flat_surfaces(surf), light, maps.reshape(maps.shape[0], maps.shape[2] * maps.shape[3]),
                              settings, out, row_lo, row_hi, linear_receiver_row(out.shape[1]))


def filterable_visibility(gb, sm, maps, settings: FilterableSettings) -> np.ndarray:
    """(H, W) float32 visibility from prefiltered (C, F, R, R) float64 ``maps``."""
    out = np.empty(gb.mask.shape, dtype=np.float32)
    kernel = _filterable_kernel if LIGHT_TYPE_CODES[sm.light_type] == POINT else _one_face_filterable_kernel
    run_items(kernel, out.shape[0], surfaces(gb), light_space(sm), np.ascontiguousarray(maps), settings, out)
    return out


def vsm(gb, sm, blur, filter, min_variance, light_bleed_reduction):
    """Variance shadow maps: Chebyshev's upper bound on the lit fraction from blurred depth moments."""
    z = normalized_depth(sm)
    moments = np.stack([prefilter(z, blur, filter), prefilter(z * z, blur, filter)])
    return filterable_visibility(gb, sm, moments, FilterableSettings(VSM, float(min_variance),
                                                                     float(light_bleed_reduction), 0.0))


def esm(gb, sm, blur, filter, exponent):
    """Exponential shadow maps: a blurred exp(c * z) map, visibility exp(-c (d - z)) clamped."""
    z = normalized_depth(sm)
    # exp(c (z - 1)) <= 1 stays finite for any exponent; the kernel scales by exp(c (1 - t)).
    warped = prefilter(np.exp(exponent * (z - 1.0)), blur, filter)
    return filterable_visibility(gb, sm, warped[None], FilterableSettings(ESM, 0.0, 0.0, float(exponent)))
