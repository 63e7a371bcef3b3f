"""``rlfd inspect --verify``: every seal, every dataset's checksum, the audit chain, the
structure of the whole file, each group's members (those it was sealed with), and the rank,
trailing sizes and kind of every listed dataset
against the layout table (:func:`rlfd_cli.files.layout_match.layout_problem`, from metadata,
before it is read), then every item read as the commands read it
(:mod:`rlfd_cli.files.validity`); a dataset a reader already refused is named once, in the
reader's words.
Writers run the same check before their first change on a file state they have not checked
(:mod:`rlfd_cli.files.session_store`)."""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from typing import Any

import h5py

from rlfd_cli import interrupts
from rlfd_cli.errors import IntegrityError
from rlfd_cli.files.audit import read_audit
from rlfd_cli.files.hdf5_data import check_object
from rlfd_cli.files.layout_match import layout_problem
from rlfd_cli.files.sealing import check_seal, members_problem
from rlfd_cli.files.session import SessionReader
from rlfd_cli.files.spec import TOP_LEVEL
from rlfd_cli.files.structure import structure_problems
from rlfd_cli.files.validity import content_problems, read_by_content_checks


def verify_session(reader: SessionReader) -> list[str]:
    """Check every dataset's checksum, every attribute seal and the audit log, then read
    every item as the commands do (:func:`rlfd_cli.files.validity.content_problems`);
    return the problems found (empty when the file verifies)."""
    # One pass over the data: the datasets the content checks read are checksummed
    # there; the rest (and every seal, and the audit log) here.
    structure = structure_problems(reader.h5, reader.path)
    if structure:
        return structure  # links or implausible sizes: nothing more may be read
    layout_later: list[tuple[str, str]] = []
    problems = verify_file(reader.h5, reader.path, read_by_content_checks,
                           structure_checked=True, layout_later=layout_later)
    for problem in content_problems(reader):
        if problem not in problems:
            problems.append(problem)
    for name, wrong in layout_later:  # what the readers' own checks did not already name
        if not any(f"/{name}" in problem for problem in problems):
            problems.append(f"{reader.path}: /{name} {wrong}")
    count = 0
    moved: list[str] = []

    def visit(name: str, item: Any) -> None:
        nonlocal count
        count += isinstance(item, h5py.Dataset) and name != "audit"
        if isinstance(item, h5py.Group) and (
                problem := members_problem(item, names=TOP_LEVEL if name == "" else ())):
            moved.append(f"{reader.path}: {problem}")

    with contextlib.suppress(Exception):
        visit("", reader.h5)
        reader.h5.visititems(visit)
    reader.datasets_checked = count
    # a group whose members changed outside rlfd, where nothing more specific (a missing
    # item a reader requires) was found
    return problems or moved


def verify_file(h5: h5py.File, file_name: str,
                read_later: Callable[[str], bool] | None = None, *,
                structure_checked: bool = False,
                layout_later: list[tuple[str, str]] | None = None) -> list[str]:
    """Every problem found: dataset checksums, attribute seals, the audit log. Empty if the
    file verifies. Datasets for which ``read_later(name)`` is true are left to the caller,
    which reads them with the reader's checks (their seal and checksum); their disagreements
    with the layout table go to ``layout_later`` ((name, problem) pairs) for the caller to
    report where its readers did not. With ``structure_checked`` the caller has already found
    no structure problems."""
    problems: list[str] = [] if structure_checked else structure_problems(h5, file_name)
    if problems:  # reading would follow links or allocate what the file only declares
        return problems

    def visit(name: str, item: Any) -> None:
        later = isinstance(item, h5py.Dataset) and read_later is not None and read_later(name)
        if isinstance(item, h5py.Dataset):
            wrong = layout_problem(name, item.shape, item.dtype.kind)
            if wrong is not None and later:
                if layout_later is not None:
                    layout_later.append((name, wrong))
                return  # the reader checks its seal and checksum, and its shape too
            if wrong is not None:
                problems.append(f"{file_name}: /{name} {wrong}")
                return  # not what the layout says: its data are not read
        if later:
            return  # read_array checks its seal and its checksum there
        try:
            check_object(item, file_name, seal_only=name == "audit")  # read_audit: the rest
        except IntegrityError as exc:
            problems.append(str(exc))

    try:
        check_seal(h5, file_name)
    except IntegrityError as exc:
        problems.append(str(exc))
    try:
        h5.visititems(visit)
    except Exception as exc:  # damaged object headers or B-trees
        if interrupts.caused_by_ctrl_c(exc):  # a Ctrl-C, not damage
            raise KeyboardInterrupt from None
        problems.append(f"{file_name}: damaged HDF5 structure: {exc}")
    try:
        read_audit(h5, file_name)
    except IntegrityError as exc:
        problems.append(str(exc))
    except Exception as exc:
        problems.append(f"{file_name}: cannot read /audit: {exc}")
    return problems
