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
