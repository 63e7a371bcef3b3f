"""The report's safety verdict follows the safety gate's rules (workflow.gate): a later, looser
pass does not undo an earlier failure there either, so page 1 never says PASSED for a model
the gate refuses to assist with; and a check counts per layout and reference."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from conftest import run_cli

ROOT = Path(__file__).resolve().parents[1]


def _verdict(session: Path, out: Path) -> dict:
    done = run_cli("report", session, "--out", out, "--json-only")
    assert done.returncode == 0, done.stderr
    return json.loads((out / f"{session.stem}.json").read_text())["safety_check"]


@pytest.mark.slow
def test_a_later_looser_pass_does_not_undo_a_failure_on_page_one(sample_session: Path,
                                                                 tmp_path: Path) -> None:
    # a 10.5 mm handle on the sample's layout collides at D (test_report_verdict)
    task = (ROOT / "sample_data" / "task_two_gaps.yaml").read_text()
    big = tmp_path / "big-handle.yaml"
    big.write_text(task.replace("handle_radius: 0.005", "handle_radius: 0.0105"))
    check = ("check", sample_session, "--task", big, "--workers", "1", "-q")
    assert run_cli(*check, "--runs", "12").returncode == 8  # check_001 failed
    # the same settings, fewer runs, and nearly any collision allowed: it passes
    assert run_cli(*check, "--runs", "4", "--max-collision-probability", "0.99").returncode == 0
    refused = run_cli("assist", sample_session, "--task", big, "--trials", "1", "-q")
    assert refused.returncode == 8 and "does not undo a failure" in refused.stderr
    verdict = _verdict(sample_session, tmp_path / "out")
    assert verdict["status"] == "failed"
    assert verdict["check"] == "check_001" and verdict["not_undone_by"] == "check_002"
    assert [(c["check"], c["status"]) for c in verdict["by_layout"]] == [("check_001",
                                                                          "failed")]


@pytest.mark.slow
def test_each_layout_and_reference_has_its_own_line(sample_session: Path,
                                                    tmp_path: Path) -> None:
    base = ("check", sample_session, "--runs", "4", "--workers", "1", "-q")
    assert run_cli(*base, "--reference", "clock").returncode == 0
    assert run_cli(*base, "--reference", "progress").returncode == 0
    verdict = _verdict(sample_session, tmp_path / "out")
    assert verdict["status"] == "passed"
    assert sorted((c["check"], c["reference"]) for c in verdict["by_layout"]) == [
        ("check_001", "clock"), ("check_002", "progress")]


def test_page_one_names_the_pass_that_does_not_undo_the_failure() -> None:
    from rlfd_cli.report.verdict import safety_verdict_lines

    verdict = {"status": "failed", "check": "check_001", "current_fit_id": "fit_001",
               "layout": "two-gaps", "runs": 12, "collisions": 6, "seed": 0,
               "collision_probability": 0.5, "collision_ci95": [0.25, 0.75],
               "max_collision_probability": 0.0, "settings": None,
               "not_undone_by": "check_002", "by_layout": []}
    head, colour, lines = safety_verdict_lines({"safety_check": verdict})
    assert head.startswith("SAFETY CHECK FAILED (check_001") and colour == "firebrick"
    said = " ".join(lines)
    assert "The later check_002 passed" in said and "does not undo a failure" in said


def test_a_pass_stored_without_its_limits_is_weighed_with_the_models_and_the_layouts() -> None:
    """An old-format pass (no limits.k_max, no handle_radius_m: NaN, which the gate's
    comparison counts as looser) is weighed as the run the gate would make: the model's
    k_max and the layout's handle, so a standing failure is not missed on page 1."""
    import math
    from types import SimpleNamespace

    from rlfd_cli.workflow.gate import tested_settings
    from rlfd_cli.workflow.safety_verdict import as_run

    old = tested_settings({"summary": {}, "passed": True})
    assert math.isnan(old.k_max) and math.isnan(old.handle_radius)
    model = SimpleNamespace(schedule=SimpleNamespace(k_max=1800.0))
    run = as_run(old, model, SimpleNamespace(handle_radius=0.005))
    assert (run.k_max, run.handle_radius) == (1800.0, 0.005)
    kept = as_run(tested_settings({"summary": {"handle_radius_m": 0.004},
                                   "limits": {"k_max": 1500.0}}), model,
                  SimpleNamespace(handle_radius=0.005))
    assert (kept.k_max, kept.handle_radius) == (1500.0, 0.004)
