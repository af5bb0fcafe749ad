"""Camera paths for ``shadowlab stability``: a JSON file of poses, or a straight dolly.

A path file is a JSON object with one key, ``frames``: a list of at least two poses, each
``{"eye": [x, y, z], "target": [x, y, z], "up": [x, y, z]}`` in world units (``up`` may be
left out: the scene camera's). Every other camera setting (field of view, image size, near
and far) is the scene's. Each pose is checked as a scene file's camera is (eye != target,
up not parallel to the view direction, coordinates finite), and an error names the file and
the frame (``path.json: frames[3].eye: ...``).

:func:`dolly_path` makes the straight path of ``--dolly DX,DY,DZ --frames N``: frame i moves
the scene camera's eye and target by ``i * (DX, DY, DZ)`` (a step per frame, world units),
keeping its orientation.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ..vocab.constants import MAX_SCENE_FILE_BYTES
from ..vocab.errors import ParameterError, escape, show
from ..core.document import Where, check_keys, parse_json, read_regular_file
from ..core.scene import Camera, read_camera

#: A path has at least this many frames (one consecutive pair).
MIN_FRAMES = 2
#: The keys of one pose in a path file.
POSE_KEYS = ("eye", "target", "up")


def _camera_document(camera: Camera) -> dict:
    """The scene-document form of ``camera``'s settings that a pose does not change."""
    return {"fov_y_deg": camera.fov_y_deg, "width": camera.width, "height": camera.height, "near": camera.near,
            "far": camera.far, "up": np.asarray(camera.up).tolist()}


def poses_to_cameras(poses, camera: Camera, source=None) -> list:
    """Cameras of ``poses`` (a list of pose objects, as in a path file) with ``camera``'s other
    settings; errors name ``source`` and ``frames[i]``. At least :data:`MIN_FRAMES` poses."""
    where = Where(source, ("frames",))
    if not isinstance(poses, list):
        where.fail(f"must be a list of camera poses, got {type(poses).__name__}", ParameterError)
    if len(poses) < MIN_FRAMES:
        where.fail(f"a camera path needs at least {MIN_FRAMES} frames (one pair to compare), got {len(poses)}",
                   ParameterError)
    base = _camera_document(camera)
    cameras = []
    for i, pose in enumerate(poses):
        w = where / i
        check_keys(pose, POSE_KEYS, ("eye", "target"), w)
        cameras.append(Camera(**read_camera({**base, **pose}, w)))
    return cameras


def read_path(path, camera: Camera) -> list:
    """The cameras of the path file ``path`` (module docstring), with ``camera``'s other settings."""
    data = parse_json(read_regular_file(path, "camera path file", MAX_SCENE_FILE_BYTES, ParameterError)
                      .decode("utf-8", errors="replace"), path)
    check_keys(data, ("frames",), ("frames",), Where(path))
    return poses_to_cameras(data["frames"], camera, path)


def parse_dolly(text) -> np.ndarray:
    """``--dolly DX,DY,DZ`` -> (3,) float64 step per frame (world units)."""
    parts = str(text).split(",")
    try:
        step = [float(p) for p in parts]
    except ValueError:
        step = []
    if len(step) != 3 or not all(math.isfinite(v) for v in step):
        raise ParameterError(f"--dolly expects DX,DY,DZ (three finite numbers, world units per frame), got "
                             f"{show(escape(str(text)))}")
    return np.array(step)


def dolly_path(camera: Camera, step, frames: int) -> list:
    """``frames`` cameras: ``camera`` with eye and target moved by ``i * step`` (i = 0 .. frames - 1)."""
    if isinstance(frames, bool) or not isinstance(frames, (int, np.integer)) or frames < MIN_FRAMES:
        raise ParameterError(f"--frames must be an integer >= {MIN_FRAMES}, got {show(frames)}")
    step = np.asarray(step, dtype=np.float64)
    if step.shape != (3,) or not np.all(np.isfinite(step)):
        raise ParameterError(f"the dolly step must be 3 finite numbers, got {show(step.tolist())}")
    base = _camera_document(camera)
    where = Where("--dolly")
    return [Camera(**read_camera({**base, "eye": (camera.eye + i * step).tolist(),
                                  "target": (camera.target + i * step).tolist()}, where / f"frame {i}"))
            for i in range(int(frames))]


def describe_pose(camera: Camera) -> dict:
    """A camera's pose in the path file's form (stability.json lists every frame's)."""
    return {"eye": np.asarray(camera.eye).tolist(), "target": np.asarray(camera.target).tolist(),
            "up": np.asarray(camera.up).tolist()}


def with_camera(scene, camera: Camera):
    """``scene`` seen by ``camera`` (everything else shared)."""
    return replace(scene, camera=camera)


__all__ = ["read_path", "poses_to_cameras", "parse_dolly", "dolly_path", "describe_pose", "with_camera",
           "MIN_FRAMES", "POSE_KEYS"]
