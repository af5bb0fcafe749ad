"""The moment family in GLSL on llvmpipe (shadowlab.peers.llvmpipe_moments) agrees with shadowlab.

The GL side is an ordinary float32 GPU pipeline: llvmpipe's own light pass (linear depth in
R32F), a warp pass, two prefilter passes, and a full-screen visibility pass over shadowlab's
G-buffer positions. shadowlab computes the same in float64 from its own light pass. Measured on
the demo scene (spot) and a directional variant, 320x180, 512^2 maps: mean |diff| 3e-8 ... 1.2e-6,
max 0.003 (Hausdorff, where float32 rounding decides whether a root leaves [-1, 1]), at most
0.023 % of pixels beyond 1e-3. A texel-mapping or prefilter error would move whole shadow edges
(3-4 % of the pixels are shadowed).
"""
from __future__ import annotations

import numpy as np
import pytest

import moderngl  # noqa: F401  (a peer CI installs: fail, never skip)

import shadowlab as sl  # noqa: E402
from shadowlab.demo import demo_scene, demo_scene_dict  # noqa: E402
from shadowlab.peers.llvmpipe import GLPeer  # noqa: E402
from shadowlab.peers.llvmpipe_moments import GLMomentRenderer  # noqa: E402
from shadowlab.peers.llvmpipe_shadows import GLShadowRenderer  # noqa: E402

pytestmark = pytest.mark.gl

MAX_MEAN_ABS = 1e-5
MAX_FRACTION_OFF = 1e-3   # of pixels beyond 1e-3
MAX_ABS = 0.02


def _directional_scene():
    d = demo_scene_dict(width=320, height=180, resolution=512)
    d["light"] = {"type": "directional", "position": [-6.0, 9.0, 4.0], "target": [0.0, 0.0, 0.0],
                  "up": [0, 1, 0], "half_extent": 7.5, "near": 1.0, "far": 30.0, "resolution": 512}
    return sl.scene_from_dict(d, source="<demo-directional>")


@pytest.fixture(scope="module")
def gm():
    with GLPeer() as peer:
        gl = GLShadowRenderer(peer)
        renderer = GLMomentRenderer(gl)
        yield renderer
        renderer.release()
        gl.release()


@pytest.fixture(scope="module", params=["spot", "directional"])
def case(request):
    scene = demo_scene(width=320, height=180, resolution=512) if request.param == "spot" else _directional_scene()
    return scene, sl.render_gbuffer(scene), sl.render_shadow_map(scene)


@pytest.mark.parametrize("technique, params", [
    ("evsm2", {}), ("evsm4", {}), ("evsm4", {"filter": "gaussian", "blur": 9, "light_bleed_reduction": 0.0}),
    ("msm", {}), ("msm", {"variant": "hausdorff"}), ("msm", {"blur": 1, "moment_bias": 3e-4}),
])
def test_moment_techniques_agree_with_llvmpipe(gm, case, technique, params):
    scene, gb, sm = case
    ours = sl.visibility(gb, sm, technique, **params)
    theirs = gm.visibility(scene, gb, technique, params)
    diff = np.abs(ours.astype(np.float64) - theirs)
    assert (ours < 0.5).mean() > 0.01, "the scene must have shadow"
    assert diff.mean() < MAX_MEAN_ABS and diff.max() < MAX_ABS, (diff.mean(), diff.max())
    assert (diff > 1e-3).mean() <= MAX_FRACTION_OFF, (diff > 1e-3).mean()
