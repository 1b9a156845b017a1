"""The reference of every column vdop-doe writes: runs.parquet, the time series, sensitivity.parquet.

``docs/outputs.md`` is :func:`markdown` written by ``docs/make_reference.py`` (a test regenerates
it and fails when it is out of date).  The column names, their order and what the code knows of
them come from the code: the time series' units are those the store writes into each Arrow
field's metadata (:data:`model.system.OUTPUT_UNITS`), their precision the batch format's
(:mod:`pipeline.batches`), the metrics :data:`model.metrics.METRIC_NAMES` and
:data:`~model.metrics.STABILITY_METRIC_NAMES`, the warning codes :data:`model.simulate.WARNINGS`,
the statuses :class:`model.stops.Status`, the sensitivity columns
:data:`pipeline.analysis.study.INDEX_COLUMNS`.  Each column's definition (and a metric's unit)
is kept here, one entry a column; a column of the code without an entry, or an entry for a
column the code no longer has, makes :func:`markdown` raise.
"""
from __future__ import annotations

from typing import Mapping

from model.names import (FLAG_NAMES, METRIC_NAMES, OSCILLATION_THRESHOLD_PU, OUTPUT_UNITS, STABILITY_FLAG_NAMES,
                         STABILITY_METRIC_NAMES, WARNINGS)
from model.stops import Status

from . import batches, store
from .worker import STATUS_INVALID
from .analysis.study import INDEX_COLUMNS, TIME_COLUMNS

__all__ = ["markdown", "RUN_COLUMNS", "METRICS", "SERIES", "SENSITIVITY_COLUMNS"]

# runs.parquet's columns before and around the metrics: (unit, type, definition)
RUN_COLUMNS: dict[str, tuple[str, str, str]] = {
    "run_id": ("-", "string", "the run's id: a digest of the pump's values, the scenario, the solver and its "
                              "options and the model version; the same inputs give the same id"),
    "case_index": ("-", "int64", "the run's row in design.parquet (design order)"),
    "label": ("-", "string", "the case's label: base, spool.spring_rate x1.5, ... (one-at-a-time), or the "
                             "design's"),
    "varied": ("-", "string", "one-at-a-time designs: the factor this run varies (null for the base run)"),
    "level_scale": ("-", "float64", "one-at-a-time designs: the level as a multiplier of the base value "
                                    "(scale factors)"),
    "level_value": ("the factor's", "float64", "one-at-a-time designs: the varied factor's absolute value"),
    "<factor key>": ("the key's (docs/parameters.md)", "float64",
                     "one column per factor, e.g. spool.spring_rate: the value this run used, SI"),
    "status": ("-", "string", "how the run ended: " + ", ".join(s.label for s in Status)
                              + f" (and {STATUS_INVALID}: the case's pump values are refused by the parameter checks)"),
    "n_warnings": ("count", "int64", "how many distinct warning codes the run has (0 when none)"),
    "warnings": ("-", "string", "the run's distinct warning codes, comma-separated (\"\" when none): "
                                "the run is outside the model's validity but did run; codes below"),
    "message": ("-", "string", "the solver's message, or why the run failed"),
}
# where the metrics go between them (runs.parquet: ... status, n_warnings, warnings, message, metrics)
_BEFORE_METRICS = tuple(RUN_COLUMNS)

# metric: (unit, definition); the definitions of docs/model.md, "Outputs and metrics"
METRICS: dict[str, tuple[str, str]] = {
    "cracking_speed_rpm": ("rpm", "engine speed where the spool first leaves its seat (located event); NaN if "
                                  "never"),
    "onset_speed_rpm": ("rpm", "engine speed where the ring first leaves maximum eccentricity: regulation starts"),
    "regulated_pressure_pa": ("Pa", "mean P_g over the output times in regulation (ring off its stop); NaN "
                                    "without regulation"),
    "max_gallery_pressure_pa": ("Pa", "largest P_g"),
    "min_gallery_pressure_pa": ("Pa", "smallest P_g"),
    "min_eccentricity_pu": ("pu", "smallest e / e_max"),
    "max_valve_opening_pu": ("pu", "largest h / d_h"),
    "ripple_pa": ("Pa", "largest peak-to-peak of P_g within any whole-second window [k, k+1] s of regulation"),
    "oscillating": ("-", "at least 10 swings of P_g larger than "
                            f"{OSCILLATION_THRESHOLD_PU:g} pu in regulation: a sustained oscillation"),
    "overshoot_pa": ("Pa", "largest P_g above its settled value within 2 s after a speed step (step profiles)"),
    "cycle_energy_j": ("J", "drive energy, the integral of P1 Q_pump dt"),
    "fixed_pump_energy_j": ("J", "the same for a fixed pump at e_max with a relief valve at the same outlet "
                                 "pressure"),
    "energy_saved_j": ("J", "fixed_pump_energy_j - cycle_energy_j (time-domain studies)"),
    "rmse_pa": ("Pa", "root-mean-square error of P_g against the study's measured trace"),
    "max_error_pa": ("Pa", "largest error of P_g against the study's measured trace"),
    "solver_steps": ("count", "accepted solver steps"),
    "solver_nfev": ("count", "right-hand-side evaluations"),
    "wall_time_s": ("s", "the run's wall time"),
    "max_window_bernoulli_ratio": ("1", "largest valve-window velocity over its Bernoulli limit (above 1: "
                                        "outside any real flow; warning window_law_bound)"),
    "open_from_start": ("-", "the profile starts above the cracking speed"),
    "regulating_from_start": ("-", "the profile starts above the onset speed"),
    "volumetric_efficiency": ("1", "integral of (Q_pump - Q_leak) dt over the integral of Q_pump dt (steady: the "
                                   "sums); 1 without leakage"),
    "max_relief_flow_m3s": ("m3/s", "largest flow through the outlet's relief valve (0 without one)"),
    "stable": ("-", "steady studies: the loop linearised at every speed's equilibrium is stable (every "
                       "Re lambda < 0)"),
    "least_damped_frequency_hz": ("Hz", "steady studies: f of the least-damped mode over the run's speeds; NaN "
                                        "when no speed has a free body"),
    "least_damped_damping_ratio": ("1", "steady studies: zeta of that mode"),
    "unstable_from_rpm": ("rpm", "steady studies: the lowest of the run's speeds that is unstable; NaN when all "
                                 "are stable"),
}

# time-series column: definition (units from OUTPUT_UNITS, as the store writes them)
SERIES: dict[str, str] = {
    "time_s": "output time (the profile's grid); steady studies: NaN",
    "engine_speed_rpm": "engine speed n from the profile",
    "pump_flow_m3s": "pump delivery Q_pump = D(e) n_pump / 60",
    "engine_flow_m3s": "the engine's flow Q_engine (with a gallery volume: its draw Q_e(P_g))",
    "control_flow_m3s": "control flow Q_ctrl through restrictor and valve window",
    "gallery_pressure_pa": "main-gallery pressure P_g (gauge)",
    "outlet_pressure_pa": "pump outlet pressure P1 = P_g + dP_OFCA",
    "spring_chamber_pressure_pa": "spring-chamber pressure P2 (the state with chamber.compressible)",
    "orifice_dp_pa": "pressure drop over the restrictor, P1 - P2",
    "spool_position_m": "spool travel x_s from its seat",
    "valve_opening_m": "uncovered height h of the valve hole",
    "ring_position_m": "ring travel x_r from maximum eccentricity",
    "eccentricity_m": "eccentricity e = e_max - x_r",
    "drive_power_w": "hydraulic drive power P1 Q_pump",
    "gallery_pressure_pu": "P_g / per_unit.pressure",
    "outlet_pressure_pu": "P1 / per_unit.pressure",
    "pump_flow_pu": "Q_pump / per_unit.flow",
    "engine_flow_pu": "Q_engine / per_unit.flow",
    "eccentricity_pu": "e / geometry.max_eccentricity",
    "valve_opening_pu": "h / valve.hole_diameter",
    "valve_window_velocity_ms": "mean velocity Q_ctrl / A(h) in the uncovered window",
    "valve_window_bernoulli_ratio": "that velocity over the Bernoulli limit sqrt(2 P2 / rho) (> 1: outside any "
                                    "real flow)",
    "leakage_flow_m3s": "internal leakage Q_leak, outlet to inlet (0 without leakage)",
    "relief_flow_m3s": "relief-valve flow (0 without a valve)",
    "volumetric_efficiency": "eta_v = 1 - Q_leak / Q_pump",
    "oil_viscosity_m2s": "oil kinematic viscosity nu at the instant's oil temperature",
    "gallery_inflow_m3s": "the OFCA's flow Q_in into the gallery (without a gallery volume: the engine flow)",
}

# sensitivity.parquet's columns: (unit, type, definition)
SENSITIVITY_COLUMNS: dict[str, tuple[str, str, str]] = {
    "metric": ("-", "string", "the runs.parquet metric analysed"),
    "factor": ("-", "string", "the factor (a pump key); anova's residual row: (higher order)"),
    "factor_2": ("-", "string", "the second factor of a pair index (S2, interaction_share), else null"),
    "method": ("-", "string", "the method the design chose: sobol (saltelli), morris, prcc (latin_hypercube, "
                              "sobol, halton, list, csv), one_at_a_time, anova (full_factorial)"),
    "index": ("-", "string", "the index: S1, ST, S2 (sobol); mu, mu_star, sigma (morris); prcc; delta, relative, "
                             "elasticity, elasticity_fit (one_at_a_time); main_share, main_effect, "
                             "interaction_share, residual_share (anova)"),
    "level": ("the factor's", "float64", "the factor's level of a per-level index (one_at_a_time, main_effect), "
                                         "else NaN"),
    "scale": ("1", "float64", "that level over the base value, else NaN"),
    "value": ("1, or the metric's (mu, mu_star, sigma, delta, main_effect)", "float64", "the index"),
    "conf_low": ("as value", "float64", "lower end of the bootstrap confidence interval (NaN without one)"),
    "conf_high": ("as value", "float64", "upper end of that interval"),
    "n_runs": ("count", "int64", "runs the index was computed from"),
    "n_dropped": ("count", "int64", "runs of the design dropped for this metric's analysis (analyze "
                                    "--drop-failed, --drop-undefined); 0 when none"),
}
_TIME_COLUMNS_DOC = {
    "time_s": "output time", "signal": "the time series analysed (gallery_pressure_pa, eccentricity_pu, "
                                       "valve_opening_pu)",
    "factor": "the factor", "index": "S1, ST (saltelli) or mu_star (morris)", "value": "the index at that time",
    "conf_low": "lower end of its confidence interval", "conf_high": "upper end",
}


def _check(columns, doc: Mapping, what: str) -> None:
    missing = [c for c in columns if c not in doc]
    stale = [c for c in doc if c not in columns]
    if missing or stale:
        raise RuntimeError(f"pipeline/outputs.py: {what}: columns without an entry {missing}, entries for no "
                           f"column {stale}; allowed: one entry for each column of the code")


def _row(*cells: str) -> str:
    return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"


def markdown() -> str:
    """docs/outputs.md."""
    metrics = list(METRIC_NAMES) + list(STABILITY_METRIC_NAMES)
    _check(metrics, METRICS, "runs.parquet metrics")
    _check(list(OUTPUT_UNITS), SERIES, "time series")
    _check(INDEX_COLUMNS, SENSITIVITY_COLUMNS, "sensitivity.parquet")
    _check(TIME_COLUMNS, _TIME_COLUMNS_DOC, "sensitivity_timeseries.parquet")
    _check(list(store.WARNING_COLUMNS), {c: 0 for c in _BEFORE_METRICS if c in ("n_warnings", "warnings")},
           "runs.parquet warning columns")
    flags = set(FLAG_NAMES) | set(STABILITY_FLAG_NAMES)
    lines = [
        "# Outputs: every column vdop-doe writes",
        "",
        "<!-- Generated by docs/make_reference.py from the code (pipeline/outputs.py); do not edit by hand:",
        "     run `python docs/make_reference.py` after changing a column. -->",
        "",
        "Everything is SI inside the files (`vdop-doe show` prints pressures in bar, `--all` in SI). The",
        "equations behind the columns: [docs/model.md](model.md#outputs-and-metrics); the keys of the",
        "factor columns: [docs/parameters.md](parameters.md).",
        "",
        "## runs.parquet",
        "",
        "One row per run of the current design, in design order: the columns below, then one column per",
        "metric. Steady studies add the stability metrics after the others; a time-domain study's",
        "table has no such columns.",
        "",
        _row("column", "unit", "type", "definition"), "|---|---|---|---|",
    ]
    lines += [_row(f"`{c}`", u, t, d) for c, (u, t, d) in RUN_COLUMNS.items()]
    lines += ["", "### Metrics", "",
              "Computed on the densely sampled continuous solution (the solver's steps, points inside each",
              "step and the output grid). A failed run's metrics are NaN (flags null).", "",
              _row("metric", "unit", "type", "definition"), "|---|---|---|---|"]
    for m in metrics:
        unit, definition = METRICS[m]
        kind = "boolean" if m in flags else ("Int64" if unit == "count" else "float64")
        lines.append(_row(f"`{m}`", unit, kind, definition))
    lines += ["", "### Warning codes", "",
              "A run outside the model's validity keeps its status and lists these codes in `warnings`",
              "(`vdop-doe run --strict` counts such a run as failed).", "",
              _row("code", "meaning"), "|---|---|"]
    lines += [_row(f"`{code}`", text) for code, text in WARNINGS.items()]
    lines += ["", "## Time series (`timeseries/`)", "",
              "A Parquet dataset, long format with `run_id`: one row per run and output time. Each field's",
              "Arrow metadata names its `unit` and `precision`. The per-unit columns are not stored: each",
              "is an SI column over a base that the run's record keeps, and",
              "`pipeline.store.load_timeseries` computes them (float64).", "",
              _row("column", "unit", "stored as", "definition"), "|---|---|---|---|",
              _row("`run_id`", "-", "string", "the run (runs.parquet)")]
    for col, unit in OUTPUT_UNITS.items():
        if col in batches.PER_UNIT:
            stored = f"computed: {batches.PER_UNIT[col][0]} / base"
        elif col in batches.EXACT:
            stored = "float64, exact"
        else:
            stored = f"float32, {batches.SIGNIFICANT_BITS} significant bits"
        lines.append(_row(f"`{col}`", unit, stored, SERIES[col]))
    lines += ["", f"A stored float32 value is the float64 result rounded to {batches.SIGNIFICANT_BITS} significant "
              f"bits: a relative error of at most 2^-{batches.SIGNIFICANT_BITS} = {batches.RESOLUTION:.2g}.",
              "", "## sensitivity.parquet", "",
              "Written by `vdop-doe analyze`: one row per (metric, factor[, factor_2][, level], index).",
              "`convergence.parquet` has the same columns and `size` (the design prefix the indices were",
              "computed on; sampled designs).", "",
              _row("column", "unit", "type", "definition"), "|---|---|---|---|"]
    lines += [_row(f"`{c}`", *SENSITIVITY_COLUMNS[c]) for c in INDEX_COLUMNS]
    lines += ["", "### sensitivity_timeseries.parquet", "",
              "Saltelli and Morris designs: the indices of the gallery pressure, eccentricity and valve",
              "opening at every output time.", "",
              _row("column", "definition"), "|---|---|"]
    lines += [_row(f"`{c}`", _TIME_COLUMNS_DOC[c]) for c in TIME_COLUMNS]
    return "\n".join(lines) + "\n"
