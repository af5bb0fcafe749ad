"""Output folders are written as sets (shadowlab.core.files, docs/outputs.md).

Fault injection (SIGINT, SIGTERM, SIGKILL at random points of a render's write phase over an
earlier render), concurrent writers, a full and a read-only file system, unusable ``--out``
paths, validation before the first byte, and the CLI's one escaped line per error.
"""
from __future__ import annotations

import errno
import json
import os
import random
import signal
import subprocess
import sys
import time
import warnings
from collections import Counter
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from shadowlab import cli
from shadowlab.cli.common import one_line, printable
from shadowlab.core import files, guards
from shadowlab.demo import demo_scene_dict
from shadowlab.pipeline import PICTURE_FILES, RENDER_FILES
from shadowlab.vocab.errors import OutputError, ParameterError
from shadowlab.vocab.params import ShadowlabWarning

MANIFEST = files.manifest_name("render")
FOREIGN = "notes.txt"
#: The fault-injection runs: at most TRIALS per signal, and no new trial after BUDGET_S
#: (at least MIN_TRIALS). The write delay stretches the write phase to ~WRITE_PHASE_S.
TRIALS, MIN_TRIALS, BUDGET_S = 12, 4, 150.0
WRITE_DELAY_S, WRITE_PHASE_S = 0.02, 0.3


def write_scene(folder: Path, width=32, height=24, resolution=64) -> Path:
    path = folder / f"scene_{width}x{height}.json"
    path.write_text(json.dumps(demo_scene_dict(width=width, height=height, resolution=resolution)))
    return path


def load_set(folder: Path) -> dict:
    """Every visible file of a render folder (not the foreign one), loaded for comparison."""
    out = {}
    for p in sorted(folder.iterdir()):
        if p.name.startswith(".") or p.name == FOREIGN:
            continue
        if p.suffix == ".npy":
            out[p.name] = np.load(p)
        elif p.suffix == ".npz":
            with np.load(p) as z:
                out[p.name] = {k: z[k] for k in z.files}
        elif p.suffix == ".png":
            out[p.name] = iio.imread(p)
        else:
            meta = json.loads(p.read_text())
            meta.pop("timings_s", None)
            out[p.name] = meta
    return out


def same(a, b) -> bool:
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b)
    return a == b


def whole_set(folder: Path, expected: dict, foreign=True) -> str:
    """The technique of the one run whose files ``folder`` holds, every one of them and no
    other (checked against that run's files, and against the manifest); AssertionError else."""
    technique = json.loads((folder / "meta.json").read_text())["technique"]
    want = expected[technique]
    visible = sorted(p.name for p in folder.iterdir() if not p.name.startswith("."))
    assert visible == sorted(list(want) + ([FOREIGN] if foreign else [])), visible
    got = load_set(folder)
    for name in want:
        assert same(got[name], want[name]), f"{name} is not the {technique} run's"
    if foreign:
        assert (folder / FOREIGN).read_text() == "mine"
    assert [p for p in files.verify_set(folder) if "not yet renamed" not in p] == []
    return technique


def leftovers(folder: Path) -> list:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith(files.STAGING_PREFIX) or p.name.endswith(".tmp"))


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return write_scene(tmp_path_factory.mktemp("scene"))


@pytest.fixture(scope="module")
def expected(scene, tmp_path_factory):
    """The old set (hard, with pictures) and the new one (pcf, without), loaded."""
    sets = {}
    for technique, pictures in (("hard", True), ("pcf", False)):
        out = tmp_path_factory.mktemp(technique)
        assert cli.main(["render", str(scene), "-t", technique, "--out", str(out)] + ["--pictures"] * pictures) == 0
        sets[technique] = load_set(out)
    assert sorted(sets["hard"]) == sorted(RENDER_FILES + PICTURE_FILES)
    assert sorted(sets["pcf"]) == sorted(RENDER_FILES)
    return sets


def old_render(scene, out: Path) -> None:
    assert cli.main(["render", str(scene), "-t", "hard", "--pictures", "--out", str(out)]) == 0
    (out / FOREIGN).write_text("mine")


def start_render(scene, out: Path, technique="pcf", pictures=False, delay=WRITE_DELAY_S) -> subprocess.Popen:
    env = dict(os.environ, **{files.TEST_DELAY_ENV: str(delay)})
    argv = [sys.executable, "-m", "shadowlab.cli", "render", str(scene), "-t", technique, "--out", str(out)]
    return subprocess.Popen(argv + ["--pictures"] * pictures, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def wait_for_write_phase(out: Path, proc, timeout=120.0) -> bool:
    """True once the process has a staging folder in ``out`` (False if it ended first)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        if any(p.name.startswith(files.STAGING_PREFIX) for p in out.iterdir()):
            return True
        time.sleep(0.002)
    return False


# ---------------------------------------------------------------------------------------
# Fault injection


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL], ids=["SIGINT", "SIGTERM", "SIGKILL"])
def test_a_render_killed_while_writing_leaves_one_whole_set(signum, scene, expected, tmp_path):
    """Kill `render -t pcf` at a random point of its write phase over a `render -t hard
    --pictures`: the folder holds one run's set, whole, and the user's file; nothing of the
    killed writer remains after SIGINT/SIGTERM, nor after the next writer following SIGKILL."""
    rng = random.Random(14 + signum)
    outcomes = Counter()
    started = time.monotonic()
    for trial in range(TRIALS):
        if trial >= MIN_TRIALS and time.monotonic() - started > BUDGET_S:
            break
        out = tmp_path / f"trial{trial}"
        old_render(scene, out)
        proc = start_render(scene, out)
        in_write_phase = wait_for_write_phase(out, proc)
        time.sleep(rng.uniform(0.0, WRITE_PHASE_S))
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=120)
        rc = proc.returncode
        if signum == signal.SIGKILL:
            assert rc in (0, -9), err
            if rc == -9:
                left = leftovers(out)
                try:
                    state = whole_set(out, expected)
                except AssertionError:  # killed amid the renames: the committed set is pending
                    assert any("not yet renamed" in p for p in files.verify_set(out)), files.verify_set(out)
                    state = "mixed"
                files.recover(out)  # what the next writer does first
                after = whole_set(out, expected)
                assert leftovers(out) == []
                assert state != "mixed" or after == "pcf"
                state = f"{state}{'+staging' if left else ''} -> {after}"
            else:
                state = whole_set(out, expected)
            # The next run writes its set as usual.
            assert cli.main(["render", str(scene), "-t", "hard", "--pictures", "--out", str(out)]) == 0
            assert whole_set(out, expected) == "hard" and leftovers(out) == []
        else:
            interrupted = 128 + signum
            # -signum: the signal came after the command had finished (the default handlers are back)
            assert rc in (0, interrupted, -signum), (rc, err)
            if rc == interrupted:
                message = "shadowlab: interrupted" if signum == signal.SIGINT else "shadowlab: terminated by SIGTERM"
                assert err.strip() == message, err
            state = whole_set(out, expected)
            assert leftovers(out) == [], leftovers(out)
        outcomes[(f"exit {rc}", state, "in write phase" if in_write_phase else "after it")] += 1
    summary = ", ".join(f"{n} x {'/'.join(k)}" for k, n in sorted(outcomes.items()))
    print(f"\nfault injection {signal.Signals(signum).name}: {sum(outcomes.values())} trials: {summary}")
    assert sum(outcomes.values()) >= MIN_TRIALS


def catches(pid: int, signum: int) -> bool:
    """Whether process ``pid`` has a handler for ``signum`` (Linux /proc)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("SigCgt:"):
                return bool(int(line.split()[1], 16) >> (signum - 1) & 1)
    except OSError:
        pass
    return False


@pytest.mark.slow
def test_sigterm_before_the_write_phase_writes_nothing(scene, expected, tmp_path):
    out = tmp_path / "o"
    old_render(scene, out)
    big = write_scene(tmp_path, 640, 480, 2048)
    proc = start_render(big, out, delay=0)
    deadline = time.monotonic() + 120
    while not catches(proc.pid, signal.SIGTERM) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.005)  # until the CLI runs the command (its SIGTERM handler is in place)
    time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143 and err.strip() == "shadowlab: terminated by SIGTERM", (proc.returncode, err)
    assert whole_set(out, expected) == "hard" and leftovers(out) == []


@pytest.mark.slow
def test_concurrent_renders_into_one_folder_give_one_whole_set(scene, expected, tmp_path):
    winners = Counter()
    for trial in range(3):
        out = tmp_path / f"c{trial}"
        procs = [start_render(scene, out, "hard", pictures=True), start_render(scene, out, "pcf")]
        for proc in procs:
            _, err = proc.communicate(timeout=300)
            assert proc.returncode == 0, err  # the second writer waits for the lock, briefly
        winners[whole_set(out, expected, foreign=False)] += 1
        assert leftovers(out) == []
    print(f"\nconcurrent renders: last writer {dict(winners)}")


def test_a_writer_waits_for_the_folder_lock_then_fails_with_one_line(scene, tmp_path, capsys, monkeypatch):
    out = tmp_path / "o"
    out.mkdir()
    monkeypatch.setattr(guards, "LOCK_TIMEOUT_S", 0.3)
    with guards.reading(out):  # a reader holds the folder: the writer cannot swap its set in
        assert cli.main(["render", str(scene), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "is busy" in err and str(out) in err, err
    assert sorted(p.name for p in out.iterdir()) == []


# ---------------------------------------------------------------------------------------
# The set mechanism


def test_a_failing_writer_leaves_the_folder_as_it_was(tmp_path):
    out = tmp_path / "a" / "b"
    with pytest.raises(RuntimeError, match="boom"):
        with files.OutputSet(out, "render") as s:
            s.save_json("meta.json", {"x": 1})
            raise RuntimeError("boom")
    assert not (tmp_path / "a").exists()  # the folders it created are gone too
    out.mkdir(parents=True)
    with files.OutputSet(out, "render") as s:
        s.save_json("meta.json", {"x": 1})
    with pytest.raises(RuntimeError):
        with files.OutputSet(out, "render") as s:
            s.save_json("meta.json", {"x": 2})
            raise RuntimeError("boom")
    assert json.loads((out / "meta.json").read_text()) == {"x": 1}
    assert sorted(p.name for p in out.iterdir()) == [MANIFEST, "meta.json"]


def test_a_new_set_replaces_its_kind_whole_and_never_a_changed_or_foreign_file(tmp_path):
    with files.OutputSet(tmp_path, "render") as s:
        for name in ("a.json", "b.json", "c.json"):
            s.save_json(name, {"run": 1})
    (tmp_path / "c.json").write_text("edited by the user\n")
    (tmp_path / "mine.txt").write_text("mine")
    with files.OutputSet(tmp_path, "render") as s:
        s.save_json("a.json", {"run": 2})
    assert sorted(p.name for p in tmp_path.iterdir()) == [MANIFEST, "a.json", "c.json", "mine.txt"]
    assert (tmp_path / "c.json").read_text() == "edited by the user\n"
    assert files.verify_set(tmp_path) == []


def test_a_set_takes_over_a_file_of_another_kind(tmp_path):
    with files.OutputSet(tmp_path, "reference") as s:
        s.save_npy("reference_soft.npy", np.zeros(3, np.float32))
        s.save_json("reference.json", {})
    with files.OutputSet(tmp_path, "compare") as s:
        s.save_npy("reference_soft.npy", np.ones(3, np.float32))
        s.save_json("report.json", {})
    ref = files.read_manifest(tmp_path / files.manifest_name("reference"))
    assert [f["name"] for f in ref["files"]] == ["reference.json"]
    assert ref["replaced"] == {"reference_soft.npy": f"compare {s.run_id}"}
    assert files.verify_set(tmp_path) == []


def test_a_writer_killed_amid_its_renames_is_finished_by_the_next(tmp_path, monkeypatch):
    with files.OutputSet(tmp_path, "render") as s:
        s.save_json("a.json", {"run": 1})
        s.save_json("meta.json", {"run": 1})
    real, calls = os.replace, []

    def dies_after_one(src, dst):
        if Path(src).parent.name.startswith(files.STAGING_PREFIX) and not str(src).endswith(".tmp"):
            calls.append(dst)
            if len(calls) == 2:
                raise OSError(errno.EIO, "Input/output error (injected)")
        return real(src, dst)

    monkeypatch.setattr(os, "replace", dies_after_one)
    with pytest.raises(OutputError, match="the next shadowlab command writing there completes them"):
        with files.OutputSet(tmp_path, "render") as s:
            s.save_json("a.json", {"run": 2})
            s.save_json("meta.json", {"run": 2})
    monkeypatch.setattr(os, "replace", real)
    problems = files.verify_set(tmp_path)
    assert any("a.json is not the file" in p for p in problems) and any("not yet renamed" in p for p in problems)
    files.recover(tmp_path)
    assert files.verify_set(tmp_path) == [] and leftovers(tmp_path) == []
    assert json.loads((tmp_path / "meta.json").read_text()) == {"run": 2}


def test_a_dead_writers_set_older_than_the_one_in_place_is_dropped(tmp_path):
    with files.OutputSet(tmp_path, "render") as s:
        s.save_json("meta.json", {"run": 2})
    stale = tmp_path / f"{files.STAGING_PREFIX}render-stale"
    stale.mkdir()
    (stale / "meta.json").write_text('{"run": 1}')
    doc = dict(files.read_manifest(tmp_path / MANIFEST), run_id="stale", committed_ns=1)
    (stale / MANIFEST).write_text(json.dumps(doc))
    files.recover(tmp_path)
    assert json.loads((tmp_path / "meta.json").read_text()) == {"run": 2} and leftovers(tmp_path) == []


def test_dead_writers_staging_and_temporaries_are_cleaned_live_ones_kept(tmp_path):
    (tmp_path / ".visibility.npy.abcd1234.tmp").write_bytes(b"half")  # a killed single-file writer
    (tmp_path / ".notes.swp").write_text("foreign")
    dead = tmp_path / f"{files.STAGING_PREFIX}render-dead"
    dead.mkdir()
    (dead / "visibility.npy").write_bytes(b"half")
    live = tmp_path / f"{files.STAGING_PREFIX}render-live"
    live.mkdir()
    fd = guards.open_dir(live)
    try:
        assert guards.flock(fd, exclusive=True, wait=False)
        with files.OutputSet(tmp_path, "render") as s:
            s.save_npy("visibility.npy", np.zeros(2))
        assert sorted(leftovers(tmp_path)) == [live.name]
    finally:
        os.close(fd)
    assert (tmp_path / ".notes.swp").exists()
    files.recover(tmp_path)
    assert leftovers(tmp_path) == []


def test_sigterm_and_sighup_raise_and_the_handlers_come_back():
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(guards.Interrupted) as info:
        with guards.signals_as_exceptions():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1)
    assert info.value.signum == signal.SIGTERM and isinstance(info.value, KeyboardInterrupt)
    assert signal.getsignal(signal.SIGTERM) is before


def test_a_swallowed_signal_still_stops_the_command_before_it_writes(tmp_path):
    with pytest.raises(guards.Interrupted):
        with guards.signals_as_exceptions():
            try:
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(1)
            except BaseException:  # noqa: BLE001 - what trimesh's import guards do
                pass
            with files.OutputSet(tmp_path / "o", "render") as s:
                s.save_json("meta.json", {})
    assert not (tmp_path / "o").exists()


def test_signals_wait_while_held():
    got = []
    with pytest.raises(guards.Interrupted):
        with guards.signals_as_exceptions():
            with guards.signals_held():
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.05)
                got.append("finished")
    assert got == ["finished"]


# ---------------------------------------------------------------------------------------
# Full and read-only file systems (a tmpfs, as root; else an injected ENOSPC)


@pytest.fixture
def tmpfs(tmp_path):
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=200k", "tmpfs", str(mnt)], capture_output=True,
                          text=True)
    if proc.returncode != 0 and os.geteuid() != 0:
        pytest.skip(f"mounting a tmpfs needs root (CI runs as root): {proc.stderr.strip()}")
    assert proc.returncode == 0, f"cannot mount a tmpfs as root: {proc.stderr.strip()}"
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("shadowlab: error: "), err
    return err


def test_a_full_disk_is_one_line_and_keeps_the_previous_set(tmpfs, scene, expected, tmp_path, capsys):
    out = tmpfs / "o"
    old_render(scene, out)
    capsys.readouterr()
    big = write_scene(tmp_path, 200, 150, 256)  # its G-buffer alone does not fit
    assert cli.main(["render", str(big), "-t", "pcf", "--out", str(out)]) == 2
    err = one_error_line(capsys)
    assert "No space left on device" in err and str(out) in err, err
    assert whole_set(out, expected) == "hard" and leftovers(out) == []


def test_an_injected_disk_full_is_one_line_and_keeps_the_previous_set(scene, expected, tmp_path, capsys,
                                                                     monkeypatch):
    out = tmp_path / "o"
    old_render(scene, out)
    capsys.readouterr()
    real = files._write_file

    def full(path, data):
        if path.name == "shadow_map.npz":
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        real(path, data)

    monkeypatch.setattr(files, "_write_file", full)
    assert cli.main(["render", str(scene), "-t", "pcf", "--out", str(out)]) == 2
    err = one_error_line(capsys)
    assert err == f"shadowlab: error: cannot write {out / 'shadow_map.npz'}: No space left on device"
    assert whole_set(out, expected) == "hard" and leftovers(out) == []


def test_a_read_only_file_system_is_one_line(tmpfs, scene, expected, capsys):
    out = tmpfs / "o"
    old_render(scene, out)
    subprocess.run(["mount", "-o", "remount,ro", str(tmpfs)], check=True)
    capsys.readouterr()
    assert cli.main(["render", str(scene), "-t", "pcf", "--out", str(out)]) == 2
    assert one_error_line(capsys).endswith(f"cannot write into output folder {out}: Read-only file system")
    assert cli.main(["render", str(scene), "--out", str(tmpfs / "new")]) == 2
    assert "Read-only file system" in one_error_line(capsys)
    assert whole_set(out, expected) == "hard" and not (tmpfs / "new").exists()


# ---------------------------------------------------------------------------------------
# Unusable --out paths; validation before the first byte


BAD_OUT = [
    ("empty", lambda t: "", "the output folder path is empty"),
    ("a file", lambda t: str(t / "scene.json"), "exists and is not a folder"),
    ("through a file", lambda t: str(t / "scene.json" / "o"), "scene.json is not a folder"),
    ("300-character name", lambda t: str(t / ("n" * 300)), "File name too long"),
    ("folder where a file goes", lambda t: str(t / "o"), "o/visibility.npy: a folder is in the way"),
]


# compare's file names are known only once it has run (its renames check them), so the
# "folder where a file goes" case is not one of compare's up-front checks.
BAD_OUT_CASES = [(case, command) for case in BAD_OUT for command in ("render", "demo", "export", "reference", "compare")
                 if not (case[0] == "folder where a file goes" and command == "compare")]


@pytest.mark.parametrize("case,command", BAD_OUT_CASES, ids=[f"{c[0]}-{cmd}" for c, cmd in BAD_OUT_CASES])
def test_unusable_out_is_one_line_and_writes_nothing(case, command, tmp_path, capsys):
    _, make, words = case
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps(demo_scene_dict(width=16, height=12, resolution=32)))
    (tmp_path / "o" / "visibility.npy").mkdir(parents=True)
    (tmp_path / "o" / "scene.glb").mkdir()
    (tmp_path / "o" / "reference.json").mkdir()
    before = sorted(str(p) for p in tmp_path.rglob("*"))
    if case[0] == "folder where a file goes":
        words = {"export": "o/scene.glb", "reference": "o/reference.json"}.get(command, "o/visibility.npy")
        words += ": a folder is in the way"
    argv = [command] + ([] if command == "demo" else [str(scene)]) + ["--out", make(tmp_path)]
    assert cli.main(argv) == 2
    assert words in one_error_line(capsys)
    assert sorted(str(p) for p in tmp_path.rglob("*")) == before


def test_check_out_checks_without_creating(tmp_path):
    deep = tmp_path / "x" / "y"
    assert files.check_out_path(deep) == deep and not (tmp_path / "x").exists()


BAD_ARGUMENTS = [
    ["render", "{scene}", "-t", "pcf", "--set", "size=4"],
    ["render", "{scene}", "-t", "pcff"],
    ["demo", "--set", "bogus=1"],
    ["reference", "{scene}", "--shading", "--shininess", "nan"],
    ["reference", "{scene}", "--shading", "--specular", "2"],
    ["reference", "{scene}", "--samples", "0"],
    ["reference", "{scene}", "--seed", "-1"],
    ["reference", "{scene}", "--size", "0x10"],
    ["reference", "{scene}", "--shading", "--brdf", "phong"],
    ["compare", "{scene}", "--techniques", "pcff"],
    ["compare", "{scene}", "--line", "nan,0,10,10"],
    ["compare", "{scene}", "--sweep", "bias.constant_bias=-1"],
    ["export", "{scene}", "--set", "size=5"],
    ["check", "{scene}", "--theirs", "{theirs}", "--tolerance", "nan"],
    ["check", "{scene}", "--theirs", "{theirs}", "--max-fraction", "2"],
    ["check", "{scene}", "--theirs", "{tmp}/absent.npy"],
]


@pytest.mark.parametrize("argv", BAD_ARGUMENTS, ids=[" ".join(a[:1] + a[-2:]) for a in BAD_ARGUMENTS])
def test_bad_arguments_fail_before_any_output_is_created(argv, tmp_path, capsys):
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps(demo_scene_dict(width=16, height=12, resolution=32)))
    np.save(tmp_path / "theirs.npy", np.ones((12, 16), np.float32))
    argv = [a.format(scene=scene, theirs=tmp_path / "theirs.npy", tmp=tmp_path) for a in argv]
    assert cli.main(argv + ["--out", str(tmp_path / "out")]) == 2
    one_error_line(capsys)
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------------------------------
# What reaches the terminal


def test_printed_text_escapes_control_characters():
    assert one_line("mesh '\x1b[31mred\x1b[0m'\n  next\tline") == "mesh '\\x1b[31mred\\x1b[0m' next line"
    assert printable("a\x07b\u202ec\nd é") == "a\\x07b\\u202ec\nd é"


def test_an_error_echoing_a_scene_key_is_escaped(tmp_path, capsys):
    data = demo_scene_dict(width=16, height=12, resolution=32)
    data["camera"]["\x1b]0;owned\x07fov"] = 40
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps(data))
    assert cli.main(["render", str(scene), "--out", str(tmp_path / "o")]) == 2
    err = one_error_line(capsys)
    assert "\x1b" not in err and "\x07" not in err and "\\x1b]0;owned\\x07fov" in err, err


def test_argparse_errors_are_one_escaped_line(capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(["render", "s.json", "--out", "o", "\x1b[2J"])
    assert info.value.code == 2
    err = one_error_line(capsys)
    assert "\x1b" not in err and "\\x1b[2J" in err


def test_warnings_do_not_lengthen_an_error(tmp_path, capsys, monkeypatch):
    import shadowlab.cli.render as render_cli

    def warn_then_fail(*args, **kwargs):
        np.log(np.zeros(3))  # NumPy's RuntimeWarning
        warnings.warn("overflow encountered", RuntimeWarning)
        raise ParameterError("bad \x1b[31m input")

    monkeypatch.setattr(render_cli, "render", warn_then_fail)
    assert cli.main(["demo", "--out", str(tmp_path / "o")]) == 2
    assert one_error_line(capsys) == "shadowlab: error: bad \\x1b[31m input"


def test_warnings_of_a_successful_command_are_one_escaped_line_each(scene, tmp_path, capsys, monkeypatch):
    import shadowlab.cli.render as render_cli

    real = render_cli.render

    def warn_then_render(*args, **kwargs):
        for _ in range(3):
            warnings.warn("mesh '\x1b[31mbox' is not\nwatertight", ShadowlabWarning)
        np.log(np.zeros(3))
        return real(*args, **kwargs)

    monkeypatch.setattr(render_cli, "render", warn_then_render)
    assert cli.main(["render", str(scene), "--out", str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err[0] == "shadowlab: warning: mesh '\\x1b[31mbox' is not watertight"
    assert err[1].startswith("shadowlab: warning: divide by zero encountered in log (RuntimeWarning)")
    assert len(err) == 2


def test_check_warns_when_theirs_is_not_the_file_of_its_set(scene, tmp_path, capsys):
    out = tmp_path / "o"
    assert cli.main(["render", str(scene), "--out", str(out)]) == 0
    argv = ["check", str(scene), "--theirs", str(out / "visibility.npy"), "--reference-samples", "0",
            "--no-progress", "--out", str(tmp_path / "c")]
    capsys.readouterr()
    assert cli.main(argv) == 0
    assert capsys.readouterr().err == ""
    np.save(out / "visibility.npy", np.zeros((24, 32), np.float32))  # changed since the render
    assert cli.main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("shadowlab: warning: --theirs: ") and "is not the file of the render set" in err[0], err
