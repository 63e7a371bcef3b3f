"""Task files: reading and validating the YAML form of a task (:mod:`rlfd_cli.task.model`).

The handle moves in the plane from a start A to a goal B through the openings (gaps) of
walls; a poorly coordinated patient aims at a decoy B' instead of B. Lengths in m, times in s.
Example (``sample_data/task_two_gaps.yaml``)::

    task_id: two-gaps                 # letters, digits, '-' and '_' only
    description: free text, optional
    workspace: {x1: [0.0, 0.40], x2: [0.0, 0.30]}   # m, [min, max] of each coordinate
    start: [0.05, 0.05]               # m, A
    goal: {position: [0.30, 0.26], tolerance: 0.01}  # m, B and how close counts as reached
    decoy: [0.36, 0.24]               # m, B': where the poorly coordinated patient aims
    movement_time: 10.0               # s, nominal duration of one A -> B trial
    handle_radius: 0.005              # m, optional (default 0: the handle is a point)
    wall_thickness: 0.001             # m, optional (default 0: walls are lines)
    gaps:                             # 1 to 10, to be passed in this order
      - name: C
        centre: [0.13, 0.12]          # m, centre of the opening
        width: 0.040                  # m, width of the opening
        wall_angle_deg: 90.0          # deg from +x1: direction of the wall line
        wall_length: 0.24             # m, whole wall including the opening

Fields, bounds and their reasons are in :class:`rlfd_cli.task.model.Task`; see
:mod:`rlfd_cli.geometry` for what a gap's wall, opening and passage are.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from rlfd_cli.files.yaml_input import load_mapping, validate, validate_text
from rlfd_cli.task.model import Task


@dataclass(frozen=True)
class LoadedTask:
    """A validated task with the YAML text it came from (stored in simulated sessions)."""

    task: Task
    text: str
    source: str


def load_task(path: str | Path) -> LoadedTask:
    """Read and validate a task YAML file; errors name the file, line and field."""
    path = Path(path)
    text, data, lines = load_mapping(path, what="task")
    return LoadedTask(validate(Task, data, path, lines), text, str(path))


def task_from_text(text: str, source: str) -> Task:
    """Validate a task snapshot (as stored in a session); ``source`` names it in errors,
    e.g. ``session.h5:/task/yaml``. Raises :class:`InputError` (``SOURCE:LINE: field: ...``).
    """
    return validate_text(Task, text, source, what="task")


def _number(value: float) -> str:
    return repr(float(value))  # shortest text that reads back as the same float64


def _pair(values: tuple[float, float]) -> str:
    return f"[{_number(values[0])}, {_number(values[1])}]"


def task_yaml(task: Task, header: str = "") -> str:
    """The YAML form of ``task`` (the layout of ``sample_data/task_two_gaps.yaml``, units in
    comments), preceded by ``header`` as comment lines. Reads back as exactly ``task``."""
    import json

    lines = [f"# {line}".rstrip() for line in header.splitlines()]
    lines += [
        f"task_id: {json.dumps(task.task_id)}",
        *([f"description: {json.dumps(task.description)}"] if task.description else []),
        "workspace:              # m, [min, max] of each coordinate",
        f"  x1: {_pair(task.workspace.x1)}",
        f"  x2: {_pair(task.workspace.x2)}",
        f"start: {_pair(task.start)}     # m, point A",
        "goal:",
        f"  position: {_pair(task.goal.position)}  # m, point B",
        f"  tolerance: {_number(task.goal.tolerance)}         # m",
        f"decoy: {_pair(task.decoy)}     # m, point B'",
        f"movement_time: {_number(task.movement_time)}     # s",
        f"handle_radius: {_number(task.handle_radius)}    # m",
        f"wall_thickness: {_number(task.wall_thickness)}   # m",
        "gaps:                   # passed in this order",
    ]
    for gap in task.gaps:
        lines += [
            f"  - name: {json.dumps(gap.name)}",
            f"    centre: {_pair(gap.centre)}  # m, centre of the opening",
            f"    width: {_number(gap.width)}          # m, opening width",
            f"    wall_angle_deg: {_number(gap.wall_angle_deg)}  # deg from +x1",
            f"    wall_length: {_number(gap.wall_length)}     # m, whole wall incl. the opening",
        ]
    text = "\n".join(lines) + "\n"
    if task_from_text(text, "generated task") != task:  # pragma: no cover - a bug if it fires
        raise RuntimeError(f"task {task.task_id}: the YAML written does not read back the same")
    return text
