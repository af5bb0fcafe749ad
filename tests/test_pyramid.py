"""core.techniques.pyramid: region bounds enclose every depth of the rectangle (NumPy min/max
as the oracle), NaN never lets a test pass, and the top level holds each face's extremes."""
from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from shadowlab.core.techniques.pyramid import depth_pyramid, region_bounds


@njit(cache=True)
def _bounds(depth_map, pyramid, queries, out):
    for k in range(queries.shape[0]):
        f, c0, r0, c1, r1 = queries[k]
        out[k, 0], out[k, 1] = region_bounds(depth_map, pyramid, f, c0, r0, c1, r1)


@pytest.mark.parametrize("side", [1, 2, 3, 5, 64, 129])
def test_region_bounds_enclose_the_rectangle(side):
    rng = np.random.default_rng(side)
    faces = 6 if side < 100 else 1
    depth = rng.exponential(5.0, size=(faces, side, side)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.05] = np.inf              # empty texels
    pyramid = depth_pyramid(depth)
    q = np.empty((2000, 5), np.int64)
    q[:, 0] = rng.integers(0, faces, 2000)
    q[:, [1, 3]] = np.sort(rng.integers(0, side, (2000, 2)), axis=1)
    q[:, [2, 4]] = np.sort(rng.integers(0, side, (2000, 2)), axis=1)
    out = np.empty((2000, 2), np.float32)
    _bounds(depth, pyramid, q, out)
    for (f, c0, r0, c1, r1), (lo, hi) in zip(q, out):
        region = depth[f, r0:r1 + 1, c0:c1 + 1]
        assert lo <= region.min() and hi >= region.max()
    small = (q[:, 3] - q[:, 1] < 4) & (q[:, 4] - q[:, 2] < 4)   # level 0: exact
    for (f, c0, r0, c1, r1), (lo, hi) in zip(q[small], out[small]):
        region = depth[f, r0:r1 + 1, c0:c1 + 1]
        assert lo == region.min() and hi == region.max()
    if side > 1:
        top = pyramid.start[-1]
        np.testing.assert_array_equal(pyramid.low[top:top + faces], depth.reshape(faces, -1).min(axis=1))
        np.testing.assert_array_equal(pyramid.high[top:top + faces], depth.reshape(faces, -1).max(axis=1))


def test_nan_makes_the_maximum_nan_and_is_ignored_by_the_minimum():
    depth = np.full((1, 16, 16), 2.0, np.float32)
    depth[0, 9, 3] = np.nan
    depth[0, 0, 0] = 1.0
    pyramid = depth_pyramid(depth)
    out = np.empty((2, 2), np.float32)
    _bounds(depth, pyramid, np.array([[0, 0, 0, 15, 15], [0, 2, 8, 4, 10]]), out)
    assert out[0, 0] == 1.0 and np.isnan(out[0, 1])      # a test "every depth < x" fails on NaN
    assert out[1, 0] == 2.0 and np.isnan(out[1, 1])
