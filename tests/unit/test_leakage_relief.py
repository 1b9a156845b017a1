"""Leakage (Wilson's slip) and the outlet relief valve (docs/model.md, "Leakage", "Relief valve").

Expected values: closed forms written here from the laws' statements (the spool-closed flow
balance is a quadratic in the engine flow), Wilson's volumetric efficiency 1 - C_s dP / (mu omega),
conservation of volume at every sample, and the pump without either staying the pump it was.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from model.params import ParameterError, load_pump, with_overrides
from model.profiles import ramp
from model.simulate import Scenario, simulate
from model.steady import characteristic
from model.system import PumpSystem


@pytest.fixture(scope="module")
def leaky_pump(reference_path):
    return load_pump(reference_path.parent / "reference_leakage.yaml")


def _steady(pump, speeds):
    return characteristic(PumpSystem(pump), speeds)


def test_the_leakage_pump_is_the_reference_pump_but_for_its_slip(leaky_pump, reference_pump):
    import dataclasses

    assert leaky_pump.leakage.slip_coefficient == 4.26e-9   # Pourmovahed et al. 1992 (docs/model.md, "Leakage")
    assert reference_pump.leakage.slip_coefficient == 0.0 and reference_pump.relief.cracking_pressure is None
    assert dataclasses.replace(leaky_pump, leakage=reference_pump.leakage, name=reference_pump.name,
                               description=reference_pump.description) == reference_pump


def test_a_pump_without_the_additions_maps_and_hashes_as_before(leaky_pump, reference_pump):
    """The new keys at their "off" values are left out of the pump's mapping (and so of its run id)."""
    from model.params import to_dict
    from pipeline.designs import resolve_cases, Case

    plain = to_dict(reference_pump)
    assert "leakage" not in plain and "relief" not in plain and "reference_temperature_c" not in plain["circuit"]
    assert to_dict(leaky_pump)["leakage"] == {"slip_coefficient": 4.26e-9}
    ids = [resolve_cases([Case(0, "base", {})], p, {})[0].run_id for p in (reference_pump, leaky_pump)]
    assert ids[0] != ids[1]


def test_leakage_lowers_the_low_speed_pressure_and_not_the_plateau(leaky_pump, reference_pump):
    """The issue's check: P_g at 800 rpm lower than without leakage, at 3000 rpm within 1 %."""
    dry, wet = _steady(reference_pump, [800.0, 3000.0]), _steady(leaky_pump, [800.0, 3000.0])
    p_dry, p_wet = dry.gallery_pressure_pa.to_numpy(), wet.gallery_pressure_pa.to_numpy()
    assert p_wet[0] < p_dry[0]
    assert abs(p_wet[1] / p_dry[1] - 1.0) < 0.01
    # without leakage nothing leaks and the efficiency is exactly 1
    assert (dry.leakage_flow_m3s == 0.0).all() and (dry.volumetric_efficiency == 1.0).all()


def test_spool_closed_balance_and_wilson_efficiency_in_closed_form(reference_pump):
    """Below cracking (h = 0, e = e_max) Q_p = Q_e + G P1 with P1 = g0 + (g1 + o1) Q_e + o2 Q_e^2 and
    G = C_s D_rad / mu: a quadratic in Q_e; and eta_v = 1 - C_s P1 / (mu omega), Wilson's form."""
    c_s = 5.0e-8
    pump = with_overrides(reference_pump, {"leakage.slip_coefficient": c_s})
    n = 800.0
    frame = _steady(pump, [n])
    assert frame.valve_opening_m.iloc[0] == 0.0 and frame.eccentricity_pu.iloc[0] == 1.0
    d_max = float(PumpSystem(pump).displacement(pump.geometry.max_eccentricity))
    mu = pump.oil.dynamic_viscosity
    g = c_s * d_max / (2.0 * math.pi) / mu
    (g0, g1), (o0, o1, o2) = pump.circuit.gallery_coefficients, pump.circuit.ofca_coefficients
    q_p = d_max * n / 60.0
    a, b, c = g * o2, 1.0 + g * (g1 + o1), g * (g0 + o0) - q_p
    q_e = 2.0 * (-c) / (b + math.sqrt(b * b - 4.0 * a * c))
    p1 = g0 + g1 * q_e + o0 + o1 * q_e + o2 * q_e ** 2
    assert frame.engine_flow_m3s.iloc[0] == pytest.approx(q_e, rel=1e-10)
    assert frame.gallery_pressure_pa.iloc[0] == pytest.approx(g0 + g1 * q_e, rel=1e-9)
    omega = 2.0 * math.pi * n / 60.0
    assert frame.volumetric_efficiency.iloc[0] == pytest.approx(1.0 - c_s * p1 / (mu * omega), rel=1e-10)
    assert frame.leakage_flow_m3s.iloc[0] == pytest.approx(g * p1, rel=1e-9)


def test_volume_is_conserved_at_every_sample_with_leakage_and_relief(leaky_pump):
    """Q_p = Q_e + Q_c + Q_leak + Q_relief on every output row of a run through crack and onset,
    with a relief valve that opens on the way."""
    pump = with_overrides(leaky_pump, {"relief.cracking_pressure": 3.3e5, "relief.flow_gain": 2.0e-9})
    res = simulate(pump, Scenario(ramp(600, 3500, 8), 20.0), solver="fast")
    assert res.success, res.message
    ts = res.timeseries
    assert ts.relief_flow_m3s.max() > 0.0 and ts.control_flow_m3s.max() > 0.0
    balance = ts.engine_flow_m3s + ts.control_flow_m3s + ts.leakage_flow_m3s + ts.relief_flow_m3s
    np.testing.assert_allclose(balance, ts.pump_flow_m3s, rtol=1e-12, atol=1e-15)
    # the relief law itself where it is open: Q = G (P1 - P_crack)
    open_ = ts.relief_flow_m3s > 0
    np.testing.assert_allclose(ts.relief_flow_m3s[open_], 2.0e-9 * (ts.outlet_pressure_pa[open_] - 3.3e5),
                               rtol=1e-12)
    assert (ts.outlet_pressure_pa[~open_] <= 3.3e5).all()
    assert 0.99 < res.metrics["volumetric_efficiency"] < 1.0
    assert res.metrics["max_relief_flow_m3s"] == pytest.approx(ts.relief_flow_m3s.max())


def test_a_fixed_pump_with_a_relief_valve_uses_more_energy_than_the_vdop_above_onset(reference_pump):
    """The thesis' Fig 1.5 argument simulated: the spool never cracks (a 5 cm preload), so the ring
    stays at e_max and a relief valve set at the VDOP's mean outlet pressure spills the excess."""
    scenario = Scenario(ramp(2000, 4000, 10), 10.0)      # above the onset (~1860 rpm)
    vdop = simulate(reference_pump, scenario, solver="fast")
    assert vdop.timeseries.ring_position_m.iloc[1:].gt(0).all()     # regulating throughout
    p_set = float(vdop.timeseries.outlet_pressure_pa.mean())
    fixed_pump = with_overrides(reference_pump, {"spool.precompression": 0.05, "relief.cracking_pressure": p_set})
    fixed = simulate(fixed_pump, scenario, solver="fast")
    assert fixed.success and (fixed.timeseries.eccentricity_pu == 1.0).all()
    assert (fixed.timeseries.relief_flow_m3s.iloc[1:] > 0).all()
    assert fixed.metrics["cycle_energy_j"] > 1.5 * vdop.metrics["cycle_energy_j"]
    # and at least the estimate of the fixed pump at the VDOP's own outlet pressure (row 18)
    assert fixed.metrics["cycle_energy_j"] > vdop.metrics["fixed_pump_energy_j"]


def test_bad_leakage_and_relief_values_are_refused(reference_pump):
    with pytest.raises(ParameterError, match=r"leakage.slip_coefficient: got -1e-08; allowed: a number >= 0"):
        with_overrides(reference_pump, {"leakage.slip_coefficient": -1e-8})
    with pytest.raises(ParameterError, match=r"relief.cracking_pressure: got 0; allowed: a number > 0 and <= 1e\+09 \[Pa\] or null"):
        with_overrides(reference_pump, {"relief.cracking_pressure": 0.0})
    with pytest.raises(ParameterError, match=r"relief.flow_gain: got 0; allowed: a number > 0"):
        with_overrides(reference_pump, {"relief.flow_gain": 0.0})
