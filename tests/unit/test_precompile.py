"""model.precompile: every state layout of the fast solver is reached, the cache check reads the
cache it is pointed at, and bad arguments are refused by name."""
from __future__ import annotations

import copy
import os
import subprocess
import sys

import pytest

from model import precompile
from model.params import pump_from_dict
from model.system import PumpSystem


def test_each_layout_is_the_solver_it_names():
    """The four solvers of model.fast are chosen by (chamber, gallery): each LAYOUTS pump must
    reach its own, or one of them would be left to compile later."""
    reached = {}
    for name, extra in precompile.LAYOUTS.items():
        data = copy.deepcopy(precompile.WARM_PUMP)
        data.update(copy.deepcopy(extra))
        system = PumpSystem(pump_from_dict(data))
        reached[name] = (system.n_states, bool(system.chamber), bool(system.gallery))
    assert reached == {"4 states": (4, False, False), "spring chamber": (5, True, False),
                       "gallery volume": (5, False, True), "chamber and gallery": (6, True, True),
                       "steady": (4, False, False)}


def test_a_cold_cache_is_seen_as_cold(tmp_path):
    code = "from model import precompile; print(precompile.cached())"
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cold")}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["False"]


def test_a_filled_cache_loads_instead_of_compiling():
    """The suite's cache (filled by tests/conftest.py before a full session, else here): every
    entry point indexed, and a layout precompiled again only loads its code."""
    if not precompile.cached():
        precompile.precompile()
    assert precompile.cached()
    took = precompile.precompile(["gallery volume"])
    assert set(took) == {"gallery volume"}


def test_bad_arguments_are_refused_by_name():
    with pytest.raises(ValueError, match=r"unknown \['two states'\]; allowed: 4 states, spring chamber"):
        precompile.precompile(["two states"])
    with pytest.raises(SystemExit) as exit_:
        precompile.main(["--jobs", "2"])     # gone: one process (numba's cache takes no concurrent writers)
    assert exit_.value.code == 2
