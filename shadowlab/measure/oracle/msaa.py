"""Multisampling and sub-pixel offsets: shadowlab's camera buffers rendered at the sample
positions of an N x MSAA render, resolved as the engine resolved them, and the continuous
sub-pixel shift that best explains their buffer.

Sample positions (:data:`STANDARD_SAMPLE_POSITIONS`) are the standard ones of Direct3D 11
(``D3D11_STANDARD_MULTISAMPLE_PATTERN``) and Vulkan (``standardSampleLocations``), the same
table: offsets from the pixel centre in 1/16 pixel, x to the right, y down (framebuffer
coordinates with the origin at the top left): ``positions='d3d'``. OpenGL drivers (Mesa's
llvmpipe among them) use the same table in GL window coordinates, y up: ``positions='gl'``,
the table mirrored in y in shadowlab's top-down image, whatever row order their buffer is
saved in (docs/conventions.md).

Each sample is a real render: the scene rasterized with the camera projection moved by a
sub-pixel offset (:func:`~.renders.shift_matrix`), so pixel centres fall on the sample
positions. Depth is the depth at the sample. Visibility is shaded as an engine shades an
MSAA target: at ``pixel`` rate (the default, what a fragment shader without per-sample
inputs does) each sample takes the visibility of the triangle covering it evaluated at the
pixel centre (the G-buffer interpolated on that triangle's plane at the centre); at
``sample`` rate (sample shading) at the sample position itself. A resolve is the mean of
the samples (``average``) or one of them (``sample=K``). Visibility derived from a resolved
shaded pair (lit / unlit, both averaged over the samples) is the samples' visibility
weighted by their unshadowed radiance: ``weighted`` resolves use shadowlab's Lambert
radiance (albedo x n.l) of each sample as the weight.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from ...vocab.errors import ParameterError
from ...core.buffers import GBuffer
from ...core.interpolation import interpolate
from ...core.raster import rasterize
from ...core.shading import light_directions
from ...core.techniques import visibility
from .renders import shift_matrix

# 1/16 pixel: the unit of the standard sample positions and of the sub-pixel shift estimate.
SUBPIXEL = 16
#: (dx, dy) of each sample from the pixel centre in 1/16 px, x right, y down (D3D11 / Vulkan).
STANDARD_SAMPLE_POSITIONS = {
    1: ((0, 0),),
    2: ((4, 4), (-4, -4)),
    4: ((-2, -6), (6, -2), (-6, 2), (2, 6)),
    8: ((1, -3), (-1, 3), (5, 1), (-3, -5), (-5, 5), (-7, -1), (3, 7), (7, -7)),
    16: ((1, 1), (-1, -3), (-3, 2), (4, -1), (-5, -2), (2, 5), (5, 3), (3, -5), (-2, 6), (0, -7), (-4, -6),
         (-6, 4), (-8, 0), (7, -4), (6, 7), (-7, -8)),
}
SAMPLE_COUNTS = tuple(STANDARD_SAMPLE_POSITIONS)
RESOLVES = ("average", "sample=K")
#: Which way the table's y axis points: 'd3d' (D3D11, Vulkan, Metal: down), 'gl' (OpenGL: up).
SAMPLE_POSITIONS = ("d3d", "gl")
#: Where visibility is evaluated: 'pixel' (once per pixel and triangle, at the pixel centre) or
#: 'sample' (at each sample: sample-rate shading).
SHADING_RATES = ("pixel", "sample")
# The shift search: a grid of this step (px) over [-1/2, 1/2]^2, then halved down to 1/16 px.
COARSE_STEP_16THS = 4


@dataclass(frozen=True)
class Sampling:
    """How their camera buffer was sampled: ``samples`` per pixel at the standard positions,
    resolved by averaging (``sample`` None) or by keeping sample ``sample``; ``positions``
    says which way the table's y axis points ('d3d': down, 'gl': up)."""

    samples: int = 1
    sample: int | None = None
    positions: str = "d3d"

    @property
    def resolve(self) -> str:
        return "average" if self.sample is None else f"sample={self.sample}"

    def offsets(self) -> list:
        """(dx, dy) of the samples used, in 1/16 px in shadowlab's image (x right, y down)."""
        flip = -1 if self.positions == "gl" else 1
        table = STANDARD_SAMPLE_POSITIONS[self.samples]
        chosen = table if self.sample is None else (table[self.sample],)
        return [(dx, flip * dy) for dx, dy in chosen]

    def describe(self) -> str:
        if self.samples == 1:
            return "one sample at the pixel centre"
        axis = "OpenGL positions, y up" if self.positions == "gl" else "D3D/Vulkan positions, y down"
        if self.sample is None:
            return f"a {self.samples}x MSAA render resolved by averaging its samples ({axis})"
        dx, dy = STANDARD_SAMPLE_POSITIONS[self.samples][self.sample]
        return (f"one sample of a {self.samples}x MSAA render (sample {self.sample} at ({dx:+d}/16, {dy:+d}/16) px "
                f"from the pixel centre, {axis})")

    def tokens(self) -> list:
        """The check flags that select this sampling."""
        return [] if self.samples == 1 else ["--samples", str(self.samples), "--resolve", self.resolve,
                                             "--sample-positions", self.positions]


def parse_sampling(samples, resolve, positions: str = "d3d") -> Sampling:
    """``--samples N`` (1, 2, 4, 8 or 16), ``--resolve average|sample=K`` and
    ``--sample-positions d3d|gl`` -> :class:`Sampling`."""
    if positions not in SAMPLE_POSITIONS:
        raise ParameterError(f"--sample-positions must be d3d (D3D11, Vulkan, Metal: y down) or gl (OpenGL: y up), "
                             f"got '{positions}'")
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or int(samples) not in SAMPLE_COUNTS:
        raise ParameterError(f"--samples must be one of {', '.join(map(str, SAMPLE_COUNTS))} (the standard MSAA "
                             f"sample counts), got {samples!r}")
    n = int(samples)
    text = "average" if resolve is None else str(resolve).strip().lower()
    if text == "average":
        return Sampling(n, None, positions)
    if text.startswith("sample="):
        k = text.split("=", 1)[1].strip()
        if not k.isdigit() or int(k) >= n:
            raise ParameterError(f"--resolve sample=K needs an integer K in [0, {n - 1}] for --samples {n}, "
                                 f"got '{resolve}'")
        return Sampling(n, int(k), positions)
    raise ParameterError(f"--resolve must be 'average' or 'sample=K', got '{resolve}'")


class CameraSamples:
    """shadowlab's camera buffer of ``kind`` ('depth' or 'visibility') rendered at sub-pixel
    sample offsets, each rendered once (cached by its offset in 1/16 px)."""

    def __init__(self, kind: str, scene, sm, technique: str, params: dict, rate: str = "pixel"):
        if rate not in SHADING_RATES:
            raise ParameterError(f"--shading-rate must be pixel or sample, got '{rate}'")
        self.kind, self.scene, self.sm, self.technique, self.params = kind, scene, sm, technique, params
        self.rate = rate
        self._cache, self._weights = {}, {}

    def at(self, dx16: int, dy16: int) -> np.ndarray:
        """The buffer (H, W) float64 with each pixel sampled at (dx16, dy16)/16 px from its
        centre (x right, y down): the image moved by minus that offset."""
        key = (int(dx16), int(dy16))
        if key not in self._cache:
            self._cache[key], self._weights[key] = self._render(-key[0] / SUBPIXEL, -key[1] / SUBPIXEL)
        return self._cache[key]

    def weight(self, dx16: int, dy16: int) -> np.ndarray:
        """The unshadowed Lambert radiance (grey albedo x max(n.l, 0), 0 on background) of
        each pixel sampled at that offset (visibility kind)."""
        self.at(dx16, dy16)
        return self._weights[(int(dx16), int(dy16))]

    def shifted(self, du16: int, dv16: int) -> np.ndarray:
        """The buffer with the image moved by (du16, dv16)/16 px (u right, v down)."""
        return self.at(-du16, -dv16)

    def _render(self, du: float, dv: float) -> np.ndarray:
        scene, cam = self.scene, self.scene.camera
        tris = scene.triangles()
        view = cam.view_from_world
        proj = shift_matrix(du, dv, cam.width, cam.height) @ cam.clip_from_view
        raster = rasterize(tris, view, proj, cam.width, cam.height)
        if self.kind == "depth":
            return raster.depth.astype(np.float64), None
        tid = raster.triangle_id
        at = cam.clip_from_view if self.rate == "pixel" and (du, dv) != (0.0, 0.0) else proj
        try:
            position, normal, geometric_normal = interpolate(tid, tris, scene.corner_normals(), view, at)
        except ParameterError:  # a triangle seen edge-on from the pixel centre: evaluate at the sample
            at = proj
            position, normal, geometric_normal = interpolate(tid, tris, scene.corner_normals(), view, at)
        mask = tid >= 0
        mesh_id = np.where(mask, scene.triangle_mesh_id()[np.maximum(tid, 0)], -1).astype(np.int32)
        albedo = np.where(mask[..., None], scene.albedos()[np.maximum(mesh_id, 0)], 0.0).astype(np.float32)
        gb = GBuffer(position=position, normal=normal, geometric_normal=geometric_normal, albedo=albedo,
                     depth=raster.depth, linear_depth=raster.linear_depth, triangle_id=tid, mesh_id=mesh_id,
                     mask=mask, eye=np.asarray(cam.eye, dtype=np.float64), view_from_world=view,
                     clip_from_view=at, scene_digest=scene.digest)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            vis = visibility(gb, self.sm, self.technique, **self.params).astype(np.float64)
        with np.errstate(invalid="ignore"):
            cosine = np.clip(np.sum(normal * light_directions(scene.light, position), axis=-1), 0.0, None)
        return vis, np.where(mask, albedo.mean(axis=-1) * cosine, 0.0)

    def resolved(self, sampling: Sampling, weighted: bool = False) -> np.ndarray:
        """The N x MSAA buffer resolved as ``sampling`` says (the mean of its samples or one);
        ``weighted``: each sample weighted by its unshadowed radiance (a shaded pair's ratio),
        the plain mean where no sample is lit."""
        offsets = sampling.offsets()
        out = np.zeros_like(self.at(*offsets[0]))
        total = np.zeros_like(out)
        for dx, dy in offsets:
            w = self.weight(dx, dy) if weighted else 1.0
            out += w * self.at(dx, dy)
            total += w
        if not weighted:
            return out / len(offsets)
        plain = sum(self.at(dx, dy) for dx, dy in offsets) / len(offsets)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(total > 0, out / np.where(total > 0, total, 1.0), plain)


# Most renders the search makes: the 5 x 5 grid and two 3 x 3 refinements less their centres.
MAX_SHIFT_RENDERS = 25 + 8 + 8


def find_shift(render, score, progress=None) -> tuple:
    """The sub-pixel shift (du16, dv16) in 1/16 px, within [-8, 8]^2, that minimises
    ``score(render(du16, dv16))`` (a tuple, compared in order): a 5 x 5 grid of step 1/4
    px, then 3 x 3 grids of steps 1/8 and 1/16 around the best. Returns (shift, its score).
    ``progress``: called once per render (e.g. a progress bar's update)."""
    scores = {}

    def visit(du, dv):
        if max(abs(du), abs(dv)) <= SUBPIXEL // 2 and (du, dv) not in scores:
            scores[(du, dv)] = score(render(du, dv))
            if progress is not None:
                progress()

    step = COARSE_STEP_16THS
    for du in range(-SUBPIXEL // 2, SUBPIXEL // 2 + 1, step):
        for dv in range(-SUBPIXEL // 2, SUBPIXEL // 2 + 1, step):
            visit(du, dv)
    while step > 1:
        step //= 2
        bu, bv = min(scores, key=lambda k: (scores[k], abs(k[0]) + abs(k[1])))
        for du in (bu - step, bu, bu + step):
            for dv in (bv - step, bv, bv + step):
                visit(du, dv)
    best = min(scores, key=lambda k: (scores[k], abs(k[0]) + abs(k[1])))
    return best, scores[best]


def matching_sample(offset16: tuple) -> list:
    """The MSAA samples whose standard position is ``offset16`` (dx, dy in 1/16 px, shadowlab's
    image, y down): [Sampling, ...] for both axes (d3d, gl), fewer samples first."""
    out = []
    for n in SAMPLE_COUNTS[1:]:
        for positions, flip in (("d3d", 1), ("gl", -1)):
            for k, (dx, dy) in enumerate(STANDARD_SAMPLE_POSITIONS[n]):
                if (dx, flip * dy) == tuple(offset16):
                    out.append(Sampling(n, k, positions))
    return out
