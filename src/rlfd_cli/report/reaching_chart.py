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
from matplotlib.ticker import MaxNLocator

from rlfd_cli.workflow.history import REACHING

#: The measures drawn (of REACHING), in its order.
CHART_MEASURES = ("initial_direction_error_rad", "peak_speed_m_per_s", "movement_time_s",
                  "path_length_ratio", "sparc")
#: (group key of the report document, tick label, marker, colour).
GROUPS = (("unassisted", "alone", "s", "tab:orange"), ("assisted", "assisted", "o",
                                                       "tab:blue"))
#: Figure fraction the chart needs: its heading, panel titles, panels and tick labels.
CHART_MIN_HEIGHT = 0.22


def per_run(doc: dict[str, Any], group: str, key: str) -> list[float]:
    """The finite values of measure ``key`` over the runs (or trials) of ``group``."""
    out = []
    for entry in doc.get(group) or []:
        value = (entry.get("metrics") or {}).get(key)
        if isinstance(value, int | float) and np.isfinite(value):
            out.append(float(value))
    return out


def reaching_chart(fig: plt.Figure, rect: tuple[float, float, float, float],
                   doc: dict[str, Any]) -> bool:
    """The chart in ``rect`` (left, bottom, width, height: figure fraction, heading
    included); whether it was drawn (not without a run or trial that has the measures, nor
    in a rect lower than CHART_MIN_HEIGHT)."""
    left, bottom, width, height = rect
    groups = [g for g in GROUPS if any(per_run(doc, g[0], k) for k in CHART_MEASURES)]
    if not groups or height < CHART_MIN_HEIGHT:
        return False
    measures = [m for m in REACHING if m[0] in CHART_MEASURES]
    fig.text(left, bottom + height - 0.02, "The same measures run by run (bar: the mean)",
             fontsize=11, weight="bold")
    gap = 0.03
    panel_w = (width - gap * (len(measures) - 1)) / len(measures)
    panel_h = height - 0.02 - 0.075  # the heading above, two title lines, tick labels below
    for i, (key, label, scale, unit, _) in enumerate(measures):
        ax = fig.add_axes((left + i * (panel_w + gap), bottom + 0.03, panel_w, panel_h))
        for j, (group, _, marker, colour) in enumerate(groups):
            values = np.array(per_run(doc, group, key)) * scale
            if not values.size:
                continue
            spread = np.linspace(-0.15, 0.15, values.size) if values.size > 1 else [0.0]
            ax.plot(j + np.asarray(spread), values, marker, color=colour, ms=3.5,
                    alpha=0.8, ls="none")
            ax.plot([j - 0.3, j + 0.3], [values.mean()] * 2, color=colour, lw=1.6)
        ax.set_xticks(range(len(groups)), [g[1] for g in groups], fontsize=7)
        ax.set_xlim(-0.6, len(groups) - 0.4)
        ax.yaxis.set_major_locator(MaxNLocator(4))  # few ticks on a small panel
        ax.tick_params(axis="y", labelsize=7)
        ax.grid(axis="y", alpha=0.3)
        name = label.split(" (")[0]
        ax.set_title("\n".join(textwrap.wrap(f"{name} [{unit}]", 18)), fontsize=7.5)
    return True
