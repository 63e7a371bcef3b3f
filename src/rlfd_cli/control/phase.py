"""Which time the controller reads its schedule at: the clock, or the hand's progress.

The paper's TNVIC (``reference = "clock"``) reads mu, theta, k_t and k_n at the elapsed time t:
a patient who is early or late is pulled back onto the demonstrated schedule by k_t, and the
stiffness that belongs to a gap is applied when the *clock* says the gap is due, wherever the
hand is. The progress-indexed reference (``"progress"``) reads them at a phase s (s, schedule
time) that advances with the hand's progress along the mean path instead:

    a  = ((x - mu(s)) . u(s)) / max(|mu'(s)|, v_floor)    the hand's lead along the path (s)
    s' = clip(1 + a / tau_phase, r_min, r_max)             phase rate (1 = the demonstrated pace)
    s  = clip(s, t - band T_s, t + band T_s),  s in [0, T_s]

with x the *measured* handle position, u(s) = (cos theta, sin theta) the path's tangent and
T_s the schedule's duration. ``a`` is one Gauss-Newton step of the projection of x onto the
path near s (argmin_s |x - mu(s)|^2), so the phase tracks the point of the path the hand is
at, moving at most r_max ticks per tick; the feed-forward 1 keeps the target moving at the
demonstrated pace when the hand is exactly on it: a hand moving steadily at F times the
demonstrated pace is followed at rate F, the target leading it by tau_phase (1 - F) |mu'|
(1.25 mm at F = 0.75, 5 cm/s), so the tangential spring assists a slow patient gently and
a fast one drags the phase along, up to r_max. The lead/lag band bounds how far the run may
drift from the schedule: a lagging phase is pushed along at the clock's pace from
t - band T_s on, so every run reaches the schedule's end by (1 + band) T_s. Since s' is in
[r_min, r_max] and r_min <= 1 <= r_max, clipping to the band keeps the rate in those bounds.

Everything the controller reads is looked up at the phase's nearest 1 ms tick: O(1) a tick.
Rates of change in real time are the schedule's rates in phase times s', so a bound that
must hold in real time (the stiffness-rise limit, the Kronander-Billard condition) is met
for every admissible pace by meeting it at s' = r_max (:func:`rate_bounds`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rlfd_cli.bounds import Reference

FloatArray = NDArray[np.float64]

CLOCK: str = Reference.CLOCK.value
PROGRESS: str = Reference.PROGRESS.value
REFERENCES: tuple[str, ...] = tuple(name.value for name in Reference)
#: What assist, check and practise use unless told (README, "Following the patient's pace").
DEFAULT_REFERENCE = PROGRESS


@dataclass(frozen=True)
class PhaseLaw:
    """The progress reference's bounds (see the module docstring). Rates dimensionless
    (phase seconds per second), ``band`` a fraction of the schedule's duration, tau_phase s,
    v_floor m/s.

    Defaults: the rate is the hand's pace relative to the mean path's *local* speed, not the
    average pace: a minimum-jerk reach peaks at 1.875x its mean speed while the demonstrations
    cross the gaps at half speed, so a patient at 1.3x the demonstrated pace moves locally at
    up to ~2.4x the mean path (measured on the sample: with r_max = 2 the phase stayed pinned
    at 2 for seconds and fell 0.85 s behind the hand at gap D, 2 of 10 such patients
    collided; with 3, none). r_min = 0.5 lets a patient at half the local pace lead the
    phase. band 0.35 lets a 0.75x patient (lag 0.33 T at the end) and a 1.3x patient (lead
    0.23 T) keep their own pace throughout.
    tau_phase 0.1 s follows the hand within a few tremor periods (4-6 Hz) without passing
    the tremor on to the target. Below v_floor = 1 cm/s (the mean path at rest at A and B) a
    lead is not turned into a phase change larger than the lead / 1 cm/s."""

    r_min: float = 0.5
    r_max: float = 3.0
    band: float = 0.35
    tau_phase: float = 0.1
    v_floor: float = 0.01

    def __post_init__(self) -> None:
        values = asdict(self)
        if not all(isinstance(v, int | float) and math.isfinite(v) for v in values.values()):
            raise ValueError(f"phase law values must be finite numbers, got {values}")
        if not (0.0 <= self.r_min <= 1.0 <= self.r_max):
            raise ValueError(f"phase rate bounds need 0 <= r_min <= 1 <= r_max, got "
                             f"{self.r_min}, {self.r_max}")
        if not (0.0 <= self.band <= 1.0 and self.tau_phase > 0 and self.v_floor > 0):
            raise ValueError("phase law needs band in [0, 1], tau_phase > 0, v_floor > 0")

    def as_attrs(self) -> dict[str, float]:
        return {"r_min": self.r_min, "r_max": self.r_max, "band_fraction": self.band,
                "tau_phase_s": self.tau_phase, "v_floor_m_per_s": self.v_floor}


#: The progress reference's law (one place; stored with every run and check that uses it).
PHASE_LAW = PhaseLaw()


def phase_law(reference: str) -> PhaseLaw | None:
    """The law of a reference name ("clock": None, "progress": :data:`PHASE_LAW`)."""
    if reference == CLOCK:
        return None
    if reference == PROGRESS:
        return PHASE_LAW
    raise ValueError(f"unknown reference {reference!r} (one of {', '.join(REFERENCES)})")


def reference_attrs(law: PhaseLaw | None) -> dict[str, Any]:
    """What a run or check stores about its reference."""
    if law is None:
        return {"kind": CLOCK}
    return {"kind": PROGRESS, **law.as_attrs()}


def checked_reference(attrs: dict[str, Any]) -> str:
    """The reference a stored check ran (checks from before the progress reference: the
    clock)."""
    ref = attrs.get("reference")
    return str(ref.get("kind", CLOCK)) if isinstance(ref, dict) else CLOCK


def rate_bounds(law: PhaseLaw | None) -> tuple[float, float]:
    """(smallest, largest) rate at which the schedule is read, phase s per clock s."""
    return (1.0, 1.0) if law is None else (law.r_min, law.r_max)


def band_ticks(law: PhaseLaw | None, n: int) -> int:
    """The lead/lag band in ticks for a schedule of ``n`` ticks (0 for the clock)."""
    return 0 if law is None else math.ceil(law.band * max(n - 1, 0))


def path_speed(mu: FloatArray, dt: float) -> FloatArray:
    """|mu'| (n,) m/s of the mean path (n, 2) m by central differences (one-sided at ends)."""
    if mu.shape[0] < 2:
        return np.zeros(mu.shape[0])
    d = np.gradient(mu, dt, axis=0)
    return np.hypot(d[:, 0], d[:, 1])


def read_indices(n_ticks: int, n_table: int, dt: float,
                 phase: NDArray[np.float64] | None = None) -> NDArray[np.intp]:
    """The table index each tick of a run read (n_ticks,): the clock's (held at the last
    tick after the schedule), or, for a run stored with its ``phase`` (n_ticks,) s (the
    progress reference), the phase's nearest tick."""
    if phase is None:
        return np.minimum(np.arange(n_ticks), n_table - 1)
    return np.clip(np.rint(np.asarray(phase) / dt).astype(np.intp), 0, n_table - 1)
