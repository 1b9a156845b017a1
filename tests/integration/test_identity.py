"""Refactors change no result: today's simulations and run ids against those the code of an
earlier commit computed (tests/data/identity_reference.npz, written by
tests/data/make_identity_reference.py on that commit; the commit is stored in the file).

The oracle is the stored output of the earlier code, not this code run another way: the time
series and metrics of seven small runs (both solvers, the four state layouts, the oil by
temperature, a steady characteristic) must be bit for bit the same, and so must the run ids of
every shipped study.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tests" / "data"))

import make_identity_reference as ref  # noqa: E402

STORED = np.load(REPO / "tests" / "data" / "identity_reference.npz")


@pytest.mark.parametrize("name", sorted(ref.CASES))
def test_simulation_unchanged(name):
    got = ref.case_results_of([name])
    assert list(got[f"{name}/columns"]) == list(STORED[f"{name}/columns"])
    values, stored = got[f"{name}/values"], STORED[f"{name}/values"]
    assert values.shape == stored.shape
    differ = ~((values == stored) | (np.isnan(values) & np.isnan(stored)))
    assert not differ.any(), (f"{int(differ.sum())} values differ, first in column "
                              f"{list(got[f'{name}/columns'])[np.argwhere(differ)[0][1]]}")
    info, stored_info = json.loads(str(got[f"{name}/info"])), json.loads(str(STORED[f"{name}/info"]))
    assert (info["status"], info["warnings"]) == (stored_info["status"], stored_info["warnings"])
    assert info["metrics"].keys() == stored_info["metrics"].keys()
    differ = [k for k, v in info["metrics"].items()
              if not (v == stored_info["metrics"][k] or (v != v and stored_info["metrics"][k] != stored_info["metrics"][k]))]
    assert not differ, {k: (info["metrics"][k], stored_info["metrics"][k]) for k in differ}


@pytest.mark.parametrize("file", ref.STUDIES)
def test_run_ids_unchanged(file):
    assert f"study/{file}" in STORED, f"{file}: a shipped study the reference does not know (regenerate it)"
    got = ref.study_run_ids_of([file])[f"study/{file}"]
    assert list(got) == list(STORED[f"study/{file}"])
