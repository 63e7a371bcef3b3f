"""The distance from the mean path (``rms_path_deviation_m``) carried beyond the session
report's table: the cohort row, CSV and PDF, the per-patient progress trend, Fig. 9's choice
of runs and its label, ``rlfd history``. Each number against a hand-computed case: runs whose
path distance and clock-time distance disagree on which run is far (as a run at another pace
under the progress reference does), so the wrong key is seen."""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rlfd_cli.files.records import RunRecord
from rlfd_cli.report import cohort
from rlfd_cli.report.progress_figure import progress_figures
from rlfd_cli.workflow.reporting import _group_summary


def _run(name: str, path_mm: float, clock_mm: float) -> dict[str, Any]:
    return {"name": name, "mode": "patient", "success": True, "collisions": 0,
            "goal_reached": True, "final_distance_m": 0.002, "condition": "A",
            "metrics": {"rms_path_deviation_m": path_mm / 1000,
                        "rms_deviation_m": clock_mm / 1000}}


def _doc(runs: list[dict[str, Any]], created: str = "2026-12-01T10:00:00Z") -> dict[str, Any]:
    """The keys of a report document cohort_row reads, with ``runs`` as assisted runs."""
    return {"session": {"session_id": f"s-{created}", "patient_id": "P-0042",
                        "created_utc": created, "last_changed_utc": created,
                        "continued_from_session_id": None},
            "demonstrations": [], "unassisted": [], "assisted": runs, "worst_case": [],
            "model": {"K": 6}, "data_origin": None, "safety_check": {"status": "passed"},
            "reaching": {}, "comparison": {"assisted": _group_summary(runs),
                                           "unassisted": None, "worst_case": None}}


#: Three runs: path distances 4, 5 and 9 mm (mean 6), clock-time distances 70, 20 and
#: 60 mm (mean 50): the run nearest the path is far from mu(t) and the reverse.
RUNS = [_run("run_001", 4.0, 70.0), _run("run_002", 5.0, 20.0), _run("run_003", 9.0, 60.0)]


def test_the_cohort_row_holds_the_mean_path_distance_in_mm_and_keeps_the_clock_one() -> None:
    row = cohort.cohort_row(Path("a.h5"), _doc(RUNS))
    assert row["assisted_mean_rms_path_deviation_mm"] == pytest.approx((4 + 5 + 9) / 3)
    assert row["assisted_mean_rms_deviation_mm"] == pytest.approx((70 + 20 + 60) / 3)
    columns = cohort.cohort_columns()
    at = columns.index("assisted_mean_rms_deviation_mm")
    assert columns[at + 1] == "assisted_mean_rms_path_deviation_mm"  # beside the clock one
    rows = list(csv.DictReader(io.StringIO(cohort.cohort_csv([row]).decode())))
    assert float(rows[0]["assisted_mean_rms_path_deviation_mm"]) == pytest.approx(6.0)
    assert float(rows[0]["assisted_mean_rms_deviation_mm"]) == pytest.approx(50.0)
    assert cohort.cohort_row(Path("b.h5"), None, error="x")[
        "assisted_mean_rms_path_deviation_mm"] is None


def test_the_cohort_pdf_table_and_trend_show_the_path_distance(tmp_path: Path) -> None:
    from pypdf import PdfReader

    rows = [cohort.cohort_row(Path("a.h5"), _doc(RUNS, "2026-12-01T10:00:00Z")),
            cohort.cohort_row(Path("b.h5"), _doc(RUNS[:2], "2026-12-08T10:00:00Z"))]
    (figure,) = progress_figures(rows)
    deviation = figure.axes[1]
    np.testing.assert_allclose(deviation.lines[0].get_ydata(), [6.0, 4.5])  # not 50, 45
    assert "mean path" in deviation.get_ylabel()
    cohort.write_cohort_pdf(rows, tmp_path / "cohort.pdf")
    text = "\n".join(p.extract_text() for p in PdfReader(tmp_path / "cohort.pdf").pages)
    assert "from path [mm]" in text
    assert "6.0" in text and "4.5" in text
    assert "50.0" not in text and "45.0" not in text


def test_fig9_draws_the_runs_picked_by_their_distance_from_the_path(monkeypatch) -> None:
    """With one run drawn (the median), _draw_chosen reads the series of the run with the
    median path distance (run_002, 5 mm), not the median clock-time one (run_003, 60 mm),
    and figure_pages hands Fig. 9 the same distances."""
    from rlfd_cli.report import pdf
    from rlfd_cli.workflow import drawn, reporting

    monkeypatch.setattr(drawn, "MAX_DRAWN_RUNS", 1)
    runs = [RunRecord(e["name"], {"collision_points": np.empty((0, 2))},
                      {"mode": "patient"}) for e in RUNS]

    class Reader:
        def run_columns(self, name: str, columns: tuple[str, ...]) -> RunRecord:
            return RunRecord(name, {k: np.zeros((3, 2)) if k != "t" else np.arange(3.0)
                                    for k in columns}, {"mode": "patient"})

    data = reporting.ReportData([], [], runs, None)
    reporting._draw_chosen(Reader(), data, RUNS)  # type: ignore[arg-type]
    assert [r.name for r in data.runs if "position" in r.arrays] == ["run_002"]
    model = type("M", (), {"schedule": None})()
    data = reporting.ReportData([], [], runs, model)  # type: ignore[arg-type]
    doc = {"assisted": RUNS, "worst_case": [], "conditions": [{"id": "A", "label": "x"}]}
    monkeypatch.setattr(pdf, "distinguishing_labels", lambda c: {"A": "x"})
    fig9 = [p for p in pdf.figure_pages(doc, data)[1:] if p.args[0] is pdf.assisted_page]
    (page,) = fig9
    assert page.args[1][2] == {"run_001": 0.004, "run_002": 0.005, "run_003": 0.009}
