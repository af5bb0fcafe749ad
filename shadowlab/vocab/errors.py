"""Exception classes: every problem shadowlab reports is one of these.

The CLI turns any :class:`ShadowlabError` into one line on stderr and exit status 2. Error
text never carries raw control characters: :func:`escape` turns every non-printable
character of a message (a newline or an escape sequence in a scene key, a mesh name or a
path) into its ``repr`` escape, and :func:`show` renders a value briefly (a 400-digit
integer is named by its size, a long list is cut).
"""
from __future__ import annotations

import difflib
import numbers

# A value shown in a message is cut to this many characters.
SHOW_CHARS = 80
# An integer with more bits than this (about 39 digits) is named by its number of digits.
SHOW_INT_BITS = 128


def escape(text) -> str:
    """``text`` with each non-printable character replaced by its repr escape (``\\n``,
    ``\\x1b``, ``\\u202e``); printable text, backslashes included, is unchanged."""
    s = str(text)
    if s.isprintable():
        return s
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in s)


def show(value, limit: int = SHOW_CHARS, _depth: int = 0) -> str:
    """A short, printable, one-line rendering of ``value`` for an error message (repr style)."""
    if isinstance(value, bool) or value is None:
        text = repr(value)
    elif isinstance(value, numbers.Integral):
        v = int(value)
        text = repr(v) if v.bit_length() <= SHOW_INT_BITS else \
            f"an integer of {len(str(abs(v))) if v.bit_length() < 14000 else 'over 4000'} digits"
    elif isinstance(value, numbers.Real):
        text = repr(float(value))
    elif isinstance(value, (list, tuple)):
        if _depth > 3:
            text = "[...]"
        else:
            items = [show(v, limit, _depth + 1) for v in value[:8]]
            text = "[" + ", ".join(items + (["..."] if len(value) > 8 else [])) + "]"
    elif isinstance(value, dict):
        text = f"a table of {len(value)} key(s)"
    elif isinstance(value, str):
        text = repr(value if len(value) <= limit else value[:limit] + "...")
    else:
        try:
            text = repr(value)
        except Exception:  # a hostile __repr__ must not replace the real error
            text = f"a {type(value).__name__}"
    text = escape(text)
    return text if len(text) <= limit else text[:limit - 3] + "..."


class ShadowlabError(Exception):
    """Base class of every error shadowlab raises on bad input (its text is always printable)."""

    def __str__(self) -> str:
        return escape(super().__str__())


class SceneError(ShadowlabError):
    """A scene file or a scene object is invalid (names the file and the key)."""


class MeshError(ShadowlabError):
    """A mesh cannot be loaded or is invalid (names the mesh index and the problem)."""


class ParameterError(ShadowlabError, ValueError):
    """A technique name, parameter or array argument is unknown, malformed or out of range."""


class ResourceError(ShadowlabError):
    """A request would need more memory than this machine has."""


class OutputError(ShadowlabError):
    """An output path is unusable."""


class DependencyError(ShadowlabError, ImportError):
    """An optional dependency (an extra such as ``shadowlab[oracle]`` or ``[gl]``) is not installed."""


def closest(word, choices) -> str:
    """Return ' (did you mean 'x'?)' for the closest of `choices`, or ''."""
    if not isinstance(word, str):
        return ""
    match = difflib.get_close_matches(word, [str(c) for c in choices], n=1, cutoff=0.5)
    return f" (did you mean '{escape(match[0])}'?)" if match else ""
