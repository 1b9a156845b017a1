"""What a running study shows: plain lines off a terminal, one updating bar on one, an ETA that
says "estimating" until the workers are warm, the cold-cache line before the compile's wait, and
a calibration's evaluations and best cost."""
from __future__ import annotations

import io
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline import progress
from pipeline.progress import COMPILE_NOTE, MIN_WARM_RUNS, FitProgress, Progress, compile_note
from pipeline.worker import RunOutcome

ROOT = Path(__file__).resolve().parents[2]
ANSI = re.compile(r"\x1b\[")


class Clock:
    def __init__(self, t: float = 0.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


def ok(i: int) -> RunOutcome:
    return RunOutcome(f"r{i}", f"r{i}", "ok", "ok")


def test_plain_lines_off_a_terminal_at_most_every_every_s():
    stream, clock = io.StringIO(), Clock()
    meter = Progress("s", total=10, already=0, stream=stream, every_s=2.0, workers=1, clock=clock)
    for i in range(10):
        clock.t = 0.5 * (i + 1)              # a result every 0.5 s: 0.5 .. 5.0
        meter.update(ok(i))
    meter.close()
    text = stream.getvalue()
    assert "\r" not in text and not ANSI.search(text)
    lines = text.splitlines()
    # the first result (t 0.5), then one at least 2 s after the last shown (2.5, 4.5), and the last
    assert [line.split(",")[0] for line in lines] == ["s: 1/10 runs", "s: 5/10 runs", "s: 9/10 runs", "s: 10/10 runs"]
    assert lines[-1].endswith("5.0 s elapsed, ETA 0.0 s")


def test_eta_estimating_until_warm_runs_then_their_rate():
    """Two workers whose first runs take 40 s (their start), then a run a second: the ETA waits
    for MIN_WARM_RUNS results after the first of each worker, then is their rate."""
    clock = Clock()
    meter = Progress("s", total=20, already=0, stream=io.StringIO(), every_s=0.0, workers=2, clock=clock)
    times = [40.0, 40.0] + [40.0 + k for k in range(1, 19)]
    etas = []
    for i, t in enumerate(times[:2 + MIN_WARM_RUNS]):
        clock.t = t
        meter.update(ok(i))
        etas.append(meter.eta(t))
    assert etas[:-1] == [None] * (1 + MIN_WARM_RUNS)
    warm_elapsed = times[1 + MIN_WARM_RUNS] - times[1]          # since every worker had its first run
    left = 20 - (2 + MIN_WARM_RUNS)
    assert etas[-1] == pytest.approx(left * warm_elapsed / MIN_WARM_RUNS)
    assert meter.line(clock.t).endswith(f"ETA {left * warm_elapsed / MIN_WARM_RUNS:.1f} s")
    # before any result there is nothing to measure either
    assert "ETA estimating" in Progress("s", 20, 0, io.StringIO(), workers=2, clock=Clock()).line(40.0)


def test_eta_counts_runs_done_before_as_done():
    clock = Clock()
    meter = Progress("s", total=10, already=6, stream=io.StringIO(), every_s=0.0, workers=1, clock=clock)
    for i, t in enumerate([30.0, 31.0, 32.0, 33.0]):
        clock.t = t
        meter.update(ok(i))
    assert meter.eta(33.0) == 0.0 and meter.done == 10


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_one_updating_bar_on_a_terminal(monkeypatch):
    monkeypatch.setenv("TERM", "xterm-256color")
    monkeypatch.delenv("NO_COLOR", raising=False)
    stream, clock = _Terminal(), Clock()
    meter = Progress("s", total=4, already=0, stream=stream, every_s=2.0, workers=1, clock=clock)
    for i in range(3):
        clock.t = i + 1.0
        meter.update(ok(i))
    during = stream.getvalue()
    assert "\n" not in during and "\r" in during and "1/4" in during and "3/4" in during  # one line, rewritten
    meter.close()
    assert stream.getvalue().count("\n") == 1


class _ClosedPipe(io.StringIO):
    def write(self, text):
        raise BrokenPipeError(32, "Broken pipe")


def test_a_closed_progress_stream_does_not_stop_the_study():
    meter = Progress("s", total=3, already=0, stream=_ClosedPipe(), every_s=0.0)
    for i in range(3):
        meter.update(ok(i))          # nothing raised: the runs go on
    meter.note("still quiet")
    meter.close()


def test_compile_note_only_for_the_fast_solver():
    assert compile_note("reference") is None


def test_compile_note_on_a_cold_cache(tmp_path):
    """An empty NUMBA_CACHE_DIR has none of the compiled entry points: the note (nothing compiled
    here: the check only looks for the cache's index files)."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    code = "from pipeline.progress import compile_note; print(compile_note('fast'))"
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == COMPILE_NOTE
    assert not any(tmp_path.rglob("*.nbc"))


def test_a_fast_study_on_a_cold_cache_says_so_first(doe, monkeypatch):
    from pipeline.runner import run_study
    from pipeline.store import StudyLayout
    from pipeline.study import load_study

    monkeypatch.setattr(progress.precompile, "cached", lambda: False)     # as on a cold cache
    path = doe.write_study(solver="fast", factors={"spool.spring_rate": {"scale": [1.0]}})
    stream = io.StringIO()
    outcome = run_study(load_study(path), StudyLayout(doe.tmp_path / "results" / "small"), recordings=False,
                        progress=stream)
    lines = stream.getvalue().splitlines()
    assert outcome.executed == 1
    assert lines[0] == f"small: {COMPILE_NOTE}" and lines[-1].startswith("small: 1/1 runs, 0 failed")


def test_fit_progress_lines():
    stream, clock = io.StringIO(), Clock(10.0)
    meter = FitProgress("fit", stream, every_s=2.0, clock=clock)
    clock.t = 11.0
    meter.update(3, 6, 0.25)
    clock.t = 11.5
    meter.update(4, 8, 0.5)          # within 2 s: not shown; the best stays 0.25
    clock.t = 12.0
    meter.update(5, 10, 0.125, final=True)
    meter.close()
    assert stream.getvalue().splitlines() == [
        "fit: 3 evaluation(s), 6 run(s), best cost 0.25, 1.0 s elapsed",
        "fit: 5 evaluation(s), 10 run(s), best cost 0.125, 2.0 s elapsed",
    ]


def test_calibrate_shows_its_progress(doe):
    """A one-parameter fit on static equilibria (cheap): its last line says the evaluations and
    runs the result counts and the least cost of the points it evaluated."""
    import yaml

    from pipeline.calibrate import calibrate, load_calibration

    path = doe.tmp_path / "fit.yaml"
    path.write_text(yaml.safe_dump({
        "name": "fit", "pump": str(doe.pump_file), "solver": "fast", "jobs": 1, "seed": 0,
        "scenarios": {"static": {"profile": {"kind": "steady", "speeds_rpm": [3000]}}},
        "parameters": {"spool.precompression": {"bounds": [5e-4, 2e-3], "scale": "log"}},
        "targets": [{"scenario": "static", "series": "gallery_pressure_pa", "at_rpm": 3000, "value": 3.2,
                     "unit": "bar"}],
        "fit": {"starts": 0, "max_evaluations": 4}}, sort_keys=False))
    stream = io.StringIO()
    result = calibrate(load_calibration(path), doe.tmp_path / "results" / "fit", progress=stream)
    last = stream.getvalue().splitlines()[-1]
    match = re.fullmatch(r"fit: (\d+) evaluation\(s\), (\d+) run\(s\), best cost (\S+), [\d.]+ s elapsed", last)
    assert match, stream.getvalue()
    assert (int(match[1]), int(match[2])) == (result.evaluations, result.runs_executed)
    assert float(match[3]) <= result.starts["cost"].min() * (1 + 1e-3)      # every start's end was evaluated
