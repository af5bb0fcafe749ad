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

A light sample behind the surface, ``dot(geometric_normal, s - p) <= 0``
(for a directional light ``dot(geometric_normal, d) <= 0``), counts as
occluded.  The geometric normal is the G-buffer's, i.e. oriented towards the
camera, so a surface lit only from its far side is shadowed (opaque surfaces).
"""

from __future__ import annotations

import math
import time
from typing import Iterator, NamedTuple, Optional

import numpy as np

from ..vocab.constants import LIGHT_TYPES
from ..vocab.errors import ParameterError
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

#: Shadow rays generated per chunk (pixels x samples).  Generation works in
#: float64 with several (rays, 3) temporaries, ~300 bytes/ray at peak, so
#: 2**18 rays keep the working set near 80 MB.  Does not affect the result.
REFERENCE_CHUNK_RAYS: int = 1 << 18

#: Hash dimensions (the 4th counter of the jitter hash).
_DIM_U, _DIM_V = 0, 1

# splitmix64 constants (Steele, Lea & Flood 2014).
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_U64_TO_UNIT = 2.0 ** -53  # top 53 bits -> [0, 1)


# --------------------------------------------------------------------- hashing
def _mix64(x: np.ndarray) -> np.ndarray:
    """splitmix64 finaliser on a uint64 array (wrap-around arithmetic)."""
    x = x ^ (x >> np.uint64(30))
    x = x * _MIX1
    x = x ^ (x >> np.uint64(27))
    x = x * _MIX2
    return x ^ (x >> np.uint64(31))


def sample_uniforms(seed: int, pixel: np.ndarray, sample: np.ndarray, dim: int) -> np.ndarray:
    """Counter-based uniform numbers in [0, 1), float64.

    A pure function of ``(seed, pixel, sample, dim)`` (broadcast together):
    the same counters always give the same number, whatever the evaluation
    order, chunking or threading.
    """
    with np.errstate(over="ignore"):
        h = np.full(1, int(seed) % (1 << 64), dtype=np.uint64)
        h = _mix64(h + _GOLDEN)
        h = _mix64(h ^ (np.asarray(pixel, dtype=np.uint64) + _GOLDEN))
        h = _mix64(h ^ (np.asarray(sample, dtype=np.uint64) + _GOLDEN))
        h = _mix64(h ^ (np.uint64(dim) + _GOLDEN))
    return (h >> np.uint64(11)).astype(np.float64) * _U64_TO_UNIT


def stratified_grid_shape(n: int) -> tuple[int, int]:
    """(rows, cols) of the stratified grid used for ``n`` samples.

    rows = largest divisor of n that is <= sqrt(n), cols = n // rows.
    """
    if n < 1:
        raise ParameterError(f"samples must be >= 1, got {n}")
    rows = math.isqrt(n)
    while n % rows:
        rows -= 1
    return rows, n // rows


def _stratified_square(seed: int, pixel: np.ndarray, n: int):
    """Jittered-grid points (su, sv) in [0,1)^2, shape (P, n) each."""
    rows, cols = stratified_grid_shape(n)
    k = np.arange(n, dtype=np.uint64)[None, :]
    pix = pixel.astype(np.uint64)[:, None]
    ju = sample_uniforms(seed, pix, k, _DIM_U)
    jv = sample_uniforms(seed, pix, k, _DIM_V)
    kk = np.arange(n)[None, :]
    su = ((kk % cols) + ju) / cols
    sv = ((kk // cols) + jv) / rows
    return su, sv


def _concentric_disk(su: np.ndarray, sv: np.ndarray):
    """Shirley-Chiu map of [0,1)^2 onto the unit disk (area preserving)."""
    a = 2.0 * su - 1.0
    b = 2.0 * sv - 1.0
    use_a = np.abs(a) > np.abs(b)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(use_a, a, b)
        phi = np.where(use_a, (np.pi / 4) * (b / a), (np.pi / 2) - (np.pi / 4) * (a / b))
    phi = np.where((a == 0) & (b == 0), 0.0, phi)
    return r * np.cos(phi), r * np.sin(phi)


def _orthonormal_basis(w: np.ndarray):
    """Two unit vectors completing unit ``w`` (P,3) (Duff et al. 2017)."""
    sign = np.where(w[:, 2] >= 0.0, 1.0, -1.0)
    a = -1.0 / (sign + w[:, 2])
    b = w[:, 0] * w[:, 1] * a
    t1 = np.stack([1.0 + sign * w[:, 0] ** 2 * a, sign * b, -sign * w[:, 0]], axis=1)
    t2 = np.stack([b, sign + w[:, 1] ** 2 * a, -w[:, 1]], axis=1)
    return t1, t2


# ---------------------------------------------------------------- validation
def light_params(light) -> dict:
    """Read and validate the light fields used here (float64 world space)."""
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
    if ltype in ("spot", "directional"):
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
    P = pts.shape[0]
    if lp["type"] == "directional":
        if not soft:
            return np.broadcast_to(-lp["forward"], (P, 1, 3)), True
        su, sv = _stratified_square(seed, pix, n)
        u = (2.0 * su - 1.0) * lp["half_tan"]
        v = (2.0 * sv - 1.0) * lp["half_tan"]
        d = (-lp["forward"] + u[..., None] * lp["right"] + v[..., None] * lp["up"])
        return d / np.linalg.norm(d, axis=-1, keepdims=True), True
    c = lp["position"]
    if not soft:
        return np.broadcast_to(c, (P, 1, 3)), False
    su, sv = _stratified_square(seed, pix, n)
    half = 0.5 * lp["size"]
    if lp["type"] == "spot":
        u = (2.0 * su - 1.0) * half
        v = (2.0 * sv - 1.0) * half
        return c + u[..., None] * lp["right"] + v[..., None] * lp["up"], False
    # point: disk perpendicular to (centre - p)
    w = c - pts
    wl = np.linalg.norm(w, axis=1, keepdims=True)
    w = np.where(wl > 0.0, w / np.where(wl > 0.0, wl, 1.0), np.array([0.0, 0.0, 1.0]))
    t1, t2 = _orthonormal_basis(w)
    x, y = _concentric_disk(su, sv)
    return c + half * (x[..., None] * t1[:, None, :] + y[..., None] * t2[:, None, :]), False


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
    """The shadow-ray loop of every reference: yields a :class:`SampleChunk` per chunk of
    about ``chunk_rays`` rays (points (P, 3) and geometric normals (P, 3) float64 world space).

    Ray origins are the points moved by ``offset`` world units along the normal; a sample
    behind the surface (n . to_light <= 0) is not traced and counts as not visible.
    ``stats``, if given, accumulates ``rays`` and ``trace_seconds``.
    """
    per_chunk = max(1, chunk_rays // n)
    starts = range(0, pixels.size, per_chunk)
    if progress:
        from tqdm.auto import tqdm
        starts = tqdm(starts, total=len(starts), desc="reference rays", unit="chunk")
    for lo in starts:
        hi = min(pixels.size, lo + per_chunk)
        p, nn, pix = points[lo:hi], normals[lo:hi], pixels[lo:hi]
        targets, is_dir = light_samples(lp, p, pix, n, seed, soft)
        # Behind-surface test uses the un-offset point p.
        to_light = targets if is_dir else targets - p[:, None, :]
        front = np.einsum("pk,psk->ps", nn, to_light) > 0.0           # (P, n)
        origins = np.broadcast_to((p + offset * nn)[:, None, :], targets.shape)
        if is_dir:
            dirs = np.broadcast_to(targets, origins.shape)
            tmax = np.inf
        else:
            dirs = targets - origins
            tmax = 1.0                                                # ends at the sample
        sel = front.ravel()
        o_sel = origins.reshape(-1, 3)[sel]
        d_sel = dirs.reshape(-1, 3)[sel]
        ok = np.linalg.norm(d_sel, axis=1) > 0.0   # sample at the origin: unblocked
        t0 = time.perf_counter()
        blocked = np.zeros(d_sel.shape[0], dtype=bool)
        blocked[ok] = caster.occluded(o_sel[ok], d_sel[ok], tmax)
        if stats is not None:
            stats["trace_seconds"] = stats.get("trace_seconds", 0.0) + time.perf_counter() - t0
            stats["rays"] = stats.get("rays", 0) + int(ok.sum())
        visible = np.zeros(sel.size, dtype=bool)
        visible[sel] = ~blocked
        yield SampleChunk(lo, hi, pix, targets, is_dir, to_light, visible.reshape(-1, n))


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
        ``mask`` (H,W) bool coverage.
    samples : int
        1 = hard reference (ray to the light centre); N > 1 = soft reference
        with N stratified light samples per pixel.
    seed : int
        Jitter seed (any int); results are a pure function of it.
    progress : bool
        Show a tqdm progress bar over ray chunks.
    stats : dict, optional
        If given, filled with ``rays`` (shadow rays traced), ``seconds``
        (wall time of the call, incl. BVH build), ``build_seconds``,
        ``trace_seconds`` and ``rays_per_second`` (rays / trace_seconds).
    caster : RayCaster, optional
        Reuse a prebuilt caster for ``scene.triangles()`` (skips BVH build).
    chunk_rays : int, optional
        Rays generated and traced per chunk (memory bound); default
        :data:`REFERENCE_CHUNK_RAYS`.  Does not affect the result.

    Returns
    -------
    np.ndarray float32 (H, W)
        Visible fraction of the light in [0, 1]; 1.0 where ``gb.mask`` is False.
    """
    t_start = time.perf_counter()
    samples_i = int(samples)
    if samples_i != samples or samples_i < 1:
        raise ParameterError(f"samples must be an integer >= 1, got {samples!r}")
    lp = light_params(scene.light)

    pos = np.asarray(gb.position)
    nrm = np.asarray(gb.geometric_normal)
    mask = np.asarray(gb.mask, dtype=bool)
    if mask.ndim != 2:
        raise ParameterError(f"gb.mask must have shape (H, W), got {mask.shape}")
    H, W = mask.shape
    if pos.shape != (H, W, 3) or nrm.shape != (H, W, 3):
        raise ParameterError(f"gb.position and gb.geometric_normal must have shape {(H, W, 3)}, "
                         f"got {pos.shape} and {nrm.shape}")
    scale = float(scene.scale)
    if not (math.isfinite(scale) and scale >= 0.0):
        raise ParameterError(f"scene.scale must be finite and >= 0, got {scale}")

    flat_idx = np.flatnonzero(mask.ravel())             # flat pixel indices y*W + x
    p_all = pos.reshape(-1, 3)[flat_idx].astype(np.float64)
    n_all = nrm.reshape(-1, 3)[flat_idx].astype(np.float64)
    if not (np.all(np.isfinite(p_all)) and np.all(np.isfinite(n_all))):
        raise ParameterError("gb.position / gb.geometric_normal must be finite on covered pixels")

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
    vis = np.ones(H * W, dtype=np.float32)
    traced = {}
    for c in trace_light_samples(caster, lp, p_all, n_all, flat_idx, n, seed, soft, offset, chunk, progress, traced):
        vis[c.pixels] = (c.visible.sum(axis=1) / n).astype(np.float32)
    n_rays, trace_seconds = traced.get("rays", 0), traced.get("trace_seconds", 0.0)

    if stats is not None:
        stats.update(rays=n_rays, seconds=time.perf_counter() - t_start,
                     build_seconds=build_seconds, trace_seconds=trace_seconds,
                     rays_per_second=(n_rays / trace_seconds) if trace_seconds > 0 else float("nan"))
    return vis.reshape(H, W)
