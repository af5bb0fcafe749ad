"""Scenes: plain dataclasses, and the loader of the JSON/TOML scene format.

The format is documented in docs/scene-format.md; every rule enforced here is listed there.
All positions are world-space (OpenGL right-handed, Y up by convention); angles in degrees.

The dataclasses are valid by construction: ``Camera`` and ``Light`` check their fields with
the scene file's rules (the same readers, so ``sl.Light(type="spot", ...)`` and a scene file
give the same one-line SceneError), ``Scene`` checks its parts, its parameters and that its
triangles fit the int32 triangle ids. :func:`scene_from_dict` checks that the triangles fit in
memory before each mesh is built.
"""
from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from ..vocab.constants import (DEPTH_FORMATS, LIGHT_TYPES, MAX_ANGLE_DEG, MAX_COORDINATE, MAX_DEPTH_RATIO, MAX_SCALE,
                               MAX_SIDE, MAX_TRIANGLES, MIN_FOV_DEG, MIN_HALF_EXTENT)
from ..vocab.errors import ParameterError, SceneError, closest, escape, show
from ..vocab.params import check_params, check_scene_params
from ..vocab.transforms import cube_face_views, look_at, look_at_basis, ortho, perspective
from .cascades import Cascades, check_against_camera, read_cascades
from .document import (Where, check_depth, check_keys, file_problem, matrix, number, parse_json, parse_toml,
                       read_regular_file, vector)
from .memory import check_triangles
from .meshes import PRIMITIVES, Mesh, build_mesh, face_normals, load_mesh_file, make_primitive, primitive_triangles


@dataclass(frozen=True)
class Camera:
    """A gluLookAt + gluPerspective camera. Distances in world units, angles in degrees."""

    eye: np.ndarray
    target: np.ndarray
    up: np.ndarray = field(default_factory=lambda: np.array([0.0, 1.0, 0.0]))
    fov_y_deg: float = 45.0
    width: int = 1280
    height: int = 720
    near: float = 0.1
    far: float = 100.0

    def __post_init__(self):
        read_camera(_document(self, CAMERA_KEYS), Where(None, ("camera",)))

    @property
    def view_from_world(self) -> np.ndarray:
        return look_at(self.eye, self.target, self.up)

    @property
    def clip_from_view(self) -> np.ndarray:
        return perspective(self.fov_y_deg, self.width / self.height, self.near, self.far)

    @property
    def clip_from_world(self) -> np.ndarray:
        return self.clip_from_view @ self.view_from_world


@dataclass(frozen=True)
class Light:
    """A shadow-casting light and its shadow camera.

    type: 'spot' (perspective frustum, aspect 1, ``fov_y_deg``), 'directional' (glOrtho box
        of half width ``half_extent`` placed at ``position`` looking at ``target``) or
        'point' (a six-face cube map of 90-degree faces centred at ``position``).
    size: world-space width of the square area light (spot; square spanned by the shadow
        camera's right and up axes) or diameter of a spherical light (point); 0 = point.
    angular_size_deg: directional only: angular width of the square light (0 = one direction).
    resolution: shadow-map side in texels (each cube face for point lights; each cascade).
    cascades: directional only: cascaded shadow maps (:class:`~shadowlab.core.cascades.Cascades`),
        or None for one map; the light's box is then only its depth slab and axes.
    depth_format: how the map's depth buffer stores window depth (DEPTH_FORMATS: 'float32',
        'unorm24', 'unorm16', 'float32_reversed'; see shadowlab.core.depthformat).
    """

    type: str
    position: np.ndarray
    target: np.ndarray | None = None
    up: np.ndarray = field(default_factory=lambda: np.array([0.0, 1.0, 0.0]))
    fov_y_deg: float = 60.0
    half_extent: float = 10.0
    near: float = 0.5
    far: float = 50.0
    resolution: int = 2048
    size: float = 0.0
    angular_size_deg: float = 0.0
    intensity: float = 1.0
    cascades: Cascades | None = None
    depth_format: str = "float32"

    def __post_init__(self):
        where = Where(None, ("light",))
        _check_light_type(self.type, where)
        if self.cascades is not None and not isinstance(self.cascades, Cascades):
            (where / "cascades").fail(f"must be a Cascades, got {type(self.cascades).__name__}")
        keys = LIGHT_KEYS_BY_TYPE[self.type]
        read_light(_document(self, keys + (("cascades",) if "cascades" not in keys else ())), where)

    @property
    def faces(self) -> int:
        """Number of shadow-map faces: 6 for a point light's cube map, else 1."""
        return 6 if self.type == "point" else 1

    def basis(self):
        """(right, up, forward) unit vectors of the shadow camera in world space (not point lights)."""
        return look_at_basis(self.position, self.target, self.up)

    @property
    def view_from_world(self) -> np.ndarray:
        """(faces, 4, 4) view matrices of the shadow camera (cube faces in GL order)."""
        if self.type == "point":
            return cube_face_views(self.position)
        return look_at(self.position, self.target, self.up)[None]

    @property
    def clip_from_view(self) -> np.ndarray:
        """The shadow camera's projection (4, 4): gluPerspective, or glOrtho for directional."""
        if self.type == "directional":
            h = self.half_extent
            return ortho(-h, h, -h, h, self.near, self.far)
        fov = 90.0 if self.type == "point" else self.fov_y_deg
        return perspective(fov, 1.0, self.near, self.far)


@dataclass
class Scene:
    """Camera, light, meshes and technique parameters; ``source`` is the scene file, if any."""

    camera: Camera
    light: Light
    meshes: list
    params: dict = field(default_factory=dict)
    source: str | None = None

    def __post_init__(self):
        if not isinstance(self.camera, Camera):
            raise SceneError(f"Scene.camera must be a Camera, got {type(self.camera).__name__}")
        if not isinstance(self.light, Light):
            raise SceneError(f"Scene.light must be a Light, got {type(self.light).__name__}")
        if not isinstance(self.meshes, list) or any(not isinstance(m, Mesh) for m in self.meshes):
            raise SceneError("Scene.meshes must be a list of Mesh (build them with build_mesh)")
        if self.light.cascades is not None:
            check_against_camera(self.light.cascades, self.camera, Where(self.source, ("light", "cascades")))
        if not isinstance(self.params, dict):
            raise ParameterError(f"Scene.params must be a table of technique name -> parameters, got "
                                 f"{type(self.params).__name__}")
        check_scene_params(self.params, "params")
        count = sum(len(m.faces) for m in self.meshes)
        if count > MAX_TRIANGLES:
            raise SceneError(f"the scene has {count:,} triangles, more than the {MAX_TRIANGLES:,} triangle ids "
                             f"(int32) can name")

    @cached_property
    def _soup(self):
        tris, normals, mesh_ids = [], [], []
        for index, mesh in enumerate(self.meshes):
            tris.append(mesh.vertices[mesh.faces])
            if mesh.smooth:
                normals.append(mesh.normals[mesh.faces])
            else:
                normals.append(np.repeat(face_normals(mesh.vertices, mesh.faces)[:, None, :], 3, axis=1))
            mesh_ids.append(np.full(len(mesh.faces), index, dtype=np.int32))
        if not tris:
            return np.zeros((0, 3, 3)), np.zeros((0, 3, 3)), np.zeros(0, dtype=np.int32)
        return np.concatenate(tris), np.concatenate(normals), np.concatenate(mesh_ids)

    def triangles(self) -> np.ndarray:
        """(T, 3, 3) float64 world-space triangle soup of all meshes in order; G-buffer
        ``triangle_id`` indexes it."""
        return self._soup[0]

    def corner_normals(self) -> np.ndarray:
        """(T, 3, 3) float64 unit shading normals at each triangle corner."""
        return self._soup[1]

    def triangle_mesh_id(self) -> np.ndarray:
        """(T,) int32 index into ``meshes`` of each triangle."""
        return self._soup[2]

    def albedos(self) -> np.ndarray:
        """(M, 3) float32 linear albedo of each mesh."""
        return np.array([m.albedo for m in self.meshes], dtype=np.float32).reshape(-1, 3)

    @cached_property
    def bounds(self) -> np.ndarray:
        """(2, 3) world-space bounding box of all geometry (the unit cube if there is none)."""
        tris = self.triangles()
        if len(tris) == 0:
            return np.array([[-0.5] * 3, [0.5] * 3])
        flat = tris.reshape(-1, 3)
        return np.stack([flat.min(axis=0), flat.max(axis=0)])

    @property
    def scale(self) -> float:
        """Diagonal of the bounding box of all geometry, in world units (>0): epsilons derive from it."""
        diag = float(np.linalg.norm(self.bounds[1] - self.bounds[0]))
        return diag if diag > 0 else 1.0

    def technique_params(self, technique: str, overrides: dict | None = None) -> dict:
        """This scene's parameters for ``technique`` updated by ``overrides``, checked, with defaults."""
        return check_params(technique, {**self.params.get(technique, {}), **(overrides or {})})

    @cached_property
    def digest(self) -> str:
        """SHA-256 of everything that determines the rendered buffers."""
        h = hashlib.sha256()
        # The arrays' own buffers are hashed (no bytes copies: a large soup is not duplicated).
        h.update(np.ascontiguousarray(self.triangles()))
        h.update(np.ascontiguousarray(self.corner_normals()))
        h.update(np.ascontiguousarray(self.triangle_mesh_id()))
        h.update(np.ascontiguousarray(self.albedos()))
        h.update(json.dumps(describe_camera(self.camera), sort_keys=True).encode())
        h.update(json.dumps(describe_light(self.light), sort_keys=True).encode())
        h.update(json.dumps(self.params, sort_keys=True, default=str).encode())
        return h.hexdigest()

    def require_triangles(self, what: str) -> None:
        """SceneError when the scene has no triangles (``meshes: []``) but ``what`` needs some."""
        if len(self.triangles()) == 0:
            raise SceneError(f"{escape(self.source or 'scene')}: meshes is empty: {what} needs at least one triangle")

    def degenerate_counts(self) -> dict:
        """{mesh index: number of degenerate triangles skipped} for meshes that had any."""
        return {i: m.degenerate_skipped for i, m in enumerate(self.meshes) if m.degenerate_skipped}


def describe_camera(camera: Camera) -> dict:
    return {"eye": list(map(float, camera.eye)), "target": list(map(float, camera.target)),
            "up": list(map(float, camera.up)), "fov_y_deg": camera.fov_y_deg, "width": camera.width,
            "height": camera.height, "near": camera.near, "far": camera.far}


def describe_light(light: Light) -> dict:
    out = {"type": light.type, "position": list(map(float, light.position)), "near": light.near,
           "far": light.far, "resolution": light.resolution, "intensity": light.intensity}
    if light.type != "point":
        out.update(target=list(map(float, light.target)), up=list(map(float, light.up)))
    if light.type == "spot":
        out["fov_y_deg"] = light.fov_y_deg
    if light.type == "directional":
        out.update(half_extent=light.half_extent, angular_size_deg=light.angular_size_deg)
        if light.cascades is not None:
            out["cascades"] = light.cascades.document()
    else:
        out["size"] = light.size
    if light.depth_format != "float32":
        # Only when set: the default keeps every scene digest as it was.
        out["depth_format"] = light.depth_format
    return out


CAMERA_KEYS = ("eye", "target", "up", "fov_y_deg", "width", "height", "near", "far")
LIGHT_KEYS = ("type", "position", "target", "up", "fov_y_deg", "half_extent", "near", "far",
              "resolution", "size", "angular_size_deg", "intensity", "cascades", "depth_format")
LIGHT_KEYS_BY_TYPE = {
    "spot": ("type", "position", "target", "up", "fov_y_deg", "near", "far", "resolution", "size", "intensity",
             "depth_format"),
    "directional": ("type", "position", "target", "up", "half_extent", "near", "far", "resolution",
                    "angular_size_deg", "intensity", "cascades", "depth_format"),
    "point": ("type", "position", "near", "far", "resolution", "size", "intensity", "depth_format"),
}
MESH_KEYS = ("path", "primitive", "size", "extents", "radius", "subdivisions", "transform", "albedo",
             "smooth", "name")
PRIMITIVE_KEYS = {"plane": ("size",), "box": ("extents",), "icosphere": ("radius", "subdivisions")}
TRANSFORM_KEYS = ("translate", "rotate_deg", "scale")
TOP_KEYS = ("camera", "light", "meshes", "params")


def _document(obj, keys) -> dict:
    """The scene-document view of a Camera's or Light's fields (arrays as lists), for its checks."""
    out = {}
    for key in keys:
        value = getattr(obj, key)
        if isinstance(value, Cascades):
            value = value.document()
        elif value is None and key == "cascades":
            continue
        out[key] = value.tolist() if isinstance(value, np.ndarray) else value
    return out


def _check_basis(position, target, up, where):
    try:
        look_at_basis(position, target, up)
    except SceneError as exc:
        where.fail(str(exc))


def read_camera(obj, where) -> dict:
    """The checked keyword arguments of a Camera from a scene document's ``camera`` table."""
    check_keys(obj, CAMERA_KEYS, ("eye", "target"), where)
    eye = vector(obj, "eye", where)
    target = vector(obj, "target", where)
    up = vector(obj, "up", where, default=[0.0, 1.0, 0.0])
    _check_basis(eye, target, up, where)
    near = number(obj, "near", where, default=0.1, lo=0, lo_open=True, hi=MAX_COORDINATE)
    far = number(obj, "far", where, default=100.0, lo=near, lo_open=True, hi=MAX_COORDINATE)
    kwargs = dict(eye=eye, target=target, up=up,
                  fov_y_deg=_fov(obj, where, 45.0),
                  width=number(obj, "width", where, default=1280, lo=1, hi=MAX_SIDE, integer=True),
                  height=number(obj, "height", where, default=720, lo=1, hi=MAX_SIDE, integer=True),
                  near=near, far=far)
    _check_depth_ratio(obj, near, far, where)
    _check_projection(perspective(kwargs["fov_y_deg"], kwargs["width"] / kwargs["height"], near, far), where)
    return kwargs


def _fov(obj, where, default) -> float:
    fov = number(obj, "fov_y_deg", where, default=default, lo=0, hi=180, lo_open=True, hi_open=True)
    if fov < MIN_FOV_DEG:
        (where / "fov_y_deg").fail(f"must be >= {MIN_FOV_DEG} degrees (a narrower view overflows the projection), "
                                   f"got {show(obj['fov_y_deg'])}")
    return fov


def _check_depth_ratio(obj, near, far, where):
    """A perspective projection's far / near is at most MAX_DEPTH_RATIO (float32 window depth)."""
    if far > MAX_DEPTH_RATIO * near:
        (where / ("near" if "near" in obj else "far")).fail(
            f"far / near is {far / near:.3g}, more than {MAX_DEPTH_RATIO:g}: a float32 depth buffer cannot separate "
            f"the depths (near {near:g}, far {far:g})")


def _check_projection(proj, where):
    if not np.all(np.isfinite(proj)):
        where.fail("near, far and the field of view give a projection that is not finite")


def parse_camera(obj, where) -> Camera:
    return Camera(**read_camera(obj, where))


def _check_light_type(kind, where):
    if not isinstance(kind, str) or kind not in LIGHT_TYPES:
        (where / "type").fail(f"unknown light type {show(kind)}{closest(kind, LIGHT_TYPES)}; "
                              f"choose one of {', '.join(LIGHT_TYPES)}")


def _depth_format(obj, where) -> str:
    value = obj.get("depth_format", "float32")
    if not isinstance(value, str) or value not in DEPTH_FORMATS:
        (where / "depth_format").fail(f"unknown depth format {show(value)}{closest(value, DEPTH_FORMATS)}; "
                                      f"choose one of {', '.join(DEPTH_FORMATS)}")
    return value


def read_light(obj, where) -> dict:
    """The checked keyword arguments of a Light from a scene document's ``light`` table."""
    check_keys(obj, LIGHT_KEYS, ("type", "position"), where)
    kind = obj["type"]
    _check_light_type(kind, where)
    for key in obj:
        if key not in LIGHT_KEYS_BY_TYPE[kind]:
            hint = " (directional lights take angular_size_deg)" if key == "size" else ""
            hint = " (cascaded shadow maps are for directional lights)" if key == "cascades" else hint
            (where / key).fail(f"'{key}' does not apply to a {kind} light{hint}")
    position = vector(obj, "position", where)
    near = number(obj, "near", where, default=0.5, lo=0, lo_open=True, hi=MAX_COORDINATE)
    far = number(obj, "far", where, default=50.0, lo=near, lo_open=True, hi=MAX_COORDINATE)
    kwargs = dict(type=kind, position=position, near=near, far=far,
                  resolution=number(obj, "resolution", where, default=2048, lo=1, hi=MAX_SIDE, integer=True),
                  intensity=number(obj, "intensity", where, default=1.0, lo=0, hi=MAX_COORDINATE),
                  depth_format=_depth_format(obj, where))
    if kind != "point":
        target = vector(obj, "target", where)
        up = vector(obj, "up", where, default=[0.0, 1.0, 0.0])
        _check_basis(position, target, up, where)
        kwargs.update(target=target, up=up)
    if kind != "directional":
        _check_depth_ratio(obj, near, far, where)
    if kind == "spot":
        kwargs["fov_y_deg"] = _fov(obj, where, 60.0)
        _check_projection(perspective(kwargs["fov_y_deg"], 1.0, near, far), where)
    if kind == "directional":
        kwargs["half_extent"] = number(obj, "half_extent", where, default=10.0, lo=0, lo_open=True,
                                       hi=MAX_COORDINATE)
        if kwargs["half_extent"] < MIN_HALF_EXTENT:
            (where / "half_extent").fail(f"must be >= {MIN_HALF_EXTENT:g} world units (a narrower box overflows the "
                                         f"projection), got {show(obj['half_extent'])}")
        kwargs["angular_size_deg"] = number(obj, "angular_size_deg", where, default=0.0, lo=0, hi=90, hi_open=True)
        h = kwargs["half_extent"]
        _check_projection(ortho(-h, h, -h, h, near, far), where)
        if obj.get("cascades") is not None:
            kwargs["cascades"] = read_cascades(obj["cascades"], where / "cascades")
    else:
        kwargs["size"] = number(obj, "size", where, default=0.0, lo=0, hi=MAX_COORDINATE)
    if kind == "point":
        _check_projection(perspective(90.0, 1.0, near, far), where)
    return kwargs


def parse_light(obj, where) -> Light:
    return Light(**read_light(obj, where))


def _rotation(rx, ry, rz):
    """Rotation about X, then Y, then Z (degrees, right-handed): R = Rz @ Ry @ Rx."""
    ax, ay, az = np.radians([rx, ry, rz])
    cx, sx, cy, sy, cz, sz = np.cos(ax), np.sin(ax), np.cos(ay), np.sin(ay), np.cos(az), np.sin(az)
    rot_x = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    rot_y = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rot_z = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rot_z @ rot_y @ rot_x


def parse_transform(value, where) -> np.ndarray:
    """A 4x4 world_from_object matrix from a row-major 4x4 list or a translate/rotate/scale table.

    The table form is M = T @ Rz @ Ry @ Rx @ S (scale first, then rotate about X, Y, Z, then translate).
    A matrix must be affine (bottom row [0, 0, 0, 1]) and not singular; entries are numbers.
    """
    if isinstance(value, list):
        m = matrix(value, where, limit=MAX_SCALE)
        if abs(np.linalg.det(m[:3, :3])) == 0.0:
            where.fail("transform matrix is singular")
        if not np.array_equal(m[3], [0.0, 0.0, 0.0, 1.0]):
            where.fail(f"the bottom row must be [0, 0, 0, 1] (an affine transform), got {show(m[3].tolist())}")
        return m
    check_keys(value, TRANSFORM_KEYS, (), where)
    m = np.eye(4)
    scale = value.get("scale", 1.0)
    if isinstance(scale, (int, float)) and not isinstance(scale, bool):
        s = np.full(3, number(value, "scale", where, default=1.0, lo=-MAX_SCALE, hi=MAX_SCALE))
    else:
        s = vector(value, "scale", where, limit=MAX_SCALE)
    if np.any(s == 0):
        (where / "scale").fail("scale must not be zero")
    rot = _rotation(*vector(value, "rotate_deg", where, default=[0.0, 0.0, 0.0], limit=MAX_ANGLE_DEG))
    m[:3, :3] = rot @ np.diag(s)
    m[:3, 3] = vector(value, "translate", where, default=[0.0, 0.0, 0.0])
    return m


def parse_albedo(obj, where):
    if "albedo" not in obj:
        return np.array([0.8, 0.8, 0.8], dtype=np.float32)
    value = obj["albedo"]
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        arr = np.full(3, number(obj, "albedo", where, lo=0, hi=1))
    else:
        arr = vector(obj, "albedo", where, limit=np.inf)
        if np.any(arr < 0) or np.any(arr > 1):
            (where / "albedo").fail(f"must be in [0, 1], got {arr.tolist()}")
    return arr.astype(np.float32)


def parse_mesh(obj, where, base_dir: Path, triangles_before: int = 0) -> Mesh:
    """One ``meshes`` entry as a world-space Mesh; the scene's triangles so far plus this mesh's
    must fit in memory (checked before a primitive is created or a file's mesh is built)."""
    check_keys(obj, MESH_KEYS, (), where)
    if ("path" in obj) == ("primitive" in obj):
        where.fail("each mesh needs exactly one of 'path' or 'primitive'")
    if "primitive" in obj:
        kind = obj["primitive"]
        if not isinstance(kind, str) or kind not in PRIMITIVES:
            (where / "primitive").fail(f"unknown primitive {show(kind)}{closest(kind, PRIMITIVES)}; "
                                       f"choose one of {', '.join(PRIMITIVES)}")
        for key in ("size", "extents", "radius", "subdivisions"):
            if key in obj and key not in PRIMITIVE_KEYS[kind]:
                (where / key).fail(f"'{key}' does not apply to a {kind}")
        check_triangles(triangles_before + primitive_triangles(kind, obj, where), str(where))
        vertices, faces = make_primitive(kind, obj, where)
        default_smooth, name = kind == "icosphere", obj.get("name", kind)
    else:
        for key in ("size", "extents", "radius", "subdivisions"):
            if key in obj:
                (where / key).fail(f"'{key}' applies to primitives only")
        if not isinstance(obj["path"], str):
            (where / "path").fail("must be a string")
        path = Path(obj["path"])
        path = path if path.is_absolute() else base_dir / path
        vertices, faces = load_mesh_file(path, where)
        check_triangles(triangles_before + len(faces), str(where))
        default_smooth, name = True, obj.get("name", path.name)
    world_from_object = parse_transform(obj["transform"], where / "transform") if "transform" in obj else np.eye(4)
    smooth = obj.get("smooth", default_smooth)
    if not isinstance(smooth, bool):
        (where / "smooth").fail(f"must be true or false, got {show(smooth)}")
    if not isinstance(name, str):
        (where / "name").fail(f"must be a string, got {show(name)}")
    return build_mesh(vertices, faces, world_from_object, parse_albedo(obj, where), smooth, name, where)


def scene_from_dict(data, source=None, base_dir=None) -> Scene:
    """Build a :class:`Scene` from the parsed JSON/TOML document (see docs/scene-format.md)."""
    where = Where(source)
    check_depth(data, source)
    check_keys(data, TOP_KEYS, ("camera", "light", "meshes"), where)
    camera = parse_camera(data["camera"], where / "camera")
    light = parse_light(data["light"], where / "light")
    meshes_obj = data["meshes"]
    if not isinstance(meshes_obj, list):
        (where / "meshes").fail("must be a list of meshes")
    params = data.get("params", {})
    if not isinstance(params, dict):
        (where / "params").fail("must be a table of technique name -> parameters")
    check_scene_params(params, str(where / "params"))
    if base_dir is not None and not isinstance(base_dir, (str, os.PathLike)):
        raise SceneError(f"base_dir must be a path, got {type(base_dir).__name__}")
    base = Path(base_dir) if base_dir is not None else Path.cwd()
    meshes, triangles = [], 0
    for i, m in enumerate(meshes_obj):
        meshes.append(parse_mesh(m, where / "meshes" / i, base, triangles))
        triangles += len(meshes[-1].faces)
    return Scene(camera=camera, light=light, meshes=meshes, params=params, source=source)


def load_scene(path) -> Scene:
    """Load a scene file (``.json`` or ``.toml``); raises SceneError/MeshError naming the problem."""
    if not isinstance(path, (str, os.PathLike)):
        raise SceneError(f"a scene file is named by a path, got {type(path).__name__}")
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".json", ".toml") and not file_problem(path):
        raise SceneError(escape(f"{path}: unknown scene file type '{suffix}' (use .json or .toml)"))
    data = read_regular_file(path, "scene file")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SceneError(escape(f"{path}: cannot read scene file: not UTF-8 text ({exc.reason} at byte "
                                f"{exc.start})")) from None
    doc = parse_toml(text, path) if suffix == ".toml" else parse_json(text, path)
    return scene_from_dict(doc, source=str(path), base_dir=path.parent)
