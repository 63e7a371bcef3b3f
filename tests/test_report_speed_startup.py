"""Report speed-ups of start-up and of the garbage collector: fontTools' subsetter is not
executed unless used (a fresh process writing a report never runs it), and a report's pages
are collected once each, with the automatic collection off while a page is drawn (restored
after, also on failure) and every saved page freed."""

from __future__ import annotations

import gc
import os
import subprocess
import sys
import weakref
from pathlib import Path

import pytest

from rlfd_cli.report import mpl_setup  # noqa: F401  (as the report modules import it)

# isort: split
import matplotlib.pyplot as plt

from rlfd_cli.report import page_writer

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_SESSION = ROOT / "sample_data" / "session.h5"


def test_a_fresh_report_never_executes_the_font_subsetter(tmp_path: Path) -> None:
    """A real process (matplotlib must not be imported yet) writes the sample's report: the
    subsetter's own imports (fontTools.varLib) never happen, and the module still works
    when it is used (its first attribute executes it)."""
    code = (
        "import sys; from pathlib import Path\n"
        "from rlfd_cli.workflow.reporting import session_report\n"
        "from rlfd_cli.report.pdf import write_pdf\n"
        f"doc, data = session_report(Path({str(SAMPLE_SESSION)!r}), None)\n"
        f"write_pdf(doc, data, Path({str(tmp_path / 'r.pdf')!r}))\n"
        "before = 'fontTools.varLib' in sys.modules\n"
        "import fontTools.subset\n"
        "works = callable(fontTools.subset.Subsetter)\n"
        "print(before, works, 'fontTools.varLib' in sys.modules)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True, env={**os.environ, "MPLBACKEND": "Agg"})
    assert done.stdout.split() == ["False", "True", "True"], done.stdout + done.stderr
    assert (tmp_path / "r.pdf").stat().st_size > 1000


def _page() -> plt.Figure:
    fig = plt.figure(figsize=(4, 3))
    ax = fig.add_axes((0.1, 0.1, 0.8, 0.8))
    for k in range(20):
        ax.plot([0, 1, 2], [k, k + 1, k], lw=0.5)
        ax.text(1, k, f"line {k}")
    return fig


@pytest.mark.parametrize("enabled", [True, False])
def test_pages_are_collected_once_each_and_freed(tmp_path: Path, enabled: bool) -> None:
    """Saving 3 pages runs exactly 3 collections (one per page, none automatic), frees
    every page's figure even when the caller had turned collection off, and leaves the
    collector as it found it."""
    alive: list[weakref.ref] = []

    def maker() -> plt.Figure:
        fig = _page()
        alive.append(weakref.ref(fig))
        return fig

    collections: list[int] = []

    def count(phase: str, info: dict) -> None:
        if phase == "start":
            collections.append(info["generation"])

    was = gc.isenabled()
    (gc.enable if enabled else gc.disable)()
    gc.callbacks.append(count)
    try:
        assert page_writer.save_pages([maker, maker, maker], tmp_path / "p.pdf") == 3
        assert gc.isenabled() is enabled
    finally:
        gc.callbacks.remove(count)
        (gc.enable if was else gc.disable)()
    assert collections == [page_writer.PAGE_COLLECTION] * 3
    assert len(alive) == 3 and all(ref() is None for ref in alive)


def test_the_collector_is_restored_when_a_page_fails(tmp_path: Path) -> None:
    def broken() -> plt.Figure:
        raise RuntimeError("drawing failed")

    assert gc.isenabled()
    with pytest.raises(RuntimeError, match="drawing failed"):
        page_writer.save_pages([_page, broken], tmp_path / "p.pdf")
    assert gc.isenabled()
    assert not (tmp_path / "p.pdf").exists()
