"""The task-parameterised model through the product (issue 13): ``fit --task-parameterised``
on demonstrations from several layouts, its storage and validity, ``assist``/``check`` with
``--task NEW.yaml`` reproducing the schedule for NEW, and how inspect and report show the
layouts. Sessions are built once per module with few, short runs; the measured study is in
the README and benchmarks."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from adversarial_helpers import put_array, reseal_open
from conftest import make_demos, run_cli, snapshot, write_demo_csvs, write_profile
from rlfd_cli.control.phase import read_indices
from rlfd_cli.files.layout_store import read_layout
from rlfd_cli.files.session import read_session
from rlfd_cli.files.task import load_task
from rlfd_cli.files.tpgmm_store import reproduce

ROOT = Path(__file__).resolve().parents[1]
LAYOUTS = ROOT / "sample_data" / "layouts"
BASE = LAYOUTS / "two-gaps.yaml"
DEMONSTRATED = [BASE, LAYOUTS / "two-gaps-v01.yaml", LAYOUTS / "two-gaps-v02.yaml"]
NEW = LAYOUTS / "two-gaps-v05.yaml"  # never demonstrated on
OTHER_NEW = LAYOUTS / "two-gaps-v06.yaml"
SAMPLE = ROOT / "sample_data" / "session.h5"  # plain model on the base layout


def ok(*args) -> str:
    done = run_cli(*args)
    # assist exits 9 when a run touched a wall (the runs are stored)
    assert done.returncode in ((0, 9) if str(args[0]) == "assist" else (0,)), done.stderr
    return done.stdout


def refused(code: int, *args) -> str:
    """The command's one-line error (exit ``code``, no traceback)."""
    done = run_cli(*args)
    assert done.returncode == code, (done.stdout, done.stderr)
    errors = [line for line in done.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "Traceback" not in done.stderr, done.stderr
    return errors[0]


@pytest.fixture(scope="module")
def fitted(tmp_path_factory) -> Path:
    """Two demonstrations on each of three layouts, a task-parameterised fit."""
    folder = tmp_path_factory.mktemp("tpgmm")
    profile = write_profile(folder / "profile.yaml")
    path = folder / "s.h5"
    for layout in DEMONSTRATED:
        ok("record", path, "--profile", profile, "--task", layout, "--trials", "2",
           "--seed", "1")
    doc = json.loads(ok("fit", path, "--task-parameterised", "--k-range", "2:6", "--json"))
    assert doc["kind"] == "task-parameterised"
    return path


@pytest.fixture(scope="module")
def assisted(fitted: Path, tmp_path_factory) -> Path:
    """The fitted session after two assist calls on the held-out layout."""
    path = tmp_path_factory.mktemp("tpgmm_assist") / "s.h5"
    shutil.copy(fitted, path)
    ok("assist", "--unchecked", path, "--task", NEW, "--trials", "2")
    ok("assist", "--unchecked", path, "--task", NEW, "--trials", "1", "--seed", "3")
    return path


def copy(src: Path, tmp_path: Path) -> Path:
    path = tmp_path / "s.h5"
    shutil.copy(src, path)
    return path


# -- fit and storage -------------------------------------------------------------------------
@pytest.mark.slow
def test_fit_stores_the_tpgmm_and_its_reproduction_on_the_session_task(fitted: Path) -> None:
    doc = json.loads(ok("inspect", fitted, "--verify", "--json"))
    assert doc["verify"]["ok"], doc["verify"]["problems"]
    model = doc["model"]
    assert model["kind"] == "task-parameterised"
    assert model["frames"] == ["start", "gap:C", "gap:D", "goal"]
    assert len(set(model["fitted_layouts"].values())) == 3
    with read_session(fitted) as reader:
        stored = reader.model()
        tp = stored.tpgmm
        assert tp.model.means.shape == (model["K"], 4, 3)
        assert tp.model.covariances.shape == (model["K"], 4, 3, 3)
        # /model/schedule is the reproduction on /task (the reader checked it; here again).
        task = load_task(BASE).task
        again = reproduce(tp, task, stored.profile, what="base")
        np.testing.assert_allclose(stored.schedule.mu, again.mu, rtol=0, atol=1e-12)
    with h5py.File(fitted, "r", locking=False) as h5:
        g = h5["model/tpgmm"]
        assert g["means"].attrs["units"].startswith("s, frame units")
        assert json.loads(g.attrs["frames_json"])["version"] == g.attrs["frames_version"]


@pytest.mark.slow
def test_tampered_tpgmm_is_refused_by_verify_and_assist(fitted: Path, tmp_path: Path) -> None:
    """A writer that recomputes checksums and seals still cannot change the model without
    /model/gmm and /model/schedule disagreeing with it."""
    path = copy(fitted, tmp_path)
    with h5py.File(path, "r+") as h5:
        means = h5["model/tpgmm/means"][()]
        means[:, 1, 2] += 0.5  # half an opening width along gap C's wall
        put_array(h5, "model/tpgmm/means", means)
        reseal_open(h5)
    done = run_cli("inspect", path, "--verify")
    assert done.returncode == 4, done.stdout + done.stderr
    assert "/model/tpgmm" in done.stdout + done.stderr
    before = snapshot(tmp_path)
    line = refused(4, "assist", path, "--task", NEW, "--trials", "1")
    assert "/model/tpgmm" in line or "does not verify" in line
    assert snapshot(tmp_path) == before


# -- assist and check on a new layout --------------------------------------------------------
@pytest.mark.slow
def test_assist_on_a_new_layout_stores_its_schedule_once(assisted: Path) -> None:
    doc = json.loads(ok("inspect", assisted, "--verify", "--json"))
    assert doc["verify"]["ok"], doc["verify"]["problems"]
    assert [r["layout"] for r in doc["assistance"]] == ["layout_001"] * 3
    (layout,) = doc["run_layouts"]
    assert layout["schedule_source"] == "reproduced" and layout["task_id"] == "two-gaps-v05"
    assert layout["runs"] == ["run_001", "run_002", "run_003"]
    with h5py.File(assisted, "r") as h5:  # an older rlfd must not read them as runs on /task
        assert int(h5.attrs["format_version"]) == 3
    new = load_task(NEW).task
    with read_session(assisted) as reader:
        model = reader.model()
        stored = read_layout(reader, "layout_001")
        expected = reproduce(model.tpgmm, new, model.profile, what="new")
        np.testing.assert_allclose(stored.schedule.mu, expected.mu, rtol=0, atol=1e-12)
        assert np.abs(stored.schedule.mu - model.schedule.mu).max() > 1e-3  # moved gaps
        for name in reader.run_names():
            run = reader.run(name)
            idx = read_indices(run.arrays["t"].shape[0], stored.schedule.t.shape[0],
                               stored.schedule.dt, run.arrays.get("phase"))
            np.testing.assert_allclose(run.arrays["target"], stored.schedule.mu[idx])
            # The measured handle (the simulated robot's position, not the target) goes
            # through each of NEW's openings: within half a width of the gap's centre.
            measured = run.arrays["position"]
            for gap in new.gaps:
                closest = np.linalg.norm(measured - np.array(gap.centre), axis=1).min()
                assert closest < gap.width / 2, (name, gap.name, closest)


@pytest.mark.slow
def test_tampered_layout_schedule_is_an_integrity_error(assisted: Path, tmp_path: Path) -> None:
    """Even a consistent edit (sigma, k = f_max / 3 sigma and c = tau k changed together, so
    every limit rule holds) is refused: the schedule is not the model's reproduction."""
    path = copy(assisted, tmp_path)
    with h5py.File(path, "r+") as h5:
        s = "layouts/layout_001/schedule"
        sigma_n = h5[f"{s}/sigma_n"][()] * 1.5
        f_max, k_max, tau = (float(h5[s].attrs[k]) for k in ("f_max", "k_max", "tau"))
        k_n = np.minimum(f_max / (3 * sigma_n), k_max)
        for name, array in (("sigma_n", sigma_n), ("k_n", k_n), ("c_n", tau * k_n)):
            put_array(h5, f"{s}/{name}", array)
        reseal_open(h5)
    done = run_cli("inspect", path, "--verify")
    assert done.returncode == 4, done.stdout + done.stderr
    assert "/layouts/layout_001/schedule" in done.stdout + done.stderr


@pytest.mark.slow
def test_layouts_in_a_version_2_session_are_an_integrity_error(assisted: Path,
                                                                tmp_path: Path) -> None:
    path = copy(assisted, tmp_path)
    with h5py.File(path, "r+") as h5:
        h5.attrs["format_version"] = 2
        reseal_open(h5)
    done = run_cli("inspect", path, "--verify")
    assert done.returncode == 4, done.stdout + done.stderr
    assert "format_version is 2" in done.stdout + done.stderr


@pytest.mark.slow
def test_check_on_a_new_layout_is_found_by_assist_there(fitted: Path, tmp_path: Path) -> None:
    path = copy(fitted, tmp_path)
    line = refused(8, "assist", path, "--task", NEW, "--trials", "1")
    assert "no check" in line
    ok("check", path, "--task", NEW, "--runs", "6", "--max-collision-probability", "1",
       "--workers", "1")
    # A replay of the check's run 0 uses the schedule the check had (same clearance) and
    # names the layout; the assist below shares that layout group.
    replayed = json.loads(ok("check", path, "--replay", "0", "--json"))
    assert replayed["min_clearance_m"] == pytest.approx(replayed["check_min_clearance_m"],
                                                        abs=1e-9)
    done = run_cli("assist", path, "--task", NEW, "--trials", "1")
    assert done.returncode in (0, 7, 9), done.stderr  # 7/9: a run stopped/collided
    assert "refusing" not in done.stderr
    runs = json.loads(ok("inspect", path, "--json"))["assistance"]
    assert [r["layout"] for r in runs] == ["layout_001", "layout_001"]
    # The check is for NEW's reproduced schedule, not for another layout's.
    refused(8, "assist", path, "--task", OTHER_NEW, "--trials", "1")
    # --tune searches on the reproduced schedule too and stores what passed.
    done = run_cli("check", path, "--task", OTHER_NEW, "--tune", "--runs", "4",
                   "--max-collision-probability", "1", "--workers", "1", "--json")
    assert done.returncode == 0, done.stderr
    doc = json.loads(done.stdout)
    assert doc["tune"]["found"] and doc["task_id"] == "two-gaps-v06"
    done = run_cli("assist", path, "--task", OTHER_NEW, "--trials", "1")
    assert done.returncode in (0, 7, 9), done.stderr


@pytest.mark.slow
def test_incompatible_layout_is_refused_with_one_line(fitted: Path, tmp_path: Path) -> None:
    path = copy(fitted, tmp_path)
    text = NEW.read_text(encoding="utf-8").replace('name: "D"', 'name: "E"')
    assert 'name: "E"' in text
    other = tmp_path / "renamed.yaml"
    other.write_text(text, encoding="utf-8")
    before = snapshot(tmp_path)
    for command in ("assist", "check"):
        line = refused(2, command, path, "--task", other, "--runs" if command == "check"
                       else "--trials", "2")
        assert "renamed.yaml" in line and "gap:E" in line
    assert snapshot(tmp_path) == before


# -- plain models and refusals ---------------------------------------------------------------
@pytest.mark.slow
def test_plain_model_on_another_layout_keeps_its_schedule(tmp_path: Path) -> None:
    """Baseline (a): a plain model's --task moves the walls, not the schedule."""
    path = copy(SAMPLE, tmp_path)
    done = run_cli("assist", "--unchecked", path, "--task", NEW, "--trials", "1")
    assert done.returncode in (0, 7, 9), done.stderr
    assert "plain model" in done.stderr and "unchanged" in done.stderr
    with read_session(path) as reader:
        model = reader.model()
        run = reader.run(reader.run_names()[-1])
        idx = read_indices(run.arrays["t"].shape[0], model.schedule.t.shape[0],
                           model.schedule.dt, run.arrays.get("phase"))
        np.testing.assert_allclose(run.arrays["target"], model.schedule.mu[idx])
        layout = read_layout(reader, run.attrs["layout"])
        assert layout.schedule is None and layout.attrs["schedule_source"] == "model"
        assert layout.task == load_task(NEW).task
    assert json.loads(ok("inspect", path, "--verify", "--json"))["verify"]["ok"]


def test_fit_without_each_demonstrations_task_is_refused(tmp_path: Path) -> None:
    profile = write_profile(tmp_path / "profile.yaml")
    csvs = write_demo_csvs(tmp_path / "csv", make_demos(3, duration=2.0, seed=2))
    path = tmp_path / "s.h5"
    args = ["record", path, "--profile", profile]
    for csv in csvs:
        args += ["--from-csv", csv]
    ok(*args)
    before = snapshot(tmp_path)
    line = refused(2, "fit", path, "--task-parameterised")
    assert "--task-parameterised" in line and "task" in line
    assert snapshot(tmp_path) == before


# -- the single-layout case ------------------------------------------------------------------
@pytest.mark.slow
def test_single_layout_tpgmm_reproduces_the_plain_model(tmp_path: Path) -> None:
    """With every demonstration on one layout (the sample session's five) the TP-GMM's
    schedule there is the plain model's, K chosen by the same rule, within the tolerance the
    numerics state (tests/test_tpgmm.py: round-off)."""
    from test_tpgmm import MU_TOL_M, SIGMA_RTOL

    plain = copy(SAMPLE, tmp_path)
    tp = tmp_path / "tp.h5"
    shutil.copy(plain, tp)
    # Over raw time: with DTW the TP fit's K choice aligns over all demonstrations, not
    # within each fold as the plain fit does (left open in issue 18's note). GMR's band: the
    # TP model's is made from its frames' GMMs.
    k_plain = json.loads(ok("fit", plain, "--time-alignment", "raw", "--band", "gmr",
                            "--json"))["K"]
    assert json.loads(ok("fit", tp, "--task-parameterised", "--time-alignment", "raw",
                         "--json"))["K"] == k_plain
    with read_session(plain) as a, read_session(tp) as b:
        sa, sb = a.model().schedule, b.model().schedule
        assert a.model().tpgmm is None and b.model().tpgmm is not None
    np.testing.assert_array_equal(sb.t, sa.t)
    assert np.abs(sb.mu - sa.mu).max() <= MU_TOL_M
    for name in ("sigma_t", "sigma_n", "k_t", "k_n"):
        np.testing.assert_allclose(getattr(sb, name), getattr(sa, name), rtol=SIGMA_RTOL)


# -- report ----------------------------------------------------------------------------------
@pytest.mark.slow
def test_report_draws_fig8_on_each_layout_used(assisted: Path, tmp_path: Path) -> None:
    from pdf_tools import pdf_text

    out = tmp_path / "out"
    ok("report", assisted, "--out", out, "--workers", "1")
    doc = json.loads((out / "s.json").read_text(encoding="utf-8"))
    assert [r["layout"] for r in doc["assisted"]] == ["layout_001"] * 3
    assert doc["run_layouts"][0]["name"] == "layout_001"
    assert doc["model"]["kind"] == "task-parameterised"
    text = pdf_text(out / "s.pdf")
    assert "On layout layout_001 (task two-gaps-v05" in text
    assert text.count("Fig. 8") >= 2
    # Fig. 7 draws only the demonstrations made on /task over its walls, and says so
    assert "4 of the 6 demonstrations were made on" in " ".join(text.split())


@pytest.mark.slow
def test_plain_fit_over_several_layouts_says_what_it_averages(fitted: Path,
                                                               tmp_path: Path) -> None:
    path = copy(fitted, tmp_path)
    done = run_cli("fit", path, "--k", "3")
    assert done.returncode == 0, done.stderr
    assert "made on 3 layouts" in done.stderr and "--task-parameterised" in done.stderr
    one = run_cli("fit", path, "--k", "3", "--trials", "demo_001,demo_002")
    assert one.returncode == 0, one.stderr
    assert "layouts" not in one.stderr
