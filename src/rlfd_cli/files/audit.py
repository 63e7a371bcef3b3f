"""``/audit``: the append-only log, one JSON entry per commit, each holding the sha256 of
the previous one; the (sealed) root records the count and the last entry, so the log can be
checked to be append-only and complete."""

from __future__ import annotations

import getpass
import json
import os
import platform
from datetime import UTC, datetime
from typing import Any

import h5py
import numpy as np

from rlfd_cli import __version__
from rlfd_cli.errors import IntegrityError
from rlfd_cli.files.attr_schema import check_attrs
from rlfd_cli.files.hdf5_data import STRING, printable
from rlfd_cli.files.sealing import text_digest
from rlfd_cli.files.spec import AUDIT_ENTRY


def utc_now() -> str:
    """Current UTC time as ISO 8601 with a Z suffix, to the millisecond."""
    return datetime.now(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")

def _os_user() -> str:
    try:
        return getpass.getuser()
    except Exception:  # no passwd entry (containers)
        return f"uid:{os.getuid()}"

def append_audit(h5: h5py.File, action: str, summary: str, argv: list[str],
                  details: dict[str, Any]) -> None:
    if "audit" not in h5:
        log = h5.create_dataset("audit", shape=(0,), maxshape=(None,), dtype=STRING,
                                chunks=(64,))
        log.attrs["sha256"] = text_digest("")
        previous = ""
    else:
        log = h5["audit"]
        previous = text_digest(as_text(log[-1])) if log.shape[0] else ""
    entry = {
        "seq": int(log.shape[0]),
        "utc": utc_now(),
        "action": action,
        "summary": summary,
        "argv": argv,
        "rlfd_version": __version__,
        "user": _os_user(),
        "host": platform.node(),
        "pid": os.getpid(),
        "details": details,
        "prev_sha256": previous,
    }
    line = json.dumps(printable(entry), sort_keys=True)  # file names need not be UTF-8
    log.resize((log.shape[0] + 1,))
    log[-1] = line
    log.attrs["sha256"] = text_digest("\n".join(as_text(x) for x in log[()]))
    h5.attrs["audit_entries"] = int(log.shape[0])  # sealed with the root: the log cannot
    h5.attrs["audit_head_sha256"] = text_digest(line)  # be cut or its last entry swapped

def as_text(value: Any) -> str:
    return value.decode("utf-8") if isinstance(value, bytes) else str(value)

def read_audit(h5: h5py.File, file_name: str) -> list[dict[str, Any]]:
    """The audit entries, verified: checksum, hash chain (append-only), and the entry count
    and last entry recorded in the (sealed) root attributes."""
    expected_entries = h5.attrs.get("audit_entries", 0)
    if not isinstance(expected_entries, int | np.integer) or isinstance(
            expected_entries, bool | np.bool_) or not 0 <= expected_entries <= 10**9:
        raise IntegrityError("root attribute 'audit_entries' is not a count", path=file_name)
    expected_entries = int(expected_entries)
    if "audit" not in h5:
        if expected_entries:
            raise IntegrityError(f"/audit is missing ({expected_entries} entries recorded)",
                                 path=file_name)
        return []
    try:
        log = h5["audit"]
        if not isinstance(log, h5py.Dataset) or log.ndim != 1 or log.dtype.kind != "O":
            raise IntegrityError("/audit is not a list of text entries", path=file_name)
        lines = [as_text(x) for x in log[()]]
        expected = h5["audit"].attrs.get("sha256")
    except Exception as exc:
        raise IntegrityError(f"cannot read /audit: {exc}", path=file_name) from None
    if text_digest("\n".join(lines)) != as_text(expected):
        raise IntegrityError("checksum mismatch in /audit: audit log is corrupt", path=file_name)
    entries = []
    previous = ""
    for seq, line in enumerate(lines):
        try:
            entry = json.loads(line)
        except json.JSONDecodeError:
            raise IntegrityError(f"audit entry {seq} is not JSON", path=file_name) from None
        if not isinstance(entry, dict):
            raise IntegrityError(f"audit entry {seq} is not a JSON object", path=file_name)
        check_attrs(entry, AUDIT_ENTRY.checks(), f"audit entry {seq}", file_name,
                    AUDIT_ENTRY.required())
        if entry.get("seq") != seq or entry.get("prev_sha256") != previous:
            raise IntegrityError(f"audit entry {seq} breaks the hash chain (log was edited)",
                                 path=file_name)
        previous = text_digest(line)
        entries.append(entry)
    if len(lines) != expected_entries or (lines and previous != as_text(
            h5.attrs.get("audit_head_sha256", ""))):
        raise IntegrityError(f"/audit has {len(lines)} entries but the session recorded "
                             f"{expected_entries} (or its last entry changed)", path=file_name)
    return entries
