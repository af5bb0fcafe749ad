"""Engine filters with a Vogel disk rotated per pixel (Godot 4's soft shadows): the kernel
against the naive per-pixel lookup (tests/test_engine_filter.py) and the presets against a
per-pixel transcription of Godot's own tap loop (sample_pcf_shadow), docs/engine-filters.md."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import shadowlab as sl
from shadowlab.core.buffers import render_shadow_map
from shadowlab.core.engine_filter import ign_angle
from shadowlab.vocab.constants import ENGINE_COMPARE_MODES
from tests.scenes import grazing_scene
from tests.test_engine_filter import _agree, _filter, spot_scene

GODOT_LEVELS = {"godot-soft-very-low": (1, 1.5), "godot-soft-low": (4, 2.0), "godot-soft-medium": (8, 2.0),
                "godot-soft-high": (16, 3.0), "godot-soft-ultra": (32, 4.0)}


def test_interleaved_gradient_noise_closed_form():
    # Pixel (0, 0): gl_FragCoord (0.5, 0.5); dot = 0.036473855, 52.9829189 x that = 1.9324..., fract 0.9324...
    expected = (52.9829189 * (0.5 * 0.06711056 + 0.5 * 0.00583715)) % 1.0 * 2 * math.pi
    assert abs(float(ign_angle(0.5, 0.5)) - expected) < 1e-5
    angles = ign_angle(np.arange(64) + 0.5, np.full(64, 10.5))
    assert np.all((0 <= angles) & (angles < 2 * math.pi)) and len(np.unique(np.round(angles, 4))) == 64


def test_vogel_taps_are_godots_get_vogel_disk():
    flt = _filter(lookup={"taps": "vogel", "count": 8, "radius": 2.0})
    for i, (du, dv, w) in enumerate(flt.taps):
        r, theta = math.sqrt(i + 0.5) / math.sqrt(8), 2.4 * i
        assert abs(du - 2 * r * math.cos(theta)) < 1e-5 and abs(dv - 2 * r * math.sin(theta)) < 1e-5 and w == 1.0  # float32
    assert flt.rotation == "none" and flt.describe()["lookup"]["rotation"] == "none"


@pytest.mark.parametrize("compare", ENGINE_COMPARE_MODES)
def test_rotated_vogel_disk_matches_the_naive_lookup(compare):
    flt = _filter(bias={"constant": 2e-3}, lookup={"compare": compare, "taps": "vogel", "count": 12, "radius": 3.0,
                                                  "rotation": "interleaved_gradient_noise"})
    _agree(spot_scene(), flt)


def test_rotated_vogel_disk_directional_light_matches_the_naive_lookup():
    flt = _filter(lookup={"compare": "bilinear", "taps": "vogel", "count": 6, "radius": 2.5,
                          "rotation": "interleaved_gradient_noise"})
    _agree(grazing_scene(resolution=64, width=40, height=30), flt)


@pytest.mark.parametrize("preset", ["godot-hard", *GODOT_LEVELS])
def test_godot_presets_match_the_naive_lookup(preset):
    _agree(spot_scene(), sl.load_preset(preset))


def godot_sample_pcf_shadow(depth, uv, z, samples, radius, frag):
    """Godot's sample_pcf_shadow written out: ``uv`` in [0, 1] of a square map ``depth``
    (rows downwards), ``z`` the receiver's window depth, ``frag`` its gl_FragCoord.xy; the
    kernel from get_vogel_disk; shadow_pixel_size = radius (quality radius x shadow_blur) / size."""
    size = depth.shape[0]

    def texture_proj(su, sv):  # sampler2DShadow, linear filtering, clamp to edge
        x, y = su * size - 0.5, sv * size - 0.5
        c0, r0 = math.floor(x), math.floor(y)
        fx, fy = x - c0, y - r0
        at = lambda c, r: float(z <= depth[min(max(r, 0), size - 1), min(max(c, 0), size - 1)])  # noqa: E731
        return ((1 - fx) * (1 - fy) * at(c0, r0) + fx * (1 - fy) * at(c0 + 1, r0) + (1 - fx) * fy * at(c0, r0 + 1)
                + fx * fy * at(c0 + 1, r0 + 1))

    if samples == 0:
        return texture_proj(*uv)
    magic = (0.06711056, 0.00583715, 52.9829189)
    h = np.float32(magic[2]) * ((np.float32(frag[0]) * np.float32(magic[0]) + np.float32(frag[1]) * np.float32(magic[1]))
                                % np.float32(1.0))
    r = float((h % np.float32(1.0)) * np.float32(2.0 * math.pi))
    sr, cr = math.sin(r), math.cos(r)
    pixel = radius / size
    avg = 0.0
    for i in range(samples):
        kr = math.sqrt(i + 0.5) / math.sqrt(samples)
        kx, ky = math.cos(i * 2.4) * kr, math.sin(i * 2.4) * kr
        # disk_rotation = mat2(vec2(cr, -sr), vec2(sr, cr)): columns, so (cr kx + sr ky, -sr kx + cr ky)
        avg += texture_proj(uv[0] + pixel * (cr * kx + sr * ky), uv[1] + pixel * (-sr * kx + cr * ky))
    return avg / samples


@pytest.mark.parametrize("preset", ["godot-hard", "godot-soft-very-low", "godot-soft-low", "godot-soft-ultra"])
def test_godot_presets_are_its_sample_pcf_shadow(preset):
    scene = spot_scene(width=80, height=60)
    gb = sl.render_gbuffer(scene)
    flt = sl.load_preset(preset)
    samples, radius = GODOT_LEVELS.get(preset, (0, 1.0))
    sm = render_shadow_map(scene, faces=flt.caster_faces)
    ours = sl.visibility(gb, sm, flt).astype(np.float64)
    res, depth = sm.resolution, sm.depth[0].astype(np.float64)
    clip_from_world = sm.light_proj @ sm.light_view[0]
    diffs = []
    for row, col in zip(*np.nonzero(gb.mask)):
        x, y, z, w = clip_from_world @ np.append(gb.position[row, col].astype(np.float64), 1.0)
        u, v, d = (x / w + 1) / 2, (1 - y / w) / 2, 0.5 * z / w + 0.5
        if not (0 <= u < 1 and 0 <= v < 1 and 0 <= d <= 1):
            continue
        diffs.append(abs(godot_sample_pcf_shadow(depth, (u, v), d, samples, radius, (col + 0.5, row + 0.5))
                         - ours[row, col]))
    diffs = np.array(diffs)
    # float32 noise angles may round differently at a handful of pixels; nothing else may differ
    assert len(diffs) > 500 and (diffs > 1e-5).sum() <= 2 and diffs.max() < 0.2, (preset, diffs.max())


def test_the_rotation_matters():
    # Without the per-pixel rotation the same disk gives another image: the test above can fail.
    scene = spot_scene()
    gb = sl.render_gbuffer(scene)
    flt = sl.load_preset("godot-soft-medium")
    sm = render_shadow_map(scene, faces=flt.caster_faces)
    rotated = sl.visibility(gb, sm, flt)
    fixed = sl.visibility(gb, sm, dataclasses.replace(flt, rotation="none"))
    assert (np.abs(rotated - fixed) > 0.05).sum() > 50
    assert not flt.hard and not sl.load_preset("godot-hard").hard  # judged against the soft reference
