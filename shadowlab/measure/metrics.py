"""Error metrics of a shadow technique's visibility against the ray-traced reference.

Everything here works on plain arrays: ``vis`` and ``reference`` are (H, W) visibility
images (1 = lit, 0 = shadowed) computed for the same G-buffer ``gb``; the optional shadow
map ``sm`` supplies the light's matrices. ``compare(vis, reference, gb, sm)`` returns a
plain dict of floats / lists / None (None = undefined: no pixel of that class).

Pixel set (the "valid" pixels every metric uses)
-------------------------------------------------
:func:`shadowlab.measure.masks.valid_pixels`, the home of every pixel mask:

* covered: ``gb.mask`` (a surface was drawn) and both images finite;
* inside the light frustum (:func:`~shadowlab.measure.masks.in_light_frustum`, only when
  ``sm`` is given): the technique kernels call every point outside the shadow camera's
  frustum lit, while the reference has no frustum, so those pixels say nothing about the
  technique;
* facing the light (only when ``sm`` is given and ``facing_only``): geometric n.l > 0.
  A surface facing away is unlit in any shading, so its visibility cannot show; the
  reference calls it shadowed, most techniques agree only by accident.

Classes of pixels (thresholds are named constants below)
--------------------------------------------------------
* truly lit: reference >= 1 - REF_EPS (every reference ray reached the light);
* truly shadowed: reference <= REF_EPS (no ray reached it);
* true penumbra: in between.
A technique *darkens* a pixel when vis < DARK_THRESHOLD and *lights* it when
vis >= DARK_THRESHOLD (0.5: the decision a binary shadow test would make).

Metrics
-------
* ``acne``: fraction of truly lit pixels the technique darkens (false shadow); also
  ``acne_by_ndotl``: the same per bin of geometric n.l (grazing light = small n.l).
* ``leak``: fraction of truly shadowed pixels the technique lights (false light,
  including peter-panning); :func:`contact_gap` measures the peter-panning gap width.
* ``mae``/``rmse``: of vis - reference over valid pixels; ``penumbra_mae``/``penumbra_rmse``
  over the true penumbra.
* ``edge_mae``/``edge_rmse``/``edge_misclassified``: over the band of EDGE_BAND_PX pixels
  around the true shadow boundary (pixels whose binarised reference differs from a
  4-neighbour's, :func:`~shadowlab.measure.masks.shadow_boundary`, grown by a square),
  the aliasing-prone region.
* ``penumbra_width`` (:func:`transition_width` along :func:`profile`): 10%-90% width in
  world units along a given image line, for the technique and the reference.
"""
from __future__ import annotations

import math

import numpy as np

from ..vocab.constants import DIRECTIONAL, LIGHT_TYPE_CODES, POINT
from ..vocab.errors import ParameterError, escape, show
from ..core.cascaded import CascadedShadowMap
from .masks import DARK_THRESHOLD, cube_faces, dilate, shadow_boundary, valid_pixels
# Also read as metrics.* by report.py, plots.py and docs/make_lecture_figures.py (masks.py is their home).

#: A reference value within this of 1 (0) counts as fully lit (fully shadowed). Reference
#: visibility is a fraction k / N of rays, so any eps < 1 / N separates the classes exactly.
REF_EPS = 1e-6
#: Half width, in pixels, of the band around true shadow boundaries (edge-aliasing error).
EDGE_BAND_PX = 2
#: Bin edges of geometric n.l for the acne-by-orientation table (0 = grazing, 1 = head-on).
NDOTL_BIN_EDGES = (0.0, 0.1, 0.2, 0.35, 0.5, 0.75, 1.0)
#: A profile line is "clean" when its total variation is at most this times its net change.
MONOTONE_SLACK = 1.3
#: Profile levels of the penumbra width: the 10% and 90% crossings.
WIDTH_LEVELS = (0.1, 0.9)


# ---------------------------------------------------------------------------------------
# Helpers


def _fraction(numerator_mask, denominator_mask):
    n = int(denominator_mask.sum())
    return None if n == 0 else float((numerator_mask & denominator_mask).sum() / n)


def _mae_rmse(err, sel):
    n = int(sel.sum())
    if n == 0:
        return None, None
    e = err[sel]
    return float(np.mean(np.abs(e))), float(math.sqrt(np.mean(e * e)))


# ---------------------------------------------------------------------------------------
# The metrics


def compare(vis, reference, gb, sm=None, *, facing_only: bool = True, edge_band_px: int = EDGE_BAND_PX,
            ndotl_bins=NDOTL_BIN_EDGES, line=None) -> dict:
    """Every metric of ``vis`` against ``reference`` (both (H, W), 1 = lit) on the G-buffer ``gb``.

    Args:
        vis: the technique's visibility; reference: the ray-traced truth (hard or soft).
        gb: the G-buffer both were computed for; sm: the shadow map (enables the light-frustum
            mask, the facing test and the n.l table; without it every covered pixel counts).
        facing_only: drop pixels whose geometric normal faces away from the light (needs sm).
        edge_band_px: half width in pixels of the band around true shadow boundaries.
        ndotl_bins: bin edges of geometric n.l for ``acne_by_ndotl``.
        line: optional ((row0, col0), (row1, col1)) image line for the penumbra width.
    Returns:
        dict; fractions in [0, 1], errors in visibility units, widths in world units.
        A value is None when its pixel class is empty.
    """
    vis = np.asarray(vis, dtype=np.float64)
    ref = np.asarray(reference, dtype=np.float64)
    if vis.shape != gb.mask.shape or ref.shape != gb.mask.shape:
        raise ParameterError(f"visibility {vis.shape} and reference {ref.shape} must match the "
                             f"G-buffer {gb.mask.shape}")
    valid, ndl = valid_pixels(vis, ref, gb, sm, facing_only)
    lit_true = valid & (ref >= 1.0 - REF_EPS)
    shadow_true = valid & (ref <= REF_EPS)
    penumbra = valid & ~lit_true & ~shadow_true
    dark = vis < DARK_THRESHOLD
    err = vis - ref
    out = {
        "pixels": int(valid.sum()),
        "covered_pixels": int(np.asarray(gb.mask).sum()),
        "lit_pixels": int(lit_true.sum()),
        "shadowed_pixels": int(shadow_true.sum()),
        "penumbra_pixels": int(penumbra.sum()),
        "acne": _fraction(dark, lit_true),
        "leak": _fraction(~dark, shadow_true),
    }
    out["mae"], out["rmse"] = _mae_rmse(err, valid)
    out["penumbra_mae"], out["penumbra_rmse"] = _mae_rmse(err, penumbra)
    edge = shadow_boundary(ref, valid)
    band = dilate(edge, int(edge_band_px)) & valid
    out["edge_pixels"] = int(band.sum())
    out["edge_mae"], out["edge_rmse"] = _mae_rmse(err, band)
    out["edge_misclassified"] = _fraction(dark != (ref < DARK_THRESHOLD), band)
    bins = []
    if ndl is not None:
        edges = list(ndotl_bins)
        for lo, hi in zip(edges[:-1], edges[1:]):
            sel = lit_true & (ndl > lo) & (ndl <= hi)
            bins.append({"ndotl_lo": float(lo), "ndotl_hi": float(hi), "lit_pixels": int(sel.sum()),
                         "acne": _fraction(dark, sel)})
    out["acne_by_ndotl"] = bins
    if line is not None:
        out["penumbra_width"] = transition_width(*profile(vis, gb, line)[:2])
        out["reference_penumbra_width"] = transition_width(*profile(ref, gb, line)[:2])
    return out


# ---------------------------------------------------------------------------------------
# Penumbra width along a line


def check_line(line, shape):
    """``line`` as ((row0, col0), (row1, col1)) floats, each point a pixel of an image of ``shape``
    (pixel centres at integers: rows in [0, H - 1], columns in [0, W - 1]); None stays None.
    ParameterError, one line, on anything else."""
    if line is None:
        return None
    h, w = shape
    try:
        (r0, c0), (r1, c1) = line
        points = [(float(r0), float(c0)), (float(r1), float(c1))]
    except (TypeError, ValueError, OverflowError):
        raise ParameterError(f"the profile line must be ((row0, col0), (row1, col1)) in pixels, got {show(line)}") \
            from None
    for r, c in points:
        if not (math.isfinite(r) and math.isfinite(c)):
            raise ParameterError(f"the profile line must have finite pixel coordinates, got {show(line)}")
        if not (0.0 <= r <= h - 1 and 0.0 <= c <= w - 1):
            raise ParameterError(f"the profile line's point (row {r:g}, col {c:g}) is outside the {w}x{h} image "
                                 f"(rows 0..{h - 1}, columns 0..{w - 1})")
    return tuple(points)


def profile(image, gb, line, samples: int | None = None):
    """Values of ``image`` along an image line, with world arc length.

    Args:
        image: (H, W) array; gb: its G-buffer (positions give the distances);
        line: ((row0, col0), (row1, col1)) in pixel coordinates (pixel centres at integers);
        samples: points along the line (default: one per pixel of its length, at least 2).
    Returns:
        (distance, values, pixels): world arc length from the first covered sample (float64,
        accumulated between consecutive samples' surface points), the image values, and the
        (row, col) integer pixel of each sample. Uncovered samples are dropped.
    """
    (r0, c0), (r1, c1) = check_line(line, gb.mask.shape)
    length = math.hypot(r1 - r0, c1 - c0)
    n = max(2, int(math.ceil(length)) + 1) if samples is None else int(samples)
    t = np.linspace(0.0, 1.0, n)
    rows = np.clip(np.round(r0 + t * (r1 - r0)).astype(int), 0, gb.mask.shape[0] - 1)
    cols = np.clip(np.round(c0 + t * (c1 - c0)).astype(int), 0, gb.mask.shape[1] - 1)
    keep = np.asarray(gb.mask)[rows, cols]
    rows, cols = rows[keep], cols[keep]
    pts = np.asarray(gb.position, dtype=np.float64)[rows, cols]
    step = np.linalg.norm(np.diff(pts, axis=0), axis=1) if len(pts) > 1 else np.zeros(0)
    dist = np.concatenate([[0.0], np.cumsum(step)]) if len(pts) else np.zeros(0)
    return dist, np.asarray(image, dtype=np.float64)[rows, cols], np.stack([rows, cols], axis=1)


def _first_crossing(x, y, level):
    """x where y first reaches ``level`` (linear interpolation), None if it never does."""
    above = np.flatnonzero(y >= level)
    if len(above) == 0:
        return None
    i = int(above[0])
    if i == 0:
        return float(x[0])
    y0, y1 = y[i - 1], y[i]
    f = (level - y0) / (y1 - y0) if y1 != y0 else 0.0
    return float(x[i - 1] + f * (x[i] - x[i - 1]))


def transition_width(distance, values, levels=WIDTH_LEVELS):
    """10%-90% width of a shadow-to-light transition along a profile, in the units of ``distance``.

    The profile is oriented so it rises (reversed if it starts brighter than it ends); the
    width is the distance between the first samples reaching levels[1] and levels[0]
    (linearly interpolated). None if the profile does not span both levels. A perfectly
    hard edge therefore measures at most one sample spacing.
    """
    x = np.asarray(distance, dtype=np.float64)
    y = np.asarray(values, dtype=np.float64)
    if len(x) < 2:
        return None
    if y[0] > y[-1]:
        x, y = x[-1] - x[::-1], y[::-1]
    lo, hi = levels
    if y.min() > lo or y.max() < hi:
        return None
    x_lo, x_hi = _first_crossing(x, y, lo), _first_crossing(x, y, hi)
    if x_lo is None or x_hi is None:
        return None
    return max(0.0, x_hi - x_lo)


def auto_profile_line(reference, gb, half_length_px: int | None = None, stride: int = 3):
    """An image line crossing a shadow edge of ``reference`` perpendicularly, or None.

    Candidates are the reference's 0.5-crossing pixels (every ``stride``-th); each gives a
    line of +-``half_length_px`` pixels (default 6% of the image height, at least 6) along
    the local gradient of the reference. A candidate is kept when the whole line stays on
    the receiver (the mesh covering most pixels), its profile spans 10%..90% and is nearly
    monotone (total variation <= MONOTONE_SLACK x the net change); the kept line whose reference
    penumbra is widest is returned as ((row0, col0), (row1, col1)), so soft transitions are
    well resolved.
    """
    ref = np.asarray(reference, dtype=np.float64)
    h, w = ref.shape
    half = half_length_px or max(6, int(round(0.06 * h)))
    mask = np.asarray(gb.mask, dtype=bool)
    edge = shadow_boundary(ref, mask)
    gy, gx = np.gradient(np.where(mask, ref, 1.0))
    receiver = int(np.argmax(np.bincount(np.asarray(gb.mesh_id)[mask]))) if mask.any() else 0
    rows, cols = np.nonzero(edge)
    best, best_width = None, -1.0
    for r, c in list(zip(rows, cols))[::stride]:
        g = math.hypot(gy[r, c], gx[r, c])
        if g == 0.0:
            continue
        dr, dc = gy[r, c] / g, gx[r, c] / g
        p0 = (r - half * dr, c - half * dc)
        p1 = (r + half * dr, c + half * dc)
        # Pixel centres are at integers: a line must stay within [0, H - 1] x [0, W - 1] (check_line).
        if not (0 <= p0[0] <= h - 1 and 0 <= p1[0] <= h - 1 and 0 <= p0[1] <= w - 1 and 0 <= p1[1] <= w - 1):
            continue
        dist, vals, pix = profile(ref, gb, (p0, p1))
        meshes = np.unique(gb.mesh_id[pix[:, 0], pix[:, 1]])
        if len(vals) < 2 * half or len(meshes) != 1 or meshes[0] != receiver:
            continue
        # A clean transition: the total variation is close to the net change.
        if np.abs(np.diff(vals)).sum() > MONOTONE_SLACK * abs(vals[-1] - vals[0]):
            continue
        width = transition_width(dist, vals)
        if width is not None and width > best_width:
            best, best_width = (tuple(map(float, p0)), tuple(map(float, p1))), width
    return best


# ---------------------------------------------------------------------------------------
# Contact gap (peter-panning)


def contact_gap(vis, reference, gb, origin, direction, *, receiver_mesh: int | None = None,
                strip_half_width: float, max_distance: float, bin_size: float | None = None,
                sm=None, threshold: float = DARK_THRESHOLD, foot_s: float | None = None) -> dict:
    """Peter-panning gap: how much later than the truth the technique's shadow starts.

    Along the world-space ray ``origin + s * direction`` (``direction`` is projected onto
    the receiver plane, i.e. perpendicular to the receiver's mean geometric normal, and
    normalised), take the receiver's pixels within ``strip_half_width`` (world units) of the
    line and with 0 <= s <= ``max_distance``, and bin them by s (``bin_size`` world units,
    default twice the median pixel footprint there). The reference shadow starts at the
    first bin whose mean reference is below ``threshold``, the technique's at the first bin
    whose mean vis is below it (each at the bin's lower edge s).

    Put ``origin`` at (or inside) the caster's footprint and ``direction`` along the light
    direction projected on the receiver: s then runs from the caster's foot outwards through
    its shadow. ``gap_world = s_technique - s_reference`` (world units; 0 = attached,
    > 0 = detached shadow, the shadow is missing over that length), ``gap_texels`` divides
    it by the shadow-map texel's world width at ``origin`` (needs ``sm``). If the technique
    never shadows the strip, its start is None and the gap is None (``never_shadowed``).

    ``foot_s`` (optional): s of the caster's footprint edge on the line. The measurement is
    only meaningful if the camera sees the receiver right at the foot: ``foot_visible`` is
    True when the first receiver bin of the strip starts within FOOT_VISIBLE_BINS bins of it.
    """
    vis = np.asarray(vis, dtype=np.float64)
    ref = np.asarray(reference, dtype=np.float64)
    origin = np.asarray(origin, dtype=np.float64)
    sel = np.asarray(gb.mask, dtype=bool) & np.isfinite(vis) & np.isfinite(ref)
    if receiver_mesh is not None:
        sel &= np.asarray(gb.mesh_id) == receiver_mesh
    pos = np.asarray(gb.position, dtype=np.float64)
    normal = np.asarray(gb.geometric_normal, dtype=np.float64)[sel].mean(axis=0) if sel.any() else np.array([0, 1.0, 0])
    normal /= np.linalg.norm(normal)
    d = np.asarray(direction, dtype=np.float64)
    d = d - np.dot(d, normal) * normal
    if np.linalg.norm(d) == 0.0:
        raise ParameterError("contact_gap: direction is perpendicular to the receiver")
    d /= np.linalg.norm(d)
    side = np.cross(normal, d)
    rel = pos - origin
    s = rel @ d
    t = rel @ side
    sel &= (np.abs(t) <= strip_half_width) & (s >= 0.0) & (s <= max_distance)
    out = {"origin": origin.tolist(), "direction": d.tolist(), "strip_pixels": int(sel.sum()),
           "bin_size": None, "reference_start": None, "technique_start": None, "first_receiver_s": None,
           "gap_world": None, "gap_texels": None, "never_shadowed": False,
           "foot_s": None if foot_s is None else float(foot_s), "foot_visible": None}
    if not sel.any():
        return out
    if bin_size is None:
        footprint = 2.0 * np.asarray(gb.linear_depth, dtype=np.float64)[sel] / (gb.clip_from_view[1, 1] * gb.mask.shape[0])
        bin_size = 2.0 * float(np.median(footprint))
    out["bin_size"] = float(bin_size)
    k = np.floor(s[sel] / bin_size).astype(int)
    nb = int(k.max()) + 1
    count = np.bincount(k, minlength=nb)
    ref_mean = np.bincount(k, ref[sel], minlength=nb) / np.maximum(count, 1)
    vis_mean = np.bincount(k, vis[sel], minlength=nb) / np.maximum(count, 1)
    has = count > 0
    out["first_receiver_s"] = float(np.flatnonzero(has)[0] * bin_size)
    if foot_s is not None:
        out["foot_visible"] = bool(out["first_receiver_s"] <= foot_s + FOOT_VISIBLE_BINS * bin_size)

    def start(mean):
        idx = np.flatnonzero(has & (mean < threshold))
        return None if len(idx) == 0 else float(idx[0] * bin_size)

    out["reference_start"], out["technique_start"] = start(ref_mean), start(vis_mean)
    if out["reference_start"] is not None and out["technique_start"] is None:
        out["never_shadowed"] = True
    if out["reference_start"] is not None and out["technique_start"] is not None:
        out["gap_world"] = out["technique_start"] - out["reference_start"]
        if sm is not None:
            texel = texel_world_at(sm, origin)
            out["gap_texels"] = out["gap_world"] / texel if texel > 0 else None
    return out


def texel_world_at(sm, point) -> float:
    """World width of one shadow-map texel at world ``point`` (face of the point for point lights)."""
    p = np.asarray(point, dtype=np.float64)
    if isinstance(sm, CascadedShadowMap):  # the cascade a 'projection' select would use there
        return float(sm.texel_world_sizes[sm.cascade_containing(p)])
    if LIGHT_TYPE_CODES[sm.light_type] == DIRECTIONAL:
        return float(sm.texel_world_size)
    face = int(cube_faces(p - np.asarray(sm.position))) if LIGHT_TYPE_CODES[sm.light_type] == POINT else 0
    lin = -(sm.light_view[face][:3, :3] @ p + sm.light_view[face][:3, 3])[2]
    return float(sm.texel_world_size * max(lin, 0.0))


def contact_setup(scene, gb, caster: str | None = None, receiver: str | None = None):
    """Pick a contact edge for :func:`contact_gap`: (kwargs dict, description) or (None, reason).

    receiver: the named mesh, else the mesh covering most pixels. caster: the named mesh,
    else the first mesh (scene order) with vertices within TOUCH_REL of its height of the
    receiver's plane whose foot the camera sees (else the first touching one, flagged in the
    description). origin = centroid of the caster's touching vertices; direction = the light
    direction (light -> origin) projected on the receiver; foot_s = where that line leaves
    the convex hull of the touching vertices; the strip is STRIP_REL of the caster's
    horizontal radius wide each side (at least STRIP_MIN_PX pixel footprints) and
    LENGTH_REL radii long.
    """
    names = [m.name for m in scene.meshes]
    if receiver is not None:
        if receiver not in names:
            raise ParameterError(f"no mesh named {show(receiver)} (meshes: {', '.join(map(escape, names))})")
        rid = names.index(receiver)
    else:
        if not names:
            return None, "the scene has no meshes"
        counts = np.bincount(np.asarray(gb.mesh_id)[gb.mask], minlength=len(names))
        if not counts.any():
            return None, "the camera sees no surface"
        rid = int(np.argmax(counts))
    sel = np.asarray(gb.mask) & (np.asarray(gb.mesh_id) == rid)
    if not sel.any():
        return None, f"receiver '{names[rid]}' is not visible"
    normal = np.asarray(gb.geometric_normal, dtype=np.float64)[sel].mean(axis=0)
    normal /= np.linalg.norm(normal)
    plane_d = float(np.median(np.asarray(gb.position, dtype=np.float64)[sel] @ normal))
    if caster is not None and caster not in names:
        raise ParameterError(f"no mesh named {show(caster)} (meshes: {', '.join(map(escape, names))})")
    candidates = [names.index(caster)] if caster is not None else [i for i in range(len(names)) if i != rid]
    footprint_px = 2.0 * np.median(np.asarray(gb.linear_depth, dtype=np.float64)[sel]) / (
        gb.clip_from_view[1, 1] * gb.mask.shape[0])
    fallback = None
    for cid in candidates:
        verts = scene.meshes[cid].vertices
        height = verts @ normal - plane_d
        extent = float(height.max() - height.min())
        touching = np.abs(height) <= TOUCH_REL * max(extent, 1e-12)
        if not touching.any():
            continue
        base = verts[touching]
        origin = base.mean(axis=0) - (base.mean(axis=0) @ normal - plane_d) * normal
        flat = verts - origin - np.outer((verts - origin) @ normal, normal)
        radius = float(np.max(np.linalg.norm(flat, axis=1)))
        light = scene.light
        if LIGHT_TYPE_CODES[light.type] == DIRECTIONAL:
            direction = np.asarray(light.basis()[2], dtype=np.float64)
        else:
            direction = origin - np.asarray(light.position, dtype=np.float64)
        direction = direction - (direction @ normal) * normal
        if np.linalg.norm(direction) < 1e-9:
            continue
        direction = direction / np.linalg.norm(direction)
        side = np.cross(normal, direction)
        rel = base - origin
        foot_s = _hull_exit(np.stack([rel @ direction, rel @ side], axis=1))
        kwargs = dict(origin=origin, direction=direction, receiver_mesh=rid,
                      strip_half_width=max(STRIP_REL * radius, STRIP_MIN_PX * footprint_px),
                      max_distance=LENGTH_REL * radius, foot_s=foot_s)
        ones = np.ones(gb.mask.shape)
        probe = contact_gap(ones, ones, gb, **kwargs)
        note = f"caster '{names[cid]}' on receiver '{names[rid]}'"
        if probe["foot_visible"]:
            return kwargs, note
        if fallback is None:
            fallback = (kwargs, note + " (its foot is hidden from the camera: the gap is not measurable)")
    if fallback is not None:
        return fallback
    return None, f"no mesh touches receiver '{names[rid]}'"


def _convex_hull(points):
    """Convex hull (counter-clockwise, Andrew's monotone chain) of (N, 2) points."""
    pts = sorted(set(map(tuple, np.round(points, 12))))
    if len(pts) <= 2:
        return np.array(pts)

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def _hull_exit(st):
    """Largest s where the line t = 0 crosses the convex hull of (s, t) points (max s if it misses)."""
    hull = _convex_hull(st)
    best = None
    for a, b in zip(hull, np.roll(hull, -1, axis=0)):
        if (a[1] <= 0.0 <= b[1]) or (b[1] <= 0.0 <= a[1]):
            s_cross = a[0] if a[1] == b[1] else a[0] + (b[0] - a[0]) * (0.0 - a[1]) / (b[1] - a[1])
            best = s_cross if best is None else max(best, s_cross)
    return float(best if best is not None else st[:, 0].max())


#: A caster vertex within this fraction of the caster's height of the receiver plane touches it.
TOUCH_REL = 0.01
#: Contact strip half width and length, as fractions of the caster footprint's radius.
STRIP_REL = 0.25
LENGTH_REL = 4.0
#: The strip is at least this many camera-pixel footprints wide each side.
STRIP_MIN_PX = 3
#: The foot counts as visible when the strip's first receiver bin is within this many bins of it.
FOOT_VISIBLE_BINS = 2
