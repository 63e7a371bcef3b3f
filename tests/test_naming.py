"""Trial names per kind (format_version 2: demo_001, alone_001, run_001), and version-1
sessions (trial_001 in both groups) still working with every command.

The version-1 file is a fixture written by the rlfd of before (tests/corpus/sessions)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from types import SimpleNamespace

import h5py
import numpy as np
import pytest

from conftest import CORPUS, VALID_PROFILE, make_demos, run_cli, snapshot, write_csv
from rlfd_cli.files.session import read_session

V1 = CORPUS / "sessions" / "v1.h5"
SHORT_TASK = CORPUS / "sessions" / "v1_task.yaml"  # the sample task, 1 s movement


def ok(*args) -> str:
    done = run_cli(*args)
    # assist exits 9 when a run touched a wall (the runs are stored)
    assert done.returncode in ((0, 9) if str(args[0]) == "assist" else (0,)), done.stderr
    return done.stdout


@pytest.fixture(scope="module")
def new_session(tmp_path_factory) -> Path:
    """A version-2 session: 3 simulated demonstrations, 2 patient-alone trials, a model."""
    folder = tmp_path_factory.mktemp("v2")
    (folder / "p.yaml").write_text(VALID_PROFILE, encoding="utf-8")
    session = folder / "s.h5"
    ok("record", session, "--profile", folder / "p.yaml", "--task", SHORT_TASK, "--trials", "3")
    ok("record", session, "--task", SHORT_TASK, "--unassisted", "--trials", "2")
    return session


@pytest.fixture()
def v1(tmp_path) -> Path:
    copy = tmp_path / "v1.h5"
    shutil.copy2(V1, copy)
    return copy


@pytest.mark.slow
def test_new_sessions_are_version_2_with_names_per_kind(new_session):
    with h5py.File(new_session, "r") as h5:
        assert h5.attrs["format_version"] == 2
        assert sorted(h5["demonstrations"]) == ["demo_001", "demo_002", "demo_003"]
        assert sorted(h5["unassisted"]) == ["alone_001", "alone_002"]
        assert h5["demonstrations"].attrs["last_demo"] == 3
        assert h5["unassisted"].attrs["last_alone"] == 2
    doc = json.loads(ok("inspect", new_session, "--json", "--verify"))
    assert doc["verify"]["ok"], doc["verify"]
    assert [t["name"] for t in doc["trials"]] == ["demo_001", "demo_002", "demo_003"]
    assert [t["name"] for t in doc["unassisted"]] == ["alone_001", "alone_002"]


@pytest.mark.slow
def test_fit_takes_the_names_as_stored(new_session, tmp_path):
    session = tmp_path / "s.h5"
    shutil.copy2(new_session, session)
    doc = json.loads(ok("fit", session, "--k", "1", "--json", "--trials", "demo_001,demo_003"))
    assert doc["trials"] == ["demo_001", "demo_003"]
    doc = json.loads(ok("fit", session, "--k", "1", "--json", "--exclude", "demo_002"))
    assert doc["trials"] == ["demo_001", "demo_003"]
    before = snapshot(tmp_path)  # a writer rewrites its lock file by design
    done = run_cli("fit", session, "--k", "1", "--trials", "trial_001,demo_002")
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert "--trials: no demonstration trial_001" in done.stderr
    assert "demo_001, demo_002, demo_003" in done.stderr  # what it holds
    assert snapshot(tmp_path) == before


def test_export_of_every_kind_into_one_folder(new_session, tmp_path):
    out = tmp_path / "csv"
    ok("export", new_session, "--out", out)
    doc = json.loads(ok("export", new_session, "--out", out, "--unassisted", "--json"))
    assert [Path(f["file"]).name for f in doc["files"]] == ["alone_001.csv", "alone_002.csv"]
    assert sorted(p.name for p in out.iterdir()) == [
        "alone_001.csv", "alone_002.csv", "demo_001.csv", "demo_002.csv", "demo_003.csv"]
    with read_session(new_session) as reader:
        alone = reader.trial("alone_002", "unassisted")
    data = np.loadtxt(out / "alone_002.csv", delimiter=",", skiprows=1)
    np.testing.assert_array_equal(data[:, 0], alone.t)


# -- version-1 sessions -------------------------------------------------------------------
def test_v1_fixture_is_version_1_with_shared_names():
    with h5py.File(V1, "r") as h5:
        assert h5.attrs["format_version"] == 1
        assert sorted(h5["demonstrations"]) == ["trial_001", "trial_002", "trial_003"]
        assert sorted(h5["unassisted"]) == ["trial_001", "trial_002"]
        assert sorted(h5["assistance"]) == ["run_001"]


@pytest.mark.slow
def test_v1_inspect_verify_and_report(v1, tmp_path):
    before = snapshot(tmp_path, ignore_locks=False)
    doc = json.loads(ok("inspect", v1, "--json", "--verify"))
    assert doc["verify"]["ok"], doc["verify"]
    assert doc["format_version"] == 1
    assert [t["name"] for t in doc["trials"]] == ["trial_001", "trial_002", "trial_003"]
    assert [t["name"] for t in doc["unassisted"]] == ["trial_001", "trial_002"]
    assert snapshot(tmp_path, ignore_locks=False) == before
    result = json.loads(ok("report", v1, "--out", tmp_path / "rep", "--json"))
    (row,) = result["sessions"]
    report = json.loads(Path(row["report_json"]).read_text("utf-8"))
    assert [d["name"] for d in report["demonstrations"]] == ["trial_001", "trial_002",
                                                             "trial_003"]
    assert Path(row["report_pdf"]).stat().st_size > 0


@pytest.mark.slow
def test_v1_fit_and_export_use_the_stored_names(v1, tmp_path):
    doc = json.loads(ok("fit", v1, "--k", "1", "--json", "--exclude", "trial_002"))
    assert doc["trials"] == ["trial_001", "trial_003"]
    out = tmp_path / "csv"
    ok("export", v1, "--out", out)
    ok("export", v1, "--out", out, "--unassisted")
    ok("export", v1, "--out", out, "--assisted")
    assert sorted(p.name for p in out.iterdir()) == [
        "alone-trial_001.csv", "alone-trial_002.csv", "demo-trial_001.csv",
        "demo-trial_002.csv", "demo-trial_003.csv", "run_001.csv"]
    with read_session(v1) as reader:
        first = reader.trial("trial_001", "unassisted")
    data = np.loadtxt(out / "alone-trial_001.csv", delimiter=",", skiprows=1)
    np.testing.assert_array_equal(data[:, 1:3], first.position)


@pytest.mark.slow
def test_v1_append_keeps_version_and_naming(v1, tmp_path):
    """Appending to a version-1 session keeps trial_<n> (models and the audit refer to the
    names), and the session still verifies."""
    csv = write_csv(tmp_path / "more.csv", make_demos(1, duration=1.0, seed=11)[0])
    out = ok("record", v1, "--from-csv", csv)
    assert "trial_004 <- more.csv" in out
    ok("record", v1, "--task", SHORT_TASK, "--unassisted", "--trials", "1", "--seed", "5")
    ok("assist", "--unchecked", v1, "--trials", "1", "--seed", "5")
    with h5py.File(v1, "r") as h5:
        assert h5.attrs["format_version"] == 1
        assert sorted(h5["demonstrations"])[-1] == "trial_004"
        assert sorted(h5["unassisted"]) == ["trial_001", "trial_002", "trial_003"]
        assert sorted(h5["assistance"]) == ["run_001", "run_002"]
    doc = json.loads(ok("inspect", v1, "--json", "--verify"))
    assert doc["verify"]["ok"], doc["verify"]
    # the re-imported CSV is still recognised under its stored name
    done = run_cli("record", v1, "--from-csv", csv)
    assert done.returncode == 2 and "already recorded" in done.stderr and "trial_004" in \
        done.stderr


def test_v1_corrupt_trial_is_named(v1):
    """verify still checksums version-1 trial data (the content pass reads trial_<n>)."""
    from conftest import flip_byte

    flip_byte(v1, "unassisted/trial_002/position", at=11, mask=0x04)
    done = run_cli("inspect", v1, "--verify")
    assert done.returncode == 4, done.stderr
    assert "/unassisted/trial_002/position" in done.stderr


@pytest.mark.parametrize("version", [1, 2])
def test_trial_stem_follows_the_version(tmp_path, version):
    from rlfd_cli.files.naming import trial_stem
    from rlfd_cli.files.spec import DEMONSTRATIONS, UNASSISTED

    with h5py.File(tmp_path / "x.h5", "w") as h5:
        h5.attrs["format_version"] = version
        stems = SimpleNamespace(demo=trial_stem(h5, DEMONSTRATIONS),
                                alone=trial_stem(h5, UNASSISTED))
    assert (stems.demo, stems.alone) == (("trial", "trial") if version == 1 else
                                         ("demo", "alone"))
