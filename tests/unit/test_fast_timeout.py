"""The fast solver's wall-time limit is read every few steps, whatever branch a step takes
(issue 12: a 0.1 ms limit came back ok).  Expected: status timeout for a limit far below the
run's own duration, measured here by running the same case without a limit."""
from __future__ import annotations

import time

from pathlib import Path

from model.profiles import load_table
from model.simulate import Scenario, simulate

DYNO = Path(__file__).resolve().parents[2] / "configs" / "profiles" / "dyno_like_speed.csv"


def test_a_tiny_wall_time_limit_times_the_fast_solver_out(reference_pump):
    scenario = Scenario(load_table(DYNO), 10.0)          # 600 knots: > 1000 steps
    free = simulate(reference_pump, scenario, solver="fast")            # compiles (or loads the cache) too
    assert free.success and free.metrics["solver_steps"] > 2 * 128
    t0 = time.perf_counter()
    free = simulate(reference_pump, scenario, solver="fast")
    run_s = time.perf_counter() - t0
    limited = simulate(reference_pump, scenario, solver="fast", wall_time_limit_s=run_s / 20)
    assert limited.status == "timeout", limited.message                  # a check every 2000 steps: "ok"
    assert float(limited.message.rsplit("t=", 1)[1].split()[0]) < 600.0   # stopped before the cycle's end
