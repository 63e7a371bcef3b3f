"""A simulated planar end-effector rehabilitation robot (the default :class:`RobotBackend`).

Per axis: a handle of mass m with viscous and (tanh-smoothed) Coulomb friction, driven by an
actuator force that saturates, a PID loop tracking the commanded position at 1 kHz, the
person's force acting on the handle, and a force sensor with white noise and a first-order
low-pass filter. Integrated with semi-implicit Euler at the control period (stable here:
omega*dt = 0.12 for the PID loop). Works on floats or (B,) arrays (see :mod:`rlfd_cli.tickmath`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Protocol

import numpy as np

from rlfd_cli.tickmath import ArrayOps, ScalarOps


@dataclass(frozen=True)
class RobotParameters:
    """Plausible values for a planar end-effector rehabilitation robot (not identified from a
    specific device; the paper's Quanser robot is not documented at this level)."""

    mass: float = 1.5  # kg per axis: handle plus reflected link inertia of a light 2-DoF arm
    viscous: float = 4.0  # N*s/m: bearing and transmission damping
    coulomb: float = 1.0  # N: dry friction, ~10% of the patient's f_max
    coulomb_speed: float = 0.005  # m/s: tanh smoothing speed of the Coulomb term
    kp: float = 20_000.0  # N/m: PID, with kd gives ~18 Hz bandwidth, damping ratio ~0.9
    ki: float = 200_000.0  # N/(m*s): removes the steady error under a patient's push
    kd: float = 300.0  # N*s/m: derivative on the measured velocity (no derivative kick)
    max_force: float = 60.0  # N per axis: actuator saturation
    sensor_noise: float = 0.05  # N: white noise std of the force sensor
    sensor_cutoff_hz: float = 40.0  # Hz: first-order low-pass of the force signal
    dt: float = 1e-3  # s: control period (1 kHz)

    def as_attrs(self) -> dict[str, float]:
        return asdict(self)


class Person(Protocol):
    """Whoever holds the handle: force (N, world frame) at tick i given the handle's state."""

    def force(self, i: int, x1: Any, x2: Any, v1: Any, v2: Any) -> tuple[Any, Any]: ...


class SimulatedRobot:
    """The simulated back end. ``noise`` is a sequence of (n1, n2) per tick (lists for one run,
    rows of (n, B) arrays for B runs); ``start`` the initial handle position (m)."""

    def __init__(self, params: RobotParameters, person: Person, start: tuple[Any, Any],
                 noise: tuple[Any, Any], *, ops: Any = ScalarOps) -> None:
        self.p = params
        self.dt = params.dt
        self.person = person
        self.ops = ops
        self.i = 0
        self.x1, self.x2 = start
        zero = start[0] * 0.0
        self.v1 = self.v2 = zero
        self.int1 = self.int2 = zero
        self.f1 = self.f2 = zero  # true force of the person this tick
        self.u1 = self.u2 = zero  # actuator force this tick (N)
        self.fs1 = self.fs2 = zero  # filtered sensor reading
        self.cmd1, self.cmd2 = start
        self.engaged = False
        self.stopped = False
        self._noise1, self._noise2 = noise
        self._n_noise = len(self._noise1)
        beta = 1.0 - math.exp(-2.0 * math.pi * params.sensor_cutoff_hz * params.dt)
        # The tick's constants as the operands cheapest for its path (tickmath.ArrayOps.const):
        # dt, kp, ki, kd, -/+ max force, 1 / coulomb speed, viscous, coulomb, mass, beta.
        c = ops.const
        self._consts = (c(params.dt), c(params.kp), c(params.ki), c(params.kd),
                        c(-params.max_force), c(params.max_force),
                        c(1.0 / params.coulomb_speed), c(params.viscous), c(params.coulomb),
                        c(params.mass), c(beta))

    # -- RobotBackend ---------------------------------------------------------------------
    def read(self) -> tuple[Any, Any, Any, Any]:
        return self.x1, self.x2, self.fs1, self.fs2

    def command(self, x1: Any, x2: Any) -> None:
        if not self.stopped:
            self.cmd1, self.cmd2 = x1, x2
            self.engaged = True

    def release(self) -> None:
        if not self.stopped:
            self.engaged = False

    def stop(self) -> None:
        self.cmd1, self.cmd2 = self.x1, self.x2
        self.int1 = self.int2 = self.x1 * 0.0
        self.engaged = True
        self.stopped = True

    def tick(self) -> None:
        ops = self.ops
        dt, kp, ki, kd, f_lo, f_hi, inv_vc, viscous, coulomb, mass, beta = self._consts
        x1, x2, v1, v2 = self.x1, self.x2, self.v1, self.v2
        f1, f2 = self.person.force(self.i, x1, x2, v1, v2)
        if self.engaged:
            err1 = self.cmd1 - x1
            err2 = self.cmd2 - x2
            self.int1 = self.int1 + err1 * dt
            self.int2 = self.int2 + err2 * dt
            u1 = ops.clip(kp * err1 + ki * self.int1 - kd * v1, f_lo, f_hi)
            u2 = ops.clip(kp * err2 + ki * self.int2 - kd * v2, f_lo, f_hi)
        else:
            u1 = u2 = 0.0
        a1 = (u1 + f1 - viscous * v1 - coulomb * ops.tanh(v1 * inv_vc)) / mass
        a2 = (u2 + f2 - viscous * v2 - coulomb * ops.tanh(v2 * inv_vc)) / mass
        self.v1 = v1 = v1 + a1 * dt
        self.v2 = v2 = v2 + a2 * dt
        self.x1 = x1 + v1 * dt
        self.x2 = x2 + v2 * dt
        k = self.i if self.i < self._n_noise else self.i % self._n_noise
        self.fs1 = self.fs1 + beta * (f1 + self._noise1[k] - self.fs1)
        self.fs2 = self.fs2 + beta * (f2 + self._noise2[k] - self.fs2)
        self.f1, self.f2 = f1, f2
        self.u1, self.u2 = u1, u2
        self.i += 1


def simulated_robot(params: RobotParameters, person: Person, start: tuple[Any, Any],
                    noise: tuple[Any, Any]) -> SimulatedRobot:
    """The one place a simulated robot is built: one run when ``start`` is two floats (the
    float tick, noise as lists), B runs when it is two (B,) arrays (the array tick, noise
    (n, B) arrays). ``noise`` (n1, n2) N per tick, as :func:`sensor_noise` draws it."""
    if np.ndim(start[0]) == 0:
        pair = (float(start[0]), float(start[1]))
        lists = (np.asarray(noise[0], dtype=float).tolist(),
                 np.asarray(noise[1], dtype=float).tolist())
        return SimulatedRobot(params, person, pair, lists, ops=ScalarOps)
    return SimulatedRobot(params, person, start, noise, ops=ArrayOps)


def sensor_noise(rng: np.random.Generator, n: int, std: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-tick sensor noise (n1, n2) of one run, each (n,) N; stack runs for a batch."""
    return rng.normal(0.0, std, n), rng.normal(0.0, std, n)
