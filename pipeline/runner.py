"""Run a study: the orchestration of one invocation, resume, and the study's summary files.

The runs to execute are planned, executed on a backend and recorded by the execution service
(:mod:`pipeline.execution`; one run: :mod:`pipeline.worker`) with a progress line
(:mod:`pipeline.progress`), into a folder (:func:`run_study`) or an object store
(:func:`run_study_objectstore`).  Finished runs are skipped on the next invocation because their
records exist; ``runs.parquet`` is rebuilt from the records at the end of every invocation (also
after Ctrl-C or an error), so it never depends on worker count, completion order or on having
resumed.  The manifest (:mod:`pipeline.manifest`) and the overview recording ``study.rrd`` are
written here too.
"""
from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, TextIO

import pandas as pd

from model.profiles import SteadySpeeds

from . import cluster, execution, store
from .designs import RunCase
from .execution import Prestart
from .manifest import build_manifest, utc_now
from .overview_key import keep_overview_key, overview_key, unchanged_overview
from .planning import design_table, probably_complete, unique_cases, workers_for
from .progress import Progress, compile_note
from .store import StudyLayout
from .study import Study, check_runs
from .worker import installed_versions

__all__ = ["StudyOutcome", "OverviewOptions", "run_checked", "run_study", "run_study_objectstore", "summary_lines",
           "write_study_overview", "RRD_PER_RUN_MAX"]

RRD_PER_RUN_MAX = 50            # studies up to this size get one .rrd per run by default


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
    strict: bool = False        # `run --strict`: a run with warnings counts as failed

    @property
    def warned(self) -> pd.DataFrame:
        """The runs with status ok that have warnings (model.simulate.WARNINGS)."""
        table = store.with_warning_columns(self.table)
        return table[(table["status"] == "ok") & (table["n_warnings"] > 0)]

    @property
    def failed(self) -> pd.DataFrame:
        table = store.with_warning_columns(self.table)
        bad = table["status"] != "ok"
        if self.strict:
            bad |= table["n_warnings"] > 0
        return table[bad]

    @property
    def missing(self) -> int:
        return self.total - len(self.table)

    def count(self, _: Any = None) -> None:
        """One more run executed now (counted as each is stored: an error later keeps the count)."""
        self.executed += 1


def run_study(study: Study, layout: StudyLayout, *, jobs: int | None = None, force: bool = False,
              rerun_all: bool = False, rerun_failed: bool = False, backend: str = "loky", recordings: bool = True,
              rrd_per_run: bool | None = None, overview: OverviewOptions | None = None,
              progress: TextIO | None = sys.stderr, argv: list[str] | None = None,
              prestart: Prestart | None = None, scheduler: str | None = None,
              workers_write: bool = False, on_start: Callable[[], None] | None = None) -> StudyOutcome:
    """Execute the runs of ``study`` that are not done and rebuild its results folder.

    ``force`` lets another study file of the same name write into the folder (its runs that are
    the same runs -- the same run ids -- are kept and not run again, the others archived);
    ``rerun_all`` computes every run of the design again, finished ones too: a run's new result
    replaces its stored one once it is stored (an interrupted rerun keeps the rest as they were);
    ``rerun_failed`` runs the failed ones again.
    ``recordings`` False skips every .rrd; ``rrd_per_run`` None follows the study (default: per-run
    recordings when the study has <= RRD_PER_RUN_MAX runs); ``overview`` limits study.rrd;
    ``prestart`` the study's worker pool, started earlier (:class:`pipeline.backends.Prestart`;
    :func:`run_checked` starts it before the study is expanded); it is closed here.  ``backend`` "dask": on the
    cluster of ``scheduler`` (an address; None: a local cluster), whose workers send each run back
    for this process to store, or, with ``workers_write``, write into the folder themselves (it is
    then on a file system they share; :mod:`pipeline.cluster`).  ``on_start()`` is called once the
    study is planned and its manifest written, just before the first run is handed out.  KeyboardInterrupt is
    absorbed into ``interrupted=True`` after the results folder is made consistent; other errors
    propagate.
    """
    started_at, t0 = utc_now(), time.perf_counter()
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
        store.write_table(layout.design_parquet, design_table(all_cases))
        store.prune_superseded(layout)                     # a rerun's older copy, left by a kill
        records = store.trusted_records(layout, [rc.run_id for rc in cases], set_aside=True)
        dask = backend == "dask"
        tasks = execution.plan_tasks(study, cases, records, layout, rerun_all=rerun_all, rerun_failed=rerun_failed,
                                     write_rrd=per_run,
                                     owner_pid=None if scheduler else os.getpid(),   # a remote worker cannot watch it
                                     versions=installed_versions() if dask else None)
        jobs = workers_for(jobs, len(tasks))           # no idle workers: at most one per run
        outcome = StudyOutcome(len(cases), 0, len(cases) - len(tasks), pd.DataFrame(), 0.0,
                               duplicates=len(all_cases) - len(cases), archived=archived, restored=restored)
        meter = Progress(study.name, len(cases), outcome.skipped, progress, workers=jobs) if progress else None
        manifest = build_manifest(study, layout, started_at, argv, backend, jobs)
        if dask:
            manifest["execution"].update(scheduler=scheduler or "local", workers_write=workers_write)
        start = execution.workers_start(backend, prestart)    # loky: how its workers started
        if start:
            manifest["execution"]["workers_start"] = start
        if previous and previous.get("study") != store._jsonable(manifest["study"]):
            store.archive_manifest(layout, previous)        # another variant's manifest is kept too
        outcome.foreign = len(store.foreign_files(layout))
        store.write_manifest(layout, {**manifest, "complete": False})
        complete = False
        # a cold numba cache: the workers' first runs compile the solver (the cluster's workers
        # have caches of their own); said before the wait, not after it
        note = compile_note(study.solver) if meter and tasks and not dask else None
        if note:
            meter.note(note)
        if on_start is not None:
            on_start()
        try:
            ran = execution.run_tasks(tasks, jobs, backend, meter=meter, on_outcome=outcome.count, layout=layout,
                                      scheduler=scheduler, workers_write=workers_write, prestart=prestart)
            outcome.interrupted = ran.interrupted
            complete = not ran.interrupted
        finally:
            if prestart is not None:        # no worker stores a run once runs.parquet is being rebuilt
                prestart.close()
            stored = _finish(study, layout, cases, outcome, complete, manifest, t0)
        if complete and recordings:  # rebuilt whenever what it shows changed: never stale
            outcome.notes.append(write_study_overview(study, layout, cases, outcome.table, overview, stored))
    return outcome


def run_checked(study: Study, layout: StudyLayout, *, overridden: bool = False, jobs: int | None = None,
                force: bool = False, rerun_all: bool = False, rerun_failed: bool = False, backend: str = "loky",
                **options: Any) -> StudyOutcome:
    """:func:`run_study` of a study loaded without its design check (``load_study(...,
    expand=False)``, as ``vdop-doe run`` loads it).

    The workers start now and warm up while the design is checked (:func:`pipeline.study.check_runs`,
    which raises :class:`pipeline.study.StudyError`), expanded and planned, unless this very study
    finished last time (then there is most likely nothing to run); ``overridden`` (``--set`` was
    given), ``force``, ``rerun_all`` and ``rerun_failed`` start them in any case.  They are closed whatever
    happens.  ``options`` are the other keywords of :func:`run_study`.
    """
    done_before = not (force or rerun_all or rerun_failed or overridden) and probably_complete(study, layout)
    workers = workers_for(jobs if jobs is not None else study.jobs, study.size)      # none idle
    prestart = None if done_before else Prestart(study, workers, backend)
    try:
        check_runs(study)
        return run_study(study, layout, jobs=jobs, force=force, rerun_all=rerun_all, rerun_failed=rerun_failed,
                         backend=backend,
                         prestart=prestart, **options)
    finally:
        if prestart is not None:
            prestart.close()


def run_study_objectstore(study: Study, url: str, *, jobs: int | None = None, scheduler: str | None = None,
                          force: bool = False, rerun_all: bool = False, rerun_failed: bool = False,
                          progress: TextIO | None = sys.stderr, argv: list[str] | None = None) -> StudyOutcome:
    """:func:`run_study` into an object store on a Dask cluster (:mod:`pipeline.cluster`): the
    study's folder is ``url/<name>``, the workers put the runs there, this process puts
    design.parquet, runs.parquet and manifest.json.  No recordings (a viewer reads local files:
    copy the folder down and run the study there without ``--no-rrd`` to add them).  There is no
    lock in an object store: one study process per folder at a time.  The design check that
    ``load_study(..., expand=False)`` skipped comes first (:func:`pipeline.study.check_runs`, which
    raises ``StudyError``)."""
    check_runs(study)
    started_at, t0 = utc_now(), time.perf_counter()
    target = cluster.ObjectStore(f"{url}/{study.name}")
    all_cases = study.run_cases()
    cases = unique_cases(all_cases)
    jobs = jobs if jobs is not None else study.jobs
    layout = StudyLayout(Path(study.name))       # names only: nothing is written through it
    previous = json.loads(target.get("manifest.json") or b"null")
    source = ((previous or {}).get("study") or {}).get("source")
    if source and source != str(study.source) and not force:
        raise store.OtherStudyError(f"{target.url} holds the runs of another study file, {source}; allowed: --force "
                                    f"to write {study.source} into it (the runs both share are kept), or another "
                                    "name or --out")
    current = {rc.run_id for rc in cases}
    archived, restored = cluster.archive_and_restore(target, current)
    cluster.put_table(target, "design.parquet", design_table(all_cases))
    records = cluster.trusted_objects(target, [rc.run_id for rc in cases])
    tasks = execution.plan_tasks(study, cases, records, layout, rerun_all=rerun_all, rerun_failed=rerun_failed,
                                 owner_pid=None if scheduler else os.getpid(), versions=installed_versions(),
                                 store_url=target.url)
    workers = workers_for(jobs, len(tasks))
    outcome = StudyOutcome(len(cases), 0, len(cases) - len(tasks), pd.DataFrame(), 0.0,
                           duplicates=len(all_cases) - len(cases), archived=archived, restored=restored)
    meter = Progress(study.name, len(cases), outcome.skipped, progress, workers=workers) if progress else None
    manifest = build_manifest(study, layout, started_at, argv, "dask", workers)
    manifest["execution"].update(scheduler=scheduler or "local", workers_write=True, store=target.url)
    manifest["layout"] = {k: v for k, v in manifest["layout"].items() if k not in ("recordings", "study_recording")}
    cluster.put_manifest(target, {**manifest, "complete": False})
    complete = False
    try:        # each run's record lands in records as it is stored: runs.parquet without listing the store again
        ran = execution.run_tasks(tasks, workers, "dask", meter=meter, on_outcome=outcome.count, scheduler=scheduler,
                                  workers_write=True, records=records)
        outcome.interrupted = ran.interrupted
        complete = not ran.interrupted
    finally:
        outcome.table = execution.runs_table(study, cases, records)
        cluster.put_table(target, "runs.parquet", outcome.table)
        outcome.wall_s = time.perf_counter() - t0
        counts = outcome.table["status"].value_counts().to_dict() if len(outcome.table) else {}
        cluster.put_manifest(target, {
            **manifest, "complete": complete and len(outcome.table) == len(cases), "finished_at": utc_now(),
            "timings": {"wall_s": outcome.wall_s, "runs_executed": outcome.executed, "runs_skipped": outcome.skipped},
            "runs": {"total": len(cases), "stored": len(outcome.table), "by_status": counts,
                     "duplicates_dropped": outcome.duplicates}})
    outcome.notes.append(f"results in {target.url} (no recordings in an object store)")
    return outcome


def summary_lines(name: str, layout: StudyLayout | None, outcome: StudyOutcome) -> list[str]:
    """What ``vdop-doe run`` prints after a study ``name``: the counts, up to ten failed runs,
    archive and foreign-file notes, the outcome's notes and the results folder (``layout`` None:
    the study went into an object store)."""
    table = outcome.table
    warned, failed = outcome.warned, outcome.failed
    ok = int((table["status"] == "ok").sum()) - len(warned)
    counts = store.warning_counts(warned)
    with_warnings = "" if outcome.strict or warned.empty else \
        f", {len(warned)} with warnings ({', '.join(f'{n} {code}' for code, n in counts.items())})"
    strict = f" ({len(warned)} of them for their warnings: --strict)" if outcome.strict and len(warned) else ""
    lines = [f"{name}: {outcome.total} run(s): {ok} ok{with_warnings}, {len(failed)} failed{strict}"
             + (f", {outcome.missing} not run" if outcome.missing else "")
             + f"; {outcome.executed} run now, {outcome.skipped} already done; {outcome.wall_s:.1f} s"]
    for row in failed.head(10).itertuples(index=False):
        lines.append(f"  failed: {row.label} [{row.status if row.status != 'ok' else 'warnings: ' + row.warnings}] "
                     f"{row.message}")
    if len(failed) > 10:
        lines.append(f"  ... {len(failed) - 10} more in runs.parquet")
    if len(warned) and not outcome.strict:
        for row in warned.head(3).itertuples(index=False):
            lines.append(f"  warning: {row.label} [{row.warnings}] {row.message}")
        lines.append("  (runs with warnings ran outside the model's validity: "
                     + ("vdop-doe show " + str(layout.root) + " --status warnings lists them; " if layout else "")
                     + "--strict makes them failures)")
    if outcome.restored:
        lines.append(f"{outcome.restored} run(s) of this design taken back from archive/ (not run again)")
    if outcome.archived and layout is None:        # an object store: show and clean need a local copy
        lines.append(f"{outcome.archived} run(s) no longer in the design moved to archive/ (nothing deleted)")
    elif outcome.archived:
        lines.append(f"{outcome.archived} run(s) no longer in the design moved to archive/ (nothing deleted; "
                     f"vdop-doe show {layout.root} --all-runs lists them, vdop-doe clean {layout.root} "
                     "--keep-current removes them)")
    if outcome.foreign:
        lines.append(f"left alone: {outcome.foreign} file(s) in the run folders that vdop-doe did not write "
                     "(pd.read_parquet of timeseries/ reads any Parquet among them too)")
    lines.extend(outcome.notes)
    if layout is not None:
        lines.append(f"results: {layout.root}")
    return lines


def _check_same_study(study: Study, layout: StudyLayout, previous: dict[str, Any] | None, force: bool) -> None:
    """A results folder belongs to one study file: another file of the same ``name`` is refused
    unless ``force`` (editing the file, or ``--set``, is the same study: its old runs are archived).
    ``force`` recomputes nothing: the runs both files share are the same runs and stay."""
    source = ((previous or {}).get("study") or {}).get("source")
    if source and source != str(study.source) and not force:
        raise store.OtherStudyError(
            f"{layout.root} holds the runs of another study file, {source}; allowed: --force to write "
            f"{study.source} into it (the runs both share are kept, the others moved to archive/), or another "
            "name or --out")


def _finish(study: Study, layout: StudyLayout, cases: list[RunCase], outcome: StudyOutcome, complete: bool,
            manifest: dict[str, Any], t0: float) -> dict[str, dict[str, Any]]:
    """Rebuild runs.parquet from the records (whatever happened) and close the manifest; returns
    the trusted records."""
    store.prune_superseded(layout)           # runs rerun now: their older copies leave the folder
    records = store.trusted_records(layout, [rc.run_id for rc in cases])
    outcome.table = execution.runs_table(study, cases, records)
    store.write_table(layout.runs_parquet, outcome.table)
    outcome.wall_s = time.perf_counter() - t0
    counts = outcome.table["status"].value_counts().to_dict() if len(outcome.table) else {}
    store.write_manifest(layout, {
        **manifest, "complete": complete and len(outcome.table) == len(cases), "finished_at": utc_now(),
        "timings": {"wall_s": outcome.wall_s, "runs_executed": outcome.executed, "runs_skipped": outcome.skipped,
                    "run_wall_time_sum_s": float(outcome.table["wall_time_s"].sum()) if len(outcome.table) else 0.0},
        "runs": {"total": len(cases), "stored": len(outcome.table), "by_status": counts,
                 "duplicates_dropped": outcome.duplicates},
    })
    return records


# ----------------------------------------------------------------------------- recording


def write_study_overview(study: Study, layout: StudyLayout, cases: list[RunCase], table: pd.DataFrame,
                         options: "OverviewOptions | None" = None,
                         records: dict[str, dict[str, Any]] | None = None) -> str:
    """study.rrd from the stored time series, streamed one run at a time; returns a note.

    Built from the store, so a resumed study's overview holds every finished run exactly once.
    With bands (the default) every ok run is read once, for the 5/50/95 % bands, beyond the
    ``max_runs`` overlaid; the note says how many runs are overlaid and what the bands are over.
    Nothing is written when study.rrd is up to date (see "study.rrd, up to date?" below).
    ``records``: the trusted records of the runs, when the caller has just read them.
    """
    options = options or OverviewOptions()
    colour = {rc.run_id: rc.case.colour_key for rc in cases}
    ok = table[table["status"] == "ok"]
    ok_ids = list(ok["run_id"])
    factor_keys = [f.key for f in study.factors]

    broken: list[str] = []
    if records is None:
        records = store.trusted_records(layout, ok_ids)
    labels = dict(zip(ok["run_id"], ok["label"]))
    properties = {"design": study.design, "seed": study.seed, "factors": ", ".join(factor_keys),
                  "pump": study.pump_path.name}
    steady = isinstance(study.profile, SteadySpeeds)
    # past max_runs the runs overlaid are cut to the bands' samples: a 20 000-run overview stays small
    thinned = options.decimate_to is None and len(ok) > options.max_runs
    key = overview_key(study.name, properties, options, thinned, steady, table, ok_ids,
                       [colour.get(r, 0.5) for r in ok_ids], records, layout)
    kept = unchanged_overview(layout, key)
    if kept is not None:            # checked before rerun-sdk (a slow import) is imported
        return f"{layout.study_rrd.name} (up to date, not rewritten): {kept}"

    from . import recording

    columns = recording.recorded_columns()   # half the stored columns: half the reading
    timeline = recording.SPEED_TIMELINE if steady else recording.TIMELINE
    overlay = (options.band_samples or recording.BAND_SAMPLES) if thinned else None

    def runs() -> Iterable[Any]:
        unreadable: list[str] = []
        for run_id, arrays in store.iter_series(layout, ok_ids, columns, records, unreadable):
            if arrays is None:
                broken.append(run_id)
                if run_id in unreadable and run_id in records:   # corrupted since it was written: redone next time
                    store.discard_unreadable(layout, records[run_id])
                continue
            yield recording.RunSeries(run_id=run_id, label=labels[run_id], timeseries=arrays,   # a frame if overlaid
                                      colour_key=colour.get(run_id, 0.5))

    layout.study_rrd_key.unlink(missing_ok=True)      # study.rrd is about to change
    summary = recording.write_study_recording(
        layout.study_rrd, study_name=study.name, runs=runs(), run_table=table, properties=properties,
        max_runs=options.max_runs, decimate_to=options.decimate_to, bands=options.bands, overlay_samples=overlay,
        **({} if options.band_samples is None else {"band_samples": options.band_samples}),
        timeline=timeline)
    note = f"{layout.study_rrd.name}: {summary.note}"
    if not broken:      # a run left out now is redone next time, and the overview with it
        keep_overview_key(layout, key, summary.note)
    if broken:
        note += (f"\n{len(broken)} run(s) with a corrupted stored time series left out and removed "
                 f"({', '.join(broken[:3])}{' ...' if len(broken) > 3 else ''}): the next run of the study redoes them")
    return note


@dataclass(frozen=True)
class OverviewOptions:
    """study.rrd size limits: at most ``max_runs`` runs overlaid, or every run cut to ``decimate_to``
    samples; and the 5/50/95 % percentile bands over every ok run (``bands`` None: when there are
    two or more runs on one time grid, True: always, an error if the grid differs, False: never)
    at ``decimate_to`` or ``band_samples`` samples (None: the recording's default, 1000)."""

    max_runs: int = 200
    decimate_to: int | None = None
    bands: bool | None = None
    band_samples: int | None = None
