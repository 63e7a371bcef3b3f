"""What the readers return: stored trials, models, runs and layouts as plain values."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rlfd_cli.files.profile import Profile
from rlfd_cli.model.gmm import GaussianMixture, KSelection
from rlfd_cli.model.schedule import Schedule
from rlfd_cli.task.model import Task


@dataclass(frozen=True)
class TrialRecord:
    """A stored trial: t (N,) s, position (N, 2) m, force (N, 2) N or None."""

    name: str
    kind: str
    t: NDArray[np.float64]
    position: NDArray[np.float64]
    force: NDArray[np.float64] | None
    attrs: dict[str, Any] = field(default_factory=dict)

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    @property
    def sample_rate_hz(self) -> float:
        return float(1.0 / np.median(np.diff(self.t)))

@dataclass(frozen=True)
class StoredModel:
    """A fitted model as stored under /model (or /model_history/fit_<n>)."""

    gmm: GaussianMixture
    selection: KSelection
    schedule: Schedule
    attrs: dict[str, Any]
    profile_yaml: str
    #: The validated profile the model was fitted with: the one source of the limits the
    #: controller enforces (the schedule was checked against it when read).
    profile: Profile | None = None
    #: The task-parameterised model (/model/tpgmm), when the fit was one; the GMM and the
    #: schedule above are then its reproduction on the session's /task (checked when read).
    tpgmm: Any = None

@dataclass(frozen=True)
class RunRecord:
    """A stored assisted run: arrays by name (see RUN_UNITS) and its outcome attributes."""

    name: str
    arrays: dict[str, NDArray[np.float64]]
    attrs: dict[str, Any]

@dataclass(frozen=True)
class Layout:
    """One layout of the session's game and the trials made on it (names in stored order)."""

    task_id: str
    task: Task
    text: str
    demonstrations: tuple[str, ...] = ()
    unassisted: tuple[str, ...] = ()
