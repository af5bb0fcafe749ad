"""Light-space lookups shared by every visibility technique (Numba device functions).

A world point P is projected into the shadow map as (face, u, v, depth): ``u`` grows with
columns and ``v`` with rows (row 0 at the top of the face's view), both in texel units with
texel centres at +0.5; ``depth`` is the window depth of P in that face. Spot and
directional lights have one face; a point light has six (GL order +X -X +Y -Y +Z -Z) and
P goes to the face of the major axis of P - light, ties resolved towards the lower face.

A lookup outside a spot or directional map is "outside": lit, and not a blocker. A point
light's lookup that leaves a face continues on the neighbouring face (the texel position
becomes a direction, which selects the face it falls in), so filters cross cube edges.

Every lookup takes the light as one :class:`LightSpace` record (``light_space(sm)``).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from ..vocab.constants import DIRECTIONAL, LIGHT_TYPE_CODES, POINT


class LightSpace(NamedTuple):
    """The light as the kernels see it (a Numba record; build it with :func:`light_space`).

    view_from_world: (F, 4, 4) float64 per face; world_from_view its inverse;
    clip_from_view: (4, 4) float64; ltype: SPOT, DIRECTIONAL or POINT; position: (3,) world;
    resolution: map side in texels; texel_factor: world width of a texel (at unit distance
    for perspective lights: multiply by the linear depth); near, far: the light's planes.
    """

    view_from_world: np.ndarray
    world_from_view: np.ndarray
    clip_from_view: np.ndarray
    ltype: int
    position: np.ndarray
    resolution: int
    texel_factor: float
    near: float
    far: float


@njit(cache=True, inline="always")
def transform_point(m, x, y, z):
    """(m @ [x, y, z, 1])[:3] and the w row, for a 4x4 matrix ``m``."""
    return (m[0, 0] * x + m[0, 1] * y + m[0, 2] * z + m[0, 3],
            m[1, 0] * x + m[1, 1] * y + m[1, 2] * z + m[1, 3],
            m[2, 0] * x + m[2, 1] * y + m[2, 2] * z + m[2, 3])


@njit(cache=True, inline="always")
def cube_face_of(dx, dy, dz):
    """GL cube face index of direction (dx, dy, dz): the face of its major axis."""
    ax, ay, az = abs(dx), abs(dy), abs(dz)
    if ax >= ay and ax >= az:
        return 0 if dx >= 0.0 else 1
    if ay >= az:
        return 2 if dy >= 0.0 else 3
    return 4 if dz >= 0.0 else 5


@njit(cache=True, inline="always")
def face_of_point(light, x, y, z):
    """The shadow-map face that sees world point (x, y, z)."""
    if light.ltype != POINT:
        return 0
    return cube_face_of(x - light.position[0], y - light.position[1], z - light.position[2])


@njit(cache=True, inline="always")
def face_matrices(light, face):
    """``face``'s view_from_world (rows 0-2) and the clip_from_view matrix as flat tuples of 12
    and 16 floats, row-major: read once before a loop over pixels, they stay in registers
    (a matrix read from the record is re-read per pixel, as any store might change it)."""
    m, p = light.view_from_world[face], light.clip_from_view
    return ((m[0, 0], m[0, 1], m[0, 2], m[0, 3], m[1, 0], m[1, 1], m[1, 2], m[1, 3],
             m[2, 0], m[2, 1], m[2, 2], m[2, 3]),
            (p[0, 0], p[0, 1], p[0, 2], p[0, 3], p[1, 0], p[1, 1], p[1, 2], p[1, 3],
             p[2, 0], p[2, 1], p[2, 2], p[2, 3], p[3, 0], p[3, 1], p[3, 2], p[3, 3]))


@njit(cache=True, inline="always")
def project_with(view, proj, resolution, x, y, z):
    """:func:`project_in_face` with the face's matrices given as :func:`face_matrices` tuples,
    for loops that read them once: the same operations in the same order. project_in_face
    keeps its own body: built on these tuples (with light_direction likewise), it made the
    first vsm ~1 s slower to compile, as every kernel inlining it re-types the 28 values
    (tests/test_comparison.py holds the two equal)."""
    vx = view[0] * x + view[1] * y + view[2] * z + view[3]
    vy = view[4] * x + view[5] * y + view[6] * z + view[7]
    vz = view[8] * x + view[9] * y + view[10] * z + view[11]
    cx = proj[0] * vx + proj[1] * vy + proj[2] * vz + proj[3]
    cy = proj[4] * vx + proj[5] * vy + proj[6] * vz + proj[7]
    cz = proj[8] * vx + proj[9] * vy + proj[10] * vz + proj[11]
    cw = proj[12] * vx + proj[13] * vy + proj[14] * vz + proj[15]
    if cw <= 0.0:
        return 0.0, 0.0, 0.0, -vz, False
    u = (cx / cw + 1.0) * 0.5 * resolution
    v = (1.0 - cy / cw) * 0.5 * resolution
    return u, v, 0.5 * cz / cw + 0.5, -vz, True


@njit(cache=True, inline="always")
def project_in_face(light, face, x, y, z):
    """(u, v, window depth, linear depth, ok) of world point (x, y, z) in ``face``.

    ok is False when the point is not in front of the face's camera. Linear depth is the
    distance along the face's view axis (-z_view) in world units.
    """
    proj = light.clip_from_view
    vx, vy, vz = transform_point(light.view_from_world[face], x, y, z)
    cx = proj[0, 0] * vx + proj[0, 1] * vy + proj[0, 2] * vz + proj[0, 3]
    cy = proj[1, 0] * vx + proj[1, 1] * vy + proj[1, 2] * vz + proj[1, 3]
    cz = proj[2, 0] * vx + proj[2, 1] * vy + proj[2, 2] * vz + proj[2, 3]
    cw = proj[3, 0] * vx + proj[3, 1] * vy + proj[3, 2] * vz + proj[3, 3]
    if cw <= 0.0:
        return 0.0, 0.0, 0.0, -vz, False
    u = (cx / cw + 1.0) * 0.5 * light.resolution
    v = (1.0 - cy / cw) * 0.5 * light.resolution
    return u, v, 0.5 * cz / cw + 0.5, -vz, True


@njit(cache=True, inline="always")
def in_depth_range(depth):
    """True where a window depth lies inside the light frustum's [near, far] slab."""
    return 0.0 <= depth <= 1.0


@njit(cache=True)
def texel_ray(light, face, u, v):
    """World-space ray (origin, direction) of the light through map position (u, v) of ``face``."""
    proj, resolution = light.clip_from_view, light.resolution
    x_ndc = 2.0 * u / resolution - 1.0
    y_ndc = 1.0 - 2.0 * v / resolution
    m = light.world_from_view[face]
    if light.ltype == DIRECTIONAL:
        # glOrtho: view-space x = (x_ndc - m03) / m00; rays run along -Z of view space.
        vx = (x_ndc - proj[0, 3]) / proj[0, 0]
        vy = (y_ndc - proj[1, 3]) / proj[1, 1]
        ox, oy, oz = transform_point(m, vx, vy, 0.0)
        return ox, oy, oz, -m[0, 2], -m[1, 2], -m[2, 2]
    # gluPerspective-style: x_ndc = P00 x/(-z) - P02 (P02 = 0 unless the frustum is off-centre).
    vx = (x_ndc + proj[0, 2]) / proj[0, 0]
    vy = (y_ndc + proj[1, 2]) / proj[1, 1]
    dx = m[0, 0] * vx + m[0, 1] * vy - m[0, 2]
    dy = m[1, 0] * vx + m[1, 1] * vy - m[1, 2]
    dz = m[2, 0] * vx + m[2, 1] * vy - m[2, 2]
    return m[0, 3], m[1, 3], m[2, 3], dx, dy, dz


@njit(cache=True)
def resolve_texel(light, face, u, v):
    """(face, row, col, ok) of the texel containing map position (u, v) of ``face``.

    Off the map: not ok for spot/directional lights; the neighbouring face for point lights.
    """
    resolution, proj = light.resolution, light.clip_from_view
    if 0.0 <= u < resolution and 0.0 <= v < resolution:
        return face, int(v), int(u), True
    if light.ltype != POINT:
        return face, 0, 0, False
    ox, oy, oz, dx, dy, dz = texel_ray(light, face, u, v)
    new_face = cube_face_of(dx, dy, dz)
    m = light.view_from_world[new_face]
    vx = m[0, 0] * dx + m[0, 1] * dy + m[0, 2] * dz
    vy = m[1, 0] * dx + m[1, 1] * dy + m[1, 2] * dz
    vz = m[2, 0] * dx + m[2, 1] * dy + m[2, 2] * dz
    nu = (vx / (-vz) * proj[0, 0] - proj[0, 2] + 1.0) * 0.5 * resolution
    nv = (1.0 - (vy / (-vz) * proj[1, 1] - proj[1, 2])) * 0.5 * resolution
    col = min(max(int(nu), 0), resolution - 1)
    row = min(max(int(nv), 0), resolution - 1)
    return new_face, row, col, True


@njit(cache=True, inline="always")
def locate_texel(light, face, u, v):
    """``resolve_texel`` with the common case (on the face) inlined into the caller's loop."""
    if 0.0 <= u < light.resolution and 0.0 <= v < light.resolution:
        return face, int(v), int(u), True
    return resolve_texel(light, face, u, v)


@njit(cache=True)
def plane_depth_along_ray(p, n, o, d):
    """World point where the ray (o, d) meets the plane through p with normal n, and ok
    (all (x, y, z) tuples)."""
    px, py, pz = p
    nx, ny, nz = n
    ox, oy, oz = o
    dx, dy, dz = d
    denom = nx * dx + ny * dy + nz * dz
    if abs(denom) < 1e-12:
        return 0.0, 0.0, 0.0, False
    t = (nx * (px - ox) + ny * (py - oy) + nz * (pz - oz)) / denom
    if t <= 0.0:
        return 0.0, 0.0, 0.0, False
    return ox + t * dx, oy + t * dy, oz + t * dz, True


@njit(cache=True)
def receiver_depth_at_tap(light, face, u, v, tap_face, p, n, use_plane, linear):
    """Depth of the receiver to compare at a filter tap landing in ``tap_face``.

    Without ``use_plane``: the receiver point's own depth in ``tap_face``. With it (the
    receiver-plane depth bias): the depth where the tap's light ray meets the receiver's
    tangent plane, so a sloped receiver does not shadow itself inside a wide filter.
    ``p`` and ``n`` are the receiver's world point and unit normal as (x, y, z) tuples.
    Returns window depth, or linear depth when ``linear``; NaN when not comparable.
    """
    qx, qy, qz = p
    if use_plane:
        ox, oy, oz, dx, dy, dz = texel_ray(light, face, u, v)
        hx, hy, hz, ok = plane_depth_along_ray(p, n, (ox, oy, oz), (dx, dy, dz))
        if ok:
            qx, qy, qz = hx, hy, hz
    tu, tv, depth, lin, ok = project_in_face(light, tap_face, qx, qy, qz)
    if not ok:
        return np.nan
    return lin if linear else depth


def light_space(sm) -> LightSpace:
    """The :class:`LightSpace` record of a ShadowMap: what every technique kernel reads of the light."""
    views = np.ascontiguousarray(sm.light_view, dtype=np.float64)
    return LightSpace(view_from_world=views, world_from_view=np.ascontiguousarray(np.linalg.inv(views)),
                      clip_from_view=np.ascontiguousarray(sm.light_proj, dtype=np.float64),
                      ltype=LIGHT_TYPE_CODES[sm.light_type], position=np.asarray(sm.position, dtype=np.float64),
                      resolution=int(sm.resolution), texel_factor=float(sm.texel_world_size), near=float(sm.near),
                      far=float(sm.far))
