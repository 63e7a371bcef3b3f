"""The progress section reads each session of the history once per command: within
``read_each_once`` an unchanged file is read once (copies returned, so no report changes
another's), a changed file is read again, a failure is never kept, and outside it every
call reads; a batch with ``--history DIR`` reads each of DIR's sessions once."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from rlfd_cli.errors import RlfdError
from rlfd_cli.report.cohort import run_batch
from rlfd_cli.workflow import history

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_SESSION = ROOT / "sample_data" / "session.h5"


@pytest.fixture
def counted(monkeypatch) -> dict[str, list[Path]]:
    """The real readers, each call recorded by what it read."""
    calls: dict[str, list[Path]] = {"visit": [], "header": []}
    for what, name in (("visit", "_read_visit"), ("header", "_read_header")):
        real = getattr(history, name)

        def reading(path: Path, real=real, what=what):
            calls[what].append(path)
            return real(path)

        monkeypatch.setattr(history, name, reading)
    return calls


def test_an_unchanged_file_is_read_once_and_each_caller_gets_its_own_copy(
        tmp_path: Path, counted) -> None:
    path = tmp_path / "visit.h5"
    shutil.copyfile(SAMPLE_SESSION, path)
    with history.read_each_once():
        first = history.visit_measures(path)
        first["dose"]["changed by a caller"] = True
        second = history.visit_measures(path)
        assert history._session_header(path) == history._session_header(path)
    assert counted["visit"] == [path] and counted["header"] == [path]
    assert "changed by a caller" not in second["dose"]
    assert second == history._read_visit(path)  # the same as reading it (outside: reads)


def test_a_changed_file_is_read_again_and_outside_every_call_reads(
        tmp_path: Path, counted) -> None:
    path = tmp_path / "visit.h5"
    shutil.copyfile(SAMPLE_SESSION, path)
    history.visit_measures(path)
    history.visit_measures(path)
    assert len(counted["visit"]) == 2  # not within read_each_once: no cache
    with history.read_each_once():
        history.visit_measures(path)
        st = path.stat()
        os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))
        history.visit_measures(path)
    assert len(counted["visit"]) == 4
    assert history._read_once is None  # dropped on exit


def test_a_failed_read_is_not_kept(tmp_path: Path, counted) -> None:
    path = tmp_path / "broken.h5"
    path.write_bytes(b"not a session")
    with history.read_each_once():
        for _ in range(2):
            with pytest.raises(RlfdError):
                history.visit_measures(path)
        assert history._session_header(path) is None  # a header read reports None
    assert len(counted["visit"]) == 2


def test_a_batch_with_history_reads_each_history_session_once(tmp_path: Path,
                                                              counted) -> None:
    """Three sessions reported against a history folder of the same three (one worker,
    in this process): each file's header is read once, not once per report (9)."""
    folder = tmp_path / "visits"
    folder.mkdir()
    paths = []
    for i in range(3):
        paths.append(folder / f"s{i}.h5")
        shutil.copyfile(SAMPLE_SESSION, paths[-1])
    (tmp_path / "out").mkdir()
    rows = run_batch(paths, tmp_path / "out", json_only=True, workers=1, history=folder,
                     with_progress=True)
    assert [r["status"] for r in rows] == ["ok"] * 3
    assert sorted(counted["header"]) == paths
