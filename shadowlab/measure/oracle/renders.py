"""shadowlab's side of a check: its buffer of each kind, and the same buffers rendered with
the image or the light's map moved by a sub-texel offset (the half-texel candidates)."""
from __future__ import annotations

import dataclasses
import warnings

import numpy as np

from ...core.cascaded import CascadedShadowMap
from ...core.buffers import caster_triangles, scene_triangle_ids
from ...core.depthformat import store_depth
from ...core.raster import rasterize
from ...core.techniques import visibility


def shift_matrix(du: float, dv: float, width: int, height: int) -> np.ndarray:
    """Clip-space matrix that moves the image by (du, dv) pixels (u along columns, v along
    rows downwards): a point at (u, v) lands at (u + du, v + dv)."""
    s = np.eye(4)
    s[0, 3] = 2.0 * du / width
    s[1, 3] = -2.0 * dv / height
    return s


def shifted_shadow_map(scene, sm, du: float, dv: float):
    """The light's map rendered with its image moved by (du, dv) texels, looked up as usual:
    what a renderer with a half-texel viewport offset (D3D9-style pixel centres) stores."""
    if isinstance(sm, CascadedShadowMap):  # every cascade moved by (du, dv) of its own texels
        return dataclasses.replace(sm, maps=tuple(shifted_shadow_map(scene, m, du, dv) for m in sm.maps))
    r = sm.resolution
    proj = shift_matrix(du, dv, r, r) @ sm.light_proj
    tris, kept = caster_triangles(scene, sm.caster_faces)  # the faces their light pass draws
    res = [rasterize(tris, view, proj, r, r) for view in sm.light_view]
    triangle_id = np.stack([x.triangle_id for x in res])
    depth, second_depth, linear_depth = store_depth(  # as the light's depth buffer stores it
        np.stack([x.depth for x in res]), np.stack([x.second_depth for x in res]),
        np.stack([x.linear_depth for x in res]), triangle_id, proj, sm.depth_format)
    return dataclasses.replace(sm, depth=depth, second_depth=second_depth, linear_depth=linear_depth,
                               triangle_id=scene_triangle_ids(triangle_id, kept))


def shifted_camera_depth(scene, du: float, dv: float) -> np.ndarray:
    """The camera's window depth (H, W) rendered with the image moved by (du, dv) pixels."""
    cam = scene.camera
    proj = shift_matrix(du, dv, cam.width, cam.height) @ cam.clip_from_view
    return rasterize(scene.triangles(), cam.view_from_world, proj, cam.width, cam.height).depth


def our_buffer(kind: str, gb, sm, technique: str, params: dict) -> np.ndarray:
    """shadowlab's buffer of ``kind``: visibility (H, W), G-buffer depth (H, W) or the
    light's depth map ((R, R), or (6, R, R) for a point light)."""
    if kind == "visibility":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return visibility(gb, sm, technique, **params).astype(np.float64)
    if kind == "depth":
        return gb.depth.astype(np.float64)
    return (sm.depth[0] if sm.faces == 1 else sm.depth).astype(np.float64)
