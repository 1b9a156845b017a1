"""Fast compiled integrator: Radau IIA(5) in numba, with end stops and profile knots as events.

The same model and the same stop semantics as :mod:`model.solver` (the reference), in one jitted
call per run:

* **Right-hand side** -- the scalar kernels of :mod:`model.kernels`, compiled unchanged with
  ``numba.njit`` (their code objects are rebound to a namespace of compiled siblings; the physics
  is not re-implemented here).
* **Method** -- the 3-stage Radau IIA collocation method of order 5 (L-stable, embedded error
  estimate of order 3, cubic collocation dense output), a port of ``scipy.integrate.Radau``
  (Hairer & Wanner, *Solving ODEs II*, IV.8): simplified Newton on the real/complex
  eigen-decomposition of the Radau matrix, a forward-difference 4x4 Jacobian (5x5 with the
  compressible spring chamber's P2, ``chamber.compressible``) reused across steps,
  predictive (Gustafsson) step control.  Three departures from scipy, each for a reason:

  - *error norm*: positions (and P2) per unit of ``atol + rtol*|x|`` as in ``solver._atol``; a velocity
    error counts against ``max(its own scale, 1e3/s x the position scale)`` -- a velocity
    tolerance of "the position tolerance per millisecond", the unit convention of
    ``solver._atol``.  Without it the quasi-static velocities (~1e-5 m/s) make every profile
    knot collapse the step to 1e-4 s, for no gain in the positions or pressures;
  - *unstable modes*: a Jacobian eigenvalue with positive real part caps the step at
    ``stops.STABILITY_CAP / |lambda|`` and the Jacobian is refreshed at least every ``_JAC_MAX_AGE_S``.  An
    L-stable method taking h*|lambda| >> 1 damps every mode, the unstable ones too, and would
    glide along an unstable equilibrium instead of developing its limit cycle (it does, at
    rtol 1e-3, for the thesis damping);
  - *knots*: the first step after a knot starts at ``_KNOT_GROWTH`` x the first step the
    previous knot needed instead of being shrunk there by rejections;
  - *dense output*: no step is longer than ``_MAX_STEP_S``.  The error control holds at the
    step ends; the 10 Hz outputs and the event search use the cubic collocation polynomial
    between them.  Right after the spool cracks, its opening grows like a fractional power of
    time, which a cubic over a 10 s step of the thesis ramp misses by 4 % of d_h while both step
    ends are within tolerance.

* **End stops** -- saturated integrators exactly as in :mod:`model.solver`: a free body whose
  position crosses a stop (by 1e-12 strokes), or a held body whose static force reverses, is an
  event located by Illinois root finding on the step's dense output; the integration restarts
  there after the transition (snap onto the stop with zero velocity, hold while the force pushes
  into the stop, release the instant it reverses).  Nothing is clipped after the fact; there is
  no penalty spring.  As in the reference (its ``first_step``), the first step after an event is
  at most the step as taken up to the event: a root early in a long step -- a body snapped onto a
  stop while its force still points away, whose lift-off the long step cannot resolve -- shrinks
  the next step instead of being found again at the same instant.
* **States** -- four (x_s, v_s, x_r, v_r), five with the compressible spring chamber's P2
  (``chamber.compressible``) or the gallery volume's P_g (``gallery.volume``), six with both (P_g
  last); the stepping functions read the layout as compile-time constants and are compiled once
  per layout (:func:`_solver_namespace`), so the four-state solver is the one it was before the
  fifth state existed (same instructions, same speed).  With more than four states a held body's
  Jacobian columns are zeroed: the P2 and P_g rows couple to them, and the LU's pivoting would
  otherwise let the held body drift by round-off.
* **Profile knots** -- every piece of the piecewise-linear speed is its own segment, so a kink or
  jump of the speed never lies inside a step.
* **Outputs** -- the output grid from the dense output; every accepted step (time, state); the
  samples the metrics read (each step's dense output at ``SAMPLE_FRACTIONS`` and its end, as in
  :mod:`model.solver`); the event log; status ok / failed / timeout (wall clock read every
  ``_WALL_CHECK_STEPS`` steps) / chattering, as in :mod:`model.solver`; and the operating points
  on the grid and at the samples from the compiled kernels, so that building the output frame
  does not cost more than the integration.

Compiled with numpy's error model (a division by zero gives inf or NaN, which the step control
and the finiteness checks treat as a failed step, instead of raising).  The stepping loop works
on arrays without reference counts (:func:`_borrowed`): numba otherwise updates them atomically
at every call with an array argument, which cost a third of a run.

Compiled code is cached on disk (``cache=True``; ``NUMBA_CACHE_DIR`` chooses where).  numba keys
a cache entry on the file that defines the function only, so the entry points are closures over
a digest of ``kernels.py``: editing the physics invalidates them.  Everything is single-threaded
and deterministic.
"""
from __future__ import annotations

import hashlib
import inspect
import math
import time
import types
from pathlib import Path

import numba
import numpy as np
from numba.core import cgutils
from numba.extending import intrinsic

from . import kernels, stops
from .profiles import SpeedProfile
from .solver import FAST_OPTIONS, SAMPLE_FRACTIONS, SolverOptions, Trajectory, _atol, output_grid
from .stops import CRACK_CLOSE, CRACK_OPEN, FREE, LOWER, UPPER, Event, Status
from .system import OperatingPoint, PumpSystem

__all__ = ["integrate_fast", "operating_points", "equilibria", "jacobian", "DEFAULT_OPTIONS", "KERNELS_DIGEST"]

DEFAULT_OPTIONS = FAST_OPTIONS   # the tolerances used when no options are given (model.solver)

_WALL_CHECK_STEPS = 128   # read the wall clock only every this many steps: a clock read is dear next to a step
_VELOCITY_RATE = 1e3      # [1/s] velocity tolerance >= position tolerance per millisecond
_JAC_MAX_AGE_S = 0.5      # refresh the Jacobian (and the stability check) at least this often
_KNOT_GROWTH = 2.0
_FRACTIONS = np.array(SAMPLE_FRACTIONS, dtype=float)  # where each step's dense output is sampled
_MAX_STEP_S = 2.0         # bounds the span of one dense-output polynomial (see the docstring)



# -- the kernels, compiled -------------------------------------------------------------------
_PYTHON_ONLY = ("constants", "_max_displacement")   # built once per pump, in Python


def _compiled_kernels() -> dict:
    """numba versions of every function of :mod:`kernels`, calling each other (not the Python ones)."""
    namespace = {"math": math, "np": np, "Constants": kernels.Constants}
    for name, fn in vars(kernels).items():
        if inspect.isfunction(fn) and fn.__module__ == kernels.__name__ and name not in _PYTHON_ONLY:
            clone = types.FunctionType(fn.__code__, namespace, name, fn.__defaults__, fn.__closure__)
            namespace[name] = numba.njit(clone, error_model="numpy")
    return namespace


_K = _compiled_kernels()
_k_rhs = _K["rhs"]
_k_static_forces = _K["static_forces"]
_k_frame_point = _K["frame_point"]
_k_at_temperature = _K["at_temperature"]
_k_rhs_chamber = _K["rhs_chamber"]
_k_static_forces_chamber = _K["static_forces_chamber"]
_k_frame_point_chamber = _K["frame_point_chamber"]
_k_rhs_gallery = _K["rhs_gallery"]
_k_static_forces_gallery = _K["static_forces_gallery"]
_k_frame_point_gallery = _K["frame_point_gallery"]
_N_FIELDS = len(kernels.FRAME_POINT_FIELDS)
KERNELS_DIGEST = hashlib.sha256(Path(kernels.__file__).read_bytes()).hexdigest()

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

_jit = numba.njit(cache=False, error_model="numpy")

# work-buffer sizes of run() (floats, complex, ints, booleans)
# (n states: 2 n^2 + 26 n + 28 floats, n^2 + n complex, 2 n + 12 ints; sized for 6)
_FLOAT_WORK, _COMPLEX_WORK, _INT_WORK, _BOOL_WORK = 256, 42, 24, 12


@intrinsic
def _borrowed(typingctx, arr):
    """The array ``arr`` without its reference count: a view whose meminfo is NULL.

    numba increments and decrements (atomically) the reference count of every array argument
    of every call; in the stepping loop that was ~30 % of a run.  On a view without a meminfo
    both are a NULL test.  Safe only while the owner of the data outlives the view and the view
    never escapes to Python: run() borrows its inputs (held by the caller) and buffers that it
    keeps until its return.
    """
    def codegen(context, builder, signature, args):
        src = context.make_array(signature.args[0])(context, builder, value=args[0])
        dst = context.make_array(signature.return_type)(context, builder)
        for name in ("nitems", "itemsize", "data", "shape", "strides"):
            setattr(dst, name, getattr(src, name))
        dst.meminfo = cgutils.get_null_value(dst.meminfo.type)
        dst.parent = cgutils.get_null_value(dst.parent.type)
        return dst._getvalue()

    return arr(arr), codegen


if numba.config.DISABLE_JIT:  # plain Python (debugging): views need no borrowing
    def _borrowed(arr):  # noqa: F811
        return arr


# -- small dense linear algebra ----------------------------------------------------------------
@_jit
def _lu_factor(a, piv):
    """In-place LU with partial pivoting of a small square matrix (real or complex)."""
    n = a.shape[0]
    for k in range(n):
        p, amax = k, abs(a[k, k])
        for i in range(k + 1, n):
            if abs(a[i, k]) > amax:
                p, amax = i, abs(a[i, k])
        piv[k] = p
        if p != k:
            for j in range(n):
                a[k, j], a[p, j] = a[p, j], a[k, j]
        if a[k, k] != 0:
            for i in range(k + 1, n):
                a[i, k] = a[i, k] / a[k, k]
                for j in range(k + 1, n):
                    a[i, j] -= a[i, k] * a[k, j]


@_jit
def _lu_solve(a, piv, b):
    """Solve in place for b with the factors of :func:`_lu_factor`."""
    n = a.shape[0]
    for k in range(n):
        p = piv[k]
        if p != k:
            b[k], b[p] = b[p], b[k]
    for i in range(n):
        for j in range(i):
            b[i] -= a[i, j] * b[j]
    for i in range(n - 1, -1, -1):
        for j in range(i + 1, n):
            b[i] -= a[i, j] * b[j]
        b[i] = b[i] / a[i, i]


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


# the stop semantics of model/stops.py, compiled (the reference solver runs the same functions)
_stability_cap = _jit(stops.stability_cap)
_settled_mode = _jit(stops.settled_mode)
_transition_kind = _jit(stops.transition_kind)
_release_margin = _jit(stops.release_margin)
_event_code = _jit(stops.event_code)
_stop_event_value = _jit(stops.stop_event_value)
_release_event_value = _jit(stops.release_event_value)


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


# -- events and the stop transitions -------------------------------------------------------------
@_jit
def _event_value(kind, body, t, y, seg, lower, upper, overlap, table, kc):
    """Value of one event function: 0 lower stop, 1 upper stop, 2 / 4 release from the lower / upper
    stop (static force beyond PumpSystem.release_margin), 3 crack."""
    if kind == 0 or kind == 1:
        return _stop_event_value(kind == 1, y[2 * body], lower[body], upper[body])
    if kind == 2 or kind == 4:
        f_s, f_r = _static(seg[1] + seg[2] * (t - seg[0]), y, table, _at(seg, t, kc))
        margin = _release_margin(kc.k_s if body == 0 else kc.k_r, upper[body])
        return _release_event_value(f_s if body == 0 else f_r, LOWER if kind == 2 else UPPER, margin)
    return y[0] - overlap


@_jit
def _active_events(mode, overlap, y, ev_kind, ev_body, ev_dir):
    """The event functions of the current modes (solver._event_functions); returns their count.

    The crack event is one-way, as in the reference: only the crossing back from the side the spool
    is on (beyond the overlap, or on it and opening), since after a restart on its root the event
    function is ~0 -- exactly 0 when the root lands on the overlap -- and a two-way event would
    fire again at the same instant until the run ends 'chattering'.
    """
    m = 0
    for body in range(2):
        if mode[body] == FREE:
            ev_kind[m], ev_body[m], ev_dir[m] = 0, body, -1.0
            ev_kind[m + 1], ev_body[m + 1], ev_dir[m + 1] = 1, body, 1.0
            m += 2
        else:
            ev_kind[m], ev_body[m] = (2 if mode[body] == LOWER else 4), body
            ev_dir[m] = 1.0 if mode[body] == LOWER else -1.0
            m += 1
    if overlap > 0.0 and mode[0] == FREE:
        cracked = y[0] > overlap or (y[0] == overlap and y[1] > 0.0)
        ev_kind[m], ev_body[m], ev_dir[m] = 3, 0, (-1.0 if cracked else 1.0)
        m += 1
    return m


@_jit
def _crossed(g_old, g_new, direction):
    """scipy's find_active_events for one event."""
    up = g_old <= 0.0 and g_new >= 0.0
    down = g_old >= 0.0 and g_new <= 0.0
    return (up and direction > 0.0) or (down and direction < 0.0) or ((up or down) and direction == 0.0)


@_jit
def _event_root(kind, body, ta, ga, tb, gb, h, y_old, q, seg, lower, upper, overlap, table, kc, yw):
    """Illinois root of an event function on the dense output of the step [ta, ta + h].

    Returns the bracket end on the far side of the crossing, so that after the transition the
    event function has its new sign (a released body's force points away from the stop).
    """
    if ga == 0.0:
        return ta
    t0 = ta
    a, fa, b, fb = ta, ga, tb, gb
    side = 0
    for _ in range(200):
        if b - a <= 4.0 * _EPS * max(abs(a), abs(b), 1.0):
            break
        c = b if fb == fa else (a * fb - b * fa) / (fb - fa)
        if not (a < c < b):
            c = 0.5 * (a + b)
        _dense(c, t0, h, y_old, q, yw)
        fc = _event_value(kind, body, c, yw, seg, lower, upper, overlap, table, kc)
        if fc == 0.0:
            return c
        if fc * fb > 0.0:
            b, fb = c, fc
            if side == -1:
                fa *= 0.5
            side = -1
        else:
            a, fa = c, fc
            if side == 1:
                fb *= 0.5
            side = 1
    return b


@_jit
def _push_event(ev_t, ev_c, nev, t, code):
    if nev == len(ev_t):
        new_t = np.empty(2 * len(ev_t))
        new_c = np.empty(2 * len(ev_c), dtype=np.int64)
        new_t[:nev] = ev_t
        new_c[:nev] = ev_c
        ev_t, ev_c = new_t, new_c
    ev_t[nev] = t
    ev_c[nev] = code
    return ev_t, ev_c, nev + 1


@_jit
def _settle(n_rpm, y, t, mode, skip, lower, upper, table, kc, ev_t, ev_c, nev):
    """solver._Modes.settle: hold a body at a stop while its force pushes into it; log changes."""
    f_s, f_r = _static(n_rpm, y, table, kc)
    changed = False
    for body in range(2):
        if skip[body]:
            continue
        force = f_s if body == 0 else f_r
        old = mode[body]
        new = _settled_mode(y[2 * body], y[2 * body + 1], force, lower[body], upper[body])
        if new != old:
            mode[body] = new
            ev_t, ev_c, nev = _push_event(ev_t, ev_c, nev, t, _event_code(body, _transition_kind(old, new)))
            changed = True
    return changed, ev_t, ev_c, nev


@_jit
def _transition(y, t, n_rpm, mode, fired, m_ev, ev_kind, ev_body, skip, lower, upper, table, kc,
                ev_t, ev_c, nev):
    """solver._at_event: snap bodies that reached a stop, release those whose force reversed, settle."""
    skip[0] = skip[1] = False
    for e in range(m_ev):
        if fired[e]:
            body = ev_body[e]
            if ev_kind[e] == 0:
                y[2 * body], y[2 * body + 1] = lower[body], 0.0
            elif ev_kind[e] == 1:
                y[2 * body], y[2 * body + 1] = upper[body], 0.0
            elif ev_kind[e] == 2 or ev_kind[e] == 4:
                skip[body] = True
    for e in range(m_ev):
        if fired[e] and ev_kind[e] == 3:
            ev_t, ev_c, nev = _push_event(ev_t, ev_c, nev, t, _event_code(0, CRACK_OPEN if y[1] > 0.0 else CRACK_CLOSE))
    for body in range(2):
        if skip[body]:
            kind = _transition_kind(mode[body], FREE)
            mode[body] = FREE
            ev_t, ev_c, nev = _push_event(ev_t, ev_c, nev, t, _event_code(body, kind))
    _, ev_t, ev_c, nev = _settle(n_rpm, y, t, mode, skip, lower, upper, table, kc, ev_t, ev_c, nev)
    return ev_t, ev_c, nev


@_jit
def _grown(a, n):
    """A copy of a's first n rows in an array with twice its rows."""
    new = np.empty((2 * a.shape[0],) + a.shape[1:], dtype=a.dtype)
    new[:n] = a[:n]
    return new


@_jit
def _release(*owners):
    """Nothing: a call that keeps ``owners`` alive up to this point (see _borrowed)."""
    return len(owners)


@_jit
def _read_clock():
    with numba.objmode(now="float64"):
        now = time.perf_counter()
    return now


# -- the whole run -----------------------------------------------------------------------------
# the functions that loop over the states: compiled once per state count, with _N a constant
_STATE_DEPENDENT = ("_fun", "_static", "_num_jac", "_scale", "_rms", "_dense", "_collocation", "_initial_step",
                    "_predict", "_radau_step", "_event_value", "_event_root", "_settle", "_transition")


def _solver_namespace(n_states: int, gallery: bool = False) -> dict:
    """This module's globals with _N = n_states (_G = 1 where P_g is the last state) and its own
    compilations of the stepping functions (as _compiled_kernels does for the kernels): loops of a
    constant length, as before the fifth state, so that the four-state solver is the one it was,
    instruction for instruction."""
    namespace = dict(globals())
    namespace["_N"] = n_states
    namespace["_G"] = 1 if gallery else 0
    for name in _STATE_DEPENDENT:
        fn = globals()[name].py_func
        clone = types.FunctionType(fn.__code__, namespace, name, fn.__defaults__, fn.__closure__)
        namespace[name] = numba.njit(clone, cache=False, error_model="numpy")
    return namespace


def _build(kernels_digest: str, n_states: int, gallery: bool = False):
    """The cached entry points for n_states states (P_g the last with ``gallery``); closures over the
    kernels' digest and the state layout, so that the cache follows them."""

    def run(kc, table, seg_t0, seg_t1, seg_n0, seg_n1, seg_T0, seg_T1, grid, rtol, atol, typ, lower, upper, overlap,
            max_step, wall_limit_s, max_events, max_zero_restarts, fractions, y0):
        """Integrate all segments from y0; returns grid states, steps, samples, events, status and counters."""
        _d = kernels_digest  # noqa: F841  (part of the cache key, see _build)
        _n = n_states  # noqa: F841
        _g = gallery  # noqa: F841
        n_grid = len(grid)
        nst = _N
        out_owned = np.full((n_grid, nst), np.nan)
        # The stepping loop works on views without a reference count (see _borrowed) of
        # arrays that outlive it: the caller's inputs and four buffers released at the return.
        table, grid, atol, typ = _borrowed(table), _borrowed(grid), _borrowed(atol), _borrowed(typ)
        lower, upper, fractions, out = _borrowed(lower), _borrowed(upper), _borrowed(fractions), _borrowed(out_owned)
        fbuf, cbuf = np.zeros(_FLOAT_WORK), np.zeros(_COMPLEX_WORK, dtype=np.complex128)
        ibuf, bbuf = np.zeros(_INT_WORK, dtype=np.int64), np.zeros(_BOOL_WORK, dtype=np.bool_)
        fb, cb, ib, bb = _borrowed(fbuf), _borrowed(cbuf), _borrowed(ibuf), _borrowed(bbuf)
        # consecutive views of the buffers, sized for nst states (4, or 5 with the chamber's P2)
        n2, n3 = nst * nst, 3 * nst
        y, y_new, y_old = fb[0:nst], fb[nst:2 * nst], fb[2 * nst:3 * nst]
        f_cur, f_new, yw = fb[3 * nst:4 * nst], fb[4 * nst:5 * nst], fb[5 * nst:6 * nst]
        o = 6 * nst
        jac, lu_r = fb[o:o + n2].reshape((nst, nst)), fb[o + n2:o + 2 * n2].reshape((nst, nst))
        o += 2 * n2
        z, q, q_new = (fb[o:o + n3].reshape((3, nst)), fb[o + n3:o + 2 * n3].reshape((nst, 3)),
                       fb[o + 2 * n3:o + 3 * n3].reshape((nst, 3)))
        o += 3 * n3
        wk = (fb[o:o + n3].reshape((3, nst)), fb[o + n3:o + 2 * n3].reshape((3, nst)),
              fb[o + 2 * n3:o + 2 * n3 + nst], fb[o + 2 * n3 + nst:o + 2 * n3 + 2 * nst],
              fb[o + 2 * n3 + 2 * nst:o + 2 * n3 + 3 * nst], fb[o + 2 * n3 + 3 * nst:o + 2 * n3 + 4 * nst],
              fb[o + 2 * n3 + 4 * nst:o + 2 * n3 + 5 * nst], cb[n2:n2 + nst])
        o += 2 * n3 + 5 * nst
        seg, ev_dir, g_old, g_new, ctl = fb[o:o + 5], fb[o + 5:o + 10], fb[o + 10:o + 15], fb[o + 15:o + 20], \
            fb[o + 20:o + 28]
        lu_c = cb[0:n2].reshape((nst, nst))
        piv_r, piv_c = ib[0:nst], ib[nst:2 * nst]
        mode, ev_kind, ev_body = ib[2 * nst:2 * nst + 2], ib[2 * nst + 2:2 * nst + 7], ib[2 * nst + 7:2 * nst + 12]
        held, skip, fired, flg = bb[0:2], bb[2:4], bb[4:9], bb[9:12]
        step_t_owned, step_y_owned = np.empty(1024), np.empty((1024, nst))
        smp_t_owned, smp_y_owned = np.empty(4096), np.empty((4096, nst))
        step_t, step_y, smp_t, smp_y = (_borrowed(step_t_owned), _borrowed(step_y_owned), _borrowed(smp_t_owned),
                                        _borrowed(smp_y_owned))
        y[:] = y0
        step_t[0], smp_t[0] = 0.0, 0.0
        step_y[0, :] = y0
        smp_y[0, :] = y0
        ns = nsm = 1
        ev_t, ev_c = np.empty(64), np.empty(64, dtype=np.int64)
        nev = 0
        ctl[_H], ctl[_H_STAB], ctl[_FACCON] = -1.0, np.inf, 1.0

        newton_tol = max(10.0 * _EPS / rtol, min(0.03, rtol ** 0.5))
        status, t_stop = 0, 0.0
        nsteps = n_restarts = zero_runs = 0
        wall0 = _read_clock() if wall_limit_s > 0.0 else 0.0
        gi = 0
        nseg = len(seg_t0)
        seg[0], seg[3] = 0.0, seg_T0[0]
        _, ev_t, ev_c, nev = _settle(seg_n0[0], y, 0.0, mode, skip, lower, upper, table, _at(seg, 0.0, kc), ev_t,
                                     ev_c, nev)
        need_jac = True
        h_first = -1.0
        t_sol = h_sol = 0.0

        for s in range(nseg):
            t_a, t_b = seg_t0[s], seg_t1[s]
            seg[0], seg[1], seg[2] = t_a, seg_n0[s], (seg_n1[s] - seg_n0[s]) / (t_b - t_a)
            seg[3], seg[4] = seg_T0[s], (seg_T1[s] - seg_T0[s]) / (t_b - t_a)
            skip[0] = skip[1] = False
            changed, ev_t, ev_c, nev = _settle(seg_n0[s], y, t_a, mode, skip, lower, upper, table, _at(seg, t_a, kc),
                                               ev_t, ev_c, nev)
            need_jac = need_jac or changed or (s > 0 and (seg_n0[s] != seg_n1[s - 1] or seg_T0[s] != seg_T1[s - 1]))
            # a knot kinks the speed and starts a short transient: begin near the step that the
            # last knot needed instead of shrinking the carried-over step by rejections
            if h_first > 0.0:
                ctl[_H] = min(ctl[_H], _KNOT_GROWTH * h_first)
            h_first = -1.0
            t = t_a
            t_restart = t_a
            fresh = True
            while t < t_b:
                held[0], held[1] = mode[0] != FREE, mode[1] != FREE
                if fresh:  # (re)start: derivative, Jacobian if the modes changed, event values
                    _fun(t, y, f_cur, seg, held, table, kc)
                    ctl[_NFEV] += 1
                    if need_jac:
                        _num_jac(t, y, f_cur, jac, seg, held, table, kc, typ, ctl, yw, wk[3])
                        need_jac = False
                        flg[_JAC_CURRENT] = True
                        flg[_LU_VALID] = False
                    if ctl[_H] <= 0.0:
                        ctl[_H] = _initial_step(t, y, f_cur, t_b, max_step, rtol, atol, seg, held, table, kc,
                                                ctl, yw, wk[3])
                    m_ev = _active_events(mode, overlap, y, ev_kind, ev_body, ev_dir)
                    for e in range(m_ev):
                        g_old[e] = _event_value(ev_kind[e], ev_body[e], t, y, seg, lower, upper, overlap,
                                                table, kc)
                    ctl[_H_OLD] = ctl[_ERR_OLD] = -1.0
                    flg[_HAVE_SOL] = False
                    fresh = False
                elif t - ctl[_T_JAC] > _JAC_MAX_AGE_S:  # a stale Jacobian could hide an unstable mode
                    _num_jac(t, y, f_cur, jac, seg, held, table, kc, typ, ctl, yw, wk[3])
                    flg[_JAC_CURRENT] = True
                    flg[_LU_VALID] = False

                ok, t_new, h = _radau_step(t, t_b, y, f_cur, seg, held, table, kc, rtol, atol, typ, max_step,
                                           newton_tol, ctl, flg, t_sol, h_sol, y_old, q, jac, lu_r, piv_r,
                                           lu_c, piv_c, z, y_new, f_new, q_new, wk)
                if not ok:
                    status, t_stop = -1, t
                    break
                nsteps += 1
                # the clock right after the step, before any branch below can skip it (events,
                # restarts): a run past its wall-time limit stops within _WALL_CHECK_STEPS steps
                if wall_limit_s > 0.0 and nsteps % _WALL_CHECK_STEPS == 1 and _read_clock() - wall0 > wall_limit_s:
                    status, t_stop = -2, t
                    break
                if h_first < 0.0:
                    h_first = h

                # events in (t, t_new]: the earliest root; every event crossed by then fires
                t_end = t_new
                crossing = False
                for e in range(m_ev):
                    g_new[e] = _event_value(ev_kind[e], ev_body[e], t_new, y_new, seg, lower, upper, overlap,
                                            table, kc)
                    if _crossed(g_old[e], g_new[e], ev_dir[e]):
                        crossing = True
                        t_end = min(t_end, _event_root(ev_kind[e], ev_body[e], t, g_old[e], t_new, g_new[e], h,
                                                       y, q_new, seg, lower, upper, overlap, table, kc, yw))
                event = False
                if crossing:
                    _dense(t_end, t, h, y, q_new, y_new)  # y_new: the state at the event
                    for e in range(m_ev):
                        g = _event_value(ev_kind[e], ev_body[e], t_end, y_new, seg, lower, upper, overlap,
                                         table, kc)
                        fired[e] = _crossed(g_old[e], g, ev_dir[e])
                        event = event or fired[e]

                # outputs on the grid and the accepted step
                last = s == nseg - 1 and not event and t_end >= t_b
                while gi < n_grid and (grid[gi] < t_end or (last and grid[gi] <= t_end)):
                    if grid[gi] >= t:
                        _dense(grid[gi], t, h, y, q_new, yw)
                        out[gi, :] = yw
                    gi += 1
                if ns == len(step_t):
                    step_t_owned, step_y_owned = _grown(step_t_owned, ns), _grown(step_y_owned, ns)
                    step_t, step_y = _borrowed(step_t_owned), _borrowed(step_y_owned)
                if nsm + len(fractions) >= len(smp_t):
                    smp_t_owned, smp_y_owned = _grown(smp_t_owned, nsm), _grown(smp_y_owned, nsm)
                    smp_t, smp_y = _borrowed(smp_t_owned), _borrowed(smp_y_owned)
                step_t[ns] = t_end
                step_y[ns, :] = y_new
                ns += 1
                for f in fractions:  # the dense output inside the step, for the metrics
                    smp_t[nsm] = t + f * (t_end - t)
                    _dense(smp_t[nsm], t, h, y, q_new, smp_y[nsm])
                    nsm += 1
                smp_t[nsm] = t_end
                smp_y[nsm, :] = y_new
                nsm += 1

                if event:
                    zero_runs = zero_runs + 1 if t_end - t_restart <= 1e-12 * max(1.0, t_b) else 0
                    n_restarts += 1
                    if zero_runs > max_zero_restarts or n_restarts > max_events:
                        status, t_stop = -3, t_end
                        break
                    y[:] = y_new
                    ev_t, ev_c, nev = _transition(y, t_end, seg[1] + seg[2] * (t_end - seg[0]), mode, fired, m_ev,
                                                  ev_kind, ev_body, skip, lower, upper, table, _at(seg, t_end, kc),
                                                  ev_t, ev_c, nev)
                    # restart with the step as taken up to the event (the reference's first_step), not
                    # the one proposed for the whole step: a body snapped onto a stop whose force still
                    # points away is left free, and the cubic of a step far longer than its lift-off
                    # dives below the stop at once -- the same hit again, ~1e-11 s later, each time
                    ctl[_H] = min(ctl[_H], t_end - t)
                    t = t_restart = t_end
                    fresh = need_jac = True
                else:
                    y_old[:] = y
                    y[:] = y_new
                    f_cur[:] = f_new
                    q[:, :] = q_new
                    g_old[:m_ev] = g_new[:m_ev]
                    t_sol, h_sol = t, h
                    flg[_HAVE_SOL] = True
                    t = t_new
            if status != 0:
                break
        if status == 0:  # the run ended on an event at its last instant: the state after it
            while gi < n_grid:
                out[gi, :] = y
                gi += 1
        nfev = int(ctl[_NFEV])
        _release(fbuf, cbuf, ibuf, bbuf)  # the last use of the buffers: no view is read after this
        return (out_owned, step_t_owned[:ns].copy(), step_y_owned[:ns].copy(), smp_t_owned[:nsm].copy(),
                smp_y_owned[:nsm].copy(), ev_t[:nev].copy(), ev_c[:nev].copy(), status, t_stop, nsteps, nfev)

    namespace = _solver_namespace(n_states, gallery)
    run = numba.njit(types.FunctionType(run.__code__, namespace, "run", None, run.__closure__), cache=True,
                     error_model="numpy")

    @numba.njit(cache=True, error_model="numpy")
    def points(kc, table, speed_rpm, states, temps):
        """kernels.frame_point of each row (kernels.FRAME_POINT_FIELDS order); NaN rows stay NaN.

        ``temps``: the oil temperature of each row [degC], read when the temperature varies."""
        _ = kernels_digest  # noqa: F841
        n = len(speed_rpm)
        res = np.full((n, _N_FIELDS), np.nan)
        table, speed_rpm, states, out = _borrowed(table), _borrowed(speed_rpm), _borrowed(states), _borrowed(res)
        temps = _borrowed(temps)
        nc = 1 if kc.chamber != 0.0 else 0
        # the pressure states given (P2, P_g): the frame point of those states, else the algebraic one
        full = states.shape[1] > 4 and states.shape[1] == 4 + nc + (1 if kc.gallery != 0.0 else 0)
        gallery = full and kc.gallery != 0.0
        chamber = full and nc == 1 and not gallery
        for i in range(n):
            if math.isfinite(speed_rpm[i]) and math.isfinite(states[i, 0]) and math.isfinite(states[i, 2]):
                k_i = _k_at_temperature(temps[i], kc) if kc.oil_varies != 0.0 else kc
                if gallery:
                    r = _k_frame_point_gallery(speed_rpm[i], states[i, 0], states[i, 2],
                                               states[i, 4] if nc == 1 else 0.0, states[i, 4 + nc], table, k_i)
                elif chamber:
                    r = _k_frame_point_chamber(speed_rpm[i], states[i, 0], states[i, 2], states[i, 4], table, k_i)
                else:
                    r = _k_frame_point(speed_rpm[i], states[i, 0], states[i, 2], table, k_i)
                for j in range(_N_FIELDS):
                    out[i, j] = r[j]
        return res

    return run, points


_run, _points = _build(KERNELS_DIGEST, 4)
_run_chamber, _ = _build(KERNELS_DIGEST, 5)   # chamber.compressible: P2 the fifth state
_run_gallery, _ = _build(KERNELS_DIGEST, 5, True)            # gallery.volume: P_g the fifth state
_run_chamber_gallery, _ = _build(KERNELS_DIGEST, 6, True)    # both: P2 the fifth, P_g the sixth


# -- static equilibria, compiled ---------------------------------------------------------------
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


def jacobian(system: PumpSystem, engine_speed_rpm: float, y, step) -> np.ndarray:
    """d(rhs)/dy of the system's n states at y, no body held (model.stability.jacobian, compiled):
    central differences with state j stepped by ``step[j]``; the same floats as the Python one."""
    y = np.ascontiguousarray(y, dtype=float)
    if len(y) != system.n_states:
        raise ValueError(f"jacobian: a state of {len(y)} values for a system of {system.n_states} states")
    return _jacobian(system.float_constants, np.asarray(system.table, dtype=float), float(engine_speed_rpm), y,
                     np.ascontiguousarray(step, dtype=float))


def equilibria(system: PumpSystem, speeds_rpm, xtol: float, rtol: float, maxiter: int):
    """(x_s, x_r, found) at the static equilibrium of each speed, compiled (model.steady.equilibrium's
    root finds on the compiled kernels); ``found`` False where the Python path must decide."""
    speeds = np.ascontiguousarray(np.atleast_1d(np.asarray(speeds_rpm, dtype=float)))
    x_s, x_r, status = _equilibria(system.float_constants, np.asarray(system.table, dtype=float), speeds,
                                   float(system.upper[0]), float(system.upper[1]), float(xtol), float(rtol),
                                   int(maxiter))
    return x_s, x_r, status == _EQ_OK


def _segments(profile: SpeedProfile):
    """profile.segments() as six arrays (t_start, t_end, n_start, n_end, T_start, T_end); the
    temperatures are 0 for a profile without them (the constants then do not read them)."""
    t, n = profile.times_s, profile.speeds_rpm
    temp = profile.temperatures_c if profile.temperatures_c is not None else np.zeros_like(t)
    keep = t[1:] > t[:-1]
    return (t[:-1][keep].copy(), t[1:][keep].copy(), n[:-1][keep].copy(), n[1:][keep].copy(),
            temp[:-1][keep].copy(), temp[1:][keep].copy())


def operating_points(system: PumpSystem, engine_speed_rpm, states, temperature_c=None) -> OperatingPoint:
    """The operating point of each row of states (n x 4): :func:`kernels.frame_point`, compiled, in a loop.

    The one way arrays of outputs are computed (the output frame of both solvers, the steady
    curves, the metrics' dense samples), so they are the integrated equations themselves.  Rows
    of the system's n_states > 4 states carry P2 (chamber on: :func:`kernels.frame_point_chamber`,
    and the spring-chamber pressure is that state) and/or P_g (gallery volume:
    :func:`kernels.frame_point_gallery`, and the gallery pressure is that state); rows of 4 give
    the algebraic point.
    ``temperature_c``: the oil temperature of each row [degC], needed when the system's oil
    temperature varies (PumpSystem(..., temperature_varies=True)).
    """
    states = np.asarray(states, dtype=float)
    full = states.ndim == 2 and states.shape[-1] == system.n_states > 4
    width = system.n_states if full else 4
    states = np.ascontiguousarray(states.reshape(-1, width))
    speed = np.array(np.broadcast_to(np.asarray(engine_speed_rpm, dtype=float), (len(states),)))
    if system.temperature_varies and temperature_c is None:
        raise ValueError("operating_points: the oil temperature varies; give temperature_c of each row")
    temps = np.array(np.broadcast_to(np.asarray(0.0 if temperature_c is None else temperature_c, dtype=float),
                                     (len(states),)))
    r = _points(system.float_constants, np.asarray(system.table, dtype=float), speed, states, temps)
    qp, qc, qe, pg, p1, dpo, h, e, v, ratio, ql, qr, eta, nu, qf = r.T
    return OperatingPoint(engine_speed_rpm=speed, pump_flow_m3s=qp, engine_flow_m3s=qe, control_flow_m3s=qc,
                          gallery_pressure_pa=pg, outlet_pressure_pa=p1,
                          spring_chamber_pressure_pa=states[:, 4].copy() if full and system.chamber else p1 - dpo,
                          orifice_dp_pa=dpo, valve_opening_m=h, eccentricity_m=e,
                          valve_window_velocity_ms=v, valve_window_bernoulli_ratio=ratio, leakage_flow_m3s=ql,
                          relief_flow_m3s=qr, volumetric_efficiency=eta, oil_viscosity_m2s=nu,
                          gallery_inflow_m3s=qf)


def integrate_fast(system: PumpSystem, profile: SpeedProfile, output_rate_hz: float = 10.0,
                   options: SolverOptions | None = None) -> Trajectory:
    """Integrate like :func:`model.solver.integrate` (same inputs, stop semantics and Trajectory), compiled.

    ``options`` defaults to :data:`DEFAULT_OPTIONS`; ``method`` is ignored (always Radau IIA(5));
    ``rtol``, ``atol_pu``, ``max_step_s`` (at most ``_MAX_STEP_S``), ``wall_time_limit_s``,
    ``max_events`` and ``max_zero_length_restarts`` mean what they mean there (velocity errors
    weighted as in the module docstring).
    """
    wall0 = time.perf_counter()
    options = DEFAULT_OPTIONS if options is None else options
    grid = output_grid(profile.duration_s, output_rate_hz)
    seg_t0, seg_t1, seg_n0, seg_n1, seg_T0, seg_T1 = _segments(profile)
    atol = _atol(system, options.atol_pu)
    rtol = max(float(options.rtol), 1000.0 * _EPS)  # scipy's floor for Radau
    typ = _atol(system, 1.0)
    wall = -1.0 if options.wall_time_limit_s is None else float(options.wall_time_limit_s)
    run = ((_run_chamber_gallery if system.chamber else _run_gallery) if system.gallery
           else (_run_chamber if system.chamber else _run))
    out, step_t, step_y, smp_t, smp_y, ev_t, ev_c, status, t_stop, nsteps, nfev = run(
        system.float_constants, np.asarray(system.table, dtype=float), seg_t0, seg_t1, seg_n0, seg_n1, seg_T0, seg_T1,
        grid, rtol,
        atol, typ, np.asarray(system.lower, dtype=float), np.asarray(system.upper, dtype=float),
        float(system.pump.spool.overlap), min(float(options.max_step_s), _MAX_STEP_S), wall,
        int(options.max_events), int(options.max_zero_length_restarts), _FRACTIONS,
        system.initial_state(seg_n0[0], seg_T0[0]))
    status = Status(int(status))
    if status == Status.OK:
        message = "ok"
    elif status == Status.FAILED:
        message = f"integration failed at t={t_stop:.6g} s: required step size is less than spacing between numbers"
    elif status == Status.TIMEOUT:
        message = f"wall-time limit {options.wall_time_limit_s:g} s reached at t={t_stop:.6g} s"
    else:
        message = f"too many stop events near t={t_stop:.6g} s"
    return Trajectory(time_s=grid, states=out, step_time_s=step_t, step_states=step_y,
                      events=tuple((float(t), Event(int(c))) for t, c in zip(ev_t, ev_c)),
                      success=status == Status.OK, status=status, message=message, nsteps=int(nsteps),
                      nfev=int(nfev), wall_time_s=time.perf_counter() - wall0,
                      grid_operating_point=operating_points(system, profile.speed(grid), out,
                                                            _temperatures(system, profile, grid)),
                      sample_time_s=smp_t, sample_states=smp_y,
                      sample_operating_point=operating_points(system, profile.speed(smp_t), smp_y,
                                                              _temperatures(system, profile, smp_t)))


def _temperatures(system: PumpSystem, profile: SpeedProfile, t):
    """The profile's oil temperature at times t when the system's varies, else None."""
    return profile.temperature(t) if system.temperature_varies else None
