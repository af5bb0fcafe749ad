"""The rasterizer's triangle setup: clip, snap, build the depth plane, bin into row bands.

Steps 1-3 of :mod:`shadowlab.core.raster` (clip-space transform, homogeneous clipping,
perspective divide and snapping) and the per-triangle part of step 5 (the window-depth
plane), done once per triangle so the band loop only walks pixels. The result is a
:class:`SubTriangles` record, then :func:`bin_sub_triangles` lists, per band of rows, the
sub-triangles overlapping it in input order.

The vertices are transformed, tested against the clipping planes and divided by w
VERTEX_BLOCK triangles at a time, in one loop LLVM vectorises (``_vertices_block``); the rest
(snapping, the fan of a clipped polygon, the depth plane) runs per triangle, inlined.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from .parallel import run_items

# Window coordinates are snapped to 1/2**SUBPIXEL_BITS pixel (GL implementations use 8 bits).
SUBPIXEL_BITS = 8
SUBPIXEL = 1 << SUBPIXEL_BITS
HALF_PIXEL = SUBPIXEL // 2
# Geometry is clipped to this many pixels around the viewport, which keeps every integer
# edge function below 2**62 (coordinates < 2**(21+8), products < 2**60) and every snapped
# coordinate inside int32.
GUARD_BAND_PX = 1 << 21
# Maximum vertices of a triangle clipped by 6 planes (3 + 6).
MAX_CLIP_VERTS = 9
# Rows per band, the rasterizer's parallel work item (raster._raster_band): small enough to
# balance 2 cores, large enough to amortise.
BAND_ROWS = 16
# Triangles per parallel work item of the setup and binning passes.
SETUP_CHUNK = 4096
# Triangles whose vertices one vectorised loop transforms before the per-triangle setup: their
# scratch (9 float64 each) stays in the L1 cache.
VERTEX_BLOCK = 256
# Depth plane columns of SubTriangles.plane.
PLANE_Z0, PLANE_DZDX, PLANE_DZDY, PLANE_X0, PLANE_Y0 = range(5)
# Bytes of one sub-triangle (x, y: 3 int32 each, plane: 5 float64, tri: int32) and of its
# binning (its entry in the band lists: int64).
SUB_TRIANGLE_BYTES = 6 * 4 + 5 * 8 + 4 + 8


class SubTriangles(NamedTuple):
    """Clipped, snapped triangles ready to rasterize, one row each (S rows).

    x, y: (S, 3) int32 window positions in 1/SUBPIXEL pixels (row 0 at the top), positive
    signed area; plane: (S, 5) float64 window-depth plane z(px, py) = z0 + dzdx (px - x0) +
    dzdy (py - y0) in pixel units (columns PLANE_*), built on the unsnapped vertices; tri: (S,)
    int32 input triangle index, -1 for an empty slot.
    """

    x: np.ndarray
    y: np.ndarray
    plane: np.ndarray
    tri: np.ndarray


class SnappedPolygon(NamedTuple):
    """Scratch of one clipped polygon in window coordinates (MAX_CLIP_VERTS entries each):
    x, y int64 snapped to 1/SUBPIXEL pixel; z window depth; fx, fy unsnapped, in pixels."""

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    fx: np.ndarray
    fy: np.ndarray


def sub_triangles(n: int) -> SubTriangles:
    """An uninitialised SubTriangles of n rows."""
    return SubTriangles(np.empty((n, 3), dtype=np.int32), np.empty((n, 3), dtype=np.int32),
                        np.empty((n, 5), dtype=np.float64), np.empty(n, dtype=np.int32))


@njit(cache=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)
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


@njit(cache=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)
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
        # round(): llvm.rint (half to even) then the int64 conversion, as np.int64(np.round(v)),
        # without compiling np.round's decimals branch (0.3 s).
        xs[i] = round(fxs[i] * SUBPIXEL)
        ys[i] = round(fys[i] * SUBPIXEL)
        zs[i] = 0.5 * z_ndc + 0.5


# Inlined by LLVM where called (a call with its 18 arguments made the write pass 1.2x slower).
@njit(cache=True, forceinline=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _store_sub_triangle(subs, s, tri_index, x0, x1, x2, y0, y1, y2, z0, z1, z2, fx0, fx1, fx2, fy0, fy1, fy2):
    """Write sub-triangle ``s`` of ``subs``: snapped vertices (x, y, int64 subpixels, positive
    signed area), window depths z and unsnapped window positions (fx, fy, pixels) of its three
    vertices. The window-depth plane goes through the unsnapped vertices (the snapped ones if
    those are collinear), in pixel units from vertex 0."""
    sub_x, sub_y, sub_plane, sub_tri = subs
    sub_x[s, 0], sub_x[s, 1], sub_x[s, 2] = x0, x1, x2
    sub_y[s, 0], sub_y[s, 1], sub_y[s, 2] = y0, y1, y2
    farea = (fx1 - fx0) * (fy2 - fy0) - (fx2 - fx0) * (fy1 - fy0)
    if farea == 0.0:
        fx0, fx1, fx2 = x0 / SUBPIXEL, x1 / SUBPIXEL, x2 / SUBPIXEL
        fy0, fy1, fy2 = y0 / SUBPIXEL, y1 / SUBPIXEL, y2 / SUBPIXEL
        farea = (fx1 - fx0) * (fy2 - fy0) - (fx2 - fx0) * (fy1 - fy0)
    sub_plane[s, PLANE_Z0] = z0
    sub_plane[s, PLANE_DZDX] = ((z1 - z0) * (fy2 - fy0) - (z2 - z0) * (fy1 - fy0)) / farea
    sub_plane[s, PLANE_DZDY] = ((fx1 - fx0) * (z2 - z0) - (fx2 - fx0) * (z1 - z0)) / farea
    sub_plane[s, PLANE_X0] = fx0
    sub_plane[s, PLANE_Y0] = fy0
    sub_tri[s] = tri_index


@njit(cache=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)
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
            _store_sub_triangle(subs, s, tri_index, xs[0], xs[a], xs[b], ys[0], ys[a], ys[b], zs[0], zs[a], zs[b],
                                fxs[0], fxs[a], fxs[b], fys[0], fys[a], fys[b])
        count += 1
    return count


# A callee only kernels call: no Python or C entry point to compile.
_callee = njit(cache=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)
# Device functions LLVM inlines into a vectorised loop: no branches, no bounds-error paths.
_vector_callee = njit(cache=True, _nrt=False, error_model="numpy", forceinline=True, no_cpython_wrapper=True,
                      no_cfunc_wrapper=True)


class WindowVertices(NamedTuple):
    """Scratch of one block of VERTEX_BLOCK triangles (the setup's first, vectorised step): for
    vertex i of the block's triangle k, at [i * VERTEX_BLOCK + k], the unsnapped window position
    fx, fy (pixels, row 0 at the top) and window depth z (float64); ``inside[k]`` is 1 when all
    three vertices are inside every clipping plane (``positive[k]``: and have w > 0)."""

    fx: np.ndarray
    fy: np.ndarray
    z: np.ndarray
    inside: np.ndarray
    positive: np.ndarray


@_vector_callee
def _vertices_block(flat, m, gx, gy, width, height, t_lo, t_hi, verts):
    """Transform the vertices of triangles [t_lo, t_hi) (at most VERTEX_BLOCK; ``flat``: the
    (T * 9,) world positions) to clip space, test them against the clipping planes and divide
    them into window coordinates, into ``verts`` (a WindowVertices). One loop over the
    triangles, without branches, so LLVM computes four at a time; the arithmetic is
    _clip_triangle's and _snap_polygon's, operation for operation. The counting pass divides
    too: it waits on memory, and one loop compiles faster than two."""
    fxs, fys, zs, inside, positive = verts
    m00, m01, m02, m03 = m[0, 0], m[0, 1], m[0, 2], m[0, 3]
    m10, m11, m12, m13 = m[1, 0], m[1, 1], m[1, 2], m[1, 3]
    m20, m21, m22, m23 = m[2, 0], m[2, 1], m[2, 2], m[2, 3]
    m30, m31, m32, m33 = m[3, 0], m[3, 1], m[3, 2], m[3, 3]
    for t in range(t_lo, t_hi):
        k = np.uint64(t - t_lo)
        all_in = True
        all_positive = True
        for i in range(3):
            b = np.uint64(t) * np.uint64(9) + np.uint64(3 * i)
            px, py, pz = flat[b], flat[b + np.uint64(1)], flat[b + np.uint64(2)]
            x = m00 * px + m01 * py + m02 * pz + m03
            y = m10 * px + m11 * py + m12 * pz + m13
            z = m20 * px + m21 * py + m22 * pz + m23
            w = m30 * px + m31 * py + m32 * pz + m33
            out = (z + w < 0.0) | (w - z < 0.0) | (x + gx * w < 0.0) | (gx * w - x < 0.0) | \
                (y + gy * w < 0.0) | (gy * w - y < 0.0)
            all_in = all_in & (not out)
            all_positive = all_positive & (w > 0.0)
            v = np.uint64(i * VERTEX_BLOCK) + k
            fxs[v] = (x / w + 1.0) * 0.5 * width
            fys[v] = (1.0 - y / w) * 0.5 * height
            zs[v] = 0.5 * (z / w) + 0.5
        inside[k] = all_in
        positive[k] = all_positive


# Inlined by LLVM: the call passed its three records' 60 words on the stack per triangle.
@njit(cache=True, forceinline=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _emit_unclipped(verts, k, width, height, t, subs, slot):
    """The write pass of a triangle inside every clipping plane with w > 0 (almost every
    triangle), block entry ``k`` of ``verts``, into ``slot``: _snap_polygon's rounding and
    _emit_fan's steps for an unclipped triangle on scalars instead of the polygon scratch, so
    the same sub-triangle. Marks the slot empty when the triangle covers no pixel centre."""
    fxs, fys, zs = verts.fx, verts.fy, verts.z
    fx0, fx1, fx2 = fxs[k], fxs[VERTEX_BLOCK + k], fxs[2 * VERTEX_BLOCK + k]
    fy0, fy1, fy2 = fys[k], fys[VERTEX_BLOCK + k], fys[2 * VERTEX_BLOCK + k]
    z0, z1, z2 = zs[k], zs[VERTEX_BLOCK + k], zs[2 * VERTEX_BLOCK + k]
    sx0, sy0 = np.int64(round(fx0 * SUBPIXEL)), np.int64(round(fy0 * SUBPIXEL))
    sx1, sy1 = np.int64(round(fx1 * SUBPIXEL)), np.int64(round(fy1 * SUBPIXEL))
    sx2, sy2 = np.int64(round(fx2 * SUBPIXEL)), np.int64(round(fy2 * SUBPIXEL))
    area = (sx1 - sx0) * (sy2 - sy0) - (sx2 - sx0) * (sy1 - sy0)
    col_lo = max((min(sx0, min(sx1, sx2)) - HALF_PIXEL + SUBPIXEL - 1) // SUBPIXEL, 0)
    col_hi = min((max(sx0, max(sx1, sx2)) - HALF_PIXEL) // SUBPIXEL, width - 1)
    row_lo = max((min(sy0, min(sy1, sy2)) - HALF_PIXEL + SUBPIXEL - 1) // SUBPIXEL, 0)
    row_hi = min((max(sy0, max(sy1, sy2)) - HALF_PIXEL) // SUBPIXEL, height - 1)
    if area == 0 or col_lo > col_hi or row_lo > row_hi:
        subs.tri[slot] = -1
        return
    if area < 0:  # positive signed area: vertices 1 and 2 swapped, as _emit_fan does
        sx1, sx2, sy1, sy2, z1, z2, fx1, fx2, fy1, fy2 = sx2, sx1, sy2, sy1, z2, z1, fx2, fx1, fy2, fy1
    _store_sub_triangle(subs, slot, t, sx0, sx1, sx2, sy0, sy1, sy2, z0, z1, z2, fx0, fx1, fx2, fy0, fy1, fy2)


@njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _setup_chunk(triangles, flat, clip_from_world, width, height, gx, gy, counts, offsets, subs, count_only, chunk,
                 poly, scratch, snapped, verts):
    """Triangles ``chunk * SETUP_CHUNK`` up to the next chunk of :func:`setup_kernel`, with its
    scratch (poly, scratch: (MAX_CLIP_VERTS, 4); snapped: a SnappedPolygon; verts: a
    WindowVertices), VERTEX_BLOCK triangles at a time; ``flat``: ``triangles`` as (T * 9,)."""
    n_tris = triangles.shape[0]
    sub_tri = subs.tri
    for t_lo in range(chunk * SETUP_CHUNK, min((chunk + 1) * SETUP_CHUNK, n_tris), VERTEX_BLOCK):
        t_hi = min(t_lo + VERTEX_BLOCK, n_tris)
        _vertices_block(flat, clip_from_world, gx, gy, width, height, t_lo, t_hi, verts)
        for t in range(t_lo, t_hi):
            k = t - t_lo
            if count_only and verts.inside[k]:
                counts[t] = 1  # reserve one slot; the write pass marks it dead if it covers nothing
                continue
            if not count_only and counts[t] == 1 and verts.inside[k] and verts.positive[k]:
                _emit_unclipped(verts, k, width, height, t, subs, offsets[t])
                continue
            n = _clip_triangle(triangles[t], clip_from_world, gx, gy, poly, scratch)
            if n < 3:
                if not count_only and counts[t] > 0:
                    sub_tri[offsets[t]] = -1  # a reserved slot that turned out empty
                continue
            _snap_polygon(poly, n, width, height, snapped)
            if count_only:
                counts[t] = _emit_fan(snapped, n, t, width, height, subs, np.int64(0))
            elif _emit_fan(snapped, n, t, width, height, subs, offsets[t]) < counts[t]:
                sub_tri[offsets[t]] = -1  # the reserved slot of an unclipped triangle stays empty


@njit(cache=True, nogil=True)
def setup_kernel(triangles, clip_from_world, width, height, gx, gy, counts, offsets, subs, count_only, chunk_lo,
                 chunk_hi):
    """Clip and snap the triangles of chunks [chunk_lo, chunk_hi) (SETUP_CHUNK each; run over
    all chunks by parallel.run_items); the first call counts sub-triangles, the second writes them.

    gx, gy: the guard band in NDC units; counts, offsets: (T,) int64 sub-triangles of each
    input triangle and where they start in ``subs`` (a SubTriangles, empty when counting).
    """
    poly = np.empty((MAX_CLIP_VERTS, 4))
    scratch = np.empty((MAX_CLIP_VERTS, 4))
    snapped = SnappedPolygon(np.empty(MAX_CLIP_VERTS, dtype=np.int64), np.empty(MAX_CLIP_VERTS, dtype=np.int64),
                             np.empty(MAX_CLIP_VERTS), np.empty(MAX_CLIP_VERTS), np.empty(MAX_CLIP_VERTS))
    verts = WindowVertices(np.empty(3 * VERTEX_BLOCK), np.empty(3 * VERTEX_BLOCK), np.empty(3 * VERTEX_BLOCK),
                           np.empty(VERTEX_BLOCK, dtype=np.uint8), np.empty(VERTEX_BLOCK, dtype=np.uint8))
    flat = triangles.reshape(triangles.shape[0] * 9)
    for chunk in range(chunk_lo, chunk_hi):
        _setup_chunk(triangles, flat, clip_from_world, width, height, gx, gy, counts, offsets, subs, count_only,
                     chunk, poly, scratch, snapped, verts)


def setup_chunks(n_tris: int) -> int:
    """How many SETUP_CHUNK chunks ``n_tris`` triangles make (setup_kernel's and the binning's items)."""
    return (n_tris + SETUP_CHUNK - 1) // SETUP_CHUNK


@njit(cache=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _band_range(sub_y, s, height):
    """(first, last) band whose rows' centres sub-triangle s covers; first > last if none."""
    ymin = min(sub_y[s, 0], min(sub_y[s, 1], sub_y[s, 2]))
    ymax = max(sub_y[s, 0], max(sub_y[s, 1], sub_y[s, 2]))
    # Rows whose centres (r + 0.5) lie in [ymin, ymax].
    r0 = max((np.int64(ymin) - HALF_PIXEL + SUBPIXEL - 1) // SUBPIXEL, 0)
    r1 = min((np.int64(ymax) - HALF_PIXEL) // SUBPIXEL, height - 1)
    if r1 < r0:
        return np.int64(1), np.int64(0)
    return r0 // BAND_ROWS, r1 // BAND_ROWS  # a constant: shifts, not two 64-bit divisions per sub-triangle


@njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _bin_chunk(sub_y, sub_tri, height, c, chunk_count, chunk_fill, items):
    """Chunk c of the binning: with an empty ``items``, count into ``chunk_count[c, b]`` the
    sub-triangles overlapping band b; else write them from ``chunk_fill[c, b]`` on."""
    n = sub_y.shape[0]
    counting = items.shape[0] == 0
    for s in range(c * SETUP_CHUNK, min((c + 1) * SETUP_CHUNK, n)):
        if sub_tri[s] >= 0:
            first, last = _band_range(sub_y, s, height)
            for b in range(first, last + 1):
                if counting:
                    chunk_count[c, b] += 1
                else:
                    items[chunk_fill[c, b]] = s
                    chunk_fill[c, b] += 1


@njit(cache=True, nogil=True)
def _bin_kernel(sub_y, sub_tri, height, chunk_count, items, chunk_lo, chunk_hi):
    """:func:`_bin_chunk` of chunks [chunk_lo, chunk_hi): counts into ``chunk_count`` when
    ``items`` is empty, else fills ``items`` from the per-band starts ``chunk_count`` holds."""
    for c in range(chunk_lo, chunk_hi):
        _bin_chunk(sub_y, sub_tri, height, c, chunk_count, chunk_count, items)


@njit(cache=True)
def _bin_offsets(chunk_count, band_start):
    """Band starts (band_start[b]) and each chunk's start within each band, in place of its
    count: band b lists chunk 0's sub-triangles, then chunk 1's, ... (input order)."""
    n_chunks, n_bands = chunk_count.shape
    total = 0
    for b in range(n_bands):
        band_start[b] = total
        for c in range(n_chunks):
            k = chunk_count[c, b]
            chunk_count[c, b] = total
            total += k
    band_start[n_bands] = total


def bin_sub_triangles(subs: SubTriangles, height: int):
    """(band_start, items): band b of BAND_ROWS rows draws sub-triangles
    ``items[band_start[b]:band_start[b + 1]]``, in input order (empty slots left out)."""
    n_bands = (height + BAND_ROWS - 1) // BAND_ROWS
    n_chunks = setup_chunks(subs.tri.shape[0])
    chunk_count = np.zeros((n_chunks, n_bands), dtype=np.int64)
    run_items(_bin_kernel, n_chunks, subs.y, subs.tri, height, chunk_count, np.empty(0, dtype=np.int64))
    band_start = np.empty(n_bands + 1, dtype=np.int64)
    _bin_offsets(chunk_count, band_start)
    items = np.empty(band_start[n_bands], dtype=np.int64)
    if items.shape[0]:
        run_items(_bin_kernel, n_chunks, subs.y, subs.tri, height, chunk_count, items)
    return band_start, items
