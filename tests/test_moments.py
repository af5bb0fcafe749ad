"""The moment family (shadowlab.core.techniques.moments): evsm2, evsm4, msm.

Closed forms: the Hamburger reconstruction (Cholesky, kernel polynomial, three-point weights)
recovers a three-point distribution exactly and a two-depth distribution in the limit of a
small moment bias; the Hausdorff four-point solution recovers {-1, x_f, x, 1}; Chebyshev's bound
and the light-bleeding reduction against the formula. Whole pipeline: evsm2/evsm4/msm against a
naive NumPy implementation (np.pad prefilter, hand bilinear, np.linalg.solve + np.roots for MSM)
on a small scene, for every light type through the property tests; bad input.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

import shadowlab as sl
from shadowlab import cli
from shadowlab.core.lightspace import light_space
from shadowlab.core.parallel import run_items
from shadowlab.core.techniques.filterable import chebyshev_upper_bound
from shadowlab.core.techniques.moments import (EVSM2, EVSM4, MSM, MSM_BIAS_TARGET, MomentSettings,
                                               _four_point_intensity, _moments_kernel, _one_face_moments_kernel,
                                               _three_point_intensity, hamburger_roots, moment_maps, msm_intensity)
from shadowlab.core.techniques.receiver import surfaces
from shadowlab.vocab.errors import ParameterError
from naive import naive_bilinear, naive_prefilter
from one_face import DIRECTIONAL, SPOT, one_face_case

SCENE = {
    "camera": {"eye": [0.5, 6.0, 5.0], "target": [0, 0, 0], "width": 48, "height": 36},
    "light": {"type": "directional", "position": [1.0, 8.0, 1.0], "target": [0, 0, 0], "half_extent": 4.0,
              "near": 1.0, "far": 15.0, "resolution": 64},
    "meshes": [{"name": "floor", "primitive": "plane", "size": 8},
               {"name": "low", "primitive": "box", "extents": [1.5, 0.2, 1.5], "transform": {"translate": [0, 1, 0]}},
               {"name": "high", "primitive": "box", "extents": [1.0, 0.2, 1.0],
                "transform": {"translate": [0.6, 2.2, 0.3]}}],
}


def moments_of(points, weights, order=4):
    points, weights = np.asarray(points, float), np.asarray(weights, float)
    return [float(np.sum(weights * points ** k)) for k in range(1, order + 1)]


# ---------------------------------------------------------------------------------------
# closed forms of the reconstruction


@pytest.mark.parametrize("xf, others, g", [(0.0, (-0.6, 0.5), 0.3), (0.5, (-0.6, 0.0), 0.6), (-0.6, (0.0, 0.5), 0.0)])
def test_hamburger_recovers_a_three_point_distribution_exactly(xf, others, g):
    """Moments of {-0.6: 0.3, 0: 0.3, 0.5: 0.4} with the receiver on one of its points: the kernel
    polynomial's roots are the two other points and G is the weight in front of the receiver."""
    b = moments_of([-0.6, 0.0, 0.5], [0.3, 0.3, 0.4])
    x2, x3, ok = hamburger_roots(*b, xf)
    assert ok
    assert x2 == pytest.approx(others[0], abs=1e-12) and x3 == pytest.approx(others[1], abs=1e-12)
    assert _three_point_intensity(b[0], b[1], xf, x2, x3) == pytest.approx(g, abs=1e-12)
    assert msm_intensity(*b, xf, 1e-13, False) == pytest.approx(g, abs=1e-9)


def test_hamburger_roots_match_numpy_linear_algebra():
    """The Cholesky solve of B c = (1, x_f, x_f^2) and the quadratic roots against np.linalg.solve
    and np.roots on random well-conditioned moment vectors (five-point distributions)."""
    rng = np.random.default_rng(1)
    for _ in range(50):
        points, weights = rng.uniform(-1, 1, 5), rng.dirichlet(np.ones(5))
        b = moments_of(points, weights)
        xf = float(rng.uniform(-1, 1))
        hankel = np.array([[1, b[0], b[1]], [b[0], b[1], b[2]], [b[1], b[2], b[3]]])
        c = np.linalg.solve(hankel, [1.0, xf, xf * xf])
        expect = np.sort(np.roots([c[2], c[1], c[0]]).real)
        x2, x3, ok = hamburger_roots(*b, xf)
        assert ok
        np.testing.assert_allclose([x2, x3], expect, rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("a, b, wa", [(-0.5, 0.4, 0.3), (0.1, 0.9, 0.7), (-0.9, -0.2, 0.5)])
def test_two_depth_distribution_in_the_small_bias_limit(a, b, wa):
    """A receiver between two occluder depths a < b is shadowed by the weight at a; behind both by
    all of it; in front by none (the reconstruction of a two-depth distribution, alpha -> 0)."""
    m = moments_of([a, b], [wa, 1 - wa])
    for variant in (False, True):
        assert msm_intensity(*m, 0.5 * (a + b), 1e-7, variant) == pytest.approx(wa, abs=2e-3)
        assert msm_intensity(*m, b + 0.05, 1e-7, variant) == pytest.approx(1.0, abs=2e-3)
        assert msm_intensity(*m, a - 0.05, 1e-7, variant) == pytest.approx(0.0, abs=2e-3)


def test_moment_bias_blends_towards_the_papers_target():
    """alpha = 1 replaces the moments by (0, 0.63, 0, 0.63): the distribution {-1: 0.315, 0: 0.37,
    1: 0.315}, whatever the stored moments; a receiver on one of its points is shadowed by the
    weight of the points in front (0.315 at 0, 0.685 at 1)."""
    assert moments_of([-1, 0, 1], [0.315, 0.37, 0.315]) == pytest.approx(list(MSM_BIAS_TARGET))
    assert msm_intensity(0.3, 0.2, 0.1, 0.1, 0.0, 1.0, False) == pytest.approx(0.315, abs=1e-12)
    assert msm_intensity(0.3, 0.2, 0.1, 0.1, 1.0, 1.0, False) == pytest.approx(0.685, abs=1e-12)


def test_hausdorff_four_point_solution_closed_form():
    """Moments of {-1: 0.1, x_f: 0.2, 0.7: 0.3, 1: 0.4} with the receiver at x_f = 0.2: the free
    point is 0.7 and G is the weight at -1; with the receiver at 0.7 it is -1's plus x_f's."""
    pts, w = [-1.0, 0.2, 0.7, 1.0], [0.1, 0.2, 0.3, 0.4]
    b = moments_of(pts, w)
    assert _four_point_intensity(*b, 0.2) == pytest.approx(0.1, abs=1e-12)
    assert _four_point_intensity(*b, 0.7) == pytest.approx(0.3, abs=1e-12)
    # Hamburger's three-point solution leaves [-1, 1] on these moments; the Hausdorff variant does not.
    x2, x3, ok = hamburger_roots(*b, 0.2)
    assert ok and (x2 < -1.0 or x3 > 1.0)
    assert msm_intensity(*b, 0.2, 1e-13, True) == pytest.approx(0.1, abs=1e-7)


def test_hausdorff_equals_hamburger_inside_the_interval():
    rng = np.random.default_rng(2)
    for _ in range(50):
        b = moments_of(rng.uniform(-0.9, 0.9, 3), rng.dirichlet(np.ones(3)))
        xf = float(rng.uniform(-0.9, 0.9))
        x2, x3, ok = hamburger_roots(*b, xf)
        if ok and -1.0 <= x2 and x3 <= 1.0:
            assert msm_intensity(*b, xf, 3e-5, True) == msm_intensity(*b, xf, 3e-5, False)


def test_chebyshev_bound_and_light_bleeding_reduction_formula():
    for mean, second, t, floor, a in [(0.3, 0.1, 0.5, 0.0, 0.0), (0.3, 0.1, 0.5, 0.0, 0.4), (0.2, 0.05, 0.9, 0.0, 0.2),
                                      (0.5, 0.25, 0.6, 1e-3, 0.0), (0.5, 0.25, 0.6, 1e-3, 0.99)]:
        variance = max(second - mean * mean, floor)
        p = variance / (variance + (t - mean) ** 2)
        expect = min(max((p - a) / (1 - a), 0.0), 1.0)
        assert chebyshev_upper_bound(mean, second, t, floor, a) == pytest.approx(expect, rel=1e-12, abs=1e-15)
    assert chebyshev_upper_bound(0.5, 0.3, 0.5, 0.0, 0.5) == 1.0  # not behind the mean: lit


# ---------------------------------------------------------------------------------------
# the whole technique against a naive NumPy implementation


def naive_msm_intensity(b, xf, alpha):
    b = (1 - alpha) * np.asarray(b) + alpha * np.asarray(MSM_BIAS_TARGET)
    hankel = np.array([[1, b[0], b[1]], [b[0], b[1], b[2]], [b[1], b[2], b[3]]])
    c = np.linalg.solve(hankel, [1.0, xf, xf * xf])
    x2, x3 = np.sort(np.roots([c[2], c[1], c[0]]).real)
    # The weights of the three points: the Vandermonde system with the first two moments.
    pts = np.array([xf, x2, x3])
    w = np.linalg.solve(np.vstack([np.ones(3), pts, pts ** 2]), [1.0, b[0], b[1]])
    return float(np.clip(np.sum(w[pts < xf]), 0, 1))


def naive_moments(gb, sm, technique, blur=5, positive=40.0, negative=5.0, min_variance=1e-6, bleed=0.2, alpha=3e-5,
                  depth_bias=0.002):
    t_map = np.where(np.isfinite(sm.linear_depth[0]),
                     np.clip((sm.linear_depth[0].astype(np.float64) - sm.near) / (sm.far - sm.near), 0, 1), 1.0)
    x_map = 2 * t_map - 1
    if technique == "msm":
        channels = [x_map ** k for k in range(1, 5)]
    else:
        e, n = np.exp(positive * x_map), -np.exp(-negative * x_map)
        channels = [e, e * e] + ([n, n * n] if technique == "evsm4" else [])
    maps = [naive_prefilter(c, blur) for c in channels]
    r = sm.resolution
    m = sm.light_proj @ sm.light_view[0]
    out = np.ones(gb.mask.shape)
    for row, col in zip(*np.nonzero(gb.mask)):
        p = np.append(gb.position[row, col].astype(np.float64), 1.0)
        c = m @ p
        ndc = c[:3] / c[3]
        u, v, d = (ndc[0] + 1) * 0.5 * r, (1 - ndc[1]) * 0.5 * r, 0.5 * ndc[2] + 0.5
        if not (0 <= u < r and 0 <= v < r and 0 <= d <= 1):
            continue
        t = np.clip((-(sm.light_view[0] @ p)[2] - sm.near) / (sm.far - sm.near), 0, 1)
        b = [naive_bilinear(mm, u, v) for mm in maps]
        x = 2 * t - 1
        if technique == "msm":
            out[row, col] = 1 - naive_msm_intensity(b, 2 * (t - depth_bias) - 1, alpha)
            continue
        vis = 1.0
        for k, (w, slope) in enumerate([(math.exp(positive * x), 2 * positive * math.exp(positive * x)),
                                        (-math.exp(-negative * x), 2 * negative * math.exp(-negative * x))]):
            if k == 1 and technique != "evsm4":
                break
            mean, second = b[2 * k], b[2 * k + 1]
            if w > mean:
                var = max(second - mean * mean, min_variance * slope * slope)
                pch = var / (var + (w - mean) ** 2)
                vis = min(vis, min(max((pch - bleed) / (1 - bleed), 0), 1))
        out[row, col] = vis
    return out


@pytest.fixture(scope="module")
def buffers():
    scene = sl.scene_from_dict(SCENE)
    return sl.render_gbuffer(scene), sl.render_shadow_map(scene)


@pytest.mark.parametrize("technique", ["evsm2", "evsm4", "msm"])
def test_moment_techniques_match_a_naive_numpy_implementation(technique, buffers):
    gb, sm = buffers
    ours = sl.visibility(gb, sm, technique)
    naive = naive_moments(gb, sm, technique)
    assert ours.dtype == np.float32 and ours.shape == gb.mask.shape
    assert ((ours > 0.5) != (naive > 0.5)).sum() == 0
    np.testing.assert_allclose(ours, naive, atol=2e-4)
    assert (ours < 0.5).sum() > 20, "the scene must have shadow"


# Every parameter given, so the settings the per-pixel kernel gets are these.
MOMENT_SETTINGS = [
    ("evsm2", dict(blur=3, filter="box", positive_exponent=20.0, min_variance=1e-5, light_bleed_reduction=0.1)),
    ("evsm4", dict(blur=5, filter="gaussian", positive_exponent=30.0, negative_exponent=8.0, min_variance=1e-6,
                   light_bleed_reduction=0.3)),
    ("msm", dict(blur=5, filter="box", variant="hamburger", moment_bias=3e-5, depth_bias=0.002)),
    ("msm", dict(blur=3, filter="gaussian", variant="hausdorff", moment_bias=1e-4, depth_bias=0.0)),
]


def moment_settings(technique, p):
    """The MomentSettings that ``technique`` builds from parameters ``p``."""
    if technique == "msm":
        return MomentSettings(MSM, 0.0, 0.0, 0.0, 0.0, p["moment_bias"], p["depth_bias"], p["variant"] == "hausdorff")
    return MomentSettings(EVSM2 if technique == "evsm2" else EVSM4, p["positive_exponent"],
                          p.get("negative_exponent", 0.0), p["min_variance"], p["light_bleed_reduction"], 0.0, 0.0,
                          False)


@pytest.mark.parametrize("doc", [SPOT, DIRECTIONAL], ids=["spot", "directional"])
@pytest.mark.parametrize("technique, params", MOMENT_SETTINGS,
                         ids=["evsm2", "evsm4", "msm-hamburger", "msm-hausdorff"])
def test_one_face_kernel_equals_the_per_pixel_kernel(doc, technique, params):
    """Under a spot or directional light a row's receivers are computed first, vectorised
    (moments._one_face_moments_kernel); the point lights' per-pixel kernel gives the same bits,
    footprints partly off the map included."""
    sm, gb = one_face_case(doc, "float32", 13, edges=True)
    ours = sl.visibility(gb, sm, technique, **params)
    settings = moment_settings(technique, params)
    maps = moment_maps(sm, settings.method, params["blur"], params["filter"], settings.positive, settings.negative)
    theirs = np.empty(gb.mask.shape, np.float32)
    run_items(_moments_kernel, theirs.shape[0], surfaces(gb), light_space(sm), maps, settings, theirs)
    np.testing.assert_array_equal(ours, theirs)
    assert _one_face_moments_kernel.signatures  # the public path took the one-face kernel
    assert np.count_nonzero(ours < 0.5) > 0 and np.count_nonzero((ours > 0.0) & (ours < 1.0)) > 0


def test_evsm4_is_never_brighter_than_evsm2(buffers):
    """evsm4 takes the smaller of the positive bound (evsm2's) and the negative one."""
    gb, sm = buffers
    assert np.all(sl.visibility(gb, sm, "evsm4") <= sl.visibility(gb, sm, "evsm2"))


def test_light_bleeding_reduction_darkens_evsm(buffers):
    gb, sm = buffers
    lo = sl.visibility(gb, sm, "evsm2", light_bleed_reduction=0.0)
    hi = sl.visibility(gb, sm, "evsm2", light_bleed_reduction=0.5)
    assert np.all(hi <= lo) and (hi < lo).any()


# ---------------------------------------------------------------------------------------
# bad input

BAD = [
    ("msm", {"variant": "hamburgr"}, "msm.variant must be one of hamburger, hausdorff"),
    ("msm", {"moment_bias": 0}, "msm.moment_bias must be > 0"),
    ("msm", {"moment_bias": 0.6}, "msm.moment_bias must be <= 0.5"),
    ("msm", {"depth_bias": -0.1}, "msm.depth_bias must be >= 0"),
    ("evsm2", {"positive_exponent": 43}, "evsm2.positive_exponent must be <= 42"),
    ("evsm4", {"negative_exponent": 0}, "evsm4.negative_exponent must be > 0"),
    ("evsm4", {"positive_exponent": -1}, "evsm4.positive_exponent must be > 0"),
    ("evsm2", {"negative_exponent": 5}, "technique 'evsm2' has no parameter 'negative_exponent'"),
    ("evsm4", {"light_bleed_reduction": 1.0}, "evsm4.light_bleed_reduction must be <= 0.999"),
]


@pytest.mark.parametrize("technique, params, words", BAD, ids=[f"{t}-{next(iter(p))}" for t, p, _ in BAD])
def test_bad_moment_parameters_are_one_line_errors(technique, params, words, buffers, tmp_path, capsys):
    gb, sm = buffers
    with pytest.raises(ParameterError) as info:
        sl.visibility(gb, sm, technique, **params)
    assert words in str(info.value) and "\n" not in str(info.value)
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps(SCENE))
    key, value = next(iter(params.items()))
    assert cli.main(["render", str(scene), "-t", technique, "--set", f"{key}={value}", "--out",
                     str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err, err
    assert not (tmp_path / "o").exists()
