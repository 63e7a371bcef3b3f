"""How stored members are named: ``<stem>_<n>`` (demo_001, run_001, ...), numbers never
reused (a parent's ``last_<stem>`` counter), and the trial stems of each format version."""

from __future__ import annotations

import re

import h5py
import numpy as np

from rlfd_cli.errors import IntegrityError
from rlfd_cli.files.spec import LEGACY_TRIAL_STEM, TRIAL_STEMS

_NUMBERED = re.compile(r"^(?P<stem>[a-z]+)_(?P<n>\d+)$")


def numbered_names(group: h5py.Group | None, stem: str) -> list[str]:
    """Members named ``<stem>_<n>``, in numeric order."""
    if group is None:
        return []
    found = []
    for name in group:
        match = _NUMBERED.match(name)
        if match and match["stem"] == stem:
            found.append((int(match["n"]), name))
    return [name for _, name in sorted(found)]

def trial_stem(h5: h5py.File, kind: str) -> str:
    """The stem of the trial names this file uses for ``kind``: ``trial`` in a version-1
    session (so it keeps one naming), ``demo`` or ``alone`` otherwise."""
    version = h5.attrs.get("format_version", 2)
    return LEGACY_TRIAL_STEM if version == 1 else TRIAL_STEMS[kind]


def _number(name: str) -> int:
    match = _NUMBERED.match(name)
    return int(match["n"]) if match else 0


def next_name(group: h5py.Group, stem: str) -> str:
    """The next unused ``<stem>_<nnn>``: numbers are never reused."""
    names = numbered_names(group, stem)
    last = _number(names[-1]) if names else 0
    stored = group.attrs.get(f"last_{stem}", 0)
    if not isinstance(stored, int | np.integer) or isinstance(stored, bool | np.bool_):
        raise IntegrityError(f"attribute last_{stem} of {group.name} is not a number")
    counter = max(last, int(stored))
    group.attrs[f"last_{stem}"] = counter + 1
    return f"{stem}_{counter + 1:03d}"
