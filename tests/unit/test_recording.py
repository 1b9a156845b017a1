"""Tests of pipeline/recording/: files are read back with ``rerun.chunk.RrdReader``.

Expected values come from the DataFrame that was written (an independent copy of the data),
converted with the display-unit factors stated in the spec (1 bar = 1e5 Pa,
1 L/min = 1/60000 m3/s). The only arithmetic between the two is one float64 multiplication, so
the stated 1e-9 relative tolerance is loose by design.
"""

from __future__ import annotations

import gc
import sys
import weakref
from collections import defaultdict
from pathlib import Path

import numpy as np
import pandas as pd
import psutil
import pytest
import rerun as rr
from rerun.chunk import RrdReader
from rrd_checks import display_scale, read_static

from pipeline import recording as rec
from pipeline.recording import viewer
from pipeline.recording import (
    read_series,
    PANELS,
    SIGNALS,
    RecordingSummary,
    RrdVerificationError,
    RunSeries,
    entity_part,
    open_viewer,
    verify_rrd,
    viewer_command,
    write_run_recording,
    write_study_recording,
)

RTOL = 1e-9
SPEC_COLUMNS = [
    "run_id", "time_s", "engine_speed_rpm", "pump_flow_m3s", "engine_flow_m3s", "control_flow_m3s",
    "gallery_pressure_pa", "outlet_pressure_pa", "spring_chamber_pressure_pa", "orifice_dp_pa",
    "spool_position_m", "valve_opening_m", "ring_position_m", "eccentricity_m", "drive_power_w",
    "gallery_pressure_pu", "outlet_pressure_pu", "pump_flow_pu", "engine_flow_pu", "eccentricity_pu",
    "valve_opening_pu",
]


pytestmark = pytest.mark.usefixtures("strict_rerun")   # tests/conftest.py


def synthetic_timeseries(run_id: str, *, n_rows: int = 120, seed: int = 0, dt_s: float = 0.1) -> pd.DataFrame:
    """A time-series table: pressure rising with speed up to 3 bar, eccentricity falling after, plus noise."""
    rng = np.random.default_rng(seed)
    time_s = np.arange(n_rows) * dt_s  # 0.1 s steps are not exact in binary: exercises rounding
    speed_rpm = 800.0 + 40.0 * time_s
    pressure_pa = np.minimum(1.2e5 + 60.0 * speed_rpm, 3.0e5) + rng.normal(0.0, 50.0, n_rows)
    ecc_pu = np.clip(1.0 - (speed_rpm - 3000.0) / 6000.0, 0.2, 1.0)
    flow_m3s = 2e-5 * speed_rpm / 60.0 * ecc_pu
    columns = {
        "time_s": time_s,
        "engine_speed_rpm": speed_rpm,
        "pump_flow_m3s": flow_m3s,
        "engine_flow_m3s": 0.97 * flow_m3s,
        "control_flow_m3s": 0.03 * flow_m3s,
        "gallery_pressure_pa": pressure_pa,
        "outlet_pressure_pa": pressure_pa + 1e4,
        "spring_chamber_pressure_pa": 0.4 * pressure_pa,
        "orifice_dp_pa": np.full(n_rows, 1e4),
        "spool_position_m": 1e-3 * (1.0 - ecc_pu),
        "valve_opening_m": 5e-4 * (1.0 - ecc_pu),
        "ring_position_m": 3e-3 * (1.0 - ecc_pu),
        "eccentricity_m": 3e-3 * ecc_pu,
        "drive_power_w": pressure_pa * flow_m3s / 0.85,
        "gallery_pressure_pu": pressure_pa / 3e5,
        "outlet_pressure_pu": (pressure_pa + 1e4) / 3e5,
        "pump_flow_pu": flow_m3s / 2e-3,
        "engine_flow_pu": 0.97 * flow_m3s / 2e-3,
        "eccentricity_pu": ecc_pu,
        "valve_opening_pu": 1.0 - ecc_pu + rng.uniform(0.0, 1e-3, n_rows),
    }
    frame = pd.DataFrame({"run_id": run_id, **columns})
    return frame[SPEC_COLUMNS]


def expected_display(frame: pd.DataFrame, column: str) -> np.ndarray:
    return frame[column].to_numpy() * display_scale(column)


def read_properties(path: Path, name: str) -> dict[str, object]:
    props: dict[str, object] = {}
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == f"/__properties/{name}":
            row = chunk.to_record_batch().to_pylist()[-1]
            props.update({k: v[0] for k, v in row.items() if not k.startswith("rerun.")})
    return props


def blueprint_view_names(path: Path) -> set[str]:
    reader = RrdReader(path)
    (blueprint,) = reader.blueprints()
    names = set()
    for chunk in reader.stream(store=blueprint):
        batch = chunk.to_record_batch()
        if "ViewBlueprint:display_name" in batch.schema.names:
            names.update(v for row in batch.column("ViewBlueprint:display_name").to_pylist() for v in row)
    return names


def run_table(frames: dict[str, pd.DataFrame]) -> pd.DataFrame:
    ids = list(frames)
    return pd.DataFrame({
        "run_id": ids,
        "label": [f"spool.spring_rate x{1 + 0.25 * i:g}" for i in range(len(ids))],
        "spool.spring_rate": [1 + 0.25 * i for i in range(len(ids))],
        "status": "ok",
        "regulated_pressure_pa": [3.0e5 + 1e4 * i for i in range(len(ids))],
        "onset_speed_rpm": [2500.0] * len(ids),
        "min_eccentricity_pu": [0.5] * len(ids),
        "oscillating": [False] * len(ids),
    })


def assert_run_logged(series: dict, frame: pd.DataFrame, part: str, rows: np.ndarray | None = None) -> None:
    rows = np.arange(len(frame)) if rows is None else rows
    expected_ns = np.rint(frame["time_s"].to_numpy()[rows] * 1e9).astype(np.int64)
    for signal in SIGNALS:
        times, values = series[f"/{signal.entity}/{part}"]
        np.testing.assert_array_equal(times, expected_ns)
        np.testing.assert_allclose(values, expected_display(frame, signal.column)[rows], rtol=RTOL, atol=0)


# --------------------------------------------------------------------------------------------
# Pure helpers
# --------------------------------------------------------------------------------------------


def test_time_ns_rounds_to_nearest_nanosecond():
    # 0.3 s * 1e9 is 299999999.99999994 in float64; truncation would give ...999
    ns = rec.time_ns(np.array([0.0, 0.3, 599.9])).astype(np.int64)
    np.testing.assert_array_equal(ns, [0, 300_000_000, 599_900_000_000])


@pytest.mark.parametrize(
    ("column", "expected"),
    [
        ("gallery_pressure_pa", ("gallery_pressure", "bar", 1e-5)),
        ("pump_flow_m3s", ("pump_flow", "L/min", 6e4)),
        ("eccentricity_pu", ("eccentricity", "pu", 1.0)),
        ("engine_speed_rpm", ("engine_speed", "rpm", 1.0)),
        ("spool.spring_rate", ("spool.spring_rate", "", 1.0)),
    ],
)
def test_display_unit(column, expected):
    assert rec.display_unit(column) == expected


def test_entity_part_is_a_safe_unique_path_part():
    assert entity_part("3fa9c1d2e0") == "3fa9c1d2e0"
    tricky = ["a/b", "a_b", "a b", "spool.spring_rate x1.5", "/", ""]
    parts = [entity_part(r) for r in tricky]
    assert len(set(parts)) == len(tricky)
    for part in parts:
        assert part and rr.escape_entity_path_part(part) == part


def test_colour_map_ends_and_clipping():
    assert rec.colour_rgb(0.0) == (68, 1, 84)  # viridis first entry
    assert rec.colour_rgb(1.0) == (253, 231, 37)  # viridis last entry
    assert rec.colour_rgb(-3.0) == rec.colour_rgb(0.0)
    assert rec.colour_rgb(float("nan")) == rec.colour_rgb(0.5)
    assert rec.level_colour_key(2, 5) == 0.5


def test_decimation_indices_keep_ends():
    idx = rec.decimation_indices(1000, 50)
    assert len(idx) == 50 and idx[0] == 0 and idx[-1] == 999 and np.all(np.diff(idx) > 0)
    np.testing.assert_array_equal(rec.decimation_indices(10, 50), np.arange(10))


def test_markdown_table_converts_units_and_truncates():
    table = pd.DataFrame({
        "run_id": ["r1", "r2", "r3"], "regulated_pressure_pa": [3.0e5, np.nan, 2.5e5],
        "oscillating": [True, False, False], "label": ["a|b", "c", "d"],
    })
    md = rec.markdown_table(table, max_rows=2)
    header = md.splitlines()[0]
    assert "regulated_pressure [bar]" in header
    assert "| r1 | 3 | yes | a\\|b |" in md
    assert "| r2 | – | no | c |" in md
    assert "r3" not in md and "1 more runs" in md


def test_missing_column_is_named(tmp_path):
    frame = synthetic_timeseries("r").drop(columns=["eccentricity_pu"])
    with pytest.raises(ValueError, match="eccentricity_pu"):
        write_run_recording(tmp_path / "r.rrd", run_id="r", label="base", timeseries=frame)
    assert list(tmp_path.iterdir()) == []  # no file, no temp file


# --------------------------------------------------------------------------------------------
# Run recordings
# --------------------------------------------------------------------------------------------


def test_run_recording_round_trip(tmp_path):
    frame = synthetic_timeseries("run/1 x", seed=1)
    path = write_run_recording(
        tmp_path / "runs" / "r1.rrd", run_id="run/1 x", label="spool.spring_rate x1.5", timeseries=frame,
        properties={"spool.spring_rate": 1.5, "regulated_pressure_pa": np.float64(3.0e5), "note": None},
    )
    assert path == tmp_path / "runs" / "r1.rrd" and path.is_file()
    assert [p.name for p in path.parent.iterdir()] == ["r1.rrd"]  # temp file moved into place
    verify_rrd(path)

    part = entity_part("run/1 x")
    series = read_series(path)
    assert set(series) == {f"/{s.entity}/{part}" for s in SIGNALS}
    assert_run_logged(series, frame, part)

    (store,) = RrdReader(path).recordings()
    assert (store.application_id, store.recording_id) == ("vdop-doe", "run/1 x")
    assert blueprint_view_names(path) == {p.title for p in PANELS} | {"spool.spring_rate x1.5"}
    props = read_properties(path, "run")
    assert props["label"] == "spool.spring_rate x1.5"
    assert props["spool.spring_rate"] == 1.5 and props["regulated_pressure_pa"] == 3.0e5
    assert "note" not in props
    text = read_static(path, "TextDocument:text")[rec.TEXT_ENTITY][0]
    assert "regulated_pressure [bar]" in text and "| 3 |" in text


def test_rewrite_failure_keeps_existing_file(tmp_path):
    path = tmp_path / "r.rrd"
    write_run_recording(path, run_id="r", label="base", timeseries=synthetic_timeseries("r"))
    before = path.read_bytes()
    with pytest.raises(ValueError):
        write_run_recording(path, run_id="r", label="base", timeseries=synthetic_timeseries("r").iloc[:, :5])
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["r.rrd"]


def test_verify_rejects_truncated_file(tmp_path):
    path = write_run_recording(tmp_path / "r.rrd", run_id="r", label="base", timeseries=synthetic_timeseries("r"))
    broken = tmp_path / "broken.rrd"
    broken.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(RrdVerificationError, match="broken.rrd"):
        verify_rrd(broken)
    with pytest.raises(FileNotFoundError):
        verify_rrd(tmp_path / "missing.rrd")


# --------------------------------------------------------------------------------------------
# Study recordings
# --------------------------------------------------------------------------------------------


def make_runs(frames: dict[str, pd.DataFrame], table: pd.DataFrame, produced: list[str] | None = None):
    """Generator of RunSeries in run-table order; records which runs were produced."""
    for i, row in enumerate(table.to_dict("records")):
        if produced is not None:
            produced.append(row["run_id"])
        yield RunSeries(row["run_id"], row["label"], frames[row["run_id"]], colour_key=i / max(len(table) - 1, 1),
                        properties={"spool.spring_rate": row["spool.spring_rate"]})


def test_study_overlays_all_runs(tmp_path):
    frames = {f"r{i}": synthetic_timeseries(f"r{i}", n_rows=80 + 10 * i, seed=i) for i in range(3)}
    table = run_table(frames)
    summary = write_study_recording(
        tmp_path / "study.rrd", study_name="springs", runs=make_runs(frames, table), run_table=table,
        properties={"design": "one_at_a_time", "seed": 7},
    )
    # runs of different lengths share no time grid: overlaid, and the note says why there are no bands
    assert summary == RecordingSummary(tmp_path / "study.rrd", 3, 0, False,
                                       "3 runs overlaid; no percentile bands: run 'r1' has 90 samples, run 'r0' "
                                       "80: percentile bands need every run on one time grid.")
    verify_rrd(summary.path)

    series = read_series(summary.path)
    assert len(series) == len(SIGNALS) * 3
    assert set(series) == {f"/{s.entity}/{r}" for s in SIGNALS for r in frames}
    for run_id, frame in frames.items():
        assert_run_logged(series, frame, entity_part(run_id))

    names = read_static(summary.path, "SeriesLines:names")
    assert names["/gallery_pressure/r1"] == ["spool.spring_rate x1.25"]
    assert names["/pump_flow/r0"] == ["spool.spring_rate x1 pump"]
    colours = read_static(summary.path, "SeriesLines:colors")
    assert len({colours[f"/eccentricity/{r}"][0] for r in frames}) == 3  # one colour per level

    assert blueprint_view_names(summary.path) == {p.title for p in PANELS} | {"Runs"}
    text = read_static(summary.path, "TextDocument:text")[rec.TEXT_ENTITY][0]
    assert "regulated_pressure [bar]" in text and "spool.spring_rate x1.5" in text and "| 3.2 |" in text
    study = read_properties(summary.path, "study")
    assert study["design"] == "one_at_a_time" and study["seed"] == 7 and study["runs_written"] == 3
    assert read_properties(summary.path, "run_r2")["spool.spring_rate"] == 1.5


def test_study_truncates_at_max_runs_and_stops_reading(tmp_path):
    """Without bands the runs past max_runs are not read (with bands: test_bands_cover_every_run)."""
    frames = {f"r{i}": synthetic_timeseries(f"r{i}", n_rows=20, seed=i) for i in range(6)}
    table = run_table(frames)
    produced: list[str] = []
    summary = write_study_recording(
        tmp_path / "study.rrd", study_name="big", runs=make_runs(frames, table, produced), run_table=table,
        max_runs=2, bands=False,
    )
    assert (summary.runs_written, summary.runs_skipped, summary.decimated) == (2, 4, False)
    assert "max_runs=2" in summary.note
    assert produced == ["r0", "r1", "r2"]  # the first max_runs, plus one peek to know more exist
    assert {e.split("/")[2] for e in read_series(summary.path)} == {"r0", "r1"}
    verify_rrd(summary.path)


def test_study_decimates_instead_of_truncating(tmp_path):
    frames = {f"r{i}": synthetic_timeseries(f"r{i}", n_rows=400, seed=i) for i in range(3)}
    table = run_table(frames)
    summary = write_study_recording(
        tmp_path / "study.rrd", study_name="dec", runs=make_runs(frames, table), run_table=table,
        max_runs=1, decimate_to=50,
    )
    assert (summary.runs_written, summary.runs_skipped, summary.decimated) == (3, 0, True)
    assert "decimated to at most 50" in summary.note
    series = read_series(summary.path)
    rows = rec.decimation_indices(400, 50)
    for run_id, frame in frames.items():
        assert_run_logged(series, frame, run_id, rows)
    verify_rrd(summary.path)


def test_study_reports_runs_without_series(tmp_path):
    frames = {f"r{i}": synthetic_timeseries(f"r{i}", n_rows=20) for i in range(2)}
    table = run_table({**frames, "failed": None})
    summary = write_study_recording(
        tmp_path / "study.rrd", study_name="partial", runs=make_runs(frames, table.iloc[:2]), run_table=table
    )
    assert (summary.runs_written, summary.runs_skipped) == (2, 1)
    assert "1 run-table rows not overlaid" in summary.note


def test_study_does_not_hold_earlier_runs(tmp_path):
    """Memory stays flat because each run's frame is released once logged (weak references)."""
    alive_when_yielding: list[int] = []
    refs: list[weakref.ref] = []

    def runs():
        for i in range(6):
            gc.collect()
            alive_when_yielding.append(sum(r() is not None for r in refs))
            frame = synthetic_timeseries(f"r{i}", n_rows=30, seed=i)
            refs.append(weakref.ref(frame))
            yield RunSeries(f"r{i}", f"run {i}", frame)
            del frame

    table = pd.DataFrame({"run_id": [f"r{i}" for i in range(6)]})
    write_study_recording(tmp_path / "s.rrd", study_name="flat", runs=runs(), run_table=table)
    assert max(alive_when_yielding) <= 1  # at most the run just logged is still referenced


# --------------------------------------------------------------------------------------------
# Viewer helpers
# --------------------------------------------------------------------------------------------


def test_open_viewer_without_display_returns_command(tmp_path, monkeypatch):
    path = write_run_recording(tmp_path / "r.rrd", run_id="r", label="base", timeseries=synthetic_timeseries("r"))
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(viewer.subprocess, "Popen", lambda *a, **k: pytest.fail("must not start a viewer"))
    command = viewer_command(path)
    assert command[-1] == str(path) and Path(command[0]).name in {"rerun", Path(sys.executable).name}
    message = open_viewer(path)
    assert "No display" in message and str(path) in message


class _Running:
    """A stand-in viewer process that is still running when open_viewer stops waiting."""

    def wait(self, timeout=None):
        raise viewer.subprocess.TimeoutExpired("rerun", timeout)


def test_open_viewer_with_display_starts_detached(tmp_path, monkeypatch):
    path = write_run_recording(tmp_path / "r.rrd", run_id="r", label="base", timeseries=synthetic_timeseries("r"))
    started = []
    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setattr(viewer.subprocess, "Popen", lambda cmd, **kw: started.append((cmd, kw)) or _Running())
    assert open_viewer(path).startswith("Opened")
    ((cmd, kw),) = started
    assert cmd == viewer_command(path) and kw["start_new_session"] is True
    with pytest.raises(FileNotFoundError):
        open_viewer(tmp_path / "missing.rrd")


def test_a_viewer_that_exits_at_once_is_not_reported_as_opened(tmp_path, monkeypatch):
    """The 'viewer' is a Python child that prints an error and exits 3 (it ends itself)."""
    path = write_run_recording(tmp_path / "r.rrd", run_id="r", label="base", timeseries=synthetic_timeseries("r"))
    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setattr(viewer, "viewer_command", lambda p: [sys.executable, "-c",
                                                          "import sys; sys.exit('no GPU adapter found')", str(p)])
    with pytest.raises(rec.ViewerError, match=r"exited at once with code 1 \(no GPU adapter found\)"):
        open_viewer(path, wait_s=30)


# --------------------------------------------------------------------------------------------
# Leak test (not a timing test)
# --------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_many_run_recordings_do_not_leak(tmp_path):
    frame = synthetic_timeseries("r", n_rows=100)
    process = psutil.Process()

    def write(i: int) -> None:
        write_run_recording(tmp_path / f"r{i % 5}.rrd", run_id=f"r{i}", label=f"run {i}", timeseries=frame)

    for i in range(20):  # warm-up: allocator pools, import-time caches
        write(i)
    rss_before = process.memory_info().rss
    for i in range(20, 320):
        write(i)
    growth_mb = (process.memory_info().rss - rss_before) / 2**20
    assert growth_mb < 100, f"RSS grew {growth_mb:.0f} MB over 300 run recordings"
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"r{i}.rrd" for i in range(5)]


def test_recordings_are_written_by_the_one_atomic_writer(tmp_path):
    """The .rrd temporary is named as every other temporary of the store, so clean_temporaries
    removes the leftover of a killed writer; a failing writer leaves neither file nor temporary."""
    import rerun.blueprint as rrb

    from pipeline import recording, store

    layout = store.study_layout(tmp_path, "s")
    layout.make_dirs()
    target = layout.recordings_dir / "run.rrd"
    seen = []

    def log(stream):
        seen.extend(p.name for p in layout.recordings_dir.iterdir())
        raise RuntimeError("killed")

    with pytest.raises(RuntimeError):
        recording.write_rrd_atomically(target, application_id="t", recording_id="r", blueprint=rrb.Blueprint(), log=log)
    assert len(seen) == 1 and store._TMP_MARK in seen[0] and seen[0].startswith(".run.rrd")
    assert not list(layout.recordings_dir.iterdir())
    (layout.recordings_dir / seen[0]).write_bytes(b"left by a killed process")
    assert store.clean_temporaries(layout) == 1 and not list(layout.recordings_dir.iterdir())
