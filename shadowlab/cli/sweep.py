"""``shadowlab sweep`` and ``shadowlab tune``: many renders on Dask into one resumable table.

``shadowlab sweep SPEC --out DIR [--scheduler ADDRESS] [--workers N]`` runs every cell of
SPEC (docs/sweeps.md) that DIR's table does not have yet and writes results.parquet and
results.csv; ``shadowlab tune SPEC --objective EXPR --out DIR [--by COLUMNS]`` does the same,
then ranks each technique's settings by the objective and writes best.csv, settings.csv,
summary.md and its plots (shadowlab.sweep.tune).
"""
from __future__ import annotations

from ..sweep.execute import DEFAULT_WORKERS, sweep
from ..sweep.tune import BY_COLUMNS, tune
from .common import add_out


def _run_kwargs(args) -> dict:
    return {"scheduler": args.scheduler, "workers": args.workers, "threads": args.threads,
            "progress": not args.no_progress, "retry_errors": args.retry_errors, "prune": args.prune}


def cmd_sweep(args) -> int:
    sweep(args.spec, args.out, **_run_kwargs(args))
    return 0


def cmd_tune(args) -> int:
    by = args.by.split(",") if args.by else ()
    tune(args.spec, args.out, objective=args.objective, by=by, **_run_kwargs(args))
    return 0


def _flags(p) -> None:
    p.add_argument("spec", help="SPEC file (TOML: scenes, variations, runs; docs/sweeps.md)")
    add_out(p, help="sweep folder: results.parquet, results.csv, ... (rerun into it to resume)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="run on the Dask cluster of this scheduler, "
                                                          "e.g. tcp://host:8786 (default: a local cluster)")
    p.add_argument("--workers", type=int, default=DEFAULT_WORKERS,
                   help=f"local worker processes (default {DEFAULT_WORKERS}; 0 = run in this process, no Dask)")
    p.add_argument("--threads", type=int, default=1, metavar="T",
                   help="Numba threads of each local worker, which runs one task at a time (default 1; "
                        "workers x threads should not exceed the cores)")
    p.add_argument("--retry-errors", action="store_true", help="run again the cells recorded with an error")
    p.add_argument("--prune", action="store_true", help="drop the table's cells that are not in this SPEC")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def register(subparsers) -> None:
    """Add the ``sweep`` and ``tune`` subcommands."""
    p = subparsers.add_parser("sweep", help="every cell of a SPEC (scenes x variations x technique settings) on "
                                            "Dask, into one resumable table")
    _flags(p)
    p.set_defaults(func=cmd_sweep)
    p = subparsers.add_parser("tune", help="sweep, then the best setting per technique by an objective: "
                                           "best.csv, summary.md, plots")
    _flags(p)
    p.add_argument("--objective", metavar="EXPR", help="arithmetic of metric columns, lower is better, e.g. "
                                                       "'acne + leak' (default: the SPEC's objective, else that)")
    p.add_argument("--by", metavar="COLUMNS", help=f"also the best per group of these comma-separated columns "
                                                   f"({', '.join(BY_COLUMNS)})")
    p.set_defaults(func=cmd_tune)
