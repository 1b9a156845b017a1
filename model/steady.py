"""Static equilibrium per speed (characteristic curves P_g(n), Q(n), e(n), h(n)).

With velocities zero, eqs 2.6 and 2.1 reduce to F_s(x_s, x_r) = 0 and F_r(x_s, x_r) = 0 on the
boxes [0, overlap + d_h] and [0, e_max] (a body whose force pushes into a stop rests there).
F_s falls with x_s (opening the hole bleeds flow and lowers P_g) and, with the spool in
equilibrium, F_r falls with x_r (less eccentricity, less flow, less restrictor drop), so nested
bracketed root finds give the unique equilibrium.  The control flow is included.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from .system import PumpSystem, output_frame

__all__ = ["equilibrium", "characteristic"]

_XTOL = 1e-15


def _bracketed_root(fun, lo, hi):
    """Root of a decreasing function on [lo, hi], or the stop it pushes into."""
    f_lo = fun(lo)
    if f_lo <= 0.0:
        return lo
    f_hi = fun(hi)
    if f_hi >= 0.0:
        return hi
    from scipy.optimize import brentq   # on use: simulate() need not load scipy.optimize

    return brentq(fun, lo, hi, xtol=_XTOL, rtol=4 * np.finfo(float).eps, maxiter=200)


def _spool_equilibrium(system: PumpSystem, speed_rpm, ring_position_m):
    def f(x_s):
        return float(system.static_forces(speed_rpm, x_s, ring_position_m)[0])
    return _bracketed_root(f, 0.0, float(system.upper[0]))


def equilibrium(system: PumpSystem, engine_speed_rpm: float) -> tuple[float, float]:
    """(x_s, x_r) at static equilibrium for one engine speed [m]."""
    def f_ring(x_r):
        x_s = _spool_equilibrium(system, engine_speed_rpm, x_r)
        return float(system.static_forces(engine_speed_rpm, x_s, x_r)[1])
    x_r = _bracketed_root(f_ring, 0.0, float(system.upper[1]))
    return _spool_equilibrium(system, engine_speed_rpm, x_r), x_r


def characteristic(system: PumpSystem, speeds_rpm) -> pd.DataFrame:
    """Steady operating points for a list of speeds, with the spec §7 columns (no time)."""
    speeds = np.asarray(speeds_rpm, dtype=float)
    xs, xr = np.array([equilibrium(system, n) for n in speeds]).T.reshape(2, -1)
    return output_frame(system, None, speeds, np.column_stack([xs, np.zeros_like(xs), xr, np.zeros_like(xr)]))
