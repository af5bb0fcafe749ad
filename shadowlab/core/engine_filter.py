"""Engine filters as data: a technique file describes an engine's shadow lookup exactly.

A technique file (TOML or JSON, docs/engine-filters.md) names the bias, the lookup (depth
comparison mode, addressing, taps) and which faces the engine's light pass draws. It is read
into a frozen :class:`EngineFilter`; every key is checked and a bad one is one
:class:`~shadowlab.vocab.errors.ParameterError` line naming the file and key
(``my.toml: lookup.compare: must be one of nearest, linear, bilinear, got 'hardware'``).

Presets are such files shipped inside the package (``shadowlab/presets/*.toml``), one per
default shadow filter of a shipping engine, each naming the engine's repository, shader file
and version it was read from: :func:`preset_names`, :func:`load_preset`. :func:`as_engine_filter`
turns a technique argument (an EngineFilter, a preset name, or a parsed document) into an
EngineFilter, or None for one of shadowlab's own techniques.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..vocab.constants import (CASTER_FACES, ENGINE_ADDRESS_MODES, ENGINE_BIAS_COMBINES, ENGINE_COMPARE_MODES, ENGINE_LIGHT_SIZE_UNITS, ENGINE_SEARCH_FILTERS,
                               ENGINE_OFFSET_SCALES, ENGINE_OFFSET_UNITS, ENGINE_ROTATIONS, ENGINE_SLOPE_FORMS, ENGINE_TAP_LAYOUTS, MAX_ENGINE_GRID, MAX_TAPS, MAX_TEXELS,
                               MAX_WORLD)
from ..vocab.errors import ParameterError, ShadowlabError, closest, escape, show
from ..vocab.params import technique_names
from .document import Where, is_real, parse_json, parse_toml, read_regular_file

PRESET_DIR = Path(__file__).resolve().parent.parent / "presets"
# A technique file is a few hundred bytes; a tap list of MAX_TAPS taps is well below this.
MAX_TECHNIQUE_FILE_BYTES = 1 << 20

TOP_KEYS = ("name", "description", "source", "bias", "lookup", "light_pass", "pcss")
SOURCE_KEYS = ("engine", "repository", "file", "version", "url", "notes")
BIAS_KEYS = ("constant", "slope", "slope_form", "combine", "divide_by_w", "normal_offset", "normal_offset_units",
             "normal_offset_scale", "max")
LOOKUP_KEYS = ("compare", "address", "taps", "grid", "offsets", "count", "radius", "scale", "rotation")
LIGHT_PASS_KEYS = ("faces",)
PCSS_KEYS = ("light_size", "light_size_units", "search", "search_filter", "penumbra_offset", "blocker_falloff")


@dataclass(frozen=True)
class Pcss:
    """An engine's PCSS (the [pcss] table): blocker search at ``search`` (M, 2) unit offsets
    times ``light_size`` (texels, or a fraction of the map side with ``light_size_units``
    'map'), read by ``search_filter``; the filter taps scaled by (d - mean blocker depth +
    ``penumbra_offset`` / map side) x light size; ``blocker_falloff``: visibility moved
    towards lit by d - mean blocker depth."""

    light_size: float
    light_size_units: str
    search: np.ndarray
    search_filter: str
    penumbra_offset: float
    blocker_falloff: bool

    def describe(self) -> dict:
        return {"light_size": self.light_size, "light_size_units": self.light_size_units,
                "search": self.search.tolist(), "search_filter": self.search_filter,
                "penumbra_offset": self.penumbra_offset, "blocker_falloff": self.blocker_falloff}


@dataclass(frozen=True)
class EngineFilter:
    """One engine's shadow lookup (all fields checked; build with :func:`engine_filter`).

    Bias (receiver side, window depth): ``constant`` and ``slope`` combined by ``combine``
    ('sum': constant + slope term; 'max': max(slope term, constant)); the slope term is
    ``slope * (1 - n.l)`` or ``slope * tan(theta)`` (``slope_form``); the total is clamped to
    ``max_bias`` and, with ``divide_by_w``, divided by the receiver's clip-space w (its
    linear light depth, perspective lights). ``normal_offset``: along the geometric normal
    before the lookup, in ``normal_offset_units`` ('world', or 'texels': the map texel's world
    size at the receiver), times sin(theta) with ``normal_offset_scale`` 'sin_theta'.
    Lookup: ``compare`` (ENGINE_COMPARE_MODES), ``address`` (ENGINE_ADDRESS_MODES), ``taps``
    an (N, 3) float64 array of (du, dv, weight), texels (u along columns, v along rows down),
    relative to the receiver's map position; visibility = sum(w lit) / sum(w).
    ``rotation``: 'none', or 'interleaved_gradient_noise': each pixel turns the taps' (du, dv)
    by its own angle (:func:`ign_angle` of its window position), as Godot 4's soft shadows.
    ``caster_faces``: the faces the light pass draws (CASTER_FACES).
    """

    name: str
    compare: str = "nearest"
    address: str = "clamp"
    taps: np.ndarray = field(default_factory=lambda: np.array([[0.0, 0.0, 1.0]]))
    constant: float = 0.0
    slope: float = 0.0
    slope_form: str = "one_minus_ndotl"
    combine: str = "sum"
    divide_by_w: bool = False
    normal_offset: float = 0.0
    normal_offset_units: str = "world"
    normal_offset_scale: str = "none"
    max_bias: float = 1.0
    caster_faces: str = "both"
    rotation: str = "none"
    pcss: Pcss | None = None
    description: str = ""
    source: dict = field(default_factory=dict)
    path: str | None = None

    @property
    def hard(self) -> bool:
        """True for one nearest comparison (judged against the one-ray hard reference)."""
        return self.compare == "nearest" and len(self.taps) == 1 and self.pcss is None and \
            (self.rotation == "none" or not np.any(self.taps[:, :2]))

    def describe(self) -> dict:
        """The filter as a JSON-ready document (check.json, meta.json)."""
        return {"name": self.name, "path": self.path, "source": dict(self.source),
                "bias": {"constant": self.constant, "slope": self.slope, "slope_form": self.slope_form,
                         "combine": self.combine, "divide_by_w": self.divide_by_w,
                         "normal_offset": self.normal_offset, "normal_offset_units": self.normal_offset_units,
                         "normal_offset_scale": self.normal_offset_scale, "max": self.max_bias},
                "lookup": {"compare": self.compare, "address": self.address, "taps": "list",
                           "offsets": self.taps.tolist(), "rotation": self.rotation},
                "light_pass": {"faces": self.caster_faces},
                **({"pcss": self.pcss.describe()} if self.pcss is not None else {})}

    def __str__(self) -> str:
        return self.name


def _fail(where: Where, message: str):
    where.fail(message, cls=ParameterError)


def _keys(obj, allowed, where: Where) -> dict:
    if not isinstance(obj, dict):
        _fail(where, f"must be a table/object, got {type(obj).__name__}")
    for key in obj:
        if key not in allowed:
            _fail(where / key, f"unknown key {show(key)}{closest(key, allowed)}; allowed: {', '.join(allowed)}")
    return obj


def _choice(obj, key, choices, default, where: Where) -> str:
    value = obj.get(key, default)
    if not isinstance(value, str) or value not in choices:
        _fail(where / key, f"must be one of {', '.join(choices)}, got {show(value)}{closest(value, choices)}")
    return value


def _real(obj, key, default, lo, hi, where: Where) -> float:
    value = obj.get(key, default)
    if not is_real(value) or not (lo <= value <= hi):
        _fail(where / key, f"must be a finite number in [{lo:g}, {hi:g}], got {show(value)}")
    return float(value)


def _bool(obj, key, default, where: Where) -> bool:
    value = obj.get(key, default)
    if not isinstance(value, bool):
        _fail(where / key, f"must be true or false, got {show(value)}")
    return value


def _text(obj, key, where: Where, default="") -> str:
    value = obj.get(key, default)
    if not isinstance(value, str) or len(value) > 4096:
        _fail(where / key, f"must be a string (at most 4096 characters), got {show(value)}")
    return value


def grid_offsets(n: int) -> np.ndarray:
    """(n*n, 3) taps of an n x n grid: texel spacing 1, centred on the receiver, equal weights
    (even n: offsets at half texels). Rows of taps in order of v, then u."""
    steps = np.arange(n, dtype=np.float64) - (n - 1) / 2.0
    dv, du = np.meshgrid(steps, steps, indexing="ij")
    return np.stack([du.ravel(), dv.ravel(), np.ones(n * n)], axis=1)


def vogel_offsets(count: int, radius: float) -> np.ndarray:
    """(count, 3) taps of a Vogel disk of ``radius`` texels, equal weights: tap i at distance
    radius sqrt(i + 1/2) / sqrt(count) and angle 2.4 i radians (Godot 4's get_vogel_disk, in
    float32 as its C++ computes it; du = r cos, dv = r sin)."""
    i = np.arange(count, dtype=np.float32)
    r = np.sqrt(i + np.float32(0.5)) / np.sqrt(np.float32(count))
    theta = i * np.float32(2.4)
    kernel = np.stack([np.cos(theta) * r, np.sin(theta) * r], axis=1).astype(np.float64)
    return np.concatenate([kernel * radius, np.ones((count, 1))], axis=1)


def ign_angle(x, y):
    """Rotation angle (radians, float32 arithmetic) of the pixel whose window position
    (gl_FragCoord.xy, pixel centres at +0.5) is (x, y): 2 pi times the interleaved gradient
    noise fract(52.9829189 fract(0.06711056 x + 0.00583715 y)) (Jimenez 2014; Godot 4's
    quick_hash). Scalars or arrays."""
    x, y = np.float32(x), np.float32(y)
    dot = x * np.float32(0.06711056) + y * np.float32(0.00583715)
    inner = dot - np.floor(dot)
    outer = np.float32(52.9829189) * inner
    return (outer - np.floor(outer)) * np.float32(2.0 * math.pi)


def _taps(lookup, where: Where) -> np.ndarray:
    layout = _choice(lookup, "taps", ENGINE_TAP_LAYOUTS, "grid", where)
    scale = _real(lookup, "scale", 1.0, 0.0, MAX_TEXELS, where)
    for key, owner in (("grid", "grid"), ("offsets", "list"), ("count", "vogel"), ("radius", "vogel")):
        if key in lookup and layout != owner:
            _fail(where / key, f"is for taps = \"{owner}\" (this lookup has taps = \"{layout}\")")
    if layout == "vogel":
        n = lookup.get("count")
        if not isinstance(n, int) or isinstance(n, bool) or not 1 <= n <= MAX_TAPS:
            _fail(where / "count", f"must be an integer in [1, {MAX_TAPS}] (taps = \"vogel\"), got {show(n)}")
        taps = vogel_offsets(n, _real(lookup, "radius", 1.0, 0.0, MAX_TEXELS, where))
    elif layout == "grid":
        n = lookup.get("grid", 1)
        if not isinstance(n, int) or isinstance(n, bool) or not 1 <= n <= MAX_ENGINE_GRID:
            _fail(where / "grid", f"must be an integer in [1, {MAX_ENGINE_GRID}], got {show(n)}")
        taps = grid_offsets(n)
    else:
        offsets = lookup.get("offsets")
        if not isinstance(offsets, list) or not 1 <= len(offsets) <= MAX_TAPS:
            _fail(where / "offsets", f"must be a list of 1 to {MAX_TAPS} [du, dv, weight] taps, got {show(offsets)}")
        rows = []
        for i, tap in enumerate(offsets):
            ok = isinstance(tap, list) and len(tap) == 3 and all(is_real(x) for x in tap) and \
                all(abs(x) <= MAX_TEXELS for x in tap[:2]) and 0.0 <= tap[2] <= 1e6
            if not ok:
                _fail(where / "offsets" / i, f"must be [du, dv, weight]: offsets in texels within +-{MAX_TEXELS:g}, "
                      f"weight in [0, 1e6], got {show(tap)}")
            rows.append([float(x) for x in tap])
        taps = np.array(rows, dtype=np.float64)
        if not taps[:, 2].sum() > 0.0:
            _fail(where / "offsets", "the tap weights sum to 0: at least one weight must be > 0")
    taps[:, :2] *= scale
    return np.ascontiguousarray(taps)


def _pcss(doc, where: Where):
    if "pcss" not in doc:
        return None
    pc = _keys(doc["pcss"], PCSS_KEYS, where)
    units = _choice(pc, "light_size_units", ENGINE_LIGHT_SIZE_UNITS, "texels", where)
    size = _real(pc, "light_size", None, 0.0, 1.0 if units == "map" else MAX_TEXELS, where)
    search = pc.get("search")
    if not isinstance(search, list) or not 1 <= len(search) <= MAX_TAPS:
        _fail(where / "search", f"must be a list of 1 to {MAX_TAPS} [du, dv] offsets, got {show(search)}")
    for i, tap in enumerate(search):
        if not (isinstance(tap, list) and len(tap) == 2 and all(is_real(x) and abs(x) <= 16.0 for x in tap)):
            _fail(where / "search" / i, f"must be [du, dv] (units of the light size, within +-16), got {show(tap)}")
    return Pcss(size, units, np.array(search, dtype=np.float64).reshape(-1, 2),
                _choice(pc, "search_filter", ENGINE_SEARCH_FILTERS, "nearest", where),
                _real(pc, "penumbra_offset", 0.0, 0.0, MAX_TEXELS, where), _bool(pc, "blocker_falloff", False, where))


def engine_filter(doc, source=None) -> EngineFilter:
    """Check a parsed technique document (a dict) and build its :class:`EngineFilter`;
    ``source`` (the file) names it in errors."""
    where = Where(source or "technique file")
    _keys(doc, TOP_KEYS, where)
    name = doc.get("name")
    if not isinstance(name, str) or not name.strip() or len(name) > 200:
        _fail(where / "name", f"must be a non-empty string (at most 200 characters), got {show(name)}")
    if name in technique_names():
        _fail(where / "name", f"'{escape(name)}' is one of shadowlab's own techniques: give the engine filter another name")
    src = _keys(doc.get("source", {}), SOURCE_KEYS, where / "source")
    src = {k: _text(src, k, where / "source") for k in src}
    bias = _keys(doc.get("bias", {}), BIAS_KEYS, where / "bias")
    lookup = _keys(doc.get("lookup", {}), LOOKUP_KEYS, where / "lookup")
    light_pass = _keys(doc.get("light_pass", {}), LIGHT_PASS_KEYS, where / "light_pass")
    wb, wl = where / "bias", where / "lookup"
    return EngineFilter(
        name=name, description=_text(doc, "description", where), source=src, path=source,
        constant=_real(bias, "constant", 0.0, -1.0, 1.0, wb), slope=_real(bias, "slope", 0.0, 0.0, 1.0, wb),
        slope_form=_choice(bias, "slope_form", ENGINE_SLOPE_FORMS, "one_minus_ndotl", wb),
        combine=_choice(bias, "combine", ENGINE_BIAS_COMBINES, "sum", wb),
        divide_by_w=_bool(bias, "divide_by_w", False, wb),
        normal_offset=_real(bias, "normal_offset", 0.0, 0.0, MAX_WORLD, wb),
        normal_offset_units=_choice(bias, "normal_offset_units", ENGINE_OFFSET_UNITS, "world", wb),
        normal_offset_scale=_choice(bias, "normal_offset_scale", ENGINE_OFFSET_SCALES, "none", wb),
        max_bias=_real(bias, "max", 1.0, -1.0, 1.0, wb),
        compare=_choice(lookup, "compare", ENGINE_COMPARE_MODES, "nearest", wl),
        address=_choice(lookup, "address", ENGINE_ADDRESS_MODES, "clamp", wl),
        taps=_taps(lookup, wl), rotation=_choice(lookup, "rotation", ENGINE_ROTATIONS, "none", wl),
        pcss=_pcss(doc, where / "pcss"),
        caster_faces=_choice(light_pass, "faces", CASTER_FACES, "both", where / "light_pass"))


def load_technique_file(path) -> EngineFilter:
    """Read and check a technique file (``.toml`` or ``.json``)."""
    text_path = str(path)
    suffix = Path(text_path).suffix.lower()
    if suffix not in (".toml", ".json"):
        raise ParameterError(escape(f"{text_path}: a technique file must be .toml or .json"))
    try:
        data = read_regular_file(text_path, "technique file", limit=MAX_TECHNIQUE_FILE_BYTES, cls=ParameterError)
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise ParameterError(escape(f"{text_path}: a technique file must be UTF-8 text")) from None
    try:
        doc = parse_toml(text, text_path) if suffix == ".toml" else parse_json(text, text_path)
    except ShadowlabError as exc:  # the document readers raise SceneError: here it is a parameter file
        raise ParameterError(str(exc)) from None
    return engine_filter(doc, text_path)


def preset_names() -> tuple:
    """Names of the shipped presets (the files shadowlab/presets/NAME.toml), sorted."""
    return tuple(sorted(p.stem for p in PRESET_DIR.glob("*.toml")))


def load_preset(name: str) -> EngineFilter:
    """The shipped preset ``name`` (e.g. 'three-pcf'); ParameterError naming the choices."""
    names = preset_names()
    if not isinstance(name, str) or name not in names:
        raise ParameterError(f"unknown technique {show(name)}{closest(name, technique_names() + names)}; "
                             f"techniques: {', '.join(technique_names())}; engine presets: {', '.join(names)}")
    flt = load_technique_file(PRESET_DIR / f"{name}.toml")
    return flt


def as_engine_filter(technique):
    """The EngineFilter a technique argument means, or None for one of shadowlab's own
    techniques: an EngineFilter, a preset name, or a technique document (dict)."""
    if isinstance(technique, EngineFilter):
        return technique
    if isinstance(technique, dict):
        return engine_filter(technique)
    if isinstance(technique, str) and technique not in technique_names():
        return load_preset(technique)
    return None


# The "more bias" candidate of an engine filter without any bias: a typical constant (window depth).
CANDIDATE_CONSTANT_BIAS = 1e-3


def engine_bias_candidates(flt: EngineFilter, scale: float):
    """(cause name, filter, parameters {}) of ``flt`` with its bias removed (if it has one) and
    with ``scale`` times its bias (or CANDIDATE_CONSTANT_BIAS without one): the likely-cause
    candidates of a check against an engine filter."""
    if flt.constant > 0 or flt.slope > 0 or flt.normal_offset > 0:
        yield "bias_too_small", replace(flt, constant=0.0, slope=0.0, normal_offset=0.0), {}
    if flt.constant > 0 or flt.slope > 0:
        bigger = replace(flt, constant=min(flt.constant * scale, 1.0), slope=min(flt.slope * scale, 1.0),
                         max_bias=min(max(flt.max_bias * scale, flt.max_bias), 1.0))
    else:
        bigger = replace(flt, constant=CANDIDATE_CONSTANT_BIAS, max_bias=max(flt.max_bias, CANDIDATE_CONSTANT_BIAS))
    yield "bias_too_large", bigger, {}


def technique_label(technique) -> str:
    """The name to print and record for a technique argument."""
    return technique.name if isinstance(technique, EngineFilter) else str(technique)


def is_finite_filter(flt: EngineFilter) -> bool:
    """Sanity of a filter built by hand (dataclasses.replace): its numbers are finite."""
    return all(math.isfinite(x) for x in (flt.constant, flt.slope, flt.normal_offset, flt.max_bias)) and \
        bool(np.all(np.isfinite(flt.taps)))
