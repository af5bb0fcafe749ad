"""Check: compare another renderer's buffer with shadowlab's and explain the difference.

:func:`run_check` loads their buffer (:mod:`.files`), converts it into shadowlab's
conventions (:mod:`.conventions`), compares it with shadowlab's buffer of the same kind
(:mod:`.renders`, :mod:`.difference`) and with the ray-traced reference where one exists,
locates the differing pixels (:mod:`.where`), names the likely causes (:mod:`.causes`)
and writes the verdict (:mod:`.verdict`, :mod:`.pictures`).
"""
from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np

from ...vocab.constants import HARD_TECHNIQUES, LIGHT_TYPE_CODES, POINT, __version__
from ...vocab.errors import ParameterError, closest
from ...core.buffers import render_gbuffer
from ...core.cascaded import CascadedShadowMap, cascade_lights, render_cascaded_shadow_map, render_light
from ...core.engine_filter import as_engine_filter
from ..reference import reference_visibility
from .causes import likely_causes
from .conventions import DepthFrame, has_channels, parse_convention, plausible_conventions, select_channel, to_shadowlab
from .difference import buffer_difference, difference_summary
from .export import EXPORT_VERSION
from .files import CHANNEL_NAMES, BufferFileError, LoadedBuffer, load_buffer
from .inputs import encoding_name, load_mask, parse_encoding, visibility_from_shaded
from .lightcam import load_their_light
from .msaa import SAMPLE_COUNTS, SAMPLE_POSITIONS, CameraSamples, Sampling, parse_sampling
from .pictures import write_check
from .where import regions, where_summary
from .renders import our_buffer
from .verdict import CheckResult, verdict_lines

CHECK_FORMAT = "shadowlab-oracle-check"
KINDS = ("visibility", "depth", "shadow_map", "shaded")
# The kinds judged on the camera image (MSAA and sub-pixel offsets apply).
CAMERA_KINDS = ("visibility", "depth")
# A pixel differs when |theirs - ours| exceeds this (visibility units, or window depth).
DEFAULT_TOLERANCE = {"visibility": 0.02, "depth": 1e-5, "shadow_map": 1e-5, "shaded": 0.02}
# They agree when at most this fraction of the pixels differ.
DEFAULT_MAX_FRACTION = 0.001
# Soft-reference light samples of the quality comparison (hard techniques use 1 ray).
DEFAULT_REFERENCE_SAMPLES = 16


def _expected_shape(kind, scene) -> tuple:
    """The shape their buffer must have after conversion: (H, W), (R, R) or (6, R, R)."""
    cam, light = scene.camera, scene.light
    if kind == "shadow_map":
        r = light.resolution
        return (6, r, r) if LIGHT_TYPE_CODES[light.type] == POINT else (r, r)
    return (cam.height, cam.width)


def _fit_layout(data: np.ndarray, kind: str, scene) -> np.ndarray:
    """Cube faces as a horizontal strip (R, 6R[, C]) -> (6, R, R[, C]); (1, R, R) -> (R, R)."""
    light = scene.light
    point = LIGHT_TYPE_CODES[light.type] == POINT
    if kind == "shadow_map" and point:
        r = light.resolution
        if data.shape[:2] == (r, 6 * r):
            return np.stack([data[:, f * r:(f + 1) * r] for f in range(6)])
    if kind == "shadow_map" and data.ndim >= 3 and data.shape[0] == 1 and not point:
        return data[0]
    return data


def _check_shape(theirs: np.ndarray, kind: str, scene, path: str):
    expected = _expected_shape(kind, scene)
    if theirs.shape != expected:
        what = {"visibility": "the camera image", "depth": "the camera image",
                "shadow_map": "the light's map"}[kind]
        hint = ""
        if theirs.shape == expected[::-1]:
            hint = " (transposed: width and height swapped?)"
        raise BufferFileError(f"{path}: shape {theirs.shape} does not match {what}, expected {expected} "
                              f"(rows, columns){hint}; render at the exported viewport")


def _orient(a: np.ndarray, rows: str) -> np.ndarray:
    """A per-pixel array in the file's row order put in shadowlab's (rows=bottom flips it)."""
    return a[..., ::-1, :] if rows == "bottom" else a


def _read_theirs(scene, kind, theirs_path, array, loaded, unshadowed, loaded_unshadowed, encoding, mask):
    """Their input as the conventions see it: (loaded, raw, undefined (file orientation) by
    cause, per-pixel extra tolerance or None, shaded description or None)."""
    max_values = math.prod(_expected_shape(kind, scene)) * len(CHANNEL_NAMES)
    if loaded is None:
        # At most the expected buffer's values in every channel: checked from the file's header.
        loaded = load_buffer(theirs_path, array=array, kind=kind, max_values=max_values)
    extra, shaded = None, None
    if kind == "shaded":
        if unshadowed is None and loaded_unshadowed is None:
            raise ParameterError("--kind shaded needs --unshadowed FILE: the same view rendered without shadows")
        if loaded_unshadowed is None:
            loaded_unshadowed = load_buffer(unshadowed, array=array, kind="visibility", max_values=max_values)
        enc = parse_encoding("srgb" if encoding is None else encoding)
        pair = visibility_from_shaded(loaded, loaded_unshadowed, enc)
        raw, extra = pair["visibility"], pair["uncertainty"]
        shaded = {"unshadowed": loaded_unshadowed.path, "encoding": encoding_name(enc),
                  "too_dark_pixels": pair["dark_count"], "too_dark": pair["too_dark"]}
    else:
        if unshadowed is not None or loaded_unshadowed is not None:
            raise ParameterError("--unshadowed applies to --kind shaded")
        if encoding is not None:
            raise ParameterError("--encoding applies to --kind shaded (depth encodings are --convention encoding=...)")
        raw = _fit_layout(loaded.data, kind, scene)
    judged = "visibility" if kind == "shaded" else kind
    plain_shape = raw.shape[:-1] if has_channels(raw, judged) else raw.shape
    masked = None
    if mask is not None:
        masked = ~load_mask(mask, plain_shape, load_buffer, fit=lambda a: _fit_layout(a, judged, scene))
    nan = np.isnan(raw).any(axis=-1) if raw.ndim > len(plain_shape) else np.isnan(raw)
    undefined = {"mask": masked, "nan": nan & ~shaded["too_dark"] if shaded else nan,
                 "too_dark": shaded["too_dark"] if shaded else None}
    if shaded:
        del shaded["too_dark"]
    return loaded, raw, undefined, extra, shaded


def _defined(undefined: dict, rows: str) -> np.ndarray:
    """Pixels to judge, in shadowlab's row order, for a convention with row order ``rows``."""
    out = None
    for m in undefined.values():
        if m is not None:
            out = m if out is None else (out | m)
    return ~_orient(out, rows)


def run_check(scene, theirs_path, technique: str = "hard", kind: str = "visibility", conventions=(),
              auto: bool = False, array: str | None = None, overrides: dict | None = None,
              tolerance: float | None = None, max_fraction: float | None = None,
              reference_samples: int = DEFAULT_REFERENCE_SAMPLES, out_dir=None, loaded: LoadedBuffer | None = None,
              buffers=None, mask=None, unshadowed=None, loaded_unshadowed: LoadedBuffer | None = None,
              encoding: str | None = None, samples: int | None = None, resolve: str | None = None,
              sample_positions: str | None = None, shading_rate: str = "pixel", their_light=None,
              progress: bool = False) -> CheckResult:
    """Compare another renderer's buffer with shadowlab's and explain the difference.

    Args:
        scene: the :class:`~shadowlab.Scene` both rendered.
        theirs_path: their buffer file (see :func:`load_buffer`), or None with ``loaded``.
        technique: shadowlab technique (visibility kind); parameters: the scene file's
            ``params`` table updated by ``overrides``.
        kind: 'visibility', 'depth' (camera window depth), 'shadow_map' (light depth) or
            'shaded' (their lit colour; visibility = lit / unlit, judged as visibility).
        conventions: ``--convention`` tokens (:func:`parse_convention`).
        auto: try every plausible convention for the fields not given and use the best; on
            the camera kinds, also the MSAA sample counts and resolves when none fits.
        tolerance: per-pixel tolerance (visibility units or window depth); default per kind,
            raised to half the file's quantisation step for 8/16-bit files (for 'shaded',
            by the ratio's rounding uncertainty at each pixel).
        max_fraction: largest fraction of differing (defined) pixels that still agrees.
        reference_samples: light samples of the ray-traced reference (soft techniques; hard
            ones use one ray); 0 skips it. Needs embreex.
        out_dir: if given, check.json and check.png are written there.
        buffers: optional (sm, gb) already rendered for ``scene``.
        mask: don't-care mask (file or array, their buffer's size and row order; non-zero =
            defined). NaN in their buffer is undefined too; undefined pixels are left out.
        unshadowed, loaded_unshadowed: the unshadowed image of 'shaded' (file or loaded).
        encoding: colour encoding of 'shaded': 'srgb' (default), 'linear' or 'gamma=G'.
        samples, resolve: their camera buffer is an N x MSAA render (1, 2, 4, 8, 16)
            resolved by 'average' or 'sample=K' (shadowlab.measure.oracle.msaa);
            sample_positions: 'd3d' (D3D/Vulkan, y down) or 'gl' (OpenGL, y up); default 'gl'
            when the convention says rows=bottom, else 'd3d'; shading_rate: visibility of an
            MSAA render evaluated once per 'pixel' (default) or per 'sample'.
        their_light: ``--their-light`` file: shadowlab's map is rendered with that light camera.
        progress: show progress bars while the sub-pixel shifts and --auto's MSAA resolves are tried.
    """
    if kind not in KINDS:
        raise ParameterError(f"unknown --kind '{kind}'{closest(kind, KINDS)}; choose one of {', '.join(KINDS)}")
    engine = as_engine_filter(technique)  # an engine filter (preset, file) has no parameters
    technique = engine if engine is not None else technique
    if scene.light.cascades is not None and kind == "shadow_map":
        return _check_cascades(scene, theirs_path, technique, kind, conventions, auto, array, overrides, tolerance,
                               max_fraction, reference_samples, out_dir, loaded, buffers)
    judged = "visibility" if kind == "shaded" else kind
    params = {} if engine is not None else scene.technique_params(technique, overrides)
    tol = DEFAULT_TOLERANCE[kind] if tolerance is None else float(tolerance)
    if not (math.isfinite(tol) and tol >= 0):
        raise ParameterError(f"--tolerance must be a finite number >= 0, got {tolerance!r}")
    frac = DEFAULT_MAX_FRACTION if max_fraction is None else float(max_fraction)
    if not 0.0 <= frac <= 1.0:
        raise ParameterError(f"--max-fraction must be in [0, 1], got {max_fraction!r}")
    if int(reference_samples) != reference_samples or reference_samples < 0:
        raise ParameterError(f"--reference-samples must be an integer >= 0, got {reference_samples!r}")
    base, fixed = parse_convention(conventions)
    sampling_given = samples is not None or resolve is not None or sample_positions is not None
    positions = sample_positions or ("gl" if base.rows == "bottom" else "d3d")
    sampling = parse_sampling(1 if samples is None else samples, resolve, positions)
    if sampling_given and judged not in CAMERA_KINDS:
        raise ParameterError(f"--samples, --resolve and --sample-positions apply to the camera image (--kind "
                             f"visibility, shaded or depth), not --kind {kind}")
    if their_light is not None and judged == "depth":
        raise ParameterError("--their-light applies to --kind visibility, shaded and shadow_map (the camera's "
                             "depth does not see the light)")
    if encoding is not None and kind == "shaded":
        parse_encoding(encoding)
    loaded, raw, undefined, extra, shaded = _read_theirs(scene, kind, theirs_path, array, loaded, unshadowed,
                                                         loaded_unshadowed, encoding, mask)
    tol = max(tol, 0.5 * loaded.quantum) if kind != "shaded" else tol

    sm, gb = buffers if buffers is not None else (
        render_light(scene, faces=engine.caster_faces if engine is not None else "both"), render_gbuffer(scene))
    light_info = None
    if their_light is not None:
        if isinstance(sm, CascadedShadowMap):
            raise ParameterError("--their-light describes one light camera; this scene's light has cascades "
                                 "(check its shadow_map buffer cascade by cascade instead)")
        sm, light_info = load_their_light(their_light, scene, sm)
        light_info["path"] = str(their_light)
    samplers = CameraSamples(judged, scene, sm, technique, params, shading_rate) if judged in CAMERA_KINDS else None
    weighted = kind == "shaded"  # a ratio of resolved colours weights each sample by its radiance
    ours = samplers.resolved(sampling, weighted) if sampling.samples > 1 else \
        our_buffer(judged, gb, sm, technique, params)
    if judged == "depth":
        cam = scene.camera
        frame = DepthFrame(cam.clip_from_view, cam.near, cam.far)
    else:  # cascades share the light's depth slab: cascade 0's projection has its depth rows
        frame = DepthFrame(sm.maps[0].light_proj if isinstance(sm, CascadedShadowMap) else sm.light_proj, sm.near,
                           sm.far)

    def tolerance_for(conv):
        return tol if extra is None else tol + _orient(extra, conv.rows)

    def judge(alt, conv, against):
        return buffer_difference(alt, against, tolerance_for(conv), _defined(undefined, conv.rows))

    channels = raw.shape[-1] if has_channels(raw, judged) else 0
    if channels and "channel" not in fixed:
        try:  # a grey image: its colour channels are one, trying each would only repeat it
            select_channel(raw, None, judged, loaded.path)
            channels = 0
        except BufferFileError:
            pass
    theirs, base_result, base_problem = None, None, None
    try:
        theirs = to_shadowlab(raw, base, judged, frame, loaded.path)
    except BufferFileError as exc:  # e.g. an RGB image without a channel: --auto tries each
        if not auto:
            raise
        base_problem = str(exc)
    if theirs is not None:
        _check_shape(theirs, judged, scene, loaded.path)
        base_result = judge(theirs, base, ours)
    # Every plausible convention, best first (used by --auto and by the likely causes).
    fits = []
    for conv in plausible_conventions(judged, base, fixed, channels):
        try:
            alt = to_shadowlab(raw, conv, judged, frame, loaded.path)
        except (BufferFileError, ParameterError):
            continue
        if alt.shape != _expected_shape(judged, scene):
            continue
        same = conv == base and base_result is not None
        fits.append((conv, base_result if same else judge(alt, conv, ours)))
    fits.sort(key=lambda cr: (cr[1]["fraction"], cr[1]["mae"] if math.isfinite(cr[1]["mae"]) else math.inf))
    used, result = base, base_result
    if auto:
        if not fits:
            raise BufferFileError(base_problem or f"{loaded.path}: no convention reads this buffer")
        used, result = fits[0]
        theirs = to_shadowlab(raw, used, judged, frame, loaded.path)
        _check_shape(theirs, judged, scene, loaded.path)
        if base_result is None:
            base_result = result
    defined = _defined(undefined, used.rows)
    if not (np.isfinite(theirs) & defined).any():
        raise BufferFileError(f"{loaded.path}: no finite value on a defined pixel (all masked out, NaN or infinite"
                              f"{' after the convention ' + ','.join(used.tokens()) if used.tokens() else ''}): "
                              f"nothing to compare")
    sampling_tried = []
    convention_fraction = result["fraction"]
    if auto and not sampling_given and judged in CAMERA_KINDS and result["fraction"] > frac:
        best = _auto_sampling(samplers, theirs, tolerance_for(used), defined, progress, sampling_tried, weighted)
        if best is not None and best[1]["fraction"] < result["fraction"]:
            sampling, ours = best[0], samplers.resolved(best[0], weighted)
            result = best[1]
    agree = result["fraction"] <= frac

    region_masks = {k: m & defined for k, m in regions(judged, gb=gb, sm=sm, ours=ours, scene=scene).items()}
    where = where_summary(result["differ"], region_masks)
    causes = [] if agree else likely_causes(judged, scene, gb, sm, technique, params, theirs, ours, result,
                                            tolerance_for(used), where, convention=used, fits=fits,
                                            defined=defined, samplers=samplers, sampling=sampling,
                                            light_given=their_light is not None, progress=progress)
    reference = _reference_quality(scene, gb, judged, technique, theirs, ours, tol, reference_samples, defined)
    excluded = {k: int(_orient(m, used.rows).sum()) for k, m in undefined.items() if m is not None}

    report = {
        "format": CHECK_FORMAT, "version": EXPORT_VERSION, "shadowlab_version": __version__,
        "verdict": "agree" if agree else "differ", "exit_status": 0 if agree else 1,
        "scene": {"source": scene.source, "digest": scene.digest},
        "kind": judged,
        "technique": (technique if engine is None else engine.name) if judged == "visibility" else None,
        "params": (params if engine is None else {"engine_filter": engine.describe()}) if judged == "visibility" else None,
        "theirs": {"path": loaded.path, "encoding": loaded.encoding, "array": loaded.array,
                   "shape": list(loaded.data.shape), "quantum": loaded.quantum, "kind": kind,
                   "mask": None if mask is None or isinstance(mask, np.ndarray) else str(mask)},
        "shaded": shaded,
        "excluded_pixels": int((~defined).sum()), "excluded_by": excluded,
        "sampling": {"samples": sampling.samples, "resolve": sampling.resolve, "positions": sampling.positions,
                     "description": sampling.describe(), "given": bool(sampling_given),
                     "shading_rate": shading_rate if judged == "visibility" else None,
                     "auto": bool(sampling_tried), "tried": sampling_tried},
        "their_light": light_info,
        "convention": {"given": base.tokens(), "used": used.tokens(), "auto": bool(auto),
                       "fraction": convention_fraction},
        "tolerance": tol, "max_fraction": frac,
        "result": difference_summary(result),
        "as_given": difference_summary(base_result) if base_problem is None else {"unreadable": base_problem},
        "conventions_tried": [{"convention": c.tokens(), **difference_summary(r)} for c, r in fits],
        "where": where,
        "likely_causes": causes,
        "reference": reference,
    }
    check = CheckResult(agree=agree, report=report, theirs=theirs, ours=ours,
                        signed=np.where(defined, result["signed"], np.nan), defined=defined)
    check.lines = verdict_lines(report)
    if out_dir is not None:
        write_check(out_dir, check)
    return check


def their_visibility(scene, theirs_path, kind: str = "visibility", unshadowed=None, encoding=None, mask=None,
                     conventions=(), array=None, loaded: LoadedBuffer | None = None) -> tuple:
    """Another renderer's visibility for ``compare --theirs``: (vis (H, W) float64 in shadowlab's
    conventions with NaN where undefined, description dict). ``kind`` 'visibility' or 'shaded'
    (lit / unlit as in :func:`run_check`); ``mask`` and NaN mark undefined pixels."""
    if kind not in ("visibility", "shaded"):
        raise ParameterError(f"--theirs-kind must be 'visibility' or 'shaded', got '{kind}'")
    conv, _ = parse_convention(conventions)
    loaded, raw, undefined, _, shaded = _read_theirs(scene, kind, theirs_path, array, loaded, unshadowed, None,
                                                     encoding, mask)
    vis = to_shadowlab(raw, conv, "visibility", None, loaded.path)
    _check_shape(vis, "visibility", scene, loaded.path)
    defined = _defined(undefined, conv.rows)
    if not defined.any():
        raise BufferFileError(f"{loaded.path}: no defined pixel (all masked out or NaN): nothing to measure")
    info = {"path": loaded.path, "kind": kind, "convention": conv.tokens(), "shaded": shaded,
            "mask": None if mask is None or isinstance(mask, np.ndarray) else str(mask),
            "excluded_pixels": int((~defined).sum()),
            "excluded_by": {k: int(m.sum()) for k, m in undefined.items() if m is not None}}
    return np.where(defined, vis, np.nan), info


def _auto_sampling(samplers, theirs, tol, defined, progress, tried, weighted) -> tuple | None:
    """The best (Sampling, result) over every standard MSAA count, resolve and axis (d3d, gl)."""
    options = []
    for n in SAMPLE_COUNTS[1:]:
        for positions in SAMPLE_POSITIONS:
            options.append(Sampling(n, None, positions))
            options += [Sampling(n, k, positions) for k in range(n)]
    iterator = options
    if progress:
        from tqdm.auto import tqdm

        iterator = tqdm(options, desc="trying MSAA resolves", unit="resolve")
    best = None
    for s in iterator:
        r = buffer_difference(theirs, samplers.resolved(s, weighted), tol, defined)
        tried.append({"samples": s.samples, "resolve": s.resolve, "positions": s.positions, **difference_summary(r)})
        if best is None or (r["fraction"], r["mae"]) < (best[1]["fraction"], best[1]["mae"]):
            best = (s, r)
    tried.sort(key=lambda t: (t["fraction"], t["mae"] if t["mae"] is not None else math.inf))
    del tried[5:]
    return best


def _reference_quality(scene, gb, kind, technique, theirs, ours, tol, samples, defined) -> dict | None:
    """MAE of theirs and ours against the ray-traced reference (visibility only), on the
    covered pixels they define."""
    if kind != "visibility" or samples == 0:
        return None
    try:
        import embreex  # noqa: F401
    except ImportError:
        return {"skipped": "the ray-traced reference needs embreex: pip install shadowlab[oracle]"}
    mask = gb.mask & defined
    if not mask.any():
        return {"skipped": "the camera sees no surface they define: there is no shadow to compare with the reference"}
    if not np.isfinite(theirs[mask]).any():
        return {"skipped": "their buffer has no finite value on a surface the camera sees"}
    hard = technique.hard if hasattr(technique, "hard") else technique in HARD_TECHNIQUES
    n = 1 if hard else int(samples)
    ref = reference_visibility(scene, gb, samples=n).astype(np.float64)
    out = {"samples": n, "kind": "hard" if n == 1 else "soft"}
    for name, buf in (("theirs", theirs), ("ours", ours)):
        r = buffer_difference(buf[mask], ref[mask], tol)
        out[name] = {"mae": difference_summary(r)["mae"], "fraction_beyond_tolerance": r["fraction"]}
    return out


# ---------------------------------------------------------------------------------------
# Cascaded shadow maps (issue 12): their (count, R, R) map is checked cascade by cascade.


def _check_cascades(scene, theirs_path, technique, kind, conventions, auto, array, overrides, tolerance,
                    max_fraction, reference_samples, out_dir, loaded, buffers) -> CheckResult:
    """A check of a scene whose light has cascades: ``shadow_map`` compares their (count, R, R)
    map with shadowlab's cascade by cascade (each as the one-map check of that cascade's light
    camera); the verdict agrees when every cascade agrees. (``visibility`` and ``depth`` on a
    cascaded light need no special case: their buffer is the camera's image.)"""
    count, r = scene.light.cascades.count, scene.light.resolution
    if loaded is None:
        loaded = load_buffer(theirs_path, array=array, kind=kind, max_values=count * r * r * len(CHANNEL_NAMES))
    if loaded.data.shape[:3] != (count, r, r):
        raise BufferFileError(f"{loaded.path}: shape {loaded.data.shape} does not match the light's {count} cascades, "
                              f"expected ({count}, {r}, {r}) (cascade, rows, columns)")
    csm, gb = buffers if buffers is not None else (render_cascaded_shadow_map(scene), render_gbuffer(scene))
    lights, _ = cascade_lights(scene.light, scene.camera)
    checks = []
    for i, light in enumerate(lights):
        one = copy.copy(scene)
        one.light = light
        checks.append(run_check(one, None, technique, kind, conventions, auto, overrides=overrides,
                                tolerance=tolerance, max_fraction=max_fraction, reference_samples=reference_samples,
                                loaded=dataclasses.replace(loaded, data=loaded.data[i]),
                                buffers=(csm.maps[i], gb)))
    worst = max(range(count), key=lambda i: (not checks[i].agree, checks[i].report["result"]["fraction"]))
    report = dict(checks[worst].report, scene={"source": scene.source, "digest": scene.digest},
                  verdict="agree" if all(c.agree for c in checks) else "differ", worst_cascade=worst,
                  cascades=[{"cascade": i, "verdict": c.report["verdict"], "result": c.report["result"],
                             "convention": c.report["convention"]} for i, c in enumerate(checks)])
    report["exit_status"] = 0 if report["verdict"] == "agree" else 1
    check = CheckResult(agree=report["verdict"] == "agree", report=report,
                        theirs=np.stack([c.theirs for c in checks]), ours=np.stack([c.ours for c in checks]),
                        signed=np.stack([c.signed for c in checks]))
    verdicts = [next(line for line in c.lines if line.startswith("verdict")) for c in checks]
    check.lines = [f"cascade {i}: {v}" for i, v in enumerate(verdicts)] + [f"worst cascade {worst}:"] + \
        checks[worst].lines
    if out_dir is not None:
        write_check(out_dir, check)
    return check
