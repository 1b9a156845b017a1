"""One run, failure capture, planning and the study loop (pipeline/worker.py, backends.py,
planning.py, progress.py, runner.py).

The expected values are independent: the same case simulated directly with ``model.simulate``,
the model's own statuses for a wall-time limit too small for any step, and the parameter
checks' messages for an impossible geometry.
"""
from __future__ import annotations

import io
import sys

import numpy as np
import pandas as pd
import pytest

from model.simulate import Scenario, simulate
from pipeline import batches, backends, planning, progress, store, worker
from pipeline.designs import Case, RunCase
from pipeline.planning import plan
from pipeline.runner import run_study
from pipeline.store import StudyLayout
from pipeline.study import load_study
from pipeline.worker import RunTask, execute


@pytest.fixture
def small(doe):
    return load_study(doe.write_study())


def task_for(study, rc, layout, timeout_s=None):
    return RunTask(rc, Scenario(study.profile, study.output_rate_hz), study.solver, study.solver_options,
                   timeout_s, None, layout)


def test_execute_stores_what_simulate_returns(doe, small):
    layout = StudyLayout(doe.tmp_path / "out")
    layout.make_dirs()
    rc = small.run_cases()[1]
    out = execute(task_for(small, rc, layout))
    assert out.status == "ok"
    direct = simulate(rc.pump, Scenario(small.profile, small.output_rate_hz))
    stored = store.load_timeseries(layout.root, [rc.run_id])
    assert (stored["run_id"] == rc.run_id).all()
    stored = stored.drop(columns="run_id")
    assert list(stored.columns) == list(direct.timeseries.columns)
    for col in stored.columns:           # every value within the stored resolution of the float64 result
        np.testing.assert_allclose(stored[col], direct.timeseries[col], rtol=batches.RESOLUTION, atol=0, err_msg=col)
    np.testing.assert_array_equal(stored["time_s"], direct.timeseries["time_s"])      # inputs: exact
    np.testing.assert_array_equal(stored["engine_speed_rpm"], direct.timeseries["engine_speed_rpm"])
    record = store.trusted_records(layout, [rc.run_id])[rc.run_id]
    assert record["metrics"]["onset_speed_rpm"] == direct.metrics["onset_speed_rpm"]
    assert record["timeseries_rows"] == len(direct.timeseries)


def test_timeout_is_a_failed_row_with_nan_metrics_and_no_series(doe, small):
    layout = StudyLayout(doe.tmp_path / "out")
    layout.make_dirs()
    rc = small.run_cases()[0]
    execute(task_for(small, rc, layout))                       # an earlier, successful attempt
    assert store.read_index(layout)[rc.run_id].row_group == 0
    out = execute(task_for(small, rc, layout, timeout_s=1e-9))  # no step fits in 1 ns
    assert out.status == "timeout" and "wall-time limit" in out.message
    assert store.read_index(layout)[rc.run_id].row_group is None  # the newest attempt counts
    assert store.prune_superseded(layout) == 1
    assert len(pd.read_parquet(layout.timeseries_dir)) == 0      # never the earlier attempt's series
    table = store.runs_table([rc], store.trusted_records(layout, [rc.run_id]), {})
    row = table.iloc[0]
    assert row["status"] == "timeout"
    physics = [c for c in store.METRIC_COLUMNS if c not in ("solver_steps", "solver_nfev", "wall_time_s", "oscillating")]
    assert row[physics].isna().all() and pd.isna(row["oscillating"])


def test_invalid_combination_is_a_failed_row(doe, small):
    layout = StudyLayout(doe.tmp_path / "out")
    layout.make_dirs()
    rc = RunCase(Case(0, "too eccentric", {"geometry.max_eccentricity": 0.0045}), "feedfeedfeedfeed", None,
                 "geometry.max_eccentricity: rotor_radius + max_eccentricity must be < ring_radius")
    out = execute(task_for(small, rc, layout))
    assert out.status == worker.STATUS_INVALID and "ring_radius" in out.message
    assert store.read_index(layout)[rc.run_id].row_group is None


def test_plan_skips_done_runs_unless_told():
    rcs = [RunCase(Case(i, str(i), {}), f"id{i}", None) for i in range(4)]
    records = {"id0": {"status": "ok"}, "id1": {"status": "failed"}, "id2": {"status": "timeout", "timeout_s": 1.0}}
    ids = lambda todo: [rc.run_id for rc in todo]  # noqa: E731
    assert ids(plan(rcs, records, timeout_s=1.0)) == ["id3"]
    assert ids(plan(rcs, records, timeout_s=5.0)) == ["id2", "id3"]       # a longer limit retries a timeout
    assert ids(plan(rcs, records, rerun_failed=True, timeout_s=1.0)) == ["id1", "id2", "id3"]
    assert ids(plan(rcs, records, rerun_all=True)) == ["id0", "id1", "id2", "id3"]


def test_progress_lines_without_a_tty():
    stream = io.StringIO()
    meter = progress.Progress("s", total=3, already=1, stream=stream, every_s=0.0)
    meter.update(worker.RunOutcome("a", "a", "ok", "ok"))
    meter.update(worker.RunOutcome("b", "b", "timeout", "slow"))
    lines = stream.getvalue().splitlines()
    assert lines[0].startswith("s: 2/3 runs, 0 failed") and lines[-1].startswith("s: 3/3 runs, 1 failed")
    assert "ETA" in lines[0] and "\r" not in stream.getvalue()


def test_run_study_then_resume_runs_nothing(doe, small):
    layout = StudyLayout(doe.tmp_path / "results" / "small")
    first = run_study(small, layout, recordings=False, progress=None)
    assert (first.executed, first.skipped, len(first.table)) == (3, 0, 3)
    again = run_study(small, layout, recordings=False, progress=None)
    assert (again.executed, again.skipped) == (0, 3)
    pd.testing.assert_frame_equal(pd.read_parquet(layout.runs_parquet), first.table)
    manifest = store.read_manifest(layout)
    assert manifest["complete"] and manifest["seed"] == 1 and manifest["runs"]["by_status"] == {"ok": 3}
    assert len(manifest["hashes"]["pump_file"]) == 64 and manifest["versions"]["model"]


def test_a_programming_error_stops_the_study(doe, small, monkeypatch):
    layout = StudyLayout(doe.tmp_path / "results" / "small")
    calls = []

    def broken(pump, scenario, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise TypeError("a bug")
        return simulate(pump, scenario, **kwargs)

    monkeypatch.setattr(worker, "simulate", broken)
    with pytest.raises(TypeError, match="a bug"):
        run_study(small, layout, jobs=1, backend="inline", recordings=False, progress=None)
    table = pd.read_parquet(layout.runs_parquet)              # rebuilt from what finished
    assert list(table["status"]) == ["ok"] and not store.read_manifest(layout)["complete"]


def test_changing_the_study_archives_runs_no_longer_in_it_and_going_back_costs_nothing(doe, small):
    layout = StudyLayout(doe.tmp_path / "results" / "small")
    first = run_study(small, layout, recordings=False, progress=None)
    fewer = load_study(doe.write_study(factors={"spool.spring_rate": {"scale": [1, 1.25]}}))
    out = run_study(fewer, layout, recordings=False, progress=None)
    assert out.archived == 1 and out.executed == 0 and len(out.table) == 2
    assert len(list(layout.timeseries_dir.glob("*.parquet"))) == 2
    assert np.array_equal(np.sort(pd.read_parquet(layout.timeseries_dir)["run_id"].unique()),
                          np.sort(out.table["run_id"].to_numpy()))
    assert len(list(layout.archive.timeseries_dir.glob("*.parquet"))) == 1
    back = run_study(load_study(doe.write_study()), layout, recordings=False, progress=None)
    assert back.executed == 0 and back.restored == 1
    assert not list(layout.archive.timeseries_dir.glob("*.parquet"))
    pd.testing.assert_frame_equal(back.table, first.table)


def test_another_study_file_of_the_same_name_is_refused_unless_forced(doe, small):
    layout = StudyLayout(doe.tmp_path / "results" / "small")
    run_study(small, layout, recordings=False, progress=None)
    other = load_study(doe.write_study("other.yaml"))
    with pytest.raises(store.OtherStudyError, match="another study file"):
        run_study(other, layout, recordings=False, progress=None)
    assert run_study(other, layout, force=True, recordings=False, progress=None).executed == 0   # the same runs


def test_measured_trace_gives_error_metrics(doe, small):
    # the trace is the base run itself (simulated here), so the base run's error is zero up to the
    # last-bit differences between this process's multi-threaded BLAS and the worker's single
    # thread (~1e-2 Pa seen; 1 Pa allowed, 3e-6 relative), and the other levels' errors are their
    # real offsets (> 1 kPa for a +-25 % spool spring)
    base = small.run_cases()[0]
    direct = simulate(base.pump, Scenario(small.profile, small.output_rate_hz)).timeseries
    direct[["time_s", "gallery_pressure_pa"]].to_csv(doe.tmp_path / "trace.csv", index=False)
    study = load_study(doe.write_study(measured="trace.csv"))
    table = run_study(study, StudyLayout(doe.tmp_path / "results" / "small"), recordings=False, progress=None).table
    assert table["rmse_pa"].iloc[0] < 1.0 and table["max_error_pa"].iloc[0] < 1.0
    others = table.iloc[1:]
    assert (others["rmse_pa"] > 1e3).all() and (others["max_error_pa"] >= others["rmse_pa"]).all()
    assert table["run_id"].iloc[0] != base.run_id          # the trace is part of the run's inputs


# ----------------------------------------------------------------------------- prestart


def test_the_run_loop_runs_on_the_prestarted_workers(doe, small):
    """The warm-up is only worth it if the run loop's batches go to the processes that warmed up:
    every batch is submitted to the prestarted pool, and the pool is closed when the study ends."""
    import os

    prestart = backends.Prestart(small, 2, "loky")
    warm = prestart.wait()
    assert warm and os.getpid() not in warm
    submitted = []
    submit = prestart.pool.submit

    def spy(fn, *args):
        submitted.append(fn)
        return submit(fn, *args)

    prestart.pool.submit = spy
    layout = StudyLayout(doe.tmp_path / "out")
    done = run_study(small, layout, jobs=2, recordings=False, progress=None, prestart=prestart)
    assert done.executed == 3 and submitted == [worker.execute_batch] * 3     # a reference-solver run a batch
    assert not prestart.usable()                                              # closed
    manifest = store.read_manifest(layout)
    assert manifest["execution"]["workers_start"] == prestart.start == "fresh"


def test_prestarted_workers_leave_ctrl_c_to_the_study(small):
    """A worker's initializer ran before its first call: it ignores SIGINT (the terminal's Ctrl-C
    reaches every process of the command; the study's process stops its workers itself)."""
    import signal

    prestart = backends.Prestart(small, 1, "loky")
    try:
        assert prestart.pool.submit(signal.getsignal, signal.SIGINT).result(timeout=120) == signal.SIG_IGN
    finally:
        prestart.close()
    assert signal.getsignal(signal.SIGINT) != signal.SIG_IGN          # this process keeps its own


def test_prestart_only_for_a_loky_pool(small):
    one = backends.Prestart(small, 1, "loky")
    assert len(one.wait()) == 1 and one.workers == 1        # --jobs 1: one warm worker too
    one.close()
    assert backends.Prestart(small, 2, "inline").wait() == set()
    assert backends.Prestart(small, 2, "dask").wait() == set()


def test_a_finished_study_is_recognised_and_a_warm_up_is_closed(doe, small):
    layout = StudyLayout(doe.tmp_path / "out")
    assert not planning.probably_complete(small, layout)                     # nothing there yet
    prestart = backends.Prestart(small, 2, "loky")
    first = run_study(small, layout, jobs=2, recordings=False, progress=None, prestart=prestart)
    assert first.executed == 3 and not prestart.usable()
    assert planning.probably_complete(small, layout)                         # so the CLI starts no workers
    prestart = backends.Prestart(small, 2, "loky")                           # had it started some anyway
    again = run_study(small, layout, jobs=2, recordings=False, progress=None, prestart=prestart)
    assert again.executed == 0 and again.skipped == 3 and not prestart.usable()
    changed = load_study(doe.write_study(factors={"spool.spring_rate": {"scale": [1, 1.5]}}))
    assert not planning.probably_complete(changed, layout)                   # another study file


def test_the_manifest_lists_the_compiler_versions(doe, small):
    from importlib import metadata

    layout = StudyLayout(doe.tmp_path / "results" / "small")
    run_study(small, layout, jobs=1, backend="inline", recordings=False, progress=None)
    versions = store.read_manifest(layout)["versions"]
    assert versions["numba"] == metadata.version("numba") and versions["llvmlite"] == metadata.version("llvmlite")


def test_on_start_is_called_once_the_study_is_planned_and_before_the_first_run(doe, small):
    layout = StudyLayout(doe.tmp_path / "out")
    seen = []

    def on_start():
        seen.append((layout.manifest.exists(), layout.design_parquet.exists(),
                     len(store.read_index(layout))))

    outcome = run_study(small, layout, backend="inline", recordings=False, progress=None, on_start=on_start)
    assert outcome.executed == len(small.run_cases()) > 0
    assert seen == [(True, True, 0)]
