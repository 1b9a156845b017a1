"""Planning: which runs execute now (:func:`plan`), the design's distinct runs, the workers
worth starting, the batches a worker takes at a time (:func:`batched`), and whether the last
invocation already finished this study.
"""
from __future__ import annotations

import os
from typing import TYPE_CHECKING

import pandas as pd

from model import MODEL_VERSION
from model.profiles import SteadySpeeds

from . import store
from .designs import RunCase
from .manifest import study_hashes
from .store import StudyLayout
from .study import Study

if TYPE_CHECKING:   # a name in annotations only: the worker module loads the model and numba
    from .worker import RunTask

__all__ = ["design_table", "plan", "probably_complete", "run_matrix", "unique_cases", "workers_for", "batched",
           "MAX_BATCH"]

MAX_BATCH = 64          # runs of the fast solver a worker takes at a time (and stores in one file)


def plan(run_cases: list[RunCase], records: dict[str, dict], *, rerun_all: bool = False, rerun_failed: bool = False,
         timeout_s: float | None = None) -> list[RunCase]:
    """The runs to execute now: missing ones, all with ``rerun_all``, failed ones with ``rerun_failed``.

    A run that timed out is also run again when the timeout is now longer than it had.
    """
    todo = []
    for rc in run_cases:
        record = records.get(rc.run_id)
        if rerun_all or record is None:
            todo.append(rc)
        elif record["status"] != "ok" and rerun_failed:
            todo.append(rc)
        elif record["status"] == "timeout" and _longer(timeout_s, record.get("timeout_s")):
            todo.append(rc)
    return todo


def _longer(now: float | None, before: float | None) -> bool:
    return before is not None and (now is None or now > before)


def unique_cases(run_cases: list[RunCase]) -> list[RunCase]:
    seen: set[str] = set()
    return [rc for rc in run_cases if not (rc.run_id in seen or seen.add(rc.run_id))]


def run_matrix(cases: list[RunCase]) -> pd.DataFrame:
    """The run matrix ``vdop-doe expand`` prints: run id, label, every factor value, and a note
    for a case the parameter checks reject."""
    keys = list(dict.fromkeys(k for rc in cases for k in rc.case.values))
    return pd.DataFrame([{"run_id": rc.run_id, "label": rc.case.label,
                          **{k: rc.case.values.get(k) for k in keys},
                          "note": "invalid: " + rc.invalid if rc.invalid else ""} for rc in cases])


def workers_for(jobs: int, runs: int) -> int:
    """Workers worth starting for ``runs`` runs: ``jobs`` (-1: every core), at most one per run."""
    wanted = jobs if jobs > 0 else (os.cpu_count() or 1)
    return max(1, min(wanted, runs))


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


def probably_complete(study: Study, layout: StudyLayout) -> bool:
    """Whether the last invocation finished this same study (its manifest says so, with the same
    study, pump, profile and measured-trace files and model version).  Only decides whether
    workers are worth starting early; the records still decide what runs."""
    manifest = store.read_manifest(layout)
    return bool(manifest and manifest.get("complete") and manifest.get("hashes") == study_hashes(study)
                and (manifest.get("versions") or {}).get("model") == MODEL_VERSION)


def design_table(all_cases: list[RunCase]) -> pd.DataFrame:
    """design.parquet: one row per case of the design (its SALib order), its run id, label and
    factor values (NaN where a case does not set a factor)."""
    keys = list(dict.fromkeys(k for rc in all_cases for k in rc.case.values))
    rows = [{"case_index": rc.case.index, "run_id": rc.run_id, "label": rc.case.label,
             **{k: rc.case.values.get(k, float("nan")) for k in keys}} for rc in all_cases]
    return pd.DataFrame(rows, columns=["case_index", "run_id", "label", *keys])
