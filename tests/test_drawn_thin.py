"""workflow.drawn.thin: at most MAX_LINE_POINTS rows, the first and the last row each once,
in order (a last row taken twice gave a repeated time, and the report's derivative of the
drawn series was infinite: numpy's divide warnings leaked into `rlfd report`)."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from rlfd_cli.workflow.drawn import MAX_LINE_POINTS, thin


@given(st.integers(min_value=0, max_value=5 * MAX_LINE_POINTS + 3))
def test_thin_keeps_the_ends_once_and_stays_small(n: int) -> None:
    t = np.arange(n, dtype=float)
    (kept,) = thin(t)
    assert kept.shape[0] <= MAX_LINE_POINTS + 1
    if n:
        assert kept[0] == 0 and kept[-1] == n - 1
        assert np.all(np.diff(kept) > 0)  # strictly increasing: no row twice
    else:
        assert kept.shape == (0,)


def test_thin_of_one_row_and_of_a_row_count_on_the_step() -> None:
    (one,) = thin(np.array([[1.0, 2.0]]))
    assert one.tolist() == [[1.0, 2.0]]
    n = 2 * MAX_LINE_POINTS + 1  # step 3: the last row is a multiple of it
    (kept,) = thin(np.arange(n))
    assert kept[-1] == n - 1 and kept[-2] != n - 1
