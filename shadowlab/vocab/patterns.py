"""Sample patterns: tap disks and grids, and the per-pixel hash that rotates them.

Tap patterns are (N, 2) float64 offsets in the unit disk or square (scaled by the caller to
texels). ``pixel_hash`` is a Numba device function; ``PIXEL_HASH_GLSL`` is the same hash
in GLSL and ``pixel_hash_vectors()`` test vectors for a port, both exported for other renderers.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit


def vogel_disk(count: int, radius: float = 1.0) -> np.ndarray:
    """(count, 2) Vogel (golden-angle) spiral taps filling a disk of ``radius`` evenly."""
    golden_angle = math.pi * (3.0 - math.sqrt(5.0))
    i = np.arange(count, dtype=np.float64)
    r = np.sqrt((i + 0.5) / count) * radius
    theta = i * golden_angle
    return np.stack([r * np.cos(theta), r * np.sin(theta)], axis=1)


# Fixed seed of the Poisson-disk dart throwing: the pattern is part of the documented output.
POISSON_SEED = 20260101


def poisson_disk(count: int, radius: float = 1.0) -> np.ndarray:
    """(count, 2) Poisson-disk taps in a disk of ``radius``: best-candidate dart throwing
    (Mitchell) with a fixed seed, so the pattern is the same on every machine."""
    rng = np.random.default_rng(POISSON_SEED + count)
    points = np.zeros((0, 2))
    candidates_per_point = 16
    while len(points) < count:
        r = np.sqrt(rng.random(candidates_per_point))
        t = rng.random(candidates_per_point) * 2 * math.pi
        cand = np.stack([r * np.cos(t), r * np.sin(t)], axis=1)
        if len(points) == 0:
            best = cand[0]
        else:
            dist = np.min(np.linalg.norm(cand[:, None, :] - points[None, :, :], axis=2), axis=1)
            best = cand[int(np.argmax(dist))]
        points = np.vstack([points, best])
    return points * radius


def grid_taps(count: int, inclusive: bool = False) -> np.ndarray:
    """(n*n, 2) points of an n x n grid over [-1, 1]^2, n = round(sqrt(count)).

    By default the centres of the n x n strata (a filter's quadrature points); with
    ``inclusive`` the grid reaches the square's edges, so a search finds blockers anywhere
    up to the edge of its region.
    """
    n = max(int(round(math.sqrt(count))), 1)
    if inclusive and n > 1:
        c = np.linspace(-1.0, 1.0, n)
    else:
        c = (np.arange(n) + 0.5) / n * 2.0 - 1.0
    gu, gv = np.meshgrid(c, c)
    return np.stack([gu.ravel(), gv.ravel()], axis=1)


@njit(cache=True, inline="always")
def pixel_hash(row, col, seed):
    """A 32-bit integer hash of a pixel (PCG output function), in [0, 1): the per-pixel
    rotation of sample patterns, identical on every run and thread count."""
    state = np.uint64((row * 73856093) ^ (col * 19349663) ^ (seed * 83492791)) & np.uint64(0xFFFFFFFF)
    state = (state * np.uint64(747796405) + np.uint64(2891336453)) & np.uint64(0xFFFFFFFF)
    word = (((state >> ((state >> np.uint64(28)) + np.uint64(4))) ^ state) * np.uint64(277803737)) & np.uint64(0xFFFFFFFF)
    word = (word >> np.uint64(22)) ^ word
    return np.float64(word & np.uint64(0xFFFFFFFF)) / 4294967296.0


HASH_TEST_VECTORS = ((0, 0, 0), (0, 1, 0), (1, 0, 0), (17, 42, 0), (63, 95, 3), (719, 1279, 7), (2047, 4095, 12345))


def pixel_hash_vectors() -> list:
    """[{row, col, seed, value}] of shadowlab's per-pixel rotation hash, for ports to test against."""
    return [{"row": r, "col": c, "seed": s, "value": float(pixel_hash(r, c, s))} for r, c, s in HASH_TEST_VECTORS]


PIXEL_HASH_GLSL = """\
// shadowlab.vocab.patterns.pixel_hash: PCG output function of the pixel, in [0, 1).
// All arithmetic on 32-bit unsigned integers (wrapping); shadowlab divides in float64.
double pixel_hash(uint row, uint col, uint seed) {
    uint state = (row * 73856093u) ^ (col * 19349663u) ^ (seed * 83492791u);
    state = state * 747796405u + 2891336453u;
    uint word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    word = (word >> 22u) ^ word;
    return double(word) / 4294967296.0;
}"""
