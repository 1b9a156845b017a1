"""Where the runs execute on this machine: a loky process pool of the study's own (:class:`Prestart`,
started before the study is expanded; its workers warm up the solver in their initializer), or
this process (:data:`BACKENDS`, chosen by :func:`outcomes`); a Dask cluster is
:mod:`pipeline.cluster`, chosen by :func:`pipeline.execution.outcomes`.

Only public APIs: loky's ``ProcessPoolExecutor(initializer=..., env=...)``, its ``submit`` and
``shutdown(kill_workers=True)``, and the futures' states.  A worker that dies (killed from outside)
breaks the pool: the runs' futures raise loky's ``TerminatedWorkerError`` (a
:class:`concurrent.futures.process.BrokenProcessPool`), which ``vdop-doe`` reports in one line.
"""
from __future__ import annotations

import os
import signal
import time
from concurrent.futures import FIRST_COMPLETED, Future, wait
from typing import Any, Iterator

from model.precompile import warm_run

from .planning import MAX_BATCH, batched
from .study import Study
from .threads import ONE_THREAD_ENV
from .worker import RunOutcome, RunTask, execute_batch, watch_owner

__all__ = ["BACKENDS", "Prestart", "outcomes", "batched", "workers_start", "MAX_BATCH"]


def _loky(tasks: list[RunTask], jobs: int) -> Iterator[RunOutcome]:
    """A pool of its own (fresh one-thread workers, no warm-up), stopped at the end."""
    workers = jobs if jobs > 0 else (os.cpu_count() or 1)
    pool = _Pool(workers, None, tasks[0].solver, tasks[0].owner_pid)
    return _on_pool(pool, tasks, jobs)


def _on_pool(pool: "_Pool", tasks: list[RunTask], jobs: int) -> Iterator[RunOutcome]:
    """The batches on ``pool``, in completion order.  At most one batch a worker is handed out at a
    time (the next one when a batch comes back): every call sent to the pool is then taken by loky's
    manager thread at once (:meth:`_Pool.close`).  Whatever ends the loop (its end, an error,
    Ctrl-C) closes the pool, which kills its workers, so that none stores a run after the study's
    process has rebuilt runs.parquet."""
    todo = iter(batched(tasks, jobs))
    limit = max(1, min(jobs if jobs > 0 else pool.workers, pool.workers))
    try:
        running: set[Future] = set()
        for batch in todo:
            running.add(pool.submit(execute_batch, batch))
            if len(running) >= limit:
                break
        while running:
            done, running = wait(running, return_when=FIRST_COMPLETED)
            for future in done:
                results = future.result()
                batch = next(todo, None)
                if batch is not None:
                    running.add(pool.submit(execute_batch, batch))
                yield from results
    finally:
        pool.close()


def _inline(tasks: list[RunTask], jobs: int) -> Iterator[RunOutcome]:
    """In this process, one batch after another (debugging; BLAS threads as this process has them)."""
    for b in batched(tasks, 1):
        yield from execute_batch(b)


BACKENDS = {"loky": _loky, "inline": _inline}


def _init_worker(pump: Any, solver: str, owner_pid: int | None) -> None:
    """What a worker does before its first call: it watches the study's process from now on
    (:func:`watch_owner`), leaves Ctrl-C to it (the terminal sends SIGINT to every process of the
    command; the study's process stops its workers itself), and, given a ``pump``, loads the
    solver's compiled code by a 50 ms constant-speed run of it (:func:`warm_run`; its result is
    thrown away, and a failure here only means that the first real run pays the loading)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    watch_owner(owner_pid)
    if pump is None:
        return
    try:
        warm_run(pump, solver)
    except Exception:   # noqa: BLE001 - the real runs report whatever this was
        pass


STOP_WAIT_S = 10.0      # _Pool.close waits this long at most for loky to take the calls sent


class _Pool:
    """A loky process pool of ``workers`` fresh interpreters with one BLAS/OpenMP thread
    (:data:`pipeline.threads.ONE_THREAD_ENV`: results do not depend on the machine), each set up
    by :func:`_init_worker`; and the calls sent to it."""

    def __init__(self, workers: int, pump: Any, solver: str, owner_pid: int | None):
        from joblib.externals.loky import ProcessPoolExecutor   # joblib's copy of loky: loaded on use

        self.workers = workers
        self.executor = ProcessPoolExecutor(max_workers=workers, env=ONE_THREAD_ENV, initializer=_init_worker,
                                            initargs=(pump, solver, owner_pid))
        self.calls: list[Future] = []
        self.closed = False

    def submit(self, fn: Any, *args: Any) -> Future:
        future = self.executor.submit(fn, *args)
        self.calls = [f for f in self.calls if not f.done()] + [future]
        return future

    def close(self) -> None:
        """Kill the workers, whatever they do, and return once they are gone (loky's
        ``shutdown(wait=True, kill_workers=True)`` kills and joins them): none of them writes
        anything after this (a run it was storing is lost whole: the writes are atomic).

        First every call sent is let reach loky's manager thread (its future turns running):
        one still on the pool's queue at the shutdown would be looked up by that thread after the
        shutdown dropped it (a KeyError traceback on stderr, loky 3.4).  With at most one call a
        worker in flight (:func:`_on_pool`) the pool's call queue has room for all of them, so
        this is a matter of milliseconds."""
        if self.closed:
            return
        self.closed = True
        deadline = time.monotonic() + STOP_WAIT_S
        while (any(not (f.running() or f.done()) for f in self.calls) and time.monotonic() < deadline):
            time.sleep(0.001)
        self.executor.shutdown(wait=True, kill_workers=True)


class Prestart:
    """The study's worker pool, started while this process still expands and plans the study;
    the run loop then uses the same workers (:func:`outcomes` with ``prestart``).

    A worker takes a while to start (importing pandas, pyarrow, numba and the pipeline, then
    loading the compiled solver: docs/performance.md), about as long as the study's expansion
    takes, so it is started first: one call sent to a loky pool starts all its workers, and each
    warms up in its initializer (:func:`_init_worker`) before it takes a run.  Nothing starts for
    backends other than loky.  ``start`` says how the workers were started: "fresh" (fresh
    interpreters), or None (none started).
    """

    def __init__(self, study: Study, jobs: int, backend: str):
        self.pool: _Pool | None = None
        self.start: str | None = None
        self._started: Future | None = None
        if backend != "loky":
            return
        workers = jobs if jobs > 0 else (os.cpu_count() or 1)
        self.pool = _Pool(workers, study.pump, study.solver, os.getpid())
        self.start = "fresh"
        self._started = self.pool.submit(os.getpid)   # loky starts every worker of a pool on its first call

    @property
    def executor(self) -> Any:
        """The loky executor (None for other backends)."""
        return None if self.pool is None else self.pool.executor

    @property
    def workers(self) -> int:
        return 0 if self.pool is None else self.pool.workers

    def wait(self) -> set[int]:
        """Until the first worker is warm; the process id of the worker that ran the start call (a
        set: empty where none did -- a worker that died, say: :func:`outcomes` then fails)."""
        if self._started is None:
            return set()
        try:
            return {self._started.result()}
        except Exception:   # noqa: BLE001 - see above
            return set()

    def usable(self) -> bool:
        """Whether the pool can still take runs (its start call did not fail, not closed)."""
        if self.pool is None or self.pool.closed:
            return False
        return not (self._started.done() and self._started.exception() is not None)

    def close(self) -> None:
        """Stop the workers now, whatever they do (the study is over, or interrupted)."""
        if self.pool is not None:
            self.pool.close()


def _prestarted(backend: str, prestart: Prestart | None) -> bool:
    """Whether :func:`outcomes` runs on the prestarted pool."""
    return backend == "loky" and prestart is not None and prestart.usable()


def workers_start(backend: str, prestart: Prestart | None) -> str | None:
    """How the workers of a study on ``backend`` start: "fresh" for loky (the manifest's
    ``execution.workers_start``), None for the other backends."""
    return "fresh" if backend == "loky" else None


def outcomes(tasks: list[RunTask], jobs: int, backend: str, prestart: Prestart | None = None) -> Iterator[RunOutcome]:
    """The outcomes of ``tasks`` on ``backend`` (a key of :data:`BACKENDS`), in completion order;
    "loky" on the workers of ``prestart`` while its pool is usable (it is closed at the end)."""
    if backend not in BACKENDS:
        raise ValueError(f"backend: got {backend!r}; allowed: {', '.join(BACKENDS)}")
    if not tasks:
        return iter(())
    if _prestarted(backend, prestart):
        return _on_pool(prestart.pool, tasks, jobs)
    return BACKENDS[backend](tasks, jobs)
