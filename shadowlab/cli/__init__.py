"""The ``shadowlab`` command line (a front end: it may import from every layer).

Each subcommand module in :data:`COMMAND_MODULES` has a ``register(subparsers)`` that adds
its subcommands, each with a ``func(args) -> exit status``; the flags several commands share
and the ``--set`` parser are in :mod:`shadowlab.cli.common`. A command imports only its own
module (:data:`COMMANDS`): ``shadowlab demo`` does not load the reference, the oracle, the
peers or the sweep machinery; ``shadowlab --help`` and an unknown command load them all.

Every error the user can cause is one line on stderr and exit status 2
(``shadowlab: error: ...``, argparse's usage errors included); a ``--debug`` flag shows the
full traceback instead. Warnings (shadowlab's, NumPy's, ...) are collected while a command
runs and printed after it as one line each (``shadowlab: warning: ...``) -- not at all when
it fails, so an error stays one line. Whatever reaches the terminal has its control
characters escaped (ESC -> ``\\x1b``). SIGINT, SIGTERM and SIGHUP stop a command by an
exception (shadowlab.core.guards.signals_as_exceptions), so an output set being written is
removed: exit status 128 + the signal's number (130 for SIGINT), one line. The first time a
command compiles a Numba kernel (an empty or outdated cache), one line on stderr says what is
compiled and that it happens once (shadowlab.warmup.compile_notice).
"""
from __future__ import annotations

import argparse
import atexit
import importlib
import os
import signal
import sys
import threading
import warnings

from ..vocab.constants import __version__
from ..vocab.errors import ShadowlabError
from ..vocab.params import ShadowlabWarning
from ..core.guards import check_stop, signals_as_exceptions
from ..warmup import compile_notice
from .common import Parser, one_line

EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130
#: The subcommand modules, imported when a command needs them (tests/test_architecture.py
#: checks these imports as module-level ones), in the order of ``shadowlab --help``.
LAZY_IMPORTS = {"render": "shadowlab.cli.render", "measure": "shadowlab.cli.measure",
                "stability": "shadowlab.cli.stability", "bench": "shadowlab.cli.bench",
                "oracle": "shadowlab.cli.oracle", "sweep": "shadowlab.cli.sweep"}
COMMAND_MODULES = tuple(LAZY_IMPORTS)
#: Each subcommand's module (its ``register`` adds it).
COMMANDS = {"render": "render", "demo": "render", "warmup": "render", "reference": "measure", "compare": "measure",
            "stability": "stability", "bench": "bench", "export": "oracle", "check": "oracle", "sweep": "sweep",
            "tune": "sweep"}


def command_module(name: str):
    """The subcommand module ``name`` of COMMAND_MODULES, imported."""
    return importlib.import_module(LAZY_IMPORTS[name])


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``shadowlab`` parser: every subcommand, or only those of ``command``'s module
    when ``command`` is one of COMMANDS (the rest of argv is then parsed the same way)."""
    parser = Parser(prog="shadowlab", description="Study real-time shadow mapping on a CPU "
                    "rasterizer, against ray-traced ground truth.")
    parser.add_argument("--debug", action="store_true", help="show full tracebacks")
    parser.add_argument("--version", action="version", version=f"shadowlab {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in (COMMANDS[command],) if command in COMMANDS else COMMAND_MODULES:
        command_module(name).register(sub)
    return parser


def command_of(argv) -> str | None:
    """The subcommand named in ``argv``: its first word that is not an option (the options
    before a command, --debug, --version and --help, take no value); None when there is
    none, or when the top-level --help comes first (it lists every command)."""
    for arg in argv:
        if arg == "-h" or (len(arg) > 2 and "--help".startswith(arg)):
            return None
        if not arg.startswith("-"):
            return arg
    return None


#: The module Numba's ``numba.np.arraymath`` imports, at its own import, to learn whether a
#: BLAS is there; that imports all of ``scipy.linalg`` (0.2 s, a tenth of a warm demo).
NUMBA_BLAS_PROBE = "scipy.linalg.cython_blas"


def import_numba_arraymath_without_blas_probe() -> None:
    """Import ``numba.np.arraymath`` with its BLAS probe failing at once.

    Numba loads that module at the first kernel it compiles or loads from the cache. Its
    probe's answer only picks how its ``np.correlate`` / ``np.convolve`` take inner products
    (a plain loop instead of BLAS); shadowlab's kernels use neither, and Numba's linear
    algebra (``np.dot``, ``np.linalg``) still finds BLAS itself when a kernel needs it. The
    CLI owns its process, so it does this once at start; the library (``import shadowlab``)
    leaves Numba alone. A ``None`` in sys.modules makes that import raise ImportError before
    its parent packages are imported.
    """
    if "numba.np.arraymath" in sys.modules or NUMBA_BLAS_PROBE in sys.modules:
        return
    sys.modules[NUMBA_BLAS_PROBE] = None
    try:
        importlib.import_module("numba.np.arraymath")
    finally:
        if sys.modules.get(NUMBA_BLAS_PROBE, 0) is None:
            del sys.modules[NUMBA_BLAS_PROBE]


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    import_numba_arraymath_without_blas_probe()
    parser = build_parser(command_of(argv))
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return EXIT_BAD_INPUT
    with warnings.catch_warnings(record=True) as caught:
        try:
            with signals_as_exceptions(), compile_notice():
                status = args.func(args)
                check_stop()  # a signal whose exception a library swallowed
        except ShadowlabError as exc:
            if args.debug:
                _print_warnings(caught)
                raise
            print(f"shadowlab: error: {_one_line(exc)}", file=sys.stderr)
            return EXIT_BAD_INPUT
        except KeyboardInterrupt as exc:
            signum = getattr(exc, "signum", signal.SIGINT)
            print("shadowlab: interrupted" if signum == signal.SIGINT else
                  f"shadowlab: terminated by {signal.Signals(signum).name}", file=sys.stderr)
            return 128 + signum
    _print_warnings(caught)
    return status


def run() -> None:
    """The ``shadowlab`` program (and ``python -m shadowlab.cli``): :func:`main` on sys.argv,
    then the process exits with its status.

    It exits without the interpreter's teardown: once Numba has loaded kernels, freeing its
    modules and typing registries takes 0.3-0.4 s of CPU, a tenth of a warm ``shadowlab demo``.
    The atexit handlers run first and stdout / stderr are flushed; every output set is
    committed (written, fsynced, renamed) before main returns. While another Python thread
    still runs, or when main raises (argparse's --help and usage errors, --debug tracebacks),
    the exit is the usual one.
    """
    exit_process(main())


def exit_process(status) -> None:
    """End the process with ``status`` as :func:`run` does: without the interpreter's teardown
    when no other Python thread runs, else the usual exit (the start-up benchmark's child
    exits this way too, so it times what the ``shadowlab`` program does)."""
    if any(t is not threading.main_thread() and t.is_alive() and not t.daemon for t in threading.enumerate()):
        sys.exit(status)
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed or broken pipe: the normal exit would not print either
            pass
    os._exit(status if isinstance(status, int) else 0)


def _print_warnings(caught) -> None:
    """Each warning once, one escaped line (non-shadowlab ones name their category)."""
    seen = set()
    for w in caught:
        text = _one_line(w.message)
        if not issubclass(w.category, ShadowlabWarning):
            text += f" ({w.category.__name__})"
        if text not in seen:
            seen.add(text)
            print(f"shadowlab: warning: {text}", file=sys.stderr)


def _one_line(exc) -> str:
    return one_line(exc)
