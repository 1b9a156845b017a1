"""The fast solver against the reference solver at tight tolerance, computed live (issue 5).

Expected values: ``model.solver.integrate`` (scipy Radau, plain-Python right-hand side) at
rtol 1e-9 / atol 1e-12 strokes, for the reference pump and a seeded Latin hypercube of 8 designs
over +-50 % of springs, areas, diameters and damping, on the thesis ramp (700 -> 4000 rpm in
600 s) and on a 90 s excerpt of the dyno-like cycle (90 knots). P_g, e and h must agree within
0.5 % pu (max abs on the 10 Hz grid) and the oscillation flag must be identical.
"""
import numpy as np
import pytest
from joblib import Parallel, delayed
from scipy.stats import qmc

from model.params import get_value, with_overrides
from model.profiles import load_table, ramp, table
from model.simulate import Scenario, simulate
from model.solver import SolverOptions

FACTORS = ("spool.spring_rate", "ring.spring_rate", "ring.pilot_area", "orifice.diameter",
           "valve.hole_diameter", "spool.damping", "ring.damping")
TIGHT = SolverOptions(rtol=1e-9, atol_pu=1e-12)
TOL_PU = 5e-3


def designs(pump, n=8, seed=2013):
    unit = qmc.LatinHypercube(d=len(FACTORS), seed=seed).random(n)
    base = np.array([get_value(pump, k) for k in FACTORS])
    for row in unit:
        yield with_overrides(pump, dict(zip(FACTORS, base * (0.5 + row))))


@pytest.fixture(scope="module")
def profiles(reference_path):
    full = load_table(reference_path.parents[1] / "profiles" / "dyno_like_speed.csv")
    keep = full.times_s <= 90
    return {"thesis_ramp": ramp(700, 4000, 600), "dyno_90s": table(full.times_s[keep], full.speeds_rpm[keep])}


@pytest.mark.parametrize("profile_name", ["thesis_ramp", "dyno_90s"])
def test_fast_within_half_a_percent_of_tight_reference(reference_pump, profiles, profile_name):
    profile = profiles[profile_name]
    pumps = [reference_pump, *designs(reference_pump)]
    # the references are plain Python, ~3 s each: two processes halve the test's time
    refs = Parallel(n_jobs=2)(delayed(simulate)(pump, Scenario(profile), options=TIGHT) for pump in pumps)
    worst = 0.0
    for pump, ref in zip(pumps, refs):
        fast = simulate(pump, Scenario(profile), solver="fast")
        assert ref.success and fast.success, (ref.message, fast.message)
        assert fast.metrics["oscillating"] == ref.metrics["oscillating"]
        for col in ("gallery_pressure_pu", "eccentricity_pu", "valve_opening_pu"):
            err = float(np.max(np.abs(fast.timeseries[col].to_numpy() - ref.timeseries[col].to_numpy())))
            worst = max(worst, err)
            assert err < TOL_PU, (profile_name, col, err)
        for key in ("cracking_speed_rpm", "onset_speed_rpm"):
            a, b = fast.metrics[key], ref.metrics[key]
            assert (np.isnan(a) and np.isnan(b)) or a == pytest.approx(b, rel=5e-3), key
    assert worst > 0.0  # the two solvers are independent computations
