"""On a cold Numba cache, compile a render's technique kernels in a second process.

Numba compiles one function at a time, on one core, holding a global lock. A first render
on a fresh install (or a new ``NUMBA_CACHE_DIR``) spends most of its time compiling, the
light and camera passes' kernels first, then the technique's. :func:`start` hands the
technique to a helper process (:func:`run_helper`, a new ``python``) that runs it on the
same light and a tiny camera over an *empty* scene: nothing is drawn, so that process
compiles no rasterizer, only the camera pass's interpolation (on one triangle covering no
pixel), the technique's kernels, the buffer checks, the shading and the sRGB encoder (for a
render with pictures also the depth and aliasing pictures' kernels), which it writes to the
cache.
Meanwhile this process compiles and runs the light pass; :func:`finish` then waits for the
helper, and the rest loads from the cache. Both cores compile.

The helper computes nothing this process uses: if it fails or compiles other signatures,
this process compiles what it needs itself, as it would have anyway. Results do not depend
on it. It starts only when the rasterizer's kernel is not cached yet (a cold cache), not for
cascaded lights (their kernels run per cascade), and never when SHADOWLAB_COMPILE_AHEAD=0.
"""
from __future__ import annotations

import dataclasses
import os
import pickle
import subprocess
import sys
import warnings

import numpy as np

from .core import raster
from .core.buffers import render_gbuffer, render_shadow_map
from .core.interpolation import interpolate_attributes
from .core.scene import Scene
from .core.shading import depth_to_gray8, shade, to_srgb8
from .core.techniques import visibility
from .measure.aliasing import aliasing_map, aliasing_picture

HELPER = "import sys; from shadowlab.compile_ahead import run_helper; run_helper(sys.stdin.buffer)"
# Seconds to wait for the helper: far beyond any compile (a cold technique takes ~10 s).
HELPER_TIMEOUT_S = 600
# The helper's camera: tiny (its pixels are all background), the kernels' types are the same.
CAMERA_SIDE = (8, 6)


def cold_cache() -> bool:
    """True when the rasterizer's kernel has no entry in Numba's on-disk cache yet."""
    cache_file = getattr(getattr(raster._raster_kernel, "_cache", None), "_cache_file", None)
    index = getattr(cache_file, "_index_path", None)
    return index is not None and not os.path.exists(index)


def start(scene: Scene, technique, params: dict, faces: str = "both", pictures: bool = False):
    """Start the helper for ``technique`` (a name or an EngineFilter) with ``params`` on
    ``scene``'s light, if the cache is cold; returns its Popen, or None. ``pictures``: it
    also compiles the kernels of the pictures (the depth pictures, the aliasing picture)."""
    if os.environ.get("SHADOWLAB_COMPILE_AHEAD", "1") == "0" or scene.light.cascades is not None or \
            not cold_cache():
        return None
    camera = dataclasses.replace(scene.camera, width=CAMERA_SIDE[0], height=CAMERA_SIDE[1])
    try:
        payload = pickle.dumps((Scene(camera=camera, light=scene.light, meshes=[]), technique, params, faces,
                                bool(pictures)))
        proc = subprocess.Popen([sys.executable, "-c", HELPER], stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        proc.stdin.write(payload)
        proc.stdin.close()
    except (OSError, pickle.PicklingError, TypeError, AttributeError):
        return None  # no helper: this process compiles everything itself
    return proc


def finish(proc) -> None:
    """Wait for the helper :func:`start` returned (None: nothing to wait for); one that has not
    ended after HELPER_TIMEOUT_S is stopped (this process then compiles what it still needs)."""
    if proc is None:
        return
    try:
        proc.wait(timeout=HELPER_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def _compile_interpolation(scene: Scene) -> None:
    """The camera pass's interpolation kernel, as render_gbuffer calls it, on one triangle that
    covers no pixel (every id -1): the first kernel the main process needs after the rasterizer."""
    cam = scene.camera
    one = np.array([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]])
    normals = np.tile(np.array([0.0, 0.0, 1.0]), (1, 3, 1))
    no_ids = np.full((cam.height, cam.width), -1, dtype=np.int32)
    interpolate_attributes(no_ids, one, normals, cam.view_from_world, cam.clip_from_view,
                           (np.zeros(1, dtype=np.int32), np.zeros((1, 3), dtype=np.float32)))


def run_helper(stream) -> None:
    """The helper: the camera pass's interpolation, then the technique, the shading and the
    sRGB encoder, and with ``pictures`` the depth and aliasing pictures' kernels (on the types
    write_render gives them), on the empty scene read from ``stream``, in the order the main
    process needs them."""
    scene, technique, params, faces, pictures = pickle.load(stream)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _compile_interpolation(scene)
        gb = render_gbuffer(scene)
        sm = render_shadow_map(scene, faces=faces)
        vis = visibility(gb, sm, technique, **params)
        to_srgb8(shade(scene, gb, vis))  # image.png (and the other colour pictures)
        if pictures:
            depth_to_gray8(np.array([0.25, 0.5], dtype=gb.depth.dtype))  # drawn depths: both its kernels
            aliasing_picture(aliasing_map(gb, sm))

