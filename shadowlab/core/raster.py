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

The inner loop is ``_raster_band``; everything else prepares its input.
"""
from __future__ import annotations

import math
import numbers
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from ..vocab.constants import MAX_COORDINATE, MAX_SIDE, MAX_TRIANGLES
from ..vocab.errors import ParameterError, show
from .memory import check_bytes

# Window coordinates are snapped to 1/2**SUBPIXEL_BITS pixel (GL implementations use 8 bits).
SUBPIXEL_BITS = 8
SUBPIXEL = 1 << SUBPIXEL_BITS
HALF_PIXEL = SUBPIXEL // 2
# Geometry is clipped to this many pixels around the viewport, which keeps every integer
# edge function below 2**62 (coordinates < 2**(21+8), products < 2**60).
GUARD_BAND_PX = 1 << 21
# Rows per parallel work item: small enough to balance 2 cores, large enough to amortise.
BAND_ROWS = 16
# Maximum vertices of a triangle clipped by 6 planes (3 + 6).
MAX_CLIP_VERTS = 9


class RasterResult(NamedTuple):
    """What one rasterization pass produces, all (H, W) with row 0 at the top (the kernel's
    render targets, a Numba record).

    depth: float32 window depth in [0, 1] of the nearest surface, 1.0 where nothing was drawn.
    second_depth: float32 window depth of the second-nearest surface, 1.0 where fewer than two.
    linear_depth: float32 view-space distance along the view axis (-z_view, world units) of
        the nearest surface, +inf where nothing was drawn.
    triangle_id: int32 index of the nearest triangle in the input, -1 where nothing was drawn.
    """

    depth: np.ndarray
    second_depth: np.ndarray
    linear_depth: np.ndarray
    triangle_id: np.ndarray


class SubTriangles(NamedTuple):
    """Clipped, snapped triangles ready to rasterize, one row each (S rows).

    x, y: (S, 3) int64 window positions in 1/SUBPIXEL pixels (row 0 at the top), positive
    signed area; z: (S, 3) float64 window depth; fx, fy: (S, 3) float64 unsnapped window
    positions in pixels (the depth plane is built on them); tri: (S,) int32 input triangle
    index, -1 for an empty slot.
    """

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    fx: np.ndarray
    fy: np.ndarray
    tri: np.ndarray


class SnappedPolygon(NamedTuple):
    """Scratch of one clipped polygon in window coordinates (MAX_CLIP_VERTS entries each):
    x, y int64 snapped to 1/SUBPIXEL pixel; z window depth; fx, fy unsnapped, in pixels."""

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    fx: np.ndarray
    fy: np.ndarray


def _sub_triangles(n: int) -> SubTriangles:
    return SubTriangles(np.empty((n, 3), dtype=np.int64), np.empty((n, 3), dtype=np.int64),
                        np.empty((n, 3), dtype=np.float64), np.empty((n, 3), dtype=np.float64),
                        np.empty((n, 3), dtype=np.float64), np.empty(n, dtype=np.int32))


@njit(cache=True)
def _clip_triangle(tri, m, gx, gy, buf_a, buf_b):
    """Clip one world-space triangle in homogeneous clip space; returns the vertex count.

    ``buf_a`` (MAX_CLIP_VERTS, 4) receives the clip-space polygon (x, y, z, w); ``buf_b`` is
    scratch. The planes are z >= -w (near), z <= w (far), |x| <= gx*w, |y| <= gy*w (guard band).
    """
    for i in range(3):
        for r in range(4):
            buf_a[i, r] = m[r, 0] * tri[i, 0] + m[r, 1] * tri[i, 1] + m[r, 2] * tri[i, 2] + m[r, 3]
    # Most triangles lie inside every plane: keep them as they are.
    inside = True
    for i in range(3):
        x, y, z, w = buf_a[i, 0], buf_a[i, 1], buf_a[i, 2], buf_a[i, 3]
        if z + w < 0.0 or w - z < 0.0 or x + gx * w < 0.0 or gx * w - x < 0.0 or y + gy * w < 0.0 or gy * w - y < 0.0:
            inside = False
    if inside:
        return 3 if buf_a[0, 3] > 0.0 and buf_a[1, 3] > 0.0 and buf_a[2, 3] > 0.0 else 0
    n = 3
    # (coefficients of x, y, z, w) of each plane: inside when the dot product is >= 0.
    for plane in range(6):
        if plane == 0:
            px, py, pz, pw = 0.0, 0.0, 1.0, 1.0
        elif plane == 1:
            px, py, pz, pw = 0.0, 0.0, -1.0, 1.0
        elif plane == 2:
            px, py, pz, pw = 1.0, 0.0, 0.0, gx
        elif plane == 3:
            px, py, pz, pw = -1.0, 0.0, 0.0, gx
        elif plane == 4:
            px, py, pz, pw = 0.0, 1.0, 0.0, gy
        else:
            px, py, pz, pw = 0.0, -1.0, 0.0, gy
        src = buf_a if plane % 2 == 0 else buf_b
        dst = buf_b if plane % 2 == 0 else buf_a
        all_inside = True
        for i in range(n):
            if px * src[i, 0] + py * src[i, 1] + pz * src[i, 2] + pw * src[i, 3] < 0.0:
                all_inside = False
        if all_inside:
            for i in range(n):
                for r in range(4):
                    dst[i, r] = src[i, r]
            continue
        k = 0
        for i in range(n):
            j = (i + 1) % n
            di = px * src[i, 0] + py * src[i, 1] + pz * src[i, 2] + pw * src[i, 3]
            dj = px * src[j, 0] + py * src[j, 1] + pz * src[j, 2] + pw * src[j, 3]
            if di >= 0.0:
                for r in range(4):
                    dst[k, r] = src[i, r]
                k += 1
            if (di >= 0.0) != (dj >= 0.0):
                # Interpolate from the inside vertex to the outside one, so the two triangles
                # sharing this edge compute the very same intersection point.
                if di >= 0.0:
                    t = di / (di - dj)
                    for r in range(4):
                        dst[k, r] = src[i, r] + t * (src[j, r] - src[i, r])
                else:
                    t = dj / (dj - di)
                    for r in range(4):
                        dst[k, r] = src[j, r] + t * (src[i, r] - src[j, r])
                k += 1
        n = k
        if n < 3:
            return 0
    # Only a vertex at clip-space origin (a singular clip_from_world) is inside every plane with
    # w = 0: drop such a polygon rather than divide by its w.
    for i in range(n):
        if buf_a[i, 3] <= 0.0:
            return 0
    return n  # six planes, alternating buffers: the last one wrote into buf_a


@njit(cache=True)
def _snap_polygon(poly, n, width, height, snapped):
    """Perspective divide + viewport transform of a clipped polygon (n vertices) into ``snapped``.

    ``snapped.x, y`` get the coordinates snapped to subpixels (for coverage), ``fx, fy`` the
    exact ones in pixels (for the depth plane, so depth is the surface's at the pixel centre).
    """
    xs, ys, zs, fxs, fys = snapped
    for i in range(n):
        w = poly[i, 3]
        x_ndc = poly[i, 0] / w
        y_ndc = poly[i, 1] / w
        z_ndc = poly[i, 2] / w
        # Row 0 is the top of the image: window y grows downwards from NDC y = +1.
        fxs[i] = (x_ndc + 1.0) * 0.5 * width
        fys[i] = (1.0 - y_ndc) * 0.5 * height
        xs[i] = np.int64(np.round(fxs[i] * SUBPIXEL))
        ys[i] = np.int64(np.round(fys[i] * SUBPIXEL))
        zs[i] = 0.5 * z_ndc + 0.5


@njit(cache=True)
def _emit_fan(snapped, n, tri_index, width, height, subs, start):
    """Write the fan triangles of a snapped polygon (n vertices) that can cover a pixel centre,
    from slot ``start`` of ``subs``.

    Each is stored with positive signed area (vertices swapped if needed: no culling).
    Triangles with zero area, or whose bounding box holds no pixel centre of the image, are
    dropped. Returns the number written (or that would be written if ``subs`` is empty).
    """
    xs, ys, zs, fxs, fys = snapped
    count = 0
    for k in range(1, n - 1):
        x0, y0, x1, y1, x2, y2 = xs[0], ys[0], xs[k], ys[k], xs[k + 1], ys[k + 1]
        area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
        if area == 0:
            continue
        col_lo = max((min(x0, min(x1, x2)) - HALF_PIXEL + SUBPIXEL - 1) // SUBPIXEL, 0)
        col_hi = min((max(x0, max(x1, x2)) - HALF_PIXEL) // SUBPIXEL, width - 1)
        row_lo = max((min(y0, min(y1, y2)) - HALF_PIXEL + SUBPIXEL - 1) // SUBPIXEL, 0)
        row_hi = min((max(y0, max(y1, y2)) - HALF_PIXEL) // SUBPIXEL, height - 1)
        if col_lo > col_hi or row_lo > row_hi:
            continue
        if subs.x.shape[0] > 0:
            s = start + count
            a, b = (k, k + 1) if area > 0 else (k + 1, k)
            subs.x[s, 0], subs.x[s, 1], subs.x[s, 2] = xs[0], xs[a], xs[b]
            subs.y[s, 0], subs.y[s, 1], subs.y[s, 2] = ys[0], ys[a], ys[b]
            subs.z[s, 0], subs.z[s, 1], subs.z[s, 2] = zs[0], zs[a], zs[b]
            subs.fx[s, 0], subs.fx[s, 1], subs.fx[s, 2] = fxs[0], fxs[a], fxs[b]
            subs.fy[s, 0], subs.fy[s, 1], subs.fy[s, 2] = fys[0], fys[a], fys[b]
            subs.tri[s] = tri_index
        count += 1
    return count


# Triangles per parallel work item of the setup pass (scratch buffers are allocated per chunk).
SETUP_CHUNK = 4096


@njit(cache=True, parallel=True)
def _setup_kernel(triangles, clip_from_world, width, height, gx, gy, counts, offsets, subs, count_only):
    """Clip and snap every triangle; first call counts sub-triangles, second call writes them.

    gx, gy: the guard band in NDC units; counts, offsets: (T,) int64 sub-triangles of each
    input triangle and where they start in ``subs`` (a SubTriangles, empty when counting).
    """
    n_tris = triangles.shape[0]
    n_chunks = (n_tris + SETUP_CHUNK - 1) // SETUP_CHUNK
    # Records are passed into the parallel loop as their arrays (a parfor copies tuples by value).
    sub_x, sub_y, sub_z, sub_fx, sub_fy, sub_tri = subs
    for chunk in prange(n_chunks):
        chunk_subs = SubTriangles(sub_x, sub_y, sub_z, sub_fx, sub_fy, sub_tri)
        poly = np.empty((MAX_CLIP_VERTS, 4))
        scratch = np.empty((MAX_CLIP_VERTS, 4))
        snapped = SnappedPolygon(np.empty(MAX_CLIP_VERTS, dtype=np.int64), np.empty(MAX_CLIP_VERTS, dtype=np.int64),
                                 np.empty(MAX_CLIP_VERTS), np.empty(MAX_CLIP_VERTS), np.empty(MAX_CLIP_VERTS))
        for t in range(chunk * SETUP_CHUNK, min((chunk + 1) * SETUP_CHUNK, n_tris)):
            if count_only and _trivially_inside(triangles[t], clip_from_world, gx, gy):
                counts[t] = 1  # reserve one slot; the write pass marks it dead if it covers nothing
                continue
            n = _clip_triangle(triangles[t], clip_from_world, gx, gy, poly, scratch)
            if n < 3:
                if not count_only and counts[t] > 0:
                    sub_tri[offsets[t]] = -1  # a reserved slot that turned out empty
                continue
            _snap_polygon(poly, n, width, height, snapped)
            if count_only:
                counts[t] = _emit_fan(snapped, n, t, width, height, chunk_subs, 0)
            elif _emit_fan(snapped, n, t, width, height, chunk_subs, offsets[t]) < counts[t]:
                sub_tri[offsets[t]] = -1  # the reserved slot of an unclipped triangle stays empty


@njit(cache=True, inline="always")
def _trivially_inside(tri, m, gx, gy):
    """True when all three vertices are inside every clipping plane (no clipping needed)."""
    for i in range(3):
        x = m[0, 0] * tri[i, 0] + m[0, 1] * tri[i, 1] + m[0, 2] * tri[i, 2] + m[0, 3]
        y = m[1, 0] * tri[i, 0] + m[1, 1] * tri[i, 1] + m[1, 2] * tri[i, 2] + m[1, 3]
        z = m[2, 0] * tri[i, 0] + m[2, 1] * tri[i, 1] + m[2, 2] * tri[i, 2] + m[2, 3]
        w = m[3, 0] * tri[i, 0] + m[3, 1] * tri[i, 1] + m[3, 2] * tri[i, 2] + m[3, 3]
        if z + w < 0.0 or w - z < 0.0 or x + gx * w < 0.0 or gx * w - x < 0.0 or y + gy * w < 0.0 or gy * w - y < 0.0:
            return False
    return True


@njit(cache=True)
def _bin_kernel(sub_y, sub_tri, height, band_rows):
    """Assign sub-triangles to the row bands their rows overlap, preserving input order
    (slots whose ``sub_tri`` is -1 are empty)."""
    n_bands = (height + band_rows - 1) // band_rows
    n = sub_y.shape[0]
    first = np.empty(n, dtype=np.int64)
    last = np.empty(n, dtype=np.int64)
    band_count = np.zeros(n_bands + 1, dtype=np.int64)
    for s in range(n):
        ymin = min(sub_y[s, 0], min(sub_y[s, 1], sub_y[s, 2]))
        ymax = max(sub_y[s, 0], max(sub_y[s, 1], sub_y[s, 2]))
        # Rows whose centres (r + 0.5) lie in [ymin, ymax].
        r0 = max((ymin - HALF_PIXEL + SUBPIXEL - 1) // SUBPIXEL, 0)
        r1 = min((ymax - HALF_PIXEL) // SUBPIXEL, height - 1)
        if r1 < r0 or sub_tri[s] < 0:
            first[s], last[s] = 1, 0
            continue
        first[s], last[s] = r0 // band_rows, r1 // band_rows
        for b in range(first[s], last[s] + 1):
            band_count[b + 1] += 1
    for b in range(n_bands):
        band_count[b + 1] += band_count[b]
    fill = band_count[:-1].copy()
    items = np.empty(band_count[n_bands], dtype=np.int64)
    for s in range(n):
        for b in range(first[s], last[s] + 1):
            items[fill[b]] = s
            fill[b] += 1
    return band_count, items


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


@njit(cache=True)
def _linear_from_window(d, m22, m23, m32, m33):
    """Distance along the view axis (-z_view) of window depth ``d`` under a GL projection."""
    z_ndc = 2.0 * d - 1.0
    z_view = (m23 - z_ndc * m33) / (z_ndc * m32 - m22)
    return -z_view


@njit(cache=True)
def _raster_band(band, band_rows, items, start, stop, subs, target, depth_coeffs):
    """Rasterize the sub-triangles ``items[start:stop]`` into the rows of one band of ``target``
    (a RasterResult); ``depth_coeffs`` = (P22, P23, P32, P33) of the projection turn window
    depth into linear depth.

    For each row of a triangle the covered columns are found exactly from the three integer
    edge functions E(p) = (b - a) x (p - a), which are linear in the pixel centre's x.
    """
    depth, second_depth, linear_depth, tri_id = target
    height, width = depth.shape
    sub_x, sub_y, sub_z, sub_fx, sub_fy, sub_tri = subs
    m22, m23, m32, m33 = depth_coeffs[0], depth_coeffs[1], depth_coeffs[2], depth_coeffs[3]
    row_lo = band * band_rows
    row_hi = min(row_lo + band_rows, height) - 1
    # Each band clears its own rows: the first touch of the memory happens in parallel.
    for row in range(row_lo, row_hi + 1):
        for col in range(width):
            depth[row, col] = 1.0
            second_depth[row, col] = 1.0
            linear_depth[row, col] = np.inf
            tri_id[row, col] = -1
    for item in range(start, stop):
        s = items[item]
        x0, x1, x2 = sub_x[s, 0], sub_x[s, 1], sub_x[s, 2]
        y0, y1, y2 = sub_y[s, 0], sub_y[s, 1], sub_y[s, 2]
        z0, z1, z2 = sub_z[s, 0], sub_z[s, 1], sub_z[s, 2]
        tid = sub_tri[s]
        # Depth plane through the exact (unsnapped) window positions, in pixel units.
        fx0, fx1, fx2 = sub_fx[s, 0], sub_fx[s, 1], sub_fx[s, 2]
        fy0, fy1, fy2 = sub_fy[s, 0], sub_fy[s, 1], sub_fy[s, 2]
        area = (fx1 - fx0) * (fy2 - fy0) - (fx2 - fx0) * (fy1 - fy0)
        if area == 0.0:
            # Degenerate before snapping: use the snapped positions, which have area.
            fx0, fx1, fx2 = x0 / SUBPIXEL, x1 / SUBPIXEL, x2 / SUBPIXEL
            fy0, fy1, fy2 = y0 / SUBPIXEL, y1 / SUBPIXEL, y2 / SUBPIXEL
            area = (fx1 - fx0) * (fy2 - fy0) - (fx2 - fx0) * (fy1 - fy0)
        dzdx = ((z1 - z0) * (fy2 - fy0) - (z2 - z0) * (fy1 - fy0)) / area
        dzdy = ((fx1 - fx0) * (z2 - z0) - (fx2 - fx0) * (z1 - z0)) / area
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
        ia = 1.0 / dya if dya != 0 else 0.0
        ib = 1.0 / dyb if dyb != 0 else 0.0
        ic = 1.0 / dyc if dyc != 0 else 0.0
        for row in range(r0, r1 + 1):
            py = np.int64(row) * SUBPIXEL + HALF_PIXEL
            col_lo, col_hi = _edge_span(py, x0, y0, dxa, dya, ta, ia, np.int64(0), np.int64(width - 1), width)
            col_lo, col_hi = _edge_span(py, x1, y1, dxb, dyb, tb, ib, col_lo, col_hi, width)
            col_lo, col_hi = _edge_span(py, x2, y2, dxc, dyc, tc, ic, col_lo, col_hi, width)
            fpy = (row + 0.5) - fy0
            for col in range(col_lo, col_hi + 1):
                fpx = (col + 0.5) - fx0
                z64 = z0 + dzdx * fpx + dzdy * fpy
                z64 = min(max(z64, 0.0), 1.0)
                z = np.float32(z64)
                d = depth[row, col]
                if z < d or (z == d and tid < tri_id[row, col]):
                    second_depth[row, col] = d
                    depth[row, col] = z
                    tri_id[row, col] = tid
                    linear_depth[row, col] = np.float32(
                        _linear_from_window(z64, m22, m23, m32, m33))
                elif z < second_depth[row, col]:
                    second_depth[row, col] = z


@njit(cache=True, parallel=True)
def _raster_kernel(band_start, items, band_rows, subs, target, depth_coeffs):
    """Rasterize every band in parallel: band b draws ``items[band_start[b]:band_start[b + 1]]``."""
    n_bands = band_start.shape[0] - 1
    # Records are passed into the parallel loop as their arrays (a parfor copies tuples by value).
    sub_x, sub_y, sub_z, sub_fx, sub_fy, sub_tri = subs
    depth, second_depth, linear_depth, tri_id = target
    for band in prange(n_bands):
        _raster_band(band, band_rows, items, band_start[band], band_start[band + 1],
                     SubTriangles(sub_x, sub_y, sub_z, sub_fx, sub_fy, sub_tri),
                     RasterResult(depth, second_depth, linear_depth, tri_id), depth_coeffs)


# The clip-space coordinates of every vertex stay below this magnitude, so the clipping
# arithmetic (products with the guard band, differences of plane distances) stays finite.
CLIP_RANGE = 1e280
# Bytes of one (H, W) render target (depth, second depth, linear depth: float32; id: int32).
TARGET_BYTES_PER_PIXEL = 16
# Bytes of the per-triangle setup arrays (counts, offsets: int64) and of one sub-triangle
# (x, y: int64, z, fx, fy: float64, three each, tri: int32, and its binning).
SETUP_BYTES_PER_TRIANGLE = 16
SUB_TRIANGLE_BYTES = 5 * 3 * 8 + 4 + 2 * 8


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


def _check_projection(m, proj, tris):
    """The clip-space coordinates stay within CLIP_RANGE and window depth maps back to linear
    depth (no division by zero for any depth in [0, 1])."""
    reach = float(max(-tris.min(), tris.max())) if tris.size else 0.0
    bound = float(np.max(np.abs(m[:, :3]).sum(axis=1) * reach + np.abs(m[:, 3])))
    if not bound <= CLIP_RANGE:
        raise ParameterError(f"clip_from_view @ view_from_world takes the triangles beyond the rasterizer's range "
                             f"(|clip| up to {bound:.3g})")
    lo, hi = -proj[3, 2] - proj[2, 2], proj[3, 2] - proj[2, 2]  # z_ndc * P32 - P22 at z_ndc = -1, 1
    if not (lo > 0 and hi > 0) and not (lo < 0 and hi < 0):
        raise ParameterError("clip_from_view does not map window depth in [0, 1] back to a linear depth "
                             f"(P22 = {proj[2, 2]:g}, P32 = {proj[3, 2]:g})")


def rasterize(triangles: np.ndarray, view_from_world: np.ndarray, clip_from_view: np.ndarray,
              width: int, height: int) -> RasterResult:
    """Rasterize a world-space triangle soup into a (height, width) z-buffer.

    Args:
        triangles: (T, 3, 3) float array, world-space vertex positions of each triangle.
            Both windings are drawn (no culling).
        view_from_world: 4x4 view matrix (column vectors), e.g. gluLookAt's.
        clip_from_view: 4x4 gluPerspective or glOrtho projection to OpenGL clip space; its
            third and fourth rows also turn window depth back into linear depth.
        width, height: image size in pixels.

    Returns:
        A :class:`RasterResult`; ``triangle_id`` indexes ``triangles``.
    Raises ParameterError on bad arguments and ResourceError before allocating buffers
    that would not fit in memory.
    """
    tris = check_triangles(triangles)
    width, height = check_side("width", width), check_side("height", height)
    if tris.shape[0] > MAX_TRIANGLES:
        raise ParameterError(f"at most {MAX_TRIANGLES} triangles (int32 ids), got {tris.shape[0]}")
    view = check_matrix("view_from_world", view_from_world)
    proj = check_matrix("clip_from_view", clip_from_view)
    check_bytes(width * height * TARGET_BYTES_PER_PIXEL + tris.shape[0] * SETUP_BYTES_PER_TRIANGLE,
                f"a {width}x{height} rasterization of {tris.shape[0]:,} triangles")
    target = RasterResult(np.empty((height, width), dtype=np.float32), np.empty((height, width), dtype=np.float32),
                          np.empty((height, width), dtype=np.float32), np.empty((height, width), dtype=np.int32))
    rasterize_into(tris, view, proj, target)
    return target


def rasterize_into(tris: np.ndarray, view: np.ndarray, proj: np.ndarray, target: RasterResult) -> None:
    """:func:`rasterize` into the (H, W) C-contiguous arrays of ``target`` (cleared here);
    ``tris`` (T, 3, 3) and the matrices as :func:`check_triangles` and :func:`check_matrix`
    return them."""
    height, width = target.depth.shape
    m = proj @ view
    _check_projection(m, proj, tris)
    # Guard band in NDC units per axis (GUARD_BAND_PX pixels beyond the viewport centre).
    gx = GUARD_BAND_PX / (0.5 * width)
    gy = GUARD_BAND_PX / (0.5 * height)
    n_tris = tris.shape[0]
    counts = np.zeros(n_tris, dtype=np.int64)
    _setup_kernel(tris, m, width, height, gx, gy, counts, counts, _sub_triangles(0), True)
    offsets = np.zeros(n_tris, dtype=np.int64)
    if n_tris:
        np.cumsum(counts[:-1], out=offsets[1:])
    n_sub = int(counts.sum())
    check_bytes(n_sub * SUB_TRIANGLE_BYTES, f"the {n_sub:,} clipped triangles of a {width}x{height} rasterization")
    subs = _sub_triangles(n_sub)
    if n_sub:
        _setup_kernel(tris, m, width, height, gx, gy, counts, offsets, subs, False)
    band_start, items = _bin_kernel(subs.y, subs.tri, height, BAND_ROWS)
    # Cleared by the kernel (1.0, 1.0, +inf, -1), band by band.
    depth_coeffs = np.array([proj[2, 2], proj[2, 3], proj[3, 2], proj[3, 3]])
    _raster_kernel(band_start, items, BAND_ROWS, subs, target, depth_coeffs)
