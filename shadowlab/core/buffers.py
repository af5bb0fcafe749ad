"""The two passes: the light's shadow map and the camera's G-buffer.

``render_shadow_map(scene)`` rasterizes the scene from the light (depth only, keeping the
second-nearest depth too); ``render_gbuffer(scene)`` rasterizes it from the camera and
interpolates the surface attributes at every pixel centre (``interpolate``).
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numba import njit, prange

from ..vocab.constants import MEMORY_FRACTION
from ..vocab.errors import ParameterError, ResourceError
from .raster import rasterize
from .scene import Scene


@dataclass
class ShadowMap:
    """The light pass. Depth arrays are (F, R, R) float32, F = 1 (spot, directional) or 6
    (point light cube faces, GL order +X -X +Y -Y +Z -Z); row 0 is the top of each face's view.

    depth: window depth in [0, 1] of the nearest surface, 1.0 where nothing was drawn.
    second_depth: window depth of the second-nearest surface, 1.0 where fewer than two.
    linear_depth: distance along the light's view axis (world units) of the nearest surface, +inf if none.
    light_view: (F, 4, 4) view_from_world of each face; light_proj: (4, 4) clip_from_view.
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

    @cached_property
    def open_casters(self) -> tuple:
        """Names of the meshes that cast shadows (seen first in a texel with something behind
        them: the premise of second-depth shadow mapping) but are not watertight."""
        if self.triangle_mesh_id is None or not self.mesh_names:
            return ()
        casters = _caster_meshes(self.triangle_id, self.second_depth, self.triangle_mesh_id, len(self.mesh_names))
        return tuple(self.mesh_names[i] for i in np.flatnonzero(casters) if not self.mesh_watertight[i])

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

    @property
    def shape(self):
        return self.depth.shape


def scene_memory_bytes(camera_width, camera_height, light_resolution, faces) -> int:
    """Bytes the buffers of one render need (G-buffer and shadow map with the rasterizer's scratch)."""
    gbuffer_per_pixel = 4 * 3 * 4 + 4 * 4 + 1 + 4 * 4  # 4 vec3 channels, 4 scalars, mask, raster scratch
    shadow_per_texel = 4 * 4 + 4 * 3  # depth, second, linear, id + moments scratch
    return int(camera_width * camera_height * gbuffer_per_pixel + faces * light_resolution ** 2 * shadow_per_texel)


def available_memory_bytes() -> int:
    """Memory available to this process (MemAvailable on Linux), or a large number if unknown."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return 1 << 62


def check_memory(width, height, resolution, faces):
    """Raise ResourceError before allocating buffers that would not fit in memory."""
    need = scene_memory_bytes(width, height, resolution, faces)
    have = available_memory_bytes()
    if need > MEMORY_FRACTION * have:
        raise ResourceError(
            f"buffers for a {width}x{height} image and {faces} x {resolution}^2 shadow map need "
            f"{need / 2**30:.1f} GiB, more than {MEMORY_FRACTION:.0%} of the {have / 2**30:.1f} GiB available")


def render_shadow_map(scene: Scene) -> ShadowMap:
    """Rasterize the scene from the light: depth, second depth and linear depth per texel."""
    light = scene.light
    check_memory(scene.camera.width, scene.camera.height, light.resolution, light.faces)
    views = light.view_from_world
    proj = light.clip_from_view
    tris = scene.triangles()
    results = [rasterize(tris, view, proj, light.resolution, light.resolution) for view in views]
    # One face: add the face axis as a view (a copy of four full maps costs as much as the pass).
    stack = (lambda arrays: arrays[0][None]) if len(results) == 1 else np.stack
    return ShadowMap(
        depth=stack([r.depth for r in results]),
        second_depth=stack([r.second_depth for r in results]),
        linear_depth=stack([r.linear_depth for r in results]),
        triangle_id=stack([r.triangle_id for r in results]),
        light_view=views, light_proj=proj, light_type=light.type, near=light.near, far=light.far,
        position=np.asarray(light.position, dtype=np.float64), size=light.size,
        angular_size_deg=light.angular_size_deg, triangle_mesh_id=scene.triangle_mesh_id(),
        mesh_names=tuple(m.name for m in scene.meshes), mesh_watertight=tuple(m.watertight for m in scene.meshes))


@njit(cache=True)
def _caster_meshes(triangle_id, second_depth, triangle_mesh_id, n_meshes):
    """Per mesh: is it the nearest surface of some texel that has a second surface behind it?"""
    casters = np.zeros(n_meshes, dtype=np.bool_)
    flat_id = triangle_id.ravel()
    flat_second = second_depth.ravel()
    for i in range(flat_id.shape[0]):
        if flat_id[i] >= 0 and flat_second[i] < 1.0:
            casters[triangle_mesh_id[flat_id[i]]] = True
    return casters


@njit(cache=True, parallel=True)
def _interpolate_kernel(tri_id, triangles, corner_normals, clip_from_world, eye, width, height,
                        position, normal, geometric_normal):
    """Perspective-correct attributes of the visible triangle at each pixel centre.

    The barycentrics come from the clip-space vertices directly (homogeneous 2D
    rasterization): b is orthogonal to (x_i - x w_i) and (y_i - y w_i), normalised to sum 1,
    so it is the point of the triangle that projects onto the pixel centre.
    """
    m = clip_from_world
    for row in prange(height):
        y_ndc = 1.0 - 2.0 * (row + 0.5) / height
        # Neighbouring pixels mostly see the same triangle: keep its clip-space vertices.
        last = -1
        cx0 = cy0 = cw0 = cx1 = cy1 = cw1 = cx2 = cy2 = cw2 = 0.0
        gx = gy = gz = 0.0
        for col in range(width):
            t = tri_id[row, col]
            if t < 0:
                continue
            p0, p1, p2 = triangles[t, 0], triangles[t, 1], triangles[t, 2]
            if t != last:
                last = t
                cx0 = m[0, 0] * p0[0] + m[0, 1] * p0[1] + m[0, 2] * p0[2] + m[0, 3]
                cy0 = m[1, 0] * p0[0] + m[1, 1] * p0[1] + m[1, 2] * p0[2] + m[1, 3]
                cw0 = m[3, 0] * p0[0] + m[3, 1] * p0[1] + m[3, 2] * p0[2] + m[3, 3]
                cx1 = m[0, 0] * p1[0] + m[0, 1] * p1[1] + m[0, 2] * p1[2] + m[0, 3]
                cy1 = m[1, 0] * p1[0] + m[1, 1] * p1[1] + m[1, 2] * p1[2] + m[1, 3]
                cw1 = m[3, 0] * p1[0] + m[3, 1] * p1[1] + m[3, 2] * p1[2] + m[3, 3]
                cx2 = m[0, 0] * p2[0] + m[0, 1] * p2[1] + m[0, 2] * p2[2] + m[0, 3]
                cy2 = m[1, 0] * p2[0] + m[1, 1] * p2[1] + m[1, 2] * p2[2] + m[1, 3]
                cw2 = m[3, 0] * p2[0] + m[3, 1] * p2[1] + m[3, 2] * p2[2] + m[3, 3]
                e1x, e1y, e1z = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
                e2x, e2y, e2z = p2[0] - p0[0], p2[1] - p0[1], p2[2] - p0[2]
                gx, gy, gz = e1y * e2z - e1z * e2y, e1z * e2x - e1x * e2z, e1x * e2y - e1y * e2x
                gl = np.sqrt(gx * gx + gy * gy + gz * gz)
                if gl > 0.0:
                    gx, gy, gz = gx / gl, gy / gl, gz / gl
            x_ndc = 2.0 * (col + 0.5) / width - 1.0
            a0, a1, a2 = cx0 - x_ndc * cw0, cx1 - x_ndc * cw1, cx2 - x_ndc * cw2
            c0, c1, c2 = cy0 - y_ndc * cw0, cy1 - y_ndc * cw1, cy2 - y_ndc * cw2
            b0 = a1 * c2 - a2 * c1
            b1 = a2 * c0 - a0 * c2
            b2 = a0 * c1 - a1 * c0
            total = b0 + b1 + b2
            if total == 0.0:
                b0, b1, b2 = 1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0
            else:
                b0, b1, b2 = b0 / total, b1 / total, b2 / total
            px = b0 * p0[0] + b1 * p1[0] + b2 * p2[0]
            py = b0 * p0[1] + b1 * p1[1] + b2 * p2[1]
            pz = b0 * p0[2] + b1 * p1[2] + b2 * p2[2]
            n0, n1, n2 = corner_normals[t, 0], corner_normals[t, 1], corner_normals[t, 2]
            sx = b0 * n0[0] + b1 * n1[0] + b2 * n2[0]
            sy = b0 * n0[1] + b1 * n1[1] + b2 * n2[1]
            sz = b0 * n0[2] + b1 * n1[2] + b2 * n2[2]
            sl = np.sqrt(sx * sx + sy * sy + sz * sz)
            if sl > 0.0:
                sx, sy, sz = sx / sl, sy / sl, sz / sl
            else:
                sx, sy, sz = gx, gy, gz
            # Two-sided surfaces: the side the camera sees is the front.
            ox, oy, oz = gx, gy, gz
            if gx * (eye[0] - px) + gy * (eye[1] - py) + gz * (eye[2] - pz) < 0.0:
                ox, oy, oz, sx, sy, sz = -gx, -gy, -gz, -sx, -sy, -sz
            position[row, col, 0], position[row, col, 1], position[row, col, 2] = px, py, pz
            normal[row, col, 0], normal[row, col, 1], normal[row, col, 2] = sx, sy, sz
            geometric_normal[row, col, 0], geometric_normal[row, col, 1], geometric_normal[row, col, 2] = ox, oy, oz


def interpolate(triangle_id, triangles, corner_normals, view_from_world, clip_from_view):
    """World position, shading normal and geometric normal at each pixel centre.

    Args:
        triangle_id: (H, W) int32 from :func:`shadowlab.raster.rasterize` (-1 = background).
        triangles: (T, 3, 3) world-space triangle soup; corner_normals: (T, 3, 3) unit normals.
        view_from_world, clip_from_view: the camera's matrices (the eye is the view origin).
    Returns:
        (position, normal, geometric_normal), each (H, W, 3) float32; zeros on background.
    """
    height, width = triangle_id.shape
    tris = np.ascontiguousarray(triangles, dtype=np.float64)
    normals = np.ascontiguousarray(corner_normals, dtype=np.float64)
    if normals.shape != tris.shape:
        raise ParameterError(f"corner_normals shape {normals.shape} does not match triangles {tris.shape}")
    clip_from_world = np.asarray(clip_from_view, dtype=np.float64) @ np.asarray(view_from_world, dtype=np.float64)
    eye = np.linalg.inv(np.asarray(view_from_world, dtype=np.float64))[:3, 3].copy()
    position = np.zeros((height, width, 3), dtype=np.float32)
    normal = np.zeros((height, width, 3), dtype=np.float32)
    geometric_normal = np.zeros((height, width, 3), dtype=np.float32)
    if tris.shape[0]:
        _interpolate_kernel(np.ascontiguousarray(triangle_id, dtype=np.int32), tris, normals, clip_from_world,
                            eye, width, height, position, normal, geometric_normal)
    return position, normal, geometric_normal


@njit(cache=True, parallel=True)
def _material_kernel(tri_id, triangle_mesh_id, albedos, mask, mesh_id, albedo):
    """Coverage mask, mesh id and albedo of each pixel from its triangle id (-1 / 0 on background)."""
    height, width = tri_id.shape
    for row in prange(height):
        for col in range(width):
            t = tri_id[row, col]
            mask[row, col] = t >= 0
            m = triangle_mesh_id[t] if t >= 0 else -1
            mesh_id[row, col] = m
            for k in range(3):
                albedo[row, col, k] = albedos[m, k] if m >= 0 else 0.0


def render_gbuffer(scene: Scene) -> GBuffer:
    """Rasterize the scene from the camera and fill every G-buffer channel."""
    cam = scene.camera
    check_memory(cam.width, cam.height, scene.light.resolution, scene.light.faces)
    view, proj = cam.view_from_world, cam.clip_from_view
    tris = scene.triangles()
    raster = rasterize(tris, view, proj, cam.width, cam.height)
    position, normal, geometric_normal = interpolate(raster.triangle_id, tris, scene.corner_normals(), view, proj)
    mask = np.empty((cam.height, cam.width), dtype=np.bool_)
    mesh_id = np.empty((cam.height, cam.width), dtype=np.int32)
    albedo = np.empty((cam.height, cam.width, 3), dtype=np.float32)
    _material_kernel(raster.triangle_id, scene.triangle_mesh_id(), scene.albedos(), mask, mesh_id, albedo)
    return GBuffer(position=position, normal=normal, geometric_normal=geometric_normal, albedo=albedo,
                   depth=raster.depth, linear_depth=raster.linear_depth, triangle_id=raster.triangle_id,
                   mesh_id=mesh_id, mask=mask, eye=np.asarray(cam.eye, dtype=np.float64),
                   view_from_world=view, clip_from_view=proj)
