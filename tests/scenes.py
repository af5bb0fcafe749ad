"""Small scenes with known answers, shared by the technique tests."""
from __future__ import annotations

import math

import numpy as np

import shadowlab as sl
from shadowlab.core.buffers import GBuffer, ShadowMap


def grazing_scene(elevation_deg=15.0, resolution=1024, width=160, height=120, box=True):
    """A floor lit by a directional light at a grazing elevation, with a box standing on it."""
    e = math.radians(elevation_deg)
    to_light = np.array([math.cos(e), math.sin(e), 0.3])
    to_light /= np.linalg.norm(to_light)
    meshes = [{"name": "floor", "primitive": "plane", "size": 10}]
    if box:
        meshes.append({"name": "box", "primitive": "box", "extents": [1.5, 1.5, 1.5],
                       "transform": {"translate": [0, 0.75, 0]}})
    return sl.scene_from_dict({
        "camera": {"eye": [0, 9, 7], "target": [0, 0, 0], "width": width, "height": height, "fov_y_deg": 45},
        "light": {"type": "directional", "position": (to_light * 12).tolist(), "target": [0, 0, 0],
                  "half_extent": 7, "near": 1, "far": 25, "resolution": resolution},
        "meshes": meshes})


def parallel_squares_scene(occluder_height=1.0, light_height=4.0, occluder_side=1.0, light_size=0.6,
                           resolution=1024, image=200):
    """A square occluder parallel to the floor, under a square spot light looking straight down."""
    return sl.scene_from_dict({
        "camera": {"eye": [0, 6, 0.001], "target": [0, 0, 0], "up": [0, 0, -1], "width": image, "height": image,
                   "fov_y_deg": 40},
        "light": {"type": "spot", "position": [0, light_height, 0], "target": [0, 0, 0], "up": [0, 0, -1],
                  "fov_y_deg": 60, "near": 0.5, "far": 10, "resolution": resolution, "size": light_size},
        "meshes": [{"name": "floor", "primitive": "plane", "size": 8},
                   {"name": "occluder", "primitive": "plane", "size": occluder_side,
                    "transform": {"translate": [0, occluder_height, 0]}}]})


def parallel_squares_closed_form(points, occluder_height, light_height, occluder_side, light_size):
    """Visibility of floor points under the parallel-squares configuration (separable in x and z).

    The occluder, projected from a floor point onto the light's plane, is an axis-aligned
    square; the visible fraction is 1 - overlap_x * overlap_z / light_size**2.
    """
    scale = light_height / occluder_height

    def covered_fraction(c):
        a = c + (-occluder_side / 2 - c) * scale
        b = c + (occluder_side / 2 - c) * scale
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        return np.clip(np.minimum(hi, light_size / 2) - np.maximum(lo, -light_size / 2), 0, None) / light_size

    return 1.0 - covered_fraction(points[..., 0]) * covered_fraction(points[..., 2])


def synthetic_shadow_map(depth, light_view, light_proj, light_type="directional", near=1.0, far=10.0):
    """A one-face ShadowMap around a hand-made (R, R) depth array."""
    depth = np.asarray(depth, dtype=np.float32)[None]
    return ShadowMap(depth=depth, second_depth=np.ones_like(depth), linear_depth=np.full_like(depth, np.inf),
                     triangle_id=np.zeros(depth.shape, dtype=np.int32), light_view=np.asarray(light_view)[None],
                     light_proj=np.asarray(light_proj), light_type=light_type, near=near, far=far,
                     position=np.linalg.inv(light_view)[:3, 3], size=0.0, angular_size_deg=0.0)


def synthetic_gbuffer(points, normals):
    """A (1, N) GBuffer of world points with their geometric normals."""
    points = np.asarray(points, dtype=np.float32).reshape(1, -1, 3)
    normals = np.asarray(normals, dtype=np.float32).reshape(1, -1, 3)
    n = points.shape[1]
    return GBuffer(position=points, normal=normals, geometric_normal=normals, albedo=np.ones_like(points),
                   depth=np.full((1, n), 0.5, np.float32), linear_depth=np.ones((1, n), np.float32),
                   triangle_id=np.zeros((1, n), np.int32), mesh_id=np.zeros((1, n), np.int32),
                   mask=np.ones((1, n), bool), eye=np.zeros(3), view_from_world=np.eye(4), clip_from_view=np.eye(4))
