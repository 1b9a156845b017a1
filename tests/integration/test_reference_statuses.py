"""The reference solver's 'failed' and 'chattering' statuses, and the start flags, through the
pipeline (vdop-doe run).

A run that fails numerically is a row with its status and message, NaN metrics and no time series,
and the study exits 1 (docs/guide.md, "Commands").  Expected values: the statuses and
messages model/solver.py defines, and the fast solver on the same input (an independent
implementation that reports the same failure).
"""
from __future__ import annotations

import pandas as pd
import pytest
import yaml

from model.metrics import FLAG_NAMES
from pipeline import store

PHYSICS = [c for c in store.METRIC_COLUMNS if c not in ("solver_steps", "solver_nfev", "wall_time_s")
           and c not in FLAG_NAMES]


@pytest.fixture
def in_tmp(doe, monkeypatch):
    monkeypatch.chdir(doe.tmp_path)
    return doe


def _run(doe, **study):
    path = doe.write_study(**study)
    done = doe.invoke("run", path, "--no-rrd")
    folder = doe.tmp_path / "results" / "small"
    return done, pd.read_parquet(folder / "runs.parquet"), folder


def _assert_failed_rows(table, folder, status, message):
    assert (table["status"] == status).all(), table[["label", "status", "message"]]
    assert table["message"].str.contains(message, regex=False).all(), list(table["message"])
    assert table[PHYSICS].isna().all().all()
    assert table["oscillating"].isna().all()
    assert len(pd.read_parquet(folder / "timeseries")) == 0          # no series for a failed run


def test_reference_chattering_is_a_row_with_its_message(in_tmp):
    """The solver's cap on stop events (``max_events``), set to its least, 1: a ramp from rest to
    4000 rpm cracks the valve and starts regulation in every run (two events), so every run ends
    'chattering' at the second."""
    scenario = {"profile": {"kind": "ramp", "start_rpm": 0, "end_rpm": 4000, "duration_s": 10}, "output_rate_hz": 10}
    done, table, folder = _run(in_tmp, solver="reference", solver_options={"max_events": 1}, scenario=scenario)
    assert done.exit_code == 1, done.output
    assert "3 failed" in done.output and "[chattering]" in done.output
    _assert_failed_rows(table, folder, "chattering", "too many stop events near t=")


@pytest.mark.parametrize("solver", ["reference", "fast"])
def test_a_numerically_failing_pump_is_a_failed_row(in_tmp, solver):
    """A gallery law of 1e200 Pa per m3/s (valid to the parameter checks) overflows the Jacobian at
    the first step: scipy's LU refused it with a ValueError that stopped the whole study; now it is
    a 'failed' row, as the fast solver (whose Newton iteration fails) reports it."""
    pump = yaml.safe_load(in_tmp.pump_file.read_text())
    pump["circuit"]["gallery_coefficients"] = [0.0, 1.0e200]
    pump_path = in_tmp.tmp_path / "absurd.yaml"
    pump_path.write_text(yaml.safe_dump(pump))
    done, table, folder = _run(in_tmp, pump=str(pump_path), solver=solver)
    assert done.exit_code == 1, done.output
    assert "[failed]" in done.output
    _assert_failed_rows(table, folder, "failed", "integration failed at t=0 s")


def test_start_flags_are_boolean_columns_of_the_run_table(in_tmp):
    """open_from_start / regulating_from_start reach runs.parquet as nullable booleans: a ramp from
    2500 rpm starts above every run's cracking speed (all true, cracking NaN), a ramp from rest
    below (all false, cracking measured)."""
    above = {"profile": {"kind": "ramp", "start_rpm": 2500, "end_rpm": 3000, "duration_s": 5}, "output_rate_hz": 10}
    done, table, _ = _run(in_tmp, scenario=above)
    assert done.exit_code == 0, done.output
    assert str(table["open_from_start"].dtype) == "boolean" and table["open_from_start"].all()
    assert table["cracking_speed_rpm"].isna().all()
    assert table["message"].str.contains("the valve is open from the start").all()
    rest = {"profile": {"kind": "ramp", "start_rpm": 0, "end_rpm": 3000, "duration_s": 5}, "output_rate_hz": 10}
    done, table, _ = _run(in_tmp, scenario=rest, name="small")
    assert done.exit_code == 0, done.output
    assert not table["open_from_start"].any() and not table["regulating_from_start"].any()
    assert (table["cracking_speed_rpm"] > 0).all() and (table["message"] == "ok").all()
