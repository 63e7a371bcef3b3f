"""The report's PDF text in the PDF core fonts (report/pdf_text.py): the same strings as
matplotlib's own PDF text, measured as they are drawn (a right-aligned string ends at its
anchor; a core-font string is as wide as its AFM advances, read here from the AFM file
itself), characters the core fonts lack kept in the TrueType font, the core fonts chosen
by weight, style and family, and no font program embedded when none is needed."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import pytest
from matplotlib.backends.backend_pdf import PdfPages

from rlfd_cli.report import pdf
from rlfd_cli.report.pdf_text import BACKEND
from rlfd_cli.workflow.reporting import session_report

ROOT = Path(__file__).resolve().parents[1]
AFM_DIR = Path(matplotlib.get_data_path()) / "fonts" / "pdfcorefonts"
PAGE_W, PAGE_H = 6.0, 3.0  # inches
SIZE = 10.0  # points
ANCHOR = 0.8  # figure fraction


def _afm_widths(name: str) -> dict[str, float]:
    """Glyph name -> advance (1/1000 em), parsed from the AFM file's "C c ; WX w ; N n"
    lines (independently of matplotlib's AFM reader)."""
    widths = {}
    for line in (AFM_DIR / f"{name}.afm").read_text("latin-1").splitlines():
        found = re.match(r"C\s+-?\d+\s*;\s*WX\s+(\d+)\s*;\s*N\s+(\S+)", line)
        if found:
            widths[found.group(2)] = float(found.group(1))
    return widths


# ASCII glyph names of the strings measured below
NAMES = {"W": "W", "a": "a", "l": "l", " ": "space", "1": "one", "A": "A", "V": "V",
         "B": "B", "x": "x"}


def _save(fig: plt.Figure, path: Path) -> Path:
    with PdfPages(path) as pages:
        fig.savefig(pages, format="pdf", backend=BACKEND)
    plt.close(fig)
    return path


def _char_boxes(path: Path) -> list[list[tuple[str, tuple[float, ...]]]]:
    """Per line of page 1: (character, loose box (left, bottom, right, top) in points)."""
    import pypdfium2 as pdfium

    document = pdfium.PdfDocument(str(path))
    try:
        text = document[0].get_textpage()
        lines: list[list[tuple[str, tuple[float, ...]]]] = [[]]
        for i in range(text.count_chars()):
            char = text.get_text_range(i, 1)
            if char in "\r\n":
                if lines[-1]:
                    lines.append([])
                continue
            lines[-1].append((char, tuple(text.get_charbox(i, loose=True))))
        return [line for line in lines if line]
    finally:
        document.close()


STRINGS = ["Wall W1", "±2σ band of B′", "x −5 mm ≈ 3", "AVAW"]


def test_strings_are_kept_and_end_at_their_anchor(tmp_path: Path) -> None:
    fig = plt.figure(figsize=(PAGE_W, PAGE_H))
    for i, s in enumerate(STRINGS):
        fig.text(ANCHOR, 0.8 - 0.2 * i, s, ha="right", fontsize=SIZE)
    path = _save(fig, tmp_path / "t.pdf")
    lines = _char_boxes(path)
    assert ["".join(c for c, _ in line).replace(" ", "") for line in lines] == \
        [s.replace(" ", "") for s in STRINGS]  # every character, none replaced by '?'
    anchor = ANCHOR * PAGE_W * 72
    widths = _afm_widths("Helvetica")
    for s, line in zip(STRINGS, lines, strict=True):
        assert line[-1][1][2] == pytest.approx(anchor, abs=0.05), s  # measured as drawn
        if all(c in NAMES for c in s):  # core font only: the AFM advances, no kerning
            expected = sum(widths[NAMES[c]] for c in s) * SIZE / 1000
            assert anchor - line[0][1][0] == pytest.approx(expected, abs=0.05), s


def _font_names(path: Path) -> set[str]:
    import pypdf

    page = pypdf.PdfReader(str(path)).pages[0]
    fonts = page["/Resources"]["/Font"]
    return {str(fonts[key].get_object().get("/BaseFont", "Type3")) for key in fonts}


def test_core_fonts_by_weight_style_and_family(tmp_path: Path) -> None:
    fig = plt.figure(figsize=(PAGE_W, PAGE_H))
    fig.text(0.1, 0.8, "plain", fontsize=SIZE)
    fig.text(0.1, 0.6, "bold", fontsize=SIZE, weight="bold")
    fig.text(0.1, 0.4, "italic", fontsize=SIZE, style="italic")
    fig.text(0.1, 0.2, "mono", fontsize=SIZE, family="monospace")
    path = _save(fig, tmp_path / "f.pdf")
    assert _font_names(path) == {"/Helvetica", "/Helvetica-Bold", "/Helvetica-Oblique",
                                 "/Courier"}
    assert b"/FontFile" not in path.read_bytes()  # nothing embedded: viewers have them


def test_a_character_the_core_fonts_lack_comes_from_the_truetype_font(tmp_path: Path
                                                                       ) -> None:
    fig = plt.figure(figsize=(PAGE_W, PAGE_H))
    fig.text(0.1, 0.5, "3σ band", fontsize=SIZE)
    path = _save(fig, tmp_path / "s.pdf")
    names = _font_names(path)
    assert "/Helvetica" in names and len(names) == 2  # plus DejaVu Sans (Type 3) for σ


def test_report_pages_have_matplotlibs_own_text(tmp_path: Path) -> None:
    """Every page of the sample session's report: the same characters, in the same order,
    as with matplotlib's default PDF text (DejaVu Sans, embedded); spaces are left out of
    the comparison, since a text extractor infers some of them from glyph positions."""
    import pypdf

    session = tmp_path / "s.h5"
    shutil.copy(ROOT / "sample_data" / "session.h5", session)
    doc, data = session_report(session)
    texts = {}
    for backend in ("pdf", BACKEND):
        path = tmp_path / f"{backend.rsplit('.', 1)[-1]}.pdf"
        with PdfPages(path) as pages:
            for fig in pdf.report_pages(doc, data):
                fig.savefig(pages, format="pdf", backend=backend)
                plt.close(fig)
        texts[backend] = [re.sub(r"\s+", "", page.extract_text())
                          for page in pypdf.PdfReader(str(path)).pages]
    assert texts[BACKEND] == texts["pdf"]


@pytest.mark.parametrize(("size", "weight", "family"), [(7.5, "normal", "sans-serif"),
                                                         (10.0, "bold", "sans-serif"),
                                                         (13.0, "normal", "monospace"),
                                                         (9.0, "normal", "serif")])
def test_line_metrics_are_text_s_own(size: float, weight: str, family: str) -> None:
    """The renderer's cached line metrics place every line of a multi-line text exactly
    where matplotlib's Text places it when it looks them up itself (RendererPdf's hook
    returns none)."""
    import io

    from matplotlib.backends.backend_pdf import PdfFile, RendererPdf

    from rlfd_cli.report.pdf_text import CoreTextRenderer

    class TextLooksThemUp(CoreTextRenderer):
        _get_font_height_metrics = RendererPdf._get_font_height_metrics

    fig = plt.figure(figsize=(PAGE_W, PAGE_H))
    fig.dpi = 72  # as when saved to PDF
    text = fig.text(0.1, 0.5, "Line one\nline two gy\nthird σ", fontsize=size, weight=weight,
                    family=family)
    file = PdfFile(io.BytesIO())
    by_text = text._get_layout(TextLooksThemUp(file, 72, PAGE_H * 72, PAGE_W * 72))
    cached = text._get_layout(CoreTextRenderer(file, 72, PAGE_H * 72, PAGE_W * 72))
    plt.close(fig)
    assert cached[1] == by_text[1] and cached[0].bounds == by_text[0].bounds
