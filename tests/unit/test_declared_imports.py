"""CI's check that every import of model/ and pipeline/ is declared (.ci/bare_install_check.py):
a fake project's undeclared imports are found, line by line, and the project itself has none."""
from __future__ import annotations

import importlib.util
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _checker():
    spec = importlib.util.spec_from_file_location("bare_install_check", ROOT / ".ci" / "bare_install_check.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module          # its dataclass looks itself up there
    spec.loader.exec_module(module)
    return module


check = _checker()

PYPROJECT = """\
[project]
name = "fake"
version = "1"
dependencies = ["numpy>=2.0", "PyYAML>=6"]

[project.optional-dependencies]
dask = ["dask[distributed]>=2024.1"]

[tool.setuptools.packages.find]
include = ["fakepkg", "fakepkg.*"]
"""

SOURCE = """\
from __future__ import annotations

import os
import json.decoder
from typing import TYPE_CHECKING

import numpy as np
import yaml
from fakepkg import sub
from . import sub as again

import pytest

if TYPE_CHECKING:
    import pandas

import dask


def lazy():
    import dask
    import notinstalled_zzz
    from yaml import safe_load


class Table:
    import pyarrow
"""


def _fake_project(tmp_path: Path) -> Path:
    (tmp_path / "pyproject.toml").write_text(PYPROJECT)
    package = tmp_path / "fakepkg"
    package.mkdir()
    (package / "__init__.py").write_text(SOURCE)
    (package / "sub.py").write_text("import numpy\n")
    return tmp_path


# what a fake environment installs: the import names of its distributions (dask left out, as
# in an environment without the extra)
INSTALLED = {"numpy": ["numpy"], "yaml": ["PyYAML"], "pytest": ["pytest"], "pandas": ["pandas"],
             "pyarrow": ["pyarrow"]}


def test_undeclared_imports_are_found(tmp_path):
    root = _fake_project(tmp_path)
    lines = check.undeclared(root, packages=("fakepkg",), distributions=INSTALLED)
    lines_by_module = {line.split(": import ")[1].split(":")[0]: line for line in lines}
    # pytest: installed, not declared; pandas: under TYPE_CHECKING, declared nowhere; dask at
    # module level: only an optional extra; notinstalled_zzz: provided by nothing; pyarrow in a
    # class body: run on import, not declared
    assert set(lines_by_module) == {"pytest", "pandas", "dask", "notinstalled_zzz", "pyarrow"}
    source_lines = SOURCE.splitlines()
    for module, line in lines_by_module.items():
        where = line.split(": import ")[0]
        path, number = where.rsplit(":", 1)
        assert path == "fakepkg/__init__.py"
        assert module in source_lines[int(number) - 1]
    assert "runtime dependency" in lines_by_module["dask"]
    assert sum("import dask" in line for line in lines) == 1        # the lazy one is the extra's


def test_a_declared_import_clears_its_finding(tmp_path):
    root = _fake_project(tmp_path)
    (root / "pyproject.toml").write_text(PYPROJECT.replace('"PyYAML>=6"', '"PyYAML>=6", "pytest", "pyarrow"'))
    lines = check.undeclared(root, packages=("fakepkg",), distributions=INSTALLED)
    assert not any("import pytest" in line or "import pyarrow" in line for line in lines)


def test_requirement_names_are_normalised():
    assert check.requirement_name("dask[distributed]>=2024.1") == "dask"
    assert check.requirement_name("rerun-sdk==0.41.*") == "rerun-sdk"
    assert check.requirement_name("PyYAML >= 6") == "pyyaml"
    assert check.normalise("rerun_sdk") == check.normalise("Rerun.SDK") == "rerun-sdk"


def test_the_project_declares_what_it_imports():
    assert check.undeclared(ROOT) == []


def test_modules_lists_every_source_file():
    names = check.modules(ROOT)
    assert "pipeline.cli" in names and "model" in names and "pipeline.analysis" in names
    assert len(names) == len(list((ROOT / "model").rglob("*.py"))) + len(list((ROOT / "pipeline").rglob("*.py")))
