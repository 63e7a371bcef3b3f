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


def test_path_rms_against_a_hand_computed_offset() -> None:
    """A hand 3 mm to the side of a straight mean path, at any pace: 3 mm from the path."""
    from rlfd_cli.workflow.run_rows import path_rms

    mu = np.c_[np.linspace(0.0, 0.2, 201), np.zeros(201)]
    hand = np.c_[0.2 * np.linspace(0.0, 1.0, 500) ** 2, np.full(500, 0.003)]
    assert path_rms(hand, mu) == pytest.approx(0.003, abs=1e-9)
    assert path_rms(hand, None) is None and path_rms(hand[:1], mu) is None


def test_rlfd_history_prints_the_path_distance_and_keeps_the_target_one() -> None:
    from rlfd_cli.workflow.history import format_history

    session = {"file": "/x/s.h5", "created_utc": "2026-12-01T10:00:00Z", "n_assisted": 2,
               "assisted_success_rate": 1.0, "assisted_mean_collisions": 0.0,
               "assisted_rms_deviation_m": 0.0661, "assisted_rms_path_deviation_m": 0.0047,
               "assisted_peak_force_n": 10.1, "assisted_mean_k_n_n_per_m": 1561.0,
               "assistance_level": 1.0, "unassisted_success_rate": 0.0,
               "model_fit_id": "fit_001", "model_adapted": False}
    text = format_history([{"patient_id": "P-1", "sessions": [session]}])
    header, units, row = text.splitlines()[1:4]
    at = header.index("RMS from")
    assert units[at - 1:at + 9].strip() == "path [mm]"
    assert row[at - 1:at + 9].strip() == "4.7" and "66.1" not in row


@pytest.fixture(scope="module")
def on_two_layouts(tmp_path_factory) -> Path:
    """The sample session with one more assisted run on another layout (a stored layout:
    its runs are measured against the layout's model)."""
    import shutil

    from conftest import SAMPLE_SESSION, run_cli

    root = Path(__file__).resolve().parents[1]
    path = Path(shutil.copyfile(SAMPLE_SESSION, tmp_path_factory.mktemp("layouts") / "s.h5"))
    done = run_cli("assist", "--unchecked", path, "--task",
                   root / "sample_data" / "layouts" / "two-gaps-v04.yaml", "--trials", "1",
                   "--seed", "1", "-q")
    assert done.returncode in (0, 9), done.stderr
    return path


def test_the_history_path_distance_is_the_reports(on_two_layouts: Path) -> None:
    """rlfd history, an earlier visit's row and the report's progress read each run's
    distance from the mean path the report measures it against, on either layout."""
    from rlfd_cli.files.session import read_session
    from rlfd_cli.workflow import history, reporting
    from rlfd_cli.workflow.run_rows import RUN_ROW_COLUMNS, run_row

    doc, _ = reporting.session_report(on_two_layouts)
    runs = doc["assisted"]
    assert {r["layout"] for r in runs} == {None, "layout_001"}
    expected = doc["comparison"]["assisted"]["metric_means"]["rms_path_deviation_m"]
    assert expected == pytest.approx(np.mean([r["metrics"]["rms_path_deviation_m"]
                                              for r in runs]))
    with read_session(on_two_layouts) as reader:
        cache: dict = {}
        each = [run_row(reader.run_columns(r["name"], RUN_ROW_COLUMNS), reader, cache)
                for r in runs]
    assert [e["path_rms"] for e in each] == pytest.approx(
        [r["metrics"]["rms_path_deviation_m"] for r in runs], rel=1e-12)
    entry = history.session_entry(on_two_layouts)
    assert entry["assisted_rms_path_deviation_m"] == pytest.approx(expected, rel=1e-12)
    assert entry["assisted_rms_deviation_m"] is not None  # kept, as before
    visit = history.visit_measures(on_two_layouts)
    assert visit["assisted_rms_path_deviation_m"] == pytest.approx(expected, rel=1e-12)


def test_history_measures_each_run_on_its_own_layout(on_two_layouts: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """A visit's reaching measures (the movement end depends on B and its tolerance) are
    taken on the layout each run was made on, as the report takes them: the task passed
    for the run on the stored layout is that layout's, not /task's."""
    from rlfd_cli.files.layout_store import read_layout
    from rlfd_cli.files.session import read_session
    from rlfd_cli.workflow import history

    seen: list[str | None] = []
    real = history.movement_metrics

    def recording(t, position, force, task, *args):
        seen.append(None if task is None else task.task_id)
        return real(t, position, force, task, *args)

    monkeypatch.setattr(history, "movement_metrics", recording)
    visit = history.visit_measures(on_two_layouts)
    with read_session(on_two_layouts) as reader:
        session_task = reader.task().task_id
        runs = [n for n in reader.run_names() if reader.run_attrs(n).get("mode") == "patient"]
        on = [reader.run_attrs(n).get("layout") for n in runs]
        layout_task = read_layout(reader, "layout_001").task.task_id
    assert layout_task != session_task and "layout_001" in on
    expected = [layout_task if where else session_task for where in on]
    assert seen[:len(runs)] == expected
    assert sorted(visit["layouts"]) == sorted({session_task, layout_task})


def test_page_2_defines_the_movement_end_and_what_the_speed_maxima_count() -> None:
    from rlfd_cli.report.visits_page import visits_page

    fig = visits_page({"assisted": [], "unassisted": [], "reaching": {}, "notes": []})
    text = " ".join(t.get_text() for t in fig.texts).replace("\n", " ")
    assert "Movement time: from onset to the movement's end, the hand in B's goal " in text
    assert "tremor-free speed ≤ 5 % of the reach's peak" in text
    assert "sub-movements (and tremor)" not in text and "offset" not in text


def test_docs_name_every_cohort_column_and_history_key_and_the_verdicts_new_fields() -> None:
    text = (Path(__file__).resolve().parents[1] / "docs" / "json-output.md").read_text()
    for column in cohort.COHORT_COLUMNS:
        assert f"`{column}`" in text, column
    for key in ("assisted_rms_deviation_m", "assisted_rms_path_deviation_m", "reference",
                "not_undone_by", "failure_not_undone"):
        assert f"`{key}`" in text or f"`workflow.gate.{key}`" in text, key
