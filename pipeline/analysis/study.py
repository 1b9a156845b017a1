"""Sensitivity analysis of a finished study: the method follows the design.

Reads only what the study stored (``manifest.json``, ``design.parquet`` in design order,
``runs.parquet``, ``timeseries/``) and writes, next to them:

* ``sensitivity.parquet``: tidy, one row per (metric, factor[, factor_2][, level], index);
* ``convergence.parquet``: the indices on growing prefixes of the design (sampled designs);
* ``sensitivity_timeseries.parquet`` and ``sensitivity.rrd``: indices of the gallery pressure,
  eccentricity and valve opening at every output time (Saltelli and Morris designs).

(or into ``AnalysisOptions.out``: a study folder is only read, so a read-only one can be analysed).

Nothing undefined is fed to an estimator: a study with unfinished runs is refused; one with failed
runs too, unless ``drop_failed``: then given samples lose those runs, a Saltelli design each base
sample's whole block (A, AB_i, BA_i, B) that holds one, a Morris design each trajectory that holds
one -- at most ``max_drop`` of the design's runs -- and the estimators see the rest as a smaller
design of the same kind.  Failures are not random (they cluster where the pump leaves its working
range), so such indices describe the region of the design that ran; the notes say where the
dropped runs lie.  A metric undefined in some runs is reported as not analysable (or, for given
samples with ``drop_undefined``, analysed on the runs where it is defined), and ``oscillating`` is
analysed as a 0/1 outcome, i.e. as the probability of oscillation.
"""
from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pandas as pd

from model.params import did_you_mean

from .. import store
from . import estimators as est

__all__ = ["AnalysisError", "AnalysisOptions", "Analysis", "Dropped", "analyze_study", "METHODS", "SIGNALS",
           "INDEX_COLUMNS", "default_metrics", "writable_folder"]

SIGNALS = ("gallery_pressure_pa", "eccentricity_pu", "valve_opening_pu")
INDEX_COLUMNS = ["metric", "factor", "factor_2", "method", "index", "level", "scale", "value",
                 "conf_low", "conf_high", "n_runs", "n_dropped"]
TIME_COLUMNS = ["time_s", "signal", "factor", "index", "value", "conf_low", "conf_high"]
# run-table columns that describe the run, not the pump
BOOKKEEPING = ("solver_steps", "solver_nfev", "wall_time_s")
PREFIX_FRACTIONS = (1 / 8, 1 / 4, 1 / 2, 1)


class AnalysisError(ValueError):
    """The study cannot be analysed as asked (one line, naming the folder and what to do)."""


@dataclass(frozen=True)
class AnalysisOptions:
    metrics: tuple[str, ...] | None = None   # None: every metric of the run table
    resamples: int = 100
    conf_level: float = 0.95
    seed: int | None = None                  # None: the study's seed
    width: float = 0.1                       # CI width the convergence verdict asks for
    drop_undefined: bool = False
    time_resolved: bool = True
    drop_failed: bool = False                # analyse the design without its failed runs' rows
    max_drop: float = 0.1                    # ... refused when more than this share of runs would go
    out: Path | None = None                  # where the files go (None: the study folder)


@dataclass
class Dropped:
    """What ``drop_failed`` left out of the design."""

    failed: list[str]            # the failed runs' ids
    n_runs: int                  # distinct runs dropped: the failed ones and the rest of their blocks
    n_design_runs: int           # distinct runs of the whole design
    unit: str                    # what was dropped whole: "runs", "base samples", "trajectories", ...
    units: list[int]             # which (0-based: design rows, base samples, trajectories)
    n_units: int                 # of how many
    where: str                   # the failed runs' factor values against the design's ranges
    statuses: str                # "2 timeout, 1 failed"

    def note(self) -> str:
        share = self.n_runs / self.n_design_runs
        if self.unit == "runs":
            what = f"design rows {_listed(self.units)} (0-based, in design.parquet's order)"
        else:
            what = (f"{len(self.units)} of {self.n_units} {self.unit} ({_listed(self.units)}; 0-based), "
                    f"{self.n_runs} runs in all")
        return (f"--drop-failed: {len(self.failed)} of {self.n_design_runs} runs failed ({self.statuses}); "
                f"dropped {what}, {share:.1%} of the runs; the failed runs lie at {self.where}. Failures are "
                "not random: the indices describe the region of the design that ran, not the whole design")


def _listed(items: list[int], most: int = 10) -> str:
    shown = ", ".join(str(i) for i in items[:most])
    return shown + (f" and {len(items) - most} more" if len(items) > most else "")


@dataclass
class Analysis:
    """What :func:`analyze_study` computed and wrote."""

    folder: Path
    design: str
    method: str
    n_runs: int
    indices: pd.DataFrame
    convergence: pd.DataFrame | None = None
    timeseries: pd.DataFrame | None = None
    not_analysable: dict[str, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    verdict: str | None = None
    files: list[Path] = field(default_factory=list)
    factor_kinds: dict[str, str] = field(default_factory=dict)   # factor -> "scale", "values" or "range"
    dropped: Dropped | None = None


@dataclass
class _Inputs:
    """The study as the estimators see it: design rows, outputs per row, factors."""

    layout: store.StudyLayout
    manifest: dict[str, Any]
    design: str
    options: dict[str, Any]
    factors: list[str]
    x: np.ndarray                 # (n_rows, k) factor values in design order
    run_ids: np.ndarray           # (n_rows,) run id of each design row
    runs: pd.DataFrame            # runs.parquet indexed by run_id
    base: dict[str, float]        # base values of the factors
    out: Path | None = None       # where the analysis writes (the study folder unless told)
    n_design_runs: int = 0        # distinct runs of the whole design, before any was dropped
    dropped: Dropped | None = None  # what --drop-failed left out


# ------------------------------------------------------------------------------ reading


def _read(folder: Path, opts: AnalysisOptions | None = None) -> _Inputs:
    try:
        layout = store.layout_of(folder)
    except store.PathError as err:
        raise AnalysisError(str(err)) from None
    manifest = store.read_manifest(layout)
    for path in (layout.runs_parquet, layout.design_parquet):
        if manifest is None or not path.is_file():
            raise AnalysisError(f"{folder}: not a finished study folder (no manifest.json, runs.parquet or "
                                "design.parquet); run the study first: vdop-doe run STUDY.yaml")
    study = manifest["study"]
    design = study["design"]["name"]
    options = {k: v for k, v in study["design"].items() if k != "name"}
    design_table = store.read_table(layout.design_parquet)      # a corrupt file: CorruptFileError (exit 3)
    runs = store.read_table(layout.runs_parquet).set_index("run_id", drop=False)
    factors = list(study.get("factors") or {})
    if not factors:   # list / csv designs: the factors are the columns the cases set
        factors = [c for c in design_table.columns if c not in ("case_index", "run_id", "label")]
    x = design_table[factors].to_numpy(dtype=np.float64) if factors else np.empty((len(design_table), 0))
    base = {k: float(v["base"]) for k, v in (study.get("factors") or {}).items()}
    run_ids = design_table["run_id"].to_numpy(dtype=object)
    inputs = _Inputs(layout, manifest, design, options, factors, x, run_ids, runs, base,
                     n_design_runs=len(pd.unique(run_ids)))
    return _check_complete(inputs, folder, opts or AnalysisOptions())


def _check_complete(inputs: _Inputs, folder: Path, opts: AnalysisOptions) -> _Inputs:
    """Refuse unfinished runs, and failed ones unless ``opts.drop_failed`` (then the design
    without them): an estimator never sees a hole in its design."""
    source = inputs.manifest["study"].get("source", "STUDY.yaml")
    wanted = pd.unique(inputs.run_ids)
    missing = [r for r in wanted if r not in inputs.runs.index]
    if missing:
        raise AnalysisError(f"{folder}: {len(missing)} of {len(wanted)} runs are not finished "
                            f"(e.g. {', '.join(missing[:3])}); finish the study first: vdop-doe run {source}")
    status = inputs.runs.loc[wanted, "status"].astype(str)
    failed = status[status != "ok"]
    if len(failed) and not opts.drop_failed:
        shown = ", ".join(f"{rid} [{st}]" for rid, st in list(failed.items())[:5])
        more = f" and {len(failed) - 5} more" if len(failed) > 5 else ""
        raise AnalysisError(f"{folder}: {len(failed)} of {len(wanted)} runs failed ({shown}{more}); "
                            "allowed: a design whose runs all succeeded; --drop-failed analyses the rest "
                            f"(vdop-doe analyze {folder} --drop-failed), or vdop-doe run {source} --rerun-failed")
    if not len(failed):
        return inputs
    return _drop_failed(inputs, folder, opts, set(failed.index), status)


# the parts --drop-failed drops whole, named; rows per part from the design's method (METHODS)
_DROP_UNITS = {"saltelli": "base samples", "morris": "trajectories"}


def _drop_unit(inputs: _Inputs) -> tuple[str, int]:
    """(unit name, rows per unit): a Saltelli base sample's block, a Morris trajectory, else a run."""
    method = METHODS.get(inputs.design)
    per = method.sizes(inputs)[1] if method is not None and method.sizes is not None else 1
    return _DROP_UNITS.get(inputs.design, "runs"), per


def _drop_failed(inputs: _Inputs, folder: Path, opts: AnalysisOptions, failed: set[str],
                 status: pd.Series) -> _Inputs:
    """The design without the units (rows, Saltelli blocks, Morris trajectories) that hold a failed
    run; refused above ``opts.max_drop`` of the design's runs."""
    if inputs.design == "full_factorial":
        raise AnalysisError(f"{folder}: --drop-failed: got a full_factorial design with {len(failed)} failed "
                            "runs; allowed: sampled designs and one_at_a_time (an ANOVA needs every cell)")
    if inputs.design == "one_at_a_time":
        labels = inputs.runs.loc[list(failed), "label"].astype(str)
        if (labels == "base").any():
            raise AnalysisError(f"{folder}: --drop-failed: got a failed base run; allowed: failed levels only "
                                "(every effect is against the base run)")
    unit, per = _drop_unit(inputs)
    n_rows = len(inputs.run_ids)
    if n_rows % per:
        raise AnalysisError(f"{folder}: design.parquet: got {n_rows} rows; allowed: a multiple of {per} "
                            f"(whole {unit} of a {inputs.design} design)")
    bad_row = np.array([rid in failed for rid in inputs.run_ids])
    bad_unit = bad_row.reshape(-1, per).any(axis=1)
    keep = np.repeat(~bad_unit, per)
    kept_runs = len(pd.unique(inputs.run_ids[keep]))
    n_dropped = inputs.n_design_runs - kept_runs
    share = n_dropped / inputs.n_design_runs
    units = [int(u) for u in np.flatnonzero(bad_unit)]
    holding = f"{len(units)} of {len(bad_unit)} {unit} hold a failed run" if unit != "runs" else f"{len(failed)} failed"
    if share > opts.max_drop:
        raise AnalysisError(f"{folder}: --drop-failed: got {n_dropped} of {inputs.n_design_runs} runs to drop "
                            f"({share:.1%}: {holding}); allowed: at most {opts.max_drop * 100:g}% of the runs "
                            f"(--max-drop {opts.max_drop:g}; or rerun the failed runs)")
    if not keep.any():
        raise AnalysisError(f"{folder}: --drop-failed: got every run of the design to drop; allowed: a design "
                            "with runs that succeeded")
    kinds = status[list(failed)].value_counts()
    dropped = Dropped(sorted(failed), n_dropped, inputs.n_design_runs, unit, units, len(bad_unit),
                      _where(inputs, bad_row), ", ".join(f"{n} {st}" for st, n in kinds.items()))
    return replace(inputs, x=inputs.x[keep], run_ids=inputs.run_ids[keep], dropped=dropped)


def _where(inputs: _Inputs, bad_row: np.ndarray) -> str:
    """Where the failed runs lie: per factor, their values against the design's range."""
    parts = []
    for j, f in enumerate(inputs.factors):
        col, bad = inputs.x[:, j], inputs.x[bad_row, j]
        lo, hi = float(np.min(col)), float(np.max(col))
        span = hi - lo
        if span > 0:
            a, b = (float(np.min(bad)) - lo) / span, (float(np.max(bad)) - lo) / span
            parts.append(f"{f} {np.min(bad):.4g}..{np.max(bad):.4g} ({a:.0%}..{b:.0%} of its range "
                         f"{lo:.4g}..{hi:.4g})")
    return "; ".join(parts) if parts else "every factor at one value"


def default_metrics(runs: pd.DataFrame) -> list[str]:
    """Metric columns of a run table: those after ``message``, less solver bookkeeping."""
    cols = list(runs.columns)
    after = cols[cols.index("message") + 1:] if "message" in cols else []
    return [c for c in after if c not in BOOKKEEPING]


def _outputs(inputs: _Inputs, metric: str) -> np.ndarray:
    """The metric per design row, as float (booleans as 0/1, missing as NaN)."""
    values = inputs.runs[metric]
    if values.dtype == "boolean" or values.dtype == bool:
        values = values.astype("Float64")
    column = pd.to_numeric(values, errors="coerce").astype("float64")
    return column.reindex(inputs.run_ids).to_numpy(dtype=np.float64)


# ------------------------------------------------------------------------------ methods


def _rows(metric: str, method: str, factors: list[str], indices: dict[str, est.Indices], n_runs: int,
          col: int = 0, n_dropped: int = 0) -> list[dict[str, Any]]:
    rows = []
    for name, ind in indices.items():
        if ind.value.ndim == 3:   # pairs (S2): upper triangle
            for j in range(len(factors)):
                for m in range(j + 1, len(factors)):
                    rows.append(_row(metric, factors[j], method, name, ind.value[j, m, col], ind.conf[j, m, col],
                                     n_runs, factor_2=factors[m], n_dropped=n_dropped))
        else:
            for j, f in enumerate(factors):
                rows.append(_row(metric, f, method, name, ind.value[j, col], ind.conf[j, col], n_runs,
                                 n_dropped=n_dropped))
    return rows


def _row(metric, factor, method, index, value, conf, n_runs, *, factor_2=None, level=math.nan, scale=math.nan,
         n_dropped=0):
    value, conf = float(value), float(conf)
    return {"metric": metric, "factor": factor, "factor_2": factor_2, "method": method, "index": index,
            "level": float(level), "scale": float(scale), "value": value,
            "conf_low": value - conf if math.isfinite(conf) else math.nan,
            "conf_high": value + conf if math.isfinite(conf) else math.nan, "n_runs": int(n_runs),
            "n_dropped": int(n_dropped)}


@dataclass(frozen=True)
class Method:
    """How a design is analysed: the estimator on outputs ``y`` (rows, columns) of ``n`` design rows,
    and how to cut a prefix of the design (None: no convergence study)."""

    name: str
    # (inputs, y, options, seed, pairs=...) -> indices; pairs=False skips second-order indices
    indices: Callable[..., dict[str, est.Indices]] | None
    size_name: str = "runs"
    sizes: Callable[[_Inputs], tuple[int, int]] | None = None  # (size, rows per size unit)
    min_size: int = 0
    reported: tuple[str, ...] = ()
    nested: bool = True
    time_resolved: bool = False


def _sobol(inputs, y, opts, seed, pairs=True):
    return est.sobol(y, len(inputs.factors), second_order=inputs.options.get("second_order", True),
                     resamples=opts.resamples, conf_level=opts.conf_level, seed=seed, pairs=pairs)


def _morris(inputs, y, opts, seed, pairs=True):
    return est.morris(inputs.x[: len(y)], y, num_levels=int(inputs.options.get("num_levels", 4)),
                      resamples=opts.resamples, conf_level=opts.conf_level, seed=seed)


def _prcc(inputs, y, opts, seed, x=None, pairs=True):
    return est.prcc(inputs.x[: len(y)] if x is None else x, y, resamples=opts.resamples,
                    conf_level=opts.conf_level, seed=seed)


def _saltelli_sizes(inputs):
    step = est.saltelli_block(len(inputs.factors), inputs.options.get("second_order", True))
    return len(inputs.run_ids) // step, step


METHODS: dict[str, Method] = {
    "saltelli": Method("sobol", _sobol, "samples", _saltelli_sizes, 4, ("S1", "ST"), True, True),
    "morris": Method("morris", _morris, "trajectories",
                     lambda i: (len(i.run_ids) // (len(i.factors) + 1), len(i.factors) + 1), 3, ("mu_star",),
                     True, True),
    "latin_hypercube": Method("prcc", _prcc, "samples", lambda i: (len(i.run_ids), 1), 0, ("prcc",), False),
    "sobol": Method("prcc", _prcc, "samples", lambda i: (len(i.run_ids), 1), 0, ("prcc",)),
    "halton": Method("prcc", _prcc, "samples", lambda i: (len(i.run_ids), 1), 0, ("prcc",)),
    "list": Method("prcc", _prcc, "cases", lambda i: (len(i.run_ids), 1), 0, ("prcc",), False),
    "csv": Method("prcc", _prcc, "cases", lambda i: (len(i.run_ids), 1), 0, ("prcc",), False),
    "one_at_a_time": Method("one_at_a_time", None),
    "full_factorial": Method("anova", None),
}


def analyze_study(folder: str | Path, options: AnalysisOptions | None = None) -> Analysis:
    """Analyse the finished study in ``folder`` and write its sensitivity files (see module doc).

    Parameters
    ----------
    folder : str or Path
        A study's results folder with its runs finished (``results/<name>``).
    options : AnalysisOptions, optional
        The metrics (default: every metric some run defines), bootstrap ``resamples`` and
        ``conf_level``, ``seed`` (default: the study's), the CI ``width`` the convergence verdict
        asks for, ``drop_undefined``, ``drop_failed`` and ``max_drop`` (the largest share of runs
        it may drop), ``time_resolved``, ``out`` (the folder the files go to; default
        ``folder``); ``AnalysisOptions()`` when None.

    Returns
    -------
    Analysis
        The design, the method it chose (sobol, morris, prcc, one_at_a_time, anova), the run
        count, the indices (the rows of sensitivity.parquet: docs/outputs.md; dimensionless,
        or in the metric's SI unit for Morris' mu, mu_star, sigma and the one-at-a-time delta),
        the metrics not analysable and why, notes, the convergence table and verdict of sampled
        designs, the files written and what ``drop_failed`` dropped.

    Raises
    ------
    AnalysisError
        One line naming the folder: an option out of range, a design without a method, runs
        missing or failed (more than ``max_drop`` of them with ``drop_failed``), an unknown metric.
    """
    folder = Path(folder)
    opts = options or AnalysisOptions()
    if opts.resamples < 2:
        raise AnalysisError(f"--resamples: got {opts.resamples}; allowed: an integer >= 2")
    if not 0.0 < opts.conf_level < 1.0:
        raise AnalysisError(f"--conf: got {opts.conf_level}; allowed: a number in (0, 1), e.g. 0.95")
    if not opts.width > 0.0:
        raise AnalysisError(f"--width: got {opts.width}; allowed: a number > 0")
    if not 0.0 <= opts.max_drop < 1.0:
        raise AnalysisError(f"--max-drop: got {opts.max_drop}; allowed: a share of the runs in [0, 1), e.g. 0.1")
    inputs = _read(folder, opts)
    inputs.out = writable_folder(Path(opts.out) if opts.out is not None else inputs.layout.root)
    if inputs.design not in METHODS:
        raise AnalysisError(f"{folder}: design {inputs.design!r} has no sensitivity method; "
                            f"allowed: {', '.join(METHODS)}")
    method = METHODS[inputs.design]
    seed = int(inputs.manifest.get("seed", 0) if opts.seed is None else opts.seed)
    metrics = _select_metrics(inputs, opts, folder)
    result = Analysis(folder, inputs.design, method.name, len(pd.unique(inputs.run_ids)), pd.DataFrame(),
                      dropped=inputs.dropped)
    if inputs.dropped is not None:
        result.notes.append(inputs.dropped.note())
    result.factor_kinds = {k: str(v.get("kind", "")) for k, v in (inputs.manifest["study"].get("factors") or {}).items()}
    if method.indices is None:
        rows = (_oat if inputs.design == "one_at_a_time" else _anova)(inputs, metrics, result)
        for row in rows:   # level designs: the failed levels --drop-failed left out
            row["n_dropped"] = inputs.n_design_runs - result.n_runs
    else:
        rows = _sampled(inputs, method, metrics, opts, seed, result)
    result.indices = pd.DataFrame(rows, columns=INDEX_COLUMNS)
    result.indices["n_dropped"] = result.indices["n_dropped"].astype("int64")
    if "oscillating" in metrics and "oscillating" not in result.not_analysable:
        share = float(np.nanmean(_outputs(inputs, "oscillating")))
        result.notes.append(f"oscillating is analysed as a probability: {share:.1%} of the design's runs oscillate")
    if "stable" in metrics and "stable" not in result.not_analysable:
        share = float(np.nanmean(_outputs(inputs, "stable")))
        result.notes.append(f"stable is analysed as a probability: {share:.1%} of the design's runs are stable at "
                            "every speed (eigenvalues of the linearised loop)")
    _write_table(inputs.out / "sensitivity.parquet", result.indices, result)
    if method.sizes is not None and method.indices is not None:
        result.convergence, result.verdict = _convergence(inputs, method, metrics, opts, seed, result)
        _write_table(inputs.out / "convergence.parquet", result.convergence, result)
    if method.time_resolved and opts.time_resolved:
        from . import timeresolved

        timeresolved.analyze(inputs, method, opts, seed, result)
    return result


def writable_folder(out: Path) -> Path:
    """``out``, made if missing, after one probe write: a folder the analysis cannot write fails
    before any estimate is computed (an OSError: exit 3, naming the folder and --out)."""
    if out.exists() and not out.is_dir():
        raise AnalysisError(f"--out: got {out}; allowed: a folder (this is a file)")
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out, prefix=".probe-"):
            pass
    except OSError as err:
        raise OSError(err.errno, err.strerror, str(out)) from None
    return out


def _note_resamples(indices: dict[str, est.Indices], result: Analysis, what: str, prefix: str = "") -> None:
    """Say how PRCC's bootstrap dealt with degenerate resamples (too few distinct runs)."""
    ind = indices.get("prcc")
    if ind is None or not ind.redrawn:
        return
    left = (f"; {ind.left_out} still degenerate after {est.REDRAWS} tries were left out of the interval"
            if ind.left_out else "")
    result.notes.append(f"{what}{prefix}: {ind.redrawn} bootstrap resamples drew too few distinct runs for "
                        f"prcc (a singular fit) and were drawn again{left}")


def _write_table(path: Path, frame: pd.DataFrame, result: Analysis) -> None:
    store.write_table(path, frame)
    result.files.append(path)


def _select_metrics(inputs: _Inputs, opts: AnalysisOptions, folder: Path) -> list[str]:
    available = default_metrics(inputs.runs)
    if opts.metrics:
        unknown = [m for m in opts.metrics if m not in available]
        if unknown:
            raise AnalysisError(f"--metric {unknown[0]!r}: not a metric of {folder}; allowed: "
                                + ", ".join(available) + did_you_mean(unknown[0], available))
        return list(dict.fromkeys(opts.metrics))
    # by default, leave out metrics that no run defines (rmse_pa without a measured trace, ...)
    return [m for m in available if np.isfinite(_outputs(inputs, m)).any()]


def _usable(inputs: _Inputs, metric: str, y: np.ndarray, result: Analysis, *, may_drop: bool,
            drop: bool) -> np.ndarray | None:
    """Rows of the design where ``metric`` is defined, or None (and a reason) if it is not analysable."""
    defined = np.isfinite(y)
    if not defined.any():
        result.not_analysable[metric] = "undefined in every run"
        return None
    if not defined.all():
        n_bad = len(pd.unique(inputs.run_ids[~defined]))
        n_all = len(pd.unique(inputs.run_ids))
        if not (may_drop and drop):
            hint = "; --drop-undefined analyses the other runs" if may_drop else \
                " (this design needs every run)"
            result.not_analysable[metric] = f"undefined in {n_bad} of {n_all} runs{hint}"
            return None
        result.notes.append(f"{metric}: {n_bad} of {n_all} runs where it is undefined were dropped (--drop-undefined)")
    if np.nanstd(y[defined]) == 0.0:
        result.not_analysable[metric] = f"the same value in every run ({y[defined][0]:g})"
        return None
    return defined


def _sampled(inputs: _Inputs, method: Method, metrics: list[str], opts: AnalysisOptions, seed: int,
             result: Analysis) -> list[dict[str, Any]]:
    """Indices of every analysable metric; metrics defined on the same runs go through one
    vectorised call (one column each: the same bootstrap draws, so the same numbers as one by one)."""
    given = method.name == "prcc"
    groups: dict[bytes, tuple[np.ndarray, list[str], list[np.ndarray]]] = {}
    for metric in metrics:
        y = _outputs(inputs, metric)
        if not given and len(y) < method.sizes(inputs)[1]:
            result.not_analysable[metric] = f"no whole {method.size_name[:-1]} in the design"
            continue
        keep = _usable(inputs, metric, y, result, may_drop=given, drop=opts.drop_undefined)
        if keep is None:
            continue
        if given and keep.sum() < len(inputs.factors) + 3:
            result.not_analysable[metric] = (f"{'defined in ' if not keep.all() else ''}only {int(keep.sum())} runs; "
                                             f"prcc of {len(inputs.factors)} factors needs at least "
                                             f"{len(inputs.factors) + 3}")
            continue
        group = groups.setdefault(keep.tobytes(), (keep, [], []))
        group[1].append(metric)
        group[2].append(y)
    indexed: dict[str, list[dict[str, Any]]] = {}
    for keep, names, ys in groups.values():
        y = np.column_stack(ys)
        if given:
            indices = _prcc(inputs, y[keep], opts, seed, x=inputs.x[keep])
        else:
            indices = method.indices(inputs, y, opts, seed)
        _note_resamples(indices, result, f"{', '.join(names)}")
        n_runs = len(pd.unique(inputs.run_ids[keep]))
        for col, metric in enumerate(names):
            # every run of the design not in this metric's analysis: failed (their blocks) or undefined
            indexed[metric] = _rows(metric, method.name, inputs.factors, indices, n_runs, col,
                                    n_dropped=inputs.n_design_runs - n_runs)
    return [row for metric in metrics for row in indexed.get(metric, [])]


# ----------------------------------------------------------------------- level designs


def _oat(inputs: _Inputs, metrics: list[str], result: Analysis) -> list[dict[str, Any]]:
    runs = inputs.runs
    labels = runs["label"].astype(str)
    base_ids = runs.index[(labels == "base").to_numpy()]
    if len(base_ids) != 1:
        raise AnalysisError(f"{inputs.layout.root}: a one-at-a-time study needs exactly one base run")
    base = runs.loc[base_ids[0]]
    rows: list[dict[str, Any]] = []
    for metric in metrics:
        y0 = _outputs(inputs, metric)[inputs.run_ids == base_ids[0]][0]
        if not math.isfinite(y0):
            result.not_analysable[metric] = "undefined in the base run"
            continue
        undefined = 0
        for f in inputs.factors:
            x0 = inputs.base.get(f, float(base[f]))
            level_rows = [i for i, rid in enumerate(inputs.run_ids) if rid != base_ids[0]
                          and _varied(runs.loc[rid], f, inputs.factors, inputs.base)]
            if not level_rows:
                continue
            xs = inputs.x[level_rows, inputs.factors.index(f)]
            ys = _outputs(inputs, metric)[level_rows]
            undefined += int((~np.isfinite(ys)).sum())
            eff = est.one_at_a_time(x0, [y0], xs, ys[:, None])
            for i, (xv, yv) in enumerate(zip(xs, ys)):
                for name in ("delta", "relative", "elasticity"):
                    rows.append(_row(metric, f, "one_at_a_time", name, eff[name][i, 0], math.nan, 2,
                                     level=xv, scale=xv / x0 if x0 else math.nan))
            usable = int(np.isfinite(eff["elasticity"][:, 0]).sum())
            rows.append(_row(metric, f, "one_at_a_time", "elasticity_fit", eff["slope"][0], math.nan, usable + 1))
        if undefined:
            result.notes.append(f"{metric}: undefined at {undefined} level(s); their effects are NaN")
    return rows


def _varied(run: pd.Series, factor: str, factors: list[str], base: dict[str, float]) -> bool:
    """Whether this run of a one-at-a-time study is a level of ``factor`` (the others at base)."""
    if "varied" in run.index and isinstance(run["varied"], str):
        return run["varied"] == factor
    return all(run[g] == base[g] for g in factors if g != factor) and run[factor] != base[factor]


def _anova(inputs: _Inputs, metrics: list[str], result: Analysis) -> list[dict[str, Any]]:
    levels = np.column_stack([np.unique(inputs.x[:, j], return_inverse=True)[1]
                              for j in range(len(inputs.factors))])
    values = [np.unique(inputs.x[:, j]) for j in range(len(inputs.factors))]
    rows: list[dict[str, Any]] = []
    n = len(pd.unique(inputs.run_ids))
    for metric in metrics:
        y = _outputs(inputs, metric)
        if _usable(inputs, metric, y, result, may_drop=False, drop=False) is None:
            continue
        out = est.factorial_anova(levels, y)
        for j, f in enumerate(inputs.factors):
            rows.append(_row(metric, f, "anova", "main_share", out["main"][j, 0], math.nan, n))
            for lv, xv in enumerate(values[j]):
                base = inputs.base.get(f, math.nan)
                rows.append(_row(metric, f, "anova", "main_effect", out["effect"][j][lv, 0], math.nan,
                                 int((levels[:, j] == lv).sum()), level=xv,
                                 scale=xv / base if base else math.nan))
            for m in range(j + 1, len(inputs.factors)):
                rows.append(_row(metric, f, "anova", "interaction_share", out["interaction"][j, m, 0], math.nan, n,
                                 factor_2=inputs.factors[m]))
        rows.append(_row(metric, "(higher order)", "anova", "residual_share", out["higher"][0], math.nan, n))
    return rows


# -------------------------------------------------------------------------- convergence


def prefix_sizes(size: int, min_size: int) -> list[int]:
    """Design sizes of the convergence study: 1/8, 1/4, 1/2 and all of ``size`` (>= min_size)."""
    out = sorted({max(1, int(size * f)) for f in PREFIX_FRACTIONS})
    return [s for s in out if s >= min_size or s == size]


def _convergence(inputs: _Inputs, method: Method, metrics: list[str], opts: AnalysisOptions, seed: int,
                 result: Analysis) -> tuple[pd.DataFrame, str]:
    size, per = method.sizes(inputs)
    k = len(inputs.factors)
    min_size = max(method.min_size, k + 3 if method.name == "prcc" else 0)
    rows: list[dict[str, Any]] = []
    analysed = [m for m in metrics if m not in result.not_analysable]
    y_all = np.column_stack([_outputs(inputs, m) for m in analysed]) if analysed else np.empty((0, 0))
    sizes = prefix_sizes(size, min_size) if analysed else []
    too_small = sorted({max(1, int(size * f)) for f in PREFIX_FRACTIONS} - set(sizes)) if analysed else []
    if too_small:
        result.notes.append(f"convergence: the prefixes of {', '.join(map(str, too_small))} {method.size_name} "
                            f"are left out ({method.name} of {k} factors: at least {min_size} {method.size_name})")
    redrawn = left_out = 0
    for s in sizes:
        y = y_all[: s * per]
        n_runs = len(pd.unique(inputs.run_ids[: s * per]))
        # per prefix, the metrics defined (and varying) on the same runs share one call
        groups: dict[bytes, tuple[np.ndarray, list[int]]] = {}
        for col in range(y.shape[1]):
            keep = np.isfinite(y[:, col])
            if keep.sum() < (k + 3 if method.name == "prcc" else len(y)) or np.std(y[keep, col]) == 0.0:
                continue
            groups.setdefault(keep.tobytes(), (keep, []))[1].append(col)
        for keep, cols in groups.values():
            if method.name == "prcc":
                indices = _prcc(inputs, y[keep][:, cols], opts, seed, x=inputs.x[: s * per][keep])
                if s < size:     # the whole design's resamples are noted by _sampled
                    redrawn += indices["prcc"].redrawn
                    left_out += indices["prcc"].left_out
            else:
                indices = method.indices(inputs, y[:, cols], opts, seed)
            for i, col in enumerate(cols):
                for row in _rows(analysed[col], method.name, inputs.factors, indices, n_runs, i):
                    row["size"] = s
                    rows.append(row)
    if redrawn:
        result.notes.append(f"convergence: {redrawn} bootstrap resamples of the smaller prefixes drew too few "
                            "distinct runs for prcc (a singular fit) and were drawn again"
                            + (f"; {left_out} still degenerate after {est.REDRAWS} tries were left out of "
                               "their intervals" if left_out else ""))
    columns = [c for c in INDEX_COLUMNS if c != "n_dropped"] + ["size"]
    frame = pd.DataFrame(rows, columns=columns)
    return frame, _verdict(inputs, method, frame, size, per, opts, result)


def largest_per_metric(rows: pd.DataFrame) -> pd.Series:
    """Per row, the largest |value| among the rows of its metric (NaN where that is 0): Morris'
    mu* carries the metric's unit, so it is judged and drawn relative to this."""
    scale = rows.groupby("metric")["value"].transform(lambda v: np.abs(v).max())
    return scale.where(scale > 0)


def _widths(method: Method, frame: pd.DataFrame) -> pd.DataFrame:
    """CI widths of the reported indices; Morris mu* relative to the metric's largest mu*."""
    rep = frame[frame["index"].isin(method.reported) & frame["factor_2"].isna()].copy()
    rep["width"] = rep["conf_high"] - rep["conf_low"]
    if method.name == "morris":
        rep["width"] = rep["width"] / largest_per_metric(rep)
    return rep[rep["width"].notna()]


def _verdict(inputs: _Inputs, method: Method, frame: pd.DataFrame, size: int, per: int,
             opts: AnalysisOptions, result: Analysis) -> str:
    """One line per metric: are all CIs of its reported indices narrower than ``opts.width``, and
    if not, the design size that would make them so (CI width ~ 1 / sqrt(size))."""
    full = frame[frame["size"] == size] if len(frame) else frame
    rep = _widths(method, full)
    what = "mu* / max mu*" if method.name == "morris" else "/".join(method.reported)
    if rep.empty:
        return "convergence: nothing to judge (no analysable metric)"
    key = {"samples": "design.samples", "trajectories": "design.trajectories", "cases": "cases"}[method.size_name]
    lines, needs = [], []
    for metric, block in rep.groupby("metric", sort=False):
        worst = block.loc[block["width"].idxmax()]
        if not worst["width"] >= opts.width:
            lines.append(f"  {metric}: converged (widest {worst['width']:.3f}: {worst['factor']} {worst['index']})")
            continue
        need = _next_size(inputs, size, worst["width"] / opts.width)
        needs.append(need)
        lines.append(f"  {metric}: not converged (widest {worst['width']:.3f}: {worst['factor']} "
                     f"{worst['index']}); needs about {key}: {need}")
    head = (f"convergence ({opts.conf_level:.0%} CI widths of {what} against {opts.width:g}, "
            f"{key}: {size}): ")
    if not needs:
        return head + "every metric converged\n" + "\n".join(lines)
    need = max(needs)
    reuse = (f"the {result.n_runs} finished runs are reused (same seed)" if method.nested else
             f"{inputs.design} designs are not nested, so a larger one reruns every run (sobol or halton "
             "designs are nested)")
    return (head + f"{len(needs)} of {len(lines)} metrics not converged; for all: {key}: {need} "
            f"({need * per} design rows; {reuse})\n" + "\n".join(lines))


def _next_size(inputs: _Inputs, size: int, ratio: float) -> int:
    need = math.ceil(size * ratio ** 2)
    if inputs.design in ("saltelli", "sobol"):
        need = 1 << math.ceil(math.log2(need))     # these sequences stay balanced at powers of 2
    return need
