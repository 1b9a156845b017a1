"""A run outside the model's validity is visible: runs.parquet's n_warnings / warnings columns,
the summary line, show, the report's runs table; ``run --strict`` makes it a failure.  Absurd
parameter values are refused by the ranges, and analyze writes levels as the run labels do.

Small fast-solver studies (~0.1 s a run) and steady runs (no integration).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from model.params import load_pump
from model.profiles import SteadySpeeds, ramp
from model.simulate import Scenario, simulate
from model.solver import SolverOptions
from model.steady import ModelRangeWarning
from pipeline import store, texts
from pipeline.runner import StudyOutcome, summary_lines


def _speed_study(doe, **overrides):
    """geometry.speed_ratio 1 (base) and 2.5 on a ramp to 3000 rpm: the pump shaft reaches 3000
    and 7500 rpm against geometry.max_speed_rpm = 6000 rpm, so exactly the second one leaves the
    model's speed range."""
    return doe.write_study(name="speeds", solver="fast", factors={"geometry.speed_ratio": {"values": [1.0, 2.5]}},
                           **overrides)


def test_speed_above_max_is_counted_in_runs_parquet_and_the_summary(doe):
    path = _speed_study(doe)
    done = doe.invoke("run", path, "--no-rrd", "--out", doe.tmp_path / "results", rc=0)
    table = pd.read_parquet(doe.tmp_path / "results" / "speeds" / "runs.parquet").set_index("label")
    assert str(table["n_warnings"].dtype) == "int64" and str(table["warnings"].dtype) == "string"
    assert pump_top_speed(doe, 1.0) <= 6000 < pump_top_speed(doe, 2.5)
    assert table.loc["base", "n_warnings"] == 0 and table.loc["base", "warnings"] == ""
    assert table.loc["geometry.speed_ratio=2.5", "n_warnings"] == 1
    assert table.loc["geometry.speed_ratio=2.5", "warnings"] == "speed_above_max"
    assert (table["status"] == "ok").all()                   # it ran: the status stays ok
    # the analysis looks for metrics after `message`: the warning columns stand before it
    cols = list(table.reset_index().columns)
    assert cols.index("n_warnings") < cols.index("message") and cols.index("warnings") < cols.index("message")
    first = done.output.splitlines()[0]
    assert "2 run(s): 1 ok, 1 with warnings (1 speed_above_max), 0 failed" in first, done.output
    assert "warning: geometry.speed_ratio=2.5 [speed_above_max]" in done.output

    # --strict: the same stored runs, now a failure (exit 1), named in the summary
    strict = doe.invoke("run", path, "--no-rrd", "--out", doe.tmp_path / "results", "--strict", rc=1)
    assert "1 ok, 1 failed (1 of them for their warnings: --strict)" in strict.output, strict.output
    assert "failed: geometry.speed_ratio=2.5 [warnings: speed_above_max]" in strict.output

    shown = doe.invoke("show", doe.tmp_path / "results" / "speeds", "--status", "warnings", rc=0).output
    assert "speed_above_max" in shown and "geometry.speed_ratio=2.5" in shown and "base" not in shown


def pump_top_speed(doe, ratio: float) -> float:
    """The pump shaft's top speed of the study's ramp at a speed ratio (the oracle: arithmetic)."""
    return doe.short_ramp["end_rpm"] * ratio


def test_steady_runs_warn_above_the_speed_range_and_only_there(reference_pump):
    limit = reference_pump.geometry.max_speed_rpm
    inside = simulate(reference_pump, Scenario(SteadySpeeds((1000.0, limit))))
    with pytest.warns(ModelRangeWarning):             # the model's own warning, as before
        above = simulate(reference_pump, Scenario(SteadySpeeds((1000.0, limit * 1.01))))
    assert inside.warnings == () and inside.status == "ok"
    assert above.warnings == ("speed_above_max",) and above.status == "ok"


def test_window_law_bound_follows_the_bernoulli_ratio(doe):
    """The thesis' Poiseuille window law passes more than the Bernoulli limit at large openings
    (docs/model.md); the combined law stays below it.  The code is set exactly where the stored
    ratio exceeds 1."""
    poiseuille = load_pump(doe.repo / "tests" / "data" / "fixture_pump.yaml")
    assert poiseuille.valve.flow_law == "poiseuille"
    speeds = Scenario(SteadySpeeds((1000.0, 2000.0, 3000.0, 4000.0, 5000.0)))
    hot = simulate(poiseuille, speeds)
    combined = simulate(load_pump(doe.pump_file), speeds)
    ratio = np.nanmax(hot.timeseries["valve_window_bernoulli_ratio"].to_numpy())
    assert ratio > 1.0 and "window_law_bound" in hot.warnings and "Bernoulli limit" in hot.message
    assert np.nanmax(combined.timeseries["valve_window_bernoulli_ratio"].to_numpy()) < 1.0
    assert "window_law_bound" not in combined.warnings


def test_a_failed_run_keeps_its_speed_warning_but_no_metric_warning(reference_pump):
    # a wall-time limit of 0 s: the integration stops at once, NaN metrics, the profile still to 7000 rpm
    out = simulate(reference_pump, Scenario(ramp(0.0, 7000.0, 5.0)),
                   options=SolverOptions(wall_time_limit_s=0.0))
    assert out.status == "timeout"
    assert out.warnings == ("speed_above_max",)


def _fake_outcome(statuses, warnings):
    table = pd.DataFrame({"label": [f"r{i}" for i in range(len(statuses))], "status": statuses,
                          "n_warnings": [len(w.split(",")) if w else 0 for w in warnings],
                          "warnings": warnings, "message": ["m"] * len(statuses)})
    return StudyOutcome(len(statuses), len(statuses), 0, table, 1.0)


def test_summary_counts_runs_with_warnings_apart_from_ok_and_failed():
    outcome = _fake_outcome(["ok"] * 4 + ["failed"],
                            ["", "speed_above_max", "speed_above_max,window_law_bound", "", "speed_above_max"])
    first = summary_lines("s", None, outcome)[0]
    # 4 ok runs, 2 of them with warnings; the failed run's warning does not make it a warned ok run
    assert first.startswith("s: 5 run(s): 2 ok, 2 with warnings (2 speed_above_max, 1 window_law_bound), 1 failed")
    outcome.strict = True
    assert summary_lines("s", None, outcome)[0].startswith("s: 5 run(s): 2 ok, 3 failed (2 of them for their "
                                                           "warnings: --strict)")
    assert len(outcome.failed) == 3


@pytest.mark.slow
def test_a_study_stored_before_the_columns_is_read_as_without_warnings(doe):
    """runs.parquet of before: no n_warnings / warnings; show, analyze and report treat them as
    0 / ""; the runs table rebuilt from old records derives the codes from their messages."""
    path = doe.write_study(solver="fast")
    doe.invoke("run", path, "--no-rrd", "--out", doe.tmp_path / "results", rc=0)
    folder = doe.tmp_path / "results" / "small"
    table = pd.read_parquet(folder / "runs.parquet")
    store.write_table(folder / "runs.parquet", table.drop(columns=["n_warnings", "warnings"]))
    shown = doe.invoke("show", folder, rc=0).output.splitlines()
    header = shown[0].split()
    assert header[:4] == ["label", "status", "n_warnings", "warnings"]
    rows = [line.split() for line in shown[1:]]       # labels hold spaces: the token after the status
    assert len(rows) == 3 and all(r[r.index("ok") + 1] == "0" for r in rows)
    doe.invoke("analyze", folder, "--no-timeseries", rc=0)
    doe.invoke("report", folder, "--no-analyze", rc=0)
    runs_section = (folder / "report.html").read_text().split('id="runs"')[1]
    assert "<th>warnings</th>" in runs_section and "speed_above_max" not in runs_section
    filled = store.with_warning_columns(pd.read_parquet(folder / "runs.parquet"))
    assert (filled["n_warnings"] == 0).all() and (filled["warnings"] == "").all()

    old = {"run_id": "a", "status": "ok", "message": "ok; the pump reaches 7000 rpm, above geometry.max_speed_rpm "
           "= 6000 rpm (inlet filling): the results there are not valid",
           "metrics": {"max_window_bernoulli_ratio": 1.7}}
    assert store.record_warnings(old) == ["speed_above_max", "window_law_bound"]
    assert store.record_warnings({**old, "warnings": []}) == []


@pytest.mark.slow
def test_report_runs_table_has_the_warnings(doe):
    from pipeline.report import build_report

    path = _speed_study(doe)
    doe.invoke("run", path, "--no-rrd", "--out", doe.tmp_path / "results", rc=0)
    page = build_report(doe.tmp_path / "results" / "speeds", analyze=False).read_text()
    runs = page[page.index('id="runs"'):]
    assert "<th>warnings</th>" in runs and "<td>speed_above_max</td>" in runs
    assert "above geometry.max_speed_rpm" in runs          # the warned run's message is shown


REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("pump_file", sorted([*REPO.glob("configs/pumps/*.yaml"), *REPO.glob("tests/data/*.yaml")]),
                         ids=lambda p: p.name)
def test_every_shipped_pump_loads_within_the_ranges(pump_file):
    load_pump(pump_file)


def test_an_absurd_value_is_refused_in_one_line(doe):
    text = doe.pump_file.read_text()
    assert "spring_rate: 18279.6" in text
    pump = doe.tmp_path / "absurd.yaml"
    pump.write_text(text.replace("spring_rate: 18279.6", "spring_rate: 1e30", 1))
    study = doe.write_study(pump=str(pump))
    done = doe.invoke("validate", study, rc=2)
    assert done.output.count("\n") == 1, done.output
    assert done.output.startswith(f"error: {study}: pump: {pump}: spool.spring_rate: got 1e+30; allowed: "
                                  "a number > 0 and <= ")
    level = doe.invoke("validate", doe.write_study(factors={"ring.spring_rate": {"values": [5000.0, 1e30]}}), rc=2)
    assert "ring.spring_rate: got 1e+30; allowed: a number > 0 and <= " in level.output


def test_analyze_writes_absolute_levels_as_show_does(doe):
    """One convention: a factor given by values is `key=value` (show's label), one given by scale
    `key xscale`, in analyze's table too (before: `spool.damping x0.5` for the value 15)."""
    path = doe.write_study(solver="fast", factors={"spool.damping": {"values": [15.0, 30.0]},
                                                   "spool.spring_rate": {"scale": [1.0, 1.25]}})
    doe.invoke("run", path, "--no-rrd", "--out", doe.tmp_path / "results", rc=0)
    folder = doe.tmp_path / "results" / "small"
    labels = set(pd.read_parquet(folder / "runs.parquet")["label"])
    assert labels == {"base", "spool.damping=15", "spool.spring_rate x1.25"}
    out = doe.invoke("analyze", folder, "--no-timeseries", rc=0).output
    rows = {line.split()[0] for line in out.splitlines() if line.startswith("  spool.")}
    assert {"spool.damping=15", "spool.spring_rate"} <= rows, out
    assert "spool.damping x0.5" not in out and "spool.spring_rate x1.25" in out
    show = texts.show_text(pd.read_parquet(folder / "runs.parquet"))
    assert "spool.damping=15" in show and "spool.spring_rate x1.25" in show


def test_the_report_lists_every_run_with_warnings_of_a_big_study():
    """The runs table of the report keeps TABLE_MAX_ROWS rows: failed runs and runs with warnings
    first (before: only the failed ones, so warned runs past the first rows were not there)."""
    from types import SimpleNamespace

    from pipeline.report import page

    n = page.TABLE_MAX_ROWS + 100
    warned = {n - 3, n - 2, n - 1}        # the last runs of the design
    runs = pd.DataFrame({"run_id": [f"{i:016x}" for i in range(n)], "case_index": range(n),
                         "label": [f"run{i}" for i in range(n)], "status": ["ok"] * n,
                         "n_warnings": [int(i in warned) for i in range(n)],
                         "warnings": ["speed_above_max" if i in warned else "" for i in range(n)],
                         "message": ["ok; above geometry.max_speed_rpm" if i in warned else "ok" for i in range(n)]})
    html = page._runs_table(SimpleNamespace(runs=runs, factors=[]))
    assert all(f"<td>run{i}</td>" in html for i in warned)
    assert html.count("<td>speed_above_max</td>") == 3 and html.count("<tr>") == page.TABLE_MAX_ROWS + 1   # + the header row
