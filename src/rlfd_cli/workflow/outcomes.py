"""How a path's outcome on the task is stored: as flat attributes on its trial or run."""

from __future__ import annotations

from typing import Any

from rlfd_cli.geometry import PathOutcome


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
