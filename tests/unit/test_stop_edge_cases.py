"""Edge cases of the stop semantics, the start of a profile and the model's speed range.

Each test here failed on the code before the fix it checks (issue 11's defects).  Expected
values: the definition of a saturated integrator (model-spec §2: held while the force pushes into
the stop, released when it points away), the other solver (model/fast.py and model/solver.py are
two implementations of the same semantics), and closed forms of the circuit law where a part is
still held (Q_c = 0, so P_g = c0 + c1 Q_pump).
"""
from __future__ import annotations

import warnings

import numpy as np
import pytest

from model.params import with_overrides
from model.profiles import ramp, steady, steps
from model.simulate import Scenario, simulate
from model.steady import ModelRangeWarning, characteristic
from model.system import PumpSystem

SOLVERS = ("reference", "fast")
JUMPS = steps([0, 1, 2, 3], [1500, 2500, 1500, 2500], 4)   # as tests/unit/test_fast.py
SENSITIVITY_RAMP = ramp(0, 3000, 50)                         # the thesis' §3.4 ramp


def test_overlap_reference_solver_ends_ok_like_the_fast_one(reference_pump):
    """spool.overlap > 0: the reference solver restarted on its two-way crack event with the event
    function ~0 and re-detected it at the same instant ~1000 times ('chattering' near t = 1.0007 s).
    Now it logs the same events as the fast solver, each crack with the spool on the overlap."""
    pump = with_overrides(reference_pump, {"spool.overlap": 2e-4, "spool.precompression": 8.275e-3})
    ref = simulate(pump, Scenario(JUMPS, 100.0), solver="reference")
    fast = simulate(pump, Scenario(JUMPS, 100.0), solver="fast")
    assert ref.status == "ok", ref.message
    assert [n for _, n in ref.events] == [n for _, n in fast.events]
    names = [n for _, n in ref.events]
    assert names.count("spool cracks open") == 2 and names.count("spool closes") == 1
    for (t_ref, name), (t_fast, _) in zip(ref.events, fast.events):
        assert t_ref == pytest.approx(t_fast, abs=1e-4), name
    assert ref.metrics["cracking_speed_rpm"] == pytest.approx(fast.metrics["cracking_speed_rpm"], rel=1e-9)


@pytest.mark.parametrize("solver", SOLVERS)
def test_ring_without_preload_is_held_until_the_spool_cracks(reference_pump, solver):
    """ring.precompression 0: before the crack Q_c = 0, so the ring's force P1 A1 - P2 A2 is exactly
    0 (A1 = A2): it must stay held, not loop between release and hit ('chattering' at the crack
    in both solvers).  It leaves its stop once the restrictor drop builds up, right after the
    crack, and the run agrees with a preload of 1e-9 m (which never had a zero force)."""
    zero = simulate(with_overrides(reference_pump, {"ring.precompression": 0.0}), Scenario(SENSITIVITY_RAMP),
                    solver=solver)
    tiny = simulate(with_overrides(reference_pump, {"ring.precompression": 1e-9}), Scenario(SENSITIVITY_RAMP),
                    solver=solver)
    assert zero.status == "ok", zero.message
    ring = [(t, n) for t, n in zero.events if n.startswith("ring")]
    assert ring[0] == (0.0, "ring hits lower stop") and ring[1][1] == "ring leaves lower stop"
    crack_t = next(t for t, n in zero.events if n == "spool leaves lower stop")
    assert crack_t < ring[1][0] < crack_t + 0.1
    for col in ("gallery_pressure_pu", "eccentricity_pu", "valve_opening_pu"):
        assert np.abs(zero.timeseries[col] - tiny.timeseries[col]).max() < 1e-4, col
    # 1e-9 m of preload is 2e-5 N, which the restrictor drop (growing as Q_c^2 from the crack)
    # overcomes ~5 rpm later: the onsets differ by that, not by the ~1800 rpm of a missed crack
    assert zero.metrics["onset_speed_rpm"] == pytest.approx(tiny.metrics["onset_speed_rpm"], rel=0.005)
    assert zero.metrics["cracking_speed_rpm"] < zero.metrics["onset_speed_rpm"]


@pytest.mark.parametrize("solver", SOLVERS)
def test_spool_without_preload_cracks_where_the_gallery_pressure_turns_positive(reference_pump, solver):
    """spool.precompression 0: the spool force P_g A_s is 0 while P_g = max(0, c0 + c1 Q) is clamped
    (c0 < 0), and the spool opens where c0 + c1 Q_pump = 0 (Q_c = 0 while it is held):
    n = 60 (-c0 / c1) / (D(e_max) speed_ratio) = ~166 rpm.  It was reported as 0 rpm (released
    with zero force at t = 0)."""
    pump = with_overrides(reference_pump, {"spool.precompression": 0.0})
    system = PumpSystem(pump)
    c0, c1 = pump.circuit.gallery_coefficients[:2]
    d_max = float(system.displacement(pump.geometry.max_eccentricity))
    expected = 60.0 * (-c0 / c1) / (d_max * pump.geometry.speed_ratio)
    result = simulate(pump, Scenario(SENSITIVITY_RAMP), solver=solver)
    assert result.status == "ok"
    assert 150 < expected < 180
    assert result.metrics["cracking_speed_rpm"] == pytest.approx(expected, rel=1e-6)
    assert result.metrics["open_from_start"] is False


@pytest.mark.parametrize("solver", SOLVERS)
def test_profile_starting_above_the_cracking_speed_says_open_from_start(reference_pump, solver):
    """A ramp 2500 -> 3000 rpm starts with the spool force pushing it open (it cracks at ~1800 rpm):
    the cracking speed is not on the profile, so NaN -- with the flag and the message saying so."""
    result = simulate(reference_pump, Scenario(ramp(2500, 3000, 10)), solver=solver)
    assert result.status == "ok"
    assert np.isnan(result.metrics["cracking_speed_rpm"])
    assert result.metrics["open_from_start"] is True
    assert "the valve is open from the start" in result.message and "below 2500 rpm" in result.message
    assert result.metrics["max_valve_opening_pu"] > 0.1
    from_rest = simulate(reference_pump, Scenario(ramp(1000, 3000, 10)), solver=solver)
    assert from_rest.metrics["open_from_start"] is False and from_rest.message == "ok"
    assert 1000 < from_rest.metrics["cracking_speed_rpm"] < 3000


def test_steady_speeds_above_the_cracking_speed_say_open_from_start(reference_pump):
    result = simulate(reference_pump, Scenario(steady([2500.0, 3000.0])))
    assert np.isnan(result.metrics["cracking_speed_rpm"]) and result.metrics["open_from_start"] is True
    assert "open from the start" in result.message
    low = simulate(reference_pump, Scenario(steady([1000.0, 3000.0])))
    assert low.metrics["cracking_speed_rpm"] == 3000.0 and low.metrics["open_from_start"] is False


def test_characteristic_refuses_negative_speeds(reference_system):
    """A negative speed gave negative flows and P1 < 0 without a word."""
    with pytest.raises(ValueError, match=r"engine speed: got -100 rpm; allowed: finite speeds >= 0 rpm"):
        characteristic(reference_system, [1000.0, -100.0])
    with pytest.raises(ValueError, match=r"allowed: finite speeds"):
        characteristic(reference_system, [np.nan])


def test_characteristic_warns_above_the_inlet_filling_speed(reference_system, reference_pump):
    """Above geometry.max_speed_rpm (6000 rpm pump shaft) the model would regulate as if the inlet
    filled: a warning, not silence; within the range, none.  Transient runs say it in their message."""
    assert reference_pump.geometry.max_speed_rpm == 6000.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        characteristic(reference_system, [0.0, 3000.0, 6000.0])
    with pytest.warns(ModelRangeWarning, match=r"pump speed 7000 rpm is above geometry.max_speed_rpm = 6000 rpm"):
        characteristic(reference_system, [3000.0, 7000.0])
    geared = with_overrides(reference_pump, {"geometry.speed_ratio": 1.5})   # 4500 rpm engine = 6750 pump
    with pytest.warns(ModelRangeWarning, match=r"pump speed 6750 rpm"):
        characteristic(PumpSystem(geared), [4500.0])
    fast = simulate(reference_pump, Scenario(ramp(5000, 6500, 1.0)), solver="fast")
    assert fast.status == "ok" and "above geometry.max_speed_rpm = 6000 rpm" in fast.message
