"""The benchmark's report: summary (medians, ratios, throughput, targets), results.md,
scaling.png and the stdout summary; the files written as one set (shadowlab.core.files)."""
from __future__ import annotations

import io
import math
import os
import platform
from pathlib import Path

import numpy as np

from ...core.files import OutputSet
from .reference import reference_markdown, reference_summary_lines
from .scenes import scene_order
from .startup import startup_markdown, startup_summary_lines
from .timing import GATE_DEPTH_TOL, MEGA, TECHNIQUE_CASES, median

# Targets of issues 5 and 15 (shadowlab / llvmpipe time ratio upper bounds).
TARGETS = {
    ("heavy", "light"): 0.8, ("heavy", "gbuffer"): 0.8, ("heavy", "hard:camera"): 0.8,  # issue 15
    ("small", "light"): 1.0, ("small", "gbuffer"): 1.0, ("small", "hard:camera"): 1.0,  # issue 15
    ("heavy", "pcf5:kernel"): 0.5, ("heavy", "pcss:kernel"): 0.5,
    ("small", "pcf5:kernel"): 0.5, ("small", "pcss:kernel"): 0.5,
}
# Issue 15: the light and camera passes at 2 threads at least this much faster than at 1.
SPEEDUP_TARGET = 1.8
SPEEDUP_ITEMS = ("light", "gbuffer")
# First render of the demo scene in a fresh process with a warm cache: seconds.
FIRST_RENDER_TARGET_S = 2.0

ITEM_LABELS = {
    "light": "light pass", "light_raster": "light raster (rasterize only; GL: light pass)",
    "light_lean": "light pass, GL's two maps (depth + linear depth) into reused arrays",
    "gbuffer": "camera G-buffer",
    "hard:kernel": "hard (kernel)", "bias:kernel": "bias (kernel)", "pcf5:kernel": "PCF 5x5 (kernel)",
    "pcss:kernel": "PCSS 32+64 (kernel)", "hard:camera": "camera + hard", "bias:camera": "camera + bias",
    "pcf5:camera": "camera + PCF 5x5", "pcss:camera": "camera + PCSS 32+64",
}
RESULTS_JSON, RESULTS_MD, SCALING_PNG = "results.json", "results.md", "scaling.png"


def machine_info() -> dict:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    import numba

    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
            "numba": numba.__version__, "platform": platform.platform()}


def summarize(results: dict) -> dict:
    """Medians, ratios (shadowlab / llvmpipe), throughput and target checks."""
    summary = {"scenes": {}, "targets": []}
    for threads, run in results["runs"].items():
        for name in sorted(run["scenes"], key=scene_order):
            entry = run["scenes"][name]
            s = summary["scenes"].setdefault(name, {k: entry.get(k) for k in (
                "triangles", "width", "height", "resolution", "light", "covered_pixels", "gate", "refused")})
            if "times" not in entry:
                continue
            rows = s.setdefault("rows", {})
            for item, tv in entry["times"].items():
                if item == "light_raster" and not tv["llvmpipe"]:
                    tv = dict(tv, llvmpipe=entry["times"]["light"]["llvmpipe"])
                a, b = median(tv["shadowlab"]), median(tv["llvmpipe"])
                rows.setdefault(item, {})[threads] = {"shadowlab_s": a, "llvmpipe_s": b,
                                                      "ratio": a / b if tv["llvmpipe"] and b > 0 else None}
            pixels = entry["width"] * entry["height"]
            light_raster = median(entry["times"]["light_raster"]["shadowlab"])
            s.setdefault("throughput", {})[threads] = {
                "light_raster_triangles_per_s": entry["triangles"] / light_raster,
                "light_raster_texels_per_s": entry["resolution"] ** 2 / light_raster,
                "gbuffer_pixels_per_s": pixels / median(entry["times"]["gbuffer"]["shadowlab"]),
                "ns_per_pixel": {label: 1e9 * median(entry["times"][f"{label}:kernel"]["shadowlab"]) / pixels
                                 for label in TECHNIQUE_CASES},
                "llvmpipe_ns_per_pixel": {label: 1e9 * median(entry["times"][f"{label}:kernel"]["llvmpipe"]) / pixels
                                          for label in TECHNIQUE_CASES},
            }
    for (name, item), bound in TARGETS.items():
        rows = summary["scenes"].get(name, {}).get("rows", {}).get(item)
        if not rows:
            continue
        for threads, r in rows.items():
            if r["ratio"] is None:
                continue
            summary["targets"].append({"scene": name, "item": item, "threads": threads, "ratio": r["ratio"],
                                       "target": bound, "met": r["ratio"] <= bound,
                                       "factor_to_target": r["ratio"] / bound})
    summary["speedups"] = speedups(summary)
    if results.get("reference"):
        summary["reference_lines"] = reference_summary_lines(results["reference"])
    fc = results.get("first_call")
    if fc:  # results.json of runs before the start-up benchmark
        summary["first_render_warm_s"] = fc["warm"]["first_render_s"]
        summary["first_render_target_met"] = fc["warm"]["first_render_s"] < FIRST_RENDER_TARGET_S
    if results.get("startup"):
        summary["startup"] = results["startup"]["medians"]
    return summary


def speedups(summary: dict) -> list:
    """Per scene and SPEEDUP_ITEMS item: shadowlab's and llvmpipe's 1-thread / 2-thread time
    (medians), against SPEEDUP_TARGET; empty unless both thread counts were run."""
    out = []
    for name, s in summary["scenes"].items():
        for item in SPEEDUP_ITEMS:
            rows = s.get("rows", {}).get(item, {})
            one, two = _per_thread(rows, "1"), _per_thread(rows, "2")
            if not one or not two:
                continue
            ours = one["shadowlab_s"] / two["shadowlab_s"]
            theirs = one["llvmpipe_s"] / two["llvmpipe_s"] if two["llvmpipe_s"] else None
            out.append({"scene": name, "item": item, "shadowlab": ours, "llvmpipe": theirs,
                        "target": SPEEDUP_TARGET, "met": ours >= SPEEDUP_TARGET})
    return out


# ---------------------------------------------------------------------------------------
# Markdown


def md_table(header, rows) -> list:
    """Lines of a Markdown table: ``| a | b |``, ``|---|---|``, then one line per row."""
    return (["| " + " | ".join(header) + " |", "|---" * len(header) + "|"]
            + ["| " + " | ".join(str(c) for c in row) + " |" for row in rows])


def _ms(s):
    return "-" if s is None or (isinstance(s, float) and math.isnan(s)) else f"{1e3 * s:.1f}"


def _ratio(r):
    return "-" if r is None else f"{r:.2f}"


def _per_thread(table: dict, t: str):
    """A per-thread-count entry of a summary table (str keys, int keys in old files)."""
    return table.get(t) or table.get(int(t))


def _load_sentence(results: dict, machine: dict) -> str:
    """What the machine's load average was at the start and the end of the run (results.json
    of older runs have none)."""
    load = results.get("load") or {}
    if load.get("start") is None or load.get("end") is None:
        return "Other jobs on the machine make times noisy: compare the ratios."
    return (f"Load average (1 minute) {load['start']:.2f} at the start, {load['end']:.2f} at the end, on "
            f"{machine['cores']} cores: above about 1, other jobs shared the machine and the times are noisy.")


def markdown(results: dict, summary: dict) -> str:
    m = results["machine"]
    lines = ["# shadowlab vs Mesa llvmpipe", "",
             f"Measured {results['date']} on {m['cpu']} ({m['cores']} cores), {m['platform']}; "
             f"GL: {results.get('renderer') or 'not used'}; Python {m['python']}, NumPy {m['numpy']}, "
             f"Numba {m['numba']}.",
             (f"Medians of {results['repeats']} interleaved rounds (A B A B) after {results['warmup']} warm-up "
              f"round(s); times in ms; ratio = shadowlab / llvmpipe (< 1: shadowlab faster). " if summary["scenes"]
              else "Reference rows only (--reference-only). " if results.get("reference")
              else "Start-up runs only (--startup-only). ")
             + _load_sentence(results, m), ""]
    threads = [str(t) for t in results["threads"]]
    for name, s in summary["scenes"].items():
        lines += _scene_section(name, s, threads)
    if summary["targets"]:
        lines += ["## Targets", ""]
        lines += md_table(["scene", "item", "threads", "ratio", "target", "met", "x over target"],
                          [[t["scene"], ITEM_LABELS[t["item"]], t["threads"], f"{t['ratio']:.2f}",
                            f"<= {t['target']}", "yes" if t["met"] else "no", f"{t['factor_to_target']:.2f}"]
                           for t in summary["targets"]])
        lines.append("")
    if summary.get("speedups"):
        lines += ["## Two-thread speed-up", "", "1-thread median / 2-thread median of the same item (target: "
                  f"shadowlab >= {SPEEDUP_TARGET}x).", ""]
        lines += md_table(["scene", "item", "shadowlab", "llvmpipe", "target", "met"],
                          [[u["scene"], ITEM_LABELS[u["item"]], f"{u['shadowlab']:.2f}x",
                            "-" if u["llvmpipe"] is None else f"{u['llvmpipe']:.2f}x", f">= {u['target']}x",
                            "yes" if u["met"] else "no"] for u in summary["speedups"]])
        lines.append("")
    fc = results.get("first_call")
    if fc:
        lines += ["## First render in a fresh process", "", f"Scene: {fc['scene']}, technique hard.", ""]
        lines += md_table(["cache", "import", "first render", "second render", "process wall"],
                          [[label] + [f"{fc[label][k]:.2f} s" for k in ("import_s", "first_render_s",
                                                                         "second_render_s", "process_wall_s")]
                           for label in ("cold", "warm")])
        lines += ["", f"Target: first render with a warm cache < {FIRST_RENDER_TARGET_S} s: "
                  f"{'met' if summary.get('first_render_target_met') else 'missed'}.", ""]
    if results.get("startup"):
        lines += startup_markdown(results["startup"], md_table)
    ref = results.get("reference")
    if ref:
        lines += reference_markdown(ref)
    mem = results.get("memory")
    if mem:
        lines += ["## Peak memory", "", "shadowlab alone (subprocess per scene: light, G-buffer, hard, bias, PCF, "
                  "PCSS; ru_maxrss) and the whole benchmark worker (both renderers, all scenes).", ""]
        mib = [[d["scene"], f"{d['baseline_rss_bytes'] / 2**20:.0f} MiB", f"{d['peak_rss_bytes'] / 2**20:.0f} MiB",
                f"{d['buffers_estimate_bytes'] / 2**20:.0f} MiB"] for d in mem]
        mib += [[f"worker, {t} thread(s), all scenes + GL", "", f"{run['maxrss_bytes'] / 2**20:.0f} MiB", ""]
                for t, run in results["runs"].items()]
        lines += md_table(["scene", "baseline RSS", "peak RSS", "buffers estimate"], mib)
        lines.append("")
    sw = results.get("sweep")
    if sw:
        lines += _sweep_section(sw)
    return "\n".join(lines)


def _scene_section(name: str, s: dict, threads: list) -> list:
    lines = [f"## {name}: {s.get('triangles') or 0:,} triangles, {s.get('width')}x{s.get('height')}, "
             f"{s.get('resolution')}^2 map ({s.get('light')})", ""]
    if s.get("refused"):
        return lines + [f"Refused: {s['refused']}", ""]
    gate = s.get("gate") or {}
    if gate:
        lines.append("Correctness gate (passed): light coverage diff {:.4%}, depth > {} on {:.4%}; camera "
                     "coverage diff {:.4%}, depth > {} on {:.4%}; visibility differs: hard {:.4%}, PCF {:.4%}."
                     .format(gate["light"]["coverage_diff"], GATE_DEPTH_TOL, gate["light"]["depth_outliers"],
                             gate["camera"]["coverage_diff"], GATE_DEPTH_TOL, gate["camera"]["depth_outliers"],
                             gate["visibility_hard"]["differing_fraction"],
                             gate["visibility_pcf5"]["differing_fraction"]))
        lines.append("")
    header = ["pass / technique"] + [f"{who} {t}t" for t in threads for who in ("shadowlab", "llvmpipe", "ratio")]
    rows = []
    for item, label in ITEM_LABELS.items():
        row = s.get("rows", {}).get(item)
        if not row:
            continue
        cells = [label]
        for t in threads:
            r = _per_thread(row, t) or {}
            cells += [_ms(r.get("shadowlab_s")), _ms(r.get("llvmpipe_s")) if r.get("ratio") else "-",
                      _ratio(r.get("ratio"))]
        bound = TARGETS.get((name, item))
        rows.append(cells + [f"<= {bound}" if bound else ""])
    lines += md_table(header + ["target"], rows)
    lines.append("")
    tp = s.get("throughput", {})
    if tp:
        def row(label, fn):
            return [label] + [fn(x) if x else "-" for x in (_per_thread(tp, t) for t in threads)]

        rows = [row("light raster, Mtriangles/s", lambda x: f"{x['light_raster_triangles_per_s'] / MEGA:.2f}"),
                row("light raster, Mtexels/s", lambda x: f"{x['light_raster_texels_per_s'] / MEGA:.1f}"),
                row("G-buffer, Mpixels/s", lambda x: f"{x['gbuffer_pixels_per_s'] / MEGA:.1f}")]
        rows += [row(f"{label}: ns/pixel shadowlab (llvmpipe)",
                     lambda x, label=label: f"{x['ns_per_pixel'][label]:.0f} ({x['llvmpipe_ns_per_pixel'][label]:.0f})")
                 for label in TECHNIQUE_CASES]
        lines += md_table(["throughput"] + [f"{t} thread(s)" for t in threads], rows)
        lines.append("")
    return lines


def _sweep_section(sw: dict) -> list:
    lines = [f"## Scaling ({sw['threads']} threads, medians of {sw['repeats']})", "",
             "Light raster (shadowlab `rasterize`, llvmpipe light pass) at "
             f"{sw['by_triangles'][0]['map_side']}^2 against triangle count:", ""]
    lines += md_table(["triangles", "shadowlab ms", "llvmpipe ms", "ratio", "shadowlab Mtri/s"],
                      [[f"{d['triangles']:,}", _ms(d["shadowlab_s"]), _ms(d["llvmpipe_s"]),
                        f"{d['shadowlab_s'] / d['llvmpipe_s']:.2f}",
                        f"{d['triangles'] / d['shadowlab_s'] / MEGA:.2f}"] for d in sw["by_triangles"]])
    lines += ["", "Demo scene against resolution (camera W x H = map R^2 = megapixels):", ""]

    def pair(d, key):
        return f"{_ms(d[f'{key}_shadowlab_s'])} / {_ms(d[f'{key}_llvmpipe_s'])}"

    lines += md_table(["MP", "image", "map", "light sl / gl ms", "G-buffer sl / gl ms", "PCF 5x5 kernel sl / gl ms"],
                      [[d["megapixels"], f"{d['width']}x{d['height']}", f"{d['map_side']}^2", pair(d, "light"),
                        pair(d, "gbuffer"), pair(d, "pcf5_kernel")] for d in sw["by_resolution"]])
    return lines + ["", f"![scaling]({SCALING_PNG})", ""]


# ---------------------------------------------------------------------------------------
# Plot and files


def plot_scaling(sweep: dict) -> bytes:
    """PNG bytes of log-log plots of time against triangle count and against megapixels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    try:
        t = sweep["by_triangles"]
        x = [d["triangles"] for d in t]
        ax1.loglog(x, [d["shadowlab_s"] * 1e3 for d in t], "o-", color="C0", label="shadowlab rasterize")
        ax1.loglog(x, [d["llvmpipe_s"] * 1e3 for d in t], "o--", color="C0", mfc="none",
                   label="llvmpipe light pass")
        ax1.set_xlabel("triangles")
        ax1.set_ylabel("ms")
        ax1.set_title(f"light pass at {t[0]['map_side']}^2 texels")
        r = sweep["by_resolution"]
        x = [d["megapixels"] for d in r]
        for key, label, style, color in (("light", "light pass", "o", "C0"), ("gbuffer", "G-buffer", "s", "C1"),
                                         ("pcf5_kernel", "PCF 5x5 kernel", "^", "C2")):
            ax2.loglog(x, [d[f"{key}_shadowlab_s"] * 1e3 for d in r], style + "-", color=color,
                       label=f"shadowlab {label}")
            ax2.loglog(x, [d[f"{key}_llvmpipe_s"] * 1e3 for d in r], style + "--", color=color, mfc="none",
                       label=f"llvmpipe {label}")
        ax2.set_xticks(x)
        ax2.set_xticklabels([f"{v:g}" for v in x])
        ax2.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax2.set_xlabel("megapixels (image W x H, map R^2)")
        ax2.set_ylabel("ms")
        ax2.set_title("demo scene against resolution")
        for ax in (ax1, ax2):
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=7)
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110)
    finally:
        plt.close(fig)
    return buf.getvalue()


def write_outputs(out, results: dict) -> dict:
    """Summarize ``results`` into it and write results.json, results.md and (with a sweep)
    scaling.png into ``out`` as one set (shadowlab.core.files); print the summary. Returns
    the summary."""
    summary = summarize(results)
    results["summary"] = summary
    md = (markdown(results, summary) + "\n").encode()
    png = plot_scaling(results["sweep"]) if results.get("sweep") else None
    with OutputSet(out, "bench") as files:
        files.save_json(RESULTS_JSON, results)
        files.write_bytes(RESULTS_MD, md)
        if png is not None:
            files.write_bytes(SCALING_PNG, png)
    print_summary(summary, files.out)
    return summary


def print_summary(summary: dict, out_dir: Path) -> None:
    print(f"shadowlab bench -> {out_dir}")
    for name, s in summary["scenes"].items():
        if s.get("refused"):
            print(f"  {name}: REFUSED ({s['refused']})")
            continue
        rows = s.get("rows", {})
        parts = []
        for item in ("light", "gbuffer", "pcf5:kernel", "pcss:kernel"):
            r = rows.get(item, {})
            ratios = "/".join(_ratio(v["ratio"]) for _, v in sorted(r.items()))
            parts.append(f"{item.split(':')[0]} {ratios}")
        print(f"  {name}: ratio shadowlab/llvmpipe (1t/2t): " + ", ".join(parts))
    met = [t for t in summary["targets"] if t["met"]]
    if summary["scenes"]:
        print(f"  targets met: {len(met)} of {len(summary['targets'])}")
    if "first_render_warm_s" in summary:
        print(f"  first render, warm cache: {summary['first_render_warm_s']:.2f} s "
              f"(target < {FIRST_RENDER_TARGET_S} s)")
    for line in summary.get("reference_lines", []):
        print(line)
    if "startup" in summary:
        for line in startup_summary_lines({"medians": summary["startup"]}):
            print(line)
