"""A real engine: three.js r170 (npm three@0.170.0) in headless Chromium (Debian's chromium,
SwiftShader) renders shadowlab's exported scene.glb, camera and light included, with each of
its shadow types; ``shadowlab check`` with the matching preset agrees, and disagrees with a
named cause when the engine's bias or row order is planted wrong.

What the engine gives is colour: its lit and unlit linear radiance (float render targets,
before any output encoding). ``check --kind shaded --theirs LIT --unshadowed UNLIT`` turns
them into visibility and leaves out the pixels where the unlit radiance is too dark to carry
a ratio (facing away, outside the spot cone, background): they are counted in
``excluded_pixels``, never in the verdict. The same pixels stored as NaN in a visibility
buffer give the same verdict. Run by .ci/run (which installs chromium and three); deselect
locally with -m "not threejs".
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import shadowlab as sl
from shadowlab.measure.oracle import export_scene
from tests import threejs_peer

pytestmark = [pytest.mark.threejs, pytest.mark.slow]

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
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
    result = threejs_peer.render_threejs(root / "export", shadow_type)
    np.save(tmp_path / "depth.npy", result["depth"].astype(np.float32))

    status, report, text = _check(scene_path, tmp_path / "depth", "--kind", "depth", "--theirs",
                                  str(tmp_path / "depth.npy"))
    assert status == 0, text
    shaded = _shaded(tmp_path, result)
    status, report, text = _check(scene_path, tmp_path / "vis", *shaded, "--technique", preset,
                                  "--reference-samples", "0")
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
                                      "--technique", preset, "--reference-samples", "0")
    assert status == 0, text
    assert nan_report["excluded_pixels"] >= excluded * 0.9
    # A different three.js filter is told apart: PCF's 17 taps are not Basic's one.
    if shadow_type == "PCFShadowMap":
        status, report, _ = _check(scene_path, tmp_path / "other", *shaded, "--technique", "three-basic",
                                   "--reference-samples", "0")
        assert status == 1


def test_check_names_a_planted_bias(setup, tmp_path):
    scene, scene_path, root = setup
    # three adds shadow.bias to the receiver depth: -0.01 is a 0.01 window-depth bias, leaking light.
    result = threejs_peer.render_threejs(root / "export", "PCFShadowMap", bias=-0.01)
    status, report, text = _check(scene_path, tmp_path / "vis", *_shaded(tmp_path, result), "--technique",
                                  "three-pcf", "--reference-samples", "0")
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
