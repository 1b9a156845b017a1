"""The sensitivity estimators (pipeline/analysis/estimators.py) against known indices and SALib.

Expected values: the Ishigami function's Sobol indices in closed form (a = 7, b = 0.1; Ishigami &
Homma 1990, as tabulated in SALib's tests); the Sobol G-function's first-order indices in closed
form (V_i = 1 / (3 (1 + a_i)^2)), which fix the Morris ranking; SALib 1.6 itself for the
vectorised estimators (same draws, so equal to rounding); closed forms for the level designs.
"""
from __future__ import annotations

import numpy as np
import pytest
from SALib.analyze import morris as salib_morris
from SALib.analyze import sobol as salib_sobol
from SALib.sample import morris as morris_sample
from SALib.sample import sobol as sobol_sample
from SALib.test_functions import Ishigami, Sobol_G

from pipeline.analysis import estimators as est

ISHIGAMI = {"num_vars": 3, "names": ["x1", "x2", "x3"], "bounds": [[-np.pi, np.pi]] * 3}


def _ishigami_exact(a: float = 7.0, b: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    v1 = 0.5 * (1 + b * np.pi ** 4 / 5) ** 2
    v2 = a ** 2 / 8
    v13 = b ** 2 * np.pi ** 8 * (1 / 18 - 1 / 50)
    v = v1 + v2 + v13
    return np.array([v1, v2, 0.0]) / v, np.array([v1 + v13, v2, v13]) / v


def _ishigami_over_time(x: np.ndarray, times: np.ndarray) -> np.ndarray:
    """A 'time series' per run: Ishigami with coefficients that drift over time (n_runs, n_times)."""
    a = 7.0 * (0.5 + times)
    b = 0.1 * (1.5 - times)
    x1, x2, x3 = x[:, :1], x[:, 1:2], x[:, 2:3]
    return np.sin(x1) + a * np.sin(x2) ** 2 + b * x3 ** 4 * np.sin(x1)


def test_sobol_reproduces_the_ishigami_indices_within_their_intervals():
    x = sobol_sample.sample(ISHIGAMI, 2048, calc_second_order=True, seed=11)
    out = est.sobol(Ishigami.evaluate(x), 3, second_order=True, resamples=200, seed=5)
    s1, st = _ishigami_exact()
    for name, exact in (("S1", s1), ("ST", st)):
        value, conf = out[name].value[:, 0], out[name].conf[:, 0]
        assert np.all(np.abs(value - exact) <= conf), (name, value, exact, conf)
        assert np.all(conf < 0.1)
    # the only interaction of Ishigami is x1-x3 (S13 = V13 / V ~ 0.244); S12 and S23 are 0
    s2 = out["S2"]
    assert abs(s2.value[0, 2, 0] - (st[0] - s1[0])) <= s2.conf[0, 2, 0]
    assert abs(s2.value[0, 1, 0]) <= s2.conf[0, 1, 0] and abs(s2.value[1, 2, 0]) <= s2.conf[1, 2, 0]


@pytest.mark.parametrize("second_order", [True, False])
def test_vectorised_sobol_equals_salib_at_sampled_time_points(second_order):
    x = sobol_sample.sample(ISHIGAMI, 256, calc_second_order=second_order, seed=3)
    times = np.linspace(0.0, 1.0, 401)
    y = _ishigami_over_time(x, times)
    ours = est.sobol(y, 3, second_order=second_order, resamples=100, seed=42)
    for t in (0, 57, 200, 400):
        ref = salib_sobol.analyze(ISHIGAMI, y[:, t], calc_second_order=second_order, num_resamples=100, seed=42)
        for name in ("S1", "ST") + (("S2",) if second_order else ()):
            value, conf = ours[name].value[..., t], ours[name].conf[..., t]
            np.testing.assert_allclose(value, ref[name], atol=1e-10, rtol=0, equal_nan=True)
            np.testing.assert_allclose(conf, ref[name + "_conf"], atol=1e-10, rtol=0, equal_nan=True)


def test_vectorised_morris_equals_salib_at_sampled_time_points():
    x = morris_sample.sample(ISHIGAMI, 40, num_levels=4, seed=8)
    times = np.linspace(0.0, 1.0, 301)
    y = _ishigami_over_time(x, times)
    ours = est.morris(x, y, num_levels=4, resamples=500, seed=9)
    for t in (0, 150, 300):
        ref = salib_morris.analyze(ISHIGAMI, x, y[:, t], num_levels=4, num_resamples=500, seed=9)
        for name in ("mu", "mu_star", "sigma"):
            np.testing.assert_allclose(ours[name].value[:, t], np.asarray(ref[name]), atol=1e-10, rtol=0)
        np.testing.assert_allclose(ours["mu_star"].conf[:, t], np.asarray(ref["mu_star_conf"]), atol=1e-10, rtol=0)


def test_morris_ranks_the_g_function_factors_as_its_closed_form():
    a = np.array([0.0, 1.0, 4.5, 9.0, 99.0, 99.0, 99.0, 99.0])
    problem = {"num_vars": 8, "names": [f"x{i}" for i in range(8)], "bounds": [[0.0, 1.0]] * 8}
    x = morris_sample.sample(problem, 100, num_levels=4, seed=1)
    out = est.morris(x, Sobol_G.evaluate(x, a), num_levels=4, resamples=200, seed=2)
    mu_star = out["mu_star"].value[:, 0]
    closed_form_order = np.argsort(-1.0 / (3.0 * (1.0 + a) ** 2))[:4]   # V_i decreasing
    assert list(np.argsort(-mu_star)[:4]) == list(closed_form_order)
    assert mu_star[4:].max() < 0.2 * mu_star[3]      # the a = 99 factors are negligible


def test_constant_output_gives_undefined_sobol_indices_not_zeros():
    x = sobol_sample.sample(ISHIGAMI, 16, calc_second_order=False, seed=1)
    out = est.sobol(np.full(len(x), 3.0), 3, second_order=False, resamples=10, seed=1)
    assert np.isnan(out["S1"].value).all() and np.isnan(out["ST"].value).all()


def _prcc_by_inverse_correlation(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """PRCC from the inverse of the rank correlation matrix (an independent formula)."""
    from scipy.stats import rankdata

    ranks = np.column_stack([rankdata(c) for c in np.column_stack([x, y]).T])
    p = np.linalg.inv(np.corrcoef(ranks, rowvar=False))
    k = x.shape[1]
    return np.array([-p[j, k] / np.sqrt(p[j, j] * p[k, k]) for j in range(k)])


def test_prcc_equals_the_inverse_correlation_formula_and_has_the_signs_of_the_model():
    rng = np.random.default_rng(4)
    x = rng.uniform(0.0, 1.0, size=(200, 3))
    y = np.exp(2.0 * x[:, 0]) - 3.0 * x[:, 1] + 0.05 * rng.normal(size=200)   # x3 has no effect
    out = est.prcc(x, y, resamples=300, seed=3)["prcc"]
    np.testing.assert_allclose(out.value[:, 0], _prcc_by_inverse_correlation(x, y), atol=1e-12)
    assert out.value[0, 0] > 0.9 and out.value[1, 0] < -0.9
    assert abs(out.value[2, 0]) <= out.conf[2, 0]


def test_resample_ranks_equal_scipys_rankdata_of_the_resample_to_the_bit():
    # ties (integer levels, rounded values), a NaN column and a column drawn without its NaN
    from scipy.stats import rankdata

    rng = np.random.default_rng(8)
    n = 500
    a = np.column_stack([rng.random(n), rng.integers(0, 3, n).astype(float), np.round(rng.normal(size=n), 1),
                         np.full(n, 2.5), rng.random(n)])
    a[7, 4] = np.nan
    ranks = est.ResampleRanks(a)
    draws = [rng.integers(n, size=n) for _ in range(6)] + [np.delete(np.arange(n), 7)]
    for d in draws:
        got, want = ranks(d), rankdata(a[d], axis=0)
        assert np.array_equal(got, want, equal_nan=True)
        assert got.strides == want.strides     # the same memory order: the sums over runs add alike
    assert np.isnan(ranks(np.arange(n))[:, 4]).all() and not np.isnan(ranks(draws[-1])).any()


def test_prcc_bootstrap_equals_ranking_every_resample_anew():
    # the resample ranks change nothing: the bootstrap's spread is the one of sorting each resample
    rng = np.random.default_rng(9)
    x = rng.uniform(0.0, 1.0, size=(300, 4))
    y = np.column_stack([np.exp(x[:, 0]) - x[:, 1] + 0.1 * rng.normal(size=300), np.round(x[:, 2], 1),
                         (x[:, 3] > 0.5).astype(float)])
    out = est.prcc(x, y, resamples=40, seed=5)["prcc"]
    draws = np.random.default_rng(5).integers(300, size=(40, 300))
    boot = np.stack([est._prcc_once(x[d], y[d]) for d in draws])
    assert np.array_equal(out.value, est._prcc_once(x, y))
    assert np.array_equal(out.conf, est.z_value(0.95) * np.nanstd(boot, axis=0, ddof=1))


def test_one_at_a_time_effects_of_a_power_law_are_its_exponent():
    x0, p = 2.0, -1.5
    xs = np.array([1.0, 3.0, 4.0])
    y = lambda x: 5.0 * x ** p   # noqa: E731
    out = est.one_at_a_time(x0, [y(x0)], xs, y(xs)[:, None])
    np.testing.assert_allclose(out["elasticity"][:, 0], p, rtol=1e-12)
    np.testing.assert_allclose(out["slope"], p, rtol=1e-12)
    np.testing.assert_allclose(out["relative"][:, 0], (xs / x0) ** p - 1.0, rtol=1e-12)
    np.testing.assert_allclose(out["delta"][:, 0], y(xs) - y(x0), rtol=1e-12)


def test_factorial_anova_shares_match_the_closed_form_and_add_up_to_one():
    # y = 2 u + 1 v + 3 u v on a 3 x 3 grid of u, v in {-1, 0, 1}: the effects are orthogonal, so
    # SS_u = 9 * 2^2 * 2/3, SS_v = 9 * 1 * 2/3, SS_uv = 9 * 9 * (2/3)^2
    u, v = np.meshgrid([-1.0, 0.0, 1.0], [-1.0, 0.0, 1.0], indexing="ij")
    u, v = u.ravel(), v.ravel()
    y = 2 * u + v + 3 * u * v
    levels = np.column_stack([u + 1, v + 1]).astype(int)
    out = est.factorial_anova(levels, y)
    ss = np.array([9 * 4 * 2 / 3, 9 * 1 * 2 / 3, 9 * 9 * 4 / 9])
    np.testing.assert_allclose(out["main"][:, 0], ss[:2] / ss.sum(), rtol=1e-12)
    np.testing.assert_allclose(out["interaction"][0, 1, 0], ss[2] / ss.sum(), rtol=1e-12)
    assert abs(out["higher"][0]) < 1e-12
    np.testing.assert_allclose(out["effect"][0][:, 0], [-2.0, 0.0, 2.0], atol=1e-12)


def test_resamples_without_variance_count_as_zero_as_in_salib():
    # a rare 0/1 outcome (two events in A and B): 8 of the 100 resamples of 16 base samples see none
    x = sobol_sample.sample(ISHIGAMI, 16, calc_second_order=True, seed=2)
    y = (x[:, 0] > 2.7).astype(float)
    a, b = y[0::8], y[7::8]
    draw = np.random.default_rng(4).integers(16, size=(16, 100))
    assert (np.concatenate([a[draw], b[draw]]).var(axis=0) == 0).sum() > 0
    ours = est.sobol(y, 3, second_order=True, resamples=100, seed=4)
    ref = salib_sobol.analyze(ISHIGAMI, y, calc_second_order=True, num_resamples=100, seed=4)
    for name in ("S1", "ST"):
        np.testing.assert_allclose(ours[name].conf[:, 0], ref[name + "_conf"], atol=1e-10)
        assert np.isfinite(ours[name].conf).all()


def test_prcc_of_an_exact_monotone_function_is_one_with_the_right_sign():
    # y = f(x1) strictly increasing: the rank correlation matrix is singular, PRCC_1 = +1 exactly
    rng = np.random.default_rng(6)
    x = rng.uniform(0.0, 1.0, size=(50, 3))
    out = est.prcc(x, np.column_stack([np.exp(x[:, 0]), -x[:, 0] ** 3]), resamples=20, seed=1)["prcc"]
    np.testing.assert_allclose(out.value[0], [1.0, -1.0], atol=1e-12)
