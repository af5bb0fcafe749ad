"""The moment family beyond VSM: exponential variance shadow maps (EVSM, two or four moments) and
moment shadow maps (MSM, four moments; Peters & Klein 2015, "Moment Shadow Mapping").

Every map starts from the normalised linear light depth t = (z - near) / (far - near) in
[0, 1] (empty texels 1, as :func:`~.filterable.normalized_depth`), mapped to x = 2t - 1 in
[-1, 1]; it is warped per technique, prefiltered like VSM (separable box or Gaussian, per
face), and fetched bilinearly at the receiver (across cube faces for point lights).

* ``evsm2`` stores (e, e^2) of the positive warp e = exp(c+ x); ``evsm4`` adds (n, n^2) of the
  negative warp n = -exp(-c- x). Each pair gives Chebyshev's upper bound at the receiver's warped
  depth; the visibility is the smaller of the bounds, after the light-bleeding reduction
  p' = clamp((p - a) / (1 - a), 0, 1). The variance floor is given in depth units and carried
  into each warped space by the warp's slope: floor_w = min_variance (dw/dt)^2 at the receiver.
* ``msm`` stores (x, x^2, x^3, x^4). At the receiver x_f the moments b are biased,
  b' = (1 - alpha) b + alpha (0, 0.63, 0, 0.63) (the moments of a well-spread distribution on
  [-1, 1], so the Hankel matrix stays positive definite), the Hankel system
  B c = (1, x_f, x_f^2) is solved by Cholesky (B = L D L^T), the roots x2 <= x3 of
  c1 + c2 x + c3 x^2 are the two other depths of the three-point distribution {x_f, x2, x3}
  with these moments, and the shadow intensity G is the weight of its points in front of x_f.
  The ``hausdorff`` variant keeps the support in [-1, 1]: when a root leaves it, the
  four-point solution {-1, x_f, x_free, 1} is used instead. Visibility is 1 - G.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from ...vocab.constants import LIGHT_TYPE_CODES, POINT
from ...vocab.errors import ParameterError
from ..lightspace import light_space
from ..parallel import run_items
from .filterable import (CHANNEL_0, CHANNEL_1, CHANNEL_2, CHANNEL_3, bilinear_fetch, chebyshev_upper_bound,
                         normalized_depth, one_face_bilinear, prefilter)
from .receiver import flat_surfaces, linear_receiver_row, one_face_linear_receivers, receiver_at, surfaces
from .rows import row_function

EVSM2, EVSM4, MSM = 0, 1, 2
# Peters & Klein's bias target on [-1, 1]: moments (0, 0.63, 0, 0.63) of a symmetric
# distribution with weight 0.37 at 0 and 0.315 at each of -1 and +1 (three points: B is
# positive definite).
MSM_BIAS_TARGET = (0.0, 0.63, 0.0, 0.63)


class MomentSettings(NamedTuple):
    """method: EVSM2, EVSM4 or MSM; positive, negative: EVSM exponents c+, c- (per unit of
    x = 2t - 1); min_variance (normalised depth^2) and bleed (in [0, 1)) of EVSM; moment_bias
    (alpha), depth_bias (normalised depth) and hausdorff (the variant) of MSM."""

    method: int
    positive: float
    negative: float
    min_variance: float
    bleed: float
    moment_bias: float
    depth_bias: float
    hausdorff: bool


@njit(cache=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _expect_cubic(b1, b2, b3, a, b, c):
    """E[(x - a)(x - b)(x - c)] of a distribution with moments (1, b1, b2, b3)."""
    return b3 - (a + b + c) * b2 + (a * b + a * c + b * c) * b1 - a * b * c


@njit(cache=True)
def hamburger_roots(b1, b2, b3, b4, xf):
    """The two other depths (x2 <= x3) of the three-point distribution {xf, x2, x3} with moments
    (1, b1, b2, b3, b4): Cholesky of the Hankel matrix B, B c = (1, xf, xf^2), roots of
    c1 + c2 x + c3 x^2. ok is False when B is not positive definite or the roots are not real."""
    d22 = b2 - b1 * b1
    if not d22 > 0.0:
        return 0.0, 0.0, False
    l32 = (b3 - b1 * b2) / d22
    d33 = b4 - b2 * b2 - l32 * l32 * d22
    if not d33 > 0.0:
        return 0.0, 0.0, False
    # L y = (1, xf, xf^2), then D and L^T: c = L^-T D^-1 L^-1 (1, xf, xf^2).
    y2 = xf - b1
    y3 = xf * xf - b2 - l32 * y2
    c3 = y3 / d33
    c2 = y2 / d22 - l32 * c3
    c1 = 1.0 - b1 * c2 - b2 * c3
    if c3 == 0.0:
        return 0.0, 0.0, False
    p = c2 / c3
    q = c1 / c3
    disc = 0.25 * p * p - q
    if disc < 0.0:
        return 0.0, 0.0, False
    r = math.sqrt(disc)
    return -0.5 * p - r, -0.5 * p + r, True


@njit(cache=True)
def _three_point_intensity(b1, b2, xf, x2, x3):
    """Weight of the points of {xf, x2, x3} (x2 <= x3) in front of xf, from the Lagrange form
    w_i = (b2 - b1 (x_j + x_k) + x_j x_k) / ((x_i - x_j)(x_i - x_k))."""
    if xf <= x2:
        return 0.0
    w2 = (b2 - b1 * (xf + x3) + xf * x3) / ((x2 - xf) * (x2 - x3)) if x3 != x2 else 0.0
    if xf <= x3:
        return w2
    wf = (b2 - b1 * (x2 + x3) + x2 * x3) / ((xf - x2) * (xf - x3))
    return 1.0 - wf


@njit(cache=True)
def _four_point_intensity(b1, b2, b3, b4, xf):
    """Hausdorff on [-1, 1]: the distribution {-1, xf, x_free, 1} with these moments (x_free =
    E[x Q] / E[Q], Q = (x^2 - 1)(x - xf)); the weight of its points in front of xf."""
    if xf <= -1.0:
        return 0.0
    if xf >= 1.0:
        return 1.0
    eq = b3 - xf * b2 - b1 + xf
    if eq == 0.0:
        return 0.0
    x = (b4 - xf * b3 - b2 + xf * b1) / eq
    w_lo = _expect_cubic(b1, b2, b3, xf, x, 1.0) / ((-1.0 - xf) * (-1.0 - x) * (-2.0))
    g = w_lo
    if -1.0 < x < xf:
        g += _expect_cubic(b1, b2, b3, -1.0, xf, 1.0) / ((x + 1.0) * (x - xf) * (x - 1.0))
    return g


@njit(cache=True)
def msm_intensity(b1, b2, b3, b4, xf, moment_bias, hausdorff):
    """Shadow intensity G in [0, 1] (1 = fully shadowed) of a receiver at depth ``xf`` in [-1, 1]
    from the four moments (b1..b4) of x, after the moment bias."""
    a = moment_bias
    b1 = (1.0 - a) * b1 + a * MSM_BIAS_TARGET[0]
    b2 = (1.0 - a) * b2 + a * MSM_BIAS_TARGET[1]
    b3 = (1.0 - a) * b3 + a * MSM_BIAS_TARGET[2]
    b4 = (1.0 - a) * b4 + a * MSM_BIAS_TARGET[3]
    x2, x3, ok = hamburger_roots(b1, b2, b3, b4, xf)
    if not ok:
        # Only when rounding breaks the biased matrix's positive definiteness: no occluder known.
        return 0.0
    if hausdorff and (x2 < -1.0 or x3 > 1.0):
        g = _four_point_intensity(b1, b2, b3, b4, xf)
    else:
        g = _three_point_intensity(b1, b2, xf, x2, x3)
    return min(max(g, 0.0), 1.0)


@njit(cache=True, inline="always")
def _moment_visibility(settings, t, b0, b1, b2, b3):
    """EVSM or MSM visibility of a receiver at normalised depth ``t`` from the fetched moments
    b0..b3 (channels 2 and 3 only read by EVSM4 and MSM)."""
    if settings.method == MSM:
        xf = 2.0 * (t - settings.depth_bias) - 1.0
        return 1.0 - msm_intensity(b0, b1, b2, b3, xf, settings.moment_bias, settings.hausdorff)
    x = 2.0 * t - 1.0
    e = math.exp(settings.positive * x)
    slope = 2.0 * settings.positive * e  # de/dt
    vis = chebyshev_upper_bound(b0, b1, e, settings.min_variance * slope * slope, settings.bleed)
    if settings.method == EVSM4:
        n = -math.exp(-settings.negative * x)
        slope = -2.0 * settings.negative * n  # dn/dt > 0
        vis = min(vis, chebyshev_upper_bound(b2, b3, n, settings.min_variance * slope * slope, settings.bleed))
    return vis


@row_function
def _moments_row(surf, light, maps, settings, row, out):
    """EVSM or MSM visibility of pixel row ``row`` (int64) into ``out[row]``."""
    width = surf.mask.shape[1]
    near, far = light.near, light.far
    four = maps.shape[0] == 4
    for col in range(width):
        r = receiver_at(surf, light, row, col, 0.0)
        if not r.inside:
            out[row, col] = 1.0
            continue
        t = min(max((r.linear - near) / (far - near), 0.0), 1.0)
        b2 = bilinear_fetch(maps, light, r.face, r.u, r.v, CHANNEL_2) if four else 0.0
        b3 = bilinear_fetch(maps, light, r.face, r.u, r.v, CHANNEL_3) if four else 0.0
        out[row, col] = _moment_visibility(settings, t, bilinear_fetch(maps, light, r.face, r.u, r.v, CHANNEL_0),
                                           bilinear_fetch(maps, light, r.face, r.u, r.v, CHANNEL_1), b2, b3)


@njit(cache=True, nogil=True, _nrt=False)
def _moments_kernel(surf, light, maps, settings, out, row_lo, row_hi):
    """EVSM or MSM visibility of rows [row_lo, row_hi) from the prefiltered (C, F, R, R) ``maps``,
    by :func:`_moments_row` (shadowlab.core.techniques.rows)."""
    for row in range(row_lo, row_hi):
        _moments_row(surf, light, maps, settings, row, out)


@row_function
def _one_face_moments_row(texels, rec, settings, near, far, resolution, row, out):
    """:func:`_moments_row` of a one-face light from the row's receivers ``rec``
    (:class:`~.receiver.LinearReceiverRow`) and the maps' channels raveled (``texels``)."""
    four = texels.shape[0] == 4
    for col in range(out.shape[1]):
        if not rec.inside[col]:
            out[row, col] = 1.0
            continue
        u, v = rec.u[col], rec.v[col]
        t = min(max((rec.linear[col] - near) / (far - near), 0.0), 1.0)
        b2 = one_face_bilinear(texels, CHANNEL_2, resolution, u, v) if four else 0.0
        b3 = one_face_bilinear(texels, CHANNEL_3, resolution, u, v) if four else 0.0
        out[row, col] = _moment_visibility(settings, t, one_face_bilinear(texels, CHANNEL_0, resolution, u, v),
                                           one_face_bilinear(texels, CHANNEL_1, resolution, u, v), b2, b3)


@njit(cache=True, nogil=True, _nrt=False)
def _one_face_moments_rows(flat, light, texels, settings, out, row_lo, row_hi, rec):
    """:func:`_one_face_moments_kernel` over rows [row_lo, row_hi) with its scratch."""
    for row in range(row_lo, row_hi):
        one_face_linear_receivers(flat, light, row, rec)
        _one_face_moments_row(texels, rec, settings, light.near, light.far, light.resolution, row, out)


@njit(cache=True, nogil=True)
def _one_face_moments_kernel(surf, light, maps, settings, out, row_lo, row_hi):
    """:func:`_moments_kernel` for a light with one face (spot, directional), as
    filterable._one_face_filterable_kernel: a row's receivers first, vectorised, then their fetches."""
    _one_face_moments_rows(flat_surfaces(surf), light, maps.reshape(maps.shape[0], maps.shape[2] * maps.shape[3]),
                           settings, out, row_lo, row_hi, linear_receiver_row(out.shape[1]))


def moment_maps(sm, method: int, blur: int, filter: str, positive: float = 0.0, negative: float = 0.0) -> np.ndarray:
    """The prefiltered (C, F, R, R) float64 moments of ``sm``: C = 2 (EVSM2), 4 (EVSM4, MSM)."""
    x = 2.0 * normalized_depth(sm) - 1.0
    if method == MSM:
        warped = (x, x * x, x ** 3, x ** 4)
    else:
        e = np.exp(positive * x)
        warped = (e, e * e)
        if method == EVSM4:
            n = -np.exp(-negative * x)
            warped = warped + (n, n * n)
    out = np.empty((len(warped),) + x.shape, dtype=np.float64)
    for k, channel in enumerate(warped):
        out[k] = prefilter(channel, blur, filter)
    return out


def moment_visibility(gb, sm, maps: np.ndarray, settings: MomentSettings) -> np.ndarray:
    """(H, W) float32 visibility from prefiltered (C, F, R, R) float64 ``maps`` (as
    :func:`moment_maps` makes them for ``settings.method``)."""
    channels = 2 if settings.method == EVSM2 else 4
    if maps.ndim != 4 or maps.shape[0] != channels or maps.shape[1:] != sm.depth.shape:
        raise ParameterError(f"moment maps must be ({channels},) + {sm.depth.shape}, got {maps.shape}")
    out = np.empty(gb.mask.shape, dtype=np.float32)
    kernel = _moments_kernel if LIGHT_TYPE_CODES[sm.light_type] == POINT else _one_face_moments_kernel
    run_items(kernel, out.shape[0], surfaces(gb), light_space(sm), np.ascontiguousarray(maps, dtype=np.float64),
              settings, out)
    return out


def evsm2(gb, sm, blur, filter, positive_exponent, min_variance, light_bleed_reduction):
    """Exponential variance shadow maps, positive warp only: Chebyshev on (e, e^2), e = exp(c+ (2t - 1))."""
    maps = moment_maps(sm, EVSM2, blur, filter, positive_exponent)
    return moment_visibility(gb, sm, maps, MomentSettings(EVSM2, float(positive_exponent), 0.0, float(min_variance),
                                                          float(light_bleed_reduction), 0.0, 0.0, False))


def evsm4(gb, sm, blur, filter, positive_exponent, negative_exponent, min_variance, light_bleed_reduction):
    """EVSM with the positive and the negative warp: the smaller of the two Chebyshev bounds."""
    maps = moment_maps(sm, EVSM4, blur, filter, positive_exponent, negative_exponent)
    return moment_visibility(gb, sm, maps, MomentSettings(EVSM4, float(positive_exponent), float(negative_exponent),
                                                          float(min_variance), float(light_bleed_reduction), 0.0, 0.0,
                                                          False))


def msm(gb, sm, blur, filter, variant, moment_bias, depth_bias):
    """Moment shadow maps (four moments): the three-point (Hamburger) or bounded (Hausdorff) solution."""
    maps = moment_maps(sm, MSM, blur, filter)
    return moment_visibility(gb, sm, maps, MomentSettings(MSM, 0.0, 0.0, 0.0, 0.0, float(moment_bias),
                                                          float(depth_bias), variant == "hausdorff"))
