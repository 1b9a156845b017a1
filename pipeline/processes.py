"""Whether a process runs, from outside it and without reaping it.

This module imports nothing but :mod:`os`: the zygote's module (:mod:`pipeline.zygote`) uses it
before numpy is loaded, and a worker uses it to watch the study's process.
"""
from __future__ import annotations

import os

__all__ = ["running"]


def running(pid: int) -> bool:
    """Whether process ``pid`` runs: its /proc entry, a zombie (exited, not reaped yet) counting
    as gone; where /proc cannot be read, whether a signal 0 reaches it."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            return fh.read().rsplit(b")", 1)[1].split()[0] not in (b"Z", b"X")
    except FileNotFoundError:
        return False
    except (OSError, IndexError):
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            pass
        return True
