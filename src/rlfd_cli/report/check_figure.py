"""The safety check's figure: the envelope of all Monte Carlo paths against the walls, with
the worst runs highlighted, and the check's summary beside it (one report page).

The envelope is the count of path samples (every 10 ms of every run) per 1 mm cell, stored
with the check (``/checks/<check>/envelope_counts``), drawn on a log scale; the walls are
drawn with the handle's reach (handle radius + half the wall thickness) around them, so a
path entering the shaded band is a collision.
"""

from __future__ import annotations

import textwrap
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.colors import LogNorm

from rlfd_cli.files.session import SessionReader
from rlfd_cli.geometry import wall_pieces
from rlfd_cli.report.figures import MM, plot_task
from rlfd_cli.task.model import Task

WORST_COLOURS = ("tab:red", "tab:orange", "tab:purple", "tab:brown", "tab:pink")


def load_check(reader: SessionReader) -> dict[str, Any] | None:
    """The latest check of a session for the report: summary (attrs), envelope counts
    (nx1, nx2), its extent [x1_lo, x1_hi, x2_lo, x2_hi] m, worst paths (W, m, 2) m; or None."""
    names = reader.check_names()
    if not names:
        return None
    attrs = reader.check_attrs(names[-1])
    arrays = reader.check_arrays(names[-1], ["envelope_counts", "worst_paths"])
    return {"name": names[-1], "summary": attrs.get("summary") or {},
            "extent_m": attrs.get("envelope_extent_m"), **arrays}


def plot_check_envelope(ax: Axes, task: Task, counts: np.ndarray, extent_m: list[float],
                        worst_paths: np.ndarray, labels: list[str],
                        mean: np.ndarray | None = None) -> None:
    """Envelope of all paths (``counts`` (nx1, nx2) per cell over ``extent_m``, m) on the
    task, the walls' reach shaded, and ``worst_paths`` (W, m, 2) m highlighted."""
    plot_task(ax, task)
    if counts.size and counts.max() > 0:
        a1, b1, a2, b2 = (v * MM for v in extent_m)
        shown = np.ma.masked_equal(counts.T.astype(float), 0)
        image = ax.imshow(shown, origin="lower", extent=(a1, b1, a2, b2), cmap="Greys",
                          norm=LogNorm(vmin=1, vmax=max(float(counts.max()), 2.0)),
                          alpha=0.8, interpolation="nearest", zorder=1)
        plt.colorbar(image, ax=ax, fraction=0.03, pad=0.01, label="samples per mm² (all runs)")
    if task.reach > 0:
        for gap in task.gaps:
            for piece in wall_pieces(gap):
                ax.plot(piece[:, 0] * MM, piece[:, 1] * MM, color="tab:red", alpha=0.25,
                        lw=2 * task.reach * MM * _points_per_mm(ax), solid_capstyle="round",
                        zorder=2)
    for k, path in enumerate(worst_paths):
        good = np.isfinite(path).all(axis=1)
        ax.plot(path[good, 0] * MM, path[good, 1] * MM, lw=1.2, zorder=3,
                color=WORST_COLOURS[k % len(WORST_COLOURS)],
                label=labels[k] if k < len(labels) else None)
    if mean is not None:
        ax.plot(mean[::20, 0] * MM, mean[::20, 1] * MM, "--", color="tab:blue", lw=1.0,
                label="GMR mean (target)", zorder=3)
    ax.legend(loc="upper left", fontsize=6.5)


def _points_per_mm(ax: Axes) -> float:
    """Line width (points) of 1 mm in data units, for drawing the reach band to scale."""
    fig = ax.get_figure()
    x0, x1 = ax.get_xlim()
    width_in = ax.get_position().width * fig.get_figwidth()
    return width_in * 72.0 / max(x1 - x0, 1e-9)


def check_page(check: dict[str, Any], task: Task | None,
               mean: np.ndarray | None = None, size: tuple[float, float] = (11.69, 8.27),
               ) -> plt.Figure:
    """One report page: the envelope figure and the check's summary lines."""
    from rlfd_cli.workflow.summary import format_check

    summary = check["summary"]
    fig = plt.figure(figsize=size)
    ax = fig.add_axes((0.05, 0.08, 0.52, 0.82))  # room for the colour bar and its label
    worst = summary.get("worst", [])
    labels = [f"run {w['run_index']}: {w['description']}" for w in worst]
    if task is not None:
        plot_check_envelope(ax, task, np.asarray(check["envelope_counts"]),
                            list(check["extent_m"]), np.asarray(check["worst_paths"]), labels,
                            mean)
    ax.set_title(f"Safety check {check['name']}: envelope of {summary.get('runs')} runs, "
                 "worst runs highlighted", fontsize=10)
    text = format_check(summary) if "collision_ci95" in summary else "(no summary stored)"
    lines = [part for line in text.splitlines()
             for part in textwrap.wrap(line.strip(), 66, subsequent_indent="  ")]
    fig.text(0.665, 0.9, "\n".join(lines[:44]), fontsize=6.8, va="top", family="monospace")
    return fig
