"""shadowlab.measure.raygen: the Numba ray kernels give the NumPy path's rays bit for bit.

The oracle is tests/naive_reference.py (the reference's float64 NumPy generation and
RayCaster.occluded's float32 staging before the kernels). Random scenes of every light
type, hard and soft, plus the cases where the order of float64 operations decides: normals
almost perpendicular to the light direction (the behind-surface test's sum), a point
light at the surface point, a sample exactly at the ray origin. Also: memory bounded by
the chunk size whatever the sample count, the per-sample path (trace_light_samples)
agreeing with reference_visibility, and the validation of the wrappers.
"""
from __future__ import annotations

import tracemalloc
import zlib
from types import SimpleNamespace

import numpy as np
import pytest

import embreex  # noqa: F401  (a peer CI installs: fail, never skip)

import naive_reference as naive
from shadowlab.measure import lightsamples, raygen
from shadowlab.measure.raytrace import RayCaster
from shadowlab.measure.reference import (light_params, reference_visibility, sample_uniforms,
                                         trace_light_samples)
from shadowlab.vocab.errors import ParameterError


def _basis(rng):
    f = rng.normal(size=3)
    f /= np.linalg.norm(f)
    r = np.cross(f, rng.normal(size=3))
    r /= np.linalg.norm(r)
    return r, np.cross(r, f), f


def _light(kind, rng):
    r, u, f = _basis(rng)
    position = (rng.normal(size=3) * 3).astype(np.float32).astype(np.float64)  # a G-buffer point can be on it
    if kind == "spot":
        return {"type": "spot", "position": position, "size": rng.uniform(0.1, 2.0), "right": r, "up": u, "forward": f}
    if kind == "point":
        return {"type": "point", "position": position, "size": rng.uniform(0.1, 2.0)}
    half_tan = np.tan(np.radians(rng.uniform(1, 40)))
    return {"type": "directional", "right": r, "up": u, "forward": f, "half_tan": half_tan}


def _surface(rng, P, lp, dtype):
    """Random float32-representable points and unit normals, with hard cases mixed in."""
    p = rng.normal(size=(P, 3)) * 2.0
    n = rng.normal(size=(P, 3))
    # Normals perpendicular to the light direction up to rounding: the sign of the dot
    # product depends on the summation order.
    k = P // 4
    w = -lp["forward"] + 0 * p[:k] if lp["type"] == "directional" else lp["position"] - p[:k]
    n[:k] = np.cross(w, rng.normal(size=(k, 3)))
    if lp["type"] == "point":
        p[k:k + 5] = lp["position"]                # the point light at the surface point
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return p.astype(dtype).astype(np.float64), n.astype(dtype).astype(np.float64)


def _compare(lp, n, soft, seed, offset, p, nrm, pix, dtype):
    targets, o, d, tf, status = naive.rays(lp, p, nrm, pix, n, seed, soft, offset)
    L = lightsamples.make_sampling(lp, n, soft, seed)
    surf = lightsamples.make_surface(p.astype(dtype), nrm.astype(dtype), np.arange(p.shape[0]), pix)
    np.testing.assert_array_equal(lightsamples.light_targets(L, surf, 0, p.shape[0]), targets)
    bufs = raygen.allocate_rays(p.shape[0], n)
    st = np.empty((p.shape[0], n), dtype=np.int8)
    r = raygen.generate_rays(L, surf, 0, p.shape[0], offset, bufs, st)
    assert r == o.shape[0]
    np.testing.assert_array_equal(st, status)
    # Bit equality (array_equal would call -0.0 == 0.0).
    for got, want in ((bufs.origins[:r], o), (bufs.directions[:r], d), (bufs.tfar[:r], tf)):
        assert got.dtype == want.dtype == np.float32
        np.testing.assert_array_equal(got.view(np.uint32), want.view(np.uint32))
    return r, st


@pytest.mark.parametrize("kind", ["spot", "point", "directional"])
@pytest.mark.parametrize("n", [1, 7, 16, 32, 256])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_rays_bit_identical_to_numpy_path(kind, n, dtype):
    rng = np.random.default_rng(zlib.crc32(f"{kind}-{n}-{np.dtype(dtype).name}".encode()))
    P = 4000 if n <= 32 else 600
    lp = _light(kind, rng)
    p, nrm = _surface(rng, P, lp, dtype)
    pix = rng.integers(0, 1 << 40, size=P)
    seed = int(rng.integers(-2**63, 2**63))
    targets, _ = naive.light_samples(lp, p, pix, n, seed, n > 1)
    to_light = targets if kind == "directional" else targets - p[:, None, :]
    if n > 1:  # normals of a quarter of the points perpendicular to their sample 3
        q = slice(P // 4, P // 2)
        m = np.cross(to_light[q, 3], rng.normal(size=(P // 4, 3)))
        nrm[q] = (m / np.linalg.norm(m, axis=1, keepdims=True)).astype(dtype).astype(np.float64)
    if dtype == np.float64:
        # The test has teeth: on some samples the two summation orders disagree in sign.
        x = [nrm[:, None, k] * to_light[..., k] for k in range(3)]
        assert ((((x[0] + x[1]) + x[2]) > 0) != (((x[0] + x[2]) + x[1]) > 0)).any()
    r, status = _compare(lp, n, n > 1, seed, float(rng.uniform(1e-5, 1e-2)), p, nrm, pix, dtype)
    assert r > 0 and (status == raygen.STATUS_BEHIND).any()


def test_sample_at_the_ray_origin_is_free_and_visible():
    # Hard spot light at (1, 2, 3); the point below it moved by offset 0.5 along +Y lands
    # exactly on the light: a zero-length ray, visible without tracing.
    lp = {"type": "spot", "position": np.array([1.0, 2.0, 3.0]), "size": 0.0, "right": np.array([1.0, 0, 0]),
          "up": np.array([0, 0, 1.0]), "forward": np.array([0, -1.0, 0])}
    p = np.array([[1.0, 1.5, 3.0], [0.0, 0.0, 0.0], [0.0, 5.0, 0.0]])
    nrm = np.array([[0.0, 1.0, 0.0], [0.0, 1.0, 0.0], [0.0, 1.0, 0.0]])
    pix = np.arange(3)
    r, status = _compare(lp, 1, False, 0, 0.5, p, nrm, pix, np.float64)
    assert r == 1 and status[:, 0].tolist() == [raygen.STATUS_FREE, raygen.STATUS_TRACED, raygen.STATUS_BEHIND]
    L = lightsamples.make_sampling(lp, 1, False, 0)
    surf = lightsamples.make_surface(p, nrm, pix, pix)
    bufs = raygen.allocate_rays(3, 1)
    raygen.generate_rays(L, surf, 0, 3, 0.5, bufs)
    vis = np.full(3, -1.0, dtype=np.float32)
    raygen.block_visibility(np.array([True]), bufs, 1, surf, 0, 3, vis)
    assert vis.tolist() == [1.0, 0.0, 0.0]   # free: visible; blocked; behind


def test_blocks_and_rows_give_the_same_rays():
    """Rays of a range are those of the whole, and rows index the points in place."""
    rng = np.random.default_rng(7)
    lp = _light("spot", rng)
    p, nrm = _surface(rng, 500, lp, np.float32)
    pix = rng.permutation(10_000)[:500]
    L = lightsamples.make_sampling(lp, 16, True, 5)
    whole = raygen.allocate_rays(500, 16)
    r = raygen.generate_rays(L, lightsamples.make_surface(p, nrm, np.arange(500), pix), 0, 500, 1e-3, whole)
    # The same points scattered in a bigger array, read through rows.
    big_p, big_n = np.zeros((10_000, 3)), np.zeros((10_000, 3))
    big_p[pix], big_n[pix] = p, nrm
    surf = lightsamples.make_surface(big_p, big_n, pix, pix)
    part = raygen.allocate_rays(200, 16)
    got = []
    for lo in range(0, 500, 200):
        m = raygen.generate_rays(L, surf, lo, min(500, lo + 200), 1e-3, part)
        got.append((part.origins[:m].copy(), part.directions[:m].copy(), part.tfar[:m].copy()))
    for i, name in enumerate(("origins", "directions", "tfar")):
        np.testing.assert_array_equal(np.concatenate([g[i] for g in got]), getattr(whole, name)[:r])


def test_sample_uniforms_match_the_numpy_hash():
    rng = np.random.default_rng(3)
    pixel = rng.integers(0, 1 << 50, size=(50, 1), dtype=np.uint64)
    sample = rng.integers(0, 1 << 20, size=(1, 40), dtype=np.uint64)
    for seed in (0, 1, -1, 2**63 + 5, 123456789):
        for dim in (0, 1, 7):
            got = sample_uniforms(seed, pixel, sample, dim)
            assert got.shape == (50, 40) and got.dtype == np.float64
            np.testing.assert_array_equal(got, naive.sample_uniforms(seed, pixel, sample, dim))


def _floor_scene(light):
    quad = [[[-1, 1, -1], [1, 1, -1], [1, 1, 1]], [[-1, 1, -1], [1, 1, 1], [-1, 1, 1]]]
    tris = np.array(quad, dtype=np.float64) * 0.3
    return SimpleNamespace(triangles=lambda: tris, scale=4.0, light=light)


def _gbuffer(h, w):
    x, z = np.meshgrid(np.linspace(-1, 1, w), np.linspace(-1, 1, h))
    pos = np.stack([x, np.zeros_like(x), z], axis=-1).astype(np.float32)
    nrm = np.broadcast_to(np.float32([0, 1, 0]), pos.shape).copy()
    return SimpleNamespace(position=pos, geometric_normal=nrm, mask=np.ones((h, w), bool))


def _spot(size=0.8):
    basis = (np.array([-1.0, 0, 0]), np.array([0, 0, 1.0]), np.array([0, -1.0, 0]))
    return SimpleNamespace(type="spot", position=np.array([0.2, 3.0, 0.1]), size=size, basis=lambda: basis)


def test_memory_is_bounded_by_the_chunk_not_by_samples():
    scene, gb = _floor_scene(_spot()), _gbuffer(40, 60)
    chunk = 1 << 14
    caster = RayCaster(scene.triangles(), threads=2)
    reference_visibility(scene, gb, samples=4, caster=caster, chunk_rays=chunk)   # compile first
    peaks = {}
    for samples in (16, 256, 1024):
        tracemalloc.start()
        stats = {}
        reference_visibility(scene, gb, samples=samples, caster=caster, chunk_rays=chunk, stats=stats)
        peaks[samples] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert stats["buffer_bytes"] <= chunk * (raygen.BYTES_PER_RAY + raygen.BYTES_PER_PIXEL)
    # 2400 pixels x 1024 samples = 2.5 M rays (~80 MB of rays); the peak stays at the
    # ray buffers (~0.5 MB) plus per-image-pixel arrays (the output, ~10 KB).
    pixel_bytes = 2400 * 64
    for samples, peak in peaks.items():
        assert peak < chunk * (raygen.BYTES_PER_RAY + raygen.BYTES_PER_PIXEL) + pixel_bytes, (samples, peak)


def test_trace_light_samples_agrees_with_reference_visibility():
    scene, gb = _floor_scene(_spot()), _gbuffer(12, 16)
    caster = RayCaster(scene.triangles())
    vis = reference_visibility(scene, gb, samples=64, seed=4, caster=caster)
    lp = light_params(scene.light)
    pix = np.flatnonzero(gb.mask.ravel())
    p = gb.position.reshape(-1, 3)[pix].astype(np.float64)
    nrm = gb.geometric_normal.reshape(-1, 3)[pix].astype(np.float64)
    out = np.ones(gb.mask.size, dtype=np.float32)
    stats = {}
    for c in trace_light_samples(caster, lp, p, nrm, pix, 64, 4, True, 1e-4 * scene.scale, 1000, stats=stats):
        assert c.targets.shape == (c.hi - c.lo, 64, 3) and c.visible.shape == (c.hi - c.lo, 64)
        np.testing.assert_array_equal(c.to_light, c.targets - p[c.lo:c.hi, None, :])
        out[c.pixels] = (c.visible.sum(axis=1) / 64).astype(np.float32)
    np.testing.assert_array_equal(out.reshape(vis.shape), vis)
    assert stats["rays"] > 0 and ((vis > 0) & (vis < 1)).any()


def test_non_finite_surface_point_is_a_parameter_error():
    scene, gb = _floor_scene(_spot()), _gbuffer(4, 5)
    gb.position[2, 3, 1] = np.nan
    for samples in (1, 16):
        with pytest.raises(ParameterError, match="not finite"):
            reference_visibility(scene, gb, samples=samples)
    gb.mask[2, 3] = False                                 # off the mask it is ignored
    assert reference_visibility(scene, gb, samples=16).shape == (4, 5)


def test_wrappers_validate_their_inputs():
    lp = light_params(_spot())
    L = lightsamples.make_sampling(lp, 4, True, 0)
    p = np.zeros((3, 3))
    with pytest.raises(ParameterError, match="points"):
        lightsamples.make_surface(p.astype(np.int32), p, np.arange(3), np.arange(3))
    with pytest.raises(ParameterError, match="normals"):
        lightsamples.make_surface(p, p.astype(np.float32), np.arange(3), np.arange(3))
    with pytest.raises(ParameterError, match="rows"):
        lightsamples.make_surface(p, p, np.arange(3, dtype=np.int32), np.arange(3))
    bad_rows = lightsamples.make_surface(p, p, np.array([0, 3, 1]), np.arange(3))
    for samples, soft in ((1, False), (4, True)):
        Ls = lightsamples.make_sampling(lp, samples, soft, 0)
        with pytest.raises(ParameterError, match="row 3 outside the 3 points"):
            raygen.generate_rays(Ls, bad_rows, 0, 3, 0.0, raygen.allocate_rays(3, samples))
        with pytest.raises(ParameterError, match="row 3 outside"):
            lightsamples.light_targets(Ls, bad_rows, 0, 3)
    surf = lightsamples.make_surface(p, p, np.arange(3), np.arange(3))
    bufs = raygen.allocate_rays(3, 4)
    r = raygen.generate_rays(L, surf, 0, 3, 0.0, bufs)
    with pytest.raises(ParameterError, match="outside the 2 of vis"):
        raygen.block_visibility(np.zeros(r, bool), bufs, 4, surf, 0, 3, np.ones(2, np.float32))
    if r:
        with pytest.raises(ParameterError, match="shorter"):
            raygen.block_visibility(np.zeros(r - 1, bool), bufs, 4, surf, 0, 3, np.ones(3, np.float32))
    with pytest.raises(ParameterError, match="do not fit"):
        raygen.generate_rays(L, surf, 0, 3, 0.0, raygen.allocate_rays(2, 4))
    with pytest.raises(ParameterError, match="range"):
        raygen.generate_rays(L, surf, 2, 5, 0.0, raygen.allocate_rays(3, 4))
    with pytest.raises(ParameterError, match="status"):
        raygen.generate_rays(L, surf, 0, 3, 0.0, raygen.allocate_rays(3, 4), np.zeros((3, 4), np.int32))
    with pytest.raises(ParameterError, match="blocked"):
        raygen.block_visibility(np.zeros(3, np.int32), raygen.allocate_rays(3, 4), 4, surf, 0, 3,
                                np.ones(3, np.float32))


# --- the hard reference's one-pass block kernel (hard_block_rays) -------------------------

@pytest.mark.parametrize("kind", ["spot", "point", "directional"])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_hard_block_rays_are_the_numpy_paths_in_pixel_order(kind, dtype):
    """A G-buffer-shaped (H*W) array with 40% of the pixels off the mask: the rays of the
    covered ones are the NumPy path's bit for bit, each packed with its pixel (in pixel order
    but for the holes the untraced pixels leave); the pixels that need no ray get 1 (off the
    mask, at the origin) or 0 (behind); blocks give the same."""
    rng = np.random.default_rng(zlib.crc32(f"hard-{kind}-{np.dtype(dtype).name}".encode()))
    size = 3000
    lp = _light(kind, rng)
    mask = rng.random(size) < 0.6
    mask[:300] = False                                       # an uncovered run, then covered ones
    pix = np.flatnonzero(mask)
    p, nrm = _surface(rng, pix.size, lp, dtype)
    points, normals = np.full((size, 3), np.nan, dtype), np.full((size, 3), np.nan, dtype)   # NaN off the mask
    points[pix], normals[pix] = p, nrm
    offset = float(rng.uniform(1e-5, 1e-2))
    _, o, d, tf, status = naive.rays(lp, p, nrm, pix, 1, 0, False, offset)
    L = lightsamples.make_sampling(lp, 1, False, 0)
    for block in (size, 1000, 257):
        bufs, ray_pixel = raygen.allocate_rays(block, 1), np.empty(block, np.int32)
        vis = np.full(size, -1.0, np.float32)
        got = {"o": [], "d": [], "tf": [], "pixel": []}
        for lo in range(0, size, block):
            r = raygen.hard_block_rays(L, points, normals, mask, lo, min(size, lo + block), offset, bufs, ray_pixel,
                                       vis)
            for key, a in (("o", bufs.origins), ("d", bufs.directions), ("tf", bufs.tfar), ("pixel", ray_pixel)):
                got[key].append(a[:r].copy())
        traced = status[:, 0] == raygen.STATUS_TRACED
        # Pixel order, but for the holes of a run (untraced pixels), which take its last rays.
        order = np.argsort(np.concatenate(got["pixel"]), kind="stable")
        np.testing.assert_array_equal(np.concatenate(got["pixel"])[order], pix[traced])
        for key, want in (("o", o), ("d", d), ("tf", tf)):
            np.testing.assert_array_equal(np.concatenate(got[key])[order].view(np.uint32), want.view(np.uint32))
        expect = np.ones(size, np.float32)
        expect[pix[status[:, 0] == raygen.STATUS_BEHIND]] = 0.0
        untraced = np.ones(size, bool)
        untraced[pix[traced]] = False
        np.testing.assert_array_equal(vis[untraced], expect[untraced])
        blocked = rng.random(int(traced.sum())) < 0.5
        raygen.hard_block_visibility(blocked, np.concatenate(got["pixel"]), vis)
        np.testing.assert_array_equal(vis[np.concatenate(got["pixel"])], np.where(blocked, 0.0, 1.0).astype(np.float32))


def test_hard_block_rays_validation():
    lp = {"type": "spot", "position": np.array([0.0, 3.0, 0.0]), "size": 0.0, "right": np.array([1.0, 0, 0]),
          "up": np.array([0, 0, 1.0]), "forward": np.array([0, -1.0, 0])}
    L = lightsamples.make_sampling(lp, 1, False, 0)
    points, normals = np.zeros((4, 3), np.float32), np.tile(np.float32([0, 1, 0]), (4, 1))
    mask, vis = np.ones(4, bool), np.ones(4, np.float32)
    bufs, ray_pixel = raygen.allocate_rays(4, 1), np.empty(4, np.int32)
    points[2, 1] = np.inf
    with pytest.raises(ParameterError, match="pixel 2 or its normal is not finite"):
        raygen.hard_block_rays(L, points, normals, mask, 0, 4, 1e-3, bufs, ray_pixel, vis)
    mask[2] = False  # off the mask, a non-finite point is never read
    assert raygen.hard_block_rays(L, points, normals, mask, 0, 4, 1e-3, bufs, ray_pixel, vis) == 3
    with pytest.raises(ParameterError, match="do not hold"):
        raygen.hard_block_rays(L, points, normals, mask, 0, 4, 1e-3, raygen.allocate_rays(3, 1), ray_pixel, vis)
    with pytest.raises(ParameterError, match="range 2:5"):
        raygen.hard_block_rays(L, points, normals, mask, 2, 5, 1e-3, bufs, ray_pixel, vis)
    with pytest.raises(ParameterError, match="flat bool"):
        raygen.hard_block_rays(L, points, normals, mask.astype(np.int8), 0, 4, 1e-3, bufs, ray_pixel, vis)
    with pytest.raises(ParameterError, match="points and normals"):
        raygen.hard_block_rays(L, points[:3], normals, mask, 0, 4, 1e-3, bufs, ray_pixel, vis)
    soft = lightsamples.make_sampling(dict(lp, size=1.0), 4, True, 0)
    with pytest.raises(ParameterError, match="hard reference"):
        raygen.hard_block_rays(soft, points, normals, mask, 0, 4, 1e-3, bufs, ray_pixel, vis)
    with pytest.raises(ParameterError, match="outside the 4 of vis"):
        raygen.hard_block_visibility(np.zeros(1, bool), np.array([9], np.int32), vis)
    with pytest.raises(ParameterError, match="blocked must be"):
        raygen.hard_block_visibility(np.zeros(2, np.int32), ray_pixel, vis)


def test_hard_block_rays_free_behind_and_traced_pixels():
    """The cases of test_sample_at_the_ray_origin_is_free_and_visible through the block kernel:
    at the origin 1 without a ray, behind 0 without a ray, traced from Embree's verdict."""
    lp = {"type": "spot", "position": np.array([1.0, 2.0, 3.0]), "size": 0.0, "right": np.array([1.0, 0, 0]),
          "up": np.array([0, 0, 1.0]), "forward": np.array([0, -1.0, 0])}
    points = np.array([[1.0, 1.5, 3.0], [0.0, 0.0, 0.0], [0.0, 5.0, 0.0], [7.0, 7.0, 7.0]])
    normals = np.array([[0.0, 1.0, 0.0], [0.0, 1.0, 0.0], [0.0, 1.0, 0.0], [0.0, 1.0, 0.0]])
    mask = np.array([True, True, True, False])
    L = lightsamples.make_sampling(lp, 1, False, 0)
    bufs, ray_pixel, vis = raygen.allocate_rays(4, 1), np.empty(4, np.int32), np.full(4, -1.0, np.float32)
    r = raygen.hard_block_rays(L, points, normals, mask, 0, 4, 0.5, bufs, ray_pixel, vis)
    assert r == 1 and ray_pixel[0] == 1
    raygen.hard_block_visibility(np.array([True]), ray_pixel[:1], vis)
    assert vis.tolist() == [1.0, 0.0, 0.0, 1.0]   # free; blocked; behind; off the mask
