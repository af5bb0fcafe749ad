"""Meshes: primitives, mesh files and their validation into world-space triangle lists.

A :class:`Mesh` is already in world space, with degenerate triangles removed (counted) and
welded vertex normals for smooth shading; it is checked when constructed (shapes, finite
coordinates within MAX_COORDINATE, face indices in range), so a Scene built of Meshes never
indexes out of bounds. shadowlab.core.meshops builds the primitives, welds and finds the
normals (trimesh's algorithms, without importing trimesh); trimesh reads mesh files.
"""
from __future__ import annotations

import numbers
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..vocab.constants import MAX_COORDINATE, MAX_SUBDIVISIONS
from ..vocab.errors import MeshError, escape, show
from .document import Where, file_problem, is_real, number, vector
from .meshops import box, icosphere, welded_normals

PRIMITIVES = ("plane", "box", "icosphere")
# Triangles of each primitive (an icosphere of subdivision n has 20 * 4**n).
PRIMITIVE_TRIANGLES = {"plane": 2, "box": 12}
# A triangle whose area is below this fraction of its longest edge squared is degenerate
# (about float64's resolution): it is skipped, counted and reported.
DEGENERATE_AREA_REL = 1e-14
# A binary STL: an 80-byte header, a uint32 triangle count, then 50 bytes per triangle.
STL_HEADER_BYTES, STL_TRIANGLE_BYTES = 84, 50


@dataclass
class Mesh:
    """One mesh of the scene, already in world space.

    vertices: (V, 3) float64 world positions; faces: (F, 3) int64 (degenerate ones removed);
    normals: (V, 3) float64 unit vertex normals used for smooth shading.
    """

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    albedo: np.ndarray
    smooth: bool = True
    name: str = "mesh"
    watertight: bool = False
    degenerate_skipped: int = 0

    def __post_init__(self):
        check_mesh(self)


def check_mesh(mesh: Mesh, where=None) -> None:
    """MeshError unless ``mesh``'s arrays are what the soup and the kernels index."""
    label = where if where is not None else f"mesh {show(mesh.name)}"

    def fail(message):
        raise MeshError(escape(f"{label}: {message}"))

    v, f, n = mesh.vertices, mesh.faces, mesh.normals
    if not isinstance(mesh.name, str):
        fail(f"name must be a string, got {show(mesh.name)}")
    for attr, a in (("vertices", v), ("normals", n)):
        if not isinstance(a, np.ndarray) or a.ndim != 2 or a.shape[1:] != (3,) or a.dtype.kind != "f":
            fail(f"{attr} must be a (V, 3) float array, got {show(getattr(a, 'dtype', type(a).__name__))} "
                 f"{np.shape(a)}")
    if n.shape != v.shape:
        fail(f"normals {n.shape} must match vertices {v.shape}")
    if not isinstance(f, np.ndarray) or f.ndim != 2 or f.shape[1:] != (3,) or f.dtype.kind not in "iu" or not len(f):
        fail(f"faces must be a non-empty (F, 3) integer array, got {show(getattr(f, 'dtype', type(f).__name__))} "
             f"{np.shape(f)}")
    if not (np.all(np.isfinite(v)) and np.all(np.isfinite(n))):
        fail("vertices and normals must be finite")
    if v.size and max(-v.min(), v.max()) > MAX_COORDINATE:
        fail(f"vertices must be within +-{MAX_COORDINATE:g} world units")
    if int(f.min()) < 0 or int(f.max()) >= len(v):
        fail(f"face indices must be in [0, {len(v)})")
    albedo = np.asarray(mesh.albedo) if not isinstance(mesh.albedo, str) else None
    if albedo is None or albedo.shape != (3,) or albedo.dtype.kind not in "fiu" or \
            not (np.all(albedo >= 0) and np.all(albedo <= 1)):
        fail(f"albedo must be 3 numbers in [0, 1], got {show(mesh.albedo)}")
    if not isinstance(mesh.smooth, (bool, np.bool_)):
        fail(f"smooth must be true or false, got {show(mesh.smooth)}")


def face_normals(vertices, faces):
    """(F, 3) unit face normals of triangles ``faces`` over ``vertices`` (0 for degenerate ones)."""
    n = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]])
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.where(length > 0, length, 1.0)


def primitive_triangles(kind, obj, where) -> int:
    """Triangles the primitive ``kind`` of document ``obj`` will have, known before it is built."""
    if kind == "icosphere":
        return 20 * 4 ** _subdivisions(obj, where)
    return PRIMITIVE_TRIANGLES[kind]


def _subdivisions(obj, where) -> int:
    return number(obj, "subdivisions", where, default=3, lo=0, hi=MAX_SUBDIVISIONS, integer=True)


def make_primitive(kind, obj, where):
    """Vertices and faces of a primitive, centred at the origin (see docs/scene-format.md)."""
    if kind == "plane":
        size = obj.get("size", 1.0)
        if isinstance(size, list):
            sx, sz = vector(obj, "size", where, length=2)
        else:
            sx = sz = number(obj, "size", where, default=1.0, hi=MAX_COORDINATE)
        if sx <= 0 or sz <= 0:
            (where / "size").fail(f"must be > 0, got {show(size)}")
        hx, hz = sx / 2, sz / 2
        # One quad in XZ with normal +Y: counter-clockwise seen from above.
        vertices = np.array([[-hx, 0, -hz], [-hx, 0, hz], [hx, 0, hz], [hx, 0, -hz]], dtype=np.float64)
        faces = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int64)
        return vertices, faces
    if kind == "box":
        extents = vector(obj, "extents", where, default=[1.0, 1.0, 1.0])
        if np.any(extents <= 0):
            (where / "extents").fail(f"must all be > 0, got {extents.tolist()}")
        return box(extents)
    radius = number(obj, "radius", where, default=1.0, lo=0, lo_open=True, hi=MAX_COORDINATE)
    return icosphere(_subdivisions(obj, where), radius)


def _stl_problem(path: Path) -> str | None:
    """Why a binary STL file cannot be right (its header's triangle count against its size), or None."""
    try:
        with open(path, "rb") as f:
            head = f.read(STL_HEADER_BYTES)
            size = path.stat().st_size
    except OSError as exc:
        return f"cannot be read: {exc.strerror}"
    if head[:5].lower() == b"solid" and b"\0" not in head:
        return None  # ASCII STL: trimesh parses it
    if len(head) < STL_HEADER_BYTES:
        return f"is {size} bytes, shorter than a binary STL header ({STL_HEADER_BYTES} bytes)"
    count = struct.unpack("<I", head[80:84])[0]
    expected = STL_HEADER_BYTES + STL_TRIANGLE_BYTES * count
    if size != expected:
        return (f"is not a valid binary STL: its header declares {count:,} triangles ({expected:,} bytes) but the "
                f"file has {size:,} bytes (truncated or corrupt)")
    return None


def load_mesh_file(path: Path, where):
    """Vertices and faces of any file trimesh reads; MeshError on anything unusable."""
    import trimesh  # only for mesh files: its import takes ~1 s (shadowlab.core.meshops)

    problem = file_problem(path)
    if problem:
        where.fail(f"mesh file {path} {problem}", MeshError)
    if path.suffix.lower() == ".stl":
        problem = _stl_problem(path)
        if problem:
            where.fail(f"mesh file {path} {problem}", MeshError)
    try:
        loaded = trimesh.load(str(path), force="mesh", process=False)
    except ImportError as exc:  # a fallback reader of a file trimesh could not parse needs an extra module
        where.fail(f"cannot read mesh file {path}: not a mesh file trimesh can parse (it fell back to a reader "
                   f"that needs the missing module '{exc.name}'; the file is probably corrupt)", MeshError)
    except Exception as exc:  # trimesh raises many types for unreadable files
        where.fail(f"cannot read mesh file {path}: {exc}".splitlines()[0], MeshError)
    vertices = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), dtype=np.float64)
    faces = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))), dtype=np.int64)
    if len(faces) == 0 or len(vertices) == 0:
        where.fail(f"mesh file {path} has no triangles", MeshError)
    return vertices, faces


def _integer_faces(faces, where) -> np.ndarray:
    faces = np.asarray(faces)
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        where.fail(f"faces must be a non-empty (F, 3) array, got {faces.shape}", MeshError)
    if faces.dtype.kind not in "iu":
        if faces.dtype.kind != "f" or not np.all(np.isfinite(faces)) or not np.all(faces == np.round(faces)):
            where.fail(f"face indices must be integers, got dtype {faces.dtype}", MeshError)
    return faces


def build_mesh(vertices, faces, world_from_object, albedo, smooth, name, where=None) -> Mesh:
    """Validate, transform to world space and drop degenerate triangles of one mesh."""
    if where is None:
        where = Where(None, (f"mesh {show(name)}",))
    vertices = np.asarray(vertices)
    if vertices.ndim != 2 or vertices.shape[1:] != (3,) or vertices.dtype.kind not in "fiu":
        where.fail(f"vertices must be (V, 3) numbers, got {vertices.dtype} {vertices.shape}", MeshError)
    vertices = vertices.astype(np.float64)
    faces = _integer_faces(faces, where)
    m = np.asarray(world_from_object)
    if m.shape != (4, 4) or m.dtype.kind not in "fiu" or not np.all(np.isfinite(m)):
        where.fail("world_from_object must be a finite 4x4 matrix", MeshError)
    m = m.astype(np.float64)
    bad = ~np.all(np.isfinite(vertices), axis=1)
    if bad.any():
        where.fail(f"vertex {int(np.flatnonzero(bad)[0])} is NaN or infinite "
                   f"({int(bad.sum())} such vertices)", MeshError)
    out_of_range = (faces < 0) | (faces >= len(vertices))
    if out_of_range.any():
        f = int(np.flatnonzero(out_of_range.any(axis=1))[0])
        where.fail(f"triangle {f} has a vertex index out of range [0, {len(vertices)}): {faces[f].tolist()}",
                   MeshError)
    faces = faces.astype(np.int64)
    with np.errstate(over="ignore", invalid="ignore"):
        world = vertices @ m[:3, :3].T + m[:3, 3]
    reach = np.max(np.abs(world), axis=1) if len(world) else np.zeros(0)
    far_out = ~(reach <= MAX_COORDINATE)  # NaN and inf included
    if far_out.any():
        i = int(np.flatnonzero(far_out)[0])
        where.fail(f"vertex {i} is at {show(world[i].tolist())} in world space, beyond +-{MAX_COORDINATE:g} "
                   f"world units ({int(far_out.sum())} such vertices; check the file's units and the transform)",
                   MeshError)
    # Degenerate triangles: repeated indices or (near-)zero area in world space.
    e1 = world[faces[:, 1]] - world[faces[:, 0]]
    e2 = world[faces[:, 2]] - world[faces[:, 0]]
    e3 = world[faces[:, 2]] - world[faces[:, 1]]
    area2 = np.linalg.norm(np.cross(e1, e2), axis=1)
    longest2 = np.max(np.stack([np.sum(e * e, axis=1) for e in (e1, e2, e3)]), axis=0)
    degenerate = (area2 <= DEGENERATE_AREA_REL * longest2) | (faces[:, 0] == faces[:, 1]) | \
                 (faces[:, 1] == faces[:, 2]) | (faces[:, 0] == faces[:, 2])
    kept = faces[~degenerate]
    if len(kept) == 0:
        where.fail(f"all {len(faces)} triangles are degenerate (zero area)", MeshError)
    if not isinstance(smooth, (bool, np.bool_)):
        where.fail(f"smooth must be true or false, got {show(smooth)}", MeshError)
    albedo = np.asarray(albedo, dtype=np.float32) if all(is_real(a) for a in np.ravel(albedo)) else albedo
    # Vertex normals and the watertight test need welded vertices (seams in OBJ files).
    vertex_normals, watertight = welded_normals(world, kept)
    return Mesh(vertices=world, faces=kept, normals=vertex_normals, albedo=albedo, smooth=bool(smooth), name=name,
                watertight=watertight, degenerate_skipped=int(degenerate.sum()))
