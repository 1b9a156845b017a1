"""``vdop-doe show`` on big studies: a summary above 200 rows, --head, --sort, --status, --all-rows.

The runs tables are written directly into a tmp folder (running 300 runs would take a minute
for nothing that show reads differently): known statuses, warnings and pressures, so that every
count and order is known without the code under test.
"""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pipeline import store

N = 300
FAILED, TIMEOUT, WARNED = 15, 5, 7


def _table(n: int = N) -> pd.DataFrame:
    """n runs: the first FAILED failed, the next TIMEOUT timed out (no pressures), the rest ok;
    WARNED of the ok ones with speed_above_max; the ok runs' pressures k * 1000 Pa, k = FAILED +
    TIMEOUT .. n-1, in a shuffled order."""
    rng = np.random.default_rng(3)
    status = ["failed"] * FAILED + ["timeout"] * TIMEOUT + ["ok"] * (n - FAILED - TIMEOUT)
    warned = np.zeros(n, dtype=bool)
    warned[FAILED + TIMEOUT: FAILED + TIMEOUT + WARNED] = True
    pressure = np.full(n, np.nan)
    pressure[FAILED + TIMEOUT:] = (FAILED + TIMEOUT + rng.permutation(n - FAILED - TIMEOUT)) * 1000.0
    return pd.DataFrame({
        "run_id": [f"{i:016x}" for i in range(n)], "case_index": np.arange(n, dtype="int64"),
        "label": [f"run{i}" for i in range(n)], "status": pd.array(status, dtype="string"),
        "n_warnings": warned.astype("int64"),
        "warnings": pd.array(np.where(warned, "speed_above_max", ""), dtype="string"),
        "message": pd.array(["ok"] * n, dtype="string"),
        "max_gallery_pressure_pa": pressure, "wall_time_s": np.full(n, 0.1)})


@pytest.fixture
def big(tmp_path):
    folder = tmp_path / "big"
    store.write_table(folder / "runs.parquet", _table())
    return folder


def _rows(output: str) -> list[list[str]]:
    """The data rows of a printed table (after its header line), split into cells."""
    lines = output.strip().splitlines()
    start = next(i for i, line in enumerate(lines) if line.split()[:2] == ["label", "status"])
    rows = []
    for line in lines[start + 1:]:
        if not line.split() or not line.split()[0].startswith("run"):
            break
        rows.append(line.split())
    return rows


def test_above_200_rows_a_summary_instead_of_every_row(doe, big):
    out = doe.invoke("show", big, rc=0).output
    lines = out.strip().splitlines()
    assert len(lines) < 30, out
    assert lines[0] == f"{N} run(s): {N - FAILED - TIMEOUT} ok, {FAILED} failed, {TIMEOUT} timeout; {WARNED} with warnings"
    assert lines[1] == f"warnings: {WARNED} speed_above_max"
    assert [r[0] for r in _rows(out)] == [f"run{i}" for i in range(10)]     # the first rows, design order
    assert "--head N" in out and "--all-rows" in out


def test_200_rows_are_still_printed_in_full(doe, tmp_path):
    folder = tmp_path / "two_hundred"
    store.write_table(folder / "runs.parquet", _table(200))
    out = doe.invoke("show", folder, rc=0).output
    assert len(_rows(out)) == 200 and "run(s):" not in out


def test_head_status_and_all_rows_print_rows(doe, big):
    assert [r[0] for r in _rows(doe.invoke("show", big, "--head", "5", rc=0).output)] == [f"run{i}" for i in range(5)]
    failed = _rows(doe.invoke("show", big, "--status", "failed", rc=0).output)
    assert len(failed) == FAILED and all(r[1] == "failed" for r in failed)
    warned = _rows(doe.invoke("show", big, "--status", "warnings", rc=0).output)
    assert [r[0] for r in warned] == [f"run{i}" for i in range(FAILED + TIMEOUT, FAILED + TIMEOUT + WARNED)]
    assert all(r[3] == "speed_above_max" for r in warned)
    assert len(_rows(doe.invoke("show", big, "--all-rows", rc=0).output)) == N


def test_sort_descending_ascending_and_missing_values_last(doe, big):
    top = _rows(doe.invoke("show", big, "--sort=-max_gallery_pressure_bar", "--head", "3", rc=0).output)
    # pressures k * 1000 Pa: the largest three are (N-1, N-2, N-3) * 0.01 bar
    assert [float(r[-2]) for r in top] == pytest.approx([(N - 1) * 0.01, (N - 2) * 0.01, (N - 3) * 0.01])
    rows = _rows(doe.invoke("show", big, "--sort", "max_gallery_pressure_pa", "--all-rows", rc=0).output)
    values = [float(r[-2]) for r in rows]
    assert values[: N - FAILED - TIMEOUT] == pytest.approx([k * 0.01 for k in range(FAILED + TIMEOUT, N)])
    assert all(np.isnan(v) for v in values[N - FAILED - TIMEOUT:])        # the runs without a value last


@pytest.mark.parametrize("args, key", [(["--sort", "nope"], "--sort: got 'nope'"),
                                       (["--status", "fail"], "--status: got 'fail'")])
def test_a_bad_column_or_status_is_one_line(doe, big, args, key):
    done = doe.invoke("show", big, *args, rc=2)
    assert done.output.count("\n") == 1 and done.output.startswith(f"error: {big.resolve()}: {key}; allowed: ")
    assert "did you mean" in done.output or "allowed: a column" in done.output


def test_a_table_from_before_the_warning_columns_shows_none(doe, big):
    store.write_table(big / "runs.parquet", _table().drop(columns=["n_warnings", "warnings"]))
    out = doe.invoke("show", big, rc=0).output
    assert out.splitlines()[0].endswith("; 0 with warnings")
    assert all(r[2] == "0" for r in _rows(out))
    assert doe.invoke("show", big, "--status", "warnings", rc=0).output == f"no run with warnings (of {N})\n"
