"""The ``shadowlab`` command line (a front end: it may import from every layer).

Each subcommand module in :data:`COMMAND_MODULES` has a ``register(subparsers)`` that adds
its subcommands, each with a ``func(args) -> exit status``; the flags several commands share
and the ``--set`` parser are in :mod:`shadowlab.cli.common`.

Every error the user can cause is one line on stderr and exit status 2
(``shadowlab: error: ...``); a ``--debug`` flag shows the full traceback instead.
"""
from __future__ import annotations

import argparse
import sys

from ..vocab.constants import __version__
from ..vocab.errors import ShadowlabError
from . import bench, measure, oracle, render

EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130
#: The subcommand modules, in the order of ``shadowlab --help``: render, demo, warmup;
#: reference, compare; bench; export, check.
COMMAND_MODULES = (render, measure, bench, oracle)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="shadowlab", description="Study real-time shadow mapping on a CPU "
                                     "rasterizer, against ray-traced ground truth.")
    parser.add_argument("--debug", action="store_true", help="show full tracebacks")
    parser.add_argument("--version", action="version", version=f"shadowlab {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in COMMAND_MODULES:
        module.register(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return EXIT_BAD_INPUT
    try:
        return args.func(args)
    except ShadowlabError as exc:
        if args.debug:
            raise
        print(f"shadowlab: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("shadowlab: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def _one_line(exc) -> str:
    return " ".join(str(exc).split())
