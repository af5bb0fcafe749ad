"""The two passes: the light's shadow map and the camera's G-buffer.

``render_shadow_map(scene)`` rasterizes the scene from the light (depth only, keeping the
second-nearest depth too); ``render_gbuffer(scene)`` rasterizes it from the camera and
interpolates the surface attributes at every pixel centre (``interpolate``). Both buffers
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

from ..vocab.constants import CASTER_FACES, LIGHT_TYPES, MAX_SIDE
from ..vocab.errors import ParameterError, ResourceError, show
from .depthformat import check_depth_format, is_reversed, store_depth
from .memory import RASTER_BYTES_PER_TRIANGLE, available_memory_bytes, check_bytes
from .parallel import run_items
from .pool import release, take
from .raster import (MAP_DTYPES, OPTIONAL_MAPS, TARGET_BYTES_PER_PIXEL, RasterResult, check_maps, check_matrix,
                     check_triangles, empty_map, rasterize_into, triangle_reach)
from .scene import Scene

# interpolate's barycentric products are of two clip-space coordinates: each stays below this.
INTERPOLATE_CLIP_RANGE = 1e150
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
    checked_normals = _checked_normals(normals, checked)
    out = (checked, checked_normals, triangle_reach(checked))
    scene.__dict__["_checked_soup"] = (tris, normals) + out
    return out


def _checked_normals(corner_normals, tris) -> np.ndarray:
    """``corner_normals`` of (T, 3, 3) ``tris`` as finite contiguous float64 (ParameterError otherwise)."""
    if not isinstance(corner_normals, np.ndarray) or corner_normals.shape != tris.shape or \
            corner_normals.dtype.kind not in "fiu":
        raise ParameterError(f"corner_normals shape {np.shape(corner_normals)} does not match triangles {tris.shape}")
    normals = np.ascontiguousarray(corner_normals, dtype=np.float64)
    if normals.size and not (np.isfinite(normals.min()) and np.isfinite(normals.max())):
        raise ParameterError("corner_normals must be finite")
    return normals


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


@njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _interpolate_row(tri_id, triangles, corner_normals, clip_from_world, eye, x_ndcs, height,
                     position, normal, geometric_normal, materials, mask, mesh_id, albedo, bad, row):
    """Row ``row`` of :func:`_interpolate_kernel`: perspective-correct attributes of the
    visible triangle at each pixel centre (zeros on background: the outputs need not be cleared).

    The barycentrics come from the clip-space vertices directly (homogeneous 2D
    rasterization): b is orthogonal to (x_i - x w_i) and (y_i - y w_i), normalised to sum 1,
    so it is the point of the triangle that projects onto the pixel centre.
    With a non-empty ``mask`` (H, W) the same pass fills the materials too (:func:`_material_row`
    with ``materials`` = (triangle_mesh_id, albedos)). ``bad[row]`` gets the first covered
    column whose attributes are not finite, -1 if none. ``x_ndcs`` (W,): each column centre's
    NDC x, 2 (col + 0.5) / W - 1.
    """
    m = clip_from_world
    width = x_ndcs.shape[0]
    with_materials = mask.shape[0] != 0
    triangle_mesh_id, albedos = materials
    if with_materials:
        _material_row(tri_id, triangle_mesh_id, albedos, mask, mesh_id, albedo, row)
    y_ndc = 1.0 - 2.0 * (row + 0.5) / height
    # Neighbouring pixels mostly see the same triangle: keep what depends on it and the row
    # only (its corners, corner normals, face normal, the y terms of the barycentrics).
    last = -1
    bad[row] = -1
    cx0 = cw0 = cx1 = cw1 = cx2 = cw2 = c0 = c1 = c2 = 0.0
    gx = gy = gz = 0.0
    p0x = p0y = p0z = p1x = p1y = p1z = p2x = p2y = p2z = 0.0
    n0x = n0y = n0z = n1x = n1y = n1z = n2x = n2y = n2z = 0.0
    for col in range(width):
        t = tri_id[row, col]
        if t < 0:
            for k in range(3):
                position[row, col, k] = 0.0
                normal[row, col, k] = 0.0
                geometric_normal[row, col, k] = 0.0
            continue
        if t != last:
            last = t
            p0x, p0y, p0z = triangles[t, 0, 0], triangles[t, 0, 1], triangles[t, 0, 2]
            p1x, p1y, p1z = triangles[t, 1, 0], triangles[t, 1, 1], triangles[t, 1, 2]
            p2x, p2y, p2z = triangles[t, 2, 0], triangles[t, 2, 1], triangles[t, 2, 2]
            n0x, n0y, n0z = corner_normals[t, 0, 0], corner_normals[t, 0, 1], corner_normals[t, 0, 2]
            n1x, n1y, n1z = corner_normals[t, 1, 0], corner_normals[t, 1, 1], corner_normals[t, 1, 2]
            n2x, n2y, n2z = corner_normals[t, 2, 0], corner_normals[t, 2, 1], corner_normals[t, 2, 2]
            cx0 = m[0, 0] * p0x + m[0, 1] * p0y + m[0, 2] * p0z + m[0, 3]
            cy0 = m[1, 0] * p0x + m[1, 1] * p0y + m[1, 2] * p0z + m[1, 3]
            cw0 = m[3, 0] * p0x + m[3, 1] * p0y + m[3, 2] * p0z + m[3, 3]
            cx1 = m[0, 0] * p1x + m[0, 1] * p1y + m[0, 2] * p1z + m[0, 3]
            cy1 = m[1, 0] * p1x + m[1, 1] * p1y + m[1, 2] * p1z + m[1, 3]
            cw1 = m[3, 0] * p1x + m[3, 1] * p1y + m[3, 2] * p1z + m[3, 3]
            cx2 = m[0, 0] * p2x + m[0, 1] * p2y + m[0, 2] * p2z + m[0, 3]
            cy2 = m[1, 0] * p2x + m[1, 1] * p2y + m[1, 2] * p2z + m[1, 3]
            cw2 = m[3, 0] * p2x + m[3, 1] * p2y + m[3, 2] * p2z + m[3, 3]
            c0, c1, c2 = cy0 - y_ndc * cw0, cy1 - y_ndc * cw1, cy2 - y_ndc * cw2
            e1x, e1y, e1z = p1x - p0x, p1y - p0y, p1z - p0z
            e2x, e2y, e2z = p2x - p0x, p2y - p0y, p2z - p0z
            gx, gy, gz = e1y * e2z - e1z * e2y, e1z * e2x - e1x * e2z, e1x * e2y - e1y * e2x
            gl = np.sqrt(gx * gx + gy * gy + gz * gz)
            if gl > 0.0:
                gx, gy, gz = gx / gl, gy / gl, gz / gl
        x_ndc = x_ndcs[col]
        a0, a1, a2 = cx0 - x_ndc * cw0, cx1 - x_ndc * cw1, cx2 - x_ndc * cw2
        b0 = a1 * c2 - a2 * c1
        b1 = a2 * c0 - a0 * c2
        b2 = a0 * c1 - a1 * c0
        total = b0 + b1 + b2
        if total == 0.0:
            b0, b1, b2 = 1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0
        else:
            b0, b1, b2 = b0 / total, b1 / total, b2 / total
        px = b0 * p0x + b1 * p1x + b2 * p2x
        py = b0 * p0y + b1 * p1y + b2 * p2y
        pz = b0 * p0z + b1 * p1z + b2 * p2z
        sx = b0 * n0x + b1 * n1x + b2 * n2x
        sy = b0 * n0y + b1 * n1y + b2 * n2y
        sz = b0 * n0z + b1 * n1z + b2 * n2z
        sl = np.sqrt(sx * sx + sy * sy + sz * sz)
        if sl > 0.0:
            sx, sy, sz = sx / sl, sy / sl, sz / sl
        else:
            sx, sy, sz = gx, gy, gz
        # Two-sided surfaces: the side the camera sees is the front.
        ox, oy, oz = gx, gy, gz
        if gx * (eye[0] - px) + gy * (eye[1] - py) + gz * (eye[2] - pz) < 0.0:
            ox, oy, oz, sx, sy, sz = -gx, -gy, -gz, -sx, -sy, -sz
        # The stored float32 values are tested (a finite float64 may overflow float32).
        fpx, fpy, fpz = np.float32(px), np.float32(py), np.float32(pz)
        fsx, fsy, fsz = np.float32(sx), np.float32(sy), np.float32(sz)
        fox, foy, foz = np.float32(ox), np.float32(oy), np.float32(oz)
        position[row, col, 0], position[row, col, 1], position[row, col, 2] = fpx, fpy, fpz
        normal[row, col, 0], normal[row, col, 1], normal[row, col, 2] = fsx, fsy, fsz
        geometric_normal[row, col, 0], geometric_normal[row, col, 1], geometric_normal[row, col, 2] = fox, foy, foz
        if bad[row] < 0 and not (np.isfinite(fpx) and np.isfinite(fpy) and np.isfinite(fpz) and np.isfinite(fsx) and
                                 np.isfinite(fsy) and np.isfinite(fsz) and np.isfinite(fox) and np.isfinite(foy) and
                                 np.isfinite(foz)):
            bad[row] = col


@njit(cache=True, nogil=True)
def _interpolate_kernel(tri_id, triangles, corner_normals, clip_from_world, eye, x_ndcs, height,
                        position, normal, geometric_normal, materials, mask, mesh_id, albedo, bad, row_lo, row_hi):
    """:func:`_interpolate_row` of rows [row_lo, row_hi) (run over all rows by parallel.run_items)."""
    for row in range(row_lo, row_hi):
        _interpolate_row(tri_id, triangles, corner_normals, clip_from_world, eye, x_ndcs, height, position, normal,
                         geometric_normal, materials, mask, mesh_id, albedo, bad, row)


def interpolate(triangle_id, triangles, corner_normals, view_from_world, clip_from_view):
    """World position, shading normal and geometric normal at each pixel centre.

    Args:
        triangle_id: (H, W) int32 from :func:`shadowlab.raster.rasterize` (-1 = background).
        triangles: (T, 3, 3) world-space triangle soup; corner_normals: (T, 3, 3) unit normals.
        view_from_world, clip_from_view: the camera's matrices (the eye is the view origin).
    Returns:
        (position, normal, geometric_normal), each (H, W, 3) float32; zeros on background.
    Raises ParameterError on arguments the kernel cannot index (ids beyond ``triangles``).
    """
    return _interpolate(triangle_id, triangles, corner_normals, view_from_world, clip_from_view, None)[:3]


def _interpolate(triangle_id, triangles, corner_normals, view_from_world, clip_from_view, materials, soup=None):
    """:func:`interpolate`; with ``materials`` = (triangle_mesh_id (T,) int32, albedos (M, 3)) it
    also returns the coverage mask, mesh id and albedo (H, W[, 3]) from the same pass, else Nones.
    ``soup``: (triangles, corner_normals, reach) already checked (:func:`checked_soup`) and a
    ``triangle_id`` from :func:`rasterize` of those triangles, whose range needs no check."""
    tid = np.asarray(triangle_id) if isinstance(triangle_id, np.ndarray) else None
    if tid is None or tid.ndim != 2 or tid.dtype.kind not in "iu" or not (1 <= min(tid.shape) and
                                                                           max(tid.shape) <= MAX_SIDE):
        raise ParameterError(f"triangle_id must be an (H, W) integer array with sides in [1, {MAX_SIDE}], got "
                             f"{show(getattr(triangle_id, 'dtype', type(triangle_id).__name__))} "
                             f"{np.shape(triangle_id)}")
    if soup is None:
        tris = check_triangles(triangles)
        normals = _checked_normals(corner_normals, tris)
        reach = triangle_reach(tris)
    else:
        tris, normals, reach = soup
    height, width = tid.shape
    if soup is None and tid.size and (int(tid.min()) < -1 or int(tid.max()) >= tris.shape[0]):
        raise ParameterError(f"triangle_id must be -1 (background) or an index into the {tris.shape[0]} "
                             f"triangles, got values in [{int(tid.min())}, {int(tid.max())}]")
    view = check_matrix("view_from_world", view_from_world, invertible=True)
    clip_from_world = check_matrix("clip_from_view", clip_from_view) @ view
    if not float(np.max(np.abs(clip_from_world[:, :3]).sum(axis=1) * reach + np.abs(clip_from_world[:, 3]))) \
            <= INTERPOLATE_CLIP_RANGE:
        raise ParameterError("clip_from_view @ view_from_world takes the triangles beyond the range of the "
                             "barycentric products")
    eye = np.linalg.inv(view)[:3, 3].copy()
    check_bytes(height * width * 36, f"the interpolated attributes of a {width}x{height} image")
    # Written whole by the kernel (zeros on background), in parallel: no clearing pass; on
    # recycled buffers (shadowlab.core.pool), as the outputs below.
    position = take((height, width, 3), np.float32)
    normal = take((height, width, 3), np.float32)
    geometric_normal = take((height, width, 3), np.float32)
    tid = np.ascontiguousarray(tid, dtype=np.int32)
    if materials is None:
        materials = (np.empty(0, dtype=np.int32), np.empty((0, 3), dtype=np.float32))
        mask, mesh_id, albedo = (np.empty((0, 0), dtype=np.bool_), np.empty((0, 0), dtype=np.int32),
                                 np.empty((0, 0, 3), dtype=np.float32))
        outputs = (None, None, None)
    else:
        materials = (np.ascontiguousarray(materials[0], dtype=np.int32),
                     np.ascontiguousarray(materials[1], dtype=np.float32))
        mask = take((height, width), np.bool_)
        mesh_id = take((height, width), np.int32)
        albedo = take((height, width, 3), np.float32)
        outputs = (mask, mesh_id, albedo)
    bad = np.empty(height, dtype=np.int64)
    if tris.shape[0]:
        # The same expression, operation for operation, as a per-pixel 2 (col + 0.5) / W - 1.
        x_ndcs = 2.0 * (np.arange(width, dtype=np.float64) + 0.5) / width - 1.0
        run_items(_interpolate_kernel, height, tid, tris, normals, clip_from_world, eye, x_ndcs, height, position,
                  normal, geometric_normal, materials, mask, mesh_id, albedo, bad)
    else:
        position[:], normal[:], geometric_normal[:] = 0.0, 0.0, 0.0
        if mask.size:
            mask[:], mesh_id[:], albedo[:] = False, -1, 0.0
    rows = np.flatnonzero(bad >= 0) if tris.shape[0] else ()
    if len(rows):
        row, col = int(rows[0]), int(bad[rows[0]])
        raise ParameterError(f"pixel (row {row}, col {col}): its triangle does not project onto "
                             f"it (ids must come from rasterize with the same matrices): its position is not "
                             f"finite")
    return (position, normal, geometric_normal) + outputs


@njit(cache=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _material_row(tri_id, triangle_mesh_id, albedos, mask, mesh_id, albedo, row):
    """Coverage mask, mesh id and albedo of each pixel of ``row`` from its triangle id (-1 / 0 on
    background)."""
    for col in range(tri_id.shape[1]):
        t = tri_id[row, col]
        mask[row, col] = t >= 0
        m = triangle_mesh_id[t] if t >= 0 else -1
        mesh_id[row, col] = m
        for k in range(3):
            albedo[row, col, k] = albedos[m, k] if m >= 0 else 0.0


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
    position, normal, geometric_normal, mask, mesh_id, albedo = _interpolate(
        raster.triangle_id, tris, soup[1], view, proj, (scene.triangle_mesh_id(), scene.albedos()), soup)
    return GBuffer(position=position, normal=normal, geometric_normal=geometric_normal, albedo=albedo,
                   depth=raster.depth, linear_depth=raster.linear_depth, triangle_id=raster.triangle_id,
                   mesh_id=mesh_id, mask=mask, eye=np.asarray(cam.eye, dtype=np.float64),
                   view_from_world=view, clip_from_view=proj, scene_digest=scene.digest)
