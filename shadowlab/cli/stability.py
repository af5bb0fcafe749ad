"""``shadowlab stability``: temporal shimmer of a technique along a camera path.

``shadowlab stability SCENE --technique T (--path FILE | --dolly DX,DY,DZ [--frames N]) --out DIR``
renders every frame of the path (shadowlab.measure.stability) and writes ``stability.json``
(``flicker`` per consecutive pair of frames and ``mean_flicker``) and ``stability.png`` (each
pair's first frame, flickering pixels red). FILE is a JSON camera path
(shadowlab.measure.camerapath); ``--dolly`` moves the scene camera by (DX, DY, DZ) world
units per frame for ``--frames`` frames (default 8). Every argument is checked before any
rendering; nothing is written on an error.
"""
from __future__ import annotations

from ..vocab.errors import ParameterError
from ..vocab.params import check_seed
from ..core.files import OutputSet
from ..measure.camerapath import MIN_FRAMES, dolly_path, parse_dolly, read_path
from ..measure.stability import measure_stability, stability_report, stability_strip
from .common import (add_out, add_scene, add_set, add_technique, add_threads, apply_threads, check_out, say,
                     technique_overrides)
from .measure import load_with_overrides

#: The files of ``shadowlab stability`` (docs/outputs.md).
STABILITY_FILES = ("stability.json", "stability.png")
DEFAULT_FRAMES = 8
DEFAULT_SAMPLES = 64


def _check_path_flags(args):
    """--path / --dolly / --frames, before any work: the dolly step, or None for a path file."""
    if (args.path is None) == (args.dolly is None):
        raise ParameterError("give exactly one of --path FILE (camera poses) and --dolly DX,DY,DZ (a straight path)")
    if args.path is not None:
        if args.frames is not None:
            raise ParameterError("--frames goes with --dolly (a path file lists its own frames)")
        return None
    step = parse_dolly(args.dolly)
    frames = DEFAULT_FRAMES if args.frames is None else args.frames
    if frames < MIN_FRAMES:
        raise ParameterError(f"--frames must be >= {MIN_FRAMES} (one pair of frames to compare), got {frames}")
    args.frames = frames
    return step


def cmd_stability(args) -> int:
    apply_threads(args)
    overrides = technique_overrides(args)
    step = _check_path_flags(args)
    if args.samples < 1:
        raise ParameterError(f"--samples must be >= 1, got {args.samples}")
    check_seed(args.seed, "--seed")
    check_out(args, STABILITY_FILES)
    scene = load_with_overrides(args)
    cameras = read_path(args.path, scene.camera) if step is None else dolly_path(scene.camera, step, args.frames)
    result = measure_stability(scene, args.technique, cameras, overrides, samples=args.samples, seed=args.seed,
                               progress=not args.no_progress)
    with OutputSet(args.out, "stability", names=STABILITY_FILES) as out:
        out.save_json("stability.json", stability_report(result, scene))
        out.save_png("stability.png", stability_strip(result))
    mean = result["mean_flicker"]
    say(f"stability: {args.technique}, {len(cameras)} frames, mean flicker "
        f"{'n/a' if mean is None else f'{mean:.4g}'} ({result['seconds']:.1f} s) -> {out.out}")
    return 0


def register(subparsers) -> None:
    """Add the ``stability`` subcommand."""
    p = subparsers.add_parser("stability", help="temporal shimmer: flicker of a technique along a camera path")
    add_scene(p)
    add_technique(p)
    add_set(p)
    p.add_argument("--path", metavar="FILE", help="JSON camera path: {\"frames\": [{\"eye\", \"target\", \"up\"}, ...]}")
    p.add_argument("--dolly", metavar="DX,DY,DZ", help="a straight path: move the scene camera by this per frame")
    p.add_argument("--frames", type=int, metavar="N", help=f"frames of --dolly (default {DEFAULT_FRAMES})")
    add_out(p)
    p.add_argument("--samples", type=int, default=DEFAULT_SAMPLES,
                   help=f"soft-reference rays per pixel for soft techniques (default {DEFAULT_SAMPLES})")
    p.add_argument("--seed", type=int, default=0, help="reference jitter seed (default 0)")
    p.add_argument("--size", metavar="WxH", help="override the camera's image size")
    p.add_argument("--map-resolution", type=int, metavar="R", help="override the shadow-map resolution")
    add_threads(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_stability)
