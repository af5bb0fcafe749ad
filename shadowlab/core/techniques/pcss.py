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
from numba import njit

from ...vocab.constants import DIRECTIONAL, POINT
from ...vocab.patterns import grid_taps, pixel_hash, vogel_disk
from ..lightspace import light_space, locate_texel, receiver_depth_at_tap
from ..parallel import run_items
from .pyramid import depth_pyramid, region_bounds
from .receiver import (bilinear_blend, bilinear_footprint, footprint_corner, footprint_on_face, plane_gradient,
                       receiver_at, surfaces)


# How the kernels are split (issue 15: the first use compiled for a minute). Numba re-translates
# and re-types an inline="always" function at every call site; so each kernel is a loop over a
# range of rows (run on threads by parallel.run_items) calling a row function, a square light's
# kernel is apart from a point light's (each compiles only its own
# taps), the steps every pixel takes are inlined into the row once each, and the rest are
# device functions, compiled once and called (LLVM inlines the small ones into their loops).
# A device function is compiled only as part of the kernels, without the CPython and C wrappers
# a callee never uses (unboxing these records was ~0.2 s of compile time per function): never
# call one from Python, that crashes. The row and the device functions with array arguments run
# without reference counting (``_nrt=False``: they neither allocate nor keep an array), which
# would otherwise be atomic operations on every array of every record argument, per pixel.
_device = njit(cache=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)
_device_arrays = njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)


class PcssSettings(NamedTuple):
    """light_width: world width (spot, point) or 2 tan(angle / 2) (directional); disk: the
    taps are a disk (point light) rather than a square grid; search_fixed/search_radius,
    max_search, max_filter: region half widths in texels; min_blocker_depth: the nearest
    linear depth in the map; blocker_bias, linear_bias: world units; normal_offset: texels;
    blocker_reach, filter_reach: how far a tap pattern reaches from its centre, in units of
    the region's half width (per axis for a grid, the largest radius for a disk)."""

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
    blocker_reach: float
    filter_reach: float


@_device
def _behind(ltype, use_plane, z_receiver, inv_receiver, du, dv, ddu, ddv, stored, bias):
    """Is the receiver (plane) at a tap offset (du, dv) texels farther than ``stored`` + ``bias``?

    Linear depths, world units (``stored``: float64). With the receiver plane, 1/z
    (perspective) or z (orthographic) is affine in the offset; the test z > stored + bias is
    made as inv_z * (stored + bias) < 1 so that no tap divides.
    """
    s = stored + bias  # +inf for an empty texel: never in front of the receiver
    if not use_plane:
        return z_receiver > s
    if ltype == DIRECTIONAL:
        return z_receiver + du * ddu + dv * ddv > s
    inv = inv_receiver + du * ddu + dv * ddv
    if inv <= 0.0:
        return s < np.inf  # the tap's ray misses the plane: the receiver is "at infinity"
    return inv * s < 1.0


@_device
def _lit(use_plane, directional, z_receiver, plane, stored, bias):
    """1.0 unless the receiver (its plane's 1/z or z = ``plane`` at the texel) is behind
    ``stored`` + ``bias`` (float64): :func:`_behind` with the plane term formed by the caller."""
    s = stored + bias
    if not use_plane:
        return 0.0 if z_receiver > s else 1.0
    if directional:
        return 0.0 if plane > s else 1.0
    if plane <= 0.0:
        return 0.0 if s < np.inf else 1.0
    return 0.0 if plane * s < 1.0 else 1.0


@njit(cache=True, inline="always")
def _pixel_start(surf, light, settings, row, col, n_filter):
    """The per-pixel steps before the blocker search: (receiver, ca, sa, su, sv, texels per
    world unit at the receiver, ddu, ddv, search half width in texels); only the receiver
    when it is not ``inside`` (lit)."""
    r = receiver_at(surf, light, row, col, settings.normal_offset)
    if not r.inside:
        return r, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    z_receiver = r.linear
    # Per-pixel decorrelation: rotate a disk pattern; shift a square grid within one
    # stratum (a rotated square would no longer match the square light).
    ca, sa, su, sv = 1.0, 0.0, 0.0, 0.0
    if settings.rotate:
        h1 = _hash(row, col, settings.seed)
        if settings.disk:
            ca, sa = math.cos(2.0 * math.pi * h1), math.sin(2.0 * math.pi * h1)
        else:
            h2 = _hash(col, row, settings.seed + 1)
            su = (h1 - 0.5) * 2.0 / math.sqrt(n_filter)
            sv = (h2 - 0.5) * 2.0 / math.sqrt(n_filter)
    # Texels per world unit at linear depth z: perspective maps shrink with distance.
    directional = light.ltype == DIRECTIONAL
    texels_per_world_at_receiver = 1.0 / light.texel_factor if directional else \
        1.0 / (light.texel_factor * z_receiver)
    ddu, ddv = 0.0, 0.0
    if settings.use_plane:
        ddu, ddv = plane_gradient(light, r, True)
    search = _search_radius(settings, directional, light.near, z_receiver, texels_per_world_at_receiver)
    return r, ca, sa, su, sv, texels_per_world_at_receiver, ddu, ddv, search


@_device
def _hash(row, col, seed):
    """:func:`pixel_hash` (int64 arguments), compiled once for both of its call sites."""
    return pixel_hash(row, col, seed)


@_device
def _search_radius(settings, directional, near, z_receiver, texels_per_world_at_receiver):
    """(1) The blocker search's half width in texels: the region through which the receiver
    sees the light (similar triangles from the nearest blocker depth), or fixed; clamped."""
    if settings.search_fixed:
        search = settings.search_radius
    elif directional:
        search = (z_receiver - settings.min_blocker_depth) * settings.light_width * 0.5 \
            * texels_per_world_at_receiver
    else:
        zb = max(settings.min_blocker_depth, near)
        search = 0.5 * settings.light_width * (z_receiver - zb) / zb * texels_per_world_at_receiver
    return min(max(search, 0.0), settings.max_search)


@_device
def _filter_radius(settings, directional, z_receiver, blocker_depth, texels_per_world_at_receiver):
    """(2) The filter's half width in texels: the penumbra width on the receiver (world
    units, by similar triangles from the mean blocker depth) projected into the map."""
    if directional:
        penumbra_width = (z_receiver - blocker_depth) * settings.light_width
    else:
        penumbra_width = (z_receiver - blocker_depth) * settings.light_width / blocker_depth
    return min(0.5 * penumbra_width * texels_per_world_at_receiver, settings.max_filter)


@njit(cache=True, inline="always")
def _blocker_depth(linear_map, light, r, settings, taps, search, ca, sa, ddu, ddv):
    """Sum and count of the blockers' linear depths found by the (N, 2) ``taps`` over a region
    of half width ``search`` texels (rotated by (ca, sa)); 0 blockers -> (0.0, 0)."""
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
def _grid_blocker_depth(linear_map, light, r, settings, axis, search, ddu, ddv, cols, rows, terms_u, terms_v):
    """:func:`_blocker_depth` of an unrotated n x n grid (a square light): tap k = j * n + i sits
    at (u + search * axis[i], v + search * axis[j]), so its texel column and the receiver
    plane's u term are found once per column, its row and v term once per row; the taps are
    then tested and summed in _blocker_depth's order with the same operations (the plane's
    1/z is (1/z + du * ddu) + dv * ddv there too), so the result is the same bits."""
    res, face, bias, use_plane = light.resolution, r.face, settings.blocker_bias, settings.use_plane
    directional = light.ltype == DIRECTIONAL
    base = r.linear if directional else 1.0 / r.linear
    n = 1 if search == 0.0 else axis.shape[0]  # a zero-size region is one texel (tap 0)
    for i in range(n):
        tu = r.u + search * axis[i]
        tv = r.v + search * axis[i]
        cols[i] = int(tu) if 0.0 <= tu < res else -1  # off a spot/directional map: never a blocker
        rows[i] = int(tv) if 0.0 <= tv < res else -1
        terms_u[0, i] = base + (cols[i] + 0.5 - r.u) * ddu
        terms_v[0, i] = (rows[i] + 0.5 - r.v) * ddv
    blocker_sum = 0.0
    blocker_count = 0
    for j in range(n):
        if rows[j] < 0:
            continue
        for i in range(n):
            if cols[i] < 0:
                continue
            stored = np.float64(linear_map[face, rows[j], cols[i]])
            s = stored + bias
            if not use_plane:
                blocker = r.linear > s
            elif directional:
                blocker = terms_u[0, i] + terms_v[0, j] > s
            else:
                inv = terms_u[0, i] + terms_v[0, j]
                blocker = s < np.inf if inv <= 0.0 else inv * s < 1.0
            if blocker:
                blocker_sum += stored
                blocker_count += 1
    return blocker_sum, blocker_count


@_device
def _tap_columns(centre, reach):
    """First and last lower texel index (floor(t - 0.5)) of a bilinear footprint of a tap
    within ``reach`` texels of ``centre``, with one texel of margin each side for rounding."""
    return int(math.floor(centre - reach - 0.5)) - 1, int(math.floor(centre + reach - 0.5)) + 1


@_device_arrays
def _all_behind_in(linear_map, pyramid, light, r, settings, reach, inv_receiver, ddu, ddv):
    """True when every texel of every filter tap's bilinear footprint is in front of the
    receiver (each comparison 0, so the filter's sum is exactly 0), by the pyramid's maximum
    over the texels the footprints can cover, with the footprint's offsets (iu + 0.5 - u,
    then + 1) formed as :func:`_filter_tap` forms them."""
    res = light.resolution
    c0, c1 = _tap_columns(r.u, reach)
    r0, r1 = _tap_columns(r.v, reach)
    if c0 < 0 or r0 < 0 or c1 + 1 >= res or r1 + 1 >= res:
        return False  # a footprint off the face: lit, or another face's texels
    _, hi = region_bounds(linear_map, pyramid, r.face, c0, r0, c1 + 1, r1 + 1)
    if not hi < np.inf:
        return False  # an empty (or NaN) texel is lit
    s = np.float64(hi) + settings.linear_bias
    if not settings.use_plane:
        return r.linear > s
    du_lo, du_hi = c0 + 0.5 - r.u, (c1 + 0.5 - r.u) + 1.0
    dv_lo, dv_hi = r0 + 0.5 - r.v, (r1 + 0.5 - r.v) + 1.0
    if light.ltype == DIRECTIONAL:
        z_lo = r.linear + min(du_lo * ddu, du_hi * ddu) + min(dv_lo * ddv, dv_hi * ddv)
        return z_lo > s
    inv_hi = inv_receiver + max(du_lo * ddu, du_hi * ddu) + max(dv_lo * ddv, dv_hi * ddv)
    return inv_hi <= 0.0 or inv_hi * s < 1.0


@njit(cache=True, inline="always")
def _on_face_tap(linear_map, r, ltype, use_plane, bias, iu, iv, fu, fv, inv_receiver, ddu, ddv):
    """:func:`_filter_tap` of a footprint (iu, iv, fu, fv) whose 4 texels are on the face:
    fetched directly."""
    c0, r0 = int(iu), int(iv)
    du0, dv0 = iu + 0.5 - r.u, iv + 0.5 - r.v
    face = r.face
    l00 = 0.0 if _behind(ltype, use_plane, r.linear, inv_receiver, du0, dv0, ddu, ddv,
                         np.float64(linear_map[face, r0, c0]), bias) else 1.0
    l10 = 0.0 if _behind(ltype, use_plane, r.linear, inv_receiver, du0 + 1.0, dv0, ddu, ddv,
                         np.float64(linear_map[face, r0, c0 + 1]), bias) else 1.0
    l01 = 0.0 if _behind(ltype, use_plane, r.linear, inv_receiver, du0, dv0 + 1.0, ddu, ddv,
                         np.float64(linear_map[face, r0 + 1, c0]), bias) else 1.0
    l11 = 0.0 if _behind(ltype, use_plane, r.linear, inv_receiver, du0 + 1.0, dv0 + 1.0, ddu, ddv,
                         np.float64(linear_map[face, r0 + 1, c0 + 1]), bias) else 1.0
    return _blend(l00, l10, l01, l11, fu, fv)


@_device
def _blend(c00, c10, c01, c11, fu, fv):
    """:func:`bilinear_blend`, compiled once for the filters' call sites."""
    return bilinear_blend(c00, c10, c01, c11, fu, fv)


@_device_arrays
def _filter_tap(linear_map, light, r, settings, tu, tv, inv_receiver, ddu, ddv):
    """Bilinearly weighted comparisons of the 2 x 2 texels around (tu, tv): a smooth
    estimate of the lit fraction at one filter tap. Called where a footprint may leave the
    face (the filters take on-face footprints inline)."""
    iu, iv, fu, fv = bilinear_footprint(tu, tv)
    ltype, use_plane, bias = light.ltype, settings.use_plane, settings.linear_bias
    if footprint_on_face(iu, iv, light.resolution):
        return _on_face_tap(linear_map, r, ltype, use_plane, bias, iu, iv, fu, fv, inv_receiver, ddu, ddv)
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
                         np.float64(linear_map[r.face, t_row, t_col]), bias):
                lit = 0.0
        tap += weight * lit
    return tap


@_device_arrays
def _disk_filter(linear_map, light, r, settings, filter_taps, su, sv, ca, sa, radius, inv_receiver, ddu, ddv):
    """The sum of :func:`_filter_tap` over the (N, 2) disk taps, shifted by (su, sv), rotated
    by (ca, sa) and scaled by ``radius`` texels about the receiver's (u, v)."""
    ltype, use_plane, bias, res = light.ltype, settings.use_plane, settings.linear_bias, light.resolution
    acc = 0.0
    for k in range(filter_taps.shape[0]):
        fu_ = filter_taps[k, 0] + su
        fv_ = filter_taps[k, 1] + sv
        tu = r.u + radius * (fu_ * ca - fv_ * sa)
        tv = r.v + radius * (fu_ * sa + fv_ * ca)
        iu, iv, fu, fv = _footprint(tu, tv)
        if _on_face(iu, iv, res):
            acc += _on_face_tap(linear_map, r, ltype, use_plane, bias, iu, iv, fu, fv, inv_receiver, ddu, ddv)
        else:
            acc += _filter_tap(linear_map, light, r, settings, tu, tv, inv_receiver, ddu, ddv)
    return acc


@_device
def _footprint(u, v):
    """:func:`bilinear_footprint`, compiled once."""
    return bilinear_footprint(u, v)


@_device
def _on_face(iu, iv, resolution):
    """:func:`footprint_on_face`, compiled once."""
    return footprint_on_face(iu, iv, resolution)


@_device_arrays
def _edge_tap(linear_map, r, ltype, use_plane, bias, res, tu, tv, inv_receiver, ddu, ddv):
    """:func:`_filter_tap` of a spot or directional light's tap at (tu, tv) whose footprint
    has texels off the map: those are lit (never another face's), the others compared."""
    iu, iv, fu, fv = bilinear_footprint(tu, tv)
    tap = 0.0
    for corner in range(4):
        cu, cv, weight = footprint_corner(corner, iu, iv, fu, fv)
        if weight == 0.0:
            continue
        lit = 1.0
        if 0.0 <= cu < res and 0.0 <= cv < res and _behind(ltype, use_plane, r.linear, inv_receiver, cu - r.u,
                                                           cv - r.v, ddu, ddv,
                                                           np.float64(linear_map[r.face, int(cv), int(cu)]), bias):
            lit = 0.0
        tap += weight * lit
    return tap


@_device_arrays
def _grid_filter(linear_map, light, r, settings, axis, su, sv, radius, inv_receiver, ddu, ddv, cols, rows, terms_u,
                 terms_v):
    """The sum of :func:`_filter_tap` over an unrotated n x n grid shifted by (su, sv): tap
    k = j * n + i is at (u + radius * (axis[i] + su), v + radius * (axis[j] + sv)), so its
    bilinear footprint's columns, weight and plane terms (offsets du, du + 1) are found once
    per column, rows likewise; a footprint on the face is compared and blended as
    _filter_tap does it, any other tap as _edge_tap. Same bits, tap order kept."""
    res, face, bias, use_plane = light.resolution, r.face, settings.linear_bias, settings.use_plane
    directional = light.ltype == DIRECTIONAL
    base = r.linear if directional else inv_receiver
    n = axis.shape[0]
    for i in range(n):
        for along_v in range(2):
            t = r.v + radius * (axis[i] + sv) if along_v else r.u + radius * (axis[i] + su)
            lower = math.floor(t - 0.5)
            index = int(lower)
            d0 = lower + 0.5 - (r.v if along_v else r.u)
            terms = terms_v if along_v else terms_u
            terms[0, i] = t
            terms[1, i] = (t - 0.5) - lower  # the bilinear weight of the upper texel
            if along_v:
                rows[i] = index if 0 <= index and index + 1 < res else -1
                terms[2, i], terms[3, i] = d0 * ddv, (d0 + 1.0) * ddv
            else:
                cols[i] = index if 0 <= index and index + 1 < res else -1
                terms[2, i], terms[3, i] = base + d0 * ddu, base + (d0 + 1.0) * ddu
    acc = 0.0
    for j in range(n):
        r0, fv = rows[j], terms_v[1, j]
        for i in range(n):
            c0 = cols[i]
            if c0 < 0 or r0 < 0:
                acc += _edge_tap(linear_map, r, light.ltype, use_plane, bias, res, terms_u[0, i], terms_v[0, j],
                                 inv_receiver, ddu, ddv)
                continue
            l00 = _lit(use_plane, directional, r.linear, terms_u[2, i] + terms_v[2, j],
                       np.float64(linear_map[face, r0, c0]), bias)
            l10 = _lit(use_plane, directional, r.linear, terms_u[3, i] + terms_v[2, j],
                       np.float64(linear_map[face, r0, c0 + 1]), bias)
            l01 = _lit(use_plane, directional, r.linear, terms_u[2, i] + terms_v[3, j],
                       np.float64(linear_map[face, r0 + 1, c0]), bias)
            l11 = _lit(use_plane, directional, r.linear, terms_u[3, i] + terms_v[3, j],
                       np.float64(linear_map[face, r0 + 1, c0 + 1]), bias)
            acc += _blend(l00, l10, l01, l11, terms_u[1, i], fv)
    return acc


@_device_arrays
def _own_texel(linear_map, light, r, settings):
    """A zero-width filter (a point light): the plain comparison with the receiver's own texel."""
    tap_face, t_row, t_col, tok = locate_texel(light, r.face, r.u, r.v)
    if tok and r.linear - settings.linear_bias > np.float64(linear_map[tap_face, t_row, t_col]):
        return 0.0
    return 1.0


@njit(cache=True, nogil=True, _nrt=False)
def _grid_kernel(surf, light, linear_map, pyramid, blocker_taps, filter_taps, axes, settings, out, cols, rows, terms_u,
                 terms_v, row_lo, row_hi):
    """PCSS visibility of rows [row_lo, row_hi) into ``out`` under a square light (:func:`_grid_row`);
    ``cols``, ``rows`` (H, n) int64 and ``terms_u``, ``terms_v`` (H, 4, n) float64: each row's
    scratch for the separable grids' per-column and per-row terms."""
    for row in range(row_lo, row_hi):
        _grid_row(surf, light, linear_map, pyramid, blocker_taps, filter_taps, axes, settings, row, out,
                  cols[row], rows[row], terms_u[row], terms_v[row])


@njit(cache=True, nogil=True, _nrt=False)
def _disk_kernel(surf, light, linear_map, pyramid, blocker_taps, filter_taps, axes, settings, out, row_lo, row_hi):
    """:func:`_grid_kernel` for a spherical (point) light's disks (:func:`_disk_row`): a
    kernel of its own, so that a square light's first use does not compile the disk's code."""
    for row in range(row_lo, row_hi):
        _disk_row(surf, light, linear_map, pyramid, blocker_taps, filter_taps, axes, settings, row, out)


@_device_arrays
def _grid_row(surf, light, linear_map, pyramid, blocker_taps, filter_taps, axes, settings, row, out, cols, rows, terms_u,
              terms_v):
    """PCSS visibility of row ``row`` of ``out`` under a square light: the tap grids are
    separable (``axes``: (2, n) the blocker and filter grids' coordinates along one axis;
    :func:`_grid_blocker_depth`, :func:`_grid_filter`). ``pyramid`` (the linear map's min /
    max pyramid) settles the umbra without its filter taps, with the result the taps would give."""
    n_filter = filter_taps.shape[0]
    blocker_axis = axes[0, :int(round(math.sqrt(blocker_taps.shape[0])))]
    filter_axis = axes[1, :int(round(math.sqrt(n_filter)))]
    directional = light.ltype == DIRECTIONAL
    for col in range(out.shape[1]):
        r, ca, sa, su, sv, tpw, ddu, ddv, search = _pixel_start(surf, light, settings, row, col, n_filter)
        if not r.inside:
            out[row, col] = 1.0
            continue
        blocker_sum, blocker_count = _grid_blocker_depth(linear_map, light, r, settings, blocker_axis, search, ddu,
                                                         ddv, cols, rows, terms_u, terms_v)
        if blocker_count == 0:
            out[row, col] = 1.0  # no blockers: fully lit
            continue
        # (3) PCF over the penumbra projected into the map: a square the light's shape.
        radius = _filter_radius(settings, directional, r.linear, blocker_sum / blocker_count, tpw)
        if radius <= 0.0:  # the plain comparison with the receiver's own texel (on the map: r is inside)
            out[row, col] = 0.0 if r.linear - settings.linear_bias > np.float64(linear_map[r.face, int(r.v),
                                                                                              int(r.u)]) else 1.0
            continue
        inv_receiver = 1.0 / r.linear
        if _all_behind_in(linear_map, pyramid, light, r, settings, radius * (settings.filter_reach + max(abs(su),
                          abs(sv))), inv_receiver, ddu, ddv):
            out[row, col] = 0.0  # the umbra: every comparison of every tap is 0
            continue
        acc = _grid_filter(linear_map, light, r, settings, filter_axis, su, sv, radius, inv_receiver, ddu, ddv, cols,
                           rows, terms_u, terms_v)
        out[row, col] = acc / n_filter


@_device_arrays
def _disk_row(surf, light, linear_map, pyramid, blocker_taps, filter_taps, axes, settings, row, out):
    """:func:`_grid_row` for a point light: Vogel disks, rotated per pixel, taken tap by tap
    (:func:`_blocker_depth`, :func:`_disk_filter`); ``axes`` is unused."""
    n_filter = filter_taps.shape[0]
    directional = light.ltype == DIRECTIONAL
    for col in range(out.shape[1]):
        r, ca, sa, su, sv, tpw, ddu, ddv, search = _pixel_start(surf, light, settings, row, col, n_filter)
        if not r.inside:
            out[row, col] = 1.0
            continue
        blocker_sum, blocker_count = _blocker_depth(linear_map, light, r, settings, blocker_taps, search, ca, sa,
                                                    ddu, ddv)
        if blocker_count == 0:
            out[row, col] = 1.0  # no blockers: fully lit
            continue
        # (3) PCF over the penumbra projected into the map: a disk the light's shape.
        radius = _filter_radius(settings, directional, r.linear, blocker_sum / blocker_count, tpw)
        if radius <= 0.0:
            out[row, col] = _own_texel(linear_map, light, r, settings)
            continue
        inv_receiver = 1.0 / r.linear
        if _all_behind_in(linear_map, pyramid, light, r, settings, radius * (settings.filter_reach + max(abs(su),
                          abs(sv))), inv_receiver, ddu, ddv):
            out[row, col] = 0.0  # the umbra: every comparison of every tap is 0
            continue
        acc = _disk_filter(linear_map, light, r, settings, filter_taps, su, sv, ca, sa, radius, inv_receiver, ddu,
                           ddv)
        out[row, col] = acc / n_filter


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
    pyramid = depth_pyramid(sm.linear_depth)
    nearest = float(pyramid.low[pyramid.start[-1]:].min()) if pyramid.side[0] > 1 else \
        float(np.min(sm.linear_depth))  # the top level holds each face's nearest depth
    min_blocker_depth = nearest if np.isfinite(nearest) else sm.near
    disk = light.ltype == POINT
    if disk:
        blocker_taps, filter_taps = vogel_disk(blocker_samples), vogel_disk(filter_samples)
    else:
        blocker_taps, filter_taps = grid_taps(blocker_samples, inclusive=True), grid_taps(filter_samples)
    settings = PcssSettings(light_width, disk, search == "fixed", float(search_radius),
                            float(max_search_radius), float(max_filter_radius), min_blocker_depth,
                            float(blocker_bias), float(linear_bias), bool(receiver_plane), float(normal_offset),
                            bool(rotate), int(seed), _reach(blocker_taps, disk), _reach(filter_taps, disk))
    out = np.empty(gb.mask.shape, dtype=np.float32)
    side = max(int(round(math.sqrt(blocker_taps.shape[0]))), int(round(math.sqrt(filter_taps.shape[0]))))
    axes = np.zeros((2, side))
    if not disk:  # grid_taps(m): tap j * n + i is (axis[i], axis[j])
        for k, taps in enumerate((blocker_taps, filter_taps)):
            n = int(round(math.sqrt(taps.shape[0])))
            axes[k, :n] = taps[:n, 0]
    if disk:
        run_items(_disk_kernel, out.shape[0], surfaces(gb), light, sm.linear_depth, pyramid, blocker_taps, filter_taps,
                  axes, settings, out)
    else:
        height = out.shape[0]
        run_items(_grid_kernel, height, surfaces(gb), light, sm.linear_depth, pyramid, blocker_taps, filter_taps, axes,
                  settings, out, np.empty((height, side), np.int64), np.empty((height, side), np.int64),
                  np.empty((height, 4, side)), np.empty((height, 4, side)))
    return out


def _reach(taps: np.ndarray, disk: bool) -> float:
    """How far (N, 2) taps reach from the centre: the largest radius of a (rotated) disk, the
    largest coordinate of an unrotated grid; a hair more, so rounding never leaves it."""
    reach = np.sqrt((taps ** 2).sum(axis=1)).max() if disk else np.abs(taps).max()
    return float(reach) * (1.0 + 1e-9)
