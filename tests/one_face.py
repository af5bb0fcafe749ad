"""Receivers for the one-face kernels' tests (tests/test_comparison.py, tests/test_filterable.py):
a spot and a directional scene, and G-buffers of points chosen to reach every branch a
vectorised row turns into a select (at the light, behind it, beyond far, off the map, off the
mask, zero normals, filters partly off the map's border)."""
from __future__ import annotations

import dataclasses

import numpy as np

import shadowlab as sl
from shadowlab.core.lightspace import light_space, texel_ray
from scenes import synthetic_gbuffer

SPOT = {
    "camera": {"eye": [6.0, 9.0, 8.0], "target": [0, 0.5, 0], "width": 8, "height": 8},
    "light": {"type": "spot", "position": [0.5, 12.0, 0.3], "target": [1.5, 0.0, 0.3], "fov_y_deg": 60,
              "near": 0.5, "far": 30.0, "resolution": 96},
    "meshes": [{"name": "floor", "primitive": "plane", "size": 40},
               {"name": "box", "primitive": "box", "extents": [2, 2, 2], "transform": {"translate": [0, 1, 0]}}],
}
DIRECTIONAL = {
    "camera": SPOT["camera"],
    "light": {"type": "directional", "position": [6.0, 8.0, 2.0], "target": [0, 0, 0], "half_extent": 6.0,
              "near": 1.0, "far": 25.0, "resolution": 96},
    "meshes": SPOT["meshes"],
}


def edge_points(sm, rng, n):
    """World points whose map position lies within two texels of the map's border (a box
    filter around them is partly off the map), at depths inside the light's range."""
    light = light_space(sm)
    res = sm.resolution
    points = []
    for _ in range(n):
        near_edge = rng.choice([0.3, 1.4, res - 0.4, res - 1.7])
        u, v = (near_edge, rng.uniform(0, res)) if rng.random() < 0.5 else (rng.uniform(0, res), near_edge)
        ox, oy, oz, dx, dy, dz = texel_ray(light, 0, u, v)
        t = rng.uniform(1.1 * sm.near, 0.9 * sm.far)  # the linear depth: the ray direction has view z -1
        points.append([ox + t * dx, oy + t * dy, oz + t * dz])
    return np.array(points)


def receivers(light_position, rng, rows=7, cols=61, sm=None):
    """A (rows, cols) G-buffer: points on and above the floor and the box, with random unit
    normals, plus points at the light itself, behind it, beyond the far plane and off the
    map's sides, a few off the coverage mask, and a few with zero normals."""
    n = rows * cols
    points = np.column_stack([rng.uniform(-7, 7, n), rng.choice([0.0, 2.0, 1.0], n) * rng.uniform(0.9, 1.0, n),
                              rng.uniform(-7, 7, n)])
    k = n // 10
    points[:k] = np.asarray(light_position)  # the light direction's 0-length case
    points[k:2 * k] = np.asarray(light_position) + [0.0, 5.0, 0.0]  # behind a spot light (w <= 0)
    points[2 * k:3 * k, 1] = -60.0  # beyond the far plane
    points[3 * k:4 * k, 0] = 40.0  # off the map's side
    if sm is not None:
        points[5 * k:7 * k] = edge_points(sm, rng, 2 * k)  # filters partly off the map
    normals = rng.normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    normals[4 * k:4 * k + 5] = 0.0
    order = rng.permutation(n)
    gb = synthetic_gbuffer(points[order], normals[order])
    gb = dataclasses.replace(gb, **{name: getattr(gb, name).reshape((rows, cols) + getattr(gb, name).shape[2:])
                                    for name in ("position", "normal", "geometric_normal", "albedo", "depth",
                                                 "linear_depth", "triangle_id", "mesh_id", "mask")})
    gb.mask[rng.random((rows, cols)) < 0.1] = False
    return gb


def one_face_case(doc, depth_format, seed, edges=False):
    """The shadow map of scene ``doc`` in ``depth_format`` and a G-buffer of :func:`receivers`
    (with ``edges``: some whose filters leave the map)."""
    doc = {**doc, "light": {**doc["light"], "depth_format": depth_format}}
    sm = sl.render_shadow_map(sl.scene_from_dict(doc))
    return sm, receivers(doc["light"]["position"], np.random.default_rng(seed), sm=sm if edges else None)
