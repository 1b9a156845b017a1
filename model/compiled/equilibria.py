"""The static equilibria and the stability Jacobian, compiled.

:mod:`model.steady`'s nested root finds (the ring's force with the spool at its equilibrium) in one
jitted call per set of speeds, and :func:`model.stability.jacobian`'s central differences.  The
callers pass a :class:`model.system.PumpSystem` (its constants, table and strokes are read).
"""
from __future__ import annotations

import math
import types

import numba
import numpy as np

from .kernels_jit import KERNELS_DIGEST, _jit, _k_rhs, _k_rhs_chamber, _k_rhs_gallery, _k_static_forces

__all__ = ["equilibria", "jacobian"]

# model.steady's nested root finds (the ring's force with the spool at its equilibrium), in one
# jitted call per set of speeds.  The root finder is a line-for-line port of scipy's brentq
# (scipy/optimize/Zeros/brentq.c, Brent 1973) and the forces are the compiled kernels, so each
# root is the one scipy finds on the plain-Python kernels, to the bit
# (tests/unit/test_steady_compiled.py); a root scipy would refuse (a NaN force, no convergence
# in maxiter) is flagged and left to the Python path, which raises as before.
_EQ_OK, _EQ_NAN, _EQ_NOCONV = 0, 1, 2


def _brentq(xa, xb, n_rpm, other, table, kc, xtol, rtol, maxiter):
    """(root, status) of the decreasing ``fun(x, n_rpm, other, table, kc)`` on [xa, xb], or the
    stop it pushes into (model.steady._bracketed_root with scipy's brentq inside it).  A template:
    compiled once per ``fun`` (_brentq_of), as numba caches no function passed as an argument."""
    f_lo = fun(xa, n_rpm, other, table, kc)  # noqa: F821 -- ``fun``: each clone's namespace binds it
    if f_lo <= 0.0:
        return xa, _EQ_OK
    f_hi = fun(xb, n_rpm, other, table, kc)  # noqa: F821
    if f_hi >= 0.0:
        return xb, _EQ_OK
    if math.isnan(f_lo) or math.isnan(f_hi):
        return math.nan, _EQ_NAN
    xpre, xcur = xa, xb
    xblk, fblk, spre, scur = 0.0, 0.0, 0.0, 0.0
    fpre, fcur = f_lo, f_hi
    for _ in range(maxiter):
        if fpre != 0.0 and fcur != 0.0 and (math.copysign(1.0, fpre) != math.copysign(1.0, fcur)):
            xblk = xpre
            fblk = fpre
            spre = scur = xcur - xpre
        if abs(fblk) < abs(fcur):
            xpre = xcur
            xcur = xblk
            xblk = xpre
            fpre = fcur
            fcur = fblk
            fblk = fpre
        delta = (xtol + rtol * abs(xcur)) / 2
        sbis = (xblk - xcur) / 2
        if fcur == 0.0 or abs(sbis) < delta:
            return xcur, _EQ_OK
        if abs(spre) > delta and abs(fcur) < abs(fpre):
            if xpre == xblk:
                stry = -fcur * (xcur - xpre) / (fcur - fpre)                    # interpolate
            else:
                dpre = (fpre - fcur) / (xpre - xcur)                            # extrapolate
                dblk = (fblk - fcur) / (xblk - xcur)
                stry = -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre))
            if 2 * abs(stry) < min(abs(spre), 3 * abs(sbis) - delta):
                spre = scur                                                     # good short step
                scur = stry
            else:
                spre = sbis                                                     # bisect
                scur = sbis
        else:
            spre = sbis
            scur = sbis
        xpre = xcur
        fpre = fcur
        if abs(scur) > delta:
            xcur += scur
        else:
            xcur += delta if sbis > 0 else -delta
        fcur = fun(xcur, n_rpm, other, table, kc)  # noqa: F821
        if math.isnan(fcur):
            return math.nan, _EQ_NAN
    return xcur, _EQ_NOCONV


def _brentq_of(fun):
    """_brentq compiled for one force function (its ``fun`` bound in the clone's namespace)."""
    namespace = {"fun": fun, "math": math, "_EQ_OK": _EQ_OK, "_EQ_NAN": _EQ_NAN, "_EQ_NOCONV": _EQ_NOCONV}
    return numba.njit(types.FunctionType(_brentq.__code__, namespace, "_brentq"), error_model="numpy")


@_jit
def _spool_force_at(x_s, n_rpm, x_r, table, kc):
    return _k_static_forces(n_rpm, x_s, x_r, table, kc)[0]


_spool_root = _brentq_of(_spool_force_at)


@_jit
def _ring_force_at(x_r, n_rpm, bounds, table, kc):
    """The ring's static force with the spool at its equilibrium for x_r (bounds: upper_s, xtol, rtol, maxiter);
    NaN where that equilibrium is not found."""
    x_s, status = _spool_root(0.0, bounds[0], n_rpm, x_r, table, kc, bounds[1], bounds[2], int(bounds[3]))
    if status != _EQ_OK:
        return math.nan
    return _k_static_forces(n_rpm, x_s, x_r, table, kc)[1]


_ring_root = _brentq_of(_ring_force_at)


@_jit
def _rhs_y(kc, table, n_rpm, y, out):
    """PumpSystem.rhs with no body held, into ``out``: the layout (P2, P_g) from the constants."""
    m = len(y)
    if kc.gallery != 0.0:
        chamber = kc.chamber != 0.0
        d = _k_rhs_gallery(n_rpm, y[0], y[1], y[2], y[3], y[4] if chamber else 0.0, y[m - 1], False, False,
                           table, kc)
        out[0], out[1], out[2], out[3] = d[0], d[1], d[2], d[3]
        if chamber:
            out[4], out[5] = d[4], d[5]
        else:
            out[4] = d[5]
    elif kc.chamber != 0.0:
        d5 = _k_rhs_chamber(n_rpm, y[0], y[1], y[2], y[3], y[4], False, False, table, kc)
        for i in range(5):
            out[i] = d5[i]
    else:
        d4 = _k_rhs(n_rpm, y[0], y[1], y[2], y[3], False, False, table, kc)
        for i in range(4):
            out[i] = d4[i]


def _build_equilibria(kernels_digest: str):
    """The cached entry points of the static equilibria and their Jacobians (closures over the
    kernels' digest, as _build)."""

    @numba.njit(cache=True, error_model="numpy")
    def jacobian(kc, table, n_rpm, y, step):
        """model.stability.jacobian with no body held, compiled: central differences, state j
        stepped by step[j], with the operations in the same order (so the same floats)."""
        _ = kernels_digest  # noqa: F841
        m = len(y)
        jac = np.empty((m, m))
        dy, yp, ym, fp, fm = np.zeros(m), np.empty(m), np.empty(m), np.empty(m), np.empty(m)
        for j in range(m):
            dy[:] = 0.0
            dy[j] = step[j]
            for i in range(m):
                yp[i] = y[i] + dy[i]
                ym[i] = y[i] - dy[i]
            _rhs_y(kc, table, n_rpm, yp, fp)
            _rhs_y(kc, table, n_rpm, ym, fm)
            for i in range(m):
                jac[i, j] = (fp[i] - fm[i]) / (2 * dy[j])
        return jac

    @numba.njit(cache=True, error_model="numpy")
    def equilibria(kc, table, speeds, upper_s, upper_r, xtol, rtol, maxiter):
        """(x_s, x_r, status) per speed: model.steady.equilibrium, compiled (status _EQ_OK where found)."""
        _ = kernels_digest  # noqa: F841
        n = len(speeds)
        x_s, x_r = np.full(n, np.nan), np.full(n, np.nan)
        status = np.zeros(n, dtype=np.int64)
        bounds = np.array([upper_s, xtol, rtol, float(maxiter)])
        for i in range(n):
            xr, st = _ring_root(0.0, upper_r, speeds[i], bounds, table, kc, xtol, rtol, maxiter)
            if st == _EQ_OK:
                xs, st = _spool_root(0.0, upper_s, speeds[i], xr, table, kc, xtol, rtol, maxiter)
                x_s[i], x_r[i] = xs, xr
            status[i] = st
        return x_s, x_r, status

    return equilibria, jacobian


_equilibria, _jacobian = _build_equilibria(KERNELS_DIGEST)


def jacobian(system, engine_speed_rpm: float, y, step) -> np.ndarray:
    """d(rhs)/dy of the system's n states at y, no body held (model.stability.jacobian, compiled):
    central differences with state j stepped by ``step[j]``; the same floats as the Python one."""
    y = np.ascontiguousarray(y, dtype=float)
    if len(y) != system.n_states:
        raise ValueError(f"jacobian: a state of {len(y)} values for a system of {system.n_states} states")
    return _jacobian(system.float_constants, np.asarray(system.table, dtype=float), float(engine_speed_rpm), y,
                     np.ascontiguousarray(step, dtype=float))


def equilibria(system, speeds_rpm, xtol: float, rtol: float, maxiter: int):
    """(x_s, x_r, found) at the static equilibrium of each speed, compiled (model.steady.equilibrium's
    root finds on the compiled kernels); ``found`` False where the Python path must decide."""
    speeds = np.ascontiguousarray(np.atleast_1d(np.asarray(speeds_rpm, dtype=float)))
    x_s, x_r, status = _equilibria(system.float_constants, np.asarray(system.table, dtype=float), speeds,
                                   float(system.upper[0]), float(system.upper[1]), float(xtol), float(rtol),
                                   int(maxiter))
    return x_s, x_r, status == _EQ_OK
