"""What a running study or calibration shows while it works: no silent stretches.

On a terminal one updating progress bar (:mod:`rich.progress`, which typer ships with); on
anything else (a log file, a pipe, CI) plain lines, one every few seconds and one at the end.
The ETA is "estimating" until the workers are warm: each worker's first run carries its start
(imports, numba's compiled code loaded or compiled), 10-100x a warm run, so the rate is
measured only from the results that come after the first one of each worker.  A fast-solver
study that would first compile the solver (numba's cache is cold) says so before the wait
(:func:`compile_note`).
"""
from __future__ import annotations

import atexit
import math
import time
from typing import TYPE_CHECKING, Any, Callable, TextIO

from model import precompile

if TYPE_CHECKING:
    from .worker import RunOutcome

__all__ = ["Progress", "FitProgress", "COMPILE_NOTE", "MIN_WARM_RUNS", "compile_note", "format_eta"]

COMPILE_NOTE = ("compiling the fast solver once, about a minute (numba's cache is cold; "
                "later runs and studies load it)")
MIN_WARM_RUNS = 3       # warm results the ETA is measured from, at least


def compile_note(solver: str) -> str | None:
    """:data:`COMPILE_NOTE` when runs of ``solver`` would compile the fast solver first (numba's
    cache lacks some of its entry points: :func:`model.precompile.cached`), else None."""
    if solver != "fast" or precompile.cached():
        return None
    return COMPILE_NOTE


def format_eta(seconds: float | None) -> str:
    """``estimating`` while unknown, else seconds (minutes above ten of them)."""
    if seconds is None or not math.isfinite(seconds):
        return "estimating"
    return f"{seconds:.1f} s" if seconds < 600 else f"{seconds / 60:.0f} min"


def _is_tty(stream: TextIO) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


class _Output:
    """Lines on ``stream``, or a rich progress bar there when it is a terminal; writes that fail
    because the reader has gone (``2>&1 | head``) stop the display, not the work."""

    def __init__(self, stream: TextIO, title: str, total: int | None):
        self.stream, self.tty, self.bar, self.task, self.closed = stream, _is_tty(stream), None, None, False
        self.title, self.total = title, total

    def line(self, text: str) -> None:
        if self.closed:
            return
        try:
            if self.bar is not None:
                self.bar.console.print(text, highlight=False, markup=False)
            else:
                self.stream.write(text + "\n")
                self.stream.flush()
        except (BrokenPipeError, ValueError):
            self.closed = True

    def show(self, completed: int, fields: dict[str, Any], text: str) -> None:
        """The bar at ``completed`` (a terminal), else the plain line ``text``."""
        if not self.tty:
            return self.line(text)
        if self.closed:
            return None
        try:
            if self.bar is None:
                self._start()
            self.bar.update(self.task, completed=completed, **fields)
            self.bar.refresh()
        except (BrokenPipeError, ValueError):
            self.closed = True
        return None

    def _start(self) -> None:
        # rich is imported only here, for a terminal: ~0.1 s that no log or pipe needs
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        columns = [TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                   TextColumn("{task.fields[status]}"), TimeElapsedColumn(), TextColumn("ETA {task.fields[eta]}")]
        if self.total is None:
            columns = [TextColumn("{task.description}"), TextColumn("{task.fields[status]}"), TimeElapsedColumn()]
        # no refresh thread (the workers may be forked while it runs) and the streams left alone
        self.bar = Progress(*columns, console=Console(file=self.stream), auto_refresh=False,
                            redirect_stdout=False, redirect_stderr=False)
        self.task = self.bar.add_task(self.title, total=self.total, status="", eta="estimating")
        self.bar.start()
        atexit.register(self.close)

    def close(self) -> None:
        if self.bar is not None and not self.closed:
            try:
                self.bar.refresh()
                self.bar.stop()
            except (BrokenPipeError, ValueError):
                pass
        self.closed = True


class Progress:
    """done/total, failures, elapsed and ETA of a study's runs on ``stream``.

    ``already`` runs are done before this invocation; ``workers`` run side by side (the first
    result of each is not warm); ``clock`` is :func:`time.perf_counter` (tests give another).
    Plain lines come at most every ``every_s`` seconds and at the last run; :meth:`close` ends
    the terminal's bar (call it whatever happens)."""

    def __init__(self, name: str, total: int, already: int, stream: TextIO, every_s: float = 2.0,
                 workers: int = 1, clock: Callable[[], float] = time.perf_counter):
        self.name, self.total, self.done, self.failed = name, total, already, 0
        self.every_s, self.clock = every_s, clock
        self.started = clock()
        self.new, self.last = 0, -math.inf
        self.cold = min(max(1, workers), max(1, total - already))    # results that include a worker's start
        self.warm_since: float | None = None
        self.out = _Output(stream, name, total)
        self.tty = self.out.tty

    def note(self, text: str) -> None:
        """A line of its own (above the bar on a terminal), e.g. :data:`COMPILE_NOTE`."""
        self.out.line(f"{self.name}: {text}")

    def update(self, outcome: RunOutcome) -> None:
        self.done, self.new = self.done + 1, self.new + 1
        self.failed += outcome.status != "ok"
        now = self.clock()
        if self.new == self.cold:
            self.warm_since = now           # every worker has had its first run
        if self.tty or now - self.last >= self.every_s or self.done == self.total:
            self.last = now
            self._show(now)

    def eta(self, now: float) -> float | None:
        """Seconds left at the rate of the warm runs (those after each worker's first), or None
        (estimating) until :data:`MIN_WARM_RUNS` of them are in."""
        warm = self.new - self.cold
        if self.done >= self.total:
            return 0.0
        if self.warm_since is None or warm < MIN_WARM_RUNS or now <= self.warm_since:
            return None
        return (now - self.warm_since) / warm * (self.total - self.done)

    def line(self, now: float) -> str:
        return (f"{self.name}: {self.done}/{self.total} runs, {self.failed} failed, "
                f"{now - self.started:.1f} s elapsed, ETA {format_eta(self.eta(now))}")

    def _show(self, now: float) -> None:
        self.out.show(self.done, {"status": f"{self.failed} failed", "eta": format_eta(self.eta(now))},
                      self.line(now))

    def close(self) -> None:
        self.out.close()


class FitProgress:
    """A calibration's progress: points evaluated, runs executed, the best cost so far, elapsed
    (the number of evaluations a fit takes is not known before it ends: no ETA)."""

    def __init__(self, name: str, stream: TextIO, every_s: float = 2.0, clock: Callable[[], float] = time.perf_counter):
        self.name, self.every_s, self.clock = name, every_s, clock
        self.started, self.last = clock(), -math.inf
        self.evaluations, self.runs, self.best = 0, 0, math.inf
        self.out = _Output(stream, name, None)
        self.tty = self.out.tty

    def note(self, text: str) -> None:
        self.out.line(f"{self.name}: {text}")

    def update(self, evaluations: int, runs: int, best_cost: float, final: bool = False) -> None:
        self.evaluations, self.runs, self.best = evaluations, runs, min(self.best, best_cost)
        now = self.clock()
        if self.tty or final or now - self.last >= self.every_s:
            self.last = now
            self.out.show(evaluations, {"status": self.status()}, self.line(now))

    def status(self) -> str:
        best = "none yet" if not math.isfinite(self.best) else f"{self.best:.4g}"
        return f"{self.evaluations} evaluation(s), {self.runs} run(s), best cost {best}"

    def line(self, now: float) -> str:
        return f"{self.name}: {self.status()}, {now - self.started:.1f} s elapsed"

    def close(self) -> None:
        self.out.close()
