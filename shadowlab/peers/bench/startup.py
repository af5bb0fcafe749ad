"""Start-up benchmark: ``shadowlab demo`` in fresh processes with a cold and a warm Numba cache.

Each repeat takes a new, empty ``NUMBA_CACHE_DIR`` (a temporary folder) and runs, each in
its own ``python`` process, as a user would type them:

1. ``shadowlab demo`` -- cold: every kernel the demo needs is compiled;
2. ``shadowlab demo`` again -- warm: every kernel loads from the cache;
3. ``shadowlab demo -t pcss``, then ``-t vsm`` -- the first use of another technique (the
   passes are cached, the technique's kernels compile).

The children run with Python's default bytecode cache: ``PYTHONDONTWRITEBYTECODE`` is
removed from their environment (the machines these benchmarks ran on set it), so the first
run writes shadowlab's ``.pyc`` files and the later ones read them, as on a user's machine
(``pip install`` byte-compiles a regular install; an editable one writes them at its first
command). With the variable set, every command compiles shadowlab's ~50 modules from source
again (~0.17 s on the 2-core EPYC). ``bytecode_cache_env`` in the results says whether the
parent had it set.

Measured per run: the process's wall time (interpreter start to exit, what the user waits),
its CPU time, and the CPU seconds of each top-level Numba compile (``numba:compile``
events; CPU-bound, so comparable across a loaded machine where wall times are not). The
report gives medians over the repeats against STARTUP_TARGETS.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ...vocab.errors import ShadowlabError
from .timing import median

#: Seconds of wall time (issue 15): a cold demo, the first use of another technique, a warm demo.
STARTUP_TARGETS = {"cold_demo": 10.0, "first_technique": 3.0, "warm_demo": 1.5}
STARTUP_REPEATS, QUICK_STARTUP_REPEATS = 3, 1
#: The variable that stops Python writing .pyc files (removed for the children).
NO_BYTECODE_ENV = "PYTHONDONTWRITEBYTECODE"
#: The runs of one repeat, in order: (label, extra demo arguments, target key).
STARTUP_RUNS = (("cold demo", [], "cold_demo"), ("warm demo", [], "warm_demo"),
                ("first pcss", ["-t", "pcss"], "first_technique"), ("first vsm", ["-t", "vsm"], "first_technique"))

# The child: the shadowlab command line, with Numba's compile events timed (top level only),
# ending as the program does (shadowlab.cli.exit_process: without the interpreter's teardown,
# 0.3-0.4 s once Numba has loaded kernels).
_CHILD = r"""
import json, sys, time
from numba.core import event
compiles, depth = [], [0]
class Timer(event.Listener):
    def on_start(self, e):
        depth[0] += 1
        if depth[0] == 1:
            e.data["_t"] = (time.process_time(), time.perf_counter())
    def on_end(self, e):
        depth[0] -= 1
        if depth[0] == 0 and "_t" in e.data:
            f = e.data["dispatcher"].py_func
            compiles.append([f.__module__ + "." + f.__qualname__, time.process_time() - e.data["_t"][0],
                             time.perf_counter() - e.data["_t"][1]])
event.register("numba:compile", Timer())
from shadowlab.cli import exit_process, main
status = main(sys.argv[2:])
with open(sys.argv[1], "w") as f:
    json.dump({"status": status, "compiles": compiles, "cpu_s": time.process_time()}, f)
exit_process(status)  # as the shadowlab program ends (no interpreter teardown)
"""


def _run_demo(args: list, cache: str, out: Path, record: Path) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    env.pop(NO_BYTECODE_ENV, None)  # the default bytecode cache (module docstring)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", _CHILD, str(record), "demo", "--out", str(out)] + args, env=env,
                          capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0 or not record.is_file():
        raise ShadowlabError(f"start-up subprocess `shadowlab demo {' '.join(args)}` failed (exit "
                             f"{proc.returncode}):\n" + proc.stderr[-4000:])
    data = json.loads(record.read_text())
    record.unlink()
    compiles = data["compiles"]
    return {"wall_s": wall, "cpu_s": data["cpu_s"], "compile_cpu_s": sum(c[1] for c in compiles),
            "compile_wall_s": sum(c[2] for c in compiles), "compiles": compiles,
            "notice": [line for line in proc.stderr.splitlines() if "compiling Numba kernels" in line]}


def startup_rows(repeats: int = STARTUP_REPEATS, log=print) -> dict:
    """Every run of every repeat, and per run label the medians (see the module docstring)."""
    runs = {label: [] for label, _, _ in STARTUP_RUNS}
    for rep in range(repeats):
        with tempfile.TemporaryDirectory(prefix="shadowlab-startup-") as tmp:
            cache = os.path.join(tmp, "numba-cache")
            os.mkdir(cache)
            for label, args, _ in STARTUP_RUNS:
                runs[label].append(_run_demo(args, cache, Path(tmp) / "out", Path(tmp) / "record.json"))
                log(f"[bench] start-up {rep + 1}/{repeats}: {label} {runs[label][-1]['wall_s']:.1f} s")
    medians = {}
    for label, _, key in STARTUP_RUNS:
        values = runs[label]
        medians[label] = {"target_s": STARTUP_TARGETS[key],
                          **{k: median([v[k] for v in values]) for k in ("wall_s", "cpu_s", "compile_cpu_s")}}
        medians[label]["met"] = medians[label]["wall_s"] <= STARTUP_TARGETS[key]
        per_kernel = {}
        for v in values:
            for name, cpu, _ in v["compiles"]:
                per_kernel.setdefault(name, []).append(cpu)
        medians[label]["compile_cpu_by_kernel_s"] = {k: median(c) for k, c in
                                                    sorted(per_kernel.items(), key=lambda kv: -median(kv[1]))}
    return {"repeats": repeats, "runs": runs, "medians": medians,
            "bytecode_cache_env": {NO_BYTECODE_ENV: os.environ.get(NO_BYTECODE_ENV), "children": "removed"}}


def startup_markdown(st: dict, md_table) -> list:
    """The report's start-up section (lines of Markdown); ``md_table(header, rows)`` the
    report's table writer."""
    lines = ["## Start-up (fresh processes, empty then populated Numba cache)", "",
             f"`shadowlab demo` (1280x720, 2048^2 map, hard), each run its own process; medians of {st['repeats']} "
             f"repeat(s), each with a new empty NUMBA_CACHE_DIR. Compile CPU: the CPU seconds of the top-level "
             f"Numba compiles (comparable on a loaded machine; wall times are not). Python's default bytecode "
             f"cache: {NO_BYTECODE_ENV} removed for the runs"
             + (f" (this machine sets it to {st['bytecode_cache_env'][NO_BYTECODE_ENV]!r})"
                if (st.get("bytecode_cache_env") or {}).get(NO_BYTECODE_ENV) else "") + ".", ""]
    rows = []
    for label, m in st["medians"].items():
        rows.append([label, f"{m['wall_s']:.2f} s", f"{m['cpu_s']:.2f} s", f"{m['compile_cpu_s']:.2f} s",
                     f"<= {m['target_s']:g} s", "met" if m["met"] else "missed"])
    lines += md_table(["run", "wall", "CPU", "compile CPU", "target (wall)", ""], rows) + [""]
    for label, m in st["medians"].items():
        top = list(m["compile_cpu_by_kernel_s"].items())[:6]
        if top:
            lines.append(f"* {label}, compile CPU by kernel: " + ", ".join(
                f"{name.replace('shadowlab.', '')} {s:.2f} s" for name, s in top))
    return lines + [""]


def startup_summary_lines(st: dict) -> list:
    return [f"  start-up {label}: {m['wall_s']:.2f} s wall (target <= {m['target_s']:g} s: "
            f"{'met' if m['met'] else 'missed'}), compile CPU {m['compile_cpu_s']:.2f} s"
            for label, m in st["medians"].items()]
