"""Reading a scene document: typed field readers that name the file and key on bad input.

``Where`` is the location of a value (file and key path); ``check_keys``, ``number`` and
``vector`` read one table, one number and one vector, each raising SceneError (or the given
error class) with a one-line message such as ``scene.json: meshes[0].size: must be > 0``.
"""
from __future__ import annotations

import numpy as np

from ..vocab.errors import SceneError, closest



class Where:
    """The file and key path of a value, for error messages."""

    def __init__(self, source, path=()):
        self.source, self.path = source, tuple(path)

    def __truediv__(self, key):
        return Where(self.source, self.path + (key,))

    def __str__(self):
        key = ""
        for p in self.path:
            key += f"[{p}]" if isinstance(p, int) else (f".{p}" if key else str(p))
        prefix = f"{self.source}: " if self.source else ""
        return f"{prefix}{key or 'scene'}"

    def fail(self, message, cls=SceneError):
        raise cls(f"{self}: {message}")


def check_keys(obj, allowed, required, where):
    if not isinstance(obj, dict):
        where.fail(f"must be a table/object, got {type(obj).__name__}")
    for key in obj:
        if key not in allowed:
            (where / key).fail(f"unknown key '{key}'{closest(key, allowed)}")
    for key in required:
        if key not in obj:
            where.fail(f"missing required key '{key}'")


def number(obj, key, where, default=None, lo=None, hi=None, lo_open=False, hi_open=False, integer=False):
    w = where / key
    if key not in obj:
        if default is None:
            where.fail(f"missing required key '{key}'")
        # A default must still satisfy bounds that depend on other keys (far > near).
        if (lo is not None and (default < lo or (lo_open and default == lo))) or \
                (hi is not None and (default > hi or (hi_open and default == hi))):
            bound = f"> {lo}" if lo is not None and (default < lo or default == lo) else f"< {hi}"
            where.fail(f"'{key}' is not given and its default {default!r} is not {bound}: set '{key}'")
        return default
    value = obj[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        w.fail(f"must be a number, got {value!r}")
    if integer and (not float(value).is_integer()):
        w.fail(f"must be an integer, got {value!r}")
    if not np.isfinite(value):
        w.fail(f"must be finite, got {value!r}")
    if lo is not None and (value < lo or (lo_open and value == lo)):
        w.fail(f"must be {'>' if lo_open else '>='} {lo}, got {value!r}")
    if hi is not None and (value > hi or (hi_open and value == hi)):
        w.fail(f"must be {'<' if hi_open else '<='} {hi}, got {value!r}")
    return int(value) if integer else float(value)


def vector(obj, key, where, length=3, default=None):
    w = where / key
    if key not in obj:
        if default is None:
            where.fail(f"missing required key '{key}'")
        return np.array(default, dtype=np.float64)
    value = obj[key]
    if not isinstance(value, (list, tuple)) or len(value) != length:
        w.fail(f"must be a list of {length} numbers, got {value!r}")
    if any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value):
        w.fail(f"must be a list of {length} numbers, got {value!r}")
    arr = np.array(value, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        w.fail(f"must be finite, got {value!r}")
    return arr
