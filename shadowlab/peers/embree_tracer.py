"""An independent Embree shadow-ray tracer: the benchmark's measure of what Embree alone costs.

The peer of :func:`shadowlab.measure.reference.reference_visibility` in the benchmark
(``python -m benchmarks``, the "Reference" rows): it computes the same visibility --
the fraction of light samples a surface point sees -- with none of shadowlab's reference
code, only the sampling *specification* in the docstring of
:mod:`shadowlab.measure.reference`, a minimal Numba kernel of its own that writes rays
straight into float32 buffers, and embreex's ``run(..., query="OCCLUDED")`` with
``RAYS_PER_CALL`` rays per call, one call per thread at a time (threads started when the
tracer is made). Its clock (``embree_seconds``) runs from the first call's start to the
last call's end of each batch, so it is the time Embree needs to trace the rays, against
which shadowlab's end-to-end time is compared.

Same specification, same rays: counter-based splitmix64 jitter of (seed, flat pixel,
sample, dimension), a rows x cols jittered grid (rows the largest divisor of N not above
sqrt(N)), a square light of side ``size`` spanned by ``right`` and ``up`` (spot), the ray
origin moved by ``offset`` along the geometric normal, samples behind the surface
(``n . (s - p) <= 0``) not traced and not visible, unit float32 directions and
``tfar = nextafter(float32(|s - o|), 0)``. The float64 expressions are evaluated in the
same order as shadowlab's (documented there), so the rays are bit for bit the same and
the benchmark checks that both visibilities agree exactly before it reports a time.

Light models: soft sampling of the square (spot) light; the hard reference (one ray to
the light's position, or along ``-forward`` for a directional light) for every type.
"""
from __future__ import annotations

import math
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import njit, prange

from ..vocab.errors import DependencyError, ParameterError

__all__ = ["EmbreeTracer", "RAYS_PER_CALL"]

#: Rays per embreex ``run`` call (one call per thread in flight).
RAYS_PER_CALL = 1 << 22

_G = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)


@njit(cache=True, nogil=True, error_model="numpy")
def _splitmix(x):
    x = (x ^ (x >> np.uint64(30))) * _M1
    x = (x ^ (x >> np.uint64(27))) * _M2
    return x ^ (x >> np.uint64(31))


@njit(cache=True, parallel=True, error_model="numpy")
def _peer_rays(pos, nrm, pix, lo, hi, light, soft, directional, grid, seed_h, offset, o, d, tf, state):
    """Rays of points lo..hi in slots (j * n + k): state 0 behind, 1 at the origin, 2 traced."""
    cx, cy, cz, rx, ry, rz, ux, uy, uz, half = light
    rows, cols = grid
    n = rows * cols
    for j in prange(hi - lo):
        i = lo + j
        px, py, pz = np.float64(pos[i, 0]), np.float64(pos[i, 1]), np.float64(pos[i, 2])
        nx, ny, nz = np.float64(nrm[i, 0]), np.float64(nrm[i, 1]), np.float64(nrm[i, 2])
        ox, oy, oz = px + offset * nx, py + offset * ny, pz + offset * nz
        hp = _splitmix(seed_h ^ (np.uint64(pix[i]) + _G))
        for k in range(n):
            sx, sy, sz = cx, cy, cz
            if soft:
                hk = _splitmix(hp ^ (np.uint64(k) + _G))
                ju = np.float64(_splitmix(hk ^ _G) >> np.uint64(11)) * 2.0 ** -53
                jv = np.float64(_splitmix(hk ^ (np.uint64(1) + _G)) >> np.uint64(11)) * 2.0 ** -53
                a = (2.0 * ((np.float64(k % cols) + ju) / cols) - 1.0) * half
                b = (2.0 * ((np.float64(k // cols) + jv) / rows) - 1.0) * half
                sx, sy, sz = cx + a * rx + b * ux, cy + a * ry + b * uy, cz + a * rz + b * uz
            if directional:
                wx, wy, wz = sx, sy, sz
                vx, vy, vz = sx, sy, sz
            else:
                wx, wy, wz = sx - px, sy - py, sz - pz
                vx, vy, vz = sx - ox, sy - oy, sz - oz
            slot = j * n + k
            dist = math.sqrt((vx * vx + vy * vy) + vz * vz)
            if (nx * wx + nz * wz) + ny * wy <= 0.0:
                state[slot] = 0
            elif dist == 0.0:
                state[slot] = 1
            else:
                state[slot] = 2
                o[slot, 0], o[slot, 1], o[slot, 2] = np.float32(ox), np.float32(oy), np.float32(oz)
                d[slot, 0], d[slot, 1], d[slot, 2] = np.float32(vx / dist), np.float32(vy / dist), np.float32(vz / dist)
                tf[slot] = np.nextafter(np.float32(np.inf) if directional else np.float32(dist), np.float32(0.0))


class EmbreeTracer:
    """Shadow rays of a triangle soup through embreex, timed on their own.

    triangles: (T, 3, 3) world-space soup (rounded to float32); threads: concurrent
    ``run`` calls; rays_per_call: rays per call (the float32 batch is threads x that).
    A context manager (``close`` stops its threads).
    """

    def __init__(self, triangles, threads: int = 2, rays_per_call: int = RAYS_PER_CALL):
        try:
            from embreex import mesh_construction, rtcore_scene
        except ImportError as exc:  # pragma: no cover - depends on environment
            raise DependencyError("the Embree peer needs embreex: pip install shadowlab[oracle]") from exc
        tri = np.ascontiguousarray(triangles, dtype=np.float32)
        if tri.ndim != 3 or tri.shape[1:] != (3, 3) or tri.shape[0] == 0:
            raise ParameterError(f"triangles must be a non-empty (T, 3, 3) array, got {tri.shape}")
        if int(threads) < 1 or int(rays_per_call) < 1:
            raise ParameterError("threads and rays_per_call must be >= 1")
        self.threads, self.rays_per_call = int(threads), int(rays_per_call)
        t0 = time.perf_counter()
        self._scene = rtcore_scene.EmbreeScene(robust=True)
        self._mesh = mesh_construction.TriangleMesh(self._scene, tri)
        self._scene.run(np.zeros((1, 3), np.float32), np.array([[0, 0, 1]], np.float32),
                        dists=np.zeros(1, np.float32), query="OCCLUDED")  # commits the BVH
        self.build_seconds = time.perf_counter() - t0
        self._pool = ThreadPoolExecutor(max_workers=self.threads)   # started before any timing

    def occluded(self, o: np.ndarray, d: np.ndarray, tf: np.ndarray):
        """Blocked flags of float32 rays, ``threads`` contiguous parts traced concurrently,
        and the seconds from the first ``run`` call's start to the last one's end."""
        m = o.shape[0]
        step = max(1, -(-m // self.threads))
        parts = [(a, min(m, a + step)) for a in range(0, m, step)]

        def run(part):
            a, b = part
            t0 = time.perf_counter()
            hit = self._scene.run(o[a:b], d[a:b], dists=tf[a:b], query="OCCLUDED")
            return np.asarray(hit) != -1, t0, time.perf_counter()

        if not parts:
            return np.zeros(0, dtype=bool), 0.0
        done = [run(parts[0])] if len(parts) == 1 else list(self._pool.map(run, parts))
        return np.concatenate([x[0] for x in done]), max(x[2] for x in done) - min(x[1] for x in done)

    def close(self) -> None:
        """Stop the tracer's threads."""
        self._pool.shutdown()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def visibility(self, position, normal, mask, light: dict, samples: int, seed: int, offset: float):
        """(H, W) float32 visible fraction of the light (1 off the mask) and timings.

        position, normal: (H, W, 3) world-space G-buffer points and geometric normals;
        light: ``type`` and ``position``, ``right``, ``up``, ``forward`` (3,) vectors and
        ``size`` (the square's side); samples: 1 = hard, N = N samples of a spot light.
        Returns (vis, {"rays", "seconds", "generate_seconds", "embree_seconds"}).
        """
        t_start = time.perf_counter()
        mask = np.asarray(mask, dtype=bool)
        pix = np.flatnonzero(mask.ravel())
        pos = np.ascontiguousarray(np.asarray(position).reshape(-1, 3)[pix])
        nrm = np.ascontiguousarray(np.asarray(normal).reshape(-1, 3)[pix])
        directional = light["type"] == "directional"
        soft = int(samples) > 1 and float(light.get("size", 0.0)) > 0.0 and light["type"] == "spot"
        if int(samples) > 1 and not soft and light["type"] != "spot":
            raise ParameterError("the Embree peer samples square (spot) lights only")
        n = int(samples) if soft else 1
        rows = math.isqrt(n)
        while n % rows:
            rows -= 1
        vec = light["forward"] if directional else light["position"]
        centre = -np.asarray(vec, dtype=np.float64) if directional else np.asarray(vec, dtype=np.float64)
        right, up = (np.asarray(light.get(k, np.zeros(3)), dtype=np.float64) for k in ("right", "up"))
        params = tuple(float(x) for x in (*centre, *right, *up, 0.5 * float(light.get("size", 0.0))))
        seed_h = _splitmix(np.uint64(int(seed) % (1 << 64)) + _G)
        per = max(1, (self.threads * self.rays_per_call) // n)
        slots = min(per, max(1, pix.size)) * n
        o, d = np.empty((slots, 3), np.float32), np.empty((slots, 3), np.float32)
        tf, state = np.empty(slots, np.float32), np.empty(slots, np.int8)
        counts = np.zeros(pix.size, dtype=np.int64)
        rays, t_gen, t_embree = 0, 0.0, 0.0
        for lo in range(0, pix.size, per):
            hi = min(pix.size, lo + per)
            m = (hi - lo) * n
            t0 = time.perf_counter()
            _peer_rays(pos, nrm, pix, lo, hi, params, soft, directional, (rows, n // rows), np.uint64(seed_h),
                       float(offset), o, d, tf, state)
            traced = state[:m] == 2
            oc, dc, tc = o[:m][traced], d[:m][traced], tf[:m][traced]
            t1 = time.perf_counter()
            blocked, embree = self.occluded(oc, dc, tc)
            seen = state[:m] == 1
            seen[traced] = ~blocked
            counts[lo:hi] = seen.reshape(hi - lo, n).sum(axis=1)
            rays += int(traced.sum())
            t_gen += t1 - t0
            t_embree += embree
        vis = np.ones(mask.size, dtype=np.float32)
        vis[pix] = (counts / n).astype(np.float32)
        return vis.reshape(mask.shape), {"rays": rays, "seconds": time.perf_counter() - t_start,
                                         "generate_seconds": t_gen, "embree_seconds": t_embree}
