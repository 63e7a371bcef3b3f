"""Warnings and library log messages as rlfd diagnostics: one clean line each, on stderr.

Python warnings (numpy's RuntimeWarnings, matplotlib's UserWarnings) print with their source
file and line; matplotlib logs through ``logging``, which with no handler prints raw text
(e.g. "Could not save font_manager cache" when the cache cannot be written, under a file
size limit or a read-only home). After :func:`install`:

* a warning prints as ``warning: <its first line>``, once per distinct text (with
  ``--debug``: Python's own format, with the source);
* matplotlib's figure-count and missing-glyph warnings, which tell a user nothing, are
  dropped;
* library log records below ERROR are dropped, and matplotlib keeps its font cache in a
  writable folder of its own when the default one cannot be used.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import tempfile
import warnings
from pathlib import Path
from typing import Any

IGNORED = (
    r"More than \d+ figures have been opened",
    r"Glyph \d+ .*missing from (current )?font",
    r"Matplotlib is currently using agg",
)
_seen: set[str] = set()


def _one_line(message: Any, category: type[Warning], filename: str, lineno: int,
              file: Any = None, line: str | None = None) -> None:
    text = (str(message).strip().splitlines() or [category.__name__])[0][:300]
    if text in _seen:
        return
    _seen.add(text)
    stream = file or sys.stderr
    with contextlib.suppress(OSError, ValueError):
        stream.write(f"warning: {text}\n")


def _config_dir_usable(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(path, os.W_OK | os.X_OK)


def _matplotlib_cache() -> None:
    if os.environ.get("MPLCONFIGDIR"):
        return
    default = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "matplotlib"
    if not _config_dir_usable(default):
        private = Path(tempfile.gettempdir()) / f"rlfd-matplotlib-{os.getuid()}"
        if _config_dir_usable(private):
            os.environ["MPLCONFIGDIR"] = str(private)


def install(*, debug: bool = False) -> None:
    """Route warnings and library log records as described in the module docstring."""
    for pattern in IGNORED:
        warnings.filterwarnings("ignore", message=pattern)
    if not debug:
        warnings.showwarning = _one_line
        for name in ("matplotlib", "PIL", "h5py", "fontTools"):
            logger = logging.getLogger(name)
            logger.addHandler(logging.NullHandler())
            logger.setLevel(logging.ERROR)
            logger.propagate = False
    _matplotlib_cache()
