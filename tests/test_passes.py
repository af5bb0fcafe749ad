"""The two passes (shadowlab.core.buffers): optional maps and reused arrays of the light pass,
and the camera pass against its parts (rasterize + interpolate)."""
from __future__ import annotations

import numpy as np
import pytest

import shadowlab as sl
from shadowlab.core.buffers import render_gbuffer, render_shadow_map
from shadowlab.core.interpolation import interpolate
from shadowlab.core.raster import rasterize
from shadowlab.demo import demo_scene, demo_scene_dict
from shadowlab.vocab.errors import ParameterError

MAPS = ("depth", "second_depth", "linear_depth", "triangle_id")


def point_light_scene():
    doc = demo_scene_dict(width=96, height=64, resolution=64)
    doc["light"] = {"type": "point", "position": [-1.0, 3.0, 1.0], "near": 0.2, "far": 30.0, "resolution": 64}
    return sl.scene_from_dict(doc)


@pytest.mark.parametrize("scene", [demo_scene(width=96, height=64, resolution=128), point_light_scene()],
                         ids=["spot", "point"])
@pytest.mark.parametrize("maps", [(), ("linear_depth",), ("second_depth", "triangle_id")])
def test_left_out_maps_do_not_change_the_kept_ones(scene, maps):
    full = render_shadow_map(scene)
    part = render_shadow_map(scene, maps=maps)
    for name in MAPS:
        if name == "depth" or name in maps:
            np.testing.assert_array_equal(getattr(part, name), getattr(full, name))
        else:
            assert getattr(part, name) is None


def test_a_map_without_what_a_technique_needs_is_refused():
    scene = demo_scene(width=96, height=64, resolution=128)
    lean = render_shadow_map(scene, maps=("linear_depth",))
    gb = render_gbuffer(scene)
    with pytest.raises(ParameterError, match="second_depth"):
        sl.visibility(gb, lean, "hard")
    with pytest.raises(ParameterError, match="triangle_id and second_depth"):
        _ = lean.open_casters


def test_out_reuses_the_arrays_and_gives_the_same_maps():
    scene = demo_scene(width=96, height=64, resolution=128)
    fresh = render_shadow_map(scene)
    previous = render_shadow_map(scene)
    for name in MAPS:  # scribble over the previous result: the pass must clear what it reuses
        getattr(previous, name).fill(7)
    again = render_shadow_map(scene, out=previous)
    for name in MAPS:
        assert getattr(again, name) is getattr(previous, name)
        np.testing.assert_array_equal(getattr(again, name), getattr(fresh, name))
    lean = render_shadow_map(scene, maps=("linear_depth",), out=previous)
    assert lean.second_depth is None and lean.depth is previous.depth
    np.testing.assert_array_equal(lean.linear_depth, fresh.linear_depth)


def test_bad_out_is_refused():
    scene = demo_scene(width=96, height=64, resolution=128)
    other = render_shadow_map(demo_scene(width=96, height=64, resolution=64))
    with pytest.raises(ParameterError, match=r"out\.depth .*\(1, 128, 128\)"):
        render_shadow_map(scene, out=other)
    with pytest.raises(ParameterError, match="out must be a ShadowMap"):
        render_shadow_map(scene, out=np.zeros((1, 128, 128), np.float32))
    lean = render_shadow_map(scene, maps=())
    with pytest.raises(ParameterError, match="out.second_depth"):
        render_shadow_map(scene, out=lean)
    with pytest.raises(ParameterError, match="maps"):
        render_shadow_map(scene, maps=("shadow",))


def test_gbuffer_is_rasterize_then_interpolate():
    """The fused camera pass (attributes and materials in one kernel) against its public parts."""
    scene = demo_scene(width=96, height=64, resolution=128)
    cam = scene.camera
    gb = render_gbuffer(scene)
    r = rasterize(scene.triangles(), cam.view_from_world, cam.clip_from_view, cam.width, cam.height)
    position, normal, geometric_normal = interpolate(r.triangle_id, scene.triangles(), scene.corner_normals(),
                                                     cam.view_from_world, cam.clip_from_view)
    for name, a in (("depth", r.depth), ("linear_depth", r.linear_depth), ("triangle_id", r.triangle_id),
                    ("position", position), ("normal", normal), ("geometric_normal", geometric_normal)):
        np.testing.assert_array_equal(getattr(gb, name), a)
    mesh_of = scene.triangle_mesh_id()
    np.testing.assert_array_equal(gb.mask, r.triangle_id >= 0)
    np.testing.assert_array_equal(gb.mesh_id, np.where(gb.mask, mesh_of[r.triangle_id], -1))
    np.testing.assert_array_equal(gb.albedo, np.where(gb.mask[..., None], scene.albedos()[gb.mesh_id], 0.0))
    assert not position[~gb.mask].any() and not normal[~gb.mask].any()
