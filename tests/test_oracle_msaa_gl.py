"""Multisampled buffers from a real GL renderer (Mesa llvmpipe): ``check --samples/--resolve``
reproduces them and, without the flags, names the cause.

The renderer draws the exported ``scene.glb`` with the exported camera matrix into a 4x
multisampled depth texture (what an engine with MSAA on has); a second pass reads one
sample (``texelFetch(sampler2DMS, p, K)``, what a resolve that keeps one sample stores) or
averages them. The buffers are saved in GL readback order (row 0 at the bottom). The
visibility of llvmpipe's shadow renderer drawn into a 4x MSAA target and resolved by the
driver is the "engine with MSAA on" of docs/oracle.md.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

import shadowlab.peers.llvmpipe_shadows as shadows
from shadowlab.cli import main
from shadowlab.core.scene import load_scene
from shadowlab.measure.oracle import load_exported_triangles
from shadowlab.peers.gl import create_gl_context
from shadowlab.peers.llvmpipe import GLPeer

from test_oracle import SCENE, write_scene

pytestmark = pytest.mark.gl

DRAW_VS = """#version 330
uniform mat4 clip; in vec3 p; void main() { gl_Position = clip * vec4(p, 1.0); }"""
DRAW_FS = """#version 330
out vec4 c; void main() { c = vec4(1.0); }"""
RESOLVE_VS = """#version 330
in vec2 q; void main() { gl_Position = vec4(q, 0.0, 1.0); }"""
# k >= 0: that sample; k < 0: the mean of all n samples.
RESOLVE_FS = """#version 330
uniform sampler2DMS d; uniform int k; uniform int n; out float o;
void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    if (k >= 0) { o = texelFetch(d, p, k).r; return; }
    float s = 0.0;
    for (int i = 0; i < n; ++i) s += texelFetch(d, p, i).r;
    o = s / float(n);
}"""


@pytest.fixture(scope="module")
def msaa(tmp_path_factory):
    """Exported scene, and per sample count: every sample and the mean (readback order)."""
    folder = tmp_path_factory.mktemp("msaa")
    scene_path = write_scene(folder / "scene.json", SCENE)
    assert main(["export", str(scene_path), "--out", str(folder / "export")]) == 0
    cam = json.loads((folder / "export" / "cameras.json").read_text())["camera"]
    width, height = cam["viewport"][2], cam["viewport"][3]
    tris = load_exported_triangles(folder / "export" / "scene.glb").astype("f4")
    ctx = create_gl_context()
    draw = ctx.program(vertex_shader=DRAW_VS, fragment_shader=DRAW_FS)
    draw["clip"].write(np.ascontiguousarray(np.array(cam["clip_from_world"], "f4").T).tobytes())
    vao = ctx.vertex_array(draw, [(ctx.buffer(tris.tobytes()), "3f", "p")])
    resolve = ctx.program(vertex_shader=RESOLVE_VS, fragment_shader=RESOLVE_FS)
    quad = ctx.vertex_array(resolve, [(ctx.buffer(np.array([-1, -1, 1, -1, -1, 1, 1, 1], "f4").tobytes()), "2f", "q")])
    out_tex = ctx.texture((width, height), 1, dtype="f4")
    out_fbo = ctx.framebuffer(color_attachments=[out_tex])
    buffers = {}
    for n in (4,):  # llvmpipe: GL_MAX_SAMPLES = 4 (its 2x is not the standard 2x pattern)
        depth = ctx.depth_texture((width, height), samples=n)
        fbo = ctx.framebuffer(color_attachments=[ctx.renderbuffer((width, height), 4, samples=n)],
                              depth_attachment=depth)
        fbo.use()
        fbo.clear(depth=1.0)
        ctx.enable(ctx.DEPTH_TEST)
        vao.render()
        ctx.disable(ctx.DEPTH_TEST)
        depth.use(0)
        resolve["d"], resolve["n"] = 0, n
        for k in list(range(n)) + [-1]:
            resolve["k"] = k
            out_fbo.use()
            out_fbo.clear()
            quad.render(ctx.TRIANGLE_STRIP)
            buffers[(n, k)] = np.frombuffer(out_tex.read(), "f4").reshape(height, width).copy()
    ctx.release()
    return {"folder": folder, "scene_path": scene_path, "buffers": buffers}


def check(msaa, name, array, *args):
    path = msaa["folder"] / f"{name}.npy"
    np.save(path, array)
    out = msaa["folder"] / f"{name}_check"
    status = main(["check", str(msaa["scene_path"]), "--theirs", str(path), "--kind", "depth", "--out", str(out),
                   "--reference-samples", "0", "--no-progress", "--convention", "rows=bottom", *args])
    return status, json.loads((out / "check.json").read_text())


@pytest.mark.parametrize("k", range(4))
def test_one_sample_of_4x_msaa(msaa, k):
    """The issue's case: a resolve that kept one sample. --samples 4 --resolve sample=K
    agrees to the pixel; without it the cause is named with the sample."""
    theirs = msaa["buffers"][(4, k)]
    status, report = check(msaa, f"s4_{k}", theirs, "--samples", "4", "--resolve", f"sample={k}")
    assert status == 0 and report["result"]["count"] == 0, report["result"]
    assert report["sampling"]["positions"] == "gl"  # the default with rows=bottom
    status, report = check(msaa, f"s4_{k}_plain", theirs)
    assert status == 1 and report["result"]["fraction"] > 0.01
    cause = report["likely_causes"][0]
    assert cause["cause"] == "msaa_sample" and "one sample of a 4x MSAA render" in cause["summary"]
    assert (cause["samples"], cause["resolve"], cause["sample_positions"]) == (4, f"sample={k}", "gl")
    assert cause["fraction_if_fixed"] == 0.0


def test_the_issues_shift(msaa):
    """Sample 3 of GL's 4x pattern is the issue's shift of shadowlab's image by (-1/8, +3/8) px."""
    _, report = check(msaa, "issue", msaa["buffers"][(4, 3)])
    assert report["likely_causes"][0]["shift_texels"] == [-1 / 8, 3 / 8]


@pytest.mark.slow
def test_auto_finds_the_msaa_resolve(msaa):
    status, report = check(msaa, "auto4", msaa["buffers"][(4, 2)], "--auto")
    assert status == 0 and report["sampling"]["auto"]
    assert (report["sampling"]["samples"], report["sampling"]["resolve"], report["sampling"]["positions"]) == \
        (4, "sample=2", "gl")


@pytest.mark.parametrize("n", [4])
def test_average_resolve(msaa, n):
    theirs = msaa["buffers"][(n, -1)]
    status, report = check(msaa, f"avg{n}", theirs, "--samples", str(n), "--resolve", "average")
    assert status == 0, report["result"]
    status, _ = check(msaa, f"avg{n}_d3d", theirs, "--samples", str(n), "--sample-positions", "d3d")
    assert status == 1  # the table's y axis matters


@pytest.fixture(scope="module")
def gl_visibility(msaa):
    """Visibility from llvmpipe's shadow renderer drawn into a 4x MSAA target and resolved
    by the driver (glBlitFramebuffer), per technique; and the same without MSAA."""
    scene = load_scene(msaa["scene_path"])
    cam, light = scene.camera, scene.light
    peer = GLPeer()
    gl = shadows.GLShadowRenderer(peer)
    tris = scene.triangles()
    sm = gl.light_pass(tris, light.view_from_world, light.clip_from_view, light.resolution, light=light)
    out = {}
    for technique in ("bias", "pcf"):
        params = scene.technique_params(technique)
        for n in (0, 4):
            out[(technique, n)] = gl.visibility_pass(tris, sm, cam.view_from_world, cam.clip_from_view, cam.width,
                                                     cam.height, technique, params, light=light, samples=n)
    sm.release()
    gl.release()
    peer.release()
    return out


def check_vis(msaa, name, array, technique, *args):
    path = msaa["folder"] / f"{name}.npy"
    np.save(path, array)
    out = msaa["folder"] / f"{name}_check"
    status = main(["check", str(msaa["scene_path"]), "--theirs", str(path), "-t", technique, "--out", str(out),
                   "--reference-samples", "0", "--no-progress", *args])
    return status, json.loads((out / "check.json").read_text())


@pytest.mark.parametrize("technique", ["bias", "pcf"])
def test_msaa_visibility_of_a_gl_renderer(msaa, gl_visibility, technique):
    """Their 4x MSAA visibility (shaded once per pixel, resolved by the driver) agrees with
    --samples 4 (GL positions, pixel rate), differs without it."""
    theirs = gl_visibility[(technique, 4)]
    assert not np.array_equal(theirs, gl_visibility[(technique, 0)])
    status, report = check_vis(msaa, f"vis4_{technique}", theirs, technique, "--samples", "4",
                               "--sample-positions", "gl")
    assert status == 0, report["result"]
    status, report = check_vis(msaa, f"vis1_{technique}", theirs, technique)
    assert status == 1
