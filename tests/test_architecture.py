"""The layering of the package: no import cycles, and the core never imports a driver or the
simulator.

Imports are read from the source (every ``import`` statement, also inside functions, so a
lazy import counts), with ``trees/`` and ``drivers/`` under their installed names.
Imports guarded by ``if TYPE_CHECKING:`` are left out of the cycle check (they never run)
but count for the layering.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {"bt_insert": ROOT / "bt_insert", "bt_insert.trees": ROOT / "trees"}
PACKAGES["bt_insert.drivers"] = ROOT / "drivers"

OUTER = ("bt_insert.cli", "bt_insert.eval", "bt_insert.factory", "bt_insert.testing")
"""Modules above the core: they may build cells and import the simulator or drivers."""
SIM = "bt_insert.sim"
DRIVERS = "bt_insert.drivers"
CODECS = ("bt_insert.drivers.rft_protocol", "bt_insert.drivers.melfa_protocol")
"""Wire codecs the simulator speaks: its devices talk to the real drivers."""


def _modules() -> dict[str, Path]:
    modules: dict[str, Path] = {}
    for package, folder in PACKAGES.items():
        for path in folder.rglob("*.py"):
            if "scenes" in path.parts:
                continue
            parts = list(path.relative_to(folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            modules[".".join([package, *parts])] = path
    return modules


MODULES = _modules()


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(module: str) -> Iterator[tuple[str, bool]]:
    """Every bt_insert module ``module`` imports, with whether the import only type-checks."""
    path = MODULES[module]
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    tree = ast.parse(path.read_text(encoding="utf-8"))
    guarded: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and _is_type_checking(node):
            guarded.update(id(child) for inner in node.body for child in ast.walk(inner))
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base]) if base else ".".join(anchor)
            # ``from package import submodule`` depends on the submodule, not on the package.
            names = [
                f"{base}.{alias.name}" if f"{base}.{alias.name}" in MODULES else base
                for alias in node.names
            ]
        for name in names:
            while name and name not in MODULES:
                name = name.rpartition(".")[0]
            if name and name != module:
                yield name, id(node) in guarded


def _under(module: str, prefixes: str | tuple[str, ...]) -> bool:
    prefixes = (prefixes,) if isinstance(prefixes, str) else prefixes
    return any(module == p or module.startswith(p + ".") for p in prefixes)


def test_the_module_list_is_complete() -> None:
    assert {"bt_insert.cell", "bt_insert.sim.cell", "bt_insert.drivers.rft"} <= set(MODULES)


def test_no_import_cycles() -> None:
    graph = {m: sorted({name for name, typing in _imports(m) if not typing}) for m in MODULES}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in graph[node]:
            if state.get(nxt) == 1:
                cycle = [*stack[stack.index(nxt) :], nxt]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = 2

    for module in sorted(graph):
        if module not in state:
            visit(module)


@pytest.mark.parametrize(
    "module", sorted(m for m in MODULES if not _under(m, (*OUTER, SIM, DRIVERS)))
)
def test_the_core_imports_neither_drivers_nor_the_simulator(module: str) -> None:
    bad = sorted({name for name, _ in _imports(module) if _under(name, (*OUTER, SIM, DRIVERS))})
    assert not bad, f"{module} imports {bad}"


@pytest.mark.parametrize("module", sorted(m for m in MODULES if _under(m, SIM)))
def test_the_simulator_uses_the_wire_codecs_and_no_driver(module: str) -> None:
    bad = sorted(
        {
            n
            for n, _ in _imports(module)
            if (_under(n, DRIVERS) and n not in CODECS) or _under(n, OUTER)
        }
    )
    assert not bad, f"{module} imports {bad}"


@pytest.mark.parametrize("module", sorted(m for m in MODULES if _under(m, DRIVERS)))
def test_drivers_do_not_import_the_simulator(module: str) -> None:
    bad = sorted({n for n, _ in _imports(module) if _under(n, (SIM, *OUTER))})
    assert not bad, f"{module} imports {bad}"


def test_rft_model_names_match_the_codec() -> None:
    from bt_insert.config import RFT_MODELS
    from bt_insert.drivers.rft_protocol import MODEL_SCALES

    assert set(RFT_MODELS) == set(MODEL_SCALES)
