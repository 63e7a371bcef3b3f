"""Randomised pushes for the Monte Carlo check (``rlfd check``): what run k of seed S does.

Run k draws everything from ``numpy.random.default_rng([S, k])`` (as ``rlfd assist``), in
this order: the scenario, then (for pushes) the tremor, then the sensor noise. Runs 0-3 are
the paper's worst case (Fig. 10: f_max along the four tangent/normal diagonals, constant from
t = 0); every later run is the simulated patient with probability ``PATIENT_SHARE``, else a
push:

* magnitude: f_max with probability 1/2 (the bound the design promises to hold), else
  uniform in (0, f_max] (N);
* direction: uniform on the circle (so pure tangential and pure normal pushes occur), held in
  the tangent-normal frame (it turns with theta(t)) or in the world frame, 1/2 each;
* waveform, 1/3 each: constant, a square wave or a sine wave (push and pull along the
  direction) of frequency log-uniform in [0.2, 5] Hz and random phase;
* onset uniform in [0, 0.8 movement_time] s for the varying waveforms and the constants;
* plus the patient's tremor (2 N per axis, 4-6 Hz) and the sensor noise; the total force the
  person applies is limited to f_max (the patient's maximum force).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rlfd_cli.sim.people import PatientStyle, tremor

PATIENT_SHARE = 0.1
FREQ_RANGE_HZ = (0.2, 5.0)
ONSET_SHARE = 0.8
KINDS = ("constant", "square", "sine")
#: The paper's four diagonals (F_T, F_N signs), runs 0-3.
DIAGONALS = ((1, 1), (1, -1), (-1, 1), (-1, -1))


@dataclass(frozen=True)
class Push:
    """One run's scenario. kind: diagonal, constant, square, sine or patient; frame: tn or
    world; magnitude N; direction rad (from +T in the TN frame, from +x1 in the world frame);
    freq_hz, phase_rad of a varying waveform; onset_s when the push starts."""

    kind: str
    frame: str = "tn"
    magnitude: float = 0.0
    direction: float = 0.0
    freq_hz: float = 0.0
    phase_rad: float = 0.0
    onset_s: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    def describe(self) -> str:
        if self.kind == "patient":
            return "simulated patient"
        base = (f"{self.kind} {self.magnitude:.2f} N at {math.degrees(self.direction):.0f} deg "
                f"({self.frame} frame)")
        if self.kind in ("square", "sine"):
            base += f", {self.freq_hz:.2f} Hz"
        return base + (f", from {self.onset_s:.2f} s" if self.onset_s > 0 else "")


def draw_push(rng: np.random.Generator, index: int, f_max: float,
              movement_time: float) -> Push:
    """The scenario of run ``index`` (see the module docstring); draws from ``rng``."""
    if index < len(DIAGONALS):
        a, b = DIAGONALS[index]
        return Push("diagonal", "tn", f_max, math.atan2(b, a))
    if rng.uniform() < PATIENT_SHARE:
        return Push("patient")
    full = rng.uniform() < 0.5
    magnitude = f_max if full else f_max * (1.0 - rng.uniform())  # (0, f_max]
    frame = "tn" if rng.uniform() < 0.5 else "world"
    direction = rng.uniform(0.0, 2.0 * math.pi)
    kind = KINDS[int(rng.integers(len(KINDS)))]
    lo, hi = FREQ_RANGE_HZ
    freq = math.exp(rng.uniform(math.log(lo), math.log(hi)))
    phase = rng.uniform(0.0, 2.0 * math.pi)
    onset = rng.uniform(0.0, ONSET_SHARE * movement_time)
    if kind == "constant":
        freq, phase = 0.0, 0.0
    return Push(kind, frame, float(magnitude), float(direction), float(freq), float(phase),
                float(onset))


def push_profile(push: Push, t: NDArray[np.float64]) -> NDArray[np.float64]:
    """The waveform (n,) in [-1, 1] at times ``t`` s: 0 before the onset."""
    on = t >= push.onset_s
    if push.kind in ("constant", "diagonal"):
        wave = np.ones_like(t)
    else:
        arg = 2.0 * math.pi * push.freq_hz * (t - push.onset_s) + push.phase_rad
        wave = np.sin(arg) if push.kind == "sine" else np.where(np.sin(arg) >= 0, 1.0, -1.0)
    return np.where(on, wave, 0.0)


def push_force(push: Push, theta: NDArray[np.float64], t: NDArray[np.float64],
               shake: NDArray[np.float64] | None, f_max: float,
               trig: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
               ) -> NDArray[np.float64]:
    """World-frame force (n, 2) N of a push: the waveform times the magnitude along its
    direction (turned by ``theta`` (n,) rad per tick in the TN frame), plus ``shake`` (n, 2)
    N of tremor, the total limited to ``f_max`` N in magnitude. ``trig``: (cos, sin) of
    ``theta`` when the caller has them (the runs of a check share one theta)."""
    size = push.magnitude * push_profile(push, t)
    d1, d2 = math.cos(push.direction), math.sin(push.direction)
    if push.frame == "tn":
        c, s = (np.cos(theta), np.sin(theta)) if trig is None else trig
        f = np.column_stack([size * (c * d1 - s * d2), size * (s * d1 + c * d2)])
    else:
        f = np.column_stack([size * d1, size * d2])
    if shake is not None:
        f = f + shake
    norm = np.hypot(f[:, 0], f[:, 1])
    scale = f_max / np.maximum(norm, f_max)
    return f * scale[:, None]


def push_tremor(rng: np.random.Generator, t: NDArray[np.float64],
                style: PatientStyle) -> NDArray[np.float64]:
    """The patient's tremor (n, 2) N during a push (same model as the patient's)."""
    return tremor(rng, t, style.tremor_amplitude, style.tremor_hz)
