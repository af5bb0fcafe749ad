"""The rasterizer against the naive reference, analytic coverage and the conventions."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shadowlab.core.raster import rasterize
from shadowlab.core.raster_setup import VERTEX_BLOCK
from shadowlab.vocab.errors import ParameterError
from shadowlab.vocab.transforms import look_at, ortho, perspective

from naive import naive_rasterize

VIEW = look_at([0.0, 0.0, 3.0], [0.0, 0.0, 0.0], [0.0, 1.0, 0.0])
PROJ = perspective(60.0, 4.0 / 3.0, 0.5, 10.0)
FLOAT32_ULP_AT_1 = float(np.spacing(np.float32(1.0)))


def assert_matches_naive(tris, view, proj, width, height):
    ours = rasterize(np.asarray(tris, dtype=np.float64), view, proj, width, height)
    depth, second, tri_id = naive_rasterize(tris, view, proj, width, height)
    np.testing.assert_array_equal(ours.triangle_id >= 0, tri_id >= 0)  # coverage identical
    # Depth: the kernel uses a plane equation, the naive barycentric weights: float rounding only.
    tol = 2 * FLOAT32_ULP_AT_1
    assert np.max(np.abs(ours.depth.astype(np.float64) - depth)) <= tol
    assert np.max(np.abs(ours.second_depth.astype(np.float64) - second)) <= tol
    differ = ours.triangle_id != tri_id
    # A different winner is only allowed where two depths tie to float32 rounding.
    assert np.all(np.abs(ours.depth[differ].astype(np.float64) - depth[differ]) <= tol)
    return ours


coord = st.floats(min_value=-2.5, max_value=2.5, allow_nan=False, width=64)
z_coord = st.floats(min_value=-6.0, max_value=4.0, allow_nan=False)  # eye at z=3: some behind it
vertex = st.tuples(coord, coord, z_coord)
triangle = st.tuples(vertex, vertex, vertex)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(triangle, min_size=1, max_size=6))
def test_random_triangles_match_naive_reference(tris):
    """Random triangles, many crossing the near plane or behind the eye, on a tiny image."""
    assert_matches_naive(np.array(tris), VIEW, PROJ, 12, 9)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.tuples(st.integers(0, 24), st.integers(0, 18)),
                          st.tuples(st.integers(0, 24), st.integers(0, 18)),
                          st.tuples(st.integers(0, 24), st.integers(0, 18))), min_size=1, max_size=6))
def test_vertices_on_pixel_centres_and_edges_match_naive(tris_2d):
    """Vertices exactly on pixel centres and pixel edges (half-pixel lattice): fill-rule ties."""
    width, height = 12, 9
    proj = ortho(0.0, width, 0.0, height, -1.0, 1.0)
    tris = []
    for k, t in enumerate(tris_2d):
        # Lattice step 0.5 px; window y = height - y_view (row 0 at the top).
        tris.append([[x * 0.5, height - y * 0.5, -0.1 * (k % 3) - 0.05] for x, y in t])
    assert_matches_naive(np.array(tris), np.eye(4), proj, width, height)


def signed_area(a, b, c):
    return (b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1])


def coverage_count(tris, view, proj, width, height):
    """How many triangles cover each pixel centre (each rasterized alone)."""
    count = np.zeros((height, width), dtype=np.int32)
    for tri in tris:
        count += rasterize(np.asarray(tri, dtype=np.float64)[None], view, proj, width, height).triangle_id >= 0
    return count


@settings(max_examples=25, deadline=None)
@given(st.integers(2, 6), st.integers(2, 6), st.integers(0, 2**31 - 1))
def test_tessellated_rectangle_covers_every_pixel_exactly_once(nx, ny, seed):
    """A jittered, randomly triangulated grid: union = the rectangle's exact fill-rule coverage."""
    rng = np.random.default_rng(seed)
    width, height = 29, 23
    x0, x1, y0, y1 = 3.3, 25.7, 2.6, 20.2  # window-space rectangle, edges between pixel centres
    xs = np.linspace(x0, x1, nx + 1)
    ys = np.linspace(y0, y1, ny + 1)
    grid = np.zeros((ny + 1, nx + 1, 2))
    for j in range(ny + 1):
        for i in range(nx + 1):
            jitter = rng.uniform(-0.35, 0.35, 2) * [(x1 - x0) / nx, (y1 - y0) / ny]
            inner = 0 < i < nx and 0 < j < ny
            grid[j, i] = np.array([xs[i], ys[j]]) + (jitter if inner else 0.0)
    tris = []
    for j in range(ny):
        for i in range(nx):
            a, b, c, d = grid[j, i], grid[j, i + 1], grid[j + 1, i + 1], grid[j + 1, i]
            splits = [[(a, b, c), (a, c, d)], [(a, b, d), (b, c, d)]]
            # A jittered quad may be non-convex: only a split whose triangles keep the grid's
            # orientation tiles it without folding over itself.
            valid = [sp for sp in splits if all(signed_area(*t) > 0 for t in sp)]
            quads = valid[int(rng.integers(len(valid)))]
            for t in quads:
                order = list(t) if rng.random() < 0.5 else list(t)[::-1]  # both windings
                tris.append([[p[0], height - p[1], -0.5] for p in order])
    proj = ortho(0.0, width, 0.0, height, 0.0, 1.0)
    count = coverage_count(tris, np.eye(4), proj, width, height)
    cols = (np.arange(width) + 0.5)
    rows = (np.arange(height) + 0.5)
    expected = ((rows[:, None] >= y0) & (rows[:, None] < y1) & (cols[None, :] >= x0) & (cols[None, :] < x1))
    np.testing.assert_array_equal(count, expected.astype(np.int32))


@pytest.mark.parametrize("subdivisions, eye", [(1, [0.3, 0.2, 3.0]), (2, [2.0, 1.5, 1.0]), (3, [0.0, 0.0, 2.2])])
def test_closed_mesh_is_covered_twice_or_not_at_all(subdivisions, eye):
    """Every pixel ray through a closed convex mesh crosses it exactly twice: no cracks, no doubles."""
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    tris = sphere.vertices[sphere.faces]
    view = look_at(eye, [0.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    proj = perspective(70.0, 1.0, 0.1, 10.0)
    count = coverage_count(tris, view, proj, 40, 40)
    assert set(np.unique(count)) <= {0, 2}
    assert (count == 2).sum() > 200


def test_blocks_of_clipped_and_unclipped_triangles_match_naive():
    """Three blocks of VERTEX_BLOCK triangles and part of a fourth (845 triangles at 256), a
    quarter crossing the near plane or behind the eye, so the setup's vectorised blocks mix
    both paths and the last ends mid-block."""
    rng = np.random.default_rng(7)
    n = 3 * VERTEX_BLOCK + 77
    centres = rng.uniform([-2.0, -1.5, -4.0], [2.0, 1.5, 1.5], size=(n, 1, 3))
    tris = centres + rng.normal(scale=0.25, size=(n, 3, 3))
    crossing = rng.random(n) < 0.25
    tris[crossing, 0, 2] = rng.uniform(3.5, 6.0, size=crossing.sum())  # one vertex behind the eye (z = 3)
    assert_matches_naive(tris, VIEW, PROJ, 16, 12)


def test_vertices_at_the_clip_space_origin_are_not_divided_by_w():
    """A singular clip_from_world (zero w row) puts these vertices at the clip-space origin, the
    only point inside every clipping plane with w = 0: they are dropped (the setup's block
    divides them by w like every vertex, but the result is never stored as a sub-triangle)."""
    proj = np.diag([1.0, 1.0, 1.0, 0.0])
    tris = np.zeros((VERTEX_BLOCK + 3, 3, 3))
    r = rasterize(tris, np.eye(4), proj, 8, 6)
    assert (r.triangle_id == -1).all() and (r.depth == 1.0).all()


def test_row_zero_is_the_top_and_fill_rule_is_top_left():
    """A square whose edges pass exactly through pixel centres: left/top rows and columns in, right/bottom out."""
    width, height = 8, 6
    proj = ortho(0.0, width, 0.0, height, -1.0, 1.0)
    # Window-space square from x=1.5..5.5, y_down=0.5..3.5 (edges through pixel centres).
    x0, x1, yd0, yd1 = 1.5, 5.5, 0.5, 3.5
    quad = [[x0, height - yd0, 0], [x1, height - yd0, 0], [x1, height - yd1, 0], [x0, height - yd1, 0]]
    tris = np.array([[quad[0], quad[1], quad[2]], [quad[0], quad[2], quad[3]]], dtype=np.float64)
    r = rasterize(tris, np.eye(4), proj, width, height)
    covered = r.triangle_id >= 0
    expected = np.zeros((height, width), dtype=bool)
    expected[0:3, 1:5] = True  # rows 0,1,2 (centres 0.5..2.5), cols 1..4 (centres 1.5..4.5)
    np.testing.assert_array_equal(covered, expected)


def test_depth_and_linear_depth_follow_glu_perspective():
    near, far, dist = 0.5, 10.0, 3.0
    proj = perspective(60.0, 1.0, near, far)
    big = 50.0
    tris = np.array([[[-big, -big, 0], [big, -big, 0], [big, big, 0]], [[-big, -big, 0], [big, big, 0], [-big, big, 0]]])
    r = rasterize(tris, VIEW, proj, 16, 16)
    assert (r.triangle_id >= 0).all()
    z_ndc = ((far + near) / (far - near)) - (2 * far * near) / ((far - near) * dist)
    np.testing.assert_allclose(r.depth, 0.5 * z_ndc + 0.5, atol=1e-7)
    np.testing.assert_allclose(r.linear_depth, dist, rtol=1e-6)


def test_near_plane_clipping_keeps_the_visible_part():
    """A floor running from behind the eye to far away is clipped, not dropped."""
    view = look_at([0.0, 1.0, 0.0], [0.0, 1.0, -1.0], [0.0, 1.0, 0.0])
    proj = perspective(90.0, 1.0, 0.1, 100.0)
    s = 40.0
    floor = np.array([[[-s, 0, s], [s, 0, s], [s, 0, -s]], [[-s, 0, s], [s, 0, -s], [-s, 0, -s]]])
    r = rasterize(floor, view, proj, 32, 32)
    covered = r.triangle_id >= 0
    # Looking horizontally with a 90-degree fov: the floor fills exactly the lower half of the
    # image below the horizon, up to where its far end (z = -40) is seen.
    assert covered[16:].all()
    assert not covered[:16].any()
    assert_matches_naive(floor, view, proj, 32, 32)


def test_huge_and_tiny_coordinates():
    for scale in (1e6, 1e-6):
        view = look_at([0, 0, 3 * scale], [0, 0, 0], [0, 1, 0])
        proj = perspective(60.0, 1.0, 0.5 * scale, 10 * scale)
        tris = np.array([[[-scale, -scale, 0], [scale, -scale, 0], [0, scale, 0]]])
        r = assert_matches_naive(tris, view, proj, 16, 16)
        assert (r.triangle_id >= 0).sum() > 30


def test_triangles_far_outside_the_viewport_are_clipped_to_the_guard_band():
    """Vertices 1e9 pixels away must neither overflow the fixed-point edge functions nor crack."""
    proj = ortho(-1.0, 1.0, -1.0, 1.0, -1.0, 1.0)
    tris = np.array([[[-1e9, -1e9, 0.0], [1e9, -1e9, 0.0], [0.0, 1e9, 0.0]]])
    r = rasterize(tris, np.eye(4), proj, 16, 16)
    assert (r.triangle_id == 0).all()


def test_empty_input_and_sliver():
    r = rasterize(np.zeros((0, 3, 3)), VIEW, PROJ, 8, 6)
    assert (r.triangle_id == -1).all() and (r.depth == 1.0).all() and np.isinf(r.linear_depth).all()
    sliver = np.array([[[-1.0, 0.0, 0.0], [1.0, 1e-7, 0.0], [1.0, 0.0, 0.0]]])
    assert_matches_naive(sliver, VIEW, PROJ, 12, 9)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.tuples(st.integers(0, 88), st.integers(0, 24)),
                          st.tuples(st.integers(0, 88), st.integers(0, 24)),
                          st.tuples(st.integers(0, 88), st.integers(0, 24))), min_size=1, max_size=5))
def test_wide_and_narrow_triangles_match_naive(tris_2d):
    """Bounding boxes from 0 to 44 columns wide: both row-span methods (the box scan of narrow
    triangles, the edge crossings of wide ones) against brute force, fill-rule ties included."""
    width, height = 44, 12
    proj = ortho(0.0, width, 0.0, height, -1.0, 1.0)
    tris = [[[x * 0.5, height - y * 0.5, -0.1 * (k % 3) - 0.05] for x, y in t] for k, t in enumerate(tris_2d)]
    assert_matches_naive(np.array(tris), np.eye(4), proj, width, height)


def test_depth_ties_and_second_depth_over_long_spans():
    """Spans far longer than a vector iteration of the depth test (8 texels): two coplanar
    quads that overlap (the lower id wins the tie, the other's depth becomes the second depth)
    and a nearer quad over both, against each quad rasterized alone."""
    width, height = 40, 8
    proj = ortho(0.0, width, 0.0, height, -1.0, 1.0)

    def quad(c0, c1, z):
        a, b, c, d = [c0, 0.0, z], [c1, 0.0, z], [c1, height, z], [c0, height, z]
        return [[a, b, c], [a, c, d]]

    quads = [quad(2, 30, -0.5), quad(10, 38, -0.5), quad(20, 25, -0.2)]
    alone = [rasterize(np.array(q), np.eye(4), proj, width, height) for q in quads]
    assert max(int((r.triangle_id[0] >= 0).sum()) for r in alone) > 3 * 8
    got = rasterize(np.array(sum(quads, [])), np.eye(4), proj, width, height)
    cover = [r.triangle_id >= 0 for r in alone]
    far, near = alone[0].depth[cover[0]][0], alone[2].depth[cover[2]][0]
    assert near < far
    expect_quad = np.where(cover[2], 2, np.where(cover[0], 0, np.where(cover[1], 1, -1)))
    np.testing.assert_array_equal(np.where(got.triangle_id >= 0, got.triangle_id // 2, -1), expect_quad)
    np.testing.assert_array_equal(got.depth, np.where(cover[2], near, np.where(cover[0] | cover[1], far, 1.0)))
    two_far = cover[0] & cover[1]
    np.testing.assert_array_equal(got.second_depth, np.where(cover[2] & (cover[0] | cover[1]), far,
                                                             np.where(two_far, far, 1.0)))
    np.testing.assert_array_equal(got.linear_depth, np.where(cover[2], alone[2].linear_depth,
                                                             np.where(cover[0], alone[0].linear_depth,
                                                                      alone[1].linear_depth)))


@pytest.mark.parametrize("maps", [(), ("second_depth",), ("linear_depth",), ("triangle_id",),
                                  ("depth", "linear_depth", "triangle_id")])
def test_left_out_maps_do_not_change_the_kept_ones(maps):
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    tris = np.concatenate([sphere.vertices[sphere.faces], sphere.vertices[sphere.faces] * 0.5 + 0.3])
    full = rasterize(tris, VIEW, PROJ, 64, 48)
    part = rasterize(tris, VIEW, PROJ, 64, 48, maps=maps)
    for name in full._fields:
        if name == "depth" or name in maps:
            np.testing.assert_array_equal(getattr(part, name), getattr(full, name))
        else:
            assert getattr(part, name) is None


@pytest.mark.parametrize("maps", ["depth", ["colour"], [1], None])
def test_bad_maps_are_refused(maps):
    with pytest.raises(ParameterError, match="maps"):
        rasterize(np.zeros((0, 3, 3)), VIEW, PROJ, 8, 6, maps=maps)
