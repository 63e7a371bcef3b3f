"""The session report PDF (matplotlib): a first page a therapist reads at a glance, then
figures like the paper's (Figs 7-10). Written atomically (temp file, then rename)."""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.backends.backend_pdf import PdfPages

from rlfd_cli.files.atomic import atomic_path
from rlfd_cli.report.check_figure import check_page
from rlfd_cli.report.figures import (
    MM,
    gap_times,
    mark_gap_times,
    normal_components,
    plot_demonstrations,
    plot_gmr_band,
    plot_paths,
    plot_sigma_and_stiffness,
    thin,
)
from rlfd_cli.workflow.reporting import ReportData

PAGE = (11.69, 8.27)  # A4 landscape, inches
WORST_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red")


def _fmt(value: Any, scale: float = 1.0, digits: int = 1) -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    return f"{value * scale:.{digits}f}"


def _outcome(entry: dict[str, Any]) -> dict[str, Any]:
    return entry.get("outcome") or entry


def run_rows(doc: dict[str, Any]) -> list[list[str]]:
    """One table row per demonstration, unassisted trial and assisted run."""
    rows = []
    groups = (("demonstration", doc["demonstrations"]), ("patient alone", doc["unassisted"]),
              ("assisted", doc["assisted"]), ("worst case", doc["worst_case"]))
    for kind, entries in groups:
        for e in entries:
            o, m = _outcome(e), e["metrics"]
            label = kind
            if e.get("worst_case_force_tn"):
                f_t, f_n = e["worst_case_force_tn"]
                label = f"worst case ({f_t:+.1f}, {f_n:+.1f}) N"
            verdict = "-" if "success" not in o else ("success" if o["success"] else "failed")
            if e.get("mode") == "worst_case":  # judged on collisions, as in the paper
                n = o.get("collisions", 0)
                verdict = "no collision" if n == 0 else f"{n} collision(s)"
            if o.get("stop_reason", "none") not in ("none", None):
                verdict = f"stopped: {o['stop_reason']}"
            rows.append([
                e["name"], label, verdict, _fmt(o.get("collisions"), digits=0),
                _fmt(o.get("final_distance_m"), MM), _fmt(m.get("movement_time_s")),
                _fmt(m.get("rms_deviation_m"), MM), _fmt(m.get("peak_force_n")),
                _fmt(m.get("sparc"), digits=2), _fmt(m.get("mean_k_t_n_per_m"), digits=0),
                _fmt(m.get("mean_k_n_n_per_m"), digits=0)])
    return rows


RUN_COLUMNS = ["Trial / run", "Kind", "Outcome", "Collisions", "Final dist.\nto B [mm]",
               "Movement\ntime [s]", "RMS dev. from\nmean [mm]", "Peak force\n[N]",
               "SPARC\n[-]", "Mean k_t\n[N/m]", "Mean k_n\n[N/m]"]
COMPARISON_ROWS = [
    ("Trials / runs", "n", 1.0, 0), ("Success rate [%]", "success_rate", 100.0, 0),
    ("Mean collisions", "mean_collisions", 1.0, 1),
    ("Mean final distance to B [mm]", "mean_final_distance_m", MM, 1),
    ("Mean RMS deviation from mean [mm]", "rms_deviation_m", MM, 1),
    ("Mean share within 3-sigma band [%]", "share_within_3sigma", 100.0, 0),
    ("Mean peak force [N]", "peak_force_n", 1.0, 1),
    ("Mean SPARC (closer to 0 = smoother)", "sparc", 1.0, 2),
    ("Mean tangential stiffness k_t [N/m]", "mean_k_t_n_per_m", 1.0, 0),
    ("Mean normal stiffness k_n [N/m]", "mean_k_n_n_per_m", 1.0, 0),
]


def _comparison(doc: dict[str, Any]) -> tuple[list[str], list[list[str]]]:
    groups = [("Demonstrations", "demonstrations"), ("Patient alone", "unassisted"),
              ("Assisted", "assisted"), ("Worst case", "worst_case")]
    present = [(title, doc["comparison"][key]) for title, key in groups
               if doc["comparison"][key]]
    rows = []
    for label, key, scale, digits in COMPARISON_ROWS:
        row = [label]
        for _, summary in present:
            value = summary.get(key, summary["metric_means"].get(key))
            row.append(_fmt(value, scale, digits))
        rows.append(row)
    return [title for title, _ in present], rows


ROW_HEIGHT = 0.024  # figure fraction per table row
RUN_ROW_HEIGHT = 0.021  # the per-run table: 15 rows fit on the first page
HEADER_ROWS = 1.6  # the header row is taller (two-line labels)


def _table(fig: plt.Figure, left: float, top: float, width: float, columns: list[str],
           rows: list[list[str]], widths: list[float], font: float = 8.0,
           row_height: float = ROW_HEIGHT) -> float:
    """Draw a table whose top-left corner is at (left, top) in figure fraction; returns its
    bottom. Row heights are fixed, so nothing overlaps whatever the number of rows."""
    height = row_height * (len(rows) + HEADER_ROWS)
    ax = fig.add_axes((left, top - height, width, height))
    ax.axis("off")
    if not rows:
        ax.text(0, 1, "none", va="top", fontsize=font)
        return top - height
    table = ax.table(cellText=rows, colLabels=columns, cellLoc="center", colWidths=widths,
                     bbox=(0, 0, 1, 1))
    table.auto_set_font_size(False)
    table.set_fontsize(font)
    unit = 1.0 / (len(rows) + HEADER_ROWS)
    for (row, _), cell in table.get_celld().items():
        cell.set_edgecolor("0.75")
        cell.set_height(unit * (HEADER_ROWS if row == 0 else 1.0))
        if row == 0:
            cell.set_facecolor("0.9")
            cell.set_text_props(weight="bold")
    return top - height


def _first_page(doc: dict[str, Any]) -> plt.Figure:
    s, p, model = doc["session"], doc["profile"], doc["model"]
    fig = plt.figure(figsize=PAGE)
    fig.text(0.04, 0.95, f"rlfd session report - patient {s['patient_id']}", fontsize=17,
             weight="bold")
    task = doc["task"]
    lines = [
        f"Session {s['session_id']}   file {Path(s['file']).name}",
        f"Created {s['created_utc']}   last changed {s['last_changed_utc']}   "
        f"({s['audit_entries']} audit entries)",
        f"Recorded with rlfd {s['rlfd_version']}; report by {doc['generated_by']} on "
        f"{doc['generated_utc']}",
        f"Profile: f_max {p['f_max']:g} N, k_max {p['k_max']:g} N/m, tau {p['tau']:g} s"
        + (f"   notes: {textwrap.shorten(p['notes'], 60)}" if p.get("notes") else ""),
        f"Task: {task['task_id'] if task else 'none (imported demonstrations)'}   "
        f"Trials: {len(doc['demonstrations'])} demonstrations, {len(doc['unassisted'])} "
        f"patient alone, {len(doc['assisted'])} assisted, {len(doc['worst_case'])} worst case",
    ]
    if model:
        sched = model["schedule"]
        lines.append(
            f"Model {model['fit_id']}: K = {model['K']} Gaussians from "
            f"{len(model['trials'])} demonstrations; stiffness k_t "
            f"{sched['k_t_n_per_m']['min']:.0f}-{sched['k_t_n_per_m']['max']:.0f} N/m, k_n "
            f"{sched['k_n_n_per_m']['min']:.0f}-{sched['k_n_n_per_m']['max']:.0f} N/m")
    else:
        lines.append("No model fitted yet.")
    for i, line in enumerate(lines):
        fig.text(0.04, 0.90 - 0.03 * i, line, fontsize=9.5)
    titles, rows = _comparison(doc)
    if titles:
        fig.text(0.04, 0.70, "Patient alone against assisted (means over trials)",
                 fontsize=11, weight="bold")
        _table(fig, 0.04, 0.69, 0.14 + 0.11 * len(titles), ["Measure", *titles], rows,
               [0.34] + [0.66 / len(titles)] * len(titles))
    return fig


def _run_table_pages(doc: dict[str, Any], first: plt.Figure) -> list[plt.Figure]:
    """The per-run table: as many rows as fit on the first page, the rest on more pages."""
    rows = run_rows(doc)
    widths = [0.08, 0.17, 0.14, 0.07, 0.08, 0.07, 0.09, 0.07, 0.06, 0.07, 0.07]
    top = 0.38 if doc["comparison"]["demonstrations"] or doc["unassisted"] else 0.68
    fits = max(1, int((top - 0.02) / RUN_ROW_HEIGHT - HEADER_ROWS))
    more = len(rows) > fits
    shown = rows[:fits]
    first.text(0.04, top + 0.01, "Trials and runs" + (" (continued on the next pages)"
                                                       if more else ""),
               fontsize=11, weight="bold")
    _table(first, 0.04, top, 0.92, RUN_COLUMNS, shown, widths, font=7.5,
           row_height=RUN_ROW_HEIGHT)
    pages = [first]
    rest = rows[len(shown):]
    per_page = int(0.86 / RUN_ROW_HEIGHT - HEADER_ROWS)
    for start in range(0, len(rest), per_page):
        fig = plt.figure(figsize=PAGE)
        fig.text(0.04, 0.95, "Trials and runs (continued)", fontsize=13, weight="bold")
        _table(fig, 0.04, 0.92, 0.92, RUN_COLUMNS, rest[start:start + per_page], widths,
               font=7.5, row_height=RUN_ROW_HEIGHT)
        pages.append(fig)
    return pages


def _demonstration_page(data: ReportData) -> plt.Figure:
    fig = plt.figure(figsize=PAGE)
    fig.suptitle("Fig. 7 - The task, the patient alone, the demonstrations and the GMM",
                 fontsize=13, weight="bold")
    grid = fig.add_gridspec(2, 2, width_ratios=(1.0, 1.9))
    if data.unassisted:
        plot_paths(fig.add_subplot(grid[0, 0]), [(tr.name, tr.position)
                                                 for tr in data.unassisted],
                   data.task, "(a) Patient alone (aiming at B')")
    plot_paths(fig.add_subplot(grid[1, 0] if data.unassisted else grid[:, 0]),
               [(tr.name, tr.position) for tr in data.demonstrations], data.task,
               "(b) Demonstrations (therapist with patient)")
    plot_demonstrations(fig.add_subplot(grid[:, 1]), data.demonstrations,
                        data.model.gmm if data.model else None, title="(c) GMM",
                        task=data.task)
    fig.subplots_adjust(left=0.06, right=0.98, bottom=0.07, top=0.9, wspace=0.15, hspace=0.3)
    return fig


def _schedule_page(data: ReportData) -> plt.Figure:
    schedule = data.model.schedule
    fig = plt.figure(figsize=PAGE)
    fig.suptitle("Fig. 8 - What was learnt: the mean path, its variability, the stiffness",
                 fontsize=13, weight="bold")
    grid = fig.add_gridspec(2, 2, width_ratios=(1.0, 1.25))
    plot_gmr_band(fig.add_subplot(grid[:, 0]), schedule, data.demonstrations)
    times = gap_times(schedule, data.task) if data.task else {}
    for row, axis in enumerate(("t", "n")):
        ax = fig.add_subplot(grid[row, 1])
        plot_sigma_and_stiffness(ax, schedule, axis)
        mark_gap_times(ax, times)
    fig.subplots_adjust(left=0.06, right=0.93, bottom=0.07, top=0.9, wspace=0.25, hspace=0.35)
    return fig


def _assisted_page(data: ReportData, runs: list) -> plt.Figure:
    schedule = data.model.schedule
    fig = plt.figure(figsize=PAGE)
    fig.suptitle("Fig. 9 - Assisted runs: paths, normal force and normal velocity",
                 fontsize=13, weight="bold")
    grid = fig.add_gridspec(2, 2, width_ratios=(1.0, 1.25))
    labels = [(f"{r.name} ({'success' if r.attrs.get('success') else 'failed'})",
               r.arrays["position"]) for r in runs]
    plot_paths(fig.add_subplot(grid[:, 0]), labels, data.task, "(a) Assisted paths",
               mean=schedule.mu)
    ax_f, ax_v = fig.add_subplot(grid[0, 1]), fig.add_subplot(grid[1, 1])
    for r in runs:
        a = r.arrays
        if a["t"].shape[0] < 2:
            continue
        f_n, v_n = normal_components(a["t"], a["force"], a["position"], schedule)
        t, f_n, v_n = thin(a["t"], f_n, v_n)
        ax_f.plot(t, f_n, lw=0.8, label=r.name)
        ax_v.plot(t, v_n * MM, lw=0.8, label=r.name)
    f_max = schedule.f_max
    for sign in (1, -1):
        ax_f.axhline(sign * f_max, color="tab:red", ls=":", lw=1)
    ax_f.set_ylabel("normal force F_N [N]")
    ax_f.set_title(f"(b) Patient's force along the path's normal (dotted: +-f_max = "
                   f"{f_max:g} N)")
    ax_v.set_ylabel("normal velocity [mm/s]")
    ax_v.set_title("(c) Handle velocity along the path's normal")
    times = gap_times(schedule, data.task) if data.task else {}
    for ax in (ax_f, ax_v):
        ax.set_xlabel("time [s]")
        ax.grid(True, alpha=0.3)
        mark_gap_times(ax, times)
        if len(runs) <= 8:
            ax.legend(fontsize=7, loc="upper left")
    fig.subplots_adjust(left=0.06, right=0.98, bottom=0.07, top=0.9, wspace=0.2, hspace=0.35)
    return fig


def _worst_case_page(data: ReportData, runs: list) -> plt.Figure:
    fig = plt.figure(figsize=PAGE)
    fig.suptitle("Fig. 10 - Worst case: a constant force of f_max in four directions",
                 fontsize=13, weight="bold")
    ax = fig.add_axes((0.06, 0.08, 0.55, 0.82))
    labels = []
    for r in runs:
        f_t, f_n = r.attrs.get("worst_case_force_tn", (np.nan, np.nan))
        verdict = f"{r.attrs.get('collisions', 0)} collision(s)"
        labels.append((f"F_T {f_t:+.2f} N, F_N {f_n:+.2f} N: {verdict}", r.arrays["position"]))
    plot_paths(ax, labels, data.task, "Paths under a constant tangent-normal force",
               mean=data.model.schedule.mu if data.model else None,
               colours=WORST_COLOURS[: len(labels)])
    notes = ("Each run replaces the patient by a constant force of magnitude f_max, the same "
             "in the tangent-normal frame all along (paper, Fig. 10). With k = f_max / "
             "(3 sigma), the deviation stays within the demonstrated 3-sigma band wherever k "
             "is below k_max.")
    for i, line in enumerate(textwrap.wrap(notes, 48)):
        fig.text(0.64, 0.85 - 0.032 * i, line, fontsize=9.5)
    for i, r in enumerate(runs):
        stop = r.attrs.get("stop_reason", "none")
        line = (f"{r.name}: {r.attrs.get('collisions', 0)} collision(s), "
                f"{r.attrs.get('final_distance_m', float('nan')) * MM:.1f} mm from B"
                + ("" if stop == "none" else f", stopped ({stop})"))
        fig.text(0.64, 0.62 - 0.035 * i, line, fontsize=9.5, color=WORST_COLOURS[i % 4])
    return fig


def report_pages(doc: dict[str, Any], data: ReportData) -> list[plt.Figure]:
    """All pages, in order (each a matplotlib figure)."""
    pages = _run_table_pages(doc, _first_page(doc))
    pages.append(_demonstration_page(data))
    if data.model is not None:
        pages.append(_schedule_page(data))
        patient = [r for r in data.runs if r.attrs.get("mode") == "patient"]
        worst = [r for r in data.runs if r.attrs.get("mode") == "worst_case"]
        if patient:
            pages.append(_assisted_page(data, patient))
        for start in range(0, len(worst), 4):
            pages.append(_worst_case_page(data, worst[start:start + 4]))
    if data.check is not None:
        pages.append(check_page(data.check, data.task,
                                data.model.schedule.mu if data.model else None, PAGE))
    return pages


def save_pages(pages: list[plt.Figure], path: Path, metadata: dict[str, str] | None = None,
               ) -> int:
    """Write figures as the pages of one PDF, atomically, and close them; returns the count."""
    try:
        with atomic_path(path) as temp, PdfPages(temp, metadata=metadata) as pdf:
            for page in pages:
                pdf.savefig(page)
    finally:
        for page in pages:
            plt.close(page)
    return len(pages)


def write_pdf(doc: dict[str, Any], data: ReportData, path: Path) -> int:
    """Write the session report PDF atomically; returns the number of pages."""
    title = f"rlfd session report {doc['session']['session_id']}"
    return save_pages(report_pages(doc, data), path,
                      {"Title": title, "Creator": doc["generated_by"]})
