"""What is timed and how: the correctness gate, the interleaved A (shadowlab) / B
(llvmpipe) rounds of every pass and technique, and the scaling sweeps.

Every function here runs inside a worker process with one GL context
(:class:`~shadowlab.peers.llvmpipe_shadows.GLShadowRenderer` ``gl`` on its peer
``gl.peer``) and one scene geometry uploaded by :func:`upload_scene`.
"""
from __future__ import annotations

import math
import time

import numpy as np

from ...core.buffers import render_gbuffer, render_shadow_map
from ...core.raster import rasterize
from ...core.techniques import visibility
from ...demo import demo_scene
from ...vocab.errors import ShadowlabError
from ...vocab.transforms import look_at, perspective
from .scenes import sphere_grid_triangles

# Timed rounds per measurement (medians of these) and untimed warm-up rounds before them.
REPEATS = 5
WARMUP_ROUNDS = 1
QUICK_REPEATS = 1
SWEEP_REPEATS = 3

# Techniques measured: label -> (technique, parameters).
TECHNIQUE_CASES = {
    "hard": ("hard", {}),
    "bias": ("bias", {}),
    "pcf5": ("pcf", {"size": 5}),
    "pcss": ("pcss", {"blocker_samples": 32, "filter_samples": 64}),
}
# The optional maps of the "light_lean" item: GL's light pass writes depth and linear depth only.
LEAN_MAPS = ("linear_depth",)
# Techniques whose visibility the gate compares.
GATE_TECHNIQUES = ("hard", "pcf5")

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

# Scaling sweeps: triangle counts (light raster at SWEEP_MAP_SIDE^2) and megapixels.
SWEEP_TRIANGLES = (1_000, 4_000, 16_000, 64_000, 256_000, 1_000_000, 4_000_000)
SWEEP_MEGAPIXELS = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0)
SWEEP_MAP_SIDE = 2048
QUICK_SWEEP_TRIANGLES = (1_000, 4_000)
QUICK_SWEEP_MEGAPIXELS = (0.01, 0.02)
# Sweep thread count (the machine's two cores).
SWEEP_THREADS = 2
ASPECT = 16 / 9
MEGA = 1e6


class BenchmarkRefused(ShadowlabError):
    """The two renderers disagree on a scene: timing wrong output is refused."""


def median(values) -> float:
    return float(np.median(values)) if len(values) else float("nan")


def timed(fn, *args, **kwargs):
    """(fn(*args, **kwargs), wall seconds of the call)."""
    t0 = time.perf_counter()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - t0


def light_matrices(scene):
    """(view_from_world, clip_from_view, resolution) of the scene's one-face light."""
    light = scene.light
    return light.view_from_world[0], light.clip_from_view, light.resolution


def upload_scene(gl, scene):
    """The scene's triangles in GL: positions, corner normals (the peer's G-buffer) and flat
    face normals (the shadow renderer's camera passes), one handle for every GL pass."""
    return gl.upload(scene.triangles(), scene.corner_normals())


# ---------------------------------------------------------------------------------------
# Correctness gate


def agreement(scene, sm, gb, gl, geom) -> dict:
    """Both renderers' outputs for ``scene``: coverage, depth and visibility agreement.

    ``sm``, ``gb``: shadowlab's shadow map and G-buffer; ``geom``: :func:`upload_scene`.
    Returns the measured fractions; raises :class:`BenchmarkRefused` past the GATE_* bounds.
    """

    cam = scene.camera
    view, proj, res = light_matrices(scene)
    out = {}
    gl_depth = gl.render_shadow_map(geom, view, proj, res, light=scene.light)
    out["light"] = depth_agreement(sm.depth[0], gl_depth)
    g = gl.peer.render_gbuffer(geom, None, cam.clip_from_world, cam.width, cam.height)
    out["camera"] = depth_agreement(np.where(gb.mask, gb.depth, 1.0), np.where(g["mask"], g["depth"], 1.0),
                                    sl_mask=gb.mask, gl_mask=g["mask"])
    # Only pixels both renderers cover: coverage was judged above.
    both = gb.mask & g["mask"]
    for label in GATE_TECHNIQUES:
        technique, params = TECHNIQUE_CASES[label]
        ref = visibility(gb, sm, technique, **params)
        vis = gl.render_visibility(geom, cam.view_from_world, cam.clip_from_view, cam.width, cam.height,
                                   view, proj, res, technique, params, light=scene.light)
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
    for label in GATE_TECHNIQUES:
        frac = out[f"visibility_{label}"]["differing_fraction"]
        if frac > GATE_MAX_VIS_DIFF:
            problems.append(f"{label} visibility differs on {frac:.3%} > {GATE_MAX_VIS_DIFF:.3%}")
    out["passed"] = not problems
    if problems:
        raise BenchmarkRefused(f"{scene.source}: shadowlab and llvmpipe disagree, benchmark refused: "
                               + "; ".join(problems))
    return out


def depth_agreement(a, b, sl_mask=None, gl_mask=None) -> dict:
    """Coverage difference, depth outliers (> GATE_DEPTH_TOL) and max depth difference."""
    ca = a < 1.0 if sl_mask is None else sl_mask
    cb = b < 1.0 if gl_mask is None else gl_mask
    both = ca & cb
    diff = np.abs(a - b)[both]
    return {"coverage_diff": float((ca != cb).mean()),
            "depth_outliers": float((diff > GATE_DEPTH_TOL).mean()) if diff.size else 0.0,
            "depth_max_diff": float(diff.max()) if diff.size else 0.0}


# ---------------------------------------------------------------------------------------
# Interleaved rounds


def time_scene(scene, gl, geom, repeats: int, warmup: int) -> dict:
    """Interleaved A (shadowlab) / B (llvmpipe) timings of every pass and technique.

    Returns {item: {"shadowlab": [s...], "llvmpipe": [s...]}} with ``repeats`` values each,
    plus "light_raster" (shadowlab's ``rasterize`` alone, the light pass's kernel) and
    "light_lean" (``render_shadow_map`` making GL's two maps only, depth and linear depth, into
    the previous round's arrays: what GL's timed draw writes, without allocation).
    """

    cam = scene.camera
    view, proj, res = light_matrices(scene)
    tris = scene.triangles()
    items = ["light", "light_lean", "light_raster", "gbuffer"] + [f"{k}:{kind}" for k in TECHNIQUE_CASES
                                                                  for kind in ("kernel", "camera")]
    times = {k: {"shadowlab": [], "llvmpipe": []} for k in items}
    lean = None  # the light pass with GL's outputs only, rendered into the previous round's arrays
    for rnd in range(warmup + repeats):
        record = {k: {} for k in items}
        sm, record["light"]["shadowlab"] = timed(render_shadow_map, scene)
        t = {}
        glsm = gl.light_pass(geom, view, proj, res, light=scene.light, timings=t)
        record["light"]["llvmpipe"] = t["light_s"]
        lean, record["light_lean"]["shadowlab"] = timed(render_shadow_map, scene, maps=LEAN_MAPS, out=lean)
        record["light_lean"]["llvmpipe"] = t["light_s"]
        _, record["light_raster"]["shadowlab"] = timed(rasterize, tris, view, proj, res, res)
        # The kernel-to-kernel comparison: GL's light draw excludes allocation and clears too.
        record["light_raster"]["llvmpipe"] = t["light_s"]
        gb, record["gbuffer"]["shadowlab"] = timed(render_gbuffer, scene)
        t = {}
        gl.peer.render_gbuffer(geom, None, cam.clip_from_world, cam.width, cam.height, timings=t)
        record["gbuffer"]["llvmpipe"] = t["gpu_s"]
        try:
            for label, (technique, params) in TECHNIQUE_CASES.items():
                _, kernel = timed(visibility, gb, sm, technique, **params)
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
        if rnd >= warmup:
            for k in items:
                for who, value in record[k].items():
                    times[k][who].append(value)
    return times


# ---------------------------------------------------------------------------------------
# Scaling sweeps


def sweeps(gl, quick: bool) -> dict:
    """Time against triangle count (light raster at SWEEP_MAP_SIDE^2) and against megapixels
    (light pass at R^2 = MP, camera G-buffer and PCF 5x5 kernel at 16:9 W x H = MP)."""

    return {"threads": SWEEP_THREADS, "repeats": QUICK_REPEATS if quick else SWEEP_REPEATS,
            "by_triangles": sweep_triangles(gl, quick), "by_resolution": sweep_resolution(gl, quick)}


def sweep_triangles(gl, quick: bool) -> list:
    """Light raster (shadowlab ``rasterize``, llvmpipe light pass) against triangle count."""
    repeats = QUICK_REPEATS if quick else SWEEP_REPEATS
    side = 256 if quick else SWEEP_MAP_SIDE
    view = look_at(np.array([3.0, 20.0, 4.0]), np.zeros(3), np.array([0.0, 1.0, 0.0]))
    proj = perspective(40.0, 1.0, 5.0, 40.0)
    rows = []
    for target in (QUICK_SWEEP_TRIANGLES if quick else SWEEP_TRIANGLES):
        tris = sphere_grid_triangles(target)
        geom = gl.peer.upload(tris)  # the light pass reads positions only
        try:
            rasterize(tris[:64], view, proj, side, side)  # JIT warm
            gl.light_pass(geom, view, proj, side).release()  # shader warm
            a, b = [], []
            for _ in range(repeats):
                a.append(timed(rasterize, tris, view, proj, side, side)[1])
                t = {}
                gl.light_pass(geom, view, proj, side, timings=t).release()
                b.append(t["light_s"])
        finally:
            geom.release()
        rows.append({"triangles": int(len(tris)), "map_side": side, "shadowlab_s": median(a),
                     "llvmpipe_s": median(b)})
        del tris
    return rows


def sweep_resolution(gl, quick: bool) -> list:
    """Demo scene light pass, G-buffer and PCF 5x5 kernel against megapixels."""
    repeats = QUICK_REPEATS if quick else SWEEP_REPEATS
    technique, params = TECHNIQUE_CASES["pcf5"]
    out = []
    for mp in (QUICK_SWEEP_MEGAPIXELS if quick else SWEEP_MEGAPIXELS):
        w = int(round(math.sqrt(mp * MEGA * ASPECT)))
        h = int(round(w / ASPECT))
        r = int(round(math.sqrt(mp * MEGA)))
        scene = demo_scene(width=w, height=h, resolution=r)
        cam = scene.camera
        lview, lproj, res = light_matrices(scene)
        geom = upload_scene(gl, scene)
        rows = {k: ([], []) for k in ("light", "gbuffer", "pcf5_kernel")}
        try:
            for rnd in range(repeats + 1):  # round 0 warms up
                sm, t_light = timed(render_shadow_map, scene)
                t = {}
                glsm = gl.light_pass(geom, lview, lproj, res, light=scene.light, timings=t)
                gl_light = t["light_s"]
                gb, t_gb = timed(render_gbuffer, scene)
                t = {}
                gl.peer.render_gbuffer(geom, None, cam.clip_from_world, w, h, timings=t)
                gl_gb = t["gpu_s"]
                _, t_pcf = timed(visibility, gb, sm, technique, **params)
                t = {}
                try:
                    gl.visibility_pass(geom, glsm, cam.view_from_world, cam.clip_from_view, w, h, technique,
                                       params, light=scene.light, mode="deferred", timings=t)
                finally:
                    glsm.release()
                if rnd:
                    for k, (x, y) in (("light", (t_light, gl_light)), ("gbuffer", (t_gb, gl_gb)),
                                      ("pcf5_kernel", (t_pcf, t["kernel_s"]))):
                        rows[k][0].append(x)
                        rows[k][1].append(y)
        finally:
            geom.release()
        out.append({"megapixels": mp, "width": w, "height": h, "map_side": r,
                    **{f"{k}_shadowlab_s": median(v[0]) for k, v in rows.items()},
                    **{f"{k}_llvmpipe_s": median(v[1]) for k, v in rows.items()}})
    return out
