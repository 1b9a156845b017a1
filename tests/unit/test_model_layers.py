"""The layers of model/: every import at the top of its module, no import circle, the documented order.

Read from the sources with ``ast`` (nothing is imported), so the check holds whatever the import
system happens to have loaded.  :data:`LAYERS` is the documented order, bottom to top: a module
imports only modules of lower layers, or of its own layer listed before it.  A new module of the
model must be placed in it.
"""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

MODEL = Path(__file__).resolve().parents[2] / "model"

# bottom to top (docs/architecture.md)
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("equations, names", ("kernels", "stops", "names")),
    ("parameters, solver options", ("params", "integration")),
    ("pump, scenario", ("geometry", "profiles", "scenario")),
    ("kernel constants of a pump", ("constants",)),
    ("compiled kernels (numba)", ("compiled.kernels_jit", "compiled.linalg", "compiled.points",
                                  "compiled.equilibria", "metrics")),
    ("system", ("system",)),
    ("statics", ("steady", "stability")),
    ("integrators", ("solver", "compiled.radau", "compiled.events", "compiled.driver")),
    ("entry points", ("simulate", "fast", "precompile")),
)
# what the pipeline may import for names and options without loading numba or scipy
LIGHT_LAYERS = ("equations, names", "parameters, solver options", "pump, scenario", "kernel constants of a pump")
HEAVY = ("numba", "scipy")


def _modules() -> dict[str, ast.Module]:
    """Dotted name under model (``compiled.driver``; a package by its own name, the model's own by
    "") -> parsed source."""
    found = {}
    for path in sorted(MODEL.rglob("*.py")):
        parts = path.relative_to(MODEL).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        found[".".join(parts)] = ast.parse(path.read_text(), str(path))
    return found


def _packages() -> set[str]:
    return {".".join(p.parent.relative_to(MODEL).parts) for p in MODEL.rglob("__init__.py")}


def _targets(name: str, node: ast.stmt, modules, packages) -> set[str]:
    """The model modules (not packages) that an import statement of module ``name`` names."""
    if isinstance(node, ast.Import):
        stems = [alias.name.split(".")[1:] for alias in node.names if alias.name.split(".")[0] == "model"]
        return {".".join(s) for s in stems if ".".join(s) in modules and ".".join(s) not in packages}
    if node.level:
        package = name.split(".") if name in packages else name.split(".")[:-1]
        package = [p for p in package if p]
        base = package[:len(package) - (node.level - 1)]
        stem = base + (node.module.split(".") if node.module else [])
    elif node.module and node.module.split(".")[0] == "model":
        stem = node.module.split(".")[1:]
    else:
        return set()
    out = set()
    for alias in node.names:
        sub = ".".join(stem + [alias.name])
        if sub in modules and sub not in packages:
            out.add(sub)                      # from . import kernels; from .compiled import driver
        elif ".".join(stem) in modules and ".".join(stem) not in packages:
            out.add(".".join(stem))           # from .kernels import rhs
    return out


def _imports_of(modules: dict) -> dict[str, set[str]]:
    """Module -> the model modules it imports, anywhere in it (a deferred import is an edge too)."""
    packages = _packages()
    return {name: {t for node in ast.walk(tree) if isinstance(node, (ast.Import, ast.ImportFrom))
                   for t in _targets(name, node, modules, packages)}
            for name, tree in modules.items()}


def _rank() -> dict[str, tuple[int, int]]:
    return {module: (layer, position) for layer, (_, members) in enumerate(LAYERS)
            for position, module in enumerate(members)}


def test_every_import_is_at_the_top_of_its_module():
    """No import inside a function, class, loop or condition, and none after the module's code starts."""
    misplaced = []
    for name, tree in _modules().items():
        top = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)) and node not in top:
                misplaced.append(f"model/{name.replace('.', '/') or '__init__'}.py:{node.lineno}")
        body = [n for n in tree.body if not (isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant))]
        first_code = next((i for i, n in enumerate(body) if not isinstance(n, (ast.Import, ast.ImportFrom))),
                          len(body))
        misplaced += [f"model/{name.replace('.', '/')}.py:{n.lineno} (after code)" for n in body[first_code:]
                      if isinstance(n, (ast.Import, ast.ImportFrom))]
    assert misplaced == []


def test_every_module_has_a_layer_and_the_packages_import_nothing():
    modules = _modules()
    packages = _packages()
    assert sorted(set(modules) - packages) == sorted(_rank())
    for name in packages:   # an __init__ importing its modules would tie every layer of the package together
        assert not [n for n in modules[name].body if isinstance(n, (ast.Import, ast.ImportFrom))
                    and not (isinstance(n, ast.ImportFrom) and n.module == "__future__")], name


def test_the_import_graph_has_no_cycle():
    graph = _imports_of(_modules())
    state: dict[str, int] = {}

    def visit(node, path):
        if state.get(node) == 1:
            pytest.fail("import circle: " + " -> ".join(path[path.index(node):] + [node]))
        if state.get(node) == 2:
            return
        state[node] = 1
        for target in sorted(graph.get(node, ())):
            visit(target, path + [node])
        state[node] = 2

    for node in sorted(graph):
        visit(node, [])


def test_each_module_imports_only_lower_layers():
    rank = _rank()
    wrong = [f"{name} ({LAYERS[rank[name][0]][0]}) imports {target} ({LAYERS[rank[target][0]][0]})"
             for name, targets in _imports_of(_modules()).items() if name in rank
             for target in sorted(targets) if rank[target] >= rank[name]]
    assert wrong == []


@pytest.mark.parametrize("layer", LIGHT_LAYERS)
def test_the_light_layers_import_neither_numba_nor_scipy(layer):
    """The parameters, profiles, kernels and solver options stay cheap to import (a study's run ids,
    its manifest, the CLI's names); they import only lower light layers, so this holds transitively."""
    modules = _modules()
    members = dict(LAYERS)[layer]
    heavy = []
    for name in members:
        for node in modules[name].body:
            if isinstance(node, ast.Import):
                heavy += [f"{name}: {a.name}" for a in node.names if a.name.split(".")[0] in HEAVY]
            elif isinstance(node, ast.ImportFrom) and not node.level and node.module.split(".")[0] in HEAVY:
                heavy.append(f"{name}: {node.module}")
    assert heavy == []


def test_the_parser_resolves_relative_and_absolute_imports():
    """The resolution above finds what it looks for (a checker that resolved nothing would pass)."""
    modules = {"": None, "compiled": None, "kernels": None, "system": None, "compiled.driver": None,
               "compiled.radau": None}
    packages = {"", "compiled"}

    def targets(name, source):
        return _targets(name, ast.parse(source).body[0], modules, packages)

    assert targets("system", "from . import kernels") == {"kernels"}
    assert targets("system", "from .kernels import rhs") == {"kernels"}
    assert targets("system", "from .compiled import driver") == {"compiled.driver"}
    assert targets("compiled.driver", "from .. import kernels") == {"kernels"}
    assert targets("compiled.driver", "from ..system import PumpSystem") == {"system"}
    assert targets("compiled.driver", "from .radau import _fun") == {"compiled.radau"}
    assert targets("system", "from model.compiled.radau import _fun") == {"compiled.radau"}
    assert targets("system", "import model.kernels") == {"kernels"}
    assert targets("system", "import numpy") == set()
    assert targets("system", "from . import MODEL_VERSION") == set()
    assert _imports_of(_modules())["compiled.driver"] >= {"system", "compiled.radau", "integration"}


def test_importing_the_light_layers_loads_neither_numba_nor_scipy():
    """What the study's process imports for names, options and scenarios (run ids, the manifest)
    leaves the solvers' libraries to the workers: checked by the import system, in a fresh process."""
    light = [f"model.{m}" for layer in LIGHT_LAYERS for m in dict(LAYERS)[layer]]
    code = f"import sys; import {', '.join(light)}; print(sorted(m for m in {HEAVY!r} if m in sys.modules))"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                          cwd=MODEL.parent)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["[]"]


def test_simulate_runs_each_solver_the_scenario_names():
    from model import scenario, simulate

    assert tuple(simulate.SOLVERS) == scenario.SOLVER_NAMES == tuple(scenario.DEFAULT_OPTIONS)
