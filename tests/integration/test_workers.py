"""Workers die with their study (issue 12): after kill -9 or SIGTERM of the main process no
worker goes on writing records, and none is left running; SIGTERM is handled like Ctrl-C (the
summary, runs.parquet rebuilt from the records, exit 143).  --jobs above the number of runs
starts no idle worker.  Every process a test starts is stopped by its pid.
"""
from __future__ import annotations

import json
import shutil
import signal
import time

import pandas as pd
import psutil
import pytest

from pipeline import backends, runner
from pipeline.threads import ONE_THREAD_ENV

# 8 runs of a four-step speed profile (~0.3 s each): long enough to stop the study mid-way
FACTORS = {"spool.spring_rate": {"scale": [0.8, 0.9, 1, 1.1, 1.2]}, "ring.spring_rate": {"scale": [0.5, 1, 1.5, 2]}}


@pytest.fixture
def started():
    """Processes a test starts (and their children): killed by pid after the test."""
    procs: list[psutil.Process] = []
    yield procs
    for proc in procs:
        try:
            proc.kill()
        except psutil.NoSuchProcess:
            pass


def start_study(doe, started):
    path = doe.write_study(factors=FACTORS, scenario={"profile": doe.steps, "output_rate_hz": 20})
    proc = doe.popen("run", path, "--no-rrd", "--jobs", "2")
    main = psutil.Process(proc.pid)
    started.append(main)
    records = doe.tmp_path / "results" / "small"
    deadline = time.monotonic() + 60
    while not doe.stored_runs(records):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.01)
    workers = main.children(recursive=True)               # and loky's resource tracker
    started.extend(workers)
    assert workers                                         # the runs are in worker processes
    assert json.loads((records / "manifest.json").read_text())["execution"]["workers_start"] == "fresh"
    return proc, workers, records


def test_after_kill_9_no_worker_writes_a_record(doe, started):
    proc, workers, records = start_study(doe, started)
    proc.kill()
    proc.wait(timeout=10)
    before = doe.stored_runs(records)                     # the main process is gone now
    for _ in range(30):                                    # 3 s: a worker still running would finish a run
        time.sleep(0.1)
        assert doe.stored_runs(records) == before
    gone, alive = psutil.wait_procs(workers, timeout=3)
    assert not alive, alive
    assert len(before) < 8                                 # it was stopped mid-way, not at the end
    proc.communicate(timeout=10)                           # no worker holds its pipes either


def test_sigterm_is_handled_like_ctrl_c(doe, started):
    proc, workers, records = start_study(doe, started)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 143, stdout + stderr
    assert "terminated: finished runs are saved" in stderr and "Traceback" not in stderr
    table = pd.read_parquet(doe.tmp_path / "results" / "small" / "runs.parquet")
    done = doe.stored_runs(records)
    assert set(table["run_id"]) == done and f"small: 8 run(s): {len(done)} ok" in stdout
    gone, alive = psutil.wait_procs(workers, timeout=5)
    assert not alive, alive
    resumed = doe.cli("run", doe.tmp_path / "study.yaml", "--no-rrd", "--jobs", "2", rc=0)
    assert f"{8 - len(done)} run now, {len(done)} already done" in resumed.stdout


def test_jobs_above_the_number_of_runs_starts_no_idle_worker(doe, monkeypatch):
    monkeypatch.chdir(doe.tmp_path)
    asked = {}

    def inline(tasks, jobs):
        asked["run loop"] = jobs
        return backends._inline(tasks, jobs)

    class Spy(backends.Prestart):
        def __init__(self, study, jobs, backend):
            asked["prestart"] = jobs
            super().__init__(study, jobs, "inline")          # starts nothing

    monkeypatch.setitem(backends.BACKENDS, "loky", inline)
    monkeypatch.setattr(runner, "Prestart", Spy)
    doe.invoke("run", doe.write_study(), "--no-rrd", "--jobs", "8", rc=0)     # 3 runs
    assert asked == {"prestart": 3, "run loop": 3}


def test_workers_store_the_same_runs_whatever_the_study_process_blas_threads(doe):
    """The workers run one BLAS/OpenMP thread whatever the command's own environment says (the
    pool passes it to them): a user's OPENBLAS_NUM_THREADS=4 changes no stored bit, and the
    command's process itself keeps the user's setting (nothing is set on import)."""
    import subprocess
    import sys

    path = doe.write_study(factors={"spool.spring_rate": {"scale": [0.8, 1, 1.2]},
                                    "ring.spring_rate": {"scale": [0.5, 2]}}, solver="fast")
    env = {k: v for k, v in doe.cli_env().items() if k not in ONE_THREAD_ENV}
    folders = {}
    for name, extra in (("default", {}), ("threads", {"OPENBLAS_NUM_THREADS": "4"})):
        done = subprocess.run([sys.executable, "-m", "pipeline.cli", "run", str(path), "--no-rrd", "--jobs", "2",
                               "--out", name], cwd=doe.tmp_path, env={**env, **extra}, capture_output=True,
                              text=True, timeout=300)
        assert done.returncode == 0, done.stdout + done.stderr
        assert done.stderr.count("Traceback") == 0, done.stderr
        folders[name] = doe.tmp_path / name / "small"
        manifest = json.loads((folders[name] / "manifest.json").read_text())
        assert manifest["execution"]["workers_start"] == "fresh", name
    pd.testing.assert_frame_equal(doe.comparable(pd.read_parquet(folders["threads"] / "runs.parquet")),
                                  doe.comparable(pd.read_parquet(folders["default"] / "runs.parquet")),
                                  check_exact=True)
    pd.testing.assert_frame_equal(doe.timeseries(folders["threads"]), doe.timeseries(folders["default"]),
                                  check_exact=True)


def test_a_killed_worker_ends_the_study_with_exit_3_and_it_resumes(doe, started):
    """A worker process killed from outside (the out-of-memory killer, say) is an environment
    problem, not a bug: one line, exit 3, runs.parquet rebuilt from the runs stored, no process
    left; the same command then finishes the study."""
    for victim in (0, 1):
        out = doe.tmp_path / "results" / "small"
        if out.exists():
            shutil.rmtree(out)
        proc, helpers, records = start_study(doe, started)
        workers = [p for p in helpers if p.ppid() == proc.pid and "resource_tracker" not in " ".join(p.cmdline())]
        assert len(workers) == 2, [p.cmdline() for p in helpers]
        workers[victim].kill()
        stdout, stderr = proc.communicate(timeout=60)
        assert proc.returncode == 3, stdout + stderr
        assert "a worker process ended unexpectedly" in stderr and "Traceback" not in stderr, stderr
        assert len([line for line in stderr.splitlines() if not line.startswith("small: ")]) == 1, stderr
        table = pd.read_parquet(records / "runs.parquet")
        assert set(table["run_id"]) == doe.stored_runs(records)
        gone, alive = psutil.wait_procs(helpers, timeout=5)
        assert not alive, alive
        resumed = doe.cli("run", doe.tmp_path / "study.yaml", "--no-rrd", "--jobs", "2", rc=0)
        assert "small: 8 run(s): 8 ok" in resumed.stdout
