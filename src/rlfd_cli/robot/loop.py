"""The one control loop: every run rlfd drives (record, assist, practise, check, replay, and
the UDP link to a real robot) goes through :func:`drive`.

A tick: read the robot (position m, force N), step the controller (Algorithm I; none when
recording: the robot is transparent), check, command, advance. The stop rule is one: the
**stop tick** of a run is the first tick whose check fails (force above the trip or NaN,
command outside the workspace) or at which the back end raises
:class:`~rlfd_cli.robot.interface.ProtectiveStopError`. Nothing is commanded at the stop tick; a
run's log holds the ticks before it, and the reading of the stop tick itself is kept as the
last measurement (:class:`BatchPaths`). With B runs side by side ((B,) arrays), a stopped run's
robot holds its last command while the others go on; when every run has stopped the robot is
stopped and the loop ends.

Everything derived from the logs (deviation in the tangent-normal frame, safety events,
outcomes) is computed afterwards, vectorised, so the 1 kHz tick stays lean.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rlfd_cli.control.energy import TankSettings
from rlfd_cli.control.safety import STOP_NONE
from rlfd_cli.control.tnvic import ControlTable, stop_reason
from rlfd_cli.robot.interface import Controller, ProtectiveStopError, RobotBackend

#: Channels the loop logs itself (the rest are controller attributes): measured position x
#: (m), measured force f (N), command c (m) sent this tick.
MEASURED = ("x1", "x2", "f1", "f2", "c1", "c2")


@dataclass
class TrialLog:
    """A recorded trial: t (n,) s, position (n, 2) m, measured force (n, 2) N."""

    t: NDArray[np.float64]
    position: NDArray[np.float64]
    force: NDArray[np.float64]
    stop_reason: str = STOP_NONE
    stop_detail: str = ""


@dataclass
class AssistLog:
    """A closed-loop run up to its end or protective stop: t (n,) s; position, command,
    force (n, 2) in m, m, N (world frame); e (n, 2) m the world-frame deviation state."""

    t: NDArray[np.float64]
    position: NDArray[np.float64]
    command: NDArray[np.float64]
    force: NDArray[np.float64]
    e: NDArray[np.float64]
    stop_reason: str = STOP_NONE
    stop_time: float | None = None
    stop_force: tuple[float, float] | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    stop_detail: str = ""


@dataclass
class LoopResult:
    """What :func:`drive` logged: ``logs[name]`` (n_rows,) or (n_rows, B) per channel, row i
    the values of tick i (a stopped run's command column holds its last command);
    ``n_rows`` the ticks read; per run: ``stop_tick`` (B,) (n_ticks when it did not stop),
    ``reasons``, ``stop_force`` (N, the reading at the stop tick) and ``details``."""

    logs: dict[str, NDArray[np.float64]]
    n_rows: int
    stop_tick: NDArray[np.intp]
    reasons: list[str]
    stop_force: list[tuple[float, float] | None]
    details: list[str]


def drive(robot: RobotBackend, controller: Controller | None, n_ticks: int,
          channels: tuple[str, ...], batch: int | None = None) -> LoopResult:
    """Run ``n_ticks`` ticks of ``robot`` under ``controller`` (None: transparent, the
    people move the handle) for one run (floats, ``batch=None``) or B runs ((B,) arrays),
    logging ``channels`` (:data:`MEASURED` names or controller attributes) per tick."""
    width = 1 if batch is None else batch
    logs: dict[str, NDArray[np.float64]] = {}
    own: list[tuple[int, NDArray[np.float64]]] = []
    state: list[tuple[str, NDArray[np.float64]]] = []
    stop_tick = np.full(width, n_ticks)
    reasons = [STOP_NONE] * width
    stop_force: list[tuple[float, float] | None] = [None] * width
    details = [""] * width
    active: Any = np.ones(width, dtype=bool)
    all_active = True
    held1: Any = 0.0
    held2: Any = 0.0
    n_rows = n_ticks
    if controller is None:
        robot.release()
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        for i in range(n_ticks):
            try:
                x1, x2, f1, f2 = robot.read()
                if controller is None:
                    d1, d2, ok = x1, x2, True
                else:
                    if i == 0:  # the run starts where the handle is (TNVIC.start_at)
                        controller.start_at(x1, x2)
                        held1, held2 = x1 + 0.0, x2 + 0.0
                    d1, d2, force_ok, command_ok = controller.step(x1, x2, f1, f2)
                    ok = force_ok & command_ok
                if batch is None:
                    if not ok:
                        reasons[0] = stop_reason(f1, f2, bool(force_ok))
                        stop_force[0] = (float(f1), float(f2))
                        stop_tick[0] = i
                        all_active = False
                elif not (all_active and np.count_nonzero(ok) == width):  # one count, the
                    # common tick's only test; else which runs failed
                    failed = active & ~ok
                    if failed.any():
                        for b in np.flatnonzero(failed):
                            reasons[b] = stop_reason(f1[b], f2[b], bool(force_ok[b]))
                            stop_force[b] = (float(f1[b]), float(f2[b]))
                        stop_tick[failed] = i
                        active = active & ~failed
                        all_active = False
                if batch is not None:
                    if not all_active:  # a stopped run's robot holds its last command
                        d1 = np.where(active, d1, held1)
                        d2 = np.where(active, d2, held2)
                    held1, held2 = d1, d2
            except ProtectiveStopError as stop:  # the back end ended the run (every run)
                robot.stop()
                n_rows = i
                for b in np.flatnonzero(active):
                    reasons[b], details[b], stop_tick[b] = stop.reason, stop.detail, i
                break
            if i == 0:  # logs shaped by the first reading: (n,) for floats, (n, B) for arrays
                logs.update((name, np.empty((n_ticks, *np.shape(x1)))) for name in channels)
                own = [(MEASURED.index(name), logs[name]) for name in channels
                       if name in MEASURED]
                state = [(name, logs[name]) for name in channels if name not in MEASURED]
            row = (x1, x2, f1, f2, d1, d2)
            for k, log in own:
                log[i] = row[k]
            for name, log in state:
                log[i] = getattr(controller, name)
            if not all_active and (batch is None or not active.any()):
                robot.stop()
                n_rows = i + 1
                break
            try:
                if controller is not None:
                    robot.command(d1, d2)
                robot.tick()
            except ProtectiveStopError as stop:
                robot.stop()
                n_rows = i + 1
                for b in np.flatnonzero(active):
                    reasons[b], details[b], stop_tick[b] = stop.reason, stop.detail, i + 1
                break
    if not logs:  # stopped before the first reading
        logs = {name: np.empty((0,) if batch is None else (0, batch)) for name in channels}
    return LoopResult(logs, n_rows, stop_tick, reasons, stop_force, details)


def _times(n: int, dt: float) -> NDArray[np.float64]:
    return np.asarray(np.arange(n) * dt, dtype=np.float64)


def _columns(*channels: Any) -> NDArray[np.float64]:
    return np.asarray(np.stack([np.asarray(c, dtype=float) for c in channels], axis=-1),
                      dtype=np.float64)


def record_transparent(robot: RobotBackend, n_ticks: int) -> TrialLog:
    """Log the handle while people move it with the robot transparent (no position loop).
    Works for one run (floats) or B runs (arrays): logs are (n, 2) or (n, B, 2). A back end's
    protective stop ends the trial there (the ticks before it are kept)."""
    out = drive(robot, None, n_ticks, ("x1", "x2", "f1", "f2"))
    n = int(out.stop_tick[0])
    logs = {k: v[:n] for k, v in out.logs.items()}
    return TrialLog(_times(n, robot.dt), _columns(logs["x1"], logs["x2"]),
                    _columns(logs["f1"], logs["f2"]), out.reasons[0], out.details[0])


def _assist_logs(out: LoopResult, dt: float, state: tuple[str, ...],
                 batch: int | None) -> list[AssistLog]:
    logs = []
    for b in range(1 if batch is None else batch):
        n = int(out.stop_tick[b])
        cols = {k: (v[:n] if batch is None else v[:n, b]) for k, v in out.logs.items()}
        reason = out.reasons[b]
        logs.append(AssistLog(
            _times(n, dt), _columns(cols["x1"], cols["x2"]),
            _columns(cols["c1"], cols["c2"]), _columns(cols["f1"], cols["f2"]),
            _columns(cols["e1"], cols["e2"]), reason,
            None if reason == STOP_NONE else n * dt, out.stop_force[b],
            {name: cols[name].copy() for name in state}, out.details[b]))
    return logs


def _assist_channels(state: tuple[str, ...]) -> tuple[str, ...]:
    return (*MEASURED, "e1", "e2", *(s for s in state if s not in ("e1", "e2")))


def run_assisted(robot: RobotBackend, controller: Controller, n_ticks: int,
                 state: tuple[str, ...] = ()) -> AssistLog:
    """Algorithm I on one run (floats) up to its stop tick. Controller attributes named in
    ``state`` (e.g. the tank's k_t, k_n, tank) are logged per tick into ``extra``.

    The run starts where the handle is: the controller's deviation state starts at the
    handle's offset from mu(0) (``TNVIC.start_at``), so the first command is the measured
    handle position (plus one tick of the patient's push) and nothing jumps when the robot
    takes over."""
    out = drive(robot, controller, n_ticks, _assist_channels(state))
    return _assist_logs(out, robot.dt, state, None)[0]


def run_assisted_batch(robot: RobotBackend, controller: Controller, n_ticks: int,
                       batch: int, state: tuple[str, ...] = ()) -> list[AssistLog]:
    """Algorithm I on B runs side by side; each run's log ends at its own stop tick.
    ``state``: controller attributes logged per tick into each run's ``extra``."""
    out = drive(robot, controller, n_ticks, _assist_channels(state), batch)
    return _assist_logs(out, robot.dt, state, batch)


@dataclass
class BatchPaths:
    """B closed-loop runs side by side, lean: x1, x2 (n, B) m the measured handle position
    (held at the last logged value after a run's protective stop); ``state`` the controller
    attributes asked for, each (n, B) (e.g. e1, e2 m; k_t, k_n N/m; tank J); stop_tick (B,)
    the number of ticks each run logged (its stop tick plus the reading at it); reasons the
    stop reason per run."""

    x1: NDArray[np.float64]
    x2: NDArray[np.float64]
    state: dict[str, NDArray[np.float64]]
    stop_tick: NDArray[np.intp]
    reasons: list[str]


def run_paths_batch(robot: RobotBackend, controller: Controller, n_ticks: int, batch: int,
                    state: tuple[str, ...] = ("e1", "e2")) -> BatchPaths:
    """Algorithm I on B runs side by side, logging only positions and ``state`` (the Monte
    Carlo check): the same loop as :func:`run_assisted_batch`. The position read at a run's
    stop tick is logged too (it is a measurement); after it the log holds."""
    return _paths(drive(robot, controller, n_ticks, ("x1", "x2", *state), batch), n_ticks,
                  state)


def run_paths_alone(runs: Sequence[tuple[RobotBackend, Controller]], n_ticks: int,
                    state: tuple[str, ...] = ("e1", "e2")) -> BatchPaths:
    """:func:`run_paths_batch` for runs given one by one, each a (robot, controller) on
    floats, driven one after the other: the same :class:`BatchPaths`, bit for bit, when
    the runs are the same (tickmath's float and array paths agree)."""
    names = ("x1", "x2", *state)
    outs = [drive(robot, controller, n_ticks, names) for robot, controller in runs]
    logs = {name: np.stack([out.logs[name] for out in outs], axis=1) for name in names}
    stacked = LoopResult(logs, max(out.n_rows for out in outs),
                         np.concatenate([out.stop_tick for out in outs]),
                         [out.reasons[0] for out in outs],
                         [out.stop_force[0] for out in outs], [out.details[0] for out in outs])
    return _paths(stacked, n_ticks, state)


def _paths(out: LoopResult, n_ticks: int, state: tuple[str, ...]) -> BatchPaths:
    """The lean logs of B runs: each run's log held at its last value after its stop."""
    stopped = np.array([r != STOP_NONE for r in out.reasons])
    logged = np.minimum(np.where(stopped, out.stop_tick + 1, n_ticks), max(out.n_rows, 1))
    x1s, x2s = out.logs["x1"], out.logs["x2"]
    logs = {name: out.logs[name] for name in state}
    last = (logged - 1)[None, :]
    if (last < n_ticks - 1).any():  # some run logged fewer ticks: hold its last values
        after = np.arange(n_ticks)[:, None] > last
        for array in (x1s, x2s, *logs.values()):
            array[:] = np.where(after, np.take_along_axis(array, last, axis=0), array)
    return BatchPaths(x1s, x2s, logs, logged, out.reasons)


def logged_state(table: ControlTable, tank: TankSettings | None) -> tuple[str, ...]:
    """Controller attributes an assisted run logs per tick: with the energy tank the applied
    stiffness (k_t, k_n, k_tn N/m, in the frame of the tick's index) and the tank level (J);
    on the progress reference the table index each tick read (``j``)."""
    state: tuple[str, ...] = ("k_t", "k_n", "k_tn", "tank") if tank is not None and \
        tank.enabled else ()
    return state + (("j",) if table.phase is not None else ())
