"""Study files (YAML) -> :class:`Study`, validated as a whole before any run.

A study names a pump file, a scenario, factors, a design, a seed and execution options::

    name: springs
    pump: pumps/reference.yaml          # relative to this file's folder
    scenario:
      profile: {kind: ramp, start_rpm: 0, end_rpm: 3000, duration_s: 50}
      output_rate_hz: 10
    factors:
      spool.spring_rate: {scale: [0.5, 1, 1.5, 2]}   # or values: [...], or range: [lo, hi]
    design: one_at_a_time               # or {name: latin_hypercube, samples: 200}
    seed: 1
    jobs: 2

Every problem raises one :class:`StudyError` naming the file, the key and what is allowed.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping

import pandas as pd
import yaml

from model.params import ParameterError, Pump, did_you_mean, get_value, load_pump, load_yaml, numeric_keys, to_dict, \
    with_overrides
from model.profiles import ProfileError, profile_from_dict

from . import designs
from .designs import Case, DesignError, Factor, RunCase

if TYPE_CHECKING:
    from model.scenario import Scenario

__all__ = ["StudyError", "Study", "load_study", "read_study_yaml", "check_runs", "parse_overrides", "resolve_path",
           "is_number", "ScalarChecks", "STUDY_KEYS", "SAFE_NAME", "MEASURED_COLUMNS"]

STUDY_KEYS = ("name", "description", "pump", "scenario", "factors", "design", "seed", "jobs", "solver",
              "solver_options", "timeout_s", "measured", "rrd_per_run")
_REQUIRED = ("name", "pump", "scenario", "design")
SCENARIO_KEYS = ("profile", "output_rate_hz", "oil_temperature_c")
FACTOR_KINDS = ("scale", "values", "range", "scale_range")
SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,99}$")
_PROFILE_KEY = re.compile(r"^(profile\.[A-Za-z_]+(?:\[\d+\])?): (.*)$", re.S)
DEFAULT_SOLVER = "reference"
MEASURED_COLUMNS = {"gallery_pressure_pa": 1.0, "gallery_pressure_bar": 1.0e5}   # -> Pa
# bounds checked before anything is built (raised with --max-runs / --max-samples):
MAX_RUNS = 100_000            # design rows: each becomes a pump, a run id and a row in memory
MAX_SAMPLES = 2_000_000       # output samples per run (~20 float columns: ~320 MB in a worker)
SOLVER_METHODS = ("Radau", "BDF", "LSODA", "RK45", "RK23", "DOP853")   # scipy solve_ivp (reference solver)


class StudyError(ValueError):
    """A study file is invalid: one line naming the file, the key and what is allowed."""

    def __init__(self, source: str | Path, key: str, message: str):
        self.source, self.key, self.detail = str(source), key, message
        super().__init__(f"{source}: {key}: {message}")


@dataclass(frozen=True)
class Study:
    """A validated study; paths are absolute, levels absolute values of the parameters."""

    name: str
    source: Path
    pump_path: Path
    pump: Pump
    scenario: dict[str, Any]              # as in the file: {"profile": {...}, "output_rate_hz": ...}
    profile: Any
    output_rate_hz: float
    factors: list[Factor]
    design: str
    design_options: dict[str, Any]
    seed: int
    jobs: int
    solver: str
    solver_options: dict[str, Any]
    timeout_s: float | None
    measured_path: Path | None
    measured: pd.DataFrame | None
    rrd_per_run: bool | None
    description: str = ""
    raw: dict[str, Any] = field(default_factory=dict)
    size: int = 0                         # design rows (duplicates included), known before expanding
    oil_temperature_c: float | None = None  # scenario.oil_temperature_c: a constant oil temperature [degC]

    def simulation_scenario(self) -> "Scenario":
        """The model's scenario of every run: profile, output rate, oil temperature."""
        from model.scenario import Scenario

        return Scenario(self.profile, self.output_rate_hz, self.oil_temperature_c)

    def cases(self) -> list[Case]:
        """Design rows in design order (duplicates kept, e.g. for SALib analysis); expanded once
        per study (loading checks the size, the run would expand again)."""
        memo = self.__dict__.get("_cases")
        if memo is None:
            memo = designs.expand(self.design, self.design_options, self.factors, self.seed)
            object.__setattr__(self, "_cases", memo)
        return list(memo)

    def __getstate__(self) -> dict[str, Any]:
        """Pickled without the expanded rows (a worker that gets the study expands it if it needs them)."""
        return {k: v for k, v in self.__dict__.items() if k != "_cases"}

    def hash_context(self) -> dict[str, Any]:
        """Everything besides the pump that a run's result depends on."""
        profile = dict(self.scenario["profile"])
        if profile.get("kind") == "table" and "path" in profile:
            path = resolve_path(self.source, profile.pop("path"))
            profile["file_sha256"] = designs.file_digest(path)   # content, not location, matters
        scenario = {"profile": profile, "output_rate_hz": self.output_rate_hz}
        if self.oil_temperature_c is not None:   # absent when not given: the run ids from before stay
            scenario["oil_temperature_c"] = self.oil_temperature_c
        return {
            "scenario": scenario,
            "solver": self.solver,
            "solver_options": self.hashed_solver_options(),
            "measured_sha256": designs.file_digest(self.measured_path) if self.measured_path else None,
        }

    def solver_options_used(self) -> dict[str, Any]:
        """Every option the runs integrate with: the study's ``solver_options`` over the solver's
        own defaults (:func:`model.scenario.options_for`), JSON-safe (an infinite value as
        ``"inf"``; the per-run wall-time limit is ``timeout_s``, not here)."""
        from model.scenario import options_for

        used = options_for(self.solver, self.solver_options).__dict__
        return {k: ("inf" if isinstance(v, float) and math.isinf(v) else v) for k, v in used.items()
                if k != "wall_time_limit_s"}

    def hashed_solver_options(self) -> dict[str, Any]:
        """The solver options as a run's id digests them: ``{}`` when the study gives none (the
        solver's defaults; the ids stay those of before), else :meth:`solver_options_used`, so
        that the same given options with other defaults under them make other runs."""
        return self.solver_options_used() if self.solver_options else {}

    def run_cases(self) -> list[RunCase]:
        """Every design row resolved (pump, run id), in design order; duplicates share a run id."""
        return designs.resolve_cases(self.cases(), self.pump, self.hash_context())

    def resolved(self) -> dict[str, Any]:
        """The resolved study (absolute paths and levels), for the manifest."""
        out = {
            "name": self.name, "description": self.description, "source": str(self.source),
            "pump": str(self.pump_path), "pump_parameters": to_dict(self.pump),
            "scenario": self.scenario, "design": {"name": self.design, **self.design_options},
            "factors": {f.key: {"kind": f.kind, "base": f.base, "levels": list(f.levels),
                                "scales": list(f.scales) if f.scales is not None else None,
                                "range": list(f.bounds) if f.bounds else None} for f in self.factors},
            "seed": self.seed, "jobs": self.jobs, "solver": self.solver,
            "solver_options": self.solver_options, "timeout_s": self.timeout_s,
            "measured": str(self.measured_path) if self.measured_path else None,
        }
        if designs.DESIGNS[self.design].factor_kind == "range":
            out["salib_problem"] = designs.salib_problem(self.factors)
        return out


# ----------------------------------------------------------------------------- overrides


def parse_overrides(items: list[str], source: str = "--set") -> dict[str, Any]:
    """``["scenario.output_rate_hz=5", "name=quick"]`` -> dict; values read as YAML (safely)."""
    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise StudyError(source, item, "expected KEY=VALUE, e.g. scenario.output_rate_hz=5")
        try:
            out[key.strip()] = yaml.load(text, Loader=_loader())  # noqa: S506 - safe loader subclass
        except yaml.YAMLError as err:
            raise StudyError(source, key, f"value {text!r} is not valid YAML: {_yaml_problem(err)}") from None
    return out


def _loader():
    from model.params import _SafeFloatLoader   # the same safe loader as load_yaml
    return _SafeFloatLoader


def _apply_override(data: dict[str, Any], dotted: str, value: Any) -> None:
    """Set a dotted key; a segment may itself hold dots (``factors.spool.spring_rate.scale``)."""
    parts, node, path = dotted.split("."), data, []
    while parts:
        for n in range(len(parts), 0, -1):
            key = ".".join(parts[:n])
            if key in node:
                break
        else:   # a new key; under factors it is a dotted parameter key (section.name)
            n = min(2, len(parts)) if path == ["factors"] else 1
            key = ".".join(parts[:n])
        parts, path = parts[n:], path + [key]
        if not parts:
            node[key] = value
            return
        child = node.get(key)
        if not isinstance(child, dict):
            child = node[key] = {}
        node = child


# ------------------------------------------------------------------------------- loading


def _yaml_problem(err: yaml.YAMLError) -> str:
    from model.params import yaml_problem   # problem and line, never the file's text
    return yaml_problem(err)


def resolve_path(source: Path, relative: str | Path) -> Path:
    """``relative`` (``~`` expanded) against the folder of the file ``source``, absolute."""
    path = Path(relative).expanduser()
    return (path if path.is_absolute() else source.parent / path).resolve()


def is_number(value: Any) -> bool:
    """A finite int or float, not a bool (YAML's numbers)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def read_study_yaml(source: Path, what: str = "study") -> Any:
    """The YAML of a study (or calibration) file, loaded safely and strictly; :class:`StudyError` if not."""
    if not source.is_file():
        raise StudyError(source, "<file>", f"no such {what} file")
    try:
        return load_yaml(source)
    except yaml.YAMLError as err:
        raise StudyError(source, "<yaml>", f"malformed YAML: {_yaml_problem(err)}") from None
    except (OSError, UnicodeDecodeError) as err:
        raise StudyError(source, "<file>", f"cannot read: {err}") from None


def load_study(path: str | Path, overrides: Mapping[str, Any] | None = None, *, expand: bool = True,
               max_runs: int = MAX_RUNS, max_samples: int = MAX_SAMPLES) -> Study:
    """Read and validate a whole study file; raises :class:`StudyError` on the first problem.

    ``expand`` False skips the last check, that the design expands to at least one run (it
    imports SciPy's samplers and builds every case); call :func:`check_runs` later.  The design
    size (at most ``max_runs`` rows) and each run's output samples (at most ``max_samples``) are
    computed and bounded before any case is built.
    """
    source = Path(path)
    data = read_study_yaml(source)
    if not isinstance(data, dict):
        raise StudyError(source, "<top level>", f"expected a mapping of study keys ({', '.join(_REQUIRED)}, ...), "
                                                f"got {type(data).__name__}")
    for key, value in (overrides or {}).items():
        _apply_override(data, key, value)
    return _Loader(source.resolve(), data, max_runs=max_runs, max_samples=max_samples).study(expand=expand)


def check_runs(study: Study) -> None:
    """The design check that ``load_study(..., expand=False)`` skipped."""
    _Loader(study.source, study.raw).check_runs(study)


class ScalarChecks:
    """The checks every file kind shares (top-level keys, name, pump file, jobs, solver, integers),
    for a loader with ``source``, ``data`` and ``error(key, message)`` (the study loader here, the
    calibration loader)."""

    default_solver = DEFAULT_SOLVER
    file_kind = "study"

    def _check_keys(self, allowed, required) -> None:
        for key in self.data:
            if key not in allowed:
                raise self.error(str(key), f"unknown {self.file_kind} key; allowed: " + ", ".join(allowed)
                                 + did_you_mean(key, allowed))
        for key in required:
            if key not in self.data:
                raise self.error(key, "missing (required keys: " + ", ".join(required) + ")")

    def _name(self) -> str:
        name = self.data["name"]
        if not isinstance(name, str) or not SAFE_NAME.match(name):
            raise self.error("name", f"got {name!r}; allowed: one folder name of letters, digits, '_', '-', '.' "
                                     "(starting with a letter or digit, no '/'), used as results/<name>")
        return name

    def _solver_options(self) -> dict[str, Any]:
        """``solver_options``: known names, each within its range, ``method`` one the solver has."""
        value = self.data.get("solver_options", {}) or {}
        if not isinstance(value, dict):
            raise self.error("solver_options", f"got {value!r}; allowed: a mapping of solver options")
        allowed = _solver_option_names()
        solver = self.data.get("solver", self.default_solver)
        for key, v in value.items():
            if key not in allowed:
                raise self.error(f"solver_options.{key}", "unknown option; allowed: " + ", ".join(allowed)
                                 + " (the per-run wall-time limit is timeout_s)" + did_you_mean(key, allowed))
            if key == "method":
                methods = SOLVER_METHODS if solver == "reference" else ("Radau",)   # fast: always Radau IIA(5)
                if v not in methods:
                    raise self.error("solver_options.method", f"got {v!r}; allowed for solver {solver}: "
                                     + ", ".join(methods) + did_you_mean(str(v), methods))
                continue
            lo, integer, what = _SOLVER_OPTION_RANGES.get(key, (None, False, "a finite number"))
            ok = is_number(v) and (not integer or designs.as_integer(v) is not None) and (lo is None or v >= lo) \
                and not (key in ("rtol", "atol_pu", "max_step_s") and v <= 0) and not (key == "rtol" and v >= 1)
            if not ok:
                raise self.error(f"solver_options.{key}", f"got {v!r}; allowed: {what}")
        # an integral float (max_events: 1e3) as the int it is: the same options, the same run ids
        return {k: designs.as_integer(v) if k in _SOLVER_OPTION_RANGES and _SOLVER_OPTION_RANGES[k][1] else v
                for k, v in value.items()}

    def _pump(self) -> tuple[Path, Pump]:
        value = self.data["pump"]
        if not isinstance(value, str) or not value:
            raise self.error("pump", f"got {value!r}; allowed: a pump file path relative to "
                                     f"{self.source.parent} (e.g. pumps/reference.yaml)")
        path = resolve_path(self.source, value)
        if not path.is_file():
            raise self.error("pump", f"{value!r} -> {path} does not exist (paths are relative to the "
                                     f"{self.file_kind} file's folder)")
        try:
            return path, load_pump(path)
        except ParameterError as err:
            raise self.error("pump", str(err)) from None

    def _int(self, key: str, default: int, lo: int) -> int:
        value = designs.as_integer(self.data.get(key, default))   # 1e3 is 1000 (YAML reads it as a float)
        if value is None or value < lo:
            raise self.error(key, f"got {self.data.get(key, default)!r}; allowed: an integer >= {lo}")
        return value

    def _jobs(self) -> int:
        value = designs.as_integer(self.data.get("jobs", 1))
        if value is None or not (value >= 1 or value == -1):
            raise self.error("jobs", f"got {self.data.get('jobs', 1)!r}; allowed: an integer >= 1, or -1 for all cores")
        return value

    def _solver(self) -> str:
        value = self.data.get("solver", self.default_solver)
        known = _known_solvers()
        if not isinstance(value, str) or (known and value not in known):
            allowed = ", ".join(known) if known else "a solver name such as 'reference'"
            raise self.error("solver", f"got {value!r}; allowed: {allowed}" + did_you_mean(value, known or ()))
        return value


class _Loader(ScalarChecks):
    """Validates one study mapping section by section."""

    def __init__(self, source: Path, data: dict[str, Any], max_runs: int = MAX_RUNS, max_samples: int = MAX_SAMPLES):
        self.source, self.data = source, data
        self.max_runs, self.max_samples = max_runs, max_samples

    def error(self, key: str, message: str) -> StudyError:
        return StudyError(self.source, key, message)

    def study(self, expand: bool = True) -> Study:
        self._check_keys(STUDY_KEYS, _REQUIRED)
        name = self._name()
        pump_path, pump = self._pump()
        profile, output_rate_hz, scenario = self._scenario()
        self._profile = profile
        design, raw_options = self._design_spec()
        factors = self._factors(pump)
        oil_temperature = self._oil_temperature(scenario, profile, pump, factors)
        if designs.DESIGNS.get(design) is not None and designs.DESIGNS[design].factor_kind == "none":
            raw_options = self._cases_option(design, raw_options, pump)
        try:
            options = designs.check_design(design, raw_options, factors)
        except DesignError as err:
            raise self.error(err.key, err.detail) from None
        size = designs.design_size(design, options, factors)
        if size > self.max_runs:
            raise self.error("design", f"{design} expands to {size:,} runs; allowed: at most {self.max_runs:,} "
                                       "(raise the limit with --max-runs N)")
        measured_path, measured = self._measured()
        study = Study(
            name=name, source=self.source, pump_path=pump_path, pump=pump, scenario=scenario,
            profile=profile, output_rate_hz=output_rate_hz, factors=factors, design=design,
            design_options=options, seed=self._int("seed", 0, lo=0), jobs=self._jobs(),
            solver=self._solver(), solver_options=self._solver_options(), timeout_s=self._timeout(),
            measured_path=measured_path, measured=measured, rrd_per_run=self._optional_bool("rrd_per_run"),
            description=str(self.data.get("description", "")), raw=self.data, size=size,
            oil_temperature_c=oil_temperature,
        )
        if expand:
            self.check_runs(study)
        return study

    # -- sections ---------------------------------------------------------------------------

    def _scenario(self):
        scenario = self.data["scenario"]
        if not isinstance(scenario, dict):
            raise self.error("scenario", f"got {scenario!r}; allowed: a mapping with {', '.join(SCENARIO_KEYS)}")
        for key in scenario:
            if key not in SCENARIO_KEYS:
                raise self.error(f"scenario.{key}", "unknown key; allowed: " + ", ".join(SCENARIO_KEYS)
                                 + did_you_mean(key, SCENARIO_KEYS))
        if "profile" not in scenario:
            raise self.error("scenario.profile", "missing; e.g. {kind: ramp, start_rpm: 0, end_rpm: 3000, duration_s: 50}")
        try:
            profile = profile_from_dict(scenario["profile"], base_dir=self.source.parent)
        except ProfileError as err:
            named = _PROFILE_KEY.match(str(err))    # "profile.end_rpm: got ..." names its key
            if named:
                raise self.error(f"scenario.{named[1]}", named[2]) from None
            raise self.error("scenario", str(err)) from None
        rate = scenario.get("output_rate_hz", 10.0)
        if not is_number(rate) or rate <= 0:
            raise self.error("scenario.output_rate_hz", f"got {rate!r}; allowed: a number > 0 [Hz]")
        duration = getattr(profile, "duration_s", None)
        if duration is not None and math.floor(duration * rate) + 1 > self.max_samples:
            raise self.error("scenario.output_rate_hz",
                             f"{rate:g} Hz over the profile's {duration:g} s makes {math.floor(duration * rate) + 1:.3g} "
                             f"output samples per run; allowed: duration_s x output_rate_hz <= {self.max_samples:,} "
                             "(lower either, or raise the limit with --max-samples N)")
        out = {"profile": dict(scenario["profile"]), "output_rate_hz": float(rate)}
        if "oil_temperature_c" in scenario:
            out["oil_temperature_c"] = scenario["oil_temperature_c"]
        return profile, float(rate), out

    def _oil_temperature(self, scenario: dict, profile, pump: Pump, factors: list) -> float | None:
        """scenario.oil_temperature_c (checked), and what a temperature of the scenario needs."""
        value = scenario.get("oil_temperature_c")
        varies = getattr(profile, "temperatures_c", None) is not None
        if value is None and not varies:
            return None
        where = "scenario.oil_temperature_c" if value is not None else "scenario.profile"
        what = "a constant oil temperature" if value is not None else "a profile with oil temperatures"
        if value is not None:
            if not is_number(value) or not -40.0 <= value <= 200.0:
                raise self.error(where, f"got {value!r}; allowed: a number in -40 .. 200 [degC]")
            if varies:
                raise self.error(where, "given together with a profile with oil temperatures; allowed: one of the two")
        if not pump.oil.follows_temperature:
            raise self.error(where, f"{what} needs a pump whose oil is given by temperature; allowed: a pump "
                                    "with oil.temperature_c and oil.density_15c (e.g. pumps/reference_walther.yaml)")
        if any(f.key == "oil.temperature_c" for f in factors):
            raise self.error(where, f"{what} and the factor oil.temperature_c; allowed: one of the two")
        return None if value is None else float(value)

    def _design_spec(self) -> tuple[str, dict[str, Any]]:
        spec = self.data["design"]
        if isinstance(spec, str):
            return spec, {}
        if isinstance(spec, dict) and isinstance(spec.get("name"), str):
            return spec["name"], {k: v for k, v in spec.items() if k != "name"}
        raise self.error("design", f"got {spec!r}; allowed: a design name ({', '.join(designs.DESIGNS)}) "
                                   "or a mapping {name: <design>, <option>: <value>}")

    def _factors(self, pump: Pump) -> list[Factor]:
        raw = self.data.get("factors", {})
        if raw is None:
            raw = {}
        if not isinstance(raw, dict):
            raise self.error("factors", f"got {raw!r}; allowed: a mapping {{parameter.key: {{scale|values|range: [...]}}}}")
        allowed = numeric_keys(pump)
        return [self._factor(str(key), spec, pump, allowed) for key, spec in raw.items()]

    def _factor(self, key: str, spec: Any, pump: Pump, allowed: list[str]) -> Factor:
        where = f"factors.{key}"
        if key not in allowed:
            raise self.error(where, "unknown parameter key; allowed: a numeric pump parameter such as "
                                    "spool.spring_rate" + did_you_mean(key, allowed))
        if not isinstance(spec, dict) or len([k for k in spec if k in FACTOR_KINDS]) != 1 or len(spec) != 1:
            raise self.error(where, f"got {spec!r}; allowed: exactly one of scale: [multipliers], "
                                    "values: [numbers], range: [lo, hi], scale_range: [lo, hi] (multipliers)")
        kind, levels = next(iter(spec.items()))
        if not isinstance(levels, list) or not levels:
            raise self.error(f"{where}.{kind}", f"got {levels!r}; allowed: a non-empty list of numbers")
        for i, v in enumerate(levels):
            if not is_number(v):
                raise self.error(f"{where}.{kind}[{i}]", f"got {v!r}; allowed: a finite number")
        if len(set(levels)) != len(levels):
            raise self.error(f"{where}.{kind}", f"got {levels!r}; allowed: distinct levels")
        base = get_value(pump, key)
        if base is None and kind in ("scale", "scale_range"):
            raise self.error(f"{where}.{kind}", f"the base value of {key} is null; give "
                                                f"'{'values' if kind == 'scale' else 'range'}' instead")
        if kind == "scale_range" and not base > 0:
            raise self.error(f"{where}.scale_range", f"the base value of {key} is {base:g}; multipliers of it "
                                                     "need a base > 0; give 'range' instead")
        if kind == "scale":
            absolute = [float(s) * base for s in levels]
        elif kind == "values":
            absolute = [float(v) for v in levels]
        else:   # range, or scale_range: the same bounds as multiples of the base value
            if len(levels) != 2 or not levels[0] < levels[1]:
                raise self.error(f"{where}.{kind}", f"got {levels!r}; allowed: [lo, hi] with lo < hi")
            absolute = [float(v) * (base if kind == "scale_range" else 1.0) for v in levels]
        for v in absolute:
            try:
                with_overrides(pump, {key: v})
            except ParameterError as err:
                raise self.error(f"{where}.{kind}", f"level {v:g} is not a valid {key}: {err.detail}") from None
        base_value = float(base) if base is not None else math.nan
        if kind in ("range", "scale_range"):
            return Factor(key, base_value, bounds=(absolute[0], absolute[1]))
        return Factor(key, base_value, levels=tuple(absolute),
                      scales=tuple(float(s) for s in levels) if kind == "scale" else None)

    def _cases_option(self, design: str, options: dict[str, Any], pump: Pump) -> dict[str, Any]:
        """``list``/``csv`` designs: read the cases and check their parameter keys."""
        if design == "csv":
            if "cases" in options:
                raise self.error("design.cases", "the csv design reads its cases from path: <file.csv>; "
                                                 "use design: list for inline cases")
            if not isinstance(options.get("path"), str):
                raise self.error("design.path", "missing; the csv design needs path: <file.csv> "
                                                "(columns: parameter keys, optional label)")
            path = resolve_path(self.source, options["path"])
            if not path.is_file():
                raise self.error("design.path", f"{options['path']!r} -> {path} does not exist")
            options = {**options, "path": str(path), "cases": self._csv_cases(path, numeric_keys(pump))}
        rows = options.get("cases")
        allowed = numeric_keys(pump)
        for i, row in enumerate(rows if isinstance(rows, list) else []):
            for key in row if isinstance(row, dict) else ():
                if key != "label" and key not in allowed:
                    raise self.error(f"design.cases[{i}].{key}", "unknown parameter key; allowed: a numeric "
                                     "pump parameter or 'label'" + did_you_mean(key, allowed))
        return options

    def _csv_cases(self, path: Path, allowed: list[str]) -> list[dict[str, Any]]:
        """The rows of a csv design, each cell checked: a row with more or fewer cells than the
        header is refused (pandas would shift its columns or fill NaN silently), and an error
        names the file's line and column.  Lines starting with '#' and blank lines are skipped."""
        import csv

        try:
            with open(path, encoding="utf-8", newline="") as fh:
                lines = [(n, row) for n, row in enumerate(csv.reader(fh), start=1)
                         if row and not row[0].lstrip().startswith("#") and any(c.strip() for c in row)]
        except (OSError, UnicodeDecodeError, csv.Error) as err:
            raise self.error("design.path", f"{path}: not a readable CSV: {err}") from None
        if not lines:
            raise self.error("design.path", f"{path}: empty; allowed: a header of parameter keys, then one row a case")
        header_line, header = lines[0]
        header = [h.strip() for h in header]
        for j, key in enumerate(header):
            if key != "label" and key not in allowed:
                raise self.error("design.path", f"{path} line {header_line}, column {j + 1}: {key!r} is not a "
                                 "numeric pump parameter or 'label'" + did_you_mean(key, allowed))
        if len(set(header)) != len(header):
            raise self.error("design.path", f"{path} line {header_line}: a column name repeats; allowed: each once")
        cases = []
        for n, row in lines[1:]:
            if len(row) != len(header):
                raise self.error("design.path", f"{path} line {n}: {len(row)} cell(s), the header has {len(header)}; "
                                 "allowed: one cell per column in every row")
            case: dict[str, Any] = {}
            for key, cell in zip(header, row):
                if key == "label":
                    case[key] = cell.strip()
                    continue
                try:
                    value = float(cell)
                except ValueError:
                    value = math.nan
                if not math.isfinite(value):
                    raise self.error("design.path", f"{path} line {n}, column {key}: got {cell.strip()!r}; "
                                     "allowed: a finite number")
                case[key] = value
            cases.append(case)
        return cases

    def _measured(self) -> tuple[Path | None, pd.DataFrame | None]:
        value = self.data.get("measured")
        if value is None:
            return None, None
        if not isinstance(value, str):
            raise self.error("measured", f"got {value!r}; allowed: a CSV path with columns time_s and "
                                         "gallery_pressure_pa (or gallery_pressure_bar)")
        path = resolve_path(self.source, value)
        if not path.is_file():
            raise self.error("measured", f"{value!r} -> {path} does not exist")
        try:
            frame = pd.read_csv(path, comment="#")
        except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as err:
            raise self.error("measured", f"{path}: not a readable CSV: {err}") from None
        column = next((c for c in MEASURED_COLUMNS if c in frame.columns), None)
        if "time_s" not in frame.columns or column is None:
            raise self.error("measured", f"{path}: needs columns time_s and one of {', '.join(MEASURED_COLUMNS)}; "
                                         f"has {list(frame.columns)}")
        out = pd.DataFrame({"time_s": pd.to_numeric(frame["time_s"], errors="coerce"),
                            "gallery_pressure_pa": pd.to_numeric(frame[column], errors="coerce")
                            * MEASURED_COLUMNS[column]})
        if out.isna().any().any() or len(out) < 2:
            raise self.error("measured", f"{path}: time_s and {column} must be >= 2 rows of numbers")
        duration = getattr(self._profile, "duration_s", None)
        if duration is None:
            raise self.error("measured", "a steady study has no time axis to compare a trace with; allowed: a ramp, "
                                         "steps or table profile")
        lo, hi = float(out["time_s"].min()), float(out["time_s"].max())
        if lo < 0.0 or hi > duration:        # the error metrics would be NaN there, silently
            raise self.error("measured", f"{path}: time_s spans {lo:g} .. {hi:g} s, outside the simulated "
                                         f"0 .. {duration:g} s; allowed: times within the profile")
        return path, out

    # -- scalars: ScalarChecks ---------------------------------------------------------------

    def _timeout(self) -> float | None:
        value = self.data.get("timeout_s")
        if value is None:
            return None
        if not is_number(value) or value <= 0:
            raise self.error("timeout_s", f"got {value!r}; allowed: a number > 0 [s] (per-run wall-time limit) or null")
        return float(value)

    def _optional_bool(self, key: str) -> bool | None:
        value = self.data.get(key)
        if value is not None and not isinstance(value, bool):
            raise self.error(key, f"got {value!r}; allowed: true, false or null")
        return value

    def check_runs(self, study: Study) -> None:
        try:
            n = len(study.cases())
        except (ValueError, ArithmeticError) as err:   # e.g. SALib rejecting an option combination
            raise self.error("design", f"cannot expand {study.design!r}: {err}") from None
        if n == 0:
            raise self.error("design", "expands to no runs")


_SOLVER_OPTION_RANGES = {    # option: (lower bound, integer, what is allowed)
    "rtol": (None, False, "a number with 0 < rtol < 1"),
    "atol_pu": (None, False, "a number > 0 [per unit of stroke]"),
    "max_step_s": (None, False, "a number > 0 [s]"),
    "max_events": (1, True, "an integer >= 1"),
    "max_zero_length_restarts": (0, True, "an integer >= 0"),
}


def _solver_option_names() -> tuple[str, ...]:
    import dataclasses

    from model.integration import SolverOptions
    return tuple(f.name for f in dataclasses.fields(SolverOptions) if f.name != "wall_time_limit_s")


def _known_solvers() -> tuple[str, ...]:
    """Solver names the model registers, if it exposes a registry (else any name is passed on)."""
    try:
        from model import scenario
    except ImportError:
        return ()
    registry = getattr(scenario, "SOLVER_NAMES", None)
    return tuple(registry) if registry else ()
