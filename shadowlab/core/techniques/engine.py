"""An engine's shadow lookup, described as data (an :class:`~shadowlab.core.engine_filter.EngineFilter`).

Per pixel: the receiver (moved by the filter's normal offset, world units or texels, optionally
times sin(theta)), its bias
(constant and slope terms combined by sum or max, clamped, optionally divided by the
receiver's clip-space w), then a weighted sum over the filter's taps. A tap at map position
(u, v) = (receiver u + du, receiver v + dv), in texels, is judged by its compare mode:

- ``nearest``: the texel containing (u, v) (column floor(u), row floor(v));
- ``linear``: the 2 x 2 texel depths around (u, v) bilinearly interpolated, then compared;
- ``bilinear``: the 2 x 2 comparisons bilinearly weighted (hardware PCF).

A texel off a spot/directional map is read by the address mode: ``clamp`` (the edge texel),
``repeat`` (modulo the side), ``border_lit`` / ``border_shadow`` (a border depth of 1.0 / 0.0,
as GL_CLAMP_TO_BORDER with border colour 1 or 0). A point light's taps that leave a face read
the neighbouring face (compared with the receiver's depth in that face), whatever the mode.
Receivers outside the light frustum are lit (docs/conventions.md).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from ...vocab.constants import DIRECTIONAL, ENGINE_ADDRESS_MODES, ENGINE_COMPARE_MODES, POINT
from ...vocab.errors import ParameterError
from ..parallel import run_items
from ..lightspace import face_of_point, in_depth_range, light_space, project_in_face, receiver_depth_at_tap, resolve_texel
from .receiver import Receiver, bilinear_footprint, light_direction, receiver_at, surfaces
from .rows import device_function, row_function

NEAREST, LINEAR, BILINEAR = (ENGINE_COMPARE_MODES.index(m) for m in ("nearest", "linear", "bilinear"))
CLAMP, BORDER_LIT, BORDER_SHADOW, REPEAT = (ENGINE_ADDRESS_MODES.index(m)
                                            for m in ("clamp", "border_lit", "border_shadow", "repeat"))
# The depth a border texel holds (GL's border colour): 1.0 is the far plane (lit), 0.0 the near.
BORDER_DEPTH = {BORDER_LIT: 1.0, BORDER_SHADOW: 0.0}
# use_plane of a cross-face tap: a typed bool (not the literal False, which would compile its own
# specialisation of receiver_depth_at_tap; this one is the comparison kernel's, already cached).
NO_PLANE = np.bool_(False)


class EngineSettings(NamedTuple):
    """The filter as the kernel reads it: compare / address codes (vocab order), the bias
    (window depth; normal_offset in world units) and its flags."""

    compare: int
    address: int
    constant: float
    slope: float
    mode_tan: bool
    combine_max: bool
    divide_by_w: bool
    normal_offset: float
    offset_texels: bool
    offset_sin_theta: bool
    max_bias: float
    rotate_ign: bool


@device_function
def _ign_angle(col, row):
    """Angle (radians) of pixel (col, row): 2 pi interleaved gradient noise of its window
    position (col + 1/2, row + 1/2), row 0 at the top (Vulkan's gl_FragCoord), in float32 as
    Godot 4's quick_hash computes it."""
    x, y = np.float32(col + 0.5), np.float32(row + 0.5)
    dot = x * np.float32(0.06711056) + y * np.float32(0.00583715)
    inner = dot - np.float32(math.floor(dot))
    outer = np.float32(52.9829189) * inner
    return float((outer - np.float32(math.floor(outer))) * np.float32(2.0 * math.pi))


@device_function
def _offset_receiver(surf, light, row, col, s):
    """The receiver at (row, col) looked up from p + offset n: ``s.normal_offset`` world units,
    or texels (the texel's world size at p), times sin(theta) with ``s.offset_sin_theta``."""
    r = receiver_at(surf, light, row, col, 0.0)
    if not surf.mask[row, col] or s.normal_offset == 0.0:
        return r
    offset = s.normal_offset
    if s.offset_texels:
        # r.linear is p's linear depth (receiver_at without offset): the texel's size there.
        offset *= light.texel_factor if light.ltype == DIRECTIONAL else light.texel_factor * max(r.linear, 0.0)
    if s.offset_sin_theta:
        lx, ly, lz = light_direction(light, r.p)
        c = min(max(r.n[0] * lx + r.n[1] * ly + r.n[2] * lz, 0.0), 1.0)
        offset *= math.sqrt(max(1.0 - c * c, 0.0))
    qx, qy, qz = r.p[0] + r.n[0] * offset, r.p[1] + r.n[1] * offset, r.p[2] + r.n[2] * offset
    face = face_of_point(light, qx, qy, qz)
    u, v, d, lin, ok = project_in_face(light, face, qx, qy, qz)
    res = light.resolution
    inside = ok and in_depth_range(d) and (light.ltype == POINT or (0.0 <= u < res and 0.0 <= v < res))
    return Receiver(inside, r.p, r.n, (qx, qy, qz), face, u, v, d, lin)


@device_function
def engine_bias(light, r, s):
    """The receiver's bias (window depth) under the filter's bias rule."""
    lx, ly, lz = light_direction(light, r.p)
    c = min(max(r.n[0] * lx + r.n[1] * ly + r.n[2] * lz, 0.0), 1.0)
    if s.mode_tan:
        term = s.slope * math.sqrt(max(1.0 - c * c, 0.0)) / max(c, 1e-6)
    else:
        term = s.slope * (1.0 - c)
    total = max(term, s.constant) if s.combine_max else s.constant + term
    total = min(total, s.max_bias)
    if s.divide_by_w and light.ltype != DIRECTIONAL:
        total = total / max(r.linear, 1e-12)  # clip-space w of a perspective light = -z_view
    return total


@device_function
def _fetch(depth_map, light, r, col, row, address):
    """(stored depth, receiver depth to compare with) of texel (col, row) of the receiver's face."""
    res = light.resolution
    if 0 <= col < res and 0 <= row < res:
        return depth_map[r.face, row, col], r.depth
    if light.ltype == POINT:  # cube maps are seamless: the neighbouring face's texel
        cu, cv = col + 0.5, row + 0.5
        face, trow, tcol, ok = resolve_texel(light, r.face, cu, cv)
        d = receiver_depth_at_tap(light, r.face, cu, cv, face, r.q, r.n, NO_PLANE, False)
        if d != d:
            return 1.0, 0.0  # not comparable in that face: lit
        return depth_map[face, trow, tcol], d
    if address == CLAMP:
        return depth_map[r.face, min(max(row, 0), res - 1), min(max(col, 0), res - 1)], r.depth
    if address == REPEAT:
        return depth_map[r.face, row % res, col % res], r.depth
    return 1.0 if address == BORDER_LIT else 0.0, r.depth


@device_function
def _tap(depth_map, light, r, u, v, bias, s):
    """Visibility in [0, 1] of one tap at map position (u, v) (texels) under the compare mode."""
    if s.compare == NEAREST:
        stored, d = _fetch(depth_map, light, r, int(math.floor(u)), int(math.floor(v)), s.address)
        return 1.0 if d - bias <= stored else 0.0
    fu0, fv0, fu, fv = bilinear_footprint(u, v)
    iu, iv = int(fu0), int(fv0)
    acc, stored_acc, same = 0.0, 0.0, True
    for corner in range(4):
        cu, cv = iu + (corner & 1), iv + (corner >> 1)
        w = (fu if corner & 1 else 1.0 - fu) * (fv if corner >> 1 else 1.0 - fv)
        stored, d = _fetch(depth_map, light, r, cu, cv, s.address)
        same = same and d == r.depth
        acc += w * (1.0 if d - bias <= stored else 0.0)
        stored_acc += w * stored
    if s.compare == LINEAR and same:
        return 1.0 if r.depth - bias <= stored_acc else 0.0
    return acc  # bilinear, or linear across cube faces (depths of two faces are not interpolated)


@row_function
def _engine_row(surf, light, depth_map, taps, s, total, row, out):
    """Visibility of pixel row ``row`` (int64) into ``out[row]``; ``total`` is the taps' weight sum."""
    for col in range(surf.mask.shape[1]):
        r = _offset_receiver(surf, light, row, col, s)
        if not r.inside:
            out[row, col] = 1.0  # background or outside the light frustum: lit
            continue
        bias = engine_bias(light, r, s)
        cr, sr = 1.0, 0.0
        if s.rotate_ign:  # GLSL's mat2(vec2(c, -s), vec2(s, c)) times the tap (column-major)
            angle = _ign_angle(col, row)
            cr, sr = math.cos(angle), math.sin(angle)
        acc = 0.0
        for k in range(taps.shape[0]):
            if taps[k, 2] != 0.0:
                du = cr * taps[k, 0] + sr * taps[k, 1]
                dv = cr * taps[k, 1] - sr * taps[k, 0]
                acc += taps[k, 2] * _tap(depth_map, light, r, r.u + du, r.v + dv, bias, s)
        out[row, col] = min(max(acc / total, 0.0), 1.0)


@njit(cache=True, nogil=True, _nrt=False)
def _engine_kernel(surf, light, depth_map, taps, s, out, row_lo, row_hi):
    """Visibility of rows [row_lo, row_hi) under the engine filter ``s`` with ``taps`` (N, 3) into
    ``out``, by :func:`_engine_row` (shadowlab.core.techniques.rows)."""
    total = 0.0
    for k in range(taps.shape[0]):
        total += taps[k, 2]
    for row in range(row_lo, row_hi):
        _engine_row(surf, light, depth_map, taps, s, total, row, out)


def engine_settings(flt) -> EngineSettings:
    """The kernel's record of an EngineFilter."""
    return EngineSettings(ENGINE_COMPARE_MODES.index(flt.compare), ENGINE_ADDRESS_MODES.index(flt.address),
                          float(flt.constant), float(flt.slope), flt.slope_form == "tan", flt.combine == "max",
                          bool(flt.divide_by_w), float(flt.normal_offset), flt.normal_offset_units == "texels",
                          flt.normal_offset_scale == "sin_theta", float(flt.max_bias),
                          flt.rotation == "interleaved_gradient_noise")


def engine_visibility(gb, sm, flt) -> np.ndarray:
    """(H, W) float32 visibility of the G-buffer under engine filter ``flt`` (1 = lit).

    ``gb`` and ``sm`` must have been checked (:func:`shadowlab.core.techniques.check_buffers`);
    ``flt`` is an EngineFilter (its taps an (N, 3) float64 array with a positive weight sum).
    """
    taps = np.ascontiguousarray(flt.taps, dtype=np.float64)
    if taps.ndim != 2 or taps.shape[1] != 3 or len(taps) == 0 or not np.all(np.isfinite(taps)) or \
            not taps[:, 2].sum() > 0 or np.any(taps[:, 2] < 0):
        raise ParameterError("engine filter taps must be an (N, 3) finite array of (du, dv, weight >= 0), weights > 0 in sum")
    out = np.empty(gb.mask.shape, dtype=np.float32)
    run_items(_engine_kernel, out.shape[0], surfaces(gb), light_space(sm), sm.depth, taps, engine_settings(flt), out)
    return out
