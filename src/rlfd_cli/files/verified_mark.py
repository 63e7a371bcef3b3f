"""The last state of a session that a writer checked in full, kept in the session's lock
file, so that the next commit need not read every stored run again.

A mark names one file state: (device, inode, size, mtime, ctime) of the file, the audit head
its sealed root records, and the rlfd version that checked it. Any change to the file, by
rlfd or by anything else, even in place and with its mtime put back, gives it a new ctime; a
commit makes a new inode. So a mark matches only the state that was checked or committed,
and a file edited by another tool is checked in full again by the next writer.

What a mark cannot see is damage the storage itself does later (a bit flipped on the disk
changes no timestamp). A writer that trusts a mark therefore still verifies everything it
reads, every object it reseals and the audit chain it extends (it neither acts on damage
nor hides it), and readers (``report``, ``inspect --verify``) never use marks: they check
everything, so such damage is still found and named at the next read.

A mark is a cache, not a security boundary: whoever can write the folder can also write a
session whose seals are right. Marks are trusted only where the file system keeps
timestamps finer than a second (two edits within one second could otherwise look alike).

Lock file layout (text): line 1 names the writer holding the lock (``pid N: argv``); line 2,
when present, is ``verified <json>`` with keys ``state`` ([dev, ino, size, mtime_ns,
ctime_ns]), ``audit_entries``, ``audit_head_sha256`` and ``rlfd_version``.
"""

from __future__ import annotations

import contextlib
import json
import os
from typing import Any

from rlfd_cli import __version__

PREFIX = "verified "
#: Enough for the holder line (at most 200 characters of argv, UTF-8) and the mark.
READ_LIMIT = 4096


def file_state(fd: int) -> list[int] | None:
    """[device, inode, size, mtime_ns, ctime_ns] of the open file ``fd`` (None if unknown)."""
    try:
        st = os.fstat(fd)
    except OSError:
        return None
    return [st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns]


def make_mark(state: list[int] | None, audit_entries: Any, audit_head: Any) -> dict | None:
    """The mark of a checked file state (None when the state cannot be named reliably)."""
    if state is None or state[4] % 1_000_000_000 == 0:  # no sub-second ctime
        return None
    if isinstance(audit_head, bytes):
        audit_head = audit_head.decode("utf-8", "replace")
    try:
        entries = int(audit_entries)
    except (TypeError, ValueError):
        return None
    return {"state": list(state), "audit_entries": entries,
            "audit_head_sha256": str(audit_head), "rlfd_version": __version__}


def read_mark(lock_fd: int) -> dict | None:
    """The mark stored in the lock file (None when there is none or it does not parse)."""
    with contextlib.suppress(OSError, UnicodeDecodeError, json.JSONDecodeError):
        text = os.pread(lock_fd, READ_LIMIT, 0).decode("utf-8")
        for line in text.split("\n")[1:2]:
            if line.startswith(PREFIX):
                mark = json.loads(line[len(PREFIX):])
                return mark if isinstance(mark, dict) else None
    return None


def write_lock_text(lock_fd: int, holder: str, mark: dict | None) -> None:
    """Replace the lock file's text: the holder line, then the mark (if any). A crash while
    writing leaves no mark or one that does not parse: the next writer checks in full."""
    text = " ".join(holder.split("\n")) + "\n"  # one line, whatever argv holds
    if mark is not None:
        text += PREFIX + json.dumps(mark, sort_keys=True) + "\n"
    with contextlib.suppress(OSError):
        os.ftruncate(lock_fd, 0)
        os.pwrite(lock_fd, text.encode("utf-8", "surrogateescape"), 0)


def matches(mark: dict | None, current: dict | None) -> bool:
    """True when ``current`` (:func:`make_mark` of the file as it is now) is the marked
    state, checked by this version of rlfd."""
    return mark is not None and current is not None and mark == current
