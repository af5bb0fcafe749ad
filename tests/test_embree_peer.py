"""shadowlab.peers.embree_tracer: an independent Embree tracer agrees with the reference bit for bit.

The peer shares no code with shadowlab.measure (only the sampling specification), so its
agreement with reference_visibility on the demo scene -- hard and soft, every pixel exact
-- checks both the reference's kernels and that the benchmark's two sides trace the same
rays.
"""
from __future__ import annotations

import numpy as np
import pytest

import embreex  # noqa: F401  (a peer CI installs: fail, never skip)

from shadowlab.core.buffers import render_gbuffer
from shadowlab.core.scene import scene_from_dict
from shadowlab.demo import demo_scene_dict
from shadowlab.measure.raytrace import RayCaster
from shadowlab.measure.reference import RAY_OFFSET_REL, reference_visibility
from shadowlab.peers.bench.reference import peer_light
from shadowlab.peers.embree_tracer import EmbreeTracer
from shadowlab.vocab.errors import ParameterError


def _scene(light=None):
    doc = demo_scene_dict(width=96, height=54, resolution=128)
    if light:
        doc["light"] = light
    return scene_from_dict(doc, source="<test>")


@pytest.mark.parametrize("light,samples", [
    (None, 1), (None, 16), (None, 25), (None, 64),
    ({"type": "point", "position": [-2.0, 4.0, 2.0], "size": 0.4, "resolution": 64}, 1),
    ({"type": "directional", "position": [-5.0, 8.0, 3.0], "target": [0, 0, 0], "half_extent": 8.0,
      "resolution": 64, "angular_size_deg": 2.0}, 1),
])
def test_peer_matches_reference_bit_for_bit(light, samples):
    scene = _scene(light)
    gb = render_gbuffer(scene)
    tris = scene.triangles()
    ref_stats = {}
    ref = reference_visibility(scene, gb, samples=samples, seed=11, caster=RayCaster(tris, threads=2),
                               stats=ref_stats)
    peer = EmbreeTracer(tris, threads=2, rays_per_call=5_000)          # several batches
    vis, stats = peer.visibility(gb.position, gb.geometric_normal, gb.mask, peer_light(scene), samples, 11,
                                 RAY_OFFSET_REL * scene.scale)
    np.testing.assert_array_equal(vis, ref)
    assert stats["rays"] == ref_stats["rays"] > 0
    assert stats["embree_seconds"] > 0 and ((ref > 0) & (ref < 1)).any() == (samples > 1)


def test_peer_refuses_what_it_cannot_sample():
    scene = _scene({"type": "point", "position": [-2.0, 4.0, 2.0], "size": 0.4, "resolution": 64})
    gb = render_gbuffer(scene)
    peer = EmbreeTracer(scene.triangles())
    with pytest.raises(ParameterError, match="square"):
        peer.visibility(gb.position, gb.geometric_normal, gb.mask, peer_light(scene), 16, 0, 1e-3)
    with pytest.raises(ParameterError, match="non-empty"):
        EmbreeTracer(np.zeros((0, 3, 3)))
