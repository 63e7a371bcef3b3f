"""Reproduce the paper's findings in simulation, through the same code paths as the CLI.

For each demonstration seed: record 5 simulated demonstrations and 3 trials of the patient
alone, fit (default rule), run N assisted patients (one seed each), and the worst-case test
(Fig. 10) with and without a stiffness-rise limit. Prints one row per demonstration seed and
the totals. Usage (from the repository root):

    python experiments/paper_findings.py [--demo-seeds 5] [--patients 20] [--rise-limit 2000]
        [--task sample_data/task_two_gaps.yaml] [--k-rule cv|bic] [--tune-runs N]
        [--check-runs N] [--references progress,clock]

``--k-rule`` chooses K as ``rlfd fit --k-rule`` does (cv: held-out demonstrations, the
default; bic: the paper's). With ``--tune-runs N`` each model first goes through
``rlfd check --tune`` with N runs (seed 0), and the assisted and worst-case runs use the
settings it found, as ``rlfd assist`` does after a passing check: the whole rlfd workflow.
With ``--check-runs N`` each model goes through ``rlfd check`` as learnt (N runs, seed 0, no
tuning). ``--references`` lists the controller references (``--reference`` of assist and
check) run side by side on the same demonstrations and fits: one table per reference.

The task decides the handle: the sample task's is a 5 mm-radius disc between 1 mm walls;
collisions and the smallest clearance to each wall (mm) are computed for the disc.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from rlfd_cli.files.profile import load_profile
from rlfd_cli.files.session import read_session
from rlfd_cli.files.task import load_task
from rlfd_cli.model.pipeline import FitOptions
from rlfd_cli.workflow.assisting import AssistOptions, assist_session
from rlfd_cli.workflow.checking import CheckOptions, check_session
from rlfd_cli.workflow.fitting import fit_session
from rlfd_cli.workflow.recording import record_simulated

ROOT = Path(__file__).resolve().parents[1]


def stiffness_at_gaps(schedule, task) -> dict[str, tuple[float, float]]:
    """(k_t, k_n) in N/m where the mean path is closest to each gap centre."""
    out = {}
    for gap in task.gaps:
        i = int(np.argmin(np.linalg.norm(schedule.mu - np.asarray(gap.centre), axis=1)))
        out[gap.name] = (float(schedule.k_t[i]), float(schedule.k_n[i]))
    return out


def wide_stiffness(schedule, task, margin: float = 0.04) -> tuple[float, float]:
    """Mean (k_t, k_n) where the mean path is farther than ``margin`` m from every gap and
    from A and B (the wide stretches)."""
    points = [np.asarray(g.centre) for g in task.gaps] + [np.asarray(task.start),
                                                          np.asarray(task.goal.position)]
    far = np.all([np.linalg.norm(schedule.mu - p, axis=1) > margin for p in points], axis=0)
    return float(schedule.k_t[far].mean()), float(schedule.k_n[far].mean())


def min_clearance(summaries) -> dict[str, float]:
    """Smallest clearance (m) to each wall over runs (negative: the handle overlapped it)."""
    out: dict[str, float] = {}
    for s in summaries:
        for gap, value in (s.min_clearance or {}).items():
            out[gap] = min(out.get(gap, np.inf), value)
    return out


def one_seed(seed: int, patients: int, rise_limit: float, folder: Path, task_file: Path,
             k_rule: str = "cv", tune_runs: int = 0, check_runs: int = 0,
             references: tuple[str, ...] = ("progress",)) -> dict[str, dict]:
    """Record and fit once; then, per reference, check and assist. {reference: row}."""
    profile = load_profile(ROOT / "profiles" / "paper.yaml")
    task = load_task(task_file)
    session = folder / f"seed{seed}.h5"
    argv = ["experiments/paper_findings.py"]
    alone = record_simulated(session, profile, task, trials=3, seed=seed, unassisted=True,
                             argv=argv)
    record_simulated(session, profile, task, trials=5, seed=seed, unassisted=False, argv=argv)
    fitted = fit_session(session, None, FitOptions(k_rule=k_rule), argv)
    with read_session(session) as reader:
        schedule = reader.model().schedule
    gaps = stiffness_at_gaps(schedule, task.task)
    rows = {}
    for reference in references:
        tuned = checked = None
        if check_runs:
            outcome = check_session(session, CheckOptions(runs=check_runs, reference=reference),
                                    argv)
            checked = (int(outcome.doc["collisions"]), check_runs,
                       float(outcome.doc.get("goal_rate", float("nan"))))
        if tune_runs:
            outcome = check_session(session, CheckOptions(runs=tune_runs, reference=reference),
                                    argv, tune=True)
            tune = outcome.doc["tune"]
            tuned = (f"{tune['after']['description']} "
                     f"({'passes' if tune['found'] else 'none passes'})")
        # unchecked: the findings are about the model as learnt; with a passing check (tune
        # runs) the safety gate runs its settings all the same
        assisted = assist_session(session, AssistOptions(trials=patients, seed=seed,
                                                         unchecked=True, reference=reference),
                                  argv)
        worst = assist_session(session, AssistOptions(seed=seed, worst_case=True,
                                                      unchecked=True, reference=reference), argv)
        limited = assist_session(session, AssistOptions(seed=seed, worst_case=True,
                                                        unchecked=True, reference=reference,
                                                        stiffness_rise_limit=rise_limit), argv)
        rows[reference] = {
            "seed": seed, "K": fitted.result.gmm.n_components, "tuned": tuned,
            "checked": checked,
            "alone_success": sum(a.success for a in alone), "alone_n": len(alone),
            "alone_collisions": sum(a.collisions for a in alone),
            "alone_missed_b": sum(a.final_distance > task.task.goal.tolerance for a in alone),
            "assisted_success": sum(r.success for r in assisted), "assisted_n": len(assisted),
            "assisted_collisions": sum(r.collisions for r in assisted),
            "k_gaps": gaps, "k_wide": wide_stiffness(schedule, task.task),
            "worst_collisions": [r.collisions for r in worst],
            "worst_goal": [r.goal_reached for r in worst],
            "limited_collisions": [r.collisions for r in limited],
            "limited_goal": [r.goal_reached for r in limited],
            "assisted_clearance": min_clearance(assisted),
            "worst_clearance": min_clearance(worst),
            "assisted_colliding": sum(r.collisions > 0 for r in assisted),
        }
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--demo-seeds", type=int, default=5)
    parser.add_argument("--patients", type=int, default=20)
    parser.add_argument("--rise-limit", type=float, default=2000.0, help="N/m/s")
    parser.add_argument("--task", type=Path, default=ROOT / "sample_data" / "task_two_gaps.yaml")
    parser.add_argument("--k-rule", choices=("cv", "bic"), default="cv")
    parser.add_argument("--tune-runs", type=int, default=0,
                        help="runs of rlfd check --tune per model before assisting (0: off)")
    parser.add_argument("--check-runs", type=int, default=0,
                        help="runs of rlfd check as learnt per model and reference (0: off)")
    parser.add_argument("--references", default="progress,clock",
                        help="comma-separated --reference values, side by side")
    args = parser.parse_args()
    references = tuple(r.strip() for r in args.references.split(",") if r.strip())
    per_seed = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(args.demo_seeds):
            per_seed.append(one_seed(seed, args.patients, args.rise_limit, Path(tmp), args.task,
                                     args.k_rule, args.tune_runs, args.check_runs, references))
    for reference in references:
        print(f"\n=== --reference {reference} ===")
        report([row[reference] for row in per_seed], args)


def report(rows: list[dict], args: argparse.Namespace) -> None:
    """Print one reference's table and totals."""
    print(f"{'seed':>4} {'K':>2} | alone: ok coll missB | assisted ok/n coll | "
          f"k_t C/D/wide [N/m]  | k_n C/D/wide [N/m]  | worst coll (goal) | "
          f"rise-limited {args.rise_limit:g} N/m/s")
    for r in rows:
        (ktc, knc), (ktd, knd) = r["k_gaps"]["C"], r["k_gaps"]["D"]
        ktw, knw = r["k_wide"]
        print(f"{r['seed']:>4} {r['K']:>2} | {r['alone_success']:>9}/{r['alone_n']} "
              f"{r['alone_collisions']:>4} {r['alone_missed_b']:>5} | "
              f"{r['assisted_success']:>8}/{r['assisted_n']} {r['assisted_collisions']:>4} | "
              f"{ktc:5.0f} {ktd:5.0f} {ktw:5.0f}  | {knc:5.0f} {knd:5.0f} {knw:5.0f}  | "
              f"{r['worst_collisions']} ({sum(r['worst_goal'])}/4 at B) | "
              f"{r['limited_collisions']} ({sum(r['limited_goal'])}/4 at B)")
    n_assisted = sum(r["assisted_n"] for r in rows)
    ok = sum(r["assisted_success"] for r in rows)
    print(f"\nassisted success: {ok}/{n_assisted} = {ok / n_assisted:.1%} over "
          f"{len(rows)} models x {args.patients} patient seeds")
    print(f"patient alone: {sum(r['alone_success'] for r in rows)}/"
          f"{sum(r['alone_n'] for r in rows)} successful, "
          f"{sum(r['alone_collisions'] for r in rows)} collisions, "
          f"{sum(r['alone_missed_b'] for r in rows)} missed B")
    d_over_c = sum(r["k_gaps"]["D"][1] > r["k_gaps"]["C"][1] for r in rows)
    gaps_over_wide = sum(min(r["k_gaps"]["C"][1], r["k_gaps"]["D"][1]) > r["k_wide"][1]
                         for r in rows)
    print(f"k_n higher in D than in C: {d_over_c}/{len(rows)}; k_n in both gaps above the "
          f"wide stretches: {gaps_over_wide}/{len(rows)}")
    print(f"worst case collisions: {sum(sum(r['worst_collisions']) for r in rows)}/"
          f"{4 * len(rows)} runs without the rise limit, "
          f"{sum(sum(r['limited_collisions']) for r in rows)}/{4 * len(rows)} with it")
    if args.check_runs:
        print("rlfd check as learnt per model (collisions/runs, goal rate): " + " | ".join(
            f"seed {r['seed']}: {r['checked'][0]}/{r['checked'][1]}, {r['checked'][2]:.1%}"
            for r in rows))
    if args.tune_runs:
        print("rlfd check --tune per model: " + " | ".join(
            f"seed {r['seed']}: {r['tuned']}" for r in rows))
    task = load_task(args.task).task
    print(f"k rule {args.k_rule}; handle radius {task.handle_radius * 1000:g} mm, wall thickness "
          f"{task.wall_thickness * 1000:g} mm; assisted runs with a collision: "
          f"{sum(r['assisted_colliding'] for r in rows)}/{n_assisted}")
    for key, title in (("assisted_clearance", "assisted"), ("worst_clearance", "worst case")):
        per_model = [" ".join(f"{g} {v * 1000:+.1f}" for g, v in r[key].items()) for r in rows]
        print(f"smallest clearance [mm], {title}, per model: {' | '.join(per_model)}")


if __name__ == "__main__":
    main()
