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

import moderngl

from ..core.techniques import check_params, grid_taps, poisson_disk, vogel_disk
from .llvmpipe import GLGeometry, GLPeer, _as_matrix, _as_triangles

__all__ = ["GLShadowRenderer", "GLShadowGeometry", "GLShadowMap", "TECHNIQUES"]

TECHNIQUES = ("hard", "bias", "pcf", "pcss")
LIGHT_TYPES = {"spot": 0, "directional": 1}
# Most disk taps (poisson / vogel PCF) passed as a uniform array.
MAX_DISK_TAPS = 256
# Texels (per side) one fragment of the min-reduction pass folds into one.
MIN_REDUCE_BLOCK = 16
_VERTS_PER_TRI = 3
_CLEAR_DEPTH = 1.0
_LIT = 1.0  # visibility of background pixels
_PCF_KERNELS = {"single": 0, "box": 1, "poisson": 2, "vogel": 3, "bilinear": 4}

# --------------------------------------------------------------------------------------
# Shaders

_VS_LIGHT = """
#version 330 core
uniform mat4 clip_from_world;
uniform mat4 view_from_world;
in vec3 in_position;
out float v_linear;               // -z_view: distance along the light's view axis
void main() {
    v_linear = -(view_from_world * vec4(in_position, 1.0)).z;
    gl_Position = clip_from_world * vec4(in_position, 1.0);
}
"""

_FS_LIGHT = """
#version 330 core
in float v_linear;
layout(location = 0) out float out_linear;
void main() { out_linear = v_linear; }
"""

_VS_FULLSCREEN = """
#version 330 core
void main() {
    // One triangle covering the viewport: (-1,-1), (3,-1), (-1,3).
    vec2 p = vec2(float((gl_VertexID & 1) << 2) - 1.0, float((gl_VertexID & 2) << 1) - 1.0);
    gl_Position = vec4(p, 0.0, 1.0);
}
"""

_FS_MIN_REDUCE = """
#version 330 core
uniform sampler2D src;
uniform ivec2 src_size;
layout(location = 0) out float out_min;
void main() {
    ivec2 base = ivec2(gl_FragCoord.xy) * %(block)d;
    float m = uintBitsToFloat(0x7f800000u);   // +inf: empty
    for (int j = 0; j < %(block)d; ++j) {
        for (int i = 0; i < %(block)d; ++i) {
            ivec2 t = base + ivec2(i, j);
            if (t.x < src_size.x && t.y < src_size.y) m = min(m, texelFetch(src, t, 0).r);
        }
    }
    out_min = m;
}
""" % {"block": MIN_REDUCE_BLOCK}

_VS_CAMERA = """
#version 330 core
uniform mat4 clip_from_world;
in vec3 in_position;              // world space
in vec3 in_face_normal;           // unit face normal (same for the 3 corners)
smooth out vec3 v_position;
flat out vec3 v_face_normal;
void main() {
    v_position = in_position;
    v_face_normal = in_face_normal;
    gl_Position = clip_from_world * vec4(in_position, 1.0);
}
"""

_FS_GBUFFER = """
#version 330 core
uniform vec3 eye;
smooth in vec3 v_position;
flat in vec3 v_face_normal;
layout(location = 0) out vec4 out_position;
layout(location = 1) out vec4 out_normal;
void main() {
    vec3 n = v_face_normal;
    // Two-sided surfaces: the side the camera sees is the front (as shadowlab's G-buffer).
    if (dot(n, eye - v_position) < 0.0) n = -n;
    out_position = vec4(v_position, 1.0);    // w = 1: covered
    out_normal = vec4(n, 0.0);
}
"""

# The visibility function: shadowlab.techniques' kernels for one (spot / directional) face.
# Compile-time constants (#define): LTYPE, TECHNIQUE, KERNEL, BOX_HALF, NTAPS, USE_PLANE,
# BLOCKER_N, FILTER_N.
_GLSL_VISIBILITY = """
uniform mat4 light_view;          // view_from_world of the light
uniform mat4 light_view_inv;
uniform mat4 light_proj;          // clip_from_view of the light
uniform vec3 light_pos;
uniform float res;                // map side in texels
uniform int ires;
uniform float texel_factor;       // 2 / (proj[0,0] R): texel world size (per unit depth if spot)
uniform sampler2D depth_map;      // window depth, GL texel (col, R-1-row)
uniform sampler2D linear_map;     // linear depth (world units), +inf where empty
uniform sampler2D min_blocker_map;  // 1x1: min of linear_map
uniform float normal_offset;      // texels
// comparison techniques
uniform float constant_bias, slope_bias, max_bias;
uniform int mode_tan;
uniform int rotate, seed;
uniform vec2 taps[NTAPS_ARRAY];
// pcss
uniform float near, light_width, search_radius, max_search, max_filter, blocker_bias, linear_bias;
uniform int search_fixed;

const float PI = 3.14159265358979323846;

float pixel_hash(int row, int col, int s) {
    // shadowlab.lightspace.pixel_hash: PCG output function on 32-bit words.
    uint state = (uint(row) * 73856093u) ^ (uint(col) * 19349663u) ^ (uint(s) * 83492791u);
    state = state * 747796405u + 2891336453u;
    uint word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    word = (word >> 22u) ^ word;
    return float(word >> 8u) * (1.0 / 16777216.0);
}

bool project(vec3 p, out float u, out float v, out float d, out float lin) {
    vec4 vp = light_view * vec4(p, 1.0);
    vec4 c = light_proj * vp;
    lin = -vp.z;
    if (c.w <= 0.0) { u = 0.0; v = 0.0; d = 0.0; return false; }
    u = (c.x / c.w + 1.0) * 0.5 * res;
    v = (1.0 - c.y / c.w) * 0.5 * res;
    d = 0.5 * c.z / c.w + 0.5;
    return true;
}

bool on_map(float u, float v) { return 0.0 <= u && u < res && 0.0 <= v && v < res; }

ivec2 map_texel(float u, float v) { return ivec2(int(u), ires - 1 - int(v)); }

void texel_ray(float u, float v, out vec3 o, out vec3 dir) {
    float xn = 2.0 * u / res - 1.0;
    float yn = 1.0 - 2.0 * v / res;
#if LTYPE == 1
    float vx = (xn - light_proj[3][0]) / light_proj[0][0];
    float vy = (yn - light_proj[3][1]) / light_proj[1][1];
    o = (light_view_inv * vec4(vx, vy, 0.0, 1.0)).xyz;
    dir = -light_view_inv[2].xyz;
#else
    // x_ndc = P00 x / (-z) - P02 (P02 = 0 unless the frustum is off-centre).
    float vx = (xn + light_proj[2][0]) / light_proj[0][0];
    float vy = (yn + light_proj[2][1]) / light_proj[1][1];
    o = light_view_inv[3].xyz;
    dir = mat3(light_view_inv) * vec3(vx, vy, -1.0);
#endif
}

// Receiver depth at tap (u, v): where the tap's light ray meets the receiver's tangent
// plane (receiver-plane depth bias); false when not in front of the light.
bool plane_depth(float u, float v, vec3 q, vec3 n, bool linear, out float depth) {
    vec3 o, dir;
    texel_ray(u, v, o, dir);
    vec3 h = q;
    float denom = dot(n, dir);
    if (abs(denom) >= 1e-12) {
        float t = dot(n, q - o) / denom;
        if (t > 0.0) h = o + t * dir;
    }
    float tu, tv, d, lin;
    bool ok = project(h, tu, tv, d, lin);
    depth = linear ? lin : d;
    return ok;
}

// Per-texel change (along u, along v) of the receiver plane's depth at (u, v): window depth
// (and 1/linear depth for spot lights, linear depth for directional ones) is affine in
// (u, v) across a plane (shadowlab.techniques._plane_gradient).
vec2 plane_gradient(float u, float v, vec3 q, vec3 n, float depth, bool linear) {
    float du, dv;
    if (!plane_depth(u + 1.0, v, q, n, linear, du) || !plane_depth(u, v + 1.0, q, n, linear, dv)) return vec2(0.0);
#if LTYPE == 0
    if (linear) return vec2(1.0 / du - 1.0 / depth, 1.0 / dv - 1.0 / depth);
#endif
    return vec2(du - depth, dv - depth);
}

// Linear depth of the receiver plane at a tap offset (du, dv) texels from the receiver.
float receiver_linear(float z, vec2 g, float du, float dv) {
#if USE_PLANE
#if LTYPE == 1
    return z + du * g.x + dv * g.y;
#else
    float inv = 1.0 / z + du * g.x + dv * g.y;
    return inv > 0.0 ? 1.0 / inv : uintBitsToFloat(0x7f800000u);
#endif
#else
    return z;
#endif
}

float slope_bias_of(float cos_theta) {
    float c = clamp(cos_theta, 0.0, 1.0);
    float b;
    if (mode_tan != 0) b = constant_bias + slope_bias * sqrt(max(1.0 - c * c, 0.0)) / max(c, 1e-6);
    else b = max(slope_bias * (1.0 - c), constant_bias);
    return min(b, max_bias);
}

// g: the receiver plane's window-depth gradient from (u0, v0) (zero without the plane).
float compare_at(float u, float v, float d, float b, float u0, float v0, vec2 g) {
    if (!on_map(u, v)) return 1.0;
#if USE_PLANE
    // At the tap's texel centre, where the depth was sampled; empty texels (1.0) never shadow.
    d = min(d + (floor(u) + 0.5 - u0) * g.x + (floor(v) + 0.5 - v0) * g.y, 1.0);
#endif
    return (d - b <= texelFetch(depth_map, map_texel(u, v), 0).r) ? 1.0 : 0.0;
}

float visibility(vec3 p, vec3 n, int row, int col) {
    float u, v, d, lin;
    vec3 q = p;
    if (normal_offset > 0.0) {
        project(p, u, v, d, lin);
#if LTYPE == 1
        float texel = texel_factor;
#else
        float texel = texel_factor * max(lin, 0.0);
#endif
        q = p + n * (normal_offset * texel);
    }
    bool ok = project(q, u, v, d, lin);
    if (!ok || !(0.0 <= d && d <= 1.0) || !on_map(u, v)) return 1.0;   // outside the frustum: lit
#if TECHNIQUE == 0
#if LTYPE == 1
    vec3 l = light_view_inv[2].xyz;
#else
    vec3 l = light_pos - p;
    float ll = length(l);
    l = ll == 0.0 ? vec3(0.0, 0.0, 1.0) : l / ll;
#endif
    float b = slope_bias_of(dot(n, l));
    vec2 g = vec2(0.0);
#if USE_PLANE
    g = plane_gradient(u, v, q, n, d, false);
#endif
#if KERNEL == 0
    return compare_at(u, v, d, b, u, v, g);
#elif KERNEL == 1
    float cu = floor(u) + 0.5, cv = floor(v) + 0.5;
    float acc = 0.0;
    for (int j = -BOX_HALF; j <= BOX_HALF; ++j)
        for (int i = -BOX_HALF; i <= BOX_HALF; ++i)
            acc += compare_at(cu + float(i), cv + float(j), d, b, u, v, g);
    return acc / float((2 * BOX_HALF + 1) * (2 * BOX_HALF + 1));
#elif KERNEL == 4
    float bu = u - 0.5, bv = v - 0.5;
    float iu = floor(bu), iv = floor(bv);
    float fu = bu - iu, fv = bv - iv;
    float c00 = compare_at(iu + 0.5, iv + 0.5, d, b, u, v, g);
    float c10 = compare_at(iu + 1.5, iv + 0.5, d, b, u, v, g);
    float c01 = compare_at(iu + 0.5, iv + 1.5, d, b, u, v, g);
    float c11 = compare_at(iu + 1.5, iv + 1.5, d, b, u, v, g);
    return (c00 * (1.0 - fu) + c10 * fu) * (1.0 - fv) + (c01 * (1.0 - fu) + c11 * fu) * fv;
#else
    float angle = rotate != 0 ? 2.0 * PI * pixel_hash(row, col, seed) : 0.0;
    float ca = cos(angle), sa = sin(angle);
    float acc = 0.0;
    for (int k = 0; k < NTAPS; ++k) {
        vec2 t = taps[k];
        acc += compare_at(u + (t.x * ca - t.y * sa), v + (t.x * sa + t.y * ca), d, b, u, v, g);
    }
    return acc / float(NTAPS);
#endif
#else
    // PCSS (shadowlab.techniques._pcss_kernel, square light: grid taps, no rotation).
    float z_receiver = lin;
    float su = 0.0, sv = 0.0;
    if (rotate != 0) {
        float h1 = pixel_hash(row, col, seed);
        float h2 = pixel_hash(col, row, seed + 1);
        su = (h1 - 0.5) * 2.0 / float(FILTER_N);
        sv = (h2 - 0.5) * 2.0 / float(FILTER_N);
    }
#if LTYPE == 1
    float tpw = 1.0 / texel_factor;
#else
    float tpw = 1.0 / (texel_factor * z_receiver);
#endif
    vec2 g = vec2(0.0);
#if USE_PLANE
    g = plane_gradient(u, v, q, n, z_receiver, true);
#endif
    float min_blocker = texelFetch(min_blocker_map, ivec2(0, 0), 0).r;
    if (isinf(min_blocker)) min_blocker = near;
    float search;
    if (search_fixed != 0) search = search_radius;
    else {
#if LTYPE == 1
        search = (z_receiver - min_blocker) * light_width * 0.5 * tpw;
#else
        float zb = max(min_blocker, near);
        search = 0.5 * light_width * (z_receiver - zb) / zb * tpw;
#endif
    }
    search = min(max(search, 0.0), max_search);
    float blocker_sum = 0.0;
    int blocker_count = 0;
    for (int k = 0; k < BLOCKER_N * BLOCKER_N; ++k) {
        if (search == 0.0 && k > 0) break;   // a zero-size region is one texel
        // Inclusive grid (grid_taps(..., inclusive=True)): reaches the region's edges.
#if BLOCKER_N > 1
        float gu = -1.0 + 2.0 * float(k % BLOCKER_N) / float(BLOCKER_N - 1);
        float gv = -1.0 + 2.0 * float(k / BLOCKER_N) / float(BLOCKER_N - 1);
#else
        float gu = 0.0, gv = 0.0;
#endif
        float tu = u + search * gu, tv = v + search * gv;
        if (!on_map(tu, tv)) continue;
        float stored = texelFetch(linear_map, map_texel(tu, tv), 0).r;
        float zr = receiver_linear(z_receiver, g, floor(tu) + 0.5 - u, floor(tv) + 0.5 - v);
        if (stored < zr - blocker_bias) { blocker_sum += stored; blocker_count += 1; }
    }
    if (blocker_count == 0) return 1.0;
    float d_blocker = blocker_sum / float(blocker_count);
#if LTYPE == 1
    float penumbra = (z_receiver - d_blocker) * light_width;
#else
    float penumbra = (z_receiver - d_blocker) * light_width / d_blocker;
#endif
    float radius = min(0.5 * penumbra * tpw, max_filter);
    if (radius <= 0.0)
        return (z_receiver - linear_bias > texelFetch(linear_map, map_texel(u, v), 0).r) ? 0.0 : 1.0;
    float acc = 0.0;
    for (int k = 0; k < FILTER_N * FILTER_N; ++k) {
        float fu_ = (float(k % FILTER_N) + 0.5) / float(FILTER_N) * 2.0 - 1.0 + su;
        float fv_ = (float(k / FILTER_N) + 0.5) / float(FILTER_N) * 2.0 - 1.0 + sv;
        float bu = u + radius * fu_ - 0.5, bv = v + radius * fv_ - 0.5;
        float iu = floor(bu), iv = floor(bv);
        float fu = bu - iu, fv = bv - iv;
        float tap = 0.0;
        for (int corner = 0; corner < 4; ++corner) {
            float cu = iu + 0.5 + float(corner & 1);
            float cv = iv + 0.5 + float(corner >> 1);
            float w = ((corner & 1) != 0 ? fu : 1.0 - fu) * ((corner >> 1) != 0 ? fv : 1.0 - fv);
            if (w == 0.0) continue;
            float lit = 1.0;
            if (on_map(cu, cv)) {
                float zr = receiver_linear(z_receiver, g, cu - u, cv - v);
                if (zr - linear_bias > texelFetch(linear_map, map_texel(cu, cv), 0).r) lit = 0.0;
            }
            tap += w * lit;
        }
        acc += tap;
    }
    return acc / float(FILTER_N * FILTER_N);
#endif
}
"""

_FS_FORWARD = """
#version 330 core
%(defines)s
uniform vec3 eye;
uniform int image_height;
smooth in vec3 v_position;
flat in vec3 v_face_normal;
layout(location = 0) out float out_visibility;
%(visibility)s
void main() {
    vec3 n = v_face_normal;
    if (dot(n, eye - v_position) < 0.0) n = -n;
    int col = int(gl_FragCoord.x);
    int row = image_height - 1 - int(gl_FragCoord.y);
    out_visibility = visibility(v_position, n, row, col);
}
"""

_FS_DEFERRED = """
#version 330 core
%(defines)s
uniform int image_height;
uniform sampler2D gb_position;    // xyz world position, w = 1 where covered
uniform sampler2D gb_normal;      // xyz geometric normal facing the camera
layout(location = 0) out float out_visibility;
%(visibility)s
void main() {
    ivec2 px = ivec2(gl_FragCoord.xy);
    vec4 p = texelFetch(gb_position, px, 0);
    if (p.w == 0.0) { out_visibility = 1.0; return; }
    vec3 n = texelFetch(gb_normal, px, 0).xyz;
    out_visibility = visibility(p.xyz, n, image_height - 1 - px.y, px.x);
}
"""

# --------------------------------------------------------------------------------------
# Resources


class GLShadowGeometry:
    """A triangle soup resident in GL buffers: positions and flat unit face normals.

    Face normals are computed in float64 from the input triangles (shadowlab's
    ``geometric_normal`` before orientation) and uploaded as float32, one copy per corner.
    """

    def __init__(self, ctx, triangles: np.ndarray) -> None:
        tris64 = np.asarray(triangles, dtype=np.float64)
        pos = _as_triangles(tris64, "triangles")
        self.n_triangles = int(pos.shape[0])
        g = np.cross(tris64[:, 1] - tris64[:, 0], tris64[:, 2] - tris64[:, 0])
        length = np.linalg.norm(g, axis=1, keepdims=True)
        g = np.where(length > 0, g / np.where(length > 0, length, 1.0), g)
        normals = np.repeat(g[:, None, :], _VERTS_PER_TRI, axis=1).astype(np.float32)
        self.pos_vbo = ctx.buffer(pos.tobytes()) if self.n_triangles else None
        self.nrm_vbo = ctx.buffer(np.ascontiguousarray(normals).tobytes()) if self.n_triangles else None
        self.released = False

    def release(self) -> None:
        """Free the GL buffers (idempotent)."""
        for buf in (self.pos_vbo, self.nrm_vbo):
            if buf is not None:
                buf.release()
        self.pos_vbo = self.nrm_vbo = None
        self.released = True

    def __enter__(self) -> "GLShadowGeometry":
        return self

    def __exit__(self, *exc) -> None:
        self.release()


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
        if kind not in LIGHT_TYPES:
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


def _write_matrix(prog, name: str, m: np.ndarray) -> None:
    # GLSL mat4 uniforms are column-major: the row-major bytes of M.T.
    member = prog.get(name, None)
    if member is not None:
        member.write(np.ascontiguousarray(_as_matrix(m, name).T).tobytes())


def _set(prog, name: str, value) -> None:
    member = prog.get(name, None)  # uniforms the compiler removed as unused are absent
    if member is not None:
        member.value = value


class GLShadowRenderer:
    """Shadow-mapping techniques on a :class:`~shadowlab.peers.llvmpipe.GLPeer` context.

    Programs are compiled once per technique configuration (the kernel shape and tap
    counts are compile-time constants, as a real renderer would specialise them) and kept.
    """

    def __init__(self, peer: GLPeer) -> None:
        self.peer = peer
        self.ctx = peer.ctx
        self._programs: dict = {}
        self._prog_light = self.ctx.program(vertex_shader=_VS_LIGHT, fragment_shader=_FS_LIGHT)
        self._prog_reduce = self.ctx.program(vertex_shader=_VS_FULLSCREEN, fragment_shader=_FS_MIN_REDUCE)
        self._prog_gbuffer = self.ctx.program(vertex_shader=_VS_CAMERA, fragment_shader=_FS_GBUFFER)

    # ------------------------------------------------------------------ geometry
    def upload(self, triangles) -> GLShadowGeometry:
        """Upload a (T, 3, 3) world-space triangle soup once for repeated renders."""
        return GLShadowGeometry(self.ctx, np.asarray(triangles))

    def _geometry(self, handle_or_triangles) -> tuple[GLShadowGeometry, bool]:
        """(geometry, owned): owned geometry is released after the call."""
        if isinstance(handle_or_triangles, GLShadowGeometry):
            if handle_or_triangles.released:
                raise ValueError("GLShadowGeometry has been released")
            return handle_or_triangles, False
        if isinstance(handle_or_triangles, GLGeometry):
            cached = getattr(handle_or_triangles, "_shadow_geometry", None)
            if cached is None or cached.released:
                if handle_or_triangles.released:
                    raise ValueError("GLGeometry has been released")
                raw = handle_or_triangles._pos_vbo.read() if handle_or_triangles.n_triangles else b""
                tris = np.frombuffer(raw, dtype=np.float32).reshape(-1, 3, 3)
                cached = self.upload(tris)
                handle_or_triangles._shadow_geometry = cached
            return cached, False
        return self.upload(handle_or_triangles), True

    # ------------------------------------------------------------------ helpers
    def _draw_timed(self, vao, vertices: int) -> float:
        """Draw between two ``ctx.finish()`` calls; returns the seconds in between."""
        self.ctx.finish()
        t0 = time.perf_counter()
        if vertices:
            vao.render(moderngl.TRIANGLES, vertices=vertices)
        self.ctx.finish()
        return time.perf_counter() - t0

    def _float_texture(self, size, components: int):
        tex = self.ctx.texture(size, components, dtype="f4")
        tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        tex.repeat_x = tex.repeat_y = False
        return tex

    def _prepare_state(self, depth_test: bool) -> None:
        ctx = self.ctx
        self.peer._drain_gl_errors()
        if depth_test:
            ctx.enable(moderngl.DEPTH_TEST)
        else:
            ctx.disable(moderngl.DEPTH_TEST)
        ctx.disable(moderngl.CULL_FACE | moderngl.BLEND)
        ctx.depth_func = "<"
        ctx.wireframe = False

    # ------------------------------------------------------------------ light pass
    def light_pass(self, handle_or_triangles, light_view, light_proj, resolution: int, light=None,
                   timings: dict | None = None) -> GLShadowMap:
        """Render the light's depth (DEPTH32F) and linear depth (R32F) textures.

        ``timings['light_s']``: seconds of the draw between two ``ctx.finish()``.
        The caller releases the returned :class:`GLShadowMap`.
        """
        view = _single_view(light_view)
        proj = np.asarray(light_proj, dtype=np.float64)
        kind = _light_type_of(proj, light)
        res = int(resolution)
        geom, owned = self._geometry(handle_or_triangles)
        peer, ctx = self.peer, self.ctx
        self._prepare_state(depth_test=True)
        transients = []
        depth_tex = linear_tex = None
        try:
            depth_tex = peer._depth_texture_f32(res, res)
            depth_tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
            linear_tex = self._float_texture((res, res), 1)
            fbo = ctx.framebuffer(color_attachments=[linear_tex], depth_attachment=depth_tex)
            transients.append(fbo)
            fbo.use()
            fbo.viewport = (0, 0, res, res)
            fbo.clear(math.inf, math.inf, math.inf, math.inf, depth=_CLEAR_DEPTH)
            prog = self._prog_light
            _write_matrix(prog, "clip_from_world", proj @ view)
            _write_matrix(prog, "view_from_world", view)
            vao = None
            if geom.n_triangles:
                vao = ctx.vertex_array(prog, [(geom.pos_vbo, "3f", "in_position")])
                transients.append(vao)
            seconds = self._draw_timed(vao, geom.n_triangles * _VERTS_PER_TRI)
            peer._check_gl_errors("light_pass")
        except BaseException:
            for tex in (depth_tex, linear_tex):
                if tex is not None:
                    tex.release()
            raise
        finally:
            self._release_transients(transients, geom, owned)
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
        self._prepare_state(depth_test=False)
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
                _set(prog, "src", 0)
                _set(prog, "src_size", size)
                total += self._draw_timed(vao, 3)
                self.peer._default_fbo.use()
                fbo.release()
                if owned_src is not None:
                    owned_src.release()
                src, size, owned_src = dst, out_size, dst
                if out_size == (1, 1):
                    break
            self.peer._check_gl_errors("reduce_min")
        finally:
            vao.release()
        sm.min_tex = src
        if timings is not None:
            timings["light_reduce_s"] = total

    def render_shadow_map(self, handle_or_triangles, light_view, light_proj, resolution: int,
                          timings: dict | None = None, light=None) -> np.ndarray:
        """The light pass read back: (R, R) float32 window depth, 1.0 empty, row 0 at the top."""
        sm = self.light_pass(handle_or_triangles, light_view, light_proj, resolution, light=light, timings=timings)
        try:
            return self.peer._read(sm.depth_tex, np.float32, 1, sm.resolution, sm.resolution)
        finally:
            sm.release()

    def read_linear(self, sm: GLShadowMap) -> np.ndarray:
        """(R, R) float32 linear depth of a light pass, +inf empty, row 0 at the top."""
        return self.peer._read(sm.linear_tex, np.float32, 1, sm.resolution, sm.resolution)

    # ------------------------------------------------------------------ visibility
    def _program(self, mode: str, defines: dict):
        key = (mode, tuple(sorted(defines.items())))
        prog = self._programs.get(key)
        if prog is None:
            text = "\n".join(f"#define {k} {v}" for k, v in sorted(defines.items()))
            fs = (_FS_FORWARD if mode == "forward" else _FS_DEFERRED) % {
                "defines": text, "visibility": _GLSL_VISIBILITY}
            vs = _VS_CAMERA if mode == "forward" else _VS_FULLSCREEN
            prog = self.ctx.program(vertex_shader=vs, fragment_shader=fs)
            self._programs[key] = prog
        return prog

    def _configure(self, technique: str, params: dict, sm: GLShadowMap, light):
        """(defines, uniforms) of a technique: shadowlab's parameter handling, step by step."""
        if technique not in TECHNIQUES:
            raise ValueError(f"GLShadowRenderer implements {', '.join(TECHNIQUES)}, not {technique!r}")
        full = check_params(technique, dict(params or {}))
        proj = sm.light_proj
        defines = {"LTYPE": LIGHT_TYPES[sm.light_type], "TECHNIQUE": 0, "KERNEL": 0, "BOX_HALF": 0,
                   "NTAPS": 1, "NTAPS_ARRAY": 1, "USE_PLANE": 0, "BLOCKER_N": 1, "FILTER_N": 1}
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
            defines.update(KERNEL=_PCF_KERNELS[kernel], BOX_HALF=(size - 1) // 2,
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
            defines.update(TECHNIQUE=1, USE_PLANE=int(bool(full["receiver_plane"])),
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
        _write_matrix(prog, "light_view", view)
        _write_matrix(prog, "light_view_inv", np.linalg.inv(view))
        _write_matrix(prog, "light_proj", proj)
        eye_light = np.linalg.inv(view)[:3, 3]
        pos = np.asarray(light.position, dtype=np.float64) if light is not None else eye_light
        _set(prog, "light_pos", tuple(float(x) for x in pos))
        _set(prog, "res", float(sm.resolution))
        _set(prog, "ires", int(sm.resolution))
        _set(prog, "texel_factor", float(2.0 / (proj[0, 0] * sm.resolution)))
        sm.depth_tex.use(location=0)
        sm.linear_tex.use(location=1)
        _set(prog, "depth_map", 0)
        _set(prog, "linear_map", 1)
        if sm.min_tex is not None:
            sm.min_tex.use(location=2)
            _set(prog, "min_blocker_map", 2)
        for name, value in uniforms.items():
            _set(prog, name, float(value) if isinstance(value, float) else value)
        if taps is not None and prog.get("taps", None) is not None:
            prog["taps"].write(np.ascontiguousarray(taps, dtype=np.float32).tobytes())

    def visibility_pass(self, handle_or_triangles, sm: GLShadowMap, camera_view, camera_proj, width: int,
                        height: int, technique: str, params: dict | None = None, light=None,
                        mode: str = "forward", timings: dict | None = None) -> np.ndarray:
        """Camera pass with the technique's visibility, using the light pass ``sm``.

        mode 'forward': ``timings['camera_s']`` is the one camera draw with visibility.
        mode 'deferred': ``timings['gbuffer_s']`` the G-buffer draw and ``timings['kernel_s']``
        the full-screen visibility pass. Each is bracketed by ``ctx.finish()``; PCSS adds
        ``light_reduce_s`` the first time ``sm`` is used. Returns (H, W) float32, row 0 top.
        """
        if mode not in ("forward", "deferred"):
            raise ValueError(f"mode must be 'forward' or 'deferred', got {mode!r}")
        defines, uniforms, taps = self._configure(technique, params, sm, light)
        if defines["TECHNIQUE"] == 1:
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
            n_vertices = geom.n_triangles * _VERTS_PER_TRI
            content = [(geom.pos_vbo, "3f", "in_position"), (geom.nrm_vbo, "3f", "in_face_normal")]
            if mode == "forward":
                self._prepare_state(depth_test=True)
                depth_tex = peer._depth_texture_f32(w, h)
                transients.append(depth_tex)
                fbo = ctx.framebuffer(color_attachments=[vis_tex], depth_attachment=depth_tex)
                transients.append(fbo)
                fbo.use()
                fbo.viewport = (0, 0, w, h)
                fbo.clear(_LIT, _LIT, _LIT, _LIT, depth=_CLEAR_DEPTH)
                _write_matrix(prog, "clip_from_world", clip_from_world)
                _set(prog, "eye", eye)
                _set(prog, "image_height", h)
                self._bind_common(prog, sm, uniforms, taps, light)
                vao = ctx.vertex_array(prog, content) if n_vertices else None
                if vao is not None:
                    transients.append(vao)
                seconds["camera_s"] = self._draw_timed(vao, n_vertices)
            else:
                self._prepare_state(depth_test=True)
                depth_tex = peer._depth_texture_f32(w, h)
                transients.append(depth_tex)
                pos_tex = self._float_texture((w, h), 4)
                nrm_tex = self._float_texture((w, h), 4)
                transients += [pos_tex, nrm_tex]
                gfbo = ctx.framebuffer(color_attachments=[pos_tex, nrm_tex], depth_attachment=depth_tex)
                transients.append(gfbo)
                gfbo.use()
                gfbo.viewport = (0, 0, w, h)
                gfbo.clear(0.0, 0.0, 0.0, 0.0, depth=_CLEAR_DEPTH)
                gprog = self._prog_gbuffer
                _write_matrix(gprog, "clip_from_world", clip_from_world)
                _set(gprog, "eye", eye)
                gvao = ctx.vertex_array(gprog, content) if n_vertices else None
                if gvao is not None:
                    transients.append(gvao)
                seconds["gbuffer_s"] = self._draw_timed(gvao, n_vertices)
                self._prepare_state(depth_test=False)
                fbo = ctx.framebuffer(color_attachments=[vis_tex])
                transients.append(fbo)
                fbo.use()
                fbo.viewport = (0, 0, w, h)
                fbo.clear(_LIT, _LIT, _LIT, _LIT)
                self._bind_common(prog, sm, uniforms, taps, light)
                pos_tex.use(location=3)
                nrm_tex.use(location=4)
                _set(prog, "gb_position", 3)
                _set(prog, "gb_normal", 4)
                _set(prog, "image_height", h)
                vao = ctx.vertex_array(prog, [])
                transients.append(vao)
                seconds["kernel_s"] = self._draw_timed(vao, 3)
            vis = peer._read(vis_tex, np.float32, 1, w, h)
            peer._check_gl_errors(f"visibility_pass({technique}, {mode})")
        finally:
            self._release_transients(transients, geom, owned)
        if timings is not None:
            timings.update(seconds)
        return vis

    def render_visibility(self, handle_or_triangles, camera_view, camera_proj, width: int, height: int,
                          light_view, light_proj, resolution: int, technique: str, params: dict | None = None,
                          light=None, timings: dict | None = None, mode: str = "forward") -> np.ndarray:
        """Light pass + camera pass with ``technique``: (H, W) float32 visibility, 1 = lit.

        Args:
            handle_or_triangles: (T, 3, 3) world-space triangles, a :class:`GLShadowGeometry`
                from :meth:`upload`, or a peer :class:`GLGeometry`.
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

    def _release_transients(self, transients, geom, owned) -> None:
        """After a pass: rebind the default framebuffer (releasing a bound one breaks the next
        pass), free the pass's GL objects in reverse order, and owned geometry."""
        self.peer._default_fbo.use()
        for obj in reversed(transients):
            obj.release()
        if owned:
            geom.release()

    def release(self) -> None:
        """Release the compiled programs (the peer's context stays)."""
        for prog in list(self._programs.values()) + [self._prog_light, self._prog_reduce, self._prog_gbuffer]:
            prog.release()
        self._programs.clear()
