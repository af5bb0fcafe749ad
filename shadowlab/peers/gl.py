"""GL plumbing shared by the llvmpipe peers (:mod:`.llvmpipe`, :mod:`.llvmpipe_shadows`).

* :func:`create_gl_context`: the one place moderngl is imported, so every
  ``shadowlab.peers`` module imports without it; no moderngl or no Mesa EGL is
  :class:`GLUnavailable` (a :class:`~shadowlab.ShadowlabError`, one line).
* Input validation (:func:`as_triangles`, :func:`as_matrix`, :func:`as_size`), flat
  face normals, uniform upload (:func:`write_matrix`, :func:`set_uniform`) and
  texture read-back flipped to row 0 at the top (:func:`read_texture`).
* :class:`GLGeometry`: one triangle soup in GL buffers (positions, optional vertex
  normals, flat face normals), the handle both peers take.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from ..vocab.errors import ShadowlabError

__all__ = ["GLUnavailable", "GLGeometry", "require_moderngl", "create_gl_context", "as_triangles", "as_matrix",
           "as_size", "flat_face_normals", "write_matrix", "set_uniform", "read_texture", "GL_INSTALL_HINT",
           "REQUIRED_GL_VERSION", "CLEAR_DEPTH", "VERTS_PER_TRIANGLE"]

REQUIRED_GL_VERSION = 330
CLEAR_DEPTH = 1.0  # empty depth (far plane in window coordinates)
VERTS_PER_TRIANGLE = 3
_COORDS_PER_VERT = 3
_MATRIX_SHAPE = (4, 4)

GL_INSTALL_HINT = "needs moderngl and Mesa's EGL: pip install 'shadowlab[gl]'"


class GLUnavailable(ShadowlabError):
    """moderngl or Mesa's EGL is missing, so no GL context can be created."""


def require_moderngl():
    """The moderngl module, or :class:`GLUnavailable` (one line) if it is not installed.

    With :func:`create_gl_context` the only place moderngl is imported: the peers
    import without it.
    """
    try:
        import moderngl
    except ImportError:
        raise GLUnavailable(f"the GL peer {GL_INSTALL_HINT}") from None
    return moderngl


def create_gl_context(require: int = REQUIRED_GL_VERSION):
    """A headless EGL OpenGL context (moderngl); :class:`GLUnavailable` if there is none."""
    moderngl = require_moderngl()
    try:
        return moderngl.create_standalone_context(backend="egl", require=require)
    except Exception as exc:  # moderngl raises plain Exception when EGL or the version is missing
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise GLUnavailable(f"cannot create an EGL OpenGL {require // 100}.{require % 100 // 10} context "
                            f"({reason}); the GL peer {GL_INSTALL_HINT}") from None


# --------------------------------------------------------------------------
# Input validation and small GL helpers
# --------------------------------------------------------------------------
def as_triangles(arr: Any, name: str = "triangles") -> np.ndarray:
    """Validate a (T, 3, 3) finite float array and return it as float32."""
    a = np.asarray(arr)
    if a.dtype.kind not in "fiu":
        raise ValueError(f"{name} must be a numeric array, got dtype {a.dtype}")
    if a.ndim != 3 or a.shape[1:] != (VERTS_PER_TRIANGLE, _COORDS_PER_VERT):
        raise ValueError(
            f"{name} must have shape (T, 3, 3) (triangle, vertex, xyz), "
            f"got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains non-finite values (nan/inf)")
    with np.errstate(over="ignore"):
        a32 = np.ascontiguousarray(a, dtype=np.float32)
    if not np.all(np.isfinite(a32)):
        raise ValueError(f"{name} overflows float32")
    return a32


def as_matrix(m: Any, name: str = "clip_from_world") -> np.ndarray:
    """Validate a finite (4, 4) matrix and return it as float32."""
    a = np.asarray(m)
    if a.dtype.kind not in "fiu":
        raise ValueError(f"{name} must be a numeric array, got dtype {a.dtype}")
    if a.shape != _MATRIX_SHAPE:
        raise ValueError(f"{name} must have shape (4, 4), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains non-finite values (nan/inf)")
    with np.errstate(over="ignore"):
        a32 = a.astype(np.float32)
    if not np.all(np.isfinite(a32)):
        raise ValueError(f"{name} overflows float32")
    return a32


def as_size(v: Any, name: str, limit: int) -> int:
    """A positive integer size no larger than ``limit`` (this GL context's limit)."""
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
        raise ValueError(f"{name} must be an integer, got {v!r}")
    v = int(v)
    if v <= 0:
        raise ValueError(f"{name} must be > 0, got {v}")
    if v > limit:
        raise ValueError(
            f"{name}={v} exceeds this GL context's limit of {limit} "
            "(min of GL_MAX_TEXTURE_SIZE, GL_MAX_RENDERBUFFER_SIZE, "
            "GL_MAX_VIEWPORT_DIMS)")
    return v


def flat_face_normals(triangles: Any) -> np.ndarray:
    """(T, 3, 3) float32 flat unit face normals, one copy per corner.

    Computed in float64 (shadowlab's ``geometric_normal`` before orientation);
    degenerate triangles get a zero normal.
    """
    tris = np.asarray(triangles, dtype=np.float64)
    g = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    length = np.linalg.norm(g, axis=1, keepdims=True)
    g = np.where(length > 0, g / np.where(length > 0, length, 1.0), g)
    return np.ascontiguousarray(np.repeat(g[:, None, :], VERTS_PER_TRIANGLE, axis=1), dtype=np.float32)


def write_matrix(prog, name: str, m: Any) -> None:
    """Upload a (4, 4) matrix to the mat4 uniform ``name`` (skipped if compiled out)."""
    member = prog.get(name, None)
    if member is not None:
        # GLSL mat4 uniforms are column-major: the row-major bytes of M.T are
        # the column-major bytes of M.
        member.write(np.ascontiguousarray(as_matrix(m, name).T).tobytes())


def set_uniform(prog, name: str, value) -> None:
    """Set uniform ``name`` of ``prog``; uniforms the compiler removed as unused are absent."""
    member = prog.get(name, None)
    if member is not None:
        member.value = value


def read_texture(tex, dtype, components: int, width: int, height: int) -> np.ndarray:
    """Read a texture and flip it to row 0 = top of image."""
    a = np.frombuffer(tex.read(), dtype=dtype)
    shape = (height, width) if components == 1 else (height, width, components)
    return np.ascontiguousarray(np.flipud(a.reshape(shape)))


# --------------------------------------------------------------------------
# Uploaded geometry
# --------------------------------------------------------------------------
class GLGeometry:
    """Triangle soup resident in GL buffers of one :class:`GLPeer`, reusable across renders.

    Created by :meth:`GLPeer.upload` (or ``GLShadowRenderer.upload``).  Attributes:

    * ``n_triangles`` -- number of triangles T.
    * ``pos_vbo`` -- float32 world-space positions (None when T = 0).
    * ``nrm_vbo`` -- float32 per-vertex normals given at upload, or None
      (needed by :meth:`GLPeer.render_gbuffer`); ``has_normals`` says which.
    * :meth:`face_normal_vbo` -- float32 flat unit face normals (the shadow
      renderer's camera passes), made at upload with ``face_normals=True`` or
      from the read-back positions on first use.

    Call :meth:`release` (or use it as a context manager) when done.
    """

    def __init__(self, peer: "GLPeer", positions: np.ndarray, normals: np.ndarray | None = None,
                 flat_normals: np.ndarray | None = None) -> None:
        self.peer = peer
        self.n_triangles = int(positions.shape[0])
        self.has_normals = normals is not None
        self.pos_vbo = self.nrm_vbo = self._face_vbo = None
        self._released = False
        if self.n_triangles > 0:
            ctx = peer.ctx
            self.pos_vbo = ctx.buffer(positions.tobytes())
            if normals is not None:
                self.nrm_vbo = ctx.buffer(normals.tobytes())
            if flat_normals is not None:
                self._face_vbo = ctx.buffer(flat_normals.tobytes())

    @property
    def released(self) -> bool:
        return self._released

    def face_normal_vbo(self):
        """The flat face normals' buffer (None when T = 0), computed on first use if needed."""
        if self._face_vbo is None and self.n_triangles > 0:
            tris = np.frombuffer(self.pos_vbo.read(), dtype=np.float32).reshape(-1, 3, 3)
            self._face_vbo = self.peer.ctx.buffer(flat_face_normals(tris).tobytes())
        return self._face_vbo

    def check(self, peer: "GLPeer", need_normals: bool = False) -> None:
        """ValueError unless this geometry is alive, from ``peer`` and (if asked) has normals."""
        if self.peer is not peer:
            raise ValueError("GLGeometry was uploaded by a different GLPeer")
        if self._released:
            raise ValueError("GLGeometry has been released")
        if need_normals and not self.has_normals:
            raise ValueError("GLGeometry has no normals; upload(triangles, normals)")

    def release(self) -> None:
        """Free the GL buffers (idempotent)."""
        for buf in (self.pos_vbo, self.nrm_vbo, self._face_vbo):
            if buf is not None:
                buf.release()
        self.pos_vbo = self.nrm_vbo = self._face_vbo = None
        self._released = True

    def __enter__(self) -> "GLGeometry":
        return self

    def __exit__(self, *exc) -> None:
        self.release()
