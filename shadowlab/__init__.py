"""shadowlab: real-time shadow techniques on a CPU rasterizer, measured against ray-traced truth.

The pipeline is five composable functions over plain arrays and dataclasses::

    scene = load_scene("scene.json")
    sm = render_shadow_map(scene)         # light pass
    gb = render_gbuffer(scene)            # camera pass
    vis = visibility(gb, sm, "hard")      # (H, W) float32, 1 = lit
    img = shade(scene, gb, vis)           # (H, W, 3) float32 linear RGB
"""
__version__ = "0.1.0"

from .buffers import GBuffer, ShadowMap, interpolate, render_gbuffer, render_shadow_map  # noqa: E402
from .errors import (MeshError, OutputError, ParameterError, ResourceError, SceneError,  # noqa: E402
                     ShadowlabError)
from .raster import rasterize  # noqa: E402
from .scene import Camera, Light, Mesh, Scene, build_mesh, load_scene, scene_from_dict  # noqa: E402
from .shading import shade  # noqa: E402
from .techniques import TECHNIQUE_PARAMS, ShadowlabWarning, technique_names, visibility  # noqa: E402
from .warmup import warmup  # noqa: E402


def reference_visibility(scene, gb, samples=1, seed=0, **kwargs):
    """Ray-traced reference visibility (needs the oracle extra: ``pip install shadowlab[oracle]``)."""
    from .reference import reference_visibility as _reference

    return _reference(scene, gb, samples=samples, seed=seed, **kwargs)


__all__ = ["Camera", "Light", "Mesh", "Scene", "GBuffer", "ShadowMap", "load_scene", "scene_from_dict", "build_mesh",
           "render_shadow_map", "render_gbuffer", "interpolate", "rasterize", "visibility", "shade",
           "reference_visibility", "warmup", "technique_names", "TECHNIQUE_PARAMS", "ShadowlabError", "SceneError", "MeshError",
           "ParameterError", "ResourceError", "OutputError", "ShadowlabWarning"]
