"""Page 2's layout on a single visit without history (the bundled sample alone): the page is
used, not one short block over an empty half. The run-by-run chart of the reaching measures
fills the room under the table, clear of every text of the page and above the footer; the
right column says where the trend will be; page 1's "What the measures mean", when handed
over, is drawn there too, clear of every other text."""

from __future__ import annotations

import shutil
from pathlib import Path

import matplotlib.pyplot as plt
import pytest

from rlfd_cli.report import pdf
from rlfd_cli.report.placement import boxes_overlap
from rlfd_cli.report.reaching_chart import CHART_MEASURES
from rlfd_cli.report.verdict import measure_notes
from rlfd_cli.report.visits_page import visits_page
from rlfd_cli.workflow.reporting import session_report

ROOT = Path(__file__).resolve().parents[1]
FOOTER_TOP = 0.035  # figure fraction: report.pdf.add_footer's rule is at 0.03


@pytest.fixture(scope="module")
def doc(tmp_path_factory) -> dict:
    folder = tmp_path_factory.mktemp("alone")  # no other session beside it: no history
    session = folder / "session.h5"
    shutil.copyfile(ROOT / "sample_data" / "session.h5", session)
    doc, _ = session_report(session)
    assert len((doc.get("progress") or {}).get("trend") or []) < 2
    return doc


def _draw(doc: dict, measures=()) -> plt.Figure:
    with plt.rc_context(pdf.REPORT_RC):
        fig = visits_page(doc, measures)
        fig.canvas.draw()
    return fig


def _chart_axes(fig: plt.Figure) -> list:
    """The panels of the run-by-run chart (the table is an axes of its own, untitled)."""
    return [ax for ax in fig.axes if ax.get_title()]


def _text_boxes(fig: plt.Figure):
    r = fig.canvas.get_renderer()
    inverse = fig.transFigure.inverted()
    return [(t.get_text(), t.get_window_extent(r).transformed(inverse)) for t in fig.texts
            if t.get_text().strip()]


def test_a_single_visit_gets_the_run_by_run_chart_clear_of_the_text(doc):
    fig = _draw(doc)
    r = fig.canvas.get_renderer()
    inverse = fig.transFigure.inverted()
    assert len(_chart_axes(fig)) == len(CHART_MEASURES)
    texts = _text_boxes(fig)
    lowest_text = min(box.y0 for text, box in texts if not text.startswith("The same"))
    for ax in _chart_axes(fig):
        box = ax.get_tightbbox(r).transformed(inverse)
        assert box.y0 >= FOOTER_TOP and box.x1 <= 1.0
        for text, other in texts:
            assert not boxes_overlap(box, other), text
    chart_bottom = min(ax.get_position().y0 for ax in _chart_axes(fig))
    assert chart_bottom < lowest_text  # the chart uses the page below the text
    assert chart_bottom < 0.4  # the lower half is no longer empty
    assert any(t.startswith("Trend over the visits") for t, _ in texts)
    plt.close(fig)


def test_page_1s_measure_notes_on_page_2_overlap_no_other_text_or_chart(doc):
    notes = measure_notes(doc)
    fig = _draw(doc, notes)
    texts = _text_boxes(fig)
    assert any(t.startswith("What the measures mean") for t, _ in texts)
    for i, (a, box_a) in enumerate(texts):
        assert box_a.y0 >= FOOTER_TOP, a
        for b, box_b in texts[i + 1:]:
            assert not boxes_overlap(box_a, box_b), (a, b)
    r = fig.canvas.get_renderer()
    inverse = fig.transFigure.inverted()
    for ax in _chart_axes(fig):
        box = ax.get_tightbbox(r).transformed(inverse)
        for text, other in texts:
            assert not boxes_overlap(box, other), text
    plt.close(fig)
