"""The oil temperature as an input (docs/model.md, "Oil temperature"): Walther against the 5W-30's
published viscosities, the circuit laws following mu(T) and rho(T), a constant scenario temperature,
a profile's temperature column in both solvers, and the checks of bad inputs.

Expected values: the grade's data-sheet viscosities (7.95 cSt at 110 C, ~56 at 40 C, ~9.7 at
100 C); the laws' scaling written out here; constant-temperature runs as the settled states of a
run with a temperature step; the physics of cold oil (the gallery's laminar resistance ~ mu).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from model import kernels
from model.constants import constants
from model.params import ParameterError, load_pump, with_overrides
from model.profiles import ProfileError, ramp, table
from model.simulate import Scenario, simulate
from model.system import PumpSystem


@pytest.fixture(scope="module")
def warm_pump(reference_path):
    """Oil, circuit laws (as measured at 110 C) and the jet's C_d following the temperature."""
    return load_pump(reference_path.parent / "reference_temperature.yaml")


@pytest.mark.parametrize("temp_c,spec_cst", [(110.0, 7.95), (100.0, 9.7), (40.0, 56.0)])
def test_walther_matches_the_grade_data_within_2_percent(warm_pump, temp_c, spec_cst):
    nu = with_overrides(warm_pump, {"oil.temperature_c": temp_c}).oil.viscosity_m2s
    assert nu * 1e6 == pytest.approx(spec_cst, rel=0.02)


def test_the_circuit_laws_follow_the_oil_and_equal_the_given_ones_at_the_reference(warm_pump):
    walther = dataclasses.replace(warm_pump, circuit=dataclasses.replace(warm_pump.circuit,
                                                                         reference_temperature_c=None))
    hot, plain = constants(warm_pump, 65), constants(walther, 65)
    for name in ("g0", "g1", "g2", "g3", "o0", "o1", "o2", "o3"):     # at 110 C: the laws as given, bit for bit
        assert getattr(hot, name) == getattr(plain, name), name
    cold_pump = with_overrides(warm_pump, {"oil.temperature_c": 20.0})
    cold = constants(cold_pump, 65)
    f_mu = cold_pump.oil.dynamic_viscosity / hot.mu
    f_rho = cold_pump.oil.density_kgm3 / hot.rho
    assert f_mu > 10.0                                                 # 5W-30: ~17x at 20 C
    assert cold.g0 == hot.g0 and cold.o0 == hot.o0
    assert cold.g1 == pytest.approx(hot.g1 * f_mu, rel=1e-14) and cold.o1 == pytest.approx(hot.o1 * f_mu, rel=1e-14)
    assert cold.o2 == pytest.approx(hot.o2 * f_rho, rel=1e-14)


def test_at_temperature_gives_the_constants_of_that_temperature(warm_pump):
    """kernels.at_temperature (what the solvers apply at each instant of a varying temperature)
    against the constants built from the pump at that temperature; eq 2.14 dampings follow mu."""
    pump = with_overrides(warm_pump, {"spool.damping": None, "ring.damping": None})
    k = constants(pump, 65, temperature_varies=True)
    for temp in (-10.0, 20.0, 110.0):
        want = constants(with_overrides(pump, {"oil.temperature_c": temp}), 65)
        got = kernels.at_temperature(temp, k)
        for name in kernels.Constants._fields:
            if name == "oil_varies":
                continue
            w, g = getattr(want, name), getattr(got, name)
            assert (math.isnan(w) and math.isnan(g)) or g == pytest.approx(w, rel=1e-13), (name, temp)


def test_cold_oil_cracks_and_regulates_at_lower_speed(warm_pump):
    """Cold, the gallery's laminar resistance (~ mu) builds the spool's set pressure at a far smaller
    flow, so the spool cracks and the ring regulates at lower speed -- a cold engine has full
    pressure at idle; the fixed laws of the thesis (no circuit temperature) crack at one speed."""
    hot = simulate(warm_pump, Scenario(ramp(0, 3000, 20), 10.0, oil_temperature_c=110.0), solver="fast")
    cold = simulate(warm_pump, Scenario(ramp(0, 3000, 20), 10.0, oil_temperature_c=20.0), solver="fast")
    assert hot.success and cold.success
    assert cold.metrics["cracking_speed_rpm"] < 0.2 * hot.metrics["cracking_speed_rpm"]
    assert cold.metrics["onset_speed_rpm"] < 0.2 * hot.metrics["onset_speed_rpm"]
    assert cold.metrics["cracking_speed_rpm"] > 0
    assert hot.metrics["cracking_speed_rpm"] == pytest.approx(1112.0, rel=0.01)     # the reference pump's


@pytest.mark.parametrize("solver", ["fast", "reference"])
def test_a_temperature_step_settles_on_the_constant_temperature_runs(warm_pump, solver):
    """A profile's oil_temperature_c column is honoured: 110 C for 4 s, a step to 40 C, 4 s more,
    at 2500 rpm, ends where the constant runs at 110 C and 40 C settle."""
    step = table([0, 4, 4, 8], [2500] * 4, temperatures_c=[110, 110, 40, 40])
    run = simulate(warm_pump, Scenario(step, 10.0), solver=solver).timeseries
    before = simulate(warm_pump, Scenario(table([0, 4], [2500, 2500]), 10.0, oil_temperature_c=110.0),
                      solver=solver).timeseries
    after = simulate(warm_pump, Scenario(table([0, 8], [2500, 2500]), 10.0, oil_temperature_c=40.0),
                     solver=solver).timeseries
    at_4 = run.time_s.to_numpy() < 4.0
    for col in ("gallery_pressure_pa", "eccentricity_m", "valve_opening_m"):
        # identical up to the step (the same pump at the same temperature) ...
        np.testing.assert_allclose(run[col][at_4], before[col][:at_4.sum()], rtol=1e-6, atol=1e-9)
        # ... and settled on the cold run's state at the end
        assert run[col].iloc[-1] == pytest.approx(after[col].iloc[-1], rel=1e-6), col
    assert run.oil_viscosity_m2s.iloc[-1] == pytest.approx(after.oil_viscosity_m2s.iloc[-1], rel=1e-12)
    assert run.oil_viscosity_m2s.iloc[0] == pytest.approx(before.oil_viscosity_m2s.iloc[0], rel=1e-12)
    assert run.gallery_pressure_pa.iloc[-1] > 1.05 * run.gallery_pressure_pa.iloc[39]   # cold: higher plateau


def test_temperature_inputs_that_cannot_apply_are_refused(reference_pump, warm_pump):
    with pytest.raises(ValueError, match="oil_temperature_c needs a pump whose oil is given by temperature"):
        simulate(reference_pump, Scenario(ramp(0, 1000, 1), 10.0, oil_temperature_c=20.0))
    with pytest.raises(ValueError, match="allowed: one of the two"):
        Scenario(table([0, 1], [0, 1], temperatures_c=[20, 30]), 10.0, oil_temperature_c=20.0)
    with pytest.raises(ProfileError, match="oil temperatures must be finite and within -40 .. 200 degC"):
        table([0, 1], [0, 1], temperatures_c=[20, 300])
    with pytest.raises(ParameterError, match=r"circuit.reference_temperature_c: got 110 with an oil of fixed "
                                             r"properties; allowed: null, or an oil given by oil.temperature_c"):
        with_overrides(reference_pump, {"circuit.reference_temperature_c": 110.0})
    with pytest.raises(ValueError, match="a varying oil temperature needs an oil given by temperature"):
        PumpSystem(reference_pump, temperature_varies=True)
    assert PumpSystem(warm_pump, temperature_varies=True).constants.oil_varies == 1.0
