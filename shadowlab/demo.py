"""The built-in demo scene: a floor, a box and a sphere under a spot light (no files needed)."""
from __future__ import annotations

from .core.scene import Scene, scene_from_dict


def demo_scene_dict(width: int = 1280, height: int = 720, resolution: int = 2048) -> dict:
    """The demo scene as a scene-file document (see docs/scene-format.md); ~5k triangles."""
    return {
        "camera": {"eye": [6.0, 4.5, 8.0], "target": [0.0, 0.6, 0.0], "up": [0, 1, 0], "fov_y_deg": 40,
                   "width": width, "height": height, "near": 0.1, "far": 60},
        "light": {"type": "spot", "position": [-4.0, 7.0, 3.0], "target": [0.0, 0.0, 0.0], "up": [0, 1, 0],
                  "fov_y_deg": 70, "near": 1.0, "far": 30, "resolution": resolution, "size": 0.6,
                  "intensity": 1.0},
        "meshes": [
            {"name": "floor", "primitive": "plane", "size": 14, "albedo": 0.75},
            {"name": "box", "primitive": "box", "extents": [1.2, 1.6, 1.2],
             "transform": {"translate": [-0.6, 0.8, -0.4], "rotate_deg": [0, 25, 0]}, "albedo": [0.8, 0.45, 0.3]},
            {"name": "sphere", "primitive": "icosphere", "radius": 0.8, "subdivisions": 4,
             "transform": {"translate": [1.6, 1.0, 0.9]}, "albedo": [0.35, 0.55, 0.8]},
            {"name": "pillar", "primitive": "box", "extents": [0.3, 2.4, 0.3],
             "transform": {"translate": [-2.2, 1.2, 1.6]}, "albedo": 0.7},
        ],
    }


def demo_scene(**kwargs) -> Scene:
    return scene_from_dict(demo_scene_dict(**kwargs), source="<demo>")
