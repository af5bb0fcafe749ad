"""The oracle meets real renderers (issue 11): don't-care pixels, visibility from colour,
multisampling and sub-pixel offsets, their own light camera, their row in ``compare`` and
the Python API (shadowlab.measure.oracle, shadowlab.checking, shadowlab.testing).

Every "their" buffer is made by a path independent of the checker: a hand-written Lambert
shading and sRGB encoding, renders with a hand-written sub-pixel shift or light projection
(closed forms), so the expected verdict and cause are known exactly. The MSAA buffers of
a real GL renderer (llvmpipe) are in test_oracle_msaa_gl.py.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

import shadowlab as sl
from shadowlab.cli import main
from shadowlab.core.buffers import GBuffer
from shadowlab.core.interpolation import interpolate
from shadowlab.core.raster import rasterize
from shadowlab.measure.masks import n_dot_l, outside_light_frustum, valid_pixels
from shadowlab.measure.oracle import (STANDARD_SAMPLE_POSITIONS, LoadedBuffer, Sampling, their_visibility,
                                      find_shift, fit_near_far, run_check, visibility_from_shaded)
from shadowlab.measure.oracle.inputs import eight_bit_floor
from shadowlab.testing import assert_shadows_match
from shadowlab.vocab.errors import ShadowlabError

from test_oracle import SCENE, write_scene

SUB = 16


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    folder = tmp_path_factory.mktemp("engines")
    path = write_scene(folder / "scene.json", SCENE)
    scene = sl.load_scene(path)
    sm, gb = sl.render_shadow_map(scene), sl.render_gbuffer(scene)
    return {"path": path, "scene": scene, "sm": sm, "gb": gb, "folder": folder,
            "pcf": sl.visibility(gb, sm, "pcf", **scene.technique_params("pcf")).astype(np.float64),
            "hard": sl.visibility(gb, sm, "hard").astype(np.float64)}


def run(world, theirs, **kwargs):
    kwargs.setdefault("reference_samples", 0)
    loaded = LoadedBuffer(data=np.asarray(theirs, dtype=np.float64), path="<theirs>", encoding="npy")
    return run_check(world["scene"], None, loaded=loaded, buffers=(world["sm"], world["gb"]), **kwargs)


def cli(world, name, *args):
    out = world["folder"] / f"{name}_check"
    status = main(["check", str(world["path"]), "--out", str(out), "--reference-samples", "0", "--no-progress",
                   *args])
    report = json.loads((out / "check.json").read_text()) if (out / "check.json").exists() else None
    return status, report


def save(world, name, array):
    path = world["folder"] / name
    np.save(path, array)
    return str(path)


# ---------------------------------------------------------------------------------------
# Don't-care pixels


def unlit_region(world):
    """Pixels where the light does not reach (facing away, or outside the spot's frustum)."""
    gb, sm = world["gb"], world["sm"]
    return gb.mask & ((n_dot_l(gb, sm) <= 0) | outside_light_frustum(gb, sm))


@pytest.mark.parametrize("stored", [0.0, 1.0, np.nan])
def test_undefined_pixels_do_not_change_the_verdict_however_stored(world, stored):
    """The issue's colour-only engine: undefined where the light does not reach, stored as 0,
    1 or NaN; with the mask (NaN: on its own) the verdict, figures and causes are the same."""
    region = unlit_region(world)
    assert region.sum() > 50
    theirs = np.where(region, stored, 1.0 - world["pcf"])  # inverted visibility where defined
    r = run(world, theirs, technique="pcf", mask=(~region).astype(np.uint8))
    assert r.excluded_pixels == int(region.sum())
    assert r.report["excluded_by"]["mask"] == int(region.sum())
    assert r.report["result"]["total"] == region.size - int(region.sum())
    assert [c["cause"] for c in r.causes][:1] == ["inverted_visibility"]
    assert r.causes[0]["fraction_if_fixed"] == 0.0
    assert all(v["pixels"] <= region.size - int(region.sum()) for v in r.report["where"].values())
    assert any(line.startswith("excluded: ") for line in r.lines)


@pytest.mark.slow
def test_nan_is_undefined_without_a_mask(world):
    theirs = world["pcf"].copy()
    holes = np.zeros(theirs.shape, bool)
    holes[10:20, 30:60] = True
    theirs[holes] = np.nan
    r = run(world, theirs, technique="pcf")
    assert r.agree and r.excluded_pixels == int(holes.sum()) and r.report["excluded_by"] == {"nan": int(holes.sum())}
    # Garbage under the mask is not looked at; without the mask it differs.
    garbage = np.where(holes, 0.3, world["pcf"])
    assert run(world, garbage, technique="pcf", mask=~holes).agree
    assert not run(world, garbage, technique="pcf").agree


def test_mask_follows_their_row_order(world):
    holes = np.zeros(world["pcf"].shape, bool)
    holes[:8] = True
    theirs = np.where(holes, 0.5, world["pcf"])[::-1]  # GL readback order, mask in the same order
    r = run(world, theirs, technique="pcf", mask=~holes[::-1], conventions=["rows=bottom"])
    assert r.agree and r.excluded_pixels == int(holes.sum())


# ---------------------------------------------------------------------------------------
# Shaded input


def srgb8(linear):
    """IEC 61966-2-1 encoding to 8 bits, written out here (independent of shadowlab's)."""
    x = np.clip(linear, 0.0, 1.0)
    e = np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)
    return np.round(e * 255.0).astype(np.uint8)


def lambert(world):
    """Radiance of a hand-written Lambert shading of the spot light (no ambient), (H, W, 3)."""
    gb, light = world["gb"], world["scene"].light
    to_light = np.asarray(light.position) - gb.position
    to_light /= np.maximum(np.linalg.norm(to_light, axis=-1, keepdims=True), 1e-12)
    cos = np.clip(np.sum(gb.normal * to_light, axis=-1), 0.0, None) * gb.mask
    return gb.albedo * cos[..., None] * 0.9


@pytest.mark.slow
def test_shaded_pair_is_judged_as_visibility(world):
    radiance = lambert(world)
    lit, unlit = srgb8(radiance * world["pcf"][..., None]), srgb8(radiance)
    a, b = save(world, "lit.npy", lit), save(world, "unlit.npy", unlit)
    status, report = cli(world, "shaded", "--kind", "shaded", "--theirs", a, "--unshadowed", b, "-t", "pcf")
    assert status == 0 and report["verdict"] == "agree", report["result"]
    # Undefined: unshadowed too dark to carry a ratio (below the 8-bit floor) and background.
    floor = eight_bit_floor(("srgb",))
    dark = unlit.max(axis=-1) < floor
    assert report["excluded_by"]["too_dark"] == int(dark.sum())
    assert report["excluded_pixels"] == int(dark.sum()) and dark.sum() > 100
    # The wrong technique: differ.
    status, report = cli(world, "shaded_hard", "--kind", "shaded", "--theirs", a, "--unshadowed", b, "-t", "hard")
    assert status == 1


def test_shaded_ratio_and_rounding_uncertainty(world):
    """lit / unlit in linear radiance; the 8-bit floor of sRGB and linear is 5/255."""
    assert eight_bit_floor(("srgb",)) == 5 and eight_bit_floor(("linear",)) == 5
    lit = LoadedBuffer(np.array([[128, 64, 0, 4, 5]]) / 255, "l", "npy", 1 / 255)
    unlit = LoadedBuffer(np.array([[255, 255, 4, 4, 5]]) / 255, "u", "npy", 1 / 255)
    out = visibility_from_shaded(lit, unlit, ("linear",))
    v = out["visibility"][0]
    assert np.allclose(v[[0, 1, 4]], [128 / 255, 64 / 255, 1.0]) and np.isnan(v[2]) and np.isnan(v[3])
    # The ratio's worst rounding error: (0.5 + r 0.5) / (unlit - 0.5) codes.
    assert np.isclose(out["uncertainty"][0, 0], (0.5 + 128 / 255 * 0.5) / 254.5)
    g = visibility_from_shaded(LoadedBuffer(np.array([[0.5]]), "l", "npy"), LoadedBuffer(np.array([[1.0]]), "u", "npy"),
                               ("gamma", 2.2))
    assert np.isclose(g["visibility"][0, 0], 0.5 ** 2.2) and g["uncertainty"][0, 0] == 0.0


# ---------------------------------------------------------------------------------------
# Multisampling and sub-pixel offsets


def shifted_depth(scene, du, dv):
    """Window depth rasterized with the image moved by (du, dv) px: a clip-space translation
    written here (x right, y down in the image: clip y up)."""
    cam = scene.camera
    t = np.eye(4)
    t[0, 3], t[1, 3] = 2.0 * du / cam.width, -2.0 * dv / cam.height
    return rasterize(scene.triangles(), cam.view_from_world, t @ cam.clip_from_view, cam.width, cam.height).depth


def test_standard_sample_positions():
    for n, table in STANDARD_SAMPLE_POSITIONS.items():
        assert len(table) == n and len(set(table)) == n
        assert all(-8 <= x < 8 and -8 <= y < 8 for x, y in table)
    # Vulkan's standardSampleLocations for 4x, in [0, 1) from the pixel's top-left corner.
    assert [((x + 8) / 16, (y + 8) / 16) for x, y in STANDARD_SAMPLE_POSITIONS[4]] == \
        [(0.375, 0.125), (0.875, 0.375), (0.125, 0.625), (0.625, 0.875)]


def test_planted_subpixel_shift_is_recovered_to_a_sixteenth(world):
    scene = world["scene"]
    theirs = shifted_depth(scene, 5 / SUB, 7 / SUB)
    r = run(world, theirs, kind="depth")
    assert not r.agree
    cause = r.causes[0]
    assert cause["cause"] == "subpixel_shift" and cause["shift_texels"] == [5 / SUB, 7 / SUB]
    assert cause["fraction_if_fixed"] < 0.002


def test_find_shift_on_a_smooth_bowl():
    """The search finds the minimum of a closed-form score to the 1/16 grid point."""
    best, _ = find_shift(lambda u, v: (u, v), lambda uv: ((uv[0] + 3) ** 2 + (uv[1] - 6) ** 2,))
    assert best == (-3, 6)


def test_one_msaa_sample_is_named_and_reproduced(world):
    """Their depth is sample 3 of a 4x MSAA render (the issue's case): without --samples the
    verdict names it; with --samples 4 --resolve sample=3 they agree."""
    scene = world["scene"]
    dx, dy = STANDARD_SAMPLE_POSITIONS[4][3]
    theirs = shifted_depth(scene, -dx / SUB, -dy / SUB)  # pixel centres on the sample
    r = run(world, theirs, kind="depth")
    assert not r.agree and r.causes[0]["cause"] == "msaa_sample"
    assert r.causes[0]["samples"] == 4 and r.causes[0]["resolve"] == "sample=3"
    assert "one sample of a 4x MSAA render" in r.causes[0]["summary"]
    assert run(world, theirs, kind="depth", samples=4, resolve="sample=3").agree
    auto = run(world, theirs, kind="depth", auto=True)
    assert auto.agree and auto.report["sampling"]["samples"] == 4 and auto.report["sampling"]["resolve"] == "sample=3"


# Vulkan's standardSampleLocations for 8 samples, in [0, 1) from the pixel's top-left corner.
VULKAN_8X = [(0.5625, 0.3125), (0.4375, 0.6875), (0.8125, 0.5625), (0.3125, 0.1875), (0.1875, 0.8125),
             (0.0625, 0.4375), (0.6875, 0.9375), (0.9375, 0.0625)]


def visibility_sampled_at(world, x, y, technique="hard"):
    """Visibility with every pixel's G-buffer sampled at (x, y) in [0, 1) of the pixel (from
    its top-left corner): the camera's projection translated by hand, then rasterized,
    interpolated and looked up (no shadowlab.measure.oracle code)."""
    scene, cam = world["scene"], world["scene"].camera
    t = np.eye(4)
    t[0, 3], t[1, 3] = -2.0 * (x - 0.5) / cam.width, 2.0 * (y - 0.5) / cam.height
    proj = t @ cam.clip_from_view
    tris = scene.triangles()
    ras = rasterize(tris, cam.view_from_world, proj, cam.width, cam.height)
    pos, nrm, geo = interpolate(ras.triangle_id, tris, scene.corner_normals(), cam.view_from_world, proj)
    covered = ras.triangle_id >= 0
    mesh = np.where(covered, scene.triangle_mesh_id()[np.maximum(ras.triangle_id, 0)], -1).astype(np.int32)
    gb = GBuffer(position=pos, normal=nrm, geometric_normal=geo, albedo=np.zeros(pos.shape, np.float32),
                 depth=ras.depth, linear_depth=ras.linear_depth, triangle_id=ras.triangle_id, mesh_id=mesh,
                 mask=covered, eye=np.asarray(cam.eye, float), view_from_world=cam.view_from_world,
                 clip_from_view=proj, scene_digest=scene.digest)
    return sl.visibility(gb, world["sm"], technique, **scene.technique_params(technique)).astype(np.float64)


@pytest.mark.slow
def test_average_resolve_of_visibility(world):
    """An 8x MSAA visibility (per-sample shading at Vulkan's positions, averaged) agrees with
    --samples 8 --resolve average and not with one sample per pixel."""
    mean = np.mean([visibility_sampled_at(world, x, y) for x, y in VULKAN_8X], axis=0)
    r = run(world, mean, technique="hard", samples=8, shading_rate="sample")
    assert r.agree and r.report["sampling"]["resolve"] == "average" and r.report["result"]["max_abs"] < 1e-6
    assert not run(world, mean, technique="hard").agree
    assert Sampling(8).offsets() == list(STANDARD_SAMPLE_POSITIONS[8])
    assert Sampling(2, 0, "gl").offsets() == [(4, -4)]


# ---------------------------------------------------------------------------------------
# Their light camera


NEAR, FAR = 3.5, 14.0


def their_spot_map(world, near=NEAR, far=FAR, fov=None):
    """Their shadow map: the scene's spot light with their near/far (and fov), projection
    written here (gluPerspective)."""
    scene, light = world["scene"], world["scene"].light
    fov = light.fov_y_deg if fov is None else fov
    f = 1.0 / np.tan(np.radians(fov) / 2)
    proj = np.array([[f, 0, 0, 0], [0, f, 0, 0], [0, 0, (far + near) / (near - far), 2 * far * near / (near - far)],
                     [0, 0, -1, 0]])
    view = light.view_from_world[0]
    r = light.resolution
    return rasterize(scene.triangles(), view, proj, r, r).depth, view, proj


def test_their_near_far_is_estimated_from_their_shadow_map(world):
    theirs, _, _ = their_spot_map(world)
    assert np.allclose(fit_near_far(theirs, world["sm"]), (NEAR, FAR), rtol=1e-3)
    r = run(world, theirs, kind="shadow_map")
    assert not r.agree and r.causes[0]["cause"] == "light_camera"
    est = r.causes[0]["estimate"]
    assert abs(est["near"] - NEAR) < 1e-2 * NEAR and abs(est["far"] - FAR) < 1e-2 * FAR
    assert "near 3.5" in r.causes[0]["summary"] and "exported 1" in r.causes[0]["summary"]


def test_their_light_file_matrices_and_frustum(world):
    theirs, view, proj = their_spot_map(world)
    path = save(world, "their_map.npy", theirs)
    mats = world["folder"] / "light_matrices.json"
    mats.write_text(json.dumps({"view": view.tolist(), "projection": proj.tolist()}))
    status, report = cli(world, "light_m", "--kind", "shadow_map", "--theirs", path, "--their-light", str(mats))
    assert status == 0 and report["their_light"]["near"] == pytest.approx(NEAR)
    frustum = world["folder"] / "light_frustum.json"
    frustum.write_text(json.dumps({"type": "spot", "near": NEAR, "far": FAR}))
    status, _ = cli(world, "light_f", "--kind", "shadow_map", "--theirs", path, "--their-light", str(frustum))
    assert status == 0


@pytest.mark.slow
def test_their_light_for_visibility(world):
    """Their visibility from their light camera (another fov): agrees with --their-light."""
    scene = world["scene"]
    light = dict(SCENE["light"], fov_y_deg=55.0, near=2.0, far=20.0)
    their_scene = sl.scene_from_dict(dict(SCENE, light=light))
    their_vis = sl.visibility(sl.render_gbuffer(their_scene), sl.render_shadow_map(their_scene), "hard")
    assert not run(world, their_vis).agree
    f = world["folder"] / "light_vis.json"
    f.write_text(json.dumps({"type": "spot", "fov_y_deg": 55.0, "near": 2.0, "far": 20.0}))
    assert run(world, their_vis, their_light=str(f)).agree
    del scene


def bounds_fitted_frustum(scene):
    """The near/far and fov an engine fits to the scene's bounding box: the extreme view depths
    of its eight corners from the light, and the fov whose square frustum just holds them
    (written here from the box and the light's view matrix)."""
    lo, hi = scene.bounds
    corners = np.array([[x, y, z, 1.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    v = corners @ scene.light.view_from_world[0].T
    depth = -v[:, 2]
    slope = np.max(np.maximum(np.abs(v[:, 0]), np.abs(v[:, 1]))[depth > 0] / depth[depth > 0])
    return float(depth.min()), float(depth.max()), float(np.degrees(2 * np.arctan(slope)))


@pytest.mark.slow
def test_their_bounds_fitted_light_is_estimated_from_their_visibility(world):
    near, far, fov = bounds_fitted_frustum(world["scene"])
    light = dict(SCENE["light"], near=near, far=far, fov_y_deg=fov)
    their_scene = sl.scene_from_dict(dict(SCENE, light=light))
    # A bias in window depth: the same bias is another world distance with another near/far.
    their_vis = sl.visibility(sl.render_gbuffer(their_scene), sl.render_shadow_map(their_scene), "bias",
                              constant_bias=0.01, slope_bias=0.0)
    r = run(world, their_vis, technique="bias", overrides={"constant_bias": 0.01, "slope_bias": 0.0})
    assert not r.agree and r.causes[0]["cause"] == "light_camera", r.lines
    # The fov explains it alone (near/far hardly change this visibility); what is estimated is theirs.
    estimate = r.causes[0]["estimate"]
    assert estimate["fov_y_deg"] == pytest.approx(fov)
    assert estimate == pytest.approx({k: {"near": near, "far": far, "fov_y_deg": fov}[k] for k in estimate})
    assert r.causes[0]["fraction_if_fixed"] == 0.0


# ---------------------------------------------------------------------------------------
# compare --theirs


@pytest.mark.slow
def test_compare_puts_their_buffer_in_the_report(world, tmp_path):
    """Their buffer (shadowlab's own pcf, saved) is a row with the same metrics as the pcf
    row compare computes itself; a mask removes exactly its pixels from the row."""
    import imageio.v3 as iio

    vis = save(world, "their_pcf.npy", world["pcf"].astype(np.float32))
    common = ["compare", str(world["path"]), "--samples", "4", "--techniques", "hard,pcf", "--sweep", "none",
              "--no-progress", "--theirs", vis, "--theirs-reference", "soft"]
    out = tmp_path / "cmp"
    assert main(common + ["--out", str(out), "--name", "engine"]) == 0
    report = json.loads((out / "report.json").read_text())
    rows = {r["label"]: r for r in report["runs"]}
    assert rows["engine"]["technique"] == "theirs" and rows["engine"]["seconds"] is None
    for key in ("pixels", "acne", "leak", "mae", "edge_mae", "penumbra_mae"):
        assert rows["engine"]["metrics"][key] == rows["pcf"]["metrics"][key], key
    assert rows["engine"]["contact_gap"] == rows["pcf"]["contact_gap"]
    md = (out / "report.md").read_text()
    assert "| engine | soft |" in md
    sheet = iio.imread(out / "contact_sheet.png")
    # The mask: the top 16 rows undefined; the row measures the others only.
    mask = np.ones(world["pcf"].shape, np.uint8)
    mask[:16] = 0
    m = save(world, "mask.npy", mask)
    out2 = tmp_path / "cmp_mask"
    assert main(common + ["--out", str(out2), "--mask", m]) == 0
    rep2 = json.loads((out2 / "report.json").read_text())
    row = next(r for r in rep2["runs"] if r["label"] == "theirs")
    pcf = next(r for r in rep2["runs"] if r["label"] == "pcf")
    valid, _ = valid_pixels(world["pcf"], world["pcf"], world["gb"], world["sm"])
    assert row["metrics"]["pixels"] == pcf["metrics"]["pixels"] - int(valid[:16].sum())
    assert row["theirs"]["excluded_pixels"] == 16 * mask.shape[1]
    assert sheet.shape == iio.imread(out2 / "contact_sheet.png").shape


def test_compare_theirs_bad_input(world, tmp_path, capsys):
    small = save(world, "cmp_small.npy", np.ones((5, 7)))
    vis = save(world, "cmp_vis.npy", world["pcf"])
    for args in (["--theirs", small], ["--theirs", vis, "--mask", small], ["--mask", small],
                 ["--theirs", vis, "--name", "pcf"], ["--theirs", vis, "--theirs-kind", "shaded"]):
        out = tmp_path / "never"
        status = main(["compare", str(world["path"]), "--out", str(out), "--samples", "1", "--techniques", "pcf",
                       "--sweep", "none", "--no-progress", *args])
        err = capsys.readouterr().err.strip()
        assert status == 2 and len(err.splitlines()) == 1 and not out.exists(), (args, err)


# ---------------------------------------------------------------------------------------
# From Python


def test_python_check_and_assert(world):
    scene = world["scene"]
    r = sl.check(scene, world["pcf"].astype(np.float32), technique="pcf", buffers=(world["sm"], world["gb"]))
    assert r.verdict == "agree" and r.fraction == 0.0 and r.excluded_pixels == 0 and r.causes == []
    flipped = world["pcf"][::-1]
    r = sl.check(scene, flipped, technique="pcf", buffers=(world["sm"], world["gb"]))
    assert r.verdict == "differ" and r.causes[0]["cause"] == "flipped_rows"
    assert sl.check(scene, flipped, technique="pcf", rows="bottom", buffers=(world["sm"], world["gb"])).agree
    with pytest.raises(AssertionError) as info:
        assert_shadows_match(scene, flipped, technique="pcf", buffers=(world["sm"], world["gb"]))
    assert str(info.value) == "\n".join(r.lines) and "flipped rows" in str(info.value)
    assert assert_shadows_match(world["path"], world["pcf"], technique="pcf").agree
    with pytest.raises(ShadowlabError):
        sl.check(scene, world["pcf"], technique="pcf", sideways=True)


def test_python_check_of_a_shaded_pair_with_a_mask(world):
    radiance = lambert(world)
    lit, unlit = srgb8(radiance * world["pcf"][..., None]), srgb8(radiance)
    hud = np.zeros(lit.shape[:2], bool)
    hud[50:60, 20:60] = True  # over the lit floor
    lit[hud] = (255, 0, 255)  # a HUD drawn over the lit image only
    kw = dict(kind="shaded", technique="pcf", unshadowed=unlit, buffers=(world["sm"], world["gb"]))
    assert not sl.check(world["scene"], lit, **kw).agree
    r = sl.check(world["scene"], lit, mask=~hud, **kw)
    assert r.agree and r.report["excluded_by"]["mask"] == int(hud.sum())
    # The same pair as files, as compare --theirs --theirs-kind shaded reads it: NaN where undefined.
    a, b = save(world, "hud_lit.npy", lit), save(world, "hud_unlit.npy", unlit)
    vis, info = their_visibility(world["scene"], a, kind="shaded", unshadowed=b, mask=~hud)
    defined = ~np.isnan(vis)
    assert info["excluded_pixels"] == int((~defined).sum()) and not defined[hud].any()
    assert np.abs(vis - world["pcf"])[defined].max() < 0.05


# ---------------------------------------------------------------------------------------
# Bad input: one line, exit 2, nothing written


def bad(world, tmp_path, capsys, *args):
    out = tmp_path / "never"
    status = main(["check", str(world["path"]), "--out", str(out), "--reference-samples", "0", *args])
    err = capsys.readouterr().err.strip()
    assert status == 2 and len(err.splitlines()) == 1 and not out.exists(), err
    return err


def test_bad_inputs(world, tmp_path, capsys):
    vis = save(world, "vis.npy", world["pcf"])
    small = save(world, "small.npy", np.ones((5, 7)))
    rgb = save(world, "rgb.npy", np.ones(world["pcf"].shape + (3,)))
    rgb_small = save(world, "rgb_small.npy", np.ones((4, 4, 3)))
    assert "--mask" in bad(world, tmp_path, capsys, "--theirs", vis, "--mask", small)
    assert "same size" in bad(world, tmp_path, capsys, "--kind", "shaded", "--theirs", rgb, "--unshadowed", rgb_small)
    assert "--unshadowed" in bad(world, tmp_path, capsys, "--kind", "shaded", "--theirs", rgb)
    assert "--encoding" in bad(world, tmp_path, capsys, "--kind", "shaded", "--theirs", rgb, "--unshadowed", rgb,
                               "--encoding", "rec709")
    assert "gamma" in bad(world, tmp_path, capsys, "--kind", "shaded", "--theirs", rgb, "--unshadowed", rgb,
                          "--encoding", "gamma=-1")
    assert "--samples" in bad(world, tmp_path, capsys, "--theirs", vis, "--samples", "3")
    assert "--resolve" in bad(world, tmp_path, capsys, "--theirs", vis, "--samples", "4", "--resolve", "sample=4")
    assert "--resolve" in bad(world, tmp_path, capsys, "--theirs", vis, "--samples", "4", "--resolve", "median")
    assert "--samples" in bad(world, tmp_path, capsys, "--theirs", vis, "--kind", "shadow_map", "--samples", "4")
    for name, text, expect in [("nojson.json", "{not json", "invalid JSON"),
                               ("key.json", '{"type": "spot", "fovy": 40}', "unknown key"),
                               ("type.json", '{"type": "point", "near": 1, "far": 9}', "spot"),
                               ("nf.json", '{"type": "spot", "near": 9, "far": 1}', "far"),
                               ("half.json", '{"view": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}', "projection"),
                               ("ortho.json", json.dumps({"view_from_world": np.eye(4).tolist(),
                                                          "clip_from_view": np.eye(4).tolist()}), "gluPerspective")]:
        f = tmp_path / name
        f.write_text(text)
        err = bad(world, tmp_path, capsys, "--theirs", vis, "--their-light", str(f))
        assert name in err and expect in err, err
    assert "not found" in bad(world, tmp_path, capsys, "--theirs", vis, "--their-light", str(tmp_path / "none.json"))
