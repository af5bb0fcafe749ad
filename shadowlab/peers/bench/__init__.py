"""Benchmarks: shadowlab against Mesa llvmpipe (a real GL rasterizer) on the same scenes.

Run ``python -m benchmarks`` (from the repository), ``python -m shadowlab.peers.bench`` or
``shadowlab bench``; see benchmarks/README.md. What is measured (all times wall-clock
seconds, medians):

* Per scene and per thread count (1 and 2): the light pass, the camera G-buffer pass and
  the visibility techniques (hard, bias, PCF 5x5, PCSS 32 blocker + 64 filter taps) by
  shadowlab (``render_shadow_map``, ``render_gbuffer``, ``visibility``) and by the
  llvmpipe implementation of the same passes (:mod:`shadowlab.peers.llvmpipe_shadows`).
  Each GL section is a draw bracketed by ``ctx.finish()`` (no upload or read-back);
  shadowlab's is the public function call (allocation included). A and B alternate
  (A B A B) within one process, after ``WARMUP_ROUNDS`` untimed rounds (JIT compilation on
  both sides), ``REPEATS`` timed rounds.
  "kernel" compares ``visibility()`` with GL's full-screen deferred pass over a G-buffer;
  "camera+technique" compares ``render_gbuffer`` + ``visibility`` with GL's one forward
  camera draw whose fragment shader does the lookup.
* Thread counts: Numba's ``numba.set_num_threads(n)`` and Mesa's ``LP_NUM_THREADS=n``;
  llvmpipe reads the variable when the driver is loaded, so each thread count runs in
  its own worker subprocess.
* A correctness gate before any timing: both renderers' light maps and camera depth
  buffers (coverage and depth) and visibility (hard, PCF) must agree; otherwise the
  scene is refused (:class:`BenchmarkRefused`) and nothing is timed.
* Throughput (triangles/s, pixels/s), ns per pixel per technique, reference ray-tracing
  rays/s, start-up (``shadowlab demo`` in fresh processes with a cold -- empty
  ``NUMBA_CACHE_DIR`` -- and a warm cache, first pcss and vsm; :mod:`.startup`), peak memory (``ru_maxrss`` of dedicated subprocesses: tracemalloc does
  not see Numba or GL allocations) and scaling sweeps (triangle count, resolution).

Output: ``results.json``, ``results.md`` and ``scaling.png`` in the chosen folder (written
as one set, shadowlab.core.files), and a short summary on stdout.

Modules: :mod:`.scenes` (the scenes, sphere grids, the models folder), :mod:`.timing`
(gate, interleaved rounds, sweeps), :mod:`.workers` (subprocesses: timing, memory, first
call), :mod:`.report` (summary, Markdown, plot); this one is the command line.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from ...core.guards import check_out_path
from ...vocab.errors import ShadowlabError
from ..gl import require_moderngl
from .report import RESULTS_JSON, machine_info, write_outputs
from .scenes import MODELS_ENV, SCENE_NAMES, MissingModel, build_scene, check_models, resolve_models_dir
from .timing import QUICK_REPEATS, REPEATS, TECHNIQUE_CASES, WARMUP_ROUNDS, BenchmarkRefused
from .startup import QUICK_STARTUP_REPEATS, STARTUP_REPEATS, startup_rows
from .workers import run_subprocess, worker_main

__all__ = ["add_arguments", "run_from_args", "main", "run", "write_report", "THREAD_COUNTS",
           # the names a caller of the harness needs most, from the modules that define them
           "BenchmarkRefused", "MissingModel", "SCENE_NAMES", "TECHNIQUE_CASES", "build_scene"]

THREAD_COUNTS = (1, 2)


def run(out_dir, quick: bool = False, scenes=SCENE_NAMES, threads=THREAD_COUNTS, repeats=None,
        warmup: int = WARMUP_ROUNDS, sweep: bool = True, first: bool = True, memory: bool = True,
        reference: bool = True, models=None, log=print, startup_repeats=None, startup_only: bool = False,
        reference_only: bool = False) -> dict:
    """Run the whole benchmark; writes results.json, results.md (and scaling.png) into ``out_dir``.

    ``models``: the folder with the scenes' model files (default
    :func:`.scenes.default_models_dir`). ``first``: the start-up runs (:mod:`.startup`,
    ``startup_repeats`` repeats); ``startup_only``: those alone (no GL, no scenes);
    ``reference_only``: the reference rows alone (:mod:`.reference`, at the largest of
    ``threads``; no GL).
    """
    if startup_only:
        scenes, threads, memory, first = (), (), False, True
    elif reference_only:
        scenes, threads, memory, first, sweep, reference = (), (max(threads),), False, False, False, True
    else:
        require_moderngl()  # one line now, not a worker's traceback later
    models_dir = resolve_models_dir(models)
    check_models(scenes, models_dir)
    models_arg = str(models_dir) if models_dir else None
    out = check_out_path(out_dir)  # created when the results are written
    repeats = repeats if repeats is not None else (QUICK_REPEATS if quick else REPEATS)
    results = {"date": time.strftime("%Y-%m-%d %H:%M"), "quick": quick, "repeats": repeats, "warmup": warmup,
               "threads": list(threads), "machine": machine_info(), "runs": {}, "load": {"start": _load()}}
    t_start = time.perf_counter()
    for n in threads:
        log(f"[bench] scenes at {n} thread(s) ...")
        spec = {"threads": n, "scenes": list(scenes), "quick": quick, "repeats": repeats, "warmup": warmup,
                "models": models_arg, "sweep": sweep and n == max(threads),
                "reference": reference and n == max(threads)}
        run_result = run_subprocess("time", spec, {"LP_NUM_THREADS": str(n)})
        results["runs"][str(n)] = run_result
        results["renderer"] = run_result.get("renderer")
        if "sweep" in run_result:
            results["sweep"] = run_result.pop("sweep")
        if "reference" in run_result:
            results["reference"] = run_result.pop("reference")
    if memory:
        log("[bench] peak memory ...")
        results["memory"] = []
        for name in scenes:
            try:
                results["memory"].append(run_subprocess("memory", {"scene": name, "quick": quick,
                                                                   "models": models_arg}))
            except ShadowlabError as exc:
                log(f"[bench] memory of {name} skipped: {str(exc).splitlines()[0]}")
    if first:
        log("[bench] start-up: shadowlab demo with a cold, then a warm Numba cache ...")
        n = startup_repeats if startup_repeats is not None else (QUICK_STARTUP_REPEATS if quick else STARTUP_REPEATS)
        results["startup"] = startup_rows(n, log=log)
    results["elapsed_s"] = time.perf_counter() - t_start
    results["load"]["end"] = _load()
    write_outputs(out, results)
    return results


def write_report(out_dir) -> dict:
    """Rewrite results.md, scaling.png and the summary of an existing results.json."""

    out = Path(out_dir)
    try:
        results = json.loads((out / RESULTS_JSON).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ShadowlabError(f"cannot read {out / RESULTS_JSON}: {exc}") from None
    if not isinstance(results, dict):
        raise ShadowlabError(f"{out / RESULTS_JSON}: not a shadowlab bench results.json (not an object)")
    try:
        write_outputs(out, results)
    except (KeyError, TypeError, ValueError, AttributeError, IndexError) as exc:
        # A malformed file fails while the report is computed, before anything is written.
        raise ShadowlabError(f"{out / RESULTS_JSON}: not a shadowlab bench results.json "
                             f"({type(exc).__name__}: {exc})") from None
    return results


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The benchmark's options (``python -m benchmarks`` and ``shadowlab bench``)."""
    p.add_argument("--out", "-o", default="bench-results", help="output folder (default: bench-results)")
    p.add_argument("--quick", action="store_true", help="tiny scenes and sweeps, 1 round (for tests)")
    p.add_argument("--scenes", default=",".join(SCENE_NAMES), help=f"comma-separated ({','.join(SCENE_NAMES)})")
    p.add_argument("--threads", default=",".join(map(str, THREAD_COUNTS)), help="comma-separated thread counts")
    p.add_argument("--repeats", type=int, help=f"timed rounds (default {REPEATS}, quick {QUICK_REPEATS})")
    p.add_argument("--warmup", type=int, default=WARMUP_ROUNDS, help="untimed warm-up rounds")
    p.add_argument("--report-only", action="store_true", help="only rewrite results.md/scaling.png from "
                   "the results.json in --out (no measurements)")
    p.add_argument("--models", metavar="DIR",
                   help=f"folder with stanford-bunny.obj (default: ${MODELS_ENV} if set, else ../shared/models "
                        "from the current directory or from the source checkout, whichever exists)")
    p.add_argument("--startup-repeats", type=int, help=f"repeats of the start-up runs (default {STARTUP_REPEATS}, "
                   f"quick {QUICK_STARTUP_REPEATS})")
    p.add_argument("--startup-only", action="store_true", help="only the start-up runs (cold and warm "
                   "`shadowlab demo`, first pcss and vsm; no GL needed)")
    p.add_argument("--reference-only", action="store_true", help="only the reference rows (shadowlab's "
                   "ray-traced reference against Embree alone, at the largest --threads; no GL needed)")
    for flag, what in (("sweep", "scaling sweeps"), ("first-call", "start-up runs (cold and warm demo)"),
                       ("memory", "peak-memory subprocesses"), ("reference", "reference rays/s")):
        p.add_argument(f"--no-{flag}", action="store_true", help=f"skip the {what}")


def run_from_args(args) -> int:
    """Run what ``add_arguments``' options ask for; ShadowlabError on bad values."""
    if args.report_only:
        write_report(args.out)
        return 0
    scenes = [s for s in args.scenes.split(",") if s]
    for s in scenes:
        if s not in SCENE_NAMES:
            raise ShadowlabError(f"unknown scene {s!r}; choose from {', '.join(SCENE_NAMES)}")
    try:
        threads = [int(t) for t in args.threads.split(",") if t]
    except ValueError:
        raise ShadowlabError(f"--threads must be comma-separated integers, got {args.threads!r}") from None
    if not threads or any(t < 1 or t > (os.cpu_count() or 1) for t in threads):
        raise ShadowlabError(f"--threads must be in [1, {os.cpu_count()}], got {args.threads!r}")
    if args.repeats is not None and args.repeats < 1:
        raise ShadowlabError("--repeats must be >= 1")
    if args.warmup < 0:
        raise ShadowlabError("--warmup must be >= 0")
    if args.startup_repeats is not None and args.startup_repeats < 1:
        raise ShadowlabError("--startup-repeats must be >= 1")
    if args.startup_only and args.no_first_call:
        raise ShadowlabError("--startup-only and --no-first-call exclude each other")
    if args.reference_only and (args.startup_only or args.no_reference):
        raise ShadowlabError("--reference-only excludes --startup-only and --no-reference")
    if args.models and not Path(args.models).expanduser().is_dir():
        raise ShadowlabError(f"--models {args.models}: not a folder")
    run(args.out, quick=args.quick, scenes=scenes, threads=threads, repeats=args.repeats, warmup=args.warmup,
        sweep=not args.no_sweep, first=not args.no_first_call, memory=not args.no_memory,
        reference=not args.no_reference, models=args.models, startup_repeats=args.startup_repeats,
        startup_only=args.startup_only, reference_only=args.reference_only)
    return 0


def _load():
    """The 1-minute load average (other jobs on the machine make the times noisy), or None."""
    try:
        return round(os.getloadavg()[0], 2)
    except OSError:
        return None


def main(argv=None) -> int:
    """``python -m benchmarks`` / ``python -m shadowlab.peers.bench``; exit status 2 on errors."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--_worker"]:
        return worker_main(argv[1:])
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description="shadowlab vs llvmpipe benchmarks")
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run_from_args(args)
    except ShadowlabError as exc:
        print(f"shadowlab bench: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
