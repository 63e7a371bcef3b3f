"""What a valid session is, in one place: every item read through the reader's own checks.

``rlfd inspect --verify``, every writer before its first change (``record``, ``fit``,
``assist``) and, item by item, ``report`` and ``inspect`` apply the same checks, so a file
one of them accepts is accepted by all, and one any of them refuses is reported by verify.
Every commit reads back what it added with the same checks (:func:`added_problems`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import h5py
import numpy as np

from rlfd_cli.errors import RlfdError
from rlfd_cli.files.hdf5_data import check_object
from rlfd_cli.files.layout_store import layout_problems
from rlfd_cli.files.sealing import check_seal
from rlfd_cli.files.session import SessionReader
from rlfd_cli.files.spec import ASSISTANCE, CHECKS, CONTENT_READ, LAYOUTS, TRIAL_GROUPS
from rlfd_cli.files.structure import dataset_problem
from rlfd_cli.files.task import task_from_text


def read_by_content_checks(name: str) -> bool:
    """True for a dataset (path without the leading /) that :func:`content_problems` reads,
    and so checksums (:func:`rlfd_cli.files.spec.content_pattern`); verify then leaves its
    checksum to that pass."""
    return CONTENT_READ.fullmatch(name) is not None


def content_problems(reader: SessionReader, only: set[str] | None = None) -> list[str]:
    """Every item the commands would refuse (empty when all of them read). With ``only``
    (object names without the leading /), just the profile, task, trials, models and runs
    named there, with the rules that bind them to the rest (the root, the model's patient,
    the layouts, the audit log): what :func:`added_problems` reads back after a change."""
    problems: list[str] = []

    def wanted(name: str) -> bool:
        return only is None or name in only

    def attempt(read: Callable[..., Any]) -> Any:
        try:
            return read()
        except RlfdError as exc:
            if str(exc) not in problems:
                problems.append(str(exc))
            return None

    attempt(lambda: reader.attrs)
    profile = attempt(reader.profile) if wanted("profile") else None
    if wanted("task"):
        attempt(reader.task)
    tasks_read = True
    trials_changed = False
    for kind in TRIAL_GROUPS:
        for name in attempt(lambda k=kind: reader.trial_names(k)) or []:
            if not wanted(f"{kind}/{name}"):
                continue
            trials_changed = True
            attempt(lambda n=name, k=kind: reader.trial(n, k))
            tasks_read &= attempt(lambda n=name, k=kind: reader.trial_task(n, k) or True) \
                is not None
    if tasks_read and (only is None or trials_changed):  # one game, one layout per task_id,
        attempt(reader.layouts)  # the version that says so
    current = None  # the current model as read (for the audit's record of its fit)
    wheres = (["model"] if attempt(reader.has_model) else []) + (
        attempt(reader.model_history) or [])
    for where in filter(wanted, wheres):
        model = attempt(lambda w=where: reader.model(w))
        if model is not None and model.profile is not None and profile is None:
            profile = attempt(reader.profile)  # the model must be for the session's patient
        if model is not None and profile is not None and model.profile is not None \
                and model.profile.patient_id != profile[0].patient_id:
            problems.append(f"{reader.path}: /{where}/profile is for patient "
                            f"{model.profile.patient_id!r}, the session for "
                            f"{profile[0].patient_id!r}")
        elif where == "model" and model is not None and profile is not None:
            current = model
            found = limits_problem(reader.path, model.profile, profile[0])
            if found:
                problems.append(found)
    runs = [name for name in attempt(reader.run_names) or []
            if wanted(f"{ASSISTANCE}/{name}")]
    for name in runs:
        attempt(lambda n=name: reader.run(n))
    if only is None or runs or any(name.startswith(f"{LAYOUTS}/") for name in only):
        for problem in layout_problems(reader, None if only is None else runs):
            if problem not in problems:
                problems.append(problem)
    if only is None or any(name.startswith(f"{CHECKS}/") for name in only):
        for name in attempt(reader.check_names) or []:
            if only is None or f"{CHECKS}/{name}" in only:
                for problem in attempt(lambda n=name: check_problems(reader, n)) or []:
                    if problem not in problems:
                        problems.append(problem)
    audit = attempt(reader.audit)
    if audit and current is not None:
        found = audit_limits_problem(reader.path, audit, current)
        if found and found not in problems:
            problems.append(found)
    return problems


LIMITS = (("f_max", "N"), ("k_max", "N/m"), ("tau", "s"))


def limits_problem(path: str, model_profile: Any, session_profile: Any) -> str | None:
    """Where the current model's copy of the limits disagrees with the patient's /profile
    (the one source of the limits a run uses; ``fit --profile`` replaces both), naming both
    places; None when they agree."""
    if model_profile is None:
        return f"{path}: /model has no profile: the limits a run uses cannot be checked"
    for key, unit in LIMITS:
        a, b = getattr(model_profile, key), getattr(session_profile, key)
        if a != b:
            return (f"{path}: /model/profile {key} is {a:g} {unit} but /profile {key} is "
                    f"{b:g} {unit} (the patient's limits)")
    return None


def audit_limits_problem(path: str, audit: list[dict[str, Any]], model: Any) -> str | None:
    """Where the audit's record of the fit that made the current model (the profile's limits
    it was fitted with, in the fit entry's details) disagrees with /model/profile, naming
    both places; None when they agree or the fit recorded no limits (sessions before it)."""
    fit_id = model.attrs.get("fit_id")
    for entry in reversed(audit):
        details = entry.get("details") or {}
        if entry.get("action") != "fit" or details.get("fit_id") != fit_id:
            continue
        recorded = details.get("profile") or {}
        for key, unit in LIMITS:
            if key in recorded and model.profile is not None \
                    and recorded[key] != getattr(model.profile, key):
                return (f"{path}: /model/profile {key} is {getattr(model.profile, key):g} "
                        f"{unit} but audit entry {entry.get('seq')} (the fit of {fit_id}) "
                        f"recorded {recorded[key]:g} {unit}")
        return None
    return None


def check_problems(reader: SessionReader, name: str) -> list[str]:
    """Where a stored check disagrees with itself: its ``passed`` with its own datasets
    (``collided``, ``run_index``) and ``max_collision_probability``, its attributes with its
    summary (runs, collisions, passed, the settings it tested). Each problem names both
    places. Verify lists them; the safety gate refuses such a check (exit 4)."""
    where = f"{reader.path}: /checks/{name}"
    attrs = reader.check_attrs(name)
    arrays = reader.check_arrays(name, ["run_index", "collided", "clearance"])
    n = int(np.asarray(arrays["run_index"]).shape[0])
    k = int(np.count_nonzero(arrays["collided"]))
    stored = attrs.get("summary")
    summary: dict[str, Any] = stored if isinstance(stored, dict) else {}
    problems: list[str] = []

    def differ(a: str, va: Any, b: str, vb: Any) -> None:
        problems.append(f"{where}: {a} is {va!r} but {b} is {vb!r}")

    if attrs.get("runs") != n:
        differ("attribute runs", attrs.get("runs"), "the length of its run_index dataset", n)
    text = attrs.get("task_yaml")
    if isinstance(text, str) and text:
        task = task_from_text(text, f"{where}/task_yaml")
    else:
        task = reader.task()
    clearance = np.asarray(arrays["clearance"], dtype=float)
    if task is not None and clearance.ndim == 2 and clearance.shape[0] == n:
        # a run collided when the handle reached a wall (rlfd_cli.workflow.checking)
        hit = (clearance < 0 if task.reach > 0 else clearance <= 0).any(axis=1)
        collided = np.asarray(arrays["collided"]).astype(bool).reshape(-1)
        if collided.shape != hit.shape or (collided != hit).any():
            differ("the count of its collided dataset", k,
                   "the count of runs its clearance dataset shows at a wall",
                   int(hit.sum()))
    if summary.get("runs") != n:
        differ("summary runs", summary.get("runs"), "the length of its run_index dataset", n)
    if summary.get("collisions") != k:
        differ("summary collisions", summary.get("collisions"),
               "the count of its collided dataset", k)
    allowed = summary.get("max_collision_probability")
    if not isinstance(allowed, int | float) or isinstance(allowed, bool):
        problems.append(f"{where}: summary max_collision_probability is missing or not a "
                        "number")
    else:
        verdict = n > 0 and k / n <= float(allowed)
        if bool(attrs.get("passed")) != verdict:
            differ("attribute passed", attrs.get("passed"),
                   f"its datasets' verdict ({k} of {n} runs collided, at most "
                   f"{float(allowed):g} allowed)", verdict)
    if summary.get("passed") != attrs.get("passed"):
        differ("attribute passed", attrs.get("passed"), "summary passed", summary.get("passed"))
    found = summary.get("settings")
    settings: dict[str, Any] = found if isinstance(found, dict) else {}
    for key in ("tuning", "tank", "limits"):
        if key in attrs and key in settings and attrs[key] != settings[key]:
            differ(f"attribute {key}", attrs[key], f"summary settings.{key}", settings[key])
    return problems


def added_problems(reader: SessionReader, names: set[str]) -> list[str]:
    """What verify would find in the objects ``names`` (a change's new or moved objects,
    without the leading /): their layout and sizes, seals and checksums, and the checks of
    the items they belong to (:func:`content_problems` with ``only``)."""
    h5, path = reader.h5, reader.path
    problems: list[str] = []
    for item in (h5, h5.get("audit")):  # changed by every commit
        try:
            if item is not None:
                check_seal(item, path)
        except RlfdError as exc:
            problems.append(str(exc))
    for name in sorted(names):
        try:
            link = h5.get(name, getlink=True)
            if not isinstance(link, h5py.HardLink):
                problems.append(f"{path}: /{name} is not a hard link")
                continue
            item = h5[name]
            if isinstance(item, h5py.Dataset):
                problem = dataset_problem(item)
                if problem:
                    problems.append(f"{path}: /{name} {problem}")
                    continue
            if isinstance(item, h5py.Dataset) and read_by_content_checks(name):
                continue  # read below, with the reader's checks
            check_object(item, path, seal_only=name == "audit")  # the audit: read below
        except RlfdError as exc:
            problems.append(str(exc))
    # an item is named by its group: the members of a new run, trial or model are read there
    groups = {"/".join(name.split("/")[:depth]) for name in names
              for depth in range(1, name.count("/") + 2)}
    for problem in content_problems(reader, groups):
        if problem not in problems:
            problems.append(problem)
    return problems
