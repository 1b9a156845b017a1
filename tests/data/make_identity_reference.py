"""Write tests/data/identity_reference.npz: what the model and the study expansion give today,
the oracle of tests/integration/test_identity.py for refactors that must change no result.

Each case is a small simulation of a shipped pump (both solvers, every state layout, a steady
characteristic); its float64 time series, metrics, status and warnings are stored as computed
by the code of the commit this file was run on. The run ids of every shipped study are stored
too (the design is expanded, nothing runs). Rerun only when a change is *meant* to change results
(then MODEL_VERSION and CHANGELOG.md say so):

    python tests/data/make_identity_reference.py
"""
from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from model import profiles  # noqa: E402
from model.params import load_pump  # noqa: E402
from model.simulate import Scenario, simulate  # noqa: E402
from pipeline.study import load_study  # noqa: E402

PUMPS = REPO / "configs" / "pumps"
OUT = Path(__file__).with_name("identity_reference.npz")

# name -> (pump file, profile, solver, scenario keywords)
CASES = {
    "fast-reference-ramp": ("reference.yaml", profiles.ramp(500, 6500, 12.0), "fast", {}),
    "fast-chamber-steps": ("reference_chamber.yaml",
                           profiles.steps([0, 1, 2, 3], [1500, 3500, 1200, 4000], 4.0), "fast", {}),
    "fast-gallery-ramp": ("reference_gallery.yaml", profiles.ramp(800, 4000, 6.0), "fast", {}),
    "fast-temperature-cold": ("reference_temperature.yaml", profiles.ramp(600, 3000, 6.0), "fast",
                              {"oil_temperature_c": 20.0}),
    "fast-walther-steps": ("reference_walther.yaml",
                           profiles.steps([0, 2], [2500, 1000], 4.0, transition_s=0.5), "fast", {}),
    "reference-leakage-ramp": ("reference_leakage.yaml", profiles.ramp(1000, 3000, 4.0), "reference", {}),
    "steady-reference": ("reference.yaml", profiles.steady([700, 1500, 2200, 3000, 4500]), "fast", {}),
}
TIMING_METRICS = ("wall_time_s",)   # the only metric that differs between identical runs
STUDIES = sorted(p.name for p in (REPO / "configs").glob("*.yaml"))


def case_results_of(names) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for name in names:
        pump_file, profile, solver, extra = CASES[name]
        result = simulate(load_pump(PUMPS / pump_file), Scenario(profile, output_rate_hz=20.0, **extra),
                          solver=solver)
        frame = result.timeseries
        out[f"{name}/columns"] = np.array(list(frame.columns))
        out[f"{name}/values"] = frame.to_numpy(dtype=float)
        info = {"status": result.status, "warnings": list(result.warnings),
                "metrics": {k: (None if v is None else float(v)) for k, v in sorted(result.metrics.items())
                             if k not in TIMING_METRICS}}
        out[f"{name}/info"] = np.array(json.dumps(info, sort_keys=True))
    return out


def study_run_ids_of(files) -> dict[str, np.ndarray]:
    out = {}
    for file in files:
        study = load_study(REPO / "configs" / file)
        out[f"study/{file}"] = np.array([rc.run_id for rc in study.run_cases()])
    return out


def main() -> None:
    arrays = {**case_results_of(CASES), **study_run_ids_of(STUDIES)}
    commit = subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    arrays["made_at_commit"] = np.array(commit)
    np.savez_compressed(OUT, **arrays)
    digest = hashlib.sha256(OUT.read_bytes()).hexdigest()[:12]
    print(f"{OUT.relative_to(REPO)}: {len(CASES)} simulations, {len(STUDIES)} studies' run ids (commit {commit[:10]}, {digest})")


if __name__ == "__main__":
    main()
