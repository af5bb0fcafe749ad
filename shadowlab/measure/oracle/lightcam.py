"""Their light camera: shadowlab's shadow map rendered with the light camera another renderer
used (``check --their-light FILE``), and, without the file, an estimate of the light camera
(near/far, field of view or half extent) that explains their buffer better.

The file is JSON, either the light's matrices (row-major, column vectors, as cameras.json
lists them)::

    {"view_from_world": [[...], ...], "clip_from_view": [[...], ...]}

(``view`` / ``projection`` are accepted as their names), or the light's type and frustum,
the rest taken from the scene's light::

    {"type": "spot", "fov_y_deg": 52.0, "near": 2.4, "far": 14.9}
    {"type": "directional", "half_extent": 6.5, "near": 0.1, "far": 22.0}
    {"type": "point", "near": 0.05, "far": 12.0}

``position``, ``target`` and ``up`` may be given too (world units).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from ...vocab.errors import ShadowlabError, escape
from ...core.document import Where, check_keys, matrix, parse_json, read_regular_file
from ...core.raster import rasterize
from ...core.buffers import caster_triangles, render_shadow_map, scene_triangle_ids

MATRIX_KEYS = {"view_from_world": "view", "clip_from_view": "projection"}
FRUSTUM_KEYS = ("type", "fov_y_deg", "half_extent", "near", "far", "position", "target", "up")
MAX_LIGHT_FILE_BYTES = 1 << 20


class LightFileError(ShadowlabError):
    """``--their-light`` cannot be read or does not describe a light camera of the scene's light."""


def _projection_near_far(p: np.ndarray, light_type: str):
    """(near, far) of a glOrtho (directional) or gluPerspective (spot) projection, else None."""
    if light_type == "directional":
        ok = np.array_equal(p[3], [0, 0, 0, 1]) and p[2, 2] != 0 and not p[2, 0] and not p[2, 1]
        return ((p[2, 3] + 1.0) / p[2, 2], (p[2, 3] - 1.0) / p[2, 2]) if ok else None
    ok = np.array_equal(p[3], [0, 0, -1, 0]) and p[2, 2] not in (1.0, -1.0) and not p[2, 0] and not p[2, 1]
    return (p[2, 3] / (p[2, 2] - 1.0), p[2, 3] / (p[2, 2] + 1.0)) if ok else None


def map_with_camera(scene, sm, view: np.ndarray, proj: np.ndarray, near: float, far: float):
    """``sm`` rendered again with the light camera (view (4, 4), proj (4, 4)); spot and
    directional lights. The faces ``sm``'s light pass drew are drawn again (an engine's culled pass)."""
    r = sm.resolution
    tris, kept = caster_triangles(scene, sm.caster_faces)
    res = rasterize(tris, view, proj, r, r)
    res = res._replace(triangle_id=scene_triangle_ids(res.triangle_id, kept))
    return dataclasses.replace(sm, depth=res.depth[None], second_depth=res.second_depth[None],
                               linear_depth=res.linear_depth[None], triangle_id=res.triangle_id[None],
                               light_view=np.asarray(view, dtype=np.float64)[None], light_proj=proj,
                               near=float(near), far=float(far))


def with_light(scene, **changes):
    """The scene with its light's fields changed (checked as the scene file's light is)."""
    return dataclasses.replace(scene, light=dataclasses.replace(scene.light, **changes))


def map_for_light(scene, faces: str = "both", **changes):
    """shadowlab's shadow map rendered with the scene's light changed by ``changes`` (same
    geometry: it keeps the scene's digest, so the scene's G-buffer can look it up); ``faces``:
    the faces the light pass draws (CASTER_FACES)."""
    return dataclasses.replace(render_shadow_map(with_light(scene, **changes), faces=faces), scene_digest=scene.digest)


def load_their_light(path, scene, sm) -> tuple:
    """(ShadowMap rendered with their light camera, description dict) from ``--their-light``."""
    source = escape(str(path))
    try:
        doc = parse_json(read_regular_file(path, "light file", MAX_LIGHT_FILE_BYTES, cls=LightFileError)
                         .decode("utf-8", errors="strict"), source)
    except UnicodeDecodeError:
        raise LightFileError(f"{source}: --their-light is not UTF-8 JSON") from None
    except LightFileError:
        raise
    except ShadowlabError as exc:
        raise LightFileError(f"--their-light {exc}") from None
    where = Where(source, ("their-light",))
    try:
        return _read(doc, where, scene, sm)
    except LightFileError:
        raise
    except ShadowlabError as exc:
        raise LightFileError(str(exc).splitlines()[0]) from None


def _read(doc, where, scene, sm):
    light = scene.light
    aliases = {v: k for k, v in MATRIX_KEYS.items()}
    if isinstance(doc, dict) and any(k in MATRIX_KEYS or k in aliases for k in doc):
        check_keys(doc, list(MATRIX_KEYS) + list(aliases), (), where)
        named = {aliases.get(k, k): v for k, v in doc.items()}
        for key in MATRIX_KEYS:
            if key not in named:
                where.fail(f"missing required key '{key}' (give both the view and the projection matrix)",
                           LightFileError)
        if light.type == "point":
            where.fail("a point light's six cube faces are fixed: give type, near and far instead of matrices",
                       LightFileError)
        view = matrix(named["view_from_world"], where / "view_from_world")
        proj = matrix(named["clip_from_view"], where / "clip_from_view")
        if abs(np.linalg.det(view)) < 1e-12:
            (where / "view_from_world").fail("is not invertible", LightFileError)
        nf = _projection_near_far(proj, light.type)
        if nf is None or not (math.isfinite(nf[1]) and nf[1] > nf[0] > 0):
            kind = "a glOrtho" if light.type == "directional" else "a gluPerspective"
            (where / "clip_from_view").fail(f"must be {kind} projection (the scene's light is {light.type}) with "
                                            f"0 < near < far", LightFileError)
        return map_with_camera(scene, sm, view, proj, *nf), {"view_from_world": view.tolist(),
                                                             "clip_from_view": proj.tolist(),
                                                             "near": nf[0], "far": nf[1]}
    check_keys(doc, FRUSTUM_KEYS, ("type",), where)
    if doc["type"] != light.type:
        (where / "type").fail(f"is '{doc['type']}' but the scene's light is {light.type}", LightFileError)
    applies = {"spot": ("fov_y_deg",), "directional": ("half_extent",), "point": ()}[light.type]
    for key in ("fov_y_deg", "half_extent"):
        if key in doc and key not in applies:
            (where / key).fail(f"does not apply to a {light.type} light", LightFileError)
    changes = {k: (np.asarray(v, dtype=np.float64) if k in ("position", "target", "up") else v)
               for k, v in doc.items() if k != "type"}
    try:
        out = map_for_light(scene, faces=sm.caster_faces, **changes)
    except (TypeError, ValueError) as exc:
        where.fail(f"bad value: {exc}", LightFileError)
    except ShadowlabError as exc:
        # The scene's own checks name the key ('light.near: ...'): say it is this file's.
        message = str(exc).splitlines()[0]
        raise LightFileError(f"{where.source}: {message[6:] if message.startswith('light.') else message}") from None
    return out, {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in doc.items()}


def fitted_frustum(scene) -> dict:
    """The light frustum an engine fits to the scene's bounds: near/far from the bounding box's
    corners along the light's view axis, fov (spot) or half extent (directional) just holding
    them (a square frustum about the light's axis)."""
    light = scene.light
    lo, hi = scene.bounds
    corners = np.array([[x, y, z, 1.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    out = {}
    views = light.view_from_world
    depths, spans = [], []
    for view in views:
        v = corners @ np.asarray(view).T
        z = -v[:, 2]
        depths.append(z)
        if light.type == "spot":
            ahead = z > 1e-9
            if ahead.any():
                spans.append(float(np.max(np.maximum(np.abs(v[ahead, 0]), np.abs(v[ahead, 1])) / z[ahead])))
        elif light.type == "directional":
            spans.append(float(np.max(np.maximum(np.abs(v[:, 0]), np.abs(v[:, 1])))))
    z = np.concatenate(depths)
    far = float(z.max())
    near = float(max(z.min(), far * 1e-3)) if light.type != "directional" else float(z.min())
    if far > near and (light.type == "directional" or near > 0):
        out.update(near=near, far=far)
    if light.type == "spot" and spans:
        out["fov_y_deg"] = float(min(math.degrees(2.0 * math.atan(max(spans))), 170.0))
    if light.type == "directional" and spans:
        out["half_extent"] = float(max(spans))
    return out


def fit_near_far(theirs: np.ndarray, sm, defined=None):
    """(near, far) of the projection whose window depth of shadowlab's own texels is theirs:
    a least-squares fit of d = a + b / z (perspective) or a + b z (ortho) over the texels both
    drew, z = shadowlab's linear depth; None when too few texels or no valid fit."""
    z = np.asarray(sm.linear_depth[0] if sm.faces == 1 else sm.linear_depth, dtype=np.float64)
    d = np.asarray(theirs, dtype=np.float64)
    sel = np.isfinite(z) & np.isfinite(d) & (d < 1.0) & (d > 0.0) & (sm.triangle_id.reshape(z.shape) >= 0)
    if defined is not None:
        sel &= defined
    if sel.sum() < 16:
        return None
    x = z[sel] if sm.light_type == "directional" else 1.0 / z[sel]
    a, b = np.polynomial.polynomial.polyfit(x, d[sel], 1)
    if sm.light_type == "directional":
        if b <= 0:
            return None
        near = -a / b
        far = near + 1.0 / b
    else:
        if not a > 1.0:
            return None
        near = -b / a
        far = a * near / (a - 1.0)
    ok = math.isfinite(near) and math.isfinite(far) and far > near and (near > 0 or sm.light_type == "directional")
    return (float(near), float(far)) if ok else None


def light_candidates(scene, kind: str, theirs=None, sm=None, defined=None) -> list:
    """(changes to the light, label) of the light cameras an engine commonly uses instead of
    the exported one: near/far fitted to their shadow map (shadow_map kind), near/far and
    fov / half extent fitted to the scene's bounds, and their combinations."""
    light = scene.light
    fit = fitted_frustum(scene)
    out = []
    if kind == "shadow_map" and theirs is not None and light.type != "point":
        nf = fit_near_far(theirs, sm, defined)
        if nf is not None:
            out.append({"near": nf[0], "far": nf[1]})
    span_key = {"spot": "fov_y_deg", "directional": "half_extent"}.get(light.type)
    if "near" in fit:
        out.append({"near": fit["near"], "far": fit["far"]})
    if span_key and span_key in fit:
        out.append({span_key: fit[span_key]})
        for c in list(out):
            if span_key not in c:
                out.append(dict(c, **{span_key: fit[span_key]}))
    unique = []
    for c in out:
        same = all(math.isclose(float(getattr(light, k)), float(v), rel_tol=1e-9) for k, v in c.items())
        if not same and c not in unique:
            unique.append(c)
    return unique


def describe_changes(light, changes: dict) -> str:
    names = {"near": "near", "far": "far", "fov_y_deg": "fov", "half_extent": "half extent"}
    units = {"fov_y_deg": " deg"}
    return ", ".join(f"{names[k]} {v:.4g}{units.get(k, '')} (exported {float(getattr(light, k)):.4g})"
                     for k, v in changes.items())
