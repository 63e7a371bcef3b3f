"""docs/api.md: its examples run as written, and every name of rlfd_cli.api is the very object
the CLI's commands use (the API is the CLI's own layer, not a second copy)."""

from __future__ import annotations

import ast
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "api.md"


def python_blocks(text: str) -> list[str]:
    """The ```python fenced blocks of a markdown text, in order."""
    return re.findall(r"^```python\n(.*?)^```$", text, flags=re.S | re.M)


def test_the_doc_has_examples_and_they_parse() -> None:
    blocks = python_blocks(DOC.read_text())
    assert len(blocks) >= 3
    for block in blocks:
        ast.parse(block)


def test_every_name_resolves_to_the_object_its_module_defines() -> None:
    from importlib import import_module

    from rlfd_cli import api

    for name, where in api._WHERE.items():
        module, attribute = where.split(":")
        assert getattr(api, name) is getattr(import_module(module), attribute), name
    with pytest.raises(AttributeError):
        api.no_such_name  # noqa: B018


def test_the_commands_call_the_api_functions() -> None:
    """Each workflow function of the API is what a command module imports and calls."""
    from rlfd_cli import api

    commands = ROOT / "src" / "rlfd_cli" / "commands"
    for name in ("record_simulated", "fit_session", "check_session", "assist_session"):
        module, attribute = api._WHERE[name].split(":")
        users = [p.name for p in commands.glob("*.py")
                 if f"from {module} import" in p.read_text() and attribute in p.read_text()]
        assert users, f"no command calls {module}.{attribute}"


def test_importing_the_api_loads_nothing_heavy() -> None:
    code = ("import sys, rlfd_cli.api; "
            "print(sorted(m for m in ('numpy', 'h5py', 'pydantic', 'matplotlib') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"


@pytest.mark.slow
def test_the_doc_examples_run_in_order(tmp_path: Path) -> None:
    """All blocks in one namespace, in a folder with copies of the bundled inputs; nothing
    tracked changes. The example prints what it did; its asserts check the results."""
    shutil.copytree(ROOT / "profiles", tmp_path / "profiles")
    shutil.copytree(ROOT / "sample_data", tmp_path / "sample_data")
    script = tmp_path / "example.py"
    script.write_text("\n".join(python_blocks(DOC.read_text())))
    done = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    out = done.stdout
    assert re.search(r"check_\d+ (passed|failed) \d+ of 100 runs touched a wall", out), out
    assert re.search(r"^\d+ pages$", out, flags=re.M), out
    assert "refused:" in out and "--runs" in out, out
    assert (tmp_path / "study.pdf").stat().st_size > 10_000
    assert re.search(r"^5 demonstrations; \d+ runs$", out, flags=re.M), out


def test_all_lists_exactly_the_names_it_loads() -> None:
    from rlfd_cli import api

    assert api.__all__ == sorted(api._WHERE)
