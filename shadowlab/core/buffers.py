"""The two passes: the light's shadow map and the camera's G-buffer.

``render_shadow_map(scene)`` rasterizes the scene from the light (depth only, keeping the
second-nearest depth too); ``render_gbuffer(scene)`` rasterizes it from the camera and
interpolates the surface attributes at every pixel centre (:mod:`~shadowlab.core.interpolation`). Both buffers
carry the digest of the scene they were rendered from (``scene_digest``), so a G-buffer and a
shadow map of different scenes are never combined.

Memory: :func:`scene_memory_bytes` is the peak of a whole render (both passes, a technique's
visibility, shading and sRGB encoding), from the per-pixel and per-texel sizes below; the
passes refuse a render that would not fit (:func:`check_memory`) before allocating anything.
The maps, the G-buffer's channels and the rasterizer's scratch are recycled buffers
(:mod:`shadowlab.core.pool`): a pass reuses the memory of a previous result nobody holds any
more instead of faulting in fresh pages. A scene's triangle soup is checked once
(:func:`checked_soup`), not by every pass.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numba import njit

from ..vocab.constants import CASTER_FACES, LIGHT_TYPES
from ..vocab.errors import ParameterError, ResourceError, show
from .depthformat import check_depth_format, is_reversed, store_depth
from .interpolation import check_corner_normals, interpolate_attributes
from .memory import RASTER_BYTES_PER_TRIANGLE, available_memory_bytes, check_bytes
from .pool import release, take
from .raster import (MAP_DTYPES, OPTIONAL_MAPS, TARGET_BYTES_PER_PIXEL, RasterResult, check_maps, check_matrix,
                     check_triangles, empty_map, rasterize_into, triangle_reach)
from .scene import Scene

# Bytes per shadow-map texel (all faces): depth, second depth, linear depth (float32), triangle id.
SHADOW_MAP_BYTES_PER_TEXEL = 16
# Bytes per camera pixel of the G-buffer: position, normal, geometric normal, albedo (3 x float32
# each), depth, linear depth (float32), triangle id, mesh id (int32) and the mask (bool).
GBUFFER_BYTES_PER_PIXEL = 4 * 12 + 4 * 4 + 1
# The camera pass also holds the rasterizer's second depth until it returns.
CAMERA_PASS_EXTRA_PER_PIXEL = 4
# After the passes, per pixel: the visibility (float32), the shaded image (3 x float32) and its
# sRGB encoding (3 x uint8); shading and encoding work in bands of SHADE_BAND_ROWS rows.
OUTPUT_BYTES_PER_PIXEL = 4 + 12 + 3
SHADE_BAND_ROWS = 64
# Float64 scratch per pixel of one band of shading or encoding (directions, n.l, radiance...).
SHADE_SCRATCH_PER_PIXEL = 112
# Scratch per texel (all faces) of the techniques that prefilter the map (VSM, ESM and the
# moment family: float64 depth, the warped channels, the prefilter's copies).
TECHNIQUE_BYTES_PER_TEXEL = {"vsm": 40, "esm": 32, "evsm2": 56, "evsm4": 88, "msm": 88}


@dataclass
class ShadowMap:
    """The light pass. Depth arrays are (F, R, R) float32, F = 1 (spot, directional) or 6
    (point light cube faces, GL order +X -X +Y -Y +Z -Z); row 0 is the top of each face's view.

    depth: window depth in [0, 1] of the nearest surface, 1.0 where nothing was drawn.
    second_depth: window depth of the second-nearest surface, 1.0 where fewer than two.
    linear_depth: distance along the light's view axis (world units) of the nearest surface, +inf if none.
    triangle_id: int32 index into ``scene.triangles()`` of the nearest surface, -1 if none.
    second_depth, linear_depth and triangle_id are None when render_shadow_map's ``maps`` left them out.
    light_view: (F, 4, 4) view_from_world of each face; light_proj: (4, 4) clip_from_view.
    depth_format: how depth and second_depth are stored (shadowlab.core.depthformat): 'float32'
    as above; 'unorm24'/'unorm16' quantised; 'float32_reversed' holds 1 - d (empty 0.0, compared
    with GL_GREATER). linear_depth is then recovered from the stored depth.
    """

    depth: np.ndarray
    second_depth: np.ndarray
    linear_depth: np.ndarray
    triangle_id: np.ndarray
    light_view: np.ndarray
    light_proj: np.ndarray
    light_type: str
    near: float
    far: float
    position: np.ndarray
    size: float
    angular_size_deg: float
    triangle_mesh_id: np.ndarray | None = None
    mesh_names: tuple = ()
    mesh_watertight: tuple = ()
    scene_digest: str | None = None
    depth_format: str = "float32"
    # Which faces the light pass drew (CASTER_FACES): 'both' (shadowlab's own techniques), or
    # an engine's culled pass ('back': three.js's default shadowSide).
    caster_faces: str = "both"

    def __post_init__(self):
        if not isinstance(self.caster_faces, str) or self.caster_faces not in CASTER_FACES:
            raise ParameterError(f"ShadowMap.caster_faces must be one of {', '.join(CASTER_FACES)}, "
                                 f"got {show(self.caster_faces)}")
        if not isinstance(self.light_type, str) or self.light_type not in LIGHT_TYPES:
            raise ParameterError(f"ShadowMap.light_type must be one of {', '.join(LIGHT_TYPES)}, "
                                 f"got {show(self.light_type)}")
        check_depth_format(self.depth_format)

    @cached_property
    def open_casters(self) -> tuple:
        """Names of the meshes that cast shadows (seen first in a texel with something behind
        them: the premise of second-depth shadow mapping) but are not watertight."""
        if self.triangle_mesh_id is None or not self.mesh_names:
            return ()
        if self.triangle_id is None or self.second_depth is None:
            raise ParameterError("ShadowMap.open_casters needs the triangle_id and second_depth maps "
                                 "(render_shadow_map's maps left them out)")
        try:
            names, watertight = tuple(self.mesh_names), tuple(self.mesh_watertight)
        except TypeError:
            raise ParameterError("ShadowMap.mesh_names and mesh_watertight must be sequences with an entry per "
                                 "mesh") from None
        mesh_of = np.ascontiguousarray(self.triangle_mesh_id)
        tid = np.asarray(self.triangle_id)
        if len(watertight) != len(names) or mesh_of.ndim != 1 or mesh_of.dtype.kind not in "iu" or \
                tid.dtype.kind not in "iu" or tid.shape != np.shape(self.second_depth):
            raise ParameterError("ShadowMap.triangle_id, triangle_mesh_id, mesh_names and mesh_watertight do "
                                 "not describe the same meshes")
        second = self.second_depth
        if is_reversed(self.depth_format):
            # Reversed-Z stores an empty second depth as 0: the kernel below asks "< 1.0".
            second = np.where(np.asarray(second) > 0.0, 0.0, 1.0)
        casters, bad = _caster_meshes(np.ascontiguousarray(tid, dtype=np.int64),
                                      np.ascontiguousarray(second, dtype=np.float32),
                                      mesh_of.astype(np.int64), len(names))
        if bad:
            raise ParameterError(f"ShadowMap.triangle_id or triangle_mesh_id is out of range of its "
                                 f"{len(mesh_of)} triangles and {len(names)} meshes")
        return tuple(names[i] for i in np.flatnonzero(casters) if not watertight[i])

    @property
    def resolution(self) -> int:
        return self.depth.shape[-1]

    @property
    def faces(self) -> int:
        return self.depth.shape[0]

    @property
    def light_clip_from_world(self) -> np.ndarray:
        """(F, 4, 4) light_proj @ light_view."""
        return np.einsum("ij,fjk->fik", self.light_proj, self.light_view)

    @property
    def texel_world_size(self) -> float:
        """World-space width of one texel: at unit distance for perspective lights
        (multiply by the distance), absolute for directional lights."""
        return 2.0 / (self.light_proj[0, 0] * self.resolution)


@dataclass
class GBuffer:
    """The camera pass; every array (H, W[, 3]) with row 0 at the top of the image.

    position: float32 world-space position at the pixel centre (0 on background).
    normal: float32 unit shading normal (interpolated vertex normals), world space, facing the camera.
    geometric_normal: float32 unit face normal, world space, facing the camera.
    albedo: float32 linear RGB. depth: float32 window depth (1.0 on background).
    linear_depth: float32 distance along the camera's view axis, world units (+inf on background).
    triangle_id: int32 index into ``scene.triangles()``; mesh_id: int32 index into
    ``scene.meshes``; both -1 on background. mask: bool, True where a surface was drawn.
    """

    position: np.ndarray
    normal: np.ndarray
    geometric_normal: np.ndarray
    albedo: np.ndarray
    depth: np.ndarray
    linear_depth: np.ndarray
    triangle_id: np.ndarray
    mesh_id: np.ndarray
    mask: np.ndarray
    eye: np.ndarray
    view_from_world: np.ndarray
    clip_from_view: np.ndarray
    scene_digest: str | None = None

    @property
    def shape(self):
        return self.depth.shape


def scene_memory_bytes(camera_width, camera_height, light_resolution, faces, triangles=0, technique=None) -> int:
    """Peak bytes of one render: both passes, ``technique``'s visibility (None: a technique
    without map scratch), shading and sRGB encoding, for a scene of ``triangles`` triangles.

    The peak is the largest of the phases (every buffer kept until then plus the phase's own
    scratch). The G-buffer is counted fully covered (an uncovered pixel of its zero-filled
    channels may never be touched, so a sparse image needs less), every triangle as in view;
    the scene itself, in memory before the passes run, is not counted (see
    :func:`shadowlab.core.memory.check_triangles`).
    """
    pixels = int(camera_width) * int(camera_height)
    texels = int(faces) * int(light_resolution) ** 2
    band = min(int(camera_height), SHADE_BAND_ROWS) * int(camera_width)
    raster = int(triangles) * RASTER_BYTES_PER_TRIANGLE
    kept = pixels * GBUFFER_BYTES_PER_PIXEL
    phases = (raster,                                                         # light pass
              pixels * TARGET_BYTES_PER_PIXEL + raster,                       # camera pass, rasterizing
              kept + pixels * CAMERA_PASS_EXTRA_PER_PIXEL,                    # camera pass, attributes
              kept + pixels * 4 + texels * TECHNIQUE_BYTES_PER_TEXEL.get(technique, 0),  # visibility
              kept + pixels * OUTPUT_BYTES_PER_PIXEL + band * SHADE_SCRATCH_PER_PIXEL)  # shading, encoding
    return int(texels * SHADOW_MAP_BYTES_PER_TEXEL + max(phases))


def check_memory(width, height, resolution, faces, triangles=0, technique=None):
    """Raise ResourceError before allocating buffers that would not fit in memory (the free
    recycled buffers of shadowlab.core.pool are released first if they are what is missing)."""
    need = scene_memory_bytes(width, height, resolution, faces, triangles, technique)
    what = f"buffers for a {width}x{height} image and {faces} x {resolution}^2 shadow map"
    try:
        check_bytes(need, what, available_memory_bytes())
    except ResourceError:
        if not release():
            raise
        check_bytes(need, what, available_memory_bytes())


def checked_soup(scene: Scene):
    """(triangles, corner_normals, reach) of ``scene``: its triangle soup as check_triangles
    returns it, the corner normals (float64, checked finite) and triangle_reach, computed once
    per soup (the passes of one scene do not scan its 9 x T coordinates again; like
    ``scene.digest``, this assumes the soup is not changed in place)."""
    tris, normals = scene.triangles(), scene.corner_normals()
    cached = scene.__dict__.get("_checked_soup")
    if cached is not None and cached[0] is tris and cached[1] is normals:
        return cached[2:]
    checked = check_triangles(tris)
    checked_normals = check_corner_normals(normals, checked)
    out = (checked, checked_normals, triangle_reach(checked))
    scene.__dict__["_checked_soup"] = (tris, normals) + out
    return out


def facing_light(triangles: np.ndarray, light) -> np.ndarray:
    """(T,) bool: True where a triangle's front (counter-clockwise corners, as glTF; normal
    (b - a) x (c - a)) faces the light: towards its position (spot, point) or against its
    direction (directional). A GPU's winding test from the light sees the same (perspective
    projection of points in front of the light, or an orthographic one)."""
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    normal = np.cross(b - a, c - a)
    if light.type == "directional":
        towards = np.asarray(light.position, dtype=np.float64) - np.asarray(light.target, dtype=np.float64)
        return normal @ towards > 0.0
    return np.einsum("ij,ij->i", normal, np.asarray(light.position, dtype=np.float64) - a) > 0.0


def caster_triangles(scene: Scene, faces: str = "both"):
    """(triangles, kept) the light pass of ``faces`` draws: the (K, 3, 3) float64 triangles
    and their (K,) indices into ``scene.triangles()`` (None when every triangle is drawn)."""
    if not isinstance(faces, str) or faces not in CASTER_FACES:
        raise ParameterError(f"faces must be one of {', '.join(CASTER_FACES)}, got {show(faces)}")
    tris = checked_soup(scene)[0]
    if faces == "both":
        return tris, None
    front = facing_light(tris, scene.light)
    kept = np.flatnonzero(front if faces == "front" else ~front)
    return np.ascontiguousarray(tris[kept]), kept


def scene_triangle_ids(triangle_id, kept):
    """A culled light pass's int32 ``triangle_id`` map (indices into the drawn triangles) as
    indices into ``scene.triangles()`` via ``kept`` (caster_triangles); -1 stays -1. Unchanged
    when ``kept`` or the map is None."""
    if kept is None or triangle_id is None:
        return triangle_id
    if not len(kept):
        return np.full_like(triangle_id, -1)
    return np.where(triangle_id >= 0, kept.astype(np.int32)[np.maximum(triangle_id, 0)], -1).astype(np.int32)


def render_shadow_map(scene: Scene, faces: str = "both", *, maps=OPTIONAL_MAPS,
                      out: ShadowMap | None = None) -> ShadowMap:
    """Rasterize the scene from the light: depth, second depth, linear depth and triangle id per texel.

    Args:
        scene: the scene.
        faces: which triangles the light pass draws (CASTER_FACES): 'both' (no culling,
            shadowlab's own techniques), 'front' or 'back' (as seen from the light: an engine's
            culled light pass, e.g. three.js's default). ``triangle_id`` always indexes
            ``scene.triangles()``.
        maps: which optional maps (``OPTIONAL_MAPS``: second_depth, linear_depth, triangle_id)
            to make; the others are None in the result (and the kept ones identical). Default:
            all, which every technique and :attr:`ShadowMap.open_casters` can use. A light whose
            ``depth_format`` is not float32 always makes all (its read-back needs them).
        out: a ShadowMap of the same light size and faces whose arrays are reused (overwritten)
            for the maps made: no allocation, for callers rendering the light pass repeatedly.
    Raises ParameterError on a bad scene, faces, map name or ``out``; ResourceError if it would not fit.
    """
    if not isinstance(scene, Scene):
        raise ParameterError(f"render_shadow_map expects a Scene, got {type(scene).__name__}")
    keep = check_maps(maps)
    light, caster_faces = scene.light, faces
    if light.depth_format != "float32":
        keep = OPTIONAL_MAPS
    tris, kept = caster_triangles(scene, caster_faces)
    reach = checked_soup(scene)[2] if kept is None else None
    check_memory(scene.camera.width, scene.camera.height, light.resolution, light.faces, len(tris))
    views = light.view_from_world
    proj = check_matrix("the light's clip_from_view", light.clip_from_view)
    r, faces = light.resolution, light.faces
    # Every face is rasterized straight into its slice of the (F, R, R) maps: no copies.
    maps = RasterResult(*(_map_array(out, name, (faces, r, r)) if name == "depth" or name in keep else None
                          for name in RasterResult._fields))
    for face, view in enumerate(views):
        rasterize_into(tris, check_matrix("the light's view_from_world", view), proj,
                       RasterResult(*(empty_map(MAP_DTYPES[name]) if a is None else a[face]
                                      for name, a in zip(RasterResult._fields, maps))), reach)
    triangle_id = scene_triangle_ids(maps.triangle_id, kept)
    depth, second_depth, linear_depth = store_depth(maps.depth, maps.second_depth, maps.linear_depth,
                                                    maps.triangle_id, proj, light.depth_format)
    return ShadowMap(
        depth=depth, second_depth=second_depth, linear_depth=linear_depth, depth_format=light.depth_format,
        triangle_id=triangle_id, caster_faces=caster_faces,
        light_view=views, light_proj=proj, light_type=light.type, near=light.near, far=light.far,
        position=np.asarray(light.position, dtype=np.float64), size=light.size,
        angular_size_deg=light.angular_size_deg, triangle_mesh_id=scene.triangle_mesh_id(),
        mesh_names=tuple(m.name for m in scene.meshes), mesh_watertight=tuple(m.watertight for m in scene.meshes),
        scene_digest=scene.digest)


def _map_array(out, name, shape) -> np.ndarray:
    """The (F, R, R) array for map ``name``: ``out``'s if given (checked), else a recycled or
    new one (shadowlab.core.pool: a fresh 4096^2 map costs its page faults on every pass)."""
    dtype = MAP_DTYPES[name]
    if out is None:
        return take(shape, dtype)
    if not isinstance(out, ShadowMap):
        raise ParameterError(f"out must be a ShadowMap, got {type(out).__name__}")
    a = getattr(out, name)
    if not isinstance(a, np.ndarray) or a.shape != shape or a.dtype != dtype or not a.flags.c_contiguous or \
            not a.flags.writeable:
        raise ParameterError(f"out.{name} must be a writeable C-contiguous {np.dtype(dtype).name} array of shape "
                             f"{shape} to be reused, got {getattr(a, 'dtype', type(a).__name__)} {np.shape(a)}")
    return a


@njit(cache=True)
def _caster_meshes(triangle_id, second_depth, triangle_mesh_id, n_meshes):
    """Per mesh: is it the nearest surface of some texel that has a second surface behind it?
    Also returns True when an id is out of range (nothing is indexed with it)."""
    casters = np.zeros(n_meshes, dtype=np.bool_)
    flat_id = triangle_id.ravel()
    flat_second = second_depth.ravel()
    n_tris = triangle_mesh_id.shape[0]
    for i in range(flat_id.shape[0]):
        t = flat_id[i]
        if t >= 0 and flat_second[i] < 1.0:
            if t >= n_tris or triangle_mesh_id[t] < 0 or triangle_mesh_id[t] >= n_meshes:
                return casters, True
            casters[triangle_mesh_id[t]] = True
    return casters, False


def render_gbuffer(scene: Scene) -> GBuffer:
    """Rasterize the scene from the camera and fill every G-buffer channel."""
    if not isinstance(scene, Scene):
        raise ParameterError(f"render_gbuffer expects a Scene, got {type(scene).__name__}")
    cam = scene.camera
    soup = checked_soup(scene)
    tris = soup[0]
    check_memory(cam.width, cam.height, scene.light.resolution, scene.light.faces, len(tris))
    view, proj = cam.view_from_world, cam.clip_from_view
    # rasterize's work without its scan of the soup (checked_soup did it once): the camera pass
    # has no use for the second-nearest depth.
    shape = (cam.height, cam.width)
    raster = RasterResult(take(shape, np.float32), empty_map(np.float32), take(shape, np.float32),
                          take(shape, np.int32))
    rasterize_into(tris, check_matrix("view_from_world", view), check_matrix("clip_from_view", proj), raster, soup[2])
    position, normal, geometric_normal, mask, mesh_id, albedo = interpolate_attributes(
        raster.triangle_id, tris, soup[1], view, proj, (scene.triangle_mesh_id(), scene.albedos()), soup)
    return GBuffer(position=position, normal=normal, geometric_normal=geometric_normal, albedo=albedo,
                   depth=raster.depth, linear_depth=raster.linear_depth, triangle_id=raster.triangle_id,
                   mesh_id=mesh_id, mask=mask, eye=np.asarray(cam.eye, dtype=np.float64),
                   view_from_world=view, clip_from_view=proj, scene_digest=scene.digest)
