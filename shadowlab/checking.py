"""``sl.check``: shadowlab's oracle from Python, on arrays, without files.

:func:`check` runs :func:`shadowlab.measure.oracle.run_check` on another renderer's buffer
given as an array (or a file path) and returns the :class:`~shadowlab.measure.oracle.CheckResult`
(``verdict``, ``fractions``, ``causes``, ``excluded_pixels``, ``lines``, ``report``);
:func:`shadowlab.testing.assert_shadows_match` turns a "differ" into an AssertionError for
another renderer's test suite. See docs/oracle.md, "From Python".
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .vocab.errors import ParameterError
from .core.scene import Scene, load_scene
from .measure.oracle import run_check
from .measure.oracle.files import buffer_from_array

# Keyword conventions -> the --convention key they set.
CONVENTION_KWARGS = {"rows": "rows", "depth_range": "range", "range": "range", "reversed_z": "reversed-z",
                     "inverted": "inverted", "channel": "channel", "encoding": "encoding"}


def _tokens(kind: str, convention, conventions: dict) -> list:
    tokens = [] if convention is None else ([convention] if isinstance(convention, str) else list(convention))
    for key, value in conventions.items():
        if key not in CONVENTION_KWARGS or (key == "encoding" and kind == "shaded"):
            raise ParameterError(f"check: unknown keyword '{key}'; conventions are "
                                 f"{', '.join(sorted(CONVENTION_KWARGS))}")
        if isinstance(value, bool):
            value = "true" if value else "false"
        tokens.append(f"{CONVENTION_KWARGS[key]}={value}")
    return tokens


def _buffer(x, what: str):
    """(path or None, loaded or None) of an array or a file path."""
    if isinstance(x, (str, Path)):
        return x, None
    if isinstance(x, (np.ndarray, list, tuple)):
        return None, buffer_from_array(x, f"<{what}>")
    raise ParameterError(f"check: {what} must be an array or a file path, got {type(x).__name__}")


def check(scene, theirs, kind: str = "visibility", technique: str = "hard", mask=None, *, unshadowed=None,
          encoding=None, samples=None, resolve=None, sample_positions=None, shading_rate="pixel",
          their_light=None, params=None, auto: bool = False,
          tolerance=None, max_fraction=None, reference_samples: int = 0, out_dir=None, buffers=None,
          convention=None, **conventions):
    """Check another renderer's buffer against shadowlab's; returns the CheckResult.

    Args:
        scene: a :class:`~shadowlab.Scene` or a scene file.
        theirs: their buffer, an array ((H, W), (H, W, C), (6, R, R); float, or unsigned
            integers scaled to [0, 1]) or a file; for ``kind='shaded'`` their lit colour.
        kind: 'visibility', 'depth', 'shadow_map' or 'shaded'.
        technique: shadowlab technique judged against (visibility, shaded); ``params`` its
            parameter overrides.
        mask: don't-care mask (array or file, their buffer's size; non-zero = defined).
        unshadowed: 'shaded': the same view without shadows (array or file).
        encoding: 'shaded': 'srgb' (default), 'linear' or 'gamma=G'; other kinds: their depth
            encoding ('window', 'linear', 'linear01', as ``--convention encoding=``).
        samples, resolve: their camera buffer is an N x MSAA render resolved by 'average' or
            'sample=K' at the 'd3d' or 'gl' ``sample_positions``. their_light: a
            ``--their-light`` JSON file.
        auto, tolerance, max_fraction, out_dir: as ``shadowlab check``; reference_samples: 0
            (the default) skips the ray-traced quality comparison.
        convention: ``--convention`` tokens (a string or a list); ``**conventions``: the
            same as keywords: rows='bottom', depth_range='ndc', reversed_z=True, inverted=True,
            channel='R'.
    Raises ShadowlabError subclasses on bad input (the message is the CLI's one line).
    """
    if not isinstance(scene, Scene):
        scene = load_scene(scene)
    if kind != "shaded" and encoding is not None:
        conventions = dict(conventions, encoding=encoding)
        encoding = None
    tokens = _tokens(kind, convention, conventions)
    path, loaded = _buffer(theirs, "theirs")
    upath, uloaded = (None, None) if unshadowed is None else _buffer(unshadowed, "unshadowed")
    return run_check(scene, path, technique=technique, kind=kind, conventions=tokens, auto=auto,
                     overrides=params, tolerance=tolerance, max_fraction=max_fraction,
                     reference_samples=reference_samples, out_dir=out_dir, loaded=loaded, buffers=buffers,
                     mask=mask, unshadowed=upath, loaded_unshadowed=uloaded, encoding=encoding, samples=samples,
                     resolve=resolve, sample_positions=sample_positions, shading_rate=shading_rate,
                     their_light=their_light)
