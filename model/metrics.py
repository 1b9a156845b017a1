"""Per-run KPIs from a simulated trajectory (docs/model.md, "Outputs and metrics").

Regulation means the control ring is off its maximum-eccentricity stop (x_r > 0).  Ripple,
extremes and oscillation are judged on the continuous solution sampled densely: the output grid
merged with every accepted solver step and its dense output at three points inside the step
(``model.solver.SAMPLE_FRACTIONS``).  That resolves a 200-250 Hz limit cycle which a 10 Hz grid
would alias, holds the exact values at the 1-s window edges, and makes the peaks missed between
samples ~16 x smaller than sampling at the step ends alone, so the metrics of a fast solver with
sparse steps agree with those of a tight reference with dense ones.
"""
from __future__ import annotations

from typing import Mapping

import numba
import numpy as np
import pandas as pd

from .names import FLAG_NAMES, METRIC_NAMES, OSCILLATION_THRESHOLD_PU, STABILITY_FLAG_NAMES, STABILITY_METRIC_NAMES

__all__ = ["METRIC_NAMES", "FLAG_NAMES", "STABILITY_METRIC_NAMES", "STABILITY_FLAG_NAMES", "run_metrics",
           "nan_metrics", "OSCILLATION_THRESHOLD_PU", "volumetric_efficiency"]

_MIN_SWINGS = 10          # a speed-step transient gives one or two swings, a limit cycle hundreds
_RIPPLE_WINDOW_S = 1.0
_OVERSHOOT_WINDOW_S = 2.0


def nan_metrics() -> dict:
    out = {name: np.nan for name in METRIC_NAMES}
    for name in FLAG_NAMES:
        out[name] = None
    return out


def _count_swings(p, threshold):
    """Number of reversals of p that exceed threshold (hysteresis turning-point count)."""
    count, direction = 0, 0
    extreme = p[0] if len(p) else 0.0
    for value in p:
        if direction >= 0:
            if value > extreme:
                extreme = value
            elif extreme - value > threshold:
                count, direction, extreme = count + 1, -1, value
        if direction < 0:
            if value < extreme:
                extreme = value
            elif value - extreme > threshold:
                count, direction, extreme = count + 1, 1, value
    return count


_swings = numba.njit(cache=True)(_count_swings)   # compiled on its first call (then from numba's cache)


def _ripple(t, p, regulating):
    """Largest peak-to-peak of P_g within any 1 s window [k, k+1] of regulation [Pa].

    Both solutions are sampled, so two closures make the value independent of where a solver
    put its samples: the regulating samples are joined by their neighbours, which are the stop
    events where regulation starts or ends (P_g there is the limit of the regulating P_g), and
    a window is closed on the right by a sample exactly on its right edge (the output grid has
    one at each whole second), where a rising pressure takes its supremum.
    """
    if not regulating.any():
        return 0.0
    reg = regulating.copy()
    reg[1:] |= regulating[:-1]
    reg[:-1] |= regulating[1:]
    t, p = t[reg], p[reg]
    bins = np.floor(t / _RIPPLE_WINDOW_S).astype(np.int64)       # t is increasing: bins are runs
    starts = np.concatenate(([0], np.flatnonzero(np.diff(bins)) + 1))
    hi, lo = np.maximum.reduceat(p, starts), np.minimum.reduceat(p, starts)
    nxt = starts[1:]
    edge = (bins[nxt] == bins[starts[:-1]] + 1) & (t[nxt] == bins[nxt] * _RIPPLE_WINDOW_S)
    hi[:-1][edge] = np.maximum(hi[:-1][edge], p[nxt][edge])
    lo[:-1][edge] = np.minimum(lo[:-1][edge], p[nxt][edge])
    return float(np.max(hi - lo))


def volumetric_efficiency(t, pump_flow, leakage_flow) -> float:
    """int (Q_p - Q_leak) dt / int Q_p dt (trapezoidal; steady speeds: t None, plain sums); NaN
    where the pump delivers nothing."""
    qp = np.asarray(pump_flow, dtype=float)
    delivered = qp - np.asarray(leakage_flow, dtype=float)
    if t is None:
        total, net = float(np.sum(qp)), float(np.sum(delivered))
    else:
        if len(t) < 2:
            return np.nan
        total, net = float(np.trapezoid(qp, t)), float(np.trapezoid(delivered, t))
    return net / total if total > 0.0 else np.nan


def _columns(frame: pd.DataFrame) -> dict[str, np.ndarray]:
    """The frame's columns as arrays (views of a single-block frame: pandas indexing is dear per call)."""
    values = frame.to_numpy()
    return {name: values[:, j] for j, name in enumerate(frame.columns)}


def _merged(t_a, t_b, p_a, p_b, r_a, r_b):
    """Two time-ordered sample sets merged into one, time-ordered (ties: a first)."""
    order = np.argsort(np.concatenate([t_a, t_b]), kind="stable")
    return (np.concatenate([t_a, t_b])[order], np.concatenate([p_a, p_b])[order],
            np.concatenate([r_a, r_b])[order])


def _overshoot(step_times, t, p):
    """Largest rise of P_g above its settled value within 2 s after a speed step [Pa]."""
    worst = np.nan
    for ts in step_times:
        window = (t >= ts) & (t <= ts + _OVERSHOOT_WINDOW_S)
        if window.sum() < 2:
            continue
        settled = p[window][-1]
        value = float(max(p[window].max() - settled, 0.0))
        worst = value if np.isnan(worst) else max(worst, value)
    return worst


def run_metrics(frame: pd.DataFrame, steps: Mapping[str, np.ndarray], *, pressure_base_pa: float, max_displacement_m3: float,
                speed_ratio: float, step_times_s=(), measured: pd.DataFrame | None = None) -> dict:
    """KPIs of one run; cracking and onset speed stay NaN (the caller has the solver's stop events).

    Parameters
    ----------
    frame : output-grid time series (the columns of docs/model.md, "Outputs and metrics")
    steps : the samples of the continuous solution, increasing in time: the solver's steps and the
        dense output inside them (see the module docstring), as arrays time_s, gallery_pressure_pa,
        ring_position_m, eccentricity_pu, valve_opening_pu and optionally
        valve_window_bernoulli_ratio; the output grid is merged in here
    max_displacement_m3 : D(e_max), for the fixed-displacement comparison pump [m3/rev]
    """
    frame = _columns(frame)
    t = frame["time_s"]
    n = frame["engine_speed_rpm"]
    p_g = frame["gallery_pressure_pa"]
    regulating = frame["ring_position_m"] > 0.0
    t_st, p_st, reg_st = _merged(np.asarray(steps["time_s"]), t, np.asarray(steps["gallery_pressure_pa"]), p_g,
                                 np.asarray(steps["ring_position_m"]) > 0.0, regulating)
    threshold = OSCILLATION_THRESHOLD_PU * pressure_base_pa
    swings = _swings(p_st[reg_st], threshold) if reg_st.any() else 0
    ripple = _ripple(t_st, p_st, reg_st)

    # hydraulic drive power P1 Q and the same pump at fixed e_max with a relief valve holding
    # the same outlet pressure (thesis Fig 1.5 argument): P1 * D_max * n_pump / 60
    p1 = frame["outlet_pressure_pa"]
    power = frame["drive_power_w"]
    fixed_power = p1 * max_displacement_m3 * speed_ratio * n / 60.0
    energy = float(np.trapezoid(power, t)) if len(t) > 1 else np.nan
    fixed_energy = float(np.trapezoid(fixed_power, t)) if len(t) > 1 else np.nan

    out = nan_metrics()
    out.update(
        regulated_pressure_pa=float(p_g[regulating].mean()) if regulating.any() else np.nan,
        max_gallery_pressure_pa=float(np.nanmax(p_st)), min_gallery_pressure_pa=float(np.nanmin(p_st)),
        min_eccentricity_pu=float(min(np.min(frame["eccentricity_pu"]), np.min(steps["eccentricity_pu"]))),
        max_valve_opening_pu=float(max(np.max(frame["valve_opening_pu"]), np.max(steps["valve_opening_pu"]))),
        ripple_pa=ripple, oscillating=bool(swings >= _MIN_SWINGS),
        overshoot_pa=_overshoot(step_times_s, t_st, p_st),
        cycle_energy_j=energy, fixed_pump_energy_j=fixed_energy, energy_saved_j=fixed_energy - energy,
    )
    # volumetric efficiency over the run: delivered over kinematic volume, int (Q_p - Q_leak) dt / int Q_p dt
    if "leakage_flow_m3s" in frame:
        out["volumetric_efficiency"] = volumetric_efficiency(t, frame["pump_flow_m3s"], frame["leakage_flow_m3s"])
    if "relief_flow_m3s" in frame:
        out["max_relief_flow_m3s"] = float(np.max(frame["relief_flow_m3s"]))
    # largest window velocity per Bernoulli limit (> 1: the window law is outside its validity)
    ratio = frame.get("valve_window_bernoulli_ratio")
    if ratio is not None:
        ratios = [ratio, np.asarray(steps.get("valve_window_bernoulli_ratio", ratio))]
        out["max_window_bernoulli_ratio"] = float(max(np.nanmax(r, initial=0.0) for r in ratios))
    if measured is not None:
        ref = np.interp(measured["time_s"].to_numpy(float), t, p_g, left=np.nan, right=np.nan)
        err = ref - measured["gallery_pressure_pa"].to_numpy(float)
        err = err[np.isfinite(err)]
        if len(err):
            out["rmse_pa"] = float(np.sqrt(np.mean(err ** 2)))
            out["max_error_pa"] = float(np.max(np.abs(err)))
    return out
