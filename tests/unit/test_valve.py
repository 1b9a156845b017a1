"""Spool valve, opening, window laws, restrictor and split (eqs 2.6-2.14)."""
import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq

from model import valve
from model.params import with_overrides


def test_opening_area_zero_closed_and_full_circle_open():
    r = 0.75e-3
    assert valve.segment_area(0.0, r) == 0.0
    assert valve.segment_area(2 * r, r) == pytest.approx(np.pi * r ** 2, rel=1e-14)
    assert valve.segment_area(r, r) == pytest.approx(0.5 * np.pi * r ** 2, rel=1e-14)


@pytest.mark.parametrize("h_frac", [0.05, 0.3, 0.5, 0.8, 1.0])
def test_segment_area_equals_integral_of_chord(h_frac):
    """Independent: A(h) = int_0^h 2 sqrt(y (2r - y)) dy (chord width of a circle)."""
    r = 0.75e-3
    h = h_frac * 2 * r
    expected, _ = quad(lambda y: 2 * np.sqrt(y * (2 * r - y)), 0.0, h, epsabs=1e-20)
    assert valve.segment_area(h, r) == pytest.approx(expected, rel=1e-9)


def test_valve_opening_clips_overlap_and_stroke():
    h = valve.valve_opening(np.array([-1e-3, 0.2e-3, 0.7e-3, 5e-3]), 0.5e-3, 1.5e-3)
    np.testing.assert_allclose(h, [0.0, 0.0, 0.2e-3, 1.5e-3])


def test_wuest_cd_is_continuous_at_the_cap():
    delta, cap = 0.2, 0.611
    re_star = (cap / delta) ** 2
    below = valve.wuest_discharge_coefficient(re_star * (1 - 1e-12), delta, cap)
    above = valve.wuest_discharge_coefficient(re_star * (1 + 1e-12), delta, cap)
    assert below == pytest.approx(cap, abs=1e-9) and above == cap
    re = np.linspace(0.5 * re_star, 2 * re_star, 10001)
    cd = valve.wuest_discharge_coefficient(re, delta, cap)
    # Lipschitz across the cap: steps bounded by the laminar slope delta / (2 sqrt(Re)) * dRe
    slope = delta / (2 * np.sqrt(0.5 * re_star))
    assert np.max(np.abs(np.diff(cd))) <= slope * (re[1] - re[0]) * (1 + 1e-9)
    assert np.all(np.diff(cd) >= 0)


def _root_split(p1, h, pump, cd):
    """Independent split: find dP_o with restrictor flow == window flow (no closed form)."""
    rho, r_h = pump.oil.density_kgm3, pump.valve.hole_diameter / 2
    area_v = valve.segment_area(h, r_h)
    k = valve.valve_conductance(h, pump)

    def window(dp_v):
        law = pump.valve.flow_law
        if law == "poiseuille":
            return k * dp_v
        if law == "orifice":
            return pump.valve.discharge_coefficient * area_v * np.sqrt(2 * dp_v / rho)
        # combined: dp_v = q/k + rho q^2 / (2 (Cd A)^2) -> solve for q
        a = 0.5 * rho / (pump.valve.discharge_coefficient * area_v) ** 2
        return brentq(lambda q: q / k + a * q * q - dp_v, 0.0, 1.0, xtol=1e-22) if dp_v > 0 else 0.0

    def mismatch(dp_o):
        return valve.restrictor_flow(dp_o, cd(dp_o), pump) - window(p1 - dp_o)

    dp_o = brentq(mismatch, 0.0, p1, xtol=1e-12, rtol=1e-15)
    return valve.restrictor_flow(dp_o, cd(dp_o), pump), dp_o


@pytest.mark.parametrize("law", ["poiseuille", "orifice", "combined"])
@pytest.mark.parametrize("h_frac", [0.01, 0.2, 0.6, 1.0])
def test_split_closed_form_vs_root_find(reference_pump, law, h_frac):
    pump = with_overrides(reference_pump, {"valve.flow_law": law})
    p1, h = 3.8e5, h_frac * pump.valve.hole_diameter
    q, dp = valve.pressure_split(p1, h, pump)
    q_ref, dp_ref = _root_split(p1, h, pump, lambda dp_o: pump.orifice.discharge_coefficient)
    assert q == pytest.approx(q_ref, rel=1e-9)
    assert dp == pytest.approx(dp_ref, rel=1e-9)


@pytest.mark.parametrize("viscosity", [7.95e-6, 3e-4, 3e-3])  # hot, cool and cold oil
def test_wuest_split_vs_root_find(reference_pump, viscosity):
    pump = with_overrides(reference_pump, {"orifice.cd_model": "wuest", "oil.kinematic_viscosity": viscosity})
    p1, h = 3.8e5, 0.2 * pump.valve.hole_diameter

    def cd(dp_o):
        if dp_o <= 0:
            return 0.611
        # C_d at the flow it produces: solve q = Cd(Re(q)) A sqrt(2 dp/rho) for Cd
        def f(c):
            q = valve.restrictor_flow(dp_o, c, pump)
            re = 4 * q / (np.pi * pump.orifice.diameter * viscosity)
            return c - valve.wuest_discharge_coefficient(re, pump.orifice.wuest_delta, 0.611)
        return brentq(f, 1e-9, 0.611 + 1e-12, xtol=1e-15) if f(0.611) > 0 else 0.611

    q, dp = valve.pressure_split(p1, h, pump)
    q_ref, dp_ref = _root_split(p1, h, pump, cd)
    assert q == pytest.approx(q_ref, rel=1e-7)
    assert dp == pytest.approx(dp_ref, rel=1e-7)


def test_split_closed_valve_passes_nothing(reference_pump):
    q, dp = valve.pressure_split(3.8e5, 0.0, reference_pump)
    assert q == 0.0 and dp == 0.0


def test_thesis_damping_formula_eq_2_14(reference_pump):
    """b_s = contact area * nu * rho / clearance ~ 0.24 N s/m on the reference set (docs/model.md, "Departures from the thesis")."""
    pump = with_overrides(reference_pump, {"spool.damping": None, "ring.damping": None})
    assert pump.spool_damping == pytest.approx(np.pi * 0.012 * 0.015 * 7.95e-6 * 797.5 / 15e-6, rel=1e-12)
    assert pump.spool_damping == pytest.approx(0.24, abs=0.005)
    assert pump.ring_damping == pytest.approx(0.88, abs=0.01)
