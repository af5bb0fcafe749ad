"""An engine's PCSS as data: the ``[pcss]`` table of an engine filter (docs/engine-filters.md).

Per pixel, after the receiver and its bias as in :mod:`.engine`: a blocker search reads the
stored depth (nearest texel, or the 2 x 2 depths interpolated) at the search taps times the
light size (texels), unrotated; the blockers are the reads below the receiver's window depth
d (minus the bias). No blocker: lit. Otherwise the filter taps (the lookup's taps, a unit disk)
are scaled by ``(d - mean blocker depth + penumbra_offset / map side) * light size`` texels,
rotated per pixel (``rotation``), compared as the lookup says, averaged with their weights,
and with ``blocker_falloff`` moved towards lit by ``d - mean blocker depth``
(Babylon's ``mix(shadow, 1, depthMetric - avgBlockerDepth)``).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from ...vocab.constants import DIRECTIONAL
from ..lightspace import light_space
from ..parallel import run_items
from .engine import _fetch, _ign_angle, _offset_receiver, _tap, engine_bias, engine_settings
from .receiver import bilinear_footprint, surfaces

ROTATE_NONE, ROTATE_IGN, ROTATE_GETRAND = 0, 1, 2


class PcssSettings(NamedTuple):
    """The [pcss] table as the kernel reads it: light size in texels, the penumbra offset
    (window depth), the blocker-search filtering, the falloff flag and the rotation code."""

    light_size: float
    penumbra_offset: float
    search_linear: bool
    blocker_falloff: bool
    rotation: int


# Compile time (issue 15): the kernel is a loop over a range of rows (run on threads by
# parallel.run_items) calling a per-row function; the device functions below are compiled only as parts of
# the kernel: without the CPython and C wrappers (never call one from Python: that crashes) and,
# the row, without reference counting (``_nrt=False``: it neither allocates nor keeps an array,
# and its inlined helpers' record arguments would otherwise be counted per pixel).
_device = njit(cache=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)
_device_arrays = njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)


@_device_arrays
def _stored(depth_map, light, r, u, v, linear, address):
    """The stored depth at map position (u, v): the nearest texel's, or the 2 x 2 bilinear one."""
    if not linear:
        return _fetch(depth_map, light, r, int(math.floor(u)), int(math.floor(v)), address)[0]
    fu0, fv0, fu, fv = bilinear_footprint(u, v)
    iu, iv = int(fu0), int(fv0)
    acc = 0.0
    for corner in range(4):
        w = (fu if corner & 1 else 1.0 - fu) * (fv if corner >> 1 else 1.0 - fv)
        acc += w * _fetch(depth_map, light, r, iu + (corner & 1), iv + (corner >> 1), address)[0]
    return acc


@_device
def _getrand_angle(light, r):
    """Babylon's pi getRand(vPositionFromLight.xy): the receiver's light clip-space x, y (not
    divided by w), fract(sin(12.9898 x + 78.233 y) 43758.5453) pi, in float64."""
    res = light.resolution
    w = 1.0 if light.ltype == DIRECTIONAL else r.linear  # clip w: the linear light depth, 1 if orthographic
    x = (2.0 * r.u / res - 1.0) * w
    y = (1.0 - 2.0 * r.v / res) * w
    h = math.sin(x * 12.9898 + y * 78.233) * 43758.5453
    return (h - math.floor(h)) * 3.1415926


@njit(cache=True, nogil=True, _nrt=False)
def _pcss_kernel(surf, light, depth_map, taps, search, s, p, out, row_lo, row_hi):
    """Visibility of rows [row_lo, row_hi) under the engine filter ``s`` with PCSS ``p`` into
    ``out``, by :func:`_pcss_row`."""
    total = 0.0
    for k in range(taps.shape[0]):
        total += taps[k, 2]
    for row in range(row_lo, row_hi):
        _pcss_row(surf, light, depth_map, taps, search, total, s, p, row, out)


@_device_arrays
def _pcss_row(surf, light, depth_map, taps, search, total, s, p, row, out):
    """Row ``row`` of :func:`_pcss_kernel`; ``total``: the sum of the taps' weights."""
    for col in range(out.shape[1]):
        r = _offset_receiver(surf, light, row, col, s)
        if not r.inside:
            out[row, col] = 1.0
            continue
        bias = engine_bias(light, r, s)
        d = r.depth - bias
        blockers, count = 0.0, 0
        for k in range(search.shape[0]):
            z = _stored(depth_map, light, r, r.u + search[k, 0] * p.light_size,
                        r.v + search[k, 1] * p.light_size, p.search_linear, s.address)
            if z < d:
                blockers += z
                count += 1
        if count == 0:
            out[row, col] = 1.0  # no blocker found: lit
            continue
        gap = d - blockers / count
        radius = (gap + p.penumbra_offset) * p.light_size
        cr, sr = 1.0, 0.0
        if p.rotation == ROTATE_IGN:  # Godot's mat2(vec2(c, -s), vec2(s, c)): turns by -a
            angle = _ign_angle(col, row)
            cr, sr = math.cos(angle), math.sin(angle)
        elif p.rotation == ROTATE_GETRAND:  # Babylon's (x c - y s, y c + x s) with y up = this with v down
            angle = _getrand_angle(light, r)
            cr, sr = math.cos(angle), math.sin(angle)
        acc = 0.0
        for k in range(taps.shape[0]):
            if taps[k, 2] != 0.0:
                du = (cr * taps[k, 0] + sr * taps[k, 1]) * radius
                dv = (cr * taps[k, 1] - sr * taps[k, 0]) * radius
                acc += taps[k, 2] * _tap(depth_map, light, r, r.u + du, r.v + dv, bias, s)
        vis = acc / total
        if p.blocker_falloff:
            vis = vis + (1.0 - vis) * gap
        out[row, col] = min(max(vis, 0.0), 1.0)


def pcss_settings(flt, resolution: int) -> PcssSettings:
    """The kernel's record of an EngineFilter's [pcss] table for a map of ``resolution`` texels."""
    pc = flt.pcss
    size = pc.light_size * resolution if pc.light_size_units == "map" else pc.light_size
    rotation = {"none": ROTATE_NONE, "interleaved_gradient_noise": ROTATE_IGN}.get(flt.rotation, ROTATE_GETRAND)
    return PcssSettings(float(size), float(pc.penumbra_offset) / resolution, pc.search_filter == "linear",
                        bool(pc.blocker_falloff), rotation)


def pcss_visibility(gb, sm, flt) -> np.ndarray:
    """(H, W) float32 visibility of the G-buffer under engine filter ``flt`` with a [pcss]
    table (1 = lit); buffers checked as for :func:`.engine.engine_visibility`."""
    taps = np.ascontiguousarray(flt.taps, dtype=np.float64)
    search = np.ascontiguousarray(flt.pcss.search, dtype=np.float64)
    out = np.empty(gb.mask.shape, dtype=np.float32)
    run_items(_pcss_kernel, out.shape[0], surfaces(gb), light_space(sm), sm.depth, taps, search,
              engine_settings(flt), pcss_settings(flt, sm.resolution), out)
    return out
