"""What the subcommands share: the flags declared by more than one command, ``--threads``,
the one ``--set`` parser, the check of ``--out`` and the terminal-safe printing.

``--set [TECHNIQUE.]KEY=VALUE`` sets a technique parameter; VALUE is a JSON literal where it
parses (``5``, ``0.01``, ``true``), else a string (``box``). Commands with a ``--technique``
(render, demo, export, check) take a bare ``KEY`` for that technique, and a ``TECHNIQUE.``
prefix must name it; ``compare`` runs many techniques, so each item must name its technique.
"""
from __future__ import annotations

import argparse
import json
import math
import re
import sys

import numba

from ..vocab.errors import ParameterError
from ..vocab.params import check_params, technique_names
from ..core.engine_filter import EngineFilter, load_preset, load_technique_file
from ..core.guards import check_out_path

SCENE_HELP = "scene file (.json or .toml)"
# [TECHNIQUE.]KEY before the first '='.
_SET_KEY = re.compile(r"\s*(?:([A-Za-z_]\w*)\.)?([A-Za-z_]\w*)\s*")


def add_scene(p, help=SCENE_HELP) -> None:
    """The positional scene file."""
    p.add_argument("scene", help=help)


def add_out(p, default=None, help="output folder") -> None:
    """``--out``/``-o``: required unless there is a default."""
    p.add_argument("--out", "-o", required=default is None, default=default, help=help)


def check_out(args, names=()) -> None:
    """``--out`` checked before any work (nothing is created): OutputError if it cannot be a
    folder shadowlab writes, or if one of ``names`` is a folder in it."""
    check_out_path(args.out, names)


def check_finite(flag: str, value, lo=None, hi=None) -> None:
    """ParameterError unless ``value`` is a finite number in [lo, hi] (None: unbounded)."""
    ok = value is not None and math.isfinite(value) and (lo is None or value >= lo) and (hi is None or value <= hi)
    if not ok:
        bounds = (f"in [{lo:g}, {hi:g}]" if lo is not None and hi is not None
                  else f">= {lo:g}" if lo is not None else f"<= {hi:g}" if hi is not None else "")
        raise ParameterError(f"{flag} must be a finite number{' ' + bounds if bounds else ''}, got {value!r}")


def add_technique(p, default="hard", help="visibility technique or engine preset, e.g. three-pcf (default: hard)",
                  technique_file: bool = True) -> None:
    """``--technique`` (a shadowlab technique or an engine preset name) and ``--technique-file``."""
    p.add_argument("--technique", "-t", default=default, help=help)
    if technique_file:
        p.add_argument("--technique-file", metavar="FILE", help="engine filter described as data (.toml or .json, "
                       "docs/engine-filters.md); replaces --technique")
        p.set_defaults(technique_default=default)


def resolve_technique(args):
    """The technique of a command: ``args.technique`` as given (one of shadowlab's own), or an
    EngineFilter from ``--technique-file`` or a preset name; checked before any work."""
    path = getattr(args, "technique_file", None)
    if path is not None:
        if args.technique != getattr(args, "technique_default", None):
            raise ParameterError(f"give --technique or --technique-file, not both (got '{args.technique}' and "
                                 f"'{path}')")
        return load_technique_file(path)
    if args.technique is None or args.technique in technique_names():
        return args.technique
    return load_preset(args.technique)


def add_set(p, per_technique: bool = False, help=None) -> None:
    """``--set``, repeatable: ``[TECHNIQUE.]KEY=VALUE``, or with ``per_technique`` (a command
    without --technique) ``TECHNIQUE.KEY=VALUE``."""
    if per_technique:
        p.add_argument("--set", action="append", metavar="TECHNIQUE.KEY=VALUE",
                       help=help or "parameter of every run of a technique, repeatable")
    else:
        p.add_argument("--set", action="append", metavar="[TECHNIQUE.]KEY=VALUE",
                       help=help or "parameter of --technique, repeatable (value: JSON literal or string)")


def add_threads(p) -> None:
    p.add_argument("--threads", type=int, help="Numba threads (default: all cores)")


def apply_threads(args) -> None:
    """``--threads``: Numba's thread count, checked against the pool's size."""
    if getattr(args, "threads", None) is not None:
        if not 1 <= args.threads <= numba.config.NUMBA_NUM_THREADS:
            raise ParameterError(f"--threads must be in [1, {numba.config.NUMBA_NUM_THREADS}], got {args.threads}")
        numba.set_num_threads(args.threads)


def parse_value(text: str):
    """A JSON literal where ``text`` parses as one, else the (stripped) string."""
    text = text.strip()
    try:
        return json.loads(text)
    except (ValueError, RecursionError):  # not JSON, an integer over Python's digit limit, too deep
        return text


def parse_set(items, technique: str | None = None) -> dict:
    """``--set [TECHNIQUE.]KEY=VALUE`` items -> ``{technique: {key: value}}``, every name and value checked.

    A bare KEY belongs to ``technique``; without one (compare) every item must name its
    technique, and with one a TECHNIQUE. prefix must be it. Later items win.
    """
    out = {}
    for item in items or []:
        head, eq, value = item.partition("=")
        m = _SET_KEY.fullmatch(head)
        if not eq or not m:
            raise ParameterError(f"--set expects {'' if technique else 'TECHNIQUE.'}KEY=VALUE"
                                 f"{' or TECHNIQUE.KEY=VALUE' if technique else ''}, got '{item}'")
        tech, key = m.group(1), m.group(2)
        if tech is None:
            if technique is None:
                raise ParameterError(f"--set '{item}' names no technique: give TECHNIQUE.{item.strip()}")
            tech = technique
        elif technique is not None and tech != technique:
            raise ParameterError(f"--set '{item}' is for technique '{tech}' but --technique is '{technique}'")
        value = parse_value(value)
        try:
            check_params(tech, {key: value})
        except ParameterError as exc:
            raise ParameterError(f"--set '{item}': {exc}") from None
        out.setdefault(tech, {})[key] = value
    return out


def technique_overrides(args, technique=None) -> dict:
    """``--set`` of a command with ``--technique``: ``{key: value}`` for ``args.technique``
    (none for an engine filter ``technique``: its file holds every value)."""
    if isinstance(technique, EngineFilter):
        if args.set:
            raise ParameterError(f"--set does not apply to engine filter '{technique.name}': edit its technique file")
        return {}
    if args.technique is None:  # export: --technique is optional
        if args.set:
            raise ParameterError("--set needs --technique (which technique the parameters are for)")
        return {}
    check_params(args.technique, {})  # the name, before any work
    return parse_set(args.set, args.technique).get(args.technique, {})


# ---------------------------------------------------------------------------------------
# What reaches the terminal


def printable(text) -> str:
    """``text`` with every non-printable character escaped (ESC -> ``\\x1b``); line breaks kept."""
    return "\n".join("".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii") for c in line)
                     for line in str(text).split("\n"))


def one_line(text) -> str:
    """One terminal-safe line: whitespace runs become one space, control characters are escaped."""
    return printable(" ".join(str(text).split()))


def say(text, file=None) -> None:
    """print(), terminal-safe (names and paths from the user are echoed escaped)."""
    print(printable(text), file=file or sys.stdout)


class Parser(argparse.ArgumentParser):
    """argparse with shadowlab's one-line, escaped error (exit status 2)."""

    def error(self, message):
        self.exit(2, f"shadowlab: error: {one_line(message)} (see '{one_line(self.prog)} --help')\n")
