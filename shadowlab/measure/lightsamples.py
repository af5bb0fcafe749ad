"""Light samples of the ray-traced reference: the one implementation of their positions.

:mod:`shadowlab.measure.reference` documents the light models and the sampling; this
module implements them as Numba device functions shared by every kernel that needs a
sample (:mod:`shadowlab.measure.raygen`'s ray kernels and :func:`light_targets`, which
gives callers such as :mod:`shadowlab.measure.refshading` the per-sample targets):

* a counter-based splitmix64 hash of ``(seed, flat pixel index, sample index,
  dimension)`` (:func:`hash_uniforms`), no sequential stream, so any chunking or thread
  count gives the same numbers;
* sample ``k`` jittered in stratum (row ``k // C``, column ``k % C``) of the ``R x C``
  grid over the light's square parameter domain (``jitter`` -> ``stratum_point``);
* the square spot light, the square of directions of a directional light, and Shirley &
  Chiu's concentric map onto the point light's disk (``on_square``, ``on_directions``,
  ``on_disk``).

Every float64 expression is evaluated in the order of the NumPy implementation it
replaced (shadowlab 0.1), so the samples are the same bits (tests/test_raygen.py).
The surface points samples are seen from are a :class:`Surface` record.
"""
from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np
from numba import njit

from ..vocab.constants import DIRECTIONAL, POINT, SPOT
from ..vocab.errors import ParameterError

__all__ = ["LightSampling", "Surface", "make_sampling", "make_surface", "light_targets", "hash_uniforms",
           # device functions and checks shared with the ray kernels (shadowlab.measure.raygen)
           "pixel_hash", "jitter", "stratum_point", "on_square", "on_directions", "on_disk", "disk_frame", "point_at",
           "check_range", "raise_for_point", "grid_shape"]

# splitmix64 constants (Steele, Lea & Flood 2014).
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_U64_TO_UNIT = 2.0 ** -53  # top 53 bits -> [0, 1)
#: Hash dimensions (the 4th counter of the jitter hash).
_DIM_U, _DIM_V = np.uint64(0), np.uint64(1)
_QUARTER_PI = np.pi / 4
_HALF_PI = np.pi / 2


class LightSampling(NamedTuple):
    """The light and the sampling as the kernels see them (float64 world space).

    kind: SPOT (square of half side ``extent`` spanned by ``right``/``up`` around
    ``centre``), POINT (disk of radius ``extent`` facing the surface point) or DIRECTIONAL
    (``centre`` = ``-forward``; the square of directions of half tangent ``extent``).
    soft: N stratified samples (else one, at ``centre``); n samples per pixel on a
    ``rows x cols`` grid; seed_hash: splitmix64 of the seed (the first hash round);
    exact_inverse: rows and cols are powers of two, so dividing by them is multiplying by
    ``inv_rows`` / ``inv_cols``, bit for bit (the grid's divisions are half of the cost).
    Vectors are (x, y, z) tuples of floats, not arrays: a kernel reading an array held in
    a record pays a reference-count round trip per access.
    """

    kind: int
    centre: tuple
    right: tuple
    up: tuple
    forward: tuple
    extent: float
    soft: bool
    n: int
    rows: int
    cols: int
    seed_hash: np.uint64
    exact_inverse: bool
    inv_rows: float
    inv_cols: float


class Surface(NamedTuple):
    """The surface points rays start from: point i is ``points[rows[i]]`` with geometric
    normal ``normals[rows[i]]`` ((M, 3) float32 or float64 world space, read as float64),
    and ``pixels[i]`` is its flat pixel index (the hash counter). ``rows`` = ``pixels``
    reads a G-buffer's (H*W, 3) channels in place."""

    points: np.ndarray
    normals: np.ndarray
    rows: np.ndarray
    pixels: np.ndarray


# --------------------------------------------------------------------------- hashing
@njit(cache=True, nogil=True, error_model="numpy")
def _mix64(x):
    """splitmix64 finaliser (uint64, wrap-around arithmetic)."""
    x = x ^ (x >> _S30)
    x = x * _MIX1
    x = x ^ (x >> _S27)
    x = x * _MIX2
    return x ^ (x >> _S31)


@njit(cache=True, nogil=True, error_model="numpy")
def pixel_hash(seed_hash, pixel):
    """Hash state after the seed and flat-pixel rounds (shared by a pixel's samples)."""
    return _mix64(seed_hash ^ (np.uint64(pixel) + _GOLDEN))


@njit(cache=True, nogil=True, error_model="numpy")
def _unit(h):
    """Top 53 bits of a hash as a float64 in [0, 1)."""
    return np.float64(h >> _S11) * _U64_TO_UNIT


@njit(cache=True, nogil=True, error_model="numpy")
def _uniform(pixel_hash, sample, dim):
    """The jitter number of (pixel, sample, dim) from the pixel's hash state."""
    return _unit(_mix64(_mix64(pixel_hash ^ (np.uint64(sample) + _GOLDEN)) ^ (dim + _GOLDEN)))


@njit(cache=True, nogil=True, error_model="numpy")
def _uniforms_kernel(seed_hash, pixel, sample, dim, out):
    for i in range(out.size):
        out[i] = _uniform(pixel_hash(seed_hash, pixel[i]), sample[i], dim)


@njit(cache=True, nogil=True, error_model="numpy")
def _seed_hash(seed):
    return _mix64(seed + _GOLDEN)


def hash_uniforms(seed: int, pixel, sample, dim: int) -> np.ndarray:
    """Counter-based uniform numbers in [0, 1), float64, a pure function of
    ``(seed, pixel, sample, dim)`` (non-negative integers, broadcast together)."""
    pix, smp = np.broadcast_arrays(np.asarray(pixel, dtype=np.uint64), np.asarray(sample, dtype=np.uint64))
    out = np.empty(pix.shape, dtype=np.float64)
    _uniforms_kernel(np.uint64(_seed_hash(np.uint64(int(seed) % (1 << 64)))), np.ascontiguousarray(pix).ravel(),
                     np.ascontiguousarray(smp).ravel(), np.uint64(dim), out.reshape(-1))
    return out


# ------------------------------------------------------------------- light samples
# The one implementation of the sample positions: jitter -> stratum_point -> _on_<light>.
@njit(cache=True, nogil=True, error_model="numpy")
def jitter(pixel_hash, k):
    """Jitter (ju, jv) in [0, 1)^2 of sample k of a pixel (hash dimensions 0 and 1)."""
    h = _mix64(pixel_hash ^ (np.uint64(k) + _GOLDEN))
    return _unit(_mix64(h ^ (_DIM_U + _GOLDEN))), _unit(_mix64(h ^ (_DIM_V + _GOLDEN)))


@njit(cache=True, nogil=True, error_model="numpy")
def stratum_point(L, row, col, ju, jv):
    """Point (su, sv) in [0, 1)^2 of the stratum (row, col) of sample k = row * cols + col."""
    if L.exact_inverse:
        return (np.float64(col) + ju) * L.inv_cols, (np.float64(row) + jv) * L.inv_rows
    return (np.float64(col) + ju) / L.cols, (np.float64(row) + jv) / L.rows


@njit(cache=True, nogil=True, error_model="numpy")
def on_square(L, su, sv):
    """Spot light: the point (su, sv) of the square light."""
    c, r, w = L.centre, L.right, L.up
    u = (2.0 * su - 1.0) * L.extent
    v = (2.0 * sv - 1.0) * L.extent
    return c[0] + u * r[0] + v * w[0], c[1] + u * r[1] + v * w[1], c[2] + u * r[2] + v * w[2]


@njit(cache=True, nogil=True, error_model="numpy")
def on_directions(L, su, sv):
    """Directional light: the unit direction (su, sv) of the square of directions."""
    r, w, f = L.right, L.up, L.forward
    u = (2.0 * su - 1.0) * L.extent
    v = (2.0 * sv - 1.0) * L.extent
    dx, dy, dz = -f[0] + u * r[0] + v * w[0], -f[1] + u * r[1] + v * w[1], -f[2] + u * r[2] + v * w[2]
    dl = math.sqrt((dx * dx + dy * dy) + dz * dz)
    return dx / dl, dy / dl, dz / dl


@njit(cache=True, nogil=True, error_model="numpy")
def on_disk(L, t1, t2, su, sv):
    """Point light: Shirley-Chiu concentric map of (su, sv) onto the disk spanned by t1, t2."""
    a = 2.0 * su - 1.0
    b = 2.0 * sv - 1.0
    if abs(a) > abs(b):
        rad, phi = a, _QUARTER_PI * (b / a)
    elif b != 0.0:
        rad, phi = b, _HALF_PI - _QUARTER_PI * (a / b)
    else:
        rad, phi = b, 0.0
    x, y = rad * np.cos(phi), rad * np.sin(phi)
    c, h = L.centre, L.extent
    return (c[0] + h * (x * t1[0] + y * t2[0]), c[1] + h * (x * t1[1] + y * t2[1]),
            c[2] + h * (x * t1[2] + y * t2[2]))


@njit(cache=True, nogil=True, error_model="numpy")
def disk_frame(L, px, py, pz):
    """Two unit vectors spanning the point light's disk as seen from p (Duff et al. 2017)."""
    if not (L.soft and L.kind == POINT):
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    wx, wy, wz = L.centre[0] - px, L.centre[1] - py, L.centre[2] - pz
    wl = math.sqrt((wx * wx + wy * wy) + wz * wz)
    if wl > 0.0:
        wx, wy, wz = wx / wl, wy / wl, wz / wl
    else:
        wx, wy, wz = 0.0, 0.0, 1.0
    sign = 1.0 if wz >= 0.0 else -1.0
    a = -1.0 / (sign + wz)
    b = wx * wy * a
    return (1.0 + sign * (wx * wx) * a, sign * b, -sign * wx), (b, sign + (wy * wy) * a, -wy)


@njit(cache=True, nogil=True, error_model="numpy")
def _target(L, t1, t2, pixel_hash, row, col):
    """Light sample k = row * cols + col: a point on the light, or a unit direction."""
    if not L.soft:
        return L.centre
    ju, jv = jitter(pixel_hash, row * L.cols + col)
    su, sv = stratum_point(L, row, col, ju, jv)
    if L.kind == SPOT:
        return on_square(L, su, sv)
    if L.kind == DIRECTIONAL:
        return on_directions(L, su, sv)
    return on_disk(L, t1, t2, su, sv)


@njit(cache=True, nogil=True, error_model="numpy")
def point_at(a, row):
    """Row ``row`` of an (M, 3) array as a float64 tuple (float32 -> float64 is exact)."""
    return np.float64(a[row, 0]), np.float64(a[row, 1]), np.float64(a[row, 2])


@njit(cache=True, nogil=True, error_model="numpy")
def _targets_kernel(L, surf, lo, hi, out):
    points, _, rows, pixels = surf
    for i in range(lo, hi):
        if not 0 <= rows[i] < points.shape[0]:
            return -1 - i
        p = point_at(points, rows[i])
        t1, t2 = disk_frame(L, p[0], p[1], p[2])
        ph = pixel_hash(L.seed_hash, pixels[i])
        n_rows, n_cols = (L.rows, L.cols) if L.soft else (1, 1)
        for row in range(n_rows):
            for col in range(n_cols):
                k = row * n_cols + col
                out[i - lo, k, 0], out[i - lo, k, 1], out[i - lo, k, 2] = _target(L, t1, t2, ph, row, col)
    return 0


# -------------------------------------------------------------------------- wrappers
def make_sampling(lp: dict, n: int, soft: bool, seed: int) -> LightSampling:
    """The kernels' record of validated light parameters ``lp`` (reference.light_params)."""
    rows, cols = grid_shape(n)
    kind = {"spot": SPOT, "point": POINT, "directional": DIRECTIONAL}[lp["type"]]
    zero = np.zeros(3)
    forward = np.asarray(lp.get("forward", zero), dtype=np.float64)
    if kind == DIRECTIONAL:
        centre, extent = -forward, float(lp["half_tan"])
    else:
        centre, extent = np.asarray(lp["position"], dtype=np.float64), 0.5 * float(lp["size"])

    def vec(v):
        return tuple(np.asarray(v, dtype=np.float64).tolist())

    pow2 = rows & (rows - 1) == 0 and cols & (cols - 1) == 0
    return LightSampling(kind, vec(centre), vec(lp.get("right", zero)), vec(lp.get("up", zero)), vec(forward), extent,
                         bool(soft), int(n), rows, cols, _seed_state(int(seed) % (1 << 64)), pow2, 1.0 / rows,
                         1.0 / cols)


@functools.lru_cache(maxsize=64)
def _seed_state(seed: int) -> np.uint64:
    """The first hash round of a seed in [0, 2**64) (cached: a hard reference's whole set-up
    takes a few times a kernel call's dispatch)."""
    return np.uint64(_seed_hash(np.uint64(seed)))


def grid_shape(n: int) -> tuple[int, int]:
    """(rows, cols) of the stratified grid of ``n`` samples: rows = the largest divisor of
    n that is <= sqrt(n), cols = n // rows."""
    if n < 1:
        raise ParameterError(f"samples must be >= 1, got {n}")
    rows = math.isqrt(n)
    while n % rows:
        rows -= 1
    return rows, n // rows


def make_surface(points: np.ndarray, normals: np.ndarray, rows: np.ndarray, pixels: np.ndarray) -> Surface:
    """A checked :class:`Surface` (shapes and dtypes; the kernels raise on rows outside
    ``points``)."""
    for name, a in (("points", points), ("normals", normals)):
        if a.dtype not in (np.float32, np.float64) or a.ndim != 2 or a.shape[1:] != (3,) \
                or not a.flags.c_contiguous:
            raise ParameterError(f"{name} must be C-contiguous float32/float64 (M, 3), got {a.dtype} {a.shape}")
    if normals.shape != points.shape or normals.dtype != points.dtype:
        raise ParameterError(f"normals must match points {points.dtype} {points.shape}, "
                             f"got {normals.dtype} {normals.shape}")
    for name, a in (("rows", rows), ("pixels", pixels)):
        if a.dtype != np.int64 or a.ndim != 1 or a.shape != rows.shape:
            raise ParameterError(f"{name} must be int64 ({rows.shape[0]},), got {a.dtype} {a.shape}")
    return Surface(points, normals, rows, pixels)  # rows are range-checked by the kernels


def check_range(surf: Surface, lo: int, hi: int) -> tuple[int, int]:
    lo, hi = int(lo), int(hi)
    if not 0 <= lo <= hi <= surf.rows.shape[0]:
        raise ParameterError(f"range {lo}:{hi} outside the surface's 0:{surf.rows.shape[0]}")
    return lo, hi


def light_targets(L: LightSampling, surf: Surface, lo: int, hi: int) -> np.ndarray:
    """Light samples of surface points lo:hi: (hi - lo, n, 3) float64 points on the light,
    or unit directions for a directional light."""
    lo, hi = check_range(surf, lo, hi)
    out = np.empty((hi - lo, L.n, 3), dtype=np.float64)
    raise_for_point(surf, int(_targets_kernel(L, surf, lo, hi, out)))
    return out


def raise_for_point(surf: Surface, code: int) -> None:
    """ParameterError for a kernel's code -1 - i (point i out of range or not finite)."""
    if code >= 0:
        return
    i = -1 - code
    row = int(surf.rows[i])
    if not 0 <= row < surf.points.shape[0]:
        raise ParameterError(f"surface point {i}: row {row} outside the {surf.points.shape[0]} points")
    raise ParameterError(f"surface point {i} (pixel {int(surf.pixels[i])}) or its normal is not finite "
                         "(G-buffer position / geometric_normal)")


