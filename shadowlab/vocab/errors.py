"""Exception classes: every problem shadowlab reports is one of these.

The CLI turns any :class:`ShadowlabError` into one line on stderr and exit status 2.
"""
from __future__ import annotations

import difflib


class ShadowlabError(Exception):
    """Base class of every error shadowlab raises on bad input."""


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


def closest(word: str, choices) -> str:
    """Return ' (did you mean 'x'?)' for the closest of `choices`, or ''."""
    match = difflib.get_close_matches(str(word), [str(c) for c in choices], n=1, cutoff=0.5)
    return f" (did you mean '{match[0]}'?)" if match else ""
