"""The layout every recording shares: signals, panels, display units, entity names, colours,
decimation and the default blueprint.

Entities are signal-first, ``/<signal>/<run>``, so that a view with ``origin="/<signal>"``
overlays every run of that signal; a study's percentile bands are ``/bands/<signal>/p05|p50|p95``
(:mod:`pipeline.recording.bands`), shown in the same view. Values are logged in display units (bar, L/min, pu, rpm, W),
converted once here from the SI columns of the time series (docs/model.md, "Outputs and metrics"). The time line
``sim_time`` is the simulated time as integer-nanosecond durations.

Notes
-----
rerun-sdk 0.41 quirk handled here (:func:`time_ns`):

* ``rr.TimeColumn(duration=ndarray)`` treats *any* numeric array as seconds (it multiplies by
  1e9, integers included), so integer nanoseconds must be passed as ``timedelta64[ns]``.
"""

from __future__ import annotations

import hashlib
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pandas as pd
import rerun.blueprint as rrb

__all__ = [
    "APPLICATION_ID",
    "BAND_COLOUR",
    "BAND_ROOT",
    "BAND_WIDTHS",
    "DISPLAY_UNITS",
    "LEGEND_MAX_RUNS",
    "PANELS",
    "SIGNALS",
    "SPEED_TIMELINE",
    "TEXT_ENTITY",
    "TIMELINE",
    "Panel",
    "Signal",
    "build_blueprint",
    "check_timeseries",
    "colour_rgb",
    "decimation_indices",
    "display_unit",
    "display_values",
    "entity_part",
    "level_colour_key",
    "recorded_columns",
    "time_ns",
    "timeline_of",
]

APPLICATION_ID = "vdop-doe"
TIMELINE = "sim_time"
# engine speed [rpm] as an integer sequence timeline, beside sim_time, for runs whose speed never
# falls (ramps): the viewer then plots every signal against speed with one click on the timeline
SPEED_TIMELINE = "engine_speed_rpm"
TEXT_ENTITY = "/summary"
LEGEND_MAX_RUNS = 12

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

# Percentile bands: one neutral colour (light grey: apart from every viridis run colour, visible on
# the viewer's dark background), the median thick and the 5 % / 95 % lines thin.
BAND_ROOT = "bands"
BAND_COLOUR: tuple[int, int, int] = (225, 225, 225)
BAND_WIDTHS: dict[str, float] = {"p05": 1.0, "p50": 3.5, "p95": 1.0}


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


def check_timeseries(timeseries: pd.DataFrame | Mapping[str, np.ndarray], run_id: str) -> None:
    """Raise ``ValueError`` naming the run and the missing columns if any are absent (a frame, or
    columns as arrays)."""
    # a set: pandas' Index.__contains__ is dear for every column asked
    present = set(timeseries.columns) if isinstance(timeseries, pd.DataFrame) else set(timeseries)
    missing = [c for c in recorded_columns() if c not in present]
    if missing:
        raise ValueError(f"time series of run {run_id!r} lacks columns {missing}")


def timeline_of(timeseries: pd.DataFrame) -> str:
    """:data:`TIMELINE`, or :data:`SPEED_TIMELINE` for a steady characteristic (no time)."""
    return TIMELINE if np.isfinite(timeseries["time_s"].to_numpy()).all() else SPEED_TIMELINE


def build_blueprint(*, text_title: str, show_legend: bool, timeline: str = TIMELINE,
                    bands: bool = False) -> rrb.Blueprint:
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
    bands : bool
        Also show each signal's percentile bands (``/bands/<signal>/**``) in its view.

    Returns
    -------
    rerun.blueprint.Blueprint
    """
    roots = ["", f"{BAND_ROOT}/"] if bands else [""]     # the runs, then the bands over them
    full_range = rrb.VisibleTimeRange(
        timeline, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite()
    )
    views = [
        rrb.TimeSeriesView(
            origin=f"/{panel.entities[0]}" if len(panel.entities) == 1 else "/",
            contents=[f"/{root}{e}/**" for root in roots for e in panel.entities],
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
