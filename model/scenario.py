"""What a run is driven by and which solver runs it: :class:`Scenario`, the solver names and their
default options (:func:`options_for`).

Below :mod:`model.simulate` and light (neither numba nor scipy), so that a study's process can build
its scenarios, hash the options into run ids and write its manifest without loading the solvers;
:mod:`model.simulate` maps each name of :data:`SOLVER_NAMES` to its integrator.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Callable, Mapping

from .integration import FAST_OPTIONS, SolverOptions
from .params import Pump, with_overrides
from .profiles import SpeedProfile, SteadySpeeds

__all__ = ["Scenario", "options_for", "SOLVER_NAMES", "DEFAULT_OPTIONS"]

SOLVER_NAMES = ("reference", "fast")   # model.simulate.SOLVERS: name -> integrator
# name -> the options used when the caller gives none
DEFAULT_OPTIONS: dict[str, Callable[[], SolverOptions]] = {"reference": SolverOptions, "fast": lambda: FAST_OPTIONS}


def options_for(solver: str, given: Mapping[str, Any] | None = None) -> SolverOptions:
    """The options a run of ``solver`` integrates with: the solver's own defaults
    (:data:`DEFAULT_OPTIONS`) with the ``given`` ones (a study's ``solver_options``) over them.

    So ``{"rtol": 1e-3}`` for the fast solver keeps its ``atol_pu`` of 1e-6, sized with its
    ``rtol`` to the accuracy target, instead of taking the reference solver's 1e-9.
    """
    if solver not in DEFAULT_OPTIONS:
        raise ValueError(f"solver: got {solver!r}; allowed: {', '.join(DEFAULT_OPTIONS)}")
    base = DEFAULT_OPTIONS[solver]()
    given = dict(given or {})
    unknown = sorted(set(given) - set(base.__dict__))
    if unknown:
        raise ValueError(f"solver options: unknown {', '.join(unknown)}; allowed: {', '.join(base.__dict__)}")
    return replace(base, **given)


@dataclass(frozen=True)
class Scenario:
    """What a run is driven by: a speed profile (or steady speeds), the output rate, the oil temperature.

    Parameters
    ----------
    profile : SpeedProfile or SteadySpeeds
        Engine speed [rpm] against time [s] (:func:`model.profiles.ramp`, ``steps``, ``table``,
        ``load_table``), or the speeds [rpm] solved as static equilibria (:func:`model.profiles.steady`).
    output_rate_hz : float, default 10.0
        Output samples per second of the time series [Hz], > 0 (ignored by steady speeds).
    oil_temperature_c : float or None, default None
        A constant oil temperature [degC] for the run, in place of the pump's
        ``oil.temperature_c``; a profile with temperatures (a table's ``oil_temperature_c``
        column) makes it vary in time instead.  Either needs a pump whose oil is given by
        temperature.

    Raises
    ------
    ValueError
        ``output_rate_hz`` <= 0, or a constant temperature with a profile that has temperatures.
    """

    profile: SpeedProfile | SteadySpeeds
    output_rate_hz: float = 10.0
    oil_temperature_c: float | None = None

    def __post_init__(self):
        if not (self.output_rate_hz > 0):
            raise ValueError(f"output_rate_hz: got {self.output_rate_hz!r}; allowed: > 0 Hz")
        if self.oil_temperature_c is not None and getattr(self.profile, "temperatures_c", None) is not None:
            raise ValueError("oil_temperature_c: got a constant temperature and a profile with temperatures; "
                             "allowed: one of the two")

    @property
    def temperature_varies(self) -> bool:
        """The oil temperature follows the profile."""
        return getattr(self.profile, "temperatures_c", None) is not None

    def pump_for(self, pump: Pump) -> Pump:
        """The pump with this scenario's constant oil temperature (itself without one)."""
        if self.oil_temperature_c is None:
            return pump
        if not pump.oil.follows_temperature:
            raise ValueError("scenario.oil_temperature_c needs a pump whose oil is given by temperature "
                             "(oil.temperature_c and oil.density_15c)")
        return with_overrides(pump, {"oil.temperature_c": float(self.oil_temperature_c)})
