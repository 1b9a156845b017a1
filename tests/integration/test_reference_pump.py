"""The reference pump (model-spec §4) end to end with the reference solver.

Expected values: the independent static-equilibrium solver (model.steady), the spec §4 landmarks
(cracking near 1800 rpm, plateau 3.1 bar, e(4000 rpm) ~ 0.47 e_max, 290 W vs 615 W at 4000 rpm),
and the spec §3 fact that the thesis' own damping formula gives a limit cycle.
"""
import numpy as np
import pytest

from model.params import with_overrides
from model.profiles import load_table, ramp, steps, table
from model.simulate import Scenario, simulate
from model.solver import SolverOptions
from model.steady import characteristic
from model.system import PumpSystem

PU_COLUMNS = ("gallery_pressure_pu", "eccentricity_pu", "valve_opening_pu")


@pytest.fixture(scope="module")
def thesis_ramp(reference_pump):
    return simulate(reference_pump, Scenario(ramp(700, 4000, 600)))


def test_thesis_ramp_tracks_static_equilibrium(thesis_ramp, reference_system):
    """Fig 3.1 ramp (5.5 rpm/s) is quasi-static: dynamic P_g and e within 0.5 % pu of steady."""
    ts = thesis_ramp.timeseries
    pick = ts[(ts.engine_speed_rpm >= 800) & (np.isclose(ts.time_s % 5.0, 0.0) | np.isclose(ts.time_s % 5.0, 5.0))]
    assert len(pick) > 100
    steady = characteristic(reference_system, pick.engine_speed_rpm.to_numpy())
    for col in ("gallery_pressure_pu", "eccentricity_pu"):
        err = np.abs(pick[col].to_numpy() - steady[col].to_numpy())
        assert err.max() < 5e-3, (col, err.max(), pick.engine_speed_rpm.to_numpy()[err.argmax()])


def test_thesis_ramp_landmarks(thesis_ramp, reference_pump):
    m, ts = thesis_ramp.metrics, thesis_ramp.timeseries
    assert thesis_ramp.success and thesis_ramp.status == "ok"
    assert m["cracking_speed_rpm"] == pytest.approx(1800, rel=0.03)          # spec §4 / Fig 3.2
    assert m["regulated_pressure_pa"] == pytest.approx(3.1e5, rel=0.03)      # plateau 3.1 bar
    end = ts.iloc[-1]
    assert end.engine_speed_rpm == 4000
    assert end.eccentricity_pu == pytest.approx(0.47, abs=0.01)             # e n ~ const (spec §3)
    assert m["min_eccentricity_pu"] == pytest.approx(end.eccentricity_pu, abs=1e-6)
    assert end.drive_power_w == pytest.approx(290, rel=0.03)                 # spec §4
    fixed = end.outlet_pressure_pa * PumpSystem(reference_pump).displacement(
        reference_pump.geometry.max_eccentricity) * 4000 / 60
    assert fixed == pytest.approx(615, rel=0.03)
    assert m["energy_saved_j"] > 0.2 * m["fixed_pump_energy_j"]
    assert m["oscillating"] is False and m["ripple_pa"] < 0.01 * reference_pump.per_unit.pressure


def test_output_columns_and_units(thesis_ramp):
    from model.simulate import OUTPUT_UNITS
    assert list(thesis_ramp.timeseries.columns) == list(OUTPUT_UNITS)
    assert len(thesis_ramp.timeseries) == 6001                                # 10 Hz default grid
    assert thesis_ramp.timeseries.notna().all().all()


def test_thesis_damping_formula_oscillates(reference_pump):
    """Spec §3: b_s ~ 0.24 and b_r ~ 0.9 N s/m (eq 2.14) give a limit cycle hitting the stops."""
    pump = with_overrides(reference_pump, {"spool.damping": None, "ring.damping": None})
    result = simulate(pump, Scenario(steps([0.0], [2500.0], 0.3), output_rate_hz=1000.0))
    assert result.success
    assert result.metrics["oscillating"] is True
    assert result.metrics["ripple_pa"] > 1e5                                # several bar of swing
    hits = [n for _, n in result.events if "hits upper stop" in n]
    assert len(hits) > 20
    # the saturated integrators hold the parts inside their strokes throughout
    ts = result.timeseries
    assert ts.eccentricity_pu.between(0.0, 1.0).all() and ts.valve_opening_pu.between(0.0, 1.0).all()


def test_reference_damping_does_not_oscillate_after_a_speed_step(reference_pump):
    result = simulate(reference_pump, Scenario(steps([0.0, 2.0], [2000.0, 3000.0], 6.0), output_rate_hz=100.0))
    assert result.metrics["oscillating"] is False
    assert result.metrics["overshoot_pa"] > 0            # the instantaneous speed jump lifts P_g first
    assert result.timeseries.gallery_pressure_pa.iloc[-1] == pytest.approx(3.1e5, rel=0.01)


DYNO_EXCERPT_S = 120


@pytest.mark.parametrize("scenario", ["ramp", "dyno"])
def test_tolerance_convergence(reference_pump, reference_path, scenario):
    """Tightening rtol/atol 10x changes P_g, e, h by < 0.1 % pu (max abs over the grid)."""
    if scenario == "ramp":
        profile = ramp(0, 3000, 50)
    else:
        full = load_table(reference_path.parents[1] / "profiles" / "dyno_like_speed.csv")
        keep = full.times_s <= DYNO_EXCERPT_S
        profile = table(full.times_s[keep], full.speeds_rpm[keep])
    base = SolverOptions()
    tight = SolverOptions(rtol=base.rtol / 10, atol_pu=base.atol_pu / 10)
    a = simulate(reference_pump, Scenario(profile), options=base).timeseries
    b = simulate(reference_pump, Scenario(profile), options=tight).timeseries
    for col in PU_COLUMNS:
        assert np.max(np.abs(a[col] - b[col])) < 1e-3, col


def test_control_flow_switch_reproduces_thesis(reference_pump):
    """control_flow_to_engine: false is the thesis (all pump flow to the engine): P_g slightly higher."""
    thesis = with_overrides(reference_pump, {"circuit.control_flow_to_engine": False})
    a = characteristic(PumpSystem(reference_pump), [3000.0])
    b = characteristic(PumpSystem(thesis), [3000.0])
    np.testing.assert_allclose(b.engine_flow_m3s, b.pump_flow_m3s)
    assert a.control_flow_m3s.iloc[0] / a.pump_flow_m3s.iloc[0] == pytest.approx(0.015, abs=0.005)
    assert b.gallery_pressure_pa.iloc[0] > a.gallery_pressure_pa.iloc[0]
