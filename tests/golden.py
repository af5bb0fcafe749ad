"""Digests of every buffer and visibility on the example scenes: the bit-identity contract.

``python tests/golden.py`` rewrites tests/data/golden_digests.json from the current code;
tests/test_golden.py recomputes the digests and compares. Only the public API is used, so
the same script serves before and after a refactor of the package's layout.
"""
from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np

import shadowlab as sl

ROOT = Path(__file__).resolve().parents[1]
DIGESTS = Path(__file__).resolve().parent / "data" / "golden_digests.json"

SHADOW_MAP_FIELDS = ("depth", "second_depth", "linear_depth", "triangle_id")
GBUFFER_FIELDS = ("position", "normal", "geometric_normal", "albedo", "depth", "linear_depth", "triangle_id",
                  "mesh_id", "mask")
# Technique settings beyond the defaults: every kernel branch the techniques have.
TECHNIQUE_CASES = (
    ("hard", {}), ("bias", {}), ("bias", {"slope_mode": "tan", "normal_offset": 1.0}),
    ("second_depth", {}), ("second_depth", {"variant": "second"}),
    ("pcf", {}), ("pcf", {"size": 5, "receiver_plane": False}), ("pcf", {"kernel": "poisson", "samples": 12}),
    ("pcf", {"kernel": "vogel", "samples": 16, "radius": 2.5}), ("pcf", {"kernel": "bilinear"}),
    ("pcss", {}), ("pcss", {"blocker_samples": 32, "filter_samples": 64}), ("pcss", {"search": "fixed"}),
    # The defaults before issue 15 made them 32 + 100: the same digests as "pcss" had then.
    ("pcss", {"blocker_samples": 16, "filter_samples": 16}),
    ("pcss", {"search": "fixed", "blocker_samples": 16, "filter_samples": 16}),
    ("vsm", {}), ("vsm", {"filter": "gaussian", "blur": 7}), ("esm", {}),
)


def digest(array) -> str:
    a = np.ascontiguousarray(array)
    h = hashlib.sha256()
    h.update(f"{a.dtype.str}{a.shape}".encode())
    h.update(a.tobytes())
    return h.hexdigest()[:24]


def golden_scenes() -> dict:
    """name -> Scene: the example files at reduced size, and a point-light variant of the demo."""
    scenes = {}
    for name in ("demo", "grazing", "bunny"):
        path = ROOT / "examples" / f"{name}.json"
        doc = json.loads(path.read_text())
        doc["camera"].update(width=320, height=180)
        doc["light"]["resolution"] = 512
        scenes[name] = sl.scene_from_dict(doc, source=str(path), base_dir=path.parent)
    doc = json.loads((ROOT / "examples" / "demo.json").read_text())
    doc["camera"].update(width=240, height=135)
    doc["light"] = {"type": "point", "position": [-2.0, 4.0, 2.0], "near": 0.2, "far": 30, "resolution": 256,
                    "size": 0.4}
    scenes["demo_point"] = sl.scene_from_dict(doc, source="demo_point", base_dir=ROOT / "examples")
    return scenes


def compute_digests() -> dict:
    out = {}
    for name, scene in golden_scenes().items():
        sm = sl.render_shadow_map(scene)
        gb = sl.render_gbuffer(scene)
        entry = {f"shadow_map.{f}": digest(getattr(sm, f)) for f in SHADOW_MAP_FIELDS}
        entry.update({f"gbuffer.{f}": digest(getattr(gb, f)) for f in GBUFFER_FIELDS})
        for technique, params in TECHNIQUE_CASES:
            key = technique + "".join(f",{k}={v}" for k, v in sorted(params.items()))
            entry[f"visibility.{key}"] = digest(sl.visibility(gb, sm, technique, **params))
        entry["shade.hard"] = digest(sl.shade(scene, gb, sl.visibility(gb, sm, "hard")))
        if name in ("demo", "demo_point"):
            entry["reference.hard"] = digest(sl.reference_visibility(scene, gb, samples=1))
            entry["reference.soft16"] = digest(sl.reference_visibility(scene, gb, samples=16, seed=3))
        out[name] = entry
    return out


if __name__ == "__main__":
    DIGESTS.parent.mkdir(parents=True, exist_ok=True)
    DIGESTS.write_text(json.dumps(compute_digests(), indent=1, sort_keys=True) + "\n")
    print(f"wrote {DIGESTS}", file=sys.stderr)
