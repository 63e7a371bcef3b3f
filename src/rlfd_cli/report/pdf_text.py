"""The report's PDF text in the PDF core fonts (Helvetica, Times, Courier), which every PDF
viewer has built in: matplotlib's default embeds a subset of DejaVu Sans and lays each
string out glyph by glyph twice (to measure it, then to draw it, about 13 000 characters a
report), which was half of the time a page took to save. A string set in a core font is
measured from the font's AFM widths and written as one PDF text operator.

Only the glyphs change: the same strings at the same positions, sizes, weights and colours.
Characters the core fonts' WinAnsi encoding lacks (e.g. Greek, the minus sign U+2212, the
prime U+2032, ≈) are drawn in the TrueType font matplotlib would have used, as a run of
their own within the string, so no character is ever replaced. The core fonts are drawn
without kerning, and measured so (a string's width is the sum of its glyphs' advances), so
that centred and right-aligned text sits where it is drawn.

Used through ``fig.savefig(pdf, format="pdf", backend=BACKEND)`` (save_pages); nothing here
changes matplotlib's global state.
"""

from __future__ import annotations

import re
from functools import cache, lru_cache
from pathlib import Path
from typing import Any, NamedTuple

from matplotlib import cbook
from matplotlib.backends.backend_mixed import MixedModeRenderer
from matplotlib.backends.backend_pdf import (
    FigureCanvasPdf,
    Name,
    Op,
    PdfFile,
    PdfPages,
    RendererPdf,
)
from matplotlib.font_manager import FontProperties

#: savefig's ``backend`` for the report's pages (this module's FigureCanvas).
BACKEND = f"module://{__name__}"

_CORE_DIR = Path(cbook._get_data_path("fonts/pdfcorefonts"))
#: The core font of a family class, by (bold, slanted).
_CORE = {
    "sans": {(False, False): "Helvetica", (True, False): "Helvetica-Bold",
             (False, True): "Helvetica-Oblique", (True, True): "Helvetica-BoldOblique"},
    "serif": {(False, False): "Times-Roman", (True, False): "Times-Bold",
              (False, True): "Times-Italic", (True, True): "Times-BoldItalic"},
    "mono": {(False, False): "Courier", (True, False): "Courier-Bold",
             (False, True): "Courier-Oblique", (True, True): "Courier-BoldOblique"},
}
_GENERIC = {"sans-serif": "sans", "sans": "sans", "serif": "serif", "monospace": "mono"}


class _CoreMetrics(NamedTuple):
    """What the report uses of an AFM file: its FontName, and each glyph's advance (1/1000
    em) and B field (four integers, as matplotlib's AFM reader keeps them), by glyph name."""

    font_name: str
    by_name: dict[str, tuple[float, tuple[int, ...]]]


@cache
def _read_afm(path: str) -> _CoreMetrics:
    """The FontName and character metrics of the AFM file ``path``, read once per process
    up to EndCharMetrics: the kerning pairs after it, most of the file, are not parsed
    (core fonts are drawn unkerned); matplotlib's AFM reader parsed all of it, about 10 ms
    a font."""
    font_name, by_name, in_metrics = "", {}, False
    with open(path, "rb") as fh:
        for raw in fh:
            line = raw.decode("latin-1").strip()
            if not in_metrics:
                if line.startswith("FontName "):
                    font_name = line.split(" ", 1)[1].strip()
                in_metrics = line.startswith("StartCharMetrics")
                continue
            if line.startswith("EndCharMetrics"):
                break
            fields = dict(part.strip().split(" ", 1) for part in line.split(";")
                          if part.strip())
            by_name[fields["N"]] = (float(fields["WX"].replace(",", ".")),
                                    tuple(int(float(v)) for v in fields["B"].split()))
    return _CoreMetrics(font_name, by_name)


def _afm(name: str) -> tuple[str, _CoreMetrics]:
    """(file path, metrics) of the core font ``name``."""
    path = str(_CORE_DIR / f"{name}.afm")
    return path, _read_afm(path)


def _core_name(prop: FontProperties) -> str:
    """The core font standing for ``prop``: its family class (the first family named
    that is a generic family; sans-serif otherwise), bold at weight >= 600, slanted when
    italic or oblique."""
    family = next((_GENERIC[f] for f in prop.get_family() if f in _GENERIC), "sans")
    weight = prop.get_weight()
    bold = (weight if isinstance(weight, int) else _WEIGHTS.get(weight, 400)) >= 600
    return _CORE[family][(bold, prop.get_style() != "normal")]


_WEIGHTS = {"ultralight": 100, "light": 200, "normal": 400, "regular": 400, "book": 400,
            "medium": 500, "roman": 500, "semibold": 600, "demibold": 600, "demi": 600,
            "bold": 700, "heavy": 800, "extra bold": 800, "black": 900}


#: A run of a string: (in the core font?, its text, and for a core run its advance, bottom
#: and top in 1/1000 em; zeros for a TrueType run, measured by the renderer).
Run = tuple[bool, str, float, float, float]


@cache
def _core_glyphs(name: str) -> dict[str, tuple[float, float, float]]:
    """(advance, bottom, top) in 1/1000 em of each character core font ``name`` shows
    (its WinAnsi encoding, i.e. cp1252, and a glyph of that name in its metrics)."""
    from matplotlib._mathtext_data import uni2type1

    metrics = _afm(name)[1].by_name
    glyphs = {}
    for code in range(32, 256):
        try:
            char = bytes([code]).decode("cp1252")
        except UnicodeDecodeError:
            continue
        found = metrics.get(uni2type1.get(ord(char), f"uni{ord(char):04X}"))
        if found is not None:
            width, (_, bottom, _, height) = found
            glyphs[char] = (float(width), float(bottom), float(bottom + height))
    return glyphs


@cache
def _run_pattern(name: str) -> tuple[re.Pattern[str], dict[str, float]]:
    """A pattern whose matches are the runs of a string (group 1: a run core font ``name``
    shows, else a run it cannot), and each shown character's advance (1/1000 em)."""
    glyphs = _core_glyphs(name)
    shown = "".join(re.escape(c) for c in sorted(glyphs))
    return (re.compile(f"([{shown}]+)|[^{shown}]+", re.DOTALL),
            {c: g[0] for c, g in glyphs.items()})


@lru_cache(maxsize=4096)
def _runs(s: str, name: str) -> tuple[Run, ...]:
    """``s`` split into runs in core font ``name`` and runs it cannot show (found by one
    regular expression, each core run's advance summed in C: a report sets about 13 000
    characters, and a loop over them in Python was a tenth of a first report's text)."""
    pattern, advances = _run_pattern(name)
    glyphs = _core_glyphs(name)
    runs: list[Run] = []
    for match in pattern.finditer(s):
        text = match.group()
        if match.group(1) is None:
            runs.append((False, text, 0.0, 0.0, 0.0))
            continue
        found = [glyphs[c] for c in set(text)]
        runs.append((True, text, float(sum(map(advances.__getitem__, text))),
                     min(0.0, *(g[1] for g in found)), max(0.0, *(g[2] for g in found))))
    return tuple(runs)


@lru_cache(maxsize=256)
def _line_metrics(files: tuple[str, ...], size: float) -> tuple[float, float, float] | None:
    """(ascent, descent, line gap) in points of the TrueType font ``files`` at ``size``:
    what matplotlib's Text computes for each line from the font's OS/2 (else hhea) table
    when the renderer gives none."""
    from matplotlib.font_manager import get_font

    font = get_font(list(files))
    head = font.get_sfnt_table("head")
    if head is None:
        return None
    scale = 1 / head["unitsPerEm"] * size * 72 / 72  # Text's own expression (dpi 72)
    os2 = font.get_sfnt_table("OS/2")
    if os2 is not None:
        return (os2["sTypoAscender"] * scale, -os2["sTypoDescender"] * scale,
                os2["sTypoLineGap"] * scale)
    hhea = font.get_sfnt_table("hhea")
    if hhea is not None:
        return hhea["ascent"] * scale, -hhea["descent"] * scale, hhea["lineGap"] * scale
    return None


@lru_cache(maxsize=256)
def _prop_line_metrics(prop: FontProperties) -> tuple[float, float, float] | None:
    """_line_metrics of the font files ``prop`` finds, once per font properties (keyed as
    matplotlib's own findfont cache keys them: by the properties' hash and equality)."""
    from matplotlib.font_manager import fontManager

    return _line_metrics(tuple(fontManager._find_fonts_by_props(prop)),
                         prop.get_size_in_points())


def _advance(font: Any, char: str) -> int:
    """The unhinted advance (1/65536 points) of ``char`` in ``font``; for a character that
    neither the font nor its fallbacks have (CJK, emoji, math letters in DejaVu Sans), that of
    the missing-glyph box matplotlib draws in its place (its load_char raises there)."""
    try:
        return int(font.load_char(ord(char)).linearHoriAdvance)
    except RuntimeError:
        return int(font.load_glyph(0).linearHoriAdvance)


class CoreTextRenderer(RendererPdf):
    """matplotlib's PDF renderer, with plain (not math) text set in the core fonts."""

    def _get_font_height_metrics(self, prop: FontProperties
                                 ) -> tuple[float | None, float | None, float | None]:
        """A line's minimum ascent and descent and the gap between lines (points): the
        TrueType font's, as matplotlib's Text finds them (so lines sit where they did),
        looked up once per font and size rather than for every text drawn."""
        found = _prop_line_metrics(prop)
        return found if found is not None else (None, None, None)

    def _other_metrics(self, text: str, prop: FontProperties) -> tuple[float, float, float]:
        """(advance, ascent, descent) in points of ``text`` in the TrueType font."""
        w, h, d = super().get_text_width_height_descent(text, prop, False)
        font = self._get_font_ttf(prop)
        advance = sum(_advance(font, c) for c in text) / 65536
        return max(advance, w), h - d, d

    def _measured_runs(self, s: str, prop: FontProperties
                       ) -> list[tuple[bool, str, tuple[float, float, float]]]:
        """Each run of ``s``: (core?, text, (advance, ascent, descent) in points)."""
        name, scale = _core_name(prop), prop.get_size_in_points() / 1000.0
        return [(core, text, (width * scale, top * scale, -bottom * scale) if core
                 else self._other_metrics(text, prop))
                for core, text, width, bottom, top in _runs(s, name)]

    def get_text_width_height_descent(self, s: str, prop: FontProperties,
                                      ismath: Any) -> tuple[float, float, float]:
        if ismath:
            return super().get_text_width_height_descent(s, prop, ismath)
        runs = self._measured_runs(s, prop)
        if not runs:
            return 0.0, 0.0, 0.0
        ascent = max(m[1] for _, _, m in runs)
        descent = max(m[2] for _, _, m in runs)
        return sum(m[0] for _, _, m in runs), ascent + descent, descent

    def draw_text(self, gc: Any, x: float, y: float, s: str, prop: FontProperties,
                  angle: float, ismath: Any = False, mtext: Any = None) -> None:
        if ismath or gc.get_url() is not None:
            super().draw_text(gc, x, y, s, prop, angle, ismath, mtext)
            return
        import math

        name, size = _core_name(prop), prop.get_size_in_points()
        cos, sin = math.cos(math.radians(angle)), math.sin(math.radians(angle))
        advance = 0.0
        for core, text, (width, _, _) in self._measured_runs(s, prop):
            at_x, at_y = x + advance * cos, y + advance * sin
            if core:
                self.check_gc(gc, gc._rgb)
                self.file.output(Op.begin_text, self.file.fontName(_afm(name)[0]), size,
                                 Op.selectfont)
                self._setup_textpos(at_x, at_y, angle)
                self.file.output(self.encode_string(text, 1), Op.show, Op.end_text)
            else:
                super().draw_text(gc, at_x, at_y, text, prop, angle, False, mtext)
            advance += width


class FigureCanvas(FigureCanvasPdf):
    """FigureCanvasPdf drawing with CoreTextRenderer."""

    def print_pdf(self, filename: Any, *, bbox_inches_restore: Any = None,
                  metadata: dict[str, Any] | None = None, **_other_renderers: Any) -> None:
        """FigureCanvasPdf.print_pdf with CoreTextRenderer: the next page of ``filename``
        when it is a PdfPages, else a one-page PDF (a path or file object; print_figure
        also draws into a BytesIO to measure a tight bounding box). print_figure's keywords
        for other renderers (dpi, facecolor, edgecolor, orientation) are unused, as
        FigureCanvasPdf leaves them."""
        dpi = self.figure.dpi  # of rasterised artists
        self.figure.dpi = 72  # PDF points
        width, height = self.figure.get_size_inches()
        pages = isinstance(filename, PdfPages)
        file = filename._ensure_file() if pages else PdfFile(filename, metadata=metadata)
        try:
            file.newPage(width, height)
            renderer = MixedModeRenderer(self.figure, width, height, dpi,
                                         CoreTextRenderer(file, dpi, height, width),
                                         bbox_inches_restore=bbox_inches_restore)
            self.figure.draw(renderer)  # type: ignore[arg-type]  # a proxy of a RendererPdf
            renderer.finalize()
            if not pages:
                file.finalize()
        finally:
            if pages:
                file.endStream()
            else:
                file.close()


def _afm_font_name(filename: str) -> str:
    """The FontName of the AFM file ``filename`` (read once per process: _read_afm)."""
    return _read_afm(filename).font_name


class CorePdfFile(PdfFile):
    """matplotlib's PdfFile, naming each core font from AFM metrics parsed once per process:
    PdfFile parses a core font's whole AFM file (widths, kerning pairs) in each PDF that
    uses it, to take only its name; four fonts in a report, about 0.05 s of every one."""

    def _write_afm_font(self, filename: Any) -> Any:
        """The font dictionary of a core font, as PdfFile writes it (Type 1, WinAnsi)."""
        fontdict = {"Type": Name("Font"), "Subtype": Name("Type1"),
                    "BaseFont": Name(_afm_font_name(str(filename))),
                    "Encoding": Name("WinAnsiEncoding")}
        fontdict_object = self.reserveObject("font dictionary")
        self.writeObject(fontdict_object, fontdict)
        return fontdict_object


class CorePdfPages(PdfPages):
    """PdfPages writing through CorePdfFile (the report's PDFs: report.pdf.save_pages)."""

    def _ensure_file(self) -> PdfFile:
        if self._file is None:
            self._file = CorePdfFile(self._filename, metadata=self._metadata)
        return self._file
