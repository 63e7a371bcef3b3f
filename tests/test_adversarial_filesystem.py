"""Adversarial corpus, class "filesystem": the file system: a session that is a folder, a FIFO or a
symlink loop; read-only and unreadable files and folders; a full disk; lock files that are
symlinks; outputs that are an input; hard links; names that are not UTF-8.

Run and judged by tests/adversarial_helpers.py (its docstring says what every case must show);
the corpus-wide counts are in tests/test_adversarial_corpus.py.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from pathlib import Path

import h5py
import pytest

from adversarial_helpers import (
    NEW_CSV,
    PAPER_PROFILE,
    QUICK,
    RAW_EXCEPTION,
    SAME,
    Case,
    Outcome,
    chain,
    check_case,
    check_durations,
    chmod,
    copy_as,
    copy_base,
    corpus_case,
    corpus_outcomes,
    corpus_params,
    expect_exported_elsewhere,
    expect_link_kept_and_target_updated,
    expect_unchanged_and_output,
    expect_victim_untouched,
    link_in,
    lock_symlink,
    make_dir,
    make_fifo,
    make_symlink,
    matrix,
    read_only_folder,
    rename_to,
    run_forked,
    session_case,
    symlinked_session,
    tree_state,
    with_size_limit,
)
from conftest import VALID_PROFILE

pytestmark = pytest.mark.slow


def audit_escapes_name(folder: Path, out: Outcome) -> None:
    assert out.result.returncode == 0, out.result.stderr
    with h5py.File(folder / "u.h5", "r") as h5:
        entry = json.loads(h5["audit"][0])
        source = h5["demonstrations/demo_001"].attrs["source"]
    assert any("\\xff" in a for a in entry["argv"]), entry["argv"]
    assert "\\xff" in (source.decode() if isinstance(source, bytes) else source)


def bad_name_csv(folder: Path) -> None:
    (folder / os.fsdecode(b"tr\xff\xfe.csv")).write_text(NEW_CSV)


def assisted_bad_name(folder: Path, out: Outcome) -> None:
    assert out.result.returncode in (0, 9), out.result.stderr  # 9: the run touched a wall
    with h5py.File(folder / os.fsdecode(b"s\xff.h5"), "r") as h5:
        entry = json.loads(h5["audit"][-1])
    assert entry["action"] == "assist" and "\\xff" in entry["argv"][2]


CASES: list[Case] = [
    # == sessions: not an HDF5 session at all ====================================================
    *matrix(
        "session-is-directory",
        "fit record",
        ["not a regular file"],
        2,
        session=False,
        prepare=make_dir("s.h5"),
    ),
    Case(
        "session-is-directory-report",
        "sessions",
        ["report", "s.h5", "--out", "out"],
        ["s.h5"],
        prepare=make_dir("s.h5"),
    ),
    *matrix(
        "session-symlink-loop",
        "inspect fit",
        [],
        2,
        session=False,
        prepare=make_symlink("s.h5", "s.h5"),
    ),
    Case(
        "session-symlink-loop-record",
        "sessions",
        ["record", "s.h5", "--profile", "profile.yaml", "--from-csv", "new.csv"],
        ["s.h5"],
        files={"profile.yaml": VALID_PROFILE, "new.csv": NEW_CSV},
        prepare=make_symlink("s.h5", "s.h5"),
    ),
    Case(
        "session-is-fifo-inspect",
        "sessions",
        ["inspect", "s.h5"],
        ["s.h5", "not a regular file"],
        prepare=make_fifo("s.h5"),
        timeout=QUICK,
    ),
    Case(
        "session-is-fifo-record",
        "sessions",
        ["record", "s.h5", "--profile", "profile.yaml", "--from-csv", "new.csv"],
        ["s.h5", "not a regular file"],
        files={"profile.yaml": VALID_PROFILE, "new.csv": NEW_CSV},
        prepare=make_fifo("s.h5"),
        timeout=QUICK,
    ),
    # == sessions: read-only file and folder, unreadable file ====================================
    *matrix(
        "session-read-only-file",
        "record assist",
        ["s.h5"],
        (2, 5),
        prepare=chmod("s.h5", 0o444),
        drop_caps=True,
    ),
    Case(
        "session-read-only-file-reads-verify",
        "sessions",
        ["inspect", "s.h5", "--verify"],
        session=True,
        prepare=chmod("s.h5", 0o444),
        drop_caps=True,
        kind="ok",
        check=expect_unchanged_and_output,
    ),
    *matrix(
        "session-read-only-folder",
        "record fit assist",
        ["cannot write in this folder", "Permission denied"],
        5,
        named=False,
        prepare=read_only_folder,
        drop_caps=True,
    ),
    *[
        Case(
            f"session-read-only-folder-reads-{name}",
            "sessions",
            argv,
            session=True,
            prepare=read_only_folder,
            drop_caps=True,
            kind="ok",
            check=check,
        )
        for name, argv, check in [
            ("inspect", ["inspect", "s.h5"], expect_unchanged_and_output),
            ("verify", ["inspect", "s.h5", "--verify"], expect_unchanged_and_output),
            (
                "export",
                ["export", "s.h5", "--out", "../session-read-only-folder-reads-export-out"],
                expect_exported_elsewhere,
            ),
            (
                "report",
                [
                    "report",
                    "s.h5",
                    "--json-only",
                    "--out",
                    "../session-read-only-folder-reads-report-out",
                ],
                expect_unchanged_and_output,
            ),
        ]
    ],
    Case(
        "session-report-into-read-only-folder",
        "sessions",
        ["report", "s.h5", "--json-only", "--out", "ro"],
        ["ro", "Permission denied"],
        5,
        session=True,
        prepare=chain(make_dir("ro"), chmod("ro", 0o555)),
        drop_caps=True,
        max_lines=2,
    ),
    Case(
        "session-export-into-read-only-folder",
        "sessions",
        ["export", "s.h5", "--out", "ro"],
        ["ro", "Permission denied"],
        5,
        session=True,
        prepare=chain(make_dir("ro"), chmod("ro", 0o555)),
        drop_caps=True,
    ),
    Case(
        "session-unreadable-file",
        "sessions",
        ["inspect", "s.h5"],
        ["s.h5", "not readable"],
        session=True,
        prepare=chmod("s.h5", 0o000),
        drop_caps=True,
    ),
    # == sessions: a full disk (RLIMIT_FSIZE just above the file; SIGXFSZ ignored: EFBIG) ========
    *[
        session_case(
            "session-disk-full",
            cmd,
            ["disk full", "unchanged"],
            5,
            fsize=with_size_limit(512),
            max_lines=2,
        )
        for cmd in ("record", "assist")
    ],
    Case(
        "session-disk-full-new-session",
        "sessions",
        ["record", "new.h5", "--profile", "profile.yaml", "--from-csv", "new.csv"],
        ["new.h5", "disk full"],
        5,
        files={"profile.yaml": VALID_PROFILE, "new.csv": NEW_CSV},
        fsize=lambda folder: 2048,
    ),
    session_case(
        "session-disk-full",
        "export",
        ["out/demo_001.csv", "File too large"],
        5,
        named=False,
        fsize=lambda folder: 100_000,
    ),
    Case(
        "session-disk-full-report-pdf",
        "sessions",
        ["report", "s.h5", "--out", "out"],
        ["out", "disk full"],
        5,
        session=True,
        fsize=lambda folder: 20_000,
        max_lines=2,
    ),
    # == sessions: symlinks and lock files =======================================================
    Case(
        "session-through-symlink-record",
        "sessions",
        ["record", "s.h5", "--from-csv", "new.csv"],
        files={"new.csv": NEW_CSV},
        session=True,
        prepare=symlinked_session,
        kind="custom",
        check=expect_link_kept_and_target_updated,
    ),
    Case(
        "session-lock-is-symlink",
        "sessions",
        ["record", "s.h5", "--from-csv", "new.csv"],
        files={"new.csv": NEW_CSV},
        session=True,
        prepare=lock_symlink,
        kind="custom",
        check=expect_victim_untouched,
    ),
    Case(
        "session-lock-is-directory",
        "sessions",
        ["record", "s.h5", "--from-csv", "new.csv"],
        ["cannot write", "Is a directory"],
        5,
        files={"new.csv": NEW_CSV},
        session=True,
        prepare=make_dir(".s.h5.lock"),
    ),
    # == an output is the same file as an input (by name, symlink or hard link): exit 2 ==========
    corpus_case("filesystem", "report-json-named-session", ["report", "p.json", "--out", "."],
                ["p.json", SAME], prepare=rename_to("p.json")),
    corpus_case("filesystem", "report-pdf-named-session", ["report", "p.pdf", "--out", "."],
                ["p.pdf", SAME], prepare=rename_to("p.pdf")),
    corpus_case("filesystem", "report-json-only", ["report", "p.json", "--out", ".", "--json-only"],
                ["p.json", SAME], prepare=rename_to("p.json")),
    corpus_case("filesystem", "report-cohort-csv-is-a-session",
                ["report", "cohort.csv", "s.h5", "--out", "."], ["cohort.csv", SAME],
                prepare=copy_as("cohort.csv")),
    corpus_case("filesystem", "report-second-session-is-first-json",
                ["report", "s.h5", "s.json", "--out", "."], ["s.json", SAME],
                prepare=copy_as("s.json")),
    corpus_case("filesystem", "report-output-symlink-to-session",
                ["report", "s.h5", "--out", "out"], ["out/s.pdf", SAME],
                prepare=link_in("out", "s.pdf", hard=False)),
    corpus_case("filesystem", "report-output-hard-link-to-session",
                ["report", "s.h5", "--out", "out"], ["out/s.json", SAME],
                prepare=link_in("out", "s.json", hard=True)),
    corpus_case("filesystem", "inspect-plot-figure-named-session",
                ["inspect", "fig8a_gmr_band.png", "--plot", "."], ["fig8a_gmr_band.png", SAME],
                prepare=rename_to("fig8a_gmr_band.png")),
    corpus_case("filesystem", "inspect-plot-symlink-to-session",
                ["inspect", "s.h5", "--plot", "figs"],
                ["figs/fig7c_demonstrations_gmm.png", SAME],
                prepare=link_in("figs", "fig7c_demonstrations_gmm.png", hard=False)),
    # == odd but legal values: option values, non-UTF-8 names, warnings, a full disk =============
    corpus_case("filesystem", "csv-name-not-utf8", ["record", "u.h5", "--profile",
                                                  str(PAPER_PROFILE), "--from-csv",
                                                  os.fsdecode(b"tr\xff\xfe.csv")], [],
                kind="custom", session=False, prepare=bad_name_csv, check=audit_escapes_name),
    corpus_case("filesystem", "session-name-not-utf8",
                ["assist", os.fsdecode(b"s\xff.h5"), "--unchecked", "--trials", "1"], [],
                kind="custom",
                prepare=rename_to(os.fsdecode(b"s\xff.h5")), check=assisted_bad_name),
    corpus_case("filesystem", "report-disk-full-fresh-matplotlib-cache",
                ["report", "s.h5", "--out", "out"], ["out/s.pdf", "cannot write"], code=5,
                # above matplotlib's font list (36 kB), below the report's PDF (97 kB)
                fsize=lambda folder: 60_000, env={"MPLCONFIGDIR": "{folder}/mplcache"},
                prepare=lambda folder: (folder / "mplcache").mkdir(), scratch=("mplcache",)),
]


@pytest.fixture(scope="module")
def outcomes(adversarial_base: Path, tmp_path_factory) -> Iterator[dict[str, Outcome]]:
    yield from corpus_outcomes(CASES, adversarial_base, tmp_path_factory.mktemp("filesystem"))


@pytest.mark.parametrize("case", corpus_params(CASES))
def test_filesystem(case: Case, outcomes: dict[str, Outcome]):
    check_case(case, outcomes[case.id])


def test_filesystem_runs_are_bounded(outcomes: dict[str, Outcome]):
    check_durations(CASES, outcomes)


@pytest.mark.parametrize("command", ["assist", "record", "fit"])
def test_hard_linked_session_is_refused_for_writing(adversarial_base, tmp_path, command):
    base = copy_base(adversarial_base, tmp_path / "b")
    twin = tmp_path / "b" / "twin.h5"
    os.link(base, twin)
    (tmp_path / "b" / "new.csv").write_text(NEW_CSV)
    before = tree_state(tmp_path / "b")
    argv = {"assist": ["assist", "--unchecked", "twin.h5", "--trials", "1"],
            "record": ["record", "twin.h5", "--from-csv", "new.csv"],
            "fit": ["fit", "twin.h5", "--k", "2"]}[command]
    done = run_forked(argv, tmp_path / "b")
    assert done.returncode == 2, done.stderr
    assert "hard links" in done.stderr and len(done.stderr.strip().splitlines()) == 1
    assert tree_state(tmp_path / "b") == before


# -- in process: batch error rows and exit 5 -----------------------------------------
def test_drawing_failure_is_an_error_row_not_exit_5(adversarial_base, tmp_path, monkeypatch):
    from rlfd_cli.report import cohort, pdf

    base = copy_base(adversarial_base, tmp_path / "b")

    def broken(*args, **kwargs):
        raise KeyError("axes")

    monkeypatch.setattr(pdf, "write_pdf", broken)
    row = cohort.report_one(base, tmp_path, "s", False)
    assert row["status"] == "error" and "drawing" in row["error"]
    assert not RAW_EXCEPTION.search(row["error"])
    assert not list(tmp_path.glob("s.*"))


def test_write_failure_behind_another_exception_is_exit_5(adversarial_base, tmp_path, monkeypatch):
    import zlib

    from rlfd_cli.errors import StorageError
    from rlfd_cli.report import cohort, pdf

    base = copy_base(adversarial_base, tmp_path / "b")

    def disk_full(*args, **kwargs):
        try:
            raise OSError(27, "File too large")
        except OSError:
            raise zlib.error("Error -2 while flushing") from None

    monkeypatch.setattr(pdf, "write_pdf", disk_full)
    with pytest.raises(StorageError, match="File too large"):
        cohort.report_one(base, tmp_path, "s", False)


def test_drawing_failure_inside_a_callers_except_block_is_still_an_error_row(
        adversarial_base, tmp_path, monkeypatch):
    """An OSError the caller was already handling is not the write's failure: a drawing bug
    raised while it is handled is an error row, not exit 5 (seen once in a full run, where a
    test's context left a FileNotFoundError being handled)."""
    from rlfd_cli.report import cohort, pdf

    base = copy_base(adversarial_base, tmp_path / "b")

    def broken(*args, **kwargs):
        raise KeyError("axes")

    monkeypatch.setattr(pdf, "write_pdf", broken)
    try:
        raise FileNotFoundError(2, "No such file or directory")
    except FileNotFoundError:
        row = cohort.report_one(base, tmp_path, "s", False)
    assert row["status"] == "error" and "drawing" in row["error"]
    assert not list(tmp_path.glob("s.*"))
