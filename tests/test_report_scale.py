"""The report at clinic scale (issue 22 item 8): Fig. 9 draws a bounded number of runs
whatever the session holds, spread over the runs by RMS deviation, the median always among
them; tables are drawn as plain text (their cells read back from the PDF)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rlfd_cli.report.tables import draw_table
from rlfd_cli.workflow.drawn import MAX_DRAWN_RUNS, median_index, runs_to_draw


@given(st.lists(st.one_of(st.none(), st.floats(0.0, 0.1)), min_size=0, max_size=300),
       st.integers(3, 60))
def test_runs_to_draw_is_bounded_spread_and_holds_the_median(rms, cap):
    picked = runs_to_draw(rms, cap)
    assert picked == sorted(set(picked)) and all(0 <= i < len(rms) for i in picked)
    if len(rms) <= cap:
        assert picked == list(range(len(rms)))
        return
    assert len(picked) <= cap
    median = median_index(rms)
    if median is not None:
        finite = [i for i, v in enumerate(rms) if v is not None]
        assert median in picked
        assert min(rms[i] for i in finite) == min(rms[i] for i in picked if rms[i] is not None)
    # the most deviating run (or a run without an RMS, sorted last) is drawn
    last = max(range(len(rms)), key=lambda i: (rms[i] is None, rms[i] or 0.0))
    assert rms[last] == rms[max(picked, key=lambda i: (rms[i] is None, rms[i] or 0.0))]


def test_a_thousand_runs_draw_at_most_the_cap():
    rms = list(np.random.default_rng(0).uniform(0.001, 0.03, 1000))
    picked = runs_to_draw(rms)
    assert len(picked) <= MAX_DRAWN_RUNS
    ranks = np.argsort(np.argsort(rms))[picked]  # spread over the order of RMS
    assert ranks.min() == 0 and ranks.max() == 999
    assert np.diff(np.sort(ranks)).max() <= 2 * 1000 / (MAX_DRAWN_RUNS - 1)


def test_the_table_draws_every_cell_as_text_at_its_column(tmp_path):
    from pdf_tools import pdf_text

    fig = plt.figure(figsize=(8, 4))
    rows = [["demo_001", "yes", "1.5"], ["run_002", "no", "-"]]
    bottom = draw_table(fig, 0.05, 0.9, 0.9, ["Trial", "Reached B", "Final [mm]"], rows,
                        [1, 1, 2])
    assert bottom == pytest.approx(0.9 - 0.024 * (2 + 1.6))
    texts = {t.get_text(): t for ax in fig.axes for t in ax.texts}
    assert set(texts) == {"Trial", "Reached B", "Final [mm]", *(c for row in rows for c in row)}
    # column centres at the share of the widths: 1/8, 3/8, 3/4 of the table
    for name, x in (("Trial", 0.125), ("yes", 0.375), ("1.5", 0.75)):
        assert texts[name].get_position()[0] == pytest.approx(x)
    path = tmp_path / "t.pdf"
    fig.savefig(path)
    plt.close(fig)
    text = pdf_text(path)
    assert "demo_001" in text and "Final [mm]" in text


# -- where the data came from: runs over the robot link are not "always simulated" -------------
def _trial(source: str, **attrs):
    from rlfd_cli.files.records import TrialRecord

    return TrialRecord("demo_001", "demonstrations", np.zeros(2), np.zeros((2, 2)), None,
                       {"source": source, **attrs})


def _run(**attrs):
    from rlfd_cli.files.records import RunRecord

    return RunRecord("run_001", {}, attrs)


def test_runs_over_the_robot_link_count_as_measured_and_name_the_link():
    from rlfd_cli.workflow.conditions import data_origin

    link = "udp://127.0.0.1:9870"
    origin = data_origin([_trial("simulator:therapist-patient")],
                         [_run(backend=link), _run()])
    assert (origin["simulated"], origin["measured_runs"], origin["simulated_runs"]) == (
        False, 1, 1)
    text = origin["statement"]
    assert text.startswith("Mixed data: 1 run(s) over the robot link (measured); 1 trial(s) "
                           "SIMULATED; 1 run(s) SIMULATED")
    assert "all 1 run" not in text and f"Robot link: {link}" in text
    assert "robot-emulator" in text  # what answered the link is not known


def test_trials_recorded_over_the_link_are_measured_not_imported():
    from rlfd_cli.workflow.conditions import data_origin

    link = "udp://10.0.0.2:9870"
    origin = data_origin([_trial("simulator:therapist-patient", backend=link),
                          _trial("csv:a.csv")], [])
    assert origin["simulated"] is False and origin["measured_trials"] == 2
    assert origin["statement"] == (
        "Measured data: 1 trial(s) imported from recordings (measured); 1 trial(s) recorded "
        f"over the robot link (measured). Robot link: {link} (a robot, or rlfd "
        "robot-emulator: rlfd cannot tell which answered).")


def test_all_simulated_says_so():
    from rlfd_cli.workflow.conditions import data_origin

    origin = data_origin([_trial("simulator:therapist-patient")], [_run()])
    assert origin["simulated"] is True and "no person was measured" in origin["statement"]


def test_a_zero_limit_reads_none_allowed():
    from rlfd_cli.report.verdict import allowed_phrase

    assert allowed_phrase(0.0) == "none allowed"
    assert allowed_phrase(0.01) == "allowed at most 1.0 %"
    assert allowed_phrase(None) == "allowed at most -"


# -- the planar Mahalanobis distance in closed form equals the eigendecomposition ------------
@given(st.integers(0, 10_000))
def test_the_2d_mahalanobis_closed_form_equals_eigh(seed):
    from rlfd_cli.metrics.core import SIGMA_ABS_FLOOR_M2, SIGMA_REL_FLOOR, mahalanobis_distance

    rng = np.random.default_rng(seed)
    n = 50
    root = rng.normal(size=(n, 2, 2)) * 10.0 ** rng.uniform(-4, -1, size=(n, 1, 1))
    sigma = root @ np.swapaxes(root, 1, 2)
    sigma[::7] = np.outer([1.0, 2.0], [1.0, 2.0]) * 1e-6  # singular: variance on one line
    sigma[::11] = 0.0  # no variance at all
    d = rng.normal(size=(n, 2)) * 1e-3
    s = 0.5 * (sigma + np.swapaxes(sigma, 1, 2))
    eigval, eigvec = np.linalg.eigh(s)
    eigval = np.maximum(eigval, np.maximum(SIGMA_REL_FLOOR * eigval[:, -1:], SIGMA_ABS_FLOOR_M2))
    want = np.sqrt(np.sum(np.einsum("nij,ni->nj", eigvec, d) ** 2 / eigval, axis=-1))
    got = mahalanobis_distance(d, sigma)
    # Neither method knows the smaller eigenvalue better than eps * |Sigma| (Weyl: a
    # backward-stable method's rounding moves each eigenvalue by at most that), a relative
    # error of eps * cond(Sigma) on it and of eps * cond / 2 on the distance, in each method.
    # So the two agree to 1e-6 plus 8 eps cond (over seeds 0-10000 the largest gap was
    # 2.0 eps cond; with 1e-6 alone, 3 seeds failed: a matrix of cond 6e10 differed by 3e-6).
    cond = eigval[:, -1] / eigval[:, 0]
    tolerance = 1e-6 + 8 * np.finfo(float).eps * cond
    assert np.all(np.abs(got - want) <= tolerance * want), (got, want, cond)
    assert np.all(mahalanobis_distance(np.zeros((n, 2)), sigma) == 0.0)


# -- Fig. 9's caption: the oscillation's frequency, not the movement's -------------------------
@pytest.mark.parametrize("tremor_hz", [3.0, 4.6, 5.8, 9.0])
def test_the_dominant_oscillation_is_the_tremor_under_a_larger_slow_swing(tremor_hz):
    """v_N of a reach: a slow swing (1.2 Hz, 50 mm/s, ten times the tremor, as the gap
    transients of a long run) plus a 5 mm/s tremor; sampled as Fig. 9 draws (~94 Hz)."""
    from rlfd_cli.report.figure_pages import dominant_oscillation_hz

    dt = 16.0 / 1500
    t = np.arange(1500) * dt
    v = 0.05 * np.sin(2 * np.pi * 1.2 * t) * np.exp(-((t - 6.5) / 1.5) ** 2) \
        + 0.005 * np.sin(2 * np.pi * tremor_hz * t)
    assert dominant_oscillation_hz(v, dt) == pytest.approx(tremor_hz, abs=0.15)
    # and under a sudden jump of the speed across the path (a gap's turn: 100 mm/s for
    # 0.8 s), which has power at every frequency but in a few segments only
    jump = 0.1 * ((t > 6.0) & (t < 6.8))
    assert dominant_oscillation_hz(v + jump, dt) == pytest.approx(tremor_hz, abs=0.15)


def test_no_oscillation_frequency_from_too_short_a_record():
    from rlfd_cli.report.figure_pages import dominant_oscillation_hz

    assert dominant_oscillation_hz(np.zeros(400), 0.01) is None  # 4 s: under 2 x 2 s + 1 s
