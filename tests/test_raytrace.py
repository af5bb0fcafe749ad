"""Tests of shadowlab.measure.raytrace.RayCaster (Embree via embreex)."""

from __future__ import annotations

import sys

import numpy as np
import pytest

import embreex  # noqa: F401  (a peer CI installs: fail, never skip)
import trimesh

from shadowlab.measure.raytrace import RayCaster  # noqa: E402

from naive_raytrace import naive_cast  # noqa: E402

#: Relative tolerance defining "ambiguous" rays for the Embree-vs-naive
#: comparison.  Embree rounds everything to float32 (~6e-8 relative), so
#: 1e-6 leaves a >10x margin.
AMBIGUITY_TOL = 1e-6


def _rotation(rng) -> np.ndarray:
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


def _test_meshes():
    rng = np.random.default_rng(1234)
    ico = trimesh.creation.icosphere(subdivisions=2, radius=1.3).triangles + [0.2, -0.1, 0.3]
    box = trimesh.creation.box(extents=(1.0, 2.0, 0.5)).triangles @ _rotation(rng).T
    rand = rng.uniform(-1.5, 1.5, size=(60, 3, 3))
    return {"icosphere": ico, "box": box, "random": rand}


@pytest.mark.parametrize("name", ["icosphere", "box", "random"])
def test_embree_matches_naive(name):
    tris = _test_meshes()[name]
    rng = np.random.default_rng({"icosphere": 11, "box": 22, "random": 33}[name])
    n = 400
    origins = rng.uniform(-2.5, 2.5, size=(n, 3))
    dirs = rng.normal(size=(n, 3))
    dirs *= rng.uniform(0.1, 10.0, size=(n, 1))          # non-unit directions
    tmax = np.where(rng.random(n) < 0.3, np.inf, rng.uniform(0.05, 4.0, n) / np.linalg.norm(dirs, axis=1))

    ref = naive_cast(tris, origins, dirs, tmax, tol=AMBIGUITY_TOL)
    caster = RayCaster(tris)
    occ = caster.occluded(origins, dirs, tmax)
    t, idx = caster.first_hit(origins, dirs)
    ref_inf = naive_cast(tris, origins, dirs, None, tol=AMBIGUITY_TOL)

    # Rays whose naive plane crossing lies within AMBIGUITY_TOL (barycentric)
    # of a triangle edge, or whose hit lies within AMBIGUITY_TOL (relative) of
    # t = 0 / t = tmax, or with tied nearest hits, may legitimately flip under
    # Embree's float32 rounding: they are excluded from the comparison.
    keep = ~ref["ambiguous"]
    assert keep.sum() > 0.9 * n
    assert ref["occluded"][keep].any() and (~ref["occluded"][keep]).any()
    np.testing.assert_array_equal(occ[keep], ref["occluded"][keep])

    keep = ~ref_inf["ambiguous"]
    np.testing.assert_array_equal(idx[keep], ref_inf["tri"][keep])
    hit = keep & (ref_inf["tri"] >= 0)
    np.testing.assert_allclose(t[hit], ref_inf["t"][hit], rtol=1e-5, atol=1e-6)
    assert np.all(np.isinf(t[keep & (ref_inf["tri"] < 0)]))


#: Random points per shared edge (plus its midpoint and all vertices) per trial.
EDGE_POINTS = 4

#: Tolerated fraction of vertex-aimed rays leaking in robust mode (observed
#: 0.3-0.8%; see test_robust_mode_vertices_nearly_all_hit).
VERTEX_LEAK_MAX = 0.02


def _edge_vertex_rays(subdivisions=3, trials=12, seed=7):
    """Rays from outside a closed icosphere aimed exactly at its shared edges
    and vertices, ending just past the target (well before the far side).

    Returns (triangles, origins, directions, tmax, at_vertex).
    """
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions)
    # Round vertices to float32 first so targets lie on Embree's actual mesh.
    verts = mesh.vertices.astype(np.float32).astype(np.float64)
    tris = verts[mesh.faces]
    e = mesh.edges_unique
    rng = np.random.default_rng(seed)
    origins, dirs, tmax, at_vertex = [], [], [], []
    for _ in range(trials):
        w = rng.uniform(0.02, 0.98, size=(len(e), EDGE_POINTS, 1))
        a, b = verts[e[:, 0]][:, None, :], verts[e[:, 1]][:, None, :]
        targets = np.concatenate([(a * w + b * (1 - w)).reshape(-1, 3),
                                  verts[e[:, 0]] * 0.5 + verts[e[:, 1]] * 0.5,
                                  verts])
        at_vertex.append(np.arange(len(targets)) >= len(targets) - len(verts))
        normal = targets / np.linalg.norm(targets, axis=1, keepdims=True)
        jitter = rng.normal(size=targets.shape)
        jitter /= np.linalg.norm(jitter, axis=1, keepdims=True)
        out = normal + 0.8 * jitter                # within ~53 deg of the normal
        out /= np.linalg.norm(out, axis=1, keepdims=True)
        dist = rng.uniform(0.3, 10.0, size=(len(targets), 1))
        o = targets + out * dist
        origins.append(o)
        dirs.append(targets - o)                   # t = 1 at the target
        # The chord through a unit sphere at <= 53 deg incidence is >= 1.2, so
        # ending 0.01 past the target leaves the far side out of reach: a ray
        # that slips through the edge/vertex is a miss.
        tmax.append(1.0 + 0.01 / dist[:, 0])
    return (tris, np.concatenate(origins), np.concatenate(dirs), np.concatenate(tmax),
            np.concatenate(at_vertex))


@pytest.fixture(scope="module")
def edge_vertex_leaks():
    """Leak masks (robust, non-robust) for the edge/vertex rays."""
    tris, o, d, tmax, at_vertex = _edge_vertex_rays()
    robust_miss = ~RayCaster(tris).occluded(o, d, tmax)
    plain_miss = ~RayCaster(tris, robust=False).occluded(o, d, tmax)
    return robust_miss, plain_miss, at_vertex


def test_robust_mode_shared_edges_all_hit(edge_vertex_leaks):
    robust_miss, _, at_vertex = edge_vertex_leaks
    edge = ~at_vertex
    assert edge.sum() > 100_000
    assert not robust_miss[edge].any(), (
        f"{robust_miss[edge].sum()} of {edge.sum()} edge-aimed rays leaked through")


def test_non_robust_mode_leaks_so_the_robust_test_has_teeth(edge_vertex_leaks):
    # The same edge rays in Embree's default (non-robust) mode: ~8% leak on
    # this machine.  If a future Embree/CPU stops leaking here, the robust
    # test above is still correct but no longer discriminating.
    _, plain_miss, at_vertex = edge_vertex_leaks
    assert plain_miss[~at_vertex].sum() > 0


def test_robust_mode_vertices_nearly_all_hit(edge_vertex_leaks):
    # KNOWN EMBREE LIMITATION: robust mode is watertight across shared edges
    # but not exactly at shared vertices.  Rays aimed exactly at an icosphere
    # vertex leak through at ~0.3-0.8% (non-robust: ~17-19%), with or without
    # an indexed mesh and with normalised or raw directions; see also
    # github.com/embree/embree/issues/387.  For a reference render this is a
    # measure-zero event (a shadow ray passes within float32 rounding of a
    # vertex with probability ~(1e-7 / edge length)^2), so we bound it rather
    # than demand zero.
    robust_miss, plain_miss, at_vertex = edge_vertex_leaks
    n = at_vertex.sum()
    assert robust_miss[at_vertex].sum() <= VERTEX_LEAK_MAX * n
    assert robust_miss[at_vertex].sum() * 10 <= plain_miss[at_vertex].sum()


def test_tmax_is_strict_and_t_in_direction_units():
    tri = np.array([[[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [0.0, 1.0, 0.0]]])
    c = RayCaster(tri)
    o = np.tile([0.0, 0.0, 1.0], (6, 1))
    d = np.tile([0.0, 0.0, -2.0], (6, 1))            # hit at t = 0.5
    tmax = np.array([0.5, 0.5001, 0.25, np.inf, 0.0, -1.0])
    np.testing.assert_array_equal(c.occluded(o, d, tmax), [False, True, False, True, False, False])
    t, idx = c.first_hit(o[:2], d[:2])
    np.testing.assert_allclose(t, 0.5, rtol=1e-6)
    np.testing.assert_array_equal(idx, [0, 0])
    t, idx = c.first_hit([[5.0, 5.0, 1.0]], [[0.0, 0.0, -1.0]])
    assert np.isinf(t[0]) and idx[0] == -1
    t, idx = c.first_hit(o[:1], d[:1], tmax=0.4)
    assert np.isinf(t[0]) and idx[0] == -1


def test_chunking_and_threads_do_not_change_results():
    tris = _test_meshes()["icosphere"]
    rng = np.random.default_rng(3)
    n = 50_000
    o = rng.uniform(-3, 3, size=(n, 3))
    d = rng.normal(size=(n, 3))
    tmax = rng.uniform(0.1, 5.0, n)
    a = RayCaster(tris, threads=1).occluded(o, d, tmax)
    b = RayCaster(tris, threads=2, chunk=7_777).occluded(o, d, tmax)
    np.testing.assert_array_equal(a, b)
    ta, ia = RayCaster(tris, threads=1).first_hit(o, d)
    tb, ib = RayCaster(tris, threads=2, chunk=5_000).first_hit(o, d)
    np.testing.assert_array_equal(ia, ib)
    np.testing.assert_array_equal(ta, tb)


def _staged(o, d, tmax):
    """occluded()'s float32 staging of rays: unit directions, strict tmax as inclusive tfar."""
    length = np.linalg.norm(d, axis=1)
    tf = np.nextafter((tmax * length).astype(np.float32), np.float32(0.0))
    return o.astype(np.float32), (d / length[:, None]).astype(np.float32), tf


def test_occluded_rays_match_occluded_on_staged_rays():
    tris = _test_meshes()["icosphere"]
    rng = np.random.default_rng(8)
    n = 30_000
    o = rng.uniform(-3, 3, size=(n, 3))
    d = rng.normal(size=(n, 3)) * rng.uniform(0.1, 5.0, size=(n, 1))
    tmax = np.where(rng.random(n) < 0.2, np.inf, rng.uniform(0.05, 3.0, n))
    caster = RayCaster(tris, threads=2, chunk=4_000)
    want = caster.occluded(o, d, tmax)
    o32, d32, tf = _staged(o, d, tmax)
    np.testing.assert_array_equal(caster.occluded_rays(o32, d32, tf), want)
    np.testing.assert_array_equal(caster.occluded_rays(o32, d32, tf, threaded=True), want)
    assert want.any() and not want.all()
    # tfar is inclusive (occluded's strict bound is one ulp below). A negative tfar is not
    # tested: Embree leaves it undefined (True on an AVX-512 Xeon, False on an AVX2 EPYC) and
    # the ray generator never makes one.
    tri = np.array([[[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [0.0, 1.0, 0.0]]])
    c = RayCaster(tri)
    o1 = np.tile(np.float32([0, 0, 1]), (3, 1))
    d1 = np.tile(np.float32([0, 0, -1]), (3, 1))
    got = c.occluded_rays(o1, d1, np.float32([1.0, np.nextafter(np.float32(1), np.float32(0)), 0.5]))
    np.testing.assert_array_equal(got, [True, False, False])
    assert RayCaster(np.zeros((0, 3, 3))).occluded_rays(o1, d1, np.ones(3, np.float32)).tolist() == [False] * 3
    assert c.occluded_rays(o1[:0], d1[:0], np.ones(0, np.float32)).shape == (0,)


@pytest.mark.parametrize("origins,directions,tfar,match", [
    (np.zeros((4, 3)), np.ones((4, 3), np.float32), np.ones(4, np.float32), "origins must be C-contiguous float32"),
    (np.zeros((4, 3), np.float32), np.ones((3, 3), np.float32), np.ones(4, np.float32), "directions"),
    (np.zeros((4, 3), np.float32), np.ones((4, 3), np.float32), np.ones(5, np.float32), "tfar"),
    (np.zeros((4, 3), np.float32), np.ones((4, 6), np.float32)[:, ::2], np.ones(4, np.float32), "C-contiguous"),
    (np.zeros(4, np.float32), np.ones((4, 3), np.float32), np.ones(4, np.float32), r"\(N, 3\)"),
])
def test_occluded_rays_validation(origins, directions, tfar, match):
    c = RayCaster(_test_meshes()["box"])
    with pytest.raises(ValueError, match=match):
        c.occluded_rays(origins, directions, tfar)


def test_small_batches_use_every_thread():
    """Below the chunk size the rays are still split over the threads (same results)."""
    seen = []
    c = RayCaster(_test_meshes()["box"], threads=2, chunk=1 << 20)
    c._parallel(lambda lo, hi: seen.append((lo, hi)), 20_000)
    assert sorted(seen) == [(0, 10_000), (10_000, 20_000)]
    seen.clear()
    c._parallel(lambda lo, hi: seen.append((lo, hi)), 3_000)       # below _MIN_RAYS_PER_THREAD
    assert seen == [(0, 3_000)]


def test_empty_scene():
    c = RayCaster(np.zeros((0, 3, 3)))
    assert not c.occluded([[0.0, 0, 0]], [[1.0, 0, 0]], [np.inf]).any()
    t, idx = c.first_hit([[0.0, 0, 0]], [[1.0, 0, 0]])
    assert np.isinf(t[0]) and idx[0] == -1


@pytest.mark.parametrize("origins,directions,tmax,match", [
    (np.zeros((4, 2)), np.ones((4, 2)), np.ones(4), "origins must have shape"),
    (np.zeros((4, 3)), np.ones((3, 3)), np.ones(4), "directions must have the same shape"),
    (np.full((4, 3), np.nan), np.ones((4, 3)), np.ones(4), "origins must be finite"),
    (np.zeros((4, 3)), np.full((4, 3), np.inf), np.ones(4), "directions must be finite"),
    (np.zeros((4, 3)), np.ones((4, 3)), np.ones(5), "tmax must have shape"),
    (np.zeros((4, 3)), np.ones((4, 3)), np.full(4, np.nan), "tmax must not contain NaN"),
    (np.zeros((4, 3)), np.zeros((4, 3)), np.ones(4), "directions must be non-zero"),
])
def test_occluded_validation(origins, directions, tmax, match):
    c = RayCaster(_test_meshes()["box"])
    with pytest.raises(ValueError, match=match):
        c.occluded(origins, directions, tmax)


def test_triangle_validation():
    with pytest.raises(ValueError, match=r"shape \(T, 3, 3\)"):
        RayCaster(np.zeros((4, 3)))
    bad = np.zeros((2, 3, 3))
    bad[1, 1, 1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        RayCaster(bad)


def test_missing_embreex_gives_install_hint(monkeypatch):
    for mod in ("embreex", "embreex.rtcore_scene", "embreex.mesh_construction"):
        monkeypatch.setitem(sys.modules, mod, None)      # makes import fail
    with pytest.raises(ImportError, match=r"pip install shadowlab\[oracle\]"):
        RayCaster(np.zeros((1, 3, 3)))
