"""``shadowlab tune``: the best parameter setting per technique, and ``summary.md`` with plots.

A *setting* is one technique's full parameter set (the table's ``setting`` column). For
each setting, the objective (:mod:`shadowlab.sweep.objective`) is averaged over the
setting's cells: every view and variation of the SPEC, or of each group of ``by`` columns.
Only the settings measured on as many cells as the most complete setting of the technique
are ranked (a setting that failed on some views cannot win); lower is better. The default
is the technique's defaults (with the scene file's parameters), ``is_default`` in the
table: its objective over the same cells, and how much worse it is than the best.

Files written into the sweep folder: ``best.csv`` (one row per technique, or per ``by``
group and technique), ``settings.csv`` (every setting's mean objective, time and cell
count), ``summary.md``, ``pareto.png`` (objective against the technique's time per
setting, the Pareto front drawn) and ``param_<technique>.png`` (objective against each
swept parameter, one line per variation: for each value the best setting with that value).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..vocab.errors import ParameterError, closest
from ..vocab.params import TECHNIQUE_PARAMS
from ..core.files import atomic_write_bytes
from ..measure.plots import _placeholder, pyplot, save_figure
from .execute import as_spec, sweep
from .objective import KNOWN_COLUMNS, parse_objective
from .table import pandas

#: The columns ``by`` may name (``light_position`` is "x,y,z", ``image`` is "WxH").
BY_COLUMNS = ("scene", "view", "light_position", "light_size", "resolution", "image")
#: Variation dimensions that get their own line in the parameter plots (views are averaged).
LINE_COLUMNS = ("scene", "light_position", "light_size", "resolution", "image")


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _with_derived(df):
    df = df.copy()
    df["light_position"] = [f"{x:g},{y:g},{z:g}" for x, y, z in zip(df["light_x"], df["light_y"], df["light_z"])]
    df["image"] = [f"{w}x{h}" for w, h in zip(df["image_width"], df["image_height"])]
    return df


def check_by(by) -> list:
    by = [b.strip() for b in (by or ()) if b.strip()]
    for b in by:
        if b not in BY_COLUMNS:
            raise ParameterError(f"--by: unknown column '{b}'{closest(b, BY_COLUMNS)}; choose from {', '.join(BY_COLUMNS)}")
    return by


def objective_columns(spec) -> list:
    """Every name an objective of ``spec`` may use: metrics, timings, variations, numeric parameters."""
    params = {f"param_{k}" for run in spec.runs for k, p in TECHNIQUE_PARAMS[run.technique].items()
              if p.choices is None and not p.boolean}
    return list(KNOWN_COLUMNS) + sorted(params)


def changes(setting: str, default: dict | None) -> str:
    """The parameters of ``setting`` (JSON) that differ from ``default``, as 'k=v, ...'."""
    params = json.loads(setting)
    diff = [f"{k}={_fmt(v)}" for k, v in params.items() if default is None or default.get(k) != v]
    return ", ".join(diff) if diff else "(the default)"


def settings_table(ok, by):
    """Mean objective, time and cell count of every (by..., technique, setting)."""
    keys = list(by) + ["technique", "setting"]
    agg = ok.groupby(keys, sort=False).agg(objective=("objective", "mean"), cells=("cell", "size"),
                                           time_ms=("time_ms", "mean"), is_default=("is_default", "any"))
    return agg.reset_index()


def best_table(ok, by):
    """One row per (by..., technique): the best setting and the default's objective."""
    pd = pandas()
    settings = settings_table(ok, by)
    rows = []
    for key, grp in settings.groupby(list(by) + ["technique"], sort=False):
        key = key if isinstance(key, tuple) else (key,)
        technique = key[-1]
        full = grp[grp["cells"] == grp["cells"].max()].dropna(subset=["objective"])
        # Lowest objective first; on a tie the default wins (no change recommended for nothing).
        ranked = full.assign(_other=~full["is_default"]).sort_values(["objective", "_other"], kind="stable")
        sel = ok["technique"] == technique
        for b, v in zip(by, key[:-1]):
            sel &= ok[b] == v
        dflt_rows = ok[sel & ok["is_default"]]
        dflt_setting = json.loads(dflt_rows["setting"].iloc[0]) if len(dflt_rows) else \
            {k: p.default for k, p in TECHNIQUE_PARAMS[technique].items()}
        row = dict(zip(list(by) + ["technique"], key))
        best = ranked.iloc[0] if len(ranked) else None
        # Both means over the rows themselves, in the same order: a default that is the best is worse by 0.
        d_obj = float(dflt_rows["objective"].mean()) if len(dflt_rows) else math.nan
        b_obj = float(ok[sel & (ok["setting"] == best["setting"])]["objective"].mean()) if best is not None \
            else math.nan
        row.update(best=changes(best["setting"], dflt_setting) if best is not None else "(none ranked)",
                   best_objective=b_obj, default_objective=d_obj, default_worse_by=d_obj - b_obj,
                   default_worse_pct=100 * (d_obj - b_obj) / abs(b_obj) if b_obj else math.nan,
                   best_time_ms=float(best["time_ms"]) if best is not None else math.nan,
                   default_time_ms=float(dflt_rows["time_ms"].mean()) if len(dflt_rows) else math.nan,
                   settings_ranked=len(ranked), cells_per_setting=int(grp["cells"].max()),
                   best_setting=best["setting"] if best is not None else None)
        rows.append(row)
    return pd.DataFrame(rows), settings


# ---------------------------------------------------------------------------------------
# Figures


def _pareto_front(x, y):
    order = np.lexsort((y, x))
    front, best = [], math.inf
    for i in order:
        if y[i] < best:
            front.append(i)
            best = y[i]
    return front


def plot_pareto(settings, best, objective, path):
    plt = pyplot()
    techniques = list(dict.fromkeys(settings["technique"]))
    n = max(1, len(techniques))
    cols = min(3, n)
    fig, axes = plt.subplots(int(math.ceil(n / cols)), cols, figsize=(5.2 * cols, 4.2 * math.ceil(n / cols)),
                             squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_axis_off()
    if not techniques:
        _placeholder(axes[0, 0], "no measured cell")
    for ax, t in zip(axes.flat, techniques):
        s = settings[(settings["technique"] == t)].dropna(subset=["objective", "time_ms"])
        x, y = s["time_ms"].to_numpy(), s["objective"].to_numpy()
        ax.scatter(x, y, s=14, color="0.6", label="settings")
        front = _pareto_front(x, y)
        ax.plot(x[front], y[front], "o-", color="tab:orange", ms=4, label="Pareto front")
        b = best[best["technique"] == t]
        if len(b) and b["best_setting"].iloc[0] is not None:
            r = s[s["setting"] == b["best_setting"].iloc[0]]
            ax.plot(r["time_ms"], r["objective"], "*", color="tab:red", ms=14, label="best")
        d = s[s["is_default"]]
        ax.plot(d["time_ms"], d["objective"], "s", mfc="none", color="tab:blue", ms=9, label="default")
        if len(y) and (y > 0).all() and y.max() >= 50 * y.min():
            ax.set_yscale("log")
        ax.set_xlabel("technique time per cell (ms)")
        ax.set_ylabel(objective.text)
        ax.set_title(f"{t}: {len(s)} settings")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("objective vs time per setting (mean over its cells); lower-left is better", fontsize=10)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


def _axis_scale(ax, values):
    v = np.asarray([float(x) for x in values])
    pos = v[v > 0]
    if len(pos) >= 2 and pos.max() / pos.min() >= 50:
        if (v <= 0).any():
            ax.set_xscale("symlog", linthresh=float(pos.min()))
        else:
            ax.set_xscale("log")


def plot_parameters(ok, technique, objective, path) -> bool:
    """Objective against each swept parameter of ``technique``; False if it sweeps none."""
    rows = ok[ok["technique"] == technique]
    params = rows["setting"].drop_duplicates()
    table = pandas().DataFrame([json.loads(s) for s in params], index=params.to_numpy())
    swept = [c for c in table.columns if table[c].astype(str).nunique() > 1]
    if not swept:
        return False
    lines = [c for c in LINE_COLUMNS if rows[c].nunique() > 1]
    plt = pyplot()
    fig, axes = plt.subplots(1, len(swept), figsize=(5.2 * len(swept), 4.2), squeeze=False)
    groups = rows.groupby(lines, sort=True) if lines else [((), rows)]
    for ax, p in zip(axes[0], swept):
        numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in table[p].dropna())
        for key, sub in groups:
            key = key if isinstance(key, tuple) else (key,)
            mean = sub.groupby("setting")["objective"].mean()
            vals = table.loc[mean.index, p]
            prof = mean.groupby(vals.astype(float) if numeric else vals.astype(str)).min().sort_index()
            label = ", ".join(f"{c}={_fmt(v)}" for c, v in zip(lines, key)) or "all variations"
            x = prof.index.to_numpy() if numeric else np.arange(len(prof))
            ax.plot(x, prof.to_numpy(), "o-", ms=4, label=label)
            if not numeric:
                ax.set_xticks(x, prof.index, rotation=30)
        if numeric:
            ax.locator_params(axis="x", nbins=6)
            _axis_scale(ax, table[p].dropna())
        unit = TECHNIQUE_PARAMS[technique][p].unit
        ax.set_xlabel(f"{p} ({unit})")
        ax.set_ylabel(f"{objective.text} (best over the other parameters)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"{technique}: objective against each swept parameter (mean over views)", fontsize=10)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
    return True


# ---------------------------------------------------------------------------------------
# summary.md


def _best_lines(best, by):
    head = [*by, "technique", "best setting (changes from the default)", "objective", "default", "default worse by",
            "time ms best / default", "settings ranked"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for _, r in best.iterrows():
        pct = "" if not math.isfinite(r["default_worse_pct"]) else f" ({r['default_worse_pct']:+.0f}%)"
        lines.append("| " + " | ".join([*(_fmt(r[b]) for b in by), r["technique"], r["best"],
                                        f"{r['best_objective']:.5g}", f"{r['default_objective']:.5g}",
                                        f"{r['default_worse_by']:.5g}{pct}",
                                        f"{r['best_time_ms']:.2f} / {r['default_time_ms']:.2f}",
                                        f"{r['settings_ranked']} x {r['cells_per_setting']} cells"]) + " |")
    return lines


def write_summary(out, spec, df, objective, best, best_by, by, figures) -> None:
    errors = df[df["error"].notna()] if "error" in df.columns else df.iloc[:0]
    a = df.attrs
    lines = [f"# shadowlab tune: {spec.name}", "",
             f"SPEC `{spec.source}`: {len(df)} cells ({a.get('computed', 0)} computed by this run, "
             f"{a.get('skipped', 0)} already in the table), {len(errors)} with errors. Objective `{objective.text}` "
             "(lower is better): the mean over each setting's cells, i.e. every view and variation; only settings "
             "measured on as many cells as the most complete one are ranked.", "",
             "## Best setting per technique", ""] + _best_lines(best, [])
    if by:
        lines += ["", f"## Best setting per {', '.join(by)}", ""] + _best_lines(best_by, by)
    if len(errors):
        lines += ["", "## Errors", "", "| technique | cells | first error |", "|---|---|---|"]
        for t, grp in errors.groupby("technique", sort=False):
            lines.append(f"| {t} | {len(grp)} | {grp['error'].iloc[0]} |")
    lines += ["", "## Figures", ""] + [f"![{name}]({name})" for name in figures]
    lines += ["", "Tables: best.csv, settings.csv; every cell: results.parquet / results.csv.", ""]
    atomic_write_bytes(Path(out) / "summary.md", "\n".join(lines).encode())


def tune(spec, out, objective: str | None = None, by=(), echo=print, **sweep_kwargs):
    """Run (or resume) the sweep of ``spec`` into ``out``, then find each technique's best setting.

    ``objective``: an expression of numeric columns (default: the SPEC's ``objective``, else
    'acne + leak'); ``by``: columns of :data:`BY_COLUMNS` to find the best per group of;
    other keyword arguments go to :func:`~shadowlab.sweep.execute.sweep`. Returns the best
    table (per ``by`` group when given) and writes the files of the module docstring.
    """
    spec = as_spec(spec)
    by = check_by(by)
    obj = parse_objective(objective or spec.objective, objective_columns(spec))
    df = sweep(spec, out, echo=echo, **sweep_kwargs)
    echo(f"tune: ranking settings by '{obj.text}' and writing summary.md ...")
    ok = _with_derived(df[df["error"].isna()] if "error" in df.columns else df)
    if not len(ok):
        raise ParameterError(f"no cell of {spec.source} was measured without an error: nothing to tune")
    ok["objective"] = obj.evaluate(ok)
    ok["time_ms"] = pandas().to_numeric(ok["visibility_s"]) * 1e3
    best, settings = best_table(ok, [])
    best_by = best_table(ok, by)[0] if by else None
    out = Path(out)
    result = best_by if by else best
    atomic_write_bytes(out / "best.csv", result.to_csv(index=False).encode())
    atomic_write_bytes(out / "settings.csv", settings.to_csv(index=False).encode())
    plot_pareto(settings, best, obj, out / "pareto.png")
    figures = ["pareto.png"]
    for t in dict.fromkeys(ok["technique"]):
        if plot_parameters(ok, t, obj, out / f"param_{t}.png"):
            figures.append(f"param_{t}.png")
    write_summary(out, spec, df, obj, best, best_by, by, figures)
    for _, r in best.iterrows():
        echo(f"tune: {r['technique']}: best {r['best']} -> {r['best_objective']:.5g}; default "
             f"{r['default_objective']:.5g} (worse by {r['default_worse_by']:.3g})")
    echo(f"tune: -> {out / 'summary.md'}")
    return result


__all__ = ["tune", "best_table", "settings_table", "check_by", "objective_columns", "BY_COLUMNS"]
