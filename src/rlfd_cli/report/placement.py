"""Placing labels and legends clear of walls, of each other and of a page's other text.

Everything is measured in display coordinates (pixels of the figure as it will be drawn):
a label's box is its text's extent, a wall is its segment widened by half its line width.
Axes drawn in equal aspect (figures.fit_limits) get their final box only when drawn, so
each function first applies the aspect (``Axes.apply_aspect``) to measure the box the page
will show.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

from rlfd_cli.report import mpl_setup  # noqa: F401  (first: see its docstring)

# isort: split
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.backend_bases import RendererBase
from matplotlib.figure import Figure
from matplotlib.font_manager import FontProperties
from matplotlib.legend import Legend
from matplotlib.text import Text
from matplotlib.transforms import Bbox

#: The white box behind a placed label (it hides a grid or dotted line passing under it).
LABEL_BOX = {"boxstyle": "round,pad=0.1", "fc": "white", "ec": "none", "alpha": 0.8}
#: Figure fraction: the top of a page's footer text (report.pdf.add_footer draws its rule at
#: 0.03): legends and captions stay above it.
FOOTER_TOP = 0.04

#: gid of every label placed so that others avoid it (gap, A/B/B′, time and corner labels).
LABEL_GIDS = ("task-label", "gap-label", "time-label", "corner-label")


def renderer(fig: Figure) -> RendererBase:
    return fig.canvas.get_renderer()  # type: ignore[attr-defined]


def figure_of(ax: Axes) -> Figure:
    fig = ax.get_figure(root=True)
    assert isinstance(fig, Figure)  # the report's axes sit on a page's figure
    return fig


def segment_hits_box(p: np.ndarray, q: np.ndarray, box: Bbox, pad: float = 0.0) -> bool:
    """Whether the segment p-q (display coordinates) meets ``box`` grown by ``pad`` on
    every side (Liang-Barsky clipping)."""
    x0, y0, x1, y1 = box.x0 - pad, box.y0 - pad, box.x1 + pad, box.y1 + pad
    d = q - p
    lo, hi = 0.0, 1.0
    for delta, start, low, high in ((d[0], p[0], x0, x1), (d[1], p[1], y0, y1)):
        if abs(delta) < 1e-12:
            if start < low or start > high:
                return False
            continue
        a, b = (low - start) / delta, (high - start) / delta
        lo, hi = max(lo, min(a, b)), min(hi, max(a, b))
        if lo > hi:
            return False
    return True


def boxes_overlap(a: Bbox, b: Bbox, pad: float = 0.0) -> bool:
    return not (a.x1 + pad <= b.x0 or b.x1 + pad <= a.x0 or a.y1 + pad <= b.y0
                or b.y1 + pad <= a.y0)


def taken_boxes(ax: Axes, skip: Iterable[Text] = ()) -> list[Bbox]:
    """Display boxes of the labels already placed on ``ax`` (texts with a LABEL_GIDS gid)."""
    r = renderer(figure_of(ax))
    left = set(map(id, skip))
    return [t.get_window_extent(r) for t in ax.texts
            if t.get_gid() in LABEL_GIDS and id(t) not in left and t.get_visible()]


def line_points(ax: Axes) -> np.ndarray:
    """Display positions (n, 2) of every vertex of the lines drawn on ``ax`` (paths, means,
    markers), to count how much of them a label would hide."""
    pieces = []
    for line in ax.lines:
        xy = np.asarray(line.get_xydata(), dtype=float)
        if xy.size:
            pieces.append(line.get_transform().transform(xy))
    if not pieces:
        return np.empty((0, 2))
    points = np.vstack(pieces)
    return points[np.isfinite(points).all(axis=1)]


def points_inside(points: np.ndarray, box: Bbox) -> int:
    if not points.size:
        return 0
    inside = ((points[:, 0] >= box.x0) & (points[:, 0] <= box.x1)
              & (points[:, 1] >= box.y0) & (points[:, 1] <= box.y1))
    return int(np.count_nonzero(inside))


def box_at(centre: np.ndarray, half: np.ndarray) -> Bbox:
    return Bbox.from_extents(centre[0] - half[0], centre[1] - half[1],
                             centre[0] + half[0], centre[1] + half[1])


def best_spot(candidates: Sequence[np.ndarray], half: np.ndarray, inside: Bbox,
              segments: Sequence[tuple[np.ndarray, np.ndarray]], seg_pad: float,
              taken: Sequence[Bbox], points: np.ndarray,
              extra_cost: Sequence[float] | None = None) -> tuple[np.ndarray, bool]:
    """The candidate centre (display) whose box (half sizes ``half``) lies inside
    ``inside`` and meets no segment and no taken box, hiding the fewest ``points`` (then
    the cheapest by ``extra_cost``, then the first); when none is clear, the one with the
    fewest conflicts. Returns it and whether it is clear."""
    best: tuple[float, float, int] | None = None
    chosen = candidates[0]
    for k, c in enumerate(candidates):
        box = box_at(c, half)
        conflicts = sum(segment_hits_box(p, q, box, seg_pad) for p, q in segments)
        conflicts += sum(boxes_overlap(box, t) for t in taken)
        if not (box.x0 >= inside.x0 and box.x1 <= inside.x1 and box.y0 >= inside.y0
                and box.y1 <= inside.y1):
            conflicts += 1
        cost = points_inside(points, box) + (extra_cost[k] if extra_cost else 0.0)
        key = (float(conflicts), cost, k)
        if best is None or key < best:
            best, chosen = key, c
    return chosen, best is not None and best[0] == 0


def text_half_size(text: Text, pad_px: float = 1.5) -> np.ndarray:
    """Half width and height (display) of ``text``'s extent, with a margin."""
    box = text.get_window_extent(renderer(text.get_figure(root=True)))  # type: ignore[arg-type]
    return np.array([box.width / 2 + pad_px, box.height / 2 + pad_px])


def to_figure(fig: Figure, box: Bbox) -> Bbox:
    return box.transformed(fig.transFigure.inverted())


def xaxis_depth(fig: Figure, ax: Axes) -> float:
    """Figure fraction the x axis's tick labels and label take below the axes, from the
    settings they are drawn with (measuring them costs a page 0.1 s)."""
    rc = plt.rcParams
    def points(size: Any) -> float:
        return float(FontProperties(size=size).get_size_in_points())
    depth = (max(float(rc["xtick.major.size"]), 0.0) + float(rc["xtick.major.pad"])
             + 1.25 * points(rc["xtick.labelsize"]))
    if ax.get_xlabel():
        depth += float(rc["axes.labelpad"]) + 1.25 * points(rc["axes.labelsize"])
    return depth / 72.0 / fig.get_figheight()


def _legend_under(fig: Figure, ax: Axes, handles: list, x: float, top: float, ncol: int,
                  fontsize: float) -> Legend:
    return ax.legend(handles=handles, loc="upper center", ncol=ncol,
                     bbox_to_anchor=(x, top), bbox_transform=fig.transFigure,
                     fontsize=fontsize, frameon=False, borderaxespad=0.0)


def place_legend_below(fig: Figure, ax: Axes, handles: list, floor: float,
                       ncols: Sequence[int] = (2, 3, 4), fontsize: float = 7,
                       gap: float = 0.01, left: float = 0.005,
                       right: float = 0.995) -> Legend | None:
    """A legend of ``handles`` centred under ``ax``'s drawn box (below its tick and axis
    labels), its bottom at or above ``floor`` (figure fraction: the top of the caption or
    footer under it) and within ``left``..``right``: with the first of ``ncols`` that
    fits; if none does, the axes' box is raised from below (its top kept) until the
    legend fits, with the most columns that fit across."""
    if not handles:
        return None
    ncol, extent = ncols[0], None
    for _ in range(8):
        ax.apply_aspect()
        r = renderer(fig)
        box = ax.get_position()
        top = box.y0 - xaxis_depth(fig, ax) - gap
        across, first = None, None
        for ncol in ncols:
            legend = _legend_under(fig, ax, handles, box.x0 + box.width / 2, top, ncol,
                                   fontsize)
            extent = to_figure(fig, legend.get_window_extent(r))
            first = first or (ncol, extent)
            if extent.x0 >= left and extent.x1 <= right:
                if extent.y0 >= floor:
                    return legend
                across = (ncol, extent)
            legend.remove()
        assert first is not None
        ncol, extent = across or first  # the extent measured for the ncol kept
        short = floor - extent.y0 + 0.004
        original = ax.get_position(original=True)
        bottom = box.y0 + short
        if original.y1 - bottom < 0.15:
            break
        ax.set_position((original.x0, bottom, original.width, original.y1 - bottom))
    ax.apply_aspect()
    box = ax.get_position()
    top = box.y0 - xaxis_depth(fig, ax) - gap
    return _legend_under(fig, ax, handles, box.x0 + box.width / 2, top, ncol, fontsize)
