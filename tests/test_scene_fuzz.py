"""Property tests: random shapes, dtypes, layouts and values for every public API function.

visibility, shade, interpolate, rasterize and the render passes (from random scene
documents) must either raise a ShadowlabError or return a correct result (the documented
shape and dtype, values in range): never another exception, never NaN. The slow test runs this
file again in a fresh interpreter with NUMBA_BOUNDSCHECK=1, a fresh NUMBA_CACHE_DIR and every
kernel compiled serially (Numba does not bounds-check inside a parallel ``prange`` loop), so
an out-of-bounds index in any kernel is an IndexError, which fails these tests.

SHADOWLAB_FUZZ_EXAMPLES sets the examples per test (default 40).
"""
from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import warnings
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import shadowlab as sl
from shadowlab.core.interpolation import interpolate
from shadowlab.vocab.errors import ShadowlabError

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = int(os.environ.get("SHADOWLAB_FUZZ_EXAMPLES", "40"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, derandomize=bool(os.environ.get("CI")),
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

LIGHTS = {
    "spot": {"type": "spot", "position": [2, 4, 1], "target": [0, 0, 0], "resolution": 16, "size": 0.3},
    "directional": {"type": "directional", "position": [2, 4, 1], "target": [0, 0, 0], "resolution": 16,
                    "half_extent": 3, "angular_size_deg": 2},
    "point": {"type": "point", "position": [0.5, 2.5, 0.5], "resolution": 8, "size": 0.2},
}
BASE = {"camera": {"eye": [3, 2, 3], "target": [0, 0, 0], "width": 12, "height": 9},
        "light": LIGHTS["spot"],
        "meshes": [{"primitive": "plane", "size": 4}, {"primitive": "box", "extents": [1, 1, 1]}]}
SPECIAL = [0.0, -0.0, 0.5, 1.0, -1.0, 3.0, 1e-308, 1e12, 2e12, 1e308, -1e308, float("nan"), float("inf"),
           float("-inf")]
DTYPES = [np.float32, np.float64, np.int32, np.int64, np.uint8, np.bool_, np.complex64, object]


@lru_cache(maxsize=None)
def base(kind):
    """(scene, gb, sm) of BASE with the ``kind`` light."""
    scene = sl.scene_from_dict(dict(BASE, light=LIGHTS[kind]))
    return scene, sl.render_gbuffer(scene), sl.render_shadow_map(scene)


def tried(fn):
    """fn()'s result, or None when it raises a ShadowlabError (any other exception fails)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return fn()
    except ShadowlabError:
        return None


@st.composite
def junk_arrays(draw, shape):
    """An array like one of ``shape``: that shape or a perturbed one, any dtype, any layout."""
    how = draw(st.integers(0, 4))
    if how <= 1:
        new = tuple(shape)
    elif how == 2 and shape:
        axis = draw(st.integers(0, len(shape) - 1))
        new = tuple(n if i != axis else draw(st.integers(0, n + 2)) for i, n in enumerate(shape))
    else:
        new = tuple(draw(st.lists(st.integers(0, 5), max_size=4)))
    dtype = draw(st.sampled_from(DTYPES))
    size = int(np.prod(new)) if new else 1
    pool = draw(st.lists(st.sampled_from(SPECIAL), min_size=1, max_size=4))
    values = np.resize(np.array(pool, dtype=np.float64), size).reshape(new)
    if draw(st.booleans()):
        values = np.where(np.arange(size).reshape(new) % 3 == 0, values, 0.5)
    with np.errstate(invalid="ignore", over="ignore"):
        if dtype is object:
            a = np.empty(new, dtype=object)
            a[...] = draw(st.sampled_from(["x", None, 1.0]))
        else:
            a = values.astype(dtype) if np.dtype(dtype).kind in "fc" else \
                np.nan_to_num(values, nan=0, posinf=2, neginf=-1).clip(-3, 300).astype(dtype)
    layout = draw(st.integers(0, 2))
    if layout == 1 and a.ndim >= 2:
        a = np.asfortranarray(a)
    elif layout == 2 and a.ndim >= 1 and a.shape[0] > 0:
        a = np.repeat(a, 2, axis=0)[::2]
    return a


junk_scalars = st.one_of(st.sampled_from(SPECIAL), st.integers(-3, 3), st.just(10 ** 400), st.text(max_size=3),
                         st.none(), st.booleans(), st.lists(st.integers(0, 2), max_size=3))


@st.composite
def params_for(draw, technique):
    """A parameter dict of ``technique``: in-range values at and between the bounds, or junk."""
    spec = sl.TECHNIQUE_PARAMS.get(technique, {}) if isinstance(technique, str) else {}
    out = {}
    for key in draw(st.lists(st.sampled_from(sorted(spec) or ["x"]), max_size=3, unique=True)):
        p = spec.get(key)
        if p is None or draw(st.integers(0, 4)) == 0:
            out[key] = draw(junk_scalars)
        elif p.choices:
            out[key] = draw(st.sampled_from(p.choices))
        elif p.boolean:
            out[key] = draw(st.booleans())
        elif p.integer:
            hi = min(p.hi, p.lo + 6)
            out[key] = draw(st.integers(int(p.lo), int(hi)).filter(lambda n: not p.odd or n % 2 == 1))
        else:
            out[key] = draw(st.sampled_from([p.lo, p.hi, (p.lo + min(p.hi, 8.0)) / 2]))
            if p.lo_open and out[key] == p.lo:
                out[key] = p.hi
    return out


GB_FIELDS = ("position", "geometric_normal", "normal", "albedo", "mask")
SM_ARRAYS = ("depth", "second_depth", "linear_depth", "triangle_id", "light_view", "light_proj", "position",
             "triangle_mesh_id")
SM_SCALARS = ("light_type", "near", "far", "size", "angular_size_deg", "mesh_names", "mesh_watertight",
              "scene_digest")


def check_visibility(v, gb):
    assert isinstance(v, np.ndarray) and v.dtype == np.float32 and v.shape == gb.mask.shape
    assert np.all(np.isfinite(v)) and v.min() >= 0.0 and v.max() <= 1.0
    assert np.all(v[~np.asarray(gb.mask, dtype=bool)] == 1.0)


@FUZZ
@given(st.data())
def test_visibility_of_random_buffers(data):
    scene, gb, sm = base(data.draw(st.sampled_from(sorted(LIGHTS))))
    technique = data.draw(st.one_of(st.sampled_from(sl.technique_names()), st.sampled_from(["pcf5", 3, ["pcf"]])))
    params = data.draw(params_for(technique))
    gb_changes = {f: data.draw(junk_arrays(np.shape(getattr(gb, f))))
                  for f in data.draw(st.lists(st.sampled_from(GB_FIELDS), max_size=2, unique=True))}
    sm_changes = {f: data.draw(junk_arrays(np.shape(getattr(sm, f))))
                  for f in data.draw(st.lists(st.sampled_from(SM_ARRAYS), max_size=2, unique=True))}
    for f in data.draw(st.lists(st.sampled_from(SM_SCALARS), max_size=2, unique=True)):
        sm_changes[f] = data.draw(st.one_of(junk_scalars, st.sampled_from(["spot", "point", "directional"])))

    def run():
        return sl.visibility(dataclasses.replace(gb, **gb_changes), dataclasses.replace(sm, **sm_changes), technique,
                             **params)
    v = tried(run)
    if v is not None:
        check_visibility(v, dataclasses.replace(gb, **gb_changes))


@FUZZ
@given(st.data())
def test_shade_of_random_buffers(data):
    scene, gb, sm = base(data.draw(st.sampled_from(sorted(LIGHTS))))
    changes = {f: data.draw(junk_arrays(np.shape(getattr(gb, f))))
               for f in data.draw(st.lists(st.sampled_from(GB_FIELDS), max_size=2, unique=True))}
    vis = data.draw(st.one_of(junk_arrays(gb.mask.shape), st.just(np.ones(gb.mask.shape, np.float32))))
    ambient = data.draw(st.one_of(st.just(0.15), junk_scalars))
    g = tried(lambda: dataclasses.replace(gb, **changes))
    image = tried(lambda: sl.shade(scene, g, vis, ambient=ambient)) if g is not None else None
    if image is not None:
        assert image.dtype == np.float32 and image.shape == g.mask.shape + (3,)
        assert np.all(np.isfinite(image))


@FUZZ
@given(st.data())
def test_interpolate_of_random_arrays(data):
    scene, gb, sm = base("spot")
    args = [gb.triangle_id, scene.triangles(), scene.corner_normals(), gb.view_from_world, gb.clip_from_view]
    for i in data.draw(st.lists(st.integers(0, 4), max_size=2, unique=True)):
        args[i] = data.draw(junk_arrays(np.shape(args[i])))
    out = tried(lambda: interpolate(*args))
    if out is not None:
        for a in out:
            assert a.dtype == np.float32 and a.shape == np.shape(args[0]) + (3,) and np.all(np.isfinite(a))


sides = st.one_of(st.integers(1, 9), st.sampled_from([0, -1, 16385, 8.0, 8.5, float("inf"), float("nan"), "8",
                                                       None, True, 10 ** 400]))


@FUZZ
@given(st.data())
def test_rasterize_of_random_arrays(data):
    scene, gb, sm = base(data.draw(st.sampled_from(sorted(LIGHTS))))
    args = [scene.triangles(), gb.view_from_world, gb.clip_from_view]
    for i in data.draw(st.lists(st.integers(0, 2), max_size=2, unique=True)):
        args[i] = data.draw(junk_arrays(np.shape(args[i])))
    width, height = data.draw(sides), data.draw(sides)
    r = tried(lambda: sl.rasterize(*args, width, height))
    if r is not None:
        t = len(args[0])
        assert r.depth.shape == (int(height), int(width)) and r.depth.dtype == np.float32
        assert np.all((r.depth >= 0) & (r.depth <= 1)) and np.all((r.second_depth >= r.depth))
        assert np.all((r.triangle_id >= -1) & (r.triangle_id < t)) and not np.any(np.isnan(r.linear_depth))


# Keys of a scene document to give random values, and values to give them.
DOC_PATHS = [("camera", "eye"), ("camera", "width"), ("camera", "height"), ("camera", "fov_y_deg"),
             ("camera", "near"), ("camera", "far"), ("camera", "up"), ("light",), ("light", "position"),
             ("light", "far"), ("light", "resolution"), ("light", "size"), ("light", "type"),
             ("meshes", 0, "size"), ("meshes", 1, "extents"), ("meshes", 1, "transform"), ("meshes", 1, "albedo"),
             ("meshes", 1, "name"), ("meshes",), ("params",), ("camera", "\x1b[0m"), ("meshes", 1, "primitive")]
doc_values = st.one_of(
    junk_scalars, st.lists(st.sampled_from(SPECIAL + [10 ** 400, "1", True]), min_size=2, max_size=4),
    st.sampled_from([LIGHTS["point"], LIGHTS["directional"], [], {"pcf": {"radius": 1e300}}, {"pcss": {"seed": -1}},
                     [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0.5, 1]], {"scale": 1e200},
                     {"rotate_deg": [1e300, 0, 0]}, [{"primitive": "icosphere", "subdivisions": 9}], "icosphere",
                     [[[[[[0]]]]]]]))


def set_path(doc, path, value):
    """doc[path[0]][path[1]]... = value, where that place still exists (an earlier change may
    have replaced a table by a number)."""
    node = doc
    for depth, key in enumerate(path):
        ok = (isinstance(node, dict) and isinstance(key, str)) or \
            (isinstance(node, list) and isinstance(key, int) and key < len(node))
        if not ok:
            return
        if depth == len(path) - 1:
            node[key] = value
            return
        node = node[key] if isinstance(node, list) or key in node else {}


@FUZZ
@given(st.data())
def test_render_passes_of_random_documents(data):
    import copy

    doc = copy.deepcopy(BASE)
    for path in data.draw(st.lists(st.sampled_from(DOC_PATHS), min_size=1, max_size=3, unique=True)):
        set_path(doc, path, data.draw(doc_values))
    scene = tried(lambda: sl.scene_from_dict(doc))
    if scene is None:
        return
    cam, light = scene.camera, scene.light
    scene = dataclasses.replace(scene, camera=dataclasses.replace(cam, width=min(cam.width, 16),
                                                                  height=min(cam.height, 16)),
                                light=dataclasses.replace(light, resolution=min(light.resolution, 16)))
    sm, gb = sl.render_shadow_map(scene), sl.render_gbuffer(scene)
    assert np.all((sm.depth >= 0) & (sm.depth <= 1)) and np.all(np.isfinite(gb.position[gb.mask]))
    technique = data.draw(st.sampled_from(sl.technique_names()))
    v = tried(lambda: sl.visibility(gb, sm, technique, **data.draw(params_for(technique))))
    if v is not None:
        check_visibility(v, gb)
        image = sl.shade(scene, gb, v)
        assert np.all(np.isfinite(image))


# NUMBA_BOUNDSCHECK=1 and every kernel compiled serially (prange as range), then this file's tests.
BOUNDSCHECK_BOOTSTRAP = """
import sys
import numba

_njit = numba.njit


def njit(*args, **kwargs):
    kwargs.update(parallel=False, boundscheck=True)
    if len(args) == 1 and callable(args[0]):
        return _njit(**kwargs)(args[0])
    return _njit(*args, **kwargs)


numba.njit = njit
import pytest

sys.exit(pytest.main([sys.argv[1], "-q", "-m", "not slow", "-p", "no:cacheprovider", "-x"]))
"""


@pytest.mark.slow
def test_fuzz_under_numba_boundscheck(tmp_path):
    env = dict(os.environ, NUMBA_BOUNDSCHECK="1", NUMBA_CACHE_DIR=str(tmp_path / "numba-cache"),
               SHADOWLAB_FUZZ_EXAMPLES=os.environ.get("SHADOWLAB_FUZZ_BOUNDSCHECK_EXAMPLES", "40"))
    proc = subprocess.run([sys.executable, "-c", BOUNDSCHECK_BOOTSTRAP, __file__], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=3600)
    assert proc.returncode == 0, proc.stdout[-6000:] + proc.stderr[-3000:]
