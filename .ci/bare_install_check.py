"""CI: prove that ``pip install -e .`` alone (the declared runtime dependencies, no test extras)
is a complete install.  Run it with the bare environment's interpreter, from anywhere::

    .venv-bare/bin/python .ci/bare_install_check.py [--skip-study]

1. every import in model/ and pipeline/ is the standard library, the project, or a declared
   dependency of pyproject.toml (a module-level import: a runtime dependency; one inside a
   function or under ``if TYPE_CHECKING``: also an optional extra's), the distributions mapped
   to their import names by :func:`importlib.metadata.packages_distributions`;
2. every module of model/ and pipeline/ imports;
3. ``vdop-doe <command> --help`` runs for every command of the app (listed from the app);
4. the README's first command, ``vdop-doe run configs/springs.yaml``, in a temporary copy of
   configs/, ends with its 7 runs ok and ``study.rrd`` written.

Exit 0 when all hold, 1 with one line per finding otherwise.
"""
from __future__ import annotations

import argparse
import ast
import importlib
import importlib.metadata
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("model", "pipeline")
STUDY_RUNS = 7          # configs/springs.yaml: one-at-a-time over two factors of four levels


@dataclass(frozen=True)
class Found:
    """An import of ``module`` at ``path``:``line``; ``lazy`` when not run on import (in a
    function, or under ``if TYPE_CHECKING``)."""

    path: Path
    line: int
    module: str
    lazy: bool


def normalise(dist: str) -> str:
    """A distribution's name as PEP 503 compares them (``PyYAML`` == ``pyyaml``, ``rerun_sdk`` == ``rerun-sdk``)."""
    return re.sub(r"[-_.]+", "-", dist).lower()


def requirement_name(spec: str) -> str:
    """``numpy`` of ``numpy>=2.0``, ``dask`` of ``dask[distributed]>=2024.1``."""
    return normalise(re.split(r"[\s\[<>=!~;(]", spec.strip(), maxsplit=1)[0])


def declared(pyproject: Path) -> tuple[set[str], set[str], set[str]]:
    """(runtime distributions, optional extras' distributions, the project's own packages) of a
    pyproject.toml, the names normalised."""
    data = tomllib.loads(pyproject.read_text())
    project = data["project"]
    runtime = {requirement_name(s) for s in project.get("dependencies", [])}
    extras = {requirement_name(s) for specs in project.get("optional-dependencies", {}).values() for s in specs}
    include = data.get("tool", {}).get("setuptools", {}).get("packages", {}).get("find", {}).get("include", [])
    own = {name.split(".")[0] for name in include} or set(PACKAGES)
    return runtime, extras, own


def imports_of(path: Path) -> list[Found]:
    """Every absolute import of a source file, with whether it runs when the module is imported."""
    tree = ast.parse(path.read_text(), filename=str(path))
    found: list[Found] = []

    def visit(node: ast.AST, lazy: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.Import):
                found.extend(Found(path, child.lineno, alias.name, lazy) for alias in child.names)
            elif isinstance(child, ast.ImportFrom) and child.level == 0 and child.module:
                found.append(Found(path, child.lineno, child.module, lazy))
            elif isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                visit(child, True)
            elif isinstance(child, ast.If) and _type_checking(child.test):
                for stmt in child.body:
                    visit(ast.Module(body=[stmt], type_ignores=[]), True)
                for stmt in child.orelse:
                    visit(ast.Module(body=[stmt], type_ignores=[]), lazy)
            else:
                visit(child, lazy)

    visit(tree, False)
    return found


def _type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def undeclared(root: Path, packages: tuple[str, ...] = PACKAGES,
               distributions: dict[str, list[str]] | None = None) -> list[str]:
    """One line per import under ``root``'s ``packages`` that pyproject.toml does not declare.

    ``distributions`` maps an import name to the distributions that provide it (default: this
    environment's :func:`importlib.metadata.packages_distributions`).  A lazy import of a name no
    installed distribution provides passes when an optional extra is of that name (``dask``, not
    installed without the extra)."""
    runtime, extras, own = declared(root / "pyproject.toml")
    provides = importlib.metadata.packages_distributions() if distributions is None else distributions
    stdlib = set(sys.stdlib_module_names)
    lines = []
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            for imp in imports_of(path):
                top = imp.module.split(".")[0]
                if top in stdlib or top in own or top == "__future__":
                    continue
                dists = {normalise(d) for d in provides.get(top, [])}
                allowed = runtime | extras if imp.lazy else runtime
                if dists & allowed or (imp.lazy and not dists and normalise(top) in extras):
                    continue
                where = f"{path.relative_to(root)}:{imp.line}"
                what = (f"distribution {', '.join(sorted(dists))}" if dists else "no installed distribution")
                kind = "a runtime dependency" if not imp.lazy else "a dependency or an optional extra"
                lines.append(f"{where}: import {imp.module}: {what}, not declared in pyproject.toml as {kind}")
    return lines


def modules(root: Path, packages: tuple[str, ...] = PACKAGES) -> list[str]:
    """The dotted names of every module of ``packages`` (``__main__`` modules left out)."""
    names = []
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            if parts[-1] == "__main__":
                continue
            names.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return names


def import_all(root: Path) -> list[str]:
    lines = []
    for name in modules(root):
        try:
            importlib.import_module(name)
        except Exception as err:  # noqa: BLE001 - each failure is a finding
            lines.append(f"import {name}: {type(err).__name__}: {err}")
    return lines


def _command_line() -> list[str]:
    """``vdop-doe`` of this interpreter's environment (the console script pip installed)."""
    script = Path(sys.executable).parent / "vdop-doe"
    return [str(script)] if script.exists() else [sys.executable, "-m", "pipeline.cli"]


def helps() -> tuple[list[str], int]:
    """``vdop-doe <command> --help`` for every command the app has (and ``vdop-doe --help``)."""
    import typer.main

    from pipeline.cli import app

    commands = sorted(typer.main.get_command(app).commands)

    def one(args: list[str]) -> str | None:
        done = subprocess.run([*_command_line(), *args, "--help"], capture_output=True, text=True, timeout=120)
        if done.returncode == 0 and "Usage" in done.stdout:
            return None
        tail = (done.stderr.strip().splitlines() or ["(no output)"])[-1]
        return f"vdop-doe {' '.join(args)} --help: exit {done.returncode}: {tail}"

    with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:      # each is a fresh interpreter
        lines = [line for line in pool.map(one, [[], *([name] for name in commands)]) if line]
    return lines, len(commands)


def study(root: Path) -> list[str]:
    """The README's first command in a temporary copy of configs/: 7 runs ok, study.rrd."""
    import pandas as pd

    with tempfile.TemporaryDirectory(prefix="vdop-bare-") as tmp:
        shutil.copytree(root / "configs", Path(tmp) / "configs")
        done = subprocess.run([*_command_line(), "run", "configs/springs.yaml"], cwd=tmp,
                              capture_output=True, text=True, timeout=1200)
        folder = Path(tmp) / "results" / "springs"
        if done.returncode != 0:
            tail = " | ".join((done.stderr.strip() or done.stdout.strip()).splitlines()[-3:])
            return [f"vdop-doe run configs/springs.yaml: exit {done.returncode}: {tail}"]
        lines = []
        runs = pd.read_parquet(folder / "runs.parquet")
        ok = int((runs["status"] == "ok").sum())
        if len(runs) != STUDY_RUNS or ok != STUDY_RUNS:
            lines.append(f"vdop-doe run configs/springs.yaml: {ok} ok of {len(runs)} run(s); expected {STUDY_RUNS} ok")
        rrd = folder / "study.rrd"
        if not rrd.is_file() or rrd.stat().st_size == 0:
            lines.append(f"vdop-doe run configs/springs.yaml: no study.rrd written in {folder}")
        return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=ROOT, help="the project's folder")
    parser.add_argument("--skip-study", action="store_true", help="leave out step 4 (the study)")
    args = parser.parse_args(argv)
    root = args.root.resolve()
    sys.path.insert(0, str(root))
    findings = []
    for step, check in [("declared imports", lambda: undeclared(root)), ("every module imports", lambda: import_all(root))]:
        t0 = time.perf_counter()
        found = check()
        findings += found
        print(f"bare install: {step}: {'ok' if not found else f'{len(found)} finding(s)'} "
              f"({time.perf_counter() - t0:.1f} s)", flush=True)
    t0 = time.perf_counter()
    found, n = helps()
    findings += found
    print(f"bare install: --help of {n} command(s): {'ok' if not found else f'{len(found)} finding(s)'} "
          f"({time.perf_counter() - t0:.1f} s)", flush=True)
    if not args.skip_study:
        t0 = time.perf_counter()
        found = study(root)
        findings += found
        print(f"bare install: vdop-doe run configs/springs.yaml: {'ok' if not found else 'failed'} "
              f"({time.perf_counter() - t0:.1f} s)", flush=True)
    for line in findings:
        print(f"bare install: {line}", file=sys.stderr)
    return 1 if findings else 0


if __name__ == "__main__":
    sys.exit(main())
