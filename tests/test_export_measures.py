"""``rlfd export`` carries the standard reaching measures (issue 22 item 3: "in the report,
--json and export"): the same numbers as the report's, checked against a hand-computed
minimum-jerk reach, and ``--measures`` writes them as a CSV beside the trials."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from conftest import VALID_PROFILE, run_cli

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data" / "session.h5"
TASK = ROOT / "sample_data" / "task_two_gaps.yaml"  # A = (0.05, 0.05), B = (0.30, 0.26) m
KEYS = ["reaction_time_s", "initial_direction_error_rad", "initial_speed_ratio",
        "speed_maxima", "peak_speed_m_per_s", "movement_time_s", "path_length_ratio",
        "sparc", "ldlj"]


def test_export_json_measures_are_the_reports(tmp_path):
    done = run_cli("export", SAMPLE, "--out", tmp_path / "csv", "--json")
    assert done.returncode == 0, done.stderr
    doc = json.loads(done.stdout)
    assert doc["measures_file"] is None and not (tmp_path / "csv" / "measures-demonstrations"
                                                 ".csv").exists()
    report = run_cli("report", SAMPLE, "--out", tmp_path / "rep", "--json")
    assert report.returncode == 0, report.stderr
    entries = {e["name"]: e["metrics"] for e in json.loads(
        (tmp_path / "rep" / "session.json").read_text("utf-8"))["demonstrations"]}
    for row in doc["files"]:
        assert list(row["measures"]) == KEYS
        for key in KEYS:
            assert row["measures"][key] == entries[row["name"]].get(key), (row["name"], key)


def test_the_measures_file_holds_the_json_numbers_and_refuses_to_overwrite(tmp_path):
    out = tmp_path / "runs"
    done = run_cli("export", SAMPLE, "--assisted", "--out", out, "--measures", "--json")
    assert done.returncode == 0, done.stderr
    doc = json.loads(done.stdout)
    path = out / "measures-assisted.csv"
    assert doc["measures_file"] == str(path)
    with path.open(newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    assert [r["name"] for r in rows] == [f["name"] for f in doc["files"]]
    for row, entry in zip(rows, doc["files"], strict=True):
        assert row["file"] == Path(entry["file"]).name and row["kind"] == "assisted"
        for key in KEYS:
            want = entry["measures"][key]
            assert (row[key] == "") if want is None else float(row[key]) == want
    # the demonstrations' file has its own name: both kinds share one folder
    assert run_cli("export", SAMPLE, "--out", out, "--measures").returncode == 0
    assert (out / "measures-demonstrations.csv").is_file()
    again = run_cli("export", SAMPLE, "--out", out, "--measures")
    assert again.returncode == 2 and "would overwrite" in again.stderr


def test_measures_of_a_minimum_jerk_reach_match_the_closed_form(tmp_path):
    """A straight minimum-jerk reach A -> B of T = 1.5 s after a 0.3 s wait, at 1 kHz:
    speed 30 D s^2 (1 - s)^2 / T, peak 1.875 D / T at s = 1/2; above 5 % of the peak for
    s(1 - s) > sqrt(0.05 / 16), so onset at s0 = 0.0593 (reaction 0.3 + s0 T) and movement
    time T (1 - 2 s0), ended in B and slow on the tremor-free speed (2 Hz low-pass), which
    rounds off a stop this fast: up to 20 ms later (12 ms measured; metrics.segment); one
    speed maximum, no initial direction error, path-length ratio 1, initial speed ratio 1."""
    rate, wait, duration, hold = 1000.0, 0.3, 1.5, 0.4
    t = np.arange(round((wait + duration + hold) * rate) + 1) / rate
    s = np.clip((t - wait) / duration, 0.0, 1.0)
    a, b = np.array([0.05, 0.05]), np.array([0.30, 0.26])
    x = a + (10 * s**3 - 15 * s**4 + 6 * s**5)[:, None] * (b - a)
    (tmp_path / "p.yaml").write_text(VALID_PROFILE, encoding="utf-8")
    rows = [f"{ti!r},{xi[0]!r},{xi[1]!r}" for ti, xi in zip(t.tolist(), x.tolist(),
                                                            strict=True)]
    (tmp_path / "reach.csv").write_text("\n".join(["t,x1,x2", *rows]) + "\n", "utf-8")
    assert run_cli("record", "s.h5", "--profile", "p.yaml", "--from-csv", "reach.csv",
                   "--task", TASK, cwd=tmp_path).returncode == 0
    done = run_cli("export", "s.h5", "--out", "out", "--json", cwd=tmp_path)
    (row,) = json.loads(done.stdout)["files"]
    m = row["measures"]
    distance = float(np.hypot(*(b - a)))
    s0 = (1 - np.sqrt(1 - 4 * np.sqrt(0.05 / 16))) / 2
    assert m["peak_speed_m_per_s"] == pytest.approx(1.875 * distance / duration, rel=1e-3)
    assert m["reaction_time_s"] == pytest.approx(wait + s0 * duration, abs=2 / rate)
    assert duration * (1 - 2 * s0) - 1 / rate <= m["movement_time_s"] \
        <= duration * (1 - 2 * s0) + 0.020
    assert m["speed_maxima"] == 1
    assert m["initial_direction_error_rad"] == pytest.approx(0.0, abs=1e-6)
    assert m["path_length_ratio"] == pytest.approx(1.0, abs=1e-6)
    assert m["initial_speed_ratio"] == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("blocked", ["dangling-link", "link-to-a-file", "folder"])
@pytest.mark.parametrize(("argv", "target"), [
    (["export", SAMPLE, "--out", "OUT"], "demo_003.csv"),
    (["export", SAMPLE, "--out", "OUT", "--measures"], "measures-demonstrations.csv"),
    (["layouts", TASK, "--out", "OUT", "--count", "2", "--force"], "two-gaps-v02.yaml"),
    (["report", SAMPLE, "--out", "OUT", "--json-only"], "session.json"),
], ids=["export", "export-measures", "layouts", "report"])
def test_an_output_that_is_not_a_regular_file_is_refused_by_every_writer(
        tmp_path, argv, target, blocked):
    """export replaced a dangling link in its folder with a file (exit 0) where layouts
    refused it: one rule for every writer, checked before anything is written."""
    out = tmp_path / "out"
    out.mkdir()
    path = out / target
    if blocked == "folder":
        path.mkdir()
    else:
        kept = tmp_path / "elsewhere.txt"
        if blocked == "link-to-a-file":
            kept.write_text("kept\n")
        path.symlink_to(kept)
    done = run_cli(*[out if a == "OUT" else a for a in argv])
    assert done.returncode == 2, done.stderr
    assert done.stderr == f"error: {path}: exists and is not a regular file; nothing was written\n"
    assert sorted(p.name for p in out.iterdir()) == [target]  # nothing written beside it
    assert path.is_dir() if blocked == "folder" else path.is_symlink()
