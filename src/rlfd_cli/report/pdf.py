"""The session report PDF (matplotlib): a first page a clinician reads at a glance (what the
data are, the verdict, the comparison and what its measures mean), the table of every trial
and run, then figures like the paper's (Figs 7-10). Every page carries a footer saying
whether the data are simulated and that rlfd is research software, not a medical device.
Written atomically (temp file, then rename)."""

from __future__ import annotations

import textwrap
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

from rlfd_cli.report import mpl_setup  # first: see its docstring

# isort: split
import matplotlib.pyplot as plt
from matplotlib.colors import to_rgba
from matplotlib.typing import RcKeyType

from rlfd_cli.console import range_text
from rlfd_cli.report.check_figure import check_page
from rlfd_cli.report.figure_pages import (
    PAGE,
    assisted_page,
    demonstration_page,
    schedule_page,
    worst_case_page,
)
from rlfd_cli.report.page_writer import FigurePage, PageMaker, save_pages
from rlfd_cli.report.tables import (
    HEADER_ROWS,
    RUN_ROW_HEIGHT,
    comparison_table,
    draw_table,
    run_table,
    wrapped_text,
)
from rlfd_cli.report.verdict import (
    distinguishing_labels,
    local_time,
    measure_notes,
    safety_verdict_lines,
    verdict_lines,
)
from rlfd_cli.workflow.reporting import ReportData

DISCLAIMER = "rlfd is research software, not a medical device; not for clinical decisions."
SIMULATED_MARK = "SIMULATED DATA: no person was measured"
RUN_TABLE_TITLE = "Trials and runs"

def short_origin(origin: dict[str, Any] | None) -> str:
    if not origin:
        return ""
    if origin["simulated"]:
        return SIMULATED_MARK
    if origin["measured_trials"] and not (origin["simulated_trials"] or
                                          origin["simulated_runs"]):
        return "Measured data (recordings or the robot link; no simulator)"
    return ("Measured trials, SIMULATED runs" if origin["simulated_runs"]
            else "Measured and SIMULATED trials")


def add_footer(fig: plt.Figure, origin_text: str, where: str, i: int, n: int) -> None:
    """The footer of page ``i`` of ``n``: data origin (red when simulated), the disclaimer,
    and "<where> - page i of n"."""
    fig.add_artist(plt.Line2D([0.03, 0.97], [0.03, 0.03], color="0.6", lw=0.6,
                              transform=fig.transFigure))
    if origin_text:
        simulated = "SIMULATED" in origin_text
        fig.text(0.03, 0.012, origin_text, fontsize=8, weight="bold",
                 color="firebrick" if simulated else "0.2")
    fig.text(0.5, 0.012, DISCLAIMER, fontsize=7.5, ha="center", color="0.2")
    fig.text(0.97, 0.012, f"{where} - page {i} of {n}", fontsize=7.5, ha="right",
             color="0.2")


def add_footers(pages: list[plt.Figure], origin_text: str, where: str) -> None:
    """The footer (add_footer) of every page of ``pages``."""
    for i, fig in enumerate(pages, start=1):
        add_footer(fig, origin_text, where, i, len(pages))


def _banner(fig: plt.Figure, y: float, head: str, colour: str, lines: list[str]) -> float:
    """The safety verdict: a framed block, its headline in ``colour``; returns its bottom."""
    wrapped = [w for line in lines for w in textwrap.wrap(line, 150)]
    height = 0.05 + 0.024 * len(wrapped)  # the last line's descenders clear the frame
    fig.add_artist(plt.Rectangle((0.035, y - height), 0.93, height, transform=fig.transFigure,
                                 facecolor=to_rgba(colour, 0.08), edgecolor=colour, lw=1.5))
    fig.text(0.045, y - 0.03, head, fontsize=13, weight="bold", color=colour)
    ty = y - 0.058
    for line in wrapped:
        fig.text(0.045, ty, line, fontsize=9.5, color="0.1")
        ty -= 0.024
    return y - height


def first_page(doc: dict[str, Any]) -> tuple[list[plt.Figure], list[str]]:
    """Page 1: the safety verdict first, then what the runs and trials did (per
    condition), the session's facts, the groups compared and what the measures mean.
    Returns its figures (a second one holds the groups compared and the notes when page 1
    has no room for the table) and the notes page 1 had no room for: page 2 takes them (a
    page of their own held only these few lines)."""
    s, p, model = doc["session"], doc["profile"], doc["model"]
    origin = doc.get("data_origin") or {}
    fig = plt.figure(figsize=PAGE)
    who = f"patient {s['patient_id']}" + (" (simulated)" if origin.get("simulated") else "")
    fig.text(0.04, 0.95, f"rlfd session report - {who}", fontsize=17, weight="bold")
    if origin:
        fig.text(0.04, 0.918, origin["statement"], fontsize=9.5, weight="bold",
                 color="firebrick" if "SIMULATED" in origin["statement"] else "0.1")
    head, colour, lines = safety_verdict_lines(doc)
    y = _banner(fig, 0.905, head, colour, lines) - 0.035
    fig.text(0.04, y, "What the runs and trials did", fontsize=12, weight="bold")
    y -= 0.03
    for line in verdict_lines(doc):
        y = wrapped_text(fig, 0.05, y, "• " + line, 155, 9.5, 0.022)
    y -= 0.008
    task = doc["task"]
    details = [
        f"Session {s['session_id']} ({s['file']}); created {local_time(s['created_utc'])}, "
        f"last changed {local_time(s['last_changed_utc'])} ({s['audit_entries']} audit "
        f"entries); report {local_time(doc['generated_utc'])} by {doc['generated_by']}",
        f"Profile: f_max {p['f_max']:g} N (the patient's largest force), k_max "
        f"{p['k_max']:g} N/m (the robot's stiffest), tau {p['tau']:g} s",
        f"Task: {task['task_id'] if task else 'none (imported demonstrations)'}; "
        f"{len(doc['demonstrations'])} demonstrations, {len(doc['unassisted'])} patient "
        f"alone, {len(doc['assisted'])} assisted, {len(doc['worst_case'])} worst case",
    ]
    if model:
        sched = model["schedule"]
        details.append(
            f"Model {model['fit_id']}: K = {model['K']} Gaussians from "
            f"{len(model['trials'])} demonstrations; the robot's stiffness k_t "
            f"{range_text(sched['k_t_n_per_m']['min'], sched['k_t_n_per_m']['max'], 'N/m')}, "
            f"k_n {range_text(sched['k_n_n_per_m']['min'], sched['k_n_n_per_m']['max'], 'N/m')}")
    else:
        details.append("No model fitted yet.")
    for c in doc.get("conditions") or []:
        details.append(f"Condition {c['id']} ({len(c['runs'])} runs): {c['label']}")
    for line in details:
        y = wrapped_text(fig, 0.04, y, line, 175, 8, 0.02, color="0.15")
    columns, rows = comparison_table(doc)
    y -= 0.015
    pages = [fig]
    width = min(0.27 + 0.085 * (len(columns) - 1), 0.62) if len(columns) > 1 else 0.0
    x_notes = 0.04 + width + 0.02 if width else 0.04
    chars = max(40, int((0.97 - x_notes) * 190))
    notes = measure_notes(doc)
    notes_height = 0.028 + sum(0.018 * len(textwrap.wrap(n, chars)) + 0.006 for n in notes)
    table_height = 0.01 + (len(rows) + HEADER_ROWS) * 0.019 if width else 0.0
    def next_page(title: str) -> plt.Figure:
        page = plt.figure(figsize=PAGE)
        pages.append(page)
        page.text(0.04, 0.95, f"Page 1, continued: {title.lower()}", fontsize=13,
                  weight="bold")
        return page

    if y - table_height < 0.075:  # no room for the table: it and the notes go on
        fig = next_page("Groups compared and what the measures mean")
        y = 0.9
    if len(columns) > 1:
        fig.text(0.04, y, "Groups compared (means over trials and runs)", fontsize=11,
                 weight="bold")
        col_w = (1 - 0.27 / width) / (len(columns) - 1)
        room = y - 0.01 - 0.075  # above the footer and the note under the table
        row_height = min(0.024, room / (len(rows) + HEADER_ROWS))  # >= 0.019 (see above)
        bottom = draw_table(fig, 0.04, y - 0.01, width, columns, rows,
                            [0.27 / width] + [col_w] * (len(columns) - 1), font=7.5,
                            first_column_left=True, row_height=row_height)
        if doc["worst_case"]:
            wrapped_text(fig, 0.04, bottom - 0.018, "Worst case: the robot alone against a "
                     "constant push of f_max; no wall collision is expected, reaching B is "
                     "not.", int(width * 200), 7, 0.016, color="0.3")
    ny = y
    if ny - notes_height < 0.06:  # the notes do not fit beside the table: page 2 takes them
        return pages, notes
    fig.text(x_notes, ny, "What the measures mean", fontsize=11, weight="bold")
    ny -= 0.028
    for note in notes:
        ny = wrapped_text(fig, x_notes, ny, note, chars, 7.5, 0.018) - 0.006
    return pages, []


def run_table_pages(doc: dict[str, Any]) -> list[PageMaker]:
    """The per-run table on its own pages (as many as the rows need)."""
    columns, rows = run_table(doc)
    if not rows:
        return []
    per_page = int(0.82 / RUN_ROW_HEIGHT - HEADER_ROWS)
    widths_raw = [1.2 if c == "Kind" else 0.8 if c == "Trial / run" else 0.7 for c in columns]
    total = sum(widths_raw)
    widths = [w / total for w in widths_raw]

    def page(start: int) -> plt.Figure:
        fig = plt.figure(figsize=PAGE)
        title = RUN_TABLE_TITLE if start == 0 else f"{RUN_TABLE_TITLE} (continued)"
        fig.text(0.04, 0.95, title, fontsize=13, weight="bold")
        if start == 0:
            fig.text(0.04, 0.925, "One row per trial and run. Columns that are the same on "
                     "every row are left out; '-' means the measure does not exist for "
                     "that row.", fontsize=8.5)
        draw_table(fig, 0.04, 0.91, 0.92, columns, rows[start:start + per_page], widths,
                   font=7.5, row_height=RUN_ROW_HEIGHT)
        return fig

    return [partial(page, start) for start in range(0, len(rows), per_page)]


def figure_pages(doc: dict[str, Any], data: ReportData) -> list[PageMaker]:
    """Fig. 7, Fig. 8, then Fig. 9 and Fig. 10 for each condition (a Fig. 10 page per 4
    worst-case runs), each page naming its condition when there are several."""
    pages: list[PageMaker] = [FigurePage(demonstration_page, data)]
    if data.model is None:
        return pages
    pages.append(FigurePage(schedule_page, data))
    for name in used_layouts(data):  # Fig. 8 again on each other layout runs were made on
        layout = data.layouts[name]
        how = ("schedule reproduced for it by the task-parameterised model"
               if layout.schedule is not None else
               "the plain model's schedule, learnt on the session's layout, unchanged")
        pages.append(FigurePage(_with_subtitle, schedule_page, (data.on_layout(name),),
                             f"On layout {name} (task {layout.task.task_id}, "
                             f"{layout.attrs.get('task_source')}): {how}"))
    entries = {e["name"]: e for e in doc["assisted"] + doc["worst_case"]}
    conditions = doc.get("conditions") or []
    labels = distinguishing_labels(conditions)
    tolerance = data.task.goal.tolerance if data.task else None
    for mode in ("patient", "worst_case"):
        for c in conditions or [{"id": None}]:
            runs = [r for r in data.runs if r.attrs.get("mode") == mode
                    and entries.get(r.name, {}).get("condition") == c["id"]]
            if not runs:
                continue
            note = (f"Condition {c['id']}: {labels[c['id']]}" if len(conditions) > 1
                    else None)
            seen = data.on_layout(runs[0].attrs.get("layout"))  # a condition is one layout
            if mode == "patient":
                rms = {r.name: (entries[r.name].get("metrics") or {}).get("rms_path_deviation_m")
                       for r in runs}
                pages.append(FigurePage(_with_subtitle, assisted_page, (seen, runs, rms), note))
                continue
            for start in range(0, len(runs), 4):
                pages.append(FigurePage(_with_subtitle, worst_case_page,
                                     (seen, runs[start:start + 4], entries, tolerance), note))
    return pages


def _with_subtitle(draw: Callable[..., plt.Figure], args: tuple, text: str | None,
                   ) -> plt.Figure:
    fig = draw(*args)
    _subtitle(fig, text)
    return fig


def used_layouts(data: ReportData) -> list[str]:
    """The stored layouts (other than /task) that at least one run was made on, in order."""
    used = {r.attrs.get("layout") for r in data.runs}
    return [name for name in data.layouts if name in used]


def _subtitle(fig: plt.Figure, text: str | None) -> None:
    if text:
        fig.text(0.5, 0.925, text, ha="center", fontsize=10, color="0.15", style="italic")


#: matplotlib settings of every report page: titles at a fixed height above their axes (no
#: axes here has tick labels or an offset text on top), so that matplotlib does not measure
#: every axis's tight box to place each title (15 % of the time a page took to save); and
#: text as written, never mathtext (mpl_setup.TEXT_RC, also set globally there).
REPORT_RC: dict[RcKeyType, Any] = {"axes.titley": 1.0, **mpl_setup.TEXT_RC}


def report_plan(doc: dict[str, Any], data: ReportData) -> tuple[list[plt.Figure | PageMaker],
                                                                 str, str]:
    """The report's pages in order, page 1 (one to three figures: its layout decides how
    many) built, every other page a PageMaker; and the footer's origin text and place.

    Order: page 1 (safety verdict, outcomes, comparison, notes), page 2 (assistance,
    progress over visits, reaching measures, therapist's notes), the notes pages when page 2
    has no room for every note, the trial and run table,
    the latest ``rlfd check`` when there is one, then the figures.
    """
    from rlfd_cli.report.visits_page import notes_pages, visits_page

    check: list[PageMaker] = ([FigurePage(check_page, data.check, data.task,
                                       data.model.schedule.mu if data.model else None, PAGE)]
                              if data.check is not None else [])
    first, leftover = first_page(doc)
    pages: list[plt.Figure | PageMaker] = [*first, FigurePage(visits_page, doc, leftover),
                                           *notes_pages(doc), *run_table_pages(doc), *check,
                                           *figure_pages(doc, data)]
    return (pages, short_origin(doc.get("data_origin")),
            f"session {str(doc['session']['session_id'] or '?')[:8]}")


def report_pages(doc: dict[str, Any], data: ReportData) -> list[plt.Figure]:
    """All pages, in order (each a matplotlib figure), footers included (report_plan):
    every page at once, for a test or a viewer; write_pdf draws one at a time."""
    with plt.rc_context(REPORT_RC):
        plan, origin, where = report_plan(doc, data)
        pages = [page if isinstance(page, plt.Figure) else page() for page in plan]
    add_footers(pages, origin, where)
    return pages


def write_pdf(doc: dict[str, Any], data: ReportData, path: Path, workers: int = 1) -> int:
    """Write the session report PDF atomically, one page in memory at a time (besides page
    1's, drawn first); ``workers`` 2: the pages shared with a second process as they
    are drawn (page_writer.save_pages). Returns the number of pages."""
    title = f"rlfd session report {doc['session']['session_id']}"
    with plt.rc_context(REPORT_RC):
        plan, origin, where = report_plan(doc, data)
        return save_pages(plan, path, {"Title": title, "Creator": doc["generated_by"]},
                          footer=lambda fig, i, n: add_footer(fig, origin, where, i, n),
                          workers=workers)
