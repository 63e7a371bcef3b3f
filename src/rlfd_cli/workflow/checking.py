"""``rlfd check``: a Monte Carlo safety case for the session's current model.

N runs (run k draws from ``default_rng([seed, k])``, see :mod:`rlfd_cli.sim.pushes`) on the
batch simulator, spread over processes; each is scored on the task with the real handle
(:func:`rlfd_cli.geometry.min_clearance_batch`). The result (collision probability with a
95% Wilson interval, overall and per gap, goal rate, clearance percentiles, the largest
deviation in sigma units measured on the robot, the energy audit, the Kronander-Billard
stability report of the schedule, the worst runs) is stored under /checks/check_<n> with
the fit_id and a digest of the schedule it checked. ``--tune`` walks
:data:`rlfd_cli.control.tuning.TUNE_LADDER` until a setting passes.
"""

from __future__ import annotations

import math
import multiprocessing
import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from rlfd_cli import bounds
from rlfd_cli.control.energy import TankSettings, kronander_billard
from rlfd_cli.control.phase import (
    DEFAULT_REFERENCE,
    checked_reference,
    phase_law,
    rate_bounds,
    reference_attrs,
)
from rlfd_cli.control.safety import FORCE_TRIP_FACTOR, MAX_SPEED_DEFAULT, SafetyLimits
from rlfd_cli.control.tnvic import ControlTable, control_table
from rlfd_cli.control.tuning import TUNE_LADDER, Tuning, apply_tuning, floor_of
from rlfd_cli.errors import InputError, PartialFailureError
from rlfd_cli.files.session import SessionReader, read_session
from rlfd_cli.files.session_store import SessionWriter
from rlfd_cli.files.task import LoadedTask, task_from_text
from rlfd_cli.files.writer import add_check
from rlfd_cli.model.schedule import Schedule, schedule_digest
from rlfd_cli.sim.montecarlo import (
    ChunkResult,
    simulate_chunk,
)
from rlfd_cli.sim.pushes import KINDS, Push
from rlfd_cli.sim.robot import RobotParameters
from rlfd_cli.task.model import Task
from rlfd_cli.workflow.layout_schedules import schedule_on

#: Runs per side-by-side batch: numpy's per-call cost (~1 us) dominates a tick up to a few
#: hundred runs, so one batch per worker; 600 runs x 12000 ticks x ~14 series ~ 0.8 GB.
CHUNK = 600
#: The worst runs kept (paths for the figure, push for --replay).
N_WORST = 5
#: The standard normal quantile of a two-sided 95% interval.
Z95 = 1.959963984540054
FRAMES = ("tn", "world")
PUSH_KINDS = ("diagonal", *KINDS, "patient")


@dataclass(frozen=True)
class CheckOptions:
    """What ``rlfd check`` runs. SI units; probabilities in [0, 1]."""

    runs: int = 1000
    seed: int = 0
    max_collision_probability: float = 0.0
    tank: TankSettings = field(default_factory=TankSettings)
    tuning: Tuning = field(default_factory=Tuning)
    max_speed: float = MAX_SPEED_DEFAULT
    force_trip: float | None = None
    workers: int = 2
    reference: str = DEFAULT_REFERENCE  # "clock" or "progress" (rlfd_cli.control.phase)

    def __post_init__(self) -> None:
        """The bounds of ``rlfd check``'s options (rlfd_cli.options), for library callers
        too: a value the CLI refuses is an input error here, never a crash mid-check."""
        bounds.check("check", {
            "--runs": self.runs, "--seed": self.seed,
            "--max-collision-probability": self.max_collision_probability,
            "--max-speed": self.max_speed, "--force-trip": self.force_trip,
            "--stiffness-rise-limit": self.tuning.stiffness_rise_limit,
            "--floor-factor": self.tuning.floor_factor, "--tank-max": self.tank.t_max,
            "--workers": self.workers})
        object.__setattr__(self, "reference", bounds.choose("check", "--reference",
                                                            self.reference))


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for k successes in n trials (95% for the default z)."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    # At k = 0 (k = n) the bound is exactly 0 (1); the formula leaves a rounding residue.
    return (0.0 if k == 0 else max(0.0, centre - half)), (1.0 if k == n else
                                                          min(1.0, centre + half))


@dataclass
class Setup:
    """Everything a run needs, built once per check (picklable, for worker processes)."""

    schedule: Schedule
    table: ControlTable
    limits: SafetyLimits
    task: Task
    tank: TankSettings
    tuning: Tuning
    reference: str = DEFAULT_REFERENCE


def make_setup(schedule: Schedule, task: Task, options: CheckOptions) -> Setup:
    """Apply the tuning and the wall floor to the schedule, then the safety layer (cap, rise
    limit)."""
    tuned = apply_tuning(schedule, task, options.tuning, phase_law(options.reference))
    trip = options.force_trip if options.force_trip is not None else (
        FORCE_TRIP_FACTOR * schedule.f_max)
    limits = SafetyLimits(k_max=schedule.k_max, max_speed=options.max_speed,
                          stiffness_rise_limit=options.tuning.stiffness_rise_limit,
                          force_trip=trip,
                          workspace=task.workspace_bounds)
    return Setup(tuned, control_table(tuned, limits, phase_law(options.reference)), limits,
                 task, options.tank, options.tuning, options.reference)


def _chunk_job(setup: Setup, seed: int, indices: list[int]) -> ChunkResult:
    s = setup.schedule
    return simulate_chunk(setup.table, setup.limits, setup.task, s.f_max, seed, indices,
                          (s.sigma_t, s.sigma_n), setup.tank)


def plan_chunks(runs: int, workers: int) -> list[list[int]]:
    """Run indices in batches of at most CHUNK, a multiple of ``workers`` in number, about
    equal in size; run k goes to batch k mod count (so each mixes every kind of run)."""
    count = max(1, math.ceil(runs / CHUNK))
    if workers > 1 and runs >= 2 * workers:
        count = workers * math.ceil(count / workers)
    return [list(range(b, runs, count)) for b in range(count)]


def run_monte_carlo(setup: Setup, seed: int, runs: int, workers: int = 2,
                    progress: Callable[[Iterable[Any], int], Iterable[Any]] = lambda x, n: x,
                    meanwhile: Callable[[], None] | None = None) -> ChunkResult:
    """All runs, merged in run-index order. ``workers`` > 1 forks worker processes (where
    the platform forks; else runs in this process) through the project's one pool
    (:func:`rlfd_cli.workflow.batch_pool.run_jobs`: workers die with this process and do not
    keep the session's lock). A worker that died (out of memory) fails the check: nothing
    is stored from a check with missing runs. ``meanwhile``: this process's own work, done
    while the workers simulate (first, without workers); an exception from it ends the
    check."""
    from rlfd_cli.workflow.batch_pool import WorkerDied, run_jobs

    chunks = plan_chunks(runs, workers)
    jobs = [(setup, seed, c) for c in chunks]
    can_fork = "fork" in multiprocessing.get_all_start_methods()
    if workers > 1 and len(jobs) > 1 and can_fork:
        # A stopped check stores nothing: its runs in flight are not waited for.
        results = run_jobs(_chunk_job, jobs, workers, progress=progress, meanwhile=meanwhile,
                           finish_in_flight=False)
        for item in results:
            if isinstance(item, WorkerDied):
                raise PartialFailureError(
                    f"{len(chunks[item.index])} of the check's runs could not be simulated: "
                    f"the worker process simulating them {item.how()}; nothing was stored "
                    "(try fewer --runs or --workers 1)")
    else:
        if meanwhile is not None:
            meanwhile()
        results = [_chunk_job(*job) for job in progress(jobs, len(jobs))]
    return merge(results)


def merge(results: list[ChunkResult]) -> ChunkResult:
    """Chunk results merged and sorted by run index."""
    indices = [k for r in results for k in r.indices]
    order = np.argsort(indices)

    def cat(get: Callable[..., Any], axis: int = 0) -> Any:
        return np.concatenate([get(r) for r in results], axis=axis).take(order, axis=axis)

    pushes = [p for r in results for p in r.pushes]
    reasons = [x for r in results for x in r.reasons]
    return ChunkResult(
        [indices[i] for i in order], [pushes[i] for i in order], cat(lambda r: r.clearance),
        cat(lambda r: r.passage), cat(lambda r: r.final_distance), cat(lambda r: r.dev_sigma),
        cat(lambda r: r.dev_sigma_free),
        {key: cat(lambda r, key=key: r.audit[key]) for key in results[0].audit},
        [reasons[i] for i in order], cat(lambda r: r.paths, axis=1), cat(lambda r: r.mean_k),
        cat(lambda r: r.rms_dev), cat(lambda r: r.rms_path_dev))


def run_outcomes(res: ChunkResult, task: Task) -> dict[str, np.ndarray]:
    """Per run: collided (per gap and any), passed in order, goal reached, success."""
    clear = res.clearance
    hit = clear < 0 if task.reach > 0 else clear <= 0
    order = np.all(np.isfinite(res.passage), axis=1)
    if res.passage.shape[1] > 1:
        with np.errstate(invalid="ignore"):  # inf - inf where a run passed neither gap
            order &= np.all(np.diff(res.passage, axis=1) > 0, axis=1)
    goal = res.final_distance <= task.goal.tolerance
    stopped = np.array([r != "none" for r in res.reasons])
    return {"hit": hit, "collided": hit.any(axis=1), "in_order": order, "goal": goal,
            "stopped": stopped,
            "success": ~hit.any(axis=1) & order & goal & ~stopped}


def summarise(res: ChunkResult, setup: Setup, options: CheckOptions) -> dict[str, Any]:
    """The check's result document (the ``--json`` keys; docs/json-output.md)."""
    task = setup.task
    out = run_outcomes(res, task)
    n = len(res.indices)
    k = int(out["collided"].sum())
    per_gap = {}
    for j, gap in enumerate(task.gaps):
        kj = int(out["hit"][:, j].sum())
        per_gap[gap.name] = {"probability": kj / n, "ci95": list(wilson(kj, n)),
                             "collisions": kj}
    worst_clear = res.clearance.min(axis=1)
    worst = [int(i) for i in np.argsort(worst_clear, kind="stable")[:N_WORST]]
    audit = res.audit
    net = audit["max_net_generated_j"]
    schedule = setup.schedule
    stability = kronander_billard(setup.table.t, setup.table.k_t, setup.table.k_n,
                                  schedule.tau, RobotParameters().mass, setup.table.theta,
                                  rate_bounds(setup.table.phase))
    by_kind = {}
    for kind in PUSH_KINDS:
        mask = np.array([p.kind == kind for p in res.pushes])
        if mask.any():
            by_kind[kind] = {"runs": int(mask.sum()),
                             "collisions": int(out["collided"][mask].sum())}
    probability = k / n
    passed = probability <= options.max_collision_probability
    return {
        "runs": n, "seed": options.seed, "passed": bool(passed),
        "max_collision_probability": options.max_collision_probability,
        "collisions": k, "collision_probability": probability,
        "collision_ci95": list(wilson(k, n)),
        "goal_rate": float(out["goal"].mean()), "success_rate": float(out["success"].mean()),
        "min_clearance_m": {f"p{q}": float(np.percentile(worst_clear, q)) for q in (0, 1, 50)},
        "per_gap": {name: v["probability"] for name, v in per_gap.items()},
        "per_gap_detail": per_gap,
        "by_kind": by_kind,
        "max_deviation_sigma": float(res.dev_sigma.max()),
        "max_deviation_sigma_below_k_max": float(res.dev_sigma_free.max()),
        "protective_stops": int(out["stopped"].sum()),
        "freedom": {"mean_k_n_per_m": float(res.mean_k.mean()),
                    "rms_deviation_m": float(np.sqrt(np.mean(res.rms_dev ** 2))),
                    "rms_path_deviation_m": float(np.sqrt(np.mean(res.rms_path_dev ** 2)))},
        "energy": {"max_net_generated_j": float(net.max()),
                   "runs_generating_net_energy": int((net > 1e-9).sum()),
                   "mean_injected_j": float(audit["injected_j"].mean()),
                   "max_injected_j": float(audit["injected_j"].max()),
                   "mean_dissipated_j": float(audit["dissipated_j"].mean()),
                   "max_abs_rotation_j": float(np.abs(audit["rotation_j"]).max())},
        "stability": stability.as_dict(),
        "settings": {"tuning": setup.tuning.as_attrs(), "tank": setup.tank.as_attrs(),
                     "wall_floor_factor": floor_of(setup.tuning),
                     "limits": setup.limits.as_attrs(),
                     "reference": reference_attrs(setup.table.phase)},
        "worst": [{"run_index": res.indices[i], "push": res.pushes[i].as_dict(),
                   "description": res.pushes[i].describe(),
                   "min_clearance_m": {g.name: float(res.clearance[i, j])
                                       for j, g in enumerate(task.gaps)},
                   "collided": bool(out["collided"][i]), "goal_reached": bool(out["goal"][i]),
                   "deviation_sigma": float(res.dev_sigma[i]),
                   "replay": f"rlfd check SESSION --replay {res.indices[i]}"}
                  for i in worst],
    }


def envelope_extent(task: Task) -> list[float]:
    """The envelope's extent [x1 min, x1 max, x2 min, x2 max] m: the workspace."""
    (a1, b1), (a2, b2) = task.workspace.x1, task.workspace.x2
    return [a1, b1, a2, b2]


def envelope(res: ChunkResult, task: Task, bin_m: float = 1e-3) -> tuple[np.ndarray, list]:
    """Counts (nx1, nx2) of path samples per 1 mm cell over the workspace; extent [m]. The
    counts of ``np.histogram2d`` with that range (cells [e_k, e_k+1), the last one closed;
    samples outside or NaN not counted), binned by :func:`_cells`."""
    a1, b1, a2, b2 = envelope_extent(task)
    bins = (max(1, round((b1 - a1) / bin_m)), max(1, round((b2 - a2) / bin_m)))
    k1 = _cells(res.paths[..., 0].ravel().astype(np.float64), np.linspace(a1, b1, bins[0] + 1))
    k2 = _cells(res.paths[..., 1].ravel().astype(np.float64), np.linspace(a2, b2, bins[1] + 1))
    inside = (k1 >= 0) & (k1 < bins[0]) & (k2 >= 0) & (k2 < bins[1])
    counts = np.bincount(k1[inside] * bins[1] + k2[inside], minlength=bins[0] * bins[1])
    return counts.reshape(bins).astype(np.int32), [a1, b1, a2, b2]


def _cells(x: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Each x's cell among ``edges`` (m + 1,) increasing: k with edges[k] <= x <
    edges[k + 1], x = edges[m] in cell m - 1 (as np.histogram2d), -1 below and for NaN, m
    above. From the uniform spacing's guess, moved by one where the edges say so, then
    every cell checked against the edges; where the guess was off by more (never on a
    uniform grid), np.searchsorted's (the histogram's own binning, ~2x slower on the
    check's 1.6 M samples)."""
    m = edges.shape[0] - 1
    nan = np.isnan(x)
    x = np.where(nan, -np.inf, x)
    guess = np.clip((x - edges[0]) * (m / (edges[m] - edges[0])), 0, m - 1).astype(np.intp)
    k = guess - (x < edges[guess]) + (x >= edges[guess + 1])
    low, high = edges[np.clip(k, 0, m)], edges[np.clip(k + 1, 0, m)]
    ok = np.where(k < 0, x < edges[0], np.where(k >= m, x >= edges[m],
                                                 (low <= x) & (x < high)))
    if not ok.all():
        k = np.searchsorted(edges, x, side="right") - 1
    return np.where(x == edges[m], m - 1, k)


def check_arrays(res: ChunkResult, task: Task, doc: dict[str, Any]) -> dict[str, np.ndarray]:
    """The datasets of /checks/<check> by name (their units: rlfd_cli.files.spec.CHECK)."""
    out = run_outcomes(res, task)
    counts, _ = envelope(res, task)
    worst = [int(np.searchsorted(res.indices, w["run_index"])) for w in doc["worst"]]
    p = res.pushes
    arrays: dict[str, np.ndarray] = {
        "run_index": np.array(res.indices),
        "clearance": res.clearance,
        "passage_step": res.passage,
        "final_distance": res.final_distance,
        "collided": out["collided"],
        "success": out["success"],
        "deviation_sigma": res.dev_sigma,
        "deviation_sigma_below_k_max": res.dev_sigma_free,
        "mean_k": res.mean_k,
        "rms_deviation": res.rms_dev,
        "rms_path_deviation": res.rms_path_dev,
        "push_kind": np.array([PUSH_KINDS.index(x.kind) for x in p]),
        "push_frame": np.array([FRAMES.index(x.frame) for x in p]),
        "push_magnitude": np.array([x.magnitude for x in p]),
        "push_direction": np.array([x.direction for x in p]),
        "push_freq": np.array([x.freq_hz for x in p]),
        "push_onset": np.array([x.onset_s for x in p]),
        "envelope_counts": counts,
        "worst_paths": res.paths[:, worst, :].transpose(1, 0, 2).astype(np.float64),
    }
    for key, values in res.audit.items():
        arrays[f"energy_{key[:-2]}"] = values
    return arrays


def load_for_check(reader: SessionReader, session: Path,
                   task_override: LoadedTask | None):
    model = reader.fitted_model()
    if task_override is not None:
        return model, task_override.task, task_override.source, task_override.text
    text = reader.task_text()
    if text is None:
        raise InputError("the session has no task (its trials were imported from CSV): give "
                         "--task TASK.yaml", path=session)
    return model, task_from_text(text, f"{session}:/task/yaml"), "session:/task", text


@dataclass
class CheckOutcome:
    """What ``rlfd check`` prints and stores."""

    doc: dict[str, Any]
    name: str
    result: ChunkResult
    setup: Setup


def check_session(session: Path, options: CheckOptions, argv: list[str], *, tune: bool = False,
                  task_override: LoadedTask | None = None,
                  progress: Callable[[Iterable[Any], int], Iterable[Any]] = lambda x, n: x,
                  report: Callable[[str], None] = lambda line: None) -> CheckOutcome:
    """Run the check (and with ``tune`` the search), store it under /checks, return it."""
    with SessionWriter(session, argv, must_exist=True) as writer:
        with read_session(session) as reader:
            model, task, task_source, task_text = load_for_check(reader, session, task_override)
            # On another layout a task-parameterised model's schedule is reproduced for it:
            # the check then covers (and its digest names) that schedule.
            schedule = schedule_on(model, reader, task_override).schedule
        tried: list[dict[str, Any]] = []
        ladder = [options.tuning, *(t for t in TUNE_LADDER if t != options.tuning)] if tune \
            else [options.tuning]
        for tuning in ladder:
            opts = replace(options, tuning=tuning)
            setup = make_setup(schedule, task, opts)
            # The session's verification before the first change (writer.change would do it
            # after the runs) is done while the workers simulate: ~0.4 s of this process's
            # own off the wall time. A session that does not verify ends the check at once.
            res = run_monte_carlo(setup, opts.seed, opts.runs, opts.workers, progress,
                                  meanwhile=writer.verify_once)
            doc = summarise(res, setup, opts)
            tried.append({"tuning": tuning.as_attrs(), "description": tuning.describe(),
                          "collision_probability": doc["collision_probability"],
                          "collision_ci95": doc["collision_ci95"], "passed": doc["passed"],
                          "freedom": doc["freedom"]})
            report(f"{tuning.describe()}: collision probability "
                   f"{doc['collision_probability']:.4f} "
                   f"[{doc['collision_ci95'][0]:.4f}, {doc['collision_ci95'][1]:.4f}]")
            if doc["passed"]:
                break
        doc.update({"fit_id": model.attrs.get("fit_id"), "task_id": task.task_id,
                    "task_source": task_source, "handle_radius_m": task.handle_radius,
                    "wall_thickness_m": task.wall_thickness,
                    "schedule_sha256": schedule_digest(schedule)})
        if tune:
            doc["tune"] = {"tried": tried, "found": doc["passed"],
                           "before": tried[0], "after": tried[-1]}
        attrs = {"fit_id": doc["fit_id"], "schedule_sha256": doc["schedule_sha256"],
                 "seed": options.seed, "runs": options.runs, "passed": doc["passed"],
                 "tuning": setup.tuning.as_attrs(), "tank": setup.tank.as_attrs(),
                 # What the safety gate compares a run with (rlfd_cli.workflow.gate):
                 "limits": setup.limits.as_attrs(), "handle_radius_m": task.handle_radius,
                 "reference": reference_attrs(setup.table.phase),
                 "tuned": bool(tune), "summary": _small(doc),
                 "push_kinds": list(PUSH_KINDS), "push_frames": list(FRAMES),
                 "gap_names": list(task.gap_names), "task_source": task_source,
                 "task_yaml": task_text,
                 "envelope_extent_m": envelope_extent(task)}
        verdict = "passed" if doc["passed"] else "FAILED"
        with writer.change("check", f"{options.runs} Monte Carlo runs (seed {options.seed}), "
                           f"{doc['collisions']} collision(s): {verdict}",
                           details={"fit_id": doc["fit_id"], "tuning": setup.tuning.as_attrs(),
                                    "tank": setup.tank.as_attrs(),
                                    "reference": setup.reference}) as h5:
            name = add_check(h5, check_arrays(res, task, doc), attrs)
        doc["check"] = name
    return CheckOutcome(doc, name, res, setup)


def _small(doc: dict[str, Any]) -> dict[str, Any]:
    """The summary kept as an attribute (HDF5 attributes are limited to 64 kB)."""
    keep = dict(doc)
    keep["stability"] = {k: v for k, v in doc["stability"].items()
                         if k != "violation_spans_s"}
    keep["stability"]["n_violation_spans"] = {
        axis: len(spans) for axis, spans in doc["stability"]["violation_spans_s"].items()}
    return keep


def latest_check(reader: SessionReader) -> tuple[str, dict[str, Any]] | None:
    """(name, attrs) of the session's most recent check, or None."""
    names = reader.check_names()
    return (names[-1], reader.check_attrs(names[-1])) if names else None


def options_of_check(attrs: dict[str, Any]) -> CheckOptions:
    """The options a stored check ran with (its /checks attributes), as far as they decide
    its runs: runs, seed, tuning, tank, reference, and the safety layer's speed limit and
    force trip (``limits``; a check stored without them ran with the defaults)."""
    limits = attrs.get("limits") or {}
    trip = limits.get("force_trip")
    return CheckOptions(runs=int(attrs.get("runs", 0)), seed=int(attrs["seed"]),
                        tuning=Tuning.from_attrs(attrs.get("tuning")),
                        tank=tank_from_attrs(attrs.get("tank")),
                        max_speed=float(limits.get("max_speed", MAX_SPEED_DEFAULT)),
                        force_trip=None if trip is None else float(trip),
                        reference=checked_reference(attrs))


def tank_from_attrs(attrs: dict[str, Any] | None) -> TankSettings:
    attrs = attrs or {}
    return TankSettings(bool(attrs.get("enabled")), float(attrs.get("t_max_j", 0.5)),
                        float(attrs.get("t_min_j", 1e-3)))


def default_workers() -> int:
    """Both cores (or as many as there are, up to 2: the batch path is memory-bound)."""
    return max(1, min(2, os.cpu_count() or 1))


__all__ = ["CheckOptions", "CheckOutcome", "Push", "check_session", "wilson"]
