"""TP-GMM on held-out layouts with the README's own recipe (issue 18 item 6).

The README's commands, through the same workflow functions as the CLI: 3 demonstrations
(--seed 1) on each of two-gaps, v01, v02 and v03 into one session, ``rlfd fit
--task-parameterised`` (default options, so the DTW alignment, fold-pure when choosing K),
then the schedule reproduced on each held-out layout v04..v09 (what ``check --task`` and
``assist --task`` run) and, per gap, where its mean mu(t) crosses the gap's wall line: the
signed offset from the gap's centre along the wall (mm) and the margin left to the opening's
edge for the handle (mm; :func:`layout_study.mean_passing`). With ``--alignment raw`` (or
several) the same fit over raw time, for comparison. Usage (from the repository root):

    python experiments/tpgmm_recipe.py [--alignment dtw raw] [--json OUT.json]

Deterministic (seeded demonstrations and fit).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from layout_study import mean_passing

from rlfd_cli.files.profile import load_profile
from rlfd_cli.files.session import read_session
from rlfd_cli.files.task import load_task
from rlfd_cli.model.pipeline import FitOptions
from rlfd_cli.workflow.fitting import fit_session
from rlfd_cli.workflow.layout_schedules import schedule_on
from rlfd_cli.workflow.recording import record_simulated

ROOT = Path(__file__).resolve().parents[1]
LAYOUTS = ROOT / "sample_data" / "layouts"
TRAIN = ("two-gaps", "two-gaps-v01", "two-gaps-v02", "two-gaps-v03")
HELD_OUT = tuple(f"two-gaps-v{i:02d}" for i in range(4, 10))
ARGV = ["experiments/tpgmm_recipe.py"]


def run(alignment: str, folder: Path) -> dict:
    """Record, fit with ``alignment`` and measure every held-out layout's gap crossings."""
    profile = load_profile(ROOT / "profiles" / "paper.yaml")
    session = folder / f"T-{alignment}.h5"
    for name in TRAIN:
        record_simulated(session, profile, load_task(LAYOUTS / f"{name}.yaml"), trials=3,
                         seed=1, unassisted=False, argv=ARGV)
    report = fit_session(session, None, FitOptions(time_alignment=alignment), ARGV,
                         task_parameterised=True)
    rows = {}
    with read_session(session) as reader:
        model = reader.model()
        for name in HELD_OUT:
            loaded = load_task(LAYOUTS / f"{name}.yaml")
            schedule = schedule_on(model, reader, loaded).schedule
            rows[name] = mean_passing(schedule.mu, loaded.task)
    return {"alignment": alignment, "K": int(report.result.selection.chosen),
            "rule": report.result.selection.rule, "held_out": rows}


def table(results: list[dict]) -> str:
    lines = ["| alignment | K | layout | gap | offset (mm) | margin (mm) |",
             "| --- | --- | --- | --- | --- | --- |"]
    for r in results:
        for name, gaps in r["held_out"].items():
            for gap, m in gaps.items():
                off = "no crossing" if m is None else f"{m['offset_mm']:+.1f}"
                mar = "" if m is None else f"{m['margin_mm']:+.1f}"
                lines.append(f"| {r['alignment']} | {r['K']} | {name} | {gap} | {off} | {mar} |")
        within = sum(1 for gaps in r["held_out"].values() for m in gaps.values()
                     if m is not None and abs(m["offset_mm"]) <= 5.0)
        total = sum(len(gaps) for gaps in r["held_out"].values())
        lines.append(f"| {r['alignment']} | | **within 5 mm** | | **{within} of {total}** | |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--alignment", nargs="+", default=["dtw"],
                        choices=["dtw", "raw", "normalised"])
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        results = [run(a, Path(tmp)) for a in args.alignment]
    print(table(results))
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
