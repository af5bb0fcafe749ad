"""Perspective aliasing, measured: how many camera pixels one shadow-map texel covers.

At a camera pixel whose receiver is the world point P with geometric normal n, the shadow
map and the camera both map the receiver's tangent plane onto a grid: texels (u, v) and
pixels (col, row). Each map's local area scale on the plane is a Jacobian determinant, and
for a projective map it has a closed form: with g_a = d a / d P the world-space gradient of
window coordinate a (a row of the clip matrix, ``(M_a - a_ndc M_w) / w``, in grid units),

    grid cells per world area on the plane = |(g_a x g_b) . n|

(the 2 x 2 Jacobian in any orthonormal basis (t1, t2) of the plane has determinant
``(g_a . t1)(g_b . t2) - (g_a . t2)(g_b . t1) = (g_a x g_b) . (t1 x t2)``). So

    texel footprint  = 1 / |(g_u x g_v) . n|          world units^2 per texel
    pixel footprint  = 1 / |(g_col x g_row) . n|      world units^2 per pixel
    aliasing ratio   = texel footprint / pixel footprint
                     = |(g_col x g_row) . n| / |(g_u x g_v) . n|

the number of camera pixels one texel covers on the receiver: > 1 = undersampled (a texel
is magnified over several pixels: jagged, blocky shadow edges), < 1 = oversampled. The
formulas are exact for glOrtho lights (``g`` constant) and perspective ones (spot lights,
each cube face of a point light, each cascade) alike: only the face's matrices differ.

Which face a pixel reads: face 0 for spot and directional maps, the cube face of the major
axis of P - light for a point light (as the kernels), and the pixel's cascade for a cascaded
map (``cascade_index``: int8 (H, W), -1 = no cascade covers the pixel; a cascade's matrices
are that face of ``sm.light_view`` / ``sm.light_proj``, ``light_proj`` either one (4, 4)
for every face or (F, 4, 4)). For a single map, ``cascade_index`` is all 0
(:func:`single_map_cascades`).

The ratio is defined (finite, > 0) on *receivers*: covered pixels whose point is in front
of the light's face, inside its map and depth range, and whose geometric normal faces the
light (n . l > 0); it is NaN elsewhere. :func:`aliasing_summary` gives its median, 95th
percentile and the fraction undersampled per cascade, and :func:`edge_error_by_cascade` the
edge error of a technique against the reference per cascade (the compare report's
"Perspective aliasing" section, :func:`aliasing_markdown`). :func:`aliasing_picture` draws
the ratio with a log-scale colour map and a legend (``render --pictures``: aliasing.png).
"""
from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ..vocab.constants import DIRECTIONAL, LIGHT_TYPE_CODES, POINT
from ..vocab.errors import ParameterError
from .aliasing_kernels import CASCADE, CUBE_FACE, ONE_FACE, colour_codes, ratio_map
from .masks import DARK_THRESHOLD, cube_faces, dilate, shadow_boundary, to_light, valid_pixels
from .metrics import EDGE_BAND_PX
#: The picture's colour range: log2 of the ratio clipped to [-LOG2_RANGE, LOG2_RANGE] (1/16 .. 16).
LOG2_RANGE = 4.0
#: Colour map of the picture (log2 ratio -LOG2_RANGE, 0, +LOG2_RANGE): blue oversampled, pale
#: grey one texel per pixel, red undersampled (the end points of Moreland's cool-warm map).
COLD, NEUTRAL, WARM = (0.230, 0.299, 0.754), (0.865, 0.865, 0.865), (0.706, 0.016, 0.150)
#: Pixels without a receiver (background, outside the light's map, facing away from the light).
NO_RECEIVER_RGB = (0.25, 0.25, 0.25)
#: Height in pixels of the legend band under the picture; the picture is at least this wide.
LEGEND_HEIGHT, LEGEND_MIN_WIDTH = 52, 360


# ---------------------------------------------------------------------------------------
# Gradients of window coordinates and footprints


def window_gradients(points: np.ndarray, clip_from_world: np.ndarray, width: int, height: int):
    """World-space gradients of the window coordinates of ``points``.

    Args:
        points: (..., 3) float64 world points.
        clip_from_world: (4, 4), or (..., 4, 4) one matrix per point.
        width, height: the grid's size (columns, rows): pixels, or texels of a square map.
    Returns:
        (g_col, g_row, w): (..., 3) d col / d P and d row / d P in grid cells per world unit
        (col = (x_ndc + 1) width / 2, row = (1 - y_ndc) height / 2, row 0 at the top) and
        (...,) the clip w (> 0 in front of the camera; gradients are NaN where w <= 0).
    """
    p = np.asarray(points, dtype=np.float64)
    m = np.asarray(clip_from_world, dtype=np.float64)
    g_col, g_row, clip = _gradients_and_clip(p, m, width, height)
    return g_col, g_row, clip[..., 3]


def _gradients_and_clip(p: np.ndarray, m: np.ndarray, width: int, height: int):
    """:func:`window_gradients` of float64 ``p`` and ``m``, with the (..., 4) clip coordinates."""
    # Summed left to right, written out: np.einsum's order depends on its SIMD loop (the CPU).
    clip = ((m[..., :, 0] * p[..., 0, None] + m[..., :, 1] * p[..., 1, None]) + m[..., :, 2] * p[..., 2, None]) \
        + m[..., :, 3]
    w = clip[..., 3]
    safe = np.where(w > 0.0, w, np.nan)[..., None]
    row_w = m[..., 3, :3]
    gx = (m[..., 0, :3] - (clip[..., 0:1] / safe) * row_w) / safe
    gy = (m[..., 1, :3] - (clip[..., 1:2] / safe) * row_w) / safe
    return 0.5 * width * gx, -0.5 * height * gy, clip


def cells_per_area(g_a: np.ndarray, g_b: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """|(g_a x g_b) . n|: grid cells per world unit^2 on the plane of unit normal n, (...,)."""
    return np.abs(np.sum(np.cross(g_a, g_b) * np.asarray(normals, dtype=np.float64), axis=-1))


def pixel_footprint(points, normals, view_from_world, clip_from_view, width: int, height: int) -> np.ndarray:
    """World area (units^2) one camera pixel covers on each receiver plane.

    Args:
        points, normals: (..., 3) world points and unit plane normals.
        view_from_world, clip_from_view: (4, 4) the camera's matrices; width, height: image size.
    Returns (...,) float64; inf where the plane is seen edge-on, NaN behind the camera.
    """
    clip = np.asarray(clip_from_view, dtype=np.float64) @ np.asarray(view_from_world, dtype=np.float64)
    g_col, g_row, _ = window_gradients(points, clip, width, height)
    with np.errstate(divide="ignore"):
        return 1.0 / cells_per_area(g_col, g_row, normals)


def face_matrices(sm) -> np.ndarray:
    """(F, 4, 4) light clip_from_world of each face of ``sm`` (``light_proj`` (4, 4) or (F, 4, 4))."""
    views = np.asarray(sm.light_view, dtype=np.float64).reshape(-1, 4, 4)
    proj = np.asarray(sm.light_proj, dtype=np.float64)
    if proj.shape not in ((4, 4), (views.shape[0], 4, 4)):
        raise ParameterError(f"light_proj must be (4, 4) or ({views.shape[0]}, 4, 4), got {proj.shape}")
    return np.einsum("...ij,fjk->fik", proj, views) if proj.ndim == 2 else np.einsum("fij,fjk->fik", proj, views)


def single_map_cascades(shape) -> np.ndarray:
    """The ``cascade_index`` of a light without cascades: (H, W) int8 zeros (one map)."""
    return np.zeros(shape, dtype=np.int8)


def pixel_faces(gb, sm, cascade_index=None) -> np.ndarray:
    """(H, W) int64 face of the shadow map each pixel reads, -1 where none (see module docstring).

    ``cascade_index``: None for a light without cascades (one face, or a point light's cube),
    else an (H, W) integer array of face indices, -1 = none. ParameterError when it does not fit.
    """
    ci = _checked_cascades(gb, sm, cascade_index)
    if LIGHT_TYPE_CODES[sm.light_type] == POINT:
        return cube_faces(np.asarray(gb.position, dtype=np.float64) - np.asarray(sm.position, dtype=np.float64))
    if ci is None:
        return np.zeros(np.asarray(gb.mask).shape, dtype=np.int64)
    return ci.astype(np.int64)


def _checked_cascades(gb, sm, cascade_index):
    """``cascade_index`` as an integer array, checked against ``gb`` and ``sm`` (ParameterError
    when it does not fit, :func:`pixel_faces`); None for a point light or a single map."""
    shape = np.asarray(gb.mask).shape
    faces = int(np.asarray(sm.light_view).reshape(-1, 4, 4).shape[0])
    if LIGHT_TYPE_CODES[sm.light_type] == POINT:
        if cascade_index is not None:
            raise ParameterError("a point light's map has cube faces, not cascades: cascade_index must be None")
        return None
    if cascade_index is None:
        if faces != 1:
            raise ParameterError(f"the shadow map has {faces} cascades: give each pixel's cascade_index")
        return None
    ci = np.asarray(cascade_index)
    if ci.shape != shape or ci.dtype.kind not in "iu":
        raise ParameterError(f"cascade_index must be an integer array of the G-buffer's shape {shape}, got "
                             f"{ci.dtype} {ci.shape}")
    if ci.size and (int(ci.min()) < -1 or int(ci.max()) >= faces):
        raise ParameterError(f"cascade_index must be -1 (none) or a face of the {faces}-face map, got values in "
                             f"[{int(ci.min())}, {int(ci.max())}]")
    return ci


def texel_footprint(gb, sm, cascade_index=None) -> tuple:
    """World area (units^2) one shadow-map texel covers on each pixel's receiver plane.

    Returns (footprint, receiver): (H, W) float64 (NaN where ``receiver`` is False) and the
    (H, W) bool receivers (module docstring: covered, inside the face's map and depth range,
    geometric normal facing the light).
    """
    return _texel_footprint(sm, pixel_faces(gb, sm, cascade_index), face_matrices(sm),
                            np.asarray(gb.position, dtype=np.float64), np.asarray(gb.geometric_normal, dtype=np.float64),
                            np.asarray(gb.mask, dtype=bool))


def _texel_footprint(sm, face, mats, pos, normals, mask) -> tuple:
    """:func:`texel_footprint` of the pixels whose ``face`` (int64), float64 ``pos`` and
    ``normals`` and bool ``mask`` are given (any shape (...,)); ``mats``: face_matrices(sm)."""
    res = int(sm.resolution)
    # One face: its matrix for every pixel (broadcast, the same values as gathering it per pixel).
    m = mats[0] if mats.shape[0] == 1 else mats[np.maximum(face, 0)]  # (4, 4) or (..., 4, 4)
    g_u, g_v, clip = _gradients_and_clip(pos, m, res, res)
    w = clip[..., 3]
    safe = np.where(w > 0.0, w, 1.0)
    u = (clip[..., 0] / safe + 1.0) * 0.5 * res
    v = (1.0 - clip[..., 1] / safe) * 0.5 * res
    depth = 0.5 * clip[..., 2] / safe + 0.5
    receiver = mask & (face >= 0) & (w > 0.0) & (depth >= 0.0) & (depth <= 1.0)
    if LIGHT_TYPE_CODES[sm.light_type] != POINT:
        receiver &= (u >= 0.0) & (u < res) & (v >= 0.0) & (v < res)
    receiver &= np.sum(normals * to_light(sm, pos), axis=-1) > 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        area = 1.0 / cells_per_area(g_u, g_v, normals)
    receiver &= np.isfinite(area)
    return np.where(receiver, area, np.nan), receiver


def aliasing_map(gb, sm, cascade_index=None) -> np.ndarray:
    """The perspective-aliasing ratio of every pixel: camera pixels covered by one texel.

    Args:
        gb: the camera's G-buffer (``position``, ``geometric_normal``, ``mask``, the camera's
            ``view_from_world`` / ``clip_from_view``; the image size is ``mask.shape``).
        sm: the light's ShadowMap (``light_view`` (F, 4, 4), ``light_proj``, ``depth`` (F, R, R)).
        cascade_index: (H, W) int cascade of each pixel (-1 none), None without cascades.
    Returns:
        (H, W) float64 texel footprint / pixel footprint on the receiver plane (dimensionless;
        > 1 undersampled), NaN where there is no receiver (module docstring).
    """
    ci = _checked_cascades(gb, sm, cascade_index)
    kind = LIGHT_TYPE_CODES[sm.light_type]
    mode = CUBE_FACE if kind == POINT else ONE_FACE if ci is None else CASCADE
    # Towards the light (masks.to_light): a directional light's one direction, else its position.
    toward = to_light(sm, np.zeros((1, 3)))[0] if kind == DIRECTIONAL else np.zeros(3)
    light_pos = np.zeros(3) if kind == DIRECTIONAL else np.asarray(sm.position, dtype=np.float64)
    camera = np.asarray(gb.clip_from_view, dtype=np.float64) @ np.asarray(gb.view_from_world, dtype=np.float64)
    return ratio_map(gb.position, gb.geometric_normal, gb.mask, ci, face_matrices(sm), camera, light_pos, toward,
                     int(sm.resolution), mode, kind == DIRECTIONAL)


# ---------------------------------------------------------------------------------------
# Summaries: per cascade, and the edge error


def _stats(values: np.ndarray) -> dict:
    if values.size == 0:
        return {"pixels": 0, "median": None, "p95": None, "undersampled": None}
    return {"pixels": int(values.size), "median": float(np.median(values)), "p95": float(np.percentile(values, 95)),
            "undersampled": float(np.mean(values > 1.0))}


def _cascades_of(ratio, cascade_index):
    ci = single_map_cascades(ratio.shape) if cascade_index is None else np.asarray(cascade_index)
    if ci.shape != ratio.shape:
        raise ParameterError(f"cascade_index {ci.shape} does not match the aliasing map {ratio.shape}")
    return ci


def aliasing_summary(ratio: np.ndarray, cascade_index=None, valid=None) -> dict:
    """Median, 95th percentile and fraction undersampled (ratio > 1) of an :func:`aliasing_map`.

    Over the pixels where the ratio is finite (and ``valid``, an (H, W) bool, if given);
    ``per_cascade`` lists the same per cascade index >= 0 present. Values None when empty.
    """
    ratio = np.asarray(ratio, dtype=np.float64)
    ci = _cascades_of(ratio, cascade_index)
    sel = np.isfinite(ratio) if valid is None else np.isfinite(ratio) & np.asarray(valid, dtype=bool)
    out = _stats(ratio[sel])
    out["per_cascade"] = [{"cascade": int(c), **_stats(ratio[sel & (ci == c)])} for c in np.unique(ci[sel])
                          if c >= 0]
    return out


def measured_aliasing(gb, sm, cascade_index=None) -> tuple:
    """(ratio, summary): :func:`aliasing_map` and its :func:`aliasing_summary` over the pixels
    every metric measures (:func:`shadowlab.measure.masks.valid_pixels`: covered, in the light
    frustum, facing the light) -- the numbers of the compare report."""
    ratio = aliasing_map(gb, sm, cascade_index)
    ones = np.ones(ratio.shape)
    return ratio, aliasing_summary(ratio, cascade_index, valid_pixels(ones, ones, gb, sm, True)[0])


def edge_error_by_cascade(vis, reference, gb, sm, cascade_index=None, edge_band_px: int = EDGE_BAND_PX) -> list:
    """Edge error of ``vis`` against ``reference`` per cascade (the band of metrics.compare).

    The band is ``edge_band_px`` pixels around the reference's shadow boundary on compare's
    valid pixels (:func:`shadowlab.measure.masks.valid_pixels`); per cascade c >= 0 with band
    pixels: ``edge_pixels``, ``edge_mae`` (mean |vis - reference|) and ``edge_misclassified``
    (fraction whose binary decision differs from the reference's).
    """
    vis = np.asarray(vis, dtype=np.float64)
    ref = np.asarray(reference, dtype=np.float64)
    valid, _ = valid_pixels(vis, ref, gb, sm, True)
    band = dilate(shadow_boundary(ref, valid), int(edge_band_px)) & valid
    ci = _cascades_of(vis, cascade_index)
    wrong = (vis < DARK_THRESHOLD) != (ref < DARK_THRESHOLD)
    out = []
    for c in np.unique(ci[band]):
        sel = band & (ci == c)
        if c >= 0 and sel.any():
            out.append({"cascade": int(c), "edge_pixels": int(sel.sum()),
                        "edge_mae": float(np.mean(np.abs(vis[sel] - ref[sel]))),
                        "edge_misclassified": float(np.mean(wrong[sel]))})
    return out


def _fmt(x, spec=".3g"):
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def aliasing_markdown(summary: dict, runs) -> list:
    """Lines of the compare report's "Perspective aliasing" section: the ratio per cascade
    (``summary`` from :func:`aliasing_summary`) and each run's ``edge_by_cascade``."""
    lines = ["", "## Perspective aliasing", "",
             "Camera pixels covered by one shadow-map texel on the receiver (texel footprint / pixel footprint; "
             "> 1 = undersampled), over the measured pixels, per cascade (a light without cascades has one, 0).", "",
             "| cascade | pixels | median | p95 | undersampled % |", "|---|---|---|---|---|"]
    for c in summary["per_cascade"]:
        und = None if c["undersampled"] is None else 100.0 * c["undersampled"]
        lines.append(f"| {c['cascade']} | {c['pixels']} | {_fmt(c['median'])} | {_fmt(c['p95'])} | {_fmt(und, '.1f')} |")
    cascades = [c["cascade"] for c in summary["per_cascade"]]
    if cascades:
        lines += ["", "Edge error per cascade (edge MAE / misclassified %):", "",
                  "| run | " + " | ".join(f"cascade {c}" for c in cascades) + " |", "|---|" + "---|" * len(cascades)]
        for r in runs:
            by = {e["cascade"]: e for e in r.get("edge_by_cascade") or []}
            cells = [f"{_fmt(by[c]['edge_mae'], '.4f')} / {_fmt(100.0 * by[c]['edge_misclassified'], '.1f')}"
                     if c in by else "n/a" for c in cascades]
            lines.append(f"| {r['label']} | " + " | ".join(cells) + " |")
    return lines


# ---------------------------------------------------------------------------------------
# The picture


def _colour(t: np.ndarray) -> np.ndarray:
    """(..., 3) linear-interpolated colour of t in [-1, 1] (COLD, NEUTRAL, WARM)."""
    cold, neutral, warm = (np.array(c) for c in (COLD, NEUTRAL, WARM))
    t = np.clip(t, -1.0, 1.0)[..., None]
    return np.where(t < 0.0, neutral + (neutral - cold) * t, neutral + (warm - neutral) * t)


def _encode8(rgb: np.ndarray) -> np.ndarray:
    """Linear [0, 1] colours to the picture's uint8 codes (clipped, rounded half up)."""
    return (np.clip(rgb, 0, 1) * 255 + 0.5).astype(np.uint8)


def aliasing_picture(ratio: np.ndarray) -> np.ndarray:
    """aliasing.png: (H + LEGEND_HEIGHT, max(W, LEGEND_MIN_WIDTH), 3) uint8 sRGB.

    Each pixel's ratio on a log2 scale from 1/16 (blue) through 1 (grey) to 16 (red),
    clipped at the ends; pixels without a receiver dark grey; under it a labelled colour bar.
    The pixels are coloured by a kernel (:func:`shadowlab.measure.aliasing_kernels.colour_codes`:
    :func:`_colour` and :func:`_encode8`'s expressions, the same codes, without the ~0.1 GB of
    float64 temporaries of whole-image arrays).
    """
    ratio = np.asarray(ratio, dtype=np.float64)
    height, width = ratio.shape
    canvas_w = max(width, LEGEND_MIN_WIDTH)
    with ThreadPoolExecutor(1, thread_name_prefix="shadowlab-legend") as beside:
        # The legend beside the colours: in a fresh process most of its time is Pillow's import.
        legend = beside.submit(_legend, canvas_w)
        out = np.empty((height + LEGEND_HEIGHT, canvas_w, 3), dtype=np.uint8)
        no_receiver = _encode8(np.array(NO_RECEIVER_RGB))
        colour_codes(ratio, LOG2_RANGE, COLD, NEUTRAL, WARM, no_receiver, out)
        out[:height, width:] = no_receiver
        out[height:] = legend.result()
    return out


def _legend(canvas_w: int) -> np.ndarray:
    """(LEGEND_HEIGHT, canvas_w, 3) uint8: the picture's colour bar and its labels.

    Drawn on the band alone (nothing is drawn above it): the same pixels as drawing on the
    whole picture, without copying it in and out of Pillow."""
    # Pillow (imageio's PNG back end) draws the legend's text.
    from PIL import Image, ImageDraw

    legend = np.ones((LEGEND_HEIGHT, canvas_w, 3))
    left, right, top = 16, canvas_w - 16, 6
    ramp = np.linspace(-1.0, 1.0, right - left)
    legend[top:top + 12, left:right] = _colour(ramp)[None]
    image = Image.fromarray(_encode8(legend))
    draw = ImageDraw.Draw(image)
    for k in range(-int(LOG2_RANGE), int(LOG2_RANGE) + 1, 2):
        x = left + (k / LOG2_RANGE + 1.0) * 0.5 * (right - left - 1)
        draw.line([(x, top + 12), (x, top + 15)], fill=(0, 0, 0))
        label = f"1/{2 ** -k}" if k < 0 else f"{2 ** k}"
        draw.text((x - 3 * len(label), top + 16), label, fill=(0, 0, 0))
    draw.text((left, top + 28), "pixels per texel (log): blue oversampled, red undersampled",
              fill=(0, 0, 0))
    return np.asarray(image)


__all__ = ["window_gradients", "cells_per_area", "pixel_footprint", "texel_footprint", "face_matrices",
           "pixel_faces", "single_map_cascades", "aliasing_map", "aliasing_summary", "measured_aliasing", "edge_error_by_cascade",
           "aliasing_markdown", "aliasing_picture", "LOG2_RANGE"]
