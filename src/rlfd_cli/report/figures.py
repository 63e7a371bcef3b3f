"""Figures like the paper's (Figs 7-10), drawn with matplotlib's Agg backend.

Each ``plot_*`` function draws on given axes, so the PNGs of ``rlfd inspect --plot`` and the
pages of ``rlfd report`` share them. Conventions on every figure: positions in mm, the GMR
mean (the robot's target) dashed red and no run ever red, wall collisions as yellow crosses
where they happened, legends outside the data.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from rlfd_cli.report import mpl_setup  # noqa: F401  (first: see its docstring)

# isort: split
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Ellipse, Patch, Polygon, Rectangle

from rlfd_cli.files.records import TrialRecord
from rlfd_cli.geometry import wall_pieces
from rlfd_cli.model.gmm import GaussianMixture
from rlfd_cli.model.schedule import Schedule
from rlfd_cli.report.placement import LABEL_BOX
from rlfd_cli.report.wall_labels import label_along, label_gaps, place_task_labels
from rlfd_cli.task.model import Task
from rlfd_cli.workflow.drawn import collision_points, thin

MM = 1000.0  # figures show positions in mm for readability; axis labels say so
DEMO_COLOUR = "0.25"
BAND_COLOUR = "tab:blue"  # Fig. 8: the learnt mean and its band
TARGET_COLOUR = "tab:red"  # the GMR mean as the robot's target (Figs 9, 10); no run is red
WALL_COLOUR = "0.15"
SIGMA_COLOUR = "tab:blue"
STIFFNESS_COLOUR = "tab:red"
COLLISION_STYLE: dict[str, Any] = {"marker": "X", "ms": 11, "mfc": "gold", "mec": "black",
                                   "mew": 1.0, "ls": "none", "zorder": 6}
#: Colours of individual runs: none of them is the target's red, B's green or B′'s purple.
RUN_COLOURS = ("tab:blue", "tab:orange", "tab:brown", "tab:cyan", "tab:pink", "tab:olive",
               "tab:gray", "navy")
MANY_RUNS = 7  # from this many runs on, runs are drawn in one style with the median marked
CORNER_TURN_DEG = 30.0  # a turn of the mean path by at least this much is a "corner"
CORNER_RATE = 1.0  # rad/s: heading rate above which the mean path is turning
CORNER_WINDOW_S = 0.1  # s: the heading rate is measured across this window


def _ellipse(mean: np.ndarray, cov: np.ndarray, n_std: float, **kwargs) -> Ellipse:
    values, vectors = np.linalg.eigh(cov)
    values = np.maximum(values, 0.0)
    angle = float(np.degrees(np.arctan2(vectors[1, 1], vectors[0, 1])))
    width, height = 2 * n_std * np.sqrt(values[1]), 2 * n_std * np.sqrt(values[0])
    return Ellipse(tuple(mean), width, height, angle=angle, **kwargs)


def add_shape(ax: Axes, patch: Patch) -> Patch:
    """Add ``patch`` to ``ax`` as ``ax.add_patch`` does (clipped to the axes, drawn in its
    data coordinates), without growing the axes' data limits: every figure here that draws
    shapes sets its limits itself (plot_task, fit_limits), and matplotlib grows them by
    walking the patch's outline as Bézier segments in Python (about 40 % of building
    Fig. 8, for its band and ellipses)."""
    ax.add_artist(patch)
    return patch


def fit_limits(ax: Axes, points: Sequence[np.ndarray], margin: float = 0.08) -> None:
    """Axis limits (mm) that hold every point (m) with a margin, in equal aspect: the axes
    box shrinks to the data's shape (anchored at its top), so no axis runs far beyond the
    data; page layouts give each panel a box of about the data's shape."""
    pts = np.vstack([np.asarray(p, dtype=float).reshape(-1, 2) for p in points]) * MM
    pts = pts[np.isfinite(pts).all(axis=1)]
    if pts.size == 0:
        return
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = np.maximum(hi - lo, 1.0)
    lo, hi = lo - margin * span, hi + margin * span
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal", adjustable="box", anchor="N")


def task_points(task: Task) -> list[np.ndarray]:
    """A, B, B′ and both ends of every wall (m): what every figure of the plane must show,
    so that a panel zoomed to its paths still shows the walls they were made among."""
    ends = [np.asarray(piece) for gap in task.gaps for piece in wall_pieces(gap)]
    return [np.asarray(task.start), np.asarray(task.goal.position), np.asarray(task.decoy),
            *ends]


def label_plane(ax: Axes, task: Task | None, band: tuple[Schedule, float] | None = None,
                clearance_m: float = 0.0) -> None:
    """The labels placed last on a figure of the plane, once its box and limits are final
    (after its legend, which may shrink the axes): A, B and B′ named where their labels
    fit (inside the axes, off the walls), each gap's name beside its own opening
    clear of every wall (report.wall_labels), then, with ``band`` (the schedule and n of
    the n-sigma band of Fig. 8a), the times along the band clear of walls and labels;
    ``clearance_m``: the room (m) kept between a gap's label and any wall."""
    if task is not None:
        place_task_labels(ax, task, MM)
        label_gaps(ax, task, WALL_COLOUR, MM, clearance_m)
    if band is not None:
        label_band_times(ax, *band, task)


# -- the task ---------------------------------------------------------------------------------
def plot_task(ax: Axes, task: Task, *, labels: bool = True) -> None:
    """The game (Fig. 7): workspace, walls with their openings, A, B with its tolerance, B′.
    Limits are the workspace; callers may zoom with :func:`fit_limits` (task_points keeps
    every wall in view). The gaps are named by :func:`label_plane`, once the axes' box and
    limits are final."""
    (x_lo, x_hi), (y_lo, y_hi) = task.workspace.x1, task.workspace.x2
    add_shape(ax, Rectangle((x_lo * MM, y_lo * MM), (x_hi - x_lo) * MM, (y_hi - y_lo) * MM,
                            fill=False, ls="--", lw=0.8, edgecolor="0.6"))
    for gap in task.gaps:
        for piece in wall_pieces(gap):
            ax.plot(piece[:, 0] * MM, piece[:, 1] * MM, color=WALL_COLOUR, lw=4,
                    solid_capstyle="butt", zorder=3)
    a, b, decoy = (np.asarray(p) * MM for p in task_points(task)[:3])
    ax.plot(*a, "o", color="tab:green", ms=7, zorder=5)
    add_shape(ax, Circle(tuple(b), task.goal.tolerance * MM, facecolor="tab:green", alpha=0.2,
                         edgecolor="tab:green", zorder=2))
    ax.plot(*b, "*", color="tab:green", ms=11, zorder=5)
    ax.plot(*decoy, "x", color="tab:purple", ms=8, mew=2, zorder=5)
    if labels:
        box = LABEL_BOX
        ax.annotate("A", a, xytext=(-13, -4), textcoords="offset points", weight="bold",
                    bbox=box, zorder=7, gid="task-label")
        ax.annotate("B", b, xytext=(-14, 6), textcoords="offset points", weight="bold",
                    color="darkgreen", bbox=box, zorder=7, gid="task-label")
        ax.annotate("B′", decoy, xytext=(-7, 5), textcoords="offset points", ha="right",
                    color="tab:purple", weight="bold", bbox=box, zorder=7, gid="task-label")
    ax.set_xlim(x_lo * MM, x_hi * MM)
    ax.set_ylim(y_lo * MM, y_hi * MM)
    ax.set_aspect("equal")
    ax.set_xlabel("x1 [mm]")
    ax.set_ylabel("x2 [mm]")
    ax.grid(True, alpha=0.25)


def task_legend_handles(task: Task | None) -> list:
    if task is None:
        return []
    return [Line2D([], [], color=WALL_COLOUR, lw=4, label="walls (gaps open)"),
            Line2D([], [], marker="o", color="tab:green", ls="none", label="A start"),
            Line2D([], [], marker="*", color="tab:green", ms=10, ls="none",
                   label=f"B goal (±{task.goal.tolerance * MM:g} mm)"),
            Line2D([], [], marker="x", color="tab:purple", mew=2, ls="none",
                   label="B′ where the patient aims")]


# -- collisions -------------------------------------------------------------------------------
#: Collisions closer than this (m) share one marker, which then says how many it stands for.
COLLISION_CLUSTER_M = 0.004


def mark_collisions(ax: Axes, paths: Sequence[np.ndarray], task: Task | None,
                    found: Sequence[np.ndarray] | None = None) -> int:
    """Yellow crosses where collisions happened (``found``: each path's collision points
    (k, 2) m, computed at full rate; else from ``paths``); collisions that would stack on
    one marker are drawn once with their count ("×3"). Returns how many collisions."""
    pieces = list(found) if found is not None else [collision_points(p, task) for p in paths]
    points = np.vstack(pieces) if pieces else np.empty((0, 2))
    if not points.size:
        return 0
    groups: list[list[np.ndarray]] = []
    for p in points:
        near = next((g for g in groups
                     if np.linalg.norm(g[0] - p) < COLLISION_CLUSTER_M), None)
        if near is None:
            groups.append([p])
        else:
            near.append(p)
    centres = np.array([np.mean(g, axis=0) for g in groups])
    ax.plot(centres[:, 0] * MM, centres[:, 1] * MM, **COLLISION_STYLE)
    for g, c in zip(groups, centres, strict=True):
        if len(g) > 1:
            ax.annotate(f"×{len(g)}", tuple(c * MM), xytext=(7, 5), textcoords="offset points",
                        fontsize=8, weight="bold", zorder=7,
                        bbox={"boxstyle": "round,pad=0.1", "fc": "gold", "ec": "black",
                              "lw": 0.5})
    return int(points.shape[0])


def collision_handle(count: int) -> Line2D:
    return Line2D([], [], label=f"wall collision ({count})", **COLLISION_STYLE)


# -- paths ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PathStyle:
    """How one path is drawn: its label (None: no legend entry), colour, width."""

    label: str | None
    colour: str
    lw: float = 1.2
    alpha: float = 1.0
    zorder: float = 4


def run_styles(labels: Sequence[str], median: int | None = None,
               total: int | None = None) -> list[PathStyle]:
    """Distinct colours for a few paths; for many, one thin grey style and the median
    (index ``median``) in blue, so a figure of 20 runs stays readable. ``total``: the runs
    these ``labels`` were drawn from, when only some are drawn."""
    n = len(labels)
    if n < MANY_RUNS or median is None:
        return [PathStyle(lab, RUN_COLOURS[i % len(RUN_COLOURS)]) for i, lab in
                enumerate(labels)]
    grey = f"all {n} runs" if total in (None, n) else f"{n} of {total} runs"
    styles = [PathStyle(grey if i == 0 else None, "0.55", lw=0.7, alpha=0.7,
                        zorder=3) for i in range(n)]
    styles[median] = PathStyle(f"median run: {labels[median]}", "tab:blue", lw=2.0, zorder=5)
    if median == 0:
        styles[1] = PathStyle(grey, "0.55", lw=0.7, alpha=0.7, zorder=3)
    return styles


def plot_paths(ax: Axes, paths: Sequence[np.ndarray], styles: Sequence[PathStyle],
               task: Task | None, title: str, mean: np.ndarray | None = None,
               end_markers: bool = False,
               collisions: Sequence[np.ndarray] | None = None) -> list:
    """Trajectories (n, 2) m over the task, the GMR mean when given, and the collisions
    (``collisions``: per path, found at full rate; else found on ``paths``); returns the
    legend handles (the caller puts the legend where it fits)."""
    if task is not None:
        plot_task(ax, task)
    handles: list = []
    for path, style in zip(paths, styles, strict=True):
        (drawn,) = thin(path)
        (line,) = ax.plot(drawn[:, 0] * MM, drawn[:, 1] * MM, lw=style.lw, color=style.colour,
                          alpha=style.alpha, zorder=style.zorder, label=style.label)
        if end_markers and path.shape[0]:
            ax.plot(path[-1, 0] * MM, path[-1, 1] * MM, "o", ms=5, color=style.colour,
                    mec="black", mew=0.6, zorder=6)
        if style.label:
            handles.append(line)
    if mean is not None:
        (m,) = thin(mean)
        (line,) = ax.plot(m[:, 0] * MM, m[:, 1] * MM, color=TARGET_COLOUR, lw=1.5, ls="--",
                          label="learnt mean path (the robot's target)", zorder=4)
        handles.append(line)
    count = mark_collisions(ax, paths, task, collisions)
    if task is not None:
        handles.append(collision_handle(count))
        fit_limits(ax, [*paths, *task_points(task)] + ([mean] if mean is not None else []),
                   margin=0.1)
    else:
        fit_limits(ax, list(paths))
        ax.set_xlabel("x1 [mm]")
        ax.set_ylabel("x2 [mm]")
        ax.grid(True, alpha=0.3)
    ax.set_title(title, fontsize=10)
    return handles


# -- Fig. 7c: the GMM -------------------------------------------------------------------------
def plot_demonstrations(ax: Axes, trials: Sequence[TrialRecord], gmm: GaussianMixture | None,
                        title: str = "Demonstrations and GMM", task: Task | None = None,
                        n_std: float = 2.0) -> list:
    """Trials as lines and each component's n-sigma ellipse on the plane (Fig. 7c), over the
    task when given. Components are numbered in time order; the legend gives each one's
    mean time. Returns the legend handles."""
    if task is not None:
        plot_task(ax, task)
    handles: list = []
    for i, trial in enumerate(trials):
        (path,) = thin(trial.position)
        (line,) = ax.plot(path[:, 0] * MM, path[:, 1] * MM, color=DEMO_COLOUR, lw=1,
                          label="demonstrations" if i == 0 else None, zorder=4)
        if i == 0:
            handles.append(line)
    points = [tr.position for tr in trials]
    if gmm is not None:
        colours = plt.get_cmap("tab10" if gmm.means.shape[0] <= 10 else "tab20")
        order = np.argsort(gmm.means[:, 0])
        for number, i in enumerate(order, start=1):  # K <= 20: no two components alike
            colour = colours(number % colours.N)
            mean, cov = gmm.means[i, 1:], gmm.covariances[i, 1:, 1:]
            add_shape(ax, _ellipse(mean * MM, cov * MM * MM, n_std, facecolor=colour,
                                   alpha=0.3, edgecolor=colour, lw=1.5, zorder=2))
            ax.annotate(str(number), tuple(mean * MM), fontsize=7, ha="center", va="center",
                        weight="bold", zorder=8,
                        bbox={"boxstyle": "circle,pad=0.15", "fc": "white", "ec": colour})
            handles.append(Patch(facecolor=colour, alpha=0.5, edgecolor=colour,
                                 label=f"{number}: mean time {gmm.means[i, 0]:.1f} s"))
            values, vectors = np.linalg.eigh(cov)
            reach = n_std * np.sqrt(np.maximum(values, 0.0))[:, None] * vectors.T
            points.append(np.vstack([mean + reach, mean - reach]))
    if task is not None:
        points += task_points(task)
    fit_limits(ax, points, margin=0.04)
    ax.set_xlabel("x1 [mm]")
    ax.set_ylabel("x2 [mm]")
    ax.set_title(title + (f", K = {gmm.n_components} Gaussians ({n_std:g}σ ellipses)"
                          if gmm else ""), fontsize=10)
    ax.grid(True, alpha=0.3)
    return handles


# -- Fig. 8a: the mean path and its band ------------------------------------------------------
def band_edges(schedule: Schedule, n_std: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    """The two edges (n, 2) m of the n-sigma band across the mean path: mu +- n sqrt(v^T S v)
    v, with v the unit normal of the path at each tick (from theta, eq. 6)."""
    normal = np.column_stack([-np.sin(schedule.theta), np.cos(schedule.theta)])
    spread = np.sqrt(np.einsum("ni,nij,nj->n", normal, schedule.sigma, normal))
    offset = n_std * spread[:, None] * normal
    return schedule.mu + offset, schedule.mu - offset


def spaced_labels(points: np.ndarray, min_gap: float) -> list[int]:
    """Indices of the points to label so that no two labels are closer than ``min_gap``
    (same unit as the points), keeping the first."""
    kept: list[int] = []
    for i, p in enumerate(points):
        if all(np.hypot(*(p - points[j])) >= min_gap for j in kept):
            kept.append(i)
    return kept


def plot_gmr_band(ax: Axes, schedule: Schedule, trials: Sequence[TrialRecord] = (),
                  n_std: float = 3.0, ellipses_every: float = 1.0,
                  task: Task | None = None) -> list:
    """The learnt mean path with its n-sigma band across the path, and full n-sigma ellipses
    every ``ellipses_every`` s (Fig. 8a), over the task when given. Returns legend handles;
    the times along the band are labelled by :func:`label_plane`."""
    if task is not None:
        plot_task(ax, task)
    left, right = band_edges(schedule, n_std)
    thin_left, thin_right = thin(left, right)  # a 1 kHz outline costs seconds in matplotlib
    outline = np.vstack([thin_left, thin_right[::-1]]) * MM
    band = add_shape(ax, Polygon(outline, closed=True, color=BAND_COLOUR, alpha=0.25, lw=0,
                                 label=f"{n_std:g}σ band across the path", zorder=2))
    step = max(1, round(ellipses_every / schedule.dt))
    ticks = np.arange(0, schedule.t.shape[0], step)
    for tick in ticks:
        add_shape(ax, _ellipse(schedule.mu[tick] * MM, schedule.sigma[tick] * MM * MM, n_std,
                               facecolor="none", edgecolor=BAND_COLOUR, lw=0.6, alpha=0.6,
                               zorder=3))
    handles: list[Any] = [band]
    for i, trial in enumerate(trials):
        (path,) = thin(trial.position)
        (line,) = ax.plot(path[:, 0] * MM, path[:, 1] * MM, color=DEMO_COLOUR, lw=0.6,
                          alpha=0.6, label="demonstrations" if i == 0 else None, zorder=3)
        if i == 0:
            handles.append(line)
    (mean,) = thin(schedule.mu)
    handles.append(ax.plot(mean[:, 0] * MM, mean[:, 1] * MM, color=BAND_COLOUR, lw=2,
                           label="learnt mean path", zorder=4)[0])
    handles.append(Patch(facecolor="none", edgecolor=BAND_COLOUR,
                         label=f"{n_std:g}σ ellipse every {ellipses_every:g} s"))
    points = [left, right, *(tr.position for tr in trials)]
    if task is not None:
        points += task_points(task)
    fit_limits(ax, points, margin=0.05)
    ax.set_xlabel("x1 [mm]")
    ax.set_ylabel("x2 [mm]")
    ax.set_title(f"(a) Learnt mean path and its {n_std:g}σ band", fontsize=10)
    ax.grid(True, alpha=0.3)
    return handles


def label_band_times(ax: Axes, schedule: Schedule, n_std: float, task: Task | None,
                     ellipses_every: float = 1.0) -> None:
    """Fig. 8a's time labels ("3 s") at the ellipses' ticks, never two on one spot: each
    just outside the band, on its left edge or else its right (or a little further out,
    past a marker), wherever it meets no wall, no A/B/B′ marker and no label already placed
    (A, B, B′, the gaps); left out where no spot is clear."""
    left, right = band_edges(schedule, n_std)
    step = max(1, round(ellipses_every / schedule.dt))
    ticks = np.arange(0, schedule.t.shape[0], step)
    x_span = np.diff(ax.get_xlim())[0]
    kept = [ticks[k] for k in spaced_labels(left[ticks] * MM, 0.045 * x_span)]
    ax.apply_aspect()
    to = ax.transData.transform
    spots = []
    for i in kept:
        out = to(left[i] * MM) - to(schedule.mu[i] * MM)
        size = max(float(np.hypot(*out)), 1e-9)
        unit = out / size if size > 1e-6 else np.array([-np.sin(schedule.theta[i]),
                                                         np.cos(schedule.theta[i])])
        far = 12.0 * unit  # px: past a marker (A, B) that sits on the band's edge
        spots.append([(to(left[i] * MM), unit), (to(right[i] * MM), -unit),
                      (to(left[i] * MM) + far, unit), (to(right[i] * MM) - far, -unit)])
    label_along(ax, [f"{schedule.t[i]:.0f} s" for i in kept], spots, task, MM, fontsize=7,
                color="navy", zorder=8, gid="time-label",
                bbox=LABEL_BOX)
