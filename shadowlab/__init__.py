"""shadowlab: real-time shadow techniques on a CPU rasterizer, measured against ray-traced truth.

The pipeline is five composable functions over plain arrays and dataclasses::

    scene = load_scene("scene.json")
    sm = render_shadow_map(scene)         # light pass (render_light: also a directional light's cascades)
    gb = render_gbuffer(scene)            # camera pass
    vis = visibility(gb, sm, "hard")      # (H, W) float32, 1 = lit
    img = shade(scene, gb, vis)           # (H, W, 3) float32 linear RGB

The package is layered (docs/architecture.md): ``vocab`` (names, parameters, patterns) ->
``core`` (scene, raster, buffers, techniques, shading) -> ``measure`` (ray-traced reference,
metrics, reports, oracle) -> front ends (this module, ``pipeline``, ``cli``, ``peers``).
This module is a front end: it may import from every layer.
"""
import importlib
import sys
import types

from .core.buffers import GBuffer, ShadowMap, render_gbuffer, render_shadow_map
from .core.interpolation import interpolate
from .core.cascaded import CascadedShadowMap, CascadeMatrices, cascade_matrices, render_light, select_cascades
from .core.cascades import Cascades
from .core.raster import rasterize
from .core.scene import Camera, Light, Mesh, Scene, build_mesh, load_scene, scene_from_dict
from .core.engine_filter import EngineFilter, engine_filter, load_preset, load_technique_file, preset_names
from .core.pool import release as release_buffers
from .core.shading import shade
from .core.techniques import visibility
from .vocab.constants import __version__
from .vocab.errors import MeshError, OutputError, ParameterError, ResourceError, SceneError, ShadowlabError
from .vocab.params import TECHNIQUE_PARAMS, ShadowlabWarning, technique_names
from .warmup import warmup

#: Public names whose modules are imported on their first use (PEP 562 ``__getattr__``): the
#: ray tracer, the oracle and the sweep machinery (~35 modules) are not needed to render, and
#: every ``shadowlab`` command imports this package first. tests/test_architecture.py checks
#: these imports as module-level ones.
LAZY_IMPORTS = {"reference_visibility": "shadowlab.measure.reference", "check": "shadowlab.checking",
                "sweep": "shadowlab.sweep", "tune": "shadowlab.sweep"}


def __getattr__(name):
    module = LAZY_IMPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(LAZY_IMPORTS))


class _Package(types.ModuleType):
    """This package's module type: loading the subpackage ``shadowlab.sweep`` binds it as the
    package's attribute ``sweep``, which is the function ``sweep`` (as documented)."""

    def __setattr__(self, name, value):
        if isinstance(value, types.ModuleType) and LAZY_IMPORTS.get(name) == value.__name__:
            value = getattr(value, name)
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package

__all__ = ["Camera", "Light", "Mesh", "Scene", "GBuffer", "ShadowMap", "load_scene", "scene_from_dict", "build_mesh",
           "render_shadow_map", "render_gbuffer", "interpolate", "rasterize", "visibility", "shade",
           "reference_visibility", "warmup", "technique_names", "TECHNIQUE_PARAMS", "ShadowlabError", "SceneError",
           "MeshError", "ParameterError", "ResourceError", "OutputError", "ShadowlabWarning", "__version__",
           "sweep", "tune", "check", "Cascades", "CascadedShadowMap", "CascadeMatrices", "cascade_matrices",
           "render_light", "select_cascades", "EngineFilter", "engine_filter", "load_preset", "load_technique_file",
           "preset_names", "release_buffers"]
