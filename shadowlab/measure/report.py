"""``shadowlab compare``: every technique (and parameter sweeps) against the ray-traced reference.

:func:`plan_runs` turns technique names and sweep specifications into a list of runs;
:func:`run_compare` renders the two passes once, traces the hard (1 ray) and soft
(``samples`` rays) references, runs every technique and measures it with
:func:`shadowlab.metrics.compare`; :func:`write_compare` writes the files below into a
folder (each atomically, see shadowlab.outputs).

Which reference: the hard techniques (hard, bias, second_depth) model a point light and are
measured against the hard reference (one ray to the light centre); the soft ones (pcf, pcss,
vsm, esm) against the soft reference (the area light, ``samples`` rays). Each run also
reports its MAE against the other reference.

Files written
-------------
report.md, report.json
    one row per run with every metric and the technique's time (visibility only; the two
    passes and the references are timed separately).
contact_sheet.png
    the shaded image of each base technique next to the references, with a heat map of
    vis - reference under each (blue: too dark, e.g. acne; red: too bright, e.g. leaks).
contact_sheet_sweeps.png
    the same for the sweep runs (written when there are sweep runs).
plot_bias_tradeoff.png
    acne and light leak (fraction of pixels) and the contact gap against each swept bias
    parameter: the lecture's trade-off.
plot_penumbra_profile.png
    visibility along a line across a shadow edge, each base technique against both references.
plot_error_vs_samples.png
    error against the number of filter taps for PCF / PCSS sweeps.
reference_hard.npy, reference_soft.npy
    the two references, (H, W) float32 as visibility.npy.
A plot without data (no such sweep) says so in its picture.

Sweep syntax: ``TECHNIQUE.KEY=V1,V2,...`` (``KEY=V1,...`` alone applies to every selected
technique that has KEY), optionally followed by ``+KEY=VALUE`` fixed parameters of that sweep
only, e.g. ``bias.constant_bias=0,0.001,0.01+slope_bias=0``. Each sweep is one-dimensional
(several sweeps are not combined). ``--set TECHNIQUE.KEY=VALUE`` applies to every run of a
technique (base and sweeps).
"""
from __future__ import annotations

import json
import math
import re
import time
from dataclasses import dataclass, field, replace

import numpy as np

from . import metrics
from ..vocab.errors import ParameterError, closest
from ..core.techniques import TECHNIQUE_PARAMS, check_params, visibility
from ..core.buffers import render_gbuffer, render_shadow_map
from .raytrace import RayCaster
from .reference import reference_visibility
from ..core.scene import describe_camera, describe_light
from ..core.files import atomic_write_bytes
from ..core.shading import shade, to_srgb8
from ..core.files import atomic_write_bytes, prepare_out_dir, save_json, save_npy

HARD_TECHNIQUES = ("hard", "bias", "second_depth")
SOFT_TECHNIQUES = ("pcf", "pcss", "vsm", "esm")
#: Sweeps run when the user gives none: the bias trade-off and the tap-count study.
DEFAULT_SWEEPS = ("bias.constant_bias=0,0.0001,0.0003,0.001,0.003,0.01,0.03,0.05+slope_bias=0+max_bias=0.05",
                  "pcf.size=1,3,5,7,9", "pcss.filter_samples=4,16,64")
#: Parameters whose sweeps go into the bias trade-off plot.
BIAS_KEYS = ("constant_bias", "slope_bias", "normal_offset", "linear_bias", "blocker_bias")
#: Parameters whose sweeps go into the error-against-taps plot, and how they map to taps.
TAP_KEYS = {"size": lambda v: v * v, "samples": lambda v: v, "filter_samples": lambda v: v,
            "blocker_samples": lambda v: v}
#: Width in pixels of one contact-sheet thumbnail, and thumbnails per row.
THUMB_WIDTH = 360
SHEET_COLUMNS = 4
#: Heat-map range of vis - reference.
ERROR_RANGE = 1.0
#: Colour of pixels the metrics exclude, in the heat maps.
EXCLUDED_GRAY = (0.6, 0.6, 0.6)


@dataclass
class Run:
    """One technique evaluation: ``params`` are the overrides (the rest are defaults)."""

    technique: str
    params: dict = field(default_factory=dict)
    sweep: str | None = None          # "technique.key" of the sweep this run belongs to
    value: object = None              # the swept value

    @property
    def label(self) -> str:
        if self.sweep is None:
            return self.technique
        key = self.sweep.split(".", 1)[1]
        return f"{self.technique}[{key}={_fmt_value(self.value)}]"

    @property
    def reference(self) -> str:
        return "hard" if self.technique in HARD_TECHNIQUES else "soft"


def _fmt_value(v):
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def _parse_value(text):
    text = text.strip()
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def parse_set(items) -> dict:
    """``TECHNIQUE.KEY=VALUE`` items -> {technique: {key: value}} (checked against TECHNIQUE_PARAMS)."""
    out = {}
    for item in items or []:
        m = re.fullmatch(r"\s*([A-Za-z_]+)\.([A-Za-z_]+)\s*=(.*)", item)
        if not m:
            raise ParameterError(f"--set expects TECHNIQUE.KEY=VALUE, got '{item}'")
        tech, key, value = m.group(1), m.group(2), _parse_value(m.group(3))
        _check_key(tech, key, "--set")
        out.setdefault(tech, {})[key] = value
    return out


def _check_key(tech, key, where):
    if tech not in TECHNIQUE_PARAMS:
        raise ParameterError(f"{where}: unknown technique '{tech}'{closest(tech, TECHNIQUE_PARAMS)}")
    if key not in TECHNIQUE_PARAMS[tech]:
        raise ParameterError(f"{where}: technique '{tech}' has no parameter '{key}'"
                             f"{closest(key, TECHNIQUE_PARAMS[tech])}; its parameters: "
                             f"{', '.join(TECHNIQUE_PARAMS[tech]) or 'none'}")


def parse_techniques(text) -> list:
    """'hard,pcf' (or a list) -> checked list of technique names; None/'all' = every technique."""
    if text is None or text == "all" or text == ["all"]:
        return list(TECHNIQUE_PARAMS)
    names = text.split(",") if isinstance(text, str) else [n for t in text for n in t.split(",")]
    names = [n.strip() for n in names if n.strip()]
    if not names:
        raise ParameterError("--techniques needs at least one technique name")
    for n in names:
        if n not in TECHNIQUE_PARAMS:
            raise ParameterError(f"--techniques: unknown technique '{n}'{closest(n, TECHNIQUE_PARAMS)}; "
                                 f"choose from {', '.join(TECHNIQUE_PARAMS)}")
    return list(dict.fromkeys(names))


def parse_sweep(spec: str, techniques) -> list:
    """One sweep specification -> list of (technique, key, values, fixed) (see the module docstring)."""
    head, *extras = spec.split("+")
    m = re.fullmatch(r"\s*(?:([A-Za-z_]+)\.)?([A-Za-z_]+)\s*=(.+)", head)
    if not m:
        raise ParameterError(f"--sweep expects [TECHNIQUE.]KEY=V1,V2,... got '{spec}'")
    tech, key, values_text = m.group(1), m.group(2), m.group(3)
    values = [_parse_value(v) for v in values_text.split(",") if v.strip()]
    if not values:
        raise ParameterError(f"--sweep '{spec}': no values")
    fixed = {}
    for extra in extras:
        if "=" not in extra:
            raise ParameterError(f"--sweep '{spec}': fixed parameters are +KEY=VALUE, got '+{extra}'")
        k, v = extra.split("=", 1)
        fixed[k.strip()] = _parse_value(v)
    if tech is not None:
        targets = [tech]
    else:
        targets = [t for t in techniques if key in TECHNIQUE_PARAMS[t]]
        if not targets:
            raise ParameterError(f"--sweep '{spec}': none of the techniques {', '.join(techniques)} "
                                 f"has a parameter '{key}'")
    out = []
    for t in targets:
        _check_key(t, key, f"--sweep '{spec}'")
        for k in fixed:
            _check_key(t, k, f"--sweep '{spec}'")
        for v in values:  # validate every value now, before any work
            try:
                check_params(t, {**fixed, key: v})
            except ParameterError as exc:
                raise ParameterError(f"--sweep '{spec}': {exc}") from None
        out.append((t, key, values, fixed))
    return out


def plan_runs(techniques, sweeps=None, fixed=None) -> list:
    """Base runs of ``techniques`` (their defaults + ``fixed``) then each sweep's runs."""
    fixed = fixed or {}
    runs = [Run(t, dict(fixed.get(t, {}))) for t in techniques]
    for spec in (DEFAULT_SWEEPS if sweeps is None else sweeps):
        for tech, key, values, extra in parse_sweep(spec, techniques):
            for v in values:
                runs.append(Run(tech, {**fixed.get(tech, {}), **extra, key: v}, sweep=f"{tech}.{key}", value=v))
    for run in runs:  # every value checked before any rendering
        try:
            check_params(run.technique, run.params)
        except ParameterError as exc:
            raise ParameterError(f"{run.label}: {exc}") from None
    return runs


def _scene_params(scene, run: Run) -> dict:
    params = dict(scene.params.get(run.technique, {}))
    params.update(run.params)
    return check_params(run.technique, params)


def _warm_up(gb, sm, technique, params):
    """Run a technique on a 2 x 2 corner of the G-buffer so the timed call excludes JIT loading."""
    small = replace(gb, **{k: getattr(gb, k)[:2, :2] for k in ("position", "normal", "geometric_normal", "albedo",
                                                                 "depth", "linear_depth", "triangle_id", "mesh_id",
                                                                 "mask")})
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        visibility(small, sm, technique, **params)


def run_compare(scene, runs, samples: int = 256, seed: int = 0, progress: bool = True, line=None,
                contact: str | None = None) -> dict:
    """Render, trace both references, run and measure every run. Returns a dict with arrays
    (``gb``, ``sm``, ``reference_hard``, ``reference_soft``, per-run ``vis``) and the report data.

    Args:
        scene: the scene; runs: from :func:`plan_runs`; samples: soft-reference rays per pixel;
        seed: reference jitter seed; progress: show progress bars;
        line: ((row0, col0), (row1, col1)) penumbra-profile line, default
            :func:`shadowlab.metrics.auto_profile_line` on the soft reference;
        contact: 'CASTER' or 'CASTER@RECEIVER' mesh names for the contact gap (default: automatic).
    """
    import warnings


    timings = {}
    t0 = time.perf_counter()
    sm = render_shadow_map(scene)
    timings["light_pass_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    gb = render_gbuffer(scene)
    timings["camera_pass_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    caster = RayCaster(scene.triangles())
    timings["bvh_build_s"] = time.perf_counter() - t0
    stats_hard, stats_soft = {}, {}
    ref_hard = reference_visibility(scene, gb, samples=1, seed=seed, stats=stats_hard, caster=caster)
    ref_soft = reference_visibility(scene, gb, samples=samples, seed=seed, progress=progress, stats=stats_soft,
                                    caster=caster)
    refs = {"hard": ref_hard, "soft": ref_soft}
    if line is None:
        line = metrics.auto_profile_line(ref_soft, gb)
    caster_name, receiver_name = (contact.split("@", 1) + [None])[:2] if contact else (None, None)
    contact_kwargs, contact_note = metrics.contact_setup(scene, gb, caster_name, receiver_name)

    results = []
    iterator = runs
    if progress:
        from tqdm.auto import tqdm

        iterator = tqdm(runs, desc="techniques", unit="run")
    warmed = set()
    for run in iterator:
        params = _scene_params(scene, run)
        if run.technique not in warmed:
            _warm_up(gb, sm, run.technique, params)
            warmed.add(run.technique)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            t0 = time.perf_counter()
            vis = visibility(gb, sm, run.technique, **params)
            seconds = time.perf_counter() - t0
        primary = run.reference
        other = "soft" if primary == "hard" else "hard"
        m = metrics.compare(vis, refs[primary], gb, sm, line=line)
        m_other = metrics.compare(vis, refs[other], gb, sm)
        gap = metrics.contact_gap(vis, refs[primary], gb, sm=sm, **contact_kwargs) if contact_kwargs else None
        results.append({"label": run.label, "technique": run.technique, "sweep": run.sweep, "value": run.value,
                        "overrides": run.params, "params": params, "reference": primary, "seconds": seconds,
                        "metrics": m, "vs_other_reference": {"reference": other, "mae": m_other["mae"],
                                                             "acne": m_other["acne"], "leak": m_other["leak"]},
                        "contact_gap": gap, "warnings": sorted({str(w.message) for w in caught}), "vis": vis})
    ref_widths = {}
    if line is not None:
        for name, ref in refs.items():
            ref_widths[name] = metrics.transition_width(*metrics.profile(ref, gb, line)[:2])
    return {"scene": scene, "gb": gb, "sm": sm, "reference_hard": ref_hard, "reference_soft": ref_soft,
            "samples": samples, "seed": seed, "line": line, "contact": contact_note,
            "contact_kwargs": contact_kwargs, "timings": timings,
            "reference_stats": {"hard": stats_hard, "soft": stats_soft}, "reference_penumbra_width": ref_widths,
            "runs": results}


# ---------------------------------------------------------------------------------------
# Writing


def report_dict(res) -> dict:
    """The JSON-able part of a :func:`run_compare` result (report.json)."""

    scene = res["scene"]
    ck = res["contact_kwargs"]
    return _clean({
        "scene": {"source": scene.source, "digest": scene.digest, "camera": describe_camera(scene.camera),
                  "light": describe_light(scene.light), "meshes": [m.name for m in scene.meshes],
                  "open_casters": list(res["sm"].open_casters)},
        "reference": {"samples_soft": res["samples"], "samples_hard": 1, "seed": res["seed"],
                      "hard": res["reference_stats"]["hard"], "soft": res["reference_stats"]["soft"],
                      "penumbra_width": res["reference_penumbra_width"],
                      "rule": "hard techniques (hard, bias, second_depth) vs the hard reference; "
                              "soft techniques (pcf, pcss, vsm, esm) vs the soft reference"},
        "timings_s": res["timings"],
        "profile_line": res["line"],
        "contact": {"description": res["contact"],
                    "setup": None if ck is None else {k: (v.tolist() if isinstance(v, np.ndarray) else v)
                                                      for k, v in ck.items()}},
        "thresholds": {"ref_eps": metrics.REF_EPS, "dark_threshold": metrics.DARK_THRESHOLD,
                       "edge_band_px": metrics.EDGE_BAND_PX},
        "runs": [{k: v for k, v in r.items() if k != "vis"} for r in res["runs"]],
    })


def _clean(obj):
    """JSON-safe copy: numpy scalars to Python, non-finite floats to None (strict JSON)."""
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _pct(x):
    return "–" if x is None else f"{100 * x:.2f}"


def _num(x, fmt=".4f"):
    return "–" if x is None else format(x, fmt)


def report_markdown(res, files) -> str:
    rep = report_dict(res)
    scene = res["scene"]
    hs, ss = rep["reference"]["hard"], rep["reference"]["soft"]
    lines = [f"# shadowlab compare: {scene.source or '<scene>'}", "",
             f"Image {scene.camera.width}x{scene.camera.height}, {scene.light.type} light, shadow map "
             f"{scene.light.resolution}^2 x {res['sm'].faces}, light size {scene.light.size:g} "
             f"(angular {scene.light.angular_size_deg:g} deg).", "",
             "## Reference", "",
             f"* hard: 1 ray per pixel, {hs['rays']:,} rays in {hs['seconds']:.2f} s "
             f"({hs['rays_per_second'] / 1e6:.2f} M rays/s traced)",
             f"* soft: {res['samples']} stratified rays per pixel (seed {res['seed']}), {ss['rays']:,} rays in "
             f"{ss['seconds']:.2f} s ({ss['rays_per_second'] / 1e6:.2f} M rays/s traced)",
             f"* {rep['reference']['rule']}; 'MAE other' is the MAE against the other reference.",
             f"* passes: light {res['timings']['light_pass_s'] * 1e3:.0f} ms, camera "
             f"{res['timings']['camera_pass_s'] * 1e3:.0f} ms; open casters: "
             f"{', '.join(rep['scene']['open_casters']) or 'none'}", "",
             "## Results", "",
             "Fractions in %, errors in visibility units, gap and widths in world units. "
             f"Contact gap: {res['contact']}. Penumbra width along the profile line "
             f"{_line_text(res['line'])}: reference hard {_num(res['reference_penumbra_width'].get('hard'))}, "
             f"soft {_num(res['reference_penumbra_width'].get('soft'))}.", "",
             "| run | ref | acne % | leak % | MAE | RMSE | penumbra MAE | edge MAE | edge miscl. % | gap | "
             "gap texels | penumbra width | MAE other | time ms |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in res["runs"]:
        m, g = r["metrics"], r["contact_gap"] or {}
        gap = "never" if g.get("never_shadowed") else _num(g.get("gap_world"))
        gap_tex = _num(g.get("gap_texels"), ".1f")
        if g.get("foot_visible") is False:
            gap = gap_tex = "hidden"
        lines.append(f"| {r['label']} | {r['reference']} | {_pct(m['acne'])} | {_pct(m['leak'])} | {_num(m['mae'])} | "
                     f"{_num(m['rmse'])} | {_num(m['penumbra_mae'])} | {_num(m['edge_mae'])} | "
                     f"{_pct(m['edge_misclassified'])} | {gap} | {gap_tex} | "
                     f"{_num(m.get('penumbra_width'))} | {_num(r['vs_other_reference']['mae'])} | "
                     f"{r['seconds'] * 1e3:.1f} |")
    base = res["runs"]
    if base and base[0]["metrics"]["acne_by_ndotl"]:
        bins = base[0]["metrics"]["acne_by_ndotl"]
        lines += ["", "## Acne by surface orientation (geometric n.l), %", "",
                  "| run | " + " | ".join(f"{b['ndotl_lo']:g}-{b['ndotl_hi']:g}" for b in bins) + " |",
                  "|---|" + "---|" * len(bins),
                  ]
        for refname in ("hard", "soft"):
            first = next((r for r in base if r["reference"] == refname), None)
            if first is not None:
                lines.append(f"| lit pixels ({refname} ref) | "
                             + " | ".join(str(b["lit_pixels"]) for b in first["metrics"]["acne_by_ndotl"]) + " |")
        for r in base:
            lines.append(f"| {r['label']} | " + " | ".join(_pct(b["acne"]) for b in r["metrics"]["acne_by_ndotl"])
                         + " |")
    warned = [r for r in res["runs"] if r["warnings"]]
    if warned:
        lines += ["", "## Warnings", ""] + [f"* {r['label']}: {w}" for r in warned for w in r["warnings"]]
    lines += ["", "## Definitions", "",
              "Pixels: covered, inside the light frustum, geometric normal facing the light. Truly lit: reference "
              "= 1; truly shadowed: reference = 0; penumbra: in between. The technique darkens a pixel when "
              f"vis < {metrics.DARK_THRESHOLD}.",
              "* acne: truly lit pixels darkened; leak: truly shadowed pixels lit.",
              "* MAE / RMSE of vis - reference over all pixels; penumbra MAE over the true penumbra.",
              f"* edge: band of {metrics.EDGE_BAND_PX} px around the reference's shadow boundary; "
              "miscl. = binary decision differs from the reference's.",
              "* gap: along the light direction projected on the receiver, from the caster's foot: where the "
              "technique's shadow starts minus where the reference's starts ('never': the technique "
              "does not shadow the strip at all; 'hidden': the camera does not see the receiver at the caster's foot); "
              "texels = gap / shadow-map texel width at the foot.",
              "* penumbra width: 10%-90% transition distance along the profile line.",
              "* time: the technique's visibility call only.", "", "## Figures", ""]
    lines += [f"![{name}]({name})" for name in files if name.endswith(".png")]
    return "\n".join(lines) + "\n"


def _line_text(line):
    if line is None:
        return "(none found)"
    (r0, c0), (r1, c1) = line
    return f"(row, col) ({r0:.0f}, {c0:.0f}) -> ({r1:.0f}, {c1:.0f})"


def _thumb(img, width=THUMB_WIDTH):
    """Nearest-neighbour downscale of an (H, W[, 3]) image to ``width`` columns."""
    h, w = img.shape[:2]
    if w <= width:
        return img
    rows = (np.arange(int(round(h * width / w))) * h * 1.0 / round(h * width / w)).astype(int)
    cols = (np.arange(width) * w / width).astype(int)
    return img[rows][:, cols]


def _figure():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save_fig(fig, path):
    import io


    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    atomic_write_bytes(path, buf.getvalue())


def contact_sheet(res, runs, path, title):
    """Shaded images (top) and vis - reference heat maps (bottom) of the references and ``runs``."""

    plt = _figure()
    scene, gb = res["scene"], res["gb"]
    cells = [("reference (hard, 1 ray)", res["reference_hard"], res["reference_hard"] - res["reference_soft"],
              "hard ref − soft ref"),
             (f"reference (soft, {res['samples']} rays)", res["reference_soft"], None, "")]
    valid, _ = metrics.valid_pixels(res["reference_soft"], res["reference_soft"], gb, res["sm"])
    cells[0] = cells[0][:2] + (np.where(valid, cells[0][2], np.nan),) + cells[0][3:]
    for r in runs:
        ref = res["reference_" + r["reference"]]
        m = r["metrics"]
        cells.append((r["label"], r["vis"], np.where(valid, r["vis"] - ref, np.nan),
                      f"vs {r['reference']}: acne {_pct(m['acne'])}% leak {_pct(m['leak'])}% MAE {_num(m['mae'], '.3f')}"))
    cols = min(SHEET_COLUMNS, len(cells))
    rows = int(math.ceil(len(cells) / cols))
    h, w = gb.mask.shape
    cell_w = 4.0
    cell_h = cell_w * h / w
    fig, axes = plt.subplots(2 * rows, cols, figsize=(cols * cell_w, rows * (2 * cell_h + 0.9)), squeeze=False)
    heat = None
    for i in range(rows * cols):
        ax_top, ax_bot = axes[2 * (i // cols), i % cols], axes[2 * (i // cols) + 1, i % cols]
        ax_top.axis("off")
        ax_bot.axis("off")
        if i >= len(cells):
            continue
        label, vis, err, caption = cells[i]
        ax_top.imshow(_thumb(to_srgb8(shade(scene, gb, vis))))
        ax_top.set_title(label, fontsize=10)
        if err is None:
            ax_bot.text(0.5, 0.5, "the truth of the soft techniques\n(pcf, pcss, vsm, esm)", ha="center",
                        va="center", fontsize=9, transform=ax_bot.transAxes)
        else:
            import matplotlib

            cmap = matplotlib.colormaps["RdBu_r"].with_extremes(bad=EXCLUDED_GRAY)
            heat = ax_bot.imshow(_thumb(err), cmap=cmap, vmin=-ERROR_RANGE, vmax=ERROR_RANGE)
            ax_bot.set_title(caption, fontsize=8)
    fig.suptitle(title + "\nheat maps: vis − reference on measured pixels (blue = too dark, red = too bright; "
                         "gray = not measured: background, outside the light frustum or facing away)", fontsize=10)
    fig.tight_layout(rect=(0, 0, 0.93, 0.97))
    if heat is not None:
        cax = fig.add_axes([0.945, 0.3, 0.012, 0.4])
        fig.colorbar(heat, cax=cax, label="vis − reference")
    _save_fig(fig, path)
    plt.close(fig)


def _placeholder(ax, text):
    ax.text(0.5, 0.5, text, ha="center", va="center", wrap=True, fontsize=11, transform=ax.transAxes)
    ax.set_axis_off()


def plot_bias_tradeoff(res, path):
    """Acne and leak fractions (left axis) and contact gap (right axis) against each bias sweep."""
    plt = _figure()
    groups = {}
    for r in res["runs"]:
        if r["sweep"] and r["sweep"].split(".")[1] in BIAS_KEYS and r["technique"] in HARD_TECHNIQUES + ("pcf",):
            groups.setdefault(r["sweep"], []).append(r)
    n = max(1, len(groups))
    fig, axes = plt.subplots(1, n, figsize=(6.5 * n, 4.5), squeeze=False)
    if not groups:
        _placeholder(axes[0, 0], "no bias sweep ran\n(e.g. --sweep bias.constant_bias=0,0.001,0.01+slope_bias=0)")
    for ax, (sweep, rs) in zip(axes[0], groups.items()):
        x = np.array([float(r["value"]) for r in rs])
        acne = [100 * (r["metrics"]["acne"] or 0) for r in rs]
        leak = [100 * (r["metrics"]["leak"] or 0) for r in rs]
        ax.plot(x, acne, "o-", color="tab:blue", label="acne (lit pixels darkened)")
        ax.plot(x, leak, "s-", color="tab:red", label="leak (shadowed pixels lit)")
        ax.set_xscale("symlog", linthresh=max(min(v for v in x if v > 0) if (x > 0).any() else 1e-4, 1e-12))
        ax.set_xlabel(f"{sweep} ({TECHNIQUE_PARAMS[rs[0]['technique']][sweep.split('.')[1]].unit})")
        ax.set_ylabel("% of pixels")
        ax.grid(True, alpha=0.3)
        gaps = [r["contact_gap"]["gap_world"] if r["contact_gap"] and r["contact_gap"].get("foot_visible") is not False
                else None for r in rs]
        if any(g is not None for g in gaps):
            ax2 = ax.twinx()
            ax2.plot(x, [np.nan if g is None else g for g in gaps], "^--", color="tab:green",
                     label="contact gap (peter-panning)")
            ax2.set_ylabel("contact gap (world units)", color="tab:green")
            ax2.legend(loc="upper center", fontsize=8)
        ax.legend(loc="center right", fontsize=8)
        ax.set_title(f"bias trade-off: {sweep} (vs {rs[0]['reference']} reference)")
    fig.tight_layout()
    _save_fig(fig, path)
    plt.close(fig)


def plot_penumbra_profile(res, path):
    """Visibility along the profile line: both references and each base technique."""
    plt = _figure()
    fig, ax = plt.subplots(figsize=(8, 4.8))
    line = res["line"]
    if line is None:
        _placeholder(ax, "no shadow edge found for a profile line (give --line)")
    else:
        gb = res["gb"]
        for name, style in (("soft", dict(color="black", lw=2.5)), ("hard", dict(color="gray", lw=1.5, ls="--"))):
            d, v, _ = metrics.profile(res["reference_" + name], gb, line)
            ax.plot(d, v, label=f"reference ({name})", **style)
        for r in res["runs"]:
            if r["sweep"] is None:
                d, v, _ = metrics.profile(r["vis"], gb, line)
                ax.plot(d, v, lw=1.2, label=r["label"])
        ax.set_xlabel("distance along the line (world units)")
        ax.set_ylabel("visibility")
        ax.set_ylim(-0.05, 1.05)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, ncol=2)
        ax.set_title(f"penumbra profile {_line_text(line)}")
    fig.tight_layout()
    _save_fig(fig, path)
    plt.close(fig)


def plot_error_vs_samples(res, path):
    """MAE (overall and in the penumbra) against filter taps for PCF / PCSS sweeps."""
    plt = _figure()
    fig, ax = plt.subplots(figsize=(7, 4.8))
    groups = {}
    for r in res["runs"]:
        if r["sweep"] and r["technique"] in ("pcf", "pcss") and r["sweep"].split(".")[1] in TAP_KEYS:
            groups.setdefault(r["sweep"], []).append(r)
    if not groups:
        _placeholder(ax, "no PCF/PCSS tap-count sweep ran\n(e.g. --sweep pcf.size=1,3,5,7 or "
                         "pcss.filter_samples=4,16,64)")
    for sweep, rs in groups.items():
        key = sweep.split(".")[1]
        taps = [TAP_KEYS[key](float(r["value"])) for r in rs]
        ax.plot(taps, [r["metrics"]["mae"] for r in rs], "o-", label=f"{sweep}: MAE")
        ax.plot(taps, [r["metrics"]["penumbra_mae"] for r in rs], "s--", label=f"{sweep}: penumbra MAE")
    if groups:
        ax.set_xscale("log", base=2)
        ax.set_xlabel("filter taps per pixel")
        ax.set_ylabel("error vs soft reference (visibility)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title("error against sample count")
    fig.tight_layout()
    _save_fig(fig, path)
    plt.close(fig)


def write_compare(out_dir, res) -> list:
    """Write every file of ``shadowlab compare`` (module docstring) into ``out_dir``; returns names."""

    out = prepare_out_dir(out_dir)
    names = []
    save_npy(out / "reference_hard.npy", res["reference_hard"].astype(np.float32))
    save_npy(out / "reference_soft.npy", res["reference_soft"].astype(np.float32))
    names += ["reference_hard.npy", "reference_soft.npy"]
    title = f"{res['scene'].source or 'scene'}"
    base = [r for r in res["runs"] if r["sweep"] is None]
    sweeps = [r for r in res["runs"] if r["sweep"] is not None]
    contact_sheet(res, base, out / "contact_sheet.png", title)
    names.append("contact_sheet.png")
    if sweeps:
        contact_sheet(res, sweeps, out / "contact_sheet_sweeps.png", title + " — sweeps")
        names.append("contact_sheet_sweeps.png")
    plot_bias_tradeoff(res, out / "plot_bias_tradeoff.png")
    plot_penumbra_profile(res, out / "plot_penumbra_profile.png")
    plot_error_vs_samples(res, out / "plot_error_vs_samples.png")
    names += ["plot_bias_tradeoff.png", "plot_penumbra_profile.png", "plot_error_vs_samples.png"]
    save_json(out / "report.json", report_dict(res))
    names.append("report.json")
    atomic_write_bytes(out / "report.md", report_markdown(res, names).encode())
    names.append("report.md")
    return names
