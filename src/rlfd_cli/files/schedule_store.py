"""A stored TNVIC schedule (/model/schedule, /layouts/<n>/schedule): writing it, reading it
with its checks, and the rules that bind it to its profile and the control period (a stored
file cannot loosen the limits the controller enforces)."""

from __future__ import annotations

from typing import Any

import h5py
import numpy as np

from rlfd_cli.errors import IntegrityError
from rlfd_cli.files.hdf5_data import attrs_dict, read_array, write_array
from rlfd_cli.files.profile import Profile, effective_floor
from rlfd_cli.files.spec import SCHEDULE, SCHEDULE_UNITS, check_group_attrs
from rlfd_cli.model.schedule import CONTROL_PERIOD, Schedule, damping, stiffness


def finite(array: np.ndarray, what: str, path: str) -> np.ndarray:
    """``array``, refused (IntegrityError naming ``what``) when it holds NaN or inf."""
    if not np.isfinite(array).all():
        raise IntegrityError(f"{what} holds NaN or infinite values", path=path)
    return array


def write_schedule(group: h5py.Group, schedule: Schedule) -> None:
    """A schedule's datasets (:data:`SCHEDULE_UNITS`) and its dt [s], f_max [N],
    k_max [N/m] and tau [s] attributes (/model/schedule, /layouts/<n>/schedule)."""
    for name, units in SCHEDULE_UNITS.items():
        write_array(group, name, getattr(schedule, name), units)
    group.attrs["dt"] = schedule.dt
    group.attrs["f_max"] = schedule.f_max
    group.attrs["k_max"] = schedule.k_max
    group.attrs["tau"] = schedule.tau

def read_schedule(group: h5py.Group, path: str) -> tuple[Schedule, float]:
    """A schedule group's arrays (checksummed, finite, equal lengths) and its dt (s); the
    caller checks it against the model's profile (:func:`check_schedule`)."""
    arrays = {name: finite(read_array(group, name, path,
                                       shape_tail=SCHEDULE.dataset(name).tail),
                            f"{group.name}/{name}", path)
              for name in SCHEDULE_UNITS}
    n = arrays["t"].shape[0]
    if n < 1 or any(a.shape[0] != n for a in arrays.values()):
        raise IntegrityError(f"{group.name}: datasets have different lengths", path=path)
    attrs = attrs_dict(group, path)
    check_group_attrs(SCHEDULE, attrs, group.name, path)
    fields: dict[str, Any] = {**arrays, **{key: float(attrs[key])
                                           for key in ("f_max", "k_max", "tau")}}
    return Schedule(**fields), float(attrs["dt"])

#: Relative tolerance when a stored value must equal one computed from others.
SAME = 1e-9

def check_schedule(schedule: Schedule, dt: float, profile: Profile, where: str,
                   path: str, *, adapted: bool = False) -> None:
    """A stored schedule must agree with the profile it was fitted with and with the real
    control period: same f_max, k_max and tau; a 1 kHz grid from 0; stiffness
    min(f_max / 3 sigma, k_max) (``adapted``, a model made by ``rlfd adapt``: at most that,
    and not below the profile's k_floor) and damping tau k. Every disagreement is named in
    one integrity error (a stored file cannot loosen the limits the controller enforces)."""
    problems = schedule_problems(schedule, dt, profile, adapted=adapted)
    if problems:
        raise IntegrityError("; ".join(f"{where}/{p}" for p in problems), path=path)

def schedule_problems(schedule: Schedule, dt: float, profile: Profile, *,
                      adapted: bool = False) -> list[str]:
    """What in ``schedule`` disagrees with ``profile`` and the control period (see above)."""
    problems = []
    for key in ("f_max", "k_max", "tau"):
        stored, allowed = getattr(schedule, key), getattr(profile, key)
        if not np.isclose(stored, allowed, rtol=SAME, atol=0.0):
            problems.append(f"{key} is {float(stored)!r} but the model's profile says "
                            f"{float(allowed)!r}")
    if not np.isclose(dt, CONTROL_PERIOD, rtol=SAME, atol=0.0):
        problems.append(f"dt is {float(dt)!r} s but the controller ticks every "
                        f"{CONTROL_PERIOD} s")
    t = schedule.t
    if t.ndim != 1 or t.shape[0] < 2:
        return [*problems, "t must hold at least two ticks"]
    step = np.diff(t)
    if abs(t[0]) > 1e-12 or not np.allclose(step, CONTROL_PERIOD, rtol=1e-6, atol=0.0):
        problems.append(f"t is not the control grid 0, {CONTROL_PERIOD}, ... s (spacing "
                        f"{float(step.min())!r} to {float(step.max())!r} s)")
    for axis in ("t", "n"):
        sigma = getattr(schedule, f"sigma_{axis}")
        if (sigma < 0).any():
            problems.append(f"sigma_{axis} holds negative standard deviations")
            continue
        k = getattr(schedule, f"k_{axis}")
        if (k <= 0).any() or (k > profile.k_max * (1 + SAME)).any():
            problems.append(f"k_{axis} leaves (0, k_max = {float(profile.k_max)!r} N/m]: "
                            f"it reaches {float(k.max())!r} N/m")
        else:
            learnt = stiffness(sigma, profile.f_max, profile.k_max)
            if not adapted and not np.allclose(k, learnt, rtol=1e-6, atol=0.0):
                problems.append(f"k_{axis} is not min(f_max / 3 sigma, k_max) of the stored "
                                f"sigma_{axis}")
            elif adapted and (k > learnt * (1 + 1e-6)).any():
                problems.append(f"k_{axis} of an adapted model rises above min(f_max / 3 "
                                f"sigma, k_max) of the stored sigma_{axis}")
            elif adapted and (k < np.minimum(effective_floor(profile), learnt)
                              * (1 - 1e-6)).any():
                problems.append(f"k_{axis} of an adapted model falls below the profile's "
                                f"floor k_floor = {float(effective_floor(profile))!r} N/m")
        c = getattr(schedule, f"c_{axis}")
        if not np.allclose(c, damping(k, profile.tau), rtol=1e-6, atol=0.0):
            problems.append(f"c_{axis} is not tau k of the stored stiffness")
    return problems

#: Relative tolerance when a stored schedule must equal one recomputed from its model (the
#: same code on another machine may round differently in the last bits, never more).
REPRODUCTION_RTOL = 1e-7

def schedule_difference(stored: Schedule, expected: Schedule) -> str | None:
    """The first array of ``stored`` that differs from ``expected`` (None: they agree within
    REPRODUCTION_RTOL of each array's largest magnitude)."""
    for name in SCHEDULE_UNITS:
        a, b = getattr(stored, name), getattr(expected, name)
        if a.shape != b.shape:
            return f"{name} has shape {a.shape}, the reproduction {b.shape}"
        scale = float(np.max(np.abs(b))) if b.size else 0.0
        if not np.allclose(a, b, rtol=REPRODUCTION_RTOL, atol=REPRODUCTION_RTOL * scale):
            worst = float(np.max(np.abs(a - b)))
            return f"{name} differs from the reproduction by up to {worst:.3g}"
    for key in ("f_max", "k_max", "tau"):
        if getattr(stored, key) != getattr(expected, key):
            return (f"{key} is {float(getattr(stored, key))!r}, the reproduction "
                    f"{float(getattr(expected, key))!r}")
    return None
