"""The moment family (evsm2, evsm4, msm) in GLSL on the Mesa llvmpipe peer (spot and directional lights).

An ordinary GPU implementation, float32 throughout, to check shadowlab's kernels against:

* light pass: :meth:`GLShadowRenderer.light_pass` (llvmpipe rasterizes the linear depth into an
  R32F texture, +inf where empty);
* warp pass (full screen over the map): t = clamp((z - near) / (far - near)), x = 2t - 1, into an
  RGBA32F texture: (e, e^2, n, n^2) with e = exp(c+ x), n = -exp(-c- x) for EVSM, (x, x^2, x^3, x^4)
  for MSM;
* prefilter: two full-screen passes (columns, then rows) of the separable box or Gaussian
  weights, edge-clamped texel fetches;
* visibility pass (full screen over the camera image): each pixel's receiver is the G-buffer
  position given (shadowlab's, uploaded as RGBA32F with the coverage mask in w), projected into
  the light; the moments are fetched bilinearly with edge-clamped corners (shadowlab's
  footprint: texel centres at +0.5, row 0 at the top of the light's view = GL row R - 1), then
  Chebyshev on the warped depth (EVSM) or the Hamburger / Hausdorff reconstruction (MSM).

Parameters are shadowlab's (``TECHNIQUE_PARAMS``, validated by ``check_params``).
"""
from __future__ import annotations

import numpy as np

from ..vocab.params import check_params
from .gl import read_texture, set_uniform, write_matrix
from .llvmpipe_glsl import VS_FULLSCREEN
from .llvmpipe_shadows import GLShadowRenderer

TECHNIQUES = ("evsm2", "evsm4", "msm")
METHOD = {"evsm2": 0, "evsm4": 1, "msm": 2}
MAX_WEIGHTS = 255  # the prefilter's largest width (MAX_KERNEL_SIDE)

FS_WARP = """
#version 330 core
uniform sampler2D linear_map;
uniform float near;
uniform float far;
uniform int method;
uniform float c_pos;
uniform float c_neg;
layout(location = 0) out vec4 moments;
void main() {
    float z = texelFetch(linear_map, ivec2(gl_FragCoord.xy), 0).r;
    float t = isinf(z) ? 1.0 : clamp((z - near) / (far - near), 0.0, 1.0);
    float x = 2.0 * t - 1.0;
    if (method == 2) {
        moments = vec4(x, x * x, x * x * x, x * x * x * x);
    } else {
        float e = exp(c_pos * x);
        float n = -exp(-c_neg * x);
        moments = vec4(e, e * e, n, n * n);
    }
}
"""

FS_BLUR = """
#version 330 core
uniform sampler2D src;
uniform int axis;
uniform int width;
uniform int res;
uniform float weights[%(max_weights)d];
layout(location = 0) out vec4 blurred;
void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    int half_width = width / 2;
    vec4 acc = vec4(0.0);
    for (int k = 0; k < width; ++k) {
        ivec2 q = p;
        if (axis == 0) q.x = clamp(p.x + k - half_width, 0, res - 1);
        else q.y = clamp(p.y + k - half_width, 0, res - 1);
        acc += weights[k] * texelFetch(src, q, 0);
    }
    blurred = acc;
}
"""

FS_VISIBILITY = """
#version 330 core
uniform sampler2D gb_position;
uniform sampler2D moment_map;
uniform mat4 light_clip_from_world;
uniform mat4 light_view;
uniform int res;
uniform float near;
uniform float far;
uniform int method;
uniform float c_pos;
uniform float c_neg;
uniform float min_variance;
uniform float bleed;
uniform float alpha;
uniform float depth_bias;
uniform int hausdorff;
layout(location = 0) out float vis;

vec4 fetch(int row, int col) {
    row = clamp(row, 0, res - 1);
    col = clamp(col, 0, res - 1);
    return texelFetch(moment_map, ivec2(col, res - 1 - row), 0);
}

float chebyshev(float mean, float second, float t, float floor_variance, float a) {
    if (t <= mean) return 1.0;
    float variance = max(second - mean * mean, floor_variance);
    float dd = t - mean;
    float p = variance / (variance + dd * dd);
    return clamp((p - a) / (1.0 - a), 0.0, 1.0);
}

float expect_cubic(vec4 b, float p, float q, float r) {
    return b.z - (p + q + r) * b.y + (p * q + p * r + q * r) * b.x - p * q * r;
}

float msm_intensity(vec4 b, float xf) {
    b = mix(b, vec4(0.0, 0.63, 0.0, 0.63), alpha);
    float d22 = b.y - b.x * b.x;
    if (!(d22 > 0.0)) return 0.0;
    float l32 = (b.z - b.x * b.y) / d22;
    float d33 = b.w - b.y * b.y - l32 * l32 * d22;
    if (!(d33 > 0.0)) return 0.0;
    float y2 = xf - b.x;
    float y3 = xf * xf - b.y - l32 * y2;
    float c3 = y3 / d33;
    float c2 = y2 / d22 - l32 * c3;
    float c1 = 1.0 - b.x * c2 - b.y * c3;
    if (c3 == 0.0) return 0.0;
    float p = c2 / c3;
    float q = c1 / c3;
    float disc = 0.25 * p * p - q;
    if (disc < 0.0) return 0.0;
    float r = sqrt(disc);
    float x2 = -0.5 * p - r;
    float x3 = -0.5 * p + r;
    float g;
    if (hausdorff != 0 && (x2 < -1.0 || x3 > 1.0)) {
        if (xf <= -1.0) return 0.0;
        if (xf >= 1.0) return 1.0;
        float eq = b.z - xf * b.y - b.x + xf;
        if (eq == 0.0) return 0.0;
        float xm = (b.w - xf * b.z - b.y + xf * b.x) / eq;
        g = expect_cubic(b, xf, xm, 1.0) / ((-1.0 - xf) * (-1.0 - xm) * (-2.0));
        if (-1.0 < xm && xm < xf) g += expect_cubic(b, -1.0, xf, 1.0) / ((xm + 1.0) * (xm - xf) * (xm - 1.0));
    } else if (xf <= x2) {
        g = 0.0;
    } else {
        float w2 = (x3 != x2) ? (b.y - b.x * (xf + x3) + xf * x3) / ((x2 - xf) * (x2 - x3)) : 0.0;
        g = (xf <= x3) ? w2 : 1.0 - (b.y - b.x * (x2 + x3) + x2 * x3) / ((xf - x2) * (xf - x3));
    }
    return clamp(g, 0.0, 1.0);
}

void main() {
    vec4 pos = texelFetch(gb_position, ivec2(gl_FragCoord.xy), 0);
    vis = 1.0;
    if (pos.w == 0.0) return;
    vec4 c = light_clip_from_world * vec4(pos.xyz, 1.0);
    if (c.w <= 0.0) return;
    vec3 ndc = c.xyz / c.w;
    float fres = float(res);
    float u = (ndc.x + 1.0) * 0.5 * fres;
    float v = (1.0 - ndc.y) * 0.5 * fres;
    float d = 0.5 * ndc.z + 0.5;
    if (!(d >= 0.0 && d <= 1.0 && u >= 0.0 && u < fres && v >= 0.0 && v < fres)) return;
    float lin = -(light_view * vec4(pos.xyz, 1.0)).z;
    float t = clamp((lin - near) / (far - near), 0.0, 1.0);
    float bu = u - 0.5;
    float bv = v - 0.5;
    float iu = floor(bu);
    float iv = floor(bv);
    float fu = bu - iu;
    float fv = bv - iv;
    int cu = int(iu);
    int cv = int(iv);
    vec4 b = mix(mix(fetch(cv, cu), fetch(cv, cu + 1), fu), mix(fetch(cv + 1, cu), fetch(cv + 1, cu + 1), fu), fv);
    if (method == 2) {
        vis = 1.0 - msm_intensity(b, 2.0 * (t - depth_bias) - 1.0);
        return;
    }
    float x = 2.0 * t - 1.0;
    float e = exp(c_pos * x);
    float slope = 2.0 * c_pos * e;
    vis = chebyshev(b.x, b.y, e, min_variance * slope * slope, bleed);
    if (method == 1) {
        float n = -exp(-c_neg * x);
        float nslope = -2.0 * c_neg * n;
        vis = min(vis, chebyshev(b.z, b.w, n, min_variance * nslope * nslope, bleed));
    }
}
"""


class GLMomentRenderer:
    """evsm2, evsm4 and msm on the peer of a :class:`GLShadowRenderer` (programs compiled once)."""

    def __init__(self, renderer: GLShadowRenderer) -> None:
        self.gl = renderer
        self.peer = renderer.peer
        self.ctx = renderer.ctx
        self._warp = self.ctx.program(vertex_shader=VS_FULLSCREEN, fragment_shader=FS_WARP)
        self._blur = self.ctx.program(vertex_shader=VS_FULLSCREEN,
                                      fragment_shader=FS_BLUR % {"max_weights": MAX_WEIGHTS})
        self._vis = self.ctx.program(vertex_shader=VS_FULLSCREEN, fragment_shader=FS_VISIBILITY)

    def _texture(self, size, components: int, data=None):
        tex = self.ctx.texture(size, components, data=data, dtype="f4")
        tex.filter = (self.ctx.NEAREST, self.ctx.NEAREST)
        tex.repeat_x = tex.repeat_y = False
        return tex

    def _fullscreen(self, prog, target, size, transients) -> None:
        fbo = self.ctx.framebuffer(color_attachments=[target])
        transients.append(fbo)
        fbo.use()
        fbo.viewport = (0, 0, *size)
        vao = self.ctx.vertex_array(prog, [])
        transients.append(vao)
        self.peer.draw_timed(vao, 3)

    def visibility(self, scene, gb, technique: str, params: dict | None = None) -> np.ndarray:
        """(H, W) float32 visibility of ``technique`` for the receivers of shadowlab's G-buffer
        ``gb`` of ``scene`` (spot or directional light), row 0 at the top."""
        if technique not in TECHNIQUES:
            raise ValueError(f"GLMomentRenderer implements {', '.join(TECHNIQUES)}, not {technique!r}")
        light = scene.light
        if light.type not in ("spot", "directional"):
            raise ValueError("the GL moment peer draws spot and directional lights")
        full = check_params(technique, dict(params or {}))
        res, (h, w) = int(light.resolution), gb.mask.shape
        view, proj = light.view_from_world[0], light.clip_from_view
        method = METHOD[technique]
        c_pos = float(full.get("positive_exponent", 0.0))
        c_neg = float(full.get("negative_exponent", 0.0))
        width = int(full["blur"])
        k = np.arange(width) - width // 2
        weights = np.ones(width) if full["filter"] == "box" else np.exp(-0.5 * (k / (width / 6.0)) ** 2)
        weights = np.zeros(MAX_WEIGHTS) + np.pad(weights / weights.sum(), (0, MAX_WEIGHTS - width))
        geom = self.gl.upload(scene.triangles())
        sm = self.gl.light_pass(geom, light.view_from_world, proj, res, light=light)
        transients = []
        try:
            self.peer.reset_state(depth_test=False)
            warped, tmp, blurred = (self._texture((res, res), 4) for _ in range(3))
            transients += [warped, tmp, blurred]
            sm.linear_tex.use(location=0)
            set_uniform(self._warp, "linear_map", 0)
            for name, value in (("near", float(light.near)), ("far", float(light.far)), ("method", method),
                                ("c_pos", c_pos), ("c_neg", c_neg)):
                set_uniform(self._warp, name, value)
            self._fullscreen(self._warp, warped, (res, res), transients)
            self._blur["weights"].write(weights.astype(np.float32).tobytes())
            for axis, src, dst in ((0, warped, tmp), (1, tmp, blurred)):
                src.use(location=0)
                for name, value in (("src", 0), ("axis", axis), ("width", width), ("res", res)):
                    set_uniform(self._blur, name, value)
                self._fullscreen(self._blur, dst, (res, res), transients)
            positions = np.concatenate([gb.position, gb.mask[..., None].astype(np.float32)], axis=-1)
            pos_tex = self._texture((w, h), 4, np.ascontiguousarray(np.flipud(positions), dtype=np.float32).tobytes())
            vis_tex = self._texture((w, h), 1)
            transients += [pos_tex, vis_tex]
            pos_tex.use(location=0)
            blurred.use(location=1)
            prog = self._vis
            write_matrix(prog, "light_clip_from_world", proj @ view)
            write_matrix(prog, "light_view", view)
            for name, value in (("gb_position", 0), ("moment_map", 1), ("res", res), ("near", float(light.near)),
                                ("far", float(light.far)), ("method", method), ("c_pos", c_pos), ("c_neg", c_neg),
                                ("min_variance", float(full.get("min_variance", 0.0))),
                                ("bleed", float(full.get("light_bleed_reduction", 0.0))),
                                ("alpha", float(full.get("moment_bias", 0.0))),
                                ("depth_bias", float(full.get("depth_bias", 0.0))),
                                ("hausdorff", int(full.get("variant") == "hausdorff"))):
                set_uniform(prog, name, value)
            self._fullscreen(prog, vis_tex, (w, h), transients)
            vis = read_texture(vis_tex, np.float32, 1, w, h)
            self.peer.check_gl_errors(f"GLMomentRenderer.visibility({technique})")
        finally:
            sm.release()
            self.peer.release_transients(transients, geom, True)
        return vis

    def release(self) -> None:
        for prog in (self._warp, self._blur, self._vis):
            prog.release()
