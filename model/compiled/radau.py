"""One step of the compiled Radau IIA(5): the right-hand side on the state layout, the Jacobian,
the error scales, the collocation Newton, the step control and the dense output.

A port of ``scipy.integrate.Radau`` (Hairer & Wanner, *Solving ODEs II*, IV.8); the departures from
scipy are listed in :mod:`model.compiled.driver`.  Every function here that loops over the states
reads their count ``_N`` (and ``_G``: 1 where P_g is the last state) as a compile-time constant:
these are templates, compiled once per state layout by :func:`model.compiled.driver._solver_namespace`.
"""
from __future__ import annotations

import math

import numpy as np

from .kernels_jit import (_jit, _k_at_temperature, _k_rhs, _k_rhs_chamber, _k_rhs_gallery, _k_static_forces,
                          _k_static_forces_chamber, _k_static_forces_gallery, _stability_cap)
from .linalg import _lu_factor, _lu_solve

_VELOCITY_RATE = 1e3      # [1/s] velocity tolerance >= position tolerance per millisecond

# -- Radau IIA(5) coefficients (scipy.integrate._ivp.radau) ------------------------------------
_S6 = 6.0 ** 0.5
_C = np.array([(4.0 - _S6) / 10.0, (4.0 + _S6) / 10.0, 1.0])
_E = np.array([-13.0 - 7.0 * _S6, -13.0 + 7.0 * _S6, -1.0]) / 3.0
_MU_REAL = 3.0 + 3.0 ** (2.0 / 3.0) - 3.0 ** (1.0 / 3.0)
_MU_COMPLEX = (3.0 + 0.5 * (3.0 ** (1.0 / 3.0) - 3.0 ** (2.0 / 3.0))
               - 0.5j * (3.0 ** (5.0 / 6.0) + 3.0 ** (7.0 / 6.0)))
_T = np.array([[0.09443876248897524, -0.14125529502095421, 0.03002919410514742],
               [0.25021312296533332, 0.20412935229379994, -0.38294211275726192],
               [1.0, 1.0, 0.0]])
_TI = np.array([[4.17871859155190428, 0.32768282076106237, 0.52337644549944951],
                [-4.17871859155190428, -0.32768282076106237, 0.47662355450055044],
                [0.50287263494578682, -2.57192694985560522, 0.59603920482822492]])
_TI_COMPLEX = _TI[1] + 1j * _TI[2]
_P = np.array([[13.0 / 3.0 + 7.0 * _S6 / 3.0, -23.0 / 3.0 - 22.0 * _S6 / 3.0, 10.0 / 3.0 + 5.0 * _S6],
               [13.0 / 3.0 - 7.0 * _S6 / 3.0, -23.0 / 3.0 + 22.0 * _S6 / 3.0, 10.0 / 3.0 - 5.0 * _S6],
               [1.0 / 3.0, -8.0 / 3.0, 10.0 / 3.0]])
_NEWTON_MAXITER = 6
_MIN_FACTOR, _MAX_FACTOR = 0.2, 10.0
_EPS = float(np.finfo(float).eps)
# states: x_s, v_s, x_r, v_r, with chamber.compressible P2, and with gallery.volume P_g last.  The
# stepping functions read the count _N and _G (1: P_g is the last state) as compile-time constants:
# one compiled copy per layout (_solver_namespace)
_N = 4
_G = 0

# step-controller state, one float array (index names) and one flag array
_H, _H_OLD, _ERR_OLD, _H_LU, _H_STAB, _T_JAC, _NFEV, _FACCON = range(8)
_LU_VALID, _JAC_CURRENT, _HAVE_SOL = range(3)


# -- right-hand side, Jacobian, scales -----------------------------------------------------------
@_jit
def _at(seg, t, kc):
    """The constants at time t: kc, or with a varying oil temperature (seg[3] + seg[4] (t - seg[0]))
    the constants at that temperature (kernels.at_temperature)."""
    if kc.oil_varies != 0.0:
        return _k_at_temperature(seg[3] + seg[4] * (t - seg[0]), kc)
    return kc


@_jit
def _fun(t, y, out, seg, held, table, kc):
    """dy/dt at time t of the segment seg = (t_start, n_start, slope, T_start, T_slope) into out."""
    n_rpm = seg[1] + seg[2] * (t - seg[0])
    kt = _at(seg, t, kc)
    if _G != 0:  # the gallery pressure P_g is the last state, P2 the fifth of six (compile-time branches)
        p2 = y[4] if _N > 5 else 0.0
        d0, d1, d2, d3, d4, d5 = _k_rhs_gallery(n_rpm, y[0], y[1], y[2], y[3], p2, y[_N - 1], held[0], held[1],
                                                table, kt)
        out[0], out[1], out[2], out[3] = d0, d1, d2, d3
        if _N > 5:
            out[4] = d4
        out[_N - 1] = d5
        return
    if _N > 4:  # the spring-chamber pressure P2 is the fifth state (a compile-time branch)
        d0, d1, d2, d3, d4 = _k_rhs_chamber(n_rpm, y[0], y[1], y[2], y[3], y[4], held[0], held[1], table, kt)
        out[0], out[1], out[2], out[3], out[4] = d0, d1, d2, d3, d4
        return
    d0, d1, d2, d3 = _k_rhs(n_rpm, y[0], y[1], y[2], y[3], held[0], held[1], table, kt)
    out[0], out[1], out[2], out[3] = d0, d1, d2, d3


@_jit
def _static(n_rpm, y, table, kc):
    """(F_s, F_r) at zero velocity for the state y (kernels.static_forces, or _chamber with P2 = y[4], or
    _gallery with P_g = y[_N - 1])."""
    if _G != 0:
        return _k_static_forces_gallery(n_rpm, y[0], y[2], y[4] if _N > 5 else 0.0, y[_N - 1], table, kc)
    if _N > 4:
        return _k_static_forces_chamber(n_rpm, y[0], y[2], y[4], table, kc)
    return _k_static_forces(n_rpm, y[0], y[2], table, kc)





@_jit
def _num_jac(t, y, f0, jac, seg, held, table, kc, typ, ctl, yw, fw):
    """Forward-difference Jacobian at (t, y) (one evaluation per state, steps sqrt(eps) per unit of scale)."""
    nst = _N  # the state count this copy is compiled for (see _solver_namespace)
    for j in range(nst):
        for i in range(nst):
            yw[i] = y[i]
        yw[j] = y[j] + math.sqrt(_EPS) * max(abs(y[j]), typ[j])
        dy = yw[j] - y[j]
        _fun(t, yw, fw, seg, held, table, kc)
        for i in range(nst):
            jac[i, j] = (fw[i] - f0[i]) / dy
    ctl[_NFEV] += nst
    if nst > 4:  # a held body's states are constants: their columns (nonzero in the P2, P_g rows) would let
        # the LU's pivoting mix them into the free states and make the held body drift by round-off
        for body in range(2):
            if held[body]:
                for i in range(nst):
                    jac[i, 2 * body] = 0.0
                    jac[i, 2 * body + 1] = 0.0
    ctl[_H_STAB] = _stability_cap(jac, held)
    ctl[_T_JAC] = t


@_jit
def _scale(y, y2, atol, rtol, out):
    """Error weights: atol + rtol*max(|y|, |y2|); velocities at least 1e3/s x position weights."""
    nst = _N  # the state count this copy is compiled for (see _solver_namespace)
    for j in range(nst):
        out[j] = atol[j] + max(abs(y[j]), abs(y2[j])) * rtol
    out[1] = max(out[1], _VELOCITY_RATE * out[0])
    out[3] = max(out[3], _VELOCITY_RATE * out[2])


@_jit
def _rms(x, scale):
    nst = _N  # the state count this copy is compiled for (see _solver_namespace)
    s = 0.0
    for j in range(nst):
        r = x[j] / scale[j]
        s += r * r
    return math.sqrt(s / nst)


@_jit
def _dense(t, t_old, h, y_old, q, out):
    """Cubic collocation polynomial of a step at t (scipy's RadauDenseOutput)."""
    nst = _N  # the state count this copy is compiled for (see _solver_namespace)
    x = (t - t_old) / h
    x2 = x * x
    x3 = x2 * x
    for i in range(nst):
        out[i] = y_old[i] + q[i, 0] * x + q[i, 1] * x2 + q[i, 2] * x3


# -- one Radau step ----------------------------------------------------------------------------
@_jit
def _collocation(t, y, h, z, scale, tol, lu_r, piv_r, lu_c, piv_c, seg, held, table, kc, ctl,
                 w, f, yw, dw_r, dw_c):
    """Simplified Newton for the collocation system (scipy's solve_collocation_system).

    z holds the initial guess and, on return, the stage increments.  Returns
    (converged, iterations, rate) with rate < 0 when no rate was measured.  As in Hairer's
    RADAU5, the contraction of the previous solves (ctl[_FACCON] = rate/(1 - rate), relaxed
    towards 1 by ^0.8) lets the first iteration count as converged: a quasi-static step then
    costs one iteration, not two.
    """
    nst = _N  # the state count this copy is compiled for (see _solver_namespace)
    m_real = _MU_REAL / h
    m_complex = _MU_COMPLEX / h
    faccon = max(ctl[_FACCON], _EPS) ** 0.8
    for i in range(3):
        for j in range(nst):
            w[i, j] = _TI[i, 0] * z[0, j] + _TI[i, 1] * z[1, j] + _TI[i, 2] * z[2, j]
    dw_norm_old = -1.0
    rate = -1.0
    converged = False
    k = 0
    for k in range(_NEWTON_MAXITER):
        finite = True
        for i in range(3):
            for j in range(nst):
                yw[j] = y[j] + z[i, j]
            _fun(t + h * _C[i], yw, f[i], seg, held, table, kc)
            for j in range(nst):
                finite = finite and math.isfinite(f[i, j])
        ctl[_NFEV] += 3
        if not finite:
            break
        for j in range(nst):
            dw_r[j] = _TI[0, 0] * f[0, j] + _TI[0, 1] * f[1, j] + _TI[0, 2] * f[2, j] - m_real * w[0, j]
            dw_c[j] = ((_TI_COMPLEX[0] * f[0, j] + _TI_COMPLEX[1] * f[1, j] + _TI_COMPLEX[2] * f[2, j])
                       - m_complex * (w[1, j] + 1j * w[2, j]))
        _lu_solve(lu_r, piv_r, dw_r)
        _lu_solve(lu_c, piv_c, dw_c)
        s = 0.0
        for j in range(nst):
            s += (dw_r[j] / scale[j]) ** 2 + (dw_c[j].real / scale[j]) ** 2 + (dw_c[j].imag / scale[j]) ** 2
        dw_norm = math.sqrt(s / (3 * nst))
        if dw_norm_old >= 0.0:
            rate = dw_norm / dw_norm_old
        if rate >= 0.0 and (rate >= 1.0 or rate ** (_NEWTON_MAXITER - k) / (1.0 - rate) * dw_norm > tol):
            break
        if rate >= 0.0:
            faccon = rate / (1.0 - rate)
        for j in range(nst):
            w[0, j] += dw_r[j]
            w[1, j] += dw_c[j].real
            w[2, j] += dw_c[j].imag
        for i in range(3):
            for j in range(nst):
                z[i, j] = _T[i, 0] * w[0, j] + _T[i, 1] * w[1, j] + _T[i, 2] * w[2, j]
        if dw_norm == 0.0 or faccon * dw_norm < tol:
            converged = True
            break
        dw_norm_old = dw_norm
    if converged:
        ctl[_FACCON] = faccon
    return converged, k + 1, rate


@_jit
def _predict_factor(h_abs, h_abs_old, error_norm, error_norm_old):
    if error_norm == 0.0:
        return np.inf
    if error_norm_old < 0.0 or h_abs_old < 0.0:
        multiplier = 1.0
    else:
        multiplier = h_abs / h_abs_old * (error_norm_old / error_norm) ** 0.25
    return min(1.0, multiplier) * error_norm ** -0.25


@_jit
def _initial_step(t0, y0, f0, t_bound, max_step, rtol, atol, seg, held, table, kc, ctl, yw, fw):
    """scipy's select_initial_step for an error estimator of order 3."""
    nst = _N  # the state count this copy is compiled for (see _solver_namespace)
    span = t_bound - t0
    d0 = d1 = 0.0
    for i in range(nst):
        sc = atol[i] + abs(y0[i]) * rtol
        d0 += (y0[i] / sc) ** 2
        d1 += (f0[i] / sc) ** 2
    d0, d1 = math.sqrt(d0 / nst), math.sqrt(d1 / nst)
    h0 = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
    h0 = min(h0, span)
    for i in range(nst):
        yw[i] = y0[i] + h0 * f0[i]
    _fun(t0 + h0, yw, fw, seg, held, table, kc)
    ctl[_NFEV] += 1
    d2 = 0.0
    for i in range(nst):
        sc = atol[i] + abs(y0[i]) * rtol
        d2 += ((fw[i] - f0[i]) / sc) ** 2
    d2 = math.sqrt(d2 / nst) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** 0.25
    return min(100.0 * h0, h1, span, max_step)


@_jit
def _predict(t, h, y, z, flg, t_sol, h_sol, y_old, q, yw):
    """Newton's initial guess: the last step's collocation polynomial, or zero after a restart."""
    nst = _N  # the state count this copy is compiled for (see _solver_namespace)
    if flg[_HAVE_SOL]:
        for i in range(3):
            _dense(t + h * _C[i], t_sol, h_sol, y_old, q, yw)
            for j in range(nst):
                z[i, j] = yw[j] - y[j]
    else:
        z[:, :] = 0.0


@_jit
def _radau_step(t, t_b, y, f_cur, seg, held, table, kc, rtol, atol, typ, max_step, newton_tol, ctl, flg,
                t_sol, h_sol, y_old, q, jac, lu_r, piv_r, lu_c, piv_c, z, y_new, f_new, q_new, wk):
    """One accepted step from (t, y) towards t_b (scipy's Radau._step_impl).

    On success fills y_new, f_new (derivative there) and q_new (dense output) and returns
    (True, t_new, h); ctl/flg carry the controller state between steps.
    """
    nst = _N  # the state count this copy is compiled for (see _solver_namespace)
    w, fst, yw, fw, err, scale, dw_r, dw_c = wk
    min_step = 10.0 * abs(np.nextafter(t, np.inf) - t)
    h_abs = min(ctl[_H], ctl[_H_STAB])
    if h_abs > max_step:
        h_abs, ctl[_H_OLD], ctl[_ERR_OLD] = max_step, -1.0, -1.0
    elif h_abs < min_step:
        h_abs, ctl[_H_OLD], ctl[_ERR_OLD] = min_step, -1.0, -1.0
    rejected = False
    while True:
        if h_abs < min_step:
            return False, t, 0.0
        h_untruncated = h_abs
        t_new = min(t + h_abs, t_b)
        h = t_new - t
        h_abs = h
        _predict(t, h, y, z, flg, t_sol, h_sol, y_old, q, yw)
        _scale(y, y, atol, rtol, scale)
        if h != ctl[_H_LU]:
            flg[_LU_VALID] = False
        converged = False
        n_iter, rate = 0, -1.0
        while not converged:
            if not flg[_LU_VALID]:
                for i in range(nst):
                    for j in range(nst):
                        lu_r[i, j] = -jac[i, j]
                        lu_c[i, j] = -jac[i, j]
                    lu_r[i, i] += _MU_REAL / h
                    lu_c[i, i] += _MU_COMPLEX / h
                _lu_factor(lu_r, piv_r)
                _lu_factor(lu_c, piv_c)
                flg[_LU_VALID] = True
                ctl[_H_LU] = h
            converged, n_iter, rate = _collocation(t, y, h, z, scale, newton_tol, lu_r, piv_r, lu_c, piv_c,
                                                   seg, held, table, kc, ctl, w, fst, yw, dw_r, dw_c)
            if not converged:
                if flg[_JAC_CURRENT]:
                    break
                _num_jac(t, y, f_cur, jac, seg, held, table, kc, typ, ctl, yw, fw)
                flg[_JAC_CURRENT] = True
                flg[_LU_VALID] = False
                _predict(t, h, y, z, flg, t_sol, h_sol, y_old, q, yw)
        if not converged:
            h_abs *= 0.5
            flg[_LU_VALID] = False
            continue
        for j in range(nst):
            y_new[j] = y[j] + z[2, j]
            fw[j] = (z[0, j] * _E[0] + z[1, j] * _E[1] + z[2, j] * _E[2]) / h  # ZE
            err[j] = f_cur[j] + fw[j]
        _lu_solve(lu_r, piv_r, err)
        _scale(y, y_new, atol, rtol, scale)
        error_norm = _rms(err, scale)
        safety = 0.9 * (2 * _NEWTON_MAXITER + 1) / (2 * _NEWTON_MAXITER + n_iter)
        if rejected and error_norm > 1.0:
            for j in range(nst):
                yw[j] = y[j] + err[j]
            _fun(t, yw, err, seg, held, table, kc)
            ctl[_NFEV] += 1
            for j in range(nst):
                err[j] += fw[j]
            _lu_solve(lu_r, piv_r, err)
            error_norm = _rms(err, scale)
        if error_norm > 1.0:
            h_abs *= max(_MIN_FACTOR, safety * _predict_factor(h_abs, ctl[_H_OLD], error_norm, ctl[_ERR_OLD]))
            flg[_LU_VALID] = False
            rejected = True
            continue
        break

    recompute_jac = n_iter > 2 and rate > 1e-3
    factor = min(_MAX_FACTOR, safety * _predict_factor(h_abs, ctl[_H_OLD], error_norm, ctl[_ERR_OLD]))
    if not recompute_jac and factor < 1.2:
        factor = 1.0
    else:
        flg[_LU_VALID] = False
    _fun(t_new, y_new, f_new, seg, held, table, kc)
    ctl[_NFEV] += 1
    if recompute_jac:
        _num_jac(t_new, y_new, f_new, jac, seg, held, table, kc, typ, ctl, yw, fw)
        flg[_JAC_CURRENT] = True
    else:
        flg[_JAC_CURRENT] = False
    ctl[_H_OLD] = h_abs
    ctl[_ERR_OLD] = error_norm
    ctl[_H] = h_abs * factor
    if t_new == t_b and h < h_untruncated:  # cut short by the knot: keep the step that was due
        ctl[_H] = max(ctl[_H], h_untruncated)
    for i in range(nst):
        for m in range(3):
            q_new[i, m] = z[0, i] * _P[0, m] + z[1, i] * _P[1, m] + z[2, i] * _P[2, m]
    return True, t_new, h
