"""Every bad input gets one clear error naming the problem: table-driven, API and CLI."""
from __future__ import annotations

import copy
import json
import subprocess
import sys

import numpy as np
import pytest

import shadowlab as sl
from shadowlab import cli
from shadowlab.core.document import Where
from shadowlab.cli.common import parse_set
from shadowlab.vocab.errors import MeshError, ParameterError, ResourceError, SceneError, ShadowlabError

BASE = {
    "camera": {"eye": [3, 2, 3], "target": [0, 0, 0], "width": 32, "height": 24},
    "light": {"type": "spot", "position": [2, 4, 1], "target": [0, 0, 0], "resolution": 64},
    "meshes": [{"primitive": "plane", "size": 4}, {"primitive": "box", "extents": [1, 1, 1]}],
}


def with_change(path, value, doc=None):
    """A copy of ``doc`` (default BASE) with the value at ``path`` (tuple of keys) replaced;
    value DELETE removes it."""
    data = copy.deepcopy(BASE if doc is None else doc)
    node = data
    for key in path[:-1]:
        node = node[key]
    if value is DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return data


DELETE = object()

# (id, path, new value, exception class, words the message must contain)
SCENE_CASES = [
    ("unknown top key", ("cameras",), {}, SceneError, ["unknown key 'cameras'", "did you mean 'camera'"]),
    ("missing camera", ("camera",), DELETE, SceneError, ["missing required key 'camera'"]),
    ("unknown camera key", ("camera", "fov"), 45, SceneError, ["camera.fov", "did you mean 'fov_y_deg'"]),
    ("eye wrong length", ("camera", "eye"), [1, 2], SceneError, ["camera.eye", "list of 3 numbers"]),
    ("eye wrong type", ("camera", "eye"), "here", SceneError, ["camera.eye", "list of 3 numbers"]),
    ("eye NaN", ("camera", "eye"), [float("nan"), 0, 1], SceneError, ["camera.eye", "finite"]),
    ("eye equals target", ("camera", "eye"), [0, 0, 0], SceneError, ["camera", "zero length"]),
    ("zero up", ("camera", "up"), [0, 0, 0], SceneError, ["camera", "up vector has zero length"]),
    ("parallel up", ("camera", "up"), [3, 2, 3], SceneError, ["camera", "parallel"]),
    ("near zero", ("camera", "near"), 0, SceneError, ["camera.near", "> 0"]),
    ("near negative", ("camera", "near"), -1, SceneError, ["camera.near", "> 0"]),
    ("far below near", ("camera", "far"), 0.05, SceneError, ["camera.far", "> 0.1"]),
    ("near beyond default far", ("camera", "near"), 150, SceneError, ["camera", "'far' is not given", "default 100.0"]),
    ("light near beyond default far", ("light", "near"), 60, SceneError, ["light", "'far' is not given"]),
    ("fov zero", ("camera", "fov_y_deg"), 0, SceneError, ["camera.fov_y_deg", "> 0"]),
    ("fov 180", ("camera", "fov_y_deg"), 180, SceneError, ["camera.fov_y_deg", "< 180"]),
    ("width zero", ("camera", "width"), 0, SceneError, ["camera.width", ">= 1"]),
    ("width fraction", ("camera", "width"), 10.5, SceneError, ["camera.width", "integer"]),
    ("width absurd", ("camera", "width"), 10**7, SceneError, ["camera.width", "<= 16384"]),
    ("width bool", ("camera", "width"), True, SceneError, ["camera.width", "number"]),
    ("light type unknown", ("light", "type"), "spotlight", SceneError, ["light.type", "did you mean 'spot'"]),
    ("light missing position", ("light", "position"), DELETE, SceneError, ["light", "'position'"]),
    ("light unknown key", ("light", "intensty"), 1, SceneError, ["light.intensty", "did you mean 'intensity'"]),
    ("light key of other type", ("light", "half_extent"), 3, SceneError, ["half_extent", "spot light"]),
    ("light size negative", ("light", "size"), -0.5, SceneError, ["light.size", ">= 0"]),
    ("light resolution zero", ("light", "resolution"), 0, SceneError, ["light.resolution", ">= 1"]),
    ("light far below near", ("light", "far"), 0.1, SceneError, ["light.far"]),
    ("light up parallel", ("light", "up"), [-2, -4, -1], SceneError, ["light", "parallel"]),
    ("intensity negative", ("light", "intensity"), -1, SceneError, ["light.intensity", ">= 0"]),
    ("meshes not a list", ("meshes",), {"primitive": "plane"}, SceneError, ["meshes", "list"]),
    ("mesh unknown primitive", ("meshes", 0, "primitive"), "cube", SceneError, ["meshes[0].primitive", "unknown primitive"]),
    ("mesh both path and primitive", ("meshes", 0, "path"), "x.obj", SceneError, ["meshes[0]", "exactly one"]),
    ("mesh unknown key", ("meshes", 1, "extent"), [1, 1, 1], SceneError, ["meshes[1].extent", "did you mean 'extents'"]),
    ("plane size zero", ("meshes", 0, "size"), 0, SceneError, ["meshes[0].size", "> 0"]),
    ("box extents negative", ("meshes", 1, "extents"), [1, -1, 1], SceneError, ["meshes[1].extents", "> 0"]),
    ("param of other primitive", ("meshes", 1, "radius"), 1, SceneError, ["meshes[1].radius", "does not apply"]),
    ("transform bad matrix", ("meshes", 1, "transform"), [[1, 0], [0, 1]], SceneError, ["meshes[1].transform", "4 rows"]),
    ("transform singular", ("meshes", 1, "transform"), [[0] * 4] * 4, SceneError, ["meshes[1].transform", "singular"]),
    ("transform zero scale", ("meshes", 1, "transform"), {"scale": 0}, SceneError, ["scale", "must not be zero"]),
    ("transform unknown key", ("meshes", 1, "transform"), {"rotate": [0, 1, 0]}, SceneError, ["did you mean 'rotate_deg'"]),
    ("albedo out of range", ("meshes", 1, "albedo"), [2, 0, 0], SceneError, ["meshes[1].albedo", "[0, 1]"]),
    ("smooth not bool", ("meshes", 1, "smooth"), "yes", SceneError, ["meshes[1].smooth", "true or false"]),
    ("mesh file missing", ("meshes", 1), {"path": "no_such_mesh.obj"}, MeshError, ["meshes[1]", "not found", "no_such_mesh.obj"]),
    ("params unknown technique", ("params",), {"pfc": {}}, ParameterError, ["unknown technique 'pfc'", "did you mean 'pcf'"]),
    ("params unknown parameter", ("params",), {"pcf": {"kernel_size": 3}}, ParameterError, ["no parameter 'kernel_size'"]),
    ("params even size", ("params",), {"pcf": {"size": 4}}, ParameterError, ["pcf.size", "odd"]),
    ("subdivisions absurd", ("meshes", 1), {"primitive": "icosphere", "subdivisions": 30}, SceneError, ["subdivisions", "<= 8"]),
]


@pytest.mark.parametrize("case", SCENE_CASES, ids=[c[0] for c in SCENE_CASES])
def test_bad_scene_documents(case, tmp_path):
    _, path, value, exc_class, words = case
    with pytest.raises(exc_class) as info:
        sl.scene_from_dict(with_change(path, value), source=str(tmp_path / "scene.json"), base_dir=tmp_path)
    message = str(info.value)
    assert "\n" not in message
    for word in words:
        assert word in message, message
    assert isinstance(info.value, ShadowlabError)


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


FILE_CASES = [
    ("missing scene file", None, None, SceneError, ["scene file not found"]),
    ("invalid JSON", "scene.json", '{"camera": {"eye": [1, 2, 3],\n  "target": }', SceneError, ["invalid JSON", "line 2", "column"]),
    ("invalid TOML", "scene.toml", "[camera]\neye = [1, 2, 3\n", SceneError, ["invalid TOML", "line"]),
    ("unknown extension", "scene.yaml", "camera: {}", SceneError, ["unknown scene file type"]),
    ("not utf-8", "scene.json", b"\xff\xfe\x00garbage", SceneError, ["cannot read scene file"]),
]


@pytest.mark.parametrize("case", FILE_CASES, ids=[c[0] for c in FILE_CASES])
def test_bad_scene_files(case, tmp_path):
    _, name, content, exc_class, words = case
    if name is None:
        path = tmp_path / "absent.json"
    elif isinstance(content, bytes):
        path = tmp_path / name
        path.write_bytes(content)
    else:
        path = write(tmp_path, name, content)
    with pytest.raises(exc_class) as info:
        sl.load_scene(path)
    for word in words:
        assert word in str(info.value), str(info.value)


MESH_CASES = [
    ("NaN vertex", "v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n", MeshError, ["meshes[1]", "NaN or infinite"]),
    ("inf vertex", "v 0 0 0\nv 1 0 0\nv inf 1 0\nf 1 2 3\n", MeshError, ["meshes[1]", "NaN or infinite"]),
    ("no faces", "v 0 0 0\nv 1 0 0\n", MeshError, ["meshes[1]", "no triangles"]),
    ("garbage", "this is not a mesh\n\x00\x01", MeshError, ["meshes[1]"]),
    ("all degenerate", "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n", MeshError, ["meshes[1]", "degenerate"]),
]


@pytest.mark.parametrize("case", MESH_CASES, ids=[c[0] for c in MESH_CASES])
def test_bad_mesh_files(case, tmp_path):
    _, text, exc_class, words = case
    write(tmp_path, "m.obj", text)
    data = with_change(("meshes", 1), {"path": "m.obj"})
    with pytest.raises(exc_class) as info:
        sl.scene_from_dict(data, source="s.json", base_dir=tmp_path)
    for word in words:
        assert word in str(info.value), str(info.value)


def test_out_of_range_face_index_is_named():
    with pytest.raises(MeshError, match=r"triangle 1 has a vertex index out of range"):
        sl.build_mesh(np.eye(3), np.array([[0, 1, 2], [0, 1, 7]]), np.eye(4), np.ones(3), True, "m",
                      _where("meshes[0]"))


def _where(text):
    return Where("s.json", [text])


def test_degenerate_triangles_are_skipped_counted_and_reported(tmp_path):
    # Two good triangles, one with a repeated index, one with zero area (collinear).
    write(tmp_path, "m.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 2 0 0\nv 1 1 0\n"
                             "f 1 2 3\nf 2 5 3\nf 1 1 2\nf 1 2 4\n")
    scene = sl.scene_from_dict(with_change(("meshes", 1), {"path": "m.obj"}), base_dir=tmp_path)
    assert scene.meshes[1].degenerate_skipped == 2
    assert len(scene.meshes[1].faces) == 2
    from shadowlab.pipeline import meta_for, render

    info = render(scene, "hard")[4]
    meta = meta_for(scene, info)
    assert meta["scene"]["degenerate_triangles_skipped"] == 2
    assert meta["scene"]["meshes"][1]["degenerate_triangles_skipped"] == 2


TECHNIQUE_CASES = [
    ("unknown technique", "pcf5", {}, ["unknown technique 'pcf5'", "did you mean 'pcf'"]),
    ("unknown parameter", "bias", {"constant": 0.1}, ["no parameter 'constant'", "did you mean 'constant_bias'"]),
    ("negative bias", "bias", {"constant_bias": -0.001}, ["bias.constant_bias", ">= 0"]),
    ("negative slope", "bias", {"slope_bias": -1}, ["bias.slope_bias", ">= 0"]),
    ("even PCF size", "pcf", {"size": 4}, ["pcf.size", "odd"]),
    ("zero PCF size", "pcf", {"size": 0}, ["pcf.size", ">= 1"]),
    ("fractional PCF size", "pcf", {"size": 2.5}, ["pcf.size", "integer"]),
    ("unknown kernel", "pcf", {"kernel": "gauss"}, ["pcf.kernel", "one of"]),
    ("zero samples", "pcf", {"kernel": "vogel", "samples": 0}, ["pcf.samples", ">= 1"]),
    ("negative light size", "pcss", {"light_size": -1}, ["pcss.light_size", ">= 0"]),
    ("zero blocker samples", "pcss", {"blocker_samples": 0}, ["pcss.blocker_samples", ">= 1"]),
    ("zero filter samples", "pcss", {"filter_samples": 0}, ["pcss.filter_samples", ">= 1"]),
    ("NaN parameter", "bias", {"constant_bias": float("nan")}, ["bias.constant_bias", "finite"]),
    ("string for number", "bias", {"constant_bias": "small"}, ["bias.constant_bias", "number"]),
    ("bool option wrong", "pcf", {"rotate": "maybe"}, ["pcf.rotate", "true or false"]),
    ("second depth variant", "second_depth", {"variant": "woo"}, ["second_depth.variant", "one of"]),
    ("vsm even blur", "vsm", {"blur": 4}, ["vsm.blur", "odd"]),
    ("vsm bleed 1", "vsm", {"light_bleed_reduction": 1.0}, ["light_bleed_reduction", "<= 0.999"]),
    ("esm zero exponent", "esm", {"exponent": 0}, ["esm.exponent", "> 0"]),
    ("hard takes none", "hard", {"constant_bias": 0.1}, ["technique 'hard' has no parameter", "none"]),
    ("huge seed", "pcf", {"kernel": "vogel", "seed": 2**64}, ["pcf.seed", "<= 2147483647"]),
    ("absurd sample count", "pcss", {"filter_samples": 1e20}, ["pcss.filter_samples", "<= 4096"]),
]


@pytest.fixture(scope="module")
def tiny_buffers():
    scene = sl.scene_from_dict(BASE)
    return sl.render_gbuffer(scene), sl.render_shadow_map(scene)


@pytest.mark.parametrize("case", TECHNIQUE_CASES, ids=[c[0] for c in TECHNIQUE_CASES])
def test_bad_technique_arguments(case, tiny_buffers):
    _, name, params, words = case
    gb, sm = tiny_buffers
    with pytest.raises(ParameterError) as info:
        sl.visibility(gb, sm, name, **params)
    for word in words:
        assert word in str(info.value), str(info.value)


def test_memory_is_checked_before_allocating(monkeypatch):
    from shadowlab.core import buffers

    scene = sl.scene_from_dict(with_change(("light", "resolution"), 16384))
    monkeypatch.setattr(buffers, "available_memory_bytes", lambda: 2 * 2**30)
    with pytest.raises(ResourceError, match=r"need \d+\.\d GiB, more than 80% of the 2\.0 GiB available"):
        sl.render_shadow_map(scene)


def test_rasterize_rejects_bad_arrays():
    view = np.eye(4)
    with pytest.raises(ParameterError, match="triangle 1 has a NaN"):
        sl.rasterize(np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 0, 0], [np.nan, 0, 0], [0, 1, 0]]], float),
                     view, view, 4, 4)
    with pytest.raises(ParameterError, match=r"\(T, 3, 3\)"):
        sl.rasterize(np.zeros((2, 3)), view, view, 4, 4)
    with pytest.raises(ParameterError, match="width"):
        sl.rasterize(np.zeros((0, 3, 3)), view, view, 0, 4)
    with pytest.raises(ParameterError, match="clip_from_view"):
        sl.rasterize(np.zeros((0, 3, 3)), view, np.full((4, 4), np.inf), 4, 4)


def test_visibility_rejects_wrong_objects(tiny_buffers):
    gb, sm = tiny_buffers
    with pytest.raises(ParameterError, match="expected a ShadowMap"):
        sl.visibility(gb, gb, "hard")


CLI_CASES = [
    ("missing scene", ["render", "{tmp}/nope.json", "--out", "{tmp}/o"], "scene file not found"),
    ("unknown technique", ["render", "{scene}", "--technique", "pcff", "--out", "{tmp}/o"], "did you mean 'pcf'"),
    ("bad --set", ["render", "{scene}", "-t", "pcf", "--set", "size", "--out", "{tmp}/o"],
     "--set expects KEY=VALUE or TECHNIQUE.KEY=VALUE, got 'size'"),
    ("out of range --set", ["render", "{scene}", "-t", "pcf", "--set", "size=4", "--out", "{tmp}/o"], "pcf.size must be odd"),
    ("--set of another technique", ["render", "{scene}", "-t", "pcf", "--set", "pcss.size=5", "--out", "{tmp}/o"],
     "--set 'pcss.size=5' is for technique 'pcss' but --technique is 'pcf'"),
    ("--set unknown parameter", ["render", "{scene}", "-t", "pcf", "--set", "pcf.sise=5", "--out", "{tmp}/o"],
     "no parameter 'sise' (did you mean 'size'?)"),
    ("export --set without --technique", ["export", "{scene}", "--set", "size=5", "--out", "{tmp}/o"],
     "--set needs --technique"),
    ("out is a file", ["render", "{scene}", "--out", "{scene}"], "exists and is not a folder"),
    ("bad threads", ["render", "{scene}", "--threads", "0", "--out", "{tmp}/o"], "--threads must be in"),
]


@pytest.mark.parametrize("case", CLI_CASES, ids=[c[0] for c in CLI_CASES])
def test_cli_bad_input_exits_2_with_one_line(case, tmp_path, capsys):
    _, argv, words = case
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps(BASE))
    argv = [a.format(tmp=tmp_path, scene=scene) for a in argv]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith("shadowlab: error: ") and words in err, err


def test_one_set_parser_for_both_syntaxes():
    """--set [TECHNIQUE.]KEY=VALUE: a bare KEY is --technique's; compare (no --technique) needs the prefix."""
    items = ["size=5", "pcf.kernel=box", "receiver_plane=false", "radius= 2.5 "]
    assert parse_set(items, "pcf") == {"pcf": {"size": 5, "kernel": "box", "receiver_plane": False, "radius": 2.5}}
    assert parse_set(["pcf.size=5", "bias.constant_bias=0.01", "pcf.size=7"]) == {
        "pcf": {"size": 7}, "bias": {"constant_bias": 0.01}}
    assert parse_set(None, "hard") == {}
    for items, technique, words in ((["size=5"], None, "names no technique"),
                                    (["pcss.size=5"], "pcf", "is for technique 'pcss'"),
                                    (["pcff.size=5"], None, "did you mean 'pcf'"),
                                    (["=5"], "pcf", "--set expects"), (["pcf.size.x=5"], None, "--set expects"),
                                    (["size=4"], "pcf", "pcf.size must be odd")):
        with pytest.raises(ParameterError, match=words):
            parse_set(items, technique)


def test_cli_in_a_real_process_gives_one_line_and_status_2(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(with_change(("meshes", 0, "size"), -3)))
    proc = subprocess.run([sys.executable, "-m", "shadowlab.cli", "render", str(bad), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "meshes[0].size" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "o").exists()


BAD_CASE_COUNT = len(SCENE_CASES) + len(FILE_CASES) + len(MESH_CASES) + len(TECHNIQUE_CASES) + len(CLI_CASES) + 6
