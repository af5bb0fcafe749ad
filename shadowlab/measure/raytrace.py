"""Ray-traced visibility queries on a triangle soup, backed by Embree.

This module is the ray-casting engine of shadowlab's *ground truth*
(``shadowlab.reference``).  It wraps Intel Embree 4 through the ``embreex``
binding, which is an optional dependency::

    pip install shadowlab[oracle]

Spaces and units
----------------
All inputs are in **world space**, in world units.  Ray directions need not
be unit length: a ray is ``x(t) = origin + t * direction`` and every ``t``
(``tmax`` in, ``t`` out) is measured in units of the *given* direction's
length, exactly as in Embree.  With unit directions ``t`` is a distance.

Precision
---------
shadowlab keeps geometry in float64, but Embree works in float32.  Triangle
vertices, ray origins, (normalised) directions and ``tmax`` are all rounded to
the nearest float32 before tracing, i.e. a relative perturbation of up to
2**-24 (~6e-8) of each coordinate's magnitude.  Decisions for rays that pass
within about that distance of a triangle edge, or whose hit lies within about
that (relative) distance of ``tmax``, can therefore differ from an exact
float64 computation.  Callers must offset shadow-ray origins away from the
surface by much more than this (``shadowlab.reference`` uses
``RAY_OFFSET_REL * scene.scale``).

Watertightness
--------------
The scene is built in Embree's *robust* mode (``RTC_SCENE_FLAG_ROBUST``;
embreex exposes it as the constructor keyword ``EmbreeScene(robust=True)``;
its default is False), which uses conservative BVH traversal and avoids the
accuracy-reducing optimisations that otherwise let rays slip through the
shared edges of closed meshes.  Measured on closed icospheres
(``tests/test_raytrace.py``): of ~650k rays aimed exactly at shared edges,
none leak in robust mode (~8% in default mode).  Embree does *not* guarantee
a watertight triangle test, and at shared *vertices* robust mode still leaks
~0.3-0.8% of rays aimed exactly at a vertex (default mode: ~18%).  That is a
measure-zero event for real shadow rays, but it means watertightness here is
an empirical property, not a proof.

Directions are normalised (in float64) before rounding to float32 and ``t``
is rescaled accordingly, so Embree always sees unit directions and ``tfar``
is a world distance.

Prepared float32 rays
---------------------
:meth:`RayCaster.occluded_rays` traces rays already in Embree's form -- float32
origins, unit directions and an inclusive ``tfar`` -- as they are, on the calling
thread, with no float64 staging: callers that generate rays in a kernel
(``shadowlab.measure.raygen``) and run several such calls in their own threads pay
nothing but Embree.

Interval conventions
--------------------
``occluded`` reports a hit with ``0 <= t < tmax``.  The upper bound is made
strict by passing ``nextafter(float32(tmax), 0)`` as Embree's (inclusive)
``tfar``.  The lower bound is inclusive because embreex fixes ``tnear = 0``
and Embree's test is ``tnear <= t``: a surface passing exactly through the
origin counts as a hit, which is why shadow-ray origins must be offset.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from typing import Optional, Tuple

import numpy as np

from ..vocab.errors import DependencyError, ParameterError

__all__ = ["RayCaster", "DEFAULT_CHUNK"]

#: Rays traced per Embree call.  Bounds the float32 staging buffers to
#: ~30 bytes/ray * 2**20 ~= 30 MB regardless of the total number of rays.
DEFAULT_CHUNK: int = 1 << 20

#: Below this many rays a chunk is traced on the calling thread only.
_MIN_RAYS_PER_THREAD: int = 4096

#: Value embreex leaves in ``tfar`` when a ray hits nothing (its default tfar).
_EMBREEX_NO_HIT_TFAR: float = 1e37

_INSTALL_HINT = (
    "shadowlab's ray-traced reference needs Embree via the 'embreex' package: "
    "pip install shadowlab[oracle]"
)


def _import_embreex():
    """Import the embreex submodules lazily (an optional extra); DependencyError with install hint."""
    try:
        from embreex import mesh_construction, rtcore_scene
    except ImportError as exc:  # pragma: no cover - depends on environment
        raise DependencyError(_INSTALL_HINT) from exc
    return rtcore_scene, mesh_construction


def _as_rays(origins, directions, tmax=None) -> Tuple[np.ndarray, np.ndarray, Optional[np.ndarray]]:
    """Validate ray arrays; return float64 copies/views (origins, dirs, tmax)."""
    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    if o.ndim != 2 or o.shape[1] != 3:
        raise ParameterError(f"origins must have shape (N, 3), got {o.shape}")
    if d.shape != o.shape:
        raise ParameterError(
            f"directions must have the same shape as origins {o.shape}, got {d.shape}"
        )
    if not np.all(np.isfinite(o)):
        raise ParameterError("origins must be finite (found NaN or inf)")
    if not np.all(np.isfinite(d)):
        raise ParameterError("directions must be finite (found NaN or inf)")
    t = None
    if tmax is not None:
        t = np.asarray(tmax, dtype=np.float64)
        if t.ndim == 0:
            t = np.full(o.shape[0], float(t))
        if t.shape != (o.shape[0],):
            raise ParameterError(f"tmax must have shape ({o.shape[0]},) or be a scalar, got {t.shape}")
        if np.any(np.isnan(t)):
            raise ParameterError("tmax must not contain NaN (inf is allowed)")
    return o, d, t


class RayCaster:
    """Any-hit / first-hit ray queries against a static triangle soup.

    Parameters
    ----------
    triangles : array_like, shape (T, 3, 3)
        World-space vertex positions, ``triangles[i, j]`` = vertex ``j`` of
        triangle ``i``.  Any float dtype; rounded to float32 for Embree (see
        the module docstring).  Degenerate triangles are allowed (Embree never
        reports hits on them).  ``T == 0`` gives an empty scene.
    threads : int, optional
        Worker threads used to trace each chunk (embreex releases the GIL
        while tracing).  Default: ``os.cpu_count()``.  Results do not depend
        on it.
    chunk : int
        Rays per Embree call (memory bound); results do not depend on it.
    robust : bool
        Build in Embree robust (watertight) mode.  Always leave True; False
        exists only so the tests can show that the robustness test has teeth.
    """

    def __init__(self, triangles, *, threads: Optional[int] = None,
                 chunk: int = DEFAULT_CHUNK, robust: bool = True):
        tri = np.asarray(triangles)
        if tri.ndim != 3 or tri.shape[1:] != (3, 3):
            raise ParameterError(f"triangles must have shape (T, 3, 3), got {tri.shape}")
        if not np.issubdtype(tri.dtype, np.number):
            raise ParameterError(f"triangles must be numeric, got dtype {tri.dtype}")
        tri32 = np.ascontiguousarray(tri, dtype=np.float32)
        if not np.all(np.isfinite(tri32)):
            raise ParameterError("triangles must be finite (NaN/inf, or overflow in float32)")
        if int(chunk) < 1:
            raise ParameterError(f"chunk must be >= 1, got {chunk}")
        if threads is not None and int(threads) < 1:
            raise ParameterError(f"threads must be >= 1, got {threads}")

        rtcore_scene, mesh_construction = _import_embreex()
        self.n_triangles: int = int(tri32.shape[0])
        self.robust: bool = bool(robust)
        self.chunk: int = int(chunk)
        self.threads: int = int(threads) if threads is not None else max(1, os.cpu_count() or 1)
        self._scene = None
        if self.n_triangles > 0:
            self._scene = rtcore_scene.EmbreeScene(robust=self.robust)
            # Kept referenced: the mesh object owns Embree's geometry handle.
            self._mesh = mesh_construction.TriangleMesh(self._scene, tri32)
            # embreex commits the scene lazily on the first run(); do it here,
            # single-threaded, so that later concurrent run() calls only read.
            one = np.zeros((1, 3), dtype=np.float32)
            self._scene.run(one, np.array([[0.0, 0.0, 1.0]], np.float32),
                            dists=np.zeros(1, np.float32), query="OCCLUDED")

    # ------------------------------------------------------------------ utils
    def _parallel(self, fn, n: int) -> None:
        """Run ``fn(lo, hi)`` over sub-ranges covering [0, n).

        Sub-ranges hold at most ``ceil(chunk / threads)`` rays and at most
        ``threads`` of them are in flight, so staging memory is bounded by
        ~``chunk`` rays.  Each ``fn`` call writes a disjoint output slice.
        """
        step = -(-min(self.chunk * self.threads, n) // self.threads)  # all threads busy when n < chunk
        step = min(max(_MIN_RAYS_PER_THREAD, step), self.chunk)
        ranges = [(lo, min(n, lo + step)) for lo in range(0, n, step)]
        if self.threads == 1 or len(ranges) == 1:
            for lo, hi in ranges:
                fn(lo, hi)
            return
        with ThreadPoolExecutor(max_workers=self.threads) as pool:
            # list() re-raises any worker exception here.
            list(pool.map(lambda r: fn(*r), ranges))

    @staticmethod
    def _normalise(d: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Unit directions (float64) and the original lengths."""
        length = np.linalg.norm(d, axis=1)
        if np.any(length == 0.0):
            raise ParameterError("directions must be non-zero")
        return d / length[:, None], length

    # ---------------------------------------------------------------- queries
    def occluded(self, origins, directions, tmax) -> np.ndarray:
        """Any-hit query: is there a triangle at ``0 <= t < tmax`` on each ray?

        Parameters
        ----------
        origins, directions : array_like, shape (N, 3)
            World-space ray origins and non-zero directions (any length).
        tmax : array_like, shape (N,) or scalar
            Ray extent in units of ``|direction|``; ``inf`` allowed; values
            ``<= 0`` give False.

        Returns
        -------
        np.ndarray of bool, shape (N,)
        """
        o, d, t = _as_rays(origins, directions, tmax)
        n = o.shape[0]
        out = np.zeros(n, dtype=bool)
        if n == 0 or self._scene is None:
            return out
        d_unit, length = self._normalise(d)
        dist = t * length                      # tmax as a world distance
        active = dist > 0.0                    # empty intervals never hit

        def work(lo: int, hi: int) -> None:
            o32 = np.ascontiguousarray(o[lo:hi], dtype=np.float32)
            d32 = np.ascontiguousarray(d_unit[lo:hi], dtype=np.float32)
            # Embree's tfar is inclusive; step one float32 ulp down for "< tmax".
            tf = np.nextafter(dist[lo:hi].astype(np.float32), np.float32(0.0))
            tf = np.where(active[lo:hi], tf, np.float32(0.0)).astype(np.float32)
            geom = self._scene.run(o32, d32, dists=tf, query="OCCLUDED")
            out[lo:hi] = (np.asarray(geom) != -1) & active[lo:hi]

        self._parallel(work, n)
        return out

    def occluded_rays(self, origins: np.ndarray, directions: np.ndarray, tfar: np.ndarray, *,
                      threaded: bool = False) -> np.ndarray:
        """Any-hit query on prepared float32 rays: a triangle at ``0 <= t <= tfar``?

        Parameters
        ----------
        origins, directions : np.ndarray float32, shape (N, 3), C-contiguous
            Ray origins and *unit* directions, passed to Embree as they are.
        tfar : np.ndarray float32, shape (N,), C-contiguous
            Inclusive ray extent (world units), >= 0 (Embree leaves a negative one undefined:
            its answer differs between CPUs). :meth:`occluded`'s strict ``t < tmax`` is
            ``tfar = nextafter(float32(tmax * |d|), 0)``.
        threaded : bool
            Split the rays over the caster's threads (else: the calling thread only,
            for callers that run their own threads; embreex releases the GIL).

        Returns
        -------
        np.ndarray of bool, shape (N,)
        """
        n = origins.shape[0] if origins.ndim == 2 else -1
        for name, a, shape in (("origins", origins, (n, 3)), ("directions", directions, (n, 3)), ("tfar", tfar, (n,))):
            if a.dtype != np.float32 or a.shape != shape or not a.flags.c_contiguous:
                raise ParameterError(f"{name} must be C-contiguous float32 {shape if n >= 0 else '(N, 3)'}, "
                                     f"got {a.dtype} {a.shape}")
        if n == 0 or self._scene is None:
            return np.zeros(n, dtype=bool)
        if not threaded:   # the whole call is Embree's: no staging, no slicing (a block costs microseconds)
            return np.not_equal(self._scene.run(origins, directions, dists=tfar, query="OCCLUDED"), -1)
        out = np.empty(n, dtype=bool)

        def work(lo: int, hi: int) -> None:
            geom = self._scene.run(origins[lo:hi], directions[lo:hi], dists=tfar[lo:hi], query="OCCLUDED")
            np.not_equal(geom, -1, out=out[lo:hi])

        self._parallel(work, n)
        return out

    def first_hit(self, origins, directions, tmax=None) -> Tuple[np.ndarray, np.ndarray]:
        """Closest-hit query.

        Parameters
        ----------
        origins, directions : array_like, shape (N, 3)
            World-space ray origins and non-zero directions (any length).
        tmax : array_like, shape (N,) or scalar, optional
            Only hits with ``t < tmax`` are reported (default: unbounded).

        Returns
        -------
        t : np.ndarray float64, shape (N,)
            Hit parameter in units of ``|direction|`` (``inf`` for no hit);
            it has float32 precision.
        tri_index : np.ndarray int64, shape (N,)
            Index of the hit triangle in the input soup, ``-1`` for no hit.
        """
        o, d, t = _as_rays(origins, directions, tmax)
        n = o.shape[0]
        t_out = np.full(n, np.inf)
        idx = np.full(n, -1, dtype=np.int64)
        if n == 0 or self._scene is None:
            return t_out, idx
        d_unit, length = self._normalise(d)
        if t is None:
            dist = np.full(n, _EMBREEX_NO_HIT_TFAR)
        else:
            dist = np.minimum(t * length, _EMBREEX_NO_HIT_TFAR)
        active = dist > 0.0

        def work(lo: int, hi: int) -> None:
            o32 = np.ascontiguousarray(o[lo:hi], dtype=np.float32)
            d32 = np.ascontiguousarray(d_unit[lo:hi], dtype=np.float32)
            tf = np.nextafter(dist[lo:hi].astype(np.float32), np.float32(0.0))
            tf = np.where(active[lo:hi], tf, np.float32(0.0)).astype(np.float32)
            res = self._scene.run(o32, d32, dists=tf, output=1)
            prim = np.asarray(res["primID"]).astype(np.int64)
            hit = (prim >= 0) & active[lo:hi]
            tt = np.asarray(res["tfar"], dtype=np.float64) / length[lo:hi]
            t_out[lo:hi] = np.where(hit, tt, np.inf)
            idx[lo:hi] = np.where(hit, prim, -1)

        self._parallel(work, n)
        return t_out, idx

    def __repr__(self) -> str:
        return (f"RayCaster(n_triangles={self.n_triangles}, robust={self.robust}, "
                f"threads={self.threads}, chunk={self.chunk})")
