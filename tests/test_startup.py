"""Start-up (issue 15): the first-compile notice and `shadowlab warmup` (shadowlab.warmup),
fast writers (shadowlab.core.files: stored npz, PNG level) and the sRGB step table
(shadowlab.core.shading), each against an independent reference: Numba's own compile
counters, zipfile's record of each member, PIL's decoder, and the sRGB formula."""
from __future__ import annotations

import io
import json
import os
import subprocess
import sys
import textwrap
import zipfile

import numpy as np
import pytest
from numba import njit

from shadowlab import cli
from shadowlab.core import encoders, files
from shadowlab.vocab.errors import OutputError
from shadowlab.core.shading import SRGB_CELLS, srgb8_formula, srgb8_steps, to_srgb8
from shadowlab.demo import demo_scene_dict
from shadowlab.warmup import compile_notice, kernel_group, no_compile_notice, notice_line, warmup, warmup_steps

# ---------------------------------------------------------------------------------------
# shadowlab.warmup: the notice


def _fresh_kernel():
    """A new dispatcher (never compiled, not cached) whose module is this test module."""
    @njit(cache=False)
    def add_one(x):
        return x + 1

    return add_one


def test_the_first_compile_prints_one_line_and_a_compiled_kernel_prints_nothing():
    kernel = _fresh_kernel()
    out = io.StringIO()
    with compile_notice(out, package=__name__) as notice:
        assert kernel(1) == 2
        assert kernel(2) == 3  # same signature: no compile
        assert kernel(2.5) == 3.5  # a second compile in the same command: still one line
    lines = out.getvalue().splitlines()
    assert len(lines) == 1, lines
    assert lines[0] == notice_line(__name__)
    assert "first use only" in lines[0] and "cache" in lines[0]
    assert notice.compiled == [__name__, __name__]
    assert len(kernel.overloads) == 2  # Numba's own record: two compiles happened
    out2 = io.StringIO()
    with compile_notice(out2, package=__name__) as again:
        kernel(3)
    assert out2.getvalue() == "" and again.compiled == []


def test_kernels_of_other_packages_do_not_trigger_the_notice():
    kernel = _fresh_kernel()
    out = io.StringIO()
    with compile_notice(out, package="shadowlab_no_such_package"):
        kernel(1)
    assert out.getvalue() == ""


def test_no_compile_notice_silences_an_open_notice_and_restores_it():
    out = io.StringIO()
    with compile_notice(out, package=__name__):
        with no_compile_notice():
            _fresh_kernel()(1)
        assert out.getvalue() == ""
        _fresh_kernel()(1)  # a first compile again: the notice is back (it had not printed yet)
    assert out.getvalue().count("\n") == 1


@pytest.mark.parametrize("module, words", [
    ("shadowlab.core.raster", "rasterizer"), ("shadowlab.core.techniques.pcss", "pcss"),
    ("shadowlab.core.techniques.comparison", "hard/bias/pcf"), ("shadowlab.core.techniques", "buffer checks"),
    ("shadowlab.core.techniques.filterable", "vsm/esm"), ("shadowlab.measure.raygen", "reference"),
    ("shadowlab.core.techniques.moments", "evsm2/evsm4/msm"), ("shadowlab.core.techniques.second_depth", "second_depth"),
    ("shadowlab.sweep.x", "shadowlab.sweep.x")])
def test_kernel_groups_name_what_compiles(module, words):
    assert words in kernel_group(module)


def test_warmup_steps_cover_every_light_and_technique():
    from shadowlab.vocab.params import TECHNIQUE_PARAMS

    names = [what for what, _ in warmup_steps()]
    for light in ("spot", "directional", "point"):
        for technique in TECHNIQUE_PARAMS:
            assert f"{light}: {technique}" in names
        assert f"{light}: light and camera passes" in names
    assert len(names) == len(set(names))


@pytest.mark.slow
def test_warmup_shows_a_progress_bar_over_its_steps(capsys):
    seconds = warmup(progress=True)
    err = capsys.readouterr().err
    n = len(warmup_steps())
    assert seconds > 0
    assert f"{n}/{n}" in err and "compiling kernels" in err


@pytest.mark.slow
def test_a_cold_cache_demo_says_once_that_it_compiles_and_a_warm_one_says_nothing(tmp_path):
    """Real processes with an empty NUMBA_CACHE_DIR: one notice line, then none."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    runs = []
    for _ in range(2):
        proc = subprocess.run([sys.executable, "-m", "shadowlab.cli", "demo", "--out", str(tmp_path / "out")],
                              env=env, capture_output=True, text=True, timeout=1200)
        assert proc.returncode == 0, proc.stderr
        runs.append([line for line in proc.stderr.splitlines() if "compiling Numba kernels" in line])
    assert len(runs[0]) == 1 and "rasterizer" in runs[0][0]
    assert runs[1] == []


_RECORD_COMPILES = textwrap.dedent("""
    import io, json, sys
    from shadowlab.cli import main
    from shadowlab.warmup import compile_notice
    with compile_notice(io.StringIO()) as notice:
        status = main(sys.argv[1:])
    print(json.dumps(notice.compiled))
    sys.exit(status)
""")


@pytest.mark.slow
def test_a_cold_demo_compiles_its_technique_in_a_second_process_with_the_same_result(tmp_path):
    """shadowlab.compile_ahead: on an empty cache the technique's kernels compile in the helper
    process (this one compiles only the passes) and the files are the same as without it."""
    compiled, outputs = {}, {}
    for ahead in ("1", "0"):
        env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / f"cache{ahead}"), SHADOWLAB_COMPILE_AHEAD=ahead)
        out = tmp_path / f"out{ahead}"
        proc = subprocess.run([sys.executable, "-c", _RECORD_COMPILES, "demo", "-t", "pcf", "--out", str(out)],
                              env=env, capture_output=True, text=True, timeout=1200)
        assert proc.returncode == 0, proc.stderr
        compiled[ahead] = set(json.loads(proc.stdout.splitlines()[-1]))
        outputs[ahead] = {name: np.load(out / name) for name in ("visibility.npy",)}
        outputs[ahead].update(np.load(out / "gbuffer.npz"))
    technique = "shadowlab.core.techniques.comparison"
    assert technique in compiled["0"] and "shadowlab.core.raster" in compiled["0"]
    assert technique not in compiled["1"] and "shadowlab.core.raster" in compiled["1"]
    # The demo's pictures compile in the helper too: the shading, sRGB and aliasing kernels.
    assert {"shadowlab.core.shading", "shadowlab.measure.aliasing_kernels"} <= compiled["0"]
    assert not {"shadowlab.core.shading", "shadowlab.measure.aliasing_kernels"} & compiled["1"]
    assert outputs["1"].keys() == outputs["0"].keys()
    for name in outputs["0"]:
        np.testing.assert_array_equal(outputs["1"][name], outputs["0"][name])


# ---------------------------------------------------------------------------------------
# shadowlab.core.files: stored npz by default, --compress, PNG


def _members(data: bytes) -> dict:
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        return {i.filename: i.compress_type for i in z.infolist()}


def test_npz_is_stored_by_default_and_deflated_with_compress():
    rng = np.random.default_rng(3)
    arrays = {"depth": rng.random((20, 30)).astype(np.float32), "mask": rng.random((20, 30)) > 0.5,
              "id": np.arange(600, dtype=np.int32).reshape(20, 30)}
    stored, deflated = encoders.npz_bytes(**arrays), encoders.npz_bytes(compress=True, **arrays)
    assert set(_members(stored).values()) == {zipfile.ZIP_STORED}
    assert set(_members(deflated).values()) == {zipfile.ZIP_DEFLATED}
    for data in (stored, deflated):
        with np.load(io.BytesIO(data)) as z:
            assert set(z.files) == set(arrays)
            for k, v in arrays.items():
                np.testing.assert_array_equal(z[k], v)
                assert z[k].dtype == v.dtype


def test_png_is_written_at_the_fast_level_and_decodes_to_the_same_pixels():
    from PIL import Image

    rng = np.random.default_rng(4)
    for image in (rng.integers(0, 256, (17, 23, 3), dtype=np.uint8), rng.integers(0, 256, (9, 5), dtype=np.uint8)):
        data = encoders.png_bytes(image)
        np.testing.assert_array_equal(np.asarray(Image.open(io.BytesIO(data))), image)
    assert encoders.PNG_COMPRESS_LEVEL == 1


def test_png_bytes_are_imageio_s_bytes():
    import imageio.v3 as iio

    rng = np.random.default_rng(8)
    for shape in ((31, 40), (31, 40, 3), (31, 40, 4)):
        image = rng.integers(0, 256, shape, dtype=np.uint8)
        assert encoders.png_bytes(image) == iio.imwrite("<bytes>", image, extension=".png", compress_level=1)


def _small_scene(tmp_path):
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(demo_scene_dict(width=48, height=32, resolution=64)))
    return path


def test_render_writes_stored_npz_and_compress_deflates_the_same_arrays(tmp_path):
    scene = _small_scene(tmp_path)
    assert cli.main(["render", str(scene), "--out", str(tmp_path / "a")]) == 0
    assert cli.main(["render", str(scene), "--out", str(tmp_path / "b"), "--compress"]) == 0
    for name in ("gbuffer.npz", "shadow_map.npz"):
        a, b = (tmp_path / "a" / name).read_bytes(), (tmp_path / "b" / name).read_bytes()
        assert set(_members(a).values()) == {zipfile.ZIP_STORED}
        assert set(_members(b).values()) == {zipfile.ZIP_DEFLATED}
        with np.load(io.BytesIO(a)) as za, np.load(io.BytesIO(b)) as zb:
            assert za.files == zb.files
            for k in za.files:
                np.testing.assert_array_equal(za[k], zb[k])
    for name in ("image.png", "visibility.npy"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()


def _subcommands(parser) -> dict:
    (action,) = [a for a in parser._actions if a.dest == "command"]
    return action.choices


def test_each_command_is_registered_by_the_module_the_cli_imports_for_it():
    assert set(_subcommands(cli.build_parser())) == set(cli.COMMANDS)
    for command, module in cli.COMMANDS.items():
        assert command in _subcommands(cli.build_parser(command))
        assert set(_subcommands(cli.build_parser(command))) == {c for c, m in cli.COMMANDS.items() if m == module}
    assert cli.command_of(["--debug", "demo", "--out", "x"]) == "demo"
    assert cli.command_of(["--version"]) is None and cli.command_of([]) is None
    assert cli.command_of(["-h", "demo"]) is None and cli.command_of(["--he", "demo"]) is None
    assert cli.command_of(["demo", "--help"]) == "demo"


def test_the_top_level_help_lists_every_command_whatever_follows(capsys):
    for argv in (["--help"], ["-h", "demo"], ["--debug", "--help", "demo"]):
        with pytest.raises(SystemExit):
            cli.main(argv)
        out = capsys.readouterr().out
        assert all(command in out for command in cli.COMMANDS), argv


def test_the_demo_command_imports_only_what_a_render_needs():
    code = ("import sys; from shadowlab import cli; cli.build_parser(cli.command_of(['demo'])); "
            "print(sorted(m for m in sys.modules if m.startswith(('shadowlab.measure.reference', "
            "'shadowlab.measure.oracle', 'shadowlab.checking', 'shadowlab.sweep', 'shadowlab.peers', "
            "'shadowlab.cli.measure', 'shadowlab.measure.report'))))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


def test_a_demo_does_not_import_scipy_linalg_and_numba_still_finds_blas(tmp_path):
    # Numba's BLAS probe imports scipy.linalg (0.2 s); the CLI imports numba.np.arraymath
    # with it failing, and Numba's own np.dot / np.linalg still load BLAS when a kernel needs them.
    code = textwrap.dedent(f"""
        import sys
        import numpy as np
        from numba import njit
        from shadowlab import cli
        assert cli.main(["demo", "--out", {str(tmp_path / "out")!r}]) == 0
        print("scipy.linalg" in sys.modules)
        a = np.arange(12.0).reshape(3, 4)
        dot = njit(lambda x, y: np.dot(x, y))(a, a.T)
        print(np.array_equal(dot, a @ a.T), "scipy.linalg" in sys.modules)
    """)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600,
                          env=dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache")))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split()[-3:] == ["False", "True", "True"]


def test_the_library_leaves_numba_s_blas_probe_alone():
    code = ("import sys; import shadowlab; from shadowlab.core.buffers import render_gbuffer; "
            "from shadowlab.demo import demo_scene; render_gbuffer(demo_scene(width=32, height=24)); "
            "import numba.np.arraymath as m; print(m._HAVE_BLAS)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "True"


def test_the_package_s_lazy_names_are_the_functions():
    import shadowlab as sl
    from shadowlab.checking import check
    from shadowlab.measure.reference import reference_visibility
    from shadowlab.sweep.execute import sweep
    from shadowlab.sweep.tune import tune

    assert (sl.sweep, sl.tune, sl.check, sl.reference_visibility) == (sweep, tune, check, reference_visibility)
    assert set(sl.LAZY_IMPORTS) <= set(sl.__all__) and set(sl.LAZY_IMPORTS) <= set(dir(sl))


def test_demo_accepts_compress(tmp_path):
    from shadowlab.cli import build_parser

    assert build_parser().parse_args(["demo", "--compress"]).compress is True
    assert build_parser().parse_args(["demo"]).compress is False


# ---------------------------------------------------------------------------------------
# shadowlab.core.shading: the sRGB step table is the formula, code for code


def test_steps_are_the_formulas_transitions():
    steps = srgb8_steps()
    assert steps.shape == (255,) and np.all(np.diff(steps) > 0) and 0.0 < steps[0] and steps[-1] < 1.0
    k = np.arange(1, 256)
    np.testing.assert_array_equal(srgb8_formula(steps), k)
    np.testing.assert_array_equal(srgb8_formula(np.nextafter(steps, -np.inf)), k - 1)
    # Each step sits where the closed form crosses code k - 0.5.
    closed = np.where(steps <= 0.0031308, 12.92 * steps, 1.055 * steps ** (1 / 2.4) - 0.055) * 255
    assert np.all(np.abs(closed - (k - 0.5)) < 1e-9)
    # A table cell holds at most one step.
    assert np.all(np.diff(np.floor(steps * SRGB_CELLS)) >= 1)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_to_srgb8_equals_the_formula_around_every_step(dtype):
    steps = srgb8_steps().astype(dtype)
    ints = np.int32 if dtype == np.float32 else np.int64
    window = (steps.view(ints)[:, None] + np.arange(-200, 201, dtype=ints)[None, :]).ravel().view(dtype)
    np.testing.assert_array_equal(to_srgb8(window), srgb8_formula(window))


@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.float16, np.int64, np.uint8, np.bool_])
def test_to_srgb8_equals_the_formula_on_images(dtype):
    rng = np.random.default_rng(5)
    x = rng.random((150, 70, 3)) * 1.4 - 0.2  # some outside [0, 1]: clipped
    if np.dtype(dtype).kind in "iub":
        x = rng.integers(-3, 4, (150, 70, 3)) if dtype == np.int64 else rng.integers(0, 2, (150, 70, 3))
    x = x.astype(dtype)
    np.testing.assert_array_equal(to_srgb8(x), srgb8_formula(x))


def test_to_srgb8_special_values_match_the_formula():
    x = np.array([0.0, -0.0, 1.0, np.inf, -np.inf, 5e-324, np.nextafter(1.0, 0.0), 0.0031308, np.nan])
    with np.errstate(invalid="ignore"):
        np.testing.assert_array_equal(to_srgb8(x), srgb8_formula(x))
    assert to_srgb8(np.float32(0.5)).shape == ()


def test_to_srgb8_on_a_dense_sweep_of_float32_matches_the_formula():
    # Every 97th float32 in [0, 1] (the full 1.07e9 were checked once: no mismatch).
    one = int(np.float32(1.0).view(np.int32))
    x = np.arange(0, one + 1, 97, dtype=np.int32).view(np.float32)
    np.testing.assert_array_equal(to_srgb8(x), srgb8_formula(x))


def test_depth_to_gray8_equals_stretching_only_the_drawn_depths():
    from shadowlab.core.shading import depth_to_gray8

    def naive(depth, empty=1.0):
        d = np.asarray(depth, dtype=np.float64)
        out = np.full(d.shape, 255, dtype=np.uint8)
        drawn = [(i, v) for i, v in np.ndenumerate(d) if np.isfinite(v) and v != empty]
        if drawn:
            lo, hi = min(v for _, v in drawn), max(v for _, v in drawn)
            for i, v in drawn:
                out[i] = round(220.0 * (v - lo) / (hi - lo if hi > lo else 1.0))
        return out

    rng = np.random.default_rng(6)
    x = rng.random((30, 40))
    x[::3, ::2], x[1::5], x[2::7, 3:9], x[3::4, ::5] = np.nan, np.inf, -np.inf, 1.0
    for depth in (x, x.astype(np.float32), np.ones((4, 4)), np.full((3, 5), 0.25), rng.random((7, 9))):
        np.testing.assert_array_equal(depth_to_gray8(depth), naive(depth))


@pytest.mark.slow
@pytest.mark.parametrize("technique", ["hard", "pcf", "pcss", "vsm", "esm", "second_depth"])
def test_after_warmup_the_demo_compiles_nothing(technique):
    """warmup's tiny scenes give the kernels the same specialisations as a real render."""
    from shadowlab.demo import demo_scene
    from shadowlab.pipeline import render

    warmup()
    with compile_notice(io.StringIO()) as notice:
        render(demo_scene(width=64, height=36, resolution=128), technique)
    assert notice.compiled == []


# ---------------------------------------------------------------------------------------
# shadowlab.core.files: background writers


def _write_a_set(out, writers):
    rng = np.random.default_rng(7)
    with files.OutputSet(out, "render", writers=writers) as s:
        s.save_npy("a.npy", rng.random((30, 20)))
        s.save_npz("b.npz", x=rng.random((50, 40)).astype(np.float32), y=np.arange(12))
        s.save_png("c.png", rng.integers(0, 256, (33, 17, 3), dtype=np.uint8))
        s.save_json("d.json", {"k": [1, 2.5]})
        s.path("e.txt").write_text("written by another writer")
    return json.loads((out / files.manifest_name("render")).read_text())


def test_background_writers_write_the_same_files_and_manifest(tmp_path):
    direct, background = _write_a_set(tmp_path / "a", 0), _write_a_set(tmp_path / "b", 2)
    assert [f["name"] for f in direct["files"]] == ["a.npy", "b.npz", "c.png", "d.json", "e.txt"]
    assert direct["files"] == background["files"]
    for f in background["files"]:
        assert (tmp_path / "a" / f["name"]).read_bytes() == (tmp_path / "b" / f["name"]).read_bytes()
    assert files.verify_set(tmp_path / "b") == []


def _cannot_encode(data):
    raise ValueError("cannot encode")


def test_a_failed_background_write_is_the_set_s_error_and_writes_nothing(tmp_path, monkeypatch):
    out = tmp_path / "o"
    real = files._write_file

    def disk_full(path, data):
        if path.name == "b.npz":
            raise OSError(28, "No space left on device", str(path))
        real(path, data)

    with pytest.raises(ValueError, match="cannot encode"):
        with files.OutputSet(out, "render", writers=2) as s:
            s.save_npy("a.npy", np.zeros(3))
            s.write_bytes("bad.png", np.zeros(3), encode=_cannot_encode)
            s.save_json("d.json", {})
    assert not out.exists()  # the set created it, and removed it
    monkeypatch.setattr(files, "_write_file", disk_full)
    with pytest.raises(OutputError, match=f"cannot write {out / 'b.npz'}: No space left on device"):
        _write_a_set(out, 2)
    assert not out.exists()  # the set created it, and removed it


def test_the_program_exits_with_main_s_status_after_the_atexit_handlers(tmp_path):
    code = ("import atexit, sys; atexit.register(lambda: print('atexit ran', flush=True)); "
            "sys.argv = ['shadowlab', 'render', sys.argv[1], '--out', sys.argv[2]]; "
            "from shadowlab.cli import run; print('before', end=''); run(); print('not reached')")
    proc = subprocess.run([sys.executable, "-c", code, str(tmp_path / "missing.json"), str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 2
    assert proc.stdout == "beforeatexit ran\n"
    assert proc.stderr.startswith("shadowlab: error: ") and "missing.json" in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "shadowlab.cli", "--version"], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0 and proc.stdout.startswith("shadowlab ")
