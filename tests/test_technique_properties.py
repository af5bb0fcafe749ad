"""Properties every visibility technique must have, on small random scenes (hypothesis).

Scenes: a floor with one box or sphere occluder above it, a random spot, directional or point
light, a camera looking at the floor from above (32 x 24 pixels, 64^2 shadow maps), all built
with ``sl.scene_from_dict``. Properties:

* every technique returns (H, W) float32 in [0, 1], 1 on background pixels, for its
  defaults and for random valid parameters;
* PCF with a 1-texel box and no bias, offset or receiver plane is ``hard``, bit for bit;
  so are ``bias`` with zero biases and PCF with a zero-radius disk;
* PCF (and ``bias``, ``second_depth``) visibility never decreases when constant_bias grows;
* every technique, and both passes, give bit-identical results with 1 and 2 Numba threads.
"""
from __future__ import annotations

import math
import warnings

import numba
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import shadowlab as sl

TECHNIQUES = sl.technique_names()
FAST = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
SLOW = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])

ZERO_BIAS = dict(constant_bias=0.0, slope_bias=0.0, normal_offset=0.0)


@pytest.fixture(autouse=True)
def one_numba_thread():
    """Run on one Numba thread (restored afterwards): the results do not depend on the thread
    count (test_bit_identical_across_thread_counts), and on a busy shared machine waking the
    worker threads for each tiny parallel kernel costs more than the kernel."""
    saved = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(saved)


def _up_for(position, target):
    forward = np.subtract(target, position)
    forward = forward / np.linalg.norm(forward)
    return [0.0, 1.0, 0.0] if abs(forward[1]) < 0.9 else [0.0, 0.0, -1.0]


@st.composite
def scene_dicts(draw, width=32, height=24, resolution=64, kinds=("spot", "directional", "point")):
    """A valid scene document: floor, one occluder, a light of a random type, a camera."""
    floor = draw(st.floats(6.0, 10.0))
    meshes = [{"name": "floor", "primitive": "plane", "size": floor}]
    centre = [draw(st.floats(-1.5, 1.5)), draw(st.floats(0.6, 2.0)), draw(st.floats(-1.5, 1.5))]
    if draw(st.booleans()):
        extents = [draw(st.floats(0.3, 1.5)) for _ in range(3)]
        centre[1] = max(centre[1], extents[1] / 2 + 0.05)
        meshes.append({"name": "box", "primitive": "box", "extents": extents,
                       "transform": {"translate": centre,
                                     "rotate_deg": [0.0, draw(st.floats(0.0, 90.0)), 0.0]}})
    else:
        radius = draw(st.floats(0.3, 0.9))
        centre[1] = max(centre[1], radius + 0.05)
        meshes.append({"name": "sphere", "primitive": "icosphere", "radius": radius,
                       "subdivisions": draw(st.integers(1, 2)), "transform": {"translate": centre}})

    kind = draw(st.sampled_from(kinds))
    azimuth = math.radians(draw(st.floats(0.0, 360.0)))
    elevation = math.radians(draw(st.floats(25.0, 85.0)))
    direction = np.array([math.cos(elevation) * math.cos(azimuth), math.sin(elevation),
                          math.cos(elevation) * math.sin(azimuth)])
    target = [draw(st.floats(-1.0, 1.0)), 0.0, draw(st.floats(-1.0, 1.0))]
    if kind == "spot":
        position = (np.array(target) + direction * draw(st.floats(5.0, 9.0))).tolist()
        light = {"type": "spot", "position": position, "target": target, "up": _up_for(position, target),
                 "fov_y_deg": draw(st.floats(40.0, 100.0)), "near": 0.5, "far": 25.0,
                 "size": draw(st.floats(0.0, 1.0))}
    elif kind == "directional":
        position = (np.array(target) + direction * 12.0).tolist()
        light = {"type": "directional", "position": position, "target": target, "up": _up_for(position, target),
                 "half_extent": draw(st.floats(4.0, 7.0)), "near": 1.0, "far": 30.0,
                 "angular_size_deg": draw(st.floats(0.0, 5.0))}
    else:
        position = (direction * draw(st.floats(3.5, 7.0))).tolist()
        light = {"type": "point", "position": position, "near": 0.2, "far": 25.0, "size": draw(st.floats(0.0, 0.5))}
    light["resolution"] = resolution

    cam_azimuth = math.radians(draw(st.floats(0.0, 360.0)))
    cam_elevation = math.radians(draw(st.floats(30.0, 70.0)))
    distance = draw(st.floats(7.0, 12.0))
    eye = [distance * math.cos(cam_elevation) * math.cos(cam_azimuth), distance * math.sin(cam_elevation),
           distance * math.cos(cam_elevation) * math.sin(cam_azimuth)]
    camera = {"eye": eye, "target": [0.0, 0.0, 0.0], "width": width, "height": height,
              "fov_y_deg": draw(st.floats(35.0, 60.0))}
    return {"camera": camera, "light": light, "meshes": meshes}


def render(doc):
    scene = sl.scene_from_dict(doc)
    return scene, sl.render_gbuffer(scene), sl.render_shadow_map(scene)


def vis(gb, sm, technique, **params):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sl.ShadowlabWarning)  # second_depth on open casters (the floor)
        return sl.visibility(gb, sm, technique, **params)


def check_range(v, gb, label):
    assert v.dtype == np.float32, label
    assert v.shape == gb.mask.shape, label
    assert np.all(np.isfinite(v)), f"{label}: NaN or inf"
    assert v.min() >= 0.0 and v.max() <= 1.0, f"{label}: outside [0, 1]: {v.min()} .. {v.max()}"
    assert np.all(v[~gb.mask] == 1.0), f"{label}: background pixels not lit"


# Ranges to draw unbounded float parameters from, by name (their table gives lo only).
FLOAT_SPAN = {"constant_bias": 0.01, "slope_bias": 0.02, "max_bias": 0.05, "normal_offset": 3.0, "radius": 4.0,
              "light_size": 2.0, "search_radius": 12.0, "max_search_radius": 64.0, "max_filter_radius": 64.0,
              "blocker_bias": 0.5, "linear_bias": 0.5, "min_variance": 1e-3}
INT_SPAN = {"size": 9, "samples": 32, "blocker_samples": 32, "filter_samples": 32, "blur": 9, "seed": 1000}


def param_values(name, p):
    """A strategy of valid values of one parameter of TECHNIQUE_PARAMS (kept small: tiny renders)."""
    if p.choices is not None:
        return st.sampled_from(p.choices)
    if p.boolean:
        return st.booleans()
    lo = p.lo if p.lo is not None else 0.0
    if p.integer:
        hi = min(p.hi if p.hi is not None else lo + INT_SPAN.get(name, 8), lo + INT_SPAN.get(name, 8))
        ints = st.integers(int(lo), int(hi))
        return ints.filter(lambda n: n % 2 == 1) if p.odd else ints
    hi = p.hi if p.hi is not None else lo + FLOAT_SPAN.get(name, 1.0)
    values = st.floats(lo, hi, exclude_min=p.lo_open)
    return st.one_of(st.none(), values) if p.default is None else values


def technique_params(technique):
    spec = sl.TECHNIQUE_PARAMS[technique]
    return st.fixed_dictionaries({}, optional={name: param_values(name, p) for name, p in spec.items()})


# ---------------------------------------------------------------------------------------
# range and background


def test_every_technique_has_a_property_case():
    assert set(TECHNIQUES) == {"hard", "bias", "second_depth", "pcf", "pcss", "vsm", "esm", "evsm2", "evsm4",
                               "msm"}, \
        "a technique was added or renamed: check these properties cover it"


@FAST
@given(scene_dicts())
def test_every_technique_defaults_in_unit_range_and_lit_background(doc):
    scene, gb, sm = render(doc)
    assert (~gb.mask).any() or gb.mask.all()
    for technique in TECHNIQUES:
        check_range(vis(gb, sm, technique), gb, technique)


@FAST
@given(scene_dicts(), st.data())
def test_every_technique_random_params_in_unit_range(doc, data):
    scene, gb, sm = render(doc)
    for technique in TECHNIQUES:
        params = data.draw(technique_params(technique), label=technique)
        check_range(vis(gb, sm, technique, **params), gb, f"{technique} {params}")


@SLOW
@pytest.mark.slow
@given(scene_dicts(width=96, height=72, resolution=256), st.data())
def test_every_technique_random_params_in_unit_range_larger(doc, data):
    scene, gb, sm = render(doc)
    for technique in TECHNIQUES:
        params = data.draw(technique_params(technique), label=technique)
        check_range(vis(gb, sm, technique, **params), gb, f"{technique} {params}")


def test_all_background_is_all_lit():
    doc = {"camera": {"eye": [0, 5, 0], "target": [0, 10, 0], "up": [0, 0, -1], "width": 8, "height": 6},
           "light": {"type": "spot", "position": [0, 5, 0], "target": [0, 0, 0], "up": [0, 0, -1],
                     "resolution": 16},
           "meshes": [{"primitive": "plane", "size": 4}]}
    scene, gb, sm = render(doc)
    assert not gb.mask.any()
    for technique in TECHNIQUES:
        v = vis(gb, sm, technique)
        assert v.dtype == np.float32 and np.all(v == 1.0), technique


# ---------------------------------------------------------------------------------------
# special cases equal to hard


@FAST
@given(scene_dicts(), st.floats(0.0, 0.05), st.sampled_from(["one_minus_ndotl", "tan"]), st.booleans(),
       st.integers(0, 1000))
def test_degenerate_pcf_and_zero_bias_equal_hard_bit_for_bit(doc, max_bias, mode, rotate, seed):
    scene, gb, sm = render(doc)
    hard = vis(gb, sm, "hard")
    common = dict(ZERO_BIAS, max_bias=max_bias, slope_mode=mode)
    one_texel = vis(gb, sm, "pcf", kernel="box", size=1, receiver_plane=False, **common)
    assert one_texel.dtype == hard.dtype and np.array_equal(one_texel, hard), "pcf size=1 differs from hard"
    zero_bias = vis(gb, sm, "bias", **common)
    assert np.array_equal(zero_bias, hard), "bias with zero biases differs from hard"
    for kernel in ("poisson", "vogel"):
        disk = vis(gb, sm, "pcf", kernel=kernel, radius=0.0, receiver_plane=False, rotate=rotate, seed=seed,
                   **common)
        assert np.array_equal(disk, hard), f"pcf {kernel} radius=0 differs from hard"


# ---------------------------------------------------------------------------------------
# monotone in the constant bias


def pcf_settings():
    return st.fixed_dictionaries({
        "kernel": st.sampled_from(["box", "poisson", "vogel", "bilinear"]),
        "size": st.sampled_from([1, 3, 5]),
        "radius": st.floats(0.0, 3.0),
        "samples": st.integers(1, 16),
        "rotate": st.booleans(),
        "seed": st.integers(0, 100),
        "receiver_plane": st.booleans(),
        "slope_bias": st.floats(0.0, 0.01),
        "slope_mode": st.sampled_from(["one_minus_ndotl", "tan"]),
        "max_bias": st.floats(0.0, 0.05),
        "normal_offset": st.floats(0.0, 2.0),
    })


@FAST
@given(scene_dicts(), pcf_settings(), st.lists(st.floats(0.0, 0.03), min_size=2, max_size=4))
def test_pcf_is_monotone_in_constant_bias(doc, params, biases):
    scene, gb, sm = render(doc)
    previous = None
    for c in sorted(biases):
        v = vis(gb, sm, "pcf", constant_bias=c, **params)
        if previous is not None:
            worse = v < previous
            assert not worse.any(), (f"pcf visibility fell at {int(worse.sum())} pixels when constant_bias grew "
                                     f"to {c}: {params}")
        previous = v


@FAST
@given(scene_dicts(), st.floats(0.0, 0.01), st.floats(0.0, 0.05), st.floats(0.0, 2.0),
       st.sampled_from(["one_minus_ndotl", "tan"]), st.sampled_from(["midpoint", "second"]),
       st.floats(0.0, 0.02), st.floats(0.0, 0.02))
def test_bias_and_second_depth_are_monotone_in_constant_bias(doc, slope, max_bias, offset, mode, variant, a, b):
    scene, gb, sm = render(doc)
    lo, hi = sorted((a, b))
    common = dict(slope_bias=slope, max_bias=max_bias, normal_offset=offset, slope_mode=mode)
    assert np.all(vis(gb, sm, "bias", constant_bias=lo, **common) <= vis(gb, sm, "bias", constant_bias=hi, **common))
    assert np.all(vis(gb, sm, "second_depth", variant=variant, constant_bias=lo)
                  <= vis(gb, sm, "second_depth", variant=variant, constant_bias=hi))


# ---------------------------------------------------------------------------------------
# thread-count independence


def _max_threads():
    return numba.config.NUMBA_NUM_THREADS


def run_with_threads(n, fn):
    saved = numba.get_num_threads()
    numba.set_num_threads(n)
    try:
        return fn()
    finally:
        numba.set_num_threads(saved)


def _everything(doc, params):
    scene, gb, sm = render(doc)
    out = {f"gbuffer.{k}": getattr(gb, k) for k in ("position", "normal", "geometric_normal", "albedo", "depth",
                                                    "linear_depth", "triangle_id", "mesh_id", "mask")}
    out.update({f"shadow_map.{k}": getattr(sm, k) for k in ("depth", "second_depth", "linear_depth",
                                                            "triangle_id")})
    for technique in TECHNIQUES:
        out[technique] = vis(gb, sm, technique, **params.get(technique, {}))
    return out


def _assert_same(one, two):
    assert one.keys() == two.keys()
    differ = [k for k in one if not (one[k].dtype == two[k].dtype and one[k].shape == two[k].shape
                                     and np.array_equal(one[k], two[k], equal_nan=one[k].dtype.kind == "f"))]
    assert not differ, f"differ between 1 and 2 threads: {differ}"


@pytest.mark.skipif(_max_threads() < 2, reason="Numba has fewer than 2 threads here")
@settings(FAST, max_examples=12)
@given(scene_dicts(), st.data())
def test_bit_identical_across_thread_counts(doc, data):
    params = {t: data.draw(technique_params(t), label=t) for t in TECHNIQUES} if data.draw(st.booleans()) else {}
    saved = numba.get_num_threads()
    _assert_same(run_with_threads(1, lambda: _everything(doc, params)),
                 run_with_threads(2, lambda: _everything(doc, params)))
    assert numba.get_num_threads() == saved


@pytest.mark.slow
@pytest.mark.skipif(_max_threads() < 2, reason="Numba has fewer than 2 threads here")
@SLOW
@given(scene_dicts(width=160, height=120, resolution=256), st.data())
def test_bit_identical_across_thread_counts_larger(doc, data):
    params = {t: data.draw(technique_params(t), label=t) for t in TECHNIQUES}
    _assert_same(run_with_threads(1, lambda: _everything(doc, params)),
                 run_with_threads(2, lambda: _everything(doc, params)))


# ---------------------------------------------------------------------------------------
# the scene generator itself


@FAST
@given(scene_dicts())
def test_generated_scenes_are_useful(doc):
    """The generator's scenes are not empty: the camera sees surfaces and the light's map holds geometry."""
    scene, gb, sm = render(doc)
    assert gb.mask.any()
    assert (sm.depth < 1.0).any()
