"""The check's files: ``check.json`` (the report) and ``check.png`` (theirs | ours | signed
difference, each panel labelled)."""
from __future__ import annotations

import math

import numpy as np

from ...core.files import OutputSet
from .verdict import CheckResult, percent

CHECK_JSON_NAME, CHECK_PNG_NAME = "check.json", "check.png"
# check.png: panels are enlarged by an integer factor to at least this height (pixels).
MIN_PANEL_PX = 192
LABEL_PX = 16


def _panel_gray(a: np.ndarray, lo: float, hi: float, empty=None) -> np.ndarray:
    span = hi - lo if hi > lo else 1.0
    g = np.clip((np.nan_to_num(a, nan=hi, posinf=hi, neginf=lo) - lo) / span, 0.0, 1.0)
    rgb = np.repeat((g * 255.0 + 0.5).astype(np.uint8)[..., None], 3, axis=-1)
    if empty is not None:
        rgb[empty] = (255, 255, 255)
    return rgb


def _panel_signed(d: np.ndarray, scale: float) -> np.ndarray:
    """Red where theirs > ours, blue where theirs < ours, white where equal; |d| >= scale is full colour."""
    t = np.clip(np.nan_to_num(d, nan=0.0) / (scale if scale > 0 else 1.0), -1.0, 1.0)
    rgb = np.ones(d.shape + (3,))
    pos, neg = np.clip(t, 0, 1), np.clip(-t, 0, 1)
    rgb[..., 1] -= pos + neg
    rgb[..., 2] -= pos
    rgb[..., 0] -= neg
    rgb[np.isnan(d)] = (0.0, 0.0, 0.0)
    return (np.clip(rgb, 0, 1) * 255 + 0.5).astype(np.uint8)


def check_image(check: CheckResult) -> np.ndarray:
    """(H', W', 3) uint8 picture: theirs | ours | signed difference, each labelled."""
    from PIL import Image, ImageDraw

    kind = check.report["kind"]
    theirs, ours, signed = check.theirs, check.ours, check.signed
    if theirs.ndim == 3:  # cube faces side by side
        theirs, ours, signed = (np.concatenate(list(x), axis=1) for x in (theirs, ours, signed))
    if kind == "visibility":
        lo, hi, empty_t, empty_o = 0.0, 1.0, None, None
    else:
        drawn = np.concatenate([theirs[np.isfinite(theirs) & (theirs < 1.0)], ours[ours < 1.0]])
        lo, hi = (float(drawn.min()), float(drawn.max())) if drawn.size else (0.0, 1.0)
        empty_t, empty_o = ~(np.isfinite(theirs) & (theirs < 1.0)), ours >= 1.0
    finite = np.abs(signed[np.isfinite(signed)])
    scale = max(float(finite.max()) if finite.size else 0.0, check.report["tolerance"])
    panels = [("theirs", _panel_gray(theirs, lo, hi, empty_t)),
              ("ours (shadowlab)", _panel_gray(ours, lo, hi, empty_o)),
              (f"theirs - ours (red +, blue -, +/-{scale:.3g})", _panel_signed(signed, scale))]
    h, w = theirs.shape
    factor = max(1, int(math.ceil(MIN_PANEL_PX / h)))
    gap = 4
    width = 3 * w * factor + 2 * gap
    height = h * factor + 2 * LABEL_PX
    canvas = Image.new("RGB", (width, height), (40, 40, 40))
    draw = ImageDraw.Draw(canvas)
    for k, (label, rgb) in enumerate(panels):
        img = Image.fromarray(rgb).resize((w * factor, h * factor), Image.NEAREST)
        x0 = k * (w * factor + gap)
        canvas.paste(img, (x0, LABEL_PX))
        draw.text((x0 + 2, 2), label, fill=(255, 255, 255))
    r = check.report["result"]
    excluded = check.report.get("excluded_pixels") or 0
    note = f"; {excluded} undefined pixels left out (black in the difference)" if excluded else ""
    draw.text((2, LABEL_PX + h * factor + 2), f"{check.report['verdict'].upper()}: {percent(r['fraction'])} of pixels "
              f"differ by > {check.report['tolerance']:g}{note}", fill=(255, 255, 255))
    return np.asarray(canvas)


def write_check(out_dir, check: CheckResult) -> list:
    """Write check.json and check.png into ``out_dir`` as one set (shadowlab.core.files);
    returns the paths."""
    picture = check_image(check)
    with OutputSet(out_dir, "check", names=(CHECK_JSON_NAME, CHECK_PNG_NAME)) as out:
        out.save_json(CHECK_JSON_NAME, check.report)
        out.save_png(CHECK_PNG_NAME, picture)
    return out.paths
