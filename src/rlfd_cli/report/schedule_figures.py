"""Fig. 8b-c of the session report: sigma and the stiffness over time, the mean path's
corners and slow stretches, the times the mean passes each gap, and (Fig. 9b-c) the
normal components of force and velocity. Conventions: report.figures."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from rlfd_cli.report import mpl_setup  # noqa: F401  (first: see its docstring)

# isort: split
import numpy as np
from matplotlib.axes import Axes

from rlfd_cli.model.schedule import Schedule
from rlfd_cli.report.figures import (
    CORNER_RATE,
    CORNER_TURN_DEG,
    CORNER_WINDOW_S,
    MM,
    SIGMA_COLOUR,
    STIFFNESS_COLOUR,
    WALL_COLOUR,
)
from rlfd_cli.report.placement import figure_of, renderer
from rlfd_cli.task.model import Task
from rlfd_cli.workflow.drawn import thin


# -- Fig. 8b-c: sigma and stiffness -----------------------------------------------------------
@dataclass(frozen=True)
class Corner:
    """A span of time where the mean path turns by ``turn_deg`` degrees."""

    start_s: float
    end_s: float
    turn_deg: float


def corners(schedule: Schedule, window_s: float = CORNER_WINDOW_S) -> list[Corner]:
    """Spans where the mean's heading turns faster than CORNER_RATE and by at least
    CORNER_TURN_DEG in total, while it moves (heading is meaningless at rest). The rate is
    the heading's change across ``window_s`` (s) centred on each tick, not the change from
    one tick to the next: a mean that is piecewise linear between knots (the aligned
    band's, knots every 40 ms) turns only at its knots, in steps, and its tick-to-tick rate
    is zero between them, so a corner would be read as many short turns or none."""
    t = schedule.t
    n = t.shape[0]
    if n < 3:
        return []
    heading = np.unwrap(schedule.theta)
    half = max(1, round(window_s / 2 / max(float(t[1] - t[0]), 1e-12)))  # ticks
    ticks = np.arange(n)
    ahead, behind = np.minimum(ticks + half, n - 1), np.maximum(ticks - half, 0)
    rate = np.abs(heading[ahead] - heading[behind]) / (t[ahead] - t[behind])
    speed = np.linalg.norm(np.gradient(schedule.mu, t, axis=0), axis=1)
    turning = (rate > CORNER_RATE) & (speed > 0.1 * speed.max())
    edges = np.flatnonzero(np.diff(np.r_[0, turning.astype(int), 0]))
    found = []
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        turn = float(np.degrees(abs(heading[b - 1] - heading[a])))
        if turn >= CORNER_TURN_DEG:
            found.append(Corner(float(t[a]), float(t[b - 1]), turn))
    return found


def corner_peaks(schedule: Schedule, spans: Sequence[Corner], rise: float = 1.2) -> bool:
    """Whether k_t peaks in a corner: above ``rise`` times its median over the schedule
    somewhere in a corner's span (a k_t at k_max all along, as the aligned band's often
    is, has no peak to explain)."""
    median = float(np.median(schedule.k_t))
    return any(float(schedule.k_t[(schedule.t >= c.start_s) & (schedule.t <= c.end_s)].max(
        initial=0.0)) > rise * median for c in spans)


@dataclass(frozen=True)
class SlowPeak:
    """The highest tangential stiffness while the GMR mean (nearly) stands still."""

    t_s: float
    k_n_per_m: float
    speed_m_per_s: float


def slow_peak(schedule: Schedule, slow: float = 0.15, high: float = 1.5) -> SlowPeak | None:
    """Where k_t peaks while the mean moves at under ``slow`` of its peak speed, if that
    peak is above ``high`` times the median k_t (e.g. arriving at B, where every
    demonstration ends and the spread along the path vanishes); else None."""
    t = schedule.t
    if t.shape[0] < 3:
        return None
    speed = np.linalg.norm(np.gradient(schedule.mu, t, axis=0), axis=1)
    still = np.flatnonzero(speed < slow * speed.max())
    if still.size == 0:
        return None
    i = int(still[np.argmax(schedule.k_t[still])])
    if schedule.k_t[i] <= high * float(np.median(schedule.k_t)):
        return None
    return SlowPeak(float(t[i]), float(schedule.k_t[i]), float(speed[i]))


#: Rows of corner labels above the curves before close corners share one label.
CORNER_ROWS = 2


def corner_groups(spans: Sequence[Corner], width_s: Callable[[str], float],
                  pad_s: float = 0.0) -> list[tuple[float, str, int]]:
    """(middle time s, text, row) of the corner labels: one label per corner ("corner
    95°") in time order, each in the lowest of CORNER_ROWS rows where it clears the
    labels before it (``width_s``: a text's width in seconds on the axes, ``pad_s``
    between labels); corners whose labels would nearly coincide, or find no row, share one
    label ("corners 95°, 99°") centred on them."""
    def label(group: list[Corner]) -> tuple[float, str]:
        middle = sum((c.start_s + c.end_s) / 2 for c in group) / len(group)
        angles = ", ".join(f"{c.turn_deg:.0f}°" for c in group)
        return middle, f"corner{'s' if len(group) > 1 else ''} {angles}"

    groups: list[list[Corner]] = []
    for c in sorted(spans, key=lambda c: c.start_s + c.end_s):
        if groups and (label([c])[0] - label(groups[-1])[0]
                       < width_s(label([c])[1]) / 2):
            groups[-1].append(c)  # nearly on one spot: one label
        else:
            groups.append([c])
    while True:
        ends: list[float] = []
        out = []
        for i, group in enumerate(groups):
            middle, text = label(group)
            half = width_s(text) / 2
            row = next((r for r, end in enumerate(ends) if middle - half >= end + pad_s),
                       len(ends))
            if row == CORNER_ROWS:
                groups[i - 1:i + 1] = [groups[i - 1] + group]
                break
            if row == len(ends):
                ends.append(middle + half)
            ends[row] = middle + half
            out.append((middle, text, row))
        else:
            return out


def mark_corners(ax: Axes, spans: Sequence[Corner], label: bool) -> None:
    """Shade each corner's span; with ``label``, name the corners in a band of their own
    above every curve of the axes and below its legend (the y range is raised to make
    room), in up to CORNER_ROWS rows (corner_groups), so that labels overlap neither each
    other, nor a curve, nor the legend."""
    for c in spans:
        ax.axvspan(c.start_s, c.end_s, color="0.85", zorder=0)
    if not label or not spans:
        return
    fig = figure_of(ax)
    r = renderer(fig)
    probe = ax.text(0, 0, "", fontsize=7, transform=None)
    x0, x1 = ax.get_xlim()
    s_per_px = (x1 - x0) / max(ax.bbox.width, 1e-9)

    def width_s(text: str) -> float:
        probe.set_text(text)
        return (probe.get_window_extent(r).width + 4.0) * s_per_px  # with its box's pad

    groups = [(middle, text, row, width_s(text))
              for middle, text, row in corner_groups(spans, width_s, pad_s=4 * s_per_px)]
    probe.set_text("corner")
    row_px = probe.get_window_extent(r).height + 4.0
    probe.remove()
    rows = 1 + max(g[2] for g in groups)
    tops = [float(np.nanmax(line.get_ydata())) for line in ax.lines
            if np.size(line.get_ydata())]
    curves = max(tops, default=ax.get_ylim()[1])
    legend = ax.get_legend()
    legend_px = (legend.get_window_extent(r).height + 0.5 * 7 * fig.dpi / 72
                 if legend is not None else 0.0)
    room = ax.bbox.height - legend_px - rows * row_px - 6.0  # px left for the curves
    bottom, top = ax.get_ylim()
    top = max(top, bottom + (curves - bottom) * ax.bbox.height / max(room, 1.0))
    ax.set_ylim(bottom, top)
    per_px = (top - bottom) / ax.bbox.height
    for middle, text, row, width in groups:
        half = width / 2
        middle = min(max(middle, x0 + half), x1 - half)  # inside the axes
        ax.text(middle, curves + (4.0 + row * row_px) * per_px, text, fontsize=7,
                ha="center", va="bottom", color="0.3", gid="corner-label", zorder=8,
                bbox={"boxstyle": "square,pad=0.1", "fc": "white", "ec": "none"})


def plot_sigma(ax: Axes, schedule: Schedule, axis: str) -> None:
    """sigma_axis (mm) over time: how much the demonstrations varied (Fig. 8b/c, top)."""
    sigma = getattr(schedule, f"sigma_{axis}") * MM
    t, sigma = thin(schedule.t, sigma)
    ax.plot(t, sigma, color=SIGMA_COLOUR, lw=1.5, label=f"σ_{axis}")
    ax.set_ylabel(f"σ_{axis} [mm]")
    ax.set_ylim(0, max(float(sigma.max()) * 1.15, 1e-3))
    ax.grid(True, alpha=0.3)


def plot_stiffness(ax: Axes, schedule: Schedule, axis: str,
                   applied: Sequence[dict] = ()) -> bool:
    """k_axis (N/m) over time with the k_max cap (Fig. 8b/c, bottom), and the stiffness the
    runs applied (``applied``: entries of ReportData.applied, each at the schedule time it
    read, its phase on the progress reference) where it differs from the learnt one (the
    rise limit raises it early, the wall floor near walls); the cap is named in the legend,
    not on the curve. Returns whether an applied stiffness was drawn."""
    k = getattr(schedule, f"k_{axis}")
    drawn = False
    t, k = thin(schedule.t, k)
    ax.plot(t, k, color=STIFFNESS_COLOUR, lw=1.5,
            label=f"k_{axis} learnt = min(f_max / 3σ_{axis}, k_max)")
    styles = ("--", "-.", ":")
    for i, entry in enumerate(applied):
        k_run = entry[f"k_{axis}"]
        learnt = np.interp(entry["t"], schedule.t, getattr(schedule, f"k_{axis}"))
        if np.max(np.abs(k_run - learnt)) < 1.0:  # N/m: the runs applied the learnt one
            continue
        how = [f"rise limit {entry['rise_limit']:g} N/m/s"] if entry["rise_limit"] else []
        floors = [x for x in (entry.get("floor_factor"), entry.get("wall_floor")) if x]
        if floors:  # the larger of the two is the one applied (control.tuning.floor_of)
            how.append(f"wall floor {max(floors):g}")
        ax.plot(entry["t"], k_run, styles[i % len(styles)], color="black", lw=1.0,
                label=f"k_{axis} applied in the runs\n({', '.join(how) or 'safety layer'})")
        drawn = True
    ax.axhline(schedule.k_max, color=STIFFNESS_COLOUR, ls=":", lw=1,
               label=f"k_max = {schedule.k_max:g} N/m")
    ax.set_ylabel(f"k_{axis} [N/m]")
    ax.set_ylim(0, schedule.k_max * 1.45)
    ax.set_xlabel("time [s]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=6.5, framealpha=0.9)
    return drawn


def plot_sigma_and_stiffness(top: Axes, bottom: Axes, schedule: Schedule, axis: str,
                             title: str, applied: Sequence[dict] = ()) -> bool:
    """Fig. 8b (axis "t") or 8c ("n"): sigma on ``top``, stiffness (learnt and applied) on
    ``bottom``, corners shaded on both; whether an applied stiffness was drawn."""
    plot_sigma(top, schedule, axis)
    drawn = plot_stiffness(bottom, schedule, axis, applied)
    spans = corners(schedule)
    mark_corners(top, spans, label=False)
    mark_corners(bottom, spans, label=True)
    top.set_title(title, fontsize=10)
    return drawn


def gap_times(schedule: Schedule, task: Task) -> dict[str, float]:
    """Time (s) at which the GMR mean passes closest to each gap centre (t_C, t_D of Fig. 8)."""
    out = {}
    for gap in task.gaps:
        distance = np.linalg.norm(schedule.mu - np.asarray(gap.centre), axis=1)
        out[gap.name] = float(schedule.t[int(np.argmin(distance))])
    return out


def mark_gap_times(ax: Axes, times: dict[str, float], label: bool = True) -> None:
    for name, value in times.items():
        ax.axvline(value, color=WALL_COLOUR, ls=":", lw=1)
        if label:  # inside the top of the axes, clear of the title
            ax.text(value, 0.98, f"t_{name}", transform=ax.get_xaxis_transform(), fontsize=7,
                    va="top", ha="center", color=WALL_COLOUR, zorder=8,
                    bbox={"boxstyle": "round,pad=0.1", "fc": "white", "ec": "none"})


# -- Fig. 9b-c --------------------------------------------------------------------------------
def normal_components(t: np.ndarray, force: np.ndarray, position: np.ndarray,
                      schedule: Schedule) -> tuple[np.ndarray, np.ndarray]:
    """Force (N) and velocity (m/s) along the path's normal at each run tick (Fig. 9b-c);
    after the schedule's end its final direction is used. The normal is the tangent turned
    by +90°, i.e. positive to the left of the direction of travel."""
    idx = np.minimum(np.arange(t.shape[0]), schedule.theta.shape[0] - 1)
    normal = np.column_stack([-np.sin(schedule.theta[idx]), np.cos(schedule.theta[idx])])
    velocity = np.gradient(position, t, axis=0) if t.shape[0] > 1 else np.zeros_like(position)
    return np.einsum("ni,ni->n", force, normal), np.einsum("ni,ni->n", velocity, normal)
