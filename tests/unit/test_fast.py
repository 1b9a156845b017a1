"""Tests of model/fast.py, the compiled Radau IIA(5) integrator with end stops and knots as events.

Where the expected values come from: numpy/LAPACK for the small linear algebra and the
eigenvalues; the vectorised :meth:`PumpSystem.operating_point` for the compiled kernels (the same
equations, so agreement to rounding); the reference solver (:func:`model.solver.integrate` at
rtol 1e-9, an independent scipy implementation of the same stop semantics) for the event
sequence and the trajectory; the definition of a saturated integrator (docs/model.md, "Equations") for what a
held body does.  The run-by-run accuracy over a whole sample is in
``tests/integration/test_fast_accuracy.py``.
"""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from model import fast, stops
from model.stops import Event
from model.params import with_overrides
from model.profiles import load_table, ramp, steps, table
from model.simulate import Scenario, simulate
from model.solver import (STATUS_CHATTER, STATUS_FAILED, STATUS_OK, STATUS_TIMEOUT, SolverOptions, integrate,
                          output_grid)
from model.system import PumpSystem

TIGHT = SolverOptions(rtol=1e-9, atol_pu=1e-12)
# through the regulation onset and back, with speed jumps at the knots: both stops of the spool
# and the lower stop of the ring are hit and left (12 events)
JUMPS = steps([0, 1, 2, 3], [1500, 2500, 1500, 2500], 4)


@pytest.fixture(scope="module")
def reference_pump(pinned_pump):
    """These solver tests keep the pump they were designed on (conftest's ``pinned_pump``): they need
    a crack inside the jumps 1500 <-> 2500 rpm and the eq-2.14 limit cycle hitting both stops,
    which the calibrated shipped set does not have."""
    return pinned_pump


@pytest.fixture(scope="module")
def reference_system(pinned_system):
    return pinned_system


@pytest.fixture(scope="module")
def jumps(reference_system):
    return (integrate(reference_system, JUMPS, 100.0, TIGHT), fast.integrate_fast(reference_system, JUMPS, 100.0))


@pytest.fixture(scope="module")
def dyno(reference_system):
    return fast.integrate_fast(reference_system, load_table(fast_profile_path()), 10.0)


def fast_profile_path():
    from pathlib import Path

    return Path(__file__).resolve().parents[2] / "configs" / "profiles" / "dyno_like_speed.csv"


def thesis_damping(pump):
    """b_s and b_r from eq 2.14 (docs/model.md, "Known behaviour of the reference set": a 200-250 Hz limit cycle)."""
    return with_overrides(pump, {"spool.damping": None, "ring.damping": None})


# -- building blocks ---------------------------------------------------------------------------
@pytest.mark.parametrize("dtype", [np.float64, np.complex128])
def test_lu_solves_like_numpy(dtype):
    rng = np.random.default_rng(3)
    for _ in range(50):
        a = rng.normal(size=(4, 4)) * 10.0 ** rng.integers(-3, 6, size=(4, 4))
        if dtype is np.complex128:
            a = a + 1j * rng.normal(size=(4, 4)) * 10.0 ** rng.integers(-3, 6, size=(4, 4))
        b = rng.normal(size=4).astype(dtype)
        lu, piv, x = a.astype(dtype), np.zeros(4, dtype=np.int64), b.copy()
        fast._lu_factor(lu, piv)
        fast._lu_solve(lu, piv, x)
        np.testing.assert_allclose(a @ x, b, rtol=1e-9, atol=1e-9 * np.abs(a).max() * np.abs(x).max())


@pytest.mark.slow
def test_stability_cap_is_half_over_the_largest_unstable_eigenvalue():
    """Expected: 0.5 / |lambda| over eigenvalues with Re > 0 (numpy.linalg.eigvals); inf if none."""
    rng = np.random.default_rng(1)
    for trial in range(400):
        jac = rng.normal(size=(4, 4)) * rng.choice([1.0, 1e2, 1e4], size=(4, 4))
        held = np.array([trial % 4 == 1, trial % 4 == 2]) if trial % 4 != 3 else np.array([True, True])
        for body in (0, 1):
            if held[body]:
                jac[2 * body:2 * body + 2] = 0.0  # a held body's derivatives are identically zero
        lam = np.linalg.eigvals(jac)
        unstable = [abs(x) for x in lam if x.real > 1e-9 * abs(x)]
        expected = stops.STABILITY_CAP / max(unstable) if unstable else np.inf
        # the same rule in both integrators: compiled (fast) and plain Python (reference)
        assert fast._stability_cap(jac, held) == pytest.approx(expected, rel=1e-6)
        assert stops.stability_cap(jac, held) == pytest.approx(expected, rel=1e-6)


def test_compiled_operating_points_match_the_python_kernels(reference_system):
    """The compiled loop over kernels.frame_point against the same kernel as plain Python, row by row."""
    from model import kernels

    rng = np.random.default_rng(5)
    n = 400
    states = np.column_stack([rng.uniform(0, 1, n) * reference_system.upper[0], np.zeros(n),
                              rng.uniform(0, 1, n) * reference_system.upper[1], np.zeros(n)])
    states[:50, 0] = 0.0  # spool shut: no control flow
    speed = rng.uniform(0.0, 4000.0, n)
    got = fast.operating_points(reference_system, speed, states)
    want = np.array([kernels.frame_point(speed[i], states[i, 0], states[i, 2], reference_system.table,
                                         reference_system.constants) for i in range(n)])
    for j, name in enumerate(kernels.FRAME_POINT_FIELDS):
        atol = 1e-9 if name.endswith("_pa") else 1e-18
        np.testing.assert_allclose(getattr(got, name), want[:, j], rtol=1e-12, atol=atol, err_msg=name)
    assert (got.control_flow_m3s[:50] == 0.0).all()


def test_operating_points_of_unreached_states_are_nan(reference_system):
    states = np.full((3, 4), np.nan)
    op = fast.operating_points(reference_system, np.full(3, 2000.0), states)
    assert np.isnan(op.gallery_pressure_pa).all()


# -- stop semantics against the reference solver -----------------------------------------------------
def test_event_sequence_matches_reference(jumps):
    ref, got = jumps
    assert [n for _, n in got.events] == [n for _, n in ref.events]
    assert len(got.events) == 12
    # at the default tolerance (rtol 1e-4) event times agree to a few microseconds
    np.testing.assert_allclose([t for t, _ in got.events], [t for t, _ in ref.events], atol=1e-5, rtol=0)


def test_trajectory_matches_reference(jumps, reference_system):
    ref, got = jumps
    stroke = np.repeat(reference_system.upper, 2)
    err = np.abs(got.states - ref.states) / stroke
    assert err[:, [0, 2]].max() < 1e-4  # positions per stroke


def _held_intervals(traj, body, end_s):
    """(start, end) of the intervals between the body's hit of a stop and its next release."""
    out, start = [], None
    for t, event in traj.events:
        if event.body != body:
            continue
        if event.is_hit:
            start = (t, "upper" if event.kind == stops.HIT_UPPER else "lower")
        elif event.kind in (stops.LEAVE_LOWER, stops.LEAVE_UPPER) and start is not None:
            out.append((start[0], t, start[1]))
            start = None
    if start is not None:
        out.append((start[0], end_s, start[1]))
    return out


@pytest.mark.parametrize("body", [0, 1])
def test_held_body_sits_exactly_on_its_stop_with_zero_velocity(jumps, reference_system, body):
    """Saturated integrator: while held, x is the stop value and v is 0, exactly (not nearly)."""
    _, got = jumps
    n_checked = 0
    for t0, t1, which in _held_intervals(got, body, JUMPS.duration_s):
        stop = reference_system.upper[body] if which == "upper" else reference_system.lower[body]
        for t, y in ((got.time_s, got.states), (got.step_time_s, got.step_states)):
            inside = (t > t0) & (t < t1)
            assert np.all(y[inside, 2 * body] == stop) and np.all(y[inside, 2 * body + 1] == 0.0)
            n_checked += inside.sum()
    assert n_checked > 100


def test_no_body_passes_a_stop(dyno, reference_system):
    """Event location on the dense output, not clipping: positions never leave [stop - 1e-9 strokes]."""
    for y in (dyno.states, dyno.step_states):
        for body in (0, 1):
            x, stroke = y[:, 2 * body], reference_system.upper[body]
            assert x.min() >= reference_system.lower[body] - 1e-9 * stroke
            assert x.max() <= reference_system.upper[body] + 1e-9 * stroke


def test_release_happens_where_the_static_force_reverses(jumps, reference_system):
    """At every 'leaves ... stop' event the held body's static force is zero (to the root's precision)."""
    _, got = jumps
    k = 0
    for t, event in got.events:
        if event.kind not in (stops.LEAVE_LOWER, stops.LEAVE_UPPER) or t in (1.0, 3.0):
            continue  # at a speed jump the force jumps through zero
        body = event.body
        i = np.flatnonzero(got.step_time_s == t)[0]
        y = got.step_states[i]
        force = reference_system.static_forces(JUMPS.speed(t), y[0], y[2])[body]
        sign = 1.0 if event.kind == stops.LEAVE_LOWER else -1.0
        assert sign * force >= -1e-9 and abs(force) < 1e-6  # [N]; preloads are ~30-70 N
        k += 1
    assert k >= 4


def test_every_profile_knot_ends_a_step(dyno):
    knots = load_table(fast_profile_path()).times_s
    assert np.isin(knots, dyno.step_time_s).all()


def test_large_steps_while_quasi_static(dyno, reference_system):
    """The reference needs ~13 000 steps on the dyno cycle (rtol 1e-6); the fast solver's steps are
    bounded by the 601 knots there and by the 2 s dense-output cap on the thesis ramp."""
    assert dyno.nsteps < 2500
    ramp_run = fast.integrate_fast(reference_system, ramp(700, 4000, 600), 10.0)
    assert ramp_run.nsteps < 600 / fast._MAX_STEP_S + 100
    assert np.diff(ramp_run.step_time_s).max() == pytest.approx(fast._MAX_STEP_S)


def test_grid_is_the_reference_output_grid(dyno):
    np.testing.assert_array_equal(dyno.time_s, output_grid(600.0, 10.0))
    assert np.isfinite(dyno.states).all()


def test_buffers_grow_and_outlive_their_views(dyno):
    """The dyno run outgrows the first step (1024) and sample (4096) buffers; every value that
    run() returns is read while the buffers behind its reference-count-free views are alive."""
    n = dyno.nsteps
    assert n > 1024 and len(dyno.sample_time_s) == 1 + n * (len(fast._FRACTIONS) + 1) > 4096
    assert len(dyno.step_time_s) == n + 1 and dyno.step_time_s[-1] == 600.0
    assert np.all(np.diff(dyno.step_time_s) > 0) and np.all(np.diff(dyno.sample_time_s) >= 0)
    np.testing.assert_array_equal(dyno.sample_states[4::4], dyno.step_states[1:])
    assert dyno.nfev >= 3 * n        # at least one Newton iteration (3 stages) per step
    np.testing.assert_allclose(dyno.states[-1], dyno.step_states[-1], rtol=1e-12, atol=1e-15)


# -- the unstable loop -----------------------------------------------------------------------------
@pytest.mark.parametrize("rtol", [1e-3, 1e-4])
def test_thesis_damping_develops_its_limit_cycle_even_at_loose_tolerance(reference_pump, rtol):
    """Spec §3: eq 2.14 damping is unstable (200-250 Hz, both bodies hitting their stops).

    An L-stable method with large steps would glide along the unstable equilibrium (it did at
    rtol 1e-3 before the stability cap); the cap forces the growth to be resolved.
    """
    result = simulate(thesis_damping(reference_pump), Scenario(ramp(1700, 2300, 3)), solver="fast",
                      options=SolverOptions(rtol=rtol, atol_pu=1e-6))
    assert result.metrics["oscillating"] is True
    assert result.metrics["ripple_pa"] > 0.2 * reference_pump.per_unit.pressure
    assert sum(e.is_hit for _, e in result.events) > 100


# -- status, options, determinism, cache --------------------------------------------------------------
def test_status_codes(reference_system, reference_pump):
    osc = PumpSystem(thesis_damping(reference_pump))
    timeout = fast.integrate_fast(osc, ramp(2000, 2500, 600), 10.0, SolverOptions(wall_time_limit_s=0.05))
    assert timeout.status == STATUS_TIMEOUT and not timeout.success and "wall-time limit" in timeout.message
    chatter = fast.integrate_fast(reference_system, JUMPS, 10.0, SolverOptions(max_events=5))
    assert chatter.status == STATUS_CHATTER and "too many stop events" in chatter.message
    # an absurd speed overflows the circuit laws to inf/nan: Newton fails down to the smallest step,
    # as the reference does at the same time (t = 1 s)
    absurd = table([0, 1, 2], [1000, 1000, 1e300])
    failed = fast.integrate_fast(reference_system, absurd, 10.0)
    assert failed.status == STATUS_FAILED and not failed.success and "t=1 s" in failed.message
    assert fast.integrate_fast(reference_system, JUMPS, 10.0).status == STATUS_OK


def test_simulate_reports_fast_failures_as_data(reference_pump):
    result = simulate(thesis_damping(reference_pump), Scenario(ramp(2000, 2500, 600)), solver="fast",
                      wall_time_limit_s=0.05)
    assert result.status == "timeout" and not result.success and np.isnan(result.metrics["ripple_pa"])


def test_simulate_uses_the_fast_default_options(reference_pump, reference_system):
    prof = ramp(1500, 2500, 20)
    direct = fast.integrate_fast(reference_system, prof, 10.0, fast.DEFAULT_OPTIONS)
    assert simulate(reference_pump, Scenario(prof), solver="fast").steps == direct.nsteps


def test_results_are_bitwise_deterministic(reference_system):
    a = fast.integrate_fast(reference_system, JUMPS, 10.0)
    b = fast.integrate_fast(reference_system, JUMPS, 10.0)
    np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_array_equal(a.step_states, b.step_states)
    assert a.events == b.events


def test_a_second_process_loads_the_compiled_code_from_the_cache(reference_system):
    """cache=True: after this process compiled (or loaded) the integrator, a fresh one must not compile."""
    fast.integrate_fast(reference_system, JUMPS, 10.0)
    script = textwrap.dedent("""
        from model import fast
        from model.params import load_pump
        from model.profiles import ramp
        from model.system import PumpSystem
        system = PumpSystem(load_pump("configs/pumps/reference.yaml"))
        fast.integrate_fast(system, ramp(700, 4000, 60), 10.0)
        print(sum(fast._run.stats.cache_misses.values()), sum(fast._run.stats.cache_hits.values()),
              sum(fast._points.stats.cache_misses.values()))
    """)
    from pathlib import Path

    repo = Path(__file__).resolve().parents[2]
    done = subprocess.run([sys.executable, "-c", script], cwd=repo, capture_output=True, text=True, timeout=120,
                          env={**os.environ})
    assert done.returncode == 0, done.stderr
    misses, hits, point_misses = map(int, done.stdout.split()[-3:])
    assert (misses, hits, point_misses) == (0, 1, 0)


def test_overlap_crack_events_are_located_on_the_overlap(reference_pump):
    """With an overlap the spool's crossing of it is an event too ('cracks open' / 'closes').

    The check here is the definition: the logged state sits on the overlap, moving the logged way
    (the reference solver logs the same events: tests/unit/test_stop_edge_cases.py).
    """
    pump = with_overrides(reference_pump, {"spool.overlap": 2e-4,
                                           "spool.precompression": reference_pump.spool.precompression - 2e-4})
    system = PumpSystem(pump)
    traj = fast.integrate_fast(system, JUMPS, 100.0)
    assert traj.status == STATUS_OK
    names = [n for _, n in traj.events]
    assert names.count(Event.SPOOL_CRACKS_OPEN) == 2 and names.count(Event.SPOOL_CLOSES) == 1
    for t, name in traj.events:
        if name in (Event.SPOOL_CRACKS_OPEN, Event.SPOOL_CLOSES):
            i = np.flatnonzero(traj.step_time_s == t)[0]
            x_s, v_s = traj.step_states[i, :2]
            assert abs(x_s - 2e-4) < 1e-9 * system.upper[0]
            assert (v_s > 0) == (name == Event.SPOOL_CRACKS_OPEN)
