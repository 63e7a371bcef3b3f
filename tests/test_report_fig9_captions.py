"""Fig. 9's captions: with the median run's caption (7 runs or more) and the notes under
(b)-(c) (the F_N and v_N oscillation), no text of the page overlaps another or the footer.
Seen on a session of 200 runs: the median's caption ran across the page into the notes."""

from __future__ import annotations

import itertools
import re
from pathlib import Path

import matplotlib.pyplot as plt

from rlfd_cli.report import pdf
from rlfd_cli.report.figure_pages import FOOTER_TOP, assisted_page
from rlfd_cli.report.placement import boxes_overlap
from rlfd_cli.workflow.reporting import session_report

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data" / "session.h5"


#: The notes of a 200-run session's Fig. 9 (oscillation_notes there): the longest seen.
LONG_NOTES = [
    "F_N is at ±f_max 38% of the time: the patient pushes as hard as they can (their force "
    "is limited to f_max) and the robot holds the handle near the mean path meanwhile, see "
    "(a).",
    "v_N oscillates at about 4.1 Hz, within the simulated patient's tremor band (4-6 Hz): "
    "the handle follows the patient's tremor. The robot's impedance has a damping ratio of at "
    "least 0.97 (c = tau k, robot mass 1.5 kg), below 1 where k is lowest: there the "
    "impedance alone is underdamped and can overshoot.",
]


def test_fig9_texts_never_overlap_with_the_median_caption(monkeypatch) -> None:
    from rlfd_cli.report import figure_pages

    monkeypatch.setattr(figure_pages, "oscillation_notes", lambda *_: list(LONG_NOTES))
    doc, data = session_report(SAMPLE, history=None)
    runs = [r for r in data.runs if r.attrs.get("mode") == "patient"]
    assert runs
    many = runs * (-(-42 // len(runs)))  # over MAX_DRAWN_RUNS: "Drawn: 40 of 42 runs, ..."
    entries = {e["name"]: e for e in doc["assisted"]}
    rms = {r.name: entries[r.name]["metrics"]["rms_path_deviation_m"] for r in runs}
    with plt.rc_context(pdf.REPORT_RC):
        fig = assisted_page(data, many, rms)
    try:
        pdf.add_footer(fig, "SIMULATED DATA", "session x", 1, 1)
        fig.canvas.draw()
        r = fig.canvas.get_renderer()
        to_fig = fig.transFigure.inverted()
        boxes = [(t.get_text(), t.get_window_extent(r).transformed(to_fig))
                 for t in fig.texts if t.get_text().strip()]
        said = " ".join(text for text, _ in boxes)
        assert "Median run:" in said and re.search(rf"Drawn: \d+ of {len(many)} runs", said)
        footer = [box for text, box in boxes if box.y1 < FOOTER_TOP]
        assert len(footer) == 3  # origin, disclaimer, page number
        for text, box in boxes:
            if box.y1 >= FOOTER_TOP:
                assert box.y0 >= 0.03, f"{text!r} reaches the footer line"
        for (a, box_a), (b, box_b) in itertools.combinations(boxes, 2):
            assert not boxes_overlap(box_a, box_b), (a, b)
    finally:
        plt.close(fig)
