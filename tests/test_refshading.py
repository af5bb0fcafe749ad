"""shadowlab.measure.refshading: the shading integral with visibility inside vs the split approximation.

Scene: a floor point at the origin under a square spot light of side ``size`` at height
LIGHT_HEIGHT looking straight down; optionally a half-plane occluder at OCCLUDER_HEIGHT
covering x < 0, which hides exactly the x < 0 half of the light from the origin (and the
stratified grid has a column boundary there, so the visible fraction is exactly 1/2).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

import embreex  # noqa: F401  (a peer CI installs: fail, never skip)

from shadowlab.measure.reference import reference_visibility  # noqa: E402
from shadowlab.measure.refshading import approximation_summary, reference_shading  # noqa: E402
from shadowlab.core.scene import scene_from_dict  # noqa: E402

from test_metrics import floor_gbuffer  # noqa: E402

LIGHT_HEIGHT = 4.0
OCCLUDER_HEIGHT = 2.0
SAMPLES = 256
LARGE_LIGHT = 2.0
SMALL_LIGHT = 0.05
SHININESS = 64.0
# Eye positions (world): on the -x side the mirror direction points into the visible (x > 0)
# half of the light; on the z axis the configuration is symmetric in x.
EYE_HIGHLIGHT_VISIBLE = [-3.0, 3.0, 0.0]
EYE_HIGHLIGHT_HIDDEN = [3.0, 3.0, 0.0]
EYE_SYMMETRIC = [0.0, 3.0, 3.0]


def make_scene(size, occluder=True):
    meshes = [{"name": "floor", "primitive": "plane", "size": 20}]
    if occluder:
        meshes.append({"name": "half", "primitive": "plane", "size": [10, 10],
                       "transform": {"translate": [-5, OCCLUDER_HEIGHT, 0]}})
    return scene_from_dict({
        "camera": {"eye": [0, 3, 6], "target": [0, 0, 0], "width": 8, "height": 8},
        "light": {"type": "spot", "position": [0, LIGHT_HEIGHT, 0], "target": [0, 0, 0], "up": [0, 0, -1],
                  "fov_y_deg": 90, "size": size, "resolution": 64, "intensity": 1.0},
        "meshes": meshes})


def point_gbuffer(eye):
    gb = floor_gbuffer(h=1, w=1, dx=0.0)
    gb.eye = np.asarray(eye, dtype=np.float64)
    return gb


def parallel_square_form_factor(side, height):
    """Form factor from a point to a parallel square of ``side`` centred above it at ``height``
    (four corner rectangles; Howell's catalogue, configuration B-3)."""
    x = y = 0.5 * side / height
    corner = (x / math.sqrt(1 + x * x) * math.atan(y / math.sqrt(1 + x * x))
              + y / math.sqrt(1 + y * y) * math.atan(x / math.sqrt(1 + y * y))) / (2 * math.pi)
    return 4 * corner


def test_unoccluded_lambert_matches_form_factor():
    scene = make_scene(LARGE_LIGHT, occluder=False)
    res = reference_shading(scene, point_gbuffer(EYE_SYMMETRIC), SAMPLES, brdf="lambert")
    # L_e = I D^2 / size^2 with D = LIGHT_HEIGHT; Lambert radiance = L_e * F.
    l_e = LIGHT_HEIGHT ** 2 / LARGE_LIGHT ** 2
    expected = l_e * parallel_square_form_factor(LARGE_LIGHT, LIGHT_HEIGHT)
    assert res["full"][0, 0] == pytest.approx(expected, rel=2e-3)
    assert res["visibility"][0, 0] == 1.0
    assert res["error"][0, 0] == 0.0          # V = 1 everywhere: the split is exact


@pytest.mark.parametrize("brdf", ["lambert", "blinn_phong"])
def test_split_is_exact_outside_the_penumbra(brdf):
    """Fully lit or fully shadowed pixels: split == full exactly, whatever the BRDF."""
    scene = make_scene(LARGE_LIGHT)
    gb = floor_gbuffer(h=4, w=40, dx=0.25, x0=-5.0, z0=-0.5)  # x from -5 (umbra) to 4.75 (lit)
    gb.eye = np.array(EYE_HIGHLIGHT_VISIBLE)
    res = reference_shading(scene, gb, 64, brdf=brdf, shininess=SHININESS)
    v = res["visibility"]
    assert (v == 0).any() and (v == 1).any() and ((v > 0) & (v < 1)).any()
    outside = (v == 0) | (v == 1)
    assert np.all(res["error"][outside] == 0.0)
    assert approximation_summary(res, gb)["max_error_outside_penumbra"] == 0.0


def test_visibility_is_the_reference():
    scene = make_scene(LARGE_LIGHT)
    gb = floor_gbuffer(h=5, w=30, dx=0.2, x0=-3.0, z0=-0.5)
    res = reference_shading(scene, gb, 64, seed=7, brdf="blinn_phong")
    assert np.array_equal(res["visibility"], reference_visibility(scene, gb, samples=64, seed=7))


def rel_error(size, brdf, eye):
    res = reference_shading(make_scene(size), point_gbuffer(eye), SAMPLES, brdf=brdf, shininess=SHININESS)
    assert res["visibility"][0, 0] == 0.5     # exactly half the light is visible
    return float(res["error"][0, 0] / res["unshadowed"][0, 0])


def test_lambert_half_occluded_symmetric_light_holds():
    """Lambert + symmetric geometry: both halves of the light contribute equally, so the
    split approximation is exact up to the sampling of the two halves."""
    for eye in (EYE_HIGHLIGHT_VISIBLE, EYE_SYMMETRIC):
        assert abs(rel_error(LARGE_LIGHT, "lambert", eye)) < 1e-3


def test_glossy_large_light_breaks():
    """Glossy lobe towards the visible half: full > split (the approximation is too dark);
    towards the hidden half: full < split (too bright); symmetric: no error."""
    visible = rel_error(LARGE_LIGHT, "blinn_phong", EYE_HIGHLIGHT_VISIBLE)
    hidden = rel_error(LARGE_LIGHT, "blinn_phong", EYE_HIGHLIGHT_HIDDEN)
    assert visible < -0.3
    assert hidden > 0.3
    assert abs(rel_error(LARGE_LIGHT, "blinn_phong", EYE_SYMMETRIC)) < 0.01


def test_glossy_small_light_holds():
    """The same glossy configuration under a small light: the error shrinks by > 10x."""
    small = abs(rel_error(SMALL_LIGHT, "blinn_phong", EYE_HIGHLIGHT_VISIBLE))
    large = abs(rel_error(LARGE_LIGHT, "blinn_phong", EYE_HIGHLIGHT_VISIBLE))
    assert small < 0.05 and small * 10 < large


def test_bad_parameters():
    from shadowlab.vocab.errors import ParameterError

    scene = make_scene(LARGE_LIGHT)
    gb = point_gbuffer(EYE_SYMMETRIC)
    with pytest.raises(ParameterError):
        reference_shading(scene, gb, 16, brdf="phong")
    with pytest.raises(ParameterError):
        reference_shading(scene, gb, 16, brdf="blinn_phong", specular=1.5)
    with pytest.raises(ParameterError):
        reference_shading(scene, gb, 0)
