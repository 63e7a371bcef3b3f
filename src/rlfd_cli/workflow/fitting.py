"""``rlfd fit``: learn the model and schedule from a session's demonstrations and store it."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rlfd_cli import console
from rlfd_cli.control.tuning import capacity_problems
from rlfd_cli.errors import InputError, IntegrityError
from rlfd_cli.files.csv_trials import MAX_ABS_POSITION
from rlfd_cli.files.profile import LoadedProfile
from rlfd_cli.files.session import SessionReader, read_back_model, read_session
from rlfd_cli.files.session_store import SessionWriter
from rlfd_cli.files.spec import DEMONSTRATIONS
from rlfd_cli.files.tpgmm_store import write_tpgmm
from rlfd_cli.files.writer import write_model, write_profile, write_warps
from rlfd_cli.model.alignment import AlignmentError, warp_range
from rlfd_cli.model.interface import TaskParameterisedModel
from rlfd_cli.model.pipeline import (
    BLEND_S,
    FitOptions,
    FitResult,
    TooFewSamplesError,
    fit_demonstrations,
)
from rlfd_cli.model.tpgmm import (
    TaskParameterisedGMM,
    fit_tpgmm,
    layout_anchor,
    prepare_tp_fit,
)
from rlfd_cli.task.model import Task

MIN_TRIALS = 2  # variability needs at least two demonstrations

#: A demonstration is flagged when its held-out score (mean log density per sample, at the
#: chosen K) is this many nats below the median of the others: its samples are on average
#: e^2 = 7.4 times less likely under the model of the other demonstrations than theirs.
FLAG_NATS = 2.0


@dataclass(frozen=True)
class FitReport:
    fit_id: str
    result: FitResult
    trials: list[str]
    profile_source: str
    replaced: str | None = None
    flagged: list[dict[str, object]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    frames: list[str] | None = None  # a task-parameterised model's frames
    warps: dict[str, dict[str, object]] | None = None  # per demonstration, warp_summary


def choose_trials(names: list[str], include: list[str] | None,
                  exclude: list[str] | None, session: Path) -> list[str]:
    """The demonstrations to fit: ``include`` (in session order) or all, minus ``exclude``;
    a name the session does not hold is an error naming the option."""
    for option, wanted in (("--trials", include), ("--exclude", exclude)):
        unknown = [n for n in wanted or [] if n not in names]
        if unknown:
            raise InputError(f"{option}: no demonstration {', '.join(unknown)} in the session "
                             f"(it holds {', '.join(names) or 'none'})", path=session)
    chosen = [n for n in names if include is None or n in include]
    return [n for n in chosen if n not in (exclude or [])]


def flag_demonstrations(names: list[str], selection) -> list[dict[str, object]]:
    """Demonstrations whose held-out score at the chosen K is FLAG_NATS below the median of
    the others (None without held-out scores)."""
    if selection.cv_score is None:
        return []
    j = int(np.flatnonzero(selection.k_values == selection.chosen)[0])
    scores = selection.cv_score[j]
    out = []
    for g, name in enumerate(names):
        others = float(np.median(np.delete(scores, g)))
        if others - scores[g] > FLAG_NATS:
            out.append({"trial": name, "heldout_score": float(scores[g]),
                        "median_of_others": others})
    return out


def warp_summary(names: list[str], result: FitResult) -> dict[str, dict[str, object]] | None:
    """Per demonstration: the slowest and fastest local rate of its warp (canonical s per
    s), its largest shift from a uniform rescaling (s) and whether it is extreme (None
    without alignment)."""
    if result.alignment is None:
        return None
    out: dict[str, dict[str, object]] = {}
    for name, warp in zip(names, result.alignment.warps, strict=True):
        r = warp_range(warp)
        out[name] = {"rate_min": r.rate_min, "rate_max": r.rate_max,
                     "shift_max_s": r.shift_max_s, "extreme": r.extreme}
    return out


def fit_session(session: Path, profile: LoadedProfile | None, options: FitOptions,
                argv: list[str], *, include: list[str] | None = None,
                exclude: list[str] | None = None,
                task_parameterised: bool = False) -> FitReport:
    """Fit the session's demonstrations (all, or ``include`` minus ``exclude``) and store the
    model, keeping the earlier one in /model_history. Warnings go to stderr and the report.
    ``task_parameterised``: a TP-GMM over the frames of each demonstration's layout, stored
    under /model/tpgmm with its reproduction on /task as /model/gmm and /model/schedule."""
    notes: list[str] = []
    with SessionWriter(session, argv, must_exist=True) as writer:
        with read_session(session) as reader:
            all_names = reader.trial_names(DEMONSTRATIONS)
            keep = choose_trials(all_names, include, exclude, session)
            trials = [tr for tr in reader.trials(DEMONSTRATIONS) if tr.name in keep]
            stored, stored_text, stored_attrs = reader.profile()
            home = reader.task()  # the session's /task (None in sessions imported without one)
            replaced = (str(reader.h5["model"].attrs.get("fit_id", "model"))
                        if reader.has_model() else None)
            layouts = demonstration_layouts(reader, [tr.name for tr in trials], session) \
                if task_parameterised else None
            if not task_parameterised:
                made_on = {layout.task_id for layout in reader.layouts()
                           if set(layout.demonstrations) & set(keep)}
                if len(made_on) > 1:
                    notes.append(f"the demonstrations were made on {len(made_on)} layouts "
                                 f"({', '.join(sorted(made_on))}): a plain model averages "
                                 "their paths as if on one; fit --task-parameterised learns "
                                 "each layout's")
        if len(trials) < MIN_TRIALS:
            raise InputError(f"{len(trials)} demonstration(s) selected; fitting needs at "
                             f"least {MIN_TRIALS} (rlfd record adds them)", path=session)
        if len(trials) < 3:
            notes.append(f"only {len(trials)} demonstrations: variability learnt from fewer "
                         "than 3 demonstrations is unreliable")
        for tr in trials:  # the import's bound, for trials a third-party writer stored
            if not np.all(np.abs(tr.position) <= MAX_ABS_POSITION):
                raise InputError(f"/demonstrations/{tr.name}/position: values beyond "
                                 f"{MAX_ABS_POSITION:g} m, not a planar reach in metres; "
                                 "nothing was fitted", path=session)
        if profile is not None and profile.profile.patient_id != stored.patient_id:
            raise InputError(
                f"patient_id: profile is for {profile.profile.patient_id!r} but the session "
                f"belongs to {stored.patient_id!r}", path=profile.source)
        chosen = profile.profile if profile else stored
        text = profile.text if profile else stored_text
        source = profile.source if profile else f"session:{stored_attrs.get('source', '')}"
        tp = None
        try:
            if layouts is None:
                result = fit_demonstrations(
                    [tr.t for tr in trials], [tr.position for tr in trials],
                    f_max=chosen.f_max, k_max=chosen.k_max, tau=chosen.tau, options=options)
            else:
                result, tp = fit_task_parameterised(trials, layouts, chosen, options, session)
        except TooFewSamplesError as exc:
            raise InputError(str(exc), path=session) from None
        except InputError as exc:  # the fit's own refusals (e.g. --band aligned with 2
            if exc.path is not None:  # demonstrations) name the session they refuse
                raise
            raise InputError(exc.message, path=session) from None
        except AlignmentError as exc:
            raise InputError(f"--time-alignment dtw: {exc} (demonstrations whose durations "
                             "differ by 3x or more); leave the odd one out with --exclude, "
                             "or fit with --time-alignment normalised; nothing was fitted",
                             path=session) from None
        if home is not None:  # a limit of the prescription and of where the learnt path
            # passes (not of the stiffness learnt): said before a check
            notes += [f"{problem} (expect rlfd check to fail there)" for problem in
                      capacity_problems(home, chosen.f_max, chosen.k_max, result.schedule)]
        names = [tr.name for tr in trials]
        sel = result.selection
        notes += sel.warnings
        flagged = flag_demonstrations(names, sel)
        notes += [f"{f['trial']}: held-out score {f['heldout_score']:.2f} is far below the "
                  f"others (median {f['median_of_others']:.2f}); check it, or leave it out "
                  "with --exclude" for f in flagged]
        warps = warp_summary(names, result)
        for name, w in (warps or {}).items():
            if w["extreme"]:
                notes.append(f"{name}: extreme time warp (local pace {w['rate_min']:.2f}x to "
                             f"{w['rate_max']:.2f}x the canonical, shifted up to "
                             f"{w['shift_max_s']:.2f} s): a long hesitation or a very "
                             "different pace; check it, or leave it out with --exclude")
        if replaced:
            notes.append(f"this fit replaces the current model {replaced} (kept in "
                         f"/model_history/{replaced})")
        attrs = {"trials": names, "t_end": result.t_end, "n_samples": result.n_samples,
                 "n_fit_samples": result.n_fit_samples, **options.as_attrs(),
                 **selection_attrs(sel), "flagged": [f["trial"] for f in flagged],
                 "ends": {key: (value.tolist() if isinstance(value, np.ndarray) else value)
                          for key, value in result.ends.items()}}
        attrs["band"] = result.band_method
        if result.band is not None:
            attrs["band_kernel_width_s"] = result.band.h_s
            attrs["band_heldout_coverage"] = result.band.coverage
        if result.alignment is not None and warps is not None:
            attrs["t_canonical"] = result.alignment.t_canonical
            attrs["warps"] = warps
        kind = ""
        if tp is not None and layouts is not None:
            distinct = len({t.model_dump_json() for t in layouts.demos.values()})
            kind = (f"task-parameterised over {len(tp.frame_names)} frames, {distinct} "
                    "layout(s), ")
        summary = (f"fitted {kind}K={result.gmm.n_components} on {len(names)} trial(s); "
                   f"profile {source}")
        # The patient's /profile is the one source of the limits a run uses (the current
        # model's copy must agree with it): a fit with other limits replaces it too.
        new_limits = profile is not None and any(
            getattr(chosen, key) != getattr(stored, key) for key in ("f_max", "k_max", "tau"))
        if new_limits:
            summary += "; /profile replaced with it"
        made: dict[str, Any] = {}  # the audit's record of this fit, known at commit time
        with writer.change("fit", summary, details=lambda: {"trials": names, **made}) as h5:
            if new_limits:
                del h5["profile"]
                write_profile(h5, chosen, text, source)
            fit_id = write_model(h5, result.gmm, result.selection, result.schedule, attrs,
                                 chosen, text, source)
            made.update(fit_id=fit_id, profile={"source": source, "f_max": chosen.f_max,
                                                "k_max": chosen.k_max, "tau": chosen.tau})
            if result.alignment is not None:
                write_warps(h5["model"], {n: (w.t, w.tau) for n, w in
                                          zip(names, result.alignment.warps, strict=True)},
                            result.alignment.t_canonical)
            if tp is not None and layouts is not None:
                write_tpgmm(h5["model"], tp, ends=options.ends, blend_s=BLEND_S,
                            layouts={n: t.task_id for n, t in layouts.demos.items()})
            try:  # never commit a model that the readers would refuse
                read_back_model(h5, session)
            except IntegrityError as exc:
                raise InputError(f"the fitted model is not valid, nothing written ("
                                 f"{str(exc).removeprefix(f'{session}: ')[:200]}); check the "
                                 "demonstrations' units and values", path=session) from None
    for note in notes:
        console.warn(note)
    return FitReport(fit_id, result, names, source, replaced, flagged, notes,
                     list(tp.frame_names) if tp is not None else None, warps)


@dataclass(frozen=True)
class DemonstrationLayouts:
    """The layout (task) of each demonstration to fit, and the session's /task."""

    demos: dict[str, Task]
    session_task: Task


def demonstration_layouts(reader: SessionReader, names: list[str],
                          session: Path) -> DemonstrationLayouts:
    """Each demonstration's task; refused (one line, exit 2) when one has none, or when the
    session has no /task (the layout /model/schedule is reproduced on)."""
    own = reader.task()
    if own is None:
        raise InputError("--task-parameterised: the session has no /task (its trials were "
                         "imported from CSV without --task); a task-parameterised model needs "
                         "the layout of every demonstration", path=session)
    demos: dict[str, Task] = {}
    for name in names:
        task = reader.trial_task(name, DEMONSTRATIONS)
        if task is None:
            raise InputError(f"--task-parameterised: /demonstrations/{name} has no task (an "
                             "import without --task); record it with its layout or leave it "
                             "out with --exclude", path=session)
        demos[name] = task
    return DemonstrationLayouts(demos, own)


def fit_task_parameterised(trials: list, layouts: DemonstrationLayouts, profile,
                           options: FitOptions, session: Path,
                           ) -> tuple[FitResult, TaskParameterisedGMM]:
    """The TP-GMM over the demonstrations' frames and, as the FitResult, its world mixture and
    schedule reproduced on the session's /task. A layout whose frames differ from the
    session task's (other gaps) is an input error naming the demonstration."""
    from rlfd_cli.task.frames import task_frames

    if options.band == "aligned":  # refused before anything is read from the frames
        raise InputError("--band aligned goes with a plain model: a task-parameterised "
                         "model's band is made on each layout from its frames' GMMs",
                         path=session)
    reference = task_frames(layouts.session_task)
    frames = []
    for tr in trials:
        task = layouts.demos[tr.name]
        mine = task_frames(task)
        if mine.names != reference.names:
            raise InputError(
                f"--task-parameterised: /demonstrations/{tr.name} was made on layout "
                f"{task.task_id} with frames ({', '.join(mine.names)}), which are not the "
                f"session task's ({', '.join(reference.names)}): only layouts with the same "
                "gaps in the same order can share a model", path=session)
        frames.append(mine)
    times, positions = [tr.t for tr in trials], [tr.position for tr in trials]
    prepared = prepare_tp_fit(times, positions, frames, options)
    try:
        tp, selection = fit_tpgmm(times, positions, frames, options, prepared=prepared)
    except ValueError as exc:
        if isinstance(exc, TooFewSamplesError):
            raise
        raise InputError(f"--task-parameterised: {exc}", path=session) from None
    fitted = TaskParameterisedModel(tp, options.ends, BLEND_S)
    world = fitted.mixture_on(layouts.session_task)
    schedule = fitted.schedule_on(layouts.session_task, profile, what="the session's /task")
    n_fit, ends = int(prepared.scored.sum()), prepared.ends
    if options.ends == "blend":
        anchor = layout_anchor(tp, reference, BLEND_S)
        ends = {**ends, "start_mean_m": anchor.start, "end_mean_m": anchor.end}
    return FitResult(world, selection, schedule, float(tp.t_end),
                     int(sum(len(t) for t in times)), int(n_fit), ends,
                     prepared.alignment), tp


def selection_attrs(sel) -> dict[str, object]:
    """The K rule, the per-K held-out scores, their spread and the held-out coverage, as
    /model/gmm attributes (docs/session-format.md)."""
    out: dict[str, object] = {"k_rule_name": sel.rule_name,
                              "train_loglik": np.asarray(sel.train_loglik, dtype=float)}
    if sel.cv_score is not None:
        out.update({"cv_k": np.asarray(sel.k_values, dtype=np.int64),
                    "cv_mean": np.asarray(sel.cv_mean, dtype=float),
                    "cv_se": np.asarray(sel.cv_se, dtype=float),
                    "cv_score": np.asarray(sel.cv_score, dtype=float),
                    "heldout_coverage": np.asarray(sel.coverage, dtype=float)})
    return out
