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
from numba import njit, prange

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


@njit(cache=True)
def _max_keeping_nan(hi, z):
    """max(hi, z), NaN as soon as either is NaN."""
    if hi != hi:
        return hi
    return z if z != z or z > hi else hi


@njit(cache=True, parallel=True)
def _reduce_level(src_low, src_high, src_start, src_side, dst_low, dst_high, dst_start, dst_side, faces):
    """One level from the one below (flat arrays; the level below is the map when it is level 0)."""
    for fi in prange(faces * dst_side):
        f, i = fi // dst_side, fi % dst_side
        r0, r1 = 2 * i, min(2 * i + 2, src_side)
        for j in range(dst_side):
            c0, c1 = 2 * j, min(2 * j + 2, src_side)
            lo, hi = np.float32(np.inf), np.float32(-np.inf)
            for r in range(r0, r1):
                base = src_start + (f * src_side + r) * src_side
                for c in range(c0, c1):
                    a = src_low[base + c]
                    if a < lo:  # NaN ignored
                        lo = a
                    hi = _max_keeping_nan(hi, src_high[base + c])
            k = dst_start + (f * dst_side + i) * dst_side + j
            dst_low[k], dst_high[k] = lo, hi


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
