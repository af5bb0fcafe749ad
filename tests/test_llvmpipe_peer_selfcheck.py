"""Self-checks of the Mesa llvmpipe peer renderer against analytic answers.

These test ``shadowlab.peers.llvmpipe`` alone (no shadowlab rasterizer code),
so that the peer can be trusted as an independent reference.
"""

from __future__ import annotations

import numpy as np
import pytest

import shadowlab.peers.llvmpipe as llvmpipe

pytestmark = pytest.mark.gl  # drives Mesa llvmpipe (deselect with -m "not gl")

GLPeer = llvmpipe.GLPeer

# 24-bit fixed-point depth: one LSB in window depth units.
DEPTH24_LSB = 1.0 / (2**24 - 1)
PERSPECTIVE_DEPTH_TOL = 1e-6       # window-depth units
FLOAT32_DEPTH_TOL = 1e-9           # well below half a 24-bit LSB (~3e-8)
WORLD_POSITION_TOL = 1e-4          # world units, scene extent ~ 1..10
UNIT_LENGTH_TOL = 1e-5
N_REPEAT_RENDERS = 50
MAX_RSS_GROWTH_BYTES = 64 * 2**20  # one 256x256 gbuffer is ~2.6 MB


# --------------------------------------------------------------------------
# Tiny numpy camera helpers (gluPerspective / gluLookAt formulas)
# --------------------------------------------------------------------------
def perspective(fovy_deg: float, aspect: float, near: float, far: float
                ) -> np.ndarray:
    """gluPerspective: clip_from_eye, column-vector convention."""
    f = 1.0 / np.tan(np.radians(fovy_deg) / 2.0)
    m = np.zeros((4, 4))
    m[0, 0] = f / aspect
    m[1, 1] = f
    m[2, 2] = (far + near) / (near - far)
    m[2, 3] = 2.0 * far * near / (near - far)
    m[3, 2] = -1.0
    return m


def look_at(eye, target, up) -> np.ndarray:
    """gluLookAt: eye_from_world, camera looks down -z_eye."""
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    fwd = target - eye
    fwd /= np.linalg.norm(fwd)
    side = np.cross(fwd, up)
    side /= np.linalg.norm(side)
    u = np.cross(side, fwd)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = side, u, -fwd
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def quad(x0, x1, y0, y1, z) -> np.ndarray:
    """Two triangles covering the axis-aligned rectangle at constant z."""
    a, b, c, d = (x0, y0, z), (x1, y0, z), (x1, y1, z), (x0, y1, z)
    return np.array([[a, b, c], [a, c, d]], dtype=np.float64)


def ndc_from_window_x(x, width):
    return 2.0 * x / width - 1.0


def pixel_centres(width, height):
    """Window-space (x, y) of pixel centres for arrays with row 0 at top."""
    cols = np.arange(width) + 0.5
    rows_y = height - (np.arange(height) + 0.5)   # GL window y, up
    return np.meshgrid(cols, rows_y)               # each (H, W)


@pytest.fixture(scope="module")
def peer():
    with GLPeer() as p:
        yield p


# --------------------------------------------------------------------------
def test_renderer_is_llvmpipe(peer):
    assert "llvmpipe" in peer.renderer().lower()


def test_quad_coverage_matches_analytic(peer):
    width, height = 20, 12
    # Window-space edges deliberately between pixel centres.
    wx0, wx1, wy0, wy1 = 3.2, 14.7, 2.9, 9.3
    tris = quad(ndc_from_window_x(wx0, width), ndc_from_window_x(wx1, width),
                ndc_from_window_x(wy0, height), ndc_from_window_x(wy1, height),
                0.0)
    depth, tri_id = peer.render_depth(tris, np.eye(4), width, height,
                                      return_triangle_id=True)
    px, py = pixel_centres(width, height)
    expected = (px > wx0) & (px < wx1) & (py > wy0) & (py < wy1)
    n_cols = 15 - 3                   # centres x = 3.5 .. 14.5
    n_rows = 9 - 3                    # centres y = 3.5 .. 8.5
    n_expected = n_cols * n_rows
    assert expected.sum() == n_expected
    assert (depth < 1.0).sum() == n_expected
    np.testing.assert_array_equal(depth < 1.0, expected)
    np.testing.assert_array_equal(tri_id >= 0, expected)
    assert depth.dtype == np.float32 and depth.shape == (height, width)
    assert tri_id.dtype == np.int32
    np.testing.assert_array_equal(depth[~expected], 1.0)
    np.testing.assert_array_equal(tri_id[~expected], -1)


def test_orientation_top_left_quadrant_is_top_of_array(peer):
    width, height = 16, 8
    tris = quad(-0.9, -0.1, 0.1, 0.9, 0.0)      # x < 0, y > 0 in NDC
    depth = peer.render_depth(tris, np.eye(4), width, height)
    rows, cols = np.nonzero(depth < 1.0)
    assert rows.size > 0
    assert rows.max() < height // 2, "y>0 in NDC must map to rows near 0"
    assert cols.max() < width // 2, "x<0 in NDC must map to low columns"


def test_orientation_asymmetric_triangle(peer):
    # Right angle at the top-left corner of NDC.
    width, height = 32, 32
    tris = np.array([[[-1, 1, 0], [1, 1, 0], [-1, -1, 0]]], dtype=float)
    depth = peer.render_depth(tris, np.eye(4), width, height)
    covered = depth < 1.0
    px, py = pixel_centres(width, height)
    inside = py > px      # hypotenuse is window y = x; ties go by fill rule
    outside = py < px
    assert covered[inside].all() and not covered[outside].any()
    assert covered[0, :-1].all() and covered[:-1, 0].all()
    assert not covered[-1, 1:].any()


def test_matrix_translation_is_not_transposed(peer):
    width, height = 16, 16
    shift_x = 0.5                                # NDC units = 4 pixels
    m = np.eye(4)
    m[0, 3] = shift_x
    tris = quad(-0.25, 0.25, -0.25, 0.25, 0.0)
    base = peer.render_depth(tris, np.eye(4), width, height) < 1.0
    moved = peer.render_depth(tris, m, width, height) < 1.0
    shift_px = int(round(shift_x * width / 2))
    np.testing.assert_array_equal(np.roll(base, shift_px, axis=1), moved)


def test_perspective_plane_depth_is_analytic(peer):
    width, height = 24, 16
    near, far, dist = 0.5, 50.0, 5.0
    proj = perspective(60.0, width / height, near, far)
    view = look_at((0.0, 0.0, dist), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0))
    tris = quad(-100, 100, -100, 100, 0.0)       # plane z=0 facing camera
    depth = peer.render_depth(tris, proj @ view, width, height)
    expected = 0.5 * ((far + near) / (far - near)
                      - 2.0 * far * near / ((far - near) * dist)) + 0.5
    assert np.all(depth < 1.0)
    np.testing.assert_allclose(depth, expected, rtol=0, atol=PERSPECTIVE_DEPTH_TOL)


def test_depth_has_float32_precision(peer):
    """A constant-depth plane whose depth lies half-way between two 24-bit
    depth codes reads back exactly (float32), which 24-bit cannot do.

    Depth must be small: in [0.5, 1) float32 spacing (2**-24) is as coarse as
    24-bit fixed point, so only d < 0.5 can tell the formats apart.
    """
    code = 300_000                   # 24-bit depth code, d ~ 0.018
    # d = (2*code + 1) * 2**-25 is exactly representable, z_ndc = 2d - 1 too,
    # and the viewport transform 0.5*z + 0.5 is exact in float32.
    d_exact = (2 * code + 1) * 2.0**-25
    z_ndc = 2.0 * d_exact - 1.0
    assert float(np.float32(z_ndc)) == z_ndc
    tris = quad(-1.0, 1.0, -1.0, 1.0, z_ndc)
    depth = peer.render_depth(tris, np.eye(4), 8, 8)
    np.testing.assert_allclose(depth, d_exact, rtol=0, atol=FLOAT32_DEPTH_TOL)
    quantized24 = np.round(d_exact / DEPTH24_LSB) * DEPTH24_LSB
    assert abs(quantized24 - d_exact) > 0.4 * DEPTH24_LSB


def test_sloped_depth_resolves_below_24bit_lsb(peer):
    """A plane whose depth spans only a few 24-bit LSBs still shows many
    distinct float32 depth values."""
    width, height = 64, 64
    d0 = 0.01
    span_lsb = 3                     # depth range across the image, 24-bit LSBs
    z0 = 2.0 * d0 - 1.0
    dz = 2.0 * span_lsb * DEPTH24_LSB
    tris = np.array([[[-1, -1, z0], [3, -1, z0 + 2 * dz], [-1, 3, z0]]])
    depth = peer.render_depth(tris, np.eye(4), width, height)
    assert np.all(depth < 1.0)
    n_levels_24bit = span_lsb + 2
    assert np.unique(depth).size > 10 * n_levels_24bit


def test_triangle_id_with_depth_less(peer):
    width, height = 16, 16
    big = np.array([[-0.8, -0.8, 0.0], [0.8, -0.8, 0.0], [-0.8, 0.8, 0.0]])
    small = np.array([[-0.5, -0.5, 0.0], [0.2, -0.5, 0.0], [-0.5, 0.2, 0.0]])
    far_z, near_z = 0.5, -0.5
    m = np.eye(4)

    def tri(t, z):
        t = t.copy()
        t[:, 2] = z
        return t

    only_small = peer.render_depth(tri(small, 0.0)[None], m, width, height) < 1.0
    only_big = peer.render_depth(tri(big, 0.0)[None], m, width, height) < 1.0
    assert only_small.sum() > 0 and np.all(only_big[only_small])

    # Near triangle drawn second wins where it overlaps.
    _, ids = peer.render_depth(np.stack([tri(big, far_z), tri(small, near_z)]),
                               m, width, height, return_triangle_id=True)
    np.testing.assert_array_equal(ids[only_small], 1)
    np.testing.assert_array_equal(ids[only_big & ~only_small], 0)
    np.testing.assert_array_equal(ids[~only_big], -1)

    # Near triangle drawn first still wins (far one fails the depth test).
    _, ids = peer.render_depth(np.stack([tri(small, near_z), tri(big, far_z)]),
                               m, width, height, return_triangle_id=True)
    np.testing.assert_array_equal(ids[only_small], 0)
    np.testing.assert_array_equal(ids[only_big & ~only_small], 1)

    # Equal depth: GL_LESS keeps the first drawn triangle.
    _, ids = peer.render_depth(np.stack([tri(big, 0.0), tri(small, 0.0)]),
                               m, width, height, return_triangle_id=True)
    np.testing.assert_array_equal(ids[only_big], 0)


def test_triangle_id_many_triangles(peer):
    """gl_PrimitiveID stays the global triangle index for large draws."""
    n = 128                              # n x n pixels, one quad per pixel
    edges = np.linspace(-1.0, 1.0, n + 1)
    j, i = np.mgrid[0:n, 0:n]            # j: GL row (bottom-up), i: column
    x0, x1 = edges[i].ravel(), edges[i + 1].ravel()
    y0, y1 = edges[j].ravel(), edges[j + 1].ravel()
    z = np.zeros_like(x0)
    a = np.stack([x0, y0, z], -1)
    b = np.stack([x1, y0, z], -1)
    c = np.stack([x1, y1, z], -1)
    d = np.stack([x0, y1, z], -1)
    tris = np.stack([np.stack([a, b, c], 1), np.stack([a, c, d], 1)], 1)
    tris = tris.reshape(-1, 3, 3)        # quad q -> triangles 2q, 2q+1
    _, ids = peer.render_depth(tris, np.eye(4), n, n, return_triangle_id=True)
    rows, cols = np.mgrid[0:n, 0:n]
    quad_index = (n - 1 - rows) * n + cols
    np.testing.assert_array_equal(ids // 2, quad_index)


def _tilted_plane_scene(width, height):
    near, far = 0.1, 100.0
    proj = perspective(50.0, width / height, near, far)
    view = look_at((1.0, 2.0, 6.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0))
    m = proj @ view
    # Plane through the origin, strongly tilted w.r.t. the view direction.
    normal = np.array([0.2, 1.0, 0.3])
    normal /= np.linalg.norm(normal)
    u = np.cross(normal, [0.0, 0.0, 1.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    s = 3.0
    corners = [s * (a * u + b * v) for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    tris = np.array([[corners[0], corners[1], corners[2]],
                     [corners[0], corners[2], corners[3]]])
    return m, tris, normal


def test_gbuffer_position_is_analytic(peer):
    width, height = 48, 32
    m, tris, normal = _tilted_plane_scene(width, height)
    normals = np.broadcast_to(2.5 * normal, tris.shape).copy()   # non-unit
    g = peer.render_gbuffer(tris, normals, m, width, height)
    mask = g["mask"]
    assert mask.sum() > width * height // 10

    # Analytic: intersect each pixel-centre ray with the plane n . p = 0.
    px, py = pixel_centres(width, height)
    ndc_x = 2.0 * px / width - 1.0
    ndc_y = 2.0 * py / height - 1.0
    inv = np.linalg.inv(m)

    def unproject(z_ndc):
        p = np.stack([ndc_x, ndc_y, np.full_like(ndc_x, z_ndc),
                      np.ones_like(ndc_x)], axis=-1) @ inv.T
        return p[..., :3] / p[..., 3:]

    a, b = unproject(-1.0), unproject(1.0)
    t = -(a @ normal) / ((b - a) @ normal)
    expected = a + t[..., None] * (b - a)

    np.testing.assert_allclose(g["position"][mask], expected[mask],
                               rtol=0, atol=WORLD_POSITION_TOL)
    np.testing.assert_allclose(g["normal"][mask],
                               np.broadcast_to(normal, g["normal"][mask].shape),
                               rtol=0, atol=UNIT_LENGTH_TOL)
    np.testing.assert_array_equal(g["position"][~mask], 0.0)

    # Depth of the analytic point, and consistency with render_depth.
    clip = np.concatenate([expected, np.ones(expected.shape[:2] + (1,))],
                          axis=-1) @ m.T
    d_expected = 0.5 * clip[..., 2] / clip[..., 3] + 0.5
    np.testing.assert_allclose(g["depth"][mask], d_expected[mask],
                               rtol=0, atol=PERSPECTIVE_DEPTH_TOL)
    depth, ids = peer.render_depth(tris, m, width, height,
                                   return_triangle_id=True)
    np.testing.assert_array_equal(g["depth"], depth)
    np.testing.assert_array_equal(g["triangle_id"], ids)
    assert g["position"].dtype == np.float32 and g["position"].shape == (height, width, 3)
    assert g["mask"].dtype == bool


def test_gbuffer_interpolated_normals_are_unit(peer):
    width, height = 32, 32
    tris = np.array([[[-1, -1, 0], [1, -1, 0], [0, 1, 0]]], dtype=float)
    normals = np.array([[[1, 0, 0], [0, 3, 0], [0, 0, 0.5]]], dtype=float)
    g = peer.render_gbuffer(tris, normals, np.eye(4), width, height)
    n = g["normal"][g["mask"]]
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0,
                               atol=UNIT_LENGTH_TOL)
    assert np.all(n > 0.0) or np.all(n >= 0.0)


def test_upload_handle_and_timings(peer):
    width, height = 32, 32
    m, tris, normal = _tilted_plane_scene(width, height)
    normals = np.broadcast_to(normal, tris.shape).copy()
    ref = peer.render_gbuffer(tris, normals, m, width, height)
    with peer.upload(tris, normals) as handle:
        t = {}
        depth = peer.render_depth(handle, m, width, height, timings=t)
        assert set(t) >= {"gpu_s", "total_s"}
        assert 0.0 <= t["gpu_s"] <= t["total_s"]
        np.testing.assert_array_equal(depth, ref["depth"])
        t2 = {}
        g = peer.render_gbuffer(handle, None, m, width, height, timings=t2)
        assert t2["gpu_s"] >= 0.0
        for key in ("depth", "position", "normal", "triangle_id", "mask"):
            np.testing.assert_array_equal(g[key], ref[key])
    assert handle.released
    with pytest.raises(ValueError, match="released"):
        peer.render_depth(handle, m, width, height)
    with peer.upload(tris) as no_normals:
        with pytest.raises(ValueError, match="normals"):
            peer.render_gbuffer(no_normals, None, m, width, height)


def test_empty_scene(peer):
    depth, ids = peer.render_depth(np.zeros((0, 3, 3)), np.eye(4), 5, 3,
                                   return_triangle_id=True)
    np.testing.assert_array_equal(depth, 1.0)
    np.testing.assert_array_equal(ids, -1)
    g = peer.render_gbuffer(np.zeros((0, 3, 3)), np.zeros((0, 3, 3)),
                            np.eye(4), 5, 3)
    assert not g["mask"].any()


@pytest.mark.parametrize("kwargs, match", [
    (dict(triangles=np.zeros((2, 3))), "shape"),
    (dict(triangles=np.zeros((2, 4, 3))), "shape"),
    (dict(triangles=np.full((1, 3, 3), np.nan)), "non-finite"),
    (dict(triangles=np.full((1, 3, 3), 1e300)), "float32"),
    (dict(clip_from_world=np.eye(3)), "clip_from_world"),
    (dict(clip_from_world=np.full((4, 4), np.inf)), "non-finite"),
    (dict(width=0), "width"),
    (dict(height=-3), "height"),
    (dict(width=2.5), "width"),
    (dict(width=True), "width"),
    (dict(height=10**6), "height"),
])
def test_validation(peer, kwargs, match):
    args = dict(triangles=quad(-1, 1, -1, 1, 0), clip_from_world=np.eye(4),
                width=4, height=4)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        peer.render_depth(args["triangles"], args["clip_from_world"],
                          args["width"], args["height"])


def test_gbuffer_normals_validation(peer):
    tris = quad(-1, 1, -1, 1, 0)
    with pytest.raises(ValueError, match="normals"):
        peer.render_gbuffer(tris, None, np.eye(4), 4, 4)
    with pytest.raises(ValueError, match="normals"):
        peer.render_gbuffer(tris, np.zeros((1, 3, 3)), np.eye(4), 4, 4)


def _rss_bytes() -> int:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    raise AssertionError("no VmRSS line in /proc/self/status")


def test_repeated_renders_do_not_leak(peer):
    width, height = 256, 256
    m, tris, normal = _tilted_plane_scene(width, height)
    normals = np.broadcast_to(normal, tris.shape).copy()
    ref = peer.render_gbuffer(tris, normals, m, width, height)
    ref_d, ref_i = peer.render_depth(tris, m, width, height,
                                     return_triangle_id=True)
    rss0 = _rss_bytes()
    for _ in range(N_REPEAT_RENDERS):
        g = peer.render_gbuffer(tris, normals, m, width, height)
        d, i = peer.render_depth(tris, m, width, height, return_triangle_id=True)
        np.testing.assert_array_equal(g["position"], ref["position"])
        np.testing.assert_array_equal(d, ref_d)
        np.testing.assert_array_equal(i, ref_i)
    assert _rss_bytes() - rss0 < MAX_RSS_GROWTH_BYTES
    assert peer.ctx.error == "GL_NO_ERROR"


def test_release_and_context_manager():
    with GLPeer() as p:
        assert p.render_depth(quad(-1, 1, -1, 1, 0), np.eye(4), 2, 2).min() < 1
    with pytest.raises(RuntimeError, match="released"):
        p.render_depth(quad(-1, 1, -1, 1, 0), np.eye(4), 2, 2)
    p.release()   # idempotent
