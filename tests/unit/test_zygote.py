"""The zygote the study's workers are forked from (pipeline.zygote, pipeline.preload).

The zygote is a process-wide forkserver: each test that starts one does so in a fresh
interpreter of its own, so that the test session's other in-process studies keep starting their
workers as they did."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from pipeline import zygote

REPO = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the zygote is Linux-only")


def test_the_zygote_is_wanted_by_vdop_doe_run_only(monkeypatch):
    monkeypatch.delenv(zygote.ENV_SWITCH, raising=False)
    assert zygote.wanted(["vdop-doe", "run", "study.yaml"])
    assert not zygote.wanted(["vdop-doe", "show", "study.yaml"])
    assert not zygote.wanted(["vdop-doe"])
    assert not zygote.wanted(["pytest", "tests/run"])
    assert zygote.wanted(["vdop-doe", "run", "study.yaml", "--backend", "loky"])
    assert not zygote.wanted(["vdop-doe", "run", "study.yaml", "--backend", "dask"])
    assert not zygote.wanted(["vdop-doe", "run", "--backend=dask", "study.yaml"])
    assert not zygote.wanted(["vdop-doe", "run", "--help"])           # nothing runs
    assert not zygote.wanted(["vdop-doe", "run", "study.yaml", "-h"])
    assert zygote.wanted(["vdop-doe", "run", "study.yaml", "--", "--help"])   # a value, not the option
    monkeypatch.setenv(zygote.ENV_SWITCH, "0")
    assert not zygote.wanted(["vdop-doe", "run", "study.yaml"])
    assert not zygote.start(["vdop-doe", "run", "study.yaml"])
    assert zygote.context() is None         # this (test) process started none


def _env(tmp_path: Path) -> dict[str, str]:
    """A small environment for a fresh interpreter: the repository on its path, and the suite's
    numba cache (the default, or the caller's NUMBA_CACHE_DIR, as CI sets it)."""
    env = {"PATH": "/usr/bin:/bin", "PYTHONPATH": str(REPO), "HOME": str(tmp_path)}
    if "NUMBA_CACHE_DIR" in os.environ:
        env["NUMBA_CACHE_DIR"] = os.environ["NUMBA_CACHE_DIR"]
    return env


def _fill_cache(env: dict[str, str]) -> None:
    """The compiled solver in numba's cache of ``env`` (compiled there if it is not yet): the
    zygote loads it from there and never compiles it."""
    fill = ("from pipeline.preload import WARM_PUMP; from model.params import pump_from_dict; "
            "from model.profiles import table; from model.simulate import simulate, Scenario; "
            "simulate(pump_from_dict(WARM_PUMP), Scenario(table([0.0, 0.05], [1e3, 1e3])), solver='fast')")
    subprocess.run([sys.executable, "-c", fill], check=True, timeout=600, env=env, capture_output=True)


def _script(body: str, tmp_path: Path) -> dict:
    """Run ``body`` as a script in a fresh interpreter (the repository on its path, a small study
    at STUDY); it prints one JSON object, returned here.  The script notes each start of itself
    in MARKS: a worker must not run the main module again."""
    study = tmp_path / "study.yaml"
    study.write_text(textwrap.dedent(f"""\
        name: small
        pump: {REPO / "configs" / "pumps" / "reference.yaml"}
        scenario: {{profile: {{kind: ramp, start_rpm: 800, end_rpm: 3000, duration_s: 20}}, output_rate_hz: 5}}
        factors: {{spool.spring_rate: {{scale: [0.8, 1.0, 1.2]}}}}
        design: one_at_a_time
        solver: fast
        """))
    script = tmp_path / "script.py"
    script.write_text(f"import json, os, sys\nSTUDY = {str(study)!r}\nMARKS = {str(tmp_path / 'marks')!r}\n"
                      "open(MARKS, 'a').write(f'{os.getpid()}\\n')\n" + textwrap.dedent(body))
    env = _env(tmp_path)
    _fill_cache(env)
    done = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=300,
                          env={**env, "OPENBLAS_NUM_THREADS": "4"})
    assert done.returncode == 0, done.stdout + done.stderr
    assert "Traceback" not in done.stderr, done.stderr
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert (tmp_path / "marks").read_text().split() == [str(out["pid"])]      # the main module ran once
    return out


# what a worker reports about itself: its parent, whether the zygote's preload (and its warm-up
# run) is in it, its BLAS thread count, and whether the garbage collector runs and has the
# preload's objects frozen
_PROBE = ("(__import__('os').getppid(), 'pipeline.preload' in __import__('sys').modules, "
          "getattr(__import__('sys').modules.get('pipeline.preload'), 'WARMED', None), "
          "__import__('os').environ.get('OPENBLAS_NUM_THREADS'), "
          "__import__('gc').isenabled(), __import__('gc').get_freeze_count())")


def test_workers_are_forked_warm_from_a_one_thread_zygote(tmp_path):
    """The zygote runs one BLAS thread whatever the caller's environment asks (which is given
    back as it was) and has the zygote switched off in its own environment, preloads the worker's modules and the compiled solver, and the prestarted
    workers are its children, warm, with one BLAS thread, which do not run the caller's main
    module again; their runs are those of the study's own process, bit for bit."""
    out = _script(f"""
        from pipeline import zygote
        started = zygote.start(["vdop-doe", "run", STUDY])
        caller_env = os.environ["OPENBLAS_NUM_THREADS"]
        assert zygote.ENV_SWITCH not in os.environ        # the caller's environment is given back
        from multiprocessing import forkserver
        server = forkserver._forkserver._forkserver_pid
        import time
        for _ in range(500):        # until it has exec'd python (its command line is there)
            if open(f"/proc/{{server}}/cmdline").read():
                break
            time.sleep(0.01)
        server_env = dict(e.split("=", 1) for e in open(f"/proc/{{server}}/environ").read().split("\\0") if "=" in e)
        from pipeline import backends
        from pipeline.study import load_study
        study = load_study(__import__("pathlib").Path(STUDY))
        pre = backends.Prestart(study, 2, "loky")
        warmed = sorted(pre.wait())
        workers = {{p: int(open(f"/proc/{{p}}/stat").read().rsplit(")", 1)[1].split()[1]) for p in pre.executor._processes}}
        probes = [pre.executor.submit(eval, {_PROBE!r}).result() for _ in range(6)]
        from model.simulate import simulate
        rc = study.run_cases()[1]
        mine = simulate(rc.pump, study.simulation_scenario(), solver="fast")
        theirs = pre.executor.submit(simulate, rc.pump, study.simulation_scenario(), solver="fast").result()
        same = (mine.timeseries.equals(theirs.timeseries) and mine.metrics.pop("wall_time_s") > 0
                and theirs.metrics.pop("wall_time_s") > 0 and mine.metrics.keys() == theirs.metrics.keys()
                and all(str(mine.metrics[k]) == str(theirs.metrics[k]) for k in mine.metrics))
        pre.close()
        alive = [p for p in workers if os.path.exists(f"/proc/{{p}}")
                 and open(f"/proc/{{p}}/stat").read().rsplit(")", 1)[1].split()[0] not in "ZX"]
        print(json.dumps({{"pid": os.getpid(), "started": started, "start": pre.start, "caller_env": caller_env,
                          "server_env": [server_env.get("OPENBLAS_NUM_THREADS"), server_env.get(zygote.ENV_SWITCH)], "server": server,
                          "warmed": warmed, "workers": workers, "probes": probes, "alive": alive,
                          "same": same}}))
        """, tmp_path)
    assert out["started"] and out["start"] == "zygote"
    assert out["caller_env"] == "4" and out["server_env"] == ["1", "0"]
    assert len(out["workers"]) == 2 and set(out["workers"].values()) == {out["server"]}     # the zygote's children
    assert out["warmed"] and {str(p) for p in out["warmed"]} <= set(out["workers"])      # one may warm up twice
    for parent, preloaded, warmed, threads, collecting, frozen in out["probes"]:
        assert parent == out["server"] and preloaded and warmed and threads == "1"
        assert collecting and frozen > 50_000      # the preload's modules: never traversed by the collector
    assert out["same"]
    assert out["alive"] == []       # close() stopped them


def test_without_a_living_zygote_the_workers_start_as_before(tmp_path):
    """A zygote that is gone (killed) is not used: the workers are forked from the study's
    process or started fresh, and the study runs."""
    out = _script("""
        import signal, time
        from pipeline import zygote
        zygote.start(["vdop-doe", "run", STUDY])
        from multiprocessing import forkserver
        os.kill(forkserver._forkserver._forkserver_pid, signal.SIGKILL)
        time.sleep(0.5)
        gone = zygote.context() is None
        from pipeline import backends, runner, store
        from pipeline.study import load_study
        study = load_study(__import__("pathlib").Path(STUDY))
        pre = backends.Prestart(study, 2, "loky")
        layout = store.study_layout(__import__("pathlib").Path("results"), study.name)
        outcome = runner.run_study(study, layout, jobs=2, recordings=False, progress=None, prestart=pre)
        print(json.dumps({"pid": os.getpid(), "gone": gone, "start": pre.start, "ok": int((outcome.table["status"] == "ok").sum())}))
        """, tmp_path)
    assert out["gone"]
    assert out["start"] in ("fork", "fresh")
    assert out["ok"] == 3


def test_workers_forked_from_a_process_without_garbage_collection_collect(tmp_path):
    """``vdop-doe run`` keeps the garbage collector off while it expands the study; workers
    forked from it (no zygote) run it, with what they were forked with frozen."""
    out = _script("""
        os.environ["OPENBLAS_NUM_THREADS"] = "1"          # so that forking is safe
        import gc
        gc.disable()
        from pipeline import backends
        from pipeline.study import load_study
        study = load_study(__import__("pathlib").Path(STUDY))
        pre = backends.Prestart(study, 2, "loky")
        pre.wait()
        probes = [pre.executor.submit(eval, "(__import__('os').getpid(), __import__('gc').isenabled(), "
                                            "__import__('gc').get_freeze_count())").result() for _ in range(6)]
        workers = sorted(pre.executor._processes)
        pre.close()
        print(json.dumps({"pid": os.getpid(), "start": pre.start, "probes": probes, "workers": workers,
                          "here": gc.isenabled()}))
        """, tmp_path)
    assert out["start"] == "fork" and not out["here"]
    assert len(out["workers"]) == 2
    for pid, collecting, frozen in out["probes"]:
        assert pid in out["workers"] and collecting and frozen > 50_000


def test_the_preload_never_compiles(tmp_path):
    """On a cold numba cache (a fresh install, changed kernels) the zygote loads the modules but
    compiles nothing: a study that does not use the fast solver must not wait a minute for it,
    and the workers compile what their study needs, as without the zygote."""
    code = ("import pipeline.preload as p, model.fast as f; "
            "print(p.WARMED, len(f._run.overloads), len(f._points.overloads), 'pandas' in __import__('sys').modules)")
    for cache, expected in ((tmp_path / "cold", "False 0 0 True"), (None, "True 1 1 True")):
        env = _env(tmp_path)
        if cache is not None:
            env["NUMBA_CACHE_DIR"] = str(cache)
        else:           # the suite's cache, filled first if it is not
            _fill_cache(env)
        done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env=env)
        assert done.returncode == 0, done.stderr
        assert done.stdout.split() == expected.split(), (cache, done.stdout, done.stderr)


def test_a_zygote_started_again_has_its_own_environment(tmp_path):
    """multiprocessing starts a dead forkserver again when a pool forks a worker from it; the
    zygote then still runs one BLAS thread and no zygote of its own, whatever the caller's
    environment says."""
    out = _script(f"""
        import signal, time
        from pipeline import zygote
        zygote.start(["vdop-doe", "run", STUDY])
        from multiprocessing import forkserver
        first = forkserver._forkserver._forkserver_pid
        os.kill(first, signal.SIGKILL)
        while zygote.context() is not None:
            time.sleep(0.05)
        from joblib.externals.loky import ProcessPoolExecutor
        pool = ProcessPoolExecutor(max_workers=1, context=zygote._started[0])
        probe = pool.submit(eval, "(__import__('os').getppid(), __import__('os').environ.get('OPENBLAS_NUM_THREADS'), "
                                  "__import__('os').environ.get('{zygote.ENV_SWITCH}'))").result()
        pool.shutdown(kill_workers=True)
        print(json.dumps({{"pid": os.getpid(), "first": first, "second": forkserver._forkserver._forkserver_pid,
                          "probe": probe, "caller": [os.environ.get("OPENBLAS_NUM_THREADS"),
                                                     os.environ.get("{zygote.ENV_SWITCH}")]}}))
        """, tmp_path)
    assert out["second"] != out["first"] and out["probe"] == [out["second"], "1", "0"]
    assert out["caller"] == ["4", None]


def test_vdop_doe_run_collects_no_garbage_until_the_runs_start(tmp_path):
    """``vdop-doe run`` keeps Python's garbage collector off while it imports and expands the
    study, and turns it on, with what it holds by then frozen, when the runs start
    (``on_start``); another command, or another program that imports the CLI's module, leaves it
    alone (and starts no zygote)."""
    code = textwrap.dedent("""\
        import gc, json, sys
        sys.argv = [sys.argv[1]] + sys.argv[2:]
        from pipeline import cli, zygote
        off = not gc.isenabled()
        cli._collect_from_now()
        print(json.dumps([off, gc.isenabled(), gc.get_freeze_count(), bool(zygote._started)]))
        """)
    env = {**_env(tmp_path), "VDOP_DOE_ZYGOTE": "1"}
    seen = {}
    for program, command in (("vdop-doe", "run"), ("vdop-doe", "show"), ("my_script.py", "run")):
        done = subprocess.run([sys.executable, "-c", code, program, command, "study.yaml"], cwd=tmp_path,
                              capture_output=True, text=True, timeout=120, env=env)
        assert done.returncode == 0, done.stderr
        seen[program, command] = json.loads(done.stdout.strip().splitlines()[-1])
    assert seen["vdop-doe", "run"][:2] == [True, True] and seen["vdop-doe", "run"][2] > 50_000
    assert seen["vdop-doe", "run"][3]                              # and the zygote started
    assert seen["vdop-doe", "show"] == [False, True, 0, False]
    assert seen["my_script.py", "run"] == [False, True, 0, False]
