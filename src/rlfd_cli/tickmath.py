"""The few non-arithmetic operations the 1 kHz tick needs, for floats or for arrays.

Controller and simulator ticks are written with plain arithmetic plus these functions, so the
same code runs one trial on Python floats (fast per tick: the real-time path) or many trials
side by side on numpy arrays of shape (B,) (fast per trial). ``const`` turns a float
constant of the tick into the operand that is cheapest for that path: the float itself, or
a 0-d float64 array (numpy converts a Python float operand on every call, ~0.4 us, which is
a third of an operation on a few hundred runs; the values and results are the same).
"""

from __future__ import annotations

import math

import numpy as np


def _clip(value: float, low: float, high: float) -> float:
    return low if value < low else high if value > high else value


def _clip_array(value: np.ndarray, low: float, high: float) -> np.ndarray:
    # Two ufuncs cost ~1 us on (B,) arrays; np.clip's argument handling costs ~1.8 us.
    return np.minimum(np.maximum(value, low), high)


def _const_array(value: float) -> np.ndarray:
    return np.array(value, dtype=np.float64)


class ScalarOps:
    """Math on Python floats."""

    sqrt = staticmethod(math.sqrt)
    maximum = staticmethod(max)
    tanh = staticmethod(math.tanh)
    clip = staticmethod(_clip)
    const = staticmethod(float)


class ArrayOps:
    """Math on numpy arrays, elementwise."""

    sqrt = staticmethod(np.sqrt)
    maximum = staticmethod(np.maximum)
    tanh = staticmethod(np.tanh)
    clip = staticmethod(_clip_array)
    const = staticmethod(_const_array)
