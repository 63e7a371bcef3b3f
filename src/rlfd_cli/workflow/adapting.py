"""``rlfd adapt`` and ``rlfd record --continue-from``: assistance carried from session to
session.

* :func:`adapt_session` reads the session's assisted runs made with its current model, applies
  :func:`rlfd_cli.model.adaptation.adapt`, and stores the result as a new model version
  (``write_model``: the old one moves to /model_history) with a ``/model/adaptation`` group
  saying what changed and why, in one audited commit.
* :func:`continue_session` starts the next session of the same patient: profile, task,
  demonstrations, the current (possibly adapted) model and the simulated patient's state are
  copied, so ``rlfd assist`` on the new session applies the adapted assistance.
* :func:`adaptation_summary` is what ``inspect`` and the report show.

``/model/adaptation`` (only in adapted models) is laid out in
:data:`rlfd_cli.files.spec.ADAPTATION_GROUP` and stored by :mod:`rlfd_cli.files.adaptation_store`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from rlfd_cli.control.phase import read_indices
from rlfd_cli.errors import InputError, IntegrityError
from rlfd_cli.files.adaptation_store import read_adaptation, write_adaptation
from rlfd_cli.files.opening import open_for_reading
from rlfd_cli.files.profile import Profile, effective_floor
from rlfd_cli.files.records import StoredModel
from rlfd_cli.files.session import SessionReader, read_session
from rlfd_cli.files.session_store import SessionWriter
from rlfd_cli.files.verification import verify_session
from rlfd_cli.files.writer import copy_session_parts, write_model
from rlfd_cli.files.yaml_input import validate_text
from rlfd_cli.model.adaptation import (
    AdaptationLaw,
    AdaptationStep,
    adapt,
    tangent_normal_error,
    window_centres,
)

_GMM_OWN = {"K", "columns", "bic_k", "bic", "k_rule", "fit_id", "created_utc"}


def _model_profile(reader: SessionReader, model: StoredModel) -> tuple[Profile, str, str]:
    text = model.profile_yaml
    profile = validate_text(Profile, text, f"{reader.path}:/model/profile/yaml", what="profile")
    source = str(reader.group_attrs("model/profile").get("source", ""))
    return profile, text, source


@dataclass(frozen=True)
class AdaptResult:
    """What ``rlfd adapt`` did: the model ids, the step, and the one-line reason."""

    session: str
    from_fit_id: str
    new_fit_id: str
    base_fit_id: str
    step: AdaptationStep
    reason: str
    runs: list[str]


def _runs_of(reader: SessionReader, fit_id: str,
             elsewhere: list[str] | None = None) -> tuple[list[str], list[tuple], float]:
    """Patient runs made with model ``fit_id`` on the session's /task: names, (t, e_TN) per
    run, success rate. Runs on another layout (``layout``, rlfd assist --task) followed
    another schedule or other walls, so they say nothing about this one (``elsewhere``
    collects their names)."""
    model = reader.model()
    theta = model.schedule.theta
    names, errors, successes = [], [], []
    for name in reader.run_names():
        attrs = reader.run_attrs(name)
        if attrs.get("mode") != "patient" or str(attrs.get("fit_id")) != fit_id:
            continue
        if attrs.get("layout") is not None:
            if elsewhere is not None:
                elsewhere.append(name)
            continue
        run = reader.run(name)
        t, position, target = run.arrays["t"], run.arrays["position"], run.arrays["target"]
        # the frame of the index each tick read: the clock's, or the stored phase's
        # (--reference progress), so the error is taken in the frame of its own target
        idx = read_indices(t.shape[0], theta.shape[0], model.schedule.dt,
                           run.arrays.get("phase"))
        names.append(name)
        errors.append((t, tangent_normal_error(position, target, theta[idx])))
        successes.append(bool(attrs.get("success")))
    return names, errors, float(np.mean(successes)) if successes else 0.0


def _reason(step: AdaptationStep, law: AdaptationLaw) -> str:
    parts = []
    for axis, new, old in (("k_n", step.scale_n, step.previous_n),
                           ("k_t", step.scale_t, step.previous_t)):
        lower = int(np.sum(new < old - 1e-9))
        higher = int(np.sum(new > old + 1e-9))
        parts.append(f"{axis} lowered in {lower}, raised in {higher} of {new.shape[0]} "
                     f"stretches (mean scale {old.mean():.2f} -> {new.mean():.2f})")
    return (f"{'; '.join(parts)}; success {step.success_rate:.0%} of {step.n_runs} run(s), "
            f"target {law.target_success:.0%}")


def adapt_session(session: Path, law: AdaptationLaw, argv: list[str]) -> AdaptResult:
    """Derive the next assistance from the session's runs with its current model and store
    it as a new model version (one audited commit)."""
    with SessionWriter(session, argv, must_exist=True) as writer:
        with read_session(session) as reader:
            model = reader.fitted_model()
            fit_id = str(model.attrs["fit_id"])
            elsewhere: list[str] = []
            names, errors, success = _runs_of(reader, fit_id, elsewhere)
            if not names:
                other = (f" on the session's layout ({len(elsewhere)} were on another: "
                         f"{', '.join(elsewhere[:3])}{', ...' if len(elsewhere) > 3 else ''}; "
                         "adaptation learns from runs on the layout the model's schedule "
                         "was made for)" if elsewhere else "")
                raise InputError(f"no assisted patient runs with the current model {fit_id}"
                                 f"{other}: run rlfd assist first", path=session)
            previous = read_adaptation(reader)
            profile, text, source = _model_profile(reader, model)
            gmm_attrs = {k: v for k, v in reader.group_attrs("model/gmm").items()
                         if k not in _GMM_OWN}
            session_id = reader.attrs.get("session_id")
        schedule = model.schedule
        if previous is None:
            k_t_learnt, k_n_learnt = schedule.k_t, schedule.k_n
            base_fit_id, scales = fit_id, None
        else:
            k_t_learnt = previous.arrays["k_t_learnt"]
            k_n_learnt = previous.arrays["k_n_learnt"]
            if k_t_learnt.shape != schedule.t.shape or k_n_learnt.shape != schedule.t.shape:
                raise IntegrityError("/model/adaptation: learnt stiffness and schedule differ "
                                     "in length", path=session)
            base_fit_id = str(previous.attrs.get("base_fit_id", fit_id))
            centres = window_centres(float(schedule.t[-1]), law.window_s)
            old = previous.arrays["window_centre_s"]
            scales = (np.interp(centres, old, previous.arrays["scale_t"]),
                      np.interp(centres, old, previous.arrays["scale_n"]))
        floor = effective_floor(profile)
        step = adapt(schedule.t, schedule.sigma_t, schedule.sigma_n, k_t_learnt, k_n_learnt,
                     scales, errors, success, floor, law)
        adapted = replace(schedule, k_t=step.k_t, k_n=step.k_n, c_t=schedule.tau * step.k_t,
                          c_n=schedule.tau * step.k_n)
        reason = _reason(step, law)
        details = {"from_fit_id": fit_id, "base_fit_id": base_fit_id, "runs": names,
                   "success_rate": success, "k_floor_n_per_m": floor, "law": law.as_attrs(),
                   "mean_scale_t": float(step.scale_t.mean()),
                   "mean_scale_n": float(step.scale_n.mean())}
        with writer.change("adapt", f"{fit_id} adapted: {reason}", details=details) as h5:
            new_id = write_model(h5, model.gmm, model.selection, adapted, gmm_attrs, profile,
                                 text, source)
            write_adaptation(h5, {
                "window_centre_s": step.centres, "z_t": step.z_t, "z_n": step.z_n,
                "previous_scale_t": step.previous_t, "previous_scale_n": step.previous_n,
                "scale_t": step.scale_t, "scale_n": step.scale_n,
                "k_t_learnt": k_t_learnt, "k_n_learnt": k_n_learnt}, {
                "base_fit_id": base_fit_id, "adapted_from_fit_id": fit_id,
                "session_id": session_id, "k_floor_n_per_m": floor,
                "success_rate": success, "target_success": law.target_success,
                "n_runs": len(names), "reason": reason}, names, law.as_attrs())
    return AdaptResult(str(session), fit_id, new_id, base_fit_id, step, reason, names)


def adaptation_summary(reader: SessionReader) -> dict[str, Any] | None:
    """Inspect/report view of the current model's adaptation (None: model as fitted)."""
    if not reader.has_model():
        return None
    record = read_adaptation(reader)
    if record is None:
        return None
    a, attrs = record.arrays, record.attrs
    model = reader.model()
    share_n = float(np.mean(model.schedule.k_n) / np.mean(a["k_n_learnt"]))
    share_t = float(np.mean(model.schedule.k_t) / np.mean(a["k_t_learnt"]))
    return {
        "fit_id": model.attrs.get("fit_id"), "base_fit_id": attrs.get("base_fit_id"),
        "adapted_from_fit_id": attrs.get("adapted_from_fit_id"),
        "stiffness_share_of_learnt": {"t": share_t, "n": share_n},
        "scale_n": {"min": float(a["scale_n"].min()), "max": float(a["scale_n"].max()),
                    "mean": float(a["scale_n"].mean())},
        "scale_t": {"min": float(a["scale_t"].min()), "max": float(a["scale_t"].max()),
                    "mean": float(a["scale_t"].mean())},
        "windows": int(a["scale_n"].shape[0]),
        "k_floor_n_per_m": attrs.get("k_floor_n_per_m"),
        "success_rate": attrs.get("success_rate"), "target_success":
            attrs.get("target_success"), "n_runs": attrs.get("n_runs"),
        "reason": attrs.get("reason"),
    }


def format_adaptation(doc: dict[str, Any]) -> str:
    """The one line ``rlfd inspect`` prints for an adapted model."""
    share = doc["stiffness_share_of_learnt"]
    return (f"adapted   {doc['fit_id']} from {doc['adapted_from_fit_id']} (learnt "
            f"{doc['base_fit_id']}): mean k_n {share['n']:.0%}, k_t {share['t']:.0%} of the "
            f"learnt; floor {doc['k_floor_n_per_m']:g} N/m; success "
            f"{doc['success_rate']:.0%} of {doc['n_runs']} run(s), target "
            f"{doc['target_success']:.0%}")


# -- the next session ---------------------------------------------------------------------
COPIED = ("profile", "task", "demonstrations", "model", "simulated_patient")


def continue_session(new: Path, previous: Path, argv: list[str]) -> dict[str, Any]:
    """Create session ``new`` for the same patient from ``previous``: its profile, task,
    demonstrations, current model (adapted or not) and simulated patient's state (when
    there is one) are copied in one audited commit."""
    if new.exists():
        raise InputError("already exists: --continue-from starts a new session file",
                         path=new)
    if new.resolve() == previous.resolve():
        raise InputError("--continue-from names the session itself", path=new)
    with read_session(previous) as reader:
        problems = verify_session(reader)
        if problems:
            raise IntegrityError(f"does not verify ({problems[0]}): nothing was written",
                                 path=previous)
        if not reader.has_model():
            raise InputError("has no model to continue from: run rlfd fit (and rlfd adapt) "
                             "first", path=previous)
        model = reader.model()
        attrs = reader.attrs
        patient, session_id = str(attrs["patient_id"]), str(attrs.get("session_id"))
        source_version = attrs.get("format_version", 2)
        fit_id = str(model.attrs["fit_id"])
        adapted = read_adaptation(reader) is not None
    details = {"continued_from_file": str(previous), "continued_from_session_id": session_id,
               "fit_id": fit_id, "adapted": adapted}
    summary = (f"continued from {previous.name} (session {session_id[:8]}, model {fit_id}"
               f"{', adapted' if adapted else ''})")
    with SessionWriter(new, argv) as writer, writer.change(
            "record", summary, patient_id=patient, details=details) as h5:
        source = open_for_reading(previous)
        try:
            copy_session_parts(h5, source, COPIED, session_id=session_id,
                               previous=str(previous), version=int(source_version))
        finally:
            source.close()
    return {"session": str(new), "patient_id": patient, "continued_from": str(previous),
            "continued_from_session_id": session_id, "fit_id": fit_id, "adapted": adapted}
