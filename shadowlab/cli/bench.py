"""``shadowlab bench``: the benchmarks against Mesa llvmpipe (see benchmarks/README.md).

The flags and the run belong to shadowlab.peers.bench (``add_arguments``, ``run_from_args``),
which ``python -m benchmarks`` shares.
"""
from __future__ import annotations

from ..peers.bench import add_arguments, run_from_args
from .common import check_out


def cmd_bench(args) -> int:
    check_out(args)  # before any measurement (results.json, results.md, scaling.png: one set)
    return run_from_args(args)


def register(subparsers) -> None:
    """Add the ``bench`` subcommand."""
    p = subparsers.add_parser("bench", help="benchmark shadowlab against Mesa llvmpipe (GL) on the same scenes")
    add_arguments(p)
    p.set_defaults(func=cmd_bench)
