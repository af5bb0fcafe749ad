"""The mesh operations a scene needs from trimesh, in NumPy: the box and icosphere
primitives, vertex welding, smooth vertex normals and the watertight test.

Importing trimesh costs about a second (it imports scipy.spatial, scipy.sparse and its
ray, voxel and path modules), more than a warm ``shadowlab demo`` renders. These functions
do what ``trimesh.creation.box`` / ``icosphere`` and ``trimesh.Trimesh(v, f, process=True)``
(``vertices``, ``vertex_normals``, ``is_watertight``) do for shadowlab (trimesh 4.x, MIT
licence), with the same NumPy expressions in the same order, so every array is the same to
the bit (tests/test_meshops.py checks them against trimesh itself). trimesh still reads
mesh files (shadowlab.core.meshes.load_mesh_file).
"""
from __future__ import annotations

import numpy as np

#: trimesh's merge tolerance: vertices equal after rounding to 10**-MERGE_DIGITS are one.
MERGE_DIGITS = 8
#: Vectors shorter than this are zero when normalised (trimesh's tol.zero).
ZERO_LENGTH = float(np.finfo(np.float64).resolution * 100)
#: A triangle with a corner angle below this (radians) weighs nothing in a vertex normal.
MIN_ANGLE = 1e-8

#: The unit cube [0, 1]^3 and its 12 triangles (trimesh's resources/creation.json).
BOX_VERTICES = ((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, 1.0, 0.0), (0.0, 1.0, 1.0), (1.0, 0.0, 0.0),
                (1.0, 0.0, 1.0), (1.0, 1.0, 0.0), (1.0, 1.0, 1.0))
BOX_FACES = ((1, 3, 0), (4, 1, 0), (0, 3, 2), (2, 4, 0), (1, 7, 3), (5, 1, 4), (5, 7, 1), (3, 7, 2), (6, 4, 2),
             (2, 7, 6), (6, 5, 4), (7, 5, 6))
#: The icosahedron inscribed in the unit sphere, the icosphere's start (same file).
_A, _B = 0.5257311121191336, 0.85065080835204
ICOSAHEDRON_VERTICES = ((-_A, _B, 0.0), (_A, _B, 0.0), (-_A, -_B, 0.0), (_A, -_B, 0.0), (0.0, -_A, _B), (0.0, _A, _B),
                        (0.0, -_A, -_B), (0.0, _A, -_B), (_B, 0.0, -_A), (_B, 0.0, _A), (-_B, 0.0, -_A),
                        (-_B, 0.0, _A))
ICOSAHEDRON_FACES = ((0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2),
                     (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5),
                     (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1))


# ---------------------------------------------------------------------------------------
# Primitives


def box(extents) -> tuple:
    """(8, 3) float64 vertices and (12, 3) int64 faces of a box of ``extents`` (3,) centred
    at the origin (``trimesh.creation.box(extents=extents)``)."""
    vertices = np.array(BOX_VERTICES, order="C", dtype=np.float64)
    vertices -= 0.5
    vertices *= np.asanyarray(extents, dtype=np.float64)
    return vertices, np.array(BOX_FACES, order="C", dtype=np.int64)


def _sorted_edges(faces: np.ndarray) -> np.ndarray:
    """(3F, 2) each face's edges (0-1, 1-2, 2-0), each with its smaller vertex first."""
    return np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape((-1, 2)), axis=1)


def subdivide(vertices: np.ndarray, faces: np.ndarray) -> tuple:
    """Each triangle split into four at its edges' midpoints (``trimesh.remesh.subdivide``):
    the midpoints follow the vertices, one per edge, edges ordered by (second, first) vertex."""
    edges = _sorted_edges(faces)
    # trimesh orders the unique edges by a packed key that sorts like (edge[1], edge[0]).
    order = np.lexsort((edges[:, 0], edges[:, 1]))
    ranked = edges[order]
    first = np.ones(len(ranked), dtype=bool)
    first[1:] = np.any(ranked[1:] != ranked[:-1], axis=1)
    unique = order[first]                      # the first occurrence of each edge (lexsort is stable)
    inverse = np.empty(len(edges), dtype=np.int64)
    inverse[order] = np.cumsum(first) - 1
    mid = vertices[edges[unique]].mean(axis=1)
    mid_idx = inverse.reshape((-1, 3)) + len(vertices)
    f = np.column_stack([faces[:, 0], mid_idx[:, 0], mid_idx[:, 2], mid_idx[:, 0], faces[:, 1], mid_idx[:, 1],
                         mid_idx[:, 2], mid_idx[:, 1], faces[:, 2], mid_idx[:, 0], mid_idx[:, 1],
                         mid_idx[:, 2]]).reshape((-1, 3))
    return np.vstack((vertices, mid)), f


def icosphere(subdivisions: int, radius: float) -> tuple:
    """Vertices (V, 3) float64 and faces (20 * 4**subdivisions, 3) int64 of the icosahedron
    subdivided ``subdivisions`` times, each new vertex pushed out to ``radius``
    (``trimesh.creation.icosphere``)."""
    radius = float(radius)
    vertices = np.array(ICOSAHEDRON_VERTICES, dtype=np.float64)
    faces = np.array(ICOSAHEDRON_FACES, dtype=np.int64)
    for _ in range(max(int(subdivisions), 1)):
        if subdivisions > 0:
            vertices, faces = subdivide(vertices, faces)
        scalar = np.sqrt(np.dot(vertices ** 2, [1, 1, 1]))
        unit = vertices / scalar.reshape((-1, 1))
        vertices += unit * (radius - scalar).reshape((-1, 1))
    return vertices, faces


# ---------------------------------------------------------------------------------------
# Welding, normals, watertight


def unitize(vectors: np.ndarray) -> tuple:
    """(n, 3) rows scaled to unit length and the (n,) mask of rows longer than ZERO_LENGTH
    (shorter rows are left as they are)."""
    norm = np.sqrt(np.dot(vectors * vectors, [1.0] * vectors.shape[1]))
    valid = norm > ZERO_LENGTH
    norm[valid] **= -1
    return vectors * norm.reshape((-1, 1)), valid


def _row_dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.dot(a * b, [1.0] * a.shape[1])


def weld(vertices: np.ndarray, faces: np.ndarray) -> tuple:
    """Merge the vertices that are equal at MERGE_DIGITS decimals.

    Args: vertices (V, 3) float64; faces (F, 3) int64 in [0, V).
    Returns (welded (W, 3) float64, faces (F, 3) int64 into it, index (V,) int64): the welded
    vertices are the first of each group in vertex order, among the vertices a face uses;
    ``index`` is the group of each vertex (0 for unused ones).
    """
    referenced = np.zeros(len(vertices), dtype=bool)
    referenced[faces] = True
    keys = (vertices * (10 ** MERGE_DIGITS)).round().astype(np.int64)[referenced]
    _, first, group = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    order = first.argsort()                    # groups in the order of their first vertex
    index = np.zeros(len(vertices), dtype=np.int64)
    index[referenced] = order.argsort()[group.reshape(-1)]
    kept = np.nonzero(referenced)[0][first[order]]
    return vertices[kept], index[faces.reshape(-1)].reshape((-1, 3)), index


def corner_angles(triangles: np.ndarray) -> np.ndarray:
    """(F, 3) float64 angle (radians) at each corner of (F, 3, 3) triangles; all three 0 for a
    triangle with an angle below MIN_ANGLE."""
    u = unitize(triangles[:, 1] - triangles[:, 0])[0]
    v = unitize(triangles[:, 2] - triangles[:, 0])[0]
    w = unitize(triangles[:, 2] - triangles[:, 1])[0]
    result = np.zeros((len(triangles), 3), dtype=np.float64)
    result[:, 0] = np.arccos(np.clip(_row_dot(u, v), -1, 1))
    result[:, 1] = np.arccos(np.clip(_row_dot(-u, w), -1, 1))
    result[:, 2] = np.pi - result[:, 0] - result[:, 1]
    result[(result < MIN_ANGLE).any(axis=1), :] = 0.0
    return result


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V, 3) float64 unit vertex normals: the normals of the faces around each vertex
    weighted by the face's angle at it (Thürrner & Wüthrich 1998); 0 for unused vertices.

    Each vertex's sum runs over its faces in face order, as trimesh's sparse product does."""
    triangles = vertices[faces]
    vectors = triangles[:, 1:, :] - triangles[:, :2, :]
    unit, valid = unitize(np.cross(vectors[:, 0], vectors[:, 1]))
    face_normals = np.zeros((len(faces), 3), dtype=np.float64)
    face_normals[valid] = unit[valid]
    angles = corner_angles(triangles)
    ok = _row_dot(face_normals, face_normals) > 0.5
    if not ok.all():
        faces, face_normals, angles = faces[ok], face_normals[ok], angles[ok]
    if not angles.all():
        # thin faces with a valid normal: equal weights where a vertex would get none
        weight = np.bincount(faces.ravel(), weights=angles.ravel(), minlength=len(vertices))
        angles = np.where(weight[faces] > 0.0, angles, 1.0)
    corners = faces.reshape(-1)
    terms = angles.reshape(-1, 1) * np.repeat(face_normals, 3, axis=0)
    summed = np.zeros((len(vertices), 3), dtype=np.float64)
    for axis in range(3):
        # bincount adds its weights one by one in input order: each vertex's faces in order
        summed[:, axis] = np.bincount(corners, weights=terms[:, axis], minlength=len(vertices))
    return unitize(summed)[0]


def is_watertight(faces: np.ndarray) -> bool:
    """Whether every edge of ``faces`` (F, 3) is shared by exactly two faces."""
    _, counts = np.unique(_sorted_edges(faces), axis=0, return_counts=True)
    return bool(np.all(counts == 2))


def welded_normals(vertices: np.ndarray, faces: np.ndarray) -> tuple:
    """Smooth normals of a mesh whose seams repeat vertices, and whether it is watertight.

    Args: vertices (V, 3) float64; faces (F, 3) int64 in [0, V).
    Returns ((V, 3) float64 unit normal of each vertex: the welded vertex nearest to it,
    bool watertight of the welded mesh).
    """
    welded, welded_faces, index = weld(vertices, faces)
    normals = vertex_normals(welded, welded_faces)
    # A vertex equal to its group's first one has it as nearest welded vertex (distance 0,
    # and no two welded vertices are equal); the others (merged within the tolerance, or
    # used by no face) take the nearest by search, as before.
    far = ~np.all(welded[index] == vertices, axis=1)
    if far.any():
        from scipy.spatial import cKDTree  # only for near-duplicates and unused vertices

        _, index[far] = cKDTree(welded).query(vertices[far])
    return normals[index], is_watertight(welded_faces)
