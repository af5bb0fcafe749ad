"""Reading a scene document: typed field readers that name the file and key on bad input.

``Where`` is the location of a value (file and key path); ``check_keys``, ``number`` and
``vector`` read one table, one number and one vector, each raising SceneError (or the given
error class) with a one-line message such as ``scene.json: meshes[0].size: must be > 0``.
Numbers are compared exactly before any conversion (a 400-digit integer is out of range, not
an OverflowError); keys, names and values are escaped in messages (no raw control characters).

Reading the file itself: :func:`file_problem` names why a path is not a readable regular
file (missing, a folder, a FIFO, a device) without opening it, :func:`read_regular_file`
reads one without ever blocking on a FIFO, and :func:`parse_json` / :func:`parse_toml` parse
a document, refusing duplicate JSON keys and nesting deeper than MAX_DOCUMENT_DEPTH.
"""
from __future__ import annotations

import json
import math
import numbers
import os
import stat

import numpy as np

from ..vocab.constants import MAX_COORDINATE, MAX_DOCUMENT_DEPTH, MAX_SCENE_FILE_BYTES
from ..vocab.errors import SceneError, closest, escape, show

try:  # Python 3.11+
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib


class Where:
    """The file and key path of a value, for error messages."""

    def __init__(self, source, path=()):
        self.source, self.path = source, tuple(path)

    def __truediv__(self, key):
        return Where(self.source, self.path + (key,))

    def __str__(self):
        key = ""
        for p in self.path:
            key += f"[{p}]" if isinstance(p, int) else (f".{escape(p)}" if key else escape(p))
        prefix = f"{escape(self.source)}: " if self.source else ""
        return f"{prefix}{key or 'scene'}"

    def fail(self, message, cls=SceneError):
        raise cls(escape(f"{self}: {message}"))


def is_real(value) -> bool:
    """A real number of any kind (int, float, NumPy scalar), not a bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def check_keys(obj, allowed, required, where):
    if not isinstance(obj, dict):
        where.fail(f"must be a table/object, got {type(obj).__name__}")
    for key in obj:
        if key not in allowed:
            (where / key).fail(f"unknown key {show(key)}{closest(key, allowed)}")
    for key in required:
        if key not in obj:
            where.fail(f"missing required key '{key}'")


def _bound_text(bound) -> str:
    return str(bound) if isinstance(bound, int) or abs(bound) < 1e6 else f"{bound:g}"


def number(obj, key, where, default=None, lo=None, hi=None, lo_open=False, hi_open=False, integer=False):
    """``obj[key]`` as a float (an int with ``integer``) in the given bounds, or ``default``."""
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
    if not is_real(value):
        w.fail(f"must be a number, got {show(value)}")
    if isinstance(value, numbers.Integral):
        exact = int(value)  # compared exactly: no float conversion of a huge integer
    else:
        exact = float(value)
        if not math.isfinite(exact):
            w.fail(f"must be finite, got {show(value)}")
        if integer and not exact.is_integer():
            w.fail(f"must be an integer, got {show(value)}")
    if lo is not None and (exact < lo or (lo_open and exact == lo)):
        w.fail(f"must be {'>' if lo_open else '>='} {_bound_text(lo)}, got {show(value)}")
    if hi is not None and (exact > hi or (hi_open and exact == hi)):
        w.fail(f"must be {'<' if hi_open else '<='} {_bound_text(hi)}, got {show(value)}")
    if integer:
        return int(exact)
    try:
        return float(exact)
    except OverflowError:
        w.fail(f"must be a finite number, got {show(value)}")


def vector(obj, key, where, length=3, default=None, limit=MAX_COORDINATE):
    """``obj[key]`` as a float64 array of ``length`` finite numbers of magnitude <= ``limit``."""
    w = where / key
    if key not in obj:
        if default is None:
            where.fail(f"missing required key '{key}'")
        return np.array(default, dtype=np.float64)
    value = obj[key]
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, (list, tuple)) or len(value) != length or not all(is_real(v) for v in value):
        w.fail(f"must be a list of {length} numbers, got {show(value)}")
    if any(not math.isfinite(v) for v in value if not isinstance(v, numbers.Integral)):
        w.fail(f"must be finite, got {show(value)}")
    if any(abs(v) > limit for v in value):
        w.fail(f"must be within +-{limit:g}, got {show(value)}")
    return np.array([float(v) for v in value], dtype=np.float64)


def matrix(value, where, rows=4, cols=4, limit=MAX_COORDINATE) -> np.ndarray:
    """A ``rows`` x ``cols`` list of lists of finite numbers (no strings, no booleans) as float64."""
    shape_text = f"a transform matrix must be {rows} rows of {cols} numbers (row-major)"
    if not isinstance(value, (list, tuple)) or len(value) != rows or \
            any(not isinstance(r, (list, tuple)) or len(r) != cols for r in value):
        where.fail(shape_text)
    for i, row in enumerate(value):
        for j, v in enumerate(row):
            if not is_real(v):
                where.fail(f"{shape_text}; entry [{i}][{j}] is {show(v)}")
            if not isinstance(v, numbers.Integral) and not math.isfinite(v):
                where.fail(f"transform matrix must be finite; entry [{i}][{j}] is {show(v)}")
            if abs(v) > limit:
                where.fail(f"transform matrix entry [{i}][{j}] must be within +-{limit:g}, got {show(v)}")
    return np.array([[float(v) for v in row] for row in value], dtype=np.float64)


# ---------------------------------------------------------------------------------------
# Files and parsing


def file_problem(path) -> str | None:
    """Why ``path`` is not a readable regular file ('not found', 'is a folder, not a file', 'is a
    FIFO (named pipe), not a regular file', ...), or None. Never opens it (a FIFO would block)."""
    try:
        st = os.stat(path)
    except (FileNotFoundError, NotADirectoryError):
        return "not found"
    except PermissionError:
        return "cannot be read: permission denied"
    except (OSError, ValueError) as exc:
        return f"cannot be read: {getattr(exc, 'strerror', None) or exc}"
    mode = st.st_mode
    if stat.S_ISDIR(mode):
        return "is a folder, not a file"
    if stat.S_ISREG(mode):
        return None if os.access(path, os.R_OK) else "cannot be read: permission denied"
    kind = ("a FIFO (named pipe)" if stat.S_ISFIFO(mode) else "a character device" if stat.S_ISCHR(mode) else
            "a block device" if stat.S_ISBLK(mode) else "a socket" if stat.S_ISSOCK(mode) else "not a file")
    return f"is {kind}, not a regular file"


def read_regular_file(path, what: str, limit: int = MAX_SCENE_FILE_BYTES, cls=SceneError) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes; ``cls`` names ``path`` and the problem.

    Opened non-blocking and checked with fstat, so a FIFO or device put in its place is
    refused, never read from."""
    problem = file_problem(path)
    if problem:
        raise cls(escape(f"{path}: {what} {problem}"))
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise cls(escape(f"{path}: cannot read {what}: {exc.strerror}")) from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise cls(escape(f"{path}: {what} is not a regular file"))
        if st.st_size > limit:
            raise cls(escape(f"{path}: {what} is {st.st_size / 2**20:.1f} MiB, more than the {limit / 2**20:.0f} MiB "
                             f"a {what} may have"))
        with os.fdopen(fd, "rb", closefd=False) as f:
            data = f.read(limit + 1)
    except OSError as exc:
        raise cls(escape(f"{path}: cannot read {what}: {exc.strerror}")) from None
    finally:
        os.close(fd)
    if len(data) > limit:
        raise cls(escape(f"{path}: {what} is larger than the {limit / 2**20:.0f} MiB a {what} may have"))
    return data


class _DuplicateKey(Exception):
    pass


def _no_duplicates(pairs):
    out = {}
    for key, value in pairs:
        if key in out:
            raise _DuplicateKey(key)
        out[key] = value
    return out


def parse_json(text: str, source) -> object:
    """Parse a JSON document; SceneError naming ``source`` on a syntax error, a duplicate key
    (JSON would keep only the last one), an integer too long to read, or deep nesting."""
    try:
        data = json.loads(text, object_pairs_hook=_no_duplicates)
    except json.JSONDecodeError as exc:
        raise SceneError(escape(f"{source}: invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}")) from None
    except _DuplicateKey as exc:
        raise SceneError(escape(f"{source}: duplicate key {show(exc.args[0])} in one JSON object "
                                f"(JSON would keep only the last; remove the other)")) from None
    except RecursionError:
        raise SceneError(escape(f"{source}: invalid JSON: nested deeper than {MAX_DOCUMENT_DEPTH} levels")) from None
    except ValueError as exc:  # an integer literal longer than Python converts (4300 digits)
        raise SceneError(escape(f"{source}: invalid JSON: a number is too long to read "
                                f"({str(exc).split(':')[0]})")) from None
    check_depth(data, source)
    return data


def parse_toml(text: str, source) -> object:
    """Parse a TOML document (TOML itself refuses duplicate keys); SceneError naming ``source``."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        message = str(exc)
        if "end of document" in message:  # Python < 3.14 gives no line for this case
            message = message.replace("at end of document", f"at line {len(text.splitlines())}, the end of the file")
        raise SceneError(escape(f"{source}: invalid TOML: {message}")) from None
    except RecursionError:
        raise SceneError(escape(f"{source}: invalid TOML: nested deeper than {MAX_DOCUMENT_DEPTH} levels")) from None
    except ValueError as exc:  # an integer literal longer than Python converts
        raise SceneError(escape(f"{source}: invalid TOML: a number is too long to read "
                                f"({str(exc).split(':')[0]})")) from None
    check_depth(data, source)
    return data


def check_depth(data, source, limit: int = MAX_DOCUMENT_DEPTH) -> None:
    """SceneError if lists and tables nest deeper than ``limit`` (checked without recursion)."""
    stack = [(data, 1)]
    while stack:
        node, depth = stack.pop()
        if isinstance(node, dict):
            children = node.values()
        elif isinstance(node, (list, tuple)):
            children = node
        else:
            continue
        if depth > limit:
            raise SceneError(escape(f"{source or 'scene'}: nested deeper than {limit} levels"))
        stack.extend((c, depth + 1) for c in children)
