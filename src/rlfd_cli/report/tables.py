"""The report's tables: the rows (plain text with units) and drawing them on a page, and
the one wrapped-text drawer every text page uses (wrapped_text).

Row heights are fixed fractions of the page, so nothing overlaps whatever the number of rows.
"""

from __future__ import annotations

import textwrap
from typing import Any

from rlfd_cli.report import mpl_setup  # noqa: F401  (first: see its docstring)

# isort: split
import matplotlib.pyplot as plt
import numpy as np

MM = 1000.0
ROW_HEIGHT = 0.024  # figure fraction per table row
RUN_ROW_HEIGHT = 0.021  # the per-run table
HEADER_ROWS = 1.6  # the header row is taller (two-line labels)


def fmt(value: Any, scale: float = 1.0, digits: int = 1) -> str:
    """A table cell: '-' for a value that does not exist (None, NaN), never 'nan'."""
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    return f"{value * scale:.{digits}f}"


def _outcome(entry: dict[str, Any]) -> dict[str, Any]:
    return entry.get("outcome") or entry


def _stop(o: dict[str, Any]) -> str:
    reason = o.get("stop_reason", "none")
    return "-" if reason in ("none", None) else reason.replace("_", " ")


#: (header, cell function) of the per-run table; the first two columns are always shown.
def run_columns(several_conditions: bool) -> list[tuple[str, Any]]:
    columns: list[tuple[str, Any]] = [
        ("Trial / run", lambda e, o, m: e["name"]),
        ("Kind", lambda e, o, m: e["_kind"]),
    ]
    if several_conditions:
        columns.append(("Condition", lambda e, o, m: e.get("condition") or "-"))
    columns += [
        ("Reached B", lambda e, o, m: fmt(o.get("goal_reached")) if "goal_reached" in o
         else "-"),
        ("Wall\ncollisions", lambda e, o, m: fmt(o.get("collisions"), digits=0)),
        ("Final dist.\nto B [mm]", lambda e, o, m: fmt(o.get("final_distance_m"), MM)),
        ("Protective\nstop", lambda e, o, m: _stop(o)),
        ("Movement\ntime [s]", lambda e, o, m: fmt(m.get("movement_time_s"))),
        ("RMS dist. to\nmean path [mm]",
         lambda e, o, m: fmt(m.get("rms_path_deviation_m"), MM)),
        ("Within 3σ\nband [%]",
         lambda e, o, m: fmt(m.get("share_within_3sigma_of_path"), 100, 0)),
        ("Patient's peak\nforce [N]", lambda e, o, m: fmt(m.get("peak_force_n"))),
        ("SPARC\n[-]", lambda e, o, m: fmt(m.get("sparc"), digits=2)),
    ]
    return columns


def run_table(doc: dict[str, Any]) -> tuple[list[str], list[list[str]]]:
    """One row per demonstration, unassisted trial and run; columns that hold the same
    value on every row are dropped (the name and kind columns always stay)."""
    entries = []
    for kind, key in (("demonstration", "demonstrations"), ("patient alone", "unassisted"),
                      ("assisted", "assisted"), ("worst case", "worst_case")):
        for e in doc[key]:
            label = kind
            if e.get("worst_case_force_tn"):
                f_t, f_n = e["worst_case_force_tn"]
                label = f"worst case ({f_t:+.1f}, {f_n:+.1f}) N"
            entries.append({**e, "_kind": label})
    columns = run_columns(len(doc.get("conditions") or []) > 1)
    rows = [[cell(e, _outcome(e), e.get("metrics") or {}) for _, cell in columns]
            for e in entries]
    keep = [i for i in range(len(columns))
            if i < 2 or len(rows) < 2 or len({r[i] for r in rows}) > 1]
    return [columns[i][0] for i in keep], [[r[i] for i in keep] for r in rows]


COMPARISON_ROWS = [
    ("Trials / runs", "n", 1.0, 0),
    ("Reached B (within the goal tolerance) [%]", "goal_reached_rate", 100.0, 0),
    ("Without any wall collision [%]", "collision_free_rate", 100.0, 0),
    ("Success: both, gaps passed in order [%]", "success_rate", 100.0, 0),
    ("Wall collisions (total)", "total_collisions", 1.0, 0),
    ("Protective stops", "protective_stops", 1.0, 0),
    ("Mean final distance to B [mm]", "mean_final_distance_m", MM, 1),
    ("Mean RMS distance from the mean path [mm]", "rms_path_deviation_m", MM, 1),
    ("Mean RMS distance from μ(t) (timing counts) [mm]", "rms_deviation_m", MM, 1),
    ("Mean share within the 3σ band [%]", "share_within_3sigma_of_path", 100.0, 0),
    ("Patient's peak force on the handle [N]", "peak_force_n", 1.0, 1),
    ("Mean SPARC (closer to 0 = smoother)", "sparc", 1.0, 2),
]


def comparison_groups(doc: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
    """(column title, group summary) for the comparison table: demonstrations, the patient
    alone, then assisted and worst case per condition (one column each)."""
    c = doc["comparison"]
    groups = [(title, c[key]) for title, key in (("Demonstrations", "demonstrations"),
                                                 ("Patient alone", "unassisted")) if c[key]]
    by_condition = doc.get("comparison_by_condition") or []
    several = len(by_condition) > 1
    for what, key in (("Assisted", "assisted"), ("Worst case", "worst_case")):
        for entry in by_condition:
            if entry[key]:
                groups.append((f"{what} ({entry['condition']})" if several else what,
                               entry[key]))
    return groups


def comparison_table(doc: dict[str, Any]) -> tuple[list[str], list[list[str]]]:
    groups = comparison_groups(doc)
    rows = []
    for label, key, scale, digits in COMPARISON_ROWS:
        row = [label]
        for _, summary in groups:
            value = summary.get(key, summary["metric_means"].get(key))
            row.append(fmt(value, scale, digits))
        rows.append(row)
    titles = [title.replace("Demonstrations", "Demon-\nstrations").replace(" (", "\n(")
              .replace("Patient alone", "Patient\nalone").replace("Worst case", "Worst\ncase")
              for title, _ in groups]
    return ["Measure", *titles], rows


def draw_table(fig: plt.Figure, left: float, top: float, width: float, columns: list[str],
               rows: list[list[str]], widths: list[float], font: float = 8.0,
               row_height: float = ROW_HEIGHT, first_column_left: bool = False) -> float:
    """Draw a table whose top-left corner is at (left, top) in figure fraction; returns its
    bottom. ``widths``: each column's share of ``width``. Drawn as one grid of lines, a
    grey header band and one text per cell (matplotlib's Table measures every cell's text
    again on each draw, a fifth of a report's PDF time). Every cell shares one clip path
    (the axes' own patch, as each axes text gets; an axes text is not clipped when drawn):
    made for each cell, it was half of what building a cell cost."""
    from matplotlib.collections import LineCollection
    from matplotlib.transforms import TransformedPatchPath

    height = row_height * (len(rows) + HEADER_ROWS)
    ax = fig.add_axes((left, top - height, width, height))
    ax.axis("off")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    if not rows:
        ax.text(0, 1, "none", va="top", fontsize=font)
        return top - height
    unit = 1.0 / (len(rows) + HEADER_ROWS)
    header = HEADER_ROWS * unit
    total = float(sum(widths))
    edges = np.concatenate([[0.0], np.cumsum(widths) / total])
    ys = [1.0, 1.0 - header, *(1.0 - header - unit * np.arange(1, len(rows) + 1))]
    ax.add_patch(plt.Rectangle((0, 1 - header), 1, header, facecolor="0.9", lw=0,
                               zorder=0))
    grid = [[(0, y), (1, y)] for y in ys] + [[(x, 0), (x, 1)] for x in edges]
    ax.add_collection(LineCollection(grid, colors="0.75", linewidths=0.8, zorder=1))
    pad = 0.02 * (edges[1] - edges[0])
    clip = TransformedPatchPath(ax.patch)
    for col, label in enumerate(columns):
        ax.text((edges[col] + edges[col + 1]) / 2, 1 - header / 2, label, ha="center",
                va="center", fontsize=font, weight="bold", zorder=2, clip_path=clip)
    for i, row in enumerate(rows):
        y = 1 - header - unit * (i + 0.5)
        for col, cell in enumerate(row):
            at_left = col == 0 and first_column_left
            x = edges[col] + pad if at_left else (edges[col] + edges[col + 1]) / 2
            ax.text(x, y, cell, ha="left" if at_left else "center", va="center",
                    fontsize=font, zorder=2, clip_path=clip)
    return top - height


#: The widest a line of text may reach on a page (figure fraction), and the mean width of a
#: character of DejaVu Sans (wider than the Helvetica the PDF sets text in: report.pdf_text, so
#: lines wrapped to it fit) in em, rounded up for digits and capitals
#: (0.64 em) mixed with prose (about 0.5 em): what wrapped_text wraps to by default.
RIGHT_MARGIN = 0.97
CHAR_EM = 0.55


def wrapped_text(fig: plt.Figure, x: float, y: float, text: str, width: int | None,
                 size: float, step: float, **kwargs: Any) -> float:
    """``text`` wrapped at ``width`` characters (None: as many as fit between ``x`` and
    RIGHT_MARGIN at ``size`` points), one line per ``step`` (figure fraction) down from
    (x, y); returns the y below the last line."""
    if width is None:
        room_pt = (RIGHT_MARGIN - x) * fig.get_figwidth() * 72.0
        width = max(20, int(room_pt / (CHAR_EM * size)))
    for line in textwrap.wrap(text, width):
        fig.text(x, y, line, fontsize=size, **kwargs)
        y -= step
    return y
