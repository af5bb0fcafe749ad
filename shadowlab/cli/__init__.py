"""The ``shadowlab`` command line.

Every error the user can cause is one line on stderr and exit status 2
(``shadowlab: error: ...``); a ``--debug`` flag shows the full traceback instead.
"""
from __future__ import annotations

import argparse
import json
import sys
import time

from ..vocab.errors import ShadowlabError
from . import bench, measure, oracle
from .common import apply_threads, parse_set
from ..pipeline import render, write_render
from ..core.scene import load_scene
from ..demo import demo_scene
from ..warmup import warmup
from ..vocab.constants import __version__

EXIT_BAD_INPUT = 2


def _add_render_args(p, scene_required=True):
    if scene_required:
        p.add_argument("scene", help="scene file (.json or .toml)")
    p.add_argument("--technique", "-t", default="hard", help="visibility technique (default: hard)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="technique parameter, repeatable")
    p.add_argument("--threads", type=int, help="Numba threads (default: all cores)")


def _summary(out_dir, info):
    t = info["timings"]
    print(f"{info['technique']}: light pass {t['light_pass_s'] * 1e3:.1f} ms, camera pass "
          f"{t['camera_pass_s'] * 1e3:.1f} ms, visibility {t['visibility_s'] * 1e3:.1f} ms -> {out_dir}")


def cmd_render(args):

    apply_threads(args)
    scene = load_scene(args.scene)
    sm, gb, vis, image, info = render(scene, args.technique, parse_set(args.set))
    write_render(args.out, scene, sm, gb, vis, image, info, pictures=args.pictures)
    _summary(args.out, info)
    return 0


def cmd_demo(args):

    apply_threads(args)
    scene = demo_scene()
    sm, gb, vis, image, info = render(scene, args.technique, parse_set(args.set))
    write_render(args.out, scene, sm, gb, vis, image, info, pictures=True)
    _summary(args.out, info)
    return 0


def cmd_warmup(args):

    print(f"kernels ready in {warmup():.1f} s")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="shadowlab", description="Study real-time shadow mapping on a CPU "
                                     "rasterizer, against ray-traced ground truth.")
    parser.add_argument("--debug", action="store_true", help="show full tracebacks")

    parser.add_argument("--version", action="version", version=f"shadowlab {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("render", help="render a scene with one technique and write its buffers")
    _add_render_args(p)
    p.add_argument("--out", "-o", required=True, help="output folder")
    p.add_argument("--pictures", action="store_true", help="also write PNGs of the shadow map and G-buffer")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("demo", help="render the built-in scene into ./shadowlab-demo/")
    _add_render_args(p, scene_required=False)
    p.add_argument("--out", "-o", default="shadowlab-demo", help="output folder (default: shadowlab-demo)")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("warmup", help="compile every kernel now (or load them from Numba's cache)")
    p.set_defaults(func=cmd_warmup)

    for register in (measure.register, bench.register, oracle.register):
        register(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return EXIT_BAD_INPUT
    try:
        return args.func(args)
    except ShadowlabError as exc:
        if args.debug:
            raise
        print(f"shadowlab: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("shadowlab: interrupted", file=sys.stderr)
        return 130


def _one_line(exc) -> str:
    return " ".join(str(exc).split())
