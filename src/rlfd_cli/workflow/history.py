"""``rlfd history``: a patient's sessions in time order, with the measures that matter.

Per session (files read-only): assisted patient runs (success rate, mean collisions, RMS
distance from the mean path in m, the one a therapist reads, and RMS deviation from the
target the controller read, peak |force| in N, mean applied k_n in N/m and as a share of the
learnt k_n: the assistance level), the patient alone (success rate), the model
and whether it was adapted, and which session it continued from. Sessions are linked by
``patient_id`` and ordered by ``created_utc``.
"""

from __future__ import annotations

import contextlib
import copy
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from rlfd_cli.errors import InputError, RlfdError
from rlfd_cli.files.adaptation_store import read_adaptation
from rlfd_cli.files.hdf5_data import printable
from rlfd_cli.files.identity import distinct_files
from rlfd_cli.files.records import StoredModel, TrialRecord
from rlfd_cli.files.session import SessionReader, read_session
from rlfd_cli.files.spec import UNASSISTED
from rlfd_cli.workflow.movement import movement_metrics
from rlfd_cli.workflow.run_rows import RUN_ROW_COLUMNS, run_row


def expand(paths: Iterable[Path]) -> list[Path]:
    """Files as given; a folder stands for its ``*.h5`` files. Missing paths are refused.
    A file given twice (itself and in its folder, or by two names) is listed once."""
    out: list[Path] = []
    for path in paths:
        if path.is_dir():
            out.extend(sorted(p for p in path.glob("*.h5") if p.is_file()))
        elif path.exists():
            out.append(path)
        else:
            raise InputError("no such file or folder", path=path)
    return distinct_files(out)[0]


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


def entry_of(path: Path, reader: SessionReader, runs: list[dict[str, Any]],
             model: StoredModel | None = None,
             alone_trials: list[TrialRecord] | None = None) -> dict[str, Any]:
    """The history row of the session open in ``reader``, from its patient runs' rows
    (:func:`run_row`); the trials alone are read from ``reader`` unless given
    (``alone_trials``, as read already), and the current model too (``model``)."""
    attrs = reader.attrs
    if alone_trials is None:
        alone_trials = [reader.trial(n, UNASSISTED) for n in reader.trial_names(UNASSISTED)]
    alone = [bool(trial.attrs.get("success")) for trial in alone_trials]
    if model is None and reader.has_model():
        model = reader.model()
    model_id = str(model.attrs.get("fit_id")) if model is not None else None
    adapted = read_adaptation(reader) is not None if reader.has_model() else False

    def pick(key: str) -> float | None:
        return _mean([r[key] for r in runs if r[key] is not None])

    return {
        "file": str(path), "patient_id": attrs.get("patient_id"),
        "session_id": attrs.get("session_id"), "created_utc": attrs.get("created_utc"),
        "continued_from_session_id": attrs.get("continued_from_session_id"),
        "audit_entries": int(attrs.get("audit_entries", 0)),
        "n_assisted": len(runs),
        "assisted_success_rate": _mean([float(r["success"]) for r in runs]),
        "assisted_mean_collisions": _mean([float(r["collisions"]) for r in runs]),
        "assisted_rms_deviation_m": pick("rms"),
        "assisted_rms_path_deviation_m": pick("path_rms"),
        "assisted_peak_force_n": pick("peak_force"),
        "assisted_mean_k_n_n_per_m": pick("k_n"),
        "assistance_level": pick("share"),
        "n_unassisted": len(alone),
        "unassisted_success_rate": _mean([float(s) for s in alone]),
        "model_fit_id": model_id, "model_adapted": adapted,
    }


def _audit_log(path: Path) -> list[dict[str, Any]] | None:
    """The session's audit entries (None when it cannot be read)."""
    try:
        with read_session(path) as reader:
            return reader.audit()
    except (RlfdError, OSError):
        return None


def one_per_session(rows: list[dict[str, Any]],
                    audit_of: Callable[[Path], list[dict[str, Any]] | None] = _audit_log,
                    ) -> tuple[list[dict[str, Any]], list[dict[str, str]],
                               list[dict[str, str]]]:
    """One row per session, in the order given; the files left out as copies
    ({"file", "copy_of"}); and the files kept beside another with the same session id
    because they were changed apart from it ({"file", "diverged_from"}).

    A copied session file (a backup beside the original, an earlier state) is one visit,
    not two. Of the files with one (patient id, session id), the one with the most audit
    entries is kept (exact copies: the first by file name), and another counts as its copy
    only when its audit log is the start of the kept one's (a session only grows): its
    every change is in the kept file. One changed on its own after the copy holds changes
    the kept file lacks, so it is kept too, as diverged. Rows need "file", "patient_id",
    "session_id" and "audit_entries"; a row without a session id is kept as it is."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for row in rows:
        if row.get("session_id") is not None:
            groups.setdefault((str(row.get("patient_id")), str(row["session_id"])),
                              []).append(row)
    left_out: set[int] = set()
    copies: list[dict[str, str]] = []
    diverged: list[dict[str, str]] = []
    for group in groups.values():
        if len(group) < 2:
            continue
        group = sorted(group, key=lambda r: (-int(r["audit_entries"]), str(r["file"])))
        kept = group[0]
        log = audit_of(Path(kept["file"]))
        for other in group[1:]:
            theirs = audit_of(Path(other["file"]))
            if log is not None and theirs is not None and log[:len(theirs)] == theirs:
                left_out.add(id(other))
                copies.append({"file": str(other["file"]), "copy_of": str(kept["file"])})
            else:
                diverged.append({"file": str(other["file"]),
                                 "diverged_from": str(kept["file"])})
    return [r for r in rows if id(r) not in left_out], copies, diverged


def session_entry(path: Path) -> dict[str, Any]:
    """One row of the history (see the module docstring); numbers SI, None when absent."""
    with read_session(path) as reader:
        cache: dict[str, np.ndarray | None] = {}
        runs = [run_row(reader.run_columns(name, RUN_ROW_COLUMNS), reader, cache)
                for name in reader.run_names()
                if reader.run_attrs(name).get("mode") == "patient"]
        return entry_of(path, reader, runs)


def patient_histories(paths: Iterable[Path],
                      failed: list[dict[str, str]] | None = None) -> list[dict[str, Any]]:
    """Sessions grouped by patient (patients in order of id), each group in time order.
    With ``failed``, a session that cannot be read is listed there ({"file", "error"}) and
    the others are still grouped (as ``rlfd report`` does); without it, the first error is
    raised."""
    files = expand(paths)
    entries = []
    for path in files:
        try:
            entries.append(session_entry(path))
        except RlfdError as exc:
            if failed is None:
                raise
            failed.append({"file": printable(str(path)), "error": printable(str(exc))})
    if not entries and not failed:
        raise InputError("no session files (*.h5) found in the paths given")
    entries, copies, diverged = one_per_session(entries)
    patient_of = {e["file"]: str(e["patient_id"]) for e in entries}
    groups: dict[str, list[dict[str, Any]]] = {}
    for entry in entries:
        groups.setdefault(str(entry["patient_id"]), []).append(entry)
    return [{"patient_id": pid,
             "sessions": sorted(rows, key=lambda r: (str(r["created_utc"]), r["file"])),
             "copies": [c for c in copies if patient_of[c["copy_of"]] == pid],
             "diverged": [d for d in diverged if patient_of[d["file"]] == pid]}
            for pid, rows in sorted(groups.items())]


def _cell(value: Any, scale: float = 1.0, digits: int = 1, pct: bool = False) -> str:
    if value is None:
        return "-"
    return f"{100 * value:.0f}%" if pct else f"{value * scale:.{digits}f}"


def format_history(groups: list[dict[str, Any]]) -> str:
    """The text table: one block per patient, one line per session."""
    lines = []
    if len(groups) > 1:
        lines.append(f"{len(groups)} patients: {', '.join(g['patient_id'] for g in groups)} "
                     "(listed separately; give one patient's sessions to see one history)")
    header = (f"  {'#':>2}  {'created (UTC)':<24} {'session':<24} {'runs':>4} {'success':>7} "
              f"{'collis.':>7} {'RMS from':>9} {'peak F':>6} {'k_n':>6} {'assist':>6} "
              f"{'alone':>6}  model")
    for group in groups:
        lines.append(f"patient {group['patient_id']} ({len(group['sessions'])} session(s))")
        lines.append(header)
        lines.append(f"  {'':>2}  {'':<24} {'':<24} {'':>4} {'':>7} {'':>7} {'path [mm]':>9} "
                     f"{'[N]':>6} {'[N/m]':>6} {'level':>6} {'succ.':>6}")
        for i, s in enumerate(group["sessions"], 1):
            name = Path(s["file"]).name
            lines.append(
                f"  {i:>2}  {s['created_utc']!s:<24} {name[:24]:<24} {s['n_assisted']:>4} "
                f"{_cell(s['assisted_success_rate'], pct=True):>7} "
                f"{_cell(s['assisted_mean_collisions'], digits=2):>7} "
                f"{_cell(s.get('assisted_rms_path_deviation_m'), 1000):>9} "
                f"{_cell(s['assisted_peak_force_n']):>6} "
                f"{_cell(s['assisted_mean_k_n_n_per_m'], digits=0):>6} "
                f"{_cell(s['assistance_level'], pct=True):>6} "
                f"{_cell(s['unassisted_success_rate'], pct=True):>6}  "
                f"{s['model_fit_id'] or '-'}{' (adapted)' if s['model_adapted'] else ''}")
        for c in group.get("copies", []):
            lines.append(f"      also found: {c['file']}, a copy of {c['copy_of']} (the same "
                         "session, every change of it in that file): listed once")
        for d in group.get("diverged", []):
            lines.append(f"      note: {d['file']} and {d['diverged_from']} are the same "
                         "session changed apart after a copy: both listed")
    return "\n".join(lines)


# -- progress over visits (rlfd report) --------------------------------------------------------
#: The reaching measures compared across visits: (metric key, label, scale to the shown
#: unit, shown unit, digits). Keys of rlfd_cli.metrics.trajectory_metrics (SI).
REACHING = (
    ("reaction_time_s", "Reaction time", 1000.0, "ms", 0),
    ("initial_direction_error_rad", "Initial direction error", 180.0 / np.pi, "deg", 1),
    ("initial_speed_ratio", "Initial speed ratio", 1.0, "-", 2),
    ("speed_maxima", "Speed maxima (count)", 1.0, "-", 1),
    ("peak_speed_m_per_s", "Peak speed", 1000.0, "mm/s", 0),
    ("movement_time_s", "Movement time", 1.0, "s", 2),
    ("path_length_ratio", "Path-length ratio", 1.0, "-", 2),
    ("sparc", "SPARC (closer to 0 = smoother)", 1.0, "-", 2),
    ("ldlj", "LDLJ (larger = smoother)", 1.0, "-", 2),
)
#: The bundled profile's patient id: sessions made from it may be different people.
BUNDLED_PATIENT_ID = "P-0001"


def reaching_values(entries: list[dict[str, Any]]) -> dict[str, list[float]]:
    """Per reaching measure, the values of the entries (trial or run report entries, each
    with ``metrics``) that have it."""
    return {key: [float(e["metrics"][key]) for e in entries
                  if (e.get("metrics") or {}).get(key) is not None]
            for key, *_ in REACHING}


#: Sessions already read for the progress section while read_each_once is active, by file
#: identity (_file_identity), as (what, identity) -> result: a batch with ``--history DIR``
#: reads each of DIR's sessions once per worker instead of once per report (an earlier
#: visit's measures are about 0.3 s of CPU, so a patient's 50 visits cost 50 reads, not
#: 50 * 49 / 2). A file that changed (size, mtime or inode) is read again; at most
#: _READ_ONCE_LIMIT are kept. None: not active (every call reads).
_read_once: dict[tuple[str, tuple[Any, ...]], Any] | None = None
_READ_ONCE_LIMIT = 1024


@contextlib.contextmanager
def read_each_once() -> Iterator[None]:
    """Within it (one ``rlfd report`` command, whose sessions are opened read-only), each
    unchanged session file is read at most once for the progress section (_once); the
    cache is dropped on exit, so no later command sees what an earlier one read."""
    global _read_once
    before, _read_once = _read_once, {} if _read_once is None else _read_once
    try:
        yield
    finally:
        _read_once = before


def _file_identity(path: Path) -> tuple[Any, ...] | None:
    """(resolved path, device, inode, size, mtime ns) of ``path``; None if it cannot be
    stat'ed (then it is never cached)."""
    try:
        st = path.stat()
        return (str(path.resolve()), st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)
    except OSError:
        return None


def _once(what: str, path: Path, read: Callable[[Path], Any]) -> Any:
    """``read(path)``, or, within read_each_once, a copy of what it returned for this
    unchanged file before. An exception is not kept (raised again on the next call)."""
    cache = _read_once
    identity = _file_identity(path) if cache is not None else None
    if cache is None or identity is None:
        return read(path)
    key = (what, identity)
    if key in cache:
        return copy.deepcopy(cache[key])
    result = read(path)
    if len(cache) >= _READ_ONCE_LIMIT:
        cache.pop(next(iter(cache)))  # the oldest
    cache[key] = copy.deepcopy(result)
    return result


def _session_header(path: Path) -> dict[str, Any] | None:
    """patient_id, session_id, created_utc and the continued-from link of a session file
    (None when it cannot be read as a session); read once per unchanged file (_once)."""
    return _once("header", path, _read_header)


def _read_header(path: Path) -> dict[str, Any] | None:
    try:
        with read_session(path) as reader:
            a = reader.attrs
            return {"file": str(path), "patient_id": a.get("patient_id"),
                    "session_id": a.get("session_id"), "created_utc": a.get("created_utc"),
                    "continued_from_session_id": a.get("continued_from_session_id"),
                    "audit_entries": int(a.get("audit_entries", 0))}
    except (RlfdError, OSError):  # not a session, or damaged: listed as skipped
        return None


def earlier_visits(path: Path, session: dict[str, Any], history: Path | None,
                   ) -> tuple[list[dict[str, Any]], list[str], list[dict[str, str]], str]:
    """The patient's earlier sessions (oldest first), the files skipped (unreadable), the
    files left out as copies of a visit already counted (:func:`one_per_session`), and how
    they were found. Candidates: the *.h5 files in ``history`` (``--history DIR``) or,
    without it, beside ``path``. An earlier visit has the same patient_id and an earlier
    created_utc; the one this session was continued from (rlfd adapt --continue-from) always
    counts. For the bundled profile's patient id, which every session made from it shares,
    only the sessions of its --continue-from chain count (as the cohort's patients)."""
    folder = (history if history is not None else path.parent).resolve()
    how = (f"sessions in {folder}" if history is not None
           else f"sessions beside the file ({folder})")
    me = path.resolve()
    found, skipped, own_copies = [], [], []
    for candidate in sorted(folder.glob("*.h5")):
        if not candidate.is_file() or candidate.resolve() == me:
            continue
        header = _session_header(candidate)
        if header is None:
            skipped.append(str(candidate))
            continue
        if header["session_id"] == session.get("session_id"):
            own_copies.append({"file": str(candidate), "copy_of": str(path)})
            continue  # this very session, in another file: not an earlier visit
        linked = header["session_id"] == session.get("continued_from_session_id")
        same = header["patient_id"] == session.get("patient_id")
        earlier = str(header["created_utc"]) < str(session.get("created_utc"))
        if linked or (same and earlier):
            found.append(header)
    if session.get("patient_id") == BUNDLED_PATIENT_ID:  # shared by every default session:
        found = _ancestors(found, session)  # only its --continue-from chain (as the cohort)
    found, copies, _ = one_per_session(found)  # a diverged copy is a visit of its own
    found.sort(key=lambda h: (str(h["created_utc"]), h["file"]))
    return found, skipped, own_copies + copies, how


def _ancestors(headers: list[dict[str, Any]], session: dict[str, Any]) -> list[dict[str, Any]]:
    """The sessions ``session`` was continued from, directly or through others (record
    --continue-from), among ``headers``."""
    by_id: dict[Any, list[dict[str, Any]]] = {}
    for header in headers:
        by_id.setdefault(header["session_id"], []).append(header)
    out, parent, seen = [], session.get("continued_from_session_id"), set()
    while parent and parent in by_id and parent not in seen:
        seen.add(parent)
        out += by_id[parent]
        parent = by_id[parent][0].get("continued_from_session_id")
    return out


def visit_measures(path: Path) -> dict[str, Any]:
    """One earlier visit as the progress section needs it: the history row (assistance,
    outcomes), the reaching measures of its assisted patient runs and patient-alone trials
    (per run, for the MDC, computed as the report computes them) and its dose. Each run,
    trial and the model are read once, and the file once per unchanged file and process
    (_once)."""
    return _once("visit", path, _read_visit)


def _read_visit(path: Path) -> dict[str, Any]:
    from rlfd_cli.files.layout_store import read_layout
    from rlfd_cli.files.spec import UNASSISTED as ALONE

    groups: dict[str, list[dict[str, Any]]] = {"assisted": [], "unassisted": []}
    with read_session(path) as reader:
        task = reader.task() if reader.task_text() else None
        model = reader.model() if reader.has_model() else None  # read once for all uses
        models = {} if model is None else {"model": model}
        schedule = None if model is None else model.schedule
        fits: list[str] = []
        layouts: set[str] = set()  # where its measured runs and trials were made
        stored: set[str | None] = set()  # the runs' layouts
        tasks: dict[str | None, Any] = {}  # layout name (None: /task) -> its task
        rows: list[dict[str, Any]] = []
        cache: dict[str, np.ndarray | None] = {}
        for name in reader.run_names():
            if reader.run_attrs(name).get("mode") != "patient":
                continue
            run = reader.run_columns(name, RUN_ROW_COLUMNS)
            rows.append(run_row(run, reader, cache, models))
            stored.add(run.attrs.get("layout"))  # None: /task; else a stored layout's name
            if str(run.attrs.get("fit_id")) not in fits:
                fits.append(str(run.attrs.get("fit_id")))
            where = run.attrs.get("layout")
            if where not in tasks:  # each stored layout read once
                tasks[where] = read_layout(reader, where).task if where else task
            a = run.arrays
            if a["t"].shape[0] >= 2:  # measured on the layout it was made on (its B)
                groups["assisted"].append({"metrics": movement_metrics(
                    a["t"], a["position"], a["force"], tasks[where], None)})
        layouts |= {str(tasks[where].task_id if tasks[where] else None) for where in stored}
        alone = [reader.trial(name, ALONE) for name in reader.trial_names(ALONE)]
        for trial in alone:
            on = reader.trial_task(trial.name, ALONE)
            layouts.add(str(on.task_id if on else None))
            if trial.t.shape[0] >= 2:
                groups["unassisted"].append({"metrics": movement_metrics(
                    trial.t, trial.position, trial.force, on or task, None)})
        row = entry_of(path, reader, rows, model, alone)
    return {**row, "layouts": sorted(layouts),
            "reaching": {g: reaching_values(e) for g, e in groups.items()},
            "dose": dose(groups["assisted"], groups["unassisted"]), "run_fit_ids": fits,
            "schedule": None if schedule is None else stiffness_schedule(schedule)}


def stiffness_schedule(schedule: Any) -> dict[str, float]:
    """Mean and range of the learnt (or adapted) schedule's k_t and k_n (N/m)."""
    return {"k_t_mean": float(np.mean(schedule.k_t)), "k_n_mean": float(np.mean(schedule.k_n)),
            "k_t_min": float(np.min(schedule.k_t)), "k_t_max": float(np.max(schedule.k_t)),
            "k_n_min": float(np.min(schedule.k_n)), "k_n_max": float(np.max(schedule.k_n))}


def dose(assisted: list[dict[str, Any]], alone: list[dict[str, Any]]) -> dict[str, Any]:
    """Repetitions (assisted runs, patient-alone trials), active movement time (sum of the
    movement times, s) and time on the task (sum of the durations, s)."""
    both = assisted + alone

    def total(key: str) -> float:
        return float(sum((e.get("metrics") or {}).get(key) or 0.0 for e in both))

    return {"assisted_repetitions": len(assisted), "unassisted_repetitions": len(alone),
            "active_time_s": total("movement_time_s"), "time_on_task_s": total("duration_s")}


def reaching_changes(before: dict[str, list[float]], now: dict[str, list[float]],
                     ) -> list[dict[str, Any]]:
    """Per reaching measure: this visit's and the previous visit's mean, the change, its
    MDC95 (rlfd_cli.metrics.minimal_detectable_change) and whether the change exceeds it
    (``beyond_mdc``; None when the MDC cannot be estimated: fewer than 2 values a visit)."""
    from rlfd_cli.metrics import minimal_detectable_change

    rows = []
    for key, *_ in REACHING:
        a, b = before.get(key) or [], now.get(key) or []
        if not a or not b:
            continue
        found = minimal_detectable_change(a, b)
        change = float(np.mean(b) - np.mean(a))
        mdc = None if found is None else found[1]
        rows.append({"measure": key, "previous_mean": float(np.mean(a)), "n_previous": len(a),
                     "this_mean": float(np.mean(b)), "n_this": len(b), "change": change,
                     "mdc95": mdc, "beyond_mdc": None if mdc is None else abs(change) > mdc})
    return rows
