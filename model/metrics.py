"""Per-run KPIs from a simulated trajectory (model-spec §7).

Regulation means the control ring is off its maximum-eccentricity stop (x_r > 0).  Ripple and
oscillation are judged on the solver's own accepted steps, which resolve a 200-250 Hz limit
cycle that a 10 Hz output grid would alias.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

__all__ = ["METRIC_NAMES", "run_metrics", "nan_metrics", "OSCILLATION_THRESHOLD_PU"]

METRIC_NAMES = (
    "cracking_speed_rpm", "onset_speed_rpm", "regulated_pressure_pa", "max_gallery_pressure_pa",
    "min_gallery_pressure_pa", "min_eccentricity_pu", "max_valve_opening_pu", "ripple_pa", "oscillating",
    "overshoot_pa", "cycle_energy_j", "fixed_pump_energy_j", "energy_saved_j", "solver_steps", "solver_nfev",
    "wall_time_s", "rmse_pa", "max_error_pa",
)

# a sustained swing of P_g larger than this (per unit of the pressure base) counts as oscillation
OSCILLATION_THRESHOLD_PU = 0.02
_MIN_SWINGS = 10          # a speed-step transient gives one or two swings, a limit cycle hundreds
_RIPPLE_WINDOW_S = 1.0
_OVERSHOOT_WINDOW_S = 2.0


def nan_metrics() -> dict:
    out = {name: np.nan for name in METRIC_NAMES}
    out["oscillating"] = None
    return out


def _first_speed(mask, speed):
    idx = np.flatnonzero(mask)
    return float(speed[idx[0]]) if len(idx) else np.nan


def _swings(p, threshold):
    """Number of reversals of p that exceed threshold (hysteresis turning-point count)."""
    count, direction, ref = 0, 0, p[0] if len(p) else 0.0
    extreme = ref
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


def _ripple(t, p, regulating):
    """Largest peak-to-peak of P_g within any 1 s window of the regulating steps [Pa]."""
    if not regulating.any():
        return 0.0
    t, p = t[regulating], p[regulating]
    bins = np.floor(t / _RIPPLE_WINDOW_S).astype(np.int64)       # t is increasing: bins are runs
    starts = np.concatenate(([0], np.flatnonzero(np.diff(bins)) + 1))
    return float(np.max(np.maximum.reduceat(p, starts) - np.minimum.reduceat(p, starts)))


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


def run_metrics(frame: pd.DataFrame, steps: pd.DataFrame, *, pressure_base_pa: float, max_displacement_m3: float,
                speed_ratio: float, step_times_s=(), measured: pd.DataFrame | None = None) -> dict:
    """KPIs of one run.

    Parameters
    ----------
    frame : output-grid time series (spec §7 columns)
    steps : the same variables at the solver's accepted steps (time_s, gallery_pressure_pa, ring_position_m,
        engine_speed_rpm, valve_opening_m, outlet_pressure_pa, pump_flow_m3s)
    max_displacement_m3 : D(e_max), for the fixed-displacement comparison pump [m3/rev]
    """
    t = frame["time_s"].to_numpy()
    n = frame["engine_speed_rpm"].to_numpy()
    p_g = frame["gallery_pressure_pa"].to_numpy()
    t_st, p_st = steps["time_s"].to_numpy(), steps["gallery_pressure_pa"].to_numpy()
    reg_st = steps["ring_position_m"].to_numpy() > 0.0
    regulating = frame["ring_position_m"].to_numpy() > 0.0
    threshold = OSCILLATION_THRESHOLD_PU * pressure_base_pa
    swings = _swings(p_st[reg_st], threshold) if reg_st.any() else 0
    ripple = _ripple(t_st, p_st, reg_st)

    # hydraulic drive power P1 Q and the same pump at fixed e_max with a relief valve holding
    # the same outlet pressure (thesis Fig 1.5 argument): P1 * D_max * n_pump / 60
    p1 = frame["outlet_pressure_pa"].to_numpy()
    power = frame["drive_power_w"].to_numpy()
    fixed_power = p1 * max_displacement_m3 * speed_ratio * n / 60.0
    energy = float(np.trapezoid(power, t)) if len(t) > 1 else np.nan
    fixed_energy = float(np.trapezoid(fixed_power, t)) if len(t) > 1 else np.nan

    out = nan_metrics()
    out.update(
        cracking_speed_rpm=_first_speed(steps["valve_opening_m"].to_numpy() > 0.0, steps["engine_speed_rpm"].to_numpy()),
        onset_speed_rpm=_first_speed(reg_st, steps["engine_speed_rpm"].to_numpy()),
        regulated_pressure_pa=float(p_g[regulating].mean()) if regulating.any() else np.nan,
        max_gallery_pressure_pa=float(np.nanmax(p_st)), min_gallery_pressure_pa=float(np.nanmin(p_st)),
        min_eccentricity_pu=float(frame["eccentricity_pu"].min()),
        max_valve_opening_pu=float(frame["valve_opening_pu"].max()),
        ripple_pa=ripple, oscillating=bool(swings >= _MIN_SWINGS),
        overshoot_pa=_overshoot(step_times_s, t_st, p_st),
        cycle_energy_j=energy, fixed_pump_energy_j=fixed_energy, energy_saved_j=fixed_energy - energy,
    )
    if measured is not None:
        ref = np.interp(measured["time_s"].to_numpy(float), t, p_g, left=np.nan, right=np.nan)
        err = ref - measured["gallery_pressure_pa"].to_numpy(float)
        err = err[np.isfinite(err)]
        if len(err):
            out["rmse_pa"] = float(np.sqrt(np.mean(err ** 2)))
            out["max_error_pa"] = float(np.max(np.abs(err)))
    return out
