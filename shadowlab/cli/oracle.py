"""``shadowlab export`` and ``shadowlab check``: shadowlab as an oracle for other renderers.

``export SCENE --out DIR`` writes scene.glb, scene.obj and cameras.json (what shadowlab
rasterizes, and every matrix and parameter); ``check SCENE --theirs FILE`` compares another
renderer's buffer with shadowlab's and prints a verdict. ``check`` exits 0 when they agree
within tolerance and 1 when they differ; bad input raises a ShadowlabError, which the main
CLI prints as one line with exit status 2. See docs/oracle.md.
"""
from __future__ import annotations

import warnings
from pathlib import Path

from ..vocab.params import ShadowlabWarning
from ..core.engine_filter import EngineFilter
from ..core.files import verify_set
from ..core.scene import load_scene
from ..measure.oracle import (DEFAULT_MAX_FRACTION, DEFAULT_REFERENCE_SAMPLES, DEFAULT_TOLERANCE, KINDS,
                              export_scene, run_check)
from ..measure.oracle.export import CAMERAS_NAME, GLB_NAME, OBJ_NAME
from ..measure.oracle.pictures import CHECK_JSON_NAME, CHECK_PNG_NAME
from .common import (SCENE_HELP, add_out, add_scene, add_set, add_technique, add_threads, apply_threads, check_out,
                     resolve_technique, say, technique_overrides)


def cmd_export(args) -> int:
    apply_threads(args)
    technique = resolve_technique(args)
    overrides = technique_overrides(args, technique)
    check_out(args, (GLB_NAME, OBJ_NAME, CAMERAS_NAME))
    scene = load_scene(args.scene)
    engine = technique if isinstance(technique, EngineFilter) else None
    written = export_scene(scene, args.out, technique=None if engine else args.technique, overrides=overrides,
                           engine_filter=engine)
    say(f"exported {len(scene.triangles())} triangles, camera {scene.camera.width}x{scene.camera.height}, "
        f"{scene.light.type} light {scene.light.resolution}^2 -> " + ", ".join(str(p) for p in written))
    return 0


def cmd_check(args) -> int:
    apply_threads(args)
    technique = resolve_technique(args)
    overrides = technique_overrides(args, technique)
    check_out(args, (CHECK_JSON_NAME, CHECK_PNG_NAME))
    scene = load_scene(args.scene)
    # Their buffer may be a file of a shadowlab set (docs/outputs.md): say so if it is not the
    # file the set's manifest records (changed since, or a writer killed amid its renames).
    theirs = Path(args.theirs)
    for problem in verify_set(theirs.parent, names=[theirs.name]) if theirs.is_file() else []:
        warnings.warn(f"--theirs: {problem}", ShadowlabWarning)  # printed after the verdict
    result = run_check(scene, args.theirs, technique=technique, kind=args.kind, conventions=args.convention,
                       auto=args.auto, array=args.array, overrides=overrides, tolerance=args.tolerance,
                       max_fraction=args.max_fraction, reference_samples=args.reference_samples, out_dir=args.out,
                       mask=args.mask, unshadowed=args.unshadowed, encoding=args.encoding, samples=args.samples,
                       resolve=args.resolve, sample_positions=args.sample_positions, shading_rate=args.shading_rate,
                       their_light=args.their_light, progress=not args.no_progress)
    for line in result.lines:
        say(line)
    say(f"wrote {args.out}/{CHECK_JSON_NAME}, {args.out}/{CHECK_PNG_NAME}")
    return result.exit_status


def register(subparsers) -> None:
    """Add the ``export`` and ``check`` subcommands."""
    p = subparsers.add_parser("export", help="write the scene as shadowlab rasterizes it (glb, obj) and its "
                              "matrices and parameters (cameras.json), for another renderer")
    add_scene(p)
    add_out(p)
    add_technique(p, default=None, help="technique whose --set parameters to apply (all techniques' "
                  "parameters are exported)", technique_file=False)
    add_set(p)
    add_threads(p)
    p.set_defaults(func=cmd_export)

    p = subparsers.add_parser("check", help="compare another renderer's buffer with shadowlab's; exit 0 agree, "
                              "1 differ, 2 bad input")
    add_scene(p, help=SCENE_HELP + " both renderers drew")
    p.add_argument("--theirs", required=True, help="their buffer: .npy, .npz, .png (8/16-bit), .tif/.tiff, .exr "
                   "(--kind shaded: their image lit with shadows)")
    add_technique(p, help="shadowlab technique or engine preset (e.g. three-pcf) to compare with (default: hard)")
    p.add_argument("--kind", default="visibility", choices=KINDS,
                   help="visibility (1 = lit), depth (camera window depth), shadow_map (light depth) or shaded "
                        "(colour with shadows, with --unshadowed: visibility = lit / unlit); default visibility")
    p.add_argument("--mask", metavar="FILE", help="don't-care mask, their buffer's size and row order: non-zero = "
                   "defined; undefined pixels (and NaN) are left out of every figure")
    p.add_argument("--unshadowed", metavar="FILE", help="--kind shaded: the same view rendered without shadows")
    p.add_argument("--encoding", help="--kind shaded: colour encoding srgb (default), linear or gamma=G")
    p.add_argument("--samples", type=int, help="their camera buffer is an N x MSAA render (1, 2, 4, 8, 16; "
                   "standard D3D/Vulkan sample positions)")
    p.add_argument("--resolve", help="how their MSAA buffer was resolved: average (default) or sample=K")
    p.add_argument("--sample-positions", choices=("d3d", "gl"), help="the standard sample table's y axis: d3d "
                   "(D3D11, Vulkan, Metal: y down) or gl (OpenGL: y up); default gl with --convention rows=bottom")
    p.add_argument("--shading-rate", choices=("pixel", "sample"), default="pixel",
                   help="visibility of an MSAA render evaluated once per pixel at its centre (default, a fragment "
                        "shader without per-sample inputs) or at every sample (sample shading)")
    p.add_argument("--their-light", metavar="FILE", help="their light camera (JSON: view_from_world and "
                   "clip_from_view, or type + fov_y_deg/half_extent + near/far): shadowlab's map uses it")
    p.add_argument("--convention", action="append", metavar="TOKEN",
                   help="their conventions, repeatable or comma-separated: rows=top|bottom, range=01|ndc, "
                        "reversed-z, encoding=window|linear|linear01, inverted, channel=R|G|B|A")
    p.add_argument("--auto", action="store_true", help="try the plausible conventions (and, when none fits, the "
                   "MSAA sample counts and resolves), report the best fit and "
                   "judge with it")
    p.add_argument("--array", help="array name in an .npz, or channel name in an .exr")
    add_set(p)
    p.add_argument("--tolerance", type=float, help="per-pixel tolerance (visibility units or window depth); "
                   f"default {DEFAULT_TOLERANCE['visibility']:g} for visibility, {DEFAULT_TOLERANCE['depth']:g} "
                   f"for depths")
    p.add_argument("--max-fraction", type=float, help="largest fraction of differing pixels that still agrees "
                   f"(default {DEFAULT_MAX_FRACTION:g})")
    p.add_argument("--reference-samples", type=int, default=DEFAULT_REFERENCE_SAMPLES,
                   help="light samples per pixel of the ray-traced reference for soft techniques (hard ones use "
                        f"1 ray); 0 skips it (default {DEFAULT_REFERENCE_SAMPLES})")
    add_out(p, default="shadowlab-check", help="folder for check.json and check.png (default: shadowlab-check)")
    add_threads(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_check)
