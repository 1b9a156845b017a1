"""The one entry point the pipeline uses: ``simulate(pump, scenario) -> SimulationResult``."""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np
import pandas as pd

from . import metrics as _metrics
from .compiled.driver import integrate_fast
from .integration import SolverOptions, Trajectory
from .names import OUTPUT_UNITS, WARNINGS  # noqa: F401 (OUTPUT_UNITS re-exported)
from .params import Pump
from .profiles import SpeedProfile, SteadySpeeds
from .scenario import DEFAULT_OPTIONS, SOLVER_NAMES, Scenario, options_for  # noqa: F401 (re-exported)
from .solver import integrate
from .stability import modes_at, stability_metrics
from .steady import characteristic, frame_states
from .stops import HIT_LOWER, RING, SPOOL, Event, Status
from .system import PumpSystem, output_frame

__all__ = ["Scenario", "SimulationResult", "simulate", "options_for", "SOLVERS", "OUTPUT_UNITS", "WARNINGS",
           "warning_codes"]

# the combined window law stays below the Bernoulli limit analytically; its ratio may round to 1
_BERNOULLI_SLACK = 1e-9


# name (model.scenario.SOLVER_NAMES, in that order) -> integrate(system, profile, output_rate_hz, options) -> Trajectory
SOLVERS: dict[str, Callable[..., Trajectory]] = dict(zip(SOLVER_NAMES, (integrate, integrate_fast)))


@dataclass(frozen=True)
class SimulationResult:
    """One run's outcome, whatever the solver (a steady characteristic has no steps or events).

    ``status`` is the label of a :class:`model.stops.Status` ("ok", "failed", "timeout",
    "chattering"); ``events`` the solver's typed stop events, (time [s], :class:`model.stops.Event`).
    """

    success: bool
    status: str
    message: str
    timeseries: pd.DataFrame
    metrics: dict
    steps: int = 0
    nfev: int = 0
    wall_time_s: float = 0.0
    events: tuple = ()
    warnings: tuple[str, ...] = ()     # codes of WARNINGS, in that order


GRAZE_S = 1e-3  # a body that returns to its stop within this time only grazed it


def _event_speed(trajectory: Trajectory, profile: SpeedProfile, events: tuple[Event, ...]) -> float:
    """Speed at the first of ``events`` that is not a graze.

    A part that leaves its stop and is back on it within GRAZE_S (a force touching zero at a
    speed maximum, say) has not opened; counting it would make the metric depend on whether a
    solver resolves a nanosecond excursion.
    """
    log = trajectory.events
    for i, (t, event) in enumerate(log):
        if event not in events:
            continue
        back = next((t2 for t2, e2 in log[i + 1:] if e2.body == event.body and e2.is_hit), None)
        if back is None or back - t > GRAZE_S:
            return float(profile.speed(t))
    return np.nan


def _free_at_start(trajectory: Trajectory, body: int) -> bool:
    """Whether ``body`` starts off its lower stop: its force at t = 0 points away from the stop.

    Both solvers log the body's HIT_LOWER event at t = 0 when they hold it there; a body they do
    not hold opens at the first instant, below the profile's first speed.
    """
    held = Event.of(body, HIT_LOWER)
    return not any(t == 0.0 and event == held for t, event in trajectory.events)


def simulate(pump: Pump, scenario: Scenario, *, solver: str = "reference", options: SolverOptions | None = None,
             wall_time_limit_s: float | None = None, measured: pd.DataFrame | None = None,
             system: PumpSystem | None = None) -> SimulationResult:
    """Simulate one pump on one scenario; numerical failure is a result, not an exception.

    Parameters
    ----------
    pump : Pump
        The parameter set (:func:`model.params.load_pump`, :func:`~model.params.with_overrides`), SI.
    scenario : Scenario
        Speed profile or steady speeds, output rate [Hz], optional oil temperature [degC].
    solver : {"reference", "fast"}, default "reference"
        ``reference``: scipy's solve_ivp (Radau); ``fast``: the numba-compiled Radau IIA(5).
        Steady speeds are solved as static equilibria by either.
    options : SolverOptions or None
        Tolerances (``rtol``; ``atol_pu`` per unit of each body's stroke), ``max_step_s`` [s],
        event limits; None: the chosen solver's own defaults (:func:`options_for`).
    wall_time_limit_s : float or None
        Wall-time limit of the run [s]; past it the result has status ``timeout``.
    measured : pandas.DataFrame or None
        A measured trace, ``time_s`` [s] and ``gallery_pressure_pa`` [Pa]: the metrics
        ``rmse_pa`` and ``max_error_pa`` [Pa] compare the gallery pressure with it.
    system : PumpSystem or None
        A :class:`model.system.PumpSystem` of this pump to reuse (its displacement table);
        None builds one.

    Returns
    -------
    SimulationResult
        ``success``, ``status`` ("ok", "failed", "timeout", "chattering"), ``message``,
        ``timeseries`` (one row per output time, the columns of :data:`OUTPUT_UNITS`, SI and pu:
        docs/outputs.md), ``metrics`` (docs/outputs.md, "Metrics"), the solver's ``steps`` and
        ``nfev``, ``wall_time_s`` [s], the stop ``events`` and the ``warnings`` codes
        (:data:`WARNINGS`: outside the model's validity, the run kept).

    Raises
    ------
    ValueError
        An unknown solver, or a scenario with oil temperatures for a pump of fixed oil properties.
    """
    wall0 = time.perf_counter()
    pump = scenario.pump_for(pump)
    varies = scenario.temperature_varies
    if varies and not pump.oil.follows_temperature:
        raise ValueError("a profile with oil temperatures needs a pump whose oil is given by temperature "
                         "(oil.temperature_c and oil.density_15c)")
    if system is None or system.pump is not pump or system.temperature_varies != varies:
        system = PumpSystem(pump, temperature_varies=varies)
    if isinstance(scenario.profile, SteadySpeeds):
        frame = characteristic(system, scenario.profile.speeds_rpm)
        out = _steady_metrics(frame, system)
        # the loop linearised about each equilibrium (docs/model.md, "Linear stability")
        out.update(stability_metrics([modes_at(system, n, y) for n, y in
                                      zip(frame["engine_speed_rpm"].to_numpy(), frame_states(frame, system))]))
        out["wall_time_s"] = time.perf_counter() - wall0
        speeds = scenario.profile.speeds_rpm
        message = ("ok" + _start_note(out, float(np.min(speeds)), "the valve is open", "the ring regulates",
                                      "the lowest speed given") + _range_note(pump, float(np.max(speeds)))
                   + _window_note(pump, out))
        return SimulationResult(True, "ok", message, frame, out, wall_time_s=out["wall_time_s"],
                                warnings=warning_codes(pump, float(np.max(speeds)), out))
    if solver not in SOLVERS:
        raise ValueError(f"solver: got {solver!r}; allowed: {', '.join(SOLVERS)}")
    options = options or DEFAULT_OPTIONS[solver]()
    if wall_time_limit_s is not None:
        options = SolverOptions(**{**options.__dict__, "wall_time_limit_s": wall_time_limit_s})
    profile = scenario.profile
    traj = SOLVERS[solver](system, profile, scenario.output_rate_hz, options)
    op = traj.grid_operating_point   # the fast solver's, with the speeds; else output_frame computes them
    frame = output_frame(system, traj.time_s, profile.speed(traj.time_s) if op is None else None, traj.states, op,
                         profile.temperature(traj.time_s) if varies and op is None else None)
    status = Status(traj.status).label
    if not traj.success:
        out = _metrics.nan_metrics()
    else:
        steps = _samples(system, traj, profile)
        out = _metrics.run_metrics(
            frame, steps, pressure_base_pa=pump.per_unit.pressure,
            max_displacement_m3=float(system.displacement(pump.geometry.max_eccentricity)),
            speed_ratio=pump.geometry.speed_ratio, step_times_s=profile.step_times_s, measured=measured)
        crack = Event.SPOOL_CRACKS_OPEN if pump.spool.overlap > 0 else Event.SPOOL_LEAVES_LOWER_STOP
        out["cracking_speed_rpm"] = _event_speed(traj, profile, (crack,))
        out["onset_speed_rpm"] = _event_speed(traj, profile, (Event.RING_LEAVES_LOWER_STOP,))
        # a profile that starts above the cracking (onset) speed: the first opening lies below the
        # profile's first speed -- a flag and a message, not NaN alone.  The speed stays that of the
        # first opening the run does show (after the part came back to its stop), NaN if none.
        out["open_from_start"] = _free_at_start(traj, SPOOL)
        out["regulating_from_start"] = _free_at_start(traj, RING)
    message = (traj.message + _start_note(out, float(profile.speed(0.0)), "the valve is open", "the ring regulates")
               + _range_note(pump, float(np.max(profile.speeds_rpm))) + _window_note(pump, out))
    wall = time.perf_counter() - wall0
    out.update(solver_steps=traj.nsteps, solver_nfev=traj.nfev, wall_time_s=wall)
    return SimulationResult(traj.success, status, message, frame, out, steps=traj.nsteps, nfev=traj.nfev,
                            wall_time_s=wall, events=tuple(traj.events),
                            warnings=warning_codes(pump, float(np.max(profile.speeds_rpm)), out))


def warning_codes(pump: Pump, top_speed_rpm: float, metrics: Mapping[str, Any]) -> tuple[str, ...]:
    """The codes of :data:`WARNINGS` that apply to a run reaching engine speed ``top_speed_rpm``
    with ``metrics`` (NaN metrics of a failed run raise none)."""
    codes = []
    if top_speed_rpm * pump.geometry.speed_ratio > pump.geometry.max_speed_rpm:
        codes.append("speed_above_max")
    ratio = metrics.get("max_window_bernoulli_ratio")
    if ratio is not None and np.isfinite(ratio) and ratio > 1.0 + _BERNOULLI_SLACK:
        codes.append("window_law_bound")
    return tuple(codes)


def _range_note(pump: Pump, top_speed_rpm: float) -> str:
    """'; ... above geometry.max_speed_rpm ...' when the profile leaves the model's speed range, else ''."""
    top = top_speed_rpm * pump.geometry.speed_ratio
    if top <= pump.geometry.max_speed_rpm:
        return ""
    return (f"; the pump reaches {top:g} rpm, above geometry.max_speed_rpm = {pump.geometry.max_speed_rpm:g} rpm "
            "(inlet filling): the results there are not valid")


def _window_note(pump: Pump, metrics: Mapping[str, Any]) -> str:
    """'; the valve window velocity reaches ...' when the window law leaves its validity, else ''."""
    ratio = metrics.get("max_window_bernoulli_ratio")
    if ratio is None or not np.isfinite(ratio) or ratio <= 1.0 + _BERNOULLI_SLACK:
        return ""
    return (f"; the valve window velocity reaches {ratio:.3g} x its Bernoulli limit (valve.flow_law "
            f"{pump.valve.flow_law}): the window law is not valid there")


def _start_note(metrics: dict, first_speed_rpm: float, valve_text: str, ring_text: str,
                first: str = "the first speed") -> str:
    """'; the valve is open from the start (...)' for the flags that are set, else ''."""
    notes = [f"{text} from the start (it {what} below {first_speed_rpm:g} rpm, {first})"
             for flag, text, what in (("open_from_start", valve_text, "cracks"),
                                      ("regulating_from_start", ring_text, "sets in"))
             if metrics.get(flag)]
    return "".join(f"; {n}" for n in notes)


def _samples(system: PumpSystem, traj, profile) -> dict[str, np.ndarray]:
    """The columns of the densely sampled solution that the metrics read (model/metrics.py)."""
    t, y, op = traj.sample_time_s, traj.sample_states, traj.sample_operating_point
    if op is None:
        p2, pg = system.pressure_states(y)
        op = system.operating_point(profile.speed(t), y[:, 0], y[:, 2], p2,
                                    temperature_c=profile.temperature(t) if system.temperature_varies else None,
                                    gallery_pressure_pa=pg)
    pump = system.pump
    ratio = op.valve_window_bernoulli_ratio
    return {"time_s": t, "gallery_pressure_pa": op.gallery_pressure_pa, "ring_position_m": y[:, 2],
            "eccentricity_pu": op.eccentricity_m / pump.geometry.max_eccentricity,
            "valve_opening_pu": op.valve_opening_m / pump.valve.hole_diameter,
            "valve_window_bernoulli_ratio": ratio}


def _skipna(reduce, values) -> float:
    """A pandas-style reduction of an array (NaN skipped; NaN when nothing is left); the mean as
    pandas takes it, the sum with NaN as 0 over the count, so that it is the same float."""
    missing = np.isnan(values)
    count = int(len(values) - missing.sum())
    if count == 0:
        return np.nan
    if reduce is np.mean:
        return float(np.where(missing, 0.0, values).sum() / count)
    return float(reduce(values[~missing]))


def _steady_metrics(frame: pd.DataFrame, system: PumpSystem) -> dict:
    """KPIs of a characteristic curve (speeds in the order given; no dynamics, so no ripple)."""
    out = _metrics.nan_metrics()
    col = _metrics._columns(frame)   # arrays: a steady run reads ten columns, each dear through pandas
    n, pg = col["engine_speed_rpm"], col["gallery_pressure_pa"]
    reg = col["ring_position_m"] > 0
    opened = col["valve_opening_m"] > 0
    lowest = np.argmin(n)      # open (regulating) at the lowest speed given: the first speed is not known
    out.update(
        cracking_speed_rpm=float(n[opened].min()) if opened.any() and not opened[lowest] else np.nan,
        onset_speed_rpm=float(n[reg].min()) if reg.any() and not reg[lowest] else np.nan,
        open_from_start=bool(opened[lowest]), regulating_from_start=bool(reg[lowest]),
        regulated_pressure_pa=_skipna(np.mean, pg[reg]) if reg.any() else np.nan,
        max_gallery_pressure_pa=_skipna(np.max, pg),
        min_gallery_pressure_pa=_skipna(np.min, pg),
        min_eccentricity_pu=_skipna(np.min, col["eccentricity_pu"]),
        max_valve_opening_pu=_skipna(np.max, col["valve_opening_pu"]),
        max_window_bernoulli_ratio=_skipna(np.max, col["valve_window_bernoulli_ratio"]),
        volumetric_efficiency=_metrics.volumetric_efficiency(None, col["pump_flow_m3s"], col["leakage_flow_m3s"]),
        max_relief_flow_m3s=_skipna(np.max, col["relief_flow_m3s"]),
        solver_steps=0, solver_nfev=0,
    )
    return out
