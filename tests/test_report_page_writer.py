"""A report's pages drawn in two processes (report.page_writer): where the worker's pages
begin, the same PDF as drawn in one process (pages, order, text, footers, title), and a
worker that dies or fails leaves its pages to this process, with nothing half-written."""

from __future__ import annotations

import os
import time
from functools import partial
from pathlib import Path

import pytest

from rlfd_cli.report import mpl_setup  # noqa: F401  (as the report modules import it)

# isort: split
import matplotlib.pyplot as plt
import pypdf

from pdf_tools import pdf_page_texts_drawn
from rlfd_cli.report import page_writer
from rlfd_cli.report.page_writer import FigurePage, join_pdfs, save_pages, split_point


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


def _pages(die_in_worker: bool = False, fail_in: str | None = None) -> list:
    """Six pages (the first built, the second a text page, four plot pages). The worker
    dies (as killed) at its first page with ``die_in_worker``; ``fail_in`` "parent",
    "worker" or "both": every page that process draws raises."""
    parent = os.getpid()

    def make(k: int) -> plt.Figure:
        here = "parent" if os.getpid() == parent else "worker"
        if die_in_worker and here == "worker":
            os._exit(3)
        if fail_in in (here, "both"):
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


def test_both_processes_draw_and_the_pages_keep_their_order(tmp_path: Path) -> None:
    """Each process takes the next page not taken (the costliest first): both draw some,
    every page is drawn once, and the PDF has them in order, each footer its own number."""
    parent = os.getpid()

    def signed(k: int) -> plt.Figure:
        time.sleep(0.05)  # long enough that a worker slow to start still takes some
        fig = _page(str(k))
        fig.text(0.02, 0.95, "worker" if os.getpid() != parent else "parent")
        return fig

    pages = [partial(signed, 0), *(FigurePage(signed, k) for k in range(1, 7))]
    path = tmp_path / "r.pdf"
    assert save_pages(pages, path, footer=_footer, workers=2) == 7
    texts = _texts(path)
    assert [f"page {k}" in t and f"footer {k + 1} of 7" in t for k, t in enumerate(texts)] \
        == [True] * 7
    by = ["worker" if "worker" in t else "parent" for t in texts]
    assert {"worker", "parent"} == set(by), by
    assert plt.get_fignums() == []


def test_a_worker_that_dies_leaves_its_pages_to_this_process(tmp_path: Path) -> None:
    path = tmp_path / "r.pdf"
    assert save_pages(_pages(die_in_worker=True), path, footer=_footer, workers=2) == 6
    texts = _texts(path)
    assert [f"page {k}" in t for k, t in enumerate(texts)] == [True] * 6


@pytest.mark.parametrize("fail_in", ["parent", "both"])
def test_a_failing_page_is_raised_as_itself_and_nothing_is_written(tmp_path: Path,
                                                                   fail_in: str) -> None:
    """Pages that fail in this process, or in both (a worker's failed page is drawn here
    again, where it fails as itself): the failure is raised, no file is left, no figure
    stays open."""
    path = tmp_path / "r.pdf"
    with pytest.raises(RuntimeError, match=r"drawing page \d failed"):
        save_pages(_pages(fail_in=fail_in), path, footer=_footer, workers=2)
    assert list(tmp_path.iterdir()) == []
    assert plt.get_fignums() == []


def test_a_worker_whose_pages_fail_leaves_them_to_this_process(tmp_path: Path) -> None:
    path = tmp_path / "r.pdf"
    assert save_pages(_pages(fail_in="worker"), path, footer=_footer, workers=2) == 6
    assert [f"page {k}" in t for k, t in enumerate(_texts(path))] == [True] * 6
    assert plt.get_fignums() == []


def test_a_stop_while_drawing_kills_the_worker_and_writes_nothing(tmp_path: Path) -> None:
    """A Ctrl-C (KeyboardInterrupt) in this process's pages, while the worker draws the
    others: it is raised, the worker is ended at once, and no file is left."""
    import multiprocessing

    parent = os.getpid()

    def stopped(k: int) -> plt.Figure:
        if os.getpid() == parent:  # this process's first page (the costliest, taken first)
            raise KeyboardInterrupt
        time.sleep(0.05)  # the worker is still drawing when the stop comes
        return _page(str(k))

    pages = [_page("0"), *(FigurePage(stopped, k) for k in range(1, 6))]
    with pytest.raises(KeyboardInterrupt):
        save_pages(pages, tmp_path / "r.pdf", footer=_footer, workers=2)
    assert multiprocessing.active_children() == []
    assert list(tmp_path.iterdir()) == []
    assert plt.get_fignums() == []


def test_join_puts_the_pages_of_the_parts_in_index_order(tmp_path: Path) -> None:
    """join_pdfs: parts drawn out of order (pages 2, 0 and 1, 3) give pages 0-3 in order,
    with the first part's title."""
    import io

    from rlfd_cli.report.page_writer import draw_pages

    def part(indices: list[int], title: str) -> tuple[bytes, list[int]]:
        pending: list = [partial(_page, str(k)) for k in range(4)]
        out = io.BytesIO()
        assert draw_pages(pending, indices, out, {"Title": title}, _footer) == indices
        return out.getvalue(), indices

    target = tmp_path / "j.pdf"
    join_pdfs([part([2, 0], "first"), part([1, 3], "second")], target)
    texts = _texts(target)
    assert [f"page {k}" in t and f"footer {k + 1} of 4" in t for k, t in enumerate(texts)] \
        == [True] * 4
    info = pypdf.PdfReader(target).metadata
    assert info is not None and info.title == "first"


def test_a_process_that_drew_no_page_is_left_out_of_the_join(tmp_path: Path,
                                                           monkeypatch: pytest.MonkeyPatch,
                                                           ) -> None:
    """The worker may take every page before this process takes one (a fast worker, a slow
    start here): this process's part is then empty (PdfPages writes nothing without a
    page) and the PDF is the worker's pages alone."""
    import io

    from rlfd_cli.report.page_writer import draw_pages

    pending: list = [partial(_page, str(k)) for k in range(3)]
    out = io.BytesIO()
    drawn = draw_pages(pending, [0, 1, 2], out, {"Title": "worker"}, _footer)
    empty = io.BytesIO()
    assert draw_pages([], [], empty, None, None) == [] and empty.getvalue() == b""
    target = tmp_path / "j.pdf"
    join_pdfs([(empty.getvalue(), []), (out.getvalue(), drawn)], target)
    assert [f"page {k}" in t for k, t in enumerate(_texts(target))] == [True] * 3


def test_a_worker_killed_holding_the_counter_lock_does_not_hang_this_process(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The worker dies while it holds the page counter's lock (killed at that instant): this
    process stops taking after COUNTER_WAIT_S and draws the pages the worker did not
    deliver, instead of waiting for the lock for ever."""
    import multiprocessing

    monkeypatch.setattr(page_writer, "COUNTER_WAIT_S", 0.3)
    counters: list = []
    real = multiprocessing.get_context

    class Context:
        def __init__(self, method: str) -> None:
            self.context = real(method)

        def __getattr__(self, name: str):  # Pipe, Process: batch_pool's, as they are
            return getattr(self.context, name)

        def Value(self, *args: object):  # noqa: N802  (multiprocessing's name)
            value = self.context.Value(*args)
            counters.append(value)
            return value

    monkeypatch.setattr(page_writer.multiprocessing, "get_context", Context)
    parent = os.getpid()

    def make(k: int) -> plt.Figure:
        if os.getpid() != parent:
            counters[0].get_lock().acquire()
            os._exit(3)  # dies holding it
        time.sleep(0.05)
        return _page(str(k))

    pages = [_page("0"), *(FigurePage(make, k) for k in range(1, 6))]
    path = tmp_path / "r.pdf"
    assert save_pages(pages, path, footer=_footer, workers=2) == 6
    assert [f"page {k}" in t for k, t in enumerate(_texts(path))] == [True] * 6
