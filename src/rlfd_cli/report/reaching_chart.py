"""Page 2's chart of the reaching measures run by run: one small panel per measure, a dot
per run of each group (patient alone, assisted) and a bar at the group's mean, so the
spread behind each mean ± SD of the table (and behind its MDC95) is seen, not only told."""

from __future__ import annotations

import textwrap
from typing import Any

from rlfd_cli.report import mpl_setup  # noqa: F401  (first: see its docstring)

# isort: split
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.ticker import MaxNLocator

from rlfd_cli.workflow.history import REACHING, reaching_values

#: The measures drawn (of REACHING), in its order.
CHART_MEASURES = ("initial_direction_error_rad", "peak_speed_m_per_s", "movement_time_s",
                  "path_length_ratio", "sparc")
#: (group key of the report document, tick label, marker, colour).
GROUPS = (("unassisted", "alone", "s", "tab:orange"), ("assisted", "assisted", "o",
                                                       "tab:blue"))
#: Figure fraction the chart needs: its heading, panel titles, panels and tick labels.
CHART_MIN_HEIGHT = 0.22


def per_run(doc: dict[str, Any], group: str) -> dict[str, np.ndarray]:
    """Per reaching measure, its finite values over the runs (or trials) of ``group``: the
    values of the table above it (history.reaching_values)."""
    return {key: np.array([v for v in values if np.isfinite(v)])
            for key, values in reaching_values(doc.get(group) or []).items()}


#: gid of the chart's one axes (its panels are columns of it, drawn by hand: five real axes,
#: with their tick machinery, cost a report about 0.13 s of CPU, a tenth of its pages).
CHART_GID = "reaching-chart"
#: A panel's frame within its column of the chart's axes (x from the column's left, data
#: units: a column is 1 wide; the room on its left holds tick labels of up to six
#: characters, "1.3450"), and the panel's height (the data's y runs 0 to 1 in it).
FRAME = (0.3, 0.96)


def reaching_chart(fig: plt.Figure, rect: tuple[float, float, float, float],
                   doc: dict[str, Any]) -> bool:
    """The chart in ``rect`` (left, bottom, width, height: figure fraction, heading
    included); whether it was drawn (not without a run or trial that has the measures, nor
    in a rect lower than CHART_MIN_HEIGHT). One axes without axis lines holds the panels,
    one per measure, each on its own scale: a frame, three to five y ticks with their
    labels and grid lines, a dot per run and a bar at each group's mean."""
    left, bottom, width, height = rect
    found_by = {g[0]: per_run(doc, g[0]) for g in GROUPS}
    groups = [g for g in GROUPS if any(found_by[g[0]][k].size for k in CHART_MEASURES)]
    if not groups or height < CHART_MIN_HEIGHT:
        return False
    measures = [m for m in REACHING if m[0] in CHART_MEASURES]
    fig.text(left, bottom + height - 0.02, "The same measures run by run (bar: the mean)",
             fontsize=11, weight="bold")
    ax = fig.add_axes((left, bottom + 0.03, width, height - 0.02 - 0.075), gid=CHART_GID)
    ax.set_axis_off()
    ax.set_xlim(0.0, len(measures))
    ax.set_ylim(0.0, 1.0)
    x0, x1 = FRAME
    grid: list[list[tuple[float, float]]] = []  # drawn as two collections: one artist each
    marks: list[list[tuple[float, float]]] = []  # frames and tick marks
    for i, (key, label, scale, unit, _) in enumerate(measures):
        values = [found_by[g[0]][key] * scale for g in groups]
        found = np.concatenate(values)
        if not found.size:
            continue
        lo, hi = float(found.min()), float(found.max())
        if hi - lo < 1e-9 * max(1.0, abs(hi)):
            lo, hi = lo - 0.5 * max(abs(lo), 1e-3), hi + 0.5 * max(abs(hi), 1e-3)
        ticks = [float(t) for t in MaxNLocator(4).tick_values(lo, hi)]
        t0, t1 = min(ticks[0], lo), max(ticks[-1], hi)
        pad = 0.06 * (t1 - t0)
        t0, t1 = t0 - pad, t1 + pad

        def y(v: Any, t0: float = t0, t1: float = t1) -> Any:
            return (np.asarray(v) - t0) / (t1 - t0)

        marks.append([(i + x0, 0.0), (i + x1, 0.0), (i + x1, 1.0), (i + x0, 1.0),
                      (i + x0, 0.0)])
        digits = tick_digits(ticks)
        for t in ticks:
            if not t0 <= t <= t1:
                continue
            at = float(y(t))
            grid.append([(i + x0, at), (i + x1, at)])
            marks.append([(i + x0 - 0.03, at), (i + x0, at)])
            ax.text(i + x0 - 0.05, at, f"{t:.{digits}f}", fontsize=7, ha="right",
                    va="center", clip_on=False)
        for j, (g, vals) in enumerate(zip(groups, values, strict=True)):
            if not vals.size:
                continue
            centre = i + x0 + (x1 - x0) * (j + 0.5) / len(groups)
            spread = np.linspace(-0.06, 0.06, vals.size) if vals.size > 1 else [0.0]
            ax.plot(centre + np.asarray(spread), y(vals), g[2], color=g[3], ms=3.5,
                    alpha=0.8, ls="none", zorder=3)
            ax.plot([centre - 0.12, centre + 0.12], [float(y(vals.mean()))] * 2, color=g[3],
                    lw=1.6, zorder=3)
            ax.text(centre, -0.03, g[1], fontsize=7, ha="center", va="top", clip_on=False)
        name = label.split(" (")[0]
        ax.text(i + (x0 + x1) / 2, 1.03, "\n".join(textwrap.wrap(f"{name} [{unit}]", 18)),
                fontsize=7.5, ha="center", va="bottom", clip_on=False)
    ax.add_collection(LineCollection(grid, colors="0.85", linewidths=0.6, zorder=1))
    ax.add_collection(LineCollection(marks, colors="0.15", linewidths=0.8, zorder=2,
                                     clip_on=False))
    return True


def tick_digits(ticks: list[float]) -> int:
    """The fewest decimals (0-4) that write every tick value exactly (0.25 steps: 2)."""
    size = max((abs(t) for t in ticks), default=1.0) or 1.0
    for digits in range(5):
        if all(abs(round(t, digits) - t) <= 1e-9 * size for t in ticks):
            return digits
    return 4
