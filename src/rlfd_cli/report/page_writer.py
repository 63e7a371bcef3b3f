"""Saving a report's pages into one PDF, atomically, one page in memory at a time: each page
is drawn just before it is saved and closed after it. With two workers, a forked worker
(workflow.batch_pool) and this process draw the pages side by side, each taking the next one
not yet taken, and the two parts are joined into one PDF with pypdf: on two cores a report's
pages take about half the wall time. A worker that dies or fails leaves its pages to this
process, which draws them itself (a drawing bug is then raised here, as itself)."""

from __future__ import annotations

import gc
import io
import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from functools import partial
from pathlib import Path
from typing import Any, BinaryIO

import matplotlib.pyplot as plt

from rlfd_cli.files.atomic import atomic_path
from rlfd_cli.report.pdf_text import BACKEND as TEXT_BACKEND
from rlfd_cli.report.pdf_text import CorePdfPages

#: A page drawn when it is saved (save_pages): one figure, built, saved and closed in turn,
#: so that a report of many runs never holds more than one of its pages.
PageMaker = Callable[[], plt.Figure]
#: ``footer(figure, i, n)``: the footer of page ``i`` of ``n``, added before it is saved.
Footer = Callable[[plt.Figure, int, int], None]
Page = plt.Figure | PageMaker


class FigurePage(partial):  # type: ignore[type-arg]
    """A PageMaker of a page of plots (Figs 7-10): drawing and saving one takes about
    FIGURE_PAGE_COST times as long as a page of text or tables."""


#: A plot page's cost in text pages (one text page, drawn and saved: about 0.03 s). Measured
#: with ``python benchmarks/run.py --only report`` (report.phases) on the sample session:
#: text pages 0.02-0.05 s, plot pages 0.15-0.26 s.
FIGURE_PAGE_COST = 5.0
#: What joining the two parts costs this process, in text pages: importing pypdf (about
#: 0.07 s once numpy and matplotlib are imported) and the join itself (0.01 s for 6 pages).
JOIN_COST = 2.5

#: s: the longest a process waits for the page counter's lock, which the other holds for a
#: few instructions; longer means its holder died holding it.
COUNTER_WAIT_S = 5.0

#: The generations collected after each page is saved and closed, with the automatic collection
#: off while a page is built and drawn. A page makes some 10^5 objects, most of them short-lived
#: and many in reference cycles (figure, axes, artists, transforms): collected automatically,
#: every 700 allocations, they were traversed again and again, some 140 collections and 10 %
#: of a report's CPU. A page's garbage is young (generation 0, or 1 when something still held
#: it at the previous page's collection), so collecting up to generation 1 frees it; the
#: long-lived objects (the imported modules, the session's data) are not traversed. Memory
#: stays bounded by one page.
PAGE_COLLECTION = 1


def page_cost(page: Page) -> float:
    """The expected cost of drawing and saving ``page``, in text pages (FIGURE_PAGE_COST)."""
    if isinstance(page, plt.Figure):
        return 1.0  # built already: only its saving is left
    return FIGURE_PAGE_COST if isinstance(page, FigurePage) else 1.0


def split_point(costs: Sequence[float], join_cost: float = JOIN_COST) -> int:
    """Where a split of the pages into a first part (here, plus the join) and a last part
    (a worker) makes the longer part shortest, or ``len(costs)`` when none is shorter than
    drawing every page here. save_pages uses it only to decide whether a worker is worth
    forking (split_point < len): the pages are then shared out as they are drawn
    (_draw_in_two), which is never longer than the best fixed split."""
    total = float(sum(costs))
    best, best_span, head = len(costs), total, 0.0
    for cut in range(1, len(costs)):
        head += costs[cut - 1]
        span = max(head + join_cost, total - head)
        if span < best_span:
            best, best_span = cut, span
    return best


def can_fork() -> bool:
    """Whether a worker can draw beside this process: fork exists and there are 2 cores."""
    return ("fork" in multiprocessing.get_all_start_methods()
            and (os.cpu_count() or 1) >= 2)


def save_pages(pages: Sequence[Page], path: Path, metadata: dict[str, str] | None = None,
               footer: Footer | None = None, workers: int = 1) -> int:
    """Write the pages of one PDF at ``path``, atomically, in order: each a figure or a
    PageMaker drawn just before it is saved; each closed once saved (a failure closes those
    left). ``footer`` adds each page's footer; ``workers`` >= 2: a forked worker draws
    pages beside this process when that is expected to be quicker (split_point). Returns
    the count."""
    pending: list[Page | None] = list(pages)
    n = len(pending)
    costs = [page_cost(p) for p in pages]
    two = workers >= 2 and n >= 2 and can_fork() and split_point(costs) < n
    try:
        with atomic_path(path) as temp:
            if two:
                _draw_in_two(pending, costs, temp, metadata, footer)
            else:
                draw_pages(pending, range(n), temp, metadata, footer)
    finally:
        _close(pending)
    return n


def draw_pages(pending: list[Page | None], indices: Iterable[int], target: Path | BinaryIO,
               metadata: dict[str, str] | None, footer: Footer | None) -> list[int]:
    """Draw the pages ``pending[i]`` for i in ``indices`` (in that order; page i + 1 of
    ``len(pending)``) into the PDF ``target`` (a path or a binary file), each entry set to
    None once taken: nothing keeps a saved page alive. The automatic garbage collection is
    off meanwhile (PAGE_COLLECTION). Returns the indices drawn, in order."""
    current, drawn = None, []
    collecting = gc.isenabled()
    gc.disable()  # collected once per page instead (PAGE_COLLECTION)
    try:
        with CorePdfPages(target, metadata=metadata) as pdf:
            for i in indices:
                page, pending[i] = pending[i], None
                assert page is not None
                current = page if isinstance(page, plt.Figure) else page()
                if footer is not None:
                    footer(current, i + 1, len(pending))
                current.savefig(pdf, format="pdf", backend=TEXT_BACKEND)  # core fonts
                plt.close(current)
                current = None
                drawn.append(i)
                gc.collect(PAGE_COLLECTION)  # the closed page's artists (reference cycles)
    finally:
        _close([current])
        if collecting:
            gc.enable()
    return drawn


def _draw_in_two(pending: list[Page | None], costs: Sequence[float], temp: Path,
                 metadata: dict[str, str] | None, footer: Footer | None) -> None:
    """The pages drawn by this process and a forked worker side by side, then joined into
    ``temp``. Each takes the next page not yet taken, the costliest first (longest
    processing time first: the two end within about one text page of each other, whatever
    the cost model's error on each page); this process then imports pypdf while the worker
    ends its last page. A stop (Ctrl-C) kills the worker at once. Pages the worker did not
    deliver (it died or failed) are drawn here: a drawing bug is raised here, as itself."""
    from rlfd_cli.workflow.batch_pool import run_jobs

    n = len(pending)
    order = sorted(range(n), key=lambda i: (-costs[i], i))
    counter = multiprocessing.get_context("fork").Value("i", 0)  # shared with the worker

    lock = counter.get_lock()

    def taken() -> Iterator[int]:
        while True:
            # held for a few instructions: one not released within COUNTER_WAIT_S died with
            # its holder (a killed worker); this process then stops taking, and draws what
            # the worker did not deliver
            if not lock.acquire(timeout=COUNTER_WAIT_S):
                return
            try:
                k = counter.value
                counter.value = k + 1
            finally:
                lock.release()
            if k >= n:
                return
            yield order[k]

    def worker_draws() -> tuple[bytes, list[int]]:  # in the worker, on its copy of pending
        out = io.BytesIO()
        drawn = draw_pages(pending, taken(), out, metadata, footer)
        return out.getvalue(), drawn

    mine, parts = io.BytesIO(), []
    mine_drawn: list[int] | None = None

    def meanwhile() -> None:
        nonlocal mine_drawn
        drawn = draw_pages(pending, taken(), mine, metadata, footer)
        import pypdf  # noqa: F401  # for join_pdfs, while the worker ends its last page

        mine_drawn = drawn  # set last: a failure here is this process's own

    result: Any = None
    try:
        result = run_jobs(worker_draws, [()], 1, meanwhile=meanwhile,
                          finish_in_flight=False)[0]
    except Exception:
        if mine_drawn is None:
            raise  # this process's own pages failed
        # the worker failed: its pages are drawn below, where the failure is raised as itself
    assert mine_drawn is not None
    parts.append((mine.getvalue(), mine_drawn))
    if isinstance(result, tuple):
        parts.append(result)
    done = {i for _, drawn in parts for i in drawn}
    left = [i for i in range(n) if i not in done]  # the worker's, when it died or failed
    if left:  # (the worker's own pages stay in pending here: save_pages closes them)
        out = io.BytesIO()
        drawn = draw_pages(pending, left, out, metadata, footer)
        parts.append((out.getvalue(), drawn))
    join_pdfs(parts, temp)


def join_pdfs(parts: Sequence[tuple[bytes, Sequence[int]]], target: Path) -> None:
    """Write one PDF at ``target`` from the PDFs ``parts``, each (bytes, the page index of
    each of its pages; a part without pages is skipped, its bytes are empty): the pages in
    index order; the document information (title, creator) is the first part's."""
    from pypdf import PdfReader, PdfWriter

    parts = [part for part in parts if part[1]]  # a process that drew no page wrote no PDF
    readers = [PdfReader(io.BytesIO(data)) for data, _ in parts]
    where = {i: (r, k) for r, (_, indices) in enumerate(parts) for k, i in enumerate(indices)}
    writer = PdfWriter()
    for i in sorted(where):
        r, k = where[i]
        writer.add_page(readers[r].pages[k])
    info = readers[0].metadata
    if info:
        writer.add_metadata({key: str(value) for key, value in info.items()})
    with open(target, "wb") as fh:
        writer.write(fh)


def _close(pages: Sequence[Any]) -> None:
    for page in pages:
        if isinstance(page, plt.Figure):
            plt.close(page)
