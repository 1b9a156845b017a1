"""A warm process to fork the study's workers from, started before ``vdop-doe run`` imports anything.

A worker's start is the longest part of the time to a study's first result: pandas, pyarrow,
numba's first-use initialisation and the compiled solver take about as long as the
command's own imports and the study's expansion.  So ``vdop-doe run`` starts this zygote first
(:func:`start`, from the top of :mod:`pipeline.cli`, before numpy or pandas are imported): a
fresh interpreter, Python's *forkserver* (:mod:`multiprocessing.forkserver`), which imports
:mod:`pipeline.preload` -- the worker's modules, and a short run of the fast solver that loads
its compiled code -- on the second core while the command imports and expands the study on the
first.  The study's workers are then forked from it (:func:`context`), warm from their first
instant, so none of them loads anything, and two workers start as fast as one.

The zygote is started with one BLAS/OpenMP thread (:data:`pipeline.threads.ONE_THREAD_ENV`)
whatever this process's environment says, so its workers compute what a fresh worker computes,
and no thread runs in it when it forks; and with the zygote turned off in its environment, so
that nothing that runs in it or in its workers starts another.  It ends when the command ends
(the forkserver exits when the pipe to its parent closes).  ``VDOP_DOE_ZYGOTE=0`` in the environment turns it off (the
workers are then forked from the command's process, or started fresh: :mod:`pipeline.backends`).

A worker forked from the zygote does not run the command's main module again (a
forkserver child otherwise imports it as ``__mp_main__``: the CLI, typer, and its start-up code
with the command's arguments, which would start another zygote): its process objects leave the
main module out of their preparation data (:class:`_Process`).

This module imports nothing but the standard library (and :mod:`pipeline.processes`), and
:mod:`multiprocessing` only when it starts the zygote.
"""
from __future__ import annotations

import functools
import os
import sys
import threading
from typing import Any, Sequence

from . import processes
from .threads import ONE_THREAD_ENV

__all__ = ["ENV_SWITCH", "PRELOAD", "start", "start_now", "context", "wanted"]

ENV_SWITCH = "VDOP_DOE_ZYGOTE"      # "0": no zygote
PRELOAD = "pipeline.preload"        # what the zygote imports before it forks a worker
_started: list[Any] = []            # the forkserver context, once started by this process
_launching = threading.local()      # .zygote True while this thread launches a worker from the zygote
_MAIN_KEYS = ("init_main_from_name", "init_main_from_path")


def wanted(argv: Sequence[str]) -> bool:
    """Whether a command line ``argv`` (sys.argv) starts a study's workers here: ``vdop-doe run
    ...`` on Linux, not on another backend than loky (``--backend dask``: the cluster's workers),
    nor for its help (``--help``), the zygote not turned off."""
    if not (sys.platform.startswith("linux") and len(argv) > 1 and argv[1] == "run"
            and os.environ.get(ENV_SWITCH, "1") != "0"):
        return False
    args = list(argv[2:])
    for i, arg in enumerate(args):
        if arg == "--":
            break
        if arg in ("--help", "-h"):        # only the command's help: nothing runs
            return False
        backend = args[i + 1] if arg == "--backend" and i + 1 < len(args) else (
            arg.split("=", 1)[1] if arg.startswith("--backend=") else None)
        if backend is not None and backend != "loky":
            return False
    return True


def start(argv: Sequence[str] | None = None) -> bool:
    """Start the zygote now if ``argv`` (default sys.argv) runs a study (:func:`wanted`); returns
    whether it runs.  It preloads while the caller goes on; nothing here waits for it.  Calling
    it again does nothing; a failure to start it (no /dev/shm, say) leaves it off."""
    if _started:
        return True
    if not wanted(sys.argv if argv is None else argv):
        return False
    return start_now()


def start_now() -> bool:
    """Start the zygote, whatever the command line; returns whether it runs."""
    if _started:
        return True
    try:
        ctx = _context_class()()
        ctx.set_forkserver_preload([PRELOAD])
        _ensure_running()
    except Exception:   # noqa: BLE001 - the workers then start another way
        return False
    _started.append(ctx)
    return True


def _ensure_running() -> None:
    """Start the zygote if it does not run (multiprocessing's forkserver), in its own environment:
    one BLAS thread, and no zygote of its own, ever; which its workers inherit.  This process's
    environment is given back as it was."""
    from multiprocessing import forkserver

    own = {**ONE_THREAD_ENV, ENV_SWITCH: "0"}
    saved = {var: os.environ.get(var) for var in own}
    os.environ.update(own)
    try:
        forkserver.ensure_running()
    finally:
        for var, value in saved.items():
            if value is None:
                os.environ.pop(var, None)
            else:
                os.environ[var] = value


def context() -> Any | None:
    """The multiprocessing context that forks workers from the zygote, or None when this process
    has not started one or it has ended."""
    if not _started:
        return None
    from multiprocessing import forkserver

    pid = forkserver._forkserver._forkserver_pid     # not reaped here: multiprocessing does, when it starts another
    return _started[0] if pid is not None and processes.running(pid) else None


@functools.cache
def _context_class() -> type:
    """multiprocessing's forkserver context whose processes are :class:`_Process` (built on first
    use: multiprocessing is not imported before the zygote starts)."""
    from multiprocessing import context, popen_forkserver, spawn

    original = spawn.get_preparation_data

    def preparation_data(name):
        data = original(name)
        if getattr(_launching, "zygote", False):
            for key in _MAIN_KEYS:
                data.pop(key, None)
        return data

    spawn.get_preparation_data = preparation_data

    class _Popen(popen_forkserver.Popen):
        def _launch(self, process_obj):
            # multiprocessing starts a zygote that died again, with this process's environment:
            # start it first with its own (a no-op while it runs)
            _ensure_running()
            _launching.zygote = True
            try:
                super()._launch(process_obj)
            finally:
                _launching.zygote = False

    class _Process(context.ForkServerProcess):
        """A worker forked from the zygote, without the main module in its preparation data."""

        @staticmethod
        def _Popen(process_obj):
            return _Popen(process_obj)

    class _Context(context.ForkServerContext):
        Process = _Process

    _Process.__qualname__ = "_Process"    # pickled by reference: the zygote's child finds it (__getattr__)
    return _Context


def __getattr__(name: str) -> Any:
    if name == "_Process":
        return _context_class().Process
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
