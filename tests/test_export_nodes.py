"""scene.glb carries the camera and the light as glTF nodes, cameras.json their poses in the
conventions of glTF, OpenGL scene graphs and three.js: checked against shadowlab's own view
and projection matrices with a hand-written glb parse and the glTF spec's formulas."""
from __future__ import annotations

import json
import math
import struct
from pathlib import Path

import numpy as np
import pytest

import shadowlab as sl
from shadowlab.measure.oracle import export_scene
from tests.scenes import grazing_scene

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"

pytest.importorskip("trimesh")


def _glb_json(path) -> dict:
    data = open(path, "rb").read()
    magic, version, length = struct.unpack_from("<III", data, 0)
    assert (magic, version, length) == (0x46546C67, 2, len(data))
    size, kind = struct.unpack_from("<II", data, 12)
    assert kind == 0x4E4F534A
    return json.loads(data[20:20 + size])


def _rotation(q) -> np.ndarray:
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _view_from_node(node) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = _rotation(node["rotation"])
    m[:3, 3] = node["translation"]
    return np.linalg.inv(m)


def _gltf_projection(p) -> np.ndarray:
    """The glTF 2.0 spec's finite perspective projection (Appendix: projection matrices)."""
    a, y, n, f = p["aspectRatio"], p["yfov"], p["znear"], p["zfar"]
    t = math.tan(0.5 * y)
    return np.array([[1 / (a * t), 0, 0, 0], [0, 1 / t, 0, 0],
                     [0, 0, (f + n) / (n - f), 2 * f * n / (n - f)], [0, 0, -1, 0]])


def _demo(tmp_path, light=None):
    doc = json.load(open(EXAMPLES / "demo.json"))
    if light:
        doc["light"] = light
    scene = sl.scene_from_dict(doc)
    export_scene(scene, tmp_path)
    return scene, _glb_json(tmp_path / "scene.glb"), json.load(open(tmp_path / "cameras.json"))


def test_glb_camera_node_reproduces_view_and_projection(tmp_path):
    scene, doc, _ = _demo(tmp_path)
    nodes = {n.get("name"): n for n in doc["nodes"]}
    cam_node = nodes["shadowlab_camera"]
    assert doc["nodes"].index(cam_node) in doc["scenes"][doc.get("scene", 0)]["nodes"]
    np.testing.assert_allclose(_view_from_node(cam_node), scene.camera.view_from_world, atol=1e-12)
    proj = _gltf_projection(doc["cameras"][cam_node["camera"]]["perspective"])
    np.testing.assert_allclose(proj, scene.camera.clip_from_view, rtol=1e-12, atol=1e-12)


def test_glb_spot_light_node_has_the_cone_and_direction(tmp_path):
    scene, doc, _ = _demo(tmp_path)
    assert "KHR_lights_punctual" in doc["extensionsUsed"]
    node = {n.get("name"): n for n in doc["nodes"]}["shadowlab_light"]
    light = doc["extensions"]["KHR_lights_punctual"]["lights"][node["extensions"]["KHR_lights_punctual"]["light"]]
    assert light["type"] == "spot"
    assert light["spot"]["outerConeAngle"] == pytest.approx(math.radians(scene.light.fov_y_deg) / 2, rel=1e-12)
    assert 0 <= light["spot"]["innerConeAngle"] < light["spot"]["outerConeAngle"]
    # A glTF light shines down its node's -Z: towards the shadow camera's target.
    direction = _rotation(node["rotation"]) @ [0, 0, -1]
    want = np.subtract(scene.light.target, scene.light.position)
    np.testing.assert_allclose(direction, want / np.linalg.norm(want), atol=1e-12)
    np.testing.assert_allclose(_view_from_node(node), scene.light.view_from_world[0], atol=1e-12)


def test_cameras_json_poses_agree_in_every_convention(tmp_path):
    scene, _, desc = _demo(tmp_path)
    poses = desc["camera"]["poses"]
    cam = scene.camera
    np.testing.assert_allclose(np.linalg.inv(poses["camera_to_world"]), cam.view_from_world, atol=1e-12)
    three = poses["threejs"]
    # three.js: the camera looks down its local -Z; position + quaternion + fov rebuild the view.
    forward = _rotation(three["quaternion"]) @ [0, 0, -1]
    want = np.subtract(cam.target, cam.eye)
    np.testing.assert_allclose(forward, want / np.linalg.norm(want), atol=1e-12)
    np.testing.assert_allclose(three["position"], cam.eye, atol=0)
    assert three["fov"] == cam.fov_y_deg and three["aspect"] == pytest.approx(cam.width / cam.height)
    gl = poses["opengl"]
    assert (gl["near"], gl["far"]) == (cam.near, cam.far)
    np.testing.assert_allclose(gl["world_from_view"], poses["camera_to_world"], atol=0)
    np.testing.assert_allclose(_gltf_projection(poses["gltf"]["perspective"]), cam.clip_from_view, atol=1e-12)


def test_directional_and_point_lights_export_as_punctual_lights(tmp_path):
    scene = grazing_scene(resolution=64, width=32, height=24)
    export_scene(scene, tmp_path / "d")
    doc = _glb_json(tmp_path / "d" / "scene.glb")
    node = {n.get("name"): n for n in doc["nodes"]}["shadowlab_light"]
    assert doc["extensions"]["KHR_lights_punctual"]["lights"][0]["type"] == "directional"
    np.testing.assert_allclose(_view_from_node(node), scene.light.view_from_world[0], atol=1e-12)
    desc = json.load(open(tmp_path / "d" / "cameras.json"))
    h = scene.light.half_extent
    assert desc["light"]["poses"]["threejs"]["shadow"]["left"] == -h
    _, doc, _ = _demo(tmp_path / "p", light={"type": "point", "position": [0, 5, 0], "near": 0.5, "far": 20,
                                              "resolution": 64})
    node = {n.get("name"): n for n in doc["nodes"]}["shadowlab_light"]
    assert doc["extensions"]["KHR_lights_punctual"]["lights"][0]["type"] == "point"
    assert node["translation"] == [0.0, 5.0, 0.0]


def test_glb_triangles_are_unchanged_by_the_nodes(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    scene, _, _ = _demo(tmp_path)
    loaded = trimesh.load(str(tmp_path / "scene.glb"), force="mesh", process=False)
    tris = np.asarray(loaded.vertices)[np.asarray(loaded.faces)]
    np.testing.assert_allclose(tris, scene.triangles().astype(np.float32), atol=0)


def test_export_with_an_engine_preset_describes_it(tmp_path):
    import subprocess
    import sys
    run = lambda *a: subprocess.run([sys.executable, "-m", "shadowlab.cli", "export", str(EXAMPLES / "demo.json"),  # noqa: E731
                                     *a], capture_output=True, text=True, timeout=300)
    proc = run("-t", "three-pcfsoft", "--out", str(tmp_path / "e"))
    assert proc.returncode == 0, proc.stderr
    doc = json.load(open(tmp_path / "e" / "cameras.json"))
    assert doc["engine_filter"]["name"] == "three-pcfsoft" and doc["engine_filter"]["light_pass"]["faces"] == "back"
    assert len(doc["engine_filter"]["lookup"]["offsets"]) == 9
    proc = run("-t", "three-pcx", "--out", str(tmp_path / "x"))
    assert proc.returncode == 2 and "unknown technique 'three-pcx'" in proc.stderr and not (tmp_path / "x").exists()
