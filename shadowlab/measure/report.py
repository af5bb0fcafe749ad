"""``shadowlab compare``: every technique (and parameter sweeps) against the ray-traced reference.

:func:`plan_runs` turns technique names, :class:`Sweep` s and fixed parameters into a list of
:class:`Run` s; :func:`run_compare` renders the two passes once, traces the hard (1 ray) and
soft (``samples`` rays) references, runs every technique and measures it with
:func:`shadowlab.measure.metrics.compare`; :func:`write_compare` writes the files below into
a folder (as one set, see shadowlab.core.files), the figures drawn by
:mod:`shadowlab.measure.plots`. :func:`add_theirs` adds another renderer's visibility as a
row measured like every run (``compare --theirs``; its undefined pixels, NaN, are left out). The command-line syntax of techniques, sweeps and ``--set``
is parsed by the CLI (shadowlab.cli.measure).

Which reference: the hard techniques (``HARD_TECHNIQUES``: hard, bias, second_depth) model
a point light and are measured against the hard reference (one ray to the light centre);
the soft ones (``SOFT_TECHNIQUES``: pcf, pcss and the filterable vsm, esm, evsm2, evsm4,
msm) against the soft reference (the area light, ``samples`` rays). Each run also reports its MAE against the other reference.

Files written
-------------
report.md, report.json
    one row per run with every metric and the technique's time (visibility only; the two
    passes and the references are timed separately). Perspective aliasing
    (shadowlab.measure.aliasing, docs/aliasing.md): ``aliasing`` (the texel / pixel
    footprint ratio's median, p95, fraction undersampled, overall and ``per_cascade``) and
    per run ``edge_by_cascade``; report.md's "Perspective aliasing" section.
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

Sweeps: a :class:`Sweep` gives one parameter a list of values, optionally with fixed
parameters of that sweep only; with no technique it applies to every selected technique that
has the parameter. Each sweep is one-dimensional (several sweeps are not combined). Fixed
parameters ``{technique: {key: value}}`` apply to every run of a technique (base and sweeps).
"""
from __future__ import annotations

import functools
import math
import time
import warnings
from dataclasses import dataclass, field, replace

import numpy as np

from ..vocab.constants import HARD_TECHNIQUES, SOFT_TECHNIQUES
from ..vocab.errors import ParameterError, SceneError
from ..vocab.params import TECHNIQUE_PARAMS, check_params, check_seed
from ..core.scene import describe_camera, describe_light
from ..core.buffers import render_gbuffer
from ..core.cascaded import CascadedShadowMap, render_light, select_cascades
from ..core.techniques import visibility
from ..core.engine_filter import load_preset, preset_names
from ..core.files import OutputSet
from . import metrics
from .aliasing import aliasing_markdown, edge_error_by_cascade, measured_aliasing
from .raytrace import RayCaster
from .reference import reference_visibility
from .plots import (contact_sheet, line_text, num, pct, plot_bias_tradeoff, plot_error_vs_samples,
                    plot_penumbra_profile)


@dataclass(frozen=True)
class Sweep:
    """One one-dimensional sweep: ``key`` takes each of ``values``, with ``fixed`` parameters of
    this sweep only; ``technique`` None = every selected technique that has ``key``."""

    technique: str | None
    key: str
    values: tuple
    fixed: dict = field(default_factory=dict)

    @property
    def spec(self) -> str:
        """The sweep in the command line's syntax, for messages."""
        head = self.key if self.technique is None else f"{self.technique}.{self.key}"
        return (f"{head}={','.join(_fmt_value(v) for v in self.values)}"
                + "".join(f"+{k}={_fmt_value(v)}" for k, v in self.fixed.items()))


#: Sweeps run when the caller gives none: the bias trade-off and the tap-count study.
DEFAULT_SWEEPS = (
    Sweep("bias", "constant_bias", (0, 0.0001, 0.0003, 0.001, 0.003, 0.01, 0.03, 0.05),
          {"slope_bias": 0, "max_bias": 0.05}),
    Sweep("pcf", "size", (1, 3, 5, 7, 9)),
    Sweep("pcss", "filter_samples", (4, 16, 64)),
)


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
        engine = _engine(self.technique)
        hard = engine.hard if engine is not None else self.technique in HARD_TECHNIQUES
        return "hard" if hard else "soft"


@functools.lru_cache(maxsize=None)
def _engine(technique: str):
    """The engine preset a run's technique names (an EngineFilter), or None for shadowlab's own."""
    return load_preset(technique) if technique not in TECHNIQUE_PARAMS and technique in preset_names() else None


def _fmt_value(v):
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def _check(where, technique, params):
    if _engine(technique) is not None:
        if params:
            raise ParameterError(f"{where}: engine preset '{technique}' takes no parameters")
        return
    try:
        check_params(technique, params)
    except ParameterError as exc:
        raise ParameterError(f"{where}: {exc}") from None


def _sweep_runs(sweep: Sweep, techniques, fixed) -> list:
    if not sweep.values:
        raise ParameterError(f"sweep '{sweep.spec}': no values")
    if sweep.technique is not None:
        targets = [sweep.technique]
    else:
        targets = [t for t in techniques if sweep.key in TECHNIQUE_PARAMS.get(t, {})]
        if not targets:
            raise ParameterError(f"sweep '{sweep.spec}': none of the techniques {', '.join(techniques)} "
                                 f"has a parameter '{sweep.key}'")
    runs = []
    for t in targets:
        for v in sweep.values:
            run = Run(t, {**fixed.get(t, {}), **sweep.fixed, sweep.key: v}, sweep=f"{t}.{sweep.key}", value=v)
            _check(f"sweep '{sweep.spec}'", t, run.params)
            runs.append(run)
    return runs


def plan_runs(techniques, sweeps=None, fixed=None) -> list:
    """Base runs of ``techniques`` (their defaults + ``fixed``) then each sweep's runs.

    Args:
        techniques: technique names, in report order.
        sweeps: :class:`Sweep` s (or ``(technique, key, values[, fixed])`` tuples); None runs
            :data:`DEFAULT_SWEEPS`, an empty list none.
        fixed: ``{technique: {key: value}}``, parameters of every run of a technique.

    Every name and value is checked before any rendering (:class:`ParameterError`).
    """
    fixed = fixed or {}
    for tech, params in fixed.items():
        _check(f"parameters of {tech}", tech, params)
    runs = [Run(t, dict(fixed.get(t, {}))) for t in techniques]
    for run in runs:
        _check(run.label, run.technique, run.params)
    for sweep in (DEFAULT_SWEEPS if sweeps is None else sweeps):
        runs += _sweep_runs(sweep if isinstance(sweep, Sweep) else Sweep(*sweep), techniques, fixed)
    return runs


def _warm_up(gb, sm, technique, params):
    """Run a technique on a 2 x 2 corner of the G-buffer so the timed call excludes JIT loading."""
    small = replace(gb, **{k: getattr(gb, k)[:2, :2] for k in ("position", "normal", "geometric_normal", "albedo",
                                                                 "depth", "linear_depth", "triangle_id", "mesh_id",
                                                                 "mask")})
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
            :func:`shadowlab.measure.metrics.auto_profile_line` on the soft reference;
        contact: 'CASTER' or 'CASTER@RECEIVER' mesh names for the contact gap (default: automatic).
    Raises SceneError when nothing is comparable (no triangles, or the camera sees none) and
    ParameterError on a bad line or seed, before anything is traced.
    """
    scene.require_triangles("compare")
    line = metrics.check_line(line, (scene.camera.height, scene.camera.width))
    seed = check_seed(seed, "the reference seed")
    timings = {}
    t0 = time.perf_counter()
    sm = render_light(scene)  # a directional light with cascades: every cascade, each pixel on its own
    timings["light_pass_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    gb = render_gbuffer(scene)
    timings["camera_pass_s"] = time.perf_counter() - t0
    if not gb.mask.any():
        raise SceneError(f"{scene.source or 'scene'}: the camera sees no surface: compare has no pixel to measure")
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

    # Perspective aliasing per cascade (a light without cascades: one, 0) on compare's pixels.
    cascade_index = select_cascades(gb, sm).index if isinstance(sm, CascadedShadowMap) else None
    ratio, aliasing = measured_aliasing(gb, sm, cascade_index)
    results = []
    iterator = runs
    if progress:
        from tqdm.auto import tqdm

        iterator = tqdm(runs, desc="techniques", unit="run")
    warmed = set()
    maps = {"both": sm}  # an engine preset's light pass may draw only front or back faces
    for run in iterator:
        engine = _engine(run.technique)
        params = {} if engine is not None else scene.technique_params(run.technique, run.params)
        faces = engine.caster_faces if engine is not None else "both"
        if faces not in maps:
            maps[faces] = render_light(scene, faces=faces)
        run_sm = maps[faces]
        if run.technique not in warmed:
            _warm_up(gb, run_sm, run.technique, params)
            warmed.add(run.technique)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            t0 = time.perf_counter()
            vis = visibility(gb, run_sm, run.technique, **params)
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
                        "contact_gap": gap, "warnings": sorted({str(w.message) for w in caught}), "vis": vis,
                        "edge_by_cascade": edge_error_by_cascade(vis, refs[primary], gb, sm, cascade_index)})
    ref_widths = {}
    if line is not None:
        for name, ref in refs.items():
            ref_widths[name] = metrics.transition_width(*metrics.profile(ref, gb, line)[:2])
    return {"scene": scene, "gb": gb, "sm": sm, "reference_hard": ref_hard, "reference_soft": ref_soft,
            "samples": samples, "seed": seed, "line": line, "contact": contact_note,
            "contact_kwargs": contact_kwargs, "timings": timings,
            "reference_stats": {"hard": stats_hard, "soft": stats_soft}, "reference_penumbra_width": ref_widths,
            "runs": results, "aliasing": aliasing, "aliasing_map": ratio}


def add_theirs(res, vis, name: str = "theirs", reference: str = "hard", source: dict | None = None) -> dict:
    """Measure another renderer's visibility like every technique and append it to
    ``res['runs']`` (a :func:`run_compare` result) as a row of report.md/report.json and a
    panel of the contact sheet.

    Args:
        vis: (H, W) visibility in shadowlab's conventions, NaN where undefined (their mask,
            too dark to carry a ratio): those pixels are left out of every metric.
        name: the row's label; reference: 'hard' or 'soft', the reference it is measured against.
        source: what the buffer is (paths, kind, excluded pixels), recorded in report.json.
    """
    gb, sm = res["gb"], res["sm"]
    vis = np.asarray(vis, dtype=np.float64)
    if vis.shape != gb.mask.shape:
        raise ParameterError(f"--theirs: shape {vis.shape} does not match the camera image {gb.mask.shape}")
    if reference not in ("hard", "soft"):
        raise ParameterError(f"--theirs-reference must be 'hard' or 'soft', got '{reference}'")
    if any(r["label"] == name for r in res["runs"]):
        raise ParameterError(f"--name '{name}' is already the label of a run: choose another")
    refs = {"hard": res["reference_hard"], "soft": res["reference_soft"]}
    other = "soft" if reference == "hard" else "hard"
    m = metrics.compare(vis, refs[reference], gb, sm, line=res["line"])
    m_other = metrics.compare(vis, refs[other], gb, sm)
    ck = res["contact_kwargs"]
    gap = metrics.contact_gap(vis, refs[reference], gb, sm=sm, **ck) if ck else None
    row = {"label": name, "technique": "theirs", "sweep": None, "value": None, "overrides": {}, "params": {},
           "reference": reference, "seconds": None, "metrics": m,
           "vs_other_reference": {"reference": other, "mae": m_other["mae"], "acne": m_other["acne"],
                                  "leak": m_other["leak"]},
           "contact_gap": gap, "warnings": [], "vis": vis, "theirs": source or {}}
    res["runs"].append(row)
    return row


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
                      "rule": f"hard techniques ({', '.join(HARD_TECHNIQUES)}) vs the hard reference; "
                              f"soft techniques ({', '.join(SOFT_TECHNIQUES)}) vs the soft reference"},
        "timings_s": res["timings"],
        "profile_line": res["line"],
        "contact": {"description": res["contact"],
                    "setup": None if ck is None else {k: (v.tolist() if isinstance(v, np.ndarray) else v)
                                                      for k, v in ck.items()}},
        "thresholds": {"ref_eps": metrics.REF_EPS, "dark_threshold": metrics.DARK_THRESHOLD,
                       "edge_band_px": metrics.EDGE_BAND_PX},
        "runs": [{k: v for k, v in r.items() if k != "vis"} for r in res["runs"]],
        "aliasing": res.get("aliasing"),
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


def report_markdown(res, files) -> str:
    """report.md: the reference, one table row per run, acne by orientation, warnings,
    definitions, and the pictures among ``files``."""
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
             f"{line_text(res['line'])}: reference hard {num(res['reference_penumbra_width'].get('hard'))}, "
             f"soft {num(res['reference_penumbra_width'].get('soft'))}.", "",
             "| run | ref | acne % | leak % | MAE | RMSE | penumbra MAE | edge MAE | edge miscl. % | gap | "
             "gap texels | penumbra width | MAE other | time ms |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in res["runs"]:
        m, g = r["metrics"], r["contact_gap"] or {}
        gap = "never" if g.get("never_shadowed") else num(g.get("gap_world"))
        gap_tex = num(g.get("gap_texels"), ".1f")
        if g.get("foot_visible") is False:
            gap = gap_tex = "hidden"
        lines.append(f"| {r['label']} | {r['reference']} | {pct(m['acne'])} | {pct(m['leak'])} | {num(m['mae'])} | "
                     f"{num(m['rmse'])} | {num(m['penumbra_mae'])} | {num(m['edge_mae'])} | "
                     f"{pct(m['edge_misclassified'])} | {gap} | {gap_tex} | "
                     f"{num(m.get('penumbra_width'))} | {num(r['vs_other_reference']['mae'])} | "
                     f"{'theirs' if r['seconds'] is None else format(r['seconds'] * 1e3, '.1f')} |")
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
            lines.append(f"| {r['label']} | " + " | ".join(pct(b["acne"]) for b in r["metrics"]["acne_by_ndotl"])
                         + " |")
    if res.get("aliasing") is not None:
        lines += aliasing_markdown(res["aliasing"], res["runs"])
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
              "* time: the technique's visibility call only ('theirs': a row from another renderer's buffer, "
              "`compare --theirs`; its undefined pixels are left out of every metric).", "", "## Figures", ""]
    lines += [f"![{name}]({name})" for name in files if name.endswith(".png")]
    return "\n".join(lines) + "\n"


def write_compare(out_dir, res) -> list:
    """Write every file of ``shadowlab compare`` (module docstring) into ``out_dir`` as one set
    (shadowlab.core.files: the previous compare's files there are replaced whole); returns names."""
    title = f"{res['scene'].source or 'scene'}"
    base = [r for r in res["runs"] if r["sweep"] is None]
    sweeps = [r for r in res["runs"] if r["sweep"] is not None]
    with OutputSet(out_dir, "compare") as out:
        out.save_npy("reference_hard.npy", res["reference_hard"].astype(np.float32))
        out.save_npy("reference_soft.npy", res["reference_soft"].astype(np.float32))
        contact_sheet(res, base, out.path("contact_sheet.png"), title)
        if sweeps:
            contact_sheet(res, sweeps, out.path("contact_sheet_sweeps.png"), title + " — sweeps")
        plot_bias_tradeoff(res, out.path("plot_bias_tradeoff.png"))
        plot_penumbra_profile(res, out.path("plot_penumbra_profile.png"))
        plot_error_vs_samples(res, out.path("plot_error_vs_samples.png"))
        out.save_json("report.json", report_dict(res))
        out.write_bytes("report.md", report_markdown(res, out.names).encode())
    return list(out.names)
