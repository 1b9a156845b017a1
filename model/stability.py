"""Linear stability at static equilibrium: the modes of the loop linearised about each speed's
equilibrium (docs/model.md, "Linear stability").

At a speed n the static equilibrium (:mod:`model.steady`) is a rest state y* of the right-hand
side, f(n, y*) = 0.  Small deviations obey d(dy)/dt = J dy with J = df/dy at y*; each eigenvalue
lambda of J is a mode e^(lambda t):

* frequency f = |Im lambda| / 2 pi [Hz] (0 for a real mode),
* damping ratio zeta = -Re lambda / |lambda| (1 for a decaying real mode, -1 for a growing one,
  0 < zeta < 1 for a decaying oscillation, < 0 for a growing one),
* the equilibrium is **stable** when every Re lambda < 0.

The **least-damped mode** is the one with the largest Re lambda: the slowest to decay, or the
fastest to grow; it decides the verdict (stable iff its Re lambda < 0).  It need not be the mode
of smallest zeta: a fast oscillation with zeta = 0.05 at Re lambda = -60 1/s dies sooner than a
slow real mode at -20 1/s (zeta = 1), and the latter is the least-damped one here.

A body resting on a stop at equilibrium is held there by its static force (the saturated
integrator of docs/model.md): a small deviation does not move it, so its position and velocity
drop out and only the free states are linearised (the other body sees it fixed).  With every body
held there is no mode at all, and the equilibrium counts as stable.  States that belong to no body
(``system.BODY_STATES`` lists those that do) are always free, so the analysis works on whatever
states the right-hand side has: with ``chamber.compressible`` the spring-chamber pressure P2 is a
fifth state, never held, linearised about its static value, the algebraic split (at equilibrium
dP2/dt = 0 is that split; :func:`model.steady.equilibrium_states`), and with ``gallery.volume`` the
gallery pressure P_g is the last, linearised about the gallery law's pressure of the equilibrium.

J is taken by central differences of the same right-hand side the integrators use
(:meth:`model.system.PumpSystem.rhs`, i.e. the kernels of :mod:`model.kernels`), each state
stepped by 1e-7 of its typical size (the solvers' unit of tolerance, ``integration._atol``); the
analysis differentiates the compiled kernels (:func:`model.compiled.equilibria.jacobian`), which return the
same floats as the plain ones, so J is the same to the bit.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .compiled.equilibria import jacobian as compiled_jacobian
from .integration import _atol
from .metrics import STABILITY_METRIC_NAMES
from .steady import check_speeds, equilibrium_states
from .system import BODY_STATES, PumpSystem

__all__ = ["jacobian", "Modes", "modes", "modes_at", "stability_metrics", "eigenvalues", "is_stable",
           "STABILITY_METRIC_NAMES", "default_speeds"]

_REL_STEP = 1e-7      # finite-difference step per unit of a state's typical size
_HELD_TOL = 1e-12     # [strokes] a position this close to a stop is on it


def _state_scale(system: PumpSystem) -> np.ndarray:
    """Typical size of each state: the solvers' tolerance unit (positions in strokes, velocities
    in strokes per millisecond)."""
    return _atol(system, 1.0)


def jacobian(system: PumpSystem, engine_speed_rpm: float, y: np.ndarray, held=(False, False),
             compiled: bool = False) -> np.ndarray:
    """d(rhs)/dy (n x n for n states) by central differences scaled to each state's size.

    A held body's rows are zero (the right-hand side holds it); the reference solver's step cap
    reads this Jacobian too (``solver.stability_cap``), on the plain-Python kernels.
    ``compiled``: the same differences of the compiled kernels (:func:`model.compiled.equilibria.jacobian`; no
    body held), the same floats (tests/unit/test_steady_compiled.py) at ~1/20 of the time, as the
    stability analysis takes them.
    """
    y = np.asarray(y, dtype=float)
    scale = _state_scale(system)
    if compiled and not any(held):
        return compiled_jacobian(system, engine_speed_rpm, y, _REL_STEP * scale)
    n = len(y)
    jac = np.empty((n, n))
    for j in range(n):
        dy = np.zeros(n)
        dy[j] = _REL_STEP * scale[j]
        jac[:, j] = (system.rhs(engine_speed_rpm, y + dy, held) - system.rhs(engine_speed_rpm, y - dy, held)) / (2 * dy[j])
    return jac


@dataclass(frozen=True)
class Modes:
    """The linearised loop at one speed's static equilibrium.

    ``eigenvalues`` [1/s] of the free states, largest real part first (a complex pair: positive
    imaginary part first); ``held`` per body (spool, ring): resting on a stop, its states dropped;
    ``free_states`` the indices of the states linearised.
    """

    engine_speed_rpm: float
    state: np.ndarray
    held: tuple[bool, ...]
    free_states: tuple[int, ...]
    eigenvalues: np.ndarray

    @property
    def frequency_hz(self) -> np.ndarray:
        """|Im lambda| / 2 pi of each mode [Hz]."""
        return np.abs(self.eigenvalues.imag) / (2.0 * math.pi)

    @property
    def damping_ratio(self) -> np.ndarray:
        """-Re lambda / |lambda| of each mode (NaN for lambda = 0)."""
        lam = self.eigenvalues
        size = np.abs(lam)
        return np.divide(-lam.real, size, out=np.full(len(lam), np.nan), where=size > 0)

    @property
    def stable(self) -> bool:
        """Every mode decays (Re lambda < 0); no free state at all counts as stable."""
        return bool(np.all(self.eigenvalues.real < 0.0))

    @property
    def least_damped(self) -> int | None:
        """Index of the least-damped mode (largest Re lambda; the first, by the sort), None without modes."""
        return 0 if len(self.eigenvalues) else None


def _free_states(system: PumpSystem, y: np.ndarray) -> tuple[tuple[bool, ...], tuple[int, ...]]:
    """(held per body, indices of the free states) at a rest state y."""
    tol = _HELD_TOL * system.upper
    held = tuple(not bool(system.lower[b] + tol[b] < y[pos] < system.upper[b] - tol[b])
                 for b, (pos, _) in enumerate(BODY_STATES))
    dropped = {i for b, states in enumerate(BODY_STATES) if held[b] for i in states}
    return held, tuple(i for i in range(len(y)) if i not in dropped)


def _sorted(lam: np.ndarray) -> np.ndarray:
    """Largest real part first; within a conjugate pair the positive imaginary part first."""
    lam = np.asarray(lam, dtype=complex)
    return lam[np.lexsort((-lam.imag, -lam.real))]


def modes_at(system: PumpSystem, engine_speed_rpm: float, state: np.ndarray) -> Modes:
    """The modes of the loop linearised about a given rest state (a static equilibrium)."""
    y = np.asarray(state, dtype=float)
    held, free = _free_states(system, y)
    if not free:
        lam = np.array([], dtype=complex)
    else:
        jac = jacobian(system, float(engine_speed_rpm), y, compiled=True)
        lam = _sorted(np.linalg.eigvals(jac[np.ix_(free, free)]))
    return Modes(float(engine_speed_rpm), y, held, free, lam)


def modes(system: PumpSystem, speeds_rpm) -> list[Modes]:
    """The modes at the static equilibrium of each speed [rpm] (speeds checked as
    :func:`model.steady.check_speeds`: >= 0 rpm, a warning above the model's range)."""
    speeds = np.atleast_1d(check_speeds(system.pump, speeds_rpm))
    states = equilibrium_states(system, speeds)
    return [modes_at(system, n, y) for n, y in zip(speeds, states)]


def stability_metrics(per_speed: list[Modes]) -> dict:
    """The stability metrics of a run over its speeds (docs/model.md, "Outputs and metrics").

    ``stable``: every speed stable; ``least_damped_frequency_hz`` and ``least_damped_damping_ratio``:
    of the least-damped mode over all speeds (the largest Re lambda; NaN when no speed has a free
    state); ``unstable_from_rpm``: the lowest unstable speed, NaN when all are stable.
    """
    best, best_re = None, -math.inf
    unstable = [m.engine_speed_rpm for m in per_speed if not m.stable]
    for m in per_speed:
        if m.least_damped is not None and m.eigenvalues[0].real > best_re:
            best, best_re = m, float(m.eigenvalues[0].real)
    return dict(zip(STABILITY_METRIC_NAMES, (
        not unstable,
        float(best.frequency_hz[0]) if best is not None else math.nan,
        float(best.damping_ratio[0]) if best is not None else math.nan,
        float(min(unstable)) if unstable else math.nan)))


def eigenvalues(system: PumpSystem, engine_speed_rpm: float) -> np.ndarray:
    """Eigenvalues [1/s] of the free states at the static equilibrium of one speed (largest real part first)."""
    return modes(system, [engine_speed_rpm])[0].eigenvalues


def is_stable(system: PumpSystem, engine_speed_rpm: float) -> bool:
    """True when every free eigenvalue has a negative real part."""
    return modes(system, [engine_speed_rpm])[0].stable


def default_speeds(pump, count: int = 12) -> np.ndarray:
    """A grid over the pump's speed range: ``count`` engine speeds evenly from 500 rpm to the engine
    speed of ``geometry.max_speed_rpm`` (the pump-shaft limit over ``speed_ratio``), rounded to 50 rpm."""
    top = pump.geometry.max_speed_rpm / pump.geometry.speed_ratio
    grid = np.linspace(500.0, top, count)
    return np.unique(np.round(grid / 50.0) * 50.0)
