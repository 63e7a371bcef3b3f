"""Demonstration trials from CSV files: one file per trial.

Format: a header row naming the columns, then one sample per row::

    t,x1,x2,f1,f2          # s, m, m, N, N  (f1,f2 optional, together)
    0.000,0.0500,0.0500,0.12,-0.03

Columns may come in any order; no other columns are allowed. Every value must be a finite
number, time strictly increasing. The file is streamed, so memory stays bounded: a trial
longer than :data:`MAX_SAMPLES` is refused as soon as the limit is passed.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rlfd_cli.errors import InputError
from rlfd_cli.files.identity import register_input

MIN_SAMPLES = 10  # fewer cannot describe a movement (and gives no usable sample rate)
MAX_SAMPLES = 1_000_000  # 1000 s at 1 kHz: far beyond any reaching demonstration
MAX_BYTES = 256 * 1024 * 1024
MAX_ABS_POSITION = 5.0  # m: a planar rehabilitation workspace is well under 1 m
MAX_LINE_BYTES = 1024  # a row of 5 numbers is under 120 bytes; the header under 30
SHOW = 40  # characters of a bad value or name shown in a message
MAX_TIME_STEP = 0.5  # s: a movement sampled below 2 Hz cannot be learnt (t in ms looks so)
MIN_TIME_STEP = 1e-6  # s: no handle is sampled above 1 MHz; smaller steps are clock faults
MAX_DURATION = 1000.0  # s: as MAX_SAMPLES at 1 kHz
MAX_ABS_FORCE = 1000.0  # N
REQUIRED = ("t", "x1", "x2")
OPTIONAL = ("f1", "f2")


@dataclass(frozen=True)
class Trial:
    """One demonstration: t (N,) s, position (N, 2) m, force (N, 2) N or None."""

    t: NDArray[np.float64]
    position: NDArray[np.float64]
    force: NDArray[np.float64] | None
    source: str
    sha256: str

    @property
    def sample_rate_hz(self) -> float:
        return float(1.0 / np.median(np.diff(self.t)))


def _shown(text: str) -> str:
    return repr(text if len(text) <= SHOW else text[: SHOW - 3] + "...")


def _columns(header: str, path: Path) -> list[str]:
    names = [name.strip().lower() for name in header.lstrip("\ufeff").split(",")]
    unknown = [n for n in names if n not in REQUIRED + OPTIONAL]
    if unknown:
        raise InputError(
            f"header: unknown column {_shown(unknown[0])} (allowed: t,x1,x2 and optionally "
            "f1,f2)", path=path, line=1,
        )
    seen: set[str] = set()
    for name in names:
        if name in seen:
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


def read_trial_csv(path: str | Path) -> Trial:
    """Parse and check one trial CSV; any problem raises InputError naming file and line."""
    path = Path(path)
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
    rows: list[list[float]] = []
    try:
        with path.open("rb") as handle:
            header_raw = _line(handle, path, 1)
            digest.update(header_raw)
            header = _decode(header_raw, path, 1).strip()
            if not header:
                if not header_raw:
                    raise InputError("empty file: expected a header row t,x1,x2[,f1,f2]",
                                     path=path)
                raise InputError("first line is blank: expected a header row t,x1,x2[,f1,f2]",
                                 path=path, line=1)
            names = _columns(header, path)
            width = len(names)
            line_no = 1
            while raw := _line(handle, path, line_no + 1):
                line_no += 1
                digest.update(raw)
                text = _decode(raw, path, line_no).strip()
                if not text:
                    continue
                rows.append(_row(text, names, width, path, line_no))
                if len(rows) > MAX_SAMPLES:
                    raise InputError(
                        f"more than {MAX_SAMPLES} samples: too long for one trial "
                        "(split the recording or decimate it)", path=path, line=line_no,
                    )
    except OSError as exc:
        raise InputError(f"cannot read CSV file: {exc.strerror}", path=path) from None
    if len(rows) < MIN_SAMPLES:
        raise InputError(
            f"only {len(rows)} samples: a trial needs at least {MIN_SAMPLES}", path=path
        )
    data = np.array(rows, dtype=float)
    columns = {name: data[:, i] for i, name in enumerate(names)}
    t = columns["t"]
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise InputError(
            f"column t: time must increase strictly (t = {t[i]:g} s after {t[i - 1]:g} s)",
            path=path, line=_data_line(path, i),
        )
    steps = np.diff(t)
    if steps.min() < MIN_TIME_STEP:
        i = int(np.argmin(steps)) + 1
        raise InputError(
            f"column t: samples {steps[i - 1]:.3g} s apart (t = {t[i]!r} s after {t[i - 1]!r} s);"
            f" time steps must be at least {MIN_TIME_STEP:g} s (sampling at most 1 MHz)",
            path=path, line=_data_line(path, i))
    step = float(np.median(steps))
    if step > MAX_TIME_STEP:
        raise InputError(f"column t: samples are {step:g} s apart (below "
                         f"{1 / MAX_TIME_STEP:g} Hz); is t in milliseconds? t must be in "
                         "seconds", path=path)
    if t[-1] - t[0] > MAX_DURATION:
        raise InputError(f"column t: the trial lasts {t[-1] - t[0]:g} s, longer than "
                         f"{MAX_DURATION:g} s; t must be in seconds", path=path)
    position = np.column_stack([columns["x1"], columns["x2"]])
    _check_range(position, MAX_ABS_POSITION, "x", "m", path,
                 hint="; positions must be in metres, not millimetres")
    force = None
    if "f1" in columns:
        force = np.column_stack([columns["f1"], columns["f2"]])
        _check_range(force, MAX_ABS_FORCE, "f", "N", path, hint="")
    return Trial(t=t, position=position, force=force, source=path.name, sha256=digest.hexdigest())


def _line(handle: Any, path: Path, line_no: int) -> bytes:
    """The next line, refused if longer than MAX_LINE_BYTES (bounded memory and messages)."""
    raw = handle.readline(MAX_LINE_BYTES + 1)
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


def _row(text: str, names: list[str], width: int, path: Path, line_no: int) -> list[float]:
    fields = text.split(",")
    if len(fields) != width:
        raise InputError(
            f"{len(fields)} values but the header has {width} columns", path=path, line=line_no
        )
    values = []
    for name, field in zip(names, fields, strict=True):
        field = field.strip()
        try:
            if "_" in field:  # float() reads "0_5" as 5.0: digit grouping is not a number here
                raise ValueError(field)
            value = float(field)
        except ValueError:
            shown = _shown(field) if field else "'(empty)'"
            raise InputError(
                f"column {name}: {shown} is not a number", path=path, line=line_no
            ) from None
        if not math.isfinite(value):
            raise InputError(f"column {name}: {_shown(field)} is not finite", path=path,
                             line=line_no)
        values.append(value)
    return values


def _data_line(path: Path, sample_index: int) -> int | None:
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


def _check_range(values: NDArray, limit: float, prefix: str, unit: str, path: Path,
                 hint: str) -> None:
    worst = np.unravel_index(int(np.argmax(np.abs(values))), values.shape)
    value = float(values[worst])
    if abs(value) > limit:
        raise InputError(
            f"column {prefix}{worst[1] + 1}: {value:g} {unit} is outside +-{limit:g} {unit}{hint}",
            path=path, line=_data_line(path, int(worst[0])),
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
