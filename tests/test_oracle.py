"""shadowlab as an oracle: export, buffer loading, convention conversions, verdicts and the
recognised causes (shadowlab.measure.oracle, shadowlab.cli.oracle).

Conversions are checked against hand-made buffers whose right answer is known; the
causes against "their" buffers made by shadowlab itself with the mistake put in, so the
expected diagnosis is known exactly. The GL round trip is in test_oracle_roundtrip.py.
"""
from __future__ import annotations

import json
import struct
import sys

import numpy as np
import pytest

from shadowlab import render_gbuffer, render_shadow_map, visibility
from shadowlab.cli import main
from shadowlab.vocab.errors import ParameterError, ShadowlabError
from shadowlab.measure.oracle import (BufferFileError, Convention, DepthFrame, LoadedBuffer, export_scene,
                                      load_buffer, load_exported_triangles, parse_convention, regions, run_check,
                                      select_channel, shift_matrix, shifted_shadow_map, to_shadowlab)
from shadowlab.core.raster import rasterize
from shadowlab.core.scene import load_scene
from shadowlab.vocab.patterns import poisson_disk, vogel_disk
from shadowlab.vocab.transforms import cube_face_views, ortho, perspective

WIDTH, HEIGHT, RESOLUTION = 96, 64, 256
POINT_RESOLUTION = 64
GLTF_FLOAT = 5126  # glTF accessor componentType of float32

SCENE = {
    "camera": {"eye": [6.0, 4.5, 8.0], "target": [0.0, 0.6, 0.0], "fov_y_deg": 40, "width": WIDTH,
               "height": HEIGHT, "near": 0.1, "far": 60},
    "light": {"type": "spot", "position": [-4.0, 7.0, 3.0], "target": [0.0, 0.0, 0.0], "fov_y_deg": 70,
              "near": 1.0, "far": 30, "resolution": RESOLUTION, "size": 0.6},
    "meshes": [
        {"name": "floor", "primitive": "plane", "size": 14, "albedo": 0.75},
        {"name": "box", "primitive": "box", "extents": [1.2, 1.6, 1.2],
         "transform": {"translate": [-0.6, 0.8, -0.4], "rotate_deg": [0, 25, 0]}},
        {"name": "sphere", "primitive": "icosphere", "radius": 0.8, "subdivisions": 3,
         "transform": {"translate": [1.6, 1.0, 0.9]}},
        {"name": "pillar", "primitive": "box", "extents": [0.3, 2.4, 0.3],
         "transform": {"translate": [-2.2, 1.2, 1.6]}},
    ],
    "params": {"pcf": {"kernel": "poisson", "samples": 12, "radius": 2.0}},
}


def write_scene(path, doc):
    path.write_text(json.dumps(doc))
    return path


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """The spot-light scene, its file and its buffers, rendered once."""
    folder = tmp_path_factory.mktemp("oracle")
    path = write_scene(folder / "scene.json", SCENE)
    scene = load_scene(path)
    return {"path": path, "scene": scene, "sm": render_shadow_map(scene), "gb": render_gbuffer(scene),
            "folder": folder}


@pytest.fixture(scope="module")
def point_world(tmp_path_factory):
    doc = json.loads(json.dumps(SCENE))
    doc["light"] = {"type": "point", "position": [0.5, 3.5, 0.5], "near": 0.2, "far": 30,
                    "resolution": POINT_RESOLUTION, "size": 0.2}
    folder = tmp_path_factory.mktemp("oracle_point")
    path = write_scene(folder / "scene.json", doc)
    scene = load_scene(path)
    return {"path": path, "scene": scene, "sm": render_shadow_map(scene), "gb": render_gbuffer(scene)}


def check_mem(world, theirs, technique="pcf", kind="visibility", **kwargs):
    """run_check on an in-memory buffer of 'theirs' (no reference unless asked)."""
    loaded = LoadedBuffer(data=np.asarray(theirs, dtype=np.float64), path="<theirs>", encoding="npy")
    kwargs.setdefault("reference_samples", 0)
    return run_check(world["scene"], None, technique=technique, kind=kind, loaded=loaded,
                     buffers=(world["sm"], world["gb"]), **kwargs)


def ours_vis(world, technique="pcf", sm=None, **overrides):
    params = world["scene"].technique_params(technique, overrides)
    return visibility(world["gb"], sm if sm is not None else world["sm"], technique, **params)


def causes(result):
    return [c["cause"] for c in result.report["likely_causes"]]


# ---------------------------------------------------------------------------------------
# Export


@pytest.fixture(scope="module")
def exported(world):
    out = world["folder"] / "export"
    assert main(["export", str(world["path"]), "--out", str(out)]) == 0
    return out


def test_export_writes_the_three_files(exported):
    for name in ("scene.glb", "scene.obj", "cameras.json"):
        assert (exported / name).stat().st_size > 0


def test_glb_is_the_float32_soup_in_order(world, exported):
    tris = load_exported_triangles(exported / "scene.glb")
    expected = world["scene"].triangles()
    assert tris.shape == expected.shape
    # glTF stores float32: exactly the float32 rounding of shadowlab's float64 soup, same order.
    np.testing.assert_array_equal(tris.astype(np.float32), expected.astype(np.float32))
    raw = (exported / "scene.glb").read_bytes()
    chunk = struct.unpack("<I", raw[12:16])[0]
    gltf = json.loads(raw[20:20 + chunk])
    position = gltf["meshes"][0]["primitives"][0]["attributes"]["POSITION"]
    assert gltf["accessors"][position]["componentType"] == GLTF_FLOAT


def test_obj_keeps_full_float64_precision(world, exported):
    tris = load_exported_triangles(exported / "scene.obj")
    np.testing.assert_array_equal(tris, world["scene"].triangles())  # bit-exact, not just close


def test_cameras_json_matrices_and_parameters(world, exported):
    doc = json.loads((exported / "cameras.json").read_text())
    scene = world["scene"]
    np.testing.assert_array_equal(doc["camera"]["view_from_world"], scene.camera.view_from_world)
    np.testing.assert_array_equal(doc["camera"]["clip_from_view"], scene.camera.clip_from_view)
    np.testing.assert_array_equal(doc["light"]["view_from_world"], scene.light.view_from_world[0])
    np.testing.assert_array_equal(doc["light"]["clip_from_view"], scene.light.clip_from_view)
    assert doc["camera"]["viewport"] == [0, 0, WIDTH, HEIGHT]
    assert doc["light"]["viewport"] == [0, 0, RESOLUTION, RESOLUTION]
    assert (doc["camera"]["near"], doc["camera"]["far"]) == (0.1, 60)
    # Technique parameters: the scene file's, with their units.
    pcf = doc["techniques"]["pcf"]
    assert pcf["kernel"]["value"] == "poisson" and pcf["radius"] == {**pcf["radius"], "value": 2.0,
                                                                        "unit": "texels"}
    assert doc["techniques"]["bias"]["constant_bias"]["unit"] == "window depth"
    # The triangles of each mesh are contiguous, in order.
    counts = [m["triangles"] for m in doc["scene"]["meshes"]]
    assert sum(counts) == len(scene.triangles()) == doc["scene"]["triangles"]


def test_sample_patterns_are_the_taps_shadowlab_uses(exported):
    patterns = json.loads((exported / "cameras.json").read_text())["sample_patterns"]
    np.testing.assert_array_equal(patterns["pcf"]["poisson"]["offsets"], poisson_disk(12, 2.0))
    np.testing.assert_array_equal(patterns["pcf"]["vogel"]["offsets"], vogel_disk(12, 2.0))
    assert len(patterns["pcf"]["box"]["offsets"]) == 9  # default 3 x 3


def _pixel_hash_uint32(row, col, seed):
    """An independent port of the exported GLSL pixel_hash, in numpy uint32 arithmetic."""
    u = np.uint32
    with np.errstate(over="ignore"):
        state = (u(row) * u(73856093)) ^ (u(col) * u(19349663)) ^ (u(seed) * u(83492791))
        state = state * u(747796405) + u(2891336453)
        word = ((state >> ((state >> u(28)) + u(4))) ^ state) * u(277803737)
        word = (word >> u(22)) ^ word
    return float(word) / 4294967296.0


def test_rotation_hash_test_vectors_match_the_exported_pseudo_code(exported):
    vectors = json.loads((exported / "cameras.json").read_text())["sample_patterns"]["rotation_hash"]["test_vectors"]
    assert len(vectors) >= 5
    for v in vectors:
        assert _pixel_hash_uint32(v["row"], v["col"], v["seed"]) == v["value"]


def test_point_light_export_lists_the_six_cube_faces(point_world, tmp_path):
    export_scene(point_world["scene"], tmp_path)
    light = json.loads((tmp_path / "cameras.json").read_text())["light"]
    assert light["faces"] == 6 and light["face_names"] == ["+X", "-X", "+Y", "-Y", "+Z", "-Z"]
    np.testing.assert_array_equal(light["view_from_world"], cube_face_views(point_world["scene"].light.position))


def test_export_set_needs_a_known_technique(world, tmp_path):
    with pytest.raises(ParameterError):
        export_scene(world["scene"], tmp_path, technique="pcf", overrides={"nope": 1})
    with pytest.raises(ParameterError):
        export_scene(world["scene"], tmp_path, overrides={"size": 5})


# ---------------------------------------------------------------------------------------
# Conventions, each against a hand-made buffer with a known answer


def test_rows_bottom_flips_each_image_and_each_cube_face():
    a = np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])
    out = to_shadowlab(a, Convention(rows="bottom"), "visibility")
    np.testing.assert_array_equal(out, [[5, 6], [3, 4], [1, 2]])
    faces = np.stack([a, a + 10, a + 20, a + 30, a + 40, a + 50])
    out = to_shadowlab(faces, Convention(rows="bottom"), "shadow_map")
    np.testing.assert_array_equal(out[2], [[25, 26], [23, 24], [21, 22]])


def test_ndc_range_and_reversed_z():
    ndc = np.array([[-1.0, 0.0, 1.0]])
    np.testing.assert_array_equal(to_shadowlab(ndc, Convention(depth_range="ndc"), "depth"), [[0.0, 0.5, 1.0]])
    rev = np.array([[1.0, 0.25, 0.0]])  # near plane = 1, empty (far) = 0
    np.testing.assert_array_equal(to_shadowlab(rev, Convention(reversed_z=True), "depth"), [[0.0, 0.75, 1.0]])
    both = np.array([[1.0, -0.5]])  # reversed NDC: near = +1 -> window 0; -0.5 -> 1 - 0.25
    np.testing.assert_array_equal(to_shadowlab(both, Convention(depth_range="ndc", reversed_z=True), "depth"),
                                  [[0.0, 0.75]])


def test_linear_depth_to_window_depth_perspective():
    near, far = 1.0, 10.0
    frame = DepthFrame(perspective(60.0, 1.0, near, far), near, far)
    z = np.array([[near, 2.0, far, np.inf, 0.0]])
    out = to_shadowlab(z, Convention(encoding="linear"), "depth", frame)
    # d(z) = f (z - n) / (z (f - n)); inf and 0 are empty (1.0).
    np.testing.assert_allclose(out, [[0.0, 10.0 * 1.0 / (2.0 * 9.0), 1.0, 1.0, 1.0]], atol=1e-12)
    t = np.array([[0.0, 0.5, 1.0]])  # linear01: z = near + t (far - near); t = 1 is empty
    out = to_shadowlab(t, Convention(encoding="linear01"), "depth", frame)
    np.testing.assert_allclose(out, [[0.0, 10.0 * 4.5 / (5.5 * 9.0), 1.0]], atol=1e-12)


def test_linear_depth_to_window_depth_orthographic_is_linear():
    near, far = 2.0, 12.0
    frame = DepthFrame(ortho(-1, 1, -1, 1, near, far), near, far)
    out = to_shadowlab(np.array([[2.0, 7.0, 12.0]]), Convention(encoding="linear"), "shadow_map", frame)
    np.testing.assert_allclose(out, [[0.0, 0.5, 1.0]], atol=1e-12)


def test_inverted_visibility():
    out = to_shadowlab(np.array([[0.0, 0.25, 1.0]]), Convention(inverted=True), "visibility")
    np.testing.assert_array_equal(out, [[1.0, 0.75, 0.0]])


def test_channel_selection():
    rgba = np.zeros((2, 3, 4))
    rgba[..., 1] = 0.5
    rgba[..., 3] = 1.0
    np.testing.assert_array_equal(to_shadowlab(rgba, Convention(channel=1), "visibility"), np.full((2, 3), 0.5))
    with pytest.raises(BufferFileError, match="channel"):
        select_channel(rgba, None)  # R, G, B differ: ambiguous
    grey = np.repeat(np.array([[0.1, 0.9]])[..., None], 3, axis=-1)
    grey_alpha = np.concatenate([grey, np.ones((1, 2, 1))], axis=-1)
    np.testing.assert_array_equal(select_channel(grey_alpha, None), [[0.1, 0.9]])  # alpha ignored
    with pytest.raises(BufferFileError):
        select_channel(np.zeros((2, 2)), 0)  # no channels to choose from
    # Six cube faces are not six channels.
    assert select_channel(np.zeros((6, 4, 4)), None, "shadow_map").shape == (6, 4, 4)


def test_parse_convention_tokens():
    conv, given = parse_convention(["rows=bottom,range=ndc", "reversed-z", "channel=G"])
    assert conv == Convention(rows="bottom", depth_range="ndc", reversed_z=True, channel=1)
    assert given == {"rows", "depth_range", "reversed_z", "channel"}
    assert parse_convention(["gl", "inverted"])[0] == Convention(rows="bottom", inverted=True)
    assert parse_convention(["linear"])[0].encoding == "linear"
    assert parse_convention([])[0] == Convention()
    for bad in (["rows=middle"], ["colour=R"], ["upside-down"]):
        with pytest.raises(ParameterError):
            parse_convention(bad)


def test_conventions_that_do_not_apply_are_refused():
    with pytest.raises(ParameterError):
        to_shadowlab(np.zeros((2, 2)), Convention(depth_range="ndc"), "visibility")
    with pytest.raises(ParameterError):
        to_shadowlab(np.zeros((2, 2)), Convention(inverted=True), "depth")
    with pytest.raises(ParameterError):
        to_shadowlab(np.zeros((2, 2)), Convention(encoding="linear", reversed_z=True), "depth",
                     DepthFrame(np.eye(4), 1.0, 2.0))


# ---------------------------------------------------------------------------------------
# Loading buffers


def test_load_npy_and_npz(tmp_path):
    a = np.linspace(0, 1, 12, dtype=np.float32).reshape(3, 4)
    np.save(tmp_path / "a.npy", a)
    np.testing.assert_array_equal(load_buffer(tmp_path / "a.npy").data, a)
    np.savez(tmp_path / "one.npz", only=a)
    assert load_buffer(tmp_path / "one.npz").array == "only"
    np.savez(tmp_path / "many.npz", depth=a, normal=a * 2)
    assert load_buffer(tmp_path / "many.npz", kind="depth").array == "depth"  # named like the kind
    np.testing.assert_array_equal(load_buffer(tmp_path / "many.npz", array="normal").data, a * 2)
    with pytest.raises(BufferFileError, match="--array"):
        load_buffer(tmp_path / "many.npz", kind="visibility")
    with pytest.raises(BufferFileError, match="did you mean"):
        load_buffer(tmp_path / "many.npz", array="normals")


def test_load_png_8_and_16_bit(tmp_path):
    import imageio.v3 as iio

    a8 = np.array([[0, 51, 255]], dtype=np.uint8)
    iio.imwrite(tmp_path / "a8.png", a8)
    b = load_buffer(tmp_path / "a8.png")
    np.testing.assert_allclose(b.data, [[0.0, 0.2, 1.0]])
    assert b.quantum == pytest.approx(1 / 255)
    a16 = np.array([[0, 13107, 65535]], dtype=np.uint16)
    iio.imwrite(tmp_path / "a16.png", a16)
    b = load_buffer(tmp_path / "a16.png")
    np.testing.assert_allclose(b.data, [[0.0, 0.2, 1.0]])
    assert b.quantum == pytest.approx(1 / 65535)


def test_load_float_tiff(tmp_path):
    import tifffile
    a = np.random.default_rng(1).random((5, 7)).astype(np.float32)
    tifffile.imwrite(tmp_path / "a.tif", a)
    b = load_buffer(tmp_path / "a.tif")
    np.testing.assert_array_equal(b.data, a)
    assert b.quantum == 0.0


def test_load_openexr(tmp_path):
    import OpenEXR
    z = np.random.default_rng(2).random((4, 6)).astype(np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, {"Z": z}) as f:
        f.write(str(tmp_path / "z.exr"))
    np.testing.assert_array_equal(load_buffer(tmp_path / "z.exr").data, z)
    rgb = np.stack([z, z, z], axis=-1)
    with OpenEXR.File(header, {"RGB": rgb, "Z": z}) as f:
        f.write(str(tmp_path / "rgbz.exr"))
    np.testing.assert_array_equal(load_buffer(tmp_path / "rgbz.exr", array="Z").data, z)
    with pytest.raises(BufferFileError, match="--array"):
        load_buffer(tmp_path / "rgbz.exr")


def test_missing_openexr_names_the_extra(tmp_path, monkeypatch):
    (tmp_path / "a.exr").write_bytes(b"not really")
    monkeypatch.setitem(sys.modules, "OpenEXR", None)  # import fails as if not installed
    with pytest.raises(BufferFileError, match=r"pip install shadowlab\[exr\]"):
        load_buffer(tmp_path / "a.exr")


def test_bad_buffer_files(tmp_path):
    with pytest.raises(BufferFileError, match="not found"):
        load_buffer(tmp_path / "missing.npy")
    (tmp_path / "a.bmp").write_bytes(b"x")
    with pytest.raises(BufferFileError, match="unknown buffer type"):
        load_buffer(tmp_path / "a.bmp")
    (tmp_path / "bad.npy").write_bytes(b"garbage")
    with pytest.raises(BufferFileError, match="cannot read"):
        load_buffer(tmp_path / "bad.npy")
    np.save(tmp_path / "text.npy", np.array([["a"]]))
    with pytest.raises(BufferFileError, match="data type"):
        load_buffer(tmp_path / "text.npy")


# ---------------------------------------------------------------------------------------
# Verdicts and causes


def test_ours_against_ours_agrees_for_every_kind(world):
    assert check_mem(world, ours_vis(world)).agree
    assert check_mem(world, world["gb"].depth, kind="depth").agree
    assert check_mem(world, world["sm"].depth[0], kind="shadow_map").agree


def test_flipped_rows_are_named(world):
    r = check_mem(world, ours_vis(world)[::-1])
    assert not r.agree and r.exit_status == 1
    assert causes(r)[0] == "flipped_rows"
    assert r.report["likely_causes"][0]["fraction_if_fixed"] == 0.0
    assert "rows=bottom" in r.report["likely_causes"][0]["hint"]


def test_auto_finds_the_convention_and_says_by_how_much(world):
    r = check_mem(world, 1.0 - ours_vis(world)[::-1], auto=True)
    assert r.agree
    assert r.report["convention"]["used"] == ["rows=bottom", "inverted"]
    assert r.report["as_given"]["fraction"] > 0.5 and r.report["result"]["fraction"] == 0.0
    assert any(line.startswith("auto: best convention rows=bottom,inverted") for line in r.lines)
    # Fields the user fixed are not varied.
    r = check_mem(world, 1.0 - ours_vis(world)[::-1], auto=True, conventions=["rows=top"])
    assert r.report["convention"]["used"] == ["inverted"] and not r.agree


def test_auto_picks_the_channel_of_an_rgba_image(world):
    rgba = np.zeros((HEIGHT, WIDTH, 4))
    rgba[..., 1] = ours_vis(world)
    rgba[..., 3] = 1.0
    with pytest.raises(BufferFileError, match="channel"):
        check_mem(world, rgba)  # R, G, B differ: which one?
    r = check_mem(world, rgba, auto=True)
    assert r.agree and r.report["convention"]["used"] == ["channel=G"]
    assert r.report["as_given"]["unreadable"]


def test_inverted_visibility_is_named(world):
    assert causes(check_mem(world, 1.0 - ours_vis(world)))[0] == "inverted_visibility"


@pytest.mark.parametrize("transform, cause", [(lambda d: 2 * d - 1, "depth_range"),
                                              (lambda d: 1 - d, "reversed_z")])
def test_depth_conventions_are_named(world, transform, cause):
    r = check_mem(world, transform(world["gb"].depth.astype(np.float64)), kind="depth")
    assert not r.agree and causes(r)[0] == cause
    r = check_mem(world, transform(world["sm"].depth[0].astype(np.float64)), kind="shadow_map")
    assert not r.agree and causes(r)[0] == cause


def test_linear_depth_is_named_and_converted(world):
    r = check_mem(world, world["gb"].linear_depth, kind="depth")
    assert causes(r)[0] == "linear_depth"
    assert check_mem(world, world["gb"].linear_depth, kind="depth", conventions=["encoding=linear"]).agree


@pytest.mark.parametrize("technique", ["hard", "pcf"])
def test_half_texel_shifted_map_is_named(world, technique):
    shifted = shifted_shadow_map(world["scene"], world["sm"], 0.5, 0.5)
    r = check_mem(world, ours_vis(world, technique, sm=shifted), technique=technique)
    assert not r.agree
    assert causes(r)[0] == "half_texel"
    assert r.report["likely_causes"][0]["shift_texels"] == [0.5, 0.5]


def test_half_texel_shadow_map_and_half_pixel_depth_are_named(world):
    shifted = shifted_shadow_map(world["scene"], world["sm"], -0.5, 0.0)
    r = check_mem(world, shifted.depth[0], kind="shadow_map")
    assert causes(r) == ["half_texel"] and r.report["likely_causes"][0]["shift_texels"] == [-0.5, 0.0]
    cam = world["scene"].camera
    proj = shift_matrix(0.0, 0.5, WIDTH, HEIGHT) @ cam.clip_from_view
    depth = rasterize(world["scene"].triangles(), cam.view_from_world, proj, WIDTH, HEIGHT).depth
    r = check_mem(world, depth, kind="depth")
    assert causes(r) == ["half_texel"] and r.report["likely_causes"][0]["shift_texels"] == [0.0, 0.5]


def test_missing_bias_is_acne(world):
    # Theirs forgot the bias: shadowlab's 'hard' output, judged as 'bias'.
    r = check_mem(world, ours_vis(world, "hard"), technique="bias")
    assert not r.agree and causes(r)[0] == "bias_too_small"
    assert r.report["likely_causes"][0]["fraction_if_fixed"] == 0.0


def test_too_much_bias_is_light_leaks(world):
    r = check_mem(world, ours_vis(world, "bias", constant_bias=0.01, max_bias=0.05), technique="bias")
    assert not r.agree and causes(r)[0] == "bias_too_large"


def test_outside_light_frustum_is_located_and_named(world):
    outside = regions("visibility", gb=world["gb"], sm=world["sm"], ours=ours_vis(world))["outside_light_frustum"]
    assert outside.any() and not (outside & ~world["gb"].mask).any()
    theirs = np.where(outside, 0.0, ours_vis(world))  # a renderer that shadows outside its map
    r = check_mem(world, theirs)
    assert r.report["where"]["outside_light_frustum"]["share"] == 1.0
    assert "outside_light_frustum" in causes(r)


def test_regions_penumbra_holds_the_soft_pixels(world):
    vis = ours_vis(world)
    masks = regions("visibility", gb=world["gb"], sm=world["sm"], ours=vis)
    soft = (vis > 0) & (vis < 1)
    assert soft.any() and not (soft & ~masks["penumbra"]).any()
    assert not (masks["interior"] & (masks["edge_band"] | masks["penumbra"] | ~world["gb"].mask)).any()


def test_tolerance_and_max_fraction(world):
    vis = ours_vis(world).astype(np.float64)
    noisy = vis.copy()
    noisy[0, :10] = np.clip(noisy[0, :10] - 0.5, 0, 1)  # 10 pixels of 6144 differ
    assert not check_mem(world, noisy).agree
    assert check_mem(world, noisy, max_fraction=0.002).agree
    assert check_mem(world, vis + 0.01).agree and not check_mem(world, vis + 0.01, tolerance=0.005).agree
    with pytest.raises(ParameterError):
        check_mem(world, vis, max_fraction=2.0)


def test_wrong_shape_is_bad_input(world):
    with pytest.raises(BufferFileError, match="transposed"):
        check_mem(world, np.ones((WIDTH, HEIGHT)))
    with pytest.raises(BufferFileError, match="expected"):
        check_mem(world, np.ones((10, 10)), kind="shadow_map")


def test_point_light_shadow_map_faces_and_strip(point_world):
    faces = point_world["sm"].depth
    assert check_mem(point_world, faces, kind="shadow_map").agree
    strip = np.concatenate(list(faces), axis=1)  # (R, 6R): faces side by side
    assert check_mem(point_world, strip, kind="shadow_map").agree
    r = check_mem(point_world, faces[:, ::-1, :], kind="shadow_map")
    assert causes(r)[0] == "flipped_rows"


def test_reference_quality_is_reported(world):
    import embreex  # noqa: F401
    r = check_mem(world, ours_vis(world), reference_samples=4)
    ref = r.report["reference"]
    assert ref["samples"] == 4 and ref["theirs"]["mae"] == ref["ours"]["mae"] < 0.1
    r = check_mem(world, ours_vis(world, "hard"), technique="hard", reference_samples=4)
    assert r.report["reference"]["samples"] == 1  # hard techniques: the hard reference


# ---------------------------------------------------------------------------------------
# The command line


def test_cli_exit_status_and_files(world, tmp_path, capsys):
    np.save(tmp_path / "same.npy", ours_vis(world))
    np.save(tmp_path / "flip.npy", ours_vis(world)[::-1])
    out = tmp_path / "out"
    base = ["check", str(world["path"]), "-t", "pcf", "--reference-samples", "0", "--out", str(out)]
    assert main(base + ["--theirs", str(tmp_path / "same.npy")]) == 0
    assert "verdict: AGREE" in capsys.readouterr().out
    assert main(base + ["--theirs", str(tmp_path / "flip.npy")]) == 1
    text = capsys.readouterr().out
    assert "verdict: DIFFER" in text and "likely cause: flipped rows" in text
    report = json.loads((out / "check.json").read_text())
    assert report["verdict"] == "differ" and report["exit_status"] == 1
    import imageio.v3 as iio

    picture = iio.imread(out / "check.png")
    assert picture.ndim == 3 and picture.shape[1] > 3 * WIDTH  # three labelled panels
    assert main(base + ["--theirs", str(tmp_path / "flip.npy"), "--convention", "rows=bottom"]) == 0


def test_cli_bad_input_is_exit_2_with_one_line(world, tmp_path, capsys):
    base = ["check", str(world["path"]), "--out", str(tmp_path)]
    assert main(base + ["--theirs", str(tmp_path / "nope.npy")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("shadowlab: error:") and err.count("\n") == 1
    np.save(tmp_path / "v.npy", np.ones((HEIGHT, WIDTH)))
    assert main(base + ["--theirs", str(tmp_path / "v.npy"), "--convention", "rows=sideways"]) == 2
    assert main(base + ["--theirs", str(tmp_path / "v.npy"), "-t", "pfc"]) == 2
    assert "did you mean 'pcf'" in capsys.readouterr().err


def test_errors_are_shadowlab_errors():
    assert issubclass(BufferFileError, ShadowlabError)
