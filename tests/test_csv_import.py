"""``rlfd record --from-csv`` guiding the user: --units, --columns, delimiters, and the check
against the task (start near A, inside the workspace) that warns, or refuses with --strict.

Refusals: exit 2, one line naming the file (and line), no traceback, nothing written."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from conftest import VALID_PROFILE, run_cli, snapshot
from rlfd_cli.files.task import load_task

ROOT = Path(__file__).resolve().parents[1]
TASK = ROOT / "sample_data" / "task_two_gaps.yaml"  # A = (0.05, 0.05) m, workspace 0.4 x 0.3 m
OTHER_TASK_TEXT = TASK.read_text("utf-8").replace("task_id: two-gaps", "task_id: other")


def path_from_a(n: int = 30, offset: tuple[float, float] = (0.0, 0.0),
                end: tuple[float, float] = (0.30, 0.26)) -> tuple[np.ndarray, np.ndarray]:
    """t (s) and positions (m) on a straight line from A (+ offset) toward ``end``."""
    t = np.arange(n) / 100.0
    s = np.linspace(0.0, 1.0, n)[:, None]
    start = np.array([0.05, 0.05]) + np.asarray(offset)
    return t, start + s * (np.asarray(end) - start)


def write_rows(path: Path, header: str, rows: list[str]) -> Path:
    path.write_text("\n".join([header, *rows]) + "\n", encoding="utf-8")
    return path


def plain_csv(path: Path, **kw) -> Path:
    t, x = path_from_a(**kw)
    return write_rows(path, "t,x1,x2", [f"{a!r},{b!r},{c!r}" for a, (b, c) in zip(
        t.tolist(), x.tolist(), strict=True)])


@pytest.fixture()
def folder(tmp_path) -> Path:
    (tmp_path / "p.yaml").write_text(VALID_PROFILE, encoding="utf-8")
    return tmp_path


def record(folder: Path, *args) -> object:
    return run_cli("record", "s.h5", "--profile", "p.yaml", *args, cwd=folder)


def refused_cleanly(done, *fragments: str) -> None:
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr and done.stdout == ""
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), done.stderr
    for fragment in fragments:
        assert fragment in done.stderr, (fragment, done.stderr)


def test_european_export_with_other_names_in_mm(folder):
    """A ';' file with decimal commas, its own header names and positions in mm."""
    t, x = path_from_a()
    rows = [f"{i};{a:.2f};{b * 1000:.3f};{c * 1000:.3f}".replace(".", ",")
            for i, (a, (b, c)) in enumerate(zip(t, x, strict=True))]
    write_rows(folder / "eu.csv", "Sample;Zeit;PosX;PosY", rows)
    done = record(folder, "--from-csv", "eu.csv", "--units", "mm", "--task", TASK,
                  "--columns", "zeit=t,posx=x1,posy=x2,sample=-", "--json")
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""  # starts at A, stays inside: no warning
    (trial,) = json.loads(done.stdout)["trials"]
    assert trial["name"] == "demo_001" and trial["warnings"] == []
    with h5py.File(folder / "s.h5", "r") as h5:
        group = h5["demonstrations/demo_001"]
        np.testing.assert_allclose(group["position"][()], np.round(x, 6), rtol=0, atol=1e-12)
        np.testing.assert_allclose(group["t"][()], np.round(t, 2), rtol=0, atol=1e-15)
        reading = json.loads(group.attrs["csv_reading_json"])
        assert reading == {"delimiter": ";", "decimal": ",", "units": "mm",
                           "columns": {"zeit": "t", "posx": "x1", "posy": "x2", "sample": "-"}}
        assert "task" in h5  # --task with --from-csv stores the task


def test_tab_file_in_cm(folder):
    t, x = path_from_a()
    rows = [f"{a!r}\t{b * 100!r}\t{c * 100!r}" for a, (b, c) in zip(t.tolist(), x.tolist(),
                                                                      strict=True)]
    write_rows(folder / "tab.csv", "t\tx1\tx2", rows)
    done = record(folder, "--from-csv", "tab.csv", "--units", "cm")
    assert done.returncode == 0, done.stderr
    with h5py.File(folder / "s.h5", "r") as h5:
        np.testing.assert_allclose(h5["demonstrations/demo_001/position"][()], x, rtol=1e-14)


def test_far_start_and_leaving_the_workspace_warn(folder):
    plain_csv(folder / "off.csv", offset=(0.0, 0.03), end=(0.30, 0.32))
    done = record(folder, "--from-csv", "off.csv", "--task", TASK)
    assert done.returncode == 0, done.stderr
    warnings = done.stderr.strip().splitlines()
    assert len(warnings) == 2, done.stderr
    assert warnings[0].startswith("warning: off.csv: starts at (0.05, 0.08) m, 30 mm from "
                                  "the start A (0.05, 0.05) m of task two-gaps")
    assert "check --units and --columns" in warnings[0]
    assert warnings[1].startswith("warning: off.csv:")  # the line of the first sample outside
    assert "leaves the workspace of task two-gaps (x1 [0, 0.4], x2 [0, 0.3] m)" in warnings[1]
    line = int(warnings[1].split(":")[2])
    _, x = path_from_a(offset=(0.0, 0.03), end=(0.30, 0.32))
    assert line == int(np.argmax(x[:, 1] > 0.30)) + 2  # header is line 1
    with h5py.File(folder / "s.h5", "r") as h5:
        stored = json.loads(h5["demonstrations/demo_001"].attrs["import_warnings_json"])
    assert [w.split(": ", 1)[1] for w in stored] == [w.split(": ", 2)[2] for w in warnings]


def test_the_sessions_task_is_used_without_task_option(folder):
    plain_csv(folder / "good.csv")
    assert record(folder, "--from-csv", "good.csv", "--task", TASK).returncode == 0
    plain_csv(folder / "far.csv", offset=(0.1, 0.1))
    before = snapshot(folder)
    done = run_cli("record", "s.h5", "--from-csv", "far.csv", "--strict", cwd=folder)
    refused_cleanly(done, "far.csv: starts at (0.15, 0.15) m, 141 mm from the start A",
                    "refused (--strict): nothing written")
    assert snapshot(folder) == before


def test_strict_refuses_before_anything_is_written(folder):
    plain_csv(folder / "good.csv")
    plain_csv(folder / "out.csv", end=(0.45, 0.26))  # starts at A, leaves at x1 > 0.4 m
    before = snapshot(folder)
    done = record(folder, "--from-csv", "good.csv", "--from-csv", "out.csv", "--task", TASK,
                  "--strict")
    refused_cleanly(done, "out.csv:", "leaves the workspace of task two-gaps",
                    "refused (--strict)")
    assert snapshot(folder) == before and not (folder / "s.h5").exists()


def test_without_a_task_nothing_is_flagged(folder):
    plain_csv(folder / "far.csv", offset=(0.2, 0.2))
    done = record(folder, "--from-csv", "far.csv")
    assert done.returncode == 0 and done.stderr == "", done.stderr


def test_strict_without_a_task_is_refused_as_it_would_check_nothing(folder):
    """--strict without --task on a session without one checked nothing and exited 0."""
    plain_csv(folder / "far.csv", offset=(0.2, 0.2))
    before = snapshot(folder)
    refused_cleanly(record(folder, "--from-csv", "far.csv", "--strict"),
                    "--strict goes with a task (--task TASK.yaml, or the session's)",
                    "nothing written")
    assert snapshot(folder) == before and not (folder / "s.h5").exists()
    assert record(folder, "--from-csv", "far.csv").returncode == 0  # a session without one
    plain_csv(folder / "far2.csv", offset=(0.2, 0.21))
    before = snapshot(folder)
    refused_cleanly(run_cli("record", "s.h5", "--from-csv", "far2.csv", "--strict",
                            cwd=folder), "--strict goes with a task")
    assert snapshot(folder) == before


def test_another_task_than_the_sessions_is_refused(folder):
    plain_csv(folder / "good.csv")
    assert record(folder, "--from-csv", "good.csv", "--task", TASK).returncode == 0
    (folder / "other.yaml").write_text(OTHER_TASK_TEXT, encoding="utf-8")
    load_task(folder / "other.yaml")  # a valid task, just not this session's
    plain_csv(folder / "more.csv", n=31)
    before = snapshot(folder)
    done = record(folder, "--from-csv", "more.csv", "--task", "other.yaml")
    refused_cleanly(done, "other.yaml", "task differs from the one this session")
    assert snapshot(folder) == before


@pytest.mark.parametrize("args,fragments", [
    (["--from-csv", "good.csv", "--units", "inch"], ["'--units': 'inch' is not one of m, cm, mm"]),
    (["--from-csv", "good.csv", "--columns", "time"], ["--columns: 'time' is not NAME=COLUMN"]),
    (["--from-csv", "good.csv", "--columns", "t=x9"], ["--columns: 't=x9'"]),
    (["--from-csv", "good.csv", "--columns", "stamp=t"],
     ["good.csv:1: header: no column 'stamp' (named in --columns)"]),
    (["--task", str(TASK), "--units", "mm"], ["--units goes with --from-csv"]),
    (["--task", str(TASK), "--columns", "a=t"], ["--columns goes with --from-csv"]),
    (["--task", str(TASK), "--strict"], ["--strict goes with --from-csv"]),
    (["--from-csv", "nohead.csv"], ["nohead.csv:1: the first row must be a header"]),
    (["--from-csv", "mixed.csv"], ["mixed.csv:5: column t:", "decimal point but line 2 a "
                                   "decimal comma"]),
    (["--from-csv", "commas.csv"], ["commas.csv:2:", "decimal commas?"]),
])
def test_bad_options_and_formats_write_nothing(folder, args, fragments):
    plain_csv(folder / "good.csv")
    shutil.copy(folder / "good.csv", folder / "nohead.csv")
    lines = (folder / "good.csv").read_text().splitlines()
    (folder / "nohead.csv").write_text("\n".join(lines[1:]) + "\n")
    semi = [ln.replace(",", ";") for ln in lines]
    semi = [semi[0]] + [ln.replace(".", ",") for ln in semi[1:4]] + semi[4:]
    (folder / "mixed.csv").write_text("\n".join(semi) + "\n")
    (folder / "commas.csv").write_text("\n".join([lines[0]] + [ln.replace(".", ",")
                                                              for ln in lines[1:]]) + "\n")
    before = snapshot(folder)
    refused_cleanly(record(folder, *args), *fragments)
    assert snapshot(folder) == before


@pytest.mark.parametrize("then", ["import-with-task", "simulate-on-task"])
def test_trials_imported_without_a_task_are_not_given_one_later(folder, then):
    """A session's trials without their own task are read as made on /task: a /task stored
    after trials imported without one labelled them with it (inspect showed demo_001 on
    two-gaps-v05 and fit --task-parameterised trained on it). Refused, nothing written;
    they keep no task, and the task-parameterised fit still refuses them."""
    plain_csv(folder / "a.csv")
    plain_csv(folder / "b.csv", offset=(0.001, 0.0))
    plain_csv(folder / "c.csv", offset=(0.0, 0.001))
    assert record(folder, "--from-csv", "a.csv", "--from-csv", "b.csv").returncode == 0
    before = snapshot(folder)
    argv = (["--from-csv", "c.csv", "--task", TASK] if then == "import-with-task" else
            ["--task", TASK, "--trials", "1"])
    done = run_cli("record", "s.h5", *argv, cwd=folder)
    refused_cleanly(done, "s.h5: holds demo_001, demo_002, imported without a task",
                    "this change was not written")
    assert snapshot(folder) == before
    shown = json.loads(run_cli("inspect", folder / "s.h5", "--json").stdout)
    assert [t["task_id"] for t in shown["trials"]] == [None, None]
    assert shown["layouts"] == []
    # imported without a task they still may be, and stay without one
    assert run_cli("record", "s.h5", "--from-csv", "c.csv", cwd=folder).returncode == 0
    fitted = run_cli("fit", folder / "s.h5", "--task-parameterised")
    assert fitted.returncode == 2 and "has no /task" in fitted.stderr, fitted.stderr


@pytest.mark.parametrize(("gap_s", "flagged"), [(0.0, False), (0.08, False), (2.0, True)])
def test_a_stretch_without_samples_is_flagged_with_its_times(tmp_path, gap_s, flagged):
    """Samples every 10 ms, with a hole after the 15th: 80 ms (8 steps, under 0.1 s) is
    sampling jitter; 2 s is samples missing, named with the line and times of the hole."""
    t, x = path_from_a()
    t = t + np.where(np.arange(t.size) >= 15, gap_s, 0.0)
    path = write_rows(tmp_path / "d.csv", "t,x1,x2", [f"{a!r},{b!r},{c!r}" for a, (b, c) in
                                                       zip(t.tolist(), x.tolist(), strict=True)])
    done = run_cli("record", tmp_path / "s.h5", "--profile", profile_file(tmp_path),
                   "--from-csv", path)
    assert done.returncode == 0, done.stderr
    warned = f"{path}:17: no samples for {0.01 + gap_s:.3g} s (t = 0.14 s to "
    assert (warned in done.stderr) is flagged, done.stderr
    if flagged:
        assert "the usual step is 0.01 s): samples are missing there" in done.stderr


def profile_file(folder: Path) -> Path:
    path = folder / "p.yaml"
    path.write_text(VALID_PROFILE)
    return path
