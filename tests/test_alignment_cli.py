"""``rlfd fit`` aligns in time by default: the warps stored under /model/warps, their range
in fit's and inspect's text and JSON, the alignment named in /model/gmm, and the other
alignments still available."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

import paced_demos
from conftest import Demo, run_cli, write_csv, write_profile


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    folder = tmp_path_factory.mktemp("aligncli")
    profile = write_profile(folder / "profile.yaml")
    demos = paced_demos.make(4, seed=2, duration=3.0, hesitate_s=(0.3, 0.6))
    args = ["record", folder / "s.h5", "--profile", profile]
    for j, (t, x) in enumerate(zip(demos.times, demos.positions, strict=True)):
        args += ["--from-csv", write_csv(folder / f"demo_{j}.csv", Demo(t[::10], x[::10],
                                                                         None))]
    done = run_cli(*args)
    assert done.returncode == 0, done.stderr
    return folder / "s.h5"


def test_fit_stores_and_reports_the_warps(session):
    done = run_cli("fit", session, "--k-range", "1:6", "--json")
    assert done.returncode == 0, done.stderr
    doc = json.loads(done.stdout)
    assert doc["time_alignment"] == "dtw"
    names = doc["trials"]
    assert list(doc["warps"]) == names
    assert all(0.3 < w["rate_min"] <= w["rate_max"] < 3.1 for w in doc["warps"].values())
    with h5py.File(session, "r") as h5:
        g = h5["model/gmm"]
        assert g.attrs["time_alignment"] == "dtw"
        t_c = float(g.attrs["t_canonical"])
        assert t_c == pytest.approx(float(g.attrs["t_end"]))
        assert h5["model/warps"].attrs["t_canonical"] == pytest.approx(t_c)
        for name in names:
            knots = h5["model/warps"][name][()]
            assert h5["model/warps"][name].attrs["units"] == "s, s"
            assert knots[0, 1] == 0.0 and knots[-1, 1] == pytest.approx(t_c)
            assert np.all(np.diff(knots, axis=0) > 0)
        assert h5["model/schedule/t"][-1] == pytest.approx(t_c, abs=1e-3)
    shown = run_cli("inspect", session, "--json")
    assert shown.returncode == 0, shown.stderr
    assert json.loads(shown.stdout)["model"]["warps"] == doc["warps"]
    text = run_cli("inspect", session)
    assert "time warps onto the canonical" in text.stdout
    for name in names:
        assert f"  {name}: pace " in text.stdout
    verify = run_cli("inspect", session, "--verify")
    assert verify.returncode == 0, verify.stderr


def test_raw_and_normalised_store_no_warps(session):
    for alignment in ("raw", "normalised"):
        done = run_cli("fit", session, "--k", "3", "--time-alignment", alignment, "--json")
        assert done.returncode == 0, done.stderr
        doc = json.loads(done.stdout)
        assert doc["warps"] is None and doc["time_alignment"] == alignment
        with h5py.File(session, "r") as h5:
            assert "warps" not in h5["model"]
            assert h5["model/gmm"].attrs["time_alignment"] == alignment


def test_unknown_alignment_is_one_line_exit_2(session):
    done = run_cli("fit", session, "--time-alignment", "warp")
    assert done.returncode == 2
    assert "--time-alignment" in done.stderr and "dtw, raw, normalised" in done.stderr
    assert "Traceback" not in done.stderr
