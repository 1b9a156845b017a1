"""Reference integration of the coupled spool/ring system with end stops and profile knots.

The stops are the thesis' saturated integrators (docs/model.md, "Equations"), implemented by mode
switching with the rules of :mod:`model.stops` (shared with the compiled solver): a body is either
*free* or *held* at a stop; a free body that reaches a stop is stopped there and held while its
static force pushes into the stop; a held body is released when that force points away by more
than its release margin.  Every switch is located as a terminal event of
``scipy.integrate.solve_ivp`` and the integration restarts from it; the speed-profile knots are
segment ends.  No clipping after the fact, no penalty spring.
"""
from __future__ import annotations

import time

import numpy as np
from scipy.integrate import solve_ivp

from . import stops
from .integration import (FAST_OPTIONS, SAMPLE_FRACTIONS, STATUS_CHATTER, STATUS_FAILED,  # noqa: F401 (re-exported)
                          STATUS_OK, STATUS_TIMEOUT, SolverOptions, Trajectory, _atol, output_grid, sample_times)
from .profiles import SpeedProfile
from .stability import jacobian
from .stops import CRACK_CLOSE, CRACK_OPEN, FREE, LOWER, RING, SPOOL, Event, settled_mode, transition_kind
from .system import PumpSystem

__all__ = ["SolverOptions", "Trajectory", "integrate", "output_grid", "SolverTimeout", "STATUS_OK", "STATUS_FAILED",
           "STATUS_TIMEOUT", "STATUS_CHATTER"]
# the options, the trajectory and the output grid live in model.integration (shared with the compiled
# solver); imported from here too, as before


class SolverTimeout(RuntimeError):
    """Raised inside the right-hand side when the wall-clock budget is spent."""


def _static_forces(system, speed_rpm: float, y: np.ndarray):
    """(F_s, F_r) at zero velocity for the state y (its P2 and P_g where they are states)."""
    if system.chamber or system.gallery:
        return system.static_forces_y(speed_rpm, y)
    return system.static_forces(speed_rpm, y[0], y[2])


class _Modes:
    """Mode bookkeeping and the transitions at an event."""

    def __init__(self, system: PumpSystem):
        self.system = system
        self.mode = [FREE, FREE]
        self.cracked = False   # spool beyond the overlap (the side of the last 'crack' event)

    def held(self):
        return tuple(m != FREE for m in self.mode)

    def pinned(self, y: np.ndarray) -> np.ndarray:
        """A copy of y with each held body exactly on its stop at rest.

        Radau's Newton iteration leaves a held body (zero rows of the right-hand side) off its
        stop by round-off (4e-34 m); settled_mode, asked at the next knot, would then release it
        and log a release and a hit 2e-9 s apart that the compiled solver, which keeps held states
        exact, does not."""
        y = y.copy()
        for body in (SPOOL, RING):
            if self.mode[body] != FREE:
                stop = self.system.lower[body] if self.mode[body] == LOWER else self.system.upper[body]
                y[2 * body], y[2 * body + 1] = stop, 0.0
        return y

    def settle(self, speed_rpm: float, y: np.ndarray, t: float, events: list, skip=(), system=None) -> None:
        """At a stop position with zero velocity: hold the body if its force pushes into the stop.

        ``system``: the system at this instant (its oil temperature), else the modes' own."""
        sys_ = self.system if system is None else system
        f = _static_forces(sys_, speed_rpm, y)
        for body in (SPOOL, RING):
            if body in skip:
                continue
            old = self.mode[body]
            new = settled_mode(y[2 * body], y[2 * body + 1], f[body], sys_.lower[body], sys_.upper[body])
            if new != old:
                self.mode[body] = new
                events.append((t, Event.of(body, transition_kind(old, new))))


def _event_functions(system: PumpSystem, modes: _Modes, speed, system_at=None):
    """Terminal events for the current modes; each returns its body index via ``.body``.

    ``system_at(t)``: the system at time t (a varying oil temperature), else ``system``."""
    fns = []
    system_at = system_at or (lambda t: system)
    for body in (SPOOL, RING):
        lo, hi, m = system.lower[body], system.upper[body], modes.mode[body]
        i = 2 * body
        if m == FREE:
            def g_lo(t, y, i=i, lo=lo, hi=hi):
                return stops.stop_event_value(False, y[i], lo, hi)
            def g_hi(t, y, i=i, lo=lo, hi=hi):
                return stops.stop_event_value(True, y[i], lo, hi)
            g_lo.direction, g_hi.direction = -1.0, 1.0
            g_lo.body = g_hi.body = body
            g_lo.kind, g_hi.kind = "lower", "upper"
            fns += [g_lo, g_hi]
        else:  # released when the force exceeds the margin away from the stop
            def g_force(t, y, body=body, m=m, margin=system.release_margin[body]):
                forces = _static_forces(system_at(t), speed(t), y)
                return stops.release_event_value(float(forces[body]), m, margin)
            g_force.direction = 1.0 if m == LOWER else -1.0
            g_force.body, g_force.kind = body, "release"
            fns.append(g_force)
    overlap = system.pump.spool.overlap
    if overlap > 0.0 and modes.mode[SPOOL] == FREE:
        def g_crack(t, y):
            return y[0] - overlap
        # only the crossing back: restarting on the root, the event function is ~0 on either
        # side and a two-way event would fire again at the same instant (zero-length restarts)
        g_crack.direction = -1.0 if modes.cracked else 1.0
        g_crack.body, g_crack.kind = SPOOL, "crack"
        fns.append(g_crack)
    for g in fns:
        g.terminal = True
    return fns


# Radau is L-stable: with h |lambda| >> 1 it damps every mode, the unstable ones too, and glides
# along an unstable equilibrium instead of developing its limit cycle (at the default rtol 1e-6
# it does, for a spool damping of 5 N s/m on a 10 s ramp 700 -> 4000 rpm).  As in model/compiled, the step is
# capped at STABILITY_CAP / |lambda| over the unstable eigenvalues of the Jacobian (model/stops.py),
# which is re-evaluated at least every STABILITY_CHUNK_S.
STABILITY_CHUNK_S = 0.5


def stability_cap(system: PumpSystem, speed_rpm: float, y: np.ndarray, held) -> float:
    """Largest step [s] with h |lambda| <= STABILITY_CAP over the Jacobian's unstable eigenvalues
    (:func:`model.stops.stability_cap` on the central-difference Jacobian of the free states)."""
    if held[0] and held[1]:
        return np.inf
    jac = jacobian(system, float(speed_rpm), np.asarray(y, dtype=float), held)
    return float(stops.stability_cap(jac, (bool(held[0]), bool(held[1]))))


def integrate(system: PumpSystem, profile: SpeedProfile, output_rate_hz: float = 10.0,
              options: SolverOptions = SolverOptions()) -> Trajectory:
    """Integrate the coupled system over the profile from rest at maximum eccentricity.

    Initial state: spool closed on its lower stop, ring at x_r = 0 (e = e_max), both at rest
    (:meth:`PumpSystem.initial_state`: with the chamber on, P2 at the split of that point; with the
    gallery volume, P_g at the gallery law's pressure there).
    """
    wall0 = time.perf_counter()
    deadline = None if options.wall_time_limit_s is None else wall0 + options.wall_time_limit_s
    grid = output_grid(profile.duration_s, output_rate_hz)
    segments = list(profile.segments())
    varies = system.temperature_varies
    temps = profile.temperatures_c if varies else None
    knots = profile.times_s
    if varies:
        keep = np.flatnonzero(knots[1:] > knots[:-1])   # the same pieces as profile.segments()
        seg_temps = [(float(temps[i]), float(temps[i + 1])) for i in keep]
    at0 = system.at_temperature(float(temps[0])) if varies else system
    y = at0.initial_state(segments[0][2]) if (system.chamber or system.gallery) else np.zeros(4)
    out = np.full((len(grid), len(y)), np.nan)
    step_t, step_y, events = [np.array([0.0])], [y[None, :].copy()], []
    smp_t, smp_y = [np.array([0.0])], [y[None, :].copy()]
    atol = _atol(system, options.atol_pu)
    modes = _Modes(system)
    n_restarts = nfev = nsteps = zero_runs = 0
    last_h = None
    status, message = STATUS_OK, "ok"
    modes.settle(segments[0][2], y, 0.0, events, system=at0)
    try:
        for s_index, (t_a, t_b, n_a, n_b) in enumerate(segments):
            slope = (n_b - n_a) / (t_b - t_a)

            def speed(t, t_a=t_a, n_a=n_a, slope=slope):
                return n_a + slope * (t - t_a)

            if varies:   # the oil temperature, linear over the piece like the speed
                temp_a, temp_b = seg_temps[s_index]

                def at(t, t_a=t_a, temp_a=temp_a, temp_slope=(temp_b - temp_a) / (t_b - t_a)):
                    return system.at_temperature(temp_a + temp_slope * (t - t_a))
            else:
                def at(t):
                    return system

            t = t_a
            modes.settle(n_a, y, t_a, events, system=at(t_a))  # a jump in speed can reverse a held body's force
            while t < t_b:
                held = modes.held()

                def fun(tt, yy, held=held, speed=speed, at=at):
                    if deadline is not None and time.perf_counter() > deadline:
                        raise SolverTimeout
                    return at(tt).rhs(speed(tt), yy, held)

                event_fns = _event_functions(system, modes, speed, at)
                # unstable modes: a chunk of at most STABILITY_CHUNK_S with the step capped by the
                # Jacobian's unstable eigenvalues at its start (see stability_cap)
                t_c = min(t_b, t + STABILITY_CHUNK_S)
                if t_b - t_c < 1e-9 * STABILITY_CHUNK_S:
                    t_c = t_b
                max_step = min(options.max_step_s, stability_cap(at(t), speed(t), y, held))
                extra = {}
                if system.chamber or system.gallery:   # the P2, P_g rows couple to a held body's constant states:
                    # the Jacobian without their columns, so that the LU cannot mix them in (model/compiled)
                    def jac(tt, yy, held=held, speed=speed, at=at):
                        m = jacobian(at(tt), speed(tt), yy, held)
                        for body in (SPOOL, RING):
                            if held[body]:
                                m[:, 2 * body:2 * body + 2] = 0.0
                        return m
                    extra["jac"] = jac
                try:
                    sol = solve_ivp(fun, (t, t_c), y, method=options.method, rtol=options.rtol, atol=atol,
                                       events=event_fns, dense_output=True, max_step=max_step,
                                       first_step=None if last_h is None else min(last_h, t_c - t, max_step),
                                       **extra)
                except (ValueError, ArithmeticError, np.linalg.LinAlgError) as err:
                    # a non-finite Jacobian (scipy's LU refuses it) or state (the kernels' table index
                    # of a NaN eccentricity): a numerical failure is a result, as in model/compiled
                    status = STATUS_FAILED
                    message = f"integration failed at t={t:.6g} s: {type(err).__name__}: {str(err)[:200]}"
                    raise StopIteration from None
                nfev += sol.nfev
                nsteps += max(len(sol.t) - 1, 0)
                if sol.status == -1:
                    status, message = STATUS_FAILED, f"integration failed at t={t:.6g} s: {sol.message}"
                    raise StopIteration
                t_end = float(sol.t[-1])
                mask = (grid >= t) & ((grid < t_end) | ((t_end >= t_b) & (grid <= t_end)))
                if mask.any():
                    out[mask] = sol.sol(grid[mask]).T
                step_t.append(sol.t[1:])
                step_y.append(sol.y[:, 1:].T)
                if len(sol.t) > 1:
                    ts = sample_times(sol.t)
                    ys = sol.sol(ts).T
                    ys[len(SAMPLE_FRACTIONS)::len(SAMPLE_FRACTIONS) + 1] = sol.y[:, 1:].T  # the ends as accepted
                    smp_t.append(ts)
                    smp_y.append(ys)
                y = modes.pinned(sol.y[:, -1])
                if len(sol.t) > 2:  # carry the step size over a restart (last step may be cut short)
                    last_h = float(sol.t[-2] - sol.t[-3]) if sol.status == 0 and len(sol.t) > 3 else float(sol.t[-1] - sol.t[-2])
                if sol.status == 1:  # an event: apply the stop/release transition
                    zero_runs = zero_runs + 1 if t_end - t <= 1e-12 * max(1.0, t_b) else 0
                    n_restarts += 1
                    if zero_runs > options.max_zero_length_restarts or n_restarts > options.max_events:
                        status, message = STATUS_CHATTER, f"too many stop events near t={t_end:.6g} s"
                        raise StopIteration
                    fired = [g for g, te in zip(event_fns, sol.t_events) if len(te)]
                    y = _at_event(at(t_end), modes, speed(t_end), y, t_end, events, fired)
                t = t_end
    except SolverTimeout:
        status = STATUS_TIMEOUT
        message = f"wall-time limit {options.wall_time_limit_s:g} s reached at t={t:.6g} s"
    except StopIteration:
        pass
    return Trajectory(time_s=grid, states=out, step_time_s=np.concatenate(step_t),
                      step_states=np.concatenate(step_y), sample_time_s=np.concatenate(smp_t),
                      sample_states=np.concatenate(smp_y), events=tuple(events), success=status == STATUS_OK,
                      status=status, message=message, nsteps=nsteps, nfev=nfev,
                      wall_time_s=time.perf_counter() - wall0)


def _at_event(system: PumpSystem, modes: _Modes, speed_rpm: float, y: np.ndarray, t: float, events,
              fired) -> np.ndarray:
    """Apply the transitions of the events that fired at t.

    A body that reached a stop is snapped onto it with zero velocity (then held or not by the
    sign of its force); a held body whose force reversed is released.
    """
    y = y.copy()
    released = []
    for g in fired:
        i = 2 * g.body
        if g.kind == "lower":
            y[i], y[i + 1] = system.lower[g.body], 0.0
        elif g.kind == "upper":
            y[i], y[i + 1] = system.upper[g.body], 0.0
        elif g.kind == "release":
            released.append(g.body)
    for g in fired:
        if g.kind == "crack":   # the side the spool is on now (model/compiled reads it from the state)
            modes.cracked = g.direction > 0.0
            events.append((t, Event.of(SPOOL, CRACK_OPEN if modes.cracked else CRACK_CLOSE)))
    for body in released:
        kind = transition_kind(modes.mode[body], FREE)
        modes.mode[body] = FREE
        events.append((t, Event.of(body, kind)))
    modes.settle(speed_rpm, y, t, events, skip=released, system=system)
    return y
