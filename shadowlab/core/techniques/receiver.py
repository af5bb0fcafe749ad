"""The per-pixel steps every technique kernel shares (Numba device functions).

A kernel walks the G-buffer's pixels; for each it takes the *receiver* (the surface point
seen there, :func:`receiver_at`), the light direction and slope-scaled bias there, the
receiver plane's depth gradient across the map, and bilinear footprints of map positions.
Points are (x, y, z) tuples in world space; map positions (u, v) are in texels (centres
at +0.5, docs/conventions.md); depths are window depth unless named linear.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from ...vocab.constants import DIRECTIONAL, POINT
from ..lightspace import face_matrices, face_of_point, in_depth_range, project_in_face, project_with, transform_point
from .rows import cold_function, row_function

# A receiver plane whose normal is this close to perpendicular to the light rays (cosine) is
# edge-on: its depth gradient is unbounded and the receiver-plane bias is not applied.
EDGE_ON = 1e-9


class Surfaces(NamedTuple):
    """The G-buffer channels a kernel reads: (H, W, 3) float32 world position and geometric
    normal, and the (H, W) bool coverage mask."""

    position: np.ndarray
    geometric_normal: np.ndarray
    mask: np.ndarray


class BiasSettings(NamedTuple):
    """Depth bias of a comparison (window depth) and the normal offset (texels)."""

    constant: float
    slope: float
    mode_tan: bool
    max_bias: float
    normal_offset: float


class Receiver(NamedTuple):
    """The surface at one pixel, seen from the light.

    inside: False off the coverage mask or outside the light frustum (such pixels are lit).
    p, n: world point and unit geometric normal; q: the lookup point (p moved along n by the
    normal offset); face, u, v: where q falls in the map; depth, linear: q's window and
    linear depth in that face.
    """

    inside: bool
    p: tuple
    n: tuple
    q: tuple
    face: int
    u: float
    v: float
    depth: float
    linear: float


def surfaces(gb) -> Surfaces:
    """The :class:`Surfaces` record of a GBuffer."""
    return Surfaces(gb.position, gb.geometric_normal, gb.mask)


@njit(cache=True, inline="always")
def light_direction(light, p):
    """Unit vector from world point ``p`` towards the light."""
    if light.ltype == DIRECTIONAL:
        # The directional light shines along the shadow camera's -Z (view axis).
        m = light.world_from_view
        return m[0, 0, 2], m[0, 1, 2], m[0, 2, 2]
    dx, dy, dz = light.position[0] - p[0], light.position[1] - p[1], light.position[2] - p[2]
    n = math.sqrt(dx * dx + dy * dy + dz * dz)
    if n == 0.0:
        return 0.0, 0.0, 1.0
    return dx / n, dy / n, dz / n


@njit(cache=True, inline="always")
def slope_bias(cos_theta, bias):
    """Depth bias for a surface whose normal makes angle theta with the light direction."""
    c = min(max(cos_theta, 0.0), 1.0)
    if bias.mode_tan:
        tan_theta = math.sqrt(max(1.0 - c * c, 0.0)) / max(c, 1e-6)
        total = bias.constant + bias.slope * tan_theta
    else:
        total = max(bias.slope * (1.0 - c), bias.constant)
    return min(total, bias.max_bias)


@njit(cache=True, inline="always")
def comparison_key(d, bias, reversed_z):
    """The receiver's side of :func:`depth_test`: d - bias (forward depth) or (1 - d) + bias
    (reversed-Z), window depth."""
    return (1.0 - d) + bias if reversed_z else d - bias


@njit(cache=True, inline="always")
def key_passes(key, stored, reversed_z):
    """:func:`depth_test` given the receiver's :func:`comparison_key`."""
    return key >= stored if reversed_z else key <= stored


@njit(cache=True, inline="always")
def depth_test(d, bias, stored, reversed_z):
    """The shadow test of receiver window depth ``d`` against a map texel: GL_LESS on forward
    depth (lit iff d - bias <= stored), GL_GREATER on reversed-Z depth (lit iff
    (1 - d) + bias >= stored; the receiver's 1 - d is exact enough in float64)."""
    return key_passes(comparison_key(d, bias, reversed_z), stored, reversed_z)


@njit(cache=True, inline="always")
def receiver_bias(light, r, bias):
    """The slope-scaled bias of receiver ``r`` (window depth)."""
    lx, ly, lz = light_direction(light, r.p)
    return slope_bias(r.n[0] * lx + r.n[1] * ly + r.n[2] * lz, bias)


@njit(cache=True, inline="always")
def offset_texel(directional, texel_factor, linear):
    """World width of a map texel at a point of linear depth ``linear``."""
    return texel_factor if directional else texel_factor * max(linear, 0.0)


@njit(cache=True, inline="always")
def offset_point(x, y, z, nx, ny, nz, normal_offset, texel):
    """World point (x, y, z) moved ``normal_offset`` texels of width ``texel`` along (nx, ny, nz)."""
    return x + nx * normal_offset * texel, y + ny * normal_offset * texel, z + nz * normal_offset * texel


@cold_function
def lookup_point(light, normal_offset, x, y, z, nx, ny, nz):
    """The (normal-offset) lookup point of a receiver: world (qx, qy, qz) and its face."""
    if normal_offset > 0.0:
        face = face_of_point(light, x, y, z)
        u, v, d, lin, ok = project_in_face(light, face, x, y, z)
        texel = offset_texel(light.ltype == DIRECTIONAL, light.texel_factor, lin)
        x, y, z = offset_point(x, y, z, nx, ny, nz, normal_offset, texel)
    return x, y, z, face_of_point(light, x, y, z)


@njit(cache=True, inline="always")
def receiver_at(surf, light, row, col, normal_offset):
    """The :class:`Receiver` at pixel (row, col); ``normal_offset`` in texels."""
    x, y, z = np.float64(surf.position[row, col, 0]), np.float64(surf.position[row, col, 1]), \
        np.float64(surf.position[row, col, 2])
    nx, ny, nz = np.float64(surf.geometric_normal[row, col, 0]), np.float64(surf.geometric_normal[row, col, 1]), \
        np.float64(surf.geometric_normal[row, col, 2])
    if not surf.mask[row, col]:
        return Receiver(False, (x, y, z), (nx, ny, nz), (x, y, z), 0, 0.0, 0.0, 0.0, 0.0)
    qx, qy, qz, face = lookup_point(light, normal_offset, x, y, z, nx, ny, nz)
    u, v, d, lin, ok = project_in_face(light, face, qx, qy, qz)
    res = light.resolution
    inside = ok and in_depth_range(d) and (light.ltype == POINT or (0.0 <= u < res and 0.0 <= v < res))
    return Receiver(inside, (x, y, z), (nx, ny, nz), (qx, qy, qz), face, u, v, d, lin)


class ReceiverRow(NamedTuple):
    """The receivers of one camera row for a light with one face (spot, directional), as
    (W,) scratch arrays: key, float64, the receiver's :func:`comparison_key` (window depth);
    texel, int32, the flat index (row * resolution + column) of the map texel of its lookup
    point, -1 where the receiver is not inside the light's frustum (lit); int32 holds it, as a
    map side is at most MAX_SIDE = 2**14."""

    key: np.ndarray
    texel: np.ndarray


@njit(cache=True)
def receiver_row(width):
    """An empty :class:`ReceiverRow` for rows of ``width`` pixels."""
    return ReceiverRow(np.empty(width), np.empty(width, np.int32))


@njit(cache=True, inline="always")
def flat_surfaces(surf):
    """``surf`` (a :class:`Surfaces`) with each channel raveled (1-D views, C order), as the
    one-face row functions read them."""
    return Surfaces(surf.position.reshape(surf.position.size), surf.geometric_normal.reshape(surf.geometric_normal.size),
                    surf.mask.reshape(surf.mask.size))


@njit(cache=True, inline="always")
def one_face_light(light, bias_settings):
    """What a row of :func:`one_face_receiver` reads of a one-face light, read once: its
    :func:`face_matrices`, resolution, texel_factor, whether it is directional, the direction
    to it (directional) or its position, and the normal offset."""
    view, proj = face_matrices(light, np.int64(0))
    directional = light.ltype == DIRECTIONAL
    m, at = light.world_from_view, light.position
    # light_direction's two cases: the direction itself, or the position to normalise from.
    towards = (m[0, 0, 2], m[0, 1, 2], m[0, 2, 2]) if directional else (at[0], at[1], at[2])
    return view, proj, light.resolution, light.texel_factor, directional, towards, bias_settings.normal_offset


@njit(cache=True, inline="always")
def one_face_inside(covered, ok, u, v, d, resolution):
    """:class:`Receiver`'s ``inside`` for a one-face light: covered, in front of the light,
    :func:`in_depth_range` and on the map, with & for and (no branch: the row vectorises)."""
    return covered & ok & (0.0 <= d) & (d <= 1.0) & (0.0 <= u) & (u < resolution) & (0.0 <= v) & (v < resolution)


@njit(cache=True, inline="always")
def one_face_receiver(flat, lit, bias_settings, pixel):
    """The receiver at flat pixel ``pixel`` (uint64) of a one-face light ``lit``
    (:func:`one_face_light`): (inside, u, v, depth, bias, q, n), the values of
    :func:`receiver_at` and :func:`receiver_bias` by the same float64 operations in the same
    order, written without branches on the pixel's values (a light's choices are selects)."""
    view, proj, resolution, texel_factor, directional, towards, normal_offset = lit
    position, normal = flat.position, flat.geometric_normal
    b = pixel * np.uint64(3)
    x, y, z = np.float64(position[b]), np.float64(position[b + np.uint64(1)]), np.float64(position[b + np.uint64(2)])
    nx, ny, nz = np.float64(normal[b]), np.float64(normal[b + np.uint64(1)]), np.float64(normal[b + np.uint64(2)])
    lin = project_with(view, proj, resolution, x, y, z)[3]
    ox, oy, oz = offset_point(x, y, z, nx, ny, nz, normal_offset, offset_texel(directional, texel_factor, lin))
    qx, qy, qz = (ox, oy, oz) if normal_offset > 0.0 else (x, y, z)
    u, v, d, lin, ok = project_with(view, proj, resolution, qx, qy, qz)
    inside = one_face_inside(flat.mask[pixel], ok, u, v, d, resolution)
    dx, dy, dz = towards[0] - x, towards[1] - y, towards[2] - z
    n = math.sqrt(dx * dx + dy * dy + dz * dz)
    # light_direction, as selects.
    lx = towards[0] if directional else (dx / n if n != 0.0 else 0.0)
    ly = towards[1] if directional else (dy / n if n != 0.0 else 0.0)
    lz = towards[2] if directional else (dz / n if n != 0.0 else 1.0)
    bias = slope_bias(nx * lx + ny * ly + nz * lz, bias_settings)
    return inside, u, v, d, bias, (qx, qy, qz), (nx, ny, nz)


@row_function
def one_face_receivers(flat, light, bias_settings, reversed_z, row, rec):
    """Fill ``rec`` with the receivers of camera row ``row`` of a one-face light; ``flat``: a
    :class:`Surfaces` of the G-buffer's channels raveled (1-D, C order).

    :func:`one_face_receiver` at each pixel, with the light read once, so LLVM computes four
    pixels per AVX2 instruction; ``rec.key`` is its :func:`comparison_key`.
    """
    lit = one_face_light(light, bias_settings)
    resolution = lit[2]
    width = rec.key.shape[0]
    first = np.uint64(row) * np.uint64(width)
    for col in range(width):
        inside, u, v, d, bias, q, n = one_face_receiver(flat, lit, bias_settings, first + np.uint64(col))
        rec.key[col] = comparison_key(d, bias, reversed_z)
        rec.texel[col] = np.int32(v) * np.int32(resolution) + np.int32(u) if inside else np.int32(-1)


class LinearReceiverRow(NamedTuple):
    """The receivers of one camera row of a one-face light without normal offset, for the
    filterable maps (W,) each: inside (bool) as :class:`Receiver`'s; u, v its map position
    (texels) and linear its linear light depth (world units)."""

    inside: np.ndarray
    u: np.ndarray
    v: np.ndarray
    linear: np.ndarray


@njit(cache=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def linear_receiver_row(width):
    """An empty :class:`LinearReceiverRow` for rows of ``width`` pixels."""
    return LinearReceiverRow(np.empty(width, np.bool_), np.empty(width), np.empty(width), np.empty(width))


@row_function
def one_face_linear_receivers(flat, light, row, rec):
    """Fill ``rec`` (a :class:`LinearReceiverRow`) with the receivers of camera row ``row`` of
    a one-face light: :func:`receiver_at` without normal offset (the lookup point is the
    surface point), by the same float64 operations, four pixels per AVX2 instruction."""
    view, proj = face_matrices(light, np.int64(0))
    resolution = light.resolution
    position = flat.position
    width = rec.u.shape[0]
    first = np.uint64(row) * np.uint64(width)
    for col in range(width):
        pixel = first + np.uint64(col)
        b = pixel * np.uint64(3)
        u, v, d, lin, ok = project_with(view, proj, resolution, np.float64(position[b]),
                                        np.float64(position[b + np.uint64(1)]), np.float64(position[b + np.uint64(2)]))
        rec.inside[col] = one_face_inside(flat.mask[pixel], ok, u, v, d, resolution)
        rec.u[col], rec.v[col], rec.linear[col] = u, v, lin


class PlaneReceiverRow(NamedTuple):
    """The receivers of one camera row with their tangent planes (one-face light), (W,) each:
    texel as in :class:`ReceiverRow`; u, v, depth, bias as in :class:`Receiver` and
    :func:`receiver_bias`; ddu, ddv the plane's window-depth gradient per texel
    (:func:`plane_gradient`; 0 without the receiver plane)."""

    texel: np.ndarray
    u: np.ndarray
    v: np.ndarray
    depth: np.ndarray
    bias: np.ndarray
    ddu: np.ndarray
    ddv: np.ndarray


@njit(cache=True)
def plane_receiver_row(width):
    """An empty :class:`PlaneReceiverRow` for rows of ``width`` pixels."""
    return PlaneReceiverRow(np.empty(width, np.int32), np.empty(width), np.empty(width), np.empty(width),
                            np.empty(width), np.empty(width), np.empty(width))


@njit(cache=True, inline="always")
def plane_gradient_with(view, proj, resolution, directional, n, q):
    """:func:`plane_gradient` of window depth (``linear`` False) with the face's matrices as
    :func:`face_matrices` tuples, for loops that read them once: the same operations in the
    same order, the edge-on cases as selects (tests/test_comparison.py holds them equal)."""
    nx, ny, nz = n
    vnx = view[0] * nx + view[1] * ny + view[2] * nz
    vny = view[4] * nx + view[5] * ny + view[6] * nz
    vnz = view[8] * nx + view[9] * ny + view[10] * nz
    to_u = 2.0 / (resolution * proj[0])
    to_v = -2.0 / (resolution * proj[5])
    # Directional: z_view = (c - n_x x - n_y y) / n_z along rays parallel to the view axis.
    dz_du, dz_dv = -vnx / vnz * to_u, -vny / vnz * to_v
    ortho_u, ortho_v = 0.5 * proj[10] * dz_du, 0.5 * proj[10] * dz_dv
    ortho_edge_on = abs(vnz) < EDGE_ON
    # Perspective: the ray t (x / P00, y / P11, -1) meets the plane at 1/t = n . (...) / c.
    vqx = view[0] * q[0] + view[1] * q[1] + view[2] * q[2] + view[3]
    vqy = view[4] * q[0] + view[5] * q[1] + view[6] * q[2] + view[7]
    vqz = view[8] * q[0] + view[9] * q[1] + view[10] * q[2] + view[11]
    c = vnx * vqx + vny * vqy + vnz * vqz
    dinv_du, dinv_dv = vnx / c * to_u, vny / c * to_v
    persp_u, persp_v = 0.5 * proj[11] * dinv_du, 0.5 * proj[11] * dinv_dv
    persp_edge_on = abs(c) < EDGE_ON * (abs(vqx) + abs(vqy) + abs(vqz))
    edge_on = ortho_edge_on if directional else persp_edge_on
    ddu = ortho_u if directional else persp_u
    ddv = ortho_v if directional else persp_v
    return (0.0 if edge_on else ddu), (0.0 if edge_on else ddv)


@row_function
def one_face_plane_receivers(flat, light, bias_settings, use_plane, row, rec):
    """Fill ``rec`` (a :class:`PlaneReceiverRow`) with the receivers of camera row ``row`` of a
    one-face light and, with ``use_plane``, their tangent planes' gradients, four pixels per
    AVX2 instruction as :func:`one_face_receivers`."""
    lit = one_face_light(light, bias_settings)
    view, proj, resolution, directional = lit[0], lit[1], lit[2], lit[4]
    width = rec.depth.shape[0]
    first = np.uint64(row) * np.uint64(width)
    for col in range(width):
        inside, u, v, d, bias, q, n = one_face_receiver(flat, lit, bias_settings, first + np.uint64(col))
        ddu, ddv = plane_gradient_with(view, proj, resolution, directional, n, q)
        rec.texel[col] = np.int32(v) * np.int32(resolution) + np.int32(u) if inside else np.int32(-1)
        rec.u[col], rec.v[col], rec.depth[col], rec.bias[col] = u, v, d, bias
        rec.ddu[col] = ddu if use_plane else 0.0
        rec.ddv[col] = ddv if use_plane else 0.0


@njit(cache=True, inline="always")
def plane_gradient(light, r, linear):
    """Per-texel change (along u, along v) of receiver ``r``'s tangent-plane depth in the map.

    Across a plane, window depth is affine in (u, v) (and so is 1/linear depth for perspective
    lights, linear depth for orthographic ones), with the closed-form gradient below: the plane
    n.X = c in the face's view space, met by the light ray through NDC (x, y). Returns (0, 0)
    when the plane is seen edge-on. With ``linear``: of 1/linear depth (perspective) or
    linear depth (orthographic), else of window depth.
    """
    nx, ny, nz = r.n
    m = light.view_from_world[r.face]
    proj = light.clip_from_view
    vnx = m[0, 0] * nx + m[0, 1] * ny + m[0, 2] * nz
    vny = m[1, 0] * nx + m[1, 1] * ny + m[1, 2] * nz
    vnz = m[2, 0] * nx + m[2, 1] * ny + m[2, 2] * nz
    to_u = 2.0 / (light.resolution * proj[0, 0])  # d(view x per unit z, or view x) / du
    to_v = -2.0 / (light.resolution * proj[1, 1])  # rows grow downwards
    if light.ltype == DIRECTIONAL:
        if abs(vnz) < EDGE_ON:
            return 0.0, 0.0
        # z_view = (c - n_x x - n_y y) / n_z along rays parallel to the view axis.
        dz_du, dz_dv = -vnx / vnz * to_u, -vny / vnz * to_v
        if linear:
            return -dz_du, -dz_dv
        return 0.5 * proj[2, 2] * dz_du, 0.5 * proj[2, 2] * dz_dv
    vqx, vqy, vqz = transform_point(m, r.q[0], r.q[1], r.q[2])
    c = vnx * vqx + vny * vqy + vnz * vqz
    if abs(c) < EDGE_ON * (abs(vqx) + abs(vqy) + abs(vqz)):
        return 0.0, 0.0
    # The ray t (x / P00, y / P11, -1) meets the plane at 1/t = n . (x / P00, y / P11, -1) / c.
    dinv_du, dinv_dv = vnx / c * to_u, vny / c * to_v
    if linear:
        return dinv_du, dinv_dv
    # z_ndc = -P22 + P23 / t, window depth = z_ndc / 2 + 1/2.
    return 0.5 * proj[2, 3] * dinv_du, 0.5 * proj[2, 3] * dinv_dv


@njit(cache=True, inline="always")
def bilinear_footprint(u, v):
    """The 2 x 2 texel footprint of map position (u, v): the lower texel centre's index
    offsets (iu, iv) as floats (centres at iu + 0.5, iu + 1.5) and the weights (fu, fv)."""
    bu = u - 0.5
    bv = v - 0.5
    iu = math.floor(bu)
    iv = math.floor(bv)
    return iu, iv, bu - iu, bv - iv


@njit(cache=True, inline="always")
def bilinear_blend(c00, c10, c01, c11, fu, fv):
    """Bilinear weighting of four corner values (c_ij: column i, row j of the footprint)."""
    return (c00 * (1.0 - fu) + c10 * fu) * (1.0 - fv) + (c01 * (1.0 - fu) + c11 * fu) * fv


@njit(cache=True, inline="always")
def footprint_corner(corner, iu, iv, fu, fv):
    """Map position (texel centre) and bilinear weight of corner 0..3 (bit 0: +u, bit 1: +v)."""
    cu = iu + 0.5 + (corner & 1)
    cv = iv + 0.5 + (corner >> 1)
    weight = (fu if corner & 1 else 1.0 - fu) * (fv if corner >> 1 else 1.0 - fv)
    return cu, cv, weight


@njit(cache=True, inline="always")
def footprint_on_face(iu, iv, resolution):
    """True when all four texels of the footprint lie on the receiver's face."""
    c0, r0 = int(iu), int(iv)
    return 0 <= c0 and c0 + 1 < resolution and 0 <= r0 and r0 + 1 < resolution
