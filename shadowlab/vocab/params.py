"""Technique parameters: the one table of names, defaults, units and ranges, and its checks.

``TECHNIQUE_PARAMS[technique][name]`` is a :class:`Param`. Depth units: "window" parameters
are in window depth [0, 1] of the light's projection; "world" in world units; "texels" in
shadow-map texels. The docs' parameter tables are generated from this table.
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

from .constants import (MAX_KERNEL_SIDE, MAX_REFERENCE_SAMPLES, MAX_REFERENCE_SEED, MAX_SEED, MAX_TAPS, MAX_TEXELS,
                        MAX_WORLD)
from .errors import ParameterError, closest, escape, show

# Window-depth parameters (biases, VSM's variance floor) live in [0, 1]: a larger value is the
# whole depth range.
MAX_WINDOW = 1.0
# PCSS's light size: an angle of a directional light stays below 90 degrees (a half angle below
# 45, whose tangent the penumbra grows with); the same bound holds for a world-unit width.
MAX_LIGHT_SIZE = 90.0


class ShadowlabWarning(UserWarning):
    """A technique's assumption does not hold for this scene (the result is still computed)."""


@dataclass(frozen=True)
class Param:
    """One technique parameter: default, unit, documentation and the accepted range or choices."""

    default: object
    unit: str
    doc: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    choices: tuple | None = None
    odd: bool = False
    integer: bool = False
    boolean: bool = False


BIAS_PARAMS = {
    "constant_bias": Param(0.0, "window depth", "constant depth bias subtracted from the receiver", lo=0.0,
                           hi=MAX_WINDOW),
    "slope_bias": Param(0.0, "window depth", "slope-scaled bias: times (1 - n.l) or tan(theta), see slope_mode", lo=0.0,
                        hi=MAX_WINDOW),
    "slope_mode": Param("one_minus_ndotl", "-", "'one_minus_ndotl': max(slope*(1-n.l), constant); "
                        "'tan': constant + slope*tan(theta)", choices=("one_minus_ndotl", "tan")),
    "max_bias": Param(0.01, "window depth", "upper clamp of the total bias", lo=0.0, hi=MAX_WINDOW),
    "normal_offset": Param(0.0, "texels", "move the lookup point along the geometric normal by this many "
                           "texels' world size at the receiver", lo=0.0, hi=MAX_TEXELS),
}
PATTERN_PARAMS = {
    "samples": Param(16, "taps", "number of taps of a 'poisson' or 'vogel' kernel", lo=1, hi=MAX_TAPS, integer=True),
    "rotate": Param(True, "-", "rotate the tap pattern per pixel by a hash of the pixel (deterministic)", boolean=True),
    "seed": Param(0, "-", "seed of the per-pixel rotation hash", lo=0, hi=MAX_SEED, integer=True),
}

# Prefilter of every filterable technique (vsm, esm and the moment family).
FILTER_PARAMS = {
    "blur": Param(5, "texels", "width of the separable prefilter (odd; 1 = none)", lo=1, hi=MAX_KERNEL_SIDE,
                  integer=True, odd=True),
    "filter": Param("box", "-", "prefilter shape", choices=("box", "gaussian")),
}
# EVSM warps t in [0, 1] to 2t - 1 in [-1, 1] and stores exp(c x), exp(2 c x): a map stored in
# float32, as a GPU stores it, needs exp(2c) < 3.4e38, i.e. c < 44.
MAX_EVSM_EXPONENT = 42.0
EVSM_COMMON = {
    **FILTER_PARAMS,
    "positive_exponent": Param(40.0, "1 / warped depth", "c+ of the positive warp exp(c+ (2z - 1)); its second "
                               "moment exp(2 c+) must fit float32", lo=0.0, lo_open=True, hi=MAX_EVSM_EXPONENT),
    "min_variance": Param(1e-6, "normalised depth^2", "variance floor in depth units, carried into each warped "
                          "space by the warp's slope: (dw/dz)^2 min_variance", lo=0.0, hi=MAX_WINDOW),
    "light_bleed_reduction": Param(0.2, "-", "cut each Chebyshev tail: p' = clamp((p - a)/(1 - a))",
                                   lo=0.0, hi=0.999),
}

TECHNIQUE_PARAMS = {
    "hard": {},
    "bias": dict(BIAS_PARAMS, constant_bias=Param(0.0005, "window depth", BIAS_PARAMS["constant_bias"].doc, lo=0.0,
                                     hi=MAX_WINDOW),
                 slope_bias=Param(0.002, "window depth", BIAS_PARAMS["slope_bias"].doc, lo=0.0, hi=MAX_WINDOW)),
    "second_depth": {
        "variant": Param("midpoint", "-", "'midpoint' (Woo: compare with the mean of the first and second "
                         "depths) or 'second' (Wang & Molnar: compare with the second depth)",
                         choices=("midpoint", "second")),
        "constant_bias": BIAS_PARAMS["constant_bias"],
    },
    "pcf": dict(BIAS_PARAMS, **{
        "kernel": Param("box", "-", "'box' (N x N texels), 'poisson', 'vogel' (disk taps) or 'bilinear' "
                        "(2 x 2 weighted, as GPU hardware PCF)", choices=("box", "poisson", "vogel", "bilinear")),
        "size": Param(3, "texels", "side N of the box kernel (odd)", lo=1, hi=MAX_KERNEL_SIDE, integer=True, odd=True),
        "radius": Param(1.5, "texels", "radius of a 'poisson' or 'vogel' kernel", lo=0.0, hi=MAX_TEXELS),
        "receiver_plane": Param(True, "-", "compare each tap with the receiver's tangent plane "
                                "(receiver-plane depth bias), so wide kernels do not shadow sloped receivers",
                                boolean=True),
        "constant_bias": Param(0.0005, "window depth", BIAS_PARAMS["constant_bias"].doc, lo=0.0, hi=MAX_WINDOW),
        "slope_bias": Param(0.002, "window depth", BIAS_PARAMS["slope_bias"].doc, lo=0.0, hi=MAX_WINDOW),
    }, **PATTERN_PARAMS),
    "pcss": {
        "light_size": Param(None, "world / degrees", "area light width (spot, world units), diameter "
                            "(point) or angular width in degrees (directional); default: the scene's", lo=0.0,
                            hi=MAX_LIGHT_SIZE),
        # Accurate by default (issue 15): 32 + 100 taps keep the penumbra's mean absolute error
        # under 0.04 against the closed form of a square occluder under a square light
        # (tests/test_techniques.py); NVIDIA's 16 + 16 gave 0.076-0.096, 32 + 64 0.037-0.044.
        "blocker_samples": Param(32, "taps", "blocker-search taps (an n x n grid, n = round(sqrt))", lo=1,
                                 hi=MAX_TAPS, integer=True),
        "filter_samples": Param(100, "taps", "filtering taps (an n x n grid, n = round(sqrt); a disk for "
                                "point lights)", lo=1, hi=MAX_TAPS, integer=True),
        "search": Param("similar_triangles", "-", "blocker-search region: 'similar_triangles' from the "
                        "light size and receiver depth, or 'fixed' (search_radius)",
                        choices=("similar_triangles", "fixed")),
        "search_radius": Param(8.0, "texels", "half width of the 'fixed' search region", lo=0.0, lo_open=True,
                               hi=MAX_TEXELS),
        "max_search_radius": Param(256.0, "texels", "clamp of the search half width", lo=0.0, lo_open=True,
                                   hi=MAX_TEXELS),
        "max_filter_radius": Param(256.0, "texels", "clamp of the filter half width", lo=0.0, lo_open=True,
                                   hi=MAX_TEXELS),
        "blocker_bias": Param(0.0, "world", "linear-depth bias of the blocker test", lo=0.0, hi=MAX_WORLD),
        "receiver_plane": Param(True, "-", "receiver-plane depth bias in search and filter", boolean=True),
        "normal_offset": Param(1.0, "texels", BIAS_PARAMS["normal_offset"].doc, lo=0.0, hi=MAX_TEXELS),
        "linear_bias": Param(0.0, "world", "linear-depth bias of the filter comparisons", lo=0.0, hi=MAX_WORLD),
        "rotate": PATTERN_PARAMS["rotate"],
        "seed": PATTERN_PARAMS["seed"],
    },
    "vsm": {
        "blur": Param(5, "texels", "width of the separable prefilter (odd; 1 = none)", lo=1, hi=MAX_KERNEL_SIDE,
                      integer=True, odd=True),
        "filter": Param("box", "-", "prefilter shape", choices=("box", "gaussian")),
        "min_variance": Param(1e-6, "normalised depth^2", "variance floor against numerical acne", lo=0.0,
                              hi=MAX_WINDOW),
        "light_bleed_reduction": Param(0.2, "-", "cut the Chebyshev tail: p' = clamp((p - a)/(1 - a))",
                                       lo=0.0, hi=0.999),
    },
    "esm": {
        "blur": Param(5, "texels", "width of the separable prefilter (odd; 1 = none)", lo=1, hi=MAX_KERNEL_SIDE,
                      integer=True, odd=True),
        "filter": Param("box", "-", "prefilter shape", choices=("box", "gaussian")),
        "exponent": Param(80.0, "1 / normalised depth", "ESM sharpness c in exp(-c (d - z))", lo=0.0, lo_open=True,
                          hi=200.0),
    },
    "evsm2": dict(EVSM_COMMON),
    "evsm4": dict(EVSM_COMMON, negative_exponent=Param(
        5.0, "1 / warped depth", "c- of the negative warp -exp(-c- (2z - 1)); its second moment exp(2 c-) must fit "
        "float32", lo=0.0, lo_open=True, hi=MAX_EVSM_EXPONENT)),
    "msm": {
        "blur": FILTER_PARAMS["blur"],
        "filter": FILTER_PARAMS["filter"],
        "variant": Param("hamburger", "-", "'hamburger' (support on the real line) or 'hausdorff' (support in "
                         "[-1, 1], a four-point solution where the three-point one leaves it)",
                         choices=("hamburger", "hausdorff")),
        "moment_bias": Param(3e-5, "-", "alpha: the moments are blended (1 - alpha) b + alpha (0, 0.63, 0, 0.63) "
                             "towards a well-conditioned distribution (Peters & Klein 2015)", lo=0.0, lo_open=True,
                             hi=0.5),
        "depth_bias": Param(0.002, "normalised depth", "subtracted from the receiver's normalised depth before the "
                            "moment test: sloped receivers spread depth across the filter, which four moments "
                            "read as occluders in front", lo=0.0, hi=MAX_WINDOW),
    },
}


def technique_names():
    return tuple(TECHNIQUE_PARAMS)


def check_params(name: str, params: dict) -> dict:
    """Validate a technique name and its parameters; returns the full parameter set with defaults."""
    if not isinstance(name, str):
        raise ParameterError(f"a technique is named by a string (one of {', '.join(TECHNIQUE_PARAMS)}), "
                             f"got {type(name).__name__} {show(name)}")
    if name not in TECHNIQUE_PARAMS:
        raise ParameterError(f"unknown technique '{escape(name)}'{closest(name, TECHNIQUE_PARAMS)}; "
                             f"choose one of {', '.join(TECHNIQUE_PARAMS)}")
    if not isinstance(params, dict):
        raise ParameterError(f"parameters of '{name}' must be a table of name -> value, got {type(params).__name__}")
    spec = TECHNIQUE_PARAMS[name]
    out = {}
    for key, value in params.items():
        if key not in spec:
            known = ", ".join(spec) or "none"
            raise ParameterError(f"technique '{name}' has no parameter {show(key)}{closest(key, spec)}; "
                                 f"its parameters: {known}")
        out[key] = _check_value(name, key, spec[key], value)
    for key, p in spec.items():
        out.setdefault(key, p.default)
    return out


def _check_value(name, key, p: Param, value):
    where = f"{name}.{key}"
    if p.choices is not None:
        if not isinstance(value, str) or value not in p.choices:
            raise ParameterError(f"{where} must be one of {', '.join(p.choices)}, got {show(value)}"
                                 f"{closest(value, p.choices)}")
        return value
    if p.boolean:
        if isinstance(value, str) and value.lower() in ("true", "false", "1", "0"):
            return value.lower() in ("true", "1")
        if not isinstance(value, bool):
            raise ParameterError(f"{where} must be true or false, got {show(value)}")
        return value
    if value is None and p.default is None:
        return None
    return _check_number(where, p, value)


def _check_number(where, p: Param, value):
    """A number of parameter ``p``: exact bounds (a 400-digit integer is compared, never converted)."""
    if isinstance(value, bool) or (not isinstance(value, (numbers.Real, str))):
        raise ParameterError(f"{where} must be a number ({p.unit}), got {show(value)}")
    if isinstance(value, numbers.Integral):
        exact = int(value)
    else:
        try:
            exact = float(value)
        except (TypeError, ValueError, OverflowError):
            raise ParameterError(f"{where} must be a number ({p.unit}), got {show(value)}") from None
        if not math.isfinite(exact):
            raise ParameterError(f"{where} must be a finite number ({p.unit}), got {show(value)}")
        if p.integer:
            if not exact.is_integer():
                raise ParameterError(f"{where} must be an integer, got {show(value)}")
            exact = int(exact)
    if p.lo is not None and (exact < p.lo or (p.lo_open and exact == p.lo)):
        raise ParameterError(f"{where} must be {'>' if p.lo_open else '>='} {p.lo} ({p.unit}), got {show(value)}")
    if p.hi is not None and exact > p.hi:
        raise ParameterError(f"{where} must be <= {p.hi if isinstance(p.hi, int) else format(p.hi, 'g')} "
                             f"({p.unit}), got {show(value)}")
    if p.integer:
        if p.odd and exact % 2 != 1:
            raise ParameterError(f"{where} must be odd, got {show(value)}")
        return exact
    try:
        return float(exact)
    except OverflowError:  # only without an upper bound
        raise ParameterError(f"{where} must be a finite number ({p.unit}), got {show(value)}") from None


def check_seed(seed, name: str = "seed", hi: int = MAX_REFERENCE_SEED) -> int:
    """An integer seed in [0, ``hi``] (the reference's jitter hash takes 64 bits): refused, never aliased."""
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
        if isinstance(seed, numbers.Real) and not isinstance(seed, bool) and math.isfinite(seed) and \
                float(seed).is_integer():
            seed = int(seed)
        else:
            raise ParameterError(f"{name} must be an integer, got {show(seed)}")
    seed = int(seed)
    if not 0 <= seed <= hi:
        raise ParameterError(f"{name} must be in [0, {hi}], got {show(seed)}")
    return seed


def check_samples(samples, name: str = "samples", hi: int = MAX_REFERENCE_SAMPLES) -> int:
    """The reference's light samples per pixel: an integer in [1, ``hi``] (1 = the hard reference)."""
    if isinstance(samples, bool) or not isinstance(samples, numbers.Integral):
        if isinstance(samples, numbers.Real) and not isinstance(samples, bool) and math.isfinite(samples) and \
                float(samples).is_integer():
            samples = int(samples)
        else:
            raise ParameterError(f"{name} must be an integer, got {show(samples)}")
    samples = int(samples)
    if not 1 <= samples <= hi:
        raise ParameterError(f"{name} must be in [1, {hi}], got {show(samples)}")
    return samples


def check_scene_params(params: dict, where: str) -> None:
    """Validate a scene file's ``params`` table: {technique: {parameter: value}}."""
    for name, values in params.items():
        if name not in TECHNIQUE_PARAMS:
            raise ParameterError(f"{where}: unknown technique {show(name)}{closest(name, TECHNIQUE_PARAMS)}")
        if not isinstance(values, dict):
            raise ParameterError(f"{where}.{escape(name)}: must be a table of parameter -> value")
        try:
            check_params(name, values)
        except ParameterError as exc:
            raise ParameterError(f"{where}: {exc}") from None
