"""The execution service: plan, execute, record -- the one run loop of ``vdop-doe run`` (into a
folder or an object store, on loky, inline or a Dask cluster) and of ``vdop-doe calibrate``.

* **Plan**: :func:`plan_tasks` picks the runs to execute now (:func:`pipeline.planning.plan`) and
  builds their :class:`pipeline.worker.RunTask` objects, in :func:`tasks_for` -- the one place a
  task is made, from the study and the run's case.
* **Execute**: :func:`outcomes` hands the tasks to the backend asked for (a loky pool, this
  process, a Dask cluster: :mod:`pipeline.backends`, :mod:`pipeline.cluster`) and yields one
  outcome per stored run, in completion order; :func:`run_tasks` drives it with the progress line
  and absorbs Ctrl-C (SIGTERM is Ctrl-C in ``vdop-doe run``) into ``interrupted``.
* **Record**: :func:`runs_table` is runs.parquet from the stored records, whatever ran them.

Which modules may import which (no circle; tests/unit/test_execution_service.py):
worker < planning < backends, cluster < execution < runner, calibrate.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Iterator

import pandas as pd

from model.params import get_value

from . import backends, cluster, store
from .designs import RunCase
from .planning import plan
from .store import StudyLayout
from .study import Study
from .worker import RunOutcome, RunTask

__all__ = ["Ran", "tasks_for", "plan_tasks", "outcomes", "run_tasks", "runs_table", "workers_start", "Prestart",
           "BACKENDS"]

Prestart = backends.Prestart        # the study's worker pool started early (pipeline.backends)
BACKENDS = ("loky", "dask", "inline")   # --backend: loky and inline in pipeline.backends, dask in pipeline.cluster


def tasks_for(study: Study, cases: list[RunCase], layout: StudyLayout, *, write_rrd: bool = False,
              owner_pid: int | None = None, versions: tuple[tuple[str, str], ...] | None = None,
              store_url: str | None = None) -> list[RunTask]:
    """One :class:`RunTask` per case: the study's scenario, solver, timeout and measured trace
    (one scenario object shared by all, so a batch pickles it once), the folder it is stored in,
    ``write_rrd`` (a per-run recording), ``owner_pid`` (the study's process: a worker exits when it
    is gone; None for a remote cluster), ``versions`` (checked by a Dask worker) and ``store_url``
    (an object-store folder the workers write into)."""
    scenario = study.simulation_scenario()
    return [RunTask(run_case=rc, scenario=scenario, solver=study.solver, solver_options=study.solver_options,
                    timeout_s=study.timeout_s, measured=study.measured, layout=layout, write_rrd=write_rrd,
                    owner_pid=owner_pid, versions=versions, store_url=store_url) for rc in cases]


def plan_tasks(study: Study, cases: list[RunCase], records: dict[str, dict[str, Any]], layout: StudyLayout, *,
               rerun_all: bool = False, rerun_failed: bool = False, **task_options: Any) -> list[RunTask]:
    """The tasks of the runs of ``cases`` to execute now: missing from ``records`` (the trusted
    stored ones), every one with ``rerun_all``, failed ones with ``rerun_failed``, timed-out ones
    when the study's timeout is now longer; ``task_options`` as :func:`tasks_for`."""
    todo = plan(cases, records, rerun_all=rerun_all, rerun_failed=rerun_failed, timeout_s=study.timeout_s)
    return tasks_for(study, todo, layout, **task_options)


def workers_start(backend: str, prestart: Prestart | None) -> str | None:
    """How the loky workers start ("zygote", "fork", "fresh"; None for other backends): the
    manifest's ``execution.workers_start``."""
    return backends.workers_start(backend, prestart)


def outcomes(tasks: list[RunTask], jobs: int, backend: str, *, layout: StudyLayout | None = None,
             scheduler: str | None = None, workers_write: bool = False, prestart: Prestart | None = None,
             records: dict[str, dict[str, Any]] | None = None) -> Iterator[RunOutcome]:
    """The outcome of each task once its run is stored, in completion order, on ``jobs`` workers.

    ``backend`` "loky" (on the workers of ``prestart`` while its pool is usable) or "inline"
    (:mod:`pipeline.backends`); "dask": on the cluster of ``scheduler`` (None: a local one), whose
    workers store the runs themselves with ``workers_write`` -- into the object store of the
    tasks' ``store_url`` when they have one, each record then also put into ``records`` -- or
    send them back for this process to store in ``layout`` (:func:`pipeline.cluster.outcomes`)."""
    if backend not in BACKENDS:
        raise ValueError(f"backend: got {backend!r}; allowed: {', '.join(BACKENDS)}")
    if backend == "dask":
        if not tasks:       # no cluster started for nothing
            return iter(())
        return cluster.outcomes(tasks, jobs, scheduler, layout=None if workers_write else layout,
                                workers_write=workers_write, records=records)
    return backends.outcomes(tasks, jobs, backend, prestart=prestart)


@dataclass(frozen=True)
class Ran:
    """What :func:`run_tasks` did: runs stored now, and whether Ctrl-C (or SIGTERM) stopped it."""

    executed: int
    interrupted: bool


def run_tasks(tasks: list[RunTask], jobs: int, backend: str, *, meter: Any = None,
              on_outcome: Callable[[RunOutcome], None] | None = None, **where: Any) -> Ran:
    """Execute ``tasks`` (:func:`outcomes`, ``where`` its keywords), each stored run counted, shown
    on ``meter`` (a :class:`pipeline.progress.Progress`, closed at the end whatever happens) and
    passed to ``on_outcome``.  KeyboardInterrupt ends it with ``interrupted``; other errors
    propagate.  The caller then makes the results consistent from what is stored."""
    executed = 0
    try:
        for done in outcomes(tasks, jobs, backend, **where):
            executed += 1
            if meter is not None:
                meter.update(done)
            if on_outcome is not None:
                on_outcome(done)
    except KeyboardInterrupt:
        return Ran(executed, True)
    finally:
        if meter is not None:
            meter.close()
    return Ran(executed, False)


def runs_table(study: Study, cases: list[RunCase], records: dict[str, dict[str, Any]]) -> pd.DataFrame:
    """runs.parquet of ``cases`` from their stored ``records``: a factor a case does not set is at
    its base value (the study's, else the pump file's)."""
    base = {f.key: f.base for f in study.factors}
    for rc in cases:
        for key in rc.case.values:
            base.setdefault(key, get_value(study.pump, key))
    return store.runs_table(cases, records, base)
