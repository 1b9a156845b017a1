"""Stopping a study's worker pool leaves no worker running (pipeline.backends._Pool.close), its
workers run one BLAS thread, and the process identities a worker watches its study with
(pipeline.processes)."""
from __future__ import annotations

import os
import subprocess
from concurrent import futures
import sys
import time

from pipeline import backends, processes
from pipeline.threads import ONE_THREAD_ENV


def test_a_process_is_known_by_its_pid_and_start_time():
    me = processes.started(os.getpid())
    assert isinstance(me, int) and me > 0
    assert processes.same(os.getpid(), me)
    assert not processes.same(os.getpid(), me + 1)        # another process that got the pid again
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    since = processes.started(child.pid)
    deadline = time.monotonic() + 30
    while processes.same(child.pid, since) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert not processes.same(child.pid, since)           # exited: a zombie until reaped counts as gone
    assert child.poll() == 0                              # reaped only now


def _pid_then_sleep(folder: str) -> None:
    with open(os.path.join(folder, str(os.getpid())), "w"):
        pass
    time.sleep(60)


def test_closing_the_pool_kills_busy_workers_and_returns_once_they_are_gone(tmp_path):
    """Both workers are in a 60 s call: close() kills them, and when it returns neither runs
    (a worker that ran on could store a run after runs.parquet is rebuilt)."""
    pool = backends._Pool(2, None, "fast", None)
    busy = [pool.submit(_pid_then_sleep, str(tmp_path)) for _ in range(2)]
    deadline = time.monotonic() + 60
    while len(list(tmp_path.iterdir())) < 2:
        assert time.monotonic() < deadline and not any(f.done() for f in busy)
        time.sleep(0.01)
    pids = [int(p.name) for p in tmp_path.iterdir()]
    assert all(processes.running(pid) for pid in pids)
    t0 = time.monotonic()
    pool.close()
    assert time.monotonic() - t0 < 30                      # not the calls' 60 s
    assert not any(processes.running(pid) for pid in pids)
    futures.wait(busy, timeout=30)
    assert all(f.done() for f in busy)
    pool.close()                                          # a second close is a no-op


def test_workers_run_one_blas_thread_whatever_this_process_has(monkeypatch):
    """The pool gives its workers ONE_THREAD_ENV (the study's process keeps the user's own)."""
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "4")
    pool = backends._Pool(1, None, "fast", None)
    try:
        env = {var: pool.submit(os.getenv, var).result(timeout=120) for var in ONE_THREAD_ENV}
    finally:
        pool.close()
    assert env == ONE_THREAD_ENV
    assert os.environ["OPENBLAS_NUM_THREADS"] == "4"


def test_closing_a_pool_at_once_after_its_calls_were_sent_leaves_loky_no_error(monkeypatch):
    """As many calls as the run loop may have in flight (one a worker, and the start call) sent
    to a pool whose workers are still starting, and the pool closed at once (a study stopped on
    its first line): loky's manager thread raises nothing (before, a call still on the pool's
    queue at the shutdown was a KeyError traceback on stderr)."""
    import threading

    errors = []
    monkeypatch.setattr(threading, "excepthook", lambda args: errors.append(args.exc_type))
    for _ in range(3):
        pool = backends._Pool(2, None, "fast", None)
        calls = [pool.submit(time.sleep, 30) for _ in range(pool.workers + 1)]
        pool.close()
        futures.wait(calls, timeout=30)
        assert all(f.done() for f in calls)
    assert errors == []
