"""Depth formats (shadowlab.core.depthformat, ``light.depth_format``).

Closed forms: unorm quantisation steps round(d (2^n - 1)) / (2^n - 1) and the linear depth read
back through the projection; reversed-Z stores 1 - d with float32 relative precision near the far
plane (against the exact float64 depth of a plane, ray by ray), where forward float32 does not.
Invariants: every technique gives the forward result under reversed-Z and unorm24 wherever the
depth differences are well above the format's precision; the hard test on a unorm map is the
naive test on the stored values. Peer: llvmpipe's GL_DEPTH_COMPONENT16/24 textures hold the
same steps. Bad input: unknown formats.
"""
from __future__ import annotations

import copy
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from naive import naive_hard_visibility

import shadowlab as sl
from shadowlab import cli
from shadowlab.core.depthformat import linear_from_window, quantize_unorm, window_from_linear
from shadowlab.vocab.errors import ParameterError, SceneError

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SPOT_TILTED = {
    "camera": {"eye": [6.0, 9.0, 8.0], "target": [0, 0.5, 0], "width": 64, "height": 48},
    "light": {"type": "spot", "position": [0.5, 20.0, 0.3], "target": [5.5, 0.0, 0.3], "up": [0, 0, -1],
              "fov_y_deg": 60, "near": 0.5, "far": 50.0, "resolution": 64},
    "meshes": [{"name": "floor", "primitive": "plane", "size": 40},
               {"name": "box", "primitive": "box", "extents": [2, 2, 2], "transform": {"translate": [0, 1, 0]}}],
}


def with_format(doc, fmt, **light):
    out = copy.deepcopy(doc)
    out["light"].update(depth_format=fmt, **light)
    return out


def render(doc):
    scene = sl.scene_from_dict(doc)
    return scene, sl.render_gbuffer(scene), sl.render_shadow_map(scene)


# ---------------------------------------------------------------------------------------
# unorm


@pytest.mark.parametrize("bits", [16, 24])
def test_unorm_quantisation_steps_closed_form(bits):
    steps = 2 ** bits - 1
    k = np.array([0, 1, 2, 1000, steps // 2, steps - 1, steps], dtype=np.float64)
    assert np.array_equal(quantize_unorm(k / steps, bits), (k / steps).astype(np.float32))
    assert np.array_equal(quantize_unorm((k[:-1] + 0.4) / steps, bits), (k[:-1] / steps).astype(np.float32))
    assert np.array_equal(quantize_unorm((k[:-1] + 0.6) / steps, bits), ((k[:-1] + 1) / steps).astype(np.float32))
    d = np.random.default_rng(bits).uniform(0, 1, 10000)
    q = quantize_unorm(d, bits).astype(np.float64)
    assert np.max(np.abs(q - d)) <= 0.5 / steps + 1e-7
    assert np.allclose(q * steps, np.rint(q * steps), atol=1e-3 if bits == 24 else 1e-6)


@pytest.mark.parametrize("kind", ["spot", "directional"])
def test_unorm16_map_is_on_the_lattice_and_its_linear_depth_is_read_back(kind):
    doc = SPOT_TILTED if kind == "spot" else with_format(SPOT_TILTED, "float32", type="directional", half_extent=12.0)
    if kind == "directional":
        del doc["light"]["fov_y_deg"]
    _, _, sm32 = render(doc)
    _, _, sm16 = render(with_format(doc, "unorm16"))
    covered = sm32.triangle_id >= 0
    assert np.array_equal(sm16.triangle_id, sm32.triangle_id)
    d16, d32 = sm16.depth.astype(np.float64), sm32.depth.astype(np.float64)
    np.testing.assert_allclose(d16 * 65535, np.rint(d16 * 65535), atol=1e-3)
    assert np.max(np.abs(d16 - d32)) <= 0.5 / 65535 + 1e-7
    assert np.all(sm16.depth[~covered] == 1.0) and np.all(np.isinf(sm16.linear_depth[~covered]))
    n, f = sm16.near, sm16.far
    # Closed forms of the read-back linear depth: glOrtho is affine in d, gluPerspective in 1/z.
    expect = n + d16 * (f - n) if kind == "directional" else n * f / (f - d16 * (f - n))
    np.testing.assert_allclose(sm16.linear_depth[covered], expect[covered], rtol=2e-7)
    # The quantisation error in linear depth is the step over the slope dd/dz.
    step_z = (f - n) / 65535 if kind == "directional" else sm32.linear_depth[covered].max() ** 2 * (f - n) / (n * f) / 65535
    assert np.max(np.abs(sm16.linear_depth[covered] - sm32.linear_depth[covered])) <= 0.5 * step_z * 1.01
    assert np.max(np.abs(sm16.linear_depth[covered] - sm32.linear_depth[covered])) > 0.1 * step_z


def test_window_and_linear_depth_are_inverse_through_the_projection():
    for kind in ("spot", "directional"):
        light = sl.Light(type=kind, position=np.array([0, 5.0, 0]), target=np.array([0, 0, 0.0]),
                         up=np.array([0, 0, -1.0]), near=0.5, far=50.0)
        z = np.linspace(0.5, 50.0, 101)
        for reversed_z in (False, True):
            d = window_from_linear(z, light.clip_from_view, reversed_z)
            assert d[0] == pytest.approx(1.0 if reversed_z else 0.0, abs=1e-12)
            assert d[-1] == pytest.approx(0.0 if reversed_z else 1.0, abs=1e-12)
            np.testing.assert_allclose(linear_from_window(d, light.clip_from_view, reversed_z), z, rtol=1e-12)


# ---------------------------------------------------------------------------------------
# reversed-Z


def exact_floor_depth(sm):
    """Float64 reversed and forward window depth of the plane y = 0 at every texel centre."""
    r = sm.resolution
    view, proj = sm.light_view[0], sm.light_proj
    world_from_view = np.linalg.inv(view)
    cols, rows = np.meshgrid(np.arange(r) + 0.5, np.arange(r) + 0.5)
    x_ndc, y_ndc = 2 * cols / r - 1, 1 - 2 * rows / r
    d_view = np.stack([x_ndc / proj[0, 0], y_ndc / proj[1, 1], -np.ones_like(x_ndc)], axis=-1)
    d_world = d_view @ world_from_view[:3, :3].T
    origin = world_from_view[:3, 3]
    t = -origin[1] / d_world[..., 1]
    p = origin + t[..., None] * d_world
    z_view = (p @ view[:3, :3].T + view[:3, 3])[..., 2]
    z_ndc = (proj[2, 2] * z_view + proj[2, 3]) / (-z_view)
    return 0.5 - 0.5 * z_ndc, 0.5 * z_ndc + 0.5


def test_reversed_z_has_float32_relative_precision_near_the_far_plane():
    """Against the exact float64 depth of the floor, ray by ray: the reversed map is within a few
    float32 ulps of 1 - d (relative precision), the forward map's 1 - d is not (its float32 step
    near d = 1 is 6e-8 absolute, dozens of ulps of the small reversed value)."""
    doc = copy.deepcopy(SPOT_TILTED)
    doc["meshes"] = doc["meshes"][:1]
    _, _, fwd = render(doc)
    _, _, rev = render(with_format(doc, "float32_reversed"))
    exact_rev, _ = exact_floor_depth(fwd)
    floor = fwd.triangle_id[0] >= 0
    assert floor.all()
    ulp = np.spacing(exact_rev.astype(np.float32)).astype(np.float64)
    err_rev = np.abs(rev.depth[0].astype(np.float64) - exact_rev) / ulp
    err_fwd = np.abs((1.0 - fwd.depth[0].astype(np.float64)) - exact_rev) / ulp
    assert err_rev.max() <= 4.0, err_rev.max()
    assert np.median(err_fwd) > 8.0, np.median(err_fwd)
    assert np.all(rev.depth[0] < 0.05) and rev.depth_format == "float32_reversed"


def test_reversed_z_empty_texels_are_zero_and_near_is_one():
    _, _, rev = render(with_format(SPOT_TILTED, "float32_reversed", fov_y_deg=120))
    empty = rev.triangle_id < 0
    assert empty.any() and np.all(rev.depth[empty] == 0.0) and np.all(rev.second_depth[empty] == 0.0)
    assert np.all(np.isinf(rev.linear_depth[empty]))
    _, _, fwd = render(with_format(SPOT_TILTED, "float32", fov_y_deg=120))
    covered = ~empty
    np.testing.assert_allclose(rev.depth[covered], 1.0 - fwd.depth[covered], atol=1.2e-7)
    np.testing.assert_allclose(rev.linear_depth[covered], fwd.linear_depth[covered], rtol=3e-6)


def receiver_margin(gb, sm):
    """|receiver window depth - stored depth| per pixel (forward, nearest texel), +inf where none."""
    r = sm.resolution
    m = sm.light_proj @ sm.light_view[0]
    p = np.concatenate([gb.position.astype(np.float64), np.ones(gb.mask.shape + (1,))], axis=-1)
    c = p @ m.T
    with np.errstate(divide="ignore", invalid="ignore"):
        ndc = c[..., :3] / c[..., 3:]
    u, v, d = (ndc[..., 0] + 1) * 0.5 * r, (1 - ndc[..., 1]) * 0.5 * r, 0.5 * ndc[..., 2] + 0.5
    ok = gb.mask & (c[..., 3] > 0) & (u >= 0) & (u < r) & (v >= 0) & (v < r)
    iu, iv = np.clip(np.floor(u), 0, r - 1).astype(int), np.clip(np.floor(v), 0, r - 1).astype(int)
    margin = np.abs(d - sm.depth[0][iv, iu])
    return np.where(ok, margin, np.inf)


@pytest.fixture(scope="module")
def demo_buffers():
    doc = json.loads((EXAMPLES / "demo.json").read_text())
    doc["camera"].update(width=96, height=54)
    doc["light"]["resolution"] = 128
    out = {}
    for fmt in ("float32", "float32_reversed", "unorm24", "unorm16"):
        scene = sl.scene_from_dict(with_format(doc, fmt), base_dir=EXAMPLES)
        out[fmt] = (sl.render_gbuffer(scene), sl.render_shadow_map(scene))
    return out


@pytest.mark.parametrize("fmt", ["float32_reversed", "unorm24"])
def test_every_technique_matches_forward_float32_above_precision(fmt, demo_buffers):
    """Reversed-Z (GL_GREATER) and unorm24 change a comparison only where the receiver is within
    the format's precision of the stored depth: elsewhere every technique agrees."""
    gb, fwd = demo_buffers["float32"]
    gb_other, other = demo_buffers[fmt]
    assert np.array_equal(gb.position, gb_other.position)
    margin = receiver_margin(gb, fwd)
    for technique in sl.technique_names():
        a, b = sl.visibility(gb, fwd, technique), sl.visibility(gb_other, other, technique)
        if technique == "hard":
            assert np.array_equal(a[margin > 1e-5], b[margin > 1e-5])
        assert np.mean(np.abs(a - b) > 1e-3) <= 0.002, technique
        assert np.max(np.abs(a - b)) <= (1.0 if technique in ("hard", "bias", "second_depth") else 0.05), technique


def test_hard_test_on_a_unorm16_map_is_the_naive_test_on_the_stored_values(demo_buffers):
    gb, sm16 = demo_buffers["unorm16"]
    ours = sl.visibility(gb, sm16, "hard")
    assert np.array_equal(ours, naive_hard_visibility(gb, sm16))
    biased = sl.visibility(gb, sm16, "bias", constant_bias=1e-4, slope_bias=0.0)
    assert np.array_equal(biased, naive_hard_visibility(gb, sm16, bias=1e-4))
    gb32, sm32 = demo_buffers["float32"]
    assert not np.array_equal(ours, sl.visibility(gb32, sm32, "hard"))


# ---------------------------------------------------------------------------------------
# defaults and bad input


def test_default_format_keeps_the_scene_digest():
    plain = sl.scene_from_dict(SPOT_TILTED)
    explicit = sl.scene_from_dict(with_format(SPOT_TILTED, "float32"))
    assert plain.digest == explicit.digest and plain.light.depth_format == "float32"
    assert sl.scene_from_dict(with_format(SPOT_TILTED, "unorm16")).digest != plain.digest


@pytest.mark.parametrize("value", ["unorm32", "Float32", 24, None])
def test_unknown_depth_format_is_one_line_naming_it(value, tmp_path, capsys):
    with pytest.raises(SceneError) as info:
        sl.scene_from_dict(with_format(SPOT_TILTED, value))
    message = str(info.value)
    assert "light.depth_format" in message and "unknown depth format" in message and "\n" not in message
    assert "float32, unorm24, unorm16, float32_reversed" in message
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps(with_format(SPOT_TILTED, value)))
    assert cli.main(["render", str(scene), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "light.depth_format" in err, err
    assert not (tmp_path / "o").exists()


def test_shadow_map_with_an_unknown_format_is_refused():
    _, gb, sm = render(SPOT_TILTED)
    with pytest.raises(ParameterError, match="unknown depth format 'unorm8'"):
        dataclasses.replace(sm, depth_format="unorm8")
    object.__setattr__(sm, "depth_format", "unorm8")
    with pytest.raises(ParameterError, match="ShadowMap.depth_format: unknown depth format"):
        sl.visibility(gb, sm, "hard")


# ---------------------------------------------------------------------------------------
# the GL peer: llvmpipe's own GL_DEPTH_COMPONENT16 / 24 textures


@pytest.mark.gl
@pytest.mark.parametrize("fmt, bits", [("unorm16", 16), ("unorm24", 24)])
def test_unorm_maps_match_llvmpipe_depth_component_textures(fmt, bits):
    """llvmpipe rasterizes into a real GL_DEPTH_COMPONENT16/24 texture and converts it back to
    float on read; our stored map must be on the same lattice texel by texel. Measured on this
    tilted spot light (256^2): 16 bits, 99.6 % of covered texels on the same step and the rest one
    step off (float32 rounding at a step boundary; quantising with floor instead of round gives
    51 %); 24 bits, whose step (6e-8) is float32's spacing near d = 1, 79 % and at most one step."""
    from shadowlab.peers.llvmpipe import GLPeer
    from shadowlab.peers.llvmpipe_shadows import GLShadowRenderer

    doc = with_format(SPOT_TILTED, fmt, resolution=256)
    scene, _, sm = render(doc)
    light = scene.light
    with GLPeer() as peer:
        gl = GLShadowRenderer(peer)
        geom = gl.upload(scene.triangles())
        try:
            depth = gl.render_shadow_map(geom, light.view_from_world, light.clip_from_view, light.resolution,
                                         depth_format=fmt)
        finally:
            geom.release()
            gl.release()
    steps = 2 ** bits - 1
    covered = sm.triangle_id[0] >= 0
    assert np.array_equal(depth < 1.0, sm.depth[0] < 1.0)
    k_gl = np.rint(depth.astype(np.float64) * steps)
    k_ours = np.rint(sm.depth[0].astype(np.float64) * steps)
    np.testing.assert_allclose(depth.astype(np.float64) * steps, k_gl, atol=1e-3 if bits == 24 else 1e-6)
    assert np.abs(k_gl - k_ours)[covered].max() <= 1
    assert np.mean(k_gl[covered] == k_ours[covered]) >= (0.97 if bits == 16 else 0.6)
