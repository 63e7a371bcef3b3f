"""The few non-arithmetic operations the 1 kHz tick needs, for floats or for arrays.

Controller and simulator ticks are written with plain arithmetic plus these functions, so the
same code runs one trial on Python floats (fast per tick: the real-time path) or many trials
side by side on numpy arrays of shape (B,) (fast per trial). ``const`` turns a float
constant of the tick into the operand that is cheapest for that path: the float itself, or
a 0-d float64 array (numpy converts a Python float operand on every call, ~0.4 us, which is
a third of an operation on a few hundred runs; the values and results are the same).

Both paths give the same bits: +, -, *, /, sqrt, max and clip are exactly rounded IEEE
operations either way, and the one transcendental function, tanh, is numpy's on both
(``math.tanh``, libm's, differs from numpy's in the last bit on about a third of inputs).
So a run simulated alone on floats equals the same run simulated side by side with others.
"""

from __future__ import annotations

import math

import numpy as np

_np_tanh = np.tanh


def _clip(value: float, low: float, high: float) -> float:
    return low if value < low else high if value > high else value


def _clip_array(value: np.ndarray, low: float, high: float) -> np.ndarray:
    # Two ufuncs cost ~1 us on (B,) arrays; np.clip's argument handling costs ~1.8 us.
    return np.minimum(np.maximum(value, low), high)


def _tanh(value: float) -> float:
    return float(_np_tanh(value))  # numpy's tanh, as the array path computes it


def _const_array(value: float) -> np.ndarray:
    return np.array(value, dtype=np.float64)


class ScalarOps:
    """Math on Python floats."""

    sqrt = staticmethod(math.sqrt)
    maximum = staticmethod(max)
    tanh = staticmethod(_tanh)
    clip = staticmethod(_clip)
    const = staticmethod(float)


class ArrayOps:
    """Math on numpy arrays, elementwise."""

    sqrt = staticmethod(np.sqrt)
    maximum = staticmethod(np.maximum)
    tanh = staticmethod(np.tanh)
    clip = staticmethod(_clip_array)
    const = staticmethod(_const_array)



#: From this many runs on, one tick on (B,) arrays costs less than B ticks on floats:
#: a tick on arrays is ~140 numpy calls, whose cost hardly grows with B up to a few hundred
#: runs. `python benchmarks/run.py --only batch` (row batch.arrays_pay_from) measured, in
#: CPU s on the bundled model: floats 0.118 s a run, arrays 1.70 s + 0.001 s a run, so
#: arrays pay from 14.5 runs (2026-12-21, load ~3).
ARRAY_PATH_FROM_RUNS = 14


def on_arrays(batch: int, side_by_side: bool | None = None) -> bool:
    """Whether ``batch`` runs are simulated side by side on (B,) arrays (True) or one after
    the other on floats: ``side_by_side`` True or False says which, None picks the faster
    (arrays from :data:`ARRAY_PATH_FROM_RUNS` runs). One run is always on floats. The
    results are the same bit for bit either way (see the module's docstring)."""
    if batch <= 1:
        return False
    return batch >= ARRAY_PATH_FROM_RUNS if side_by_side is None else side_by_side
