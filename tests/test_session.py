"""HDF5 sessions: exact round trips, checksums, the audit log and its hash chain, append-only
trials, model history, foreign files, the single-writer lock and atomic commits."""

from __future__ import annotations

import getpass
import json
from datetime import UTC, datetime, timedelta
from pathlib import Path

import h5py
import numpy as np
import pytest

from conftest import (
    corrupt_message,
    file_bytes,
    flip_byte,
    make_demos,
    run_cli,
    write_demo_csvs,
    write_profile,
)
from rlfd_cli import __version__
from rlfd_cli.errors import ExitCode, InputError, IntegrityError, SessionInUseError
from rlfd_cli.files.profile import load_profile
from rlfd_cli.files.sealing import array_digest, seal, text_digest
from rlfd_cli.files.session import read_session
from rlfd_cli.files.session_store import SessionWriter
from rlfd_cli.files.spec import (
    CREATED_VERSION,
    DEMONSTRATIONS,
    FORMAT,
    FORMAT_VERSION,
    RUN_UNITS,
    SCHEDULE_UNITS,
)
from rlfd_cli.files.verification import verify_session
from rlfd_cli.files.writer import add_run, add_trial, write_model
from rlfd_cli.files.writer import write_profile as store_profile
from rlfd_cli.model.gmm import GaussianMixture, KSelection
from rlfd_cli.model.pipeline import FitOptions
from rlfd_cli.model.schedule import build_schedule
from rlfd_cli.workflow.fitting import fit_session
from rlfd_cli.workflow.importing import import_csv_trials

ARGV = ["rlfd", "test", "--flag", "välue with spaces"]


def utc(text: str) -> datetime:
    assert text.endswith("Z"), text
    return datetime.fromisoformat(text.replace("Z", "+00:00"))


@pytest.fixture
def session(tmp_path: Path) -> Path:
    """A session with three imported demonstrations (no model)."""
    profile = load_profile(write_profile(tmp_path / "profile.yaml"))
    csvs = write_demo_csvs(tmp_path / "csv", make_demos(3, duration=2.0))
    path = tmp_path / "s.h5"
    import_csv_trials(path, csvs, profile, ["rlfd", "record", str(path)])
    return path


def hand_model():
    weights = np.array([0.25, 0.75])
    means = np.array([[0.5, 0.01, 0.02], [1.5, 0.11, 0.04]])
    covs = np.array([np.diag([0.1, 1e-4, 2e-4]), np.diag([0.2, 3e-4, 1e-4])])
    covs[1, 0, 1] = covs[1, 1, 0] = 0.003
    gmm = GaussianMixture(weights, means, covs)
    sel = KSelection(np.array([1, 2, 3]), np.array([10.5, -3.25, 1.0]), 2, "a rule")
    sched = build_schedule(gmm, t_end=2.0, f_max=10.0, k_max=1800.0, tau=0.15)
    return gmm, sel, sched


# -- round trips -----------------------------------------------------------------------------
def test_trials_round_trip_exactly(tmp_path):
    path = tmp_path / "r.h5"
    demos = make_demos(2, duration=0.5, with_force=True)
    no_force = make_demos(1, duration=0.7, seed=5)[0]
    with SessionWriter(path, ARGV) as w, w.change("record", "two", patient_id="P1") as h5:
        names = [add_trial(h5, DEMONSTRATIONS, d.t, d.position, d.force, {"source": "x"})
                 for d in demos]
        names.append(add_trial(h5, DEMONSTRATIONS, no_force.t, no_force.position, None,
                               {"note": "ü", "tags": ["a", "b"]}))
    assert names == ["demo_001", "demo_002", "demo_003"]
    with read_session(path) as r:
        assert r.trial_names() == names
        for d, name in zip(demos, names, strict=False):
            tr = r.trial(name)
            np.testing.assert_array_equal(tr.t, d.t)
            np.testing.assert_array_equal(tr.position, d.position)
            np.testing.assert_array_equal(tr.force, d.force)
            assert tr.t.dtype == np.float64 and tr.attrs["source"] == "x"
        tr = r.trial("demo_003")
        assert tr.force is None
        np.testing.assert_array_equal(tr.position, no_force.position)
        assert tr.attrs["note"] == "ü" and tr.attrs["tags"] == ["a", "b"]
        assert tr.attrs["n_samples"] == 71
        assert r.attrs["format"] == FORMAT and r.attrs["format_version"] == CREATED_VERSION
        assert r.attrs["patient_id"] == "P1"
        h5 = r.h5
        assert h5["demonstrations/demo_001/t"].attrs["units"] == "s"
        assert h5["demonstrations/demo_001/position"].attrs["units"] == "m"
        assert h5["demonstrations/demo_001/force"].attrs["units"] == "N"
        # The stored checksum is the sha256 of "<dtype>|<shape>|" and the little-endian bytes
        # (docs/session-format.md), computed here anew.
        import hashlib
        raw = np.ascontiguousarray(demos[0].position, dtype="<f8").tobytes()
        head = f"<f8|{demos[0].position.shape}|".encode()
        assert (h5["demonstrations/demo_001/position"].attrs["sha256"]
                == hashlib.sha256(head + raw).hexdigest())


def test_model_and_run_round_trip_exactly(session):
    gmm, sel, sched = hand_model()
    loaded = load_profile(session.parent / "profile.yaml")
    run_arrays = {k: np.random.default_rng(1).normal(size=(50, 2) if k not in ("t", "k_t", "k_n")
                                                    else (50,)) for k in RUN_UNITS}
    run_arrays["t"] = np.arange(50) * 1e-3  # a run's ticks (the reader checks they increase)
    with SessionWriter(session, ARGV) as w, w.change("fit", "hand model") as h5:
        fit_id = write_model(h5, gmm, sel, sched, {"trials": ["demo_001"], "seed": 7},
                             loaded.profile, loaded.text, loaded.source)
        run = add_run(h5, run_arrays, {"mode": "patient", "success": True, "run_index": 0,
                                       "stop_reason": "none", "fit_id": "fit_001"})
    assert fit_id == "fit_001" and run == "run_001"
    with read_session(session) as r:
        m = r.model()
        np.testing.assert_array_equal(m.gmm.weights, gmm.weights)
        np.testing.assert_array_equal(m.gmm.means, gmm.means)
        np.testing.assert_array_equal(m.gmm.covariances, gmm.covariances)
        np.testing.assert_array_equal(m.selection.k_values, sel.k_values)
        np.testing.assert_array_equal(m.selection.bic, sel.bic)
        assert (m.selection.chosen, m.selection.rule) == (2, "a rule")
        for name in SCHEDULE_UNITS:
            np.testing.assert_array_equal(getattr(m.schedule, name), getattr(sched, name))
            assert r.h5[f"model/schedule/{name}"].attrs["units"] == SCHEDULE_UNITS[name]
        assert (m.schedule.f_max, m.schedule.k_max, m.schedule.tau) == (10.0, 1800.0, 0.15)
        assert m.attrs["fit_id"] == "fit_001" and m.attrs["trials"] == ["demo_001"]
        assert m.attrs["seed"] == 7
        assert m.profile_yaml == loaded.text
        stored = r.run("run_001")
        for k, v in run_arrays.items():
            np.testing.assert_array_equal(stored.arrays[k], v)
        assert stored.attrs["mode"] == "patient" and bool(stored.attrs["success"]) is True
        assert verify_session(r) == []


def test_profile_snapshot_is_stored(session):
    with read_session(session) as r:
        profile, text, attrs = r.profile()
    assert text == (session.parent / "profile.yaml").read_text()
    assert (profile.patient_id, profile.f_max, profile.k_max, profile.tau) == (
        "P-0001", 10.0, 1800.0, 0.15)
    assert attrs["units"] == {"f_max": "N", "k_max": "N/m", "tau": "s"}


# -- checksums -------------------------------------------------------------------------------
@pytest.mark.parametrize("dataset", ["demonstrations/demo_002/position",
                                     "demonstrations/demo_001/t"])
def test_flipped_trial_byte_is_detected(session, dataset):
    flip_byte(session, dataset)
    with read_session(session) as r:
        with pytest.raises(IntegrityError) as info:
            r.trials()
        assert str(info.value).split(": ", 1)[1].startswith(corrupt_message(dataset))
        assert str(session) in str(info.value)
        problems = verify_session(r)
    assert len(problems) == 1 and f"/{dataset}" in problems[0]


def test_flipped_model_byte_is_detected_and_cli_verify_exits_4(session):
    gmm, sel, sched = hand_model()
    loaded = load_profile(session.parent / "profile.yaml")
    with SessionWriter(session, ARGV) as w, w.change("fit", "m") as h5:
        write_model(h5, gmm, sel, sched, {}, loaded.profile, loaded.text, loaded.source)
    flip_byte(session, "model/schedule/k_n", at=8 * 700 + 3)
    with read_session(session) as r, pytest.raises(IntegrityError):
        r.model()
    before = file_bytes(session)
    proc = run_cli("inspect", session, "--verify")
    assert proc.returncode == ExitCode.INTEGRITY == 4
    assert any(m in proc.stderr for m in corrupt_message("model/schedule/k_n"))
    assert f"error: {session}: 1 integrity problem(s) found" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert file_bytes(session) == before


def test_missing_checksum_attribute_is_an_integrity_error(session):
    with h5py.File(session, "r+") as h5:
        del h5["demonstrations/demo_001/t"].attrs["sha256"]
    # Removing the checksum changes the attributes, which their seal catches first.
    with read_session(session) as r, pytest.raises(
            IntegrityError, match=r"no checksum|checksum mismatch in the attributes"):
        r.trial("demo_001")


def test_checksum_helpers_are_sha256():
    import hashlib
    a = np.arange(6, dtype=">f8").reshape(2, 3)  # big-endian input: digest of LE bytes
    le = np.arange(6, dtype="<f8").tobytes()
    assert array_digest(a) == hashlib.sha256(b"<f8|(2, 3)|" + le).hexdigest()
    # dtype and shape are covered: the same bytes read as int64, or as (3, 2), differ
    assert array_digest(a.astype("<f8").view("<i8")) != array_digest(a)
    assert array_digest(a.reshape(3, 2)) != array_digest(a)
    assert text_digest("é") == hashlib.sha256("é".encode()).hexdigest()


# -- audit log -------------------------------------------------------------------------------
def test_audit_records_every_commit(tmp_path):
    path = tmp_path / "a.h5"
    demo = make_demos(1, duration=0.3)[0]
    before = datetime.now(UTC)
    loaded = load_profile(write_profile(tmp_path / "profile.yaml"))
    for i in range(3):
        with SessionWriter(path, [*ARGV, str(i)]) as w, w.change(
                "record", f"commit {i}", patient_id="P-0001", details={"i": i}) as h5:
            if i == 0:  # a valid session has its profile (later writers verify it)
                store_profile(h5, loaded.profile, loaded.text, loaded.source)
            add_trial(h5, DEMONSTRATIONS, demo.t + i, demo.position, None, {})
    after = datetime.now(UTC)
    with read_session(path) as r:
        entries = r.audit()
    assert [e["seq"] for e in entries] == [0, 1, 2]
    assert [e["summary"] for e in entries] == ["commit 0", "commit 1", "commit 2"]
    previous = ""
    for i, e in enumerate(entries):
        stamp = utc(e["utc"])
        assert stamp.utcoffset() == timedelta(0)
        assert before - timedelta(seconds=5) <= stamp <= after + timedelta(seconds=5)
        assert e["argv"] == [*ARGV, str(i)]
        assert e["rlfd_version"] == __version__
        assert e["user"] == getpass.getuser()
        assert e["action"] == "record" and e["details"] == {"i": i}
        assert e["prev_sha256"] == previous
        with h5py.File(path, "r") as h5:
            line = h5["audit"][i].decode()
        previous = text_digest(line)
    assert [utc(e["utc"]) for e in entries] == sorted(utc(e["utc"]) for e in entries)


def edit_audit(path: Path, index: int, *, recompute: bool) -> None:
    with h5py.File(path, "r+") as h5:
        log = h5["audit"]
        entry = json.loads(log[index].decode())
        entry["summary"] = "nothing to see here"
        log[index] = json.dumps(entry, sort_keys=True)
        if recompute:
            log.attrs["sha256"] = text_digest("\n".join(x.decode() for x in log[()]))


@pytest.fixture
def three_commits(session):
    demo = make_demos(1, duration=0.3, seed=3)[0]
    for i in range(2):
        with SessionWriter(session, ARGV) as w, w.change("record", f"more {i}") as h5:
            add_trial(h5, DEMONSTRATIONS, demo.t + i, demo.position, None, {})
    with read_session(session) as r:
        assert len(r.audit()) == 3
    return session


def test_edited_audit_entry_breaks_the_hash_chain(three_commits):
    edit_audit(three_commits, 1, recompute=True)
    with read_session(three_commits) as r:
        with pytest.raises(IntegrityError, match="audit entry 2 breaks the hash chain"):
            r.audit()
        assert any("hash chain" in p for p in verify_session(r))


def test_edited_audit_entry_without_new_checksum(three_commits):
    edit_audit(three_commits, 0, recompute=False)
    with read_session(three_commits) as r, pytest.raises(IntegrityError, match="/audit"):
        r.audit()


def test_edited_audit_makes_cli_inspect_fail(three_commits):
    edit_audit(three_commits, 0, recompute=True)
    proc = run_cli("inspect", three_commits, "--verify", "--json")
    assert proc.returncode == 4
    assert "hash chain" in proc.stderr and "Traceback" not in proc.stderr
    verdict = json.loads(proc.stdout)["verify"]  # the verdict as data (docs/json-output.md)
    assert verdict["ok"] is False
    assert any("breaks the hash chain" in p for p in verdict["problems"]), verdict


# -- trials are appended, never overwritten --------------------------------------------------
def test_record_twice_appends(tmp_path):
    profile = load_profile(write_profile(tmp_path / "p.yaml"))
    a, b = write_demo_csvs(tmp_path, make_demos(2, duration=0.5))
    path = tmp_path / "s.h5"
    first = import_csv_trials(path, [a], profile, ["rlfd"])
    second = import_csv_trials(path, [b], None, ["rlfd"])
    assert [t.name for t in first] == ["demo_001"]
    assert [t.name for t in second] == ["demo_002"]
    with read_session(path) as r:
        assert r.trial_names() == ["demo_001", "demo_002"]
        assert r.trial("demo_001").attrs["source"] == f"csv:{a.name}"
        assert r.trial("demo_002").attrs["source"] == f"csv:{b.name}"
        assert len(r.audit()) == 2


def test_same_csv_twice_is_refused_and_file_unchanged(session):
    csv = session.parent / "csv" / "trial2.csv"
    before = file_bytes(session)
    with pytest.raises(InputError, match=r"already recorded .* as demo_002"):
        import_csv_trials(session, [csv], None, ["rlfd"])
    copy = session.parent / "copy.csv"
    copy.write_bytes(csv.read_bytes())
    with pytest.raises(InputError, match="already recorded"):
        import_csv_trials(session, [copy], None, ["rlfd"])
    assert file_bytes(session) == before


def test_same_csv_twice_in_one_command(tmp_path):
    profile = load_profile(write_profile(tmp_path / "p.yaml"))
    (a,) = write_demo_csvs(tmp_path, make_demos(1, duration=0.5))
    with pytest.raises(InputError, match="same content"):
        import_csv_trials(tmp_path / "s.h5", [a, a], profile, ["rlfd"])
    assert not (tmp_path / "s.h5").exists()


def test_trial_numbers_are_never_reused(session):
    with h5py.File(session, "r+") as h5:  # a trial removed by a tool that reseals
        del h5["demonstrations/demo_003"]
        seal(h5["demonstrations"])
        seal(h5)
    demo = make_demos(1, duration=0.3, seed=8)[0]
    with SessionWriter(session, ARGV) as w, w.change("record", "x") as h5:
        name = add_trial(h5, DEMONSTRATIONS, demo.t, demo.position, None, {})
    assert name == "demo_004"


def test_invalid_csv_among_valid_writes_nothing(session, tmp_path):
    good = write_demo_csvs(tmp_path / "more", make_demos(1, duration=0.4, seed=21))[0]
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x1,x2\n0,0,0\n")
    before = file_bytes(session)
    with pytest.raises(InputError, match=r"bad\.csv"):
        import_csv_trials(session, [good, bad], None, ["rlfd"])
    assert file_bytes(session) == before


def test_profile_of_another_patient_is_refused(session, tmp_path):
    other = load_profile(write_profile(tmp_path / "o.yaml", "patient_id: P-0002\nf_max: 10.0\n"
                                       "k_max: 1800.0\ntau: 0.15\n"))
    csv = write_demo_csvs(tmp_path / "o", make_demos(1, duration=0.4, seed=30))[0]
    before = file_bytes(session)
    with pytest.raises(InputError, match="patient_id"):
        import_csv_trials(session, [csv], other, ["rlfd"])
    with pytest.raises(InputError, match="patient_id"):
        fit_session(session, other, FitOptions(k=1), ["rlfd"])
    assert file_bytes(session) == before


# -- model history ---------------------------------------------------------------------------
def test_refit_keeps_the_previous_model(session):
    first = fit_session(session, None, FitOptions(k=2), ["rlfd", "fit", "1"])
    with read_session(session) as r:
        m1 = r.model()
    second = fit_session(session, None, FitOptions(k=3), ["rlfd", "fit", "2"])
    assert (first.fit_id, second.fit_id) == ("fit_001", "fit_002")
    with read_session(session) as r:
        assert r.model_history() == ["model_history/fit_001"]
        old = r.model("model_history/fit_001")
        new = r.model()
        assert old.attrs["fit_id"] == "fit_001" and new.attrs["fit_id"] == "fit_002"
        assert old.gmm.n_components == 2 and new.gmm.n_components == 3
        np.testing.assert_array_equal(old.gmm.means, m1.gmm.means)
        np.testing.assert_array_equal(old.gmm.covariances, m1.gmm.covariances)
        np.testing.assert_array_equal(old.schedule.k_n, m1.schedule.k_n)
        assert old.profile_yaml == m1.profile_yaml
        assert [e["action"] for e in r.audit()] == ["record", "fit", "fit"]
        assert verify_session(r) == []
    third = fit_session(session, None, FitOptions(k=1), ["rlfd"])
    assert third.fit_id == "fit_003"
    with read_session(session) as r:
        assert r.model_history() == ["model_history/fit_001", "model_history/fit_002"]


def test_fit_needs_two_trials(tmp_path):
    profile = load_profile(write_profile(tmp_path / "p.yaml"))
    csv = write_demo_csvs(tmp_path, make_demos(1, duration=0.5))
    path = tmp_path / "s.h5"
    import_csv_trials(path, csv, profile, ["rlfd"])
    before = file_bytes(path)
    with pytest.raises(InputError, match="at least 2"):
        fit_session(path, None, FitOptions(k=1), ["rlfd"])
    assert file_bytes(path) == before


# -- foreign files ---------------------------------------------------------------------------
def foreign(tmp_path: Path, kind: str) -> Path:
    path = tmp_path / f"{kind}.h5"
    if kind == "empty":
        path.write_bytes(b"")
    elif kind == "text":
        path.write_text("t,x1,x2\n0,0,0\n")
    elif kind == "no_format":
        h5py.File(path, "w").close()
    elif kind == "other_format":
        with h5py.File(path, "w") as h5:
            h5.attrs["format"] = "someone-elses"
            h5.attrs["format_version"] = 1
    elif kind == "newer":
        with h5py.File(path, "w") as h5:
            h5.attrs["format"] = FORMAT
            h5.attrs["format_version"] = FORMAT_VERSION + 1
    elif kind == "version_text":
        with h5py.File(path, "w") as h5:
            h5.attrs["format"] = FORMAT
            h5.attrs["format_version"] = "1"
    elif kind == "truncated":
        h5py.File(path, "w").close()
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    return path


@pytest.mark.parametrize("kind,error,fragment", [
    ("empty", InputError, "not an rlfd session: an empty file"),
    ("text", InputError, "not an rlfd session: not an HDF5 file"),
    ("no_format", InputError, "without a 'format' attribute"),
    ("other_format", InputError, "format is 'someone-elses', expected 'rlfd-session'"),
    ("newer", InputError, f"format_version {FORMAT_VERSION + 1} was written by a newer rlfd"),
    ("version_text", InputError, "not an integer"),
    ("truncated", IntegrityError, "damaged HDF5 file"),
])
def test_foreign_files_are_refused(tmp_path, kind, error, fragment):
    path = foreign(tmp_path, kind)
    before = file_bytes(path)
    with pytest.raises(error) as info, read_session(path):
        pass
    assert str(info.value).startswith(f"{path}: ") and fragment in str(info.value)
    with pytest.raises(error), SessionWriter(path, ARGV) as w, w.change("x", "y"):
        pytest.fail("change() must refuse a foreign file before yielding")
    assert file_bytes(path) == before
    assert not list(tmp_path.glob("*.tmp"))


def test_missing_session_and_directory(tmp_path):
    with pytest.raises(InputError, match="session file not found"), \
            read_session(tmp_path / "none.h5"):
        pass
    with pytest.raises(InputError, match="not a regular file"), read_session(tmp_path):
        pass


# -- locking ---------------------------------------------------------------------------------
def test_second_writer_in_process_is_refused(session):
    with SessionWriter(session, ["rlfd", "holder"]):
        with pytest.raises(SessionInUseError) as info, SessionWriter(session, ARGV):
            pass
        assert info.value.exit_code == ExitCode.SESSION_IN_USE
        assert "in use by another rlfd process" in str(info.value)
    with SessionWriter(session, ARGV):  # released on exit
        pass


def test_cli_writers_exit_3_while_the_lock_is_held(session, tmp_path):
    csv = write_demo_csvs(tmp_path / "new", make_demos(1, duration=0.4, seed=44))[0]
    before = file_bytes(session)
    with SessionWriter(session, ["rlfd", "holder"]):
        proc = run_cli("record", session, "--from-csv", csv)
        fit = run_cli("fit", session, "--k", "1")
    for p in (proc, fit):
        assert p.returncode == ExitCode.SESSION_IN_USE == 3, p.stderr
        assert f"error: {session}: session is in use by another rlfd process" in p.stderr
        assert "Traceback" not in p.stderr
    assert file_bytes(session) == before


def test_readers_do_not_need_the_lock(session):
    with SessionWriter(session, ARGV), read_session(session) as r:
        assert len(r.trial_names()) == 3


# -- atomic commits --------------------------------------------------------------------------
@pytest.mark.parametrize("exc", [RuntimeError("boom"), KeyboardInterrupt()])
def test_exception_inside_change_leaves_file_untouched(session, exc):
    before = file_bytes(session)
    demo = make_demos(1, duration=0.3, seed=2)[0]
    with pytest.raises(type(exc)), SessionWriter(session, ARGV) as w, \
            w.change("record", "doomed") as h5:
        add_trial(h5, DEMONSTRATIONS, demo.t, demo.position, None, {})
        h5.attrs["patient_id"] = "changed"
        raise exc
    assert file_bytes(session) == before
    leftovers = [p.name for p in session.parent.iterdir() if p.name.endswith(".tmp")]
    assert leftovers == []
    with read_session(session) as r:
        assert len(r.trial_names()) == 3 and len(r.audit()) == 1


def test_exception_creating_a_new_session_leaves_nothing(tmp_path):
    path = tmp_path / "new.h5"
    with pytest.raises(ValueError), SessionWriter(path, ARGV) as w, \
            w.change("record", "x", patient_id="P1"):
        raise ValueError
    assert not path.exists()
    assert [p.name for p in tmp_path.iterdir() if not p.name.endswith(".lock")] == []


def test_new_session_needs_a_patient(tmp_path):
    with pytest.raises(InputError, match="does not exist"), \
            SessionWriter(tmp_path / "n.h5", ARGV) as w, w.change("x", "y"):
        pass


def test_change_requires_the_lock(tmp_path):
    w = SessionWriter(tmp_path / "n.h5", ARGV)
    with pytest.raises(RuntimeError), w.change("x", "y", patient_id="P1"):
        pass


def test_stale_temp_copies_are_removed_by_the_next_writer(session):
    stale = session.parent / f".{session.name}.99999.tmp"
    stale.write_bytes(b"left by a killed writer")
    with SessionWriter(session, ARGV):
        pass
    assert not stale.exists()


# -- what inspect reports (library level) ----------------------------------------------------
def test_summary_warnings_follow_the_session_state(tmp_path):
    from rlfd_cli.workflow.summary import session_summary

    profile = load_profile(write_profile(tmp_path / "p.yaml"))
    demos = make_demos(4, durations=[1.0, 1.0, 1.6, 1.0], rate=200.0, seed=12)
    csvs = write_demo_csvs(tmp_path / "csv", demos)
    path = tmp_path / "s.h5"
    import_csv_trials(path, csvs[:2], profile, ["rlfd"])
    with read_session(path) as r:
        doc = session_summary(r)
    assert doc["model"] is None
    assert any("only 2 demonstration(s)" in w for w in doc["warnings"])
    assert any("no model yet" in w for w in doc["warnings"])
    import_csv_trials(path, csvs[2:3], None, ["rlfd"])
    fit_session(path, None, FitOptions(k=2, time_alignment="raw"), ["rlfd"])
    import_csv_trials(path, csvs[3:], None, ["rlfd"])
    with read_session(path) as r:
        doc = session_summary(r)
    warnings = doc["warnings"]
    assert not any("only" in w and "demonstration(s)" in w for w in warnings)
    assert any("does not use demo_004" in w for w in warnings)
    # Durations 1.0, 1.0, 1.6, 1.0 s: (max - min) / mean = 0.6 / 1.15 = 52%.
    assert any("durations differ by 52%" in w for w in warnings), warnings
    assert not any("below 100 Hz" in w for w in warnings)
    assert [t["sample_rate_hz"] for t in doc["trials"]] == pytest.approx([200.0] * 4)
    assert doc["model"]["trials"] == ["demo_001", "demo_002", "demo_003"]


def test_durations_beyond_the_alignments_pace_limit_name_the_odd_trial(tmp_path):
    """1.0, 1.0 and 3.2 s: 3.2x, beyond any warp with slopes 1/3..3 (the fit would fail), so
    inspect names the long one and --exclude, not --time-alignment dtw."""
    from rlfd_cli.workflow.summary import session_summary

    demos = make_demos(3, durations=[1.0, 3.2, 1.0], rate=200.0, seed=12)
    path = tmp_path / "s.h5"
    import_csv_trials(path, write_demo_csvs(tmp_path / "csv", demos),
                      load_profile(write_profile(tmp_path / "p.yaml")), ["rlfd"])
    with read_session(path) as r:
        warnings = session_summary(r)["warnings"]
    assert any("durations differ 3.2x, beyond the time alignment's 3x pace limit: check "
               "demo_002" in w and "--exclude" in w for w in warnings), warnings
    assert not any("--time-alignment dtw" in w for w in warnings)


def test_capped_share_and_json_of_non_finite():
    from rlfd_cli.console import to_json
    from rlfd_cli.workflow.summary import capped_share

    assert capped_share(np.array([1800.0, 1800.0, 900.0, 100.0]), 1800.0) == 0.5
    assert capped_share(np.array([1799.0]), 1800.0) == 0.0
    doc = json.loads(to_json({"a": np.float64("nan"), "b": np.array([1.0, np.inf]),
                              "c": np.int64(3)}))
    assert doc == {"a": None, "b": [1.0, None], "c": 3}
