"""Rerun recordings written by a real study run (issue 4), read back with rerun.chunk.

Expected values: the Parquet time series is the primary copy, so the recording must hold the same
samples in display units (bar = Pa * 1e-5, pu as stored) at the same integer-ns times; every file
passes ``rerun rrd verify``; a resumed study's overview holds every finished run exactly once.
Rerun runs in strict mode (RERUN_STRICT=1 reaches the CLI subprocess and its workers), so a
mis-sized column fails loudly.
"""
from __future__ import annotations

import re

import numpy as np
import pandas as pd
import pytest
from rerun.chunk import RrdReader

from pipeline.recording import entity_part, read_series, verify_rrd


def run_parts(series: dict, signal: str) -> list[str]:
    return sorted(e.split("/")[2] for e in series if e.startswith(f"/{signal}/"))


@pytest.fixture
def strict(monkeypatch):
    monkeypatch.setenv("RERUN_STRICT", "1")


@pytest.fixture
def finished(doe, strict):
    path = doe.write_study(factors={"spool.spring_rate": {"scale": [0.5, 1, 1.5]},
                                    "ring.spring_rate": {"scale": [0.5, 2]}})
    doe.cli("run", path, "--jobs", "2", "--out", "res", rc=0)
    folder = doe.tmp_path / "res" / "small"
    return path, folder, pd.read_parquet(folder / "runs.parquet")


def test_overview_holds_every_run_with_parquet_values(doe, finished):
    _, folder, table = finished
    series = read_series(folder / "study.rrd")
    ids = sorted(entity_part(r) for r in table["run_id"])
    for signal in ("gallery_pressure", "outlet_pressure", "spool_opening", "eccentricity", "pump_flow", "speed"):
        assert run_parts(series, signal) == ids, signal
    from pipeline.store import load_timeseries

    for run_id in table["run_id"]:
        ts = load_timeseries(folder, [run_id])
        part = entity_part(run_id)
        t_ns, bar = series[f"/gallery_pressure/{part}"]
        np.testing.assert_array_equal(t_ns, np.rint(ts.time_s.to_numpy() * 1e9).astype(np.int64))
        np.testing.assert_allclose(bar, ts.gallery_pressure_pa.to_numpy() * 1e-5, rtol=1e-12)
        np.testing.assert_allclose(series[f"/eccentricity/{part}"][1], ts.eccentricity_pu.to_numpy(), rtol=1e-12)
        np.testing.assert_allclose(series[f"/spool_opening/{part}"][1], ts.valve_opening_pu.to_numpy(), rtol=1e-12)
        np.testing.assert_allclose(series[f"/speed/{part}"][1], ts.engine_speed_rpm.to_numpy(), rtol=1e-12)


def test_every_file_verifies_and_carries_a_blueprint(finished):
    _, folder, table = finished
    files = [folder / "study.rrd", *sorted((folder / "recordings").glob("*.rrd"))]
    assert len(files) == 1 + len(table)                      # small study: one .rrd per run too
    for path in files:
        verify_rrd(path)
        assert len(RrdReader(path).blueprints()) == 1
    one = read_series(folder / "recordings" / f"{table.run_id[0]}.rrd")
    assert run_parts(one, "gallery_pressure") == [entity_part(table.run_id[0])]


def test_resumed_overview_has_each_finished_run_once(doe, finished):
    path, folder, table = finished
    lost = table.run_id[2]                                     # as if the study died before this run
    from pipeline import batches, store

    index = store.read_index(store.StudyLayout(folder))
    batches.rewrite_without(index[lost].path, {lost}, lambda p, data: p.write_bytes(data))
    (folder / "recordings" / f"{lost}.rrd").unlink()
    done = doe.cli("run", path, "--jobs", "2", "--out", "res", rc=0)
    assert "1 run now, 4 already done" in done.stdout
    series = read_series(folder / "study.rrd")
    assert run_parts(series, "gallery_pressure") == sorted(entity_part(r) for r in table.run_id)
    assert (folder / "recordings" / f"{lost}.rrd").is_file()


def test_overview_limit_is_reported(doe, strict):
    path = doe.write_study(factors={"spool.spring_rate": {"scale": [0.5, 1, 1.5]}})
    done = doe.cli("run", path, "--out", "res", "--rrd-max-runs", "2", rc=0)
    assert re.search(r"study.rrd: 2 runs overlaid; only the first 2 in run order \(max_runs=2\); 5/50/95 % "
                     r"percentile bands over all 3 runs at \d+ samples", done.stdout), done.stdout
    series = read_series(doe.tmp_path / "res" / "small" / "study.rrd")
    assert len(run_parts(series, "gallery_pressure")) == 2
    assert {"/bands/gallery_pressure/p05", "/bands/gallery_pressure/p50", "/bands/gallery_pressure/p95"} <= set(series)
    done = doe.cli("run", path, "--out", "res", "--rrd-decimate", "20", rc=0)
    series = read_series(doe.tmp_path / "res" / "small" / "study.rrd")
    assert len(run_parts(series, "gallery_pressure")) == 3
    assert all(len(v[0]) <= 20 for v in series.values())
    assert "decimat" in done.stdout


def test_no_rrd_writes_no_recordings(doe):
    path = doe.write_study()
    doe.cli("run", path, "--out", "res", "--no-rrd", rc=0)
    assert not list((doe.tmp_path / "res").rglob("*.rrd"))


def test_overview_is_rewritten_only_when_what_it_shows_changed(doe, finished):
    path, folder, table = finished
    rrd, key = folder / "study.rrd", folder / ".study.rrd.key"

    def stamp():
        st = rrd.stat()
        return st.st_ino, st.st_mtime_ns, st.st_size

    first = stamp()
    again = doe.cli("run", path, "--jobs", "2", "--out", "res", rc=0)
    note = re.search(r"study.rrd \(up to date, not rewritten\): (.*)", again.stdout)
    assert note, again.stdout
    assert note.group(1).startswith(f"{len(table)} runs overlaid; 5/50/95 % percentile bands over all"), note.group(1)
    assert stamp() == first                                  # the same file, untouched

    import os

    batch = next((folder / "timeseries").glob("batch-*.parquet"))
    os.utime(batch, ns=(batch.stat().st_atime_ns, batch.stat().st_mtime_ns + 1_000_000))  # rewritten in place
    out = doe.cli("run", path, "--jobs", "2", "--out", "res", rc=0)
    assert "up to date" not in out.stdout and stamp() != first
    verify_rrd(rrd)

    second = stamp()
    key.write_text("{not json", encoding="utf-8")            # a damaged key: never trusted
    out = doe.cli("run", path, "--jobs", "2", "--out", "res", rc=0)
    assert "up to date" not in out.stdout and stamp() != second

    rrd.unlink()                                             # removed by hand: written again
    out = doe.cli("run", path, "--jobs", "2", "--out", "res", rc=0)
    assert "up to date" not in out.stdout and rrd.is_file()
    verify_rrd(rrd)
    assert run_parts(read_series(rrd), "gallery_pressure") == sorted(
        entity_part(r) for r in pd.read_parquet(folder / "runs.parquet").run_id)
