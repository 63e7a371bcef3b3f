"""``rlfd fit`` as a user runs it: which demonstrations count (--trials / --exclude), the K
rule (--k-rule), the warnings, the held-out table and coverage in the output and in
/model/gmm, and bad option values (one line, exit 2)."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from conftest import make_demos, run_cli, write_demo_csvs, write_profile


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fitcli")
    profile = write_profile(folder / "profile.yaml")
    csvs = write_demo_csvs(folder, make_demos(4, duration=2.0, noise=0.004, seed=3))
    path = folder / "s.h5"
    args = ["record", path, "--profile", profile]
    for csv in csvs:
        args += ["--from-csv", csv]
    done = run_cli(*args)
    assert done.returncode == 0, done.stderr
    return path


def fit_json(path, *args):
    done = run_cli("fit", path, "--k-range", "1:6", "--json", *args)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout), done.stderr


def test_fit_stores_the_rule_scores_and_coverage(session):
    doc, _ = fit_json(session)
    assert doc["k_rule_name"] == "cv" and "leave-one-demonstration-out" in doc["k_rule"]
    rows = doc["bic"]
    assert [r["K"] for r in rows] == [1, 2, 3, 4, 5, 6]
    assert all({"heldout_score", "heldout_score_se", "heldout_coverage"} <= r.keys()
               for r in rows)
    cov = doc["heldout_coverage"]
    assert cov["K"] == doc["K"]
    assert list(cov["per_trial"]) == ["demo_001", "demo_002", "demo_003", "demo_004"]
    assert cov["min"] <= cov["mean"] <= 1.0
    with h5py.File(session, "r") as h5:
        g = h5["model"]["gmm"]
        assert g.attrs["k_rule_name"] == "cv"
        assert list(g.attrs["cv_k"]) == [1, 2, 3, 4, 5, 6]
        scores = np.asarray(g.attrs["cv_score"])
        assert scores.shape == (6, 4)
        np.testing.assert_allclose(g.attrs["cv_mean"], scores.mean(axis=1))
        np.testing.assert_allclose(g.attrs["cv_se"], scores.std(axis=1, ddof=1) / 2)
        assert np.asarray(g.attrs["heldout_coverage"]).shape == (6, 4)
        j = [1, 2, 3, 4, 5, 6].index(doc["K"])
        assert np.mean(g.attrs["heldout_coverage"][j]) == pytest.approx(cov["mean"])
    # inspect shows the same table and coverage, as text and JSON.
    shown = run_cli("inspect", session, "--json")
    assert shown.returncode == 0, shown.stderr
    model = json.loads(shown.stdout)["model"]
    assert model["heldout_coverage"]["per_trial"] == cov["per_trial"]
    assert model["bic"] == rows
    text = run_cli("inspect", session).stdout
    assert "held-out coverage" in text and "held-out score" in text


def test_refit_warns_it_replaces_the_model_and_bic_rule(session):
    doc, err = fit_json(session, "--k-rule", "bic")
    assert doc["k_rule_name"] == "bic"
    assert doc["K"] == min(doc["bic"], key=lambda r: r["bic"])["K"]
    assert doc["replaced"] is not None
    assert f"replaces the current model {doc['replaced']}" in err


def test_trials_and_exclude_choose_the_demonstrations(session):
    doc, err = fit_json(session, "--trials", "demo_001,demo_003,demo_004")
    assert doc["trials"] == ["demo_001", "demo_003", "demo_004"]
    assert "fewer than 3" not in err
    doc, err = fit_json(session, "--exclude", "demo_002,demo_004")
    assert doc["trials"] == ["demo_001", "demo_003"]
    assert "only 2 demonstrations" in err
    with h5py.File(session, "r") as h5:
        assert json.loads(h5["model"]["gmm"].attrs["trials_json"]) == ["demo_001",
                                                                        "demo_003"]


@pytest.mark.parametrize("args,fragment", [
    (["--trials", "demo_001,demo_009"], "--trials: no demonstration demo_009"),
    (["--exclude", "nope"], "--exclude: no demonstration nope"),
    (["--trials", ","], "--trials: ',' names no demonstration"),
    (["--exclude", "demo_001,demo_002,demo_003"], "1 demonstration(s) selected"),
    (["--k-rule", "aic"], "'--k-rule': 'aic' is not one of cv, bic"),
    (["--ends", "flat"], "'--ends': 'flat' is not one of blend, pad, none"),
])
def test_bad_fit_options_exit_2_with_one_line(session, args, fragment):
    done = run_cli("fit", session, *args)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], done.stderr
    assert "Traceback" not in done.stderr
