"""shadowlab.measure.metrics and shadowlab.measure.masks on synthetic inputs whose answers are known
by construction."""
from __future__ import annotations

import math

import numpy as np
import pytest

from shadowlab.measure import masks, metrics
from shadowlab.core.buffers import GBuffer, render_shadow_map
from shadowlab.core.scene import scene_from_dict

H, W = 40, 60
DX = 0.05            # world spacing of the synthetic floor grid (world units per pixel)
LIGHT_HEIGHT = 5.0   # height of the test lights above the floor
SPOT_FOV = 40.0      # spot light field of view (degrees)
MAP_RES = 64         # shadow-map resolution of the test lights


def floor_gbuffer(h=H, w=W, dx=DX, x0=0.0, z0=0.0, normals=None):
    """A G-buffer whose pixel (row, col) is the floor point (x0 + col dx, 0, z0 + row dx), normal +Y."""
    cols, rows = np.meshgrid(np.arange(w), np.arange(h))
    pos = np.stack([x0 + cols * dx, np.zeros_like(cols, dtype=float), z0 + rows * dx], axis=-1).astype(np.float32)
    n = np.broadcast_to(np.array([0, 1, 0], np.float32), pos.shape).copy() if normals is None else normals
    return GBuffer(position=pos, normal=n.astype(np.float32), geometric_normal=n.astype(np.float32),
                   albedo=np.ones((h, w, 3), np.float32), depth=np.full((h, w), 0.5, np.float32),
                   linear_depth=np.full((h, w), 5.0, np.float32), triangle_id=np.zeros((h, w), np.int32),
                   mesh_id=np.zeros((h, w), np.int32), mask=np.ones((h, w), bool), eye=np.array([0.0, 5.0, 5.0]),
                   view_from_world=np.eye(4), clip_from_view=np.eye(4))


def light_scene(light):
    return scene_from_dict({"camera": {"eye": [0, 3, 6], "target": [0, 0, 0], "width": 8, "height": 8},
                            "light": light, "meshes": [{"primitive": "plane", "size": 40}]})


SPOT_DOWN = {"type": "spot", "position": [0, LIGHT_HEIGHT, 0], "target": [0, 0, 0], "up": [0, 0, -1],
             "fov_y_deg": SPOT_FOV, "near": 1.0, "far": 20.0, "resolution": MAP_RES}
DIRECTIONAL_DOWN = {"type": "directional", "position": [0, LIGHT_HEIGHT, 0], "target": [0, 0, 0], "up": [0, 0, -1],
                    "half_extent": 50.0, "near": 1.0, "far": 20.0, "resolution": MAP_RES}


def test_acne_leak_and_errors_exact():
    gb = floor_gbuffer()
    ref = np.zeros((H, W))
    ref[:, : W // 2] = 1.0                      # left half truly lit, right half truly shadowed
    vis = ref.copy()
    acne_px = [(3, 4), (10, 11), (20, 2)]       # lit pixels the technique darkens (0.2)
    leak_px = [(5, 40), (30, 50)]               # shadowed pixels it lights (0.9)
    for r, c in acne_px:
        vis[r, c] = 0.2
    for r, c in leak_px:
        vis[r, c] = 0.9
    vis[0, 1] = 0.6                             # lit pixel dimmed but not darkened: not acne
    gb.mask[39, 0] = False                      # background: ignored even though it is wrong
    vis[39, 0] = 0.0
    m = metrics.compare(vis, ref, gb)
    n_lit, n_shadow = H * W // 2 - 1, H * W // 2
    assert m["pixels"] == H * W - 1
    assert m["acne"] == pytest.approx(len(acne_px) / n_lit, abs=1e-15)
    assert m["leak"] == pytest.approx(len(leak_px) / n_shadow, abs=1e-15)
    sq = 3 * 0.8 ** 2 + 2 * 0.9 ** 2 + 0.4 ** 2
    assert m["mae"] == pytest.approx((3 * 0.8 + 2 * 0.9 + 0.4) / (H * W - 1))
    assert m["rmse"] == pytest.approx(math.sqrt(sq / (H * W - 1)))
    assert m["penumbra_pixels"] == 0 and m["penumbra_mae"] is None


def test_penumbra_and_edge_band():
    gb = floor_gbuffer()
    ref = np.zeros((H, W))
    ref[:, :20] = 1.0
    ref[:, 20:24] = 0.25                        # a 4-column true penumbra
    vis = ref.copy()
    vis[:, 20:24] = 0.5                         # technique error 0.25 in the penumbra
    vis[:, 55] = 0.3                            # an error far from any boundary (shadowed side, not leak)
    m = metrics.compare(vis, ref, gb, edge_band_px=1)
    assert m["penumbra_pixels"] == 4 * H
    assert m["penumbra_mae"] == pytest.approx(0.25)
    # The binarised reference flips between columns 19 and 20; the band is columns 18..21.
    assert m["edge_pixels"] == 4 * H
    assert m["edge_mae"] == pytest.approx(0.25 * 2 / 4)  # columns 20, 21 in error, 18, 19 exact
    # vis 0.5 is a "lit" decision, ref 0.25 a "shadowed" one: columns 20, 21 of the band flip.
    assert m["edge_misclassified"] == pytest.approx(0.5)
    assert m["leak"] == 0.0                     # 0.3 < 0.5 stays a shadow decision


def test_edge_misclassification_counts_binary_flips():
    gb = floor_gbuffer()
    ref = np.zeros((H, W))
    ref[:, :30] = 1.0
    vis = ref.copy()
    vis[:, 30] = 1.0                            # shadow edge one pixel late
    m = metrics.compare(vis, ref, gb, edge_band_px=2)
    assert m["edge_pixels"] == 6 * H            # columns 27..32 around the 29|30 boundary
    assert m["edge_misclassified"] == pytest.approx(1 / 6)
    assert m["leak"] == pytest.approx(1 / 30)


def test_in_light_frustum_matches_spot_cone():
    scene = light_scene(SPOT_DOWN)
    sm = render_shadow_map(scene)
    gb = floor_gbuffer(h=81, w=81, dx=0.1, x0=-4.0, z0=-4.0)
    inside = masks.in_light_frustum(gb, sm)
    half = LIGHT_HEIGHT * math.tan(math.radians(SPOT_FOV / 2))
    x, z = gb.position[..., 0].astype(float), gb.position[..., 2].astype(float)
    expected = (np.abs(x) < half) & (np.abs(z) < half)
    boundary = (np.abs(np.abs(x) - half) < 1e-6) | (np.abs(np.abs(z) - half) < 1e-6)
    assert expected.sum() > 100 and (~expected).sum() > 100
    assert np.array_equal(inside[~boundary], expected[~boundary])


def test_in_light_frustum_depth_range():
    light = dict(DIRECTIONAL_DOWN, far=LIGHT_HEIGHT - 1.0)   # the floor lies beyond the far plane
    sm = render_shadow_map(light_scene(light))
    assert not masks.in_light_frustum(floor_gbuffer(), sm).any()
    sm = render_shadow_map(light_scene(DIRECTIONAL_DOWN))
    assert masks.in_light_frustum(floor_gbuffer(), sm).all()


def test_excluded_pixels_do_not_count():
    """Outside the spot frustum a technique says lit; the reference may say shadowed: not a leak."""
    sm = render_shadow_map(light_scene(SPOT_DOWN))
    gb = floor_gbuffer(h=81, w=81, dx=0.1, x0=-4.0, z0=-4.0)
    inside = masks.in_light_frustum(gb, sm)
    ref = np.where(inside, 1.0, 0.0)
    vis = np.ones_like(ref)
    m = metrics.compare(vis, ref, gb, sm)
    assert m["pixels"] == inside.sum() and m["leak"] is None and m["acne"] == 0.0


def test_acne_by_ndotl_bins():
    """Directional light from +Y; normals tilted per column so n.l = cos(tilt) is known."""
    sm = render_shadow_map(light_scene(DIRECTIONAL_DOWN))
    ndl_cols = np.linspace(0.05, 0.95, W)       # target n.l of each column
    theta = np.arccos(ndl_cols)
    n = np.stack([np.sin(theta), np.cos(theta), np.zeros(W)], axis=-1)
    gb = floor_gbuffer(normals=np.broadcast_to(n, (H, W, 3)).copy())
    ref = np.ones((H, W))
    vis = np.ones((H, W))
    grazing = ndl_cols <= 0.1
    vis[:, grazing] = 0.0                       # acne only at grazing angles
    m = metrics.compare(vis, ref, gb, sm, ndotl_bins=(0.0, 0.1, 0.5, 1.0))
    bins = m["acne_by_ndotl"]
    assert [b["acne"] for b in bins] == [1.0, 0.0, 0.0]
    assert bins[0]["lit_pixels"] == grazing.sum() * H
    assert m["acne"] == pytest.approx(grazing.mean())
    # Facing away from the light: excluded by default, counted with facing_only=False.
    gb.geometric_normal[:, :5] *= -1
    assert metrics.compare(vis, ref, gb, sm)["pixels"] == H * (W - 5)
    assert metrics.compare(vis, ref, gb, sm, facing_only=False)["pixels"] == H * W


def test_transition_width_of_linear_ramp():
    width = 1.0                                 # world width of the ramp
    dx = 0.01
    gb = floor_gbuffer(h=3, w=400, dx=dx)
    x = gb.position[1, :, 0].astype(float)
    ramp = np.clip((x - 1.5) / width, 0.0, 1.0)
    img = np.broadcast_to(ramp, (3, 400)).copy()
    line = ((1, 0), (1, 399))
    d, v, _ = metrics.profile(img, gb, line)
    assert d[-1] == pytest.approx(399 * dx, rel=1e-5)
    # A linear ramp goes from 10% to 90% over 80% of its width.
    assert metrics.transition_width(d, v) == pytest.approx(0.8 * width, abs=dx)
    # Same from the other side (a falling profile).
    assert metrics.transition_width(*metrics.profile(1 - img, gb, line)[:2]) == pytest.approx(0.8 * width, abs=dx)
    hard = (x >= 2.0).astype(float)
    assert metrics.transition_width(d, np.broadcast_to(hard, (3, 400))[1]) <= dx + 1e-9
    assert metrics.transition_width(d, np.full(400, 0.5)) is None
    m = metrics.compare(img, img, gb, line=line)
    assert m["penumbra_width"] == m["reference_penumbra_width"] == pytest.approx(0.8 * width, abs=dx)


def test_auto_profile_line_crosses_the_edge():
    gb = floor_gbuffer(h=60, w=80)
    x = gb.position[..., 0].astype(float)
    ref = np.clip((x - 2.0) / 0.5, 0.0, 1.0)   # a vertical soft edge at x = 2..2.5
    line = metrics.auto_profile_line(ref, gb)
    assert line is not None
    (r0, c0), (r1, c1) = line
    assert abs(r1 - r0) < 1e-6                  # perpendicular to the edge: along a row
    d, v, _ = metrics.profile(ref, gb, line)
    assert v.min() <= 0.1 and v.max() >= 0.9


@pytest.mark.parametrize("tech_start", [0.8, 0.5])
def test_contact_gap_synthetic(tech_start):
    """Reference shadow from s = 0.5, technique's from ``tech_start``: gap = difference."""
    bin_size = 0.02
    gb = floor_gbuffer(h=20, w=200, dx=0.01, z0=-0.1)
    x = gb.position[..., 0].astype(float)
    ref = np.where(x >= 0.5, 0.0, 1.0)
    vis = np.where(x >= tech_start, 0.0, 1.0)
    g = metrics.contact_gap(vis, ref, gb, origin=[0, 0, 0], direction=[1, 0.3, 0], strip_half_width=0.05,
                            max_distance=1.9, bin_size=bin_size, foot_s=0.45)
    assert g["direction"] == pytest.approx([1, 0, 0])  # projected on the floor
    assert g["reference_start"] == pytest.approx(0.5, abs=bin_size)
    assert g["gap_world"] == pytest.approx(tech_start - 0.5, abs=bin_size)
    assert g["foot_visible"] is True
    never = metrics.contact_gap(np.ones_like(ref), ref, gb, origin=[0, 0, 0], direction=[1, 0, 0],
                                strip_half_width=0.05, max_distance=1.9, bin_size=bin_size)
    assert never["never_shadowed"] and never["gap_world"] is None


def test_contact_gap_in_texels():
    sm = render_shadow_map(light_scene(DIRECTIONAL_DOWN))
    gb = floor_gbuffer(h=20, w=200, dx=0.01)
    x = gb.position[..., 0].astype(float)
    ref = np.where(x >= 0.5, 0.0, 1.0)
    vis = np.where(x >= 1.0, 0.0, 1.0)
    g = metrics.contact_gap(vis, ref, gb, origin=[0, 0, 0.1], direction=[1, 0, 0], strip_half_width=0.05,
                            max_distance=1.9, bin_size=0.01, sm=sm)
    texel = 2 * DIRECTIONAL_DOWN["half_extent"] / MAP_RES
    assert metrics.texel_world_at(sm, [0, 0, 0]) == pytest.approx(texel)
    assert g["gap_texels"] == pytest.approx(g["gap_world"] / texel)


def test_hull_exit():
    square = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1], [0, 0]], float)
    assert metrics._hull_exit(square) == pytest.approx(1.0)
    diamond = np.array([[0, -1], [2, 0], [0, 1], [-2, 0]], float)
    assert metrics._hull_exit(diamond) == pytest.approx(2.0)


def test_auto_profile_line_stays_inside_the_pixel_centres():
    """A candidate line ending between the last pixel centre and the image border (row 179.8
    of 180) is skipped: every line auto_profile_line returns passes check_line."""
    import json
    from pathlib import Path

    from shadowlab.core.buffers import render_gbuffer
    from shadowlab.measure.reference import reference_visibility

    path = Path(__file__).resolve().parents[1] / "examples" / "cascades.json"
    doc = json.loads(path.read_text())
    doc["camera"].update(width=320, height=180)
    doc["light"]["resolution"] = 256
    scene = scene_from_dict(doc)
    gb = render_gbuffer(scene)
    ref = reference_visibility(scene, gb, samples=4)
    line = metrics.auto_profile_line(ref, gb)
    assert line is not None
    assert metrics.check_line(line, ref.shape) == line
