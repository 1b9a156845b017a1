"""Writing recordings: run and study ``.rrd`` files, their properties and markdown tables, and
the atomic save with the embedded default blueprint (layout: :mod:`pipeline.recording.layout`).

Two kinds of file share one layout:

* a **run recording** holds one run (written by the runner, inside joblib workers);
* a **study recording** holds many runs overlaid and the percentile bands over all of them
  (:mod:`pipeline.recording.bands`), streamed one run at a time so memory stays flat however many
  runs the study has.

Rerun is a view of the data, never its only copy: everything logged here is also in Parquet.

Notes
-----
rerun-sdk 0.41 quirks this module works around:

* A ``RecordingStream`` writes the ``.rrd`` footer only on ``disconnect()``, and a dropped stream
  is kept alive by the SDK until ``rerun.bindings.flush_and_cleanup_orphaned_recordings()`` runs.
* ``RecordingStream.save(path, default_blueprint=...)`` leaks its internal blueprint stream
  (about 0.7 MB per file); see :func:`_save_with_blueprint`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TypeVar

import numpy as np
import pandas as pd
import rerun as rr
import rerun.blueprint as rrb

from .bands import BAND_NAMES, BAND_PERCENTILES, BAND_SAMPLES, BandAccumulator, GridMismatchError, band_entity
from .layout import (
    _DEFAULT_LINE_WIDTH,
    _SERIES_STYLE,
    APPLICATION_ID,
    BAND_COLOUR,
    BAND_ROOT,
    BAND_WIDTHS,
    LEGEND_MAX_RUNS,
    SIGNALS,
    SPEED_TIMELINE,
    TEXT_ENTITY,
    TIMELINE,
    build_blueprint,
    check_timeseries,
    colour_rgb,
    decimation_indices,
    display_unit,
    display_values,
    entity_part,
    time_ns,
    timeline_of,
)

__all__ = [
    "TABLE_MAX_ROWS",
    "RecordingSummary",
    "RunSeries",
    "markdown_table",
    "properties_table",
    "write_rrd_atomically",
    "write_run_recording",
    "write_study_recording",
]

TABLE_MAX_ROWS = 500


@dataclass(frozen=True, eq=False)
class RunSeries:
    """One run as handed to :func:`write_study_recording`.

    Attributes
    ----------
    run_id : str
        Stable run id; sanitised into the entity path by :func:`entity_part`.
    label : str
        Readable series name, e.g. ``"spool.spring_rate x1.5"`` or ``"base"``.
    timeseries : pandas.DataFrame or Mapping[str, numpy.ndarray]
        Time series in SI units (docs/model.md, "Outputs and metrics") (needs ``time_s`` and the columns of :data:`SIGNALS`);
        a study recording also takes the columns as arrays (a frame is made only for a run it overlays:
        a 20 000-run study's bands would otherwise spend half their time in pandas).
    colour_key : float
        Position on the colour map in [0, 1], e.g. ``level_colour_key(level, n_levels)``.
    properties : Mapping[str, object] or None
        Run parameters and metrics, stored as a recording property of the study.
    """

    run_id: str
    label: str
    timeseries: pd.DataFrame | Mapping[str, np.ndarray]
    colour_key: float = 0.5
    properties: Mapping[str, object] | None = None


@dataclass(frozen=True)
class RecordingSummary:
    """What :func:`write_study_recording` put into the file.

    Attributes
    ----------
    path : Path
        The written ``.rrd`` file.
    runs_written : int
        Runs overlaid in the recording (each with its own series).
    runs_skipped : int
        Run-table rows whose run is not in the recording (beyond ``max_runs``, or without a time
        series, e.g. failed runs).
    decimated : bool
        True when at least one series was thinned to ``decimate_to`` samples.
    note : str
        One readable sentence saying the above, for the CLI summary.
    band_runs : int
        Runs the percentile bands are over (0: no bands).
    band_samples : int
        Samples of each band series (0: no bands).
    """

    path: Path
    runs_written: int
    runs_skipped: int
    decimated: bool
    note: str
    band_runs: int = 0
    band_samples: int = 0


def _format_cell(value: object) -> str:
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, (float, np.floating)):
        return "–" if not math.isfinite(value) else f"{value:.4g}"
    if value is None or (isinstance(value, str) and not value):
        return "–"
    return str(value).replace("|", "\\|").replace("\n", " ")


def _display_table(table: pd.DataFrame) -> pd.DataFrame:
    """Copy of ``table`` with unit-suffixed numeric columns in display units, unit in the header."""
    out = {}
    for column in table.columns:
        name, unit, scale = display_unit(str(column))
        values = table[column]
        if unit and pd.api.types.is_numeric_dtype(values) and not pd.api.types.is_bool_dtype(values):
            out[f"{name} [{unit}]"] = values.astype(np.float64) * scale
        else:
            out[str(column)] = values
    return pd.DataFrame(out, index=table.index)


def markdown_table(table: pd.DataFrame, *, max_rows: int = TABLE_MAX_ROWS) -> str:
    """A run table as a markdown table in display units, at most ``max_rows`` rows.

    Parameters
    ----------
    table : pandas.DataFrame
        One row per run; columns with a unit suffix (``_pa``, ``_rpm``, ...) are converted.
    max_rows : int
        Rows shown; a final line says how many more there are.

    Returns
    -------
    str
        GitHub-flavoured markdown.
    """
    shown = _display_table(table.head(max_rows))
    lines = [
        "| " + " | ".join(_format_cell(c) for c in shown.columns) + " |",
        "|" + "---|" * len(shown.columns),
    ]
    lines += ["| " + " | ".join(_format_cell(v) for v in row) + " |" for row in shown.itertuples(index=False)]
    if len(table) > max_rows:
        lines.append(f"\n… {len(table) - max_rows} more runs in `runs.parquet`.")
    return "\n".join(lines)


def properties_table(properties: Mapping[str, object]) -> pd.DataFrame:
    """One run's properties as a two-column (name, value) table in display units."""
    rows = []
    for key, value in properties.items():
        name, unit, scale = display_unit(str(key))
        if unit and isinstance(value, (int, float, np.number)) and not isinstance(value, (bool, np.bool_)):
            rows.append((f"{name} [{unit}]", float(value) * scale))
        else:
            rows.append((str(key), value))
    return pd.DataFrame(rows, columns=["name", "value"], dtype=object)


def _property_values(properties: Mapping[str, object]) -> rr.AnyValues | None:
    """Properties as ``rr.AnyValues``: numpy scalars unwrapped, None dropped, others as text."""
    values: dict[str, object] = {}
    for key, value in properties.items():
        if isinstance(value, np.generic):
            value = value.item()
        if value is None or isinstance(value, (bool, int, float, str)):
            values[str(key)] = value
        else:
            values[str(key)] = str(value)
    values = {k: v for k, v in values.items() if v is not None}
    return rr.AnyValues(**values) if values else None


# --------------------------------------------------------------------------------------------
# Logging
# --------------------------------------------------------------------------------------------


def _log_run(
    stream: rr.RecordingStream, run: RunSeries, max_samples: int | None = None
) -> bool:
    """Log one run's signals; return True if its series were decimated."""
    check_timeseries(run.timeseries, run.run_id)
    part = entity_part(run.run_id)
    rows = decimation_indices(len(run.timeseries), max_samples)
    time_s = run.timeseries["time_s"].to_numpy()[rows]
    speed = run.timeseries["engine_speed_rpm"].to_numpy()[rows]
    # steady studies have no time (NaN): engine speed is their only axis
    times = [rr.TimeColumn(TIMELINE, duration=time_ns(time_s))] if np.isfinite(time_s).all() else []
    if not times or np.all(np.diff(speed) >= 0.0):   # and a ramp: the thesis' P_g(n) view, one click away
        times.append(rr.TimeColumn(SPEED_TIMELINE, sequence=np.rint(speed).astype(np.int64)))
    colour = colour_rgb(run.colour_key)
    for signal in SIGNALS:
        entity = f"/{signal.entity}/{part}"
        suffix, width = _SERIES_STYLE.get(signal.entity, ("", _DEFAULT_LINE_WIDTH))
        stream.log(entity, rr.SeriesLines(names=run.label + suffix, colors=colour, widths=width), static=True)
        values = display_values(run.timeseries, signal.column)[rows]
        stream.send_columns(entity, indexes=times, columns=rr.Scalars.columns(scalars=values))
    return len(rows) < len(run.timeseries)


def _log_text(stream: rr.RecordingStream, markdown: str) -> None:
    stream.log(TEXT_ENTITY, rr.TextDocument(markdown, media_type=rr.MediaType.MARKDOWN), static=True)


def _send_property(stream: rr.RecordingStream, name: str, properties: Mapping[str, object]) -> None:
    values = _property_values(properties)
    if values is not None:
        stream.send_property(name, values)


T = TypeVar("T")


def write_rrd_atomically(
    path: Path,
    *,
    application_id: str,
    recording_id: str,
    blueprint: rrb.Blueprint,
    log: Callable[[rr.RecordingStream], T],
) -> T:
    """Open a stream on a temporary file next to ``path``, ``log`` into it, then move it in place.

    The project's one atomic writer (:func:`pipeline.store.atomic_write`) names and removes the
    temporary, so a killed writer's leftover is one that ``clean_temporaries`` deletes.  The streams
    are always disconnected (which writes the footer) before the move, and orphaned SDK recordings
    are cleaned up, so a long-lived worker process does not keep every stream it ever opened.  On
    error ``path`` is left untouched.
    """
    from ..store import atomic_write

    result: list[T] = []

    def write(tmp: Path) -> None:
        stream = rr.RecordingStream(application_id, recording_id=recording_id)
        blueprint_stream = None
        try:
            blueprint_stream = _save_with_blueprint(stream, tmp, blueprint, application_id)
            result.append(log(stream))
        finally:
            stream.disconnect()
            if blueprint_stream is not None:
                blueprint_stream.disconnect()
            del stream, blueprint_stream
            _cleanup_orphaned_recordings()

    atomic_write(Path(path), write)
    return result[0]


# rerun-sdk 0.41 `RecordingStream.save(path, default_blueprint=...)` builds the blueprint in a
# hidden in-memory stream that it never disconnects: memory grows with every saved file (orphan
# cleanup does not free it). We build that stream
# ourselves, with the same SDK calls, so we can disconnect it. Falls back to the public call if
# those internals move.
_OWN_BLUEPRINT_STREAM = all(
    (
        hasattr(rr.bindings, "new_blueprint"),
        hasattr(rr.bindings, "save"),
        hasattr(rr.RecordingStream, "_from_native"),
        hasattr(rrb.Blueprint, "_log_to_stream"),
    )
)


def _save_with_blueprint(
    stream: rr.RecordingStream, path: Path, blueprint: rrb.Blueprint, application_id: str
) -> rr.RecordingStream | None:
    """``stream.save(path, default_blueprint=blueprint)``; returns the blueprint stream to disconnect."""
    if not _OWN_BLUEPRINT_STREAM:
        stream.save(path, default_blueprint=blueprint)
        return None
    blueprint_stream = rr.RecordingStream._from_native(
        rr.bindings.new_blueprint(
            application_id=application_id, make_default=False, make_thread_default=False, default_enabled=True
        )
    )
    blueprint_stream.set_time("blueprint", sequence=0)
    blueprint._log_to_stream(blueprint_stream)
    rr.bindings.save(
        path=str(path),
        default_blueprint=blueprint_stream.memory_recording().storage,
        recording=stream.to_native(),
        write_footer=True,
    )
    return blueprint_stream


def _cleanup_orphaned_recordings() -> None:
    cleanup = getattr(rr.bindings, "flush_and_cleanup_orphaned_recordings", None)
    if cleanup is not None:
        cleanup()


# --------------------------------------------------------------------------------------------
# Public writers
# --------------------------------------------------------------------------------------------


def write_run_recording(
    path: str | Path,
    *,
    run_id: str,
    label: str,
    timeseries: pd.DataFrame,
    properties: Mapping[str, object] | None = None,
    application_id: str = APPLICATION_ID,
) -> Path:
    """Write one run to ``path`` as an ``.rrd`` with the study layout and default blueprint.

    Safe to call inside joblib workers: it uses its own ``RecordingStream`` (recording id =
    ``run_id``), never the global one, and writes atomically (temp file + ``os.replace``).

    Parameters
    ----------
    path : str or Path
        Destination ``.rrd`` file; parent folders are created.
    run_id : str
        Stable run id (recording id and entity path part).
    label : str
        Readable series name, e.g. ``"spool.spring_rate x1.5"``.
    timeseries : pandas.DataFrame
        Time series in SI units (docs/model.md, "Outputs and metrics").
    properties : Mapping[str, object] or None
        Run parameters and metrics; stored as recording property ``run`` and shown in the text
        panel (unit-suffixed keys in display units).
    application_id : str
        Rerun application id.

    Returns
    -------
    Path
        The written file.

    Raises
    ------
    ValueError
        If ``timeseries`` lacks a needed column.
    """
    path = Path(path)
    check_timeseries(timeseries, run_id)
    info = {"run_id": run_id, "label": label, **(properties or {})}
    run = RunSeries(run_id=run_id, label=label, timeseries=timeseries)

    def log(stream: rr.RecordingStream) -> None:
        stream.send_recording_name(label)
        _send_property(stream, "run", info)
        _log_text(stream, f"## {label}\n\n" + markdown_table(properties_table(info)))
        _log_run(stream, run)

    write_rrd_atomically(
        path,
        application_id=application_id,
        recording_id=str(run_id),
        blueprint=build_blueprint(text_title=label, show_legend=True, timeline=timeline_of(timeseries)),
        log=log,
    )
    return path


def write_study_recording(
    path: str | Path,
    *,
    study_name: str,
    runs: Iterable[RunSeries],
    run_table: pd.DataFrame,
    properties: Mapping[str, object] | None = None,
    max_runs: int = 200,
    decimate_to: int | None = None,
    bands: bool | None = None,
    band_samples: int = BAND_SAMPLES,
    overlay_samples: int | None = None,
    application_id: str = APPLICATION_ID,
    timeline: str = TIMELINE,
) -> RecordingSummary:
    """Write many runs overlaid into ONE ``.rrd``, with percentile bands over all of them.

    ``runs`` is consumed lazily, one run at a time, and nothing of a run's series is kept after it
    is logged except its values at the band grid (float32; spilled to a temporary file beside
    ``path`` past 64 MiB, :class:`~pipeline.recording.bands.BandAccumulator`), so memory stays
    flat however many runs there are.

    Size rule (deterministic):

    * ``decimate_to is None``: the first ``max_runs`` runs *in the order given* are overlaid;
      with bands every later run is read for the bands only, without bands it is not read
      (``runs`` is advanced by one extra item to tell whether any remain);
    * ``decimate_to`` set: every run is overlaid, each series thinned to at most ``decimate_to``
      evenly spaced samples; ``max_runs`` is not applied;
    * ``overlay_samples`` set (and ``decimate_to`` not): the first ``max_runs`` runs overlaid, each
      thinned to at most ``overlay_samples`` samples (a large study's overview stays small).

    Bands: the 5 %, 50 % and 95 % percentiles of every signal over *all* runs given, at each
    sample of their common grid thinned to ``decimate_to`` (when set) or ``band_samples``
    samples, logged at ``/bands/<signal>/p05|p50|p95`` and drawn in the signal's view.

    Parameters
    ----------
    path : str or Path
        Destination ``.rrd`` file; parent folders are created.
    study_name : str
        Recording name and id.
    runs : Iterable[RunSeries]
        The runs, in the order they should be kept (e.g. sorted run-table order).
    run_table : pandas.DataFrame
        One row per run (``run_id``, label, factor values, status, metrics), shown as markdown
        in the text panel; unit-suffixed columns are shown in display units.
    properties : Mapping[str, object] or None
        Study parameters, stored as recording property ``study``.
    max_runs : int
        Most runs overlaid when not decimating.
    decimate_to : int or None
        Samples per series when decimating; ``None`` to truncate at ``max_runs`` instead.
    bands : bool or None
        ``None`` (default): bands when at least two runs are given and they share one grid (a
        note says why not otherwise); ``True``: bands, and :class:`GridMismatchError` when the
        runs do not share one grid; ``False``: no bands.
    band_samples : int
        Most samples of the band grid when not decimating (default :data:`BAND_SAMPLES`).
    application_id : str
        Rerun application id.
    timeline : str
        The time line of the views (:data:`SPEED_TIMELINE` for steady studies).

    Returns
    -------
    RecordingSummary
        Runs overlaid and skipped, whether decimated, the bands' runs and samples, and a note.

    Raises
    ------
    GridMismatchError
        With ``bands=True``, when a run's time grid differs from the first run's.
    ValueError
        On a bad limit, a run given twice or a time series lacking a column.
    """
    path = Path(path)
    if max_runs < 1:
        raise ValueError(f"max_runs must be >= 1, got {max_runs}")
    if decimate_to is not None and decimate_to < 2:
        raise ValueError(f"decimate_to must be >= 2, got {decimate_to}")
    if band_samples < 2:
        raise ValueError(f"band_samples must be >= 2, got {band_samples}")
    n_table = len(run_table)
    show_legend = (n_table if decimate_to else min(n_table, max_runs)) <= LEGEND_MAX_RUNS

    def log(stream: rr.RecordingStream) -> RecordingSummary:
        stream.send_recording_name(study_name)
        written: set[str] = set()
        seen: set[str] = set()
        decimated = False
        band_note = ""
        accumulator = None
        if bands is not False:
            from ..store import _TMP_MARK   # a killed writer's leftover is removed as any temporary

            accumulator = BandAccumulator(decimate_to or band_samples, spill_dir=path.parent,
                                          spill_prefix=f".{path.name}-bands{_TMP_MARK}{os.getpid()}-")
        try:
            iterator = iter(runs)
            for run in iterator:
                if run.run_id in seen:
                    raise ValueError(f"run {run.run_id!r} given twice")
                seen.add(run.run_id)
                if decimate_to is not None or len(written) < max_runs:
                    if not isinstance(run.timeseries, pd.DataFrame):
                        run = replace(run, timeseries=pd.DataFrame(run.timeseries))
                    decimated |= _log_run(stream, run, decimate_to or overlay_samples)
                    stream.flush()  # else a fast producer queues the file writer's backlog in memory
                    run_info = {"run_id": run.run_id, "label": run.label, **(run.properties or {})}
                    _send_property(stream, f"run_{entity_part(run.run_id)}", run_info)
                    written.add(run.run_id)
                else:
                    check_timeseries(run.timeseries, run.run_id)
                if accumulator is not None:
                    try:
                        accumulator.add(run.run_id, run.timeseries)
                    except GridMismatchError as err:
                        if bands:
                            raise
                        accumulator.close()
                        accumulator, band_note = None, f"no percentile bands: {err}"
                if accumulator is None and decimate_to is None and len(written) >= max_runs:
                    break
            truncated = len(seen) > len(written) or (
                decimate_to is None and len(written) >= max_runs and next(iterator, None) is not None)
            band_runs = band_k = 0
            if accumulator is not None and (accumulator.n_runs >= 2 or (bands and accumulator.n_runs)):
                _log_bands(stream, accumulator)
                band_runs, band_k = accumulator.n_runs, len(accumulator.rows)
                band_note = _bands_note(band_runs, band_k, accumulator.n_samples)
        finally:
            if accumulator is not None:
                accumulator.close()
        skipped = int((~run_table["run_id"].astype(str).isin(written)).sum()) if "run_id" in run_table else 0
        note = _summary_note(len(written), skipped, truncated, max_runs, decimated, decimate_to or overlay_samples,
                             band_note)
        _send_property(
            stream,
            "study",
            {"study_name": study_name, **(properties or {}), "runs_written": len(written),
             "runs_skipped": skipped, "decimated": decimated, "band_runs": band_runs,
             "band_samples": band_k, "note": note},
        )
        _log_text(stream, f"## {study_name}\n\n{note}\n\n{markdown_table(run_table)}")
        return RecordingSummary(path, len(written), skipped, decimated, note, band_runs, band_k)

    return write_rrd_atomically(
        path,
        application_id=application_id,
        recording_id=study_name,
        blueprint=build_blueprint(text_title="Runs", show_legend=show_legend, timeline=timeline,
                                  bands=bands is not False),
        log=log,
    )


def _log_bands(stream: rr.RecordingStream, accumulator: BandAccumulator) -> None:
    """Log the percentile bands at ``/bands/<signal>/p05|p50|p95``, styled apart from the runs.

    Time lines as for a run (:func:`_log_run`): ``sim_time``, plus the engine-speed one for a
    steady study or a ramp, the latter only when every run has the same speeds.
    """
    times = [rr.TimeColumn(TIMELINE, duration=accumulator.band_time_ns)] if accumulator.timed else []
    speed = accumulator.speed_rpm
    if accumulator.same_speed and (not times or np.all(np.diff(speed) >= 0)):
        times.append(rr.TimeColumn(SPEED_TIMELINE, sequence=speed))
    values = accumulator.percentiles(BAND_PERCENTILES)
    for s, signal in enumerate(accumulator.signals):
        suffix, _ = _SERIES_STYLE.get(signal.entity, ("", _DEFAULT_LINE_WIDTH))
        for q, name in enumerate(BAND_NAMES):
            entity = band_entity(signal.entity, name)
            stream.log(entity, rr.SeriesLines(names=name + suffix, colors=BAND_COLOUR, widths=BAND_WIDTHS[name]),
                       static=True)
            stream.send_columns(entity, indexes=times, columns=rr.Scalars.columns(scalars=values[q, s]))


def _bands_note(runs: int, samples: int, grid: int) -> str:
    of = f" of {grid}" if samples < grid else ""
    return (f"5/50/95 % percentile bands over all {runs} run{'' if runs == 1 else 's'} at {samples}{of} samples "
            f"(/{BAND_ROOT}/<signal>/p05|p50|p95)")


def _summary_note(
    written: int, skipped: int, truncated: bool, max_runs: int, decimated: bool, decimate_to: int | None,
    band_note: str = "",
) -> str:
    parts = [f"{written} run{'' if written == 1 else 's'} overlaid"]
    if truncated:
        parts.append(f"only the first {max_runs} in run order (max_runs={max_runs})")
    if decimated:
        parts.append(f"series decimated to at most {decimate_to} samples")
    if band_note:
        parts.append(band_note)
    if skipped:
        parts.append(f"{skipped} run-table rows not overlaid (see runs.parquet)")
    return "; ".join(parts) + "."
