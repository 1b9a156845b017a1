"""A corrupt stored time series is detected, not trusted forever (issue 12): each record keeps its
series' size and CRC-32; `vdop-doe verify` checks every file and removes broken runs, and the next
run redoes them.  The expected series are the ones the first, uncorrupted run wrote.
"""
from __future__ import annotations

import zlib

import pandas as pd

from pipeline import store


def corrupt_middle(path, at: float = 0.5) -> None:
    data = bytearray(path.read_bytes())
    mid = int(len(data) * at)
    data[mid:mid + 64] = bytes(255 - b for b in data[mid:mid + 64])      # same size, other bytes
    path.write_bytes(bytes(data))


def test_a_corrupted_series_is_detected_and_redone(doe, monkeypatch):
    monkeypatch.chdir(doe.tmp_path)
    path = doe.write_study()
    doe.invoke("run", path, "--no-rrd", rc=0)
    folder = doe.tmp_path / "results" / "small"
    layout = store.StudyLayout(folder)
    original = doe.timeseries(folder)
    run_id = pd.read_parquet(folder / "runs.parquet")["run_id"][1]
    series = layout.timeseries_path(run_id)
    record = store.read_record(layout.record_path(run_id))
    assert record["timeseries_crc32"] == zlib.crc32(series.read_bytes())       # independent recomputation
    assert record["timeseries_bytes"] == series.stat().st_size
    assert "3 run(s) verified, every file sound" in doe.invoke("verify", folder, rc=0).output
    corrupt_middle(series)
    found = doe.invoke("verify", folder, rc=3).output
    assert f"broken: run {run_id}: its time series does not match its checksum" in found
    assert not series.exists() and not layout.record_path(run_id).exists()
    again = doe.invoke("run", path, "--no-rrd", rc=0)
    assert "1 run now, 2 already done" in again.output
    pd.testing.assert_frame_equal(doe.timeseries(folder), original, check_exact=True)
    doe.invoke("verify", folder, rc=0)


def test_the_overview_leaves_out_and_redoes_a_corrupted_series(doe, monkeypatch):
    monkeypatch.chdir(doe.tmp_path)
    path = doe.write_study()
    doe.invoke("run", path, "--no-rrd", rc=0)
    folder = doe.tmp_path / "results" / "small"
    run_id = pd.read_parquet(folder / "runs.parquet")["run_id"][0]
    corrupt_middle(store.StudyLayout(folder).timeseries_path(run_id))
    done = doe.invoke("run", path, "--no-rrd", "--rrd-max-runs", "5", rc=0)   # no-rrd: nothing read, nothing seen
    assert "0 run now" in done.output
    done = doe.invoke("run", path, rc=0)                                       # study.rrd reads every series
    assert f"1 run(s) with a corrupted stored time series left out and removed ({run_id})" in done.output
    assert "1 run now, 2 already done" in doe.invoke("run", path, "--no-rrd", rc=0).output


def test_verify_reports_a_corrupt_runs_table(doe, monkeypatch):
    monkeypatch.chdir(doe.tmp_path)
    doe.invoke("run", doe.write_study(), "--no-rrd", rc=0)
    folder = doe.tmp_path / "results" / "small"
    corrupt_middle(folder / "runs.parquet", at=0.02)     # in the first pages (most of the file is its footer)
    assert "broken: runs.parquet does not decode" in doe.invoke("verify", folder, rc=3).output
