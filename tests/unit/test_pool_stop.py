"""Stopping a study's worker pool leaves no worker running (pipeline.backends._stop), and the
process identities it relies on (pipeline.processes)."""
from __future__ import annotations

import os
import subprocess
from concurrent import futures
import sys
import time

from pipeline import backends, processes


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


def test_stop_kills_the_workers_a_broken_pool_took_off_its_table_before_killing_them():
    """loky fails a broken pool's calls first and only then takes each worker off its table and
    kills it; the study's process stops the pool as soon as a call fails.  Here a worker is off
    the table and alive (as in that window): _stop still kills it and waits until it is gone."""
    executor, _, _ = backends._pool(2, best=False)
    busy = [executor.submit(time.sleep, 60) for _ in range(2)]
    pids = list(executor._processes)
    assert len(pids) == 2 and all(processes.running(pid) for pid in pids)
    executor._processes.pop(pids[0])                      # what loky's kill_workers does first
    backends._stop(executor)
    assert not any(processes.running(pid) for pid in pids)
    # the calls are failed by loky's manager thread once it sees its workers gone: soon after,
    # not necessarily by the time _stop returns (a loaded machine, CI with two test processes)
    futures.wait(busy, timeout=30)
    assert all(f.done() for f in busy)
