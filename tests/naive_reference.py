"""The reference's NumPy ray generation as it was before the Numba kernels (shadowlab 0.1).

The oracle of tests/test_raygen.py: shadowlab.measure.raygen must produce these float32
rays bit for bit. This is the code of ``shadowlab.measure.reference`` (light_samples and
the ray building of trace_light_samples) and of ``RayCaster.occluded``'s float32 staging,
kept verbatim: float64 NumPy temporaries, einsum, np.linalg.norm.
"""
from __future__ import annotations

import math

import numpy as np

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_U64_TO_UNIT = 2.0 ** -53
_DIM_U, _DIM_V = 0, 1


def _mix64(x):
    x = x ^ (x >> np.uint64(30))
    x = x * _MIX1
    x = x ^ (x >> np.uint64(27))
    x = x * _MIX2
    return x ^ (x >> np.uint64(31))


def sample_uniforms(seed, pixel, sample, dim):
    with np.errstate(over="ignore"):
        h = np.full(1, int(seed) % (1 << 64), dtype=np.uint64)
        h = _mix64(h + _GOLDEN)
        h = _mix64(h ^ (np.asarray(pixel, dtype=np.uint64) + _GOLDEN))
        h = _mix64(h ^ (np.asarray(sample, dtype=np.uint64) + _GOLDEN))
        h = _mix64(h ^ (np.uint64(dim) + _GOLDEN))
    return (h >> np.uint64(11)).astype(np.float64) * _U64_TO_UNIT


def grid_shape(n):
    rows = math.isqrt(n)
    while n % rows:
        rows -= 1
    return rows, n // rows


def _stratified_square(seed, pixel, n):
    rows, cols = grid_shape(n)
    k = np.arange(n, dtype=np.uint64)[None, :]
    pix = pixel.astype(np.uint64)[:, None]
    ju = sample_uniforms(seed, pix, k, _DIM_U)
    jv = sample_uniforms(seed, pix, k, _DIM_V)
    kk = np.arange(n)[None, :]
    return ((kk % cols) + ju) / cols, ((kk // cols) + jv) / rows


def _concentric_disk(su, sv):
    a = 2.0 * su - 1.0
    b = 2.0 * sv - 1.0
    use_a = np.abs(a) > np.abs(b)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(use_a, a, b)
        phi = np.where(use_a, (np.pi / 4) * (b / a), (np.pi / 2) - (np.pi / 4) * (a / b))
    phi = np.where((a == 0) & (b == 0), 0.0, phi)
    return r * np.cos(phi), r * np.sin(phi)


def _orthonormal_basis(w):
    sign = np.where(w[:, 2] >= 0.0, 1.0, -1.0)
    a = -1.0 / (sign + w[:, 2])
    b = w[:, 0] * w[:, 1] * a
    t1 = np.stack([1.0 + sign * w[:, 0] ** 2 * a, sign * b, -sign * w[:, 0]], axis=1)
    t2 = np.stack([b, sign + w[:, 1] ** 2 * a, -w[:, 1]], axis=1)
    return t1, t2


def light_samples(lp, pts, pix, n, seed, soft):
    """(targets (P, n, 3), is_direction) -- shadowlab 0.1's reference.light_samples."""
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
    w = c - pts
    wl = np.linalg.norm(w, axis=1, keepdims=True)
    w = np.where(wl > 0.0, w / np.where(wl > 0.0, wl, 1.0), np.array([0.0, 0.0, 1.0]))
    t1, t2 = _orthonormal_basis(w)
    x, y = _concentric_disk(su, sv)
    return c + half * (x[..., None] * t1[:, None, :] + y[..., None] * t2[:, None, :]), False


def rays(lp, pts, nrm, pix, n, seed, soft, offset):
    """The float32 rays Embree saw, in (pixel, sample) order, and the per-sample status.

    Returns (targets, origins32, directions32, tfar32, status (P, n) int8: 0 behind the
    surface, 1 at the ray origin (visible, not traced), 2 traced).
    """
    targets, is_dir = light_samples(lp, pts, pix, n, seed, soft)
    to_light = targets if is_dir else targets - pts[:, None, :]
    front = np.einsum("pk,psk->ps", nrm, to_light) > 0.0
    origins = np.broadcast_to((pts + offset * nrm)[:, None, :], targets.shape)
    if is_dir:
        dirs, tmax = np.broadcast_to(targets, origins.shape), np.inf
    else:
        dirs, tmax = targets - origins, 1.0
    sel = front.ravel()
    o_sel = origins.reshape(-1, 3)[sel]
    d_sel = dirs.reshape(-1, 3)[sel]
    ok = np.linalg.norm(d_sel, axis=1) > 0.0
    o, d = o_sel[ok], d_sel[ok]
    # RayCaster.occluded's staging: unit directions, tmax as a distance, strict upper bound.
    length = np.linalg.norm(d, axis=1)
    dist = np.full(o.shape[0], float(tmax)) * length
    tf = np.nextafter(dist.astype(np.float32), np.float32(0.0))
    status = np.zeros(sel.size, dtype=np.int8)
    status[np.flatnonzero(sel)] = np.where(ok, 2, 1)
    directions = (d / length[:, None]).astype(np.float32)
    return np.broadcast_to(targets, (pts.shape[0], n, 3)), o.astype(np.float32), directions, tf, status.reshape(-1, n)
