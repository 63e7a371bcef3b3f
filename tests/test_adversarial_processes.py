"""Adversarial corpus, class "processes": processes and resources: a killed batch worker, a killed
parent, stale temporary files; memory a run would need.

Run and judged by tests/adversarial_helpers.py (its docstring says what every case must show);
the corpus-wide counts are in tests/test_adversarial_corpus.py.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import h5py
import numpy as np
import pytest

from adversarial_helpers import (
    RAW_EXCEPTION,
    Case,
    Outcome,
    check_case,
    check_durations,
    copy_base,
    corpus_case,
    corpus_outcomes,
    corpus_params,
    run_forked,
)
from hardening_helpers import alive, children

pytestmark = pytest.mark.slow


CASES: list[Case] = [
    # == assist refuses before starting what would not fit in memory =============================
    corpus_case("processes", "assist-1000-runs-over-budget",
                ["assist", "--unchecked", "s.h5", "--trials", "1000"],
                ["s.h5", "would need about", "--trials"], env={"RLFD_MEMORY_BUDGET_MB": "400"}),
    corpus_case("processes", "assist-1000-runs-under-rlimit-as",
                ["assist", "--unchecked", "s.h5", "--trials", "1000"],
                ["s.h5", "would need about"]),
]


@pytest.fixture(scope="module")
def outcomes(adversarial_base: Path, tmp_path_factory) -> Iterator[dict[str, Outcome]]:
    yield from corpus_outcomes(CASES, adversarial_base, tmp_path_factory.mktemp("processes"))


@pytest.mark.parametrize("case", corpus_params(CASES))
def test_processes(case: Case, outcomes: dict[str, Outcome]):
    check_case(case, outcomes[case.id])


def test_processes_runs_are_bounded(outcomes: dict[str, Outcome]):
    check_durations(CASES, outcomes)


# -- in process: chunking gives the same runs ----------------------------------------
def test_chunked_assist_equals_side_by_side(adversarial_base, tmp_path, monkeypatch):
    from rlfd_cli.workflow import assisting
    from rlfd_cli.workflow.assisting import AssistOptions, assist_session

    base = copy_base(adversarial_base, tmp_path / "b")
    one, many = tmp_path / "one.h5", tmp_path / "many.h5"
    shutil.copyfile(base, one)
    shutil.copyfile(base, many)
    assist_session(many, AssistOptions(trials=4, seed=5, unchecked=True), ["test"])
    n_ticks = 12000
    monkeypatch.setattr(assisting, "CHUNK_BYTES", 2 * n_ticks * assisting.WORKING_BYTES_PER_TICK)
    assert assisting.runs_per_chunk(n_ticks, 4, True) == 2
    assert assisting.runs_per_chunk(n_ticks, 3, True) == 2  # balanced: 2 + 1
    # two chunks of 2
    assist_session(one, AssistOptions(trials=4, seed=5, unchecked=True), ["test"])
    with h5py.File(one, "r") as a, h5py.File(many, "r") as b:
        names = sorted(a["assistance"])
        assert names == sorted(b["assistance"]) and len(names) == 5
        for name in names[1:]:  # numpy's vector loops round the last bit by batch size
            for key in a[f"assistance/{name}"]:
                np.testing.assert_allclose(a[f"assistance/{name}/{key}"][()],
                                           b[f"assistance/{name}/{key}"][()],
                                           rtol=1e-12, atol=1e-12)
            for key in ("success", "collisions", "stop_reason", "run_index", "goal_reached"):
                assert a[f"assistance/{name}"].attrs[key] == b[f"assistance/{name}"].attrs[key]


def test_memory_estimate_refuses_before_anything_runs(tmp_path, monkeypatch):
    from rlfd_cli.errors import InputError
    from rlfd_cli.workflow import assisting

    path = tmp_path / "s.h5"
    path.write_bytes(b"x" * 1000)
    # 1001 s runs, 2 GiB: 200 MiB + n x 1.001e6 x 96 B stored + one run's
    # 1.001e6 x 480 B working set fits for n = 15 (2.132e9 B), not for 16 (2.228e9 B)
    monkeypatch.setattr(assisting, "budget_bytes", lambda: 2 * 2**30)
    assisting.check_memory(path, 1_001_000, 15, 1)
    with pytest.raises(InputError, match="--trials 15 or fewer"):
        assisting.check_memory(path, 1_001_000, 16, 1)
    monkeypatch.setattr(assisting, "budget_bytes", lambda: 300 * 2**20)
    with pytest.raises(InputError, match="too long for this machine"):
        assisting.check_memory(path, 1_001_000, 50, 1)
    assisting.check_memory(path, 12_000, 10, 10)  # a normal request passes
    # the session's size does not count: a commit never holds the session in memory
    monkeypatch.setattr(assisting, "budget_bytes", lambda: 2 * 2**30)
    with path.open("r+b") as handle:
        handle.truncate(3 * 2**30)  # sparse: 3 GiB, more than the whole budget
    assisting.check_memory(path, 1_001_000, 15, 1)


# -- batch and process faults --------------------------------------------------------
def _batch(adversarial_base: Path, folder: Path, n: int) -> Path:
    base = copy_base(adversarial_base, folder / "_base")
    batch = folder / "batch"
    batch.mkdir()
    for i in range(n):
        shutil.copyfile(base, batch / f"s{i}.h5")
    return batch


def _start_report(folder: Path, *args: str) -> subprocess.Popen:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    env.pop("RLFD_DEBUG", None)
    return subprocess.Popen([sys.executable, "-m", "rlfd_cli", "report", *args], cwd=folder,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _worker_temp(out: Path, parent: int, timeout: float = 120) -> tuple[str, int]:
    """(stem, pid) of a worker's temporary PDF, as soon as one appears."""
    pattern = re.compile(r"\.(.+)\.pdf\.(\d+)\.tmp")
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if out.is_dir():
            for name in os.listdir(out):
                match = pattern.fullmatch(name)
                if match and int(match[2]) != parent:
                    return match[1], int(match[2])
        time.sleep(0.002)
    raise AssertionError("no worker started a report")


def test_killed_worker_fails_only_its_session(adversarial_base, tmp_path):
    batch = _batch(adversarial_base, tmp_path, 4)
    proc = _start_report(tmp_path, "batch", "--out", "out", "--workers", "2")
    stem, pid = _worker_temp(tmp_path / "out", proc.pid)
    os.kill(pid, signal.SIGKILL)  # as the OOM killer would
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 6, stderr
    failed = [ln for ln in stdout.splitlines() if ln.startswith("FAILED")]
    assert len(failed) == 1 and f"{stem}.h5" in failed[0], stdout
    assert "worker process" in failed[0] and "SIGKILL" in failed[0]
    assert not RAW_EXCEPTION.search(stdout + stderr)
    made = set(os.listdir(tmp_path / "out"))
    others = {p.stem for p in batch.glob("*.h5")} - {stem}
    assert {f"{s}.pdf" for s in others} | {f"{s}.json" for s in others} <= made
    assert not [n for n in made if n.endswith(".tmp")], made  # the dead worker's copy too
    assert f"{stem}.pdf" not in made


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_workers_exit_with_their_parent(adversarial_base, tmp_path, sig):
    _batch(adversarial_base, tmp_path, 4)
    proc = _start_report(tmp_path, "batch", "--out", "out", "--workers", "2")
    _worker_temp(tmp_path / "out", proc.pid)
    workers = children(proc.pid)
    assert len(workers) >= 2, workers
    proc.send_signal(sig)
    proc.communicate(timeout=60)  # returns once nobody holds its pipes any more
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(alive(w) for w in workers):
        time.sleep(0.05)
    assert not [w for w in workers if alive(w)], "workers outlived their parent"


def test_stale_temporary_report_is_removed(adversarial_base, tmp_path):
    base = copy_base(adversarial_base, tmp_path / "b")
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    out = tmp_path / "out"
    out.mkdir()
    stale = out / f".s.pdf.{int(dead.stdout)}.tmp"
    stale.write_bytes(b"%PDF-1.4 half a report")
    other = out / ".s.pdf.1.tmp"  # pid 1 is alive: somebody else's copy is kept
    other.write_bytes(b"x")
    done = run_forked(["report", str(base), "--out", "out"], tmp_path)
    assert done.returncode == 0, done.stderr
    assert not stale.exists() and other.exists()
    assert (out / "s.pdf").stat().st_size > 1000
    stale.write_bytes(b"%PDF-1.4 half a report")  # a --json-only run removes it too
    done = run_forked(["report", str(base), "--out", "out", "--json-only"], tmp_path)
    assert done.returncode == 0, done.stderr
    assert not stale.exists()
