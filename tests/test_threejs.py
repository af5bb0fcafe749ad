"""A real engine: three.js r170 (npm three@0.170.0) in headless Chromium (Debian's chromium,
SwiftShader) renders shadowlab's exported scene.glb, camera and light included, with each of
its shadow types; ``shadowlab check`` with the matching preset agrees, and disagrees with a
named cause when the engine's bias or row order is planted wrong.

What the engine gives is colour: its lit and unlit linear radiance (float render targets,
before any output encoding). ``check --kind shaded --theirs LIT --unshadowed UNLIT`` turns
them into visibility and leaves out the pixels where the unlit radiance is too dark to carry
a ratio (facing away, outside the spot cone, background): they are counted in
``excluded_pixels``, never in the verdict. The same pixels stored as NaN in a visibility
buffer give the same verdict.

The page also reads back three's own light pass (its RGBA8 packed shadow map, unpacked as r170's
``unpackRGBAToDepth``) and the world position its camera pass interpolates at each pixel, which
splits any difference into filter and rasterization. Measured on the demo scene at 320 x 180,
map 512^2 (28158 defined pixels; the three shadow types draw the same map):

=============  ==============  ==================  ===========  ===============  ===============
shadow type    shaded check    map texels beyond   on three's   on three's       on three's map
               (pixels)        1e-5 / 1e-4 / 1e-3  map          receivers        and receivers
=============  ==============  ==================  ===========  ===============  ===============
Basic          9               2251 / 8 / 4        7            2                0
PCF            34              2251 / 8 / 4        30           4                0
PCFSoft        53              2251 / 8 / 4        48           6                0
=============  ==============  ==================  ===========  ===============  ===============

So each preset is three's filter exactly (0 pixels, max difference < 1e-3, on three's own
buffers); what differs is SwiftShader's rasterization: its camera-pass fragments sit up to
0.03 px off the pixel centre (up to 0.2 texel in light space on the grazing floor, where a
pixel spans about 2 texels: most of the differing pixels), its light pass places the same
depth planes a few hundredths of a texel off shadowlab's (depth differences up to 1.2e-4 on
the steepest casters) and leaves 4 texels at caster silhouettes empty. The shaded checks
therefore allow 0.25 % of the pixels (ALLOWANCE; a wrong three.js filter differs in 0.8-1.0 %)
and the map check a depth tolerance of 1e-4 (MAP_TOLERANCE). Run by .ci/run (which installs
chromium and three); deselect locally with -m "not threejs".
"""
from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import shadowlab as sl
from shadowlab.core.depthformat import linear_from_window
from shadowlab.measure.oracle import export_scene
from tests import threejs_peer

pytestmark = [pytest.mark.threejs, pytest.mark.slow]

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
# The shaded check's allowance (fraction of defined pixels). Measured at 320 x 180 with a 512^2
# map: 9 (Basic), 34 (PCF), 53 (PCFSoft) of 28158 defined pixels differ (0.03 / 0.12 / 0.19 %),
# all of them the two engines' rasterization precision, not the filter: on three's own shadow map
# and three's own receiver positions each preset gives three's visibility in every pixel
# (test_presets_are_exact_on_threes_own_buffers). SwiftShader places the camera pass's fragments
# up to 0.03 px off the pixel centre (0.2 texel on the grazing floor, where a pixel spans about
# 2 texels): with three's receivers on shadowlab's map only 2 / 4 / 6 pixels remain, those of its
# light pass, which places depth planes a few hundredths of a texel off and leaves 4 caster
# silhouette texels empty. A wrong three.js filter differs in 232-290 pixels (0.8-1.0 %), a planted
# shadow.bias of -0.01 in 680 (2.4 %).
ALLOWANCE = 0.0025
# The shadow_map check's tolerance (window depth). three's map (24-bit packed, exact to 6e-8)
# holds the same depth planes placed a few hundredths of a texel off ours (equivalent shift median
# 0.013, p99 0.03 texel): 2251 of 262144 texels differ beyond 1e-5, 34 beyond 5e-5, 8 beyond 1e-4
# (on the steepest casters, 0.065 per texel) and 4 beyond 1e-3 (caster silhouettes three left empty).
MAP_TOLERANCE = 1e-4
PRESETS = {"BasicShadowMap": "three-basic", "PCFShadowMap": "three-pcf", "PCFSoftShadowMap": "three-pcfsoft"}


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    why = threejs_peer.available()
    if why:
        pytest.skip(why)
    root = tmp_path_factory.mktemp("threejs")
    doc = json.loads((EXAMPLES / "demo.json").read_text())
    doc["camera"].update(width=320, height=180)
    doc["light"].update(resolution=512)
    scene_path = root / "scene.json"
    scene_path.write_text(json.dumps(doc))
    scene = sl.load_scene(scene_path)
    export_scene(scene, root / "export")
    return scene, scene_path, root


_RENDERS = {}


def _render(root, shadow_type: str) -> dict:
    """three's buffers of one shadow type (bias 0), rendered once per module run."""
    if shadow_type not in _RENDERS:
        _RENDERS[shadow_type] = threejs_peer.render_threejs(root / "export", shadow_type)
    return _RENDERS[shadow_type]


def _check(scene_path, out, *args) -> tuple:
    proc = subprocess.run([sys.executable, "-m", "shadowlab.cli", "check", str(scene_path), "--out", str(out), *args],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode in (0, 1), proc.stderr
    return proc.returncode, json.loads((Path(out) / "check.json").read_text()), proc.stdout


def _shaded(tmp_path, result) -> list:
    """Their lit and unlit radiance as files, and the check arguments that read them."""
    np.save(tmp_path / "lit.npy", result["lit"].astype(np.float32))
    np.save(tmp_path / "unlit.npy", result["unlit"].astype(np.float32))
    return ["--kind", "shaded", "--theirs", str(tmp_path / "lit.npy"), "--unshadowed", str(tmp_path / "unlit.npy"),
            "--encoding", "linear"]


@pytest.mark.parametrize("shadow_type", list(PRESETS))
def test_check_agrees_with_threejs_for_its_preset(setup, shadow_type, tmp_path, record_property):
    scene, scene_path, root = setup
    preset = PRESETS[shadow_type]
    result = _render(root, shadow_type)
    np.save(tmp_path / "depth.npy", result["depth"].astype(np.float32))

    status, report, text = _check(scene_path, tmp_path / "depth", "--kind", "depth", "--theirs",
                                  str(tmp_path / "depth.npy"))
    assert status == 0, text
    shaded = _shaded(tmp_path, result)
    status, report, text = _check(scene_path, tmp_path / "vis", *shaded, "--technique", preset,
                                  "--reference-samples", "0", "--max-fraction", str(ALLOWANCE))
    assert status == 0, text
    assert report["technique"] == preset
    excluded = report["excluded_pixels"]
    # The lit pixels are most of the surfaces the camera sees: the verdict is about them.
    assert 0 < excluded < 0.6 * result["lit"].size
    print(f"{shadow_type} vs {preset}: {report['result']['count']} of {report['result']['total']} defined pixels "
          f"differ ({excluded} excluded), verdict {report['verdict']}")
    record_property("differing_pixels", report["result"]["count"])
    # The same pixels stored as NaN in a visibility buffer: the same verdict and count.
    dark = ~(result["unlit"] > 5.0 / 255.0)
    vis = np.where(dark, np.nan, result["lit"] / np.where(dark, 1.0, result["unlit"])).astype(np.float32)
    np.save(tmp_path / "vis.npy", vis)
    status, nan_report, text = _check(scene_path, tmp_path / "nan", "--theirs", str(tmp_path / "vis.npy"),
                                      "--technique", preset, "--reference-samples", "0", "--max-fraction",
                                      str(ALLOWANCE))
    assert status == 0, text
    assert nan_report["excluded_pixels"] >= excluded * 0.9
    # A different three.js filter is told apart: PCF's 17 taps are not Basic's one.
    if shadow_type == "PCFShadowMap":
        status, report, _ = _check(scene_path, tmp_path / "other", *shaded, "--technique", "three-basic",
                                   "--reference-samples", "0", "--max-fraction", str(ALLOWANCE))
        assert status == 1
        record_property("pcf_render_vs_three_basic", report["result"]["count"])


def test_check_agrees_with_a_threejs_msaa_colour_render(setup, tmp_path):
    """An engine that renders only colour, with MSAA on: three's lit and unlit colour in 4x
    multisampled float targets (resolved by the driver), checked as shaded input. Without
    --samples the silhouettes differ (109 pixels, mean |diff| 0.0011, cause: coverage); with
    --samples 4 (OpenGL's table: WebGL's sample positions) shadowlab resolves its own 4 sample
    renders the same way and only the camera-pass offsets of the single-sample case remain
    (45 pixels, mean |diff| 0.00022), within the allowance above."""
    scene, scene_path, root = setup
    result = threejs_peer.render_threejs(root / "export", "PCFShadowMap", samples=4)
    assert (np.abs(result["lit"] - _render(root, "PCFShadowMap")["lit"]) > 1e-4).sum() > 100  # MSAA is on
    shaded = _shaded(tmp_path, result) + ["--technique", "three-pcf", "--reference-samples", "0",
                                          "--max-fraction", str(ALLOWANCE)]
    status, single, text = _check(scene_path, tmp_path / "single", *shaded)
    assert status == 1 and "MSAA" in text, text  # the cause points at multisampling
    status, msaa, text = _check(scene_path, tmp_path / "msaa", *shaded, "--samples", "4", "--sample-positions", "gl")
    assert status == 0, text
    assert msaa["result"]["count"] < 0.5 * single["result"]["count"]
    print(f"three.js 4x MSAA colour, PCFShadowMap: {single['result']['count']} pixels differ without --samples, "
          f"{msaa['result']['count']} with --samples 4")


def test_check_names_a_planted_bias(setup, tmp_path):
    scene, scene_path, root = setup
    # three adds shadow.bias to the receiver depth: -0.01 is a 0.01 window-depth bias, leaking light.
    result = threejs_peer.render_threejs(root / "export", "PCFShadowMap", bias=-0.01)
    status, report, text = _check(scene_path, tmp_path / "vis", *_shaded(tmp_path, result), "--technique",
                                  "three-pcf", "--reference-samples", "0", "--max-fraction", str(ALLOWANCE))
    assert status == 1, text
    assert report["likely_causes"][0]["cause"] == "bias_too_large", text


def test_check_names_a_flipped_row_order(setup, tmp_path):
    scene, scene_path, root = setup
    result = _render(root, "BasicShadowMap")
    np.save(tmp_path / "depth.npy", np.flipud(result["depth"]).astype(np.float32))  # WebGL's rows, unflipped
    status, report, text = _check(scene_path, tmp_path / "depth", "--kind", "depth", "--theirs",
                                  str(tmp_path / "depth.npy"))
    assert status == 1, text
    assert "rows=bottom" in report["likely_causes"][0].get("convention", ""), text


def _their_map(scene, preset: str, result):
    """shadowlab's light pass for ``preset`` and the same ShadowMap holding three's depth instead.
    The engine kernel reads only ``depth``; linear_depth is recomputed from it so the record
    stays consistent, second_depth (three's map has none) is left empty."""
    sm = sl.render_shadow_map(scene, faces=sl.load_preset(preset).caster_faces)
    depth = result["shadow_map"][None].astype(np.float32)
    linear = np.where(depth < 1.0, linear_from_window(depth.astype(np.float64), sm.light_proj), np.inf)
    return sm, dataclasses.replace(sm, depth=depth, linear_depth=linear.astype(np.float32),
                                   second_depth=np.ones_like(depth))


@pytest.mark.parametrize("shadow_type", list(PRESETS))
def test_shadow_map_check_agrees_with_threejs(setup, shadow_type, tmp_path, record_property):
    scene, scene_path, root = setup
    preset = PRESETS[shadow_type]
    result = _render(root, shadow_type)
    np.save(tmp_path / "map.npy", result["shadow_map"].astype(np.float32))
    status, report, text = _check(scene_path, tmp_path / "map", "--kind", "shadow_map", "--theirs",
                                  str(tmp_path / "map.npy"), "--technique", preset, "--tolerance", str(MAP_TOLERANCE))
    assert status == 0, text
    differ = report["result"]["count"]
    record_property("differing_texels", differ)
    # Beyond 1e-3 only coverage: texels three left empty (or drew) next to an empty texel of ours.
    sm, _ = _their_map(scene, preset, result)
    ours, ids = sm.depth[0].astype(np.float64), sm.triangle_id[0]
    big = np.argwhere(np.abs(result["shadow_map"] - ours) > 1e-3)
    silhouette = [(ids[max(y - 1, 0):y + 2, max(x - 1, 0):x + 2] < 0).any() for y, x in big]
    print(f"{shadow_type} map vs {preset}: {differ} texels beyond {MAP_TOLERANCE:g}, {len(big)} beyond 1e-3 "
          f"(at caster silhouettes: {sum(silhouette)}): {[tuple(map(int, p)) for p in big]}")
    assert all(silhouette) and len(big) <= 8
    # Front faces (shadowlab's own light pass keeps the nearest of both) are not three's map.
    status, report, text = _check(scene_path, tmp_path / "front", "--kind", "shadow_map", "--theirs",
                                  str(tmp_path / "map.npy"), "--tolerance", str(MAP_TOLERANCE))
    assert status == 1, text
    # Nor is the map in WebGL's row order.
    np.save(tmp_path / "flipped.npy", np.flipud(result["shadow_map"]).astype(np.float32))
    status, report, text = _check(scene_path, tmp_path / "flip", "--kind", "shadow_map", "--theirs",
                                  str(tmp_path / "flipped.npy"), "--technique", preset, "--tolerance",
                                  str(MAP_TOLERANCE))
    assert status == 1, text
    assert "rows=bottom" in report["likely_causes"][0].get("convention", ""), text


@pytest.mark.parametrize("shadow_type", list(PRESETS))
def test_presets_are_exact_on_threes_own_buffers(setup, shadow_type, record_property):
    """The decisive test of the filter port: shadowlab's preset evaluated on three's own light
    pass (its shadow map) and three's own receivers (the world positions its camera pass
    interpolated) gives three's visibility in every defined pixel; what differs otherwise is
    the two rasterizations."""
    scene, scene_path, root = setup
    preset = PRESETS[shadow_type]
    result = _render(root, shadow_type)
    sm, theirs_sm = _their_map(scene, preset, result)
    gb = sl.render_gbuffer(scene)
    theirs_gb = dataclasses.replace(gb, position=np.where(gb.mask[..., None], result["position"], 0.0)
                                    .astype(np.float32))
    lit, unlit = result["lit"].astype(np.float32), result["unlit"].astype(np.float32)
    counts = {}
    for name, buffers in [("ours", (sm, gb)), ("their map", (theirs_sm, gb)), ("their receivers", (sm, theirs_gb)),
                          ("their map and receivers", (theirs_sm, theirs_gb))]:
        res = sl.check(scene, lit, kind="shaded", unshadowed=unlit, encoding="linear", technique=preset,
                       buffers=buffers, max_fraction=1.0)
        counts[name] = res.report["result"]["count"]
    print(f"{shadow_type} vs {preset}, differing pixels: {counts}")
    record_property("differing_pixels", counts)
    assert counts["their map and receivers"] == 0, counts
    assert res.report["result"]["max_abs"] < 1e-3, res.report["result"]
    # The comparison can fail: another three.js filter on the same buffers differs.
    other = "three-basic" if preset != "three-basic" else "three-pcf"
    res = sl.check(scene, lit, kind="shaded", unshadowed=unlit, encoding="linear", technique=other,
                   buffers=(theirs_sm, theirs_gb))
    assert not res.agree and res.report["result"]["count"] > 200, res.report["result"]
