"""Compile (or load from Numba's on-disk cache) every kernel before the first real render.

``warmup()`` runs each pass, each technique and the engine-filter lookup once on a tiny scene for every light type,
so a benchmark or a service pays the JIT cost up front, not inside its first timed render.
"""
from __future__ import annotations

import time
import warnings

from .vocab.params import TECHNIQUE_PARAMS
from .core.scene import scene_from_dict
from .core.buffers import render_gbuffer, render_shadow_map
from .core.techniques import visibility
from .core.shading import shade

LIGHTS = (
    {"type": "spot", "position": [1.0, 3.0, 1.0], "target": [0.0, 0.0, 0.0], "resolution": 16, "size": 0.2},
    {"type": "directional", "position": [1.0, 3.0, 1.0], "target": [0.0, 0.0, 0.0], "half_extent": 2.0,
     "resolution": 16, "angular_size_deg": 2.0},
    {"type": "point", "position": [0.3, 2.0, 0.2], "resolution": 8, "size": 0.2, "near": 0.1},
)


def warmup() -> float:
    """Run every kernel once on tiny inputs; returns the seconds it took."""
    start = time.perf_counter()
    for light in LIGHTS:
        scene = scene_from_dict({
            "camera": {"eye": [2.0, 2.0, 2.0], "target": [0.0, 0.0, 0.0], "width": 8, "height": 6},
            "light": light,
            "meshes": [{"primitive": "plane", "size": 3}, {"primitive": "box", "extents": [0.5, 0.5, 0.5]}],
        })
        sm, gb = render_shadow_map(scene), render_gbuffer(scene)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for name in TECHNIQUE_PARAMS:
                vis = visibility(gb, sm, name)
            for kernel in ("box", "bilinear", "vogel"):
                visibility(gb, sm, "pcf", kernel=kernel)
            _ = sm.open_casters
            # The engine-filter kernel (one compiled kernel for every preset and technique file).
            visibility(gb, render_shadow_map(scene, faces="back"), "three-pcf")
            visibility(gb, render_shadow_map(scene, faces="front"), "babylon-pcss")  # the [pcss] kernel
        shade(scene, gb, vis)
    return time.perf_counter() - start
