"""Unit hints that cannot mislead (issue 22 item 9): a CSV's positions are read in the unit
``--units`` names, and a unit that is wrong by a factor of 10, 100 or 1000 is refused, with
a hint checked against the task rather than guessed (a cm file read as mm fits inside
+-5 m just as a mm file does, so only the task's workspace tells them apart)."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from conftest import VALID_PROFILE, run_cli

ROOT = Path(__file__).resolve().parents[1]
TASK = ROOT / "sample_data" / "task_two_gaps.yaml"  # A = (0.05, 0.05) m, workspace 0.4 x 0.3 m
SCALE = {"m": 1.0, "cm": 100.0, "mm": 1000.0}


def reach_m(n: int = 40) -> tuple[np.ndarray, np.ndarray]:
    """t (s) and a straight reach (m) from A = (0.05, 0.05) to (0.30, 0.25)."""
    s = np.linspace(0.0, 1.0, n)[:, None]
    return np.arange(n) / 100.0, np.array([0.05, 0.05]) + s * np.array([0.25, 0.20])


@pytest.fixture()
def folder(tmp_path) -> Path:
    (tmp_path / "p.yaml").write_text(VALID_PROFILE, encoding="utf-8")
    t, x = reach_m()
    for unit, factor in SCALE.items():
        rows = [f"{a!r},{b * factor!r},{c * factor!r}" for a, (b, c) in zip(
            t.tolist(), x.tolist(), strict=True)]
        (tmp_path / f"{unit}.csv").write_text("\n".join(["t,x1,x2", *rows]) + "\n", "utf-8")
    return tmp_path


def record(folder: Path, *args):
    return run_cli("record", "s.h5", "--profile", "p.yaml", *args, cwd=folder)


def one_error_line(done) -> str:
    assert done.returncode == 2, (done.returncode, done.stderr)
    lines = [ln for ln in done.stderr.strip().splitlines() if not ln.startswith("warning: ")]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in done.stderr
    return lines[0]


def test_a_cm_file_read_as_metres_names_every_fitting_unit_and_asks_for_the_task(folder):
    message = one_error_line(record(folder, "--from-csv", "cm.csv"))
    assert message.startswith("error: cm.csv:") and "is outside +-5 m (read in m)" in message
    assert "if the file is in cm or mm, give --units with --task" in message
    # the spans it shows are the file's numbers in each unit: 5..30 (cm) is 0.05..0.3 m
    assert "in cm x1 spans 0.05...0.3 m" in message and "in mm x1 spans 0.005...0.03 m" in message
    assert "give --units mm" not in message  # no single guess
    assert not (folder / "s.h5").exists()


def test_only_units_that_bring_the_numbers_within_range_are_offered(folder):
    """Numbers up to 3000 read as m: in cm that is 30 m (beyond +-5 m, not offered), in mm
    3 m (offered)."""
    t, x = reach_m()
    rows = [f"{a!r},{b * 10000!r},{c * 10000!r}" for a, (b, c) in zip(
        t.tolist(), x.tolist(), strict=True)]
    (folder / "big.csv").write_text("\n".join(["t,x1,x2", *rows]) + "\n", "utf-8")
    message = one_error_line(record(folder, "--from-csv", "big.csv"))
    assert "if the file is in mm, give --units with --task" in message
    assert "in cm" not in message and "in mm x1 spans 0.5...3 m" in message


@pytest.mark.parametrize("wrong, right", [("mm", "cm"), ("cm", "mm"), ("m", "cm")])
def test_with_the_task_a_wrong_unit_is_refused_naming_the_one_that_fits(folder, wrong, right):
    """Read as ``wrong`` the trial starts far from A (10x too small or large); read as
    ``right`` it starts at A inside the workspace: refused (even without --strict)."""
    done = record(folder, "--from-csv", f"{right}.csv", "--units", wrong, "--task", TASK)
    if wrong == "m" and right == "cm":  # beyond +-5 m: the range check answers first
        assert "give --units with --task" in one_error_line(done)
        return
    message = one_error_line(done)
    assert message.startswith(f"error: {right}.csv: read in {wrong}, the trial starts at")
    assert f"read in {right} it starts within 20 mm of A and stays inside the workspace: " \
           f"give --units {right} (nothing written)" in message
    assert not (folder / "s.h5").exists()


@pytest.mark.parametrize("unit", ["m", "cm", "mm"])
def test_the_right_unit_with_the_task_imports_silently_and_exactly(folder, unit):
    done = record(folder, "--from-csv", f"{unit}.csv", "--units", unit, "--task", TASK)
    assert done.returncode == 0 and done.stderr == "", done.stderr
    with h5py.File(folder / "s.h5", "r") as h5:
        np.testing.assert_allclose(h5["demonstrations/demo_001/position"][()], reach_m()[1],
                                   rtol=1e-12, atol=1e-15)


def test_a_unit_without_a_task_imports_with_a_warning_that_it_was_not_checked(folder):
    done = record(folder, "--from-csv", "cm.csv", "--units", "mm")  # 10x too small
    assert done.returncode == 0, done.stderr
    assert done.stderr.strip() == ("warning: positions read in mm were not checked against a "
                                   "task (none given or stored): give --task T.yaml, which "
                                   "catches a wrong unit")


def test_the_sessions_stored_task_catches_the_wrong_unit_later(folder):
    assert record(folder, "--from-csv", "m.csv", "--task", TASK).returncode == 0
    message = one_error_line(record(folder, "--from-csv", "cm.csv", "--units", "mm"))
    assert "give --units cm" in message


def test_a_trial_off_in_every_unit_stays_a_warning(folder):
    """No unit clears a trial that starts 30 mm from A: that is not a unit mistake, so the
    documented warning stands (refused only with --strict)."""
    t, x = reach_m()
    rows = [f"{a!r},{b!r},{c + 0.03!r}" for a, (b, c) in zip(t.tolist(), x.tolist(),
                                                           strict=True)]
    (folder / "off.csv").write_text("\n".join(["t,x1,x2", *rows]) + "\n", "utf-8")
    done = record(folder, "--from-csv", "off.csv", "--task", TASK)
    assert done.returncode == 0 and done.stderr.startswith("warning: off.csv: starts at")
