"""The first page of the cohort PDF: each patient's sessions over time, assisted success
and wall collisions, so progress (or its absence) shows at a glance."""

from __future__ import annotations

from datetime import datetime, timedelta
from typing import Any

from rlfd_cli.report import mpl_setup  # noqa: F401  (first: see its docstring)

# isort: split
import matplotlib.dates as mdates
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.text import Text
from matplotlib.ticker import MaxNLocator
from matplotlib.transforms import Bbox

from rlfd_cli.report.figure_pages import PAGE
from rlfd_cli.report.figures import RUN_COLOURS
from rlfd_cli.report.placement import box_at, boxes_overlap, text_half_size


def _when(text: str | None) -> datetime | None:
    if not text:
        return None
    try:
        return datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError:
        return None


def patient_keys(rows: list[dict[str, Any]]) -> list[str]:
    """Whose sessions each row is: its patient_id; for the bundled profile's id (shared by
    every session made from it, so possibly by different people) one key per chain of
    sessions linked by ``--continue-from`` ("P-0001 #2" for the second chain)."""
    from rlfd_cli.workflow.history import BUNDLED_PATIENT_ID

    chain: dict[str, str] = {}  # session_id -> the first session of its chain

    def root(sid: str) -> str:
        while chain.get(sid, sid) != sid:
            sid = chain[sid]
        return sid

    ids = {r.get("session_id") for r in rows}
    for r in rows:
        sid, parent = r.get("session_id"), r.get("continued_from_session_id")
        if sid:
            chain.setdefault(sid, sid)
            if parent in ids and parent:
                chain.setdefault(parent, parent)
                chain[root(sid)] = root(parent)
    numbers: dict[str, int] = {}
    keys = []
    for r in rows:
        pid = str(r.get("patient_id") or "?")
        if pid != BUNDLED_PATIENT_ID or not r.get("session_id"):
            keys.append(pid)
            continue
        first = root(str(r["session_id"]))
        numbers.setdefault(first, len(numbers) + 1)
        keys.append(pid if numbers[first] == 1 else f"{pid} #{numbers[first]}")
    return keys


def patient_series(rows: list[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    """Reported sessions with assisted runs, by patient (:func:`patient_keys`), in time
    order of creation."""
    series: dict[str, list[dict[str, Any]]] = {}
    for r, key in zip(rows, patient_keys(rows), strict=True):
        when = _when(r.get("created_utc"))
        if r["status"] != "ok" or when is None or not r.get("n_assisted"):
            continue
        series.setdefault(key, []).append({**r, "_when": when.astimezone()})
    for points in series.values():
        points.sort(key=lambda p: p["_when"])
    return series


def cohort_heading(rows: list[dict[str, Any]], unreadable: int) -> str:
    """"6 session(s): 1 safety check FAILED, 2 not checked, 0 could not be read": what a
    therapist must not miss, each count named by what it counts."""
    states = [r.get("safety_check") for r in rows if r["status"] == "ok"]
    return (f"{len(rows)} session(s): {states.count('failed')} safety check FAILED, "
            f"{states.count('not_checked')} not checked, {unreadable} could not be read")


#: Offsets (points) tried for a session's label, nearest first: ending left of its point,
#: below or above it, then stacked further down and up (with a leader line); to the right
#: only when no spot on the left is clear. Labels are placed in time order, so that a later
#: session's leader line passes right of every earlier label (which ends left of its own,
#: earlier point) and crosses none.
LABEL_OFFSETS = [(dx, dy) for dx in (-5, 5)
                 for dy in (-11, 5, -21, 15, -31, 25, -41, 35, -51, -61, -71)]


def name_points(ax: Axes, named: list[tuple[datetime, float, str, str]]) -> list[Text]:
    """Label each (time, y, name, colour) point with its session's name where the label's
    box meets no other label and no point and stays inside the axes (the first clear spot
    of LABEL_OFFSETS; a leader line joins a label moved away from its point), so sessions
    made minutes apart do not overprint."""
    fig = ax.get_figure(root=True)
    assert isinstance(fig, Figure)
    to = ax.transData.transform
    points = np.array([to((mdates.date2num(w), y)) for w, y, _, _ in named]).reshape(-1, 2)
    dots = [Bbox.from_extents(x - 4, y - 4, x + 4, y + 4) for x, y in points]
    placed: list[Bbox] = []
    texts: list[Text] = []
    px = fig.dpi / 72.0
    order = sorted(range(len(named)), key=lambda i: (named[i][0], -named[i][1]))
    for i in order:
        (when, y, name, colour), at = named[i], points[i]
        probe = ax.text(0, 0, name, fontsize=6.5, transform=None)
        half = text_half_size(probe, 1.0)
        probe.remove()
        best, best_key = None, None
        for k, (dx, dy) in enumerate(LABEL_OFFSETS):
            centre = at + np.array([dx * px + np.sign(dx) * half[0], dy * px + half[1]])
            box = box_at(centre, half)
            clashes = (sum(boxes_overlap(box, b) for b in placed)
                       + sum(boxes_overlap(box, d) for d in dots)
                       + (0 if ax.bbox.x0 <= box.x0 and box.x1 <= ax.bbox.x1
                          and ax.bbox.y0 <= box.y0 and box.y1 <= ax.bbox.y1 else 1))
            if best_key is None or (clashes, k) < best_key:
                best, best_key = (dx, dy, box), (clashes, k)
        assert best is not None
        dx, dy, box = best
        # from the label's corner nearest the point (top, on the point's side)
        leader = ({"arrowstyle": "-", "color": colour, "lw": 0.5, "shrinkA": 0,
                   "shrinkB": 3, "relpos": (1.0 if dx < 0 else 0.0, 1.0 if dy < 0 else 0.0)}
                  if abs(dy) > 15 else None)
        texts.append(ax.annotate(name, (mdates.date2num(when), y), xytext=(dx, dy),
                                 textcoords="offset points", fontsize=6.5, color=colour,
                                 ha="left" if dx > 0 else "right", va="bottom",
                                 gid="session-label", arrowprops=leader))
        placed.append(box)
    return texts


def cohort_chart_page(rows: list[dict[str, Any]], names: list[str], heading: str,
                      ) -> plt.Figure:
    fig = plt.figure(figsize=PAGE)
    fig.text(0.04, 0.95, f"rlfd cohort summary: {heading}", fontsize=15, weight="bold")
    series = patient_series(rows)
    top = fig.add_axes((0.07, 0.53, 0.70, 0.34))
    bottom = fig.add_axes((0.07, 0.12, 0.70, 0.34), sharex=top)
    label_of = {r["session_file"]: n for r, n in zip(rows, names, strict=True)}
    named: list[tuple[datetime, float, str, str]] = []
    for k, (patient, points) in enumerate(sorted(series.items())):
        colour = RUN_COLOURS[k % len(RUN_COLOURS)]
        when = [p["_when"] for p in points]
        success = [100 * (p["assisted_success_rate"] or 0.0) for p in points]
        collisions = [p.get("assisted_total_collisions") or 0 for p in points]
        top.plot(when, success, "o-", color=colour, label=f"patient {patient}")
        bottom.plot(when, collisions, "s-", color=colour, label=f"patient {patient}")
        if len(rows) <= 12:  # name the points, once the axes' limits are final
            named += [(p["_when"], y, label_of[p["session_file"]], colour)
                      for p, y in zip(points, success, strict=True)]
    top.set_ylabel("assisted runs that reached B\nwithout a wall collision [%]")
    top.set_ylim(-5, 105)
    bottom.set_ylabel("wall collisions in\nassisted runs (count)")
    most = max((p.get("assisted_total_collisions") or 0 for ps in series.values()
                for p in ps), default=0)
    bottom.set_ylim(-0.5, max(most, 1) + 0.5)
    bottom.yaxis.set_major_locator(MaxNLocator(integer=True))
    zone = datetime.now().astimezone().tzinfo
    offset = datetime.now().astimezone().strftime("%z")
    bottom.set_xlabel(f"session created (local time, UTC{offset[:3]}:{offset[3:]})")
    times = [p["_when"] for ps in series.values() for p in ps]
    if times:  # at least an hour wide: sessions made seconds apart leave no date interval
        span = max(times) - min(times)
        pad = max(span * 0.05, timedelta(minutes=30))
        bottom.set_xlim(min(times) - pad, max(times) + pad)
    locator = mdates.AutoDateLocator(maxticks=8, tz=zone)
    bottom.xaxis.set_major_locator(locator)
    bottom.xaxis.set_major_formatter(mdates.ConciseDateFormatter(locator, tz=zone))
    for ax in (top, bottom):
        ax.grid(True, alpha=0.3)
    top.tick_params(labelbottom=False)
    name_points(top, named)
    if series:
        top.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    else:
        top.text(0.5, 0.5, "no reported session has assisted runs", ha="center",
                 transform=top.transAxes, color="0.4")
    fig.text(0.79, 0.40, "One point per session with\nassisted runs; lines join a\n"
             "patient's sessions in the order\nthey were created. The table\non the next "
             "page lists every\nsession.", fontsize=8.5, va="top")
    return fig
