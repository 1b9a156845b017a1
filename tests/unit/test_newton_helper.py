"""kernels.safeguarded_newton, the one root finder of every balance in model/kernels.py, against
closed forms: roots of polynomials, the iterates of Newton's method for sqrt(2), the bisection's
halving, and cubics on which Newton's method alone cycles or overshoots (the bracket holds).

The residual is balance 4, the gallery law F = g0 + g1 x + g2 x^2 + g3 x^3 - P (any cubic, with
the coefficients in the constants).  The balances it solves keep their results to the bit:
tests/integration/test_identity.py.
"""
from __future__ import annotations

import math

import numba
import pytest

from model import kernels

GALLERY_LAW = 4
BLANK = kernels.Constants(*([0.0] * len(kernels.Constants._fields)))


def cubic(c0=0.0, c1=0.0, c2=0.0, c3=0.0):
    """Constants whose gallery law is c0 + c1 x + c2 x^2 + c3 x^3 (balance 4 at P = 0)."""
    return BLANK._replace(g0=c0, g1=c1, g2=c2, g3=c3)


def solve(k, x, lo, hi, max_iter=100, xtol=1e-15, **rules):
    return kernels.safeguarded_newton(GALLERY_LAW, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0), k, x, lo, hi, max_iter, xtol,
                                      **rules)


@pytest.fixture
def evaluated(monkeypatch):
    """The x at which the helper evaluates its residual, in order."""
    xs = []
    residual = kernels.balance_residual

    def recording(balance, x, p, k):
        xs.append(x)
        return residual(balance, x, p, k)

    monkeypatch.setattr(kernels, "balance_residual", recording)
    return xs


def test_quadratic_root_is_sqrt_2():
    x = solve(cubic(-2.0, 0.0, 1.0), 2.0, 0.0, 2.0)
    assert abs(x - math.sqrt(2.0)) <= 2.0 * math.ulp(math.sqrt(2.0))


def test_cubic_with_a_known_root():
    # x^3 - x - 6 = (x - 2)(x^2 + 2x + 3): the one real root is 2
    assert abs(solve(cubic(-6.0, -1.0, 0.0, 1.0), 3.0, 0.0, 3.0) - 2.0) <= 4e-16


@pytest.mark.parametrize("guarded", [True, False])
def test_cubic_on_which_newton_alone_cycles(evaluated, guarded):
    # x^3 - 2x + 2: Newton's method from 0 cycles 0 -> 1 -> 0 forever; the bracket [-3, 1]
    # (F(-3) = -19, F(1) = 1) bisects instead and leads to the real root of Cardano's formula
    x0 = 0.0
    for _ in range(4):
        x0 = x0 - (x0 ** 3 - 2.0 * x0 + 2.0) / (3.0 * x0 * x0 - 2.0)
    assert x0 == 0.0
    s = math.sqrt(1.0 - 8.0 / 27.0)
    root = -abs(s - 1.0) ** (1.0 / 3.0) - (1.0 + s) ** (1.0 / 3.0)
    assert abs(root ** 3 - 2.0 * root + 2.0) < 1e-12
    x = solve(cubic(2.0, -2.0, 0.0, 1.0), 0.0, -3.0, 1.0, guarded=guarded)
    assert abs(x - root) <= 1e-14
    assert evaluated[1] == -1.5    # the step to 1 replaced by the bisection of [-3, 0]
    assert all(-3.0 <= xi <= 1.0 for xi in evaluated) and len(evaluated) < 100   # not by the cap


def test_overshoot_bisected(evaluated):
    # x^3 - 8 from 0.1: Newton's step lands at 0.1 + 7.999 / 0.03 = 266.7, far out of [0, 3]
    x = solve(cubic(-8.0, 0.0, 0.0, 1.0), 0.1, 0.0, 3.0)
    assert evaluated[1] == 1.55     # the midpoint of [0.1, 3]
    assert all(0.0 <= xi <= 3.0 for xi in evaluated)
    assert abs(x - 2.0) <= 4e-16


@pytest.mark.parametrize(("xtol", "expected", "evaluations"),
                         [(1.0, 1.5, 1), (0.1, 17.0 / 12.0, 2), (0.01, 577.0 / 408.0, 3)])
def test_step_tolerance_stops_at_the_newton_iterate(evaluated, xtol, expected, evaluations):
    # Newton's iterates for sqrt(2) from 2 are 3/2, 17/12, 577/408 (steps 1/2, 1/12, 1/408): it stops
    # after the first step not longer than xtol, at that step's end, which it does not evaluate
    x = solve(cubic(-2.0, 0.0, 1.0), 2.0, 0.0, 2.0, xtol=xtol)
    assert x == pytest.approx(expected, rel=4e-16)
    assert len(evaluated) == evaluations


def test_tolerance_relative_to_the_bracket_end(evaluated):
    # xtol_per_hi: tol = hi / 20 with hi the bracket's end as it narrows (2, then 3/2, then 17/12):
    # the step 1/12 from 3/2 is longer than 3/40 and goes on (a tolerance of the first hi, 2/20,
    # would stop there), the step 1/408 from 17/12 is not
    x = solve(cubic(-2.0, 0.0, 1.0), 2.0, 0.0, 2.0, xtol=0.0, xtol_per_hi=0.05)
    assert x == pytest.approx(577.0 / 408.0, rel=4e-16)
    assert len(evaluated) == 3


@pytest.mark.parametrize("cap", [0, 1, 7, 30])
def test_cap_respected(evaluated, cap):
    # F = x^2 + 1 > 0 has no root: from x in (0, 1] Newton's step (x^2 - 1) / 2x is <= 0, out of the
    # open bracket (0, x), so every step bisects towards 0: x_n = 2^-n exactly, n evaluations
    x = solve(cubic(1.0, 0.0, 1.0), 1.0, 0.0, 1.0, max_iter=cap, xtol=0.0)
    assert x == 2.0 ** -cap
    assert len(evaluated) == cap


def test_root_stop_at_an_exact_root_and_at_no_sign(evaluated):
    assert solve(cubic(-0.25, 1.0), 0.25, 0.0, 1.0) == 0.25
    assert len(evaluated) == 1
    evaluated.clear()
    assert solve(cubic(math.nan, 1.0), 0.3, 0.0, 1.0) == 0.3   # no sign: stops where it is
    assert len(evaluated) == 1


def test_without_root_stop(evaluated):
    # control_flow's rule: a zero residual narrows nothing and does not stop; from the bracket's end
    # the step (0) is replaced by the bisection, and each later step lands on that end again
    x = solve(cubic(0.0, 1.0), 0.0, 0.0, 1.0, max_iter=3, xtol=0.0, root_stop=False)
    assert evaluated == [0.0, 0.5, 0.25] and x == 0.125
    evaluated.clear()
    # no sign: guarded, bisects (then the step 0 stops); unguarded, the NaN passes to the result
    x = solve(cubic(math.nan, 1.0), 0.3, 0.0, 1.0, root_stop=False)
    assert evaluated == [0.3, 0.5] and x == 0.5
    assert math.isnan(solve(cubic(math.nan, 1.0), 0.3, 0.0, 1.0, root_stop=False, guarded=False))


def test_residual_tolerance_from_the_second_evaluation(evaluated):
    # x^2 - 1/16 from 1/4 + e: F = e/2 + e^2, and one step leaves an error of about 2 e^2
    e = 1e-3
    f0 = (0.25 + e) ** 2 - 0.0625
    x = solve(cubic(-0.0625, 0.0, 1.0), 0.25 + e, 0.0, 1.0, ftol=f0)
    assert len(evaluated) == 2     # |F(start)| <= ftol, but the start is the caller's
    assert x == evaluated[-1] and 0.0 < x - 0.25 < 3.0 * e * e
    evaluated.clear()
    solve(cubic(-0.0625, 0.0, 1.0), 0.25 + e, 0.0, 1.0)
    assert len(evaluated) > 2      # without ftol: on to the step tolerance


def test_compiled_as_the_kernels_are():
    # as the solver compiles the kernels: numba.njit of the very code, calling compiled siblings
    try:
        from model.compiled.kernels_jit import _K
    except ImportError:   # before the compiled package
        from model.fast import _K
    compiled = _K["safeguarded_newton"]
    for k, x, lo, hi in [(cubic(-6.0, -1.0, 0.0, 1.0), 3.0, 0.0, 3.0), (cubic(2.0, -2.0, 0.0, 1.0), 0.0, -3.0, 1.0),
                         (cubic(-2.0, 0.0, 1.0), 2.0, 0.0, 2.0)]:
        args = (GALLERY_LAW, (0.0,) * 6, k, x, lo, hi, 100, 1e-15)
        assert compiled(*args) == kernels.safeguarded_newton(*args)
    assert isinstance(compiled, numba.core.registry.CPUDispatcher)
