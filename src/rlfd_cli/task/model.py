"""The task model: the planar reaching game of the paper (section IV, Fig. 7), pure data.

The handle moves in the plane from a start A to a goal B through the openings (gaps) of
walls; a poorly coordinated patient aims at a decoy B' instead of B. Lengths in m, times in s.
This module validates a task's values and reads or writes no file: task files are read by
:mod:`rlfd_cli.files.task`, which documents their YAML form. See :mod:`rlfd_cli.geometry`
for what a gap's wall, opening and passage are.
"""

from __future__ import annotations

import math
from typing import Annotated, Any

import numpy as np
from numpy.typing import NDArray
from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    ValidationInfo,
    field_validator,
)
from pydantic_core import PydanticCustomError

from rlfd_cli.geometry import segments_distance, wall_direction, wall_distance, wall_segment
from rlfd_cli.identifiers import ID_PATTERN, PLAIN_TEXT

#: A planar rehabilitation robot's workspace is well under a metre; 5 m means a unit mistake
#: (millimetres typed as metres would be far larger still).
MAX_COORDINATE = 5.0
MAX_GAPS = 10

_CONFIG = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


def _pair(shape: str) -> BeforeValidator:
    """Accept a YAML list (or tuple) of exactly two items as a tuple; anything else is refused."""

    def check(value: Any) -> Any:
        if not isinstance(value, list | tuple):
            raise PydanticCustomError("pair_type", f"must be a list of 2 numbers {shape}")
        if len(value) != 2:
            raise PydanticCustomError(
                "pair_length", f"must be a list of 2 numbers {shape}, not {len(value)} items"
            )
        return tuple(value)

    return BeforeValidator(check)


Coordinate = Annotated[float, Field(ge=-MAX_COORDINATE, le=MAX_COORDINATE)]
#: A point (x1, x2) in m; written as a YAML list ``[x1, x2]``.
Position = Annotated[tuple[Coordinate, Coordinate], _pair("[x1, x2] in m")]
Interval = Annotated[tuple[Coordinate, Coordinate], _pair("[min, max] in m")]


def _fmt(point: tuple[float, float]) -> str:
    return f"({point[0]:g}, {point[1]:g})"


class Workspace(BaseModel):
    """The rectangle the handle may move in: x1 and x2 ranges [min, max], m."""

    model_config = _CONFIG

    x1: Interval
    x2: Interval

    @field_validator("x1", "x2")
    @classmethod
    def _ordered(cls, value: tuple[float, float]) -> tuple[float, float]:
        if not value[0] < value[1]:
            raise PydanticCustomError(
                "empty_interval",
                f"min must be smaller than max, got [{value[0]:g}, {value[1]:g}]",
            )
        return value

    @property
    def bounds(self) -> NDArray[np.float64]:
        """``[[x1_min, x1_max], [x2_min, x2_max]]``, shape (2, 2), m."""
        return np.array([self.x1, self.x2], dtype=float)

    def contains(self, point: tuple[float, float]) -> bool:
        """Whether ``point`` (x1, x2), m, is in the rectangle (bounds included)."""
        return bool(self.x1[0] <= point[0] <= self.x1[1] and self.x2[0] <= point[1] <= self.x2[1])

    def inset(self, point: tuple[float, float]) -> float:
        """How far ``point`` (x1, x2) is inside the rectangle: its distance to the nearest
        edge, m (0 on an edge, negative outside)."""
        return float(min(point[0] - self.x1[0], self.x1[1] - point[0],
                         point[1] - self.x2[0], self.x2[1] - point[1]))

    def describe(self) -> str:
        return (f"x1 [{self.x1[0]:g}, {self.x1[1]:g}], x2 [{self.x2[0]:g}, {self.x2[1]:g}] m")


class Goal(BaseModel):
    """The goal B and how close to it (m) the final position must be."""

    model_config = _CONFIG

    position: Position
    # 10 cm is a third of the paper's workspace: a larger tolerance is no longer a target.
    tolerance: Annotated[float, Field(gt=0, le=0.1, description="m, goal radius")]

    @property
    def position_array(self) -> NDArray[np.float64]:
        """B, shape (2,), m."""
        return np.array(self.position, dtype=float)


class Gap(BaseModel):
    """A wall with an opening; see :mod:`rlfd_cli.geometry` for the exact geometry."""

    model_config = _CONFIG

    name: Annotated[str, Field(pattern=ID_PATTERN)]
    centre: Position
    wall_angle_deg: Annotated[
        float, Field(ge=-360, le=360, description="deg from +x1, direction of the wall line")
    ]
    wall_length: Annotated[float, Field(gt=0, le=2, description="m, wall incl. the opening")]
    # Declared after wall_length so that its check can see it (fields validate in this order).
    width: Annotated[float, Field(gt=0, description="m, width of the opening")]

    @field_validator("width")
    @classmethod
    def _narrower_than_wall(cls, value: float, info: ValidationInfo) -> float:
        length = info.data.get("wall_length")
        if length is not None and value >= length:
            raise PydanticCustomError(
                "opening_too_wide",
                f"must be smaller than wall_length ({length:g} m), the whole wall including "
                "the opening",
            )
        return value

    @property
    def centre_array(self) -> NDArray[np.float64]:
        """Centre of the opening, shape (2,), m."""
        return np.array(self.centre, dtype=float)


def _position_inside(value: tuple[float, float], info: ValidationInfo) -> tuple[float, float]:
    _check_inside(value, info, "")
    return value


def _goal_inside(value: Goal, info: ValidationInfo) -> Goal:
    _check_inside(value.position, info, "position")
    start = info.data.get("start")
    if start is not None and math.dist(start, value.position) <= value.tolerance:
        raise PydanticCustomError(
            "goal_at_start",
            f"position {_fmt(value.position)} m is within the tolerance of the start "
            f"{_fmt(start)}: there is no movement to make")
    return value


def _gap_fits(value: Gap, info: ValidationInfo) -> Gap:
    _check_inside(value.centre, info, "centre", f" of gap {value.name!r}")
    radius = info.data.get("handle_radius")
    thickness = info.data.get("wall_thickness", 0.0) or 0.0
    if radius is not None and value.width <= 2 * radius + thickness:
        raise PydanticCustomError(
            "opening_too_narrow",
            f"width {value.width:g} m of gap {value.name!r} leaves no room for a handle of "
            f"handle_radius {radius:g} m between walls of wall_thickness {thickness:g} m "
            "(the width must exceed twice the radius plus the thickness)",
        )
    # The clear passage: where on the opening the handle's centre can cross, at least the
    # reach (handle_radius + wall_thickness / 2) from both solid pieces (rlfd_cli.geometry).
    # The workspace is convex, so its two ends inside put all of it inside.
    half = 0.5 * value.width - (radius or 0.0) - 0.5 * thickness
    ends = [(float(x1), float(x2)) for x1, x2 in (
        value.centre_array + side * half * wall_direction(value) for side in (-1, 1))]
    passage = (f" of the clear passage of gap {value.name!r} (where the handle's centre can "
               f"cross its opening, {_fmt(ends[0])} to {_fmt(ends[1])} m)")
    for end in ends:
        _check_inside(end, info, "end", passage)
    return value


def _check_inside(
    point: tuple[float, float], info: ValidationInfo, what: str, whose: str = ""
) -> None:
    """Refuse ``point``, where the handle's centre must be able to go, unless the handle (a
    disc of handle_radius) fits in the already validated workspace there: the point at least
    handle_radius inside every edge, and not on one (message: what point whose)."""
    workspace = info.data.get("workspace")  # absent if the workspace itself was invalid
    if workspace is None:
        return
    radius = info.data.get("handle_radius", 0.0) or 0.0  # absent if it was invalid
    inset = workspace.inset(point)
    if inset >= radius and inset > 0:
        return
    label = f"{what} {_fmt(point)}" if what else _fmt(point)
    where = ("outside" if inset < 0 else "on the edge of" if inset == 0 else
             f"only {inset:g} m inside")
    room = (f": the handle (handle_radius {radius:g} m) must fit inside, at least "
            f"{radius:g} m from every edge" if radius > 0 else ": it must be inside")
    raise PydanticCustomError(
        "outside_workspace",
        f"{label} m{whose} is {where} the workspace {workspace.describe()}{room}",
    )


class Task(BaseModel):
    """One reaching task: workspace, A, B, B', duration, handle size and gaps. Units m, s."""

    model_config = _CONFIG

    task_id: Annotated[str, Field(pattern=ID_PATTERN)]
    description: Annotated[str | None, Field(max_length=2000, pattern=PLAIN_TEXT)] = None
    # The fields below are validated in this order; each point the handle must reach (A, B,
    # B') and each gap's opening is checked against the workspace and the handle's size, so
    # those two come first.
    workspace: Workspace
    # A handle cap larger than 5 cm radius would not fit the paper's 2.5-4 cm gaps.
    handle_radius: Annotated[float, Field(ge=0, le=0.05, description="m, handle radius")] = 0.0
    # Walls drawn on the paper's LCD are lines; a physical wall thicker than 2 cm would not
    # leave the paper's 2.5-4 cm gaps.
    wall_thickness: Annotated[float, Field(ge=0, le=0.02,
                                           description="m, thickness of the walls")] = 0.0
    start: Annotated[Position, AfterValidator(_position_inside)]
    goal: Annotated[Goal, AfterValidator(_goal_inside)]
    decoy: Annotated[Position, AfterValidator(_position_inside)]
    # The paper's trials take about 10 s; under 1 s is a ballistic movement, not an assisted
    # reaching task, and 2 minutes is beyond any single reaching trial.
    movement_time: Annotated[float, Field(ge=1, le=120, description="s, nominal A->B time")]
    gaps: Annotated[
        list[Annotated[Gap, AfterValidator(_gap_fits)]],
        Field(min_length=1, max_length=MAX_GAPS),
    ]

    @field_validator("gaps")
    @classmethod
    def _unique_names(cls, value: list[Gap]) -> list[Gap]:
        first: dict[str, int] = {}
        for index, gap in enumerate(value):
            if gap.name in first:
                raise PydanticCustomError(
                    "duplicate_gap_name",
                    f"gap name {gap.name!r} is used twice (gaps.{first[gap.name]} and "
                    f"gaps.{index}): names must be unique",
                )
            first[gap.name] = index
        return value

    @field_validator("gaps")
    @classmethod
    def _ends_clear_of_walls(cls, value: list[Gap], info: ValidationInfo) -> list[Gap]:
        radius = (info.data.get("handle_radius", 0.0) or 0.0) + 0.5 * (
            info.data.get("wall_thickness", 0.0) or 0.0)
        goal = info.data.get("goal")
        # Every point the handle is sent to: A, B, and B' (where the patient aims).
        ends = [("start", info.data.get("start")),
                ("goal", None if goal is None else goal.position),
                ("decoy", info.data.get("decoy"))]
        for what, point in ends:
            if point is None:
                continue
            for gap in value:
                if float(wall_distance(np.array([point]), gap)[0]) <= radius:
                    raise PydanticCustomError(
                        "end_on_wall",
                        f"the {what} {_fmt(point)} m touches the wall of gap {gap.name!r}: "
                        "move the wall or the point")
        return value

    @field_validator("gaps")
    @classmethod
    def _walls_apart(cls, value: list[Gap], info: ValidationInfo) -> list[Gap]:
        """Walls of different gaps may not cross or touch (whole walls, openings included):
        a wall through another gap's opening blocks it, and crossing walls make the order of
        the passages (and each gap's frame) ambiguous."""
        thickness = info.data.get("wall_thickness", 0.0) or 0.0
        segments = [wall_segment(gap) for gap in value]
        for i, first in enumerate(value):
            for j in range(i + 1, len(value)):
                if segments_distance(segments[i], segments[j]) <= thickness:
                    raise PydanticCustomError(
                        "walls_cross",
                        f"the walls of gaps {first.name!r} and {value[j].name!r} cross or "
                        f"touch (walls of wall_thickness {thickness:g} m): move, turn or "
                        "shorten one")
        return value

    @property
    def reach(self) -> float:
        """m: how far the handle's centre must stay from a wall's centre line,
        ``handle_radius + wall_thickness / 2`` (see :mod:`rlfd_cli.geometry`)."""
        return self.handle_radius + 0.5 * self.wall_thickness

    @property
    def workspace_bounds(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """((x1_min, x1_max), (x2_min, x2_max)) of the workspace, m, as the safety layer
        takes them."""
        (a, b), (c, d) = self.workspace.x1, self.workspace.x2
        return (float(a), float(b)), (float(c), float(d))

    @property
    def start_array(self) -> NDArray[np.float64]:
        """A, shape (2,), m."""
        return np.array(self.start, dtype=float)

    @property
    def goal_array(self) -> NDArray[np.float64]:
        """B, shape (2,), m."""
        return self.goal.position_array

    @property
    def decoy_array(self) -> NDArray[np.float64]:
        """B', shape (2,), m."""
        return np.array(self.decoy, dtype=float)

    @property
    def gap_names(self) -> tuple[str, ...]:
        """The gap names in the order they are to be passed."""
        return tuple(gap.name for gap in self.gaps)
