"""The command line's edges: a bad option value is one line and exit 2, a closed stdout pipe ends
quietly (141), ``--version`` prints the version pyproject.toml declares."""
from __future__ import annotations

import enum
import os
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import Annotated, Optional

import pytest
import typer
from typer.testing import CliRunner

from pipeline.cli import app
from pipeline.usage import EXIT_BROKEN_PIPE, allowed_text, raw_value

ROOT = Path(__file__).resolve().parents[2]
runner = CliRunner()


def _invoke(*args: str):
    return runner.invoke(app, list(args), prog_name="vdop-doe")


@pytest.mark.parametrize("args, line", [
    (("run", "configs/springs.yaml", "--backend", "foo"), "error: --backend: got 'foo'; allowed: loky, dask"),
    (("run", "configs/springs.yaml", "--jobs", "abc"), "error: --jobs: got 'abc'; allowed: an integer"),
    (("run", "configs/springs.yaml", "-jabc"), "error: --jobs: got 'abc'; allowed: an integer"),
    (("run", "configs/springs.yaml", "--jobs=x1"), "error: --jobs: got 'x1'; allowed: an integer"),
    (("run", "configs/springs.yaml", "--max-runs", "0"), "error: --max-runs: got '0'; allowed: an integer >= 1"),
    (("run", "configs/springs.yaml", "--rrd-decimate", "1"),
     "error: --rrd-decimate: got '1'; allowed: an integer >= 2"),
    (("analyze", "results/x", "--conf", "abc"), "error: --conf: got 'abc'; allowed: a number"),
    (("run", "configs/springs.yaml", "-j"), "error: -j: got nothing; allowed: an integer"),
    (("run", "configs/springs.yaml", "--no-rrd=3"), "error: --no-rrd: got '3'; allowed: no value (a switch)"),
])
def test_bad_option_value_is_one_line_exit_2(args, line):
    done = _invoke(*args)
    assert done.exit_code == 2
    assert done.output.splitlines() == [line]


@pytest.mark.parametrize("args, start", [
    (("run", "configs/springs.yaml", "--bogus"), "error: vdop-doe run: option: got '--bogus'; allowed: --backend, "),
    (("bogus",), "error: vdop-doe: command: got 'bogus'; allowed: validate, expand, run, "),
    (("run",), "error: vdop-doe run: STUDY_FILE: got nothing; allowed: study file (YAML)"),
    (("run", "a.yaml", "b.yaml"), "error: vdop-doe run: Got unexpected extra argument"),
])
def test_other_usage_errors_are_one_line(args, start):
    done = _invoke(*args)
    assert done.exit_code == 2
    assert len(done.output.splitlines()) == 1 and done.output.startswith(start), done.output
    assert "╭" not in done.output


def test_version_is_pyprojects():
    declared = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    done = _invoke("--version")
    assert done.exit_code == 0 and done.output == f"vdop-doe {declared}\n"


class _Colour(str, enum.Enum):
    red = "red"
    blue = "blue"


def _command(n: Annotated[Optional[int], typer.Option("--n", min=3)] = None,
             x: Annotated[float, typer.Option("--x", min=0, max=1)] = 0.5,
             c: Annotated[_Colour, typer.Option("--c")] = _Colour.red,
             flag: Annotated[bool, typer.Option("--flag")] = False,
             where: Annotated[Optional[Path], typer.Option("--where", help="A folder to write into.")] = None) -> None:
    """A command's declaration, as typer reads it."""


def test_allowed_text_from_the_declaration():
    assert allowed_text(_command, "n") == "an integer >= 3"
    assert allowed_text(_command, "x") == "a number from 0 to 1"
    assert allowed_text(_command, "c") == "red, blue"
    assert allowed_text(_command, "flag") == "no value (a switch)"
    assert allowed_text(_command, "where") == "a folder to write into"


def test_raw_value_takes_the_last_occurrence():
    names = ["--jobs", "-j"]
    assert raw_value(["run", "f", "--jobs", "1", "-j", "z"], names) == "z"
    assert raw_value(["run", "f", "--jobs=q"], names) == "q"
    assert raw_value(["run", "f", "--jobs"], names) is None
    assert raw_value(["run", "f", "--", "--jobs", "3"], names) is None


@pytest.mark.parametrize("args", [("run", "--help"), ("validate", "configs/springs.yaml"), ("--version",)])
def test_closed_stdout_pipe_ends_quietly(args):
    """The reader of stdout is gone before the command writes (``vdop-doe ... | head`` once head
    has its lines): no message, the shell's 141 -- for rich's help, a command's own output and
    an eager option's."""
    env = {**os.environ, "VDOP_DOE_ZYGOTE": "0"}
    proc = subprocess.Popen([sys.executable, "-m", "pipeline.cli", *args], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()                 # before the interpreter has even imported the CLI
    err = proc.stderr.read()
    assert proc.wait(timeout=60) == EXIT_BROKEN_PIPE, err
    assert err == b""


def test_max_drop_without_drop_failed_is_refused(tmp_path):
    """--max-drop is a share of the runs --drop-failed would drop: given alone it was silently
    ignored (the analysis then refused the failed runs or used them all)."""
    done = _invoke("analyze", str(tmp_path), "--max-drop", "0.2")
    assert done.exit_code == 2, done.output
    assert done.stderr.strip().splitlines() == ["error: --max-drop 0.2: allowed only with --drop-failed"]
