"""Running a sweep: in this process, on a local Dask cluster, or on a real one.

:func:`sweep` checks the SPEC and plans every cell (nothing is started or written before
that succeeds), opens the folder, skips the cells already in its table, and runs the rest:

* ``workers=0``: in this process, one reference after the other, each followed by its groups;
* else on Dask distributed: ``client`` if given, else a client of ``scheduler`` (an address
  such as ``tcp://host:8786``), else a :class:`distributed.LocalCluster` of ``workers``
  processes, each running one task at a time with ``threads`` Numba threads
  (``NUMBA_NUM_THREADS``). Every task also sets its Numba thread count
  (``numba.set_num_threads``, thread-local): ``threads`` on a local cluster, else the
  worker's ``NUMBA_NUM_THREADS`` divided by its task threads (``dask worker --nthreads``).

On Dask every reference is one task and every group (a variation with all its cells) one
task that depends on its reference's future, so a reference is traced once per sweep and
shared by every resolution of its view, and each group renders its shadow map and
G-buffer once for all its techniques. Groups have the higher priority, so results stream
in as soon as the first reference is done. The client writes each finished group's rows
as a part file; a worker that dies takes only its running tasks with it, which the
scheduler runs again elsewhere (its lineage recomputes a lost reference), and each group's
rows are written once, when its future completes. A task that raises (or is killed on too
many workers) is recorded as an error of each of its cells.
"""
from __future__ import annotations

import importlib.util
import logging
import os
import signal
import threading
import time
from pathlib import Path

from ..vocab.constants import __version__
from ..vocab.errors import DependencyError, ParameterError
from ..core.files import save_json
from ..core.guards import check_out_path
from .cells import compute_reference, error_rows, one_line, run_group
from .plan import make_plan
from .spec import Spec, load_spec, spec_from_dict
from .table import INFO, Table, pandas

DEFAULT_WORKERS = 2
#: Seconds to wait for a remote scheduler to answer.
CONNECT_TIMEOUT_S = 10


def as_spec(spec) -> Spec:
    """A :class:`Spec` from a SPEC file path, a parsed document (dict) or a Spec."""
    if isinstance(spec, Spec):
        return spec
    if isinstance(spec, dict):
        return spec_from_dict(spec, source="<spec>", base_dir=Path.cwd())
    return load_spec(spec)


def _distributed():
    try:
        import distributed
    except ImportError:
        raise DependencyError("running on Dask needs the 'sweep' extra (distributed is missing): "
                              "pip install 'shadowlab[sweep]' (or --workers 0 to run in this process)") from None
    return distributed


def connect(scheduler: str, echo=print):
    """A client of the Dask scheduler at ``scheduler``; ParameterError if it does not answer."""
    distributed = _distributed()
    echo(f"connecting to the Dask scheduler at {scheduler} (waiting up to {CONNECT_TIMEOUT_S} s) ...")
    try:
        return distributed.Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S}s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise ParameterError(f"--scheduler {scheduler}: cannot connect to a Dask scheduler: {one_line(exc)}") from None


def _identity(value):
    """A task returning its argument: data in the task graph, so a lost copy is recomputed."""
    return value


def _on_worker(fn, numba_threads, *args):
    """Run ``fn(*args)`` in a Dask worker with ``numba_threads`` Numba threads (thread-local;
    None = the worker's NUMBA_NUM_THREADS divided among its task threads)."""
    import numba
    from distributed import get_worker

    n = numba_threads or numba.config.NUMBA_NUM_THREADS // max(1, get_worker().state.nthreads)
    numba.set_num_threads(max(1, min(int(n), numba.config.NUMBA_NUM_THREADS)))
    return fn(*args)


def _worker_version():
    return __version__


class _Progress:
    """The progress bar (tqdm: cells done / total, rate and ETA) and the run's counters."""

    def __init__(self, total, refs, enabled):
        self.counts = {"cells": 0, "errors": 0, "references_computed": 0, "references_cached": 0}
        self.refs = refs
        self.bar = None
        if enabled:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=total, unit="cell", desc="sweep", smoothing=0.05, dynamic_ncols=True)

    def reference(self, cached=False):
        self.counts["references_cached" if cached else "references_computed"] += 1
        if self.bar is not None:
            done = self.counts["references_computed"] + self.counts["references_cached"]
            self.bar.set_postfix_str(f"references {done}/{self.refs}, errors {self.counts['errors']}")

    def cells(self, rows):
        self.counts["cells"] += len(rows)
        self.counts["errors"] += sum(1 for r in rows if r.get("error"))
        if self.bar is not None:
            self.bar.update(len(rows))
            done = self.counts["references_computed"] + self.counts["references_cached"]
            self.bar.set_postfix_str(f"references {done}/{self.refs}, errors {self.counts['errors']}", refresh=False)

    def close(self):
        if self.bar is not None:
            self.bar.close()


def _finish_group(table, progress, rows):
    table.write_part(rows)
    progress.cells(rows)
    if table.merge_due():
        table.merge()


def run_inprocess(plan, table, cached, progress) -> None:
    """Every reference then its groups, in this process."""
    by_ref = {}
    for g in plan.groups:
        by_ref.setdefault(g.ref_key, []).append(g)
    for key, job in plan.refs.items():
        ref, failure = cached.get(key), None
        if ref is not None:
            progress.reference(cached=True)
        else:
            try:
                ref = compute_reference(plan.scenes[job.scene], job)
                table.save_reference(ref)
                progress.reference()
            except Exception as exc:  # noqa: BLE001 - recorded for every cell that needed it
                failure = f"reference: {one_line(exc)}"
        for g in by_ref[key]:
            if failure is not None:
                rows = error_rows(g, failure)
            else:
                try:
                    rows = run_group(plan.scenes[g.scene], g, ref)
                except Exception as exc:  # noqa: BLE001
                    rows = error_rows(g, one_line(exc))
            _finish_group(table, progress, rows)


def _future_error(fut) -> str:
    if fut.status == "error":
        return one_line(fut.exception())
    return f"task {fut.status} (its worker or the scheduler went away)"


def run_dask(plan, table, cached, progress, client, echo, numba_threads=None) -> None:
    """Submit every reference and group to ``client`` and write each group's rows as it finishes."""
    distributed = _distributed()
    if not client.scheduler_info().get("workers"):
        echo("waiting for a Dask worker to join the scheduler ...")
        client.wait_for_workers(1)
    versions = set(client.run(_worker_version).values())
    if versions - {__version__}:
        raise ParameterError(f"the Dask workers run shadowlab {', '.join(sorted(versions))}, this client "
                             f"{__version__}: install the same version everywhere")
    run = table.run_id
    needed = {g.scene for g in plan.groups}
    scenes = {i: client.submit(_identity, plan.scenes[i], key=f"sweep-scene-{i}-{run}") for i in needed}
    refs, traced = {}, []
    for key, job in plan.refs.items():
        if key in cached:
            refs[key] = client.submit(_identity, cached[key], key=f"sweep-refcache-{key}-{run}")
            progress.reference(cached=True)
        else:
            refs[key] = client.submit(_on_worker, compute_reference, numba_threads, scenes[job.scene], job,
                                      key=f"sweep-ref-{key}-{run}")
            traced.append(refs[key])
    groups = {}
    for g in plan.groups:
        fut = client.submit(_on_worker, run_group, numba_threads, scenes[g.scene], g, refs[g.ref_key],
                            key=f"sweep-cells-{g.key}-{run}", priority=1)
        groups[fut.key] = (g, fut)
    traced_keys = {f.key for f in traced}
    # The groups hold what they need on the scheduler: the client lets go of the rest, so a
    # reference leaves the workers' memory once its groups are done.
    for fut in list(scenes.values()) + [f for f in refs.values() if f.key not in traced_keys]:
        fut.release()
    try:
        for fut in distributed.as_completed(traced + [f for _, f in groups.values()]):
            if fut.key in traced_keys:
                if fut.status == "finished":
                    table.save_reference(fut.result())
                    progress.reference()
                fut.release()
                continue  # a failed reference shows in the groups that need it
            g, _ = groups.pop(fut.key)
            rows = fut.result() if fut.status == "finished" else error_rows(g, _future_error(fut))
            _finish_group(table, progress, rows)
            fut.release()
    finally:
        if groups:  # interrupted: stop what is still queued or running (best effort)
            try:
                client.cancel([f for _, f in groups.values()])
            except Exception:  # noqa: BLE001 - the interruption is what the caller must see
                pass


#: Environment variables of the local workers' processes (set before they start; None = unset).
#: distributed's default MALLOC_TRIM_THRESHOLD_=65536 makes glibc return and re-fault memory on
#: every cell's large temporaries: about a third of the workers' time went to the kernel.
def worker_environ(threads: int) -> dict:
    return {"NUMBA_NUM_THREADS": str(threads), "MALLOC_TRIM_THRESHOLD_": None}


class _LocalCluster:
    """A :class:`distributed.LocalCluster` of single-task worker processes, and its client.

    The workers' environment goes through distributed's ``nanny.pre-spawn-environ``, which
    the nanny writes into *this* process's ``os.environ`` before each spawn; :meth:`close`
    puts those variables back as they were.
    """

    def __init__(self, workers, threads, echo):
        import dask

        distributed = _distributed()
        env = worker_environ(threads)
        self.saved = {k: os.environ.get(k) for k in env}
        dashboard = importlib.util.find_spec("bokeh") is not None
        echo(f"starting a local Dask cluster: {workers} worker process{'es' if workers > 1 else ''}, "
             f"{threads} Numba thread{'s' if threads > 1 else ''} each ...")
        # Workers start with SIGINT ignored (inherited through exec), so Ctrl-C, which the
        # terminal sends to the whole process group, reaches only this process: it stops
        # the sweep, keeps the table and shuts the cluster down.
        main = threading.current_thread() is threading.main_thread()
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
        try:
            with dask.config.set({f"distributed.nanny.pre-spawn-environ.{k}": v for k, v in env.items()}):
                self.cluster = distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                                        dashboard_address=":8787" if dashboard else None,
                                                        silence_logs=logging.ERROR)
        finally:
            if main:
                signal.signal(signal.SIGINT, previous)
        self.client = distributed.Client(self.cluster)
        self._restore()

    def _restore(self):
        for k, v in self.saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v

    def close(self):
        try:
            self.client.close()
            self.cluster.close()
        finally:
            self._restore()


def sweep(spec, out, *, client=None, scheduler: str | None = None, workers: int = DEFAULT_WORKERS,
          threads: int = 1, progress: bool = True, retry_errors: bool = False, prune: bool = False, echo=print):
    """Run every cell of ``spec`` not yet in ``out``'s table; returns the SPEC's rows (a pandas DataFrame).

    Args:
        spec: a SPEC file (docs/sweeps.md), its parsed document (dict) or a :class:`Spec`.
        out: the sweep folder (results.parquet, results.csv, parts/, references/, sweep.json).
        client: a ``distributed.Client`` to run on; scheduler: the address of a Dask scheduler;
        workers: local worker processes when neither is given (0 = in this process, no Dask);
        threads: Numba threads of each local worker (NUMBA_NUM_THREADS; a worker runs one task
        at a time, so workers x threads should not exceed the cores).
        progress: show the progress bar; retry_errors: run again the cells recorded with an
        error; prune: drop the table's cells that are not in this SPEC; echo: status lines.
    The DataFrame's ``attrs`` hold the counts (``computed``, ``skipped``, ``errors``, ...).
    """
    spec = as_spec(spec)
    if workers < 0 or threads < 1:
        raise ParameterError(f"workers must be >= 0 and threads >= 1, got {workers} and {threads}")
    plan = make_plan(spec)
    out = check_out_path(out)
    pandas()
    dask = client is not None or scheduler is not None or workers > 0
    if dask:
        _distributed()
    if scheduler is not None and client is None:
        client = connect(scheduler, echo)
    started = time.perf_counter()
    with Table(out) as table:
        df = table.read()
        done = table.done_keys(df, retry_errors) & plan.cell_keys()
        todo = plan.pending(done)
        cached = {k: r for k in todo.refs if (r := table.load_reference(k)) is not None}
        echo(f"sweep '{spec.name}': {plan.cells} cells in {len(plan.groups)} variations, {len(plan.refs)} references; "
             f"{len(done)} already in {out}, {todo.cells} to run")
        bar = _Progress(0, 0, False)
        info = {"startup_seconds": 0.0, "compute_seconds": 0.0, "where": "in this process"}
        own = None
        try:
            if todo.cells and dask:
                t0 = time.perf_counter()
                if client is None:
                    own = _LocalCluster(workers, threads, echo)
                    client = own.client
                if client.scheduler_info().get("services", {}).get("dashboard"):
                    echo(f"Dask dashboard: {client.dashboard_link}")
                info.update(startup_seconds=time.perf_counter() - t0, where=client.scheduler.address,
                            workers=len(client.scheduler_info().get("workers", {})))
            bar = _Progress(todo.cells, len(todo.refs), progress and todo.cells > 0)
            t0 = time.perf_counter()
            if todo.cells:
                if dask:
                    run_dask(todo, table, cached, bar, client, echo, threads if own else None)
                else:
                    run_inprocess(todo, table, cached, bar)
            info["compute_seconds"] = time.perf_counter() - t0
        finally:
            bar.close()
            try:  # the table first: it must survive whatever the cluster's shutdown does
                merged = table.merge(keep=plan.cell_keys() if prune else None)
            finally:
                if own is not None:
                    own.close()
        counts = bar.counts
        minutes = info["compute_seconds"] / 60
        summary = {"spec": spec.source, "spec_digest": spec.text_digest, "name": spec.name,
                   "shadowlab_version": __version__, "cells": plan.cells, "skipped": len(done),
                   "computed": counts["cells"], "errors": counts["errors"],
                   "references": len(plan.refs), "references_computed": counts["references_computed"],
                   "references_cached": counts["references_cached"],
                   "cells_per_minute": counts["cells"] / minutes if counts["cells"] and minutes > 0 else None,
                   "seconds": time.perf_counter() - started, **info}
        save_json(out / INFO, summary)
    rows = merged[merged["cell"].isin(plan.cell_keys())].reset_index(drop=True) if merged is not None \
        else pandas().DataFrame()
    rows.attrs.update({k: summary[k] for k in ("cells", "skipped", "computed", "errors", "references_computed",
                                                 "references_cached", "cells_per_minute")})
    if counts["cells"]:
        rate = summary["cells_per_minute"]
        echo(f"sweep: {counts['cells']} cells in {info['compute_seconds']:.1f} s"
             + (f" ({rate:.0f} cells/min)" if rate else "") + f", {counts['errors']} with errors, "
             f"{counts['references_computed']} references traced -> {out / 'results.parquet'}")
    return rows
