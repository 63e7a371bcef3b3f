"""Leave one layout out (issue 13, section 3): does a TP-GMM assist on a layout never demonstrated?

For every held-out layout L, through the same workflow functions as the CLI (``rlfd record
--task``, ``rlfd fit [--task-parameterised]``, ``rlfd assist --task L``, optionally
``rlfd check --tune --task L``), each arm in its own session in a temporary folder:

* ``tpgmm``: ``--demos-per-layout`` simulated demonstrations on each of ``--train-layouts``
  other layouts of the family (drawn per L from the family without L, seeded), fitted with
  ``--task-parameterised``; its schedule reproduced for L.
* ``plain-orig`` (baseline a): a plain model fitted on the same number of demonstrations on
  the original layout (``--original``), its schedule run on L unchanged.
* ``plain-own`` (baseline b, the upper bound): a plain model fitted on the same number of
  demonstrations on L itself.

Each arm assists ``--patients`` simulated patients (patient seed ``--seed``, the same patients
in every arm) on L, *as learnt* (no check); with ``--tune-runs N`` each arm's model also goes
through ``rlfd check --tune --task L`` with N runs and the same patients are assisted again with
the settings it found (labelled ``tuned``). Measured on the 5 mm handle of the task files:
assisted success, runs touching a wall and collision episodes, and where the learnt mean mu(t)
crosses each gap's wall line (signed distance from the gap's centre along the wall, mm, and the
margin left to the wall for the handle, mm). Layouts in ``--outside`` (generated beyond the
family's ranges) are held out only, never demonstrated. Usage (from the repository root):

    python experiments/layout_study.py [--layouts sample_data/layouts]
        [--outside docs/layout-study/outside] [--demos-per-layout 3] [--train-layouts 4]
        [--patients 20] [--seed 0] [--tune-runs 0] [--clock-too] [--json OUT.json]
        [--time-alignment dtw|normalised|raw]

Deterministic given the seeds (demonstrations, patients, fits and checks are all seeded).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from rlfd_cli.control.phase import CLOCK
from rlfd_cli.files.profile import LoadedProfile, load_profile
from rlfd_cli.files.session import read_session
from rlfd_cli.files.task import LoadedTask, load_task
from rlfd_cli.geometry import to_gap_frame, wall_direction
from rlfd_cli.model.pipeline import FitOptions
from rlfd_cli.task.model import Task
from rlfd_cli.task.variants import path_directions
from rlfd_cli.workflow.assisting import AssistOptions, RunSummary, assist_session
from rlfd_cli.workflow.checking import CheckOptions, check_session, wilson
from rlfd_cli.workflow.fitting import fit_session
from rlfd_cli.workflow.layout_schedules import schedule_on
from rlfd_cli.workflow.recording import RecordedTrial, record_simulated

ROOT = Path(__file__).resolve().parents[1]
ARMS = ("tpgmm", "plain-orig", "plain-own")
ARGV = ["experiments/layout_study.py"]


# -- geometry of a layout relative to the original and to the demonstrated range --------------


def layout_offsets(task: Task, base: Task) -> dict[str, dict[str, float]]:
    """How each gap of ``task`` differs from the original layout ``base``, as ``rlfd layouts``
    describes a variant: ``along_path_mm`` (the centre's move along the base passage
    direction, :func:`rlfd_cli.task.variants.path_directions`), ``across_path_mm`` (along the
    base wall), ``turn_deg`` and ``resize_pct`` (of the opening's width)."""
    out = {}
    for gap, ref, along in zip(task.gaps, base.gaps, path_directions(base), strict=True):
        moved = gap.centre_array - ref.centre_array
        turn = (gap.wall_angle_deg - ref.wall_angle_deg + 90.0) % 180.0 - 90.0
        out[gap.name] = {"along_path_mm": 1000 * float(moved @ along),
                         "across_path_mm": 1000 * float(moved @ wall_direction(ref)),
                         "turn_deg": float(turn), "resize_pct": 100 * (gap.width / ref.width - 1)}
    return out


def beyond_range(offsets: dict[str, dict[str, float]],
                 demonstrated: list[dict[str, dict[str, float]]]) -> dict[str, dict[str, float]]:
    """Per gap: how far each offset of the held-out layout lies outside the [min, max] of the
    demonstrated layouts' offsets (0 inside), and ``centre_mm``: the centre's distance outside
    the demonstrated box (along and across the path combined)."""
    out: dict[str, dict[str, float]] = {}
    for gap, values in offsets.items():
        beyond: dict[str, float] = {}
        for key, value in values.items():
            seen = [d[gap][key] for d in demonstrated]
            beyond[key] = max(0.0, value - max(seen), min(seen) - value)
        beyond["centre_mm"] = math.hypot(beyond["along_path_mm"], beyond["across_path_mm"])
        out[gap] = beyond
    return out


def describe_beyond(beyond: dict[str, dict[str, float]]) -> str:
    """Short text: what of each gap lies outside the demonstrated range ('inside' if nothing)."""
    parts = []
    for gap, b in beyond.items():
        items = []
        if b["centre_mm"] >= 0.05:
            items.append(f"{b['centre_mm']:.1f} mm")
        if b["turn_deg"] >= 0.05:
            items.append(f"{b['turn_deg']:.1f} deg")
        if b["resize_pct"] >= 0.05:
            items.append(f"{b['resize_pct']:.0f}% width")
        if items:
            parts.append(f"{gap} " + ", ".join(items))
    return "; ".join(parts) if parts else "inside"


# -- where the learnt mean passes each gap ---------------------------------------------------


def mean_passing(mu: np.ndarray, task: Task) -> dict[str, dict[str, float] | None]:
    """Per gap: where the mean path ``mu`` (n, 2) passes the gap's wall.

    The crossings of the wall's line are found in the gap's frame (``s`` along the wall from
    the centre, ``n`` across it; linear interpolation between the two samples either side of
    the line); of these the one nearest the centre counts (the mean may also cross the line's
    extension far beyond the wall). ``offset_mm``: its signed distance from the gap's centre
    along the wall direction; ``margin_mm``: half the opening minus the reach (handle radius +
    half the wall thickness) minus |offset|, i.e. how far a handle centred on the mean stays off
    the opening's edge (negative: following the mean exactly drives the handle into the wall);
    ``on_wall``: how many crossings lie within the wall's length (1: one clean pass). None when
    mu never crosses the line."""
    out: dict[str, dict[str, float] | None] = {}
    for gap in task.gaps:
        frame = to_gap_frame(mu, gap)
        s, n = frame[:, 0], frame[:, 1]
        side = n > 0
        steps = np.flatnonzero(side[1:] != side[:-1])
        if steps.size == 0:
            out[gap.name] = None
            continue
        n0, n1 = n[steps], n[steps + 1]
        frac = np.divide(n0, n0 - n1, out=np.zeros_like(n0), where=n0 != n1)
        at = s[steps] + frac * (s[steps + 1] - s[steps])
        offset = float(at[np.argmin(np.abs(at))])
        margin = gap.width / 2 - task.reach - abs(offset)
        out[gap.name] = {"offset_mm": 1000 * offset, "margin_mm": 1000 * margin,
                         "on_wall": int(np.sum(np.abs(at) <= gap.wall_length / 2))}
    return out


def runs_passing(paths: list[np.ndarray], task: Task) -> dict[str, float | None]:
    """Per gap: the median over the assisted runs of where each run's path passes the wall
    (:func:`mean_passing`'s offset, mm); None when no run crosses the line."""
    out: dict[str, float | None] = {}
    per_run = [mean_passing(path, task) for path in paths]
    for gap in task.gaps:
        values = [p[gap.name]["offset_mm"] for p in per_run if p[gap.name] is not None]
        out[gap.name] = float(np.median(values)) if values else None
    return out


# -- one arm ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Settings:
    demos_per_layout: int
    train_layouts: int
    patients: int
    seed: int
    tune_runs: int
    k_rule: str = "cv"
    k: int | None = None  # fixed K (rlfd fit --k); None: chosen by k_rule
    check_workers: int = 2
    clock_too: bool = False  # also assist with --reference clock (mode "clock")
    time_alignment: str = "dtw"  # rlfd fit --time-alignment

    @property
    def n_demos(self) -> int:
        return self.demos_per_layout * self.train_layouts


def demo_outcomes(recorded: list[RecordedTrial]) -> dict[str, int]:
    return {"n": len(recorded), "success": sum(r.success for r in recorded),
            "touching": sum(r.collisions > 0 for r in recorded)}


def run_outcomes(runs: list[RunSummary]) -> dict[str, Any]:
    n = len(runs)
    ok = sum(r.success for r in runs)
    touching = sum(r.collisions > 0 for r in runs)
    return {"n": n, "success": ok, "success_ci95": wilson(ok, n),
            "touching": touching, "touching_ci95": wilson(touching, n),
            "episodes": sum(r.collisions for r in runs),
            "goal_reached": sum(r.goal_reached for r in runs),
            "final_distance_mm_median": 1000 * float(np.median([r.final_distance
                                                                for r in runs])),
            "stopped": sum(r.stop_reason != "none" for r in runs)}


def assist_arm(session: Path, held_out: LoadedTask, settings: Settings) -> dict[str, Any]:
    """Assist on ``held_out`` as learnt (and, with tune runs, after ``check --tune``) from the
    fitted ``session``; the tuned arm works on a copy so both see the same patients."""
    tuned_copy = session.with_name(session.stem + "-tuned.h5")
    if settings.tune_runs:
        shutil.copyfile(session, tuned_copy)
    # unchecked: the study measures the model as learnt (the safety gate would refuse it
    # without a check); the tuned arm runs its passing check's settings through the gate
    options = AssistOptions(trials=settings.patients, seed=settings.seed, unchecked=True)
    runs = assist_session(session, options, ARGV, task_override=held_out)
    with read_session(session) as reader:
        model = reader.fitted_model()
        on_layout = schedule_on(model, reader, held_out)
        k = int(model.gmm.n_components)
        paths = [reader.run(r.name).arrays["position"] for r in runs]
    result: dict[str, Any] = {
        "K": k,
        "reproduced_for_layout": on_layout.reproduced,
        "mean_passing": mean_passing(on_layout.schedule.mu, held_out.task),
        "runs_passing": runs_passing(paths, held_out.task),
        "as_learnt": run_outcomes(runs)}
    if settings.clock_too:
        clock = assist_session(session, replace(options, reference=CLOCK), ARGV,
                               task_override=held_out)
        result["clock"] = run_outcomes(clock)
    if settings.tune_runs:
        outcome = check_session(tuned_copy, CheckOptions(runs=settings.tune_runs,
                                                         seed=settings.seed,
                                                         workers=settings.check_workers),
                                ARGV, tune=True, task_override=held_out)
        tune = outcome.doc["tune"]
        runs = assist_session(tuned_copy, options, ARGV, task_override=held_out)
        result["tuned"] = {**run_outcomes(runs), "check_passed": bool(tune["found"]),
                           "setting": tune["after"]["description"],
                           "check_collision_probability": tune["after"]["collision_probability"],
                           "tried": len(tune["tried"])}
    return result


def record(session: Path, profile: LoadedProfile, layouts: list[LoadedTask], per_layout: int,
           seed: int) -> list[RecordedTrial]:
    """``per_layout`` demonstrations on each layout, in one session (run indices continue)."""
    recorded: list[RecordedTrial] = []
    for layout in layouts:
        recorded += record_simulated(session, profile, layout, trials=per_layout, seed=seed,
                                     unassisted=False, argv=ARGV)
    return recorded


def fit(session: Path, settings: Settings, task_parameterised: bool) -> None:
    fit_session(session, None, FitOptions(k=settings.k, k_rule=settings.k_rule,
                                          seed=settings.seed,
                                          time_alignment=settings.time_alignment), ARGV,
                task_parameterised=task_parameterised)


def training_layouts(held_out: LoadedTask, family: list[LoadedTask], settings: Settings,
                     index: int) -> list[LoadedTask]:
    """The demonstrated layouts for ``held_out``: ``train_layouts`` of the family without it,
    drawn from ``default_rng([seed, index])`` (index: the held-out layout's place in the
    study), kept in the family's order."""
    others = [t for t in family if t.task.task_id != held_out.task.task_id]
    if len(others) < settings.train_layouts:
        raise SystemExit(f"--train-layouts {settings.train_layouts}: only {len(others)} other "
                         "layouts in the family")
    rng = np.random.default_rng([settings.seed, index])
    chosen = sorted(rng.choice(len(others), settings.train_layouts, replace=False).tolist())
    return [others[i] for i in chosen]


def one_layout(index: int, held_out: LoadedTask, outside: bool, family: list[LoadedTask],
               original: LoadedTask, original_session: Path, profile: LoadedProfile,
               settings: Settings, folder: Path) -> dict[str, Any]:
    started = time.perf_counter()
    train = training_layouts(held_out, family, settings, index)
    base = original.task
    demonstrated = [layout_offsets(t.task, base) for t in train]
    offsets = layout_offsets(held_out.task, base)
    beyond = beyond_range(offsets, demonstrated)
    tag = held_out.task.task_id
    row: dict[str, Any] = {
        "layout": tag, "outside_family": outside,
        "train_layouts": [t.task.task_id for t in train],
        "offsets_from_original": offsets, "beyond_demonstrated": beyond,
        "beyond_text": describe_beyond(beyond), "arms": {}}
    # TP-GMM over the training layouts' frames
    tp = folder / f"{tag}-tpgmm.h5"
    row["demos_tpgmm"] = demo_outcomes(record(tp, profile, train, settings.demos_per_layout,
                                              settings.seed))
    fit(tp, settings, task_parameterised=True)
    row["arms"]["tpgmm"] = assist_arm(tp, held_out, settings)
    # (a) the plain model of the original layout, run on L (a copy of the one fitted session)
    plain_a = folder / f"{tag}-plain-orig.h5"
    shutil.copyfile(original_session, plain_a)
    row["arms"]["plain-orig"] = assist_arm(plain_a, held_out, settings)
    # (b) the plain model of demonstrations on L itself
    own = folder / f"{tag}-plain-own.h5"
    row["demos_own"] = demo_outcomes(record(own, profile, [held_out], settings.n_demos,
                                            settings.seed))
    fit(own, settings, task_parameterised=False)
    row["arms"]["plain-own"] = assist_arm(own, held_out, settings)
    row["seconds"] = time.perf_counter() - started
    return row


# -- the study -------------------------------------------------------------------------------


def load_folder(folder: Path) -> list[LoadedTask]:
    return [load_task(p) for p in sorted(folder.glob("*.yaml"))]


def run_study(family: list[LoadedTask], outside: list[LoadedTask], original: LoadedTask,
              profile: LoadedProfile, settings: Settings, only: set[str] | None = None,
              log: Any = sys.stderr) -> dict[str, Any]:
    """Every held-out layout (the family's, then the outside ones; ``only``: those task ids)
    with all three arms. A layout's training draw depends on its place in the whole list,
    not on ``only``."""
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        original_session = folder / "original.h5"
        demos_original = demo_outcomes(record(original_session, profile, [original],
                                              settings.n_demos, settings.seed))
        fit(original_session, settings, task_parameterised=False)
        cases = [(t, False) for t in family] + [(t, True) for t in outside]
        for index, (held_out, is_outside) in enumerate(cases):
            if only is not None and held_out.task.task_id not in only:
                continue
            row = one_layout(index, held_out, is_outside, family, original, original_session,
                             profile, settings, folder)
            print(f"[{len(rows) + 1}] {held_out.task.task_id}: {row['seconds']:.0f} s",
                  file=log, flush=True)
            rows.append(row)
    return {"settings": settings.__dict__, "original": original.task.task_id,
            "demos_original": demos_original, "rows": rows, "totals": totals(rows, settings)}


def totals(rows: list[dict[str, Any]], settings: Settings) -> dict[str, Any]:
    """Per arm and mode, over the family's layouts, the outside ones and all."""
    out: dict[str, Any] = {}
    modes = ["as_learnt", *(["clock"] if settings.clock_too else []),
             *(["tuned"] if settings.tune_runs else [])]
    groups = {"family": [r for r in rows if not r["outside_family"]],
              "outside": [r for r in rows if r["outside_family"]], "all": rows}
    for group, members in groups.items():
        if not members:
            continue
        for arm in ARMS:
            for mode in modes:
                parts = [r["arms"][arm][mode] for r in members]
                n = sum(p["n"] for p in parts)
                ok = sum(p["success"] for p in parts)
                touching = sum(p["touching"] for p in parts)
                margins = [m["margin_mm"] for r in members
                           for m in r["arms"][arm]["mean_passing"].values() if m is not None]
                misses = sum(m is None or m["margin_mm"] < 0 for r in members
                             for m in r["arms"][arm]["mean_passing"].values())
                out.setdefault(group, {}).setdefault(arm, {})[mode] = {
                    "n": n, "success": ok, "success_ci95": wilson(ok, n),
                    "touching": touching, "touching_ci95": wilson(touching, n),
                    "episodes": sum(p["episodes"] for p in parts),
                    "goal_reached": sum(p["goal_reached"] for p in parts),
                    "layouts": len(members),
                    "layouts_all_success": sum(p["success"] == p["n"] for p in parts),
                    "mean_margin_min_mm": min(margins) if margins else None,
                    "mean_into_wall": misses}
    return out


# -- printing --------------------------------------------------------------------------------


def _passing(m: dict[str, dict[str, float] | None]) -> str:
    return " ".join(f"{g} {'--':>11}" if v is None else
                    f"{g} {v['offset_mm']:+5.1f}/{v['margin_mm']:+5.1f}" for g, v in m.items())


def _runs(m: dict[str, float | None]) -> str:
    return " ".join(f"{g} {'--':>5}" if v is None else f"{g} {v:+5.1f}" for g, v in m.items())


def table(study: dict[str, Any]) -> str:
    settings = study["settings"]
    modes = ["as_learnt", *(["clock"] if settings.get("clock_too") else []),
             *(["tuned"] if settings["tune_runs"] else [])]
    lines = [f"{'layout':<18} {'arm':<10} {'K':>2} | " + " | ".join(
        f"{mode:<9} ok/n  touch epis atB" for mode in modes) +
        " | mean at wall: offset/margin mm | runs: median offset mm"
        " | beyond demonstrated (TP-GMM's layouts)"]
    for r in study["rows"]:
        for j, arm in enumerate(ARMS):
            a = r["arms"][arm]
            cells = []
            for mode in modes:
                o = a[mode]
                cells.append(f"{o['success']:>9}/{o['n']:<4} {o['touching']:>5} "
                             f"{o['episodes']:>4} {o['goal_reached']:>3}")
            name = (r["layout"] + ("*" if r["outside_family"] else "")) if j == 0 else ""
            extra = r["beyond_text"] if j == 0 else ""
            lines.append(f"{name:<18} {arm:<10} {a['K']:>2} | " + " | ".join(cells) +
                         f" | {_passing(a['mean_passing'])} | {_runs(a['runs_passing'])}"
                         f" | {extra}")
    lines.append("")
    lines.append("totals (success and runs touching a wall with Wilson 95% intervals; collision "
                 "episodes; runs ending within B's tolerance; layouts where every run "
                 "succeeded; gap crossings of the mean with no margin left for the handle)")
    for group, arms in study["totals"].items():
        for arm, by_mode in arms.items():
            for mode, t in by_mode.items():
                lo, hi = t["success_ci95"]
                tlo, thi = t["touching_ci95"]
                lines.append(
                    f"  {group:<8} {arm:<10} {mode:<9} success {t['success']:>3}/{t['n']:<3} "
                    f"= {t['success'] / t['n']:6.1%} [{lo:.1%}, {hi:.1%}]  touching "
                    f"{t['touching']:>3} = {t['touching'] / t['n']:6.1%} [{tlo:.1%}, "
                    f"{thi:.1%}]  episodes {t['episodes']:>4}  at B {t['goal_reached']:>3}  "
                    f"all-ok layouts "
                    f"{t['layouts_all_success']}/{t['layouts']}  mean into wall "
                    f"{t['mean_into_wall']}")
    if settings["tune_runs"]:
        lines.append("")
        lines.append("rlfd check --tune --task L per arm (setting found; passed?)")
        for r in study["rows"]:
            lines.append(f"  {r['layout']:<18} " + " | ".join(
                f"{arm}: {r['arms'][arm]['tuned']['setting']} "
                f"({'passed' if r['arms'][arm]['tuned']['check_passed'] else 'none passed'})"
                for arm in ARMS))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--layouts", type=Path, default=ROOT / "sample_data" / "layouts",
                        help="folder of the layout family (every *.yaml is held out in turn)")
    parser.add_argument("--original", type=Path, default=None,
                        help="the original layout (default: LAYOUTS/two-gaps.yaml)")
    parser.add_argument("--outside", type=Path, default=ROOT / "docs" / "layout-study" /
                        "outside", help="folder of layouts beyond the family's ranges (held "
                        "out only); a missing folder: none")
    parser.add_argument("--demos-per-layout", type=int, default=3)
    parser.add_argument("--train-layouts", type=int, default=4)
    parser.add_argument("--patients", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--tune-runs", type=int, default=0,
                        help="runs of rlfd check --tune --task L per arm and layout (0: off)")
    parser.add_argument("--k-rule", choices=("cv", "bic"), default="cv")
    parser.add_argument("--time-alignment", choices=("dtw", "normalised", "raw"),
                        default="dtw", help="rlfd fit --time-alignment of every arm")
    parser.add_argument("--clock-too", action="store_true",
                        help="also assist every arm with --reference clock (mode 'clock'; "
                        "as_learnt is the default reference)")
    parser.add_argument("--only", nargs="*", default=None,
                        help="task ids of the layouts to hold out (default: all)")
    parser.add_argument("--json", type=Path, default=None, help="write everything measured")
    args = parser.parse_args(argv)
    if args.demos_per_layout < 1 or args.train_layouts < 1 or args.patients < 1:
        parser.error("--demos-per-layout, --train-layouts and --patients must be >= 1")
    settings = Settings(args.demos_per_layout, args.train_layouts, args.patients, args.seed,
                        args.tune_runs, args.k_rule, clock_too=args.clock_too,
                        time_alignment=args.time_alignment)
    family = load_folder(args.layouts)
    original = load_task(args.original or args.layouts / "two-gaps.yaml")
    outside = load_folder(args.outside) if args.outside.is_dir() else []
    profile = load_profile(ROOT / "profiles" / "paper.yaml")
    started = time.perf_counter()
    study = run_study(family, outside, original, profile, settings,
                      set(args.only) if args.only is not None else None)
    study["seconds"] = time.perf_counter() - started
    study["command"] = " ".join(["python", *sys.argv])
    study["load_average"] = os.getloadavg()
    print(table(study))
    print(f"\n{len(study['rows'])} held-out layouts in {study['seconds']:.0f} s; load "
          f"average at the end {study['load_average'][0]:.1f} on {os.cpu_count()} CPUs")
    if args.json:
        args.json.write_text(json.dumps(study, indent=1))


if __name__ == "__main__":
    main()
