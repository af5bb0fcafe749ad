"""shadowlab.measure.aliasing: the texel / pixel footprint ratio against closed forms."""
from __future__ import annotations

import math

import numpy as np
import pytest

from naive_aliasing import naive_aliasing_map, naive_aliasing_picture, whole_image_aliasing_map
from shadowlab.core.buffers import ShadowMap, render_gbuffer, render_shadow_map
from shadowlab.core.cascaded import render_light, select_cascades
from shadowlab.core.scene import scene_from_dict
from shadowlab.demo import demo_scene_dict
from shadowlab.measure import aliasing, metrics
from shadowlab.vocab.errors import ParameterError
from shadowlab.vocab.transforms import look_at, ortho

W, H = 64, 48
CAMERA_FOV = 50.0


def floor_scene(light, camera_height=6.0, tilt_deg=0.0, camera_along_normal=False, size=8.0):
    """A plane (tilted by ``tilt_deg`` about Z) seen by a camera straight down or along its normal."""
    t = math.radians(tilt_deg)
    normal = np.array([-math.sin(t), math.cos(t), 0.0])
    eye = normal * camera_height if camera_along_normal else np.array([0.0, camera_height, 0.0])
    return scene_from_dict({
        "camera": {"eye": eye.tolist(), "target": [0, 0, 0], "up": [0, 0, -1], "fov_y_deg": CAMERA_FOV,
                   "width": W, "height": H, "near": 0.1, "far": 50},
        "light": light,
        "meshes": [{"name": "floor", "primitive": "plane", "size": size,
                    "transform": {"rotate_deg": [0, 0, tilt_deg]}}]})


def ortho_down(half_extent=5.0, resolution=128):
    return {"type": "directional", "position": [0, 10, 0], "target": [0, 0, 0], "up": [0, 0, -1],
            "half_extent": half_extent, "near": 1, "far": 30, "resolution": resolution}


def spot(position, target=(0, 0, 0), fov=70.0, resolution=256):
    return {"type": "spot", "position": list(position), "target": list(target), "up": [0, 0, -1],
            "fov_y_deg": fov, "near": 0.5, "far": 30, "resolution": resolution}


def buffers(scene):
    return render_gbuffer(scene), render_shadow_map(scene)


def pixel_area_straight_down(distance):
    """World area of a pixel on a plane parallel to the image plane at ``distance`` (square pixels)."""
    return (2.0 * distance * math.tan(math.radians(CAMERA_FOV) / 2) / H) ** 2


def test_floor_under_orthographic_light_seen_straight_down_is_texel_over_pixel_area():
    h, r, d = 5.0, 128, 6.0
    gb, sm = buffers(floor_scene(ortho_down(h, r), camera_height=d))
    ratio = aliasing.aliasing_map(gb, sm)
    expected = (2 * h / r) ** 2 / pixel_area_straight_down(d)
    assert np.isfinite(ratio).sum() == gb.mask.sum() > 0.9 * W * H
    np.testing.assert_allclose(ratio[np.isfinite(ratio)], expected, rtol=1e-9)
    footprint, receiver = aliasing.texel_footprint(gb, sm)
    np.testing.assert_allclose(footprint[receiver], (2 * h / r) ** 2, rtol=1e-12)


@pytest.mark.parametrize("tilt", [20.0, 50.0])
def test_tilted_plane_stretches_the_texel_by_one_over_cosine(tilt):
    h, r, d = 6.0, 128, 5.0
    # The camera looks along the plane's normal (its pixel footprint is constant on it); the
    # orthographic light looks straight down: the texel's footprint grows by 1 / cos(tilt).
    gb, sm = buffers(floor_scene(ortho_down(h, r), camera_height=d, tilt_deg=tilt, camera_along_normal=True))
    ratio = aliasing.aliasing_map(gb, sm)
    sel = np.isfinite(ratio)
    assert sel.sum() > 0.5 * W * H
    expected = (2 * h / r) ** 2 / math.cos(math.radians(tilt)) / pixel_area_straight_down(d)
    np.testing.assert_allclose(ratio[sel], expected, rtol=1e-5)
    pixel = aliasing.pixel_footprint(gb.position, gb.geometric_normal, gb.view_from_world, gb.clip_from_view, W, H)
    np.testing.assert_allclose(pixel[gb.mask], pixel_area_straight_down(d), rtol=1e-5)


def test_camera_tilt_cancels_at_the_centre_pixel():
    """Camera straight down on a tilted plane: at the image centre the pixel footprint is the
    parallel one over cos(tilt), exactly (the homography's derivative on the optical axis)."""
    tilt, d = 35.0, 5.0
    gb, _ = buffers(floor_scene(ortho_down(), camera_height=d, tilt_deg=tilt))
    centre = np.array([[[0.0, 0.0, 0.0]]])
    n = np.array([[[-math.sin(math.radians(tilt)), math.cos(math.radians(tilt)), 0.0]]])
    pixel = aliasing.pixel_footprint(centre, n, gb.view_from_world, gb.clip_from_view, W, H)
    assert pixel[0, 0] == pytest.approx(pixel_area_straight_down(d) / math.cos(math.radians(tilt)), rel=1e-12)


def perspective_texel_area(points, normals, light_pos, axis, fov, resolution):
    """Closed form: a texel covers (2 z tan(fov/2) / R)^2 on the plane perpendicular to the
    light's axis at view depth z; projected along the ray onto the receiver it scales by
    |r . axis| / |r . n| (the distance-squared law with its two cosines)."""
    d = points - light_pos
    z = d @ axis
    with np.errstate(divide="ignore", invalid="ignore"):
        return _projected(d, z, normals, axis, fov, resolution)


def _projected(d, z, normals, axis, fov, resolution):
    r = d / np.linalg.norm(d, axis=-1, keepdims=True)
    return (2 * z * math.tan(math.radians(fov) / 2) / resolution) ** 2 * np.abs(r @ axis) / np.abs(
        np.sum(r * normals, axis=-1))


def test_spot_light_texel_footprint_follows_the_distance_squared_law():
    fov, r = 70.0, 256
    areas = {}
    for height in (2.0, 4.0):
        gb, sm = buffers(floor_scene(spot([0, height, 0], fov=fov, resolution=r), camera_height=6.0))
        footprint, receiver = aliasing.texel_footprint(gb, sm)
        assert receiver.sum() > 400
        # Straight down on a floor parallel to the map: constant (2 h tan / R)^2.
        np.testing.assert_allclose(footprint[receiver], (2 * height * math.tan(math.radians(fov) / 2) / r) ** 2,
                                   rtol=1e-9)
        areas[height] = np.nanmedian(aliasing.aliasing_map(gb, sm))
    assert areas[4.0] / areas[2.0] == pytest.approx(4.0, rel=1e-9)


def test_oblique_spot_light_matches_the_closed_form_with_both_cosines():
    fov, r = 60.0, 200
    light_pos = np.array([-3.0, 4.0, 2.0])
    gb, sm = buffers(floor_scene(spot(light_pos, fov=fov, resolution=r), camera_height=6.0, tilt_deg=10.0))
    footprint, receiver = aliasing.texel_footprint(gb, sm)
    assert receiver.sum() > 0.3 * W * H
    axis = -light_pos / np.linalg.norm(light_pos)
    expected = perspective_texel_area(gb.position.astype(np.float64), gb.geometric_normal.astype(np.float64),
                                      light_pos, axis, fov, r)
    np.testing.assert_allclose(footprint[receiver], expected[receiver], rtol=1e-5)


def test_point_light_cube_faces_match_the_closed_form():
    r, light_pos = 64, np.array([0.5, 1.5, -0.3])
    light = {"type": "point", "position": light_pos.tolist(), "near": 0.1, "far": 30, "resolution": r}
    gb, sm = buffers(floor_scene(light, camera_height=6.0, size=12.0))
    footprint, receiver = aliasing.texel_footprint(gb, sm)
    faces = aliasing.pixel_faces(gb, sm)
    assert set(np.unique(faces[receiver])) >= {0, 1, 3, 4, 5}  # the floor is seen through five faces
    axes = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float)
    pos, n = gb.position.astype(np.float64), gb.geometric_normal.astype(np.float64)
    for f in np.unique(faces[receiver]):
        sel = receiver & (faces == f)
        expected = perspective_texel_area(pos[sel], n[sel], light_pos, axes[f], 90.0, r)
        np.testing.assert_allclose(footprint[sel], expected, rtol=1e-5)


def test_pixel_footprint_matches_screen_space_derivatives_of_the_gbuffer():
    """Independent of the matrices: the parallelogram of neighbouring G-buffer positions."""
    scene = scene_from_dict({"camera": {"eye": [3, 2.5, 4], "target": [0, 0, 0], "fov_y_deg": 45, "width": 96,
                                        "height": 72},
                             "light": ortho_down(), "meshes": [{"primitive": "plane", "size": 20}]})
    gb = render_gbuffer(scene)
    pos = gb.position.astype(np.float64)
    # Central differences: the derivative at the pixel centre up to second order.
    dx, dy = (pos[1:-1, 2:] - pos[1:-1, :-2]) / 2, (pos[2:, 1:-1] - pos[:-2, 1:-1]) / 2
    fd = np.linalg.norm(np.cross(dx, dy), axis=-1)
    m = gb.mask
    sel = m[1:-1, 1:-1] & m[1:-1, 2:] & m[1:-1, :-2] & m[2:, 1:-1] & m[:-2, 1:-1]
    analytic = aliasing.pixel_footprint(gb.position, gb.geometric_normal, gb.view_from_world, gb.clip_from_view,
                                        96, 72)[1:-1, 1:-1]
    assert sel.sum() > 1000
    np.testing.assert_allclose(fd[sel], analytic[sel], rtol=0.01)


def two_cascades(h0=2.0, h1=6.0, resolution=64):
    view = look_at([0, 10, 0], [0, 0, 0], [0, 0, -1])
    proj = np.stack([ortho(-h, h, -h, h, 1, 30) for h in (h0, h1)])
    depth = np.ones((2, resolution, resolution), np.float32)
    return ShadowMap(depth=depth, second_depth=depth.copy(), linear_depth=np.full_like(depth, np.inf),
                     triangle_id=np.full(depth.shape, -1, np.int32), light_view=np.stack([view, view]),
                     light_proj=proj, light_type="directional", near=1.0, far=30.0,
                     position=np.array([0.0, 10.0, 0.0]), size=0.0, angular_size_deg=0.0)


def test_cascades_read_their_own_matrices_and_summarise_per_cascade():
    gb, _ = buffers(floor_scene(ortho_down(), camera_height=3.0))
    sm = two_cascades()
    ci = np.zeros(gb.mask.shape, np.int8)
    ci[:, W // 2:] = 1
    ci[:2] = -1
    ratio = aliasing.aliasing_map(gb, sm, ci)
    assert np.isnan(ratio[:2]).all()
    base = pixel_area_straight_down(3.0)
    np.testing.assert_allclose(ratio[2:, : W // 2], (4.0 / 64) ** 2 / base, rtol=1e-9)
    np.testing.assert_allclose(ratio[2:, W // 2:], (12.0 / 64) ** 2 / base, rtol=1e-9)
    summary = aliasing.aliasing_summary(ratio, ci)
    assert [c["cascade"] for c in summary["per_cascade"]] == [0, 1]
    assert summary["per_cascade"][1]["median"] / summary["per_cascade"][0]["median"] == pytest.approx(9.0)
    assert summary["pixels"] == sum(c["pixels"] for c in summary["per_cascade"]) == (H - 2) * W
    und = summary["per_cascade"][1]["undersampled"]
    assert und == (1.0 if (12.0 / 64) ** 2 > base else 0.0)


@pytest.mark.parametrize("bad, words", [
    (None, "2 cascades"),
    (np.zeros((3, 3), np.int8), "shape"),
    (np.full((H, W), 2, np.int8), "-1 (none) or a face"),
    (np.zeros((H, W)), "integer"),
])
def test_bad_cascade_index_is_one_clear_error(bad, words):
    gb, _ = buffers(floor_scene(ortho_down(), camera_height=3.0))
    with pytest.raises(ParameterError, match=words.replace("(", r"\(").replace(")", r"\)")):
        aliasing.aliasing_map(gb, two_cascades(), bad)


def test_summary_statistics_against_numpy_and_undersampled_fraction():
    ratio = np.array([[0.5, 2.0, np.nan], [4.0, 1.0, 8.0]])
    s = aliasing.aliasing_summary(ratio)
    assert s["pixels"] == 5 and s["median"] == 2.0 and s["undersampled"] == pytest.approx(3 / 5)
    assert s["p95"] == pytest.approx(np.percentile([0.5, 2, 4, 1, 8], 95))
    assert s["per_cascade"] == [{"cascade": 0, **{k: s[k] for k in ("pixels", "median", "p95", "undersampled")}}]


def test_edge_error_of_one_map_is_compares_edge_error():
    scene = scene_from_dict({
        "camera": {"eye": [3, 5, 4], "target": [0, 0, 0], "width": 80, "height": 60},
        "light": spot([1, 5, 1], resolution=64),
        "meshes": [{"primitive": "plane", "size": 10}, {"primitive": "box", "extents": [1, 1, 1],
                                                         "transform": {"translate": [0, 0.5, 0]}}]})
    gb, sm = buffers(scene)
    rng = np.random.default_rng(1)
    ref = (gb.position[..., 0] > 0.3).astype(np.float64)
    vis = np.clip(ref + rng.normal(0, 0.3, ref.shape), 0, 1)
    whole = metrics.compare(vis, ref, gb, sm)
    by = aliasing.edge_error_by_cascade(vis, ref, gb, sm)
    assert len(by) == 1 and by[0]["cascade"] == 0
    assert by[0]["edge_pixels"] == whole["edge_pixels"] > 0
    assert by[0]["edge_mae"] == pytest.approx(whole["edge_mae"], rel=1e-12)
    assert by[0]["edge_misclassified"] == pytest.approx(whole["edge_misclassified"], rel=1e-12)
    halves = np.where(np.arange(80)[None, :] < 40, 0, 1).repeat(60, axis=0).astype(np.int8)
    split = aliasing.edge_error_by_cascade(vis, ref, gb, sm, halves)
    assert sum(e["edge_pixels"] for e in split) == whole["edge_pixels"]
    assert sum(e["edge_mae"] * e["edge_pixels"] for e in split) == pytest.approx(whole["edge_mae"] *
                                                                                whole["edge_pixels"])


def test_picture_colours_and_legend():
    ratio = np.array([[1.0, 16.0, 1 / 16.0, np.nan]] * 3)
    img = aliasing.aliasing_picture(ratio)
    assert img.dtype == np.uint8 and img.shape == (3 + aliasing.LEGEND_HEIGHT, aliasing.LEGEND_MIN_WIDTH, 3)
    as8 = lambda c: np.round(np.array(c) * 255).astype(int)  # noqa: E731
    assert np.abs(img[0, 0].astype(int) - as8(aliasing.NEUTRAL)).max() <= 1
    assert np.abs(img[0, 1].astype(int) - as8(aliasing.WARM)).max() <= 1
    assert np.abs(img[0, 2].astype(int) - as8(aliasing.COLD)).max() <= 1
    assert np.abs(img[0, 3].astype(int) - as8(aliasing.NO_RECEIVER_RGB)).max() <= 1
    legend = img[3:]
    assert (legend.sum(axis=-1) < 200).sum() > 50  # the labels are drawn in black


def test_render_pictures_writes_the_aliasing_picture_of_its_buffers(tmp_path):
    import json

    import imageio.v3 as iio

    from shadowlab import cli

    doc = {"camera": {"eye": [3, 4, 5], "target": [0, 0, 0], "width": 64, "height": 40},
           "light": spot([1, 5, 1], resolution=64),
           "meshes": [{"primitive": "plane", "size": 8}, {"primitive": "box", "extents": [1, 1, 1]}]}
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(doc))
    assert cli.main(["render", str(path), "--pictures", "--out", str(tmp_path / "out")]) == 0
    scene = scene_from_dict(doc)
    gb, sm = buffers(scene)
    expected = aliasing.aliasing_picture(aliasing.aliasing_map(gb, sm))
    assert np.array_equal(iio.imread(tmp_path / "out" / "aliasing.png"), expected)


# ---------------------------------------------------------------------------------------
# The kernels against the NumPy formulas they replaced (tests/naive_aliasing.py), bit for bit


def same_bits(a, b):
    """Equal float64 arrays, NaN where NaN, the same bits elsewhere (the sign of zero included)."""
    return a.shape == b.shape and a.dtype == b.dtype == np.float64 and np.array_equal(a.view(np.uint64),
                                                                                      b.view(np.uint64))


def demo_with(light=None, width=160, height=90, resolution=256):
    doc = demo_scene_dict(width=width, height=height, resolution=resolution)
    if light is not None:
        doc["light"] = light
    return scene_from_dict(doc)


DEMO_LIGHTS = {
    "spot": None,
    # The cube's six faces; the floor's edge and the background have no receiver.
    "point": {"type": "point", "position": [-1.0, 2.5, 1.5], "near": 0.2, "far": 30, "resolution": 128},
    # A map smaller than the floor: covered pixels outside it have no receiver.
    "directional": {"type": "directional", "position": [-4.0, 7.0, 3.0], "target": [0, 0, 0], "up": [0, 1, 0],
                    "half_extent": 3.0, "near": 1.0, "far": 30.0, "resolution": 256},
    "cascaded": {"type": "directional", "position": [-4.0, 7.0, 3.0], "target": [0, 0, 0], "up": [0, 1, 0],
                 "half_extent": 8.0, "near": 1.0, "far": 30.0, "resolution": 128,
                 # Two of the three cascades are seen; covered pixels beyond 12 are in none.
                 "cascades": {"count": 3, "split": "pssm", "lambda": 0.0, "max_distance": 12}},
}


@pytest.mark.parametrize("light", sorted(DEMO_LIGHTS))
def test_kernel_ratio_is_the_numpy_ratio_bit_for_bit(light):
    scene = demo_with(DEMO_LIGHTS[light])
    gb, sm = render_gbuffer(scene), render_light(scene)
    ci = select_cascades(gb, sm).index if light == "cascaded" else None
    ratio = aliasing.aliasing_map(gb, sm, ci)
    reference = naive_aliasing_map(gb, sm, ci)
    assert same_bits(ratio, reference)
    assert same_bits(ratio, whole_image_aliasing_map(gb, sm, ci))
    finite = np.isfinite(ratio)
    # Receivers, covered pixels without one, and background: every branch is exercised.
    assert finite.sum() > 0.1 * ratio.size and (gb.mask & ~finite).sum() > 50 and (~gb.mask).sum() > 50
    if light == "point":
        assert set(np.unique(aliasing.pixel_faces(gb, sm)[finite])) >= {1, 3, 4, 5}
    if light == "cascaded":
        assert len(np.unique(ci[finite])) >= 2 and (ci[gb.mask] < 0).sum() > 50
    assert np.array_equal(aliasing.aliasing_picture(ratio), naive_aliasing_picture(ratio))


def test_kernel_ratio_with_hand_made_cascades_and_no_cascade_pixels():
    gb, _ = buffers(floor_scene(ortho_down(), camera_height=3.0))
    sm = two_cascades()
    ci = np.zeros(gb.mask.shape, np.int8)
    ci[:, W // 3:] = 1
    ci[::3] = -1
    assert same_bits(aliasing.aliasing_map(gb, sm, ci), naive_aliasing_map(gb, sm, ci))
    assert same_bits(aliasing.aliasing_map(gb, sm, ci.astype(np.int64)), naive_aliasing_map(gb, sm, ci))


@pytest.mark.slow
def test_kernel_ratio_and_picture_of_the_demo_are_the_numpy_ones():
    scene = scene_from_dict(demo_scene_dict())
    gb, sm = render_gbuffer(scene), render_light(scene)
    ratio = aliasing.aliasing_map(gb, sm)
    assert same_bits(ratio, naive_aliasing_map(gb, sm))
    assert np.array_equal(aliasing.aliasing_picture(ratio), naive_aliasing_picture(ratio))


@pytest.mark.parametrize("shape", [(37, 500), (5, 3), (1, 1)])
def test_picture_kernel_is_the_numpy_picture_on_every_kind_of_value(shape):
    rng = np.random.default_rng(7)
    ratio = np.exp2(rng.uniform(-6.0, 6.0, shape))  # inside and outside the colour range
    specials = np.array([np.nan, np.inf, -np.inf, 0.0, -0.0, -1.0, 1.0, 16.0, 1 / 16.0, 5e-324, 1e308])
    flat = ratio.reshape(-1)
    picks = rng.random(flat.size) < 0.3
    flat[picks] = rng.choice(specials, size=int(picks.sum()))
    assert np.array_equal(aliasing.aliasing_picture(ratio), naive_aliasing_picture(ratio))


def test_kernel_ratio_of_a_float64_gbuffer_is_the_numpy_ratio():
    """A G-buffer made by hand in float64 (not float32 values): read as float64, as NumPy does."""
    import dataclasses

    scene = demo_with(DEMO_LIGHTS["spot"], width=48, height=32, resolution=64)
    gb, sm = render_gbuffer(scene), render_light(scene)
    rng = np.random.default_rng(3)
    gb = dataclasses.replace(gb, position=gb.position + rng.normal(0.0, 1e-3, gb.position.shape),
                             geometric_normal=gb.geometric_normal.astype(np.float64) * (1 + 1e-9))
    assert same_bits(aliasing.aliasing_map(gb, sm), naive_aliasing_map(gb, sm))
