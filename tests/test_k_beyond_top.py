"""A ``cv`` choice at the top of the candidate range is tested by the rule's own look-ahead
past the top (K = top+1, top+2): that decides the warning and the rule's text, never the
choice. Hand-computed score tables here; on real fits, tests/test_kselection.py checks that
the warning appears exactly when a wider range chooses a larger K."""

from __future__ import annotations

import numpy as np

from rlfd_cli.model.gmm import beyond_top, choose, select_k

K = np.arange(1, 4)
BIC = np.array([3.0, 2.0, 1.0])
TRAIN = np.zeros(3)
#: Five folds whose typical (median) fold gains 1 a step up to the top, K = 3; the MAD of
#: the per-fold gains is 0, so any typical gain beyond 0 beats the noise.
RISING = np.array([[m - 5.0, m, m, m, m + 100.0] for m in (1.0, 2.0, 3.0)])


def _choose(beyond):
    return choose(K, BIC, TRAIN, RISING, np.ones((3, 5)), rule="cv", fixed=None,
                  n_groups=5, rate_hz=25.0, beyond=beyond)


def test_a_top_that_nothing_beyond_beats_is_a_real_stop_and_not_warned():
    # K = 4 and 5 typical gains over K = 3: 0 and -0.5 (never above the noise, 0).
    beyond = np.array([[-2.0, 3.0, 3.0, 3.0, 103.0], [-2.5, 2.5, 2.5, 2.5, 102.5]])
    gain, noise, better = beyond_top(RISING[-1], beyond)
    assert better is None and gain == 0.0 and noise == 0.0
    sel = _choose(beyond)
    assert sel.chosen == 3 and sel.warnings == []
    assert sel.rule.endswith("at the top, K = 4..5 were fitted too and neither beats K = 3")


def test_a_top_that_the_next_k_beats_is_warned_with_the_gain():
    # K = 4 gains 0.25 for the typical fold; the per-fold gains (0.25, 0.25, 0.25, 0.5, 0)
    # have median 0.25 and MAD 0, so noise 0: K = 4 beats the top.
    beyond = np.array([[-1.75, 3.25, 3.25, 3.5, 103.0], [-4.0, 3.1, 3.1, 3.1, 103.0]])
    gain, noise, better = beyond_top(RISING[-1], beyond)
    assert better == 0 and gain == 0.25 and noise == 0.0
    sel = _choose(beyond)
    assert sel.chosen == 3  # the choice stays inside the range asked for
    assert len(sel.warnings) == 1
    assert "K = 4 predicts held-out demonstrations better still (+0.25 nats" in sel.warnings[0]


def test_with_three_folds_the_gain_is_the_mean_against_its_standard_error():
    top = np.array([1.0, 1.0, 1.0])
    # K+1 gains (0.1, 0.2, 0.3): mean 0.2, SE 0.1 / sqrt(3) = 0.0577 -> beats; K+2 not asked.
    gain, noise, better = beyond_top(top, np.array([[1.1, 1.2, 1.3], [1.0, 1.0, 1.0]]))
    assert better == 0 and np.isclose(gain, 0.2) and np.isclose(noise, 0.1 / np.sqrt(3))
    # K+1 gains (0.3, -0.3, 0.0): mean 0, SE 0.3 / sqrt(3): no gain; K+2 the same: a stop.
    flat = np.array([[1.3, 0.7, 1.0], [1.3, 0.7, 1.0]])
    assert beyond_top(top, flat)[2] is None


def test_without_scores_beyond_the_top_the_warning_is_the_old_one():
    sel = _choose(None)
    assert sel.chosen == 3
    assert "larger K kept predicting held-out demonstrations better" in sel.warnings[0]


def _two_clusters_in_time(seed: int, n_demos: int = 3):
    """Each demonstration: 200 samples around t = 0 and 200 around t = 1, the same place
    for all (a two-component mixture in (t, x1, x2))."""
    rng = np.random.default_rng(seed)
    rows, groups = [], []
    for d in range(n_demos):
        for centre in (0.0, 1.0):
            t = centre + 0.05 * rng.standard_normal(200)
            x = np.column_stack([0.1 * centre + 0.002 * rng.standard_normal(200),
                                 0.05 + 0.002 * rng.standard_normal(200)])
            rows.append(np.column_stack([t, x]))
            groups.append(np.full(200, d))
    return np.concatenate(rows), np.concatenate(groups)


def test_select_k_tests_the_top_only_when_the_rule_reaches_it():
    x, g = _two_clusters_in_time(0)
    # 1..2: the rule reaches the top (two real clusters); K = 3, 4 are fitted to test it and
    # do not beat K = 2, so no warning, and the choice is the one of a range 1..6.
    _, sel = select_k(x, [1, 2], groups=g, seed=0, rate_hz=25.0)
    wide = select_k(x, list(range(1, 7)), groups=g, seed=0, rate_hz=25.0)[1]
    assert sel.chosen == 2 == wide.chosen
    assert sel.warnings == [] and "neither beats K = 2" in sel.rule
    assert list(sel.k_values) == [1, 2]  # the table keeps the range asked for
    np.testing.assert_array_equal(sel.cv_score, wide.cv_score[:2])
    # 1..6: a choice below the top fits nothing past the top and says nothing about it.
    assert "were fitted too" not in wide.rule and wide.warnings == []
