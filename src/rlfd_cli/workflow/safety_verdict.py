"""Page 1's safety verdict: whether the current model passed ``rlfd check``, per layout it
was checked on, and, for a failed check, whether any safety setting could help (the
capacity problems that no stiffness within k_max can cure, rlfd_cli.control.tuning)."""

from __future__ import annotations

from typing import Any

from rlfd_cli.files.records import StoredModel
from rlfd_cli.files.session import SessionReader


def safety_verdict(reader: SessionReader, model: StoredModel | None) -> dict[str, Any]:
    """Whether the current model passed its safety check, by the safety gate's own rules
    (workflow.gate): ``status`` passed / failed / not_checked, from the latest ``rlfd
    check`` of this model (same fit and schedule) on each layout and reference it was
    checked with (``by_layout``); failed when it failed on any. A latest pass that an
    earlier failure with settings at least as strict still stands against (the gate refuses
    to assist then) counts as that failure, with the pass named in ``not_undone_by``. The
    top-level fields are those of the check that decides (the failed one, else the latest):
    its layout, runs, collision probability with its 95 % Wilson interval, the allowed
    probability and the settings it was made with."""
    from rlfd_cli.control.phase import checked_reference
    from rlfd_cli.model.schedule import schedule_digest
    from rlfd_cli.workflow.gate import failure_not_undone, model_checks, tested_settings

    names = reader.check_names()
    fit_id = None if model is None else str(model.attrs.get("fit_id"))
    verdict: dict[str, Any] = {"status": "not_checked", "current_fit_id": fit_id,
                               "checks_in_session": len(names), "by_layout": []}
    if model is None:
        verdict["reason"] = "no model fitted yet"
        return verdict
    digest = schedule_digest(model.schedule)
    seen: list[tuple[Any, str]] = []  # (layout, reference): a Task is compared by content
    for name, attrs, layout in model_checks(reader, digest, fit_id, None):
        reference = checked_reference(attrs)
        if (layout, reference) in seen:
            continue  # an older check of a layout and reference checked again since
        seen.append((layout, reference))
        entry = _entry(name, attrs, reference)
        standing = (failure_not_undone(reader, digest, fit_id, layout,
                                       as_run(tested_settings(attrs), model, layout), reference)
                    if attrs.get("passed") and layout is not None else None)
        if standing is not None:
            entry = {**_entry(*standing, reference), "not_undone_by": name}
        verdict["by_layout"].append(entry)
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


def as_run(tested: Any, model: StoredModel, layout: Any) -> Any:
    """A passing check's settings as the run the gate would weigh them as: a check stored
    before its limits were (no k_max, no handle radius: NaN) runs with the model's k_max
    and the layout's handle, as gate.decide fills them from the profile and the task."""
    from dataclasses import replace

    def known(value: float) -> bool:
        return value == value  # not NaN

    return replace(tested,
                   k_max=tested.k_max if known(tested.k_max) else model.schedule.k_max,
                   handle_radius=(tested.handle_radius if known(tested.handle_radius)
                                  else layout.handle_radius))


def _entry(name: str, attrs: dict[str, Any], reference: str) -> dict[str, Any]:
    """One check's line of the verdict (``by_layout``)."""
    summary = attrs.get("summary") or {}
    layout = str(attrs.get("task_id") or summary.get("task_id") or "")
    return {"status": "passed" if attrs.get("passed") else "failed", "check": name,
            "layout": layout or None, "reference": reference, "runs": summary.get("runs"),
            "seed": summary.get("seed"), "collisions": summary.get("collisions"),
            "collision_probability": summary.get("collision_probability"),
            "collision_ci95": summary.get("collision_ci95"),
            "max_collision_probability": summary.get("max_collision_probability"),
            "settings": summary.get("settings"), "recorded_utc": attrs.get("recorded_utc")}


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
