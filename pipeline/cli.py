"""``vdop-doe``: validate, expand, run, show and view design-of-experiments studies.

Thin commands: each parses its arguments, calls the module that owns the work
(:mod:`pipeline.study`, :mod:`pipeline.runner`, :mod:`pipeline.store`, :mod:`pipeline.recording`, ...)
and maps its errors to exit codes and one-line messages.
Exit codes: 0 all runs ok, 1 some runs failed, 2 bad input (nothing written), 3 environment
(read-only or full disk, unwritable --out, corrupt stored file, worker processes killed), 130
interrupted (Ctrl-C), 143 terminated (SIGTERM), 70 a bug in vdop-doe (the only case with a
traceback).
"""
from __future__ import annotations

import errno
import re
import signal
import sys
import traceback
from enum import Enum
from importlib import metadata
from pathlib import Path
from typing import Annotated, Optional

import pandas as pd
import typer
from typer.core import TyperGroup

from . import store, texts, usage
from .planning import run_matrix, unique_cases
from .store import CorruptFileError, LockError, PathError
from .study import MAX_RUNS, MAX_SAMPLES, Study, StudyError, load_study, parse_overrides

EXIT_OK, EXIT_FAILED_RUNS, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130
EXIT_ENVIRONMENT, EXIT_TERMINATED, EXIT_BUG = 3, 143, 70
_TERMINATED = []      # set by the SIGTERM handler: the interruption was a SIGTERM (exit 143)
_DISK_HINTS = {errno.ENOSPC: "the disk is full; free space and run the same command again (finished runs are kept)",
               errno.EDQUOT: "the disk quota is exceeded; free space and run the same command again",
               errno.EROFS: "the file system is read-only; allowed: a writable folder (--out)",
               errno.EACCES: "permission denied; allowed: a folder you may write (--out)",
               errno.EPERM: "operation not permitted; allowed: a folder you may write (--out)",
               errno.ENOTDIR: "a path component is a file, not a folder; allowed: a folder path (--out)"}


_UNWRITABLE = (errno.EROFS, errno.EACCES, errno.EPERM)   # a folder this process may read but not write


# the exceptions typer turns into its own message and exit code (a bad option value: exit 2);
# typer >= 0.29 parses with its own copy of click, whose exceptions all derive from the public
# typer.TyperException (click itself is not a dependency)
_USAGE_AND_EXITS = (typer.Exit, typer.Abort, typer.TyperException)


class _Commands(TyperGroup):
    """Every command's errors become exit codes a script can trust: an environment problem
    (OSError, a corrupt stored file, worker processes killed from outside) is one line and exit
    3, an interruption 130 (Ctrl-C) or 143 (SIGTERM); anything else is a bug: its traceback, a
    hint to report it, exit 70."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        """typer's main, its usage errors one line (:func:`pipeline.usage.usage_line`, exit 2) and
        a closed stdout pipe a quiet exit 141 (:mod:`pipeline.usage`)."""
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode, **extra)
        argv = list(sys.argv[1:] if args is None else args)
        watch = usage.StdoutWatch()
        try:
            code = super().main(argv, prog_name, complete_var, standalone_mode=False, **extra)
        except typer.TyperException as err:         # click's usage errors: a bad option value, ...
            line = usage.usage_line(err, argv, self)
            if line is not None:
                typer.echo(line, err=True)
            code = EXIT_BAD_INPUT if isinstance(err, typer.BadParameter) or hasattr(err, "ctx") else err.exit_code
        except typer.Abort:
            typer.echo("aborted", err=True)
            code = EXIT_FAILED_RUNS
        except SystemExit as err:       # rich's and typer's end for a closed stdout: exit 1
            if err.code == 1 and watch.pipe_closed():
                usage.quiet_closed_pipes()
                err.code = usage.EXIT_BROKEN_PIPE
            code = err.code
        sys.exit(code if isinstance(code, int) else EXIT_OK)

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except _USAGE_AND_EXITS:
            raise
        except KeyboardInterrupt:
            typer.echo("interrupted", err=True)
            raise typer.Exit(EXIT_TERMINATED if _TERMINATED else EXIT_INTERRUPTED) from None
        except BrokenPipeError as err:
            if usage.quiet_closed_pipes():      # stdout's (or stderr's) reader is gone (`| head`): end quietly
                raise typer.Exit(usage.EXIT_BROKEN_PIPE) from None
            typer.echo(f"error: {_os_error(err)}", err=True)       # another pipe or socket
            raise typer.Exit(EXIT_ENVIRONMENT) from None
        except CorruptFileError as err:
            typer.echo(f"error: {err}", err=True)
            raise typer.Exit(EXIT_ENVIRONMENT) from None
        except OSError as err:
            typer.echo(f"error: {_os_error(err)}", err=True)
            raise typer.Exit(EXIT_ENVIRONMENT) from None
        except Exception as err:  # noqa: BLE001 - a bug: shown in full
            lost = _lost_workers(err)
            if lost:
                typer.echo(f"error: {lost}", err=True)
                raise typer.Exit(EXIT_ENVIRONMENT) from None
            traceback.print_exc()
            typer.echo("this is a bug in vdop-doe: please report it with the command line and the traceback "
                       "above (finished runs are kept)", err=True)
            raise typer.Exit(EXIT_BUG) from None


def _lost_workers(err: BaseException) -> str | None:
    """The message for a study whose worker processes were lost (killed from outside -- by the
    out-of-memory killer, say -- or crashed; the pool they are in cannot go on), else None."""
    pool = sys.modules.get("concurrent.futures.process")      # loaded wherever a process pool ran
    if pool is None or not isinstance(err, pool.BrokenProcessPool):
        return None
    codes = next((line.strip() for line in str(err).splitlines() if "exit codes" in line), "")
    return ("a worker process ended unexpectedly: it was killed (out of memory?) or crashed"
            + (f" ({codes.rstrip('.')})" if codes else "")
            + "; finished runs are kept: run the same command again to go on")


def _os_error(err: OSError) -> str:
    where = f"{err.filename}: " if err.filename else ""
    hint = _DISK_HINTS.get(err.errno)
    return f"{where}{err.strerror or err}" + (f" ({hint})" if hint else "")


app = typer.Typer(cls=_Commands, no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False,
                  help="Batch design-of-experiments runs of the VDOP model (Celebi 2013).")


def _version(value: bool) -> None:
    if value:
        try:
            version = metadata.version("vdop-doe")
        except metadata.PackageNotFoundError:       # the sources, not installed
            version = "unknown (not installed: pip install -e .)"
        typer.echo(f"vdop-doe {version}")
        raise typer.Exit(EXIT_OK)


@app.callback()
def _main(version: Annotated[bool, typer.Option("--version", is_eager=True, callback=_version,
                                                help="Print the package version and exit.")] = False) -> None:
    """Batch design-of-experiments runs of the VDOP model (Celebi 2013)."""

class Backend(str, Enum):
    loky = "loky"
    dask = "dask"


StudyFile = Annotated[Path, typer.Argument(help="Study file (YAML), e.g. configs/springs.yaml.")]
MaxRuns = Annotated[int, typer.Option("--max-runs", min=1, help="Largest design accepted, in runs "
                                                             "(refused before any case is built).")]
MaxSamples = Annotated[int, typer.Option("--max-samples", min=2, help="Most output samples per run "
                                                                     "(duration_s x output_rate_hz).")]
StudyFolder = Annotated[Path, typer.Argument(help="Study results folder, e.g. results/springs.")]
SetOption = Annotated[Optional[list[str]], typer.Option(
    "--set", help="Override a study key, KEY=VALUE (VALUE read as YAML), e.g. "
                  "--set 'scenario.profile={kind: steady, speeds_rpm: [3000]}'. Repeatable.")]


def _fail(message: str) -> typer.Exit:
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(EXIT_BAD_INPUT)


def _load(path: Path, sets: list[str] | None, expand: bool = True, max_runs: int = MAX_RUNS,
          max_samples: int = MAX_SAMPLES) -> Study:
    try:
        return load_study(path, parse_overrides(sets or []), expand=expand, max_runs=max_runs, max_samples=max_samples)
    except StudyError as err:
        raise _fail(str(err)) from None


@app.command()
def validate(study_file: StudyFile, set_: SetOption = None, max_runs: MaxRuns = MAX_RUNS,
             max_samples: MaxSamples = MAX_SAMPLES) -> None:
    """Check a study file as a whole; runs nothing."""
    study = _load(study_file, set_, max_runs=max_runs, max_samples=max_samples)
    n = len(unique_cases(study.run_cases()))
    typer.echo(f"{study_file}: ok: study {study.name!r}, design {study.design}, "
               f"{len(study.factors)} factor(s), {n} run(s), solver {study.solver}")


@app.command()
def expand(study_file: StudyFile, set_: SetOption = None, max_runs: MaxRuns = MAX_RUNS,
           max_samples: MaxSamples = MAX_SAMPLES) -> None:
    """Print the run matrix and its size; runs nothing."""
    study = _load(study_file, set_, max_runs=max_runs, max_samples=max_samples)
    all_cases = study.run_cases()
    cases = unique_cases(all_cases)
    frame = run_matrix(cases)
    with pd.option_context("display.max_rows", None, "display.max_columns", None, "display.width", 200):
        typer.echo(frame.to_string(index=False))
    dupes = len(all_cases) - len(cases)
    typer.echo(f"{len(cases)} run(s) (design {study.design}, {len(study.factors)} factor(s)"
               + (f", {dupes} duplicate row(s) merged" if dupes else "") + ")")


@app.command()
def run(
    study_file: StudyFile,
    jobs: Annotated[Optional[int], typer.Option("--jobs", "-j", help="Parallel workers (default: the study's jobs; -1 all cores).")] = None,
    out: Annotated[Optional[str], typer.Option("--out", help="Results root instead of ./results; with --backend dask also a URL the workers write into: file:///shared/path or s3://bucket/prefix.")] = None,
    force: Annotated[bool, typer.Option("--force", help="Let another study file of the same name write into its folder (the runs both share are kept, not run again; the others move to archive/).")] = False,
    rerun_all: Annotated[bool, typer.Option("--rerun-all", help="Compute every run again, finished ones too; each new result replaces the stored one once it is stored (an interrupted rerun keeps the rest).")] = False,
    rerun_failed: Annotated[bool, typer.Option("--rerun-failed", help="Run failed runs again.")] = False,
    no_rrd: Annotated[bool, typer.Option("--no-rrd", help="Write no Rerun recordings.")] = False,
    rrd_per_run: Annotated[bool, typer.Option("--rrd-per-run", help="One .rrd per run even for > 50 runs.")] = False,
    rrd_max_runs: Annotated[int, typer.Option("--rrd-max-runs", min=1,
                                              help="Runs overlaid in study.rrd (the first N in design order).")] = 200,
    rrd_decimate: Annotated[Optional[int], typer.Option("--rrd-decimate", min=2,
                                                        help="Overlay every run, each cut to N samples.")] = None,
    backend: Annotated[Backend, typer.Option("--backend", help="Parallel backend.")] = Backend.loky,
    scheduler: Annotated[Optional[str], typer.Option("--scheduler", help="With --backend dask: the address of a running `dask scheduler`, e.g. tcp://HOST:8786 (default: a local cluster).")] = None,
    set_: SetOption = None,
    max_runs: MaxRuns = MAX_RUNS,
    max_samples: MaxSamples = MAX_SAMPLES,
    strict: Annotated[bool, typer.Option("--strict", help="A run with warnings (outside the model's validity: "
                                                         "runs.parquet's warnings column) counts as failed: exit 1.")] = False,
) -> None:
    """Run a study; finished runs are skipped, so an interrupted study resumes."""
    _TERMINATED.clear()
    signal.signal(signal.SIGTERM, _on_sigterm)     # SIGTERM is Ctrl-C: summary, runs.parquet, exit 143
    study = _load(study_file, set_, expand=False, max_runs=max_runs, max_samples=max_samples)
    if jobs is not None and not (jobs >= 1 or jobs == -1):
        raise _fail(f"--jobs: got {jobs}; allowed: an integer >= 1, or -1 for all cores")
    from .cluster import StoreURLError, split_out   # no dask imported until a cluster is used
    # the run machinery (the model, numba, scipy: ~0.5-1 s) loads only for the command that runs
    from .runner import OverviewOptions, run_checked, run_study_objectstore, summary_lines

    if scheduler is not None and backend is not Backend.dask:
        raise _fail(f"--scheduler {scheduler}: allowed only with --backend dask")
    if scheduler is not None and not _SCHEDULER.match(scheduler):
        raise _fail(f"--scheduler: got {scheduler!r}; allowed: a scheduler address such as tcp://HOST:8786")
    try:
        out_path, store_url = split_out(out)
    except StoreURLError as err:
        raise _fail(str(err)) from None
    workers_write = out is not None and "://" in out
    if workers_write and backend is not Backend.dask:
        raise _fail(f"--out {out}: a URL is written by Dask workers; allowed: --backend dask, or a folder path")
    layout = None
    if store_url is None:
        try:
            layout = store.study_layout(store.results_root(out_path), study.name)
        except PathError as err:
            raise _fail(f"{study_file}: {err}") from None
    try:
        if layout is None:      # --out s3://bucket/prefix: the workers put the runs into the object store
            outcome = run_study_objectstore(study, store_url, jobs=jobs, scheduler=scheduler, force=force,
                                            rerun_all=rerun_all, rerun_failed=rerun_failed, argv=sys.argv)
        else:
            outcome = run_checked(study, layout, overridden=bool(set_), jobs=jobs, force=force,
                                  rerun_all=rerun_all, rerun_failed=rerun_failed, backend=backend.value,
                                  recordings=not no_rrd, rrd_per_run=rrd_per_run or None,
                                  overview=OverviewOptions(max_runs=rrd_max_runs, decimate_to=rrd_decimate),
                                  argv=sys.argv, scheduler=scheduler, workers_write=workers_write)
    except (StudyError, LockError, StoreURLError) as err:
        raise _fail(str(err)) from None
    except _cluster_errors() as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(EXIT_ENVIRONMENT) from None
    outcome.strict = strict
    for line in summary_lines(study.name, layout, outcome):
        typer.echo(line)
    _exit_for(outcome)


_SCHEDULER = re.compile(r"^(tcp|tls|inproc|ucx|ws|wss)://\S+$")


def _cluster_errors() -> tuple[type[BaseException], ...]:
    """A cluster that cannot be reached or has no workers, and workers of other versions: one
    line, exit 3 (an environment problem; the study file is fine)."""
    from .cluster import ClusterError, VersionMismatch

    return ClusterError, VersionMismatch


def _exit_for(outcome) -> None:
    if outcome.interrupted:
        typer.echo(("terminated" if _TERMINATED else "interrupted")
                   + ": finished runs are saved; run the same command again to resume", err=True)
        raise typer.Exit(EXIT_TERMINATED if _TERMINATED else EXIT_INTERRUPTED)
    raise typer.Exit(EXIT_FAILED_RUNS if len(outcome.failed) else EXIT_OK)


def _on_sigterm(signum, frame) -> None:
    """SIGTERM handled like Ctrl-C (the study loop absorbs the KeyboardInterrupt), remembered for
    the exit code; a second one while the results are written is ignored."""
    if not _TERMINATED:
        _TERMINATED.append(signum)
        raise KeyboardInterrupt


def _layout(folder: Path) -> store.StudyLayout:
    try:
        return store.layout_of(folder)
    except PathError as err:
        raise _fail(str(err)) from None


@app.command()
def show(
    folder: StudyFolder,
    all_columns: Annotated[bool, typer.Option("--all", help="Every column, in SI units.")] = False,
    all_runs: Annotated[bool, typer.Option("--all-runs", help="Also the runs no longer in the design "
                                                             "(kept in archive/), with a column in_design.")] = False,
    head: Annotated[Optional[int], typer.Option("--head", min=0, help="Only the first N rows (after --status "
                                                                      "and --sort).")] = None,
    sort: Annotated[Optional[str], typer.Option("--sort", help="Sort by this column (-COL: descending), e.g. "
                                                               "--sort=-max_gallery_pressure_bar.")] = None,
    status: Annotated[Optional[str], typer.Option("--status", help="Only the runs of this status (ok, failed, "
                                                                   "timeout, chattering, invalid), or warnings: "
                                                                   "the runs with warnings.")] = None,
    all_rows: Annotated[bool, typer.Option("--all-rows", help=f"Every row, even above {texts.SHOW_MAX_ROWS} "
                                                              "(else a summary).")] = False,
) -> None:
    """Print the metrics table of a study (pressures in bar unless --all); above 200 rows a
    summary instead, unless --head, --status or --all-rows."""
    layout = _layout(folder)
    table = store.all_runs(layout) if all_runs else store.read_table(layout.runs_parquet)
    try:
        text = texts.show_text(table, all_columns=all_columns, all_runs=all_runs, head=head, sort=sort,
                               status=status, all_rows=all_rows, folder=layout.root)
    except texts.ShowError as err:
        raise _fail(f"{layout.root}: {err}") from None
    typer.echo(text)


@app.command()
def clean(
    folder: StudyFolder,
    keep_current: Annotated[bool, typer.Option("--keep-current", help="Remove only the archived runs "
                                                                     "(no longer in the design).")] = False,
) -> None:
    """Delete what vdop-doe wrote in a study folder (or only its archive); says what and how much."""
    layout = _layout(folder)
    try:
        with store.study_lock(layout):
            done = store.clean(layout, keep_current=keep_current)
    except LockError as err:
        raise _fail(str(err)) from None
    typer.echo(texts.clean_line(layout.root, done, keep_current=keep_current))


@app.command()
def verify(folder: StudyFolder) -> None:
    """Check every stored file of a study against its record (size, checksum, decoding); broken
    runs lose their files so that the next run redoes them.  A folder that cannot be written is
    checked and reported, not repaired.  Exit 0 all sound, 3 something broken."""
    layout = _layout(folder)
    repaired = True
    try:
        with store.study_lock(layout):
            found = store.verify(layout)
    except LockError as err:
        raise _fail(str(err)) from None
    except OSError as err:
        if err.errno not in _UNWRITABLE:
            raise
        # reading needs no lock: nobody can write there either (read-only), or it is another's folder
        typer.echo(f"note: {layout.root}: {err.strerror or err}: checked without repairing (nothing is written "
                   "here; verify where the folder can be written repairs)", err=True)
        found, repaired = store.verify(layout, repair=False), False
    lines, sound = texts.verify_lines(layout.root, found, repaired=repaired)
    for line in lines:
        typer.echo(line)
    raise typer.Exit(EXIT_OK if sound else EXIT_ENVIRONMENT)


@app.command()
def view(
    folder: StudyFolder,
    run_id: Annotated[Optional[str], typer.Option("--run", help="A run id (or unique prefix) instead of the study overview.")] = None,
) -> None:
    """Open the study's Rerun recording (or one run's) in the viewer."""
    layout = _layout(folder)
    from . import recording  # imported here: rerun is slow to import and only this command needs it
    try:
        path = recording.recording_to_view(layout, run_id)
    except recording.NoRecordingError as err:
        raise _fail(str(err)) from None
    typer.echo(recording.open_viewer(path))


@app.command()
def stability(
    pump_file: Annotated[Path, typer.Argument(help="Pump file (YAML), e.g. configs/pumps/reference.yaml.")],
    speeds: Annotated[Optional[str], typer.Option("--speeds", help="Engine speeds [rpm], comma-separated, e.g. 800,1500,3000 (default: 500 rpm to the pump's speed limit in 12 steps).")] = None,
    format_: Annotated[str, typer.Option("--format", help="table (bar), or csv / json (SI).")] = "table",
) -> None:
    """Eigenvalues of the loop linearised at each speed's static equilibrium: frequency, damping
    ratio, stable or not (no time integration; docs/model.md, "Linear stability")."""
    from model.params import ParameterError, load_pump

    from .stability import FORMATS, SpeedsError, StabilityReport, parse_speeds

    if format_ not in FORMATS:
        raise _fail(f"--format: got {format_!r}; allowed: {', '.join(FORMATS)}")
    try:
        pump = load_pump(pump_file)
        speed_list = parse_speeds(speeds, pump)
    except (ParameterError, SpeedsError) as err:
        raise _fail(str(err)) from None
    typer.echo(StabilityReport(pump, speed_list).render(format_))


@app.command()
def calibrate(
    calibration_file: Annotated[Path, typer.Argument(help="Calibration file (YAML), e.g. configs/calibration/thesis.yaml.")],
    jobs: Annotated[Optional[int], typer.Option("--jobs", "-j", help="Parallel workers (default: the file's jobs).")] = None,
    out: Annotated[Optional[Path], typer.Option("--out", help="Results root instead of ./results.")] = None,
    write_pump: Annotated[Optional[Path], typer.Option("--write-pump", help="Also write the fitted pump file here.")] = None,
) -> None:
    """Fit pump parameters to targets (bounded least squares, several starts); writes the fitted
    pump file and a fit report under results/<name>/."""
    from . import calibrate as cal_mod   # scipy.optimize and the fit code load only for this command

    try:
        cal = cal_mod.load_calibration(calibration_file)
    except StudyError as err:
        raise _fail(str(err)) from None
    if jobs is not None and not (jobs >= 1 or jobs == -1):
        raise _fail(f"--jobs: got {jobs}; allowed: an integer >= 1, or -1 for all cores")
    try:
        root = store.study_layout(store.results_root(out), cal.name).root
    except PathError as err:
        raise _fail(f"{calibration_file}: {err}") from None
    try:
        result = cal_mod.calibrate(cal, root, jobs=jobs, progress=sys.stderr)
    except LockError as err:
        raise _fail(str(err)) from None
    except KeyboardInterrupt:
        typer.echo("interrupted: finished runs are saved; run the same command again to resume", err=True)
        raise typer.Exit(EXIT_INTERRUPTED) from None
    paths = cal_mod.write_outputs(result, root, write_pump)
    for line in texts.calibration_lines(cal, result, paths):
        typer.echo(line)
    raise typer.Exit(EXIT_OK)


@app.command()
def analyze(
    folder: StudyFolder,
    metric: Annotated[Optional[list[str]], typer.Option("--metric", "-m", help="A metric of runs.parquet (repeatable; default: every metric some run defines).")] = None,
    resamples: Annotated[int, typer.Option("--resamples", help="Bootstrap resamples of the confidence intervals.")] = 100,
    conf: Annotated[float, typer.Option("--conf", help="Confidence level of the intervals.")] = 0.95,
    seed: Annotated[Optional[int], typer.Option("--seed", help="Bootstrap seed (default: the study's seed).")] = None,
    width: Annotated[float, typer.Option("--width", help="CI width the convergence verdict asks for.")] = 0.1,
    drop_undefined: Annotated[bool, typer.Option("--drop-undefined", help="Given-sample designs: analyse a metric on the runs where it is defined.")] = False,
    no_timeseries: Annotated[bool, typer.Option("--no-timeseries", help="Skip the time-resolved indices (saltelli, morris).")] = False,
    drop_failed: Annotated[bool, typer.Option("--drop-failed", help="Analyse the design without its failed runs: given samples lose those runs, saltelli each base sample's block, morris each trajectory that holds one.")] = False,
    max_drop: Annotated[Optional[float], typer.Option("--max-drop", help="With --drop-failed: refuse when more than this share of the runs would be dropped (default 0.1).")] = None,
    out: Annotated[Optional[Path], typer.Option("--out", help="Write the sensitivity files into this folder instead of the study folder (which is then only read).")] = None,
) -> None:
    """Sensitivity indices of a finished study, the method chosen by its design; writes
    sensitivity.parquet (+ convergence.parquet, sensitivity_timeseries.parquet, sensitivity.rrd)."""
    from .analysis import AnalysisError, AnalysisOptions, analyze_study
    from .analysis.summary import summary_text

    if max_drop is not None and not drop_failed:    # a share of nothing: the user meant --drop-failed
        raise _fail(f"--max-drop {max_drop:g}: allowed only with --drop-failed")
    options = AnalysisOptions(metrics=tuple(metric) if metric else None, resamples=resamples, conf_level=conf,
                              seed=seed, width=width, drop_undefined=drop_undefined,
                              time_resolved=not no_timeseries, drop_failed=drop_failed, out=out,
                              **({} if max_drop is None else {"max_drop": max_drop}))
    try:
        result = analyze_study(folder, options)
    except AnalysisError as err:
        raise _fail(str(err)) from None
    typer.echo(summary_text(result))


@app.command()
def report(
    folder: StudyFolder,
    open_: Annotated[bool, typer.Option("--open", help="Open the page in a web browser afterwards.")] = False,
    no_analyze: Annotated[bool, typer.Option("--no-analyze", help="Do not run the sensitivity analysis when it is missing.")] = False,
    out: Annotated[Optional[Path], typer.Option("--out", help="Write report.html (and an analysis it runs) into this folder instead of the study folder (which is then only read).")] = None,
) -> None:
    """One self-contained HTML page of a study (report.html in its folder): traces against speed or
    time, sensitivity, the design-space map, the base pump's steady curves and the runs table."""
    from .analysis import AnalysisError
    from .report import build_report

    try:
        path = build_report(folder, analyze=not no_analyze, out=out)
    except (FileNotFoundError, PathError, AnalysisError) as err:
        raise _fail(str(err)) from None
    typer.echo(f"report: {path}")
    if open_:
        import webbrowser

        if not webbrowser.open(path.resolve().as_uri()):
            typer.echo(f"no browser here; open {path} on a machine with one")


@app.command()
def params(
    pump_file: Annotated[Optional[Path], typer.Argument(help="Pump file (YAML) whose values the table shows (default: configs/pumps/reference.yaml).")] = None,
    key: Annotated[Optional[str], typer.Option("--key", help="Only this key of a pump or study file, e.g. spool.spring_rate.")] = None,
) -> None:
    """Every key of a pump file and a study file: meaning, SI unit, the pump's value, allowed
    values, default and the thesis equation it enters (the table of docs/parameters.md)."""
    from model.params import ParameterError, load_pump

    from . import parameters

    path = parameters.REFERENCE_PUMP if pump_file is None else pump_file
    if pump_file is None and not path.is_file():
        raise _fail(f"{path}: not found (an installed vdop-doe ships no configs/); allowed: a pump file, "
                    "vdop-doe params PUMP.yaml")
    try:
        rows = parameters.all_rows(load_pump(path))
    except ParameterError as err:
        raise _fail(str(err)) from None
    if key is None:
        typer.echo(parameters.text_table(rows, width=40))
        return
    try:
        found = parameters.find_row(key, rows)
    except parameters.KeyNotFound:
        close = parameters.close_keys(key, rows)
        hint = f" (did you mean {', '.join(close)}?)" if close else " (vdop-doe params lists them)"
        raise _fail(f"--key: got {key!r}; allowed: a key of a pump or study file{hint}") from None
    typer.echo(parameters.text_table(found))


if __name__ == "__main__":
    app()
