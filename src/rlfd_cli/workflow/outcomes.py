"""How a path's outcome and a stored run are described: flat attributes on a trial or on a run
(/runs/<name>, docs/session-format.md). Every command that stores a run (assist, practise,
check --replay) builds its attributes here, so a new run attribute is one edit."""

from __future__ import annotations

from typing import Any

from rlfd_cli.control.phase import reference_attrs
from rlfd_cli.control.safety import SafetyLimits
from rlfd_cli.control.tnvic import ControlTable
from rlfd_cli.geometry import PathOutcome, evaluate_path
from rlfd_cli.robot.loop import AssistLog
from rlfd_cli.sim.robot import RobotParameters
from rlfd_cli.sim.scenarios import HOLD_TIME
from rlfd_cli.task.model import Task


def outcome_attrs(outcome: PathOutcome) -> dict[str, Any]:
    """success, collisions, goal_reached, final_distance_m, left_workspace, passed (JSON) and
    min_clearance_m: per gap, the smallest clearance of the handle (disc) to its wall, m."""
    return {
        "success": bool(outcome.success),
        "collisions": int(outcome.collisions),
        "collisions_by_gap": dict(outcome.collisions_by_gap),
        "passed": dict(outcome.passed),
        "passed_in_order": bool(outcome.passed_in_order),
        "goal_reached": bool(outcome.goal_reached),
        "final_distance_m": float(outcome.final_distance),
        "left_workspace": bool(outcome.left_workspace),
        "min_clearance_m": {k: float(v) for k, v in outcome.min_clearance.items()},
    }


def run_outcome(log: AssistLog, task: Task) -> dict[str, Any]:
    """The outcome attributes of a run's measured path on ``task``; a run stopped before its
    first tick has no path (no success), and a run the safety layer stopped is no success."""
    out = outcome_attrs(evaluate_path(log.position, task)) if log.t.shape[0] else {
        "success": False, "collisions": 0, "goal_reached": False,
        "final_distance_m": float("nan")}
    if log.stop_reason != "none":
        out["success"] = False
    return out


def run_attrs(log: AssistLog, table: ControlTable, limits: SafetyLimits, task: Task, *,
              mode: str, seed: int, run_index: int, fit_id: Any, task_source: str,
              wall_floor_factor: float, **extra: Any) -> dict[str, Any]:
    """The attributes every stored run has (which run of which command, on which task and
    model, how it stopped, the limits, the wall floor (``control.tuning.floor_of``: the
    table's k >= factor f_max / clearance) and the reference it ran with, its outcome), with
    the command's own ``extra`` ones between them and the outcome."""
    return {"mode": mode, "seed": seed, "run_index": run_index, "fit_id": fit_id,
            "task_source": task_source, "task_id": task.task_id,
            "stop_reason": log.stop_reason, "limits": limits.as_attrs(),
            "wall_floor_factor": wall_floor_factor,
            "reference": reference_attrs(table.phase), **extra, **run_outcome(log, task)}


def person_run_attrs(log: AssistLog, f_max: float, k_max: float, tau: float,
                     safety_events: list[dict[str, Any]], robot: RobotParameters,
                     person: dict[str, Any], side_by_side: bool) -> dict[str, Any]:
    """The extra attributes of a run with a (simulated or real) person at the handle:
    when it stopped (s, -1: it did not), the profile's f_max N, k_max N/m and tau s, the
    hold at the goal s, the safety layer's events, the robot and the person."""
    return {"stop_time_s": -1.0 if log.stop_time is None else log.stop_time,
            "f_max": f_max, "k_max": k_max, "tau": tau, "hold_time_s": HOLD_TIME,
            "safety_events": safety_events, "robot": robot.as_attrs(), "person": person,
            "side_by_side": side_by_side}
