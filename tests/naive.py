"""Slow, obvious reference implementations in plain Python/NumPy, for tiny images.

They follow docs/conventions.md literally and share no code with the Numba kernels. Where a
result must be bit-identical (snapped vertex positions), the same IEEE-754 float64
operations are written out in the same order; everything else is done differently:
coverage by brute-force evaluation of exact integer edge functions at every pixel centre,
depth by barycentric weights, visibility by per-pixel projection with NumPy matrices.
"""
from __future__ import annotations

import math

import numpy as np

SUB = 256  # 8 subpixel bits
GUARD = 1 << 21


def _clip_space(m, p):
    # Same operation order as the kernel: m[r,0]*x + m[r,1]*y + m[r,2]*z + m[r,3].
    return [m[r][0] * p[0] + m[r][1] * p[1] + m[r][2] * p[2] + m[r][3] for r in range(4)]


def _clip(poly, plane):
    a, b, c, d = plane
    out = []
    n = len(poly)
    for i in range(n):
        p, q = poly[i], poly[(i + 1) % n]
        dp = a * p[0] + b * p[1] + c * p[2] + d * p[3]
        dq = a * q[0] + b * q[1] + c * q[2] + d * q[3]
        if dp >= 0:
            out.append(p)
        if (dp >= 0) != (dq >= 0):
            inside, outside, di, do = (p, q, dp, dq) if dp >= 0 else (q, p, dq, dp)
            t = di / (di - do)
            out.append([inside[k] + t * (outside[k] - inside[k]) for k in range(4)])
    return out


def naive_rasterize(triangles, view, proj, width, height):
    """(depth, second_depth, triangle_id) by brute force; same conventions as shadowlab.core.raster."""
    m = (np.asarray(proj, dtype=np.float64) @ np.asarray(view, dtype=np.float64)).tolist()
    gx = GUARD / (0.5 * width)
    gy = GUARD / (0.5 * height)
    planes = [(0, 0, 1, 1), (0, 0, -1, 1), (1, 0, 0, gx), (-1, 0, 0, gx), (0, 1, 0, gy), (0, -1, 0, gy)]
    depth = np.ones((height, width), dtype=np.float32)
    second = np.ones((height, width), dtype=np.float32)
    tri_id = np.full((height, width), -1, dtype=np.int32)
    fragments = [[[] for _ in range(width)] for _ in range(height)]
    for t, tri in enumerate(np.asarray(triangles, dtype=np.float64).tolist()):
        poly = [_clip_space(m, p) for p in tri]
        for plane in planes:
            poly = _clip(poly, plane)
            if len(poly) < 3:
                break
        if len(poly) < 3:
            continue
        win = []
        for x, y, z, w in poly:
            fx = (x / w + 1.0) * 0.5 * width
            fy = (1.0 - y / w) * 0.5 * height
            win.append((int(np.round(fx * SUB)), int(np.round(fy * SUB)), fx, fy, 0.5 * (z / w) + 0.5))
        for k in range(1, len(win) - 1):
            v = [win[0], win[k], win[k + 1]]
            area = (v[1][0] - v[0][0]) * (v[2][1] - v[0][1]) - (v[2][0] - v[0][0]) * (v[1][1] - v[0][1])
            if area == 0:
                continue
            if area < 0:
                v = [v[0], v[2], v[1]]
                area = -area
            farea = (v[1][2] - v[0][2]) * (v[2][3] - v[0][3]) - (v[2][2] - v[0][2]) * (v[1][3] - v[0][3])
            for row in range(height):
                for col in range(width):
                    px, py = col * SUB + SUB // 2, row * SUB + SUB // 2
                    inside = True
                    for e in range(3):
                        a, b = v[e], v[(e + 1) % 3]
                        dx, dy = b[0] - a[0], b[1] - a[1]
                        edge = dx * (py - a[1]) - dy * (px - a[0])
                        top_left = dy < 0 or (dy == 0 and dx > 0)
                        if edge < 0 or (edge == 0 and not top_left):
                            inside = False
                    if not inside:
                        continue
                    # Barycentric weights in exact pixel units, then the depth they give.
                    cx, cy = col + 0.5, row + 0.5
                    if farea != 0:
                        l1 = ((cx - v[0][2]) * (v[2][3] - v[0][3]) - (v[2][2] - v[0][2]) * (cy - v[0][3])) / farea
                        l2 = ((v[1][2] - v[0][2]) * (cy - v[0][3]) - (cx - v[0][2]) * (v[1][3] - v[0][3])) / farea
                    else:
                        l1 = l2 = 1.0 / 3.0
                    z = (1 - l1 - l2) * v[0][4] + l1 * v[1][4] + l2 * v[2][4]
                    fragments[row][col].append((np.float32(min(max(z, 0.0), 1.0)), t))
    for row in range(height):
        for col in range(width):
            frags = sorted(fragments[row][col])  # by depth, then by triangle index
            if frags:
                depth[row, col], tri_id[row, col] = frags[0]
            if len(frags) > 1:
                second[row, col] = frags[1][0]
    return depth, second, tri_id


def naive_hard_visibility(gb, sm, bias=0.0):
    """Hard shadow test per pixel with NumPy matrices (spot/directional: one face)."""
    height, width = gb.mask.shape
    vis = np.ones((height, width), dtype=np.float32)
    r = sm.resolution
    for face in range(sm.faces):
        m = sm.light_proj @ sm.light_view[face]
        for row in range(height):
            for col in range(width):
                if not gb.mask[row, col]:
                    continue
                p = gb.position[row, col].astype(np.float64)
                if sm.faces == 6:
                    d = p - sm.position
                    axis = int(np.argmax(np.abs(d)))
                    if np.sum(np.abs(d) == np.abs(d)[axis]) > 1:
                        axis = min(i for i in range(3) if abs(d[i]) == abs(d[axis]))
                    f = 2 * axis + (0 if d[axis] >= 0 else 1)
                    if f != face:
                        continue
                c = m @ np.append(p, 1.0)
                if c[3] <= 0:
                    continue
                ndc = c[:3] / c[3]
                u = (ndc[0] + 1) * 0.5 * r
                v = (1 - ndc[1]) * 0.5 * r
                d_recv = 0.5 * ndc[2] + 0.5
                if not (0 <= u < r and 0 <= v < r and 0 <= d_recv <= 1):
                    continue
                stored = sm.depth[face, int(math.floor(v)), int(math.floor(u))]
                vis[row, col] = 1.0 if d_recv - bias <= stored else 0.0
    return vis


def naive_pcf_box(gb, sm, size, bias):
    """N x N box PCF of nearest-texel comparisons (spot/directional), off-map taps lit."""
    height, width = gb.mask.shape
    vis = np.ones((height, width), dtype=np.float32)
    r = sm.resolution
    m = sm.light_proj @ sm.light_view[0]
    half = size // 2
    for row in range(height):
        for col in range(width):
            if not gb.mask[row, col]:
                continue
            c = m @ np.append(gb.position[row, col].astype(np.float64), 1.0)
            if c[3] <= 0:
                continue
            ndc = c[:3] / c[3]
            u, v, d_recv = (ndc[0] + 1) * 0.5 * r, (1 - ndc[1]) * 0.5 * r, 0.5 * ndc[2] + 0.5
            if not (0 <= u < r and 0 <= v < r and 0 <= d_recv <= 1):
                continue
            results = []
            for j in range(-half, half + 1):
                for i in range(-half, half + 1):
                    tr, tc = int(math.floor(v)) + j, int(math.floor(u)) + i
                    if 0 <= tr < r and 0 <= tc < r:
                        results.append(1.0 if d_recv - bias <= sm.depth[0, tr, tc] else 0.0)
                    else:
                        results.append(1.0)
            vis[row, col] = np.mean(results)
    return vis


# ---------------------------------------------------------------------------------------
# Shading and picture encoding, as whole-array NumPy expressions (the kernels of
# shadowlab.core.shading must give the same bits)


def naive_shade(light, gb, vis, ambient, background):
    """albedo * (ambient + intensity * max(n.l, 0) * vis) in float64, ``background`` off the
    mask, rounded to float32; l the unit vector towards the light (np.linalg.norm)."""
    p = np.asarray(gb.position).astype(np.float64)
    if light.type == "directional":
        _, _, forward = light.basis()
        l_dir = np.broadcast_to(-forward, p.shape).astype(np.float64)
    else:
        to_light = np.asarray(light.position, dtype=np.float64) - p
        length = np.linalg.norm(to_light, axis=-1, keepdims=True)
        l_dir = to_light / np.where(length > 0, length, 1.0)
    with np.errstate(invalid="ignore", over="ignore"):
        n_dot_l = np.clip(np.sum(gb.normal * l_dir, axis=-1), 0.0, None)
        radiance = float(ambient) + float(light.intensity) * n_dot_l * np.asarray(vis)
        image = gb.albedo * radiance[..., None]
    image[~gb.mask] = background
    return image.astype(np.float32)


def naive_depth_to_gray8(depth, empty=1.0):
    """Drawn depths (finite, != empty) stretched to round(220 (d - lo) / span), 255 elsewhere."""
    d = np.asarray(depth, dtype=np.float64)
    drawn = np.isfinite(d) & (d != empty)
    if not drawn.any():
        return np.full(d.shape, 255, dtype=np.uint8)
    lo, hi = d[drawn].min(), d[drawn].max()
    span = hi - lo if hi > lo else 1.0
    with np.errstate(invalid="ignore", over="ignore"):
        return np.where(drawn, np.round(220.0 * (d - lo) / span), 255.0).astype(np.uint8)


# The camera pass's interpolation, as whole-array NumPy expressions over the covered pixels
# (shadowlab.core.interpolation must give the same bits: the same float64 operations, in order)


def naive_interpolate(triangle_id, triangles, corner_normals, view_from_world, clip_from_view, mesh_of=None,
                      albedos=None):
    """(position, normal, geometric_normal[, mask, mesh_id, albedo]) of every pixel, and per row
    the first covered column whose float32 attributes are not finite ((H,) int64, -1: none)."""
    tid = np.asarray(triangle_id)
    height, width = tid.shape
    view = np.asarray(view_from_world, dtype=np.float64)
    m = np.asarray(clip_from_view, dtype=np.float64) @ view
    eye = np.linalg.inv(view)[:3, 3]
    rows, cols = np.nonzero(tid >= 0)
    t = tid[rows, cols]
    p = np.asarray(triangles, dtype=np.float64)[t]  # (N, 3 corners, 3)
    n = np.asarray(corner_normals, dtype=np.float64)[t]
    y_ndc = 1.0 - 2.0 * (rows + 0.5) / height
    x_ndc = (2.0 * (np.arange(width, dtype=np.float64) + 0.5) / width - 1.0)[cols]

    def clip(r, k):
        return m[r, 0] * p[:, k, 0] + m[r, 1] * p[:, k, 1] + m[r, 2] * p[:, k, 2] + m[r, 3]

    cx = [clip(0, k) for k in range(3)]
    cy = [clip(1, k) for k in range(3)]
    cw = [clip(3, k) for k in range(3)]
    a = [cx[k] - x_ndc * cw[k] for k in range(3)]
    c = [cy[k] - y_ndc * cw[k] for k in range(3)]
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    g = [e1[:, 1] * e2[:, 2] - e1[:, 2] * e2[:, 1], e1[:, 2] * e2[:, 0] - e1[:, 0] * e2[:, 2],
         e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]]
    with np.errstate(all="ignore"):
        gl = np.sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2])
        g = [np.where(gl > 0.0, gk / gl, gk) for gk in g]
        b = [a[1] * c[2] - a[2] * c[1], a[2] * c[0] - a[0] * c[2], a[0] * c[1] - a[1] * c[0]]
        total = b[0] + b[1] + b[2]
        b = [np.where(total == 0.0, 1.0 / 3.0, bk / total) for bk in b]
        pos = [b[0] * p[:, 0, k] + b[1] * p[:, 1, k] + b[2] * p[:, 2, k] for k in range(3)]
        s = [b[0] * n[:, 0, k] + b[1] * n[:, 1, k] + b[2] * n[:, 2, k] for k in range(3)]
        sl = np.sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2])
        s = [np.where(sl > 0.0, s[k] / sl, g[k]) for k in range(3)]
        back = g[0] * (eye[0] - pos[0]) + g[1] * (eye[1] - pos[1]) + g[2] * (eye[2] - pos[2]) < 0.0
        outputs = []
        for channel in (pos, [np.where(back, -sk, sk) for sk in s], [np.where(back, -gk, gk) for gk in g]):
            image = np.zeros((height, width, 3), dtype=np.float32)
            image[rows, cols] = np.stack(channel, axis=-1).astype(np.float32)
            outputs.append(image)
    finite = np.isfinite(np.concatenate([o[rows, cols] for o in outputs], axis=1)).all(axis=1)
    first_bad = np.full(height, -1, dtype=np.int64)
    for row, col in zip(rows[~finite][::-1], cols[~finite][::-1]):  # reversed: the first one wins
        first_bad[row] = col
    if mesh_of is not None:
        mask = tid >= 0
        mesh_id = np.where(mask, np.asarray(mesh_of)[np.where(mask, tid, 0)], -1).astype(np.int32)
        albedo = np.where(mask[..., None], np.asarray(albedos, dtype=np.float32)[mesh_id], np.float32(0.0))
        outputs += [mask, mesh_id, albedo.astype(np.float32)]
    return tuple(outputs), first_bad


def naive_prefilter(a, width):
    """Box blur of width ``width`` with edge clamping (np.pad), rows then columns."""
    half = width // 2
    p = np.pad(a, half, mode="edge")
    rows = sum(p[:, k:k + a.shape[1]] for k in range(width)) / width
    return sum(rows[k:k + a.shape[0], :] for k in range(width)) / width


def naive_bilinear(m, u, v):
    """Bilinear fetch at texel position (u, v) (centres at +0.5), corners clamped to the map."""
    r = m.shape[0]
    bu, bv = u - 0.5, v - 0.5
    iu, iv = math.floor(bu), math.floor(bv)
    fu, fv = bu - iu, bv - iv
    def at(c, rr):
        return m[min(max(rr, 0), r - 1), min(max(c, 0), r - 1)]
    return ((at(iu, iv) * (1 - fu) + at(iu + 1, iv) * fu) * (1 - fv)
            + (at(iu, iv + 1) * (1 - fu) + at(iu + 1, iv + 1) * fu) * fv)
