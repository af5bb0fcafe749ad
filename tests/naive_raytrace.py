"""Slow, obvious ray caster used only as an independent check of Embree.

Pure NumPy, float64, Möller–Trumbore (1997) ray/triangle test vectorised
over all triangles, one ray at a time.  No acceleration structure, no
watertightness tricks: it is meant to be easy to read, not fast or robust.
Besides the answer it reports how close each ray is to an ambiguous
configuration (a triangle edge, or the end of the ray) so that callers can
exclude rays whose decision legitimately depends on rounding.
"""

from __future__ import annotations

import numpy as np

#: Determinant magnitude below which a ray is treated as parallel to a
#: triangle (relative to |e1| |e2| |d|).
PARALLEL_EPS = 1e-12


def _moller_trumbore(tri: np.ndarray, o: np.ndarray, d: np.ndarray):
    """Intersect one ray with all triangles.

    Returns (t, u, v, valid): ray parameter and barycentrics of the ray /
    plane intersection for every triangle, and whether the triangle is not
    parallel to the ray.  Inside-ness (u, v, 1-u-v >= 0) is left to the caller.
    """
    v0, v1, v2 = tri[:, 0], tri[:, 1], tri[:, 2]
    e1 = v1 - v0
    e2 = v2 - v0
    pvec = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, pvec)
    scale = np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1) * np.linalg.norm(d)
    valid = np.abs(det) > PARALLEL_EPS * scale
    inv = np.where(valid, 1.0 / np.where(valid, det, 1.0), 0.0)
    tvec = o - v0
    u = np.einsum("ij,ij->i", tvec, pvec) * inv
    qvec = np.cross(tvec, e1)
    v = (qvec @ d) * inv
    t = np.einsum("ij,ij->i", e2, qvec) * inv
    return t, u, v, valid


def naive_cast(triangles, origins, directions, tmax=None, tol: float = 1e-6):
    """Reference first-hit / any-hit for each ray.

    Parameters
    ----------
    triangles : (T, 3, 3) world-space vertices.
    origins, directions : (N, 3); directions need not be unit.
    tmax : (N,) or None (= inf); hits count for 0 < t < tmax.
    tol : relative tolerance defining "ambiguous" rays (see below).

    Returns
    -------
    dict with
      ``occluded`` (N,) bool: any hit with 0 < t < tmax;
      ``t`` (N,) float64: nearest hit with 0 < t < tmax (inf if none);
      ``tri`` (N,) int64: its triangle (-1 if none);
      ``ambiguous`` (N,) bool: some triangle's plane crossing lies within
      ``tol`` (barycentric) of that triangle's boundary, or some hit lies
      within ``tol`` (relative) of t = 0 or t = tmax, or two hits tie in t
      within ``tol`` -- i.e. float32 rounding may flip the answer.
    """
    tri = np.asarray(triangles, dtype=np.float64)
    o_all = np.asarray(origins, dtype=np.float64)
    d_all = np.asarray(directions, dtype=np.float64)
    n = o_all.shape[0]
    tmax_all = np.full(n, np.inf) if tmax is None else np.broadcast_to(
        np.asarray(tmax, dtype=np.float64), (n,))
    occluded = np.zeros(n, dtype=bool)
    ambiguous = np.zeros(n, dtype=bool)
    t_best = np.full(n, np.inf)
    tri_best = np.full(n, -1, dtype=np.int64)
    for i in range(n):
        t, u, v, valid = _moller_trumbore(tri, o_all[i], d_all[i])
        w = 1.0 - u - v
        margin = np.minimum(np.minimum(u, v), w)           # >0 inside, <0 outside
        tm = tmax_all[i]
        # Relative t tolerance: scaled by the ray end (or the hit) distance.
        t_tol = tol * (tm if np.isfinite(tm) else np.maximum(np.abs(t), 1.0))
        in_range = valid & (t > 0.0) & (t < tm)
        near_range = valid & (t > -t_tol) & (t < tm + t_tol)
        inside = margin >= 0.0
        hits = in_range & inside
        # Ambiguity 1: a crossing inside the t-range lies at a triangle edge.
        amb = np.any(near_range & (np.abs(margin) <= tol))
        # Ambiguity 2: a hit (inside the triangle) lies at t ~ 0 or t ~ tmax.
        cand = valid & inside
        amb |= np.any(cand & (np.abs(t) <= t_tol))
        if np.isfinite(tm):
            amb |= np.any(cand & (np.abs(t - tm) <= t_tol))
        if np.any(hits):
            th = np.where(hits, t, np.inf)
            j = int(np.argmin(th))
            t_best[i], tri_best[i] = th[j], j
            occluded[i] = True
            # Ambiguity 3: the nearest hit is tied with another (which triangle).
            others = np.delete(th, j)
            if others.size and np.min(others) - th[j] <= tol * max(th[j], 1.0):
                amb = True
        ambiguous[i] = amb
    return {"occluded": occluded, "t": t_best, "tri": tri_best, "ambiguous": ambiguous}
