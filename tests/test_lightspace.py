"""shadowlab.core.lightspace: the light-space lookups (Numba device functions called from
Python) against independent NumPy projections.

Every lookup takes the light as one ``LightSpace`` record (``light_space(sm)``); ``Lookups``
below binds a record to a light and holds the independent NumPy versions.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from shadowlab.core import lightspace
from shadowlab.core.buffers import ShadowMap
from shadowlab.core.scene import Light
from shadowlab.vocab.constants import LIGHT_TYPE_CODES
from shadowlab.vocab.transforms import window_depth_from_view_depth

SETTINGS = settings(max_examples=40, deadline=None)
RES = 64


class Lookups:
    """A shadow-map light and the lightspace functions bound to its LightSpace record."""

    def __init__(self, light: Light, resolution: int = RES):
        self.light = light
        faces = light.faces
        depth = np.ones((faces, resolution, resolution), dtype=np.float32)
        self.sm = ShadowMap(depth=depth, second_depth=depth.copy(), linear_depth=np.full_like(depth, np.inf),
                            triangle_id=np.full(depth.shape, -1, np.int32), light_view=light.view_from_world,
                            light_proj=light.clip_from_view, light_type=light.type, near=light.near, far=light.far,
                            position=np.asarray(light.position, dtype=np.float64), size=light.size,
                            angular_size_deg=light.angular_size_deg)
        self.R = resolution
        self.views = np.ascontiguousarray(light.view_from_world, dtype=np.float64)
        self.views_inv = np.ascontiguousarray(np.linalg.inv(self.views))
        self.proj = np.ascontiguousarray(light.clip_from_view, dtype=np.float64)
        self.ltype = LIGHT_TYPE_CODES[light.type]
        self.pos = np.asarray(light.position, dtype=np.float64)
        self.record = lightspace.light_space(self.sm)

    def face_of_point(self, x, y, z):
        return lightspace.face_of_point(self.record, x, y, z)

    def project(self, face, x, y, z):
        return lightspace.project_in_face(self.record, face, x, y, z)

    def texel_ray(self, face, u, v):
        return lightspace.texel_ray(self.record, face, u, v)

    def resolve(self, face, u, v, locate=False):
        f = lightspace.locate_texel if locate else lightspace.resolve_texel
        return f(self.record, face, u, v)

    def receiver_depth(self, face, u, v, tap_face, p, n, use_plane, linear):
        p, n = tuple(map(float, p)), tuple(map(float, n))
        return lightspace.receiver_depth_at_tap(self.record, face, u, v, tap_face, p, n, use_plane, linear)

    # Independent NumPy versions -----------------------------------------------------------

    def np_project(self, face, point):
        """(u, v, window depth, linear depth) of a world point by the 4x4 matrices."""
        view = self.views[face] @ np.append(point, 1.0)
        clip = self.proj @ view
        ndc = clip[:3] / clip[3]
        return (ndc[0] + 1) / 2 * self.R, (1 - ndc[1]) / 2 * self.R, 0.5 * ndc[2] + 0.5, -view[2]

    def np_unproject(self, face, u, v, ndc_z):
        """The world point of map position (u, v) of ``face`` at NDC depth ``ndc_z``."""
        ndc = np.array([2 * u / self.R - 1, 1 - 2 * v / self.R, ndc_z, 1.0])
        w = np.linalg.inv(self.proj @ self.views[face]) @ ndc
        return w[:3] / w[3]


def make_light(kind, position, target=(0.0, 0.0, 0.0), fov=60.0, near=0.5, far=30.0, half_extent=6.0):
    position = np.asarray(position, dtype=np.float64)
    if kind == "point":
        return Light(type="point", position=position, near=near, far=far, resolution=RES)
    target = np.asarray(target, dtype=np.float64)
    forward = (target - position) / np.linalg.norm(target - position)
    up = np.array([0.0, 1.0, 0.0]) if abs(forward[1]) < 0.9 else np.array([0.0, 0.0, -1.0])
    return Light(type=kind, position=position, target=target, up=up, fov_y_deg=fov, near=near, far=far,
                 half_extent=half_extent, resolution=RES)


@st.composite
def lights(draw, kinds=("spot", "directional", "point")):
    kind = draw(st.sampled_from(kinds))
    position = np.array([draw(st.floats(-5, 5)), draw(st.floats(3, 8)), draw(st.floats(-5, 5))])
    target = np.array([draw(st.floats(-2, 2)), 0.0, draw(st.floats(-2, 2))])
    return Lookups(make_light(kind, position, target, fov=draw(st.floats(20, 120))))


def cube_face_np(d):
    """GL face of a direction by the major axis, ties towards the lower face (x, then y, then z)."""
    axis = int(np.argmax(np.abs(d)))
    return 2 * axis + (0 if d[axis] >= 0 else 1)


texel_pos = st.floats(0.0, RES, exclude_max=True)


# ---------------------------------------------------------------------------------------
# projection and rays


@SETTINGS
@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3), st.integers(0, 15).map(lambda i: np.eye(4) + 0.1 * i))
def test_transform_point(x, y, z, m):
    m = np.ascontiguousarray(m)
    m[0, 3], m[2, 1] = 2.5, -0.75
    got = lightspace.transform_point(m, x, y, z)
    np.testing.assert_allclose(got, (m @ [x, y, z, 1.0])[:3], atol=1e-12)


@SETTINGS
@given(lights(), st.data(), texel_pos, texel_pos, st.floats(0.05, 0.95))
def test_project_in_face_round_trips_with_texel_ray(ls, data, u, v, s):
    """A point on the ray through (u, v) projects back to (u, v), at the ray's parameter as
    linear depth, with the window depth of that linear depth."""
    face = data.draw(st.integers(0, ls.light.faces - 1))
    ox, oy, oz, dx, dy, dz = ls.texel_ray(face, u, v)
    t = ls.light.near + s * (ls.light.far - ls.light.near)
    point = np.array([ox, oy, oz]) + t * np.array([dx, dy, dz])
    pu, pv, depth, lin, ok = ls.project(face, *point)
    assert ok
    assert math.isclose(pu, u, abs_tol=1e-7) and math.isclose(pv, v, abs_tol=1e-7)
    # The ray's direction has unit length along the view axis: t is the linear depth.
    assert math.isclose(lin, t, rel_tol=1e-9)
    assert math.isclose(depth, float(window_depth_from_view_depth(lin, ls.proj)), abs_tol=1e-9)
    assert lightspace.in_depth_range(depth)
    # And the NumPy projection agrees.
    nu, nv, nd, nl = ls.np_project(face, point)
    np.testing.assert_allclose([pu, pv, depth, lin], [nu, nv, nd, nl], atol=1e-7)
    if ls.light.type == "point" and 1e-6 < u < RES - 1e-6 and 1e-6 < v < RES - 1e-6:
        assert ls.face_of_point(*point) == face  # strictly inside a face: its axis is the major one


@SETTINGS
@given(lights(("spot", "point")), st.data(), st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3))
def test_points_behind_a_perspective_face_are_not_ok(ls, data, x, y, z):
    face = data.draw(st.integers(0, ls.light.faces - 1))
    view = ls.views[face] @ [x, y, z, 1.0]
    assume(abs(view[2]) > 1e-9)
    *_, lin, ok = ls.project(face, x, y, z)
    assert ok == (view[2] < 0)
    assert math.isclose(lin, -view[2], rel_tol=1e-12, abs_tol=1e-12)


def test_directional_rays_are_parallel_and_start_on_the_light_plane():
    ls = Lookups(make_light("directional", [3.0, 8.0, -2.0]))
    forward = ls.light.basis()[2]
    for u, v in ((0.0, 0.0), (10.5, 40.25), (63.9, 0.5)):
        ox, oy, oz, dx, dy, dz = ls.texel_ray(0, u, v)
        np.testing.assert_allclose([dx, dy, dz], forward, atol=1e-12)
        assert abs(ls.views[0][2] @ [ox, oy, oz, 1.0]) < 1e-9  # view z = 0


def test_in_depth_range():
    assert lightspace.in_depth_range(0.0) and lightspace.in_depth_range(1.0) and lightspace.in_depth_range(0.5)
    assert not lightspace.in_depth_range(-1e-12) and not lightspace.in_depth_range(1.0 + 1e-12)
    assert not lightspace.in_depth_range(np.nan)


# ---------------------------------------------------------------------------------------
# faces


@SETTINGS
@given(st.floats(-10, 10), st.floats(-10, 10), st.floats(-10, 10))
def test_cube_face_of_picks_the_major_axis(dx, dy, dz):
    face = lightspace.cube_face_of(dx, dy, dz)
    assert face == cube_face_np(np.array([dx, dy, dz]))
    d = np.abs([dx, dy, dz])
    assert d[face // 2] == d.max()


@pytest.mark.parametrize("d, face", [
    ((1.0, 1.0, 0.5), 0), ((-1.0, 1.0, 0.5), 1), ((1.0, -1.0, 0.5), 0),   # x and y tie: x
    ((0.5, 1.0, 1.0), 2), ((0.5, -1.0, 1.0), 3), ((0.5, 1.0, -1.0), 2),   # y and z tie: y
    ((1.0, 0.0, 1.0), 0), ((-1.0, 0.0, -1.0), 1),                         # x and z tie: x
    ((1.0, 1.0, 1.0), 0), ((-2.0, -2.0, -2.0), 1),                        # all three: x
    ((0.0, 0.0, 0.0), 0), ((-0.0, 0.0, 0.0), 0),                          # zero: +X (sign test is >= 0)
    ((0.0, 0.0, -3.0), 5), ((0.0, 2.0, 0.0), 2), ((0.0, -2.0, 0.0), 3), ((0.0, 0.0, 1e-300), 4),
])
def test_cube_face_of_tie_rules(d, face):
    assert lightspace.cube_face_of(*d) == face


@SETTINGS
@given(lights(), st.floats(-6, 6), st.floats(-6, 6), st.floats(-6, 6))
def test_face_of_point(ls, x, y, z):
    face = ls.face_of_point(x, y, z)
    if ls.light.type != "point":
        assert face == 0
        return
    d = np.array([x, y, z]) - ls.pos
    assert face == cube_face_np(d)
    assume(np.linalg.norm(d) > 1e-6)
    # The point is inside the chosen face's frustum.
    u, v, depth, lin, ok = ls.project(face, x, y, z)
    assert ok and -1e-6 <= u <= RES + 1e-6 and -1e-6 <= v <= RES + 1e-6


# ---------------------------------------------------------------------------------------
# resolve_texel / locate_texel


@SETTINGS
@given(lights(), st.data(), texel_pos, texel_pos)
def test_resolve_texel_on_the_map(ls, data, u, v):
    face = data.draw(st.integers(0, ls.light.faces - 1))
    for locate in (False, True):
        assert tuple(ls.resolve(face, u, v, locate)) == (face, int(v), int(u), True)


@SETTINGS
@given(lights(("spot", "directional")), st.floats(-2 * RES, 3 * RES), st.floats(-2 * RES, 3 * RES))
def test_resolve_texel_off_a_single_map_is_not_ok(ls, u, v):
    assume(not (0.0 <= u < RES and 0.0 <= v < RES))
    for locate in (False, True):
        *_, ok = ls.resolve(0, u, v, locate)
        assert not ok


@pytest.mark.parametrize("u, v, ok", [(RES - 1e-9, 0.0, True), (RES, 0.0, False), (-1e-12, 5.0, False),
                                      (5.0, RES, False), (0.0, 0.0, True)])
def test_resolve_texel_edges_of_a_spot_map(u, v, ok):
    ls = Lookups(make_light("spot", [0.0, 5.0, 0.0]))
    assert ls.resolve(0, u, v)[3] == ok


@SETTINGS
@given(st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3)), st.integers(0, 5),
       st.floats(-0.9 * RES, 1.9 * RES), st.floats(-0.9 * RES, 1.9 * RES))
def test_resolve_texel_off_a_cube_face_continues_on_the_neighbour(position, face, u, v):
    """Off a face, the texel found is the one of the neighbouring face that contains the
    continued direction (the ray through (u, v) of the original face)."""
    assume(not (0.0 <= u < RES and 0.0 <= v < RES))
    ls = Lookups(make_light("point", position))
    new_face, row, col, ok = ls.resolve(face, u, v)
    assert ok
    # The continued direction, by unprojecting (u, v) from the original face.
    direction = ls.np_unproject(face, u, v, 0.0) - ls.pos
    expected_face = cube_face_np(direction)
    d = np.abs(direction)
    assume(np.sort(d)[-1] - np.sort(d)[-2] > 1e-9 * d.max())  # not on a cube edge
    assert new_face == expected_face
    assert new_face != face
    nu, nv, _, _ = ls.np_project(new_face, ls.pos + direction)
    assume(min(abs(nu - round(nu)), abs(nv - round(nv))) > 1e-6)  # not on a texel boundary
    assert col == min(max(math.floor(nu), 0), RES - 1)
    assert row == min(max(math.floor(nv), 0), RES - 1)
    assert -1e-6 <= nu <= RES + 1e-6 and -1e-6 <= nv <= RES + 1e-6
    assert tuple(ls.resolve(face, u, v, locate=True)) == (new_face, row, col, True)


def test_resolve_texel_crosses_the_cube_edges_into_the_expected_faces():
    ls = Lookups(make_light("point", [0.0, 0.0, 0.0]))
    half = RES / 2
    # +X face (looking along +X, up -Y): u grows towards -Z, v towards +Y (rows go down the view).
    assert ls.resolve(0, RES + 0.5, half)[0] == 5    # right of +X: -Z
    assert ls.resolve(0, -0.5, half)[0] == 4         # left of +X: +Z
    assert ls.resolve(0, half, -0.5)[0] == 3         # above +X in the image (-Y up): -Y
    assert ls.resolve(0, half, RES + 0.5)[0] == 2    # below: +Y
    # Just across an edge the texel is on the neighbour's matching edge.
    face, row, col, ok = ls.resolve(0, RES + 0.5, half + 0.25)
    assert (face, row, col, ok) == (5, int(half + 0.25), 0, True)


# ---------------------------------------------------------------------------------------
# receiver_depth_at_tap


@st.composite
def receiver_cases(draw):
    ls = draw(lights())
    face = draw(st.integers(0, ls.light.faces - 1))
    pu, pv = draw(st.floats(8, RES - 8)), draw(st.floats(8, RES - 8))
    s = draw(st.floats(0.1, 0.6))
    ox, oy, oz, dx, dy, dz = ls.texel_ray(face, pu, pv)
    ray = np.array([dx, dy, dz])
    p = np.array([ox, oy, oz]) + (ls.light.near + s * (ls.light.far - ls.light.near)) * ray
    normal = np.array([draw(st.floats(-1, 1)) for _ in range(3)])
    assume(np.linalg.norm(normal) > 0.1)
    normal /= np.linalg.norm(normal)
    assume(abs(normal @ ray) / np.linalg.norm(ray) > 0.3)  # not edge-on to the light
    du, dv = draw(st.floats(-6, 6)), draw(st.floats(-6, 6))
    return ls, face, pu, pv, p, normal, pu + du, pv + dv


@SETTINGS
@given(receiver_cases())
def test_receiver_depth_with_the_plane_is_the_planes_depth_at_the_tap(case):
    ls, face, pu, pv, p, n, tu, tv = case
    # The tap's ray (unprojected from the map position) meets the receiver's plane at h.
    a, b = ls.np_unproject(face, tu, tv, -1.0), ls.np_unproject(face, tu, tv, 1.0)
    t = n @ (p - a) / (n @ (b - a))
    h = a + t * (b - a)
    _, _, h_depth, h_lin = ls.np_project(face, h)
    assume(0.05 < h_depth < 0.999 and h_lin > ls.light.near)
    depth = ls.receiver_depth(face, tu, tv, face, p, n, True, False)
    lin = ls.receiver_depth(face, tu, tv, face, p, n, True, True)
    assert math.isclose(depth, h_depth, abs_tol=1e-8)
    assert math.isclose(lin, h_lin, rel_tol=1e-7)
    # Unprojecting (u, v, depth) lands on the plane.
    back = ls.np_unproject(face, tu, tv, 2 * depth - 1)
    assert abs(n @ (back - p)) < 1e-5 * (1 + np.linalg.norm(p))
    # At the receiver's own map position the plane's depth is the receiver's.
    own_u, own_v, own_depth, own_lin, _ = ls.project(face, *p)
    assert math.isclose(ls.receiver_depth(face, own_u, own_v, face, p, n, True, False), own_depth, abs_tol=1e-9)


@SETTINGS
@given(receiver_cases())
def test_receiver_depth_without_the_plane_is_the_receivers_own(case):
    ls, face, pu, pv, p, n, tu, tv = case
    _, _, depth, lin, _ = ls.project(face, *p)
    assert math.isclose(ls.receiver_depth(face, tu, tv, face, p, n, False, False), depth, abs_tol=1e-12)
    assert math.isclose(ls.receiver_depth(face, tu, tv, face, p, n, False, True), lin, rel_tol=1e-12)


def test_receiver_depth_falls_back_to_the_point_when_the_ray_misses_the_plane():
    # A spot light looking straight down: the central ray is exactly -Y; a vertical plane
    # (normal +X) is parallel to it.
    ls = Lookups(make_light("spot", [0.0, 6.0, 0.0]))
    p = np.array([0.3, 1.0, -0.2])
    _, _, own, own_lin, _ = ls.project(0, *p)
    n = np.array([1.0, 0.0, 0.0])
    assert ls.receiver_depth(0, RES / 2, RES / 2, 0, p, n, True, False) == own
    # A plane the tap's ray meets behind the light (at y = 8 > 6) is not used either.
    steep = np.array([70.0 / 3.0, 1.0, 0.0])
    steep /= np.linalg.norm(steep)
    assert abs(steep @ (np.array([0.0, 8.0, 0.0]) - p)) < 1e-12
    assert ls.receiver_depth(0, RES / 2, RES / 2, 0, p, steep, True, False) == own
    assert ls.receiver_depth(0, RES / 2, RES / 2, 0, p, steep, True, True) == own_lin


def test_receiver_depth_is_nan_behind_the_tap_face():
    ls = Lookups(make_light("point", [0.0, 0.0, 0.0]))
    p = np.array([2.0, 0.1, -0.3])  # in the +X face
    assert ls.face_of_point(*p) == 0
    assert math.isnan(ls.receiver_depth(0, 10.0, 10.0, 1, p, (1.0, 0.0, 0.0), False, False))  # -X face
    assert not math.isnan(ls.receiver_depth(0, 10.0, 10.0, 0, p, (1.0, 0.0, 0.0), False, False))


# ---------------------------------------------------------------------------------------
# plane_depth_along_ray


@SETTINGS
@given(st.lists(st.floats(-3, 3), min_size=12, max_size=12))
def test_plane_depth_along_ray(values):
    p, n, o, d = (np.array(values[i:i + 3]) for i in range(0, 12, 3))
    assume(np.linalg.norm(n) > 0.1 and np.linalg.norm(d) > 0.1)
    hx, hy, hz, ok = lightspace.plane_depth_along_ray(*(tuple(map(float, a)) for a in (p, n, o, d)))
    denom = n[0] * d[0] + n[1] * d[1] + n[2] * d[2]
    assume(not 0.5e-12 < abs(denom) < 2e-12)
    if abs(denom) < 1e-12:
        assert not ok
        return
    t = (n[0] * (p[0] - o[0]) + n[1] * (p[1] - o[1]) + n[2] * (p[2] - o[2])) / denom
    assume(abs(t) > 1e-9 or t == 0.0)
    assert ok == (t > 0)
    if ok:
        np.testing.assert_allclose([hx, hy, hz], o + t * d, atol=1e-9 * (1 + abs(t)))
        assert abs(n @ (np.array([hx, hy, hz]) - p)) < 1e-8 * (1 + abs(t)) * (1 + np.abs(d).max())


# ---------------------------------------------------------------------------------------
# the kernels' view of a shadow map


@pytest.mark.parametrize("kind", ["spot", "directional", "point"])
def test_light_record_shapes(kind):
    ls = Lookups(make_light(kind, [1.0, 6.0, 2.0]))
    faces = 6 if kind == "point" else 1
    if hasattr(lightspace, "light_space"):
        rec = lightspace.light_space(ls.sm)
        views, views_inv, proj, ltype, position = (rec.view_from_world, rec.world_from_view, rec.clip_from_view,
                                                   rec.ltype, rec.position)
        assert rec.resolution == RES and isinstance(rec.resolution, int)
        assert math.isclose(rec.texel_factor, ls.sm.texel_world_size)
        assert (rec.near, rec.far) == (ls.light.near, ls.light.far)
    else:
        views, views_inv, proj, ltype, position = lightspace.light_arrays(ls.sm)
    assert views.shape == (faces, 4, 4) and views_inv.shape == (faces, 4, 4) and proj.shape == (4, 4)
    assert position.shape == (3,)
    for a in (views, views_inv, proj, position):
        assert a.dtype == np.float64
    for a in (views, views_inv, proj):
        assert a.flags.c_contiguous
    np.testing.assert_allclose(views @ views_inv, np.broadcast_to(np.eye(4), (faces, 4, 4)), atol=1e-12)
    np.testing.assert_array_equal(views, ls.light.view_from_world)
    np.testing.assert_array_equal(proj, ls.light.clip_from_view)
    assert ltype == LIGHT_TYPE_CODES[kind]
    np.testing.assert_array_equal(position, ls.light.position)
