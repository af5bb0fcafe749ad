"""Export: what shadowlab rasterizes, for another renderer to draw the same thing.

:func:`export_scene` writes the exact triangle soup (``scene.glb``, float32 as glTF
requires, and ``scene.obj`` with 17 significant digits, so float64 round-trips exactly) and
``cameras.json`` (:func:`export_description`: every matrix, viewport, depth range,
technique parameter with its unit, and the sample patterns of :func:`sample_patterns`).
"""
from __future__ import annotations

import numpy as np

from ...vocab.constants import CUBE_FACE_NAMES, LIGHT_TYPE_CODES, POINT, __version__
from ...vocab.errors import ParameterError
from ...vocab.params import TECHNIQUE_PARAMS, check_params, technique_names
from ...vocab.patterns import PIXEL_HASH_GLSL, grid_taps, pixel_hash_vectors, poisson_disk, vogel_disk
from ...core.cascaded import cascade_matrices
from ...core.encoders import json_bytes
from ...core.files import OutputSet
from ...core.scene import describe_camera, describe_light
from .poses import add_camera_and_light, camera_poses, light_poses

EXPORT_FORMAT = "shadowlab-oracle-export"
# Version of the oracle's documents (cameras.json and check.json).
EXPORT_VERSION = 1
# Significant digits of the OBJ export: 17 round-trips every float64 exactly.
OBJ_DIGITS = 17
GLB_NAME, OBJ_NAME, CAMERAS_NAME = "scene.glb", "scene.obj", "cameras.json"


def soup_mesh(scene):
    """The scene's triangle soup as one trimesh.Trimesh: vertex 3t + k is corner k of
    triangle t (no welding, no reordering), with the shading normals as vertex normals."""
    import trimesh

    tris = scene.triangles()
    count = len(tris)
    return trimesh.Trimesh(vertices=tris.reshape(-1, 3), faces=np.arange(3 * count).reshape(count, 3),
                           vertex_normals=scene.corner_normals().reshape(-1, 3), process=False)


def glb_bytes(scene) -> bytes:
    """glTF 2.0 binary of the soup (float32 positions and normals, one mesh node) with the camera
    (a glTF camera node) and the light (a KHR_lights_punctual node), see :mod:`.poses`."""
    import trimesh

    soup = trimesh.Scene()
    soup.add_geometry(soup_mesh(scene), geom_name="shadowlab_soup", node_name="shadowlab_soup")
    return add_camera_and_light(soup.export(file_type="glb"), scene.camera, scene.light)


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
    point = LIGHT_TYPE_CODES[scene.light.type] == POINT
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


def cascades_description(light, camera) -> dict:
    """The ``light.cascades`` entry of cameras.json: the table, the split distances and each
    cascade's matrices (the light's own matrices are then only its axes and depth slab)."""
    m = cascade_matrices(light, camera)
    return {**light.cascades.document(), "split_distances": m.split_distances.tolist(),
            "rule": "cascade i covers view distances [split_distances[i], split_distances[i + 1]) along the "
                    "camera's view axis ('depth' select) or is the first map containing the point "
                    "('projection'); its shadow map is rendered with its own view_from_world and clip_from_view",
            "cascade": [{"view_from_world": _matrix(v), "clip_from_view": _matrix(p), "clip_from_world": _matrix(p @ v),
                         "half_extent": float(h), "texel_world": float(t)}
                        for v, p, h, t in zip(m.view_from_world, m.clip_from_view, m.half_extent, m.texel_world)]}


def export_description(scene, technique: str | None = None, overrides: dict | None = None) -> dict:
    """The ``cameras.json`` document of a scene (see docs/oracle.md)."""
    cam, light = scene.camera, scene.light
    point = LIGHT_TYPE_CODES[light.type] == POINT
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
        view_from_world=[_matrix(v) for v in views] if point else _matrix(views[0]),
        clip_from_view=_matrix(light_proj),
        clip_from_world=([_matrix(light_proj @ v) for v in views] if point
                         else _matrix(light_proj @ views[0])),
        viewport=[0, 0, light.resolution, light.resolution], poses=light_poses(light))
    if light.cascades is not None:
        light_out["cascades"] = cascades_description(light, cam)
    if point:
        light_out["face_names"] = list(CUBE_FACE_NAMES)
        light_out["face_rule"] = ("a point P goes to the face of the major axis of P - position (GL order "
                                  "+X -X +Y -Y +Z -Z), ties to the lower face index")
    camera_out = dict(describe_camera(cam))
    camera_out.update(view_from_world=_matrix(cam.view_from_world), clip_from_view=_matrix(cam.clip_from_view),
                      clip_from_world=_matrix(cam.clip_from_world), viewport=[0, 0, cam.width, cam.height],
                      poses=camera_poses(cam))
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
                              "in shadowlab's order; NORMAL = shading normals; nodes 'shadowlab_camera' (glTF "
                              "camera) and 'shadowlab_light' (KHR_lights_punctual)"},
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


def export_scene(scene, out_dir, technique: str | None = None, overrides: dict | None = None,
                 engine_filter=None) -> list:
    """Write scene.glb, scene.obj and cameras.json into ``out_dir`` as one set
    (shadowlab.core.files; everything is computed first); returns the paths. With an
    ``engine_filter`` (EngineFilter), cameras.json also describes it (key ``engine_filter``)."""
    scene.require_triangles("export")
    if technique is not None:
        check_params(technique, dict(overrides or {}))
    elif overrides:
        raise ParameterError("--set needs --technique (which technique the parameters are for)")
    files = {GLB_NAME: glb_bytes(scene), OBJ_NAME: obj_text(scene).encode(),
             CAMERAS_NAME: json_bytes(dict(export_description(scene, technique, overrides),
                                           **({"engine_filter": engine_filter.describe()} if engine_filter else {})))}
    with OutputSet(out_dir, "export", names=tuple(files)) as out:
        for name, data in files.items():
            out.write_bytes(name, data)
    return out.paths
