"""matplotlib as rlfd draws with it: the Agg backend (no display), text never read as
mathtext (:data:`TEXT_RC`), without the docstrings
matplotlib builds at import for each artist class's ``set()``, and without executing
fontTools' font subsetter until it is used.

Import this module before any other matplotlib module (each drawing module of
``rlfd_cli.report`` does, first, behind ``# isort: split``). When ``matplotlib.artist`` is
first imported, every Artist subclass defined after it (lines, patches, text, axes, ... about
100 classes) lists all its settable properties in its ``set()`` docstring by inspecting
every setter's docstring (``matplotlib.artist.kwdoc``): about 0.2 s of CPU on each start of
rlfd, for help text nobody reads in a CLI. Here ``kwdoc`` returns one line instead, before
those classes exist. Only docstrings change: ``set()``'s signature, and drawing, are as
before. With a matplotlib already imported (e.g. by a test) this does nothing.

matplotlib's PDF backend imports ``fontTools.subset`` at import (with ``fontTools.ttLib``'s
table classes and ``fontTools.varLib``: about 0.1 s of CPU), but uses it only to embed a
TrueType font as Type 42 (``pdf.fonttype`` 42). rlfd's pages embed at most a few glyphs of
DejaVu Sans, as Type 3 (matplotlib's default, without fontTools: report/pdf_text.py), so
the module is loaded lazily (``importlib.util.LazyLoader``): it is executed on first use of
any of its attributes, and never otherwise.
"""

from __future__ import annotations

import importlib.util
import sys
from typing import TYPE_CHECKING, Any

import matplotlib

if TYPE_CHECKING:
    from matplotlib.typing import RcKeyType


def _import_lazily(name: str) -> None:
    """Put module ``name`` in sys.modules (and on its package) unexecuted: it runs on first
    use of an attribute (LazyLoader). Nothing changes when it is already imported or absent."""
    if name in sys.modules:
        return
    try:
        spec = importlib.util.find_spec(name)
    except ModuleNotFoundError:  # its package is absent: whoever imports it will say so
        return
    if spec is None or spec.loader is None:
        return
    spec.loader = importlib.util.LazyLoader(spec.loader)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    package, _, child = name.rpartition(".")
    setattr(sys.modules[package], child, module)


matplotlib.use("Agg")
#: rlfd draws text as written: a "$" in a note, a file name, an id or any string from a
#: session is a dollar sign, never the start of matplotlib mathtext ("Paid $20 and $5" drew
#: "20 and" in italics, "S_$x^2$.h5" a superscript). rlfd's own labels use no mathtext (its
#: log-scale ticks are plain numbers: check_figure.py); set here, before any text is made.
TEXT_RC: dict[RcKeyType, Any] = {"text.parse_math": False}
matplotlib.rcParams.update(TEXT_RC)
if "matplotlib.lines" not in sys.modules:  # the artist classes are not built yet
    import matplotlib.artist

    def _short_kwdoc(artist: object) -> str:
        """What ``set()``'s docstring lists: a pointer to the setters (see the module)."""
        return "Properties: see the set_* methods."

    matplotlib.artist.kwdoc = _short_kwdoc  # type: ignore[assignment]
_import_lazily("fontTools.subset")  # before matplotlib.backends.backend_pdf (see above)
