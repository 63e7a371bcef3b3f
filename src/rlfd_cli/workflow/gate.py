"""The safety gate: the one place that decides whether a model may move a patient.

Every command that moves a patient (``rlfd assist``, ``rlfd practise``, and any later one)
calls :func:`decide` before it simulates anything. A run goes ahead only when the latest
``rlfd check`` of that very model (fit id and schedule digest) on that very layout passed and
tested settings *at least as strict* as the run's, and no check of it failed with settings
at least as strict as the run's (runs with them collided: a later, smaller or looser pass
does not undo that):

=====================  ==========================================================
setting                the run is at least as strict when
=====================  ==========================================================
max speed [m/s]        run <= checked
force trip [N]         run <= checked (trips earlier)
stiffness-rise limit   checked off, or run <= checked (a limit only raises k early)
stiffness floor        checked none, or run >= checked (a higher floor is stiffer)
energy tank            the same as checked (on/off and capacity): another controller
k_max [N/m]            run <= checked (the profile's cap the check applied)
handle radius [m]      run <= checked
reference mode         the same as checked (``clock`` when a check names none)
worst-case pushes      the check ran the four f_max diagonals (runs 0-3)
=====================  ==========================================================

A setting the command was not given is taken from the check (its tuned settings are applied:
``practise`` and ``assist`` run what was checked). Otherwise the command exits 8 naming the
setting and the check. ``--unchecked`` runs anyway; the decision is then recorded in the
audit entry and in every run's attributes (``gate`` = ``unchecked``, ``gate_reason``).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from rlfd_cli.console import shell_word
from rlfd_cli.control.energy import TankSettings
from rlfd_cli.control.phase import CLOCK, checked_reference
from rlfd_cli.control.safety import FORCE_TRIP_FACTOR, MAX_SPEED_DEFAULT
from rlfd_cli.control.tuning import Tuning
from rlfd_cli.errors import CheckFailedError, IntegrityError
from rlfd_cli.files.task import task_from_text
from rlfd_cli.task.model import Task

#: The reference mode of a check or run that names none (every run before --reference).
DEFAULT_REFERENCE = CLOCK
#: Runs 0-3 of every check are the paper's four f_max diagonals (rlfd_cli.sim.pushes).
N_DIAGONALS = 4
#: Relative tolerance of "the same value" (values pass through JSON attributes).
RTOL = 1e-9


@dataclass(frozen=True)
class Settings:
    """The safety settings of a run, or those a check tested (SI units)."""

    max_speed: float
    force_trip: float
    stiffness_rise_limit: float | None
    floor_factor: float | None
    tank: TankSettings
    k_max: float
    handle_radius: float
    reference: str = DEFAULT_REFERENCE
    worst_case: bool = False  # a run: pushes f_max diagonals; a check: ran them

    @property
    def tuning(self) -> Tuning:
        return Tuning(self.stiffness_rise_limit, self.floor_factor)

    def as_attrs(self) -> dict[str, Any]:
        return {"max_speed_m_per_s": self.max_speed, "force_trip_n": self.force_trip,
                "stiffness_rise_limit_n_per_m_s": self.stiffness_rise_limit,
                "floor_factor": self.floor_factor, "tank": self.tank.as_attrs(),
                "k_max_n_per_m": self.k_max, "handle_radius_m": self.handle_radius,
                "reference": self.reference, "worst_case": self.worst_case}


@dataclass(frozen=True)
class Request:
    """What the command was given; None: not given (the check's value, else the default)."""

    max_speed: float | None = None
    force_trip: float | None = None
    stiffness_rise_limit: float | None = None
    floor_factor: float | None = None
    tank: TankSettings | None = None
    reference: str = DEFAULT_REFERENCE
    worst_case: bool = False
    unchecked: bool = False


@dataclass(frozen=True)
class Decision:
    """What the gate allowed: the settings to run with and why."""

    settings: Settings
    check: str | None  # the passing check that allows the run; None: --unchecked
    reason: str  # e.g. "check_2 passed" or why the run is unchecked
    #: What the passing check let through: its --max-collision-probability and collisions
    #: (0, 0: it passed with none).
    allowed: tuple[float, int] = (0.0, 0)

    def attrs(self) -> dict[str, Any]:
        """Stored with each run (and in the audit entry of the change)."""
        return {"gate": "checked" if self.check else "unchecked", "gate_check": self.check
                or "", "gate_reason": self.reason}


def tested_settings(attrs: dict[str, Any]) -> Settings:
    """The settings a stored check tested, from its attributes (its ``limits`` and summary;
    checks made before the gate keep their limits in ``summary.settings.limits``)."""
    stored = attrs.get("summary")
    summary: dict[str, Any] = stored if isinstance(stored, dict) else {}
    found = attrs.get("limits")
    limits: dict[str, Any] = found if isinstance(found, dict) else (
        (summary.get("settings") or {}).get("limits") or {})
    tuning = Tuning.from_attrs(attrs.get("tuning"))
    tank: dict[str, Any] = attrs.get("tank") or {}
    by_kind: dict[str, Any] = summary.get("by_kind") or {}
    diagonals = int((by_kind.get("diagonal") or {}).get("runs", 0))
    rise = limits.get("stiffness_rise_limit") or tuning.stiffness_rise_limit or None
    return Settings(
        max_speed=float(limits.get("max_speed", MAX_SPEED_DEFAULT)),
        force_trip=float(limits.get("force_trip", float("nan"))),
        stiffness_rise_limit=float(rise) if rise else None,
        floor_factor=tuning.floor_factor,
        tank=TankSettings(bool(tank.get("enabled")), float(tank.get("t_max_j", 0.5)),
                          float(tank.get("t_min_j", 1e-3))),
        k_max=float(limits.get("k_max", float("nan"))),
        handle_radius=float(summary.get("handle_radius_m", float("nan"))),
        reference=checked_reference(attrs),
        worst_case=diagonals >= N_DIAGONALS)


def latest_check(reader: Any, digest: str, fit_id: Any, task: Task,
                 reference: str = DEFAULT_REFERENCE) -> tuple[str, dict[str, Any]] | None:
    """(name, attrs) of the latest check of this model (fit id and schedule digest) on this
    layout with this reference, passed or not; None when there is none. A check stored
    without its task was made on the session's /task; one without a reference ran the
    clock."""
    return next(checks_of(reader, digest, fit_id, task, reference), None)


def model_checks(reader: Any, digest: str, fit_id: Any, reference: str | None,
                 ) -> Iterator[tuple[str, dict[str, Any], Task | None]]:
    """(name, attrs, layout) of every check of this model (fit id and schedule digest) with
    this reference (None: any), the latest first; ``layout`` is the task it was made on
    (its stored text, else the session's /task)."""
    session_task = reader.task()
    for name in reversed(reader.check_names()):
        attrs = reader.check_attrs(name)
        if attrs.get("fit_id") != fit_id or attrs.get("schedule_sha256") != digest:
            continue
        if reference is not None and checked_reference(attrs) != reference:
            continue
        text = attrs.get("task_yaml")
        yield name, attrs, (task_from_text(text, f"{reader.path}:/checks/{name}") if text
                            else session_task)


def checks_of(reader: Any, digest: str, fit_id: Any, task: Task,
              reference: str = DEFAULT_REFERENCE) -> Iterator[tuple[str, dict[str, Any]]]:
    """(name, attrs) of every check of this model on this layout with this reference, the
    latest first (see :func:`latest_check`)."""
    for name, attrs, checked in model_checks(reader, digest, fit_id, reference):
        if checked == task:
            from rlfd_cli.files.validity import check_problems

            problems = check_problems(reader, name)
            if problems:  # e.g. "passed" set true over its own datasets: never trusted
                raise IntegrityError(problems[0].removeprefix(f"{reader.path}: ") +
                                     "; run rlfd inspect --verify", path=reader.path)
            yield name, attrs


def _namesake_check(reader: Any, digest: str, fit_id: Any, task: Task,
                    reference: str) -> str | None:
    """The latest check of this model and reference on a layout with ``task``'s id but other
    content (None: none): a check counts only on the very layout it was made on."""
    for name, _, checked in model_checks(reader, digest, fit_id, reference):
        if checked is not None and checked.task_id == task.task_id and checked != task:
            return name
    return None


def failure_not_undone(reader: Any, digest: str, fit_id: Any, task: Task, run: Settings,
                       reference: str) -> tuple[str, dict[str, Any]] | None:
    """A failed check of this model, layout and reference whose settings were at least as
    strict as ``run``'s: runs with them collided, so no later pass of settings as loose
    (fewer runs, another seed, a looser --max-collision-probability) clears them."""
    settled = replace(run, worst_case=False)  # which pushes: the check's, not a setting
    for name, attrs in checks_of(reader, digest, fit_id, task, reference):
        if attrs.get("passed"):
            continue
        if _looser(replace(tested_settings(attrs), worst_case=False), settled) is None:
            return name, attrs
    return None


def _looser(run: Settings, tested: Settings) -> tuple[str, str, str] | None:
    """The first setting in which ``run`` is looser than ``tested``: (option, run, tested)."""
    def more(a: float, b: float) -> bool:
        return not a <= b * (1 + RTOL)  # NaN (unknown) counts as looser

    if more(run.max_speed, tested.max_speed):
        return "--max-speed", f"{run.max_speed:g} m/s", f"{tested.max_speed:g} m/s"
    if more(run.force_trip, tested.force_trip):
        return "--force-trip", f"{run.force_trip:g} N", f"{tested.force_trip:g} N"
    if tested.stiffness_rise_limit is not None and (
            run.stiffness_rise_limit is None
            or more(run.stiffness_rise_limit, tested.stiffness_rise_limit)):
        shown = "off" if run.stiffness_rise_limit is None else \
            f"{run.stiffness_rise_limit:g} N/m/s"
        return ("--stiffness-rise-limit", shown,
                f"{tested.stiffness_rise_limit:g} N/m/s")
    if tested.floor_factor is not None and (
            run.floor_factor is None or run.floor_factor < tested.floor_factor * (1 - RTOL)):
        shown = "none" if run.floor_factor is None else f"{run.floor_factor:g}"
        return "--floor-factor (stiffness floor)", shown, f"{tested.floor_factor:g}"
    if run.tank.enabled != tested.tank.enabled or (
            run.tank.enabled and abs(run.tank.t_max - tested.tank.t_max)
            > RTOL * tested.tank.t_max):
        def tank(t: TankSettings) -> str:
            return f"on, {t.t_max:g} J" if t.enabled else "off"
        return "--tank / --tank-max (energy tank)", tank(run.tank), tank(tested.tank)
    if more(run.k_max, tested.k_max):
        return "k_max (the profile's stiffness cap)", f"{run.k_max:g} N/m", \
            f"{tested.k_max:g} N/m"
    if more(run.handle_radius, tested.handle_radius):
        return ("handle radius (the task's)", f"{run.handle_radius:g} m",
                f"{tested.handle_radius:g} m")
    if run.reference != tested.reference:
        return "--reference", run.reference, tested.reference
    if run.worst_case and not tested.worst_case:
        return ("--worst-case", "the four f_max diagonal pushes",
                "fewer than the four diagonals (runs 0-3): check with --runs 4 or more")
    return None


def session_limits(reader: Any, model: Any) -> Any:
    """The patient's /profile, the one source of a run's limits, after checking that the
    current model's copy agrees with it (IntegrityError, exit 4, naming both places)."""
    from rlfd_cli.files.validity import limits_problem

    profile = reader.profile()[0]
    problem = limits_problem(reader.path, model.profile, profile)
    if problem:
        raise IntegrityError(problem.removeprefix(f"{reader.path}: ")
                             + "; run rlfd inspect --verify", path=reader.path)
    return profile


def decide(reader: Any, digest: str, fit_id: Any, task: Task, *, k_max: float,
           f_max: float, request: Request, command: str, session: Path) -> Decision:
    """Whether ``command`` may run the model (fit ``fit_id``, schedule ``digest``) on
    ``task`` with ``request``: the settings to run with, or CheckFailedError (exit 8)
    naming the setting and the check. ``--unchecked`` (request.unchecked) runs anyway.
    ``k_max`` and ``f_max`` are the patient's (:func:`session_limits`); a check that tested
    another k_max than the patient's is a disagreement between copies (exit 4)."""
    found = latest_check(reader, digest, fit_id, task, request.reference)
    if found is not None:
        checked_k = tested_settings(found[1]).k_max
        if checked_k == checked_k and checked_k != k_max:  # NaN: a check without limits
            raise IntegrityError(
                f"/checks/{found[0]} tested k_max {checked_k:g} N/m but /profile k_max is "
                f"{k_max:g} N/m (the patient's limits); run rlfd inspect --verify",
                path=reader.path)
    where = ("" if task == reader.task() else f" on layout {task.task_id}") + \
        f" with --reference {request.reference}"
    hint = (f"run rlfd check {shell_word(session)}"
            + ("" if task == reader.task() else " --task TASK.yaml")
            + f" --reference {request.reference} first")
    unchecked_hint = ", or give --unchecked to run anyway (recorded)"
    defaults = Settings(
        max_speed=request.max_speed if request.max_speed is not None else MAX_SPEED_DEFAULT,
        force_trip=(request.force_trip if request.force_trip is not None
                    else FORCE_TRIP_FACTOR * f_max),
        stiffness_rise_limit=request.stiffness_rise_limit, floor_factor=request.floor_factor,
        tank=request.tank or TankSettings(), k_max=k_max, handle_radius=task.handle_radius,
        reference=request.reference, worst_case=request.worst_case)
    refusal: str
    if found is None:
        refusal = f"model {fit_id} has no check{where}: {hint}"
        namesake = _namesake_check(reader, digest, fit_id, task, request.reference)
        if namesake:
            refusal = (f"model {fit_id} has no check{where}: {namesake} was made on a "
                       f"layout also named {task.task_id!r} whose file differs from this one "
                       f"(walls, gaps or handle); {hint}")
    elif not found[1].get("passed"):
        summary = found[1].get("summary") or {}
        refusal = (f"the latest check of model {fit_id}{where}, {found[0]}, failed "
                   f"({summary.get('collisions', '?')} of {summary.get('runs', '?')} runs "
                   f"collided): run rlfd check {shell_word(session)} --tune, or record more "
                   "demonstrations and fit again")
    else:
        name, attrs = found
        tested = tested_settings(attrs)
        run = replace(
            defaults,
            max_speed=request.max_speed if request.max_speed is not None
            else tested.max_speed,
            force_trip=request.force_trip if request.force_trip is not None
            else tested.force_trip,
            stiffness_rise_limit=request.stiffness_rise_limit
            if request.stiffness_rise_limit is not None else tested.stiffness_rise_limit,
            floor_factor=request.floor_factor if request.floor_factor is not None
            else tested.floor_factor,
            tank=request.tank if request.tank is not None else tested.tank)
        looser = _looser(run, tested)
        failed = None if looser is not None else failure_not_undone(
            reader, digest, fit_id, task, run, request.reference)
        summary = attrs.get("summary") or {}
        allowed = float(summary.get("max_collision_probability") or 0.0)
        if looser is None and failed is None:
            collided = int(summary.get("collisions") or 0)
            return Decision(run, name, f"{name} passed with settings at least as strict" + (
                f" (allowing a collision probability up to {allowed:g}: {collided} of "
                f"{summary.get('runs', '?')} runs collided)" if allowed > 0 else ""),
                (allowed, collided))
        if failed is not None:
            lost = failed[1].get("summary") or {}
            refusal = (f"{failed[0]} failed with settings at least as strict as these "
                       f"({lost.get('collisions', '?')} of {lost.get('runs', '?')} runs "
                       f"collided), and a later pass ({name}, {summary.get('runs', '?')} "
                       "runs) does not undo a failure: run rlfd check "
                       f"{shell_word(session)} --tune for stricter settings, or record more "
                       "demonstrations and fit again")
        else:
            assert looser is not None
            option, value, checked = looser
            refusal = (f"{option} {value} is looser than {name} tested ({checked}); check "
                       f"these settings first (rlfd check {shell_word(session)} with them)")
    if not request.unchecked:
        raise CheckFailedError(f"refusing to {command}: {refusal}{unchecked_hint}",
                               path=session)
    return Decision(defaults, None, refusal)
