"""Percentage-closer soft shadows: blocker search, penumbra estimate, PCF of that width.

Works on the map's linear depth (world units along the light's view axis). The blocker
search region follows the light's size by similar triangles (or is fixed); the penumbra
width is ``(d_receiver - d_blocker) * w / d_blocker`` (angular form for directional lights);
the filter has the light's shape: a square grid for square lights, a Vogel disk for the
spherical point light.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from ...vocab.constants import DIRECTIONAL, POINT
from ...vocab.patterns import grid_taps, pixel_hash, vogel_disk
from ..lightspace import light_space, locate_texel, receiver_depth_at_tap
from .receiver import (bilinear_blend, bilinear_footprint, footprint_corner, footprint_on_face, plane_gradient,
                       receiver_at, surfaces)


class PcssSettings(NamedTuple):
    """light_width: world width (spot, point) or 2 tan(angle / 2) (directional); disk: the
    taps are a disk (point light) rather than a square grid; search_fixed/search_radius,
    max_search, max_filter: region half widths in texels; min_blocker_depth: the nearest
    linear depth in the map; blocker_bias, linear_bias: world units; normal_offset: texels."""

    light_width: float
    disk: bool
    search_fixed: bool
    search_radius: float
    max_search: float
    max_filter: float
    min_blocker_depth: float
    blocker_bias: float
    linear_bias: float
    use_plane: bool
    normal_offset: float
    rotate: bool
    seed: int


@njit(cache=True, inline="always")
def _behind(ltype, use_plane, z_receiver, inv_receiver, du, dv, ddu, ddv, stored, bias):
    """Is the receiver (plane) at a tap offset (du, dv) texels farther than ``stored`` + ``bias``?

    Linear depths, world units. With the receiver plane, 1/z (perspective) or z (orthographic)
    is affine in the offset; the test z > stored + bias is made as inv_z * (stored + bias) < 1
    so that no tap divides.
    """
    s = np.float64(stored) + bias  # +inf for an empty texel: never in front of the receiver
    if not use_plane:
        return z_receiver > s
    if ltype == DIRECTIONAL:
        return z_receiver + du * ddu + dv * ddv > s
    inv = inv_receiver + du * ddu + dv * ddv
    if inv <= 0.0:
        return s < np.inf  # the tap's ray misses the plane: the receiver is "at infinity"
    return inv * s < 1.0


@njit(cache=True, inline="always")
def _blocker_depth(linear_map, light, r, settings, taps, search, ca, sa, ddu, ddv):
    """Mean linear depth of the blockers found by ``taps`` over a region of half width
    ``search`` texels (rotated by (ca, sa)); 0 blockers -> (0.0, 0)."""
    blocker_sum = 0.0
    blocker_count = 0
    for k in range(taps.shape[0]):
        tu = r.u + search * (taps[k, 0] * ca - taps[k, 1] * sa)
        tv = r.v + search * (taps[k, 0] * sa + taps[k, 1] * ca)
        if search == 0.0 and k > 0:
            break  # a zero-size region is one texel
        tap_face, t_row, t_col, tok = locate_texel(light, r.face, tu, tv)
        if not tok:
            continue
        stored = np.float64(linear_map[tap_face, t_row, t_col])
        if tap_face != r.face:
            zr = receiver_depth_at_tap(light, r.face, tu, tv, tap_face, r.q, r.n, settings.use_plane, True)
            blocker = zr == zr and stored < zr - settings.blocker_bias
        else:
            blocker = _behind(light.ltype, settings.use_plane, r.linear, 1.0 / r.linear, t_col + 0.5 - r.u,
                              t_row + 0.5 - r.v, ddu, ddv, stored, settings.blocker_bias)
        if blocker:
            blocker_sum += stored
            blocker_count += 1
    return blocker_sum, blocker_count


@njit(cache=True, inline="always")
def _filter_tap(linear_map, light, r, settings, tu, tv, inv_receiver, ddu, ddv):
    """Bilinearly weighted comparisons of the 2 x 2 texels around (tu, tv): a smooth
    estimate of the lit fraction at one filter tap."""
    iu, iv, fu, fv = bilinear_footprint(tu, tv)
    ltype, use_plane, bias = light.ltype, settings.use_plane, settings.linear_bias
    if footprint_on_face(iu, iv, light.resolution):
        # All four texels on the face: fetch them directly.
        c0, r0 = int(iu), int(iv)
        du0, dv0 = iu + 0.5 - r.u, iv + 0.5 - r.v
        face = r.face
        l00 = 0.0 if _behind(ltype, use_plane, r.linear, inv_receiver, du0, dv0, ddu, ddv,
                             linear_map[face, r0, c0], bias) else 1.0
        l10 = 0.0 if _behind(ltype, use_plane, r.linear, inv_receiver, du0 + 1.0, dv0, ddu, ddv,
                             linear_map[face, r0, c0 + 1], bias) else 1.0
        l01 = 0.0 if _behind(ltype, use_plane, r.linear, inv_receiver, du0, dv0 + 1.0, ddu, ddv,
                             linear_map[face, r0 + 1, c0], bias) else 1.0
        l11 = 0.0 if _behind(ltype, use_plane, r.linear, inv_receiver, du0 + 1.0, dv0 + 1.0, ddu, ddv,
                             linear_map[face, r0 + 1, c0 + 1], bias) else 1.0
        return bilinear_blend(l00, l10, l01, l11, fu, fv)
    tap = 0.0
    for corner in range(4):
        cu, cv, weight = footprint_corner(corner, iu, iv, fu, fv)
        if weight == 0.0:
            continue
        tap_face, t_row, t_col, tok = locate_texel(light, r.face, cu, cv)
        lit = 1.0
        if tok:
            if tap_face != r.face:
                zr = receiver_depth_at_tap(light, r.face, cu, cv, tap_face, r.q, r.n, use_plane, True)
                if zr == zr and zr - bias > np.float64(linear_map[tap_face, t_row, t_col]):
                    lit = 0.0
            elif _behind(ltype, use_plane, r.linear, inv_receiver, cu - r.u, cv - r.v, ddu, ddv,
                         linear_map[r.face, t_row, t_col], bias):
                lit = 0.0
        tap += weight * lit
    return tap


@njit(cache=True, parallel=True)
def _pcss_kernel(surf, light, linear_map, blocker_taps, filter_taps, settings, out):
    """PCSS visibility of every pixel into ``out`` (see the module docstring and PcssSettings)."""
    height, width = surf.mask.shape
    for row in prange(height):
        for col in range(width):
            r = receiver_at(surf, light, row, col, settings.normal_offset)
            if not r.inside:
                out[row, col] = 1.0
                continue
            z_receiver = r.linear
            # Per-pixel decorrelation: rotate a disk pattern; shift a square grid within one
            # stratum (a rotated square would no longer match the square light).
            ca, sa, su, sv = 1.0, 0.0, 0.0, 0.0
            if settings.rotate:
                h1 = pixel_hash(row, col, settings.seed)
                if settings.disk:
                    ca, sa = math.cos(2.0 * math.pi * h1), math.sin(2.0 * math.pi * h1)
                else:
                    h2 = pixel_hash(col, row, settings.seed + 1)
                    su = (h1 - 0.5) * 2.0 / math.sqrt(filter_taps.shape[0])
                    sv = (h2 - 0.5) * 2.0 / math.sqrt(filter_taps.shape[0])
            # Texels per world unit at linear depth z: perspective maps shrink with distance.
            if light.ltype == DIRECTIONAL:
                texels_per_world_at_receiver = 1.0 / light.texel_factor
            else:
                texels_per_world_at_receiver = 1.0 / (light.texel_factor * z_receiver)
            ddu, ddv = 0.0, 0.0
            if settings.use_plane:
                ddu, ddv = plane_gradient(light, r, True)
            # (1) Blocker search over the region through which the receiver sees the light.
            if settings.search_fixed:
                search = settings.search_radius
            elif light.ltype == DIRECTIONAL:
                search = (z_receiver - settings.min_blocker_depth) * settings.light_width * 0.5 \
                    * texels_per_world_at_receiver
            else:
                zb = max(settings.min_blocker_depth, light.near)
                search = 0.5 * settings.light_width * (z_receiver - zb) / zb * texels_per_world_at_receiver
            search = min(max(search, 0.0), settings.max_search)
            blocker_sum, blocker_count = _blocker_depth(linear_map, light, r, settings, blocker_taps, search, ca, sa,
                                                        ddu, ddv)
            if blocker_count == 0:
                out[row, col] = 1.0  # no blockers: fully lit
                continue
            blocker_depth = blocker_sum / blocker_count
            # (2) Penumbra width on the receiver (world units), by similar triangles.
            if light.ltype == DIRECTIONAL:
                penumbra_width = (z_receiver - blocker_depth) * settings.light_width
            else:
                penumbra_width = (z_receiver - blocker_depth) * settings.light_width / blocker_depth
            # (3) PCF over the penumbra projected into the map: a square (or disk) the light's shape.
            radius = min(0.5 * penumbra_width * texels_per_world_at_receiver, settings.max_filter)
            if radius <= 0.0:
                # A point light: the plain comparison with the receiver's own texel.
                tap_face, t_row, t_col, tok = locate_texel(light, r.face, r.u, r.v)
                lit = 1.0
                if tok and z_receiver - settings.linear_bias > np.float64(linear_map[tap_face, t_row, t_col]):
                    lit = 0.0
                out[row, col] = lit
                continue
            acc = 0.0
            inv_receiver = 1.0 / z_receiver
            for k in range(filter_taps.shape[0]):
                fu_ = filter_taps[k, 0] + su
                fv_ = filter_taps[k, 1] + sv
                tu = r.u + radius * (fu_ * ca - fv_ * sa)
                tv = r.v + radius * (fu_ * sa + fv_ * ca)
                acc += _filter_tap(linear_map, light, r, settings, tu, tv, inv_receiver, ddu, ddv)
            out[row, col] = acc / filter_taps.shape[0]


@njit(cache=True, parallel=True)
def _nearest_depth(linear_map):
    """The smallest finite linear depth of all faces (+inf if the map is empty)."""
    faces, n, _ = linear_map.shape
    row_min = np.full(faces * n, np.inf)
    for fr in prange(faces * n):
        f, r = fr // n, fr % n
        m = np.inf
        for c in range(n):
            z = linear_map[f, r, c]
            if z < m:
                m = z
        row_min[fr] = m
    return row_min.min()


def pcss(gb, sm, light_size, blocker_samples, filter_samples, search, search_radius, max_search_radius,
         max_filter_radius, blocker_bias, receiver_plane, normal_offset, linear_bias, rotate, seed):
    """Percentage-closer soft shadows (parameters as TECHNIQUE_PARAMS['pcss'])."""
    light = light_space(sm)
    if light_size is None:
        light_size = sm.angular_size_deg if light.ltype == DIRECTIONAL else sm.size
    if light.ltype == DIRECTIONAL:
        # Angular form: the penumbra grows by 2 tan(theta/2) per unit of blocker-receiver distance.
        light_width = 2.0 * math.tan(math.radians(light_size) / 2.0)
    else:
        light_width = float(light_size)
    nearest = _nearest_depth(sm.linear_depth)
    min_blocker_depth = float(nearest) if np.isfinite(nearest) else sm.near
    if light.ltype == POINT:
        blocker_taps, filter_taps = vogel_disk(blocker_samples), vogel_disk(filter_samples)
    else:
        blocker_taps, filter_taps = grid_taps(blocker_samples, inclusive=True), grid_taps(filter_samples)
    settings = PcssSettings(light_width, light.ltype == POINT, search == "fixed", float(search_radius),
                            float(max_search_radius), float(max_filter_radius), min_blocker_depth,
                            float(blocker_bias), float(linear_bias), bool(receiver_plane), float(normal_offset),
                            bool(rotate), int(seed))
    out = np.empty(gb.mask.shape, dtype=np.float32)
    _pcss_kernel(surfaces(gb), light, sm.linear_depth, blocker_taps, filter_taps, settings, out)
    return out
