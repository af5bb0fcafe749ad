"""Smoke tests of the benchmark harness: it runs on tiny scenes and writes its files.

No timing assertions (the machine is shared); the checks are on structure: the gate ran
and passed, every pass and technique has one timed value per round for both renderers,
the report names every scene and the plot exists. The gate itself is checked to refuse
a shadow map that is wrong.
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
        expected = {"light", "light_raster", "gbuffer"} | {f"{t}:{k}" for t in bench.TECHNIQUE_CASES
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
    assert len(sweep["by_resolution"]) == len(bench.QUICK_SWEEP_MEGAPIXELS)
    assert results["reference"]["samples_1"]["rays"] > 0
    assert all(m["peak_rss_bytes"] >= m["baseline_rss_bytes"] > 0 for m in results["memory"])


def test_report_only_rewrites_markdown(quick_run):
    out, _ = quick_run
    (out / "results.md").unlink()
    proc = subprocess.run([sys.executable, "-m", "benchmarks", "--report-only", "--out", str(out)],
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "## small" in (out / "results.md").read_text()


def test_gate_refuses_wrong_output():
    from shadowlab.core.buffers import render_gbuffer, render_shadow_map
    from shadowlab.peers.llvmpipe import GLPeer
    from shadowlab.peers.llvmpipe_shadows import GLShadowRenderer

    scene = bench.build_scene("small", quick=True)
    sm, gb = render_shadow_map(scene), render_gbuffer(scene)
    with GLPeer() as peer:
        gl = GLShadowRenderer(peer)
        geom = gl.upload(scene.triangles())
        geom_n = peer.upload(scene.triangles(), scene.corner_normals())
        try:
            assert bench.agreement(scene, sm, gb, peer, gl, geom, geom_n)["passed"]
            # A shadow map pushed towards the light: wrong depths and wrong shadows.
            sm.depth[:] = np.where(sm.depth < 1.0, sm.depth * 0.99, sm.depth)
            with pytest.raises(bench.BenchmarkRefused, match="light depth"):
                bench.agreement(scene, sm, gb, peer, gl, geom, geom_n)
        finally:
            geom.release()
            geom_n.release()
            gl.release()


def test_cli_registers_bench():
    from shadowlab.cli import build_parser

    args = build_parser().parse_args(["bench", "--quick", "--out", "x", "--threads", "1"])
    assert args.command == "bench" and args.quick and args.threads == "1"


def test_bad_arguments_are_one_line_errors(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "benchmarks", "--scenes", "nope", "--out", str(tmp_path)],
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "unknown scene 'nope'" in proc.stderr
