"""Design sizes, seeded reproducibility and run ids (pipeline/designs.py).

Expected sizes are the closed forms of each design: one-at-a-time 1 + sum(levels - 1) when the
base level is among the levels (the base run is shared), full factorial prod(levels), Morris
(k + 1) r, Saltelli N (2k + 2) with second-order indices.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import model
from model.params import load_pump
from pipeline import designs
from pipeline.designs import DesignError, Factor, check_design, expand, resolve_cases, run_id_for


def scaled(key, base, scales):
    return Factor(key, base, levels=tuple(s * base for s in scales), scales=tuple(scales))


def ranged(key, lo, hi, base=None):
    return Factor(key, base if base is not None else (lo + hi) / 2, bounds=(lo, hi))


LEVEL_FACTORS = [scaled("spool.spring_rate", 4000.0, [0.5, 1, 1.5, 2]),
                 scaled("ring.spring_rate", 2.0e4, [0.5, 1, 1.5, 2]),
                 Factor("orifice.diameter", 1.2e-3, levels=(1.0e-3, 1.4e-3))]
RANGE_FACTORS = [ranged("spool.spring_rate", 3000.0, 5000.0), ranged("ring.spring_rate", 1.5e4, 2.5e4),
                 ranged("orifice.diameter", 1.0e-3, 1.4e-3)]


def cases(name, factors, seed=7, **options):
    return expand(name, check_design(name, options, factors), factors, seed)


def unit_sample(cs, factors):
    lo = np.array([f.bounds[0] for f in factors])
    hi = np.array([f.bounds[1] for f in factors])
    return (np.array([[c.values[f.key] for f in factors] for c in cs]) - lo) / (hi - lo)


# ------------------------------------------------------------------------------------ sizes


def test_one_at_a_time_size_shares_the_base_run():
    cs = cases("one_at_a_time", LEVEL_FACTORS)
    # base in the first two factors' scales: 1 + (4-1) + (4-1); the third has no base level: + 2
    assert len(cs) == 1 + 3 + 3 + 2
    assert cs[0].label == "base" and cs[0].values == {f.key: f.base for f in LEVEL_FACTORS}
    assert len({tuple(sorted(c.values.items())) for c in cs}) == len(cs)


def test_one_at_a_time_varies_one_factor_at_a_time():
    for c in cases("one_at_a_time", LEVEL_FACTORS)[1:]:
        changed = [f.key for f in LEVEL_FACTORS if c.values[f.key] != f.base]
        assert changed == [c.tags["varied"]]
    spool = [c for c in cases("one_at_a_time", LEVEL_FACTORS) if c.tags["varied"] == "spool.spring_rate"]
    assert [c.values["spool.spring_rate"] for c in spool] == [2000.0, 6000.0, 8000.0]
    assert [c.label for c in spool] == ["spool.spring_rate x0.5", "spool.spring_rate x1.5", "spool.spring_rate x2"]


def test_one_at_a_time_without_factors_is_the_base_run():
    assert [c.label for c in cases("one_at_a_time", [])] == ["base"]


def test_full_factorial_is_every_combination():
    cs = cases("full_factorial", LEVEL_FACTORS)
    assert len(cs) == math.prod(len(f.levels) for f in LEVEL_FACTORS) == 32
    assert len({tuple(c.values[f.key] for f in LEVEL_FACTORS) for c in cs}) == 32


@pytest.mark.parametrize("name, options, size", [
    ("latin_hypercube", {"samples": 20}, 20),
    ("sobol", {"samples": 16}, 16),
    ("halton", {"samples": 13}, 13),
    ("morris", {"trajectories": 5}, (3 + 1) * 5),
    ("saltelli", {"samples": 8}, 8 * (2 * 3 + 2)),
])
def test_sampled_design_sizes_bounds_and_seed(name, options, size):
    first = cases(name, RANGE_FACTORS, seed=11, **options)
    again = cases(name, RANGE_FACTORS, seed=11, **options)
    other = cases(name, RANGE_FACTORS, seed=12, **options)
    assert len(first) == size
    assert [c.values for c in first] == [c.values for c in again]          # bit-identical
    assert [c.values for c in first] != [c.values for c in other]
    u = unit_sample(first, RANGE_FACTORS)
    assert np.all((u >= 0) & (u <= 1))


def test_latin_hypercube_puts_one_sample_in_each_stratum():
    # the defining property of an LHS: each factor has exactly one sample per 1/n interval
    n = 25
    u = unit_sample(cases("latin_hypercube", RANGE_FACTORS, samples=n), RANGE_FACTORS)
    for j in range(u.shape[1]):
        assert sorted(np.floor(u[:, j] * n).astype(int)) == list(range(n))


@pytest.mark.parametrize("d, n, scramble, seed", [(1, 1, True, 0), (3, 25, True, 7), (6, 4000, True, 20240605),
                                                   (8, 17, False, 3), (2, 2, False, 0), (12, 300, True, 2**40)])
def test_latin_hypercube_draws_scipys_samples(d, n, scramble, seed):
    # the numpy sampler (no scipy.stats import at a study's start) draws what scipy's engine does,
    # to the bit, so that a study's cases -- and its run ids -- are those scipy would give
    from scipy.stats import qmc

    expected = qmc.LatinHypercube(d, scramble=scramble, rng=seed).random(n)
    got = designs.latin_hypercube(d, n, scramble, seed)
    assert got.shape == (n, d) and got.dtype == expected.dtype
    assert np.array_equal(got, expected)


def test_a_latin_hypercube_study_does_not_import_scipy_stats():
    import subprocess
    import sys

    code = ("import sys; from pipeline.designs import Factor, check_design, expand; "
            "f = [Factor('a', 1.0, bounds=(0.0, 2.0)), Factor('b', 1.0, bounds=(0.0, 2.0))]; "
            "expand('latin_hypercube', check_design('latin_hypercube', {'samples': 9}, f), f, 1); "
            "print('scipy.stats' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_saltelli_rows_are_analysable_by_salib():
    from SALib.analyze import sobol

    factors = [ranged("a", -math.pi, math.pi), ranged("b", -math.pi, math.pi), ranged("c", -math.pi, math.pi)]
    cs = cases("saltelli", factors, seed=3, samples=1024)
    x = np.array([[c.values[f.key] for f in factors] for c in cs])
    # Ishigami function: first-order indices 0.314, 0.442, 0 (Saltelli et al. 2008)
    y = np.sin(x[:, 0]) + 7 * np.sin(x[:, 1]) ** 2 + 0.1 * x[:, 2] ** 4 * np.sin(x[:, 0])
    s1 = sobol.analyze(designs.salib_problem(factors), y, seed=3)["S1"]
    np.testing.assert_allclose(s1, [0.314, 0.442, 0.0], atol=0.05)


# ------------------------------------------------------------------------ design/factor fit


@pytest.mark.parametrize("name, factors, options, key", [
    ("one_at_a_time", RANGE_FACTORS, {}, "factors.spool.spring_rate"),
    ("latin_hypercube", LEVEL_FACTORS, {"samples": 10}, "factors.spool.spring_rate"),
    ("latin_hypercube", RANGE_FACTORS, {}, "design.samples"),
    ("latin_hypercube", RANGE_FACTORS, {"samples": 10, "sample": 3}, "design.sample"),
    ("sobol", RANGE_FACTORS, {"samples": 100}, "design.samples"),
    ("morris", RANGE_FACTORS, {"trajectories": 4, "num_levels": 3}, "design.num_levels"),
    ("latin_hypercube", [], {"samples": 10}, "factors"),
    ("one_at_a_tim", LEVEL_FACTORS, {}, "design"),
    ("list", LEVEL_FACTORS, {"cases": [{"spool.spring_rate": 1.0}]}, "factors"),
])
def test_design_that_does_not_fit_is_refused(name, factors, options, key):
    with pytest.raises(DesignError) as err:
        check_design(name, options, factors)
    assert err.value.key == key


def test_unknown_design_suggests_the_closest():
    with pytest.raises(DesignError, match="did you mean 'one_at_a_time'"):
        check_design("one_at_a_tim", {}, [])


# ------------------------------------------------------------------------------- run ids


CONTEXT = {"scenario": {"profile": {"kind": "ramp", "start_rpm": 0, "end_rpm": 3000, "duration_s": 50},
                        "output_rate_hz": 10.0}, "solver": "reference", "solver_options": {}}


def test_run_id_is_stable_and_sensitive_to_every_input(monkeypatch):
    base = run_id_for({"pump": {"a": 1.0}, **CONTEXT})
    assert base == run_id_for({"pump": {"a": 1}, **CONTEXT})            # 1 and 1.0 are the same input
    assert len(base) == 16 and int(base, 16) >= 0
    assert base != run_id_for({"pump": {"a": 1.0 + 1e-12}, **CONTEXT})
    assert base != run_id_for({"pump": {"a": 1.0}, **{**CONTEXT, "solver": "fast"}})
    assert base != run_id_for({"pump": {"a": 1.0}, **{**CONTEXT, "scenario": {"output_rate_hz": 5.0}}})
    monkeypatch.setattr(designs, "MODEL_VERSION", model.MODEL_VERSION + "-next")
    assert base != run_id_for({"pump": {"a": 1.0}, **CONTEXT})


def test_resolve_cases_hashes_the_resolved_pump_and_flags_invalid_combinations(doe):
    pump = load_pump(doe.pump_file)
    factors = [ranged("geometry.rotor_radius", 0.0235, 0.0245), ranged("geometry.max_eccentricity", 0.0030, 0.0045)]
    resolved = resolve_cases(cases("latin_hypercube", factors, seed=5, samples=40), pump, CONTEXT)
    invalid = [rc for rc in resolved if rc.invalid]
    valid = [rc for rc in resolved if not rc.invalid]
    # rotor + e_max >= ring radius 0.028 is rejected by the parameter checks, nothing else is
    for rc in resolved:
        too_big = rc.case.values["geometry.rotor_radius"] + rc.case.values["geometry.max_eccentricity"] >= 0.028
        assert bool(rc.invalid) == too_big
    assert invalid and valid
    assert all("max_eccentricity" in rc.invalid and rc.pump is None for rc in invalid)
    assert len({rc.run_id for rc in resolved}) == len(resolved)
    again = resolve_cases(cases("latin_hypercube", factors, seed=5, samples=40), pump, CONTEXT)
    assert [rc.run_id for rc in again] == [rc.run_id for rc in resolved]


@pytest.mark.parametrize("pump_file, factors", [
    ("reference.yaml", [ranged("spool.spring_rate", 3000.0, 5000.0), ranged("orifice.diameter", 1.0e-3, 1.4e-3),
                        ranged("valve.hole_diameter", 2.0e-3, 3.0e-3), ranged("ring.precompression", 1e-3, 4e-3)]),
    # an optional section that the base pump leaves out and the cases switch on (and off: 0 is "off")
    ("reference.yaml", [ranged("leakage.slip_coefficient", 0.0, 1e-8)]),
    ("reference_leakage.yaml", [ranged("leakage.slip_coefficient", 1e-9, 1e-8), ranged("relief.cracking_pressure", 4e5, 6e5)]),
    ("reference_gallery.yaml", [ranged("gallery.volume", 1e-4, 1e-3), ranged("oil.kinematic_viscosity", 1e-5, 3e-5)]),
])
def test_run_ids_from_shared_sections_are_those_of_the_whole_pump(pump_file, factors):
    # resolve_cases encodes the sections a case leaves as they are once; each id must still be
    # the digest of the whole resolved pump (run_id_for), or resumed studies would run again
    pump = load_pump(Path(__file__).resolve().parents[2] / "configs" / "pumps" / pump_file)
    some = cases("latin_hypercube", factors, seed=11, samples=30)
    some.append(designs.Case(len(some), "zero", {factors[0].key: 0.0}, {}, 0.0))
    for rc in resolve_cases(some, pump, CONTEXT):
        if rc.invalid:
            continue
        assert rc.run_id == run_id_for({"pump": designs._pump_params(rc.pump), **CONTEXT})


def test_one_at_a_time_tags_split_multipliers_from_values():
    """A scale factor's level is a multiplier and an absolute value; a values factor's only a value."""
    scaled = Factor("spool.spring_rate", 4000.0, levels=(2000.0, 4000.0, 8000.0), scales=(0.5, 1.0, 2.0))
    valued = Factor("ring.spring_rate", 3.0e4, levels=(2.0e4, 4.0e4))
    tags = [c.tags for c in expand("one_at_a_time", {}, [scaled, valued], 0)]
    assert tags[0]["varied"] == "" and tags[0]["level_scale"] == 1.0 and math.isnan(tags[0]["level_value"])
    assert [(t["varied"], t["level_scale"], t["level_value"]) for t in tags[1:3]] == [
        ("spool.spring_rate", 0.5, 2000.0), ("spool.spring_rate", 2.0, 8000.0)]
    assert [t["level_value"] for t in tags[3:]] == [2.0e4, 4.0e4]
    assert all(math.isnan(t["level_scale"]) for t in tags[3:])


@pytest.mark.parametrize("name, options", [
    ("one_at_a_time", {}), ("full_factorial", {}), ("latin_hypercube", {"samples": 7}), ("sobol", {"samples": 8}),
    ("halton", {"samples": 5}), ("morris", {"trajectories": 3}), ("saltelli", {"samples": 8}),
    ("saltelli", {"samples": 8, "second_order": False}), ("list", {"cases": [{"spool.mass": 0.01}] * 3}),
])
def test_design_size_is_known_before_expanding(name, options):
    """design_size (used to refuse oversized designs up front) equals the rows the builder makes."""
    kind = designs.DESIGNS[name].factor_kind
    factors = LEVEL_FACTORS if kind == "levels" else [] if kind == "none" else \
        [ranged("spool.spring_rate", 2000, 6000), ranged("ring.spring_rate", 1e4, 3e4), ranged("spool.mass", 5e-3, 2e-2)]
    checked = check_design(name, options, factors)
    assert designs.design_size(name, checked, factors) == len(expand(name, checked, factors, 0))
