"""``/model/tpgmm``: a task-parameterised model (``rlfd fit --task-parameterised``).

Stored beside /model/gmm and /model/schedule, which then hold its reproduction on the
session's /task (so every reader of a plain model reads it unchanged). Its datasets and
attributes are :data:`rlfd_cli.files.spec.TPGMM_GROUP`.

A reader refuses a /model/tpgmm that is not well formed (shapes, weights summing to 1,
symmetric positive-definite covariances, a frame definition this rlfd knows) and a
/model/gmm or /model/schedule that is not its reproduction on /task (recomputed on every
read, a few tens of ms): a stored file cannot change the schedule without the model.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import h5py
import numpy as np

from rlfd_cli.errors import IntegrityError
from rlfd_cli.files.hdf5_data import attrs_dict, read_array, set_json_attr, write_array
from rlfd_cli.files.profile import Profile
from rlfd_cli.files.schedule_store import REPRODUCTION_RTOL, schedule_difference
from rlfd_cli.files.spec import TPGMM, TPGMM_GROUP, check_group_attrs
from rlfd_cli.files.task import task_from_text
from rlfd_cli.model.gmm import GaussianMixture
from rlfd_cli.model.schedule import Schedule
from rlfd_cli.model.tpgmm import (
    LEGACY_POOLING_TEXT,
    LEVER_RAD,
    POOLING_TEXT,
    FrameEnds,
    TaskParameterisedGMM,
    mixture_on_task,
    schedule_on_task,
)
from rlfd_cli.task.frames import FRAMES_VERSION, frames_description
from rlfd_cli.task.model import Task


@dataclass(frozen=True)
class StoredTPGMM:
    """A stored task-parameterised model and what reproducing it needs."""

    model: TaskParameterisedGMM
    ends: str  # the --ends method: "blend" anchors the ends on each layout
    blend_s: float
    attrs: dict[str, Any]

    @property
    def frame_names(self) -> tuple[str, ...]:
        return self.model.frame_names


def write_tpgmm(model_group: h5py.Group, tp: TaskParameterisedGMM, *, ends: str,
                blend_s: float, layouts: dict[str, str]) -> None:
    """Store ``tp`` as ``<model_group>/tpgmm`` (``layouts``: task id per demonstration)."""
    if tp.ends is None:
        raise ValueError("a task-parameterised model to store needs its frame ends")
    g = model_group.create_group(TPGMM)
    for name, data in (("weights", tp.weights), ("means", tp.means),
                       ("covariances", tp.covariances)):
        extra = {} if name == "weights" else {"columns": "t,y1,y2"}
        write_array(g, name, data, TPGMM_GROUP.unit(name), **extra)
    g.attrs["K"] = tp.n_components
    g.attrs["P"] = tp.n_frames
    g.attrs["columns"] = "t,y1,y2"
    set_json_attr(g, "frame_names", list(tp.frame_names))
    set_json_attr(g, "frames", frames_description())
    g.attrs["frames_version"] = FRAMES_VERSION
    g.attrs["fusion"] = POOLING_TEXT
    g.attrs["t_end"] = float(tp.t_end)
    g.attrs["ends"] = ends
    g.attrs["blend_s"] = float(blend_s)
    set_json_attr(g, "frame_ends", {
        "start_in_frame": [float(v) for v in tp.ends.start_in_frame],
        "end_in_frame": [float(v) for v in tp.ends.end_in_frame],
        "start_at_rest": bool(tp.ends.start_at_rest), "end_at_rest": bool(tp.ends.end_at_rest)})
    set_json_attr(g, "demonstration_layouts", dict(layouts))
    set_json_attr(g, "units", {"weights": "1", "means": TPGMM_GROUP.unit("means"), "t_end": "s",
                               "blend_s": "s", "frame_ends": "frame units (m)"})


def reproduce(stored: StoredTPGMM, task: Task, profile: Profile, *, what: str) -> Schedule:
    """The schedule ``stored`` gives on ``task`` with the limits of ``profile``
    (:func:`rlfd_cli.model.tpgmm.schedule_on_task`). Raises ValueError (naming ``what``) when
    the task's frames are not the model's."""
    return schedule_on_task(stored.model, task, profile, ends=stored.ends,
                            blend_s=stored.blend_s, what=what)


def world_on(stored: StoredTPGMM, task: Task, what: str) -> GaussianMixture:
    return mixture_on_task(stored.model, task, what)


def read_tpgmm(g: h5py.Group, path: str, text: str | None, where: str, gmm: GaussianMixture,
               schedule: Schedule, profile: Profile) -> StoredTPGMM:
    """``<where>/tpgmm`` (the group ``g``, its seal checked) with every check (module
    docstring), given the model's GMM and schedule as read and the session's /task
    (``text``, None when it has none)."""
    name = g.name
    weights = read_array(g, "weights", path, ndim=1)
    means = read_array(g, "means", path, ndim=3)
    covs = read_array(g, "covariances", path, ndim=4)
    for label, array in (("weights", weights), ("means", means), ("covariances", covs)):
        if not np.isfinite(array).all():
            raise IntegrityError(f"{name}/{label} holds NaN or infinite values", path=path)
    k = weights.shape[0]
    p = means.shape[1]
    if k < 1 or means.shape != (k, p, 3) or covs.shape != (k, p, 3, 3):
        raise IntegrityError(f"{name}: weights {weights.shape}, means {means.shape} and "
                             f"covariances {covs.shape} disagree on K and P", path=path)
    if (weights < 0).any() or not np.isclose(weights.sum(), 1.0, atol=1e-6):
        raise IntegrityError(f"{name}/weights are not a distribution", path=path)
    if not np.allclose(covs, np.swapaxes(covs, -1, -2), rtol=1e-9, atol=0.0) or \
            (np.linalg.eigvalsh(covs)[..., 0] <= 0).any():
        raise IntegrityError(f"{name}/covariances are not symmetric positive definite",
                             path=path)
    attrs = attrs_dict(g, path)
    check_group_attrs(TPGMM_GROUP, attrs, name, path)
    if attrs["K"] != k or attrs["P"] != p or len(attrs["frame_names"]) != p:
        raise IntegrityError(f"{name}: attributes K, P, frame_names say {attrs['K']}, "
                             f"{attrs['P']}, {len(attrs['frame_names'])} but the arrays hold "
                             f"K = {k}, P = {p}", path=path)
    if attrs["frames_version"] != FRAMES_VERSION:
        raise IntegrityError(f"{name} was fitted with frame definition version "
                             f"{attrs['frames_version']}; this rlfd builds version "
                             f"{FRAMES_VERSION}: upgrade rlfd", path=path)
    ends = _frame_ends(attrs["frame_ends"], name, path)
    # a model stored before the relevance-pooled mean is reproduced as it was fitted
    lever = 0.0 if attrs.get("fusion") == LEGACY_POOLING_TEXT else LEVER_RAD
    stored = StoredTPGMM(TaskParameterisedGMM(weights, means, covs, tuple(attrs["frame_names"]),
                                              float(attrs["t_end"]), ends, lever),
                         str(attrs["ends"]), float(attrs["blend_s"]), attrs)
    if text is None:
        raise IntegrityError(f"{name} needs the session's /task, which is missing", path=path)
    try:
        task = task_from_text(text, f"{path}:/task/yaml")
        world = world_on(stored, task, "the session's /task")
        expected = reproduce(stored, task, profile, what="the session's /task")
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise IntegrityError(f"{name} cannot be reproduced on /task: {exc}", path=path) from None
    for label, got, want in (("weights", gmm.weights, world.weights),
                             ("means", gmm.means, world.means),
                             ("covariances", gmm.covariances, world.covariances)):
        scale = float(np.max(np.abs(want))) if want.size else 0.0
        if got.shape != want.shape or not np.allclose(
                got, want, rtol=REPRODUCTION_RTOL, atol=REPRODUCTION_RTOL * scale):
            raise IntegrityError(f"/{where}/gmm/{label} is not the reproduction of {name} "
                                 "on /task", path=path)
    problem = schedule_difference(schedule, expected)
    if problem:
        raise IntegrityError(f"/{where}/schedule is not the reproduction of {name} on /task: "
                             f"{problem}", path=path)
    return stored


def _frame_ends(value: Any, where: str, path: str) -> FrameEnds:
    try:
        start = np.array(value["start_in_frame"], dtype=float)
        end = np.array(value["end_in_frame"], dtype=float)
        rest = (value["start_at_rest"], value["end_at_rest"])
    except (KeyError, TypeError, ValueError):
        raise IntegrityError(f"attribute 'frame_ends' of {where} is not the frame ends",
                             path=path) from None
    if start.shape != (2,) or end.shape != (2,) or not (np.isfinite(start).all()
                                                        and np.isfinite(end).all()) or \
            not all(isinstance(r, bool) for r in rest):
        raise IntegrityError(f"attribute 'frame_ends' of {where} is not the frame ends",
                             path=path)
    return FrameEnds(start, end, rest[0], rest[1])
