"""End to end: the README's demo command, output files, determinism, atomic writes, bounds checks."""
from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import shadowlab as sl
from shadowlab import cli
from shadowlab.core import files as outputs
from shadowlab.demo import demo_scene, demo_scene_dict
from shadowlab.vocab.errors import OutputError

REPO = Path(__file__).resolve().parents[1]
RENDER_FILES = ["image.png", "visibility.npy", "gbuffer.npz", "shadow_map.npz", "meta.json"]
PICTURE_FILES = ["shadow_map.png", "gbuffer_depth.png", "gbuffer_normal.png", "gbuffer_geometric_normal.png",
                 "gbuffer_albedo.png", "gbuffer_position.png", "gbuffer_mask.png", "visibility.png", "aliasing.png"]
GBUFFER_KEYS = {"position", "normal", "depth", "linear_depth", "mask", "triangle_id", "mesh_id"}
SHADOW_MAP_KEYS = {"depth", "second_depth", "linear_depth", "light_view", "light_proj"}


def small_scene_file(tmp_path, **light):
    data = demo_scene_dict(width=96, height=64, resolution=256)
    data["light"].update(light)
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(data))
    return path


@pytest.mark.slow
def test_demo_command_writes_every_documented_output(tmp_path):
    """The README's `shadowlab demo`, as a real process, in a fresh folder."""
    proc = subprocess.run([sys.executable, "-m", "shadowlab.cli", "demo"], cwd=tmp_path, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "shadowlab-demo"
    for name in RENDER_FILES + PICTURE_FILES:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    check_render_folder(out, demo_scene())


def check_render_folder(out, scene):
    import imageio.v3 as iio

    cam, light = scene.camera, scene.light
    vis = np.load(out / "visibility.npy")
    assert vis.shape == (cam.height, cam.width) and vis.dtype == np.float32
    gb = np.load(out / "gbuffer.npz")
    assert GBUFFER_KEYS <= set(gb.files)
    assert gb["position"].shape == (cam.height, cam.width, 3)
    assert np.all(vis[~gb["mask"]] == 1.0)
    assert np.all(gb["mesh_id"][~gb["mask"]] == -1) and np.all(gb["depth"][~gb["mask"]] == 1.0)
    sm = np.load(out / "shadow_map.npz")
    assert SHADOW_MAP_KEYS <= set(sm.files)
    expected = (6, light.resolution, light.resolution) if light.type == "point" else (light.resolution,) * 2
    assert sm["depth"].shape == expected and sm["depth"].dtype == np.float32
    image = iio.imread(out / "image.png")
    assert image.shape == (cam.height, cam.width, 3) and image.dtype == np.uint8
    meta = json.loads((out / "meta.json").read_text())
    assert meta["scene"]["digest"] == scene.digest
    assert meta["shadowlab_version"] == sl.__version__
    assert set(meta["timings_s"]) == {"light_pass_s", "camera_pass_s", "visibility_s", "shading_s"}
    # The files are the API's buffers, bit for bit.
    api_gb = sl.render_gbuffer(scene)
    np.testing.assert_array_equal(gb["depth"], api_gb.depth)
    np.testing.assert_array_equal(gb["triangle_id"], api_gb.triangle_id)
    np.testing.assert_array_equal(vis, sl.visibility(api_gb, sl.render_shadow_map(scene), meta["technique"],
                                                     **meta["params"]))


@pytest.mark.parametrize("technique", ["hard", "pcf", "pcss"])
def test_render_command_with_point_light(tmp_path, technique):
    path = tmp_path / "scene.json"
    data = demo_scene_dict(width=64, height=48, resolution=128)
    data["light"] = {"type": "point", "position": [-2.0, 4.0, 2.0], "near": 0.2, "far": 30, "resolution": 128,
                     "size": 0.3}
    path.write_text(json.dumps(data))
    assert cli.main(["render", str(path), "-t", technique, "--out", str(tmp_path / "o")]) == 0
    check_render_folder(tmp_path / "o", sl.load_scene(path))


def test_toml_and_json_give_the_same_scene(tmp_path):
    data = demo_scene_dict(width=32, height=24, resolution=64)
    lines = []
    for table in ("camera", "light"):
        lines.append(f"[{table}]")
        lines += [f"{k} = {json.dumps(v)}" for k, v in data[table].items()]
    for mesh in data["meshes"]:
        lines.append("[[meshes]]")
        for k, v in mesh.items():
            if isinstance(v, dict):
                v = "{ " + ", ".join(f"{kk} = {json.dumps(vv)}" for kk, vv in v.items()) + " }"
                lines.append(f"{k} = {v}")
            else:
                lines.append(f"{k} = {json.dumps(v)}")
    (tmp_path / "s.toml").write_text("\n".join(lines) + "\n")
    (tmp_path / "s.json").write_text(json.dumps(data))
    assert sl.load_scene(tmp_path / "s.toml").digest == sl.load_scene(tmp_path / "s.json").digest


@pytest.mark.parametrize("item", ["size=7", "pcf.size=7"])
def test_set_overrides_scene_params_and_is_recorded(tmp_path, item):
    path = small_scene_file(tmp_path)
    data = json.loads(path.read_text())
    data["params"] = {"pcf": {"size": 5, "kernel": "box"}}
    path.write_text(json.dumps(data))
    assert cli.main(["render", str(path), "-t", "pcf", "--set", item, "--out", str(tmp_path / "o")]) == 0
    meta = json.loads((tmp_path / "o" / "meta.json").read_text())
    assert meta["params"]["size"] == 7 and meta["params"]["kernel"] == "box"


def buffer_digest(scene, technique="pcss"):
    sm, gb = sl.render_shadow_map(scene), sl.render_gbuffer(scene)
    vis = sl.visibility(gb, sm, technique)
    h = hashlib.sha256()
    for a in (sm.depth, sm.second_depth, sm.linear_depth, sm.triangle_id, gb.position, gb.normal, gb.depth,
              gb.triangle_id, vis):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


DIGEST_SCRIPT = textwrap.dedent("""
    import hashlib, sys, numpy as np, shadowlab as sl
    from shadowlab.demo import demo_scene
    scene = demo_scene(width=160, height=90, resolution=512)
    sm, gb = sl.render_shadow_map(scene), sl.render_gbuffer(scene)
    h = hashlib.sha256()
    for t in sl.technique_names():
        h.update(sl.visibility(gb, sm, t).tobytes())
    for a in (sm.depth, sm.second_depth, sm.linear_depth, gb.position, gb.normal, gb.geometric_normal, gb.depth):
        h.update(np.ascontiguousarray(a).tobytes())
    print(h.hexdigest())
""")


@pytest.mark.slow
def test_bit_identical_across_thread_counts_and_processes():
    digests = set()
    for threads in ("1", "2", "2"):
        env = dict(os.environ, NUMBA_NUM_THREADS=threads)
        proc = subprocess.run([sys.executable, "-c", DIGEST_SCRIPT], env=env, capture_output=True, text=True,
                              timeout=600)
        assert proc.returncode == 0, proc.stderr
        digests.add(proc.stdout.strip())
    assert len(digests) == 1


def test_bit_identical_across_runs_and_set_num_threads():
    import numba

    scene = demo_scene(width=120, height=80, resolution=256)
    first = buffer_digest(scene)
    previous = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        assert buffer_digest(scene) == first
    finally:
        numba.set_num_threads(previous)
    assert buffer_digest(demo_scene(width=120, height=80, resolution=256)) == first


def test_failed_write_leaves_no_partial_file(tmp_path, monkeypatch):
    """A failure in the middle of writing leaves neither a truncated file nor a temporary one."""
    target = tmp_path / "visibility.npy"
    original = os.fsync

    def failing_fsync(fd):
        raise OSError("disk full (injected)")

    monkeypatch.setattr(os, "fsync", failing_fsync)
    with pytest.raises(OutputError, match=r"cannot write .*visibility\.npy: disk full \(injected\)"):
        outputs.save_npy(target, np.ones((4, 4), np.float32))
    monkeypatch.setattr(os, "fsync", original)
    assert list(tmp_path.iterdir()) == []
    # An existing good file survives a failed overwrite untouched.
    outputs.save_npy(target, np.zeros((2, 2), np.float32))
    monkeypatch.setattr(os, "fsync", failing_fsync)
    with pytest.raises(OutputError):
        outputs.save_npy(target, np.ones((4, 4), np.float32))
    monkeypatch.setattr(os, "fsync", original)
    np.testing.assert_array_equal(np.load(target), np.zeros((2, 2), np.float32))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["visibility.npy"]


@pytest.mark.slow
def test_killed_render_leaves_no_partial_outputs(tmp_path):
    """SIGKILL a render half-way through writing shadow_map.npz: nothing of it is visible in the
    folder (the set was still in its staging folder), and the next render cleans that up.
    (Kills at random points, SIGINT and SIGTERM too: tests/test_outputs.py.)"""
    path = small_scene_file(tmp_path, resolution=2048)
    out = tmp_path / "o"
    script = textwrap.dedent(f"""
        import io, os, signal, tempfile, shadowlab.core.files as o
        real = o._write_file
        def write_then_die(path, data):
            if path.name == 'shadow_map.npz':
                if callable(data):  # an archive written straight into its file
                    buf = io.BytesIO()
                    data(buf)
                    data = buf.getvalue()
                fd, tmp = tempfile.mkstemp(prefix='.' + path.name + '.', suffix='.tmp', dir=path.parent)
                os.write(fd, data[: len(data) // 2])
                os.kill(os.getpid(), signal.SIGKILL)
            real(path, data)
        o._write_file = write_then_die
        from shadowlab import cli
        cli.main(['render', {str(path)!r}, '--out', {str(out)!r}])
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600)
    assert proc.returncode == -9
    assert [p.name for p in out.iterdir() if not p.name.startswith(".")] == []
    assert cli.main(["render", str(path), "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(RENDER_FILES + [outputs.manifest_name("render")])
    assert outputs.verify_set(out) == []


def test_existing_output_folder_keeps_foreign_files(tmp_path):
    path = small_scene_file(tmp_path)
    out = tmp_path / "o"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert cli.main(["render", str(path), "--out", str(out)]) == 0
    assert (out / "notes.txt").read_text() == "mine"


def test_scene_paths_resolve_relative_to_the_scene_file(tmp_path):
    sub = tmp_path / "scenes"
    sub.mkdir()
    (sub / "tri.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    data = demo_scene_dict(width=32, height=24, resolution=64)
    data["meshes"].append({"path": "tri.obj"})
    (sub / "s.json").write_text(json.dumps(data))
    cwd = os.getcwd()
    try:
        os.chdir(tmp_path)
        scene = sl.load_scene("scenes/s.json")
    finally:
        os.chdir(cwd)
    assert scene.meshes[-1].name == "tri.obj"


def test_valid_but_odd_scenes_render_correctly():
    """No caster, a light frustum that sees nothing, a camera inside a mesh: valid and correct."""
    base = demo_scene_dict(width=48, height=32, resolution=256)
    # No caster at all: the floor alone is lit everywhere (with a bias).
    alone = dict(base, meshes=[base["meshes"][0]])
    scene = sl.scene_from_dict(alone)
    vis = sl.visibility(sl.render_gbuffer(scene), sl.render_shadow_map(scene), "bias")
    assert vis.min() == 1.0
    # The light looks away from everything: its map is empty, everything is lit.
    away = json.loads(json.dumps(base))
    away["light"]["target"] = [-4.0, 20.0, 10.0]
    scene = sl.scene_from_dict(away)
    sm = sl.render_shadow_map(scene)
    assert (sm.depth == 1.0).all()
    assert sl.visibility(sl.render_gbuffer(scene), sm, "pcss").min() == 1.0
    # The camera inside the box: it sees the box's inside faces, all shadowed by the box itself.
    inside = json.loads(json.dumps(base))
    inside["camera"].update(eye=[-0.6, 0.8, -0.4], target=[1, 0.8, 0])
    scene = sl.scene_from_dict(inside)
    gb = sl.render_gbuffer(scene)
    assert gb.mask.all() and set(np.unique(gb.mesh_id)) == {1}
    vis = sl.visibility(gb, sl.render_shadow_map(scene), "bias")
    ref = sl.reference_visibility(scene, gb)
    # Where the surface faces the light the shadow test decides (all in the box's shadow);
    # faces turned away are dark by n.l in shading whatever the test says.
    from shadowlab.core.shading import light_directions

    facing = np.sum(gb.geometric_normal * light_directions(scene.light, gb.position), axis=-1) > 0
    assert facing.sum() > 100
    assert np.all(ref[facing] == 0) and np.mean(vis[facing] == 0) > 0.99
    image = sl.shade(scene, gb, vis)
    ambient_only = np.all(np.isclose(image, gb.albedo * 0.15, atol=1e-6), axis=-1)
    assert ambient_only.mean() > 0.99  # nothing inside is lit


BOUNDSCHECK_SCRIPT = textwrap.dedent("""
    import numba, warnings
    assert numba.config.BOUNDSCHECK, 'bounds checking is off'
    import shadowlab as sl
    from shadowlab.demo import demo_scene_dict
    for light in ({}, {'type': 'point', 'position': [0.5, 1.5, 0.2], 'resolution': 32, 'size': 0.2, 'near': 0.1}):
        d = demo_scene_dict(width=37, height=23, resolution=41)
        if light:
            d['light'] = light
        # A floor crossing the near plane and triangles far outside the viewport.
        d['meshes'].append({'primitive': 'plane', 'size': 1e4, 'transform': {'translate': [0, 0.01, 0]}})
        scene = sl.scene_from_dict(d)
        sm, gb = sl.render_shadow_map(scene), sl.render_gbuffer(scene)
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')
            for t in sl.technique_names():
                sl.visibility(gb, sm, t)
                sl.visibility(gb, sm, t, **({'kernel': 'vogel', 'samples': 9, 'radius': 40} if t == 'pcf' else {}))
    print('ok')
""")


@pytest.mark.slow
def test_kernels_run_clean_with_numba_bounds_checking(tmp_path):
    """Every kernel once with NUMBA_BOUNDSCHECK=1 (fresh cache, so it really recompiles)."""
    env = dict(os.environ, NUMBA_BOUNDSCHECK="1", NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    proc = subprocess.run([sys.executable, "-c", BOUNDSCHECK_SCRIPT], env=env, capture_output=True, text=True,
                          timeout=1200)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.strip().endswith("ok")
