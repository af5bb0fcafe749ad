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

    @property
    def exit_status(self) -> int:
        return 0 if self.agree else 1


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
        lines.append(f"auto: best convention {_conv_name(conv['used'])}: {percent(r['fraction'])} differ "
                     f"(as given, {_conv_name(conv['given'])}: {as_given})")
        tried = report["conventions_tried"]
        if len(tried) > 1:
            runner = tried[1]
            lines.append(f"      runner-up {_conv_name(runner['convention'])}: {percent(runner['fraction'])} differ")
    elif conv["given"]:
        lines.append(f"convention: {','.join(conv['given'])}")
    verdict = "AGREE" if report["verdict"] == "agree" else "DIFFER"
    lines.append(f"verdict: {verdict}: {r['count']} of {r['total']} pixels ({percent(r['fraction'])}) differ by more "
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
