"""A gap no stiffness within k_max can hold a full f_max push off (the prescription's limit,
not the fit's): the margin against a hand computation, fit's warning and check's next step."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import run_cli
from rlfd_cli.control.tuning import capacity_margins, capacity_problems
from rlfd_cli.files.session import read_session
from rlfd_cli.files.task import load_task

ROOT = Path(__file__).resolve().parents[1]
TASK = ROOT / "sample_data" / "task_two_gaps.yaml"
PROFILE = ROOT / "profiles" / "paper.yaml"


def _task_with_handle(folder: Path, radius: float) -> Path:
    data = yaml.safe_load(TASK.read_text())
    data["handle_radius"] = radius
    path = folder / "narrow.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_margin_is_half_opening_less_reach_less_the_stiffest_deflection():
    task = load_task(TASK).task  # C 40 mm, D 25 mm wide; handle 5 mm, wall 1 mm
    margins = capacity_margins(task, f_max=10.0, k_max=1800.0)
    # by hand: D 12.5 - (5 + 0.5) - 10/1800 = 1.4444 mm; C 20 - 5.5 - 5.5556 = 8.9444 mm
    assert margins["D"] == pytest.approx(12.5e-3 - 5.5e-3 - 10 / 1800, abs=1e-12)
    assert margins["C"] == pytest.approx(20e-3 - 5.5e-3 - 10 / 1800, abs=1e-12)
    assert capacity_problems(task, 10.0, 1800.0) == []
    # k_max 1000 N/m: D's deflection 10 mm > 7 mm clear; C 14.5 mm clear still holds
    (only,) = capacity_problems(task, 10.0, 1000.0)
    assert only.startswith("gap D: a full 10 N push deflects the handle 10.00 mm")
    assert "3.00 mm more than its clear half-opening" in only


def test_fit_warns_and_a_failed_check_names_the_prescription(tmp_path):
    narrow = _task_with_handle(tmp_path, 0.009)  # D: 12.5 - 9.5 - 5.56 = -2.56 mm
    done = run_cli("record", "s.h5", "--profile", PROFILE, "--task", narrow, "--trials", "3",
                   "--seed", "1", "-q", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    fitted = run_cli("fit", "s.h5", "-q", cwd=tmp_path)
    assert fitted.returncode == 0, fitted.stderr
    assert "warning: gap D: a full 10 N push deflects the handle 5.56 mm" in fitted.stderr
    # the room is counted from where the learnt mean path crosses D's wall line: the
    # offset found here by the nearest tick to the line (independent of the interpolation)
    with read_session(tmp_path / "s.h5") as reader:
        mu = reader.fitted_model().schedule.mu
    gap = load_task(narrow).task.gaps[1]
    u = np.array([math.cos(math.radians(gap.wall_angle_deg)),
                  math.sin(math.radians(gap.wall_angle_deg))])
    rel = mu - np.asarray(gap.centre)
    along, across = rel @ u, rel @ np.array([-u[1], u[0]])
    offset = abs(along[int(np.argmin(np.abs(across)))])
    found = re.search(r"crosses ([0-9.]+) mm off the opening's centre.*?, ([0-9.]+) mm more "
                      "than its clear half-opening", fitted.stderr)
    assert found, fitted.stderr
    assert float(found[1]) == pytest.approx(1e3 * offset, abs=0.02)
    assert float(found[2]) == pytest.approx(2.56 + 1e3 * offset, abs=0.02)
    assert "gap C" not in fitted.stderr
    checked = run_cli("check", "s.h5", "--runs", "40", "--seed", "1", "--workers", "1",
                      cwd=tmp_path)
    assert checked.returncode == 8, checked.stderr
    assert "next: gap D: a full 10 N push" in checked.stderr
    assert "--tune" not in checked.stderr  # tuning is capped at k_max too: it cannot help
    # the report's page 1 says the same, not "rlfd check --tune looks for safety settings"
    reported = run_cli("report", "s.h5", "--out", "rep", "--json-only", cwd=tmp_path)
    assert reported.returncode == 0, reported.stderr
    verdict = json.loads((tmp_path / "rep" / "s.json").read_text())["safety_check"]
    assert verdict["status"] == "failed"
    assert verdict["capacity_problems"][0].startswith("gap D: a full 10 N push")
    from rlfd_cli.report.verdict import safety_verdict_lines

    lines = safety_verdict_lines({"safety_check": verdict})[2]
    assert any("no safety setting can make it pass (rlfd check --tune cannot either): gap D"
               in line for line in lines), lines
    assert not any("--tune looks for" in line for line in lines)
