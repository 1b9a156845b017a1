"""Exit codes a script can trust (issue 12): 3 for the environment (read-only or full disk,
unwritable --out, corrupt stored file), one line and no traceback; a bug keeps its traceback and
exits 70.  The expected codes are the CLI's documented contract (README, pipeline/cli.py).
"""
from __future__ import annotations

import errno
import os
import subprocess
import sys

import pytest

from pipeline import runner, store


@pytest.fixture
def in_tmp(doe, monkeypatch):
    monkeypatch.chdir(doe.tmp_path)
    return doe


def one_line(result) -> str:
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.output, result.output
    return lines[0]


def test_a_full_disk_is_exit_3_in_one_line(in_tmp, monkeypatch):
    def full(path, table):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(store, "write_table", full)             # an injected ENOSPC
    line = one_line(in_tmp.invoke("run", in_tmp.write_study(), "--no-rrd", "--jobs", "1", rc=3))
    assert "No space left on device" in line and "design.parquet" in line and "disk is full" in line


def test_out_below_a_file_is_exit_3(in_tmp):
    (in_tmp.tmp_path / "a_file").write_text("")
    line = one_line(in_tmp.invoke("run", in_tmp.write_study(), "--no-rrd", "--out", "a_file/results", rc=3))
    assert "Not a directory" in line


def test_a_corrupt_runs_table_is_exit_3_for_show_and_view(in_tmp):
    in_tmp.invoke("run", in_tmp.write_study(), "--no-rrd", rc=0)
    runs = in_tmp.tmp_path / "results" / "small" / "runs.parquet"
    data = runs.read_bytes()
    runs.write_bytes(data[:100] + b"\xff" * 200 + data[300:])     # bytes overwritten mid-file, same size
    for args in (("show",), ("view", "--run", "0")):
        line = one_line(in_tmp.invoke(args[0], runs.parent, *args[1:], rc=3))
        assert "corrupt or unreadable" in line and "runs.parquet" in line
    in_tmp.invoke("run", in_tmp.write_study(), "--no-rrd", rc=0)     # the next run rebuilds it from records
    assert len(store.read_table(runs)) == 3


def test_a_read_only_results_folder_is_exit_3(doe):
    """As root a private read-only tmpfs (unshare -m; chmod does not stop root), else chmod."""
    study = doe.write_study()
    out = doe.tmp_path / "ro"
    out.mkdir()
    run = f"{sys.executable} -m pipeline.cli run {study} --no-rrd --out {out}"
    if os.geteuid() == 0:
        script = (f"mount -t tmpfs -o size=16m tmpfs {out} && {run} >/dev/null 2>&1 && "
                  f"mount -o remount,ro {out} && {run} --rerun-all")
        done = subprocess.run(["unshare", "-m", "sh", "-c", script], capture_output=True, text=True,
                              timeout=120, env=doe.cli_env(), cwd=doe.tmp_path)
    else:
        subprocess.run(run.split(), check=True, capture_output=True, env=doe.cli_env(), cwd=doe.tmp_path)
        for path in [out, *out.rglob("*")]:
            path.chmod(0o555 if path.is_dir() else 0o444)
        done = subprocess.run([*run.split(), "--rerun-all"], capture_output=True, text=True, timeout=120,
                              env=doe.cli_env(), cwd=doe.tmp_path)
        for path in [out, *out.rglob("*")]:
            path.chmod(0o755)
    assert done.returncode == 3, done.stdout + done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    assert ("Read-only file system" in lines[0] or "Permission denied" in lines[0]) and "--out" in lines[0]


def test_a_bug_keeps_its_traceback_and_exits_70(in_tmp, monkeypatch):
    def broken(*args, **kwargs):
        raise TypeError("a bug")

    monkeypatch.setattr(runner, "run_study", broken)
    done = in_tmp.invoke("run", in_tmp.write_study(), "--no-rrd", "--jobs", "1", rc=70)
    assert "Traceback" in done.output and "TypeError: a bug" in done.output and "please report it" in done.output


@pytest.mark.parametrize("option", [("--backend", "foo"), ("--jobs", "x")])
def test_a_bad_option_value_is_a_usage_error_not_a_bug(in_tmp, option):
    """typer's own usage error (exit 2, naming the option), whichever click typer parses with."""
    result = in_tmp.invoke("run", in_tmp.write_study(), "--no-rrd", *option, rc=2)
    assert "this is a bug" not in result.output and "Traceback" not in result.output, result.output
    assert option[0] in result.output
