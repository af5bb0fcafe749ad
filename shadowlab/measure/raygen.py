"""Shadow rays of the ray-traced reference (Numba kernels and their wrappers).

The kernels take light samples from :mod:`shadowlab.measure.lightsamples` (the one
implementation of their positions) and write

* shadow rays straight into preallocated float32 buffers in the form Embree takes them
  (:func:`generate_rays`): origin, unit direction and inclusive ``tfar``, only for
  samples in front of the surface, packed pixel by pixel, without a float64 temporary
  per ray: each pixel's samples (or, for the hard reference, a batch of pixels' single
  rays) go densely through a loop LLVM vectorises, then are packed;

and :func:`block_visibility` reduces Embree's per-ray verdicts to per-pixel visibility;
:func:`covered_pixels` finds a block's covered G-buffer pixels. The hard reference of a
G-buffer (one ray per covered pixel) has a path of its own, :class:`HardBlocks`: per block
of pixels, one pass finds the runs of covered pixels and writes each run's rays straight
into their slots through one vectorised loop (no gather, no packing), then one more call
scatters Embree's verdicts to the pixels.

Bit-exactness
-------------
The float32 rays are the bits the NumPy reference of shadowlab 0.1 produced (and
``tests/test_raygen.py`` checks it on random inputs): every float64 expression is
evaluated in the same order as its NumPy counterpart, which was

* ``origin = p + offset * n``, ``d = target - origin`` (a directional light: ``d`` is the
  sample direction), ``|d| = sqrt((dx*dx + dy*dy) + dz*dz)`` (``np.linalg.norm``);
* the behind-surface test ``n . to_light > 0`` summed as ``(nx*tx + nz*tz) + ny*ty``,
  the order ``np.einsum("pk,psk->ps")`` used (NumPy 2.4, x86-64): the sign of a sum
  that cancels depends on it;
* Embree's ray: ``float32(origin)``, ``float32(d / |d|)`` and
  ``tfar = nextafter(float32(tmax * |d|), 0)`` with ``tmax = 1`` (a ray ends at its light
  sample) or ``inf`` (directional: ``tfar`` = the largest float32);
* no fused multiply-add (Numba does not contract without ``fastmath``).

Sample order: pixel by pixel, samples ``k = 0 .. n-1`` within a pixel, the stratum of
sample ``k`` being column ``k % C``, row ``k // C`` of the ``R x C`` grid.
"""
from __future__ import annotations

import math
from typing import NamedTuple, Optional

import numpy as np
from numba import njit

from ..vocab.constants import DIRECTIONAL, SPOT
from ..vocab.errors import ParameterError
from .lightsamples import (LightSampling, Surface, check_range, disk_frame, jitter, on_directions, on_disk, on_square,
                           pixel_hash, point_at, raise_for_point, stratum_point)

__all__ = ["RayBuffers", "covered_pixels", "allocate_rays", "generate_rays", "block_visibility", "HardBlocks",
           "hard_block_rays", "hard_block_visibility", "STATUS_BEHIND",
           "STATUS_FREE", "STATUS_TRACED", "BYTES_PER_RAY", "BYTES_PER_PIXEL", "HARD_BYTES_PER_RAY"]

#: Per-sample outcome written by :func:`generate_rays` when asked: behind the surface (not
#: traced, not visible), at the ray origin (not traced, visible), traced (visible unless hit).
STATUS_BEHIND, STATUS_FREE, STATUS_TRACED = 0, 1, 2

#: Bytes of ray buffers per ray: origin and direction (6 float32), tfar, Embree's verdict
#: (int32 from embreex, then bool); and per pixel of a block: its index, traced and free counts.
BYTES_PER_RAY = 6 * 4 + 4 + 4 + 1
BYTES_PER_PIXEL = 8 + 4 + 4
#: Bytes per ray of the hard reference beyond BYTES_PER_RAY: the ray's pixel (int32).
HARD_BYTES_PER_RAY = 4


class RayBuffers(NamedTuple):
    """Preallocated float32 rays of one block, as Embree takes them, and per-pixel counts.

    origins, directions: (R, 3) float32 (unit directions); tfar: (R,) float32, inclusive;
    traced: (B,) int32 rays written per pixel; free: (B,) int32 samples of the pixel at
    the ray origin (visible without tracing). R >= B * n for a block of B pixels.
    """

    origins: np.ndarray
    directions: np.ndarray
    tfar: np.ndarray
    traced: np.ndarray
    free: np.ndarray


# ---------------------------------------------------------------------------- rays
class _Scratch(NamedTuple):
    """Rays before packing (a pixel's samples, or a batch of pixels' single rays): float32
    unit direction, tmax * |d|, status, and origin (single rays only)."""

    dx: np.ndarray
    dy: np.ndarray
    dz: np.ndarray
    tf: np.ndarray
    status: np.ndarray
    ox: np.ndarray
    oy: np.ndarray
    oz: np.ndarray


#: Pixels per batch of the hard (one ray per pixel) path of generate_rays, and covered pixels
#: per run of the hard reference's block kernel (its status scratch stays in L1).
_HARD_BATCH = _HARD_RUN = 256
#: Eight covered pixels: a word of a bool mask whose eight bytes are all 1.
_ALL_COVERED = np.uint64(0x0101010101010101)


@njit(cache=True, nogil=True, error_model="numpy")
def _finite(p, nv):
    return (np.isfinite(p[0]) & np.isfinite(p[1]) & np.isfinite(p[2]) & np.isfinite(nv[0])
            & np.isfinite(nv[1]) & np.isfinite(nv[2]))


@njit(cache=True, nogil=True, error_model="numpy")
def _shadow_ray(p, nrm, o, t, directional):
    """The ray from origin o of surface point p (normal nrm) to target t, or along the unit
    direction t if ``directional``: (status, float32 unit direction x, y, z, float64 |d|).
    The one implementation of the ray (every kernel's rays come from here)."""
    if directional:
        lx, ly, lz = t
        dx, dy, dz = t
    else:
        lx, ly, lz = t[0] - p[0], t[1] - p[1], t[2] - p[2]
        dx, dy, dz = t[0] - o[0], t[1] - o[1], t[2] - o[2]
    front = (nrm[0] * lx + nrm[2] * lz) + nrm[1] * ly > 0.0
    length = math.sqrt((dx * dx + dy * dy) + dz * dz)
    status = np.int8(front) * (np.int8(1) + np.int8(length > 0.0))
    return status, np.float32(dx / length), np.float32(dy / length), np.float32(dz / length), length


@njit(cache=True, nogil=True, error_model="numpy")
def _ray(S, k, p, nrm, o, t, directional):
    """Sample k with target t seen from point p (normal nrm, ray origin o) into scratch S."""
    status, ux, uy, uz, length = _shadow_ray(p, nrm, o, t, directional)
    S.status[k] = status
    S.dx[k] = ux
    S.dy[k] = uy
    S.dz[k] = uz
    S.tf[k] = np.float32(np.inf) if directional else np.float32(length)


@njit(cache=True, nogil=True, error_model="numpy")
def _pixel_samples(L, S, p, nrm, o, ph):
    """All n samples of one pixel into S; one loop per light model so that LLVM vectorises
    the square and directional ones (the disk's cos/sin are scalar calls)."""
    if not L.soft:
        _ray(S, 0, p, nrm, o, L.centre, L.kind == DIRECTIONAL)
        return
    cols = L.cols
    if L.kind == SPOT:
        for row in range(L.rows):
            for col in range(cols):
                ju, jv = jitter(ph, row * cols + col)
                su, sv = stratum_point(L, row, col, ju, jv)
                _ray(S, row * cols + col, p, nrm, o, on_square(L, su, sv), False)
    elif L.kind == DIRECTIONAL:
        for row in range(L.rows):
            for col in range(cols):
                ju, jv = jitter(ph, row * cols + col)
                su, sv = stratum_point(L, row, col, ju, jv)
                _ray(S, row * cols + col, p, nrm, o, on_directions(L, su, sv), True)
    else:
        t1, t2 = disk_frame(L, p[0], p[1], p[2])
        for row in range(L.rows):
            for col in range(cols):
                ju, jv = jitter(ph, row * cols + col)
                su, sv = stratum_point(L, row, col, ju, jv)
                _ray(S, row * cols + col, p, nrm, o, on_disk(L, t1, t2, su, sv), False)


@njit(cache=True, nogil=True, error_model="numpy")
def _round_down_tfar(tf_bits, m):
    """Embree's tfar is inclusive: nextafter(tmax * |d|, 0), i.e. bits - 1 for a float32 > 0."""
    for k in range(m):
        tf_bits[k] -= np.uint32(tf_bits[k] != 0)


@njit(cache=True, nogil=True, error_model="numpy")
def _soft_kernel(L, surf, lo, hi, offset, rays, status, S):
    """n samples per pixel: each pixel's samples densely into S, then packed."""
    points, normals, rows, pixels = surf
    o32, d32, tf32, traced, free = rays
    n = L.n
    tf_bits = S.tf.view(np.uint32)
    with_status = status.shape[0] > 0
    r = 0
    for i in range(lo, hi):
        if not 0 <= rows[i] < points.shape[0]:
            return -1 - i
        p, nv = point_at(points, rows[i]), point_at(normals, rows[i])
        if not _finite(p, nv):
            return -1 - i
        o = (p[0] + offset * nv[0], p[1] + offset * nv[1], p[2] + offset * nv[2])
        _pixel_samples(L, S, p, nv, o, pixel_hash(L.seed_hash, pixels[i]))
        _round_down_tfar(tf_bits, n)
        ox, oy, oz = np.float32(o[0]), np.float32(o[1]), np.float32(o[2])
        r0 = r
        n_free = 0
        for k in range(n):
            state = S.status[k]
            if state == STATUS_TRACED:
                o32[r, 0], o32[r, 1], o32[r, 2] = ox, oy, oz
                d32[r, 0], d32[r, 1], d32[r, 2] = S.dx[k], S.dy[k], S.dz[k]
                tf32[r] = S.tf[k]
                r += 1
            elif state == STATUS_FREE:
                n_free += 1
            if with_status:
                status[i - lo, k] = state
        traced[i - lo] = r - r0
        free[i - lo] = n_free
    return r


@njit(cache=True, nogil=True, error_model="numpy")
def _hard_kernel(L, surf, lo, hi, offset, rays, status, S):
    """One ray per pixel (to the light centre): a batch of pixels' points and normals
    gathered into contiguous G, their rays densely into S (a loop LLVM vectorises: no
    gather, no early exit), then packed."""
    points, normals, rows, _ = surf
    o32, d32, tf32, traced, free = rays
    G = np.empty((6, _HARD_BATCH))
    tf_bits = S.tf.view(np.uint32)
    with_status = status.shape[0] > 0
    directional = L.kind == DIRECTIONAL
    r = 0
    for b in range(lo, hi, _HARD_BATCH):
        m = min(_HARD_BATCH, hi - b)
        for j in range(m):
            q = rows[b + j]
            if not 0 <= q < points.shape[0]:
                return -1 - (b + j)
            G[0, j], G[1, j], G[2, j] = points[q, 0], points[q, 1], points[q, 2]
            G[3, j], G[4, j], G[5, j] = normals[q, 0], normals[q, 1], normals[q, 2]
        finite = True
        for j in range(m):
            p, nv = (G[0, j], G[1, j], G[2, j]), (G[3, j], G[4, j], G[5, j])
            finite &= _finite(p, nv)
            o = (p[0] + offset * nv[0], p[1] + offset * nv[1], p[2] + offset * nv[2])
            _ray(S, j, p, nv, o, L.centre, directional)
            S.ox[j], S.oy[j], S.oz[j] = np.float32(o[0]), np.float32(o[1]), np.float32(o[2])
        if not finite:
            for j in range(m):
                if not _finite((G[0, j], G[1, j], G[2, j]), (G[3, j], G[4, j], G[5, j])):
                    return -1 - (b + j)
        _round_down_tfar(tf_bits, m)
        for j in range(m):
            state = S.status[j]
            if state == STATUS_TRACED:
                o32[r, 0], o32[r, 1], o32[r, 2] = S.ox[j], S.oy[j], S.oz[j]
                d32[r, 0], d32[r, 1], d32[r, 2] = S.dx[j], S.dy[j], S.dz[j]
                tf32[r] = S.tf[j]
                r += 1
            traced[b + j - lo] = np.int32(state == STATUS_TRACED)
            free[b + j - lo] = np.int32(state == STATUS_FREE)
            if with_status:
                status[b + j - lo, 0] = state
    return r


@njit(cache=True, nogil=True, error_model="numpy")
def _tfar_bits(length):
    """Embree's inclusive tfar of a ray ending at ``length`` (float64): the bits of
    nextafter(float32(length), 0), i.e. float32(length)'s bits - 1 unless they are 0."""
    bits = np.float32(length).view(np.uint32)
    return bits - np.uint32(bits != 0)


@njit(cache=True, nogil=True, error_model="numpy")
def _hard_slot(p3, n3, j, centre, directional, offset, o3, d3, tf, status):
    """Ray j of a run of _hard_runs_kernel into its slot; (1 if traced else 0, origin finite)."""
    p = (np.float64(p3[3 * j]), np.float64(p3[3 * j + 1]), np.float64(p3[3 * j + 2]))
    nv = (np.float64(n3[3 * j]), np.float64(n3[3 * j + 1]), np.float64(n3[3 * j + 2]))
    o = (p[0] + offset * nv[0], p[1] + offset * nv[1], p[2] + offset * nv[2])
    state, ux, uy, uz, length = _shadow_ray(p, nv, o, centre, directional)
    status[j] = state
    o3[3 * j], o3[3 * j + 1], o3[3 * j + 2] = np.float32(o[0]), np.float32(o[1]), np.float32(o[2])
    d3[3 * j], d3[3 * j + 1], d3[3 * j + 2] = ux, uy, uz
    tf[j] = _tfar_bits(np.inf if directional else length)
    return np.int64(state == STATUS_TRACED), np.isfinite((o[0] + o[1]) + o[2])


@njit(cache=True, nogil=True, error_model="numpy")
def _hard_runs_kernel(points, normals, mask, words, lo, hi, centre, directional, offset, o32, d32, tf_bits, ray_pixel,
                      vis):
    """The hard reference of the G-buffer pixels lo..hi in one pass over them (points,
    normals and the ray buffers flat: (3 x pixels,) and (3 x rays,)): runs of uncovered
    pixels get vis = 1 (eight at a time where a word of the mask is clear); each run of up
    to _HARD_RUN covered ones (eight at a time where a word is all covered) has its rays
    written in place, which is all when they are all traced (the usual case); otherwise
    each untraced pixel gets vis (0 behind the surface, 1 at the origin) and its slot the
    run's last traced ray, so that the traced rays come first. A non-finite point or normal
    makes the origin, so the sum of its coordinates, non-finite (one test per ray instead
    of six); a run so flagged is checked input by input (finite inputs overflowing in
    float64 pass). Returns the rays written, or -1 - pixel for a non-finite covered point
    or normal. ``words``: the mask's first 8 x len(words) bytes as uint64."""
    status = np.empty(_HARD_RUN, np.int8)
    r = 0
    i = lo
    while i < hi:
        while i < hi and not mask[i]:
            if i & 7 == 0 and i + 8 <= hi and words[i >> 3] == 0:
                for k in range(i, i + 8):
                    vis[k] = 1.0
                i += 8
            else:
                vis[i] = 1.0
                i += 1
        a = i
        end = min(hi, a + _HARD_RUN)
        while i < end and mask[i]:
            i += 8 if i & 7 == 0 and i + 8 <= end and words[i >> 3] == _ALL_COVERED else 1
        m = i - a
        if m == 0:
            break
        # The run's rays at slots r..r+m-1 whatever their status: flat arrays sliced so that
        # every access has unit stride, no gather and no branch (one loop per light model, the
        # model a constant in each): LLVM vectorises the loops, interleaved loads and stores
        # included. (Written here, not in a function of their own: Numba optimises a callee's
        # code again in each caller, and these loops are most of the kernel's compile time.)
        p3, n3 = points[3 * a:3 * i], normals[3 * a:3 * i]
        o3, d3, tf = o32[3 * r:3 * (r + m)], d32[3 * r:3 * (r + m)], tf_bits[r:r + m]
        finite = True
        traced = 0
        if directional:
            for j in range(m):
                t, f = _hard_slot(p3, n3, j, centre, True, offset, o3, d3, tf, status)
                traced += t
                finite &= f
        else:
            for j in range(m):
                t, f = _hard_slot(p3, n3, j, centre, False, offset, o3, d3, tf, status)
                traced += t
                finite &= f
        rp = ray_pixel[r:r + m]
        for j in range(m):
            rp[j] = np.int32(a + j)
        if not finite:
            for q in range(a, i):
                if not _finite((points[3 * q], points[3 * q + 1], points[3 * q + 2]),
                               (normals[3 * q], normals[3 * q + 1], normals[3 * q + 2])):
                    return -1 - q
        if traced == m:
            r += m
            continue
        # Each hole (an untraced pixel) takes the run's last traced ray: one move per hole.
        j, last = 0, m - 1
        while j <= last:
            if status[j] == STATUS_TRACED:
                j += 1
                continue
            vis[a + j] = 0.0 if status[j] == STATUS_BEHIND else 1.0
            while last > j and status[last] != STATUS_TRACED:
                vis[a + last] = 0.0 if status[last] == STATUS_BEHIND else 1.0
                last -= 1
            if last == j:
                break
            w, k = r + j, r + last
            for c in range(3):
                o32[3 * w + c], d32[3 * w + c] = o32[3 * k + c], d32[3 * k + c]
            tf_bits[w], ray_pixel[w] = tf_bits[k], ray_pixel[k]
            j, last = j + 1, last - 1
        r += traced
    return r


@njit(cache=True, nogil=True, error_model="numpy")
def _hard_scatter_kernel(blocked, ray_pixel, vis):
    """vis[ray_pixel[k]] = 0 if ray k is blocked else 1; -1 - k if its pixel is outside vis."""
    for k in range(blocked.size):
        p = ray_pixel[k]
        if not 0 <= p < vis.size:
            return -1 - k
        vis[p] = 0.0 if blocked[k] else 1.0
    return 0


@njit(cache=True, nogil=True, error_model="numpy")
def _rays_kernel(L, surf, lo, hi, offset, rays, status):
    """Rays of surface points lo..hi packed into ``rays``; returns the number written, or
    -1 - i if point i or its normal is not finite."""
    m = L.n if L.soft else _HARD_BATCH
    S = _Scratch(np.empty(m, np.float32), np.empty(m, np.float32), np.empty(m, np.float32), np.empty(m, np.float32),
                 np.empty(m, np.int8), np.empty(m, np.float32), np.empty(m, np.float32), np.empty(m, np.float32))
    if L.soft:
        return _soft_kernel(L, surf, lo, hi, offset, rays, status, S)
    return _hard_kernel(L, surf, lo, hi, offset, rays, status, S)


@njit(cache=True, nogil=True, error_model="numpy")
def _visibility_kernel(blocked, traced, free, n, pixels, lo, hi, vis):
    """Per-pixel visible fraction; -1 if ``blocked`` is short, -2 - i if pixel i is outside vis."""
    # count / n, bit for bit: for a power of two n it is count * (1 / n).
    exact_inverse = n & (n - 1) == 0
    inv = 1.0 / n
    r = 0
    for i in range(lo, hi):
        t = np.int64(traced[i - lo])
        if r + t > blocked.size:
            return -1
        if not 0 <= pixels[i] < vis.size:
            return -2 - i
        seen = t + free[i - lo]
        if t == 1:  # the hard reference: no loop
            seen -= np.int64(blocked[r])
        else:
            for j in range(r, r + t):
                seen -= np.int64(blocked[j])
        r += t
        count = np.float64(seen)
        vis[pixels[i]] = np.float32(count * inv if exact_inverse else count / n)
    return 0


@njit(cache=True, nogil=True, error_model="numpy")
def _covered_kernel(mask, lo, limit, out):
    """Flat indices of the next ``limit`` covered pixels from ``lo`` into out; (count, end)."""
    m = 0
    for i in range(lo, mask.size):
        if mask[i]:
            out[m] = i
            m += 1
            if m == limit:
                return m, i + 1
    return m, mask.size


# -------------------------------------------------------------------------- wrappers
def covered_pixels(mask: np.ndarray, lo: int, limit: int, out: np.ndarray) -> tuple[int, int]:
    """The next ``limit`` covered pixels of the flat bool ``mask`` from ``lo``: their flat
    indices into ``out`` (int64, at least ``limit`` long). Returns (count, end): ``end`` is
    the pixel after the last one taken, or ``mask.size`` if fewer than ``limit`` are left."""
    lo, limit = int(lo), int(limit)
    if mask.dtype != np.bool_ or mask.ndim != 1 or not 0 <= lo <= mask.size:
        raise ParameterError(f"mask must be a flat bool array holding pixel {lo}, got {mask.dtype} {mask.shape}")
    if out.dtype != np.int64 or out.ndim != 1 or not 1 <= limit <= out.size:
        raise ParameterError(f"out must be int64 with at least limit = {limit} >= 1 entries, "
                             f"got {out.dtype} {out.shape}")
    m, end = _covered_kernel(mask, lo, limit, out)
    return int(m), int(end)


def allocate_rays(pixels: int, n: int) -> RayBuffers:
    """Ray buffers for blocks of up to ``pixels`` pixels with ``n`` samples each."""
    rays = int(pixels) * int(n)
    return RayBuffers(np.empty((rays, 3), np.float32), np.empty((rays, 3), np.float32), np.empty(rays, np.float32),
                      np.empty(int(pixels), np.int32), np.empty(int(pixels), np.int32))


def generate_rays(L: LightSampling, surf: Surface, lo: int, hi: int, offset: float, rays: RayBuffers,
                  status: Optional[np.ndarray] = None) -> int:
    """Shadow rays of surface points ``lo:hi`` into ``rays``; returns how many were written.

    offset: origin shift along the normal (world units). A sample behind the surface
    (``n . to_light <= 0``) gets no ray; nor does one at the ray origin (``free``).
    ParameterError if a point or normal of the range is not finite.
    ``status``, if given, (hi - lo, n) int8, receives STATUS_BEHIND / STATUS_FREE /
    STATUS_TRACED per sample.
    """
    lo, hi = check_range(surf, lo, hi)
    if rays.origins.shape[0] < (hi - lo) * L.n or rays.traced.shape[0] < hi - lo:
        raise ParameterError(f"ray buffers hold {rays.origins.shape[0]} rays, {rays.traced.shape[0]} pixels; "
                             f"{hi - lo} pixels x {L.n} samples do not fit")
    if status is None:
        status = _NO_STATUS
    elif status.dtype != np.int8 or status.shape != (hi - lo, L.n):
        raise ParameterError(f"status must be int8 {(hi - lo, L.n)}, got {status.dtype} {status.shape}")
    r = int(_rays_kernel(L, surf, lo, hi, float(offset), rays, status))
    raise_for_point(surf, r)
    return r


_NO_STATUS = np.empty((0, 0), dtype=np.int8)


class HardBlocks:
    """The hard reference of one G-buffer, block by block: the inputs are checked and
    flattened once, so that a block costs its kernels' dispatch and little more.

    L: the hard LightSampling; points, normals: the G-buffer's (H*W, 3) float32/float64
    world-space position and geometric normal; mask: (H*W,) bool coverage; offset: the ray
    origin shift along the normal (world units); vis: (H*W,) float32, the visibility written.
    """

    def __init__(self, L: LightSampling, points: np.ndarray, normals: np.ndarray, mask: np.ndarray, offset: float,
                 vis: np.ndarray):
        size = mask.shape[0] if mask.ndim == 1 else -1
        if mask.dtype != np.bool_ or size < 0 or vis.dtype != np.float32 or vis.shape != (size,) \
                or not vis.flags.c_contiguous:
            raise ParameterError(f"mask and vis must be flat bool and float32 arrays of one size, got {mask.dtype} "
                                 f"{mask.shape} and {vis.dtype} {vis.shape}")
        if points.shape != (size, 3) or normals.shape != points.shape or points.dtype != normals.dtype \
                or points.dtype not in (np.float32, np.float64):
            raise ParameterError(f"points and normals must be float ({size}, 3) arrays, got {points.dtype} "
                                 f"{points.shape} and {normals.dtype} {normals.shape}")
        if L.soft:
            raise ParameterError("hard_block_rays traces the hard reference (one sample per pixel)")
        flat = np.ascontiguousarray(mask)
        self.size, self.vis = size, vis
        self._inputs = (np.ascontiguousarray(points).reshape(-1), np.ascontiguousarray(normals).reshape(-1), flat,
                        flat[:size - size % 8].view(np.uint64))
        self._light = (L.centre, L.kind == DIRECTIONAL, float(offset))

    def rays(self, lo: int, hi: int, rays: RayBuffers, ray_pixel: np.ndarray) -> int:
        """The rays of pixels ``lo:hi`` (one to the light centre per covered pixel) into
        ``rays``, each ray's pixel into ``ray_pixel`` ((R,) int32), and the visibility of the
        pixels that need no tracing into vis: 1 off the mask or at the ray origin, 0 behind the
        surface (a traced pixel's value is set by :meth:`scatter` from Embree's verdict).
        ``rays`` and ``ray_pixel`` hold at least ``hi - lo`` rays. Returns the number of rays
        written; ParameterError if a covered point or normal of the range is not finite. The
        rays are bit for bit those of :func:`generate_rays`, in pixel order but where a run of
        covered pixels holds an untraced one: its slot takes the run's last ray."""
        lo, hi = int(lo), int(hi)
        if not 0 <= lo <= hi <= self.size:
            raise ParameterError(f"range {lo}:{hi} outside the {self.size} pixels")
        if rays.origins.shape[0] < hi - lo or ray_pixel.dtype != np.int32 or ray_pixel.shape[0] < hi - lo:
            raise ParameterError(f"ray buffers ({rays.origins.shape[0]} rays, ray_pixel {ray_pixel.dtype} "
                                 f"{ray_pixel.shape}) do not hold the {hi - lo} pixels' rays")
        r = int(_hard_runs_kernel(*self._inputs, lo, hi, *self._light, rays.origins.reshape(-1),
                                  rays.directions.reshape(-1), rays.tfar.view(np.uint32), ray_pixel, self.vis))
        if r < 0:
            raise ParameterError(f"surface point of pixel {-1 - r} or its normal is not finite "
                                 "(G-buffer position / geometric_normal)")
        return r

    def scatter(self, blocked: np.ndarray, ray_pixel: np.ndarray) -> None:
        """Embree's verdicts on the rays of :meth:`rays` into vis (:func:`hard_block_visibility`)."""
        hard_block_visibility(blocked, ray_pixel, self.vis)


def hard_block_rays(L: LightSampling, points: np.ndarray, normals: np.ndarray, mask: np.ndarray, lo: int, hi: int,
                    offset: float, rays: RayBuffers, ray_pixel: np.ndarray, vis: np.ndarray) -> int:
    """The hard reference's rays of G-buffer pixels ``lo:hi`` into ``rays`` and ``ray_pixel``,
    and the visibility of the pixels that need no tracing into ``vis``: one block of
    :class:`HardBlocks` (its arguments, and :meth:`HardBlocks.rays`'s)."""
    return HardBlocks(L, points, normals, mask, offset, vis).rays(lo, hi, rays, ray_pixel)


def hard_block_visibility(blocked: np.ndarray, ray_pixel: np.ndarray, vis: np.ndarray) -> None:
    """``vis[ray_pixel[k]]`` = 0 if ray k of :func:`hard_block_rays` is blocked, else 1.

    blocked: (R,) bool Embree verdicts, ray_pixel: at least R int32 pixels, vis: flat float32.
    """
    if blocked.dtype != np.bool_ or blocked.ndim != 1 or ray_pixel.dtype != np.int32 \
            or ray_pixel.shape[0] < blocked.size or vis.dtype != np.float32 or vis.ndim != 1:
        raise ParameterError(f"blocked must be 1-D bool, ray_pixel int32 as long, vis flat float32; got "
                             f"{blocked.dtype} {blocked.shape}, {ray_pixel.dtype} {ray_pixel.shape}, "
                             f"{vis.dtype} {vis.shape}")
    code = int(_hard_scatter_kernel(blocked, ray_pixel, vis))
    if code < 0:
        raise ParameterError(f"pixel {int(ray_pixel[-1 - code])} of ray {-1 - code} outside the {vis.size} of vis")


def block_visibility(blocked: np.ndarray, rays: RayBuffers, n: int, surf: Surface, lo: int, hi: int,
                     vis: np.ndarray) -> None:
    """``vis[surf.pixels[i]]`` = visible fraction of point i's n samples, for i in lo:hi.

    blocked: (R,) bool Embree verdicts of the rays :func:`generate_rays` wrote for lo:hi
    (``R`` = its return value); vis: flat float32 image. Behind-surface samples count as
    not visible, samples at the origin as visible.
    """
    lo, hi = check_range(surf, lo, hi)
    if blocked.dtype != np.bool_ or blocked.ndim != 1:
        raise ParameterError(f"blocked must be a 1-D bool array, got {blocked.dtype} {blocked.shape}")
    if vis.dtype != np.float32 or vis.ndim != 1:
        raise ParameterError(f"vis must be a flat float32 array, got {vis.dtype} {vis.shape}")
    if rays.traced.shape[0] < hi - lo:
        raise ParameterError(f"ray buffers hold {rays.traced.shape[0]} pixels, not {hi - lo}")
    code = int(_visibility_kernel(blocked, rays.traced, rays.free, int(n), surf.pixels, lo, hi, vis))
    if code == -1:
        raise ParameterError(f"blocked ({blocked.size}) is shorter than the rays of {lo}:{hi}")
    if code < -1:
        raise ParameterError(f"pixel {int(surf.pixels[-2 - code])} of point {-2 - code} outside the {vis.size} of vis")
