"""Task geometry: walls with openings (gaps), crossings, collisions, and how a path did.

Pure numpy, no I/O. All lengths are in metres, points are rows ``(x1, x2)``; a *path* is an
``(n, 2)`` array of handle positions sampled in time, and *step* ``i`` is the straight move
from ``path[i]`` to ``path[i + 1]`` (so a path of ``n`` samples has ``n - 1`` steps).

A gap (:class:`rlfd_cli.task.model.Gap`) is a wall segment through ``centre`` along the unit
vector ``u = (cos a, sin a)`` (``a = wall_angle_deg``), from ``centre - L/2 u`` to
``centre + L/2 u`` (``L = wall_length``). In the gap's frame a point has the coordinates

* ``s = (p - centre) . u``  along the wall, and
* ``n = (p - centre) . nu`` across it, with ``nu = (-sin a, cos a)`` (:func:`passage_normal`,
  ``u`` turned by +90 degrees).

The opening is the *open* interval ``|s| < w/2`` (``w = width``); the wall is the two *closed*
solid pieces ``w/2 <= |s| <= L/2``. So a path that crosses the wall line exactly at an edge of
the opening hits the wall, and one that crosses beyond ``|s| = L/2`` went around the wall's end.

Crossing a line, deterministically (also when samples lie exactly on it):
a sample with ``n == 0`` is on the line and keeps the side of the last sample before it that
was off the line (of the first one after it, if the path starts on the line). A step crosses
the line when the side changes; the crossing point is where the step meets the line, which for
a step starting on the line is its start. Hence: touching the line and going back to the same
side is no crossing; reaching the line and going on to the other side is one crossing (at the
step that leaves the line); moving along the line is no crossing; a path entirely on the line
never crosses it. A *passage* is a crossing through the opening, in either direction. The
result is symmetric in the direction of the normal (and so the same
whichever way a wall's angle is given, ``a`` or ``a + 180``).

Collisions with a gap's wall. The handle is a disc of radius ``r`` (``handle_radius``) and a
wall may have a thickness ``h`` (``wall_thickness``): each solid piece is then the set of points
within ``h/2`` of its centre line (a capsule, rounded at the ends), so the clear opening is
``w - h`` and the handle's centre must keep a distance of at least ``rho = r + h/2`` (the
*reach*) from the centre line of each piece. Exact geometry for the whole movement, not only
at the samples: a step is the straight segment the centre swept between two samples, and its
distance to a piece is the segment-to-segment distance (:func:`swept_distance`). A sample
*touches* the wall when its distance to a solid piece is below ``rho`` (or 0 for a point on a
piece of a point handle, ``rho = 0``); a step is *in contact* when its swept distance is below
``rho`` or 0 (for ``rho = 0``: the step crosses or touches a piece). The *clearance* to a wall
is the smallest swept distance minus ``rho`` (m; negative: the disc overlapped the wall by that
much). A collision *episode* is a maximal run of contact in the time line ``sample 0, step 0,
sample 1, step 1, ...``: consecutive touching samples and contact steps count once. So grazing
a wall for many samples is one collision; going through a wall and back is two when the sample
in between is clear of the wall. The count does not change when the path is run backwards or
when samples are repeated (a robot at rest logs the same position many times).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray


# What this module reads of a task, as structural types: :mod:`rlfd_cli.task.model`'s validated
# Gap, Workspace and Task satisfy them, and geometry stays below the task layer (no import of it).
class Gap(Protocol):
    """A wall with one opening: the fields of :class:`rlfd_cli.task.model.Gap` read here."""

    @property
    def name(self) -> str: ...
    @property
    def centre(self) -> tuple[float, float]: ...  # m, centre of the opening
    @property
    def wall_angle_deg(self) -> float: ...  # degrees, direction of the wall
    @property
    def wall_length(self) -> float: ...  # m, the wall including the opening
    @property
    def width(self) -> float: ...  # m, width of the opening


class Workspace(Protocol):
    """The workspace rectangle: ``x1`` and ``x2`` are (min, max) in m."""

    @property
    def x1(self) -> tuple[float, float]: ...
    @property
    def x2(self) -> tuple[float, float]: ...


class Goal(Protocol):
    """The goal B: ``position`` (m) and ``tolerance`` (m, radius)."""

    @property
    def position(self) -> tuple[float, float]: ...
    @property
    def tolerance(self) -> float: ...


class Task(Protocol):
    """What :func:`evaluate_path` reads of :class:`rlfd_cli.task.model.Task`."""

    @property
    def gaps(self) -> Sequence[Gap]: ...
    @property
    def goal(self) -> Goal: ...
    @property
    def workspace(self) -> Workspace: ...
    @property
    def reach(self) -> float: ...  # m, handle radius + half the wall thickness

FloatArray = NDArray[np.float64]
IndexArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]

#: (cos, sin) of multiples of 90 degrees, exact, so axis-aligned walls have exact geometry.
_EXACT_UNIT = {0.0: (1.0, 0.0), 90.0: (0.0, 1.0), 180.0: (-1.0, 0.0), 270.0: (0.0, -1.0)}


# --- vectors and the parts of a gap -------------------------------------------------------


def unit_vector(angle_deg: float) -> FloatArray:
    """``(cos a, sin a)`` for ``a`` in degrees from +x1, shape (2,); exact for multiples of 90."""
    exact = _EXACT_UNIT.get(float(angle_deg) % 360.0)
    if exact is not None:
        return np.array(exact)
    angle = np.deg2rad(angle_deg)
    return np.array([np.cos(angle), np.sin(angle)])


def wall_direction(gap: Gap) -> FloatArray:
    """Unit vector ``u`` along the gap's wall, shape (2,)."""
    return unit_vector(gap.wall_angle_deg)


def passage_normal(gap: Gap) -> FloatArray:
    """Unit vector perpendicular to the wall, ``u`` turned by +90 degrees, shape (2,).

    For ``wall_angle_deg`` 0 (a horizontal wall) it is +x2; for 90 (a vertical wall) it is -x1.
    Which way a path goes through a gap does not matter to :func:`evaluate_path`.
    """
    u = wall_direction(gap)
    return np.array([-u[1], u[0]])


def _points_along(gap: Gap, s: Sequence[float]) -> FloatArray:
    """The points ``centre + s_j u`` for offsets ``s`` (m) along the wall, shape (len(s), 2)."""
    centre = np.array(gap.centre, dtype=float)
    return centre + np.asarray(s, dtype=float)[:, None] * wall_direction(gap)


def wall_segment(gap: Gap) -> FloatArray:
    """The whole wall line including the opening, ``[start, end]``, shape (2, 2), m."""
    half = gap.wall_length / 2
    return _points_along(gap, [-half, half])


def opening_segment(gap: Gap) -> FloatArray:
    """The opening ``[centre - w/2 u, centre + w/2 u]``, shape (2, 2), m (ends excluded)."""
    half = gap.width / 2
    return _points_along(gap, [-half, half])


def wall_pieces(gap: Gap) -> FloatArray:
    """The two solid pieces ``[[start, end], [start, end]]``, shape (2, 2, 2), m (ends included).

    Piece 0 is ``s`` in ``[-L/2, -w/2]``, piece 1 is ``s`` in ``[w/2, L/2]``.
    """
    half_l, half_w = gap.wall_length / 2, gap.width / 2
    return _points_along(gap, [-half_l, -half_w, half_w, half_l]).reshape(2, 2, 2)


# --- frames, crossings, distances ---------------------------------------------------------


def _as_points(points: ArrayLike, what: str = "points") -> FloatArray:
    """``points`` as a finite float array of shape (n, 2) with n >= 1, else ValueError."""
    array = np.asarray(points, dtype=float)
    if array.ndim != 2 or array.shape[1] != 2 or array.shape[0] == 0:
        raise ValueError(f"{what} must have shape (n, 2) with n >= 1, got {array.shape}")
    if not np.isfinite(array).all():
        raise ValueError(f"{what} contains NaN or infinite values")
    return array


def _frame(points: FloatArray, origin: FloatArray, u: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Coordinates (s, n) of ``points`` (n, 2) along unit ``u`` and along ``u`` turned +90°."""
    rel = points - origin
    s = rel @ u
    n = rel[:, 1] * u[0] - rel[:, 0] * u[1]
    return s, n


def to_gap_frame(points: ArrayLike, gap: Gap) -> FloatArray:
    """``points`` (n, 2) in the gap's frame, (n, 2): columns ``s`` (along the wall), ``n``, m."""
    s, n = _frame(_as_points(points), np.array(gap.centre, dtype=float), wall_direction(gap))
    return np.column_stack([s, n])


def _line_crossings(s: FloatArray, n: FloatArray) -> tuple[IndexArray, FloatArray, FloatArray]:
    """Crossings of the line ``n = 0`` by the path with frame coordinates ``s``, ``n`` (each (m,)).

    Returns ``(steps, s_cross, fraction)``: the step indices that cross (sorted), where along
    the line each crosses (``s``), and how far along the step (in [0, 1)). See the module
    docstring for the convention on samples exactly on the line.
    """
    off_line = n != 0
    if not off_line.any():
        empty = np.empty(0)
        return np.empty(0, dtype=np.intp), empty, empty
    # Index of the sample whose side each sample takes: itself when off the line, else the last
    # off-line sample before it (the first off-line sample for a path starting on the line).
    source = np.where(off_line, np.arange(n.size), 0)
    first = int(np.argmax(off_line))
    source[:first] = first
    np.maximum.accumulate(source, out=source)
    side = n[source] > 0
    steps = np.flatnonzero(side[1:] != side[:-1])
    # A change of side implies n[k + 1] != 0 and n[k] is 0 or of the other sign: no 0/0.
    n0, n1 = n[steps], n[steps + 1]
    fraction = n0 / (n0 - n1)
    s_cross = s[steps] + fraction * (s[steps + 1] - s[steps])
    return steps, s_cross, fraction


def crossings(path: ArrayLike, seg: ArrayLike, *, closed: bool = True) -> IndexArray:
    """Indices ``i`` of the steps ``path[i] -> path[i + 1]`` that cross the segment ``seg``.

    ``path``: (n, 2) m; ``seg``: (2, 2) m, ``[start, end]``, of non-zero length. A step crosses
    when it goes from one side of the segment's line to the other (samples exactly on the line
    follow the convention of the module docstring) at a point of the segment; with ``closed``
    the segment's end points belong to it, otherwise not. Returns a sorted int array (may be
    empty). Vectorised over all steps.
    """
    points = _as_points(path, "path")
    segment = np.asarray(seg, dtype=float)
    if segment.shape != (2, 2) or not np.isfinite(segment).all():
        raise ValueError(f"seg must be a finite (2, 2) array [start, end], got {segment.shape}")
    direction = segment[1] - segment[0]
    length = float(np.hypot(*direction))
    if length == 0:
        raise ValueError("seg has zero length")
    s, n = _frame(points, segment[0], direction / length)
    steps, s_cross, _ = _line_crossings(s, n)
    if closed:
        on_segment = (s_cross >= 0) & (s_cross <= length)
    else:
        on_segment = (s_cross > 0) & (s_cross < length)
    return steps[on_segment]


def segment_distance(points: ArrayLike, seg: ArrayLike) -> FloatArray:
    """Euclidean distance (m) of each of ``points`` (n, 2) to the closed segment ``seg`` (2, 2)."""
    p = _as_points(points)
    a, b = np.asarray(seg, dtype=float)
    d = b - a
    length2 = float(d @ d)
    t = np.zeros(len(p)) if length2 == 0 else np.clip((p - a) @ d / length2, 0.0, 1.0)
    return np.hypot(*(p - a - t[:, None] * d).T)


def segments_distance(seg_a: ArrayLike, seg_b: ArrayLike) -> float:
    """Distance (m) between two closed segments ``[start, end]`` (each (2, 2), m): 0 when
    they cross or touch, else the smallest distance of an end of one to the other."""
    a = np.asarray(seg_a, dtype=float)
    b = np.asarray(seg_b, dtype=float)

    def side(origin: FloatArray, direction: FloatArray, point: FloatArray) -> float:
        rel = point - origin
        return float(np.sign(direction[0] * rel[1] - direction[1] * rel[0]))

    da, db = a[1] - a[0], b[1] - b[0]
    if (side(b[0], db, a[0]) * side(b[0], db, a[1]) < 0
            and side(a[0], da, b[0]) * side(a[0], da, b[1]) < 0):
        return 0.0  # a proper crossing (touching and collinear overlaps give 0 below)
    return float(min(segment_distance(a, b).min(), segment_distance(b, a).min()))


def _piece_distance(s: FloatArray, n: FloatArray, gap: Gap) -> FloatArray:
    """Distance (m) from frame coordinates to the nearer solid piece of the gap's wall."""
    along = np.abs(s)
    outside = np.maximum(np.maximum(gap.width / 2 - along, along - gap.wall_length / 2), 0.0)
    return np.hypot(outside, n)


def _point_to_step(ps: float, s0: FloatArray, n0: FloatArray, s1: FloatArray,
                   n1: FloatArray) -> FloatArray:
    """Distance (m) of the point ``(ps, 0)`` (frame coordinates) to the steps (s0, n0)-(s1, n1)."""
    ds, dn = s1 - s0, n1 - n0
    length2 = ds * ds + dn * dn
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.where(length2 > 0, ((ps - s0) * ds - n0 * dn) / length2, 0.0)
    u = np.clip(u, 0.0, 1.0)
    return np.hypot(s0 + u * ds - ps, n0 + u * dn)


def _swept_frame(s: FloatArray, n: FloatArray, gap: Gap) -> FloatArray:
    """Distance (m) from each step ``i -> i + 1`` of frame coordinates ``s``, ``n`` (shape
    (m, ...), steps along axis 0) to the nearer solid piece: shape (m - 1, ...)."""
    s0, s1, n0, n1 = s[:-1], s[1:], n[:-1], n[1:]
    ends = np.minimum(_piece_distance(s0, n0, gap), _piece_distance(s1, n1, gap))
    half_w, half_l = gap.width / 2, gap.wall_length / 2
    for edge in (-half_l, -half_w, half_w, half_l):  # the pieces' end points, to the step
        ends = np.minimum(ends, _point_to_step(edge, s0, n0, s1, n1))
    # A step that goes from one side of the wall line to the other (or touches it) at a point
    # of a solid piece meets the piece: distance 0. (Steps along the line are covered above.)
    # Signs, not the product n0 * n1 (which underflows to 0 for tiny coordinates).
    straddle = (np.sign(n0) * np.sign(n1) <= 0) & ((n0 != 0) | (n1 != 0))
    with np.errstate(invalid="ignore", divide="ignore"):
        fraction = np.where(straddle, n0 / np.where(straddle, n0 - n1, 1.0), 0.0)
    along = np.abs(s0 + fraction * (s1 - s0))
    meets = straddle & (along >= half_w) & (along <= half_l)
    return np.where(meets, 0.0, ends)


def swept_distance(path: ArrayLike, gap: Gap) -> FloatArray:
    """Exact distance (m) from each step of ``path`` (n, 2), the segment ``path[i] ->
    path[i + 1]``, to the nearer solid piece of the gap's wall (centre lines): shape (n - 1,).

    The segment-to-segment distance: 0 when the step meets a piece, else the smallest of the
    distances of the step's ends to the pieces and of the pieces' ends to the step.
    """
    s, n = _frame(_as_points(path, "path"), np.array(gap.centre, dtype=float),
                  wall_direction(gap))
    return _swept_frame(s, n, gap)


def min_clearance_batch(x1: FloatArray, x2: FloatArray, gap: Gap, reach: float) -> FloatArray:
    """Smallest clearance (m) of B paths to the gap's wall: ``x1``, ``x2`` (n, B) m, the paths
    side by side (n >= 2); returns (B,): min over steps of the swept distance minus ``reach``
    (handle radius + half the wall thickness). Negative: the disc overlapped the wall.

    Same result as the minimum of :func:`swept_distance`, faster: a step's distance is at
    least the nearer of its ends' distances less its length, so the exact segment distance is
    computed only for the steps that could beat the best end distance of their run.
    """
    u = wall_direction(gap)
    c1, c2 = gap.centre
    r1, r2 = x1 - c1, x2 - c2
    s = r1 * u[0] + r2 * u[1]
    n = r2 * u[0] - r1 * u[1]
    at = _piece_distance(s, n, gap)
    ends = np.minimum(at[:-1], at[1:])
    s0, s1, n0, n1 = s[:-1], s[1:], n[:-1], n[1:]
    straddle = (np.sign(n0) * np.sign(n1) <= 0) & ((n0 != 0) | (n1 != 0))
    with np.errstate(invalid="ignore", divide="ignore"):
        fraction = np.where(straddle, n0 / np.where(straddle, n0 - n1, 1.0), 0.0)
    along = np.abs(s0 + fraction * (s1 - s0))
    meets = straddle & (along >= gap.width / 2) & (along <= gap.wall_length / 2)
    best = np.where(meets, 0.0, ends).min(axis=0)
    length = np.hypot(s1 - s0, n1 - n0)
    candidate = ~meets & (ends - length < best)
    if candidate.any():
        rows, cols = np.nonzero(candidate)
        pick = _swept_frame(np.stack([s0[rows, cols], s1[rows, cols]]),
                            np.stack([n0[rows, cols], n1[rows, cols]]), gap)[0]
        np.minimum.at(best, cols, pick)
    return best - reach


def wall_distance(points: ArrayLike, gap: Gap) -> FloatArray:
    """Distance (m) of each of ``points`` (n, 2) to the nearer solid piece of the gap's wall."""
    frame = to_gap_frame(points, gap)
    return _piece_distance(frame[:, 0], frame[:, 1], gap)


def inside_workspace(points: ArrayLike, workspace: Workspace) -> BoolArray:
    """Whether each of ``points`` (n, 2) lies in the workspace rectangle (bounds included), (n,)."""
    p = _as_points(points)
    (x1_min, x1_max), (x2_min, x2_max) = workspace.x1, workspace.x2
    return (p[:, 0] >= x1_min) & (p[:, 0] <= x1_max) & (p[:, 1] >= x2_min) & (p[:, 1] <= x2_max)


def count_episodes(contact: ArrayLike) -> int:
    """Number of maximal runs of consecutive True values in the boolean array ``contact`` (n,)."""
    flags = np.asarray(contact, dtype=bool).ravel()
    if flags.size == 0:
        return 0
    return int(flags[0]) + int(np.count_nonzero(flags[1:] & ~flags[:-1]))


# --- one gap, one path --------------------------------------------------------------------


@dataclass(frozen=True)
class _GapResult:
    touching: BoolArray  # (n,) samples on, or closer than the reach to, a solid piece
    contact: BoolArray  # (n - 1,) steps that come closer than the reach to a piece, or meet it
    passage_step: int | None  # first step through the opening
    passage_time: float  # passage_step + fraction along it; inf if never passed
    clearance: float  # m, smallest swept distance minus the reach (negative: overlap)

    @property
    def collision_starts(self) -> IndexArray:
        """The sample each collision episode began at (a step through a wall: the sample
        before it): episodes of the timeline sample 0, step 0-1, sample 1, ..."""
        flags = np.empty(2 * self.touching.size - 1, dtype=bool)
        flags[0::2], flags[1::2] = self.touching, self.contact
        return np.flatnonzero(flags & ~np.r_[False, flags[:-1]]) // 2

    @property
    def collisions(self) -> int:
        return int(self.collision_starts.size)


def _gap_result(points: FloatArray, gap: Gap, reach: float) -> _GapResult:
    s, n = _frame(points, np.array(gap.centre, dtype=float), wall_direction(gap))
    steps, s_cross, fraction = _line_crossings(s, n)
    along = np.abs(s_cross)
    through = along < gap.width / 2
    distance = _piece_distance(s, n, gap)
    touching = (distance == 0) | (distance < reach)
    swept = _swept_frame(s, n, gap)
    contact = (swept == 0) | (swept < reach)
    clearance = float((swept.min() if swept.size else distance.min()) - reach)
    if through.any():
        first = int(np.argmax(through))
        step = int(steps[first])
        return _GapResult(touching, contact, step, step + float(fraction[first]), clearance)
    return _GapResult(touching, contact, None, np.inf, clearance)


def wall_contact(
    path: ArrayLike, gap: Gap, handle_radius: float = 0.0
) -> tuple[BoolArray, BoolArray]:
    """Where ``path`` (n, 2), m, is in contact with the gap's wall: ``(samples, steps)``.

    ``handle_radius`` (m) is the reach: the handle's radius plus half the wall thickness.
    ``samples`` (n,): on a solid piece or closer than the reach to one; ``steps`` (n - 1,):
    the swept segment meets a solid piece or comes closer than the reach to one.
    """
    result = _gap_result(_as_points(path, "path"), gap, handle_radius)
    return result.touching, result.contact


def collision_starts(path: ArrayLike, gap: Gap, reach: float) -> IndexArray:
    """The sample (index into ``path`` (n, 2), m) at which each collision episode with the
    gap's wall began, ``reach`` m being the handle's radius plus half the wall: one per
    episode :func:`evaluate_path` counts."""
    return _gap_result(_as_points(path, "path"), gap, reach).collision_starts


def collision_episodes(path: ArrayLike, gap: Gap, handle_radius: float = 0.0) -> int:
    """Number of collisions (episodes, see the module docstring) of ``path`` with one wall."""
    return _gap_result(_as_points(path, "path"), gap, handle_radius).collisions


@dataclass(frozen=True)
class PathOutcome:
    """How one path did on a task (plain Python values, ready for JSON).

    ``collisions`` is the number of collision episodes over all walls and
    ``collisions_by_gap`` per gap name; ``passed`` tells for each gap whether the path went
    through its opening at least once, ``passage_index`` the first step that did (or None);
    ``passed_in_order`` that every gap was passed and the first passages came in the order the
    task lists the gaps (two in one step are ordered by where along the step they are);
    ``goal_reached`` that the final sample is within the goal tolerance (``final_distance``
    <= tolerance, m); ``left_workspace`` that some sample is outside the workspace.
    ``success`` is goal_reached and no collision and passed_in_order (leaving the workspace is
    reported, not counted against success). ``min_clearance`` per gap name (m): the smallest
    distance of the swept path to the wall minus the reach (handle radius + half the wall
    thickness); negative where the handle overlapped the wall.
    """

    collisions: int
    collisions_by_gap: dict[str, int]
    passed: dict[str, bool]
    passage_index: dict[str, int | None]
    passed_in_order: bool
    goal_reached: bool
    final_distance: float
    left_workspace: bool
    success: bool
    min_clearance: dict[str, float]


def evaluate_path(path: ArrayLike, task: Task) -> PathOutcome:
    """Collisions, passages, goal and workspace checks of ``path`` (n, 2), m, on ``task``.

    Vectorised over the samples: cost O(n * number of gaps). Raises ValueError if ``path``
    is not a finite (n, 2) array with n >= 1.
    """
    points = _as_points(path, "path")
    results = {gap.name: _gap_result(points, gap, task.reach) for gap in task.gaps}
    by_gap = {name: r.collisions for name, r in results.items()}
    times = [r.passage_time for r in results.values()]
    in_order = bool(np.isfinite(times).all() and np.all(np.diff(times) > 0))
    goal = np.array(task.goal.position, dtype=float)
    final_distance = float(np.hypot(*(points[-1] - goal)))
    goal_reached = final_distance <= task.goal.tolerance
    collisions = sum(by_gap.values())
    return PathOutcome(
        collisions=collisions,
        collisions_by_gap=by_gap,
        passed={name: r.passage_step is not None for name, r in results.items()},
        passage_index={name: r.passage_step for name, r in results.items()},
        passed_in_order=in_order,
        goal_reached=goal_reached,
        final_distance=final_distance,
        left_workspace=not bool(inside_workspace(points, task.workspace).all()),
        success=goal_reached and collisions == 0 and in_order,
        min_clearance={name: r.clearance for name, r in results.items()},
    )
