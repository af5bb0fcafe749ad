"""``shadowlab sweep`` / ``tune`` (shadowlab.sweep): SPEC checks, planning, the table, resumption,
faults, tuning, and the same cells on Dask as in this process (bit-identical metrics).

The small SPEC (tests/data/sweep-small.toml) has 4 variations x 11 cells = 44 cells on
64 x 48 images with 128^2 shadow maps and 4 reference rays, so one sweep takes about a
second in this process. The Dask tests (slow) start local clusters of 2 worker processes.
"""
from __future__ import annotations

import json
import os
import signal
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import shadowlab as sl
from shadowlab.cli import main
from shadowlab.sweep import cells as cells_module
from shadowlab.sweep import table as table_module
from shadowlab.sweep.cells import RUN_COLUMNS
from shadowlab.sweep.objective import parse_objective
from shadowlab.sweep.plan import make_plan
from shadowlab.sweep.spec import load_spec, spec_from_dict
from shadowlab.sweep.tune import objective_columns

REPO = Path(__file__).resolve().parents[1]
SMALL = REPO / "tests" / "data" / "sweep-small.toml"
DEMO = str(REPO / "examples" / "demo.json")
SMALL_CELLS = 44


def run(spec, out, **kw):
    kw.setdefault("workers", 0)
    return sl.sweep(spec, out, progress=False, echo=lambda *a: None, **kw)


def measured(df):
    """The columns that must be identical wherever a cell ran, rows in cell order."""
    keep = [c for c in df.columns if c not in RUN_COLUMNS]
    return df.sort_values("cell").reset_index(drop=True)[keep]


def no_temporaries(folder: Path):
    return [p for p in folder.rglob(".*.tmp")]


@pytest.fixture(scope="module")
def inprocess(tmp_path_factory):
    """The small SPEC run in this process: (folder, table)."""
    out = tmp_path_factory.mktemp("inprocess") / "sweep"
    return out, run(SMALL, out)


# ---------------------------------------------------------------------------------------
# SPEC and plan


def _spec(**extra):
    data = {"scenes": [DEMO], "runs": [{"technique": "bias"}]}
    data.update(extra)
    return data


BAD_SPECS = {
    "unknown top key": ("colour = 1\n", "unknown key 'colour'"),
    "unknown variation": ("[variations]\nlight_colour = [1]\n", "unknown key 'light_colour'"),
    "unknown technique": ("[[runs]]\ntechnique = 'biass'\n", "unknown technique 'biass'"),
    "unknown parameter": ("[[runs]]\ntechnique = 'bias'\ngrid = {constant_bais = [0.001]}\n",
                          "no parameter 'constant_bais'"),
    "empty grid table": ("[[runs]]\ntechnique = 'bias'\ngrid = {}\n", "grid: must be a non-empty table"),
    "empty grid list": ("[[runs]]\ntechnique = 'bias'\ngrid = {constant_bias = []}\n", "non-empty list"),
    "bad value": ("[[runs]]\ntechnique = 'pcf'\ngrid = {size = [2]}\n", "must be odd"),
    "random without count": ("[[runs]]\ntechnique = 'pcf'\nrandom = {radius = [1, 2]}\n", "needs 'count'"),
    "reversed range": ("[[runs]]\ntechnique = 'pcf'\nrandom = {radius = [2, 1]}\ncount = 2\n", "lo must be <= hi"),
    "orbit at the pole": ("[variations]\norbit = {views = 2, elevation_deg = [0, 90]}\n", "must be < 90"),
}


@pytest.mark.parametrize("name", list(BAD_SPECS))
def test_a_bad_spec_is_one_line_exit_2_and_nothing_is_created(tmp_path, capsys, name):
    text, message = BAD_SPECS[name]
    spec = tmp_path / "bad.toml"
    head = f"scenes = [{json.dumps(DEMO)}]\n"
    runs = "" if "[[runs]]" in text else "\n[[runs]]\ntechnique = 'hard'\n"
    spec.write_text(head + text + runs)
    out = tmp_path / "out"
    for command in ("sweep", "tune"):
        assert main([command, str(spec), "--out", str(out), "--workers", "0", "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("shadowlab: error: ") and message in err, err
        assert not out.exists()


def test_a_missing_scene_bad_objective_or_by_is_refused_before_anything(tmp_path, capsys):
    out = tmp_path / "out"
    spec = tmp_path / "s.toml"
    spec.write_text("scenes = ['nope.json']\n[[runs]]\ntechnique = 'hard'\n")
    assert main(["sweep", str(spec), "--out", str(out)]) == 2
    assert "scene file not found" in capsys.readouterr().err
    for flags, message in ((["--objective", "acne + leek"], "did you mean 'leak'"),
                           (["--objective", "__import__('os').getcwd()"], "may be called"),
                           (["--by", "resolutoin"], "did you mean 'resolution'")):
        assert main(["tune", str(SMALL), "--out", str(out), *flags]) == 2
        assert message in capsys.readouterr().err
    assert not out.exists()


def test_spec_expansion_grid_random_defaults_and_orbit():
    spec = spec_from_dict(_spec(
        variations={"orbit": {"views": 5, "elevation_deg": [10, 50]}, "resolution": [64, 128]},
        runs=[{"technique": "bias", "grid": {"constant_bias": [0, 1e-3], "slope_bias": [0, 1e-3, 2e-3]}},
              {"technique": "pcf", "random": {"radius": [0.5, 2.0], "size": [1, 7]}, "count": 6, "seed": 4,
               "fixed": {"kernel": "vogel"}},
              {"technique": "pcf", "random": {"radius": [0.5, 2.0], "size": [1, 7]}, "count": 6, "seed": 4,
               "fixed": {"kernel": "vogel"}, "default": False},
              {"technique": "hard"}]))
    bias, pcf, pcf_again, hard = spec.runs
    assert len(bias.settings) == 2 * 3 + 1 and bias.settings[-1] == {}        # grid, then the default
    assert pcf.settings[:6] == pcf_again.settings and len(pcf_again.settings) == 6   # same seed, same draws
    assert all(0.5 <= s["radius"] <= 2.0 and s["size"] in (1, 3, 5, 7) for s in pcf_again.settings)
    other = spec_from_dict(_spec(runs=[{"technique": "pcf", "random": {"radius": [0.5, 2.0]}, "count": 6,
                                        "seed": 5}]))
    assert other.runs[0].settings[0] != pcf.settings[0]
    assert hard.settings == ({},)
    plan = make_plan(spec)
    assert len(plan.groups) == 5 * 2 and len(plan.refs) == 5            # resolutions share a reference
    assert plan.cells == 10 * (7 + 7 + 1)                               # two identical pcf runs: one set of cells
    base = sl.load_scene(DEMO).camera
    dist = np.linalg.norm(base.eye - base.target)
    elev = sorted({g.columns["elevation_deg"] for g in plan.groups})
    assert elev[0] == pytest.approx(10) and elev[-1] == pytest.approx(50) and len(elev) == 5
    for g in plan.groups:
        eye = np.array(g.variation.eye)
        assert np.linalg.norm(eye - base.target) == pytest.approx(dist)


def test_the_example_study_plans_as_docs_sweeps_md_says():
    plan = make_plan(load_spec(REPO / "examples" / "sweep-bias.toml"))
    assert (plan.cells, len(plan.groups), len(plan.refs)) == (1376, 32, 16)
    assert "1376 cells" in (REPO / "docs" / "sweeps.md").read_text()


def test_the_spec_example_of_docs_sweeps_md_is_valid():
    import re

    from shadowlab.sweep.spec import tomllib  # tomli on Python 3.10

    block = re.search(r"```toml\n(.*?)```", (REPO / "docs" / "sweeps.md").read_text(), re.S).group(1)
    spec = spec_from_dict(tomllib.loads(block), source="docs/sweeps.md", base_dir=REPO / "examples")
    assert [r.technique for r in spec.runs] == ["bias", "pcf", "hard"] and len(spec.runs[1].settings) == 41
    assert make_plan(spec).cells == 16 * 2 * 3 * 2 * (9 + 1 + 41 + 1)


def test_cell_keys_are_stable_and_name_everything_that_changes_a_result():
    a, b = make_plan(load_spec(SMALL)), make_plan(load_spec(SMALL))
    assert a.cell_keys() == b.cell_keys() and len(a.cell_keys()) == SMALL_CELLS
    data = _spec(runs=[{"technique": "bias", "grid": {"constant_bias": [1e-3]}, "default": False}], image=[64, 48],
                 variations={"resolution": [64]})
    keys = make_plan(spec_from_dict(data)).cell_keys()
    for change in ({"samples": 8}, {"seed": 1}, {"image": [64, 40]}, {"variations": {"resolution": [128]}},
                   {"runs": [{"technique": "bias", "grid": {"constant_bias": [2e-3]}, "default": False}]}):
        assert not keys & make_plan(spec_from_dict({**data, **change})).cell_keys(), change


def test_objectives_are_parsed_safely():
    cols = objective_columns(load_spec(SMALL))
    df = pd.DataFrame({"acne": [0.1, 0.2], "leak": [0.3, np.nan], "mae": [1.0, 4.0]})
    assert parse_objective("acne + 2 * leak", cols).evaluate(df).tolist()[0] == pytest.approx(0.7)
    assert np.isnan(parse_objective("acne + leak", cols).evaluate(df).iloc[1])
    assert parse_objective("max(acne, sqrt(mae)) - -1", cols).evaluate(df).tolist() == [2.0, 3.0]
    assert parse_objective("acne + penumbra_mae", cols).evaluate(df).isna().all()   # a metric no cell defined
    for bad in ("acne.real", "acne[0]", "'acne'", "acne < leak", "lambda: 1", "open('x')", "acne if leak else mae",
                "__class__", "sqrt", "abs(acne, leak)", "[acne]", "acne; leak", ""):
        with pytest.raises(sl.ParameterError):
            parse_objective(bad, cols)


# ---------------------------------------------------------------------------------------
# The table, resumption, errors (in this process)


def test_one_row_per_cell_with_metrics_parameters_and_version(inprocess):
    out, df = inprocess
    assert len(df) == SMALL_CELLS and df["cell"].is_unique and df["error"].isna().all()
    for col in ("scene_digest", "view", "light_size", "resolution", "technique", "param_constant_bias", "acne",
                "leak", "mae", "edge_mae", "other_mae", "gap_world", "visibility_s", "reference_s",
                "shadowlab_version"):
        assert col in df.columns, col
    assert set(df["shadowlab_version"]) == {sl.__version__}
    disk = pd.read_parquet(out / "results.parquet")
    pd.testing.assert_frame_equal(measured(disk), measured(df))
    assert len(pd.read_csv(out / "results.csv")) == SMALL_CELLS
    assert not list((out / "parts").iterdir()) and not no_temporaries(out)
    assert df.groupby("technique")["is_default"].sum().to_dict() == {"bias": 4, "hard": 4, "pcf": 4, "pcss": 4}
    info = json.loads((out / "sweep.json").read_text())
    assert info["computed"] == SMALL_CELLS and info["references_computed"] == 4


def test_rerun_computes_nothing_and_a_changed_spec_only_the_new_cells(inprocess, tmp_path):
    out, first = inprocess
    again = run(SMALL, out)
    assert again.attrs["computed"] == 0 and again.attrs["skipped"] == SMALL_CELLS
    pd.testing.assert_frame_equal(measured(again), measured(first))
    bigger = tmp_path / "bigger.toml"
    bigger.write_text(SMALL.read_text().replace("../../examples/demo.json", DEMO)
                      + "\n[[runs]]\ntechnique = 'esm'\ngrid = {exponent = [40, 80]}\n")
    more = run(bigger, out)
    assert more.attrs["computed"] == 4 * 2 and more.attrs["references_computed"] == 0  # references from the cache
    assert len(more) == SMALL_CELLS + 8 and more["cell"].is_unique
    assert len(pd.read_parquet(out / "results.parquet")) == SMALL_CELLS + 8
    pruned = run(SMALL, out, prune=True)                                # drop the cells SMALL does not have
    assert pruned.attrs["computed"] == 0 and len(pd.read_parquet(out / "results.parquet")) == SMALL_CELLS


def test_an_interrupted_sweep_keeps_its_finished_cells_and_resumes(tmp_path, monkeypatch):
    out = tmp_path / "sweep"
    real = table_module.Table.write_part
    calls = {"n": 0}

    def crash_after_two(self, rows):
        if calls["n"] == 2:
            raise KeyboardInterrupt
        calls["n"] += 1
        return real(self, rows)

    monkeypatch.setattr(table_module.Table, "write_part", crash_after_two)
    with pytest.raises(KeyboardInterrupt):
        run(SMALL, out)
    monkeypatch.undo()
    kept = pd.read_parquet(out / "results.parquet")
    assert len(kept) == 2 * (SMALL_CELLS // 4) and not no_temporaries(out)
    rest = run(SMALL, out)
    assert rest.attrs["computed"] == SMALL_CELLS - 2 * (SMALL_CELLS // 4) and len(rest) == SMALL_CELLS and rest["cell"].is_unique


def test_a_cell_that_raises_is_recorded_and_the_sweep_goes_on(inprocess, tmp_path, monkeypatch):
    out = tmp_path / "sweep"
    real = cells_module.visibility

    def fragile(gb, sm, technique, **params):
        if technique == "pcss" and params["filter_samples"] == 4:
            raise RuntimeError("boom")
        return real(gb, sm, technique, **params)

    monkeypatch.setattr(cells_module, "visibility", fragile)
    df = run(SMALL, out)
    bad = df[df["error"].notna()]
    assert len(df) == SMALL_CELLS and len(bad) == 4 and df.attrs["errors"] == 4
    assert set(bad["error"]) == {"RuntimeError: boom"} and bad["acne"].isna().all()
    assert df[df["error"].isna()]["acne"].notna().all()
    monkeypatch.undo()
    assert run(SMALL, out).attrs["computed"] == 0                   # errors stay unless retried
    fixed = run(SMALL, out, retry_errors=True)
    assert fixed.attrs["computed"] == 4 and fixed["error"].isna().all()
    pd.testing.assert_frame_equal(measured(fixed), measured(inprocess[1]))


def test_tune_finds_no_setting_worse_than_the_default(inprocess, capsys):
    out, _ = inprocess
    assert main(["tune", str(SMALL), "--out", str(out), "--workers", "0", "--no-progress",
                 "--objective", "acne + leak", "--by", "light_size"]) == 0
    assert "tune: pcf: best" in capsys.readouterr().out
    best = pd.read_csv(out / "best.csv")
    assert set(best["light_size"]) == {0.3, 0.9} and len(best) == 2 * 4
    assert (best["best_objective"] <= best["default_objective"]).all()
    assert (best["default_worse_by"] >= 0).all()
    summary = (out / "summary.md").read_text()
    assert "## Best setting per technique" in summary and "## Best setting per light_size" in summary
    for name in ("pareto.png", "param_bias.png", "param_pcf.png"):
        assert (out / name).stat().st_size > 1000 and f"({name})" in summary


# ---------------------------------------------------------------------------------------
# On Dask


@pytest.mark.slow
def test_a_local_cluster_gives_the_in_process_table_and_a_rerun_computes_nothing(inprocess, tmp_path, capsys):
    out = tmp_path / "dask"
    environ = {k: os.environ.get(k) for k in ("NUMBA_NUM_THREADS", "MALLOC_TRIM_THRESHOLD_")}
    df = sl.sweep(SMALL, out, workers=2, progress=False)
    printed = capsys.readouterr().out
    assert "starting a local Dask cluster: 2 worker processes" in printed and "Dask dashboard: http" in printed
    assert {k: os.environ.get(k) for k in environ} == environ           # the parent's environment is restored
    assert df.attrs["computed"] == SMALL_CELLS and df["error"].isna().all()
    pd.testing.assert_frame_equal(measured(df), measured(inprocess[1]), check_exact=True)
    again = sl.sweep(SMALL, out, workers=2, progress=False)
    assert again.attrs["computed"] == 0 and "starting a local Dask cluster" not in capsys.readouterr().out


class _KillOnce:
    """A worker plugin that SIGKILLs its own worker process when the first group task starts
    executing anywhere (the marker file makes it once per cluster)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def setup(self, worker):
        pass

    def teardown(self, worker):
        pass

    def transition(self, key, start, finish, **kwargs):
        if finish == "executing" and str(key).startswith("sweep-cells-"):
            try:
                fd = os.open(self.marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                return
            os.write(fd, f"{os.getpid()} {key}".encode())
            os.close(fd)
            os.kill(os.getpid(), signal.SIGKILL)


@pytest.mark.slow
def test_a_killed_worker_s_cells_run_elsewhere_and_the_table_has_each_cell_once(inprocess, tmp_path):
    import logging

    import cloudpickle
    from distributed import Client, LocalCluster
    from distributed.diagnostics.plugin import WorkerPlugin

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    plugin = type("KillOnce", (_KillOnce, WorkerPlugin), {})(tmp_path / "killed")
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                           silence_logs=logging.CRITICAL)
    client = Client(cluster)
    try:
        before = set(client.run(os.getpid).values())
        client.register_plugin(plugin)
        df = sl.sweep(SMALL, tmp_path / "sweep", client=client, progress=False)
        after = set(client.run(os.getpid).values())
    finally:
        client.close()
        cluster.close()
    killed_pid = int((tmp_path / "killed").read_text().split()[0])
    assert killed_pid in before and killed_pid not in after              # it died mid-sweep, the nanny restarted it
    assert len(df) == SMALL_CELLS and df["cell"].is_unique and df["error"].isna().all()
    assert str(killed_pid) not in " ".join(df["worker"])                 # its cells were rerun elsewhere
    pd.testing.assert_frame_equal(measured(df), measured(inprocess[1]), check_exact=True)
