"""The per-pixel difference of two buffers of the same kind (theirs and ours, or either and
the ray-traced reference): :func:`buffer_difference` and its JSON summary.

Not :func:`shadowlab.measure.metrics.compare`, which measures a technique's visibility
against the reference (acne, leaks, edge errors).
"""
from __future__ import annotations

import math

import numpy as np


def buffer_difference(theirs: np.ndarray, ours: np.ndarray, tolerance, defined: np.ndarray | None = None) -> dict:
    """Per-pixel agreement of two buffers of the same shape.

    Args:
        theirs, ours: the buffers (any shape, the same).
        tolerance: a pixel differs when |theirs - ours| > tolerance (a number, or an array of
            the buffers' shape: a per-pixel tolerance), or when it is not finite on one side.
        defined: bool mask of the pixels to judge (None = all); the others (don't-care pixels:
            their mask, NaN) are left out of the mask ``differ``, the counts and the errors.
    Returns:
        dict: ``differ`` mask, its ``fraction`` of the defined pixels, ``count``, ``total``
        (defined pixels), ``excluded`` (pixels left out), ``mae`` / ``max_abs`` over the
        finite defined pixels, ``signed`` (theirs - ours, NaN where not finite or excluded).
    """
    theirs = np.asarray(theirs, dtype=np.float64)
    ours = np.asarray(ours, dtype=np.float64)
    keep = np.ones(theirs.shape, dtype=bool) if defined is None else np.asarray(defined, dtype=bool)
    both_inf = np.isinf(theirs) & np.isinf(ours) & (np.sign(theirs) == np.sign(ours))
    with np.errstate(invalid="ignore"):
        diff = np.where(both_inf, 0.0, theirs - ours)
    differ = ~(np.abs(diff) <= tolerance) & keep
    finite = np.isfinite(diff) & keep
    absdiff = np.abs(diff[finite])
    total = int(keep.sum())
    count = int(differ.sum())
    return {"differ": differ, "signed": np.where(finite, diff, np.nan),
            "fraction": count / total if total else 0.0, "count": count,
            "total": total, "excluded": int(keep.size - total),
            "mae": float(absdiff.mean()) if absdiff.size else float("nan"),
            "max_abs": float(absdiff.max()) if absdiff.size else float("nan")}


def difference_summary(result: dict) -> dict:
    """The JSON-safe numbers of a :func:`buffer_difference` result (NaN -> None)."""
    return {k: (None if isinstance(result[k], float) and not math.isfinite(result[k]) else result[k])
            for k in ("fraction", "count", "total", "excluded", "mae", "max_abs")}
