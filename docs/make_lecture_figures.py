#!/usr/bin/env python
"""Reproduce the shadow-mapping lecture's claims with measured figures (docs/lecture.md).

Usage::

    python docs/make_lecture_figures.py docs/figures          # all figures + numbers.json
    python docs/make_lecture_figures.py /tmp/fig --quick      # smaller images, for a smoke test

Every experiment renders with shadowlab and measures against the ray-traced reference
(shadowlab.measure.reference, shadowlab.measure.metrics); the numbers quoted in docs/lecture.md are the
ones this script prints and writes to ``numbers.json`` in the output folder. The scenes are
examples/demo.json (a box, a pillar and a floating sphere on a floor under a 0.6-wide spot
light), variants of it built below, and synthetic probe lines for the closed-form PCSS test.
Deterministic: the reference's jitter is seeded, the techniques are deterministic.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from shadowlab.measure import masks, metrics  # noqa: E402
from shadowlab.core.buffers import GBuffer, render_gbuffer, render_shadow_map  # noqa: E402
from shadowlab.core.files import prepare_out_dir, save_json  # noqa: E402
from shadowlab.measure.raytrace import RayCaster  # noqa: E402
from shadowlab.measure.plots import pyplot, save_figure  # noqa: E402
from shadowlab.measure.reference import reference_visibility  # noqa: E402
from shadowlab.measure.refshading import approximation_summary, reference_shading  # noqa: E402
from shadowlab.core.scene import scene_from_dict  # noqa: E402
from shadowlab.core.shading import shade, to_srgb8  # noqa: E402
from shadowlab.core.techniques import visibility  # noqa: E402

# Image size, shadow-map resolution and soft-reference samples of the experiments.
FULL = dict(width=640, height=360, resolution=1024, samples=256)
QUICK = dict(width=240, height=135, resolution=512, samples=16)
#: Constant biases (window depth) of the acne-vs-orientation study (slope bias 0).
ACNE_BIASES = (0.0, 1e-4, 3e-4, 1e-3)
#: n.l bins of the acne study (0 = grazing).
ACNE_BINS = (0.0, 0.1, 0.2, 0.35, 0.5, 0.75, 1.0)
#: Constant-bias sweep and slope-scaled ('tan' mode) sweep of the bias trade-off.
CONSTANT_SWEEP = (0.0, 1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 2e-2, 3e-2, 5e-2)
SLOPE_SWEEP = (0.0, 1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2, 1e-1, 3e-1)
SLOPE_CONSTANT = 2e-4       # the small constant part of the slope-scaled bias
MAX_BIAS = 0.05             # clamp raised so the sweeps are not cut off at the default 0.01
ACNE_FREE = 1e-3            # "acne removed" = acne below 0.1 % of the truly lit pixels
#: PCF antialiasing study: a coarse map makes the texel staircase visible.
PCF_MAP = 512
PCF_SIZES = (1, 3, 5, 7)
#: PCSS penumbra study: light height and size, occluder heights (world units).
PCSS_LIGHT_HEIGHT = 4.0
PCSS_LIGHT_SIZE = 0.5
PCSS_OCCLUDER_HEIGHTS = (0.25, 0.5, 1.0, 1.5, 2.0, 2.5)
PCSS_PROBE_HALF = 2.0       # probe line x in [-half, half]
PCSS_PROBE_POINTS = 801
#: Fraction of a linear ramp between its 10% and 90% levels.
RAMP_10_90 = 0.8
#: Depth-space study: biases of the two consistent comparisons.
WINDOW_BIAS = 5e-4          # window depth
LINEAR_BIAS = 0.02          # world units
#: Approximation study: light sizes (world units), Blinn-Phong shininess, occluder height
#: and the eye (chosen so the floor's highlight lies in the penumbra under the edge).
APPROX_LIGHT_SIZES = (0.1, 0.5, 1.0, 2.0)
APPROX_SHININESS = 64.0
APPROX_OCCLUDER_HEIGHT = 2.0
APPROX_EYE = (2.0, 4.5, 3.0)


def demo_dict(cfg):
    from shadowlab.demo import demo_scene_dict

    return demo_scene_dict(width=cfg["width"], height=cfg["height"], resolution=cfg["resolution"])


def build(d, name):
    return scene_from_dict(d, source=name, base_dir=ROOT / "examples")


FIG_DPI = 110  # the docs' figures are a little sharper than the reports'


def save_fig(fig, path):
    save_figure(fig, path, dpi=FIG_DPI)


class Bench:
    """One scene's passes and references, shared by the experiments on it."""

    def __init__(self, scene, samples):
        self.scene = scene
        self.sm = render_shadow_map(scene)
        self.gb = render_gbuffer(scene)
        self.caster = RayCaster(scene.triangles())
        self.stats = {}
        self.hard = reference_visibility(scene, self.gb, samples=1, caster=self.caster)
        self.soft = reference_visibility(scene, self.gb, samples=samples, caster=self.caster, stats=self.stats)
        self.contact, self.contact_note = metrics.contact_setup(scene, self.gb)

    def measure(self, technique, ref="hard", **params):
        vis = visibility(self.gb, self.sm, technique, **params)
        reference = self.hard if ref == "hard" else self.soft
        m = metrics.compare(vis, reference, self.gb, self.sm, ndotl_bins=ACNE_BINS)
        gap = metrics.contact_gap(vis, reference, self.gb, sm=self.sm, **self.contact) if self.contact else {}
        m["gap_world"] = gap.get("gap_world")
        m["gap_texels"] = gap.get("gap_texels")
        return vis, m


# ---------------------------------------------------------------------------------------


def exp_acne(bench, out, numbers):
    """Acne is worst at grazing angles: acne per n.l bin for small constant biases."""
    rows = {}
    for b in ACNE_BIASES:
        _, m = bench.measure("bias", constant_bias=b, slope_bias=0.0)
        rows[f"{b:g}"] = m["acne_by_ndotl"]
    p = pyplot()
    fig, ax = p.subplots(figsize=(7.5, 4.2))
    centres = np.arange(len(ACNE_BINS) - 1)
    width = 0.8 / len(rows)
    for i, (b, bins) in enumerate(rows.items()):
        ax.bar(centres + (i - len(rows) / 2 + 0.5) * width, [100 * (x["acne"] or 0) for x in bins], width,
               label=f"constant bias {b}")
    ax.set_xticks(centres, [f"{lo:g}–{hi:g}" for lo, hi in zip(ACNE_BINS[:-1], ACNE_BINS[1:])])
    ax.set_xlabel("geometric n·l of the lit surface (0 = grazing light)")
    ax.set_ylabel("acne: % of truly lit pixels darkened")
    ax.set_title("Acne against surface orientation (demo scene, hard shadow test)")
    ax.legend(fontsize=8)
    ax.grid(True, axis="y", alpha=0.3)
    fig.tight_layout()
    save_fig(fig, out / "acne_vs_ndotl.png")
    p.close(fig)
    numbers["acne_vs_ndotl"] = {b: [{"bin": f"{x['ndotl_lo']:g}-{x['ndotl_hi']:g}", "lit_pixels": x["lit_pixels"],
                                     "acne": x["acne"]} for x in bins] for b, bins in rows.items()}


def exp_bias(bench, out, numbers):
    """Constant vs slope-scaled bias: acne and the contact gap against the bias."""
    curves = {}
    for name, values, fixed, key in (
            ("constant", CONSTANT_SWEEP, dict(slope_bias=0.0), "constant_bias"),
            ("slope-scaled (tan)", SLOPE_SWEEP, dict(constant_bias=SLOPE_CONSTANT, slope_mode="tan"), "slope_bias")):
        pts = []
        for v in values:
            _, m = bench.measure("bias", max_bias=MAX_BIAS, **fixed, **{key: v})
            pts.append({"value": v, "acne": m["acne"], "leak": m["leak"], "gap_world": m["gap_world"],
                        "gap_texels": m["gap_texels"], "acne_grazing": m["acne_by_ndotl"][0]["acne"]})
        curves[name] = {"key": key, "fixed": fixed, "points": pts}
    p = pyplot()
    fig, axes = p.subplots(1, 2, figsize=(12, 4.3))
    for ax, (name, c) in zip(axes, curves.items()):
        x = [pt["value"] for pt in c["points"]]
        ax.plot(x, [100 * pt["acne"] for pt in c["points"]], "o-", color="tab:blue", label="acne %")
        ax.plot(x, [100 * pt["leak"] for pt in c["points"]], "s-", color="tab:red", label="leak %")
        ax.set_xscale("symlog", linthresh=1e-4)
        ax.set_xlabel(f"{c['key']} (window depth)" + (f", constant {SLOPE_CONSTANT:g}" if "slope" in name else ""))
        ax.set_ylabel("% of pixels")
        ax.grid(True, alpha=0.3)
        ax2 = ax.twinx()
        ax2.plot(x, [np.nan if pt["gap_world"] is None else pt["gap_world"] for pt in c["points"]], "^--",
                 color="tab:green", label="contact gap")
        ax2.set_ylabel("contact gap at the pillar's foot (world units)", color="tab:green")
        ax.legend(loc="upper left", fontsize=8)
        ax2.legend(loc="upper center", fontsize=8)
        ax.set_title(f"{name} bias: acne vs peter-panning")
    fig.tight_layout()
    save_fig(fig, out / "bias_tradeoff.png")
    p.close(fig)
    summary = {}
    for name, c in curves.items():
        free = [pt for pt in c["points"] if pt["acne"] is not None and pt["acne"] < ACNE_FREE]
        summary[name] = free[0] if free else None
    numbers["bias_tradeoff"] = {"curves": curves, "first_acne_free": summary, "contact": bench.contact_note}


def awning_dict(cfg):
    """The demo scene plus an open caster: a single-sided floating quad (an 'awning')."""
    d = demo_dict(cfg)
    d["meshes"].append({"name": "awning", "primitive": "plane", "size": [1.4, 1.0], "albedo": 0.6,
                        "transform": {"translate": [1.2, 1.3, 2.6]}})
    return d


def exp_second_depth(cfg, bench, out, numbers):
    """Second-depth shadow maps: watertight casters vs open ones."""
    open_bench = Bench(build(awning_dict(cfg), "demo+awning"), cfg["samples"])
    rows = {}
    images = []
    for scene_name, b in (("demo (watertight casters)", bench), ("demo + open awning", open_bench)):
        for label, tech, params in (("hard", "hard", {}), ("bias (defaults)", "bias", {}),
                                    ("second_depth midpoint", "second_depth", {"variant": "midpoint"}),
                                    ("second_depth second", "second_depth", {"variant": "second"})):
            vis, m = b.measure(tech, **params)
            rows[f"{scene_name} / {label}"] = {"acne": m["acne"], "leak": m["leak"], "mae": m["mae"],
                                              "open_casters": list(b.sm.open_casters)}
            if tech == "second_depth":
                images.append((f"{scene_name}\n{label}: acne {100 * m['acne']:.2f}% leak {100 * m['leak']:.2f}%",
                               b, vis))
    p = pyplot()
    fig, axes = p.subplots(2, 2, figsize=(11, 6.8))
    for ax, (title, b, vis) in zip(axes.ravel(), images):
        valid, _ = masks.valid_pixels(vis, b.hard, b.gb, b.sm)
        err = np.where(valid, vis - b.hard, np.nan)
        ax.imshow(to_srgb8(shade(b.scene, b.gb, vis)))
        ax.imshow(np.ma.masked_where(~np.isfinite(err) | (err == 0), err), cmap="RdBu_r", vmin=-1, vmax=1, alpha=0.8)
        ax.set_title(title, fontsize=9)
        ax.axis("off")
    fig.suptitle("second-depth shadow maps (overlay: vis − hard reference; red = leak, blue = acne)", fontsize=10)
    fig.tight_layout()
    save_fig(fig, out / "second_depth.png")
    p.close(fig)
    numbers["second_depth"] = rows


def exp_pcf(cfg, out, numbers):
    """PCF antialiases edges: edge-band error on a coarse map, hard test vs PCF kernels."""
    scene = build(demo_dict(dict(cfg, resolution=PCF_MAP)), "demo, 512 map")
    b = Bench(scene, cfg["samples"])
    rows = {}
    crops = []
    for label, tech, params in ([("bias (no filter)", "bias", {})]
                                + [(f"pcf box {s}x{s}", "pcf", {"size": s}) for s in PCF_SIZES[1:]]
                                + [("pcf bilinear 2x2", "pcf", {"kernel": "bilinear"})]):
        vis = visibility(b.gb, b.sm, tech, **params)
        mh = metrics.compare(vis, b.hard, b.gb, b.sm)
        ms = metrics.compare(vis, b.soft, b.gb, b.sm)
        rows[label] = {"edge_mae_vs_hard": mh["edge_mae"], "edge_misclassified_vs_hard": mh["edge_misclassified"],
                       "edge_mae_vs_soft": ms["edge_mae"], "mae_vs_soft": ms["mae"]}
        crops.append((label, vis))
    # Crop around the sphere's shadow edge (the line auto-picked on the soft reference).
    line = metrics.auto_profile_line(b.soft, b.gb)
    (r0, c0), (r1, c1) = line
    rc, cc = int((r0 + r1) / 2), int((c0 + c1) / 2)
    half = max(12, cfg["height"] // 12)
    sl = (slice(max(rc - half, 0), rc + half), slice(max(cc - 2 * half, 0), cc + 2 * half))
    p = pyplot()
    fig, axes = p.subplots(1, len(crops) + 1, figsize=(3.0 * (len(crops) + 1), 2.6))
    for ax, (label, vis) in zip(axes, [("soft reference", b.soft)] + crops):
        ax.imshow(vis[sl], cmap="gray", vmin=0, vmax=1, interpolation="nearest")
        extra = "" if label == "soft reference" else f"\nedge MAE {rows[label]['edge_mae_vs_soft']:.3f}"
        ax.set_title(label + extra, fontsize=9)
        ax.axis("off")
    fig.suptitle(f"shadow edge, {PCF_MAP}² map, {cfg['width']}x{cfg['height']} image (nearest-neighbour zoom)",
                 fontsize=10)
    fig.tight_layout()
    save_fig(fig, out / "pcf_edges.png")
    p.close(fig)
    numbers["pcf_edges"] = rows


def probe_gbuffer(xs):
    """A 1 x N G-buffer of floor points (x, 0, 0) with normal +Y, seen from above."""
    n = len(xs)
    pos = np.stack([xs, np.zeros(n), np.zeros(n)], axis=-1)[None].astype(np.float32)
    nrm = np.broadcast_to(np.array([0, 1, 0], np.float32), pos.shape).copy()
    return GBuffer(position=pos, normal=nrm, geometric_normal=nrm.copy(), albedo=np.ones_like(pos),
                   depth=np.full((1, n), 0.5, np.float32), linear_depth=np.full((1, n), 3.0, np.float32),
                   triangle_id=np.zeros((1, n), np.int32), mesh_id=np.zeros((1, n), np.int32),
                   mask=np.ones((1, n), bool), eye=np.array([0.0, 3.0, 3.0]), view_from_world=np.eye(4),
                   clip_from_view=np.eye(4))


def exp_pcss(cfg, out, numbers):
    """PCSS penumbra width against the similar-triangles prediction (closed form)."""
    xs = np.linspace(-PCSS_PROBE_HALF, PCSS_PROBE_HALF, PCSS_PROBE_POINTS)
    gb = probe_gbuffer(xs)
    rows = []
    profiles = []
    for hb in PCSS_OCCLUDER_HEIGHTS:
        d = {"camera": {"eye": [0, 3, 3], "target": [0, 0, 0], "width": 8, "height": 8},
             "light": {"type": "spot", "position": [0, PCSS_LIGHT_HEIGHT, 0], "target": [0, 0, 0], "up": [0, 0, -1],
                       "fov_y_deg": 70, "near": 0.5, "far": 10, "resolution": cfg["resolution"],
                       "size": PCSS_LIGHT_SIZE},
             "meshes": [{"name": "floor", "primitive": "plane", "size": 8},
                        {"name": "occluder", "primitive": "plane", "size": [4, 4],
                         "transform": {"translate": [-2.0, hb, 0.0]}}]}
        scene = build(d, f"pcss h={hb}")
        sm = render_shadow_map(scene)
        ref = reference_visibility(scene, gb, samples=cfg["samples"])[0]
        vis = visibility(gb, sm, "pcss", blocker_samples=16, filter_samples=16)[0]  # NVIDIA's 16 + 16
        d_r, d_b = PCSS_LIGHT_HEIGHT, PCSS_LIGHT_HEIGHT - hb
        predicted = PCSS_LIGHT_SIZE * (d_r - d_b) / d_b
        rows.append({"occluder_height": hb, "d_blocker": d_b, "d_receiver": d_r, "predicted_width": predicted,
                     "predicted_10_90": RAMP_10_90 * predicted,
                     "reference_10_90": metrics.transition_width(xs, ref),
                     "pcss_10_90": metrics.transition_width(xs, vis)})
        profiles.append((hb, ref, vis))
    p = pyplot()
    fig, axes = p.subplots(1, 2, figsize=(12, 4.3))
    ratio = [r["d_receiver"] / r["d_blocker"] - 1 for r in rows]
    axes[0].plot(ratio, [r["predicted_10_90"] for r in rows], "k-", lw=2, label="0.8 · s (d_r − d_b) / d_b")
    axes[0].plot(ratio, [r["reference_10_90"] for r in rows], "o", color="tab:blue", label="reference (ray traced)")
    axes[0].plot(ratio, [r["pcss_10_90"] for r in rows], "s", color="tab:orange", label="PCSS")
    axes[0].set_xlabel("(d_receiver − d_blocker) / d_blocker")
    axes[0].set_ylabel("10%–90% penumbra width (world units)")
    axes[0].grid(True, alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[0].set_title(f"penumbra width, square light s = {PCSS_LIGHT_SIZE}")
    for hb, ref, vis in profiles[::2]:
        line, = axes[1].plot(xs, ref, lw=2, label=f"reference, occluder at {hb}")
        axes[1].plot(xs, vis, "--", color=line.get_color(), label=f"PCSS, occluder at {hb}")
    axes[1].set_xlim(-1.0, 1.0)
    axes[1].set_xlabel("x on the floor (world units); occluder edge above x = 0")
    axes[1].set_ylabel("visibility")
    axes[1].grid(True, alpha=0.3)
    axes[1].legend(fontsize=7)
    axes[1].set_title("profiles across the edge")
    fig.tight_layout()
    save_fig(fig, out / "pcss_penumbra.png")
    p.close(fig)
    numbers["pcss_penumbra"] = rows


def exp_depth_space(bench, out, numbers):
    """Depths must be compared in one space: window vs window, linear vs linear, and the two mixes."""
    gb, sm = bench.gb, bench.sm
    ls = masks.light_space(gb, sm)
    res = sm.resolution
    inside = masks.in_light_frustum(gb, sm)
    r = np.clip(ls["v"].astype(int), 0, res - 1)
    c = np.clip(ls["u"].astype(int), 0, res - 1)
    stored_w = sm.depth[0][r, c].astype(np.float64)
    stored_l = sm.linear_depth[0][r, c].astype(np.float64)
    norm = lambda z: (z - sm.near) / (sm.far - sm.near)  # noqa: E731  linear depth -> [0, 1]
    recv_w, recv_l = ls["depth"], ls["linear_depth"]
    tests = {"window vs window (bias 5e-4)": recv_w - WINDOW_BIAS <= stored_w,
             "linear vs linear (bias 0.02)": recv_l - LINEAR_BIAS <= stored_l,
             "receiver linear (normalised) vs stored window": norm(recv_l) - WINDOW_BIAS <= stored_w,
             "receiver window vs stored linear (normalised)": recv_w - WINDOW_BIAS <= norm(stored_l)}
    rows = {}
    images = []
    for label, lit in tests.items():
        vis = np.where(inside, lit, True).astype(np.float32)
        vis[~gb.mask] = 1.0
        m = metrics.compare(vis, bench.hard, gb, sm)
        rows[label] = {"acne": m["acne"], "leak": m["leak"], "mae": m["mae"]}
        images.append((f"{label}\nacne {100 * m['acne']:.1f}%  leak {100 * m['leak']:.1f}%", vis))
    p = pyplot()
    fig, axes = p.subplots(1, 4, figsize=(16, 2.9))
    for ax, (title, vis) in zip(axes, images):
        ax.imshow(to_srgb8(shade(bench.scene, gb, vis)))
        ax.set_title(title, fontsize=8)
        ax.axis("off")
    fig.tight_layout()
    save_fig(fig, out / "depth_spaces.png")
    p.close(fig)
    numbers["depth_spaces"] = rows


def highlight_dict(cfg, size):
    """A floor under a square light straight above, half of it hidden by a raised half-plane
    (edge above x = 0), seen from where the floor's mirror highlight falls inside the penumbra."""
    return {"camera": {"eye": [APPROX_EYE[0], APPROX_EYE[1], APPROX_EYE[2]], "target": [0.0, 0.0, 0.0],
                       "fov_y_deg": 40, "width": cfg["width"] // 2, "height": cfg["height"] // 2},
            "light": {"type": "spot", "position": [0, PCSS_LIGHT_HEIGHT, 0], "target": [0, 0, 0], "up": [0, 0, -1],
                      "fov_y_deg": 100, "near": 0.5, "far": 10, "resolution": cfg["resolution"], "size": size},
            "meshes": [{"name": "floor", "primitive": "plane", "size": 8},
                       {"name": "half_plane", "primitive": "plane", "size": [4, 8],
                        "transform": {"translate": [-2.0, APPROX_OCCLUDER_HEIGHT, 0.0]}}]}


def exp_approximation(cfg, out, numbers):
    """Visibility inside the integral vs the split approximation, light size x BRDF."""
    rows = {}
    maps = {}
    for size in APPROX_LIGHT_SIZES:
        s = build(highlight_dict(cfg, size), f"highlight scene, light {size}")
        gb = render_gbuffer(s)
        for brdf in ("lambert", "blinn_phong"):
            res = reference_shading(s, gb, cfg["samples"], brdf=brdf, shininess=APPROX_SHININESS)
            rows[f"size {size:g} / {brdf}"] = approximation_summary(res, gb)
            maps[(size, brdf)] = res
    p = pyplot()
    picks = [(APPROX_LIGHT_SIZES[0], "lambert"), (APPROX_LIGHT_SIZES[-1], "lambert"),
             (APPROX_LIGHT_SIZES[0], "blinn_phong"), (APPROX_LIGHT_SIZES[-1], "blinn_phong")]
    fig, axes = p.subplots(2, 3, figsize=(15, 7.0), gridspec_kw={"width_ratios": [1, 1, 1.1]}, layout="constrained")
    for ax, key in zip([axes[0, 0], axes[0, 1], axes[1, 0], axes[1, 1]], picks):
        res = maps[key]
        rel = np.where(res["unshadowed"] > 0, res["error"] / np.maximum(res["unshadowed"], 1e-12), 0.0)
        im = ax.imshow(np.where(res["unshadowed"] > 0, rel, np.nan), cmap="RdBu_r", vmin=-0.5, vmax=0.5)
        summ = rows[f"size {key[0]:g} / {key[1]}"]
        ax.set_title(f"light {key[0]:g}, {key[1]}: penumbra mean |err| {100 * (summ['penumbra_mean_rel'] or 0):.1f}%",
                     fontsize=9)
        ax.axis("off")
    fig.colorbar(im, ax=[axes[0, 1], axes[1, 1]], shrink=0.7, label="(split − full) / unshadowed")
    for ax, stat, title in ((axes[0, 2], "penumbra_mean_rel", "mean |split − full| / unshadowed in the penumbra"),
                            (axes[1, 2], "relative_l1", "image: Σ|split − full| / Σ full")):
        for brdf, marker in (("lambert", "o-"), ("blinn_phong", "s-")):
            ax.plot(APPROX_LIGHT_SIZES, [100 * (rows[f"size {s:g} / {brdf}"][stat] or 0) for s in APPROX_LIGHT_SIZES],
                    marker, label=brdf + (f" (m = {APPROX_SHININESS:g})" if brdf != "lambert" else ""))
        ax.set_xlabel("light size (world units)")
        ax.set_ylabel("%")
        ax.set_title(title, fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("visibility inside the integral vs normalised visibility × unshadowed shading", fontsize=11)
    save_fig(fig, out / "approximation.png")
    p.close(fig)
    numbers["approximation"] = rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("out", help="folder for the figures and numbers.json (docs/figures for the docs page)")
    ap.add_argument("--quick", action="store_true", help="small images and few samples (smoke test)")
    args = ap.parse_args(argv)
    cfg = QUICK if args.quick else FULL
    out = prepare_out_dir(args.out)
    numbers = {"config": cfg}
    t0 = time.perf_counter()
    bench = Bench(build(demo_dict(cfg), "demo"), cfg["samples"])
    numbers["reference_rays_per_second"] = bench.stats["rays_per_second"]
    steps = [("acne vs n.l", lambda: exp_acne(bench, out, numbers)),
             ("bias trade-off", lambda: exp_bias(bench, out, numbers)),
             ("second depth", lambda: exp_second_depth(cfg, bench, out, numbers)),
             ("pcf edges", lambda: exp_pcf(cfg, out, numbers)),
             ("pcss penumbra", lambda: exp_pcss(cfg, out, numbers)),
             ("depth spaces", lambda: exp_depth_space(bench, out, numbers)),
             ("approximation", lambda: exp_approximation(cfg, out, numbers))]
    for name, step in steps:
        t = time.perf_counter()
        step()
        print(f"{name}: {time.perf_counter() - t:.1f} s", flush=True)
    numbers["seconds"] = time.perf_counter() - t0
    save_json(out / "numbers.json", numbers)
    print(json.dumps({k: v for k, v in numbers.items() if k != "bias_tradeoff"}, indent=1, default=str)[:20000])
    return 0


if __name__ == "__main__":
    sys.exit(main())
