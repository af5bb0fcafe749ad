"""Benchmarks: shadowlab against Mesa llvmpipe (a real GL rasterizer) on the same scenes.

Run ``python -m benchmarks`` (from the repository) or ``shadowlab bench``; see
benchmarks/README.md. What is measured (all times wall-clock seconds, medians):

* Per scene and per thread count (1 and 2): the light pass, the camera G-buffer pass and
  the visibility techniques (hard, bias, PCF 5x5, PCSS 32 blocker + 64 filter taps) by
  shadowlab (``render_shadow_map``, ``render_gbuffer``, ``visibility``) and by the
  llvmpipe implementation of the same passes (:mod:`shadowlab.peers.llvmpipe_shadows`).
  Each GL section is a draw bracketed by ``ctx.finish()`` (no upload or read-back);
  shadowlab's is the public function call (allocation included). A and B alternate
  (A B A B) within one process, after ``WARMUP_ROUNDS`` untimed rounds (JIT compilation on
  both sides), ``REPEATS`` timed rounds.
  "kernel" compares ``visibility()`` with GL's full-screen deferred pass over a G-buffer;
  "camera+technique" compares ``render_gbuffer`` + ``visibility`` with GL's one forward
  camera draw whose fragment shader does the lookup.
* Thread counts: Numba's ``numba.set_num_threads(n)`` and Mesa's ``LP_NUM_THREADS=n``;
  llvmpipe reads the variable when the driver is loaded, so each thread count runs in
  its own worker subprocess.
* A correctness gate before any timing: both renderers' light maps and camera depth
  buffers (coverage and depth) and visibility (hard, PCF) must agree; otherwise the
  scene is refused (:class:`BenchmarkRefused`) and nothing is timed.
* Throughput (triangles/s, pixels/s), ns per pixel per technique, reference ray-tracing
  rays/s, first render in a fresh process with a cold (empty ``NUMBA_CACHE_DIR``) and a
  warm cache, peak memory (``ru_maxrss`` of dedicated subprocesses: tracemalloc does
  not see Numba or GL allocations) and scaling sweeps (triangle count, resolution).

Output: ``results.json``, ``results.md`` and ``scaling.png`` in the chosen folder, and
a short summary on stdout.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ...vocab.errors import ShadowlabError
from ...demo import demo_scene_dict
from ...core.scene import scene_from_dict
from ...core.techniques import visibility
from ...core.buffers import render_gbuffer, render_shadow_map
from ...core.raster import rasterize
from ..llvmpipe import GLPeer
from ..llvmpipe_shadows import GLShadowRenderer
from ...demo import demo_scene
from ...vocab.transforms import look_at, perspective
from ...measure.reference import reference_visibility
from ...core.buffers import render_gbuffer
from ...core.buffers import scene_memory_bytes
from ...core.files import prepare_out_dir, save_json
from ...core.files import save_json

# Timed rounds per measurement (medians of these) and untimed warm-up rounds before them.
REPEATS = 5
WARMUP_ROUNDS = 1
QUICK_REPEATS = 1
SWEEP_REPEATS = 3
THREAD_COUNTS = (1, 2)
# Sweep thread count (the machine's two cores).
SWEEP_THREADS = 2

# Techniques measured: label -> (technique, parameters).
TECHNIQUE_CASES = {
    "hard": ("hard", {}),
    "bias": ("bias", {}),
    "pcf5": ("pcf", {"size": 5}),
    "pcss": ("pcss", {"blocker_samples": 32, "filter_samples": 64}),
}
SCENE_NAMES = ("small", "heavy", "bunny", "grazing")

# Correctness gate. Coverage: fraction of pixels/texels covered by one renderer only
# (edge pixels where the two snap or break ties differently).
GATE_MAX_COVERAGE_DIFF = 0.001
# Depth: window-depth difference that counts as a disagreement, and the fraction of
# co-covered pixels allowed beyond it (llvmpipe's depth plane is float32).
GATE_DEPTH_TOL = 1e-5
GATE_MAX_DEPTH_OUTLIERS = 0.001
# Visibility: a pixel differs by more than GATE_VIS_TOL on at most this fraction.
GATE_VIS_TOL = 1e-3
GATE_MAX_VIS_DIFF = 0.005

# Targets of issue 5 (shadowlab / llvmpipe time ratio upper bounds).
TARGETS = {
    ("heavy", "light"): 1.0, ("heavy", "gbuffer"): 1.0,
    ("small", "light"): 1.5, ("small", "gbuffer"): 1.5,
    ("heavy", "pcf5:kernel"): 0.5, ("heavy", "pcss:kernel"): 0.5,
    ("small", "pcf5:kernel"): 0.5, ("small", "pcss:kernel"): 0.5,
}
# First render of the demo scene in a fresh process with a warm cache: seconds.
FIRST_RENDER_TARGET_S = 2.0

# Heavy scene: a floor and a GRID x GRID grid of icospheres of 20 * 4**SUBDIV triangles.
HEAVY_GRID = 7
HEAVY_SUBDIV = 5
# Scaling sweeps: triangle counts (light raster at SWEEP_MAP_SIDE^2) and megapixels.
SWEEP_TRIANGLES = (1_000, 4_000, 16_000, 64_000, 256_000, 1_000_000, 4_000_000)
SWEEP_MEGAPIXELS = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0)
SWEEP_MAP_SIDE = 2048
SWEEP_SPHERE_SUBDIV = 3  # 1280 triangles per sphere
QUICK_SWEEP_TRIANGLES = (1_000, 4_000)
QUICK_SWEEP_MEGAPIXELS = (0.01, 0.02)
ASPECT = 16 / 9
MEGA = 1e6


class BenchmarkRefused(ShadowlabError):
    """The two renderers disagree on a scene: timing wrong output is refused."""


# ---------------------------------------------------------------------------------------
# Scenes


def default_models_dir() -> Path:
    """The shared test models beside the repository (``../shared/models``)."""
    return Path(__file__).resolve().parents[2] / "shared" / "models"


def scene_dict(name: str, quick: bool = False, models_dir=None) -> dict:
    """Scene document of a benchmark scene; ``quick`` shrinks images, maps and meshes."""

    w, h, r = (160, 90, 256) if quick else (1280, 720, 2048)
    if name == "small":
        return demo_scene_dict(width=w, height=h, resolution=r)
    if name == "heavy":
        grid, subdiv = (2, 2) if quick else (HEAVY_GRID, HEAVY_SUBDIV)
        w, h, r = (160, 90, 256) if quick else (1920, 1080, 4096)
        spacing = 2.6
        meshes = [{"name": "floor", "primitive": "plane", "size": 40, "albedo": 0.75}]
        for i in range(grid):
            for j in range(grid):
                meshes.append({"name": f"sphere_{i}_{j}", "primitive": "icosphere", "radius": 1.0,
                               "subdivisions": subdiv, "albedo": [0.35, 0.55, 0.8],
                               "transform": {"translate": [(i - (grid - 1) / 2) * spacing, 1.0,
                                                           (j - (grid - 1) / 2) * spacing]}})
        return {"camera": {"eye": [0, 14, 20], "target": [0, 0, 0], "fov_y_deg": 45, "width": w, "height": h,
                           "near": 0.5, "far": 100},
                "light": {"type": "spot", "position": [-10, 22, 8], "target": [0, 0, 0], "fov_y_deg": 55,
                          "near": 5, "far": 60, "resolution": r, "size": 1.5},
                "meshes": meshes}
    if name == "bunny":
        models = Path(models_dir) if models_dir else default_models_dir()
        path = models / "stanford-bunny.obj"
        if not path.is_file():
            raise BenchmarkRefused(f"bunny model not found at {path} (pass --models DIR)")
        return {"camera": {"eye": [1.2, 1.1, 2.0], "target": [0, 0.6, 0], "width": w, "height": h, "fov_y_deg": 40},
                "light": {"type": "spot", "position": [1.5, 3.0, 1.0], "target": [0, 0.5, 0], "fov_y_deg": 50,
                          "near": 1.0, "far": 10.0, "resolution": r, "size": 0.2},
                "meshes": [{"primitive": "plane", "size": 4},
                           {"path": str(path), "transform": {"scale": 8.0, "translate": [0.1, -0.27, 0]}}]}
    if name == "grazing":
        # A directional light 10 degrees above the horizon over a large floor: long shadows,
        # acne-prone receivers, every texel stretched over many pixels.
        elevation = math.radians(10.0)
        direction = [-math.cos(elevation), math.sin(elevation), 0.3]
        dist = 25.0
        meshes = [{"name": "floor", "primitive": "plane", "size": 30, "albedo": 0.75}]
        for k, x in enumerate((-4.0, 0.0, 4.0)):
            meshes.append({"name": f"post_{k}", "primitive": "box", "extents": [0.5, 2.0, 0.5],
                           "transform": {"translate": [x, 1.0, 2.0 * k - 2.0]}})
        return {"camera": {"eye": [0, 6, 14], "target": [0, 0, 0], "fov_y_deg": 50, "width": w, "height": h},
                "light": {"type": "directional", "position": [d * dist for d in direction], "target": [0, 0, 0],
                          "half_extent": 16.0, "near": 1.0, "far": 50.0, "resolution": r,
                          "angular_size_deg": 1.0},
                "meshes": meshes}
    raise ShadowlabError(f"unknown benchmark scene {name!r}; choose from {', '.join(SCENE_NAMES)}")


def build_scene(name: str, quick: bool = False, models_dir=None):

    return scene_from_dict(scene_dict(name, quick, models_dir), source=f"<bench:{name}>")


def sphere_grid_triangles(target: int, subdiv: int = SWEEP_SPHERE_SUBDIV, extent: float = 10.0) -> np.ndarray:
    """(T, 3, 3) soup of about ``target`` triangles: a floor quad and a square grid of
    icospheres (20 * 4**subdiv triangles each) filling [-extent/2, extent/2]^2 in XZ."""
    import trimesh

    base = trimesh.creation.icosphere(subdivisions=subdiv, radius=1.0)
    sphere = np.asarray(base.vertices)[np.asarray(base.faces)]
    count = max(1, int(round((target - 2) / len(sphere))))
    side = int(math.ceil(math.sqrt(count)))
    spacing = extent / side
    radius = 0.4 * spacing
    idx = np.arange(count)
    centres = np.stack([(idx % side - (side - 1) / 2) * spacing, np.full(count, radius),
                        (idx // side - (side - 1) / 2) * spacing], axis=1)
    tris = (sphere[None] * radius + centres[:, None, None, :]).reshape(-1, 3, 3)
    h = extent
    floor = np.array([[[-h, 0, -h], [-h, 0, h], [h, 0, h]], [[-h, 0, -h], [h, 0, h], [h, 0, -h]]], dtype=np.float64)
    return np.concatenate([floor, tris])


# ---------------------------------------------------------------------------------------
# Measurement helpers


def median(values) -> float:
    return float(np.median(values)) if len(values) else float("nan")


def _rss_bytes() -> int:
    """Current resident set size of this process (Linux /proc/self/statm)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError):
        return 0


def _maxrss_bytes() -> int:
    """Peak resident set size of this process (ru_maxrss is KiB on Linux)."""
    return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024


def _timed(fn, *args, **kwargs):
    t0 = time.perf_counter()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - t0


def _light_matrices(scene):
    light = scene.light
    return light.view_from_world[0], light.clip_from_view, light.resolution


def agreement(scene, sm, gb, peer, gl, geom, geom_n) -> dict:
    """Both renderers' outputs for ``scene``: coverage, depth and visibility agreement.

    Returns the measured fractions; raises :class:`BenchmarkRefused` past the GATE_* bounds.
    """

    cam = scene.camera
    view, proj, res = _light_matrices(scene)
    out = {}
    gl_depth = gl.render_shadow_map(geom, view, proj, res, light=scene.light)
    out["light"] = _depth_agreement(sm.depth[0], gl_depth)
    g = peer.render_gbuffer(geom_n, None, cam.clip_from_world, cam.width, cam.height)
    out["camera"] = _depth_agreement(np.where(gb.mask, gb.depth, 1.0), np.where(g["mask"], g["depth"], 1.0),
                                     sl_mask=gb.mask, gl_mask=g["mask"])
    for label in ("hard", "pcf5"):
        technique, params = TECHNIQUE_CASES[label]
        ref = visibility(gb, sm, technique, **params)
        vis = gl.render_visibility(geom, cam.view_from_world, cam.clip_from_view, cam.width, cam.height,
                                   view, proj, res, technique, params, light=scene.light)
        # Only pixels both renderers cover: coverage was judged above.
        both = gb.mask & g["mask"]
        diff = np.abs(vis - ref)[both] > GATE_VIS_TOL
        out[f"visibility_{label}"] = {"differing_fraction": float(diff.mean()) if diff.size else 0.0}
    problems = []
    for key in ("light", "camera"):
        a = out[key]
        if a["coverage_diff"] > GATE_MAX_COVERAGE_DIFF:
            problems.append(f"{key} coverage differs on {a['coverage_diff']:.3%} > {GATE_MAX_COVERAGE_DIFF:.3%}")
        if a["depth_outliers"] > GATE_MAX_DEPTH_OUTLIERS:
            problems.append(f"{key} depth differs by > {GATE_DEPTH_TOL} on {a['depth_outliers']:.3%} "
                            f"> {GATE_MAX_DEPTH_OUTLIERS:.3%}")
    for label in ("hard", "pcf5"):
        frac = out[f"visibility_{label}"]["differing_fraction"]
        if frac > GATE_MAX_VIS_DIFF:
            problems.append(f"{label} visibility differs on {frac:.3%} > {GATE_MAX_VIS_DIFF:.3%}")
    out["passed"] = not problems
    if problems:
        raise BenchmarkRefused(f"{scene.source}: shadowlab and llvmpipe disagree, benchmark refused: "
                               + "; ".join(problems))
    return out


def _depth_agreement(a, b, sl_mask=None, gl_mask=None) -> dict:
    ca = a < 1.0 if sl_mask is None else sl_mask
    cb = b < 1.0 if gl_mask is None else gl_mask
    both = ca & cb
    diff = np.abs(a - b)[both]
    return {"coverage_diff": float((ca != cb).mean()),
            "depth_outliers": float((diff > GATE_DEPTH_TOL).mean()) if diff.size else 0.0,
            "depth_max_diff": float(diff.max()) if diff.size else 0.0}


def time_scene(scene, peer, gl, geom, geom_n, repeats: int, warmup: int) -> dict:
    """Interleaved A (shadowlab) / B (llvmpipe) timings of every pass and technique.

    Returns {item: {"shadowlab": [s...], "llvmpipe": [s...]}} with ``repeats`` values each,
    plus "light_raster" (shadowlab's ``rasterize`` alone, the light pass's kernel).
    """

    cam = scene.camera
    view, proj, res = _light_matrices(scene)
    tris = scene.triangles()
    items = ["light", "light_raster", "gbuffer"] + [f"{k}:{kind}" for k in TECHNIQUE_CASES
                                                    for kind in ("kernel", "camera")]
    times = {k: {"shadowlab": [], "llvmpipe": []} for k in items}
    for rnd in range(warmup + repeats):
        keep = rnd >= warmup
        record = {k: {} for k in items}
        sm, record["light"]["shadowlab"] = _timed(render_shadow_map, scene)
        t = {}
        glsm = gl.light_pass(geom, view, proj, res, light=scene.light, timings=t)
        record["light"]["llvmpipe"] = t["light_s"]
        _, record["light_raster"]["shadowlab"] = _timed(rasterize, tris, view, proj, res, res)
        # The kernel-to-kernel comparison: GL's light draw excludes allocation and clears too.
        record["light_raster"]["llvmpipe"] = t["light_s"]
        gb, record["gbuffer"]["shadowlab"] = _timed(render_gbuffer, scene)
        t = {}
        peer.render_gbuffer(geom_n, None, cam.clip_from_world, cam.width, cam.height, timings=t)
        record["gbuffer"]["llvmpipe"] = t["gpu_s"]
        try:
            for label, (technique, params) in TECHNIQUE_CASES.items():
                _, kernel = _timed(visibility, gb, sm, technique, **params)
                record[f"{label}:kernel"]["shadowlab"] = kernel
                record[f"{label}:camera"]["shadowlab"] = record["gbuffer"]["shadowlab"] + kernel
                for mode, key, item in (("deferred", "kernel_s", "kernel"), ("forward", "camera_s", "camera")):
                    if glsm.min_tex is not None:  # PCSS pays its min reduction in every pass it runs
                        glsm.min_tex.release()
                        glsm.min_tex = None
                    t = {}
                    gl.visibility_pass(geom, glsm, cam.view_from_world, cam.clip_from_view, cam.width, cam.height,
                                       technique, params, light=scene.light, mode=mode, timings=t)
                    record[f"{label}:{item}"]["llvmpipe"] = t[key] + t.get("light_reduce_s", 0.0)
        finally:
            glsm.release()
        if keep:
            for k in items:
                for who, value in record[k].items():
                    times[k][who].append(value)
    return times


def scene_info(scene) -> dict:
    cam = scene.camera
    return {"triangles": int(len(scene.triangles())), "width": cam.width, "height": cam.height,
            "resolution": scene.light.resolution, "light": scene.light.type}


# ---------------------------------------------------------------------------------------
# Worker subprocess: one thread count


def worker(spec: dict) -> dict:
    """Everything measured at one thread count; run in a fresh process (LP_NUM_THREADS)."""
    import numba


    threads = int(spec["threads"])
    numba.set_num_threads(threads)
    result = {"threads": threads, "numba_threads": numba.get_num_threads(),
              "lp_num_threads": os.environ.get("LP_NUM_THREADS"), "scenes": {}}
    with GLPeer(require_llvmpipe=True) as peer:
        result["renderer"] = peer.renderer()
        gl = GLShadowRenderer(peer)
        for name in spec["scenes"]:
            entry = {}
            result["scenes"][name] = entry
            try:
                scene, entry["build_s"] = _timed(build_scene, name, spec["quick"], spec.get("models"))
            except BenchmarkRefused as exc:
                entry["refused"] = str(exc)
                continue
            entry.update(scene_info(scene))

            geom = gl.upload(scene.triangles())
            geom_n = peer.upload(scene.triangles(), scene.corner_normals())
            try:
                sm, gb = render_shadow_map(scene), render_gbuffer(scene)
                entry["covered_pixels"] = int(gb.mask.sum())
                try:
                    entry["gate"] = agreement(scene, sm, gb, peer, gl, geom, geom_n)
                except BenchmarkRefused as exc:
                    entry["refused"] = str(exc)
                    continue
                del sm, gb
                entry["times"] = time_scene(scene, peer, gl, geom, geom_n, spec["repeats"], spec["warmup"])
            finally:
                geom.release()
                geom_n.release()
        if spec.get("sweep"):
            result["sweep"] = sweeps(peer, gl, spec["quick"])
        if spec.get("reference"):
            result["reference"] = reference_rays(spec["quick"])
        gl.release()
    result["maxrss_bytes"] = _maxrss_bytes()
    return result


def sweeps(peer, gl, quick: bool) -> dict:
    """Time against triangle count (light raster at SWEEP_MAP_SIDE^2) and against megapixels
    (light pass at R^2 = MP, camera G-buffer and PCF 5x5 kernel at 16:9 W x H = MP)."""

    repeats = QUICK_REPEATS if quick else SWEEP_REPEATS
    side = 256 if quick else SWEEP_MAP_SIDE
    view = look_at(np.array([3.0, 20.0, 4.0]), np.zeros(3), np.array([0.0, 1.0, 0.0]))
    proj = perspective(40.0, 1.0, 5.0, 40.0)
    by_tris = []
    for target in (QUICK_SWEEP_TRIANGLES if quick else SWEEP_TRIANGLES):
        tris = sphere_grid_triangles(target)
        geom = gl.upload(tris)
        rasterize(tris[:64], view, proj, side, side)  # JIT warm
        gl.light_pass(geom, view, proj, side).release()  # shader warm
        a, b = [], []
        for _ in range(repeats):
            a.append(_timed(rasterize, tris, view, proj, side, side)[1])
            t = {}
            gl.light_pass(geom, view, proj, side, timings=t).release()
            b.append(t["light_s"])
        geom.release()
        by_tris.append({"triangles": int(len(tris)), "map_side": side, "shadowlab_s": median(a),
                        "llvmpipe_s": median(b)})
        del tris
    by_res = []
    technique, params = TECHNIQUE_CASES["pcf5"]
    for mp in (QUICK_SWEEP_MEGAPIXELS if quick else SWEEP_MEGAPIXELS):
        w = int(round(math.sqrt(mp * MEGA * ASPECT)))
        h = int(round(w / ASPECT))
        r = int(round(math.sqrt(mp * MEGA)))
        scene = demo_scene(width=w, height=h, resolution=r)
        cam = scene.camera
        lview, lproj, res = _light_matrices(scene)
        geom = gl.upload(scene.triangles())
        geom_n = peer.upload(scene.triangles(), scene.corner_normals())
        rows = {k: ([], []) for k in ("light", "gbuffer", "pcf5_kernel")}
        for rnd in range(repeats + 1):  # round 0 warms up
            sm, t_light = _timed(render_shadow_map, scene)
            t = {}
            glsm = gl.light_pass(geom, lview, lproj, res, light=scene.light, timings=t)
            gl_light = t["light_s"]
            gb, t_gb = _timed(render_gbuffer, scene)
            t = {}
            peer.render_gbuffer(geom_n, None, cam.clip_from_world, w, h, timings=t)
            gl_gb = t["gpu_s"]
            _, t_pcf = _timed(visibility, gb, sm, technique, **params)
            t = {}
            gl.visibility_pass(geom, glsm, cam.view_from_world, cam.clip_from_view, w, h, technique, params,
                               light=scene.light, mode="deferred", timings=t)
            glsm.release()
            if rnd:
                for k, (x, y) in (("light", (t_light, gl_light)), ("gbuffer", (t_gb, gl_gb)),
                                  ("pcf5_kernel", (t_pcf, t["kernel_s"]))):
                    rows[k][0].append(x)
                    rows[k][1].append(y)
        geom.release()
        geom_n.release()
        by_res.append({"megapixels": mp, "width": w, "height": h, "map_side": r,
                       **{f"{k}_shadowlab_s": median(v[0]) for k, v in rows.items()},
                       **{f"{k}_llvmpipe_s": median(v[1]) for k, v in rows.items()}})
    return {"threads": SWEEP_THREADS, "repeats": repeats, "by_triangles": by_tris, "by_resolution": by_res}


def reference_rays(quick: bool) -> dict:
    """Rays per second of the ray-traced reference on the small scene (hard and 4 samples)."""

    scene = build_scene("small", quick)
    gb = render_gbuffer(scene)
    out = {"width": scene.camera.width, "height": scene.camera.height}
    for samples in (1, 4):
        stats = {}
        reference_visibility(scene, gb, samples=samples, stats=stats)
        out[f"samples_{samples}"] = {k: float(v) for k, v in stats.items()}
    return out


# ---------------------------------------------------------------------------------------
# Memory and first-call subprocesses


def memory_worker(spec: dict) -> dict:
    """Peak RSS of shadowlab alone rendering one scene (light, G-buffer, PCF, PCSS)."""

    scene = build_scene(spec["scene"], spec["quick"], spec.get("models"))
    scene.triangles()
    baseline = _rss_bytes()
    sm = render_shadow_map(scene)
    gb = render_gbuffer(scene)
    for technique, params in TECHNIQUE_CASES.values():
        visibility(gb, sm, technique, **params)
    cam = scene.camera
    return {"scene": spec["scene"], "baseline_rss_bytes": baseline, "peak_rss_bytes": _maxrss_bytes(),
            "buffers_estimate_bytes": scene_memory_bytes(cam.width, cam.height, scene.light.resolution,
                                                         scene.light.faces)}


_FIRST_CALL_SCRIPT = r"""
import json, sys, time
t0 = time.perf_counter()
import shadowlab
from shadowlab.demo import demo_scene
from shadowlab.pipeline import render
t1 = time.perf_counter()
kw = json.loads(sys.argv[1])
scene = demo_scene(**kw)
t2 = time.perf_counter()
render(scene, "hard")
t3 = time.perf_counter()
render(scene, "hard")
t4 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "scene_s": t2 - t1, "first_render_s": t3 - t2, "second_render_s": t4 - t3}))
"""


def first_call(quick: bool) -> dict:
    """First render of the demo scene in fresh processes: cold (empty NUMBA_CACHE_DIR,
    every kernel compiled) and warm (the same cache dir, now populated)."""
    kw = {"width": 160, "height": 90, "resolution": 256} if quick else {}
    out = {"scene": "demo " + ("160x90, 256^2" if quick else "1280x720, 2048^2")}
    with tempfile.TemporaryDirectory(prefix="shadowlab-numba-cache-") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for label in ("cold", "warm"):
            t0 = time.perf_counter()
            proc = subprocess.run([sys.executable, "-c", _FIRST_CALL_SCRIPT, json.dumps(kw)], env=env,
                                  capture_output=True, text=True, check=True)
            wall = time.perf_counter() - t0
            data = json.loads(proc.stdout.strip().splitlines()[-1])
            data["process_wall_s"] = wall
            out[label] = data
    return out


def _run_subprocess(kind: str, spec: dict, env_extra: dict | None = None) -> dict:
    """Run ``python -m shadowlab.peers.bench --_worker KIND SPEC`` and return its JSON result."""
    with tempfile.TemporaryDirectory(prefix="shadowlab-bench-") as tmp:
        spec_path = Path(tmp) / "spec.json"
        out_path = Path(tmp) / "result.json"
        spec_path.write_text(json.dumps(dict(spec, out=str(out_path))))
        env = dict(os.environ, **(env_extra or {}))
        proc = subprocess.run([sys.executable, "-m", "shadowlab.peers.bench", "--_worker", kind, str(spec_path)],
                              env=env, capture_output=True, text=True)
        if proc.returncode != 0 or not out_path.is_file():
            raise ShadowlabError(f"benchmark {kind} subprocess failed (exit {proc.returncode}):\n"
                                 + proc.stderr[-4000:])
        return json.loads(out_path.read_text())


# ---------------------------------------------------------------------------------------
# Report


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
        for name, entry in run["scenes"].items():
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
    fc = results.get("first_call")
    if fc:
        summary["first_render_warm_s"] = fc["warm"]["first_render_s"]
        summary["first_render_target_met"] = fc["warm"]["first_render_s"] < FIRST_RENDER_TARGET_S
    return summary


ITEM_LABELS = {
    "light": "light pass", "light_raster": "light raster (rasterize only; GL: light pass)", "gbuffer": "camera G-buffer",
    "hard:kernel": "hard (kernel)", "bias:kernel": "bias (kernel)", "pcf5:kernel": "PCF 5x5 (kernel)",
    "pcss:kernel": "PCSS 32+64 (kernel)", "hard:camera": "camera + hard", "bias:camera": "camera + bias",
    "pcf5:camera": "camera + PCF 5x5", "pcss:camera": "camera + PCSS 32+64",
}


def _ms(s):
    return "-" if s is None or (isinstance(s, float) and math.isnan(s)) else f"{1e3 * s:.1f}"


def _ratio(r):
    return "-" if r is None else f"{r:.2f}"


def markdown(results: dict, summary: dict) -> str:
    m = results["machine"]
    lines = [f"# shadowlab vs Mesa llvmpipe", "",
             f"Measured {results['date']} on {m['cpu']} ({m['cores']} cores), {m['platform']}; "
             f"GL: {results.get('renderer', '?')}; Python {m['python']}, NumPy {m['numpy']}, Numba {m['numba']}.",
             f"Medians of {results['repeats']} interleaved rounds (A B A B) after {results['warmup']} warm-up "
             f"round(s); times in ms; ratio = shadowlab / llvmpipe (< 1: shadowlab faster). The machine was shared "
             f"with other jobs, so times are noisy.", ""]
    threads = [str(t) for t in results["threads"]]
    for name, s in summary["scenes"].items():
        head = (f"## {name}: {s.get('triangles') or 0:,} triangles, {s.get('width')}x{s.get('height')}, "
                f"{s.get('resolution')}^2 map ({s.get('light')})")
        lines += [head, ""]
        if s.get("refused"):
            lines += [f"Refused: {s['refused']}", ""]
            continue
        gate = s.get("gate") or {}
        if gate:
            lines.append("Correctness gate (passed): light coverage diff {:.4%}, depth > {} on {:.4%}; camera "
                         "coverage diff {:.4%}, depth > {} on {:.4%}; visibility differs: hard {:.4%}, PCF {:.4%}."
                         .format(gate["light"]["coverage_diff"], GATE_DEPTH_TOL, gate["light"]["depth_outliers"],
                                 gate["camera"]["coverage_diff"], GATE_DEPTH_TOL, gate["camera"]["depth_outliers"],
                                 gate["visibility_hard"]["differing_fraction"],
                                 gate["visibility_pcf5"]["differing_fraction"]))
            lines.append("")
        cols = " | ".join(f"shadowlab {t}t | llvmpipe {t}t | ratio {t}t" for t in threads)
        lines += [f"| pass / technique | {cols} | target |", "|---" * (2 + 3 * len(threads)) + "|"]
        for item, label in ITEM_LABELS.items():
            row = s.get("rows", {}).get(item)
            if not row:
                continue
            cells = []
            for t in threads:
                r = row.get(t) or row.get(int(t)) or {}
                cells += [_ms(r.get("shadowlab_s")), _ms(r.get("llvmpipe_s")) if r.get("ratio") else "-",
                          _ratio(r.get("ratio"))]
            bound = TARGETS.get((name, item))
            lines.append(f"| {label} | " + " | ".join(cells) + f" | {'<= ' + str(bound) if bound else ''} |")
        lines.append("")
        tp = s.get("throughput", {})
        if tp:
            lines += ["| throughput | " + " | ".join(f"{t} thread(s)" for t in threads) + " |",
                      "|---" * (1 + len(threads)) + "|"]

            def row(label, fn):
                vals = []
                for t in threads:
                    x = tp.get(t) or tp.get(int(t))
                    vals.append(fn(x) if x else "-")
                lines.append(f"| {label} | " + " | ".join(vals) + " |")

            row("light raster, Mtriangles/s", lambda x: f"{x['light_raster_triangles_per_s'] / MEGA:.2f}")
            row("light raster, Mtexels/s", lambda x: f"{x['light_raster_texels_per_s'] / MEGA:.1f}")
            row("G-buffer, Mpixels/s", lambda x: f"{x['gbuffer_pixels_per_s'] / MEGA:.1f}")
            for label in TECHNIQUE_CASES:
                row(f"{label}: ns/pixel shadowlab (llvmpipe)",
                    lambda x, label=label: f"{x['ns_per_pixel'][label]:.0f} ({x['llvmpipe_ns_per_pixel'][label]:.0f})")
            lines.append("")
    if summary["targets"]:
        lines += ["## Targets", "", "| scene | item | threads | ratio | target | met | x over target |",
                  "|---|---|---|---|---|---|---|"]
        for t in summary["targets"]:
            lines.append(f"| {t['scene']} | {ITEM_LABELS[t['item']]} | {t['threads']} | {t['ratio']:.2f} | "
                         f"<= {t['target']} | {'yes' if t['met'] else 'no'} | {t['factor_to_target']:.2f} |")
        lines.append("")
    fc = results.get("first_call")
    if fc:
        lines += ["## First render in a fresh process", "", f"Scene: {fc['scene']}, technique hard.", "",
                  "| cache | import | first render | second render | process wall |", "|---|---|---|---|---|"]
        for label in ("cold", "warm"):
            d = fc[label]
            lines.append(f"| {label} | {d['import_s']:.2f} s | {d['first_render_s']:.2f} s | "
                         f"{d['second_render_s']:.2f} s | {d['process_wall_s']:.2f} s |")
        lines += ["", f"Target: first render with a warm cache < {FIRST_RENDER_TARGET_S} s: "
                  f"{'met' if summary.get('first_render_target_met') else 'missed'}.", ""]
    ref = results.get("reference")
    if ref:
        lines += ["## Reference ray tracing", "", f"Small scene, {ref['width']}x{ref['height']}.", "",
                  "| samples | rays | trace s | Mrays/s |", "|---|---|---|---|"]
        for k in ("samples_1", "samples_4"):
            d = ref[k]
            lines.append(f"| {k.split('_')[1]} | {int(d['rays']):,} | {d['trace_seconds']:.2f} | "
                         f"{d['rays_per_second'] / MEGA:.2f} |")
        lines.append("")
    mem = results.get("memory")
    if mem:
        lines += ["## Peak memory", "", "shadowlab alone (subprocess per scene: light, G-buffer, hard, bias, PCF, "
                  "PCSS; ru_maxrss) and the whole benchmark worker (both renderers, all scenes).", "",
                  "| scene | baseline RSS | peak RSS | buffers estimate |", "|---|---|---|---|"]
        for d in mem:
            lines.append(f"| {d['scene']} | {d['baseline_rss_bytes'] / 2**20:.0f} MiB | "
                         f"{d['peak_rss_bytes'] / 2**20:.0f} MiB | {d['buffers_estimate_bytes'] / 2**20:.0f} MiB |")
        for t, run in results["runs"].items():
            lines.append(f"| worker, {t} thread(s), all scenes + GL | | {run['maxrss_bytes'] / 2**20:.0f} MiB | |")
        lines.append("")
    sw = results.get("sweep")
    if sw:
        lines += [f"## Scaling ({sw['threads']} threads, medians of {sw['repeats']})", "",
                  "Light raster (shadowlab `rasterize`, llvmpipe light pass) at "
                  f"{sw['by_triangles'][0]['map_side']}^2 against triangle count:", "",
                  "| triangles | shadowlab ms | llvmpipe ms | ratio | shadowlab Mtri/s |", "|---|---|---|---|---|"]
        for d in sw["by_triangles"]:
            lines.append(f"| {d['triangles']:,} | {_ms(d['shadowlab_s'])} | {_ms(d['llvmpipe_s'])} | "
                         f"{d['shadowlab_s'] / d['llvmpipe_s']:.2f} | {d['triangles'] / d['shadowlab_s'] / MEGA:.2f} |")
        lines += ["", "Demo scene against resolution (camera W x H = map R^2 = megapixels):", "",
                  "| MP | image | map | light sl / gl ms | G-buffer sl / gl ms | PCF 5x5 kernel sl / gl ms |",
                  "|---|---|---|---|---|---|"]
        for d in sw["by_resolution"]:
            lines.append(f"| {d['megapixels']} | {d['width']}x{d['height']} | {d['map_side']}^2 | "
                         f"{_ms(d['light_shadowlab_s'])} / {_ms(d['light_llvmpipe_s'])} | "
                         f"{_ms(d['gbuffer_shadowlab_s'])} / {_ms(d['gbuffer_llvmpipe_s'])} | "
                         f"{_ms(d['pcf5_kernel_shadowlab_s'])} / {_ms(d['pcf5_kernel_llvmpipe_s'])} |")
        lines += ["", "![scaling](scaling.png)", ""]
    return "\n".join(lines)


def plot_scaling(sweep: dict, path: Path) -> None:
    """Log-log plots of time against triangle count and against megapixels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker  # noqa: F401  (NullFormatter)

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    t = sweep["by_triangles"]
    x = [d["triangles"] for d in t]
    ax1.loglog(x, [d["shadowlab_s"] * 1e3 for d in t], "o-", color="C0", label="shadowlab rasterize")
    ax1.loglog(x, [d["llvmpipe_s"] * 1e3 for d in t], "o--", color="C0", mfc="none", label="llvmpipe light pass")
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
    fig.savefig(path, dpi=110)
    plt.close(fig)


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
    print(f"  targets met: {len(met)} of {len(summary['targets'])}")
    if "first_render_warm_s" in summary:
        print(f"  first render, warm cache: {summary['first_render_warm_s']:.2f} s "
              f"(target < {FIRST_RENDER_TARGET_S} s)")


# ---------------------------------------------------------------------------------------
# Driver


def run(out_dir, quick: bool = False, scenes=SCENE_NAMES, threads=THREAD_COUNTS, repeats=None,
        warmup: int = WARMUP_ROUNDS, sweep: bool = True, first: bool = True, memory: bool = True,
        reference: bool = True, models=None, log=print) -> dict:
    """Run the whole benchmark; writes results.json, results.md (and scaling.png) into ``out_dir``."""

    out = prepare_out_dir(out_dir)
    repeats = repeats if repeats is not None else (QUICK_REPEATS if quick else REPEATS)
    results = {"date": time.strftime("%Y-%m-%d %H:%M"), "quick": quick, "repeats": repeats, "warmup": warmup,
               "threads": list(threads), "machine": machine_info(), "runs": {}}
    t_start = time.perf_counter()
    for n in threads:
        log(f"[bench] scenes at {n} thread(s) ...")
        spec = {"threads": n, "scenes": list(scenes), "quick": quick, "repeats": repeats, "warmup": warmup,
                "models": str(models) if models else None,
                "sweep": sweep and n == max(threads), "reference": reference and n == max(threads)}
        run_result = _run_subprocess("time", spec, {"LP_NUM_THREADS": str(n)})
        results["runs"][str(n)] = run_result
        results["renderer"] = run_result.get("renderer")
        if "sweep" in run_result:
            results["sweep"] = run_result.pop("sweep")
        if "reference" in run_result:
            results["reference"] = run_result.pop("reference")
    if memory:
        log("[bench] peak memory ...")
        results["memory"] = []
        for name in scenes:
            try:
                results["memory"].append(_run_subprocess("memory", {"scene": name, "quick": quick,
                                                                    "models": str(models) if models else None}))
            except ShadowlabError as exc:
                log(f"[bench] memory of {name} skipped: {str(exc).splitlines()[0]}")
    if first:
        log("[bench] first call (cold and warm Numba cache) ...")
        results["first_call"] = first_call(quick)
    results["elapsed_s"] = time.perf_counter() - t_start
    summary = summarize(results)
    results["summary"] = summary
    save_json(out / "results.json", results)
    (out / "results.md").write_text(markdown(results, summary) + "\n")
    if results.get("sweep"):
        plot_scaling(results["sweep"], out / "scaling.png")
    print_summary(summary, out)
    return results


def write_report(out_dir) -> dict:
    """Rewrite results.md, scaling.png and the summary of an existing results.json."""

    out = Path(out_dir)
    try:
        results = json.loads((out / "results.json").read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ShadowlabError(f"cannot read {out / 'results.json'}: {exc}") from None
    summary = summarize(results)
    results["summary"] = summary
    save_json(out / "results.json", results)
    (out / "results.md").write_text(markdown(results, summary) + "\n")
    if results.get("sweep"):
        plot_scaling(results["sweep"], out / "scaling.png")
    print_summary(summary, out)
    return results


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", "-o", default="bench-results", help="output folder (default: bench-results)")
    p.add_argument("--quick", action="store_true", help="tiny scenes and sweeps, 1 round (for tests)")
    p.add_argument("--scenes", default=",".join(SCENE_NAMES), help=f"comma-separated ({','.join(SCENE_NAMES)})")
    p.add_argument("--threads", default=",".join(map(str, THREAD_COUNTS)), help="comma-separated thread counts")
    p.add_argument("--repeats", type=int, help=f"timed rounds (default {REPEATS}, quick {QUICK_REPEATS})")
    p.add_argument("--warmup", type=int, default=WARMUP_ROUNDS, help="untimed warm-up rounds")
    p.add_argument("--report-only", action="store_true", help="only rewrite results.md/scaling.png from "
                   "the results.json in --out (no measurements)")
    p.add_argument("--models", help="folder with stanford-bunny.obj (default ../shared/models)")
    for flag, what in (("sweep", "scaling sweeps"), ("first-call", "first-call timing"),
                       ("memory", "peak-memory subprocesses"), ("reference", "reference rays/s")):
        p.add_argument(f"--no-{flag}", action="store_true", help=f"skip the {what}")


def run_from_args(args) -> int:
    if args.report_only:
        write_report(args.out)
        return 0
    scenes = [s for s in args.scenes.split(",") if s]
    for s in scenes:
        if s not in SCENE_NAMES:
            raise ShadowlabError(f"unknown scene {s!r}; choose from {', '.join(SCENE_NAMES)}")
    try:
        threads = [int(t) for t in args.threads.split(",") if t]
    except ValueError:
        raise ShadowlabError(f"--threads must be comma-separated integers, got {args.threads!r}") from None
    if not threads or any(t < 1 or t > (os.cpu_count() or 1) for t in threads):
        raise ShadowlabError(f"--threads must be in [1, {os.cpu_count()}], got {args.threads!r}")
    if args.repeats is not None and args.repeats < 1:
        raise ShadowlabError("--repeats must be >= 1")
    run(args.out, quick=args.quick, scenes=scenes, threads=threads, repeats=args.repeats, warmup=args.warmup,
        sweep=not args.no_sweep, first=not args.no_first_call, memory=not args.no_memory,
        reference=not args.no_reference, models=args.models)
    return 0


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--_worker"]:
        kind, spec_path = argv[1], argv[2]
        spec = json.loads(Path(spec_path).read_text())
        result = worker(spec) if kind == "time" else memory_worker(spec)
        Path(spec["out"]).write_text(json.dumps(result))
        return 0
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description="shadowlab vs llvmpipe benchmarks")
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run_from_args(args)
    except ShadowlabError as exc:
        print(f"shadowlab bench: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
