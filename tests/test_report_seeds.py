"""Reproducible seeds: a run's draws depend on the command's --seed and the run's index
within that command, never on what the session held before (README, "Seeds")."""

from __future__ import annotations

import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from conftest import run_cli

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_SESSION = ROOT / "sample_data" / "session.h5"

pytestmark = pytest.mark.slow  # each test runs a command twice on two copies of the sample


def _runs(path: Path) -> list[tuple[dict, np.ndarray, np.ndarray]]:
    with h5py.File(path, "r") as h5:
        group = h5["assistance"]
        return [(dict(group[n].attrs), group[n]["position"][()], group[n]["force"][()])
                for n in sorted(group)]


@pytest.fixture(scope="module")
def seed_3_runs(tmp_path_factory) -> Path:
    """The sample after ``assist --unchecked --trials 2 --seed 3`` (read only here: tests
    copy it), the history both the assist and the practise test start a used session from."""
    path = tmp_path_factory.mktemp("seed3") / "used.h5"
    shutil.copy(SAMPLE_SESSION, path)
    done = run_cli("assist", "--unchecked", path, "--trials", "2", "--seed", "3")
    assert done.returncode in (0, 9), done.stderr  # 9: a run touched a wall
    return path


def test_assist_gives_the_same_runs_whatever_the_session_held(tmp_path: Path,
                                                              seed_3_runs: Path) -> None:
    fresh, used = tmp_path / "fresh.h5", tmp_path / "used.h5"
    shutil.copy(SAMPLE_SESSION, fresh)
    shutil.copy(seed_3_runs, used)
    # a different history: runs of another seed, and worst-case runs, before the command
    done = run_cli("assist", "--unchecked", used, "--worst-case")
    assert done.returncode in (0, 9), done.stderr  # 9: a run touched a wall
    before_fresh, before_used = len(_runs(fresh)), len(_runs(used))
    assert before_used > before_fresh
    for path in (fresh, used):
        done = run_cli("assist", "--unchecked", path, "--trials", "2", "--seed", "5")
        assert done.returncode in (0, 9), done.stderr
    a, b = _runs(fresh)[before_fresh:], _runs(used)[before_used:]
    assert len(a) == len(b) == 2
    for (attrs_a, pos_a, force_a), (attrs_b, pos_b, force_b) in zip(a, b, strict=True):
        assert attrs_a["seed"] == attrs_b["seed"] == 5
        assert attrs_a["run_index"] == attrs_b["run_index"]  # index within the command
        np.testing.assert_array_equal(pos_a, pos_b)
        np.testing.assert_array_equal(force_a, force_b)
    assert [int(r[0]["run_index"]) for r in a] == [0, 1]
    # the two runs of the command are different draws (not one run repeated)
    assert np.max(np.abs(a[0][1] - a[1][1])) > 1e-4
    # and the seed-3 runs made earlier are other draws than the seed-5 ones
    assert np.max(np.abs(_runs(used)[before_fresh][1] - a[0][1])) > 1e-4


def test_record_gives_the_same_trials_whatever_the_session_held(tmp_path: Path) -> None:
    fresh, used = tmp_path / "fresh.h5", tmp_path / "used.h5"
    profile = ROOT / "profiles" / "paper.yaml"
    task = ROOT / "sample_data" / "task_two_gaps.yaml"
    done = run_cli("record", used, "--profile", profile, "--task", task, "--trials", "2",
                   "--seed", "8")
    assert done.returncode == 0, done.stderr
    for path in (fresh, used):
        done = run_cli("record", path, "--profile", profile, "--task", task, "--trials", "1",
                       "--seed", "4")
        assert done.returncode == 0, done.stderr
    with h5py.File(fresh, "r") as f, h5py.File(used, "r") as u:
        names_f, names_u = sorted(f["demonstrations"]), sorted(u["demonstrations"])
        assert len(names_f) == 1 and len(names_u) == 3
        np.testing.assert_array_equal(f["demonstrations"][names_f[-1]]["position"][()],
                                      u["demonstrations"][names_u[-1]]["position"][()])
        assert int(u["demonstrations"][names_u[-1]].attrs["run_index"]) == 0
    # repeating a seed already drawn says so (the trials are the same draws)
    again = run_cli("record", used, "--profile", profile, "--task", task, "--trials", "1",
                    "--seed", "8")
    assert again.returncode == 0, again.stderr
    assert "--seed 8 already" in again.stderr


def _noise_of_practise(path: Path, first: int) -> list[tuple[int, np.ndarray]]:
    with h5py.File(path, "r") as h5:
        group = h5["assistance"]
        names = sorted(group)[first:]
        return [(int(group[n].attrs["run_index"]), group[n]["position"][()]) for n in names]


def test_practise_numbers_its_runs_within_the_command(tmp_path: Path,
                                                     seed_3_runs: Path) -> None:
    """Run k of ``practise --seed S`` draws from [S, k] whatever the session held: its
    run_index is k (the learning patient's state still carries over, so the paths differ,
    but the first run of a fresh and of a used session, same state, are the same)."""
    fresh, used = tmp_path / "fresh.h5", tmp_path / "used.h5"
    shutil.copy(SAMPLE_SESSION, fresh)
    shutil.copy(seed_3_runs, used)
    counts = {p: len(_runs(p)) for p in (fresh, used)}
    for path in (fresh, used):
        done = run_cli("practise", "--unchecked", path, "--trials", "2", "--probes", "0",
                       "--seed", "4")
        assert done.returncode in (0, 9), done.stderr
    a, b = _noise_of_practise(fresh, counts[fresh]), _noise_of_practise(used, counts[used])
    assert [k for k, _ in a] == [k for k, _ in b] == [0, 1]
    np.testing.assert_array_equal(a[0][1], b[0][1])  # same state, same draws: same run
