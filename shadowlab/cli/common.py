"""What the subcommands share: the flags declared by more than one command, ``--threads``,
and the one ``--set`` parser.

``--set [TECHNIQUE.]KEY=VALUE`` sets a technique parameter; VALUE is a JSON literal where it
parses (``5``, ``0.01``, ``true``), else a string (``box``). Commands with a ``--technique``
(render, demo, export, check) take a bare ``KEY`` for that technique, and a ``TECHNIQUE.``
prefix must name it; ``compare`` runs many techniques, so each item must name its technique.
"""
from __future__ import annotations

import json
import re

import numba

from ..vocab.errors import ParameterError
from ..vocab.params import check_params

SCENE_HELP = "scene file (.json or .toml)"
# [TECHNIQUE.]KEY before the first '='.
_SET_KEY = re.compile(r"\s*(?:([A-Za-z_]\w*)\.)?([A-Za-z_]\w*)\s*")


def add_scene(p, help=SCENE_HELP) -> None:
    """The positional scene file."""
    p.add_argument("scene", help=help)


def add_out(p, default=None, help="output folder") -> None:
    """``--out``/``-o``: required unless there is a default."""
    p.add_argument("--out", "-o", required=default is None, default=default, help=help)


def add_technique(p, default="hard", help="visibility technique (default: hard)") -> None:
    p.add_argument("--technique", "-t", default=default, help=help)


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
    except json.JSONDecodeError:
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


def technique_overrides(args) -> dict:
    """``--set`` of a command with ``--technique``: ``{key: value}`` for ``args.technique``."""
    if args.technique is None:  # export: --technique is optional
        if args.set:
            raise ParameterError("--set needs --technique (which technique the parameters are for)")
        return {}
    return parse_set(args.set, args.technique).get(args.technique, {})
