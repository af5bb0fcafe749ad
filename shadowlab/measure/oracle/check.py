"""Check: compare another renderer's buffer with shadowlab's and explain the difference.

:func:`run_check` loads their buffer (:mod:`.files`), converts it into shadowlab's
conventions (:mod:`.conventions`), compares it with shadowlab's buffer of the same kind
(:mod:`.renders`, :mod:`.difference`) and with the ray-traced reference where one exists,
locates the differing pixels (:mod:`.where`), names the likely causes (:mod:`.causes`)
and writes the verdict (:mod:`.verdict`, :mod:`.pictures`).
"""
from __future__ import annotations

import math

import numpy as np

from ...vocab.constants import HARD_TECHNIQUES, LIGHT_TYPE_CODES, POINT, __version__
from ...vocab.errors import ParameterError, closest
from ...core.buffers import render_gbuffer, render_shadow_map
from ...core.engine_filter import as_engine_filter
from ..reference import reference_visibility
from .causes import likely_causes
from .conventions import DepthFrame, has_channels, parse_convention, plausible_conventions, select_channel, to_shadowlab
from .difference import buffer_difference, difference_summary
from .export import EXPORT_VERSION
from .files import CHANNEL_NAMES, BufferFileError, LoadedBuffer, load_buffer
from .pictures import write_check
from .where import regions, where_summary
from .renders import our_buffer
from .verdict import CheckResult, verdict_lines

CHECK_FORMAT = "shadowlab-oracle-check"
KINDS = ("visibility", "depth", "shadow_map")
# A pixel differs when |theirs - ours| exceeds this (visibility units, or window depth).
DEFAULT_TOLERANCE = {"visibility": 0.02, "depth": 1e-5, "shadow_map": 1e-5}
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


def run_check(scene, theirs_path, technique: str = "hard", kind: str = "visibility", conventions=(),
              auto: bool = False, array: str | None = None, overrides: dict | None = None,
              tolerance: float | None = None, max_fraction: float | None = None,
              reference_samples: int = DEFAULT_REFERENCE_SAMPLES, out_dir=None, loaded: LoadedBuffer | None = None,
              buffers=None) -> CheckResult:
    """Compare another renderer's buffer with shadowlab's and explain the difference.

    Args:
        scene: the :class:`~shadowlab.Scene` both rendered.
        theirs_path: their buffer file (see :func:`load_buffer`), or None with ``loaded``.
        technique: shadowlab technique (visibility kind); parameters: the scene file's
            ``params`` table updated by ``overrides``.
        kind: 'visibility', 'depth' (camera window depth) or 'shadow_map' (light depth).
        conventions: ``--convention`` tokens (:func:`parse_convention`).
        auto: try every plausible convention for the fields not given and use the best.
        tolerance: per-pixel tolerance (visibility units or window depth); default per kind,
            raised to half the file's quantisation step for 8/16-bit files.
        max_fraction: largest fraction of differing pixels that still agrees.
        reference_samples: light samples of the ray-traced reference (soft techniques; hard
            ones use one ray); 0 skips it. Needs embreex.
        out_dir: if given, check.json and check.png are written there.
        buffers: optional (sm, gb) already rendered for ``scene``.
    """
    if kind not in KINDS:
        raise ParameterError(f"unknown --kind '{kind}'{closest(kind, KINDS)}; choose one of {', '.join(KINDS)}")
    engine = as_engine_filter(technique)  # an engine filter (preset, file) has no parameters
    technique = engine if engine is not None else technique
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
    if loaded is None:
        # At most the expected buffer's values in every channel: checked from the file's header.
        max_values = math.prod(_expected_shape(kind, scene)) * len(CHANNEL_NAMES)
        loaded = load_buffer(theirs_path, array=array, kind=kind, max_values=max_values)
    tol = max(tol, 0.5 * loaded.quantum)
    raw = _fit_layout(loaded.data, kind, scene)

    sm, gb = buffers if buffers is not None else (
        render_shadow_map(scene, faces=engine.caster_faces if engine is not None else "both"), render_gbuffer(scene))
    ours = our_buffer(kind, gb, sm, technique, params)
    if kind == "depth":
        cam = scene.camera
        frame = DepthFrame(cam.clip_from_view, cam.near, cam.far)
    else:
        frame = DepthFrame(sm.light_proj, sm.near, sm.far)

    channels = raw.shape[-1] if has_channels(raw, kind) else 0
    if channels and "channel" not in fixed:
        try:  # a grey image: its colour channels are one, trying each would only repeat it
            select_channel(raw, None, kind, loaded.path)
            channels = 0
        except BufferFileError:
            pass
    theirs, base_result, base_problem = None, None, None
    try:
        theirs = to_shadowlab(raw, base, kind, frame, loaded.path)
    except BufferFileError as exc:  # e.g. an RGB image without a channel: --auto tries each
        if not auto:
            raise
        base_problem = str(exc)
    if theirs is not None:
        _check_shape(theirs, kind, scene, loaded.path)
        base_result = buffer_difference(theirs, ours, tol)
    # Every plausible convention, best first (used by --auto and by the likely causes).
    fits = []
    for conv in plausible_conventions(kind, base, fixed, channels):
        try:
            alt = to_shadowlab(raw, conv, kind, frame, loaded.path)
        except (BufferFileError, ParameterError):
            continue
        if alt.shape != _expected_shape(kind, scene):
            continue
        same = conv == base and base_result is not None
        fits.append((conv, base_result if same else buffer_difference(alt, ours, tol)))
    fits.sort(key=lambda cr: (cr[1]["fraction"], cr[1]["mae"] if math.isfinite(cr[1]["mae"]) else math.inf))
    used, result = base, base_result
    if auto:
        if not fits:
            raise BufferFileError(base_problem or f"{loaded.path}: no convention reads this buffer")
        used, result = fits[0]
        theirs = to_shadowlab(raw, used, kind, frame, loaded.path)
        _check_shape(theirs, kind, scene, loaded.path)
        if base_result is None:
            base_result = result
    if not np.isfinite(theirs).any():
        raise BufferFileError(f"{loaded.path}: no finite value (all NaN or infinite{' after the convention ' + ','.join(used.tokens()) if used.tokens() else ''}): nothing to compare")
    agree = result["fraction"] <= frac

    where = where_summary(result["differ"], regions(kind, gb=gb, sm=sm, ours=ours, scene=scene))
    causes = [] if agree else likely_causes(kind, scene, gb, sm, technique, params, theirs, ours, result, tol,
                                            where, convention=used, fits=fits)
    reference = _reference_quality(scene, gb, kind, technique, theirs, ours, tol, reference_samples)

    report = {
        "format": CHECK_FORMAT, "version": EXPORT_VERSION, "shadowlab_version": __version__,
        "verdict": "agree" if agree else "differ", "exit_status": 0 if agree else 1,
        "scene": {"source": scene.source, "digest": scene.digest},
        "kind": kind, "technique": (technique if engine is None else engine.name) if kind == "visibility" else None,
        "params": (params if engine is None else {"engine_filter": engine.describe()}) if kind == "visibility" else None,
        "theirs": {"path": loaded.path, "encoding": loaded.encoding, "array": loaded.array,
                   "shape": list(loaded.data.shape), "quantum": loaded.quantum},
        "convention": {"given": base.tokens(), "used": used.tokens(), "auto": bool(auto)},
        "tolerance": tol, "max_fraction": frac,
        "result": difference_summary(result),
        "as_given": difference_summary(base_result) if base_problem is None else {"unreadable": base_problem},
        "conventions_tried": [{"convention": c.tokens(), **difference_summary(r)} for c, r in fits],
        "where": where,
        "likely_causes": causes,
        "reference": reference,
    }
    check = CheckResult(agree=agree, report=report, theirs=theirs, ours=ours, signed=result["signed"])
    check.lines = verdict_lines(report)
    if out_dir is not None:
        write_check(out_dir, check)
    return check


def _reference_quality(scene, gb, kind, technique, theirs, ours, tol, samples) -> dict | None:
    """MAE of theirs and ours against the ray-traced reference (visibility only)."""
    if kind != "visibility" or samples == 0:
        return None
    try:
        import embreex  # noqa: F401
    except ImportError:
        return {"skipped": "the ray-traced reference needs embreex: pip install shadowlab[oracle]"}
    mask = gb.mask
    if not mask.any():
        return {"skipped": "the camera sees no surface: there is no shadow to compare with the reference"}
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
