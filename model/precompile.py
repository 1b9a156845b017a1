"""Fill numba's on-disk cache with every compiled entry point of the fast solver.

The compiled code (:mod:`model.compiled`, :mod:`model.metrics`) is compiled on its first use and
then loaded from numba's cache (``NUMBA_CACHE_DIR``, default ``__pycache__`` beside the
sources).  After an install or an edit of the kernels that first use costs minutes of one core
(docs/performance.md): the four-state solver with the operating points, each of the three other
state layouts (spring chamber, gallery volume, both), and the static equilibria and the
stability Jacobian.  A study compiles only what its pump needs, in each of its workers at once;
the test suite compiles all of them, one after the other.  This module compiles them in one
process, each of them by a 50 ms run of the matching :data:`WARM_PUMP` variant (or a three-speed
steady run), so that whatever comes next only loads them::

    python -m model.precompile

Nothing else is cached or changed: the runs' results are thrown away, and a compiled function
loaded from the cache is the same machine code as one compiled in the process.  The test suite
calls it once before a session of many tests on a cold cache (``tests/conftest.py``).
"""
from __future__ import annotations

import argparse
import copy
import os
import sys
import time
from typing import Any

import numpy as np

from . import metrics
from .compiled import driver, equilibria, points
from .params import pump_from_dict
from .profiles import SteadySpeeds, table
from .simulate import Scenario, simulate

__all__ = ["WARM_PUMP", "LAYOUTS", "warm_run", "indexed", "cached", "compile_layout", "precompile"]

# a representative 4-state pump (configs/pumps/reference.yaml's values): its runs compile (or
# load) the compiled code of its layout; their numbers do not matter
WARM_PUMP: dict[str, Any] = {
    "name": "warm-up",
    "geometry": {"ring_radius": 0.028, "rotor_radius": 0.024, "height": 0.020, "vanes": 7,
                 "vane_thickness": 0.0018, "max_eccentricity": 0.0038, "speed_ratio": 1.0},
    "oil": {"density": 797.5, "kinematic_viscosity": 7.95e-6, "bulk_modulus": 1.0e9},
    "circuit": {"gallery_coefficients": [-3.04e4, 4.566e8], "ofca_coefficients": [0.0, 3.6e7, 8.1e10],
                "control_flow_to_engine": True},
    "spool": {"diameter": 0.012, "mass": 0.010, "spring_rate": 18279.6, "precompression": 0.00107395,
              "overlap": 0.0, "contact_length": 0.015, "clearance": 15.0e-6, "damping": 30.0},
    "valve": {"hole_diameter": 0.004, "wall_thickness": 0.003, "flow_law": "combined"},
    "orifice": {"diameter": 0.00226695, "discharge_coefficient": 0.611},
    "ring": {"mass": 0.30, "pilot_area": 6.0e-4, "spring_area": 6.0e-4, "spring_rate": 5000.0,
             "precompression": 0.00634073, "contact_area": 4.147e-3, "clearance": 30.0e-6, "damping": 3700.0},
    "per_unit": {"pressure": 3.0e5, "flow": 7.23e-4},
}
_CHAMBER = {"chamber": {"compressible": True, "volume": 9.0e-6, "bulk_modulus": None}}
_GALLERY = {"gallery": {"volume": 7.0e-4, "bulk_modulus": None}}

# what each compiles, the longest first (the pool takes them in this order)
LAYOUTS: dict[str, dict[str, Any]] = {
    "4 states": {},                          # the solver of most pumps, the operating points, the metrics
    "spring chamber": _CHAMBER,
    "gallery volume": _GALLERY,
    "chamber and gallery": {**_CHAMBER, **_GALLERY},
    "steady": {},                            # the static equilibria and the stability Jacobian
}


def _dispatchers() -> list[Any]:
    """Every cached dispatcher (none compiles by being listed)."""
    return [driver._run, driver._run_chamber, driver._run_gallery, driver._run_chamber_gallery, points._points,
            equilibria._equilibria, equilibria._jacobian, metrics._swings]


def indexed(*dispatchers) -> bool:
    """Whether numba's on-disk cache has an index for each of these compiled functions, so that
    their first call loads them instead of compiling them.  False where numba lays its cache out
    otherwise than this release."""
    try:
        return all(os.path.exists(d._cache._cache_file._index_path) for d in dispatchers)
    except AttributeError:
        return False


def cached() -> bool:
    """Whether numba's cache holds an index of every cached entry point (when False,
    :func:`precompile` is worth running)."""
    return indexed(*_dispatchers())


def warm_run(pump: Any, solver: str = "fast"):
    """A 50 ms constant-speed run of ``pump`` (1000 rpm, 100 Hz output) with a wall-time limit: it
    compiles or loads the code a run of that pump needs, the solver's clock callback included;
    its result matters only for whether it succeeded."""
    return simulate(pump, Scenario(table([0.0, 0.05], [1000.0, 1000.0]), 100.0), solver=solver,
                    wall_time_limit_s=60.0)


def compile_layout(name: str) -> float:
    """Compile (or load) one entry of :data:`LAYOUTS` in this process; returns the seconds it took."""
    t0 = time.perf_counter()
    data = copy.deepcopy(WARM_PUMP)
    data.update(copy.deepcopy(LAYOUTS[name]))
    pump = pump_from_dict(data, f"model.precompile.LAYOUTS[{name!r}]")
    if name == "steady":
        result = simulate(pump, Scenario(SteadySpeeds(np.array([1000.0, 2000.0, 3000.0]))))
    else:
        result = warm_run(pump)
        metrics._swings(np.zeros(3), 1.0)
    if not result.success:
        raise RuntimeError(f"model.precompile: the {name} warm-up run did not succeed: {result.message}")
    return time.perf_counter() - t0


def precompile(names: list[str] | None = None, log=None) -> dict[str, float]:
    """:func:`compile_layout` of each of ``names`` (default: all of :data:`LAYOUTS`), one after the
    other in this process; returns the seconds each took.  ``log(text)`` is told of each.

    One process, not several side by side: numba's cache is not safe for concurrent writers.  Two
    processes adding entries of one function at once (the layouts share the driver's closures and
    the kernels) both take the next free data-file number, and the index can end up pointing one
    layout's key at another layout's machine code -- wrong results or a crash on the next load."""
    names = list(LAYOUTS) if names is None else names
    unknown = [n for n in names if n not in LAYOUTS]
    if unknown:
        raise ValueError(f"model.precompile: unknown {unknown}; allowed: {', '.join(LAYOUTS)}")
    times: dict[str, float] = {}
    for name in names:
        times[name] = compile_layout(name)
        if log is not None:
            log(f"{name}: {times[name]:.1f} s")
    return times


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m model.precompile", description=__doc__.splitlines()[0])
    parser.parse_args(argv)
    t0 = time.perf_counter()
    precompile(log=lambda text: print(f"model.precompile: {text}", flush=True))
    print(f"model.precompile: numba's cache holds every compiled entry point ({time.perf_counter() - t0:.1f} s)",
          flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
