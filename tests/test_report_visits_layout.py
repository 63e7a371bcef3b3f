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
from rlfd_cli.report.reaching_chart import CHART_GID, CHART_MEASURES, tick_digits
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
    """The run-by-run chart's axes (its panels are columns of it)."""
    return [ax for ax in fig.axes if ax.get_gid() == CHART_GID]


def _panel_titles(ax) -> list[str]:
    return [t.get_text() for t in ax.texts if t.get_va() == "bottom"]


def _text_boxes(fig: plt.Figure):
    r = fig.canvas.get_renderer()
    inverse = fig.transFigure.inverted()
    return [(t.get_text(), t.get_window_extent(r).transformed(inverse)) for t in fig.texts
            if t.get_text().strip()]


def test_a_single_visit_gets_the_run_by_run_chart_clear_of_the_text(doc):
    fig = _draw(doc)
    r = fig.canvas.get_renderer()
    inverse = fig.transFigure.inverted()
    assert len(_chart_axes(fig)) == 1
    assert len(_panel_titles(_chart_axes(fig)[0])) == len(CHART_MEASURES)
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


def test_each_panel_plots_its_values_on_its_own_tick_scale(doc):
    """Hand check of the hand-drawn scale: in every panel each dot's height lies between
    the labelled ticks (linear in the value) at its run's value, and each mean bar is at
    the mean of its group's dots."""
    import numpy as np

    from rlfd_cli.report.reaching_chart import GROUPS
    from rlfd_cli.workflow.history import REACHING

    measures = [m for m in REACHING if m[0] in CHART_MEASURES]
    fig = _draw(doc)
    (ax,) = _chart_axes(fig)
    for column in range(len(CHART_MEASURES)):
        labels = [t for t in ax.texts if t.get_ha() == "right"
                  and column < t.get_position()[0] + 0.2 < column + 1]
        ys = [t.get_position()[1] for t in labels]
        values = [float(t.get_text()) for t in labels]
        assert len(values) >= 2 and np.all(np.diff(values) > 0) and np.all(np.diff(ys) > 0)
        slope = (ys[-1] - ys[0]) / (values[-1] - values[0])  # figure height per unit
        assert np.allclose(np.diff(ys), slope * np.diff(values), rtol=1e-9)
        inside = [line for line in ax.lines if line.get_linestyle() == "None"
                  and column < float(np.mean(line.get_xdata())) < column + 1]
        bars = [line for line in ax.lines if len(line.get_xdata()) == 2 and line.get_lw() > 1.5
                and column < float(np.mean(line.get_xdata())) < column + 1]
        assert inside and len(bars) == len(inside)
        key, _, scale, _, _ = measures[column]
        for (group, *_), dots, bar in zip(GROUPS, inside, bars, strict=True):
            assert np.isclose(float(np.mean(dots.get_ydata())), bar.get_ydata()[0])
            # each dot's height, read back through the labelled ticks, is its run's value
            read = values[0] + (np.asarray(dots.get_ydata()) - ys[0]) / slope
            expected = np.array([e["metrics"][key] for e in doc[group]
                                 if e["metrics"].get(key) is not None]) * scale
            assert np.allclose(read, expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max())
    plt.close(fig)


def test_tick_labels_write_every_tick_exactly():
    assert tick_digits([8.0, 8.25, 8.5]) == 2
    assert tick_digits([90.0, 105.0, 120.0]) == 0
    assert tick_digits([-3.6, -3.2, -2.8]) == 1
