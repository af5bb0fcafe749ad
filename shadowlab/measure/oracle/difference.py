"""The per-pixel difference of two buffers of the same kind (theirs and ours, or either and
the ray-traced reference): :func:`buffer_difference` and its JSON summary.

Not :func:`shadowlab.measure.metrics.compare`, which measures a technique's visibility
against the reference (acne, leaks, edge errors).
"""
from __future__ import annotations

import math

import numpy as np


def buffer_difference(theirs: np.ndarray, ours: np.ndarray, tolerance: float) -> dict:
    """Per-pixel agreement: ``differ`` mask (|theirs - ours| > tolerance, or not finite on one
    side only), its fraction, mean and max absolute difference over finite pixels."""
    theirs = np.asarray(theirs, dtype=np.float64)
    ours = np.asarray(ours, dtype=np.float64)
    both_inf = np.isinf(theirs) & np.isinf(ours) & (np.sign(theirs) == np.sign(ours))
    with np.errstate(invalid="ignore"):
        diff = np.where(both_inf, 0.0, theirs - ours)
    differ = ~(np.abs(diff) <= tolerance)
    finite = np.isfinite(diff)
    absdiff = np.abs(diff[finite])
    return {"differ": differ, "signed": np.where(finite, diff, np.nan),
            "fraction": float(differ.mean()) if differ.size else 0.0, "count": int(differ.sum()),
            "total": int(differ.size), "mae": float(absdiff.mean()) if absdiff.size else float("nan"),
            "max_abs": float(absdiff.max()) if absdiff.size else float("nan")}


def difference_summary(result: dict) -> dict:
    """The JSON-safe numbers of a :func:`buffer_difference` result (NaN -> None)."""
    return {k: (None if isinstance(result[k], float) and not math.isfinite(result[k]) else result[k])
            for k in ("fraction", "count", "total", "mae", "max_abs")}
