"""The runs a design change moves to archive/ (and takes back from it) are counted right
(pipeline/store.py archive_runs/restore_runs, pipeline/cluster.py for an object store).

The expected counts come from the designs themselves: every row of the csv designs written
here is a distinct run, so the runs that leave are the rows of the previous design that the
next one lacks, and the runs taken back are the rows of the next design that an earlier one had
and the previous one did not.  The studies are steady (three speeds, fast solver: ~3 ms a run),
and one worker writes them into batch files of up to 64 runs, so that the files hold runs that
stay and runs that leave.
"""
from __future__ import annotations

import contextlib
import random
import re
import shutil

import pytest

from pipeline import batches, store
from pipeline.cluster import ObjectStore, archive_and_restore

ARCHIVED = re.compile(r"(\d+) run\(s\) no longer in the design moved to archive/")
RESTORED = re.compile(r"(\d+) run\(s\) of this design taken back from archive/")
ROWS = [(a, b) for a in range(10000, 20000, 500) for b in range(3000, 7500, 300)]    # 300 distinct runs


def write_design(doe, rows) -> None:
    (doe.tmp_path / "cases.csv").write_text("spool.spring_rate,ring.spring_rate\n"
                                            + "".join(f"{a},{b}\n" for a, b in rows))


def study(doe):
    return doe.write_study(factors=None, design={"name": "csv", "path": "cases.csv"}, solver="fast",
                           scenario={"profile": {"kind": "steady", "speeds_rpm": [1000, 2000, 3000]}})


def count(pattern, text: str) -> int:
    found = pattern.search(text)
    return int(found[1]) if found else 0


def batch_ids_of(path) -> set[str]:
    return {r["run_id"] for r in batches.read_batch_records(path)[1]}


def batch_ids(folder) -> list[set[str]]:
    return [batch_ids_of(p) for p in sorted((folder / "timeseries").glob("batch-*.parquet"))]


def run(doe, path, *flags) -> str:
    return doe.invoke("run", path, "--out", doe.tmp_path / "results", "--jobs", "1", *flags, rc=0).output


@pytest.mark.parametrize("first, flags, leaves", [
    (ROWS, ("--no-rrd",), (8, 8, 7, 40, 1, 8)),              # a few hundred runs
    (ROWS[:40], ("--rrd-max-runs", "1"), (8, 3, 8)),          # <= 50 runs: a recording each too
], ids=["300-runs", "40-runs-with-recordings"])
def test_several_design_changes_in_a_row_count_the_runs_that_moved(doe, first, flags, leaves):
    path, folder = study(doe), doe.tmp_path / "results" / "small"
    write_design(doe, first)
    run(doe, path, *flags)
    ids = dict(zip(first, store.read_table(folder / "runs.parquet")["run_id"]))
    assert max(len(f) for f in batch_ids(folder)) > 8      # files of many runs each
    rng = random.Random(5)
    previous = set(first)
    for leave in leaves:
        rows = sorted(rng.sample(first, len(first) - leave))
        write_design(doe, rows)
        before = batch_ids(folder)
        now = set(rows)
        out = run(doe, path, *flags)
        moved_ids = {ids[r] for r in previous - now}
        if leave > 1:
            assert any(f & moved_ids and f - moved_ids for f in before)   # a file held runs that stay and leave
        assert count(ARCHIVED, out) == len(previous - now), out
        assert count(RESTORED, out) == len(now - previous), out      # every row came from the first design
        assert f"{len(rows)} run(s): {len(rows)} ok" in out and "0 run now" in out   # nothing lost, nothing redone
        assert set().union(*batch_ids(folder)) == {ids[r] for r in now}
        if "--no-rrd" not in flags:       # each run of the design keeps its recording
            assert {p.stem for p in (folder / "recordings").glob("*.rrd")} == {ids[r] for r in now}
        previous = now
    archived = {r["run_id"] for p in (folder / "archive" / "timeseries").glob("batch-*.parquet")
                for r in batches.read_batch_records(p)[1]}
    assert archived == {ids[r] for r in set(first) - previous}          # every run is somewhere, once


def test_the_runs_own_recordings_stay_with_the_runs(doe):
    """A small study has one recording a run: a design change moves the leaving runs' recordings
    with them and leaves those of the runs that stay (before, every recording moved and was
    counted as a run: 20 + 8 = 28 "runs moved" for 8)."""
    path, folder = study(doe), doe.tmp_path / "results" / "small"
    rows = ROWS[:20]
    write_design(doe, rows)
    run(doe, path)                                     # <= 50 runs: recordings/<run_id>.rrd each
    ids = dict(zip(rows, store.read_table(folder / "runs.parquet")["run_id"]))
    assert {p.stem for p in (folder / "recordings").glob("*.rrd")} == set(ids.values())
    kept = rows[:6] + rows[14:]
    write_design(doe, kept)
    out = run(doe, path)
    assert count(ARCHIVED, out) == 8, out
    assert {p.stem for p in (folder / "recordings").glob("*.rrd")} == {ids[r] for r in kept}
    assert {p.stem for p in (folder / "archive" / "recordings").glob("*.rrd")} == {ids[r] for r in rows[6:14]}
    write_design(doe, rows)                            # back to the first design: they return
    out = run(doe, path)
    assert count(RESTORED, out) == 8 and count(ARCHIVED, out) == 0, out
    assert {p.stem for p in (folder / "recordings").glob("*.rrd")} == set(ids.values())


def test_a_run_stored_twice_moves_as_one_run(doe):
    """A kill between storing a rerun's new copy and pruning the old one leaves a run in two
    batch files; leaving the design, it is one run."""
    path, folder = study(doe), doe.tmp_path / "results" / "small"
    rows = ROWS[:10]
    write_design(doe, rows)
    run(doe, path, "--no-rrd")
    files = sorted((folder / "timeseries").glob("batch-*.parquet"))
    for i, p in enumerate(files):                     # every run twice, in two files
        shutil.copy(p, p.with_name(f"batch-0000000-{i:010x}.parquet"))
    assert len(batch_ids(folder)) == 2 * len(files)
    write_design(doe, rows[3:])
    out = run(doe, path, "--no-rrd")
    assert count(ARCHIVED, out) == 3, out


@pytest.fixture
def memory_store(request):
    target = ObjectStore(f"memory://vdop-doe-{request.node.name}")
    yield target
    with contextlib.suppress(FileNotFoundError):
        target.fs.rm(target.root, recursive=True)


def test_an_object_store_counts_each_run_once(doe, memory_store):
    """The object-store path (--backend dask --out s3://...) splits batch objects the same way."""
    path, folder = study(doe), doe.tmp_path / "results" / "small"
    write_design(doe, ROWS[:70])
    run(doe, path, "--no-rrd")
    files = sorted((folder / "timeseries").glob("batch-*.parquet"), key=lambda p: -len(batch_ids_of(p)))
    for p in files:
        memory_store.put(f"timeseries/{p.name}", p.read_bytes())
    memory_store.put("timeseries/batch-0000000-ffffffffff.parquet", files[0].read_bytes())   # stored twice
    biggest = sorted(batch_ids_of(files[0]))
    assert len(biggest) > 8
    ids = set().union(*map(batch_ids_of, files))
    leaving = set(biggest[:5]) | set(sorted(ids - set(biggest))[:3])   # 5 stored twice, 3 elsewhere
    current = ids - leaving
    assert archive_and_restore(memory_store, current) == (8, 0)
    assert archive_and_restore(memory_store, set(ids)) == (0, 8)
