"""``/layouts/layout_<n>``: the layout (task) assisted runs were made on, and its schedule.

``rlfd assist SESSION --task NEW.yaml`` stores one group per (model, layout) it used, not one
per run, and every run made there carries a ``layout`` attribute naming it (the group's
datasets and attributes: :data:`rlfd_cli.files.spec.LAYOUT`; a ``schedule`` group, only
when schedule_source is "reproduced", holds the schedule the task-parameterised model
reproduces for the layout, as /model/schedule).

A plain model's runs on another layout use /model/schedule unchanged (``schedule_source``
``model``): only the layout is stored. Readers refuse a group whose task does not validate,
whose fit_id names no stored model, whose schedule breaks the limits of that model's
profile (as /model/schedule) or, for a task-parameterised model, differs from the schedule
that model reproduces on the stored task.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import h5py
import numpy as np

from rlfd_cli.errors import IntegrityError, RlfdError
from rlfd_cli.files.audit import utc_now
from rlfd_cli.files.hdf5_data import attrs_dict, printable, read_text, write_text
from rlfd_cli.files.naming import next_name, numbered_names
from rlfd_cli.files.records import StoredModel
from rlfd_cli.files.schedule_store import (
    check_schedule,
    read_schedule,
    schedule_difference,
    write_schedule,
)
from rlfd_cli.files.sealing import check_seal
from rlfd_cli.files.session import SessionReader
from rlfd_cli.files.spec import (
    LAYOUT,
    LAYOUTS,
    MODEL_SCHEDULE,
    MULTI_LAYOUT_VERSION,
    REPRODUCED,
    check_group_attrs,
)
from rlfd_cli.files.task import task_from_text
from rlfd_cli.files.writer import mark_multi_layout
from rlfd_cli.model.interface import of_stored
from rlfd_cli.model.schedule import Schedule
from rlfd_cli.task.model import Task


@dataclass(frozen=True)
class StoredLayout:
    """A stored layout: its task, the YAML it came from, and the schedule its runs used
    (None: the model's /model/schedule, for a plain model)."""

    name: str
    task: Task
    text: str
    schedule: Schedule | None
    attrs: dict[str, Any]

    @property
    def fit_id(self) -> str:
        return str(self.attrs["fit_id"])


def layout_names(h5: h5py.File) -> list[str]:
    return numbered_names(h5[LAYOUTS], "layout") if LAYOUTS in h5 else []


def find_layout(h5: h5py.File, fit_id: str, task: Task, path: str) -> str | None:
    """The stored layout of model ``fit_id`` on ``task`` (same validated task), if any: runs
    on a layout already used share its group."""
    for name in layout_names(h5):
        group = h5[f"{LAYOUTS}/{name}"]
        if str(group.attrs.get("fit_id", "")) != fit_id:
            continue
        text = read_text(group, "task", path)
        if task_from_text(text, f"{path}:/{LAYOUTS}/{name}/task") == task:
            return name
    return None


def add_layout(h5: h5py.File, *, text: str, task: Task, source: str, fit_id: str,
               schedule: Schedule | None) -> str:
    """Store a new /layouts/layout_<n> (the reproduced ``schedule``, or None for the model's
    own); returns its name. Never overwrites."""
    mark_multi_layout(h5)  # an older rlfd would take these runs for runs on /task
    parent = h5.require_group(LAYOUTS)
    name = next_name(parent, "layout")
    group = parent.create_group(name)
    write_text(group, "task", text)
    group.attrs["fit_id"] = fit_id
    group.attrs["task_id"] = printable(task.task_id)
    group.attrs["task_source"] = printable(source)
    group.attrs["schedule_source"] = MODEL_SCHEDULE if schedule is None else REPRODUCED
    group.attrs["created_utc"] = utc_now()
    if schedule is not None:
        write_schedule(group.create_group("schedule"), schedule)
    return name


def layout_for(h5: h5py.File, *, text: str, task: Task, source: str, fit_id: str,
               schedule: Schedule | None, path: str) -> str:
    """The /layouts group of model ``fit_id`` on ``task``: the stored one (one group per
    model and layout, never one per run), else a new one (:func:`add_layout`)."""
    found = find_layout(h5, fit_id, task, path)
    if found is not None:
        return found
    return add_layout(h5, text=text, task=task, source=source, fit_id=fit_id,
                      schedule=schedule)


def model_for_fit(reader: SessionReader, fit_id: str) -> StoredModel:
    """The stored model (current or in /model_history) with ``fit_id``."""
    if reader.has_model() and str(reader.h5["model"].attrs.get("fit_id", "")) == fit_id:
        return reader.model()
    where = f"model_history/{fit_id}"
    if where in reader.h5:
        return reader.model(where)
    raise IntegrityError(f"no stored model {fit_id!r} (named by a layout or run)",
                         path=reader.path)


def read_layout(reader: SessionReader, name: str,
                model: StoredModel | None = None) -> StoredLayout:
    """/layouts/<name>, with every check (see the module docstring). ``model``: the model
    with the layout's fit_id when the caller has it already."""
    path = reader.path
    try:
        group = reader.h5[f"{LAYOUTS}/{name}"]
    except KeyError:
        raise IntegrityError(f"missing group /{LAYOUTS}/{name}", path=path) from None
    if not isinstance(group, h5py.Group):
        raise IntegrityError(f"/{LAYOUTS}/{name} is not a group", path=path)
    check_seal(group, path)
    attrs = attrs_dict(group, path)
    where = group.name
    check_group_attrs(LAYOUT, attrs, where, path)
    text = read_text(group, "task", path)
    try:
        task = task_from_text(text, f"{path}:{where}/task")
    except Exception as exc:  # a stored task that does not validate is damage, not input
        first = str(exc).splitlines()[0] if str(exc) else "invalid"
        raise IntegrityError(f"{where}/task is not a valid task: {first}", path=path) from None
    if model is None or str(model.attrs.get("fit_id")) != attrs["fit_id"]:
        model = model_for_fit(reader, str(attrs["fit_id"]))
    schedule = None
    kind = of_stored(model)  # what kind of model, behind the one interface
    if attrs["schedule_source"] == MODEL_SCHEDULE:
        if kind.layout_dependent:
            raise IntegrityError(f"{where}: model {attrs['fit_id']} is task-parameterised, "
                                 "so its layouts must hold the reproduced schedule", path=path)
        if "schedule" in group:
            raise IntegrityError(f"{where} holds a schedule but says its runs used the "
                                 "model's", path=path)
    else:
        if not kind.layout_dependent:
            raise IntegrityError(f"{where}: model {attrs['fit_id']} is not task-parameterised "
                                 "and cannot reproduce a schedule", path=path)
        if "schedule" not in group or not isinstance(group["schedule"], h5py.Group):
            raise IntegrityError(f"missing group {where}/schedule", path=path)
        check_seal(group["schedule"], path)
        schedule, dt = read_schedule(group["schedule"], path)
        if model.profile is None:
            raise IntegrityError(f"model {attrs['fit_id']} has no profile", path=path)
        check_schedule(schedule, dt, model.profile, f"{where}/schedule", path)
        try:
            expected = kind.schedule_on(task, model.profile, what=f"{where}/task")
        except (ValueError, np.linalg.LinAlgError) as exc:
            raise IntegrityError(f"model {attrs['fit_id']} cannot be reproduced on "
                                 f"{where}/task: {exc}", path=path) from None
        problem = schedule_difference(schedule, expected)
        if problem:
            raise IntegrityError(f"{where}/schedule is not what model {attrs['fit_id']} "
                                 f"reproduces on its task: {problem}", path=path)
    return StoredLayout(name, task, text, schedule, attrs)


def layout_problems(reader: SessionReader, runs: list[str] | None = None) -> list[str]:
    """Every stored layout that does not read, and every run (of ``runs``; None: all)
    naming a layout that is not stored or belongs to another model (empty when all read)."""
    problems: list[str] = []
    fits: dict[str, str] = {}
    try:
        names = layout_names(reader.h5)
    except Exception as exc:
        return [f"{reader.path}: cannot list /{LAYOUTS}: {exc}"]
    version = reader.attrs.get("format_version")
    if names and isinstance(version, int) and version < MULTI_LAYOUT_VERSION:
        problems.append(f"{reader.path}: holds runs on other layouts (/{LAYOUTS}) but its "
                        f"format_version is {version}, not {MULTI_LAYOUT_VERSION}")
    for name in names:
        try:
            fits[name] = read_layout(reader, name).fit_id
        except RlfdError as exc:
            problems.append(str(exc))
    try:
        runs = reader.run_names() if runs is None else runs
    except RlfdError:
        return problems  # the run checks name it
    for run in runs:
        try:
            attrs = reader.run_attrs(run)
        except RlfdError:
            continue
        layout = attrs.get("layout")
        if layout is None:
            continue
        if layout not in fits and layout not in names:
            problems.append(f"{reader.path}: /assistance/{run} names layout {layout!r}, "
                            f"which is not stored under /{LAYOUTS}")
        elif layout in fits and fits[layout] != attrs.get("fit_id"):
            problems.append(f"{reader.path}: /assistance/{run} was made with "
                            f"{attrs.get('fit_id')} but its layout {layout} with "
                            f"{fits[layout]}")
    return problems
