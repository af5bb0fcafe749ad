"""shadowlab.core.techniques.comparison and .second_depth: the one-face kernels (a row's receivers
vectorised, then compared) against the per-pixel kernels and the naive reference, on receivers chosen to
reach every branch the vectorised row turns into a select."""
from __future__ import annotations

from importlib import import_module

import numpy as np
import pytest

import shadowlab as sl
from shadowlab.core.parallel import run_items
from shadowlab.core.techniques import comparison
from shadowlab.core.techniques.receiver import BiasSettings, surfaces
from shadowlab.core.depthformat import is_reversed
from shadowlab.core.lightspace import light_space
from naive import naive_hard_visibility
from one_face import DIRECTIONAL, SPOT, one_face_case, receivers

# The module, not the function of the same name that the package exports.
second_depth_module = import_module("shadowlab.core.techniques.second_depth")


def per_pixel(gb, sm, kernel=comparison._single_kernel, size=1, receiver_plane=False, **bias):
    """The visibility of a per-pixel kernel (the point lights' path): ``_single_kernel``, or
    ``_box_kernel`` of side ``size``."""
    out = np.empty(gb.mask.shape, np.float32)
    b = BiasSettings(float(bias.get("constant_bias", 0.0)), float(bias.get("slope_bias", 0.0)),
                     bias.get("slope_mode") == "tan", float(bias.get("max_bias", 0.01)),
                     float(bias.get("normal_offset", 0.0)))
    code = 0 if kernel is comparison._single_kernel else 1
    settings = comparison.ComparisonSettings(code, size, False, 0, receiver_plane, is_reversed(sm.depth_format))
    run_items(kernel, out.shape[0], surfaces(gb), light_space(sm), sm.depth, np.zeros((1, 2)), settings, b, out)
    return out


BIASES = [dict(constant_bias=0.0, slope_bias=0.0, max_bias=0.0), dict(constant_bias=0.002, slope_bias=0.0),
          dict(constant_bias=0.0005, slope_bias=0.004), dict(constant_bias=0.0002, slope_bias=0.001, slope_mode="tan"),
          dict(constant_bias=0.0005, slope_bias=0.002, normal_offset=1.5),
          dict(constant_bias=0.0, slope_bias=0.003, slope_mode="tan", normal_offset=0.7)]


@pytest.mark.parametrize("doc", [SPOT, DIRECTIONAL], ids=["spot", "directional"])
@pytest.mark.parametrize("depth_format", ["float32", "float32_reversed"])
def test_one_face_kernel_equals_the_per_pixel_kernel(doc, depth_format):
    sm, gb = one_face_case(doc, depth_format, 7)
    for bias in BIASES:
        ours = sl.visibility(gb, sm, "bias", **bias)
        theirs = per_pixel(gb, sm, **bias)
        np.testing.assert_array_equal(ours, theirs, err_msg=str(bias))
        assert comparison._one_face_kernel.signatures  # the public path took the one-face kernel
        # Both lit and shadowed receivers, and ones outside the frustum, were tested.
        assert 0 < np.count_nonzero(ours == 0.0) < ours.size - np.count_nonzero(~gb.mask)


@pytest.mark.parametrize("doc", [SPOT, DIRECTIONAL], ids=["spot", "directional"])
def test_one_face_kernel_matches_the_naive_reference(doc):
    """On the scene's own G-buffer (acne, the box's shadow) and on the edge cases above."""
    scene = sl.scene_from_dict({**doc, "camera": {**doc["camera"], "width": 64, "height": 48}})
    sm = sl.render_shadow_map(scene)
    for gb in (sl.render_gbuffer(scene), receivers(doc["light"]["position"], np.random.default_rng(11))):
        hard = sl.visibility(gb, sm, "hard")
        np.testing.assert_array_equal(hard, naive_hard_visibility(gb, sm))
        np.testing.assert_array_equal(sl.visibility(gb, sm, "bias", constant_bias=0.003, slope_bias=0.0),
                                      naive_hard_visibility(gb, sm, bias=0.003))
    assert 0.05 < np.mean(hard == 0.0) and 0.05 < np.mean(hard == 1.0)


@pytest.mark.parametrize("doc", [SPOT, DIRECTIONAL], ids=["spot", "directional"])
@pytest.mark.parametrize("depth_format", ["float32", "float32_reversed"])
def test_one_face_box_kernel_equals_the_per_pixel_kernel(doc, depth_format):
    """PCF boxes of 3, 5 and 7 texels, with and without the receiver plane, including boxes
    partly off the map's border."""
    sm, gb = one_face_case(doc, depth_format, 5, edges=True)
    partial = 0
    for size, plane in ((3, True), (5, False), (5, True), (7, True)):
        for bias in BIASES[1:]:
            ours = sl.visibility(gb, sm, "pcf", size=size, receiver_plane=plane, **bias)
            theirs = per_pixel(gb, sm, comparison._box_kernel, size, plane, **bias)
            np.testing.assert_array_equal(ours, theirs, err_msg=f"size {size} plane {plane} {bias}")
            partial += np.count_nonzero((ours > 0.0) & (ours < 1.0))
    assert comparison._one_face_box_kernel.signatures  # the public path took the one-face kernel
    assert partial > 0  # penumbrae: fractional filters were compared


@pytest.mark.parametrize("doc", [SPOT, DIRECTIONAL], ids=["spot", "directional"])
@pytest.mark.parametrize("depth_format", ["float32", "float32_reversed"])
def test_one_face_second_depth_equals_the_per_pixel_kernel(doc, depth_format):
    """Woo's midpoint and Wang & Molnar's second depth, with and without a constant bias."""
    sm, gb = one_face_case(doc, depth_format, 3)
    for variant in ("midpoint", "second"):
        for constant in (0.0, 0.002):
            ours = sl.visibility(gb, sm, "second_depth", variant=variant, constant_bias=constant)
            theirs = np.empty(gb.mask.shape, np.float32)
            run_items(second_depth_module._second_depth_kernel, theirs.shape[0], surfaces(gb), light_space(sm), sm.depth,
                      sm.second_depth, variant == "midpoint", constant, is_reversed(sm.depth_format), theirs)
            np.testing.assert_array_equal(ours, theirs, err_msg=f"{variant} {constant}")
            assert 0 < np.count_nonzero(ours == 0.0) < np.count_nonzero(gb.mask)
    assert second_depth_module._one_face_second_depth_kernel.signatures  # the public path took the one-face kernel
