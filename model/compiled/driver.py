"""The compiled integrator's driver: Radau IIA(5) in numba, with end stops and profile knots as events.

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

The parts, one module each of :mod:`model.compiled`: ``kernels_jit`` (the kernels and stop rules
compiled), ``linalg`` (LU), ``radau`` (one step), ``events`` (event functions, roots, stop
transitions), this driver (the segments, the outputs, the statuses: :func:`integrate_fast`),
``points`` (the operating points of many states) and ``equilibria`` (the static equilibria and
the stability Jacobian).

Compiled code is cached on disk (``cache=True``; ``NUMBA_CACHE_DIR`` chooses where).  numba keys
a cache entry on the file that defines the function only, so the entry points are closures over
a digest of the sources they are made of (:data:`model.compiled.kernels_jit.KERNELS_DIGEST`):
editing the physics or the method invalidates them.  Everything is single-threaded and
deterministic.
"""
from __future__ import annotations

import time
import types

import numba
import numpy as np

from ..integration import FAST_OPTIONS, SAMPLE_FRACTIONS, SolverOptions, Trajectory, _atol, output_grid
from ..profiles import SpeedProfile
from ..stops import FREE, Event, Status
from ..system import PumpSystem, operating_points
from . import events, radau
from .events import _active_events, _crossed, _event_root, _event_value, _settle, _transition
from .kernels_jit import KERNELS_DIGEST, _borrowed, _jit
from .radau import (_EPS, _ERR_OLD, _FACCON, _H, _H_OLD, _H_STAB, _HAVE_SOL, _JAC_CURRENT, _LU_VALID, _N, _NFEV,
                    _T_JAC, _at, _dense, _fun, _initial_step, _num_jac, _radau_step)

__all__ = ["integrate_fast", "DEFAULT_OPTIONS"]

DEFAULT_OPTIONS = FAST_OPTIONS   # the tolerances used when no options are given (model.solver)

_WALL_CHECK_STEPS = 128   # read the wall clock only every this many steps: a clock read is dear next to a step
_JAC_MAX_AGE_S = 0.5      # refresh the Jacobian (and the stability check) at least this often
_KNOT_GROWTH = 2.0
_FRACTIONS = np.array(SAMPLE_FRACTIONS, dtype=float)  # where each step's dense output is sampled
_MAX_STEP_S = 2.0         # bounds the span of one dense-output polynomial (see the docstring)

# work-buffer sizes of run() (floats, complex, ints, booleans)
# (n states: 2 n^2 + 26 n + 28 floats, n^2 + n complex, 2 n + 12 ints; sized for 6)
_FLOAT_WORK, _COMPLEX_WORK, _INT_WORK, _BOOL_WORK = 256, 42, 24, 12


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
    """The globals of the stepping modules (radau, events, this one) with _N = n_states (_G = 1 where
    P_g is the last state) and their own compilations of the stepping functions (as _compiled_kernels
    does for the kernels): loops of a constant length, as before the fifth state, so that the
    four-state solver is the one it was, instruction for instruction."""
    namespace = {**vars(radau), **vars(events), **globals()}
    namespace["_N"] = n_states
    namespace["_G"] = 1 if gallery else 0
    for name in _STATE_DEPENDENT:
        fn = namespace[name].py_func
        clone = types.FunctionType(fn.__code__, namespace, name, fn.__defaults__, fn.__closure__)
        namespace[name] = numba.njit(clone, cache=False, error_model="numpy")
    return namespace


def _build(kernels_digest: str, n_states: int, gallery: bool = False):
    """The cached solver for n_states states (P_g the last with ``gallery``); a closure over the
    sources' digest and the state layout, so that the cache follows them."""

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
    return run


_run = _build(KERNELS_DIGEST, 4)
_run_chamber = _build(KERNELS_DIGEST, 5)                 # chamber.compressible: P2 the fifth state
_run_gallery = _build(KERNELS_DIGEST, 5, True)           # gallery.volume: P_g the fifth state
_run_chamber_gallery = _build(KERNELS_DIGEST, 6, True)   # both: P2 the fifth, P_g the sixth


def _segments(profile: SpeedProfile):
    """profile.segments() as six arrays (t_start, t_end, n_start, n_end, T_start, T_end); the
    temperatures are 0 for a profile without them (the constants then do not read them)."""
    t, n = profile.times_s, profile.speeds_rpm
    temp = profile.temperatures_c if profile.temperatures_c is not None else np.zeros_like(t)
    keep = t[1:] > t[:-1]
    return (t[:-1][keep].copy(), t[1:][keep].copy(), n[:-1][keep].copy(), n[1:][keep].copy(),
            temp[:-1][keep].copy(), temp[1:][keep].copy())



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
