"""Run a study: parallel execution (joblib loky, or Dask), failure capture, resume.

Each run is one task that simulates, writes its time series and then its record (both atomic,
see :mod:`pipeline.store`) and returns a small outcome for the progress line.  On a Dask cluster
(:mod:`pipeline.cluster`) a worker may instead return the run's record and files' bytes
(:func:`compute`) for this process to write with the same atomic store (:func:`store_computed`).  Finished runs are
skipped on the next invocation because their records exist; ``runs.parquet`` is rebuilt from
the records at the end of every invocation (also after Ctrl-C or an error), so it never depends
on worker count, completion order or on having resumed.

Failure is data, bugs are loud: a run whose result has ``success False`` (solver failure,
timeout, chattering) or whose sampled combination the parameter checks reject becomes a row with
its status, message and NaN metrics.  Nothing else is caught.
"""
from __future__ import annotations

import os
import platform
import subprocess
import sys
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any, Iterable, Iterator, TextIO

import pandas as pd

from model import MODEL_VERSION
from model.params import get_value
from model.profiles import SteadySpeeds
from model.simulate import OUTPUT_UNITS, Scenario, SolverOptions, simulate

from . import store
from .designs import RunCase, file_digest
from .store import StudyLayout
from .study import Study

__all__ = ["RunTask", "RunOutcome", "Computed", "compute", "store_computed", "VersionMismatch", "installed_versions", "StudyOutcome", "BACKENDS", "Prestart", "probably_complete", "execute", "plan",
           "run_study", "write_study_overview", "RRD_PER_RUN_MAX", "STATUS_INVALID"]

STATUS_INVALID = "invalid"
RRD_PER_RUN_MAX = 50            # studies up to this size get one .rrd per run by default
_KEEP_ON_FAILURE = ("solver_steps", "solver_nfev", "wall_time_s")   # facts about the attempt itself


@dataclass(frozen=True)
class RunTask:
    """Everything a worker needs for one run (pickled to loky/Dask workers)."""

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
    """One run as a worker that writes nothing sends it to the study's process (a Dask worker
    without access to the results folder): its record, and its files' bytes."""

    record: dict[str, Any]
    series: bytes | None = None     # the Parquet file of an ok run (:func:`pipeline.store.encode_timeseries`)
    rrd: bytes | None = None        # its per-run recording, when the study writes them

    @property
    def outcome(self) -> RunOutcome:
        r = self.record
        return RunOutcome(r["run_id"], r["label"], r["status"], r["message"])


@dataclass
class StudyOutcome:
    """What one invocation did; ``table`` is the rebuilt runs.parquet."""

    total: int
    executed: int
    skipped: int
    table: pd.DataFrame
    wall_s: float
    interrupted: bool = False
    archived: int = 0           # runs no longer in the design whose files moved to archive/ now
    restored: int = 0           # runs of the design moved back from archive/
    foreign: int = 0            # files in the run folders that vdop-doe did not write (left alone)
    duplicates: int = 0
    notes: list[str] = field(default_factory=list)

    @property
    def failed(self) -> pd.DataFrame:
        return self.table[self.table["status"] != "ok"]

    @property
    def missing(self) -> int:
        return self.total - len(self.table)


# ------------------------------------------------------------------------------ one run


def _simulate_case(task: RunTask) -> tuple[str, str, dict[str, Any], Any]:
    """Status, message, metrics of one run, and its result when it has a series to store."""
    rc = task.run_case
    if rc.pump is None:
        return STATUS_INVALID, rc.invalid or "invalid parameters", {}, None
    options = SolverOptions(**task.solver_options) if task.solver_options else None
    result = simulate(rc.pump, task.scenario, solver=task.solver, options=options,
                      wall_time_limit_s=task.timeout_s, measured=task.measured)
    if result.success:
        return result.status, result.message, dict(result.metrics), result
    return result.status, result.message, {k: result.metrics.get(k) for k in _KEEP_ON_FAILURE}, None


def _record(task: RunTask, status: str, message: str, metrics: dict[str, Any], stored: dict[str, Any]) -> dict[str, Any]:
    rc = task.run_case
    return {"run_id": rc.run_id, "case_index": rc.case.index, "label": rc.case.label, "values": rc.case.values,
            "status": status, "message": message, "metrics": metrics, "timeseries_rows": None, **stored,
            "solver": task.solver, "timeout_s": task.timeout_s, "model_version": MODEL_VERSION}


def execute(task: RunTask) -> RunOutcome:
    """Simulate one case and store it; runs inside a worker that sees the results folder."""
    rc, layout = task.run_case, task.layout
    watch_owner(task.owner_pid)
    check_versions(task.versions)
    status, message, metrics, result = _simulate_case(task)
    stored: dict[str, Any] = {}          # rows, bytes and checksum of the stored series (ok runs)
    if result is not None:
        stored = store.write_timeseries_checked(layout.timeseries_path(rc.run_id), rc.run_id, result.timeseries,
                                                OUTPUT_UNITS)
        if task.write_rrd:
            _write_run_rrd(layout.run_rrd_path(rc.run_id), task, result.timeseries, metrics)
    else:
        layout.timeseries_path(rc.run_id).unlink(missing_ok=True)   # no stale series for a failure
    _exit_if_orphaned(task.owner_pid)     # never a record after the study's process (and its lock) is gone
    store.write_record(layout.record_path(rc.run_id), _record(task, status, message, metrics, stored))
    return RunOutcome(rc.run_id, rc.case.label, status, message)


def compute(task: RunTask) -> Computed:
    """Simulate one case and return its record and files' bytes, writing nothing (a Dask worker
    on any machine); the study's process stores them with :func:`store_computed`.  The bytes are
    those :func:`execute` would write, so the results do not depend on who writes them."""
    watch_owner(task.owner_pid)
    check_versions(task.versions)
    status, message, metrics, result = _simulate_case(task)
    series = rrd = None
    stored: dict[str, Any] = {}
    if result is not None:
        data, rows = store.encode_timeseries(task.run_case.run_id, result.timeseries, OUTPUT_UNITS)
        series, stored = bytes(data), store.series_facts(data, rows)
        if task.write_rrd:
            import tempfile

            with tempfile.TemporaryDirectory(prefix="vdop-doe-rrd-") as tmp:
                rrd = _write_run_rrd(Path(tmp) / "run.rrd", task, result.timeseries, metrics).read_bytes()
    return Computed(_record(task, status, message, metrics, stored), series, rrd)


def store_computed(layout: StudyLayout, computed: Computed) -> RunOutcome:
    """Write a run that a worker computed (:func:`compute`) into the study folder, atomically and
    record last, exactly as a loky worker writes it."""
    run_id = computed.record["run_id"]
    if computed.series is not None:
        store.atomic_write(layout.timeseries_path(run_id), lambda tmp: tmp.write_bytes(computed.series))
    else:
        layout.timeseries_path(run_id).unlink(missing_ok=True)
    if computed.rrd is not None:
        store.atomic_write(layout.run_rrd_path(run_id), lambda tmp: tmp.write_bytes(computed.rrd))
    store.write_record(layout.record_path(run_id), computed.record)
    return computed.outcome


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
    try:
        with open(f"/proc/{owner}/stat", "rb") as fh:
            return fh.read().rsplit(b")", 1)[1].split()[0] not in (b"Z", b"X")
    except FileNotFoundError:
        return False
    except OSError:
        try:
            os.kill(owner, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            pass
        return True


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
    from . import recording   # imported on use: a --no-rrd worker never loads rerun (~0.4 s)

    rc = task.run_case
    return recording.write_run_recording(path, run_id=rc.run_id, label=rc.case.label,
                                         timeseries=timeseries, properties={**rc.case.values, **metrics})


# ------------------------------------------------------------------------------ planning


def plan(run_cases: list[RunCase], records: dict[str, dict], *, force: bool = False, rerun_failed: bool = False,
         timeout_s: float | None = None) -> list[RunCase]:
    """The runs to execute now: missing ones, all with ``force``, failed ones with ``rerun_failed``.

    A run that timed out is also run again when the timeout is now longer than it had.
    """
    todo = []
    for rc in run_cases:
        record = records.get(rc.run_id)
        if force or record is None:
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


# ----------------------------------------------------------------------------- execution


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
        yield from Parallel(n_jobs=jobs, return_as="generator_unordered")(delayed(execute)(t) for t in tasks)


def _one_loky_worker(tasks: list[RunTask]) -> Iterator[RunOutcome]:
    from concurrent.futures import as_completed

    from joblib.externals.loky import ProcessPoolExecutor   # its own pool, not joblib's reusable one

    executor = ProcessPoolExecutor(max_workers=1, env=ONE_THREAD_ENV)
    try:
        for future in as_completed([executor.submit(execute, t) for t in tasks]):
            yield future.result()
    finally:
        executor.shutdown(wait=False, kill_workers=True)    # nothing left running after Ctrl-C


def _dask(tasks: list[RunTask], jobs: int) -> Iterator[RunOutcome]:
    """A local Dask cluster bound to 127.0.0.1 whose workers write into the results folder
    (:mod:`pipeline.cluster` has the cluster modes of ``run_study``)."""
    from . import cluster

    return cluster.outcomes(tasks, jobs, None, workers_write=True)


def _inline(tasks: list[RunTask], jobs: int) -> Iterator[RunOutcome]:
    """In this process, one run after another (debugging; BLAS threads as this process has them)."""
    return map(execute, tasks)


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


def probably_complete(study: Study, layout: StudyLayout) -> bool:
    """Whether the last invocation finished this same study (its manifest says so, with the same
    study, pump, profile and measured-trace files and model version).  Only decides whether
    workers are worth starting early; the records still decide what runs."""
    manifest = store.read_manifest(layout)
    return bool(manifest and manifest.get("complete") and manifest.get("hashes") == _hashes(study)
                and (manifest.get("versions") or {}).get("model") == MODEL_VERSION)


def _outcomes(tasks: list[RunTask], jobs: int, backend: str, layout: StudyLayout | None = None,
              scheduler: str | None = None, workers_write: bool = False) -> Iterator[RunOutcome]:
    if backend not in BACKENDS:
        raise ValueError(f"backend: got {backend!r}; allowed: {', '.join(BACKENDS)}")
    if not tasks:
        return iter(())
    if backend == "dask":
        from . import cluster

        return cluster.outcomes(tasks, jobs, scheduler, layout=None if workers_write else layout,
                                workers_write=workers_write)
    return BACKENDS[backend](tasks, jobs)


class Progress:
    """done/total, failures and ETA as plain lines on a stream (rewritten in place on a TTY)."""

    def __init__(self, name: str, total: int, already: int, stream: TextIO, every_s: float = 2.0):
        self.name, self.total, self.done, self.failed = name, total, already, 0
        self.stream, self.every_s, self.started = stream, every_s, time.perf_counter()
        self.new, self.last = 0, -1.0
        self.tty = hasattr(stream, "isatty") and stream.isatty()

    def update(self, outcome: RunOutcome) -> None:
        self.done, self.new = self.done + 1, self.new + 1
        self.failed += outcome.status != "ok"
        now = time.perf_counter()
        if self.tty or now - self.last >= self.every_s or self.done == self.total:
            self.last = now
            self._print(now)

    def _print(self, now: float) -> None:
        elapsed = now - self.started
        eta = elapsed / self.new * (self.total - self.done) if self.new else float("nan")
        line = (f"{self.name}: {self.done}/{self.total} runs, {self.failed} failed, "
                f"{elapsed:.1f} s elapsed, ETA {eta:.1f} s")
        end = "\n" if not self.tty or self.done == self.total else ""
        self.stream.write(("\r" + line if self.tty else line) + end)
        self.stream.flush()


def run_study(study: Study, layout: StudyLayout, *, jobs: int | None = None, force: bool = False,
              rerun_failed: bool = False, backend: str = "loky", recordings: bool = True,
              rrd_per_run: bool | None = None, overview: OverviewOptions | None = None,
              progress: TextIO | None = sys.stderr, argv: list[str] | None = None,
              prestart: Prestart | None = None, scheduler: str | None = None,
              workers_write: bool = False) -> StudyOutcome:
    """Execute the runs of ``study`` that are not done and rebuild its results folder.

    ``recordings`` False skips every .rrd; ``rrd_per_run`` None follows the study (default: per-run
    recordings when the study has <= RRD_PER_RUN_MAX runs); ``overview`` limits study.rrd;
    ``prestart`` workers started earlier for this study (:class:`Prestart`; the CLI starts them
    before the study is expanded, and closes them whatever happens).  ``backend`` "dask": on the
    cluster of ``scheduler`` (an address; None: a local cluster), whose workers send each run back
    for this process to store, or, with ``workers_write``, write into the folder themselves (it is
    then on a file system they share; :mod:`pipeline.cluster`).  KeyboardInterrupt is
    absorbed into ``interrupted=True`` after the results folder is made consistent; other errors
    propagate.
    """
    started_at, t0 = _now(), time.perf_counter()
    all_cases = study.run_cases()
    cases = unique_cases(all_cases)
    jobs = jobs if jobs is not None else study.jobs
    per_run = rrd_per_run if rrd_per_run is not None else study.rrd_per_run
    per_run = recordings and (per_run if per_run is not None else len(cases) <= RRD_PER_RUN_MAX)
    with store.study_lock(layout):
        previous = store.read_manifest(layout)
        _check_same_study(study, layout, previous, force)
        layout.make_dirs()
        store.clean_temporaries(layout)
        current = {rc.run_id for rc in cases}
        restored = store.restore_runs(layout, current)      # an earlier variant recurs: nothing to redo
        archived = store.archive_runs(layout, current)      # never deleted, only moved beside
        store.write_table(layout.design_parquet, _design_table(all_cases))
        records = store.trusted_records(layout, [rc.run_id for rc in cases])
        todo = plan(cases, records, force=force, rerun_failed=rerun_failed, timeout_s=study.timeout_s)
        scenario = Scenario(study.profile, study.output_rate_hz)
        dask = backend == "dask"
        owner = None if scheduler else os.getpid()      # a remote worker cannot watch this process
        versions = installed_versions() if dask else None
        tasks = [RunTask(rc, scenario, study.solver, study.solver_options, study.timeout_s, study.measured,
                         layout, per_run, owner, versions) for rc in todo]
        jobs = _workers_for(jobs, len(tasks))           # no idle workers: at most one per run
        outcome = StudyOutcome(len(cases), 0, len(cases) - len(todo), pd.DataFrame(), 0.0,
                               duplicates=len(all_cases) - len(cases), archived=archived, restored=restored)
        meter = Progress(study.name, len(cases), outcome.skipped, progress) if progress else None
        manifest = _manifest(study, layout, started_at, argv, backend, jobs)
        if dask:
            manifest["execution"].update(scheduler=scheduler or "local", workers_write=workers_write)
        if previous and previous.get("study") != store._jsonable(manifest["study"]):
            store.archive_manifest(layout, previous)        # another variant's manifest is kept too
        outcome.foreign = len(store.foreign_files(layout))
        store.write_manifest(layout, {**manifest, "complete": False})
        complete = False
        try:
            if prestart is not None:
                prestart.wait()
            for result in _outcomes(tasks, jobs, backend, layout, scheduler, workers_write):
                outcome.executed += 1
                if meter:
                    meter.update(result)
            complete = True
        except KeyboardInterrupt:
            outcome.interrupted = True
        finally:
            _finish(study, layout, cases, outcome, complete, manifest, t0)
        if complete and recordings:  # rebuilt every time: cheap (<= max_runs runs) and never stale
            outcome.notes.append(write_study_overview(study, layout, cases, outcome.table, overview))
    return outcome


def _workers_for(jobs: int, runs: int) -> int:
    """Workers worth starting for ``runs`` runs: ``jobs`` (-1: every core), at most one per run."""
    wanted = jobs if jobs > 0 else (os.cpu_count() or 1)
    return max(1, min(wanted, runs))


def _check_same_study(study: Study, layout: StudyLayout, previous: dict[str, Any] | None, force: bool) -> None:
    """A results folder belongs to one study file: another file of the same ``name`` is refused
    unless ``force`` (editing the file, or ``--set``, is the same study: its old runs are archived)."""
    source = ((previous or {}).get("study") or {}).get("source")
    if source and source != str(study.source) and not force:
        raise store.OtherStudyError(
            f"{layout.root} holds the runs of another study file, {source}; allowed: --force to write "
            f"{study.source} into it (its runs are kept in archive/), or another name or --out")


def _finish(study: Study, layout: StudyLayout, cases: list[RunCase], outcome: StudyOutcome, complete: bool,
            manifest: dict[str, Any], t0: float) -> None:
    """Rebuild runs.parquet from the records (whatever happened) and close the manifest."""
    records = store.trusted_records(layout, [rc.run_id for rc in cases])
    base = {f.key: f.base for f in study.factors}
    for rc in cases:
        for key in rc.case.values:
            base.setdefault(key, get_value(study.pump, key))
    outcome.table = store.runs_table(cases, records, base)
    store.write_table(layout.runs_parquet, outcome.table)
    outcome.wall_s = time.perf_counter() - t0
    counts = outcome.table["status"].value_counts().to_dict() if len(outcome.table) else {}
    store.write_manifest(layout, {
        **manifest, "complete": complete and len(outcome.table) == len(cases), "finished_at": _now(),
        "timings": {"wall_s": outcome.wall_s, "runs_executed": outcome.executed, "runs_skipped": outcome.skipped,
                    "run_wall_time_sum_s": float(outcome.table["wall_time_s"].sum()) if len(outcome.table) else 0.0},
        "runs": {"total": len(cases), "stored": len(outcome.table), "by_status": counts,
                 "duplicates_dropped": outcome.duplicates},
    })


def _design_table(all_cases: list[RunCase]) -> pd.DataFrame:
    keys = list(dict.fromkeys(k for rc in all_cases for k in rc.case.values))
    rows = [{"case_index": rc.case.index, "run_id": rc.run_id, "label": rc.case.label,
             **{k: rc.case.values.get(k, float("nan")) for k in keys}} for rc in all_cases]
    return pd.DataFrame(rows, columns=["case_index", "run_id", "label", *keys])


# ------------------------------------------------------------------------------ manifest


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _git_commit() -> dict[str, Any]:
    repo = Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True,
                              timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=repo,
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}
    return {"commit": head, "dirty": bool(dirty)}


def _versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {"python": platform.python_version(), "model": MODEL_VERSION}
    for dist in ("vdop-doe", "numpy", "scipy", "pandas", "pyarrow", "joblib", "SALib", "rerun-sdk", "numba",
                 "llvmlite", "PyYAML"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    return out


def _hashes(study: Study) -> dict[str, str]:
    """sha256 of the files the study reads: study, pump, speed table and measured trace."""
    hashes = {"study_file": file_digest(study.source), "pump_file": file_digest(study.pump_path)}
    context = study.hash_context()
    hashes.update({k: v for k, v in context.items() if k == "measured_sha256" and v})
    profile_hash = context["scenario"]["profile"].get("file_sha256")
    if profile_hash:
        hashes["profile_file"] = profile_hash
    return hashes


def _manifest(study: Study, layout: StudyLayout, started_at: str, argv: list[str] | None, backend: str,
              jobs: int) -> dict[str, Any]:
    return {
        "study": study.resolved(), "seed": study.seed, "hashes": _hashes(study), "versions": _versions(),
        "git": _git_commit(), "started_at": started_at, "argv": argv or sys.argv,
        "execution": {"backend": backend, "jobs": jobs, "host": platform.node()},
        "layout": {"runs": "runs.parquet", "design": "design.parquet", "timeseries": "timeseries/",
                   "records": "records/", "recordings": "recordings/", "study_recording": "study.rrd"},
    }


# ----------------------------------------------------------------------------- recording


def write_study_overview(study: Study, layout: StudyLayout, cases: list[RunCase], table: pd.DataFrame,
                         options: "OverviewOptions | None" = None) -> str:
    """study.rrd from the stored time series, streamed one run at a time; returns a note.

    Built from the store, so a resumed study's overview holds every finished run exactly once.
    """
    from . import recording

    options = options or OverviewOptions()
    colour = {rc.run_id: rc.case.colour_key for rc in cases}
    ok = table[table["status"] == "ok"]
    factor_keys = [f.key for f in study.factors]

    columns = recording.recorded_columns()   # half the stored columns: half the reading

    broken: list[str] = []

    def runs() -> Iterable[Any]:
        for run_id, label in zip(ok["run_id"], ok["label"]):
            path = layout.timeseries_path(run_id)
            if store.check_series(path, store.read_record(layout.record_path(run_id)) or {}):
                broken.append(run_id)            # corrupted since it was written: redone next time
                store.discard_run(layout, run_id)
                continue
            frame = pd.read_parquet(path, columns=columns)
            yield recording.RunSeries(run_id=run_id, label=label, timeseries=frame,
                                      colour_key=colour.get(run_id, 0.5))

    summary = recording.write_study_recording(
        layout.study_rrd, study_name=study.name, runs=runs(), run_table=table,
        properties={"design": study.design, "seed": study.seed, "factors": ", ".join(factor_keys),
                    "pump": study.pump_path.name},
        max_runs=options.max_runs, decimate_to=options.decimate_to,
        timeline=recording.SPEED_TIMELINE if isinstance(study.profile, SteadySpeeds) else recording.TIMELINE)
    note = f"{layout.study_rrd.name}: {summary.note}"
    if broken:
        note += (f"\n{len(broken)} run(s) with a corrupted stored time series left out and removed "
                 f"({', '.join(broken[:3])}{' ...' if len(broken) > 3 else ''}): the next run of the study redoes them")
    return note


@dataclass(frozen=True)
class OverviewOptions:
    """study.rrd size limits: at most ``max_runs`` runs, or every run cut to ``decimate_to`` samples."""

    max_runs: int = 200
    decimate_to: int | None = None
