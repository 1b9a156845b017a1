"""The fast solver against a tight reference with the gallery volume (P_g a state), live.

The same check as ``test_fast_accuracy_chamber.py`` (its tolerances, the 0.5 % pu target) for the
five- and six-state models: ``configs/pumps/reference_gallery.yaml`` on a ramp through crack and
onset, on speed jumps (where P_g now rises with the gallery's time constant), on an excerpt of the
dyno-like cycle and on the whole thesis ramp (700 -> 4000 rpm in 600 s); the gallery with the
compressible spring chamber on the jumps; the thesis damping's limit cycle with the gallery; and
every addition at once (chamber, leakage, relief valve, a warm-up).

Expected values: the reference solver (scipy Radau, plain-Python right-hand side) at rtol 1e-9,
atol 1e-12 of each stroke and of per_unit.pressure for P2 and P_g.
"""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from accuracy_checks import TOL_PU, metric_disagreements
from model.params import load_pump, with_overrides
from model.profiles import load_table, ramp, steps, table
from model.simulate import Scenario, simulate
from model.solver import SolverOptions

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
TIGHT = SolverOptions(rtol=1e-9, atol_pu=1e-12)
SERIES = ("gallery_pressure_pu", "eccentricity_pu", "valve_opening_pu")
CHAMBER = {"chamber.compressible": True, "chamber.volume": 9.0e-6}


def _dyno_excerpt(t_end=40.0):
    full = load_table(CONFIGS / "profiles" / "dyno_like_speed.csv")
    keep = full.times_s <= t_end
    return table(full.times_s[keep], full.speeds_rpm[keep], description=f"dyno-like cycle to {t_end:g} s")


PROFILES = {
    "ramp": lambda: ramp(0, 4000, 20),                                     # crack, onset, 4000 rpm
    "jumps": lambda: steps([0, 1, 2, 3], [1000, 3000, 1500, 3500], 4),       # speed jumps, stops
    "dyno": _dyno_excerpt,                                                  # the study cycle's knots
    "thesis-ramp": lambda: ramp(700.0, 4000.0, 600.0),                      # Fig 3.1 (reference ~13 s)
    "cycle": lambda: steps([0.0], [2500.0], 0.3),                           # thesis damping: limit cycle
}


@lru_cache(maxsize=None)
def pump_of(design: str):
    gallery = load_pump(CONFIGS / "pumps" / "reference_gallery.yaml")
    return {"gallery": lambda: gallery,
            "gallery-chamber": lambda: with_overrides(gallery, CHAMBER),
            "gallery-thesis-damping": lambda: with_overrides(gallery, {"spool.damping": None, "ring.damping": None}),
            }[design]()


CASES = [("gallery", "ramp"), ("gallery", "jumps"), ("gallery", "dyno"), ("gallery", "thesis-ramp"),
         ("gallery-chamber", "jumps"), ("gallery-thesis-damping", "cycle")]


@pytest.mark.slow
@pytest.mark.parametrize("design,profile", CASES, ids=[f"{d}-{p}" for d, p in CASES])
def test_fast_matches_tight_reference_with_the_gallery(design, profile):
    pump = pump_of(design)
    assert pump.gallery.volume is not None
    scenario = Scenario(PROFILES[profile](), 10.0)
    ref = simulate(pump, scenario, solver="reference", options=TIGHT)
    fast = simulate(pump, scenario, solver="fast")
    assert ref.status == "ok" and fast.status == "ok", (ref.message, fast.message)
    got, want = fast.metrics, ref.metrics
    limit_cycle = bool(want["oscillating"])
    assert bool(got["oscillating"]) == limit_cycle == (profile == "cycle")
    if not limit_cycle:
        cols = SERIES + (("spring_chamber_pressure_pa",) if pump.chamber.compressible else ())
        for col in cols:
            scale = pump.per_unit.pressure if col.endswith("_pa") else 1.0
            err = np.abs(fast.timeseries[col].to_numpy() - ref.timeseries[col].to_numpy()).max() / scale
            assert err <= TOL_PU, (col, err)
    bad = metric_disagreements(got, want, pump.per_unit.pressure, limit_cycle)
    assert got["open_from_start"] == want["open_from_start"]
    assert not bad, bad


def test_fast_matches_tight_reference_with_gallery_chamber_leakage_relief_and_warm_up():
    """Every addition at once: P2 and P_g states, Wilson slip (C_s = 1e-7), a relief valve cracking at
    3.4 bar and the oil warming 30 -> 110 C along the profile (the gallery law following the oil,
    row 23, so the gallery's time constant V_g g1(T) / K shortens as it warms)."""
    pump = with_overrides(load_pump(CONFIGS / "pumps" / "reference_temperature.yaml"),
                          {"gallery.volume": 7.0e-4, **CHAMBER, "leakage.slip_coefficient": 1.0e-7,
                           "relief.cracking_pressure": 3.4e5, "relief.flow_gain": 5e-9})
    profile = table([0, 4, 8, 12], [0, 1500, 2500, 4000], temperatures_c=[30, 60, 90, 110])
    scenario = Scenario(profile, 10.0)
    ref = simulate(pump, scenario, solver="reference", options=TIGHT)
    fast = simulate(pump, scenario, solver="fast")
    assert ref.status == "ok" and fast.status == "ok", (ref.message, fast.message)
    for col in SERIES + ("spring_chamber_pressure_pa", "gallery_inflow_m3s"):
        scale = {"_pa": pump.per_unit.pressure, "m3s": pump.per_unit.flow}.get(col[-4:] if col.endswith("m3s") else col[-3:], 1.0)
        err = np.abs(fast.timeseries[col].to_numpy() - ref.timeseries[col].to_numpy()).max() / scale
        assert err <= TOL_PU, (col, err)
    bad = metric_disagreements(fast.metrics, ref.metrics, pump.per_unit.pressure, False)
    assert not bad, bad
    ts = fast.timeseries
    assert ts.volumetric_efficiency.min() < 0.99 and ts.relief_flow_m3s.max() > 0.0
    assert ts.ring_position_m.max() > 0.0 and ts.oil_viscosity_m2s.iloc[0] > 4 * ts.oil_viscosity_m2s.iloc[-1]
