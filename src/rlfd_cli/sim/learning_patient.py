"""A simulated patient who learns from practice and slacks when the robot does the work.

Built on :class:`rlfd_cli.sim.people.PatientStyle` (arm impedance, tremor, the naive plan
from A toward the decoy B'), with state that carries from trial to trial and session to
session (docs/method.md, "Assist-as-needed across sessions"):

* **Coordination** (error-based learning with retention, Thoroughman & Shadmehr 2000; Smith
  et al. 2006, one state): the patient's plan is the naive minimum-jerk movement A -> B' plus
  a correction d(t), a smooth curve through M knots over the movement time. After trial n,
  per knot, d_{n+1} = a d_n + b u_n (e_task + eta e_felt): e_task the task error mu(t) - x(t)
  (the therapist's mean path, which the patient followed in the demonstrations, minus where
  the handle went), e_felt = x(t) - plan(t) the correction the robot made and the patient
  felt (guidance teaches a little; ``guidance_gain`` eta), u_n the effort. So the aim moves
  from B' toward B, and the path bends through the gaps. With the robot holding the handle
  on mu, e_task is small and learning comes only from eta (Emken et al. 2007). Between
  sessions the correction keeps ``session_retention`` of its value.
* **Tremor** falls with practice toward a floor: A_{n+1} = A_f + (A_n - A_f) exp(-lambda).
* **Effort** u in [u_min, 1] scales the arm impedance (how firmly the patient drives the
  handle along their own plan). With r_n = the robot's share of the correction in trial n,
  1 - RMS|x - mu| / RMS|plan - mu| clipped to [0, 1] (0 for the patient alone),
  u_{n+1} = u_n + alpha (1 - depth r_n - u_n): effort falls when the robot does the work
  (slacking, Emken et al. 2007) and recovers when it does not.

Everything is seeded: a trial's randomness comes from the generator the caller passes.
Arrays: t (n,) s; positions (n, 2) m.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rlfd_cli.sim.people import PatientStyle, hermite_path, minimum_jerk

FloatArray = NDArray[np.float64]

#: The patient's style before any practice (the defaults of sim.people).
STYLE = PatientStyle()


@dataclass(frozen=True)
class LearningParameters:
    """How the patient learns and slacks (per trial unless stated; see the module doc)."""

    retention: float = 0.99  # a: share of the correction kept from one trial to the next
    learning_rate: float = 0.1  # b: share of the (effort-weighted) error learnt per trial
    guidance_gain: float = 0.15  # eta: weight of the felt correction x - plan
    session_retention: float = 0.9  # share of the correction kept between sessions
    knots: int = 21  # M: knots of the correction curve over the movement time
    tremor_floor: float = 1.0  # N: tremor amplitude practice tends to
    tremor_decay: float = 0.004  # lambda: per trial
    slack_rate: float = 0.25  # alpha: share of the gap to the effort target closed per trial
    slack_depth: float = 0.6  # depth: effort target 1 - depth * r (r = robot's share)
    effort_min: float = 0.3  # u_min
    min_plan_error: float = 0.001  # m: below this RMS plan error there is nothing to correct

    def __post_init__(self) -> None:
        unit = ("retention", "learning_rate", "guidance_gain", "session_retention",
                "slack_rate", "slack_depth", "effort_min")
        bad = [n for n in unit if not 0.0 <= getattr(self, n) <= 1.0]
        if self.knots < 2:
            bad.append("knots")
        if self.tremor_floor < 0 or self.tremor_decay < 0 or self.min_plan_error <= 0:
            bad.append("tremor_floor/tremor_decay/min_plan_error")
        if bad:
            raise ValueError(f"learning parameter out of range: {', '.join(bad)}")

    def as_attrs(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class LearningState:
    """What carries over: correction (M, 2) m at knot times over [0, t_ref] s, effort (1),
    tremor amplitude (N), and counters."""

    t_ref: float
    correction: FloatArray
    effort: float = 1.0
    tremor_amplitude: float = STYLE.tremor_amplitude
    trials: int = 0
    sessions: int = 0
    history: list[dict[str, Any]] = field(default_factory=list)  # per trial; JSON values

    @classmethod
    def fresh(cls, t_ref: float, params: LearningParameters,
              style: PatientStyle = STYLE) -> LearningState:
        return cls(float(t_ref), np.zeros((params.knots, 2)),
                   tremor_amplitude=style.tremor_amplitude)

    @property
    def knot_times(self) -> FloatArray:
        return np.linspace(0.0, self.t_ref, self.correction.shape[0])

    def to_json(self) -> dict[str, Any]:
        """Plain JSON-ready values (the history keeps the last 50 trials)."""
        return {"t_ref_s": self.t_ref, "correction_m": self.correction.tolist(),
                "effort": self.effort, "tremor_amplitude_n": self.tremor_amplitude,
                "trials": self.trials, "sessions": self.sessions,
                "history": self.history[-50:]}

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> LearningState:
        correction = np.asarray(doc["correction_m"], dtype=float)
        if correction.ndim != 2 or correction.shape[1] != 2 or correction.shape[0] < 2 \
                or not np.isfinite(correction).all():
            raise ValueError("correction_m must be a finite (M, 2) list with M >= 2")
        return cls(float(doc["t_ref_s"]), correction, float(doc["effort"]),
                   float(doc["tremor_amplitude_n"]), int(doc["trials"]),
                   int(doc["sessions"]), list(doc.get("history", [])))


def style_now(state: LearningState, style: PatientStyle = STYLE) -> PatientStyle:
    """The PatientStyle of the next trial: arm impedance scaled by effort, current tremor."""
    return replace(style, arm_stiffness=style.arm_stiffness * state.effort,
                   arm_damping=style.arm_damping * state.effort,
                   tremor_amplitude=state.tremor_amplitude)


def learning_plan(task: Any, state: LearningState, style: PatientStyle,
                  rng: np.random.Generator, t: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The patient's plan for one trial: position and velocity (n, 2) at times t (n,) s.

    The naive movement (minimum jerk A -> B' with the style's aim error and duration jitter,
    drawn from ``rng`` exactly as :func:`rlfd_cli.sim.people.patient_intention`) plus the
    learnt correction, a C1 curve through the knots (held after the last)."""
    aim = np.asarray(task.decoy, dtype=float) + rng.normal(0.0, style.aim_error, 2)
    duration = task.movement_time * (1.0 + style.duration_jitter * rng.normal())
    pos, vel = minimum_jerk(np.asarray(task.start, dtype=float), aim, max(duration, 0.5), t)
    d_pos, d_vel = hermite_path(state.knot_times, state.correction, t)
    return pos + d_pos, vel + d_vel


def knot_average(state: LearningState, t: FloatArray, values: FloatArray) -> FloatArray:
    """Hat-weighted average (M, 2) of values (n, 2) around each knot; ticks after t_ref count
    for the last knot. Knots with no weight get 0."""
    knots = state.knot_times
    h = knots[1] - knots[0]
    tau = np.minimum(t, state.t_ref)
    weights = np.maximum(0.0, 1.0 - np.abs(tau[None, :] - knots[:, None]) / h)  # (M, n)
    total = weights.sum(axis=1)
    return (weights @ values) / np.where(total > 0, total, 1.0)[:, None]


def robot_share(plan: FloatArray, position: FloatArray, reference: FloatArray,
                min_plan_error: float) -> float:
    """r in [0, 1]: the share of the plan's error (RMS |plan - mu|) that did not show in the
    movement (RMS |x - mu|), i.e. that the robot corrected."""
    plan_error = float(np.sqrt(np.mean(np.sum((plan - reference) ** 2, axis=1))))
    if plan_error < min_plan_error:
        return 0.0
    moved_error = float(np.sqrt(np.mean(np.sum((position - reference) ** 2, axis=1))))
    return float(np.clip(1.0 - moved_error / plan_error, 0.0, 1.0))


def after_trial(state: LearningState, params: LearningParameters, t: FloatArray,
                plan: FloatArray, position: FloatArray, reference: FloatArray) -> LearningState:
    """The state after one trial: t (n,) s; plan, position, reference = mu(t) (n, 2) m.

    A trial cut short (protective stop) is learnt from over the ticks it has."""
    n = min(t.shape[0], position.shape[0], plan.shape[0], reference.shape[0])
    t, plan, position, reference = t[:n], plan[:n], position[:n], reference[:n]
    if n < 2:
        return state
    e_task = knot_average(state, t, reference - position)
    e_felt = knot_average(state, t, position - plan)
    gain = params.learning_rate * state.effort
    correction = params.retention * state.correction + gain * (
        e_task + params.guidance_gain * e_felt)
    correction[0] = 0.0  # the movement starts at A: nothing to correct there
    r = robot_share(plan, position, reference, params.min_plan_error)
    effort = state.effort + params.slack_rate * (1.0 - params.slack_depth * r - state.effort)
    effort = float(np.clip(effort, params.effort_min, 1.0))
    tremor = params.tremor_floor + (state.tremor_amplitude - params.tremor_floor) * math.exp(
        -params.tremor_decay)
    record = {"trial": state.trials, "robot_share": r, "effort": effort,
              "task_error_rms_m": float(np.sqrt(np.mean(np.sum((reference - position) ** 2,
                                                               axis=1))))}
    return LearningState(state.t_ref, correction, effort, tremor, state.trials + 1,
                         state.sessions, [*state.history, record][-50:])


def after_session(state: LearningState, params: LearningParameters) -> LearningState:
    """Between sessions the correction keeps ``session_retention`` of its value."""
    return LearningState(state.t_ref, state.correction * params.session_retention,
                         state.effort, state.tremor_amplitude, state.trials,
                         state.sessions + 1, list(state.history))


def learnt_share(state: LearningState, task: Any, reference_t: FloatArray,
                 reference: FloatArray) -> float:
    """How much of the needed correction the patient has learnt, 0..1 (1 = plan == mu):
    1 - RMS|plan - mu| / RMS|naive - mu| with the noise-free naive plan."""
    naive, _ = minimum_jerk(np.asarray(task.start, dtype=float),
                            np.asarray(task.decoy, dtype=float), task.movement_time,
                            reference_t)
    d, _ = hermite_path(state.knot_times, state.correction, reference_t)
    need = float(np.sqrt(np.mean(np.sum((reference - naive) ** 2, axis=1))))
    left = float(np.sqrt(np.mean(np.sum((reference - naive - d) ** 2, axis=1))))
    return 1.0 - left / need if need > 0 else 1.0
