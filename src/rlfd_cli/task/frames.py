"""Task frames for the task-parameterised GMM (issue 13; Calinon 2016, "A tutorial on
task-parameterized movement learning and retrieval", sec. 2): pure numpy, no I/O.

A frame j is an affine map from frame coordinates y (frame units) to the plane (m):
``x = A_j y + b_j`` with ``A_j`` (2, 2) its axes as columns (m per frame unit) and ``b_j``
(2,) its origin (m). A task with gaps G_1..G_n in passing order has P = n + 2 frames:

* ``start``: origin A; axis 1 the unit vector from A toward the first gap's centre, axis 2
  axis 1 turned by +90 degrees. Orthonormal (frame units m).
* ``gap:NAME`` for each gap: origin the gap's centre; axis 1 the passage normal (unit,
  :func:`rlfd_cli.geometry.passage_normal`) oriented in the direction of travel, i.e. so that
  it points from the previous point (A or the previous gap's centre) toward the next point
  (the next gap's centre or B); axis 2 axis 1 turned by +90 degrees (so along the wall) and
  scaled by the opening's width. So y1 is the distance across the wall in m and y2 the
  position along the wall in *opening widths*: passing a quarter of the opening off centre
  is y2 = 0.25 on a gap of any width. This A_j is not orthonormal.
* ``goal``: origin B; axis 1 the unit vector from the last gap's centre toward B, axis 2
  turned by +90 degrees. Orthonormal.

Why these choices:

* Orienting the normal by the travel direction makes a wall given as ``a`` or ``a + 180``
  degrees (the same wall) give the same frame, and two layouts whose gaps are crossed the same
  way agree in frame coordinates.
* Turning axis 1 by +90 degrees (instead of using the wall's own direction) keeps every frame
  right-handed, so rotating and translating a whole layout rotates and translates every
  frame the same way (equivariance); a mirrored layout is not covered.
* The start and goal frames point toward / away from the nearest gap: the movement leaves A
  toward the first gap and arrives at B from the last one, so a moved gap turns the start
  and the end of the movement with it. They are not scaled: how a patient's hand rests at A
  or B does not depend on the layout's size.
* Scaling the wall axis by the width makes the demonstrated lateral spread in a gap
  proportional to its opening (a narrower gap gives a stiffer passage) and maps the
  demonstrated offset within the opening to the same fraction of a resized one.

Time is not a frame coordinate: the task-parameterised model transforms (t, x) by the block
diagonal [[1, 0], [0, A_j]] and offset (0, b_j).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from rlfd_cli.geometry import passage_normal

if TYPE_CHECKING:
    from rlfd_cli.task.model import Task

#: Version of the frame definition below; stored with a model so that a later change of the
#: definition is detected instead of silently reproducing in other frames.
FRAMES_VERSION = 1


@dataclass(frozen=True)
class TaskFrames:
    """The P frames of one layout: names (P,), axes A (P, 2, 2) as columns (m per frame unit)
    and origins b (P, 2) (m); x = A[j] @ y + b[j]."""

    names: tuple[str, ...]
    A: NDArray[np.float64]
    b: NDArray[np.float64]

    @property
    def n_frames(self) -> int:
        return len(self.names)

    def to_frame(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """Points x (N, 2) m in every frame: y (P, N, 2), y[j] = A_j^-1 (x - b_j)."""
        x = np.asarray(x, dtype=float)
        return np.einsum("pij,pnj->pni", np.linalg.inv(self.A), x[None] - self.b[:, None])

    def from_frame(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """Frame coordinates y (P, N, 2) back to the plane: x (P, N, 2), x[j] = A_j y[j] + b_j."""
        return np.einsum("pij,pnj->pni", self.A, np.asarray(y, dtype=float)) + self.b[:, None]


def _turn(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """v (2,) turned by +90 degrees."""
    return np.array([-v[1], v[0]])


def _unit(v: NDArray[np.float64], what: str) -> NDArray[np.float64]:
    norm = float(np.hypot(v[0], v[1]))
    if norm <= 1e-9:
        raise ValueError(f"cannot orient the {what} frame: the two points that define its "
                         "direction coincide")
    return v / norm


def task_frames(task: Task) -> TaskFrames:
    """The frames of a task (module docstring): start, each gap in passing order, goal."""
    a, goal = task.start_array, task.goal_array
    centres = [gap.centre_array for gap in task.gaps]
    names = ["start"]
    axes = [np.column_stack([e := _unit(centres[0] - a, "start"), _turn(e)])]
    origins = [a]
    for i, gap in enumerate(task.gaps):
        before = a if i == 0 else centres[i - 1]
        after = goal if i == len(task.gaps) - 1 else centres[i + 1]
        normal = passage_normal(gap)
        if float(normal @ (after - before)) < 0:
            normal = -normal
        names.append(f"gap:{gap.name}")
        axes.append(np.column_stack([normal, _turn(normal) * gap.width]))
        origins.append(gap.centre_array)
    names.append("goal")
    e = _unit(goal - centres[-1], "goal")
    axes.append(np.column_stack([e, _turn(e)]))
    origins.append(goal)
    return TaskFrames(tuple(names), np.array(axes, dtype=float), np.array(origins, dtype=float))


def check_compatible(reference: TaskFrames | tuple[str, ...], other: TaskFrames,
                     what: str) -> None:
    """Refuse frames whose names (hence number, names and order of gaps) differ from the
    reference's (frames, or a model's frame names).

    ``what`` names the other layout in the message (e.g. "the task NEW.yaml"). Raises
    ValueError with a one-line reason.
    """
    names = reference.names if isinstance(reference, TaskFrames) else tuple(reference)
    if names == other.names:
        return
    ref, new = ", ".join(names), ", ".join(other.names)
    if len(names) != len(other.names):
        reason = f"{len(other.names) - 2} gap(s) instead of the model's {len(names) - 2}"
    else:
        reason = "other gap names or another passing order"
    raise ValueError(f"{what} has frames ({new}) but the model was fitted with ({ref}): "
                     f"{reason}")


def frames_description() -> dict[str, object]:
    """How the frames are built, JSON-able (stored with a task-parameterised model)."""
    return {
        "version": FRAMES_VERSION,
        "map": "x = A_j y + b_j; A_j columns are the frame axes (m per frame unit), b_j the "
               "origin (m); time is not transformed: (t, x) = blockdiag(1, A_j) (t, y) + "
               "(0, b_j)",
        "order": ["start", "gap:<name> for each gap in passing order", "goal"],
        "frames": {
            "start": {"origin": "start A",
                      "axis_1": "unit vector from A toward the first gap's centre",
                      "axis_2": "axis_1 turned by +90 degrees",
                      "units": "m, m"},
            "gap:<name>": {"origin": "the gap's centre",
                           "axis_1": "passage normal (unit) oriented from the previous point "
                                     "(A or the previous gap's centre) toward the next point "
                                     "(the next gap's centre or B)",
                           "axis_2": "axis_1 turned by +90 degrees, times the gap's width",
                           "units": "m across the wall, opening widths along the wall"},
            "goal": {"origin": "goal B",
                     "axis_1": "unit vector from the last gap's centre toward B",
                     "axis_2": "axis_1 turned by +90 degrees",
                     "units": "m, m"},
        },
    }
