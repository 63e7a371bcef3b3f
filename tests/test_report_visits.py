"""Progress over visits in the session report: the previous visit found (beside the file,
or with --history DIR), each reaching measure's change against its MDC95 recomputed here
from the two visits' per-run values, the trend, and the reaching measures in cohort.csv."""

from __future__ import annotations

import csv
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from conftest import run_cli

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_SESSION = ROOT / "sample_data" / "session.h5"

pytestmark = pytest.mark.slow  # two visits, each assisted and reported


@pytest.fixture(scope="module")
def visits(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("visits")
    earlier = root / "earlier"
    earlier.mkdir()
    v1 = earlier / "visit1.h5"
    shutil.copy(SAMPLE_SESSION, v1)
    v2 = root / "visit2.h5"
    for args in (("record", v2, "--continue-from", v1),
                 ("assist", "--unchecked", v2, "--trials", "3", "--seed", "4")):
        done = run_cli(*args)
        assert done.returncode in ((0, 9) if args[0] == "assist" else (0,)), done.stderr
    return {"root": root, "v1": v1, "v2": v2, "earlier": earlier}


def _json_report(session: Path, out: Path, *extra: str | Path) -> dict:
    done = run_cli("report", session, "--out", out, "--json-only", *extra)
    assert done.returncode == 0, done.stderr
    return json.loads((out / f"{session.stem}.json").read_text())


def test_progress_compares_with_the_previous_visit(visits, tmp_path: Path) -> None:
    alone = _json_report(visits["v2"], tmp_path / "alone")
    # not beside the file: nothing found, said so
    assert alone["progress"]["previous"] is None
    assert alone["progress"]["trend"][-1]["file"] == str(visits["v2"])
    doc = _json_report(visits["v2"], tmp_path / "with", "--history", visits["earlier"])
    before = _json_report(visits["v1"], tmp_path / "before")
    progress = doc["progress"]
    assert progress["previous"]["file"] == str(visits["v1"])
    assert len(progress["trend"]) == 2
    rows = {r["measure"]: r for r in progress["changes"]["assisted"]}
    assert {"reaction_time_s", "initial_direction_error_rad", "initial_speed_ratio",
            "speed_maxima", "peak_speed_m_per_s", "movement_time_s",
            "path_length_ratio", "sparc", "ldlj"} <= set(rows)
    for key, row in rows.items():
        a = [r["metrics"][key] for r in before["assisted"] if r["metrics"].get(key) is not None]
        b = [r["metrics"][key] for r in doc["assisted"] if r["metrics"].get(key) is not None]
        assert row["change"] == pytest.approx(np.mean(b) - np.mean(a), rel=1e-9, abs=1e-12)
        pooled = ((len(a) - 1) * np.var(a, ddof=1) + (len(b) - 1) * np.var(b, ddof=1)) / (
            len(a) + len(b) - 2)
        mdc = 1.96 * math.sqrt(pooled / len(a) + pooled / len(b))
        assert row["mdc95"] == pytest.approx(mdc, rel=1e-9, abs=1e-12)
        assert row["beyond_mdc"] == (abs(row["change"]) > mdc)
    # the dose counts this visit's repetitions
    assert doc["dose"]["assisted_repetitions"] == len(doc["assisted"]) == 3


def test_previous_visit_found_beside_the_file(visits, tmp_path: Path) -> None:
    beside = tmp_path / "beside"
    beside.mkdir()
    shutil.copy(visits["v1"], beside / "visit1.h5")
    shutil.copy(visits["v2"], beside / "visit2.h5")
    doc = _json_report(beside / "visit2.h5", tmp_path / "out")
    assert doc["progress"]["previous"]["file"] == str((beside / "visit1.h5").resolve())
    # the bundled profile's patient id may be shared by different people: said so
    assert "bundled profile" in doc["progress"]["caution"]


def test_history_must_be_a_folder(visits, tmp_path: Path) -> None:
    done = run_cli("report", visits["v2"], "--out", tmp_path / "o", "--history",
                   tmp_path / "missing")
    assert done.returncode == 2 and done.stderr.startswith("error: ")
    assert not (tmp_path / "o").exists()


def test_cohort_csv_has_the_reaching_measures_and_the_verdict(visits, tmp_path: Path) -> None:
    done = run_cli("report", visits["v1"], visits["v2"], "--out", tmp_path, "--json-only")
    assert done.returncode == 0, done.stderr
    with (tmp_path / "cohort.csv").open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [r["safety_check"] for r in rows] == ["not_checked", "not_checked"]
    doc = json.loads((tmp_path / "visit2.json").read_text())
    mean = doc["reaching"]["assisted"]["reaction_time_s"]["mean"]
    assert float(rows[1]["assisted_mean_reaction_time_s"]) == pytest.approx(mean)
    # visit 2 continues visit 1: one patient line, not two
    assert rows[1]["continued_from_session_id"] == rows[0]["session_id"]


def test_a_copied_session_is_one_visit(visits, tmp_path: Path) -> None:
    """A backup of a visit beside it is the same session (same session id): one visit in the
    report's progress and one row in ``rlfd history``, the file with the most changes kept
    (here the copy a note was added to), the others named as copies."""
    beside = tmp_path / "beside"
    beside.mkdir()
    for name in ("visit1.h5", "visit1-backup.h5", "visit1-noted.h5"):
        shutil.copy(visits["v1"], beside / name)
    shutil.copy(visits["v2"], beside / "visit2.h5")
    assert run_cli("note", beside / "visit1-noted.h5", "tired today").returncode == 0
    progress = _json_report(beside / "visit2.h5", tmp_path / "out")["progress"]
    noted = str((beside / "visit1-noted.h5").resolve())
    assert progress["visits"] == 2 and len(progress["trend"]) == 2
    assert progress["previous"]["file"] == noted
    assert sorted(Path(c["file"]).name for c in progress["copies"]) == [
        "visit1-backup.h5", "visit1.h5"]
    assert {c["copy_of"] for c in progress["copies"]} == {noted}
    done = run_cli("history", beside, "--json")
    assert done.returncode == 0, done.stderr
    (patient,) = json.loads(done.stdout)["patients"]
    assert [Path(s["file"]).name for s in patient["sessions"]] == [
        "visit1-noted.h5", "visit2.h5"]
    assert len({s["session_id"] for s in patient["sessions"]}) == 2
    assert len(patient["copies"]) == 2
    text = run_cli("history", beside).stdout
    assert f"also found: {beside / 'visit1.h5'}, a copy of {beside / 'visit1-noted.h5'}" in text


def test_a_copy_changed_on_its_own_is_kept_and_a_file_given_twice_counts_once(
        visits, tmp_path: Path) -> None:
    """Review: a backup that was changed too holds changes the other file lacks, so it is
    not left out as a copy (the file with more audit entries could have fewer runs); both
    are listed and named as diverged. A file given twice is one file."""
    folder = tmp_path / "d"
    folder.mkdir()
    for name in ("a.h5", "b.h5"):
        shutil.copy(visits["v1"], folder / name)
    assert run_cli("note", folder / "a.h5", "first").returncode == 0
    for text in ("one", "two"):  # b has more entries, none of a's note
        assert run_cli("note", folder / "b.h5", text).returncode == 0
    done = run_cli("history", folder, folder / "a.h5", "--json")
    assert done.returncode == 0, done.stderr
    (patient,) = json.loads(done.stdout)["patients"]
    assert sorted(Path(s["file"]).name for s in patient["sessions"]) == ["a.h5", "b.h5"]
    assert patient["copies"] == []
    assert [(Path(d["file"]).name, Path(d["diverged_from"]).name)
            for d in patient["diverged"]] == [("a.h5", "b.h5")]
    text = run_cli("history", folder).stdout
    assert "changed apart after a copy: both listed" in text


def test_an_unlinked_session_of_the_bundled_patient_id_is_not_an_earlier_visit(
        tmp_path: Path) -> None:
    """Every session made from the bundled profile shares its patient id, so for it only the
    --continue-from chain counts, as the cohort splits its patients: an unrelated earlier
    session beside the file was compared as this patient's previous visit."""
    task = ROOT / "sample_data" / "task_two_gaps.yaml"
    profile = ROOT / "profiles" / "paper.yaml"
    shutil.copy(SAMPLE_SESSION, tmp_path / "visit1.h5")  # fitted; the bundled patient id
    done = run_cli("record", tmp_path / "a-stranger.h5", "--profile", profile, "--task", task,
                   "--trials", "1", "-q")  # the same id, earlier than visit2, unrelated
    assert done.returncode == 0, done.stderr
    done = run_cli("record", tmp_path / "visit2.h5", "--continue-from",
                   tmp_path / "visit1.h5", "--task", task, "--trials", "1", "-q")
    assert done.returncode == 0, done.stderr
    progress = _json_report(tmp_path / "visit2.h5", tmp_path / "out")["progress"]
    assert progress["previous"]["file"] == str((tmp_path / "visit1.h5").resolve())
    assert progress["visits"] == 2  # the stranger is not one of them


def test_a_previous_visit_on_another_layout_is_not_compared(visits, tmp_path: Path) -> None:
    """Movement time, path length and the like depend on the layout: a visit whose runs
    were on another layout is shown, not compared (no change, no MDC stars)."""
    other = ROOT / "sample_data" / "layouts" / "two-gaps-v04.yaml"
    shutil.copy(visits["v2"], tmp_path / "visit2.h5")
    v3 = tmp_path / "visit3.h5"
    for args in (("record", v3, "--continue-from", tmp_path / "visit2.h5"),
                 ("assist", "--unchecked", v3, "--task", other, "--trials", "2",
                  "--seed", "1")):
        done = run_cli(*args)
        assert done.returncode in (0, 9), done.stderr
    progress = _json_report(v3, tmp_path / "out")["progress"]
    assert progress["previous"]["layouts"] == ["two-gaps"]
    assert progress["changes"] == {}
    assert "the previous visit's runs were on layout two-gaps, this one's on two-gaps-v04" \
        in progress["layout_differs"]
