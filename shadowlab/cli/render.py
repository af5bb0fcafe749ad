"""``shadowlab render``, ``shadowlab demo`` and ``shadowlab warmup``.

``render SCENE --out DIR [-t TECHNIQUE] [--set [TECHNIQUE.]KEY=VALUE ...] [--pictures] [--compress]``
writes the files of shadowlab.pipeline (docs/outputs.md); ``demo`` does the same for the
built-in scene, pictures included; ``warmup`` compiles every kernel (a progress bar on
stderr). The one-line notice of a first compile is shadowlab.warmup.compile_notice, which
the command line keeps open around every command (shadowlab.cli.main).
"""
from __future__ import annotations

from ..core.scene import load_scene
from ..demo import demo_scene
from ..pipeline import CASCADE_FILES, CASCADE_PICTURE_FILES, PICTURE_FILES, RENDER_FILES, render, write_render
from ..warmup import warmup
from .common import (add_out, add_scene, add_set, add_technique, add_threads, apply_threads, check_out,
                     resolve_technique, say, technique_overrides)


def _render(args, make_scene, pictures: bool) -> int:
    apply_threads(args)
    technique = resolve_technique(args)
    overrides = technique_overrides(args, technique)
    check_out(args, RENDER_FILES + CASCADE_FILES + (PICTURE_FILES + CASCADE_PICTURE_FILES if pictures else ()))
    scene = make_scene()
    sm, gb, vis, image, info = render(scene, technique, overrides, pictures=pictures)
    write_render(args.out, scene, sm, gb, vis, image, info, pictures=pictures, compress=args.compress)
    t = info["timings"]
    say(f"{info['technique']}: light pass {t['light_pass_s'] * 1e3:.1f} ms, camera pass "
          f"{t['camera_pass_s'] * 1e3:.1f} ms, visibility {t['visibility_s'] * 1e3:.1f} ms -> {args.out}")
    return 0


def cmd_render(args) -> int:
    return _render(args, lambda: load_scene(args.scene), pictures=args.pictures)


def cmd_demo(args) -> int:
    return _render(args, demo_scene, pictures=True)


def cmd_warmup(args) -> int:
    print(f"kernels ready in {warmup(progress=True):.1f} s")
    return 0


def _technique_flags(p) -> None:
    add_technique(p)
    add_set(p)
    add_threads(p)


def _compress_flag(p) -> None:
    p.add_argument("--compress", action="store_true",
                   help="deflate gbuffer.npz and shadow_map.npz (smaller files, slower to write; default: stored)")


def register(subparsers) -> None:
    """Add the ``render``, ``demo`` and ``warmup`` subcommands."""
    p = subparsers.add_parser("render", help="render a scene with one technique and write its buffers")
    add_scene(p)
    _technique_flags(p)
    add_out(p)
    _compress_flag(p)
    p.add_argument("--pictures", action="store_true", help="also write PNGs of the shadow map and G-buffer")
    p.set_defaults(func=cmd_render)

    p = subparsers.add_parser("demo", help="render the built-in scene into ./shadowlab-demo/")
    _technique_flags(p)
    add_out(p, default="shadowlab-demo", help="output folder (default: shadowlab-demo)")
    _compress_flag(p)
    p.set_defaults(func=cmd_demo)

    p = subparsers.add_parser("warmup", help="compile every kernel now (or load them from Numba's cache)")
    p.set_defaults(func=cmd_warmup)
