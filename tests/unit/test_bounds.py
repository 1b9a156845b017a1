"""Bounded inputs (issue 12): what would exhaust memory or crash a run is refused up front, in one
line naming the key, before any case is built.  Expected sizes are closed forms: a full factorial
has prod(levels) rows (10**10 here), a sampled design its ``samples``, a run duration x rate + 1
output samples.  Expected CSV line numbers are where the test put the rows.
"""
from __future__ import annotations

import time
import tracemalloc

import pytest

from pipeline.study import MAX_RUNS, MAX_SAMPLES, StudyError, load_study

TEN_KEYS = ("spool.mass", "spool.spring_rate", "spool.damping", "ring.mass", "ring.spring_rate", "ring.damping",
            "oil.density", "oil.bulk_modulus", "geometry.height", "ring.pilot_area")
TEN_LEVELS = [round(0.91 + 0.01 * i, 2) for i in range(10)]


def refused_fast_and_small(path, **limits) -> StudyError:
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        with pytest.raises(StudyError) as err:
            load_study(path, **limits)
        elapsed = time.perf_counter() - t0
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert elapsed < 1.0 and peak < 200e6, (elapsed, peak)
    return err.value


def test_a_ten_by_ten_full_factorial_is_refused_before_it_is_built(doe):
    path = doe.write_study(factors={k: {"scale": TEN_LEVELS} for k in TEN_KEYS}, design="full_factorial")
    err = refused_fast_and_small(path)
    assert err.key == "design" and "10,000,000,000 runs" in str(err) and f"{MAX_RUNS:,}" in str(err)
    assert "--max-runs" in str(err)
    # the limit is the user's to raise: 10**10 with a limit of 10**10 passes the bound (not expanded here)
    assert load_study(path, expand=False, max_runs=10**10).design == "full_factorial"


def test_a_billion_samples_exit_2_from_the_cli(doe, monkeypatch):
    monkeypatch.chdir(doe.tmp_path)
    path = doe.write_study(factors={"spool.spring_rate": {"range": [3000, 5000]}},
                           design={"name": "latin_hypercube", "samples": 10**9})
    assert "1,000,000,000 runs" in str(refused_fast_and_small(path))
    done = doe.invoke("validate", path, rc=2)
    assert done.output.count("\n") == 1 and "design: latin_hypercube expands to" in done.output
    assert doe.invoke("validate", path, "--max-runs", "5", rc=2).output.count("at most 5 ") == 1


@pytest.mark.parametrize("scenario", [
    {"profile": {"kind": "ramp", "start_rpm": 0, "end_rpm": 3000, "duration_s": 1e9}, "output_rate_hz": 10},
    {"profile": {"kind": "ramp", "start_rpm": 0, "end_rpm": 3000, "duration_s": 10}, "output_rate_hz": 1e9},
])
def test_output_samples_per_run_are_bounded(doe, scenario):
    err = refused_fast_and_small(doe.write_study(scenario=scenario))
    assert err.key == "scenario.output_rate_hz" and "1e+10 output samples" in str(err)
    assert f"{MAX_SAMPLES:,}" in str(err)
    ok = {"profile": scenario["profile"], "output_rate_hz": MAX_SAMPLES / scenario["profile"]["duration_s"] * 0.999}
    assert load_study(doe.write_study(scenario=ok), expand=False).output_rate_hz == ok["output_rate_hz"]


@pytest.mark.parametrize("speeds", [[1000, float("nan")], [float("inf")], [-1]])
def test_steady_speeds_must_be_finite(doe, speeds):
    err = refused_fast_and_small(doe.write_study(scenario={"profile": {"kind": "steady", "speeds_rpm": speeds}}))
    assert "finite speeds >= 0 rpm" in str(err)


@pytest.mark.parametrize("options, key, allowed", [
    ({"rtol": -1}, "solver_options.rtol", "0 < rtol < 1"),
    ({"rtol": 1.5}, "solver_options.rtol", "0 < rtol < 1"),
    ({"atol_pu": 0}, "solver_options.atol_pu", "> 0"),
    ({"max_step_s": -1e-3}, "solver_options.max_step_s", "> 0"),
    ({"max_events": 0.5}, "solver_options.max_events", "an integer >= 1"),
    ({"method": "FOO"}, "solver_options.method", "Radau, BDF, LSODA"),
])
def test_solver_options_are_checked_against_the_solver(doe, options, key, allowed):
    err = refused_fast_and_small(doe.write_study(solver_options=options))
    assert err.key == key and allowed in str(err)


def test_the_fast_solver_takes_no_other_method(doe):
    err = refused_fast_and_small(doe.write_study(solver="fast", solver_options={"method": "BDF"}))
    assert "allowed for solver fast: Radau" in str(err)
    assert load_study(doe.write_study(solver_options={"method": "BDF", "rtol": 1e-8}), expand=False).solver_options \
        == {"method": "BDF", "rtol": 1e-8}


@pytest.mark.parametrize("text, where", [
    ("label,spool.spring_rate\nsoft,3000\nstiff,5000,7\n", "line 3: 3 cell(s), the header has 2"),
    ("label,spool.spring_rate,ring.spring_rate\nsoft,3000\n", "line 2: 2 cell(s), the header has 3"),
    ("# cases\nlabel,spool.spring_rate\nsoft,3000\nstiff,abc\n", "line 4, column spool.spring_rate: got 'abc'"),
    ("label,spool.spring_rate\nsoft,\n", "line 2, column spool.spring_rate: got ''"),
])
def test_a_ragged_or_bad_csv_row_names_its_line_and_cell(doe, tmp_path, text, where):
    (tmp_path / "cases.csv").write_text(text)
    err = refused_fast_and_small(doe.write_study(factors=None, design={"name": "csv", "path": "cases.csv"}))
    assert err.key == "design.path" and where in str(err)


def test_a_measured_trace_outside_the_simulated_time_is_refused(doe, tmp_path):
    """The short ramp lasts 10 s (DoeHelpers.short_ramp): a trace up to 12 s would give NaN errors."""
    (tmp_path / "trace.csv").write_text("time_s,gallery_pressure_bar\n0,1.0\n12,2.5\n")
    err = refused_fast_and_small(doe.write_study(measured="trace.csv"))
    assert err.key == "measured" and "spans 0 .. 12 s, outside the simulated 0 .. 10 s" in str(err)
    steady = doe.write_study(measured="trace.csv", scenario={"profile": {"kind": "steady", "speeds_rpm": [1000]}})
    assert "a steady study has no time axis" in str(refused_fast_and_small(steady))
    (tmp_path / "trace.csv").write_text("time_s,gallery_pressure_bar\n0,1.0\n10,2.5\n")
    assert len(load_study(doe.write_study(measured="trace.csv"), expand=False).measured) == 2
