"""The package's layering: every import runs down the floors of docs/runtime.md ("Layers"), none runs up, and
the import graph has no cycle. Imports are read from the source (``ast``): module-level, inside functions
(lazy) and under ``TYPE_CHECKING`` alike, so a lazy or typing-only import up the house fails too."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import pcmp_torch

ROOT = Path(pcmp_torch.__file__).parent

# lowest first; a module may import modules of its own floor or below. A package's name stands for every
# module in it. The package's __init__ (the public face, re-exporting) is left out.
FLOORS: list[tuple[str, ...]] = [
    ("_checks", "_config", "_progress", "robots", "package_cache", "checkpoint"),
    ("kernels", "harmonic_lock", "frequency_loop", "control", "safety", "faults", "sim"),
    ("oscillator", "dmp", "torque", "signals"),
    ("primitive", "tasks", "learn"),
    ("fused", "fast"),
    ("presets",),
    ("runtime",),
    ("experiments",),
    ("deploy", "cli", "_cli_choices", "__main__"),
]
# the paper's studies are imported by themselves and by the command line only
EXPERIMENT_USERS = ("experiments", "cli")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(p): p for p in ROOT.rglob("*.py")}


def _imports(name: str) -> set[str]:
    """The pcmp_torch modules that module ``name`` imports anywhere in its source."""
    path = MODULES[name]
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "pcmp_torch":
                continue
            for alias in node.names:  # ``from package import module`` names a module
                found.add(f"{target}.{alias.name}" if f"{target}.{alias.name}" in MODULES else target)
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.split(".")[0] == "pcmp_torch"}
    return found - {name}


def _room(name: str) -> str:
    """The first component below ``pcmp_torch`` (``pcmp_torch.runtime.batched`` -> ``runtime``)."""
    return name.split(".")[1] if "." in name else ""


def _floor(name: str) -> int:
    for level, rooms in enumerate(FLOORS):
        if _room(name) in rooms:
            return level
    raise AssertionError(f"{name}: on no floor of tests/test_layering.py FLOORS (add it where it belongs)")


GRAPH = {name: _imports(name) for name in MODULES if name != "pcmp_torch"}


@pytest.mark.parametrize("name", sorted(GRAPH))
def test_every_module_is_on_a_floor_and_imports_only_down(name):
    up = sorted(t for t in GRAPH[name] if t != "pcmp_torch" and _floor(t) > _floor(name))
    assert not up, f"{name} (floor {_floor(name)}) imports up: {up}"
    assert "pcmp_torch" not in GRAPH[name] or _room(name) in ("cli", "__main__"), f"{name} imports the package face"


def test_only_the_studies_and_the_cli_import_the_studies():
    users = sorted(n for n, deps in GRAPH.items() if any(_room(d) == "experiments" for d in deps))
    assert all(_room(n) in EXPERIMENT_USERS for n in users), users


def test_the_import_graph_has_no_cycle():
    state: dict[str, int] = {}  # 1: on the current path, 2: done

    def visit(name: str, path: list[str]) -> None:
        state[name] = 1
        for dep in sorted(GRAPH.get(name, ())):
            if state.get(dep) == 1:
                raise AssertionError("import cycle: " + " -> ".join([*path[path.index(dep):], dep]))
            if dep in GRAPH and not state.get(dep):
                visit(dep, [*path, dep])
        state[name] = 2

    for name in sorted(GRAPH):
        if not state.get(name):
            visit(name, [name])


def test_the_reader_sees_lazy_and_typing_only_imports():
    """The source reader finds an import inside a function and one under ``TYPE_CHECKING`` (which
    ``sys.modules`` after an import would not show): the graph above is not vacuous."""
    assert "pcmp_torch.runtime.batched" in GRAPH["pcmp_torch.runtime.sweep"]  # a lazy import, inside a function
    assert "pcmp_torch.tasks" in GRAPH["pcmp_torch.runtime.runner"]  # under TYPE_CHECKING
    assert _floor("pcmp_torch.experiments.swing") > _floor("pcmp_torch.runtime.runner")
