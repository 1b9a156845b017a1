"""Static equilibrium per speed (characteristic curves P_g(n), Q(n), e(n), h(n)).

With velocities zero, eqs 2.6 and 2.1 reduce to F_s(x_s, x_r) = 0 and F_r(x_s, x_r) = 0 on the
boxes [0, overlap + d_h] and [0, e_max] (a body whose force pushes into a stop rests there).
F_s falls with x_s (opening the hole bleeds flow and lowers P_g) and, with the spool in
equilibrium, F_r falls with x_r (less eccentricity, less flow, less restrictor drop), so nested
bracketed root finds give the unique equilibrium.  The control flow is included.
"""
from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
from scipy.optimize import brentq

from . import kernels
from .compiled import equilibria as compiled_equilibria
from .system import PumpSystem, output_frame

__all__ = ["equilibrium", "equilibria", "equilibrium_states", "frame_states", "characteristic", "check_speeds", "ModelRangeWarning"]

_XTOL = 1e-15                      # [m] brentq's absolute and relative tolerances and iteration cap
_RTOL = 4 * np.finfo(float).eps
_MAXITER = 200


def _bracketed_root(fun, lo, hi):
    """Root of a decreasing function on [lo, hi], or the stop it pushes into."""
    f_lo = fun(lo)
    if f_lo <= 0.0:
        return lo
    f_hi = fun(hi)
    if f_hi >= 0.0:
        return hi
    return brentq(fun, lo, hi, xtol=_XTOL, rtol=_RTOL, maxiter=_MAXITER)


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


def _rest_states(system: PumpSystem, speeds_rpm, x_s, x_r, chamber_pressure_pa=None,
                 gallery_pressure_pa=None) -> np.ndarray:
    """The full state vectors (one row per speed) of bodies at rest at positions x_s, x_r.

    The one place that lays out an equilibrium's state (:func:`equilibrium_states`,
    :func:`frame_states`, and through them model.stability): a state added to the system adds its
    equilibrium value here.  With the compressible spring chamber (``system.chamber``) the fifth
    state P2 rests at the algebraic split of the point (dP2/dt = 0 there; docs/model.md, row 16a),
    and with the gallery volume (``system.gallery``) the last state P_g at the gallery law's
    pressure of the point (dP_g/dt = 0 there; row 8a; within the floor band of row 8b where that
    pressure is 0 gauge: kernels.gallery_rest_pressure); ``chamber_pressure_pa`` and
    ``gallery_pressure_pa`` where the caller has them."""
    x_s = np.asarray(x_s, dtype=float)
    cols = [x_s, np.zeros_like(x_s), np.asarray(x_r, dtype=float), np.zeros_like(x_s)]
    op = None
    if (system.chamber and chamber_pressure_pa is None) or (system.gallery and gallery_pressure_pa is None):
        op = system.operating_point(np.asarray(speeds_rpm, dtype=float), x_s, x_r)
    if system.chamber:
        if chamber_pressure_pa is None:
            chamber_pressure_pa = op.spring_chamber_pressure_pa
        cols.append(np.broadcast_to(np.asarray(chamber_pressure_pa, dtype=float), x_s.shape))
    if system.gallery:
        if gallery_pressure_pa is None:
            gallery_pressure_pa = op.gallery_pressure_pa
        pg = np.array(np.broadcast_to(np.asarray(gallery_pressure_pa, dtype=float), x_s.shape))
        low = np.flatnonzero(pg <= 0.0)   # at 0 gauge: the volume rests within its floor band (row 8b)
        if len(low):
            op = system.operating_point(np.asarray(speeds_rpm, dtype=float), x_s, x_r)
            qp, h = np.atleast_1d(op.pump_flow_m3s), np.atleast_1d(op.valve_opening_m)
            p2 = cols[4] if system.chamber else np.zeros_like(x_s)
            for i in low:
                pg[i] = kernels.gallery_rest_pressure(float(qp[i]), float(h[i]), float(p2[i]), float(pg[i]),
                                                      system.constants)
        cols.append(pg)
    return np.column_stack(cols)


def equilibria(system: PumpSystem, speeds_rpm) -> tuple[np.ndarray, np.ndarray]:
    """(x_s, x_r) [m] at the static equilibrium of each speed: :func:`equilibrium`, compiled.

    The same nested root finds on the compiled kernels (:func:`model.compiled.equilibria.equilibria`, a port of
    scipy's brentq), so the positions are :func:`equilibrium`'s to the bit, without Python's overhead; a speed
    whose root scipy would refuse (a NaN force, no convergence) goes through :func:`equilibrium`,
    which raises as it always has."""
    speeds = np.atleast_1d(np.asarray(speeds_rpm, dtype=float))
    xs, xr, found = compiled_equilibria.equilibria(system, speeds, _XTOL, _RTOL, _MAXITER)
    for i in np.flatnonzero(~found):
        xs[i], xr[i] = equilibrium(system, float(speeds[i]))
    return xs, xr


def equilibrium_states(system: PumpSystem, speeds_rpm) -> np.ndarray:
    """The state vector at static equilibrium of each speed (n_speeds x n_states): the positions
    of :func:`equilibria`, every velocity zero."""
    speeds = np.atleast_1d(np.asarray(speeds_rpm, dtype=float))
    xs, xr = equilibria(system, speeds)
    return _rest_states(system, speeds, xs, xr)


def frame_states(frame: pd.DataFrame, system: PumpSystem | None = None) -> np.ndarray:
    """The state vectors of the rows of a :func:`characteristic` (the equilibria it holds) of
    ``system`` (its spring-chamber and gallery pressures the frame's where they are states)."""
    return _rest_states(system, frame["engine_speed_rpm"].to_numpy(), frame["spool_position_m"].to_numpy(),
                        frame["ring_position_m"].to_numpy(), frame["spring_chamber_pressure_pa"].to_numpy(),
                        frame["gallery_pressure_pa"].to_numpy())


class ModelRangeWarning(UserWarning):
    """An operating point lies outside the speed range where the model holds."""


def check_speeds(pump, speeds_rpm) -> np.ndarray:
    """Engine speeds [rpm] as an array: refuses negative or non-finite ones, warns above the range.

    The pump turns one way (a negative speed would give negative flows and P1 < 0); above
    ``geometry.max_speed_rpm`` (pump shaft) a real inlet no longer fills the chambers, which the
    model does not represent: it would go on regulating as if it did.
    """
    speeds = np.asarray(speeds_rpm, dtype=float)
    if not np.all(np.isfinite(speeds)) or np.any(speeds < 0.0):
        bad = speeds[~np.isfinite(speeds) | (speeds < 0.0)]
        raise ValueError(f"engine speed: got {bad.ravel()[0]:g} rpm; allowed: finite speeds >= 0 rpm")
    limit = pump.geometry.max_speed_rpm
    top = float(np.max(speeds, initial=0.0)) * pump.geometry.speed_ratio
    if top > limit:
        warnings.warn(f"pump speed {top:g} rpm is above geometry.max_speed_rpm = {limit:g} rpm, where the "
                      "inlet no longer fills the chambers; the model does not represent that and its results "
                      "there are not valid", ModelRangeWarning, stacklevel=3)
    return speeds


def characteristic(system: PumpSystem, speeds_rpm) -> pd.DataFrame:
    """Steady operating points for a list of speeds, with the time-series columns of docs/model.md (no time).

    Speeds must be >= 0 rpm (ValueError); above ``geometry.max_speed_rpm`` it warns
    (:class:`ModelRangeWarning`), see :func:`check_speeds`.
    """
    speeds = check_speeds(system.pump, speeds_rpm)
    # the algebraic split and gallery law: the statics of the model without the chamber and the gallery
    # volume, also with them on (rows 16a, 8a)
    return output_frame(system, None, speeds, equilibrium_states(system, speeds)[:, :4])
