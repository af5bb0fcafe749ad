"""The camera pass's attributes: perspective-correct interpolation at every pixel centre.

After the camera's rasterization (one triangle id per pixel), :func:`interpolate` computes
the world position, the shading normal and the geometric normal of the visible triangle at
each pixel centre, and :func:`interpolate_attributes` (the camera pass) the coverage mask,
mesh id and albedo in the same pass.

The barycentrics come from the clip-space vertices directly (homogeneous 2D
rasterization): b is orthogonal to (x_i - x w_i) and (y_i - y w_i), normalised to sum 1, so
it is the point of the triangle that projects onto the pixel centre.

Speed: a row is a sequence of runs of one triangle id. Each run is one loop that LLVM
vectorises (4 pixels per AVX2 instruction: the helpers are inlined by LLVM and written with
selects, not branches, and the outputs are flat arrays with unsigned indices, so the stores
form interleaved groups). A long run (a floor, a wall) runs the vector body; a short run (a
far, finely tessellated mesh) its scalar remainder. Runs are measured only where a triangle's
:data:`LONG_RUN`-th pixel has its id: scanning every short run cost more than it saved.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from ..vocab.constants import MAX_SIDE
from ..vocab.errors import ParameterError, show
from .memory import check_bytes
from .parallel import run_items
from .pool import take
from .prefetch import prefetch
from .raster import check_matrix, check_triangles, triangle_reach

# interpolate's barycentric products are of two clip-space coordinates: each stays below this.
INTERPOLATE_CLIP_RANGE = 1e150
# A triangle's run is measured (for the vector loop) when its pixel this far on has its id too:
# 2 AVX2 iterations of 4 (4, 8 and 16 measured the same on the bench's small and heavy scenes).
LONG_RUN = 8
# When a run starts, the triangle this many pixels on is prefetched (heavy bench scene: 2-3
# triangles ahead).
PREFETCH_AHEAD = 8


class Triangles(NamedTuple):
    """What the kernel reads per triangle: (T, 3, 3) float64 world corners and corner normals,
    (T,) int32 mesh id and (M, 3) float32 albedos (both empty: no materials pass)."""

    corners: np.ndarray
    corner_normals: np.ndarray
    mesh_id: np.ndarray
    albedos: np.ndarray


class PixelCentres(NamedTuple):
    """The camera as the kernel sees it: (4, 4) float64 clip_from_world, (3,) float64 eye,
    (W,) float64 NDC x of each column centre (2 (col + 0.5) / W - 1), the image height."""

    clip_from_world: np.ndarray
    eye: np.ndarray
    x_ndcs: np.ndarray
    height: int


class Attributes(NamedTuple):
    """The outputs, flattened in C order: (H W 3,) float32 position, normal and geometric
    normal; (H W,) bool mask, (H W,) int32 mesh id and (H W 3,) float32 albedo, or three
    empty arrays (no materials pass). ``bad`` (H,) int64: the first covered column of each
    row whose attributes are not finite, -1 if none."""

    position: np.ndarray
    normal: np.ndarray
    geometric_normal: np.ndarray
    mask: np.ndarray
    mesh_id: np.ndarray
    albedo: np.ndarray
    bad: np.ndarray


_DEVICE = dict(cache=True, _nrt=False, error_model="numpy", no_cpython_wrapper=True, no_cfunc_wrapper=True)


@njit(forceinline=True, **_DEVICE)
def _triangle_terms(tris, t, m, y_ndc):
    """What pixel (., row) needs of triangle ``t`` (a flat tuple): the clip x and w of its
    corners, their y terms c_i = y_i - y w_i, corners, corner normals and unit face normal."""
    p0x, p0y, p0z = tris.corners[t, 0, 0], tris.corners[t, 0, 1], tris.corners[t, 0, 2]
    p1x, p1y, p1z = tris.corners[t, 1, 0], tris.corners[t, 1, 1], tris.corners[t, 1, 2]
    p2x, p2y, p2z = tris.corners[t, 2, 0], tris.corners[t, 2, 1], tris.corners[t, 2, 2]
    cx0 = m[0, 0] * p0x + m[0, 1] * p0y + m[0, 2] * p0z + m[0, 3]
    cy0 = m[1, 0] * p0x + m[1, 1] * p0y + m[1, 2] * p0z + m[1, 3]
    cw0 = m[3, 0] * p0x + m[3, 1] * p0y + m[3, 2] * p0z + m[3, 3]
    cx1 = m[0, 0] * p1x + m[0, 1] * p1y + m[0, 2] * p1z + m[0, 3]
    cy1 = m[1, 0] * p1x + m[1, 1] * p1y + m[1, 2] * p1z + m[1, 3]
    cw1 = m[3, 0] * p1x + m[3, 1] * p1y + m[3, 2] * p1z + m[3, 3]
    cx2 = m[0, 0] * p2x + m[0, 1] * p2y + m[0, 2] * p2z + m[0, 3]
    cy2 = m[1, 0] * p2x + m[1, 1] * p2y + m[1, 2] * p2z + m[1, 3]
    cw2 = m[3, 0] * p2x + m[3, 1] * p2y + m[3, 2] * p2z + m[3, 3]
    e1x, e1y, e1z = p1x - p0x, p1y - p0y, p1z - p0z
    e2x, e2y, e2z = p2x - p0x, p2y - p0y, p2z - p0z
    gx, gy, gz = e1y * e2z - e1z * e2y, e1z * e2x - e1x * e2z, e1x * e2y - e1y * e2x
    gl = np.sqrt(gx * gx + gy * gy + gz * gz)
    if gl > 0.0:
        gx, gy, gz = gx / gl, gy / gl, gz / gl
    n = tris.corner_normals
    return (cx0, cw0, cx1, cw1, cx2, cw2, cy0 - y_ndc * cw0, cy1 - y_ndc * cw1, cy2 - y_ndc * cw2,
            p0x, p0y, p0z, p1x, p1y, p1z, p2x, p2y, p2z,
            n[t, 0, 0], n[t, 0, 1], n[t, 0, 2], n[t, 1, 0], n[t, 1, 1], n[t, 1, 2], n[t, 2, 0], n[t, 2, 1], n[t, 2, 2],
            gx, gy, gz)


@njit(forceinline=True, **_DEVICE)
def _prefetch_triangle(tris, t, materials):
    """Prefetch the cache lines triangle ``t``'s terms read: its corners, corner normals
    (72 bytes each, two lines) and mesh id."""
    k = np.int64(9) * t
    prefetch(tris.corners, k)
    prefetch(tris.corners, k + 8)
    prefetch(tris.corner_normals, k)
    prefetch(tris.corner_normals, k + 8)
    if materials:
        prefetch(tris.mesh_id, t)


@njit(forceinline=True, **_DEVICE)
def _pixel_attributes(x_ndc, terms, eye):
    """float32 (position, shading normal, geometric normal) of the triangle of ``terms`` at the
    pixel centre with NDC x ``x_ndc``; both normals face the eye (two-sided surfaces).
    Written as selects, not branches, so the run loop vectorises."""
    (cx0, cw0, cx1, cw1, cx2, cw2, c0, c1, c2, p0x, p0y, p0z, p1x, p1y, p1z, p2x, p2y, p2z,
     n0x, n0y, n0z, n1x, n1y, n1z, n2x, n2y, n2z, gx, gy, gz) = terms
    a0, a1, a2 = cx0 - x_ndc * cw0, cx1 - x_ndc * cw1, cx2 - x_ndc * cw2
    b0 = a1 * c2 - a2 * c1
    b1 = a2 * c0 - a0 * c2
    b2 = a0 * c1 - a1 * c0
    total = b0 + b1 + b2
    degenerate = total == 0.0
    b0 = 1.0 / 3.0 if degenerate else b0 / total
    b1 = 1.0 / 3.0 if degenerate else b1 / total
    b2 = 1.0 / 3.0 if degenerate else b2 / total
    px = b0 * p0x + b1 * p1x + b2 * p2x
    py = b0 * p0y + b1 * p1y + b2 * p2y
    pz = b0 * p0z + b1 * p1z + b2 * p2z
    sx = b0 * n0x + b1 * n1x + b2 * n2x
    sy = b0 * n0y + b1 * n1y + b2 * n2y
    sz = b0 * n0z + b1 * n1z + b2 * n2z
    sl = np.sqrt(sx * sx + sy * sy + sz * sz)
    unit = sl > 0.0  # else the interpolated normal vanishes: the face normal stands in
    sx = sx / sl if unit else gx
    sy = sy / sl if unit else gy
    sz = sz / sl if unit else gz
    back = gx * (eye[0] - px) + gy * (eye[1] - py) + gz * (eye[2] - pz) < 0.0
    return (np.float32(px), np.float32(py), np.float32(pz),
            np.float32(-sx if back else sx), np.float32(-sy if back else sy), np.float32(-sz if back else sz),
            np.float32(-gx if back else gx), np.float32(-gy if back else gy), np.float32(-gz if back else gz))


@njit(forceinline=True, **_DEVICE)
def _store(out, i, value):
    """Write pixel ``i`` (flat, uint64) of the three attributes; 1 if one is not finite."""
    fpx, fpy, fpz, fsx, fsy, fsz, fox, foy, foz = value
    j = np.uint64(3) * i
    out.position[j], out.position[j + np.uint64(1)], out.position[j + np.uint64(2)] = fpx, fpy, fpz
    out.normal[j], out.normal[j + np.uint64(1)], out.normal[j + np.uint64(2)] = fsx, fsy, fsz
    out.geometric_normal[j], out.geometric_normal[j + np.uint64(1)], out.geometric_normal[j + np.uint64(2)] = \
        fox, foy, foz
    # x - x is 0 for a finite x and NaN for inf or NaN: one comparison for the nine values.
    zero = (fpx - fpx) + (fpy - fpy) + (fpz - fpz) + (fsx - fsx) + (fsy - fsy) + (fsz - fsz) + \
        (fox - fox) + (foy - foy) + (foz - foz)
    return 0 if zero == 0.0 else 1


@njit(forceinline=True, **_DEVICE)
def _store_materials(out, lo, hi, m, albedos):
    """Mask, mesh id and albedo of flat pixels [lo, hi) (uint64), all of mesh ``m`` (-1: background).
    Apart from the attributes' loop: in it, six output arrays kept LLVM from vectorising."""
    r = albedos[m, 0] if m >= 0 else np.float32(0.0)
    g = albedos[m, 1] if m >= 0 else np.float32(0.0)
    b = albedos[m, 2] if m >= 0 else np.float32(0.0)
    for i in range(lo, hi):
        out.mask[i] = m >= 0
        out.mesh_id[i] = m
        j = np.uint64(3) * i
        out.albedo[j], out.albedo[j + np.uint64(1)], out.albedo[j + np.uint64(2)] = r, g, b


@njit(**_DEVICE)
def _first_not_finite(out, lo, hi):
    """The first flat pixel in [lo, hi) with a non-finite stored attribute (there is one)."""
    for i in range(lo, hi):
        for k in range(3 * i, 3 * i + 3):
            if not (np.isfinite(out.position[k]) and np.isfinite(out.normal[k]) and
                    np.isfinite(out.geometric_normal[k])):
                return i
    return hi


@njit(**_DEVICE)
def _interpolate_row(tri_id, tris, pixels, out, row):
    """Row ``row`` of :func:`_interpolate_kernel`: every pixel's attributes (zeros, mask False
    and mesh -1 on background: the outputs need not be cleared) and ``out.bad[row]``."""
    width = pixels.x_ndcs.shape[0]
    materials = out.mask.shape[0] != 0
    y_ndc = 1.0 - 2.0 * (row + 0.5) / pixels.height
    row_start = np.uint64(row) * np.uint64(width)
    zero = np.float32(0.0)
    out.bad[row] = -1
    # Neighbouring pixels mostly see the same triangle: its terms are kept until the id changes.
    last, m = -1, -1
    col = 0
    while col < width:
        t = tri_id[row, col]
        end = col + 1
        if t < 0:
            while end < width and tri_id[row, end] < 0:
                end += 1
            for i in range(np.uint64(3) * (row_start + np.uint64(col)), np.uint64(3) * (row_start + np.uint64(end))):
                out.position[i], out.normal[i], out.geometric_normal[i] = zero, zero, zero
            if materials:
                _store_materials(out, row_start + np.uint64(col), row_start + np.uint64(end), -1, tris.albedos)
            last = -1  # the next run takes the long-run test again
            col = end
            continue
        if t != last:
            last = t
            # The triangle a few pixels on: its corners start coming from memory now (a million
            # triangles' corners miss the cache; each was a stall of its own).
            ahead = tri_id[row, min(col + PREFETCH_AHEAD, width - 1)]
            if ahead >= 0:
                _prefetch_triangle(tris, ahead, materials)
            terms = _triangle_terms(tris, t, pixels.clip_from_world, y_ndc)
            m = tris.mesh_id[t] if materials else -1
            # A long run of this triangle: measured, so the vector loop covers it.
            if col + LONG_RUN <= width and tri_id[row, col + LONG_RUN - 1] == t:
                while end < width and tri_id[row, end] == t:
                    end += 1
        # One loop for a run of any length: a short run takes its scalar remainder (a second,
        # per-pixel copy of the same code was 8 % faster on the heavy scene, for 1.8 s of compile).
        not_finite = 0
        for c in range(np.uint64(col), np.uint64(end)):
            not_finite += _store(out, row_start + c, _pixel_attributes(pixels.x_ndcs[c], terms, pixels.eye))
        if materials:
            _store_materials(out, row_start + np.uint64(col), row_start + np.uint64(end), m, tris.albedos)
        if not_finite and out.bad[row] < 0:
            out.bad[row] = _first_not_finite(out, row * width + col, row * width + end) - row * width
        col = end


@njit(cache=True, nogil=True)
def _interpolate_kernel(tri_id, tris, pixels, out, row_lo, row_hi):
    """:func:`_interpolate_row` of rows [row_lo, row_hi) (run over all rows by parallel.run_items)."""
    for row in range(row_lo, row_hi):
        _interpolate_row(tri_id, tris, pixels, out, row)


def check_corner_normals(corner_normals, tris) -> np.ndarray:
    """``corner_normals`` of (T, 3, 3) ``tris`` as finite contiguous float64 (ParameterError otherwise)."""
    if not isinstance(corner_normals, np.ndarray) or corner_normals.shape != tris.shape or \
            corner_normals.dtype.kind not in "fiu":
        raise ParameterError(f"corner_normals shape {np.shape(corner_normals)} does not match triangles {tris.shape}")
    normals = np.ascontiguousarray(corner_normals, dtype=np.float64)
    if normals.size and not (np.isfinite(normals.min()) and np.isfinite(normals.max())):
        raise ParameterError("corner_normals must be finite")
    return normals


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
    return interpolate_attributes(triangle_id, triangles, corner_normals, view_from_world, clip_from_view, None)[:3]


def interpolate_attributes(triangle_id, triangles, corner_normals, view_from_world, clip_from_view, materials,
                           soup=None):
    """:func:`interpolate`; with ``materials`` = (triangle_mesh_id (T,) int32, albedos (M, 3)) it
    also returns the coverage mask, mesh id and albedo (H, W[, 3]) from the same pass, else Nones.
    ``soup``: (triangles, corner_normals, reach) already checked (``buffers.checked_soup``) and a
    ``triangle_id`` from :func:`rasterize` of those triangles, whose range needs no check."""
    tid = np.asarray(triangle_id) if isinstance(triangle_id, np.ndarray) else None
    if tid is None or tid.ndim != 2 or tid.dtype.kind not in "iu" or not (1 <= min(tid.shape) and
                                                                           max(tid.shape) <= MAX_SIDE):
        raise ParameterError(f"triangle_id must be an (H, W) integer array with sides in [1, {MAX_SIDE}], got "
                             f"{show(getattr(triangle_id, 'dtype', type(triangle_id).__name__))} "
                             f"{np.shape(triangle_id)}")
    if soup is None:
        tris = check_triangles(triangles)
        normals = check_corner_normals(corner_normals, tris)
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
        mesh_of, albedos = np.empty(0, dtype=np.int32), np.empty((0, 3), dtype=np.float32)
        mask, mesh_id, albedo = (np.empty((0, 0), dtype=np.bool_), np.empty((0, 0), dtype=np.int32),
                                 np.empty((0, 0, 3), dtype=np.float32))
        outputs = (None, None, None)
    else:
        mesh_of = np.ascontiguousarray(materials[0], dtype=np.int32)
        albedos = np.ascontiguousarray(materials[1], dtype=np.float32)
        mask = take((height, width), np.bool_)
        mesh_id = take((height, width), np.int32)
        albedo = take((height, width, 3), np.float32)
        outputs = (mask, mesh_id, albedo)
    bad = np.empty(height, dtype=np.int64)
    # The same expression, operation for operation, as a per-pixel 2 (col + 0.5) / W - 1.
    x_ndcs = 2.0 * (np.arange(width, dtype=np.float64) + 0.5) / width - 1.0
    out = Attributes(position.reshape(-1), normal.reshape(-1), geometric_normal.reshape(-1), mask.reshape(-1),
                     mesh_id.reshape(-1), albedo.reshape(-1), bad)
    if tris.shape[0]:
        run_items(_interpolate_kernel, height, tid, Triangles(tris, normals, mesh_of, albedos),
                  PixelCentres(clip_from_world, eye, x_ndcs, int(height)), out)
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
