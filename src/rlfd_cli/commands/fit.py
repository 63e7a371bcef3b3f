"""``rlfd fit``: learn the GMM/GMR model and the TNVIC schedule from a session."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from rlfd_cli import console
from rlfd_cli.errors import InputError
from rlfd_cli.options import bounded, chosen


def _parse_k_range(text: str) -> tuple[int, int]:
    try:
        lo, hi = (int(part) for part in text.split(":"))
    except ValueError:
        raise InputError(f"--k-range: {text!r} is not LO:HI (e.g. 1:12)") from None
    return lo, hi  # FitOptions checks the range


def _names(option: str, text: str | None) -> list[str] | None:
    if text is None:
        return None
    names = [part.strip() for part in text.split(",") if part.strip()]
    if not names:
        raise InputError(f"{option}: {text!r} names no demonstration (the names as stored, "
                         "e.g. demo_001,demo_003; rlfd inspect lists them)")
    return names


def fit(
    session: Annotated[
        Path, typer.Argument(help="Session file (.h5).", show_default=False, metavar="SESSION")
    ],
    profile: Annotated[
        Path | None,
        typer.Option(
            "--profile",
            "-p",
            metavar="PROFILE.yaml",
            help="Fit with this profile (f_max N, k_max N/m, tau s) instead of "
            "the session's; recorded with the model.",
        ),
    ] = None,
    k: Annotated[
        int | None,
        bounded(
            "fit", "--k",
            metavar="K",
            help="Use exactly K components (skips the K rule; held-out scores are still "
            "computed).",
        ),
    ] = None,
    k_range: Annotated[
        str,
        typer.Option("--k-range", metavar="LO:HI", help="Candidate K for the K rule, LO:HI."),
    ] = "1:12",
    k_rule: Annotated[
        str,
        chosen(
            "fit", "--k-rule",
            help="cv: K by held-out demonstrations (leave one out; default); "
            "bic: the paper's BIC argmin.",
        ),
    ] = "cv",
    trials: Annotated[
        str | None,
        typer.Option("--trials", metavar="A,B,...",
                     help="Fit only these demonstrations, by their stored names as rlfd inspect "
                     "lists them (e.g. demo_001,demo_003; trial_001,... in version-1 "
                     "sessions)."),
    ] = None,
    exclude: Annotated[
        str | None,
        typer.Option("--exclude", metavar="A,B,...", help="Leave these demonstrations out."),
    ] = None,
    ends: Annotated[
        str,
        chosen(
            "fit", "--ends",
            help="How the mean path meets the demonstrations' mean start and end: blend "
            "(default), pad (fit their rest too), none (the mean path as learnt).",
        ),
    ] = "blend",
    seed: Annotated[
        int, bounded("fit", "--seed", metavar="S",
                          help="Random seed of the EM fit.")
    ] = 0,
    fit_rate: Annotated[
        float,
        bounded(
            "fit", "--fit-rate",
            metavar="HZ",
            help="Samples per second (Hz) of each trial used to fit the GMM.",
        ),
    ] = 25.0,
    time_alignment: Annotated[
        str,
        chosen(
            "fit", "--time-alignment",
            help="dtw (default): every trial warped onto a canonical time of the trials' mean "
            "duration [s] (DTW barycentre averaging, local pace limited to 1/3..3x; each "
            "held-out fold aligned without its trial); raw: time since each trial's start "
            "(the paper); normalised: every trial rescaled to the mean duration.",
        ),
    ] = "dtw",
    band: Annotated[
        str | None,
        chosen(
            "fit", "--band",
            help="Where the schedule's mean path [m] and band come from: aligned: the "
            "aligned demonstrations' own mean and covariance at each canonical instant, "
            "smoothed in time over a width [s] chosen on held-out demonstrations (needs 3 "
            "or more; not with --task-parameterised); gmr: GMR of the GMM (the paper). "
            "Default: aligned, or gmr with fewer than 3 demonstrations, with "
            "--time-alignment raw or with --task-parameterised. The GMM is fitted either way "
            "(docs/method.md section 3b).",
            show_default=False,
        ),
    ] = None,
    task_parameterised: Annotated[
        bool,
        typer.Option(
            "--task-parameterised",
            help="Fit a task-parameterised GMM over the frames of each demonstration's "
            "layout (start A, each gap's centre and wall, goal B; positions in m, a gap's "
            "along-wall axis in opening widths), so that rlfd assist/check --task reproduce "
            "the schedule for a new layout with the same gaps. Needs every demonstration's "
            "task (not CSV imports without --task). Same K options.",
        ),
    ] = False,
    json_output: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
) -> None:
    """Learn the model and the TNVIC schedule from the demonstrations.

    From SESSION's demonstrations: GMM over (t, x1, x2) with K chosen by how well it
    predicts a left-out demonstration (or BIC); the mean path and its band on the 1 kHz
    grid (the aligned demonstrations' own, or GMR's: --band); and the TNVIC stiffness
    k = f_max/(3 sigma) [N/m] capped at k_max, damping c = tau k [N*s/m].

    A previous model is kept under /model_history.
    """
    from rlfd_cli.files.profile import load_profile
    from rlfd_cli.model.pipeline import FitOptions
    from rlfd_cli.workflow.fitting import fit_session
    from rlfd_cli.workflow.summary import (
        band_line,
        band_summary,
        format_bic,
        format_schedule,
        format_warps,
        heldout_coverage,
        schedule_summary,
        selection_table,
    )

    options = FitOptions(  # refuses what the bounds table and the choices do (exit 2)
        k=k,
        k_range=_parse_k_range(k_range),
        k_rule=k_rule,
        seed=seed,
        fit_rate_hz=fit_rate,
        time_alignment=time_alignment,
        ends=ends,
        band=band,
    )
    loaded = load_profile(profile) if profile is not None else None
    report = fit_session(session, loaded, options, console.COMMAND_LINE,
                         include=_names("--trials", trials), exclude=_names("--exclude", exclude),
                         task_parameterised=task_parameterised)
    result = report.result
    sel = result.selection
    doc: dict[str, Any] = {
        "session": str(session),
        "fit_id": report.fit_id,
        "K": result.gmm.n_components,
        "k_rule": sel.rule,
        "k_rule_name": sel.rule_name,
        "bic": selection_table(sel),
        "heldout_coverage": heldout_coverage(sel, report.trials),
        "flagged": report.flagged,
        "warnings": report.warnings,
        "replaced": report.replaced,
        "trials": report.trials,
        "n_samples": result.n_samples,
        "n_fit_samples": result.n_fit_samples,
        "profile_source": report.profile_source,
        "schedule": schedule_summary(result.schedule),
        "kind": "task-parameterised" if report.frames else "plain",
        "frames": report.frames,
        "time_alignment": time_alignment,
        "t_canonical_s": None if result.alignment is None else result.alignment.t_canonical,
        "warps": report.warps,
        "band": {**band_summary(result.band_method,
                                None if result.band is None else result.band.h_s,
                                None if result.band is None else result.band.coverage,
                                report.trials), "asked": options.band},
    }
    if json_output:
        console.emit_json(doc)
        return
    console.out(
        f"{session}: model {report.fit_id}, K = {doc['K']} from {len(report.trials)} "
        f"trial(s) ({result.n_samples} samples, {result.n_fit_samples} used for the fit)"
    )
    if report.frames:
        console.out(f"  task-parameterised over {len(report.frames)} frames "
                    f"({', '.join(report.frames)}); the schedule below is its reproduction "
                    "on the session's task (rlfd assist/check --task NEW.yaml: on NEW)")
    if console.VERBOSITY == console.QUIET:  # the result only (issue 22 item 5): the K table,
        # warps and schedule are in --json and rlfd inspect
        return
    console.out("\n".join(format_bic(doc)))
    console.out("\n".join(format_warps(doc)))
    console.out(band_line(doc["band"]))
    console.out("schedule")
    console.out("\n".join(format_schedule(doc["schedule"])))
