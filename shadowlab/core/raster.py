"""The rasterizer: triangles in world space -> a z-buffer with triangle ids.

One scanline rasterizer serves both passes (the light's depth-only pass and the camera's
G-buffer pass). The pipeline per triangle is the GPU's:

1. ``clip = clip_from_world @ [p, 1]`` per vertex (float64).
2. Homogeneous clipping against the near and far planes and a wide guard band in x and y
   (Sutherland-Hodgman, so a triangle crossing the near plane is clipped, not dropped).
3. Perspective divide and viewport transform to window coordinates with row 0 at the top,
   snapped to 1/256 pixel (``SUBPIXEL_BITS``), as GPUs and llvmpipe do.
4. Exact integer edge functions give each pixel row its covered column span directly,
   with the top-left fill rule: a pixel centre exactly on an edge belongs to the triangle
   only if that edge is a top or a left edge. Shared edges are therefore covered exactly
   once: no cracks, no double hits.
5. Window depth is the plane through the three (clipped, unsnapped) vertices' window
   depths, evaluated at the pixel centre in float64, rounded to float32 and tested GL_LESS; ties go to the lower triangle index, so
   the result does not depend on the order triangles are processed in.

The image is cut into bands of ``BAND_ROWS`` rows, each owned by one thread, so the
parallel result is bit-identical to the serial one whatever NUMBA_NUM_THREADS is.

Steps 1-3, the depth plane of step 5 and the binning into bands are the triangle setup,
:mod:`shadowlab.core.raster_setup`; the inner loop is ``_raster_band`` here (narrow triangles
find each row's span by stepping the edge functions across their bounding box, wide ones by
solving each edge for its crossing column: the same exact set). Each span's depth test is
``_depth_span``, written without branches so LLVM vectorises it (every texel of the span is
stored, unchanged where the test fails); a short span runs its scalar remainder. The second
depth, linear depth and triangle id are optional outputs (``maps=``); the kept maps do not
depend on it.
"""
from __future__ import annotations

import math
import numbers
from typing import NamedTuple

import numpy as np
from numba import njit

from ..vocab.constants import MAX_COORDINATE, MAX_SIDE, MAX_TRIANGLES
from ..vocab.errors import ParameterError, show
from .parallel import run_items
from .pool import check_bytes, take
from .raster_setup import (BAND_ROWS, GUARD_BAND_PX, HALF_PIXEL, PLANE_DZDX, PLANE_DZDY, PLANE_X0, PLANE_Y0,
                           PLANE_Z0, SUB_TRIANGLE_BYTES, SUBPIXEL, SubTriangles, bin_sub_triangles, setup_chunks,
                           setup_kernel, sub_triangles)

# Triangles whose bounding box is at most this many columns wide are scanned box-wise.
SMALL_SPAN = 16


# The maps a pass may leave out (the depth is always made), and every map's dtype.
OPTIONAL_MAPS = ("second_depth", "linear_depth", "triangle_id")
MAP_DTYPES = {"depth": np.float32, "second_depth": np.float32, "linear_depth": np.float32, "triangle_id": np.int32}


class RasterResult(NamedTuple):
    """What one rasterization pass produces, all (H, W) with row 0 at the top (the kernel's
    render targets, a Numba record).

    depth: float32 window depth in [0, 1] of the nearest surface, 1.0 where nothing was drawn.
    second_depth: float32 window depth of the second-nearest surface, 1.0 where fewer than two.
    linear_depth: float32 view-space distance along the view axis (-z_view, world units) of
        the nearest surface, +inf where nothing was drawn.
    triangle_id: int32 index of the nearest triangle in the input, -1 where nothing was drawn.
    An optional map (OPTIONAL_MAPS) the caller left out is None.
    """

    depth: np.ndarray
    second_depth: np.ndarray
    linear_depth: np.ndarray
    triangle_id: np.ndarray


@njit(cache=True, inline="always")
def _edge_span(py, ax, ay, dx, dy, threshold, inv_dy, col_lo, col_hi, width):
    """Narrow [col_lo, col_hi] to the columns of row ``py`` inside one edge.

    Inside means E(p) = dx (py - ay) - dy (px - ax) >= threshold at the pixel centre
    px = col * SUBPIXEL + HALF_PIXEL, i.e. base - dy * px >= 0. The crossing column is
    estimated in floating point and then settled exactly with integer edge functions.
    """
    base = dx * (py - ay) + dy * ax - threshold
    if dy == 0:
        return (col_lo, np.int64(-1)) if base < 0 else (col_lo, col_hi)
    est = (base * inv_dy - HALF_PIXEL) / SUBPIXEL
    c = np.int64(math.floor(min(max(est, -2.0), width + 1.0)))
    if dy < 0:
        # Inside for px >= base / dy: the first inside column.
        c += 1
        while c > -1 and base - dy * ((c - 1) * SUBPIXEL + HALF_PIXEL) >= 0:
            c -= 1
        while c <= width and base - dy * (c * SUBPIXEL + HALF_PIXEL) < 0:
            c += 1
        return max(col_lo, c), col_hi
    # Inside for px <= base / dy: the last inside column.
    while c < width and base - dy * ((c + 1) * SUBPIXEL + HALF_PIXEL) >= 0:
        c += 1
    while c >= 0 and base - dy * (c * SUBPIXEL + HALF_PIXEL) < 0:
        c -= 1
    return col_lo, min(col_hi, c)


@njit(cache=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _linear_from_window(d, m22, m23, m32, m33):
    """Distance along the view axis (-z_view) of window depth ``d`` under a GL projection."""
    z_ndc = 2.0 * d - 1.0
    z_view = (m23 - z_ndc * m33) / (z_ndc * m32 - m22)
    return -z_view


@njit(cache=True, _nrt=False, error_model="numpy", forceinline=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _depth_span(maps, keep, row, id_row, col_lo, col_hi, tid, plane, depth_coeffs):
    """The depth test of triangle ``tid`` over columns [col_lo, col_hi] of ``row``: GL_LESS, ties
    to the lower id, the loser's depth kept as the second depth, written without branches (every
    texel of the span is stored, unchanged where the test fails) so LLVM vectorises it.
    ``maps``: (depth, second_depth, linear_depth, ids) as in _raster_band, ``keep``:
    (keep_second, keep_linear); ``plane``: (z0, dzdx, dzdy, fx0, fpy) of the window-depth plane
    and the row's centre."""
    depth, second_depth, linear_depth, ids = maps
    keep_second, keep_linear = keep
    z0, dzdx, dzdy, fx0, fpy = plane
    m22, m23, m32, m33 = depth_coeffs[0], depth_coeffs[1], depth_coeffs[2], depth_coeffs[3]
    r, ir = np.uint64(row), np.uint64(id_row)
    for col in range(col_lo, col_hi + 1):
        c = np.uint64(col)
        fpx = (col + 0.5) - fx0
        z64 = z0 + dzdx * fpx + dzdy * fpy
        z64 = min(max(z64, 0.0), 1.0)
        z = np.float32(z64)
        d = depth[r, c]
        cur = ids[ir, c]
        win = (z < d) | ((z == d) & (tid < cur))
        depth[r, c] = z if win else d
        ids[ir, c] = tid if win else cur
        if keep_second:
            s = second_depth[r, c]
            second_depth[r, c] = d if win else (z if z < s else s)
        if keep_linear:
            lin = np.float32(_linear_from_window(z64, m22, m23, m32, m33))
            linear_depth[r, c] = lin if win else linear_depth[r, c]


@njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _raster_band(band, items, start, stop, subs, target, band_id, depth_coeffs):
    """Rasterize the sub-triangles ``items[start:stop]`` into the rows of one band of ``target``
    (a RasterResult); ``depth_coeffs`` = (P22, P23, P32, P33) of the projection turn window
    depth into linear depth.

    ``target.second_depth`` and ``target.linear_depth`` may be empty (0, 0) arrays: those maps
    are then not kept. ``band_id`` is this band's (BAND_ROWS, W) int32 scratch for the triangle
    ids, used when ``target.triangle_id`` is empty (ids settle depth ties whether kept or not).
    For each row of a triangle the covered columns are found exactly from the three integer
    edge functions E(p) = (b - a) x (p - a), which are linear in the pixel centre's x.
    """
    depth, second_depth, linear_depth, tri_id = target
    height, width = depth.shape
    keep_second = second_depth.shape[0] != 0
    keep_linear = linear_depth.shape[0] != 0
    keep_id = tri_id.shape[0] != 0
    ids = tri_id if keep_id else band_id
    sub_x, sub_y, sub_plane, sub_tri = subs
    row_lo = band * BAND_ROWS
    row_hi = min(row_lo + BAND_ROWS, height) - 1
    id_row0 = 0 if keep_id else row_lo  # ids[row - id_row0] is this band's row
    # Each band clears its own rows: the first touch of the memory happens in parallel.
    for row in range(row_lo, row_hi + 1):
        for col in range(width):
            depth[row, col] = 1.0
            ids[row - id_row0, col] = -1
        if keep_second:
            for col in range(width):
                second_depth[row, col] = 1.0
        if keep_linear:
            for col in range(width):
                linear_depth[row, col] = np.inf
    for item in range(start, stop):
        s = items[item]
        x0, x1, x2 = np.int64(sub_x[s, 0]), np.int64(sub_x[s, 1]), np.int64(sub_x[s, 2])
        y0, y1, y2 = np.int64(sub_y[s, 0]), np.int64(sub_y[s, 1]), np.int64(sub_y[s, 2])
        tid = sub_tri[s]
        # The window-depth plane, in pixel units from (fx0, fy0) (raster_setup._depth_plane).
        z0, dzdx, dzdy = sub_plane[s, PLANE_Z0], sub_plane[s, PLANE_DZDX], sub_plane[s, PLANE_DZDY]
        fx0, fy0 = sub_plane[s, PLANE_X0], sub_plane[s, PLANE_Y0]
        ymin = min(y0, min(y1, y2))
        ymax = max(y0, max(y1, y2))
        r0 = max((ymin - HALF_PIXEL + SUBPIXEL - 1) // SUBPIXEL, row_lo)
        r1 = min((ymax - HALF_PIXEL) // SUBPIXEL, row_hi)
        # The three edges a -> b, with the top-left rule (y down, positive area): a top edge
        # is horizontal going right, a left edge goes up; pixel centres exactly on any other
        # edge are excluded (E >= 1 instead of E >= 0).
        dxa, dya = x1 - x0, y1 - y0
        dxb, dyb = x2 - x1, y2 - y1
        dxc, dyc = x0 - x2, y0 - y2
        ta = 0 if (dya < 0 or (dya == 0 and dxa > 0)) else 1
        tb = 0 if (dyb < 0 or (dyb == 0 and dxb > 0)) else 1
        tc = 0 if (dyc < 0 or (dyc == 0 and dxc > 0)) else 1
        c0 = max((min(x0, min(x1, x2)) - HALF_PIXEL + SUBPIXEL - 1) // SUBPIXEL, 0)
        c1 = min((max(x0, max(x1, x2)) - HALF_PIXEL) // SUBPIXEL, width - 1)
        narrow = c1 - c0 < SMALL_SPAN
        ia = 1.0 / dya if dya != 0 and not narrow else 0.0
        ib = 1.0 / dyb if dyb != 0 and not narrow else 0.0
        ic = 1.0 / dyc if dyc != 0 and not narrow else 0.0
        # Edge functions at the centre of pixel (r0, c0), stepped exactly along rows and columns.
        px0 = c0 * SUBPIXEL + HALF_PIXEL
        py0 = r0 * SUBPIXEL + HALF_PIXEL
        ea = dxa * (py0 - y0) - dya * (px0 - x0) - ta
        eb = dxb * (py0 - y1) - dyb * (px0 - x1) - tb
        ec = dxc * (py0 - y2) - dyc * (px0 - x2) - tc
        for row in range(r0, r1 + 1):
            if narrow:
                # A narrow triangle: its row span from the edge functions at each column of its
                # bounding box (the covered set is an interval, the same as _edge_span's).
                col_lo, col_hi = c1 + 1, c1
                ra, rb, rc = ea, eb, ec
                for col in range(c0, c1 + 1):
                    if ra >= 0 and rb >= 0 and rc >= 0:
                        col_lo = min(col_lo, col)
                        col_hi = col
                    ra -= dya * SUBPIXEL
                    rb -= dyb * SUBPIXEL
                    rc -= dyc * SUBPIXEL
                ea += dxa * SUBPIXEL
                eb += dxb * SUBPIXEL
                ec += dxc * SUBPIXEL
            else:
                py = np.int64(row) * SUBPIXEL + HALF_PIXEL
                col_lo, col_hi = _edge_span(py, x0, y0, dxa, dya, ta, ia, np.int64(0), np.int64(width - 1), width)
                col_lo, col_hi = _edge_span(py, x1, y1, dxb, dyb, tb, ib, col_lo, col_hi, width)
                col_lo, col_hi = _edge_span(py, x2, y2, dxc, dyc, tc, ic, col_lo, col_hi, width)
            fpy = (row + 0.5) - fy0
            id_row = row - id_row0
            _depth_span((depth, second_depth, linear_depth, ids), (keep_second, keep_linear), row, id_row, col_lo,
                        col_hi, tid, (z0, dzdx, dzdy, fx0, fpy), depth_coeffs)


@njit(cache=True, nogil=True)
def _raster_kernel(band_start, items, subs, target, depth_coeffs, band_lo, band_hi):
    """Rasterize bands [band_lo, band_hi) (run over all bands by parallel.run_items): band b
    draws ``items[band_start[b]:band_start[b + 1]]``."""
    band_id = np.empty((BAND_ROWS if target.triangle_id.shape[0] == 0 else 0, target.depth.shape[1]), dtype=np.int32)
    for band in range(band_lo, band_hi):
        _raster_band(band, items, band_start[band], band_start[band + 1], subs, target, band_id,
                     depth_coeffs)


# The clip-space coordinates of every vertex stay below this magnitude, so the clipping
# arithmetic (products with the guard band, differences of plane distances) stays finite.
CLIP_RANGE = 1e280
# Bytes of one (H, W) render target (depth, second depth, linear depth: float32; id: int32).
TARGET_BYTES_PER_PIXEL = 16
# Bytes of the per-triangle setup arrays (counts, offsets: int64); a sub-triangle's are
# raster_setup.SUB_TRIANGLE_BYTES.
SETUP_BYTES_PER_TRIANGLE = 16


def check_side(name, side) -> int:
    """An image side: an integer in [1, MAX_SIDE] (an integral float is accepted)."""
    if isinstance(side, (bool, np.bool_)) or not isinstance(side, (numbers.Integral, numbers.Real)):
        raise ParameterError(f"{name} must be an integer in [1, {MAX_SIDE}], got {show(side)}")
    if not isinstance(side, numbers.Integral) and not (math.isfinite(side) and float(side).is_integer()):
        raise ParameterError(f"{name} must be an integer in [1, {MAX_SIDE}], got {show(side)}")
    if not 1 <= side <= MAX_SIDE:
        raise ParameterError(f"{name} must be an integer in [1, {MAX_SIDE}], got {show(side)}")
    return int(side)


def check_matrix(name, matrix, invertible=False) -> np.ndarray:
    """A finite 4x4 float64 matrix (ParameterError otherwise); with ``invertible``, not singular."""
    try:
        m = np.asarray(matrix)
        if m.dtype.kind not in "fiu" or m.shape != (4, 4):
            raise ValueError
        m = np.ascontiguousarray(m, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise ParameterError(f"{name} must be a finite 4x4 matrix of numbers, got {show(matrix)}") from None
    if not np.all(np.isfinite(m)):
        raise ParameterError(f"{name} must be a finite 4x4 matrix")
    if invertible:
        try:
            inverse_finite = bool(np.all(np.isfinite(np.linalg.inv(m))))
        except np.linalg.LinAlgError:
            inverse_finite = False
        if not inverse_finite:
            raise ParameterError(f"{name} must be an invertible 4x4 matrix")
    return m


def check_triangles(triangles, name="triangles") -> np.ndarray:
    """A (T, 3, 3) array of finite real numbers within +-MAX_COORDINATE as contiguous float64."""
    if not isinstance(triangles, np.ndarray) or triangles.ndim != 3 or triangles.shape[1:] != (3, 3):
        raise ParameterError(f"{name} must be a (T, 3, 3) array, got shape {np.shape(triangles)}")
    if triangles.dtype.kind not in "fiu":
        raise ParameterError(f"{name} must be an array of real numbers, got dtype {triangles.dtype}")
    tris = np.ascontiguousarray(triangles, dtype=np.float64)
    if tris.size and not (np.isfinite(tris.max()) and np.isfinite(tris.min())):
        bad = int(np.flatnonzero(~np.all(np.isfinite(tris), axis=(1, 2)))[0])
        raise ParameterError(f"triangle {bad} has a NaN or infinite vertex")
    if tris.size and max(-tris.min(), tris.max()) > MAX_COORDINATE:
        bad = int(np.flatnonzero(np.any(np.abs(tris) > MAX_COORDINATE, axis=(1, 2)))[0])
        raise ParameterError(f"triangle {bad} has a vertex beyond +-{MAX_COORDINATE:g} world units")
    return tris


def triangle_reach(tris) -> float:
    """The largest |coordinate| of (T, 3, 3) ``tris`` (0.0 if there are none)."""
    return float(max(-tris.min(), tris.max())) if tris.size else 0.0


def _check_projection(m, proj, tris, reach=None):
    """The clip-space coordinates stay within CLIP_RANGE and window depth maps back to linear
    depth (no division by zero for any depth in [0, 1]); ``reach``: triangle_reach(tris) if known."""
    reach = triangle_reach(tris) if reach is None else reach
    bound = float(np.max(np.abs(m[:, :3]).sum(axis=1) * reach + np.abs(m[:, 3])))
    if not bound <= CLIP_RANGE:
        raise ParameterError(f"clip_from_view @ view_from_world takes the triangles beyond the rasterizer's range "
                             f"(|clip| up to {bound:.3g})")
    lo, hi = -proj[3, 2] - proj[2, 2], proj[3, 2] - proj[2, 2]  # z_ndc * P32 - P22 at z_ndc = -1, 1
    if not (lo > 0 and hi > 0) and not (lo < 0 and hi < 0):
        raise ParameterError("clip_from_view does not map window depth in [0, 1] back to a linear depth "
                             f"(P22 = {proj[2, 2]:g}, P32 = {proj[3, 2]:g})")


def check_maps(maps, optional=OPTIONAL_MAPS) -> tuple:
    """The optional maps a caller asks for: a subset of ``optional`` (order and repeats do not
    matter; "depth" is always made and may be named), as a tuple in ``optional``'s order."""
    if isinstance(maps, str) or not hasattr(maps, "__iter__"):
        raise ParameterError(f"maps must be a sequence of map names from depth, {', '.join(optional)}, "
                             f"got {show(maps)}")
    names = list(maps)
    for name in names:
        if not isinstance(name, str) or (name != "depth" and name not in optional):
            raise ParameterError(f"maps: unknown map {show(name)}; choose from depth, {', '.join(optional)}")
    return tuple(name for name in optional if name in names)


def empty_map(dtype) -> np.ndarray:
    """The (0, 0) array that tells the kernel not to keep a map."""
    return np.empty((0, 0), dtype=dtype)


def rasterize(triangles: np.ndarray, view_from_world: np.ndarray, clip_from_view: np.ndarray,
              width: int, height: int, *, maps=OPTIONAL_MAPS) -> RasterResult:
    """Rasterize a world-space triangle soup into a (height, width) z-buffer.

    Args:
        triangles: (T, 3, 3) float array, world-space vertex positions of each triangle.
            Both windings are drawn (no culling).
        view_from_world: 4x4 view matrix (column vectors), e.g. gluLookAt's.
        clip_from_view: 4x4 gluPerspective or glOrtho projection to OpenGL clip space; its
            third and fourth rows also turn window depth back into linear depth.
        width, height: image size in pixels.
        maps: which of the optional maps (``OPTIONAL_MAPS``: second_depth, linear_depth,
            triangle_id) to make; the others are None in the result (the kept ones are the
            same whatever is left out). Default: all.

    Returns:
        A :class:`RasterResult`; ``triangle_id`` indexes ``triangles``.
    Raises ParameterError on bad arguments and ResourceError before allocating buffers
    that would not fit in memory.
    """
    tris = check_triangles(triangles)
    width, height = check_side("width", width), check_side("height", height)
    keep = check_maps(maps)
    if tris.shape[0] > MAX_TRIANGLES:
        raise ParameterError(f"at most {MAX_TRIANGLES} triangles (int32 ids), got {tris.shape[0]}")
    view = check_matrix("view_from_world", view_from_world)
    proj = check_matrix("clip_from_view", clip_from_view)
    check_bytes(width * height * TARGET_BYTES_PER_PIXEL + tris.shape[0] * SETUP_BYTES_PER_TRIANGLE,
                f"a {width}x{height} rasterization of {tris.shape[0]:,} triangles")
    # Recycled buffers (shadowlab.core.pool): fresh memory of this size costs page faults.
    target = RasterResult(*(take((height, width), MAP_DTYPES[name]) if name == "depth" or name in keep
                            else empty_map(MAP_DTYPES[name]) for name in RasterResult._fields))
    rasterize_into(tris, view, proj, target)
    return RasterResult(*(a if name == "depth" or name in keep else None for name, a in zip(RasterResult._fields, target)))


def rasterize_into(tris: np.ndarray, view: np.ndarray, proj: np.ndarray, target: RasterResult,
                   reach: float | None = None) -> None:
    """:func:`rasterize` into the (H, W) C-contiguous arrays of ``target`` (cleared here; an
    optional map given as an :func:`empty_map` is not kept); ``tris`` (T, 3, 3) and the
    matrices as :func:`check_triangles` and :func:`check_matrix` return them; ``reach``:
    :func:`triangle_reach` of ``tris`` when the caller knows it (else computed)."""
    height, width = target.depth.shape
    m = proj @ view
    _check_projection(m, proj, tris, reach)
    # Guard band in NDC units per axis (GUARD_BAND_PX pixels beyond the viewport centre).
    gx = GUARD_BAND_PX / (0.5 * width)
    gy = GUARD_BAND_PX / (0.5 * height)
    n_tris = tris.shape[0]
    if n_tris == 0:
        # Nothing to draw: the kernel's clear values, without running (or compiling) it.
        target.depth.fill(1.0)
        target.second_depth.fill(1.0)
        target.linear_depth.fill(np.inf)
        target.triangle_id.fill(-1)
        return
    # The scratch comes from the pool too: the same scene's next pass gets the same buffers.
    counts = take(n_tris, np.int64)
    counts.fill(0)  # the counting pass leaves a triangle that covers nothing untouched
    n_chunks = setup_chunks(n_tris)
    run_items(setup_kernel, n_chunks, tris, m, width, height, gx, gy, counts, counts, sub_triangles(0), True)
    offsets = take(n_tris, np.int64)
    offsets[0] = 0
    np.cumsum(counts[:-1], out=offsets[1:])
    n_sub = int(counts.sum())
    check_bytes(n_sub * SUB_TRIANGLE_BYTES, f"the {n_sub:,} clipped triangles of a {width}x{height} rasterization")
    subs = SubTriangles(take((n_sub, 3), np.int32), take((n_sub, 3), np.int32), take((n_sub, 5), np.float64),
                        take(n_sub, np.int32))
    if n_sub:
        run_items(setup_kernel, n_chunks, tris, m, width, height, gx, gy, counts, offsets, subs, False)
    band_start, items = bin_sub_triangles(subs, height)
    # Cleared by the kernel (1.0, 1.0, +inf, -1), band by band.
    depth_coeffs = np.array([proj[2, 2], proj[2, 3], proj[3, 2], proj[3, 3]])
    run_items(_raster_kernel, band_start.shape[0] - 1, band_start, items, subs, target, depth_coeffs)
