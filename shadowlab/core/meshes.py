"""Meshes: primitives, mesh files and their validation into world-space triangle lists.

A :class:`Mesh` is already in world space, with degenerate triangles removed (counted) and
welded vertex normals for smooth shading. trimesh builds the primitives and reads files.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..vocab.constants import MAX_SUBDIVISIONS
from ..vocab.errors import MeshError
from .document import number, vector

PRIMITIVES = ("plane", "box", "icosphere")
# A triangle whose area is below this fraction of its longest edge squared is degenerate
# (about float64's resolution): it is skipped, counted and reported.
DEGENERATE_AREA_REL = 1e-14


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


def face_normals(vertices, faces):
    """(F, 3) unit face normals of triangles ``faces`` over ``vertices`` (0 for degenerate ones)."""
    n = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]])
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.where(length > 0, length, 1.0)


def make_primitive(kind, obj, where):
    """Vertices and faces of a primitive, centred at the origin (see docs/scene-format.md)."""
    import trimesh

    if kind == "plane":
        size = obj.get("size", 1.0)
        if isinstance(size, list):
            sx, sz = vector(obj, "size", where, length=2)
        else:
            sx = sz = number(obj, "size", where, default=1.0)
        if sx <= 0 or sz <= 0:
            (where / "size").fail(f"must be > 0, got {size!r}")
        hx, hz = sx / 2, sz / 2
        # One quad in XZ with normal +Y: counter-clockwise seen from above.
        vertices = np.array([[-hx, 0, -hz], [-hx, 0, hz], [hx, 0, hz], [hx, 0, -hz]], dtype=np.float64)
        faces = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int64)
        return vertices, faces
    if kind == "box":
        extents = vector(obj, "extents", where, default=[1.0, 1.0, 1.0])
        if np.any(extents <= 0):
            (where / "extents").fail(f"must all be > 0, got {extents.tolist()}")
        mesh = trimesh.creation.box(extents=extents)
    else:
        radius = number(obj, "radius", where, default=1.0, lo=0, lo_open=True)
        subdivisions = number(obj, "subdivisions", where, default=3, lo=0, hi=MAX_SUBDIVISIONS, integer=True)
        mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def load_mesh_file(path: Path, where):
    """Vertices and faces of any file trimesh reads; MeshError on anything unusable."""
    import trimesh

    if not path.is_file():
        where.fail(f"mesh file not found: {path}", MeshError)
    try:
        loaded = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for unreadable files
        where.fail(f"cannot read mesh file {path}: {exc}".splitlines()[0], MeshError)
    vertices = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), dtype=np.float64)
    faces = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))), dtype=np.int64)
    if len(faces) == 0 or len(vertices) == 0:
        where.fail(f"mesh file {path} has no triangles", MeshError)
    return vertices, faces


def build_mesh(vertices, faces, world_from_object, albedo, smooth, name, where) -> Mesh:
    """Validate, transform to world space and drop degenerate triangles of one mesh."""
    import trimesh

    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        where.fail(f"vertices must be (V, 3), got {vertices.shape}", MeshError)
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        where.fail(f"faces must be a non-empty (F, 3) array, got {faces.shape}", MeshError)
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
    world = vertices @ world_from_object[:3, :3].T + world_from_object[:3, 3]
    if not np.all(np.isfinite(world)):
        where.fail("vertices are not finite after the transform", MeshError)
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
    # Vertex normals and the watertight test need welded vertices (seams in OBJ files).
    welded = trimesh.Trimesh(world, kept, process=True)
    normals = np.asarray(welded.vertex_normals, dtype=np.float64)
    # Map each original vertex to its welded normal through the nearest welded vertex.
    vertex_normals = normals[_weld_map(world, np.asarray(welded.vertices))]
    return Mesh(vertices=world, faces=kept, normals=vertex_normals, albedo=albedo, smooth=smooth, name=name,
                watertight=bool(welded.is_watertight), degenerate_skipped=int(degenerate.sum()))


def _weld_map(original, welded):
    """Index of the welded vertex equal (to trimesh's merge tolerance) to each original vertex."""
    from scipy.spatial import cKDTree

    _, index = cKDTree(welded).query(original)
    return index
