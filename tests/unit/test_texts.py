"""What the commands print (pipeline/texts.py), without a subprocess."""
from pathlib import Path
from types import SimpleNamespace

import pandas as pd

from pipeline import texts


def _table():
    return pd.DataFrame({"run_id": ["a1", "b2"], "label": ["x", "y"], "status": ["ok", "failed"],
                         "regulated_pressure_pa": [3.5e5, 4.25e5], "solver_steps": [10, 20]})


def test_show_converts_pressures_to_bar_and_keeps_si_with_all():
    lines = texts.show_text(_table()).splitlines()
    # a table without the warning columns (runs.parquet from before them) shows 0 / "" there
    assert lines[0].split() == ["label", "status", "n_warnings", "warnings", "regulated_pressure_bar"]
    assert [float(line.split()[-1]) for line in lines[1:]] == [3.5, 4.25]
    full = texts.show_text(_table(), all_columns=True).splitlines()
    assert "regulated_pressure_pa" in full[0].split() and "solver_steps" in full[0].split()
    assert float(full[1].split()[full[0].split().index("regulated_pressure_pa")]) == 3.5e5


def test_show_all_runs_puts_the_run_id_first():
    table = _table().assign(in_design=[True, False])
    assert texts.show_text(table, all_runs=True).splitlines()[0].split()[:2] == ["run_id", "in_design"]


def test_verify_lists_twenty_broken_runs_then_counts_the_rest():
    found = SimpleNamespace(checked=30, broken=[(f"r{i}", "crc mismatch") for i in range(25)],
                            files=[(Path("runs.parquet"), "unreadable")])
    lines, sound = texts.verify_lines("results/s", found)
    assert not sound
    assert sum(line.startswith("  broken: run ") for line in lines) == texts.VERIFY_LISTED
    assert "  ... 5 more" in lines and "  broken: runs.parquet unreadable" in lines
    assert lines[-1].startswith("results/s: 30 run(s) checked, 25 broken")
    lines, sound = texts.verify_lines("results/s", SimpleNamespace(checked=3, broken=[], files=[]))
    assert sound and lines == ["results/s: 3 run(s) verified, every file sound"]


def test_clean_line_says_what_was_freed():
    done = SimpleNamespace(runs=4, files=9, bytes=3 * 1024 ** 2, kept_foreign=1)
    line = texts.clean_line("results/s", done, keep_current=True)
    assert line.startswith("results/s: removed 4 archived run(s): 9 file(s), ")
    assert line.endswith("; left alone 1 file(s) vdop-doe did not write")
