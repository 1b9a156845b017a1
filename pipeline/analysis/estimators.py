"""Sensitivity estimators, vectorised over output columns (one column per metric or per time point).

Every estimator takes outputs ``Y`` of shape ``(n_runs, n_columns)`` in design order and returns
arrays of shape ``(n_factors, n_columns)`` (pairs: ``(n_factors, n_factors, n_columns)``), so one
call serves a run metric and all 6 001 points of a time series alike.

* :func:`sobol` -- first-order, total and second-order Sobol indices from a Saltelli design, the
  estimators of SALib 1.6 ``SALib.analyze.sobol`` (Saltelli et al. 2010 for S1/ST, Saltelli 2002
  for S2) with the same bootstrap draws for a given seed, so the results equal SALib's to rounding;
* :func:`morris` -- elementary effects of Morris trajectories: mu, mu*, sigma (SALib
  ``SALib.analyze.morris``), with bootstrap intervals for all three (SALib bootstraps mu* only;
  the same draws serve mu and sigma);
* :func:`prcc` -- partial rank correlation coefficients for arbitrary samples (Marino et al. 2008),
  with a bootstrap over runs (degenerate resamples of small designs drawn again, never a singular
  solve);
* :func:`one_at_a_time` and :func:`factorial_anova` -- deterministic level designs.

Intervals are normal bootstrap intervals ``value +- z sd*`` (SALib's convention), ``z`` the
``conf`` quantile of the standard normal and ``sd*`` the standard deviation over resamples.
Where an output has no variance the indices are undefined and returned as NaN (SALib returns 0).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

__all__ = ["Indices", "sobol", "morris", "prcc", "one_at_a_time", "factorial_anova", "z_value",
           "morris_delta", "saltelli_base_count"]

# the bootstrap of a chunk holds (n_base, resamples, columns) floats several times: bound it
_CHUNK_FLOATS = 8_000_000


@dataclass(frozen=True)
class Indices:
    """One index over factors and columns: ``value`` and its half-width ``conf`` (same shape)."""

    value: np.ndarray
    conf: np.ndarray
    # PRCC's bootstrap: resamples drawn again for having too few distinct runs, and those left out
    # (still degenerate after the redraws; the interval comes from the others)
    redrawn: int = 0
    left_out: int = 0


def z_value(conf_level: float) -> float:
    """Two-sided standard normal quantile of ``conf_level`` (1.96 for 0.95)."""
    from scipy.stats import norm

    if not 0.0 < conf_level < 1.0:
        raise ValueError(f"confidence level must be in (0, 1), got {conf_level}")
    return float(norm.ppf(0.5 + conf_level / 2.0))


def _columns(y: np.ndarray) -> np.ndarray:
    y = np.asarray(y, dtype=np.float64)
    return y[:, None] if y.ndim == 1 else y


def _chunks(n_columns: int, floats_per_column: int):
    step = max(1, _CHUNK_FLOATS // max(floats_per_column, 1))
    for start in range(0, n_columns, step):
        yield slice(start, min(start + step, n_columns))


# ---------------------------------------------------------------------------------- Sobol


def saltelli_block(n_factors: int, second_order: bool) -> int:
    """Rows of one base sample of a Saltelli design: A, AB_i, (BA_i,) B -- 2k + 2 or k + 2."""
    return 2 * n_factors + 2 if second_order else n_factors + 2


def saltelli_base_count(n_runs: int, n_factors: int, second_order: bool) -> int:
    """Base sample size N of a Saltelli design of ``n_runs`` rows (N (2k + 2) or N (k + 2))."""
    step = saltelli_block(n_factors, second_order)
    if n_runs % step:
        raise ValueError(f"{n_runs} rows is not a Saltelli design of {n_factors} factors "
                         f"({'with' if second_order else 'without'} second order: a multiple of {step})")
    return n_runs // step


def _variance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    var = np.var(np.concatenate([a, b], axis=0), axis=0)
    return np.where(var > np.finfo(float).eps, var, np.nan)


def _first(a, ab, b, var):
    return np.mean(b * (ab - a), axis=0) / var


def _total(a, ab, b, var):
    return 0.5 * np.mean((a - ab) ** 2, axis=0) / var


def _second(a, ab_j, ab_k, ba_j, b, var):
    v_jk = np.mean(ba_j * ab_k - a * b, axis=0) / var
    return v_jk - _first(a, ab_j, b, var) - _first(a, ab_k, b, var)


def sobol(y, n_factors: int, *, second_order: bool, resamples: int = 100, conf_level: float = 0.95,
          seed: int = 0, pairs: bool = True) -> dict[str, Indices]:
    """Sobol indices S1, ST (and S2) of a Saltelli design, per output column.

    Rows are in SALib's order: per base sample ``A, AB_1..AB_k, [BA_1..BA_k,] B``.  Outputs are
    standardised per column first, as SALib does.  The bootstrap resamples the N base samples
    ``resamples`` times with ``numpy.random.default_rng(seed).integers(N, size=(N, resamples))``,
    the draw SALib makes for a non-zero seed.  S2 (when the design has second order and ``pairs``)
    is returned as ``(k, k, columns)`` with NaN on and below the diagonal.
    """
    y = _columns(y)
    k = n_factors
    n = saltelli_base_count(len(y), k, second_order)
    step = saltelli_block(k, second_order)
    with np.errstate(invalid="ignore", divide="ignore"):
        y = (y - y.mean(axis=0)) / y.std(axis=0)
    a, b = y[0::step], y[step - 1::step]
    ab = [y[j + 1::step] for j in range(k)]
    ba = [y[j + 1 + k::step] for j in range(k)] if second_order else []
    draw = np.random.default_rng(seed).integers(n, size=(n, resamples))
    z = z_value(conf_level)
    cols = y.shape[1]
    out = {name: (np.full((k, cols), np.nan), np.full((k, cols), np.nan)) for name in ("S1", "ST")}
    if second_order and pairs:
        out["S2"] = (np.full((k, k, cols), np.nan), np.full((k, k, cols), np.nan))
    with np.errstate(invalid="ignore", divide="ignore"):
        for part in _chunks(cols, (k + 6) * n * resamples):
            _sobol_chunk(part, a, b, ab, ba, draw, z, out)
    return {name: Indices(v, c) for name, (v, c) in out.items()}


def _sobol_chunk(part, a, b, ab, ba, draw, z, out) -> None:
    a, b = a[:, part], b[:, part]
    ra, rb = a[draw], b[draw]                      # (N, R, columns)
    var, rvar = _variance(a, b), _variance(ra, rb)
    flat = np.ptp(np.concatenate([ra, rb], axis=0), axis=(0, 1)) == 0.0
    k = len(ab)
    rab = [x[:, part][draw] for x in ab]
    degenerate = np.isnan(rvar)                    # a resample without variance counts as 0, as in SALib

    def spread(boot):
        return z * np.std(np.where(degenerate, 0.0, boot), axis=0, ddof=1)

    for j in range(k):
        abj = ab[j][:, part]
        for name, fn in (("S1", _first), ("ST", _total)):
            out[name][0][j, part] = fn(a, abj, b, var)
            out[name][1][j, part] = np.where(flat, 0.0, spread(fn(ra, rab[j], rb, rvar)))
    if "S2" in out:
        for j in range(k):
            rbaj = ba[j][:, part][draw]
            for m in range(j + 1, k):
                out["S2"][0][j, m, part] = _second(a, ab[j][:, part], ab[m][:, part], ba[j][:, part], b, var)
                out["S2"][1][j, m, part] = spread(_second(ra, rab[j], rab[m], rbaj, rb, rvar))


# --------------------------------------------------------------------------------- Morris


def morris_delta(num_levels: int) -> float:
    """Morris step in the unit cube, p / (2 (p - 1)) for p grid levels (SALib's delta)."""
    return num_levels / (2.0 * (num_levels - 1))


def morris(x, y, *, num_levels: int, resamples: int = 1000, conf_level: float = 0.95,
           seed: int = 0) -> dict[str, Indices]:
    """mu, mu* and sigma of the elementary effects of Morris trajectories, per output column.

    ``x`` holds the design rows ``(n_runs, k)`` in trajectory order (k + 1 rows each; one factor
    changes between consecutive rows), ``y`` the outputs.  The elementary effect of a step is
    (y(x + Delta) - y(x)) / Delta with Delta the unit-cube step :func:`morris_delta`, so mu* is in
    output units per Delta of the factor's range (SALib's unscaled effects).  The bootstrap
    resamples trajectories with ``default_rng(seed).integers(r, size=(resamples, r))``, one draw
    per factor in factor order, as SALib does for mu*.
    """
    x = np.asarray(x, dtype=np.float64)
    y = _columns(y)
    n, k = x.shape
    if n % (k + 1):
        raise ValueError(f"{n} rows is not a Morris design of {k} factors (a multiple of {k + 1})")
    r = n // (k + 1)
    ee = elementary_effects(x, y, num_levels)             # (k, r, columns)
    rng = np.random.default_rng(seed)
    z = z_value(conf_level)
    out = {name: (np.empty((k, y.shape[1])), np.empty((k, y.shape[1]))) for name in ("mu", "mu_star", "sigma")}
    out["mu"][0][:] = ee.mean(axis=1)
    out["mu_star"][0][:] = np.abs(ee).mean(axis=1)
    out["sigma"][0][:] = ee.std(axis=1, ddof=1) if r > 1 else np.nan
    for j in range(k):
        draw = rng.integers(r, size=(resamples, r))
        for part in _chunks(y.shape[1], resamples * r * 2):
            sample = ee[j][:, part][draw]                     # (R, r, columns)
            out["mu"][1][j, part] = z * sample.mean(axis=1).std(axis=0, ddof=1)
            out["mu_star"][1][j, part] = z * np.abs(sample).mean(axis=1).std(axis=0, ddof=1)
            out["sigma"][1][j, part] = (z * sample.std(axis=1, ddof=1).std(axis=0, ddof=1)) if r > 1 else np.nan
    return {name: Indices(v, c) for name, (v, c) in out.items()}


def elementary_effects(x: np.ndarray, y: np.ndarray, num_levels: int) -> np.ndarray:
    """Elementary effects ``(k, r, columns)``: factor j's effect in each of the r trajectories."""
    n, k = x.shape
    r = n // (k + 1)
    xs = x.reshape(r, k + 1, k)
    ys = y.reshape(r, k + 1, y.shape[1])
    dx = np.diff(xs, axis=1)                                  # (r, k steps, k factors)
    dy = np.diff(ys, axis=1)                                  # (r, k steps, columns)
    moved = dx != 0.0
    if not np.all(moved.sum(axis=2) == 1):
        raise ValueError("not a Morris design: each step of a trajectory must move exactly one factor")
    factor_of_step = moved.argmax(axis=2)                     # (r, k)
    sign = np.sign(np.take_along_axis(dx, factor_of_step[:, :, None], axis=2))[:, :, 0]
    ee = np.empty((k, r, y.shape[1]))
    rows = np.arange(r)[:, None]
    ee[factor_of_step, rows] = (sign[:, :, None] * dy) / morris_delta(num_levels)
    return ee


# ----------------------------------------------------------------------------------- PRCC


def _ranks(a: np.ndarray) -> np.ndarray:
    from scipy.stats import rankdata

    return rankdata(a, axis=0)


class ResampleRanks:
    """``scipy.stats.rankdata(a[d], axis=0)`` (average ranks of ties) of resamples ``d`` of the
    rows of ``a``, from one sort of ``a``.

    In a resample a row's value ranks after every drawn value below it and in the middle of its
    own ties: rank = (number drawn below) + (number drawn equal + 1) / 2.  Ties in ``a`` are
    numbered once per column (their place in the sorted column), so a resample costs a count of
    those numbers and a cumulative sum, O(n), instead of a sort, O(n log n).  The ranks are sums
    of integers and halves, exact in float64, so they equal scipy's to the bit (tested).  A
    column that holds NaN is ranked by scipy (NaN throughout, its policy).
    """

    def __init__(self, a: np.ndarray):
        self.a = np.asarray(a, dtype=np.float64)
        n, m = self.a.shape
        order = np.argsort(self.a, axis=0, kind="stable")
        ordered = np.take_along_axis(self.a, order, axis=0)
        first = np.ones((n, m), dtype=bool)          # where a new value starts in each sorted column
        first[1:] = ordered[1:] != ordered[:-1]
        number = np.cumsum(first, axis=0) - 1        # the value's number within its column
        groups = number[-1] + 1 if n else np.zeros(m, dtype=np.intp)
        self.offsets = np.concatenate([[0], np.cumsum(groups)[:-1]]).astype(np.intp)
        tie = np.empty((n, m), dtype=np.intp)        # each row's value number, unique over all columns
        np.put_along_axis(tie, order, number + self.offsets, axis=0)
        self.tie = np.ascontiguousarray(tie.T)       # (m, n): a column's numbers side by side
        self.total = int(groups.sum())
        self.column_of = np.repeat(np.arange(m), groups)
        self.nan = np.isnan(self.a).any(axis=0)

    def __call__(self, draw: np.ndarray) -> np.ndarray:
        tie = np.take(self.tie, draw, axis=1)         # (m, n), C order
        drawn = np.bincount(tie.ravel(), minlength=self.total)
        below = np.cumsum(drawn) - drawn             # drawn values below each value, over all columns
        below -= below[self.offsets][self.column_of]  # ... within its own column
        rank = (below + 1) + (drawn - 1) / 2.0
        out = rank[tie].T      # column-major, as scipy returns it: the sums over runs add in its order
        if self.nan.any():
            out[:, self.nan] = _ranks(self.a[draw][:, self.nan])
        return out


def _prcc_once(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """PRCC of each factor with each output column ``(k, columns)`` (ranks, then residuals)."""
    return _prcc_of_ranks(_ranks(x), _ranks(y))


def _prcc_of_ranks(rx: np.ndarray, ry: np.ndarray) -> np.ndarray:
    """PRCC from the factors' ranks ``rx`` and the outputs' ranks ``ry``.

    From the definition rather than the inverse of the rank correlation matrix: an output that is
    an exact monotone function of one factor (cracking speed of the spool preload) makes that
    matrix singular, the residuals are still well defined (PRCC = +-1).
    """
    rx, ry = rx - rx.mean(axis=0), ry - ry.mean(axis=0)      # centred: the fits need no intercept
    n, k = rx.shape
    out = np.empty((k, ry.shape[1]))
    gram = rx.T @ rx                                         # the factor ranks' normal equations, once
    cross = rx.T @ ry
    for j in range(k):
        o = [i for i in range(k) if i != j]
        # least squares of (rank x_j, rank y) on the other factors' ranks, by the normal equations
        try:
            coef = np.linalg.solve(gram[np.ix_(o, o)], np.column_stack([gram[o, j], cross[o]])) if o else \
                np.zeros((0, 1 + ry.shape[1]))
        except np.linalg.LinAlgError:     # the other factors' ranks are collinear here: undefined
            out[j] = np.nan
            continue
        res = np.column_stack([rx[:, j], ry]) - rx[:, o] @ coef
        rxj, rys = res[:, 0], res[:, 1:]
        with np.errstate(invalid="ignore", divide="ignore"):
            out[j] = (rxj @ rys) / np.sqrt((rxj @ rxj) * np.einsum("ij,ij->j", rys, rys))
    return out


def prcc(x, y, *, resamples: int = 1000, conf_level: float = 0.95, seed: int = 0) -> dict[str, Indices]:
    """Partial rank correlation coefficients with a bootstrap over runs.

    PRCC_j is the correlation of the residuals of rank(x_j) and rank(y) after a linear fit of each
    on the ranks of the other factors: the monotone effect of x_j with the others held fixed, in
    [-1, 1], with its sign.  Resamples draw ``n`` runs with replacement,
    ``default_rng(seed).integers(n, size=(resamples, n))``; one with fewer than k + 2 distinct
    runs or rank-deficient factor ranks (a small design) is drawn again from the same generator,
    and left out of the interval if still degenerate after :data:`REDRAWS` tries (counted in the
    returned ``redrawn`` and ``left_out``; the interval is NaN with fewer than 2 resamples left).
    """
    x = np.asarray(x, dtype=np.float64)
    y = _columns(y)
    n, k = x.shape
    if n < k + 3:
        raise ValueError(f"PRCC of {k} factors needs at least {k + 3} runs, got {n}")
    value = _prcc_once(x, y)
    rng = np.random.default_rng(seed)
    draws = rng.integers(n, size=(resamples, n))
    rank_x, rank_y = ResampleRanks(x), ResampleRanks(y)
    ranks, redrawn, left_out = _usable_resamples(draws, x, rank_x, rng)
    boot = np.full((resamples, k, y.shape[1]), np.nan)
    for i, (d, rx) in enumerate(zip(draws, ranks)):
        if rx is not None:
            boot[i] = _prcc_of_ranks(rx, rank_y(d))
    with warnings.catch_warnings():   # a rare 0/1 output can be constant in every resample: NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        conf = z_value(conf_level) * np.nanstd(boot, axis=0, ddof=1)
    if resamples - left_out < 2:
        conf[:] = np.nan
    return {"prcc": Indices(value, conf, redrawn, left_out)}


# a degenerate resample is drawn again at most this many times before it is left out
REDRAWS = 20


def _distinct_rows(draws: np.ndarray, point: np.ndarray) -> np.ndarray:
    """Per resample (row of ``draws``), the number of distinct design points drawn; ``point``
    numbers each design row's point (equal rows, as a list design may repeat, share one)."""
    drawn = np.sort(point[draws], axis=1)
    return 1 + (np.diff(drawn, axis=1) != 0).sum(axis=1)


def _full_rank(rx: np.ndarray) -> bool:
    """Whether the centred factor ranks of a resample span k dimensions (else a factor's ranks are
    a linear function of the others' there and its partial correlation is undefined)."""
    c = rx - rx.mean(axis=0)
    s = np.linalg.svd(c, compute_uv=False)
    return bool(len(s) and s[-1] > 1e-8 * s[0])


def _usable_resamples(draws: np.ndarray, x: np.ndarray, rank_x: "ResampleRanks",
                      rng: np.random.Generator) -> tuple[list[np.ndarray | None], int, int]:
    """The factor ranks of each resample, a degenerate one drawn again (in place in ``draws``).

    Degenerate: fewer than k + 2 distinct design points (k factors and an intercept fit k + 1
    points exactly, the residuals vanish) or factor ranks of lower rank than k (the normal
    equations are singular).  It depends on the design only, never on the outputs, so every
    output column sees the same draws.  Redraws come from the same generator after the first
    draws, so a design that never draws a degenerate resample keeps its numbers.  Returns the
    ranks (None where still degenerate after :data:`REDRAWS` tries: left out), how many
    resamples were drawn again and how many were left out."""
    n, k = x.shape
    point = np.asarray(np.unique(x, axis=0, return_inverse=True)[1]).reshape(-1)
    # ~63 % of n distinct points per resample: far above k + 2 in a design of 20 (k + 2) runs, so
    # counting (a sort of every resample) is only worth it in smaller ones
    small = n < 20 * (k + 2)
    enough = _distinct_rows(draws, point) >= k + 2 if small else np.ones(len(draws), dtype=bool)
    ranks: list[np.ndarray | None] = []
    redrawn = left_out = 0
    for i in range(len(draws)):
        rx = rank_x(draws[i]) if enough[i] else None
        if rx is not None and _full_rank(rx):
            ranks.append(rx)
            continue
        redrawn += 1
        for _ in range(REDRAWS):
            draws[i] = rng.integers(n, size=n)
            rx = rank_x(draws[i]) if _distinct_rows(draws[i:i + 1], point)[0] >= k + 2 else None
            if rx is not None and _full_rank(rx):
                break
            rx = None
        ranks.append(rx)
        left_out += rx is None
    return ranks, redrawn, left_out


# ----------------------------------------------------------------------------- level designs


def one_at_a_time(base_value: float, base_output, level_values, level_outputs) -> dict[str, np.ndarray]:
    """Effects of one factor's levels against the base run.

    Returns per level (and output column): ``delta`` = y - y0, ``relative`` = (y - y0) / y0 and the
    arc elasticity ``elasticity`` = ln(y / y0) / ln(x / x0) (d ln y / d ln x between base and level;
    NaN where y or y0 is not positive), plus ``slope``: the least-squares elasticity over all levels
    and the base, the factor's summary (d ln y / d ln x of the fitted line; NaN with < 1 usable level).
    """
    y0 = np.asarray(base_output, dtype=np.float64)
    ys = np.atleast_2d(np.asarray(level_outputs, dtype=np.float64))
    xs = np.asarray(level_values, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        delta = ys - y0
        relative = np.where(y0 != 0.0, delta / y0, np.nan)
        positive = (ys > 0.0) & (y0 > 0.0) & (xs[:, None] > 0.0) & (base_value > 0.0)
        log_y = np.where(positive, np.log(np.where(positive, ys, 1.0) / np.where(y0 > 0, y0, 1.0)), np.nan)
        log_x = np.log(np.where(xs > 0, xs, np.nan) / base_value)
        elasticity = log_y / log_x[:, None]
        # fitted line through the base point (0, 0) in log-log: slope = sum(lx ly) / sum(lx^2)
        lx = np.where(np.isfinite(log_y), log_x[:, None], np.nan)
        slope = np.nansum(lx * log_y, axis=0) / np.nansum(lx ** 2, axis=0)
        slope = np.where(np.isfinite(log_y).any(axis=0), slope, np.nan)
    return {"delta": delta, "relative": relative, "elasticity": elasticity, "slope": slope}


def factorial_anova(levels: np.ndarray, y) -> dict[str, np.ndarray]:
    """ANOVA decomposition of a balanced full factorial (no replicates).

    ``levels`` ``(n_runs, k)`` holds each run's level index per factor.  Returns ``main``
    ``(k, columns)`` and ``interaction`` ``(k, k, columns)`` sums of squares as shares of the
    total sum of squares (upper triangle), ``effect`` a list (per factor) of ``(n_levels,
    columns)`` level means minus the grand mean, and ``higher`` the share left to interactions of
    three or more factors.  For a balanced design the shares of all effects add up to 1.
    """
    levels = np.asarray(levels, dtype=int)
    y = _columns(y)
    n, k = levels.shape
    grand = y.mean(axis=0)
    total = ((y - grand) ** 2).sum(axis=0)
    total = np.where(total > 0.0, total, np.nan)
    means = []
    main = np.empty((k, y.shape[1]))
    effects = []
    for j in range(k):
        m = np.stack([y[levels[:, j] == lv].mean(axis=0) for lv in range(levels[:, j].max() + 1)])
        means.append(m)
        effects.append(m - grand)
        main[j] = np.bincount(levels[:, j]) @ (m - grand) ** 2 / total
    inter = np.full((k, k, y.shape[1]), np.nan)
    for j in range(k):
        for m in range(j + 1, k):
            cell = levels[:, j] * (levels[:, m].max() + 1) + levels[:, m]
            ss = np.zeros(y.shape[1])
            for c in np.unique(cell):
                rows = cell == c
                lj, lm = levels[rows][0, j], levels[rows][0, m]
                dev = y[rows].mean(axis=0) - means[j][lj] - means[m][lm] + grand
                ss += rows.sum() * dev ** 2
            inter[j, m] = ss / total
    higher = 1.0 - main.sum(axis=0) - np.nansum(inter, axis=(0, 1))
    return {"main": main, "interaction": inter, "effect": effects, "higher": higher}
