"""Interrupted studies resume with nothing lost or corrupted (pipeline/runner.py + store.py).

The reference is the same study run once without interruption, in its own folder: the resumed
runs.parquet and time series must equal it exactly (wall time excepted), because each run is
deterministic and the table is rebuilt from the batch files' records in design order.
"""
from __future__ import annotations

import os
import signal
import time

import pandas as pd
import psutil
import pytest

from pipeline import store

# 8 runs of a four-step speed profile (~0.3 s each): long enough to kill the study mid-way
FACTORS = {"spool.spring_rate": {"scale": [0.8, 0.9, 1, 1.1, 1.2]}, "ring.spring_rate": {"scale": [0.5, 1, 1.5, 2]}}


@pytest.fixture
def orphans():
    """Processes a killed study leaves behind (idle loky workers); stopped after the test."""
    left: list[psutil.Process] = []
    yield left
    for proc in left:
        if proc.is_running():
            proc.kill()


def wait_for_first_result(proc, series_dir, limit_s=60.0) -> None:
    deadline = time.monotonic() + limit_s
    while time.monotonic() < deadline:
        if series_dir.is_dir() and any(series_dir.glob("batch-*.parquet")):
            return
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.01)
    proc.kill()
    raise AssertionError("no run finished in time")


def steps_study(doe):
    return doe.write_study(factors=FACTORS, scenario={"profile": doe.steps, "output_rate_hz": 20})


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory, doe_in):
    """The same 8-run study run once without interruption."""
    doe = doe_in(tmp_path_factory.mktemp("clean"))
    doe.cli("run", steps_study(doe), "--no-rrd", "--jobs", "2", "--out", "clean", rc=0)
    folder = doe.tmp_path / "clean" / "small"
    return doe.comparable(pd.read_parquet(folder / "runs.parquet")), doe.timeseries(folder)


def assert_same_as(folder, uninterrupted, doe):
    table, series = uninterrupted
    pd.testing.assert_frame_equal(doe.comparable(pd.read_parquet(folder / "runs.parquet")), table, check_exact=True)
    pd.testing.assert_frame_equal(doe.timeseries(folder), series, check_exact=True)
    assert not [p for p in folder.rglob(".*") if p.name != ".lock"]         # no temporaries left
    assert store.read_manifest(store.StudyLayout(folder))["complete"]


def resume(doe, path, out):
    resumed = doe.cli("run", path, "--no-rrd", "--jobs", "2", "--out", out, rc=0)
    assert "8 run(s): 8 ok" in resumed.stdout
    skipped = int(resumed.stdout.split(" already done")[0].rsplit(", ", 1)[1].split()[0])
    assert 1 <= skipped < 8                         # it resumed: some runs kept, some run now


def test_kill_9_then_resume_equals_an_uninterrupted_run(doe, orphans, uninterrupted):
    path = steps_study(doe)
    folder = doe.tmp_path / "killed" / "small"
    proc = doe.popen("run", path, "--no-rrd", "--jobs", "2", "--out", "killed")
    wait_for_first_result(proc, folder / "timeseries")
    orphans.extend(psutil.Process(proc.pid).children(recursive=True))
    os.kill(proc.pid, signal.SIGKILL)                     # only the main process, like kill -9
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    resume(doe, path, "killed")
    assert_same_as(folder, uninterrupted, doe)


def test_ctrl_c_then_resume_equals_an_uninterrupted_run(doe, uninterrupted):
    path = steps_study(doe)
    folder = doe.tmp_path / "stopped" / "small"
    proc = doe.popen("run", path, "--no-rrd", "--jobs", "2", "--out", "stopped", new_session=True)
    wait_for_first_result(proc, folder / "timeseries")
    helpers = psutil.Process(proc.pid).children(recursive=True)     # the zygote, the workers, trackers
    os.killpg(proc.pid, signal.SIGINT)                    # Ctrl-C reaches the whole process group
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, out + err
    assert "interrupted" in err and "not run" in out and "Traceback" not in err
    gone, alive = psutil.wait_procs(helpers, timeout=5)
    assert helpers and not alive, alive
    partial = pd.read_parquet(folder / "runs.parquet")     # consistent, just shorter
    assert 1 <= len(partial) < 8 and (partial["status"] == "ok").all()
    assert not store.read_manifest(store.StudyLayout(folder))["complete"]
    resume(doe, path, "stopped")
    assert_same_as(folder, uninterrupted, doe)


def test_kill_9_in_the_middle_of_batch_files_then_resume_equals_an_uninterrupted_run(doe, orphans, doe_in,
                                                                                     tmp_path_factory):
    """48 fast runs on two workers: after a first run each, batches of 6 runs a file, so the kill
    lands inside batches (each worker holds runs it has not written yet); the resumed study redoes
    exactly those."""
    factors = {"spool.spring_rate": {"scale_range": [0.8, 1.2]}, "ring.spring_rate": {"scale_range": [0.5, 2.0]}}
    scenario = {"profile": doe.steps, "output_rate_hz": 20}
    design = {"name": "latin_hypercube", "samples": 48}
    path = doe.write_study(factors=factors, scenario=scenario, design=design, solver="fast")
    clean = doe_in(tmp_path_factory.mktemp("clean48"))
    clean.cli("run", clean.write_study(factors=factors, scenario=scenario, design=design, solver="fast"),
              "--no-rrd", "--jobs", "2", "--out", "clean", rc=0)
    reference = clean.tmp_path / "clean" / "small"
    folder = doe.tmp_path / "killed" / "small"
    proc = doe.popen("run", path, "--no-rrd", "--jobs", "2", "--out", "killed")
    wait_for_first_result(proc, folder / "timeseries")
    orphans.extend(psutil.Process(proc.pid).children(recursive=True))
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    stored = sum(len(store.batches.read_batch_records(p)[1]) for p in (folder / "timeseries").glob("batch-*.parquet"))
    assert 1 <= stored < 48
    resumed = doe.cli("run", path, "--no-rrd", "--jobs", "2", "--out", "killed", rc=0)
    assert f"{48 - stored} run now, {stored} already done" in resumed.stdout
    pd.testing.assert_frame_equal(doe.comparable(pd.read_parquet(folder / "runs.parquet")),
                                  doe.comparable(pd.read_parquet(reference / "runs.parquet")), check_exact=True)
    pd.testing.assert_frame_equal(doe.timeseries(folder), doe.timeseries(reference), check_exact=True)
    pd.testing.assert_frame_equal(store.load_timeseries(folder), store.load_timeseries(reference), check_exact=True)


def test_leftovers_of_a_killed_writer_are_not_trusted(doe):
    path, out = doe.write_study(), doe.tmp_path / "results"
    doe.invoke("run", path, "--no-rrd", "--out", out, rc=0)
    layout = store.StudyLayout(out / "small")
    reference = pd.read_parquet(layout.runs_parquet)
    victim, other = reference["run_id"][1], reference["run_id"][2]
    index = store.read_index(layout)
    # what kill -9 can leave: a temporary; what an OS crash can leave (no fsync): a torn file
    (layout.timeseries_dir / f".{index[victim].path.name}.tmp-1-0badc0de").write_bytes(b"PAR1 half")
    index[victim].path.unlink()
    torn = index[other].path
    torn.write_bytes(torn.read_bytes()[: torn.stat().st_size // 2])
    resumed = doe.invoke("run", path, "--no-rrd", "--out", out, rc=0)
    assert "2 run now, 1 already done" in resumed.stdout
    pd.testing.assert_frame_equal(doe.comparable(pd.read_parquet(layout.runs_parquet)), doe.comparable(reference),
                                  check_exact=True)
    assert not list(layout.timeseries_dir.glob(".*"))


def test_rerun_all_reruns_everything_and_rerun_failed_only_failures(doe):
    path = doe.write_study(factors=None, design={"name": "list", "cases": [
        {"label": "ok", "spool.spring_rate": 4000.0}, {"label": "bad", "geometry.max_eccentricity": 0.0045}]})
    run = ("run", path, "--no-rrd", "--out", doe.tmp_path / "results")
    assert "2 run now" in doe.invoke(*run, rc=1).stdout
    assert "0 run now, 2 already done" in doe.invoke(*run, rc=1).stdout
    assert "1 run now, 1 already done" in doe.invoke(*run, "--rerun-failed", rc=1).stdout
    assert "2 run now, 0 already done" in doe.invoke(*run, "--rerun-all", rc=1).stdout
