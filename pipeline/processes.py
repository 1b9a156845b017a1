"""Whether a process runs, from outside it and without reaping it.

This module imports nothing but :mod:`os`: a worker uses it to watch the study's process.
"""
from __future__ import annotations

import os

__all__ = ["running", "started", "same"]


def running(pid: int) -> bool:
    """Whether process ``pid`` runs: its /proc entry, a zombie (exited, not reaped yet) counting
    as gone; where /proc cannot be read, whether a signal 0 reaches it."""
    fields = _stat(pid)
    if fields is not None:
        return _alive(fields)
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    return True


def _stat(pid: int) -> list[bytes] | None:
    """The fields of /proc/<pid>/stat after the command name (state first); [] where there is no
    such process; None where /proc cannot tell."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            return fh.read().rsplit(b")", 1)[1].split()
    except FileNotFoundError:
        return []
    except (OSError, IndexError):
        return None


def _alive(fields: list[bytes]) -> bool:
    return bool(fields) and fields[0] not in (b"Z", b"X")


def started(pid: int) -> int | None:
    """When process ``pid`` started (clock ticks since boot, /proc/<pid>/stat field 22): with its
    pid, it names one process, not a later one that got the pid again; None where unknown."""
    fields = _stat(pid)
    try:
        return int(fields[19]) if fields else None
    except (IndexError, ValueError):
        return None


def same(pid: int, since: int | None) -> bool:
    """Whether the process that had ``pid`` and started at ``since`` (:func:`started`) still runs
    (a zombie counting as gone); with ``since`` None, whether any process ``pid`` runs."""
    if since is None:
        return running(pid)
    fields = _stat(pid)
    return bool(fields) and _alive(fields) and len(fields) > 19 and fields[19] == b"%d" % since
