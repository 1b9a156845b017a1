"""benchmarks/bench_tolerance.py reads the accuracy fixture's verdicts right: at the fast solver's
default tolerance it finds what tests/integration/test_fast_accuracy.py asserts (nothing off), and
at rtol 1e-3 it finds the runs that test would fail, named, and puts the default back."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from model import simulate as sim

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_tolerance", REPO / "benchmarks" / "bench_tolerance.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_default_tolerance_is_judged_as_the_fixture_tests_judge_it(bench):
    acc = bench.accuracy_module()
    default = sim.DEFAULT_OPTIONS["fast"]().rtol
    got = bench.accuracy(acc, default)
    assert got["runs"] == len(acc.RUNS) > 0
    assert got["metric_runs"] == [] and got["flag_runs"] == []
    assert 0.0 < got["worst_pu"] <= acc.TOL_PU
    assert sum(len(v) for v in got["parted"].values()) <= 3


def test_a_loose_tolerance_is_caught_and_the_default_restored(bench):
    acc = bench.accuracy_module()
    before = sim.DEFAULT_OPTIONS["fast"]()
    got = bench.accuracy(acc, 1e-3)
    assert sim.DEFAULT_OPTIONS["fast"]() == before
    assert got["worst_pu"] > acc.TOL_PU
    off = got["metric_runs"] + got["flag_runs"]
    assert off and all(isinstance(r, str) and "-" in r for r in off)
    # each run named as off fails the fixture's own metric test at that tolerance
    bench.with_rtol(1e-3)
    try:
        acc.fast_run.cache_clear()
        index = {acc.run_id(n, i): (n, i) for n, i in acc.RUNS}
        for run in off:
            with pytest.raises(AssertionError):
                acc.test_metrics_agree(*index[run])
    finally:
        sim.DEFAULT_OPTIONS["fast"] = bench.DEFAULT_FAST
        acc.fast_run.cache_clear()
    assert sum(got["metric_counts"].values()) >= len(got["metric_runs"])
