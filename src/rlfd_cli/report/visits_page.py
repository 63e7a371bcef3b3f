"""The report's second page: this visit's assistance and dose against the previous visit,
the standard reaching measures with their change and its minimal detectable change (MDC95),
the trend over the patient's visits, and the therapist's notes (``rlfd note``).

Pure layout of the report document (``workflow.reporting.session_report``): the numbers are
computed there; this module only words and draws them.
"""

from __future__ import annotations

import textwrap
from collections.abc import Callable, Sequence
from functools import partial
from typing import Any

from rlfd_cli.report import mpl_setup  # noqa: F401  (first: see its docstring)

# isort: split
import matplotlib.pyplot as plt

from rlfd_cli.report.figure_pages import PAGE
from rlfd_cli.report.reaching_chart import CHART_MIN_HEIGHT, reaching_chart
from rlfd_cli.report.tables import CHAR_EM, HEADER_ROWS, draw_table, fmt, wrapped_text
from rlfd_cli.report.verdict import local_time
from rlfd_cli.workflow.history import REACHING

GROUPS = (("unassisted", "Patient alone"), ("assisted", "Assisted"))


def _mean_sd(summary: dict[str, Any] | None, key: str, scale: float, digits: int) -> str:
    cell = (summary or {}).get(key) or {}
    if cell.get("mean") is None:
        return "-"
    sd = cell.get("sd")
    text = fmt(cell["mean"], scale, digits)
    return f"{text} ± {fmt(sd, scale, digits)}" if sd is not None else text


def _change(row: dict[str, Any] | None, scale: float, digits: int) -> tuple[str, str]:
    """(change cell, MDC95 cell): the change marked "*" when it exceeds the MDC95."""
    if row is None:
        return "-", "-"
    change = f"{row['change'] * scale:+.{digits}f}"
    if row["beyond_mdc"]:
        change += " *"
    return change, fmt(row["mdc95"], scale, digits)


def reaching_table(doc: dict[str, Any]) -> tuple[list[str], list[list[str]], bool]:
    """Columns and rows of the reaching-measures table (and whether a previous visit is
    compared): per group this visit's mean ± SD, then, with a previous visit, the change
    and its MDC95."""
    progress = doc.get("progress") or {}
    changes = progress.get("changes") or {}
    compared = bool(progress.get("previous")) and not progress.get("layout_differs")
    groups = [(key, title) for key, title in GROUPS if (doc.get("reaching") or {}).get(key)]
    columns = ["Measure [unit]"]
    for _, title in groups:
        columns.append(f"{title}\nmean ± SD")
        if compared:
            columns += [f"{title}\nchange", f"{title}\nMDC95"]
    rows = []
    for key, label, scale, unit, digits in REACHING:
        row = [f"{label} [{unit}]"]
        for group, _ in groups:
            row.append(_mean_sd(doc["reaching"][group], key, scale, digits))
            if compared:
                found = next((c for c in changes.get(group, []) if c["measure"] == key), None)
                row += list(_change(found, scale, digits))
        rows.append(row)
    return columns, rows, compared


def assistance_lines(doc: dict[str, Any]) -> list[str]:
    """The assistance level and the stiffness schedule, this visit and the previous one;
    the dose of both."""
    a = doc.get("assistance")
    prev = (doc.get("progress") or {}).get("previous")
    lines = []
    if a is None:
        lines.append("No model yet: no assistance.")
    else:
        k = a["schedule"]
        level = ("as learnt from the demonstrations" if not a["adapted"] else
                 f"adapted (rlfd adapt): k_n at {a['share_of_learnt']['n']:.0%}, k_t at "
                 f"{a['share_of_learnt']['t']:.0%} of the learnt")
        applied = ("" if a["applied_k_n_mean"] is None else
                   f"; the assisted runs applied k_n {a['applied_k_n_mean']:.0f} N/m on average "
                   "(after the safety limits)")
        lines.append(f"This visit, model {a['fit_id']} ({level}): the robot's stiffness k_n "
                     f"{k['k_n_mean']:.0f} N/m on average ({k['k_n_min']:.0f}-"
                     f"{k['k_n_max']:.0f}), k_t {k['k_t_mean']:.0f} N/m ({k['k_t_min']:.0f}-"
                     f"{k['k_t_max']:.0f}){applied}.")
    if prev:
        lines.append(previous_phrase(prev, a))
    dose = doc.get("dose") or {}
    if dose:
        lines.append(_dose_phrase("Dose this visit", dose))
    if prev and prev.get("dose"):
        lines.append(_dose_phrase("Dose at the previous visit", prev["dose"]))
    return lines


def previous_phrase(prev: dict[str, Any], now: dict[str, Any] | None) -> str:
    """The previous visit's assistance: the stiffness its runs applied against this visit's,
    and the model it ended with."""
    when = local_time(prev.get("created_utc"), seconds=False)
    fits = ", ".join(prev.get("run_fit_ids") or [])
    text = (f"Previous visit ({when}): its assisted runs used model {fits}" if fits else
            f"Previous visit ({when}): it had no assisted runs")
    before = prev.get("assisted_mean_k_n_n_per_m")
    if before is not None:
        text += f" and applied k_n {before:.0f} N/m on average"
        after = None if now is None else now.get("applied_k_n_mean")
        if after is not None:
            d = after - before
            text += (f"; this visit's runs applied {abs(d):.0f} N/m "
                     f"{'less (less assistance)' if d < 0 else 'more (more assistance)'}"
                     if abs(d) >= 0.5 else "; this visit's runs applied the same")
    end = prev.get("model_fit_id")
    if end:
        text += (f". It ended with model {end}"
                 f"{' (adapted by rlfd adapt)' if prev.get('model_adapted') else ''}")
    return text + "."


def _dose_phrase(what: str, dose: dict[str, Any]) -> str:
    return (f"{what}: {dose['assisted_repetitions']} assisted repetitions and "
            f"{dose['unassisted_repetitions']} alone; {dose['active_time_s']:.0f} s moving "
            f"of {dose['time_on_task_s']:.0f} s on the task.")


def _trend_axes(fig: plt.Figure, rect: tuple[float, float, float, float],
                trend: list[dict[str, Any]]) -> None:
    """Success rates (assisted, alone) and the assistance level over the visits."""
    ax = fig.add_axes(rect)
    x = list(range(1, len(trend) + 1))
    for key, label, style in (("assisted_success_rate", "assisted: success", "o-"),
                              ("unassisted_success_rate", "alone: success", "s-"),
                              ("assistance_level", "assistance level (k_n applied / learnt)",
                               "^--")):
        ys = [r.get(key) for r in trend]
        if any(v is not None for v in ys):
            ax.plot([xi for xi, v in zip(x, ys, strict=True) if v is not None],
                    [100 * v for v in ys if v is not None], style, label=label, ms=4)
    ax.set_xticks(x, [local_time(r.get("created_utc"), seconds=False).split(" ")[0]
                      + f"\nvisit {i}" for i, r in zip(x, trend, strict=True)], fontsize=7)
    ax.set_ylabel("%", fontsize=8)
    ax.tick_params(axis="y", labelsize=7)
    ax.set_xlim(0.5, len(trend) + 0.5)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.28), ncol=2,
              frameon=False)
    ax.set_title("Trend over the visits", fontsize=9)


def visits_page(doc: dict[str, Any], measures: Sequence[str] = ()) -> plt.Figure:
    """Page 2: assistance and dose (vs the previous visit), reaching measures (the table,
    then run by run where the page has room), trend, notes; and ``measures``, page 1's
    "What the measures mean" when page 1 has no room for it (a page of its own would hold
    only these few lines)."""
    fig = plt.figure(figsize=PAGE)
    fig.text(0.04, 0.95, "Assistance, progress over visits and reaching measures",
             fontsize=13, weight="bold")
    progress = doc.get("progress")
    if progress is None:
        found = "earlier visits not looked for (give --history DIR)"
    elif progress.get("previous"):
        found = (f"{progress['visits']} visits of this patient ({progress['searched']}); "
                 "compared with the previous one")
    else:
        found = f"no earlier visit of this patient found ({progress['searched']})"
    if progress and progress.get("copies"):
        found += (f"; {len(progress['copies'])} copied file(s) of a visit counted once")
    if progress and progress.get("caution"):
        found += f"; note: {progress['caution']}"
    if progress and progress.get("layout_differs"):
        found += f"; {progress['layout_differs']}"
    y = wrapped_text(fig, 0.04, 0.925, found, None, 8.5, 0.02, color="0.25")
    y -= 0.01
    for line in assistance_lines(doc):
        y = wrapped_text(fig, 0.05, y, "• " + line, None, 9, 0.022)
    columns, rows, compared = reaching_table(doc)
    y -= 0.02
    fig.text(0.04, y, "Reaching measures (Kinarm visually guided reaching set), per run",
             fontsize=11, weight="bold")
    width = 0.56 if compared else 0.5
    first = 0.3 if compared else 0.44
    rest = (1 - first) / max(1, len(columns) - 1)
    bottom = y - 0.01
    if len(columns) > 1:
        bottom = draw_table(fig, 0.04, y - 0.01, width, columns, rows,
                            [first] + [rest] * (len(columns) - 1), font=7,
                            first_column_left=True,
                            row_height=min(0.024, (y - 0.3) / (len(rows) + HEADER_ROWS)))
    else:
        fig.text(0.05, y - 0.03, "No assisted runs or patient-alone trials yet.", fontsize=9)
        bottom = y - 0.04
    explain = ("Reaction time: from the start of the run to movement onset (speed above 5 % "
               "of the reach's peak). Movement time: from onset to the movement's end, the "
               "hand in B's goal tolerance and slow (tremor-free speed ≤ 5 % of the reach's "
               "peak), so a tremor at B does not prolong it. Initial direction error: angle "
               "between the line to B and the hand's first sub-movement (onset to the first "
               "speed minimum). Initial speed ratio: that sub-movement's peak speed / the "
               "peak speed. Speed maxima: peaks standing out by 10 % of the peak speed "
               "between onset and the end (sub-movements; a tremor during the reach adds "
               "maxima, one at B after the end does not). Path-length ratio: path length / "
               "straight distance A-B (this task's gaps make it above 1). ")
    if compared:
        explain += ("Change: this visit's mean minus the previous one's; * marks a change "
                    "beyond the minimal detectable change MDC95 = 1.96 √(SEM₁² + SEM₂²), "
                    "SEM from the spread of the runs within each visit; smaller changes may "
                    "be measurement noise.")
    chars = column_chars(fig, width, 7)
    left_y = wrapped_text(fig, 0.04, bottom - 0.02, explain, chars, 7, 0.016, color="0.25")
    trend = (progress or {}).get("trend") or []
    x0 = 0.04 + width + 0.05
    if len(trend) >= 2:
        _trend_axes(fig, (x0 + 0.02, 0.5, 0.93 - x0 - 0.02, 0.25), trend)
        ny = NOTES_TOP  # below the trend chart
    else:  # where the trend will be: a line saying when, then the notes under it
        fig.text(x0, y, "Trend over the visits", fontsize=11, weight="bold")
        ny = wrapped_text(fig, x0, y - 0.028, NO_TREND, 60, 8.5, 0.02, color="0.3") - 0.025
    ny = _notes(fig, x0, ny, doc.get("notes") or [])
    if measures and len(trend) < 2:  # the right column has room under the notes
        _measures(fig, x0, ny - 0.02, measures, 62)
    elif measures:
        left_y = _measures(fig, 0.04, left_y - 0.02, measures, column_chars(fig, width, 7.5))
    chart_top = left_y - 0.015
    if chart_top - CHART_BOTTOM >= CHART_MIN_HEIGHT:
        height = min(chart_top - CHART_BOTTOM, CHART_MAX_HEIGHT)  # under the text above
        reaching_chart(fig, (0.05, chart_top - height, width - 0.01, height), doc)
    return fig


#: What stands where the trend chart will be while this is the patient's only visit found.
NO_TREND = ("One visit found so far: success and assistance level over the visits are "
            "drawn here from the second visit on (rlfd report S.h5 --history DIR, or the "
            "patient's sessions kept in one folder).")
#: Figure fraction: the bottom of page 2's run-by-run chart (above the footer) and its
#: tallest height.
CHART_BOTTOM = 0.07
CHART_MAX_HEIGHT = 0.3


def column_chars(fig: plt.Figure, width: float, size: float) -> int:
    """Characters of ``size`` points a line ``width`` (figure fraction) wide holds, in the
    widest of the fonts the page is measured or drawn in (tables.CHAR_EM), so that text
    wrapped at it stays in its column."""
    return max(40, int(width * fig.get_figwidth() * 72.0 / (CHAR_EM * size)))


def _notes(fig: plt.Figure, x0: float, ny: float, notes: list[dict[str, Any]]) -> float:
    """The therapist's notes from ``ny`` down (or where to find them); returns the y below."""
    fig.text(x0, ny, "Therapist's notes" + (" (newest first)" if len(notes) > 1 else ""),
             fontsize=11, weight="bold")
    ny -= 0.028
    lines = note_lines(notes)
    if not notes:
        return wrapped_text(fig, x0, ny, 'None yet (add one with rlfd note SESSION "text").',
                            60, 8.5, 0.02, color="0.3")
    if len(lines) <= NOTE_LINES_ON_PAGE_2:
        _draw_note_lines(fig, x0, ny, lines)
        return ny - NOTE_STEP * len(lines)
    where = "page" if _notes_page_count(lines) == 1 else "pages"
    return wrapped_text(fig, x0, ny, f"{len(notes)} notes: all of them, newest first, on "
                        f"the notes {where} after this one.", 60, 8.5, 0.02, color="0.3")


def _measures(fig: plt.Figure, x: float, y: float, measures: Sequence[str],
              chars: int) -> float:
    """Page 1's "What the measures mean" from ``y`` down; returns the y below."""
    fig.text(x, y, "What the measures mean (page 1)", fontsize=11, weight="bold")
    y -= 0.028
    for note in measures:
        y = wrapped_text(fig, x, y, note, chars, 7.5, 0.018) - 0.006
    return y


#: A note's lines: characters per line, the line step (figure fraction), the top of the
#: notes on page 2 under the trend chart and how many lines fit below it (above the footer,
#: y = 0.07); without the chart they start higher, and the same count fits.
NOTE_WIDTH = 58
NOTE_STEP = 0.019
NOTES_TOP = 0.36
NOTE_LINES_ON_PAGE_2 = int((NOTES_TOP - 0.028 - 0.07) / NOTE_STEP)
#: The notes pages (when page 2 has no room for them all): two columns of this many lines.
NOTES_PAGE_COLUMNS = (0.04, 0.52)
NOTE_LINES_PER_COLUMN = int((0.9 - 0.07) / NOTE_STEP)


def note_lines(notes: list[dict[str, Any]]) -> list[tuple[str, bool]]:
    """Every note, newest first, as (line, is_header) lines: its time and author, then its
    text wrapped at NOTE_WIDTH with its own line breaks kept; a blank line between notes."""
    out: list[tuple[str, bool]] = []
    for n in reversed(notes):
        if out:
            out.append(("", False))
        out.append((f"{local_time(n['utc'], seconds=False)}, {n['user']}:", True))
        for paragraph in str(n["text"]).split("\n"):
            out.extend((line, False) for line in textwrap.wrap(paragraph, NOTE_WIDTH) or [""])
    return out


def _draw_note_lines(fig: plt.Figure, x: float, y: float,
                     lines: list[tuple[str, bool]]) -> None:
    for text, header in lines:
        if text:
            fig.text(x if header else x + 0.01, y, text, fontsize=8,
                     weight="bold" if header else "normal")
        y -= NOTE_STEP


def _notes_page_count(lines: list[tuple[str, bool]]) -> int:
    """How many notes pages ``lines`` (:func:`note_lines`) take: 0 when page 2 holds them."""
    if len(lines) <= NOTE_LINES_ON_PAGE_2:
        return 0
    return -(-len(lines) // (NOTE_LINES_PER_COLUMN * len(NOTES_PAGE_COLUMNS)))


def notes_pages(doc: dict[str, Any]) -> list[Callable[[], plt.Figure]]:
    """The pages after page 2 holding every note, newest first, when page 2 has no room
    for them all (none otherwise): two columns a page, a note continuing where it breaks."""
    lines = note_lines(doc.get("notes") or [])
    per_page = NOTE_LINES_PER_COLUMN * len(NOTES_PAGE_COLUMNS)

    def page(start: int) -> plt.Figure:
        fig = plt.figure(figsize=PAGE)
        title = "Therapist's notes (newest first)" + (" (continued)" if start else "")
        fig.text(0.04, 0.95, title, fontsize=13, weight="bold")
        for k, x in enumerate(NOTES_PAGE_COLUMNS):
            first = start + k * NOTE_LINES_PER_COLUMN
            _draw_note_lines(fig, x, 0.9, lines[first:first + NOTE_LINES_PER_COLUMN])
        return fig

    return [partial(page, k * per_page) for k in range(_notes_page_count(lines))]

