#!/usr/bin/env python
"""Measure cascaded shadow maps against the ray-traced reference (docs/cascades.md).

Usage::

    python docs/make_cascade_figures.py docs/figures/cascades          # figures + numbers.json
    python docs/make_cascade_figures.py /tmp/cas --quick               # smaller images, a smoke test

The scene is examples/cascades.json (a 90-unit avenue of posts, rails and crates under a
directional light of 0.5 degrees). Each experiment renders it with one shadow map covering
everything the camera sees, and with 4 cascades at the same per-map resolution, and measures
both against the ray-traced reference (hard techniques against the one-ray reference, soft
ones against the area-light reference) on the same pixels: covered, facing the light, inside
the single map's box and covered by a cascade. It also draws the perspective-aliasing map of
both (camera pixels per texel, shadowlab.measure.aliasing) and measures the flicker of
stabilized and unstabilized cascades on a sideways dolly (shadowlab.measure.stability, the
path of ``shadowlab stability --dolly=0.05,0,0.000625 --frames 6 --size 480x270``). The
numbers quoted in docs/cascades.md are the ones this script prints and writes to
``numbers.json``. Deterministic (seeded reference).
"""
from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from shadowlab.core.buffers import render_gbuffer, render_shadow_map  # noqa: E402
from shadowlab.core.cascaded import CASCADE_COLOURS, cascade_picture, render_light, select_cascades  # noqa: E402
from shadowlab.core.files import prepare_out_dir, save_json  # noqa: E402
from shadowlab.core.scene import scene_from_dict  # noqa: E402
from shadowlab.core.shading import shade, to_srgb8  # noqa: E402
from shadowlab.core.techniques import visibility  # noqa: E402
from shadowlab.measure import camerapath, masks, metrics, stability  # noqa: E402
from shadowlab.measure.aliasing import aliasing_map, aliasing_picture, aliasing_summary  # noqa: E402
from shadowlab.measure.raytrace import RayCaster  # noqa: E402
from shadowlab.measure.plots import pyplot, save_figure  # noqa: E402
from shadowlab.measure.reference import reference_visibility  # noqa: E402

SCENE = ROOT / "examples" / "cascades.json"
FULL = dict(width=640, height=360, samples=64, resolutions=(512, 1024, 2048))
QUICK = dict(width=320, height=180, samples=16, resolutions=(512,))
#: The flicker study: image size, frames, the sideways step per frame (world units; exactly along
#: the camera's right axis, which is (16, 0, 0.2) normalised, so that ``shadowlab stability
#: --dolly=0.05,0,0.000625`` is the same path), soft-reference rays, techniques.
FLICKER_FULL = dict(width=480, height=270, frames=6, step=(0.05, 0.0, 0.000625), samples=16,
                    techniques=("bias", "pcf"))
FLICKER_QUICK = dict(width=240, height=135, frames=3, step=(0.05, 0.0, 0.000625), samples=4, techniques=("bias",))
#: Techniques of the study and their reference.
TECHNIQUES = {"bias": "hard", "pcf": "soft", "pcss": "soft", "vsm": "soft"}
#: Blend fractions of the seam study, and the half width of a seam band (fraction of the split distance).
BLENDS = (0.0, 0.2)
SEAM_BAND = 0.04


def load(cfg, resolution, **cascades):
    doc = json.loads(SCENE.read_text())
    doc["camera"].update(width=cfg["width"], height=cfg["height"])
    doc["light"]["resolution"] = resolution
    doc["light"]["cascades"].update(cascades)
    cascaded = scene_from_dict(doc, source=str(SCENE), base_dir=SCENE.parent)
    single_doc = copy.deepcopy(doc)
    del single_doc["light"]["cascades"]
    return cascaded, scene_from_dict(single_doc, source=str(SCENE), base_dir=SCENE.parent)


FIG_DPI = 110  # the docs' figures are a little sharper than the reports'


def save_fig(fig, path):
    save_figure(fig, path, dpi=FIG_DPI)


class Bench:
    """The passes and references of one resolution, single map and cascades."""

    def __init__(self, cfg, resolution, **cascades):
        self.scene, self.single_scene = load(cfg, resolution, **cascades)
        self.gb = render_gbuffer(self.scene)
        self.csm = render_light(self.scene)
        self.sm = render_shadow_map(self.single_scene)
        self.sm.scene_digest = None  # the same G-buffer serves both lights
        caster = RayCaster(self.scene.triangles())
        self.refs = {"hard": reference_visibility(self.scene, self.gb, samples=1, caster=caster),
                     "soft": reference_visibility(self.scene, self.gb, samples=cfg["samples"], caster=caster)}
        self.index = select_cascades(self.gb, self.csm).index
        # The common pixel set: in the single map's box and covered by a cascade.
        self.common = masks.in_light_frustum(self.gb, self.sm) & (self.index >= 0)

    def measure(self, vis, ref, where=None):
        sel = self.common if where is None else self.common & where
        gb = dataclasses.replace(self.gb, mask=sel)
        return metrics.compare(vis, self.refs[ref], gb, self.sm)


def exp_edge_error(cfg, out, numbers):
    """Edge error vs the reference: one map vs 4 cascades at the same per-map resolution."""
    table = {}
    per_cascade = {}
    for res in cfg["resolutions"]:
        t0 = time.perf_counter()
        b = Bench(cfg, res)
        row = {}
        for tech, ref in TECHNIQUES.items():
            vs = visibility(b.gb, b.sm, tech)
            vc = visibility(b.gb, b.csm, tech)
            ms, mc = b.measure(vs, ref), b.measure(vc, ref)
            row[tech] = {"single": {k: ms[k] for k in ("edge_mae", "edge_misclassified", "mae", "edge_pixels")},
                         "cascades": {k: mc[k] for k in ("edge_mae", "edge_misclassified", "mae", "edge_pixels")}}
            if res == 1024 or len(cfg["resolutions"]) == 1:
                per_cascade[tech] = [{"cascade": i, "pixels": int((b.common & (b.index == i)).sum()),
                                      "single": b.measure(vs, ref, b.index == i)["edge_mae"],
                                      "cascades": b.measure(vc, ref, b.index == i)["edge_mae"]}
                                     for i in range(b.csm.count)]
                if tech == "pcf":
                    overview(b, vs, vc, out)
                    aliasing_study(b, out, numbers)
        table[str(res)] = row
        numbers.setdefault("texel_world", {})[str(res)] = {"single": b.sm.texel_world_size,
                                                           "cascades": b.csm.texel_world_sizes.tolist()}
        numbers.setdefault("split_distances", b.csm.split_distances.tolist())
        numbers.setdefault("common_pixels", {})[str(res)] = int(b.common.sum())
        print(f"  resolution {res}: {time.perf_counter() - t0:.1f} s")
    numbers["edge_error"] = table
    numbers["edge_error_per_cascade"] = per_cascade
    p = pyplot()
    fig, axes = p.subplots(1, len(TECHNIQUES), figsize=(12, 3.6), sharey=False)
    for ax, tech in zip(axes, TECHNIQUES):
        rows = per_cascade[tech]
        x = np.arange(len(rows))
        ax.bar(x - 0.2, [r["single"] or 0 for r in rows], 0.4, label="one map", color="#999")
        ax.bar(x + 0.2, [r["cascades"] or 0 for r in rows], 0.4, label="4 cascades",
               color=[CASCADE_COLOURS[i] for i in x])
        ax.set_xticks(x, [f"cascade {i}" for i in x], fontsize=8)
        ax.set_title(f"{tech} vs {TECHNIQUES[tech]} reference", fontsize=9)
        ax.set_ylabel("edge MAE (visibility)", fontsize=8)
    axes[0].legend(fontsize=8)
    fig.suptitle("Edge error per cascade's pixels: one 1024² map against 4 cascades of 1024² each", fontsize=10)
    fig.tight_layout()
    save_fig(fig, out / "edge_error_per_cascade.png")


def overview(b, vs, vc, out):
    """The cascade picture and both renders side by side."""
    img_c, img_s = shade(b.scene, b.gb, vc), shade(b.scene, b.gb, vs)
    top = np.concatenate([to_srgb8(cascade_picture(b.index, img_c)), to_srgb8(img_s)], axis=1)
    bottom = np.concatenate([to_srgb8(img_c), to_srgb8(shade(b.scene, b.gb, b.refs["soft"]))], axis=1)
    p = pyplot()
    fig, ax = p.subplots(figsize=(12, 6.9))
    ax.imshow(np.concatenate([top, bottom], axis=0))
    ax.set_axis_off()
    ax.set_title("cascades (top left), pcf on one map (top right), pcf on 4 cascades (bottom left), "
                 "reference (bottom right)", fontsize=9)
    fig.tight_layout()
    save_fig(fig, out / "overview.png")


def aliasing_study(b, out, numbers):
    """The perspective-aliasing map (camera pixels per texel) of the single map and of the
    cascades, summarised on the common pixels where both are defined."""
    single = aliasing_map(b.gb, b.sm)
    cascaded = aliasing_map(b.gb, b.csm, b.index)
    both = b.common & np.isfinite(single) & np.isfinite(cascaded)
    numbers["aliasing"] = {"resolution": b.csm.resolution,
                           "single": aliasing_summary(single, b.index, both),
                           "cascades": aliasing_summary(cascaded, b.index, both)}
    p = pyplot()
    fig, axes = p.subplots(1, 2, figsize=(12, 3.9))
    for ax, ratio, title in ((axes[0], single, "one map"), (axes[1], cascaded, "4 cascades")):
        s = aliasing_summary(ratio, b.index, both)
        ax.imshow(aliasing_picture(np.where(both, ratio, np.nan)))  # the legend is part of the picture
        ax.set_axis_off()
        ax.set_title(f"{title}, {b.csm.resolution}² per map: median {s['median']:.3g}, p95 {s['p95']:.3g}, "
                     f"undersampled {100 * s['undersampled']:.1f}%", fontsize=9)
    fig.suptitle("Camera pixels covered by one shadow-map texel (aliasing.png colours; > 1 undersampled)",
                 fontsize=10)
    fig.tight_layout()
    save_fig(fig, out / "aliasing.png")


def flicker_scene(fcfg, stabilize):
    doc = json.loads(SCENE.read_text())
    doc["camera"].update(width=fcfg["width"], height=fcfg["height"])
    doc["light"]["cascades"]["stabilize"] = stabilize
    return scene_from_dict(doc, source=str(SCENE), base_dir=SCENE.parent)


def exp_flicker(fcfg, out, numbers):
    """Flicker on a sideways dolly (a step along the camera's right axis), stabilized and not."""
    rows, results = {}, {}
    for stabilize in (True, False):
        scene = flicker_scene(fcfg, stabilize)
        step = np.asarray(fcfg["step"], dtype=np.float64)
        right = np.asarray(scene.camera.view_from_world, dtype=np.float64)[0, :3]
        assert abs(step @ right - np.linalg.norm(step)) < 1e-9 * np.linalg.norm(step), "not a sideways step"
        cams = camerapath.dolly_path(scene.camera, step, fcfg["frames"])
        for tech in fcfg["techniques"]:
            t0 = time.perf_counter()
            res = stability.measure_stability(scene, tech, cams, samples=fcfg["samples"], progress=False)
            key = "stabilized" if stabilize else "unstabilized"
            rows.setdefault(tech, {})[key] = {"mean_flicker": res["mean_flicker"], "flicker": res["flicker"],
                                              "flicker_pixels": [q["flicker_pixels"] for q in res["pairs"]],
                                              "seen_pixels": [q["seen_pixels"] for q in res["pairs"]]}
            results[(tech, key)] = res
            print(f"  {tech}, {key}: mean flicker {res['mean_flicker']:.3g} ({time.perf_counter() - t0:.1f} s)")
        numbers.setdefault("flicker_step", step.tolist())
    numbers["flicker"] = rows
    numbers["flicker_config"] = dict(fcfg, techniques=list(fcfg["techniques"]), step=list(fcfg["step"]))
    p = pyplot()
    techs = fcfg["techniques"]
    fig, axes = p.subplots(len(techs), 2, figsize=(12, 3.4 * len(techs)), squeeze=False)
    for row, tech in enumerate(techs):
        for col, key in enumerate(("stabilized", "unstabilized")):
            res = results[(tech, key)]
            axes[row, col].imshow(res["thumbnails"][0])
            axes[row, col].set_axis_off()
            axes[row, col].set_title(f"{tech}, {key} cascades: flicker {res['flicker'][0]:.3g} in frames 0-1, "
                                     f"mean {res['mean_flicker']:.3g} (changed pixels red)", fontsize=9)
    fig.tight_layout()
    save_fig(fig, out / "flicker.png")


def cascade_boundaries(index, mesh_id):
    """(H, W) bool: pixels with a 4-neighbour in another cascade on the same surface (a
    split plane crossing a mesh, not a silhouette in front of another cascade)."""
    return masks.label_edges(index, valid=index >= 0) & ~masks.dilate(masks.label_edges(mesh_id), 1)


def seam_crop(index, mesh_id, reference, half=(40, 80)):
    """(row slice, col slice) around a place where a reference shadow edge crosses a boundary
    between cascades (the split lines run across the image: the edge must not be horizontal
    there); the image centre if there is none."""
    h, w = index.shape
    boundary = masks.dilate(cascade_boundaries(index, mesh_id) & (index <= 1), 2)  # cascades 0 | 1: the nearest
    gy, gx = np.gradient(np.asarray(reference, dtype=np.float64))
    edges = masks.dilate(masks.shadow_boundary(reference, index >= 0) & (np.abs(gx) > np.abs(gy)), 2)
    rows, cols = np.nonzero(boundary & edges)
    r, c = (int(np.median(rows)), int(np.median(cols))) if len(rows) else (h // 2, w // 2)
    r0, c0 = min(max(r - half[0], 0), max(h - 2 * half[0], 0)), min(max(c - half[1], 0), max(w - 2 * half[1], 0))
    return slice(r0, r0 + 2 * half[0]), slice(c0, c0 + 2 * half[1])


def exp_seams(cfg, out, numbers):
    """Seams at the cascade boundaries with and without blending."""
    res = 1024 if 1024 in cfg["resolutions"] else cfg["resolutions"][0]
    rows, shown = {}, []
    for blend in BLENDS:
        b = Bench(cfg, res, blend=blend)
        d = b.gb.linear_depth.astype(np.float64)
        s = b.csm.split_distances
        band = np.zeros(d.shape, dtype=bool)
        for split in s[1:-1]:
            band |= np.abs(d - split) <= SEAM_BAND * split
        rows[str(blend)] = {}
        for tech, ref in TECHNIQUES.items():
            vis = visibility(b.gb, b.csm, tech)
            m = b.measure(vis, ref, band)
            rows[str(blend)][tech] = {"seam_mae": m["mae"], "seam_edge_mae": m["edge_mae"], "pixels": m["pixels"]}
            if tech in ("bias", "pcf"):
                # Surfaces turned away from the light are dark by n.l whatever their visibility: grey.
                facing = b.common & (masks.n_dot_l(b.gb, b.sm) > 0.0)
                shown.append((blend, tech, vis, b.refs[ref], b.index, b.gb.mesh_id, facing))
    numbers["seams"] = rows
    crop = seam_crop(shown[0][4], shown[0][5], shown[0][3])
    numbers["seam_crop"] = {"rows": [crop[0].start, crop[0].stop], "cols": [crop[1].start, crop[1].stop]}
    p = pyplot()
    fig, axes = p.subplots(len(BLENDS), 4, figsize=(13, 2.2 * len(BLENDS) + 0.6))
    for k, (blend, tech, vis, ref, index, mesh_id, facing) in enumerate(shown):
        row, col = k // 2, 2 * (k % 2)
        bound = cascade_boundaries(index, mesh_id)[crop]
        axes[row, col].imshow(vis[crop], cmap="gray", vmin=0, vmax=1, interpolation="nearest")
        axes[row, col].imshow(np.ma.masked_where(~bound, bound), cmap="autumn", interpolation="nearest", alpha=0.8)
        axes[row, col].set_title(f"{tech}, blend {blend:g} (cascade boundary red)", fontsize=8)
        axes[row, col + 1].imshow(np.where(facing, vis - ref, 0.0)[crop], cmap="coolwarm", vmin=-1, vmax=1,
                                  interpolation="nearest")
        axes[row, col + 1].set_title(f"{tech} - reference, blend {blend:g} (surfaces facing the light)", fontsize=8)
    for ax in axes.ravel():
        ax.set_axis_off()
    fig.suptitle("A shadow edge crossing a boundary between cascades (crop of the image, rows %d-%d, columns %d-%d)" % (crop[0].start, crop[0].stop, crop[1].start, crop[1].stop), fontsize=9)
    fig.tight_layout()
    save_fig(fig, out / "seams.png")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", help="output folder (docs/figures/cascades)")
    ap.add_argument("--quick", action="store_true", help="smaller images and one resolution")
    args = ap.parse_args(argv)
    cfg = QUICK if args.quick else FULL
    out = Path(args.out)
    prepare_out_dir(out)
    numbers = {"config": {k: list(v) if isinstance(v, tuple) else v for k, v in cfg.items()}, "scene": str(SCENE)}
    t0 = time.perf_counter()
    print("edge error, one map vs 4 cascades ...")
    exp_edge_error(cfg, out, numbers)
    print("seams with and without blending ...")
    exp_seams(cfg, out, numbers)
    print("flicker on a sideways dolly, stabilized and unstabilized cascades ...")
    exp_flicker(FLICKER_QUICK if args.quick else FLICKER_FULL, out, numbers)
    numbers["seconds"] = time.perf_counter() - t0
    save_json(out / "numbers.json", numbers)
    print(json.dumps({k: numbers[k] for k in ("edge_error", "seams", "aliasing", "flicker")}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
