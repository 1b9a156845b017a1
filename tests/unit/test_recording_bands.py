"""Percentile bands in study recordings (pipeline/recording/bands.py), read back with
``rerun.chunk.RrdReader``.

Expected values are computed here, independently of the module: ``np.percentile`` (numpy's
default linear method, float64) over the DataFrames that were handed to the writer, in display
units from the unit definitions (1 bar = 1e5 Pa, 1 L/min = 1/60000 m3/s), at the samples whose
times the recording holds. The bands are computed from float32 copies of the values; float32
rounding is monotone, so the order statistics are kept and the stated bound is
``|band - exact| <= 2**-24 * max |x|`` over the runs at that sample (plus float64 rounding, 1e-15
relative), which is what the tests allow.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from rerun.chunk import RrdReader
from rrd_checks import display_scale, read_static

from pipeline import store
from pipeline.recording import (
    BAND_NAMES,
    SIGNALS,
    BandAccumulator,
    GridMismatchError,
    RunSeries,
    bands,
    read_series,
    verify_rrd,
    write_study_recording,
)

Q = {"p05": 5.0, "p50": 50.0, "p95": 95.0}
F32_REL = 2.0**-24


pytestmark = pytest.mark.usefixtures("strict_rerun")   # tests/conftest.py


def frame_of(rng: np.random.Generator, n_rows: int, level: float, *, dt_s: float = 0.01,
             steady: bool = False) -> pd.DataFrame:
    """The recorded columns: a ramp shaped by ``level`` plus noise (each run its own values)."""
    time_s = np.arange(n_rows) * dt_s
    speed = 800.0 + 3000.0 * np.arange(n_rows) / max(n_rows - 1, 1)
    shape = np.minimum(1.0, 2.0 * np.arange(n_rows) / max(n_rows - 1, 1))
    noise = lambda scale: rng.normal(0.0, scale, n_rows)  # noqa: E731
    p = level * (1e5 + 2e5 * shape) + noise(2e3)
    q = level * 3e-4 * shape + noise(1e-6)
    return pd.DataFrame({
        "time_s": np.full(n_rows, np.nan) if steady else time_s,
        "engine_speed_rpm": speed,
        "gallery_pressure_pa": p,
        "outlet_pressure_pa": p + 1e4,
        "spring_chamber_pressure_pa": 0.4 * p,
        "valve_opening_pu": np.clip(level * shape + noise(0.01), 0.0, 1.0),
        "eccentricity_pu": np.clip(1.0 - level * shape / 2 + noise(0.01), 0.0, 1.0),
        "pump_flow_m3s": q,
        "engine_flow_m3s": 0.9 * q,
        "control_flow_m3s": 0.1 * q + noise(1e-7),
        "drive_power_w": p * q / 0.85,
    })


def study(n_runs: int, n_rows: int, *, seed: int = 0, **kw) -> dict[str, pd.DataFrame]:
    """Run levels rise with the run index, so bands over the first runs differ from bands over all."""
    rng = np.random.default_rng(seed)
    return {f"r{i:05d}": frame_of(rng, n_rows, 0.5 + i / max(n_runs - 1, 1), **kw) for i in range(n_runs)}


def runs_of(frames: dict[str, pd.DataFrame], produced: list[str] | None = None):
    for i, (run_id, frame) in enumerate(frames.items()):
        if produced is not None:
            produced.append(run_id)
        yield RunSeries(run_id, f"run {i}", frame, colour_key=i / max(len(frames) - 1, 1))


def table_of(frames: dict[str, pd.DataFrame]) -> pd.DataFrame:
    return pd.DataFrame({"run_id": list(frames), "label": [f"run {i}" for i in range(len(frames))], "status": "ok"})


def expected_bands(frames, column: str, rows: np.ndarray) -> dict[str, np.ndarray]:
    values = np.stack([f[column].to_numpy()[rows] * display_scale(column) for f in frames])
    return {name: np.percentile(values, q, axis=0) for name, q in Q.items()}, np.abs(values).max(axis=0)


def sample_rows(frame: pd.DataFrame, times_ns: np.ndarray) -> np.ndarray:
    """Indices of the samples of ``frame`` at the recorded times (they must be real samples)."""
    grid = np.rint(frame["time_s"].to_numpy() * 1e9).astype(np.int64)
    rows = np.searchsorted(grid, times_ns)
    np.testing.assert_array_equal(grid[rows], times_ns)
    return rows


def assert_bands_match(series: dict, frames: list[pd.DataFrame], rows_of=sample_rows) -> np.ndarray:
    """Every signal's three bands equal np.percentile of ``frames`` at their samples; returns the rows."""
    rows = None
    for signal in SIGNALS:
        times = {name: series[f"/bands/{signal.entity}/{name}"][0] for name in BAND_NAMES}
        rows = rows_of(frames[0], times["p50"])
        expected, scale = expected_bands(frames, signal.column, rows)
        for name in BAND_NAMES:
            np.testing.assert_array_equal(times[name], times["p50"])
            got = series[f"/bands/{signal.entity}/{name}"][1]
            err = np.abs(got - expected[name])
            bound = F32_REL * scale * (1 + 1e-9) + 1e-15 * np.abs(expected[name])
            assert np.all(err <= bound), (signal.entity, name, float((err / np.maximum(bound, 1e-300)).max()))
    return rows


def band_entities(path) -> set[str]:
    return {c.entity_path for c in RrdReader(path).stream() if c.entity_path.startswith("/bands/")}


# --------------------------------------------------------------------------------------------


def test_bands_equal_numpy_percentiles_of_every_run(tmp_path):
    frames = study(40, 301)
    produced: list[str] = []
    summary = write_study_recording(tmp_path / "study.rrd", study_name="bands", runs=runs_of(frames, produced),
                                    run_table=table_of(frames), max_runs=5, band_samples=50)
    verify_rrd(summary.path)
    assert produced == list(frames)                        # every run read, not only the overlaid
    assert (summary.runs_written, summary.band_runs, summary.band_samples) == (5, 40, 50)
    assert "5 runs overlaid" in summary.note
    assert "bands over all 40 runs at 50 of 301 samples" in summary.note
    series = read_series(summary.path)
    assert {e.split("/")[2] for e in series if not e.startswith("/bands/")} == set(list(frames)[:5])
    rows = assert_bands_match(series, list(frames.values()))
    assert len(rows) == 50 and rows[0] == 0 and rows[-1] == 300 and np.all(np.diff(rows) > 0)
    # over the 5 overlaid runs only, the 95 % band would be far lower: the test can tell
    first5, _ = expected_bands(list(frames.values())[:5], "gallery_pressure_pa", rows)
    assert np.max(series["/bands/gallery_pressure/p95"][1] - first5["p95"]) > 0.5
    # styled apart from the runs: one neutral colour, the median thicker than the 5/95 % lines
    colours = read_static(summary.path, "SeriesLines:colors")
    widths = read_static(summary.path, "SeriesLines:widths")
    names = read_static(summary.path, "SeriesLines:names")
    assert len({colours[f"/bands/{s.entity}/{n}"][0] for s in SIGNALS for n in BAND_NAMES}) == 1
    assert colours["/bands/eccentricity/p50"] != colours[f"/eccentricity/{list(frames)[0]}"]
    assert widths["/bands/gallery_pressure/p50"][0] > widths["/bands/gallery_pressure/p95"][0]
    assert names["/bands/pump_flow/p05"] == ["p05 pump"]


def test_runs_given_as_arrays_record_what_the_same_runs_as_frames_do(tmp_path):
    # the study's overview hands each run's columns as arrays: a frame only for the overlaid ones
    frames = study(12, 101)
    arrays = {rid: {c: f[c].to_numpy() for c in f.columns} for rid, f in frames.items()}
    got = {}
    for name, given in (("frames", frames), ("arrays", arrays)):
        runs = (RunSeries(rid, f"run {i}", ts, colour_key=i / 11) for i, (rid, ts) in enumerate(given.items()))
        summary = write_study_recording(tmp_path / f"{name}.rrd", study_name="s", runs=runs,
                                        run_table=table_of(frames), max_runs=4, band_samples=30)
        got[name] = (summary.runs_written, summary.band_runs, read_series(summary.path))
    assert got["frames"][:2] == got["arrays"][:2] == (4, 12)
    a, b = got["frames"][2], got["arrays"][2]
    assert set(a) == set(b) and len(a) > 4 * len(SIGNALS)
    for entity in a:
        for x, y in zip(a[entity], b[entity]):
            assert np.array_equal(x, y, equal_nan=True), entity
    with pytest.raises(ValueError, match="lacks columns"):
        bad = {k: v for k, v in arrays["r00000"].items() if k != "pump_flow_m3s"}
        write_study_recording(tmp_path / "bad.rrd", study_name="s", runs=[RunSeries("r00000", "x", bad)],
                              run_table=table_of(frames), max_runs=1)


def test_blueprint_shows_each_signals_bands_in_its_view(tmp_path):
    frames = study(3, 20)
    summary = write_study_recording(tmp_path / "s.rrd", study_name="bp", runs=runs_of(frames),
                                    run_table=table_of(frames))
    reader = RrdReader(summary.path)
    (blueprint,) = reader.blueprints()
    queries = [q for c in reader.stream(store=blueprint) if "ViewContents:query" in c.to_record_batch().schema.names
               for row in c.to_record_batch().column("ViewContents:query").to_pylist() for q in [row]]
    assert ["/gallery_pressure/**", "/bands/gallery_pressure/**"] in queries
    assert ["/pump_flow/**", "/engine_flow/**", "/control_flow/**",
            "/bands/pump_flow/**", "/bands/engine_flow/**", "/bands/control_flow/**"] in queries


def test_bands_over_decimated_runs_use_the_decimation_grid(tmp_path):
    frames = study(6, 120)
    summary = write_study_recording(tmp_path / "s.rrd", study_name="dec", runs=runs_of(frames),
                                    run_table=table_of(frames), max_runs=2, decimate_to=30)
    assert (summary.runs_written, summary.band_runs, summary.band_samples) == (6, 6, 30)
    series = read_series(summary.path)
    rows = assert_bands_match(series, list(frames.values()))
    np.testing.assert_array_equal(series[f"/gallery_pressure/{list(frames)[0]}"][0],
                                  np.rint(frames["r00000"]["time_s"].to_numpy()[rows] * 1e9).astype(np.int64))


def test_a_steady_study_has_bands_against_engine_speed(tmp_path):
    frames = study(5, 12, steady=True)
    summary = write_study_recording(tmp_path / "s.rrd", study_name="steady", runs=runs_of(frames),
                                    run_table=table_of(frames), timeline="engine_speed_rpm")
    assert summary.band_runs == 5
    series = read_series(summary.path)           # no sim_time: indexed by engine speed [rpm]

    def speed_rows(frame, speeds):
        grid = np.rint(frame["engine_speed_rpm"].to_numpy()).astype(np.int64)
        np.testing.assert_array_equal(grid, speeds)
        return np.arange(len(grid))

    assert_bands_match(series, list(frames.values()), rows_of=speed_rows)


def test_one_run_study(tmp_path):
    (frame,) = study(1, 50).values()
    run = lambda: iter([RunSeries("only", "base", frame)])  # noqa: E731
    table = pd.DataFrame({"run_id": ["only"]})
    auto = write_study_recording(tmp_path / "a.rrd", study_name="one", runs=run(), run_table=table)
    assert (auto.runs_written, auto.band_runs, auto.note) == (1, 0, "1 run overlaid.")
    assert not band_entities(auto.path)          # bands of one run would only repeat it
    verify_rrd(auto.path)
    forced = write_study_recording(tmp_path / "b.rrd", study_name="one", runs=run(), run_table=table, bands=True)
    assert forced.band_runs == 1 and "over all 1 run at 50 samples" in forced.note
    assert_bands_match(read_series(forced.path), [frame])   # every band is the run itself
    empty = write_study_recording(tmp_path / "c.rrd", study_name="none", runs=iter([]), run_table=table, bands=True)
    assert (empty.runs_written, empty.band_runs) == (0, 0)


def test_runs_on_another_grid_are_refused_or_leave_the_bands_out(tmp_path):
    frames = study(4, 30)
    frames["r00002"] = frames["r00002"].assign(time_s=lambda f: f["time_s"] + np.where(np.arange(30) == 7, 1e-6, 0))
    with pytest.raises(GridMismatchError, match=r"run 'r00002' has sample 7 at 0\.070001 s, run 'r00000' at 0\.07 s"):
        write_study_recording(tmp_path / "s.rrd", study_name="grid", runs=runs_of(frames),
                              run_table=table_of(frames), bands=True)
    assert list(tmp_path.iterdir()) == []        # no file, no temporary
    auto = write_study_recording(tmp_path / "s.rrd", study_name="grid", runs=runs_of(frames),
                                 run_table=table_of(frames), max_runs=3)
    assert auto.band_runs == 0 and auto.runs_written == 3
    assert "no percentile bands: run 'r00002' has sample 7" in auto.note
    assert not band_entities(auto.path)


@pytest.mark.slow
def test_a_2000_run_overview_is_as_small_as_its_overlay(tmp_path):
    """Size bound: per series entity (the max_runs x signals overlaid, plus 3 bands x signals) its
    samples at 24 bytes (float64 value, int64 sim_time, int64 engine-speed sequence: a ramp) and
    8 KiB of fixed cost (two chunks with their Arrow schemas and the run's property: 4.8 KiB
    measured with rerun-sdk 0.41), plus 1 MiB for the blueprint and the 500-row run table. The
    1800 runs beyond max_runs add nothing but their share of the bands: were they overlaid, their
    samples alone (1800 x 10 x 100 x 24 bytes, 43 MB) would break the bound (22 MB)."""
    n_runs, n_rows, max_runs = 2000, 100, 200
    rng = np.random.default_rng(1)
    base = {c: v.to_numpy() for c, v in frame_of(rng, n_rows, 1.0).items()}
    table = pd.DataFrame({"run_id": [f"r{i:05d}" for i in range(n_runs)], "status": "ok"})

    def runs():
        for i, factor in enumerate(rng.uniform(0.5, 1.5, n_runs)):
            frame = pd.DataFrame({c: v if c in ("time_s", "engine_speed_rpm") else v * factor for c, v in base.items()})
            yield RunSeries(f"r{i:05d}", f"run {i}", frame)

    summary = write_study_recording(tmp_path / "big.rrd", study_name="big", runs=runs(), run_table=table,
                                    max_runs=max_runs)
    assert (summary.runs_written, summary.band_runs, summary.band_samples) == (max_runs, n_runs, n_rows)
    assert "200 runs overlaid; only the first 200 in run order (max_runs=200); 5/50/95 % percentile bands " \
           "over all 2000 runs at 100 samples" in summary.note
    entities = len(SIGNALS) * (max_runs + len(BAND_NAMES))
    size = summary.path.stat().st_size
    assert size < entities * (n_rows * 24 + 8 * 2**10) + 2**20, size


def test_spilled_bands_equal_in_memory_bands_and_leave_no_file(tmp_path):
    frames = list(study(23, 40).values())
    with BandAccumulator(16) as kept, BandAccumulator(16, block_runs=5, memory_bytes=0, spill_dir=tmp_path,
                                                      spill_prefix=".study.rrd-bands" + store._TMP_MARK) as spilled:
        for i, frame in enumerate(frames):
            kept.add(f"r{i}", frame)
            spilled.add(f"r{i}", frame)
        assert not kept.spilled and spilled.spilled
        (leftover,) = tmp_path.iterdir()                      # what clean_temporaries would remove
        assert leftover.name.startswith(".study.rrd-bands") and store._TMP_MARK in leftover.name
        np.testing.assert_array_equal(spilled.percentiles(), kept.percentiles())
        assert spilled.percentiles().shape == (3, len(SIGNALS), 16)
    assert list(tmp_path.iterdir()) == []


def test_a_study_writer_spills_beside_the_recording_and_cleans_up(tmp_path, monkeypatch):
    monkeypatch.setattr(bands, "_MEMORY_BYTES", 0)
    monkeypatch.setattr(bands, "_BLOCK_RUNS", 4)
    frames = study(11, 25)
    seen: list[list[str]] = []

    def watched():
        for run in runs_of(frames):
            seen.append(sorted(p.name for p in tmp_path.iterdir()))
            yield run

    summary = write_study_recording(tmp_path / "study.rrd", study_name="spill", runs=watched(),
                                    run_table=table_of(frames), max_runs=2)
    assert any(any("-bands" + store._TMP_MARK in name for name in names) for names in seen)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["study.rrd"]
    assert_bands_match(read_series(summary.path), list(frames.values()))


def test_nan_samples_are_left_out_of_that_samples_bands():
    frames = list(study(9, 10).values())
    frames[3] = frames[3].assign(gallery_pressure_pa=lambda f: np.where(np.arange(10) == 4, np.nan,
                                                                        f.gallery_pressure_pa))
    with BandAccumulator(10) as acc:
        for i, frame in enumerate(frames):
            acc.add(f"r{i}", frame)
        got = acc.percentiles()[:, 0]                       # gallery pressure, the first signal
    values = np.stack([f["gallery_pressure_pa"].to_numpy() * 1e-5 for f in frames])
    np.testing.assert_allclose(got, np.nanpercentile(values, [5, 50, 95], axis=0), rtol=1e-6)
    assert np.isfinite(got).all()


@pytest.mark.parametrize("axis", [0, 1])
def test_nan_percentiles_equal_numpys_nanpercentile_to_the_bit(axis):
    # slices without NaN take numpy's vectorised path, those with one (or all NaN) nanpercentile's
    rng = np.random.default_rng(3)
    m = rng.normal(size=(400, 60)).astype(np.float32).astype(np.float64)
    m[5, 3], m[:, 7], m[10:20, 9] = np.nan, np.nan, np.nan
    m = m if axis == 0 else m.T.copy()
    with np.errstate(all="ignore"), pytest.warns(RuntimeWarning):
        want = np.nanpercentile(m, [5, 50, 95], axis=axis)
    got = bands.nan_percentiles(m.copy(), [5, 50, 95], axis=axis, overwrite_input=True)
    assert np.array_equal(got, want, equal_nan=True)
    assert np.isnan(got[:, 7]).all() and np.isfinite(np.delete(got, 7, axis=1)).all()
