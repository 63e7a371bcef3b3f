"""matplotlib as rlfd draws with it: the Agg backend (no display), and without the
docstrings matplotlib builds at import for each artist class's ``set()``.

Import this module before any other matplotlib module (each drawing module of
``rlfd_cli.report`` does, first, behind ``# isort: split``). When ``matplotlib.artist`` is
first imported, every Artist subclass defined after it (lines, patches, text, axes, ... about
100 classes) lists all its settable properties in its ``set()`` docstring by inspecting
every setter's docstring (``matplotlib.artist.kwdoc``): about 0.2 s of CPU on each start of
rlfd, for help text nobody reads in a CLI. Here ``kwdoc`` returns one line instead, before
those classes exist. Only docstrings change: ``set()``'s signature, and drawing, are as
before. With a matplotlib already imported (e.g. by a test) this does nothing.
"""

from __future__ import annotations

import sys

import matplotlib

matplotlib.use("Agg")
if "matplotlib.lines" not in sys.modules:  # the artist classes are not built yet
    import matplotlib.artist

    def _short_kwdoc(artist: object) -> str:
        """What ``set()``'s docstring lists: a pointer to the setters (see the module)."""
        return "Properties: see the set_* methods."

    matplotlib.artist.kwdoc = _short_kwdoc  # type: ignore[assignment]
