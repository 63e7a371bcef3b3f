"""One interface to every model kind: fit, condition, reproduce on a layout, describe.

Commands and workflows use a fitted model through :class:`TrajectoryModel` only, so a new
model kind is one class here (and its store), not a branch in every command. Two kinds:

* :class:`PlainModel` (paper eq. 2): a GMM over (t, x1, x2) learnt on one layout. It is the
  task-parameterised model with one identity frame (one EM engine, :mod:`rlfd_cli.model.em`);
  on another layout it keeps its schedule (the walls move, the path does not).
* :class:`TaskParameterisedModel` (:mod:`rlfd_cli.model.tpgmm`): Gaussians per frame (start,
  each gap, goal); on a layout with the same gaps its frames' Gaussians are mapped there and
  pooled into a plain mixture, so its schedule follows the layout.

Both condition through the one batched conditioning (:mod:`rlfd_cli.model.conditioning`).
``limits`` are anything with ``f_max`` (N), ``k_max`` (N/m) and ``tau`` (s): a Profile.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from rlfd_cli.model.conditioning import Conditioner
from rlfd_cli.model.gmm import GaussianMixture, KSelection
from rlfd_cli.model.pipeline import BLEND_S, FitOptions, fit_demonstrations
from rlfd_cli.model.schedule import Schedule
from rlfd_cli.task.frames import TaskFrames
from rlfd_cli.task.model import Task

if TYPE_CHECKING:  # tpgmm is imported when a task-parameterised model is used
    from rlfd_cli.model.tpgmm import TaskParameterisedGMM


class Limits(Protocol):
    f_max: float
    k_max: float
    tau: float


@runtime_checkable
class TrajectoryModel(Protocol):
    """A fitted model of the demonstrations as the controller uses it."""

    #: "plain" or "task-parameterised" (stored and shown to users).
    kind: ClassVar[str]

    @property
    def layout_dependent(self) -> bool:
        """Whether its schedule on a new layout differs from the stored one (it reproduces)."""
        ...

    @property
    def frame_names(self) -> tuple[str, ...] | None:
        """The frames it is expressed in (None: the plane of the one layout it learnt)."""
        ...

    def mixture_on(self, task: Task | None) -> GaussianMixture:
        """Its (t, x1, x2) mixture on ``task`` (None: the layout it was fitted for)."""
        ...

    def condition(self, t: NDArray[np.float64], task: Task | None = None,
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """mu(t) (n, 2) m and Sigma(t) (n, 2, 2) m^2 on ``task`` (eq. 3)."""
        ...

    def schedule_on(self, task: Task | None, limits: Limits, *, what: str = "the layout",
                    ) -> Schedule:
        """The TNVIC schedule it gives on ``task`` (ValueError naming ``what`` when the layout
        is not one it can reproduce on)."""
        ...

    def describe(self) -> dict[str, Any]:
        """``kind``, ``frames`` and (task-parameterised) ``fitted_layouts``: JSON-ready."""
        ...


def _condition(mixture: GaussianMixture, t: NDArray) -> tuple[NDArray, NDArray]:
    mu, sigma = Conditioner(mixture.weights, mixture.means, mixture.covariances).condition(t)
    return mu[0], sigma[0]


@dataclass(frozen=True)
class PlainModel:
    """A GMM learnt on one layout and its schedule there (``schedule`` None: not built)."""

    gmm: GaussianMixture
    schedule: Schedule | None = None
    kind: ClassVar[str] = "plain"

    @property
    def layout_dependent(self) -> bool:
        return False

    @property
    def frame_names(self) -> tuple[str, ...] | None:
        return None

    def mixture_on(self, task: Task | None) -> GaussianMixture:
        return self.gmm

    def condition(self, t: NDArray, task: Task | None = None) -> tuple[NDArray, NDArray]:
        return _condition(self.gmm, t)

    def schedule_on(self, task: Task | None, limits: Limits, *,
                    what: str = "the layout") -> Schedule:
        if self.schedule is None:
            raise ValueError("the model has no schedule")
        return self.schedule

    def describe(self) -> dict[str, Any]:
        return {"kind": self.kind, "frames": None}

    @classmethod
    def fit(cls, times: list[NDArray], positions: list[NDArray],
            frames: list[TaskFrames] | None, options: FitOptions, limits: Limits,
            ) -> tuple[PlainModel, KSelection]:
        """Fit on the demonstrations (``frames`` unused: one layout is assumed)."""
        result = fit_demonstrations(times, positions, f_max=limits.f_max,
                                    k_max=limits.k_max, tau=limits.tau, options=options)
        return cls(result.gmm, result.schedule), result.selection


@dataclass(frozen=True)
class TaskParameterisedModel:
    """A TP-GMM, how its ends are made on a layout (``ends``, ``blend_s`` s) and the task id
    of each demonstration it was fitted on."""

    tp: TaskParameterisedGMM
    ends: str = "blend"
    blend_s: float = BLEND_S
    layouts: dict[str, str] | None = None
    #: The layout it is reproduced on when asked for ``None`` (the session's /task).
    home: Task | None = None
    kind: ClassVar[str] = "task-parameterised"

    @property
    def layout_dependent(self) -> bool:
        return True

    @property
    def frame_names(self) -> tuple[str, ...] | None:
        return tuple(self.tp.frame_names)

    def _task(self, task: Task | None) -> Task:
        chosen = self.home if task is None else task
        if chosen is None:
            raise ValueError("a task-parameterised model needs a layout to reproduce on")
        return chosen

    def mixture_on(self, task: Task | None) -> GaussianMixture:
        from rlfd_cli.model.tpgmm import mixture_on_task

        return mixture_on_task(self.tp, self._task(task), "the layout")

    def condition(self, t: NDArray, task: Task | None = None) -> tuple[NDArray, NDArray]:
        return _condition(self.mixture_on(task), t)

    def schedule_on(self, task: Task | None, limits: Limits, *,
                    what: str = "the layout") -> Schedule:
        from rlfd_cli.model.tpgmm import schedule_on_task

        return schedule_on_task(self.tp, self._task(task), limits, ends=self.ends,
                                blend_s=self.blend_s, what=what)

    def describe(self) -> dict[str, Any]:
        return {"kind": self.kind, "frames": list(self.tp.frame_names),
                "fitted_layouts": self.layouts}

    @classmethod
    def fit(cls, times: list[NDArray], positions: list[NDArray],
            frames: list[TaskFrames] | None, options: FitOptions, limits: Limits,
            ) -> tuple[TaskParameterisedModel, KSelection]:
        """Fit over the frames of each demonstration's layout (``limits`` are applied when
        a schedule is reproduced)."""
        from rlfd_cli.model.tpgmm import fit_tpgmm

        if frames is None:
            raise ValueError("a task-parameterised fit needs the frames of every demonstration")
        tp, selection = fit_tpgmm(times, positions, frames, options)
        return cls(tp, options.ends, BLEND_S), selection


#: Every model kind, by its ``kind``.
MODEL_KINDS: dict[str, type] = {PlainModel.kind: PlainModel,
                                TaskParameterisedModel.kind: TaskParameterisedModel}


def of_stored(stored: Any, home: Task | None = None) -> TrajectoryModel:
    """The :class:`TrajectoryModel` of a model as the session store reads it (an object with
    ``gmm``, ``schedule`` and ``tpgmm``: None, or the stored TP-GMM with ``model``, ``ends``,
    ``blend_s`` and ``attrs``). ``home``: the session's /task. The one place that looks at
    what kind a stored model is."""
    tp = getattr(stored, "tpgmm", None)
    if tp is None:
        return PlainModel(stored.gmm, stored.schedule)
    layouts = tp.attrs.get("demonstration_layouts") if isinstance(tp.attrs, dict) else None
    return TaskParameterisedModel(tp.model, tp.ends, tp.blend_s, layouts, home)
