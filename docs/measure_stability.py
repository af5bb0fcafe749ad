#!/usr/bin/env python
"""The flicker numbers of docs/stability.md for a light that follows the camera.

Usage::

    python docs/measure_stability.py examples/grazing.json --size 640x360 --technique bias --map-resolution 512

shadowlab has no camera-dependent light of its own until cascades (fitted to the camera's
frustum) exist, so this script makes one: the scene's directional light recentred on the
camera every frame (its position and target moved with the camera's eye), once by exactly
the camera's move (an unstabilised map: a fraction of a texel per frame) and once by that
move rounded to whole texels of the light's own grid (a stabilised map). The camera dollies
sideways (0.05 world units per frame, 8 frames). Each row is
:func:`shadowlab.measure.stability.measure_stability` with ``frame_scene`` doing the move.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from shadowlab.core.scene import load_scene  # noqa: E402
from shadowlab.measure import camerapath, stability  # noqa: E402


def following(base_scene, snap: bool):
    """``frame_scene``: the light moved with the camera's eye (rounded to whole texels if ``snap``)."""
    light = base_scene.light
    right, up, forward = light.basis()
    texel = 2 * light.half_extent / light.resolution

    def frame_scene(scene, camera):
        shift = np.asarray(camera.eye) - np.asarray(base_scene.camera.eye)
        if snap:  # whole texels across the map; along the light's axis anything goes (orthographic)
            shift = (np.round(shift @ right / texel) * right + np.round(shift @ up / texel) * up) * texel + \
                (shift @ forward) * forward
        return replace(scene, camera=camera, light=replace(scene.light, position=light.position + shift,
                                                           target=light.target + shift))
    return frame_scene


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("scene")
    p.add_argument("--size", default="640x360")
    p.add_argument("--technique", default="bias")
    p.add_argument("--map-resolution", type=int)
    p.add_argument("--dolly", default="0.05,0,0")
    p.add_argument("--frames", type=int, default=8)
    p.add_argument("--samples", type=int, default=16)
    args = p.parse_args(argv)
    scene = load_scene(args.scene)
    if scene.light.type != "directional":
        sys.exit("this script moves a directional light")
    w, h = (int(v) for v in args.size.split("x"))
    scene = replace(scene, camera=replace(scene.camera, width=w, height=h))
    if args.map_resolution:
        scene = replace(scene, light=replace(scene.light, resolution=args.map_resolution))
    cams = camerapath.dolly_path(scene.camera, camerapath.parse_dolly(args.dolly), args.frames)
    print(f"{args.scene} {w}x{h}, map {scene.light.resolution}^2, {args.technique}, dolly {args.dolly} x "
          f"{args.frames} frames")
    for name, fs in (("fixed light", camerapath.with_camera), ("follows the camera", following(scene, False)),
                     ("follows, snapped to whole texels", following(scene, True))):
        res = stability.measure_stability(scene, args.technique, cams, samples=args.samples, progress=False,
                                          frame_scene=fs)
        print(f"  {name}: mean flicker {res['mean_flicker']:.3g} (pairs: "
              f"{', '.join(f'{f:.3g}' for f in res['flicker'])})")


if __name__ == "__main__":
    main()
