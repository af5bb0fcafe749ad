"""shadowlab.vocab.transforms against the closed forms of gluLookAt, gluPerspective, glOrtho
and the GL cube-map face table."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from shadowlab.vocab.errors import SceneError
from shadowlab.vocab.transforms import (CUBE_FACE_AXES, cube_face_views, look_at, look_at_basis, ortho, perspective,
                                        window_depth_from_view_depth)

SETTINGS = settings(max_examples=40, deadline=None)

coord = st.floats(-20.0, 20.0, allow_nan=False, allow_infinity=False)
vec3 = st.tuples(coord, coord, coord).map(np.array)


def h(p):
    """Homogeneous column [x, y, z, 1]."""
    return np.append(np.asarray(p, dtype=np.float64), 1.0)


def apply(m, p):
    """m @ [p, 1], divided by w."""
    q = m @ h(p)
    return q[:3] / q[3]


def sin_between(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.linalg.norm(np.cross(a, b)) / (np.linalg.norm(a) * np.linalg.norm(b))


def glu_look_at(eye, center, up):
    """gluLookAt as the GLU man page writes it: M = [s; u; -f] then a translation by -eye."""
    f = (center - eye) / np.linalg.norm(center - eye)
    up = up / np.linalg.norm(up)
    s = np.cross(f, up)
    s = s / np.linalg.norm(s)
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    t = np.eye(4)
    t[:3, 3] = -eye
    return m @ t


def well_posed(eye, target, up):
    return np.linalg.norm(target - eye) > 1e-2 and np.linalg.norm(up) > 1e-2 and sin_between(target - eye, up) > 1e-2


# ---------------------------------------------------------------------------------------
# look_at / look_at_basis


@SETTINGS
@given(vec3, vec3, vec3)
def test_look_at_maps_eye_to_origin_and_target_onto_minus_z(eye, target, up):
    assume(well_posed(eye, target, up))
    m = look_at(eye, target, up)
    assert m.shape == (4, 4) and m.dtype == np.float64
    scale = 1.0 + np.abs(eye).max() + np.abs(target).max()
    np.testing.assert_allclose(apply(m, eye), 0.0, atol=1e-12 * scale)
    distance = np.linalg.norm(target - eye)
    np.testing.assert_allclose(apply(m, target), [0.0, 0.0, -distance], atol=1e-11 * scale)
    np.testing.assert_array_equal(m[3], [0.0, 0.0, 0.0, 1.0])


@SETTINGS
@given(vec3, vec3, vec3)
def test_look_at_rotation_is_orthonormal_and_proper(eye, target, up):
    assume(well_posed(eye, target, up))
    r = look_at(eye, target, up)[:3, :3]
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert math.isclose(np.linalg.det(r), 1.0, abs_tol=1e-12)  # right-handed: no reflection


@SETTINGS
@given(vec3, vec3, vec3)
def test_look_at_up_vector_handling(eye, target, up):
    """The up vector lands in the view's upper y-z half plane (x = 0, y > 0); its length and
    its component along the view direction do not matter."""
    assume(well_posed(eye, target, up))
    m = look_at(eye, target, up)
    up_view = m[:3, :3] @ (up / np.linalg.norm(up))
    assert abs(up_view[0]) < 1e-12
    assert up_view[1] > 0.0
    forward = (target - eye) / np.linalg.norm(target - eye)
    for other in (3.7 * up, up + 2.5 * forward, up - 0.5 * forward):
        assume(sin_between(other, forward) > 1e-2)
        np.testing.assert_allclose(look_at(eye, target, other), m, atol=1e-9 * (1 + np.abs(eye).max()))


@SETTINGS
@given(vec3, vec3, vec3, st.floats(0.1, 10.0))
def test_look_at_depends_on_the_view_direction_only(eye, target, up, k):
    assume(well_posed(eye, target, up))
    farther = eye + k * (target - eye)
    np.testing.assert_allclose(look_at(eye, farther, up), look_at(eye, target, up),
                               atol=1e-9 * (1 + np.abs(eye).max()))


@SETTINGS
@given(vec3, vec3, vec3)
def test_look_at_matches_glu_and_its_basis(eye, target, up):
    assume(well_posed(eye, target, up))
    m = look_at(eye, target, up)
    np.testing.assert_allclose(m, glu_look_at(eye, target, up), atol=1e-10 * (1 + np.abs(eye).max()))
    right, true_up, forward = look_at_basis(eye, target, up)
    for v in (right, true_up, forward):
        assert math.isclose(np.linalg.norm(v), 1.0, abs_tol=1e-12)
    np.testing.assert_allclose(forward, (target - eye) / np.linalg.norm(target - eye), atol=1e-12)
    np.testing.assert_allclose(np.cross(right, true_up), -forward, atol=1e-12)  # right-handed, looking down -Z
    np.testing.assert_allclose(m[0, :3], right, atol=1e-15)
    np.testing.assert_allclose(m[1, :3], true_up, atol=1e-15)
    np.testing.assert_allclose(m[2, :3], -forward, atol=1e-15)


def test_look_at_standard_camera():
    """A camera at +Z looking at the origin with Y up is the identity rotation."""
    m = look_at([0, 0, 5], [0, 0, 0], [0, 1, 0])
    expected = np.eye(4)
    expected[2, 3] = -5.0
    np.testing.assert_allclose(m, expected, atol=1e-15)


@pytest.mark.parametrize("eye, target, up, words", [
    ([1, 2, 3], [1, 2, 3], [0, 1, 0], "zero length"),
    ([0, 0, 0], [0, 0, 0], [0, 0, 0], "zero length"),
    ([0, 0, 0], [0, 5, 0], [0, 1, 0], "parallel"),
    ([0, 0, 0], [0, 5, 0], [0, -3, 0], "parallel"),
    ([1, 1, 1], [2, 2, 2], [4, 4, 4], "parallel"),
    ([0, 0, 0], [0, 0, -1], [0, 0, 0], "up vector"),
    ([0, 0, 0], [0, 0, -1], [np.nan, 1, 0], "up vector"),
    ([np.nan, 0, 0], [0, 0, -1], [0, 1, 0], "zero length"),
])
def test_degenerate_look_at_raises_scene_error(eye, target, up, words):
    for fn in (look_at, look_at_basis):
        with pytest.raises(SceneError, match=words):
            fn(eye, target, up)


@pytest.mark.parametrize("eps", [0.0, 1e-14, 1e-12])
def test_nearly_parallel_up_is_rejected(eps):
    with pytest.raises(SceneError, match="parallel"):
        look_at([0, 0, 0], [0, 0, -1], [eps, 0, 1.0])


# ---------------------------------------------------------------------------------------
# perspective


fov = st.floats(5.0, 170.0)
aspect = st.floats(0.2, 5.0)
near_far = st.tuples(st.floats(0.01, 5.0), st.floats(1.1, 1000.0)).map(lambda t: (t[0], t[0] * t[1]))


@SETTINGS
@given(fov, aspect, near_far)
def test_perspective_near_and_far_map_to_ndc_minus_one_and_one(fov_y, a, nf):
    near, far = nf
    p = perspective(fov_y, a, near, far)
    assert math.isclose(apply(p, [0, 0, -near])[2], -1.0, abs_tol=1e-9)
    assert math.isclose(apply(p, [0, 0, -far])[2], 1.0, abs_tol=1e-9)
    # Clip w is the view depth (gluPerspective's last row).
    np.testing.assert_array_equal(p[3], [0.0, 0.0, -1.0, 0.0])
    zs = -np.linspace(near, far, 17)
    ndc_z = [apply(p, [0, 0, z])[2] for z in zs]
    assert np.all(np.diff(ndc_z) > 0)  # farther is deeper


@SETTINGS
@given(fov, aspect, near_far, st.floats(0.0, 1.0))
def test_perspective_fov_edges_map_to_ndc_plus_minus_one(fov_y, a, nf, s):
    near, far = nf
    p = perspective(fov_y, a, near, far)
    depth = near + s * (far - near)
    half_h = depth * math.tan(math.radians(fov_y) / 2)
    half_w = half_h * a
    for sx, sy in ((1, 1), (-1, 1), (1, -1), (-1, -1)):
        x, y, _ = apply(p, [sx * half_w, sy * half_h, -depth])
        assert math.isclose(x, sx, abs_tol=1e-9) and math.isclose(y, sy, abs_tol=1e-9)
    assert np.allclose(apply(p, [0, 0, -depth])[:2], 0.0, atol=1e-12)


@SETTINGS
@given(fov, aspect, near_far)
def test_perspective_closed_form(fov_y, a, nf):
    near, far = nf
    f = 1.0 / math.tan(math.radians(fov_y) / 2)
    expected = np.array([[f / a, 0, 0, 0], [0, f, 0, 0],
                         [0, 0, (far + near) / (near - far), 2 * far * near / (near - far)],
                         [0, 0, -1, 0]])
    np.testing.assert_allclose(perspective(fov_y, a, near, far), expected, rtol=1e-13)


# ---------------------------------------------------------------------------------------
# ortho


box = st.tuples(coord, st.floats(0.1, 20.0), coord, st.floats(0.1, 20.0), st.floats(-10.0, 10.0),
                st.floats(0.1, 50.0)).map(lambda t: (t[0], t[0] + t[1], t[2], t[2] + t[3], t[4], t[4] + t[5]))


@SETTINGS
@given(box)
def test_ortho_maps_box_corners_to_plus_minus_one(b):
    left, right, bottom, top, near, far = b
    o = ortho(left, right, bottom, top, near, far)
    np.testing.assert_array_equal(o[3], [0.0, 0.0, 0.0, 1.0])
    for x, sx in ((left, -1), (right, 1)):
        for y, sy in ((bottom, -1), (top, 1)):
            for z, sz in ((-near, -1), (-far, 1)):  # view depth near -> NDC -1, far -> +1
                np.testing.assert_allclose(apply(o, [x, y, z]), [sx, sy, sz], atol=1e-9)
    centre = [(left + right) / 2, (bottom + top) / 2, -(near + far) / 2]
    np.testing.assert_allclose(apply(o, centre), 0.0, atol=1e-9)


@SETTINGS
@given(box)
def test_ortho_closed_form(b):
    l, r, bt, t, n, f = b
    expected = np.array([[2 / (r - l), 0, 0, -(r + l) / (r - l)], [0, 2 / (t - bt), 0, -(t + bt) / (t - bt)],
                         [0, 0, -2 / (f - n), -(f + n) / (f - n)], [0, 0, 0, 1]])
    np.testing.assert_allclose(ortho(l, r, bt, t, n, f), expected, rtol=1e-13, atol=1e-15)


# ---------------------------------------------------------------------------------------
# cube faces

# The GL specification's cube-map face selection table: (major axis, sign, sc, tc) where
# sc and tc are +/- one of rx, ry, rz; s = (sc / |ma| + 1) / 2, t = (tc / |ma| + 1) / 2.
GL_CUBE_TABLE = (
    (0, +1, (-1, 2), (-1, 1)),  # +X: sc = -rz, tc = -ry
    (0, -1, (+1, 2), (-1, 1)),  # -X: sc = +rz, tc = -ry
    (1, +1, (+1, 0), (+1, 2)),  # +Y: sc = +rx, tc = +rz
    (1, -1, (+1, 0), (-1, 2)),  # -Y: sc = +rx, tc = -rz
    (2, +1, (+1, 0), (-1, 1)),  # +Z: sc = +rx, tc = -ry
    (2, -1, (-1, 0), (-1, 1)),  # -Z: sc = -rx, tc = -ry
)


def test_cube_face_axes_table():
    axes = [np.eye(3)[axis] * sign for axis, sign, _, _ in GL_CUBE_TABLE]
    ups = [(0, -1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1), (0, -1, 0), (0, -1, 0)]
    for (direction, up), axis, expected_up in zip(CUBE_FACE_AXES, axes, ups):
        np.testing.assert_array_equal(direction, axis)
        np.testing.assert_array_equal(up, expected_up)


@SETTINGS
@given(vec3)
def test_cube_faces_look_along_their_axes(position):
    views = cube_face_views(position)
    assert views.shape == (6, 4, 4)
    for face, (axis, sign, _, _) in enumerate(GL_CUBE_TABLE):
        m = views[face]
        direction = np.eye(3)[axis] * sign
        np.testing.assert_allclose(apply(m, position), 0.0, atol=1e-12 * (1 + np.abs(position).max()))
        np.testing.assert_allclose(m[:3, :3] @ direction, [0, 0, -1], atol=1e-15)
        up = np.array(CUBE_FACE_AXES[face][1])
        np.testing.assert_allclose(m[:3, :3] @ up, [0, 1, 0], atol=1e-15)
        if axis != 1:
            np.testing.assert_allclose(up, [0, -1, 0])


@SETTINGS
@given(st.integers(0, 5), st.floats(-0.999, 0.999), st.floats(-0.999, 0.999), st.floats(0.1, 10.0), vec3)
def test_cube_face_ndc_matches_the_gl_selection_table(face, a, b, length, position):
    """A direction in a face: the face's 90-degree view gives NDC (x, y) = (2s - 1, 2t - 1)."""
    axis, sign, (s_sign, s_axis), (t_sign, t_axis) = GL_CUBE_TABLE[face]
    others = [i for i in range(3) if i != axis]
    r = np.zeros(3)
    r[axis] = sign
    r[others[0]], r[others[1]] = a, b
    r *= length
    proj = perspective(90.0, 1.0, 0.01, 100.0)
    x_ndc, y_ndc, _ = apply(proj @ cube_face_views(position)[face], position + r)
    s = (s_sign * r[s_axis] / abs(r[axis]) + 1) / 2
    t = (t_sign * r[t_axis] / abs(r[axis]) + 1) / 2
    assert math.isclose(x_ndc, 2 * s - 1, abs_tol=1e-9)
    assert math.isclose(y_ndc, 2 * t - 1, abs_tol=1e-9)


# ---------------------------------------------------------------------------------------
# window_depth_from_view_depth


@SETTINGS
@given(fov, aspect, near_far, st.lists(st.floats(0.0, 1.0), min_size=1, max_size=8), st.floats(-1, 1),
       st.floats(-1, 1))
def test_window_depth_agrees_with_projecting_points_perspective(fov_y, a, nf, fractions, x, y):
    near, far = nf
    p = perspective(fov_y, a, near, far)
    depths = np.array([near + s * (far - near) for s in fractions])
    got = window_depth_from_view_depth(depths, p)
    assert got.shape == depths.shape
    for d, w in zip(depths, got):
        ndc = apply(p, [x * d, y * d, -d])  # off-axis points have the same depth
        assert math.isclose(w, 0.5 * ndc[2] + 0.5, abs_tol=1e-9)
    assert math.isclose(window_depth_from_view_depth(near, p), 0.0, abs_tol=1e-9)
    assert math.isclose(window_depth_from_view_depth(far, p), 1.0, abs_tol=1e-9)


@SETTINGS
@given(box, st.lists(st.floats(0.0, 1.0), min_size=1, max_size=8))
def test_window_depth_agrees_with_projecting_points_ortho(b, fractions):
    left, right, bottom, top, near, far = b
    o = ortho(left, right, bottom, top, near, far)
    depths = np.array([near + s * (far - near) for s in fractions])
    got = window_depth_from_view_depth(depths, o)
    expected = [0.5 * apply(o, [left, top, -d])[2] + 0.5 for d in depths]
    np.testing.assert_allclose(got, expected, atol=1e-9)
    # Orthographic window depth is linear in view depth.
    np.testing.assert_allclose(got, (depths - near) / (far - near), atol=1e-9)


def test_window_depth_accepts_scalars_and_arrays():
    p = perspective(60.0, 1.0, 0.5, 50.0)
    assert np.ndim(window_depth_from_view_depth(2.0, p)) == 0
    grid = np.full((3, 4), 2.0)
    out = window_depth_from_view_depth(grid, p)
    assert out.shape == (3, 4) and out.dtype == np.float64
    np.testing.assert_allclose(out, window_depth_from_view_depth(2.0, p))
