"""shadowlab as an oracle for other renderers: export what it renders, check what they render.

Export (:func:`export_scene`) writes the exact triangle soup shadowlab rasterizes
(``scene.glb``, float32 as glTF requires, and ``scene.obj`` with 17 significant digits, so
float64 round-trips exactly) and ``cameras.json`` with every matrix, viewport, depth range,
technique parameter (with units) and sample pattern, so another renderer can draw the same
thing. Nothing else is needed to reproduce shadowlab's buffers.

Check (:func:`run_check`) loads another renderer's buffer (:func:`load_buffer`: ``.npy``,
``.npz``, 8/16-bit PNG, TIFF, OpenEXR), converts it from that renderer's conventions into
shadowlab's (:class:`Convention`, :func:`to_shadowlab`), compares it with shadowlab's
buffer of the same kind (``visibility`` of a technique, camera ``depth``, light
``shadow_map``) and with the ray-traced reference where one exists, and explains the
difference: where the differing pixels are (:func:`regions`) and which recognisable
mistake explains them (:func:`likely_causes`: flipped rows, half-texel shift, NDC depth,
reversed-Z, linear depth, inverted visibility, bias too small or too large, ...).

shadowlab's conventions (what every converted buffer follows):

* Images and maps are indexed ``[row, col]`` with **row 0 at the top**; pixel (row, col)
  has its centre at window ``(col + 0.5, row + 0.5)`` measured from the top-left corner.
* Depth is **window depth in [0, 1]** of an OpenGL projection (``0.5 * z_ndc + 0.5``,
  glDepthRange(0, 1)), 1.0 where nothing was drawn; the near plane is 0.
* Visibility is in [0, 1] with **1 = lit**; background pixels are 1.
* Matrices are for column vectors, ``p' = M @ [x, y, z, 1]``, listed row-major
  (``M[row][col]``).
"""
from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..vocab.constants import __version__
from ..vocab.errors import OutputError, ParameterError, ShadowlabError, closest
from ..vocab.patterns import PIXEL_HASH_GLSL, grid_taps, pixel_hash_vectors, poisson_disk, vogel_disk
from ..core.techniques import TECHNIQUE_PARAMS
from ..core.scene import describe_camera, describe_light
from ..core.techniques import technique_names
from ..vocab.constants import CUBE_FACE_NAMES
from ..core.files import atomic_write_bytes, prepare_out_dir, save_json
from ..core.techniques import check_params
from ..vocab.transforms import window_depth_from_view_depth
from ..core.raster import rasterize
from ..core.techniques import visibility
from ..core.buffers import render_gbuffer, render_shadow_map
from .reference import reference_visibility
from ..core.files import prepare_out_dir, save_json, save_png

# ---------------------------------------------------------------------------------------
# Constants

EXPORT_FORMAT = "shadowlab-oracle-export"
EXPORT_VERSION = 1
CHECK_FORMAT = "shadowlab-oracle-check"
# Significant digits of the OBJ export: 17 round-trips every float64 exactly.
OBJ_DIGITS = 17
GLB_NAME, OBJ_NAME, CAMERAS_NAME = "scene.glb", "scene.obj", "cameras.json"
CHECK_JSON_NAME, CHECK_PNG_NAME = "check.json", "check.png"

KINDS = ("visibility", "depth", "shadow_map")
# A pixel differs when |theirs - ours| exceeds this (visibility units, or window depth).
DEFAULT_TOLERANCE = {"visibility": 0.02, "depth": 1e-5, "shadow_map": 1e-5}
# They agree when at most this fraction of the pixels differ.
DEFAULT_MAX_FRACTION = 0.001
# Soft-reference light samples of the quality comparison (hard techniques use 1 ray).
DEFAULT_REFERENCE_SAMPLES = 16
# Techniques whose reference is the hard one (one ray to the light centre).
HARD_TECHNIQUES = ("hard", "bias", "second_depth")
# Techniques whose tests depend on a depth bias (candidates of the bias causes).
BIASED_TECHNIQUES = ("hard", "bias", "pcf")

# Region widths and thresholds (pixels / texels, degrees, relative depth).
EDGE_BAND_PX = 1
PENUMBRA_BAND_PX = 1
GRAZING_DEG = 75.0
DEPTH_JUMP_REL = 0.02
# A candidate explains a difference when it leaves at most this fraction of it.
EXPLAINS_RATIO = 0.25
# A region or pattern is "where the differences are" when it holds this share of them.
DOMINANT_SHARE = 0.6
# Half a texel / pixel: the sub-texel shifts tried by the half-texel detector.
HALF_TEXEL = 0.5
# The "bias too large" candidate multiplies the bias by this.
BIAS_SCALE = 4.0
# check.png: panels are enlarged by an integer factor to at least this height (pixels).
MIN_PANEL_PX = 192
LABEL_PX = 16
# Hash test vectors exported with the sample patterns: (row, col, seed).


class BufferFileError(ShadowlabError):
    """Another renderer's buffer file cannot be read, or has the wrong shape or layout."""


# ---------------------------------------------------------------------------------------
# Export


def soup_mesh(scene):
    """The scene's triangle soup as one trimesh.Trimesh: vertex 3t + k is corner k of
    triangle t (no welding, no reordering), with the shading normals as vertex normals."""
    import trimesh

    tris = scene.triangles()
    count = len(tris)
    return trimesh.Trimesh(vertices=tris.reshape(-1, 3), faces=np.arange(3 * count).reshape(count, 3),
                           vertex_normals=scene.corner_normals().reshape(-1, 3), process=False)


def glb_bytes(scene) -> bytes:
    """glTF 2.0 binary of the soup (float32 positions and normals, one mesh, one node)."""
    import trimesh

    soup = trimesh.Scene()
    soup.add_geometry(soup_mesh(scene), geom_name="shadowlab_soup", node_name="shadowlab_soup")
    return soup.export(file_type="glb")


def obj_text(scene) -> str:
    """Wavefront OBJ of the soup with 17 significant digits (float64 exact): ``v`` 3t+k is
    corner k of triangle t, ``vn`` its shading normal, one ``o`` per scene mesh."""
    tris = scene.triangles().reshape(-1, 3)
    normals = scene.corner_normals().reshape(-1, 3)
    mesh_of_triangle = scene.triangle_mesh_id()
    fmt = f"%.{OBJ_DIGITS}g"
    lines = [f"# shadowlab {__version__} triangle soup: {len(tris) // 3} triangles, world space, in mesh order",
             f"# vertex 3t+k (1-based: 3t+k+1) is corner k of triangle t; {OBJ_DIGITS} significant digits"]
    lines += [f"v {fmt % x} {fmt % y} {fmt % z}" for x, y, z in tris]
    lines += [f"vn {fmt % x} {fmt % y} {fmt % z}" for x, y, z in normals]
    for index, mesh in enumerate(scene.meshes):
        lines.append(f"o {mesh.name.replace(' ', '_') or 'mesh'}")
        for t in np.flatnonzero(mesh_of_triangle == index):
            a = 3 * int(t) + 1
            lines.append(f"f {a}//{a} {a + 1}//{a + 1} {a + 2}//{a + 2}")
    return "\n".join(lines) + "\n"


def load_exported_triangles(path) -> np.ndarray:
    """(T, 3, 3) float64 triangles of an exported ``scene.glb`` or ``scene.obj``, in order."""
    import trimesh

    mesh = trimesh.load(str(path), force="mesh", process=False)
    return np.asarray(mesh.vertices, dtype=np.float64)[np.asarray(mesh.faces)]


def _matrix(m) -> list:
    return np.asarray(m, dtype=np.float64).tolist()


def sample_patterns(scene, technique_parameters: dict) -> dict:
    """The tap offsets (texels) and per-pixel rotation rules of PCF and PCSS."""

    pcf = technique_parameters["pcf"]
    pcss = technique_parameters["pcss"]
    half = (int(pcf["size"]) - 1) // 2
    point = scene.light.type == "point"
    disk_pcss = vogel_disk if point else grid_taps
    return {
        "units": "texels of the shadow map, (du, dv): u grows with columns, v with rows (row 0 at the top)",
        "rotation_hash": {"glsl": PIXEL_HASH_GLSL, "test_vectors": pixel_hash_vectors(),
                          "note": "row, col are the camera pixel's indices (row 0 at the top)"},
        "pcf": {
            "kernel": pcf["kernel"],
            "box": {"size": pcf["size"], "offsets": [[i, j] for j in range(-half, half + 1)
                                                     for i in range(-half, half + 1)],
                    "rule": "taps at texel centres (floor(u) + 0.5 + i, floor(v) + 0.5 + j), equal weights"},
            "bilinear": {"rule": "the four texel centres around (u - 0.5, v - 0.5), bilinearly weighted "
                                 "comparisons (GPU hardware PCF)"},
            "poisson": {"offsets": poisson_disk(int(pcf["samples"]), float(pcf["radius"])).tolist(),
                        "rule": "Mitchell best-candidate dart throwing, seed 20260101 + samples, scaled by radius"},
            "vogel": {"offsets": vogel_disk(int(pcf["samples"]), float(pcf["radius"])).tolist(),
                      "rule": "r_i = radius sqrt((i + 0.5) / n), theta_i = i pi (3 - sqrt(5))"},
            "rotation": "poisson/vogel with rotate: angle = 2 pi pixel_hash(row, col, seed); tap (du, dv) -> "
                        "(du cos - dv sin, du sin + dv cos); box and bilinear are never rotated",
            "comparison": "lit iff receiver_depth - bias <= stored_depth (window depth), per tap; mean of taps",
        },
        "pcss": {
            "blocker_taps": disk_pcss(int(pcss["blocker_samples"])).tolist(),
            "filter_taps": disk_pcss(int(pcss["filter_samples"])).tolist(),
            "shape": "vogel disk (point light)" if point else "square grid of strata of [-1, 1]^2 "
                                                               "(n = round(sqrt(samples)) per side)",
            "rotation": ("disk: angle = 2 pi pixel_hash(row, col, seed)" if point else
                         "grid: shift every filter tap by ((h1 - 0.5) 2 / sqrt(n), (h2 - 0.5) 2 / sqrt(n)), "
                         "h1 = pixel_hash(row, col, seed), h2 = pixel_hash(col, row, seed + 1)"),
            "scaling": "blocker taps times the search half width, filter taps times the filter radius (texels)",
        },
    }


def describe_params(technique: str, params: dict) -> dict:
    """{name: {value, unit, doc}} of a technique's full parameter set."""

    spec = TECHNIQUE_PARAMS[technique]
    return {k: {"value": v, "unit": spec[k].unit, "doc": spec[k].doc} for k, v in params.items()}


def export_description(scene, technique: str | None = None, overrides: dict | None = None) -> dict:
    """The ``cameras.json`` document of a scene (see docs/oracle.md)."""

    cam, light = scene.camera, scene.light
    all_params = {}
    for name in technique_names():
        all_params[name] = scene.technique_params(name, overrides if name == technique else None)
    views = light.view_from_world
    light_proj = light.clip_from_view
    mesh_of_triangle = scene.triangle_mesh_id()
    meshes, first = [], 0
    for index, mesh in enumerate(scene.meshes):
        count = int(np.sum(mesh_of_triangle == index))
        meshes.append({"name": mesh.name, "first_triangle": first, "triangles": count,
                       "albedo": [float(a) for a in mesh.albedo], "smooth": mesh.smooth,
                       "watertight": mesh.watertight})
        first += count
    light_out = dict(describe_light(light))
    light_out.update(
        faces=light.faces,
        view_from_world=[_matrix(v) for v in views] if light.type == "point" else _matrix(views[0]),
        clip_from_view=_matrix(light_proj),
        clip_from_world=([_matrix(light_proj @ v) for v in views] if light.type == "point"
                         else _matrix(light_proj @ views[0])),
        viewport=[0, 0, light.resolution, light.resolution])
    if light.type == "point":
        light_out["face_names"] = list(CUBE_FACE_NAMES)
        light_out["face_rule"] = ("a point P goes to the face of the major axis of P - position (GL order "
                                  "+X -X +Y -Y +Z -Z), ties to the lower face index")
    camera_out = dict(describe_camera(cam))
    camera_out.update(view_from_world=_matrix(cam.view_from_world), clip_from_view=_matrix(cam.clip_from_view),
                      clip_from_world=_matrix(cam.clip_from_world), viewport=[0, 0, cam.width, cam.height])
    doc = {
        "format": EXPORT_FORMAT, "version": EXPORT_VERSION, "shadowlab_version": __version__,
        "conventions": {
            "matrices": "column vectors, p' = M @ [x, y, z, 1]; listed row-major, M[row][col]. For GLSL "
                        "(column-major) upload the transpose's row-major bytes or use transpose=GL_TRUE",
            "clip": "OpenGL clip space, NDC z in [-1, 1]; right-handed view space looking down -Z",
            "window_depth": "0.5 * z_ndc + 0.5 in [0, 1] (glDepthRange(0, 1)); cleared to 1.0; test GL_LESS",
            "rows": "row 0 at the top of the image or map (GL readback has row 0 at the bottom: flip it)",
            "pixel_centres": "pixel (row, col) has its centre at window (col + 0.5, row + 0.5) from the "
                             "top-left corner",
            "rasterization": "no culling, both windings; top-left fill rule; vertices snapped to 1/256 "
                             "pixel; depth ties go to the lower triangle index",
            "visibility": "[0, 1], 1 = lit, 1 on background; points outside a spot/directional light's "
                          "frustum are lit",
            "shadow_map_uv": "u = (x_ndc + 1) / 2 R (grows with columns), v = (1 - y_ndc) / 2 R (grows "
                             "with rows); the texel read is (row, col) = (floor(v), floor(u))",
            "units": "world units for distances, degrees for angles",
        },
        "files": {
            "glb": {"name": GLB_NAME, "precision": "float32 (glTF 2.0 accessors are float32)",
                    "layout": "one mesh 'shadowlab_soup', 3 vertices per triangle (not welded), triangles "
                              "in shadowlab's order; NORMAL = shading normals"},
            "obj": {"name": OBJ_NAME, "precision": f"{OBJ_DIGITS} significant digits: float64 exact",
                    "layout": "vertex 3t+k is corner k of triangle t; one 'o' group per mesh"},
        },
        "scene": {"source": scene.source, "digest": scene.digest, "triangles": int(len(scene.triangles())),
                  "meshes": meshes},
        "camera": camera_out,
        "light": light_out,
        "technique": technique,
        "techniques": {name: describe_params(name, p) for name, p in all_params.items()},
        "sample_patterns": sample_patterns(scene, all_params),
    }
    return doc


def export_scene(scene, out_dir, technique: str | None = None, overrides: dict | None = None) -> list:
    """Write scene.glb, scene.obj and cameras.json into ``out_dir``; returns the paths."""

    if technique is not None:

        check_params(technique, dict(overrides or {}))
    elif overrides:
        raise ParameterError("--set needs --technique (which technique the parameters are for)")
    out = prepare_out_dir(out_dir)
    written = []
    atomic_write_bytes(out / GLB_NAME, glb_bytes(scene))
    written.append(out / GLB_NAME)
    atomic_write_bytes(out / OBJ_NAME, obj_text(scene).encode())
    written.append(out / OBJ_NAME)
    save_json(out / CAMERAS_NAME, export_description(scene, technique, overrides))
    written.append(out / CAMERAS_NAME)
    return written


# ---------------------------------------------------------------------------------------
# Loading their buffers


@dataclass
class LoadedBuffer:
    """Another renderer's buffer as read from a file, before any convention is applied.

    data: float64 array, 2D (H, W), 3D (H, W, C) for images with channels or (F, R, R) for
    cube faces. Integer encodings are divided by their maximum (255, 65535, ...) to [0, 1].
    quantum: the step of an integer encoding in those units (0 for float data).
    """

    data: np.ndarray
    path: str
    encoding: str
    quantum: float = 0.0
    array: str | None = None
    channels: tuple = ()


BUFFER_SUFFIXES = (".npy", ".npz", ".png", ".tif", ".tiff", ".exr")
# Array names tried in an .npz with several arrays, per kind.
NPZ_DEFAULT_NAMES = {"visibility": ("visibility", "vis"), "depth": ("depth",), "shadow_map": ("depth", "shadow_map")}
CHANNEL_NAMES = "RGBA"


def _normalise(a: np.ndarray, path) -> tuple[np.ndarray, float]:
    a = np.asarray(a)
    if a.dtype == bool:
        return a.astype(np.float64), 0.0
    if a.dtype.kind == "u":
        top = float(np.iinfo(a.dtype).max)
        return a.astype(np.float64) / top, 1.0 / top
    if a.dtype.kind == "f":
        return a.astype(np.float64), 0.0
    raise BufferFileError(f"{path}: unsupported data type {a.dtype} (use float, unsigned integer or bool)")


def _read_exr(path: Path, array: str | None):
    try:
        import OpenEXR
    except ImportError:
        raise BufferFileError(f"{path}: reading OpenEXR needs the OpenEXR package: "
                              f"pip install shadowlab[exr]  (or: pip install OpenEXR)") from None
    try:
        with OpenEXR.File(str(path), separate_channels=True) as f:
            channels = {name: np.asarray(ch.pixels) for name, ch in f.channels().items()}
    except Exception as exc:  # OpenEXR raises RuntimeError / OSError subclasses
        raise BufferFileError(f"{path}: cannot read OpenEXR file: {exc}".splitlines()[0]) from None
    names = tuple(channels)
    if array is not None:
        if array not in channels:
            raise BufferFileError(f"{path}: no channel '{array}'{closest(array, names)}; channels: {', '.join(names)}")
        return channels[array], array, names
    if len(channels) == 1:
        return channels[names[0]], names[0], names
    rgba = [c for c in CHANNEL_NAMES if c in channels]
    if rgba and len(rgba) == len(channels):
        return np.stack([channels[c] for c in rgba], axis=-1), "".join(rgba), names
    raise BufferFileError(f"{path}: several channels ({', '.join(names)}): choose one with --array NAME")


def load_buffer(path, array: str | None = None, kind: str = "visibility") -> LoadedBuffer:
    """Read another renderer's buffer: ``.npy``, ``.npz`` (``array`` names the member, else the
    only one or one named like ``kind``), 8/16-bit PNG, TIFF (tifffile) or OpenEXR (the
    ``OpenEXR`` package; ``array`` names a channel). Raises BufferFileError."""
    path = Path(path)
    if not path.is_file():
        raise BufferFileError(f"{path}: file not found")
    suffix = path.suffix.lower()
    if suffix not in BUFFER_SUFFIXES:
        raise BufferFileError(f"{path}: unknown buffer type '{suffix}' (use {', '.join(BUFFER_SUFFIXES)})")
    chosen, names = None, ()
    try:
        if suffix == ".npy":
            raw = np.load(path, allow_pickle=False)
        elif suffix == ".npz":
            with np.load(path, allow_pickle=False) as z:
                names = tuple(z.files)
                if array is not None:
                    if array not in names:
                        raise BufferFileError(f"{path}: no array '{array}'{closest(array, names)}; "
                                              f"arrays: {', '.join(names) or 'none'}")
                    chosen = array
                elif len(names) == 1:
                    chosen = names[0]
                else:
                    chosen = next((n for n in NPZ_DEFAULT_NAMES[kind] if n in names), None)
                    if chosen is None:
                        raise BufferFileError(f"{path}: several arrays ({', '.join(names)}): choose one "
                                              f"with --array NAME")
                raw = z[chosen]
        elif suffix == ".png":
            import imageio.v3 as iio

            raw = iio.imread(path, extension=".png")
        elif suffix in (".tif", ".tiff"):
            import tifffile

            raw = tifffile.imread(path)
        else:
            raw, chosen, names = _read_exr(path, array)
    except BufferFileError:
        raise
    except Exception as exc:  # numpy, imageio and tifffile raise many types on bad files
        raise BufferFileError(f"{path}: cannot read {suffix[1:].upper()} file: {exc}".splitlines()[0]) from None
    if array is not None and suffix in (".npy", ".png", ".tif", ".tiff"):
        raise ParameterError(f"--array applies to .npz and .exr files, not {suffix}")
    data, quantum = _normalise(raw, path)
    if data.ndim not in (2, 3, 4) or data.size == 0:
        raise BufferFileError(f"{path}: expected a 2D image (H, W), (H, W, C) or cube faces (6, R, R), "
                              f"got shape {data.shape}")
    return LoadedBuffer(data=data, path=str(path), encoding=suffix[1:], quantum=quantum, array=chosen,
                        channels=names)


# ---------------------------------------------------------------------------------------
# Conventions


@dataclass(frozen=True)
class Convention:
    """How another renderer stores a buffer; :func:`to_shadowlab` undoes each difference.

    rows: 'top' (row 0 at the top, shadowlab) or 'bottom' (GL readback, glReadPixels).
    depth_range: '01' (window depth in [0, 1]) or 'ndc' (z_ndc in [-1, 1]: d = 0.5 z + 0.5).
    reversed_z: depth stored as 1 - d (near = 1, far = 0; reversed-Z with the same near/far).
    encoding: 'window' (non-linear window depth), 'linear' (distance along the view axis,
        world units) or 'linear01' ((distance - near) / (far - near)).
    inverted: visibility stored as shadow, 1 = in shadow: v = 1 - stored.
    channel: which channel of an RGB(A) image holds the value (0..3 = R, G, B, A); None =
        the only one, or any of R, G, B when they are equal (a grey image).
    """

    rows: str = "top"
    depth_range: str = "01"
    reversed_z: bool = False
    encoding: str = "window"
    inverted: bool = False
    channel: int | None = None

    def tokens(self) -> list:
        """The ``--convention`` tokens that give this convention (empty for shadowlab's own)."""
        out = []
        if self.rows != "top":
            out.append(f"rows={self.rows}")
        if self.depth_range != "01":
            out.append(f"range={self.depth_range}")
        if self.reversed_z:
            out.append("reversed-z")
        if self.encoding != "window":
            out.append(f"encoding={self.encoding}")
        if self.inverted:
            out.append("inverted")
        if self.channel is not None:
            out.append(f"channel={CHANNEL_NAMES[self.channel]}")
        return out

    def describe(self) -> str:
        return ",".join(self.tokens()) or "shadowlab's (rows=top, range=01, encoding=window)"


CONVENTION_KEYS = {"rows": ("top", "bottom"), "range": ("01", "ndc"), "reversed-z": ("true", "false"),
                   "encoding": ("window", "linear", "linear01"), "inverted": ("true", "false"),
                   "channel": ("R", "G", "B", "A", "0", "1", "2", "3")}
CONVENTION_ALIASES = {"gl": ("rows", "bottom"), "flip": ("rows", "bottom"), "ndc": ("range", "ndc"),
                      "reversed": ("reversed-z", "true"), "reversed-z": ("reversed-z", "true"),
                      "reversed_z": ("reversed-z", "true"), "inverted": ("inverted", "true"),
                      "linear": ("encoding", "linear"), "linear01": ("encoding", "linear01")}
_FIELD_OF_KEY = {"rows": "rows", "range": "depth_range", "reversed-z": "reversed_z", "encoding": "encoding",
                 "inverted": "inverted", "channel": "channel"}


def parse_convention(items) -> tuple[Convention, frozenset]:
    """``--convention`` tokens (repeatable, or comma-separated) -> (Convention, fields given).

    Tokens: ``rows=top|bottom``, ``range=01|ndc``, ``reversed-z[=true|false]``,
    ``encoding=window|linear|linear01``, ``inverted[=true|false]``, ``channel=R|G|B|A|0..3``;
    shorthands ``gl`` (rows=bottom), ``ndc``, ``reversed``, ``linear``, ``linear01``.
    """
    values, given = {}, set()
    for item in items or []:
        for token in str(item).split(","):
            token = token.strip()
            if not token:
                continue
            if "=" in token:
                key, value = (s.strip() for s in token.split("=", 1))
            elif token in CONVENTION_ALIASES:
                key, value = CONVENTION_ALIASES[token]
            else:
                raise ParameterError(f"unknown convention '{token}'{closest(token, list(CONVENTION_ALIASES))}; "
                                     f"use key=value with keys {', '.join(CONVENTION_KEYS)}")
            key = {"reversed_z": "reversed-z", "depth_range": "range"}.get(key, key)
            if key not in CONVENTION_KEYS:
                raise ParameterError(f"unknown convention key '{key}'{closest(key, CONVENTION_KEYS)}; "
                                     f"keys: {', '.join(CONVENTION_KEYS)}")
            norm = value.upper() if key == "channel" else value.lower()
            if norm not in CONVENTION_KEYS[key]:
                raise ParameterError(f"convention {key} must be one of {', '.join(CONVENTION_KEYS[key])}, "
                                     f"got '{value}'")
            name = _FIELD_OF_KEY[key]
            if key in ("reversed-z", "inverted"):
                values[name] = norm == "true"
            elif key == "channel":
                values[name] = int(norm) if norm.isdigit() else CHANNEL_NAMES.index(norm)
            else:
                values[name] = norm
            given.add(name)
    return Convention(**values), frozenset(given)


@dataclass
class DepthFrame:
    """The projection a depth buffer was rendered with (for linear encodings): clip_from_view
    (4, 4) and near/far (world units)."""

    clip_from_view: np.ndarray
    near: float
    far: float


def _has_channels(data: np.ndarray, kind: str) -> bool:
    if data.ndim == 4:
        return True
    return data.ndim == 3 and data.shape[-1] <= len(CHANNEL_NAMES) and not (kind == "shadow_map" and
                                                                              data.shape[0] == 6)


def select_channel(data: np.ndarray, channel: int | None, kind: str = "visibility", path: str = "") -> np.ndarray:
    """One channel of an (..., C) image: ``channel``, the only one, or R of a grey image (equal
    R, G, B; an alpha channel is ignored). BufferFileError if the choice is ambiguous."""
    if not _has_channels(data, kind):
        if channel is not None:
            raise BufferFileError(f"{path}: convention channel={CHANNEL_NAMES[channel]} given, but the buffer "
                                  f"has no channels (shape {data.shape})")
        return data
    count = data.shape[-1]
    if channel is not None:
        if channel >= count:
            raise BufferFileError(f"{path}: channel {CHANNEL_NAMES[channel]} requested, but the image has "
                                  f"{count} channel(s)")
        return data[..., channel]
    if count == 1:
        return data[..., 0]
    colour = min(count, 3) if count != 2 else 1  # grey + alpha: one colour channel
    if all(np.array_equal(data[..., 0], data[..., k], equal_nan=True) for k in range(1, colour)):
        return data[..., 0]
    raise BufferFileError(f"{path}: {count}-channel image whose colour channels differ: choose one with "
                          f"--convention channel=R|G|B|A")


def to_shadowlab(data: np.ndarray, convention: Convention, kind: str, frame: DepthFrame | None = None,
                 path: str = "") -> np.ndarray:
    """Convert a loaded buffer from ``convention`` into shadowlab's (see the module docstring).

    Steps, in order: channel selection; rows=bottom flips every image (each cube face) top to
    bottom; visibility: inverted -> 1 - v; depth: linear encodings -> window depth through
    ``frame`` (values <= 0 or not finite, and linear01 >= 1, are empty = 1.0), else
    range=ndc -> 0.5 z + 0.5, then reversed_z -> 1 - d.
    Returns float64 (H, W) or (F, R, R).
    """

    c = convention
    out = np.array(select_channel(data, c.channel, kind, path), dtype=np.float64)
    if c.rows == "bottom":
        out = out[..., ::-1, :].copy()
    if kind == "visibility":
        if c.depth_range != "01" or c.reversed_z or c.encoding != "window":
            raise ParameterError("depth conventions (range, reversed-z, encoding) do not apply to --kind visibility")
        return 1.0 - out if c.inverted else out
    if c.inverted:
        raise ParameterError(f"convention 'inverted' applies to --kind visibility, not {kind}")
    if c.encoding in ("linear", "linear01"):
        if c.depth_range != "01" or c.reversed_z:
            raise ParameterError("range=ndc and reversed-z apply to window depth, not encoding=" + c.encoding)
        if frame is None:
            raise ParameterError("a linear depth encoding needs the projection (near, far)")
        z = out if c.encoding == "linear" else frame.near + out * (frame.far - frame.near)
        empty = ~np.isfinite(z) | (z <= 0.0)
        if c.encoding == "linear01":
            empty |= out >= 1.0
        with np.errstate(divide="ignore", invalid="ignore"):
            window = window_depth_from_view_depth(np.where(empty, 1.0, z), frame.clip_from_view)
        return np.where(empty, 1.0, window)
    if c.depth_range == "ndc":
        out = 0.5 * out + 0.5
    if c.reversed_z:
        out = 1.0 - out
    return out


def plausible_conventions(kind: str, base: Convention, fixed: frozenset, channels: int) -> list:
    """The conventions ``--auto`` tries: every combination of the fields not fixed by the user."""
    rows = [base.rows] if "rows" in fixed else ["top", "bottom"]
    chans = [base.channel] if "channel" in fixed or channels <= 1 else [None] + list(range(channels))
    out = []
    if kind == "visibility":
        inverted = [base.inverted] if "inverted" in fixed else [False, True]
        for r in rows:
            for inv in inverted:
                for ch in chans:
                    out.append(dataclasses.replace(base, rows=r, inverted=inv, channel=ch))
    else:
        depth_fields = {"depth_range", "reversed_z", "encoding"}
        if depth_fields & fixed:
            depths = [(base.depth_range, base.reversed_z, base.encoding)]
        else:
            depths = [("01", False, "window"), ("ndc", False, "window"), ("01", True, "window"),
                      ("01", False, "linear"), ("01", False, "linear01")]
        for r in rows:
            for rng, rev, enc in depths:
                for ch in chans:
                    out.append(dataclasses.replace(base, rows=r, depth_range=rng, reversed_z=rev, encoding=enc,
                                                   channel=ch))
    # The user's convention first, so ties keep it.
    out.sort(key=lambda c: c != base)
    return out


# ---------------------------------------------------------------------------------------
# Comparison


def compare(theirs: np.ndarray, ours: np.ndarray, tolerance: float) -> dict:
    """Per-pixel agreement: ``differ`` mask (|theirs - ours| > tolerance, or not finite on one
    side only), its fraction, mean and max absolute difference over finite pixels."""
    theirs = np.asarray(theirs, dtype=np.float64)
    ours = np.asarray(ours, dtype=np.float64)
    both_inf = np.isinf(theirs) & np.isinf(ours) & (np.sign(theirs) == np.sign(ours))
    with np.errstate(invalid="ignore"):
        diff = np.where(both_inf, 0.0, theirs - ours)
    differ = ~(np.abs(diff) <= tolerance)
    finite = np.isfinite(diff)
    absdiff = np.abs(diff[finite])
    return {"differ": differ, "signed": np.where(finite, diff, np.nan),
            "fraction": float(differ.mean()) if differ.size else 0.0, "count": int(differ.sum()),
            "total": int(differ.size), "mae": float(absdiff.mean()) if absdiff.size else float("nan"),
            "max_abs": float(absdiff.max()) if absdiff.size else float("nan")}


def _summary(result: dict) -> dict:
    """The JSON-safe numbers of a :func:`compare` result (NaN -> None)."""
    return {k: (None if isinstance(result[k], float) and not math.isfinite(result[k]) else result[k])
            for k in ("fraction", "count", "total", "mae", "max_abs")}


def _dilate(mask: np.ndarray, steps: int) -> np.ndarray:
    """Grow a (..., H, W) boolean mask by ``steps`` pixels (4-neighbourhood)."""
    out = mask.copy()
    for _ in range(steps):
        grown = out.copy()
        grown[..., 1:, :] |= out[..., :-1, :]
        grown[..., :-1, :] |= out[..., 1:, :]
        grown[..., :, 1:] |= out[..., :, :-1]
        grown[..., :, :-1] |= out[..., :, 1:]
        out = grown
    return out


def _label_edges(labels: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """Pixels with a 4-neighbour of a different label (both ``valid``, if given)."""
    out = np.zeros(labels.shape, dtype=bool)
    dr = labels[..., 1:, :] != labels[..., :-1, :]
    dc = labels[..., :, 1:] != labels[..., :, :-1]
    if valid is not None:
        dr &= valid[..., 1:, :] & valid[..., :-1, :]
        dc &= valid[..., :, 1:] & valid[..., :, :-1]
    out[..., 1:, :] |= dr
    out[..., :-1, :] |= dr
    out[..., :, 1:] |= dc
    out[..., :, :-1] |= dc
    return out


def _depth_jumps(linear: np.ndarray) -> np.ndarray:
    """Pixels next to a relative jump of linear depth above DEPTH_JUMP_REL (creases, silhouettes)."""
    z = np.where(np.isfinite(linear), linear, 0.0).astype(np.float64)
    out = np.zeros(z.shape, dtype=bool)
    for axis in (-2, -1):
        a = np.take(z, np.arange(z.shape[axis] - 1), axis=axis)
        b = np.take(z, np.arange(1, z.shape[axis]), axis=axis)
        jump = np.abs(a - b) > DEPTH_JUMP_REL * np.maximum(np.maximum(a, b), 1e-12)
        pad_lo = [(0, 0)] * z.ndim
        pad_hi = [(0, 0)] * z.ndim
        pad_lo[axis] = (1, 0)
        pad_hi[axis] = (0, 1)
        out |= np.pad(jump, pad_lo) | np.pad(jump, pad_hi)
    return out


def _light_dirs(sm, points: np.ndarray) -> np.ndarray:
    """Unit vectors from world points (..., 3) towards the light."""
    if sm.light_type == "directional":
        toward = np.linalg.inv(sm.light_view[0])[:3, 2]
        return np.broadcast_to(toward, points.shape)
    d = np.asarray(sm.position, dtype=np.float64) - points
    n = np.linalg.norm(d, axis=-1, keepdims=True)
    return d / np.where(n > 0, n, 1.0)


def outside_light_frustum(gb, sm) -> np.ndarray:
    """(H, W) covered pixels a spot/directional light's map does not see (never for point lights)."""
    if sm.light_type == "point":
        return np.zeros(gb.mask.shape, dtype=bool)
    p = gb.position.astype(np.float64)
    m = sm.light_clip_from_world[0]
    clip = p @ m[:3, :3].T + m[:3, 3]
    w = p @ m[3, :3] + m[3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        x, y, z = clip[..., 0] / w, clip[..., 1] / w, clip[..., 2] / w
        u = (x + 1) * 0.5 * sm.resolution
        v = (1 - y) * 0.5 * sm.resolution
        d = 0.5 * z + 0.5
        inside = (w > 0) & (u >= 0) & (u < sm.resolution) & (v >= 0) & (v < sm.resolution) & (d >= 0) & (d <= 1)
    return gb.mask & ~inside


def regions(kind: str, gb=None, sm=None, ours=None, scene=None) -> dict:
    """Named boolean masks of where a difference can lie (they may overlap).

    Camera kinds (visibility, depth): ``background`` (nothing drawn), ``edge_band``
    (within EDGE_BAND_PX of a mesh boundary, silhouette or depth crease), ``grazing`` (the
    surface seen at more than GRAZING_DEG from its normal: by the light for visibility, by
    the camera for depth); visibility adds ``penumbra`` (ours strictly between 0 and 1, or
    within PENUMBRA_BAND_PX of a lit/shadow boundary) and ``outside_light_frustum``.
    shadow_map: ``background``, ``edge_band``, ``grazing`` (from the light) over the map.
    ``interior`` is everything covered and in none of the others.
    """
    cos_grazing = math.cos(math.radians(GRAZING_DEG))
    out = {}
    if kind == "shadow_map":
        tid = sm.triangle_id
        covered = tid >= 0
        mesh_of_triangle = scene.triangle_mesh_id()
        labels = np.where(covered, mesh_of_triangle[np.maximum(tid, 0)], -1)
        out["background"] = ~covered
        out["edge_band"] = _dilate(_label_edges(labels) | _depth_jumps(sm.linear_depth), EDGE_BAND_PX) & covered
        tris = scene.triangles()
        if len(tris):
            normals = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
            normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
            centroids = tris.mean(axis=1)
            n = normals[np.maximum(tid, 0)]
            toward = _light_dirs(sm, centroids[np.maximum(tid, 0)])
            out["grazing"] = covered & (np.abs(np.sum(n * toward, axis=-1)) < cos_grazing)
        else:
            out["grazing"] = np.zeros(covered.shape, dtype=bool)
    else:
        covered = gb.mask
        out["background"] = ~covered
        out["edge_band"] = _dilate(_label_edges(gb.mesh_id) | _depth_jumps(gb.linear_depth), EDGE_BAND_PX) & \
            (covered | _dilate(covered, EDGE_BAND_PX))
        p = gb.position.astype(np.float64)
        n = gb.geometric_normal.astype(np.float64)
        if kind == "visibility":
            toward = _light_dirs(sm, p)
        else:
            toward = np.asarray(gb.eye, dtype=np.float64) - p
            toward /= np.maximum(np.linalg.norm(toward, axis=-1, keepdims=True), 1e-300)
        out["grazing"] = covered & (np.abs(np.sum(n * toward, axis=-1)) < cos_grazing)
        if kind == "visibility":
            soft = (ours > 0.0) & (ours < 1.0)
            lit = ours >= 1.0
            boundary = _label_edges(lit, valid=covered)
            out["penumbra"] = _dilate(soft | boundary, PENUMBRA_BAND_PX) & covered
            out["outside_light_frustum"] = outside_light_frustum(gb, sm)
    others = np.zeros(covered.shape, dtype=bool)
    for name, mask in out.items():
        if name != "background":
            others |= mask
    out["interior"] = covered & ~others
    return out


def where_summary(differ: np.ndarray, region_masks: dict) -> dict:
    """Per region: pixels, differing pixels, their rate and their share of all differences."""
    total = int(differ.sum())
    out = {}
    for name, mask in region_masks.items():
        n = int(mask.sum())
        d = int((differ & mask).sum())
        out[name] = {"pixels": n, "differ": d, "rate": d / n if n else 0.0, "share": d / total if total else 0.0}
    return out


# ---------------------------------------------------------------------------------------
# Our buffers and the alternative ones of the likely causes


def shift_matrix(du: float, dv: float, width: int, height: int) -> np.ndarray:
    """Clip-space matrix that moves the image by (du, dv) pixels (u along columns, v along
    rows downwards): a point at (u, v) lands at (u + du, v + dv)."""
    s = np.eye(4)
    s[0, 3] = 2.0 * du / width
    s[1, 3] = -2.0 * dv / height
    return s


def shifted_shadow_map(scene, sm, du: float, dv: float):
    """The light's map rendered with its image moved by (du, dv) texels, looked up as usual:
    what a renderer with a half-texel viewport offset (D3D9-style pixel centres) stores."""

    r = sm.resolution
    proj = shift_matrix(du, dv, r, r) @ sm.light_proj
    tris = scene.triangles()
    res = [rasterize(tris, view, proj, r, r) for view in sm.light_view]
    return dataclasses.replace(sm, depth=np.stack([x.depth for x in res]),
                               second_depth=np.stack([x.second_depth for x in res]),
                               linear_depth=np.stack([x.linear_depth for x in res]),
                               triangle_id=np.stack([x.triangle_id for x in res]))


def our_buffer(kind: str, gb, sm, technique: str, params: dict) -> np.ndarray:
    """shadowlab's buffer of ``kind``: visibility (H, W), G-buffer depth (H, W) or the
    light's depth map ((R, R), or (6, R, R) for a point light)."""
    if kind == "visibility":

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return visibility(gb, sm, technique, **params).astype(np.float64)
    if kind == "depth":
        return gb.depth.astype(np.float64)
    return (sm.depth[0] if sm.faces == 1 else sm.depth).astype(np.float64)


def _half_texel_candidates(kind, scene, gb, sm, technique, params):

    shifts = [(du, dv) for du in (-HALF_TEXEL, 0.0, HALF_TEXEL) for dv in (-HALF_TEXEL, 0.0, HALF_TEXEL)
              if (du, dv) != (0.0, 0.0)]
    for du, dv in shifts:
        if kind == "depth":
            cam = scene.camera
            proj = shift_matrix(du, dv, cam.width, cam.height) @ cam.clip_from_view
            alt = rasterize(scene.triangles(), cam.view_from_world, proj, cam.width, cam.height).depth
        else:
            alt_sm = shifted_shadow_map(scene, sm, du, dv)
            alt = our_buffer(kind, gb, alt_sm, technique, params)
        yield (du, dv), np.asarray(alt, dtype=np.float64)


def _bias_candidates(technique: str, params: dict):
    """(name, technique, params) of shadowlab with less and with more depth bias."""
    if technique not in BIASED_TECHNIQUES:
        return

    if technique == "hard":
        yield "bias_too_large", "bias", check_params("bias", {})
        return
    if params["constant_bias"] > 0 or params["slope_bias"] > 0 or params["normal_offset"] > 0:
        yield "bias_too_small", technique, dict(params, constant_bias=0.0, slope_bias=0.0, normal_offset=0.0)
    bigger = dict(params, constant_bias=params["constant_bias"] * BIAS_SCALE,
                  slope_bias=params["slope_bias"] * BIAS_SCALE, max_bias=params["max_bias"] * BIAS_SCALE)
    if bigger["constant_bias"] == 0 and bigger["slope_bias"] == 0:
        bigger.update(check_params("bias", {}), **{k: v for k, v in params.items() if k not in
                                                     ("constant_bias", "slope_bias", "max_bias")})
    yield "bias_too_large", technique, bigger


CONVENTION_CAUSES = {
    "rows": ("flipped_rows", "flipped rows: theirs matches ours upside down (row 0 at the bottom, as GL "
             "readback / glReadPixels returns it)", "flip the rows before saving, or pass --convention rows=bottom"),
    "inverted": ("inverted_visibility", "inverted visibility: theirs matches 1 - ours (stored as shadow, "
                 "1 = in shadow)", "store 1 = lit, or pass --convention inverted"),
    "depth_range": ("depth_range", "depth range: theirs matches 2 ours - 1, i.e. NDC z in [-1, 1] instead of "
                    "window depth in [0, 1]", "store 0.5 z_ndc + 0.5 (gl_FragCoord.z), or pass "
                    "--convention range=ndc"),
    "reversed_z": ("reversed_z", "reversed-Z: theirs matches 1 - ours (near = 1, far = 0)",
                   "pass --convention reversed-z"),
    "encoding": ("linear_depth", "linear vs window depth: theirs is a linear depth, not the projection's "
                 "window depth", "store gl_FragCoord.z, or pass --convention encoding=linear|linear01"),
    "channel": ("channel", "channel: another channel of their image matches ours",
                "pass --convention channel=R|G|B|A"),
}


def _convention_causes(base: Convention, base_fraction: float, fits: list) -> list:
    """Causes from the convention fits that explain the difference far better than ``base``."""
    causes = []
    for conv, result in fits:
        if conv == base or result["fraction"] > EXPLAINS_RATIO * base_fraction:
            continue
        changed = [f for f in ("rows", "inverted", "depth_range", "reversed_z", "encoding", "channel")
                   if getattr(conv, f) != getattr(base, f)]
        for f in changed:
            cid, summary, hint = CONVENTION_CAUSES[f]
            if any(c["cause"] == cid for c in causes):
                continue
            if f == "encoding":
                summary = summary + f" ({conv.encoding})"
            if f == "channel" and conv.channel is not None:
                summary = f"channel: their {CHANNEL_NAMES[conv.channel]} channel matches ours"
            causes.append({"cause": cid, "summary": summary, "hint": hint,
                           "fraction_if_fixed": result["fraction"], "convention": ",".join(conv.tokens())})
        break  # the best-fitting alternative (fits are sorted) names the causes
    return causes


def likely_causes(kind, scene, gb, sm, technique, params, theirs, ours, base_result, tolerance, where,
                  convention=None, fits=()) -> list:
    """Recognisable mistakes that explain most of the difference, best first.

    Each is {cause, summary, hint, fraction_if_fixed}: the fraction of pixels that would
    still differ if theirs had made that mistake and we model it (or it were undone).
    Candidates: convention mix-ups (from ``fits``: flipped rows, inverted visibility, NDC
    depth, reversed-Z, linear depth, channel), a half-texel shift of the map or image,
    bias too small (acne) or too large (light leaks), and patterns of where the
    differences are (outside the light frustum, edge band, penumbra).
    """
    base_fraction = base_result["fraction"]
    if base_result["count"] == 0:
        return []
    causes = _convention_causes(convention, base_fraction, list(fits)) if convention is not None else []
    if causes:
        return causes
    # Half-texel shift: does ours, with the map (or image) moved by half a texel, match?
    best = None
    for (du, dv), alt in _half_texel_candidates(kind, scene, gb, sm, technique, params):
        r = compare(theirs, alt, tolerance)
        if best is None or r["fraction"] < best[1]["fraction"]:
            best = ((du, dv), r)
    if best is not None and best[1]["fraction"] <= EXPLAINS_RATIO * base_fraction:
        (du, dv), r = best
        what = "image" if kind == "depth" else "shadow map"
        causes.append({"cause": "half_texel", "summary": f"off by half a texel: theirs matches ours with the {what} "
                       f"moved by ({du:+.1f}, {dv:+.1f}) texels (u right, v down)",
                       "hint": "sample at texel centres (floor(u) + 0.5) / R and use pixel centres at +0.5 "
                               "(no D3D9-style half-pixel offset of the viewport or projection)",
                       "fraction_if_fixed": r["fraction"], "shift_texels": [du, dv]})
    # Bias: does ours with less / more bias match?
    if kind == "visibility":

        for name, tech, alt_params in _bias_candidates(technique, params):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                alt = visibility(gb, sm, tech, **alt_params).astype(np.float64)
            r = compare(theirs, alt, tolerance)
            if r["fraction"] <= EXPLAINS_RATIO * base_fraction:
                causes.append(_bias_cause(name, r["fraction"], technique))
        if not causes:
            causes += _bias_pattern(theirs, ours, base_result, tolerance, gb, sm)
    # Where the differences are.
    if kind == "visibility" and where.get("outside_light_frustum", {}).get("share", 0) >= DOMINANT_SHARE:
        causes.append({"cause": "outside_light_frustum", "summary": "most differences are outside the light's "
                       "frustum, where shadowlab counts points as lit", "hint": "clamp the lookup to a border "
                       "depth of 1.0 (GL_CLAMP_TO_BORDER) and treat points beyond near/far as lit",
                       "fraction_if_fixed": None})
    if not causes and where.get("edge_band", {}).get("share", 0) >= DOMINANT_SHARE:
        causes.append({"cause": "edge_band", "summary": "most differences are at geometric edges (silhouettes, "
                       "mesh boundaries)", "hint": "coverage differs: check the top-left fill rule, pixel centres "
                       "at +0.5 and that the exported scene.glb is drawn unmodified", "fraction_if_fixed": None})
    if not causes and kind == "visibility" and where.get("penumbra", {}).get("share", 0) >= DOMINANT_SHARE:
        causes.append({"cause": "penumbra", "summary": "most differences are in penumbrae / at shadow boundaries",
                       "hint": "filter taps or weights differ: use the exported sample_patterns and rotation "
                               "hash, and the same comparison (receiver - bias <= stored)",
                       "fraction_if_fixed": None})
    # Causes that model the difference exactly first, the closest fit first.
    causes.sort(key=lambda c: math.inf if c.get("fraction_if_fixed") is None else c["fraction_if_fixed"])
    return causes


def _bias_cause(name: str, fraction: float, technique: str) -> dict:
    if name == "bias_too_small":
        return {"cause": "bias_too_small", "summary": "shadow acne: theirs matches ours with no depth bias (bias "
                "too small, or subtracted from the stored depth / added with the wrong sign)",
                "hint": "shadowlab's test is lit iff receiver_depth - bias <= stored_depth",
                "fraction_if_fixed": fraction}
    extra = " (shadowlab's 'hard' has no bias: compare with --technique bias)" if technique == "hard" else ""
    return {"cause": "bias_too_large", "summary": f"light leaks / peter-panning: theirs matches ours with "
            f"{'a' if technique == 'hard' else str(BIAS_SCALE) + 'x the'} depth bias{extra}",
            "hint": "use the exported bias parameters (window-depth units) and their units",
            "fraction_if_fixed": fraction}


def _bias_pattern(theirs, ours, base_result, tolerance, gb, sm) -> list:
    """Acne / leak patterns when no bias candidate matches exactly."""
    differ = base_result["differ"]
    total = int(differ.sum())
    if total == 0:
        return []
    facing = np.sum(gb.geometric_normal.astype(np.float64) * _light_dirs(sm, gb.position.astype(np.float64)),
                    axis=-1) > 0.0
    acne = differ & (ours >= 1.0 - tolerance) & (theirs < ours) & facing & gb.mask
    leak = differ & (ours <= tolerance) & (theirs > ours) & gb.mask
    out = []
    if acne.sum() >= DOMINANT_SHARE * total:
        out.append({"cause": "bias_too_small", "summary": "shadow acne: theirs is shadowed where ours is lit, on "
                    "surfaces facing the light (bias too small or of the wrong sign)",
                    "hint": "shadowlab's test is lit iff receiver_depth - bias <= stored_depth",
                    "fraction_if_fixed": None})
    elif leak.sum() >= DOMINANT_SHARE * total:
        out.append({"cause": "bias_too_large", "summary": "light leaks: theirs is lit where ours is in full shadow "
                    "(bias too large, or normal offset too big)", "hint": "use the exported bias parameters",
                    "fraction_if_fixed": None})
    return out


# ---------------------------------------------------------------------------------------
# The check


@dataclass
class CheckResult:
    """What :func:`run_check` found; ``report`` is the check.json document."""

    agree: bool
    report: dict
    theirs: np.ndarray
    ours: np.ndarray
    signed: np.ndarray
    lines: list = field(default_factory=list)

    @property
    def exit_status(self) -> int:
        return 0 if self.agree else 1


def _expected_shape(kind, scene) -> tuple:
    """The shape their buffer must have after conversion: (H, W), (R, R) or (6, R, R)."""
    cam, light = scene.camera, scene.light
    if kind == "shadow_map":
        r = light.resolution
        return (6, r, r) if light.type == "point" else (r, r)
    return (cam.height, cam.width)


def _fit_layout(data: np.ndarray, kind: str, scene, path: str) -> np.ndarray:
    """Cube faces as a horizontal strip (R, 6R[, C]) -> (6, R, R[, C]); (1, R, R) -> (R, R)."""
    light = scene.light
    if kind == "shadow_map" and light.type == "point":
        r = light.resolution
        if data.shape[:2] == (r, 6 * r):
            return np.stack([data[:, f * r:(f + 1) * r] for f in range(6)])
    if kind == "shadow_map" and data.ndim >= 3 and data.shape[0] == 1 and light.type != "point":
        return data[0]
    return data


def _check_shape(theirs: np.ndarray, kind: str, scene, path: str):
    expected = _expected_shape(kind, scene)
    if theirs.shape != expected:
        what = {"visibility": "the camera image", "depth": "the camera image",
                "shadow_map": "the light's map"}[kind]
        hint = ""
        if theirs.shape == expected[::-1]:
            hint = " (transposed: width and height swapped?)"
        raise BufferFileError(f"{path}: shape {theirs.shape} does not match {what}, expected {expected} "
                              f"(rows, columns){hint}; render at the exported viewport")


def run_check(scene, theirs_path, technique: str = "hard", kind: str = "visibility", conventions=(),
              auto: bool = False, array: str | None = None, overrides: dict | None = None,
              tolerance: float | None = None, max_fraction: float | None = None,
              reference_samples: int = DEFAULT_REFERENCE_SAMPLES, out_dir=None, loaded: LoadedBuffer | None = None,
              buffers=None) -> CheckResult:
    """Compare another renderer's buffer with shadowlab's and explain the difference.

    Args:
        scene: the :class:`~shadowlab.Scene` both rendered.
        theirs_path: their buffer file (see :func:`load_buffer`), or None with ``loaded``.
        technique: shadowlab technique (visibility kind); parameters: the scene file's
            ``params`` table updated by ``overrides``.
        kind: 'visibility', 'depth' (camera window depth) or 'shadow_map' (light depth).
        conventions: ``--convention`` tokens (:func:`parse_convention`).
        auto: try every plausible convention for the fields not given and use the best.
        tolerance: per-pixel tolerance (visibility units or window depth); default per kind,
            raised to half the file's quantisation step for 8/16-bit files.
        max_fraction: largest fraction of differing pixels that still agrees.
        reference_samples: light samples of the ray-traced reference (soft techniques; hard
            ones use one ray); 0 skips it. Needs embreex.
        out_dir: if given, check.json and check.png are written there.
        buffers: optional (sm, gb) already rendered for ``scene``.
    """

    if kind not in KINDS:
        raise ParameterError(f"unknown --kind '{kind}'{closest(kind, KINDS)}; choose one of {', '.join(KINDS)}")
    params = scene.technique_params(technique, overrides)
    tol = DEFAULT_TOLERANCE[kind] if tolerance is None else float(tolerance)
    if not (math.isfinite(tol) and tol >= 0):
        raise ParameterError(f"--tolerance must be a finite number >= 0, got {tolerance!r}")
    frac = DEFAULT_MAX_FRACTION if max_fraction is None else float(max_fraction)
    if not 0.0 <= frac <= 1.0:
        raise ParameterError(f"--max-fraction must be in [0, 1], got {max_fraction!r}")
    if int(reference_samples) != reference_samples or reference_samples < 0:
        raise ParameterError(f"--reference-samples must be an integer >= 0, got {reference_samples!r}")
    base, fixed = parse_convention(conventions)
    if loaded is None:
        loaded = load_buffer(theirs_path, array=array, kind=kind)
    tol = max(tol, 0.5 * loaded.quantum)
    raw = _fit_layout(loaded.data, kind, scene, loaded.path)

    sm, gb = buffers if buffers is not None else (render_shadow_map(scene), render_gbuffer(scene))
    ours = our_buffer(kind, gb, sm, technique, params)
    if kind == "depth":
        cam = scene.camera
        frame = DepthFrame(cam.clip_from_view, cam.near, cam.far)
    else:
        frame = DepthFrame(sm.light_proj, sm.near, sm.far)

    channels = raw.shape[-1] if _has_channels(raw, kind) else 0
    if channels and "channel" not in fixed:
        try:  # a grey image: its colour channels are one, trying each would only repeat it
            select_channel(raw, None, kind, loaded.path)
            channels = 0
        except BufferFileError:
            pass
    theirs, base_result, base_problem = None, None, None
    try:
        theirs = to_shadowlab(raw, base, kind, frame, loaded.path)
    except BufferFileError as exc:  # e.g. an RGB image without a channel: --auto tries each
        if not auto:
            raise
        base_problem = str(exc)
    if theirs is not None:
        _check_shape(theirs, kind, scene, loaded.path)
        base_result = compare(theirs, ours, tol)
    # Every plausible convention, best first (used by --auto and by the likely causes).
    fits = []
    for conv in plausible_conventions(kind, base, fixed, channels):
        try:
            alt = to_shadowlab(raw, conv, kind, frame, loaded.path)
        except (BufferFileError, ParameterError):
            continue
        if alt.shape != _expected_shape(kind, scene):
            continue
        fits.append((conv, base_result if conv == base and base_result is not None else compare(alt, ours, tol)))
    fits.sort(key=lambda cr: (cr[1]["fraction"], cr[1]["mae"] if math.isfinite(cr[1]["mae"]) else math.inf))
    used, result = base, base_result
    if auto:
        if not fits:
            raise BufferFileError(base_problem or f"{loaded.path}: no convention reads this buffer")
        used, result = fits[0]
        theirs = to_shadowlab(raw, used, kind, frame, loaded.path)
        _check_shape(theirs, kind, scene, loaded.path)
        if base_result is None:
            base_result = result
    agree = result["fraction"] <= frac

    masks = regions(kind, gb=gb, sm=sm, ours=ours, scene=scene)
    where = where_summary(result["differ"], masks)
    causes = [] if agree else likely_causes(kind, scene, gb, sm, technique, params, theirs, ours, result, tol,
                                            where, convention=used, fits=fits)
    reference = _reference_quality(scene, gb, kind, technique, theirs, ours, tol, reference_samples)

    report = {
        "format": CHECK_FORMAT, "version": EXPORT_VERSION, "shadowlab_version": __version__,
        "verdict": "agree" if agree else "differ", "exit_status": 0 if agree else 1,
        "scene": {"source": scene.source, "digest": scene.digest},
        "kind": kind, "technique": technique if kind == "visibility" else None,
        "params": params if kind == "visibility" else None,
        "theirs": {"path": loaded.path, "encoding": loaded.encoding, "array": loaded.array,
                   "shape": list(loaded.data.shape), "quantum": loaded.quantum},
        "convention": {"given": base.tokens(), "used": used.tokens(), "auto": bool(auto)},
        "tolerance": tol, "max_fraction": frac,
        "result": _summary(result),
        "as_given": _summary(base_result) if base_problem is None else {"unreadable": base_problem},
        "conventions_tried": [{"convention": c.tokens(), **_summary(r)} for c, r in fits],
        "where": where,
        "likely_causes": causes,
        "reference": reference,
    }
    check = CheckResult(agree=agree, report=report, theirs=theirs, ours=ours, signed=result["signed"])
    check.lines = verdict_lines(report)
    if out_dir is not None:
        write_check(out_dir, check)
    return check


def _reference_quality(scene, gb, kind, technique, theirs, ours, tol, samples) -> dict | None:
    """MAE of theirs and ours against the ray-traced reference (visibility only)."""
    if kind != "visibility" or samples == 0:
        return None
    try:
        import embreex  # noqa: F401
    except ImportError:
        return {"skipped": "the ray-traced reference needs embreex: pip install shadowlab[oracle]"}

    n = 1 if technique in HARD_TECHNIQUES else int(samples)
    ref = reference_visibility(scene, gb, samples=n).astype(np.float64)
    mask = gb.mask
    out = {"samples": n, "kind": "hard" if n == 1 else "soft"}
    for name, buf in (("theirs", theirs), ("ours", ours)):
        r = compare(buf[mask], ref[mask], tol)
        out[name] = {"mae": _summary(r)["mae"], "fraction_beyond_tolerance": r["fraction"]}
    return out


# ---------------------------------------------------------------------------------------
# Reporting


REGION_LABELS = {"edge_band": "edge band", "penumbra": "penumbra", "grazing": "grazing angles",
                 "outside_light_frustum": "outside the light frustum", "background": "background",
                 "interior": "interior"}


def _pct(x: float) -> str:
    return f"{100.0 * x:.2f}%" if x < 0.1 else f"{100.0 * x:.1f}%"


def _conv_name(tokens) -> str:
    return ",".join(tokens) or "shadowlab's own"


def verdict_lines(report: dict) -> list:
    """The short, readable verdict printed by ``shadowlab check``."""
    r = report["result"]
    what = f"{report['technique']} visibility" if report["kind"] == "visibility" else report["kind"].replace("_", " ")
    lines = [f"shadowlab check: {what} of {report['theirs']['path']} against shadowlab {report['shadowlab_version']}"]
    conv = report["convention"]
    if conv["auto"]:
        given = report["as_given"]
        as_given = _pct(given["fraction"]) if "fraction" in given else "unreadable"
        lines.append(f"auto: best convention {_conv_name(conv['used'])}: {_pct(r['fraction'])} differ "
                     f"(as given, {_conv_name(conv['given'])}: {as_given})")
        tried = report["conventions_tried"]
        if len(tried) > 1:
            runner = tried[1]
            lines.append(f"      runner-up {_conv_name(runner['convention'])}: {_pct(runner['fraction'])} differ")
    elif conv["given"]:
        lines.append(f"convention: {','.join(conv['given'])}")
    verdict = "AGREE" if report["verdict"] == "agree" else "DIFFER"
    lines.append(f"verdict: {verdict}: {r['count']} of {r['total']} pixels ({_pct(r['fraction'])}) differ by more "
                 f"than {report['tolerance']:g} (allowed {_pct(report['max_fraction'])}); mean |diff| "
                 f"{r['mae']:.3g}, max {r['max_abs']:.3g}")
    if r["count"]:
        ranked = sorted(((k, v) for k, v in report["where"].items() if v["differ"]),
                        key=lambda kv: -kv[1]["share"])
        parts = [f"{REGION_LABELS.get(k, k)} {_pct(v['share'])} (of its pixels: {_pct(v['rate'])})" for k, v in ranked]
        lines.append("where: " + "; ".join(parts))
    for c in report["likely_causes"]:
        extra = f" (then {_pct(c['fraction_if_fixed'])} differ)" if c.get("fraction_if_fixed") is not None else ""
        lines.append(f"likely cause: {c['summary']}{extra}; {c['hint']}")
    if report["verdict"] == "differ" and not report["likely_causes"]:
        lines.append("likely cause: no recognisable pattern; see check.png")
    ref = report.get("reference")
    if ref:
        if "skipped" in ref:
            lines.append(f"reference: skipped ({ref['skipped']})")
        else:
            lines.append(f"quality vs ray-traced {ref['kind']} reference ({ref['samples']} sample"
                         f"{'s' if ref['samples'] != 1 else ''}/pixel): theirs MAE {ref['theirs']['mae']:.4f}, "
                         f"ours {ref['ours']['mae']:.4f}")
    return lines


def _panel_gray(a: np.ndarray, lo: float, hi: float, empty=None) -> np.ndarray:
    span = hi - lo if hi > lo else 1.0
    g = np.clip((np.nan_to_num(a, nan=hi, posinf=hi, neginf=lo) - lo) / span, 0.0, 1.0)
    rgb = np.repeat((g * 255.0 + 0.5).astype(np.uint8)[..., None], 3, axis=-1)
    if empty is not None:
        rgb[empty] = (255, 255, 255)
    return rgb


def _panel_signed(d: np.ndarray, scale: float) -> np.ndarray:
    """Red where theirs > ours, blue where theirs < ours, white where equal; |d| >= scale is full colour."""
    t = np.clip(np.nan_to_num(d, nan=0.0) / (scale if scale > 0 else 1.0), -1.0, 1.0)
    rgb = np.ones(d.shape + (3,))
    pos, neg = np.clip(t, 0, 1), np.clip(-t, 0, 1)
    rgb[..., 1] -= pos + neg
    rgb[..., 2] -= pos
    rgb[..., 0] -= neg
    rgb[np.isnan(d)] = (0.0, 0.0, 0.0)
    return (np.clip(rgb, 0, 1) * 255 + 0.5).astype(np.uint8)


def check_image(check: CheckResult) -> np.ndarray:
    """(H', W', 3) uint8 picture: theirs | ours | signed difference, each labelled."""
    from PIL import Image, ImageDraw

    kind = check.report["kind"]
    theirs, ours, signed = check.theirs, check.ours, check.signed
    if theirs.ndim == 3:  # cube faces side by side
        theirs, ours, signed = (np.concatenate(list(x), axis=1) for x in (theirs, ours, signed))
    if kind == "visibility":
        lo, hi, empty_t, empty_o = 0.0, 1.0, None, None
    else:
        drawn = np.concatenate([theirs[np.isfinite(theirs) & (theirs < 1.0)], ours[ours < 1.0]])
        lo, hi = (float(drawn.min()), float(drawn.max())) if drawn.size else (0.0, 1.0)
        empty_t, empty_o = ~(np.isfinite(theirs) & (theirs < 1.0)), ours >= 1.0
    finite = np.abs(signed[np.isfinite(signed)])
    scale = max(float(finite.max()) if finite.size else 0.0, check.report["tolerance"])
    panels = [("theirs", _panel_gray(theirs, lo, hi, empty_t)),
              ("ours (shadowlab)", _panel_gray(ours, lo, hi, empty_o)),
              (f"theirs - ours (red +, blue -, +/-{scale:.3g})", _panel_signed(signed, scale))]
    h, w = theirs.shape
    factor = max(1, int(math.ceil(MIN_PANEL_PX / h)))
    gap = 4
    width = 3 * w * factor + 2 * gap
    height = h * factor + 2 * LABEL_PX
    canvas = Image.new("RGB", (width, height), (40, 40, 40))
    draw = ImageDraw.Draw(canvas)
    for k, (label, rgb) in enumerate(panels):
        img = Image.fromarray(rgb).resize((w * factor, h * factor), Image.NEAREST)
        x0 = k * (w * factor + gap)
        canvas.paste(img, (x0, LABEL_PX))
        draw.text((x0 + 2, 2), label, fill=(255, 255, 255))
    r = check.report["result"]
    draw.text((2, LABEL_PX + h * factor + 2), f"{check.report['verdict'].upper()}: {_pct(r['fraction'])} of pixels "
              f"differ by > {check.report['tolerance']:g}", fill=(255, 255, 255))
    return np.asarray(canvas)


def write_check(out_dir, check: CheckResult) -> list:
    """Write check.json and check.png into ``out_dir``; returns the paths."""

    out = prepare_out_dir(out_dir)
    save_json(out / CHECK_JSON_NAME, check.report)
    try:
        save_png(out / CHECK_PNG_NAME, check_image(check))
    except OSError as exc:  # pragma: no cover - disk errors
        raise OutputError(f"cannot write {out / CHECK_PNG_NAME}: {exc}") from None
    return [out / CHECK_JSON_NAME, out / CHECK_PNG_NAME]


__all__ = ["export_scene", "export_description", "load_exported_triangles", "load_buffer", "LoadedBuffer",
           "Convention", "parse_convention", "to_shadowlab", "select_channel", "DepthFrame", "compare",
           "regions", "likely_causes", "run_check", "CheckResult", "write_check", "check_image",
           "BufferFileError", "shift_matrix", "shifted_shadow_map", "our_buffer", "plausible_conventions"]
