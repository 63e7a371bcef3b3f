"""A report's pages drawn in two processes (report.page_writer): where the worker's pages
begin, the same PDF as drawn in one process (pages, order, text, footers, title), and a
worker that dies or fails leaves its pages to this process, with nothing half-written."""

from __future__ import annotations

import os
from functools import partial
from pathlib import Path

import pytest

from rlfd_cli.report import mpl_setup  # noqa: F401  (as the report modules import it)

# isort: split
import matplotlib.pyplot as plt
import pypdf

from pdf_tools import pdf_page_texts_drawn
from rlfd_cli.report import page_writer
from rlfd_cli.report.page_writer import FigurePage, save_pages, split_point


@pytest.fixture(autouse=True)
def _two_cores(monkeypatch: pytest.MonkeyPatch) -> None:
    """Split as on two cores, whatever this machine has (fork is on every POSIX system)."""
    monkeypatch.setattr(page_writer, "can_fork", lambda: True)


def test_split_point_by_hand() -> None:
    # three text pages and three plot pages (5 each), join 2.5: cutting before page 4
    # gives max(3 + 5 + 2.5, 10) = 10.5; before page 5: max(13 + 2.5, 5) = 15.5; before
    # page 3 max(2 + 2.5, 16) = 16; all here: 18
    assert split_point([1, 1, 1, 5, 5, 5], 2.5) == 4
    # two text pages: any split (max(1 + 2.5, 1) = 3.5) is longer than both here (2)
    assert split_point([1, 1], 2.5) == 2
    assert split_point([5], 2.5) == 1
    assert split_point([], 2.5) == 0
    # two plot pages and no join cost: one each
    assert split_point([5, 5], 0.0) == 1
    # the join is this process's: it draws less than half
    assert split_point([1] * 10, 2.0) == 4  # max(4 + 2, 6) = 6


def _page(label: str) -> plt.Figure:
    fig = plt.figure(figsize=(4, 3))
    ax = fig.add_axes((0.1, 0.2, 0.8, 0.7))
    ax.plot([0, 1, 2], [0, 1, 0])
    ax.set_title(f"page {label}")
    return fig


def _footer(fig: plt.Figure, i: int, n: int) -> None:
    fig.text(0.5, 0.02, f"footer {i} of {n}", ha="center")


def _pages(kill_in_worker: int | None = None, fail: int | None = None) -> list:
    parent = os.getpid()

    def make(k: int) -> plt.Figure:
        if k == kill_in_worker and os.getpid() != parent:
            os._exit(3)  # the worker dies (as killed) while drawing this page
        if k == fail:
            raise RuntimeError(f"drawing page {k} failed")
        return _page(str(k))

    return [_page("0"), partial(make, 1), *(FigurePage(make, k) for k in range(2, 6))]


def _texts(path: Path) -> list[str]:
    return pdf_page_texts_drawn(path)


def test_two_processes_write_the_same_pages_as_one(tmp_path: Path) -> None:
    one, two = tmp_path / "one.pdf", tmp_path / "two.pdf"
    meta = {"Title": "rlfd test report", "Creator": "rlfd test"}
    assert save_pages(_pages(), one, meta, footer=_footer, workers=1) == 6
    assert save_pages(_pages(), two, meta, footer=_footer, workers=2) == 6
    assert _texts(two) == _texts(one)
    assert [t for t in _texts(two) if "footer" in t] == _texts(two)
    for k, text in enumerate(_texts(two)):
        assert f"page {k}" in text and f"footer {k + 1} of 6" in text
    info = pypdf.PdfReader(two).metadata
    assert info is not None and info.title == "rlfd test report"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["one.pdf", "two.pdf"]


def test_the_split_is_where_split_point_says(tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    """The worker draws pages split_point on (its pages are drawn in another process)."""
    drawn_by: dict[int, int] = {}
    original = page_writer.draw_pages

    def recording(pending: list, first: int, *args: object) -> None:
        drawn_by.update({first + i: os.getpid() for i in range(len(pending))})
        original(pending, first, *args)

    monkeypatch.setattr(page_writer, "draw_pages", recording)
    pages = _pages()
    cut = split_point([page_writer.page_cost(p) for p in pages])
    assert 0 < cut < len(pages)
    path = tmp_path / "r.pdf"
    save_pages(pages, path, footer=_footer, workers=2)
    # the worker's record stays in the worker; this process recorded only its own pages
    assert sorted(drawn_by) == list(range(cut))
    assert set(drawn_by.values()) == {os.getpid()}
    assert len(_texts(path)) == len(pages)


def test_a_worker_that_dies_leaves_its_pages_to_this_process(tmp_path: Path) -> None:
    path = tmp_path / "r.pdf"
    assert save_pages(_pages(kill_in_worker=5), path, footer=_footer, workers=2) == 6
    texts = _texts(path)
    assert [f"page {k}" in t for k, t in enumerate(texts)] == [True] * 6


@pytest.mark.parametrize("fail", [1, 5])  # one of this process's pages, one of the worker's
def test_a_failing_page_is_raised_as_itself_and_nothing_is_written(tmp_path: Path,
                                                                   fail: int) -> None:
    path = tmp_path / "r.pdf"
    with pytest.raises(RuntimeError, match=f"drawing page {fail} failed"):
        save_pages(_pages(fail=fail), path, footer=_footer, workers=2)
    assert list(tmp_path.iterdir()) == []
    assert plt.get_fignums() == []


def test_a_stop_while_drawing_kills_the_worker_and_writes_nothing(tmp_path: Path) -> None:
    """A Ctrl-C (KeyboardInterrupt) in this process's pages, while the worker draws the
    others: it is raised, the worker is ended at once, and no file is left."""
    import multiprocessing

    def stopped() -> plt.Figure:
        raise KeyboardInterrupt

    pages = [_page("0"), stopped, *(FigurePage(_page, str(k)) for k in range(2, 6))]
    with pytest.raises(KeyboardInterrupt):
        save_pages(pages, tmp_path / "r.pdf", footer=_footer, workers=2)
    assert multiprocessing.active_children() == []
    assert list(tmp_path.iterdir()) == []
    assert plt.get_fignums() == []
