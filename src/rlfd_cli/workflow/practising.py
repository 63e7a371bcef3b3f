"""``rlfd practise``: a session of the simulated patient who learns and slacks
(:mod:`rlfd_cli.sim.learning_patient`), with its state stored in the session.

The patient practises ``trials`` assisted runs with the session's current model (through the
same safety layer as ``rlfd assist``; stored under /assistance with mode ``patient``, so
``rlfd adapt`` uses them), then ``probes`` trials alone (stored under /unassisted). The state
before and after goes into ``/simulated_patient/state_<n>`` (JSON text, one per practise), so
the next session (``rlfd record NEXT.h5 --continue-from S.h5`` copies the group) resumes the
same patient. A state from another session first gets the between-session forgetting.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rlfd_cli.console import warn
from rlfd_cli.control.phase import DEFAULT_REFERENCE, phase_law
from rlfd_cli.control.tnvic import control_table
from rlfd_cli.control.tuning import apply_tuning, floor_of
from rlfd_cli.errors import CheckFailedError, InputError
from rlfd_cli.files.patient_store import add_state, latest_state
from rlfd_cli.files.session import read_session as open_session
from rlfd_cli.files.session_store import SessionWriter
from rlfd_cli.files.spec import UNASSISTED
from rlfd_cli.files.task import task_from_text
from rlfd_cli.files.writer import add_run, add_trial
from rlfd_cli.geometry import evaluate_path
from rlfd_cli.model.schedule import schedule_digest
from rlfd_cli.sim.learning_patient import (
    LearningParameters,
    LearningState,
    after_session,
    after_trial,
    learning_plan,
    style_now,
)
from rlfd_cli.sim.people import tremor
from rlfd_cli.sim.practice import practise_alone, practise_assisted
from rlfd_cli.sim.robot import RobotParameters, sensor_noise
from rlfd_cli.sim.scenarios import run_rng, run_ticks
from rlfd_cli.workflow import gate
from rlfd_cli.workflow.assisting import AssistOptions, run_arrays, run_events, safety_limits
from rlfd_cli.workflow.outcomes import outcome_attrs, person_run_attrs, run_attrs


@dataclass(frozen=True)
class PractiseResult:
    """What a practise session did: runs and probes (name, success, collisions) and the
    patient's state after it."""

    runs: list[dict[str, Any]]
    probes: list[dict[str, Any]]
    state: dict[str, Any]
    resumed: bool


def practise_session(session: Path, trials: int, probes: int, seed: int,
                     argv: list[str], reference: str = DEFAULT_REFERENCE, *,
                     unchecked: bool = False) -> PractiseResult:
    """Simulate one session of the learning patient and commit it (one audited change);
    ``reference``: where the controller reads its schedule (rlfd_cli.control.phase).
    Assisted runs pass the safety gate (rlfd_cli.workflow.gate) and run the passing check's
    settings; ``unchecked`` runs without one (recorded)."""
    params = RobotParameters()
    with SessionWriter(session, argv, must_exist=True) as writer:
        with open_session(session) as reader:
            model = reader.fitted_model()
            task_text = reader.task_text()
            if task_text is None:
                raise InputError("the session has no task (imported from CSV): the "
                                 "simulated patient needs one", path=session)
            task = task_from_text(task_text, f"{session}:/task/yaml")
            stored = latest_state(reader)
            session_id = str(reader.attrs.get("session_id"))
            schedule = model.schedule
            limits_of = gate.session_limits(reader, model)  # /profile, the model agreeing
            decision = gate.decide(
                reader, schedule_digest(schedule), model.attrs.get("fit_id"), task,
                k_max=limits_of.k_max, f_max=limits_of.f_max, command="practise",
                session=session, request=gate.Request(reference=reference,
                                                      unchecked=unchecked or trials == 0))
        settings = decision.settings
        if trials and settings.tank.enabled:
            raise CheckFailedError(
                f"refusing to practise: {decision.check} passed with the energy tank, which "
                "the practice simulator does not run; check without --tank, or use rlfd "
                "assist", path=session)
        schedule = apply_tuning(schedule, task, settings.tuning, phase_law(reference))
        limits = safety_limits(AssistOptions(max_speed=settings.max_speed,
                                             force_trip=settings.force_trip,
                                             stiffness_rise_limit=settings.stiffness_rise_limit),
                               schedule.k_max, schedule.f_max, task)
        table = control_table(schedule, limits, phase_law(reference))
        if trials and decision.check is None:
            warn(f"running unchecked (--unchecked): {decision.reason}; recorded in the audit "
                 "and with every run")
        learning = LearningParameters(**stored[1]) if stored else LearningParameters()
        if stored is None:
            state = LearningState.fresh(float(schedule.t[-1]), learning)
        else:
            state = LearningState.from_json(stored[0])
            if state.history and state.history[-1].get("session_id") != session_id:
                state = after_session(state, learning)
        before = state.to_json()
        n = run_ticks(table, params)
        t = np.arange(n) * params.dt
        reference = schedule.mu[np.minimum(np.arange(n), schedule.t.shape[0] - 1)]
        runs, probe_trials = [], []
        for i in range(trials):
            index = i  # within this command (README, "Seeds"), not the session's count
            pos, vel, shake, noise, style = _draw(task, state, run_rng(seed, index), t, params)
            log = practise_assisted(table, limits, table.k_t[:, None], table.k_n[:, None],
                                    pos[:, None], vel[:, None], shake[:, None],
                                    (noise[0][:, None], noise[1][:, None]),
                                    np.array([style.arm_stiffness]),
                                    np.array([style.arm_damping]), schedule.f_max, params)[0]
            person = {"model": "learning-patient", "effort": state.effort,
                      "tremor_amplitude": state.tremor_amplitude, "trials_before": state.trials}
            runs.append((log, run_attrs(
                log, table, limits, task, mode="patient", seed=seed, run_index=index,
                fit_id=model.attrs.get("fit_id"), task_source="session:/task",
                **person_run_attrs(log, schedule.f_max, schedule.k_max, schedule.tau,
                                   run_events(log, table, limits), params, person, False),
                **decision.attrs(),
                **({"stiffness_floor_factor": settings.floor_factor}
                   if settings.floor_factor else {}),
                wall_floor_factor=floor_of(settings.tuning))))
            state = _learn(state, learning, t, pos, log.position, reference, session_id)
        for q in range(probes):
            rng = np.random.default_rng([int(seed), q, 1])  # probe q of this command
            pos, vel, shake, noise, style = _draw(task, state, rng, t, params)
            alone = practise_alone(task.start, pos[:, None], vel[:, None], shake[:, None],
                                   (noise[0][:, None], noise[1][:, None]),
                                   np.array([style.arm_stiffness]),
                                   np.array([style.arm_damping]), schedule.f_max, params)[0]
            outcome = outcome_attrs(evaluate_path(alone.position, task))
            probe_trials.append((alone, {
                "source": "simulator:learning-patient-alone", "kind": "unassisted",
                "seed": seed, "run_index": q, "task_id": task.task_id,
                "person": {"model": "learning-patient", "effort": state.effort,
                           "tremor_amplitude": state.tremor_amplitude},
                "robot": params.as_attrs(), **outcome}))
            state = _learn(state, learning, t, pos, alone.position, reference, session_id)
        done = sum(bool(a["success"]) for _, a in runs)
        summary = (f"learning patient: {len(runs)} assisted run(s), {done} successful; "
                   f"{len(probe_trials)} probe(s) alone (seed {seed}); effort "
                   f"{before['effort']:.2f} -> {state.effort:.2f}")
        out_runs, out_probes = [], []
        with writer.change("assist", summary, details={"learning": learning.as_attrs(),
                                                      **decision.attrs()}) as h5:
            for log, attrs in runs:
                name = add_run(h5, run_arrays(log, table), attrs)
                out_runs.append({"name": name, "success": bool(attrs["success"]),
                                 "collisions": int(attrs["collisions"]),
                                 "stop_reason": attrs["stop_reason"]})
            for probe, attrs in probe_trials:
                name = add_trial(h5, UNASSISTED, probe.t, probe.position, probe.force, attrs)
                out_probes.append({"name": name, "success": bool(attrs["success"]),
                                   "collisions": int(attrs["collisions"])})
            add_state(h5, {"before": before, "after": state.to_json(),
                           "parameters": learning.as_attrs(), "session_id": session_id,
                           "runs": [r["name"] for r in out_runs],
                           "probes": [p["name"] for p in out_probes]})
    return PractiseResult(out_runs, out_probes, state.to_json(), stored is not None)


def _draw(task: Any, state: LearningState, rng: np.random.Generator, t: np.ndarray,
          params: RobotParameters):
    style = style_now(state)
    pos, vel = learning_plan(task, state, style, rng, t)
    shake = tremor(rng, t, style.tremor_amplitude, style.tremor_hz)
    noise = sensor_noise(rng, t.shape[0], params.sensor_noise)
    return pos, vel, shake, noise, style


def _learn(state: LearningState, learning: LearningParameters, t: np.ndarray,
           plan: np.ndarray, position: np.ndarray, reference: np.ndarray,
           session_id: str) -> LearningState:
    r = position.shape[0]
    new = after_trial(state, learning, t[:r], plan[:r], position, reference[:r])
    if new.history:
        new.history[-1]["session_id"] = session_id
    return new
