"""Camera matrices, exactly as the fixed-function OpenGL utilities define them.

All matrices are 4x4 float64 for column vectors (``p' = M @ [x, y, z, 1]``) and are
named target-from-source: ``view_from_world``, ``clip_from_view``, ``clip_from_world``.
View space is right-handed and looks down -Z (gluLookAt); clip space is OpenGL's,
with NDC z in [-1, 1].
"""
from __future__ import annotations

import numpy as np

from .errors import SceneError

# Two directions closer than this (|sin| of the angle between them) count as parallel.
PARALLEL_SIN_TOLERANCE = 1e-9

# Cube-map faces in GL order (+X, -X, +Y, -Y, +Z, -Z): (view direction, up), as in the
# GL spec's cube-map face selection table (the up vectors are -Y except for +/-Y faces).
CUBE_FACE_AXES = (
    ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0)),
    ((-1.0, 0.0, 0.0), (0.0, -1.0, 0.0)),
    ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    ((0.0, -1.0, 0.0), (0.0, 0.0, -1.0)),
    ((0.0, 0.0, 1.0), (0.0, -1.0, 0.0)),
    ((0.0, 0.0, -1.0), (0.0, -1.0, 0.0)),
)


def look_at_basis(eye, target, up):
    """Return the (right, true_up, forward) unit vectors of gluLookAt, in world space.

    ``forward`` points from ``eye`` towards ``target``; raises SceneError if the view
    direction has zero length or is parallel to ``up``.
    """
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    forward = target - eye
    length = np.linalg.norm(forward)
    if np.isinf(length):
        raise SceneError("eye and target are too far apart: the view direction's length overflows")
    if not np.isfinite(length) or length == 0.0:
        raise SceneError("eye and target coincide: the view direction has zero length")
    forward = forward / length
    up_length = np.linalg.norm(up)
    if np.isinf(up_length):
        raise SceneError("up vector is too long: its length overflows")
    if not np.isfinite(up_length):
        raise SceneError("up vector is not finite")
    if up_length == 0.0:
        raise SceneError("up vector has zero length")
    right = np.cross(forward, up / up_length)
    sin = np.linalg.norm(right)
    if sin < PARALLEL_SIN_TOLERANCE:
        raise SceneError("up vector is parallel to the view direction")
    right = right / sin
    true_up = np.cross(right, forward)
    return right, true_up, forward


def look_at(eye, target, up) -> np.ndarray:
    """gluLookAt: the ``view_from_world`` matrix of a camera at ``eye`` looking at ``target``."""
    right, true_up, forward = look_at_basis(eye, target, up)
    eye = np.asarray(eye, dtype=np.float64)
    view_from_world = np.eye(4)
    view_from_world[0, :3] = right
    view_from_world[1, :3] = true_up
    view_from_world[2, :3] = -forward
    view_from_world[:3, 3] = -view_from_world[:3, :3] @ eye
    return view_from_world


def perspective(fov_y_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    """gluPerspective: the ``clip_from_view`` matrix (vertical field of view in degrees)."""
    f = 1.0 / np.tan(np.radians(fov_y_deg) / 2.0)
    clip_from_view = np.zeros((4, 4))
    clip_from_view[0, 0] = f / aspect
    clip_from_view[1, 1] = f
    clip_from_view[2, 2] = (far + near) / (near - far)
    clip_from_view[2, 3] = 2.0 * far * near / (near - far)
    clip_from_view[3, 2] = -1.0
    return clip_from_view


def ortho(left: float, right: float, bottom: float, top: float, near: float, far: float) -> np.ndarray:
    """glOrtho: the ``clip_from_view`` matrix of an orthographic box."""
    clip_from_view = np.eye(4)
    clip_from_view[0, 0] = 2.0 / (right - left)
    clip_from_view[1, 1] = 2.0 / (top - bottom)
    clip_from_view[2, 2] = -2.0 / (far - near)
    clip_from_view[0, 3] = -(right + left) / (right - left)
    clip_from_view[1, 3] = -(top + bottom) / (top - bottom)
    clip_from_view[2, 3] = -(far + near) / (far - near)
    return clip_from_view


def cube_face_views(position) -> np.ndarray:
    """The six ``view_from_world`` matrices of a cube map centred at ``position``, GL face order."""
    position = np.asarray(position, dtype=np.float64)
    return np.stack([look_at(position, position + np.array(d), np.array(u)) for d, u in CUBE_FACE_AXES])


def window_depth_from_view_depth(view_depth, clip_from_view: np.ndarray):
    """Window depth in [0, 1] of points at positive distance ``view_depth`` along -Z of view space."""
    z_view = -np.asarray(view_depth, dtype=np.float64)
    z_clip = clip_from_view[2, 2] * z_view + clip_from_view[2, 3]
    w_clip = clip_from_view[3, 2] * z_view + clip_from_view[3, 3]
    return 0.5 * z_clip / w_clip + 0.5
