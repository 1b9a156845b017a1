"""Where the runs execute: a loky process pool, a one-worker loky pool, a local Dask cluster or
this process (:data:`BACKENDS`, chosen by :func:`outcomes`), and the workers started and warmed
up early (:class:`Prestart`).
"""
from __future__ import annotations

import os
from typing import Any, Iterator

from model.profiles import SteadySpeeds
from model.simulate import Scenario, simulate

from .store import StudyLayout
from .study import Study
from .worker import RunOutcome, RunTask, execute_batch, watch_owner

__all__ = ["BACKENDS", "ONE_THREAD_ENV", "Prestart", "outcomes", "batched", "MAX_BATCH"]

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
    # worker is warm (~16 ms of work, not the ~0.13 s of eight dyno-cycle runs)
    sizes = [1] * workers
    out, i = [], 0
    while i < len(tasks):
        n = sizes.pop(0) if sizes else size
        out.append(tuple(tasks[i:i + n]))
        i += n
    return out


# Every run executes in a worker process whose BLAS/OpenMP pools have one thread: OpenBLAS
# results differ in the last bits with its thread count, the adaptive stepper amplifies that
# (~1e-9 relative in the metrics), and results must not depend on --jobs or the machine.
ONE_THREAD_ENV = {var: "1" for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                                       "BLIS_NUM_THREADS", "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS",
                                       "NUMBA_NUM_THREADS")}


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
    from concurrent.futures import as_completed

    from joblib.externals.loky import ProcessPoolExecutor   # its own pool, not joblib's reusable one

    executor = ProcessPoolExecutor(max_workers=1, env=ONE_THREAD_ENV)
    try:
        for future in as_completed([executor.submit(execute_batch, b) for b in batched(tasks, 1)]):
            yield from future.result()
    finally:
        executor.shutdown(wait=False, kill_workers=True)    # nothing left running after Ctrl-C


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


def _warm_worker(pump: Any, solver: str, owner_pid: int | None = None) -> int:
    """What a worker loads before its first run: the imports, and the solver's compiled code.

    A 50 ms constant-speed run of the study's base pump; its result is thrown away, and a
    failure here only means that the first real run pays the loading instead.  The worker
    watches the study's process from now on (:func:`watch_owner`).
    """
    from model.profiles import table

    watch_owner(owner_pid)
    try:
        simulate(pump, Scenario(table([0.0, 0.05], [1000.0, 1000.0]), 100.0), solver=solver)
    except Exception:   # noqa: BLE001 - the real runs report whatever this was
        pass
    return os.getpid()


class Prestart:
    """loky workers started, and warmed up, while this process still expands and plans the study.

    A worker needs ~1 s to start, import pandas/pyarrow/numba and load the compiled solver; the
    study's expansion (SciPy's samplers, one pump per case, run ids) takes about as long.  joblib
    dispatches the warm-up tasks at once and keeps the workers for the next ``Parallel`` call
    with the same settings, which is the run loop's.  Nothing starts for ``jobs`` 1 (its own
    one-worker pool) or for other backends.
    """

    def __init__(self, study: Study, jobs: int, backend: str):
        self._pending = None
        if backend != "loky" or jobs == 1:
            return
        from joblib import Parallel, delayed, parallel_config

        workers = jobs if jobs > 0 else (os.cpu_count() or 1)
        with parallel_config(backend="loky", inner_max_num_threads=1):   # the run loop's settings
            self._pending = Parallel(n_jobs=jobs, return_as="generator_unordered")(
                delayed(_warm_worker)(study.pump, study.solver, os.getpid()) for _ in range(workers))

    def wait(self) -> set[int]:
        """Until every warm-up task is back (the run loop then gets the same, warm workers).

        Returns the process ids that ran a warm-up (one worker may have taken several).  A
        warm-up that failed (a worker that died, say) is ignored: the run loop starts fresh ones.
        """
        pending, self._pending = self._pending, None
        if pending is None:
            return set()
        try:
            return set(pending)
        except Exception:   # noqa: BLE001 - see above
            return set()

    close = wait   # waiting is the clean way out: closing joblib's generator early races loky's queue


def outcomes(tasks: list[RunTask], jobs: int, backend: str, layout: StudyLayout | None = None,
             scheduler: str | None = None, workers_write: bool = False) -> Iterator[RunOutcome]:
    """The outcomes of ``tasks`` on ``backend`` (a key of :data:`BACKENDS`), in completion order;
    "dask" on the cluster of ``scheduler`` (:func:`pipeline.cluster.outcomes`)."""
    if backend not in BACKENDS:
        raise ValueError(f"backend: got {backend!r}; allowed: {', '.join(BACKENDS)}")
    if not tasks:
        return iter(())
    if backend == "dask":
        from . import cluster

        return cluster.outcomes(tasks, jobs, scheduler, layout=None if workers_write else layout,
                                workers_write=workers_write)
    return BACKENDS[backend](tasks, jobs)
