"""Engine speed scenarios (docs/model.md, "Scenarios"): ramp, steps, table and steady.

Every time profile is piecewise linear in time: ``times_s``/``speeds_rpm`` knots with linear
interpolation (a step is two knots at the same time).  The solver restarts at every knot, so the
kinks and jumps never sit inside an integration step.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
import pandas as pd

from .params import did_you_mean

__all__ = ["SpeedProfile", "SteadySpeeds", "ProfileError", "ramp", "steps", "table", "steady",
           "load_table", "PROFILES", "profile_from_dict"]


TEMPERATURE_RANGE_C = (-40.0, 200.0)   # as oil.temperature_c (model/params.py)


class ProfileError(ValueError):
    """A scenario is malformed; the message names the key and what is allowed."""


@dataclass(frozen=True)
class SpeedProfile:
    """Piecewise-linear engine speed n(t) [rpm] over [0, duration_s].

    ``temperatures_c``: the oil temperature [degC] at the same knots (a table's
    ``oil_temperature_c`` column), piecewise linear like the speed; None: the pump's own.
    """

    kind: str
    times_s: np.ndarray
    speeds_rpm: np.ndarray
    step_times_s: tuple[float, ...] = ()
    description: str = ""
    temperatures_c: np.ndarray | None = None

    def __post_init__(self):
        t, n = np.asarray(self.times_s, dtype=float), np.asarray(self.speeds_rpm, dtype=float)
        if t.ndim != 1 or t.shape != n.shape or len(t) < 2:
            raise ProfileError(f"{self.kind}: need >= 2 (time, speed) points of equal length")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(n))):
            raise ProfileError(f"{self.kind}: times and speeds must be finite numbers")
        if np.any(np.diff(t) < 0):
            raise ProfileError(f"{self.kind}: times must not decrease")
        if t[0] != 0.0:
            raise ProfileError(f"{self.kind}: the profile must start at time 0 s (got {t[0]:g} s)")
        if np.any(n < 0):
            raise ProfileError(f"{self.kind}: speeds must be >= 0 rpm (got {n.min():g})")
        object.__setattr__(self, "times_s", t)
        object.__setattr__(self, "speeds_rpm", n)
        if self.temperatures_c is not None:
            temp = np.asarray(self.temperatures_c, dtype=float)
            if temp.shape != t.shape:
                raise ProfileError(f"{self.kind}: need one oil temperature per (time, speed) point")
            if not (np.all(np.isfinite(temp)) and np.all(temp >= TEMPERATURE_RANGE_C[0])
                    and np.all(temp <= TEMPERATURE_RANGE_C[1])):
                raise ProfileError(f"{self.kind}: oil temperatures must be finite and within "
                                   f"{TEMPERATURE_RANGE_C[0]:g} .. {TEMPERATURE_RANGE_C[1]:g} degC")
            object.__setattr__(self, "temperatures_c", temp)

    @property
    def duration_s(self) -> float:
        return float(self.times_s[-1])

    def speed(self, t):
        """n(t) [rpm]; right-continuous at a step."""
        t = np.asarray(t, dtype=float)
        idx = np.searchsorted(self.times_s, t, side="right") - 1
        idx = np.clip(idx, 0, len(self.times_s) - 2)
        t0, t1 = self.times_s[idx], self.times_s[idx + 1]
        n0, n1 = self.speeds_rpm[idx], self.speeds_rpm[idx + 1]
        span = t1 - t0
        frac = np.divide(t - t0, span, out=np.ones_like(t * 1.0), where=span > 0)
        return n0 + np.clip(frac, 0.0, 1.0) * (n1 - n0)

    def temperature(self, t):
        """T(t) [degC] of the oil, piecewise linear through the knots like :meth:`speed`."""
        if self.temperatures_c is None:
            raise ValueError("this profile has no oil temperature")
        return SpeedProfile(self.kind, self.times_s, self.temperatures_c).speed(t)

    def segments(self):
        """(t_start, t_end, n_start, n_end) of each piece of positive length."""
        t, n = self.times_s, self.speeds_rpm
        for i in range(len(t) - 1):
            if t[i + 1] > t[i]:
                yield float(t[i]), float(t[i + 1]), float(n[i]), float(n[i + 1])


@dataclass(frozen=True)
class SteadySpeeds:
    """A list of speeds solved as static equilibria (no time)."""

    speeds_rpm: tuple[float, ...]
    kind: str = "steady"
    description: str = ""


def ramp(start_rpm: float, end_rpm: float, duration_s: float, hold_s: float = 0.0) -> SpeedProfile:
    """Linear ramp start -> end over duration_s, optionally held at the end speed for hold_s."""
    if duration_s <= 0:
        raise ProfileError(f"ramp.duration_s: got {duration_s:g}; allowed: > 0 s")
    times, speeds = [0.0, duration_s], [start_rpm, end_rpm]
    if hold_s > 0:
        times.append(duration_s + hold_s)
        speeds.append(end_rpm)
    return SpeedProfile("ramp", np.array(times), np.array(speeds),
                        description=f"ramp {start_rpm:g} -> {end_rpm:g} rpm in {duration_s:g} s")


def steps(times_s, speeds_rpm, duration_s: float, transition_s: float = 0.0) -> SpeedProfile:
    """Speed held at speeds_rpm[i] from times_s[i] (times_s[0] = 0) until the next step.

    ``transition_s`` > 0 replaces each jump by a linear change over that time.
    """
    times, speeds = list(map(float, times_s)), list(map(float, speeds_rpm))
    if len(times) != len(speeds) or not times:
        raise ProfileError("steps: times_s and speeds_rpm need the same, non-zero length")
    if times[0] != 0.0 or any(b <= a for a, b in zip(times, times[1:])):
        raise ProfileError("steps.times_s: must start at 0 and increase strictly")
    if duration_s <= times[-1]:
        raise ProfileError(f"steps.duration_s: got {duration_s:g}; allowed: > last step time {times[-1]:g} s")
    kt, kn = [0.0], [speeds[0]]
    for t, n in zip(times[1:], speeds[1:]):
        kt += [t, t + transition_s]
        kn += [kn[-1], n]
    kt.append(duration_s)
    kn.append(speeds[-1])
    return SpeedProfile("steps", np.array(kt), np.array(kn), step_times_s=tuple(times[1:]),
                        description=f"{len(times)} speed levels over {duration_s:g} s")


def table(times_s, speeds_rpm, description: str = "", temperatures_c=None) -> SpeedProfile:
    """Piecewise-linear profile through measured or reconstructed (time, speed[, oil temperature]) points."""
    return SpeedProfile("table", np.asarray(times_s, dtype=float), np.asarray(speeds_rpm, dtype=float),
                        description=description,
                        temperatures_c=None if temperatures_c is None else np.asarray(temperatures_c, dtype=float))


def load_table(path: str | Path) -> SpeedProfile:
    """Read a CSV or Parquet file with columns time_s, engine_speed_rpm and optionally
    oil_temperature_c (``#`` lines are comments)."""
    path = Path(path)
    if not path.is_file():
        raise ProfileError(f"table.path: {path} does not exist")
    if path.suffix.lower() in (".parquet", ".pq"):
        frame = pd.read_parquet(path)
    elif path.suffix.lower() in (".csv", ".txt"):
        frame = pd.read_csv(path, comment="#")
    else:
        raise ProfileError(f"table.path: {path}: allowed file types: .csv, .parquet")
    missing = {"time_s", "engine_speed_rpm"} - set(frame.columns)
    if missing:
        raise ProfileError(f"table.path: {path} lacks column(s) {sorted(missing)}; "
                           f"has {list(frame.columns)}")
    try:
        temps = frame["oil_temperature_c"].to_numpy(float) if "oil_temperature_c" in frame.columns else None
        return table(frame["time_s"].to_numpy(float), frame["engine_speed_rpm"].to_numpy(float),
                     description=f"table {path.name}", temperatures_c=temps)
    except (ProfileError, ValueError) as err:
        raise ProfileError(f"table.path: {path}: {err}") from None


def steady(speeds_rpm) -> SteadySpeeds:
    speeds = tuple(float(s) for s in speeds_rpm)
    if not speeds or any(not math.isfinite(s) or s < 0 for s in speeds):   # NaN and inf pass a bare s < 0
        raise ProfileError(f"steady.speeds_rpm: got {list(speeds_rpm)!r:.80}; allowed: a non-empty list of "
                           "finite speeds >= 0 rpm")
    return SteadySpeeds(speeds, description=f"{len(speeds)} steady speeds")


def _table_from_dict(d: Mapping[str, Any], base_dir: Path | None = None) -> SpeedProfile:
    if "path" in d:
        if "temperatures_c" in d:
            raise ProfileError("profile.temperatures_c: given with a path; allowed: an oil_temperature_c column in "
                               "the file, or inline times_s, speeds_rpm and temperatures_c")
        p = Path(d["path"])
        return load_table(p if p.is_absolute() or base_dir is None else base_dir / p)
    return table(d["times_s"], d["speeds_rpm"], temperatures_c=d.get("temperatures_c"))


PROFILES: dict[str, tuple[Callable[..., Any], tuple[str, ...], tuple[str, ...]]] = {
    # kind: (builder, required keys, optional keys)
    "ramp": (lambda d, b: ramp(d["start_rpm"], d["end_rpm"], d["duration_s"], d.get("hold_s", 0.0)),
             ("start_rpm", "end_rpm", "duration_s"), ("hold_s",)),
    "steps": (lambda d, b: steps(d["times_s"], d["speeds_rpm"], d["duration_s"], d.get("transition_s", 0.0)),
              ("times_s", "speeds_rpm", "duration_s"), ("transition_s",)),
    "table": (_table_from_dict, (), ("path", "times_s", "speeds_rpm", "temperatures_c")),
    "steady": (lambda d, b: steady(d["speeds_rpm"]), ("speeds_rpm",), ()),
}


# the unit of each number of a profile mapping; a list key holds one number per point
_NUMBER_KEYS = {"start_rpm": "rpm", "end_rpm": "rpm", "duration_s": "s", "hold_s": "s", "transition_s": "s"}
_LIST_KEYS = {"times_s": "s", "speeds_rpm": "rpm", "temperatures_c": "degC"}


def _is_real(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def _check_numbers(d: Mapping[str, Any]) -> None:
    """A text (or true, null, a list) where a number belongs, refused by name before any arithmetic
    (else it surfaces as Python's own message, e.g. "Unknown format code 'g' for object of type
    'str'").  Finite values and ranges are the builders' checks."""
    for key, unit in _NUMBER_KEYS.items():
        if key in d and not _is_real(d[key]):
            raise ProfileError(f"profile.{key}: got {d[key]!r:.80}; allowed: a number [{unit}]")
    for key, unit in _LIST_KEYS.items():
        if key not in d or (key == "temperatures_c" and d[key] is None):
            continue
        values = d[key]
        if isinstance(values, (str, bytes, Mapping)) or not hasattr(values, "__iter__"):
            raise ProfileError(f"profile.{key}: got {values!r:.80}; allowed: a list of numbers [{unit}]")
        for i, v in enumerate(values):
            if not _is_real(v):
                raise ProfileError(f"profile.{key}[{i}]: got {v!r:.80}; allowed: a number [{unit}]")


def profile_from_dict(d: Mapping[str, Any], base_dir: Path | None = None):
    """Build a profile from ``{kind: ramp|steps|table|steady, ...}``; relative paths from base_dir."""
    if not isinstance(d, Mapping) or "kind" not in d:
        raise ProfileError(f"profile: need a mapping with 'kind' (one of {', '.join(PROFILES)})")
    kind = d["kind"]
    if kind not in PROFILES:
        raise ProfileError(f"profile.kind: got {kind!r}; allowed: {', '.join(PROFILES)}{did_you_mean(kind, PROFILES)}")
    builder, required, optional = PROFILES[kind]
    for key in d:
        if key != "kind" and key not in required + optional:
            raise ProfileError(f"profile.{key}: unknown key for kind {kind!r}; allowed: "
                               f"{', '.join(required + optional)}")
    for key in required:
        if key not in d:
            raise ProfileError(f"profile.{key}: missing for kind {kind!r}")
    if kind == "table" and "path" not in d and not {"times_s", "speeds_rpm"} <= set(d):
        raise ProfileError("profile: kind 'table' needs 'path' or both 'times_s' and 'speeds_rpm'")
    _check_numbers(d)
    try:
        return builder(d, base_dir)
    except (TypeError, ValueError) as err:
        if isinstance(err, ProfileError):
            raise
        raise ProfileError(f"profile ({kind}): {err}") from None
