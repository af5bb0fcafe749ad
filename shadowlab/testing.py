"""Helpers for another renderer's test suite: :func:`assert_shadows_match`.

    from shadowlab.testing import assert_shadows_match
    assert_shadows_match("scene.json", my_visibility, technique="pcf")

raises an AssertionError whose message is shadowlab's verdict lines (how many pixels
differ, where, and the likely cause) when their buffer and shadowlab's differ.
"""
from __future__ import annotations

from .checking import check


def assert_shadows_match(scene, theirs, kind: str = "visibility", technique: str = "hard", mask=None, **kwargs):
    """:func:`shadowlab.check` (same arguments) that raises AssertionError(verdict lines) unless
    they agree; returns the CheckResult when they do."""
    __tracebackhide__ = True  # pytest shows the assertion at the caller
    result = check(scene, theirs, kind=kind, technique=technique, mask=mask, **kwargs)
    if not result.agree:
        raise AssertionError("\n".join(result.lines))
    return result
