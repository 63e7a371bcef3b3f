"""Page 1's safety verdict: whether the current model passed ``rlfd check``, per layout it
was checked on, and, for a failed check, whether any safety setting could help (the
capacity problems that no stiffness within k_max can cure, rlfd_cli.control.tuning)."""

from __future__ import annotations

from typing import Any

from rlfd_cli.files.records import StoredModel
from rlfd_cli.files.session import SessionReader


def safety_verdict(reader: SessionReader, model: StoredModel | None) -> dict[str, Any]:
    """Whether the current model passed its safety check: ``status`` passed / failed /
    not_checked, from the latest ``rlfd check`` of this model (same fit and schedule) on
    each layout it was checked on (``by_layout``); failed when it failed on any layout.
    The top-level fields are those of the check that decides (the failed one, else the
    latest): its layout, runs, collision probability with its 95 % Wilson interval, the
    allowed probability and the settings it was made with."""
    from rlfd_cli.model.schedule import schedule_digest

    names = reader.check_names()
    fit_id = None if model is None else str(model.attrs.get("fit_id"))
    verdict: dict[str, Any] = {"status": "not_checked", "current_fit_id": fit_id,
                               "checks_in_session": len(names), "by_layout": []}
    if model is None:
        verdict["reason"] = "no model fitted yet"
        return verdict
    digest = schedule_digest(model.schedule)
    seen: set[str] = set()
    for name in reversed(names):
        attrs = reader.check_attrs(name)
        if attrs.get("fit_id") != fit_id or attrs.get("schedule_sha256") != digest:
            continue
        summary = attrs.get("summary") or {}
        layout = str(attrs.get("task_id") or summary.get("task_id") or "")
        if layout in seen:
            continue  # an older check on a layout checked again since
        seen.add(layout)
        verdict["by_layout"].append({
            "status": "passed" if attrs.get("passed") else "failed", "check": name,
            "layout": layout or None, "runs": summary.get("runs"), "seed": summary.get("seed"),
            "collisions": summary.get("collisions"),
            "collision_probability": summary.get("collision_probability"),
            "collision_ci95": summary.get("collision_ci95"),
            "max_collision_probability": summary.get("max_collision_probability"),
            "settings": summary.get("settings"), "recorded_utc": attrs.get("recorded_utc")})
    if verdict["by_layout"]:
        failed = [c for c in verdict["by_layout"] if c["status"] == "failed"]
        verdict.update((failed or verdict["by_layout"])[0])
        verdict["by_layout"] = verdict["by_layout"][::-1]  # oldest first
        if failed:
            verdict["capacity_problems"] = _capacity(reader, model, failed[0]["check"])
        return verdict
    if names:
        other = reader.check_attrs(names[-1]).get("fit_id")
        verdict["reason"] = (f"the latest check ({names[-1]}) was made on model {other}, "
                             f"not on the current model {fit_id}" if other != fit_id else
                             f"the current model's schedule changed after {names[-1]}")
    else:
        verdict["reason"] = "rlfd check was never run on this session"
    return verdict


def _capacity(reader: SessionReader, model: StoredModel, check: str) -> list[str]:
    """The capacity problems of the model on the layout of ``check`` (a failed check): the
    gaps where no stiffness schedule within k_max keeps a full push off a wall from where
    the learnt path passes (then ``check --tune`` cannot pass either). The plain model's
    schedule is the same on every layout; a task-parameterised model's is made per layout,
    so on another layout than /task's nothing is said."""
    from rlfd_cli.control.tuning import capacity_problems
    from rlfd_cli.files.task import task_from_text
    from rlfd_cli.model.interface import of_stored

    text = reader.check_attrs(check).get("task_yaml")
    task = task_from_text(text, f"{reader.path}:/checks/{check}") if text else reader.task()
    if task is None or (of_stored(model).layout_dependent and task != reader.task()):
        return []
    schedule = model.schedule
    return capacity_problems(task, schedule.f_max, schedule.k_max, schedule)
