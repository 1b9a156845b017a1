"""Interrupted studies resume with nothing lost or corrupted (pipeline/runner.py + store.py).

The reference is the same study run once without interruption, in its own folder: the resumed
runs.parquet and time series must equal it exactly (wall time excepted), because each run is
deterministic and the table is rebuilt from per-run records in design order.
"""
from __future__ import annotations

import os
import signal
import time

import pandas as pd

from pipeline import store

# 8 runs of a four-step speed profile (~0.3 s each): long enough to kill the study mid-way
FACTORS = {"spool.spring_rate": {"scale": [0.8, 0.9, 1, 1.1, 1.2]}, "ring.spring_rate": {"scale": [0.5, 1, 1.5, 2]}}


def kill_after_first_result(proc, records_dir, limit_s=60.0) -> int:
    """SIGKILL ``proc`` as soon as one run record exists; returns how many records there were."""
    deadline = time.monotonic() + limit_s
    while time.monotonic() < deadline:
        done = [p for p in records_dir.glob("*.json")] if records_dir.is_dir() else []
        if done:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
            return len(done)
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.01)
    proc.kill()
    raise AssertionError("no run finished in time")


def test_kill_9_then_resume_equals_an_uninterrupted_run(doe):
    path = doe.write_study(factors=FACTORS, scenario={"profile": doe.steps, "output_rate_hz": 20})
    folder = doe.tmp_path / "killed" / "small"
    proc = doe.popen("run", path, "--no-rrd", "--jobs", "2", "--out", "killed")
    kill_after_first_result(proc, folder / "records")
    assert proc.returncode == -signal.SIGKILL
    stored_before = len(list((folder / "records").glob("*.json")))
    assert 1 <= stored_before < 8                      # killed mid-study

    resumed = doe.cli("run", path, "--no-rrd", "--jobs", "2", "--out", "killed", rc=0)
    assert "8 run(s): 8 ok" in resumed.stdout
    skipped = int(resumed.stdout.split(" already done")[0].rsplit(", ", 1)[1].split()[0])
    assert skipped >= 1 and "run now" in resumed.stdout
    doe.cli("run", path, "--no-rrd", "--jobs", "2", "--out", "clean", rc=0)

    clean = doe.tmp_path / "clean" / "small"
    pd.testing.assert_frame_equal(doe.comparable(pd.read_parquet(folder / "runs.parquet")),
                                  doe.comparable(pd.read_parquet(clean / "runs.parquet")), check_exact=True)
    pd.testing.assert_frame_equal(doe.timeseries(folder), doe.timeseries(clean), check_exact=True)
    assert not [p for p in folder.rglob(".*") if p.name != ".lock"]         # no temporaries left
    assert store.read_manifest(store.StudyLayout(folder))["complete"]


def test_leftovers_of_a_killed_writer_are_not_trusted(doe):
    path = doe.write_study()
    doe.cli("run", path, "--no-rrd", rc=0)
    layout = store.StudyLayout(doe.tmp_path / "results" / "small")
    reference = pd.read_parquet(layout.runs_parquet)
    victim, other = reference["run_id"][1], reference["run_id"][2]
    # what kill -9 can leave: a temporary, a series without its record, a record without its series
    (layout.timeseries_dir / f".{victim}.parquet.tmp-1-0badc0de").write_bytes(b"PAR1 half")
    layout.record_path(victim).unlink()
    layout.timeseries_path(other).unlink()
    resumed = doe.cli("run", path, "--no-rrd", rc=0)
    assert "2 run now, 1 already done" in resumed.stdout
    pd.testing.assert_frame_equal(doe.comparable(pd.read_parquet(layout.runs_parquet)), doe.comparable(reference),
                                  check_exact=True)
    assert not list(layout.timeseries_dir.glob(".*"))


def test_force_reruns_everything_and_rerun_failed_only_failures(doe):
    path = doe.write_study(factors=None, design={"name": "list", "cases": [
        {"label": "ok", "spool.spring_rate": 4000.0}, {"label": "bad", "geometry.max_eccentricity": 0.0045}]})
    assert "2 run now" in doe.cli("run", path, "--no-rrd", rc=1).stdout
    assert "0 run now, 2 already done" in doe.cli("run", path, "--no-rrd", rc=1).stdout
    assert "1 run now, 1 already done" in doe.cli("run", path, "--no-rrd", "--rerun-failed", rc=1).stdout
    assert "2 run now, 0 already done" in doe.cli("run", path, "--no-rrd", "--force", rc=1).stdout
