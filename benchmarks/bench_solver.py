"""Per-run time of the 600 s dyno-like cycle at 10 Hz output: LSODA + Python RHS vs the fast solver.

(a) baseline: ``scipy.integrate.solve_ivp(method="LSODA")`` with the plain-Python right-hand side
    of the same model, end stops and profile knots as events -- exactly
    ``model.solver.integrate(..., SolverOptions(method="LSODA"))``;
(b) ``model.fast.integrate_fast`` with its default options (Radau IIA(5), compiled), timed after
    one warm-up call (which compiles it, or loads it from numba's disk cache).

Both run in this process on the same pump and profile.  Also printed: the warm-up time, the
whole ``simulate(..., solver="fast")`` per run (outputs and metrics included: what a study pays)
and the largest difference between (a) and (b) in P_g, e and h per unit, as a sanity check.

    python benchmarks/bench_solver.py [--pump configs/pumps/reference.yaml] [--repeat 20]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from model.params import load_pump  # noqa: E402
from model.profiles import load_table  # noqa: E402
from model.simulate import Scenario, simulate  # noqa: E402
from model.solver import SolverOptions, integrate  # noqa: E402
from model.system import PumpSystem, output_frame  # noqa: E402


def pu(system, profile, traj) -> np.ndarray:
    frame = output_frame(system, traj.time_s, profile.speed(traj.time_s), traj.states)
    return frame[["gallery_pressure_pu", "eccentricity_pu", "valve_opening_pu"]].to_numpy()


def timed(fn, repeat: int):
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), min(times), out


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pump", type=Path, default=REPO / "configs" / "pumps" / "reference.yaml")
    parser.add_argument("--profile", type=Path, default=REPO / "configs" / "profiles" / "dyno_like_speed.csv")
    parser.add_argument("--repeat", type=int, default=20, help="fast-solver repetitions (median reported)")
    parser.add_argument("--repeat-baseline", type=int, default=2)
    args = parser.parse_args(argv)

    pump = load_pump(args.pump)
    system = PumpSystem(pump)
    profile = load_table(args.profile)

    from model.fast import integrate_fast

    t0 = time.perf_counter()
    integrate_fast(system, profile, 10.0)
    warm = time.perf_counter() - t0

    base_med, base_min, base = timed(lambda: integrate(system, profile, 10.0, SolverOptions(method="LSODA")),
                                     args.repeat_baseline)
    fast_med, fast_min, fast = timed(lambda: integrate_fast(system, profile, 10.0), args.repeat)
    sim_med, _, _ = timed(lambda: simulate(pump, Scenario(profile), solver="fast"), args.repeat)
    diff = np.abs(pu(system, profile, base) - pu(system, profile, fast)).max(axis=0)

    print(f"pump {args.pump.name}, profile {args.profile.name} ({profile.duration_s:g} s, "
          f"{len(profile.times_s)} knots), 10 Hz output")
    print(f"fast solver warm-up (compile or cache load): {warm:.2f} s")
    print(f"(a) LSODA + Python RHS : {base_med * 1e3:9.1f} ms/run (min {base_min * 1e3:.1f}), "
          f"{base.nsteps} steps, {base.nfev} rhs calls, status {base.status}")
    print(f"(b) fast (Radau, numba): {fast_med * 1e3:9.2f} ms/run (min {fast_min * 1e3:.2f}), "
          f"{fast.nsteps} steps, {fast.nfev} rhs calls, status {fast.status}")
    print(f"    simulate(solver='fast') incl. outputs + metrics: {sim_med * 1e3:.2f} ms/run")
    print(f"ratio a/b: {base_med / fast_med:.0f}x (median times)")
    print("max |a - b| [pu]: P_g {:.1e}, e {:.1e}, h {:.1e}".format(*diff))


if __name__ == "__main__":
    main()
