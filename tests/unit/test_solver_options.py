"""A study's ``solver_options`` go over the chosen solver's own defaults (model.simulate.options_for).

Before, the options given were filled in from the reference solver's defaults whatever the solver:
``solver: fast`` with ``solver_options: {rtol: 1e-4}`` -- the fast solver's own rtol -- integrated
with the reference's atol_pu 1e-9 instead of the fast solver's 1e-6 (1610 steps on the dyno cycle
instead of 1465), so naming a default changed the result.  The run ids digest the options the runs
integrate with once any are given, so a study run before keeps apart from one run now.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from model import fast
from model.simulate import options_for
from model.solver import SolverOptions
from pipeline.study import load_study


def test_the_fast_solver_keeps_its_own_defaults_under_the_options_given():
    used = options_for("fast", {"rtol": 1e-3})
    assert used.rtol == 1e-3
    assert used.atol_pu == fast.DEFAULT_OPTIONS.atol_pu == 1e-6       # not SolverOptions().atol_pu, 1e-9
    assert used.max_step_s == fast.DEFAULT_OPTIONS.max_step_s
    assert options_for("fast", {}) == fast.DEFAULT_OPTIONS
    assert options_for("fast", {"rtol": fast.DEFAULT_OPTIONS.rtol}) == fast.DEFAULT_OPTIONS


def test_the_reference_solver_keeps_its_defaults_too():
    used = options_for("reference", {"rtol": 1e-8, "method": "LSODA"})
    assert (used.rtol, used.method, used.atol_pu) == (1e-8, "LSODA", SolverOptions().atol_pu)


@pytest.mark.parametrize("solver,given,needle", [
    ("fast", {"rtoll": 1e-3}, "unknown rtoll"),
    ("euler", {}, "allowed: reference, fast"),
])
def test_unknown_options_and_solvers_are_refused_by_name(solver, given, needle):
    with pytest.raises(ValueError, match=needle):
        options_for(solver, given)


def test_run_ids_digest_the_options_used_once_any_are_given(doe):
    none = load_study(doe.write_study("a.yaml", solver="fast"))
    named = load_study(doe.write_study("b.yaml", solver="fast", solver_options={"rtol": 1e-4}))
    full = load_study(doe.write_study("c.yaml", solver="fast", solver_options={"rtol": 1e-4, "atol_pu": 1e-6}))
    assert none.hashed_solver_options() == {}          # no options: the ids of before
    hashed = named.hashed_solver_options()
    assert hashed["atol_pu"] == 1e-6 and hashed["max_step_s"] == "inf" and "wall_time_limit_s" not in hashed
    assert [r.run_id for r in named.run_cases()] == [r.run_id for r in full.run_cases()]
    assert not {r.run_id for r in named.run_cases()} & {r.run_id for r in none.run_cases()}
    assert math.isinf(options_for("fast", named.solver_options).max_step_s)


def test_naming_the_fast_solvers_default_tolerance_stores_the_same_runs(doe, monkeypatch):
    monkeypatch.chdir(doe.tmp_path)
    doe.write_study("plain.yaml", name="plain", solver="fast")
    doe.write_study("named.yaml", name="named", solver="fast", solver_options={"rtol": fast.DEFAULT_OPTIONS.rtol})
    for study in ("plain.yaml", "named.yaml"):
        doe.invoke("run", study, "--no-rrd", rc=0)
    series = {k: doe.timeseries(f"results/{k}") for k in ("plain", "named")}
    table = {k: pd.read_parquet(f"results/{k}/runs.parquet").sort_values("case_index") for k in series}
    assert len(table["plain"]) == len(table["named"]) == 3
    # other run ids (above), the same runs: step for step and bit for bit
    assert table["plain"]["solver_steps"].tolist() == table["named"]["solver_steps"].tolist()
    for a, b in zip(table["plain"]["run_id"], table["named"]["run_id"]):
        got = {k: s[s.run_id == r].drop(columns="run_id").to_numpy() for (k, s), r in zip(series.items(), (a, b))}
        assert len(got["plain"]) > 0
        np.testing.assert_array_equal(got["plain"], got["named"])


def test_the_manifest_and_the_report_name_the_tolerances_the_runs_used(doe, monkeypatch):
    import json

    from pipeline.report.page import _solver_text

    monkeypatch.chdir(doe.tmp_path)
    doe.write_study("plain.yaml", name="plain", solver="fast")
    doe.write_study("loose.yaml", name="loose", solver="fast", solver_options={"rtol": 3e-4})
    used = {}
    for name in ("plain", "loose"):
        doe.invoke("run", f"{name}.yaml", "--no-rrd", rc=0)
        manifest = json.loads(Path(f"results/{name}/manifest.json").read_text())
        used[name] = manifest["solver_options_used"]
        assert _solver_text(manifest["study"], used[name]).startswith("fast: rtol ")
    assert used["plain"]["rtol"] == fast.DEFAULT_OPTIONS.rtol and used["plain"]["atol_pu"] == 1e-6
    assert used["loose"]["rtol"] == 3e-4 and used["loose"]["atol_pu"] == 1e-6
    assert _solver_text({"solver": "fast", "solver_options": {}}, used["plain"]) == \
        "fast: rtol 0.0001, atol_pu 1e-06 (its defaults)"
    assert _solver_text({"solver": "fast", "solver_options": {"rtol": 3e-4}}, used["loose"]) == \
        "fast: rtol 0.0003, atol_pu 1e-06 (solver_options: rtol)"
    reference = {"method": "LSODA", "rtol": 1e-8, "atol_pu": 1e-9, "max_step_s": 0.5}
    assert _solver_text({"solver": "reference", "solver_options": {"method": "LSODA"}}, reference) == \
        "reference: method LSODA, rtol 1e-08, atol_pu 1e-09, max_step_s 0.5 (solver_options: method)"
    # a manifest from before the field: the options the study gave, as before
    assert _solver_text({"solver": "fast", "solver_options": {"rtol": 3e-4}}, None) == "fast {'rtol': 0.0003}"


def test_the_defaults_are_known_without_loading_the_compiled_solver(doe):
    """The command's process hashes the options (run ids) and writes them into the manifest before
    the first run; numba (~0.2-0.3 s to import) stays in the workers, which load it meanwhile."""
    import subprocess
    import sys

    path = doe.write_study(solver="fast", solver_options={"rtol": 3e-4})
    code = ("import sys; from pipeline.study import load_study; from pipeline.manifest import build_manifest; "
            "from pipeline.store import StudyLayout; "
            f"s = load_study({str(path)!r}); ids = [r.run_id for r in s.run_cases()]; "
            f"m = build_manifest(s, StudyLayout({str(doe.tmp_path / 'out')!r}), 'now', [], 'loky', 1); "
            "print(m['solver_options_used']['atol_pu'], 'numba' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=doe.repo)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["1e-06", "False"]
