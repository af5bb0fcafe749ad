"""The benchmark's subprocesses: one timing worker per thread count (Mesa reads
``LP_NUM_THREADS`` when the driver loads), one peak-memory worker per scene, and the
start-up runs are in :mod:`.startup`.

A worker runs as ``python -m shadowlab.peers.bench --_worker KIND SPEC.json``: it reads its
spec, writes its JSON result to ``spec["out"]`` and exits 0; a :class:`ShadowlabError`
is one line on stderr and exit status 2, which :func:`run_subprocess` raises again.
"""
from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ...core.buffers import render_gbuffer, render_shadow_map, scene_memory_bytes
from ...core.files import atomic_write_bytes
from ...core.techniques import visibility
from ...vocab.errors import ShadowlabError
from ..llvmpipe import GLPeer
from ..llvmpipe_shadows import GLShadowRenderer
from .reference import reference_rows
from .scenes import build_scene, scene_info
from .timing import TECHNIQUE_CASES, BenchmarkRefused, agreement, sweeps, time_scene, timed, upload_scene

WORKER_KINDS = ("time", "memory")
_ERROR_PREFIX = "shadowlab bench worker: error: "


def rss_bytes() -> int:
    """Current resident set size of this process (Linux /proc/self/statm)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError):
        return 0


def maxrss_bytes() -> int:
    """Peak resident set size of this process (ru_maxrss is KiB on Linux)."""
    return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024


# ---------------------------------------------------------------------------------------
# Worker processes


def timing_worker(spec: dict) -> dict:
    """Everything measured at one thread count; run in a fresh process (LP_NUM_THREADS)."""
    import numba

    threads = int(spec["threads"])
    numba.set_num_threads(threads)
    result = {"threads": threads, "numba_threads": numba.get_num_threads(),
              "lp_num_threads": os.environ.get("LP_NUM_THREADS"), "scenes": {}}
    if not spec["scenes"] and not spec.get("sweep"):   # the reference rows alone need no GL
        if spec.get("reference"):
            result["reference"] = reference_rows(spec["quick"], threads, spec["repeats"], spec["warmup"])
        result["maxrss_bytes"] = maxrss_bytes()
        return result
    with GLPeer(require_llvmpipe=True) as peer:
        result["renderer"] = peer.renderer()
        gl = GLShadowRenderer(peer)
        try:
            for name in spec["scenes"]:
                result["scenes"][name] = entry = {}
                scene, entry["build_s"] = timed(build_scene, name, spec["quick"], spec.get("models"))
                entry.update(scene_info(scene))
                _time_one_scene(entry, scene, gl, spec["repeats"], spec["warmup"])
            if spec.get("sweep"):
                result["sweep"] = sweeps(gl, spec["quick"])
            if spec.get("reference"):
                result["reference"] = reference_rows(spec["quick"], threads, spec["repeats"], spec["warmup"])
        finally:
            gl.release()
    result["maxrss_bytes"] = maxrss_bytes()
    return result


def _time_one_scene(entry: dict, scene, gl, repeats: int, warmup: int) -> None:
    """The gate, then (if it passed) the timed rounds, into ``entry``."""
    geom = upload_scene(gl, scene)
    try:
        sm, gb = render_shadow_map(scene), render_gbuffer(scene)
        entry["covered_pixels"] = int(gb.mask.sum())
        try:
            entry["gate"] = agreement(scene, sm, gb, gl, geom)
        except BenchmarkRefused as exc:
            entry["refused"] = str(exc)
            return
        del sm, gb
        entry["times"] = time_scene(scene, gl, geom, repeats, warmup)
    finally:
        geom.release()


def memory_worker(spec: dict) -> dict:
    """Peak RSS of shadowlab alone rendering one scene (light, G-buffer, every technique)."""

    scene = build_scene(spec["scene"], spec["quick"], spec.get("models"))
    scene.triangles()
    baseline = rss_bytes()
    sm = render_shadow_map(scene)
    gb = render_gbuffer(scene)
    for technique, params in TECHNIQUE_CASES.values():
        visibility(gb, sm, technique, **params)
    cam = scene.camera
    return {"scene": spec["scene"], "baseline_rss_bytes": baseline, "peak_rss_bytes": maxrss_bytes(),
            "buffers_estimate_bytes": scene_memory_bytes(cam.width, cam.height, scene.light.resolution,
                                                         scene.light.faces)}


def worker_main(argv) -> int:
    """``--_worker KIND SPEC``: run one worker, write its JSON result to ``spec["out"]``."""
    if len(argv) != 2 or argv[0] not in WORKER_KINDS:
        print(f"{_ERROR_PREFIX}usage: --_worker {{{','.join(WORKER_KINDS)}}} SPEC.json", file=sys.stderr)
        return 2
    kind, spec_path = argv
    try:
        spec = json.loads(Path(spec_path).read_text())
        result = timing_worker(spec) if kind == "time" else memory_worker(spec)
        # Insertion order kept (scene order of the run); not sorted like results.json.
        atomic_write_bytes(Path(spec["out"]), json.dumps(result).encode())
    except ShadowlabError as exc:
        print(_ERROR_PREFIX + " ".join(str(exc).split()), file=sys.stderr)
        return 2
    return 0


def run_subprocess(kind: str, spec: dict, env_extra: dict | None = None) -> dict:
    """Run ``python -m shadowlab.peers.bench --_worker KIND SPEC`` and return its JSON result."""
    with tempfile.TemporaryDirectory(prefix="shadowlab-bench-") as tmp:
        spec_path = Path(tmp) / "spec.json"
        out_path = Path(tmp) / "result.json"
        atomic_write_bytes(spec_path, json.dumps(dict(spec, out=str(out_path))).encode())
        env = dict(os.environ, **(env_extra or {}))
        proc = subprocess.run([sys.executable, "-m", "shadowlab.peers.bench", "--_worker", kind, str(spec_path)],
                              env=env, capture_output=True, text=True)
        if proc.returncode != 0 or not out_path.is_file():
            last = proc.stderr.strip().splitlines()[-1:] or [""]
            if proc.returncode == 2 and last[0].startswith(_ERROR_PREFIX):
                raise ShadowlabError(last[0][len(_ERROR_PREFIX):])
            raise ShadowlabError(f"benchmark {kind} subprocess failed (exit {proc.returncode}):\n"
                                 + proc.stderr[-4000:])
        return json.loads(out_path.read_text())
