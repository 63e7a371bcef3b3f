"""Reading the PDFs rlfd writes, with Python packages from the test extra (pypdf for page
count and text, pypdfium2 for rendering), so that the report tests run on a fresh machine
without system tools such as poppler-utils."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def pdf_pages(path: Path) -> int:
    """Page count (fails the test if the PDF does not parse)."""
    import pypdf

    return len(pypdf.PdfReader(str(path)).pages)


def pdf_page_texts(path: Path) -> list[str]:
    """The text of each page, laid out as on the page (like ``pdftotext -layout``)."""
    import pypdf

    return [page.extract_text(extraction_mode="layout")
            for page in pypdf.PdfReader(str(path)).pages]


def pdf_page_texts_drawn(path: Path) -> list[str]:
    """The text of each page in the order it was drawn (pypdfium2), whitespace collapsed:
    a text that two columns share row by row reads out whole, unlike ``pdf_page_texts``."""
    import re

    import pypdfium2 as pdfium

    document = pdfium.PdfDocument(str(path))
    try:
        return [re.sub(r"\s+", " ", page.get_textpage().get_text_range()).strip()
                for page in document]
    finally:
        document.close()


def pdf_text(path: Path) -> str:
    """The whole document's text, pages separated by form feeds."""
    return "\f".join(pdf_page_texts(path))


def render_pages(path: Path, dpi: float = 50) -> list[np.ndarray]:
    """Each page as an RGB array (h, w, 3) of floats in [0, 1]."""
    import pypdfium2 as pdfium

    document = pdfium.PdfDocument(str(path))
    try:
        return [np.asarray(page.render(scale=dpi / 72).to_pil().convert("RGB"),
                           dtype=float) / 255.0 for page in document]
    finally:
        document.close()
