"""Mesa llvmpipe (OpenGL via EGL, headless) peer renderer.

An independent cross-check for shadowlab's CPU rasterizer: the same triangle
soup is rasterized by Mesa's llvmpipe driver through moderngl and read back
into numpy arrays that follow shadowlab's conventions.

Conventions (identical to shadowlab's):

* OpenGL right-handed coordinates.  Matrices are 4x4 float64 numpy arrays for
  column vectors, ``p_clip = clip_from_world @ [x, y, z, 1]``.
* NDC z in [-1, 1]; window depth ``d = 0.5 * z_ndc + 0.5`` in [0, 1]
  (glDepthRange(0, 1)).  Pixel centres are at integer + 0.5 window coordinates.
* Output images are indexed ``[row, col]`` with **row 0 at the top** of the
  image.  (GL framebuffer readback has row 0 at the *bottom*; this module flips
  it.)  Array row ``r`` therefore has its pixel centre at GL window
  ``y = height - r - 0.5``; column ``c`` at window ``x = c + 0.5``.
* Empty depth is 1.0, depth test GL_LESS with depth cleared to 1.0, no face
  culling, no blending, no MSAA; triangles are drawn in the given order, so for
  exactly equal depths the earlier triangle wins.

Precision: the GL pipeline is float32 throughout.  Vertex positions and the
matrix are converted to float32 on upload, and the depth attachment is a
32-bit float (GL_DEPTH_COMPONENT32F) texture, so read-back depth has float32
resolution rather than the 24-bit fixed point that ``ctx.depth_texture``
would give by default.

moderngl is imported only when a context is created
(:func:`shadowlab.peers.gl.create_gl_context`), so this module imports without
it; creating a :class:`GLPeer` without moderngl or Mesa's EGL raises
:class:`~shadowlab.peers.gl.GLUnavailable`.  The geometry handle
:class:`~shadowlab.peers.gl.GLGeometry` and the validation and uniform helpers
live in :mod:`shadowlab.peers.gl`, shared with :mod:`.llvmpipe_shadows`.

Typical benchmark use::

    with GLPeer() as peer:
        handle = peer.upload(tris)                 # geometry upload, once
        t = {}
        depth = peer.render_depth(handle, clip_from_world, w, h, timings=t)
        t["gpu_s"]                                 # draw time only, seconds
        handle.release()
"""

from __future__ import annotations

import ctypes
import ctypes.util
import time
from typing import Any

import numpy as np

from .gl import (CLEAR_DEPTH, VERTS_PER_TRIANGLE, GLGeometry, GLUnavailable, as_matrix, as_size, as_triangles,
                 create_gl_context, flat_face_normals, read_texture, write_matrix)

__all__ = ["GLPeer", "GLGeometry", "GLUnavailable"]

# --------------------------------------------------------------------------
# GL enums used through ctypes (moderngl does not expose these directly).
# --------------------------------------------------------------------------
_GL_TEXTURE_2D = 0x0DE1
_GL_DEPTH_COMPONENT = 0x1902
_GL_DEPTH_COMPONENT32F = 0x8CAC
_GL_FLOAT = 0x1406
_GL_UNSIGNED_INT = 0x1405
_GL_UNSIGNED_SHORT = 0x1403
_GL_UNSIGNED_NORMALIZED = 0x8C17
_GL_DEPTH_COMPONENT16 = 0x81A5
_GL_DEPTH_COMPONENT24 = 0x81A6
_GL_TEXTURE_DEPTH_SIZE = 0x884A
_GL_TEXTURE_DEPTH_TYPE = 0x8C16
_GL_COLOR = 0x1800
_GL_NO_ERROR = 0
_MAX_ERRORS_DRAINED = 64  # glGetError may queue one flag per error type

_DEPTH_BITS_FLOAT32 = 32
# Depth texture storage per shadowlab depth format: (internal format, pixel type, bits, GL type).
_DEPTH_STORAGE = {"float32": (_GL_DEPTH_COMPONENT32F, _GL_FLOAT, _DEPTH_BITS_FLOAT32, _GL_FLOAT),
                  "unorm24": (_GL_DEPTH_COMPONENT24, _GL_UNSIGNED_INT, 24, _GL_UNSIGNED_NORMALIZED),
                  "unorm16": (_GL_DEPTH_COMPONENT16, _GL_UNSIGNED_SHORT, 16, _GL_UNSIGNED_NORMALIZED)}
_EMPTY_TRIANGLE_ID = -1

# Colour attachment indices of the g-buffer framebuffer.
_GB_POSITION = 0
_GB_NORMAL = 1
_GB_TRIANGLE_ID = 2
# Colour attachment index of the triangle-id buffer in the depth framebuffer.
_DEPTH_ID_ATTACHMENT = 0

# --------------------------------------------------------------------------
# Shaders
# --------------------------------------------------------------------------
_VS_POSITION = """
#version 330 core
uniform mat4 clip_from_world;
in vec3 in_position;              // world space
void main() {
    gl_Position = clip_from_world * vec4(in_position, 1.0);
}
"""

# llvmpipe quirk: a program with *no* fragment shader writes (almost) no
# depth, so the depth-only pass uses an explicitly empty fragment shader.
_FS_EMPTY = """
#version 330 core
void main() { }
"""

_FS_TRIANGLE_ID = """
#version 330 core
layout(location = 0) out int out_triangle_id;
void main() {
    // With no geometry shader, gl_PrimitiveID counts triangles of the draw
    // call from 0 in submission order.
    out_triangle_id = gl_PrimitiveID;
}
"""

_VS_GBUFFER = """
#version 330 core
uniform mat4 clip_from_world;
in vec3 in_position;              // world space
in vec3 in_normal;                // world space, any length
smooth out vec3 v_position;       // world space
smooth out vec3 v_normal;         // world space
void main() {
    v_position = in_position;
    v_normal = in_normal;
    gl_Position = clip_from_world * vec4(in_position, 1.0);
}
"""

_FS_GBUFFER = """
#version 330 core
smooth in vec3 v_position;        // perspective-correct (default 'smooth')
smooth in vec3 v_normal;
layout(location = 0) out vec4 out_position;
layout(location = 1) out vec4 out_normal;
layout(location = 2) out int out_triangle_id;
void main() {
    float len = length(v_normal);
    vec3 n = len > 0.0 ? v_normal / len : vec3(0.0);
    out_position = vec4(v_position, 1.0);
    out_normal = vec4(n, 0.0);
    out_triangle_id = gl_PrimitiveID;
}
"""



# --------------------------------------------------------------------------
# Raw GL entry points (for the 32-bit float depth texture and integer clears)
# --------------------------------------------------------------------------
class _RawGL:
    """The few GL functions moderngl does not wrap, resolved via EGL."""

    def __init__(self) -> None:
        lookup = self._make_lookup()
        u, i, p = ctypes.c_uint, ctypes.c_int, ctypes.c_void_p
        self.glBindTexture = lookup("glBindTexture", None, u, u)
        self.glTexImage2D = lookup(
            "glTexImage2D", None, u, i, i, i, i, i, u, u, p)
        self.glGetTexLevelParameteriv = lookup(
            "glGetTexLevelParameteriv", None, u, i, u, ctypes.POINTER(i))
        self.glClearBufferiv = lookup(
            "glClearBufferiv", None, u, i, ctypes.POINTER(i))
        self.glGetError = lookup("glGetError", u)

    @staticmethod
    def _make_lookup():
        egl_name = ctypes.util.find_library("EGL")
        egl = ctypes.CDLL(egl_name) if egl_name else None
        gl_name = ctypes.util.find_library("GL")
        libgl = ctypes.CDLL(gl_name) if gl_name else None
        if egl is not None:
            egl.eglGetProcAddress.restype = ctypes.c_void_p
            egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]

        def lookup(name: str, restype, *argtypes):
            proto = ctypes.CFUNCTYPE(restype, *argtypes)
            addr = egl.eglGetProcAddress(name.encode()) if egl else None
            if addr:
                return proto(addr)
            if libgl is not None and hasattr(libgl, name):
                return proto((name, libgl))
            raise RuntimeError(f"cannot resolve GL entry point {name}")

        return lookup


def _store_timing(timings: dict | None, key: str, value: float) -> None:
    if timings is not None:
        timings[key] = value



# --------------------------------------------------------------------------
# The peer
# --------------------------------------------------------------------------
class GLPeer:
    """One headless EGL OpenGL 3.3+ context (Mesa llvmpipe) that rasterizes
    triangle soups into shadowlab-convention numpy arrays.

    Parameters
    ----------
    require_llvmpipe:
        If True, raise RuntimeError unless GL_RENDERER mentions llvmpipe
        (guards against silently running on a different driver).

    The context is created once in the constructor (:class:`GLUnavailable`
    without moderngl or Mesa's EGL) and freed by :meth:`release` (or on leaving
    a ``with`` block).  Every render call allocates its framebuffer objects and
    releases them before returning.
    """

    def __init__(self, require_llvmpipe: bool = False) -> None:
        self.ctx = create_gl_context()
        try:
            self._gl = _RawGL()
            info = self.ctx.info
            vp = info["GL_MAX_VIEWPORT_DIMS"]
            self.max_width = int(min(info["GL_MAX_TEXTURE_SIZE"],
                                     info["GL_MAX_RENDERBUFFER_SIZE"], vp[0]))
            self.max_height = int(min(info["GL_MAX_TEXTURE_SIZE"],
                                      info["GL_MAX_RENDERBUFFER_SIZE"], vp[1]))
            if require_llvmpipe and "llvmpipe" not in self.renderer().lower():
                raise RuntimeError(
                    f"GL renderer is {self.renderer()!r}, not llvmpipe")
            self._prog_depth = self.ctx.program(
                vertex_shader=_VS_POSITION, fragment_shader=_FS_EMPTY)
            self._prog_id = self.ctx.program(
                vertex_shader=_VS_POSITION, fragment_shader=_FS_TRIANGLE_ID)
            self._prog_gbuf = self.ctx.program(
                vertex_shader=_VS_GBUFFER, fragment_shader=_FS_GBUFFER)
            # Framebuffer 0, bound again before each transient FBO is
            # released: moderngl remembers the last bound FBO and re-binds it
            # when creating the next one, which is GL_INVALID_OPERATION if
            # that FBO has been deleted.
            self._default_fbo = self.ctx.detect_framebuffer(0)
        except BaseException:
            self.ctx.release()
            raise
        self._released = False

    # ---------------------------------------------------------------- misc
    def renderer(self) -> str:
        """The GL_RENDERER string, e.g. 'llvmpipe (LLVM 15.0.6, 256 bits)'."""
        return str(self.ctx.info["GL_RENDERER"])

    def release(self) -> None:
        """Release the programs and the GL context (idempotent)."""
        if getattr(self, "_released", True):
            return
        for prog in (self._prog_depth, self._prog_id, self._prog_gbuf):
            prog.release()
        self.ctx.release()
        self._released = True

    def __enter__(self) -> "GLPeer":
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def check_alive(self) -> None:
        """RuntimeError if :meth:`release` has been called."""
        if self._released:
            raise RuntimeError("GLPeer has been released")

    # -------------------------------------------------------------- upload
    def upload(self, triangles: Any, normals: Any = None, *, face_normals: bool = False) -> GLGeometry:
        """Upload a triangle soup once for repeated renders.

        ``triangles``: (T, 3, 3) world-space vertex positions.
        ``normals``: optional (T, 3, 3) world-space per-vertex normals (any
        non-zero length; normalized per fragment), needed for
        :meth:`render_gbuffer`.  Both are converted to float32.
        ``face_normals``: also upload flat face normals computed in float64
        from ``triangles`` (what ``GLShadowRenderer``'s camera passes use).
        """
        self.check_alive()
        pos = as_triangles(triangles, "triangles")
        nrm = None
        if normals is not None:
            nrm = as_triangles(normals, "normals")
            if nrm.shape != pos.shape:
                raise ValueError(
                    f"normals shape {nrm.shape} must equal triangles shape "
                    f"{pos.shape}")
        flat = flat_face_normals(triangles) if face_normals and len(pos) else None
        return GLGeometry(self, pos, nrm, flat)

    def geometry(self, triangles: Any, normals: Any = None,
                 need_normals: bool = False) -> tuple[GLGeometry, bool]:
        """(geometry, owned) of a :class:`GLGeometry` or a triangle array:
        owned geometry was uploaded for this call and must be released by the caller
        (:meth:`release_transients`)."""
        if isinstance(triangles, GLGeometry):
            if normals is not None:
                raise ValueError(
                    "pass normals to upload(), not together with a GLGeometry")
            triangles.check(self, need_normals)
            return triangles, False
        if need_normals and normals is None:
            raise ValueError("render_gbuffer needs per-vertex normals (T, 3, 3)")
        return self.upload(triangles, normals if need_normals else None), True

    # ------------------------------------------------------------- helpers
    def depth_texture_f32(self, width: int, height: int):
        """A depth texture whose storage is GL_DEPTH_COMPONENT32F.

        moderngl 5.13's ``ctx.depth_texture`` has no dtype argument and
        allocates GL_DEPTH_COMPONENT24, so its storage is re-specified via
        glTexImage2D, then verified to be 32-bit float.
        """
        return self.depth_texture(width, height, "float32")

    def depth_texture(self, width: int, height: int, depth_format: str = "float32"):
        """A depth texture of GL_DEPTH_COMPONENT32F, 24 or 16 storage (``depth_format`` 'float32',
        'unorm24' or 'unorm16'), re-specified via glTexImage2D and verified (bits and type)."""
        if depth_format not in _DEPTH_STORAGE:
            raise ValueError(f"the GL peer stores depth as {', '.join(_DEPTH_STORAGE)}, not {depth_format!r}")
        internal, pixel_type, want_bits, want_type = _DEPTH_STORAGE[depth_format]
        gl = self._gl
        self.drain_gl_errors()
        tex = self.ctx.depth_texture((width, height))
        try:
            tex.compare_func = ""  # plain depth values, no shadow compare
            gl.glBindTexture(_GL_TEXTURE_2D, tex.glo)
            gl.glTexImage2D(_GL_TEXTURE_2D, 0, internal,
                            width, height, 0, _GL_DEPTH_COMPONENT, pixel_type,
                            None)
            bits, kind = ctypes.c_int(0), ctypes.c_int(0)
            gl.glGetTexLevelParameteriv(_GL_TEXTURE_2D, 0,
                                        _GL_TEXTURE_DEPTH_SIZE,
                                        ctypes.byref(bits))
            gl.glGetTexLevelParameteriv(_GL_TEXTURE_2D, 0,
                                        _GL_TEXTURE_DEPTH_TYPE,
                                        ctypes.byref(kind))
            gl.glBindTexture(_GL_TEXTURE_2D, 0)
            err = gl.glGetError()
            if (err != _GL_NO_ERROR or bits.value != want_bits
                    or kind.value != want_type):
                raise RuntimeError(
                    f"could not allocate a {depth_format} depth texture "
                    f"(glError=0x{err:x}, depth bits={bits.value}, "
                    f"type=0x{kind.value:x})")
        except BaseException:
            tex.release()
            raise
        return tex

    def _clear_int_attachment(self, index: int, value: int) -> None:
        """Clear integer colour attachment ``index`` of the bound FBO."""
        vals = (ctypes.c_int * 4)(value, value, value, value)
        self._gl.glClearBufferiv(_GL_COLOR, index, vals)

    def drain_gl_errors(self) -> list[int]:
        """Pop every pending glGetError flag; returns them."""
        errors = []
        for _ in range(_MAX_ERRORS_DRAINED):
            err = self._gl.glGetError()
            if err == _GL_NO_ERROR:
                break
            errors.append(err)
        return errors

    def check_gl_errors(self, where: str) -> None:
        """RuntimeError naming ``where`` if GL flagged an error since the last drain."""
        errors = self.drain_gl_errors()
        if errors:
            codes = ", ".join(f"0x{e:x}" for e in errors)
            raise RuntimeError(f"OpenGL error(s) {codes} during {where}")

    def reset_state(self, depth_test: bool = True) -> None:
        """Fixed-function state of every pass: depth test GL_LESS (or off), no culling,
        no blending, filled polygons; older GL errors are drained (not blamed on this pass)."""
        self.check_alive()
        ctx = self.ctx
        self.drain_gl_errors()
        if depth_test:
            ctx.enable(ctx.DEPTH_TEST)
        else:
            ctx.disable(ctx.DEPTH_TEST)
        ctx.disable(ctx.CULL_FACE | ctx.BLEND)
        ctx.depth_func = "<"
        ctx.wireframe = False

    def draw_timed(self, vao, vertices: int) -> float:
        """Draw ``vertices`` vertices of ``vao`` as triangles between two
        ``ctx.finish()`` calls; returns the seconds in between (nothing drawn if 0)."""
        ctx = self.ctx
        ctx.finish()
        t0 = time.perf_counter()
        if vertices:
            vao.render(ctx.TRIANGLES, vertices=vertices)
        ctx.finish()
        return time.perf_counter() - t0

    def release_transients(self, transients: list, geom: GLGeometry | None = None,
                           owned: bool = False) -> None:
        """After a pass: rebind the default framebuffer (releasing a bound one breaks the
        next pass), free the pass's GL objects in reverse order, and owned geometry."""
        self._default_fbo.use()
        for obj in reversed(transients):
            obj.release()
        if owned and geom is not None:
            geom.release()

    def _prepare(self, width: int, height: int) -> tuple[int, int]:
        self.check_alive()
        w = as_size(width, "width", self.max_width)
        h = as_size(height, "height", self.max_height)
        self.reset_state(depth_test=True)
        return w, h

    def _draw(self, prog, geom: GLGeometry, with_normals: bool,
              matrix32: np.ndarray, timings: dict | None,
              transients: list) -> None:
        """Draw ``geom`` with ``prog`` into the bound FBO; time only the draw."""
        vao = None
        if geom.n_triangles:
            write_matrix(prog, "clip_from_world", matrix32)
            content = [(geom.pos_vbo, "3f", "in_position")]
            if with_normals:
                content.append((geom.nrm_vbo, "3f", "in_normal"))
            vao = self.ctx.vertex_array(prog, content)
            transients.append(vao)
        _store_timing(timings, "gpu_s", self.draw_timed(vao, geom.n_triangles * VERTS_PER_TRIANGLE))

    # -------------------------------------------------------------- render
    def render_depth(self, triangles: Any, clip_from_world: Any,
                     width: int, height: int, *,
                     return_triangle_id: bool = False,
                     timings: dict | None = None):
        """Rasterize window-space depth.

        Parameters
        ----------
        triangles:
            (T, 3, 3) world-space vertex positions (triangle soup), or a
            :class:`GLGeometry` from :meth:`upload`.
        clip_from_world:
            (4, 4) matrix, ``p_clip = clip_from_world @ [x, y, z, 1]``.
        width, height:
            Image size in pixels.
        return_triangle_id:
            Also return the index (into ``triangles``) of the visible triangle
            per pixel, via gl_PrimitiveID in an R32I attachment.
        timings:
            If a dict, ``timings['gpu_s']`` is set to the wall time in seconds
            between two ``ctx.finish()`` calls bracketing the draw call only
            (no upload, clear or readback); ``timings['total_s']`` to the
            whole call.

        Returns
        -------
        depth: (height, width) float32 window depth in [0, 1], 1.0 where
        empty, row 0 = top.  With ``return_triangle_id``: ``(depth, tri_id)``
        where ``tri_id`` is (height, width) int32, -1 where empty.
        """
        t_start = time.perf_counter()
        w, h = self._prepare(width, height)
        m32 = as_matrix(clip_from_world)
        geom, owned = self.geometry(triangles, None, need_normals=False)
        transients: list = []
        try:
            depth_tex = self.depth_texture_f32(w, h)
            transients.append(depth_tex)
            colors = []
            if return_triangle_id:
                id_tex = self.ctx.texture((w, h), 1, dtype="i4")
                transients.append(id_tex)
                colors.append(id_tex)
            fbo = self.ctx.framebuffer(color_attachments=colors,
                                       depth_attachment=depth_tex)
            transients.append(fbo)
            fbo.use()
            fbo.viewport = (0, 0, w, h)
            fbo.clear(depth=CLEAR_DEPTH)
            if return_triangle_id:
                self._clear_int_attachment(_DEPTH_ID_ATTACHMENT,
                                           _EMPTY_TRIANGLE_ID)
            prog = self._prog_id if return_triangle_id else self._prog_depth
            self._draw(prog, geom, False, m32, timings, transients)
            depth = read_texture(depth_tex, np.float32, 1, w, h)
            tri_id = (read_texture(id_tex, np.int32, 1, w, h)
                      if return_triangle_id else None)
            self.check_gl_errors("render_depth")
        finally:
            self.release_transients(transients, geom, owned)
        _store_timing(timings, "total_s", time.perf_counter() - t_start)
        if return_triangle_id:
            return depth, tri_id
        return depth

    def render_gbuffer(self, triangles: Any, normals: Any,
                       clip_from_world: Any, width: int, height: int, *,
                       timings: dict | None = None) -> dict[str, np.ndarray]:
        """Rasterize a g-buffer.

        Parameters
        ----------
        triangles:
            (T, 3, 3) world-space vertex positions, or a :class:`GLGeometry`
            uploaded *with* normals (then ``normals`` must be None).
        normals:
            (T, 3, 3) world-space per-vertex normals (any non-zero length).
        clip_from_world, width, height, timings:
            As in :meth:`render_depth`.

        Returns
        -------
        dict with (all row 0 = top):

        * ``'depth'``: (H, W) float32 window depth, 1.0 where empty.
        * ``'position'``: (H, W, 3) float32 world-space position,
          perspective-correctly interpolated; 0 where empty.
        * ``'normal'``: (H, W, 3) float32 world-space unit normal (interpolated
          vertex normals, normalized per fragment); 0 where empty.
        * ``'triangle_id'``: (H, W) int32 index into ``triangles``, -1 empty.
        * ``'mask'``: (H, W) bool, True where a triangle covers the pixel.
        """
        t_start = time.perf_counter()
        w, h = self._prepare(width, height)
        m32 = as_matrix(clip_from_world)
        geom, owned = self.geometry(triangles, normals, need_normals=True)
        transients: list = []
        try:
            ctx = self.ctx
            depth_tex = self.depth_texture_f32(w, h)
            transients.append(depth_tex)
            pos_tex = ctx.texture((w, h), 4, dtype="f4")
            transients.append(pos_tex)
            nrm_tex = ctx.texture((w, h), 4, dtype="f4")
            transients.append(nrm_tex)
            id_tex = ctx.texture((w, h), 1, dtype="i4")
            transients.append(id_tex)
            attachments = [None] * 3
            attachments[_GB_POSITION] = pos_tex
            attachments[_GB_NORMAL] = nrm_tex
            attachments[_GB_TRIANGLE_ID] = id_tex
            fbo = ctx.framebuffer(color_attachments=attachments,
                                  depth_attachment=depth_tex)
            transients.append(fbo)
            fbo.use()
            fbo.viewport = (0, 0, w, h)
            # Clears all float attachments to 0; the integer one separately.
            fbo.clear(0.0, 0.0, 0.0, 0.0, depth=CLEAR_DEPTH)
            self._clear_int_attachment(_GB_TRIANGLE_ID, _EMPTY_TRIANGLE_ID)
            self._draw(self._prog_gbuf, geom, True, m32, timings, transients)
            depth = read_texture(depth_tex, np.float32, 1, w, h)
            position = read_texture(pos_tex, np.float32, 4, w, h)[..., :3]
            normal = read_texture(nrm_tex, np.float32, 4, w, h)[..., :3]
            tri_id = read_texture(id_tex, np.int32, 1, w, h)
            self.check_gl_errors("render_gbuffer")
        finally:
            self.release_transients(transients, geom, owned)
        _store_timing(timings, "total_s", time.perf_counter() - t_start)
        return {
            "depth": depth,
            "position": np.ascontiguousarray(position),
            "normal": np.ascontiguousarray(normal),
            "triangle_id": tri_id,
            "mask": tri_id != _EMPTY_TRIANGLE_ID,
        }
