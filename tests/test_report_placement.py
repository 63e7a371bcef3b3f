"""Where the report's figures put their labels and legends, measured on the figures the
report code builds (display coordinates, after drawing): gap labels clear of every wall and
beside their own gap, no two labels on one spot, legends inside the page and clear of every
caption and of the footer, every wall inside the panels of the plane, corner labels clear of
the curves and of each other, cohort labels of sessions minutes apart apart.

The figure pages are those of the bundled sample session, drawn as they are and again over
other layouts (a hairpin, three gaps, oblique walls): the geometry of the placement does not
depend on which paths are drawn."""

from __future__ import annotations

import itertools
from dataclasses import replace
from datetime import UTC, datetime, timedelta
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.text import Text

from rlfd_cli.geometry import wall_pieces
from rlfd_cli.report import pdf
from rlfd_cli.report.cohort_chart import name_points
from rlfd_cli.report.placement import LABEL_GIDS, boxes_overlap, segment_hits_box
from rlfd_cli.report.schedule_figures import Corner, corner_groups
from rlfd_cli.task.model import Task
from rlfd_cli.workflow.reporting import session_report

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data" / "session.h5"
BASE = {"workspace": {"x1": [0.0, 0.4], "x2": [0.0, 0.3]}, "handle_radius": 0.005,
        "wall_thickness": 0.001, "start": [0.05, 0.05], "movement_time": 10.0}
LAYOUTS = {
    "hairpin": {"goal": {"position": [0.05, 0.25], "tolerance": 0.01}, "decoy": [0.02, 0.28],
                "gaps": [{"name": "C", "centre": [0.2, 0.06], "wall_angle_deg": 90.0,
                          "wall_length": 0.09, "width": 0.03},
                         {"name": "D", "centre": [0.2, 0.16], "wall_angle_deg": 90.0,
                          "wall_length": 0.09, "width": 0.025}]},
    "three": {"goal": {"position": [0.3, 0.26], "tolerance": 0.01}, "decoy": [0.36, 0.24],
              "gaps": [{"name": "C", "centre": [0.12, 0.1], "wall_angle_deg": 90.0,
                        "wall_length": 0.16, "width": 0.035},
                       {"name": "E", "centre": [0.22, 0.15], "wall_angle_deg": 45.0,
                        "wall_length": 0.1, "width": 0.03},
                       {"name": "D", "centre": [0.3, 0.2], "wall_angle_deg": 0.0,
                        "wall_length": 0.14, "width": 0.025}]},
    "oblique45": {"goal": {"position": [0.3, 0.26], "tolerance": 0.01}, "decoy": [0.36, 0.24],
                  "gaps": [{"name": "C", "centre": [0.14, 0.11], "wall_angle_deg": 45.0,
                            "wall_length": 0.12, "width": 0.035},
                           {"name": "D", "centre": [0.3, 0.18], "wall_angle_deg": -20.0,
                            "wall_length": 0.1, "width": 0.025}]},
}
WALL_HALF_PX = 2.0 * 100 / 72  # the walls are drawn 4 pt wide; figures at 100 dpi


def _task(name: str) -> Task:
    return Task.model_validate({"task_id": name, "description": name, **BASE,
                                **LAYOUTS[name]})


@pytest.fixture(scope="module")
def pages() -> dict[str, list[plt.Figure]]:
    """The figure pages (Figs 7-10) of the sample session on its own layout and on each of
    LAYOUTS, drawn."""
    doc, data = session_report(SAMPLE, history=None)
    out = {}
    with plt.rc_context(pdf.REPORT_RC):
        for name in ("sample", *LAYOUTS):
            seen = data if name == "sample" else replace(data, task=_task(name))
            figs = [make() for make in pdf.figure_pages(doc, seen)]
            for fig in figs:
                fig.canvas.draw()
            out[name] = figs
    yield out
    for figs in out.values():
        for fig in figs:
            plt.close(fig)


def _plane_axes(figs: list[plt.Figure]):
    """(figure, axes, task) of every axes drawn over a task (those with gap labels)."""
    for fig in figs:
        for ax in fig.axes:
            if any(t.get_gid() == "gap-label" for t in ax.texts):
                yield fig, ax


def _walls_px(ax, task: Task) -> list[tuple[np.ndarray, np.ndarray]]:
    return [tuple(ax.transData.transform(np.asarray(p) * 1000.0))
            for g in task.gaps for p in wall_pieces(g)]


def _task_of(name: str) -> Task:
    if name == "sample":
        _, data = session_report(SAMPLE, history=None)
        assert data.task is not None
        return data.task
    return _task(name)


@pytest.mark.parametrize("layout", ["sample", *LAYOUTS])
def test_gap_labels_clear_every_wall_and_sit_beside_their_own_gap(pages, layout):
    task = _task_of(layout)
    seen = 0
    for fig, ax in _plane_axes(pages[layout]):
        r = fig.canvas.get_renderer()
        walls = _walls_px(ax, task)
        centres = {g.name: ax.transData.transform(np.asarray(g.centre) * 1000.0)
                   for g in task.gaps}
        labels = [t for t in ax.texts if t.get_gid() == "gap-label"]
        assert sorted(t.get_text() for t in labels) == sorted(f"gap {g}" for g in centres)
        for text in labels:
            box = text.get_bbox_patch().get_window_extent(r)
            hits = [i for i, (p, q) in enumerate(walls)
                    if segment_hits_box(p, q, box, WALL_HALF_PX)]
            assert not hits, (layout, text.get_text(), "meets a wall")
            middle = np.array([(box.x0 + box.x1) / 2, (box.y0 + box.y1) / 2])
            own = text.get_text().split()[1]
            distance = {g: np.hypot(*(middle - c)) for g, c in centres.items()}
            assert min(distance, key=distance.get) == own, (layout, text.get_text())
            seen += 1
    assert seen >= 2 * len(task.gaps)  # Fig. 7 (b, c), 8 (a), 9 (a) at least


@pytest.mark.parametrize("layout", ["sample", *LAYOUTS])
def test_no_two_labels_of_the_plane_overlap_and_all_stay_inside(pages, layout):
    for fig, ax in _plane_axes(pages[layout]):
        r = fig.canvas.get_renderer()
        boxes = [(t.get_text(), t.get_window_extent(r)) for t in ax.texts
                 if t.get_gid() in LABEL_GIDS and t.get_visible()]
        assert {"A", "B", "B′"} <= {text for text, _ in boxes}
        inside = ax.bbox
        for text, box in boxes:
            assert (inside.x0 - 1 <= box.x0 and box.x1 <= inside.x1 + 1
                    and inside.y0 - 1 <= box.y0 and box.y1 <= inside.y1 + 1), (layout, text)
        for i, (a, box_a) in enumerate(boxes):
            for b, box_b in boxes[i + 1:]:
                assert not boxes_overlap(box_a, box_b), (layout, a, b)


@pytest.mark.parametrize("layout", ["sample", *LAYOUTS])
def test_every_wall_is_inside_every_panel_of_the_plane(pages, layout):
    task = _task_of(layout)
    for _, ax in _plane_axes(pages[layout]):
        (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
        for gap in task.gaps:
            for piece in wall_pieces(gap):
                for x, y in np.asarray(piece) * 1000.0:
                    assert x0 <= x <= x1 and y0 <= y <= y1, (layout, ax.get_title(), gap.name)


@pytest.mark.parametrize("layout", ["sample", *LAYOUTS])
def test_legends_stay_on_the_page_clear_of_captions_and_footer(pages, layout):
    for fig in pages[layout]:
        r = fig.canvas.get_renderer()
        to_fig = fig.transFigure.inverted()
        captions = [t.get_window_extent(r).transformed(to_fig) for t in fig.texts
                    if t.get_text().strip()]
        for ax in fig.axes:
            legend = ax.get_legend()
            if legend is None:
                continue
            box = legend.get_window_extent(r).transformed(to_fig)
            assert box.x0 >= 0 and box.x1 <= 1 and box.y1 <= 1, (layout, ax.get_title())
            assert box.y0 >= 0.035, (layout, ax.get_title(), "reaches the footer")
            for caption in captions:
                assert not boxes_overlap(box, caption), (layout, ax.get_title())


def test_corner_labels_clear_the_curves_the_legend_and_each_other(pages):
    found = 0
    for layout, figs in pages.items():
        for fig in figs:
            r = fig.canvas.get_renderer()
            for ax in fig.axes:
                labels = [t for t in ax.texts if t.get_gid() == "corner-label"]
                boxes = [t.get_window_extent(r) for t in labels]
                found += len(boxes)
                for i, box in enumerate(boxes):
                    assert all(not boxes_overlap(box, b) for b in boxes[i + 1:]), layout
                    legend = ax.get_legend()
                    if legend is not None:
                        assert not boxes_overlap(box, legend.get_window_extent(r)), layout
                    for line in ax.lines:
                        xy = line.get_transform().transform(np.asarray(line.get_xydata()))
                        if np.ptp(xy[:, 0]) < 1:  # a vertical line (t_C): the box masks it
                            continue
                        for p, q in itertools.pairwise(xy):
                            assert not segment_hits_box(p, q, box), (layout, labels[i])
    assert found  # the sample's mean path turns corners


def test_close_corners_share_a_label_and_labels_never_touch():
    width = {1: 1.0}  # seconds per label of one corner
    spans = [Corner(1.0, 1.2, 90), Corner(1.25, 1.4, 80), Corner(2.0, 2.2, 45),
             Corner(2.6, 2.7, 40), Corner(3.0, 3.1, 35)]

    def width_s(text: str) -> float:
        return width[1] * (1 + 0.6 * text.count(","))

    groups = corner_groups(spans, width_s)
    assert groups[0][1] == "corners 90°, 80°"  # 0.2 s apart: one label
    for row in {g[2] for g in groups}:
        same = sorted((m, width_s(t)) for m, t, r in groups if r == row)
        for (m1, w1), (m2, w2) in itertools.pairwise(same):
            assert m2 - m1 >= (w1 + w2) / 2 - 1e-9
    angles = "".join(t for _, t, _ in groups)
    for c in spans:
        assert f"{c.turn_deg:.0f}°" in angles


def test_cohort_labels_of_sessions_minutes_apart_do_not_overlap():
    fig, ax = plt.subplots(figsize=(11.69, 4))
    start = datetime(2026, 1, 5, 10, 0, tzinfo=UTC)
    named = [(start + timedelta(minutes=m), 100.0, f"session_{m:02d}_long_name.h5", "C0")
             for m in (0, 1, 2, 3, 4, 40)]
    ax.plot([w for w, *_ in named], [y for _, y, *_ in named], "o")
    ax.set_xlim(start - timedelta(minutes=30), start + timedelta(minutes=70))
    ax.set_ylim(-5, 105)
    texts = name_points(ax, named)
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    boxes = [Text.get_window_extent(t, r) for t in texts]  # the text, not its leader line
    assert len(boxes) == len(named)
    for i, box in enumerate(boxes):
        assert ax.bbox.x0 <= box.x0 and box.x1 <= ax.bbox.x1
        assert ax.bbox.y0 <= box.y0 and box.y1 <= ax.bbox.y1
        for other in boxes[i + 1:]:
            assert not boxes_overlap(box, other)
    plt.close(fig)
