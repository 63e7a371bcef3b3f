"""Saving a report's pages into one PDF, atomically, one page in memory at a time: each page
is drawn just before it is saved and closed after it. With two workers, a forked worker
(workflow.batch_pool) draws the later pages while this process draws the first ones, and the
two parts are joined into one PDF with pypdf: on two cores a report's pages take about half
the wall time. A worker that dies or fails leaves its pages to this process, which draws them
itself (a drawing bug is then raised here, as itself)."""

from __future__ import annotations

import gc
import io
import multiprocessing
import os
from collections.abc import Callable, Sequence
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
    """Where the worker's pages begin: the index that makes the longer of the two parts
    (this process's first pages plus the join, the worker's last pages) shortest, or
    ``len(costs)`` (no worker) when no split is shorter than drawing every page here."""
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
    left). ``footer`` adds each page's footer; ``workers`` >= 2: the later pages are drawn
    by a forked worker when that is expected to be quicker (split_point). Returns the count."""
    pending: list[Page | None] = list(pages)
    n = len(pending)
    cut = n
    if workers >= 2 and n >= 2 and can_fork():
        cut = split_point([page_cost(p) for p in pages])
    try:
        with atomic_path(path) as temp:
            if cut == n:
                draw_pages(pending, 0, n, temp, metadata, footer)
            else:
                _draw_in_two(pending, cut, temp, metadata, footer)
    finally:
        _close(pending)
    return n


def draw_pages(pending: list[Page | None], first: int, total: int, target: Path | BinaryIO,
               metadata: dict[str, str] | None, footer: Footer | None) -> None:
    """Draw ``pending`` (pages ``first + 1`` on, of ``total``) into the PDF ``target`` (a
    path or a binary file), each entry set to None once taken: nothing keeps a saved page
    alive. The automatic garbage collection is off meanwhile (PAGE_COLLECTION)."""
    current = None
    collecting = gc.isenabled()
    gc.disable()  # collected once per page instead (PAGE_COLLECTION)
    try:
        with CorePdfPages(target, metadata=metadata) as pdf:
            for i in range(len(pending)):
                page, pending[i] = pending[i], None
                assert page is not None
                current = page if isinstance(page, plt.Figure) else page()
                if footer is not None:
                    footer(current, first + i + 1, total)
                current.savefig(pdf, format="pdf", backend=TEXT_BACKEND)  # core fonts
                plt.close(current)
                current = None
                gc.collect(PAGE_COLLECTION)  # the closed page's artists (reference cycles)
    finally:
        _close([current])
        if collecting:
            gc.enable()


def _draw_in_two(pending: list[Page | None], cut: int, temp: Path,
                 metadata: dict[str, str] | None, footer: Footer | None) -> None:
    """Pages ``cut`` on drawn by a forked worker while this process draws the first ``cut``,
    then both parts joined into ``temp``. A stop (Ctrl-C) kills the worker at once."""
    from rlfd_cli.workflow.batch_pool import run_jobs

    n = len(pending)
    tail = pending[cut:]
    head, mine = io.BytesIO(), pending[:cut]

    def worker() -> bytes:  # in the forked worker: its copy of the tail's pages
        out = io.BytesIO()
        draw_pages(tail, cut, n, out, metadata, footer)
        return out.getvalue()

    mine_done: list[bool] = []

    def meanwhile() -> None:
        draw_pages(mine, 0, n, head, metadata, footer)
        mine_done.append(True)
        import pypdf  # noqa: F401  # for join_pdfs, while the worker is likely still drawing

    drawn: Any = None
    try:
        drawn = run_jobs(worker, [()], 1, meanwhile=meanwhile, finish_in_flight=False)[0]
    except Exception:
        if not mine_done:
            raise  # this process's own pages failed
        # the worker failed: its pages are drawn below, where the failure is raised as itself
    pending[:cut] = mine  # drawn (None), or the figures left for save_pages to close
    if not isinstance(drawn, bytes):  # failed, or a WorkerDied: the worker was killed
        out = io.BytesIO()
        draw_pages(tail, cut, n, out, metadata, footer)
        drawn = out.getvalue()
    pending[cut:] = [None] * (n - cut)
    join_pdfs([head.getvalue(), drawn], temp)


def join_pdfs(parts: Sequence[bytes], target: Path) -> None:
    """Write the PDFs ``parts`` as one PDF at ``target``, their pages in order; the document
    information (title, creator) is the first part's."""
    from pypdf import PdfReader, PdfWriter

    writer = PdfWriter(clone_from=PdfReader(io.BytesIO(parts[0])))
    for part in parts[1:]:
        writer.append(PdfReader(io.BytesIO(part)))
    with open(target, "wb") as fh:
        writer.write(fh)


def _close(pages: Sequence[Any]) -> None:
    for page in pages:
        if isinstance(page, plt.Figure):
            plt.close(page)
