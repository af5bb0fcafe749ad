"""Engine filters (technique files) in GLSL on the Mesa llvmpipe peer, with real sampler state.

An independent implementation of :mod:`shadowlab.core.techniques.engine` as a GPU renderer
would write it (spot and directional lights):

* Light pass: the scene from the light into a GL_DEPTH_COMPONENT32F texture with GL's own
  face culling (``glCullFace``, counter-clockwise front faces) for the filter's
  ``light_pass.faces``.
* Lookup: a full-screen pass over shadowlab's G-buffer (world position and geometric normal
  uploaded as float textures) that computes the receiver, its bias and its taps in GLSL and
  reads the map through a **sampler object** with the filter's modes: ``nearest`` and
  ``bilinear`` are GL's depth-compare sampling (``sampler2DShadow``, GL_LEQUAL, NEAREST or
  LINEAR filtering: hardware PCF), ``linear`` is a LINEAR-filtered depth read compared in
  the shader; ``clamp`` / ``repeat`` / ``border_lit`` / ``border_shadow`` are
  GL_CLAMP_TO_EDGE / GL_REPEAT / GL_CLAMP_TO_BORDER with border colour 1 / 0.

Arithmetic is float32 (GLSL) and the light pass is llvmpipe's rasterizer, so a comparison
within rounding of the stored depth or a tap within rounding of a texel boundary can go
either way; llvmpipe's bilinear weights are its own fixed-point fractions.
"""
from __future__ import annotations

import numpy as np

from ..vocab.constants import ENGINE_ADDRESS_MODES, ENGINE_COMPARE_MODES
from .gl import CLEAR_DEPTH, VERTS_PER_TRIANGLE, set_uniform, write_matrix
from .llvmpipe import GLPeer

# Most taps passed as a uniform array.
MAX_ENGINE_TAPS = 256

VS_DEPTH = """
#version 330
uniform mat4 clip_from_world;
in vec3 in_position;
void main() { gl_Position = clip_from_world * vec4(in_position, 1.0); }
"""
FS_DEPTH = """
#version 330
void main() { }
"""
VS_QUAD = """
#version 330
in vec2 in_xy;
void main() { gl_Position = vec4(in_xy, 0.0, 1.0); }
"""
# COMPARE: 0 nearest, 1 linear, 2 bilinear (ENGINE_COMPARE_MODES order).
FS_LOOKUP = """
#version 330
#define COMPARE %(compare)d
uniform sampler2D positions;       // xyz world position, w = 1 where covered
uniform sampler2D normals;         // geometric normal, facing the camera
uniform sampler2DShadow shadow_map; // compare LEQUAL (nearest / bilinear)
uniform sampler2D depth_map;        // plain depth (linear)
uniform mat4 light_clip_from_world;
uniform mat4 light_view_from_world;
uniform vec3 light_position;
uniform vec3 to_light_dir;          // directional: towards the light
uniform int directional;
uniform float resolution;
uniform float texel_factor;          // texel world width (at unit distance if perspective)
uniform float constant, slope, max_bias, normal_offset;
uniform int mode_tan, combine_max, divide_by_w, offset_texels, offset_sin;
uniform int n_taps;
uniform int rotate_ign;             // Godot's quick_hash(gl_FragCoord.xy), Vulkan's top-left origin
uniform float image_height;
uniform vec3 taps[%(max_taps)d];
out vec4 out_vis;

float tap(vec2 uv, float ref) {
    // shadowlab texels (u along columns, v along rows from the top) -> GL (s, t), t up.
    vec2 st = vec2(uv.x / resolution, 1.0 - uv.y / resolution);
#if COMPARE == 1
    return ref <= texture(depth_map, st).r ? 1.0 : 0.0;
#else
    return texture(shadow_map, vec3(st, ref));
#endif
}

void main() {
    ivec2 pix = ivec2(gl_FragCoord.xy);
    vec4 pw = texelFetch(positions, pix, 0);
    if (pw.w == 0.0) { out_vis = vec4(1.0); return; }
    vec3 p = pw.xyz;
    vec3 n = texelFetch(normals, pix, 0).xyz;
    vec3 l = directional == 1 ? to_light_dir : normalize(light_position - p);
    float c = clamp(dot(n, l), 0.0, 1.0);
    float offset = normal_offset;
    if (offset_texels == 1) {
        float lin = -(light_view_from_world * vec4(p, 1.0)).z;
        offset *= directional == 1 ? texel_factor : texel_factor * max(lin, 0.0);
    }
    if (offset_sin == 1) offset *= sqrt(max(1.0 - c * c, 0.0));
    vec3 q = p + n * offset;
    vec4 clip = light_clip_from_world * vec4(q, 1.0);
    if (clip.w <= 0.0) { out_vis = vec4(1.0); return; }
    vec3 ndc = clip.xyz / clip.w;
    float u = (ndc.x + 1.0) * 0.5 * resolution;
    float v = (1.0 - ndc.y) * 0.5 * resolution;
    float d = 0.5 * ndc.z + 0.5;
    if (!(u >= 0.0 && u < resolution && v >= 0.0 && v < resolution && d >= 0.0 && d <= 1.0)) {
        out_vis = vec4(1.0); return;
    }
    float term = mode_tan == 1 ? slope * sqrt(max(1.0 - c * c, 0.0)) / max(c, 1e-6) : slope * (1.0 - c);
    float bias = combine_max == 1 ? max(term, constant) : constant + term;
    bias = min(bias, max_bias);
    if (divide_by_w == 1 && directional == 0) bias /= max(clip.w, 1e-12);
    mat2 rot = mat2(1.0);
    if (rotate_ign == 1) {
        vec2 frag = vec2(gl_FragCoord.x, image_height - gl_FragCoord.y);  // GL's origin is bottom-left
        float a = fract(52.9829189 * fract(dot(frag, vec2(0.06711056, 0.00583715)))) * 2.0 * 3.14159265358979;
        rot = mat2(vec2(cos(a), -sin(a)), vec2(sin(a), cos(a)));
    }
    float acc = 0.0, total = 0.0;
    for (int k = 0; k < n_taps; k++) {
        acc += taps[k].z * tap(vec2(u, v) + rot * taps[k].xy, d - bias);
        total += taps[k].z;
    }
    out_vis = vec4(clamp(acc / total, 0.0, 1.0));
}
"""


class GLEngineFilter:
    """Engine-filter visibility on a :class:`~shadowlab.peers.llvmpipe.GLPeer` context."""

    def __init__(self, peer: GLPeer) -> None:
        self.peer, self.ctx = peer, peer.ctx
        self._depth = self.ctx.program(vertex_shader=VS_DEPTH, fragment_shader=FS_DEPTH)
        self._lookup = {}

    def _program(self, compare: int):
        if compare not in self._lookup:
            self._lookup[compare] = self.ctx.program(
                vertex_shader=VS_QUAD, fragment_shader=FS_LOOKUP % {"compare": compare, "max_taps": MAX_ENGINE_TAPS})
        return self._lookup[compare]

    def light_pass(self, scene, faces: str):
        """The light's DEPTH32F map drawn with GL's culling for ``faces`` (one face lights)."""
        ctx, peer = self.ctx, self.peer
        light = scene.light
        if light.type not in ("spot", "directional"):
            raise ValueError(f"GLEngineFilter handles spot and directional lights, not {light.type!r}")
        res = light.resolution
        geom = peer.upload(scene.triangles())
        tex = peer.depth_texture_f32(res, res)
        transients = []
        try:
            fbo = ctx.framebuffer(depth_attachment=tex)
            transients.append(fbo)
            peer.reset_state(depth_test=True)
            if faces != "both":
                ctx.enable(ctx.CULL_FACE)
                ctx.front_face = "ccw"
                ctx.cull_face = "back" if faces == "front" else "front"
            fbo.use()
            fbo.viewport = (0, 0, res, res)
            fbo.clear(depth=CLEAR_DEPTH)
            write_matrix(self._depth, "clip_from_world", light.clip_from_view @ light.view_from_world[0])
            if geom.n_triangles:
                vao = ctx.vertex_array(self._depth, [(geom.pos_vbo, "3f", "in_position")])
                transients.append(vao)
                vao.render(ctx.TRIANGLES, vertices=geom.n_triangles * VERTS_PER_TRIANGLE)
            ctx.finish()
            peer.check_gl_errors("engine light pass")
        finally:
            ctx.disable(ctx.CULL_FACE)
            peer.release_transients(transients, geom, owned=True)
        return tex

    def visibility(self, scene, gb, flt) -> np.ndarray:
        """(H, W) float32 visibility of shadowlab's G-buffer ``gb`` under engine filter ``flt``,
        with the map from GL's own culled light pass; row 0 at the top."""
        ctx, peer = self.ctx, self.peer
        taps = np.asarray(flt.taps, dtype=np.float32)
        if flt.pcss is not None:
            raise ValueError("the GL peer has no PCSS blocker search")
        if flt.rotation not in ("none", "interleaved_gradient_noise"):
            raise ValueError(f"the GL peer does not implement rotation {flt.rotation!r}")
        if len(taps) > MAX_ENGINE_TAPS:
            raise ValueError(f"at most {MAX_ENGINE_TAPS} taps in the GL peer, got {len(taps)}")
        light = scene.light
        height, width = gb.mask.shape
        depth_tex = self.light_pass(scene, flt.caster_faces)
        transients = [depth_tex]
        try:
            pos = np.concatenate([gb.position, gb.mask[..., None].astype(np.float32)], axis=2)
            pos_tex = ctx.texture((width, height), 4, np.ascontiguousarray(np.flipud(pos), dtype="f4").tobytes(),
                                  dtype="f4")
            nrm_tex = ctx.texture((width, height), 3, np.ascontiguousarray(np.flipud(gb.geometric_normal),
                                                                           dtype="f4").tobytes(), dtype="f4")
            out_tex = ctx.texture((width, height), 1, dtype="f4")
            transients += [pos_tex, nrm_tex, out_tex]
            for t in (pos_tex, nrm_tex, out_tex):
                t.filter = (ctx.NEAREST, ctx.NEAREST)
            compare = ENGINE_COMPARE_MODES.index(flt.compare)
            address = ENGINE_ADDRESS_MODES.index(flt.address)
            linear_filter = flt.compare in ("linear", "bilinear")
            sampler = ctx.sampler(filter=(ctx.LINEAR, ctx.LINEAR) if linear_filter else (ctx.NEAREST, ctx.NEAREST),
                                  repeat_x=address == ENGINE_ADDRESS_MODES.index("repeat"),
                                  repeat_y=address == ENGINE_ADDRESS_MODES.index("repeat"),
                                  compare_func="" if flt.compare == "linear" else "<=")
            if flt.address in ("border_lit", "border_shadow"):
                sampler.border_color = (1.0,) * 4 if flt.address == "border_lit" else (0.0,) * 4
            transients.append(sampler)
            prog = self._program(compare)
            pos_tex.use(0)
            nrm_tex.use(1)
            sampler.use(2)
            depth_tex.use(2)
            set_uniform(prog, "positions", 0)
            set_uniform(prog, "normals", 1)
            set_uniform(prog, "shadow_map", 2)
            set_uniform(prog, "depth_map", 2)
            view = light.view_from_world[0]
            write_matrix(prog, "light_clip_from_world", light.clip_from_view @ view)
            write_matrix(prog, "light_view_from_world", view)
            set_uniform(prog, "light_position", tuple(float(x) for x in light.position))
            set_uniform(prog, "to_light_dir", tuple(float(x) for x in np.linalg.inv(view)[:3, 2]))
            set_uniform(prog, "directional", int(light.type == "directional"))
            set_uniform(prog, "resolution", float(light.resolution))
            set_uniform(prog, "texel_factor", float(2.0 / (light.clip_from_view[0, 0] * light.resolution)))
            for name, value in (("constant", flt.constant), ("slope", flt.slope), ("max_bias", flt.max_bias),
                                ("normal_offset", flt.normal_offset)):
                set_uniform(prog, name, float(value))
            set_uniform(prog, "mode_tan", int(flt.slope_form == "tan"))
            set_uniform(prog, "combine_max", int(flt.combine == "max"))
            set_uniform(prog, "divide_by_w", int(flt.divide_by_w))
            set_uniform(prog, "offset_texels", int(flt.normal_offset_units == "texels"))
            set_uniform(prog, "offset_sin", int(flt.normal_offset_scale == "sin_theta"))
            set_uniform(prog, "n_taps", len(taps))
            set_uniform(prog, "rotate_ign", int(flt.rotation == "interleaved_gradient_noise"))
            set_uniform(prog, "image_height", float(height))
            padded = np.zeros((MAX_ENGINE_TAPS, 3), dtype="f4")
            padded[:len(taps)] = taps
            prog["taps"].write(padded.tobytes())
            quad = ctx.buffer(np.array([-1, -1, 1, -1, -1, 1, 1, 1], dtype="f4").tobytes())
            vao = ctx.vertex_array(prog, [(quad, "2f", "in_xy")])
            fbo = ctx.framebuffer(color_attachments=[out_tex])
            transients += [quad, vao, fbo]
            peer.reset_state(depth_test=False)
            fbo.use()
            fbo.viewport = (0, 0, width, height)
            vao.render(ctx.TRIANGLE_STRIP, vertices=4)
            ctx.finish()
            peer.check_gl_errors("engine lookup")
            out = np.frombuffer(out_tex.read(), dtype="f4").reshape(height, width)
            return np.ascontiguousarray(np.flipud(out))
        finally:
            peer.release_transients(transients)
