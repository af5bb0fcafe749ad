"""Smoke tests of the benchmark harness: it runs on tiny scenes and writes its files.

No timing assertions (the machine is shared); the checks are on structure: the gate ran
and passed, every pass and technique has one timed value per round for both renderers,
the report names every scene and the plot exists. The gate itself is checked to refuse
a shadow map that is wrong. Also: the models folder's default rule and a missing model's
one-line error, and that the harness imports (and ``shadowlab bench --help`` runs)
without moderngl.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import moderngl  # noqa: F401  (a peer CI installs: fail, never skip)
import matplotlib  # noqa: F401  (a peer CI installs: fail, never skip)

from shadowlab.peers import bench  # noqa: E402
from shadowlab.peers.bench import report, scenes, timing  # noqa: E402
from shadowlab.core.buffers import render_gbuffer, render_shadow_map  # noqa: E402
from shadowlab.peers.llvmpipe import GLPeer  # noqa: E402
from shadowlab.peers.llvmpipe_shadows import GLShadowRenderer  # noqa: E402

pytestmark = [pytest.mark.gl, pytest.mark.slow]  # drives Mesa llvmpipe in subprocesses

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    proc = subprocess.run([sys.executable, "-m", "benchmarks", "--quick", "--scenes", "small,grazing",
                           "--threads", "1", "--no-first-call", "--out", str(out)],
                          cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out, proc.stdout


def test_writes_json_markdown_and_plot(quick_run):
    out, stdout = quick_run
    for name in ("results.json", "results.md", "scaling.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0
    assert "ratio shadowlab/llvmpipe" in stdout and "small" in stdout and "grazing" in stdout
    md = (out / "results.md").read_text()
    assert "## small" in md and "## grazing" in md and "Correctness gate (passed)" in md
    assert "| light pass |" in md and "PCSS 32+64 (kernel)" in md and "## Scaling" in md


def test_results_structure(quick_run):
    out, _ = quick_run
    results = json.loads((out / "results.json").read_text())
    assert results["quick"] and results["threads"] == [1]
    run = results["runs"]["1"]
    assert "llvmpipe" in run["renderer"].lower()
    assert run["numba_threads"] == 1 and run["lp_num_threads"] == "1"
    for name in ("small", "grazing"):
        entry = run["scenes"][name]
        assert entry["gate"]["passed"]
        times = entry["times"]
        expected = {"light", "light_lean", "light_raster", "gbuffer"} | {f"{t}:{k}" for t in bench.TECHNIQUE_CASES
                                                           for k in ("kernel", "camera")}
        assert set(times) == expected
        for item, tv in times.items():
            assert len(tv["shadowlab"]) == results["repeats"]
            assert all(x > 0 for x in tv["shadowlab"])
            assert len(tv["llvmpipe"]) == results["repeats"] and all(x > 0 for x in tv["llvmpipe"])
        rows = results["summary"]["scenes"][name]["rows"]
        assert rows["pcf5:kernel"]["1"]["ratio"] > 0
    sweep = results["sweep"]
    assert [d["triangles"] for d in sweep["by_triangles"]] == sorted(d["triangles"] for d in sweep["by_triangles"])
    assert len(sweep["by_resolution"]) == len(timing.QUICK_SWEEP_MEGAPIXELS)
    assert results["reference"]["samples_1"]["rays"] > 0
    assert all(m["peak_rss_bytes"] >= m["baseline_rss_bytes"] > 0 for m in results["memory"])


def test_report_only_rewrites_markdown(quick_run):
    out, _ = quick_run
    (out / "results.md").unlink()
    proc = subprocess.run([sys.executable, "-m", "benchmarks", "--report-only", "--out", str(out)],
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "## small" in (out / "results.md").read_text()


def test_reference_only_runs_the_reference_rows_alone(tmp_path):
    """--reference-only: the reference rows (both visibilities agreed on each), no scenes, no GL."""
    proc = subprocess.run([sys.executable, "-m", "benchmarks", "--quick", "--reference-only", "--threads", "1",
                           "--out", str(tmp_path)], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["runs"]["1"]["scenes"] == {} and "renderer" not in results["runs"]["1"]
    rows = results["reference"]["rows"]
    assert {(r["scene"], r["samples"]) for r in rows} == {(s, n) for s in ("small", "heavy") for n in (1, 16)}
    assert all(r["agree"] and len(r["shadowlab_s"]) == results["repeats"] for r in rows)
    assert "Reference rows only" in (tmp_path / "results.md").read_text() and "reference small 1 spp" in proc.stdout


def test_gate_refuses_wrong_output():
    scene = bench.build_scene("small", quick=True)
    sm, gb = render_shadow_map(scene), render_gbuffer(scene)
    with GLPeer() as peer:
        gl = GLShadowRenderer(peer)
        geom = timing.upload_scene(gl, scene)
        try:
            assert timing.agreement(scene, sm, gb, gl, geom)["passed"]
            # A shadow map pushed towards the light: wrong depths and wrong shadows.
            sm.depth[:] = np.where(sm.depth < 1.0, sm.depth * 0.99, sm.depth)
            with pytest.raises(bench.BenchmarkRefused, match="light depth"):
                timing.agreement(scene, sm, gb, gl, geom)
        finally:
            geom.release()
            gl.release()


def test_cli_registers_bench():
    from shadowlab.cli import build_parser

    args = build_parser().parse_args(["bench", "--quick", "--out", "x", "--threads", "1"])
    assert args.command == "bench" and args.quick and args.threads == "1"


def test_bad_arguments_are_one_line_errors(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "benchmarks", "--scenes", "nope", "--out", str(tmp_path)],
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "unknown scene 'nope'" in proc.stderr


def test_missing_model_is_one_line_error(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "benchmarks", "--quick", "--scenes", "bunny", "--models",
                           str(tmp_path), "--out", str(tmp_path / "out")],
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "stanford-bunny.obj" in lines[0] and "--models" in lines[0], proc.stderr
    assert not (tmp_path / "out" / "results.json").exists()


def test_models_folder_default(tmp_path, monkeypatch):
    monkeypatch.setenv(scenes.MODELS_ENV, str(tmp_path / "from-env"))
    assert scenes.default_models_dir() == tmp_path / "from-env"
    monkeypatch.delenv(scenes.MODELS_ENV)
    (tmp_path / "shared" / "models").mkdir(parents=True)
    (tmp_path / "work").mkdir()
    monkeypatch.chdir(tmp_path / "work")
    assert scenes.default_models_dir() == (tmp_path / "shared" / "models").resolve()
    # Neither the environment nor ../shared/models beside the current directory: the checkout's.
    (tmp_path / "work" / "sub").mkdir()
    monkeypatch.chdir(tmp_path / "work" / "sub")
    assert scenes.default_models_dir() in (None, (REPO.parent / "shared" / "models").resolve())
    assert scenes.resolve_models_dir(tmp_path) == tmp_path.resolve()


def test_imports_and_help_without_moderngl():
    code = ("import sys; sys.modules['moderngl'] = None\n"
            "import shadowlab.peers.bench, shadowlab.peers.llvmpipe_shadows\n"
            "from shadowlab.peers.llvmpipe import GLPeer\n"
            "from shadowlab.peers.gl import GLUnavailable\n"
            "try:\n    GLPeer()\nexcept GLUnavailable as e:\n    print('unavailable:', e)\n"
            "from shadowlab.cli import main\n"
            "try:\n    main(['bench', '--help'])\nexcept SystemExit as e:\n    print('help exit', e.code)\n")
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "unavailable: the GL peer needs moderngl and Mesa's EGL: pip install 'shadowlab[gl]'" in proc.stdout
    assert "help exit 0" in proc.stdout and "--models" in proc.stdout


def test_markdown_table_helper():
    assert report.md_table(["a", "b"], [[1, "x"], ["", 2]]) == ["| a | b |", "|---|---|", "| 1 | x |", "|  | 2 |"]


def test_startup_children_use_python_s_default_bytecode_cache(tmp_path, monkeypatch):
    # A user's Python writes and reads .pyc files; the start-up rows must not pay for a
    # PYTHONDONTWRITEBYTECODE that the benchmark machine sets (0.17 s of shadowlab's modules).
    from shadowlab.peers.bench import startup

    seen = {}

    def fake_run(cmd, env, **kwargs):
        seen.update(env)
        Path(cmd[3]).write_text(json.dumps({"status": 0, "compiles": [["k", 1.0, 1.0]], "cpu_s": 2.0}))
        return subprocess.CompletedProcess(cmd, 0, "", "")

    monkeypatch.setenv(startup.NO_BYTECODE_ENV, "1")
    monkeypatch.setattr(startup.subprocess, "run", fake_run)
    row = startup._run_demo([], str(tmp_path / "cache"), tmp_path / "out", tmp_path / "record.json")
    assert startup.NO_BYTECODE_ENV not in seen and seen["NUMBA_CACHE_DIR"] == str(tmp_path / "cache")
    assert row["compile_cpu_s"] == 1.0
