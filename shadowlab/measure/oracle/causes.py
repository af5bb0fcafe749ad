"""Likely causes: which recognisable mistake explains a difference.

:func:`likely_causes` tries convention mix-ups (from the convention fits), a sub-pixel shift
of the camera image (estimated to 1/16 px; one sample of an MSAA render when the shift is a
standard sample position), a half-texel shift of the light's map, another light camera
(near/far, fov, half extent), too little or too much depth bias, and patterns of where the
differences are; each cause says how many pixels would still differ if it were undone.
Only the pixels their buffer defines count (``defined``).
"""
from __future__ import annotations

import math

import numpy as np

from ...vocab.constants import BIASED_TECHNIQUES
from ...vocab.errors import ShadowlabError
from ...vocab.params import TECHNIQUE_PARAMS, check_params
from ...core.cascaded import CascadedShadowMap
from ...core.engine_filter import EngineFilter, engine_bias_candidates
from ..masks import n_dot_l
from .conventions import Convention
from .difference import buffer_difference
from .files import CHANNEL_NAMES
from .lightcam import describe_changes, light_candidates, map_for_light
from .msaa import MAX_SHIFT_RENDERS, SUBPIXEL, find_shift, matching_sample
from .renders import our_buffer, shifted_shadow_map

# A candidate explains a difference when it leaves at most this fraction of it.
EXPLAINS_RATIO = 0.25
# A region or pattern is "where the differences are" when it holds this share of them.
DOMINANT_SHARE = 0.6
# Half a texel / pixel: the sub-texel shifts tried by the half-texel detector.
HALF_TEXEL = 0.5
# The "bias too large" candidate multiplies the bias by this.
BIAS_SCALE = 4.0


def _half_texel_candidates(scene, gb, sm, technique, params, kind):
    """((du, dv), ours with the light's map moved by (du, dv) texels) for every shift of 0 or
    +-HALF_TEXEL on each axis but (0, 0) (visibility)."""
    shifts = [(du, dv) for du in (-HALF_TEXEL, 0.0, HALF_TEXEL) for dv in (-HALF_TEXEL, 0.0, HALF_TEXEL)
              if (du, dv) != (0.0, 0.0)]
    for du, dv in shifts:
        alt = our_buffer(kind, gb, shifted_shadow_map(scene, sm, du, dv), technique, params)
        yield (du, dv), np.asarray(alt, dtype=np.float64)


def _score(theirs, tolerance, defined):
    """The shift search's objective: (mean |diff| over the defined finite pixels, fraction)."""
    def score(alt):
        r = buffer_difference(theirs, alt, tolerance, defined)
        return (r["mae"] if math.isfinite(r["mae"]) else math.inf, r["fraction"])
    return score


def _shift_cause(kind, shift16, r, what) -> dict:
    """The cause of a sub-pixel shift (du, dv)/16 px of the image or the light's map."""
    du, dv = (x / SUBPIXEL for x in shift16)
    if {abs(shift16[0]), abs(shift16[1])} <= {0, SUBPIXEL // 2}:
        return {"cause": "half_texel", "summary": f"off by half a texel: theirs matches ours with the {what} "
                f"moved by ({du:+.1f}, {dv:+.1f}) texels (u right, v down)",
                "hint": "sample at texel centres (floor(u) + 0.5) / R and use pixel centres at +0.5 "
                        "(no D3D9-style half-pixel offset of the viewport or projection)",
                "fraction_if_fixed": r["fraction"], "shift_texels": [du, dv]}
    return {"cause": "subpixel_shift", "summary": f"sub-pixel offset: theirs matches ours with the {what} moved by "
            f"({shift16[0]:+d}/16, {shift16[1]:+d}/16) px (u right, v down)",
            "hint": "their pixel centres are not at +0.5 (a jittered or offset projection, e.g. TAA jitter left "
                    "on, or one MSAA sample of a non-standard pattern)",
            "fraction_if_fixed": r["fraction"], "shift_texels": [du, dv]}


def _image_shift_causes(kind, samplers, theirs, tolerance, defined, base_fraction, progress=False) -> list:
    """A sub-pixel shift of the camera image (to 1/16 px): one MSAA sample, half a pixel or other."""
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=MAX_SHIFT_RENDERS, desc="searching sub-pixel shifts", unit="render")
    try:
        shift, _ = find_shift(samplers.shifted, _score(theirs, tolerance, defined),
                              None if bar is None else bar.update)
    finally:
        if bar is not None:
            bar.close()
    if shift == (0, 0):
        return []
    r = buffer_difference(theirs, samplers.shifted(*shift), tolerance, defined)
    if r["fraction"] > EXPLAINS_RATIO * base_fraction:
        return []
    offset = (-shift[0], -shift[1])  # where their pixel was sampled, from its centre
    samples = matching_sample(offset)
    if samples:
        s = samples[0]
        return [{"cause": "msaa_sample", "summary": f"their buffer is {s.describe()}: theirs matches ours with the "
                 f"image moved by ({shift[0]:+d}/16, {shift[1]:+d}/16) px",
                 "hint": f"resolve the MSAA buffer by averaging its samples (or render without MSAA), or check "
                         f"with {' '.join(s.tokens())}",
                 "fraction_if_fixed": r["fraction"], "shift_texels": [shift[0] / SUBPIXEL, shift[1] / SUBPIXEL],
                 "samples": s.samples, "resolve": s.resolve, "sample_positions": s.positions}]
    return [_shift_cause(kind, shift, r, "image")]


def _map_shift_causes(scene, sm, theirs, tolerance, defined, base_fraction) -> list:
    """A sub-texel shift of their light's map (shadow_map kind), to 1/16 texel."""
    cache = {}

    def render(du, dv):
        if (du, dv) not in cache:
            alt = shifted_shadow_map(scene, sm, du / SUBPIXEL, dv / SUBPIXEL)
            cache[(du, dv)] = (alt.depth[0] if alt.faces == 1 else alt.depth).astype(np.float64)
        return cache[(du, dv)]

    shift, _ = find_shift(render, _score(theirs, tolerance, defined))
    if shift == (0, 0):
        return []
    r = buffer_difference(theirs, render(*shift), tolerance, defined)
    return [_shift_cause("shadow_map", shift, r, "shadow map")] if r["fraction"] <= EXPLAINS_RATIO * base_fraction \
        else []


def _light_causes(kind, scene, gb, sm, technique, params, theirs, tolerance, defined, base_fraction) -> list:
    """Their light camera is another one: near/far, fov or half extent fitted to the scene's
    bounds (or, for their shadow map, near/far fitted to its depths)."""
    if isinstance(sm, CascadedShadowMap):  # one light camera per cascade, fitted to the view: none to estimate
        return []
    best = None
    for changes in light_candidates(scene, kind, theirs=theirs, sm=sm, defined=defined):
        try:
            alt_sm = map_for_light(scene, faces=sm.caster_faces, **changes)
        except ShadowlabError:  # a candidate the scene's checks refuse (e.g. too deep a depth range) is none
            continue
        alt = our_buffer(kind, gb, alt_sm, technique, params)
        r = buffer_difference(theirs, alt, tolerance, defined)
        if best is None or r["fraction"] < best[1]["fraction"]:
            best = (changes, r)
    if best is None or best[1]["fraction"] > EXPLAINS_RATIO * base_fraction:
        return []
    changes, r = best
    estimate = describe_changes(scene.light, changes)
    return [{"cause": "light_camera", "summary": f"their light camera differs: theirs matches shadowlab's shadow map "
             f"rendered with {estimate}", "hint": "use the exported light matrices, or pass --their-light FILE with "
             "their light's view and projection (or type, fov / half extent, near, far)",
             "fraction_if_fixed": r["fraction"], "estimate": {k: float(v) for k, v in changes.items()}}]


def _bias_candidates(technique: str, params: dict):
    """(name, technique, params) of shadowlab with less and with more depth bias."""
    if isinstance(technique, EngineFilter):  # an engine filter: the same filter, bias removed or scaled up
        yield from engine_bias_candidates(technique, BIAS_SCALE)
        return
    if technique not in BIASED_TECHNIQUES:
        return
    if technique == "hard":
        yield "bias_too_large", "bias", check_params("bias", {})
        return
    if params["constant_bias"] > 0 or params["slope_bias"] > 0 or params["normal_offset"] > 0:
        yield "bias_too_small", technique, dict(params, constant_bias=0.0, slope_bias=0.0, normal_offset=0.0)
    # Scaled within the parameters' range (window depth <= 1).
    bigger = dict(params, **{k: min(params[k] * BIAS_SCALE, TECHNIQUE_PARAMS[technique][k].hi)
                             for k in ("constant_bias", "slope_bias", "max_bias")})
    if bigger["constant_bias"] == 0 and bigger["slope_bias"] == 0:
        bigger.update(check_params("bias", {}), **{k: v for k, v in params.items() if k not in
                                                     ("constant_bias", "slope_bias", "max_bias")})
    yield "bias_too_large", technique, bigger


CONVENTION_CAUSES = {
    "rows": ("flipped_rows", "flipped rows: theirs matches ours upside down (row 0 at the bottom, as GL "
             "readback / glReadPixels returns it)", "flip the rows before saving, or pass --convention rows=bottom"),
    "inverted": ("inverted_visibility", "inverted visibility: theirs matches 1 - ours (stored as shadow, "
                 "1 = in shadow)", "store 1 = lit, or pass --convention inverted"),
    "depth_range": ("depth_range", "depth range: theirs matches 2 ours - 1, i.e. NDC z in [-1, 1] instead of "
                    "window depth in [0, 1]", "store 0.5 z_ndc + 0.5 (gl_FragCoord.z), or pass "
                    "--convention range=ndc"),
    "reversed_z": ("reversed_z", "reversed-Z: theirs matches 1 - ours (near = 1, far = 0)",
                   "pass --convention reversed-z"),
    "encoding": ("linear_depth", "linear vs window depth: theirs is a linear depth, not the projection's "
                 "window depth", "store gl_FragCoord.z, or pass --convention encoding=linear|linear01"),
    "channel": ("channel", "channel: another channel of their image matches ours",
                "pass --convention channel=R|G|B|A"),
}


def _convention_causes(base: Convention, base_fraction: float, fits: list) -> list:
    """Causes from the convention fits that explain the difference far better than ``base``."""
    causes = []
    for conv, result in fits:
        if conv == base or result["fraction"] > EXPLAINS_RATIO * base_fraction:
            continue
        changed = [f for f in ("rows", "inverted", "depth_range", "reversed_z", "encoding", "channel")
                   if getattr(conv, f) != getattr(base, f)]
        for f in changed:
            cid, summary, hint = CONVENTION_CAUSES[f]
            if any(c["cause"] == cid for c in causes):
                continue
            if f == "encoding":
                summary = summary + f" ({conv.encoding})"
            if f == "channel" and conv.channel is not None:
                summary = f"channel: their {CHANNEL_NAMES[conv.channel]} channel matches ours"
            causes.append({"cause": cid, "summary": summary, "hint": hint,
                           "fraction_if_fixed": result["fraction"], "convention": ",".join(conv.tokens())})
        break  # the best-fitting alternative (fits are sorted) names the causes
    return causes


def likely_causes(kind, scene, gb, sm, technique, params, theirs, ours, base_result, tolerance, where,
                  convention=None, fits=(), defined=None, samplers=None, sampling=None,
                  light_given: bool = False, progress: bool = False) -> list:
    """Recognisable mistakes that explain most of the difference, best first.

    Each is {cause, summary, hint, fraction_if_fixed}: the fraction of pixels that would
    still differ if theirs had made that mistake and we model it (or it were undone).
    Candidates: convention mix-ups (from ``fits``: flipped rows, inverted visibility, NDC
    depth, reversed-Z, linear depth, channel), a sub-pixel shift of the camera image
    (``samplers``: :class:`~.msaa.CameraSamples`; one MSAA sample when it is a standard
    sample position) unless ``sampling`` already models MSAA, a shift of the light's map,
    another light camera (unless ``light_given``), bias too small (acne) or too large
    (light leaks), and patterns of where the differences are (outside the light frustum,
    edge band, penumbra). Only ``defined`` pixels count.
    """
    base_fraction = base_result["fraction"]
    if base_result["count"] == 0:
        return []
    causes = _convention_causes(convention, base_fraction, list(fits)) if convention is not None else []
    if causes:
        return causes
    # A shift of the camera image (MSAA sample, half a pixel, other) or of the light's map.
    if kind in ("depth", "visibility") and samplers is not None and (sampling is None or sampling.samples == 1):
        causes += _image_shift_causes(kind, samplers, theirs, tolerance, defined, base_fraction, progress)
    if kind == "shadow_map" and sm.faces == 1:
        causes += _map_shift_causes(scene, sm, theirs, tolerance, defined, base_fraction)
    if kind == "visibility" and not causes:
        best = None
        for (du, dv), alt in _half_texel_candidates(scene, gb, sm, technique, params, kind):
            r = buffer_difference(theirs, alt, tolerance, defined)
            if best is None or r["fraction"] < best[1]["fraction"]:
                best = ((du, dv), r)
        if best is not None and best[1]["fraction"] <= EXPLAINS_RATIO * base_fraction:
            (du, dv), r = best
            causes.append(_shift_cause(kind, (int(du * SUBPIXEL), int(dv * SUBPIXEL)), r, "shadow map"))
    if kind in ("visibility", "shadow_map") and not light_given and not causes:
        causes += _light_causes(kind, scene, gb, sm, technique, params, theirs, tolerance, defined, base_fraction)
    # Bias: does ours with less / more bias match?
    if kind == "visibility":
        for name, tech, alt_params in _bias_candidates(technique, params):
            alt = our_buffer(kind, gb, sm, tech, alt_params)
            r = buffer_difference(theirs, alt, tolerance, defined)
            if r["fraction"] <= EXPLAINS_RATIO * base_fraction:
                causes.append(_bias_cause(name, r["fraction"], technique))
        if not causes:
            causes += _bias_pattern(theirs, ours, base_result, tolerance, gb, sm)
    # Where the differences are.
    if kind == "visibility" and where.get("outside_light_frustum", {}).get("share", 0) >= DOMINANT_SHARE:
        causes.append({"cause": "outside_light_frustum", "summary": "most differences are outside the light's "
                       "frustum, where shadowlab counts points as lit", "hint": "clamp the lookup to a border "
                       "depth of 1.0 (GL_CLAMP_TO_BORDER) and treat points beyond near/far as lit",
                       "fraction_if_fixed": None})
    if not causes and where.get("edge_band", {}).get("share", 0) >= DOMINANT_SHARE:
        causes.append({"cause": "edge_band", "summary": "most differences are at geometric edges (silhouettes, "
                       "mesh boundaries)", "hint": "coverage differs: check the top-left fill rule, pixel centres "
                       "at +0.5 and that the exported scene.glb is drawn unmodified; an MSAA render resolved by "
                       "averaging differs there too: try --auto or --samples N", "fraction_if_fixed": None})
    if not causes and kind == "visibility" and where.get("penumbra", {}).get("share", 0) >= DOMINANT_SHARE:
        causes.append({"cause": "penumbra", "summary": "most differences are in penumbrae / at shadow boundaries",
                       "hint": "filter taps or weights differ: use the exported sample_patterns and rotation "
                               "hash, and the same comparison (receiver - bias <= stored)",
                       "fraction_if_fixed": None})
    # Causes that model the difference exactly first, the closest fit first.
    causes.sort(key=lambda c: math.inf if c.get("fraction_if_fixed") is None else c["fraction_if_fixed"])
    return causes


def _bias_cause(name: str, fraction: float, technique: str) -> dict:
    if name == "bias_too_small":
        return {"cause": "bias_too_small", "summary": "shadow acne: theirs matches ours with no depth bias (bias "
                "too small, or subtracted from the stored depth / added with the wrong sign)",
                "hint": "shadowlab's test is lit iff receiver_depth - bias <= stored_depth",
                "fraction_if_fixed": fraction}
    extra = " (shadowlab's 'hard' has no bias: compare with --technique bias)" if technique == "hard" else ""
    return {"cause": "bias_too_large", "summary": f"light leaks / peter-panning: theirs matches ours with "
            f"{'a' if technique == 'hard' else str(BIAS_SCALE) + 'x the'} depth bias{extra}",
            "hint": "use the exported bias parameters (window-depth units) and their units",
            "fraction_if_fixed": fraction}


def _bias_pattern(theirs, ours, base_result, tolerance, gb, sm) -> list:
    """Acne / leak patterns when no bias candidate matches exactly."""
    differ = base_result["differ"]
    total = int(differ.sum())
    if total == 0:
        return []
    facing = n_dot_l(gb, sm) > 0.0  # covered pixels facing the light
    acne = differ & (ours >= 1.0 - tolerance) & (theirs < ours) & facing
    leak = differ & (ours <= tolerance) & (theirs > ours) & gb.mask
    out = []
    if acne.sum() >= DOMINANT_SHARE * total:
        out.append({"cause": "bias_too_small", "summary": "shadow acne: theirs is shadowed where ours is lit, on "
                    "surfaces facing the light (bias too small or of the wrong sign)",
                    "hint": "shadowlab's test is lit iff receiver_depth - bias <= stored_depth",
                    "fraction_if_fixed": None})
    elif leak.sum() >= DOMINANT_SHARE * total:
        out.append({"cause": "bias_too_large", "summary": "light leaks: theirs is lit where ours is in full shadow "
                    "(bias too large, or normal offset too big)", "hint": "use the exported bias parameters",
                    "fraction_if_fixed": None})
    return out
