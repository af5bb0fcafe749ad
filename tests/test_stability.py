"""shadowlab.measure.stability, camerapath and ``shadowlab stability``: reprojection against
closed forms, flicker 0 where the map cannot move, > 0 where it follows the camera, and every
bad input one line with nothing written."""
from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

import embreex  # noqa: F401  (a peer CI installs: fail, never skip)

from shadowlab import cli
from shadowlab.core.buffers import render_gbuffer
from shadowlab.core.files import read_manifest, manifest_name
from shadowlab.core.scene import scene_from_dict
from shadowlab.measure import camerapath, stability
from shadowlab.vocab.errors import ParameterError, SceneError, ShadowlabError

W, H = 48, 36
FOV = 50.0


def scene_doc(light=None, eye=(3.0, 4.0, 5.0), target=(0.0, 0.3, 0.0), up=(0, 1, 0), width=W, height=H):
    return {"camera": {"eye": list(eye), "target": list(target), "up": list(up), "fov_y_deg": FOV, "width": width,
                       "height": height, "near": 0.1, "far": 40},
            "light": light or {"type": "spot", "position": [-2, 6, 1.5], "target": [0, 0, 0], "fov_y_deg": 70,
                               "near": 1, "far": 20, "resolution": 128, "size": 0.4},
            "meshes": [{"name": "floor", "primitive": "plane", "size": 8},
                       {"name": "box", "primitive": "box", "extents": [1, 1, 1],
                        "transform": {"translate": [0, 0.5, 0], "rotate_deg": [0, 20, 0]}}]}


def down_scene(eye_height=5.0, width=W, height=H):
    """A floor seen straight down (image rows along +Z, columns along +X)."""
    return scene_from_dict({**scene_doc(eye=(0, eye_height, 0), target=(0, 0, 0), up=(0, 0, -1), width=width,
                                        height=height),
                            "meshes": [{"name": "floor", "primitive": "plane", "size": 40}]})


# ---------------------------------------------------------------------------------------
# Reprojection


def test_reprojection_matches_glu_perspective_by_hand():
    scene = scene_from_dict(scene_doc(eye=(0, 0, 0), target=(0, 0, -1)))
    cam = scene.camera
    pts = np.array([[0.3, -0.2, -2.0], [-1.0, 0.5, -4.0], [0.0, 0.0, -1.0], [0.0, 0.0, 1.0]])
    col, row, front = stability.reproject(pts, cam.view_from_world, cam.clip_from_view, W, H)
    f = 1 / math.tan(math.radians(FOV) / 2)
    aspect = W / H
    expected_col = (f / aspect * pts[:, 0] / -pts[:, 2] + 1) * W / 2
    expected_row = (1 - f * pts[:, 1] / -pts[:, 2]) * H / 2
    np.testing.assert_allclose(col[:3], expected_col[:3], rtol=0, atol=1e-12)
    np.testing.assert_allclose(row[:3], expected_row[:3], rtol=0, atol=1e-12)
    assert front.tolist() == [True, True, True, False]


def test_gbuffer_positions_reproject_onto_their_own_pixel_centres():
    scene = scene_from_dict(scene_doc())
    gb = render_gbuffer(scene)
    col, row, _ = stability.reproject(gb.position, gb.view_from_world, gb.clip_from_view, W, H)
    rows, cols = np.nonzero(gb.mask)
    np.testing.assert_allclose(col[gb.mask], cols + 0.5, atol=2e-3)
    np.testing.assert_allclose(row[gb.mask], rows + 0.5, atol=2e-3)
    assert stability.seen_in_both(gb, gb, scene.scale).sum() == gb.mask.sum()


def test_sideways_dolly_by_whole_pixels_shifts_the_floor_exactly():
    height, k = 5.0, 3
    scene = down_scene(height)
    pixel = 2 * height * math.tan(math.radians(FOV) / 2) / H          # world width of a pixel on the floor
    moved = camerapath.dolly_path(scene.camera, [k * pixel, 0, 0], 2)[1]
    gb_a, gb_b = render_gbuffer(scene), render_gbuffer(replace(scene, camera=moved))
    col, row, _ = stability.reproject(gb_a.position, gb_b.view_from_world, gb_b.clip_from_view, W, H)
    cols = np.arange(W)[None, :].repeat(H, 0)
    np.testing.assert_allclose(col, cols + 0.5 - k, atol=1e-3)
    seen = stability.seen_in_both(gb_a, gb_b, scene.scale)
    assert seen[:, k:].all() and not seen[:, :k].any()
    # Frame a's points as frame b sees them: same depth (a sideways move), same matrices as b.
    gb_ab = stability.as_seen_by(gb_a, gb_b)
    np.testing.assert_allclose(gb_ab.linear_depth, height, rtol=1e-6)
    assert np.array_equal(gb_ab.view_from_world, gb_b.view_from_world)


def test_moving_along_the_view_axis_changes_linear_depth_by_the_step():
    scene = down_scene(5.0)
    closer = camerapath.dolly_path(scene.camera, [0, -1.5, 0], 2)[1]
    gb_a, gb_b = render_gbuffer(scene), render_gbuffer(replace(scene, camera=closer))
    np.testing.assert_allclose(stability.as_seen_by(gb_a, gb_b).linear_depth, 3.5, rtol=1e-6)


def test_pixel_steps_of_a_floor_seen_straight_down():
    scene = down_scene(4.0)
    gb = render_gbuffer(scene)
    sc, sr = stability.pixel_steps(gb.position, gb.geometric_normal, gb.view_from_world, gb.clip_from_view, W, H)
    pixel = 2 * 4.0 * math.tan(math.radians(FOV) / 2) / H
    np.testing.assert_allclose(sc, pixel, rtol=1e-6)
    np.testing.assert_allclose(sr, pixel, rtol=1e-6)


# ---------------------------------------------------------------------------------------
# Flicker


@pytest.mark.parametrize("technique", ["hard", "pcf"])
def test_static_path_gives_zero_flicker(technique):
    scene = scene_from_dict(scene_doc())
    res = stability.measure_stability(scene, technique, [scene.camera] * 3, samples=4, progress=False)
    assert res["flicker"] == [0.0, 0.0] and res["mean_flicker"] == 0.0
    assert res["pairs"][0]["seen_pixels"] == int(render_gbuffer(scene).mask.sum())


@pytest.mark.parametrize("technique", ["hard", "pcf", "vsm"])
def test_dolly_under_a_fixed_spot_map_gives_zero_flicker(technique):
    scene = scene_from_dict(scene_doc())
    cams = camerapath.dolly_path(scene.camera, [0.07, 0.0, -0.03], 4)
    res = stability.measure_stability(scene, technique, cams, samples=4, progress=False)
    assert all(p["seen_pixels"] > 0.5 * W * H for p in res["pairs"])
    assert res["flicker"] == [0.0, 0.0, 0.0]


def follow_the_camera(texel=None):
    """A test-only camera-dependent light: a directional map recentred on the camera's target
    each frame, i.e. moved by a non-whole number of texels, like an unstabilised cascade;
    with ``texel`` the move is rounded to whole texels of the light's grid (stabilised)."""
    def frame_scene(scene, camera):
        shift = np.asarray(camera.target) - np.array([0.0, 0.3, 0.0])
        if texel is not None:
            right, up, forward = scene.light.basis()
            shift = (np.round(shift @ right / texel) * right + np.round(shift @ up / texel) * up) * texel + \
                (shift @ forward) * forward
        light = replace(scene.light, position=scene.light.position + shift, target=scene.light.target + shift)
        return replace(scene, camera=camera, light=light)
    return frame_scene


def test_a_light_that_follows_the_camera_flickers():
    light = {"type": "directional", "position": [-4, 8, 3], "target": [0, 0, 0], "half_extent": 4, "near": 1,
             "far": 25, "resolution": 64}
    scene = scene_from_dict(scene_doc(light=light, width=96, height=72))
    texel = 2 * 4 / 64
    cams = camerapath.dolly_path(scene.camera, [0.37 * texel, 0, 0], 3)
    still = stability.measure_stability(scene, "hard", cams, progress=False)
    moving = stability.measure_stability(scene, "hard", cams, progress=False, frame_scene=follow_the_camera())
    assert still["flicker"] == [0.0, 0.0]
    assert all(f > 0.001 for f in moving["flicker"]), moving["flicker"]
    # The reference never changes at a fixed world point (the light's direction is the same).
    assert all(p["reference_changed_pixels"] == 0 for p in moving["pairs"])


def test_a_light_that_follows_the_camera_by_whole_texels_does_not_flicker():
    """Stabilisation: moving the map's origin by whole texels keeps every texel on the same
    world footprint, so the same point gets the same depth comparison."""
    # The map covers the whole floor in every frame (its border never crosses a receiver).
    light = {"type": "directional", "position": [-4, 8, 3], "target": [0, 0, 0], "half_extent": 8, "near": 1,
             "far": 25, "resolution": 128}
    scene = scene_from_dict(scene_doc(light=light, width=96, height=72))
    texel = 2 * 8 / 128
    cams = camerapath.dolly_path(scene.camera, [1.37 * texel, 0, 0.6 * texel], 4)
    unsnapped = stability.measure_stability(scene, "bias", cams, progress=False, frame_scene=follow_the_camera())
    snapped = stability.measure_stability(scene, "bias", cams, progress=False,
                                          frame_scene=follow_the_camera(texel))
    assert unsnapped["mean_flicker"] > 0.001
    assert snapped["flicker"] == [0.0, 0.0, 0.0]


def test_flicker_pixels_rule():
    seen = np.array([True, True, True, True, False])
    vis_a = np.array([1.0, 1.0, 1.0, 0.5, 1.0])
    vis_b = np.array([0.0, 0.8, 0.0, 0.0, 0.0])
    ref_a = np.array([1.0, 1.0, 1.0, 1.0, 1.0])
    ref_b = np.array([1.0, 1.0, 0.0, 0.9, 1.0])
    assert stability.flicker_pixels(vis_a, vis_b, ref_a, ref_b, seen).tolist() == [True, False, False, True, False]


# ---------------------------------------------------------------------------------------
# Camera paths


def test_path_file_poses_with_default_up(tmp_path):
    scene = scene_from_dict(scene_doc())
    path = tmp_path / "path.json"
    path.write_text(json.dumps({"frames": [{"eye": [3, 4, 5], "target": [0, 0, 0]},
                                           {"eye": [3, 4, 6], "target": [0, 0, 0], "up": [0, 1, 0.1]}]}))
    cams = camerapath.read_path(path, scene.camera)
    assert [c.eye.tolist() for c in cams] == [[3, 4, 5], [3, 4, 6]]
    assert cams[0].up.tolist() == scene.camera.up.tolist() and cams[1].up.tolist() == [0, 1, 0.1]
    assert cams[1].width == W and cams[1].fov_y_deg == FOV


@pytest.mark.parametrize("doc, words", [
    ({"frames": [{"eye": [1, 2, 3], "target": [0, 0, 0]}]}, ["frames", "at least 2 frames", "got 1"]),
    ({"frames": []}, ["at least 2 frames", "got 0"]),
    ({"poses": []}, ["unknown key 'poses'"]),
    ({"frames": [{"eye": [1, 2, 3], "target": [0, 0, 0]}, {"eye": [0, 0, 0], "target": [0, 0, 0]}]},
     ["frames[1]", "zero length"]),
    ({"frames": [{"eye": [1, 2, 3], "target": [0, 0, 0]}, {"eye": [1, 2], "target": [0, 0, 0]}]},
     ["frames[1].eye", "list of 3 numbers"]),
    ({"frames": [{"eye": [1, 2, 3], "target": [0, 0, 0], "fov": 3}, {"eye": [1, 2, 4], "target": [0, 0, 0]}]},
     ["frames[0].fov", "unknown key"]),
])
def test_bad_path_files_name_the_frame(tmp_path, doc, words):
    path = tmp_path / "path.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(ShadowlabError) as info:
        camerapath.read_path(path, scene_from_dict(scene_doc()).camera)
    for w in words:
        assert w in str(info.value), str(info.value)


def test_dolly_path_and_its_checks():
    cam = scene_from_dict(scene_doc()).camera
    cams = camerapath.dolly_path(cam, [0.5, 0, -1], 3)
    assert [c.eye.tolist() for c in cams] == [[3, 4, 5], [3.5, 4, 4], [4, 4, 3]]
    assert cams[2].target.tolist() == [1.0, 0.3, -2.0]
    assert camerapath.parse_dolly(" 1, -2,0.5").tolist() == [1, -2, 0.5]
    for bad in ("1,2", "a,b,c", "1,2,nan", "1,2,3,4", ""):
        with pytest.raises(ParameterError, match="--dolly expects DX,DY,DZ"):
            camerapath.parse_dolly(bad)
    with pytest.raises(ParameterError, match="--frames must be an integer >= 2"):
        camerapath.dolly_path(cam, [1, 0, 0], 1)


# ---------------------------------------------------------------------------------------
# The command


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("scene") / "scene.json"
    path.write_text(json.dumps(scene_doc()))
    return path


def test_command_writes_json_and_strip(scene_file, tmp_path):
    import imageio.v3 as iio

    out = tmp_path / "out"
    assert cli.main(["stability", str(scene_file), "-t", "pcf", "--dolly", "0.05,0,0", "--frames", "3",
                     "--samples", "4", "--out", str(out), "--no-progress"]) == 0
    doc = json.loads((out / "stability.json").read_text())
    assert doc["flicker"] == [0.0, 0.0] and doc["mean_flicker"] == 0.0 and len(doc["frames"]) == 3
    assert [p["frames"] for p in doc["pairs"]] == [[0, 1], [1, 2]]
    assert doc["technique"] == "pcf" and doc["reference"]["which"] == "soft" and doc["threshold"] == 0.25
    strip = iio.imread(out / "stability.png")
    assert strip.shape == (H, 2 * W + 4, 3)
    manifest = read_manifest(out / manifest_name("stability"))
    assert [f["name"] for f in manifest["files"]] == ["stability.json", "stability.png"]


def test_command_reads_a_path_file(scene_file, tmp_path):
    path = tmp_path / "path.json"
    path.write_text(json.dumps({"frames": [{"eye": [3, 4, 5], "target": [0, 0.3, 0]}] * 2}))
    out = tmp_path / "out"
    assert cli.main(["stability", str(scene_file), "--path", str(path), "--out", str(out), "--no-progress"]) == 0
    assert json.loads((out / "stability.json").read_text())["flicker"] == [0.0]


BAD_CLI = [
    ("one frame", ["--path", "{one}"], ["at least 2 frames", "got 1"]),
    ("bad JSON", ["--path", "{bad}"], ["invalid JSON", "line 1"]),
    ("missing path file", ["--path", "{absent}"], ["camera path file not found"]),
    ("bad dolly", ["--dolly", "1,x,3"], ["--dolly expects DX,DY,DZ"]),
    ("dolly of two numbers", ["--dolly", "1,2"], ["--dolly expects DX,DY,DZ"]),
    ("one frame of dolly", ["--dolly", "1,0,0", "--frames", "1"], ["--frames must be >= 2", "got 1"]),
    ("no frames of dolly", ["--dolly", "1,0,0", "--frames", "0"], ["--frames must be >= 2"]),
    ("unknown technique", ["--dolly", "1,0,0", "-t", "pfc"], ["unknown technique 'pfc'"]),
    ("neither path nor dolly", [], ["exactly one of --path FILE", "--dolly"]),
    ("both path and dolly", ["--path", "{one}", "--dolly", "1,0,0"], ["exactly one of --path FILE"]),
    ("frames with a path", ["--path", "{one}", "--frames", "3"], ["--frames goes with --dolly"]),
    ("dolly out of range", ["--dolly=-1e300,0,0", "--frames", "3"], ["frame 1", "eye", "must be within"]),
    ("path out of view", ["--dolly=0,100,0", "--frames", "2"], ["frame 1", "sees no surface"]),
]


@pytest.mark.parametrize("case", BAD_CLI, ids=[c[0] for c in BAD_CLI])
def test_bad_input_is_one_line_exit_2_and_nothing_written(case, scene_file, tmp_path, capsys):
    _, extra, words = case
    files = {"one": tmp_path / "one.json", "bad": tmp_path / "bad.json", "absent": tmp_path / "absent.json"}
    files["one"].write_text(json.dumps({"frames": [{"eye": [3, 4, 5], "target": [0, 0, 0]}]}))
    files["bad"].write_text('{"frames": [')
    extra = [a.format(**{k: str(v) for k, v in files.items()}) for a in extra]
    out = tmp_path / "out"
    assert cli.main(["stability", str(scene_file), *extra, "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("shadowlab: error:"), err
    for w in words:
        assert w in err, err
    assert not out.exists()


def test_python_api_refuses_a_one_frame_path():
    scene = scene_from_dict(scene_doc())
    with pytest.raises(ParameterError, match="at least 2 frames"):
        stability.measure_stability(scene, "hard", [scene.camera], progress=False)
    with pytest.raises(ParameterError, match="unknown technique"):
        stability.measure_stability(scene, "nope", [scene.camera] * 2, progress=False)
    empty = scene_from_dict({**scene_doc(), "meshes": []})
    with pytest.raises(SceneError):
        stability.measure_stability(empty, "hard", [empty.camera] * 2, progress=False)
