"""The execution service (pipeline/execution.py): one plan -> execute -> record loop for
``vdop-doe run``, the Dask cluster and ``vdop-doe calibrate``.

The records are checked against ``model.simulate.simulate`` called directly on each case's pump
(an independent computation), and the module structure by parsing the sources with ``ast``.
"""
from __future__ import annotations

import ast
import math
import os
from pathlib import Path

import pytest
import yaml

from model.simulate import simulate
from pipeline import execution, store
from pipeline.calibrate import Evaluator, load_calibration
from pipeline.planning import unique_cases
from pipeline.study import load_study

PIPELINE = Path(__file__).resolve().parents[2] / "pipeline"
SCALES = [0.75, 1.0, 1.25]
# what a record holds that says when and how long, or how the case was named: not the result
NOT_THE_RESULT = {"wall_time_s"}


def _imports(path: Path) -> set[str]:
    """The pipeline modules (top-level names in pipeline/) that ``path`` imports anywhere, also
    inside functions: a deferred import is an edge of the graph too."""
    here = {p.stem for p in PIPELINE.iterdir() if p.suffix == ".py" or (p / "__init__.py").exists()}
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            if node.level == 1 and node.module:                         # from .x import y
                out.add(node.module.split(".")[0])
            elif node.level == 1:                                       # from . import x, y
                out.update(a.name for a in node.names)
            elif node.level == 0 and (node.module or "").startswith("pipeline."):
                out.add(node.module.split(".")[1])
            elif node.level == 0 and node.module == "pipeline":
                out.update(a.name for a in node.names)
        elif isinstance(node, ast.Import):
            out.update(a.name.split(".")[1] for a in node.names if a.name.startswith("pipeline."))
    return out & here


def test_no_import_circle_among_backends_cluster_runner_and_execution():
    graph = {p.stem: _imports(p) for p in PIPELINE.glob("*.py")}

    def reach(start: str) -> set[str]:
        seen, todo = set(), [start]
        while todo:
            for nxt in graph.get(todo.pop(), ()):
                if nxt not in seen:
                    seen.add(nxt)
                    todo.append(nxt)
        return seen

    for module in ("backends", "cluster", "runner", "execution"):
        assert module not in reach(module), f"pipeline/{module}.py imports itself through {sorted(reach(module))}"
    assert "execution" in graph["runner"] and "execution" in graph["calibrate"]     # both go through the service
    assert {"backends", "cluster"} <= graph["execution"]
    # the backends are below the service: neither knows the other, nor the service, nor the runner
    assert not {"cluster", "execution", "runner"} & graph["backends"]
    assert not {"backends", "execution", "runner"} & graph["cluster"]


def _run_task_calls(path: Path) -> int:
    calls = 0
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Call):
            f = node.func
            calls += (isinstance(f, ast.Name) and f.id == "RunTask") or (isinstance(f, ast.Attribute)
                                                                          and f.attr == "RunTask")
    return calls


def test_the_task_object_is_built_in_one_place():
    """runner, cluster and calibrate build no RunTask themselves: only the service does, once,
    with every field named."""
    for name in ("runner", "cluster", "calibrate", "backends"):
        assert _run_task_calls(PIPELINE / f"{name}.py") == 0, name
    assert _run_task_calls(PIPELINE / "execution.py") == 1
    call = next(n for n in ast.walk(ast.parse((PIPELINE / "execution.py").read_text()))
                if isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id == "RunTask")
    assert not call.args and {k.arg for k in call.keywords} >= {"run_case", "scenario", "solver", "layout"}


def _study(doe):
    return load_study(doe.write_study(solver="fast", factors={"spool.spring_rate": {"scale": SCALES}}))


def _result(record):
    """A record's result: status, message, warnings and metrics (not its timings)."""
    return (record["status"], record["message"], tuple(record.get("warnings") or ()),
            {k: v for k, v in record["metrics"].items() if k not in NOT_THE_RESULT})


def _same(a, b) -> bool:
    undefined = (a is None or (isinstance(a, float) and math.isnan(a))) and \
                (b is None or (isinstance(b, float) and math.isnan(b)))
    return undefined or a == b


def _direct(study, rc):
    """The case simulated directly, without the pipeline."""
    result = simulate(rc.pump, study.simulation_scenario(), solver=study.solver, wall_time_limit_s=study.timeout_s)
    assert result.success, result.message
    return result.metrics


def _through_service(doe, study, jobs, folder):
    cases = unique_cases(study.run_cases())
    layout = store.study_layout(doe.tmp_path / folder, study.name)
    layout.make_dirs()
    tasks = execution.plan_tasks(study, cases, {}, layout, owner_pid=os.getpid())
    ran = execution.run_tasks(tasks, jobs, "loky", layout=layout)
    assert ran == execution.Ran(len(cases), False)
    records = store.trusted_records(layout, [rc.run_id for rc in cases])
    assert len(records) == len(cases)
    # planned again, nothing is left to run: the service resumes from what it stored
    assert execution.plan_tasks(study, cases, records, layout) == []
    return cases, records


def _through_calibrate(doe, study, cases):
    """The same pumps as points of a calibration whose scenario is the study's: calibrate's own
    path (Evaluator) plans, executes and records them."""
    path = doe.tmp_path / "cal.yaml"
    path.write_text(yaml.safe_dump({
        "name": "same", "pump": str(doe.pump_file), "solver": "fast", "jobs": 1,
        "scenarios": {"ramp": {"profile": dict(doe.short_ramp), "output_rate_hz": 10}},
        "parameters": {"spool.spring_rate": {"bounds": [0.5 * study.factors[0].base, 1.5 * study.factors[0].base]}},
        "targets": [{"scenario": "ramp", "metric": "onset_speed_rpm", "value": 1800, "unit": "rpm"}]},
        sort_keys=False))
    ev = Evaluator(load_calibration(path), doe.tmp_path / "cal", jobs=1)
    points = [ev.point(rc.case.values) for rc in cases]
    ev.quantities(points)
    assert ev.runs_executed == len(cases)
    known = ev.run_cases["ramp"]
    ids = [rc.run_id for rc in known.values()]
    return store.trusted_records(ev.layouts["ramp"], ids)


def test_loky_with_one_and_two_workers_and_calibrate_store_the_same_records(doe):
    study = _study(doe)
    cases, one = _through_service(doe, study, 1, "one")
    _, two = _through_service(doe, study, 2, "two")
    fitted = _through_calibrate(doe, study, cases)
    # the same pump and scenario: the same run ids, whoever plans them
    assert set(fitted) == set(one) == set(two) == {rc.run_id for rc in cases}
    for rc in cases:
        direct = _direct(study, rc)
        for records in (one, two, fitted):
            status, message, warnings, metrics = _result(records[rc.run_id])
            assert status == "ok"
            expected = {k: v for k, v in direct.items() if k not in NOT_THE_RESULT}
            assert set(metrics) == set(expected)
            assert all(_same(metrics[k], expected[k]) for k in expected), rc.case.values
        assert _result(one[rc.run_id]) == _result(two[rc.run_id]) == _result(fitted[rc.run_id])


def test_an_interrupted_loop_says_so_and_counts_what_was_stored(doe, monkeypatch):
    """Ctrl-C while runs execute: the service returns interrupted with the runs stored so far
    (runner and cluster rebuild runs.parquet from them), and closes the progress line."""
    study = _study(doe)
    cases = unique_cases(study.run_cases())
    layout = store.study_layout(doe.tmp_path / "out", study.name)
    layout.make_dirs()
    tasks = execution.tasks_for(study, cases, layout)
    seen, closed = [], []

    def stop_after_one(done):
        seen.append(done.run_id)
        raise KeyboardInterrupt

    class Meter:
        def update(self, done):
            pass

        def close(self):
            closed.append(True)

    ran = execution.run_tasks(tasks, 1, "inline", meter=Meter(), on_outcome=stop_after_one)
    assert ran == execution.Ran(1, True) and closed == [True]
    assert set(store.trusted_records(layout, [rc.run_id for rc in cases])) >= set(seen)


def test_an_unknown_backend_is_refused_before_anything_runs(doe):
    study = _study(doe)
    layout = store.study_layout(doe.tmp_path / "out", study.name)
    tasks = execution.tasks_for(study, unique_cases(study.run_cases())[:1], layout)
    with pytest.raises(ValueError, match="backend: got 'threads'"):
        list(execution.outcomes(tasks, 1, "threads"))
