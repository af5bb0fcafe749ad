"""Shadow visibility techniques: G-buffer + shadow map -> (H, W) float32 visibility, 1 = lit.

One module per family, each a Numba kernel over the whole G-buffer (rows in parallel)
beside a thin wrapper: ``comparison`` (hard, bias, pcf), ``second_depth``, ``pcss`` and
``filterable`` (vsm, esm); ``receiver`` holds the per-pixel steps they share. Kernels take
three records (the G-buffer's ``Surfaces``, the light's ``LightSpace``, the technique's
settings) and the map arrays.

``visibility(gb, sm, name, **params)`` checks the name and parameters against
``TECHNIQUE_PARAMS`` (shadowlab.vocab.params) and the buffers' shapes, then runs the
technique. Points outside the light frustum are lit; lookups off a spot/directional map are
lit and never blockers (docs/techniques.md).

May import: ``shadowlab.vocab`` and ``shadowlab.core``.
"""
from __future__ import annotations

import numpy as np

from ...vocab.constants import LIGHT_FACES
from ...vocab.errors import ParameterError
from ...vocab.params import check_params
from ..buffers import GBuffer, ShadowMap
from .comparison import bias, hard, pcf
from .filterable import esm, vsm
from .pcss import pcss
from .second_depth import second_depth

TECHNIQUE_FUNCTIONS = {"hard": hard, "bias": bias, "second_depth": second_depth, "pcf": pcf, "pcss": pcss,
                       "vsm": vsm, "esm": esm}


def check_buffers(gb, sm) -> None:
    """Raise ParameterError unless ``gb`` and ``sm`` are a GBuffer and a ShadowMap whose arrays
    have the shapes and dtypes the kernels index (so no kernel reads out of bounds)."""
    if not isinstance(gb, GBuffer):
        raise ParameterError(f"expected a GBuffer, got {type(gb).__name__}")
    if not isinstance(sm, ShadowMap):
        raise ParameterError(f"expected a ShadowMap, got {type(sm).__name__}")
    mask = np.asarray(gb.mask)
    if mask.ndim != 2 or mask.dtype != np.bool_:
        raise ParameterError(f"GBuffer.mask must be an (H, W) bool array, got {mask.dtype} {mask.shape}")
    for name in ("position", "geometric_normal"):
        a = getattr(gb, name)
        if not isinstance(a, np.ndarray) or a.shape != mask.shape + (3,) or a.dtype != np.float32:
            raise ParameterError(f"GBuffer.{name} must be an {mask.shape + (3,)} float32 array, got "
                                 f"{getattr(a, 'dtype', type(a).__name__)} {getattr(a, 'shape', '')}")
    faces = LIGHT_FACES.get(sm.light_type)
    if faces is None:
        raise ParameterError(f"ShadowMap.light_type must be one of {', '.join(LIGHT_FACES)}, got {sm.light_type!r}")
    for name in ("depth", "second_depth", "linear_depth"):
        a = getattr(sm, name)
        if not isinstance(a, np.ndarray) or a.ndim != 3 or a.shape[0] != faces or a.shape[1] != a.shape[2] \
                or a.shape[1] < 1:
            raise ParameterError(f"ShadowMap.{name} of a {sm.light_type} light must be ({faces}, R, R), "
                                 f"got {getattr(a, 'shape', type(a).__name__)}")
    if np.shape(sm.light_view) != (faces, 4, 4) or np.shape(sm.light_proj) != (4, 4):
        raise ParameterError(f"ShadowMap.light_view must be ({faces}, 4, 4) and light_proj (4, 4), got "
                             f"{np.shape(sm.light_view)} and {np.shape(sm.light_proj)}")


def visibility(gb, sm, technique: str = "hard", **params) -> np.ndarray:
    """Shadow visibility of every G-buffer pixel: (H, W) float32 in [0, 1], 1 = lit, 1 on background.

    Args:
        gb: the camera G-buffer (:func:`shadowlab.render_gbuffer`).
        sm: the light's shadow map (:func:`shadowlab.render_shadow_map`).
        technique: one of ``technique_names()``; parameters as in ``TECHNIQUE_PARAMS``.
    """
    full = check_params(technique, params)
    check_buffers(gb, sm)
    return TECHNIQUE_FUNCTIONS[technique](gb, sm, **full)
