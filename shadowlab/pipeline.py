"""One render, end to end, written to a folder: the files of ``shadowlab render``.

Output names are a contract (docs/outputs.md): image.png, visibility.npy, gbuffer.npz,
shadow_map.npz, meta.json, and with ``pictures`` a PNG of the shadow map and of each
G-buffer channel. A directional light with cascades adds cascade_index.npy (and with
``pictures`` cascades.png); its shadow_map.npz holds every cascade.
"""
from __future__ import annotations

import platform
import time
import warnings
from concurrent.futures import ThreadPoolExecutor

import numba
import numpy as np

from .vocab.constants import __version__
from .vocab.errors import ParameterError
from .core.scene import Scene, describe_camera, describe_light
from .core.buffers import render_gbuffer
from .core.parallel import thread_count
from .core.cascaded import CascadedShadowMap, cascade_picture, render_light, select_cascades
from .core.engine_filter import as_engine_filter
from .core.techniques import visibility
from .core.shading import channel_srgb8, depth_to_gray8, shade, to_srgb8
from .core.files import OutputSet
from .measure.aliasing import aliasing_map, aliasing_picture
from . import compile_ahead

#: The files of a render, and with ``pictures`` (always for demo) the pictures (docs/outputs.md).
RENDER_FILES = ("visibility.npy", "gbuffer.npz", "shadow_map.npz", "image.png", "meta.json")
PICTURE_FILES = ("shadow_map.png", "gbuffer_depth.png", "gbuffer_normal.png", "gbuffer_geometric_normal.png",
                 "gbuffer_albedo.png", "gbuffer_position.png", "gbuffer_mask.png", "visibility.png")
#: The extra files of a render whose light has cascades, and its extra picture.
CASCADE_FILES, CASCADE_PICTURE_FILES = ("cascade_index.npy",), ("cascades.png",)
#: The perspective-aliasing picture (shadowlab.measure.aliasing), one of the pictures.
PICTURE_FILES += ("aliasing.png",)
#: Threads that encode, write, fsync and hash the files while the next picture is computed
#: (shadowlab.core.files.OutputSet): four, so the PNGs are encoded while the two npz archives
#: (~0.7 s of wall each beside the picture threads, little of it CPU) are still being written.
WRITERS = 4


def render(scene: Scene, technique: str = "hard", overrides: dict | None = None, pictures: bool = False):
    """Run both passes and the technique; returns (sm, gb, vis, image, info dict).

    ``technique``: a technique name, an engine preset name or an EngineFilter (its light pass
    draws the faces the filter names; it takes no ``overrides``). ``pictures``: the outputs
    will include the pictures (write_render's ``pictures``): on a cold cache the compile-ahead
    helper then compiles their kernels too."""
    flt = as_engine_filter(technique)
    params = {} if flt is not None else scene.technique_params(technique, overrides)
    if flt is not None and overrides:
        raise ParameterError(f"engine filter '{flt.name}' takes no parameters: edit its technique file")
    faces = flt.caster_faces if flt is not None else "both"
    # A cold cache: the technique compiles in a second process while the passes compile here.
    ahead = compile_ahead.start(scene, flt if flt is not None else technique, params, faces, pictures)
    t0 = time.perf_counter()
    sm = render_light(scene, faces=faces)
    t1 = time.perf_counter()
    gb = render_gbuffer(scene)
    compile_ahead.finish(ahead)
    t2 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        vis = visibility(gb, sm, flt if flt is not None else technique, **params)
    t3 = time.perf_counter()
    image = shade(scene, gb, vis)
    t4 = time.perf_counter()
    timings = {"light_pass_s": t1 - t0, "camera_pass_s": t2 - t1, "visibility_s": t3 - t2, "shading_s": t4 - t3}
    for w in caught:
        warnings.warn(w.message, w.category, stacklevel=2)
    info = {"technique": technique if flt is None else flt.name,
            "params": params if flt is None else {"engine_filter": flt.describe()}, "timings": timings,
            "warnings": [str(w.message) for w in caught]}
    return sm, gb, vis, image, info


def meta_for(scene: Scene, info: dict) -> dict:
    """Everything needed to reproduce a run: version, scene digest, parameters, seeds, timings."""
    return {
        "shadowlab_version": __version__,
        "scene": {"source": scene.source, "digest": scene.digest, "triangles": int(len(scene.triangles())),
                  "meshes": [{"name": m.name, "triangles": int(len(m.faces)), "watertight": m.watertight,
                              "degenerate_triangles_skipped": m.degenerate_skipped} for m in scene.meshes],
                  "degenerate_triangles_skipped": int(sum(m.degenerate_skipped for m in scene.meshes)),
                  "camera": describe_camera(scene.camera), "light": describe_light(scene.light)},
        "technique": info["technique"],
        "params": info["params"],
        "timings_s": info["timings"],
        "warnings": info["warnings"],
        "environment": {"python": platform.python_version(), "numpy": np.__version__, "numba": numba.__version__,
                        "threads": thread_count(), "machine": platform.machine()},
    }


def write_render(out_dir, scene: Scene, sm, gb, vis, image, info, pictures: bool = False,
                 compress: bool = False) -> list:
    """Write the documented outputs of one render into ``out_dir`` as one set (the previous
    render's files there are replaced whole, see shadowlab.core.files); returns the paths.
    ``compress``: deflate the two .npz archives (smaller, slower to write; default stored)."""
    cascaded = isinstance(sm, CascadedShadowMap)
    squeeze = (lambda a: a[0]) if sm.faces == 1 and not cascaded else (lambda a: a)
    names = RENDER_FILES + (PICTURE_FILES if pictures else ())
    if cascaded:
        names += CASCADE_FILES + (CASCADE_PICTURE_FILES if pictures else ())
        cascade_index = select_cascades(gb, sm).index
    with OutputSet(out_dir, "render", names=names, writers=WRITERS) as put, \
            ThreadPoolExecutor(1, thread_name_prefix="shadowlab-aliasing") as helper:
        # The costliest picture (~0.5 s of NumPy at 1280 x 720) is computed beside the others.
        aliasing = helper.submit(lambda: aliasing_picture(aliasing_map(gb, sm, cascade_index if cascaded else None))) \
            if pictures else None
        put.save_npy("visibility.npy", vis.astype(np.float32))
        put.save_npz("gbuffer.npz", compress=compress, position=gb.position, normal=gb.normal, geometric_normal=gb.geometric_normal,
                     albedo=gb.albedo, depth=gb.depth, linear_depth=gb.linear_depth, mask=gb.mask,
                     triangle_id=gb.triangle_id, mesh_id=gb.mesh_id, view_from_world=gb.view_from_world,
                     clip_from_view=gb.clip_from_view)
        put.save_npz("shadow_map.npz", compress=compress, depth=squeeze(sm.depth), second_depth=squeeze(sm.second_depth),
                     linear_depth=squeeze(sm.linear_depth), triangle_id=squeeze(sm.triangle_id),
                     light_view=squeeze(sm.light_view), light_proj=sm.light_proj,
                     **({"split_distances": sm.split_distances} if cascaded else {}))
        if cascaded:
            put.save_npy("cascade_index.npy", cascade_index)
            if pictures:
                put.save_png("cascades.png", to_srgb8(cascade_picture(cascade_index, image)))
        put.save_png("image.png", to_srgb8(image))
        if pictures:
            faces = [sm.depth[f] for f in range(sm.faces)]
            put.save_png("shadow_map.png", depth_to_gray8(faces[0] if len(faces) == 1 else np.concatenate(faces, axis=1)))
            put.save_png("gbuffer_depth.png", depth_to_gray8(gb.depth))
            put.save_png("gbuffer_normal.png", channel_srgb8(gb.normal, gb.mask))
            put.save_png("gbuffer_geometric_normal.png", channel_srgb8(gb.geometric_normal, gb.mask))
            put.save_png("gbuffer_albedo.png", to_srgb8(gb.albedo))
            lo, hi = scene.bounds
            span = np.where(hi - lo > 0, hi - lo, 1.0)
            put.save_png("gbuffer_position.png", channel_srgb8(gb.position, gb.mask, lo, span))
            put.save_png("gbuffer_mask.png", (gb.mask * 255).astype(np.uint8))
            put.save_png("visibility.png", to_srgb8(vis))
            put.save_png("aliasing.png", aliasing.result())
        put.save_json("meta.json", meta_for(scene, info))
    return put.paths


__all__ = ["render", "write_render", "meta_for", "RENDER_FILES", "PICTURE_FILES", "CASCADE_FILES",
           "CASCADE_PICTURE_FILES"]
