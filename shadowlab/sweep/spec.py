"""The sweep SPEC: a TOML file of scenes, their variations and technique runs (docs/sweeps.md).

:func:`load_spec` reads and checks a SPEC file, :func:`spec_from_dict` a parsed document
(scene paths relative to ``base_dir``). Every key, type, range, technique and parameter is
checked here, before anything is rendered or written; a problem raises
:class:`~shadowlab.vocab.errors.ParameterError` naming the file and the key, e.g.
``sweep.toml: runs[1].grid.size: must be a non-empty list of values``.

The result is a frozen :class:`Spec`: the scene files, the image / reference settings, one
:class:`Orbit` and the value lists of the other variations, and each run's parameter
settings (grid points, then random samples, then the technique's defaults), already
expanded and checked.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..vocab.constants import MAX_SIDE
from ..vocab.errors import ParameterError, closest
from ..vocab.params import TECHNIQUE_PARAMS, check_params
from ..core.document import Where

try:  # Python 3.11+
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib

TOP_KEYS = ("name", "scenes", "image", "samples", "seed", "objective", "variations", "runs")
VARIATION_KEYS = ("orbit", "light_position", "light_size", "resolution")
ORBIT_KEYS = ("views", "elevation_deg", "azimuth_deg", "distance")
RUN_KEYS = ("technique", "grid", "random", "count", "seed", "log", "fixed", "default")
#: Soft-reference rays per pixel when the SPEC gives no ``samples`` (as ``shadowlab compare``).
DEFAULT_SAMPLES = 256
#: The objective of ``shadowlab tune`` when neither --objective nor the SPEC gives one.
DEFAULT_OBJECTIVE = "acne + leak"
#: A SPEC expanding to more cells than this is refused (a typo, not a study).
MAX_CELLS = 1_000_000
#: Largest random sample count of one run.
MAX_COUNT = 100_000


@dataclass(frozen=True)
class Orbit:
    """``views`` cameras around the scene camera's target (docs/sweeps.md, "orbit")."""

    views: int
    elevation_deg: tuple | None = None   # (lo, hi); None = the scene camera's elevation
    azimuth_deg: tuple | None = None     # (lo, hi); None = a full circle from the scene camera
    distance: float | None = None        # None = the scene camera's distance to its target


@dataclass(frozen=True)
class RunSpec:
    """One ``[[runs]]`` table: a technique and its parameter settings (override dicts, checked)."""

    technique: str
    settings: tuple
    where: str


@dataclass(frozen=True)
class Spec:
    """A checked SPEC. Scene paths are absolute; ``scene_labels`` are the paths as written."""

    source: str
    name: str
    scenes: tuple
    scene_labels: tuple
    image: tuple | None
    samples: int
    seed: int
    objective: str
    orbit: Orbit | None
    light_positions: tuple | None
    light_sizes: tuple | None
    resolutions: tuple | None
    runs: tuple
    text_digest: str

    @property
    def settings_count(self) -> int:
        return sum(len(r.settings) for r in self.runs)


def _fail(where, message):
    where.fail(message, ParameterError)


def _keys(obj, allowed, required, where):
    if not isinstance(obj, dict):
        _fail(where, f"must be a table, got {type(obj).__name__}")
    for key in obj:
        if key not in allowed:
            _fail(where / key, f"unknown key '{key}'{closest(key, allowed)}; allowed: {', '.join(allowed)}")
    for key in required:
        if key not in obj:
            _fail(where, f"missing required key '{key}'")


def _number(value, where, lo=None, hi=None, lo_open=False, hi_open=False, integer=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        _fail(where, f"must be a finite number, got {value!r}")
    if integer and not float(value).is_integer():
        _fail(where, f"must be an integer, got {value!r}")
    if lo is not None and (value < lo or (lo_open and value == lo)):
        _fail(where, f"must be {'>' if lo_open else '>='} {lo}, got {value!r}")
    if hi is not None and (value > hi or (hi_open and value == hi)):
        _fail(where, f"must be {'<' if hi_open else '<='} {hi}, got {value!r}")
    return int(value) if integer else float(value)


def _list(value, where, what="values"):
    if not isinstance(value, list) or not value:
        _fail(where, f"must be a non-empty list of {what}, got {value!r}")
    return value


def _range(value, where, **bounds):
    """A number (lo = hi) or a [lo, hi] pair, each checked with ``bounds``."""
    if isinstance(value, list):
        if len(value) != 2:
            _fail(where, f"must be a number or a [lo, hi] pair, got {value!r}")
        lo, hi = (_number(v, where, **bounds) for v in value)
        if lo > hi:
            _fail(where, f"lo must be <= hi, got {value!r}")
        return lo, hi
    v = _number(value, where, **bounds)
    return v, v


# ---------------------------------------------------------------------------------------
# Runs: grid points, random samples, defaults


def _check_setting(technique, setting, where):
    try:
        check_params(technique, setting)
    except ParameterError as exc:
        _fail(where, str(exc))


def _grid_points(technique, grid, where) -> list:
    if not isinstance(grid, dict) or not grid:
        _fail(where, "must be a non-empty table of parameter = [values]")
    axes = []
    for key, values in grid.items():
        w = where / key
        _list(values, w)
        for v in values:
            _check_setting(technique, {key: v}, w)
        axes.append([(key, v) for v in values])
    return [dict(point) for point in itertools.product(*axes)]


def _random_points(technique, run, where) -> list:
    table = run["random"]
    if not isinstance(table, dict) or not table:
        _fail(where / "random", "must be a non-empty table of parameter = [lo, hi] (numbers) or [choices]")
    if "count" not in run:
        _fail(where, "'random' needs 'count', the number of samples")
    count = _number(run["count"], where / "count", lo=1, hi=MAX_COUNT, integer=True)
    seed = _number(run.get("seed", 0), where / "seed", lo=0, hi=2**63 - 1, integer=True)
    log = run.get("log", [])
    if not isinstance(log, list) or any(k not in table for k in log):
        _fail(where / "log", f"must be a list of parameters of 'random', got {log!r}")
    spec = TECHNIQUE_PARAMS[technique]
    draws = []
    for key, values in table.items():
        w = where / "random" / key
        if key not in spec:
            _check_setting(technique, {key: None}, w)  # names the unknown parameter
        p = spec[key]
        _list(values, w, "values (a [lo, hi] range or choices)")
        for v in values:
            _check_setting(technique, {key: v}, w)
        numeric = p.choices is None and not p.boolean
        if numeric:
            if len(values) != 2:
                _fail(w, f"a numeric parameter takes a [lo, hi] range, got {values!r}")
            lo, hi = (float(check_params(technique, {key: v})[key]) for v in values)
            if lo > hi:
                _fail(w, f"lo must be <= hi, got {values!r}")
            if key in log and lo <= 0:
                _fail(w, f"a log-uniform range needs lo > 0, got {values!r}")
            if p.integer:
                first, last = math.ceil(lo), math.floor(hi)
                step = 2 if p.odd else 1
                if p.odd:
                    first, last = first + (first % 2 == 0), last - (last % 2 == 0)
                if first > last:
                    _fail(w, f"no {'odd ' if p.odd else ''}integer in {values!r}")
                draws.append((key, "integers", (first, (last - first) // step + 1, step)))
            else:
                draws.append((key, "log" if key in log else "uniform", (lo, hi)))
        else:
            if key in log:
                _fail(where / "log", f"'{key}' is not numeric")
            draws.append((key, "choice", list(values)))
    rng = np.random.Generator(np.random.PCG64(seed))
    points = []
    for _ in range(count):
        point = {}
        for key, kind, arg in draws:
            if kind == "choice":
                point[key] = arg[int(rng.integers(len(arg)))]
            elif kind == "integers":
                first, count, step = arg
                point[key] = first + step * int(rng.integers(count))
            elif kind == "log":
                point[key] = float(math.exp(rng.uniform(math.log(arg[0]), math.log(arg[1]))))
            else:
                point[key] = float(rng.uniform(arg[0], arg[1]))
        points.append(point)
    return points


def _run(obj, where) -> RunSpec:
    _keys(obj, RUN_KEYS, ("technique",), where)
    technique = obj["technique"]
    if technique not in TECHNIQUE_PARAMS:
        _fail(where / "technique", f"unknown technique {technique!r}{closest(technique, TECHNIQUE_PARAMS)}; "
                                   f"choose one of {', '.join(TECHNIQUE_PARAMS)}")
    for key in ("count", "seed", "log"):
        if key in obj and "random" not in obj:
            _fail(where / key, "applies to 'random' only")
    fixed = obj.get("fixed", {})
    if not isinstance(fixed, dict):
        _fail(where / "fixed", "must be a table of parameter = value")
    _check_setting(technique, fixed, where / "fixed")
    for key in fixed:
        if key in obj.get("grid", {}) or key in obj.get("random", {}):
            _fail(where / "fixed" / key, "is also swept in 'grid' or 'random'")
    grid = _grid_points(technique, obj["grid"], where / "grid") if "grid" in obj else [{}]
    rand = _random_points(technique, obj, where) if "random" in obj else [{}]
    both = set(obj.get("grid", {})) & set(obj.get("random", {}))
    if both:
        _fail(where, f"parameter '{sorted(both)[0]}' is in both 'grid' and 'random'")
    settings = [{**fixed, **g, **r} for g in grid for r in rand]
    for s in settings:
        _check_setting(technique, s, where)
    default = obj.get("default", True)
    if not isinstance(default, bool):
        _fail(where / "default", f"must be true or false, got {default!r}")
    if default and {} not in settings:
        settings.append({})
    unique = list({json.dumps(s, sort_keys=True): s for s in settings}.values())
    return RunSpec(technique, tuple(unique), str(where))


# ---------------------------------------------------------------------------------------
# Variations


def _orbit(obj, where) -> Orbit:
    _keys(obj, ORBIT_KEYS, ("views",), where)
    views = _number(obj["views"], where / "views", lo=1, hi=100_000, integer=True)
    el = _range(obj["elevation_deg"], where / "elevation_deg", lo=-90, hi=90, lo_open=True, hi_open=True) \
        if "elevation_deg" in obj else None
    az = _range(obj["azimuth_deg"], where / "azimuth_deg", lo=-720, hi=720) if "azimuth_deg" in obj else None
    if az is not None and az[1] - az[0] > 360:
        _fail(where / "azimuth_deg", f"spans more than 360 degrees: {list(az)}")
    dist = _number(obj["distance"], where / "distance", lo=0, lo_open=True) if "distance" in obj else None
    return Orbit(views, el, az, dist)


def _variations(obj, where):
    _keys(obj, VARIATION_KEYS, (), where)
    orbit = _orbit(obj["orbit"], where / "orbit") if "orbit" in obj else None
    positions = sizes = resolutions = None
    if "light_position" in obj:
        w = where / "light_position"
        positions = []
        for i, p in enumerate(_list(obj["light_position"], w, "[x, y, z] positions")):
            if not isinstance(p, list) or len(p) != 3:
                _fail(w / i, f"must be a list of 3 numbers, got {p!r}")
            positions.append(tuple(_number(v, w / i) for v in p))
        positions = tuple(dict.fromkeys(positions))
    if "light_size" in obj:
        w = where / "light_size"
        sizes = tuple(dict.fromkeys(_number(v, w, lo=0) for v in _list(obj["light_size"], w, "sizes")))
    if "resolution" in obj:
        w = where / "resolution"
        resolutions = tuple(dict.fromkeys(_number(v, w, lo=1, hi=MAX_SIDE, integer=True)
                                          for v in _list(obj["resolution"], w, "shadow-map sides")))
    return orbit, positions, sizes, resolutions


# ---------------------------------------------------------------------------------------
# The document


def spec_from_dict(data, source: str | None = None, base_dir=None) -> Spec:
    """Check a parsed SPEC document; scene paths are relative to ``base_dir`` (default: cwd)."""
    where = Where(source or "SPEC")
    _keys(data, TOP_KEYS, ("scenes", "runs"), where)
    base = Path(base_dir) if base_dir is not None else Path.cwd()
    labels = _list(data["scenes"], where / "scenes", "scene files")
    scenes = []
    for i, label in enumerate(labels):
        if not isinstance(label, str):
            _fail(where / "scenes" / i, f"must be a file name, got {label!r}")
        path = Path(label) if Path(label).is_absolute() else base / label
        if not path.is_file():
            _fail(where / "scenes" / i, f"scene file not found: {path}")
        scenes.append(path.resolve())
    if len(set(scenes)) != len(scenes):
        _fail(where / "scenes", "lists a scene twice")
    image = None
    if "image" in data:
        w = where / "image"
        if not isinstance(data["image"], list) or len(data["image"]) != 2:
            _fail(w, f"must be [width, height], got {data['image']!r}")
        image = tuple(_number(v, w, lo=1, hi=MAX_SIDE, integer=True) for v in data["image"])
    samples = _number(data.get("samples", DEFAULT_SAMPLES), where / "samples", lo=1, hi=1 << 20, integer=True)
    seed = _number(data.get("seed", 0), where / "seed", lo=0, hi=2**63 - 1, integer=True)
    name = data.get("name", Path(source).stem if source else "sweep")
    if not isinstance(name, str):
        _fail(where / "name", f"must be a string, got {name!r}")
    objective = data.get("objective", DEFAULT_OBJECTIVE)
    if not isinstance(objective, str) or not objective.strip():
        _fail(where / "objective", f"must be an expression of metric columns, got {objective!r}")
    variations = _variations(data.get("variations", {}), where / "variations")
    runs_obj = data["runs"]
    if not isinstance(runs_obj, list) or not runs_obj:
        _fail(where / "runs", "must be a non-empty list of [[runs]] tables")
    runs = tuple(_run(r, where / "runs" / i) for i, r in enumerate(runs_obj))
    text = json.dumps(data, sort_keys=True, default=str)
    spec = Spec(source=source or "SPEC", name=name, scenes=tuple(scenes), scene_labels=tuple(labels), image=image,
                samples=samples, seed=seed, objective=objective, orbit=variations[0], light_positions=variations[1],
                light_sizes=variations[2], resolutions=variations[3], runs=runs,
                text_digest=hashlib.sha256(text.encode()).hexdigest())
    groups = len(scenes) * (spec.orbit.views if spec.orbit else 1) * len(spec.light_positions or (0,)) \
        * len(spec.light_sizes or (0,)) * len(spec.resolutions or (0,))
    if groups * spec.settings_count > MAX_CELLS:
        _fail(where, f"expands to {groups * spec.settings_count:,} cells, more than {MAX_CELLS:,}")
    return spec


def load_spec(path) -> Spec:
    """Read and check a SPEC file (TOML); scene paths in it are relative to its folder."""
    path = Path(path)
    if not path.is_file():
        raise ParameterError(f"{path}: SPEC file not found")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ParameterError(f"{path}: cannot read SPEC file: {exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{path}: invalid TOML: {exc}") from None
    return spec_from_dict(data, source=str(path), base_dir=path.parent)
