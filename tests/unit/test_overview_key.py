"""study.rrd's up-to-date key (pipeline/overview_key.py): the code is the package, walked.

The key must change with anything study.rrd is made of -- the installed package's source (any
file, a new one included: no hand-kept list to forget it in), the versions, the data shown -- and
stay the same otherwise (a compiled .pyc, where the package lies).
"""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline import overview_key as ok
from pipeline.runner import OverviewOptions
from pipeline.store import StudyLayout


@pytest.fixture
def package(tmp_path, monkeypatch):
    """A copy of the installed package that the key digests instead of the real one."""
    copy = tmp_path / "site" / "pipeline"
    shutil.copytree(ok.PACKAGE_ROOT, copy, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(ok, "PACKAGE_ROOT", copy)
    ok.code_digest.cache_clear()
    yield copy
    ok.code_digest.cache_clear()


def key_of(layout, table=None, colours=(0.25, 0.75), properties=None, options=OverviewOptions()):
    table = table if table is not None else pd.DataFrame({"run_id": ["a", "b"], "status": ["ok", "ok"],
                                                          "max_pressure_pa": [3.0e5, 3.5e5]})
    return ok.overview_key("s", properties or {"design": "sobol", "seed": 1}, options, False, False, table,
                           list(table.run_id), list(colours), {}, layout)


def fresh_key(layout) -> str:
    ok.code_digest.cache_clear()
    return key_of(layout)


def test_an_edit_or_a_new_file_anywhere_in_the_package_makes_the_overview_stale(package, tmp_path):
    layout = StudyLayout(tmp_path / "study")
    first = fresh_key(layout)
    assert fresh_key(layout) == first

    (package / "recording" / "extra.py").write_text("X = 1\n")          # a module the recording may grow
    second = fresh_key(layout)
    assert second != first
    viewer = package / "recording" / "viewer.py"                          # in no list of the old key
    viewer.write_text(viewer.read_text() + "\n# edited\n")
    third = fresh_key(layout)
    assert third != second
    (package / "execution").mkdir(exist_ok=True)                          # a package moved into a new folder
    (package / "execution" / "moved.py").write_text("Y = 2\n")
    assert fresh_key(layout) != third


def test_what_is_no_source_does_not_change_the_key(package, tmp_path):
    layout = StudyLayout(tmp_path / "study")
    first = fresh_key(layout)
    cache = package / "recording" / "__pycache__"
    cache.mkdir()
    (cache / "writing.cpython-311.pyc").write_bytes(b"\x00compiled")
    (package / "notes.txt").write_text("not code\n")
    assert fresh_key(layout) == first
    moved = tmp_path / "elsewhere" / "pipeline"                           # the same package installed elsewhere
    shutil.copytree(package, moved)
    assert ok.package_digest(moved) == ok.package_digest(package)


@pytest.mark.parametrize("what", ["model", "vdop-doe", "rerun-sdk", "pandas", "pyarrow"])
def test_another_version_makes_the_overview_stale(package, tmp_path, monkeypatch, what):
    layout = StudyLayout(tmp_path / "study")
    first = fresh_key(layout)
    if what == "model":
        monkeypatch.setattr(ok, "MODEL_VERSION", ok.MODEL_VERSION + "-next")
    else:
        real = ok._version
        monkeypatch.setattr(ok, "_version", lambda name: real(name) + ("-next" if name == what else ""))
    assert fresh_key(layout) != first


def test_the_key_follows_the_data_shown(tmp_path):
    layout = StudyLayout(tmp_path / "study")
    base = key_of(layout)
    table = pd.DataFrame({"run_id": ["a", "b"], "status": ["ok", "ok"], "max_pressure_pa": [3.0e5, 3.5e5]})
    assert key_of(layout, table.copy()) == base
    changed = table.copy()
    changed.loc[1, "max_pressure_pa"] = np.nextafter(3.5e5, np.inf)     # one value, by one ulp
    assert key_of(layout, changed) != base
    assert key_of(layout, table.astype({"max_pressure_pa": "float32"})) != base
    assert key_of(layout, colours=(0.25, 0.5)) != base
    assert key_of(layout, properties={"design": "sobol", "seed": 2}) != base
    assert key_of(layout, options=OverviewOptions(max_runs=10)) != base


def test_a_key_kept_is_trusted_only_for_the_same_study_rrd(tmp_path):
    layout = StudyLayout(tmp_path)
    layout.study_rrd.write_bytes(b"rrd")
    ok.keep_overview_key(layout, "k1", "2 runs overlaid")
    assert ok.unchanged_overview(layout, "k1") == "2 runs overlaid"
    assert ok.unchanged_overview(layout, "k2") is None
    layout.study_rrd.write_bytes(b"another rrd")                          # replaced by hand
    assert ok.unchanged_overview(layout, "k1") is None
