"""shadowlab.core.meshops against trimesh itself: the primitives, welded vertex normals and
the watertight test must be trimesh's to the bit (scenes built before the port keep their
digests, tests/test_golden.py), and `shadowlab demo` must not import trimesh."""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from shadowlab.core import meshops


def _same(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def _trimesh_normals(vertices, faces):
    """What shadowlab.core.meshes.build_mesh computed with trimesh before the port."""
    welded = trimesh.Trimesh(vertices, faces, process=True)
    normals = np.asarray(welded.vertex_normals, dtype=np.float64)
    _, index = cKDTree(np.asarray(welded.vertices)).query(vertices)
    return normals[index], bool(welded.is_watertight)


@pytest.mark.parametrize("extents", [[1.0, 1.0, 1.0], [1.2, 1.6, 1.2], [0.3, 2.4, 0.3], [1e-3, 5.0, 7.25]])
def test_box_is_trimesh_box(extents):
    ref = trimesh.creation.box(extents=np.asarray(extents))
    vertices, faces = meshops.box(np.asarray(extents))
    assert _same(np.asarray(ref.vertices, dtype=np.float64), vertices)
    assert _same(np.asarray(ref.faces, dtype=np.int64), faces)


@pytest.mark.parametrize("subdivisions", range(6))
@pytest.mark.parametrize("radius", [1.0, 0.8, 3.7, 1e-4])
def test_icosphere_is_trimesh_icosphere(subdivisions, radius):
    ref = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    vertices, faces = meshops.icosphere(subdivisions, radius)
    assert _same(np.asarray(ref.vertices, dtype=np.float64), vertices)
    assert _same(np.asarray(ref.faces, dtype=np.int64), faces)


def _cases():
    rng = np.random.default_rng(1)
    out = []
    for s in (1, 3):
        v, f = meshops.icosphere(s, 1.3)
        soup = v[f].reshape(-1, 3)
        corners = np.arange(len(soup)).reshape(-1, 3)
        out += [("sphere", v, f), ("soup", soup, corners),  # seams at every vertex
                ("near duplicates", soup + rng.normal(scale=3e-9, size=soup.shape), corners),
                ("unused vertices", np.vstack([v, rng.random((5, 3))]), f), ("open", v, f[: len(f) // 2])]
    bv, bf = meshops.box([1.0, 2.0, 3.0])
    out.append(("box soup", bv[bf].reshape(-1, 3), np.arange(36).reshape(-1, 3)))
    thin = np.array([[0, 0, 0], [1, 0, 0], [2, 1e-9, 0], [0, 1, 0], [1, 1, 1]], dtype=np.float64)
    out.append(("thin", thin, np.array([[0, 1, 2], [0, 1, 3], [1, 3, 4]])))
    out.append(("negative zero", np.array([[0.0, 0, 0], [-0.0, 0, 0], [1, 0, 0], [0, 1, 0]]),
                np.array([[0, 2, 3], [1, 3, 2]])))
    for k in range(12):
        n = int(rng.integers(4, 200))
        v = rng.normal(size=(n, 3)) * rng.choice([1e-3, 1.0, 1e3])
        f = rng.integers(0, n, size=(int(rng.integers(1, 300)), 3))
        f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
        if len(f):
            out.append((f"random {k}", v, f))
    return out


@pytest.mark.parametrize("name, vertices, faces", _cases(), ids=[c[0] for c in _cases()])
def test_welded_normals_and_watertight_are_trimesh_s(name, vertices, faces):
    ref_normals, ref_watertight = _trimesh_normals(vertices, faces)
    normals, watertight = meshops.welded_normals(vertices, faces)
    assert _same(ref_normals, normals)
    assert watertight == ref_watertight


def test_watertight_means_every_edge_twice():
    v, f = meshops.icosphere(2, 1.0)
    assert meshops.is_watertight(f) and not meshops.is_watertight(f[1:])
    assert not meshops.is_watertight(np.vstack([f, f[:1]]))  # an edge used three times


HEAVY = ("trimesh", "scipy.spatial", "scipy.sparse", "embreex", "matplotlib", "pandas", "dask", "moderngl")


def _heavy_imported(code: str, *args, env=None) -> list:
    """The HEAVY modules that ``code`` (run in a fresh interpreter) leaves in sys.modules."""
    probe = code + f"; print(sorted(m for m in {HEAVY!r} if m in sys.modules))"
    proc = subprocess.run([sys.executable, "-c", probe, *args], capture_output=True, text=True, env=env, timeout=1200)
    assert proc.returncode == 0, proc.stderr
    return eval(proc.stdout.strip().splitlines()[-1])


def test_the_cli_and_the_demo_scene_import_no_optional_library():
    assert _heavy_imported("import sys, shadowlab.cli; from shadowlab.demo import demo_scene; demo_scene()") == []


@pytest.mark.slow
def test_the_demo_imports_no_optional_library(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=os.environ.get("NUMBA_CACHE_DIR", str(tmp_path / "cache")))
    code = "import sys; from shadowlab.cli import main; main(['demo', '--out', sys.argv[1]])"
    assert _heavy_imported(code, str(tmp_path / "out"), env=env) == []
