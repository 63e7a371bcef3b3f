"""``rlfd adapt``: the next session's assistance from this session's assisted runs."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rlfd_cli import console
from rlfd_cli.options import bounded


def adapt(
    session: Annotated[
        Path,
        typer.Argument(help="Session file (.h5) with assisted runs of its current model.",
                       show_default=False, metavar="SESSION"),
    ],
    target_success: Annotated[
        float,
        bounded("adapt", "--target-success", metavar="P",
                     help="Share of assisted runs that should succeed (0..1)."),
    ] = 0.75,
    forgetting: Annotated[
        float,
        bounded("adapt", "--forgetting", metavar="F",
                     help="Share of unneeded assistance kept per session (1: no decay)."),
    ] = 0.85,
    window: Annotated[
        float,
        bounded("adapt", "--window", metavar="S",
                     help="Length of one stretch of the movement [s]."),
    ] = 0.5,
    max_decrease: Annotated[
        float,
        bounded("adapt", "--max-decrease", metavar="D",
                     help="Largest fall of stiffness per session, as a share of the learnt."),
    ] = 0.15,
    json_output: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
) -> None:
    """Adapt the assistance to the patient (assist-as-needed, Emken et al. 2007).

    Per stretch of the movement the stiffness [N/m] is lowered where the patient's assisted
    runs stayed well inside the therapist's demonstrated band (3 sigma) and raised where
    they left it, aiming at the target success rate. It never exceeds the learnt schedule
    (so never k_max) and never falls below the profile's k_floor [N/m] (default 100). The
    result is stored as a new model version with an audit entry; continue with
    `rlfd record NEXT.h5 --continue-from SESSION`, then `rlfd assist NEXT.h5`.
    The adapted model is a new model: it needs its own `rlfd check` before it assists (the
    safety gate refuses it until then, exit 8).
    """
    from rlfd_cli.model.adaptation import AdaptationLaw
    from rlfd_cli.workflow.adapting import adapt_session

    law = AdaptationLaw(window_s=window, forgetting=forgetting, target_success=target_success,
                        max_decrease=max_decrease)
    result = adapt_session(session, law, console.COMMAND_LINE)
    step = result.step
    if json_output:
        console.emit_json({
            "session": result.session, "from_fit_id": result.from_fit_id,
            "new_fit_id": result.new_fit_id, "base_fit_id": result.base_fit_id,
            "runs": result.runs, "success_rate": step.success_rate, "reason": result.reason,
            "window_centre_s": step.centres, "z_t": step.z_t, "z_n": step.z_n,
            "scale_t": step.scale_t, "scale_n": step.scale_n, "law": law.as_attrs(),
            "k_t_n_per_m": {"min": float(step.k_t.min()), "max": float(step.k_t.max())},
            "k_n_n_per_m": {"min": float(step.k_n.min()), "max": float(step.k_n.max())},
            "next_step": f"rlfd check {console.shell_word(session)}"})
        return
    console.out(f"{session}: {result.new_fit_id} adapted from {result.from_fit_id} "
                f"(learnt {result.base_fit_id}) using {len(result.runs)} run(s)")
    console.out(f"  {result.reason}")
    console.out(f"  k_n {step.k_n.min():.0f} .. {step.k_n.max():.0f} N/m, "
                f"k_t {step.k_t.min():.0f} .. {step.k_t.max():.0f} N/m")
    console.note(f"{result.new_fit_id} is a new model and has no check: run rlfd check "
                 f"{session} before it assists (the safety gate refuses it until then)")
