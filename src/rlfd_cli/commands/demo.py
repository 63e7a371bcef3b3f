"""``rlfd demo``: the main job on the bundled defaults, end to end."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rlfd_cli import console
from rlfd_cli.console import range_text
from rlfd_cli.options import bounded


def demo(
    out: Annotated[
        Path,
        typer.Option(
            "--out",
            "-o",
            metavar="DIR",
            help="Folder for everything the demo makes (created if needed).",
        ),
    ] = Path("rlfd-demo"),
    seed: Annotated[
        int,
        bounded(
            "demo", "--seed",
            metavar="S",
            help="Random seed of the simulated people (same seed, same results).",
        ),
    ] = 0,
    json_output: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
) -> None:
    """Run the whole workflow on the bundled defaults.

    With the bundled profile (the paper's f_max 10 N, k_max 1800 N/m, tau 0.15 s) and the
    two-gap task: 5 simulated demonstrations and 3 trials of the patient alone, fit, the
    safety check of the model as learnt (rlfd check, 300 runs, no --tune), 3 assisted runs
    and the worst-case test, then the report. Everything goes into --out; an
    existing session there is never touched.
    """
    import time

    from rlfd_cli.demo import ASSISTED, run_demo

    started = time.perf_counter()
    console.note(f"rlfd demo: simulated data in {out}/ (takes about 15-30 s, most of it the "
                 "safety check)")
    result = run_demo(out, seed, console.COMMAND_LINE, say=console.note)
    total = time.perf_counter() - started
    s = result.summary
    if json_output:
        console.emit_json(
            {
                "folder": str(result.folder),
                "session": str(result.session),
                "report_pdf": str(result.report_pdf),
                "report_json": str(result.report_json),
                "summary": s,
                "seconds": {**result.seconds, "total": round(total, 3)},
            }
        )
        return
    worst = ", ".join(
        f"{lab}: {c}"
        for lab, c in zip(s["worst_case_labels"], s["worst_case_collisions"], strict=True)
    )
    lines = [
        f"rlfd demo (seed {seed}) in {result.folder}/",
        f"  demonstrations   {s['demonstrations']} simulated (therapist + patient), "
        f"{s['demonstrations_successful']} reached B through both gaps",
        f"  patient alone    {s['unassisted']} trials, {s['unassisted_successful']} successful,"
        f" {s['unassisted_collisions']} wall collisions (aims at B', not B)",
        f"  model            K = {s['K']}; stiffness k_t "
        f"{range_text(s['k_t_range_n_per_m'][0], s['k_t_range_n_per_m'][1], 'N/m')}, k_n "
        f"{range_text(s['k_n_range_n_per_m'][0], s['k_n_range_n_per_m'][1], 'N/m')}",
        f"  safety check     {'passed' if s['check_passed'] else 'FAILED'} as learnt (no "
        f"tuning): {s['check_collisions']} collision(s) in {s['check_runs']} runs",
        f"  assisted         {s['assisted_successful']} of {ASSISTED} runs reached B with no "
        "collision",
        f"  worst case       collisions per direction (F_T, F_N): {worst}",
        f"  session          {result.session}",
        f"  report           {result.report_pdf}",
        f"  metrics          {result.report_json}",
        f"  time             {total:.1f} s in all ("
        + ", ".join(f"{k} {v:.1f} s" for k, v in result.seconds.items()) + ")",
        f"Open first: {result.report_pdf} (page 1 is the verdict; all data are simulated)",
        f"Next: rlfd inspect {console.shell_word(result.session)}",
    ]
    console.out("\n".join(lines))
