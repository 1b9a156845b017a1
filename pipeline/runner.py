"""Run a study: the orchestration of one invocation, resume, and the study's summary files.

The runs to execute are planned (:mod:`pipeline.planning`), executed on a backend
(:mod:`pipeline.backends`; one run: :mod:`pipeline.worker`) with a progress line
(:mod:`pipeline.progress`).  Finished runs are skipped on the next invocation because their
records exist; ``runs.parquet`` is rebuilt from the records at the end of every invocation (also
after Ctrl-C or an error), so it never depends on worker count, completion order or on having
resumed.  The manifest (:mod:`pipeline.manifest`) and the overview recording ``study.rrd`` are
written here too.
"""
from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, TextIO

import pandas as pd

from model.params import get_value
from model.profiles import SteadySpeeds

from . import store
from .backends import Prestart, outcomes, workers_start
from .designs import RunCase
from .manifest import build_manifest, utc_now
from .planning import design_table, plan, probably_complete, unique_cases, workers_for
from .progress import Progress
from .store import StudyLayout
from .study import Study, check_runs
from .worker import RunTask, installed_versions

__all__ = ["StudyOutcome", "OverviewOptions", "run_checked", "run_study", "summary_lines", "write_study_overview",
           "RRD_PER_RUN_MAX"]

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

    @property
    def failed(self) -> pd.DataFrame:
        return self.table[self.table["status"] != "ok"]

    @property
    def missing(self) -> int:
        return self.total - len(self.table)


def run_study(study: Study, layout: StudyLayout, *, jobs: int | None = None, force: bool = False,
              rerun_failed: bool = False, backend: str = "loky", recordings: bool = True,
              rrd_per_run: bool | None = None, overview: OverviewOptions | None = None,
              progress: TextIO | None = sys.stderr, argv: list[str] | None = None,
              prestart: Prestart | None = None, scheduler: str | None = None,
              workers_write: bool = False, on_start: Callable[[], None] | None = None) -> StudyOutcome:
    """Execute the runs of ``study`` that are not done and rebuild its results folder.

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
        todo = plan(cases, records, force=force, rerun_failed=rerun_failed, timeout_s=study.timeout_s)
        scenario = study.simulation_scenario()
        dask = backend == "dask"
        owner = None if scheduler else os.getpid()      # a remote worker cannot watch this process
        versions = installed_versions() if dask else None
        tasks = [RunTask(rc, scenario, study.solver, study.solver_options, study.timeout_s, study.measured,
                         layout, per_run, owner, versions) for rc in todo]
        jobs = workers_for(jobs, len(tasks))           # no idle workers: at most one per run
        outcome = StudyOutcome(len(cases), 0, len(cases) - len(todo), pd.DataFrame(), 0.0,
                               duplicates=len(all_cases) - len(cases), archived=archived, restored=restored)
        meter = Progress(study.name, len(cases), outcome.skipped, progress) if progress else None
        manifest = build_manifest(study, layout, started_at, argv, backend, jobs)
        if dask:
            manifest["execution"].update(scheduler=scheduler or "local", workers_write=workers_write)
        start = workers_start(backend, prestart)    # loky: forked from the zygote or this process, or fresh
        if start:
            manifest["execution"]["workers_start"] = start
        if previous and previous.get("study") != store._jsonable(manifest["study"]):
            store.archive_manifest(layout, previous)        # another variant's manifest is kept too
        outcome.foreign = len(store.foreign_files(layout))
        store.write_manifest(layout, {**manifest, "complete": False})
        complete = False
        if on_start is not None:
            on_start()
        try:
            for result in outcomes(tasks, jobs, backend, layout, scheduler, workers_write, prestart):
                outcome.executed += 1
                if meter:
                    meter.update(result)
            complete = True
        except KeyboardInterrupt:
            outcome.interrupted = True
        finally:
            if prestart is not None:        # no worker stores a run once runs.parquet is being rebuilt
                prestart.close()
            _finish(study, layout, cases, outcome, complete, manifest, t0)
        if complete and recordings:  # rebuilt every time: cheap (<= max_runs runs) and never stale
            outcome.notes.append(write_study_overview(study, layout, cases, outcome.table, overview))
    return outcome


def run_checked(study: Study, layout: StudyLayout, *, overridden: bool = False, jobs: int | None = None,
                force: bool = False, rerun_failed: bool = False, backend: str = "loky",
                **options: Any) -> StudyOutcome:
    """:func:`run_study` of a study loaded without its design check (``load_study(...,
    expand=False)``, as ``vdop-doe run`` loads it).

    The workers start now and warm up while the design is checked (:func:`pipeline.study.check_runs`,
    which raises :class:`pipeline.study.StudyError`), expanded and planned, unless this very study
    finished last time (then there is most likely nothing to run); ``overridden`` (``--set`` was
    given), ``force`` and ``rerun_failed`` start them in any case.  They are closed whatever
    happens.  ``options`` are the other keywords of :func:`run_study`.
    """
    done_before = not (force or rerun_failed or overridden) and probably_complete(study, layout)
    workers = workers_for(jobs if jobs is not None else study.jobs, study.size)      # none idle
    prestart = None if done_before else Prestart(study, workers, backend)
    try:
        check_runs(study)
        return run_study(study, layout, jobs=jobs, force=force, rerun_failed=rerun_failed, backend=backend,
                         prestart=prestart, **options)
    finally:
        if prestart is not None:
            prestart.close()


def summary_lines(name: str, layout: StudyLayout | None, outcome: StudyOutcome) -> list[str]:
    """What ``vdop-doe run`` prints after a study ``name``: the counts, up to ten failed runs,
    archive and foreign-file notes, the outcome's notes and the results folder (``layout`` None:
    the study went into an object store)."""
    table = outcome.table
    ok = int((table["status"] == "ok").sum())
    lines = [f"{name}: {outcome.total} run(s): {ok} ok, {len(outcome.failed)} failed"
             + (f", {outcome.missing} not run" if outcome.missing else "")
             + f"; {outcome.executed} run now, {outcome.skipped} already done; {outcome.wall_s:.1f} s"]
    for row in outcome.failed.head(10).itertuples(index=False):
        lines.append(f"  failed: {row.label} [{row.status}] {row.message}")
    if len(outcome.failed) > 10:
        lines.append(f"  ... {len(outcome.failed) - 10} more in runs.parquet")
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
    unless ``force`` (editing the file, or ``--set``, is the same study: its old runs are archived)."""
    source = ((previous or {}).get("study") or {}).get("source")
    if source and source != str(study.source) and not force:
        raise store.OtherStudyError(
            f"{layout.root} holds the runs of another study file, {source}; allowed: --force to write "
            f"{study.source} into it (its runs are kept in archive/), or another name or --out")


def _finish(study: Study, layout: StudyLayout, cases: list[RunCase], outcome: StudyOutcome, complete: bool,
            manifest: dict[str, Any], t0: float) -> None:
    """Rebuild runs.parquet from the records (whatever happened) and close the manifest."""
    store.prune_superseded(layout)           # runs rerun now: their older copies leave the folder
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
        **manifest, "complete": complete and len(outcome.table) == len(cases), "finished_at": utc_now(),
        "timings": {"wall_s": outcome.wall_s, "runs_executed": outcome.executed, "runs_skipped": outcome.skipped,
                    "run_wall_time_sum_s": float(outcome.table["wall_time_s"].sum()) if len(outcome.table) else 0.0},
        "runs": {"total": len(cases), "stored": len(outcome.table), "by_status": counts,
                 "duplicates_dropped": outcome.duplicates},
    })


# ----------------------------------------------------------------------------- recording


def write_study_overview(study: Study, layout: StudyLayout, cases: list[RunCase], table: pd.DataFrame,
                         options: "OverviewOptions | None" = None) -> str:
    """study.rrd from the stored time series, streamed one run at a time; returns a note.

    Built from the store, so a resumed study's overview holds every finished run exactly once.
    With bands (the default) every ok run is read once, for the 5/50/95 % bands, beyond the
    ``max_runs`` overlaid; the note says how many runs are overlaid and what the bands are over.
    """
    from . import recording

    options = options or OverviewOptions()
    colour = {rc.run_id: rc.case.colour_key for rc in cases}
    ok = table[table["status"] == "ok"]
    factor_keys = [f.key for f in study.factors]

    columns = recording.recorded_columns()   # half the stored columns: half the reading

    broken: list[str] = []
    records = store.trusted_records(layout, list(ok["run_id"]))
    labels = dict(zip(ok["run_id"], ok["label"]))

    def runs() -> Iterable[Any]:
        unreadable: list[str] = []
        for run_id, arrays in store.iter_series(layout, list(ok["run_id"]), columns, records, unreadable):
            if arrays is None:
                broken.append(run_id)
                if run_id in unreadable and run_id in records:   # corrupted since it was written: redone next time
                    store.discard_unreadable(layout, records[run_id])
                continue
            yield recording.RunSeries(run_id=run_id, label=labels[run_id], timeseries=arrays,   # a frame if overlaid
                                      colour_key=colour.get(run_id, 0.5))

    # past max_runs the runs overlaid are cut to the bands' samples: a 20 000-run overview stays small
    overlay = None
    if options.decimate_to is None and len(ok) > options.max_runs:
        overlay = options.band_samples or recording.BAND_SAMPLES
    summary = recording.write_study_recording(
        layout.study_rrd, study_name=study.name, runs=runs(), run_table=table,
        properties={"design": study.design, "seed": study.seed, "factors": ", ".join(factor_keys),
                    "pump": study.pump_path.name},
        max_runs=options.max_runs, decimate_to=options.decimate_to, bands=options.bands, overlay_samples=overlay,
        **({} if options.band_samples is None else {"band_samples": options.band_samples}),
        timeline=recording.SPEED_TIMELINE if isinstance(study.profile, SteadySpeeds) else recording.TIMELINE)
    note = f"{layout.study_rrd.name}: {summary.note}"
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
