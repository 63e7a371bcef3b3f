"""The report at clinic scale (issue 22 item 8): Fig. 9 draws a bounded number of runs
whatever the session holds, spread over the runs by RMS deviation, the median always among
them; tables are drawn as plain text (their cells read back from the PDF)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rlfd_cli.report.figure_pages import MAX_DRAWN_RUNS, runs_to_draw
from rlfd_cli.report.figures import median_index
from rlfd_cli.report.tables import draw_table


@given(st.lists(st.one_of(st.none(), st.floats(0.0, 0.1)), min_size=0, max_size=300),
       st.integers(3, 60))
def test_runs_to_draw_is_bounded_spread_and_holds_the_median(rms, cap):
    picked = runs_to_draw(rms, cap)
    assert picked == sorted(set(picked)) and all(0 <= i < len(rms) for i in picked)
    if len(rms) <= cap:
        assert picked == list(range(len(rms)))
        return
    assert len(picked) <= cap
    median = median_index(rms)
    if median is not None:
        finite = [i for i, v in enumerate(rms) if v is not None]
        assert median in picked
        assert min(rms[i] for i in finite) == min(rms[i] for i in picked if rms[i] is not None)
    # the most deviating run (or a run without an RMS, sorted last) is drawn
    last = max(range(len(rms)), key=lambda i: (rms[i] is None, rms[i] or 0.0))
    assert rms[last] == rms[max(picked, key=lambda i: (rms[i] is None, rms[i] or 0.0))]


def test_a_thousand_runs_draw_at_most_the_cap():
    rms = list(np.random.default_rng(0).uniform(0.001, 0.03, 1000))
    picked = runs_to_draw(rms)
    assert len(picked) <= MAX_DRAWN_RUNS
    ranks = np.argsort(np.argsort(rms))[picked]  # spread over the order of RMS
    assert ranks.min() == 0 and ranks.max() == 999
    assert np.diff(np.sort(ranks)).max() <= 2 * 1000 / (MAX_DRAWN_RUNS - 1)


def test_the_table_draws_every_cell_as_text_at_its_column(tmp_path):
    from pdf_tools import pdf_text

    fig = plt.figure(figsize=(8, 4))
    rows = [["demo_001", "yes", "1.5"], ["run_002", "no", "-"]]
    bottom = draw_table(fig, 0.05, 0.9, 0.9, ["Trial", "Reached B", "Final [mm]"], rows,
                        [1, 1, 2])
    assert bottom == pytest.approx(0.9 - 0.024 * (2 + 1.6))
    texts = {t.get_text(): t for ax in fig.axes for t in ax.texts}
    assert set(texts) == {"Trial", "Reached B", "Final [mm]", *(c for row in rows for c in row)}
    # column centres at the share of the widths: 1/8, 3/8, 3/4 of the table
    for name, x in (("Trial", 0.125), ("yes", 0.375), ("1.5", 0.75)):
        assert texts[name].get_position()[0] == pytest.approx(x)
    path = tmp_path / "t.pdf"
    fig.savefig(path)
    plt.close(fig)
    text = pdf_text(path)
    assert "demo_001" in text and "Final [mm]" in text
