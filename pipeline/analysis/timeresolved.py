"""Time-resolved sensitivity: the indices of the stored time series at every output time.

The same vectorised estimators as for the run metrics (:mod:`.estimators`) take one column per
output time, so S1/ST (Saltelli) or mu/mu*/sigma (Morris) of the gallery pressure, eccentricity
and valve opening come out for all 6 001 points of a 600 s cycle in one call per signal.  Where
every run has the same value (t = 0, or a stop all runs sit on) the Sobol indices are undefined
and stored as NaN; the recording leaves those times out.

Runs in a limit cycle are sampled at arbitrary phases of the cycle by the 10 Hz grid, so indices
of times where runs oscillate describe the sampled values, not the cycle's envelope.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from .. import store

__all__ = ["analyze", "load_signals", "write_recording", "simulate_base"]


def load_signals(layout: store.StudyLayout, run_ids, signals, records=None) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(time_s, {signal: (n_unique_runs, n_times)}) read from the stored series (each batch file
    once); ``records``: the study's trusted records when the caller has them."""
    unique = list(pd.unique(np.asarray(run_ids, dtype=object)))
    columns = ["time_s", *signals]
    time, out = None, {}
    for i, (rid, arrays) in enumerate(store.iter_series(layout, unique, columns, records)):
        if arrays is None:
            raise FileNotFoundError(f"run {rid} has no stored time series in {layout.root}")
        t = arrays["time_s"]
        if time is None:
            time = t
            out = {s: np.empty((len(unique), len(time))) for s in signals}
        elif len(t) != len(time) or not np.array_equal(t, time, equal_nan=True):
            raise ValueError(f"run {rid} has another output time grid than run {unique[0]}")
        for s in signals:
            out[s][i] = arrays[s]
    return time, out


def analyze(inputs, method, opts, seed: int, result) -> None:
    """Compute, write ``sensitivity_timeseries.parquet`` and ``sensitivity.rrd``; notes into ``result``."""
    from .study import SIGNALS

    layout = inputs.layout
    index = store.read_index(layout)      # every batch file's records, read once
    probe = store.stored_columns(layout, inputs.run_ids[0], index)
    signals = [s for s in SIGNALS if s in probe]
    time, by_run = load_signals(layout, inputs.run_ids, signals, store.records_of(index))
    if not np.isfinite(time).all():
        result.notes.append("time-resolved indices: not computed (a steady study has no time axis)")
        return
    order = {rid: i for i, rid in enumerate(pd.unique(inputs.run_ids))}
    rows_of_design = np.array([order[r] for r in inputs.run_ids])
    frames, series = [], {}
    for signal in signals:
        y = by_run[signal][rows_of_design]                    # design rows x times
        indices = method.indices(inputs, y, opts, seed, pairs=False)    # no S2 over time
        for name, ind in indices.items():
            if ind.value.ndim != 2:
                continue                                      # S2 over time: not stored
            for j, factor in enumerate(inputs.factors):
                frames.append(pd.DataFrame({
                    "time_s": time, "signal": signal, "factor": factor, "index": name,
                    "value": ind.value[j], "conf_low": ind.value[j] - ind.conf[j],
                    "conf_high": ind.value[j] + ind.conf[j]}))
            if name in method.reported:
                series[(signal, name)] = ind.value
    table = pd.concat(frames, ignore_index=True)
    for col in ("signal", "factor", "index"):
        table[col] = table[col].astype("string")
    path = inputs.out / "sensitivity_timeseries.parquet"
    store.write_table(path, table)
    result.timeseries = table
    result.files.append(path)
    base, base_note = _base_run(inputs, signals)
    if base is None:
        base = (time, {s: np.median(by_run[s], axis=0) for s in signals})
    result.notes.append(f"time-resolved indices of {', '.join(signals)} at {len(time)} output times; "
                        f"the recording shows them beside {base_note}")
    rrd = inputs.out / "sensitivity.rrd"
    write_recording(rrd, study_name=str(inputs.manifest["study"]["name"]), factors=inputs.factors,
                    time_s=time, series=series, base=base, base_label=base_note.split(" (")[0])
    result.files.append(rrd)


def _base_run(inputs, signals):
    frame, note = simulate_base(inputs.manifest)
    if frame is None:
        return None, f"the median of the runs ({note})"
    return (frame["time_s"].to_numpy(), {s: frame[s].to_numpy() for s in signals}), note


def simulate_base(manifest: dict):
    """(time series, note) of the study's base pump on the study's scenario, simulated now from the
    manifest (sampled designs have no base run); (None, why) when that is not possible."""
    from model.params import ParameterError, pump_from_dict
    from model.profiles import ProfileError, profile_from_dict
    from model.simulate import Scenario, simulate

    study = manifest["study"]
    try:
        pump = pump_from_dict(study["pump_parameters"])
        profile = profile_from_dict(study["scenario"]["profile"], base_dir=Path(study["source"]).parent)
        res = simulate(pump, Scenario(profile, float(study["scenario"]["output_rate_hz"]),
                                      study["scenario"].get("oil_temperature_c")),
                       solver=study.get("solver", "fast"))
    except (ParameterError, ProfileError, OSError, KeyError) as err:
        return None, f"base pump not simulated: {err}"
    if not res.success:
        return None, f"base pump run failed: {res.message}"
    return res.timeseries, "the base pump (its nominal parameters, simulated now)"


_IN_SIGNAL_UNITS = ("mu", "mu_star", "sigma")   # Morris effects carry the signal's unit


def _scale(index: str, display_scale: float) -> float:
    return display_scale if index in _IN_SIGNAL_UNITS else 1.0


def write_recording(path: Path, *, study_name: str, factors: list[str], time_s: np.ndarray,
                    series: dict[tuple[str, str], np.ndarray], base, base_label: str) -> None:
    """``sensitivity.rrd``: per signal a row of panels, the base signal then each index over time."""
    import rerun as rr
    import rerun.blueprint as rrb

    from .. import recording as rec

    signals = list(dict.fromkeys(s for s, _ in series))
    names = list(dict.fromkeys(n for _, n in series))

    def log(stream: rr.RecordingStream) -> None:
        stream.send_recording_name(f"{study_name}: sensitivity")
        base_t, base_values = base
        base_times = rr.TimeColumn(rec.TIMELINE, duration=rec.time_ns(base_t))
        for signal in signals:
            label, unit, scale = rec.display_unit(signal)
            entity = f"/signal/{label}/base"
            stream.log(entity, rr.SeriesLines(names=f"{base_label} [{unit}]", colors=(40, 40, 40)), static=True)
            stream.send_columns(entity, indexes=[base_times],
                                columns=rr.Scalars.columns(scalars=base_values[signal] * scale))
            for name in names:
                values = series[(signal, name)]
                for j, factor in enumerate(factors):
                    entity = f"/{name}/{label}/{rec.entity_part(factor)}"
                    colour = rec.colour_rgb(j / (len(factors) - 1) if len(factors) > 1 else 0.5)
                    stream.log(entity, rr.SeriesLines(names=factor, colors=colour), static=True)
                    ok = np.isfinite(values[j])
                    if ok.any():
                        cols = rr.TimeColumn(rec.TIMELINE, duration=rec.time_ns(time_s[ok]))
                        stream.send_columns(entity, indexes=[cols],
                                            columns=rr.Scalars.columns(scalars=values[j][ok] * _scale(name, scale)))

    full = rrb.VisibleTimeRange(rec.TIMELINE, start=rrb.TimeRangeBoundary.infinite(),
                                end=rrb.TimeRangeBoundary.infinite())
    rows = []
    for signal in signals:
        label, unit, _ = rec.display_unit(signal)
        views = [rrb.TimeSeriesView(origin=f"/signal/{label}", name=f"{label} [{unit}]", time_ranges=full,
                                    axis_x=rrb.TimeAxis(link=rrb.components.LinkAxis.LinkToGlobal))]
        views += [rrb.TimeSeriesView(origin=f"/{name}/{label}", time_ranges=full,
                                     name=f"{name} of {label}" + (f" [{unit}]" if name in _IN_SIGNAL_UNITS else ""),
                                     axis_x=rrb.TimeAxis(link=rrb.components.LinkAxis.LinkToGlobal))
                  for name in names]
        rows.append(rrb.Horizontal(*views))
    blueprint = rrb.Blueprint(rrb.Vertical(*rows), rrb.BlueprintPanel(state="collapsed"),
                              rrb.SelectionPanel(state="collapsed"),
                              rrb.TimePanel(state="collapsed", timeline=rec.TIMELINE), auto_views=False)
    rec.write_rrd_atomically(path, application_id=rec.APPLICATION_ID, recording_id=f"{study_name}-sensitivity",
                             blueprint=blueprint, log=log)
