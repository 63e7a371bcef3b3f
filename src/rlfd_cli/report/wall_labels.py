"""Labels on the task's plane: each gap's name beside its own opening, clear of every wall,
and labels along a path (Fig. 8a's times) clear of the walls, of the A, B and B′ markers
and of the labels already there (A, B, B′, the gaps). Placed once the axes' limits are
final (report.placement)."""

from __future__ import annotations

from collections.abc import Sequence

from rlfd_cli.report import mpl_setup  # noqa: F401  (first: see its docstring)

# isort: split
import numpy as np
from matplotlib.axes import Axes
from matplotlib.text import Text
from matplotlib.transforms import Bbox

from rlfd_cli.geometry import wall_direction, wall_pieces
from rlfd_cli.report.placement import (
    LABEL_BOX,
    best_spot,
    box_at,
    figure_of,
    line_points,
    renderer,
    taken_boxes,
    text_half_size,
)
from rlfd_cli.task.model import Task

#: Half the walls' drawn line width (points; figures.plot_task draws them 4 pt wide) and
#: the room kept between a label and a wall (points).
WALL_HALF_PT = 2.0
WALL_ROOM_PT = 2.0


def wall_segments(ax: Axes, task: Task, scale: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Every solid wall piece of ``task`` as a display segment (p, q)."""
    out = []
    for gap in task.gaps:
        for piece in wall_pieces(gap):
            p, q = ax.transData.transform(np.asarray(piece) * scale)
            out.append((p, q))
    return out


#: Points: half the size of the A, B and B′ markers (plot_task: B's star is 11 pt).
MARKER_HALF_PT = 6.0


def marker_boxes(ax: Axes, task: Task | None, scale: float) -> list[Bbox]:
    """Display boxes of the A, B and B′ markers, which no label may hide."""
    if task is None:
        return []
    half = np.full(2, _px(ax, MARKER_HALF_PT))
    return [box_at(ax.transData.transform(np.asarray(p) * scale), half)
            for p in (task.start, task.goal.position, task.decoy)]


def _px(ax: Axes, points: float) -> float:
    return points * figure_of(ax).dpi / 72.0


def gap_candidates(ax: Axes, gap, half: np.ndarray, scale: float,
                   room_px: float) -> tuple[list[np.ndarray], list[float]]:
    """Display centres for the label of ``gap`` (half sizes ``half``) and the cost of each
    (its distance from the opening's centre): beside either solid piece, on either side of
    the wall, starting at the opening's edge and moving out along the piece; then beyond
    either end of the wall."""
    to = ax.transData.transform
    centre = to(np.asarray(gap.centre) * scale)
    ahead = to((np.asarray(gap.centre) + 0.01 * wall_direction(gap)) * scale) - centre
    px_per_m = float(np.hypot(*ahead)) / 0.01
    u = ahead / max(np.hypot(*ahead), 1e-9)
    n = np.array([-u[1], u[0]])
    along = abs(u[0]) * half[0] + abs(u[1]) * half[1]  # the box's half extent along u
    across = abs(n[0]) * half[0] + abs(n[1]) * half[1]
    half_w, half_l = gap.width / 2 * px_per_m, gap.wall_length / 2 * px_per_m
    out, cost = [], []
    for step in range(4):
        a = half_w + along + room_px + step * 2 * along
        if a + along > half_l + along:  # past the wall's end: handled below
            break
        for su in (1, -1):
            for sn in (1, -1):
                out.append(centre + su * a * u + sn * (across + room_px) * n)
                cost.append(a)
    for su in (1, -1):
        a = half_l + along + room_px
        out.append(centre + su * a * u)
        cost.append(a)
    for sn in (1, -1):  # in front of the opening: last, it sits where paths go through
        b = across + room_px * 3
        out.append(centre + sn * b * n)
        cost.append(4 * (half_l + b))
    return out, cost


def label_gaps(ax: Axes, task: Task, colour: str, scale: float,
               clearance_m: float = 0.0) -> list[Text]:
    """Name each gap beside its own opening: of the candidate spots (gap_candidates), the
    nearest whose box stays inside the axes, meets no wall (nor comes within
    ``clearance_m`` of one: the check page's band of the handle's reach) and no label
    already placed, and is nearer this gap's opening than any other's, hiding the fewest
    points of the lines drawn."""
    ax.apply_aspect()
    segments = wall_segments(ax, task, scale)
    origin = ax.transData.transform((0.0, 0.0))
    px_per_m = float(np.hypot(*(ax.transData.transform((scale, 0.0)) - origin)))
    pad = _px(ax, WALL_HALF_PT + 0.5) + clearance_m * px_per_m
    room = _px(ax, WALL_HALF_PT + WALL_ROOM_PT) + clearance_m * px_per_m
    points = line_points(ax)
    centres = [ax.transData.transform(np.asarray(g.centre) * scale) for g in task.gaps]
    taken = taken_boxes(ax) + marker_boxes(ax, task, scale)
    placed = []
    for k, gap in enumerate(task.gaps):
        text = ax.text(0, 0, f"gap {gap.name}", fontsize=8, color=colour, weight="bold",
                       ha="center", va="center", bbox=LABEL_BOX, zorder=7, gid="gap-label",
                       transform=None)
        half = text_half_size(text)
        spots, cost = gap_candidates(ax, gap, half, scale, room)
        for i, spot in enumerate(spots):  # a spot nearer another gap is read as its label
            own = np.hypot(*(spot - centres[k]))
            if any(np.hypot(*(spot - c)) < own for j, c in enumerate(centres) if j != k):
                cost[i] += 1e6
        spot, _ = best_spot(spots, half, ax.bbox, segments, pad, taken, points,
                            [c / 10 for c in cost])
        taken.append(box_at(spot, half))
        text.set_transform(ax.transData)
        text.set_position(tuple(ax.transData.inverted().transform(spot)))
        placed.append(text)
    return placed


#: Directions tried for an A/B/B′ label around its marker after the one it is drawn in.
COMPASS = [np.array(d, dtype=float) / np.hypot(*d) for d in
           ((-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1))]


def place_task_labels(ax: Axes, task: Task, scale: float) -> None:
    """Move each A, B and B′ label (plot_task draws it at a fixed offset) to the first
    spot around its marker, its own direction first, whose box stays inside the axes and
    meets no wall, no other marker and no label placed before it (B′ near the workspace's
    corner ran over the axes' frame)."""
    ax.apply_aspect()
    segments = wall_segments(ax, task, scale)
    pad = _px(ax, WALL_HALF_PT + 0.5)
    markers = marker_boxes(ax, task, scale)
    anchors = [ax.transData.transform(np.asarray(p) * scale)
               for p in (task.start, task.goal.position, task.decoy)]
    r = renderer(figure_of(ax))
    labels = [t for t in ax.texts if t.get_gid() == "task-label"]
    taken: list[Bbox] = []
    px_per_pt = _px(ax, 1.0)
    for text in labels:
        at = ax.transData.transform(text.xy)  # type: ignore[attr-defined]
        k = int(np.argmin([np.hypot(*(at - a)) for a in anchors]))
        box = text.get_window_extent(r)
        half = np.array([box.width / 2 + 1.0, box.height / 2 + 1.0])
        own = np.array([(box.x0 + box.x1) / 2, (box.y0 + box.y1) / 2]) - at
        ways = [own / max(np.hypot(*own), 1e-9), *COMPASS]
        reach = _px(ax, MARKER_HALF_PT) + 1.0
        spots = [at + d * (abs(d[0]) * half[0] + abs(d[1]) * half[1] + reach) for d in ways]
        others = [m for j, m in enumerate(markers) if j != k]
        spot, _ = best_spot(spots, half, ax.bbox, segments, pad, taken + others,
                            np.empty((0, 2)), list(range(len(spots))))
        offset = (spot - at) / px_per_pt
        text.set_horizontalalignment("center")
        text.set_verticalalignment("center")
        text.xyann = (float(offset[0]), float(offset[1]))  # type: ignore[attr-defined]
        taken.append(box_at(spot, half))


def label_along(ax: Axes, texts: Sequence[str],
                spots: Sequence[Sequence[tuple[np.ndarray, np.ndarray]]],
                task: Task | None, scale: float, **style) -> list[Text]:
    """Label ``texts[i]`` beside the first of its candidate spots ``spots[i]`` (display
    anchor and unit direction: the box is put just beyond the anchor that way) whose box
    stays in the axes and meets no wall and no label already placed; a label with no such
    spot is left out (a time label is a guide, not data)."""
    ax.apply_aspect()
    segments = wall_segments(ax, task, scale) if task is not None else []
    pad = _px(ax, WALL_HALF_PT + 0.5)
    taken = taken_boxes(ax) + marker_boxes(ax, task, scale)
    placed = []
    for label, options in zip(texts, spots, strict=True):
        text = ax.text(0, 0, label, ha="center", va="center", transform=None, **style)
        half = text_half_size(text)
        centres = [anchor + direction * (abs(direction[0]) * half[0]
                                         + abs(direction[1]) * half[1] + 2.0)
                   for anchor, direction in options]
        spot, clear = best_spot(centres, half, ax.bbox, segments, pad,
                                taken, np.empty((0, 2)),
                                list(range(len(options))))
        if not clear:
            text.remove()
            continue
        text.set_transform(ax.transData)
        text.set_position(tuple(ax.transData.inverted().transform(spot)))
        taken.append(box_at(spot, half))
        placed.append(text)
    return placed
