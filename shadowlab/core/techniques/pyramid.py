"""A min / max depth pyramid of a shadow map, for tests that skip a filter's taps exactly.

Level ``l >= 1`` of a face holds, for each cell of ``2^l x 2^l`` texels (the last row and
column of cells clipped at the map's edge), the smallest and the largest depth of its
texels; level 0 is the map itself. :func:`region_bounds` returns bounds of the depths of
any texel rectangle from at most 4 x 4 cells of one level: the cells cover the rectangle,
so the minimum is <= and the maximum >= every depth in it (a superset of the texels is
taken, never a subset). A kernel uses them only for decisions that then hold for every
tap, so the result is the one the taps would give (PCSS: "no blocker anywhere in the
search region", "every filter texel in front of the receiver").

The maximum of a cell holding a NaN is NaN (a test against it fails, so nothing is
skipped); the minimum ignores NaN (a NaN depth is never a blocker). Depths are the map's
float32 values, unrounded.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

#: Cells per axis a region query reads at most (the level is the finest with this few).
QUERY_CELLS = 4


class DepthPyramid(NamedTuple):
    """Levels 1..K of a (F, R, R) map: ``low`` / ``high`` flat float32 cell minima / maxima;
    level l's cell (face f, row i, column j) is at ``start[l] + (f * side[l] + i) * side[l] + j``
    (``start[0]``, ``side[0]`` describe the map itself, which is not copied)."""

    low: np.ndarray
    high: np.ndarray
    start: np.ndarray
    side: np.ndarray


@njit(cache=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _max_keeping_nan(hi, z):
    """max(hi, z), NaN as soon as either is NaN."""
    if hi != hi:
        return hi
    return z if z != z or z > hi else hi


@njit(cache=True)
def _reduce_level(src_low, src_high, src_start, src_side, dst_low, dst_high, dst_start, dst_side, faces):
    """One level from the one below (flat arrays; the level below is the map when it is level 0).

    Serial, a cell's 2 x 2 texels unrolled (in the order (r, c), (r, c + 1), (r + 1, c),
    (r + 1, c + 1), so ties and NaNs resolve as in a loop over them): a 4096^2 map in 33 ms,
    where a parallel loop over the cell rows took 63 ms on 1 thread and 148 ms on 2 (a
    parallel launch per level, on a loaded 2-core machine) and a second more to compile."""
    inf = np.float32(np.inf)
    full = src_side // 2  # cells with two columns (and, below the last row pair, two rows)
    for f in range(faces):
        for i in range(dst_side):
            top = src_start + (f * src_side + 2 * i) * src_side
            bottom = top + src_side if 2 * i + 1 < src_side else -1
            k0 = dst_start + (f * dst_side + i) * dst_side
            if bottom >= 0:
                for j in range(full):
                    c = 2 * j
                    lo = _min_ignoring_nan(_min_ignoring_nan(_min_ignoring_nan(_min_ignoring_nan(
                        inf, src_low[top + c]), src_low[top + c + 1]), src_low[bottom + c]), src_low[bottom + c + 1])
                    hi = _max_keeping_nan(_max_keeping_nan(_max_keeping_nan(_max_keeping_nan(
                        -inf, src_high[top + c]), src_high[top + c + 1]), src_high[bottom + c]),
                        src_high[bottom + c + 1])
                    dst_low[k0 + j], dst_high[k0 + j] = lo, hi
            else:
                for j in range(full):
                    c = 2 * j
                    dst_low[k0 + j] = _min_ignoring_nan(_min_ignoring_nan(inf, src_low[top + c]), src_low[top + c + 1])
                    dst_high[k0 + j] = _max_keeping_nan(_max_keeping_nan(-inf, src_high[top + c]),
                                                        src_high[top + c + 1])
            if full < dst_side:  # an odd side: the last cell has one column
                c = 2 * full
                lo, hi = _min_ignoring_nan(inf, src_low[top + c]), _max_keeping_nan(-inf, src_high[top + c])
                if bottom >= 0:
                    lo, hi = _min_ignoring_nan(lo, src_low[bottom + c]), _max_keeping_nan(hi, src_high[bottom + c])
                dst_low[k0 + full], dst_high[k0 + full] = lo, hi


@njit(cache=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _min_ignoring_nan(lo, a):
    """min(lo, a), a NaN ``a`` ignored (``lo`` is never NaN)."""
    return a if a < lo else lo


def depth_pyramid(depth_map: np.ndarray) -> DepthPyramid:
    """The min / max pyramid of a (F, R, R) float32 map, levels down to one cell per face."""
    faces, side, _ = depth_map.shape
    sides = [side]
    while sides[-1] > 1:
        sides.append((sides[-1] + 1) // 2)
    sizes = [faces * s * s for s in sides[1:]]
    start = np.zeros(len(sides), dtype=np.int64)
    start[2:] = np.cumsum(sizes)[:-1] if len(sizes) > 1 else []
    low = np.empty(max(1, sum(sizes)), dtype=np.float32)
    high = np.empty_like(low)
    flat = np.ascontiguousarray(depth_map, dtype=np.float32).reshape(-1)
    for level in range(1, len(sides)):
        if level == 1:
            _reduce_level(flat, flat, 0, sides[0], low, high, start[1], sides[1], faces)
        else:
            _reduce_level(low, high, start[level - 1], sides[level - 1], low, high, start[level], sides[level], faces)
    return DepthPyramid(low, high, start, np.asarray(sides, dtype=np.int64))


@njit(cache=True, inline="always")
def region_bounds(depth_map, pyramid, face, c0, r0, c1, r1):
    """(min, max) bounding the depths of texels [c0, c1] x [r0, r1] of ``face`` (inclusive,
    inside the map): the cells of the finest level that spans the rectangle in at most
    QUERY_CELLS cells per axis."""
    level = 0
    while (c1 >> level) - (c0 >> level) >= QUERY_CELLS or (r1 >> level) - (r0 >> level) >= QUERY_CELLS:
        level += 1
    lo, hi = np.float32(np.inf), np.float32(-np.inf)
    if level == 0:
        for r in range(r0, r1 + 1):
            for c in range(c0, c1 + 1):
                z = depth_map[face, r, c]
                if z < lo:
                    lo = z
                hi = _max_keeping_nan(hi, z)
        return lo, hi
    low, high = pyramid.low, pyramid.high
    side = pyramid.side[level]
    base = pyramid.start[level] + face * side * side
    for i in range(r0 >> level, (r1 >> level) + 1):
        for j in range(c0 >> level, (c1 >> level) + 1):
            k = base + i * side + j
            if low[k] < lo:
                lo = low[k]
            hi = _max_keeping_nan(hi, high[k])
    return lo, hi
