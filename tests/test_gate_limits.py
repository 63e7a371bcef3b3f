"""Issue 19, class "copies that disagree, each sealed": a check's verdict and settings must
agree with its own datasets and summary, in verify and in the safety gate.

The earlier suites (test_adversarial*.py) damaged one object and required its seal or
checksum to catch it; here the edited objects are resealed as a writer following the format
would (plain sha256 seals protect against accidents, not against someone with the code), so
only a rule binding two copies of the same fact can tell. Each case edits one copy: the
check's ``passed`` (over a failed check's own datasets), the ``collided`` dataset, the
summary's collision count, the summary's verdict, the ``limits`` attribute the gate reads
(against the summary's settings), and the attribute ``runs``. Each is exit 4 naming both
places, from ``inspect --verify`` and from ``assist`` (the gate reads the check).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np
import pytest

from hardening_helpers import record_args, run_here, run_here_ok, two_demo_fit
from rlfd_cli.files.hdf5_data import set_json_attr
from rlfd_cli.files.sealing import seal


def _reseal(h5: h5py.File) -> None:
    seal(h5)
    h5.visititems(lambda _, item: seal(item))


@pytest.fixture(scope="module")
def failed(tmp_path_factory) -> Path:
    """A fitted session whose check failed (collisions above 0 of 8 runs allowed)."""
    folder = tmp_path_factory.mktemp("failed")
    run_here_ok(*record_args("s.h5", 2), cwd=folder)
    run_here_ok("fit", "s.h5", "--k", "2", cwd=folder)
    done = run_here("check", "s.h5", "--runs", "8", "--workers", "1", cwd=folder)
    assert done.returncode == 8, done.stderr
    return folder / "s.h5"


def _summary(group: h5py.Group) -> dict:
    return json.loads(group.attrs["summary_json"])


def set_passed(group: h5py.Group) -> None:
    group.attrs["passed"] = True
    summary = _summary(group)
    summary["passed"] = True
    set_json_attr(group, "summary", summary)


def set_passed_and_collisions(group: h5py.Group) -> None:
    set_passed(group)
    summary = _summary(group)
    summary["collisions"] = 0
    set_json_attr(group, "summary", summary)


def clear_collided(group: h5py.Group) -> None:
    set_passed_and_collisions(group)
    data = np.zeros_like(group["collided"][()])
    attrs = dict(group["collided"].attrs)
    del group["collided"]
    group.create_dataset("collided", data=data)
    for key, value in attrs.items():
        if key != "sha256":
            group["collided"].attrs[key] = value
    from rlfd_cli.files.sealing import array_digest

    group["collided"].attrs["sha256"] = array_digest(data)


def raise_speed_limit(group: h5py.Group) -> None:
    limits = json.loads(group.attrs["limits_json"])
    limits["max_speed"] = 5.0
    set_json_attr(group, "limits", limits)


def more_runs(group: h5py.Group) -> None:
    group.attrs["runs"] = 1000


CASES: list[tuple[str, Callable[[h5py.Group], None], list[str]]] = [
    ("passed-over-its-datasets", set_passed, ["attribute passed", "verdict"]),
    ("passed-and-summary-collisions", set_passed_and_collisions,
     ["summary collisions", "collided dataset"]),
    ("collided-dataset-cleared", clear_collided, ["collided dataset", "clearance dataset"]),
    ("limits-attribute", raise_speed_limit, ["attribute limits", "summary settings.limits"]),
    ("runs-attribute", more_runs, ["attribute runs", "run_index"]),
]


@pytest.mark.slow
@pytest.mark.parametrize("edit, fragments", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_a_check_that_disagrees_with_itself_is_exit_4(tmp_path, failed, edit, fragments):
    session = tmp_path / "s.h5"
    session.write_bytes(failed.read_bytes())
    with h5py.File(session, "r+") as h5:
        edit(h5["checks/check_001"])
        _reseal(h5)
    verify = run_here("inspect", "s.h5", "--verify", cwd=tmp_path)
    assert verify.returncode == 4, verify.stdout + verify.stderr
    text = verify.stdout + verify.stderr
    assert "/checks/check_001" in text and all(f in text for f in fragments), text
    before = session.read_bytes()
    assist = run_here("assist", "s.h5", "--trials", "1", cwd=tmp_path)
    assert assist.returncode == 4, assist.stderr
    assert "/checks/check_001" in assist.stderr and "Traceback" not in assist.stderr
    assert session.read_bytes() == before


# -- the limits: the current model's copy against the patient's /profile ---------------------
@pytest.fixture(scope="module")
def fitted(tmp_path_factory) -> Path:
    return two_demo_fit(tmp_path_factory.mktemp("fitted"))


def _raise_model_k_max(h5: h5py.File, value: float) -> None:
    """The attack of issue 19: k_max raised in the model's copy of the profile (text and
    attribute) and in the schedule's attributes (the stiffness stays below both caps, so
    the schedule's arrays still agree), every edited object resealed."""
    from rlfd_cli.files.hdf5_data import write_text

    group = h5["model/profile"]
    text = group["yaml"][()].decode() if isinstance(group["yaml"][()], bytes) \
        else str(group["yaml"][()])
    assert "k_max: 1800.0" in text
    del group["yaml"]
    write_text(group, "yaml", text.replace("k_max: 1800.0", f"k_max: {value}"))
    group.attrs["k_max"] = value
    h5["model/schedule"].attrs["k_max"] = value
    _reseal(h5)


@pytest.mark.slow
@pytest.mark.parametrize("value", [5000.0, 1800.5, 2500.0])
def test_model_limits_that_disagree_with_the_profile_are_exit_4(tmp_path, fitted, value):
    session = tmp_path / "s.h5"
    session.write_bytes(fitted.read_bytes())
    with h5py.File(session, "r+") as h5:
        _raise_model_k_max(h5, value)
    verify = run_here("inspect", "s.h5", "--verify", cwd=tmp_path)
    text = verify.stdout + verify.stderr
    assert verify.returncode == 4, text
    assert "/model/profile k_max" in text and "/profile k_max is 1800" in text, text
    for command in (["assist", "s.h5", "--trials", "1", "--unchecked"],
                    ["practise", "s.h5", "--trials", "1", "--probes", "0", "--unchecked"]):
        done = run_here(*command, cwd=tmp_path)
        assert done.returncode == 4, done.stderr  # --unchecked does not pass over it
        assert "/profile k_max" in done.stderr


@pytest.mark.slow
def test_fit_with_other_limits_replaces_the_profile(tmp_path, fitted):
    session = tmp_path / "s.h5"
    session.write_bytes(fitted.read_bytes())
    other = tmp_path / "other.yaml"
    from hardening_helpers import PROFILE

    other.write_text(PROFILE.read_text().replace("k_max: 1800.0", "k_max: 1500.0"))
    done = run_here("fit", "s.h5", "--k", "2", "--profile", "other.yaml", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    doc = json.loads(run_here_ok("inspect", "s.h5", "--verify", "--json", cwd=tmp_path).stdout)
    assert doc["profile"]["k_max"] == 1500.0, doc["profile"]
    assert "/profile replaced" in doc["audit"][-1]["summary"]


def _raise_profile_k_max(h5: h5py.File, value: float) -> None:
    """The patient's /profile raised as well, so the two copies agree with each other."""
    from rlfd_cli.files.hdf5_data import write_text

    group = h5["profile"]
    text = group["yaml"][()].decode() if isinstance(group["yaml"][()], bytes) \
        else str(group["yaml"][()])
    del group["yaml"]
    write_text(group, "yaml", text.replace("k_max: 1800.0", f"k_max: {value}"))
    group.attrs["k_max"] = value
    _reseal(h5)


@pytest.mark.slow
def test_both_copies_raised_together_disagree_with_the_audits_record_of_the_fit(
        tmp_path, fitted):
    """The third copy: the fit's audit entry records the limits it fitted with, and the audit
    is a hash chain (editing an entry breaks it), so raising /profile and /model/profile
    together is still exit 4, naming the audit entry."""
    session = tmp_path / "s.h5"
    session.write_bytes(fitted.read_bytes())
    with h5py.File(session, "r+") as h5:
        _raise_model_k_max(h5, 5000.0)
        _raise_profile_k_max(h5, 5000.0)
    verify = run_here("inspect", "s.h5", "--verify", cwd=tmp_path)
    text = verify.stdout + verify.stderr
    assert verify.returncode == 4, text
    assert "/model/profile k_max is 5000 N/m but audit entry" in text, text
    assert "recorded 1800 N/m" in text, text
    done = run_here("assist", "s.h5", "--trials", "1", "--unchecked", cwd=tmp_path)
    assert done.returncode == 4 and "audit entry" in done.stderr, done.stderr
