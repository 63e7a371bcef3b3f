"""Which schedule a command uses on a layout, and the layouts stored runs were made on.

A task-parameterised model (``rlfd fit --task-parameterised``) reproduces its schedule for
any layout with the frames it was fitted with; a plain model has one schedule, learnt on the
session's /task, and ``--task`` only moves the walls around it (baseline (a) of issue 13).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from rlfd_cli.errors import InputError, IntegrityError
from rlfd_cli.files.layout_store import StoredLayout, layout_for, layout_names, read_layout
from rlfd_cli.files.records import StoredModel
from rlfd_cli.files.session import SessionReader
from rlfd_cli.files.session_store import SessionFile
from rlfd_cli.files.task import LoadedTask
from rlfd_cli.model.interface import of_stored
from rlfd_cli.model.schedule import Schedule


@dataclass(frozen=True)
class LayoutSchedule:
    """The schedule for a layout: ``reproduced`` for the layout by a task-parameterised
    model, else the model's own; ``new_layout`` when the layout is not the session's /task
    (its runs then record it under /layouts)."""

    schedule: Schedule
    reproduced: bool
    new_layout: bool


def schedule_on(model: StoredModel, reader: SessionReader,
                loaded: LoadedTask | None) -> LayoutSchedule:
    """The schedule ``model`` gives on ``loaded`` (None: the session's /task). A layout whose
    frames differ from the model's (another number of gaps, other names or order) is an
    input error naming its file."""
    if loaded is None:
        return LayoutSchedule(model.schedule, False, False)
    new = loaded.task != reader.task()
    fitted = of_stored(model)
    if not fitted.layout_dependent or not new:
        return LayoutSchedule(model.schedule, False, new)
    if model.profile is None:
        raise IntegrityError("the model has no profile to take its limits from",
                             path=reader.path)
    try:
        schedule = fitted.schedule_on(loaded.task, model.profile,
                                      what=f"the task {loaded.source}")
    except ValueError as exc:
        raise InputError(f"cannot reproduce model {model.attrs.get('fit_id')} on this "
                         f"layout: {exc}", path=loaded.source) from None
    return LayoutSchedule(schedule, True, True)


def layout_for_runs(h5: SessionFile, on_layout: LayoutSchedule, loaded: LoadedTask | None,
                    fit_id: str, session: Path) -> str | None:
    """The /layouts group the runs of one command name (reused when the model already ran
    on the layout: one group per model and layout, never one per run); None on /task."""
    if loaded is None or not on_layout.new_layout:
        return None
    return layout_for(h5, text=loaded.text, task=loaded.task, source=loaded.source,
                      fit_id=fit_id, path=str(session),
                      schedule=on_layout.schedule if on_layout.reproduced else None)


PLAIN_MODEL_NOTE = ("model {fit_id} is a plain model: --task runs its schedule, learnt on "
                    "the session's layout, on {source} unchanged (fit --task-parameterised "
                    "to reproduce it for a new layout)")


def stored_layouts(reader: SessionReader) -> dict[str, StoredLayout]:
    """Every stored layout by name, read with its checks."""
    return {name: read_layout(reader, name) for name in layout_names(reader.h5)}


def layout_summary(layout: StoredLayout, runs: list[str]) -> dict[str, object]:
    """What inspect and report say about one stored layout (docs/json-output.md)."""
    return {"name": layout.name, "task_id": layout.task.task_id,
            "task_source": layout.attrs.get("task_source"), "fit_id": layout.fit_id,
            "schedule_source": layout.attrs.get("schedule_source"),
            "gaps": {g.name: {"centre_m": list(g.centre), "width_m": g.width,
                              "wall_angle_deg": g.wall_angle_deg} for g in layout.task.gaps},
            "runs": runs}
