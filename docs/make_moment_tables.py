"""Measure the tables of docs/moments.md with `shadowlab compare` and print them as Markdown.

    python docs/make_moment_tables.py leak      # moment family on examples/stacked.json
    python docs/make_moment_tables.py formats   # depth formats on examples/grazing*.json

Each table is one or more `shadowlab compare` runs (the command lines are printed first); the
scene variants of the depth-format table are the example files with ``light.depth_format`` set,
written next to the reports (``--out``, default /tmp/shadowlab-moments).
"""
from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

import numpy as np

import shadowlab as sl
from shadowlab import cli
from shadowlab.measure.masks import DARK_THRESHOLD, dilate, valid_pixels

ROOT = Path(__file__).resolve().parents[1]
SIZE, SAMPLES = "1280x720", "256"
LEAK_RUNS = ["--techniques", "vsm,evsm2,evsm4,msm,pcf",
             "--sweep", "vsm.light_bleed_reduction=0,0.4", "--sweep", "evsm2.light_bleed_reduction=0,0.4",
             "--sweep", "evsm4.light_bleed_reduction=0,0.4", "--sweep", "msm.variant=hausdorff",
             "--sweep", "msm.moment_bias=0.0003,0.003", "--sweep", "vsm.blur=9", "--sweep", "evsm2.blur=9",
             "--sweep", "evsm4.blur=9", "--sweep", "msm.blur=9"]
# "Deep" leak: truly shadowed pixels farther than this from any pixel that is not truly shadowed,
# so a prefilter wider than the true penumbra (which lights the shadow's rim) does not count and
# what is left is light bleeding between occluders.
DEEP_PX = 8
FORMATS = ("float32", "unorm24", "unorm16", "float32_reversed")
# bias with constant biases only; PCF with its receiver-plane depth (which removes the slope's
# acne, leaving the stored depth's precision) and constant biases around each format's precision.
FORMAT_RUNS = ["--techniques", "hard,bias,pcf,pcss,vsm,msm",
               "--sweep", "bias.constant_bias=0.00002+slope_bias=0", "--sweep", "bias.constant_bias=0.0002+slope_bias=0",
               "--sweep", "pcf.constant_bias=0,0.00000001,0.0000001,0.000002,0.00001+slope_bias=0"]


def compare(scene: Path, out: Path, extra: list) -> dict:
    argv = ["compare", str(scene), "--out", str(out), "--size", SIZE, "--samples", SAMPLES, *extra]
    print("shadowlab " + " ".join(shlex.quote(a) for a in argv), file=sys.stderr)
    if cli.main(argv) != 0:
        raise SystemExit(f"compare failed on {scene}")
    return json.loads((out / "report.json").read_text())


def pct(x) -> str:
    return "–" if x is None else f"{100 * x:.2f}"


def num(x) -> str:
    return "–" if x is None else f"{x:.4f}"


def deep_leak(scene_path: Path, report_dir: Path, runs: list) -> dict:
    """label -> fraction of the deep-shadow pixels (DEEP_PX inside the true shadow) lit, with the
    visibility recomputed through the API on the compare's image size and the saved reference."""
    doc = json.loads(scene_path.read_text())
    width, height = (int(v) for v in SIZE.split("x"))
    doc["camera"].update(width=width, height=height)
    scene = sl.scene_from_dict(doc, source=str(scene_path), base_dir=scene_path.parent)
    gb, sm = sl.render_gbuffer(scene), sl.render_shadow_map(scene)
    ref = np.load(report_dir / "reference_soft.npy")
    out = {}
    for run in runs:
        vis = sl.visibility(gb, sm, run["technique"], **run["params"])
        valid, _ = valid_pixels(vis, ref, gb, sm)
        deep = valid & (ref <= 1e-6) & ~dilate(valid & (ref > 1e-6), DEEP_PX)
        out[run["label"]] = float(np.mean(vis[deep] >= DARK_THRESHOLD)) if deep.any() else None
    return out


def leak_table(out: Path) -> str:
    scene = ROOT / "examples" / "stacked.json"
    report = compare(scene, out / "stacked", LEAK_RUNS)
    deep = deep_leak(scene, out / "stacked", report["runs"])
    rows = [f"| run | leak % | deep leak % (> {DEEP_PX} px inside) | acne % | MAE | edge MAE |",
            "|---|---|---|---|---|---|"]
    for run in report["runs"]:
        m = run["metrics"]
        rows.append(f"| {run['label']} | {pct(m['leak'])} | {pct(deep[run['label']])} | {pct(m['acne'])} "
                    f"| {num(m['mae'])} | {num(m['edge_mae'])} |")
    return "\n".join(rows)


def formats_table(out: Path) -> str:
    rows = ["| scene | run | " + " | ".join(f"{f} acne % / leak %" for f in FORMATS) + " |",
            "|---|---|" + "---|" * len(FORMATS)]
    for name in ("grazing", "grazing_spot"):
        doc = json.loads((ROOT / "examples" / f"{name}.json").read_text())
        cells = {}
        for fmt in FORMATS:
            doc["light"]["depth_format"] = fmt
            folder = out / f"{name}-{fmt}"
            folder.mkdir(parents=True, exist_ok=True)
            scene = folder / f"{name}-{fmt}.json"
            # Mesh paths resolve against the scene file's folder: the examples use primitives only.
            scene.write_text(json.dumps(doc, indent=2))
            report = compare(scene, folder / "report", FORMAT_RUNS)
            for run in report["runs"]:
                m = run["metrics"]
                cells.setdefault(run["label"], []).append(f"{pct(m['acne'])} / {pct(m['leak'])}")
        for label, values in cells.items():
            rows.append(f"| {name} | {label} | " + " | ".join(values) + " |")
    return "\n".join(rows)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("table", choices=("leak", "formats"))
    parser.add_argument("--out", type=Path, default=Path("/tmp/shadowlab-moments"))
    args = parser.parse_args(argv)
    print(leak_table(args.out) if args.table == "leak" else formats_table(args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
