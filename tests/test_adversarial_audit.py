"""Adversarial corpus, class "audit": the audit chain: an entry's bits flipped, the log removed, an
entry without a field, a count that is not a number.

Run and judged by tests/adversarial_helpers.py (its docstring says what every case must show);
the corpus-wide counts are in tests/test_adversarial_corpus.py.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from adversarial_helpers import (
    EVERY,
    Case,
    Outcome,
    check_case,
    check_durations,
    command_matrix,
    corpus_outcomes,
    corpus_params,
    delete,
    drop_field,
    edit_audit,
    flip_text,
    session_case,
    tamper,
)

pytestmark = pytest.mark.slow


CASES: list[Case] = [
    # == sessions: bits flipped in stored data (checksums must catch them) =======================
    session_case(
        "session-flip-audit-entry",
        "verify",
        ["/audit"],
        prepare=flip_text("audit", '"action"', mask=0x02),
        max_lines=2,
    ),
    # == sessions: missing groups and datasets ===================================================
    session_case(
        "session-no-audit",
        "verify",
        ["/audit"],
        max_lines=2,
        prepare=delete("audit"),
    ),
    # == not self-contained, lying about its size, odd attribute contents ========================
    *command_matrix("audit", "audit-entry-missing-field", EVERY, ["audit entry 0", "'user'"],
                    edit_audit(drop_field)),
    *command_matrix("audit", "audit-count-not-a-number", "verify assist", ["audit_entries"],
                    tamper(lambda h5: h5.attrs.__setitem__("audit_entries", "five"))),
]


@pytest.fixture(scope="module")
def outcomes(adversarial_base: Path, tmp_path_factory) -> Iterator[dict[str, Outcome]]:
    yield from corpus_outcomes(CASES, adversarial_base, tmp_path_factory.mktemp("audit"))


@pytest.mark.parametrize("case", corpus_params(CASES))
def test_audit(case: Case, outcomes: dict[str, Outcome]):
    check_case(case, outcomes[case.id])


def test_audit_runs_are_bounded(outcomes: dict[str, Outcome]):
    check_durations(CASES, outcomes)
