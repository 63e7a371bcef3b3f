"""files/ owns the session format and is layered: one spec, no import circle, no h5py
outside it, modules of at most 500 lines, and a format document generated from the spec."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from rlfd_cli.files import spec, spec_doc

SRC = Path(__file__).resolve().parents[1] / "src" / "rlfd_cli"
FILES = SRC / "files"
DOC = Path(__file__).resolve().parents[1] / "docs" / "session-format.md"


def _imports(path: Path) -> list[tuple[str, bool]]:
    """(module imported, at module level) for every rlfd_cli import in ``path``."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    top = {id(node) for node in tree.body}
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith(
                "rlfd_cli"):
            names = [f"{node.module}.{a.name}" for a in node.names]
            found += [(n, id(node) in top) for n in [node.module, *names]]
        elif isinstance(node, ast.Import):
            found += [(a.name, id(node) in top) for a in node.names
                      if a.name.startswith("rlfd_cli")]
    return found


def files_graph() -> dict[str, set[str]]:
    """files/ module -> the files/ modules it imports (anywhere in it)."""
    modules = {p.stem for p in FILES.glob("*.py") if p.stem != "__init__"}
    graph: dict[str, set[str]] = {}
    for name in modules:
        deps = set()
        for imported, _ in _imports(FILES / f"{name}.py"):
            parts = imported.split(".")
            if parts[:2] == ["rlfd_cli", "files"] and len(parts) > 2 and parts[2] in modules:
                deps.add(parts[2])
        graph[name] = deps - {name}
    return graph


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for dep in sorted(graph[node]):
            if state.get(dep) == 1:
                return [*stack[stack.index(dep):], dep]
            if dep not in state and (found := visit(dep)):
                return found
        state[node] = 2
        stack.pop()
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_no_import_circle_among_files_modules() -> None:
    assert _cycle(files_graph()) is None, _cycle(files_graph())


def test_the_circle_finder_finds_a_circle() -> None:
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_files_modules_import_each_other_only_at_module_level() -> None:
    """A function-level import between files/ modules would hide a circle."""
    late = [(p.name, imported) for p in FILES.glob("*.py") for imported, top in _imports(p)
            if imported.startswith("rlfd_cli.files") and not top]
    assert late == []


def test_no_h5py_outside_files() -> None:
    users = [str(p.relative_to(SRC)) for p in SRC.rglob("*.py")
             if p.parent != FILES and any(
                 isinstance(n, ast.Import | ast.ImportFrom)
                 and ("h5py" in [a.name.split(".")[0] for a in n.names]
                      or (isinstance(n, ast.ImportFrom) and (n.module or "").startswith("h5py")))
                 for n in ast.walk(ast.parse(p.read_text(encoding="utf-8"))))]
    assert users == []


@pytest.mark.parametrize("path", sorted(FILES.glob("*.py")), ids=lambda p: p.name)
def test_files_modules_are_at_most_500_lines(path: Path) -> None:
    assert len(path.read_text(encoding="utf-8").splitlines()) <= 500


def test_the_format_document_holds_what_the_spec_generates() -> None:
    text = DOC.read_text(encoding="utf-8")
    assert spec_doc.replace_block(text) == text, (
        "docs/session-format.md differs from the spec: run python -m rlfd_cli.files.spec_doc "
        "--write docs/session-format.md")


def test_the_document_check_fails_on_an_edited_table(tmp_path: Path) -> None:
    edited = tmp_path / "f.md"
    edited.write_text(DOC.read_text(encoding="utf-8").replace("| `k_max` |", "| `k_mx` |", 1),
                      encoding="utf-8")
    assert spec_doc.main(["--check", str(edited)]) == 1
    assert spec_doc.main(["--check", str(DOC)]) == 0


def test_every_dataset_the_content_checks_read_is_in_the_spec() -> None:
    """verify leaves exactly these datasets to the readers: each names a spec dataset."""
    assert spec.CONTENT_READ.fullmatch("assistance/run_012/phase")
    assert spec.CONTENT_READ.fullmatch("model_history/fit_002/schedule/k_n")
    assert spec.CONTENT_READ.fullmatch("demonstrations/demo_001/task_yaml")
    assert not spec.CONTENT_READ.fullmatch("checks/check_001/collided")  # read by verify
    assert not spec.CONTENT_READ.fullmatch("assistance/run_001/extra")


def test_writers_take_units_from_the_spec(tmp_path: Path) -> None:
    """A check dataset the spec does not list cannot be written (its units are the spec's)."""
    import h5py
    import numpy as np

    from rlfd_cli.files.writer import add_check

    with h5py.File(tmp_path / "x.h5", "w") as h5:
        add_check(h5, {"mean_k": np.ones(3)}, {})
        assert h5["checks/check_001/mean_k"].attrs["units"] == spec.CHECK.unit("mean_k")
        with pytest.raises(KeyError, match="no dataset 'mean_kk'"):
            add_check(h5, {"mean_kk": np.ones(3)}, {})
