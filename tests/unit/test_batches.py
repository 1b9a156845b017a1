"""Batch files (pipeline/batches.py): the stored precision, the layout of a file, and the size of
a real run.

Expected values: the float64 result itself (stored values within the stated resolution of it,
an independent bound 2**-17 computed here), the records written (round trips), and the issue's
storage budget (<= 0.15 MB for a 600 s run at 10 Hz).
"""
from __future__ import annotations

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from model.params import load_pump
from model.profiles import profile_from_dict
from model.simulate import Scenario, simulate
from model.system import OUTPUT_UNITS
from pipeline import batches, store, worker
from pipeline.store import StudyLayout

BASES = {"pressure_pa": 6e5, "flow_m3s": 1e-3, "eccentricity_m": 0.004, "valve_opening_m": 0.005}


def test_rounding_keeps_17_significant_bits():
    rng = np.random.default_rng(3)
    x = rng.standard_normal(200_000) * 10.0 ** rng.uniform(-30, 30, 200_000)
    r = batches.round_float32(x)
    assert r.dtype == np.float32
    rel = np.abs(r.astype(float) - x) / np.abs(x)
    assert rel.max() <= 2.0 ** -17                                   # half a unit of the 17th bit
    assert rel.max() > 2.0 ** -18                                    # and not more bits than said
    mantissa = r.view(np.uint32) & np.uint32(0x7FFFFF)
    assert (mantissa & np.uint32(0x7F) == 0).all()                   # 16 stored mantissa bits, 7 zero
    np.testing.assert_array_equal(batches.round_float32(r), r)       # rounding a stored value again: no change
    special = batches.round_float32(np.array([0.0, -0.0, np.nan, np.inf, -np.inf, 1.0]))
    assert special[0] == 0 and np.isnan(special[2]) and special[3] == np.inf and special[4] == -np.inf
    assert special[5] == 1.0


def entry(run_id, n=7, status="ok", scale=1.0):
    frame = None
    if status == "ok":
        t = np.linspace(0, 0.6, n)
        frame = pd.DataFrame({c: np.sin(t + k) * scale for k, c in enumerate(OUTPUT_UNITS)})
        frame["time_s"] = t
    return batches.BatchEntry({"run_id": run_id, "label": run_id, "status": status, "message": "m",
                               "metrics": {"x": 1.5}, "per_unit": BASES}, frame)


def test_a_batch_holds_one_row_group_per_run_and_the_records(tmp_path):
    runs = [entry("a"), entry("b", status="timeout"), entry("c", n=4, scale=2.0)]
    data, records = batches.encode_batch(runs, written_ns=7)
    assert data == batches.encode_batch(runs, written_ns=7)[0]        # the same bytes whoever encodes them
    path = tmp_path / "batch-0000000-x.parquet"
    path.write_bytes(data)
    md = pq.read_metadata(path)
    assert md.num_row_groups == 2 and [md.row_group(i).num_rows for i in range(2)] == [7, 4]
    assert [(r["run_id"], r["row_group"], r["timeseries_rows"]) for r in records] == \
        [("a", 0, 7), ("b", None, None), ("c", 1, 4)]
    written, back = batches.read_batch_records(path)
    assert written == 7 and back == records
    # the per-unit columns are not stored, and come back from the record's bases on read
    assert not set(batches.PER_UNIT) & set(pq.read_schema(path).names)
    c = batches.read_run(path, 1, BASES)
    assert list(c.columns) == list(OUTPUT_UNITS)
    src = runs[2].frame
    np.testing.assert_allclose(c["gallery_pressure_pu"], src["gallery_pressure_pa"] / 6e5, rtol=2.0 ** -17)
    np.testing.assert_allclose(c["valve_opening_pu"], src["valve_opening_m"] / 0.005, rtol=2.0 ** -17)
    np.testing.assert_array_equal(c["time_s"], src["time_s"])
    assert set(pd.read_parquet(path)["run_id"]) == {"a", "c"}


def test_picked_rows_equal_the_same_rows_of_the_whole_run(tmp_path):
    # the report thins each run before the conversion: the same floats as thinning afterwards
    data, _ = batches.encode_batch([entry("a", n=9), entry("b", n=12, scale=3.0)], written_ns=1)
    path = tmp_path / "batch-0000000-x.parquet"
    path.write_bytes(data)
    columns = ["time_s", "gallery_pressure_pa", "gallery_pressure_pu", "eccentricity_pu"]
    whole = batches.FileCache().arrays(path, 1, BASES, columns)
    seen = []

    def pick(n):
        seen.append(n)
        return np.array([0, 4, n - 1])

    picked = batches.FileCache().arrays(path, 1, BASES, columns, pick)
    assert seen == [12] and list(picked) == columns
    for c in columns:
        assert np.array_equal(picked[c], whole[c][[0, 4, 11]])


def test_a_600_s_dyno_run_fits_the_budget_and_the_stated_precision(tmp_path, reference_pump):
    profile = profile_from_dict({"kind": "table", "path": "configs/profiles/dyno_like_speed.csv"},
                                base_dir=store.Path(__file__).resolve().parents[2])
    result = simulate(reference_pump, Scenario(profile, 10.0), solver="fast")
    ts = result.timeseries
    assert len(ts) == 6001
    data, _ = batches.encode_batch([batches.BatchEntry({"run_id": "0123456789abcdef", "per_unit":
                                                         batches.per_unit_bases(reference_pump)}, ts)])
    assert len(data) <= 150_000, len(data)             # the 0.15 MB per run (0.75 MB as float64)
    layout = StudyLayout(tmp_path / "s")
    store.write_batch(layout, "batch-0000000-x.parquet", data)
    back = store.load_timeseries(layout.root, ["0123456789abcdef"])
    for col in OUTPUT_UNITS:                           # every value within 2**-17 of the float64 result
        ref, got = ts[col].to_numpy(), back[col].to_numpy()
        np.testing.assert_array_equal(np.isnan(got), np.isnan(ref))
        ok = ~np.isnan(ref)
        assert (np.abs(got[ok] - ref[ok]) <= 2.0 ** -17 * np.abs(ref[ok])).all(), col


def test_a_worker_writes_what_it_finished_every_flush_interval(doe, monkeypatch):
    from pipeline.study import load_study

    study = load_study(doe.write_study())
    layout = StudyLayout(doe.tmp_path / "out")
    layout.make_dirs()
    tasks = [worker.RunTask(rc, study.simulation_scenario(), study.solver, study.solver_options, None, None, layout)
             for rc in study.run_cases()]
    monkeypatch.setattr(worker, "FLUSH_S", 0.0)       # every run is due at once: one file each
    done = worker.execute_batch(tasks)
    assert [o.run_id for o in done] == [t.run_case.run_id for t in tasks]
    assert len(list(layout.timeseries_dir.glob("batch-*.parquet"))) == len(tasks)
    monkeypatch.setattr(worker, "FLUSH_S", 1e9)
    other = StudyLayout(doe.tmp_path / "other")
    worker.execute_batch([t.__class__(**{**t.__dict__, "layout": other}) for t in tasks])
    files = list(other.timeseries_dir.glob("batch-*.parquet"))
    assert len(files) == 1 and pq.read_metadata(files[0]).num_row_groups == len(tasks)
    a = doe.timeseries(layout.root)
    pd.testing.assert_frame_equal(a, doe.timeseries(other.root), check_exact=True)   # bit-identical, however batched


def test_batches_cover_every_run_once_in_order_and_start_short():
    from types import SimpleNamespace

    from model.profiles import ramp
    from pipeline.backends import MAX_BATCH, batched

    def tasks(n, solver):
        return [SimpleNamespace(solver=solver, scenario=SimpleNamespace(profile=ramp(0, 1, 1)), i=i) for i in range(n)]

    many = tasks(4000, "fast")
    groups = batched(many, 2)
    assert [t.i for g in groups for t in g] == list(range(4000))
    assert [len(g) for g in groups[:3]] == [1, 1, MAX_BATCH]   # a first result at once
    assert max(len(g) for g in groups) == MAX_BATCH
    assert len(batched(tasks(40, "fast"), 2)[-1]) <= 5                   # ~4 batches a worker: even to the end
    assert {len(g) for g in batched(tasks(10, "reference"), 2)} == {1}   # seconds a run: one at a time
