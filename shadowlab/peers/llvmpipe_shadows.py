"""Shadow visibility techniques in GLSL on the Mesa llvmpipe peer (spot and directional lights).

The same light pass, camera pass and per-pixel visibility as shadowlab's
(``shadowlab.techniques``), implemented as an ordinary GPU renderer would do it:

* Light pass: the scene from the light into a 32-bit float depth texture
  (GL_DEPTH_COMPONENT32F) plus an R32F colour attachment holding the linear depth
  (distance along the light's view axis, world units, +inf where empty). PCSS also
  reduces the linear map to its minimum on the GPU (``MIN_REDUCE_BLOCK`` x
  ``MIN_REDUCE_BLOCK`` texels per fragment per pass).
* Camera pass, ``mode="forward"``: one draw of the scene from the camera whose fragment
  shader computes the visibility from the interpolated world position and the flat face
  normal oriented towards the eye (shadowlab's ``geometric_normal``).
  ``mode="deferred"``: a G-buffer draw (RGBA32F world position, RGBA32F geometric
  normal) followed by a full-screen pass that evaluates the same visibility function per
  pixel: the analogue of shadowlab's ``render_gbuffer`` + ``visibility`` split, so the
  two halves can be timed separately.

Conventions: everything follows shadowlab's (see ``shadowlab.lightspace``). Map position
(u, v) is in texels with u growing with columns and v with rows (row 0 at the top of the
light's view); the texel with shadowlab array index (row, col) = (int(v), int(u)) is GL
texel (x = col, y = R - 1 - row), read with ``texelFetch`` (no filtered sampling), so
every selection is the same texel shadowlab reads. Returned arrays have row 0 at the top.

Techniques and parameters are shadowlab's exactly (``TECHNIQUE_PARAMS`` names, defaults
and meaning, validated by ``check_params``): 'hard', 'bias', 'pcf' (box / bilinear /
poisson / vogel) and 'pcss' (grid blocker search and filter taps, bilinear comparisons,
receiver-plane depth, per-pixel shift by the same PCG hash). Arithmetic is float32 (GLSL)
where shadowlab computes in float64 from float32 buffers, so comparisons that are
within float32 rounding of a texel boundary or of the stored depth can go either way.

The GLSL sources are in :mod:`shadowlab.peers.llvmpipe_glsl`; the context, geometry
handle (:class:`~shadowlab.peers.gl.GLGeometry`) and GL plumbing are the peer's
(:mod:`shadowlab.peers.llvmpipe`, :mod:`shadowlab.peers.gl`).

Typical use::

    with GLPeer() as peer:
        gl = GLShadowRenderer(peer)
        geom = gl.upload(scene.triangles())
        vis = gl.render_visibility(geom, cam.view_from_world, cam.clip_from_view, W, H,
                                   light.view_from_world[0], light.clip_from_view,
                                   light.resolution, "pcf", {"size": 5}, light=light)
        geom.release()
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..vocab.constants import KERNEL_CODES, LIGHT_TYPE_CODES
from ..vocab.params import check_params
from ..vocab.patterns import grid_taps, poisson_disk, vogel_disk
from .gl import CLEAR_DEPTH, VERTS_PER_TRIANGLE, GLGeometry, read_texture, set_uniform, write_matrix
from .llvmpipe import GLPeer
from .llvmpipe_glsl import (FS_GBUFFER, FS_LIGHT, FS_MIN_REDUCE, GL_LIGHT_TYPES, MIN_REDUCE_BLOCK,
                            TECHNIQUE_COMPARE, TECHNIQUE_PCSS, VS_CAMERA, VS_FULLSCREEN, VS_LIGHT,
                            visibility_program)

__all__ = ["GLShadowRenderer", "GLShadowMap", "TECHNIQUES", "GL_LIGHT_TYPES"]

# The techniques implemented in GLSL: shadowlab's of the same names (vocab.params).
TECHNIQUES = ("hard", "bias", "pcf", "pcss")
# Most disk taps (poisson / vogel PCF) passed as a uniform array.
MAX_DISK_TAPS = 256
_LIT = 1.0  # visibility of background pixels

# --------------------------------------------------------------------------------------
# Resources (the geometry handle is shadowlab.peers.gl.GLGeometry, shared with GLPeer)


@dataclass
class GLShadowMap:
    """The light pass on the GPU: textures kept for visibility passes.

    depth_tex: GL_DEPTH_COMPONENT32F window depth; linear_tex: R32F linear depth
    (world units, +inf empty); min_tex: 1 x 1 R32F minimum of linear_tex, or None until
    :meth:`GLShadowRenderer.reduce_min` ran. GL row 0 is the bottom of the light's view.
    """

    depth_tex: Any
    linear_tex: Any
    min_tex: Any
    resolution: int
    light_view: np.ndarray
    light_proj: np.ndarray
    light_type: str

    def release(self) -> None:
        for tex in (self.depth_tex, self.linear_tex, self.min_tex):
            if tex is not None:
                tex.release()
        self.depth_tex = self.linear_tex = self.min_tex = None


def _light_type_of(light_proj: np.ndarray, light) -> str:
    if light is not None:
        kind = getattr(light, "type", None)
        if kind not in GL_LIGHT_TYPES:
            raise ValueError(f"GLShadowRenderer handles spot and directional lights (one face), not {kind!r}")
        return kind
    # glOrtho has a (0, 0, 0, 1) last row; gluPerspective (0, 0, -1, 0).
    return "directional" if light_proj[3, 3] == 1.0 and light_proj[3, 2] == 0.0 else "spot"


def _near_of(light_proj: np.ndarray, light_type: str) -> float:
    """Near distance of a GL projection: z_ndc = -1 at z_view = -near."""
    m22, m23 = light_proj[2, 2], light_proj[2, 3]
    if light_type == "directional":
        return float((m23 + 1.0) / m22)
    return float(m23 / (m22 - 1.0))


def _single_view(light_view) -> np.ndarray:
    m = np.asarray(light_view, dtype=np.float64)
    if m.shape == (1, 4, 4):
        m = m[0]
    if m.shape != (4, 4):
        raise ValueError(f"light_view must be (4, 4) or (1, 4, 4) (one face), got {m.shape}")
    return m


class GLShadowRenderer:
    """Shadow-mapping techniques on a :class:`~shadowlab.peers.llvmpipe.GLPeer` context.

    Programs are compiled once per technique configuration (the kernel shape and tap
    counts are compile-time constants, as a real renderer would specialise them) and kept.
    """

    def __init__(self, peer: GLPeer) -> None:
        self.peer = peer
        self.ctx = peer.ctx
        self._programs: dict = {}
        self._prog_light = self.ctx.program(vertex_shader=VS_LIGHT, fragment_shader=FS_LIGHT)
        self._prog_reduce = self.ctx.program(vertex_shader=VS_FULLSCREEN, fragment_shader=FS_MIN_REDUCE)
        self._prog_gbuffer = self.ctx.program(vertex_shader=VS_CAMERA, fragment_shader=FS_GBUFFER)

    # ------------------------------------------------------------------ geometry
    def upload(self, triangles, normals=None) -> GLGeometry:
        """Upload a (T, 3, 3) world-space triangle soup once for repeated renders.

        The handle has flat face normals (float64 from ``triangles``) for the camera
        passes; with per-vertex ``normals`` it also serves ``GLPeer.render_gbuffer``.
        """
        return self.peer.upload(triangles, normals, face_normals=True)

    def _geometry(self, handle_or_triangles) -> tuple[GLGeometry, bool]:
        """(geometry, owned): owned geometry is released after the call."""
        if isinstance(handle_or_triangles, GLGeometry):
            handle_or_triangles.check(self.peer)
            return handle_or_triangles, False
        return self.upload(handle_or_triangles), True

    # ------------------------------------------------------------------ helpers
    def _float_texture(self, size, components: int):
        tex = self.ctx.texture(size, components, dtype="f4")
        tex.filter = (self.ctx.NEAREST, self.ctx.NEAREST)
        tex.repeat_x = tex.repeat_y = False
        return tex

    # ------------------------------------------------------------------ light pass
    def light_pass(self, handle_or_triangles, light_view, light_proj, resolution: int, light=None,
                   timings: dict | None = None, depth_format: str = "float32") -> GLShadowMap:
        """Render the light's depth (DEPTH32F; DEPTH24 / DEPTH16 for ``depth_format`` 'unorm24' /
        'unorm16') and linear depth (R32F) textures.

        ``timings['light_s']``: seconds of the draw between two ``ctx.finish()``.
        The caller releases the returned :class:`GLShadowMap`.
        """
        view = _single_view(light_view)
        proj = np.asarray(light_proj, dtype=np.float64)
        kind = _light_type_of(proj, light)
        res = int(resolution)
        geom, owned = self._geometry(handle_or_triangles)
        peer, ctx = self.peer, self.ctx
        self.peer.reset_state(depth_test=True)
        transients = []
        depth_tex = linear_tex = None
        try:
            depth_tex = peer.depth_texture(res, res, depth_format)
            depth_tex.filter = (ctx.NEAREST, ctx.NEAREST)
            linear_tex = self._float_texture((res, res), 1)
            fbo = ctx.framebuffer(color_attachments=[linear_tex], depth_attachment=depth_tex)
            transients.append(fbo)
            fbo.use()
            fbo.viewport = (0, 0, res, res)
            fbo.clear(math.inf, math.inf, math.inf, math.inf, depth=CLEAR_DEPTH)
            prog = self._prog_light
            write_matrix(prog, "clip_from_world", proj @ view)
            write_matrix(prog, "view_from_world", view)
            vao = None
            if geom.n_triangles:
                vao = ctx.vertex_array(prog, [(geom.pos_vbo, "3f", "in_position")])
                transients.append(vao)
            seconds = self.peer.draw_timed(vao, geom.n_triangles * VERTS_PER_TRIANGLE)
            peer.check_gl_errors("light_pass")
        except BaseException:
            for tex in (depth_tex, linear_tex):
                if tex is not None:
                    tex.release()
            raise
        finally:
            self.peer.release_transients(transients, geom, owned)
        if timings is not None:
            timings["light_s"] = seconds
        return GLShadowMap(depth_tex, linear_tex, None, res, view, proj, kind)

    def reduce_min(self, sm: GLShadowMap, timings: dict | None = None) -> None:
        """Minimum of the linear-depth map into ``sm.min_tex`` (1 x 1), on the GPU.

        ``timings['light_reduce_s']``: seconds of all reduction passes (finish-bracketed).
        """
        if sm.min_tex is not None:
            return
        ctx = self.ctx
        self.peer.reset_state(depth_test=False)
        src, size = sm.linear_tex, (sm.resolution, sm.resolution)
        prog = self._prog_reduce
        vao = ctx.vertex_array(prog, [])
        total = 0.0
        owned_src = None
        try:
            while True:
                out_size = (max(1, -(-size[0] // MIN_REDUCE_BLOCK)), max(1, -(-size[1] // MIN_REDUCE_BLOCK)))
                dst = self._float_texture(out_size, 1)
                fbo = ctx.framebuffer(color_attachments=[dst])
                fbo.use()
                fbo.viewport = (0, 0, *out_size)
                src.use(location=0)
                set_uniform(prog, "src", 0)
                set_uniform(prog, "src_size", size)
                total += self.peer.draw_timed(vao, 3)
                self.peer.release_transients([fbo])
                if owned_src is not None:
                    owned_src.release()
                src, size, owned_src = dst, out_size, dst
                if out_size == (1, 1):
                    break
            self.peer.check_gl_errors("reduce_min")
        finally:
            vao.release()
        sm.min_tex = src
        if timings is not None:
            timings["light_reduce_s"] = total

    def render_shadow_map(self, handle_or_triangles, light_view, light_proj, resolution: int,
                          timings: dict | None = None, light=None, depth_format: str = "float32") -> np.ndarray:
        """The light pass read back: (R, R) float32 window depth, 1.0 empty, row 0 at the top
        (a unorm ``depth_format`` is read back as GL converts it: k / (2^n - 1) in float32)."""
        sm = self.light_pass(handle_or_triangles, light_view, light_proj, resolution, light=light, timings=timings,
                             depth_format=depth_format)
        try:
            return read_texture(sm.depth_tex, np.float32, 1, sm.resolution, sm.resolution)
        finally:
            sm.release()

    def read_linear(self, sm: GLShadowMap) -> np.ndarray:
        """(R, R) float32 linear depth of a light pass, +inf empty, row 0 at the top."""
        return read_texture(sm.linear_tex, np.float32, 1, sm.resolution, sm.resolution)

    # ------------------------------------------------------------------ visibility
    def _program(self, mode: str, defines: dict):
        key = (mode, tuple(sorted(defines.items())))
        prog = self._programs.get(key)
        if prog is None:
            vs, fs = visibility_program(mode, defines)
            prog = self.ctx.program(vertex_shader=vs, fragment_shader=fs)
            self._programs[key] = prog
        return prog

    def _configure(self, technique: str, params: dict, sm: GLShadowMap, light):
        """(defines, uniforms) of a technique: shadowlab's parameter handling, step by step."""
        if technique not in TECHNIQUES:
            raise ValueError(f"GLShadowRenderer implements {', '.join(TECHNIQUES)}, not {technique!r}")
        full = check_params(technique, dict(params or {}))
        proj = sm.light_proj
        defines = {"LTYPE": LIGHT_TYPE_CODES[sm.light_type], "TECHNIQUE": TECHNIQUE_COMPARE,
                   "KERNEL": KERNEL_CODES["single"], "BOX_HALF": 0, "NTAPS": 1, "NTAPS_ARRAY": 1, "USE_PLANE": 0,
                   "BLOCKER_N": 1, "FILTER_N": 1}
        uniforms = {"constant_bias": 0.0, "slope_bias": 0.0, "max_bias": 0.01, "mode_tan": 0,
                    "normal_offset": 0.0, "rotate": 0, "seed": 0}
        taps = None
        if technique == "bias":
            uniforms.update(constant_bias=full["constant_bias"], slope_bias=full["slope_bias"],
                            max_bias=full["max_bias"], mode_tan=int(full["slope_mode"] == "tan"),
                            normal_offset=full["normal_offset"])
        elif technique == "pcf":
            kernel, size = full["kernel"], int(full["size"])
            if kernel == "poisson":
                taps = poisson_disk(int(full["samples"]), full["radius"])
            elif kernel == "vogel":
                taps = vogel_disk(int(full["samples"]), full["radius"])
            if kernel in ("poisson", "vogel") and full["radius"] == 0:
                kernel = "single"
            if kernel == "box" and size == 1:
                kernel = "single"
            if taps is not None and len(taps) > MAX_DISK_TAPS:
                raise ValueError(f"pcf.samples > {MAX_DISK_TAPS} is not supported by the GL peer")
            defines.update(KERNEL=KERNEL_CODES[kernel], BOX_HALF=(size - 1) // 2,
                           USE_PLANE=int(bool(full["receiver_plane"])))
            if kernel in ("poisson", "vogel"):
                defines.update(NTAPS=len(taps), NTAPS_ARRAY=len(taps))
            uniforms.update(constant_bias=full["constant_bias"], slope_bias=full["slope_bias"],
                            max_bias=full["max_bias"], mode_tan=int(full["slope_mode"] == "tan"),
                            normal_offset=full["normal_offset"], rotate=int(bool(full["rotate"])),
                            seed=int(full["seed"]))
        elif technique == "pcss":
            light_size = full["light_size"]
            if light_size is None:
                if light is None:
                    raise ValueError("pcss needs light_size or the scene's light (light=...)")
                light_size = light.angular_size_deg if sm.light_type == "directional" else light.size
            if sm.light_type == "directional":
                light_width = 2.0 * math.tan(math.radians(light_size) / 2.0)
            else:
                light_width = float(light_size)
            near = float(light.near) if light is not None else _near_of(proj, sm.light_type)
            defines.update(TECHNIQUE=TECHNIQUE_PCSS, USE_PLANE=int(bool(full["receiver_plane"])),
                           BLOCKER_N=int(round(math.sqrt(len(grid_taps(int(full["blocker_samples"])))))),
                           FILTER_N=int(round(math.sqrt(len(grid_taps(int(full["filter_samples"])))))))
            uniforms.update(near=near, light_width=light_width, search_fixed=int(full["search"] == "fixed"),
                            search_radius=full["search_radius"], max_search=full["max_search_radius"],
                            max_filter=full["max_filter_radius"], blocker_bias=full["blocker_bias"],
                            linear_bias=full["linear_bias"], normal_offset=full["normal_offset"],
                            rotate=int(bool(full["rotate"])), seed=int(full["seed"]))
        return defines, uniforms, taps

    def _bind_common(self, prog, sm: GLShadowMap, uniforms: dict, taps, light) -> None:
        view, proj = sm.light_view, sm.light_proj
        write_matrix(prog, "light_view", view)
        write_matrix(prog, "light_view_inv", np.linalg.inv(view))
        write_matrix(prog, "light_proj", proj)
        eye_light = np.linalg.inv(view)[:3, 3]
        pos = np.asarray(light.position, dtype=np.float64) if light is not None else eye_light
        set_uniform(prog, "light_pos", tuple(float(x) for x in pos))
        set_uniform(prog, "res", float(sm.resolution))
        set_uniform(prog, "ires", int(sm.resolution))
        set_uniform(prog, "texel_factor", float(2.0 / (proj[0, 0] * sm.resolution)))
        sm.depth_tex.use(location=0)
        sm.linear_tex.use(location=1)
        set_uniform(prog, "depth_map", 0)
        set_uniform(prog, "linear_map", 1)
        if sm.min_tex is not None:
            sm.min_tex.use(location=2)
            set_uniform(prog, "min_blocker_map", 2)
        for name, value in uniforms.items():
            set_uniform(prog, name, float(value) if isinstance(value, float) else value)
        if taps is not None and prog.get("taps", None) is not None:
            prog["taps"].write(np.ascontiguousarray(taps, dtype=np.float32).tobytes())

    def visibility_pass(self, handle_or_triangles, sm: GLShadowMap, camera_view, camera_proj, width: int,
                        height: int, technique: str, params: dict | None = None, light=None,
                        mode: str = "forward", timings: dict | None = None, samples: int = 0) -> np.ndarray:
        """Camera pass with the technique's visibility, using the light pass ``sm``.

        ``samples`` > 1 (forward mode): draw into an MSAA target of that many samples (the
        driver's positions, visibility evaluated once per pixel) and resolve it by averaging
        (glBlitFramebuffer), as an engine with MSAA on does.

        mode 'forward': ``timings['camera_s']`` is the one camera draw with visibility.
        mode 'deferred': ``timings['gbuffer_s']`` the G-buffer draw and ``timings['kernel_s']``
        the full-screen visibility pass. Each is bracketed by ``ctx.finish()``; PCSS adds
        ``light_reduce_s`` the first time ``sm`` is used. Returns (H, W) float32, row 0 top.
        """
        if mode not in ("forward", "deferred"):
            raise ValueError(f"mode must be 'forward' or 'deferred', got {mode!r}")
        defines, uniforms, taps = self._configure(technique, params, sm, light)
        if defines["TECHNIQUE"] == TECHNIQUE_PCSS:
            self.reduce_min(sm, timings)
        geom, owned = self._geometry(handle_or_triangles)
        peer, ctx = self.peer, self.ctx
        w, h = int(width), int(height)
        view = np.asarray(camera_view, dtype=np.float64)
        clip_from_world = np.asarray(camera_proj, dtype=np.float64) @ view
        eye = tuple(float(x) for x in np.linalg.inv(view)[:3, 3])
        prog = self._program(mode, defines)
        transients = []
        seconds = {}
        try:
            vis_tex = self._float_texture((w, h), 1)
            transients.append(vis_tex)
            n_vertices = geom.n_triangles * VERTS_PER_TRIANGLE
            content = [(geom.pos_vbo, "3f", "in_position"), (geom.face_normal_vbo(), "3f", "in_face_normal")]
            if samples > 1 and mode != "forward":
                raise ValueError("samples > 1 needs mode 'forward'")
            if mode == "forward":
                self.peer.reset_state(depth_test=True)
                if samples > 1:
                    target = ctx.renderbuffer((w, h), 1, samples=int(samples), dtype="f4")
                    depth_tex = ctx.depth_renderbuffer((w, h), samples=int(samples))
                    fbo = ctx.framebuffer(color_attachments=[target], depth_attachment=depth_tex)
                    resolved = ctx.framebuffer(color_attachments=[vis_tex])
                    transients += [target, depth_tex, fbo, resolved]
                else:
                    depth_tex = peer.depth_texture_f32(w, h)
                    transients.append(depth_tex)
                    fbo = ctx.framebuffer(color_attachments=[vis_tex], depth_attachment=depth_tex)
                    transients.append(fbo)
                fbo.use()
                fbo.viewport = (0, 0, w, h)
                fbo.clear(_LIT, _LIT, _LIT, _LIT, depth=CLEAR_DEPTH)
                write_matrix(prog, "clip_from_world", clip_from_world)
                set_uniform(prog, "eye", eye)
                set_uniform(prog, "image_height", h)
                self._bind_common(prog, sm, uniforms, taps, light)
                vao = ctx.vertex_array(prog, content) if n_vertices else None
                if vao is not None:
                    transients.append(vao)
                seconds["camera_s"] = self.peer.draw_timed(vao, n_vertices)
                if samples > 1:
                    ctx.copy_framebuffer(resolved, fbo)  # the MSAA resolve: the mean of the samples
            else:
                self.peer.reset_state(depth_test=True)
                depth_tex = peer.depth_texture_f32(w, h)
                transients.append(depth_tex)
                pos_tex = self._float_texture((w, h), 4)
                nrm_tex = self._float_texture((w, h), 4)
                transients += [pos_tex, nrm_tex]
                gfbo = ctx.framebuffer(color_attachments=[pos_tex, nrm_tex], depth_attachment=depth_tex)
                transients.append(gfbo)
                gfbo.use()
                gfbo.viewport = (0, 0, w, h)
                gfbo.clear(0.0, 0.0, 0.0, 0.0, depth=CLEAR_DEPTH)
                gprog = self._prog_gbuffer
                write_matrix(gprog, "clip_from_world", clip_from_world)
                set_uniform(gprog, "eye", eye)
                gvao = ctx.vertex_array(gprog, content) if n_vertices else None
                if gvao is not None:
                    transients.append(gvao)
                seconds["gbuffer_s"] = self.peer.draw_timed(gvao, n_vertices)
                self.peer.reset_state(depth_test=False)
                fbo = ctx.framebuffer(color_attachments=[vis_tex])
                transients.append(fbo)
                fbo.use()
                fbo.viewport = (0, 0, w, h)
                fbo.clear(_LIT, _LIT, _LIT, _LIT)
                self._bind_common(prog, sm, uniforms, taps, light)
                pos_tex.use(location=3)
                nrm_tex.use(location=4)
                set_uniform(prog, "gb_position", 3)
                set_uniform(prog, "gb_normal", 4)
                set_uniform(prog, "image_height", h)
                vao = ctx.vertex_array(prog, [])
                transients.append(vao)
                seconds["kernel_s"] = self.peer.draw_timed(vao, 3)
            vis = read_texture(vis_tex, np.float32, 1, w, h)
            peer.check_gl_errors(f"visibility_pass({technique}, {mode})")
        finally:
            self.peer.release_transients(transients, geom, owned)
        if timings is not None:
            timings.update(seconds)
        return vis

    def render_visibility(self, handle_or_triangles, camera_view, camera_proj, width: int, height: int,
                          light_view, light_proj, resolution: int, technique: str, params: dict | None = None,
                          light=None, timings: dict | None = None, mode: str = "forward") -> np.ndarray:
        """Light pass + camera pass with ``technique``: (H, W) float32 visibility, 1 = lit.

        Args:
            handle_or_triangles: (T, 3, 3) world-space triangles or a :class:`GLGeometry`
                of this renderer's peer (:meth:`upload`, ``GLPeer.upload``).
            camera_view, camera_proj: the camera's view_from_world and clip_from_view (4, 4).
            width, height: image size in pixels.
            light_view: (4, 4) or (1, 4, 4) view_from_world of the light; light_proj: (4, 4).
            resolution: shadow-map side in texels.
            technique: 'hard', 'bias', 'pcf' or 'pcss'; params: shadowlab's TECHNIQUE_PARAMS.
            light: the scene's :class:`shadowlab.Light` (type, position, size, near); needed
                for PCSS's default light size; without it the type is inferred from the
                projection and the position from the light view.
            timings: filled with ``light_s``, ``camera_s`` (forward) or ``gbuffer_s`` and
                ``kernel_s`` (deferred), PCSS also ``light_reduce_s``; plus ``total_s``.
        Returns:
            (H, W) float32, row 0 at the top, 1.0 on background.
        """
        t0 = time.perf_counter()
        geom, owned = self._geometry(handle_or_triangles)
        try:
            sm = self.light_pass(geom, light_view, light_proj, resolution, light=light, timings=timings)
            try:
                vis = self.visibility_pass(geom, sm, camera_view, camera_proj, width, height, technique, params,
                                           light=light, mode=mode, timings=timings)
            finally:
                sm.release()
        finally:
            if owned:
                geom.release()
        if timings is not None:
            timings["total_s"] = time.perf_counter() - t0
        return vis

    def release(self) -> None:
        """Release the compiled programs (the peer's context stays)."""
        for prog in list(self._programs.values()) + [self._prog_light, self._prog_reduce, self._prog_gbuffer]:
            prog.release()
        self._programs.clear()
