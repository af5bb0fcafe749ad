"""Visibility techniques: properties, the lecture's examples, analytic cases, naive references."""
from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import shadowlab as sl
from shadowlab.vocab.params import ShadowlabWarning, check_params, technique_names
from shadowlab.vocab.transforms import look_at, ortho

from naive import naive_hard_visibility, naive_pcf_box
from scenes import (grazing_scene, parallel_squares_closed_form, parallel_squares_scene, synthetic_gbuffer,
                    synthetic_shadow_map)

ALL = technique_names()


@pytest.fixture(scope="module")
def grazing():
    scene = grazing_scene()
    gb, sm = sl.render_gbuffer(scene), sl.render_shadow_map(scene)
    return scene, gb, sm, sl.reference_visibility(scene, gb, samples=1)


def fractions(vis, ref, region):
    """(acne, leak): truly lit pixels darkened, truly shadowed pixels lit, within ``region``."""
    lit, shadowed = region & (ref == 1), region & (ref == 0)
    return ((vis < 0.5) & lit).sum() / lit.sum(), ((vis > 0.5) & shadowed).sum() / shadowed.sum()


# --- the lecture's worked example -------------------------------------------------------

def texel_centre_world(row, col, resolution, half_extent):
    """World (x, z) of a texel centre of a directional light looking down -Y with up = -Z."""
    x = ((col + 0.5) / resolution * 2 - 1) * half_extent
    y_view = (1 - (row + 0.5) / resolution * 2) * half_extent
    return x, -y_view


def down_light(resolution=8, half_extent=4.0):
    view = look_at([0, 5, 0], [0, 0, 0], [0, 0, -1])
    proj = ortho(-half_extent, half_extent, -half_extent, half_extent, 1.0, 10.0)
    return view, proj


def test_pcf_3x3_reproduces_the_lecture_example():
    """Comparison results 1,0,1 / 1,0,1 / 1,1,0 around the receiver give visibility 6/9 = 0.667."""
    resolution, half = 8, 4.0
    view, proj = down_light(resolution, half)
    results = np.array([[1, 0, 1], [1, 0, 1], [1, 1, 0]])
    depth = np.ones((resolution, resolution))
    depth[3:6, 3:6] = np.where(results == 1, 1.0, 0.0)  # 0 = a blocker in front of everything
    sm = synthetic_shadow_map(depth, view, proj)
    x, z = texel_centre_world(4, 4, resolution, half)
    gb = synthetic_gbuffer([[x, 0.0, z]], [[0, 1, 0]])
    vis = sl.visibility(gb, sm, "pcf", kernel="box", size=3, constant_bias=0, slope_bias=0)
    assert vis[0, 0] == np.float32(6 / 9)
    assert round(float(vis[0, 0]), 3) == 0.667


def test_bilinear_pcf_weights_the_four_nearest_texels():
    resolution, half = 8, 4.0
    view, proj = down_light(resolution, half)
    depth = np.ones((resolution, resolution))
    depth[4, 4] = 0.0  # only texel (4, 4) shadows
    sm = synthetic_shadow_map(depth, view, proj)
    # A quarter texel right of and below texel (3, 3)'s centre... towards (4, 4): weights 0.25 x 0.75.
    texel = 2 * half / resolution
    x, z = texel_centre_world(3, 3, resolution, half)
    gb = synthetic_gbuffer([[x + 0.25 * texel, 0.0, z + 0.75 * texel]], [[0, 1, 0]])
    vis = sl.visibility(gb, sm, "pcf", kernel="bilinear", constant_bias=0, slope_bias=0)
    assert vis[0, 0] == pytest.approx(1 - 0.25 * 0.75, abs=1e-6)


# --- properties on real scenes ----------------------------------------------------------

def test_every_technique_is_in_0_1_and_1_on_background(grazing):
    scene, gb, sm, _ = grazing
    assert (~gb.mask).any()
    for name in ALL:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ShadowlabWarning)
            vis = sl.visibility(gb, sm, name)
        assert vis.dtype == np.float32 and vis.shape == gb.mask.shape
        assert np.all((vis >= 0) & (vis <= 1)), name
        assert np.all(vis[~gb.mask] == 1.0), name


def test_fully_lit_plane_is_lit_everywhere():
    scene = grazing_scene(elevation_deg=40, box=False, resolution=512, width=96, height=72)
    gb, sm = sl.render_gbuffer(scene), sl.render_shadow_map(scene)
    for name in ALL:
        params = {} if name != "hard" else None
        if params is None:
            continue  # hard has no bias: it shows acne by design (tested below)
        vis = sl.visibility(gb, sm, name)
        assert vis[gb.mask].min() >= 0.999, (name, vis[gb.mask].min())


def test_point_under_a_large_occluder_is_in_shadow():
    scene = parallel_squares_scene(occluder_side=6.0, occluder_height=1.0, resolution=256, image=64)
    sm = sl.render_shadow_map(scene)
    # Floor points under the occluder's middle (hidden from the camera above it), far from its edges.
    g = np.linspace(-1.0, 1.0, 9)
    points = [[x, 0.0, z] for x in g for z in g]
    gb = synthetic_gbuffer(points, [[0, 1, 0]] * len(points))
    for name in ALL:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ShadowlabWarning)
            vis = sl.visibility(gb, sm, name)
        assert vis.max() <= 0.02, (name, vis.max())


def test_pcf_with_a_1x1_kernel_equals_bias(grazing):
    _, gb, sm, _ = grazing
    params = dict(constant_bias=0.0003, slope_bias=0.001, normal_offset=0.5)
    np.testing.assert_array_equal(sl.visibility(gb, sm, "pcf", kernel="box", size=1, **params),
                                  sl.visibility(gb, sm, "bias", **params))


def test_pcss_with_zero_light_size_equals_the_hard_test(grazing):
    """Same test, but PCSS compares linear depths: only float32 ties may differ."""
    _, gb, sm, _ = grazing
    pcss = sl.visibility(gb, sm, "pcss", light_size=0.0, normal_offset=0.0, receiver_plane=False)
    hard = sl.visibility(gb, sm, "hard")
    assert np.mean(pcss != hard) < 1e-3
    assert set(np.unique(pcss)) <= {0.0, 1.0}


def test_visibility_never_decreases_as_bias_grows(grazing):
    _, gb, sm, _ = grazing
    previous = sl.visibility(gb, sm, "hard")
    for constant in (0.0001, 0.0005, 0.002, 0.01, 0.05):
        for name, params in (("bias", {"slope_bias": 0.0, "max_bias": 1.0}), ("pcf", {"slope_bias": 0.0, "max_bias": 1.0})):
            vis = sl.visibility(gb, sm, name, constant_bias=constant, **params)
            if name == "bias":
                assert np.all(vis >= previous)
                current = vis
        previous = current


def test_hard_matches_the_naive_reference(grazing):
    scene = grazing_scene(resolution=128, width=40, height=30)
    gb, sm = sl.render_gbuffer(scene), sl.render_shadow_map(scene)
    np.testing.assert_array_equal(sl.visibility(gb, sm, "hard"), naive_hard_visibility(gb, sm))
    np.testing.assert_array_equal(sl.visibility(gb, sm, "bias", constant_bias=0.001, slope_bias=0.0),
                                  naive_hard_visibility(gb, sm, bias=0.001))
    np.testing.assert_allclose(sl.visibility(gb, sm, "pcf", size=5, constant_bias=0.001, slope_bias=0.0, receiver_plane=False),
                               naive_pcf_box(gb, sm, 5, 0.001), atol=1e-6)


# --- acne and peter-panning, against the ray-traced reference ----------------------------

def test_hard_shows_acne_and_slope_bias_removes_it(grazing):
    _, gb, sm, ref = grazing
    floor = gb.mesh_id == 0
    acne_hard, _ = fractions(sl.visibility(gb, sm, "hard"), ref, floor)
    acne_slope, leak_slope = fractions(sl.visibility(gb, sm, "bias", constant_bias=0.0002, slope_bias=0.002), ref, floor)
    acne_small_constant, _ = fractions(sl.visibility(gb, sm, "bias", constant_bias=0.0002, slope_bias=0.0), ref, floor)
    assert acne_hard > 0.3  # a large fraction of the lit floor shadows itself
    assert acne_small_constant > 0.1  # too little bias: still acne
    assert acne_slope < 0.002
    assert leak_slope < 0.002


def test_too_much_constant_bias_detaches_the_shadow(grazing):
    """Peter-panning: the shadow starts a gap away from the box's foot, as wide as the bias."""
    scene, gb, sm, ref = grazing
    floor = gb.mesh_id == 0
    bias_window = 0.05
    vis = sl.visibility(gb, sm, "bias", constant_bias=bias_window, slope_bias=0.0, max_bias=1.0)
    _, leak = fractions(vis, ref, floor)
    _, leak_small = fractions(sl.visibility(gb, sm, "bias", constant_bias=0.002, slope_bias=0.0), ref, floor)
    assert leak > 0.01 and leak > 10 * leak_small
    # Directional light: window depth is linear, so the bias is bias * (far - near) world units
    # along the light ray; a ray grazing the box at elevation e is closer than that to the
    # floor over a horizontal distance bias_world * cos(e) from the box's foot.
    light = scene.light
    bias_world = bias_window * (light.far - light.near)
    to_light = -light.basis()[2]
    elevation = math.asin(to_light[1])
    gap = bias_world * math.cos(elevation)
    leaked = floor & (ref == 0) & (vis > 0.5)
    p = gb.position[leaked].astype(np.float64)
    # Horizontal distance from the box (a 1.5-unit square footprint at the origin).
    dx = np.maximum(np.abs(p[:, 0]) - 0.75, 0)
    dz = np.maximum(np.abs(p[:, 2]) - 0.75, 0)
    distance = np.hypot(dx, dz)
    texel = 2 * light.half_extent / light.resolution
    assert distance.max() <= gap + 4 * texel
    assert distance.max() >= 0.7 * gap  # the gap really is that wide


def test_second_depth_removes_acne_without_bias_or_gap(grazing):
    _, gb, sm, ref = grazing
    floor_or_box = gb.mask
    with warnings.catch_warnings():
        warnings.simplefilter("error", ShadowlabWarning)  # the box is watertight: no warning
        vis = sl.visibility(gb, sm, "second_depth", constant_bias=0.0)
    acne, leak = fractions(vis, ref, floor_or_box)
    assert acne < 0.005 and leak < 0.005


def test_second_depth_warns_once_on_open_casters():
    scene = parallel_squares_scene(resolution=128, image=32)  # the occluder is an open quad
    gb, sm = sl.render_gbuffer(scene), sl.render_shadow_map(scene)
    assert sm.open_casters == ("occluder",)
    with pytest.warns(ShadowlabWarning, match="occluder is not watertight"):
        sl.visibility(gb, sm, "second_depth")


# --- PCSS against the closed form -----------------------------------------------------

def penumbra_width_along_x(x, vis, lo=0.1, hi=0.9):
    """10%-90% transition width of a monotonic visibility profile (world units)."""
    order = np.argsort(x)
    x, vis = x[order], vis[order]
    right = x > 0
    xs, vs = x[right], vis[right]
    return float(np.interp(hi, vs, xs) - np.interp(lo, vs, xs))


@pytest.mark.parametrize("occluder_height", [0.5, 1.0, 2.0])
def test_pcss_matches_the_parallel_squares_closed_form(occluder_height):
    light_height, side, size = 4.0, 1.0, 0.6
    scene = parallel_squares_scene(occluder_height, light_height, side, size, resolution=1024, image=200)
    gb, sm = sl.render_gbuffer(scene), sl.render_shadow_map(scene)
    floor = gb.mesh_id == 0
    truth = parallel_squares_closed_form(gb.position.astype(np.float64), occluder_height, light_height, side, size)
    penumbra = floor & (truth > 0.001) & (truth < 0.999)
    vis = sl.visibility(gb, sm, "pcss", blocker_samples=32, filter_samples=64)
    mae = np.abs(vis - truth)[penumbra].mean()
    # Measured 0.044 / 0.038 / 0.037 for heights 0.5 / 1 / 2 (a plain NVIDIA port: ~0.09).
    assert mae < 0.05, mae
    assert np.abs(vis - truth)[floor & ~penumbra].mean() < 0.005


@pytest.mark.parametrize("occluder_height", [0.5, 1.0, 2.0])
def test_pcss_is_accurate_at_its_default_settings(occluder_height):
    """Issue 15, accurate by default: with no parameter given, PCSS's penumbra on the
    parallel-squares scene is within 0.04 (mean absolute error) of the closed form, and the
    defaults are at least the 32 + 64 taps of the benchmark."""
    defaults = check_params("pcss", {})
    assert defaults["blocker_samples"] >= 32 and defaults["filter_samples"] >= 64
    light_height, side, size = 4.0, 1.0, 0.6
    scene = parallel_squares_scene(occluder_height, light_height, side, size, resolution=1024, image=200)
    gb, sm = sl.render_gbuffer(scene), sl.render_shadow_map(scene)
    floor = gb.mesh_id == 0
    truth = parallel_squares_closed_form(gb.position.astype(np.float64), occluder_height, light_height, side, size)
    penumbra = floor & (truth > 0.001) & (truth < 0.999)
    assert penumbra.sum() > 500  # the penumbra is hundreds of pixels wide: the mean means something
    vis = sl.visibility(gb, sm, "pcss")
    mae = np.abs(vis - truth)[penumbra].mean()
    # Measured 0.029 / 0.025 / 0.030 for heights 0.5 / 1 / 2 (16 + 16 taps: 0.096 / 0.076 / 0.079).
    assert mae <= 0.04, mae
    assert np.abs(vis - truth)[floor & ~penumbra].mean() < 0.005
    old = sl.visibility(gb, sm, "pcss", blocker_samples=16, filter_samples=16)
    assert np.abs(old - truth)[penumbra].mean() > 0.05  # the test has teeth: the old defaults fail it


def test_pcss_penumbra_grows_as_the_formula_says():
    light_height, side, size = 4.0, 1.0, 0.6
    widths, truths, formula = [], [], []
    for h in (0.5, 1.0, 2.0):
        scene = parallel_squares_scene(h, light_height, side, size, resolution=1024, image=64)
        sm = sl.render_shadow_map(scene)
        # A dense line of floor points across the shadow's edge (x > 0) at z = 0.
        x = np.linspace(0.0, 1.5, 1501)
        points = np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=1)
        gb = synthetic_gbuffer(points, [[0, 1, 0]] * len(x))
        vis = sl.visibility(gb, sm, "pcss", blocker_samples=32, filter_samples=64, rotate=False)[0]
        truth = parallel_squares_closed_form(points, h, light_height, side, size)
        widths.append(penumbra_width_along_x(x, vis))
        truths.append(penumbra_width_along_x(x, truth))
        # w = (d_receiver - d_blocker) * w_light / d_blocker; a linear ramp's 10-90% width is 0.8 w.
        formula.append(0.8 * (light_height - (light_height - h)) * size / (light_height - h))
    widths = np.array(widths)
    np.testing.assert_allclose(truths, formula, rtol=0.01)  # the closed form is the formula here
    assert np.all(np.diff(widths) > 0)
    np.testing.assert_allclose(widths, formula, rtol=0.15)


# --- every light type ----------------------------------------------------------------

def test_cube_map_shadows_all_six_directions():
    """A caster on each side of a point light shadows a floor/wall patch in each direction."""
    boxes = []
    for axis in range(3):
        for sign in (1, -1):
            t = [0.0, 0.0, 0.0]
            t[axis] = 1.0 * sign
            boxes.append({"primitive": "box", "extents": [0.4, 0.4, 0.4], "transform": {"translate": t}})
    room = {"primitive": "box", "extents": [6, 6, 6]}
    scene = sl.scene_from_dict({
        "camera": {"eye": [0.5, 0.4, 0.3], "target": [0, 0, -1], "width": 8, "height": 8},
        "light": {"type": "point", "position": [0, 0, 0], "near": 0.1, "far": 20, "resolution": 128},
        "meshes": [room] + boxes})
    sm = sl.render_shadow_map(scene)
    assert sm.depth.shape == (6, 128, 128)
    # Points on the room's walls straight behind each caster, seen along each axis.
    points, normals = [], []
    for axis in range(3):
        for sign in (1, -1):
            p = [0.0, 0.0, 0.0]
            p[axis] = 3.0 * sign
            n = [0.0, 0.0, 0.0]
            n[axis] = -sign
            points.append(p)
            normals.append(n)
            q = list(p)
            q[(axis + 1) % 3] = 2.0  # and a wall point away from the caster: lit
            points.append(q)
            normals.append(n)
    gb = synthetic_gbuffer(points, normals)
    for name in ALL:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ShadowlabWarning)
            vis = sl.visibility(gb, sm, name)[0]
        np.testing.assert_array_less(vis[0::2], 0.05, err_msg=name)
        np.testing.assert_array_less(0.95, vis[1::2], err_msg=name)
    np.testing.assert_array_equal(sl.visibility(gb, sm, "hard"), naive_hard_visibility(gb, sm))


def test_pcf_crosses_cube_face_edges():
    """A filter near a face's edge reads the neighbouring face (clamping would see no blocker)."""
    occluder = {"primitive": "plane", "size": [0.6, 0.6],
                "transform": {"translate": [1.0, 1.35, 0.0], "rotate_deg": [0, 0, 0]}}
    scene = sl.scene_from_dict({
        "camera": {"eye": [3, 3, 3], "target": [0, 0, 0], "width": 8, "height": 8},
        "light": {"type": "point", "position": [0, 0, 0], "near": 0.1, "far": 20, "resolution": 64},
        "meshes": [occluder]})
    sm = sl.render_shadow_map(scene)
    # Receiver in the +X face just below its top edge (y/x = 0.97); the occluder lies in the +Y face.
    p = np.array([2.0, 1.94, 0.0])
    gb = synthetic_gbuffer([p], [-p / np.linalg.norm(p)])
    assert sl.visibility(gb, sm, "hard")[0, 0] == 1.0
    vis = sl.visibility(gb, sm, "pcf", kernel="box", size=9)[0, 0]
    assert 0.0 < vis < 1.0


@pytest.mark.parametrize("light", [
    {"type": "spot", "position": [2, 5, 1], "target": [0, 0, 0], "fov_y_deg": 70, "resolution": 256, "size": 0.3},
    {"type": "directional", "position": [2, 5, 1], "target": [0, 0, 0], "half_extent": 4, "resolution": 256,
     "angular_size_deg": 3},
    {"type": "point", "position": [1, 3, 0.5], "resolution": 128, "size": 0.3, "near": 0.2},
], ids=["spot", "directional", "point"])
def test_every_technique_agrees_with_the_reference_on_every_light(light):
    scene = sl.scene_from_dict({
        "camera": {"eye": [4, 4, 4], "target": [0, 0.3, 0], "width": 64, "height": 48},
        "light": light,
        "meshes": [{"primitive": "plane", "size": 6},
                   {"primitive": "icosphere", "radius": 0.6, "subdivisions": 2, "transform": {"translate": [0, 0.9, 0]}}]})
    gb, sm = sl.render_gbuffer(scene), sl.render_shadow_map(scene)
    hard_ref = sl.reference_visibility(scene, gb, samples=1)
    soft_ref = sl.reference_visibility(scene, gb, samples=64)
    for name in ALL:
        if name == "hard":
            continue
        vis = sl.visibility(gb, sm, name)
        ref = hard_ref if name in ("bias", "second_depth") else soft_ref
        assert np.abs(vis - ref)[gb.mask].mean() < 0.05, name


def test_defaults_are_listed_and_complete():
    for name in ALL:
        full = check_params(name, {})
        assert set(full) == set(sl.TECHNIQUE_PARAMS[name])


# ---------------------------------------------------------------------------------------
# Regressions found in review: each asserts the correct value on a scene that once broke.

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
