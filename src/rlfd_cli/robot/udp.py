"""rlfd's side of the robot link: a :class:`~rlfd_cli.robot.interface.RobotBackend` over UDP
with the watchdog (docs/robot-link.md).

The robot is the clock. ``read`` waits for the next valid state datagram (newer than the last
one; duplicates, reordered, corrupt, short and foreign datagrams are ignored and counted);
``tick`` sends one command datagram (the set-point, or zero force when transparent) that
echoes the state it answers and is also the heartbeat. The watchdog raises
:class:`~rlfd_cli.robot.interface.ProtectiveStopError` when no valid state has come within
``timeout`` of rlfd's own waiting (what is already queued in the socket is read first, and
time this process was stalled does not count, so a stall of rlfd itself is never taken for a
link loss), on the robot's e-stop, fault or command-timeout bit, on a
measured position outside the workspace, and (when ``force_trip`` is given: recording, where
no controller checks it) on a measured force above the trip. ``stop`` commands zero force.
"""

from __future__ import annotations

import contextlib
import math
import select
import socket
import time
from typing import Any

import numpy as np

from rlfd_cli.robot import protocol as p
from rlfd_cli.robot.interface import ProtectiveStopError

#: No valid state datagram for this long (s) is a link loss. Measured on this 2-core machine
#: (benchmarks/bench_link.py): loop stalls up to ~30 ms under load, so 50 ms; a real-time
#: kernel would allow ~20 ms.
LINK_TIMEOUT_S = 0.05
#: How long (s) rlfd waits for the robot to answer MODE_START before giving up.
CONNECT_TIMEOUT_S = 2.0
#: A tick whose period exceeded this (s) is a late tick.
LATE_S = 0.002

STOP_LINK_LOST = "link_lost"
STOP_ROBOT_ESTOP = "robot_estop"
STOP_ROBOT_FAULT = "robot_fault"
STOP_ROBOT_WATCHDOG = "robot_watchdog"
STOP_POSITION_OUTSIDE = "position_outside_workspace"
STOP_LINK_FORCE_TRIP = "force_trip"
#: Every stop reason the link can give (stored runs' stop_reason may hold them).
LINK_STOPS = (STOP_LINK_LOST, STOP_ROBOT_ESTOP, STOP_ROBOT_FAULT, STOP_ROBOT_WATCHDOG,
              STOP_POSITION_OUTSIDE)

_LOOPBACK = {"127.0.0.1", "localhost", "::1"}


class LinkError(Exception):
    """The robot could not be reached (no answer to MODE_START)."""


class UdpRobot:
    """The robot at ``udp://host:port`` (one run per :meth:`start`). ``workspace`` the box
    ((lo1, hi1), (lo2, hi2)) m the measured handle must stay in; ``force_trip`` N or None."""

    def __init__(self, host: str, port: int, *, dt: float = 1e-3,
                 timeout: float = LINK_TIMEOUT_S,
                 workspace: tuple[tuple[float, float], tuple[float, float]] | None = None,
                 force_trip: float | None = None, bind_host: str | None = None) -> None:
        self.dt = dt
        self.timeout = timeout
        self.workspace = workspace
        self.force_trip = force_trip
        self.url = f"udp://{host}:{port}"
        self.address = (socket.gethostbyname(host), port)
        local = bind_host or ("127.0.0.1" if host in _LOOPBACK or
                              self.address[0].startswith("127.") else "0.0.0.0")
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind((local, 0))
        self.sock.setblocking(False)
        self._reset()

    def _reset(self) -> None:
        self.mode = p.MODE_TRANSPARENT
        self.set1 = self.set2 = 0.0
        self.seq = 0  # our command counter (the heartbeat)
        self.last: p.State | None = None
        self._first: p.State | None = None
        self._held: p.State | None = None  # a state newer than the tick it is read for
        self._tick = 0  # the robot tick the next read is for
        self._silent = 0.0  # s rlfd has waited in select since the last valid state
        self._last_read = math.nan
        self.stopped = False
        self.counts = {"dropped": 0, "duplicated": 0, "reordered": 0, "corrupt": 0,
                       "foreign": 0}
        self._periods: list[float] = []

    # -- the link --------------------------------------------------------------------------
    def _send(self, mode: int, x1: float = 0.0, x2: float = 0.0, arg1: int = 0,
              arg2: int = 0) -> None:
        self.seq += 1
        echo = self.last.seq if self.last is not None else 0
        data = p.pack_command(p.Command(mode, self.seq, echo, x1, x2, arg1, arg2))
        with contextlib.suppress(OSError):  # nobody listening: the watchdog ends the run
            self.sock.sendto(data, self.address)

    def _receive(self, budget: float) -> p.State | None:
        """The next valid state newer than the last, or None once the robot has been silent
        for ``budget`` s of rlfd's own waiting. What is already queued is always read first,
        and only time rlfd spent waiting in select counts as silence: when this process (or
        the machine) is stalled, the stall is not the robot's silence."""
        while True:
            try:
                data, addr = self.sock.recvfrom(512)
            except (BlockingIOError, InterruptedError):
                want = budget - self._silent
                if want <= 0:
                    return None
                began = time.perf_counter()
                select.select([self.sock], [], [], want)
                self._silent += min(time.perf_counter() - began, want)
                continue
            except ConnectionRefusedError:  # ICMP port unreachable from an earlier send
                continue
            if addr[:2] != self.address:
                self.counts["foreign"] += 1
                continue
            state = p.unpack_state(data)
            if state is None:
                self.counts["corrupt"] += 1
                continue
            if self.last is not None:
                if state.seq == self.last.seq:
                    self.counts["duplicated"] += 1
                    continue
                if state.seq < self.last.seq:
                    self.counts["reordered"] += 1
                    continue
                missing = state.seq - self.last.seq - 1
                if missing * self.dt > self.timeout:
                    # more robot ticks than the link may go silent for: the ticks between
                    # would be run at once (a zero-order hold each), a burst of commands
                    # moving the set-point that far in no real time
                    raise ProtectiveStopError(STOP_LINK_LOST, (
                        f"link lost: the robot's seq jumped from {self.last.seq} to "
                        f"{state.seq} ({missing} ticks missing, more than the "
                        f"{self.timeout * 1000:.0f} ms link timeout)"))
                self.counts["dropped"] += missing
            self._silent = 0.0
            return state

    def start(self, run_index: int = 0, n_ticks: int = 0) -> None:
        """Begin a run: send MODE_START until the robot's first state (seq 0) comes back.
        Raises :class:`LinkError` when the robot does not answer within
        :data:`CONNECT_TIMEOUT_S`."""
        self._reset()
        give_up = time.perf_counter() + CONNECT_TIMEOUT_S
        while time.perf_counter() < give_up:
            self._send(p.MODE_START, arg1=run_index, arg2=n_ticks)
            self._silent = 0.0
            state = self._receive(0.05)
            if state is not None and state.seq == 0:
                self._first = self.last = state
                return
            self.last = None
        raise LinkError(f"no robot answered at {self.url} within {CONNECT_TIMEOUT_S:g} s")

    def close(self) -> None:
        """End the run (MODE_END, sent a few times: datagrams may be lost) and close."""
        for _ in range(3):
            self._send(p.MODE_END)
        self.sock.close()

    # -- RobotBackend ----------------------------------------------------------------------
    def read(self) -> tuple[float, float, float, float]:
        """The reading of the next robot tick. rlfd's tick follows the robot's seq: a tick
        whose state never came (lost, or overtaken) gets the next state's reading (a
        zero-order hold), so the schedule runs on the robot's clock."""
        if self._first is not None:
            self._first = None
        elif self._held is None:
            state = self._receive(self.timeout)
            if state is None:
                raise ProtectiveStopError(STOP_LINK_LOST, (
                    f"link lost: no valid datagram from {self.url} for "
                    f"{self.timeout * 1000:.0f} ms"))
            self.last = self._held = state
        state = self.last
        assert state is not None
        if self._held is not None and self._held.seq <= self._tick:
            self._held = None
        self._tick += 1
        now = time.perf_counter()
        self._periods.append(now - self._last_read)
        self._last_read = now
        self._watch(state)
        return state.x1, state.x2, state.f1, state.f2

    def _watch(self, s: p.State) -> None:
        if s.status & p.STATUS_ESTOP:
            raise ProtectiveStopError(STOP_ROBOT_ESTOP, "the robot's e-stop is pressed")
        if s.status & p.STATUS_FAULT or not s.status & p.STATUS_ENABLED:
            raise ProtectiveStopError(STOP_ROBOT_FAULT, "the robot reports a fault")
        if s.status & p.STATUS_COMMAND_TIMEOUT:
            raise ProtectiveStopError(STOP_ROBOT_WATCHDOG, (
                "the robot's watchdog zeroed its output (rlfd's commands came too late)"))
        if self.workspace is not None:
            (lo1, hi1), (lo2, hi2) = self.workspace
            if not (lo1 <= s.x1 <= hi1 and lo2 <= s.x2 <= hi2):
                raise ProtectiveStopError(STOP_POSITION_OUTSIDE, (
                    f"measured position ({s.x1:.4f}, {s.x2:.4f}) m is outside the workspace"))
        if self.force_trip is not None and not (
                s.f1 * s.f1 + s.f2 * s.f2 <= self.force_trip ** 2):
            raise ProtectiveStopError(STOP_LINK_FORCE_TRIP, (
                f"measured force above the trip of {self.force_trip:g} N"))

    def command(self, x1: float, x2: float) -> None:
        if not self.stopped:
            self.mode = p.MODE_POSITION
            self.set1, self.set2 = float(x1), float(x2)

    def release(self) -> None:
        if not self.stopped:
            self.mode = p.MODE_TRANSPARENT

    def tick(self) -> None:
        self._send(self.mode, self.set1, self.set2)

    def stop(self) -> None:
        """Protective stop: zero force, latched in the robot until the next MODE_START."""
        self.stopped = True
        self.mode = p.MODE_ZERO
        for _ in range(3):
            self._send(p.MODE_ZERO)

    # -- what the link did -----------------------------------------------------------------
    def link_stats(self) -> dict[str, Any]:
        """link_json of a run: ticks, late_ticks (period > 2 ms), max_period_s, the
        datagram counts, and the loop's period percentiles (s)."""
        periods = np.asarray(self._periods[1:], dtype=float)  # the first has no period
        out: dict[str, Any] = {"backend": self.url, "ticks": len(self._periods),
                               "late_ticks": int((periods > LATE_S).sum()),
                               "late_threshold_s": LATE_S, "timeout_s": self.timeout,
                               "max_period_s": float(periods.max()) if periods.size else 0.0}
        out.update(self.counts)
        if periods.size:
            q = np.percentile(periods, [50, 99, 99.9])
            out.update(period_p50_s=float(q[0]), period_p99_s=float(q[1]),
                       period_p999_s=float(q[2]))
        return out
