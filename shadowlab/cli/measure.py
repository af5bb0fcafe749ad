"""The ``reference`` and ``compare`` subcommands (registered by shadowlab.cli through COMMAND_MODULES).

``shadowlab reference SCENE --samples 256 --out DIR`` writes ``reference_hard.npy`` (one ray
to the light centre) and ``reference_soft.npy`` (``samples`` stratified rays over the area
light), both (H, W) float32 with the conventions of ``visibility.npy``, and
``reference.json`` (rays, seconds, rays per second). With ``--shading`` it also runs the
approximation study (shadowlab.refshading) for each ``--brdf``: ``approx_full_<brdf>.npy``
(visibility inside the integral), ``approx_split_<brdf>.npy`` (normalised visibility x
unshadowed), ``approx_error_<brdf>.npy`` (split - full), ``approx_error_<brdf>.png`` and a
summary in reference.json.

``shadowlab compare SCENE --out DIR [--techniques a,b] [--sweep SPEC ...] [--set T.K=V ...]``
writes the report described in shadowlab.report (sweep syntax there; ``--sweep none`` runs
no sweep, no ``--sweep`` runs the default sweeps).
"""
from __future__ import annotations

import re
import time
from dataclasses import replace

from ..vocab.errors import ParameterError
from ..vocab.constants import MAX_SIDE
from ..core.scene import load_scene
from ..core.buffers import render_gbuffer
from .common import apply_threads
from ..core.files import prepare_out_dir, save_json, save_npy, save_png
from ..measure.raytrace import RayCaster
from ..measure.reference import reference_visibility
from ..measure.refshading import BRDFS
from ..measure.refshading import approximation_summary, reference_shading
from ..measure.report import parse_set, parse_techniques, plan_runs, run_compare, write_compare

DEFAULT_SAMPLES = 256


def _size(text):
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text or "")
    if not m:
        raise ParameterError(f"--size expects WIDTHxHEIGHT, e.g. 320x180, got '{text}'")
    return int(m.group(1)), int(m.group(2))


def load_with_overrides(args):
    """The scene of ``args.scene`` with --size and --map-resolution applied."""

    scene = load_scene(args.scene)
    if args.size:
        w, h = _size(args.size)
        if not (1 <= w <= MAX_SIDE and 1 <= h <= MAX_SIDE):
            raise ParameterError(f"--size sides must be in [1, {MAX_SIDE}], got {args.size}")
        scene = replace(scene, camera=replace(scene.camera, width=w, height=h))
    if args.map_resolution is not None:
        if not 1 <= args.map_resolution <= MAX_SIDE:
            raise ParameterError(f"--map-resolution must be in [1, {MAX_SIDE}], got {args.map_resolution}")
        scene = replace(scene, light=replace(scene.light, resolution=args.map_resolution))
    return scene


def _check_samples(args):
    if args.samples < 1:
        raise ParameterError(f"--samples must be >= 1, got {args.samples}")


def _common(p):
    p.add_argument("scene", help="scene file (.json or .toml)")
    p.add_argument("--out", "-o", required=True, help="output folder")
    p.add_argument("--samples", type=int, default=DEFAULT_SAMPLES,
                   help=f"soft-reference rays per pixel (default {DEFAULT_SAMPLES}; a square number stratifies best)")
    p.add_argument("--seed", type=int, default=0, help="reference jitter seed (default 0)")
    p.add_argument("--size", metavar="WxH", help="override the camera's image size")
    p.add_argument("--map-resolution", type=int, metavar="R", help="override the shadow-map resolution")
    p.add_argument("--threads", type=int, help="Numba threads (default: all cores)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def cmd_reference(args):
    import numpy as np


    apply_threads(args)
    _check_samples(args)
    brdfs = [b.strip() for b in args.brdf.split(",") if b.strip()]

    for b in brdfs:
        if b not in BRDFS:
            raise ParameterError(f"--brdf: unknown BRDF '{b}'; choose from {', '.join(BRDFS)}")
    scene = load_with_overrides(args)
    out = prepare_out_dir(args.out)
    gb = render_gbuffer(scene)
    caster = RayCaster(scene.triangles())
    stats = {"hard": {}, "soft": {}}
    hard = reference_visibility(scene, gb, samples=1, seed=args.seed, stats=stats["hard"], caster=caster)
    soft = reference_visibility(scene, gb, samples=args.samples, seed=args.seed, progress=not args.no_progress,
                                stats=stats["soft"], caster=caster)
    save_npy(out / "reference_hard.npy", hard.astype(np.float32))
    save_npy(out / "reference_soft.npy", soft.astype(np.float32))
    meta = {"scene": scene.source, "digest": scene.digest, "samples": args.samples, "seed": args.seed,
            "stats": stats, "approximation": {}}
    if args.shading:

        for b in brdfs:
            st = {}
            res = reference_shading(scene, gb, samples=args.samples, seed=args.seed, brdf=b,
                                    shininess=args.shininess, specular=args.specular, caster=caster, stats=st)
            for key in ("full", "split", "error"):
                save_npy(out / f"approx_{key}_{b}.npy", res[key])
            save_png(out / f"approx_error_{b}.png", error_picture(res["error"], gb.mask))
            meta["approximation"][b] = {"shininess": args.shininess if b == "blinn_phong" else None,
                                        "specular": args.specular if b == "blinn_phong" else None,
                                        "summary": approximation_summary(res, gb), "seconds": st["seconds"]}
    save_json(out / "reference.json", meta)
    s = stats["soft"]
    print(f"reference: {s['rays']:,} soft rays in {s['seconds']:.2f} s ({s['rays_per_second'] / 1e6:.2f} M rays/s) "
          f"-> {out}")
    for b, info in meta["approximation"].items():
        summ = info["summary"]
        mean = summ["penumbra_mean_rel"]
        print(f"approximation ({b}): relative L1 {summ['relative_l1']:.4f}, penumbra mean relative error "
              f"{'n/a' if mean is None else f'{mean:.4f}'}")
    return 0


def error_picture(error, mask, scale=None):
    """uint8 RGB picture of a signed error: red = positive, blue = negative, white = 0."""
    import numpy as np

    e = np.asarray(error, dtype=np.float64)
    m = np.asarray(mask, dtype=bool)
    s = scale or (float(np.abs(e[m]).max()) if m.any() else 0.0) or 1.0
    t = np.clip(e / s, -1.0, 1.0)
    rgb = np.ones(e.shape + (3,))
    pos, neg = np.clip(t, 0, 1), np.clip(-t, 0, 1)
    rgb[..., 1] -= pos + neg
    rgb[..., 2] -= pos
    rgb[..., 0] -= neg
    rgb[~m] = 0.2
    return np.round(np.clip(rgb, 0, 1) * 255).astype(np.uint8)


def _line(text):
    if text is None:
        return None
    parts = text.split(",")
    try:
        r0, c0, r1, c1 = (float(p) for p in parts)
    except ValueError:
        raise ParameterError(f"--line expects ROW0,COL0,ROW1,COL1 (pixels), got '{text}'") from None
    return (r0, c0), (r1, c1)


def cmd_compare(args):

    apply_threads(args)
    _check_samples(args)
    techniques = parse_techniques(args.techniques)
    fixed = parse_set(args.set)
    sweeps = None if args.sweep is None else [s for s in args.sweep if s.strip().lower() != "none"]
    runs = plan_runs(techniques, sweeps, fixed)
    line = _line(args.line)
    scene = load_with_overrides(args)
    if args.contact is not None:
        names = [m.name for m in scene.meshes]
        for name in args.contact.split("@"):
            if name not in names:
                raise ParameterError(f"--contact: no mesh named '{name}' (meshes: {', '.join(names)})")
    t0 = time.perf_counter()
    res = run_compare(scene, runs, samples=args.samples, seed=args.seed, progress=not args.no_progress, line=line,
                      contact=args.contact)
    names = write_compare(args.out, res)
    print(f"compare: {len(runs)} runs in {time.perf_counter() - t0:.1f} s, "
          f"reference {res['reference_stats']['soft']['rays_per_second'] / 1e6:.2f} M rays/s -> {args.out} "
          f"({', '.join(names)})")
    return 0


def register(subparsers):
    p = subparsers.add_parser("reference", help="ray-traced reference visibility (hard and soft)")
    _common(p)
    p.add_argument("--shading", action="store_true",
                   help="also compare shading with visibility inside the integral vs the split approximation")
    p.add_argument("--brdf", default="lambert,blinn_phong", help="BRDFs of --shading (default lambert,blinn_phong)")
    p.add_argument("--shininess", type=float, default=64.0, help="Blinn-Phong exponent (default 64)")
    p.add_argument("--specular", type=float, default=1.0, help="Blinn-Phong specular weight in [0, 1] (default 1)")
    p.set_defaults(func=cmd_reference)

    p = subparsers.add_parser("compare", help="every technique and sweep against the reference: report, "
                                              "contact sheet and plots")
    _common(p)
    p.add_argument("--techniques", help="comma-separated techniques (default: all)")
    p.add_argument("--sweep", action="append", metavar="SPEC",
                   help="TECHNIQUE.KEY=V1,V2,...[+KEY=VALUE...], repeatable; 'none' = no sweeps "
                        "(default: the bias trade-off and PCF/PCSS tap counts)")
    p.add_argument("--set", action="append", metavar="TECHNIQUE.KEY=VALUE",
                   help="parameter of every run of a technique, repeatable")
    p.add_argument("--line", metavar="R0,C0,R1,C1", help="penumbra-profile line in pixels (default: automatic)")
    p.add_argument("--contact", metavar="CASTER[@RECEIVER]", help="meshes of the contact-gap measurement "
                                                                  "(default: automatic)")
    p.set_defaults(func=cmd_compare)
