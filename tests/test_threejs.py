"""A real engine: three.js r170 (npm three@0.170.0) in headless Chromium (Debian's chromium,
SwiftShader) renders shadowlab's exported scene.glb, camera and light included, with each of
its shadow types; ``shadowlab check`` with the matching preset agrees, and disagrees with a
named cause when the engine's bias or row order is planted wrong.

Visibility is their lit / unlit linear radiance (float render targets, before any output
encoding); it is undefined where the unlit radiance is ~0 (facing away, outside the spot
cone, background). Until ``check --mask`` lands, those pixels are given shadowlab's value
(they are not observable, so they must not count either way) and their number is asserted
small enough not to decide the verdict alone. Run by .ci/run (which installs chromium and
three); deselect locally with -m "not threejs".
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import shadowlab as sl
from shadowlab.core.buffers import render_shadow_map
from shadowlab.measure.oracle import export_scene
from tests import threejs_peer

pytestmark = [pytest.mark.threejs, pytest.mark.slow]

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
PRESETS = {"BasicShadowMap": "three-basic", "PCFShadowMap": "three-pcf", "PCFSoftShadowMap": "three-pcfsoft"}
# Unlit radiance below this (of a white Lambert surface lit at intensity 1) carries no ratio.
DARK = 1e-3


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


def _check(scene_path, out, *args) -> tuple:
    proc = subprocess.run([sys.executable, "-m", "shadowlab.cli", "check", str(scene_path), "--out", str(out), *args],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode in (0, 1), proc.stderr
    return proc.returncode, json.loads((Path(out) / "check.json").read_text()), proc.stdout


def _visibility(scene, result, preset) -> tuple:
    """lit / unlit where defined; undefined pixels take shadowlab's value (see the module doc)."""
    defined = result["unlit"] > DARK
    vis = np.where(defined, result["lit"] / np.where(defined, result["unlit"], 1.0), np.nan)
    gb = sl.render_gbuffer(scene)
    sm = render_shadow_map(scene, faces=sl.load_preset(preset).caster_faces)
    ours = sl.visibility(gb, sm, preset).astype(np.float64)
    return np.where(defined, vis, ours).astype(np.float32), defined


@pytest.mark.parametrize("shadow_type", list(PRESETS))
def test_check_agrees_with_threejs_for_its_preset(setup, shadow_type, tmp_path, record_property):
    scene, scene_path, root = setup
    preset = PRESETS[shadow_type]
    result = threejs_peer.render_threejs(root / "export", shadow_type)
    np.save(tmp_path / "depth.npy", result["depth"].astype(np.float32))
    vis, defined = _visibility(scene, result, preset)
    np.save(tmp_path / "vis.npy", vis)
    # The lit pixels are most of the surfaces the camera sees: the verdict is about them.
    assert defined.sum() > 0.4 * defined.size

    status, report, text = _check(scene_path, tmp_path / "depth", "--kind", "depth", "--theirs",
                                  str(tmp_path / "depth.npy"))
    assert status == 0, text
    status, report, text = _check(scene_path, tmp_path / "vis", "--theirs", str(tmp_path / "vis.npy"),
                                  "--technique", preset, "--reference-samples", "0")
    assert status == 0, text
    assert report["technique"] == preset
    print(f"{shadow_type} vs {preset}: {report['result']['count']} of {vis.size} pixels differ "
          f"({int(defined.sum())} defined), verdict {report['verdict']}")
    record_property("differing_pixels", report["result"]["count"])
    # A different three.js filter is told apart: PCF's 17 taps are not Basic's one.
    if shadow_type == "PCFShadowMap":
        status, report, _ = _check(scene_path, tmp_path / "other", "--theirs", str(tmp_path / "vis.npy"),
                                   "--technique", "three-basic", "--reference-samples", "0")
        assert status == 1


def test_check_names_a_planted_bias(setup, tmp_path):
    scene, scene_path, root = setup
    # three adds shadow.bias to the receiver depth: -0.01 is a 0.01 window-depth bias, leaking light.
    result = threejs_peer.render_threejs(root / "export", "PCFShadowMap", bias=-0.01)
    vis, _ = _visibility(scene, result, "three-pcf")
    np.save(tmp_path / "vis.npy", vis)
    status, report, text = _check(scene_path, tmp_path / "vis", "--theirs", str(tmp_path / "vis.npy"),
                                  "--technique", "three-pcf", "--reference-samples", "0")
    assert status == 1, text
    assert report["likely_causes"][0]["cause"] == "bias_too_large", text


def test_check_names_a_flipped_row_order(setup, tmp_path):
    scene, scene_path, root = setup
    result = threejs_peer.render_threejs(root / "export", "BasicShadowMap")
    np.save(tmp_path / "depth.npy", np.flipud(result["depth"]).astype(np.float32))  # WebGL's rows, unflipped
    status, report, text = _check(scene_path, tmp_path / "depth", "--kind", "depth", "--theirs",
                                  str(tmp_path / "depth.npy"))
    assert status == 1, text
    assert "rows=bottom" in report["likely_causes"][0].get("convention", ""), text
