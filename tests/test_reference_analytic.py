"""Closed-form checks of shadowlab.measure.reference.reference_visibility.

The scene / G-buffer objects here are tiny stand-ins (SimpleNamespace) for
shadowlab.core.scene / shadowlab.core.buffers, implementing only the fields the
reference uses (see the reference_visibility docstring).
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

import embreex  # noqa: F401  (a peer CI installs: fail, never skip)

from shadowlab.measure.raytrace import RayCaster  # noqa: E402
from shadowlab.measure.reference import (RAY_OFFSET_REL, reference_visibility,  # noqa: E402
                                 stratified_grid_shape)

# --- geometry of the closed-form scene (world units, Y up) -----------------
LIGHT_H = 4.0        # light plane height H
OCC_H = 1.0          # occluder height h
OCC_SIDE = 0.5       # occluder side a
LIGHT_SIDE = 1.0     # area-light side s
FLOOR_HALF = 2.0     # floor quad half-width (geometry only, to test the offset)
GRID = 40            # floor sample grid is GRID x GRID
GRID_HALF = 0.8      # floor samples span [-GRID_HALF, GRID_HALF]^2 in x and z
HALF_PLANE = 10.0    # extent of the 'half-plane' occluder quads
N_SOFT = 256         # soft-reference samples (16 x 16 strata)
MEAN_ERR_MAX = 0.0025  # mean |error| allowed in the square-light test

# Spot light looking straight down with gluLookAt(up=+Z):
# forward = -Y, right = forward x up = -X, up = right x forward = +Z.
DOWN_BASIS = (np.array([-1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]), np.array([0.0, -1.0, 0.0]))


def _quad(x0, x1, y, z0, z1):
    """Two triangles spanning an axis-aligned horizontal rectangle at height y."""
    a, b, c, d = [x0, y, z0], [x1, y, z0], [x1, y, z1], [x0, y, z1]
    return np.array([[a, b, c], [a, c, d]], dtype=np.float64)


def make_scene(triangles, light):
    tris = np.asarray(triangles, dtype=np.float64)
    pts = tris.reshape(-1, 3)
    scale = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))
    return SimpleNamespace(triangles=lambda: tris, scale=scale, light=light)


def make_light(type_, position=(0.0, LIGHT_H, 0.0), size=0.0, angular_size_deg=0.0,
               basis=DOWN_BASIS):
    return SimpleNamespace(type=type_, position=np.asarray(position, dtype=np.float64),
                           size=size, angular_size_deg=angular_size_deg,
                           basis=lambda: basis)


def make_floor_gbuffer(xs, zs, y=0.0, normal=(0.0, 1.0, 0.0)):
    """G-buffer whose pixels are floor points (x, y, z), x along columns."""
    X, Z = np.meshgrid(xs, zs)
    pos = np.stack([X, np.full_like(X, y), Z], axis=-1).astype(np.float32)
    nrm = np.broadcast_to(np.asarray(normal, np.float32), pos.shape).copy()
    return SimpleNamespace(position=pos, geometric_normal=nrm, mask=np.ones(X.shape, bool))


def occluder_scene(light):
    h = OCC_SIDE / 2
    tris = np.concatenate([_quad(-FLOOR_HALF, FLOOR_HALF, 0.0, -FLOOR_HALF, FLOOR_HALF),
                           _quad(-h, h, OCC_H, -h, h)])
    return make_scene(tris, light)


def _grid():
    # Half-pixel-shifted so no sample sits exactly on a symmetry line.
    return (np.arange(GRID) + 0.5) / GRID * 2 * GRID_HALF - GRID_HALF


def _overlap_1d(q):
    """Overlap length of the occluder's projection (through floor coord q)
    onto the light plane with the light's interval [-s/2, s/2]."""
    k = LIGHT_H / OCC_H
    lo = q + k * (-OCC_SIDE / 2 - q)
    hi = q + k * (OCC_SIDE / 2 - q)
    return np.clip(np.minimum(hi, LIGHT_SIDE / 2) - np.maximum(lo, -LIGHT_SIDE / 2), 0.0, None)


def analytic_square_visibility(x, z):
    return 1.0 - _overlap_1d(x) * _overlap_1d(z) / LIGHT_SIDE ** 2


def test_soft_square_light_matches_closed_form():
    scene = occluder_scene(make_light("spot", size=LIGHT_SIDE))
    xs = zs = _grid()
    gb = make_floor_gbuffer(xs, zs)
    vis = reference_visibility(scene, gb, samples=N_SOFT, seed=1)
    X, Z = np.meshgrid(xs, zs)
    p = analytic_square_visibility(X, Z)
    err = np.abs(vis.astype(np.float64) - p)
    # Per-pixel bound.  Each of the N jittered samples is an independent
    # Bernoulli draw within its own stratum, and jittered sampling never has
    # more variance than N independent uniform samples, so the std of the
    # estimate is <= sqrt(p(1-p)/N).  4 sigma of that plus a 1/sqrt(N) slack
    # (covering the ray-origin offset, float32 G-buffer rounding and the
    # non-Gaussian tails where p is near 0 or 1) is generous per pixel while
    # still failing for e.g. a 10% wrong light size or a misoriented light.
    bound = 4 * np.sqrt(p * (1 - p) / N_SOFT) + 1 / np.sqrt(N_SOFT)
    assert np.all(err <= bound), f"max err {err.max():.4f}, worst ratio {(err / bound).max():.2f}"
    # Mean error: stratification keeps the penumbra noise far below the
    # unstratified 1/sqrt(N) ~ 0.06.  Observed 0.00175 +- 0.00003 over seeds;
    # a 3% wrong light size gives ~0.003, so MEAN_ERR_MAX = 0.0025 is tight.
    assert err.mean() < MEAN_ERR_MAX
    # Exercise all regimes: umbra, penumbra, fully lit.
    assert (p == 0).any() and ((p > 0.05) & (p < 0.95)).any() and (p == 1).any()
    np.testing.assert_array_equal(vis[p == 0], 0.0)       # umbra is exact
    np.testing.assert_array_equal(vis[p == 1], 1.0)       # fully lit is exact


@pytest.mark.parametrize("wrong", [0.95, 1.05])
def test_soft_check_rejects_wrong_light_size(wrong):
    # The mean-error check above is meaningful: a 5% wrong light size fails it.
    scene = occluder_scene(make_light("spot", size=LIGHT_SIDE * wrong))
    xs = zs = _grid()
    vis = reference_visibility(scene, make_floor_gbuffer(xs, zs), samples=N_SOFT, seed=1)
    X, Z = np.meshgrid(xs, zs)
    p = analytic_square_visibility(X, Z)
    assert np.abs(vis - p).mean() >= MEAN_ERR_MAX


@pytest.mark.parametrize("light_type", ["spot", "point"])
def test_hard_reference_matches_projected_square(light_type):
    scene = occluder_scene(make_light(light_type, size=LIGHT_SIDE))
    xs = zs = _grid()
    vis = reference_visibility(scene, make_floor_gbuffer(xs, zs), samples=1)
    X, Z = np.meshgrid(xs, zs)
    # The ray to the light centre (0, H, 0) crosses the occluder plane at
    # q * (1 - h/H); it is blocked iff that lies inside the square.
    shrink = 1 - OCC_H / LIGHT_H
    d = np.maximum(np.abs(X), np.abs(Z)) * shrink - OCC_SIDE / 2   # <0 inside
    expected = (d > 0).astype(np.float32)
    # Exclude points within a small epsilon of the shadow boundary (the ray
    # origin offset moves the crossing by ~RAY_OFFSET_REL * scale).
    far = np.abs(d) > 1e-3
    assert far.mean() > 0.9
    np.testing.assert_array_equal(vis[far], expected[far])


def test_directional_half_plane_closed_form():
    # Occluder: half-plane x < 0 at height h (a big quad).  Directional light
    # from straight above: forward = -Y, right = -X.  Sample direction
    # d ~ (-u, 1, v), u, v in [-T, T], T = tan(theta/2); from floor point
    # (qx, 0, qz) it crosses y = h at x = qx - u h, blocked iff u > qx / h.
    theta = 20.0
    T = np.tan(np.radians(theta) / 2)
    tris = _quad(-HALF_PLANE, 0.0, OCC_H, -HALF_PLANE, HALF_PLANE)
    scene = make_scene(tris, make_light("directional", angular_size_deg=theta))
    xs = np.linspace(-0.3, 0.3, 61) + 0.001
    gb = make_floor_gbuffer(xs, np.array([0.0]))
    vis = reference_visibility(scene, gb, samples=64, seed=3)[0]
    expected = 1 - np.clip((T - xs / OCC_H) / (2 * T), 0, 1)
    # 64 samples = 8 x 8 strata with u along the columns.  In each of the 8
    # rows only the column stratum containing u = qx/h has a random outcome;
    # the other 7 are decided exactly, so |error| <= 8 / 64 = 1/8.
    assert np.max(np.abs(vis - expected)) <= 1 / 8 + 1e-6
    assert np.mean(np.abs(vis - expected)) < 0.02
    hard = reference_visibility(scene, gb, samples=1)[0]
    far = np.abs(xs) > 1e-3
    np.testing.assert_array_equal(hard[far], (xs[far] > 0).astype(np.float32))


def _disk_segment_fraction(s0, R):
    """Area fraction of a radius-R disk on the side s > s0 of a chord."""
    c = np.clip(s0 / R, -1.0, 1.0)
    return (np.arccos(c) - c * np.sqrt(1 - c * c)) / np.pi


@pytest.mark.parametrize("centre", [(0.0, LIGHT_H), (3.0, 2.0)])
def test_point_light_disk_closed_form(centre):
    # Point (spherical) light of diameter D centred at (cx, cy, 0); occluder
    # half-plane x < 0 at height h.  Everything is invariant along z, so work
    # in the (x, y) cross-section: the light disk is perpendicular to
    # w = c - q, so its chord direction in this section is t = perp(w); the
    # plane through q and the occluder edge (0, h) cuts the disk along a chord
    # at s = s0.  The off-axis centre (3, 2) tilts the disk by ~70 degrees
    # from horizontal, so a disk with the wrong orientation fails.
    D = 1.0
    R = D / 2
    c = np.array(centre)
    tris = _quad(-HALF_PLANE, 0.0, OCC_H, -HALF_PLANE, HALF_PLANE)
    scene = make_scene(tris, make_light("point", position=(c[0], c[1], 0.0), size=D))
    a_floor = c[1] / (c[1] - OCC_H)           # c + a (e - c) reaches y = 0
    x_mid = c[0] * (1 - a_floor)              # penumbra centre on the floor
    xs = x_mid + np.linspace(-1.5, 1.5, 81) * R * (a_floor - 1) + 0.0013
    gb = make_floor_gbuffer(xs, np.array([0.0]))
    vis = reference_visibility(scene, gb, samples=N_SOFT, seed=5)[0]
    e = np.array([0.0, OCC_H])
    # Rays start at the offset origin (qx, eps); the disk orientation uses the
    # un-offset point (qx, 0).  eps matters here: the rays are tilted.
    eps = RAY_OFFSET_REL * scene.scale
    expected = np.empty_like(xs)
    for i, qx in enumerate(xs):
        q0 = np.array([qx, 0.0])
        q = np.array([qx, eps])
        w = (c - q0) / np.linalg.norm(c - q0)
        t = np.array([w[1], -w[0]])                   # in-section disk direction
        # The line q + a (e - q) meets the disk line c + s t at s = s0.
        _, s0 = np.linalg.solve(np.column_stack([e - q, -t]), c - q)
        # Which side is blocked?  The ray to P = c + s t (s > s0) crosses
        # y = h at x = qx + (h - eps) / (y_P - eps) (x_P - qx); blocked iff x < 0.
        P = c + (s0 + 1e-3) * t
        x_cross = qx + (OCC_H - eps) / (P[1] - eps) * (P[0] - qx)
        frac_pos = _disk_segment_fraction(s0, R)      # disk fraction with s > s0
        expected[i] = frac_pos if x_cross >= 0 else 1 - frac_pos
    p = expected
    bound = 4 * np.sqrt(p * (1 - p) / N_SOFT) + 1 / np.sqrt(N_SOFT)
    err = np.abs(vis - p)
    assert np.all(err <= bound), f"max err {err.max():.4f}"
    # Observed mean |error| ~0.003-0.006 at N = 256 (0.0007 at N = 4096, with
    # signed mean ~0: unbiased); a horizontal (wrongly oriented) disk gives a
    # max error ~0.34 at the tilted light and fails the per-pixel bound.
    assert err.mean() < 0.01
    assert ((p > 0.05) & (p < 0.95)).sum() >= 20


def test_determinism_seed_chunking_threads():
    scene = occluder_scene(make_light("spot", size=LIGHT_SIDE))
    xs = zs = _grid()[::2]
    gb = make_floor_gbuffer(xs, zs)
    a = reference_visibility(scene, gb, samples=64, seed=9)
    b = reference_visibility(scene, gb, samples=64, seed=9)
    np.testing.assert_array_equal(a, b)
    tris = scene.triangles()
    c = reference_visibility(scene, gb, samples=64, seed=9,
                             caster=RayCaster(tris, threads=2, chunk=1000), chunk_rays=777)
    np.testing.assert_array_equal(a, c)
    d = reference_visibility(scene, gb, samples=64, seed=9,
                             caster=RayCaster(tris, threads=1))
    np.testing.assert_array_equal(a, d)
    e = reference_visibility(scene, gb, samples=64, seed=10)
    assert np.any(a != e)                              # the seed matters


def test_masked_pixels_do_not_change_covered_ones():
    # Pixel-indexed hashing: covering fewer pixels leaves the others identical.
    scene = occluder_scene(make_light("spot", size=LIGHT_SIDE))
    gb = make_floor_gbuffer(_grid()[::2], _grid()[::2])
    full = reference_visibility(scene, gb, samples=16, seed=2)
    gb.mask[::3, ::2] = False
    part = reference_visibility(scene, gb, samples=16, seed=2)
    np.testing.assert_array_equal(part[gb.mask], full[gb.mask])
    np.testing.assert_array_equal(part[~gb.mask], 1.0)


@pytest.mark.parametrize("light", [
    make_light("spot", position=(0.0, -2.0, 0.0), size=0.5,
               basis=(np.array([-1.0, 0, 0]), np.array([0, 0, -1.0]), np.array([0, 1.0, 0]))),
    make_light("point", position=(0.3, -1.0, 0.2), size=0.5),
    make_light("directional", angular_size_deg=10.0,
               basis=(np.array([-1.0, 0, 0]), np.array([0, 0, -1.0]), np.array([0, 1.0, 0]))),
])
@pytest.mark.parametrize("samples", [1, 16])
def test_light_behind_surface_is_occluded(light, samples):
    # Nothing in the scene can block (a tiny far-away triangle only), yet the
    # light is below the floor whose normal is +Y: visibility must be 0.
    scene = make_scene(_quad(10.0, 10.1, 5.0, 10.0, 10.1), light)
    gb = make_floor_gbuffer(np.array([-0.1, 0.0, 0.2]), np.array([0.0, 0.1]))
    vis = reference_visibility(scene, gb, samples=samples)
    np.testing.assert_array_equal(vis, 0.0)


def test_unblocked_light_is_fully_lit_and_background_is_one():
    scene = make_scene(_quad(10.0, 10.1, 5.0, 10.0, 10.1), make_light("spot", size=0.5))
    gb = make_floor_gbuffer(np.array([-0.1, 0.0, 0.2]), np.array([0.0, 0.1]))
    gb.mask[0, 1] = False
    gb.position[0, 1] = np.nan                       # background content is ignored
    stats = {}
    vis = reference_visibility(scene, gb, samples=16, stats=stats)
    np.testing.assert_array_equal(vis, 1.0)
    assert vis.dtype == np.float32 and vis.shape == (2, 3)
    assert stats["rays"] == 5 * 16 and stats["seconds"] > 0


@pytest.mark.parametrize("light", [
    make_light("spot", size=0.0), make_light("point", size=0.0),
    make_light("directional", angular_size_deg=0.0),
])
def test_zero_size_light_reduces_to_hard(light):
    scene = occluder_scene(light)
    gb = make_floor_gbuffer(_grid()[::2], _grid()[::2])
    hard = reference_visibility(scene, gb, samples=1)
    soft = reference_visibility(scene, gb, samples=64)
    np.testing.assert_array_equal(hard, soft)
    assert set(np.unique(hard)) == {0.0, 1.0}


def test_ray_offset_constant_and_grid_shapes():
    assert RAY_OFFSET_REL == 1e-4
    assert stratified_grid_shape(256) == (16, 16)
    assert stratified_grid_shape(32) == (4, 8)
    assert stratified_grid_shape(7) == (1, 7)
    assert stratified_grid_shape(1) == (1, 1)


def test_validation():
    scene = occluder_scene(make_light("spot", size=LIGHT_SIDE))
    gb = make_floor_gbuffer(_grid()[:3], _grid()[:3])
    with pytest.raises(ValueError, match="samples"):
        reference_visibility(scene, gb, samples=0)
    with pytest.raises(ValueError, match="light.type"):
        reference_visibility(occluder_scene(make_light("area")), gb)
    bad = SimpleNamespace(position=gb.position[:2], geometric_normal=gb.geometric_normal,
                          mask=gb.mask)
    with pytest.raises(ValueError, match="shape"):
        reference_visibility(scene, bad)


def test_progress_bar_runs(capsys):
    scene = occluder_scene(make_light("spot", size=LIGHT_SIDE))
    gb = make_floor_gbuffer(_grid()[:4], _grid()[:4])
    a = reference_visibility(scene, gb, samples=16, progress=True, chunk_rays=64)
    b = reference_visibility(scene, gb, samples=16)
    np.testing.assert_array_equal(a, b)
