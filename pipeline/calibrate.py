"""``vdop-doe calibrate``: fit pump parameters to targets, through the study machinery.

A calibration file names a pump, the parameters to fit (bounds, linear or log scale), named
scenarios and targets::

    name: thesis                        # results/thesis/
    pump: ../pumps/reference.yaml       # relative to this file's folder
    solver: fast
    jobs: 2
    seed: 0
    scenarios:
      ramp: {profile: {kind: ramp, start_rpm: 0, end_rpm: 3000, duration_s: 50}, output_rate_hz: 10}
      steady: {profile: {kind: steady, speeds_rpm: [1000, 3000]}}
    parameters:
      spool.precompression: {bounds: [6.0e-3, 1.1e-2]}            # scale: linear (default)
      ring.spring_rate: {bounds: [1.0e4, 4.0e4], scale: log}
    targets:
      - {scenario: ramp, metric: cracking_speed_rpm, value: 1800, unit: rpm}
      - {scenario: ramp, metric: regulated_pressure_pa, value: 0.93, unit: pu, weight: 2,
         overrides: {ring.spring_rate: {scale: 0.5}}}             # a variant of the pump
      - {scenario: steady, series: gallery_pressure_pa, at_rpm: 3000, value: 3.1, unit: bar}
      - {scenario: ramp, measured: traces/gallery.csv}            # RMSE of the gallery pressure
    fit: {starts: 4, max_evaluations: 40}

Each target contributes a weighted, normalised residual ``sqrt(w) (y_model - y) / norm`` (norm:
|value| unless given, in the target's unit); a measured trace contributes one residual per sample,
``sqrt(w / N) (P_model(t_i) - P_i) / norm`` (norm default 1 pu), so its sum of squares is
``w (RMSE / norm)^2``.  A target whose model value is undefined (no regulation, a failed run)
gets the residual ``sqrt(w) * UNDEFINED_RESIDUAL``.  Values are converted to SI at load.

The fit is ``scipy.optimize.least_squares`` (trust region reflective, bounded) on the parameters
mapped to the unit cube (linear or logarithmic), from the pump file's values and from a seeded
Latin hypercube of further starts; the Jacobian is forward differences in the unit cube, all of its
columns' runs executed as one parallel batch.  Every evaluation is a set of runs (one per scenario
and pump variant) resolved, planned and executed by the study machinery under
``results/<name>/runs/<scenario>/`` (records, time series, ``runs.parquet``): a run id hashes the
resolved pump and scenario, so a point asked for again, now or by a later invocation, reuses its
finished run.

Outputs in ``results/<name>/``: ``fitted_pump.yaml`` (the pump file with the fitted values and a
comment header saying how it was made), ``fit_report.md``, ``fit.json`` and ``fit_targets.parquet``
(residual per target).  The report includes a local identifiability check at the optimum: the
singular values and rank of the Jacobian of the residuals in relative parameter changes
(d r / d ln p) and the parameter correlation matrix from (J^T J)^+.
"""
from __future__ import annotations

import json
import math
import os
import re
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from functools import partial
from pathlib import Path
from typing import Any, Callable, Mapping, TextIO

import numpy as np
import pandas as pd
import yaml

from model.params import ParameterError, Pump, did_you_mean, get_value, load_pump, numeric_keys, pump_from_dict, to_dict, \
    with_overrides
from model.profiles import ProfileError, SteadySpeeds, profile_from_dict
from model.names import OUTPUT_UNITS

from . import execution, store
from .designs import Case, resolve_cases
from .planning import unique_cases
from .progress import FitProgress, compile_note
from .study import (MEASURED_COLUMNS, SAFE_NAME, ScalarChecks, Study, StudyError, is_number, read_study_yaml,
                    resolve_path)

__all__ = ["CalibrationError", "Calibration", "Parameter", "Target", "FitResult", "load_calibration",
           "calibrate", "write_fitted_pump", "write_outputs", "report_markdown", "CALIBRATION_KEYS", "UNITS"]

CalibrationError = StudyError       # the same one-line error (file, key, allowed values) as study files

CALIBRATION_KEYS = ("name", "description", "pump", "scenarios", "parameters", "targets", "fit", "seed", "jobs",
                    "solver", "solver_options", "timeout_s")
_REQUIRED = ("name", "pump", "scenarios", "parameters", "targets")
PARAMETER_KEYS = ("bounds", "scale", "start")
SCALES = ("linear", "log")
TARGET_KEYS = ("name", "scenario", "metric", "series", "at_rpm", "at_s", "measured", "value", "unit", "weight",
               "norm", "overrides", "ratio_to")
FIT_KEYS = {"starts": (int, 4), "max_evaluations": (int, 40), "diff_step": (float, 1e-3),
            "tolerance": (float, 1e-8), "include_base": (bool, True), "identifiability_tolerance": (float, 1e-3)}
DEFAULT_SOLVER = "fast"
UNDEFINED_RESIDUAL = 10.0       # residual of a target whose model value is undefined (10 norms off)
ROUND_DIGITS = 6                # significant digits of the fitted values written out
BOUND_MARGIN = 1e-6             # a parameter within this fraction of its range from a bound has hit it

# metrics of runs.parquet that make sense as targets (not the solver's bookkeeping)
TARGET_METRICS = ("cracking_speed_rpm", "onset_speed_rpm", "regulated_pressure_pa", "max_gallery_pressure_pa",
                  "min_gallery_pressure_pa", "min_eccentricity_pu", "max_valve_opening_pu", "ripple_pa",
                  "overshoot_pa", "cycle_energy_j", "fixed_pump_energy_j", "energy_saved_j", "rmse_pa",
                  "max_error_pa")
TARGET_SERIES = tuple(c for c in OUTPUT_UNITS if c not in ("time_s",))


def _pressure_pu(pump: Pump) -> float:
    return pump.per_unit.pressure


def _flow_pu(pump: Pump) -> float:
    return pump.per_unit.flow


# quantity suffix -> {unit: factor to SI, or a function of the pump for per-unit bases}
UNITS: dict[str, dict[str, Any]] = {
    "_pa": {"Pa": 1.0, "kPa": 1e3, "bar": 1e5, "MPa": 1e6, "psi": 6894.757293168, "pu": _pressure_pu},
    "_rpm": {"rpm": 1.0},
    "_pu": {"pu": 1.0},
    "_m3s": {"m3/s": 1.0, "L/min": 1e-3 / 60.0, "pu": _flow_pu},
    "_m": {"m": 1.0, "mm": 1e-3},
    "_j": {"J": 1.0, "kJ": 1e3},
    "_w": {"W": 1.0, "kW": 1e3},
    "ratio": {"1": 1.0},
}


def _units_of(quantity: str) -> tuple[str, dict[str, Any]]:
    for suffix, units in UNITS.items():
        if quantity.endswith(suffix):
            return suffix, units
    raise KeyError(quantity)


# ------------------------------------------------------------------------------- the file


@dataclass(frozen=True)
class Parameter:
    """A fitted pump parameter: SI bounds and the map from the unit cube (linear or log)."""

    key: str
    lo: float
    hi: float
    scale: str = "linear"
    start: float | None = None

    def value(self, u: float) -> float:
        """Parameter value at unit-cube coordinate u in [0, 1]."""
        u = min(max(float(u), 0.0), 1.0)
        if self.scale == "log":
            return float(self.lo * (self.hi / self.lo) ** u)
        return float(self.lo + u * (self.hi - self.lo))

    def unit(self, value: float) -> float:
        """Inverse of :meth:`value`."""
        if self.scale == "log":
            return float(math.log(value / self.lo) / math.log(self.hi / self.lo))
        return float((value - self.lo) / (self.hi - self.lo))

    def dlnp_du(self, u: float) -> float:
        """d ln p / d u, to turn unit-cube sensitivities into relative ones."""
        if self.scale == "log":
            return math.log(self.hi / self.lo)
        return (self.hi - self.lo) / self.value(u)


@dataclass(frozen=True)
class Target:
    """One target: a metric, a series value at a speed/time, or a measured trace (SI values)."""

    name: str
    scenario: str
    kind: str                               # "metric", "series" or "measured"
    quantity: str                           # metric or series column; "gallery_pressure_pa" for measured
    value: float                            # SI (or a ratio); NaN for measured
    norm: float                             # SI (or a ratio)
    weight: float = 1.0
    unit: str = ""
    value_in_unit: float = math.nan
    norm_in_unit: float = math.nan
    overrides: dict[str, Any] = field(default_factory=dict)   # key -> ("value", v) | ("scale", s)
    at_rpm: float | None = None
    at_s: float | None = None
    measured: pd.DataFrame | None = None
    measured_path: Path | None = None
    ratio_to: str | None = None

    @property
    def variant(self) -> str:
        """A stable name of the pump variant (its overrides), '' for the pump itself."""
        return ", ".join(f"{k} {'x' if kind == 'scale' else '='}{v:g}"
                         for k, (kind, v) in sorted(self.overrides.items()))


@dataclass(frozen=True)
class Calibration:
    """A validated calibration file."""

    name: str
    source: Path
    pump_path: Path
    pump: Pump
    scenarios: dict[str, dict[str, Any]]    # name -> {"profile": obj, "raw": {...}, "output_rate_hz": ..}
    parameters: list[Parameter]
    targets: list[Target]
    fit: dict[str, Any]
    seed: int
    jobs: int
    solver: str
    solver_options: dict[str, Any]
    timeout_s: float | None
    description: str = ""


def load_calibration(path: str | Path) -> Calibration:
    """Read and validate a whole calibration file; raises :class:`CalibrationError` on the first problem."""
    source = Path(path)
    data = read_study_yaml(source, what="calibration")
    if not isinstance(data, dict):
        raise CalibrationError(source, "<top level>", "expected a mapping of calibration keys ("
                               + ", ".join(_REQUIRED) + ", ...), got " + type(data).__name__)
    return _Loader(source.resolve(), data).calibration()


class _Loader(ScalarChecks):
    default_solver = DEFAULT_SOLVER     # calibration runs many points: the fast solver
    file_kind = "calibration"
    def __init__(self, source: Path, data: dict[str, Any]):
        self.source, self.data = source, data

    def error(self, key: str, message: str) -> CalibrationError:
        return CalibrationError(self.source, key, message)

    def calibration(self) -> Calibration:
        self._check_keys(CALIBRATION_KEYS, _REQUIRED)
        name = self._name()
        pump_path, pump = self._pump()
        scenarios = self._scenarios()
        parameters = self._parameters(pump)
        targets = self._targets(pump, scenarios)
        return Calibration(
            name=name, source=self.source, pump_path=pump_path, pump=pump, scenarios=scenarios,
            parameters=parameters, targets=targets, fit=self._fit(), seed=self._int("seed", 0, 0),
            jobs=self._jobs(), solver=self._solver(), solver_options=self._solver_options(),
            timeout_s=self._timeout(), description=str(self.data.get("description", "")))

    def _scenarios(self) -> dict[str, dict[str, Any]]:
        raw = self.data["scenarios"]
        if not isinstance(raw, dict) or not raw:
            raise self.error("scenarios", f"got {raw!r}; allowed: a non-empty mapping "
                                          "{name: {profile: {kind: ...}, output_rate_hz: 10}}")
        out = {}
        for name, spec in raw.items():
            where = f"scenarios.{name}"
            if not isinstance(name, str) or not SAFE_NAME.match(name):
                raise self.error(where, "allowed scenario names: letters, digits, '_', '-', '.' (a folder name)")
            if not isinstance(spec, dict):
                raise self.error(where, f"got {spec!r}; allowed: a mapping with profile, output_rate_hz")
            for key in spec:
                if key not in ("profile", "output_rate_hz"):
                    raise self.error(f"{where}.{key}", "unknown key; allowed: profile, output_rate_hz"
                                     + did_you_mean(key, ("profile", "output_rate_hz")))
            if "profile" not in spec:
                raise self.error(f"{where}.profile", "missing; e.g. {kind: ramp, start_rpm: 0, end_rpm: 3000, "
                                                     "duration_s: 50}")
            try:
                profile = profile_from_dict(spec["profile"], base_dir=self.source.parent)
            except ProfileError as err:
                raise self.error(where, str(err)) from None
            rate = spec.get("output_rate_hz", 10.0)
            if not is_number(rate) or rate <= 0:
                raise self.error(f"{where}.output_rate_hz", f"got {rate!r}; allowed: a number > 0 [Hz]")
            raw_profile = dict(spec["profile"])
            if raw_profile.get("kind") == "table" and "path" in raw_profile:
                raw_profile["path"] = str(resolve_path(self.source, raw_profile["path"]))
            out[name] = {"profile": profile, "raw": raw_profile, "output_rate_hz": float(rate)}
        return out

    def _parameters(self, pump: Pump) -> list[Parameter]:
        raw = self.data["parameters"]
        if not isinstance(raw, dict) or not raw:
            raise self.error("parameters", f"got {raw!r}; allowed: a non-empty mapping "
                                           "{parameter.key: {bounds: [lo, hi], scale: linear|log}}")
        allowed = numeric_keys(pump)
        out = []
        for key, spec in raw.items():
            where = f"parameters.{key}"
            if key not in allowed:
                raise self.error(where, "unknown parameter key; allowed: a numeric pump parameter such as "
                                        "spool.spring_rate" + did_you_mean(key, allowed))
            if not isinstance(spec, dict):
                raise self.error(where, f"got {spec!r}; allowed: a mapping with bounds: [lo, hi], "
                                        "optional scale: linear|log and start: value")
            for k in spec:
                if k not in PARAMETER_KEYS:
                    raise self.error(f"{where}.{k}", "unknown key; allowed: " + ", ".join(PARAMETER_KEYS)
                                     + did_you_mean(k, PARAMETER_KEYS))
            bounds = spec.get("bounds")
            if (not isinstance(bounds, list) or len(bounds) != 2 or not all(is_number(b) for b in bounds)
                    or not bounds[0] < bounds[1]):
                raise self.error(f"{where}.bounds", f"got {bounds!r}; allowed: [lo, hi] numbers with lo < hi (SI)")
            scale = spec.get("scale", "linear")
            if scale not in SCALES:
                raise self.error(f"{where}.scale", f"got {scale!r}; allowed: {', '.join(SCALES)}"
                                 + did_you_mean(scale, SCALES))
            if scale == "log" and bounds[0] <= 0:
                raise self.error(f"{where}.bounds", f"got {bounds!r}; allowed for scale log: 0 < lo < hi")
            start = spec.get("start")
            if start is not None and (not is_number(start) or not bounds[0] <= start <= bounds[1]):
                raise self.error(f"{where}.start", f"got {start!r}; allowed: a number within bounds {bounds}")
            for v in bounds:
                try:
                    with_overrides(pump, {key: float(v)})
                except ParameterError as err:
                    raise self.error(f"{where}.bounds", f"{v:g} is not a valid {key}: {err.detail}") from None
            out.append(Parameter(key, float(bounds[0]), float(bounds[1]), scale,
                                 float(start) if start is not None else None))
        return out

    def _targets(self, pump: Pump, scenarios: Mapping[str, Any]) -> list[Target]:
        raw = self.data["targets"]
        if not isinstance(raw, list) or not raw:
            raise self.error("targets", f"got {raw!r}; allowed: a non-empty list of targets "
                                        "{scenario: <name>, metric: <metric>, value: <number>, unit: <unit>}")
        targets: list[Target] = []
        for i, spec in enumerate(raw):
            targets.append(self._target(i, spec, pump, scenarios, targets))
        names = [t.name for t in targets]
        for t in targets:
            if names.count(t.name) > 1:
                raise self.error("targets", f"target name {t.name!r} is used twice; allowed: distinct names")
        for i, t in enumerate(targets):
            if t.ratio_to is not None:
                other = next((o for o in targets if o.name == t.ratio_to), None)
                if other is None or other is t or other.kind == "measured" or other.ratio_to is not None:
                    allowed = [o.name for o in targets if o.kind != "measured" and o.ratio_to is None and o is not t]
                    raise self.error(f"targets[{i}].ratio_to", f"got {t.ratio_to!r}; allowed: the name of another "
                                     "metric or series target without ratio_to (" + ", ".join(allowed) + ")"
                                     + did_you_mean(t.ratio_to, allowed))
        return targets

    def _target(self, i: int, spec: Any, pump: Pump, scenarios: Mapping[str, Any], before: list[Target]) -> Target:
        where = f"targets[{i}]"
        if not isinstance(spec, dict):
            raise self.error(where, f"got {spec!r}; allowed: a mapping with scenario, metric|series|measured, "
                                    "value, unit")
        for k in spec:
            if k not in TARGET_KEYS:
                raise self.error(f"{where}.{k}", "unknown key; allowed: " + ", ".join(TARGET_KEYS)
                                 + did_you_mean(k, TARGET_KEYS))
        scenario = spec.get("scenario")
        if scenario not in scenarios:
            raise self.error(f"{where}.scenario", f"got {scenario!r}; allowed: one of the scenarios ("
                             + ", ".join(scenarios) + ")" + did_you_mean(scenario, scenarios))
        steady = isinstance(scenarios[scenario]["profile"], SteadySpeeds)
        kinds = [k for k in ("metric", "series", "measured") if k in spec]
        if len(kinds) != 1:
            raise self.error(where, "give exactly one of metric: <runs.parquet metric>, series: <time-series "
                                    "column> (with at_rpm or at_s), measured: <CSV path>")
        kind = kinds[0]
        weight = spec.get("weight", 1.0)
        if not is_number(weight) or weight <= 0:
            raise self.error(f"{where}.weight", f"got {weight!r}; allowed: a number > 0")
        overrides = self._overrides(f"{where}.overrides", spec.get("overrides"), pump)
        ratio_to = spec.get("ratio_to")
        if ratio_to is not None and (kind == "measured" or not isinstance(ratio_to, str)):
            raise self.error(f"{where}.ratio_to", f"got {ratio_to!r}; allowed: the name of another metric or series "
                                                  "target (not with measured)")
        at_rpm = at_s = None
        measured = measured_path = None
        if kind == "measured":
            for k in ("value", "at_rpm", "at_s", "ratio_to"):
                if k in spec:
                    raise self.error(f"{where}.{k}", "not allowed with measured (the trace is the target)")
            if steady:
                raise self.error(f"{where}.scenario", f"{scenario!r} is a steady scenario; a measured trace needs a "
                                                      "time profile (ramp, steps, table)")
            measured_path, measured = self._measured(f"{where}.measured", spec["measured"])
            quantity = "gallery_pressure_pa"
        elif kind == "metric":
            quantity = spec["metric"]
            if quantity not in TARGET_METRICS:
                raise self.error(f"{where}.metric", f"got {quantity!r}; allowed: " + ", ".join(TARGET_METRICS)
                                 + did_you_mean(quantity, TARGET_METRICS))
            for k in ("at_rpm", "at_s"):
                if k in spec:
                    raise self.error(f"{where}.{k}", "only for series targets (a metric is one number per run)")
        else:
            quantity = spec["series"]
            if quantity not in TARGET_SERIES:
                raise self.error(f"{where}.series", f"got {quantity!r}; allowed: " + ", ".join(TARGET_SERIES)
                                 + did_you_mean(quantity, TARGET_SERIES))
            if steady:
                at_rpm = spec.get("at_rpm")
                speeds = scenarios[scenario]["profile"].speeds_rpm
                if "at_s" in spec or not is_number(at_rpm) or float(at_rpm) not in speeds:
                    raise self.error(f"{where}.at_rpm", f"got {at_rpm!r}; allowed for steady scenario {scenario!r}: "
                                                        "one of its speeds_rpm " + str(list(speeds)))
                at_rpm = float(at_rpm)
            else:
                at_s = spec.get("at_s")
                duration = scenarios[scenario]["profile"].duration_s
                if "at_rpm" in spec or not is_number(at_s) or not 0 <= at_s <= duration:
                    raise self.error(f"{where}.at_s", f"got {at_s!r}; allowed for time scenario {scenario!r}: "
                                                      f"a time in [0, {duration:g}] s")
                at_s = float(at_s)
        if kind == "measured":
            units = UNITS["_pa"]
            unit = spec.get("unit", "pu")
            value = math.nan
        else:
            suffix, units = _units_of(quantity) if ratio_to is None else ("ratio", UNITS["ratio"])
            unit = spec.get("unit")
            value = spec.get("value")
            if not is_number(value):
                raise self.error(f"{where}.value", f"got {value!r}; allowed: a finite number (in unit)")
        if unit not in units:
            raise self.error(f"{where}.unit", f"got {unit!r}; allowed for {quantity if ratio_to is None else 'a ratio'}: "
                                              + ", ".join(units) + did_you_mean(unit, units))
        factor = units[unit](pump) if callable(units[unit]) else units[unit]
        norm = spec.get("norm")
        if norm is None:
            norm = 1.0 if kind == "measured" and unit == "pu" else (abs(value) if kind != "measured" else None)
        if norm is None or not is_number(norm) or norm <= 0:
            raise self.error(f"{where}.norm", f"got {norm!r}; allowed: a number > 0 in {unit} (needed when the value "
                                              "is 0, or for a measured trace in a unit other than pu)")
        name = spec.get("name")
        if name is None:
            label = quantity if kind != "measured" else f"measured {Path(str(spec['measured'])).name}"
            variant = ", ".join(f"{k} {'x' if m == 'scale' else '='}{v:g}" for k, (m, v) in sorted(overrides.items()))
            name = f"{label} @ {scenario}" + (f" [{variant}]" if variant else "") + \
                (f" at {at_rpm:g} rpm" if at_rpm is not None else "") + (f" at {at_s:g} s" if at_s is not None else "")
        if not isinstance(name, str) or not name:
            raise self.error(f"{where}.name", f"got {name!r}; allowed: a non-empty string")
        return Target(name=name, scenario=scenario, kind=kind, quantity=quantity,
                      value=float(value) * factor, norm=float(norm) * factor, weight=float(weight), unit=unit,
                      value_in_unit=float(value), norm_in_unit=float(norm), overrides=overrides, at_rpm=at_rpm,
                      at_s=at_s, measured=measured, measured_path=measured_path, ratio_to=ratio_to)

    def _overrides(self, where: str, raw: Any, pump: Pump) -> dict[str, tuple[str, float]]:
        if raw is None:
            return {}
        if not isinstance(raw, dict):
            raise self.error(where, f"got {raw!r}; allowed: a mapping {{parameter.key: number | {{scale: factor}}}}")
        allowed = numeric_keys(pump)
        out = {}
        for key, spec in raw.items():
            if key not in allowed:
                raise self.error(f"{where}.{key}", "unknown parameter key; allowed: a numeric pump parameter"
                                 + did_you_mean(key, allowed))
            if isinstance(spec, dict) and list(spec) == ["scale"] and is_number(spec["scale"]) and spec["scale"] > 0:
                if get_value(pump, key) is None:
                    raise self.error(f"{where}.{key}.scale", f"the base value of {key} is null; give a value instead")
                out[key] = ("scale", float(spec["scale"]))
            elif is_number(spec):
                try:
                    with_overrides(pump, {key: float(spec)})
                except ParameterError as err:
                    raise self.error(f"{where}.{key}", f"{spec:g} is not a valid {key}: {err.detail}") from None
                out[key] = ("value", float(spec))
            else:
                raise self.error(f"{where}.{key}", f"got {spec!r}; allowed: a number (SI) or {{scale: factor > 0}}")
        return out

    def _measured(self, where: str, value: Any) -> tuple[Path, pd.DataFrame]:
        if not isinstance(value, str):
            raise self.error(where, f"got {value!r}; allowed: a CSV path with columns time_s and gallery_pressure_pa "
                                    "(or gallery_pressure_bar)")
        path = resolve_path(self.source, value)
        if not path.is_file():
            raise self.error(where, f"{value!r} -> {path} does not exist")
        try:
            frame = pd.read_csv(path, comment="#")
        except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as err:
            raise self.error(where, f"{path}: not a readable CSV: {err}") from None
        column = next((c for c in MEASURED_COLUMNS if c in frame.columns), None)
        if "time_s" not in frame.columns or column is None:
            raise self.error(where, f"{path}: needs columns time_s and one of {', '.join(MEASURED_COLUMNS)}; "
                                    f"has {list(frame.columns)}")
        out = pd.DataFrame({"time_s": pd.to_numeric(frame["time_s"], errors="coerce"),
                            "gallery_pressure_pa": pd.to_numeric(frame[column], errors="coerce")
                            * MEASURED_COLUMNS[column]})
        if out.isna().any().any() or len(out) < 2:
            raise self.error(where, f"{path}: time_s and {column} must be >= 2 rows of numbers")
        return path, out

    def _fit(self) -> dict[str, Any]:
        raw = self.data.get("fit", {}) or {}
        if not isinstance(raw, dict):
            raise self.error("fit", f"got {raw!r}; allowed: a mapping with " + ", ".join(FIT_KEYS))
        out = {}
        for key in raw:
            if key not in FIT_KEYS:
                raise self.error(f"fit.{key}", "unknown key; allowed: " + ", ".join(FIT_KEYS)
                                 + did_you_mean(key, FIT_KEYS))
        for key, (kind, default) in FIT_KEYS.items():
            value = raw.get(key, default)
            if kind is int and (isinstance(value, bool) or not isinstance(value, int) or value < (0 if key == "starts"
                                                                                               else 1)):
                raise self.error(f"fit.{key}", f"got {value!r}; allowed: an integer >= {0 if key == 'starts' else 1}")
            if kind is float and (not is_number(value) or not 0 < value < 1):
                raise self.error(f"fit.{key}", f"got {value!r}; allowed: a number in (0, 1)")
            if kind is bool and not isinstance(value, bool):
                raise self.error(f"fit.{key}", f"got {value!r}; allowed: true or false")
            out[key] = value
        if out["starts"] == 0 and not out["include_base"]:
            raise self.error("fit.starts", "0 starts and include_base false leave nothing to start from; "
                                           "allowed: starts >= 1 or include_base true")
        return out


    def _timeout(self) -> float | None:
        value = self.data.get("timeout_s")
        if value is not None and (not is_number(value) or value <= 0):
            raise self.error("timeout_s", f"got {value!r}; allowed: a number > 0 [s] or null")
        return None if value is None else float(value)


# ----------------------------------------------------------------------------- evaluation


class Evaluator:
    """Residuals of parameter vectors (unit cube); each batch of points is one set of runs.

    The runs of one scenario are the cases of a list-design study (the pump with the point's
    values and a target's overrides) resolved (:func:`pipeline.designs.resolve_cases`), planned
    and executed by the execution service (:mod:`pipeline.execution`, as ``vdop-doe run``) in
    ``root/runs/<scenario>/``.  A run id is the hash of the resolved pump and scenario, so a point
    asked for again (here, or by a later invocation) reuses its finished run.
    """

    def __init__(self, cal: Calibration, root: Path, *, jobs: int | None = None, backend: str | None = None,
                 progress: FitProgress | None = None):
        self.cal, self.root, self.progress = cal, root, progress
        self.best_cost = math.inf           # the least cost of any point evaluated
        self.jobs = cal.jobs if jobs is None else jobs
        self.backend = backend or ("inline" if self.jobs == 1 else "loky")
        self.cache: dict[tuple[float, ...], dict[str, float]] = {}
        self.exact: dict[tuple[float, ...], dict[str, float]] = {}     # points given as parameter values
        self.runs_executed = 0
        self.evaluations = 0
        self.variants: dict[str, dict[str, dict]] = {}          # scenario -> {variant name: overrides}
        for t in cal.targets:
            self.variants.setdefault(t.scenario, {})[t.variant] = t.overrides
        self.run_cases: dict[str, dict[str, Any]] = {s: {} for s in self.variants}   # label -> RunCase
        self.studies = {s: self._study(s) for s in self.variants}
        self.contexts = {s: study.hash_context() for s, study in self.studies.items()}
        self.layouts = {s: store.study_layout(root / "runs", s) for s in self.variants}

    def pump_values(self, u) -> dict[str, float]:
        exact = self.exact.get(tuple(u))
        return dict(exact) if exact is not None else {p.key: p.value(ui) for p, ui in zip(self.cal.parameters, u)}

    def point(self, values: Mapping[str, float]) -> tuple[float, ...]:
        """The unit-cube point of exactly these parameter values (e.g. rounded ones)."""
        u = tuple(p.unit(values[p.key]) for p in self.cal.parameters)
        self.exact[u] = {p.key: float(values[p.key]) for p in self.cal.parameters}
        return u

    def _case_values(self, values: Mapping[str, float], overrides: Mapping[str, tuple[str, float]]) -> dict[str, float]:
        out = dict(values)
        for key, (kind, v) in overrides.items():
            base = out.get(key, get_value(self.cal.pump, key))
            out[key] = float(base) * v if kind == "scale" else v
        return out

    @staticmethod
    def _label(values: Mapping[str, float]) -> str:
        return ", ".join(f"{k}={v!r}" for k, v in sorted(values.items()))

    def quantities(self, points: list[tuple[float, ...]]) -> list[dict[str, float]]:
        """Model value of every target (SI; NaN when undefined) at each point of the unit cube."""
        todo = [p for p in dict.fromkeys(points) if p not in self.cache]
        if todo:
            self._run(todo)
        return [self.cache[p] for p in points]

    def _run(self, points: list[tuple[float, ...]]) -> None:
        wanted: dict[str, dict[str, dict[str, float]]] = {s: {} for s in self.variants}   # scenario -> label -> values
        for p in points:
            values = self.pump_values(p)
            for scenario, variants in self.variants.items():
                for overrides in variants.values():
                    case = self._case_values(values, overrides)
                    wanted[scenario][self._label(case)] = case
        results: dict[tuple[str, str], tuple[dict, Path | None]] = {}
        for scenario, cases in wanted.items():
            results.update(self._run_scenario(scenario, cases))
        for p in points:
            values, out = self.pump_values(p), {}
            for t in self.cal.targets:
                record, read = results[(t.scenario, self._label(self._case_values(values, t.overrides)))]
                out[t.name] = _target_value(t, record, read)
            for t in self.cal.targets:
                if t.ratio_to is not None:
                    den = out[t.ratio_to]
                    out[t.name] = out[t.name] / den if np.isfinite(den) and den != 0 else math.nan
            self.cache[p] = out
            self.evaluations += 1
            self.best_cost = min(self.best_cost, 0.5 * float(np.sum(_residual_vector(self.cal.targets, out) ** 2)))
        if self.progress is not None:
            self.progress.update(self.evaluations, self.runs_executed, self.best_cost)

    def _study(self, scenario: str) -> Study:
        spec = self.cal.scenarios[scenario]
        return Study(
            name=scenario, source=self.cal.source, pump_path=self.cal.pump_path, pump=self.cal.pump,
            scenario={"profile": spec["raw"], "output_rate_hz": spec["output_rate_hz"]}, profile=spec["profile"],
            output_rate_hz=spec["output_rate_hz"], factors=[], design="list", design_options={"cases": []},
            seed=self.cal.seed, jobs=self.jobs, solver=self.cal.solver, solver_options=self.cal.solver_options,
            timeout_s=self.cal.timeout_s, measured_path=None, measured=None, rrd_per_run=False,
            description=f"calibration {self.cal.name}: runs of scenario {scenario}", raw={})

    def _run_scenario(self, scenario: str, cases: Mapping[str, Mapping[str, float]]):
        known = self.run_cases[scenario]
        new = [Case(len(known) + i, label, dict(values)) for i, (label, values) in enumerate(cases.items())
               if label not in known]
        for rc in resolve_cases(new, self.cal.pump, self.contexts[scenario]):
            known[rc.case.label] = rc
        batch = unique_cases([known[label] for label in cases])
        layout, study = self.layouts[scenario], self.studies[scenario]
        with store.study_lock(layout):
            layout.make_dirs()
            records = store.trusted_records(layout, [rc.run_id for rc in batch])
            tasks = execution.plan_tasks(study, batch, records, layout,
                                         owner_pid=os.getpid())     # workers exit when this process is gone
            if tasks:
                # a local Dask cluster's workers write into the folder themselves, as before
                ran = execution.run_tasks(tasks, self.jobs, self.backend, on_outcome=self._ran_one, layout=layout,
                                          workers_write=True)
                if ran.interrupted:     # Ctrl-C ends the fit (the runs stored so far are kept)
                    raise KeyboardInterrupt
                records = store.trusted_records(layout, [rc.run_id for rc in batch])
        out = {}
        for label in cases:
            rc = known[label]
            record = records.get(rc.run_id) or {"status": "missing", "metrics": {}}
            has_series = store.series_of(layout, record) is not None
            out[(scenario, label)] = ({**record, "run_id": rc.run_id},
                                      partial(store.read_series, layout, record) if has_series else None)
        return out

    def _ran_one(self, _: Any) -> None:
        self.runs_executed += 1
        if self.progress is not None:
            self.progress.update(self.evaluations, self.runs_executed, self.best_cost)

    def write_tables(self) -> None:
        """runs.parquet of every run this invocation used, per scenario (``vdop-doe show`` reads it)."""
        for scenario, known in self.run_cases.items():
            layout = self.layouts[scenario]
            cases = list(known.values())
            records = store.trusted_records(layout, [rc.run_id for rc in cases])
            table = execution.runs_table(self.studies[scenario], cases, records)
            with store.study_lock(layout):
                store.write_table(layout.runs_parquet, table)

    # -- residuals ----------------------------------------------------------------------------

    def residuals(self, u) -> np.ndarray:
        return self.residual_vectors([tuple(map(float, u))])[0]

    def residual_vectors(self, points: list[tuple[float, ...]]) -> list[np.ndarray]:
        return [_residual_vector(self.cal.targets, q) for q in self.quantities(points)]

    def jacobian(self, u, step: float) -> np.ndarray:
        """Forward differences in the unit cube (backward at the upper bound); one batch of runs."""
        u = tuple(map(float, u))
        shifted, steps = [], []
        for j in range(len(u)):
            h = step if u[j] + step <= 1.0 else -step
            v = list(u)
            v[j] = u[j] + h
            shifted.append(tuple(v))
            steps.append(h)
        r0, *rs = self.residual_vectors([u, *shifted])
        return np.column_stack([(r - r0) / h for r, h in zip(rs, steps)]) if rs else np.zeros((len(r0), 0))


def _target_value(t: Target, record: Mapping[str, Any], read_series: Callable[[list[str]], pd.DataFrame] | None):
    """The model's value of one target from a run's record and stored time series (SI; NaN if
    undefined); ``read_series(columns)`` reads the run's series."""
    if record.get("status") != "ok":
        return math.nan if t.kind != "measured" else None
    if t.kind == "metric":
        v = (record.get("metrics") or {}).get(t.quantity)
        return float(v) if v is not None and np.isfinite(v) else math.nan
    frame = read_series(["time_s", "engine_speed_rpm", t.quantity])
    if t.kind == "series":
        if t.at_rpm is not None:
            rows = frame[frame["engine_speed_rpm"] == t.at_rpm]
            return float(rows[t.quantity].iloc[0]) if len(rows) else math.nan
        return float(np.interp(t.at_s, frame["time_s"], frame[t.quantity]))
    model = np.interp(t.measured["time_s"], frame["time_s"], frame[t.quantity], left=np.nan, right=np.nan)
    return model - t.measured["gallery_pressure_pa"].to_numpy(float)     # errors per sample [Pa]


def _residual_vector(targets: list[Target], quantities: Mapping[str, Any]) -> np.ndarray:
    parts = []
    for t in targets:
        q = quantities[t.name]
        if t.kind == "measured":
            n = len(t.measured)
            if q is None:
                parts.append(np.full(n, math.sqrt(t.weight / n) * UNDEFINED_RESIDUAL))
            else:
                err = np.where(np.isfinite(q), np.asarray(q, dtype=float) / t.norm, UNDEFINED_RESIDUAL)
                parts.append(math.sqrt(t.weight / n) * err)
        else:
            r = (q - t.value) / t.norm if np.isfinite(q) else UNDEFINED_RESIDUAL
            parts.append(np.array([math.sqrt(t.weight) * r]))
    return np.concatenate(parts)


# ----------------------------------------------------------------------------------- fit


@dataclass
class FitResult:
    calibration: Calibration
    values: dict[str, float]                  # fitted parameter values (SI)
    unit_point: tuple[float, ...]
    cost: float                               # 0.5 sum r^2 at the optimum
    starts: pd.DataFrame                      # one row per start: start and end points, cost, status
    targets: pd.DataFrame                     # one row per target: value, model, residual
    parameters: pd.DataFrame                  # one row per parameter: value, bounds, bound hit
    singular_values: list[float]
    rank: int
    correlation: pd.DataFrame
    evaluations: int
    runs_executed: int
    wall_s: float
    pump: Pump
    notes: list[str] = field(default_factory=list)


def _start_points(cal: Calibration) -> list[tuple[str, tuple[float, ...]]]:
    """The pump file's values (or each parameter's start) if asked, then a seeded Latin hypercube."""
    out = []
    if cal.fit["include_base"]:
        u = []
        for p in cal.parameters:
            v = p.start if p.start is not None else get_value(cal.pump, p.key)
            u.append(min(max(p.unit(float(v)), 0.0), 1.0) if v is not None and (p.scale == "linear" or v > 0) else 0.5)
        out.append(("pump file", tuple(u)))
    if cal.fit["starts"]:
        from scipy.stats import qmc

        sample = qmc.LatinHypercube(d=len(cal.parameters), seed=cal.seed).random(cal.fit["starts"])
        out += [(f"lhs #{i}", tuple(map(float, row))) for i, row in enumerate(sample)]
    return out


def calibrate(cal: Calibration, root: Path, *, jobs: int | None = None, backend: str | None = None,
              progress: TextIO | None = None) -> FitResult:
    """Fit ``cal.parameters`` to ``cal.targets``; runs under ``root`` (``results/<name>/``).
    ``progress``: a stream for the evaluations, runs and best cost as the fit goes
    (:class:`pipeline.progress.FitProgress`), and the cold-cache note before the first runs."""
    t0 = time.perf_counter()
    meter = FitProgress(cal.name, progress) if progress is not None else None
    ev = Evaluator(cal, root, jobs=jobs, backend=backend, progress=meter)
    starts = _start_points(cal)
    note = compile_note(cal.solver) if meter else None
    if note:
        meter.note(note)
    try:
        ev.quantities([u for _, u in starts])          # every start's first evaluation in one batch
        try:
            result = _fit(cal, ev, starts, t0)
        finally:
            ev.write_tables()
        if meter:
            meter.update(ev.evaluations, ev.runs_executed, ev.best_cost, final=True)
        return result
    finally:
        if meter:
            meter.close()       # the terminal's bar ends whatever happened


def _fit(cal: Calibration, ev: Evaluator, starts, t0: float) -> FitResult:
    from scipy.optimize import least_squares

    tol, step = cal.fit["tolerance"], cal.fit["diff_step"]
    rows, best = [], None
    for label, u0 in starts:
        fit = least_squares(ev.residuals, np.array(u0), jac=lambda u: ev.jacobian(u, step), bounds=(0.0, 1.0),
                            method="trf", ftol=tol, xtol=tol, gtol=tol, max_nfev=cal.fit["max_evaluations"])
        u = tuple(map(float, np.clip(fit.x, 0.0, 1.0)))
        cost = 0.5 * float(np.sum(ev.residuals(u) ** 2))
        rows.append({"start": label, **{f"start {p.key}": p.value(a) for p, a in zip(cal.parameters, u0)},
                     **{p.key: p.value(a) for p, a in zip(cal.parameters, u)}, "cost": cost,
                     "evaluations": int(fit.nfev), "status": int(fit.status), "message": str(fit.message),
                     "flat_start": bool(fit.nfev <= 1 and not np.any(fit.grad))})
        if best is None or cost < best[0]:
            best = (cost, u)
    cost, u = best
    # the optimum rounded to ROUND_DIGITS significant digits (far below any target's resolution),
    # so the pump file reads well; everything below is evaluated at exactly these values
    values = {k: float(f"{v:.{ROUND_DIGITS}g}") for k, v in ev.pump_values(u).items()}
    u = ev.point(values)
    cost = 0.5 * float(np.sum(ev.residuals(u) ** 2))
    q = ev.quantities([u])[0]
    r = ev.residuals(u)
    targets = _target_table(cal, q, r)
    jac = ev.jacobian(u, step)
    rel = jac / np.array([p.dlnp_du(a) for p, a in zip(cal.parameters, u)])   # d r / d ln p
    sv, rank, corr = _identifiability(rel, cal.fit["identifiability_tolerance"])
    params = pd.DataFrame([{
        "parameter": p.key, "value": values[p.key], "lo": p.lo, "hi": p.hi, "scale": p.scale,
        "pump_file_value": get_value(cal.pump, p.key),
        "bound_hit": "lower" if a <= BOUND_MARGIN else ("upper" if a >= 1 - BOUND_MARGIN else ""),
    } for p, a in zip(cal.parameters, u)])
    notes = []
    stuck = [row["start"] for row in rows if row["flat_start"]]
    if stuck:
        notes.append(f"{len(stuck)} of {len(starts)} start(s) ({', '.join(stuck)}) began where no residual moves with "
                     "the parameters (targets undefined or at a stop, e.g. no regulation) and stopped there; "
                     "narrow the bounds or add starts")
    if rank < len(cal.parameters):
        notes.append(f"the Jacobian has rank {rank} < {len(cal.parameters)} parameters: not every fitted parameter "
                     "is locally identifiable from these targets")
    for row in params.itertuples():
        if row.bound_hit:
            notes.append(f"{row.parameter} is at its {row.bound_hit} bound")
    pump = with_overrides(cal.pump, values)
    return FitResult(cal, values, u, cost, pd.DataFrame(rows), targets, params, sv, rank,
                     pd.DataFrame(corr, index=[p.key for p in cal.parameters], columns=[p.key for p in cal.parameters]),
                     ev.evaluations, ev.runs_executed, time.perf_counter() - t0, pump, notes)


def _identifiability(rel: np.ndarray, tolerance: float) -> tuple[list[float], int, np.ndarray]:
    """Singular values and numerical rank of J (relative to the largest), and the correlation matrix."""
    n = rel.shape[1]
    sv = np.linalg.svd(rel, compute_uv=False) if rel.size else np.zeros(0)
    rank = int(np.sum(sv > tolerance * sv[0])) if len(sv) and sv[0] > 0 else 0
    cov = np.linalg.pinv(rel.T @ rel)
    d = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(d, d)
    corr[~np.isfinite(corr)] = np.nan
    return [float(s) for s in sv] + [0.0] * (n - len(sv)), rank, corr


def _target_table(cal: Calibration, q: Mapping[str, Any], r: np.ndarray) -> pd.DataFrame:
    rows, i = [], 0
    for t in cal.targets:
        factor = t.value / t.value_in_unit if t.kind != "measured" and t.value_in_unit else None
        if t.kind == "measured":
            n = len(t.measured)
            res = r[i:i + n]
            i += n
            err = q[t.name]
            rmse = float(np.sqrt(np.nanmean(np.asarray(err) ** 2))) if err is not None else math.nan
            pu = t.norm / t.norm_in_unit
            rows.append({"target": t.name, "scenario": t.scenario, "variant": t.variant, "kind": t.kind,
                         "quantity": "rmse " + t.quantity, "unit": t.unit, "value": 0.0, "model": rmse / pu,
                         "weight": t.weight, "residual": float(np.sqrt(np.sum(res ** 2))),
                         "defined": err is not None})
            continue
        res = float(r[i])
        i += 1
        model = q[t.name]
        scale = factor if factor else (t.norm / t.norm_in_unit)
        rows.append({"target": t.name, "scenario": t.scenario, "variant": t.variant, "kind": t.kind,
                     "quantity": t.quantity if t.ratio_to is None else f"{t.quantity} / {t.ratio_to}",
                     "unit": t.unit, "value": t.value_in_unit, "model": model / scale if np.isfinite(model) else math.nan,
                     "weight": t.weight, "residual": res, "defined": bool(np.isfinite(model))})
    return pd.DataFrame(rows)


# ------------------------------------------------------------------------------- outputs


def _format_number(value: float) -> str:
    text = repr(float(value))
    return text if ("e" in text or "." in text) else text + ".0"


def write_fitted_pump(base_path: Path, values: Mapping[str, float], destination: Path, header: str) -> Path:
    """The base pump file with the fitted values put in place (layout and comments kept), under ``header``.

    Each ``name: number`` of a fitted key is replaced inside its section; the result is loaded
    back and must equal the base pump with the fitted values, else the file is written out in
    full from the fitted pump instead (no comments).
    """
    text = base_path.read_text(encoding="utf-8")
    lines = [ln for ln in text.splitlines(keepends=True)]
    while lines and lines[0].startswith("#"):       # an earlier header is replaced, not stacked
        lines.pop(0)
    body = "".join(lines)
    expected = with_overrides(load_pump(base_path), values)
    for key, value in values.items():
        section, name = key.split(".")
        start = re.search(rf"(?m)^{re.escape(section)}\s*:", body)
        if start is None:
            body = None
            break
        nxt = re.search(r"(?m)^[A-Za-z_]", body[start.end():])
        end = start.end() + nxt.start() if nxt else len(body)
        span = body[start.end():end]
        new_span, n = re.subn(rf"(?<![\w.]){re.escape(name)}(\s*:\s*)([-+0-9.eE]+|null)", lambda m: f"{name}{m.group(1)}"
                              f"{_format_number(value)}", span, count=1)
        if n != 1:
            body = None
            break
        body = body[:start.end()] + new_span + body[end:]
    header_text = "".join(f"# {ln}\n" if ln else "#\n" for ln in header.splitlines())
    if body is not None:
        try:
            check = pump_from_dict(_yaml_load(body))
        except (ParameterError, yaml.YAMLError):
            check = None
        if check is None or to_dict(check) != to_dict(expected):
            body = None
    if body is None:
        body = _dump_pump(expected)
    destination.parent.mkdir(parents=True, exist_ok=True)
    store.atomic_write(destination, lambda tmp: tmp.write_text(header_text + body, encoding="utf-8"))
    return destination


def _yaml_load(text: str):
    from model.params import _SafeFloatLoader
    return yaml.load(text, Loader=_SafeFloatLoader)  # noqa: S506 - safe loader subclass


def _dump_pump(pump: Pump) -> str:
    data = to_dict(pump)
    out = [f"name: {data.pop('name')}\n", f"description: {json.dumps(data.pop('description'))}\n"]
    for section, values in data.items():
        items = ", ".join(f"{k}: {_yaml_scalar(v)}" for k, v in values.items())
        out.append(f"{section}: {{{items}}}\n")
    return "".join(out)


def _yaml_scalar(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return _format_number(v)
    if isinstance(v, list):
        return "[" + ", ".join(_yaml_scalar(x) for x in v) + "]"
    return str(v)


def _fmt(v: Any) -> str:
    if isinstance(v, (float, np.floating)):
        return "nan" if not np.isfinite(v) else f"{v:.6g}"
    return str(v)


def _md_table(frame: pd.DataFrame) -> str:
    cols = list(frame.columns)
    lines = ["| " + " | ".join(map(str, cols)) + " |", "|" + "---|" * len(cols)]
    for row in frame.itertuples(index=False):
        lines.append("| " + " | ".join(_fmt(v) for v in row) + " |")
    return "\n".join(lines)


def write_outputs(result: FitResult, root: Path, pump_destination: Path | None = None) -> dict[str, Path]:
    """fitted_pump.yaml, fit_report.md, fit.json and fit_targets.parquet under ``root``."""
    cal = result.calibration
    root.mkdir(parents=True, exist_ok=True)
    stamp = datetime.now(timezone.utc).isoformat(timespec="seconds")
    try:
        shown = cal.source.relative_to(Path.cwd())
    except ValueError:
        shown = cal.source
    flag = ""
    if pump_destination is not None:
        try:
            flag = f" --write-pump {Path(pump_destination).resolve().relative_to(Path.cwd())}"
        except ValueError:
            flag = f" --write-pump {pump_destination}"
    header = (f"Generated by `vdop-doe calibrate {shown}{flag}` ({stamp}; do not edit the fitted values by hand).\n"
              f"Base pump file: {cal.pump_path.name}; fitted by bounded least squares (scipy least_squares, trf)\n"
              f"to {len(cal.targets)} target(s), {cal.solver} solver, best of {len(result.starts)} start(s):\n"
              + "".join(f"  {k} = {_format_number(v)}\n" for k, v in result.values.items())
              + f"cost 0.5*sum(r^2) = {result.cost:.3g}; report: results/{cal.name}/fit_report.md\n"
              f"Every other value is the base file's.")
    paths = {"pump": write_fitted_pump(cal.pump_path, result.values, root / "fitted_pump.yaml", header)}
    if pump_destination is not None:
        paths["pump_copy"] = write_fitted_pump(cal.pump_path, result.values, pump_destination, header)
    store.write_table(root / "fit_targets.parquet", result.targets)
    payload = {
        "calibration": str(cal.source), "pump": str(cal.pump_path), "name": cal.name, "created": stamp,
        "solver": cal.solver, "seed": cal.seed, "fit_options": cal.fit,
        "parameters": result.parameters.to_dict(orient="records"),
        "targets": result.targets.to_dict(orient="records"),
        "starts": result.starts.to_dict(orient="records"),
        "cost": result.cost, "singular_values": result.singular_values, "rank": result.rank,
        "correlation": {k: {c: (None if not np.isfinite(v) else float(v)) for c, v in row.items()}
                        for k, row in result.correlation.to_dict(orient="index").items()},
        "evaluations": result.evaluations, "runs_executed": result.runs_executed, "wall_s": result.wall_s,
        "notes": result.notes,
    }
    text = json.dumps(_clean(payload), indent=1, allow_nan=False)
    store.atomic_write(root / "fit.json", lambda tmp: tmp.write_text(text, encoding="utf-8"))
    paths["json"] = root / "fit.json"
    paths["report"] = root / "fit_report.md"
    store.atomic_write(paths["report"], lambda tmp: tmp.write_text(report_markdown(result), encoding="utf-8"))
    return paths


def _clean(o: Any) -> Any:
    if isinstance(o, dict):
        return {str(k): _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, (np.floating, float)):
        return float(o) if np.isfinite(o) else None
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.bool_,)):
        return bool(o)
    return o


def report_markdown(result: FitResult) -> str:
    cal = result.calibration
    lines = [f"# Calibration `{cal.name}`", "", cal.description, "",
             f"Pump file `{cal.pump_path.name}`, solver `{cal.solver}`, {len(result.starts)} start(s), "
             f"{result.evaluations} parameter point(s) evaluated, {result.runs_executed} run(s) executed now "
             f"({result.wall_s:.1f} s). Cost 0.5 sum r^2 = {result.cost:.4g}.", "",
             "## Parameters", "", _md_table(result.parameters), "",
             "## Targets", "",
             "Residual: sqrt(weight) x (model - value) / norm; for a measured trace, sqrt(weight) x RMSE / norm.", "",
             _md_table(result.targets.drop(columns=["kind"])), "",
             "## Starts", "", _md_table(result.starts.drop(columns=["message"])), "",
             "## Local identifiability at the optimum", "",
             "Jacobian of the residuals with respect to ln(parameter) (forward differences): singular values "
             + ", ".join(f"{s:.4g}" for s in result.singular_values)
             + f"; numerical rank {result.rank} of {len(cal.parameters)} (singular values above "
             f"{cal.fit['identifiability_tolerance']:g} x the largest).", "",
             "Parameter correlation matrix (from (J^T J)^+):", "",
             _md_table(result.correlation.reset_index().rename(columns={"index": "parameter"})), ""]
    if result.notes:
        lines += ["## Notes", ""] + [f"- {n}" for n in result.notes] + [""]
    return "\n".join(lines)
