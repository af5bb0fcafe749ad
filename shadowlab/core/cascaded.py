"""Cascaded shadow maps: render one orthographic map per cascade, pick a cascade per pixel, blend.

A :class:`CascadedShadowMap` is ``count`` ordinary one-face directional :class:`ShadowMap` s,
one per slice of the camera's view frustum (geometry in :mod:`shadowlab.core.cascades`), with
the split distances. A technique runs on a cascaded map by running the single-map technique
on each cascade for the pixels that use it (:func:`cascade_visibility`): so every technique,
present or future, works on cascades, and a pixel's visibility *is* the single-map
technique's on its cascade. Inside a blend band the pixel is evaluated in both cascades and
the two visibilities are mixed linearly.

Filter widths: technique parameters in texels (PCF radius and box size, PCSS's fixed search
and clamps, the VSM/ESM prefilter width) are read in *cascade 0's* texels and converted into
each cascade's texels by the ratio of texel world sizes (``kernel_scale``), so a filter has
the same world width on both sides of a cascade boundary (odd integer sizes are rounded to
the nearest odd size, at least 1). ``normal_offset`` stays in each cascade's own texels: it
exists to cover that cascade's texel. VSM/ESM prefilter each cascade's own map.

May import: ``shadowlab.vocab`` and ``shadowlab.core`` (not the techniques: they call in here).
"""
from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np

from ..vocab.errors import ParameterError, SceneError
from ..vocab.params import TECHNIQUE_PARAMS
from .buffers import GBuffer, ShadowMap, check_memory, render_shadow_map
from .cascades import Cascades, far_distance, fit_slice, split_distances
from .scene import Light, Scene

#: Colours (linear RGB) of cascades 0..7 in the cascade picture; pixels without a cascade are black.
CASCADE_COLOURS = np.array([[0.9, 0.15, 0.1], [0.1, 0.7, 0.15], [0.1, 0.3, 0.95], [0.95, 0.8, 0.05],
                            [0.8, 0.1, 0.85], [0.05, 0.8, 0.85], [0.95, 0.5, 0.05], [0.5, 0.5, 0.5]])


class CascadeMatrices(NamedTuple):
    """Each cascade's light camera, for a directional light with cascades and a camera.

    view_from_world: (N, 4, 4) world -> light view; clip_from_view: (N, 4, 4) light view ->
    light clip (glOrtho); split_distances: (N + 1,) view distances bounding the cascades
    (camera near, inner splits, far end), world units along the camera's view axis;
    half_extent: (N,) half width of each box; texel_world: (N,) world width of one texel.
    """

    view_from_world: np.ndarray
    clip_from_view: np.ndarray
    split_distances: np.ndarray
    half_extent: np.ndarray
    texel_world: np.ndarray


def _cascades_of(light, cascades) -> Cascades:
    if not isinstance(light, Light) or light.type != "directional":
        raise ParameterError(f"cascades need a directional Light, got "
                             f"{light.type + ' light' if isinstance(light, Light) else type(light).__name__}")
    cascades = light.cascades if cascades is None else cascades
    if not isinstance(cascades, Cascades):
        raise ParameterError("the light has no cascades (set light.cascades or pass cascades=)")
    return cascades


def cascade_lights(light: Light, camera, cascades: Cascades | None = None) -> tuple[list, np.ndarray]:
    """(one plain directional :class:`Light` per cascade, (N + 1,) split distances).

    Each cascade's light keeps the light's axes, depth slab (near, far from its position along
    the view axis), resolution and angular size; its box is moved sideways (along the light's
    right and up axes) onto the fitted centre and sized to the fitted half width.
    ``cascades`` overrides ``light.cascades`` (e.g. with ``stabilize`` switched).
    """
    cascades = _cascades_of(light, cascades)
    splits = split_distances(cascades, camera.near, far_distance(cascades, camera))
    basis = light.basis()
    out = []
    for i in range(cascades.count):
        box = fit_slice(cascades, camera, basis, light.position, light.resolution, splits[i], splits[i + 1])
        shift = basis[0] * box.cx + basis[1] * box.cy
        out.append(Light(type="directional", position=np.asarray(light.position, dtype=np.float64) + shift,
                         target=np.asarray(light.target, dtype=np.float64) + shift, up=light.up,
                         half_extent=box.half_extent, near=light.near, far=light.far, resolution=light.resolution,
                         angular_size_deg=light.angular_size_deg, intensity=light.intensity))
    return out, splits


def cascade_matrices(light: Light, camera, stabilize: bool | None = None) -> CascadeMatrices:
    """Each cascade's light matrices and the split distances for ``light`` seen by ``camera``.

    ``stabilize`` overrides the light's ``cascades.stabilize`` (True needs the sphere fit), so a
    caller can compare stabilized and unstabilized cascades along a camera path.
    """
    cascades = _cascades_of(light, None)
    if stabilize is not None:
        cascades = Cascades(**{**dataclasses.asdict(cascades), "stabilize": bool(stabilize)})
    lights, splits = cascade_lights(light, camera, cascades)
    return CascadeMatrices(view_from_world=np.stack([lt.view_from_world[0] for lt in lights]),
                           clip_from_view=np.stack([lt.clip_from_view for lt in lights]),
                           split_distances=splits, half_extent=np.array([lt.half_extent for lt in lights]),
                           texel_world=np.array([2.0 * lt.half_extent / lt.resolution for lt in lights]))


@dataclass
class CascadedShadowMap:
    """The light pass of a directional light with cascades: one one-face ShadowMap per cascade.

    maps: the cascades' ShadowMaps (each (1, R, R), its own light_view and light_proj);
    split_distances: (N + 1,) view distances bounding the cascades (world units along the
    camera's view axis); select, blend: as in ``light.cascades``. The stacked properties
    (``depth`` (N, R, R), ``light_view`` (N, 4, 4), ``light_proj`` (N, 4, 4), ...) are what
    ``shadow_map.npz`` holds.
    """

    maps: tuple
    split_distances: np.ndarray
    select: str = "depth"
    blend: float = 0.0
    scene_digest: str | None = None

    def __post_init__(self):
        self.maps = tuple(self.maps)
        if not self.maps or any(not isinstance(m, ShadowMap) or m.light_type != "directional" or m.faces != 1
                                for m in self.maps):
            raise ParameterError("CascadedShadowMap.maps must be one-face directional ShadowMaps")
        if len({m.resolution for m in self.maps}) != 1:
            raise ParameterError("CascadedShadowMap.maps must share one resolution")
        s = np.asarray(self.split_distances, dtype=np.float64)
        if s.shape != (len(self.maps) + 1,) or not np.all(np.isfinite(s)) or not np.all(np.diff(s) > 0):
            raise ParameterError(f"CascadedShadowMap.split_distances must be {len(self.maps) + 1} increasing finite "
                                 f"distances, got {s.tolist()}")
        self.split_distances = s

    light_type = "directional"

    @property
    def count(self) -> int:
        return len(self.maps)

    faces = count

    @property
    def resolution(self) -> int:
        return self.maps[0].resolution

    @property
    def near(self) -> float:
        return self.maps[0].near

    @property
    def far(self) -> float:
        return self.maps[0].far

    @property
    def caster_faces(self) -> str:
        """Which faces every cascade's light pass drew (CASTER_FACES)."""
        return self.maps[0].caster_faces

    @property
    def depth_format(self) -> str:
        return self.maps[0].depth_format

    def _stack(self, name):
        return np.concatenate([getattr(m, name) for m in self.maps])

    @cached_property
    def depth(self) -> np.ndarray:
        return self._stack("depth")

    @cached_property
    def second_depth(self) -> np.ndarray:
        return self._stack("second_depth")

    @cached_property
    def linear_depth(self) -> np.ndarray:
        return self._stack("linear_depth")

    @cached_property
    def triangle_id(self) -> np.ndarray:
        return self._stack("triangle_id")

    @property
    def light_view(self) -> np.ndarray:
        """(N, 4, 4) view_from_world of each cascade."""
        return self._stack("light_view")

    @property
    def light_proj(self) -> np.ndarray:
        """(N, 4, 4) clip_from_view (glOrtho) of each cascade."""
        return np.stack([m.light_proj for m in self.maps])

    @property
    def texel_world_sizes(self) -> np.ndarray:
        """(N,) world width of one texel of each cascade."""
        return np.array([m.texel_world_size for m in self.maps])

    @property
    def kernel_scale(self) -> np.ndarray:
        """(N,) cascade 0's texel size over each cascade's: texels of cascade 0 -> texels of cascade i."""
        sizes = self.texel_world_sizes
        return sizes[0] / sizes

    def cascade_containing(self, point) -> int:
        """Index of the first cascade whose map contains world ``point`` (3,); the last if none."""
        p = np.asarray(point, dtype=np.float64).reshape(1, 3)
        for i, m in enumerate(self.maps):
            x, y, depth = _project(m, p)
            if abs(x[0]) <= 1.0 and abs(y[0]) <= 1.0 and 0.0 <= depth[0] <= 1.0:
                return i
        return self.count - 1

    @property
    def open_casters(self) -> tuple:
        names = []
        for m in self.maps:
            names += [n for n in m.open_casters if n not in names]
        return tuple(names)


def render_cascaded_shadow_map(scene: Scene, faces: str = "both") -> CascadedShadowMap:
    """Rasterize every cascade of the scene's directional light (see :func:`cascade_lights`);
    ``faces`` as in :func:`render_shadow_map` (an engine's culled light pass)."""
    if not isinstance(scene, Scene):
        raise ParameterError(f"render_cascaded_shadow_map expects a Scene, got {type(scene).__name__}")
    if scene.light.cascades is None:
        raise SceneError(f"{scene.source or 'scene'}: light.cascades is not set")
    cam, light = scene.camera, scene.light
    check_memory(cam.width, cam.height, light.resolution, light.cascades.count, len(scene.triangles()))
    lights, splits = cascade_lights(light, cam)
    digest = scene.digest  # computed before the copies, which then carry it (and the triangle soup)
    maps = []
    for lt in lights:
        view = copy.copy(scene)
        view.light = lt
        maps.append(render_shadow_map(view, faces=faces))
    return CascadedShadowMap(maps=tuple(maps), split_distances=splits, select=light.cascades.select,
                             blend=float(light.cascades.blend), scene_digest=digest)


def render_light(scene: Scene, faces: str = "both"):
    """The light pass of ``scene``: a :class:`CascadedShadowMap` when the light has cascades,
    else :func:`render_shadow_map`'s ShadowMap; ``faces``: which faces the pass draws (CASTER_FACES)."""
    if isinstance(scene, Scene) and scene.light.cascades is not None:
        return render_cascaded_shadow_map(scene, faces=faces)
    return render_shadow_map(scene, faces=faces)


class CascadeSelection(NamedTuple):
    """Per pixel (H, W): ``index`` int8 of the cascade used (-1: none covers the pixel, or
    background), ``next`` int8 of the cascade blended in (-1: none) and its ``weight``
    float32 in [0, 1) (0 outside blend bands)."""

    index: np.ndarray
    next: np.ndarray
    weight: np.ndarray


def _project(m: ShadowMap, position: np.ndarray):
    """(x_ndc, y_ndc, window depth) of world positions (..., 3) in a one-face directional map."""
    clip_from_world = np.asarray(m.light_proj, dtype=np.float64) @ np.asarray(m.light_view[0], dtype=np.float64)
    c = position @ clip_from_world[:3, :3].T + clip_from_world[:3, 3]
    return c[..., 0], c[..., 1], 0.5 * c[..., 2] + 0.5


def select_cascades(gb: GBuffer, csm: CascadedShadowMap) -> CascadeSelection:
    """The cascade of every pixel and its blend into the next (see :class:`CascadeSelection`).

    'depth': the cascade whose split range [s_i, s_i+1) holds the pixel's view distance
    (G-buffer linear depth; the last range includes its far end); the band is the last
    ``blend`` fraction of the range. 'projection': the first cascade whose map contains the
    surface point (NDC x, y in [-1, 1), window depth in [0, 1]); the band is where
    max(|x_ndc|, |y_ndc|) > 1 - blend, if the next cascade contains the point too.
    """
    mask = np.asarray(gb.mask, dtype=bool)
    n = csm.count
    index = np.full(mask.shape, -1, dtype=np.int8)
    weight = np.zeros(mask.shape, dtype=np.float32)
    blend = float(csm.blend)
    if csm.select == "depth":
        s = csm.split_distances
        d = np.asarray(gb.linear_depth, dtype=np.float64)
        covered = mask & (d >= s[0]) & (d <= s[-1])
        i = np.clip(np.searchsorted(s, np.where(covered, d, s[0]), side="right") - 1, 0, n - 1)
        index[covered] = i[covered]
        if blend > 0.0 and n > 1:
            lo, hi = s[i], s[np.minimum(i + 1, n)]
            start = hi - blend * (hi - lo)
            band = covered & (i < n - 1) & (d > start)
            weight[band] = ((d - start) / np.maximum(hi - start, 1e-300))[band]
    else:
        pos = np.asarray(gb.position, dtype=np.float64)
        reach = np.zeros(mask.shape)
        inside = []
        for k, m in enumerate(csm.maps):
            x, y, depth = _project(m, pos)
            r = m.resolution
            u, v = (x + 1.0) * 0.5 * r, (1.0 - y) * 0.5 * r
            ok = mask & (u >= 0) & (u < r) & (v >= 0) & (v < r) & (depth >= 0.0) & (depth <= 1.0)
            inside.append(ok)
            first = ok & (index < 0)
            index[first] = k
            reach[first] = np.maximum(np.abs(x), np.abs(y))[first]
        if blend > 0.0 and n > 1:
            nxt_inside = np.zeros(mask.shape, dtype=bool)
            for k in range(n - 1):
                nxt_inside |= (index == k) & inside[k + 1]
            band = nxt_inside & (reach > 1.0 - blend)
            weight[band] = ((reach - (1.0 - blend)) / blend)[band]
    weight = np.clip(weight, 0.0, np.float32(np.nextafter(np.float32(1.0), np.float32(0.0))))
    nxt = np.where(weight > 0.0, index + 1, -1).astype(np.int8)
    return CascadeSelection(index=index, next=nxt, weight=weight.astype(np.float32))


def cascade_params(technique: str, params: dict, scale: float) -> dict:
    """``params`` with the texel-unit filter widths converted from cascade 0's texels into a
    cascade's (``scale`` = cascade 0's texel size / the cascade's); ``normal_offset`` unchanged."""
    spec = TECHNIQUE_PARAMS[technique]
    out = dict(params)
    for key, value in params.items():
        p = spec.get(key)
        if p is None or p.unit != "texels" or key == "normal_offset" or value is None or isinstance(value, bool):
            continue
        lo = p.lo if p.lo is not None else 0.0
        if p.integer:
            v = float(value) * scale
            if p.odd:
                v = 2 * math.floor((v - 1.0) / 2.0 + 0.5) + 1
            v = int(min(max(round(v), lo if not p.odd else max(1, int(lo))), p.hi))
        else:
            v = min(max(float(value) * scale, lo), p.hi)  # scale > 0: an open lower bound stays met
        out[key] = v
    return out


def cascade_visibility(gb: GBuffer, csm: CascadedShadowMap, technique: str, params: dict, run) -> np.ndarray:
    """(H, W) float32 visibility on a cascaded map: ``run(gb_i, map_i, params_i)`` (the
    single-map technique) on each cascade's pixels, mixed in the blend bands; 1 = lit, 1 where
    no cascade covers the pixel and on background."""
    if not isinstance(gb, GBuffer):
        raise ParameterError(f"expected a GBuffer, got {type(gb).__name__}")
    if gb.scene_digest is not None and csm.scene_digest is not None and gb.scene_digest != csm.scene_digest:
        raise ParameterError(f"the G-buffer and the shadow map were rendered from different scenes (digests "
                             f"{str(gb.scene_digest)[:12]}... and {str(csm.scene_digest)[:12]}...)")
    if np.shape(gb.linear_depth) != np.shape(gb.mask) or np.shape(gb.position) != np.shape(gb.mask) + (3,):
        raise ParameterError("GBuffer.linear_depth, position and mask do not have one (H, W) shape")
    sel = select_cascades(gb, csm)
    acc = np.zeros(sel.index.shape, dtype=np.float32)
    keep = np.float32(1.0) - sel.weight
    scales = csm.kernel_scale
    for i, m in enumerate(csm.maps):
        own, blended_in = sel.index == i, sel.next == i
        need = own | blended_in
        if not need.any():
            continue
        vis = run(dataclasses.replace(gb, mask=np.asarray(gb.mask, dtype=bool) & need), m,
                  cascade_params(technique, params, float(scales[i])))
        acc = np.where(own, acc + keep * vis, acc)
        acc = np.where(blended_in, acc + sel.weight * vis, acc)
    return np.where(sel.index >= 0, acc, np.float32(1.0)).astype(np.float32)


def cascade_picture(index: np.ndarray, image: np.ndarray) -> np.ndarray:
    """(H, W, 3) linear RGB: each pixel's cascade colour (CASCADE_COLOURS) times the shaded
    ``image``'s brightness, black where no cascade covers it."""
    idx = np.asarray(index)
    light = 0.25 + 0.75 * np.clip(np.asarray(image, dtype=np.float64).mean(axis=-1, keepdims=True), 0.0, 1.0)
    colours = CASCADE_COLOURS[np.clip(idx, 0, len(CASCADE_COLOURS) - 1)]
    return np.where(idx[..., None] >= 0, colours * light, 0.0).astype(np.float32)
