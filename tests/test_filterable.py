"""shadowlab.core.techniques.filterable: vsm and esm under a spot or directional light (a row's
receivers vectorised, then fetched) against the per-pixel kernel the point lights keep, and
against a naive NumPy implementation (np.pad prefilter, hand bilinear), on receivers chosen to
reach every branch the row turns into a select and footprints partly off the map."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import shadowlab as sl
from shadowlab.core.lightspace import light_space
from shadowlab.core.parallel import run_items
from shadowlab.core.techniques import filterable
from shadowlab.core.techniques.receiver import surfaces
from naive import naive_bilinear, naive_prefilter
from one_face import DIRECTIONAL, SPOT, one_face_case

VSM_SETTINGS = [dict(blur=1, min_variance=1e-6, light_bleed_reduction=0.0),
                dict(blur=5, filter="box", min_variance=1e-5, light_bleed_reduction=0.2),
                dict(blur=7, filter="gaussian", min_variance=1e-4, light_bleed_reduction=0.6)]
ESM_SETTINGS = [dict(blur=1, exponent=20.0), dict(blur=5, filter="box", exponent=60.0),
                dict(blur=3, filter="gaussian", exponent=80.0)]


def moment_maps(sm, technique, params):
    """The prefiltered (C, F, R, R) maps that ``technique`` builds from ``sm``."""
    z = filterable.normalized_depth(sm)
    blur, shape = params.get("blur", 5), params.get("filter", "gaussian")
    if technique == "vsm":
        return np.stack([filterable.prefilter(z, blur, shape), filterable.prefilter(z * z, blur, shape)])
    return filterable.prefilter(np.exp(params["exponent"] * (z - 1.0)), blur, shape)[None]


def per_pixel(gb, sm, technique, params):
    """The visibility of the per-pixel kernel (the point lights' path) with the same maps."""
    if technique == "vsm":
        settings = filterable.FilterableSettings(filterable.VSM, params["min_variance"],
                                                 params["light_bleed_reduction"], 0.0)
    else:
        settings = filterable.FilterableSettings(filterable.ESM, 0.0, 0.0, params["exponent"])
    out = np.empty(gb.mask.shape, np.float32)
    run_items(filterable._filterable_kernel, out.shape[0], surfaces(gb), light_space(sm),
              np.ascontiguousarray(moment_maps(sm, technique, params)), settings, out)
    return out


def light_coordinates(sm, p):
    """(u, v, window depth, normalised linear depth t, inside) of world point ``p`` in a
    one-face map, with NumPy matrices."""
    q = np.append(np.asarray(p, dtype=np.float64), 1.0)
    c = sm.light_proj @ sm.light_view[0] @ q
    if c[3] <= 0:
        return 0.0, 0.0, 0.0, 0.0, False
    r = sm.resolution
    u, v, d = (c[0] / c[3] + 1) * 0.5 * r, (1 - c[1] / c[3]) * 0.5 * r, 0.5 * c[2] / c[3] + 0.5
    t = min(max((-(sm.light_view[0] @ q)[2] - sm.near) / (sm.far - sm.near), 0.0), 1.0)
    return u, v, d, t, bool(0 <= u < r and 0 <= v < r and 0 <= d <= 1)


def off_map_footprints(gb, sm):
    """How many receivers inside the light's frustum have a bilinear footprint that leaves the map."""
    r, count = sm.resolution, 0
    for p in gb.position[gb.mask]:
        u, v, d, t, inside = light_coordinates(sm, p)
        count += inside and not (1.0 <= u < r - 1.0 and 1.0 <= v < r - 1.0)
    return count


@pytest.mark.parametrize("doc", [SPOT, DIRECTIONAL], ids=["spot", "directional"])
@pytest.mark.parametrize("technique", ["vsm", "esm"])
def test_one_face_kernel_equals_the_per_pixel_kernel(doc, technique):
    sm, gb = one_face_case(doc, "float32", 5, edges=True)
    assert off_map_footprints(gb, sm) > 20  # the clamped fetch is taken
    for params in (VSM_SETTINGS if technique == "vsm" else ESM_SETTINGS):
        ours = sl.visibility(gb, sm, technique, **params)
        np.testing.assert_array_equal(ours, per_pixel(gb, sm, technique, params), err_msg=str(params))
        assert filterable._one_face_filterable_kernel.signatures  # the public path took the one-face kernel
        # Lit, shadowed and partly lit receivers were all tested.
        assert np.count_nonzero(ours < 0.5) > 0 and np.count_nonzero((ours > 0.0) & (ours < 1.0)) > 0


def naive_vsm(gb, sm, blur, min_variance, bleed):
    """VSM of a one-face light in NumPy: the box-blurred moments fetched bilinearly with the
    corners clamped to the map, Chebyshev's bound, the light-bleeding reduction."""
    z = np.where(np.isfinite(sm.linear_depth[0]),
                 np.clip((sm.linear_depth[0].astype(np.float64) - sm.near) / (sm.far - sm.near), 0, 1), 1.0)
    mean_map, second_map = naive_prefilter(z, blur), naive_prefilter(z * z, blur)
    out = np.ones(gb.mask.shape)
    for row, col in zip(*np.nonzero(gb.mask)):
        u, v, d, t, inside = light_coordinates(sm, gb.position[row, col])
        if not inside:
            continue
        mean, second = naive_bilinear(mean_map, u, v), naive_bilinear(second_map, u, v)
        if t > mean:
            var = max(second - mean * mean, min_variance)
            p_lit = var / (var + (t - mean) ** 2)
            out[row, col] = min(max((p_lit - bleed) / (1 - bleed), 0.0), 1.0)
    return out


@pytest.mark.parametrize("doc", [SPOT, DIRECTIONAL], ids=["spot", "directional"])
def test_one_face_vsm_matches_a_naive_numpy_implementation(doc):
    sm, gb = one_face_case(doc, "float32", 9, edges=True)
    ours = sl.visibility(gb, sm, "vsm", blur=5, filter="box", min_variance=1e-5, light_bleed_reduction=0.2)
    naive = naive_vsm(gb, sm, 5, 1e-5, 0.2)
    np.testing.assert_allclose(ours, naive, atol=2e-4)
    assert np.count_nonzero(naive < 0.5) > 20 and np.count_nonzero(naive == 1.0) > 20


def test_one_face_esm_matches_its_closed_form_on_a_uniform_map():
    """A map whose texels all hold one depth z_occ: the blurred exp map is exp(c (z_occ - 1))
    everywhere, so each receiver's ESM visibility is min(exp(c (z_occ - t)), 1), also where its
    footprint leaves the map."""
    sm, gb = one_face_case(SPOT, "float32", 3, edges=True)
    z_occ = 0.4
    linear = np.full_like(sm.linear_depth, sm.near + z_occ * (sm.far - sm.near))
    uniform = dataclasses.replace(sm, linear_depth=linear)
    c = 30.0
    ours = sl.visibility(gb, uniform, "esm", blur=3, filter="box", exponent=c)
    checked = 0
    for row, col in zip(*np.nonzero(gb.mask)):
        u, v, d, t, inside = light_coordinates(sm, gb.position[row, col])
        if not inside:
            assert ours[row, col] == 1.0
            continue
        assert ours[row, col] == pytest.approx(min(math.exp(c * (z_occ - t)), 1.0), rel=1e-5, abs=1e-6)
        checked += 1
    assert checked > 100
