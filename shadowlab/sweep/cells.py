"""What a worker runs: one reference, or one group of cells (every technique setting of a variation).

Both functions are pure functions of their arguments (the base scene and a job from
:mod:`shadowlab.sweep.plan`), so a cell gives bit-identical metrics in any worker, process
or thread count; only the timing and ``worker`` columns differ between runs.

A cell is measured exactly as ``shadowlab compare`` measures a run
(:func:`shadowlab.measure.report.run_compare`): hard techniques against the hard reference
(one ray to the light centre), soft ones against the soft reference (``samples`` rays),
:func:`shadowlab.measure.metrics.compare` against that reference (with the penumbra
profile line :func:`~shadowlab.measure.metrics.auto_profile_line` finds on the soft
reference), the MAE / acne / leak against the other reference, and the contact gap of
:func:`~shadowlab.measure.metrics.contact_setup`'s automatic edge.
"""
from __future__ import annotations

import os
import socket
import time
import warnings

import numba

from ..vocab.constants import HARD_TECHNIQUES, __version__
from ..vocab.errors import ShadowlabError
from ..core.buffers import render_gbuffer
from ..core.cascaded import render_light
from ..core.techniques import visibility
from ..measure import metrics
from ..measure.raytrace import RayCaster
from ..measure.reference import reference_visibility
from ..warmup import warmup
from .plan import apply_variation

_STATE = {"warm": False}
#: The columns every cell's row has besides the metrics (whose names come from metrics.compare).
CELL_COLUMNS = ("cell", "technique", "setting", "is_default", "reference", "error", "warnings")
TIMING_COLUMNS = ("visibility_s", "metrics_s", "light_pass_s", "camera_pass_s", "reference_s")
#: Columns that differ between two runs of the same cell (timings and where it ran).
RUN_COLUMNS = TIMING_COLUMNS + ("worker", "finished_utc")


def one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _warm() -> None:
    """Load every kernel once per process, so no cell's or reference's time includes JIT loading."""
    if not _STATE["warm"]:
        warmup()
        _STATE["warm"] = True


def compute_reference(scene, job) -> dict:
    """The hard and soft references of a :class:`~shadowlab.sweep.plan.RefJob` and its profile line."""
    _warm()
    sc = apply_variation(scene, job.variation)
    t0 = time.perf_counter()
    gb = render_gbuffer(sc)
    caster = RayCaster(sc.triangles(), threads=numba.get_num_threads())
    hard_stats, soft_stats = {}, {}
    hard = reference_visibility(sc, gb, samples=1, seed=job.seed, stats=hard_stats, caster=caster)
    soft = reference_visibility(sc, gb, samples=job.samples, seed=job.seed, stats=soft_stats, caster=caster)
    line = metrics.auto_profile_line(soft, gb)
    return {"key": job.key, "hard": hard, "soft": soft, "line": line, "seconds": time.perf_counter() - t0,
            "rays": int(hard_stats.get("rays", 0) + soft_stats.get("rays", 0)), "worker": worker_name()}


def cell_columns(cell) -> dict:
    return {"cell": cell.key, "technique": cell.technique, "setting": cell.setting, "is_default": cell.is_default,
            **{f"param_{k}": v for k, v in cell.params.items()}}


def _flat(prefix, m) -> dict:
    """The scalar entries of a metrics dict (None = undefined), and acne by n.l as columns."""
    out = {}
    for key, value in m.items():
        if value is None or isinstance(value, (bool, int, float)):
            out[prefix + key] = value
        elif key == "acne_by_ndotl":
            for b in value:
                out[f"{prefix}acne_ndotl_{round(100 * b['ndotl_lo'])}_{round(100 * b['ndotl_hi'])}"] = b["acne"]
    return out


def measure_cell(cell, gb, sm, refs, line, contact_kwargs) -> dict:
    """Run one cell's technique and measure it (the metric and timing columns of its row)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        t0 = time.perf_counter()
        vis = visibility(gb, sm, cell.technique, **cell.params)
        seconds = time.perf_counter() - t0
    primary = "hard" if cell.technique in HARD_TECHNIQUES else "soft"
    other = "soft" if primary == "hard" else "hard"
    t0 = time.perf_counter()
    m = metrics.compare(vis, refs[primary], gb, sm, line=line)
    m_other = metrics.compare(vis, refs[other], gb, sm)
    gap = metrics.contact_gap(vis, refs[primary], gb, sm=sm, **contact_kwargs) if contact_kwargs else {}
    row = {"reference": primary, **_flat("", m),
           "other_mae": m_other["mae"], "other_acne": m_other["acne"], "other_leak": m_other["leak"],
           "gap_world": gap.get("gap_world"), "gap_texels": gap.get("gap_texels"),
           "gap_never_shadowed": gap.get("never_shadowed"), "gap_foot_visible": gap.get("foot_visible"),
           "visibility_s": seconds, "metrics_s": time.perf_counter() - t0,
           "warnings": "; ".join(sorted({str(w.message) for w in caught})) or None}
    return row


def _finish(row: dict) -> dict:
    row["finished_utc"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    return row


def error_rows(job, message: str, extra=None) -> list:
    """Rows for every cell of a group that could not run (its passes or its reference failed)."""
    common = {**job.columns, "shadowlab_version": __version__, "worker": None, **(extra or {})}
    return [_finish({**common, **cell_columns(c), "error": message}) for c in job.cells]


def run_group(scene, job, ref) -> list:
    """Render one variation's shadow map and G-buffer, then run and measure every cell of ``job``.

    ``ref`` is :func:`compute_reference`'s result for ``job.ref_key``. A cell that raises
    gets its error in the ``error`` column and the others go on; an error of the passes
    raises (the caller records it for every cell of the group).
    """
    _warm()
    sc = apply_variation(scene, job.variation)
    t0 = time.perf_counter()
    sm = render_light(sc)  # every cascade when the light has them
    t1 = time.perf_counter()
    gb = render_gbuffer(sc)
    t2 = time.perf_counter()
    refs = {"hard": ref["hard"], "soft": ref["soft"]}
    if refs["hard"].shape != gb.mask.shape:
        raise ShadowlabError(f"reference {refs['hard'].shape} does not match the G-buffer {gb.mask.shape}")
    try:
        contact_kwargs, _ = metrics.contact_setup(sc, gb)
    except ShadowlabError:
        contact_kwargs = None
    common = {**job.columns, "shadowlab_version": __version__, "light_pass_s": t1 - t0, "camera_pass_s": t2 - t1,
              "reference_s": ref["seconds"], "worker": worker_name()}
    rows = []
    for cell in job.cells:
        row = {**common, **cell_columns(cell), "error": None}
        try:
            row.update(measure_cell(cell, gb, sm, refs, ref["line"], contact_kwargs))
        except Exception as exc:  # noqa: BLE001 - a cell that raises is recorded, the sweep goes on
            row["error"] = one_line(exc)
        rows.append(_finish(row))
    return rows
