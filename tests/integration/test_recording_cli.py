"""End to end: run recordings written by joblib workers, a study streamed from Parquet, both
checked with the ``rerun`` CLI (``rrd verify`` and ``rrd print``).

Expected values: the Parquet file is the reference copy of the data; the recording must hold
the same samples in display units (1 bar = 1e5 Pa), to 1e-9 relative.
"""

from __future__ import annotations

import subprocess

import joblib
import numpy as np
import pandas as pd
import pyarrow.parquet as pq
from rerun.chunk import RrdReader

from pipeline.recording import (
    SIGNALS,
    RunSeries,
    rerun_cli,
    verify_rrd,
    write_run_recording,
    write_study_recording,
)

N_RUNS = 8
N_ROWS = 300


def spec_timeseries(run_id: str, seed: int) -> pd.DataFrame:
    """Spec §7 columns (float64, run_id str) with seeded noise."""
    rng = np.random.default_rng(seed)
    columns = [
        "time_s", "engine_speed_rpm", "pump_flow_m3s", "engine_flow_m3s", "control_flow_m3s",
        "gallery_pressure_pa", "outlet_pressure_pa", "spring_chamber_pressure_pa", "orifice_dp_pa",
        "spool_position_m", "valve_opening_m", "ring_position_m", "eccentricity_m", "drive_power_w",
        "gallery_pressure_pu", "outlet_pressure_pu", "pump_flow_pu", "engine_flow_pu", "eccentricity_pu",
        "valve_opening_pu",
    ]
    frame = pd.DataFrame(rng.uniform(0.0, 1.0, (N_ROWS, len(columns))), columns=columns)
    frame["time_s"] = np.arange(N_ROWS) * 0.1
    frame["gallery_pressure_pa"] = np.minimum(1e5 + 2e3 * frame["time_s"], 3e5 + 1e4 * seed)
    frame.insert(0, "run_id", run_id)
    return frame


def write_in_worker(folder: str, run_id: str, seed: int) -> str:
    frame = spec_timeseries(run_id, seed)
    return str(write_run_recording(f"{folder}/{run_id}.rrd", run_id=run_id, label=f"level {seed}", timeseries=frame))


def test_joblib_workers_write_valid_run_recordings(tmp_path):
    paths = joblib.Parallel(n_jobs=2, backend="loky")(
        joblib.delayed(write_in_worker)(str(tmp_path), f"run{i}", i) for i in range(N_RUNS)
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(f"run{i}.rrd" for i in range(N_RUNS))
    for path in paths:
        verify_rrd(path)
    printed = subprocess.run([*rerun_cli(), "rrd", "print", paths[0]], capture_output=True, text=True, check=True)
    assert "/gallery_pressure/run0" in printed.stdout + printed.stderr


def test_study_streamed_from_parquet(tmp_path):
    parquet = tmp_path / "timeseries.parquet"
    pd.concat([spec_timeseries(f"run{i}", i) for i in range(N_RUNS)]).to_parquet(parquet, row_group_size=N_ROWS)
    table = pd.DataFrame({"run_id": [f"run{i}" for i in range(N_RUNS)], "label": [f"level {i}" for i in range(N_RUNS)],
                          "regulated_pressure_pa": [3e5 + 1e4 * i for i in range(N_RUNS)]})

    def runs_from_parquet():
        file = pq.ParquetFile(parquet)
        for group in range(file.num_row_groups):  # one run per row group: read one at a time
            frame = file.read_row_group(group).to_pandas()
            run_id = frame["run_id"].iloc[0]
            yield RunSeries(run_id, f"level {group}", frame, colour_key=group / (N_RUNS - 1))

    summary = write_study_recording(
        tmp_path / "study.rrd", study_name="parquet", runs=runs_from_parquet(), run_table=table, max_runs=5
    )
    assert (summary.runs_written, summary.runs_skipped) == (5, 3)
    verify_rrd(summary.path)

    reference = pd.read_parquet(parquet).set_index("run_id")
    logged: dict[str, dict[int, float]] = {}
    for chunk in RrdReader(summary.path).stream():
        if chunk.is_static or not chunk.entity_path.startswith("/gallery_pressure/"):
            continue
        batch = chunk.to_record_batch()
        times = batch.column("sim_time").cast("int64").to_pylist()
        values = [v[0] for v in batch.column("Scalars:scalars").to_pylist()]
        logged.setdefault(chunk.entity_path.rsplit("/", 1)[1], {}).update(zip(times, values))
    assert sorted(logged) == [f"run{i}" for i in range(5)]
    for run_id, samples in logged.items():
        expected = reference.loc[run_id, "gallery_pressure_pa"].to_numpy() * 1e-5
        np.testing.assert_allclose([samples[t] for t in sorted(samples)], expected, rtol=1e-9)
    entities = {c.entity_path for c in RrdReader(summary.path).stream() if not c.is_static}
    assert len([e for e in entities if e.split("/")[1] in {s.entity for s in SIGNALS}]) == 5 * len(SIGNALS)
