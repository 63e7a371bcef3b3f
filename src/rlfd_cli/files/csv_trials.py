"""Demonstration trials from CSV files: one file per trial.

Format: a header row naming the columns, then one sample per row::

    t,x1,x2,f1,f2          # s, m, m, N, N  (f1,f2 optional, together)
    0.000,0.0500,0.0500,0.12,-0.03

Columns may come in any order; no other columns are allowed unless ``columns`` maps them
(:func:`parse_columns`). The delimiter is read from the header: ``,``, ``;`` or a tab. With
``;`` or a tab, decimal commas (``0,05``) are accepted too, as long as the file does not mix
them with decimal points. Header names may be quoted (``"x, mm"``, as spreadsheets and R
write them), and so may numbers (``"0.05"``). Positions may be given in mm or cm
(``units``); they are stored in m. Every value must be a finite number, time strictly
increasing. The file is streamed, so memory stays bounded: a trial longer than
:data:`MAX_SAMPLES` is refused as soon as the limit is passed.
"""

from __future__ import annotations

import csv
import hashlib
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rlfd_cli import bounds
from rlfd_cli.errors import InputError
from rlfd_cli.files.identity import register_input

MIN_SAMPLES = 10  # fewer cannot describe a movement (and gives no usable sample rate)
MAX_SAMPLES = 1_000_000  # 1000 s at 1 kHz: far beyond any reaching demonstration
MAX_BYTES = 256 * 1024 * 1024
MAX_ABS_POSITION = 5.0  # m: a planar rehabilitation workspace is well under 1 m
#: A row of 5 numbers is under 120 bytes, but a lab system's export may have hundreds of
#: columns (the unused ones left out with --columns NAME=-); the bound keeps memory and
#: messages bounded for a file that is not a CSV at all.
MAX_LINE_BYTES = 64 * 1024
SHOW = 40  # characters of a bad value or name shown in a message
MAX_TIME_STEP = 0.5  # s: a movement sampled below 2 Hz cannot be learnt (t in ms looks so)
#: s, the documented shortest time step: no handle is sampled above 1 MHz; smaller steps
#: are clock faults.
DOCUMENTED_MIN_TIME_STEP = 1e-6
#: How far below DOCUMENTED_MIN_TIME_STEP a step may be, relative to it: a time step is the
#: difference of two times written in decimal, each read to the nearest float64 (within half
#: an ulp, 1.1e-16 |t|), so a step written as exactly 1 us reads up to about 2.2e-16 |t| off
#: it (t = 0.000246 after 0.000245 reads as 0.99999999999997e-6 s apart). 1e-6 of the step
#: covers that for |t| up to 4500 s (longer than MAX_DURATION), and still refuses every step
#: really shorter than 1 us (0.999 us and below).
TIME_STEP_RTOL = 1e-6
#: s: the bound time steps are compared with, here and by the session reader (files.session).
MIN_TIME_STEP = DOCUMENTED_MIN_TIME_STEP * (1.0 - TIME_STEP_RTOL)
MAX_DURATION = 1000.0  # s: as MAX_SAMPLES at 1 kHz
MAX_ABS_FORCE = 1000.0  # N
REQUIRED = ("t", "x1", "x2")
OPTIONAL = ("f1", "f2")
IGNORE = "-"  # --columns NAME=- : a file column that is not read
#: Position units a CSV may use (--units: :class:`rlfd_cli.bounds.LengthUnit`), as the
#: divisor that gives m.
UNITS = {bounds.LengthUnit.M.value: 1.0, bounds.LengthUnit.CM.value: 100.0,
         bounds.LengthUnit.MM.value: 1000.0}
DELIMITERS = {",": "','", ";": "';'", "\t": "tab"}
_DECIMAL_COMMA = re.compile(r"^[+-]?\d*,\d+(?:[eE][+-]?\d+)?$|^[+-]?\d+,(?:[eE][+-]?\d+)?$")


@dataclass(frozen=True)
class Trial:
    """One demonstration: t (N,) s, position (N, 2) m, force (N, 2) N or None."""

    t: NDArray[np.float64]
    position: NDArray[np.float64]
    force: NDArray[np.float64] | None
    source: str
    sha256: str
    #: How the file was read: delimiter, decimal mark, units, the --columns mapping.
    reading: dict[str, Any] = field(default_factory=dict)

    @property
    def sample_rate_hz(self) -> float:
        return float(1.0 / np.median(np.diff(self.t)))


class _Decimal:
    """The decimal mark a ``;``- or tab-separated file uses, fixed by its first number with
    one: mixing ``0,5`` and ``0.5`` in one file is ambiguous and refused."""

    def __init__(self) -> None:
        self.mark: str | None = None
        self.line = 0

    def see(self, mark: str, name: str, text: str, path: Path, line_no: int) -> None:
        if self.mark is None:
            self.mark, self.line = mark, line_no
        elif mark != self.mark:
            words = {",": "decimal comma", ".": "decimal point"}
            raise InputError(
                f"column {name}: {_shown(text)} has a {words[mark]} but line {self.line} a "
                f"{words[self.mark]}: use one decimal mark in the whole file",
                path=path, line=line_no)


def parse_columns(text: str) -> dict[str, str]:
    """``--columns NAME=COLUMN,...``: the file's header NAME (case-insensitive) holds rlfd's
    COLUMN (t, x1, x2, f1, f2), or ``-`` to ignore it. E.g. ``time=t,x=x1,y=x2``; ``=-``
    ignores a column with an empty name (the index pandas' ``to_csv`` writes first)."""
    mapping: dict[str, str] = {}
    allowed = (*REQUIRED, *OPTIONAL, IGNORE)
    # Items are split as CSV fields, so a name holding a comma (or '=') can be quoted:
    # --columns '"x, mm"=x1,"y, mm"=x2'.
    items = _fields(text, ",", "--columns", None, None, strict=False)  # "x, mm"=x1
    if not text.strip():
        raise InputError("--columns: empty; give NAME=COLUMN,... (e.g. --columns "
                         "time=t,x=x1,y=x2)")
    for item in items:
        name, sep, column = (part.strip().lower() for part in item.rpartition("="))
        if not sep or (not name and column != IGNORE) or column not in allowed:
            raise InputError(f"--columns: {_shown(item.strip())} is not NAME=COLUMN with COLUMN "
                             f"one of {', '.join(allowed)} (e.g. --columns time=t,x=x1,y=x2)")
        if name in mapping:
            raise InputError(f"--columns: the file column {name!r} is mapped twice")
        if column != IGNORE and column in mapping.values():
            raise InputError(f"--columns: two file columns are mapped to {column!r}")
        mapping[name] = column
    return mapping


def _fields(text: str, delimiter: str, what: str, path: Path | None,
            line_no: int | None, strict: bool = True) -> list[str]:
    """``text`` split as one CSV record (quotes as spreadsheets write them; ``strict``: an
    unbalanced quote, or text after a closing one, is refused); a problem is an InputError
    naming ``what``."""
    if "\r" in text or "\n" in text:
        raise InputError(f"{what}: a line break inside a line (a carriage return alone ends "
                         "the lines of 'CSV (Macintosh)' files: save it with LF or CRLF line "
                         "endings)", path=path, line=line_no)
    try:
        return next(csv.reader([text], delimiter=delimiter, skipinitialspace=True,
                               strict=strict), [])
    except csv.Error as exc:
        raise InputError(f"{what}: {exc} (quotes must open and close a whole field)",
                         path=path, line=line_no) from None


def _shown(text: str) -> str:
    return repr(text if len(text) <= SHOW else text[: SHOW - 3] + "...")


def _delimiter(header: str, path: Path) -> str:
    """The header's delimiter: ``,``, ``;`` or a tab (only one of them may appear)."""
    found = [d for d in DELIMITERS if d in header]
    if len(found) > 1:
        shown = " and ".join(DELIMITERS[d] for d in found)
        raise InputError(f"header: both {shown} appear; separate the columns with one "
                         "delimiter (',', ';' or tab)", path=path, line=1)
    return found[0] if found else ","


def _is_number(text: str) -> bool:
    text = text.strip()
    if len(text) > 1 and text[0] == text[-1] == '"':
        text = text[1:-1].strip()
    if _DECIMAL_COMMA.match(text):
        text = text.replace(",", ".")
    try:
        float(text)
    except ValueError:
        return False
    return True


def _refuse_numbers_as_header(header: str, path: Path) -> None:
    """A first row of numbers (with any delimiter) is a file without its header."""
    for delimiter in (";", "\t", ","):
        if (delimiter in header or delimiter == ",") and all(
                _is_number(cell) for cell in header.split(delimiter)):
            raise InputError("the first row must be a header naming the columns (t,x1,x2 "
                             "and optionally f1,f2), but it holds numbers", path=path, line=1)


def _columns(fields: list[str], mapping: Mapping[str, str], path: Path) -> list[str]:
    """rlfd's column name for each file column (``-`` for one --columns ignores)."""
    given = [f.strip().lower() for f in fields]
    absent = [n for n in mapping if n not in given]
    if absent:
        raise InputError(f"header: no column {_shown(absent[0])} (named in --columns); the "
                         f"header has {_shown(','.join(given))}", path=path, line=1)
    names = [mapping.get(n, n) for n in given]
    unknown = [g for g, n in zip(given, names, strict=True)
               if n not in REQUIRED + OPTIONAL + (IGNORE,)]
    if unknown:
        unnamed = ("; a column with no name, e.g. the index pandas' to_csv writes first, is "
                   "left out with --columns '=-'" if not unknown[0] else "")
        raise InputError(
            f"header: unknown column {_shown(unknown[0])} (allowed: t,x1,x2 and optionally "
            f"f1,f2; map other names with --columns, e.g. --columns time=t,x=x1,y=x2{unnamed})",
            path=path, line=1,
        )
    seen: set[str] = set()
    for name in names:
        if name in seen and name != IGNORE:
            raise InputError(f"header: column {name!r} appears twice", path=path, line=1)
        seen.add(name)
    missing = [n for n in REQUIRED if n not in names]
    if missing:
        raise InputError(
            f"header: missing column {missing[0]!r} (need t,x1,x2; f1,f2 optional)",
            path=path, line=1,
        )
    if ("f1" in names) != ("f2" in names):
        raise InputError("header: f1 and f2 must be given together", path=path, line=1)
    return names


def read_trial_csv(path: str | Path, *, units: str = "m",
                   columns: Mapping[str, str] | None = None) -> Trial:
    """Parse and check one trial CSV; any problem raises InputError naming file and line.

    ``units`` is the unit of the position columns (m, cm or mm; stored in m); ``columns``
    maps the file's header names to rlfd's (:func:`parse_columns`)."""
    path = Path(path)
    units = bounds.choose("record", "--units", units)
    register_input(path)
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise InputError("CSV file not found", path=path) from None
    except OSError as exc:  # a symbolic-link loop, a permission problem
        raise InputError(f"cannot read CSV file: {exc.strerror}", path=path) from None
    if not path.is_file():
        raise InputError("not a regular file (expected a trial CSV)", path=path)
    if size > MAX_BYTES:
        raise InputError(f"{size} bytes is too large for one trial (limit {MAX_BYTES})", path=path)
    digest = hashlib.sha256()
    try:
        with path.open("rb") as handle:
            names, delimiter, rows, decimal = _read_rows(handle, path, digest, columns or {})
    except OSError as exc:
        raise InputError(f"cannot read CSV file: {exc.strerror}", path=path) from None
    if len(rows) < MIN_SAMPLES:
        raise InputError(
            f"only {len(rows)} samples: a trial needs at least {MIN_SAMPLES}", path=path
        )
    data = np.array(rows, dtype=float)
    kept = [name for name in names if name != IGNORE]
    cols = {name: data[:, i] for i, name in enumerate(kept)}
    t = cols["t"]
    _check_time(t, path)
    position = np.column_stack([cols["x1"], cols["x2"]])
    if units != "m":
        position = position / UNITS[units]
    _check_range(position, MAX_ABS_POSITION, "x", "m", path,
                 hint=f" (read in {units}){unit_hint(position * UNITS[units], units)}")
    force = None
    if "f1" in cols:
        force = np.column_stack([cols["f1"], cols["f2"]])
        _check_range(force, MAX_ABS_FORCE, "f", "N", path, hint="")
    reading = {"delimiter": DELIMITERS[delimiter].strip("'"), "decimal": decimal or ".",
               "units": units, "columns": dict(columns or {})}
    return Trial(t=t, position=position, force=force, source=path.name,
                 sha256=digest.hexdigest(), reading=reading)


def _read_rows(handle: Any, path: Path, digest: Any, mapping: Mapping[str, str],
               ) -> tuple[list[str], str, list[list[float]], str | None]:
    """Stream the file: (column names, delimiter, rows of numbers, decimal mark)."""
    header_raw = _line(handle, path, 1)
    digest.update(header_raw)
    header = _decode(header_raw, path, 1).lstrip("\ufeff").strip()
    if not header:
        if not header_raw:
            raise InputError("empty file: expected a header row t,x1,x2[,f1,f2]", path=path)
        raise InputError("first line is blank: expected a header row t,x1,x2[,f1,f2]",
                         path=path, line=1)
    _refuse_numbers_as_header(header, path)
    # The delimiter is the one outside quoted names; the names are read as CSV fields.
    delimiter = _delimiter(re.sub(r'"[^"]*"', "", header), path)
    names = _columns(_fields(header, delimiter, "header", path, 1), mapping, path)
    decimal = None if delimiter == "," else _Decimal()
    rows: list[list[float]] = []
    line_no = 1
    while raw := _line(handle, path, line_no + 1):
        line_no += 1
        digest.update(raw)
        text = _decode(raw, path, line_no).strip(" \r\n" if delimiter == "\t" else None)
        if not text:
            continue
        rows.append(_row(text, names, delimiter, decimal, path, line_no))
        if len(rows) > MAX_SAMPLES:
            raise InputError(
                f"more than {MAX_SAMPLES} samples: too long for one trial "
                "(split the recording or decimate it)", path=path, line=line_no,
            )
    return names, delimiter, rows, decimal.mark if decimal else None


def _check_time(t: NDArray, path: Path) -> None:
    """Strictly increasing, steps of at least MIN_TIME_STEP, in seconds (not ms)."""
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        after, before = _distinct(float(t[i]), float(t[i - 1]))
        raise InputError(
            f"column t: time must increase strictly (t = {after} s after {before} s)",
            path=path, line=data_line(path, i),
        )
    steps = np.diff(t)
    if steps.min() < MIN_TIME_STEP:
        i = int(np.argmin(steps)) + 1
        after, before = _distinct(float(t[i]), float(t[i - 1]))
        raise InputError(
            f"column t: samples {float(steps[i - 1]):.3g} s apart (t = {after} s after "
            f"{before} s); time steps must be at least {DOCUMENTED_MIN_TIME_STEP:g} s "
            "(sampling at most 1 MHz)", path=path, line=data_line(path, i))
    step = float(np.median(steps))
    if step > MAX_TIME_STEP:
        raise InputError(f"column t: samples are {step:g} s apart (below "
                         f"{1 / MAX_TIME_STEP:g} Hz); is t in milliseconds? t must be in "
                         "seconds", path=path)
    if t[-1] - t[0] > MAX_DURATION:
        raise InputError(f"column t: the trial lasts {t[-1] - t[0]:g} s, longer than "
                         f"{MAX_DURATION:g} s; t must be in seconds", path=path)


def _distinct(a: float, b: float) -> tuple[str, str]:
    """``a`` and ``b`` with as few significant digits (6 or more) as tell them apart."""
    for digits in range(6, 18):
        shown = f"{a:.{digits}g}", f"{b:.{digits}g}"
        if shown[0] != shown[1]:
            return shown
    return repr(a), repr(b)


def _line(handle: Any, path: Path, line_no: int) -> bytes:
    """The next line, refused if longer than MAX_LINE_BYTES (bounded memory and messages)."""
    raw = handle.readline(MAX_LINE_BYTES + 1)
    if b"\r" in raw.rstrip(b"\r\n"):
        raise InputError("lines end in a carriage return alone (as 'CSV (Macintosh)' files "
                         "do): save it with LF or CRLF line endings", path=path, line=line_no)
    if len(raw) > MAX_LINE_BYTES and not raw.endswith(b"\n"):
        raise InputError(f"line longer than {MAX_LINE_BYTES} bytes: not a trial CSV row",
                         path=path, line=line_no)
    if b"\x00" in raw:
        raise InputError("contains NUL bytes: not a text file", path=path, line=line_no)
    return raw


def _decode(raw: bytes, path: Path, line_no: int) -> str:
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        raise InputError("not valid UTF-8 text", path=path, line=line_no) from None


def _row(text: str, names: list[str], delimiter: str, decimal: _Decimal | None, path: Path,
         line_no: int) -> list[float]:
    # A row with quotes (a quoted number, or a text column --columns ignores that holds
    # the delimiter) is read as CSV fields; the plain rows of numbers are simply split.
    fields = (_fields(text, delimiter, "row", path, line_no) if '"' in text or "\r" in text
              else text.split(delimiter))
    if len(fields) != len(names):
        raise InputError(f"{len(fields)} values but the header has {len(names)} columns"
                         f"{_count_hint(text, delimiter, len(fields), len(names))}",
                         path=path, line=line_no)
    values = []
    for name, cell in zip(names, fields, strict=True):
        if name != IGNORE:
            values.append(_number(cell.strip(), name, decimal, path, line_no))
    return values


def _count_hint(text: str, delimiter: str, got: int, want: int) -> str:
    """Why a row may have the wrong number of values: another delimiter, decimal commas."""
    if delimiter == "," and got > want and ";" not in text and "\t" not in text:
        return (" (decimal commas? with decimal commas, separate the columns with ';' or "
                "a tab)")
    others = [DELIMITERS[d] for d in DELIMITERS if d != delimiter and d in text]
    if others:
        return (f" (the header separates columns with {DELIMITERS[delimiter]}, this row "
                f"with {others[0]}: use one delimiter)")
    return ""


def _number(cell: str, name: str, decimal: _Decimal | None, path: Path, line_no: int) -> float:
    """One finite number; with ``decimal`` (a ';' or tab file) a decimal comma is read too."""
    text = cell
    try:
        if "_" in cell:  # float() reads "0_5" as 5.0: digit grouping is not a number here
            raise ValueError(cell)
        if decimal is not None and ("," in cell or "." in cell):
            if "," in cell:
                if not _DECIMAL_COMMA.match(cell):
                    raise ValueError(cell)
                text = cell.replace(",", ".")
            decimal.see("," if "," in cell else ".", name, cell, path, line_no)
        value = float(text)
    except ValueError:
        shown = _shown(cell) if cell else "'(empty)'"
        hint = ""
        if decimal is None and _DECIMAL_COMMA.match(cell):  # quoted in a ','-file
            hint = (" (a decimal comma? with decimal commas, separate the columns with ';' or "
                    "a tab)")
        raise InputError(
            f"column {name}: {shown} is not a number{hint}", path=path, line=line_no
        ) from None
    if not math.isfinite(value):
        raise InputError(f"column {name}: {_shown(cell)} is not finite", path=path,
                         line=line_no)
    return value


def data_line(path: Path, sample_index: int) -> int | None:
    """File line of the sample at ``sample_index`` (skipping blank lines), for messages."""
    with path.open("rb") as handle:
        handle.readline()
        seen = -1
        for line_no, raw in enumerate(handle, start=2):
            if raw.strip():
                seen += 1
                if seen == sample_index:
                    return line_no
    return None


def unit_hint(raw: NDArray, units: str) -> str:
    """What other --units would make the file's raw position numbers ``raw`` (N, 2) lie
    within +-MAX_ABS_POSITION m, without picking one: a cm file read as mm fits as well as
    a mm file, so only the task's workspace can tell (``rlfd record --task``)."""
    fitting = [u for u in UNITS if u != units
               and float(np.max(np.abs(raw))) / UNITS[u] <= MAX_ABS_POSITION]
    if not fitting:
        return ""
    spans = "; ".join(f"in {u} x1 spans {raw[:, 0].min() / UNITS[u]:.3g}..."
                      f"{raw[:, 0].max() / UNITS[u]:.3g} m" for u in fitting)
    return (f": if the file is in {' or '.join(fitting)}, give --units with --task, which "
            f"checks the positions against the task's workspace ({spans})")


def _check_range(values: NDArray, limit: float, prefix: str, unit: str, path: Path,
                 hint: str) -> None:
    worst = np.unravel_index(int(np.argmax(np.abs(values))), values.shape)
    value = float(values[worst])
    if abs(value) > limit:
        raise InputError(
            f"column {prefix}{worst[1] + 1}: {value:g} {unit} is outside +-{limit:g} {unit}{hint}",
            path=path, line=data_line(path, int(worst[0])),
        )


def trial_csv_text(t: NDArray, position: NDArray, force: NDArray | None) -> str:
    """A trial in the CSV format :func:`read_trial_csv` reads, every value written exactly
    (shortest repr that reads back to the same float64: up to 17 significant digits), so
    times on an epoch clock stay distinct and the export imports back bit for bit."""
    columns = [t[:, None], position] + ([force] if force is not None else [])
    header = "t,x1,x2" + (",f1,f2" if force is not None else "")
    rows = np.hstack(columns)
    lines = [header] + [",".join(repr(float(v)) for v in row) for row in rows]
    return "\n".join(lines) + "\n"
