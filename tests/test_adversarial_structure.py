"""Adversarial corpus, class "structure": the session file is not what it claims to be: not HDF5,
truncated, bits flipped in HDF5's own metadata, groups or datasets missing or of another shape
or dtype behind a valid checksum, links, virtual or external datasets, implausible declared
sizes.

Run and judged by tests/adversarial_helpers.py (its docstring says what every case must show);
the corpus-wide counts are in tests/test_adversarial_corpus.py.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import h5py
import numpy as np
import pytest

from adversarial_helpers import (
    EVERY,
    MSG_DATASPACE,
    MSG_DATATYPE,
    MSG_FILTERS,
    MSG_SYMBOL_TABLE,
    NEW_CSV,
    SB_EOF,
    SB_ROOT_HEADER,
    SB_SIZEOF_OFFSETS,
    SB_VERSION,
    SOURCE_HANG,
    SWAPPED,
    TRUNCATED,
    Case,
    Outcome,
    _s,
    add_external_link,
    add_external_storage,
    add_soft_link,
    add_unallocated,
    add_virtual,
    attribute_offset,
    chain,
    check_case,
    check_durations,
    clear_lowest_set_bit_at,
    command_matrix,
    corpus_outcomes,
    corpus_params,
    del_attr,
    delete,
    flip_at,
    matrix,
    message_offset,
    netcdf_stub,
    rewrite,
    rlfd_stub,
    session_case,
    set_attr,
    tamper,
    truncate,
)
from conftest import VALID_PROFILE

pytestmark = pytest.mark.slow


CASES: list[Case] = [
    # == sessions: not an HDF5 session at all ====================================================
    *matrix(
        "session-empty-file",
        "verify fit record report",
        ["an empty file"],
        2,
        session=False,
        files={"s.h5": b""},
    ),
    *matrix(
        "session-text-file",
        "fit export",
        ["not an HDF5 file"],
        2,
        session=False,
        files={"s.h5": "patient_id,trial\nP-0001,1\n"},
    ),
    *matrix(
        "session-truncated-by-1-byte",
        "inspect fit record report export",
        [TRUNCATED],
        prepare=truncate(lambda n: n - 1),
    ),
    session_case("session-signature-only", "verify", [TRUNCATED], prepare=truncate(lambda n: 8)),
    session_case("session-superblock-only", "verify", [TRUNCATED], prepare=truncate(lambda n: 96)),
    session_case("session-truncated-4096", "verify", [TRUNCATED], prepare=truncate(lambda n: 4096)),
    session_case(
        "session-truncated-half", "export", [TRUNCATED], prepare=truncate(lambda n: n // 2)
    ),
    *matrix(
        "session-newer-version",
        "fit record export report",
        ["format_version 7", "newer"],
        2,
        prepare=set_attr("/", "format_version", 7),
    ),
    *matrix(
        "session-no-format",
        "fit record",
        ["'format' attribute"],
        2,
        prepare=del_attr("/", "format"),
    ),
    *matrix(
        "session-foreign-format",
        "assist export",
        ["format is 'something-else'"],
        2,
        prepare=set_attr("/", "format", "something-else"),
    ),
    session_case(
        "session-netcdf4-file",
        "inspect",
        ["'format' attribute"],
        2,
        session=False,
        name="other.h5",
        prepare=netcdf_stub,
    ),
    session_case(
        "session-format-attrs-only", "inspect", ["has no attribute checksum"], prepare=rlfd_stub
    ),
    # == sessions: bits flipped in HDF5 metadata =================================================
    session_case(
        "session-flip-superblock-version",
        "inspect",
        [TRUNCATED],
        prepare=flip_at(lambda p: SB_VERSION, 0x01),
    ),
    session_case(
        "session-flip-superblock-offset-size",
        "fit",
        [TRUNCATED],
        prepare=flip_at(lambda p: SB_SIZEOF_OFFSETS, 0x04),
    ),
    session_case(
        "session-flip-superblock-eof",
        "record",
        [TRUNCATED],
        prepare=flip_at(lambda p: SB_EOF + 6, 0x01),
    ),
    session_case(
        "session-flip-superblock-root-address",
        "export",
        [TRUNCATED],
        prepare=flip_at(lambda p: SB_ROOT_HEADER, 0x02),
    ),
    session_case(
        "session-flip-superblock-eof-low-bit",
        "verify",
        [],
        # how far short the end-of-file address falls depends on the file's size: past
        # the last object HDF5 refuses to open it, else verify names what cannot be read
        any_of=["integrity problem", TRUNCATED],
        prepare=clear_lowest_set_bit_at(lambda p: SB_EOF),
        max_lines=2,
    ),
    session_case(
        "session-flip-root-btree",
        "inspect",
        [],
        any_of=["missing group /profile", "B-tree"],
        prepare=flip_at(message_offset("/", MSG_SYMBOL_TABLE, 1), 0x10),
    ),
    *matrix(
        "session-flip-root-btree",
        "verify assist",
        ["B-tree"],
        4,
        prepare=flip_at(message_offset("/", MSG_SYMBOL_TABLE, 1), 0x10),
        max_lines=4,  # verify lists every problem it finds
    ),
    session_case(
        "session-flip-root-btree",
        "export",
        ["B-tree"],
        4,
        prepare=flip_at(message_offset("/", MSG_SYMBOL_TABLE, 1), 0x10),
    ),
    session_case(
        "session-flip-gmm-attribute-heap",
        "inspect",
        ["/model/gmm"],
        prepare=flip_at(attribute_offset("model/gmm", "k_rule", 5), 0x10),
    ),
    session_case(
        "session-flip-format-attribute-heap",
        "inspect",
        ["root attributes"],
        prepare=flip_at(attribute_offset("/", "format", 5), 0x01),
    ),
    session_case(
        "session-flip-dataspace-dims",
        "inspect",
        ["/demonstrations/demo_001/t"],
        prepare=flip_at(message_offset("demonstrations/demo_001/t", MSG_DATASPACE, 8 + 4), 0x01),
    ),
    session_case(
        "session-flip-message-type",
        "fit",
        ["/demonstrations/demo_001/t"],
        prepare=flip_at(message_offset("demonstrations/demo_001/t", MSG_DATASPACE, -8), 0x02),
    ),
    session_case(
        "session-flip-filter-pipeline",
        "export",
        ["/demonstrations/demo_001/t", "cannot read"],
        prepare=flip_at(message_offset("demonstrations/demo_001/t", MSG_FILTERS, 8), 0x01),
    ),
    session_case(
        "session-flip-datatype-class",
        "verify",
        ["/demonstrations/demo_001/t"],
        prepare=flip_at(message_offset("demonstrations/demo_001/t", MSG_DATATYPE), 0x01),
        max_lines=2,
    ),
    session_case(
        "session-flip-schedule-k-max-attribute",
        "verify",
        ["/model/schedule"],
        prepare=flip_at(attribute_offset("model/schedule", "k_max", 6), 0x20),
        max_lines=2,
    ),
    session_case(
        "session-flip-schedule-f-max-attribute",
        "assist",
        ["/model/schedule"],
        prepare=flip_at(attribute_offset("model/schedule", "f_max", 6), 0x10),
    ),
    # == sessions: missing groups and datasets ===================================================
    *matrix("session-no-profile", "fit report", ["has no /profile"], prepare=delete("profile")),
    session_case(
        "session-no-profile",
        "record",
        ["/profile"],
        4,
        prepare=delete("profile"),
    ),
    Case(
        "session-no-profile-record-with-profile",
        "sessions",
        ["record", "s.h5", "--profile", "profile.yaml", "--from-csv", "new.csv"],
        ["s.h5", "has no /profile"],
        4,
        session=True,
        prepare=delete("profile"),
        files={"profile.yaml": VALID_PROFILE, "new.csv": NEW_CSV},
    ),
    *matrix(
        "session-no-trial-t",
        "inspect fit export",
        ["missing dataset /demonstrations/demo_001/t"],
        prepare=delete("demonstrations/demo_001/t"),
    ),
    *matrix(
        "session-no-schedule-k-t",
        "assist verify",
        ["missing dataset /model/schedule/k_t"],
        prepare=delete("model/schedule/k_t"),
    ),
    session_case(
        "session-no-gmm", "inspect", ["missing group /model/gmm"], prepare=delete("model/gmm")
    ),
    session_case(
        "session-no-model-profile",
        "assist",
        ["missing group /model/profile"],
        prepare=delete("model/profile"),
    ),
    session_case(
        "session-no-demonstrations",
        "fit",
        ["/demonstrations was deleted outside rlfd"],
        4,
        prepare=delete("demonstrations"),
    ),
    session_case(
        "session-no-task",
        "assist",
        ["/task was deleted outside rlfd"],
        4,
        prepare=delete("task"),
    ),
    # == sessions: other shapes or dtypes behind a valid checksum ================================
    session_case(
        "session-position-three-columns",
        "fit",
        ["/demonstrations/demo_001/position"],
        any_of=["(..., 2)", SWAPPED],
        prepare=rewrite("demonstrations/demo_001/position", lambda a: np.hstack([a, a[:, :1]])),
    ),
    session_case(
        "session-t-two-columns",
        "export",
        ["/demonstrations/demo_001/t"],
        any_of=["expected 1 dims", SWAPPED],
        prepare=rewrite("demonstrations/demo_001/t", lambda a: np.column_stack([a, a])),
    ),
    session_case(
        "session-t-is-text",
        "inspect",
        ["/demonstrations/demo_001/t"],
        any_of=["expected", SWAPPED],
        prepare=rewrite("demonstrations/demo_001/t", lambda a: "0.0,0.001"),
    ),
    session_case(
        "session-t-complex",
        "verify",
        ["/demonstrations/demo_001/t", "complex128"],
        prepare=rewrite("demonstrations/demo_001/t", lambda a: a.astype(complex)),
        max_lines=2,
    ),
    session_case(
        "session-t-scalar",
        "fit",
        ["/demonstrations/demo_001/t"],
        any_of=["shape ()", SWAPPED],
        prepare=rewrite("demonstrations/demo_001/t", lambda a: a[0]),
    ),
    session_case(
        "session-t-one-short",
        "export",
        ["/demonstrations/demo_001"],
        any_of=["different lengths", SWAPPED],
        prepare=rewrite("demonstrations/demo_001/t", lambda a: a[:-1]),
    ),
    session_case(
        "session-schedule-k-t-short",
        "assist",
        ["/model/schedule"],
        any_of=["different lengths", SWAPPED],
        prepare=rewrite("model/schedule/k_t", lambda a: a[:-5]),
    ),
    session_case(
        "session-schedule-sigma-3x3",
        "assist",
        ["/model/schedule/sigma"],
        any_of=["(..., 2, 2)", SWAPPED],
        prepare=rewrite("model/schedule/sigma", lambda a: np.zeros((a.shape[0], 3, 3))),
    ),
    session_case(
        "session-gmm-weights-2d",
        "inspect",
        ["/model/gmm/weights"],
        any_of=["expected 1 dims", SWAPPED],
        prepare=rewrite("model/gmm/weights", lambda a: a[None, :]),
    ),
    session_case(
        "session-profile-text-is-numbers",
        "fit",
        ["/profile/yaml"],
        any_of=["not text", "expected one text string", SWAPPED],
        prepare=rewrite("profile/yaml", lambda a: np.array([1.0, 2.0])),
    ),
    session_case(
        "session-profile-group-is-dataset",
        "inspect",
        ["/profile is not a group"],
        prepare=chain(delete("profile"), lambda f: _create(f, "profile", [1, 2, 3])),
    ),
    # == not self-contained, lying about its size, odd attribute contents ========================
    *command_matrix("structure", "external-link-to-fifo", EVERY, ["external link"],
                    add_external_link("pipe", fifo=True), timeout=SOURCE_HANG),
    *command_matrix("structure", "external-link-to-sibling", "verify assist",
                    ["external link"], add_external_link("sibling.h5")),
    *command_matrix("structure", "soft-link", "verify assist", ["soft link"],
                    tamper(add_soft_link)),
    *command_matrix("structure", "virtual-dataset-fifo-source", EVERY, ["virtual dataset"],
                    add_virtual("pipe", fifo=True), timeout=SOURCE_HANG),
    *command_matrix("structure", "virtual-dataset-sibling-source", "verify", ["virtual dataset"],
                    add_virtual("other.h5", fifo=False)),
    *command_matrix("structure", "external-raw-storage", "verify inspect", ["external file"],
                    add_external_storage),
    *command_matrix("structure", "unallocated-3e8-values", "inspect verify", ["300000000"],
                    add_unallocated((300_000_000,)), timeout=SOURCE_HANG),
    *command_matrix("structure", "unallocated-chunked", "inspect verify", ["never written"],
                    add_unallocated((2_000_000, 2), chunks=(4096, 2), compression="gzip"),
                    timeout=SOURCE_HANG),
]


def _create(folder: Path, name: str, data: object) -> None:
    with h5py.File(_s(folder), "r+") as h5:
        h5.create_dataset(name, data=data)



@pytest.fixture(scope="module")
def outcomes(adversarial_base: Path, tmp_path_factory) -> Iterator[dict[str, Outcome]]:
    yield from corpus_outcomes(CASES, adversarial_base, tmp_path_factory.mktemp("structure"))


@pytest.mark.parametrize("case", corpus_params(CASES))
def test_structure(case: Case, outcomes: dict[str, Outcome]):
    check_case(case, outcomes[case.id])


def test_structure_runs_are_bounded(outcomes: dict[str, Outcome]):
    check_durations(CASES, outcomes)
