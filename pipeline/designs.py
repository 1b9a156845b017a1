"""DOE designs: a registry of plain callables from factors to cases, and stable run ids.

A design gets the study's :class:`Factor` list, its options and the seed and returns
:class:`Case` rows of absolute parameter values.  Level designs (``one_at_a_time``,
``full_factorial``) need factors with levels (``scale`` or ``values``); sampled designs need
``range`` factors and are reproducible from the seed; ``list``/``csv`` take their cases as given.
:func:`resolve_cases` turns cases into :class:`RunCase` with the resolved pump and a run id that
hashes everything the result depends on, so a study can resume.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from model import MODEL_VERSION
from model.params import ParameterError, Pump, did_you_mean, to_dict, with_overrides

__all__ = ["DesignError", "Factor", "Case", "RunCase", "Design", "DESIGNS", "check_design",
           "design_size", "expand", "resolve_cases", "run_id_for", "salib_problem"]


class DesignError(ValueError):
    """A design does not fit its factors or options; ``key`` names the study key."""

    def __init__(self, key: str, message: str):
        self.key, self.detail = key, message
        super().__init__(f"{key}: {message}")


@dataclass(frozen=True)
class Factor:
    """One varied parameter: absolute ``levels`` (level designs) or ``bounds`` (sampled designs).

    ``scales`` keeps the multipliers when the levels were given as ``scale``, for labels.
    """

    key: str
    base: float
    levels: tuple[float, ...] = ()
    scales: tuple[float, ...] | None = None
    bounds: tuple[float, float] | None = None

    @property
    def kind(self) -> str:
        return "range" if self.bounds is not None else ("scale" if self.scales is not None else "values")

    def level_label(self, i: int) -> str:
        if self.scales is not None:
            return f"{self.key} x{self.scales[i]:g}"
        return f"{self.key}={self.levels[i]:g}"


@dataclass(frozen=True)
class Case:
    """One row of a design: absolute values of the factors, a readable label, design tags."""

    index: int
    label: str
    values: dict[str, float]
    tags: dict[str, Any] = field(default_factory=dict)
    colour_key: float = 0.5


@dataclass(frozen=True)
class RunCase:
    """A case with its resolved pump (None when the combination is invalid) and run id."""

    case: Case
    run_id: str
    pump: Pump | None
    invalid: str | None = None


@dataclass(frozen=True)
class Design:
    """A design callable plus what it needs: factor kind, options (name -> (type, default))."""

    build: Callable[[list[Factor], dict[str, Any], int], list[Case]]
    factor_kind: str            # "levels", "range" or "none"
    options: dict[str, tuple[type, Any]]
    min_factors: int = 0
    check: Callable[[list[Factor], dict[str, Any]], None] | None = None


# ------------------------------------------------------------------------------- level designs


def _one_at_a_time(factors: list[Factor], options: dict, seed: int) -> list[Case]:
    """Base run plus each factor at each of its levels, the others at base (thesis §3.4)."""
    base = {f.key: f.base for f in factors}
    # tags: the varied factor, its level as a multiplier of the base (scale factors; NaN for
    # values) and as an absolute value (NaN for the base run, which varies nothing)
    cases = [Case(0, "base", dict(base), {"varied": "", "level_scale": 1.0, "level_value": math.nan}, 0.5)]
    for f in factors:
        ordered = sorted(range(len(f.levels)), key=lambda i: f.levels[i])
        for rank, i in enumerate(ordered):
            if f.levels[i] == f.base:
                continue  # the base level is the base run
            scale = float(f.scales[i]) if f.scales is not None else math.nan
            colour = rank / (len(ordered) - 1) if len(ordered) > 1 else 0.5
            cases.append(Case(len(cases), f.level_label(i), {**base, f.key: f.levels[i]},
                              {"varied": f.key, "level_scale": scale, "level_value": float(f.levels[i])}, colour))
    return cases


def _full_factorial(factors: list[Factor], options: dict, seed: int) -> list[Case]:
    """Every combination of levels (product of the level counts), first factor slowest."""
    combos = list(itertools.product(*[range(len(f.levels)) for f in factors]))
    cases = []
    for n, combo in enumerate(combos):
        values = {f.key: f.levels[i] for f, i in zip(factors, combo)}
        label = ", ".join(f.level_label(i) for f, i in zip(factors, combo)) or "base"
        cases.append(Case(n, label, values, {}, n / (len(combos) - 1) if len(combos) > 1 else 0.5))
    return cases


# ----------------------------------------------------------------------------- sampled designs


def _scaled_cases(name: str, unit: np.ndarray, factors: list[Factor]) -> list[Case]:
    lo = np.array([f.bounds[0] for f in factors])
    hi = np.array([f.bounds[1] for f in factors])
    sample = lo + np.asarray(unit, dtype=float) * (hi - lo)
    return _sample_cases(name, sample, factors)


def _sample_cases(name: str, sample: np.ndarray, factors: list[Factor]) -> list[Case]:
    width = len(str(len(sample) - 1))
    n = len(sample)
    return [Case(i, f"{name} #{i:0{width}d}", {f.key: float(v) for f, v in zip(factors, row)}, {},
                 i / (n - 1) if n > 1 else 0.5)
            for i, row in enumerate(sample)]


def latin_hypercube(d: int, n: int, scramble: bool, seed: int) -> np.ndarray:
    """An n x d Latin hypercube on [0, 1)^d: one sample in each of the n strata of every axis.

    The samples of ``scipy.stats.qmc.LatinHypercube(d, scramble=scramble, rng=seed).random(n)``
    (strength 1, no optimization; SciPy 1.17), drawn here with numpy alone: importing
    ``scipy.stats`` is most of a study's start.  The generator is SciPy's: PCG64 on the
    first child of ``SeedSequence(seed)`` (the engine spawns one from the generator it is given).
    Each axis is a random permutation of the strata 1..n (one ``Generator.shuffle`` per axis, in
    axis order), less a uniform offset in the stratum (``scramble``) or its centre; the uniforms
    are drawn first, as SciPy draws them.  A study's cases therefore no longer depend on the SciPy
    release installed; tests/unit/test_designs.py checks them against SciPy's samples.
    """
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed).spawn(1)[0]))
    offsets = rng.uniform(size=(n, d)) if scramble else 0.5
    perms = np.tile(np.arange(1, n + 1), (d, 1))
    for i in range(d):
        rng.shuffle(perms[i, :])
    return (perms.T - offsets) / n


def _qmc(engine_name: str, power_of_two: bool = False):
    def build(factors: list[Factor], options: dict, seed: int) -> list[Case]:
        d, n = len(factors), options["samples"]
        if engine_name == "latin_hypercube":
            return _scaled_cases(engine_name, latin_hypercube(d, n, options["scramble"], seed), factors)
        from scipy.stats import qmc   # a slow import: only for the designs that need it

        if engine_name == "sobol":
            engine = qmc.Sobol(d, scramble=options["scramble"], rng=seed)
        else:
            engine = qmc.Halton(d, scramble=options["scramble"], rng=seed)
        unit = engine.random_base2(int(math.log2(n))) if power_of_two else engine.random(n)
        return _scaled_cases(engine_name, unit, factors)
    return build


def _check_power_of_two(factors: list[Factor], options: dict) -> None:
    n = options["samples"]
    if n & (n - 1):
        lo, hi = 2 ** int(math.log2(n)), 2 ** (int(math.log2(n)) + 1)
        raise DesignError("design.samples", f"got {n}; allowed: a power of 2 for this design "
                                            f"(e.g. {lo} or {hi}), so the sequence stays balanced")


def salib_problem(factors: list[Factor]) -> dict[str, Any]:
    """The SALib problem dict of a sampled design (stored in the manifest for analysis)."""
    return {"num_vars": len(factors), "names": [f.key for f in factors],
            "bounds": [list(f.bounds) for f in factors]}


def _morris(factors: list[Factor], options: dict, seed: int) -> list[Case]:
    """Morris trajectories (SALib); (k + 1) * trajectories runs, rows kept in SALib order."""
    from SALib.sample import morris

    sample = morris.sample(salib_problem(factors), options["trajectories"],
                           num_levels=options["num_levels"], seed=seed)
    return _sample_cases("morris", sample, factors)


def _saltelli(factors: list[Factor], options: dict, seed: int) -> list[Case]:
    """Saltelli's scheme for Sobol indices (SALib ``sobol.sample``); N (2k + 2) runs."""
    from SALib.sample import sobol

    sample = sobol.sample(salib_problem(factors), options["samples"],
                          calc_second_order=options["second_order"], seed=seed)
    return _sample_cases("saltelli", sample, factors)


def _check_morris(factors: list[Factor], options: dict) -> None:
    if options["num_levels"] < 2 or options["num_levels"] % 2:
        raise DesignError("design.num_levels", f"got {options['num_levels']}; allowed: an even integer >= 2")


# --------------------------------------------------------------------------- cases as given


def _listed(factors: list[Factor], options: dict, seed: int) -> list[Case]:
    rows = options["cases"]
    cases = []
    for i, row in enumerate(rows):
        label = str(row.get("label", f"case {i}"))
        values = {k: float(v) for k, v in row.items() if k != "label"}
        cases.append(Case(i, label, values, {}, i / (len(rows) - 1) if len(rows) > 1 else 0.5))
    return cases


def _check_listed(factors: list[Factor], options: dict) -> None:
    rows = options["cases"]
    if not rows:
        raise DesignError("design.cases", "empty; allowed: a non-empty list of {parameter.key: number}")
    for i, row in enumerate(rows):
        if not isinstance(row, Mapping):
            raise DesignError(f"design.cases[{i}]", f"got {row!r}; allowed: a mapping {{parameter.key: number}}")
        for k, v in row.items():
            if k == "label":
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise DesignError(f"design.cases[{i}].{k}", f"got {v!r}; allowed: a finite number")


DESIGNS: dict[str, Design] = {
    "one_at_a_time": Design(_one_at_a_time, "levels", {}),
    "full_factorial": Design(_full_factorial, "levels", {}),
    "latin_hypercube": Design(_qmc("latin_hypercube"), "range",
                              {"samples": (int, None), "scramble": (bool, True)}, 1),
    "sobol": Design(_qmc("sobol", power_of_two=True), "range",
                    {"samples": (int, None), "scramble": (bool, True)}, 1, _check_power_of_two),
    "halton": Design(_qmc("halton"), "range", {"samples": (int, None), "scramble": (bool, True)}, 1),
    "morris": Design(_morris, "range", {"trajectories": (int, None), "num_levels": (int, 4)}, 1, _check_morris),
    "saltelli": Design(_saltelli, "range", {"samples": (int, None), "second_order": (bool, True)}, 1,
                       _check_power_of_two),
    "list": Design(_listed, "none", {"cases": (list, None)}, 0, _check_listed),
    "csv": Design(_listed, "none", {"path": (str, None), "cases": (list, None)}, 0, _check_listed),
    # csv: the study loader reads ``path`` into ``cases``
}


def as_integer(value: Any) -> int | None:
    """``value`` as an int when it is one -- an int, or a float with an integral value (YAML reads
    ``samples: 1e3`` as 1000.0) -- else None (true/false are not integers)."""
    if isinstance(value, bool):
        return None
    if isinstance(value, int):
        return value
    if isinstance(value, float) and math.isfinite(value) and value.is_integer():
        return int(value)
    return None


def check_design(name: str, raw_options: Mapping[str, Any], factors: list[Factor]) -> dict[str, Any]:
    """Validate a design against its factors; return its options with defaults filled in."""
    if name not in DESIGNS:
        raise DesignError("design", f"got {name!r}; allowed: {', '.join(DESIGNS)}" + did_you_mean(name, DESIGNS))
    design = DESIGNS[name]
    options: dict[str, Any] = {}
    for key in raw_options:
        if key not in design.options:
            allowed = ", ".join(design.options) or "no options"
            raise DesignError(f"design.{key}", f"unknown option for {name!r}; allowed: {allowed}"
                              + did_you_mean(key, design.options))
    for key, (kind, default) in design.options.items():
        value = raw_options.get(key, default)
        if value is None:
            raise DesignError(f"design.{key}", f"missing; {name!r} needs {key} ({kind.__name__})")
        if kind is int:
            if as_integer(value) is None or as_integer(value) < 1:
                raise DesignError(f"design.{key}", f"got {value!r}; allowed: an integer >= 1")
            value = as_integer(value)
        if kind is bool and not isinstance(value, bool):
            raise DesignError(f"design.{key}", f"got {value!r}; allowed: true or false")
        if kind in (list, str) and not isinstance(value, kind):
            raise DesignError(f"design.{key}", f"got {value!r}; allowed: a {kind.__name__}")
        options[key] = value
    _check_factor_fit(name, design, factors)
    if design.check is not None:
        design.check(factors, options)
    return options


def _check_factor_fit(name: str, design: Design, factors: list[Factor]) -> None:
    if design.factor_kind == "none":
        if factors:
            raise DesignError("factors", f"design {name!r} takes its factors from its cases; remove 'factors'")
        return
    for f in factors:
        if design.factor_kind == "levels" and f.kind == "range":
            raise DesignError(f"factors.{f.key}", f"design {name!r} needs levels: give 'scale' or 'values', "
                                                  "not 'range' (range is for sampled designs)")
        if design.factor_kind == "range" and f.kind != "range":
            raise DesignError(f"factors.{f.key}", f"design {name!r} samples each factor from 'range: [lo, hi]'; "
                                                  f"got '{f.kind}'")
    if len(factors) < design.min_factors:
        raise DesignError("factors", f"design {name!r} needs at least {design.min_factors} factor(s)")


def design_size(name: str, options: Mapping[str, Any], factors: list[Factor]) -> int:
    """Rows of a (checked) design, computed without building any case (so that a design too
    large for memory is refused up front).  Exact: the same counts the builders produce."""
    k = len(factors)
    if name == "one_at_a_time":
        return 1 + sum(1 for f in factors for v in f.levels if v != f.base)
    if name == "full_factorial":
        return math.prod(len(f.levels) for f in factors)
    if name in ("latin_hypercube", "sobol", "halton"):
        return int(options["samples"])
    if name == "morris":
        return (k + 1) * int(options["trajectories"])
    if name == "saltelli":
        return int(options["samples"]) * (2 * k + 2 if options["second_order"] else k + 2)
    return len(options["cases"])      # list, csv


def expand(name: str, options: Mapping[str, Any], factors: list[Factor], seed: int) -> list[Case]:
    """All cases of a (checked) design, in design order."""
    return DESIGNS[name].build(factors, dict(options), seed)


# --------------------------------------------------------------------------------- run ids


def _canonical(value: Any) -> Any:
    """Numbers as floats, tuples as lists, so 3000 and 3000.0 hash the same."""
    kind = type(value)      # the plain types first: every run id walks a whole pump
    if kind is float or kind is str or kind is bool or value is None:
        return value
    if kind is int:
        return float(value)
    if kind is dict:
        return {str(k): _canonical(v) for k, v in value.items()}
    if kind is list or kind is tuple:
        return [_canonical(v) for v in value]
    if isinstance(value, bool) or isinstance(value, str):
        return value
    if isinstance(value, (int, float, np.integer, np.floating)):
        return float(value)
    if isinstance(value, Mapping):
        return {str(k): _canonical(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_canonical(v) for v in value]
    raise TypeError(f"cannot hash {type(value).__name__} into a run id")


def run_id_for(inputs: Mapping[str, Any]) -> str:
    """Stable 16-hex-digit id of the resolved inputs of a run and the model version."""
    return _digest(_json(_canonical({**inputs, "model_version": MODEL_VERSION})))


def _json(value: Any) -> str:
    """The canonical JSON text a run id digests (keys sorted, no spaces, no NaN)."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)


def _digest(payload: str) -> str:
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


def _pump_params(pump: Pump) -> dict[str, Any]:
    params = to_dict(pump)
    params.pop("name", None)
    params.pop("description", None)   # names and prose do not change the physics
    return params


def resolve_cases(cases: list[Case], base_pump: Pump, context: Mapping[str, Any]) -> list[RunCase]:
    """Apply each case to the base pump and hash it with ``context`` (scenario, solver, ...).

    A combination the parameter checks reject (e.g. rotor + e_max >= ring radius from sampled
    values) becomes an invalid case, run later as a failed row with the checker's message.
    """
    if "pump" in context:
        raise ValueError("a run's context cannot have a 'pump' key")
    shared = _canonical({**context, "model_version": MODEL_VERSION})   # run_id_for's payload but the pump
    resolved = []
    for case in cases:
        try:
            pump = with_overrides(base_pump, case.values)
        except ParameterError as err:
            inputs = {"pump": _pump_params(base_pump), "overrides": case.values, **context}
            resolved.append(RunCase(case, run_id_for(inputs), None, str(err)))
            continue
        payload = {**shared, "pump": _canonical(_pump_params(pump))}
        resolved.append(RunCase(case, _digest(_json(payload)), pump))
    return resolved


def file_digest(path: str | Path) -> str:
    """sha256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()
