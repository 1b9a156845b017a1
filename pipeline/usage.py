"""The command line's edges: one-line usage errors and a quiet end when stdout's reader is gone.

typer shows a bad option value (``--jobs abc``) as a boxed, multi-line panel and ends a closed
pipe (``vdop-doe run --help | head``) with exit 1, or "error: Broken pipe" from inside a command.
Here a usage error becomes the project's one line, ``error: --backend: got 'foo'; allowed:
loky, dask`` (exit 2), where what is allowed comes from the command's own declaration of the
option (its type, an Enum's values, typer's ``min``/``max``), and a closed pipe ends without a
word, with the shell's conventional 141 (128 + SIGPIPE).

Nothing here is imported by the workers; only the standard library and typer.
"""
from __future__ import annotations

import enum
import os
import select
import stat
import sys
import types
import typing
from pathlib import Path
from typing import Any, Callable, Sequence

import typer
import typer.models

__all__ = ["EXIT_BROKEN_PIPE", "usage_line", "allowed_text", "raw_value", "quiet_closed_pipes", "StdoutWatch"]

EXIT_BROKEN_PIPE = 128 + 13      # what a shell reports for a program ended by SIGPIPE


def usage_line(err: typer.TyperException, argv: Sequence[str], group: Any = None) -> str | None:
    """The one line for a usage error ``err`` raised while parsing ``argv`` (the command line
    without the program name) for the command group ``group``; None when typer has already shown
    what there is to show (the help of ``vdop-doe`` alone)."""
    message = " ".join(err.format_message().split())
    ctx = getattr(err, "ctx", None)
    if not argv or not message:
        return None
    where = ctx.command_path if ctx is not None else "vdop-doe"
    command = ctx.command if ctx is not None else None
    if command is None and group is not None:     # raised by the parser, before a context had it
        name = next((a for a in argv if not a.startswith("-")), None)
        command = getattr(group, "commands", {}).get(name)
        where = f"vdop-doe {name}" if command is not None else where
    param = getattr(err, "param", None)
    if isinstance(err, typer.BadParameter) and param is not None and command is not None:
        name = _display_name(param)
        allowed = allowed_text(command.callback, param.name)
        if param.param_type_name == "argument":     # the only argument error: it is missing
            return f"error: {where}: {name}: got nothing; allowed: {allowed}"
        raw = raw_value(argv, [*param.opts, *param.secondary_opts])
        got = "nothing" if raw is None else repr(raw)
        return f"error: {name}: got {got}; allowed: {allowed}"
    option = getattr(err, "option_name", None)
    if option is not None and command is not None:
        known = next((p for p in command.params if option in (*p.opts, *p.secondary_opts)), None)
        if known is None:       # no such option
            options = sorted({_display_name(p) for p in command.params if p.param_type_name == "option"})
            return f"error: {where}: option: got {option!r}; allowed: {', '.join(options)}"
        if getattr(known, "is_flag", False):
            raw = raw_value(argv, [option])
            return f"error: {option}: got {raw!r}; allowed: no value (a switch)"
        return f"error: {option}: got nothing; allowed: {allowed_text(command.callback, known.name)}"
    commands = getattr(command, "commands", None)
    if commands is not None and message.startswith("No such command"):
        wanted = next((a for a in argv if not a.startswith("-")), "")
        return f"error: {where}: command: got {wanted!r}; allowed: {', '.join(commands)}"
    return f"error: {where}: {message.rstrip('.')}; allowed: what {where} --help lists"


def _display_name(param: Any) -> str:
    """``--jobs`` for an option (its longest name), ``STUDY_FILE`` for an argument."""
    if param.param_type_name == "argument":
        return str(param.name).upper()
    return max(param.opts, key=len)


def allowed_text(callback: Callable[..., Any] | None, name: str | None) -> str:
    """What the parameter ``name`` of the command function ``callback`` accepts, in words, from
    its annotation: an Enum's values, "an integer >= 1", "a number", "a path", ..."""
    if callback is None or name is None:
        return "see --help"
    try:
        hint = typing.get_type_hints(callback, include_extras=True).get(name)
    except (NameError, TypeError):
        return "see --help"
    info = None
    if typing.get_origin(hint) is typing.Annotated:
        hint, *extras = typing.get_args(hint)
        info = next((e for e in extras if isinstance(e, typer.models.ParameterInfo)), None)
    hint = _unwrap(hint)
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        return ", ".join(str(member.value) for member in hint)
    words = {bool: "no value (a switch)", int: "an integer", float: "a number", str: "text",
             Path: "a path"}.get(hint, "see --help")
    if info is not None and hint in (int, float):
        low, high = getattr(info, "min", None), getattr(info, "max", None)
        if low is not None and high is not None:
            words += f" from {low} to {high}"
        elif low is not None:
            words += f" >= {low}"
        elif high is not None:
            words += f" <= {high}"
    if info is not None and hint in (str, Path) and info.help:      # what the text is, in the option's words
        words = info.help[0].lower() + info.help[1:].rstrip(".")
    return words


def _unwrap(hint: Any) -> Any:
    """int of Optional[int], str of list[str]."""
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    if typing.get_origin(hint) in (typing.Union, types.UnionType, list, tuple) and args:
        return _unwrap(args[0])
    return hint


def raw_value(argv: Sequence[str], names: Sequence[str]) -> str | None:
    """The text given to the option of ``names`` on the command line ``argv`` (its last
    occurrence: the one that counts): ``--jobs abc``, ``--jobs=abc``, ``-jabc``, ``-j abc``."""
    value = None
    for i, arg in enumerate(argv):
        if arg == "--":
            break
        for opt in names:
            if arg == opt:
                value = argv[i + 1] if i + 1 < len(argv) else None
            elif opt.startswith("--") and arg.startswith(opt + "="):
                value = arg[len(opt) + 1:]
            elif not opt.startswith("--") and arg.startswith(opt) and not arg.startswith("--") and len(arg) > len(opt):
                value = arg[len(opt):]
    return value


def _closed_pipe(fd: int) -> bool:
    """Whether ``fd`` is the writing end of a pipe whose reader has gone (poll says POLLERR)."""
    try:
        if not stat.S_ISFIFO(os.fstat(fd).st_mode):
            return False
        poller = select.poll()
        poller.register(fd, select.POLLOUT)
        return any(events & select.POLLERR for _, events in poller.poll(0))
    except (OSError, ValueError):
        return False


def quiet_closed_pipes() -> bool:
    """Point stdout and stderr, where their reader has gone, at the null device, so that nothing
    more written there (nor the interpreter's last flush) fails; returns whether either had gone."""
    closed = [(stream, fd) for stream, fd in ((sys.stdout, 1), (sys.stderr, 2)) if _closed_pipe(fd)]
    for stream, fd in closed:
        null = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(null, fd)
        finally:
            os.close(null)
        try:
            if stream is not None:
                stream.flush()          # what was buffered for the gone reader goes to the null device
        except (OSError, ValueError):
            pass
    return bool(closed)


class StdoutWatch:
    """What stdout is at the start of a command, to tell afterwards whether a writer ended the
    command because stdout's reader was gone: rich (typer's help and error panels) then points
    file descriptor 1 at the null device and exits 1, typer's own handler swaps ``sys.stdout``
    for a wrapper and exits 1."""

    def __init__(self) -> None:
        self.stream = sys.stdout
        self.fd_stat = _fd_stat(1)

    def pipe_closed(self) -> bool:
        now = _fd_stat(1)
        swapped = self.fd_stat is not None and now is not None and not os.path.samestat(self.fd_stat, now)
        return swapped or sys.stdout is not self.stream or _closed_pipe(1)


def _fd_stat(fd: int) -> os.stat_result | None:
    try:
        return os.fstat(fd)
    except OSError:
        return None
