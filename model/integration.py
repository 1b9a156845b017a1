"""What both integrators share: their options, the trajectory they return, the output grid, the
dense samples the metrics read and the tolerance unit of each state.

Below the integrators (:mod:`model.solver`, the reference; :mod:`model.compiled.driver`, the
compiled one) and the analyses that read their unit (:mod:`model.stability`); imports neither
numba nor scipy, so that knowing the options (a study's run ids, its manifest) stays light.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .stops import Event, Status

__all__ = ["SolverOptions", "FAST_OPTIONS", "Trajectory", "output_grid", "SAMPLE_FRACTIONS", "sample_times",
           "STATUS_OK", "STATUS_FAILED", "STATUS_TIMEOUT", "STATUS_CHATTER"]

STATUS_OK, STATUS_FAILED, STATUS_TIMEOUT, STATUS_CHATTER = Status.OK, Status.FAILED, Status.TIMEOUT, Status.CHATTER


@dataclass(frozen=True)
class SolverOptions:
    """Tolerances of the reference solver.

    ``rtol`` relative; ``atol_pu`` absolute per unit of each body's stroke (velocities per unit
    of stroke per millisecond).  ``wall_time_limit_s`` turns a run that takes too long into a
    result with status ``timeout`` instead of blocking the study.
    """

    method: str = "Radau"
    rtol: float = 1e-6
    atol_pu: float = 1e-9
    max_step_s: float = np.inf
    wall_time_limit_s: float | None = None
    max_events: int = 2_000_000
    max_zero_length_restarts: int = 1000


# The compiled solver's (model.compiled.driver) tolerances when none are given, sized to the 0.5 % pu accuracy
# target: over the runs of tests/integration/test_fast_accuracy.py the largest error is ~3e-3 pu.
# Here, not in model.compiled, so that knowing them (a study's run ids, its manifest) imports no numba.
FAST_OPTIONS = SolverOptions(rtol=1e-4, atol_pu=1e-6)


@dataclass(frozen=True)
class Trajectory:
    """What both integrators return: outputs on the grid, the solver's own steps, its events and
    its dense samples (every field set by both; the operating points only by the compiled one)."""

    time_s: np.ndarray
    states: np.ndarray                    # (n_out, n_states) on the output grid (4, and P2, P_g where they are states)
    step_time_s: np.ndarray               # accepted internal steps
    step_states: np.ndarray               # (n_steps, n_states)
    events: tuple[tuple[float, Event], ...] = ()
    success: bool = True
    status: Status = Status.OK
    message: str = "ok"
    nsteps: int = 0
    nfev: int = 0
    wall_time_s: float = 0.0
    # operating points on the grid / at the samples when the solver computed them itself
    # (fast.py); None: output_frame / simulate compute them
    grid_operating_point: "OperatingPoint | None" = None
    # the continuous solution sampled for the metrics: t = 0, then in every accepted step its
    # dense output at SAMPLE_FRACTIONS of the step and the step end (see sample_times)
    sample_time_s: "np.ndarray | None" = None
    sample_states: "np.ndarray | None" = None
    sample_operating_point: "OperatingPoint | None" = None


def _atol(system, atol_pu: float) -> np.ndarray:
    """Absolute tolerances per state: strokes, strokes per millisecond, and P2 (chamber on) and P_g
    (gallery volume) per unit of ``per_unit.pressure``."""
    ls, lr = system.upper
    scales = [ls, ls * 1e3, lr, lr * 1e3]
    if system.chamber or system.gallery:
        scales += [system.pump.per_unit.pressure] * (int(system.chamber) + int(system.gallery))
    return atol_pu * np.array(scales)


# interior points of each accepted step where the dense output is sampled for the metrics
# (ripple, extremes, oscillation): peaks between two steps are then missed by ~1/16 of what
# sampling at the step ends alone misses, so the metrics hardly depend on where a solver steps
SAMPLE_FRACTIONS = (0.25, 0.5, 0.75)


def sample_times(t_steps: np.ndarray) -> np.ndarray:
    """Sample times of consecutive accepted steps t_steps[0] < ... : interior fractions, then the end.

    Returns (len(SAMPLE_FRACTIONS) + 1) (len(t_steps) - 1) times, without t_steps[0].
    """
    t0, h = t_steps[:-1, None], np.diff(t_steps)[:, None]
    return np.concatenate([t0 + f * h for f in SAMPLE_FRACTIONS] + [t_steps[1:, None]], axis=1).ravel()


def output_grid(duration_s: float, output_rate_hz: float) -> np.ndarray:
    """Output times 0, 1/rate, ... up to and including the end when it falls on the grid [s]."""
    n = int(np.floor(duration_s * output_rate_hz + 1e-9)) + 1
    return np.minimum(np.arange(n) / output_rate_hz, duration_s)
