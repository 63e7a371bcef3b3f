"""The adversarial corpus as a whole (tests/test_adversarial_<class>.py, one file per class of
attack): case ids unique and new, every class present, and the corpus no smaller than the two
review rounds that built it (215 and 127 CLI cases, regrouped by class: nothing dropped)."""

from __future__ import annotations

import importlib
from collections import Counter

import pytest

from adversarial_helpers import Case

pytestmark = pytest.mark.slow  # imports every class module (each builds its corpus)

CLASSES = ("structure", "seals", "audit", "values", "filesystem", "inputs", "processes")


def corpus() -> dict[str, list[Case]]:
    return {c: importlib.import_module(f"test_adversarial_{c}").CASES for c in CLASSES}


def test_ids_are_unique_and_new():
    import test_bad_inputs

    ids = [case.id for cases in corpus().values() for case in cases]
    assert len(set(ids)) == len(ids), [i for i, n in Counter(ids).items() if n > 1]
    known = {c.id for c in test_bad_inputs.CASES}
    assert not set(ids) & known
    assert all(c.overlaps in known for cases in corpus().values() for c in cases if c.overlaps)


def test_every_class_is_there_and_large_enough():
    """Cases built by the class-named builders carry their file's class; the count per class
    is printed (``pytest -s``)."""
    found = corpus()
    for name, cases in found.items():
        assert cases, name
        assert {c.category for c in cases} <= {name, "sessions", "yaml", "csv"}, name
    counts = {name: len(cases) for name, cases in found.items()}
    print("\nadversarial CLI cases per class:", counts, f"total {sum(counts.values())}")
    refused_new = [c for cases in found.values() for c in cases
                   if c.kind == "fail" and not c.overlaps]
    assert len(refused_new) >= 60, len(refused_new)
    assert sum(counts.values()) >= 215 + 127


def test_a_forked_run_still_finalises_what_the_command_left_in_a_cycle(tmp_path, monkeypatch):
    """run_forked freezes the test process's objects before the fork, so the child's last
    collection (a real exit's) walks only what the command made: cyclic garbage the command
    leaves, whose finaliser raises, is still collected and Python's note is printed, as a
    fresh process would print it at exit."""
    from adversarial_helpers import run_forked
    from rlfd_cli import cli, interrupts

    class Loud:
        def __del__(self) -> None:
            raise RuntimeError("finaliser of the command's garbage ran")

    def invoke(argv: list[str]) -> int:
        interrupts.install()  # as cli.invoke does: its hook prints what Python drops
        a, b = Loud(), Loud()
        a.other, b.other = b, a  # only the cycle collector can free them
        return 0

    monkeypatch.setattr(cli, "invoke", invoke)
    done = run_forked(["--version"], tmp_path)
    assert done.returncode == 0, done.stderr
    assert "Exception ignored" in done.stderr
    assert "finaliser of the command's garbage ran" in done.stderr
