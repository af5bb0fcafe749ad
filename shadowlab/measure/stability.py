"""Temporal shimmer, measured: does a surface point's shadow change as the camera moves?

:func:`measure_stability` renders every frame of a camera path through the normal passes
(:func:`~shadowlab.core.buffers.render_shadow_map` and
:func:`~shadowlab.core.buffers.render_gbuffer` of the scene with the frame's camera, so a
light fitted to the camera -- cascades -- is refitted every frame) and compares each
consecutive pair of frames (a, b) at the same world points:

1. **Seen in both.** Every covered pixel of frame a has a world point P (G-buffer
   ``position``). P is projected by frame b's camera matrices (:func:`reproject`); it is
   *seen in both* when it lands on frame b's image, on a covered pixel whose G-buffer point
   is within one pixel footprint of P (the sum of the world lengths of a pixel step along
   columns and rows at P in frame b, :func:`pixel_steps`, so a nearest-pixel lookup that
   is half a pixel off agrees) and whose geometric normal agrees (dot > ``NORMAL_AGREEMENT``:
   the same side of the same surface). Anything else -- off screen, hidden behind another
   surface in b, the other side -- is not compared.
2. **Visibility at the same point.** The technique's visibility of P in frame a is frame
   a's; in frame b it is the technique run on frame a's points with frame b's shadow map
   and camera (:func:`as_seen_by`: frame a's G-buffer with b's camera matrices, eye and
   depths), so it is the shadow b would give P, with no resampling error. The ray-traced
   reference (:func:`shadowlab.measure.reference.reference_visibility`; the hard one for
   hard techniques, ``samples`` rays over the area light for soft ones, as ``compare``) is
   traced for both in the same way.
3. **Flicker.** A pixel *flickers* when its visibility changes by more than
   ``FLICKER_THRESHOLD`` (0.25) while the reference's does not (changes by at most 0.25).
   ``flicker`` of the pair = flickering pixels / pixels seen in both (None when none is
   seen in both).

A light that does not depend on the camera (a spot light's single map) renders the same
map in every frame, so the same point gets the same visibility: flicker 0 exactly. A map
refitted to the camera by steps that are not whole texels moves its texel grid under the
receivers: its shadow edges crawl, which is what flicker counts.

:func:`stability_strip` draws the frames (stability.png) and :func:`stability_report` the
JSON of ``shadowlab stability`` (stability.json).
"""
from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from ..vocab.constants import HARD_TECHNIQUES
from ..vocab.errors import ParameterError, SceneError
from ..vocab.params import check_params, check_seed
from ..core.buffers import GBuffer, render_gbuffer
from ..core.cascaded import render_light
from ..core.scene import Scene, describe_light
from ..core.shading import shade, to_srgb8
from ..core.techniques import visibility
from .aliasing import window_gradients
from .camerapath import MIN_FRAMES, describe_pose, with_camera
from .raytrace import RayCaster
from .reference import reference_visibility

#: A visibility change larger than this is a change (of the technique and of the reference).
FLICKER_THRESHOLD = 0.25
#: Geometric normals of the two frames' points agree when their dot product exceeds this.
NORMAL_AGREEMENT = 0.9
#: Lower bound of the agreement distance, relative to the scene's size (float32 positions).
POSITION_EPS_REL = 1e-6
#: stability.png: the width of each frame's thumbnail at most, frames per row at most.
THUMB_WIDTH, STRIP_COLUMNS = 320, 6
#: stability.png: flickering pixels, and the factor that dims pixels not seen in both.
FLICKER_RGB, UNSEEN_DIM = (255, 0, 0), 0.35


# ---------------------------------------------------------------------------------------
# Reprojection


def reproject(points, view_from_world, clip_from_view, width: int, height: int):
    """Window coordinates of world ``points`` (..., 3) in a camera: (col, row, in_front).

    col, row: (...,) float64 in pixels, pixel centres at +0.5, row 0 at the top (so pixel
    (r, c) is ``floor(row), floor(col)``); in_front: (...,) bool, clip w > 0.
    """
    m = np.asarray(clip_from_view, dtype=np.float64) @ np.asarray(view_from_world, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    clip = p @ m[:, :3].T + m[:, 3]
    w = clip[..., 3]
    in_front = w > 0.0
    safe = np.where(in_front, w, 1.0)
    col = (clip[..., 0] / safe + 1.0) * 0.5 * width
    row = (1.0 - clip[..., 1] / safe) * 0.5 * height
    return col, row, in_front


def pixel_steps(points, normals, view_from_world, clip_from_view, width: int, height: int):
    """World length of one pixel step along columns and along rows on each receiver plane.

    The inverse of the 2 x 2 Jacobian of (col, row) on the plane of unit normal n at each
    point (in the basis t1, t2 of the plane): (...,) float64 pair, inf where the plane is
    seen edge-on.
    """
    m = np.asarray(clip_from_view, dtype=np.float64) @ np.asarray(view_from_world, dtype=np.float64)
    g_col, g_row, _ = window_gradients(points, m, width, height)
    n = np.asarray(normals, dtype=np.float64)
    helper = np.where(np.abs(n[..., :1]) < 0.9, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    t1 = np.cross(n, helper)
    t1 /= np.maximum(np.linalg.norm(t1, axis=-1, keepdims=True), 1e-300)
    t2 = np.cross(n, t1)
    j11, j12 = np.sum(g_col * t1, -1), np.sum(g_col * t2, -1)
    j21, j22 = np.sum(g_row * t1, -1), np.sum(g_row * t2, -1)
    det = j11 * j22 - j12 * j21
    with np.errstate(divide="ignore", invalid="ignore"):
        step_col = np.linalg.norm(j22[..., None] * t1 - j21[..., None] * t2, axis=-1) / np.abs(det)
        step_row = np.linalg.norm(-j12[..., None] * t1 + j11[..., None] * t2, axis=-1) / np.abs(det)
    return np.where(np.isfinite(step_col), step_col, np.inf), np.where(np.isfinite(step_row), step_row, np.inf)


def seen_in_both(gb_a: GBuffer, gb_b: GBuffer, scale: float = 1.0) -> np.ndarray:
    """(H, W) bool over frame a's pixels: its world point is the surface frame b sees there too
    (module docstring, step 1). ``scale``: the scene's size (the agreement distance's floor)."""
    height_b, width_b = gb_b.mask.shape
    pos_a = np.asarray(gb_a.position, dtype=np.float64)
    col, row, in_front = reproject(pos_a, gb_b.view_from_world, gb_b.clip_from_view, width_b, height_b)
    inside = np.asarray(gb_a.mask, dtype=bool) & in_front & (col >= 0) & (col < width_b) & (row >= 0) & \
        (row < height_b)
    c = np.where(inside, np.floor(col), 0).astype(np.int64)
    r = np.where(inside, np.floor(row), 0).astype(np.int64)
    pos_b = np.asarray(gb_b.position, dtype=np.float64)[r, c]
    n_a = np.asarray(gb_a.geometric_normal, dtype=np.float64)
    n_b = np.asarray(gb_b.geometric_normal, dtype=np.float64)[r, c]
    step_col, step_row = pixel_steps(pos_a, n_a, gb_b.view_from_world, gb_b.clip_from_view, width_b, height_b)
    tolerance = step_col + step_row + POSITION_EPS_REL * float(scale)
    close = np.linalg.norm(pos_b - pos_a, axis=-1) <= tolerance
    return inside & np.asarray(gb_b.mask, dtype=bool)[r, c] & close & (np.sum(n_a * n_b, -1) > NORMAL_AGREEMENT)


def as_seen_by(gb_a: GBuffer, gb_b: GBuffer) -> GBuffer:
    """Frame a's surface points (pixels, positions, normals, materials) with frame b's camera:
    its matrices, eye, window and linear depths of the points, and b's scene digest."""
    pos = np.asarray(gb_a.position, dtype=np.float64)
    view, proj = np.asarray(gb_b.view_from_world, np.float64), np.asarray(gb_b.clip_from_view, np.float64)
    vp = pos @ view[:3, :3].T + view[:3, 3]
    clip_z = vp @ proj[2, :3] + proj[2, 3]
    clip_w = vp @ proj[3, :3] + proj[3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = np.where(gb_a.mask, 0.5 * clip_z / clip_w + 0.5, 1.0).astype(np.float32)
    linear = np.where(gb_a.mask, -vp[..., 2], np.inf).astype(np.float32)
    return replace(gb_a, depth=depth, linear_depth=linear, eye=np.asarray(gb_b.eye, dtype=np.float64),
                   view_from_world=gb_b.view_from_world, clip_from_view=gb_b.clip_from_view,
                   scene_digest=gb_b.scene_digest)


def flicker_pixels(vis_a, vis_b, ref_a, ref_b, seen) -> np.ndarray:
    """(H, W) bool: seen in both, visibility changed by > FLICKER_THRESHOLD, reference did not."""
    dv = np.abs(np.asarray(vis_b, np.float64) - np.asarray(vis_a, np.float64))
    dr = np.abs(np.asarray(ref_b, np.float64) - np.asarray(ref_a, np.float64))
    return np.asarray(seen, dtype=bool) & (dv > FLICKER_THRESHOLD) & (dr <= FLICKER_THRESHOLD)


# ---------------------------------------------------------------------------------------
# The measurement


def _thumb_marked(image8, flicker, seen):
    """One frame's thumbnail: flickering pixels red, pixels not seen in both dimmed; a block
    of the downscaled image is red if any of its pixels flickers."""
    height, width = flicker.shape
    k = max(1, math.ceil(width / THUMB_WIDTH))
    rgb = np.asarray(image8, dtype=np.float64)
    rgb = np.where(seen[..., None], rgb, rgb * UNSEEN_DIM)
    h2, w2 = height // k, width // k
    if h2 == 0 or w2 == 0:
        h2, w2, k = height, width, 1
    small = rgb[:h2 * k, :w2 * k].reshape(h2, k, w2, k, 3).mean(axis=(1, 3))
    marks = flicker[:h2 * k, :w2 * k].reshape(h2, k, w2, k).any(axis=(1, 3))
    small[marks] = FLICKER_RGB
    return np.clip(small + 0.5, 0, 255).astype(np.uint8)


def _render_frame(scene, technique, params):
    sm = render_light(scene)  # cascades are refitted to each frame's camera
    gb = render_gbuffer(scene)
    vis = visibility(gb, sm, technique, **params)
    return sm, gb, vis


def measure_stability(scene: Scene, technique: str, cameras, overrides: dict | None = None, samples: int = 64,
                      seed: int = 0, progress: bool = True, frame_scene=with_camera) -> dict:
    """Flicker of ``technique`` along a camera path (module docstring).

    Args:
        scene: the scene; technique: a technique name; overrides: its parameters;
        cameras: the path, a list of >= 2 :class:`~shadowlab.core.scene.Camera`
            (:mod:`shadowlab.measure.camerapath`);
        samples: soft-reference rays per pixel (soft techniques); seed: its jitter seed;
        progress: a tqdm bar over the frames;
        frame_scene: ``(scene, camera) -> Scene`` of a frame (default: the camera replaced;
            a light that follows the camera changes here too).
    Returns:
        dict: ``pairs`` (per consecutive pair: ``frames`` [a, b], ``seen_pixels``,
        ``flicker_pixels``, ``reference_changed_pixels``, ``flicker``), ``flicker`` (list),
        ``mean_flicker`` (over pairs with pixels seen in both; None if none), ``frames``
        (poses), ``thumbnails`` (per pair, frame a marked), ``technique``, ``params``,
        ``reference``, ``samples``, ``seed``, ``seconds``.
    """
    params = check_params(technique, overrides or {})
    seed = check_seed(seed, "the reference seed")
    if isinstance(samples, bool) or int(samples) != samples or samples < 1:
        raise ParameterError(f"samples must be an integer >= 1, got {samples!r}")
    cameras = list(cameras)
    if len(cameras) < MIN_FRAMES:
        raise ParameterError(f"a camera path needs at least {MIN_FRAMES} frames, got {len(cameras)}")
    scene.require_triangles("stability")
    reference = "hard" if technique in HARD_TECHNIQUES else "soft"
    rays = 1 if reference == "hard" else int(samples)
    t0 = time.perf_counter()
    caster = RayCaster(scene.triangles())
    frames = range(len(cameras))
    if progress:
        from tqdm.auto import tqdm

        frames = tqdm(frames, desc="frames", unit="frame")
    pairs, thumbs, prev = [], [], None
    for i in frames:
        scene_i = frame_scene(scene, cameras[i])
        params_i = scene_i.technique_params(technique, overrides)
        sm, gb, vis = _render_frame(scene_i, technique, params_i)
        if not gb.mask.any():
            raise SceneError(f"frame {i} of the camera path sees no surface: nothing to compare")
        ref = reference_visibility(scene_i, gb, samples=rays, seed=seed, caster=caster)
        current = {"scene": scene_i, "sm": sm, "gb": gb, "vis": vis, "ref": ref, "params": params_i}
        if prev is not None:
            pairs.append(_compare_pair(prev, current, technique, rays, seed, caster, i))
            thumbs.append(pairs[-1].pop("thumbnail"))
        prev = current
    flicker = [p["flicker"] for p in pairs]
    defined = [f for f in flicker if f is not None]
    return {"technique": technique, "params": params, "reference": reference, "samples": rays, "seed": seed,
            "frames": [describe_pose(c) for c in cameras], "pairs": pairs, "flicker": flicker,
            "mean_flicker": float(np.mean(defined)) if defined else None, "thumbnails": thumbs,
            "light": describe_light(scene.light), "seconds": time.perf_counter() - t0}


def _compare_pair(a: dict, b: dict, technique, rays, seed, caster, index_b) -> dict:
    seen = seen_in_both(a["gb"], b["gb"], a["scene"].scale)
    gb_ab = as_seen_by(a["gb"], b["gb"])
    vis_ab = visibility(gb_ab, b["sm"], technique, **b["params"])
    ref_ab = reference_visibility(b["scene"], gb_ab, samples=rays, seed=seed, caster=caster)
    flick = flicker_pixels(a["vis"], vis_ab, a["ref"], ref_ab, seen)
    ref_changed = seen & (np.abs(ref_ab.astype(np.float64) - a["ref"]) > FLICKER_THRESHOLD)
    n_seen = int(seen.sum())
    image = to_srgb8(shade(a["scene"], a["gb"], a["vis"]))
    return {"frames": [index_b - 1, index_b], "seen_pixels": n_seen, "flicker_pixels": int(flick.sum()),
            "reference_changed_pixels": int(ref_changed.sum()),
            "flicker": float(flick.sum() / n_seen) if n_seen else None,
            "thumbnail": _thumb_marked(image, flick, seen)}


# ---------------------------------------------------------------------------------------
# Files


def stability_strip(result: dict) -> np.ndarray:
    """stability.png: each pair's frame a (flickering pixels red, not seen in both dimmed),
    in order, STRIP_COLUMNS per row, 4-pixel gaps; (H, W, 3) uint8."""
    thumbs = result["thumbnails"]
    th, tw = thumbs[0].shape[:2]
    cols = min(len(thumbs), STRIP_COLUMNS)
    rows = math.ceil(len(thumbs) / cols)
    gap = 4
    out = np.full((rows * th + (rows - 1) * gap, cols * tw + (cols - 1) * gap, 3), 255, dtype=np.uint8)
    for k, t in enumerate(thumbs):
        r, c = divmod(k, cols)
        out[r * (th + gap):r * (th + gap) + t.shape[0], c * (tw + gap):c * (tw + gap) + t.shape[1]] = t
    return out


def stability_report(result: dict, scene: Scene) -> dict:
    """stability.json: everything of ``result`` but the pictures, with the scene's source and digest."""
    return {"scene": {"source": scene.source, "digest": scene.digest, "light": result["light"]},
            "technique": result["technique"], "params": result["params"],
            "reference": {"which": result["reference"], "samples": result["samples"], "seed": result["seed"]},
            "threshold": FLICKER_THRESHOLD, "frames": result["frames"], "pairs": result["pairs"],
            "flicker": result["flicker"], "mean_flicker": result["mean_flicker"], "seconds": result["seconds"]}


__all__ = ["reproject", "pixel_steps", "seen_in_both", "as_seen_by", "flicker_pixels", "measure_stability",
           "stability_strip", "stability_report", "FLICKER_THRESHOLD", "NORMAL_AGREEMENT"]
