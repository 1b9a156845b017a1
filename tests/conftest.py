"""Fixtures of the DOE pipeline tests: small study files in a temporary folder, the CLI as a
subprocess, and the reference pump.  Helpers are reached through the ``doe`` fixture (nothing is
imported from here by name).
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
CONFIGS = REPO / "configs"
PRECOMPILE_FROM = 100   # a session of at least this many tests fills a cold numba cache first


def pytest_configure(config):
    """Say so before a long silent start: the test processes (pytest-xdist's workers) fill a
    cold cache first (:func:`pytest_collection_finish`)."""
    if hasattr(config, "workerinput") or os.environ.get("VDOP_DOE_PRECOMPILE") == "0":
        return
    from model import precompile

    if not precompile.cached():
        reporter = config.pluginmanager.get_plugin("terminalreporter")
        (reporter.write_line if reporter is not None else print)(
            f"numba's cache is cold: a session of {PRECOMPILE_FROM} or more tests compiles the fast solver "
            "first (python -m model.precompile, a few minutes)")


def pytest_collection_finish(session):
    """On a cold numba cache (a fresh clone, CI, edited kernels) compile the fast solver's entry
    points in one process before the tests (``python -m model.precompile``), so that the test
    processes only load them: two processes writing entries of one function into numba's cache
    at once can leave its index pointing at the wrong machine code (model/precompile.py).
    A few tests (``pytest -k ...``) are left to compile what they use.  The test processes take
    a lock for it, in the cache folder itself (one lock per cache, not one per machine): one
    compiles, the others wait and find the cache filled.
    VDOP_DOE_PRECOMPILE=0 skips it."""
    if len(session.items) < PRECOMPILE_FROM or os.environ.get("VDOP_DOE_PRECOMPILE") == "0":
        return
    import fcntl
    import tempfile

    from model import precompile

    cache = Path(os.environ.get("NUMBA_CACHE_DIR") or tempfile.gettempdir())
    cache.mkdir(parents=True, exist_ok=True)
    with open(cache / "vdop-doe-precompile.lock", "a+") as lock:
        fcntl.flock(lock.fileno(), fcntl.LOCK_EX)
        try:
            if not precompile.cached():
                precompile.precompile()
        finally:
            fcntl.flock(lock.fileno(), fcntl.LOCK_UN)


class DoeHelpers:
    """Small studies and CLI helpers bound to one test's tmp_path."""

    repo = REPO
    configs = CONFIGS
    pump_file = CONFIGS / "pumps" / "reference.yaml"
    # a short ramp through the regulation onset (~1870 rpm on the reference pump): ~0.1 s per run
    short_ramp = {"kind": "ramp", "start_rpm": 1000, "end_rpm": 3000, "duration_s": 10}
    # four speed steps: ~0.3 s per run, slow enough to stop a study between runs
    steps = {"kind": "steps", "times_s": [0, 1, 2, 3], "speeds_rpm": [1500, 2500, 1500, 2500], "duration_s": 4}
    # the only columns of runs.parquet that differ between identical runs
    timing_columns = ("wall_time_s",)

    def __init__(self, tmp_path: Path):
        self.tmp_path = tmp_path

    def study_dict(self, **overrides: Any) -> dict[str, Any]:
        """A valid one-at-a-time study on the reference pump (3 runs), with top-level overrides."""
        data = {
            "name": "small",
            "pump": str(self.pump_file),
            "scenario": {"profile": dict(self.short_ramp), "output_rate_hz": 10},
            "factors": {"spool.spring_rate": {"scale": [0.75, 1, 1.25]}},
            "design": "one_at_a_time",
            "seed": 1,
            "jobs": 1,
        }
        data.update(overrides)
        return data

    def write_study(self, filename: str = "study.yaml", text: str | None = None, **overrides: Any) -> Path:
        path = self.tmp_path / filename
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text if text is not None else yaml.safe_dump(self.study_dict(**overrides), sort_keys=False))
        return path

    @staticmethod
    def cli_env() -> dict[str, str]:
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        env.pop("DISPLAY", None)
        env.pop("WAYLAND_DISPLAY", None)
        return env

    def cli(self, *args: str, rc: int | None = None, cwd: Path | None = None,
            timeout: float = 120) -> subprocess.CompletedProcess:
        """``vdop-doe ARGS`` in a fresh interpreter, in tmp_path unless told."""
        done = subprocess.run([sys.executable, "-m", "pipeline.cli", *map(str, args)], cwd=cwd or self.tmp_path,
                              capture_output=True, text=True, timeout=timeout, env=self.cli_env())
        if rc is not None:
            assert done.returncode == rc, done.stdout + done.stderr
        return done

    def invoke(self, *args: str, rc: int | None = None):
        """``vdop-doe ARGS`` in this process (typer's CliRunner); returns the click Result."""
        from typer.testing import CliRunner

        from pipeline.cli import app

        result = CliRunner().invoke(app, [str(a) for a in args])
        if rc is not None:
            assert result.exit_code == rc, result.output
        return result

    def popen(self, *args: str, cwd: Path | None = None, new_session: bool = False) -> subprocess.Popen:
        """Start ``vdop-doe ARGS``; ``new_session`` gives it its own process group (for Ctrl-C)."""
        return subprocess.Popen([sys.executable, "-m", "pipeline.cli", *map(str, args)], cwd=cwd or self.tmp_path,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=self.cli_env(),
                                start_new_session=new_session)

    def comparable(self, table: pd.DataFrame) -> pd.DataFrame:
        """runs.parquet without its timing columns."""
        return table.drop(columns=[c for c in self.timing_columns if c in table.columns])

    @staticmethod
    def stored_runs(folder: Path) -> set[str]:
        """The run ids stored in a study folder's batch files so far (safe while a study writes)."""
        from pipeline import store

        return set(store.read_index(store.StudyLayout(Path(folder)))) if (Path(folder) / "timeseries").is_dir() else set()

    @staticmethod
    def timeseries(folder: Path) -> pd.DataFrame:
        """The stored time series of a study folder, in a fixed order."""
        frame = pd.read_parquet(Path(folder) / "timeseries")
        return frame.sort_values(["run_id", "time_s"], kind="stable").reset_index(drop=True)


@pytest.fixture
def doe(tmp_path) -> DoeHelpers:
    return DoeHelpers(tmp_path)


@pytest.fixture(scope="session")
def doe_in():
    """doe_in(folder) -> DoeHelpers bound to folder (for module-scoped fixtures)."""
    return DoeHelpers


# ----------------------------------------------------------------------------- recording fixtures
@pytest.fixture
def strict_rerun():
    """Rerun's strict mode for one test: a mis-sized or mistyped column raises instead of logging a
    warning (modules of recording tests use it for every test: ``pytestmark``)."""
    import rerun as rr

    previous = rr.strict_mode()
    rr.set_strict_mode(True)
    yield
    rr.set_strict_mode(previous)


# ----------------------------------------------------------------------------- model fixtures
@pytest.fixture(scope="session")
def reference_path() -> Path:
    return CONFIGS / "pumps" / "reference.yaml"


@pytest.fixture(scope="session")
def reference_pump(reference_path):
    from model.params import load_pump

    return load_pump(reference_path)


@pytest.fixture(scope="session")
def reference_system(reference_pump):
    from model.system import PumpSystem

    return PumpSystem(reference_pump)


@pytest.fixture(scope="session")
def pinned_pump():
    """The reference set of model 1.1.0 (tests/data/fixture_pump.yaml) with the default window law.

    For tests of mechanisms that need that set's behaviour, which the calibrated shipped set does
    not have: the spool cracks at ~1800 rpm (inside speed jumps 1500 <-> 2500 rpm), the preload is
    ~3.0 bar, and the eq-2.14 damping gives a 200-250 Hz limit cycle hitting both stops.
    """
    from model.params import load_pump, with_overrides

    return with_overrides(load_pump(REPO / "tests" / "data" / "fixture_pump.yaml"), {"valve.flow_law": "combined"})


@pytest.fixture(scope="session")
def pinned_system(pinned_pump):
    from model.system import PumpSystem

    return PumpSystem(pinned_pump)
