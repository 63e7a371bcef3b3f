"""Which entry of the layout table (:mod:`rlfd_cli.files.spec`) documents a stored dataset,
and whether the dataset agrees with it: rank, fixed trailing sizes, text or numbers, from its
metadata alone. ``verify`` applies it to every dataset of a session
(:func:`rlfd_cli.files.verification.verify_file`); a dataset the table does not list is
allowed (a newer writer may add some).
"""

from __future__ import annotations

import re

from rlfd_cli.files.spec import GROUPS, Data

_KINDS = {"O": "text", "S": "text", "U": "text", "b": "booleans", "i": "integers",
          "u": "integers", "f": "numbers"}


def _stored(shape: tuple[int, ...] | None, kind: str) -> str:
    what = _KINDS.get(kind, f"of dtype kind {kind!r}")
    return f"{what} of shape {shape}" if shape is not None else "an empty dataspace"


def data_problem(data: Data, shape: tuple[int, ...] | None, kind: str) -> str | None:
    """Why a stored dataset of ``shape`` and dtype ``kind`` (numpy's ``dtype.kind``) is not
    what ``data`` documents; None when it is."""
    if data.text:
        return None if shape == () and kind in "OSU" else \
            f"should be a text scalar ({data.shape}), is {_stored(shape, kind)}"
    if shape is None or kind not in "biuf":
        return f"should be numbers {data.shape}, is {_stored(shape, kind)}"
    if len(shape) != data.rank or (data.tail and tuple(shape[-len(data.tail):]) != data.tail):
        return f"should have shape {data.shape}, has {tuple(shape)}"
    return None


def _pattern(name: str) -> str:
    """A dataset name as a regex: "<trial>" and "state_<n>" stand for any name or number."""
    return re.sub(r"<[a-z]+>", "[^/]+", re.escape(name))


def _one_regex() -> tuple[re.Pattern[str], list[Data]]:
    """One alternation with a capturing group per entry (the names' own groups made
    non-capturing), so a path is looked up by one match in C: verify meets every dataset of
    a session, 13 per run."""
    entries = [(g, d) for g in GROUPS if g.names not in ((), ("",)) for d in g.data]
    groups = [re.sub(r"\((?!\?)", "(?:", "|".join(g.names)) for g, _ in entries]
    parts = [f"((?:{names})/{_pattern(d.name)})" for names, (_, d) in zip(groups, entries,
                                                                           strict=True)]
    return re.compile("|".join(parts)), [d for _, d in entries]


_ALL, _ENTRIES = _one_regex()


_DIGITS = re.compile(r"\d+")
#: Entries by the path with its numbers replaced (run_001 and run_002 share one lookup).
_LOOKED_UP: dict[str, Data | None] = {}


def dataset_entry(path: str) -> Data | None:
    """The table's entry for the dataset at ``path`` (no leading /); None: not listed."""
    key = _DIGITS.sub("0", path)
    if key not in _LOOKED_UP:
        found = _ALL.fullmatch(key)
        _LOOKED_UP[key] = None if found is None or found.lastindex is None else \
            _ENTRIES[found.lastindex - 1]
    return _LOOKED_UP[key]


def layout_problem(path: str, shape: tuple[int, ...] | None, kind: str) -> str | None:
    """Why the dataset at ``path`` disagrees with the table (:func:`data_problem`)."""
    data = dataset_entry(path)
    return None if data is None else data_problem(data, shape, kind)
