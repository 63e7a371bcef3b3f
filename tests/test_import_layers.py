"""src/ is layered (issue 20): no import circle between modules or between packages, counting
imports made inside functions too (a function-level import can hide a circle), and no module
over 500 lines. The same graph `python tests/test_import_layers.py` prints, floor by floor."""

from __future__ import annotations

import sys
from pathlib import Path

from test_files_layout import _cycle, _imports

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = SRC / "rlfd_cli"


def _module_of(path: Path) -> str:
    parts = path.relative_to(SRC).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_of(p): p for p in PACKAGE.rglob("*.py")}


def _target(imported: str) -> str | None:
    """The rlfd_cli module an imported name lives in (a module, or a name of one)."""
    while imported and imported not in MODULES:
        imported = imported.rpartition(".")[0]
    return imported or None


def module_graph() -> dict[str, set[str]]:
    """rlfd_cli module -> the rlfd_cli modules it imports, anywhere in it (a package's
    ``__init__`` is left out as a target: importing ``a.b`` runs it, but it imports nothing)."""
    graph: dict[str, set[str]] = {}
    for name, path in MODULES.items():
        deps = {_target(imported) for imported, _ in _imports(path)}
        graph[name] = {d for d in deps if d and d != name and d != "rlfd_cli"
                       and MODULES[d].name != "__init__.py"}
    return graph


def room(module: str) -> str:
    """The package a module sits in (``rlfd_cli.files.spec`` -> ``files``), or the module's
    own name for a top-level module (``rlfd_cli.geometry`` -> ``geometry``)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def room_graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for module, deps in module_graph().items():
        graph.setdefault(room(module), set()).update(room(d) for d in deps)
    return {r: deps - {r} for r, deps in graph.items()}


def floors(graph: dict[str, set[str]]) -> dict[str, int]:
    """Floor 1: imports nothing of the graph; floor n: the highest it imports is n - 1."""
    out: dict[str, int] = {}

    def floor(node: str) -> int:
        if node not in out:
            out[node] = 1 + max((floor(d) for d in graph[node]), default=0)
        return out[node]

    for node in graph:
        floor(node)
    return out


def test_no_circle_between_modules() -> None:
    assert _cycle(module_graph()) is None, _cycle(module_graph())


def test_no_circle_between_packages() -> None:
    """So every import runs down a floor: report above workflow above sim above robot above
    files and control, above model, above task and the ground modules."""
    assert _cycle(room_graph()) is None, _cycle(room_graph())


def test_no_module_over_500_lines() -> None:
    long = {name: n for name, path in MODULES.items()
            if (n := len(path.read_text(encoding="utf-8").splitlines())) > 500}
    assert long == {}


def test_the_graph_sees_function_level_imports() -> None:
    graph = module_graph()
    # rlfd_cli.commands.fit imports rlfd_cli.workflow.fitting inside its function only
    assert "rlfd_cli.workflow.fitting" in graph["rlfd_cli.commands.fit"]
    assert room("rlfd_cli.files.spec") == "files" and room("rlfd_cli.geometry") == "geometry"


if __name__ == "__main__":
    rooms = room_graph()
    by_floor = floors(rooms)
    for level in sorted(set(by_floor.values()), reverse=True):
        for name in sorted(r for r, f in by_floor.items() if f == level):
            print(f"floor {level:2d}  {name:12s} -> {', '.join(sorted(rooms[name])) or '-'}")
    sys.exit(0)
