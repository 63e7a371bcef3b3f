"""File names near the file system's limit (issue 22 item 9's "clear one-line errors"): a
session whose name leaves no room for the lock file and working copy rlfd keeps beside it is
refused before anything is written (exit 2, no lock file left); one at the limit works; a
name the file system cannot hold at all is an input error for readers and --out too."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from conftest import run_cli
from rlfd_cli.files.session_store import NAME_ROOM

ROOT = Path(__file__).resolve().parents[1]
TASK = ROOT / "sample_data" / "task_two_gaps.yaml"
PROFILE = ROOT / "profiles" / "paper.yaml"


def _record(path: Path):
    return run_cli("record", path, "--profile", PROFILE, "--task", TASK, "--trials", "1",
                   "-q")


@pytest.mark.slow
def test_a_session_name_at_the_limit_works_and_one_past_it_is_refused(tmp_path: Path):
    most = os.pathconf(tmp_path, "PC_NAME_MAX") - NAME_ROOM
    fits = tmp_path / ("a" * (most - 3) + ".h5")
    done = _record(fits)
    assert done.returncode == 0, done.stderr
    assert run_cli("note", fits, "fits").returncode == 0
    too_long = tmp_path / ("b" * (most - 2) + ".h5")
    done = _record(too_long)
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert f"at most {most}" in done.stderr and "Traceback" not in done.stderr
    assert not [p for p in tmp_path.iterdir() if "bbb" in p.name]  # no lock, no copy


def test_a_name_the_file_system_cannot_hold_is_an_input_error(tmp_path: Path):
    name = "c" * 300 + ".h5"
    for args in (("inspect", tmp_path / name), ("fit", tmp_path / name),
                 ("export", ROOT / "sample_data" / "session.h5", "--out", tmp_path / name)):
        done = run_cli(*args)
        assert done.returncode == 2, (args[0], done.stderr)
        assert done.stderr.startswith("error: ") and "long" in done.stderr, done.stderr
        assert "Traceback" not in done.stderr and "internal error" not in done.stderr


@pytest.mark.slow
def test_suggested_commands_quote_a_path_with_spaces(tmp_path: Path) -> None:
    """A next step rlfd suggests can be pasted into a shell as it is ("Sitzung Müller.h5")."""
    from rlfd_cli.console import shell_word

    assert shell_word(tmp_path / "Sitzung Müller.h5") == f"'{tmp_path}/Sitzung Müller.h5'"
    assert shell_word("plain.h5") == "plain.h5"
    session = tmp_path / "Sitzung Müller.h5"
    done = run_cli("record", session, "--profile", PROFILE, "--task", TASK, "--trials", "2",
                   "-q")
    assert done.returncode == 0, done.stderr
    assert run_cli("fit", session, "-q").returncode == 0
    done = run_cli("assist", session, "--trials", "1")
    assert done.returncode == 8  # not checked yet: refused, with the command to run
    assert f"rlfd check '{session}'" in done.stderr


def test_a_session_name_ending_in_a_separator_is_a_folder_and_refused(tmp_path: Path):
    """``rlfd record trail/`` used to write a session file named "trail"; it names a folder,
    so it is refused (exit 2) before anything is written, with the file name to give."""
    done = run_cli("record", f"{tmp_path / 'trail'}/", "--profile", PROFILE, "--task", TASK,
                   "--trials", "1", "-q")
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and "names a folder" in done.stderr, done.stderr
    assert os.path.join(str(tmp_path / "trail"), "session.h5") in done.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_a_new_session_not_named_h5_is_written_with_a_warning(tmp_path: Path):
    done = _record(tmp_path / "visit-3")
    assert done.returncode == 0, done.stderr
    assert done.stderr.startswith("warning: ") and "should end in .h5" in done.stderr
    assert (tmp_path / "visit-3").is_file()
    again = run_cli("record", tmp_path / "visit-3", "--task", TASK, "--trials", "1",
                    "--seed", "5", "-q")  # adding to it: no warning again
    assert again.returncode == 0 and again.stderr == "", again.stderr


@pytest.mark.slow
def test_a_session_named_just_h5_is_found_by_the_folder_glob_and_not_warned(tmp_path: Path):
    done = _record(tmp_path / ".h5")  # Path(".h5").suffix is "", but *.h5 finds it
    assert done.returncode == 0 and "should end in .h5" not in done.stderr, done.stderr
    assert sorted(tmp_path.glob("*.h5")) == [tmp_path / ".h5"]
