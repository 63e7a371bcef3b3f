"""Reports for many sessions at once: one report per session plus a cohort summary.

Sessions are reported in worker processes (both cores); a session that cannot be read is
listed with its error and does not stop the batch. Every output file is written to a
temporary name and renamed, so an interrupted batch leaves no half-written file.
"""

from __future__ import annotations

import contextlib
import csv
import errno
import gc
import importlib
import io
import sys
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from rlfd_cli.console import shell_word, to_json
from rlfd_cli.errors import RlfdError, StorageError, find_cause
from rlfd_cli.files.atomic import write_atomic

COHORT_COLUMNS = [
    "session_file", "status", "error", "report_pdf", "report_json", "pages", "session_id",
    "patient_id", "created_utc", "last_changed_utc", "n_demonstrations", "n_unassisted",
    "n_assisted", "n_worst_case", "K", "data_origin", "unassisted_success_rate",
    "assisted_success_rate", "assisted_goal_reached_rate", "assisted_collision_free_rate",
    "assisted_total_collisions", "assisted_protective_stops",
    "assisted_mean_collisions", "worst_case_collisions", "unassisted_mean_final_distance_mm",
    "assisted_mean_final_distance_mm", "assisted_mean_rms_deviation_mm",
    "assisted_mean_rms_path_deviation_mm", "assisted_mean_peak_force_n", "assisted_mean_sparc",
    "assisted_mean_k_t_n_per_m", "assisted_mean_k_n_n_per_m", "continued_from_session_id",
    "safety_check",
]
#: The reaching measures' means per session (workflow.history.REACHING, SI units).
REACHING_GROUPS = ("assisted", "unassisted")


def expand_inputs(inputs: Iterable[Path]) -> list[Path]:
    """Session files as given; a folder stands for the ``*.h5`` files in it (sorted)."""
    out: list[Path] = []
    for path in inputs:
        if path.is_dir():
            out.extend(sorted(p for p in path.glob("*.h5") if p.is_file()))
        else:
            out.append(path)
    return out


#: Output names the batch itself uses; a session called so is reported as "<name>-2".
RESERVED_STEMS = frozenset({"cohort"})


def output_stems(paths: list[Path]) -> list[str]:
    """A distinct output name per session: its file stem, or stem-2, stem-3, ... when the
    name is taken (by an earlier session, or reserved for the cohort files)."""
    used = set(RESERVED_STEMS)
    stems = []
    for path in paths:
        base = path.stem or "session"
        stem, n = base, 1
        while stem in used:
            n += 1
            stem = f"{base}-{n}"
        used.add(stem)
        stems.append(stem)
    return stems


def _mm(value: Any) -> Any:
    return None if value is None else value * 1000.0


def _origin_word(origin: dict[str, Any] | None) -> str | None:
    if not origin:
        return None
    if origin["simulated"]:
        return "simulated"
    if origin["simulated_trials"] or origin["simulated_runs"]:
        return "mixed"
    return "measured"


def display_names(paths: list[Path]) -> list[str]:
    """The shortest trailing part of each path that tells it apart from the others:
    ``a/session.h5`` and ``b/session.h5`` rather than two ``session.h5``."""
    parts = [Path(p).parts for p in paths]
    names = []
    for i, own in enumerate(parts):
        depth = 1
        while depth < len(own) and any(j != i and other[-depth:] == own[-depth:]
                                       for j, other in enumerate(parts)):
            depth += 1
        names.append(str(Path(*own[-depth:])) if own else str(paths[i]))
    return names


def cohort_row(path: Path, doc: dict[str, Any] | None, error: str | None = None,
               outputs: dict[str, Any] | None = None) -> dict[str, Any]:
    """One cohort row (COHORT_COLUMNS) from a session's report document."""
    row: dict[str, Any] = dict.fromkeys(cohort_columns())
    row.update({"session_file": str(path), "status": "error" if error else "ok",
                "error": error, **(outputs or {})})
    if doc is None:
        return row
    s, c = doc["session"], doc["comparison"]
    assisted, alone, worst = c["assisted"] or {}, c["unassisted"] or {}, c["worst_case"] or {}
    means = assisted.get("metric_means", {})
    row.update({
        "session_id": s["session_id"], "patient_id": s["patient_id"],
        "created_utc": s["created_utc"], "last_changed_utc": s["last_changed_utc"],
        "n_demonstrations": len(doc["demonstrations"]), "n_unassisted": len(doc["unassisted"]),
        "n_assisted": len(doc["assisted"]), "n_worst_case": len(doc["worst_case"]),
        "K": doc["model"]["K"] if doc["model"] else None,
        "data_origin": _origin_word(doc.get("data_origin")),
        "unassisted_success_rate": alone.get("success_rate"),
        "assisted_success_rate": assisted.get("success_rate"),
        "assisted_goal_reached_rate": assisted.get("goal_reached_rate"),
        "assisted_collision_free_rate": assisted.get("collision_free_rate"),
        "assisted_total_collisions": assisted.get("total_collisions"),
        "assisted_protective_stops": assisted.get("protective_stops"),
        "assisted_mean_collisions": assisted.get("mean_collisions"),
        "worst_case_collisions": (sum(int(r.get("collisions", 0)) for r in doc["worst_case"])
                                  if worst else None),
        "unassisted_mean_final_distance_mm": _mm(alone.get("mean_final_distance_m")),
        "assisted_mean_final_distance_mm": _mm(assisted.get("mean_final_distance_m")),
        "assisted_mean_rms_deviation_mm": _mm(means.get("rms_deviation_m")),  # mu(t): timing
        "assisted_mean_rms_path_deviation_mm": _mm(means.get("rms_path_deviation_m")),
        "assisted_mean_peak_force_n": means.get("peak_force_n"),
        "assisted_mean_sparc": means.get("sparc"),
        "assisted_mean_k_t_n_per_m": means.get("mean_k_t_n_per_m"),
        "assisted_mean_k_n_n_per_m": means.get("mean_k_n_n_per_m"),
        "continued_from_session_id": s.get("continued_from_session_id"),
        "safety_check": (doc.get("safety_check") or {}).get("status"),
    })
    for group in REACHING_GROUPS:
        for key, cell in ((doc.get("reaching") or {}).get(group) or {}).items():
            row[f"{group}_mean_{key}"] = cell.get("mean")
    return row


def report_one(path: Path, out_dir: Path, stem: str, json_only: bool,
               history: Path | None = None, with_progress: bool = False,
               page_workers: int = 1) -> dict[str, Any]:
    """Report one session. A session that cannot be read gives an error row (the batch goes
    on); an output that cannot be written raises StorageError (the batch stops: exit 5),
    after removing what was written for this session. ``page_workers`` 2: its PDF's pages are
    shared with a second process as they are drawn (a single report; a batch runs reports
    side by side instead)."""
    from rlfd_cli.workflow.reporting import session_report

    try:
        doc, data = session_report(path, history, with_progress=with_progress)
    except RlfdError as exc:
        return cohort_row(path, None, error=str(exc))
    except Exception as exc:  # a bug: one clean line, not the raw exception
        _stopped_by_a_signal(exc)
        return cohort_row(path, None, error=unexpected(path, "reading it", exc))
    json_path, pdf_path = out_dir / f"{stem}.json", out_dir / f"{stem}.pdf"
    outputs: dict[str, Any] = {"report_json": str(json_path)}
    written: list[Path] = []
    handling = sys.exception()  # a caller's exception is not this write's failure
    try:
        if not json_only:
            from rlfd_cli.report.pdf import write_pdf

            outputs["pages"] = write_pdf(doc, data, pdf_path, workers=page_workers)
            outputs["report_pdf"] = str(pdf_path)
            written.append(pdf_path)
        write_atomic(json_path, (to_json(doc) + "\n").encode("utf-8"))
    except BaseException as exc:
        for done in written:
            with contextlib.suppress(OSError):
                done.unlink()
        failed_write = write_failure(exc, handling)
        if failed_write is not None:  # only a real write failure stops the batch (exit 5)
            full = failed_write.errno in (errno.ENOSPC, errno.EFBIG, errno.EDQUOT)
            raise StorageError(f"cannot write the report: {failed_write.strerror or failed_write}"
                               + (" (disk full or file size limit?)" if full else ""),
                               path=json_path if json_only else pdf_path) from None
        if isinstance(exc, RlfdError) or not isinstance(exc, Exception):
            raise
        _stopped_by_a_signal(exc)
        return cohort_row(path, None, error=unexpected(path, "drawing its report", exc))
    return cohort_row(path, doc, outputs=outputs)


def _stopped_by_a_signal(exc: Exception) -> None:
    """Raise the stop (KeyboardInterrupt) when ``exc`` is how a Ctrl-C, SIGTERM or SIGHUP
    surfaced inside a library (e.g. matplotlib's PDF writer left half a page: "No offset
    for object"), so the command stops as for the signal instead of reporting a bug."""
    from rlfd_cli import interrupts

    if interrupts.caused_by_ctrl_c(exc) or interrupts.pressed:
        raise KeyboardInterrupt from exc


def write_failure(exc: BaseException, before: BaseException | None = None) -> OSError | None:
    """The OSError behind ``exc`` (itself, or what it was raised while handling: a PDF
    writer's compressor fails after the disk refused a write), or None; ``before``: what was
    being handled when the write began, where the search stops."""
    found = find_cause(exc, OSError, before=before)
    return found if isinstance(found, OSError) else None


def unexpected(path: Path, doing: str, exc: BaseException) -> str:
    """The error-row text for an exception rlfd did not expect (a bug), on one line."""
    detail = (str(exc).splitlines() or [""])[0].strip("'\" ")[:120]
    return (f"internal error while {doing} ({detail or 'no detail'}): a bug in rlfd; run "
            f"'rlfd --debug report {shell_word(path)}' and report it")


def run_batch(paths: list[Path], out_dir: Path, *, json_only: bool, workers: int = 2,
              progress: Callable[[Iterable[Any], int], Iterable[Any]] = lambda x, n: x,
              history: Path | None = None, with_progress: bool = False,
              ) -> list[dict[str, Any]]:
    """Report every session (in parallel when there are several); rows in input order.
    ``with_progress``: compare each with the patient's earlier visits (in ``history``, or
    beside each file when it is None)."""
    stems = output_stems(paths)
    # imported once here, before any workers are forked, not once in each of them (about
    # 1 s of CPU a worker; the cohort PDF needs them here anyway)
    import_report_modules(json_only)
    from rlfd_cli.workflow.history import read_each_once

    with read_each_once():  # each earlier visit read once per process, not once per report
        return _run_batch(paths, stems, out_dir, json_only, workers, progress, history,
                          with_progress)


def _run_batch(paths: list[Path], stems: list[str], out_dir: Path, json_only: bool,
               workers: int, progress: Callable[[Iterable[Any], int], Iterable[Any]],
               history: Path | None, with_progress: bool) -> list[dict[str, Any]]:
    if len(paths) <= 1 or workers <= 1:
        made = []
        for p, s in progress(list(zip(paths, stems, strict=True)), len(paths)):
            made.append(report_one(p, out_dir, s, json_only, history, with_progress,
                                   page_workers=workers))
            _kept(made[-1])
        return made
    from rlfd_cli.files.atomic import remove_stale_temps
    from rlfd_cli.workflow.batch_pool import WorkerDied, run_jobs

    # Workers ignore Ctrl-C (the ones in flight finish: only whole reports are left); a
    # worker that dies fails its own session only; workers end when this process does.
    # Largest sessions first (their report takes longest): the workers take the next job
    # as each finishes, so the batch does not end with one worker on a big session while
    # the other idles. Rows go back to input order.
    order = largest_first(paths)
    jobs = [(paths[i], out_dir, stems[i], json_only, history, with_progress) for i in order]
    done = run_jobs(report_one, jobs, workers, progress=progress,
                    on_result=lambda _, row: _kept(row))
    rows: list[Any] = [None] * len(paths)
    for i, row in zip(order, done, strict=True):
        rows[i] = row
    for i, row in enumerate(rows):
        if isinstance(row, WorkerDied):
            for ext in (".pdf", ".json"):
                remove_stale_temps(out_dir / f"{stems[i]}{ext}")
            rows[i] = cohort_row(paths[i], None, error=row.describe())
    return rows


def _kept(row: Any) -> None:
    """Note a finished session report where a stop's message names what was kept."""
    from rlfd_cli import interrupts

    if isinstance(row, dict) and row.get("status") == "ok":
        interrupts.committed(f"report {row.get('report_pdf') or row['report_json']}")


def import_report_modules(json_only: bool) -> None:
    """Import the reporting code (and the PDF's, unless ``json_only``) with the garbage
    collector off: importing numpy, h5py and matplotlib makes some 10^5 long-lived objects
    and no garbage to speak of, and the automatic collections that traversed them again and
    again were about 0.15 s of the imports' 1 s of CPU. The collector is restored after."""
    modules = ("rlfd_cli.workflow.reporting",) + (() if json_only else ("rlfd_cli.report.pdf",))
    if all(module in sys.modules for module in modules):
        return
    collecting = gc.isenabled()
    gc.disable()
    try:
        for module in modules:
            importlib.import_module(module)
    finally:
        if collecting:
            gc.enable()


def largest_first(paths: list[Path]) -> list[int]:
    """Indices of ``paths`` by file size, largest first (ties in input order; a file that
    cannot be measured counts as empty and fails in its own job)."""
    def size(i: int) -> int:
        try:
            return paths[i].stat().st_size
        except OSError:
            return 0

    return sorted(range(len(paths)), key=lambda i: -size(i))


def cohort_columns() -> list[str]:
    """COHORT_COLUMNS, then the mean of each reaching measure per group."""
    from rlfd_cli.workflow.history import REACHING

    return COHORT_COLUMNS + [f"{group}_mean_{key}" for group in REACHING_GROUPS
                             for key, *_ in REACHING]


def cohort_csv(rows: list[dict[str, Any]]) -> bytes:
    """The cohort summary as CSV bytes: one row per session, columns COHORT_COLUMNS."""
    buffer = io.StringIO()
    columns = cohort_columns()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: "" if row.get(k) is None else row[k] for k in columns})
    return buffer.getvalue().encode("utf-8")


def write_cohort_pdf(rows: list[dict[str, Any]], path: Path) -> int:
    """The cohort summary: a chart of each patient's sessions over time (assisted success
    and collisions), the table, one row per session (more pages when needed; its deviation
    is the assisted runs' RMS distance from the mean path, the clock-time one stays in the
    CSV), then a progress page per patient with two or more sessions (assistance level,
    success alone, distance from the mean path)."""
    import matplotlib.pyplot as plt

    from rlfd_cli.report.cohort_chart import cohort_chart_page, cohort_heading, patient_keys
    from rlfd_cli.report.figure_pages import PAGE
    from rlfd_cli.report.page_writer import save_pages
    from rlfd_cli.report.pdf import add_footers
    from rlfd_cli.report.progress_figure import progress_figures
    from rlfd_cli.report.tables import ROW_HEIGHT, draw_table
    from rlfd_cli.report.verdict import local_time

    columns = ["Session", "Patient", "Created\n(local time)", "Status", "Data",
               "Safety\ncheck", "Alone:\nsuccess [%]",
               "Assisted:\nreached B [%]", "Assisted: no\ncollision [%]",
               "Assisted:\ncollisions", "Worst case:\ncollisions", "Assisted: dist.\nto B [mm]",
               "Assisted: RMS\nfrom path [mm]"]

    def pct(v: Any) -> str:
        return "-" if v is None else f"{100 * v:.0f}"

    def num(v: Any, digits: int = 1) -> str:
        return "-" if v is None else f"{v:.{digits}f}"

    names = display_names([Path(r["session_file"]) for r in rows])
    check_word = {"passed": "passed", "failed": "FAILED", "not_checked": "not run"}
    table = [[name, key, local_time(r["created_utc"], seconds=False)
              if r["created_utc"] else "-",
              "ok" if r["status"] == "ok" else "ERROR", r.get("data_origin") or "-",
              check_word.get(r.get("safety_check") or "", "-"),
              pct(r["unassisted_success_rate"]), pct(r.get("assisted_goal_reached_rate")),
              pct(r.get("assisted_collision_free_rate")),
              num(r.get("assisted_total_collisions"), 0), num(r["worst_case_collisions"], 0),
              num(r["assisted_mean_final_distance_mm"]),
              num(r.get("assisted_mean_rms_path_deviation_mm"))]
             for name, r, key in zip(names, rows, patient_keys(rows), strict=True)]
    failed = [(n, r) for n, r in zip(names, rows, strict=True) if r["status"] != "ok"]
    heading = cohort_heading(rows, len(failed))
    figures = [cohort_chart_page(rows, names, heading)]
    per_page = int(0.80 / ROW_HEIGHT - 2)
    widths = [0.15, 0.08, 0.12, 0.04, 0.06, 0.06, 0.06, 0.07, 0.08, 0.07, 0.07, 0.07, 0.07]
    for start in range(0, max(len(table), 1), per_page):
        fig = plt.figure(figsize=PAGE)
        fig.text(0.04, 0.95, f"Sessions: {heading}", fontsize=13, weight="bold")
        bottom = draw_table(fig, 0.04, 0.91, 0.92, columns, table[start:start + per_page],
                            widths, font=7.0)
        if start + per_page >= len(table):
            for i, (name, r) in enumerate(failed[:8]):
                fig.text(0.04, bottom - 0.04 - 0.03 * i, f"{name}: {r['error'][:150]}",
                         fontsize=8, color="tab:red")
        figures.append(fig)
    figures += progress_figures(rows)  # per patient with 2+ sessions: progress over time
    origins = {r.get("data_origin") for r in rows if r.get("data_origin")}
    origin = ("SIMULATED DATA: no person was measured" if origins == {"simulated"}
              else "Includes SIMULATED data" if origins & {"simulated", "mixed"}
              else "Measured data" if origins else "")
    add_footers(figures, origin, "cohort")
    save_pages(figures, path)
    return len(figures)
