"""shadowlab.core.techniques.comparison: the one-face kernel (a row's receivers vectorised,
then compared) against the per-pixel kernel and the naive reference, on receivers chosen to
reach every branch the vectorised row turns into a select."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import shadowlab as sl
from shadowlab.core.parallel import run_items
from shadowlab.core.techniques import comparison
from shadowlab.core.techniques.receiver import BiasSettings, surfaces
from shadowlab.core.lightspace import light_space
from naive import naive_hard_visibility
from scenes import synthetic_gbuffer

SPOT = {
    "camera": {"eye": [6.0, 9.0, 8.0], "target": [0, 0.5, 0], "width": 8, "height": 8},
    "light": {"type": "spot", "position": [0.5, 12.0, 0.3], "target": [1.5, 0.0, 0.3], "fov_y_deg": 60,
              "near": 0.5, "far": 30.0, "resolution": 96},
    "meshes": [{"name": "floor", "primitive": "plane", "size": 40},
               {"name": "box", "primitive": "box", "extents": [2, 2, 2], "transform": {"translate": [0, 1, 0]}}],
}
DIRECTIONAL = {
    "camera": SPOT["camera"],
    "light": {"type": "directional", "position": [6.0, 8.0, 2.0], "target": [0, 0, 0], "half_extent": 6.0,
              "near": 1.0, "far": 25.0, "resolution": 96},
    "meshes": SPOT["meshes"],
}


def receivers(light_position, rng, rows=7, cols=61):
    """A (rows, cols) G-buffer: points on and above the floor and the box, with random unit
    normals, plus points at the light itself, behind it, beyond the far plane and off the
    map's sides, a few off the coverage mask, and a few with zero normals."""
    n = rows * cols
    points = np.column_stack([rng.uniform(-7, 7, n), rng.choice([0.0, 2.0, 1.0], n) * rng.uniform(0.9, 1.0, n),
                              rng.uniform(-7, 7, n)])
    k = n // 10
    points[:k] = np.asarray(light_position)  # the light direction's 0-length case
    points[k:2 * k] = np.asarray(light_position) + [0.0, 5.0, 0.0]  # behind a spot light (w <= 0)
    points[2 * k:3 * k, 1] = -60.0  # beyond the far plane
    points[3 * k:4 * k, 0] = 40.0  # off the map's side
    normals = rng.normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    normals[4 * k:4 * k + 5] = 0.0
    order = rng.permutation(n)
    gb = synthetic_gbuffer(points[order], normals[order])
    gb = dataclasses.replace(gb, **{name: getattr(gb, name).reshape((rows, cols) + getattr(gb, name).shape[2:])
                                    for name in ("position", "normal", "geometric_normal", "albedo", "depth",
                                                 "linear_depth", "triangle_id", "mesh_id", "mask")})
    gb.mask[rng.random((rows, cols)) < 0.1] = False
    return gb


def per_pixel(gb, sm, **bias):
    """The visibility of the per-pixel kernel (``_single_kernel``, the point lights' path)."""
    out = np.empty(gb.mask.shape, np.float32)
    b = BiasSettings(float(bias.get("constant_bias", 0.0)), float(bias.get("slope_bias", 0.0)),
                     bias.get("slope_mode") == "tan", float(bias.get("max_bias", 0.01)),
                     float(bias.get("normal_offset", 0.0)))
    settings = comparison.ComparisonSettings(0, 1, False, 0, False, sm.depth_format.endswith("reversed"))
    run_items(comparison._single_kernel, out.shape[0], surfaces(gb), light_space(sm), sm.depth, np.zeros((1, 2)),
              settings, b, out)
    return out


BIASES = [dict(constant_bias=0.0, slope_bias=0.0, max_bias=0.0), dict(constant_bias=0.002, slope_bias=0.0),
          dict(constant_bias=0.0005, slope_bias=0.004), dict(constant_bias=0.0002, slope_bias=0.001, slope_mode="tan"),
          dict(constant_bias=0.0005, slope_bias=0.002, normal_offset=1.5),
          dict(constant_bias=0.0, slope_bias=0.003, slope_mode="tan", normal_offset=0.7)]


@pytest.mark.parametrize("doc", [SPOT, DIRECTIONAL], ids=["spot", "directional"])
@pytest.mark.parametrize("depth_format", ["float32", "float32_reversed"])
def test_one_face_kernel_equals_the_per_pixel_kernel(doc, depth_format):
    doc = {**doc, "light": {**doc["light"], "depth_format": depth_format}}
    sm = sl.render_shadow_map(sl.scene_from_dict(doc))
    gb = receivers(doc["light"]["position"], np.random.default_rng(7))
    for bias in BIASES:
        ours = sl.visibility(gb, sm, "bias", **bias)
        theirs = per_pixel(gb, sm, **bias)
        np.testing.assert_array_equal(ours, theirs, err_msg=str(bias))
        assert comparison._one_face_kernel.signatures  # the public path took the one-face kernel
        # Both lit and shadowed receivers, and ones outside the frustum, were tested.
        assert 0 < np.count_nonzero(ours == 0.0) < ours.size - np.count_nonzero(~gb.mask)


@pytest.mark.parametrize("doc", [SPOT, DIRECTIONAL], ids=["spot", "directional"])
def test_one_face_kernel_matches_the_naive_reference(doc):
    """On the scene's own G-buffer (acne, the box's shadow) and on the edge cases above."""
    scene = sl.scene_from_dict({**doc, "camera": {**doc["camera"], "width": 64, "height": 48}})
    sm = sl.render_shadow_map(scene)
    for gb in (sl.render_gbuffer(scene), receivers(doc["light"]["position"], np.random.default_rng(11))):
        hard = sl.visibility(gb, sm, "hard")
        np.testing.assert_array_equal(hard, naive_hard_visibility(gb, sm))
        np.testing.assert_array_equal(sl.visibility(gb, sm, "bias", constant_bias=0.003, slope_bias=0.0),
                                      naive_hard_visibility(gb, sm, bias=0.003))
    assert 0.05 < np.mean(hard == 0.0) and 0.05 < np.mean(hard == 1.0)
