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

from rlfd_cli.report import mpl_setup  # noqa: F401  (first: see its docstring)

# isort: split
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, NullFormatter

from rlfd_cli.geometry import wall_pieces
from rlfd_cli.report.figures import MM, label_plane, plot_task
from rlfd_cli.report.placement import FOOTER_TOP, place_legend_below
from rlfd_cli.report.verdict import allowed_phrase
from rlfd_cli.task.model import Task

WORST_COLOURS = ("tab:red", "tab:orange", "tab:purple", "tab:brown", "tab:pink")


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
        # in axes coordinates, so it sits beside the box the equal aspect leaves
        bar = plt.colorbar(image, cax=ax.inset_axes((1.02, 0.0, 0.025, 1.0)),
                           label="samples per mm² (all runs)")
        # plain numbers (1, 10, 100): the default 10^n labels are mathtext, whose parser
        # costs a report a second of CPU to build
        bar.ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        bar.ax.yaxis.set_minor_formatter(NullFormatter())
    if task.reach > 0:  # a proxy artist: the band drawn below in round-capped lines
        ax.plot([], [], color="tab:red", alpha=0.25, lw=6,
                label=f"wall + handle reach ({task.reach * MM:.1f} mm): inside = collision")
    for k, path in enumerate(worst_paths):
        good = np.isfinite(path).all(axis=1)
        ax.plot(path[good, 0] * MM, path[good, 1] * MM, lw=1.2, zorder=3,
                color=WORST_COLOURS[k % len(WORST_COLOURS)],
                label=labels[k] if k < len(labels) else None)
    if mean is not None:
        ax.plot(mean[::20, 0] * MM, mean[::20, 1] * MM, "--", color="tab:blue", lw=1.0,
                label="learnt mean path (target)", zorder=3)
    fig = ax.get_figure(root=True)
    assert isinstance(fig, Figure)
    # below the axes (never over a wall), above the footer; the axes' box is final after it
    place_legend_below(fig, ax, ax.get_legend_handles_labels()[0], FOOTER_TOP,
                       ncols=(2, 3), fontsize=7.5)
    if task.reach > 0:  # to scale: drawn once the box is final
        for gap in task.gaps:
            for piece in wall_pieces(gap):
                ax.plot(piece[:, 0] * MM, piece[:, 1] * MM, color="tab:red", alpha=0.25,
                        lw=2 * task.reach * MM * _points_per_mm(ax), solid_capstyle="round",
                        zorder=2)
    label_plane(ax, task, clearance_m=task.reach)  # clear of the reach band too


def _points_per_mm(ax: Axes) -> float:
    """Line width (points) of 1 mm in data units, for drawing the reach band to scale."""
    fig = ax.get_figure()
    assert isinstance(fig, Figure)  # the report's axes sit on a page's figure
    x0, x1 = ax.get_xlim()
    width_in = ax.get_position().width * fig.get_figwidth()
    return width_in * 72.0 / max(x1 - x0, 1e-9)


def check_lines(summary: dict[str, Any]) -> list[tuple[str, str]]:
    """(label, text) lines of the check's result, in words with units."""
    from rlfd_cli.workflow.summary import settings_phrase

    def pct(p: Any) -> str:
        return f"{100 * p:.1f} %" if isinstance(p, int | float) else "-"

    n = summary.get("runs")
    lo, hi = (summary.get("collision_ci95") or [None, None])[:2]
    lines = [("Model", f"{summary.get('fit_id') or '-'} on layout "
                       f"{summary.get('task_id') or 'of the session'}; {n} simulated runs "
                       f"(seed {summary.get('seed')}): patients, pushes up to f_max, the "
                       "4 diagonals"),
             ("Collisions", f"{summary.get('collisions')} of {n} runs: probability "
                            f"{pct(summary.get('collision_probability'))} (95 % Wilson "
                            f"interval {pct(lo)} to {pct(hi)}); "
                            f"{allowed_phrase(summary.get('max_collision_probability'))}")]
    per_gap = summary.get("per_gap") or {}
    if per_gap:
        lines.append(("Per gap", ", ".join(f"{g} {pct(p)}" for g, p in per_gap.items())))
    if "goal_rate" in summary:
        lines.append(("Reached B", f"{pct(summary['goal_rate'])} of the runs (pushes are "
                                   "meant to hold some of them off B)"))
    clear = summary.get("min_clearance_m") or {}
    if clear:
        lines.append(("Clearance", f"closest a run came to a wall {clear['p0'] * MM:.2f} mm; "
                                   f"1st percentile {clear['p1'] * MM:.2f} mm, median "
                                   f"{clear['p50'] * MM:.2f} mm"))
    if "max_deviation_sigma" in summary:
        lines.append(("Deviation", f"at most {summary['max_deviation_sigma']:.2f} σ from the "
                                   "mean path (measured on the robot)"))
    stops = summary.get("protective_stops")
    if stops is not None:
        lines.append(("Stops", f"{stops} protective stop(s)"))
    energy = summary.get("energy") or {}
    if energy:
        above = energy["runs_generating_net_energy"]
        lines.append(("Energy", f"at most {energy['max_net_generated_j']:.4f} J generated "
                                f"by the controller in a run ({above} runs above 0)"))
    share = (summary.get("stability") or {}).get("violation_share") or {}
    if share:
        lines.append(("Stability", f"Kronander-Billard condition violated "
                                   f"{pct(share.get('t', 0))} (tangential), "
                                   f"{pct(share.get('n', 0))} (normal) of the time"))
    lines.append(("Settings", settings_phrase(summary.get("settings"))))
    tune = summary.get("tune")
    if tune and tune.get("tried"):
        tried = tune["tried"]
        best = min(tried, key=lambda t: t["collision_probability"])
        lines.append(("Tuning", f"{'found' if tune.get('found') else 'NOT found'}: "
                                f"{len(tried)} setting(s) tried, smallest change first; "
                                f"lowest collision probability {pct(best['collision_probability'])}"
                                f" with {best['description']}"))
    return lines


def check_page(check: dict[str, Any], task: Task | None,
               mean: np.ndarray | None = None, size: tuple[float, float] = (11.69, 8.27),
               ) -> plt.Figure:
    """One report page: the envelope figure on the layout the check ran on, the verdict
    in large type and the check's result in words beside it."""
    summary = check["summary"]
    session_task, task = task, check.get("task") or task
    fig = plt.figure(figsize=size)
    ax = fig.add_axes((0.06, 0.22, 0.52, 0.68))  # room for the colour bar and the legend
    worst = summary.get("worst", [])
    labels = [f"run {w['run_index']}: {w['description']}" for w in worst]
    if task is not None:
        plot_check_envelope(ax, task, np.asarray(check["envelope_counts"]),
                            list(check["extent_m"]), np.asarray(check["worst_paths"]), labels,
                            mean if task == session_task else None)  # mean: /task's
    ax.set_title(f"Safety check {check['name']}: envelope of {summary.get('runs')} runs, "
                 "worst runs highlighted", fontsize=10)
    x, y = 0.68, 0.9
    if "collision_ci95" not in summary:
        fig.text(x, y, "(no summary stored)", fontsize=10)
        return fig
    passed = bool(summary.get("passed"))
    fig.text(x, y, "PASSED" if passed else "FAILED", fontsize=22, weight="bold",
             color="forestgreen" if passed else "firebrick", va="top")
    y -= 0.075
    for label, text in check_lines(summary):
        fig.text(x, y, label, fontsize=8, weight="bold", va="top")
        for line in textwrap.wrap(text, 44):
            fig.text(x + 0.075, y, line, fontsize=8, va="top")
            y -= 0.021
        y -= 0.006
        if y < 0.08:
            break
    return fig
