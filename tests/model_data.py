"""Demonstration sets for the K-rule and model-fidelity tests, generated here (not by rlfd's
simulator): several path shapes, 2-20 demonstrations, 20 Hz-1 kHz, different spreads.

Every trial rests at its start for ``rest`` s, moves along the shape with a minimum-jerk time
law, then rests at its end. Trial-to-trial variation is a smooth offset across the path
whose size varies along it (``spread`` m times a profile that is small at both ends and
largest at ``peak`` of the way), a start offset of ``start_spread`` m, and a movement
duration varying by ``timing`` (relative sd).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from conftest import Demo, min_jerk


def _shape(name: str, u: np.ndarray) -> np.ndarray:
    """Path (n, 2) m at progress u in [0, 1]."""
    if name == "reach":  # a straight 25 cm reach
        return np.column_stack([0.25 * u, 0.05 * u])
    if name == "arc":  # a half circle of 12 cm radius
        a = np.pi * u
        return np.column_stack([0.12 * (1 - np.cos(a)), 0.12 * np.sin(a)])
    if name == "s_curve":  # an S through the workspace
        return np.column_stack([0.30 * u, 0.06 * np.sin(2 * np.pi * u)])
    if name == "zigzag":  # three legs with rounded corners
        return np.column_stack([0.30 * u, 0.05 * np.abs(((3 * u) % 2) - 1) * np.sin(np.pi * u)])
    raise ValueError(name)


@dataclass(frozen=True)
class DemoSet:
    shape: str = "s_curve"
    n_demos: int = 5
    rate: float = 1000.0
    duration: float = 10.0  # s of movement
    rest: float = 0.5  # s at rest before and after the movement
    spread: float = 0.006  # m, sd across the path at its widest
    peak: float = 0.5  # where along the path the spread is largest
    start_spread: float = 0.0005  # m
    timing: float = 0.03  # relative sd of the movement duration
    seed: int = 0

    def demos(self) -> list[Demo]:
        rng = np.random.default_rng(self.seed)
        out = []
        for _ in range(self.n_demos):
            move = self.duration * (1 + self.timing * rng.standard_normal())
            total = move + 2 * self.rest
            n = round(total * self.rate) + 1
            t = np.arange(n) / self.rate
            s = np.clip((t - self.rest) / move, 0.0, 1.0)
            u = min_jerk(s)
            path = _shape(self.shape, u)
            # Across-path unit normal of the nominal path (finite differences in u).
            du = 1e-4
            tangent = _shape(self.shape, np.clip(u + du, 0, 1)) - _shape(
                self.shape, np.clip(u - du, 0, 1))
            tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-12)
            normal = np.column_stack([-tangent[:, 1], tangent[:, 0]])
            profile = np.sin(np.pi * u) ** 2 * np.exp(-((u - self.peak) / 0.35) ** 2)
            a, b = rng.standard_normal(2)
            across = self.spread * (a * profile + 0.3 * b * np.sin(2 * np.pi * u) * profile)
            start = self.start_spread * rng.standard_normal(2)
            fade = (1 - u)[:, None]  # the start offset fades out along the way
            position = path + across[:, None] * normal + start * fade
            out.append(Demo(t, position))
        return out


#: The generated sets used by the K-rule tests (name -> set).
SETS = {
    "reach_5_1khz": DemoSet("reach", 5, 1000.0, 10.0, spread=0.008, peak=0.3),
    "arc_3_100hz": DemoSet("arc", 3, 100.0, 4.0, spread=0.004, seed=1),
    "s_curve_8_200hz": DemoSet("s_curve", 8, 200.0, 6.0, spread=0.006, seed=2),
    "zigzag_5_50hz": DemoSet("zigzag", 5, 50.0, 8.0, spread=0.003, peak=0.7, seed=3),
    "s_curve_2_1khz": DemoSet("s_curve", 2, 1000.0, 5.0, spread=0.005, seed=4),
    "arc_20_20hz": DemoSet("arc", 20, 20.0, 3.0, spread=0.010, timing=0.05, seed=5),
}


def arrays(demos: list[Demo]) -> tuple[list[np.ndarray], list[np.ndarray]]:
    return [d.t for d in demos], [d.position for d in demos]
