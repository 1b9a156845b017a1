"""No start-up machinery: importing the CLI changes nothing in its process (environment, garbage
collector, processes, threads), and a study's run leaves the standard library as it was (no
patched multiprocessing) and Python's garbage collector on.  Each in a fresh interpreter, with
the command line of ``vdop-doe run`` (what the import once looked at)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[2]

_IMPORT = r"""
import gc, json, os, sys, threading
sys.argv = ["vdop-doe", "run", sys.argv[1], "--no-rrd", "--jobs", "2"]
before = dict(os.environ)
import psutil
import pipeline.cli
print(json.dumps({"env_changed": sorted(k for k in set(before) | set(os.environ) if before.get(k) != os.environ.get(k)),
                  "gc": gc.isenabled(), "children": [p.pid for p in psutil.Process().children(recursive=True)],
                  "threads": threading.active_count()}))
"""

_RUN = r"""
import gc, inspect, json, os, sys
import multiprocessing, multiprocessing.context, multiprocessing.spawn, multiprocessing.forkserver
study = sys.argv[1]
sys.argv = ["vdop-doe", "run", study, "--no-rrd", "--jobs", "2"]
home = os.path.dirname(multiprocessing.__file__)
def foreign(module):
    # every function of the module is multiprocessing's own (a patch has another file)
    out = []
    for name, obj in vars(module).items():
        if inspect.isfunction(obj) and not obj.__code__.co_filename.startswith(home):
            out.append(f"{module.__name__}.{name}")
        if inspect.isclass(obj):
            out += [f"{module.__name__}.{name}.{k}" for k, f in vars(obj).items()
                    if inspect.isfunction(f) and not f.__code__.co_filename.startswith(home)]
    return out
import pipeline.cli
code = None
try:
    pipeline.cli.app()
except SystemExit as err:
    code = err.code
patched = [n for m in (multiprocessing.spawn, multiprocessing.context, multiprocessing.forkserver) for n in foreign(m)]
print(json.dumps({"code": code, "patched": patched, "gc": gc.isenabled(), "frozen": gc.get_freeze_count()}))
"""


def _python(code: str, study: Path, env: dict[str, str]) -> dict:
    done = subprocess.run([sys.executable, "-c", code, str(study)], capture_output=True, text=True, timeout=300,
                          cwd=study.parent, env=env)
    assert done.returncode == 0, done.stdout + done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_importing_the_cli_changes_no_environment_variable_starts_nothing_and_leaves_gc_on(doe):
    """Importing pipeline.cli with ``vdop-doe run``'s command line: no variable set (the BLAS
    threads are the workers' business), no process started, the garbage collector on, no thread."""
    env = {k: v for k, v in doe.cli_env().items() if not k.endswith("_NUM_THREADS")}
    seen = _python(_IMPORT, doe.write_study(), {**env, "PYTHONPATH": str(REPO)})
    assert seen == {"env_changed": [], "gc": True, "children": [], "threads": 1}


def test_a_run_leaves_multiprocessing_unpatched_and_gc_on(doe):
    """``vdop-doe run`` on its workers (the loky pool) patches no function of multiprocessing, and
    leaves Python's garbage collector on and nothing frozen for it."""
    study = doe.write_study()          # the reference solver: nothing to compile
    seen = _python(_RUN, study, {**doe.cli_env(), "PYTHONPATH": str(REPO)})
    assert seen == {"code": 0, "patched": [], "gc": True, "frozen": 0}
    assert (study.parent / "results" / yaml.safe_load(study.read_text())["name"] / "runs.parquet").exists()
