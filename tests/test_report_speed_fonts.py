"""The core-font text path's speed-ups keep what it computes: a string's runs (one regular
expression) are those of a character-by-character split, with the same advances and
extents; the metrics read from each core font's AFM file (up to its kerning pairs) are
matplotlib's; and the report's PDFs name the same core fonts as matplotlib's PdfFile, their
AFM files read once per process rather than in each PDF."""

from __future__ import annotations

import itertools
import re
from pathlib import Path

import numpy as np
import pytest

from rlfd_cli.report import mpl_setup  # noqa: F401  (as the report modules import it)

# isort: split
import matplotlib._afm
import matplotlib.pyplot as plt
from matplotlib.backends.backend_pdf import PdfPages

from rlfd_cli.report import pdf_text
from rlfd_cli.report.page_writer import save_pages

#: Characters the core fonts show, and some they do not (Greek, minus, prime, approx, a
#: newline, a tab, a CJK character, an emoji).
SHOWN = "abcXYZ 019.,;:-+()[]%/°±µ·×éü€"
NOT_SHOWN = "σΣ−′≈\n\t中🙂"


def _reference_runs(s: str, name: str) -> tuple:
    """Runs as the character-by-character split computes them."""
    glyphs = pdf_text._core_glyphs(name)
    runs = []
    for core, chars in itertools.groupby(s, key=lambda c: c in glyphs):
        text = "".join(chars)
        if core:
            found = [glyphs[c] for c in text]
            runs.append((True, text, sum(g[0] for g in found),
                         min(0.0, *(g[1] for g in found)), max(0.0, *(g[2] for g in found))))
        else:
            runs.append((False, text, 0.0, 0.0, 0.0))
    return tuple(runs)


@pytest.mark.parametrize("name", ["Helvetica", "Helvetica-BoldOblique", "Times-Roman",
                                  "Courier-Bold"])
def test_runs_are_those_of_a_character_split(name: str) -> None:
    rng = np.random.default_rng(7)
    alphabet = SHOWN + NOT_SHOWN
    strings = ["", "a", "σ", "F_N [N] ≈ −3.2σ", "t ≈ 2.5 s (90°)\nnext", "\\[]^-"]
    strings += ["".join(rng.choice(list(alphabet), size=int(rng.integers(1, 60))))
                for _ in range(300)]
    for s in strings:
        got = pdf_text._runs.__wrapped__(s, name)
        assert got == _reference_runs(s, name), s
        assert "".join(text for _, text, *_ in got) == s


def _core_font_names(path: Path) -> list[str]:
    data = path.read_bytes()
    return sorted(set(re.findall(rb"/Subtype /Type1 /BaseFont /([A-Za-z-]+)", data)))


def _page() -> plt.Figure:
    fig = plt.figure(figsize=(4, 3))
    fig.text(0.1, 0.5, "plain", fontsize=9)
    fig.text(0.1, 0.3, "bold", fontsize=9, weight="bold")
    fig.text(0.1, 0.1, "italic", fontsize=9, style="italic")
    return fig


def test_core_fonts_named_as_pdffile_names_them_and_parsed_once(tmp_path: Path,
                                                                 monkeypatch) -> None:
    ours = tmp_path / "ours.pdf"
    save_pages([_page], ours)
    theirs = tmp_path / "theirs.pdf"
    with PdfPages(theirs) as pages:  # matplotlib's own PdfFile, same canvas
        fig = _page()
        fig.savefig(pages, format="pdf", backend=pdf_text.BACKEND)
        plt.close(fig)
    assert _core_font_names(ours) == _core_font_names(theirs) == [
        b"Helvetica", b"Helvetica-Bold", b"Helvetica-Oblique"]

    parsed = []
    real_init = matplotlib._afm.AFM.__init__

    def counting(self, fh) -> None:
        parsed.append(fh)
        real_init(self, fh)

    monkeypatch.setattr(matplotlib._afm.AFM, "__init__", counting)
    save_pages([_page, _page], tmp_path / "again.pdf")
    assert parsed == []  # every font's metrics and name were parsed before, once
    assert _core_font_names(tmp_path / "again.pdf") == _core_font_names(theirs)


def test_core_font_metrics_are_matplotlibs_for_every_core_font() -> None:
    """The metrics read up to EndCharMetrics are what matplotlib's AFM reader finds: the
    FontName and every glyph's advance and box, for each of the 14 core fonts."""
    files = sorted(pdf_text._CORE_DIR.glob("*.afm"))
    assert len(files) == 14
    for path in files:
        with path.open("rb") as fh:
            theirs = matplotlib._afm.AFM(fh)
        ours = pdf_text._read_afm(str(path))
        assert ours.font_name == theirs.get_fontname()
        assert ours.by_name == {name: (m.width, tuple(m.bbox))
                                for name, m in theirs._metrics_by_name.items()}
