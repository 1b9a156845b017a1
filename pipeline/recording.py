"""Rerun ``.rrd`` recordings of simulated runs, with an embedded default blueprint.

Two kinds of file share one layout:

* a **run recording** holds one run (written by the runner, inside joblib workers);
* a **study recording** holds many runs overlaid, streamed one run at a time so memory stays
  flat however many runs the study has.

Entities are signal-first, ``/<signal>/<run>``, so that a view with ``origin="/<signal>"``
overlays every run of that signal. Values are logged in display units (bar, L/min, pu, rpm, W),
converted once here from the SI columns of the time series (docs/model.md, "Outputs and metrics"). The time line
``sim_time`` is the simulated time as integer-nanosecond durations.

Rerun is a view of the data, never its only copy: everything logged here is also in Parquet.

Notes
-----
rerun-sdk 0.41 quirks this module works around:

* ``rr.TimeColumn(duration=ndarray)`` treats *any* numeric array as seconds (it multiplies by
  1e9, integers included), so integer nanoseconds must be passed as ``timedelta64[ns]``.
* A ``RecordingStream`` writes the ``.rrd`` footer only on ``disconnect()``, and a dropped stream
  is kept alive by the SDK until ``rerun.bindings.flush_and_cleanup_orphaned_recordings()`` runs.
* ``RecordingStream.save(path, default_blueprint=...)`` leaks its internal blueprint stream
  (about 0.7 MB per file); see :func:`_save_with_blueprint`.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import shlex
import shutil
import subprocess
import sys
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import numpy as np
import pandas as pd
import rerun as rr
import rerun.blueprint as rrb

__all__ = [
    "APPLICATION_ID",
    "PANELS",
    "SIGNALS",
    "TIMELINE",
    "SPEED_TIMELINE",
    "RecordingSummary",
    "RrdVerificationError",
    "RunSeries",
    "Signal",
    "entity_part",
    "level_colour_key",
    "open_viewer",
    "verify_rrd",
    "viewer_command",
    "write_run_recording",
    "write_study_recording",
]

APPLICATION_ID = "vdop-doe"
TIMELINE = "sim_time"
# engine speed [rpm] as an integer sequence timeline, beside sim_time, for runs whose speed never
# falls (ramps): the viewer then plots every signal against speed with one click on the timeline
SPEED_TIMELINE = "engine_speed_rpm"
TEXT_ENTITY = "/summary"
LEGEND_MAX_RUNS = 12
TABLE_MAX_ROWS = 500
VERIFY_TIMEOUT_S = 600

# SI column suffix -> (display unit, display value per SI value). Longest suffix wins.
DISPLAY_UNITS: dict[str, tuple[str, float]] = {
    "_m3s": ("L/min", 6.0e4),
    "_rpm": ("rpm", 1.0),
    "_pa": ("bar", 1.0e-5),
    "_pu": ("pu", 1.0),
    "_w": ("W", 1.0),
    "_s": ("s", 1.0),
    "_m": ("mm", 1.0e3),
}


@dataclass(frozen=True)
class Signal:
    """One logged signal: top-level entity name and the SI column it comes from."""

    entity: str
    column: str


SIGNALS: tuple[Signal, ...] = (
    Signal("gallery_pressure", "gallery_pressure_pa"),
    Signal("outlet_pressure", "outlet_pressure_pa"),
    Signal("spring_chamber_pressure", "spring_chamber_pressure_pa"),
    Signal("spool_opening", "valve_opening_pu"),
    Signal("eccentricity", "eccentricity_pu"),
    Signal("pump_flow", "pump_flow_m3s"),
    Signal("engine_flow", "engine_flow_m3s"),
    Signal("control_flow", "control_flow_m3s"),
    Signal("speed", "engine_speed_rpm"),
    Signal("drive_power", "drive_power_w"),
)

# Series in views that overlay several signals get a suffix and a line width to tell them apart.
_SERIES_STYLE: dict[str, tuple[str, float]] = {
    "pump_flow": (" pump", 2.0),
    "engine_flow": (" engine", 1.0),
    "control_flow": (" control", 0.5),
}
_DEFAULT_LINE_WIDTH = 1.5


@dataclass(frozen=True)
class Panel:
    """One time-series view of the default blueprint."""

    title: str
    entities: tuple[str, ...]
    y_range: tuple[float, float] | None = None
    legend_corner: str = "LeftTop"  # where a sweep's curves usually leave room


PANELS: tuple[Panel, ...] = (
    Panel("Gallery pressure [bar]", ("gallery_pressure",), legend_corner="RightBottom"),
    Panel("Valve opening [pu]", ("spool_opening",), (-0.02, 1.05)),
    Panel("Eccentricity [pu]", ("eccentricity",), (-0.02, 1.05), legend_corner="LeftBottom"),
    Panel("Flows [L/min]", ("pump_flow", "engine_flow", "control_flow")),
    Panel("Engine speed [rpm]", ("speed",)),
)


@dataclass(frozen=True, eq=False)
class RunSeries:
    """One run as handed to :func:`write_study_recording`.

    Attributes
    ----------
    run_id : str
        Stable run id; sanitised into the entity path by :func:`entity_part`.
    label : str
        Readable series name, e.g. ``"spool.spring_rate x1.5"`` or ``"base"``.
    timeseries : pandas.DataFrame
        Spec §7 time series in SI units (needs ``time_s`` and the columns of :data:`SIGNALS`).
    colour_key : float
        Position on the colour map in [0, 1], e.g. ``level_colour_key(level, n_levels)``.
    properties : Mapping[str, object] or None
        Run parameters and metrics, stored as a recording property of the study.
    """

    run_id: str
    label: str
    timeseries: pd.DataFrame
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
        Runs logged into the recording.
    runs_skipped : int
        Run-table rows whose run is not in the recording (beyond ``max_runs``, or without a time
        series, e.g. failed runs).
    decimated : bool
        True when at least one series was thinned to ``decimate_to`` samples.
    note : str
        One readable sentence saying the above, for the CLI summary.
    """

    path: Path
    runs_written: int
    runs_skipped: int
    decimated: bool
    note: str


class RrdVerificationError(RuntimeError):
    """``rerun rrd verify`` rejected a file; the message carries the CLI's output."""


# --------------------------------------------------------------------------------------------
# Pure helpers
# --------------------------------------------------------------------------------------------


def display_unit(column: str) -> tuple[str, str, float]:
    """Split an SI column name into display name, display unit and scale.

    Parameters
    ----------
    column : str
        Column name with a unit suffix, e.g. ``"gallery_pressure_pa"``.

    Returns
    -------
    tuple of (str, str, float)
        ``(name, unit, scale)`` with display value = scale * SI value, e.g.
        ``("gallery_pressure", "bar", 1e-5)``; ``(column, "", 1.0)`` without a known suffix.
    """
    for suffix in sorted(DISPLAY_UNITS, key=len, reverse=True):
        if column.endswith(suffix) and len(column) > len(suffix):
            unit, scale = DISPLAY_UNITS[suffix]
            return column[: -len(suffix)], unit, scale
    return column, "", 1.0


def display_values(timeseries: pd.DataFrame, column: str) -> np.ndarray:
    """Values of an SI column in display units [bar, L/min, pu, rpm, W] as float64."""
    _, _, scale = display_unit(column)
    return timeseries[column].to_numpy(dtype=np.float64) * scale


def time_ns(time_s: np.ndarray) -> np.ndarray:
    """Simulated time [s] as integer nanoseconds, typed ``timedelta64[ns]`` for ``rr.TimeColumn``.

    Rounded to the nearest nanosecond (``0.3 * 1e9`` is 299999999.99999994 in floating point).
    """
    return np.rint(np.asarray(time_s, dtype=np.float64) * 1e9).astype(np.int64).astype("timedelta64[ns]")


def entity_part(run_id: str) -> str:
    """A run id made safe as one entity path part.

    Characters outside ``[A-Za-z0-9_-]`` become ``_``; if anything changed, an 8-digit hash of
    the original id is appended so two different ids never share a path.

    Parameters
    ----------
    run_id : str
        The run id.

    Returns
    -------
    str
        The entity path part, e.g. ``"a1b2c3"`` or ``"base_run_3f2a9c1d"``.
    """
    safe = re.sub(r"[^A-Za-z0-9_-]", "_", str(run_id))
    if safe != run_id or not safe:
        safe = f"{safe}_{hashlib.sha1(str(run_id).encode()).hexdigest()[:8]}".lstrip("_")
    return safe


def level_colour_key(level_index: int, n_levels: int) -> float:
    """Colour-map position in [0, 1] of factor level ``level_index`` out of ``n_levels``."""
    return 0.5 if n_levels <= 1 else level_index / (n_levels - 1)


# Viridis at 9 evenly spaced stops (matplotlib's table), interpolated linearly.
_VIRIDIS = np.array(
    [
        [68, 1, 84], [71, 44, 122], [59, 81, 139], [44, 113, 142], [33, 144, 141],
        [39, 173, 129], [92, 200, 99], [170, 220, 50], [253, 231, 37],
    ],
    dtype=np.float64,
)


def colour_rgb(colour_key: float) -> tuple[int, int, int]:
    """RGB of a colour-map position in [0, 1] (viridis; NaN and out-of-range are clipped)."""
    key = 0.5 if not math.isfinite(colour_key) else min(max(float(colour_key), 0.0), 1.0)
    stops = np.linspace(0.0, 1.0, len(_VIRIDIS))
    return tuple(int(round(np.interp(key, stops, _VIRIDIS[:, c]))) for c in range(3))


def decimation_indices(n_samples: int, max_samples: int | None) -> np.ndarray:
    """Indices of at most ``max_samples`` evenly spaced samples, first and last included.

    Plain sub-sampling keeps exact sample values; it may alias oscillations faster than the
    new spacing, which is acceptable for an overview (the full series stays in Parquet).
    """
    if max_samples is None or n_samples <= max_samples:
        return np.arange(n_samples)
    if max_samples < 2:
        raise ValueError(f"decimate_to must be >= 2, got {max_samples}")
    return np.unique(np.rint(np.linspace(0, n_samples - 1, max_samples)).astype(np.int64))


def recorded_columns() -> list[str]:
    """The time-series columns a recording reads: ``time_s`` and one per signal."""
    return ["time_s", *dict.fromkeys(s.column for s in SIGNALS)]


def check_timeseries(timeseries: pd.DataFrame, run_id: str) -> None:
    """Raise ``ValueError`` naming the run and the missing columns if any are absent."""
    missing = [c for c in recorded_columns() if c not in timeseries.columns]
    if missing:
        raise ValueError(f"time series of run {run_id!r} lacks columns {missing}")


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


def build_blueprint(*, text_title: str, show_legend: bool, timeline: str = TIMELINE) -> rrb.Blueprint:
    """The default blueprint: one time-series view per :data:`PANELS` entry plus a text panel.

    Every view shows the full simulated time range and shares the time axis with the others.

    Parameters
    ----------
    text_title : str
        Title of the text panel (``"Runs"`` for a study, the run label for one run).
    show_legend : bool
        Show the plot legends (too crowded beyond about a dozen runs).
    timeline : str
        The time line the views follow: :data:`TIMELINE`, or :data:`SPEED_TIMELINE` for steady studies.

    Returns
    -------
    rerun.blueprint.Blueprint
    """
    full_range = rrb.VisibleTimeRange(
        timeline, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite()
    )
    views = [
        rrb.TimeSeriesView(
            origin=f"/{panel.entities[0]}" if len(panel.entities) == 1 else "/",
            contents=[f"/{e}/**" for e in panel.entities],
            name=panel.title,
            time_ranges=full_range,
            axis_x=rrb.TimeAxis(link=rrb.components.LinkAxis.LinkToGlobal),
            axis_y=rrb.ScalarAxis(range=panel.y_range) if panel.y_range else None,
            plot_legend=rrb.PlotLegend(panel.legend_corner, visible=show_legend),
        )
        for panel in PANELS
    ]
    views.append(rrb.TextDocumentView(origin=TEXT_ENTITY, name=text_title))
    return rrb.Blueprint(
        rrb.Grid(*views, grid_columns=2),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=timeline, play_state="following"),
        auto_views=False,
    )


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


def timeline_of(timeseries: pd.DataFrame) -> str:
    """:data:`TIMELINE`, or :data:`SPEED_TIMELINE` for a steady characteristic (no time)."""
    return TIMELINE if np.isfinite(timeseries["time_s"].to_numpy()).all() else SPEED_TIMELINE


def _log_text(stream: rr.RecordingStream, markdown: str) -> None:
    stream.log(TEXT_ENTITY, rr.TextDocument(markdown, media_type=rr.MediaType.MARKDOWN), static=True)


def _send_property(stream: rr.RecordingStream, name: str, properties: Mapping[str, object]) -> None:
    values = _property_values(properties)
    if values is not None:
        stream.send_property(name, values)


T = TypeVar("T")


def _write_atomically(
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
    from .store import atomic_write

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
# hidden in-memory stream that it never disconnects: ~0.7 MB stays allocated per saved file
# (measured: 300 files -> +230 MB RSS, orphan cleanup does not free it). We build that stream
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
        Spec §7 time series in SI units.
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

    _write_atomically(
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
    application_id: str = APPLICATION_ID,
    timeline: str = TIMELINE,
) -> RecordingSummary:
    """Write many runs overlaid into ONE ``.rrd`` with the default blueprint.

    ``runs`` is consumed lazily, one run at a time, and nothing of a run is kept after it is
    logged, so memory stays flat however many runs there are.

    Size rule (deterministic):

    * ``decimate_to is None``: the first ``max_runs`` runs *in the order given* are written and
      the rest are not read (``runs`` is advanced by one extra item to tell whether any remain);
    * ``decimate_to`` set: every run is written, each series thinned to at most ``decimate_to``
      evenly spaced samples; ``max_runs`` is not applied.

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
        Most runs written when not decimating.
    decimate_to : int or None
        Samples per series when decimating; ``None`` to truncate at ``max_runs`` instead.
    application_id : str
        Rerun application id.
    timeline : str
        The time line of the views (:data:`SPEED_TIMELINE` for steady studies).

    Returns
    -------
    RecordingSummary
        Runs written and skipped, whether decimated, and a readable note.
    """
    path = Path(path)
    if max_runs < 1:
        raise ValueError(f"max_runs must be >= 1, got {max_runs}")
    if decimate_to is not None and decimate_to < 2:
        raise ValueError(f"decimate_to must be >= 2, got {decimate_to}")
    n_table = len(run_table)
    show_legend = (n_table if decimate_to else min(n_table, max_runs)) <= LEGEND_MAX_RUNS

    def log(stream: rr.RecordingStream) -> RecordingSummary:
        stream.send_recording_name(study_name)
        written: set[str] = set()
        decimated = False
        iterator = iter(runs)
        for run in iterator:
            if run.run_id in written:
                raise ValueError(f"run {run.run_id!r} given twice")
            decimated |= _log_run(stream, run, decimate_to)
            stream.flush()  # else a fast producer queues the file writer's backlog in memory
            run_info = {"run_id": run.run_id, "label": run.label, **(run.properties or {})}
            _send_property(stream, f"run_{entity_part(run.run_id)}", run_info)
            written.add(run.run_id)
            if decimate_to is None and len(written) >= max_runs:
                break
        truncated = decimate_to is None and len(written) >= max_runs and next(iterator, None) is not None
        skipped = int((~run_table["run_id"].astype(str).isin(written)).sum()) if "run_id" in run_table else 0
        note = _summary_note(len(written), skipped, truncated, max_runs, decimated, decimate_to)
        _send_property(
            stream,
            "study",
            {"study_name": study_name, **(properties or {}), "runs_written": len(written),
             "runs_skipped": skipped, "decimated": decimated, "note": note},
        )
        _log_text(stream, f"## {study_name}\n\n{note}\n\n{markdown_table(run_table)}")
        return RecordingSummary(path, len(written), skipped, decimated, note)

    return _write_atomically(
        path,
        application_id=application_id,
        recording_id=study_name,
        blueprint=build_blueprint(text_title="Runs", show_legend=show_legend, timeline=timeline),
        log=log,
    )


def _summary_note(
    written: int, skipped: int, truncated: bool, max_runs: int, decimated: bool, decimate_to: int | None
) -> str:
    parts = [f"{written} runs in the recording"]
    if truncated:
        parts.append(f"only the first {max_runs} in run order (max_runs={max_runs})")
    if decimated:
        parts.append(f"series decimated to at most {decimate_to} samples")
    if skipped:
        parts.append(f"{skipped} run-table rows not shown (see runs.parquet)")
    return "; ".join(parts) + "."


# --------------------------------------------------------------------------------------------
# CLI helpers
# --------------------------------------------------------------------------------------------


def rerun_cli() -> list[str]:
    """Command prefix that runs the ``rerun`` CLI shipped with rerun-sdk."""
    beside_python = Path(sys.executable).with_name("rerun")
    if beside_python.is_file() and os.access(beside_python, os.X_OK):
        return [str(beside_python)]
    on_path = shutil.which("rerun")
    return [on_path] if on_path else [sys.executable, "-m", "rerun"]


def verify_rrd(path: str | Path) -> None:
    """Check a file with ``rerun rrd verify`` (footers included).

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    RrdVerificationError
        If the CLI rejects the file; the message carries its output.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no recording at {path}")
    done = subprocess.run(
        [*rerun_cli(), "rrd", "verify", str(path)],
        capture_output=True, text=True, timeout=VERIFY_TIMEOUT_S, check=False,
    )
    if done.returncode != 0:
        message = (done.stderr.strip() or done.stdout.strip())[-4000:]
        raise RrdVerificationError(f"rerun rrd verify failed for {path} (exit {done.returncode}):\n{message}")


def viewer_command(path: str | Path) -> list[str]:
    """The command that opens the Rerun viewer on ``path``."""
    return [*rerun_cli(), str(path)]


def has_display(environ: Mapping[str, str] | None = None) -> bool:
    """True when an X11 or Wayland display is available."""
    env = os.environ if environ is None else environ
    return bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"))


def open_viewer(path: str | Path, wait_s: float = 1.0) -> str:
    """Open the Rerun viewer on ``path`` when a display exists; say how to open it otherwise.

    The viewer is started detached; this returns once it has run for ``wait_s`` (so that it says
    "opened" only when the viewer did start) or when it exited before that.

    Returns
    -------
    str
        A message for the user to print: what was started, or the command to run.

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    ViewerError
        If the viewer exited with an error within ``wait_s``.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no recording at {path}")
    command = viewer_command(path)
    if not has_display():
        return f"No display found. Open the recording with:\n  {shlex.join(command)}"
    import tempfile

    with tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err,
                                start_new_session=True)
        try:
            code = proc.wait(timeout=wait_s)
        except subprocess.TimeoutExpired:       # still running: it started
            return f"Opened the Rerun viewer: {shlex.join(command)}"
        err.seek(0)
        last = (err.read().decode(errors="replace").strip().splitlines() or [""])[-1][:200]
    if code == 0:
        return f"The Rerun viewer command finished at once (it may have handed the file to a running viewer): " \
               f"{shlex.join(command)}"
    raise ViewerError(f"the Rerun viewer exited at once with code {code}" + (f" ({last})" if last else "")
                      + f"; open the recording by hand: {shlex.join(command)}")


class ViewerError(OSError):
    """The viewer did not start (it exited at once with an error): an environment problem."""


def read_series(path: str | Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Read an .rrd back: temporal scalars per entity as (sim_time [ns], value in display units);
    for a steady study (no sim_time) as (engine speed [rpm], value).

    The Parquet store stays the primary copy; this is for checks and for scripts that want the
    recorded curves without the viewer.
    """
    from collections import defaultdict

    from rerun.chunk import RrdReader

    parts: dict[str, list[tuple[np.ndarray, np.ndarray]]] = defaultdict(list)
    for chunk in RrdReader(Path(path)).stream():
        batch = chunk.to_record_batch()
        if chunk.is_static or "Scalars:scalars" not in batch.schema.names:
            continue
        timeline = TIMELINE if TIMELINE in batch.schema.names else SPEED_TIMELINE   # steady: speed only
        times = batch.column(timeline).cast("int64").to_numpy()
        values = np.array([v[0] for v in batch.column("Scalars:scalars").to_pylist()], dtype=np.float64)
        parts[chunk.entity_path].append((times, values))
    out = {}
    for entity, pieces in parts.items():
        times = np.concatenate([p[0] for p in pieces])
        values = np.concatenate([p[1] for p in pieces])
        order = np.argsort(times, kind="stable")
        out[entity] = (times[order], values[order])
    return out
