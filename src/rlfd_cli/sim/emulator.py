"""A robot emulator behind the link protocol: the simulated robot and person at 1 kHz in their
own process (``rlfd robot-emulator``), as a real robot would sit behind the link.

The emulator is the clock: every ``dt`` it sends the state of tick i, waits until the next
deadline for rlfd's answer, applies the newest command it has (or holds the last set-point
when the answer is late), and advances the simulation one tick. Its own watchdog: when no
valid command has come for ``silence_s`` it zeroes its actuator force, sets
STATUS_COMMAND_TIMEOUT and stays so until the next MODE_START (never a stale command).
Only time the emulator spent waiting counts: its own stalls are not rlfd's silence.

Each run is seeded as the in-process simulator seeds run ``index`` of ``seed``
(:func:`rlfd_cli.sim.scenarios.patient_robot`), so the same run over the link and in process
can be compared. Faults for tests are injected on the state datagrams it sends.
"""

from __future__ import annotations

import gc
import heapq
import random
import select
import socket
import time
from dataclasses import dataclass, field
from typing import Any

from rlfd_cli.robot import protocol as p
from rlfd_cli.sim.scenarios import demonstration_robot, patient_robot

#: The emulator's command watchdog (s): the link timeout rlfd uses, docs/robot-link.md.
SILENCE_S = 0.05
#: A run with no command for this long (s) is over; the emulator goes back to idle.
IDLE_AFTER_S = 2.0


@dataclass(frozen=True)
class Faults:
    """Injected on the state datagrams: rates in [0, 1] per datagram; ``delay_s`` how long a
    delayed one is held (s); a stall of ``stall_s`` (s) at robot time ``stall_at_s``; the
    fault and e-stop bits set from robot time ``fault_at_s`` / ``estop_at_s`` on (s, < 0:
    never)."""

    drop: float = 0.0
    delay: float = 0.0
    delay_s: float = 0.03
    duplicate: float = 0.0
    reorder: float = 0.0
    corrupt: float = 0.0
    short: float = 0.0
    stall_at_s: float = -1.0
    stall_s: float = 0.0
    fault_at_s: float = -1.0
    estop_at_s: float = -1.0


@dataclass
class Counters:
    """What the emulator saw and did, for its exit line and tests."""

    runs: int = 0
    foreign: int = 0
    corrupt: int = 0
    late_commands: int = 0
    overruns: int = 0
    sent: int = 0
    extra: dict[str, int] = field(default_factory=dict)


class Emulator:
    """One robot on one UDP socket bound to (host, port); ``make_robot(index, n_ticks)``
    builds the simulated robot of a run (a :class:`~rlfd_cli.sim.robot.SimulatedRobot`)."""

    def __init__(self, host: str, port: int, make_robot: Any, *, seed: int = 0,
                 faults: Faults = Faults(), dt: float = 1e-3,
                 silence_s: float = SILENCE_S) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.address = self.sock.getsockname()
        self.make_robot = make_robot
        self.faults = faults
        self.dt = dt
        self.silence_s = silence_s
        self.rng = random.Random(seed)
        self.counters = Counters()
        self.running = True
        self._delayed: list[tuple[float, int, bytes, Any]] = []
        self._held: tuple[bytes, Any] | None = None
        self._n_delayed = 0
        self._sender: Any = None  # the address of the last valid command

    # -- receiving -------------------------------------------------------------------------
    def _commands(self, client: Any) -> list[p.Command]:
        """Every valid command waiting from ``client`` (others ignored and counted)."""
        out: list[p.Command] = []
        while True:
            try:
                data, addr = self.sock.recvfrom(512)
            except (BlockingIOError, InterruptedError):
                return out
            except ConnectionRefusedError:  # an ICMP error from an earlier send
                continue
            command = p.unpack_command(data)
            if client is not None and addr != client:
                self.counters.foreign += 1
            elif command is None:
                self.counters.corrupt += 1
            else:
                out.append(command)
                self._sender = addr

    def _wait(self, until: float) -> float:
        """Sleep in select until ``until`` (monotonic s), a datagram, or a delayed send.
        Returns the time (s) spent waiting as asked: oversleeping (this process stalled) is
        left out, so the emulator's own stalls never count as rlfd's silence."""
        waited = 0.0
        while True:
            now = time.monotonic()
            self._flush_delayed(now)
            wake = until if not self._delayed else min(until, self._delayed[0][0])
            if wake <= now:
                return waited
            ready, _, _ = select.select([self.sock], [], [], wake - now)
            waited += min(time.monotonic() - now, wake - now)
            if ready:
                return waited

    # -- sending, with faults ----------------------------------------------------------------
    def _flush_delayed(self, now: float) -> None:
        while self._delayed and self._delayed[0][0] <= now:
            _, _, data, addr = heapq.heappop(self._delayed)
            self._send_raw(data, addr)

    def _send_raw(self, data: bytes, addr: Any) -> None:
        try:
            self.sock.sendto(data, addr)
            self.counters.sent += 1
        except OSError:
            pass  # the client is gone: its absence is handled by the watchdog

    def send_state(self, state: p.State, addr: Any) -> None:
        f, rng = self.faults, self.rng
        data = p.pack_state(state)
        if f.drop and rng.random() < f.drop:
            return
        if f.corrupt and rng.random() < f.corrupt:
            k = rng.randrange(len(data))
            data = data[:k] + bytes([data[k] ^ 0x5A]) + data[k + 1:]
        if f.short and rng.random() < f.short:
            data = data[:rng.randrange(len(data))]
        if f.delay and rng.random() < f.delay:
            self._n_delayed += 1
            heapq.heappush(self._delayed, (time.monotonic() + f.delay_s, self._n_delayed,
                                           data, addr))
            return
        if self._held is not None:  # reordering: the held one goes after this one
            held, self._held = self._held, None
            self._send_raw(data, addr)
            self._send_raw(*held)
            return
        if f.reorder and rng.random() < f.reorder:
            self._held = (data, addr)
            return
        self._send_raw(data, addr)
        if f.duplicate and rng.random() < f.duplicate:
            self._send_raw(data, addr)

    # -- the robot -------------------------------------------------------------------------
    def serve(self) -> None:
        """Wait for MODE_START, run it, repeat, until ``running`` is cleared (a signal). The
        cyclic garbage collector runs between runs only (a collection can take longer than
        a tick)."""
        gc.disable()
        while self.running:
            self._wait(time.monotonic() + 0.1)
            for command in self._commands(None):
                if command.mode == p.MODE_START and self.running:
                    self.run(self._sender, command)
                    gc.collect()
                    break

    def run(self, client: Any, start: p.Command) -> None:
        """One run for ``client``, from its MODE_START until MODE_END or silence."""
        f, dt = self.faults, self.dt
        robot = self.make_robot(start.arg1, start.arg2)
        self.counters.runs += 1
        run_index = start.arg1
        seq = 0
        newest: p.Command | None = None
        mode = p.MODE_TRANSPARENT
        status = p.STATUS_ENABLED
        t0 = time.monotonic()
        heard = t0
        silent = 0.0  # s waited for rlfd since its last valid command (stalls left out)
        u1 = u2 = 0.0
        while self.running:
            x1, x2, f1, f2 = robot.read()
            t_robot = seq * dt
            if 0 <= f.fault_at_s <= t_robot:
                status |= p.STATUS_FAULT
            if 0 <= f.estop_at_s <= t_robot:
                status |= p.STATUS_ESTOP
            self.send_state(p.State(status, seq, newest.seq if newest else 0, t_robot,
                                    x1, x2, f1, f2, u1, u2), client)
            if f.stall_at_s >= 0 and seq == round(f.stall_at_s / dt):
                time.sleep(f.stall_s)
            deadline = t0 + (seq + 1) * dt
            behind = time.monotonic() - deadline
            if behind > 2 * dt:  # the emulator itself was stalled: resume in step, no burst
                t0 += behind
                deadline += behind
                self.counters.overruns += 1
            answered = False
            while True:  # until the deadline: the physics runs in real time
                silent += self._wait(deadline)
                for command in self._commands(client):
                    heard = time.monotonic()
                    silent = 0.0
                    if command.mode == p.MODE_START:
                        if command.arg1 != run_index:  # another run: start it afresh
                            return self.run(client, command)
                        continue
                    if command.mode == p.MODE_END:
                        return
                    if newest is None or command.seq > newest.seq:
                        newest = command
                    answered = answered or command.echo >= seq
                if time.monotonic() >= deadline:
                    break
            if not answered:
                self.counters.late_commands += 1
            now = time.monotonic()
            if newest is not None:
                if newest.mode == p.MODE_ZERO:
                    mode = p.MODE_ZERO  # latched until the next MODE_START
                elif mode != p.MODE_ZERO:
                    mode = newest.mode
            if silent > self.silence_s:
                status |= p.STATUS_COMMAND_TIMEOUT
                if now - heard > IDLE_AFTER_S:
                    return
            safe = status & (p.STATUS_COMMAND_TIMEOUT | p.STATUS_FAULT | p.STATUS_ESTOP)
            if mode == p.MODE_POSITION and not safe and newest is not None:
                robot.command(newest.x1, newest.x2)
            else:
                robot.release()  # zero actuator force
            robot.tick()
            u1, u2 = robot.u1, robot.u2
            seq += 1


def robot_factory(person: str, task: Any, f_max: float, seed: int) -> Any:
    """``make_robot(index, n_ticks)`` for :class:`Emulator`: the simulated robot of run
    ``index`` of ``seed`` held by the patient (``person="patient"``, as ``rlfd assist`` and
    ``practise`` simulate it) or by the therapist with the patient (``"therapist"``, as
    ``rlfd record`` simulates a demonstration)."""

    def make(index: int, n_ticks: int) -> Any:
        if person == "therapist":
            return demonstration_robot(task, seed, index)[0]
        return patient_robot(task, f_max, seed, index, max(int(n_ticks), 2))

    return make
