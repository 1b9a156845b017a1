"""What the report draws, read from the stored study (manifest, runs.parquet, timeseries/,
sensitivity*.parquet): never from a worker's memory, so a report shows exactly what is on disk.

Traces are thinned to at most :data:`MAX_POINTS` evenly spaced samples per run (the figures are
~1 000 px wide), held as float32, and studies with more than :data:`OVERLAY_MAX_RUNS` runs are
summarised as percentile bands, so memory stays bounded (4 000 runs x 6 signals x 1 000 points
is ~100 MB).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .. import store

__all__ = ["StudyData", "load", "TRACE_COLUMNS", "OVERLAY_MAX_RUNS", "MAX_POINTS", "KEY_METRICS"]

TRACE_COLUMNS = ("time_s", "engine_speed_rpm", "gallery_pressure_pa", "eccentricity_pu", "valve_opening_pu",
                 "pump_flow_m3s", "engine_flow_m3s", "control_flow_m3s")
OVERLAY_MAX_RUNS = 30
MAX_POINTS = 1000
KEY_METRICS = ("regulated_pressure_pa", "cracking_speed_rpm", "onset_speed_rpm", "max_gallery_pressure_pa",
               "min_eccentricity_pu", "max_valve_opening_pu", "ripple_pa", "energy_saved_j", "oscillating")


@dataclass
class StudyData:
    """One study's stored results, as the report needs them."""

    folder: Path
    layout: store.StudyLayout
    manifest: dict[str, Any]
    runs: pd.DataFrame                      # runs.parquet, design order
    factors: list[str]
    design: str
    profile_kind: str
    traces: dict[str, pd.DataFrame] = field(default_factory=dict)   # run_id -> thinned trace (small studies)
    bands: dict[str, np.ndarray] | None = None    # signal -> (n_runs, n_points) (large studies)
    analysis_out: Path | None = None              # where the report writes (its --out, else the study folder)
    band_x: dict[str, np.ndarray] | None = None   # "time_s"/"engine_speed_rpm" -> (n_points,)

    @property
    def x_column(self) -> str:
        """Engine speed for ramps and steady studies (the thesis' P_g(n) view), else time."""
        return "engine_speed_rpm" if self.profile_kind in ("ramp", "steady") else "time_s"

    @property
    def ok_runs(self) -> pd.DataFrame:
        return self.runs[self.runs["status"] == "ok"]

    @property
    def large(self) -> bool:
        return len(self.ok_runs) > OVERLAY_MAX_RUNS


def load(folder: str | Path) -> StudyData:
    """Read a study folder for the report (see module docstring)."""
    folder = Path(folder)
    layout = store.layout_of(folder)
    manifest = store.read_manifest(layout)
    if manifest is None or not layout.runs_parquet.is_file():
        raise FileNotFoundError(f"{folder}: no manifest.json or runs.parquet; run the study first")
    runs = store.read_table(layout.runs_parquet)
    study = manifest["study"]
    factors = list(study.get("factors") or {})
    if not factors:
        design = store.read_table(layout.design_parquet)
        factors = [c for c in design.columns if c not in ("case_index", "run_id", "label")]
    data = StudyData(folder, layout, manifest, runs, factors, study["design"]["name"],
                     str(study["scenario"]["profile"].get("kind", "")))
    ids = list(data.ok_runs["run_id"])
    index = store.read_index(layout)    # every batch file's footer and records, read once
    if data.large:
        data.band_x, data.bands = _band_matrix(layout, ids, index)
    else:
        data.traces = dict(zip(ids, _read_many(layout, ids, index=index)))
    return data


@lru_cache(maxsize=8)
def _thin(n: int) -> np.ndarray:
    """The rows kept of a run of n rows: at most MAX_POINTS, evenly spaced, first and last included."""
    rows = np.unique(np.linspace(0, n - 1, min(n, MAX_POINTS)).round().astype(int)) if n else np.arange(0)
    rows.flags.writeable = False     # shared by every run of that length
    return rows


def _columns_of(layout: store.StudyLayout, run_id: str, index=None) -> list[str]:
    stored = set(store.stored_columns(layout, run_id, index))
    return [c for c in TRACE_COLUMNS if c in stored]


def _read_one(layout: store.StudyLayout, run_id: str) -> pd.DataFrame:
    return next(iter(_read_many(layout, [run_id])))


def _read_many(layout: store.StudyLayout, run_ids: list[str], frames: bool = True,
               columns: list[str] | None = None, index=None):
    """Each run's columns (default: the TRACE_COLUMNS it has), thinned to <= MAX_POINTS samples
    (arrays, or frames); each batch file read once, only the kept rows converted.  ``index``:
    the study's :func:`pipeline.store.read_index` when the caller has read it (else it is read here)."""
    if columns is None:
        columns = _columns_of(layout, run_ids[0], index) if run_ids else []
    records = None if index is None else store.records_of(index)
    for rid, arrays in store.iter_series(layout, run_ids, columns, records, pick=_thin):
        if arrays is None:
            raise FileNotFoundError(f"run {rid} has no stored time series in {layout.root}")
        yield pd.DataFrame(arrays) if frames else arrays


def _band_matrix(layout: store.StudyLayout, run_ids: list[str], index=None):
    """Every run's thinned signals stacked (float32); the x axes (time, speed) from the first run
    only: they are the study's output grid and profile, the same in every run, and the two float64
    columns would be a third of the reading.  ``index``: the study's
    :func:`pipeline.store.read_index` (read here when not given)."""
    if not run_ids:
        return {}, {}
    index = store.read_index(layout) if index is None else index
    axes = ["time_s", "engine_speed_rpm"]
    x = next(_read_many(layout, run_ids[:1], frames=False, columns=axes, index=index))
    signals = [c for c in _columns_of(layout, run_ids[0], index) if c not in axes]
    n = len(x["time_s"])
    mats = {s: np.full((len(run_ids), n), np.nan, dtype=np.float32) for s in signals}
    for i, arrays in enumerate(_read_many(layout, run_ids, frames=False, columns=signals, index=index)):
        if len(arrays[signals[0]]) != n:
            continue      # another output grid (cannot happen within one study): left out of the bands
        for s in signals:
            mats[s][i] = arrays[s]
    return x, mats


def analysis_folder(layout: store.StudyLayout, out: Path | None) -> Path:
    """Where the study's analysis is read from: ``out`` (``--out``) when it holds one, else the
    study folder when that does, else ``out`` (where the report would run it)."""
    if out is None:
        return layout.root
    if (out / "sensitivity.parquet").is_file() or not (layout.root / "sensitivity.parquet").is_file():
        return out
    return layout.root


def sensitivity_tables(layout: store.StudyLayout, folder: Path | None = None) -> dict[str, pd.DataFrame]:
    """The analysis outputs that exist (in ``folder``, default the study folder): sensitivity,
    convergence, timeseries."""
    out = {}
    for key, name in (("indices", "sensitivity.parquet"), ("convergence", "convergence.parquet"),
                      ("timeseries", "sensitivity_timeseries.parquet")):
        path = (folder or layout.root) / name
        if path.is_file():
            out[key] = store.read_table(path)
    return out
