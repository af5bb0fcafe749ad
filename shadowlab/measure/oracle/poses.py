"""The camera and the light in the conventions other tools use, and as glTF nodes.

:func:`camera_poses` / :func:`light_poses` give the camera-to-world pose, vertical field of
view, aspect and depth range as glTF (node translation + rotation quaternion [x, y, z, w],
camera ``yfov`` in radians), as an OpenGL-style scene graph (4 x 4 ``world_from_view``, eye /
target / up, fovy in degrees) and as three.js (``position``, ``quaternion`` [x, y, z, w],
``fov`` in degrees, vertical). All three look down the node's -Z with +Y up, as shadowlab's
view space does, so the rotation is the same in every convention.

:func:`add_camera_and_light` adds both to a glb as nodes (glTF camera; KHR_lights_punctual
light, a spot light's cone from its field of view).
"""
from __future__ import annotations

import json
import math
import struct

import numpy as np

GLB_MAGIC, GLB_VERSION, JSON_CHUNK, BIN_CHUNK = 0x46546C67, 2, 0x4E4F534A, 0x004E4942
CAMERA_NODE, LIGHT_NODE = "shadowlab_camera", "shadowlab_light"
# glTF's spot cone must have inner < outer: the inner cone is this fraction of the outer one
# (a near-hard edge; shadowlab's spot light has no falloff inside its frustum).
INNER_CONE_FRACTION = 0.999


def quaternion_xyzw(rotation: np.ndarray) -> list:
    """Unit quaternion [x, y, z, w] (w >= 0) of a 3 x 3 rotation matrix (Shepperd's method)."""
    m = np.asarray(rotation, dtype=np.float64)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    q = np.array(q) / np.linalg.norm(q)
    return (q if q[3] >= 0 else -q).tolist()


def _pose(world_from_view: np.ndarray, position) -> dict:
    """Node translation (the given position, exact) and rotation of a camera-to-world matrix."""
    m = np.asarray(world_from_view, dtype=np.float64)
    return {"translation": [float(x) for x in position], "rotation": quaternion_xyzw(m[:3, :3])}


def camera_poses(camera) -> dict:
    """The camera in glTF, OpenGL scene-graph and three.js conventions (see the module doc)."""
    world_from_view = np.linalg.inv(camera.view_from_world)
    pose = _pose(world_from_view, camera.eye)
    aspect = camera.width / camera.height
    return {
        "camera_to_world": world_from_view.tolist(),
        "gltf": {"translation": pose["translation"], "rotation": pose["rotation"],
                 "perspective": {"yfov": math.radians(camera.fov_y_deg), "aspectRatio": aspect,
                                 "znear": camera.near, "zfar": camera.far}},
        "opengl": {"world_from_view": world_from_view.tolist(), "eye": list(map(float, camera.eye)),
                   "target": list(map(float, camera.target)), "up": list(map(float, camera.up)),
                   "fovy_deg": camera.fov_y_deg, "aspect": aspect, "near": camera.near, "far": camera.far},
        "threejs": {"position": pose["translation"], "quaternion": pose["rotation"], "fov": camera.fov_y_deg,
                    "aspect": aspect, "near": camera.near, "far": camera.far,
                    "note": "PerspectiveCamera(fov, aspect, near, far); set position and quaternion (x, y, z, w), "
                            "then updateProjectionMatrix()"},
    }


def light_poses(light) -> dict:
    """The light (and its shadow camera) in glTF, OpenGL scene-graph and three.js conventions;
    a point light's pose has no rotation (its six cube faces are in ``view_from_world``)."""
    world_from_view = np.linalg.inv(light.view_from_world[0]) if light.type != "point" else np.eye(4)
    if light.type == "point":
        world_from_view[:3, 3] = light.position
    pose = _pose(world_from_view, light.position)
    gltf = {"translation": pose["translation"], "rotation": pose["rotation"], "type": light.type}
    three = {"position": pose["translation"], "quaternion": pose["rotation"],
             "shadow": {"near": light.near, "far": light.far, "mapSize": light.resolution}}
    if light.type == "spot":
        half = math.radians(light.fov_y_deg) / 2.0
        gltf["spot"] = {"innerConeAngle": INNER_CONE_FRACTION * half, "outerConeAngle": half}
        three.update(type="SpotLight", angle=half, penumbra=0.0, target=list(map(float, light.target)),
                     note="SpotLight: shadow camera fov = 2 angle (degrees), aspect 1, near/far from shadow")
    elif light.type == "directional":
        h = light.half_extent
        three.update(type="DirectionalLight", target=list(map(float, light.target)),
                     note="DirectionalLight: shines from position towards target; shadow camera is an "
                          "OrthographicCamera(left, right, top, bottom, near, far)")
        three["shadow"].update(left=-h, right=h, top=h, bottom=-h)
    else:
        three.update(type="PointLight", note="PointLight: six 90-degree faces; three's cube layout is its own")
    return {"light_to_world": world_from_view.tolist(), "gltf": gltf,
            "opengl": {"world_from_view": world_from_view.tolist(), "near": light.near, "far": light.far},
            "threejs": three}


def _chunks(data: bytes):
    magic, version, length = struct.unpack_from("<III", data, 0)
    if magic != GLB_MAGIC or version != GLB_VERSION or length != len(data):
        raise ValueError("not a glTF 2.0 binary")
    out, offset = [], 12
    while offset < length:
        size, kind = struct.unpack_from("<II", data, offset)
        out.append((kind, data[offset + 8:offset + 8 + size]))
        offset += 8 + size
    return out


def read_glb(data: bytes):
    """(JSON document, BIN chunk bytes or b'') of a glb."""
    chunks = _chunks(data)
    doc = json.loads(chunks[0][1].decode("utf-8"))
    binary = next((c for k, c in chunks[1:] if k == BIN_CHUNK), b"")
    return doc, binary


def write_glb(doc: dict, binary: bytes) -> bytes:
    """A glb of a JSON document and a BIN chunk (each padded to 4 bytes: spaces, zeros)."""
    text = json.dumps(doc, separators=(",", ":")).encode("utf-8")
    text += b" " * (-len(text) % 4)
    binary = binary + b"\0" * (-len(binary) % 4)
    body = struct.pack("<II", len(text), JSON_CHUNK) + text
    if binary:
        body += struct.pack("<II", len(binary), BIN_CHUNK) + binary
    return struct.pack("<III", GLB_MAGIC, GLB_VERSION, 12 + len(body)) + body


def add_camera_and_light(glb: bytes, camera, light) -> bytes:
    """The glb with the camera (a glTF perspective camera) and the light (KHR_lights_punctual)
    as nodes of its default scene."""
    doc, binary = read_glb(glb)
    cam, lit = camera_poses(camera)["gltf"], light_poses(light)["gltf"]
    doc.setdefault("cameras", []).append({"type": "perspective", "name": CAMERA_NODE,
                                          "perspective": cam["perspective"]})
    punctual = {"type": lit["type"], "name": LIGHT_NODE, "color": [1.0, 1.0, 1.0], "intensity": light.intensity}
    if "spot" in lit:
        punctual["spot"] = lit["spot"]
    lights = doc.setdefault("extensions", {}).setdefault("KHR_lights_punctual", {}).setdefault("lights", [])
    lights.append(punctual)
    used = doc.setdefault("extensionsUsed", [])
    if "KHR_lights_punctual" not in used:
        used.append("KHR_lights_punctual")
    nodes = doc.setdefault("nodes", [])
    nodes.append({"name": CAMERA_NODE, "camera": len(doc["cameras"]) - 1, "translation": cam["translation"],
                  "rotation": cam["rotation"]})
    nodes.append({"name": LIGHT_NODE, "translation": lit["translation"], "rotation": lit["rotation"],
                  "extensions": {"KHR_lights_punctual": {"light": len(lights) - 1}}})
    scenes = doc.setdefault("scenes", [{"nodes": []}])
    scene = scenes[doc.get("scene", 0)]
    scene.setdefault("nodes", []).extend([len(nodes) - 2, len(nodes) - 1])
    return write_glb(doc, binary)
