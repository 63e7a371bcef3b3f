"""Issue 19, class "looser than checked" and "unsafe by workflow": the one safety gate.

The earlier suites asked whether *a* passing check existed (``--require-check``), never what
it tested: after ``check --stiffness-rise-limit 500`` passed, ``assist
--stiffness-rise-limit 10000000`` (or ``--max-speed 5``, ``--force-trip 1000``,
``--worst-case`` after a check without the diagonals) ran. Here each setting of the gate's
table is made looser than the check tested, one at a time, for ``assist``; each is refused
with exit 8 naming the setting and the check, and nothing is written; a run at least as
strict (or taking the check's values) goes ahead and records which check allowed it;
``--unchecked`` runs and is recorded; ``practise`` passes the same gate and runs the
check's tuned settings.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hardening_helpers import record_args, run_here, run_here_ok
from rlfd_cli.files.session import read_session

pytestmark = pytest.mark.slow
ROOT_LAYOUTS = Path(__file__).resolve().parents[1] / "sample_data" / "layouts"


@pytest.fixture(scope="module")
def checked(tmp_path_factory) -> Path:
    """A fitted session with a passing check (threshold 1: the gate trusts the verdict)
    that tested a rise limit of 500 N/m/s, max speed 0.4 m/s, force trip 20 N, no tank,
    and (8 runs) the four diagonals."""
    folder = tmp_path_factory.mktemp("checked")
    run_here_ok(*record_args("s.h5", 2), cwd=folder)
    run_here_ok("fit", "s.h5", "--k", "2", cwd=folder)
    run_here_ok("check", "s.h5", "--runs", "8", "--max-collision-probability", "1",
           "--stiffness-rise-limit", "500", "--max-speed", "0.4", "--force-trip", "20",
           "--workers", "1", cwd=folder)
    return folder / "s.h5"


def _copy(src: Path, folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    dst = folder / "s.h5"
    dst.write_bytes(src.read_bytes())
    return dst


def _runs(session: Path) -> list[dict]:
    """Every assisted run's attributes, through the project's reader (JSON ones decoded)."""
    with read_session(session) as reader:
        return [reader.run_attrs(name) for name in reader.run_names()]


LOOSER = [
    (["--stiffness-rise-limit", "10000000"], "--stiffness-rise-limit"),
    (["--max-speed", "5"], "--max-speed"),
    (["--max-speed", "0.41"], "--max-speed"),
    (["--force-trip", "1000"], "--force-trip"),
    (["--force-trip", "20.5"], "--force-trip"),
    (["--tank"], "tank"),
]


@pytest.mark.parametrize("extra, setting", LOOSER, ids=[" ".join(e) for e, _ in LOOSER])
def test_assist_looser_than_checked_is_refused(tmp_path, checked, extra, setting):
    session = _copy(checked, tmp_path)
    before = session.read_bytes()
    done = run_here("assist", "s.h5", "--trials", "1", *extra, cwd=tmp_path)
    assert done.returncode == 8, done.stderr
    lines = [ln for ln in done.stderr.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and setting in lines[0] and "check_001" in lines[0], done.stderr
    assert "--unchecked" in lines[0]
    assert session.read_bytes() == before


def test_worst_case_needs_a_check_that_ran_the_diagonals(tmp_path, checked):
    session = _copy(checked, tmp_path)
    run_here("check", "s.h5", "--runs", "2", "--max-collision-probability", "1",
        "--stiffness-rise-limit", "500", "--max-speed", "0.4", "--force-trip", "20",
        "--workers", "1", cwd=tmp_path)
    done = run_here("assist", "s.h5", "--worst-case", cwd=tmp_path)
    assert done.returncode == 8 and "--worst-case" in done.stderr, done.stderr
    assert "check_002" in done.stderr
    assert _runs(session) == []


def test_at_least_as_strict_runs_the_checks_settings(tmp_path, checked):
    session = _copy(checked, tmp_path)
    done = run_here("assist", "s.h5", "--trials", "1", "--max-speed", "0.3", "--force-trip", "15",
               "--stiffness-rise-limit", "400", cwd=tmp_path)
    assert done.returncode in (0, 7, 9), done.stderr
    done = run_here("assist", "s.h5", "--worst-case", cwd=tmp_path)  # the check had runs 0-3
    assert done.returncode in (0, 7, 9), done.stderr
    first, *rest = _runs(session)
    limits = first["limits"]
    assert limits["max_speed"] == 0.3 and limits["force_trip"] == 15
    assert limits["stiffness_rise_limit"] == 400
    assert first["gate"] == "checked" and first["gate_check"] == "check_001"
    for attrs in rest:  # not given: the check's own values ran
        limits = attrs["limits"]
        assert limits["max_speed"] == 0.4 and limits["force_trip"] == 20
        assert limits["stiffness_rise_limit"] == 500


def test_no_check_is_refused_and_unchecked_is_recorded(tmp_path):
    run_here_ok(*record_args("s.h5", 2), cwd=tmp_path)
    run_here_ok("fit", "s.h5", "--k", "2", cwd=tmp_path)
    for command in (["assist", "s.h5", "--trials", "1"], ["practise", "s.h5", "--trials", "1",
                                                         "--probes", "0"]):
        done = run_here(*command, cwd=tmp_path)
        assert done.returncode == 8, done.stderr
        assert "has no check" in done.stderr and "rlfd check" in done.stderr
    done = run_here("assist", "s.h5", "--trials", "1", "--unchecked", cwd=tmp_path)
    assert done.returncode in (0, 7, 9), done.stderr
    assert "running unchecked" in done.stderr
    (attrs,) = _runs(tmp_path / "s.h5")
    # exit 9 exactly when the run touched a wall (a protective stop, 7, wins)
    stopped = attrs["stop_reason"] != "none"
    assert done.returncode == (7 if stopped else 9 if attrs["collisions"] else 0), done.stderr
    assert attrs["gate"] == "unchecked" and "has no check" in attrs["gate_reason"]
    doc = json.loads(run_here_ok("inspect", "s.h5", "--json", cwd=tmp_path).stdout)
    assert "unchecked" in json.dumps(doc["audit"][-1])


def test_practise_runs_the_checks_settings(tmp_path, checked):
    session = _copy(checked, tmp_path)
    done = run_here("practise", "s.h5", "--trials", "1", "--probes", "0", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    (attrs,) = _runs(session)
    limits = attrs["limits"]
    assert limits["max_speed"] == 0.4 and limits["force_trip"] == 20
    assert limits["stiffness_rise_limit"] == 500
    assert attrs["gate_check"] == "check_001"


def test_failed_check_names_the_next_step(tmp_path):
    run_here_ok(*record_args("s.h5", 2), cwd=tmp_path)
    run_here_ok("fit", "s.h5", "--k", "2", cwd=tmp_path)
    done = run_here("check", "s.h5", "--runs", "8", "--workers", "1", cwd=tmp_path)
    if done.returncode == 0:
        pytest.skip("this model passed; the failing branch is not reached")
    assert done.returncode == 8
    # The next step is --tune, unless no stiffness can help (control.tuning.capacity_problems:
    # a 2-demonstration K = 2 mean may cross a wall line outside the clear opening).
    assert ("next: try rlfd check s.h5 --tune" in done.stderr
            or "so no stiffness schedule can keep it off that wall" in done.stderr), done.stderr
    refused = run_here("assist", "s.h5", "--trials", "1", cwd=tmp_path)
    assert refused.returncode == 8 and "check_001, failed" in refused.stderr
    assert "--tune" in refused.stderr


def test_a_later_pass_does_not_undo_a_failure_with_settings_as_strict(tmp_path):
    """A failed check stands against every later pass of settings as loose: one run that
    happens to miss, or a looser --max-collision-probability, does not clear a model whose
    runs collided. A pass with stricter settings (a rise limit the failure did not have)
    does, and runs with those settings."""
    run_here_ok(*record_args("s.h5", 2), cwd=tmp_path)
    run_here_ok("fit", "s.h5", "--k", "2", cwd=tmp_path)
    failed = run_here("check", "s.h5", "--runs", "8", "--workers", "1", cwd=tmp_path)
    assert failed.returncode == 8, failed.stderr  # 2 demonstrations, K = 2: collides
    for looser in (["--runs", "8", "--max-collision-probability", "1"], ["--runs", "1",
                                                                          "--seed", "3"]):
        if run_here("check", "s.h5", *looser, "--workers", "1", cwd=tmp_path).returncode:
            continue  # this one failed too: nothing to undo
        refused = run_here("assist", "s.h5", "--trials", "1", cwd=tmp_path)
        assert refused.returncode == 8, refused.stderr
        assert "check_001 failed with settings at least as strict" in refused.stderr
        assert "does not undo a failure" in refused.stderr
    assert _runs(tmp_path / "s.h5") == []  # nothing ran
    run_here_ok("check", "s.h5", "--runs", "8", "--max-collision-probability", "1",
                "--stiffness-rise-limit", "500", "--workers", "1", cwd=tmp_path)
    ran = run_here("assist", "s.h5", "--trials", "1", cwd=tmp_path)
    assert ran.returncode in (0, 9), ran.stderr  # 9: it touched a wall (allowed: P = 1)
    assert "check_004 passed with" in ran.stderr and "touching a wall, as its " \
        "--max-collision-probability 1 allowed" in ran.stderr, ran.stderr
    (run,) = _runs(tmp_path / "s.h5")
    assert run["gate"] == "checked" and "allowing a collision probability up to 1" in \
        run["gate_reason"]


def test_a_check_on_a_namesake_layout_is_named_when_refusing(tmp_path, checked):
    """A check counts only on the very layout it was made on; when the layout given has the
    checked one's id but other walls, the refusal says so instead of "has no check"."""
    import yaml

    from hardening_helpers import TASK

    _copy(checked, tmp_path)
    data = yaml.safe_load(TASK.read_text())
    data["gaps"][1]["width"] = 0.024  # D 1 mm narrower, same task_id
    narrower = tmp_path / "narrower.yaml"
    narrower.write_text(yaml.safe_dump(data))
    refused = run_here("assist", "s.h5", "--task", narrower, "--trials", "1", cwd=tmp_path)
    assert refused.returncode == 8, refused.stderr
    assert f"check_001 was made on a layout also named {data['task_id']!r} whose file " \
        "differs from this one" in refused.stderr, refused.stderr


def test_adapt_says_the_runs_were_on_another_layout(tmp_path, checked):
    session = _copy(checked, tmp_path)
    other = ROOT_LAYOUTS / "two-gaps-v04.yaml"
    run_here("check", "s.h5", "--task", other, "--runs", "8", "--max-collision-probability",
             "1", "--workers", "1", cwd=tmp_path)
    ran = run_here("assist", "s.h5", "--task", other, "--trials", "1", cwd=tmp_path)
    assert ran.returncode in (0, 9), ran.stderr
    refused = run_here("adapt", "s.h5", cwd=tmp_path)
    assert refused.returncode == 2, refused.stderr
    assert "(1 were on another: run_001;" in refused.stderr, refused.stderr
    assert session.exists()
