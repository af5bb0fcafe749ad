"""Engine filters with a [pcss] table (shadowlab.core.techniques.engine_pcss): the kernel against
the naive per-pixel lookup (tests/test_engine_filter.py) and babylon-pcss against a per-pixel
transcription of Babylon's computeShadowWithPCSS in its own frame (uv y up), docs/engine-filters.md."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import shadowlab as sl
from shadowlab.core.buffers import render_shadow_map
from tests.scenes import grazing_scene
from tests.test_engine_filter import _agree, spot_scene

SEARCH = [[0.06, -0.05], [0.74, 0.58], [-0.63, 0.53], [-0.41, -0.84], [0.68, 0.5], [-0.87, 0.05], [1.0, 0.0],
          [0.0, 0.92]]
DISK = [[0.17, 0.04, 1], [-0.61, -0.62, 1], [0.65, -0.49, 1], [-0.3, 0.79, 2], [0.98, 0.11, 1], [0.06, -0.9, 1]]


def _pcss_filter(rotation="none", search_filter="nearest", falloff=False, units="texels", size=4.0):
    return sl.engine_filter({"name": "test-pcss", "bias": {"constant": 1e-3},
                             "lookup": {"compare": "bilinear", "taps": "list", "offsets": DISK, "rotation": rotation},
                             "pcss": {"light_size": size, "light_size_units": units, "search": SEARCH,
                                      "search_filter": search_filter, "penumbra_offset": 10.0,
                                      "blocker_falloff": falloff}})


@pytest.mark.parametrize("rotation, search_filter, falloff", [
    ("none", "nearest", False), ("babylon_get_rand", "linear", True), ("interleaved_gradient_noise", "linear", False)])
def test_pcss_matches_the_naive_lookup(rotation, search_filter, falloff):
    _agree(spot_scene(), _pcss_filter(rotation, search_filter, falloff))


def test_pcss_directional_light_and_map_relative_light_size_match_the_naive_lookup():
    _agree(grazing_scene(resolution=64, width=40, height=30), _pcss_filter("babylon_get_rand", "linear", True, "map", 0.08))


def test_babylon_pcss_preset_matches_the_naive_lookup():
    _agree(spot_scene(), sl.load_preset("babylon-pcss"))


def babylon_compute_shadow_with_pcss(depth, clip, depth_metric, search, poisson, light_size_uv_ratio):
    """Babylon's computeShadowWithPCSS written out in its own frame: ``clip`` the receiver's
    light clip-space (x, y, w), uv = 0.5 clip / w + 0.5 with y up (texture row 0 at the
    bottom: shadowlab's map row res - 1), ``search`` / ``poisson`` its tables (y up)."""
    size = depth.shape[0]
    inv = 1.0 / size
    light_size_uv = light_size_uv_ratio * size  # shadowsInfo.z

    def texel(c, r_up):
        return depth[size - 1 - min(max(r_up, 0), size - 1), min(max(c, 0), size - 1)]

    def bilinear(s, t, value):
        x, y = s * size - 0.5, t * size - 0.5
        c0, r0 = math.floor(x), math.floor(y)
        fx, fy = x - c0, y - r0
        return ((1 - fx) * (1 - fy) * value(c0, r0) + fx * (1 - fy) * value(c0 + 1, r0)
                + (1 - fx) * fy * value(c0, r0 + 1) + fx * fy * value(c0 + 1, r0 + 1))

    cx, cy, w = clip
    s0, t0 = 0.5 * cx / w + 0.5, 0.5 * cy / w + 0.5
    found = []
    for sx, sy in search:
        z = bilinear(s0 + light_size_uv * inv * sx, t0 + light_size_uv * inv * sy, texel)
        if z < depth_metric:
            found.append(z)
    if not found:
        return 1.0
    avg = sum(found) / len(found)
    filter_radius = ((depth_metric - avg) + inv * 10.0) * light_size_uv * inv
    angle = (math.sin(cx * 12.9898 + cy * 78.233) * 43758.5453) % 1.0 * 3.1415926
    rx, ry = math.cos(angle), math.sin(angle)
    shadow = 0.0
    for ox, oy in poisson:
        px, py = ox * rx - oy * ry, oy * rx + ox * ry
        shadow += bilinear(s0 + px * filter_radius, t0 + py * filter_radius,
                           lambda c, r: float(depth_metric <= texel(c, r)))
    shadow /= len(poisson)
    return shadow + (1.0 - shadow) * (depth_metric - avg)


def test_babylon_pcss_is_its_compute_shadow_with_pcss():
    scene = spot_scene(width=64, height=48)
    gb = sl.render_gbuffer(scene)
    flt = sl.load_preset("babylon-pcss")
    sm = render_shadow_map(scene, faces=flt.caster_faces)
    ours = sl.visibility(gb, sm, flt).astype(np.float64)
    depth = sm.depth[0].astype(np.float64)
    clip_from_world = sm.light_proj @ sm.light_view[0]
    search = [(a, -b) for a, b in flt.pcss.search]  # the preset's rows run downwards: back to y up
    poisson = [(a, -b) for a, b, _ in flt.taps]
    diffs = []
    for row, col in zip(*np.nonzero(gb.mask)):
        x, y, z, w = clip_from_world @ np.append(gb.position[row, col].astype(np.float64), 1.0)
        d = 0.5 * z / w + 0.5 - 0.000025  # window depth minus the caster's bias (babylon-pcf)
        if not (abs(x) < w and abs(y) < w and 0 <= d <= 1):
            continue
        theirs = babylon_compute_shadow_with_pcss(depth, (x, y, w), d, search, poisson, 0.1)
        diffs.append(abs(theirs - ours[row, col]))
    diffs = np.array(diffs)
    assert len(diffs) > 300 and (diffs > 1e-5).sum() <= 2, (len(diffs), diffs.max())
    assert 0.0 < ours[gb.mask].mean() < 1.0


def test_the_blocker_search_and_rotation_matter():
    scene = spot_scene()
    gb = sl.render_gbuffer(scene)
    flt = sl.load_preset("babylon-pcss")
    sm = render_shadow_map(scene, faces=flt.caster_faces)
    vis = sl.visibility(gb, sm, flt)
    unrotated = sl.visibility(gb, sm, dataclasses.replace(flt, rotation="none"))
    no_pcss = sl.visibility(gb, sm, dataclasses.replace(flt, pcss=None))
    assert (np.abs(vis - unrotated) > 0.02).sum() > 10 and (np.abs(vis - no_pcss) > 0.05).sum() > 50
    assert not flt.hard and flt.describe()["pcss"]["light_size_units"] == "map"


@pytest.mark.parametrize("pcss, where", [
    ({"light_size": 2.0}, "pcss.search: must be a list"),
    ({"search": [[0, 0]]}, "pcss.light_size: must be a finite number"),
    ({"light_size": 2.0, "search": [[0, 0, 1]]}, r"pcss.search\[0\]"),
    ({"light_size": 2.0, "light_size_units": "map", "search": [[0, 0]]}, "pcss.light_size: must be a finite number in .0, 1."),
    ({"light_size": 2.0, "search": [[0, 0]], "search_filter": "cubic"}, "pcss.search_filter: must be one of nearest, linear"),
    ({"light_size": 2.0, "search": [[0, 0]], "falloff": True}, "pcss.falloff: unknown key"),
    ({"light_size": 2.0, "search": [[0, 0]], "blocker_falloff": "yes"}, "pcss.blocker_falloff"),
])
def test_bad_pcss_tables_name_the_key(pcss, where):
    with pytest.raises(sl.ParameterError, match=where) as exc:
        sl.engine_filter({"name": "x", "pcss": pcss}, "f.toml")
    assert str(exc.value).startswith("f.toml: ") and "\n" not in str(exc.value)
