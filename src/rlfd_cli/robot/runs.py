"""Runs over the robot link: the same control loop, controller and safety layer as in
simulation (:mod:`rlfd_cli.robot.loop`), with a :class:`~rlfd_cli.robot.udp.UdpRobot` as the
back end. After a run that the link or the robot ended (a protective stop of the watchdog),
no further run is started: whoever is at the robot looks first.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from rlfd_cli.control.energy import TankSettings, make_controller
from rlfd_cli.control.safety import SafetyLimits
from rlfd_cli.control.tnvic import ControlTable
from rlfd_cli.robot.loop import (
    AssistLog,
    TrialLog,
    logged_state,
    record_transparent,
    run_assisted,
)
from rlfd_cli.robot.protocol import parse_address
from rlfd_cli.robot.timing import steady
from rlfd_cli.robot.udp import LINK_STOPS, LinkError, UdpRobot


@dataclass
class LinkedRuns:
    """Logs of the runs done over the link, each with its ``link_json`` in ``links``;
    ``refused``: why the next run could not start (the robot did not answer), or ""."""

    logs: list[Any] = field(default_factory=list)
    links: list[dict[str, Any]] = field(default_factory=list)
    refused: str = ""


def open_robot(address: str, **kwargs: Any) -> UdpRobot:
    """The robot at ``udp://HOST:PORT``; ValueError names what is wrong with the address."""
    host, port = parse_address(address)
    return UdpRobot(host, port, **kwargs)


def _runs_over_link(address: str, indices: list[int], n_ticks: int,
                    robot_options: dict[str, Any], one_run: Callable[[UdpRobot], Any],
                    ends_session: Callable[[Any], bool]) -> LinkedRuns:
    """Runs ``indices`` one after the other, each on a fresh connection to ``address``:
    ``one_run(robot)`` does one run and returns its log; no run starts after one for which
    ``ends_session(log)`` holds, or after the robot did not answer (``refused``)."""
    out = LinkedRuns()
    for index in indices:
        robot = open_robot(address, **robot_options)
        try:
            robot.start(index, n_ticks)
            with steady():
                log = one_run(robot)
        except LinkError as exc:
            out.refused = str(exc)
            break
        finally:
            robot.close()
        out.logs.append(log)
        out.links.append(robot.link_stats())
        if ends_session(log):
            break
    return out


def assisted_over_link(address: str, table: ControlTable, limits: SafetyLimits,
                       tank: TankSettings | None, indices: list[int],
                       n_ticks: int) -> LinkedRuns:
    """Assisted runs ``indices`` on the robot at ``address``; a stop of the link or the robot
    (:data:`~rlfd_cli.robot.udp.LINK_STOPS`) ends the session."""
    state = logged_state(table, tank)  # the tank's stiffness and level, the phase index

    def one_run(robot: UdpRobot) -> AssistLog:
        return run_assisted(robot, make_controller(table, limits, tank), n_ticks, state)

    return _runs_over_link(address, indices, n_ticks, {"workspace": limits.workspace},
                           one_run, lambda log: log.stop_reason in LINK_STOPS)


def recorded_over_link(address: str, indices: list[int], n_ticks: int,
                       workspace: Any, force_trip: float) -> LinkedRuns:
    """Transparent trials ``indices`` of ``n_ticks`` ticks (the robot follows the people;
    the watchdog checks the link, the robot's bits, the workspace and the force trip); any
    stop ends the session."""

    def one_run(robot: UdpRobot) -> TrialLog:
        return record_transparent(robot, n_ticks)

    return _runs_over_link(address, indices, n_ticks,
                           {"workspace": workspace, "force_trip": force_trip},
                           one_run, lambda log: log.stop_reason != "none")
