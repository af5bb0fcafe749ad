"""``shadowlab compare`` / ``shadowlab reference`` on a small scene: every documented file, and
the report's numbers equal the metrics API recomputed independently."""
from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

import embreex  # noqa: F401  (a peer CI installs: fail, never skip)
import matplotlib  # noqa: F401  (a peer CI installs: fail, never skip)

from shadowlab.measure import metrics  # noqa: E402
from shadowlab.core.buffers import render_gbuffer, render_shadow_map  # noqa: E402
from shadowlab.cli import main  # noqa: E402
from shadowlab.cli.common import parse_set  # noqa: E402
from shadowlab.cli.measure import parse_sweep, parse_sweeps  # noqa: E402
from shadowlab.measure.report import Sweep, plan_runs  # noqa: E402
from shadowlab.vocab.errors import ParameterError  # noqa: E402
from shadowlab.vocab.params import TECHNIQUE_PARAMS  # noqa: E402
from shadowlab.demo import demo_scene_dict  # noqa: E402
from shadowlab.core.files import save_json  # noqa: E402
from shadowlab.measure.reference import reference_visibility  # noqa: E402
from shadowlab.core.scene import load_scene  # noqa: E402
from shadowlab.core.techniques import visibility  # noqa: E402

WIDTH, HEIGHT, MAP = 96, 64, 256
SAMPLES = 16
SWEEP_BIAS = "bias.constant_bias=0,0.001+slope_bias=0"
SWEEP_PCF = "pcf.size=1,3"
DOCUMENTED = ("report.md", "report.json", "contact_sheet.png", "contact_sheet_sweeps.png", "plot_bias_tradeoff.png",
              "plot_penumbra_profile.png", "plot_error_vs_samples.png", "reference_hard.npy", "reference_soft.npy")
COMPARED_KEYS = ("pixels", "acne", "leak", "mae", "rmse", "penumbra_mae", "edge_mae", "edge_misclassified")


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("scene") / "demo.json"
    save_json(path, demo_scene_dict(width=WIDTH, height=HEIGHT, resolution=MAP))
    return path


@pytest.fixture(scope="module")
def compare_out(scene_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("compare")
    rc = main(["compare", str(scene_file), "--out", str(out), "--samples", str(SAMPLES), "--techniques",
               "hard,bias,pcf,pcss", "--sweep", SWEEP_BIAS, "--sweep", SWEEP_PCF, "--no-progress"])
    assert rc == 0
    return out


def test_writes_every_documented_file(compare_out):
    import imageio.v3 as iio

    for name in DOCUMENTED:
        assert (compare_out / name).is_file(), name
    for name in DOCUMENTED:
        if name.endswith(".png"):
            img = iio.imread(compare_out / name)
            assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 200
            assert img.std() > 0               # not a blank picture
    report = json.loads((compare_out / "report.json").read_text())
    labels = [r["label"] for r in report["runs"]]
    assert labels == ["hard", "bias", "pcf", "pcss", "bias[constant_bias=0]", "bias[constant_bias=0.001]",
                      "pcf[size=1]", "pcf[size=3]"]
    md = (compare_out / "report.md").read_text()
    for label in labels:
        assert f"| {label} |" in md
    assert "contact_sheet.png" in md


def test_report_numbers_match_metrics_api(scene_file, compare_out):
    report = json.loads((compare_out / "report.json").read_text())
    scene = load_scene(scene_file)
    sm, gb = render_shadow_map(scene), render_gbuffer(scene)
    refs = {"hard": reference_visibility(scene, gb, samples=1), "soft": reference_visibility(scene, gb, samples=SAMPLES)}
    assert np.array_equal(np.load(compare_out / "reference_soft.npy"), refs["soft"])
    assert np.array_equal(np.load(compare_out / "reference_hard.npy"), refs["hard"])
    line = report["profile_line"]
    for run in report["runs"]:
        expected_ref = "hard" if run["technique"] in ("hard", "bias", "second_depth") else "soft"
        assert run["reference"] == expected_ref
        vis = visibility(gb, sm, run["technique"], **run["overrides"])
        m = metrics.compare(vis, refs[expected_ref], gb, sm, line=line)
        for key in COMPARED_KEYS:
            assert run["metrics"][key] == pytest.approx(m[key], abs=1e-12), (run["label"], key)
        assert run["metrics"]["penumbra_width"] == pytest.approx(m["penumbra_width"])
        assert run["seconds"] >= 0.0


def test_bias_sweep_tradeoff_in_report(compare_out):
    """With no bias at all, the hard test has acne on a large part of the lit floor."""
    runs = {r["label"]: r for r in json.loads((compare_out / "report.json").read_text())["runs"]}
    assert runs["bias[constant_bias=0]"]["metrics"]["acne"] > 0.2
    assert runs["bias[constant_bias=0.001]"]["metrics"]["acne"] < runs["bias[constant_bias=0]"]["metrics"]["acne"]


def test_reference_command(scene_file, tmp_path):
    out = tmp_path / "ref"
    rc = main(["reference", str(scene_file), "--samples", str(SAMPLES), "--out", str(out), "--size", "48x32",
               "--shading", "--brdf", "lambert,blinn_phong", "--no-progress"])
    assert rc == 0
    scene = load_scene(scene_file)
    scene = replace(scene, camera=replace(scene.camera, width=48, height=32))
    gb = render_gbuffer(scene)
    hard, soft = np.load(out / "reference_hard.npy"), np.load(out / "reference_soft.npy")
    assert hard.dtype == np.float32 and hard.shape == (32, 48)
    assert np.array_equal(soft, reference_visibility(scene, gb, samples=SAMPLES))
    assert np.array_equal(hard, reference_visibility(scene, gb, samples=1))
    meta = json.loads((out / "reference.json").read_text())
    assert meta["stats"]["soft"]["rays"] > 0
    for brdf in ("lambert", "blinn_phong"):
        err = np.load(out / f"approx_error_{brdf}.npy")
        full, split = np.load(out / f"approx_full_{brdf}.npy"), np.load(out / f"approx_split_{brdf}.npy")
        assert np.allclose(err, split - full, atol=1e-6)
        assert (out / f"approx_error_{brdf}.png").is_file()
        assert meta["approximation"][brdf]["summary"]["max_error_outside_penumbra"] < 1e-6


@pytest.mark.parametrize("args, message", [
    (["--sweep", "bias.constant_bias"], "--sweep expects"),
    (["--sweep", "bias.nope=1,2"], "has no parameter 'nope'"),
    (["--sweep", "bias.constant_bias=-1"], "constant_bias must be >="),
    (["--techniques", "hardd"], "unknown technique 'hardd'"),
    (["--set", "pcf.size=4"], None),            # even box size: rejected when the run is planned
    (["--set", "size=5"], "names no technique"),  # compare runs many techniques: TECHNIQUE.KEY=VALUE
])
def test_bad_arguments_are_one_line_errors(scene_file, tmp_path, capsys, args, message):
    rc = main(["compare", str(scene_file), "--out", str(tmp_path / "x"), "--no-progress", "--techniques",
               "pcf", *args] if args[0] == "--set" else
              ["compare", str(scene_file), "--out", str(tmp_path / "x"), "--no-progress", *args])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and err.startswith("shadowlab: error:")
    if message:
        assert message in err


def test_plan_of_the_default_sweeps_and_the_sweep_syntax():
    """No --sweep: the default sweeps; the text syntax parses to structured sweeps (no rendering here)."""
    runs = plan_runs(list(TECHNIQUE_PARAMS), parse_sweeps(None), parse_set(["pcf.kernel=box", "bias.slope_bias=0.1"]))
    labels = [r.label for r in runs]
    assert labels[:len(TECHNIQUE_PARAMS)] == list(TECHNIQUE_PARAMS)
    assert labels[len(TECHNIQUE_PARAMS):] == (
        [f"bias[constant_bias={v}]" for v in ("0", "0.0001", "0.0003", "0.001", "0.003", "0.01", "0.03", "0.05")]
        + [f"pcf[size={n}]" for n in (1, 3, 5, 7, 9)] + [f"pcss[filter_samples={n}]" for n in (4, 16, 64)])
    by_label = {r.label: r for r in runs}
    # The sweep's own fixed parameters win over --set; --set applies to base and sweep runs.
    assert by_label["bias[constant_bias=0]"].params == {"slope_bias": 0, "max_bias": 0.05, "constant_bias": 0}
    assert by_label["bias"].params == {"slope_bias": 0.1}
    assert by_label["pcf[size=5]"].params == {"kernel": "box", "size": 5}
    assert [r.reference for r in runs[:4]] == ["hard", "hard", "hard", "soft"]

    assert parse_sweep(SWEEP_BIAS) == Sweep("bias", "constant_bias", (0, 0.001), {"slope_bias": 0})
    assert parse_sweeps(["none"]) == [] and [r.label for r in plan_runs(["hard"], [])] == ["hard"]
    unqualified = plan_runs(["hard", "pcf", "pcss"], [parse_sweep("size=1,3")])
    assert [r.label for r in unqualified] == ["hard", "pcf", "pcss", "pcf[size=1]", "pcf[size=3]"]
    # Structured sweeps may be plain tuples; every value is checked before any rendering.
    assert len(plan_runs(["pcf"], [("pcf", "size", [1, 3])])) == 3
    with pytest.raises(ParameterError, match="sweep 'pcf.size=1,4'.*pcf.size must be odd"):
        plan_runs(["pcf"], [("pcf", "size", [1, 4])])
    with pytest.raises(ParameterError, match="none of the techniques hard has a parameter 'size'"):
        plan_runs(["hard"], [parse_sweep("size=1,3")])


def test_report_has_the_aliasing_per_cascade_and_edge_error_per_cascade(scene_file, compare_out):
    """The report's aliasing numbers equal shadowlab.measure.aliasing recomputed; a single map
    is one cascade whose edge error is the run's edge error."""
    from shadowlab.measure import aliasing

    report = json.loads((compare_out / "report.json").read_text())
    scene = load_scene(scene_file)
    sm, gb = render_shadow_map(scene), render_gbuffer(scene)
    ratio, summary = aliasing.measured_aliasing(gb, sm)
    got = report["aliasing"]
    assert got["pixels"] == summary["pixels"] > 0
    for key in ("median", "p95", "undersampled"):
        assert got[key] == pytest.approx(summary[key], rel=1e-12)
    assert [c["cascade"] for c in got["per_cascade"]] == [0]
    for run in report["runs"]:
        (edge,) = run["edge_by_cascade"]
        assert edge["edge_pixels"] == run["metrics"]["edge_pixels"]
        assert edge["edge_mae"] == pytest.approx(run["metrics"]["edge_mae"], rel=1e-12)
    md = (compare_out / "report.md").read_text()
    assert "## Perspective aliasing" in md and f"| 0 | {summary['pixels']} |" in md
