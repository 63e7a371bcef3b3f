"""``rlfd fit``: learn the model and schedule from a session's demonstrations and store it."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from rlfd_cli import console
from rlfd_cli.errors import InputError, IntegrityError
from rlfd_cli.files.profile import LoadedProfile
from rlfd_cli.files.session import DEMONSTRATIONS, read_back_model, read_session, write_model
from rlfd_cli.files.session_store import SessionWriter
from rlfd_cli.model.pipeline import (
    FitOptions,
    FitResult,
    TooFewSamplesError,
    fit_demonstrations,
)

MIN_TRIALS = 2  # variability needs at least two demonstrations


@dataclass(frozen=True)
class FitReport:
    fit_id: str
    result: FitResult
    trials: list[str]
    profile_source: str


def fit_session(session: Path, profile: LoadedProfile | None, options: FitOptions,
                argv: list[str]) -> FitReport:
    """Fit the session's demonstrations (all of them) and store the model, keeping history."""
    with SessionWriter(session, argv, must_exist=True) as writer:
        with read_session(session) as reader:
            trials = reader.trials(DEMONSTRATIONS)
            stored, stored_text, stored_attrs = reader.profile()
        if len(trials) < MIN_TRIALS:
            raise InputError(f"{len(trials)} demonstration(s) in the session; fitting needs at "
                             f"least {MIN_TRIALS} (rlfd record adds them)", path=session)
        if len(trials) < 3:
            console.warn("variability learnt from fewer than 3 demonstrations is unreliable")
        if profile is not None and profile.profile.patient_id != stored.patient_id:
            raise InputError(
                f"patient_id: profile is for {profile.profile.patient_id!r} but the session "
                f"belongs to {stored.patient_id!r}", path=profile.source)
        chosen = profile.profile if profile else stored
        text = profile.text if profile else stored_text
        source = profile.source if profile else f"session:{stored_attrs.get('source', '')}"
        try:
            result = fit_demonstrations(
                [tr.t for tr in trials], [tr.position for tr in trials],
                f_max=chosen.f_max, k_max=chosen.k_max, tau=chosen.tau, options=options)
        except TooFewSamplesError as exc:
            raise InputError(str(exc), path=session) from None
        names = [tr.name for tr in trials]
        attrs = {"trials": names, "t_end": result.t_end, "n_samples": result.n_samples,
                 "n_fit_samples": result.n_fit_samples, **options.as_attrs()}
        summary = (f"fitted K={result.gmm.n_components} on {len(names)} trial(s); "
                   f"profile {source}")
        with writer.change("fit", summary, details={"trials": names}) as h5:
            fit_id = write_model(h5, result.gmm, result.selection, result.schedule, attrs,
                                 chosen, text, source)
            try:  # never commit a model that the readers would refuse
                read_back_model(h5, session)
            except IntegrityError as exc:
                raise InputError(f"the fitted model is not valid, nothing written ("
                                 f"{str(exc).removeprefix(f'{session}: ')[:200]}); check the "
                                 "demonstrations' units and values", path=session) from None
    return FitReport(fit_id, result, names, source)
