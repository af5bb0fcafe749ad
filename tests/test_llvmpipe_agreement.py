"""Cross-check against a real GL rasterizer: Mesa llvmpipe through moderngl (EGL, headless).

The same scene's light depth buffer and camera depth buffer are rendered by both at the
same resolution. Coverage may differ on at most 0.05% of pixels (edge pixels: the two
snap and break ties slightly differently), and depth by at most 1e-6 where both cover.
llvmpipe evaluates its depth plane in float32; on steep triangles that alone can exceed
1e-6, so the few pixels beyond the bound must be ones where shadowlab's depth equals the
exact float64 ray/triangle-plane depth (i.e. llvmpipe is the one that is off).
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

import shadowlab as sl
from shadowlab.demo import demo_scene
from shadowlab.peers.llvmpipe import GLPeer

pytestmark = pytest.mark.gl  # drives Mesa llvmpipe (deselect with -m "not gl")

# The shared test models: $SHADOWLAB_MODELS, else ../shared/models beside the repository.
MODELS = Path(os.environ.get("SHADOWLAB_MODELS") or Path(__file__).resolve().parents[2] / "shared" / "models")
MAX_COVERAGE_DIFF = 0.0005
MAX_DEPTH_DIFF = 1e-6
# Pixels allowed beyond MAX_DEPTH_DIFF (as a fraction), each checked against the exact depth.
MAX_FLOAT32_OUTLIERS = 1e-5
EXACT_DEPTH_TOL = 2e-7
# Stress scenes (a 400-unit floor through the near plane, 90-degree cube faces) push
# llvmpipe's float32 depth plane beyond 1e-6 on many pixels; there we bound its error and
# still require shadowlab's depth to be the exact one everywhere it differs.
MAX_STRESS_DEPTH_DIFF = 1e-4  # a loose bound on llvmpipe's own float32 error (steep triangles)
STRESS_OUTLIERS = 0.2


@pytest.fixture(scope="module")
def peer():
    with GLPeer() as p:
        assert "llvmpipe" in p.renderer()
        yield p


def bunny_scene():
    if not MODELS.is_dir():
        pytest.fail(f"test models not found at {MODELS} (../shared/models beside the repository, "
                    "or set SHADOWLAB_MODELS)")
    data = {
        "camera": {"eye": [1.2, 1.1, 2.0], "target": [0, 0.6, 0], "width": 640, "height": 480, "fov_y_deg": 40},
        "light": {"type": "spot", "position": [1.5, 3.0, 1.0], "target": [0, 0.5, 0], "fov_y_deg": 50,
                  "near": 1.0, "far": 10.0, "resolution": 1024},
        "meshes": [{"primitive": "plane", "size": 4},
                   {"path": str(MODELS / "stanford-bunny.obj"),
                    "transform": {"scale": 8.0, "translate": [0.1, -0.27, 0]}}],
    }
    return sl.scene_from_dict(data, source="<bunny>")


def exact_depth(tris, clip_from_world, rows, cols, tri_ids, width, height):
    """Window depth where the ray through each pixel centre meets the plane of its triangle (float64)."""
    inv = np.linalg.inv(clip_from_world)
    out = []
    for r, c, t in zip(rows, cols, tri_ids):
        x, y = 2 * (c + 0.5) / width - 1, 1 - 2 * (r + 0.5) / height
        a = inv @ [x, y, -1, 1]
        b = inv @ [x, y, 1, 1]
        a, b = a[:3] / a[3], b[:3] / b[3]
        p0, p1, p2 = tris[t]
        n = np.cross(p1 - p0, p2 - p0)
        point = a + np.dot(n, p0 - a) / np.dot(n, b - a) * (b - a)
        clip = clip_from_world @ np.append(point, 1.0)
        out.append(0.5 * clip[2] / clip[3] + 0.5)
    return np.array(out)


def compare(peer, tris, view, proj, width, height):
    ours = sl.rasterize(tris, view, proj, width, height)
    theirs_depth, theirs_id = peer.render_depth(tris, proj @ view, width, height, return_triangle_id=True)
    ours_cov, theirs_cov = ours.triangle_id >= 0, theirs_id >= 0
    coverage_diff = float(np.mean(ours_cov != theirs_cov))
    both = ours_cov & theirs_cov
    diff = np.abs(ours.depth.astype(np.float64) - theirs_depth)
    beyond = both & (diff > MAX_DEPTH_DIFF)
    rows, cols = np.nonzero(beyond)
    exact = exact_depth(tris, proj @ view, rows, cols, ours.triangle_id[rows, cols], width, height)
    return {"coverage_diff": coverage_diff, "max_depth_diff": float(diff[both].max()),
            "outlier_fraction": float(beyond.sum() / both.sum()),
            "outlier_ours_vs_exact": float(np.max(np.abs(ours.depth[rows, cols] - exact), initial=0.0)),
            "both": int(both.sum())}


def assert_agreement(stats, max_outliers=MAX_FLOAT32_OUTLIERS):
    """``max_outliers``: fraction of pixels beyond MAX_DEPTH_DIFF; at each, ours must be exact."""
    assert stats["both"] > 1000
    assert stats["coverage_diff"] <= MAX_COVERAGE_DIFF, stats
    assert stats["outlier_fraction"] <= max_outliers, stats
    assert stats["outlier_ours_vs_exact"] <= EXACT_DEPTH_TOL, stats
    assert stats["max_depth_diff"] <= MAX_STRESS_DEPTH_DIFF, stats


@pytest.mark.parametrize("make_scene", [lambda: demo_scene(), bunny_scene], ids=["demo", "bunny"])
def test_light_and_camera_depth_agree_with_llvmpipe(peer, make_scene):
    scene = make_scene()
    tris = scene.triangles()
    light, cam = scene.light, scene.camera
    assert_agreement(compare(peer, tris, light.view_from_world[0], light.clip_from_view, light.resolution,
                             light.resolution))
    assert_agreement(compare(peer, tris, cam.view_from_world, cam.clip_from_view, cam.width, cam.height))


def test_cube_faces_agree_with_llvmpipe(peer):
    data = {"camera": {"eye": [3, 2, 3], "target": [0, 0, 0], "width": 64, "height": 48},
            "light": {"type": "point", "position": [0, 0.5, 0], "near": 0.1, "far": 20, "resolution": 256},
            "meshes": [{"primitive": "box", "extents": [6, 6, 6]},
                       {"primitive": "icosphere", "radius": 0.4, "subdivisions": 2,
                        "transform": {"translate": [1.2, 0.3, -0.4]}}]}
    scene = sl.scene_from_dict(data)
    for view in scene.light.view_from_world:
        assert_agreement(compare(peer, scene.triangles(), view, scene.light.clip_from_view, 256, 256),
                         max_outliers=STRESS_OUTLIERS)


def test_near_plane_crossing_floor_agrees_with_llvmpipe(peer):
    """The camera stands on a huge floor: triangles cross the near plane and go behind the eye."""
    data = {"camera": {"eye": [0, 0.3, 0], "target": [0, 0.3, -1], "width": 200, "height": 150, "near": 0.05},
            "light": {"type": "directional", "position": [0, 10, 0], "target": [0, 0, 0], "up": [0, 0, -1],
                      "half_extent": 5, "near": 1, "far": 20, "resolution": 64},
            "meshes": [{"primitive": "plane", "size": 400},
                       {"primitive": "box", "extents": [1, 1, 1], "transform": {"translate": [0.2, 0.5, -0.4]}}]}
    scene = sl.scene_from_dict(data)
    cam = scene.camera
    assert_agreement(compare(peer, scene.triangles(), cam.view_from_world, cam.clip_from_view, cam.width, cam.height),
                     max_outliers=STRESS_OUTLIERS)
