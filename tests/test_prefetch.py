"""The prefetch hint: it compiles for any C-contiguous array and changes no value."""
from __future__ import annotations

import numpy as np
import pytest
from numba import njit
from numba.core.errors import TypingError

from shadowlab.core.prefetch import prefetch


@njit(cache=False)
def _sum_with_prefetch(corners, ids, ahead):
    """Sum of corners[t, 0, 0] + ids[t], prefetching ``ahead`` triangles on (past the end too:
    a prefetch of any address is only a hint), in one function for two element types."""
    total = 0.0
    for t in range(ids.shape[0]):
        prefetch(corners, 9 * (t + ahead))
        prefetch(ids, t + ahead)
        total += corners[t, 0, 0] + ids[t]
    return total


def test_prefetch_of_two_dtypes_in_one_function_changes_nothing():
    """float64 and int32 arrays in one compiled function (one llvm.prefetch declaration for both)."""
    rng = np.random.default_rng(3)
    corners = rng.random((500, 3, 3))
    ids = rng.integers(0, 100, 500).astype(np.int32)
    expected = 0.0
    for t in range(500):
        expected += corners[t, 0, 0] + ids[t]
    for ahead in (0, 8, 10_000):
        assert _sum_with_prefetch(corners, ids, ahead) == expected


def test_prefetch_refuses_a_non_contiguous_array():
    @njit(cache=False)
    def strided(a):
        prefetch(a, 0)
        return a[0]

    with pytest.raises(TypingError):
        strided(np.arange(10.0)[::2])
