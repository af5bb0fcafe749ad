"""Shadow visibility techniques: G-buffer + shadow map -> (H, W) float32 visibility, 1 = lit.

Every technique is a Numba kernel over the whole G-buffer (rows in parallel) next to a
thin wrapper; ``visibility(gb, sm, name, **params)`` checks the name and parameters
against ``TECHNIQUES``, the one table of parameters, defaults, ranges and units.

Depth units: "window" parameters are in window depth [0, 1] of the light's projection;
"world" parameters in world units; "texels" in shadow-map texels. A receiver is lit when
``receiver_depth - bias <= stored_depth``. Points outside the light frustum are lit and
lookups off a spot/directional map are lit and never blockers (docs/techniques.md).
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
from numba import njit, prange

from ...vocab.constants import DIRECTIONAL, KERNEL_CODES, POINT
from ...vocab.errors import ParameterError
from ...vocab.params import TECHNIQUE_PARAMS, ShadowlabWarning, check_params, technique_names  # noqa: F401
from ...vocab.patterns import grid_taps, pixel_hash, poisson_disk, vogel_disk
from ..buffers import GBuffer, ShadowMap
from ..lightspace import (face_of_point, transform_point, in_depth_range, light_arrays, locate_texel,
                          project_in_face, receiver_depth_at_tap, resolve_texel)


# A receiver plane whose normal is this close to perpendicular to the light rays (cosine) is
# edge-on: its depth gradient is unbounded and the receiver-plane bias is not applied.
EDGE_ON = 1e-9


# ---------------------------------------------------------------------------------------
# Shared per-pixel steps


@njit(cache=True, inline="always")
def _light_direction(ltype, light_pos, views_inv, x, y, z):
    """Unit vector from world point (x, y, z) towards the light."""
    if ltype == DIRECTIONAL:
        # The directional light shines along the shadow camera's -Z (view axis).
        return views_inv[0, 0, 2], views_inv[0, 1, 2], views_inv[0, 2, 2]
    dx, dy, dz = light_pos[0] - x, light_pos[1] - y, light_pos[2] - z
    n = math.sqrt(dx * dx + dy * dy + dz * dz)
    if n == 0.0:
        return 0.0, 0.0, 1.0
    return dx / n, dy / n, dz / n


@njit(cache=True, inline="always")
def _slope_bias(cos_theta, constant, slope, mode_tan, max_bias):
    """Depth bias for a surface whose normal makes angle theta with the light direction."""
    c = min(max(cos_theta, 0.0), 1.0)
    if mode_tan:
        tan_theta = math.sqrt(max(1.0 - c * c, 0.0)) / max(c, 1e-6)
        bias = constant + slope * tan_theta
    else:
        bias = max(slope * (1.0 - c), constant)
    return min(bias, max_bias)


@njit(cache=True)
def _lookup_point(views, views_inv, proj, ltype, light_pos, resolution, texel_factor, normal_offset,
                  x, y, z, nx, ny, nz):
    """The (normal-offset) lookup point of a receiver: world (qx, qy, qz) and its face."""
    if normal_offset > 0.0:
        face = face_of_point(ltype, light_pos, x, y, z)
        u, v, d, lin, ok = project_in_face(views, proj, face, resolution, x, y, z)
        texel = texel_factor if ltype == DIRECTIONAL else texel_factor * max(lin, 0.0)
        x, y, z = x + nx * normal_offset * texel, y + ny * normal_offset * texel, z + nz * normal_offset * texel
    return x, y, z, face_of_point(ltype, light_pos, x, y, z)


@njit(cache=True, inline="always")
def _receiver(position, gnormal, row, col, views, views_inv, proj, ltype, light_pos, resolution, texel_factor,
              normal_offset):
    """The receiver at pixel (row, col): its world point p, geometric normal n, lookup point q
    (p moved by the normal offset), the face and map position (u, v) of q, and q's window and
    linear depth there. ``inside`` is False outside the light frustum, where pixels are lit."""
    x, y, z = np.float64(position[row, col, 0]), np.float64(position[row, col, 1]), np.float64(position[row, col, 2])
    nx, ny, nz = np.float64(gnormal[row, col, 0]), np.float64(gnormal[row, col, 1]), np.float64(gnormal[row, col, 2])
    qx, qy, qz, face = _lookup_point(views, views_inv, proj, ltype, light_pos, resolution, texel_factor,
                                     normal_offset, x, y, z, nx, ny, nz)
    u, v, d, lin, ok = project_in_face(views, proj, face, resolution, qx, qy, qz)
    inside = ok and in_depth_range(d) and (ltype == POINT or (0.0 <= u < resolution and 0.0 <= v < resolution))
    return inside, x, y, z, nx, ny, nz, qx, qy, qz, face, u, v, d, lin


# ---------------------------------------------------------------------------------------
# hard / bias / pcf: depth-comparison techniques sharing one kernel


@njit(cache=True)
def _compare_off_face(depth_map, views, views_inv, proj, ltype, resolution, face, u, v, qx, qy, qz, nx, ny, nz,
                      bias, use_plane):
    """``_compare`` for a tap off the receiver's face: lit off a spot/directional map, the
    neighbouring face of a cube map (with the receiver's depth in that face)."""
    tap_face, row, col, ok = resolve_texel(views, views_inv, proj, ltype, face, resolution, u, v)
    if not ok:
        return 1.0
    d = receiver_depth_at_tap(views, views_inv, proj, ltype, resolution, face, u, v, tap_face,
                              qx, qy, qz, nx, ny, nz, use_plane, False)
    if d != d:  # NaN: not comparable in that face
        return 1.0
    return 1.0 if min(d, 1.0) - bias <= depth_map[tap_face, row, col] else 0.0


@njit(cache=True, inline="always")
def _compare(depth_map, views, views_inv, proj, ltype, resolution, face, u, v, qx, qy, qz, nx, ny, nz,
             receiver_depth, bias, use_plane, u0, v0, ddu, ddv):
    """1.0 if the receiver is lit at map position (u, v), judged by the texel there.

    With ``use_plane`` the receiver's depth at the tap follows its tangent plane: window depth
    is affine in (u, v) across a plane, with gradient (ddu, ddv) per texel from (u0, v0); it is
    taken at the centre of the tap's texel, where the stored depth was sampled.
    """
    if 0.0 <= u < resolution and 0.0 <= v < resolution:
        # The tangent plane extrapolated past the far plane must not be shadowed by empty
        # texels (depth 1.0): the receiver's depth at a tap is at most 1.
        # The plane is evaluated where the texel was sampled (its centre), so a tap anywhere
        # inside a texel compares like with like.
        d = min(receiver_depth + (math.floor(u) + 0.5 - u0) * ddu + (math.floor(v) + 0.5 - v0) * ddv, 1.0) \
            if use_plane else receiver_depth
        return 1.0 if d - bias <= depth_map[face, int(v), int(u)] else 0.0
    return _compare_off_face(depth_map, views, views_inv, proj, ltype, resolution, face, u, v, qx, qy, qz,
                             nx, ny, nz, bias, use_plane)


@njit(cache=True, inline="always")
def _plane_gradient(views, views_inv, proj, ltype, resolution, face, u, v, qx, qy, qz, nx, ny, nz, depth, linear):
    """Per-texel change (along u, along v) of the receiver plane's depth at map position (u, v).

    Across a plane, window depth is affine in (u, v) (and so is 1/linear depth for perspective
    lights, linear depth for orthographic ones), with the closed-form gradient below: the plane
    n.X = c in the face's view space, met by the light ray through NDC (x, y). Returns (0, 0)
    when the plane is seen edge-on. ``u``, ``v``, ``depth`` and ``views_inv`` are unused: the
    gradient of an affine function is the same everywhere.
    """
    m = views[face]
    vnx = m[0, 0] * nx + m[0, 1] * ny + m[0, 2] * nz
    vny = m[1, 0] * nx + m[1, 1] * ny + m[1, 2] * nz
    vnz = m[2, 0] * nx + m[2, 1] * ny + m[2, 2] * nz
    to_u = 2.0 / (resolution * proj[0, 0])  # d(view x per unit z, or view x) / du
    to_v = -2.0 / (resolution * proj[1, 1])  # rows grow downwards
    if ltype == DIRECTIONAL:
        if abs(vnz) < EDGE_ON:
            return 0.0, 0.0
        # z_view = (c - n_x x - n_y y) / n_z along rays parallel to the view axis.
        dz_du, dz_dv = -vnx / vnz * to_u, -vny / vnz * to_v
        if linear:
            return -dz_du, -dz_dv
        return 0.5 * proj[2, 2] * dz_du, 0.5 * proj[2, 2] * dz_dv
    vqx, vqy, vqz = transform_point(m, qx, qy, qz)
    c = vnx * vqx + vny * vqy + vnz * vqz
    if abs(c) < EDGE_ON * (abs(vqx) + abs(vqy) + abs(vqz)):
        return 0.0, 0.0
    # The ray t (x / P00, y / P11, -1) meets the plane at 1/t = n . (x / P00, y / P11, -1) / c.
    dinv_du, dinv_dv = vnx / c * to_u, vny / c * to_v
    if linear:
        return dinv_du, dinv_dv
    # z_ndc = -P22 + P23 / t, window depth = z_ndc / 2 + 1/2.
    return 0.5 * proj[2, 3] * dinv_du, 0.5 * proj[2, 3] * dinv_dv


@njit(cache=True, parallel=True)
def _comparison_kernel(position, gnormal, mask, depth_map, views, views_inv, proj, ltype, light_pos,
                       texel_factor, kernel, size, taps, rotate, seed, constant, slope, mode_tan, max_bias,
                       normal_offset, use_plane, out):
    height, width = mask.shape
    resolution = depth_map.shape[1]
    half = (size - 1) // 2
    for row in prange(height):
        for col in range(width):
            if not mask[row, col]:
                out[row, col] = 1.0
                continue
            inside, x, y, z, nx, ny, nz, qx, qy, qz, face, u, v, d, lin = _receiver(
                position, gnormal, row, col, views, views_inv, proj, ltype, light_pos, resolution, texel_factor,
                normal_offset)
            if not inside:
                out[row, col] = 1.0  # outside the light frustum: lit
                continue
            lx, ly, lz = _light_direction(ltype, light_pos, views_inv, x, y, z)
            bias = _slope_bias(nx * lx + ny * ly + nz * lz, constant, slope, mode_tan, max_bias)
            ddu, ddv = 0.0, 0.0
            if use_plane:
                ddu, ddv = _plane_gradient(views, views_inv, proj, ltype, resolution, face, u, v, qx, qy, qz,
                                           nx, ny, nz, d, False)
            if kernel == 0:
                vis = _compare(depth_map, views, views_inv, proj, ltype, resolution, face, u, v, qx, qy, qz,
                               nx, ny, nz, d, bias, use_plane, u, v, ddu, ddv)
            elif kernel == 1:
                # N x N texels centred on the receiver's texel: the lecture's PCF.
                cu = math.floor(u) + 0.5
                cv = math.floor(v) + 0.5
                iu, iv = int(cu), int(cv)
                acc = 0.0
                if half <= iu < resolution - half and half <= iv < resolution - half:
                    # The whole window is on the face: plain loops over rows of texels (the
                    # same arithmetic as _compare, without its per-tap bounds checks).
                    for j in range(-half, half + 1):
                        dv_term = (cv + j - v) * ddv if use_plane else 0.0
                        for i in range(-half, half + 1):
                            dt = min(d + (cu + i - u) * ddu + dv_term, 1.0) if use_plane else d
                            acc += 1.0 if dt - bias <= depth_map[face, iv + j, iu + i] else 0.0
                else:
                    for j in range(-half, half + 1):
                        for i in range(-half, half + 1):
                            acc += _compare(depth_map, views, views_inv, proj, ltype, resolution, face, cu + i,
                                            cv + j, qx, qy, qz, nx, ny, nz, d, bias, use_plane, u, v, ddu, ddv)
                vis = acc / (size * size)
            elif kernel == 4:
                # GPU hardware PCF: the four nearest texel centres, bilinearly weighted.
                bu = u - 0.5
                bv = v - 0.5
                iu = math.floor(bu)
                iv = math.floor(bv)
                fu = bu - iu
                fv = bv - iv
                c00 = _compare(depth_map, views, views_inv, proj, ltype, resolution, face, iu + 0.5, iv + 0.5,
                               qx, qy, qz, nx, ny, nz, d, bias, use_plane, u, v, ddu, ddv)
                c10 = _compare(depth_map, views, views_inv, proj, ltype, resolution, face, iu + 1.5, iv + 0.5,
                               qx, qy, qz, nx, ny, nz, d, bias, use_plane, u, v, ddu, ddv)
                c01 = _compare(depth_map, views, views_inv, proj, ltype, resolution, face, iu + 0.5, iv + 1.5,
                               qx, qy, qz, nx, ny, nz, d, bias, use_plane, u, v, ddu, ddv)
                c11 = _compare(depth_map, views, views_inv, proj, ltype, resolution, face, iu + 1.5, iv + 1.5,
                               qx, qy, qz, nx, ny, nz, d, bias, use_plane, u, v, ddu, ddv)
                vis = (c00 * (1 - fu) + c10 * fu) * (1 - fv) + (c01 * (1 - fu) + c11 * fu) * fv
            else:
                angle = 2.0 * math.pi * pixel_hash(row, col, seed) if rotate else 0.0
                ca, sa = math.cos(angle), math.sin(angle)
                acc = 0.0
                for k in range(taps.shape[0]):
                    tu = taps[k, 0] * ca - taps[k, 1] * sa
                    tv = taps[k, 0] * sa + taps[k, 1] * ca
                    acc += _compare(depth_map, views, views_inv, proj, ltype, resolution, face,
                                    u + tu, v + tv, qx, qy, qz, nx, ny, nz, d, bias, use_plane, u, v, ddu, ddv)
                vis = acc / taps.shape[0]
            out[row, col] = vis


def _check_inputs(gb, sm):
    if not isinstance(gb, GBuffer):
        raise ParameterError(f"expected a GBuffer, got {type(gb).__name__}")
    if not isinstance(sm, ShadowMap):
        raise ParameterError(f"expected a ShadowMap, got {type(sm).__name__}")


def _comparison(gb, sm, kernel, size=1, taps=None, rotate=False, seed=0, constant_bias=0.0, slope_bias=0.0,
                slope_mode="one_minus_ndotl", max_bias=0.01, normal_offset=0.0, receiver_plane=False):
    views, views_inv, proj, ltype, light_pos = light_arrays(sm)
    out = np.empty(gb.mask.shape, dtype=np.float32)
    taps = np.zeros((1, 2)) if taps is None else np.ascontiguousarray(taps, dtype=np.float64)
    _comparison_kernel(gb.position, gb.geometric_normal, gb.mask, sm.depth, views, views_inv, proj, ltype,
                       light_pos, sm.texel_world_size, KERNEL_CODES[kernel], int(size), taps,
                       bool(rotate), int(seed), float(constant_bias), float(slope_bias), slope_mode == "tan",
                       float(max_bias), float(normal_offset), bool(receiver_plane), out)
    return out


def hard(gb, sm):
    """The plain two-pass shadow test of the lecture: lit iff receiver depth <= stored depth (no bias)."""
    return _comparison(gb, sm, "single")


def bias(gb, sm, constant_bias, slope_bias, slope_mode, max_bias, normal_offset):
    """Hard shadows with constant, slope-scaled and normal-offset bias (combinable)."""
    return _comparison(gb, sm, "single", constant_bias=constant_bias, slope_bias=slope_bias,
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
    return _comparison(gb, sm, kernel, size=size, taps=taps, rotate=rotate, seed=seed, constant_bias=constant_bias,
                       slope_bias=slope_bias, slope_mode=slope_mode, max_bias=max_bias, normal_offset=normal_offset,
                       receiver_plane=receiver_plane)


# ---------------------------------------------------------------------------------------
# second-depth shadow mapping


@njit(cache=True, parallel=True)
def _second_depth_kernel(position, gnormal, mask, depth_map, second_map, views, views_inv, proj, ltype, light_pos,
                         midpoint, constant, out):
    height, width = mask.shape
    resolution = depth_map.shape[1]
    for row in prange(height):
        for col in range(width):
            if not mask[row, col]:
                out[row, col] = 1.0
                continue
            inside, x, y, z, nx, ny, nz, qx, qy, qz, face, u, v, d, lin = _receiver(
                position, gnormal, row, col, views, views_inv, proj, ltype, light_pos, resolution, 0.0, 0.0)
            if not inside:
                out[row, col] = 1.0
                continue
            face, r, c, ok = locate_texel(views, views_inv, proj, ltype, face, resolution, u, v)
            first = np.float64(depth_map[face, r, c])
            second = np.float64(second_map[face, r, c])
            threshold = 0.5 * (first + second) if midpoint else second
            out[row, col] = 1.0 if d - constant <= threshold else 0.0


def second_depth(gb, sm, variant, constant_bias):
    """Second-depth shadow mapping: Woo's midpoint (default) or Wang & Molnar's second depth."""
    if sm.open_casters:
        warnings.warn(f"second_depth assumes closed casters, but {', '.join(sm.open_casters)} "
                      f"{'is' if len(sm.open_casters) == 1 else 'are'} not watertight: expect light leaks "
                      f"or acne on them", ShadowlabWarning, stacklevel=3)
    views, views_inv, proj, ltype, light_pos = light_arrays(sm)
    out = np.empty(gb.mask.shape, dtype=np.float32)
    _second_depth_kernel(gb.position, gb.geometric_normal, gb.mask, sm.depth, sm.second_depth, views, views_inv, proj,
                         ltype, light_pos, variant == "midpoint", float(constant_bias), out)
    return out


# ---------------------------------------------------------------------------------------
# PCSS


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


@njit(cache=True, parallel=True)
def _pcss_kernel(position, gnormal, mask, linear_map, views, views_inv, proj, ltype, light_pos, texel_factor,
                 near, light_width, disk, search_fixed, search_radius, max_search, max_filter, min_blocker_depth,
                 blocker_taps, filter_taps, blocker_bias, linear_bias, use_plane, normal_offset, rotate, seed, out):
    height, width = mask.shape
    resolution = linear_map.shape[1]
    for row in prange(height):
        for col in range(width):
            if not mask[row, col]:
                out[row, col] = 1.0
                continue
            inside, x, y, z, nx, ny, nz, qx, qy, qz, face, u, v, d, z_receiver = _receiver(
                position, gnormal, row, col, views, views_inv, proj, ltype, light_pos, resolution, texel_factor,
                normal_offset)
            if not inside:
                out[row, col] = 1.0
                continue
            # Per-pixel decorrelation: rotate a disk pattern; shift a square grid within one
            # stratum (a rotated square would no longer match the square light).
            ca, sa, su, sv = 1.0, 0.0, 0.0, 0.0
            if rotate:
                h1 = pixel_hash(row, col, seed)
                if disk:
                    ca, sa = math.cos(2.0 * math.pi * h1), math.sin(2.0 * math.pi * h1)
                else:
                    h2 = pixel_hash(col, row, seed + 1)
                    su = (h1 - 0.5) * 2.0 / math.sqrt(filter_taps.shape[0])
                    sv = (h2 - 0.5) * 2.0 / math.sqrt(filter_taps.shape[0])
            # Texels per world unit at linear depth z: perspective maps shrink with distance.
            if ltype == DIRECTIONAL:
                texels_per_world_at_receiver = 1.0 / texel_factor
            else:
                texels_per_world_at_receiver = 1.0 / (texel_factor * z_receiver)
            ddu, ddv = 0.0, 0.0
            if use_plane:
                ddu, ddv = _plane_gradient(views, views_inv, proj, ltype, resolution, face, u, v, qx, qy, qz,
                                           nx, ny, nz, z_receiver, True)
            # (1) Blocker search over the region through which the receiver sees the light.
            if search_fixed:
                search = search_radius
            elif ltype == DIRECTIONAL:
                search = (z_receiver - min_blocker_depth) * light_width * 0.5 * texels_per_world_at_receiver
            else:
                zb = max(min_blocker_depth, near)
                search = 0.5 * light_width * (z_receiver - zb) / zb * texels_per_world_at_receiver
            search = min(max(search, 0.0), max_search)
            blocker_sum = 0.0
            blocker_count = 0
            for k in range(blocker_taps.shape[0]):
                tu = u + search * (blocker_taps[k, 0] * ca - blocker_taps[k, 1] * sa)
                tv = v + search * (blocker_taps[k, 0] * sa + blocker_taps[k, 1] * ca)
                if search == 0.0 and k > 0:
                    break  # a zero-size region is one texel
                tap_face, r, c, tok = locate_texel(views, views_inv, proj, ltype, face, resolution, tu, tv)
                if not tok:
                    continue
                stored = np.float64(linear_map[tap_face, r, c])
                if tap_face != face:
                    zr = receiver_depth_at_tap(views, views_inv, proj, ltype, resolution, face, tu, tv, tap_face,
                                               qx, qy, qz, nx, ny, nz, use_plane, True)
                    blocker = zr == zr and stored < zr - blocker_bias
                else:
                    blocker = _behind(ltype, use_plane, z_receiver, 1.0 / z_receiver, c + 0.5 - u, r + 0.5 - v,
                                      ddu, ddv, stored, blocker_bias)
                if blocker:
                    blocker_sum += stored
                    blocker_count += 1
            if blocker_count == 0:
                out[row, col] = 1.0  # no blockers: fully lit
                continue
            d_blocker = blocker_sum / blocker_count
            # (2) Penumbra width on the receiver (world units), by similar triangles.
            if ltype == DIRECTIONAL:
                penumbra_width = (z_receiver - d_blocker) * light_width
            else:
                penumbra_width = (z_receiver - d_blocker) * light_width / d_blocker
            # (3) PCF over the penumbra projected into the map: a square (or disk) the light's shape.
            radius = min(0.5 * penumbra_width * texels_per_world_at_receiver, max_filter)
            if radius <= 0.0:
                # A point light: the plain comparison with the receiver's own texel.
                tap_face, r, c, tok = locate_texel(views, views_inv, proj, ltype, face, resolution, u, v)
                lit = 1.0
                if tok and z_receiver - linear_bias > np.float64(linear_map[tap_face, r, c]):
                    lit = 0.0
                out[row, col] = lit
                continue
            acc = 0.0
            inv_receiver = 1.0 / z_receiver
            for k in range(filter_taps.shape[0]):
                fu_ = filter_taps[k, 0] + su
                fv_ = filter_taps[k, 1] + sv
                tu = u + radius * (fu_ * ca - fv_ * sa)
                tv = v + radius * (fu_ * sa + fv_ * ca)
                # Bilinear comparison per tap: a smooth estimate of the covered fraction.
                bu = tu - 0.5
                bv = tv - 0.5
                iu = math.floor(bu)
                iv = math.floor(bv)
                fu = bu - iu
                fv = bv - iv
                c0, r0 = int(iu), int(iv)
                if 0 <= c0 and c0 + 1 < resolution and 0 <= r0 and r0 + 1 < resolution:
                    # All four texels on the face: fetch them directly.
                    du0, dv0 = iu + 0.5 - u, iv + 0.5 - v
                    l00 = 0.0 if _behind(ltype, use_plane, z_receiver, inv_receiver, du0, dv0, ddu, ddv,
                                         linear_map[face, r0, c0], linear_bias) else 1.0
                    l10 = 0.0 if _behind(ltype, use_plane, z_receiver, inv_receiver, du0 + 1.0, dv0, ddu, ddv,
                                         linear_map[face, r0, c0 + 1], linear_bias) else 1.0
                    l01 = 0.0 if _behind(ltype, use_plane, z_receiver, inv_receiver, du0, dv0 + 1.0, ddu, ddv,
                                         linear_map[face, r0 + 1, c0], linear_bias) else 1.0
                    l11 = 0.0 if _behind(ltype, use_plane, z_receiver, inv_receiver, du0 + 1.0, dv0 + 1.0, ddu, ddv,
                                         linear_map[face, r0 + 1, c0 + 1], linear_bias) else 1.0
                    acc += (l00 * (1.0 - fu) + l10 * fu) * (1.0 - fv) + (l01 * (1.0 - fu) + l11 * fu) * fv
                    continue
                tap = 0.0
                for corner in range(4):
                    cu = iu + 0.5 + (corner & 1)
                    cv = iv + 0.5 + (corner >> 1)
                    wgt = (fu if corner & 1 else 1.0 - fu) * (fv if corner >> 1 else 1.0 - fv)
                    if wgt == 0.0:
                        continue
                    tap_face, r, c, tok = locate_texel(views, views_inv, proj, ltype, face, resolution, cu, cv)
                    lit = 1.0
                    if tok:
                        if tap_face != face:
                            zr = receiver_depth_at_tap(views, views_inv, proj, ltype, resolution, face, cu, cv,
                                                       tap_face, qx, qy, qz, nx, ny, nz, use_plane, True)
                            if zr == zr and zr - linear_bias > np.float64(linear_map[tap_face, r, c]):
                                lit = 0.0
                        elif _behind(ltype, use_plane, z_receiver, inv_receiver, cu - u, cv - v, ddu, ddv,
                                     linear_map[face, r, c], linear_bias):
                            lit = 0.0
                    tap += wgt * lit
                acc += tap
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
    """Percentage-closer soft shadows: blocker search, penumbra estimate, PCF of that width.

    The filter has the light's shape: a square of the penumbra's projected width for a
    square (spot/directional) light, a disk for a spherical point light.
    """
    views, views_inv, proj, ltype, light_pos = light_arrays(sm)
    if light_size is None:
        light_size = sm.angular_size_deg if ltype == DIRECTIONAL else sm.size
    if ltype == DIRECTIONAL:
        # Angular form: the penumbra grows by 2 tan(theta/2) per unit of blocker-receiver distance.
        light_width = 2.0 * math.tan(math.radians(light_size) / 2.0)
    else:
        light_width = float(light_size)
    nearest = _nearest_depth(sm.linear_depth)
    min_blocker_depth = float(nearest) if np.isfinite(nearest) else sm.near
    if ltype == POINT:
        blocker = vogel_disk(blocker_samples)
        filt = vogel_disk(filter_samples)
    else:
        blocker = grid_taps(blocker_samples, inclusive=True)
        filt = grid_taps(filter_samples)
    out = np.empty(gb.mask.shape, dtype=np.float32)
    _pcss_kernel(gb.position, gb.geometric_normal, gb.mask, sm.linear_depth, views, views_inv, proj, ltype,
                 light_pos, sm.texel_world_size, float(sm.near), light_width, ltype == POINT,
                 search == "fixed", float(search_radius),
                 float(max_search_radius), float(max_filter_radius), min_blocker_depth, blocker, filt,
                 float(blocker_bias), float(linear_bias), bool(receiver_plane), float(normal_offset), bool(rotate),
                 int(seed), out)
    return out


# ---------------------------------------------------------------------------------------
# VSM and ESM: filterable maps


@njit(cache=True, parallel=True)
def _blur_axis(src, dst, weights, axis):
    """Separable 1D filter of every face along ``axis`` (2 = columns, 1 = rows), edge-clamped.

    Both passes walk memory contiguously: along a row for axis 2; for axis 1, whole source
    rows are weighted into each destination row.
    """
    faces, n, _ = src.shape
    half = weights.shape[0] // 2
    for fi in prange(faces * n):
        f, i = fi // n, fi % n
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
    _blur_axis(src, tmp, weights, 2)
    _blur_axis(tmp, out, weights, 1)
    return out


def normalized_depth(sm) -> np.ndarray:
    """Linear light depth mapped to [0, 1] by (z - near) / (far - near); empty texels = 1."""
    z = (sm.linear_depth.astype(np.float64) - sm.near) / (sm.far - sm.near)
    return np.where(np.isfinite(z), np.clip(z, 0.0, 1.0), 1.0)


@njit(cache=True, inline="always")
def _bilinear_fast(maps, views, views_inv, proj, ltype, resolution, face, u, v, channel):
    """``_bilinear`` with the common case (all four texels on the face) inlined."""
    bu = u - 0.5
    bv = v - 0.5
    iu = math.floor(bu)
    iv = math.floor(bv)
    c0, r0 = int(iu), int(iv)
    if 0 <= c0 and c0 + 1 < resolution and 0 <= r0 and r0 + 1 < resolution:
        fu = bu - iu
        fv = bv - iv
        return ((maps[channel, face, r0, c0] * (1.0 - fu) + maps[channel, face, r0, c0 + 1] * fu) * (1.0 - fv)
                + (maps[channel, face, r0 + 1, c0] * (1.0 - fu) + maps[channel, face, r0 + 1, c0 + 1] * fu) * fv)
    return _bilinear(maps, views, views_inv, proj, ltype, resolution, face, u, v, channel)


@njit(cache=True)
def _bilinear(maps, views, views_inv, proj, ltype, resolution, face, u, v, channel):
    """Bilinear fetch of channel ``channel`` of (C, F, R, R) maps (edge-clamped off a
    spot/directional map, continued on the neighbouring face of a cube map)."""
    bu = u - 0.5
    bv = v - 0.5
    iu = math.floor(bu)
    iv = math.floor(bv)
    fu = bu - iu
    fv = bv - iv
    acc = 0.0
    total = 0.0
    for corner in range(4):
        cu = iu + 0.5 + (corner & 1)
        cv = iv + 0.5 + (corner >> 1)
        w = (fu if corner & 1 else 1.0 - fu) * (fv if corner >> 1 else 1.0 - fv)
        f, r, c, ok = locate_texel(views, views_inv, proj, ltype, face, resolution, cu, cv)
        if not ok:
            # Off a spot/directional map: clamp to the edge texel.
            f, r, c = face, min(max(int(cv), 0), resolution - 1), min(max(int(cu), 0), resolution - 1)
        acc += w * maps[channel, f, r, c]
        total += w
    return acc / total


@njit(cache=True, parallel=True)
def _filterable_kernel(position, gnormal, mask, maps, views, views_inv, proj, ltype, light_pos, near, far, method,
                       min_variance, bleed, exponent, out):
    height, width = mask.shape
    resolution = maps.shape[2]
    for row in prange(height):
        for col in range(width):
            if not mask[row, col]:
                out[row, col] = 1.0
                continue
            inside, x, y, z, nx, ny, nz, qx, qy, qz, face, u, v, d, lin = _receiver(
                position, gnormal, row, col, views, views_inv, proj, ltype, light_pos, resolution, 0.0, 0.0)
            if not inside:
                out[row, col] = 1.0
                continue
            t = min(max((lin - near) / (far - near), 0.0), 1.0)
            if method == 0:
                mean = _bilinear_fast(maps, views, views_inv, proj, ltype, resolution, face, u, v, 0)
                second = _bilinear_fast(maps, views, views_inv, proj, ltype, resolution, face, u, v, 1)
                if t <= mean:
                    vis = 1.0
                else:
                    variance = max(second - mean * mean, min_variance)
                    delta = t - mean
                    p = variance / (variance + delta * delta)
                    vis = min(max((p - bleed) / (1.0 - bleed), 0.0), 1.0)
            else:
                # The map stores exp(c * (z_occ - 1)); vis = exp(c (z_occ - t)) clamped to 1.
                e = _bilinear_fast(maps, views, views_inv, proj, ltype, resolution, face, u, v, 0)
                vis = min(e * math.exp(exponent * (1.0 - t)), 1.0)
            out[row, col] = vis


def _filterable(gb, sm, maps, method, min_variance=0.0, bleed=0.0, exponent=0.0):
    views, views_inv, proj, ltype, light_pos = light_arrays(sm)
    out = np.empty(gb.mask.shape, dtype=np.float32)
    _filterable_kernel(gb.position, gb.geometric_normal, gb.mask, np.ascontiguousarray(maps), views, views_inv, proj, ltype, light_pos,
                       float(sm.near), float(sm.far), method, float(min_variance), float(bleed), float(exponent), out)
    return out


def vsm(gb, sm, blur, filter, min_variance, light_bleed_reduction):
    """Variance shadow maps: Chebyshev's upper bound on the lit fraction from blurred depth moments."""
    z = normalized_depth(sm)
    moments = np.stack([prefilter(z, blur, filter), prefilter(z * z, blur, filter)])
    return _filterable(gb, sm, moments, 0, min_variance=min_variance, bleed=light_bleed_reduction)


def esm(gb, sm, blur, filter, exponent):
    """Exponential shadow maps: a blurred exp(c * z) map, visibility exp(-c (d - z)) clamped."""
    z = normalized_depth(sm)
    # exp(c (z - 1)) <= 1 stays finite for any exponent; the kernel scales by exp(c (1 - t)).
    warped = prefilter(np.exp(exponent * (z - 1.0)), blur, filter)
    return _filterable(gb, sm, warped[None], 1, exponent=exponent)


TECHNIQUE_FUNCTIONS = {"hard": hard, "bias": bias, "second_depth": second_depth, "pcf": pcf, "pcss": pcss,
                       "vsm": vsm, "esm": esm}


def visibility(gb, sm, technique: str = "hard", **params) -> np.ndarray:
    """Shadow visibility of every G-buffer pixel: (H, W) float32 in [0, 1], 1 = lit, 1 on background.

    Args:
        gb: the camera G-buffer (:func:`shadowlab.render_gbuffer`).
        sm: the light's shadow map (:func:`shadowlab.render_shadow_map`).
        technique: one of ``technique_names()``; parameters as in ``TECHNIQUE_PARAMS``.
    """
    full = check_params(technique, params)
    _check_inputs(gb, sm)
    return TECHNIQUE_FUNCTIONS[technique](gb, sm, **full)
