"""The oracle round trip with a real GL renderer (Mesa llvmpipe).

Export a scene; render it with the llvmpipe peer from nothing but the exported
``scene.glb`` and ``cameras.json``; feed its buffers to ``shadowlab check`` (the CLI entry
point, as a renderer's CI would call it) and get "agree"; then make the mistakes a GL
author makes (rows in readback order, NDC depth, a half-texel viewport offset of the
shadow map, no depth bias) and assert that ``check`` says "differ" and names the cause.
"""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

import shadowlab.peers.llvmpipe  # noqa: F401  (a peer CI installs: fail, never skip)
import shadowlab.peers.llvmpipe_shadows as shadows

from shadowlab.cli import main  # noqa: E402
from shadowlab.measure.oracle import load_exported_triangles, shift_matrix  # noqa: E402
from shadowlab.peers.llvmpipe import GLPeer  # noqa: E402

from test_oracle import SCENE, write_scene  # noqa: E402

pytestmark = pytest.mark.gl  # drives Mesa llvmpipe (deselect with -m "not gl")

HALF_TEXEL = 0.5


@pytest.fixture(scope="module")
def peer():
    p = GLPeer()  # CI installs Mesa's EGL: a missing context is a failure, not a skip
    gl = shadows.GLShadowRenderer(p)
    yield p, gl
    gl.release()
    p.release()


@pytest.fixture(scope="module")
def export(tmp_path_factory):
    """The exported files and what a port reads from them (and nothing else)."""
    folder = tmp_path_factory.mktemp("roundtrip")
    scene_path = write_scene(folder / "scene.json", SCENE)
    out = folder / "export"
    assert main(["export", str(scene_path), "--out", str(out)]) == 0
    doc = json.loads((out / "cameras.json").read_text())
    cam, light = doc["camera"], doc["light"]
    return {
        "folder": folder, "scene_path": scene_path, "doc": doc,
        "triangles": load_exported_triangles(out / "scene.glb"),
        "cam_view": np.array(cam["view_from_world"]), "cam_proj": np.array(cam["clip_from_view"]),
        "cam_clip": np.array(cam["clip_from_world"]), "width": cam["viewport"][2], "height": cam["viewport"][3],
        "light_view": np.array(light["view_from_world"]), "light_proj": np.array(light["clip_from_view"]),
        "resolution": light["resolution"],
    }


def exported_params(export, technique, overrides=None):
    params = {k: v["value"] for k, v in export["doc"]["techniques"][technique].items()}
    params.update(overrides or {})
    return params


def check(export, name, array, *args, save=np.save):
    """Save their buffer, run ``shadowlab check`` on it; returns (exit status, check.json)."""
    path = export["folder"] / name
    save(path, array)
    out = export["folder"] / (path.stem + "_check")
    status = main(["check", str(export["scene_path"]), "--theirs", str(path), "--out", str(out),
                   "--reference-samples", "0", *args])
    return status, json.loads((out / "check.json").read_text())


def first_cause(report):
    return report["likely_causes"][0]["cause"] if report["likely_causes"] else None


def save_png8(path, array):
    import imageio.v3 as iio

    iio.imwrite(path, np.round(np.clip(array, 0, 1) * 255).astype(np.uint8))


def save_tiff(path, array):
    import tifffile
    tifffile.imwrite(path, np.asarray(array, dtype=np.float32))


def test_exported_glb_is_what_shadowlab_rasterizes(export):
    from shadowlab.core.scene import load_scene

    expected = load_scene(export["scene_path"]).triangles()
    np.testing.assert_array_equal(export["triangles"].astype(np.float32), expected.astype(np.float32))


# ---------------------------------------------------------------------------------------
# Depth buffers (GLPeer.render_depth)


def test_camera_depth_round_trip(peer, export):
    p, _ = peer
    depth = p.render_depth(export["triangles"], export["cam_clip"], export["width"], export["height"])
    status, report = check(export, "depth.npy", depth, "--kind", "depth")
    assert status == 0 and report["verdict"] == "agree"
    assert report["result"]["max_abs"] < 1e-6  # float32 rounding only

    status, report = check(export, "depth_ndc.npy", 2.0 * depth - 1.0, "--kind", "depth")
    assert status == 1 and first_cause(report) == "depth_range"

    status, report = check(export, "depth_glrows.npy", depth[::-1], "--kind", "depth")
    assert status == 1 and first_cause(report) == "flipped_rows"
    status, report = check(export, "depth_glrows.npy", depth[::-1], "--kind", "depth", "--auto")
    assert status == 0 and report["convention"]["used"] == ["rows=bottom"]


def test_shadow_map_round_trip_and_half_texel_offset(peer, export):
    p, _ = peer
    res = export["resolution"]
    light_clip = export["light_proj"] @ export["light_view"]
    depth = p.render_depth(export["triangles"], light_clip, res, res)
    status, report = check(export, "map.tif", depth, "--kind", "shadow_map", save=save_tiff)
    assert status == 0 and report["result"]["max_abs"] < 1e-6

    # A D3D9-style half-texel viewport offset in their light pass.
    offset = shift_matrix(HALF_TEXEL, HALF_TEXEL, res, res) @ light_clip
    status, report = check(export, "map_offset.tif", p.render_depth(export["triangles"], offset, res, res),
                           "--kind", "shadow_map", save=save_tiff)
    assert status == 1 and first_cause(report) == "half_texel"
    assert report["likely_causes"][0]["shift_texels"] == [HALF_TEXEL, HALF_TEXEL]

    status, report = check(export, "map_ndc.npy", 2.0 * depth - 1.0, "--kind", "shadow_map")
    assert status == 1 and first_cause(report) == "depth_range"


# ---------------------------------------------------------------------------------------
# Visibility (GLShadowRenderer)


def gl_visibility(peer, export, technique, params, light_proj_for_map=None):
    """Their visibility; ``light_proj_for_map`` renders the map with another projection than
    the one its lookups use (a half-texel offset bug)."""
    _, gl = peer
    geom = gl.upload(export["triangles"])
    try:
        sm = gl.light_pass(geom, export["light_view"], export["light_proj"] if light_proj_for_map is None
                           else light_proj_for_map, export["resolution"])
        try:
            sm_lookup = dataclasses.replace(sm, light_proj=export["light_proj"])
            return gl.visibility_pass(geom, sm_lookup, export["cam_view"], export["cam_proj"], export["width"],
                                      export["height"], technique, params)
        finally:
            sm.release()
    finally:
        geom.release()


@pytest.mark.parametrize("technique, overrides", [("hard", {}), ("pcf", {}),
                                                  ("pcf", {"kernel": "box", "size": 3})])
def test_visibility_round_trip_agrees(peer, export, technique, overrides):
    _, gl = peer
    params = exported_params(export, technique, overrides)
    vis = gl.render_visibility(export["triangles"], export["cam_view"], export["cam_proj"], export["width"],
                               export["height"], export["light_view"], export["light_proj"],
                               export["resolution"], technique, params)
    sets = [a for k, v in overrides.items() for a in ("--set", f"{k}={json.dumps(v)}")]
    save = save_png8 if technique == "hard" else np.save  # an 8-bit PNG too
    name = f"vis_{technique}_{'_'.join(map(str, overrides.values())) or 'scene'}" + (".png" if technique == "hard"
                                                                                       else ".npy")
    status, report = check(export, name, vis, "-t", technique, *sets, save=save)
    assert status == 0 and report["verdict"] == "agree", report["result"]
    assert report["result"]["fraction"] <= report["max_fraction"]

    status, report = check(export, "glrows_" + name, vis[::-1], "-t", technique, *sets, save=save)
    assert status == 1 and first_cause(report) == "flipped_rows"


@pytest.mark.parametrize("technique", ["hard", "pcf"])
def test_visibility_half_texel_offset_is_named(peer, export, technique):
    res = export["resolution"]
    offset = shift_matrix(HALF_TEXEL, 0.0, res, res) @ export["light_proj"]
    vis = gl_visibility(peer, export, technique, exported_params(export, technique), light_proj_for_map=offset)
    status, report = check(export, f"vis_{technique}_offset.npy", vis, "-t", technique)
    assert status == 1 and first_cause(report) == "half_texel"


def test_visibility_without_bias_is_acne(peer, export):
    params = exported_params(export, "bias", {"constant_bias": 0.0, "slope_bias": 0.0})
    vis = gl_visibility(peer, export, "bias", params)
    status, report = check(export, "vis_nobias.npy", vis, "-t", "bias")
    assert status == 1 and first_cause(report) == "bias_too_small"
