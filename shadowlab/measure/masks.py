"""Pixel masks and light-space lookups of the measurement layer, each defined once.

The metrics (:mod:`shadowlab.measure.metrics`) and the oracle (:mod:`shadowlab.measure.oracle`)
build their pixel sets from these:

* light space: :func:`light_space` projects every G-buffer position into the shadow map with
  the kernels' formulas (view, then projection); :func:`to_light` gives unit directions
  towards the light and :func:`n_dot_l` the geometric n.l;
* the light frustum: :func:`in_light_frustum` (what the technique kernels can shadow) and
  :func:`outside_light_frustum` (covered pixels off a spot/directional map);
* edges: :func:`label_edges` (a 4-neighbour with another label), :func:`shadow_boundary`
  (of a binarised reference), :func:`depth_jumps` (relative jumps of linear depth);
* :func:`dilate` by a square (8-neighbour) or a diamond (4-neighbour) of a given radius;
* :func:`valid_pixels`: the pixel set of :func:`shadowlab.measure.metrics.compare`.

Masks are boolean arrays indexed ``[..., row, col]`` with row 0 at the top; the edge and
dilation masks accept leading axes (the six faces of a point light's map).
"""
from __future__ import annotations

import numpy as np

from ..vocab.constants import DIRECTIONAL, LIGHT_TYPE_CODES, POINT
from ..vocab.errors import ParameterError
from ..core.cascaded import CascadedShadowMap, select_cascades

#: A visibility below this is a "shadowed" decision, at or above it "lit" (the decision a
#: binary shadow test would make); :func:`shadow_boundary` binarises the reference with it.
DARK_THRESHOLD = 0.5


# ---------------------------------------------------------------------------------------
# Light space


def cube_faces(d: np.ndarray) -> np.ndarray:
    """GL cube face (+X -X +Y -Y +Z -Z = 0..5) of each direction (..., 3); ties as lightspace.cube_face_of."""
    ax, ay, az = np.abs(d[..., 0]), np.abs(d[..., 1]), np.abs(d[..., 2])
    face = np.where(d[..., 2] >= 0.0, 4, 5)
    face = np.where((ay >= az), np.where(d[..., 1] >= 0.0, 2, 3), face)
    face = np.where((ax >= ay) & (ax >= az), np.where(d[..., 0] >= 0.0, 0, 1), face)
    return face


def to_light(sm, points: np.ndarray) -> np.ndarray:
    """Unit vectors (..., 3) from world ``points`` (..., 3) towards the light of ``sm``."""
    points = np.asarray(points, dtype=np.float64)
    if LIGHT_TYPE_CODES[sm.light_type] == DIRECTIONAL:
        toward = np.linalg.inv(np.asarray(sm.light_view[0], dtype=np.float64))[:3, 2]
        return np.broadcast_to(toward, points.shape).copy()
    d = np.asarray(sm.position, dtype=np.float64) - points
    n = np.linalg.norm(d, axis=-1, keepdims=True)
    return d / np.where(n > 0.0, n, 1.0)


def light_space(gb, sm) -> dict:
    """Project every G-buffer position into the shadow map (float64, the kernels' formulas).

    Returns a dict of (H, W) arrays: ``face`` (int), ``u``, ``v`` (texel units, centres at
    +0.5, v grows downwards), ``depth`` (window depth in that face), ``linear_depth``
    (world units along the face's view axis), ``w_positive`` (bool: in front of the
    light's camera), ``to_light`` ((H, W, 3) unit world vector towards the light) and
    ``texel_world`` (world width of one texel at the pixel's depth). For a
    :class:`~shadowlab.core.cascaded.CascadedShadowMap` ``face`` is the pixel's cascade (its
    projection and texel size are used); a pixel no cascade covers is outside (``w_positive``
    False) and lies in cascade 0 for the other fields.
    """
    if isinstance(sm, CascadedShadowMap):
        return _cascade_light_space(gb, sm)
    pos = np.asarray(gb.position, dtype=np.float64)
    views = np.asarray(sm.light_view, dtype=np.float64)
    proj = np.asarray(sm.light_proj, dtype=np.float64)
    light_pos = np.asarray(sm.position, dtype=np.float64)
    res = sm.resolution
    if LIGHT_TYPE_CODES[sm.light_type] == POINT:
        face = cube_faces(pos - light_pos)
    else:
        face = np.zeros(pos.shape[:2], dtype=np.int64)
    m = views[face]                                            # (H, W, 4, 4)
    vp = np.einsum("hwij,hwj->hwi", m[..., :3], pos) + m[..., 3]   # (x, y, z, 1) in view space
    clip = np.einsum("ij,hwj->hwi", proj, vp)
    cw = clip[..., 3]
    w_positive = cw > 0.0
    safe = np.where(w_positive, cw, 1.0)
    u = (clip[..., 0] / safe + 1.0) * 0.5 * res
    v = (1.0 - clip[..., 1] / safe) * 0.5 * res
    depth = 0.5 * clip[..., 2] / safe + 0.5
    lin = -vp[..., 2]
    if LIGHT_TYPE_CODES[sm.light_type] == DIRECTIONAL:
        texel = np.full(pos.shape[:2], sm.texel_world_size)
    else:
        texel = sm.texel_world_size * np.maximum(lin, 0.0)
    return {"face": face, "u": u, "v": v, "depth": depth, "linear_depth": lin, "w_positive": w_positive,
            "to_light": to_light(sm, pos), "texel_world": texel}


def _cascade_light_space(gb, csm) -> dict:
    """:func:`light_space` on a cascaded map: each pixel in its selected cascade."""
    index = select_cascades(gb, csm).index
    face = np.maximum(index, 0).astype(np.int64)
    pos = np.asarray(gb.position, dtype=np.float64)
    m = np.asarray(csm.light_view, dtype=np.float64)[face]
    vp = np.einsum("hwij,hwj->hwi", m[..., :3], pos) + m[..., 3]
    clip = np.einsum("hwij,hwj->hwi", np.asarray(csm.light_proj, dtype=np.float64)[face], vp)
    res = csm.resolution
    u, v = (clip[..., 0] + 1.0) * 0.5 * res, (1.0 - clip[..., 1]) * 0.5 * res
    toward = np.linalg.inv(np.asarray(csm.light_view[0], dtype=np.float64))[:3, 2]
    return {"face": face, "u": u, "v": v, "depth": 0.5 * clip[..., 2] + 0.5, "linear_depth": -vp[..., 2],
            "w_positive": index >= 0, "to_light": np.broadcast_to(toward, pos.shape).copy(),
            "texel_world": csm.texel_world_sizes[face]}


def in_light_frustum(gb, sm, ls=None) -> np.ndarray:
    """(H, W) bool: covered pixels whose surface point lies inside the light's frustum.

    Inside = in front of the light camera, window depth in [0, 1] (between near and far)
    and, for spot/directional lights, (u, v) on the map. A point light's cube covers every
    direction, so only the depth range applies. The technique kernels treat the
    complement as lit. ``ls``: a precomputed :func:`light_space` result.
    """
    ls = light_space(gb, sm) if ls is None else ls
    inside = np.asarray(gb.mask, dtype=bool) & ls["w_positive"] & (ls["depth"] >= 0.0) & (ls["depth"] <= 1.0)
    if LIGHT_TYPE_CODES[sm.light_type] != POINT:
        res = sm.resolution
        inside &= (ls["u"] >= 0.0) & (ls["u"] < res) & (ls["v"] >= 0.0) & (ls["v"] < res)
    return inside


def outside_light_frustum(gb, sm, ls=None) -> np.ndarray:
    """(H, W) covered pixels a spot/directional light's map does not see: the complement of
    :func:`in_light_frustum` on the covered pixels. Never for a point light, whose cube
    sees every direction (its near/far slab is not counted here)."""
    if LIGHT_TYPE_CODES[sm.light_type] == POINT:
        return np.zeros(gb.mask.shape, dtype=bool)
    return np.asarray(gb.mask, dtype=bool) & ~in_light_frustum(gb, sm, ls)


def n_dot_l(gb, sm, ls=None) -> np.ndarray:
    """(H, W) geometric normal . unit direction to the light (0 on background).
    ``ls``: a precomputed :func:`light_space` result (its ``to_light``)."""
    toward = to_light(sm, gb.position) if ls is None else ls["to_light"]
    out = np.sum(np.asarray(gb.geometric_normal, dtype=np.float64) * toward, axis=-1)
    return np.where(gb.mask, out, 0.0)


# ---------------------------------------------------------------------------------------
# Edges and bands


def label_edges(labels: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """(..., H, W) bool: pixels with a 4-neighbour of a different label (both ``valid``, if given)."""
    out = np.zeros(labels.shape, dtype=bool)
    dr = labels[..., 1:, :] != labels[..., :-1, :]
    dc = labels[..., :, 1:] != labels[..., :, :-1]
    if valid is not None:
        dr &= valid[..., 1:, :] & valid[..., :-1, :]
        dc &= valid[..., :, 1:] & valid[..., :, :-1]
    out[..., 1:, :] |= dr
    out[..., :-1, :] |= dr
    out[..., :, 1:] |= dc
    out[..., :, :-1] |= dc
    return out


def shadow_boundary(reference: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(H, W) bool: valid pixels whose binarised reference (>= DARK_THRESHOLD) differs from a
    valid 4-neighbour's."""
    return label_edges(np.asarray(reference) >= DARK_THRESHOLD, valid)


def depth_jumps(linear: np.ndarray, rel: float) -> np.ndarray:
    """(..., H, W) bool: pixels next to a relative jump of linear depth above ``rel`` (creases,
    silhouettes); depths that are not finite count as 0."""
    z = np.where(np.isfinite(linear), linear, 0.0).astype(np.float64)
    out = np.zeros(z.shape, dtype=bool)
    for axis in (-2, -1):
        a = np.take(z, np.arange(z.shape[axis] - 1), axis=axis)
        b = np.take(z, np.arange(1, z.shape[axis]), axis=axis)
        jump = np.abs(a - b) > rel * np.maximum(np.maximum(a, b), 1e-12)
        pad_lo = [(0, 0)] * z.ndim
        pad_hi = [(0, 0)] * z.ndim
        pad_lo[axis] = (1, 0)
        pad_hi[axis] = (0, 1)
        out |= np.pad(jump, pad_lo) | np.pad(jump, pad_hi)
    return out


def dilate(mask: np.ndarray, radius: int, neighbours: int = 8) -> np.ndarray:
    """Binary dilation of a (..., H, W) mask by ``radius`` pixels (no scipy needed).

    neighbours=8: by the (2 radius + 1)^2 square (Chebyshev distance <= radius, ``radius``
    steps of the 8-neighbourhood); neighbours=4: by the diamond |dy| + |dx| <= radius
    (``radius`` steps of the 4-neighbourhood). Nothing wraps around the borders.
    """
    if neighbours not in (4, 8):
        raise ParameterError(f"dilate: neighbours must be 4 or 8, got {neighbours!r}")
    out = mask.copy()
    h, w = mask.shape[-2:]
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            if (dy == 0 and dx == 0) or abs(dy) >= h or abs(dx) >= w:
                continue
            if neighbours == 4 and abs(dy) + abs(dx) > radius:
                continue
            ys, yd = (slice(dy, None), slice(None, h - dy)) if dy >= 0 else (slice(None, h + dy), slice(-dy, None))
            xs, xd = (slice(dx, None), slice(None, w - dx)) if dx >= 0 else (slice(None, w + dx), slice(-dx, None))
            out[..., yd, xd] |= mask[..., ys, xs]
    return out


# ---------------------------------------------------------------------------------------
# The metrics' pixel set


def valid_pixels(vis, reference, gb, sm=None, facing_only=True):
    """(valid, ndotl): the pixel set of :func:`shadowlab.measure.metrics.compare` (covered,
    both images finite and, with ``sm``, inside the light frustum and facing the light when
    ``facing_only``) and the geometric n.l (None without sm)."""
    valid = np.asarray(gb.mask, dtype=bool) & np.isfinite(vis) & np.isfinite(reference)
    ndl = None
    if sm is not None:
        ls = light_space(gb, sm)
        valid &= in_light_frustum(gb, sm, ls)
        ndl = n_dot_l(gb, sm, ls)
        if facing_only:
            valid &= ndl > 0.0
    return valid, ndl
