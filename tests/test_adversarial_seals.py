"""Adversarial corpus, class "seals": bits flipped in stored data, which the checksums and
attribute seals must catch.

Run and judged by tests/adversarial_helpers.py (its docstring says what every case must show);
the corpus-wide counts are in tests/test_adversarial_corpus.py.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from adversarial_helpers import (
    CORRUPT,
    Case,
    Outcome,
    check_case,
    check_durations,
    corpus_outcomes,
    corpus_params,
    flip_dataset,
    flip_text,
    session_case,
    set_attr,
)

pytestmark = pytest.mark.slow


CASES: list[Case] = [
    # == sessions: bits flipped in stored data (checksums must catch them) =======================
    session_case(
        "session-flip-trial-force",
        "verify",
        ["/demonstrations/demo_001/force"],
        any_of=CORRUPT,
        prepare=flip_dataset("demonstrations/demo_001/force"),
        max_lines=2,
    ),
    session_case(
        "session-flip-profile-text",
        "fit",
        ["checksum mismatch in /profile/yaml"],
        prepare=flip_text("profile/yaml", "1800"),
    ),
    session_case(
        "session-flip-gmm-means",
        "assist",
        ["/model/gmm/means"],
        any_of=CORRUPT,
        prepare=flip_dataset("model/gmm/means", at=3, mask=0x40),
    ),
    session_case(
        "session-flip-schedule-k-t",
        "assist",
        ["/model/schedule/k_t"],
        any_of=CORRUPT,
        prepare=flip_dataset("model/schedule/k_t"),
    ),
    session_case(
        "session-flip-task-text",
        "assist",
        ["checksum mismatch in /task/yaml"],
        prepare=flip_text("task/yaml", "0.40"),
    ),
    session_case(
        "session-flip-run-force",
        "report",
        ["/assistance/run_001/force"],
        any_of=CORRUPT,
        prepare=flip_dataset("assistance/run_001/force"),
    ),
    session_case(
        "session-flip-trial-t",
        "export",
        ["/demonstrations/demo_002/t"],
        any_of=CORRUPT,
        prepare=flip_dataset("demonstrations/demo_002/t"),
    ),
    session_case(
        "session-checksum-attribute-edited",
        "verify",
        ["checksum mismatch", "/demonstrations/demo_001/position"],
        prepare=set_attr("demonstrations/demo_001/position", "sha256", "0" * 64),
        max_lines=2,
    ),
    session_case(
        "session-flip-trial-record",
        "record",
        ["/demonstrations/demo_001/t"],
        any_of=CORRUPT,
        prepare=flip_dataset("demonstrations/demo_001/t"),
    ),
]


@pytest.fixture(scope="module")
def outcomes(adversarial_base: Path, tmp_path_factory) -> Iterator[dict[str, Outcome]]:
    yield from corpus_outcomes(CASES, adversarial_base, tmp_path_factory.mktemp("seals"))


@pytest.mark.parametrize("case", corpus_params(CASES))
def test_seals(case: Case, outcomes: dict[str, Outcome]):
    check_case(case, outcomes[case.id])


def test_seals_runs_are_bounded(outcomes: dict[str, Outcome]):
    check_durations(CASES, outcomes)
