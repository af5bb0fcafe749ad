"""Second-depth shadow mapping: compare with the midpoint of the first two depths (Woo) or
with the second depth (Wang & Molnar), so front faces of closed casters never self-shadow."""
from __future__ import annotations

import warnings

import numpy as np
from numba import njit

from ...vocab.constants import LIGHT_TYPE_CODES, POINT
from ...vocab.params import ShadowlabWarning
from ..lightspace import light_space, locate_texel
from ..parallel import run_items
from ..depthformat import is_reversed
from .receiver import (BiasSettings, depth_test, flat_surfaces, key_passes, one_face_receivers, receiver_at,
                       receiver_row, surfaces)
from .rows import row_function


@row_function
def _second_depth_row(surf, light, depth_map, second_map, midpoint, constant, reversed_z, row, out):
    """Visibility of pixel row ``row`` (int64) into ``out[row]``, as :func:`_second_depth_kernel`."""
    for col in range(surf.mask.shape[1]):
        r = receiver_at(surf, light, row, col, 0.0)
        if not r.inside:
            out[row, col] = 1.0
            continue
        face, t_row, t_col, ok = locate_texel(light, r.face, r.u, r.v)
        first = np.float64(depth_map[face, t_row, t_col])
        second = np.float64(second_map[face, t_row, t_col])
        threshold = 0.5 * (first + second) if midpoint else second
        out[row, col] = 1.0 if depth_test(r.depth, constant, threshold, reversed_z) else 0.0


@njit(cache=True, nogil=True, _nrt=False)
def _second_depth_kernel(surf, light, depth_map, second_map, midpoint, constant, reversed_z, out, row_lo, row_hi):
    """Visibility of rows [row_lo, row_hi) against (first + second) / 2 (``midpoint``) or the second
    depth, minus ``constant`` (the midpoint of reversed depths is the reversed midpoint: the same
    test, GL_GREATER); :func:`_second_depth_row` per row (shadowlab.core.techniques.rows)."""
    for row in range(row_lo, row_hi):
        _second_depth_row(surf, light, depth_map, second_map, midpoint, constant, reversed_z, row, out)


@row_function
def _one_face_second_depth_row(depth_texels, second_texels, rec, midpoint, reversed_z, row, out):
    """Row ``row`` of ``out`` under a one-face light: each receiver of ``rec`` (a ReceiverRow,
    its key the receiver's depth less the constant bias) against its texel's threshold, as
    :func:`_second_depth_row` (``depth_texels``, ``second_texels``: the face's maps, raveled)."""
    for col in range(out.shape[1]):
        t = rec.texel[col]
        if t < 0:
            out[row, col] = 1.0
            continue
        first = np.float64(depth_texels[t])
        second = np.float64(second_texels[t])
        threshold = 0.5 * (first + second) if midpoint else second
        out[row, col] = 1.0 if key_passes(rec.key[col], threshold, reversed_z) else 0.0


@njit(cache=True, nogil=True, _nrt=False)
def _one_face_second_depth_rows(flat, light, depth_texels, second_texels, bias, midpoint, reversed_z, out, row_lo,
                                row_hi, rec):
    """:func:`_one_face_second_depth_kernel` over rows [row_lo, row_hi) with its scratch."""
    for row in range(row_lo, row_hi):
        one_face_receivers(flat, light, bias, reversed_z, row, rec)
        _one_face_second_depth_row(depth_texels, second_texels, rec, midpoint, reversed_z, row, out)


@njit(cache=True, nogil=True)
def _one_face_second_depth_kernel(surf, light, depth_map, second_map, midpoint, constant, reversed_z, out, row_lo,
                                  row_hi):
    """:func:`_second_depth_kernel` for a light with one face (spot, directional): a row's
    receivers first, vectorised (receiver.one_face_receivers), then their thresholds. The
    constant bias as BiasSettings (no slope, capped at itself), which slope_bias returns as it
    is, so the key is depth_test's d - constant (or (1 - d) + constant)."""
    bias = BiasSettings(constant, 0.0, False, constant, 0.0)
    _one_face_second_depth_rows(flat_surfaces(surf), light, depth_map.reshape(depth_map.size),
                                second_map.reshape(second_map.size), bias, midpoint, reversed_z, out, row_lo, row_hi,
                                receiver_row(out.shape[1]))


def second_depth(gb, sm, variant, constant_bias):
    """Second-depth shadow mapping: Woo's midpoint (default) or Wang & Molnar's second depth."""
    if sm.open_casters:
        warnings.warn(f"second_depth assumes closed casters, but {', '.join(sm.open_casters)} "
                      f"{'is' if len(sm.open_casters) == 1 else 'are'} not watertight: expect light leaks "
                      f"or acne on them", ShadowlabWarning, stacklevel=3)
    out = np.empty(gb.mask.shape, dtype=np.float32)
    kernel = _second_depth_kernel if LIGHT_TYPE_CODES[sm.light_type] == POINT else _one_face_second_depth_kernel
    run_items(kernel, out.shape[0], surfaces(gb), light_space(sm), sm.depth, sm.second_depth, variant == "midpoint",
              float(constant_bias), is_reversed(sm.depth_format), out)
    return out
