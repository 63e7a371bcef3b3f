"""The one table of option bounds and choices, for the CLI and for library callers alike.

Every numeric option of every command is checked against :data:`BOUNDS`: the CLI through
:func:`rlfd_cli.options.bounded` (a typer option whose help states the range), library entry
points (e.g. :class:`rlfd_cli.workflow.checking.CheckOptions`,
:class:`rlfd_cli.model.pipeline.FitOptions`) through :func:`check` on the same keys, so a value
the CLI refuses is refused there too, with the same words, as an
:class:`~rlfd_cli.errors.InputError` (exit 2). NaN is named as NaN (it passes any range
check); infinities are refused. Pure Python: no typer, no numpy, so every layer may use it.
tests/test_gate_bounds.py walks every command and requires each numeric option to come from
this table.

Options that take a name (``fit --k-rule``, ``--reference``, ...) take it from one
:class:`~enum.StrEnum` each, listed in :data:`CHOICES`; :func:`choose` checks a value for the
CLI (:func:`rlfd_cli.options.chosen`, which also writes the metavar) and the library alike. The
value passed on is the plain ``str`` (h5py refuses str subclasses as attributes, and the names
are stored as given), so an Enum member never reaches a file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

from rlfd_cli.task.variant_bounds import MAX_COUNT, MAX_RESIZE, MAX_ROTATE, MAX_SHIFT

#: Seeds go into ``numpy.random.default_rng([seed, k])``, into scikit-learn's EM (which takes
#: at most 2**32 - 1) and into int64 HDF5 attributes: one range for all of them.
SEED_MAX = 2**32 - 1
#: A force trip above 1000 N (10 x the largest allowed f_max) would never protect anyone.
FORCE_TRIP_MAX = 1000.0
#: At 1e7 N/m/s the stiffness may rise by the largest k_max (1e4 N/m) within one 1 ms tick:
#: a higher limit never acts.
RISE_LIMIT_MAX = 1e7
#: The most mixture components any K rule may consider (``fit --k``, ``fit --k-range``).
K_MAX = 40


@dataclass(frozen=True)
class Bound:
    """Closed range [lo, hi] of an option, in its unit (SI)."""

    kind: type  # int or float
    lo: float
    hi: float
    unit: str

    def describe(self) -> str:
        """The range as click words it ("0<=x<=4294967295")."""
        return f"{self.kind(self.lo)}<=x<={self.kind(self.hi)}"


#: ``"<command> --option"`` for a bound one command has, ``"--option"`` for one every command
#: with that option shares. SI units.
BOUNDS: dict[str, Bound] = {
    "--seed": Bound(int, 0, SEED_MAX, "1"),
    "--max-speed": Bound(float, 0.01, 5.0, "m/s"),
    "--stiffness-rise-limit": Bound(float, 1.0, RISE_LIMIT_MAX, "N/m/s"),
    "--force-trip": Bound(float, 0.1, FORCE_TRIP_MAX, "N"),
    "--tank-max": Bound(float, 0.002, 100.0, "J"),
    "--floor-factor": Bound(float, 1.0, 10.0, "1"),  # every run has the wall floor, 1
    "--patient-pace": Bound(float, 0.2, 5.0, "x the demonstrated pace"),
    "record --trials": Bound(int, 1, 100, "1"),
    "assist --trials": Bound(int, 1, 1000, "1"),
    "practise --trials": Bound(int, 0, 100, "1"),
    "practise --probes": Bound(int, 0, 100, "1"),
    "fit --k": Bound(int, 1, K_MAX, "1"),
    "fit --fit-rate": Bound(float, 1.0, 10_000.0, "Hz"),
    "check --runs": Bound(int, 1, 100_000, "1"),
    "check --max-collision-probability": Bound(float, 0.0, 1.0, "1"),
    "check --replay": Bound(int, 0, 99_999, "1"),
    "check --workers": Bound(int, 1, 64, "1"),
    "report --workers": Bound(int, 1, 32, "1"),
    "adapt --target-success": Bound(float, 0.05, 0.95, "1"),
    "adapt --forgetting": Bound(float, 0.5, 1.0, "1"),
    "adapt --window": Bound(float, 0.1, 10.0, "s"),
    "adapt --max-decrease": Bound(float, 0.0, 0.5, "1"),
    "record --duration": Bound(float, 0.1, 600.0, "s"),
    "robot-emulator --port": Bound(int, 0, 65535, "1"),
    "robot-emulator --drop": Bound(float, 0.0, 1.0, "1"),
    "robot-emulator --delay-rate": Bound(float, 0.0, 1.0, "1"),
    "robot-emulator --duplicate": Bound(float, 0.0, 1.0, "1"),
    "robot-emulator --reorder": Bound(float, 0.0, 1.0, "1"),
    "robot-emulator --corrupt": Bound(float, 0.0, 1.0, "1"),
    "robot-emulator --short": Bound(float, 0.0, 1.0, "1"),
    "robot-emulator --delay": Bound(float, 0.0, 10.0, "s"),
    "robot-emulator --stall-at": Bound(float, 0.0, 1e6, "s"),
    "robot-emulator --stall": Bound(float, 0.0, 60.0, "s"),
    "robot-emulator --fault-at": Bound(float, 0.0, 1e6, "s"),
    "robot-emulator --estop-at": Bound(float, 0.0, 1e6, "s"),
    "layouts --count": Bound(int, 1, MAX_COUNT, "1"),
    "layouts --shift": Bound(float, 0.0, MAX_SHIFT, "m"),
    "layouts --rotate": Bound(float, 0.0, MAX_ROTATE, "deg"),
    "layouts --resize": Bound(float, 0.0, MAX_RESIZE, "1"),
}


class KRule(StrEnum):
    """How ``rlfd fit`` chooses K (:func:`rlfd_cli.model.gmm.select_k`): held-out
    demonstrations (default) or the paper's BIC argmin (eq. 2)."""

    CV = "cv"
    BIC = "bic"


class TimeAlignment(StrEnum):
    """How ``rlfd fit`` puts the demonstrations on one time axis
    (:mod:`rlfd_cli.model.alignment`): DTW barycentre averaging (default), time since each
    trial's start (the paper), or every trial rescaled to the mean duration."""

    DTW = "dtw"
    RAW = "raw"
    NORMALISED = "normalised"


class EndsMethod(StrEnum):
    """How the mean path meets the demonstrations' mean start and end (docs/method.md)."""

    BLEND = "blend"
    PAD = "pad"
    NONE = "none"


class BandMethod(StrEnum):
    """Where the schedule's mean path and band come from (docs/method.md section 3b): GMR of
    the GMM (eq. 3, the paper's), or the aligned demonstrations' own mean and covariance."""

    GMR = "gmr"
    ALIGNED = "aligned"


class Reference(StrEnum):
    """Where the controller reads its schedule (:mod:`rlfd_cli.control.phase`): at the
    elapsed time (the paper's TNVIC) or at the phase the measured handle has reached."""

    CLOCK = "clock"
    PROGRESS = "progress"


class LengthUnit(StrEnum):
    """The unit of a CSV trial's position columns (stored in m)."""

    M = "m"
    CM = "cm"
    MM = "mm"


#: ``"<command> --option"`` (or ``"--option"`` for every command that has it) -> its names.
CHOICES: dict[str, type[StrEnum]] = {
    "fit --k-rule": KRule,
    "fit --time-alignment": TimeAlignment,
    "fit --ends": EndsMethod,
    "fit --band": BandMethod,
    "--reference": Reference,
    "record --units": LengthUnit,
}


def choices_of(command: str, flag: str) -> type[StrEnum]:
    """The names ``flag`` of ``command`` takes (its own entry, else the shared one)."""
    found = CHOICES.get(f"{command} {flag}") or CHOICES.get(flag)
    if found is None:
        raise KeyError(f"{command} {flag} has no entry in rlfd_cli.bounds.CHOICES")
    return found


def choice_problem(command: str, flag: str, value: Any) -> str | None:
    """What is wrong with ``value`` as a name for ``flag`` of ``command`` (None: nothing)."""
    names = [member.value for member in choices_of(command, flag)]
    if isinstance(value, str) and value in names:
        return None
    return f"{value!r} is not one of {', '.join(names)}"


def choose(command: str, flag: str, value: Any) -> str:
    """``value`` as the plain name it is (InputError, exit 2, if it is none of the names)."""
    from rlfd_cli.errors import InputError

    found = choice_problem(command, flag, value)
    if found is not None:
        raise InputError(f"invalid value for {flag}: {found}")
    return str(value)


def bound_of(command: str, flag: str) -> Bound:
    """The bound of ``flag`` in ``command`` (its own entry, else the shared one)."""
    found = BOUNDS.get(f"{command} {flag}") or BOUNDS.get(flag)
    if found is None:
        raise KeyError(f"{command} {flag} has no entry in rlfd_cli.bounds.BOUNDS")
    return found


def problem(command: str, flag: str, value: Any) -> str | None:
    """What is wrong with ``value`` for ``flag`` of ``command`` (None: nothing)."""
    b = bound_of(command, flag)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float):
        return f"{value!r} is not a number"
    if b.kind is int and not isinstance(value, int):
        if isinstance(value, float) and math.isfinite(value) and value.is_integer():
            value = int(value)
        else:
            return f"{value!r} is not a valid integer"
    if b.kind is float and isinstance(value, int):
        value = float(value) if abs(value) < 1e308 else math.copysign(math.inf, value)
    if isinstance(value, float) and math.isnan(value):
        return "NaN is not a number"
    if isinstance(value, float) and math.isinf(value):
        return f"{value} is not a finite number"
    if not b.lo <= value <= b.hi:
        return f"{value} is not in the range {b.describe()}."
    return None


def check(command: str, values: dict[str, Any]) -> None:
    """Refuse (InputError, exit 2) the first value of ``values`` ({flag: value}) outside
    its bound: what the CLI refuses for ``command``, with the same words."""
    from rlfd_cli.errors import InputError

    for flag, value in values.items():
        found = problem(command, flag, value)
        if found is not None:
            raise InputError(f"invalid value for {flag}: {found}")
