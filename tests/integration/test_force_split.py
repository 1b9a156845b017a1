"""``run --force`` and ``run --rerun-all`` mean one thing each (pipeline/cli.py, runner.py, cluster.py).

``--force``: another study file of the same name may write into the folder; the runs both files
share (the same run ids) are kept as stored, not computed again.  ``--rerun-all``: every run is
computed again; a new result replaces the stored one, and an interrupted rerun loses nothing.

What is "kept" is read from the batch files' footers: each stored copy of a run carries the time
it was written (``written_ns``), so a run computed again has a later one, a kept run the same.
"""
from __future__ import annotations

import inspect
import os
import signal
import time

import pandas as pd
import psutil

from pipeline import batches, store
from pipeline.cli import run as run_command
from pipeline.runner import run_checked, run_study, run_study_objectstore

# 8 runs of a four-step speed profile (~0.3 s each, reference solver: one batch file a run)
FACTORS = {"spool.spring_rate": {"scale": [0.8, 0.9, 1, 1.1, 1.2]}, "ring.spring_rate": {"scale": [0.5, 1, 1.5, 2]}}


def copies(folder) -> dict[str, list[int]]:
    """run id -> the written_ns of each stored copy of it (in the study, not its archive)."""
    out: dict[str, list[int]] = {}
    for path in sorted((folder / "timeseries").glob("batch-*.parquet")):
        written, records = batches.read_batch_records(path)
        for r in records:
            out.setdefault(r["run_id"], []).append(written)
    return out


def newest(folder) -> dict[str, int]:
    return {run_id: max(w) for run_id, w in copies(folder).items()}


def counts(stdout: str) -> tuple[int, int]:
    """(run now, already done) of run's summary line."""
    head = stdout.split(" already done")[0]
    now = int(head.split(" run now")[0].rsplit("; ", 1)[1])
    return now, int(head.rsplit(", ", 1)[1])


def test_force_lets_another_file_in_and_keeps_the_runs_both_share(doe, monkeypatch):
    monkeypatch.chdir(doe.tmp_path)
    first = doe.write_study(factors={"spool.spring_rate": {"scale": [0.75, 1, 1.25]}})
    doe.invoke("run", first, "--no-rrd", rc=0)
    folder = doe.tmp_path / "results" / "small"
    before = newest(folder)
    # another file, same name: the same three runs and one more level (a fourth run)
    other = doe.write_study("other.yaml", factors={"spool.spring_rate": {"scale": [0.75, 1, 1.25, 1.5]}})
    assert "--force" in doe.invoke("run", other, "--no-rrd", rc=2).output
    done = doe.invoke("run", other, "--no-rrd", "--force", rc=0).output
    assert counts(done) == (1, 3)                               # only the new run computed
    after = newest(folder)
    assert len(after) == 4 and set(before) < set(after)
    assert {r: after[r] for r in before} == before              # the shared runs' stored copies untouched
    assert all(len(w) == 1 for w in copies(folder).values())
    assert store.read_manifest(store.StudyLayout(folder))["study"]["source"] == str(other.resolve())


def test_force_alone_on_the_same_file_recomputes_nothing(doe, monkeypatch):
    monkeypatch.chdir(doe.tmp_path)
    path = doe.write_study()
    doe.invoke("run", path, "--no-rrd", rc=0)
    folder = doe.tmp_path / "results" / "small"
    before = newest(folder)
    assert counts(doe.invoke("run", path, "--no-rrd", "--force", rc=0).output) == (0, 3)
    assert newest(folder) == before


def test_rerun_all_replaces_every_run_once(doe, monkeypatch):
    monkeypatch.chdir(doe.tmp_path)
    path = doe.write_study()
    doe.invoke("run", path, "--no-rrd", rc=0)
    folder = doe.tmp_path / "results" / "small"
    table = doe.comparable(pd.read_parquet(folder / "runs.parquet"))
    before = newest(folder)
    assert counts(doe.invoke("run", path, "--no-rrd", "--rerun-all", rc=0).output) == (3, 0)
    stored = copies(folder)
    assert set(stored) == set(before) and all(len(w) == 1 for w in stored.values())   # replaced, not added
    assert all(stored[r][0] > before[r] for r in before)
    # the runs are deterministic: the same table again
    pd.testing.assert_frame_equal(doe.comparable(pd.read_parquet(folder / "runs.parquet")), table, check_exact=True)


def test_an_interrupted_rerun_all_loses_no_finished_run(doe):
    path = doe.write_study(factors=FACTORS, scenario={"profile": doe.steps, "output_rate_hz": 20})
    doe.cli("run", path, "--no-rrd", "--jobs", "2", "--out", "r", rc=0)
    folder = doe.tmp_path / "r" / "small"
    before = newest(folder)
    assert len(before) == 8
    proc = doe.popen("run", path, "--no-rrd", "--jobs", "1", "--rerun-all", "--out", "r", new_session=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:          # until the first run computed again is stored
        if any(newest(folder).get(r, 0) > w for r, w in before.items()):
            break
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.01)
    helpers = psutil.Process(proc.pid).children(recursive=True)
    os.killpg(proc.pid, signal.SIGINT)          # Ctrl-C
    out, err = proc.communicate(timeout=60)
    for helper in helpers:
        if helper.is_running():
            helper.kill()
    assert proc.returncode == 130, out + err
    after = newest(folder)
    assert set(after) == set(before)                             # every run still stored
    redone = [r for r in before if after[r] > before[r]]
    assert 1 <= len(redone) < 8                                  # it was interrupted mid-way
    table = pd.read_parquet(folder / "runs.parquet")
    assert len(table) == 8 and (table["status"] == "ok").all()
    assert all(len(w) == 1 for w in copies(folder).values())     # each redone run replaced its old copy
    resumed = doe.cli("run", path, "--no-rrd", "--out", "r", rc=0)
    assert counts(resumed.stdout) == (0, 8)                      # nothing left to redo


def test_every_entry_point_takes_both_flags():
    """The CLI hands both to the local runner and to the Dask object-store path alike."""
    for fn in (run_command, run_study, run_checked, run_study_objectstore):
        params = inspect.signature(fn).parameters
        assert "force" in params and "rerun_all" in params, fn.__name__


def test_help_says_what_each_flag_does(doe):
    text = " ".join(doe.invoke("run", "--help", rc=0).output.split())
    assert "--rerun-all" in text and "Compute every run again" in text
    assert "Let another study file" in text
    force_help = text.split("--force", 1)[1].split("--rerun-all", 1)[0]
    assert "again" not in force_help.replace("not run again", "")
