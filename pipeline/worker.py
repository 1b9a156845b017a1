"""Runs as a worker process executes them, and the worker's guards.

Each run is one :class:`RunTask`; a worker takes them a batch at a time (:func:`execute_batch`),
simulates them one after another and writes their series and records as one batch file
(:mod:`pipeline.batches`, atomic, see :mod:`pipeline.store`) whenever :data:`FLUSH_S` seconds of
work have piled up and at the batch's end, so a killed worker loses at most that much.  It
returns a small outcome per run for the progress line.  On a Dask cluster (:mod:`pipeline.cluster`)
a worker may instead return the batch file's bytes (:func:`compute_batch`) for the study's
process to write with the same atomic store (:func:`store_computed`).

Failure is data, bugs are loud: a run whose result has ``success False`` (solver failure,
timeout, chattering) or whose sampled combination the parameter checks reject becomes a record
with its status, message and NaN metrics.  Nothing else is caught.

A worker ends itself when the study's process is gone (:func:`watch_owner`), and a Dask worker
refuses runs of a study whose process has other versions (:func:`check_versions`).
"""
from __future__ import annotations

import os
import platform
import tempfile
import time
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any, Sequence

import pandas as pd

from model import MODEL_VERSION
from model.simulate import Scenario, options_for, simulate

from . import batches, processes, store
from .designs import RunCase
from .store import StudyLayout

__all__ = ["RunTask", "RunOutcome", "Computed", "execute", "execute_batch", "compute_batch", "store_computed",
           "VersionMismatch", "installed_versions", "check_versions", "version_mismatch_text", "watch_owner",
           "STATUS_INVALID", "FLUSH_S"]


STATUS_INVALID = "invalid"
FLUSH_S = 2.0                   # a worker writes its finished runs at least this often
_KEEP_ON_FAILURE = ("solver_steps", "solver_nfev", "wall_time_s")   # facts about the attempt itself


@dataclass(frozen=True)
class RunTask:
    """Everything a worker needs for one run (pickled to loky/Dask workers; a batch of them
    shares its scenario, measured data and layout, which pickle once)."""

    run_case: RunCase
    scenario: Scenario
    solver: str
    solver_options: dict[str, Any]
    timeout_s: float | None
    measured: pd.DataFrame | None
    layout: StudyLayout
    write_rrd: bool = False
    owner_pid: int | None = None    # the study's main process: the worker exits when it is gone
    versions: tuple[tuple[str, str], ...] | None = None   # the client's (vdop-doe, model): a Dask worker checks
    store_url: str | None = None    # an object-store study folder the worker writes into (pipeline.cluster)


@dataclass(frozen=True)
class RunOutcome:
    run_id: str
    label: str
    status: str
    message: str


@dataclass(frozen=True)
class Computed:
    """Runs as a worker that writes nothing sends them to the study's process (a Dask worker
    without access to the results folder): batch files (name, bytes), their records, and the
    per-run recordings (run id, bytes) when the study writes them."""

    files: tuple[tuple[str, bytes], ...]
    records: tuple[dict[str, Any], ...]
    rrds: tuple[tuple[str, bytes], ...] = ()

    @property
    def outcomes(self) -> list[RunOutcome]:
        return [_outcome(r) for r in self.records]


def _outcome(record: dict[str, Any]) -> RunOutcome:
    return RunOutcome(record["run_id"], record["label"], record["status"], record["message"])


# ------------------------------------------------------------------------------ one run


def _simulate_case(task: RunTask) -> tuple[str, str, dict[str, Any], Any, tuple[str, ...]]:
    """Status, message, metrics of one run, its result when it has a series to store, and its
    warning codes (:data:`model.simulate.WARNINGS`)."""
    rc = task.run_case
    if rc.pump is None:
        return STATUS_INVALID, rc.invalid or "invalid parameters", {}, None, ()
    # the solver's own defaults under the options the study gives (fast: atol_pu 1e-6, not the reference's)
    options = options_for(task.solver, task.solver_options) if task.solver_options else None
    result = simulate(rc.pump, task.scenario, solver=task.solver, options=options,
                      wall_time_limit_s=task.timeout_s, measured=task.measured)
    if result.success:
        return result.status, result.message, dict(result.metrics), result, result.warnings
    return (result.status, result.message, {k: result.metrics.get(k) for k in _KEEP_ON_FAILURE}, None,
            result.warnings)


def _record(task: RunTask, status: str, message: str, metrics: dict[str, Any],
            warnings: tuple[str, ...] = ()) -> dict[str, Any]:
    rc = task.run_case
    record = {"run_id": rc.run_id, "case_index": rc.case.index, "label": rc.case.label, "values": rc.case.values,
              "status": status, "message": message, "warnings": list(warnings), "metrics": metrics,
              "solver": task.solver, "timeout_s": task.timeout_s, "model_version": MODEL_VERSION}
    if rc.pump is not None:
        record["per_unit"] = batches.per_unit_bases(rc.pump)
    return store._jsonable(record)


def _run(task: RunTask) -> tuple[batches.BatchEntry, Any]:
    status, message, metrics, result, warnings = _simulate_case(task)
    return (batches.BatchEntry(_record(task, status, message, metrics, warnings),
                               None if result is None else result.timeseries), result)


def _name(records: list[dict[str, Any]]) -> str:
    return batches.batch_name([r["run_id"] for r in records], int(records[0].get("case_index", 0)))


def _batches_of(tasks: Sequence[RunTask]):
    """Yield (writer, [(task, result to record)]) of consecutive runs, every :data:`FLUSH_S` of
    work and at the end; each run is encoded as it finishes (a worker keeps no frames, only
    their compressed bytes, and the results of runs that get a recording)."""
    writer, results = batches.BatchWriter(), []
    due = time.perf_counter() + FLUSH_S
    for task in tasks:
        entry, result = _run(task)
        writer.add(entry)
        if result is not None and task.write_rrd:
            results.append((task, result))
        if time.perf_counter() >= due:
            yield writer, results
            writer, results = batches.BatchWriter(), []
            due = time.perf_counter() + FLUSH_S
    if writer.records:
        yield writer, results


def execute_batch(tasks: Sequence[RunTask]) -> list[RunOutcome]:
    """Simulate runs and store them in batch files; inside a worker that sees the results folder."""
    first = tasks[0]
    watch_owner(first.owner_pid)
    check_versions(first.versions)
    outcomes = []
    for writer, results in _batches_of(tasks):
        for task, result in results:
            _write_run_rrd(task.layout.run_rrd_path(task.run_case.run_id), task, result.timeseries,
                           dict(result.metrics))
        data = writer.finish()
        _exit_if_orphaned(first.owner_pid)  # never a record after the study's process (and its lock) is gone
        store.write_batch(first.layout, _name(writer.records), data)
        outcomes += [_outcome(r) for r in writer.records]
    return outcomes


def execute(task: RunTask) -> RunOutcome:
    """One run, stored in a batch file of its own."""
    return execute_batch([task])[0]


def compute_batch(tasks: Sequence[RunTask]) -> Computed:
    """Simulate runs and return their batch files' bytes, writing nothing (a Dask worker on any
    machine); the study's process stores them with :func:`store_computed`.  The bytes are those
    :func:`execute_batch` would write, so the results do not depend on who writes them."""
    first = tasks[0]
    watch_owner(first.owner_pid)
    check_versions(first.versions)
    files, records, rrds = [], [], []
    for writer, results in _batches_of(tasks):
        files.append((_name(writer.records), writer.finish()))
        records += writer.records
        for task, result in results:
            with tempfile.TemporaryDirectory(prefix="vdop-doe-rrd-") as tmp:
                path = _write_run_rrd(Path(tmp) / "run.rrd", task, result.timeseries, dict(result.metrics))
                rrds.append((task.run_case.run_id, path.read_bytes()))
    return Computed(tuple(files), tuple(records), tuple(rrds))


def store_computed(layout: StudyLayout, computed: Computed) -> list[RunOutcome]:
    """Write runs that a worker computed (:func:`compute_batch`) into the study folder, atomically
    and recordings first, exactly as a loky worker writes them."""
    for run_id, data in computed.rrds:
        store.atomic_write(layout.run_rrd_path(run_id), lambda tmp, data=data: tmp.write_bytes(data))
    for name, data in computed.files:
        store.write_batch(layout, name, data)
    return computed.outcomes


class VersionMismatch(RuntimeError):
    """A Dask worker runs another vdop-doe or model version than the study's process."""


def installed_versions() -> tuple[tuple[str, str], ...]:
    """(vdop-doe, model) versions of this process, as compared between a study and its workers."""
    import model

    try:
        package = metadata.version("vdop-doe")
    except metadata.PackageNotFoundError:
        package = "not installed"
    return (("vdop-doe", package), ("model", model.MODEL_VERSION))


def check_versions(expected: tuple[tuple[str, str], ...] | None) -> None:
    """Refuse to run (raise :class:`VersionMismatch`) in a worker whose versions differ."""
    if expected is None:
        return
    have = installed_versions()
    if have != tuple(expected):
        raise VersionMismatch(version_mismatch_text(dict(expected), dict(have), platform.node()))


def version_mismatch_text(expected: dict[str, str], have: dict[str, str], where: str) -> str:
    diff = ", ".join(f"{k} {have.get(k)} (the study's process has {v})" for k, v in expected.items() if have.get(k) != v)
    return (f"worker {where} runs {diff}; allowed: workers with the same vdop-doe and model versions "
            "(install the same vdop-doe there and restart the workers)")


# ------------------------------------------------------------------- workers die with their study

_OWNER_POLL_S = 0.2
_watched: dict[str, Any] = {}       # per worker process: the owner pid watched, and how


def _owner_alive(owner: int) -> bool:
    """Whether the study's main process still runs.  A direct child (loky) compares its parent
    pid, which changes the moment the parent dies (immune to pid reuse and to a zombie parent);
    otherwise (Dask's nanny in between) the owner's /proc entry, a zombie counting as gone."""
    if owner == os.getpid():
        return True
    if _watched.get("direct"):
        return os.getppid() == owner
    return processes.running(owner)


def _exit_if_orphaned(owner: int | None) -> None:
    if owner is not None and not _owner_alive(owner):
        os._exit(0)          # the study was killed: stop now, write nothing more


def watch_owner(owner: int | None) -> None:
    """Start (once per worker process) a thread that ends the worker when ``owner`` dies: after
    kill -9 or SIGTERM of the study no worker runs on (loky keeps idle workers ~5 min)."""
    if owner is None or owner == os.getpid() or _watched.get("owner") == owner:
        return
    import threading

    _watched.update(owner=owner, direct=os.getppid() == owner)

    def watch() -> None:
        while True:
            time.sleep(_OWNER_POLL_S)
            _exit_if_orphaned(owner)

    threading.Thread(target=watch, name="vdop-doe-owner-watch", daemon=True).start()


def _write_run_rrd(path: Path, task: RunTask, timeseries: pd.DataFrame, metrics: dict[str, Any]) -> Path:
    from . import recording   # imported on use: a --no-rrd worker never loads rerun (a slow import)

    rc = task.run_case
    return recording.write_run_recording(path, run_id=rc.run_id, label=rc.case.label,
                                         timeseries=timeseries, properties={**rc.case.values, **metrics})

