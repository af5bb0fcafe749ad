"""Cascaded shadow maps (issue 12, item 1): the split schemes' closed forms, the fits'
invariants, stabilized snapping, each cascade's map against an independent render, the
per-pixel visibility against the single-map technique on the selected cascade, the outputs
and the bad input (one line naming file and key, exit 2, nothing written)."""
from __future__ import annotations

import copy
import dataclasses
import json
import math

import numpy as np
import pytest

import shadowlab as sl
from shadowlab import cli
from shadowlab.core.cascaded import (CascadedShadowMap, cascade_matrices, cascade_params, render_light,
                                     select_cascades)
from shadowlab.core.cascades import Cascades, bounding_sphere, slice_corners, split_distances
from shadowlab.measure import camerapath, stability
from shadowlab.measure.oracle.export import export_description
from shadowlab.vocab.errors import SceneError
from shadowlab.vocab.params import check_params
from shadowlab.vocab.transforms import ortho

DOC = {
    "camera": {"eye": [0.0, 1.5, 4.0], "target": [0.3, 0.2, -6.0], "width": 96, "height": 64, "fov_y_deg": 50,
               "near": 0.1, "far": 40},
    "light": {"type": "directional", "position": [-12.0, 14.0, -6.0], "target": [0.0, 0.0, -10.0],
              "half_extent": 30, "near": 1.0, "far": 60.0, "resolution": 128, "angular_size_deg": 1.0,
              "cascades": {"count": 4, "split": "pssm", "lambda": 0.7, "max_distance": 30}},
    "meshes": [{"primitive": "plane", "size": 80},
               *[{"primitive": "box", "extents": [0.6, 2.0, 0.6], "transform": {"translate": [x, 1.0, z]}}
                 for z in (1.0, -4.0, -10.0, -18.0) for x in (-1.5, 1.5)],
               {"primitive": "box", "extents": [0.3, 2.0, 0.3], "transform": {"translate": [0.4, 1.0, 2.0]}}],
}


def doc_with(**cascades):
    d = copy.deepcopy(DOC)
    d["light"]["cascades"].update(cascades)
    return d


@pytest.fixture(scope="module")
def cascaded():
    scene = sl.scene_from_dict(DOC)
    return scene, render_light(scene), sl.render_gbuffer(scene)


# --------------------------------------------------------------------------------- split schemes


@pytest.mark.parametrize("count", [1, 2, 4, 8])
def test_split_schemes_match_their_closed_forms(count):
    n, f = 0.5, 200.0
    for lam in (0.0, 0.3, 1.0):
        c = Cascades(count=count, split="pssm", split_lambda=lam)
        got = split_distances(c, n, f)
        want = [lam * n * (f / n) ** (i / count) + (1 - lam) * (n + (f - n) * i / count) for i in range(count + 1)]
        np.testing.assert_allclose(got, want, rtol=1e-12)
    np.testing.assert_allclose(split_distances(Cascades(count=count, split="uniform"), n, f),
                               [n + (f - n) * i / count for i in range(count + 1)], rtol=1e-12)
    log = split_distances(Cascades(count=count, split="log"), n, f)
    np.testing.assert_allclose(log, [n * (f / n) ** (i / count) for i in range(count + 1)], rtol=1e-12)
    # log splits have a constant ratio; every scheme ends exactly on the planes
    np.testing.assert_allclose(log[1:] / log[:-1], (f / n) ** (1 / count), rtol=1e-12)
    assert log[0] == n and log[-1] == f


def test_manual_splits_are_used_as_given():
    c = Cascades(count=3, split=(2.0, 9.0))
    np.testing.assert_array_equal(split_distances(c, 0.1, 30.0), [0.1, 2.0, 9.0, 30.0])


# --------------------------------------------------------------------------------- fits


def _camera(yaw_deg, pitch_deg, eye=(1.0, 2.0, 3.0)):
    yaw, pitch = math.radians(yaw_deg), math.radians(pitch_deg)
    d = np.array([math.cos(pitch) * math.sin(yaw), math.sin(pitch), -math.cos(pitch) * math.cos(yaw)])
    return sl.Camera(eye=np.array(eye), target=np.array(eye) + d, fov_y_deg=50, width=160, height=90, near=0.1,
                     far=100)


def test_sphere_fit_radius_is_invariant_under_camera_rotation_and_bounds_the_slice():
    radii = []
    for yaw, pitch in [(0, 0), (37, 10), (123, -40), (250, 70), (-10, 5)]:
        cam = _camera(yaw, pitch)
        for n, f in [(0.1, 2.0), (2.0, 9.0), (9.0, 100.0)]:
            centre, r = bounding_sphere(cam, n, f)
            dist = np.linalg.norm(slice_corners(cam, n, f) - centre, axis=1)
            assert dist.max() <= r * (1 + 1e-12)               # contains the slice
            assert dist.max() >= r * (1 - 1e-12)               # touches it: no smaller sphere on this centre
            radii.append((n, f, r))
    for n, f in [(0.1, 2.0), (2.0, 9.0), (9.0, 100.0)]:
        rs = [r for nn, ff, r in radii if (nn, ff) == (n, f)]
        assert max(rs) - min(rs) == 0.0, rs


def test_sphere_centre_is_the_minimal_one_on_the_axis():
    """The radius is the minimum over centres along the view axis (brute force)."""
    cam = _camera(20, -15)
    centre, r = bounding_sphere(cam, 1.0, 6.0)
    eye, fwd = np.asarray(cam.eye), -cam.view_from_world[2, :3]
    corners = slice_corners(cam, 1.0, 6.0)
    brute = min(np.linalg.norm(corners - (eye + fwd * c), axis=1).max() for c in np.linspace(0, 12, 24001))
    assert r <= brute + 1e-9 and r >= brute - 1e-3


def _light_xy_of_world_origin(view):
    return view[:, :2, 3]


def test_stabilized_snapping_moves_the_light_origin_by_whole_texels():
    scene = sl.scene_from_dict(doc_with(stabilize=True))
    light = scene.light
    base = cascade_matrices(light, scene.camera)
    moved_any = False
    for shift in ([0.013, 0.0, 0.0], [0.31, 0.02, -0.77], [-5.123, 0.4, 2.5]):
        cam = dataclasses.replace(scene.camera, eye=scene.camera.eye + shift, target=scene.camera.target + shift)
        m = cascade_matrices(light, cam)
        np.testing.assert_array_equal(m.half_extent, base.half_extent)   # the sphere does not change size
        steps = (_light_xy_of_world_origin(m.view_from_world) - _light_xy_of_world_origin(base.view_from_world)) \
            / base.texel_world[:, None]
        np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
        moved_any |= bool(np.any(np.round(steps) != 0))
    assert moved_any
    # the unstabilized cascades follow the camera continuously: a small move is a fraction of a texel
    cam = dataclasses.replace(scene.camera, eye=scene.camera.eye + [0.013, 0, 0],
                              target=scene.camera.target + [0.013, 0, 0])
    loose = cascade_matrices(light, scene.camera, stabilize=False)
    steps = (_light_xy_of_world_origin(cascade_matrices(light, cam, stabilize=False).view_from_world)
             - _light_xy_of_world_origin(loose.view_from_world)) / loose.texel_world[:, None]
    assert np.abs(steps - np.round(steps)).max() > 0.01


@pytest.mark.parametrize("fit", ["sphere", "box"])
def test_every_cascade_box_contains_its_slice(fit):
    scene = sl.scene_from_dict(doc_with(fit=fit))
    m = cascade_matrices(scene.light, scene.camera)
    for i in range(4):
        corners = slice_corners(scene.camera, m.split_distances[i], m.split_distances[i + 1])
        clip = (m.clip_from_view[i] @ m.view_from_world[i] @ np.c_[corners, np.ones(8)].T).T
        assert np.abs(clip[:, :2]).max() <= 1 + 1e-9
        if fit == "box":  # tight: the square touches the slice on its wider axis
            assert np.abs(clip[:, :2]).max() >= 1 - 1e-9
        np.testing.assert_allclose(m.clip_from_view[i], ortho(-m.half_extent[i], m.half_extent[i],
                                                              -m.half_extent[i], m.half_extent[i], 1.0, 60.0))
    assert np.all(np.diff(m.half_extent) > 0)


# --------------------------------------------------------------------------------- maps and visibility


def test_each_cascade_map_equals_a_rasterization_with_its_light_camera(cascaded):
    scene, csm, _ = cascaded
    m = cascade_matrices(scene.light, scene.camera)
    assert isinstance(csm, CascadedShadowMap) and csm.depth.shape == (4, 128, 128)
    np.testing.assert_array_equal(csm.light_view, m.view_from_world)
    np.testing.assert_array_equal(csm.light_proj, m.clip_from_view)
    for i in range(4):
        ours = sl.rasterize(scene.triangles(), m.view_from_world[i], m.clip_from_view[i], 128, 128)
        np.testing.assert_array_equal(csm.depth[i], ours.depth)
        np.testing.assert_array_equal(csm.linear_depth[i], ours.linear_depth)


def _single_on_selected(gb, csm, technique, params, sel):
    """Expected visibility: the single-map technique on every cascade over the whole G-buffer,
    picked (and blended) per pixel from the selection."""
    out = np.ones(gb.mask.shape, dtype=np.float64)
    per = [sl.visibility(gb, m, technique, **cascade_params(technique, check_params(technique, params), float(s)))
           for m, s in zip(csm.maps, csm.kernel_scale)]
    for r, c in zip(*np.nonzero(sel.index >= 0)):
        i, j, w = sel.index[r, c], sel.next[r, c], float(sel.weight[r, c])
        out[r, c] = per[i][r, c] if j < 0 else (1 - w) * per[i][r, c] + w * per[j][r, c]
    return out


@pytest.mark.parametrize("technique", ["hard", "bias", "second_depth", "pcf", "pcss", "vsm", "esm"])
def test_visibility_is_the_single_map_technique_on_the_selected_cascade(cascaded, technique):
    scene, csm, gb = cascaded
    vis = sl.visibility(gb, csm, technique)
    sel = select_cascades(gb, csm)
    assert set(np.unique(sel.index)) == {-1, 0, 1, 2, 3}
    want = _single_on_selected(gb, csm, technique, {}, sel)
    np.testing.assert_array_equal(vis, want.astype(np.float32))
    assert np.all(vis[sel.index < 0] == 1.0)


def test_blend_band_is_the_lerp_of_both_cascades():
    scene = sl.scene_from_dict(doc_with(blend=0.3))
    csm, gb = render_light(scene), sl.render_gbuffer(scene)
    sel = select_cascades(gb, csm)
    d, s = gb.linear_depth.astype(np.float64), csm.split_distances
    band = sel.weight > 0
    assert band.sum() > 50
    i = sel.index[band].astype(int)
    start = s[i + 1] - 0.3 * (s[i + 1] - s[i])
    np.testing.assert_allclose(sel.weight[band], (d[band] - start) / (s[i + 1] - start), rtol=1e-5)
    np.testing.assert_array_equal(sel.next[band], sel.index[band] + 1)
    vis = sl.visibility(gb, csm, "pcf")
    want = _single_on_selected(gb, csm, "pcf", {}, sel)
    np.testing.assert_allclose(vis, want, atol=2e-7)


def test_projection_select_takes_the_first_map_containing_the_point():
    scene = sl.scene_from_dict(doc_with(select="projection", fit="box"))
    csm, gb = render_light(scene), sl.render_gbuffer(scene)
    sel = select_cascades(gb, csm)
    rows, cols = np.nonzero(gb.mask)
    for r, c in list(zip(rows, cols))[::37]:
        p = np.append(gb.position[r, c].astype(np.float64), 1.0)
        want = -1
        for k, m in enumerate(csm.maps):
            clip = m.light_proj @ m.light_view[0] @ p
            u, v, z = (clip[0] + 1) * 64, (1 - clip[1]) * 64, 0.5 * clip[2] + 0.5
            if 0 <= u < 128 and 0 <= v < 128 and 0 <= z <= 1:
                want = k
                break
        assert sel.index[r, c] == want


def test_texel_filter_widths_are_scaled_to_the_same_world_width(cascaded):
    _, csm, _ = cascaded
    s = csm.kernel_scale
    assert s[0] == 1.0 and np.all(np.diff(s) < 0)
    for i in range(4):
        p = cascade_params("pcf", check_params("pcf", {"radius": 6.0, "size": 9, "normal_offset": 2.0}), float(s[i]))
        assert p["radius"] * csm.texel_world_sizes[i] == pytest.approx(6.0 * csm.texel_world_sizes[0])
        assert p["size"] % 2 == 1 and abs(p["size"] - 9 * s[i]) <= 1.0 + 1e-9
        assert p["normal_offset"] == 2.0
        v = cascade_params("vsm", check_params("vsm", {"blur": 7}), float(s[i]))["blur"]
        assert v % 2 == 1 and v >= 1


def test_cascade_count_one_reaches_max_distance_only():
    scene = sl.scene_from_dict(doc_with(count=1, max_distance=8.0))
    csm, gb = render_light(scene), sl.render_gbuffer(scene)
    sel = select_cascades(gb, csm)
    d = gb.linear_depth
    assert np.all(sel.index[gb.mask & (d <= 8.0)] == 0) and np.all(sel.index[d > 8.0] == -1)


# --------------------------------------------------------------------------------- outputs


def test_render_writes_every_cascade_and_the_cascade_index(tmp_path):
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(DOC))
    out = tmp_path / "out"
    assert cli.main(["render", str(path), "--out", str(out), "-t", "pcf", "--pictures"]) == 0
    sm = np.load(out / "shadow_map.npz")
    assert sm["depth"].shape == (4, 128, 128) and sm["light_view"].shape == (4, 4, 4)
    assert sm["light_proj"].shape == (4, 4, 4) and sm["split_distances"].shape == (5,)
    index = np.load(out / "cascade_index.npy")
    gb = np.load(out / "gbuffer.npz")
    assert index.dtype == np.int8 and index.shape == (64, 96)
    assert np.all(index[~gb["mask"]] == -1) and set(np.unique(index)) == {-1, 0, 1, 2, 3}
    assert (out / "cascades.png").is_file()
    scene = sl.scene_from_dict(DOC)
    np.testing.assert_array_equal(sm["light_view"], cascade_matrices(scene.light, scene.camera).view_from_world)


def test_export_lists_the_cascade_matrices():
    scene = sl.scene_from_dict(DOC)
    doc = export_description(scene)
    cas = doc["light"]["cascades"]
    m = cascade_matrices(scene.light, scene.camera)
    assert cas["count"] == 4 and len(cas["cascade"]) == 4
    np.testing.assert_array_equal(np.array([c["view_from_world"] for c in cas["cascade"]]), m.view_from_world)
    np.testing.assert_array_equal(np.array([c["clip_from_view"] for c in cas["cascade"]]), m.clip_from_view)
    np.testing.assert_array_equal(cas["split_distances"], m.split_distances)


# --------------------------------------------------------------------------------- bad input

BAD = [
    ("spot", ("light",), {"type": "spot", "position": [2, 4, 1], "target": [0, 0, 0], "cascades": {"count": 2}},
     "light.cascades"),
    ("point", ("light",), {"type": "point", "position": [2, 4, 1], "cascades": {"count": 2}}, "light.cascades"),
    ("count0", ("light", "cascades", "count"), 0, "light.cascades.count"),
    ("count9", ("light", "cascades", "count"), 9, "light.cascades.count"),
    ("splits_decrease", ("light", "cascades", "split"), [5.0, 3.0, 9.0], "light.cascades.split[1]"),
    ("splits_equal", ("light", "cascades", "split"), [2.0, 2.0, 9.0], "light.cascades.split[1]"),
    ("splits_count", ("light", "cascades", "split"), [2.0, 9.0], "light.cascades.split"),
    ("split_beyond_far", ("light", "cascades", "split"), [2.0, 9.0, 35.0], "light.cascades.split"),
    ("split_before_near", ("light", "cascades", "split"), [0.05, 9.0, 20.0], "light.cascades.split[0]"),
    ("split_name", ("light", "cascades", "split"), "logarithmic", "light.cascades.split"),
    ("lambda_high", ("light", "cascades", "lambda"), 1.5, "light.cascades.lambda"),
    ("lambda_low", ("light", "cascades", "lambda"), -0.1, "light.cascades.lambda"),
    ("fit", ("light", "cascades", "fit"), "aabb", "light.cascades.fit"),
    ("select", ("light", "cascades", "select"), "distance", "light.cascades.select"),
    ("blend", ("light", "cascades", "blend"), -0.1, "light.cascades.blend"),
    ("stabilize_box", ("light", "cascades"), {"fit": "box", "stabilize": True}, "light.cascades.stabilize"),
    ("max_distance", ("light", "cascades", "max_distance"), 0.05, "light.cascades.max_distance"),
    ("unknown_key", ("light", "cascades", "splits"), "log", "light.cascades.splits"),
]


def _changed(path, value):
    d = copy.deepcopy(DOC)
    node = d
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return d


@pytest.mark.parametrize("case", BAD, ids=[c[0] for c in BAD])
def test_bad_cascades_give_one_line_naming_file_and_key_and_exit_2(tmp_path, capsys, case):
    _, path, value, key = case
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps(_changed(path, value)))
    out = tmp_path / "out"
    assert cli.main(["render", str(scene), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert str(scene) in err and key in err, err
    assert not out.exists()


def test_bad_cascades_from_python_raise_scene_errors():
    with pytest.raises(SceneError, match="light.cascades.count"):
        Cascades(count=0)
    with pytest.raises(SceneError, match="cascades"):
        sl.Light(type="spot", position=np.array([0.0, 3, 0]), target=np.zeros(3), cascades=Cascades())
    with pytest.raises(SceneError, match="light.cascades.split"):
        Cascades(count=3, split=(4.0, 1.0))



@pytest.mark.gl
def test_cascade_maps_agree_with_llvmpipe(cascaded):
    """Mesa llvmpipe renders each cascade's map from the exported matrices: same depths."""
    from shadowlab.peers.llvmpipe import GLPeer
    from test_llvmpipe_agreement import assert_agreement, compare

    scene, csm, _ = cascaded
    m = cascade_matrices(scene.light, scene.camera)
    with GLPeer() as peer:
        for i in range(csm.count):
            stats = compare(peer, scene.triangles(), m.view_from_world[i], m.clip_from_view[i], 128, 128)
            assert_agreement(stats)


def test_check_compares_a_cascaded_shadow_map_per_cascade(tmp_path, cascaded):
    from shadowlab.measure.oracle import run_check

    scene, csm, gb = cascaded
    theirs = tmp_path / "theirs.npy"
    np.save(theirs, csm.depth)
    ok = run_check(scene, theirs, kind="shadow_map", reference_samples=0, buffers=(csm, gb))
    assert ok.agree and [c["verdict"] for c in ok.report["cascades"]] == ["agree"] * 4
    bad = csm.depth.copy()
    bad[2] = np.where(bad[2] < 1.0, bad[2] + 1e-3, bad[2])  # cascade 2 stored with a depth offset
    np.save(theirs, bad)
    res = run_check(scene, theirs, kind="shadow_map", reference_samples=0, buffers=(csm, gb), out_dir=tmp_path / "c")
    assert not res.agree and res.report["worst_cascade"] == 2
    assert [c["verdict"] for c in res.report["cascades"]] == ["agree", "agree", "differ", "agree"]
    assert json.loads((tmp_path / "c" / "check.json").read_text())["verdict"] == "differ"
    np.save(theirs, csm.depth[0])
    with pytest.raises(sl.ShadowlabError, match=r"\(4, 128, 128\)"):
        run_check(scene, theirs, kind="shadow_map", reference_samples=0, buffers=(csm, gb))


def test_check_visibility_on_a_cascaded_light_uses_the_cascades(tmp_path, cascaded):
    """Their visibility computed with cascades agrees; the same technique on one map does not."""
    from shadowlab.measure.oracle import run_check

    scene, csm, gb = cascaded
    theirs = tmp_path / "vis.npy"
    np.save(theirs, sl.visibility(gb, csm, "pcf"))
    ok = run_check(scene, theirs, technique="pcf", kind="visibility", reference_samples=0)
    assert ok.agree, ok.lines
    single = sl.render_shadow_map(scene)  # the light's own box, no cascades
    np.save(theirs, sl.visibility(gb, dataclasses.replace(single, scene_digest=None), "pcf"))
    res = run_check(scene, theirs, technique="pcf", kind="visibility", reference_samples=0, out_dir=tmp_path / "c")
    assert not res.agree and res.report["where"]["outside_light_frustum"]["pixels"] > 0


def _moved(scene, shift):
    cam = dataclasses.replace(scene.camera, eye=scene.camera.eye + shift, target=scene.camera.target + shift)
    moved = copy.copy(scene)
    moved.camera = cam
    moved.__dict__.pop("digest", None)
    return moved


@pytest.mark.parametrize("stabilize", [True, False])
def test_stabilized_maps_move_by_whole_texels_with_a_sideways_dolly(stabilize):
    """Each cascade's map after a sideways camera move is the map before, moved by whole texels
    (stabilized; the same texels hold the same depths), and not so when unstabilized."""
    scene = sl.scene_from_dict(doc_with(stabilize=stabilize))
    before = render_light(scene)
    after = render_light(_moved(scene, np.array([0.37, 0.0, 0.11])))
    for i in range(before.count):
        step = (before.light_view[i, :2, 3] - after.light_view[i, :2, 3]) / before.texel_world_sizes[i]
        dc, dr = (int(round(step[0])), -int(round(step[1])))  # +x moves columns, +y moves rows up
        r = before.resolution
        a = before.depth[i][max(dr, 0):r + min(dr, 0), max(dc, 0):r + min(dc, 0)]
        b = after.depth[i][max(-dr, 0):r + min(-dr, 0), max(-dc, 0):r + min(-dc, 0)]
        same = np.mean(a == b)
        if stabilize:
            assert np.allclose(step, np.round(step), atol=1e-6) and same > 0.999, (i, step, same)
        else:
            assert same < 0.99, (i, step, same)


def test_projection_blend_band_weights_follow_the_map_border():
    """'projection' select with blend: inside the band max(|x_ndc|, |y_ndc|) > 1 - blend of the
    selected cascade, the weight is (reach - (1 - blend)) / blend and the next cascade holds the point."""
    scene = sl.scene_from_dict(doc_with(select="projection", blend=0.25))
    csm, gb = render_light(scene), sl.render_gbuffer(scene)
    sel = select_cascades(gb, csm)
    band = sel.weight > 0
    assert band.sum() > 20
    for r, c in list(zip(*np.nonzero(band)))[::7]:
        i = int(sel.index[r, c])
        p = np.append(gb.position[r, c].astype(np.float64), 1.0)
        clip = csm.maps[i].light_proj @ csm.maps[i].light_view[0] @ p
        reach = max(abs(clip[0]), abs(clip[1]))
        assert sel.weight[r, c] == pytest.approx((reach - 0.75) / 0.25, abs=1e-5)
        nxt = csm.maps[i + 1].light_proj @ csm.maps[i + 1].light_view[0] @ p
        assert sel.next[r, c] == i + 1 and max(abs(nxt[0]), abs(nxt[1])) <= 1.0
    vis = sl.visibility(gb, csm, "pcf")
    want = _single_on_selected(gb, csm, "pcf", {}, sel)
    np.testing.assert_allclose(vis, want, atol=2e-7)


@pytest.mark.slow
def test_stabilized_cascades_do_not_flicker_on_a_sideways_dolly():
    """Issue 12's measured property: on a sideways dolly (a step along the camera's right axis)
    stabilized cascades move by whole texels, so every world point keeps its depth comparison
    (flicker ~ 0), while unstabilized ones slide by fractions of a texel and their edges and
    acne crawl (flicker clearly > 0); the reference, at a fixed world point, never changes."""
    flicker = {}
    for stabilize in (True, False):
        scene = sl.scene_from_dict(doc_with(stabilize=stabilize))
        right = np.asarray(scene.camera.view_from_world, dtype=np.float64)[0, :3]
        cams = camerapath.dolly_path(scene.camera, 0.13 * right, 4)
        res = stability.measure_stability(scene, "bias", cams, progress=False)
        assert all(p["seen_pixels"] > 0.5 * scene.camera.width * scene.camera.height for p in res["pairs"])
        assert all(p["reference_changed_pixels"] == 0 for p in res["pairs"])
        flicker[stabilize] = res["mean_flicker"]
    assert flicker[True] <= 1e-4, flicker
    assert flicker[False] > 1e-3 and flicker[False] > 10 * flicker[True], flicker
