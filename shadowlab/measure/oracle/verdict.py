"""What a check found (:class:`CheckResult`) and the short verdict ``shadowlab check`` prints."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .where import REGION_LABELS


@dataclass
class CheckResult:
    """What :func:`run_check` found; ``report`` is the check.json document."""

    agree: bool
    report: dict
    theirs: np.ndarray
    ours: np.ndarray
    signed: np.ndarray
    lines: list = field(default_factory=list)
    defined: np.ndarray | None = None

    @property
    def exit_status(self) -> int:
        return 0 if self.agree else 1

    @property
    def verdict(self) -> str:
        """'agree' or 'differ'."""
        return self.report["verdict"]

    @property
    def fraction(self) -> float:
        """Fraction of the defined pixels that differ by more than the tolerance."""
        return self.report["result"]["fraction"]

    @property
    def fractions(self) -> dict:
        """The difference's numbers: fraction, count, total (defined pixels), excluded, mae, max_abs."""
        return dict(self.report["result"])

    @property
    def causes(self) -> list:
        """The likely causes, best first (each {cause, summary, hint, fraction_if_fixed})."""
        return list(self.report["likely_causes"])

    @property
    def excluded_pixels(self) -> int:
        """Pixels left out as undefined (their mask, NaN, too dark to carry a ratio)."""
        return self.report["excluded_pixels"]

    def __str__(self) -> str:
        return "\n".join(self.lines)


def percent(x: float) -> str:
    """A fraction as a percentage: two decimals below 10%, one above."""
    return f"{100.0 * x:.2f}%" if x < 0.1 else f"{100.0 * x:.1f}%"


def _conv_name(tokens) -> str:
    """A convention's ``--convention`` tokens as printed."""
    return ",".join(tokens) or "shadowlab's own"


def verdict_lines(report: dict) -> list:
    """The short, readable verdict printed by ``shadowlab check``."""
    r = report["result"]
    what = f"{report['technique']} visibility" if report["kind"] == "visibility" else report["kind"].replace("_", " ")
    lines = [f"shadowlab check: {what} of {report['theirs']['path']} against shadowlab {report['shadowlab_version']}"]
    conv = report["convention"]
    if conv["auto"]:
        given = report["as_given"]
        as_given = percent(given["fraction"]) if "fraction" in given else "unreadable"
        fitted = conv.get("fraction", r["fraction"])  # before --auto's MSAA resolves
        lines.append(f"auto: best convention {_conv_name(conv['used'])}: {percent(fitted)} differ "
                     f"(as given, {_conv_name(conv['given'])}: {as_given})")
        tried = report["conventions_tried"]
        if len(tried) > 1:
            runner = tried[1]
            lines.append(f"      runner-up {_conv_name(runner['convention'])}: {percent(runner['fraction'])} differ")
    elif conv["given"]:
        lines.append(f"convention: {','.join(conv['given'])}")
    samp = report.get("sampling") or {}
    if samp.get("samples", 1) > 1 or samp.get("auto"):
        how = "auto: best sampling" if samp.get("auto") else "sampling"
        lines.append(f"{how}: theirs as {samp['description']} (--samples {samp['samples']} --resolve "
                     f"{samp['resolve']})")
    light = report.get("their_light")
    if light:
        lines.append(f"light camera: theirs, from {light['path']}")
    shaded = report.get("shaded")
    if shaded:
        lines.append(f"shaded: visibility = {report['theirs']['path']} / {shaded['unshadowed']} in linear radiance "
                     f"({shaded['encoding']})")
    if report.get("excluded_pixels"):
        by = {"mask": "masked out", "nan": "NaN", "too_dark": "unshadowed too dark to carry a ratio"}
        parts = [f"{n} {by.get(k, k)}" for k, n in report["excluded_by"].items() if n]
        lines.append(f"excluded: {report['excluded_pixels']} undefined pixels left out of every figure "
                     f"({'; '.join(parts)})")
    verdict = "AGREE" if report["verdict"] == "agree" else "DIFFER"
    defined = "defined " if report.get("excluded_pixels") else ""
    lines.append(f"verdict: {verdict}: {r['count']} of {r['total']} {defined}pixels ({percent(r['fraction'])}) differ "
                 f"by more "
                 f"than {report['tolerance']:g} (allowed {percent(report['max_fraction'])}); mean |diff| "
                 f"{r['mae']:.3g}, max {r['max_abs']:.3g}")
    if r["count"]:
        ranked = sorted(((k, v) for k, v in report["where"].items() if v["differ"]),
                        key=lambda kv: -kv[1]["share"])
        parts = [f"{REGION_LABELS.get(k, k)} {percent(v['share'])} (of its pixels: {percent(v['rate'])})"
                 for k, v in ranked]
        lines.append("where: " + "; ".join(parts))
    for c in report["likely_causes"]:
        extra = f" (then {percent(c['fraction_if_fixed'])} differ)" if c.get("fraction_if_fixed") is not None else ""
        lines.append(f"likely cause: {c['summary']}{extra}; {c['hint']}")
    if report["verdict"] == "differ" and not report["likely_causes"]:
        lines.append("likely cause: no recognisable pattern; see check.png")
    ref = report.get("reference")
    if ref:
        if "skipped" in ref:
            lines.append(f"reference: skipped ({ref['skipped']})")
        else:
            lines.append(f"quality vs ray-traced {ref['kind']} reference ({ref['samples']} sample"
                         f"{'s' if ref['samples'] != 1 else ''}/pixel): theirs MAE {ref['theirs']['mae']:.4f}, "
                         f"ours {ref['ours']['mae']:.4f}")
    return lines
