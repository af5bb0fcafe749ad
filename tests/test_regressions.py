"""Regressions found in review: each asserts the correct value on a scene that once broke."""
from __future__ import annotations

import numpy as np

import shadowlab as sl

# A single vertical wall, lit from the side it faces: nothing else is in the light's view,
# so every texel around the wall's image is empty, and steep receiver planes are extrapolated.
WALL = {
    "camera": {"eye": [-3.0, 1.0, 0.5], "target": [1.0, 1.0, 0.0], "width": 48, "height": 32},
    "light": {"type": "spot", "position": [0.0, 5.0, 0.0], "target": [0.0, 0.0, 0.0], "up": [0, 0, -1], "fov_y_deg": 60,
              "resolution": 64, "near": 0.5, "far": 20.0, "size": 4.0},
    "meshes": [{"primitive": "plane", "size": 2, "transform": {"rotate_deg": [0, 0, 90], "translate": [1, 1, 0]}}],
}


def wall():
    scene = sl.scene_from_dict(WALL)
    return scene, sl.render_gbuffer(scene), sl.render_shadow_map(scene)


def test_pcss_never_returns_nan_and_empty_texels_are_not_blockers():
    scene, gb, sm = wall()
    assert gb.mask.sum() > 100
    for params in ({}, {"light_size": 0.5, "search": "fixed", "search_radius": 16.0}):
        vis = sl.visibility(gb, sm, "pcss", **params)
        assert np.all(np.isfinite(vis))
        # Nothing occludes the wall: fully lit where it faces the light.
        np.testing.assert_array_equal(vis[gb.mask], 1.0)


def test_wide_pcf_with_receiver_plane_is_not_shadowed_by_empty_texels():
    scene, gb, sm = wall()
    for params in ({"kernel": "box", "size": 41}, {"kernel": "vogel", "radius": 8.0, "samples": 32}):
        vis = sl.visibility(gb, sm, "pcf", **params)
        np.testing.assert_array_equal(vis[gb.mask], 1.0)
