"""GLSL sources of :mod:`shadowlab.peers.llvmpipe_shadows`: the light pass, the PCSS
min-reduction, the camera G-buffer and the visibility function (shadowlab's technique
kernels for one spot or directional face), compiled per technique configuration.

The codes the shaders compare their defines against (light types, PCF kernel shapes)
are shadowlab's (:mod:`shadowlab.vocab.constants`), injected as ``#define`` names
(:data:`GLSL_CODES`).
"""
from __future__ import annotations

from ..vocab.constants import DIRECTIONAL, KERNEL_CODES, LIGHT_TYPE_CODES, SPOT

# Light types with one shadow-map face; the shaders take shadowlab's codes (LIGHT_TYPE_CODES).
GL_LIGHT_TYPES = tuple(k for k, code in LIGHT_TYPE_CODES.items() if code in (SPOT, DIRECTIONAL))
# Texels (per side) one fragment of the min-reduction pass folds into one.
MIN_REDUCE_BLOCK = 16
# The two visibility-function families (the TECHNIQUE define): depth comparisons
# (hard, bias and every PCF kernel, KERNEL = shadowlab's KERNEL_CODES) and PCSS.
TECHNIQUE_COMPARE, TECHNIQUE_PCSS = 0, 1
# Names the shaders compare LTYPE, KERNEL and TECHNIQUE against, from shadowlab's codes.
GLSL_CODES = "\n".join(
    [f"#define LIGHT_{name.upper()} {LIGHT_TYPE_CODES[name]}" for name in GL_LIGHT_TYPES]
    + [f"#define KERNEL_{name.upper()} {code}" for name, code in KERNEL_CODES.items()]
    + [f"#define TECHNIQUE_COMPARE {TECHNIQUE_COMPARE}", f"#define TECHNIQUE_PCSS {TECHNIQUE_PCSS}"])

VS_LIGHT = """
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

FS_LIGHT = """
#version 330 core
in float v_linear;
layout(location = 0) out float out_linear;
void main() { out_linear = v_linear; }
"""

VS_FULLSCREEN = """
#version 330 core
void main() {
    // One triangle covering the viewport: (-1,-1), (3,-1), (-1,3).
    vec2 p = vec2(float((gl_VertexID & 1) << 2) - 1.0, float((gl_VertexID & 2) << 1) - 1.0);
    gl_Position = vec4(p, 0.0, 1.0);
}
"""

FS_MIN_REDUCE = """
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

VS_CAMERA = """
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

FS_GBUFFER = """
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
# BLOCKER_N, FILTER_N; the names of the codes they take come from GLSL_CODES.
GLSL_VISIBILITY = """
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
#if LTYPE == LIGHT_DIRECTIONAL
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
#if LTYPE == LIGHT_SPOT
    if (linear) return vec2(1.0 / du - 1.0 / depth, 1.0 / dv - 1.0 / depth);
#endif
    return vec2(du - depth, dv - depth);
}

// Linear depth of the receiver plane at a tap offset (du, dv) texels from the receiver.
float receiver_linear(float z, vec2 g, float du, float dv) {
#if USE_PLANE
#if LTYPE == LIGHT_DIRECTIONAL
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
#if LTYPE == LIGHT_DIRECTIONAL
        float texel = texel_factor;
#else
        float texel = texel_factor * max(lin, 0.0);
#endif
        q = p + n * (normal_offset * texel);
    }
    bool ok = project(q, u, v, d, lin);
    if (!ok || !(0.0 <= d && d <= 1.0) || !on_map(u, v)) return 1.0;   // outside the frustum: lit
#if TECHNIQUE == TECHNIQUE_COMPARE
#if LTYPE == LIGHT_DIRECTIONAL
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
#if KERNEL == KERNEL_SINGLE
    return compare_at(u, v, d, b, u, v, g);
#elif KERNEL == KERNEL_BOX
    float cu = floor(u) + 0.5, cv = floor(v) + 0.5;
    float acc = 0.0;
    for (int j = -BOX_HALF; j <= BOX_HALF; ++j)
        for (int i = -BOX_HALF; i <= BOX_HALF; ++i)
            acc += compare_at(cu + float(i), cv + float(j), d, b, u, v, g);
    return acc / float((2 * BOX_HALF + 1) * (2 * BOX_HALF + 1));
#elif KERNEL == KERNEL_BILINEAR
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
#if LTYPE == LIGHT_DIRECTIONAL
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
#if LTYPE == LIGHT_DIRECTIONAL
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
#if LTYPE == LIGHT_DIRECTIONAL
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

FS_FORWARD = """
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

FS_DEFERRED = """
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


def visibility_program(mode: str, defines: dict) -> tuple[str, str]:
    """(vertex, fragment) shader source of the visibility pass: ``mode`` 'forward' (the
    camera draw) or 'deferred' (full screen over a G-buffer), specialised by ``defines``
    (LTYPE, TECHNIQUE, KERNEL, BOX_HALF, NTAPS, NTAPS_ARRAY, USE_PLANE, BLOCKER_N, FILTER_N)."""
    text = "\n".join([GLSL_CODES] + [f"#define {k} {v}" for k, v in sorted(defines.items())])
    fs = (FS_FORWARD if mode == "forward" else FS_DEFERRED) % {"defines": text, "visibility": GLSL_VISIBILITY}
    return (VS_CAMERA if mode == "forward" else VS_FULLSCREEN), fs
