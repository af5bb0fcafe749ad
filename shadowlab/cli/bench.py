"""``shadowlab bench``: the benchmarks against Mesa llvmpipe (see benchmarks/README.md)."""
from __future__ import annotations
from ..peers.bench import run_from_args
from ..peers.bench import add_arguments


def cmd_bench(args) -> int:

    return run_from_args(args)


def register(subparsers) -> None:
    """Add the ``bench`` subcommand to the ``shadowlab`` parser."""

    p = subparsers.add_parser("bench", help="benchmark shadowlab against Mesa llvmpipe (GL) on the same scenes")
    add_arguments(p)
    p.set_defaults(func=cmd_bench)
