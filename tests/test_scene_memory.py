"""The render memory estimate matches the measured peak (issue 14, class 4).

``shadowlab.core.buffers.scene_memory_bytes`` is what ``check_memory`` compares with the
available memory before a render allocates anything. Each case renders a scene in a fresh
subprocess (both passes, the technique's visibility, shading and sRGB encoding: a whole
render but its file writing) and compares the estimate with the measured peak increase of the
resident set.

Why the resident set (``ru_maxrss``) and not tracemalloc: tracemalloc does see NumPy's
allocations (NumPy reports them with PyTraceMalloc_Track), but not the arrays Numba's runtime
allocates inside kernels (the rasterizer's binning, the PCSS row minima) nor the allocator's
own overhead; the resident set is what "available memory" is measured against and what the
out-of-memory killer sees. The peak is reset after the imports and a warm-up render (Linux
``/proc/self/clear_refs`` = 5, after releasing the recycled buffers of shadowlab.core.pool and
returning freed heap pages with ``malloc_trim``), so it
measures the render alone (read as VmHWM, which the reset clears; ``ru_maxrss`` does not);
the camera sees geometry in every pixel (the estimate counts the
G-buffer fully covered).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
TOLERANCE = 0.20

PROBE = r"""
import ctypes, gc, json, resource, sys
import shadowlab as sl
from shadowlab.core.buffers import scene_memory_bytes
from shadowlab.core.pool import release
from shadowlab.core.shading import to_srgb8

W, H, R, technique, kind, subdivisions = sys.argv[1:7]
W, H, R, subdivisions = int(W), int(H), int(R), int(subdivisions)
lights = {"spot": {"type": "spot", "position": [0.5, 6, 0.3], "target": [0, 0, 0], "fov_y_deg": 90, "size": 0.3},
          "point": {"type": "point", "position": [0.3, 3, 0.2], "size": 0.3},
          "directional": {"type": "directional", "position": [1, 6, 1], "target": [0, 0, 0], "half_extent": 6}}
doc = {"camera": {"eye": [0, 8, 0.01], "target": [0, 0, 0], "up": [0, 0, -1], "fov_y_deg": 60, "width": W,
                  "height": H},
       "light": dict(lights[kind], resolution=R),
       "meshes": [{"primitive": "plane", "size": 40}, {"primitive": "box"},
                  {"primitive": "icosphere", "subdivisions": subdivisions, "radius": 0.6,
                   "transform": {"translate": [1.5, 0.6, 1]}}]}


def render(scene):
    sm = sl.render_shadow_map(scene)
    gb = sl.render_gbuffer(scene)
    image = sl.shade(scene, gb, sl.visibility(gb, sm, technique))
    return gb, to_srgb8(image)


small = dict(doc, camera=dict(doc["camera"], width=8, height=8), light=dict(doc["light"], resolution=8))
render(sl.scene_from_dict(small))  # loads every kernel
scene = sl.scene_from_dict(doc)
scene.triangles(), scene.digest
gc.collect()
release()  # the warm-up's recycled buffers (shadowlab.core.pool), like the freed heap pages below
ctypes.CDLL("libc.so.6").malloc_trim(0)
open("/proc/self/clear_refs", "w").write("5")
base = int(open("/proc/self/statm").read().split()[1]) * resource.getpagesize()
gb, _ = render(scene)
# VmHWM, which clear_refs reset (getrusage's ru_maxrss keeps the process's all-time peak,
# e.g. from compiling kernels on an empty Numba cache).
hwm = [line for line in open("/proc/self/status") if line.startswith("VmHWM:")][0]
peak = int(hwm.split()[1]) * 1024 - base
estimate = scene_memory_bytes(W, H, R, scene.light.faces, len(scene.triangles()), technique)
print(json.dumps({"peak": peak, "estimate": estimate, "covered": float(gb.mask.mean()),
                  "triangles": len(scene.triangles())}))
"""

# (width, height, map resolution, technique, light, icosphere subdivisions)
CASES = [
    (1000, 1000, 1024, "hard", "spot", 2),
    (2000, 1500, 512, "pcf", "spot", 2),
    (600, 400, 2048, "vsm", "spot", 2),
    (400, 300, 2048, "esm", "directional", 2),
    (600, 400, 2048, "evsm2", "spot", 2),
    (600, 400, 2048, "evsm4", "spot", 2),
    (400, 300, 2048, "msm", "directional", 2),
    (800, 600, 768, "pcss", "point", 2),
    (300, 300, 256, "bias", "spot", 7),
]


def measure(case) -> dict:
    env = dict(os.environ, NUMBA_NUM_THREADS=os.environ.get("NUMBA_NUM_THREADS", "2"))
    proc = subprocess.run([sys.executable, "-c", PROBE, *map(str, case)], cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="measures /proc/self (Linux)")
@pytest.mark.parametrize("case", CASES, ids=["{}x{} {}^2 {} {} s{}".format(*c) for c in CASES])
def test_render_memory_estimate_is_within_20_percent_of_the_peak(case):
    m = measure(case)
    assert m["covered"] == 1.0, m
    assert abs(m["estimate"] - m["peak"]) <= TOLERANCE * m["peak"], \
        f"estimate {m['estimate'] / 2**20:.1f} MiB, measured peak {m['peak'] / 2**20:.1f} MiB"
