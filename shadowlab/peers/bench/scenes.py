"""The benchmark scenes (small, heavy, bunny, grazing), the sweeps' sphere grids, and where
the test models are found (``--models``, ``SHADOWLAB_MODELS``, ``../shared/models``)."""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from ...core.scene import scene_from_dict
from ...demo import demo_scene_dict
from ...vocab.errors import ShadowlabError

SCENE_NAMES = ("small", "heavy", "bunny", "grazing")
# Model files the scenes load from the models folder.
SCENE_MODELS = {"bunny": "stanford-bunny.obj"}
# Environment variable naming the models folder (below --models, above ../shared/models).
MODELS_ENV = "SHADOWLAB_MODELS"
# Heavy scene: a floor and a GRID x GRID grid of icospheres of 20 * 4**SUBDIV triangles.
HEAVY_GRID = 7
HEAVY_SUBDIV = 5
# Sweep scenes: icospheres of 20 * 4**SWEEP_SPHERE_SUBDIV = 1280 triangles.
SWEEP_SPHERE_SUBDIV = 3

# The repository root when the package runs from a source checkout (shadowlab/peers/bench/).
_SOURCE_ROOT = Path(__file__).resolve().parents[3]


class MissingModel(ShadowlabError):
    """A benchmark scene needs a model file that is not in the models folder."""


def default_models_dir() -> Path | None:
    """The models folder when ``--models`` is not given: ``$SHADOWLAB_MODELS`` if set, else
    ``../shared/models`` relative to the current directory if it exists, else relative to
    the source checkout (the repository root above the package) if it exists, else None."""
    env = os.environ.get(MODELS_ENV)
    if env:
        return Path(env).expanduser().resolve()
    candidates = [Path.cwd().parent / "shared" / "models"]
    if (_SOURCE_ROOT / "pyproject.toml").is_file():  # not from an installed wheel
        candidates.append(_SOURCE_ROOT.parent / "shared" / "models")
    for folder in candidates:
        if folder.is_dir():
            return folder.resolve()
    return None


def resolve_models_dir(models=None) -> Path | None:
    """``models`` (the ``--models`` value) as a folder, or the default (may be None)."""
    return Path(models).expanduser().resolve() if models else default_models_dir()


def model_path(name: str, models_dir=None) -> Path:
    """Path of the model file scene ``name`` needs; :class:`MissingModel` (one line naming the
    file and ``--models``) if it is not there."""
    filename = SCENE_MODELS[name]
    folder = resolve_models_dir(models_dir)
    if folder is None:
        raise MissingModel(f"scene {name!r} needs {filename}, and no models folder was found "
                           f"(../shared/models from the current directory or the source checkout); "
                           f"pass --models DIR or set {MODELS_ENV}")
    path = folder / filename
    if not path.is_file():
        raise MissingModel(f"scene {name!r} needs {path}, which does not exist; "
                           f"pass --models DIR (the folder with {filename}) or set {MODELS_ENV}")
    return path


def check_models(names, models_dir=None) -> None:
    """:class:`MissingModel` if any scene of ``names`` needs a model that cannot be found."""
    for name in names:
        if name in SCENE_MODELS:
            model_path(name, models_dir)


def scene_dict(name: str, quick: bool = False, models_dir=None) -> dict:
    """Scene document of a benchmark scene; ``quick`` shrinks images, maps and meshes."""

    w, h, r = (160, 90, 256) if quick else (1280, 720, 2048)
    if name == "small":
        return demo_scene_dict(width=w, height=h, resolution=r)
    if name == "heavy":
        grid, subdiv = (2, 2) if quick else (HEAVY_GRID, HEAVY_SUBDIV)
        w, h, r = (160, 90, 256) if quick else (1920, 1080, 4096)
        spacing = 2.6
        meshes = [{"name": "floor", "primitive": "plane", "size": 40, "albedo": 0.75}]
        for i in range(grid):
            for j in range(grid):
                meshes.append({"name": f"sphere_{i}_{j}", "primitive": "icosphere", "radius": 1.0,
                               "subdivisions": subdiv, "albedo": [0.35, 0.55, 0.8],
                               "transform": {"translate": [(i - (grid - 1) / 2) * spacing, 1.0,
                                                           (j - (grid - 1) / 2) * spacing]}})
        return {"camera": {"eye": [0, 14, 20], "target": [0, 0, 0], "fov_y_deg": 45, "width": w, "height": h,
                           "near": 0.5, "far": 100},
                "light": {"type": "spot", "position": [-10, 22, 8], "target": [0, 0, 0], "fov_y_deg": 55,
                          "near": 5, "far": 60, "resolution": r, "size": 1.5},
                "meshes": meshes}
    if name == "bunny":
        path = model_path("bunny", models_dir)
        return {"camera": {"eye": [1.2, 1.1, 2.0], "target": [0, 0.6, 0], "width": w, "height": h, "fov_y_deg": 40},
                "light": {"type": "spot", "position": [1.5, 3.0, 1.0], "target": [0, 0.5, 0], "fov_y_deg": 50,
                          "near": 1.0, "far": 10.0, "resolution": r, "size": 0.2},
                "meshes": [{"primitive": "plane", "size": 4},
                           {"path": str(path), "transform": {"scale": 8.0, "translate": [0.1, -0.27, 0]}}]}
    if name == "grazing":
        # A directional light 10 degrees above the horizon over a large floor: long shadows,
        # acne-prone receivers, every texel stretched over many pixels.
        elevation = math.radians(10.0)
        direction = [-math.cos(elevation), math.sin(elevation), 0.3]
        dist = 25.0
        meshes = [{"name": "floor", "primitive": "plane", "size": 30, "albedo": 0.75}]
        for k, x in enumerate((-4.0, 0.0, 4.0)):
            meshes.append({"name": f"post_{k}", "primitive": "box", "extents": [0.5, 2.0, 0.5],
                           "transform": {"translate": [x, 1.0, 2.0 * k - 2.0]}})
        return {"camera": {"eye": [0, 6, 14], "target": [0, 0, 0], "fov_y_deg": 50, "width": w, "height": h},
                "light": {"type": "directional", "position": [d * dist for d in direction], "target": [0, 0, 0],
                          "half_extent": 16.0, "near": 1.0, "far": 50.0, "resolution": r,
                          "angular_size_deg": 1.0},
                "meshes": meshes}
    raise ShadowlabError(f"unknown benchmark scene {name!r}; choose from {', '.join(SCENE_NAMES)}")


def build_scene(name: str, quick: bool = False, models_dir=None):
    """The benchmark scene ``name`` as a :class:`~shadowlab.core.scene.Scene`."""
    return scene_from_dict(scene_dict(name, quick, models_dir), source=f"<bench:{name}>")


def scene_info(scene) -> dict:
    """Triangle count, image and map size and light type of a scene (for the report)."""
    cam = scene.camera
    return {"triangles": int(len(scene.triangles())), "width": cam.width, "height": cam.height,
            "resolution": scene.light.resolution, "light": scene.light.type}


def scene_order(name: str) -> int:
    """Sort key: the scenes in SCENE_NAMES order (a results.json reloaded has sorted keys)."""
    return SCENE_NAMES.index(name) if name in SCENE_NAMES else len(SCENE_NAMES)


def sphere_grid_triangles(target: int, subdiv: int = SWEEP_SPHERE_SUBDIV, extent: float = 10.0) -> np.ndarray:
    """(T, 3, 3) soup of about ``target`` triangles: a floor quad and a square grid of
    icospheres (20 * 4**subdiv triangles each) filling [-extent/2, extent/2]^2 in XZ."""
    import trimesh

    base = trimesh.creation.icosphere(subdivisions=subdiv, radius=1.0)
    sphere = np.asarray(base.vertices)[np.asarray(base.faces)]
    count = max(1, int(round((target - 2) / len(sphere))))
    side = int(math.ceil(math.sqrt(count)))
    spacing = extent / side
    radius = 0.4 * spacing
    idx = np.arange(count)
    centres = np.stack([(idx % side - (side - 1) / 2) * spacing, np.full(count, radius),
                        (idx // side - (side - 1) / 2) * spacing], axis=1)
    tris = (sphere[None] * radius + centres[:, None, None, :]).reshape(-1, 3, 3)
    h = extent
    floor = np.array([[[-h, 0, -h], [-h, 0, h], [h, 0, h]], [[-h, 0, -h], [h, 0, h], [h, 0, -h]]], dtype=np.float64)
    return np.concatenate([floor, tris])
