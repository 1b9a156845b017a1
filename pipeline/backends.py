"""Where the runs execute: a loky process pool, a one-worker loky pool, a local Dask cluster or
this process (:data:`BACKENDS`, chosen by :func:`outcomes`), and the study's own worker pool,
started and warmed up early (:class:`Prestart`), its workers forked from the study's process
where that is safe (:func:`fork_safe`).
"""
from __future__ import annotations

import gc
import os
import signal
import sys
import threading
import time
import warnings
from typing import Any, Iterator

from model.precompile import warm_run
from model.profiles import SteadySpeeds

from . import processes, zygote
from .store import StudyLayout
from .study import Study
from .threads import ONE_THREAD_ENV
from .worker import RunOutcome, RunTask, execute_batch, watch_owner

__all__ = ["BACKENDS", "Prestart", "outcomes", "batched", "fork_safe", "workers_start", "MAX_BATCH"]

MAX_BATCH = 64          # runs of the fast solver a worker takes at a time (and stores in one file)


def batched(tasks: list[RunTask], jobs: int) -> list[tuple[RunTask, ...]]:
    """Consecutive runs in batches a worker takes at a time: the fast solver's up to
    :data:`MAX_BATCH`, but at least ~4 batches per worker so that they share the work evenly to
    the end; the reference solver's (seconds a run) one at a time, as before."""
    if not tasks:
        return []
    workers = max(1, jobs if jobs > 0 else (os.cpu_count() or 1))
    size = 1
    if tasks[0].solver == "fast" or isinstance(tasks[0].scenario.profile, SteadySpeeds):
        size = max(1, min(MAX_BATCH, -(-len(tasks) // (4 * workers))))
    # each worker's first batch is one run, so that the first result is stored the moment a
    # worker is warm (one run's work, not a whole batch's)
    sizes = [1] * workers
    out, i = [], 0
    while i < len(tasks):
        n = sizes.pop(0) if sizes else size
        out.append(tuple(tasks[i:i + n]))
        i += n
    return out


def _loky(tasks: list[RunTask], jobs: int) -> Iterator[RunOutcome]:
    from joblib import Parallel, delayed, parallel_config

    if jobs == 1:                   # joblib would run n_jobs=1 in this process, with all BLAS threads
        yield from _one_loky_worker(tasks)
        return
    with parallel_config(backend="loky", inner_max_num_threads=1):
        for done in Parallel(n_jobs=jobs, return_as="generator_unordered")(
                delayed(execute_batch)(b) for b in batched(tasks, jobs)):
            yield from done


def _one_loky_worker(tasks: list[RunTask]) -> Iterator[RunOutcome]:
    """A one-worker pool of its own (not joblib's reusable one), stopped at the end."""
    executor, _, _ = _pool(1, best=False)
    return _on_executor(executor, tasks, 1, lambda: None, lambda: _stop(executor))


def _on_executor(executor: Any, tasks: list[RunTask], jobs: int, submitted: Any, stop: Any) -> Iterator[RunOutcome]:
    """The batches on a pool of our own, in completion order; ``submitted()`` once they are all
    submitted.  Whatever ends the loop (its end, an error, Ctrl-C) calls ``stop()``, which stops
    the workers, so that none stores a run after the study's process has rebuilt runs.parquet."""
    from concurrent.futures import as_completed

    try:
        futures = [executor.submit(execute_batch, b) for b in batched(tasks, jobs)]
        submitted()
        for future in as_completed(futures):
            yield from future.result()
    finally:
        stop()


def _stop(executor: Any) -> None:
    """Shut a loky pool down and kill its workers, and return once they are gone: none of them
    writes anything after this (a run it was storing is lost whole: the writes are atomic).

    The calls not sent to a worker yet are taken off the pool's queue first: loky's manager
    thread would otherwise look them up after the shutdown dropped them (a KeyError traceback
    on stderr, loky 3.4).  Every worker the pool ever had is killed and waited for
    (:class:`_Workers`; one that ended earlier is known by its start time, so a process that got
    its pid since is left alone): on a broken pool the manager may have taken a worker off its
    table and not killed it yet, and a worker forked from a zygote that was killed looks ended
    to its pool (its status pipe went with the zygote) while it still runs."""
    import queue
    from multiprocessing.connection import wait

    table = executor._processes         # loky's manager thread changes it meanwhile: copied at once (in C)
    pool, current = list(table.values()), list(table)
    # pid: start time; a pid without one (no /proc) only while the pool still has it
    known = {pid: since for pid, since in list(table.ever.items()) if since is not None or pid in current}
    try:
        while True:
            executor._work_ids.get_nowait()
    except queue.Empty:
        pass
    executor.shutdown(wait=False, kill_workers=True)
    for pid, since in known.items():
        if processes.same(pid, since):
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:             # gone in between
                pass
    sentinels, deadline = [], time.monotonic() + 10.0
    for process in pool:
        try:
            sentinels.append(process.sentinel)
        except ValueError:              # never started
            pass
    while sentinels and time.monotonic() < deadline:
        try:
            ready = wait(sentinels, timeout=max(deadline - time.monotonic(), 0.0))
        except (OSError, ValueError):    # a sentinel closed by the pool in between: that worker is gone
            break
        sentinels = [s for s in sentinels if s not in ready]
    while time.monotonic() < deadline and any(processes.same(pid, since) for pid, since in known.items()
                                              if since is not None):
        time.sleep(0.002)               # a killed process runs no code, but may end a system call first


def _dask(tasks: list[RunTask], jobs: int) -> Iterator[RunOutcome]:
    """A local Dask cluster bound to 127.0.0.1 whose workers write into the results folder
    (:mod:`pipeline.cluster` has the cluster modes of ``run_study``)."""
    from . import cluster

    return cluster.outcomes(tasks, jobs, None, workers_write=True)


def _inline(tasks: list[RunTask], jobs: int) -> Iterator[RunOutcome]:
    """In this process, one batch after another (debugging; BLAS threads as this process has them)."""
    for b in batched(tasks, 1):
        yield from execute_batch(b)


BACKENDS = {"loky": _loky, "dask": _dask, "inline": _inline}


def _warm_worker(pump: Any, solver: str, owner_pid: int | None = None, after_go: bool = False) -> int:
    """What a worker loads before its first run: the imports, and the solver's compiled code.

    A 50 ms constant-speed run of the study's base pump, with a wall-time limit (the compiled
    solver's clock callback is compiled on its first call); its result is thrown away,
    and a failure here only means that the first real run pays the loading instead.  The worker
    watches the study's process from now on (:func:`watch_owner`).  ``after_go``: a forked
    worker waits for its pool's go signal first (:class:`Prestart`).  What the worker holds
    then -- the modules, the compiled code -- is frozen for Python's garbage collector
    (:func:`gc.freeze`): it is never garbage, and loky collects all generations after a
    worker's first call (to measure its memory), which would otherwise delay the first run.
    """
    watch_owner(owner_pid)
    if after_go and _GO:
        _GO[0].wait(_GO_WAIT_S)
    try:
        warm_run(pump, solver)
    except Exception:   # noqa: BLE001 - the real runs report whatever this was
        pass
    if _GO:
        _GO[0].set()
    gc.freeze()     # loky collects all generations after a worker's first call: not over the imports again
    return os.getpid()


# jemalloc's purging thread (pyarrow's allocator): jemalloc's fork handlers take every lock it has
_FORK_SAFE_THREADS = frozenset({"jemalloc_bg_thd"})
# native libraries whose state a forked child must not inherit (rerun's Rust threads and sinks)
_FORK_UNSAFE_MODULES = ("rerun_bindings", "distributed")


def fork_safe() -> bool:
    """Whether workers may be forked from this process, instead of started as fresh interpreters.

    A forked worker inherits everything this process has imported (pandas, pyarrow: about half of
    a fresh worker's start), but also every lock that another thread holds at that moment.
    So only on Linux, with this thread the only one running -- Python's and the operating
    system's, jemalloc's background thread apart -- which also means that no BLAS pool of more
    than one thread was started (:mod:`pipeline.threads`), and with no library loaded whose
    native state may not be forked.  ``vdop-doe run`` is in that state when it starts its
    workers; a process that has done more (a test session, a notebook) gets fresh interpreters.
    """
    if not sys.platform.startswith("linux") or threading.active_count() != 1:
        return False
    if any(name in sys.modules for name in _FORK_UNSAFE_MODULES):
        return False
    own = str(threading.get_native_id())
    try:
        for tid in os.listdir("/proc/self/task"):
            if tid != own:
                with open(f"/proc/self/task/{tid}/comm") as fh:
                    if fh.read().strip() not in _FORK_SAFE_THREADS:
                        return False
    except OSError:
        return False
    return True


_GO: list[Any] = []     # in a forked worker: its pool's go signal (a multiprocessing Event)
_GO_WAIT_S = 30.0       # a worker waits for it at most this long
SUBMITTER_WAIT_S = 30.0  # Prestart.close waits this long at most for a warm-up submit under way (a zygote that hangs)


def _forked_worker_init(go: Any) -> None:
    """A forked worker drops the study process's SIGTERM handler -- it ends on SIGTERM, as a
    fresh worker does (the handler turns SIGTERM into an interruption of the study) -- and keeps
    its pool's go signal.  Python's garbage collector runs in it, also where the study's process
    has it off for now (``vdop-doe run`` while it expands the study), never over what it was
    forked with (frozen)."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    gc.freeze()
    gc.enable()
    _GO[:] = [go]


def _pool(workers: int, best: bool) -> tuple[Any, Any, str]:
    """loky's process pool of ``workers`` workers, its go signal (None but for "fork") and how
    its workers start.  ``best``: forked from the zygote where it runs ("zygote",
    :mod:`pipeline.zygote`), else from this process where that is safe ("fork",
    :func:`fork_safe`); otherwise, and without ``best``, fresh interpreters with one BLAS/OpenMP
    thread ("fresh", :data:`pipeline.threads.ONE_THREAD_ENV`)."""
    import multiprocessing

    from joblib.externals.loky import ProcessPoolExecutor

    context = zygote.context() if best else None
    if context is not None:
        executor, go, start = ProcessPoolExecutor(max_workers=workers, context=context), None, "zygote"
    elif best and fork_safe():   # loky forks all its workers on the first submit, before it starts a thread of its own
        context = multiprocessing.get_context("fork")
        go = context.Event()
        executor, start = ProcessPoolExecutor(max_workers=workers, context=context, initializer=_forked_worker_init,
                                              initargs=(go,)), "fork"
    else:
        executor, go, start = ProcessPoolExecutor(max_workers=workers, env=ONE_THREAD_ENV), None, "fresh"
    executor._processes = _Workers()      # before the first submit: loky's manager thread shares this table
    return executor, go, start


class _Workers(dict):
    """A loky pool's table of its workers (pid: process) that keeps every pid it was given, with
    the process's start time (``ever``).  On a broken pool loky's manager thread fails the
    calls first and then takes each worker off the table before it kills it: :func:`_stop`,
    called as soon as a call fails, still finds them all there."""

    def __init__(self) -> None:
        super().__init__()
        self.ever: dict[int, int | None] = {}

    def __setitem__(self, pid: int, process: Any) -> None:
        self.ever[pid] = processes.started(pid)
        super().__setitem__(pid, process)


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


class Prestart:
    """The study's worker pool, started and warmed up while this process still expands and plans
    the study; the run loop then uses the same workers (:func:`outcomes` with ``prestart``).

    A worker takes a while to start as a fresh interpreter (importing pandas, pyarrow, numba and
    the pipeline, then loading the compiled solver: docs/performance.md), about as long as the
    study's expansion takes.  Where ``vdop-doe run`` started the zygote (:mod:`pipeline.zygote`), the
    workers are forked from it: it has loaded all that on another core while this process
    imported and expanded, so they are warm at once (the pool's first submit waits until the
    zygote is ready, so the warm-ups are submitted from a thread of their own).  Otherwise,
    forked from this process (:func:`fork_safe`), a worker has the imports already and only
    loads numba and the solver; such workers warm up staggered when they and
    this process are more than the cores: one core is left to this process's expansion, and
    the workers beyond the others wait until it is done or until a worker is warm (the go
    signal), so that the first worker is warm as soon as it can be instead of all of them late.
    Nothing starts for backends other than loky.
    ``start`` says how the workers were started: "zygote", "fork", "fresh", or None (none started).
    """

    def __init__(self, study: Study, jobs: int, backend: str):
        self.executor, self.start, self._pending, self._go = None, None, None, None
        self._submitter, self._failed, self._closing = None, False, False
        if backend != "loky":
            return
        workers = jobs if jobs > 0 else (os.cpu_count() or 1)
        self.executor, self._go, self.start = _pool(workers, best=True)
        at_once = max(1, _cores() - 1) if self.start == "fork" else workers
        args = [(study.pump, study.solver, os.getpid(), i >= at_once) for i in range(workers)]
        if self.start == "zygote":   # the first submit waits until the zygote has preloaded: in a thread
            self._submitter = threading.Thread(target=self._submit_apart, args=(args,), name="vdop-doe-prestart",
                                               daemon=True)
            self._submitter.start()
        else:
            self._submit(args)

    def _submit(self, args: list[tuple]) -> None:
        """The warm-up tasks, one per worker."""
        with warnings.catch_warnings():     # a forked pool's first submit forks; jemalloc's thread is fork-safe
            warnings.filterwarnings("ignore", message=r".*use of fork\(\) may lead to deadlocks",
                                    category=DeprecationWarning)     # Python >= 3.12 counts every OS thread
            pending = []
            for a in args:
                if self._closing:   # close() came first: no call may enter the pool while it stops
                    break
                pending.append(self.executor.submit(_warm_worker, *a))
            self._pending = pending

    def _submit_apart(self, args: list[tuple]) -> None:
        """:meth:`_submit` in the prestart thread (zygote workers)."""
        try:
            self._submit(args)
        except BaseException:   # noqa: BLE001 - the zygote is gone: outcomes() starts fresh workers
            self._failed = True

    def go(self) -> None:
        """Let every worker warm up now (this process is done with the expansion)."""
        if self._go is not None:
            self._go.set()

    @property
    def workers(self) -> int:
        return 0 if self.executor is None else self.executor._max_workers

    def wait(self) -> set[int]:
        """Until every warm-up task is back; the process ids that ran one (a worker may have run
        several).  A warm-up that failed (a worker that died, say) is left out: :func:`outcomes`
        then starts a fresh pool."""
        if self._submitter is not None:
            self._submitter.join()
        pending, self._pending = self._pending, None
        pids = set()
        for future in pending or ():
            try:
                pids.add(future.result())
            except Exception:   # noqa: BLE001 - see above
                pass
        return pids

    def usable(self) -> bool:
        """Whether the pool can still take runs (no worker died, not closed)."""
        return (self.executor is not None and not self._failed and not self.executor._flags.broken
                and not self.executor._flags.shutdown)

    def close(self) -> None:
        """Stop the workers now, whatever they do (the study is over, or interrupted).

        A warm-up submit still under way in the prestart thread (it waits for the zygote) ends
        first: a call that entered the pool while :func:`_stop` drained its queue would be looked
        up by loky's manager thread after the shutdown dropped it (a KeyError traceback on stderr
        after the command's own error line, e.g. a study folder on a read-only file system)."""
        self._closing = True
        if self._submitter is not None:
            self._submitter.join(timeout=SUBMITTER_WAIT_S)
        self._pending = None
        self.go()
        if self.executor is not None:
            _stop(self.executor)


def _on_pool(tasks: list[RunTask], jobs: int, prestart: Prestart) -> Iterator[RunOutcome]:
    """The batches on the prestarted pool; the staggered workers go once they are submitted, and
    the pool is closed at the end (:func:`_on_executor`)."""
    return _on_executor(prestart.executor, tasks, jobs, prestart.go, prestart.close)


def _prestarted(backend: str, prestart: Prestart | None) -> bool:
    """Whether :func:`outcomes` runs on the prestarted pool."""
    return backend == "loky" and prestart is not None and prestart.usable()


def workers_start(backend: str, prestart: Prestart | None) -> str | None:
    """How the workers of a study on ``backend`` start: "zygote", "fork" or "fresh" for loky (the
    manifest's ``execution.workers_start``), None for the other backends."""
    if backend != "loky":
        return None
    return prestart.start if _prestarted(backend, prestart) else "fresh"


def outcomes(tasks: list[RunTask], jobs: int, backend: str, layout: StudyLayout | None = None,
             scheduler: str | None = None, workers_write: bool = False,
             prestart: Prestart | None = None) -> Iterator[RunOutcome]:
    """The outcomes of ``tasks`` on ``backend`` (a key of :data:`BACKENDS`), in completion order;
    "dask" on the cluster of ``scheduler`` (:func:`pipeline.cluster.outcomes`); "loky" on the
    workers of ``prestart`` while its pool is usable (it is closed at the end)."""
    if backend not in BACKENDS:
        raise ValueError(f"backend: got {backend!r}; allowed: {', '.join(BACKENDS)}")
    if not tasks:
        return iter(())
    if _prestarted(backend, prestart):
        return _on_pool(tasks, jobs, prestart)
    if backend == "dask":
        from . import cluster

        return cluster.outcomes(tasks, jobs, scheduler, layout=None if workers_write else layout,
                                workers_write=workers_write)
    return BACKENDS[backend](tasks, jobs)
