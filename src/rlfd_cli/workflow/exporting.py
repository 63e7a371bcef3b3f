"""``rlfd export``: a session's trials or runs as CSV files (the format ``rlfd record
--from-csv`` reads), with the standard reaching measures of each file's movement
(workflow.history.REACHING, SI units, computed as the report computes them) in the --json
document and, with ``--measures``, in ``measures-<kind>.csv`` beside the files (one name per
kind, so exports of several kinds still share a folder), so other tools get the measures of
issue 22 item 3 without re-deriving them."""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rlfd_cli.errors import InputError
from rlfd_cli.files.atomic import output_folder, refuse_blocked_targets, write_atomic
from rlfd_cli.files.csv_trials import trial_csv_text
from rlfd_cli.files.identity import check_outputs
from rlfd_cli.files.session import read_session
from rlfd_cli.files.spec import DEMONSTRATIONS, LEGACY_TRIAL_STEM, TRIAL_STEMS, UNASSISTED
from rlfd_cli.task.model import Task
from rlfd_cli.workflow.movement import movement_metrics

#: The file of reaching measures an export writes beside the CSVs (no trial is so named).
MEASURES_FILE = "measures-{kind}.csv"


@dataclass(frozen=True)
class Item:
    """One trial or run to export: its arrays (t s, position m, force N or None) and task."""

    name: str
    t: np.ndarray
    position: np.ndarray
    force: np.ndarray | None
    mode: str | None
    task: Task | None


def export_file_name(kind: str, name: str) -> str:
    """``<name>.csv``; a version-1 trial name (``trial_<n>``, the same in both kinds) gets
    its kind as a prefix, so exports of different kinds never clash."""
    if name.startswith(f"{LEGACY_TRIAL_STEM}_") and kind in TRIAL_STEMS:
        return f"{TRIAL_STEMS[kind]}-{name}.csv"
    return f"{name}.csv"


def _items(session: Path, kind: str) -> list[Item]:
    from rlfd_cli.workflow.layout_schedules import stored_layouts

    with read_session(session) as reader:
        if kind == "assisted":
            text = reader.task_text()
            from rlfd_cli.files.task import task_from_text

            base = task_from_text(text, f"{session}:/task/yaml") if text else None
            layouts = stored_layouts(reader)
            out = []
            for name in reader.run_names():
                run = reader.run_columns(name, ("t", "position", "force"))  # what is used
                stored = run.attrs.get("layout")  # None: the session's /task
                layout = layouts.get(stored) if stored is not None else None
                out.append(Item(name, run.arrays["t"], run.arrays["position"],
                                run.arrays["force"], run.attrs.get("mode"),
                                layout.task if layout is not None else base))
            return out
        return [Item(tr.name, tr.t, tr.position, tr.force, None,
                     reader.trial_task(tr.name, kind)) for tr in reader.trials(kind)]


def measures_row(item: Item) -> dict[str, Any]:
    """The reaching measures (REACHING keys, SI) of one exported movement, as the report
    computes them (its goal B when the task is known, else the last sample)."""
    from rlfd_cli.workflow.history import REACHING

    metrics = movement_metrics(item.t, item.position, item.force, item.task, None)
    return {key: metrics.get(key) for key, *_ in REACHING}


def measures_csv(kind: str, items: list[Item], rows: list[dict[str, Any]]) -> str:
    """``measures-<kind>.csv``: a header (name, kind, mode, file, then the REACHING keys, whose
    names carry their units) and one row per exported file; empty cell: does not apply."""
    from rlfd_cli.workflow.history import REACHING

    keys = [key for key, *_ in REACHING]
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["name", "kind", "mode", "file", *keys])
    for item, row in zip(items, rows, strict=True):
        writer.writerow([item.name, kind, item.mode or "", export_file_name(kind, item.name),
                         *("" if row[k] is None else repr(float(row[k])) for k in keys)])
    return buffer.getvalue()


def export_session(session: Path, out: Path, *, unassisted: bool = False,
                   assisted: bool = False, measures: bool = False) -> dict[str, Any]:
    """Write the CSVs (and with ``measures`` the measures file) into ``out``: all of them or
    none (a failure midway, disk full or Ctrl-C, removes those made); never overwrites.
    Returns the --json document (each file with its ``measures``)."""
    if unassisted and assisted:
        raise InputError("give at most one of --unassisted and --assisted")
    kind = "assisted" if assisted else UNASSISTED if unassisted else DEMONSTRATIONS
    items = _items(session, kind)
    if not items:
        what = "assisted runs" if assisted else f"{kind} trials"
        raise InputError(f"no {what} to export", path=session)
    targets = [out / export_file_name(kind, item.name) for item in items]
    extra = [out / MEASURES_FILE.format(kind=kind)] if measures else []
    refuse_blocked_targets([*targets, *extra])  # a link, even a dangling one, is not replaced
    existing = [str(p) for p in [*targets, *extra] if p.exists()]
    if existing:
        raise InputError(f"would overwrite {existing[0]}; choose an empty folder", path=out)
    check_outputs([*targets, *extra], [session])
    output_folder(out)
    rows = [measures_row(item) for item in items]
    written, done = [], []
    try:
        for item, row, target in zip(items, rows, targets, strict=True):
            write_atomic(target, trial_csv_text(item.t, item.position, item.force).encode())
            done.append(target)
            written.append({"file": str(target), "name": item.name, "kind": kind,
                            "mode": item.mode, "n_samples": int(item.t.shape[0]),
                            "has_force": item.force is not None, "measures": row})
        for path in extra:
            write_atomic(path, measures_csv(kind, items, rows).encode())
            done.append(path)
    except BaseException:
        for target in done:
            target.unlink(missing_ok=True)
        raise
    from rlfd_cli import interrupts

    interrupts.committed(f"{len(done)} exported file(s) in {out}")  # said if output fails
    return {"session": str(session), "kind": kind, "files": written,
            "measures_file": str(extra[0]) if extra else None}
