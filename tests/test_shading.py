"""shadowlab.core.shading against independent NumPy computations and the sRGB closed form."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from shadowlab.core.scene import Light
from shadowlab.core.shading import (AMBIENT, BACKGROUND_RGB, channel_srgb8, depth_to_gray8, light_directions, shade,
                                    to_srgb8)
from shadowlab.vocab.errors import ParameterError

from naive import naive_depth_to_gray8, naive_shade
from scenes import synthetic_gbuffer

SETTINGS = settings(max_examples=40, deadline=None)


class _Scene:
    """shade() reads only ``scene.light``."""

    def __init__(self, light):
        self.light = light


def make_light(kind, position, target=(0.0, 0.0, 0.0), intensity=1.0):
    position = np.asarray(position, dtype=np.float64)
    if kind == "point":
        return Light(type="point", position=position, intensity=intensity)
    up = np.array([0.0, 1.0, 0.0]) if abs(position[1] - target[1]) < 0.9 * np.linalg.norm(
        position - np.asarray(target)) else np.array([0.0, 0.0, -1.0])
    return Light(type=kind, position=position, target=np.asarray(target, dtype=np.float64), up=up,
                 intensity=intensity)


def unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


coord = st.floats(-5.0, 5.0)
points_st = st.lists(st.tuples(coord, coord, coord), min_size=1, max_size=12)
kinds = st.sampled_from(["spot", "directional", "point"])


def random_gbuffer(rng, n):
    points = rng.uniform(-3, 3, (n, 3))
    normals = unit(rng.normal(size=(n, 3)))
    gb = synthetic_gbuffer(points, normals)
    gb.albedo = rng.uniform(0, 1, (1, n, 3)).astype(np.float32)
    gb.mask = rng.uniform(size=(1, n)) < 0.8
    return gb


def expected_shading(light, gb, vis, ambient):
    """albedo * (ambient + intensity * max(n.l, 0) * vis), BACKGROUND_RGB off the mask, in float64."""
    p = gb.position.astype(np.float64)
    if light.type == "directional":
        l_dir = np.broadcast_to(unit(light.position - light.target), p.shape)
    else:
        l_dir = unit(light.position - p)
    n_dot_l = np.maximum(np.einsum("...k,...k->...", gb.normal.astype(np.float64), l_dir), 0.0)
    out = gb.albedo.astype(np.float64) * (ambient + light.intensity * n_dot_l * np.asarray(vis, np.float64))[..., None]
    out[~gb.mask] = BACKGROUND_RGB
    return out


# ---------------------------------------------------------------------------------------
# shade


@SETTINGS
@given(kinds, st.tuples(st.floats(-8, 8), st.floats(4, 10), st.floats(-8, 8)), st.floats(0.0, 1.0),
       st.floats(0.0, 3.0), st.integers(1, 12), st.integers(0, 2**32 - 1))
def test_shade_matches_lambert_plus_ambient(kind, light_pos, ambient, intensity, n, seed):
    rng = np.random.default_rng(seed)
    light = make_light(kind, light_pos, intensity=intensity)
    gb = random_gbuffer(rng, n)
    vis = rng.uniform(0, 1, (1, n)).astype(np.float32)
    image = shade(_Scene(light), gb, vis, ambient=ambient)
    assert image.shape == (1, n, 3) and image.dtype == np.float32
    np.testing.assert_allclose(image, expected_shading(light, gb, vis, ambient), rtol=2e-6, atol=2e-6)
    np.testing.assert_array_equal(image[~gb.mask], np.broadcast_to(np.float32(BACKGROUND_RGB), image[~gb.mask].shape))


@SETTINGS
@given(kinds, st.integers(1, 10), st.integers(0, 2**32 - 1))
def test_shade_limits_in_shadow_and_facing_the_light(kind, n, seed):
    """vis = 0 leaves the ambient term; a normal facing the light with vis = 1 gets all of it."""
    rng = np.random.default_rng(seed)
    light = make_light(kind, [1.0, 6.0, 2.0], intensity=0.8)
    points = rng.uniform(-2, 2, (n, 3)) * [1, 0, 1]
    to_light = np.broadcast_to(unit(light.position - light.target), points.shape) if kind == "directional" \
        else unit(light.position - points)
    gb = synthetic_gbuffer(points, to_light)
    dark = shade(_Scene(light), gb, np.zeros((1, n), np.float32))
    np.testing.assert_allclose(dark, np.full((1, n, 3), AMBIENT), rtol=1e-6)
    lit = shade(_Scene(light), gb, np.ones((1, n), np.float32))
    np.testing.assert_allclose(lit, np.full((1, n, 3), AMBIENT + 0.8), rtol=1e-5)
    # Facing away: only ambient whatever the visibility (n.l is clamped at 0).
    gb_back = synthetic_gbuffer(points, -to_light)
    np.testing.assert_allclose(shade(_Scene(light), gb_back, np.ones((1, n), np.float32)), dark, rtol=1e-6)


@SETTINGS
@given(st.integers(1, 10), st.integers(0, 2**32 - 1), st.floats(0, 1), st.floats(0, 1))
def test_shade_is_monotone_in_visibility(n, seed, a, b):
    rng = np.random.default_rng(seed)
    light = make_light("spot", [0.0, 6.0, 1.0])
    gb = random_gbuffer(rng, n)
    lo, hi = sorted((a, b))
    dim = shade(_Scene(light), gb, np.full((1, n), lo, np.float32))
    bright = shade(_Scene(light), gb, np.full((1, n), hi, np.float32))
    assert np.all(dim <= bright)


def test_shade_rejects_bad_arguments():
    light = make_light("spot", [0.0, 6.0, 1.0])
    gb = synthetic_gbuffer([[0, 0, 0], [1, 0, 0]], [[0, 1, 0], [0, 1, 0]])
    with pytest.raises(ParameterError, match="shape"):
        shade(_Scene(light), gb, np.ones((2, 1), np.float32))
    for ambient in (-0.01, 1.01, float("nan")):
        with pytest.raises(ParameterError, match="ambient"):
            shade(_Scene(light), gb, np.ones((1, 2), np.float32), ambient=ambient)


# ---------------------------------------------------------------------------------------
# light_directions


@SETTINGS
@given(kinds, st.tuples(st.floats(-8, 8), st.floats(3, 10), st.floats(-8, 8)), points_st)
def test_light_directions(kind, light_pos, points):
    light = make_light(kind, light_pos)
    position = np.asarray(points, dtype=np.float32).reshape(1, -1, 3)
    assume(np.all(np.linalg.norm(position - np.asarray(light_pos), axis=-1) > 1e-3))
    dirs = light_directions(light, position)
    assert dirs.shape == position.shape and dirs.dtype == np.float64
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=-1), 1.0, atol=1e-12)
    if kind == "directional":
        # Constant: towards the light, against the shadow camera's view direction.
        np.testing.assert_allclose(dirs, np.broadcast_to(unit(light.position - light.target), dirs.shape),
                                   atol=1e-12)
    else:
        # From each point, walking its distance along the direction reaches the light.
        p = position.astype(np.float64)
        distance = np.linalg.norm(light.position - p, axis=-1, keepdims=True)
        np.testing.assert_allclose(p + distance * dirs, np.broadcast_to(light.position, p.shape),
                                   atol=1e-9 * (1 + distance.max()))


def test_light_direction_at_the_light_itself_is_finite():
    light = make_light("point", [1.0, 2.0, 3.0])
    dirs = light_directions(light, np.array([[[1.0, 2.0, 3.0], [1.0, 5.0, 3.0]]], dtype=np.float32))
    assert np.all(np.isfinite(dirs))
    np.testing.assert_allclose(dirs[0, 1], [0.0, -1.0, 0.0])


# ---------------------------------------------------------------------------------------
# to_srgb8


def srgb_closed_form(x: float) -> float:
    """IEC 61966-2-1 encoding of a linear value in [0, 1], scaled to [0, 255] (not rounded)."""
    x = min(max(x, 0.0), 1.0)
    return 255.0 * (12.92 * x if x <= 0.0031308 else 1.055 * x ** (1 / 2.4) - 0.055)


def test_to_srgb8_end_points_and_clipping():
    out = to_srgb8(np.array([0.0, 1.0, -0.5, 2.0, -np.inf, np.inf]))
    assert out.dtype == np.uint8
    np.testing.assert_array_equal(out, [0, 255, 0, 255, 0, 255])


def test_to_srgb8_linear_segment_and_threshold():
    # Below the threshold the curve is 12.92 x; the two pieces meet (almost) continuously there.
    t = 0.0031308
    assert to_srgb8(np.array([t]))[0] == round(12.92 * t * 255)
    assert abs(12.92 * t - (1.055 * t ** (1 / 2.4) - 0.055)) < 1e-6
    xs = np.array([0.0005, 0.001, 0.002, 0.003, t])
    np.testing.assert_array_equal(to_srgb8(xs), np.round(12.92 * xs * 255).astype(np.uint8))
    # Just above the threshold the power segment applies.
    x = 0.004
    assert to_srgb8(np.array([x]))[0] == round(255 * (1.055 * x ** (1 / 2.4) - 0.055))
    # Mid grey: linear 0.214 is about sRGB 0.5.
    assert abs(int(to_srgb8(np.array([0.2140411]))[0]) - 128) <= 1


@SETTINGS
@given(st.lists(st.floats(-0.5, 1.5), min_size=1, max_size=50))
def test_to_srgb8_matches_the_closed_form_and_is_monotone(values):
    x = np.array(values)
    out = to_srgb8(x)
    assert out.shape == x.shape and out.dtype == np.uint8
    for v, o in zip(values, out):
        exact = srgb_closed_form(v)
        if abs(exact - math.floor(exact) - 0.5) > 1e-6:  # not a rounding tie
            assert int(o) == round(exact)
        else:
            assert abs(int(o) - exact) <= 0.5 + 1e-6
    order = np.argsort(x, kind="stable")
    assert np.all(np.diff(out[order].astype(int)) >= 0)


def test_to_srgb8_inverts_the_srgb_decoding_at_every_level():
    k = np.arange(256)
    c = k / 255.0
    linear = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    np.testing.assert_array_equal(to_srgb8(linear), k)
    # Any shape, and images: (H, W, 3) in, (H, W, 3) out.
    image = np.broadcast_to(linear[:, None, None], (256, 2, 3))
    assert to_srgb8(image).shape == (256, 2, 3)


# ---------------------------------------------------------------------------------------
# depth_to_gray8


@SETTINGS
@given(st.lists(st.floats(0.0, 0.999), min_size=1, max_size=40), st.integers(0, 40))
def test_depth_to_gray8_range(drawn, n_empty):
    depth = np.array(drawn + [1.0] * n_empty + [np.inf, np.nan])
    out = depth_to_gray8(depth)
    assert out.dtype == np.uint8 and out.shape == depth.shape
    k = len(drawn)
    np.testing.assert_array_equal(out[k:], 255)  # empty and non-finite: white
    d = np.array(drawn)
    assert out[:k].max() <= 220
    assert out[:k][np.argmin(d)] == 0
    if d.max() > d.min():
        assert out[:k][np.argmax(d)] == 220
    else:
        assert np.all(out[:k] == 0)
    order = np.argsort(d, kind="stable")
    assert np.all(np.diff(out[:k][order].astype(int)) >= 0)  # nearer is darker
    # The stretch is affine: gray = round(220 (d - lo) / (hi - lo)).
    span = d.max() - d.min() if d.max() > d.min() else 1.0
    np.testing.assert_allclose(out[:k], np.round(220 * (d - d.min()) / span), atol=1)


def test_depth_to_gray8_empty_value_and_all_empty():
    np.testing.assert_array_equal(depth_to_gray8(np.ones((3, 4))), 255)
    lin = np.array([[np.inf, 2.0, 4.0], [3.0, np.inf, 2.0]])
    np.testing.assert_array_equal(depth_to_gray8(lin, empty=np.inf), [[255, 0, 220], [110, 255, 0]])
    # With another empty value, 1.0 is a drawn depth.
    np.testing.assert_array_equal(depth_to_gray8(np.array([0.0, 1.0, 5.0]), empty=5.0), [0, 220, 255])


# ---------------------------------------------------------------------------------------
# The kernels against the NumPy expressions (tests/naive.py), bit for bit


def _bits_equal(a, b):
    return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a.view(np.uint8), b.view(np.uint8))


@pytest.fixture(scope="module")
def demo_buffers():
    from shadowlab.core.buffers import render_gbuffer, render_shadow_map
    from shadowlab.core.techniques import visibility
    from shadowlab.demo import demo_scene

    scene = demo_scene(width=320, height=180, resolution=512)
    gb, sm = render_gbuffer(scene), render_shadow_map(scene)
    return scene, gb, sm, visibility(gb, sm, "pcf")


@pytest.mark.parametrize("kind", ["spot", "directional", "point"])
def test_shade_is_the_numpy_formula_bit_for_bit_on_the_demo(demo_buffers, kind):
    scene, gb, _, vis = demo_buffers
    light = make_light(kind, scene.light.position, scene.light.target, intensity=0.8)
    expected = naive_shade(light, gb, vis, AMBIENT, BACKGROUND_RGB)
    assert _bits_equal(shade(_Scene(light), gb, vis), expected)


@SETTINGS
@given(kinds, st.integers(1, 300), st.integers(0, 2 ** 31), st.sampled_from([np.float32, np.float64, bool]))
def test_shade_is_the_numpy_formula_bit_for_bit_on_random_buffers(kind, n, seed, vis_dtype):
    rng = np.random.default_rng(seed)
    gb = random_gbuffer(rng, n)
    gb.position[0, rng.uniform(size=n) < 0.1] = (2.0, 3.0, 1.0)  # at the light: zero length
    gb.normal[0, rng.uniform(size=n) < 0.1] *= -1.0
    vis = (rng.uniform(size=(1, n)) < 0.5) if vis_dtype is bool else rng.uniform(0, 1, (1, n)).astype(vis_dtype)
    light = make_light(kind, (2.0, 3.0, 1.0), intensity=float(rng.uniform(0.1, 3.0)))
    ambient = float(rng.uniform(0, 1))
    assert _bits_equal(shade(_Scene(light), gb, vis, ambient=ambient),
                       naive_shade(light, gb, vis, ambient, BACKGROUND_RGB))


def test_shade_names_the_first_band_with_bad_visibility_or_a_non_finite_pixel():
    rng = np.random.default_rng(3)
    points = rng.uniform(-1, 1, (200, 3))
    gb = synthetic_gbuffer(points, unit(rng.normal(size=(200, 3))))
    for name in ("position", "normal", "albedo", "mask"):
        setattr(gb, name, getattr(gb, name).reshape((200, 1) + getattr(gb, name).shape[2:]))
    light = make_light("spot", (2.0, 3.0, 1.0))
    vis = np.ones((200, 1), np.float32)
    vis[150, 0] = np.nan
    with pytest.raises(ParameterError, match=r"rows 128\.\.191 are not"):
        shade(_Scene(light), gb, vis)
    vis[150, 0] = 1.0
    gb.albedo[70, 0, 1] = np.inf
    with pytest.raises(ParameterError, match=r"not finite on a covered pixel of rows 64\.\.127"):
        shade(_Scene(light), gb, vis)
    vis[5, 0] = 1.5  # an earlier band: named first
    with pytest.raises(ParameterError, match=r"rows 0\.\.63 are not"):
        shade(_Scene(light), gb, vis)
    gb.mask[70, 0] = False  # not covered: its colour is the background's
    vis[5, 0] = 1.0
    assert shade(_Scene(light), gb, vis)[70, 0].tolist() == np.float32(BACKGROUND_RGB).tolist()


def test_depth_to_gray8_is_the_numpy_stretch_bit_for_bit(demo_buffers):
    _, gb, sm, _ = demo_buffers
    rng = np.random.default_rng(5)
    cases = [(sm.depth[0], 1.0), (gb.depth, 1.0), (gb.linear_depth, np.inf),
             (rng.uniform(0, 1, 200_001), 1.0), (rng.uniform(0, 1, 200_001).astype(np.float32), 0.5),
             (np.array([np.nan, 0.2, np.inf, 0.7, 0.45, -np.inf]), 1.0), (np.full(7, 0.25), 1.0),
             (np.arange(10, dtype=np.int64), 3), (np.zeros(0), 1.0)]
    for depth, empty in cases:
        assert _bits_equal(depth_to_gray8(depth, empty=empty), naive_depth_to_gray8(depth, empty)), (depth.dtype, empty)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_channel_srgb8_is_to_srgb8_of_the_masked_remapped_channel(demo_buffers, dtype):
    scene, gb, _, _ = demo_buffers
    rng = np.random.default_rng(7)
    lo, hi = scene.bounds
    span = np.where(hi - lo > 0, hi - lo, 1.0)
    noisy = rng.uniform(-1.5, 1.5, (40, 60, 3)).astype(dtype)
    noisy[3, 4, 1], noisy[5, 5, 0], noisy[6, 6, 2] = np.nan, np.inf, -np.inf
    for values, mask in ((gb.normal.astype(dtype), gb.mask), (gb.position.astype(dtype), gb.mask),
                         (noisy, rng.uniform(size=(40, 60)) < 0.7)):
        assert np.array_equal(channel_srgb8(values, mask), to_srgb8(np.where(mask[..., None], values * 0.5 + 0.5, 0.0)))
        assert np.array_equal(channel_srgb8(values, mask, lo, span),
                              to_srgb8(np.where(mask[..., None], (values - lo) / span, 0.0)))
    with pytest.raises(ParameterError, match="channel_srgb8 needs"):
        channel_srgb8(gb.normal, gb.mask[1:])
