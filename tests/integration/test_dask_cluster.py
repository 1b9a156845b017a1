"""A study on a real Dask cluster (issue 16): ``dask scheduler`` and ``dask worker`` processes
started here on 127.0.0.1, each worker in its own temporary working directory (none of them the
results folder), a local S3 endpoint (moto's server mode) for the object-store mode.

The expected results are always an independent loky run of the same study file (the runs are
deterministic and one-threaded): runs.parquet without its wall-time column and the time series
must be equal bit for bit, whoever wrote them and whatever happened to the workers.  Every
process the tests start is stopped by its pid.
"""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from pipeline import store
from pipeline.threads import ONE_THREAD_ENV

pytestmark = pytest.mark.slow   # every test here is over ~20 s (a cluster, a calibration, the thesis study)

distributed = pytest.importorskip("distributed")

# 8 runs of a four-step speed profile (~0.3 s each): long enough to act on a study mid-way
FACTORS = {"spool.spring_rate": {"scale": [0.8, 1.2]}, "ring.spring_rate": {"scale": [0.5, 1, 1.5, 2]}}
S3_ENV = {"AWS_ACCESS_KEY_ID": "testing", "AWS_SECRET_ACCESS_KEY": "testing", "AWS_DEFAULT_REGION": "us-east-1"}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Processes:
    """Processes started by a test or fixture, each stopped by its pid at the end."""

    def __init__(self):
        self.procs: list[subprocess.Popen] = []

    def start(self, args: list[str], cwd: Path, env: dict[str, str]) -> subprocess.Popen:
        cwd.mkdir(parents=True, exist_ok=True)
        proc = subprocess.Popen(args, cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=open(cwd / "log.txt", "w"))
        self.procs.append(proc)
        return proc

    def stop(self) -> None:
        for proc in reversed(self.procs):                      # workers before their scheduler
            if proc.poll() is None:
                os.kill(proc.pid, signal.SIGTERM)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.kill(proc.pid, signal.SIGKILL)
                proc.wait(timeout=10)


class Cluster:
    """``dask scheduler`` + workers on 127.0.0.1; workers run without a nanny, so that the pid
    the test kills is the worker itself."""

    def __init__(self, base: Path, env: dict[str, str]):
        self.base, self.env, self.procs = base, env, Processes()
        self.address = f"tcp://127.0.0.1:{free_port()}"
        self.procs.start([sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port",
                          self.address.rsplit(":", 1)[1], "--dashboard-address", "127.0.0.1:0", "--no-show"],
                         base / "scheduler", env)
        self.workers: list[subprocess.Popen] = []

    def add_worker(self, name: str, *extra: str) -> subprocess.Popen:
        cwd = self.base / f"worker-{name}"                    # its own working dir, not the results folder
        proc = self.procs.start([sys.executable, "-m", "dask", "worker", self.address, "--nthreads", "1",
                                 "--no-nanny", "--host", "127.0.0.1", "--dashboard-address", "127.0.0.1:0",
                                 "--name", name, "--local-directory", str(cwd / "dask"), *extra], cwd, self.env)
        self.workers.append(proc)
        return proc

    def client(self):
        return distributed.Client(self.address, timeout=30, set_as_default=False)

    def wait_for(self, n: int, timeout: float = 60) -> None:
        with self.client() as client:
            client.wait_for_workers(n, timeout=timeout)


def worker_env(extra: dict[str, str] | None = None) -> dict[str, str]:
    env = {**os.environ, **ONE_THREAD_ENV, **(extra or {})}
    env.pop("DISPLAY", None)
    return env


@pytest.fixture(scope="module")
def s3(tmp_path_factory):
    """moto's S3 server on 127.0.0.1 with one bucket; its endpoint for the environment."""
    pytest.importorskip("moto")
    s3fs = pytest.importorskip("s3fs")
    procs = Processes()
    port = free_port()
    env = {**S3_ENV, "AWS_ENDPOINT_URL": f"http://127.0.0.1:{port}"}
    procs.start([sys.executable, "-m", "moto.server", "-H", "127.0.0.1", "-p", str(port)],
                tmp_path_factory.mktemp("moto"), {**os.environ, **env})
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                assert time.monotonic() < deadline, "moto server did not start"
                time.sleep(0.1)
        fs = s3fs.S3FileSystem(endpoint_url=env["AWS_ENDPOINT_URL"], key="testing", secret="testing")
        fs.mkdir("studies")
        yield env
    finally:
        procs.stop()


@pytest.fixture(scope="module")
def cluster(tmp_path_factory, s3):
    """A scheduler and two workers (which also see the S3 endpoint, as workers on other machines would)."""
    c = Cluster(tmp_path_factory.mktemp("cluster"), worker_env(s3))
    try:
        c.add_worker("a")
        c.add_worker("b")
        c.wait_for(2)
        yield c
    finally:
        c.procs.stop()


# eight speed steps (~0.6 s a run): time for a worker to join while the study runs
LONG_STEPS = {"kind": "steps", "times_s": list(range(12)), "speeds_rpm": [1500, 2500] * 6, "duration_s": 12}   # runs long enough for a late worker to start under load


def loky_run(doe, profile=None) -> Path:
    """The same study run by loky: the expected results."""
    doe.cli("run", study_file(doe, profile), "--no-rrd", "--jobs", "2", rc=0)
    return doe.tmp_path / "results" / "small"


@pytest.fixture(scope="module")
def loky(tmp_path_factory, doe_in):
    return loky_run(doe_in(tmp_path_factory.mktemp("loky")))


def study_file(doe, profile=None) -> Path:
    return doe.write_study(factors=FACTORS, design="full_factorial",
                           scenario={"profile": profile or doe.steps, "output_rate_hz": 20})


def assert_same_as_loky(doe, folder: Path, loky: Path) -> None:
    pd.testing.assert_frame_equal(doe.comparable(pd.read_parquet(folder / "runs.parquet")),
                                  doe.comparable(pd.read_parquet(loky / "runs.parquet")), check_exact=True)
    pd.testing.assert_frame_equal(doe.timeseries(folder), doe.timeseries(loky), check_exact=True)


def wait_for_records(proc: subprocess.Popen, folder: Path, n: int, limit_s: float = 60) -> None:
    """Until ``n`` runs are stored in the study folder."""
    deadline = time.monotonic() + limit_s
    while len(store.read_index(store.StudyLayout(folder)) if (folder / "timeseries").is_dir() else ()) < n:
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.02)


def test_results_streamed_to_the_client_equal_loky(doe, cluster, loky):
    path = study_file(doe)
    done = doe.cli("run", path, "--backend", "dask", "--scheduler", cluster.address, "--rrd-per-run", rc=0)
    assert "8 run now" in done.stdout
    folder = doe.tmp_path / "results" / "small"
    assert_same_as_loky(doe, folder, loky)
    # the client wrote everything: the series, one recording per run (made by the workers) and study.rrd
    assert sorted(p.stem for p in (folder / "recordings").glob("*.rrd")) == sorted(pd.read_parquet(folder / "runs.parquet")["run_id"])
    assert (folder / "study.rrd").is_file()
    for worker in ("a", "b"):                                  # nothing of the study in the workers' folders
        assert not [p for p in (cluster.base / f"worker-{worker}").rglob("*") if p.suffix in (".parquet", ".json", ".rrd")]


def test_a_worker_joining_late_and_killed_mid_study_changes_nothing(doe, doe_in, cluster, tmp_path):
    loky = loky_run(doe_in(tmp_path / "loky"), LONG_STEPS)
    path = study_file(doe, LONG_STEPS)
    proc = doe.popen("run", path, "--no-rrd", "--backend", "dask", "--scheduler", cluster.address)
    records = doe.tmp_path / "results" / "small"
    try:
        wait_for_records(proc, records, 1)
        late = cluster.add_worker("late")                     # joins while the study runs
        with cluster.client() as client:
            deadline = time.monotonic() + 60
            while True:                                       # until it holds a run, then kill -9 it
                busy = [addr for addr, info in client.scheduler_info(n_workers=-1)["workers"].items()
                        if info.get("name") == "late" and client.processing([addr]).get(addr)]
                if busy:
                    break
                assert proc.poll() is None and time.monotonic() < deadline, "the late worker never got a run"
                time.sleep(0.02)
        stored_before_kill = len(doe.stored_runs(records))
        os.kill(late.pid, signal.SIGKILL)
        late.wait(timeout=10)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
    assert proc.returncode == 0, out + err
    assert stored_before_kill < 8                             # it was killed half-way, not at the end
    assert "8 run(s): 8 ok, 0 failed; 8 run now, 0 already done" in out   # every run once
    assert len(doe.stored_runs(records)) == 8
    assert_same_as_loky(doe, doe.tmp_path / "results" / "small", loky)


def test_a_client_killed_mid_study_resumes_like_loky(doe, cluster, loky):
    path = study_file(doe)
    args = ("run", path, "--no-rrd", "--backend", "dask", "--scheduler", cluster.address)
    proc = doe.popen(*args)
    records = doe.tmp_path / "results" / "small"
    try:
        wait_for_records(proc, records, 2)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=10)
    kept = len(doe.stored_runs(records))
    assert 2 <= kept < 8
    again = doe.cli(*args, rc=0)
    assert f"{8 - kept} run now, {kept} already done" in again.stdout
    assert_same_as_loky(doe, doe.tmp_path / "results" / "small", loky)


def test_workers_write_a_shared_folder_given_as_file_url(doe, cluster, loky):
    path = study_file(doe)
    shared = doe.tmp_path / "shared"
    done = doe.cli("run", path, "--no-rrd", "--backend", "dask", "--scheduler", cluster.address,
                   "--out", shared.as_uri(), rc=0)
    assert "8 run now" in done.stdout
    assert_same_as_loky(doe, shared / "small", loky)
    manifest = pd.read_json(shared / "small" / "manifest.json", typ="series")
    assert manifest["execution"]["workers_write"] is True and manifest["execution"]["scheduler"] == cluster.address


def test_workers_write_an_object_store(doe, cluster, loky, s3, monkeypatch):
    path = study_file(doe)
    for key, value in s3.items():
        monkeypatch.setenv(key, value)
    url = "s3://studies/doe"
    done = doe.cli("run", path, "--backend", "dask", "--scheduler", cluster.address, "--out", url, rc=0)
    assert "8 run now" in done.stdout and "s3://studies/doe/small" in done.stdout
    runs = pd.read_parquet(f"{url}/small/runs.parquet")           # pandas over s3fs, the endpoint from the env
    pd.testing.assert_frame_equal(doe.comparable(runs), doe.comparable(pd.read_parquet(loky / "runs.parquet")),
                                  check_exact=True)
    series = pd.read_parquet(f"{url}/small/timeseries").sort_values(["run_id", "time_s"], kind="stable")
    pd.testing.assert_frame_equal(series.reset_index(drop=True), doe.timeseries(loky), check_exact=True)
    # a narrower design: nothing runs (resumed from the store's records), the other runs move to archive/
    fewer = ("--set", "factors={spool.spring_rate: {scale: [0.8]}, ring.spring_rate: {scale: [0.5, 1, 1.5, 2]}}")
    again = doe.cli("run", path, *fewer, "--backend", "dask", "--scheduler", cluster.address, "--out", url, rc=0)
    assert "0 run now, 4 already done" in again.stdout and "4 run(s) no longer in the design moved" in again.stdout
    kept = set(pd.read_parquet(f"{url}/small/runs.parquet")["run_id"])
    assert set(pd.read_parquet(f"{url}/small/timeseries")["run_id"]) == kept and len(kept) == 4
    back = doe.cli("run", path, "--backend", "dask", "--scheduler", cluster.address, "--out", url, rc=0)
    assert "0 run now, 8 already done" in back.stdout and "4 run(s) of this design taken back" in back.stdout
    pd.testing.assert_frame_equal(doe.comparable(pd.read_parquet(f"{url}/small/runs.parquet")),
                                  doe.comparable(pd.read_parquet(loky / "runs.parquet")), check_exact=True)


def test_a_worker_of_another_model_version_is_refused(doe, tmp_path):
    """A worker whose installed model differs (simulated by a preload that changes its version)."""
    preload = tmp_path / "other_model.py"
    preload.write_text("import model\nmodel.MODEL_VERSION = '0.0.0-other'\n")
    c = Cluster(tmp_path / "cluster", worker_env())
    try:
        c.add_worker("other", "--preload", str(preload))
        c.wait_for(1)
        done = doe.cli("run", study_file(doe), "--no-rrd", "--backend", "dask", "--scheduler", c.address, rc=3)
    finally:
        c.procs.stop()
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert lines == [lines[-1]] and "model 0.0.0-other" in lines[-1] and "allowed: workers with the same" in lines[-1], done.stderr
    assert not doe.stored_runs(doe.tmp_path / "results" / "small")


@pytest.mark.parametrize("args, message", [
    (("--scheduler", "tcp://127.0.0.1:8786"), "allowed only with --backend dask"),
    (("--backend", "dask", "--scheduler", "127.0.0.1:8786"), "allowed: a scheduler address"),
    (("--out", "s3://bucket/prefix"), "allowed: --backend dask, or a folder path"),
    (("--backend", "dask", "--out", "file://host/x"), "allowed: file:///absolute/path"),
    (("--backend", "dask", "--out", "s3:///prefix"), "names no bucket; allowed: s3://bucket/prefix"),
])
def test_bad_cluster_options_exit_2(doe, args, message, monkeypatch):
    monkeypatch.chdir(doe.tmp_path)
    done = doe.invoke("run", study_file(doe), *args, rc=2)
    assert message in done.output and not (doe.tmp_path / "results").exists()


def test_versions_are_checked_on_the_worker_too():
    """A worker that joins after the study's check refuses each run itself (pipeline.worker.check_versions)."""
    from pipeline.worker import VersionMismatch, check_versions, installed_versions

    check_versions(installed_versions())                        # the same versions: runs
    other = tuple((k, v + "-other") if k == "model" else (k, v) for k, v in installed_versions())
    with pytest.raises(VersionMismatch, match=r"runs model .* \(the study's process has .*-other\)"):
        check_versions(other)


def test_a_scheduler_that_does_not_answer_exits_3(doe, monkeypatch):
    from pipeline import cluster

    monkeypatch.setattr(cluster, "CONNECT_TIMEOUT_S", 1.0)
    monkeypatch.chdir(doe.tmp_path)
    address = f"tcp://127.0.0.1:{free_port()}"                  # nothing listens there
    done = doe.invoke("run", study_file(doe), "--no-rrd", "--backend", "dask", "--scheduler", address, rc=3)
    assert f"--scheduler {address}: cannot connect" in done.output


def test_the_client_keeps_a_bounded_number_of_runs_in_flight():
    """However many runs, at most max(4, 2 x the cluster's threads) are running and one more is
    being handed over (pipeline.cluster._stream): the memory of the study's process does not grow with them."""
    from types import SimpleNamespace

    from pipeline import cluster

    with distributed.Client(processes=False, n_workers=1, threads_per_worker=2, dashboard_address=None,
                            set_as_default=False) as client:
        submitted, consumed, peak = [0], 0, 0
        real_submit = client.submit

        def counting_submit(*args, **kwargs):
            submitted[0] += 1
            return real_submit(*args, **kwargs)

        client.submit = counting_submit
        tasks = [SimpleNamespace(run_case=SimpleNamespace(run_id=f"{i:016x}")) for i in range(60)]
        results = []
        for result in cluster._stream(client, lambda b: b[0].run_case.run_id, [(t,) for t in tasks]):
            peak = max(peak, submitted[0] - consumed)
            consumed += 1
            results.append(result)
    assert sorted(results) == sorted(t.run_case.run_id for t in tasks)      # every task once
    # in flight: the limit, plus the one result being handed to the caller
    assert peak == max(cluster._MIN_IN_FLIGHT, 2 * 2) + 1 and submitted[0] == 60
