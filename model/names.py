"""The names a model's results are read by: time-series columns and their units, metrics and flags,
warning codes.

The one list of each (runs.parquet's metric columns, the time series' units, the warnings' codes),
in a module that imports nothing, so that the pipeline's tables, checks and texts can know them
without loading the model's numerics.  :mod:`model.system`, :mod:`model.metrics` and
:mod:`model.simulate` use them and re-export them under their former names.
"""
from __future__ import annotations

__all__ = ["STATE_NAMES", "OUTPUT_UNITS", "METRIC_NAMES", "FLAG_NAMES", "STABILITY_METRIC_NAMES",
           "STABILITY_FLAG_NAMES", "OSCILLATION_THRESHOLD_PU", "WARNINGS"]

STATE_NAMES = ("spool_position_m", "spool_velocity_ms", "ring_position_m", "ring_velocity_ms")

OUTPUT_UNITS = {
    "time_s": "s", "engine_speed_rpm": "rpm", "pump_flow_m3s": "m3/s", "engine_flow_m3s": "m3/s",
    "control_flow_m3s": "m3/s", "gallery_pressure_pa": "Pa", "outlet_pressure_pa": "Pa",
    "spring_chamber_pressure_pa": "Pa", "orifice_dp_pa": "Pa", "spool_position_m": "m",
    "valve_opening_m": "m", "ring_position_m": "m", "eccentricity_m": "m", "drive_power_w": "W",
    "gallery_pressure_pu": "pu", "outlet_pressure_pu": "pu", "pump_flow_pu": "pu", "engine_flow_pu": "pu",
    "eccentricity_pu": "pu", "valve_opening_pu": "pu",
    "valve_window_velocity_ms": "m/s", "valve_window_bernoulli_ratio": "1",
    "leakage_flow_m3s": "m3/s", "relief_flow_m3s": "m3/s", "volumetric_efficiency": "1",
    "oil_viscosity_m2s": "m2/s", "gallery_inflow_m3s": "m3/s",
}

METRIC_NAMES = (   # in the order of runs.parquet's metric columns (the one list of them)
    "cracking_speed_rpm", "onset_speed_rpm", "regulated_pressure_pa", "max_gallery_pressure_pa",
    "min_gallery_pressure_pa", "min_eccentricity_pu", "max_valve_opening_pu", "ripple_pa", "oscillating",
    "overshoot_pa", "cycle_energy_j", "fixed_pump_energy_j", "energy_saved_j", "rmse_pa", "max_error_pa",
    "solver_steps", "solver_nfev", "wall_time_s", "max_window_bernoulli_ratio", "open_from_start",
    "regulating_from_start", "volumetric_efficiency", "max_relief_flow_m3s",
)
# flags: None where a run has no value (failed), never False
FLAG_NAMES = ("oscillating", "open_from_start", "regulating_from_start")
# what steady runs add (model.stability.stability_metrics): in runs.parquet after METRIC_NAMES, in
# this order, when some run of the study has them (a time-domain study's table has no such columns)
STABILITY_METRIC_NAMES = ("stable", "least_damped_frequency_hz", "least_damped_damping_ratio", "unstable_from_rpm")
STABILITY_FLAG_NAMES = ("stable",)

# a sustained swing of P_g larger than this (per unit of the pressure base) counts as oscillation
OSCILLATION_THRESHOLD_PU = 0.02

# A run outside the model's validity keeps its status (it did run) and carries these codes, stable
# names a table can count and filter on; code -> what it means.
WARNINGS = {
    "speed_above_max": "the pump shaft speed exceeds geometry.max_speed_rpm (inlet filling is not modelled)",
    "window_law_bound": "the valve window velocity exceeds its Bernoulli limit (max_window_bernoulli_ratio > 1: "
                        "the window flow law is outside its validity)",
}
