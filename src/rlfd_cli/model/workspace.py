"""Reused scratch arrays for the model's hot loops (DTW, EM)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

_WORKSPACE: dict[str, NDArray] = {}
#: Larger arrays are allocated afresh (and freed) every call: their arithmetic then dwarfs
#: the page faults, and the process does not keep them.
MAX_KEPT_BYTES = 64 * 2**20


def workspace(name: str, shape: tuple[int, ...], dtype: type) -> NDArray:
    """A reused array of ``shape`` (uninitialised) for the large scratch arrays of one
    computation, kept between calls: on a busy machine the page faults of fresh megabyte
    arrays cost more than the DTW's arithmetic (measured: 60 ms to first touch 8 MB). Only
    for arrays that never leave the function using them (one buffer per name)."""
    size = int(np.prod(shape))
    if size * np.dtype(dtype).itemsize > MAX_KEPT_BYTES:
        return np.empty(shape, dtype=dtype)
    buf = _WORKSPACE.get(name)
    if buf is None or buf.size < size or buf.dtype != np.dtype(dtype):
        buf = np.empty(size, dtype=dtype)
        _WORKSPACE[name] = buf
    return buf[:size].reshape(shape)
