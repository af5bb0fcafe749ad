"""Helpers shared by the subcommands: the --threads and --set flags."""
from __future__ import annotations

import json

import numba

from ..vocab.errors import ParameterError


def parse_set(items) -> dict:
    """``--set key=value`` pairs; values are JSON literals where they parse, else strings."""
    out = {}
    for item in items or []:
        if "=" not in item:
            raise ParameterError(f"--set expects key=value, got '{item}'")
        key, value = item.split("=", 1)
        key = key.strip()
        if not key:
            raise ParameterError(f"--set expects key=value, got '{item}'")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def apply_threads(args):
    if getattr(args, "threads", None) is not None:
        if not 1 <= args.threads <= numba.config.NUMBA_NUM_THREADS:
            raise ParameterError(f"--threads must be in [1, {numba.config.NUMBA_NUM_THREADS}], got {args.threads}")
        numba.set_num_threads(args.threads)
