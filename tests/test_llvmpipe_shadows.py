"""The GLSL shadow techniques on llvmpipe agree with shadowlab's kernels.

Both renderers draw the demo scene (320x180, 512^2 map) and a directional-light variant;
the visibility images are compared per pixel. The passes and the techniques are the
same algorithm, so the only differences are float32 (GLSL) against float64 arithmetic
on float32 buffers: a receiver within rounding of the stored depth (hard shadows' acne
boundaries, where receiver depth equals the texel-centre depth) or a tap within rounding
of a texel boundary can go either way. Measured on the demo scene (spot / directional):
hard differs on 0.009 % / 0.005 % of pixels, pcf 5x5 and bias on none, pcss mean
|diff| 6e-8 / 1.3e-7.
"""
from __future__ import annotations

import numpy as np
import pytest

import moderngl  # noqa: F401  (a peer CI installs: fail, never skip)

import shadowlab as sl  # noqa: E402
from shadowlab.demo import demo_scene, demo_scene_dict  # noqa: E402

from shadowlab.peers.gl import GLGeometry  # noqa: E402
from shadowlab.peers.llvmpipe import GLPeer  # noqa: E402  (CI installs the peer: fail, never skip)
from shadowlab.peers.llvmpipe_shadows import GLShadowRenderer  # noqa: E402

pytestmark = pytest.mark.gl  # drives Mesa llvmpipe (deselect with -m "not gl")

# A pixel "differs" when the two visibilities differ by more than this (PCF steps are 1/25).
DIFF_TOL = 1e-3
# Hard / bias / PCF: at most this fraction of pixels may differ. Measured 9e-5 (hard),
# 5e-5 (pcf 5x5), 0 (bias): the float32 rounding cases above; the bound leaves 5x headroom
# and is far below the 30 % acne of 'hard' that a wrong texel mapping or depth would flip.
MAX_DIFF_FRACTION = 5e-3
# PCSS: measured mean |diff| 6e-8 (spot) and 1.3e-7 (directional), 0 % / 0.002 % of pixels
# beyond DIFF_TOL. The bound is ~100x that, yet a changed tap pattern (e.g. an inclusive
# blocker grid) gives 2e-4 and 1.5 % of pixels, so the test follows shadowlab's definition.
MAX_PCSS_MEAN_ABS = 2e-5
# Light-pass depth, window units: llvmpipe evaluates the depth plane in float32 from the
# vertices (measured max 3e-7 spot, 1.1e-6 directional), shadowlab in float64.
WINDOW_DEPTH_TOL = 4e-6
LINEAR_DEPTH_REL_TOL = 1e-5   # light-pass linear depth, relative


def _directional_scene():
    d = demo_scene_dict(width=320, height=180, resolution=512)
    d["light"] = {"type": "directional", "position": [-6.0, 9.0, 4.0], "target": [0.0, 0.0, 0.0],
                  "up": [0, 1, 0], "half_extent": 7.5, "near": 1.0, "far": 30.0, "resolution": 512,
                  "angular_size_deg": 2.0}
    return sl.scene_from_dict(d, source="<demo-directional>")


@pytest.fixture(scope="module")
def gl():
    with GLPeer() as peer:
        renderer = GLShadowRenderer(peer)
        yield renderer
        renderer.release()


@pytest.fixture(scope="module", params=["spot", "directional"])
def case(request, gl):
    scene = demo_scene(width=320, height=180, resolution=512) if request.param == "spot" else _directional_scene()
    sm = sl.render_shadow_map(scene)
    gb = sl.render_gbuffer(scene)
    geom = gl.upload(scene.triangles())
    yield scene, sm, gb, geom
    geom.release()


def _gl_visibility(gl, scene, geom, technique, params, mode="forward"):
    cam, light = scene.camera, scene.light
    return gl.render_visibility(geom, cam.view_from_world, cam.clip_from_view, cam.width, cam.height,
                                light.view_from_world, light.clip_from_view, light.resolution, technique, params,
                                light=light, mode=mode)


def test_light_pass_matches(gl, case):
    scene, sm, gb, geom = case
    light = scene.light
    depth = gl.render_shadow_map(geom, light.view_from_world, light.clip_from_view, light.resolution)
    assert depth.shape == (light.resolution,) * 2 and depth.dtype == np.float32
    covered = sm.depth[0] < 1.0
    assert np.array_equal(depth < 1.0, covered)
    assert np.abs(depth - sm.depth[0])[covered].max() < WINDOW_DEPTH_TOL
    glsm = gl.light_pass(geom, light.view_from_world, light.clip_from_view, light.resolution, light=light)
    try:
        linear = gl.read_linear(glsm)
    finally:
        glsm.release()
    assert np.array_equal(np.isfinite(linear), covered)
    rel = np.abs(linear[covered] - sm.linear_depth[0][covered]) / sm.linear_depth[0][covered]
    assert rel.max() < LINEAR_DEPTH_REL_TOL


@pytest.mark.parametrize("technique, params", [
    ("hard", {}),
    ("bias", {}),
    ("bias", {"normal_offset": 1.0, "slope_mode": "tan", "slope_bias": 0.001}),
    ("pcf", {"size": 5}),
    ("pcf", {"kernel": "bilinear"}),
    ("pcf", {"kernel": "vogel", "samples": 12, "receiver_plane": True}),
])
def test_comparison_techniques_agree(gl, case, technique, params):
    scene, sm, gb, geom = case
    ref = sl.visibility(gb, sm, technique, **params)
    vis = _gl_visibility(gl, scene, geom, technique, params)
    assert vis.shape == ref.shape and vis.dtype == np.float32
    assert np.all(vis[~gb.mask] == 1.0)
    frac = float((np.abs(vis - ref) > DIFF_TOL).mean())
    assert frac <= MAX_DIFF_FRACTION, f"{technique} {params}: {frac:.4%} of pixels differ"
    # Not vacuous: the scene has shadows.
    assert (ref[gb.mask] < 1.0).mean() > 0.02


@pytest.mark.parametrize("params", [{}, {"blocker_samples": 32, "filter_samples": 64}])
def test_pcss_agrees(gl, case, params):
    scene, sm, gb, geom = case
    ref = sl.visibility(gb, sm, "pcss", **params)
    vis = _gl_visibility(gl, scene, geom, "pcss", params)
    diff = np.abs(vis - ref)
    assert float(diff.mean()) < MAX_PCSS_MEAN_ABS
    assert float((diff > DIFF_TOL).mean()) <= MAX_DIFF_FRACTION
    penumbra = (ref > 0.05) & (ref < 0.95)
    assert penumbra.mean() > 0.001  # soft edges exist, so the filter path is exercised


def test_deferred_equals_forward(gl, case):
    scene, sm, gb, geom = case
    for technique, params in (("hard", {}), ("pcf", {"size": 5}), ("pcss", {})):
        forward = _gl_visibility(gl, scene, geom, technique, params, mode="forward")
        deferred = _gl_visibility(gl, scene, geom, technique, params, mode="deferred")
        frac = float((np.abs(forward - deferred) > DIFF_TOL).mean())
        assert frac <= MAX_DIFF_FRACTION


def test_timings_and_validation(gl, case):
    scene, sm, gb, geom = case
    cam, light = scene.camera, scene.light
    t = {}
    gl.render_visibility(scene.triangles(), cam.view_from_world, cam.clip_from_view, 64, 36,
                         light.view_from_world, light.clip_from_view, 128, "pcss", {}, light=light, timings=t,
                         mode="deferred")
    for key in ("light_s", "light_reduce_s", "gbuffer_s", "kernel_s", "total_s"):
        assert t[key] >= 0.0
    with pytest.raises(sl.ParameterError):
        _gl_visibility(gl, scene, geom, "pcf", {"sise": 5})
    with pytest.raises(ValueError):
        _gl_visibility(gl, scene, geom, "vsm", {})


def test_one_geometry_handle_serves_both_peers(gl, case):
    """GLShadowRenderer.upload and GLPeer.upload give the same GLGeometry class: a handle
    with corner normals serves the peer's G-buffer and the shadow passes alike, and a handle
    from another context is refused."""
    scene, sm, gb, geom = case
    cam, light = scene.camera, scene.light
    with gl.upload(scene.triangles(), scene.corner_normals()) as both:
        assert type(both) is type(geom) and both.has_normals
        g = gl.peer.render_gbuffer(both, None, cam.clip_from_world, cam.width, cam.height)
        assert (g["mask"] != gb.mask).mean() <= 0.001 and g["mask"].mean() > 0.5
        assert np.array_equal(_gl_visibility(gl, scene, both, "pcf", {"size": 5}),
                              _gl_visibility(gl, scene, geom, "pcf", {"size": 5}))
    # A peer handle without face normals: they are made from its positions on first use.
    with gl.peer.upload(scene.triangles()) as plain:
        vis = _gl_visibility(gl, scene, plain, "hard", {})
        assert (np.abs(vis - sl.visibility(gb, sm, "hard")) > DIFF_TOL).mean() <= MAX_DIFF_FRACTION
    with pytest.raises(ValueError, match="released"):
        _gl_visibility(gl, scene, plain, "hard", {})
    # (An empty handle of another peer: a second GL context in this process would become current.)
    foreign = GLGeometry(object(), np.zeros((0, 3, 3), dtype=np.float32))
    with pytest.raises(ValueError, match="different GLPeer"):
        gl.light_pass(foreign, light.view_from_world, light.clip_from_view, light.resolution, light=light)
