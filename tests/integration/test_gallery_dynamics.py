"""The gallery volume in time (docs/model.md, rows 8a-8d), both solvers: a speed step raises P_g with the
gallery's time constant instead of in zero time, a stiff volume converges to the model without it,
the flows balance at every output sample, the floor band holds P_g near 0 gauge while the pump
delivers less than the engine takes there, and settled values are the statics without the volume.

Expected values: the closed-form time constant tau = V_g g1 / K of the linear gallery law with the
spool shut (a first-order RC circuit, C = V_g / K, R = g1) and its series form with leakage through
the OFCA, the model without the volume (its runs and static characteristic), and the continuity
equation integrated between output samples.
"""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from model import kernels
from model.params import load_pump, with_overrides
from model.profiles import ramp, steps, table
from model.simulate import Scenario, simulate
from model.solver import SolverOptions
from model.stability import eigenvalues
from model.steady import characteristic
from model.system import PumpSystem

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
TIGHT = SolverOptions(rtol=1e-9, atol_pu=1e-12)
TOL_PU = 0.005
OFF = {"gallery.volume": None}
CHAMBER = {"chamber.compressible": True, "chamber.volume": 9.0e-6}


@lru_cache(maxsize=None)
def gallery_pump():
    return load_pump(CONFIGS / "pumps" / "reference_gallery.yaml")


def _run(pump, profile, rate, solver):
    run = simulate(pump, Scenario(profile, rate), solver=solver, options=TIGHT if solver == "reference" else None)
    assert run.status == "ok", run.message
    return run.timeseries


def _fitted_time_constant(ts, t_step, tau, settled_pa):
    """-1 / slope of ln |P_g - P_settled| over [t_step + 0.2 tau, t_step + 3 tau] (least squares)."""
    t, pg = ts["time_s"].to_numpy(), ts["gallery_pressure_pa"].to_numpy()
    window = (t > t_step + 0.2 * tau) & (t < t_step + 3.0 * tau)
    assert window.sum() >= 50
    slope = np.polyfit(t[window] - t_step, np.log(np.abs(pg[window] - settled_pa)), 1)[0]
    return -1.0 / slope


# -- the time constant of the pressure rise ----------------------------------------------------------
@pytest.mark.parametrize("solver", ["fast", "reference"])
def test_speed_step_raises_the_gallery_with_its_rc_time_constant(solver):
    """500 -> 900 rpm at 2 ms, below cracking (spool shut, ring at e_max): dP_g/dt = K / V_g (Q_p -
    (P_g - g0) / g1) is linear in P_g, so the rise is exactly exponential with tau = V_g g1 / K =
    0.32 ms.  The fit is held to 1 %: both solvers resolve the exponential far better (measured:
    3e-5), so 1 % leaves room for tolerances and still fails for any other tau (K, V_g or g1
    misplaced, or a slope of the outlet's balance that does not belong there).  Without the volume
    the same step jumps P_g in zero time."""
    pump = gallery_pump()
    k = PumpSystem(pump).constants
    tau = pump.gallery.volume * k.g1 / pump.gallery_bulk_modulus
    profile = steps([0.0, 0.002], [500.0, 900.0], 0.002 + 12 * tau)
    ts = _run(pump, profile, 1e5, solver)
    assert ts["valve_opening_m"].max() == 0.0 and ts["ring_position_m"].max() == 0.0
    static = characteristic(PumpSystem(with_overrides(pump, OFF)), [500.0, 900.0])["gallery_pressure_pa"]
    assert _fitted_time_constant(ts, 0.002, tau, static.iloc[1]) == pytest.approx(tau, rel=0.01)
    after = ts["time_s"].to_numpy() > 0.002
    start, end = ts["gallery_pressure_pa"].iloc[0], ts["gallery_pressure_pa"].iloc[-1]
    # from the static value at 500 rpm to that at 900 rpm (12 tau: within e^-12 of the way)
    assert start == pytest.approx(static.iloc[0], rel=1e-9) and end == pytest.approx(static.iloc[1], rel=2e-5)
    # the first samples after the step (10 us apart, tau / 32) have covered 1 - exp(-t / tau) of the way
    first = ts[after].iloc[:5]
    covered = (first["gallery_pressure_pa"] - start) / (end - start)
    want = 1.0 - np.exp(-(first["time_s"] - 0.002) / tau)
    np.testing.assert_allclose(covered.to_numpy(), want.to_numpy(), atol=0.005)
    off = _run(with_overrides(pump, OFF), profile, 1e5, solver)
    assert off[after]["gallery_pressure_pa"].iloc[0] == pytest.approx(static.iloc[1], rel=1e-9)   # no volume: a jump


def test_time_constant_with_leakage_sees_the_ofca_in_series():
    """With Wilson slip G_l = dQ_leak/dP1 at the outlet, behind the OFCA's resistance R_o, the pole is
    K / V_g (1 / g1 + G_l / (1 + G_l R_o)) (rows 8a, 8c, 20): a small step (800 -> 830 rpm) keeps
    the circuit linear; 1 % as above (the leakage's share of the rate is ~35 %)."""
    pump = with_overrides(gallery_pump(), {"leakage.slip_coefficient": 2.0e-6})
    system = PumpSystem(pump)
    k = system.constants
    op = system.operating_point(830.0, 0.0, 0.0)
    g_l = kernels.leakage_flow(float(op.outlet_pressure_pa), k)[1]
    r_o = kernels.ofca_pressure_drop(float(op.engine_flow_m3s), k)[1]
    rate = pump.gallery_bulk_modulus / pump.gallery.volume * (1.0 / k.g1 + g_l / (1.0 + g_l * r_o))
    assert g_l * k.g1 > 0.3
    tau = 1.0 / rate
    ts = _run(pump, steps([0.0, 0.002], [800.0, 830.0], 0.002 + 12 * tau), 1e5, "fast")
    settled = float(characteristic(PumpSystem(with_overrides(pump, OFF)), [830.0])["gallery_pressure_pa"].iloc[0])
    assert _fitted_time_constant(ts, 0.002, tau, settled) == pytest.approx(tau, rel=0.01)


# -- the stiff limit ------------------------------------------------------------------------------------
def test_a_stiff_volume_converges_to_the_model_without_it():
    """A step 1000 -> 3000 rpm into regulation, output at 20 kHz: the largest difference from the model
    without the volume (after the step's instant, where that model jumps) falls about tenfold with
    each tenfold smaller V_g (the lag is ~tau dP_g/dt, tau ~ V_g), and is below 0.5 % pu in P_g, e
    and h from V_g = 7 cm3 (tau = 3 us) on."""
    profile = steps([0.0, 0.02], [1000.0, 3000.0], 0.06)
    off = _run(with_overrides(gallery_pump(), OFF), profile, 2e4, "fast")
    after = off["time_s"].to_numpy() > 0.02
    cols = ("gallery_pressure_pu", "eccentricity_pu", "valve_opening_pu")
    errors = []
    for volume in (7e-4, 7e-5, 7e-6, 7e-7):
        ts = _run(with_overrides(gallery_pump(), {"gallery.volume": volume}), profile, 2e4, "fast")
        errors.append([float(np.abs(ts[c] - off[c])[after].max()) for c in cols])
    errors = np.array(errors)
    assert errors[0, 0] > 0.5 and errors[0, 2] > 0.05        # the shipped volume: a visible lag in P_g, h
    assert np.all(errors[2:] <= TOL_PU)
    assert np.all(errors[1:, 1:] <= 0.3 * errors[:-1, 1:])   # e and h: about linear in V_g
    assert np.all(np.diff(errors[:, 0]) < 0.0) and errors[3, 0] <= 0.2 * errors[2, 0]


def test_large_bulk_modulus_is_the_same_limit():
    """tau depends on V_g / K only: K x100 is V_g / 100 (to the solvers' tolerance)."""
    profile = steps([0.0, 0.02], [1000.0, 3000.0], 0.04)
    a = _run(with_overrides(gallery_pump(), {"gallery.volume": 7e-6}), profile, 2e4, "fast")
    b = _run(with_overrides(gallery_pump(), {"gallery.bulk_modulus": 1e11}), profile, 2e4, "fast")
    for col in ("gallery_pressure_pu", "eccentricity_pu", "valve_opening_pu"):
        assert np.abs(a[col] - b[col]).max() <= 1e-4, col


# -- flow conservation at every output sample ------------------------------------------------------------
@pytest.mark.parametrize("solver", ["fast", "reference"])
def test_flows_balance_at_every_output_sample(solver):
    """Chamber, leakage, a relief valve that opens and a varying oil temperature, a speed ramp of 1 ms
    from 1500 to 3500 rpm, output at 100 kHz.  At every sample the outlet's balance Q_p = Q_in + Q_c +
    Q_leak + Q_relief holds (row 8c, to 1e-12 of the pump flow: the Newton iteration's tolerance),
    and between consecutive samples the gallery's continuity (row 8a), dP_g = K / V_g (Q_in - Q_e) dt
    integrated by the trapezoidal rule: its residual, a pressure, within 1e-4 pu per sample and 1e-3
    pu summed over the run for the fast solver (measured 3e-5 and 5e-4: it conserves to its own
    tolerance, rtol 1e-4 of P_g ~ 1e-4 pu a step), ten times less for the tight reference (measured
    5e-7 and 2e-5; the trapezoid's own error at 10 us against tau ~ 0.3 ms is below that)."""
    pump = with_overrides(load_pump(CONFIGS / "pumps" / "reference_temperature.yaml"),
                          {"gallery.volume": 7e-4, **CHAMBER, "leakage.slip_coefficient": 1e-7,
                           "relief.cracking_pressure": 3.4e5, "relief.flow_gain": 5e-9})
    profile = table([0.0, 0.02, 0.021, 0.05], [1500.0, 1500.0, 3500.0, 3500.0], temperatures_c=[60, 60, 61, 62])
    ts = _run(pump, profile, 1e5, solver)
    qp, qf, qe = (ts[c].to_numpy() for c in ("pump_flow_m3s", "gallery_inflow_m3s", "engine_flow_m3s"))
    rest = (ts.gallery_inflow_m3s + ts.control_flow_m3s + ts.leakage_flow_m3s + ts.relief_flow_m3s).to_numpy()
    np.testing.assert_allclose(rest, qp, rtol=0, atol=1e-12 * np.abs(qp).max())
    assert ts.relief_flow_m3s.max() > 0.0 and ts.leakage_flow_m3s.min() > 0.0 and np.abs(qf - qe).max() > 1e-5
    t, pg = ts.time_s.to_numpy(), ts.gallery_pressure_pa.to_numpy()
    assert np.ptp(pg) > 0.2 * pump.per_unit.pressure
    rate = pump.gallery_bulk_modulus / pump.gallery.volume
    residual = (np.diff(pg) - rate * 0.5 * np.diff(t) * ((qf - qe)[1:] + (qf - qe)[:-1])) / pump.per_unit.pressure
    scale = 1.0 if solver == "fast" else 0.1
    assert np.abs(residual).max() <= 1e-4 * scale
    assert np.abs(np.cumsum(residual)).max() <= 1e-3 * scale


# -- the floor: P_g near 0 gauge while the pump delivers less than the engine takes there ------------------
@pytest.mark.parametrize("solver", ["fast", "reference"])
def test_floor_band_while_the_pump_delivers_less_than_the_engine_takes_at_zero_gauge(solver):
    """A start from 0 rpm: below ~170 rpm the pump delivers less than Q_0 = -g0 / g1 (4 L/min), where
    the model without the volume clamps P_g at 0 and the engine takes all.  With the volume P_g stays
    within the 1 kPa band below 0 gauge (row 8b), the engine never returns oil (Q_e >= 0) and takes
    what the OFCA passes (quasi-static: the band's pole is ~1e5 1/s); above, P_g is the model's
    without the volume."""
    pump = gallery_pump()
    profile = ramp(0.0, 600.0, 3.0)
    ts = _run(pump, profile, 1000.0, solver)
    off = _run(with_overrides(pump, OFF), profile, 1000.0, "fast")
    k = PumpSystem(pump).constants
    q0 = -k.g0 / k.g1
    band = kernels.FLOOR_BAND_PA
    pg, qe, qf = ts.gallery_pressure_pa.to_numpy(), ts.engine_flow_m3s.to_numpy(), ts.gallery_inflow_m3s.to_numpy()
    low = ts.pump_flow_m3s.to_numpy() < q0
    assert low.sum() > 500 and np.all(qe >= 0.0)
    assert np.all(pg >= -band * (1 + 1e-6)) and np.all(pg[low] <= 0.0)
    assert np.abs(qe - qf)[low].max() <= 1e-3 * q0
    high = ts.pump_flow_m3s.to_numpy() > 1.2 * q0
    assert np.abs(pg - off.gallery_pressure_pa.to_numpy())[high].max() <= 1e-3 * pump.per_unit.pressure
    assert np.all(off.gallery_pressure_pa.to_numpy()[low] == 0.0)


# -- settled values and the linear verdict ---------------------------------------------------------------
@pytest.mark.parametrize("extra", [{}, CHAMBER], ids=["gallery", "gallery-chamber"])
def test_settled_values_are_the_statics_without_the_volume(extra):
    """Holds of 2 s at 800-4000 rpm: the end of each hold within 0.5 % pu of the static curve of the
    pump without the volume (the volume adds dynamics, not statics)."""
    pump = with_overrides(gallery_pump(), extra)
    speeds, hold = (800.0, 1500.0, 2500.0, 4000.0), 2.0
    times = [hold * i for i in range(len(speeds))]
    ts = _run(pump, steps(times, list(speeds), hold * len(speeds)), 10.0, "fast")
    static = characteristic(PumpSystem(with_overrides(pump, OFF)), list(speeds))
    for i, speed in enumerate(speeds):
        row = ts.iloc[int(np.argmin(np.abs(ts["time_s"].to_numpy() - (times[i] + hold - 0.1))))]
        for col in ("gallery_pressure_pu", "eccentricity_pu", "valve_opening_pu"):
            assert abs(row[col] - static[col].iloc[i]) <= TOL_PU, (speed, col, row[col], static[col].iloc[i])
        assert row["gallery_inflow_m3s"] == pytest.approx(row["engine_flow_m3s"], rel=1e-4)


CASES = [("reference", 1500.0), ("reference", 2500.0), ("reference", 4000.0), ("thesis-damping", 1500.0),
         ("thesis-damping", 2500.0)]


@pytest.mark.parametrize("design,speed", CASES, ids=[f"{d}-{n:g}" for d, n in CASES])
def test_eigenvalue_verdict_agrees_with_simulated_oscillation(design, speed):
    """The reference's effective damping stays stable with the volume; the thesis damping (eq 2.14),
    unstable from ~2100 rpm without it (the ring's pair), is unstable from ~1250 rpm with it: the
    gallery's lag in the spool's feedback destabilises the spool's 215 Hz mode between cracking and
    onset (docs/model.md, "Known behaviour").  Simulated: a ramp from 700 rpm in 3 s and a 2 s hold;
    oscillating = the opening swings by more than 0.01 d_h over the last 0.5 s (at 1500 rpm the ring
    rests on its stop, where the ``oscillating`` metric, counted in regulation only, does not look;
    in regulation that metric must agree too)."""
    pump = gallery_pump()
    if design == "thesis-damping":
        pump = with_overrides(pump, {"spool.damping": None, "ring.damping": None})
    unstable = bool(np.any(eigenvalues(PumpSystem(pump), speed).real > 0.0))
    assert unstable == (design == "thesis-damping")
    run = simulate(pump, Scenario(ramp(700.0, speed, 3.0, hold_s=2.0), 2000.0), solver="fast")
    assert run.status == "ok", run.message
    ts = run.timeseries
    swing = np.ptp(ts["valve_opening_pu"].to_numpy()[ts["time_s"].to_numpy() > 4.5])
    assert (swing > 0.01) == unstable and (swing < 1e-4 or unstable), swing
    if speed > 2000.0:
        assert bool(run.metrics["oscillating"]) == unstable


# -- off: the results from before the volume existed, bit for bit ---------------------------------------
# values of main at 0cb631c (before the gallery volume), printed with repr: a change of the four- or
# five-state numerics (not of their results' accuracy) would show here first; regenerate deliberately
BEFORE = {
    ("reference.yaml", "fast"): {"gallery_pressure_pa": (105384.60334913607, 304197.83035862475, 310366.31530423247),
                                 "ring_position_m": (0.0, 0.0007934035126240002, 0.001950319273923107),
                                 "spool_position_m": (0.0, 0.0008081455548325606, 0.000846305861870842)},
    # the reference solver's: regenerated at 545947d, where the plain-Python kernels took the products
    # numba computes for squares and cubes (CHANGELOG.md; before: P_g 304200.1406149115 at row 120)
    ("reference.yaml", "reference"): {"gallery_pressure_pa": (105384.60334913607, 304200.1406170575, 310366.2420758031),
                                      "ring_position_m": (0.0, 0.0007933827259547784, 0.0019503196794105142),
                                      "spool_position_m": (0.0, 0.0008081473949675691, 0.0008463057297994225)},
    ("reference_chamber.yaml", "fast"): {"gallery_pressure_pa": (153092.70722856224, 303342.3901613626, 293991.011083813),
                                         "ring_position_m": (0.0, 0.0014128661372991768, 0.0018302373671148166),
                                         "spool_position_m": (0.0, 0.0009738705642043375, 0.0005706316120001818)},
}
ENERGY_BEFORE = {("reference.yaml", "fast"): 3911.7899344784223, ("reference.yaml", "reference"): 3911.789738404088,
                 ("reference_chamber.yaml", "fast"): 929.2238177395215}


@pytest.mark.parametrize("pump_file,solver", list(BEFORE), ids=[f"{p}-{s}" for p, s in BEFORE])
def test_without_the_volume_the_results_are_those_from_before_it_bit_for_bit(pump_file, solver):
    """A pump file without ``gallery`` (and one with ``gallery: {volume: null}``) runs the four- or
    five-state model it ran before the volume existed: the same numbers to the last bit (the
    reference pump on ramp(0, 4000, 20), both solvers, the reference solver at rtol 1e-6; the
    chamber pump on speed jumps, fast solver)."""
    from model.params import pump_from_dict, to_dict

    pump = load_pump(CONFIGS / "pumps" / pump_file)
    explicit = pump_from_dict({**to_dict(pump), "gallery": {"volume": None}})
    chamber = pump.chamber.compressible
    profile = steps([0, 1, 2, 3], [1000, 3000, 1500, 3500], 4) if chamber else ramp(0, 4000, 20)
    rows = (5, 15, 35) if chamber else (37, 120, 199)
    options = SolverOptions(rtol=1e-6, atol_pu=1e-9) if solver == "reference" else None
    for p in (pump, explicit):
        assert PumpSystem(p).n_states == (5 if chamber else 4)
        run = simulate(p, Scenario(profile, 10.0), solver=solver, options=options)
        for col, values in BEFORE[(pump_file, solver)].items():
            assert tuple(float(run.timeseries[col].iloc[r]) for r in rows) == values, col
        assert run.metrics["cycle_energy_j"] == ENERGY_BEFORE[(pump_file, solver)]
        np.testing.assert_array_equal(run.timeseries["gallery_inflow_m3s"], run.timeseries["engine_flow_m3s"])
