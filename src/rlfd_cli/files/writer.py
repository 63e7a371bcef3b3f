"""Writing a session's content (inside :meth:`rlfd_cli.files.session_store.SessionWriter.
change`): every group, dataset and attribute as :mod:`rlfd_cli.files.spec` lays it out, with
units from there. Members are appended, never overwritten."""

from __future__ import annotations

import json
from typing import Any

import h5py
import numpy as np
from numpy.typing import NDArray

from rlfd_cli.errors import InputError, IntegrityError
from rlfd_cli.files.audit import utc_now
from rlfd_cli.files.hdf5_data import printable, set_attr, write_array, write_text
from rlfd_cli.files.naming import next_name, trial_stem
from rlfd_cli.files.profile import LoadedProfile, Profile
from rlfd_cli.files.schedule_store import write_schedule
from rlfd_cli.files.spec import (
    ASSISTANCE,
    CHECK,
    CHECKS,
    GMM,
    MULTI_LAYOUT_VERSION,
    OPTIONAL_RUN_UNITS,
    PROFILE,
    RUN_UNITS,
    TRIAL,
    TRIAL_GROUPS,
    TRIAL_TASK,
    WARPS,
    WARPS_GROUP,
)
from rlfd_cli.files.task import LoadedTask
from rlfd_cli.model.gmm import GaussianMixture, KSelection
from rlfd_cli.model.schedule import Schedule


# -- writing ----------------------------------------------------------------------------------
def write_profile(h5: h5py.File, profile: Profile, text: str, source: str) -> None:
    """Store the profile snapshot the session uses (only when it has none yet)."""
    group = h5.create_group("profile")
    write_text(group, "yaml", text)
    _profile_attrs(group, profile, source)

def _profile_attrs(group: h5py.Group, profile: Profile, source: str) -> None:
    group.attrs["patient_id"] = profile.patient_id
    group.attrs["f_max"] = profile.f_max
    group.attrs["k_max"] = profile.k_max
    group.attrs["tau"] = profile.tau
    group.attrs["notes"] = printable(profile.notes or "")
    group.attrs["source"] = printable(source)
    group.attrs["units_json"] = json.dumps(PROFILE.attr_units())

def write_task(h5: h5py.File, text: str, task_id: str, source: str) -> None:
    """Store the task definition the simulated trials used (once)."""
    group = h5.create_group("task")
    write_text(group, "yaml", text)
    group.attrs["task_id"] = printable(task_id)
    group.attrs["source"] = printable(source)

def add_trial(h5: h5py.File, kind: str, t: NDArray, position: NDArray,
              force: NDArray | None, attrs: dict[str, Any], *,
              task_text: str | None = None) -> str:
    """Append a new trial under /<kind>/<stem>_<n> (:func:`trial_stem`); returns its name.
    Never overwrites. ``task_text``: the YAML of the layout the trial was made on, stored
    as its ``task_yaml`` (``attrs`` then carry its ``task_id``)."""
    parent = h5.require_group(kind)
    name = next_name(parent, trial_stem(h5, kind))
    group = parent.create_group(name)
    write_array(group, "t", t, TRIAL.unit("t"))
    write_array(group, "position", position, TRIAL.unit("position"))
    if force is not None:
        write_array(group, "force", force, TRIAL.unit("force"))
    if task_text is not None:
        write_text(group, TRIAL_TASK, task_text)
    group.attrs["recorded_utc"] = utc_now()
    group.attrs["n_samples"] = len(t)
    group.attrs["sample_rate_hz"] = float(1.0 / np.median(np.diff(t)))
    group.attrs["units_json"] = json.dumps(TRIAL.units())
    for key, value in attrs.items():
        set_attr(group, key, value)
    return name

def mark_multi_layout(h5: h5py.File) -> None:
    """Record that the session now holds a trial on a layout other than /task's: raise its
    format version to :data:`MULTI_LAYOUT_VERSION` (a version-1 session cannot hold one:
    its callers refuse that first)."""
    version = int(h5.attrs.get("format_version", 2))
    if version == 1:
        raise InputError("a version-1 session holds one layout; record other layouts in a "
                         "new session")
    if version < MULTI_LAYOUT_VERSION:
        h5.attrs["format_version"] = MULTI_LAYOUT_VERSION

def write_model(h5: h5py.File, gmm: GaussianMixture, selection: KSelection,
                schedule: Schedule, attrs: dict[str, Any], profile: Profile,
                profile_text: str, profile_source: str) -> str:
    """Store a new /model; an existing one moves to /model_history/fit_<n>. Returns fit id."""
    history = h5.require_group("model_history")
    if "model" in h5:
        old_id = str(h5["model"].attrs["fit_id"])
        h5.move("model", f"model_history/{old_id}")
    fit_id = next_name(history, "fit")
    model = h5.create_group("model")
    model.attrs["fit_id"] = fit_id
    model.attrs["created_utc"] = utc_now()
    profile_group = model.create_group("profile")
    write_text(profile_group, "yaml", profile_text)
    _profile_attrs(profile_group, profile, profile_source)

    g = model.create_group("gmm")
    write_array(g, "weights", gmm.weights, GMM.unit("weights"))
    write_array(g, "means", gmm.means, GMM.unit("means"), columns="t,x1,x2")
    write_array(g, "covariances", gmm.covariances, GMM.unit("covariances"), columns="t,x1,x2")
    g.attrs["K"] = gmm.n_components
    g.attrs["columns"] = "t,x1,x2"
    g.attrs["bic_k"] = selection.k_values
    g.attrs["bic"] = selection.bic
    g.attrs["k_rule"] = selection.rule
    for key, value in attrs.items():  # the trials used, the seed and the fit options
        set_attr(g, key, value)

    write_schedule(model.create_group("schedule"), schedule)
    return fit_id

def write_warps(model: h5py.Group, warps: dict[str, tuple[NDArray, NDArray]],
                t_canonical: float) -> None:
    """Store each demonstration's warp knots (t from its first sample, canonical time tau),
    both in s, under ``model``/warps, with the canonical duration (s) as an attribute."""
    group = model.create_group(WARPS)
    group.attrs["t_canonical"] = float(t_canonical)
    for name, (t, tau) in warps.items():
        write_array(group, name, np.column_stack([t, tau]), WARPS_GROUP.data[0].units,
                    columns="t,tau")

def add_run(h5: h5py.File, arrays: dict[str, NDArray], attrs: dict[str, Any]) -> str:
    """Append an assisted run under /assistance/run_<n>; returns its name."""
    parent = h5.require_group(ASSISTANCE)
    name = next_name(parent, "run")
    group = parent.create_group(name)
    for key, units in RUN_UNITS.items():
        write_array(group, key, arrays[key], units)
    for key, units in OPTIONAL_RUN_UNITS.items():
        if key in arrays:
            write_array(group, key, arrays[key], units)
    group.attrs["recorded_utc"] = utc_now()
    for key, value in attrs.items():
        set_attr(group, key, value)
    return name

def add_check(h5: h5py.File, arrays: dict[str, NDArray], attrs: dict[str, Any]) -> str:
    """Append a safety check under /checks/check_<n> (``arrays``: its datasets by name, each
    stored with the units :data:`rlfd_cli.files.spec.CHECK` gives it); returns its name."""
    parent = h5.require_group(CHECKS)
    name = next_name(parent, "check")
    group = parent.create_group(name)
    for key, data in arrays.items():
        write_array(group, key, data, CHECK.unit(key))
    group.attrs["recorded_utc"] = utc_now()
    for key, value in attrs.items():
        set_attr(group, key, value)
    return name


def ensure_profile(h5: h5py.File, loaded: LoadedProfile | None, path: str) -> None:
    """Write the profile snapshot into a new session; a new session needs ``--profile``."""
    if "profile" in h5:
        return
    if "audit" in h5:  # an existing session without its profile snapshot
        raise IntegrityError("has no /profile (the profile snapshot is missing)", path=path)
    if loaded is None:
        raise InputError("a new session needs --profile PROFILE.yaml", path=path)
    write_profile(h5, loaded.profile, loaded.text, loaded.source)


def ensure_task(h5: h5py.File, loaded: LoadedTask, session: str) -> None:
    """Store /task (the session's first task) when the session has none yet. Refused (exit
    2; the change is not committed) when the session holds trials imported without a task:
    a trial without its own task_yaml is read as made on /task (files.session.trial_task),
    so a /task stored after them would label them with a task nothing checked them on."""
    if "task" in h5:
        return
    taskless = [name for kind in TRIAL_GROUPS if kind in h5
                for name, group in h5[kind].items() if TRIAL_TASK not in group]
    if taskless:
        shown = ", ".join(taskless[:3]) + (f" and {len(taskless) - 3} more"
                                           if len(taskless) > 3 else "")
        raise InputError(
            f"holds {shown}, imported without a task: a task stored now ({loaded.source}) "
            "would be taken as theirs; record on a task in a new session (here, only CSV "
            "imports without --task); this change was not written", path=session)
    write_task(h5, loaded.text, loaded.task.task_id, loaded.source)


def copy_session_parts(h5: h5py.File, source: h5py.File, names: tuple[str, ...], *,
                       session_id: str, previous: str, version: int) -> None:
    """``rlfd record --continue-from``: copy the groups ``names`` that ``source`` (opened
    with its checks) holds into the new session ``h5``, and record where they came from
    (root and /model ``continued_from_session_id``; version 3 when the source is)."""
    for name in names:
        if name in source:
            source.copy(source[name], h5, name=name)
    if version >= MULTI_LAYOUT_VERSION:  # copied trials on several layouts
        h5.attrs["format_version"] = MULTI_LAYOUT_VERSION
    h5.attrs["continued_from_session_id"] = session_id
    h5.attrs["continued_from_file"] = previous
    h5["model"].attrs["continued_from_session_id"] = session_id
