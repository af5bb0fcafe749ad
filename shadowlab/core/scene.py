"""Scenes: plain dataclasses, and the loader of the JSON/TOML scene format.

The format is documented in docs/scene-format.md; every rule enforced here is listed there.
All positions are world-space (OpenGL right-handed, Y up by convention); angles in degrees.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from ..vocab.constants import LIGHT_TYPES, MAX_SIDE
from ..vocab.errors import SceneError, closest
from ..vocab.params import check_params, check_scene_params
from ..vocab.transforms import cube_face_views, look_at, look_at_basis, ortho, perspective
from .document import Where, check_keys, number, vector
from .meshes import PRIMITIVES, Mesh, build_mesh, face_normals, load_mesh_file, make_primitive

_Where = Where  # the name tests/test_bad_input.py uses

try:  # Python 3.11+
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib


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
    resolution: shadow-map side in texels (each cube face for point lights).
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
        h.update(np.ascontiguousarray(self.triangles()).tobytes())
        h.update(np.ascontiguousarray(self.corner_normals()).tobytes())
        h.update(np.ascontiguousarray(self.triangle_mesh_id()).tobytes())
        h.update(self.albedos().tobytes())
        h.update(json.dumps(describe_camera(self.camera), sort_keys=True).encode())
        h.update(json.dumps(describe_light(self.light), sort_keys=True).encode())
        h.update(json.dumps(self.params, sort_keys=True, default=str).encode())
        return h.hexdigest()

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
    else:
        out["size"] = light.size
    return out


CAMERA_KEYS = ("eye", "target", "up", "fov_y_deg", "width", "height", "near", "far")
LIGHT_KEYS = ("type", "position", "target", "up", "fov_y_deg", "half_extent", "near", "far",
              "resolution", "size", "angular_size_deg", "intensity")
LIGHT_KEYS_BY_TYPE = {
    "spot": ("type", "position", "target", "up", "fov_y_deg", "near", "far", "resolution", "size", "intensity"),
    "directional": ("type", "position", "target", "up", "half_extent", "near", "far", "resolution",
                    "angular_size_deg", "intensity"),
    "point": ("type", "position", "near", "far", "resolution", "size", "intensity"),
}
MESH_KEYS = ("path", "primitive", "size", "extents", "radius", "subdivisions", "transform", "albedo",
             "smooth", "name")
PRIMITIVE_KEYS = {"plane": ("size",), "box": ("extents",), "icosphere": ("radius", "subdivisions")}
TRANSFORM_KEYS = ("translate", "rotate_deg", "scale")
TOP_KEYS = ("camera", "light", "meshes", "params")


def parse_camera(obj, where) -> Camera:
    check_keys(obj, CAMERA_KEYS, ("eye", "target"), where)
    eye = vector(obj, "eye", where)
    target = vector(obj, "target", where)
    up = vector(obj, "up", where, default=[0.0, 1.0, 0.0])
    try:
        look_at_basis(eye, target, up)
    except SceneError as exc:
        where.fail(str(exc))
    near = number(obj, "near", where, default=0.1, lo=0, lo_open=True)
    far = number(obj, "far", where, default=100.0, lo=near, lo_open=True)
    return Camera(eye=eye, target=target, up=up,
                  fov_y_deg=number(obj, "fov_y_deg", where, default=45.0, lo=0, hi=180, lo_open=True, hi_open=True),
                  width=number(obj, "width", where, default=1280, lo=1, hi=MAX_SIDE, integer=True),
                  height=number(obj, "height", where, default=720, lo=1, hi=MAX_SIDE, integer=True),
                  near=near, far=far)


def parse_light(obj, where) -> Light:
    check_keys(obj, LIGHT_KEYS, ("type", "position"), where)
    kind = obj["type"]
    if kind not in LIGHT_TYPES:
        (where / "type").fail(f"unknown light type {kind!r}{closest(kind, LIGHT_TYPES)}; "
                              f"choose one of {', '.join(LIGHT_TYPES)}")
    for key in obj:
        if key not in LIGHT_KEYS_BY_TYPE[kind]:
            hint = " (directional lights take angular_size_deg)" if key == "size" else ""
            (where / key).fail(f"'{key}' does not apply to a {kind} light{hint}")
    position = vector(obj, "position", where)
    near = number(obj, "near", where, default=0.5, lo=0, lo_open=True)
    far = number(obj, "far", where, default=50.0, lo=near, lo_open=True)
    kwargs = dict(type=kind, position=position, near=near, far=far,
                  resolution=number(obj, "resolution", where, default=2048, lo=1, hi=MAX_SIDE, integer=True),
                  intensity=number(obj, "intensity", where, default=1.0, lo=0))
    if kind != "point":
        target = vector(obj, "target", where)
        up = vector(obj, "up", where, default=[0.0, 1.0, 0.0])
        try:
            look_at_basis(position, target, up)
        except SceneError as exc:
            where.fail(str(exc))
        kwargs.update(target=target, up=up)
    if kind == "spot":
        kwargs["fov_y_deg"] = number(obj, "fov_y_deg", where, default=60.0, lo=0, hi=180, lo_open=True, hi_open=True)
    if kind == "directional":
        kwargs["half_extent"] = number(obj, "half_extent", where, default=10.0, lo=0, lo_open=True)
        kwargs["angular_size_deg"] = number(obj, "angular_size_deg", where, default=0.0, lo=0, hi=90, hi_open=True)
    else:
        kwargs["size"] = number(obj, "size", where, default=0.0, lo=0)
    return Light(**kwargs)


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
    """
    if isinstance(value, list):
        if len(value) != 4 or any(not isinstance(r, list) or len(r) != 4 for r in value):
            where.fail("a transform matrix must be 4 rows of 4 numbers (row-major)")
        try:
            m = np.array(value, dtype=np.float64)
        except (TypeError, ValueError):
            where.fail("a transform matrix must be 4 rows of 4 numbers (row-major)")
        if not np.all(np.isfinite(m)):
            where.fail("transform matrix must be finite")
        if abs(np.linalg.det(m[:3, :3])) == 0.0:
            where.fail("transform matrix is singular")
        return m
    check_keys(value, TRANSFORM_KEYS, (), where)
    m = np.eye(4)
    scale = value.get("scale", 1.0)
    if isinstance(scale, (int, float)) and not isinstance(scale, bool):
        s = np.full(3, number(value, "scale", where, default=1.0))
    else:
        s = vector(value, "scale", where)
    if np.any(s == 0):
        (where / "scale").fail("scale must not be zero")
    rot = _rotation(*vector(value, "rotate_deg", where, default=[0.0, 0.0, 0.0]))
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
        arr = vector(obj, "albedo", where)
        if np.any(arr < 0) or np.any(arr > 1):
            (where / "albedo").fail(f"must be in [0, 1], got {arr.tolist()}")
    return arr.astype(np.float32)


def parse_mesh(obj, where, base_dir: Path) -> Mesh:
    check_keys(obj, MESH_KEYS, (), where)
    if ("path" in obj) == ("primitive" in obj):
        where.fail("each mesh needs exactly one of 'path' or 'primitive'")
    if "primitive" in obj:
        kind = obj["primitive"]
        if kind not in PRIMITIVES:
            (where / "primitive").fail(f"unknown primitive {kind!r}{closest(kind, PRIMITIVES)}; "
                                       f"choose one of {', '.join(PRIMITIVES)}")
        for key in ("size", "extents", "radius", "subdivisions"):
            if key in obj and key not in PRIMITIVE_KEYS[kind]:
                (where / key).fail(f"'{key}' does not apply to a {kind}")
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
        default_smooth, name = True, obj.get("name", path.name)
    world_from_object = parse_transform(obj["transform"], where / "transform") if "transform" in obj else np.eye(4)
    smooth = obj.get("smooth", default_smooth)
    if not isinstance(smooth, bool):
        (where / "smooth").fail(f"must be true or false, got {smooth!r}")
    if not isinstance(name, str):
        (where / "name").fail("must be a string")
    return build_mesh(vertices, faces, world_from_object, parse_albedo(obj, where), smooth, name, where)


def scene_from_dict(data, source=None, base_dir=None) -> Scene:
    """Build a :class:`Scene` from the parsed JSON/TOML document (see docs/scene-format.md)."""
    where = Where(source)
    check_keys(data, TOP_KEYS, ("camera", "light", "meshes"), where)
    camera = parse_camera(data["camera"], where / "camera")
    light = parse_light(data["light"], where / "light")
    meshes_obj = data["meshes"]
    if not isinstance(meshes_obj, list):
        (where / "meshes").fail("must be a list of meshes")
    base = Path(base_dir) if base_dir is not None else Path.cwd()
    meshes = [parse_mesh(m, where / "meshes" / i, base) for i, m in enumerate(meshes_obj)]
    params = data.get("params", {})
    if not isinstance(params, dict):
        (where / "params").fail("must be a table of technique name -> parameters")
    check_scene_params(params, str(where / "params"))
    return Scene(camera=camera, light=light, meshes=meshes, params=params, source=source)


def load_scene(path) -> Scene:
    """Load a scene file (``.json`` or ``.toml``); raises SceneError/MeshError naming the problem."""
    path = Path(path)
    if not path.is_file():
        raise SceneError(f"{path}: scene file not found")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SceneError(f"{path}: cannot read scene file: {exc}") from None
    suffix = path.suffix.lower()
    if suffix == ".toml":
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            message = str(exc)
            if "end of document" in message:  # Python < 3.14 gives no line for this case
                message = message.replace("at end of document", f"at line {len(text.splitlines())}, the end of the file")
            raise SceneError(f"{path}: invalid TOML: {message}") from None
    elif suffix == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise SceneError(f"{path}: invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}") from None
    else:
        raise SceneError(f"{path}: unknown scene file type '{suffix}' (use .json or .toml)")
    return scene_from_dict(data, source=str(path), base_dir=path.parent)
