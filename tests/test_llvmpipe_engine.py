"""Engine filters agree with the same lookup written in GLSL on Mesa llvmpipe, where GL's own
face culling draws the light pass and GL sampler state does the comparisons (hardware PCF),
the filtering and the addressing (shadowlab.peers.llvmpipe_engine).

The differences allowed are float32 rounding (GLSL, llvmpipe's depth plane) against float64:
a receiver within rounding of the stored depth or a tap within rounding of a texel boundary,
and llvmpipe's fixed-point bilinear weights (steps of 1/256: hence the tolerance).
"""
from __future__ import annotations

import numpy as np
import pytest

import moderngl  # noqa: F401  (a peer CI installs: fail, never skip)

import shadowlab as sl
from shadowlab.core.buffers import render_shadow_map
from shadowlab.peers.llvmpipe import GLPeer
from shadowlab.peers.llvmpipe_engine import GLEngineFilter
from shadowlab.vocab.constants import ENGINE_ADDRESS_MODES, ENGINE_COMPARE_MODES
from tests.scenes import grazing_scene
from tests.test_engine_filter import spot_scene

pytestmark = pytest.mark.gl

# Per pixel: differ when |ours - GL| exceeds this (bilinear weights are 8-bit fractions in llvmpipe).
DIFF_TOL = 1.0 / 64
# At most this fraction of covered pixels may differ (float32 rounding at depth ties / texel edges).
MAX_DIFF_FRACTION = 0.01


@pytest.fixture(scope="module")
def gl():
    with GLPeer() as peer:
        yield GLEngineFilter(peer)


def _agree(gl, scene, flt):
    gb = sl.render_gbuffer(scene)
    ours = sl.visibility(gb, render_shadow_map(scene, faces=flt.caster_faces), flt)
    theirs = gl.visibility(scene, gb, flt)
    differ = (np.abs(ours - theirs) > DIFF_TOL) & gb.mask
    assert differ.sum() <= MAX_DIFF_FRACTION * gb.mask.sum(), (flt.name, int(differ.sum()), int(gb.mask.sum()))
    # Shadows to get right (a lookup that cannot fail would be all lit or all dark).
    assert (ours[gb.mask] < 0.5).sum() > 20 and (ours[gb.mask] > 0.5).sum() > 20
    return ours, theirs


@pytest.mark.parametrize("compare", ENGINE_COMPARE_MODES)
@pytest.mark.parametrize("address", ENGINE_ADDRESS_MODES)
def test_compare_and_address_modes_match_gl_samplers(gl, compare, address):
    flt = sl.engine_filter({"name": "gl-check", "bias": {"constant": 2e-3},
                            "lookup": {"compare": compare, "address": address, "taps": "grid", "grid": 3,
                                       "scale": 12.0}})
    _agree(gl, spot_scene(resolution=48, width=96, height=72), flt)


@pytest.mark.parametrize("preset", ["three-basic", "three-pcf", "three-pcfsoft", "babylon-pcf", "filament-pcf-hard",
                                    "filament-pcf-low", "godot-hard", "godot-soft-low", "godot-soft-ultra"])
def test_presets_match_gl_with_its_culling(gl, preset):
    _agree(gl, spot_scene(resolution=128, width=96, height=72), sl.load_preset(preset))


def test_bias_forms_and_a_directional_light_match_gl(gl):
    for bias in ({"constant": 1e-3, "slope": 5e-3, "combine": "max"},
                 {"constant": 1e-4, "slope": 2e-3, "slope_form": "tan", "max": 0.01},
                 {"constant": 0.05, "slope": 0.1, "combine": "max", "divide_by_w": True},
                 {"normal_offset": 1.5, "normal_offset_units": "texels", "normal_offset_scale": "sin_theta"}):
        flt = sl.engine_filter({"name": "gl-bias", "bias": bias, "lookup": {"compare": "bilinear"}})
        _agree(gl, spot_scene(resolution=128, width=96, height=72), flt)
    flt = sl.engine_filter({"name": "gl-dir", "bias": {"constant": 1e-3}, "lookup": {"compare": "nearest"},
                            "light_pass": {"faces": "back"}})
    _agree(gl, grazing_scene(resolution=128, width=96, height=72), flt)
