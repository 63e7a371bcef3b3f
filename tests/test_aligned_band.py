"""``rlfd fit --band aligned``: the schedule's mean and band from the aligned demonstrations
(rlfd_cli.model.aligned_band), checked against hand computations, against the truth of
paced and hesitating demonstrations (issue 18's "faithful in space": mean path within 2 mm
of the true curve, sigma_n at the pinch within 1.5x its true spread), and through the CLI."""

from __future__ import annotations

import json
import math
from pathlib import Path

import h5py
import numpy as np
import pytest

import paced_demos
from conftest import run_cli
from rlfd_cli.model.aligned_band import (
    COVARIANCE_FLOOR,
    H_GRID,
    choose_width,
    kernel_smooth,
    mean_log_density,
    moments,
)

ROOT = Path(__file__).resolve().parents[1]
PROFILE = ROOT / "profiles" / "paper.yaml"
TASK = ROOT / "sample_data" / "task_two_gaps.yaml"


def test_kernel_smooth_by_hand() -> None:
    values = np.array([0.0, 0.0, 1.0, 0.0, 0.0])
    assert np.array_equal(kernel_smooth(values, 1.0, 0.0), values)
    got = kernel_smooth(values, 1.0, 1.0)
    for i in range(5):  # every instant: the in-range kernel weights, renormalised
        w = {j: math.exp(-0.5 * (j - i) ** 2) for j in range(5)}
        assert got[i] == pytest.approx(w[2] / sum(w.values()), rel=1e-12)
    # a constant stays constant to the ends; a ramp stays a ramp away from them
    assert np.allclose(kernel_smooth(np.full((50, 2, 2), 3.0), 0.04, 0.2), 3.0)
    ramp = np.arange(100) * 0.5
    inner = slice(25, 75)  # beyond 4 h = 20 instants from each end
    assert np.allclose(kernel_smooth(ramp, 0.04, 0.2)[inner], ramp[inner])


def test_moments_and_density_by_hand() -> None:
    a = 2e-3
    x = np.zeros((3, 4, 2))
    x[0] += a
    x[1] -= a  # trials at +a, -a and 0 on both axes
    m, cov = moments(x, 0.04, 0.0)
    assert np.allclose(m, 0.0)
    want = (a * a + a * a) / 2  # sample covariance, ddof 1, of +a, -a, 0
    assert np.allclose(cov[:, 0, 0], want + COVARIANCE_FLOOR)
    assert np.allclose(cov[:, 0, 1], want)  # the two axes move together here
    point = np.array([[1e-3, -5e-4]])
    c = np.array([[[4e-6, 1e-6], [1e-6, 9e-6]]])
    det = 4e-6 * 9e-6 - 1e-12
    inv = np.array([[9e-6, -1e-6], [-1e-6, 4e-6]]) / det
    quad = point[0] @ inv @ point[0]
    expect = -0.5 * quad - 0.5 * math.log(det) - math.log(2 * math.pi)
    assert mean_log_density(point, np.zeros((1, 2)), c) == pytest.approx(expect, rel=1e-12)


def test_held_out_width_keeps_a_narrow_dip() -> None:
    """Trials whose spread dips to a tenth for 0.3 s: the widest kernel blurs the dip and
    scores worse on held-out trials than a narrow one, so it is not chosen."""
    g = np.arange(0, 10, 0.04)
    sd = 5e-3 - 4.5e-3 * np.exp(-0.5 * ((g - 5.0) / 0.15) ** 2)
    a = np.random.default_rng(3).standard_normal((6, 2))
    x = a[:, None, :] * sd[None, :, None] + np.column_stack([g * 0.03, g * 0.0])[None]
    choice = choose_width([x] * 6, 0.04)
    assert set(choice.scores) == set(H_GRID)
    assert choice.h_s < 0.4
    assert np.median(choice.scores[choice.h_s]) > np.median(choice.scores[0.8])


@pytest.mark.slow
@pytest.mark.parametrize("shape", ["arc", "hook"])
def test_aligned_band_is_faithful_in_space_where_gmr_is_not(shape: str) -> None:
    from rlfd_cli.model.pipeline import FitOptions, fit_demonstrations

    demos = paced_demos.make(5, shape=shape, seed=0)
    kw = {"f_max": 10.0, "k_max": 1800.0, "tau": 0.15}
    aligned = fit_demonstrations(demos.times, demos.positions, **kw,
                                 options=FitOptions(band="aligned"))
    dist, ratio = paced_demos.fidelity(aligned.schedule, demos)
    assert dist <= 2e-3 and ratio <= 1.5, (dist, ratio)
    assert aligned.band is not None and aligned.band.h_s in H_GRID
    default = fit_demonstrations(demos.times, demos.positions, **kw, options=FitOptions())
    assert default.band == aligned.band and default.band_method == "aligned"
    np.testing.assert_array_equal(default.schedule.mu, aligned.schedule.mu)
    gmr = fit_demonstrations(demos.times, demos.positions, **kw,
                             options=FitOptions(band="gmr"))
    assert gmr.band is None and gmr.band_method == "gmr"
    assert gmr.gmm.n_components == aligned.gmm.n_components  # the GMM is fitted either way
    gmr_dist, gmr_ratio = paced_demos.fidelity(gmr.schedule, demos)
    assert gmr_dist > 2e-3 or gmr_ratio > 1.5, (gmr_dist, gmr_ratio)


@pytest.mark.slow
def test_fit_band_aligned_is_stored_and_named(tmp_path: Path) -> None:
    session = tmp_path / "S.h5"
    done = run_cli("record", session, "--profile", PROFILE, "--task", TASK, "--trials", "3",
                   "--seed", "4", "-q")
    assert done.returncode == 0, done.stderr
    quiet = run_cli("fit", session, "--band", "gmr", "-q")
    assert quiet.returncode == 0, quiet.stderr
    assert "K = " in quiet.stdout and "BIC" not in quiet.stdout  # -q: the result only
    with h5py.File(session, "r") as h5:
        gmr_mu = h5["model/schedule/mu"][()]
        assert h5["model/gmm"].attrs["band"] == "gmr"
        assert "band_kernel_width_s" not in h5["model/gmm"].attrs
    done = run_cli("fit", session, "--json")  # the default: aligned, from 3 demonstrations
    assert done.returncode == 0, done.stderr
    doc = json.loads(done.stdout)
    assert doc["band"]["method"] == "aligned" and doc["band"]["kernel_width_s"] in H_GRID
    assert doc["band"]["asked"] is None
    coverage = doc["band"]["heldout_coverage"]
    assert list(coverage) == doc["trials"] and all(0.0 <= v <= 1.0 for v in coverage.values())
    with h5py.File(session, "r") as h5:
        attrs = dict(h5["model/gmm"].attrs)
        mu = h5["model/schedule/mu"][()]
    assert attrs["band"] == "aligned" and attrs["band_kernel_width_s"] in H_GRID
    assert json.loads(attrs["band_heldout_coverage_json"]) == list(coverage.values())
    assert mu.shape == gmr_mu.shape and not np.array_equal(mu, gmr_mu)
    assert run_cli("inspect", session, "--verify", "-q").returncode == 0
    shown = run_cli("inspect", session)
    assert "band: the aligned demonstrations' own mean" in shown.stdout
    refused = run_cli("fit", session, "--band", "aligned", "--task-parameterised")
    assert refused.returncode == 2 and "plain model" in refused.stderr
    two = run_cli("fit", session, "--band", "aligned", "--trials", "demo_001,demo_002")
    assert two.returncode == 2, two.stderr  # one line naming the session and the option
    assert two.stderr.strip().splitlines() == [
        f"error: {session}: --band aligned needs at least 3 demonstrations (the band is "
        "their own spread, and its width is chosen on held-out ones); without --band, fewer "
        "get GMR's band"]
    tp = run_cli("fit", session, "--task-parameterised", "--json")  # default: GMR's band
    assert tp.returncode == 0, tp.stderr
    assert json.loads(tp.stdout)["band"]["method"] == "gmr"
    with h5py.File(session, "r") as h5:
        assert h5["model/gmm"].attrs["band"] == "gmr"


def test_default_band_needs_three_aligned_demonstrations() -> None:
    """Two demonstrations, or raw time, get GMR's band by default; asked for with two, the
    aligned one is refused."""
    from rlfd_cli.errors import InputError
    from rlfd_cli.model.pipeline import FitOptions, band_method, fit_demonstrations

    assert band_method(None, 2) == "gmr" and band_method(None, 3) == "aligned"
    assert band_method("gmr", 8) == "gmr" and band_method("aligned", 2) == "aligned"
    assert band_method(None, 5, "raw") == "gmr" and band_method(None, 5, "normalised") == \
        "aligned" and band_method("aligned", 5, "raw") == "aligned"
    demos = paced_demos.make(2, shape="arc", seed=0)
    kw = {"f_max": 10.0, "k_max": 1800.0, "tau": 0.15}
    fit = fit_demonstrations(demos.times, demos.positions, **kw, options=FitOptions(k=3))
    assert fit.band is None and fit.band_method == "gmr"
    with pytest.raises(InputError, match="at least 3 demonstrations"):
        fit_demonstrations(demos.times, demos.positions, **kw,
                           options=FitOptions(k=3, band="aligned"))


def test_held_out_coverage_by_hand() -> None:
    """Three demonstrations held still at x = -1, +1 and +10 cm. Left out, each is scored
    against the other two's mean and sample variance (ddof 1): the first d^2 = 6.5^2 / 40.5
    = 1.04 and the second 5.5^2 / 60.5 = 0.5 (inside 3 sigma), the third 10^2 / 2 = 50
    (outside): coverage 1, 1, 0 whatever the width (the moments are constant in time)."""
    s = 1e-2
    x = np.zeros((3, 50, 2))
    x[:, :, 0] = np.array([-s, s, 10 * s])[:, None]
    choice = choose_width([x] * 3, 0.04)
    assert choice.coverage == [1.0, 1.0, 0.0]
