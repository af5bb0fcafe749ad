"""Ray-traced reference (ground-truth) light visibility for a G-buffer.

For every covered pixel of a G-buffer, :func:`reference_visibility` shoots
shadow rays from the pixel's world-space surface point to the light and
returns the fraction of them that reach it (1 = fully lit, 0 = fully
shadowed).  It is the physical truth that shadow-mapping techniques are
measured against, so it deliberately ignores anything a shadow map
approximates:

* **No light frustum.**  A spot light is treated as emitting in every
  direction (no cone / field-of-view clipping, no near/far planes); a pixel
  outside the shadow-map frustum is lit if nothing blocks it.
* **No bias.**  The only offset is a tiny origin shift along the geometric
  normal (:data:`RAY_OFFSET_REL`), needed because the G-buffer stores surface
  points in float32 and Embree works in float32.
* **Unweighted visibility.**  The result is the fraction of the light's *area*
  (spot, point) or *solid-angle square* (directional) that is visible, sampled
  uniformly; no cosine, distance fall-off or emission profile is applied.

Light models (all vectors world space, lengths world units)
----------------------------------------------------------
``spot``
    Square area light of side ``light.size`` centred at ``light.position``
    and spanned by ``right`` and ``up`` of ``light.basis()``.
``point``
    Sphere of diameter ``light.size`` at ``light.position``, approximated as
    seen from each surface point by the disk of the same diameter centred at
    ``position`` and perpendicular to the direction surface -> light centre.
``directional``
    Light at infinity covering the square of directions
    ``normalize(-forward + u*right + v*up)``, ``u, v in [-tan(θ/2), tan(θ/2)]``
    with ``θ = light.angular_size_deg``; ``position`` is unused.

Sampling
--------
``samples == 1`` gives the *hard* reference: one ray to the light centre
(``position``, or direction ``-forward``).  ``samples = N > 1`` gives the soft
reference: an ``R x C`` stratified (jittered) grid over the light's square
parameter domain, where ``R`` is the largest divisor of N with ``R <= sqrt(N)``
and ``C = N / R``.  Any N is accepted; a perfect square (16, 64, 256, ...)
gives square strata and the best stratification, a prime N degenerates to
``1 x N`` strata (still unbiased).  For the point light the square is mapped
to the disk with Shirley & Chiu's area-preserving concentric map, which keeps
the strata compact.  Lights of zero extent (``size == 0`` or
``angular_size_deg == 0``) with N > 1 return exactly the hard result.

Jitter is a counter-based hash of ``(seed, flat pixel index y*W + x, sample
index, dimension)`` -- no sequential RNG stream -- so the result is
bit-identical for any chunk size or thread count.

Implementation
--------------
:mod:`shadowlab.measure.lightsamples` holds the one implementation of the samples and
:mod:`shadowlab.measure.raygen` the rays (Numba kernels writing float32 rays straight
into preallocated buffers, and reducing Embree's verdicts to pixels).
:func:`reference_visibility` runs blocks of pixels on the ray caster's threads, each
block generated, traced by Embree and reduced to per-pixel visibility on the same
thread (both Numba and Embree release the GIL), so the rays in flight -- the memory --
are bounded by ``chunk_rays`` whatever the number of pixels and samples.
:func:`trace_light_samples` yields per-sample data from the same kernels.

A light sample behind the surface, ``dot(geometric_normal, s - p) <= 0``
(for a directional light ``dot(geometric_normal, d) <= 0``), counts as
occluded.  The geometric normal is the G-buffer's, i.e. oriented towards the
camera, so a surface lit only from its far side is shadowed (opaque surfaces).
"""

from __future__ import annotations

import math
import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Iterator, NamedTuple, Optional

import numpy as np

from ..vocab.constants import LIGHT_TYPES
from ..vocab.errors import ParameterError
from ..vocab.params import check_samples, check_seed
from .lightsamples import grid_shape, hash_uniforms, light_targets, make_sampling, make_surface
from .raygen import (BYTES_PER_PIXEL, BYTES_PER_RAY, HARD_BYTES_PER_RAY, STATUS_FREE, STATUS_TRACED, HardBlocks,
                     allocate_rays, block_visibility, covered_pixels, generate_rays)
from .raytrace import RayCaster

__all__ = ["RAY_OFFSET_REL", "REFERENCE_CHUNK_RAYS", "reference_visibility", "stratified_grid_shape",
           "sample_uniforms", "light_params", "has_extent", "light_samples", "trace_light_samples", "SampleChunk"]

#: Shadow-ray origins are moved off the surface along the geometric normal by
#: ``RAY_OFFSET_REL * scene.scale`` world units (``scene.scale`` = diagonal of
#: the scene's bounding box).  It must dominate the float32 rounding of
#: G-buffer positions and Embree's float32 geometry (~6e-8 relative, see
#: shadowlab.raytrace) while staying far below any feature size that matters:
#: 1e-4 of the scene diagonal is ~1600x the float32 epsilon and e.g. 0.1 mm in
#: a 1 m scene.  Contact shadows thinner than this offset are lost.
RAY_OFFSET_REL: float = 1e-4

#: Shadow rays in flight at once (pixels x samples, all worker threads together): the
#: float32 ray buffers take ``raygen.BYTES_PER_RAY`` (33) bytes per ray (plus 16 per pixel
#: of a block), so 2**20 rays keep them near 35 MB.  Does not affect the result.
REFERENCE_CHUNK_RAYS: int = 1 << 20

#: Smallest block of rays a worker thread takes (amortises the per-block call overhead).
_MIN_BLOCK_RAYS: int = 1 << 15
#: Smallest block of pixels of the hard reference. A block costs ~15 us of calls (three
#: kernels and Embree's entry) and, on the demo, ~0.1 ms of tracing per 4096 pixels: the
#: last blocks bound how long one thread waits for the other at the end.
_MIN_HARD_BLOCK_PIXELS: int = 1 << 12


def sample_uniforms(seed: int, pixel: np.ndarray, sample: np.ndarray, dim: int) -> np.ndarray:
    """Counter-based uniform numbers in [0, 1), float64.

    A pure function of ``(seed, pixel, sample, dim)`` (broadcast together):
    the same counters always give the same number, whatever the evaluation
    order, chunking or threading (splitmix64 rounds over the four counters).
    """
    return hash_uniforms(seed, pixel, sample, dim)


def stratified_grid_shape(n: int) -> tuple[int, int]:
    """(rows, cols) of the stratified grid used for ``n`` samples.

    rows = largest divisor of n that is <= sqrt(n), cols = n // rows.
    """
    return grid_shape(n)


# ---------------------------------------------------------------- validation
def light_params(light, hard: bool = False) -> dict:
    """Read and validate the light fields used here (float64 world space).

    ``hard``: only those the hard reference reads -- a spot light's basis (``right``, ``up``,
    ``forward``, which ``light.basis()`` computes with two cross products: most of this
    function's time) is left out, as it only spans the square of the soft samples."""
    ltype = getattr(light, "type", None)
    if ltype not in LIGHT_TYPES:
        raise ParameterError(f"light.type must be one of {LIGHT_TYPES}, got {ltype!r}")
    p = {"type": ltype}
    if ltype in ("spot", "point"):
        pos = np.asarray(light.position, dtype=np.float64)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            raise ParameterError(f"light.position must be a finite (3,) vector, got {light.position!r}")
        size = float(getattr(light, "size", 0.0) or 0.0)
        if not (math.isfinite(size) and size >= 0.0):
            raise ParameterError(f"light.size must be finite and >= 0, got {size}")
        p.update(position=pos, size=size)
    if ltype == "directional" or (ltype == "spot" and not hard):
        basis = [np.asarray(v, dtype=np.float64) for v in light.basis()]
        if len(basis) != 3 or any(v.shape != (3,) or not np.all(np.isfinite(v)) for v in basis):
            raise ParameterError("light.basis() must return three finite (3,) vectors (right, up, forward)")
        p.update(right=basis[0], up=basis[1], forward=basis[2])
    if ltype == "directional":
        theta = float(getattr(light, "angular_size_deg", 0.0) or 0.0)
        if not (math.isfinite(theta) and 0.0 <= theta < 180.0):
            raise ParameterError(f"light.angular_size_deg must be in [0, 180), got {theta}")
        p.update(half_tan=math.tan(math.radians(theta) / 2.0))
    return p


def has_extent(lp: dict) -> bool:
    """True when the light has an area (or angular) extent: soft shadows are possible."""
    if lp["type"] == "directional":
        return lp["half_tan"] > 0.0
    return lp["size"] > 0.0


# -------------------------------------------------------------- ray building
def light_samples(lp: dict, pts: np.ndarray, pix: np.ndarray, n: int, seed: int, soft: bool):
    """Light samples for P surface points (P, 3) with flat pixel indices ``pix`` (P,), n each.

    Returns ``(targets (P, n, 3), is_direction)``: points on the light, or, for
    a directional light, unit directions towards it (``is_direction`` True).
    """
    pts = np.ascontiguousarray(pts, dtype=np.float64)
    pix = np.ascontiguousarray(pix, dtype=np.int64)
    surf = make_surface(pts, pts, np.arange(pix.size, dtype=np.int64), pix)
    return light_targets(make_sampling(lp, n, soft, seed), surf, 0, pix.size), lp["type"] == "directional"


class SampleChunk(NamedTuple):
    """One chunk of traced light samples: surface points ``lo:hi`` of the covered pixels.

    pixels: (P,) flat pixel indices; targets: (P, n, 3) points on the light, or unit
    directions towards it when ``is_direction``; to_light: (P, n, 3) from the (un-offset)
    surface point to each target (the direction itself for a directional light);
    visible: (P, n) bool, the sample is in front of the surface and its ray unblocked.
    """

    lo: int
    hi: int
    pixels: np.ndarray
    targets: np.ndarray
    is_direction: bool
    to_light: np.ndarray
    visible: np.ndarray


def trace_light_samples(caster: RayCaster, lp: dict, points: np.ndarray, normals: np.ndarray, pixels: np.ndarray,
                        n: int, seed: int, soft: bool, offset: float, chunk_rays: int, progress: bool = False,
                        stats: Optional[dict] = None) -> Iterator[SampleChunk]:
    """The shadow-ray loop with per-sample data: yields a :class:`SampleChunk` per chunk of
    about ``chunk_rays`` rays (points (P, 3) and geometric normals (P, 3) float64 world space).

    Ray origins are the points moved by ``offset`` world units along the normal; a sample
    behind the surface (n . to_light <= 0) is not traced and counts as not visible. The
    rays are those of :func:`reference_visibility` (same kernels), so the visibility
    agrees with it bit for bit. ``stats``, if given, accumulates ``rays`` and
    ``trace_seconds``.
    """
    points = np.ascontiguousarray(points, dtype=np.float64)
    pixels = np.ascontiguousarray(pixels, dtype=np.int64)
    surf = make_surface(points, np.ascontiguousarray(normals, dtype=np.float64),
                        np.arange(pixels.size, dtype=np.int64), pixels)
    L = make_sampling(lp, n, soft, seed)
    is_dir = lp["type"] == "directional"
    per_chunk = max(1, chunk_rays // n)
    rays = allocate_rays(min(per_chunk, max(1, pixels.size)), n)
    starts = range(0, pixels.size, per_chunk)
    if progress:
        from tqdm.auto import tqdm
        starts = tqdm(starts, total=len(starts), desc="reference rays", unit="chunk")
    for lo in starts:
        hi = min(pixels.size, lo + per_chunk)
        p, pix = points[lo:hi], pixels[lo:hi]
        targets = light_targets(L, surf, lo, hi)
        to_light = targets if is_dir else targets - p[:, None, :]   # from the un-offset point
        status = np.empty((hi - lo, n), dtype=np.int8)
        r = generate_rays(L, surf, lo, hi, offset, rays, status)
        t0 = time.perf_counter()
        blocked = caster.occluded_rays(rays.origins[:r], rays.directions[:r], rays.tfar[:r], threaded=True)
        if stats is not None:
            stats["trace_seconds"] = stats.get("trace_seconds", 0.0) + time.perf_counter() - t0
            stats["rays"] = stats.get("rays", 0) + r
        visible = status == STATUS_FREE                   # a sample at the origin is unblocked
        visible[status == STATUS_TRACED] = ~blocked       # rays are packed in (pixel, sample) order
        yield SampleChunk(lo, hi, pix, targets, is_dir, to_light, visible)


_POOL: Optional[ThreadPoolExecutor] = None
_POOL_LOCK = threading.Lock()


def _pool(workers: int) -> ThreadPoolExecutor:
    """A process-wide pool of at least ``workers`` threads, started once (a thread start per
    call costs as much as a hard reference's setup)."""
    global _POOL
    with _POOL_LOCK:
        if _POOL is None or _POOL._max_workers < workers:
            if _POOL is not None:
                _POOL.shutdown(wait=False)
            _POOL = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="shadowlab-reference")
        return _POOL


def _forget_pool() -> None:  # a forked child has none of the parent's threads
    global _POOL
    _POOL = None


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_pool)


def _trace_blocks(caster: RayCaster, L, points: np.ndarray, normals: np.ndarray, mask: np.ndarray, offset: float,
                  chunk_rays: int, vis: np.ndarray, progress: bool) -> tuple[int, float, int, int]:
    """Visibility of every pixel into ``vis`` (flat float32), block by block.

    points, normals: (H*W, 3) G-buffer channels, mask: (H*W,) coverage. Each of the
    caster's threads takes the next block -- a range of pixels holding a *guided* share,
    1 / (2 * threads), of the covered pixels left, between _MIN_BLOCK_RAYS rays and the
    memory bound, so early blocks are large and the last ones small and the threads
    finish together -- generates its rays into its own float32 buffers, traces them
    (Embree, GIL released) and writes the range of ``vis`` (1 off the mask); at most
    ``chunk_rays`` rays are in flight over all threads. Returns (rays traced, seconds
    inside Embree summed over threads, threads used, bytes of ray buffers).
    """
    n = L.n
    workers = max(1, caster.threads)
    cap = max(1, chunk_rays // (workers * n))     # covered pixels per block: the memory bound
    smallest = min(cap, -(-_MIN_BLOCK_RAYS // n))
    total = int(np.count_nonzero(mask))
    workers = max(1, min(workers, -(-total // smallest)))
    per_block = min(cap, max(1, total), max(smallest, -(-total // (2 * workers))))   # the first block is the largest
    lock = threading.Lock()
    failed = threading.Event()          # one worker's error stops the others
    state = {"pixel": 0, "done": 0}     # next pixel to scan, covered pixels handed out
    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=total, desc="reference rays", unit="px")

    def next_block(index: np.ndarray):
        """(lo, hi, covered count) of the next block, its covered pixels in index; None at the end."""
        with lock:
            lo, done = state["pixel"], state["done"]
            if lo >= mask.size or failed.is_set():
                return None
            size = min(per_block, max(smallest, -(-(total - done) // (2 * workers))))
            m, hi = covered_pixels(mask, lo, size, index)
            if done + m == total:
                hi = mask.size                  # the last block also fills the uncovered tail
            state["pixel"], state["done"] = hi, done + m
            return lo, hi, m

    def worker() -> tuple[int, float]:
        rays = allocate_rays(per_block, n)
        index = np.empty(per_block, dtype=np.int64)
        traced, seconds = 0, 0.0
        while True:
            block = next_block(index)
            if block is None:
                break
            lo, hi, m = block
            try:
                vis[lo:hi] = 1.0
                surf = make_surface(points, normals, index[:m], index[:m])
                r = generate_rays(L, surf, 0, m, offset, rays)
                t0 = time.perf_counter()
                blocked = caster.occluded_rays(rays.origins[:r], rays.directions[:r], rays.tfar[:r])
                seconds += time.perf_counter() - t0
                block_visibility(blocked, rays, n, surf, 0, m, vis)
            except BaseException:
                failed.set()
                raise
            traced += r
            if bar is not None:
                with lock:
                    bar.update(m)
        return traced, seconds

    results = _run_workers(workers, worker, bar)
    buffer_bytes = workers * per_block * (n * BYTES_PER_RAY + BYTES_PER_PIXEL)
    return sum(r for r, _ in results), sum(t for _, t in results), workers, buffer_bytes


def _run_workers(workers: int, worker, bar) -> list:
    """``worker()`` on ``workers`` threads, the calling thread being one; their results. Closes
    the progress bar ``bar`` (or None) whatever happens."""
    try:
        if workers == 1:
            return [worker()]
        futures = [_pool(workers - 1).submit(worker) for _ in range(workers - 1)]
        try:
            results = [worker()]
        finally:
            results_others = [f.result() for f in futures]
        return results + results_others
    finally:
        if bar is not None:
            bar.close()


def _trace_hard_blocks(caster: RayCaster, L, points: np.ndarray, normals: np.ndarray, mask: np.ndarray,
                       offset: float, chunk_rays: int, vis: np.ndarray, progress: bool) -> tuple[int, float, int, int]:
    """:func:`_trace_blocks` for the hard reference (one ray per covered pixel): a block is a
    guided share, 1 / (2 * threads), of the *pixels* left (covered or not, between
    _MIN_HARD_BLOCK_PIXELS and the memory bound), whose rays one kernel call writes in place
    (:meth:`raygen.HardBlocks.rays`, also writing the untraced pixels' visibility), Embree
    traces and one more call scatters to the traced pixels; no pass over the coverage or the
    pixels before it. Returns what _trace_blocks returns."""
    workers = max(1, caster.threads)
    size = mask.size
    cap = max(1, chunk_rays // workers)           # pixels, so rays, per block: the memory bound
    smallest = min(cap, _MIN_HARD_BLOCK_PIXELS)
    workers = max(1, min(workers, -(-size // smallest)))
    per_block = min(cap, max(1, size), max(smallest, -(-size // (2 * workers))))   # the first block is the largest
    lock = threading.Lock()
    failed = threading.Event()          # one worker's error stops the others
    state = {"pixel": 0}                # next pixel to hand out
    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=size, desc="reference rays", unit="px")

    def next_block():
        with lock:
            lo = state["pixel"]
            if lo >= size or failed.is_set():
                return None
            hi = min(size, lo + min(per_block, max(smallest, -(-(size - lo) // (2 * workers)))))
            state["pixel"] = hi
            return lo, hi

    blocks = HardBlocks(L, points, normals, mask, offset, vis)

    def worker() -> tuple[int, float]:
        rays = allocate_rays(per_block, 1)
        ray_pixel = np.empty(per_block, dtype=np.int32)
        traced, seconds = 0, 0.0
        while True:
            block = next_block()
            if block is None:
                break
            lo, hi = block
            try:
                r = blocks.rays(lo, hi, rays, ray_pixel)
                t0 = time.perf_counter()
                blocked = caster.occluded_rays(rays.origins[:r], rays.directions[:r], rays.tfar[:r])
                seconds += time.perf_counter() - t0
                blocks.scatter(blocked, ray_pixel)
            except BaseException:
                failed.set()
                raise
            traced += r
            if bar is not None:
                with lock:
                    bar.update(hi - lo)
        return traced, seconds

    results = _run_workers(workers, worker, bar)
    buffer_bytes = workers * per_block * (BYTES_PER_RAY + HARD_BYTES_PER_RAY)
    return sum(r for r, _ in results), sum(t for _, t in results), workers, buffer_bytes


def reference_visibility(scene, gb, samples: int = 1, seed: int = 0, progress: bool = False,
                         stats: Optional[dict] = None, *, caster: Optional[RayCaster] = None,
                         chunk_rays: Optional[int] = None) -> np.ndarray:
    """Ray-traced light visibility for every pixel of a G-buffer.

    Parameters
    ----------
    scene
        Provides ``triangles()`` -> (T,3,3) float64 world-space soup,
        ``scale`` (scene bounding-box diagonal, world units) and ``light``
        (see the module docstring for the fields used).
    gb
        G-buffer: ``position`` (H,W,3) float32 world-space surface points,
        ``geometric_normal`` (H,W,3) float32 unit normals facing the camera,
        ``mask`` (H,W) bool coverage (a bool array, nothing converted);
        its ``scene_digest``, if set, must be the scene's ``digest``.
    samples : int
        1 = hard reference (ray to the light centre); N > 1 = soft reference
        with N stratified light samples per pixel; at most
        ``vocab.constants.MAX_REFERENCE_SAMPLES``.
    seed : int
        Jitter seed, an integer in [0, 2**64 - 1]; results are a pure function of it.
    progress : bool
        Show a tqdm progress bar over ray chunks.
    stats : dict, optional
        If given, filled with ``rays`` (shadow rays traced), ``seconds``
        (wall time of the call, incl. BVH build), ``build_seconds``,
        ``embree_seconds`` (time inside Embree summed over the ``threads``
        worker threads), ``trace_seconds`` (= embree_seconds / threads, the
        wall-clock share of tracing), ``rays_per_second`` (rays /
        trace_seconds: inside Embree), ``wall_rays_per_second`` (rays /
        seconds: end to end) and ``buffer_bytes`` (the ray buffers).
    caster : RayCaster, optional
        Reuse a prebuilt caster for ``scene.triangles()`` (skips BVH build).
    chunk_rays : int, optional
        Rays in flight at once over all threads (the memory bound: each of
        the caster's threads owns buffers for ``chunk_rays / threads`` rays,
        at least one pixel's samples); default :data:`REFERENCE_CHUNK_RAYS`.
        Does not affect the result.

    Returns
    -------
    np.ndarray float32 (H, W)
        Visible fraction of the light in [0, 1]; 1.0 where ``gb.mask`` is False.
    """
    t_start = time.perf_counter()
    samples_i = check_samples(samples)
    seed = check_seed(seed, "the reference seed")
    lp = light_params(scene.light, hard=samples_i == 1)
    scene_digest, gb_digest = getattr(scene, "digest", None), getattr(gb, "scene_digest", None)
    if scene_digest is not None and gb_digest is not None and scene_digest != gb_digest:
        raise ParameterError(f"the G-buffer was rendered from another scene than the one given to the reference "
                             f"(scene digests {str(gb_digest)[:12]}... and {str(scene_digest)[:12]}...)")

    pos = np.asarray(gb.position)
    nrm = np.asarray(gb.geometric_normal)
    mask = gb.mask
    if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.ndim != 2:
        raise ParameterError(f"gb.mask must be an (H, W) bool array, got {getattr(mask, 'dtype', type(mask).__name__)} "
                             f"{np.shape(mask)}")
    H, W = mask.shape
    if pos.shape != (H, W, 3) or nrm.shape != (H, W, 3):
        raise ParameterError(f"gb.position and gb.geometric_normal must have shape {(H, W, 3)}, "
                         f"got {pos.shape} and {nrm.shape}")
    scale = float(scene.scale)
    if not (math.isfinite(scale) and scale >= 0.0):
        raise ParameterError(f"scene.scale must be finite and >= 0, got {scale}")

    # The kernels read the G-buffer in place (as float64); the hash counter of a pixel is
    # its flat index y*W + x. (generate_rays raises ParameterError on a non-finite
    # covered point or normal.)
    dtype = np.float32 if pos.dtype == np.float32 and nrm.dtype == np.float32 else np.float64
    points = np.ascontiguousarray(pos, dtype=dtype).reshape(-1, 3)
    normals = np.ascontiguousarray(nrm, dtype=dtype).reshape(-1, 3)

    soft = samples_i > 1 and has_extent(lp)
    n = samples_i if soft else 1
    offset = RAY_OFFSET_REL * scale

    t_build = time.perf_counter()
    if caster is None:
        caster = RayCaster(scene.triangles())
    build_seconds = time.perf_counter() - t_build
    chunk = int(chunk_rays) if chunk_rays is not None else REFERENCE_CHUNK_RAYS
    if chunk < 1:
        raise ParameterError(f"chunk_rays must be >= 1, got {chunk_rays}")
    vis = np.empty(H * W, dtype=np.float32)
    L = make_sampling(lp, n, soft, seed)
    trace = _trace_blocks if L.soft else _trace_hard_blocks
    n_rays, embree_seconds, workers, buffer_bytes = trace(caster, L, points, normals, mask.reshape(-1), offset, chunk,
                                                          vis, progress)
    trace_seconds = embree_seconds / workers

    if stats is not None:
        seconds = time.perf_counter() - t_start
        stats.update(rays=n_rays, seconds=seconds, build_seconds=build_seconds, trace_seconds=trace_seconds,
                     embree_seconds=embree_seconds, threads=workers,
                     rays_per_second=(n_rays / trace_seconds) if trace_seconds > 0 else float("nan"),
                     wall_rays_per_second=(n_rays / seconds) if seconds > 0 else float("nan"),
                     buffer_bytes=buffer_bytes)
    return vis.reshape(H, W)
