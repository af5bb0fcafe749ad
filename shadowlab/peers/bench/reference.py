"""The benchmark's "reference" item: shadowlab's ray-traced reference against Embree alone.

For each scene of REFERENCE_SCENES (the demo scene and the 1M-triangle sphere grid, both
640x360) and each of REFERENCE_SAMPLES (hard: 1 ray per pixel; soft: 256 samples of the
area light), one round times

* A: :func:`shadowlab.measure.reference.reference_visibility` end to end (wall clock of
  the call with a prebuilt caster: G-buffer read, ray generation, tracing, reduction),
  and its own time inside Embree (``stats["trace_seconds"]``);
* B: the independent peer :class:`shadowlab.peers.embree_tracer.EmbreeTracer` on the
  same G-buffer: its ``embree_seconds`` are the wall time of its embreex calls alone
  (RAYS_PER_CALL rays per call, one call per thread), i.e. what Embree needs to trace
  the rays.

A hard row's round is the median of HARD_INNER calls of each (a call takes milliseconds).

Before any timing both visibilities must be equal bit for bit (the peer samples by the
same specification, so the rays are the same); otherwise the row is refused. Rows report
rays/s end to end and inside Embree, and ``ratio`` = the median over rounds of
A's wall time / B's Embree time, against REFERENCE_TARGET.
"""
from __future__ import annotations

import time

import numpy as np

from ...core.buffers import render_gbuffer
from ...core.scene import scene_from_dict
from ...demo import demo_scene_dict
from ...measure.raytrace import RayCaster
from ...measure.reference import RAY_OFFSET_REL, reference_visibility
from ..embree_tracer import EmbreeTracer
from .scenes import scene_dict

REFERENCE_SCENES = ("small", "heavy")
REFERENCE_SIZE, QUICK_REFERENCE_SIZE = (640, 360), (160, 90)
REFERENCE_SAMPLES, QUICK_REFERENCE_SAMPLES = (1, 256), (1, 16)
#: shadowlab's end-to-end time / Embree's time on the same rays (issue 16).
REFERENCE_TARGET = 1.3
#: A hard row's round is the median of this many calls (each takes milliseconds).
HARD_INNER = 9
MEGA = 1e6


def reference_scene(name: str, quick: bool = False):
    """The reference benchmark's scene: 'small' (the demo) or 'heavy' (1M triangles), 640x360."""
    w, h = QUICK_REFERENCE_SIZE if quick else REFERENCE_SIZE
    doc = demo_scene_dict(width=w, height=h, resolution=256) if name == "small" else scene_dict(name, quick)
    doc["camera"].update(width=w, height=h)
    doc["light"]["resolution"] = 256  # the reference does not use the map
    return scene_from_dict(doc, source=f"<bench-reference:{name}>")


def peer_light(scene) -> dict:
    """The scene's light as the Embree peer takes it (world-space vectors and size)."""
    light = scene.light
    out = {"type": light.type, "position": np.asarray(light.position, dtype=np.float64),
           "size": float(getattr(light, "size", 0.0) or 0.0)}
    if light.type in ("spot", "directional"):
        out.update(zip(("right", "up", "forward"), (np.asarray(v, dtype=np.float64) for v in light.basis())))
    return out


def reference_rows(quick: bool, threads: int, repeats: int, warmup: int, log=None) -> dict:
    """Every row of the reference item (runs inside a timing worker at ``threads`` threads)."""
    rows = []
    for name in REFERENCE_SCENES:
        scene = reference_scene(name, quick)
        gb = render_gbuffer(scene)
        tris = scene.triangles()
        t0 = time.perf_counter()
        caster = RayCaster(tris, threads=threads)
        build_s = time.perf_counter() - t0
        with EmbreeTracer(tris, threads=threads) as peer:
            rows += _scene_rows(name, scene, gb, tris, caster, peer, build_s, quick, threads, repeats, warmup, log)
    small_rows = [r for r in rows if r["scene"] == "small" and "shadowlab_s" in r]
    # The small scene's rows also under "samples_<N>" (the keys of earlier results.json files).
    legacy = {f"samples_{r['samples']}": {"rays": r["rays"], "seconds": float(np.median(r["shadowlab_s"])),
                                          "trace_seconds": float(np.median(r["shadowlab_embree_s"])),
                                          "rays_per_second": summarize_row(r)["shadowlab_embree_rays_per_s"]}
              for r in small_rows}
    return {"threads": threads, "repeats": repeats, "target": REFERENCE_TARGET, "rows": rows, **legacy}


def _scene_rows(name, scene, gb, tris, caster, peer, build_s, quick, threads, repeats, warmup, log) -> list:
    """The rows of one scene: the agreement check, then the interleaved A/B rounds."""
    rows = []
    light, offset = peer_light(scene), RAY_OFFSET_REL * scene.scale
    for samples in (QUICK_REFERENCE_SAMPLES if quick else REFERENCE_SAMPLES):
        row = {"scene": name, "triangles": int(len(tris)), "width": scene.camera.width,
               "height": scene.camera.height, "covered_pixels": int(gb.mask.sum()), "samples": samples,
               "threads": threads, "build_s": build_s, "peer_build_s": peer.build_seconds}
        rows.append(row)
        ref = reference_visibility(scene, gb, samples=samples, caster=caster)
        vis, _ = peer.visibility(gb.position, gb.geometric_normal, gb.mask, light, samples, 0, offset)
        differ = int((ref != vis).sum())
        row["agree"] = differ == 0
        if differ:
            row["refused"] = f"shadowlab and the Embree peer differ on {differ} pixels"
            continue
        times = {k: [] for k in ("shadowlab_s", "shadowlab_embree_s", "peer_s", "peer_embree_s")}
        inner = HARD_INNER if samples == 1 and not quick else 1
        for rnd in range(warmup + repeats):
            a, b = [], []
            for _ in range(inner):
                stats = {}
                t0 = time.perf_counter()
                reference_visibility(scene, gb, samples=samples, caster=caster, stats=stats)
                a.append((time.perf_counter() - t0, stats["trace_seconds"]))
            for _ in range(inner):
                _, pstats = peer.visibility(gb.position, gb.geometric_normal, gb.mask, light, samples, 0, offset)
                b.append((pstats["seconds"], pstats["embree_seconds"]))
            if rnd >= warmup:
                (wall, own), (peer_s, peer_embree) = np.median(a, axis=0), np.median(b, axis=0)
                for key, value in (("shadowlab_s", wall), ("shadowlab_embree_s", own), ("peer_s", peer_s),
                                   ("peer_embree_s", peer_embree)):
                    times[key].append(float(value))
        row.update(times, rays=stats["rays"], peer_rays=pstats["rays"], buffer_bytes=stats["buffer_bytes"])
        if log:
            log(f"[bench] reference {name} samples={samples}: {summarize_row(row)['ratio']:.2f}x Embree")
    return rows


def summarize_row(row: dict) -> dict:
    """Medians, rays/s (end to end and inside Embree, both sides) and the ratio of one row."""
    if "shadowlab_s" not in row:
        return {}
    med = {k: float(np.median(row[k])) for k in ("shadowlab_s", "shadowlab_embree_s", "peer_s", "peer_embree_s")}
    rays = row["rays"]
    ratio = float(np.median(np.asarray(row["shadowlab_s"]) / np.asarray(row["peer_embree_s"])))
    return {**med, "ratio": ratio, "met": ratio <= REFERENCE_TARGET,
            "shadowlab_rays_per_s": rays / med["shadowlab_s"],
            "shadowlab_embree_rays_per_s": rays / med["shadowlab_embree_s"],
            "peer_embree_rays_per_s": rays / med["peer_embree_s"]}


def reference_markdown(ref: dict) -> list:
    """Lines of results.md's reference section (also reads results.json of earlier runs)."""
    lines = ["## Reference ray tracing", ""]
    if "rows" not in ref:  # an earlier harness: the small scene, rays/s inside the trace only
        return lines + ["| samples | rays | trace s | Mrays/s |", "|---|---|---|---|"] + [
            f"| {k.split('_')[1]} | {int(v['rays']):,} | {v['trace_seconds']:.2f} | "
            f"{v['rays_per_second'] / MEGA:.2f} |" for k, v in ref.items() if k.startswith("samples_")] + [""]
    lines += [f"`reference_visibility` end to end (prebuilt BVH) against the Embree peer "
              f"(`shadowlab/peers/embree_tracer.py`) tracing the same rays, {ref['threads']} thread(s), medians "
              f"of {ref['repeats']} interleaved rounds; ratio = shadowlab wall / peer's time inside Embree "
              f"(target <= {ref['target']}).", "",
              "| scene | triangles | image | samples | rays | shadowlab ms | Mrays/s end to end | Mrays/s in Embree "
              "(shadowlab) | peer Embree ms | Mrays/s in Embree (peer) | ratio | met |",
              "|---" * 12 + "|"]
    for r in ref["rows"]:
        s = summarize_row(r)
        head = f"| {r['scene']} | {r['triangles']:,} | {r['width']}x{r['height']} | {r['samples']} |"
        if not s:
            lines.append(head + f" refused: {r.get('refused', '?')} |" + " |" * 7)
            continue
        lines.append(head + f" {r['rays']:,} | {1e3 * s['shadowlab_s']:.1f} | {s['shadowlab_rays_per_s'] / MEGA:.1f} | "
                     f"{s['shadowlab_embree_rays_per_s'] / MEGA:.1f} | {1e3 * s['peer_embree_s']:.1f} | "
                     f"{s['peer_embree_rays_per_s'] / MEGA:.1f} | {s['ratio']:.2f} | {'yes' if s['met'] else 'no'} |")
    mib = max((r.get("buffer_bytes", 0) for r in ref["rows"]), default=0) / 2 ** 20
    return lines + ["", f"Ray buffers: at most {mib:.0f} MiB (bounded by the chunk size, independent of samples "
                        "x pixels). Both visibilities agreed bit for bit on every row before it was timed.", ""]


def reference_summary_lines(ref: dict) -> list:
    """The stdout summary's reference lines."""
    out = []
    for r in ref.get("rows", []):
        s = summarize_row(r)
        label = f"  reference {r['scene']} {r['samples']} spp:"
        out.append(f"{label} REFUSED ({r.get('refused')})" if not s else
                   f"{label} {s['shadowlab_rays_per_s'] / MEGA:.1f} Mrays/s end to end, "
                   f"{s['ratio']:.2f}x Embree alone (target <= {REFERENCE_TARGET})")
    return out
