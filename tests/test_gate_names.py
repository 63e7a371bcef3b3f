"""Issue 19, class "names and batches": every reading command takes a non-UTF-8 file name
as the others do, and ``history`` lists every readable session and names each bad one (as
``report`` does). The earlier suites tried non-UTF-8 names on record and assist only, and
history on good sessions only.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from hardening_helpers import ROOT, cli, cli_env, run

SAMPLE = ROOT / "sample_data" / "session.h5"
ODD = os.fsdecode(b"b\xff\xfe.h5")


@pytest.mark.slow
@pytest.mark.parametrize("argv", [["report", ODD, "--out", "out", "--json-only"],
                                  ["history", ODD, "s.h5"],
                                  ["export", ODD, "--out", "csv"],
                                  ["inspect", ODD, "--verify"]], ids=lambda a: a[0])
def test_non_utf8_names_are_read_like_any_other(tmp_path, argv):
    shutil.copyfile(SAMPLE, tmp_path / ODD)
    shutil.copyfile(SAMPLE, tmp_path / "s.h5")
    done = subprocess.run(cli(*argv), cwd=tmp_path, env=cli_env(), capture_output=True,
                          stdin=subprocess.DEVNULL, timeout=300)  # bytes: names are not UTF-8
    err = done.stderr.decode("utf-8", "replace")
    assert done.returncode == 0, err
    assert "internal error" not in err and "Traceback" not in err


@pytest.mark.slow
def test_history_lists_the_readable_sessions_and_names_each_bad_one(tmp_path):
    shutil.copyfile(SAMPLE, tmp_path / "good.h5")
    (tmp_path / "junk.h5").write_text("not a session")
    (tmp_path / "empty.h5").write_bytes(b"")
    done = run("history", "good.h5", "junk.h5", "empty.h5", cwd=tmp_path)
    assert done.returncode == 6, done.stderr
    assert "good.h5" in done.stdout and "patient " in done.stdout
    failed = [ln for ln in done.stdout.splitlines() if ln.startswith("FAILED")]
    assert len(failed) == 2 and "junk.h5" in failed[0] + failed[1]
    assert "empty.h5" in failed[0] + failed[1]
    doc = json.loads(run("history", ".", "--json", cwd=tmp_path).stdout)
    assert [s["file"] for g in doc["patients"] for s in g["sessions"]] == ["good.h5"] or \
        len(doc["patients"]) == 1
    assert sorted(Path(f["file"]).name for f in doc["failed"]) == ["empty.h5", "junk.h5"]


@pytest.mark.parametrize("failure", [OSError(28, "No space left on device"), KeyboardInterrupt()],
                         ids=["disk-full", "ctrl-c"])
def test_an_export_that_fails_midway_leaves_no_files(tmp_path, monkeypatch, capsys, failure):
    from rlfd_cli.cli import run as run_in_process
    from rlfd_cli.files import atomic

    real = atomic.write_atomic
    calls = []

    def fail_second(path: Path, data: bytes) -> None:
        calls.append(path)
        if len(calls) == 2:
            with atomic.atomic_path(path) as temp:
                temp.write_bytes(data[: len(data) // 2])  # half written, then the failure
                raise failure
        real(path, data)

    from rlfd_cli.workflow import exporting

    monkeypatch.setattr(exporting, "write_atomic", fail_second)  # where the export writes
    code = run_in_process(["export", str(SAMPLE), "--out", str(tmp_path / "csv")])
    assert code in (5, 130), capsys.readouterr().err
    assert len(calls) == 2
    assert sorted(p.name for p in (tmp_path / "csv").iterdir()) == []
