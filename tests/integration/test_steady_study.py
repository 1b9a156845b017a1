"""Steady studies (issue 12): no time axis, so no recording is written and none is claimed; the
characteristic is stored one row per speed.  Expected values: the speeds the study asks for.
"""
from __future__ import annotations

import warnings

import numpy as np
import pandas as pd


def test_a_steady_study_writes_and_claims_no_recording(doe, monkeypatch):
    monkeypatch.chdir(doe.tmp_path)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    path = doe.write_study(scenario={"profile": {"kind": "steady", "speeds_rpm": [1000, 2000, 3000]}})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        done = doe.invoke("run", path, "--jobs", "1", rc=0)
    assert not [w for w in caught if issubclass(w.category, (RuntimeWarning, UserWarning))], caught
    assert "no recordings: a steady study has no time axis" in done.output
    assert "in the recording" not in done.output
    folder = doe.tmp_path / "results" / "small"
    assert not (folder / "study.rrd").exists() and not (folder / "recordings").exists()
    series = pd.read_parquet(folder / "timeseries")
    for _, run in series.groupby("run_id"):
        assert np.array_equal(run["engine_speed_rpm"].to_numpy(), [1000.0, 2000.0, 3000.0])
    refused = doe.invoke("view", folder, rc=2)
    assert "a steady study has no time axis" in refused.output and "Opened" not in refused.output
