"""Cells of a sweep: scene variations, digests, and the tasks that run them.

A *cell* is one render of one technique setting on one scene variation, measured against
the ray-traced reference. :func:`make_plan` expands a :class:`~shadowlab.sweep.spec.Spec`
into

* :class:`Variation` s: the product of scene files x orbit views x light positions x light
  sizes x shadow-map resolutions (each ``None`` when the SPEC does not vary it);
* one :class:`GroupJob` per variation: render the shadow map and G-buffer once, then run
  every cell (technique setting) of the SPEC on them;
* one :class:`RefJob` per variation *without* its resolution: the hard and soft references
  depend on the camera and the light but not on the shadow map, so every resolution of a
  (scene, view, light position, light size) shares one reference.

Keys (hex SHA-256 prefixes) make the sweep resumable:

* cell key: scene digest of the variation (``Scene.digest``: geometry, camera, light incl.
  resolution, scene parameters), reference samples and seed, technique, every parameter
  (defaults filled in) and the shadowlab version;
* group key: the same without technique and parameters;
* reference key: the group key's inputs with the light's resolution and the scene
  parameters left out.
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..vocab.constants import __version__
from ..vocab.errors import ParameterError, ShadowlabError
from ..vocab.transforms import look_at_basis
from ..core.scene import load_scene

KEY_CHARS = 20


@dataclass(frozen=True)
class Variation:
    """The changes one variation makes to a scene; None = as in the scene file."""

    scene: int                      # index into the SPEC's scenes
    view: int = 0                   # orbit view index (0 without an orbit)
    eye: tuple | None = None        # camera eye of the orbit view
    light_position: tuple | None = None
    light_size: float | None = None
    resolution: int | None = None
    image: tuple | None = None

    def without_resolution(self) -> "Variation":
        return replace(self, resolution=None)


@dataclass(frozen=True)
class CellJob:
    key: str
    technique: str
    params: dict                    # every parameter, defaults filled in (what the technique gets)
    setting: str                    # canonical JSON of ``params`` (the setting's identity)
    is_default: bool                # ``params`` are the scene's defaults for the technique


@dataclass(frozen=True)
class RefJob:
    key: str
    scene: int
    variation: Variation
    samples: int
    seed: int


@dataclass(frozen=True)
class GroupJob:
    key: str
    ref_key: str
    scene: int
    variation: Variation
    columns: dict                   # the variation's table columns
    cells: tuple


@dataclass
class Plan:
    spec: object
    scenes: list                    # base Scene per SPEC scene (image override applied)
    refs: dict                      # {ref key: RefJob}
    groups: list = field(default_factory=list)
    group_keys: set = field(default_factory=set)

    @property
    def cells(self) -> int:
        return sum(len(g.cells) for g in self.groups)

    def cell_keys(self) -> set:
        return {c.key for g in self.groups for c in g.cells}

    def pending(self, done: set) -> "Plan":
        """The plan restricted to cells whose keys are not in ``done``."""
        groups = []
        for g in self.groups:
            cells = tuple(c for c in g.cells if c.key not in done)
            if cells:
                groups.append(replace(g, cells=cells))
        refs = {g.ref_key: self.refs[g.ref_key] for g in groups}
        return Plan(self.spec, self.scenes, refs, groups, {g.key for g in groups})


def digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:KEY_CHARS]


def apply_variation(scene, v: Variation):
    """``scene`` with the variation's camera, light and resolution (a new Scene; meshes shared)."""
    camera, light = scene.camera, scene.light
    if v.image is not None:
        camera = replace(camera, width=int(v.image[0]), height=int(v.image[1]))
    if v.eye is not None:
        camera = replace(camera, eye=np.array(v.eye, dtype=np.float64))
    if v.light_position is not None:
        light = replace(light, position=np.array(v.light_position, dtype=np.float64))
    if v.light_size is not None:
        field_name = "angular_size_deg" if light.type == "directional" else "size"
        light = replace(light, **{field_name: float(v.light_size)})
    if v.resolution is not None:
        light = replace(light, resolution=int(v.resolution))
    return replace(scene, camera=camera, light=light)


def _angles(camera):
    rel = np.asarray(camera.eye, dtype=np.float64) - np.asarray(camera.target, dtype=np.float64)
    dist = float(np.linalg.norm(rel))
    elevation = math.degrees(math.asin(max(-1.0, min(1.0, rel[1] / dist)))) if dist > 0 else 0.0
    return dist, math.degrees(math.atan2(rel[0], rel[2])), elevation


def orbit_views(orbit, camera) -> list:
    """[(azimuth_deg, elevation_deg, eye)] of an :class:`~shadowlab.sweep.spec.Orbit` around ``camera``.

    Azimuth about +Y from +Z towards +X; a full circle (the default, starting at the scene
    camera's azimuth) spaces the views 360/N apart, a narrower [lo, hi] puts them at lo..hi
    inclusive; elevation [lo, hi] rises linearly from the first view to the last (a spiral),
    default the scene camera's; distance default the scene camera's eye-target distance.
    """
    dist0, az0, el0 = _angles(camera)
    n = orbit.views
    lo, hi = orbit.azimuth_deg if orbit.azimuth_deg is not None else (az0, az0 + 360.0)
    if hi - lo >= 360.0:
        az = [lo + 360.0 * i / n for i in range(n)]
    else:
        az = [lo + (hi - lo) * i / (n - 1) if n > 1 else lo for i in range(n)]
    e_lo, e_hi = orbit.elevation_deg if orbit.elevation_deg is not None else (el0, el0)
    el = [e_lo + (e_hi - e_lo) * i / (n - 1) if n > 1 else e_lo for i in range(n)]
    dist = orbit.distance or dist0
    target = np.asarray(camera.target, dtype=np.float64)
    out = []
    for a, e in zip(az, el):
        ar, er = math.radians(a), math.radians(e)
        offset = np.array([math.cos(er) * math.sin(ar), math.sin(er), math.cos(er) * math.cos(ar)])
        out.append((a, e, tuple(float(x) for x in target + dist * offset)))
    return out


def _check_scene(scene, where):
    """Camera and light frames of a varied scene (what the scene loader checks for a file)."""
    try:
        look_at_basis(scene.camera.eye, scene.camera.target, scene.camera.up)
        if scene.light.type != "point":
            look_at_basis(scene.light.position, scene.light.target, scene.light.up)
    except ShadowlabError as exc:
        raise ParameterError(f"{where}: {exc}") from None
    if scene.light.type == "directional" and not scene.light.angular_size_deg < 90:
        raise ParameterError(f"{where}: light_size of a directional light is its angular size in degrees, "
                             f"must be < 90, got {scene.light.angular_size_deg:g}")


def variation_columns(spec, scene_index, scene, az, el) -> dict:
    lp = scene.light.position
    size = scene.light.angular_size_deg if scene.light.type == "directional" else scene.light.size
    return {"scene": spec.scene_labels[scene_index], "scene_digest": scene.digest,
            "azimuth_deg": float(az), "elevation_deg": float(el),
            "light_x": float(lp[0]), "light_y": float(lp[1]), "light_z": float(lp[2]),
            "light_size": float(size), "resolution": int(scene.light.resolution),
            "image_width": int(scene.camera.width), "image_height": int(scene.camera.height)}


def make_plan(spec) -> Plan:
    """Load the SPEC's scenes and expand every variation and cell (all checked before any render)."""
    scenes = []
    for path in spec.scenes:
        scene = load_scene(path)
        if spec.image is not None:
            scene = apply_variation(scene, Variation(0, image=spec.image))
        scenes.append(scene)
    plan = Plan(spec, scenes, {})
    for si, base in enumerate(scenes):
        if spec.orbit is not None:
            views = orbit_views(spec.orbit, base.camera)
        else:
            _, az, el = _angles(base.camera)
            views = [(az, el, None)]
        for view, (az, el, eye) in enumerate(views):
            for lp in spec.light_positions or (None,):
                for size in spec.light_sizes or (None,):
                    for res in spec.resolutions or (None,):
                        v = Variation(si, view, eye, lp, size, res)
                        _add_group(plan, spec, si, base, v, az, el)
    return plan


def _add_group(plan, spec, si, base, v, az, el):
    scene = apply_variation(base, v)
    where = (f"{spec.source}: scene {spec.scene_labels[si]} view {v.view}"
             + (f" light_position {list(v.light_position)}" if v.light_position else ""))
    _check_scene(scene, where)
    ref_scene = replace(apply_variation(base, v.without_resolution()), params={})
    ref_scene = replace(ref_scene, light=replace(ref_scene.light, resolution=1))
    ref_key = digest({"scene": ref_scene.digest, "samples": spec.samples, "seed": spec.seed, "version": __version__})
    plan.refs.setdefault(ref_key, RefJob(ref_key, si, v.without_resolution(), spec.samples, spec.seed))
    base_id = {"scene": scene.digest, "samples": spec.samples, "seed": spec.seed, "version": __version__}
    group_key = digest(base_id)
    if group_key in plan.group_keys:  # two variations that give the same scene (e.g. a repeated orbit view)
        return
    plan.group_keys.add(group_key)
    cells = {}
    for run in spec.runs:
        defaults = scene.technique_params(run.technique)
        for overrides in run.settings:
            params = scene.technique_params(run.technique, overrides)
            key = digest({**base_id, "technique": run.technique, "params": params})
            cells.setdefault(key, CellJob(key, run.technique, params, json.dumps(params, sort_keys=True),
                                          params == defaults))
    columns = {**variation_columns(spec, si, scene, az, el), "view": v.view, "reference_samples": spec.samples,
               "reference_seed": spec.seed}
    plan.groups.append(GroupJob(group_key, ref_key, si, v, columns, tuple(cells.values())))
