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

from shadowlab import cli

ROOT = Path(__file__).resolve().parents[1]
SIZE, SAMPLES = "1280x720", "256"
LEAK_RUNS = ["--techniques", "vsm,evsm2,evsm4,msm,pcf",
             "--sweep", "vsm.light_bleed_reduction=0,0.4", "--sweep", "evsm2.light_bleed_reduction=0,0.4",
             "--sweep", "evsm4.light_bleed_reduction=0,0.4", "--sweep", "msm.variant=hausdorff",
             "--sweep", "msm.moment_bias=0.0003,0.003", "--sweep", "vsm.blur=9", "--sweep", "evsm2.blur=9",
             "--sweep", "evsm4.blur=9", "--sweep", "msm.blur=9"]
FORMATS = ("float32", "unorm24", "unorm16", "float32_reversed")
FORMAT_RUNS = ["--techniques", "hard,bias,pcf,pcss,vsm,msm",
               "--sweep", "bias.constant_bias=0.00002+slope_bias=0", "--sweep", "bias.constant_bias=0.0002+slope_bias=0"]


def compare(scene: Path, out: Path, extra: list) -> dict:
    argv = ["compare", str(scene), "--out", str(out), "--size", SIZE, "--samples", SAMPLES, "--no-progress",
            *extra]
    print("shadowlab " + " ".join(shlex.quote(a) for a in argv), file=sys.stderr)
    if cli.main(argv) != 0:
        raise SystemExit(f"compare failed on {scene}")
    return json.loads((out / "report.json").read_text())


def pct(x) -> str:
    return "–" if x is None else f"{100 * x:.2f}"


def num(x) -> str:
    return "–" if x is None else f"{x:.4f}"


def leak_table(out: Path) -> str:
    report = compare(ROOT / "examples" / "stacked.json", out / "stacked", LEAK_RUNS)
    rows = ["| run | leak % | acne % | MAE | edge MAE | penumbra MAE |", "|---|---|---|---|---|---|"]
    for run in report["runs"]:
        m = run["metrics"]
        rows.append(f"| {run['label']} | {pct(m['leak'])} | {pct(m['acne'])} | {num(m['mae'])} | {num(m['edge_mae'])} "
                    f"| {num(m['penumbra_mae'])} |")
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
