"""``rlfd demo``: the whole workflow on the bundled profile and task, into a fresh folder."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from rlfd_cli.errors import InputError
from rlfd_cli.files.atomic import output_folder, write_atomic
from rlfd_cli.files.profile import load_profile
from rlfd_cli.files.task import load_task
from rlfd_cli.model.pipeline import FitOptions
from rlfd_cli.report.cohort import run_batch
from rlfd_cli.workflow.assisting import AssistOptions, assist_session
from rlfd_cli.workflow.checking import CheckOptions, check_session
from rlfd_cli.workflow.fitting import fit_session
from rlfd_cli.workflow.recording import record_simulated

DEMONSTRATIONS = 5
UNASSISTED = 3
#: Monte Carlo runs of the demo's safety check (``rlfd check`` with its defaults: the model
#: as learnt, no tuning): a few seconds on the bundled task; a clinical check uses rlfd
#: check's default of 1000.
CHECK_RUNS = 300
ASSISTED = 3


@dataclass
class DemoResult:
    folder: Path
    session: Path
    report_pdf: Path | None
    report_json: Path
    summary: dict[str, Any] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)


def bundled_text(name: str) -> str:
    """A file shipped inside the package (``profile.yaml``, ``task.yaml``)."""
    return resources.files("rlfd_cli").joinpath("bundled", name).read_text("utf-8")


def _copy_default(folder: Path, name: str) -> Path:
    """Put the bundled file into the demo folder (never replacing a different one)."""
    target = folder / name
    text = bundled_text(name)
    if target.exists():
        if target.read_text("utf-8") != text:
            raise InputError("exists and differs from the bundled default; choose another "
                             "--out", path=target)
        return target
    write_atomic(target, text.encode("utf-8"))
    return target


STEPS = 7


def _quiet(text: str) -> None:
    """The default ``say``: nothing."""


def run_demo(folder: Path, seed: int, argv: list[str],
             say: Callable[[str], None] = _quiet) -> DemoResult:
    """Record, fit, check the model as learnt (``rlfd check``, no ``--tune``), assist (with
    the worst-case test) and report, all under ``folder``.
    ``say`` receives one line as each step starts and one as it ends (the CLI prints them
    to stderr as they come)."""
    output_folder(folder, "the demo folder")
    session = folder / "session.h5"
    if session.exists():
        raise InputError("exists already: the demo never adds to an existing session; choose "
                         "another --out", path=session)
    profile = load_profile(_copy_default(folder, "profile.yaml"))
    task = load_task(_copy_default(folder, "task.yaml"))
    clock: dict[str, float] = {}
    count = iter(range(1, STEPS + 1))

    def begin(text: str) -> float:
        say(f"[{next(count)}/{STEPS}] {text} ...")
        return time.perf_counter()

    def done(name: str, start: float, result: str) -> None:
        seconds = time.perf_counter() - start
        clock[name] = round(clock.get(name, 0.0) + seconds, 3)
        say(f"      {result} ({seconds:.1f} s)")

    t0 = begin(f"recording {DEMONSTRATIONS} simulated demonstrations (therapist with patient)")
    demos = record_simulated(session, profile, task, trials=DEMONSTRATIONS, seed=seed,
                             unassisted=False, argv=argv)
    done("record", t0, f"{sum(d.success for d in demos)} of {len(demos)} reached B")
    t0 = begin(f"recording {UNASSISTED} simulated trials of the patient alone")
    alone = record_simulated(session, None, task, trials=UNASSISTED, seed=seed,
                             unassisted=True, argv=argv)
    done("record", t0, f"{sum(a.success for a in alone)} of {len(alone)} reached B, "
         f"{sum(a.collisions for a in alone)} wall collisions")
    t0 = begin("fitting the model (GMM, mean path and band) and the stiffness schedule")
    fitted = fit_session(session, None, FitOptions(seed=seed), argv)
    done("fit", t0, f"K = {fitted.result.gmm.n_components}")
    t0 = begin(f"checking the model's safety as learnt: {CHECK_RUNS} simulated pushes and "
               "patients")
    check = check_session(session, CheckOptions(runs=CHECK_RUNS, seed=seed), argv)
    passed = bool(check.doc["passed"])
    done("check", t0, f"{'passed' if passed else 'FAILED'} as learnt: "
         f"{check.doc['collisions']} collision(s) in {CHECK_RUNS} runs")
    t0 = begin(f"assisting the simulated patient, {ASSISTED} runs")
    # A demo whose check failed still shows the workflow, unchecked (said, and recorded
    # with every run); the failed check is on page 1 of the report.
    unchecked = not passed
    assisted = assist_session(session, AssistOptions(trials=ASSISTED, seed=seed,
                                                     unchecked=unchecked), argv)
    done("assist", t0, f"{sum(r.success for r in assisted)} of {len(assisted)} reached B "
         "without a collision")
    t0 = begin("worst case: a constant push of f_max in 4 directions")
    worst = assist_session(session, AssistOptions(seed=seed, worst_case=True,
                                                  unchecked=unchecked), argv)
    done("assist", t0, f"{sum(r.collisions for r in worst)} wall collisions")
    t0 = begin("writing the report (PDF and JSON)")
    (row,) = run_batch([session], folder, json_only=False, workers=1)
    done("report", t0, "written" if row["status"] == "ok" else "failed")
    if row["status"] != "ok":
        raise InputError(f"the report failed: {row['error']}", path=session)
    schedule = fitted.result.schedule
    summary = {
        "demonstrations": len(demos),
        "demonstrations_successful": sum(d.success for d in demos),
        "unassisted": len(alone),
        "unassisted_successful": sum(a.success for a in alone),
        "unassisted_collisions": sum(a.collisions for a in alone),
        "K": fitted.result.gmm.n_components,
        "k_t_range_n_per_m": [float(schedule.k_t.min()), float(schedule.k_t.max())],
        "k_n_range_n_per_m": [float(schedule.k_n.min()), float(schedule.k_n.max())],
        "check_passed": passed,
        "check_collisions": int(check.doc["collisions"]),
        "check_runs": CHECK_RUNS,
        "assisted": len(assisted),
        "assisted_successful": sum(r.success for r in assisted),
        "worst_case_collisions": [r.collisions for r in worst],
        "worst_case_labels": [r.label for r in worst],
    }
    return DemoResult(folder, session, Path(row["report_pdf"]), Path(row["report_json"]),
                      summary, clock)
