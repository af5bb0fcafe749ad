"""The camera pass's interpolation (shadowlab.core.interpolation) against tests/naive.py's
whole-array NumPy formula: bit for bit, over long runs of one triangle (the vector loop's
body), short runs (its scalar remainder), background, degenerate and back-facing triangles,
and the first non-finite pixel of a row, mid-run."""
from __future__ import annotations

import numba
import numpy as np
import pytest

from naive import naive_interpolate
from shadowlab.core import interpolation
from shadowlab.core.buffers import checked_soup, render_gbuffer
from shadowlab.core.interpolation import (LONG_RUN, Attributes, PixelCentres, Triangles, interpolate,
                                          interpolate_attributes)
from shadowlab.core.parallel import run_items
from shadowlab.core.raster import rasterize
from shadowlab.core.scene import Camera, scene_from_dict
from shadowlab.demo import demo_scene, demo_scene_dict
from shadowlab.vocab.errors import ParameterError


def run_lengths(tid):
    """Lengths of the runs of one covered triangle id along the rows of ``tid``."""
    lengths = []
    for row in tid:
        change = np.flatnonzero(np.diff(row)) + 1
        starts = np.concatenate([[0], change])
        ends = np.concatenate([change, [row.size]])
        lengths += [e - s for s, e in zip(starts, ends) if row[s] >= 0]
    return np.array(lengths)


def assert_same_bits(actual, expected):
    for a, e in zip(actual, expected):
        assert a.shape == e.shape and a.dtype == e.dtype
        assert np.array_equal(a.view(np.uint8), e.view(np.uint8))


def fine_mesh_scene():
    """The demo with a finely tessellated sphere far away: runs of 1-3 pixels beside the floor's
    long ones."""
    doc = demo_scene_dict(width=320, height=180, resolution=256)
    doc["meshes"].append({"name": "far", "primitive": "icosphere", "radius": 1.5, "subdivisions": 6,
                          "transform": {"translate": [-6.0, 1.5, -9.0]}})
    return scene_from_dict(doc, source="<fine>")


@pytest.mark.parametrize("make", [lambda: demo_scene(width=256, height=144, resolution=256), fine_mesh_scene],
                         ids=["demo", "fine-mesh"])
@pytest.mark.parametrize("threads", [1, 2])
def test_camera_pass_matches_the_naive_formula(make, threads):
    scene = make()
    cam = scene.camera
    old = numba.get_num_threads()
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    try:
        gb = render_gbuffer(scene)
    finally:
        numba.set_num_threads(old)
    lengths = run_lengths(gb.triangle_id)
    assert (lengths >= LONG_RUN).any() and (lengths < LONG_RUN).any()  # vector body and remainder ran
    expected, bad = naive_interpolate(gb.triangle_id, scene.triangles(), scene.corner_normals(),
                                      cam.view_from_world, cam.clip_from_view, scene.triangle_mesh_id(),
                                      scene.albedos())
    assert (bad < 0).all()
    assert_same_bits((gb.position, gb.normal, gb.geometric_normal, gb.mask, gb.mesh_id, gb.albedo), expected)


def test_arbitrary_ids_degenerate_and_back_facing_triangles():
    """Ids need not come from the rasterizer: any id gives its triangle's plane extrapolated to
    the pixel. Rows of every run length 1..3 LONG_RUN, background runs between, a triangle with
    three equal corners (barycentric total 0: thirds), zero corner normals (the face normal
    stands in) and triangles facing away from the eye (both normals flipped)."""
    rng = np.random.default_rng(7)
    cam = Camera(eye=(0.0, 0.0, 0.0), target=(0.0, 0.0, -1.0), up=(0.0, 1.0, 0.0), fov_y_deg=60, width=97,
                 height=40, near=0.1, far=100.0)
    tris = rng.uniform(-3.0, 3.0, (12, 3, 3)) + np.array([0.0, 0.0, -6.0])
    tris[3] = tris[3, 0]  # one point: every b_i is 0
    normals = rng.normal(size=(12, 3, 3))
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    normals[5] = 0.0
    tid = np.full((cam.height, cam.width), -1, dtype=np.int32)
    for row in range(cam.height):
        col = 0
        while col < cam.width:
            n = int(rng.integers(1, 3 * LONG_RUN + 1))
            tid[row, col:col + n] = rng.integers(-1, 12)
            col += n
    mesh_of, albedos = np.arange(12, dtype=np.int32) % 3, rng.uniform(0, 1, (3, 3)).astype(np.float32)
    got = interpolate_attributes(tid, tris, normals, cam.view_from_world, cam.clip_from_view, (mesh_of, albedos))
    expected, bad = naive_interpolate(tid, tris, normals, cam.view_from_world, cam.clip_from_view, mesh_of, albedos)
    assert (bad < 0).all()
    assert_same_bits(got, expected)
    lengths = run_lengths(tid)
    assert (lengths >= LONG_RUN).any() and (lengths < LONG_RUN).any()
    covered = tid >= 0
    face = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])[tid[covered]]
    turned = (face * got[2][covered]).sum(axis=-1)
    assert (turned < 0).any() and (turned > 0).any()  # both orientations were stored
    assert np.allclose(got[0][tid == 3], tris[3, 0].astype(np.float32))
    assert np.array_equal(got[1][tid == 5], got[2][tid == 5])


def test_albedo_rows_match_the_naive_formula():
    rng = np.random.default_rng(3)
    cam = Camera(eye=(0.0, 0.0, 0.0), target=(0.0, 0.0, -1.0), up=(0.0, 1.0, 0.0), fov_y_deg=60, width=50,
                 height=6, near=0.1, far=100.0)
    tris = rng.uniform(-1.0, 1.0, (4, 3, 3)) + np.array([0.0, 0.0, -4.0])
    normals = np.tile([0.0, 0.0, 1.0], (4, 3, 1))
    tid = np.repeat(np.array([[-1] * 3 + [0] * 20 + [1] * 2 + [-1] * 10 + [2] * 15]), 6, axis=0).astype(np.int32)
    albedos = rng.uniform(0, 1, (2, 3)).astype(np.float32)
    mesh_of = np.array([1, 0, 1, 0], dtype=np.int32)
    got = interpolate_attributes(tid, tris, normals, cam.view_from_world, cam.clip_from_view, (mesh_of, albedos))
    expected, _ = naive_interpolate(tid, tris, normals, cam.view_from_world, cam.clip_from_view, mesh_of, albedos)
    assert_same_bits(got, expected)


def test_the_first_non_finite_pixel_of_a_row_is_found_in_long_and_short_runs():
    """The kernel alone (interpolate's checks refuse such coordinates first): a wall beyond
    float32's range whose points overflow near the image's centre column, over a whole row (a
    long run: the overflow is found mid-run), over a short run of another row, and absent from
    the middle row."""
    cam = Camera(eye=(0.0, 0.0, 0.0), target=(0.0, 0.0, -1.0), up=(0.0, 1.0, 0.0), fov_y_deg=60, width=40,
                 height=3, near=0.1, far=100.0)
    tris = np.array([[[-1.0, -1.0, -2.0], [1.0, -1.0, -2.0], [0.0, 1.0, -2.0]],
                     [[1e38, -1e38, -1e38], [1e38, -1e38, -3e38], [1e38, 1e38, -2e38]]])
    normals = np.tile([0.0, 0.0, 1.0], (2, 3, 1))
    tid = np.zeros((3, 40), dtype=np.int32)
    tid[0] = 1
    tid[2, 17:22] = 1
    m = cam.clip_from_view @ cam.view_from_world
    x_ndcs = 2.0 * (np.arange(40, dtype=np.float64) + 0.5) / 40 - 1.0
    flat = [np.empty(3 * 40 * 3, dtype=np.float32) for _ in range(3)]
    bad = np.empty(3, dtype=np.int64)
    out = Attributes(*flat, np.empty(0, np.bool_), np.empty(0, np.int32), np.empty(0, np.float32), bad)
    run_items(interpolation._interpolate_kernel, 3, tid, Triangles(tris, normals, np.empty(0, np.int32),
                                                                   np.empty((0, 3), np.float32)),
              PixelCentres(m, np.linalg.inv(cam.view_from_world)[:3, 3].copy(), x_ndcs, 3), out)
    _, expected = naive_interpolate(tid, tris, normals, cam.view_from_world, cam.clip_from_view)
    assert 17 < expected[0] < 22 and expected[1] == -1 and expected[2] == expected[0]
    assert list(bad) == list(expected)
    with pytest.raises(ParameterError, match="beyond"):  # interpolate itself refuses the wall
        interpolate(tid, tris, normals, cam.view_from_world, cam.clip_from_view)


def test_interpolate_is_the_camera_pass_without_materials():
    scene = demo_scene(width=128, height=72, resolution=128)
    cam = scene.camera
    r = rasterize(scene.triangles(), cam.view_from_world, cam.clip_from_view, cam.width, cam.height)
    plain = interpolate(r.triangle_id, scene.triangles(), scene.corner_normals(), cam.view_from_world,
                        cam.clip_from_view)
    fused = interpolate_attributes(r.triangle_id, scene.triangles(), scene.corner_normals(), cam.view_from_world,
                                   cam.clip_from_view, (scene.triangle_mesh_id(), scene.albedos()),
                                   checked_soup(scene))
    assert_same_bits(plain, fused[:3])


def test_bad_ids_are_refused():
    scene = demo_scene(width=32, height=16, resolution=64)
    cam = scene.camera
    with pytest.raises(ParameterError, match="index into the"):
        interpolate(np.full((16, 32), len(scene.triangles()), np.int32), scene.triangles(), scene.corner_normals(),
                    cam.view_from_world, cam.clip_from_view)
