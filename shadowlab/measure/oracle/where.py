"""Where a difference lies: named pixel regions of a buffer and the share of the differing
pixels in each (the masks themselves come from :mod:`shadowlab.measure.masks`)."""
from __future__ import annotations

import math

import numpy as np

from ..masks import depth_jumps, dilate, label_edges, n_dot_l, outside_light_frustum, to_light

# Region widths and thresholds (pixels / texels, degrees, relative depth).
EDGE_BAND_PX = 1
PENUMBRA_BAND_PX = 1
GRAZING_DEG = 75.0
DEPTH_JUMP_REL = 0.02
# The regions' names in the printed verdict.
REGION_LABELS = {"edge_band": "edge band", "penumbra": "penumbra", "grazing": "grazing angles",
                 "outside_light_frustum": "outside the light frustum", "background": "background",
                 "interior": "interior"}


def _band(mask: np.ndarray, px: int) -> np.ndarray:
    """``mask`` grown by ``px`` pixels through 4-neighbours (a diamond)."""
    return dilate(mask, px, neighbours=4)


def regions(kind: str, gb=None, sm=None, ours=None, scene=None) -> dict:
    """Named boolean masks of where a difference can lie (they may overlap).

    Camera kinds (visibility, depth): ``background`` (nothing drawn), ``edge_band``
    (within EDGE_BAND_PX of a mesh boundary, silhouette or depth crease), ``grazing`` (the
    surface seen at more than GRAZING_DEG from its normal: by the light for visibility, by
    the camera for depth); visibility adds ``penumbra`` (ours strictly between 0 and 1, or
    within PENUMBRA_BAND_PX of a lit/shadow boundary) and ``outside_light_frustum``.
    shadow_map: ``background``, ``edge_band``, ``grazing`` (from the light) over the map.
    ``interior`` is everything covered and in none of the others.
    """
    cos_grazing = math.cos(math.radians(GRAZING_DEG))
    out = {}
    if kind == "shadow_map":
        tid = sm.triangle_id
        covered = tid >= 0
        mesh_of_triangle = scene.triangle_mesh_id()
        labels = np.full(tid.shape, -1) if len(mesh_of_triangle) == 0 else \
            np.where(covered, mesh_of_triangle[np.maximum(tid, 0)], -1)
        out["background"] = ~covered
        out["edge_band"] = _band(label_edges(labels) | depth_jumps(sm.linear_depth, DEPTH_JUMP_REL),
                                 EDGE_BAND_PX) & covered
        tris = scene.triangles()
        if len(tris):
            normals = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
            normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
            centroids = tris.mean(axis=1)
            n = normals[np.maximum(tid, 0)]
            toward = to_light(sm, centroids[np.maximum(tid, 0)])
            out["grazing"] = covered & (np.abs(np.sum(n * toward, axis=-1)) < cos_grazing)
        else:
            out["grazing"] = np.zeros(covered.shape, dtype=bool)
    else:
        covered = gb.mask
        out["background"] = ~covered
        # The band reaches one band width into the background (the far side of a silhouette).
        out["edge_band"] = _band(label_edges(gb.mesh_id) | depth_jumps(gb.linear_depth, DEPTH_JUMP_REL),
                                 EDGE_BAND_PX) & _band(covered, EDGE_BAND_PX)
        if kind == "visibility":
            cosine = n_dot_l(gb, sm)
        else:
            p = gb.position.astype(np.float64)
            toward = np.asarray(gb.eye, dtype=np.float64) - p
            toward /= np.maximum(np.linalg.norm(toward, axis=-1, keepdims=True), 1e-300)
            cosine = np.sum(gb.geometric_normal.astype(np.float64) * toward, axis=-1)
        out["grazing"] = covered & (np.abs(cosine) < cos_grazing)
        if kind == "visibility":
            soft = (ours > 0.0) & (ours < 1.0)
            lit = ours >= 1.0
            boundary = label_edges(lit, valid=covered)
            out["penumbra"] = _band(soft | boundary, PENUMBRA_BAND_PX) & covered
            out["outside_light_frustum"] = outside_light_frustum(gb, sm)
    others = np.zeros(covered.shape, dtype=bool)
    for name, mask in out.items():
        if name != "background":
            others |= mask
    out["interior"] = covered & ~others
    return out


def where_summary(differ: np.ndarray, region_masks: dict) -> dict:
    """Per region: pixels, differing pixels, their rate and their share of all differences."""
    total = int(differ.sum())
    out = {}
    for name, mask in region_masks.items():
        n = int(mask.sum())
        d = int((differ & mask).sum())
        out[name] = {"pixels": n, "differ": d, "rate": d / n if n else 0.0, "share": d / total if total else 0.0}
    return out
