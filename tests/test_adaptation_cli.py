"""rlfd adapt, rlfd record --continue-from and rlfd history through the command line, on a
small simulated session chain (3 demonstrations, 2 assisted runs per session)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from conftest import run_cli
from rlfd_cli.control.phase import checked_reference, phase_law
from rlfd_cli.control.tuning import Tuning, apply_tuning
from rlfd_cli.files.adaptation_store import read_adaptation
from rlfd_cli.files.session import read_session
from rlfd_cli.files.verification import verify_session
from sim_helpers import PAPER_PROFILE, SAMPLE_TASK

pytestmark = pytest.mark.slow  # the module's session chain is a record/fit/assist/adapt workflow


def ok(*args, cwd):
    proc = run_cli(*args, cwd=cwd, timeout=300)
    # assist exits 9 when a run touched a wall (the runs are stored)
    assert proc.returncode in ((0, 9) if str(args[0]) == "assist" else (0,)), (args, proc.stderr)
    return proc


@pytest.fixture(scope="module")
def chain(tmp_path_factory):
    """s1: demonstrations, fit, assist, adapt; s2: continued from s1, assist, adapt."""
    folder = tmp_path_factory.mktemp("chain")
    profile = folder / "p.yaml"
    profile.write_text(PAPER_PROFILE.read_text() + "k_floor: 200.0\n")
    ok("record", "s1.h5", "--profile", profile, "--task", SAMPLE_TASK, "--trials", "3",
       "--seed", "1", cwd=folder)
    ok("fit", "s1.h5", cwd=folder)
    shutil.copy(folder / "s1.h5", folder / "fitted.h5")  # for the error cases
    ok("assist", "--unchecked", "s1.h5", "--trials", "2", "--seed", "2", cwd=folder)
    first = ok("adapt", "s1.h5", "--json", cwd=folder)
    ok("record", "s2.h5", "--continue-from", "s1.h5", cwd=folder)
    ok("assist", "--unchecked", "s2.h5", "--trials", "2", "--seed", "3", cwd=folder)
    second = ok("adapt", "s2.h5", cwd=folder)
    return folder, json.loads(first.stdout), second.stdout


@pytest.mark.slow
def test_adapt_stores_a_new_model_version_within_the_bounds(chain):
    folder, first, _ = chain
    assert (first["from_fit_id"], first["new_fit_id"], first["base_fit_id"]) == (
        "fit_001", "fit_002", "fit_001")
    with read_session(folder / "s1.h5") as reader:
        adapted = reader.model()
        learnt = reader.model("model_history/fit_001")
        record = read_adaptation(reader)
        audit = reader.audit()
        assert verify_session(reader) == []
    s_new, s_old = adapted.schedule, learnt.schedule
    for axis in ("t", "n"):
        k, k_learnt = getattr(s_new, f"k_{axis}"), getattr(s_old, f"k_{axis}")
        assert np.all(k <= k_learnt) and np.all(k <= s_old.k_max)
        assert np.all(k >= np.minimum(200.0, k_learnt))  # the profile's k_floor
        np.testing.assert_array_equal(record.arrays[f"k_{axis}_learnt"], k_learnt)
        np.testing.assert_allclose(getattr(s_new, f"c_{axis}"), s_new.tau * k)
    np.testing.assert_array_equal(s_new.mu, s_old.mu)  # only the stiffness changes
    assert record.attrs["k_floor_n_per_m"] == 200.0
    assert audit[-1]["action"] == "adapt" and "fit_001 adapted" in audit[-1]["summary"]
    assert audit[-1]["details"]["runs"] == ["run_001", "run_002"]


def test_continue_from_copies_the_adapted_model_and_assist_uses_it(chain):
    folder, _, second = chain
    with read_session(folder / "s2.h5") as reader:
        attrs = reader.attrs
        runs = [reader.run(n) for n in reader.run_names()]
        record = read_adaptation(reader)
        assert len(reader.trial_names()) == 3  # demonstrations copied
        assert verify_session(reader) == []
    with read_session(folder / "s1.h5") as reader:
        s1_id = reader.attrs["session_id"]
        s1_k_n = reader.model().schedule.k_n
    assert attrs["continued_from_session_id"] == s1_id
    assert attrs["patient_id"] == "P-0001"
    for run in runs:  # the runs of s2 used s1's adapted stiffness
        assert run.attrs["fit_id"] == "fit_002"
        n = run.arrays["k_n"].shape[0]  # each tick read the table at its phase (or clock)
        idx = (np.rint(run.arrays["phase"] / 1e-3).astype(int) if "phase" in run.arrays
               else np.minimum(np.arange(n), s1_k_n.shape[0] - 1))
        np.testing.assert_array_equal(run.arrays["k_n"], s1_k_n[idx])  # then the final hold
    assert "fit_003 adapted from fit_002 (learnt fit_001)" in second
    assert record.attrs["base_fit_id"] == "fit_001"


def test_inspect_shows_the_adaptation(chain):
    folder, _, _ = chain
    text = ok("inspect", "s2.h5", cwd=folder).stdout
    line = next(x for x in text.splitlines() if x.startswith("adapted"))
    assert "fit_003 from fit_002 (learnt fit_001)" in line and "floor 200 N/m" in line
    doc = json.loads(ok("inspect", "s2.h5", "--json", cwd=folder).stdout)
    share = doc["adaptation"]["stiffness_share_of_learnt"]
    assert 0 < share["n"] <= 1 and 0 < share["t"] <= 1
    doc = json.loads(ok("inspect", "fitted.h5", "--json", cwd=folder).stdout)
    assert doc["adaptation"] is None


@pytest.mark.slow
def test_history_lists_the_patient_in_time_order(chain):
    folder, _, _ = chain
    doc = json.loads(ok("history", ".", "--json", cwd=folder).stdout)
    (group,) = doc["patients"]
    files = [s["file"].rsplit("/", 1)[-1] for s in group["sessions"]]
    # fitted.h5 is a copy of s1 before its runs: the same session (id), listed once, as
    # the file with the more changes (s1), and named as a copy
    assert files == ["s1.h5", "s2.h5"]
    assert [(c["file"].rsplit("/", 1)[-1], c["copy_of"].rsplit("/", 1)[-1])
            for c in group["copies"]] == [("fitted.h5", "s1.h5")]
    s2 = group["sessions"][-1]
    assert s2["n_assisted"] == 2 and 0 < s2["assistance_level"] < 1
    assert s2["assisted_success_rate"] in (0.0, 0.5, 1.0)
    assert s2["model_adapted"] is True
    s1 = next(s for s in group["sessions"] if s["file"].endswith("s1.h5"))
    assert s1["assistance_level"] == pytest.approx(1.0)  # s1's runs used the learnt model
    text = ok("history", "s2.h5", "s1.h5", cwd=folder).stdout
    lines = text.splitlines()
    assert lines[0].startswith("patient P-0001 (2 session(s))")
    assert lines.index(next(x for x in lines if "s1.h5" in x)) < lines.index(
        next(x for x in lines if "s2.h5" in x))


def test_history_groups_several_patients(chain, tmp_path):
    folder, _, _ = chain
    (tmp_path / "q.yaml").write_text(PAPER_PROFILE.read_text().replace("P-0001", "P-0002"))
    ok("record", tmp_path / "q.h5", "--profile", tmp_path / "q.yaml", "--task", SAMPLE_TASK,
       "--trials", "1", "--unassisted", cwd=folder)
    text = ok("history", folder / "s1.h5", tmp_path / "q.h5", cwd=folder).stdout
    assert text.splitlines()[0].startswith("2 patients: P-0001, P-0002")
    assert "patient P-0001 (1 session(s))" in text and "patient P-0002 (1 session(s))" in text
    only = json.loads(ok("history", folder / "s1.h5", tmp_path / "q.h5", "--patient",
                         "P-0002", "--json", cwd=folder).stdout)
    assert [g["patient_id"] for g in only["patients"]] == ["P-0002"]


@pytest.mark.parametrize(("args", "fragment"), [
    (["adapt", "fitted.h5"], "no assisted patient runs with the current model fit_001"),
    (["adapt", "absent.h5"], "session file not found"),
    (["record", "s2.h5", "--continue-from", "s1.h5"], "already exists"),
    (["record", "new.h5", "--continue-from", "absent.h5"], "absent.h5"),
    (["record", "new.h5", "--continue-from", "s1.h5", "--profile", "p.yaml"],
     "--continue-from takes the profile"),
    (["history", "absent.h5"], "no such file or folder"),
    (["history", "s1.h5", "--patient", "P-9"], "no session of patient 'P-9'"),
    (["adapt", "s1.h5", "--target-success", "1.5"], "--target-success"),
])
def test_bad_input_exits_2_with_one_line(chain, args, fragment):
    folder, _, _ = chain
    proc = run_cli(*args, cwd=folder)
    assert proc.returncode == 2, proc.stderr
    assert fragment in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert not (folder / "new.h5").exists()


def test_progress_figure_one_page_per_patient_in_time_order(chain):
    from rlfd_cli.report.progress_figure import history_rows, progress_figures
    from rlfd_cli.workflow.history import patient_histories

    folder, _, _ = chain
    (group,) = patient_histories([folder / "s2.h5", folder / "s1.h5"])
    rows = history_rows(group["sessions"])
    single = progress_figures(rows[:1])
    figures = progress_figures([*rows, {**rows[0], "patient_id": "P-0009"}])
    assert single == [] and len(figures) == 1  # one session: no progress to show
    assisted = figures[0].axes[0].lines[0]
    expected = [100 * s["assisted_success_rate"] for s in group["sessions"]]
    np.testing.assert_allclose(assisted.get_ydata(), expected)
    k_line = figures[0].axes[2].lines[0]
    np.testing.assert_allclose(k_line.get_ydata(),
                               [s["assisted_mean_k_n_n_per_m"] for s in group["sessions"]])


@pytest.mark.slow
def test_practise_stores_the_learning_patient_and_the_next_session_resumes_it(chain):
    folder, _, _ = chain
    ok("record", "s3.h5", "--continue-from", "s2.h5", cwd=folder)
    first = json.loads(ok("practise", "s3.h5", "--unchecked", "--trials", "2", "--probes",
                          "1", "--seed", "4", "--json", cwd=folder).stdout)
    assert first["resumed"] is False and first["trials_practised"] == 3
    assert len(first["runs"]) == 2 and len(first["probes"]) == 1
    ok("adapt", "s3.h5", cwd=folder)  # the practice runs are patient runs of the model
    ok("record", "s4.h5", "--continue-from", "s3.h5", cwd=folder)
    second = json.loads(ok("practise", "s4.h5", "--unchecked", "--trials", "1", "--probes",
                           "0", "--seed", "5", "--json", cwd=folder).stdout)
    assert second["resumed"] is True and second["trials_practised"] == 4
    with read_session(folder / "s3.h5") as reader:
        s3 = json.loads(reader.h5["simulated_patient/state_001"][()].decode())
        assert reader.run_attrs("run_001")["person"]["model"] == "learning-patient"
        assert reader.run_attrs("run_001")["wall_floor_factor"] == 1.0  # the floor it ran
        assert reader.trial("alone_001", "unassisted").attrs["source"] == \
            "simulator:learning-patient-alone"
    with read_session(folder / "s4.h5") as reader:
        assert verify_session(reader) == []
        names = sorted(reader.h5["simulated_patient"])
        s4 = json.loads(reader.h5["simulated_patient/state_002"][()].decode())
        run = reader.run("run_001").arrays
        adapted = reader.model().schedule.k_n
        # the stiffness each tick read: at the run's phase (--reference progress, the
        # default) or the clock's tick
        idx = (np.rint(run["phase"] / 1e-3).astype(int) if "phase" in run
               else np.minimum(np.arange(run["k_n"].shape[0]), adapted.shape[0] - 1))
        # and with the wall floor every run has (tests/test_wall_floor.py): the adapted
        # stiffness raised to f_max / clearance where that is higher
        # (its lag counted at the rates the run's reference reads the schedule at)
        reference = checked_reference(reader.run_attrs("run_001"))
        floored = apply_tuning(reader.model().schedule, reader.task(), Tuning(),
                               phase_law(reference)).k_n[idx]
        used, adapted = run["k_n"], adapted[idx]
    assert names == ["state_001", "state_002"]  # s3's state was copied, s4's appended
    # the new session starts from s3's final state after the between-session forgetting
    retention = s3["parameters"]["session_retention"]
    np.testing.assert_allclose(s4["before"]["correction_m"],
                               np.asarray(s3["after"]["correction_m"]) * retention)
    assert s4["before"]["effort"] == s3["after"]["effort"]
    np.testing.assert_array_equal(used, floored)  # s3's adapted model, floored
    assert np.all(used >= adapted) and np.any(used > adapted)  # the floor only raises
