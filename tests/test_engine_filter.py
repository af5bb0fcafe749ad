"""Engine filters (technique files, presets, the engine lookup kernel), each mode checked
against a naive per-pixel implementation in plain Python / NumPy (docs/engine-filters.md)."""
from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import shadowlab as sl
from shadowlab.core.buffers import render_shadow_map
from shadowlab.measure.report import plan_runs, run_compare
from shadowlab.vocab.constants import ENGINE_ADDRESS_MODES, ENGINE_COMPARE_MODES
from tests.scenes import grazing_scene

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def spot_scene(resolution=48, width=40, height=30):
    return sl.scene_from_dict({
        "camera": {"eye": [5, 6, 7], "target": [0, 0.5, 0], "width": width, "height": height, "fov_y_deg": 60},
        "light": {"type": "spot", "position": [-2, 6, 1], "target": [0, 0, 0], "fov_y_deg": 50, "near": 1,
                  "far": 20, "resolution": resolution},
        "meshes": [{"name": "floor", "primitive": "plane", "size": 12},
                   {"name": "box", "primitive": "box", "extents": [1, 1.4, 1], "transform": {"translate": [0, 0.7, 0]}},
                   {"name": "ball", "primitive": "icosphere", "radius": 0.5, "subdivisions": 2,
                    "transform": {"translate": [1.2, 1.5, 0.6]}}]})


def naive_engine(gb, sm, flt) -> np.ndarray:
    """The engine lookup written out per pixel from docs/engine-filters.md (spot/directional)."""
    res = sm.resolution
    clip_from_world = sm.light_proj @ sm.light_view[0]
    depth = sm.depth[0].astype(np.float64)
    directional = sm.light_type == "directional"
    to_light_dir = np.linalg.inv(sm.light_view[0])[:3, 2]
    out = np.ones(gb.mask.shape)

    def stored(col, row):
        if 0 <= col < res and 0 <= row < res:
            return depth[row, col]
        if flt.address == "clamp":
            return depth[min(max(row, 0), res - 1), min(max(col, 0), res - 1)]
        if flt.address == "repeat":
            return depth[row % res, col % res]
        return 1.0 if flt.address == "border_lit" else 0.0

    def depth_at(u, v, linear):
        if not linear:
            return stored(math.floor(u), math.floor(v))
        c0, r0 = math.floor(u - 0.5), math.floor(v - 0.5)
        fu, fv = u - 0.5 - c0, v - 0.5 - r0
        return ((1 - fu) * (1 - fv) * stored(c0, r0) + fu * (1 - fv) * stored(c0 + 1, r0)
                + (1 - fu) * fv * stored(c0, r0 + 1) + fu * fv * stored(c0 + 1, r0 + 1))

    def tap(u, v, d, bias):
        if flt.compare == "nearest":
            return float(d - bias <= stored(math.floor(u), math.floor(v)))
        c0, r0 = math.floor(u - 0.5), math.floor(v - 0.5)
        fu, fv = u - 0.5 - c0, v - 0.5 - r0
        corners = [(c0, r0, (1 - fu) * (1 - fv)), (c0 + 1, r0, fu * (1 - fv)), (c0, r0 + 1, (1 - fu) * fv),
                   (c0 + 1, r0 + 1, fu * fv)]
        if flt.compare == "linear":
            return float(d - bias <= sum(w * stored(c, r) for c, r, w in corners))
        return sum(w * float(d - bias <= stored(c, r)) for c, r, w in corners)

    for row, col in zip(*np.nonzero(gb.mask)):
        p = gb.position[row, col].astype(np.float64)
        n = gb.geometric_normal[row, col].astype(np.float64)
        to_light = to_light_dir if directional else (sm.position - p) / np.linalg.norm(sm.position - p)
        offset = flt.normal_offset
        if flt.normal_offset_units == "texels":  # a texel's world width at p's linear depth
            lin = 1.0 if directional else -(sm.light_view[0] @ np.append(p, 1.0))[2]
            offset *= 2.0 / (sm.light_proj[0, 0] * res) * lin
        if flt.normal_offset_scale == "sin_theta":
            offset *= math.sqrt(max(1.0 - min(max(float(n @ to_light), 0.0), 1.0) ** 2, 0.0))
        q = p + offset * n
        x, y, z, w = clip_from_world @ np.append(q, 1.0)
        if w <= 0:
            continue
        u, v, d = (x / w + 1) / 2 * res, (1 - y / w) / 2 * res, 0.5 * z / w + 0.5
        if not (0 <= u < res and 0 <= v < res and 0 <= d <= 1):
            continue
        c = min(max(float(n @ to_light), 0.0), 1.0)
        term = flt.slope * (math.sqrt(1 - c * c) / max(c, 1e-6) if flt.slope_form == "tan" else 1 - c)
        bias = min(max(term, flt.constant) if flt.combine == "max" else flt.constant + term, flt.max_bias)
        if flt.divide_by_w and not directional:
            bias /= w
        taps = flt.taps.copy()
        if flt.rotation == "interleaved_gradient_noise":  # Jimenez's noise of gl_FragCoord (top-left origin)
            fx, fy = np.float32(col + 0.5), np.float32(row + 0.5)
            ign = np.float32(52.9829189) * ((fx * np.float32(0.06711056) + fy * np.float32(0.00583715)) % np.float32(1))
            a = float((ign % np.float32(1)) * np.float32(2 * math.pi))
            # GLSL mat2(vec2(c, -s), vec2(s, c)) is column-major: x' = c x + s y, y' = -s x + c y
            taps[:, 0], taps[:, 1] = (math.cos(a) * flt.taps[:, 0] + math.sin(a) * flt.taps[:, 1],
                                      -math.sin(a) * flt.taps[:, 0] + math.cos(a) * flt.taps[:, 1])
        if flt.pcss is None:
            out[row, col] = sum(t[2] * tap(u + t[0], v + t[1], d, bias) for t in taps) / taps[:, 2].sum()
            continue
        pc = flt.pcss  # docs/engine-filters.md, [pcss]
        size = pc.light_size * res if pc.light_size_units == "map" else pc.light_size
        reads = [depth_at(u + size * a, v + size * b, pc.search_filter == "linear") for a, b in pc.search]
        blockers = [z for z in reads if z < d - bias]
        if not blockers:
            continue
        gap = d - bias - sum(blockers) / len(blockers)
        radius = (gap + pc.penumbra_offset / res) * size
        if flt.rotation == "babylon_get_rand":  # getRand of the light clip x, y; Babylon's y up = -v
            cx, cy = x, y
            a = (math.sin(cx * 12.9898 + cy * 78.233) * 43758.5453) % 1.0 * 3.1415926
            # (x c - y s, y c + x s) with y = -v:  du' = c du + s dv, dv' = c dv - s du
            taps[:, 0], taps[:, 1] = (math.cos(a) * flt.taps[:, 0] + math.sin(a) * flt.taps[:, 1],
                                      math.cos(a) * flt.taps[:, 1] - math.sin(a) * flt.taps[:, 0])
        vis = sum(t[2] * tap(u + radius * t[0], v + radius * t[1], d, bias) for t in taps) / taps[:, 2].sum()
        out[row, col] = vis + (1 - vis) * gap if pc.blocker_falloff else vis
    return out


def _filter(**kw):
    doc = {"name": "test-engine", "bias": kw.pop("bias", {}), "lookup": kw.pop("lookup", {})}
    doc.update(kw)
    return sl.engine_filter(doc)


def _agree(scene, flt, max_mismatch=2):
    gb = sl.render_gbuffer(scene)
    sm = render_shadow_map(scene, faces=flt.caster_faces)
    ours = sl.visibility(gb, sm, flt).astype(np.float64)
    naive = naive_engine(gb, sm, flt)
    mismatch = np.abs(ours - naive) > 1e-5
    assert mismatch.sum() <= max_mismatch, (flt, int(mismatch.sum()))
    assert 0.0 < ours[gb.mask].mean() < 1.0  # the scene has shadows to get right
    return ours


@pytest.mark.parametrize("compare", ENGINE_COMPARE_MODES)
@pytest.mark.parametrize("address", ENGINE_ADDRESS_MODES)
def test_each_compare_and_address_mode_matches_the_naive_lookup(compare, address):
    # Wide taps (12 texels apart on a 48-texel map) leave the map often: every address mode matters.
    flt = _filter(bias={"constant": 2e-3}, lookup={"compare": compare, "address": address, "taps": "grid",
                                                  "grid": 3, "scale": 12.0})
    _agree(spot_scene(), flt)


@pytest.mark.parametrize("bias", [
    {"constant": 1e-3, "slope": 5e-3, "slope_form": "one_minus_ndotl", "combine": "max"},
    {"constant": 1e-4, "slope": 2e-3, "slope_form": "tan", "combine": "sum", "max": 0.01},
    {"constant": 0.05, "slope": 0.1, "combine": "max", "divide_by_w": True},
    {"constant": 0.0, "normal_offset": 0.05},
    {"constant": 0.0, "normal_offset": 1.5, "normal_offset_units": "texels", "normal_offset_scale": "sin_theta"},
])
def test_bias_forms_match_the_naive_lookup(bias):
    flt = _filter(bias=bias, lookup={"compare": "bilinear", "taps": "list",
                                     "offsets": [[0, 0, 2], [1.5, -0.5, 1], [-0.25, 2, 0.5]]})
    _agree(spot_scene(), flt)


def test_directional_light_and_back_faces_match_the_naive_lookup():
    flt = _filter(lookup={"compare": "nearest", "taps": "grid", "grid": 2}, light_pass={"faces": "back"})
    _agree(grazing_scene(resolution=64, width=40, height=30), flt)


def test_back_face_map_holds_the_far_side_of_a_closed_caster():
    # Independent of the culling code: where only the box covers a texel, its back faces'
    # depth is the second depth of the uncull map (the ray enters and leaves a convex box).
    scene = spot_scene(resolution=64)
    both, back = render_shadow_map(scene), render_shadow_map(scene, faces="back")
    front = render_shadow_map(scene, faces="front")
    box = int(np.flatnonzero([m.name == "box" for m in scene.meshes])[0])
    mesh_of = scene.triangle_mesh_id()
    tid = both.triangle_id[0]
    only_box = (tid >= 0) & (mesh_of[np.maximum(tid, 0)] == box) & (both.second_depth[0] < 1.0)
    assert only_box.sum() > 20
    b_tid = back.triangle_id[0]
    # the floor is front-facing (seen from above): back faces there are the box's far side
    sel = only_box & (b_tid >= 0) & (mesh_of[np.maximum(b_tid, 0)] == box)
    np.testing.assert_array_equal(back.depth[0][sel], both.second_depth[0][sel])
    np.testing.assert_array_equal(front.depth[0][only_box], both.depth[0][only_box])
    assert back.caster_faces == "back"


def test_three_presets_are_the_shader_filters():
    basic, pcf, soft = (sl.load_preset(n) for n in ("three-basic", "three-pcf", "three-pcfsoft"))
    assert basic.hard and basic.caster_faces == "back"
    assert len(pcf.taps) == 17 and set(map(tuple, pcf.taps[:, :2])) >= {(-1, -1), (0.5, 0.5), (0, 0)}
    assert soft.compare == "bilinear" and len(soft.taps) == 9
    for name in sl.preset_names():
        flt = sl.load_preset(name)
        assert flt.source["repository"].startswith("https://github.com/") and flt.source["version"]


@pytest.mark.parametrize("preset", ["filament-pcf-hard", "filament-pcf-low", "three-pcf", "babylon-pcf"])
def test_presets_match_the_naive_lookup(preset):
    _agree(spot_scene(), sl.load_preset(preset))


def test_filament_pcf_low_is_castanos_four_tap_lookup():
    # Filament's ShadowSample_PCF_Low, written from the shader's four hardware-PCF taps (their
    # positions and weights from st = fract(uv + 0.5)), against the preset's 3 x 3 tent.
    scene = spot_scene()
    gb = sl.render_gbuffer(scene)
    flt = sl.load_preset("filament-pcf-low")
    sm = render_shadow_map(scene, faces=flt.caster_faces)
    no_offset = dataclasses.replace(flt, normal_offset=0.0)
    ours = sl.visibility(gb, sm, no_offset).astype(np.float64)
    res, depth = sm.resolution, sm.depth[0].astype(np.float64)
    clip_from_world = sm.light_proj @ sm.light_view[0]

    def hw_pcf(u, v, d):  # bilinear comparisons around (u, v), texels, clamped addressing
        c0, r0 = math.floor(u - 0.5), math.floor(v - 0.5)
        fu, fv = u - 0.5 - c0, v - 0.5 - r0
        at = lambda c, r: float(d <= depth[min(max(r, 0), res - 1), min(max(c, 0), res - 1)])  # noqa: E731
        return ((1 - fu) * (1 - fv) * at(c0, r0) + fu * (1 - fv) * at(c0 + 1, r0) + (1 - fu) * fv * at(c0, r0 + 1)
                + fu * fv * at(c0 + 1, r0 + 1))

    worst = 0.0
    for row, col in zip(*np.nonzero(gb.mask)):
        x, y, z, w = clip_from_world @ np.append(gb.position[row, col].astype(np.float64), 1.0)
        u, v, d = (x / w + 1) / 2 * res, (1 - y / w) / 2 * res, 0.5 * z / w + 0.5
        if not (0 <= u < res and 0 <= v < res and 0 <= d <= 1):
            continue
        su, sv = (u + 0.5) % 1.0, (v + 0.5) % 1.0
        bu, bv = math.floor(u + 0.5) - 0.5, math.floor(v + 0.5) - 0.5
        uw, vw = (3 - 2 * su, 1 + 2 * su), (3 - 2 * sv, 1 + 2 * sv)
        us = (bu + (2 - su) / uw[0] - 1, bu + su / uw[1] + 1)
        vs = (bv + (2 - sv) / vw[0] - 1, bv + sv / vw[1] + 1)
        acc = sum(uw[i] * vw[j] * hw_pcf(us[i], vs[j], d) for i in range(2) for j in range(2)) / 16.0
        worst = max(worst, abs(acc - ours[row, col]))
    assert worst < 1e-5


def test_babylon_pcf_is_its_nine_tap_pcf5_lookup():
    # Babylon's computeShadowWithPCF5, written from the shader's nine hardware-PCF taps, against
    # the preset's 5 x 5 grid (with the preset's bias, which is a plain constant).
    scene = spot_scene()
    gb = sl.render_gbuffer(scene)
    flt = sl.load_preset("babylon-pcf")
    sm = render_shadow_map(scene, faces=flt.caster_faces)
    ours = sl.visibility(gb, sm, flt).astype(np.float64)
    res, depth = sm.resolution, sm.depth[0].astype(np.float64)
    clip_from_world = sm.light_proj @ sm.light_view[0]

    def hw_pcf(u, v, d):
        c0, r0 = math.floor(u - 0.5), math.floor(v - 0.5)
        fu, fv = u - 0.5 - c0, v - 0.5 - r0
        at = lambda c, r: float(d <= depth[min(max(r, 0), res - 1), min(max(c, 0), res - 1)])  # noqa: E731
        return ((1 - fu) * (1 - fv) * at(c0, r0) + fu * (1 - fv) * at(c0 + 1, r0) + (1 - fu) * fv * at(c0, r0 + 1)
                + fu * fv * at(c0 + 1, r0 + 1))

    worst = 0.0
    for row, col in zip(*np.nonzero(gb.mask)):
        x, y, z, w = clip_from_world @ np.append(gb.position[row, col].astype(np.float64), 1.0)
        u, v, d = (x / w + 1) / 2 * res, (1 - y / w) / 2 * res, 0.5 * z / w + 0.5
        if not (0 <= u < res and 0 <= v < res and 0 <= d <= 1):
            continue
        d -= 0.5 * 0.00005  # the caster's +bias on clip z (times w) is +bias / 2 in window depth
        su, sv = (u + 0.5) % 1.0, (v + 0.5) % 1.0
        bu, bv = math.floor(u + 0.5) - 0.5, math.floor(v + 0.5) - 0.5
        ws = lambda s: (4 - 3 * s, 7.0, 1 + 3 * s)  # noqa: E731
        ps = lambda b, s: (b + (3 - 2 * s) / (4 - 3 * s) - 2, b + (3 + s) / 7, b + s / (1 + 3 * s) + 2)  # noqa: E731
        uw, vw, us, vs = ws(su), ws(sv), ps(bu, su), ps(bv, sv)
        acc = sum(uw[i] * vw[j] * hw_pcf(us[i], vs[j], d) for i in range(3) for j in range(3)) / 144.0
        worst = max(worst, abs(acc - ours[row, col]))
    assert worst < 1e-5


def test_three_pcfsoft_is_its_4x4_weighted_lookup():
    # three's PCFSoft, per axis weights (1 - f, 1, 1, f) / 3 on the 4 texels around the receiver
    # (f = fract(u + 0.5)), written from the shader's 16 nearest lookups, against the preset.
    scene = spot_scene()
    gb = sl.render_gbuffer(scene)
    sm = render_shadow_map(scene, faces="back")
    ours = sl.visibility(gb, sm, "three-pcfsoft").astype(np.float64)
    res, depth = sm.resolution, sm.depth[0]
    clip_from_world = sm.light_proj @ sm.light_view[0]
    worst = 0.0
    for row, col in zip(*np.nonzero(gb.mask)):
        x, y, z, w = clip_from_world @ np.append(gb.position[row, col].astype(np.float64), 1.0)
        u, v, d = (x / w + 1) / 2 * res, (1 - y / w) / 2 * res, 0.5 * z / w + 0.5
        if not (0 <= u < res and 0 <= v < res and 0 <= d <= 1):
            continue
        fu, fv = (u + 0.5) % 1.0, (v + 0.5) % 1.0
        ku, kv = math.floor(u + 0.5), math.floor(v + 0.5)
        wu, wv = [1 - fu, 1, 1, fu], [1 - fv, 1, 1, fv]
        acc = sum(wu[i] * wv[j] * float(d <= depth[min(max(kv - 2 + j, 0), res - 1), min(max(ku - 2 + i, 0), res - 1)])
                  for i in range(4) for j in range(4))
        worst = max(worst, abs(acc / 9.0 - ours[row, col]))
    assert worst < 1e-5


def test_visibility_refuses_a_map_of_the_wrong_faces_and_parameters():
    scene = spot_scene()
    gb, sm = sl.render_gbuffer(scene), render_shadow_map(scene)
    with pytest.raises(sl.ParameterError, match="back faces"):
        sl.visibility(gb, sm, "three-pcf")
    with pytest.raises(sl.ParameterError, match="takes no parameters"):
        sl.visibility(gb, render_shadow_map(scene, faces="back"), "three-pcf", size=3)
    with pytest.raises(sl.ParameterError, match="unknown technique 'three-pfc'.*three-pcf"):
        sl.visibility(gb, sm, "three-pfc")


@pytest.mark.parametrize("doc, where", [
    ({"name": "x", "lookup": {"compre": "nearest"}}, "lookup.compre: unknown key"),
    ({"name": "x", "lookup": {"address": "wrap"}}, "lookup.address: must be one of"),
    ({"name": "x", "bias": {"slope_form": "cot"}}, "bias.slope_form"),
    ({"name": "x", "bias": {"constant": "1e-3"}}, "bias.constant"),
    ({"name": "x", "bias": {"divide_by_w": 1}}, "bias.divide_by_w"),
    ({"name": "x", "lookup": {"taps": "list"}}, "lookup.offsets"),
    ({"name": "x", "lookup": {"taps": "list", "offsets": [[0, 0]]}}, r"lookup.offsets\[0\]"),
    ({"name": "x", "lookup": {"taps": "list", "offsets": [[0, 0, 0]]}}, "sum to 0"),
    ({"name": "x", "lookup": {"grid": 0}}, "lookup.grid"),
    ({"name": "x", "lookup": {"taps": "vogel"}}, "lookup.count: must be an integer"),
    ({"name": "x", "lookup": {"taps": "vogel", "count": 0}}, "lookup.count"),
    ({"name": "x", "lookup": {"taps": "vogel", "count": 4, "radius": -1}}, "lookup.radius"),
    ({"name": "x", "lookup": {"taps": "grid", "count": 4}}, r'lookup.count: is for taps = "vogel"'),
    ({"name": "x", "lookup": {"taps": "vogel", "count": 4, "grid": 3}}, r'lookup.grid: is for taps = "grid"'),
    ({"name": "x", "lookup": {"rotation": "random"}}, "lookup.rotation: must be one of none, interleaved_gradient_noise"),
    ({"name": "x", "light_pass": {"faces": "top"}}, "light_pass.faces"),
    ({"name": "pcf"}, "name: 'pcf' is one of shadowlab's own"),
    ({"lookup": {}}, "name: must be"),
    ({"name": "x", "colour": 1}, "colour: unknown key"),
])
def test_bad_technique_documents_name_the_key(doc, where):
    with pytest.raises(sl.ParameterError, match=where) as exc:
        sl.engine_filter(doc, "f.toml")
    assert str(exc.value).startswith("f.toml: ") and "\n" not in str(exc.value)


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "shadowlab.cli", *args], capture_output=True, text=True,
                          timeout=300, cwd=cwd)


@pytest.mark.parametrize("content, suffix, message", [
    ('name = "x"\n[lookup]\ncompre = "nearest"\n', ".toml", "lookup.compre: unknown key 'compre'"),
    ('{"name": "x", "bias": {"combine": "min"}}', ".json", "bias.combine: must be one of sum, max"),
    ('name = "x"\n', ".txt", "must be .toml or .json"),
    ('name = "x"\n[lookup]\ntaps = "vogel"\ncount = 8\nrotation = "ign"\n', ".toml", "lookup.rotation: must be one of"),
    ('name = "x"\n[lookup]\ntaps = "vogel"\ncount = 8\nradus = 2\n', ".toml", "lookup.radus: unknown key 'radus'"),
    ('name = "x"\n[pcss]\nlight_size = 2\nsearch = [[0, 0]]\nsearch_filter = "cubic"\n', ".toml",
     "pcss.search_filter: must be one of nearest, linear"),
    ('name = \n', ".toml", "invalid TOML"),
])
def test_cli_bad_technique_file_is_one_line_exit_2_nothing_written(tmp_path, content, suffix, message):
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps({"camera": {"eye": [0, 3, 5], "target": [0, 0, 0], "width": 16, "height": 12},
                                 "light": {"type": "spot", "position": [0, 5, 0.1], "target": [0, 0, 0],
                                           "resolution": 16}, "meshes": [{"primitive": "plane", "size": 4}]}))
    path = tmp_path / f"filter{suffix}"
    path.write_text(content)
    for cmd in (["render", str(scene), "--technique-file", str(path), "--out", str(tmp_path / "out")],
                ["check", str(scene), "--theirs", str(scene), "--technique-file", str(path), "--out",
                 str(tmp_path / "out")]):
        proc = _cli(*cmd)
        assert proc.returncode == 2, proc.stderr
        line = proc.stderr.strip()
        assert "\n" not in line and message in line and str(path) in line, line
        assert not (tmp_path / "out").exists()


def test_cli_unknown_preset_and_set_on_a_preset(tmp_path):
    proc = _cli("render", str(EXAMPLES / "demo.json"), "--technique", "three-pcx", "--out", str(tmp_path / "o"))
    assert proc.returncode == 2 and "unknown technique 'three-pcx' (did you mean 'three-pcf'?)" in proc.stderr
    proc = _cli("render", str(EXAMPLES / "demo.json"), "-t", "three-pcf", "--set", "size=3", "--out", str(tmp_path / "o"))
    assert proc.returncode == 2 and "--set does not apply to engine filter 'three-pcf'" in proc.stderr
    assert not (tmp_path / "o").exists()


def test_compare_runs_engine_presets_as_rows(tmp_path):
    # A preset is a row of compare, measured like any technique, with its own (culled) light pass.
    scene = spot_scene(resolution=64, width=48, height=36)

    res = run_compare(scene, plan_runs(["hard", "three-pcf", "three-basic"], sweeps=[]), samples=4, progress=False)
    rows = {r["label"]: r for r in res["runs"]}
    assert rows["three-pcf"]["reference"] == "soft" and rows["three-basic"]["reference"] == "hard"
    gb = sl.render_gbuffer(scene)
    want = sl.visibility(gb, render_shadow_map(scene, faces="back"), "three-pcf")
    np.testing.assert_array_equal(rows["three-pcf"]["vis"], want)
    proc = _cli("compare", str(EXAMPLES / "demo.json"), "--techniques", "hard,three-pcx", "--out", str(tmp_path / "c"))
    assert proc.returncode == 2 and "did you mean 'three-pcf'" in proc.stderr and not (tmp_path / "c").exists()


ENGINE_BOUNDSCHECK_SCRIPT = """
import numba
assert numba.config.BOUNDSCHECK, 'bounds checking is off'
import shadowlab as sl
from shadowlab.demo import demo_scene_dict
for light in ({}, {'type': 'point', 'position': [0.5, 1.5, 0.2], 'resolution': 16, 'size': 0.2, 'near': 0.1}):
    d = demo_scene_dict(width=31, height=19, resolution=23)
    if light:
        d['light'] = light
    scene = sl.scene_from_dict(d)
    gb = sl.render_gbuffer(scene)
    for faces in ('both', 'back'):
        sm = sl.render_shadow_map(scene, faces=faces)
        for compare in ('nearest', 'linear', 'bilinear'):
            for address in ('clamp', 'border_lit', 'border_shadow', 'repeat'):
                flt = sl.engine_filter({'name': 'b', 'lookup': {'compare': compare, 'address': address,
                                        'taps': 'list', 'offsets': [[0, 0, 1], [-40.5, 33.25, 1], [1024, -1024, 1]]},
                                        'bias': {'normal_offset': 3, 'normal_offset_units': 'texels'},
                                        'light_pass': {'faces': faces}})
                sl.visibility(gb, sm, flt)
        for rotation in ('babylon_get_rand', 'interleaved_gradient_noise'):  # [pcss]: search and taps far off the map
            sl.visibility(gb, sm, sl.engine_filter({'name': 'p', 'lookup': {
                'compare': 'bilinear', 'taps': 'list', 'offsets': [[0, 0, 1], [-40.5, 33.25, 1]], 'rotation': rotation},
                'pcss': {'light_size': 30, 'search': [[0, 0], [-2, 1.5], [10, -10]], 'search_filter': 'linear',
                         'penumbra_offset': 10, 'blocker_falloff': True}, 'light_pass': {'faces': faces}}))
print('ok')
"""


@pytest.mark.slow
def test_engine_kernel_runs_clean_with_numba_bounds_checking(tmp_path):
    """The engine lookup with taps far off the map (every address mode, spot and cube map)
    under NUMBA_BOUNDSCHECK=1 (fresh cache, so it really recompiles)."""
    env = dict(os.environ, NUMBA_BOUNDSCHECK="1", NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    proc = subprocess.run([sys.executable, "-c", ENGINE_BOUNDSCHECK_SCRIPT], env=env, capture_output=True, text=True,
                          timeout=1200)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.strip().endswith("ok")
