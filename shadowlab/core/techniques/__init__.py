"""Shadow visibility techniques: G-buffer + shadow map -> (H, W) float32 visibility, 1 = lit.

One module per family, each a Numba kernel over ranges of G-buffer rows (run in parallel by
``core.parallel.run_items``)
beside a thin wrapper: ``comparison`` (hard, bias, pcf), ``second_depth``, ``pcss`` and
``filterable`` (vsm, esm), ``moments`` (evsm2, evsm4, msm); ``receiver`` holds the per-pixel steps they share. Kernels take
three records (the G-buffer's ``Surfaces``, the light's ``LightSpace``, the technique's
settings) and the map arrays.

``visibility(gb, sm, name, **params)`` checks the name and parameters against
``TECHNIQUE_PARAMS`` (shadowlab.vocab.params) and the buffers (:func:`check_buffers`: the
shapes, dtypes and values every kernel indexes, and that both come from one scene), then
runs the technique. Points outside the light frustum are lit; lookups off a spot/directional map are
lit and never blockers (docs/techniques.md).

May import: ``shadowlab.vocab`` and ``shadowlab.core``.
"""
from __future__ import annotations

import dataclasses
import numbers

import numpy as np
from numba import njit

from ...vocab.constants import LIGHT_FACES, MAX_COORDINATE
from ...vocab.errors import ParameterError, show
from ...vocab.params import check_params
from ...vocab.transforms import cube_face_views
from ..buffers import TECHNIQUE_BYTES_PER_TEXEL, GBuffer, ShadowMap
from ..cascaded import CascadedShadowMap, cascade_visibility
from ..depthformat import check_depth_format
from ..engine_filter import as_engine_filter
from ..memory import check_bytes
from ..parallel import run_items
from .comparison import bias, hard, pcf
from .engine import engine_visibility
from .engine_pcss import pcss_visibility
from .filterable import esm, vsm
from .moments import evsm2, evsm4, msm
from .pcss import pcss
from .second_depth import second_depth

TECHNIQUE_FUNCTIONS = {"hard": hard, "bias": bias, "second_depth": second_depth, "pcf": pcf, "pcss": pcss,
                       "vsm": vsm, "esm": esm, "evsm2": evsm2, "evsm4": evsm4, "msm": msm}


def _describe(a) -> str:
    return f"{a.dtype} {a.shape}" if isinstance(a, np.ndarray) else type(a).__name__


# The two scans below run once per buffer (``_mark_checked``) and are memory bound: ranges of
# rows on threads (parallel.run_items), each row first reduced without branches (so LLVM can
# vectorise it), and searched for its first bad column only when it has one.
@njit(cache=True, nogil=True)
def _bad_columns(position, normal, mask, limit, out, row_lo, row_hi):
    """For rows [row_lo, row_hi), the first covered column whose position or normal is not
    finite or beyond ``limit`` (-1 if none), into ``out`` (H,)."""
    width = mask.shape[1]
    for row in range(row_lo, row_hi):
        out[row] = -1
        bad = False
        for col in range(width):
            ok = True
            for k in range(3):
                ok &= (abs(position[row, col, k]) <= limit) & (abs(normal[row, col, k]) <= limit)
            bad |= mask[row, col] & (not ok)
        if bad:
            for col in range(width):
                ok = True
                for k in range(3):
                    ok &= (abs(position[row, col, k]) <= limit) & (abs(normal[row, col, k]) <= limit)
                if mask[row, col] and not ok:
                    out[row] = col
                    break


@njit(cache=True, nogil=True)
def _bad_map_rows(depth, second, linear, out, fr_lo, fr_hi):
    """For (face, row) lines [fr_lo, fr_hi) of the maps (line = face * R + row): True where a
    depth is outside [0, 1] or a linear depth negative (NaN included)."""
    n = depth.shape[1]
    for fr in range(fr_lo, fr_hi):
        f, r = fr // n, fr % n
        bad = False
        for c in range(n):
            d, s, z = depth[f, r, c], second[f, r, c], linear[f, r, c]
            bad |= not ((0.0 <= d) & (d <= 1.0) & (0.0 <= s) & (s <= 1.0) & (z >= 0.0))
        out[fr] = bad


def _real(value, name, lo=None, hi=None) -> float:
    real = isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))
    if not real or not (abs(value) <= MAX_COORDINATE) or (lo is not None and value < lo) or \
            (hi is not None and value > hi):
        raise ParameterError(f"{name} must be a finite number{'' if lo is None else f' >= {lo}'}"
                             f"{'' if hi is None else f' <= {hi}'}, got {show(value)}")
    return float(value)


def _check_light_projection(p, light_type) -> None:
    """The projection a kernel assumes for ``light_type``: glOrtho (directional) or gluPerspective
    (spot, point: square, 90 degrees for a cube face; off-centre allowed), with 0 < near < far."""
    if light_type == "directional":
        shape_ok = np.array_equal(p[3], [0.0, 0.0, 0.0, 1.0]) and not p[0, 1] and not p[0, 2] and not p[1, 0] \
            and not p[1, 2] and not p[2, 0] and not p[2, 1] and p[2, 2] != 0.0
        near, far = ((p[2, 3] + 1.0) / p[2, 2], (p[2, 3] - 1.0) / p[2, 2]) if shape_ok else (0.0, 0.0)
        kind = "a glOrtho projection"
    else:
        shape_ok = np.array_equal(p[3], [0.0, 0.0, -1.0, 0.0]) and not p[0, 1] and not p[0, 3] and not p[1, 0] \
            and not p[1, 3] and not p[2, 0] and not p[2, 1] and p[2, 2] not in (1.0, -1.0)
        if light_type == "point":
            shape_ok = shape_ok and abs(p[0, 0] - 1.0) < 1e-12 and abs(p[1, 1] - 1.0) < 1e-12
        near, far = (p[2, 3] / (p[2, 2] - 1.0), p[2, 3] / (p[2, 2] + 1.0)) if shape_ok else (0.0, 0.0)
        kind = "a 90-degree square gluPerspective" if light_type == "point" else "a gluPerspective projection"
    if not shape_ok or p[0, 0] == 0.0 or p[1, 1] == 0.0 or not (np.isfinite(far) and far > near > 0.0):
        raise ParameterError(f"ShadowMap.light_proj of a {light_type} light must be {kind} with 0 < near < far")


MAP_VALUES = ("depth", "second_depth", "linear_depth")


def _values_checked(obj, names) -> bool:
    """True when these very arrays of ``obj`` had their values checked (a scan of every pixel or
    texel is made once per buffer: replace an array, e.g. with dataclasses.replace, and it is
    checked again; change one in place and it is not)."""
    seen = obj.__dict__.get("_checked_arrays", {}).get(names)
    return seen is not None and all(a is getattr(obj, n) for a, n in zip(seen, names))


def _mark_checked(obj, names) -> None:
    obj.__dict__.setdefault("_checked_arrays", {})[names] = tuple(getattr(obj, n) for n in names)


def _contiguous(obj, names):
    """``obj`` with the named arrays C-contiguous (a copy of the dataclass only if one is not)."""
    changes = {n: np.ascontiguousarray(getattr(obj, n)) for n in names
               if not getattr(obj, n).flags.c_contiguous}
    return dataclasses.replace(obj, **changes) if changes else obj


def check_buffers(gb, sm):
    """Check that ``gb`` and ``sm`` are a GBuffer and a ShadowMap of one scene whose arrays have
    the shapes, dtypes and values the kernels index (so no kernel reads out of bounds or
    divides by zero); returns them with C-contiguous arrays (copies only where needed).
    ParameterError, one line, naming the field, otherwise."""
    if not isinstance(gb, GBuffer):
        raise ParameterError(f"expected a GBuffer, got {type(gb).__name__}")
    if not isinstance(sm, ShadowMap):
        raise ParameterError(f"expected a ShadowMap, got {type(sm).__name__}")
    if gb.scene_digest is not None and sm.scene_digest is not None and gb.scene_digest != sm.scene_digest:
        raise ParameterError(f"the G-buffer and the shadow map were rendered from different scenes (digests "
                             f"{str(gb.scene_digest)[:12]}... and {str(sm.scene_digest)[:12]}...)")
    mask = gb.mask
    if not isinstance(mask, np.ndarray) or mask.ndim != 2 or mask.dtype != np.bool_:
        raise ParameterError(f"GBuffer.mask must be an (H, W) bool array, got {_describe(mask)}")
    for name in ("position", "geometric_normal"):
        a = getattr(gb, name)
        if not isinstance(a, np.ndarray) or a.shape != mask.shape + (3,) or a.dtype != np.float32:
            raise ParameterError(f"GBuffer.{name} must be an {mask.shape + (3,)} float32 array, got {_describe(a)}")
    gb = _contiguous(gb, ("mask", "position", "geometric_normal"))
    columns = np.full(1, -1, dtype=np.int64)
    if not _values_checked(gb, ("position", "geometric_normal", "mask")):
        columns = np.empty(mask.shape[0], dtype=np.int64)
        run_items(_bad_columns, mask.shape[0], gb.position, gb.geometric_normal, gb.mask, MAX_COORDINATE, columns)
    rows = np.flatnonzero(columns >= 0)
    if len(rows):
        row, col = int(rows[0]), int(columns[rows[0]])
        raise ParameterError(f"GBuffer pixel (row {row}, col {col}) is covered but its position or geometric "
                             f"normal is not finite (or beyond +-{MAX_COORDINATE:g})")
    _mark_checked(gb, ("position", "geometric_normal", "mask"))
    faces = LIGHT_FACES.get(sm.light_type) if isinstance(sm.light_type, str) else None
    if faces is None:
        raise ParameterError(f"ShadowMap.light_type must be one of {', '.join(LIGHT_FACES)}, got {show(sm.light_type)}")
    for name in ("depth", "second_depth", "linear_depth"):
        a = getattr(sm, name)
        if not isinstance(a, np.ndarray) or a.ndim != 3 or a.shape[0] != faces or a.shape[1] != a.shape[2] \
                or a.shape[1] < 1:
            raise ParameterError(f"ShadowMap.{name} of a {sm.light_type} light must be ({faces}, R, R), "
                                 f"got {getattr(a, 'shape', type(a).__name__)}")
        if a.dtype != np.float32 or a.shape != sm.depth.shape:
            raise ParameterError(f"ShadowMap.{name} must be a float32 array of the depth's shape {sm.depth.shape}, "
                                 f"got {_describe(a)}")
    tid = sm.triangle_id
    if not isinstance(tid, np.ndarray) or tid.shape != sm.depth.shape or tid.dtype.kind not in "iu":
        raise ParameterError(f"ShadowMap.triangle_id must be an integer array of shape {sm.depth.shape}, got "
                             f"{_describe(tid)}")
    views, proj = np.asarray(sm.light_view), np.asarray(sm.light_proj)
    if views.shape != (faces, 4, 4) or proj.shape != (4, 4) or views.dtype.kind not in "fiu" or \
            proj.dtype.kind not in "fiu":
        raise ParameterError(f"ShadowMap.light_view must be ({faces}, 4, 4) and light_proj (4, 4) arrays of numbers, "
                             f"got {_describe(views)} and {_describe(proj)}")
    if not (np.all(np.isfinite(views)) and np.all(np.isfinite(proj))):
        raise ParameterError("ShadowMap.light_view and light_proj must be finite")
    if np.any(np.abs(np.linalg.det(views.astype(np.float64))) == 0.0):
        raise ParameterError("ShadowMap.light_view must be invertible (a view matrix per face)")
    _check_light_projection(proj.astype(np.float64), sm.light_type)
    near = _real(sm.near, "ShadowMap.near", lo=0.0)
    far = _real(sm.far, "ShadowMap.far")
    if not far > near > 0.0:
        raise ParameterError(f"ShadowMap.far must be > near > 0, got near {near:g}, far {far:g}")
    position = np.asarray(sm.position)
    if position.shape != (3,) or position.dtype.kind not in "fiu" or not np.all(np.isfinite(position)):
        raise ParameterError(f"ShadowMap.position must be 3 finite numbers, got {show(sm.position)}")
    if sm.light_type == "point" and not np.allclose(views, cube_face_views(position), rtol=1e-9, atol=1e-9):
        raise ParameterError("ShadowMap.light_view of a point light must be the six cube-face views of its position "
                             "(GL order +X -X +Y -Y +Z -Z)")
    try:
        check_depth_format(sm.depth_format)
    except ParameterError as exc:
        raise ParameterError(f"ShadowMap.depth_format: {exc}") from None
    _real(sm.size, "ShadowMap.size", lo=0.0, hi=MAX_COORDINATE)
    _real(sm.angular_size_deg, "ShadowMap.angular_size_deg", lo=0.0, hi=90.0)
    sm = _contiguous(sm, ("depth", "second_depth", "linear_depth"))
    if not _values_checked(sm, MAP_VALUES):
        bad_rows = np.empty(sm.depth.shape[0] * sm.depth.shape[1], dtype=np.bool_)
        run_items(_bad_map_rows, bad_rows.shape[0], sm.depth, sm.second_depth, sm.linear_depth, bad_rows)
        if bad_rows.any():
            face, row = divmod(int(np.flatnonzero(bad_rows)[0]), sm.depth.shape[1])
            raise ParameterError(f"ShadowMap face {face}, row {row}: depth and second_depth must be window depths "
                                 f"in [0, 1] and linear_depth >= 0 (+inf where empty), not NaN")
        _mark_checked(sm, MAP_VALUES)
    return gb, sm


def visibility(gb, sm, technique: str = "hard", **params) -> np.ndarray:
    """Shadow visibility of every G-buffer pixel: (H, W) float32 in [0, 1], 1 = lit, 1 on background.

    Args:
        gb: the camera G-buffer (:func:`shadowlab.render_gbuffer`).
        sm: the light's shadow map (:func:`shadowlab.render_shadow_map`) of the same scene, or
            its :class:`~shadowlab.core.cascaded.CascadedShadowMap` (each cascade's pixels get
            this technique on that cascade, see shadowlab.core.cascaded).
        technique: one of ``technique_names()`` (parameters as in ``TECHNIQUE_PARAMS``), or an
            engine filter: a preset name (``preset_names()``, e.g. 'three-pcf'), an
            :class:`~shadowlab.core.engine_filter.EngineFilter` (``load_technique_file``) or a
            technique document (dict); an engine filter takes no parameters and needs a shadow
            map of the faces its light pass draws (``render_shadow_map(scene, faces=...)``).
    Raises ParameterError on a bad name, parameter or buffer, ResourceError when the
    technique's scratch would not fit in memory.
    """
    flt = as_engine_filter(technique)
    if flt is not None:
        if isinstance(sm, CascadedShadowMap):  # an engine's filter is in each cascade's own texels
            return cascade_visibility(gb, sm, "hard", {}, lambda g, m, p: _engine(g, m, flt, params))
        return _engine(gb, sm, flt, params)
    full = check_params(technique, params)
    if isinstance(sm, CascadedShadowMap):
        return cascade_visibility(gb, sm, technique, full, lambda g, m, p: visibility(g, m, technique, **p))
    gb, sm = check_buffers(gb, sm)
    scratch = sm.depth.size * TECHNIQUE_BYTES_PER_TEXEL.get(technique, 0) + gb.mask.size * 4
    check_bytes(scratch, f"{technique} on a {sm.faces} x {sm.resolution}^2 shadow map")
    return TECHNIQUE_FUNCTIONS[technique](gb, sm, **full)


def _engine(gb, sm, flt, params) -> np.ndarray:
    """An engine filter's visibility: no parameters, and a map of the faces its light pass draws."""
    if params:
        raise ParameterError(f"engine filter '{flt.name}' takes no parameters (got {', '.join(map(str, params))}): "
                             f"edit its technique file instead")
    gb, sm = check_buffers(gb, sm)
    if sm.caster_faces != flt.caster_faces:
        raise ParameterError(f"engine filter '{flt.name}' reads a shadow map of {flt.caster_faces} faces, this one "
                             f"holds {sm.caster_faces} faces: render it with render_shadow_map(scene, "
                             f"faces='{flt.caster_faces}')")
    check_bytes(gb.mask.size * 4, f"{flt.name} on a {sm.faces} x {sm.resolution}^2 shadow map")
    return engine_visibility(gb, sm, flt) if flt.pcss is None else pcss_visibility(gb, sm, flt)
