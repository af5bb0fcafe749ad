"""Cascaded shadow maps of a directional light: the ``light.cascades`` table and its geometry.

The camera's view frustum, from its near plane to ``max_distance`` along the view axis, is cut
into ``count`` slices at the split distances (:func:`split_distances`); each slice gets its
own orthographic shadow map (a *cascade*) looking along the light, whose square box is fitted
around the slice (:func:`fit_slice`): ``"sphere"`` is the slice's smallest bounding sphere,
whose radius depends only on the camera's field of view, aspect and the slice's distances
(so it does not change when the camera turns), ``"box"`` the smallest light-aligned square
around the slice's eight corners (tighter, but its size changes as the camera turns).
``stabilize`` (sphere fit only) snaps the box centre, in the light's own (right, up) axes, to
whole texels of the cascade, so a moving camera moves the map by whole texels and a static
edge is sampled at the same world points every frame (no shimmer).

Every cascade keeps the light's own depth slab (``position``, ``near``, ``far`` along the
light's view axis), so casters between the light and a slice are drawn and a window-depth
bias means the same depth in every cascade. Distances are world units; the split distances
are distances along the camera's view axis (the G-buffer's ``linear_depth``).

May import: ``shadowlab.vocab`` and ``shadowlab.core.document``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..vocab.constants import CASCADE_FITS, CASCADE_SELECTS, CASCADE_SPLITS, MAX_CASCADES, MAX_COORDINATE
from ..vocab.errors import closest, show
from .document import Where, check_keys, is_real, number

CASCADE_KEYS = ("count", "split", "lambda", "max_distance", "fit", "stabilize", "select", "blend")
#: Defaults of the ``light.cascades`` keys (``max_distance`` None = the camera's far plane).
CASCADE_DEFAULTS = {"count": 4, "split": "pssm", "lambda": 0.5, "max_distance": None, "fit": "sphere",
                    "stabilize": False, "select": "depth", "blend": 0.0}


@dataclass(frozen=True)
class Cascades:
    """The ``light.cascades`` table of a directional light (see docs/scene-format.md).

    count: number of cascades, 1..8; split: 'uniform', 'log', 'pssm' or a tuple of the
    count - 1 inner split distances (world units along the camera's view axis, increasing);
    split_lambda: the PSSM blend (0 = uniform, 1 = log); max_distance: far end of the last
    cascade (None = the camera's far plane); fit: 'sphere' or 'box'; stabilize: snap each
    cascade's box to whole texels (needs the sphere fit); select: 'depth' (by view distance)
    or 'projection' (the first cascade whose map contains the point); blend: fraction of each
    cascade's range (depth) or half width (projection) blended into the next, in [0, 1].
    """

    count: int = 4
    split: object = "pssm"
    split_lambda: float = 0.5
    max_distance: float | None = None
    fit: str = "sphere"
    stabilize: bool = False
    select: str = "depth"
    blend: float = 0.0

    def __post_init__(self):
        checked = read_cascades(self.document(), Where(None, ("light", "cascades")))
        if isinstance(checked.split, tuple) and checked.split != self.split:
            object.__setattr__(self, "split", checked.split)

    def document(self) -> dict:
        """The scene-document form of this table (the keys of docs/scene-format.md)."""
        out = {"count": self.count, "split": list(self.split) if isinstance(self.split, (tuple, list)) else self.split,
               "lambda": self.split_lambda, "fit": self.fit, "stabilize": self.stabilize, "select": self.select,
               "blend": self.blend}
        if self.max_distance is not None:
            out["max_distance"] = self.max_distance
        return out


def _choice(obj, key, choices, where):
    value = obj.get(key, CASCADE_DEFAULTS[key])
    if not isinstance(value, str) or value not in choices:
        (where / key).fail(f"unknown {key} {show(value)}{closest(value, choices)}; choose one of {', '.join(choices)}")
    return value


def read_cascades(obj, where) -> Cascades:
    """The checked :class:`Cascades` of a ``light.cascades`` table (SceneError naming file and key).

    The checks that need the camera (splits and max_distance beyond its near plane) are in
    :func:`check_against_camera`.
    """
    check_keys(obj, CASCADE_KEYS, (), where)
    count = number(obj, "count", where, default=CASCADE_DEFAULTS["count"], lo=1, hi=MAX_CASCADES, integer=True)
    split = obj.get("split", CASCADE_DEFAULTS["split"])
    if isinstance(split, (list, tuple)):
        if len(split) != count - 1:
            (where / "split").fail(f"a list of split distances gives the {count - 1} inner boundaries of {count} "
                                   f"cascades, got {len(split)} distances")
        for i, d in enumerate(split):
            if not is_real(d) or not (0.0 < float(d) <= MAX_COORDINATE):
                (where / "split" / i).fail(f"must be a distance > 0 (world units), got {show(d)}")
        split = tuple(float(d) for d in split)
        for i in range(1, len(split)):
            if not split[i] > split[i - 1]:
                (where / "split" / i).fail(f"split distances must increase, got {show(split[i])} after "
                                           f"{show(split[i - 1])}")
    else:
        split = _choice(obj, "split", CASCADE_SPLITS, where)
    lam = number(obj, "lambda", where, default=CASCADE_DEFAULTS["lambda"], lo=0.0, hi=1.0)
    max_distance = None
    if obj.get("max_distance") is not None:
        max_distance = number(obj, "max_distance", where, lo=0.0, lo_open=True, hi=MAX_COORDINATE)
    if isinstance(split, tuple) and split and max_distance is not None and not split[-1] < max_distance:
        (where / "split").fail(f"the last split distance {split[-1]:g} must be below max_distance {max_distance:g}")
    fit = _choice(obj, "fit", CASCADE_FITS, where)
    stabilize = obj.get("stabilize", CASCADE_DEFAULTS["stabilize"])
    if not isinstance(stabilize, bool):
        (where / "stabilize").fail(f"must be true or false, got {show(stabilize)}")
    if stabilize and fit != "sphere":
        (where / "stabilize").fail("stabilized cascades need fit 'sphere' (a box fit changes size as the "
                                   "camera turns, so its texels cannot stay put)")
    select = _choice(obj, "select", CASCADE_SELECTS, where)
    blend = number(obj, "blend", where, default=CASCADE_DEFAULTS["blend"], lo=0.0, hi=1.0)
    return _build(count, split, lam, max_distance, fit, stabilize, select, blend)


def _build(count, split, lam, max_distance, fit, stabilize, select, blend) -> Cascades:
    """A Cascades from checked values (without checking them again)."""
    out = object.__new__(Cascades)
    for name, value in (("count", count), ("split", split), ("split_lambda", lam), ("max_distance", max_distance),
                        ("fit", fit), ("stabilize", stabilize), ("select", select), ("blend", blend)):
        object.__setattr__(out, name, value)
    return out


def check_against_camera(cascades: Cascades, camera, where) -> None:
    """SceneError (naming ``where``, the cascades table) when the splits or max_distance do not
    lie beyond the camera's near plane."""
    near = float(camera.near)
    far_end = far_distance(cascades, camera)
    if not far_end > near:
        (where / "max_distance").fail(f"must be beyond the camera's near plane {near:g}, got {far_end:g}")
    if isinstance(cascades.split, tuple) and cascades.split:
        if not cascades.split[0] > near:
            (where / "split" / 0).fail(f"must be beyond the camera's near plane {near:g}, got {cascades.split[0]:g}")
        if not cascades.split[-1] < far_end:
            (where / "split").fail(f"the last split distance {cascades.split[-1]:g} must be below the far end of "
                                   f"the cascades {far_end:g} (max_distance, default the camera's far plane)")


def far_distance(cascades: Cascades, camera) -> float:
    """Far end of the last cascade: ``max_distance``, or the camera's far plane."""
    return float(camera.far if cascades.max_distance is None else cascades.max_distance)


def split_distances(cascades: Cascades, near: float, far: float) -> np.ndarray:
    """(count + 1,) float64 view distances bounding the cascades: near, the inner splits, far.

    uniform: d_i = n + (f - n) i / N; log: d_i = n (f / n)^(i / N); pssm (parallel-split
    shadow maps, Zhang et al. 2006): d_i = lambda log_i + (1 - lambda) uniform_i; a list: the
    given inner distances. Distances along the camera's view axis, world units.
    """
    n, f, count = float(near), float(far), int(cascades.count)
    i = np.arange(count + 1, dtype=np.float64) / count
    if isinstance(cascades.split, tuple):
        d = np.array([n, *cascades.split, f], dtype=np.float64)
    else:
        uniform = n + (f - n) * i
        log = n * (f / n) ** i
        lam = {"uniform": 0.0, "log": 1.0, "pssm": float(cascades.split_lambda)}[cascades.split]
        d = lam * log + (1.0 - lam) * uniform
    d[0], d[-1] = n, f  # exactly the planes, whatever the rounding of the powers
    return d


def slice_corners(camera, near: float, far: float) -> np.ndarray:
    """(8, 3) world-space corners of the camera frustum between view distances near and far."""
    right, up, forward = _camera_axes(camera)
    ty = math.tan(math.radians(camera.fov_y_deg) / 2.0)
    tx = ty * camera.width / camera.height
    eye = np.asarray(camera.eye, dtype=np.float64)
    out = []
    for d in (near, far):
        for sy in (-1.0, 1.0):
            for sx in (-1.0, 1.0):
                out.append(eye + forward * d + right * (sx * tx * d) + up * (sy * ty * d))
    return np.array(out)


def _camera_axes(camera):
    view = np.asarray(camera.view_from_world, dtype=np.float64)
    return view[0, :3], view[1, :3], -view[2, :3]


def bounding_sphere(camera, near: float, far: float):
    """(centre (3,) world, radius) of the smallest sphere around the frustum slice [near, far].

    The centre lies on the view axis at distance c = (n + f)(1 + k^2) / 2 (equidistant from the
    near and far corners; k = tan(fov_y / 2) sqrt(1 + aspect^2) is the corner's distance from
    the axis per unit depth), or at the far plane's centre when that is beyond it. The radius
    depends only on the field of view, the aspect and the distances: it is the same for every
    orientation of the camera.
    """
    ty = math.tan(math.radians(camera.fov_y_deg) / 2.0)
    k2 = ty * ty * (1.0 + (camera.width / camera.height) ** 2)
    n, f = float(near), float(far)
    c = min(0.5 * (n + f) * (1.0 + k2), f)
    radius = math.sqrt(max((c - n) ** 2 + n * n * k2, (f - c) ** 2 + f * f * k2))
    _, _, forward = _camera_axes(camera)
    return np.asarray(camera.eye, dtype=np.float64) + forward * c, radius


@dataclass(frozen=True)
class CascadeBox:
    """One cascade's square orthographic box in the light's axes: centre offset (cx, cy) from the
    light's position along its right and up axes, half width, world units."""

    cx: float
    cy: float
    half_extent: float


def fit_slice(cascades: Cascades, camera, light_basis, light_position, resolution: int, near: float,
              far: float) -> CascadeBox:
    """The box of the cascade covering the view slice [near, far] (world units).

    ``light_basis`` is the light's (right, up, forward) and ``light_position`` its position;
    with ``stabilize`` the centre offsets are rounded to whole texels (2 half_extent / resolution).
    """
    right, up, _ = (np.asarray(a, dtype=np.float64) for a in light_basis)
    origin = np.asarray(light_position, dtype=np.float64)
    if cascades.fit == "sphere":
        centre, h = bounding_sphere(camera, near, far)
        cx, cy = float(np.dot(centre - origin, right)), float(np.dot(centre - origin, up))
    else:
        corners = slice_corners(camera, near, far) - origin
        xs, ys = corners @ right, corners @ up
        cx, cy = 0.5 * float(xs.max() + xs.min()), 0.5 * float(ys.max() + ys.min())
        h = 0.5 * float(max(xs.max() - xs.min(), ys.max() - ys.min()))
    if cascades.stabilize:
        texel = 2.0 * h / int(resolution)
        cx, cy = math.floor(cx / texel + 0.5) * texel, math.floor(cy / texel + 0.5) * texel
    return CascadeBox(cx, cy, h)
