"""``shadowlab reference`` and ``shadowlab compare``, and the text syntax of compare's flags.

``shadowlab reference SCENE --samples 256 --out DIR`` writes ``reference_hard.npy`` (one ray
to the light centre) and ``reference_soft.npy`` (``samples`` stratified rays over the area
light), both (H, W) float32 with the conventions of ``visibility.npy``, and
``reference.json`` (rays, seconds, rays per second). With ``--shading`` it also runs the
approximation study (shadowlab.measure.refshading) for each ``--brdf``:
``approx_full_<brdf>.npy`` (visibility inside the integral), ``approx_split_<brdf>.npy``
(normalised visibility x unshadowed), ``approx_error_<brdf>.npy`` (split - full),
``approx_error_<brdf>.png`` and a summary in reference.json.

``shadowlab compare SCENE --out DIR [--techniques a,b] [--sweep SPEC ...] [--set T.K=V ...]``
writes the report described in shadowlab.measure.report.

* ``--techniques``: comma-separated names, or ``all`` (the default).
* ``--sweep TECHNIQUE.KEY=V1,V2,...`` (``KEY=V1,...`` alone applies to every selected
  technique that has KEY), optionally followed by ``+KEY=VALUE`` fixed parameters of that
  sweep only, e.g. ``bias.constant_bias=0,0.001,0.01+slope_bias=0``; repeatable.
  ``--sweep none`` runs no sweep; no ``--sweep`` runs report.DEFAULT_SWEEPS.
* ``--set TECHNIQUE.KEY=VALUE``: a parameter of every run of a technique (base and sweeps).

Values are JSON literals where they parse, else strings.
"""
from __future__ import annotations

import math
import re
import time
from dataclasses import replace

import numpy as np

from ..vocab.constants import MAX_REFERENCE_SAMPLES, MAX_SIDE
from ..vocab.errors import ParameterError, closest
from ..vocab.params import TECHNIQUE_PARAMS, check_samples, check_seed
from ..core.engine_filter import preset_names
from ..core.scene import load_scene
from ..core.buffers import render_gbuffer
from ..core.files import OutputSet
from ..measure.raytrace import RayCaster
from ..measure.reference import reference_visibility
from ..measure.refshading import BRDFS, approximation_summary, reference_shading
from ..measure.plots import error_picture
from ..measure.report import Sweep, add_theirs, plan_runs, run_compare, write_compare
from ..measure.oracle import their_visibility
from .common import (add_out, add_scene, add_set, add_threads, apply_threads, check_finite, check_out, parse_set,
                     parse_value, say)

DEFAULT_SAMPLES = 256
# [TECHNIQUE.]KEY=V1,V2,...
_SWEEP_HEAD = re.compile(r"\s*(?:([A-Za-z_]\w*)\.)?([A-Za-z_]\w*)\s*=(.+)")


# ---------------------------------------------------------------------------------------
# Flag syntax


def parse_size(text):
    """``--size WxH`` -> (width, height)."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text or "")
    if not m:
        raise ParameterError(f"--size expects WIDTHxHEIGHT, e.g. 320x180, got '{text}'")
    return int(m.group(1)), int(m.group(2))


def parse_line(text):
    """``--line R0,C0,R1,C1`` -> ((r0, c0), (r1, c1)); None -> None."""
    if text is None:
        return None
    try:
        r0, c0, r1, c1 = (float(p) for p in text.split(","))
    except ValueError:
        raise ParameterError(f"--line expects ROW0,COL0,ROW1,COL1 (pixels), got '{text}'") from None
    if not all(math.isfinite(v) for v in (r0, c0, r1, c1)):
        raise ParameterError(f"--line expects finite pixel coordinates, got '{text}'")
    return (r0, c0), (r1, c1)


def parse_techniques(text) -> list:
    """``--techniques``: 'hard,pcf' -> checked list of names; None or 'all' = every technique."""
    if text is None or text == "all":
        return list(TECHNIQUE_PARAMS)
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise ParameterError("--techniques needs at least one technique name")
    presets = preset_names()
    for n in names:
        if n not in TECHNIQUE_PARAMS and n not in presets:
            raise ParameterError(f"--techniques: unknown technique '{n}'{closest(n, tuple(TECHNIQUE_PARAMS) + presets)}; "
                                 f"choose from {', '.join(TECHNIQUE_PARAMS)} or an engine preset "
                                 f"({', '.join(presets)})")
    return list(dict.fromkeys(names))


def parse_sweep(spec: str) -> Sweep:
    """One ``--sweep`` specification (module docstring) -> a :class:`Sweep` (checked by plan_runs)."""
    head, *extras = spec.split("+")
    m = _SWEEP_HEAD.fullmatch(head)
    if not m:
        raise ParameterError(f"--sweep expects [TECHNIQUE.]KEY=V1,V2,... got '{spec}'")
    fixed = {}
    for extra in extras:
        if "=" not in extra:
            raise ParameterError(f"--sweep '{spec}': fixed parameters are +KEY=VALUE, got '+{extra}'")
        k, v = extra.split("=", 1)
        fixed[k.strip()] = parse_value(v)
    values = tuple(parse_value(v) for v in m.group(3).split(",") if v.strip())
    return Sweep(m.group(1), m.group(2), values, fixed)


def parse_sweeps(specs):
    """Every ``--sweep``: None (no flag) = the default sweeps; 'none' items are dropped."""
    if specs is None:
        return None
    return [parse_sweep(s) for s in specs if s.strip().lower() != "none"]


def load_with_overrides(args):
    """The scene of ``args.scene`` with --size and --map-resolution applied."""
    scene = load_scene(args.scene)
    if args.size:
        w, h = parse_size(args.size)
        if not (1 <= w <= MAX_SIDE and 1 <= h <= MAX_SIDE):
            raise ParameterError(f"--size sides must be in [1, {MAX_SIDE}], got {args.size}")
        scene = replace(scene, camera=replace(scene.camera, width=w, height=h))
    if args.map_resolution is not None:
        if not 1 <= args.map_resolution <= MAX_SIDE:
            raise ParameterError(f"--map-resolution must be in [1, {MAX_SIDE}], got {args.map_resolution}")
        scene = replace(scene, light=replace(scene.light, resolution=args.map_resolution))
    return scene


def _check_samples(args):
    """--samples and --seed, before any work."""
    check_samples(args.samples, "--samples")
    check_seed(args.seed, "--seed")


# ---------------------------------------------------------------------------------------
# Commands


def cmd_reference(args):
    apply_threads(args)
    _check_samples(args)
    brdfs = [b.strip() for b in args.brdf.split(",") if b.strip()]
    for b in brdfs:
        if b not in BRDFS:
            raise ParameterError(f"--brdf: unknown BRDF '{b}'; choose from {', '.join(BRDFS)}")
    if args.shading and not brdfs:
        raise ParameterError("--brdf needs at least one BRDF")
    check_finite("--shininess", args.shininess, lo=0)
    check_finite("--specular", args.specular, lo=0, hi=1)
    check_out(args, ("reference_hard.npy", "reference_soft.npy", "reference.json"))
    scene = load_with_overrides(args)
    gb = render_gbuffer(scene)
    caster = RayCaster(scene.triangles())
    stats = {"hard": {}, "soft": {}}
    hard = reference_visibility(scene, gb, samples=1, seed=args.seed, stats=stats["hard"], caster=caster)
    soft = reference_visibility(scene, gb, samples=args.samples, seed=args.seed, progress=not args.no_progress,
                                stats=stats["soft"], caster=caster)
    meta = {"scene": scene.source, "digest": scene.digest, "samples": args.samples, "seed": args.seed,
            "stats": stats, "approximation": {}}
    studies = {}
    if args.shading:
        for b in brdfs:
            st = {}
            studies[b] = reference_shading(scene, gb, samples=args.samples, seed=args.seed, brdf=b,
                                           shininess=args.shininess, specular=args.specular, caster=caster, stats=st)
            meta["approximation"][b] = {"shininess": args.shininess if b == "blinn_phong" else None,
                                        "specular": args.specular if b == "blinn_phong" else None,
                                        "summary": approximation_summary(studies[b], gb), "seconds": st["seconds"]}
            studies[b]["picture"] = error_picture(studies[b]["error"], gb.mask)
    # Everything is computed: now the files, as one set (shadowlab.core.files).
    with OutputSet(args.out, "reference") as out:
        out.save_npy("reference_hard.npy", hard.astype(np.float32))
        out.save_npy("reference_soft.npy", soft.astype(np.float32))
        for b, res in studies.items():
            for key in ("full", "split", "error"):
                out.save_npy(f"approx_{key}_{b}.npy", res[key])
            out.save_png(f"approx_error_{b}.png", res["picture"])
        out.save_json("reference.json", meta)
    s = stats["soft"]
    say(f"reference: {s['rays']:,} soft rays in {s['seconds']:.2f} s ({s['rays_per_second'] / 1e6:.2f} M rays/s) "
        f"-> {out.out}")
    for b, info in meta["approximation"].items():
        summ = info["summary"]
        mean = summ["penumbra_mean_rel"]
        say(f"approximation ({b}): relative L1 {summ['relative_l1']:.4f}, penumbra mean relative error "
            f"{'n/a' if mean is None else f'{mean:.4f}'}")
    return 0


def cmd_compare(args):
    apply_threads(args)
    _check_samples(args)
    techniques = parse_techniques(args.techniques)
    fixed = parse_set(args.set)
    runs = plan_runs(techniques, parse_sweeps(args.sweep), fixed)
    line = parse_line(args.line)
    check_out(args)
    scene = load_with_overrides(args)
    if args.contact is not None:
        names = [m.name for m in scene.meshes]
        for name in args.contact.split("@"):
            if name not in names:
                raise ParameterError(f"--contact: no mesh named '{name}' (meshes: {', '.join(names)})")
    theirs = None
    if args.theirs is not None and (args.name or "theirs") in [r.label for r in runs]:
        raise ParameterError(f"--name '{args.name or 'theirs'}' is already the label of a run: choose another")
    if args.theirs is not None:
        # Read and checked before anything is rendered or traced.
        theirs = their_visibility(scene, args.theirs, kind=args.theirs_kind, unshadowed=args.unshadowed,
                                  encoding=args.encoding, mask=args.mask, conventions=args.convention)
    else:
        for flag, value in (("--mask", args.mask), ("--name", args.name), ("--unshadowed", args.unshadowed),
                            ("--encoding", args.encoding), ("--convention", args.convention),
                            ("--theirs-kind", args.theirs_kind if args.theirs_kind != "visibility" else None)):
            if value is not None:
                raise ParameterError(f"{flag} applies to --theirs FILE (another renderer's buffer)")
    t0 = time.perf_counter()
    res = run_compare(scene, runs, samples=args.samples, seed=args.seed, progress=not args.no_progress, line=line,
                      contact=args.contact)
    if theirs is not None:
        add_theirs(res, theirs[0], name=args.name or "theirs", reference=args.theirs_reference, source=theirs[1])
    names = write_compare(args.out, res)
    say(f"compare: {len(runs)} runs in {time.perf_counter() - t0:.1f} s, "
        f"reference {res['reference_stats']['soft']['rays_per_second'] / 1e6:.2f} M rays/s -> {args.out} "
        f"({', '.join(names)})")
    return 0


# ---------------------------------------------------------------------------------------
# Registration


def _reference_flags(p):
    add_scene(p)
    add_out(p)
    p.add_argument("--samples", type=int, default=DEFAULT_SAMPLES,
                   help=f"soft-reference rays per pixel, 1 to {MAX_REFERENCE_SAMPLES} (default {DEFAULT_SAMPLES}; "
                        "a square number stratifies best)")
    p.add_argument("--seed", type=int, default=0, help="reference jitter seed (default 0)")
    p.add_argument("--size", metavar="WxH", help="override the camera's image size")
    p.add_argument("--map-resolution", type=int, metavar="R", help="override the shadow-map resolution")
    add_threads(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def register(subparsers) -> None:
    """Add the ``reference`` and ``compare`` subcommands."""
    p = subparsers.add_parser("reference", help="ray-traced reference visibility (hard and soft)")
    _reference_flags(p)
    p.add_argument("--shading", action="store_true",
                   help="also compare shading with visibility inside the integral vs the split approximation")
    p.add_argument("--brdf", default="lambert,blinn_phong", help="BRDFs of --shading (default lambert,blinn_phong)")
    p.add_argument("--shininess", type=float, default=64.0, help="Blinn-Phong exponent (default 64)")
    p.add_argument("--specular", type=float, default=1.0, help="Blinn-Phong specular weight in [0, 1] (default 1)")
    p.set_defaults(func=cmd_reference)

    p = subparsers.add_parser("compare", help="every technique and sweep against the reference: report, "
                                              "contact sheet and plots")
    _reference_flags(p)
    p.add_argument("--techniques", help="comma-separated techniques (default: all)")
    p.add_argument("--sweep", action="append", metavar="SPEC",
                   help="[TECHNIQUE.]KEY=V1,V2,...[+KEY=VALUE...], repeatable; 'none' = no sweeps "
                        "(default: the bias trade-off and PCF/PCSS tap counts)")
    add_set(p, per_technique=True)
    p.add_argument("--line", metavar="R0,C0,R1,C1", help="penumbra-profile line in pixels (default: automatic)")
    p.add_argument("--contact", metavar="CASTER[@RECEIVER]", help="meshes of the contact-gap measurement "
                                                                  "(default: automatic)")
    p.add_argument("--theirs", metavar="FILE", help="another renderer's buffer, measured as a row of the report and "
                   "a panel of the contact sheet")
    p.add_argument("--theirs-kind", default="visibility", choices=("visibility", "shaded"),
                   help="visibility (1 = lit, default) or shaded (with --unshadowed: visibility = lit / unlit)")
    p.add_argument("--theirs-reference", default="hard", choices=("hard", "soft"),
                   help="the reference their row is measured against (default hard)")
    p.add_argument("--unshadowed", metavar="FILE", help="--theirs-kind shaded: the same view without shadows")
    p.add_argument("--encoding", help="--theirs-kind shaded: srgb (default), linear or gamma=G")
    p.add_argument("--mask", metavar="FILE", help="don't-care mask of --theirs (non-zero = defined)")
    p.add_argument("--convention", action="append", metavar="TOKEN",
                   help="conventions of --theirs: rows=top|bottom, inverted, channel=R|G|B|A")
    p.add_argument("--name", help="label of their row (default: theirs)")
    p.set_defaults(func=cmd_compare)
