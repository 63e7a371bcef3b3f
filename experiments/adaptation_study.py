"""Assist-as-needed across sessions: fixed assistance (the paper), adaptive, and none.

A simulated study through the same code as the CLI: one therapist model (5 simulated
demonstrations, fitted with the default rule) and P learning patients
(:mod:`rlfd_cli.sim.learning_patient`), each in all three arms with the same random draws
(a paired comparison). Each session a patient practises ``--practice`` trials (assisted with
the learnt schedule, assisted with the adapted schedule, or alone) and then does
``--probes`` short trials alone (the probe of performance without the robot; probes are
practice too, in every arm). After each session the adaptive arm's next stiffness comes from
:func:`rlfd_cli.model.adaptation.adapt`, the law ``rlfd adapt`` uses.

Writes into --out: sessions.csv (one row per arm and session, means over patients),
patients.csv (one row per arm, patient and session), summary.json, progress.png, and
state.json after every session (``--resume`` continues from it). Usage:

    python experiments/adaptation_study.py --out study/ [--patients 10] [--sessions 15]
    python experiments/adaptation_study.py --out study-sens/ --sensitivity
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import tempfile
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from rlfd_cli.control.phase import DEFAULT_REFERENCE, REFERENCES, phase_law
from rlfd_cli.control.safety import FORCE_TRIP_FACTOR, SafetyLimits
from rlfd_cli.control.tnvic import control_table
from rlfd_cli.files.profile import load_profile
from rlfd_cli.files.session import read_session
from rlfd_cli.files.task import load_task
from rlfd_cli.geometry import evaluate_path
from rlfd_cli.model.adaptation import DEFAULT_K_FLOOR, AdaptationLaw, adapt, tangent_normal_error
from rlfd_cli.model.pipeline import FitOptions
from rlfd_cli.sim.learning_patient import (
    LearningParameters,
    LearningState,
    after_session,
    after_trial,
    learning_plan,
    learnt_share,
    style_now,
)
from rlfd_cli.sim.people import PatientStyle, tremor
from rlfd_cli.sim.practice import practise_alone, practise_assisted, tunnel_force
from rlfd_cli.sim.robot import RobotParameters, sensor_noise
from rlfd_cli.sim.scenarios import run_ticks
from rlfd_cli.workflow.fitting import fit_session
from rlfd_cli.workflow.recording import record_simulated

ROOT = Path(__file__).resolve().parents[1]
ARMS = ("fixed", "adaptive", "none")
STYLE = PatientStyle()
ROBOT = RobotParameters()


def therapist_model(demo_seed: int):
    """The learnt schedule from 5 simulated demonstrations (CLI code paths, temp session)."""
    profile = load_profile(ROOT / "profiles" / "paper.yaml")
    task = load_task(ROOT / "sample_data" / "task_two_gaps.yaml")
    with tempfile.TemporaryDirectory() as folder:
        session = Path(folder) / "therapist.h5"
        argv = ["experiments/adaptation_study.py"]
        record_simulated(session, profile, task, trials=5, seed=demo_seed, unassisted=False,
                         argv=argv)
        fit_session(session, None, FitOptions(), argv)
        with read_session(session) as reader:
            schedule = reader.model().schedule
    return task.task, schedule, profile.profile


def patient_parameters(base: LearningParameters, seed: int, patient: int) -> LearningParameters:
    """Each patient's own parameters, drawn around ``base`` (seeded): learning rate and
    slacking depth vary between patients."""
    rng = np.random.default_rng([seed, 7919, patient])
    rate = float(np.clip(base.learning_rate * math.exp(rng.normal(0.0, 0.3)), 0.0, 1.0))
    depth = float(np.clip(base.slack_depth + rng.normal(0.0, 0.1), 0.0, 1.0))
    return replace(base, learning_rate=rate, slack_depth=depth)


class Study:
    """The state of a study: per arm, per patient, the learning state; the adaptive arm's
    scales; the rows written so far."""

    def __init__(self, args: argparse.Namespace, base: LearningParameters) -> None:
        self.args = args
        self.task, self.schedule, self.profile = therapist_model(args.demo_seed)
        s = self.schedule
        self.limits = SafetyLimits(k_max=s.k_max, force_trip=FORCE_TRIP_FACTOR * s.f_max,
                                   workspace=(tuple(self.task.workspace.x1),
                                              tuple(self.task.workspace.x2)))
        self.table = control_table(s, self.limits, phase_law(args.reference))
        self.n = run_ticks(self.table, ROBOT)
        self.t = np.arange(self.n) * ROBOT.dt
        idx = np.minimum(np.arange(self.n), s.t.shape[0] - 1)
        self.reference = s.mu[idx]
        self.law = AdaptationLaw()
        self.k_floor = min(DEFAULT_K_FLOOR, s.k_max)
        self.params = [patient_parameters(base, args.seed, p) for p in range(args.patients)]
        t_ref = float(s.t[-1])
        self.states = {arm: [LearningState.fresh(t_ref, pr) for pr in self.params]
                       for arm in ARMS}
        m = self.law_windows()
        self.scales = [(np.ones(m), np.ones(m)) for _ in range(args.patients)]
        self.k_adapt = [(s.k_t.copy(), s.k_n.copy()) for _ in range(args.patients)]
        self.rows: list[dict[str, Any]] = []
        self.next_session = 0

    def law_windows(self) -> int:
        from rlfd_cli.model.adaptation import window_centres

        return window_centres(float(self.schedule.t[-1]), self.law.window_s).shape[0]

    # -- one trial for every patient of the given arms ------------------------------------
    def _draw(self, arm: str, p: int, session: int, trial: int):
        rng = np.random.default_rng([self.args.seed, p, session, trial])
        state = self.states[arm][p]
        style = style_now(state, STYLE)
        pos, vel = learning_plan(self.task, state, style, rng, self.t)
        shake = tremor(rng, self.t, style.tremor_amplitude, style.tremor_hz)
        noise = sensor_noise(rng, self.n, ROBOT.sensor_noise)
        return pos, vel, shake, noise, style

    def _stack(self, draws: list) -> tuple:
        pos = np.stack([d[0] for d in draws], axis=1)
        vel = np.stack([d[1] for d in draws], axis=1)
        shake = np.stack([d[2] for d in draws], axis=1)
        noise = (np.stack([d[3][0] for d in draws], axis=1),
                 np.stack([d[3][1] for d in draws], axis=1))
        stiff = np.array([d[4].arm_stiffness for d in draws])
        damp = np.array([d[4].arm_damping for d in draws])
        return pos, vel, shake, noise, stiff, damp

    def assisted_trial(self, arms: list[str], session: int, trial: int) -> dict:
        """One assisted trial for every patient of ``arms`` side by side."""
        keys = [(arm, p) for arm in arms for p in range(self.args.patients)]
        draws = [self._draw(arm, p, session, trial) for arm, p in keys]
        pos, vel, shake, noise, stiff, damp = self._stack(draws)
        s = self.schedule
        k_t = np.stack([s.k_t if arm == "fixed" else self.k_adapt[p][0] for arm, p in keys], 1)
        k_n = np.stack([s.k_n if arm == "fixed" else self.k_adapt[p][1] for arm, p in keys], 1)
        logs = practise_assisted(self.table, self.limits, k_t, k_n, pos, vel, shake, noise,
                                 stiff, damp, s.f_max, ROBOT)
        out = {}
        for b, (arm, p) in enumerate(keys):
            log = logs[b]
            r = log.t.shape[0]
            outcome = evaluate_path(log.position, self.task) if r else None
            read = log.extra["j"].astype(np.intp) if "j" in log.extra else None
            force = tunnel_force(log.position, self.table, k_t[:, b], k_n[:, b], read)
            vel_h = np.gradient(log.position, log.t, axis=0) if r > 2 else np.zeros((r, 2))
            work = float(np.sum(np.maximum(np.sum(force * vel_h, axis=1), 0.0)) * ROBOT.dt)
            self.states[arm][p] = after_trial(self.states[arm][p], self.params[p], log.t,
                                              pos[:r, b], log.position, self.reference[:r])
            idx = np.minimum(np.arange(r), s.t.shape[0] - 1)
            out[(arm, p)] = {
                "success": bool(outcome.success and log.stop_reason == "none") if r else False,
                "collisions": int(outcome.collisions) if r else 0,
                "stopped": log.stop_reason != "none",
                "robot_force_n": float(np.mean(np.hypot(*force.T))) if r else 0.0,
                "robot_work_j": work,
                "error": (log.t, tangent_normal_error(log.position, s.mu[idx], s.theta[idx])),
            }
        return out

    def alone_trial(self, arms: list[str], session: int, trial: int) -> dict:
        """One trial alone for every patient of ``arms`` side by side."""
        keys = [(arm, p) for arm in arms for p in range(self.args.patients)]
        draws = [self._draw(arm, p, session, trial) for arm, p in keys]
        pos, vel, shake, noise, stiff, damp = self._stack(draws)
        logs = practise_alone(self.task.start, pos, vel, shake, noise, stiff, damp,
                              self.schedule.f_max, ROBOT)
        out = {}
        for b, (arm, p) in enumerate(keys):
            log = logs[b]
            outcome = evaluate_path(log.position, self.task)
            self.states[arm][p] = after_trial(self.states[arm][p], self.params[p], log.t,
                                              pos[:, b], log.position, self.reference)
            out[(arm, p)] = {
                "success": bool(outcome.success), "collisions": int(outcome.collisions),
                "final_distance_m": float(outcome.final_distance),
                "error_rms_m": float(np.sqrt(np.mean(np.sum(
                    (log.position - self.reference) ** 2, axis=1)))),
            }
        return out

    # -- one session ------------------------------------------------------------------------
    def run_session(self, session: int) -> None:
        a = self.args
        practice: dict[tuple[str, int], list[dict]] = {}
        for i in range(a.practice):
            results = self.assisted_trial(["fixed", "adaptive"], session, i)
            results.update({(k, p): {**v, "robot_force_n": 0.0, "robot_work_j": 0.0}
                            for (k, p), v in self.alone_trial(["none"], session, i).items()})
            for key, value in results.items():
                practice.setdefault(key, []).append(value)
        probes: dict[tuple[str, int], list[dict]] = {}
        for q in range(a.probes):
            for key, value in self.alone_trial(list(ARMS), session, a.practice + q).items():
                probes.setdefault(key, []).append(value)
        s = self.schedule
        for p in range(a.patients):
            level = {"fixed": 1.0, "none": 0.0,
                     "adaptive": float(np.mean(self.k_adapt[p][1]) / np.mean(s.k_n))}
            for arm in ARMS:
                trials, pr = practice[(arm, p)], probes[(arm, p)]
                state = self.states[arm][p]
                self.rows.append({
                    "arm": arm, "patient": p, "session": session + 1,
                    "practice_success": float(np.mean([r["success"] for r in trials])),
                    "practice_collisions": float(np.mean([r["collisions"] for r in trials])),
                    "probe_success": float(np.mean([r["success"] for r in pr])),
                    "probe_collisions": float(np.mean([r["collisions"] for r in pr])),
                    "probe_final_distance_mm": 1000 * float(np.mean(
                        [r["final_distance_m"] for r in pr])),
                    "probe_error_rms_mm": 1000 * float(np.mean([r["error_rms_m"] for r in pr])),
                    "assistance_level": level[arm],
                    "robot_force_n": float(np.mean([r["robot_force_n"] for r in trials])),
                    "robot_work_j": float(np.mean([r["robot_work_j"] for r in trials])),
                    "effort": state.effort,
                    "learnt_share": learnt_share(state, self.task, s.t, s.mu),
                })
            runs = practice[("adaptive", p)]
            step = adapt(s.t, s.sigma_t, s.sigma_n, s.k_t, s.k_n, self.scales[p],
                         [r["error"] for r in runs],
                         float(np.mean([r["success"] for r in runs])), self.k_floor, self.law)
            self.scales[p] = (step.scale_t, step.scale_n)
            self.k_adapt[p] = (step.k_t, step.k_n)
        for arm in ARMS:
            self.states[arm] = [after_session(st, pr) for st, pr in
                                zip(self.states[arm], self.params, strict=True)]
        self.next_session = session + 1

    # -- persistence --------------------------------------------------------------------------
    def save(self, path: Path) -> None:
        doc = {"args": vars(self.args) | {"out": str(self.args.out)},
               "next_session": self.next_session, "rows": self.rows,
               "states": {arm: [st.to_json() for st in sts] for arm, sts in self.states.items()},
               "scales": [[st.tolist(), sn.tolist()] for st, sn in self.scales]}
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(doc))
        tmp.replace(path)

    def load(self, path: Path) -> None:
        doc = json.loads(path.read_text())
        self.next_session = int(doc["next_session"])
        self.rows = doc["rows"]
        self.states = {arm: [LearningState.from_json(d) for d in sts]
                       for arm, sts in doc["states"].items()}
        s = self.schedule
        from rlfd_cli.model.adaptation import adapted_stiffness, window_centres

        centres = window_centres(float(s.t[-1]), self.law.window_s)
        self.scales = [(np.asarray(a), np.asarray(b)) for a, b in doc["scales"]]
        self.k_adapt = [(adapted_stiffness(s.t, s.k_t, centres, a, self.k_floor),
                         adapted_stiffness(s.t, s.k_n, centres, b, self.k_floor))
                        for a, b in self.scales]


def session_means(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Mean over patients per arm and session."""
    keys = [k for k in rows[0] if k not in ("arm", "patient", "session")]
    out = []
    for arm in ARMS:
        for session in sorted({r["session"] for r in rows}):
            group = [r for r in rows if r["arm"] == arm and r["session"] == session]
            if group:
                out.append({"arm": arm, "session": session,
                            **{k: float(np.mean([r[k] for r in group])) for k in keys}})
    return out


def write_csv(rows: list[dict[str, Any]], path: Path) -> None:
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (f"{v:.4g}" if isinstance(v, float) else v)
                             for k, v in row.items()})


def write_figure(means: list[dict[str, Any]], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [("practice_success", "success while practising"),
              ("probe_success", "success alone (probe)"),
              ("probe_error_rms_mm", "RMS error alone from mu [mm]"),
              ("assistance_level", "assistance level (mean k_n / learnt)"),
              ("robot_force_n", "mean robot (tunnel) force [N]"),
              ("effort", "patient effort (1 = full)")]
    fig, axes = plt.subplots(2, 3, figsize=(11, 6), sharex=True)
    for ax, (key, label) in zip(axes.flat, panels, strict=True):
        for arm in ARMS:
            rows = [r for r in means if r["arm"] == arm]
            ax.plot([r["session"] for r in rows], [r[key] for r in rows], marker="o", ms=3,
                    label=arm)
        ax.set_title(label, fontsize=9)
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("session")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def summary(means: list[dict[str, Any]], first: int = 3, last: int = 3) -> dict[str, Any]:
    """Per arm: mean over the first and the last sessions of the main measures."""
    out: dict[str, Any] = {}
    sessions = sorted({r["session"] for r in means})
    for arm in ARMS:
        rows = [r for r in means if r["arm"] == arm]
        head = [r for r in rows if r["session"] in sessions[:first]]
        tail = [r for r in rows if r["session"] in sessions[-last:]]
        out[arm] = {f"{part}_{k}": float(np.mean([r[k] for r in group]))
                    for part, group in (("first", head), ("last", tail))
                    for k in ("practice_success", "practice_collisions", "probe_success",
                              "probe_error_rms_mm", "assistance_level", "robot_force_n",
                              "effort", "learnt_share")}
    return out


def run_study(args: argparse.Namespace, base: LearningParameters, out: Path,
              label: str) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    study = Study(args, base)
    state_path = out / "state.json"
    if args.resume and state_path.exists():
        study.load(state_path)
        print(f"{label}: resuming at session {study.next_session + 1}", file=sys.stderr)
    for session in range(study.next_session, args.sessions):
        started = time.monotonic()
        study.run_session(session)
        study.save(state_path)
        print(f"{label}: session {session + 1}/{args.sessions} "
              f"({time.monotonic() - started:.0f} s)", file=sys.stderr)
    means = session_means(study.rows)
    write_csv(study.rows, out / "patients.csv")
    write_csv(means, out / "sessions.csv")
    write_figure(means, out / "progress.png", f"{label}: {args.patients} patients x "
                 f"{args.sessions} sessions ({args.practice} practice + {args.probes} probe "
                 "trials each)")
    result = {"label": label, "reference": args.reference, "parameters": asdict(base),
              "law": study.law.as_attrs(),
              "k_floor_n_per_m": study.k_floor, "summary": summary(means)}
    (out / "summary.json").write_text(json.dumps(result, indent=2) + "\n")
    return result


SENSITIVITY = {
    "default": {},
    "learning x0.5": {"learning_rate": 0.05},
    "learning x2": {"learning_rate": 0.2},
    "no slacking": {"slack_depth": 0.0},
    "strong slacking": {"slack_depth": 0.9},
    "no guidance learning": {"guidance_gain": 0.0},
    "strong guidance learning": {"guidance_gain": 0.5},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--patients", type=int, default=10)
    parser.add_argument("--sessions", type=int, default=15)
    parser.add_argument("--practice", type=int, default=6, help="practice trials per session")
    parser.add_argument("--probes", type=int, default=2, help="probe trials alone per session")
    parser.add_argument("--seed", type=int, default=1, help="patients' seed")
    parser.add_argument("--demo-seed", type=int, default=1, help="demonstrations' seed")
    parser.add_argument("--learning-rate", type=float, default=None)
    parser.add_argument("--slack-depth", type=float, default=None)
    parser.add_argument("--guidance-gain", type=float, default=None)
    parser.add_argument("--sensitivity", action="store_true",
                        help="run every variant of SENSITIVITY (each in its own subfolder)")
    parser.add_argument("--variants", default=",".join(SENSITIVITY),
                        help="with --sensitivity: comma-separated variant labels to run")
    parser.add_argument("--reference", choices=REFERENCES, default=DEFAULT_REFERENCE,
                        help="where the controller reads the schedule (rlfd practise "
                        "--reference); the adaptation law's errors are from mu(t) either way")
    parser.add_argument("--resume", action="store_true", help="continue from state.json")
    args = parser.parse_args()
    base = LearningParameters()
    changes = {k: getattr(args, k) for k in ("learning_rate", "slack_depth", "guidance_gain")
               if getattr(args, k) is not None}
    base = replace(base, **changes)
    if not args.sensitivity:
        result = run_study(args, base, args.out, "adaptation study")
        print(json.dumps(result["summary"], indent=2))
        return
    table = []
    for label in args.variants.split(","):
        change = SENSITIVITY[label]
        folder = args.out / label.replace(" ", "_")
        result = run_study(args, replace(base, **change), folder, label)
        for arm, values in result["summary"].items():
            table.append({"variant": label, "arm": arm, **values})
    name = "sensitivity.csv" if args.variants == ",".join(SENSITIVITY) else \
        f"sensitivity-{args.variants.replace(' ', '_').replace(',', '+')}.csv"
    write_csv(table, args.out / name)
    print((args.out / name).read_text())


if __name__ == "__main__":
    main()
