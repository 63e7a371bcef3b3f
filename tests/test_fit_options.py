"""FitOptions refuses, as a library call, what `rlfd fit` refuses (issue 20 item 5): the same
bounds table and choices, the same words, an InputError (exit 2) rather than a ValueError deep
in the fit that the CLI would call an internal error."""

from __future__ import annotations

import math

import pytest

from rlfd_cli.bounds import K_MAX, SEED_MAX
from rlfd_cli.errors import InputError
from rlfd_cli.model.gmm import K_RULES
from rlfd_cli.model.pipeline import ENDS_METHODS, TIME_ALIGNMENTS, FitOptions


@pytest.mark.parametrize("kwargs,words", [
    ({"k": 0}, "--k: 0 is not in the range"),
    ({"k": K_MAX + 1}, f"--k: {K_MAX + 1} is not in the range"),
    ({"seed": -1}, "--seed"),
    ({"seed": SEED_MAX + 1}, "--seed"),
    ({"fit_rate_hz": math.nan}, "--fit-rate: NaN is not a number"),
    ({"fit_rate_hz": math.inf}, "--fit-rate: inf is not a finite number"),
    ({"fit_rate_hz": 0.5}, "--fit-rate"),
    ({"k_rule": "aic"}, "--k-rule: 'aic' is not one of cv, bic"),
    ({"time_alignment": "warp"}, "--time-alignment: 'warp' is not one of dtw, raw, normalised"),
    ({"ends": "flat"}, "--ends: 'flat' is not one of blend, pad, none"),
    ({"k_range": (0, 5)}, "--k-range: 0:5"),
    ({"k_range": (6, 5)}, "--k-range: 6:5"),
    ({"k_range": (1, K_MAX + 1)}, "--k-range"),
])
def test_out_of_bounds_values_are_input_errors(kwargs, words):
    with pytest.raises(InputError) as caught:
        FitOptions(**kwargs)
    assert words in str(caught.value)
    assert caught.value.exit_code == 2


def test_every_choice_and_the_range_ends_are_accepted():
    for rule in K_RULES:
        FitOptions(k_rule=rule)
    for alignment in TIME_ALIGNMENTS:
        FitOptions(time_alignment=alignment)  # type: ignore[arg-type]
    for ends in ENDS_METHODS:
        FitOptions(ends=ends)  # type: ignore[arg-type]
    FitOptions(k=1, seed=0, k_range=(1, 1))
    FitOptions(k=K_MAX, seed=SEED_MAX, k_range=(1, K_MAX))
