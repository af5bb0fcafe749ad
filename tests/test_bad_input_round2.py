"""Bad input, round two (issue 14): one line naming the problem, exit status 2, nothing written.

Table-driven like tests/test_bad_input.py, one table per class of the issue:

1. the Python API's buffers and arrays (nothing a kernel indexes goes unchecked, and a G-buffer
   and a shadow map of different scenes are refused);
4. memory: sizes declared by files, triangle counts and allocations are checked first;
6. nothing comparable (all-NaN buffers, a camera that sees nothing, ``meshes: []``);
7. huge numbers (400-digit integers, parameters beyond their upper bound);
8. inputs that raised other exceptions (deep nesting, +-1e308 vertices, wrong argument types);
9. silently wrong results (projective transforms, strings as numbers, duplicate keys, ...);
10. misleading messages (a folder, FIFO or device as a file, overflow reported as coincidence,
    control characters in keys and names).

Each API case is (id, class, thunk(tmp_path), exception class, words of the message); each CLI
case (id, class, argv, words) runs ``shadowlab`` in-process and checks exit 2, one stderr line
and that ``--out`` was not created. :data:`CASE_COUNT` counts them by class.
"""
from __future__ import annotations

import copy
import dataclasses
import json
import os
import struct
import subprocess
import sys
import zipfile
from collections import Counter

import numpy as np
import pytest

import shadowlab as sl
from shadowlab import cli
from shadowlab.cli.common import parse_set
from shadowlab.core import memory
from shadowlab.core.interpolation import interpolate
from shadowlab.measure.metrics import check_line
from shadowlab.measure.oracle import load_buffer, parse_convention, run_check
from shadowlab.measure.oracle.files import BufferFileError
from shadowlab.measure.report import run_compare
from shadowlab.vocab.errors import (MeshError, ParameterError, ResourceError, SceneError, ShadowlabError, escape,
                                    show)
from shadowlab.vocab.params import check_params, check_seed

from test_bad_input import BASE, DELETE, with_change

HUGE = 10 ** 400          # a 401-digit integer
HUGE_TEXT = "1" + "0" * 400
changed = with_change


def raises_one_line(case, arg) -> str:
    """Run a table case's thunk on ``arg``: it must raise the case's ShadowlabError subclass with
    a one-line message holding every expected word; returns the message."""
    _, _, thunk, exc_class, words = case
    with pytest.raises(exc_class) as info:
        thunk(arg)
    message = str(info.value)
    assert "\n" not in message and isinstance(info.value, ShadowlabError), message
    for word in words:
        assert word in message, message
    return message


def json_with_literal(path, literal: str) -> str:
    """BASE as JSON text with the raw ``literal`` (e.g. a 400-digit integer) at ``path``."""
    return json.dumps(changed(path, "@@RAW@@")).replace('"@@RAW@@"', literal)


def scene_file(tmp_path, text, name="scene.json"):
    p = tmp_path / name
    p.write_text(text)
    return p


def from_doc(doc, tmp_path=None):
    def run(tmp):
        return sl.scene_from_dict(doc, source=str(tmp / "scene.json"), base_dir=tmp)
    return run


def load_text(text, name="scene.json"):
    return lambda tmp: sl.load_scene(scene_file(tmp, text, name))


def with_mesh_file(name, content, extra=None):
    """A scene whose meshes[1] is the file ``name`` holding ``content`` (bytes or str)."""
    def run(tmp):
        p = tmp / name
        p.write_bytes(content if isinstance(content, bytes) else content.encode())
        return sl.scene_from_dict(changed(("meshes", 1), {"path": name, **(extra or {})}),
                                  source=str(tmp / "scene.json"), base_dir=tmp)
    return run


@pytest.fixture(scope="module")
def tiny():
    """(scene, gb, sm) of BASE, and a second scene's shadow map."""
    scene = sl.scene_from_dict(BASE)
    other = sl.scene_from_dict(changed(("light", "position"), [2, 5, 1]))
    return scene, sl.render_gbuffer(scene), sl.render_shadow_map(scene), sl.render_shadow_map(other)


def gb_with(**changes):
    return lambda t: sl.visibility(dataclasses.replace(t[1], **changes), t[2], "hard")


def sm_with(technique="hard", **changes):
    return lambda t: sl.visibility(t[1], dataclasses.replace(t[2], **changes), technique)


def nan_position(t):
    position = t[1].position.copy()
    position[12, 16, 1] = np.nan
    return sl.visibility(dataclasses.replace(t[1], position=position), t[2], "bias")


def shade_with(vis=None, ambient=0.15, scene=None, **gb_changes):
    def run(t):
        gb = dataclasses.replace(t[1], **gb_changes)
        return sl.shade(t[0] if scene is None else scene(t), gb, np.ones(gb.mask.shape, np.float32) if vis is None
                        else vis(gb), ambient=ambient)
    return run


def interp_with(tid=None, tris=None, normals=None, view=None, proj=None):
    def run(t):
        scene, gb = t[0], t[1]
        return interpolate(gb.triangle_id if tid is None else tid(gb), scene.triangles() if tris is None else tris,
                           scene.corner_normals() if normals is None else normals,
                           gb.view_from_world if view is None else view, gb.clip_from_view if proj is None else proj)
    return run


def raster_with(tris=None, view=None, proj=None, width=8, height=8):
    def run(t):
        scene, gb = t[0], t[1]
        return sl.rasterize(scene.triangles() if tris is None else tris, gb.view_from_world if view is None else view,
                            gb.clip_from_view if proj is None else proj, width, height)
    return run


def map_value(name, row, col, value):
    """The tiny scene's map with one texel of map ``name`` set to ``value``, through "hard"."""
    def run(t):
        a = getattr(t[2], name).copy()
        a[0, row, col] = value
        return sl.visibility(t[1], dataclasses.replace(t[2], **{name: a}), "hard")
    return run


def open_casters_out_of_range(t):
    sm = dataclasses.replace(t[2], triangle_mesh_id=np.zeros(1, np.int32))  # 1 triangle, ids up to 13 in the map
    return sl.visibility(t[1], sm, "second_depth")


# (id, class, thunk(tiny), exception, words) -- class 1: the API's buffers and arrays.
API_CASES = [
    ("mask uint8", 1, gb_with(mask=np.ones((24, 32), np.uint8)), ParameterError, ["GBuffer.mask", "bool"]),
    ("mask 1D", 1, gb_with(mask=np.ones(24, bool)), ParameterError, ["GBuffer.mask", "(H, W)"]),
    ("position float64", 1, gb_with(position=np.zeros((24, 32, 3))), ParameterError, ["GBuffer.position", "float32"]),
    ("mask vs position shape", 1, gb_with(mask=np.ones((24, 31), bool)), ParameterError, ["GBuffer.position", "(24, 31, 3)"]),
    ("normal list", 1, gb_with(geometric_normal=[[0, 1, 0]]), ParameterError, ["GBuffer.geometric_normal"]),
    ("NaN position on a covered pixel", 1, nan_position, ParameterError, ["row 12, col 16", "not finite"]),
    ("mesh_watertight not a sequence", 1, sm_with("second_depth", mesh_watertight=3.0), ParameterError,
     ["mesh_watertight", "sequences"]),
    ("NaN depth texel", 1, map_value("depth", 40, 7, np.nan), ParameterError, ["face 0, row 40", "[0, 1]"]),
    ("second depth above 1", 1, map_value("second_depth", 63, 63, 1.5), ParameterError, ["face 0, row 63"]),
    ("negative linear depth", 1, map_value("linear_depth", 0, 0, -1.0), ParameterError, ["face 0, row 0", ">= 0"]),
    ("depth float64", 1, sm_with(depth=np.ones((1, 64, 64))), ParameterError, ["ShadowMap.depth", "float32"]),
    ("depth two faces for a spot", 1, sm_with(depth=np.ones((2, 64, 64), np.float32)), ParameterError,
     ["ShadowMap.depth", "(1, R, R)"]),
    ("point light with a one-face map", 1, sm_with(light_type="point"), ParameterError, ["point", "(6, R, R)"]),
    ("second depth another size", 1, sm_with(second_depth=np.ones((1, 32, 32), np.float32)), ParameterError,
     ["ShadowMap.second_depth", "(1, 64, 64)"]),
    ("triangle_id float", 1, sm_with(triangle_id=np.zeros((1, 64, 64))), ParameterError, ["ShadowMap.triangle_id"]),
    ("light_view wrong shape", 1, sm_with(light_view=np.eye(4)), ParameterError, ["light_view", "(1, 4, 4)"]),
    ("light_view NaN", 1, sm_with(light_view=np.full((1, 4, 4), np.nan)), ParameterError, ["finite"]),
    ("light_view singular", 1, sm_with(light_view=np.zeros((1, 4, 4))), ParameterError, ["invertible"]),
    ("light_proj no scale", 1, sm_with(light_proj=np.diag([0.0, 1, 1, 1])), ParameterError, ["light_proj"]),
    ("light_proj strings", 1, sm_with(light_proj=np.full((4, 4), "1")), ParameterError, ["light_proj"]),
    ("near not below far", 1, sm_with(near=60.0), ParameterError, ["far must be > near"]),
    ("near a string", 1, sm_with(near="0.5"), ParameterError, ["ShadowMap.near", "finite number"]),
    ("position NaN", 1, sm_with(position=np.array([np.nan, 0, 0])), ParameterError, ["ShadowMap.position"]),
    ("angular size 180", 1, sm_with(angular_size_deg=180.0), ParameterError, ["angular_size_deg"]),
    ("light_type bogus", 1, sm_with(light_type="bogus"), ParameterError, ["light_type", "bogus"]),
    ("light_type a list", 1, sm_with(light_type=["spot"]), ParameterError, ["light_type"]),
    ("buffers of two scenes", 1, lambda t: sl.visibility(t[1], t[3], "hard"), ParameterError, ["different scenes"]),
    ("technique a list", 1, lambda t: sl.visibility(t[1], t[2], ["pcf"]), ParameterError, ["technique", "list"]),
    ("technique an int", 1, lambda t: sl.visibility(t[1], t[2], 3), ParameterError, ["technique", "int"]),
    ("mesh ids beyond the map's triangles", 1, open_casters_out_of_range, ParameterError, ["out of range"]),
    ("shade: visibility strings", 1, shade_with(vis=lambda gb: np.full(gb.mask.shape, "x")), ParameterError,
     ["visibility", "numbers"]),
    ("shade: visibility shape", 1, shade_with(vis=lambda gb: np.ones(3)), ParameterError, ["visibility has shape"]),
    ("shade: ambient a string", 1, shade_with(ambient="0.1"), ParameterError, ["ambient"]),
    ("shade: albedo shape", 1, shade_with(albedo=np.ones((24, 32))), ParameterError, ["GBuffer.albedo"]),
    ("shade: G-buffer of another scene", 1,
     shade_with(scene=lambda t: sl.scene_from_dict(changed(("camera", "eye"), [3, 2, 4]))), ParameterError,
     ["another scene"]),
    ("shade: not a G-buffer", 1, lambda t: sl.shade(t[0], "gb", np.ones((24, 32))), ParameterError, ["GBuffer"]),
    ("interpolate: id beyond the triangles", 1, interp_with(tid=lambda gb: np.full((4, 4), 99, np.int32)),
     ParameterError, ["triangle_id", "index into the 14 triangles"]),
    ("interpolate: id float", 1, interp_with(tid=lambda gb: np.zeros((4, 4))), ParameterError, ["triangle_id"]),
    ("interpolate: 3D ids", 1, interp_with(tid=lambda gb: np.zeros((4, 4, 2), np.int32)), ParameterError,
     ["triangle_id"]),
    ("interpolate: NaN triangles", 1, interp_with(tris=np.full((14, 3, 3), np.nan)), ParameterError, ["NaN"]),
    ("interpolate: normals shape", 1, interp_with(normals=np.ones((13, 3, 3))), ParameterError, ["corner_normals"]),
    ("interpolate: singular view", 1, interp_with(view=np.zeros((4, 4))), ParameterError, ["invertible"]),
    ("rasterize: width a string", 1, raster_with(width="8"), ParameterError, ["width"]),
    ("rasterize: width inf", 1, raster_with(width=float("inf")), ParameterError, ["width"]),
    ("rasterize: width a bool", 1, raster_with(width=True), ParameterError, ["width"]),
    ("rasterize: complex triangles", 1, raster_with(tris=np.zeros((1, 3, 3), complex)), ParameterError,
     ["real numbers"]),
    ("rasterize: matrix of strings", 1, raster_with(view=[["a"] * 4] * 4), ParameterError, ["view_from_world"]),
    ("rasterize: ragged matrix", 1, raster_with(proj=[[1, 2], [3]]), ParameterError, ["clip_from_view"]),
    ("rasterize: no linear depth", 1, raster_with(proj=np.diag([1.0, 1.0, 0.0, 1.0])), ParameterError,
     ["linear depth"]),
    ("rasterize: vertices beyond the range", 1, raster_with(tris=np.full((1, 3, 3), 1e300)), ParameterError,
     ["beyond"]),
    ("Light type bogus", 1, lambda t: sl.Light(type="bogus", position=np.zeros(3)), SceneError,
     ["light.type", "bogus"]),
    ("Light type a list", 1, lambda t: sl.Light(type=["spot"], position=np.zeros(3)), SceneError, ["light.type"]),
    ("Light spot without target", 1, lambda t: sl.Light(type="spot", position=np.zeros(3)), SceneError,
     ["light.target"]),
    ("Camera width 400 digits", 1, lambda t: sl.Camera(eye=[1, 2, 3], target=[0, 0, 0], width=HUGE), SceneError,
     ["camera.width", "<= 16384", "401 digits"]),
    ("Camera eye a string", 1, lambda t: sl.Camera(eye="here", target=[0, 0, 0]), SceneError, ["camera.eye"]),
    ("Scene of non-meshes", 1, lambda t: sl.Scene(camera=t[0].camera, light=t[0].light, meshes=[1]), SceneError,
     ["Scene.meshes"]),
    ("Scene params bogus", 1, lambda t: sl.Scene(camera=t[0].camera, light=t[0].light, meshes=[], params={"x": {}}),
     ParameterError, ["unknown technique"]),
    ("render a non-scene", 1, lambda t: sl.render_gbuffer({"camera": {}}), ParameterError, ["expects a Scene"]),
    ("build_mesh fractional faces", 1,
     lambda t: sl.build_mesh(np.eye(3), np.array([[0, 1, 1.5]]), np.eye(4), np.ones(3), True, "m"), MeshError,
     ["integers"]),
    ("Mesh faces out of range", 1,
     lambda t: sl.Mesh(vertices=np.eye(3), faces=np.array([[0, 1, 5]]), normals=np.eye(3), albedo=np.ones(3)),
     MeshError, ["face indices"]),
]


@pytest.mark.parametrize("case", API_CASES, ids=[c[0] for c in API_CASES])
def test_api_refuses_what_kernels_cannot_index(case, tiny):
    raises_one_line(case, tiny)


def test_contiguous_copies_give_the_same_visibility(tiny):
    """A G-buffer or map with non-contiguous arrays is copied, not refused: same result."""
    scene, gb, sm, _ = tiny
    strided = dataclasses.replace(gb, position=np.asfortranarray(gb.position),
                                  geometric_normal=gb.geometric_normal[:, ::-1][:, ::-1])
    fortran_map = dataclasses.replace(sm, depth=np.asfortranarray(sm.depth))
    for technique in ("hard", "pcf", "vsm"):
        np.testing.assert_array_equal(sl.visibility(strided, fortran_map, technique), sl.visibility(gb, sm, technique))


def test_buffers_carry_the_scene_digest(tiny):
    scene, gb, sm, other = tiny
    assert gb.scene_digest == sm.scene_digest == scene.digest != other.scene_digest
    # Buffers built by hand (no digest) are combined as before.
    sl.visibility(dataclasses.replace(gb, scene_digest=None), other, "hard")


# ---------------------------------------------------------------------------------------
# Class 4: memory


def npy_header(shape, descr="<f8") -> bytes:
    import io

    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": descr, "fortran_order": False, "shape": shape})
    return b"\x93NUMPY\x01\x00" + buf.getvalue()[8:] if not buf.getvalue().startswith(b"\x93NUMPY") else buf.getvalue()


def npz_declaring(tmp, shape, name="visibility", data=b"\0" * 64):
    p = tmp / "theirs.npz"
    with zipfile.ZipFile(p, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr(f"{name}.npy", npy_header(shape) + data)
    return p


def png_declaring(tmp, width, height):
    """A PNG signature and IHDR chunk only: a 13000 x 13000 8-bit grey image by its header."""
    p = tmp / "theirs.png"
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    p.write_bytes(b"\x89PNG\r\n\x1a\n" + struct.pack(">I", 13) + b"IHDR" + ihdr + b"\0" * 4)
    return p


def check_file(make, **kwargs):
    def run(tmp):
        scene = sl.scene_from_dict(BASE, base_dir=tmp)
        return run_check(scene, make(tmp), reference_samples=0, out_dir=tmp / "out", **kwargs)
    return run


def tiny_memory(available, thunk):
    """``thunk`` with ``available`` bytes of memory on this machine."""
    def run(tmp):
        real = memory.available_memory_bytes
        memory.available_memory_bytes = lambda: available
        try:
            return thunk(tmp)
        finally:
            memory.available_memory_bytes = real
    return run


def npy_declaring(tmp, shape):
    p = tmp / "theirs.npy"
    p.write_bytes(npy_header(shape) + b"\0" * 64)
    return p


def tiff_of(tmp, shape):
    import tifffile

    p = tmp / "theirs.tif"
    tifffile.imwrite(p, np.zeros(shape, np.float32))
    return p


def exr_of(tmp, shape):
    import OpenEXR

    p = tmp / "theirs.exr"
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                 {"Z": np.zeros(shape, np.float32)}).write(str(p))
    return p


ICOSPHERES = changed(("meshes",), [{"primitive": "icosphere", "subdivisions": 8,
                                    "transform": {"translate": [i, 0, 0]}} for i in range(20)])

MEMORY_CASES = [
    ("npz inflating to 32 GiB", 4, check_file(lambda t: npz_declaring(t, (65536, 65536))), BufferFileError,
     ["declares shape (65536, 65536)", "more than the 3,072"]),
    ("npy declaring 32 GiB", 4, check_file(lambda t: npy_declaring(t, (65536, 65536))), BufferFileError,
     ["declares shape"]),
    ("npy truncated", 4, check_file(lambda t: npy_declaring(t, (24, 32))), BufferFileError, ["truncated"]),
    ("npz truncated", 4, check_file(lambda t: npz_declaring(t, (24, 32))), BufferFileError, ["truncated"]),
    ("PNG 13000 x 13000", 4, check_file(lambda t: png_declaring(t, 13000, 13000)), BufferFileError,
     ["declares shape (13000, 13000)"]),
    ("TIFF larger than the image", 4, check_file(lambda t: tiff_of(t, (64, 64))), BufferFileError,
     ["declares shape (64, 64)"]),
    ("EXR larger than the image", 4, check_file(lambda t: exr_of(t, (64, 64))), BufferFileError,
     ["declares shape (64, 64, 1)"]),
    ("npz beyond memory", 4, tiny_memory(2**20, lambda t: load_buffer(npz_declaring(t, (1000, 1000), data=bytes(8_000_000)))),
     ResourceError, ["would need", "GiB available"]),
    ("20 icospheres of subdivision 8", 4, tiny_memory(2**30, from_doc(ICOSPHERES)), ResourceError,
     ["meshes[0]", "1,310,720 triangles", "GiB available"]),
    ("mesh file beyond the budget", 4,
     tiny_memory(2**16, with_mesh_file("m.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n" + "f 1 2 3\n" * 200)),
     ResourceError, ["meshes[1]", "triangles"]),
    ("rasterize 16384^2 in 1 GiB", 4, tiny_memory(2**30, lambda t: sl.rasterize(np.zeros((0, 3, 3)), np.eye(4),
                                                                              np.eye(4), 16384, 16384)),
     ResourceError, ["16384x16384 rasterization", "would need 4.0 GiB"]),
    ("interpolate 16384^2 in 1 GiB", 4,
     tiny_memory(2**30, lambda t: interpolate(np.broadcast_to(np.int32(-1), (16384, 16384)), np.zeros((0, 3, 3)),
                                              np.zeros((0, 3, 3)), np.eye(4), np.eye(4))),
     ResourceError, ["interpolated attributes"]),
    ("vsm scratch beyond memory", 4, lambda t: _vsm_with_memory(t), ResourceError, ["vsm on a 1 x 64^2"]),
]


def _vsm_with_memory(tmp):
    scene = sl.scene_from_dict(BASE)
    sm, gb = sl.render_shadow_map(scene), sl.render_gbuffer(scene)
    return tiny_memory(2**10, lambda t: sl.visibility(gb, sm, "vsm"))(tmp)


@pytest.mark.parametrize("case", MEMORY_CASES, ids=[c[0] for c in MEMORY_CASES])
def test_memory_is_checked_before_it_is_spent(case, tmp_path):
    raises_one_line(case, tmp_path)
    assert not (tmp_path / "out").exists()


def test_icosphere_triangles_are_counted_before_they_are_built():
    from shadowlab.core.meshes import primitive_triangles
    from shadowlab.core.document import Where

    assert primitive_triangles("icosphere", {"subdivisions": 8}, Where(None)) == 20 * 4 ** 8
    assert len(sl.scene_from_dict(changed(("meshes",), [{"primitive": "icosphere", "subdivisions": 2}])).meshes[0]
               .faces) == 20 * 4 ** 2


# ---------------------------------------------------------------------------------------
# Class 6: nothing comparable

EMPTY = changed(("meshes",), [])
AWAY = changed(("camera", "target"), [6, 4, 6])


def check_of(doc, values, **kwargs):
    def run(tmp):
        p = tmp / "theirs.npy"
        np.save(p, values)
        scene = sl.scene_from_dict(doc, base_dir=tmp)
        return run_check(scene, p, reference_samples=0, out_dir=tmp / "out", **kwargs)
    return run


NOTHING_CASES = [
    ("check all NaN", 6, check_of(BASE, np.full((24, 32), np.nan)), BufferFileError, ["no finite value"]),
    ("check all +inf", 6, check_of(BASE, np.full((24, 32), np.inf)), BufferFileError, ["no finite value"]),
    ("check all -inf depth", 6, check_of(BASE, np.full((24, 32), -np.inf), kind="depth"), BufferFileError,
     ["no finite value"]),
    ("check all NaN, --auto", 6, check_of(EMPTY, np.full((24, 32), np.nan), auto=True), BufferFileError,
     ["no finite value"]),
    ("check all NaN shadow map", 6, check_of(BASE, np.full((64, 64), np.nan), kind="shadow_map"), BufferFileError,
     ["no finite value"]),
    ("compare meshes: []", 6, lambda tmp: run_compare(sl.scene_from_dict(EMPTY), [], samples=1, progress=False),
     SceneError, ["meshes is empty", "compare"]),
    ("compare of a camera seeing nothing", 6,
     lambda tmp: run_compare(sl.scene_from_dict(AWAY), [], samples=1, progress=False), SceneError,
     ["sees no surface"]),
    ("export meshes: []", 6, lambda tmp: sl.scene_from_dict(EMPTY).require_triangles("export"), SceneError,
     ["meshes is empty", "export"]),
]


@pytest.mark.parametrize("case", NOTHING_CASES, ids=[c[0] for c in NOTHING_CASES])
def test_nothing_comparable_is_one_clear_line(case, tmp_path):
    raises_one_line(case, tmp_path)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("doc", [EMPTY, AWAY], ids=["meshes: []", "camera sees nothing"])
@pytest.mark.parametrize("kind", ["visibility", "depth", "shadow_map"])
def test_check_of_an_empty_picture_is_a_verdict(doc, kind, tmp_path):
    """A camera (or light) that sees nothing: their all-empty buffer agrees; nothing crashes."""
    scene = sl.scene_from_dict(doc)
    shape = (64, 64) if kind == "shadow_map" else (24, 32)
    theirs = tmp_path / "theirs.npy"
    np.save(theirs, np.ones(shape) if kind != "shadow_map" or doc is EMPTY else sl.render_shadow_map(scene).depth[0])
    result = run_check(scene, theirs, kind=kind, reference_samples=4, out_dir=tmp_path / "out")
    assert result.agree and result.lines
    if kind == "visibility" and result.report["reference"] is not None:
        assert "skipped" in result.report["reference"] or "theirs" in result.report["reference"]


# ---------------------------------------------------------------------------------------
# Class 7: huge numbers

HUGE_CASES = [
    ("JSON width 400 digits", 7, load_text(json_with_literal(("camera", "width"), HUGE_TEXT)), SceneError,
     ["camera.width", "<= 16384", "401 digits"]),
    ("JSON near 400 digits", 7, load_text(json_with_literal(("camera", "near"), HUGE_TEXT)), SceneError,
     ["camera.near", "<= 1e+12"]),
    ("JSON eye 400 digits", 7, load_text(json_with_literal(("camera", "eye"), f"[{HUGE_TEXT}, 0, 0]")), SceneError,
     ["camera.eye", "within"]),
    ("JSON albedo 400 digits", 7, load_text(json_with_literal(("meshes", 1, "albedo"), HUGE_TEXT)), SceneError,
     ["meshes[1].albedo", "<= 1"]),
    ("JSON resolution 400 digits", 7, load_text(json_with_literal(("light", "resolution"), HUGE_TEXT)), SceneError,
     ["light.resolution", "<= 16384"]),
    ("JSON -400 digits", 7, load_text(json_with_literal(("light", "intensity"), "-" + HUGE_TEXT)), SceneError,
     ["light.intensity", ">= 0"]),
    ("JSON 5000 digits", 7, load_text(json_with_literal(("camera", "width"), "9" * 5000)), SceneError,
     ["invalid JSON", "too long"]),
    ("TOML width 400 digits", 7, load_text(
        f'meshes = []\n[camera]\neye = [3, 2, 3]\ntarget = [0, 0, 0]\nwidth = {HUGE_TEXT}\n[light]\ntype = "spot"\n'
        'position = [2, 4, 1]\ntarget = [0, 0, 0]\n', "scene.toml"), SceneError,
     ["camera.width", "<= 16384"]),
    ("TOML eye 400 digits", 7, load_text(
        f'meshes = []\n[camera]\neye = [{HUGE_TEXT}, 2, 3]\ntarget = [0, 0, 0]\n[light]\ntype = "spot"\n'
        'position = [2, 4, 1]\ntarget = [0, 0, 0]\n', "scene.toml"), SceneError, ["camera.eye"]),
    ("plane size 400 digits", 7, from_doc(changed(("meshes", 0, "size"), HUGE)), SceneError, ["meshes[0].size"]),
    ("subdivisions 400 digits", 7,
     from_doc(changed(("meshes", 1), {"primitive": "icosphere", "subdivisions": HUGE})), SceneError,
     ["subdivisions", "<= 8"]),
    ("matrix entry 400 digits", 7,
     from_doc(changed(("meshes", 1, "transform"), [[HUGE, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])),
     SceneError, ["meshes[1].transform", "[0][0]"]),
    ("params 400 digits", 7, from_doc(changed(("params",), {"pcf": {"size": HUGE}})), ParameterError,
     ["pcf.size", "<= 255"]),
    ("--set size=<400 digits>", 7, lambda tmp: parse_set([f"size={HUGE_TEXT}"], "pcf"), ParameterError,
     ["pcf.size", "<= 255", "401 digits"]),
    ("constant_bias=10**400", 7, lambda tmp: check_params("bias", {"constant_bias": HUGE}), ParameterError,
     ["bias.constant_bias", "<= 1"]),
    ("constant_bias 1e300", 7, lambda tmp: check_params("bias", {"constant_bias": 1e300}), ParameterError,
     ["bias.constant_bias", "<= 1"]),
    ("radius 1e300", 7, lambda tmp: check_params("pcf", {"radius": 1e300}), ParameterError, ["pcf.radius", "<= 1024"]),
    ("normal_offset 1e300", 7, lambda tmp: check_params("bias", {"normal_offset": 1e300}), ParameterError,
     ["normal_offset", "<= 1024"]),
    ("light_size 1e300", 7, lambda tmp: check_params("pcss", {"light_size": 1e300}), ParameterError,
     ["pcss.light_size", "<= 90"]),
    ("blocker_bias 1e300", 7, lambda tmp: check_params("pcss", {"blocker_bias": 1e300}), ParameterError,
     ["pcss.blocker_bias"]),
    ("max_filter_radius 1e300", 7, lambda tmp: check_params("pcss", {"max_filter_radius": 1e300}), ParameterError,
     ["max_filter_radius", "<= 1024"]),
    ("min_variance 1e300", 7, lambda tmp: check_params("vsm", {"min_variance": 1e300}), ParameterError,
     ["vsm.min_variance", "<= 1"]),
    ("seed 10**400", 7, lambda tmp: check_params("pcf", {"seed": HUGE}), ParameterError, ["pcf.seed"]),
]


def test_every_float_parameter_has_an_upper_bound():
    for name, spec in sl.TECHNIQUE_PARAMS.items():
        for key, p in spec.items():
            if p.choices is None and not p.boolean:
                assert p.hi is not None, f"{name}.{key} has no upper bound"


# ---------------------------------------------------------------------------------------
# Class 8: other tracebacks

DEEP = "[" * 100_000 + "]" * 100_000
OBJ_HUGE = "v 0 0 0\nv 1e308 0 0\nv 0 -1e308 0\nf 1 2 3\n"

TRACEBACK_CASES = [
    ("100 000-deep JSON", 8, load_text('{"camera": ' + DEEP + "}"), SceneError, ["nested deeper"]),
    ("100 000-deep TOML", 8, load_text("a = " + DEEP + "\n", "scene.toml"), SceneError, ["nested deeper"]),
    ("deep document from Python", 8, lambda tmp: sl.scene_from_dict(_deep_dict(5000)), SceneError,
     ["nested deeper than 32"]),
    ("OBJ with +-1e308 vertices", 8, with_mesh_file("huge.obj", OBJ_HUGE), MeshError, ["meshes[1]", "beyond"]),
    ("profile line NaN", 8, lambda tmp: check_line(((float("nan"), 0), (1, 1)), (24, 32)), ParameterError,
     ["finite"]),
    ("profile line a string", 8, lambda tmp: check_line("0,0,1,1", (24, 32)), ParameterError, ["profile line"]),
    ("technique a dict", 8, lambda tmp: check_params({"pcf": 1}, {}), ParameterError, ["technique"]),
    ("parameters not a table", 8, lambda tmp: check_params("pcf", [("size", 3)]), ParameterError, ["table"]),
    ("choice a list", 8, lambda tmp: check_params("pcf", {"kernel": ["box"]}), ParameterError, ["pcf.kernel"]),
    ("primitive a list", 8, from_doc(changed(("meshes", 0, "primitive"), ["plane"])), SceneError,
     ["meshes[0].primitive"]),
    ("light type a table", 8, from_doc(changed(("light", "type"), {"spot": 1})), SceneError, ["light.type"]),
    ("mesh name a number", 8, from_doc(changed(("meshes", 0, "name"), 7)), SceneError, ["meshes[0].name"]),
]


def _deep_dict(depth):
    node = {}
    root = node
    for _ in range(depth):
        node["x"] = {}
        node = node["x"]
    return {"camera": root, "light": {}, "meshes": []}


# ---------------------------------------------------------------------------------------
# Class 9: silently wrong results

PROJECTIVE = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0.5, 1]]


def seed_run(seed):
    def run(tmp):
        return run_compare(sl.scene_from_dict(BASE), [], samples=1, seed=seed, progress=False)
    return run


SILENT_CASES = [
    ("projective transform", 9, from_doc(changed(("meshes", 1, "transform"), PROJECTIVE)), SceneError,
     ["meshes[1].transform", "bottom row", "[0, 0, 0, 1]"]),
    ("matrix entry a string", 9,
     from_doc(changed(("meshes", 1, "transform"), [["1", 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])),
     SceneError, ["meshes[1].transform", "entry [0][0] is '1'"]),
    ("matrix entry a bool", 9,
     from_doc(changed(("meshes", 1, "transform"), [[True, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])),
     SceneError, ["entry [0][0] is True"]),
    ("fov 1e-200", 9, from_doc(changed(("camera", "fov_y_deg"), 1e-200)), SceneError,
     ["camera.fov_y_deg", ">= 0.01"]),
    ("light fov 1e-200", 9, from_doc(changed(("light", "fov_y_deg"), 1e-200)), SceneError, ["light.fov_y_deg"]),
    ("half extent 1e-300", 9, from_doc(changed(("light",), {"type": "directional", "position": [2, 4, 1],
                                                            "target": [0, 0, 0], "half_extent": 1e-300})),
     SceneError, ["light.half_extent", ">= 1e-06"]),
    ("duplicate JSON key", 9, load_text('{"camera": {"eye": [3, 2, 3], "eye": [0, 0, 0], "target": [0, 0, 0]}, '
                                        '"light": {}, "meshes": []}'), SceneError, ["duplicate key 'eye'"]),
    ("duplicate JSON key hiding a bad value", 9,
     load_text(json.dumps(BASE)[:-1] + ', "params": {"pcf": {"size": 4}}, "params": {}}'), SceneError,
     ["duplicate key 'params'"]),
    ("contradictory conventions", 9, lambda tmp: parse_convention(["rows=top,rows=bottom"]), ParameterError,
     ["contradictory", "rows", "'top'", "'bottom'"]),
    ("contradictory channels", 9, lambda tmp: parse_convention(["channel=R", "channel=1"]), ParameterError,
     ["contradictory", "channel"]),
    ("reference seed 2**64", 9, seed_run(2**64), ParameterError, ["seed", "18446744073709551615"]),
    ("reference seed -1", 9, lambda tmp: check_seed(-1), ParameterError, ["seed must be in [0"]),
    ("reference seed 1.5", 9, lambda tmp: check_seed(1.5), ParameterError, ["integer"]),
    ("profile line outside the image", 9, lambda tmp: check_line(((0, 0), (100, 1)), (24, 32)), ParameterError,
     ["outside the 32x24 image"]),
    ("compare line outside the image", 9,
     lambda tmp: run_compare(sl.scene_from_dict(BASE), [], samples=1, progress=False, line=((0, 0), (0, 40))),
     ParameterError, ["col 40", "outside"]),
]


# ---------------------------------------------------------------------------------------
# Class 10: misleading messages

STL_LYING = b"\0" * 80 + struct.pack("<I", 1000) + b"\x01" * 50  # declares 1000 triangles, holds one


def special(kind):
    """A path of ``kind``: a folder, a FIFO or /dev/zero."""
    def make(tmp, name):
        p = tmp / name
        if kind == "folder":
            p.mkdir()
        elif kind == "fifo":
            os.mkfifo(p)
        else:
            return "/dev/zero"
        return p
    return make


def scene_at(kind):
    return lambda tmp: sl.load_scene(special(kind)(tmp, "scene.json"))


def mesh_at(kind):
    def run(tmp):
        p = special(kind)(tmp, "m.obj")
        return sl.scene_from_dict(changed(("meshes", 1), {"path": str(p)}), source="s.json", base_dir=tmp)
    return run


def buffer_at(kind):
    return lambda tmp: load_buffer(special(kind)(tmp, "theirs.npy"))


def failing_mesh_named(name):
    return lambda tmp: sl.build_mesh(np.eye(3), np.array([[0, 0, 1]]), np.eye(4), np.ones(3), True, name)


MESSAGE_CASES = [
    ("scene file a folder", 10, scene_at("folder"), SceneError, ["scene file is a folder"]),
    ("scene file a FIFO", 10, scene_at("fifo"), SceneError, ["scene file is a FIFO"]),
    ("scene file /dev/zero", 10, scene_at("device"), SceneError, ["/dev/zero", "character device"]),
    ("mesh file a folder", 10, mesh_at("folder"), MeshError, ["meshes[1]", "is a folder"]),
    ("mesh file a FIFO", 10, mesh_at("fifo"), MeshError, ["meshes[1]", "is a FIFO"]),
    ("mesh file /dev/zero", 10, mesh_at("device"), MeshError, ["meshes[1]", "character device"]),
    ("buffer file a folder", 10, buffer_at("folder"), BufferFileError, ["is a folder"]),
    ("buffer file a FIFO", 10, buffer_at("fifo"), BufferFileError, ["is a FIFO"]),
    ("buffer file /dev/zero", 10, buffer_at("device"), BufferFileError, ["character device"]),
    ("eye at 1e308", 10, from_doc(changed(("camera", "eye"), [1e308, 0, 0])), SceneError,
     ["camera.eye", "within +-1e+12"]),
    ("far 1e308", 10, from_doc(changed(("camera", "far"), 1e308)), SceneError, ["scene.json: camera.far", "<= 1e+12"]),
    ("light far 1e308", 10, from_doc(changed(("light", "far"), 1e308)), SceneError, ["light.far"]),
    ("scale 1e200", 10, from_doc(changed(("meshes", 1, "transform"), {"scale": 1e200})), SceneError,
     ["meshes[1].transform.scale", "<= 1e+09"]),
    ("scaled out of range", 10, from_doc(changed(("meshes", 0), {"primitive": "plane", "size": 1e9,
                                                                 "transform": {"scale": 1e9}})), MeshError,
     ["meshes[0]", "beyond +-1e+12 world units"]),
    ("STL with a lying header", 10, with_mesh_file("m.stl", STL_LYING), MeshError,
     ["meshes[1]", "header declares 1,000 triangles", "truncated or corrupt"]),
    ("escape in a scene key", 10, from_doc(changed(("camera", "\x1b[31mfov"), 1)), SceneError,
     ["camera.\\x1b[31mfov", "unknown key '\\x1b[31mfov'"]),
    ("newline in a scene key", 10, from_doc(changed(("light", "in\ntensity"), 1)), SceneError, ["in\\ntensity"]),
    ("escape in a mesh name", 10, failing_mesh_named("\x1b]0;pwned\x07"), MeshError,
     ["\\x1b]0;pwned\\x07", "degenerate"]),
    ("escape in a source name", 10, lambda tmp: sl.scene_from_dict(changed(("camera", "width"), 0),
                                                                   source="a\x1b[2Jb.json"), SceneError,
     ["a\\x1b[2Jb.json: camera.width"]),
    ("escape in a technique name", 10, lambda tmp: check_params("pcf\x1b[1m", {}), ParameterError, ["pcf\\x1b[1m"]),
]


ALL_CASES = HUGE_CASES + TRACEBACK_CASES + SILENT_CASES + MESSAGE_CASES


@pytest.mark.parametrize("case", ALL_CASES, ids=[c[0] for c in ALL_CASES])
def test_bad_input_is_one_line_naming_the_problem(case, tmp_path):
    message = raises_one_line(case, tmp_path)
    assert message.isprintable(), message


def test_a_fifo_scene_never_blocks(tmp_path):
    """Reading a FIFO would wait for a writer forever: load_scene refuses it at once."""
    fifo = tmp_path / "scene.json"
    os.mkfifo(fifo)
    code = f"import shadowlab as sl\ntry:\n    sl.load_scene({str(fifo)!r})\nexcept sl.SceneError as e:\n    print(e)"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert "is a FIFO" in proc.stdout, proc.stdout + proc.stderr


def test_escape_and_show():
    assert escape("a\x1b[0mb\n") == "a\\x1b[0mb\\n"
    assert escape("printable \\ text ±") == "printable \\ text ±"
    assert show(HUGE) == "an integer of 401 digits"
    assert show(2**64) == "18446744073709551616"
    assert show("x\ny") == "'x\\ny'"
    assert len(show(list(range(1000)))) <= 80
    assert str(SceneError("a\x1bb")) == "a\\x1bb"


# ---------------------------------------------------------------------------------------
# The command line: exit 2, one line, nothing written (one or more per class)

CLI_CASES = [
    ("render: 400-digit width", 7, ["render", "{huge}", "--out", "{out}"], "camera.width"),
    ("render: --set size=<400 digits>", 7, ["render", "{scene}", "-t", "pcf", "--set", f"size={HUGE_TEXT}",
                                            "--out", "{out}"], "pcf.size must be <= 255"),
    ("render: --set radius=1e300", 7, ["render", "{scene}", "-t", "pcf", "--set", "radius=1e300", "--out", "{out}"],
     "pcf.radius must be <= 1024"),
    ("render: duplicate key", 9, ["render", "{dup}", "--out", "{out}"], "duplicate key"),
    ("render: projective transform", 9, ["render", "{projective}", "--out", "{out}"], "bottom row"),
    ("render: scene is a folder", 10, ["render", "{folder}", "--out", "{out}"], "is a folder"),
    ("render: scene is a FIFO", 10, ["render", "{fifo}", "--out", "{out}"], "is a FIFO"),
    ("render: deep JSON", 8, ["render", "{deep}", "--out", "{out}"], "nested deeper"),
    ("render: icospheres beyond memory", 4, ["render", "{icospheres}", "--out", "{out}"], "triangles"),
    ("check: npz inflating", 4, ["check", "{scene}", "--theirs", "{bomb}", "--reference-samples", "0",
                                 "--out", "{out}"], "declares shape (65536, 65536)"),
    ("check: all NaN", 6, ["check", "{scene}", "--theirs", "{nan}", "--reference-samples", "0", "--out", "{out}"],
     "no finite value"),
    ("check: contradictory conventions", 9, ["check", "{scene}", "--theirs", "{nan}", "--convention",
                                             "rows=top,rows=bottom", "--out", "{out}"], "contradictory"),
    ("compare: meshes []", 6, ["compare", "{empty}", "--samples", "1", "--sweep", "none", "--techniques", "hard",
                               "--no-progress", "--out", "{out}"], "meshes is empty"),
    ("compare: seed 2**64", 9, ["compare", "{scene}", "--samples", "1", "--sweep", "none", "--techniques", "hard",
                                "--no-progress", "--seed", str(2**64), "--out", "{out}"], "seed"),
    ("compare: line outside", 9, ["compare", "{scene}", "--samples", "1", "--sweep", "none", "--techniques", "hard",
                                  "--no-progress", "--line", "0,0,0,99", "--out", "{out}"], "outside"),
    ("render: escape in a key", 10, ["render", "{escape}", "--out", "{out}"], "\\x1b[31m"),
    ("render: shadow map of a bogus mesh file", 10, ["render", "{stl}", "--out", "{out}"], "header declares"),
]


@pytest.fixture
def cli_files(tmp_path, monkeypatch):
    files = {"out": tmp_path / "out", "scene": scene_file(tmp_path, json.dumps(BASE))}
    files["huge"] = scene_file(tmp_path, json_with_literal(("camera", "width"), HUGE_TEXT), "huge.json")
    files["dup"] = scene_file(tmp_path, json.dumps(BASE)[:-1] + ', "meshes": []}', "dup.json")
    files["projective"] = scene_file(tmp_path, json.dumps(changed(("meshes", 1, "transform"), PROJECTIVE)), "p.json")
    (tmp_path / "folder.json").mkdir()
    files["folder"] = tmp_path / "folder.json"
    os.mkfifo(tmp_path / "fifo.json")
    files["fifo"] = tmp_path / "fifo.json"
    files["deep"] = scene_file(tmp_path, '{"camera": ' + DEEP + "}", "deep.json")
    files["icospheres"] = scene_file(tmp_path, json.dumps(ICOSPHERES), "ico.json")
    files["bomb"] = npz_declaring(tmp_path, (65536, 65536))
    np.save(tmp_path / "nan.npy", np.full((24, 32), np.nan))
    files["nan"] = tmp_path / "nan.npy"
    files["empty"] = scene_file(tmp_path, json.dumps(EMPTY), "empty.json")
    files["escape"] = scene_file(tmp_path, json.dumps(changed(("camera", "\x1b[31mfov"), 1)), "esc.json")
    (tmp_path / "m.stl").write_bytes(STL_LYING)
    files["stl"] = scene_file(tmp_path, json.dumps(changed(("meshes", 1), {"path": "m.stl"})), "stl.json")
    monkeypatch.setattr(memory, "available_memory_bytes", lambda: 2**30)
    return files


@pytest.mark.parametrize("case", CLI_CASES, ids=[c[0] for c in CLI_CASES])
def test_cli_round2_exits_2_with_one_line_and_writes_nothing(case, cli_files, capsys):
    _, _, argv, words = case
    argv = [a.format(**cli_files) for a in argv]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("shadowlab: error: "), err
    assert words in err, err
    assert "Traceback" not in err and err.isprintable()
    assert not cli_files["out"].exists()


def test_cli_round2_in_a_real_process(tmp_path):
    """The bad JSON of class 7 in a real process: status 2, one line, no traceback, nothing written."""
    bad = scene_file(tmp_path, json_with_literal(("camera", "near"), HUGE_TEXT), "bad.json")
    proc = subprocess.run([sys.executable, "-m", "shadowlab.cli", "render", str(bad), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().count("\n") == 0 and "camera.near" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "o").exists()


TABLES = API_CASES + MEMORY_CASES + NOTHING_CASES + ALL_CASES + CLI_CASES
#: Bad-input cases of this file by class of issue 14 (1, 4, 6, 7, 8, 9, 10).
CASE_COUNT = dict(sorted(Counter(c[1] for c in TABLES).items()))
