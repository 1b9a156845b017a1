"""What a looser tolerance of the fast solver buys in time and costs in accuracy.

For each relative tolerance given (``solver_options: {rtol: ...}`` of a study; the fast solver's
``atol_pu`` 1e-6 under it, model.simulate.options_for):

* **accuracy** -- the runs of the accuracy fixture (``tests/integration/test_fast_accuracy.py``:
  the reference pump and the designs around it, on the dyno cycle and the thesis ramp, against
  scipy Radau at rtol 1e-9; both samples, the main one and the physics one), judged by that test
  module's own functions and tolerances, the solver's defaults replaced by this tolerance only:
  the worst series error [pu] over the compared windows (the target is 0.005), the runs whose
  metrics leave their tolerances (and which metrics), the runs whose oscillation flag differs,
  and the runs whose stop contacts part from the reference's (the fixture allows 3 of the main
  sample's 72);
* **time** -- steps and the whole ``simulate(..., solver="fast")`` of the reference pump's 600 s
  dyno cycle at 10 Hz (outputs and metrics included: a study's per-run work but the write), the
  tolerances timed in turn, round after round, so that they share the machine's moods; the
  median and the fastest over the rounds, and their ratios to the first tolerance given's.

    python benchmarks/bench_tolerance.py [--rtol 1e-4 3e-4 1e-3] [--rounds 15]

Needs the test extras (it imports the test module) and the fixtures in tests/data.
"""
from __future__ import annotations

import argparse
import importlib.util
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from model import simulate as sim  # noqa: E402
from model.params import load_pump  # noqa: E402
from model.profiles import load_table  # noqa: E402


def accuracy_module():
    spec = importlib.util.spec_from_file_location(
        "test_fast_accuracy", REPO / "tests" / "integration" / "test_fast_accuracy.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def with_rtol(rtol: float) -> None:
    """model.simulate's default options of the fast solver, with this rtol (what a study's
    ``solver_options: {rtol: ...}`` integrates with)."""
    options = sim.options_for("fast", {"rtol": rtol})
    sim.DEFAULT_OPTIONS["fast"] = lambda: options


DEFAULT_FAST = sim.DEFAULT_OPTIONS["fast"]


def accuracy(acc, rtol: float) -> dict:
    """The fixture's verdicts on the fast solver at this rtol (the default put back after)."""
    with_rtol(rtol)
    acc.fast_run.cache_clear()
    try:
        return _verdicts(acc)
    finally:
        sim.DEFAULT_OPTIONS["fast"] = DEFAULT_FAST
        acc.fast_run.cache_clear()


def _verdicts(acc) -> dict:
    worst, metric_runs, flag_runs, parted_runs, counts = 0.0, [], [], {}, {}
    for name, i in acc.RUNS:
        worst = max(worst, float(acc.series_error(name, i).max()))
        try:
            acc.test_metrics_agree(name, i)
        except AssertionError as err:     # the flag's assert shows the two ripples, the others a list
            text = str(err)
            if text.startswith("("):
                flag_runs.append(acc.run_id(name, i))
            else:
                metric_runs.append(acc.run_id(name, i))
                for part in text.split("'"):
                    if ":" in part and "fast" in part:
                        key = part.split(":")[0].strip()
                        counts[key] = counts.get(key, 0) + 1
        if acc.parted(name, i):
            parted_runs.setdefault(name, []).append(acc.run_id(name, i))
    return {"worst_pu": worst, "metric_runs": metric_runs, "metric_counts": counts, "flag_runs": flag_runs,
            "parted": parted_runs, "runs": len(acc.RUNS)}


def timing(rtols, rounds: int) -> dict:
    pump = load_pump(REPO / "configs" / "pumps" / "reference.yaml")
    scenario = sim.Scenario(load_table(REPO / "configs" / "profiles" / "dyno_like_speed.csv"), 10.0)
    options = {r: sim.options_for("fast", {"rtol": r}) for r in rtols}
    times = {r: [] for r in rtols}
    steps = {}
    for r in rtols:                                   # warm-up (numba cache load)
        steps[r] = sim.simulate(pump, scenario, solver="fast", options=options[r]).steps
    for _ in range(rounds):
        for r in rtols:
            t0 = time.perf_counter()
            sim.simulate(pump, scenario, solver="fast", options=options[r])
            times[r].append(time.perf_counter() - t0)
    return {r: (statistics.median(times[r]), min(times[r]), steps[r]) for r in rtols}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rtol", type=float, nargs="+", default=[1e-4, 2e-4, 3e-4, 1e-3])
    parser.add_argument("--rounds", type=int, default=15)
    args = parser.parse_args(argv)
    acc = accuracy_module()
    times = timing(args.rtol, args.rounds)
    base, base_min = times[args.rtol[0]][:2]
    print(f"fixture: {len(acc.RUNS)} runs ({', '.join(f'{n} {acc.n_runs(n)}' for n in acc.SAMPLES)}); "
          f"series target {acc.TOL_PU} pu; time: reference pump, 600 s dyno cycle, simulate(solver='fast'), "
          f"median (min) of {args.rounds}; x: the first rtol's time over this one's")
    print(f"{'rtol':>8} {'steps':>6} {'ms/run':>7} {'(min)':>7} {'x':>5} {'(min)':>5} {'worst pu':>9} {'metrics off':>11} "
          f"{'flag off':>8} {'parted':>8}  metrics outside their tolerance")
    for r in args.rtol:
        t, t_min, n = times[r]
        a = accuracy(acc, r)
        parted = "/".join(str(len(a["parted"].get(s, []))) for s in acc.SAMPLES)
        print(f"{r:8.0e} {n:6d} {t * 1e3:7.2f} {t_min * 1e3:7.2f} {base / t:5.2f} {base_min / t_min:5.2f} {a['worst_pu']:9.2e} {len(a['metric_runs']):11d} "
              f"{len(a['flag_runs']):8d} {parted:>8}  "
              + (", ".join(f"{k} ({v})" for k, v in sorted(a["metric_counts"].items())) or "-"))
        if a["metric_runs"]:
            print(f"{'':>8} metrics off in: {', '.join(a['metric_runs'])}")
        if a["flag_runs"]:
            print(f"{'':>8} oscillation flag differs: {', '.join(a['flag_runs'])}")


if __name__ == "__main__":
    main()
