"""The ``vdop-doe`` commands through typer's CliRunner (in-process) and, where the worker pool
or backend matters, as a user would run them.

Exit codes are the CLI's contract: 0 all runs ok, 1 some failed, 2 bad input with nothing
written.  Equalities between --jobs 1 / --jobs 2 and loky / dask are exact (bit for bit) except
for the wall-time column: each run is deterministic and the table is in design order.
"""
from __future__ import annotations

import pandas as pd
import pytest
from typer.testing import CliRunner

from model.params import load_pump
from pipeline import store
from pipeline.cli import app

runner = CliRunner()


@pytest.fixture
def in_tmp(doe, monkeypatch):
    monkeypatch.chdir(doe.tmp_path)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    return doe


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def test_validate_and_expand_run_nothing(in_tmp):
    path = in_tmp.write_study()
    done = invoke("validate", path)
    assert done.exit_code == 0 and "3 run(s)" in done.output
    done = invoke("expand", path)
    assert done.exit_code == 0
    assert "spool.spring_rate x0.75" in done.output and "3 run(s) (design one_at_a_time" in done.output
    assert not (in_tmp.tmp_path / "results").exists()


def test_expand_of_a_shipped_lhs_prints_every_run(in_tmp):
    done = invoke("expand", in_tmp.configs / "lhs.yaml")
    assert done.exit_code == 0
    assert "256 run(s) (design latin_hypercube, 6 factor(s))" in done.output
    assert "latin_hypercube #255" in done.output


def test_run_show_and_resume(in_tmp):
    path = in_tmp.write_study()
    done = invoke("run", path, "--no-rrd")
    assert done.exit_code == 0, done.output
    assert "small: 3 run(s): 3 ok, 0 failed; 3 run now, 0 already done" in done.output
    folder = in_tmp.tmp_path / "results" / "small"
    table = pd.read_parquet(folder / "runs.parquet")
    assert list(table["label"]) == ["base", "spool.spring_rate x0.75", "spool.spring_rate x1.25"]
    assert (table["status"] == "ok").all()
    assert set(in_tmp.timeseries(folder)["run_id"]) == set(table["run_id"])
    again = invoke("run", path, "--no-rrd")
    assert again.exit_code == 0 and "0 run now, 3 already done" in again.output
    shown = invoke("show", folder)
    assert shown.exit_code == 0 and "regulated_pressure_bar" in shown.output and "x1.25" in shown.output


def test_failed_runs_give_exit_1_and_rows(in_tmp):
    path = in_tmp.write_study(factors=None, design={"name": "list", "cases": [
        {"label": "fine", "spool.spring_rate": load_pump(in_tmp.pump_file).spool.spring_rate},
        {"label": "impossible", "geometry.max_eccentricity": 0.0045},    # rotor 24 mm + 4.5 mm > ring 28 mm
        {"label": "also fine", "spool.spring_rate": 1.25 * load_pump(in_tmp.pump_file).spool.spring_rate}]})
    done = invoke("run", path, "--no-rrd")
    assert done.exit_code == 1, done.output
    assert "1 failed" in done.output and "failed: impossible [invalid]" in done.output
    table = pd.read_parquet(in_tmp.tmp_path / "results" / "small" / "runs.parquet").set_index("label")
    assert list(table["status"]) == ["ok", "invalid", "ok"]
    assert pd.isna(table.loc["impossible", "regulated_pressure_pa"])
    base = load_pump(in_tmp.pump_file).spool.spring_rate
    assert table.loc["impossible", "spool.spring_rate"] == base            # the pump file's value where not set
    assert table.loc["fine", "regulated_pressure_pa"] != table.loc["also fine", "regulated_pressure_pa"]


def test_tiny_timeout_fails_every_run_and_rerun_failed_recovers(in_tmp):
    path = in_tmp.write_study(timeout_s=1e-9)
    done = invoke("run", path, "--no-rrd")
    assert done.exit_code == 1 and "3 failed" in done.output and "[timeout]" in done.output
    folder = in_tmp.tmp_path / "results" / "small"
    assert len(pd.read_parquet(folder / "timeseries")) == 0          # no series for a failed run
    # a longer limit retries timed-out runs without being asked
    done = invoke("run", in_tmp.write_study(timeout_s=60), "--no-rrd")
    assert done.exit_code == 0 and "3 run now" in done.output


BAD_INPUTS = [
    ("malformed YAML", {"text": "name: small\ndesign: [one_at_a_time\n"}, [], "<yaml>: malformed YAML"),
    ("unknown factor", {"factors": {"spool.sprig_rate": {"scale": [1, 2]}}}, [], "did you mean 'spool.spring_rate'"),
    ("non-numeric level", {"factors": {"spool.spring_rate": {"values": [3000, "soft"]}}}, [],
     "factors.spool.spring_rate.values[1]: got 'soft'; allowed: a finite number"),
    ("empty levels", {"factors": {"spool.spring_rate": {"scale": []}}}, [], "allowed: a non-empty list"),
    ("design does not fit", {"design": {"name": "sobol", "samples": 8}}, [], "samples each factor from 'range"),
    ("missing profile", {"scenario": {"profile": {"kind": "table", "path": "profiles/none.csv"}}}, [],
     "does not exist"),
    ("unsafe name", {"name": "../../etc"}, [], "name: got '../../etc'; allowed: one folder name"),
    ("out outside", {}, ["--out", "../elsewhere"], "outside the current folder"),
    ("bad jobs", {}, ["--jobs", "0"], "--jobs: got 0"),
]


@pytest.mark.parametrize("case, study, extra, message", BAD_INPUTS, ids=[b[0] for b in BAD_INPUTS])
def test_bad_input_exits_2_and_writes_nothing(in_tmp, case, study, extra, message):
    path = in_tmp.write_study(**study)
    before = sorted(p.name for p in in_tmp.tmp_path.parent.iterdir())
    for command in (["validate", path], ["run", path, *extra]) if not extra else (["run", path, *extra],):
        done = invoke(*command)
        assert done.exit_code == 2, done.output
        assert message in done.output
        assert len([line for line in done.output.splitlines() if line.startswith("error:")]) == 1
    assert sorted(p.name for p in in_tmp.tmp_path.iterdir()) == ["study.yaml"]
    assert sorted(p.name for p in in_tmp.tmp_path.parent.iterdir()) == before


def test_show_and_view_of_a_non_study_folder_exit_2(in_tmp):
    assert invoke("show", in_tmp.tmp_path).exit_code == 2
    assert invoke("view", in_tmp.tmp_path).exit_code == 2


def test_a_second_writer_is_refused(in_tmp):
    path = in_tmp.write_study()
    layout = store.study_layout(in_tmp.tmp_path / "results", "small")
    with store.study_lock(layout):
        done = invoke("run", path, "--no-rrd")
    assert done.exit_code == 2 and "another vdop-doe run" in done.output


def test_recordings_are_written_and_viewable(in_tmp):
    path = in_tmp.write_study()
    done = invoke("run", path)
    assert done.exit_code == 0, done.output
    folder = in_tmp.tmp_path / "results" / "small"
    table = pd.read_parquet(folder / "runs.parquet")
    assert (folder / "study.rrd").stat().st_size > 0
    assert sorted(p.stem for p in (folder / "recordings").glob("*.rrd")) == sorted(table["run_id"])
    viewed = invoke("view", folder)
    assert viewed.exit_code == 0 and "study.rrd" in viewed.output
    (folder / "recordings" / f"{table['run_id'][1]}.rrd").unlink()       # written again on demand
    viewed = invoke("view", folder, "--run", table["run_id"][1][:8])
    assert viewed.exit_code == 0 and (folder / "recordings" / f"{table['run_id'][1]}.rrd").is_file()
    assert invoke("view", folder, "--run", "zzzz").exit_code == 2


@pytest.mark.slow
@pytest.mark.parametrize("solver", ["reference", "fast"])
def test_jobs_1_equals_jobs_2(in_tmp, solver):
    path = in_tmp.write_study(factors={"spool.spring_rate": {"scale": [0.75, 1, 1.25]},
                                       "ring.spring_rate": {"scale": [0.5, 1, 2]}}, solver=solver)
    one = invoke("run", path, "--no-rrd", "--jobs", "1", "--out", "one")
    two = invoke("run", path, "--no-rrd", "--jobs", "2", "--out", "two")
    assert one.exit_code == two.exit_code == 0
    a, b = (in_tmp.tmp_path / d / "small" for d in ("one", "two"))
    pd.testing.assert_frame_equal(in_tmp.comparable(pd.read_parquet(a / "runs.parquet")),
                                  in_tmp.comparable(pd.read_parquet(b / "runs.parquet")), check_exact=True)
    pd.testing.assert_frame_equal(in_tmp.timeseries(a), in_tmp.timeseries(b), check_exact=True)


@pytest.mark.slow
@pytest.mark.parametrize("solver", ["reference", "fast"])
def test_dask_backend_equals_loky(in_tmp, solver):
    path = in_tmp.write_study(solver=solver)
    loky = in_tmp.cli("run", path, "--no-rrd", "--jobs", "2", "--out", "loky", rc=0)
    dask = in_tmp.cli("run", path, "--no-rrd", "--jobs", "2", "--backend", "dask", "--out", "dask", rc=0,
                      timeout=240)   # a hang guard only: a loaded 2-core machine starts the cluster slowly
    assert "3 run now" in loky.stdout and "3 run now" in dask.stdout
    a, b = (in_tmp.tmp_path / d / "small" for d in ("loky", "dask"))
    pd.testing.assert_frame_equal(in_tmp.comparable(pd.read_parquet(a / "runs.parquet")),
                                  in_tmp.comparable(pd.read_parquet(b / "runs.parquet")), check_exact=True)
    pd.testing.assert_frame_equal(in_tmp.timeseries(a), in_tmp.timeseries(b), check_exact=True)


def test_a_design_that_expands_to_nothing_exits_2_after_the_workers_started(in_tmp, monkeypatch):
    """``run`` checks the expansion after starting the workers (pipeline.backends.Prestart): the
    error is still the study file's, and nothing is written."""
    from pipeline.study import Study

    monkeypatch.setattr(Study, "cases", lambda self: [])
    path = in_tmp.write_study()
    done = invoke("run", path, "--jobs", "2")
    assert done.exit_code == 2 and "design: expands to no runs" in done.output
    assert sorted(p.name for p in in_tmp.tmp_path.iterdir()) == ["study.yaml"]


@pytest.mark.slow
def test_fast_solver_resume_equals_an_uninterrupted_run(in_tmp):
    """A fast-solver study whose runs are too quick to interrupt mid-way: half of its runs are
    taken out of their batch files, as if it had been stopped; running it again, with another
    --jobs, must give the same table and series, bit for bit."""
    path = in_tmp.write_study(factors={"spool.spring_rate": {"scale": [0.75, 1, 1.25]},
                                       "ring.spring_rate": {"scale": [0.5, 1, 2]}}, solver="fast")
    assert invoke("run", path, "--no-rrd", "--jobs", "2", "--out", "whole").exit_code == 0
    assert invoke("run", path, "--no-rrd", "--jobs", "2", "--out", "cut").exit_code == 0
    whole, cut = (in_tmp.tmp_path / d / "small" for d in ("whole", "cut"))
    from pipeline import batches, store

    records = sorted(in_tmp.stored_runs(cut))
    index = store.read_index(store.StudyLayout(cut))
    for run_id in records[::2]:
        batches.rewrite_without(index[run_id].path, {run_id}, lambda p, data: p.write_bytes(data))
    again = invoke("run", path, "--no-rrd", "--jobs", "1", "--out", "cut")
    assert again.exit_code == 0
    done = len(records) - len(records[::2])
    assert f"{len(records[::2])} run now, {done} already done" in again.output
    pd.testing.assert_frame_equal(in_tmp.comparable(pd.read_parquet(whole / "runs.parquet")),
                                  in_tmp.comparable(pd.read_parquet(cut / "runs.parquet")), check_exact=True)
    pd.testing.assert_frame_equal(in_tmp.timeseries(whole), in_tmp.timeseries(cut), check_exact=True)
