"""The check's per-tick series read in blocks (montecarlo.RowBlocks) and the parent's own
work while the workers simulate (batch_pool.run_jobs' ``meanwhile``), against plain
references on small cases."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

from rlfd_cli.sim import montecarlo as mc
from rlfd_cli.workflow.batch_pool import run_jobs

SAMPLE = Path(__file__).resolve().parent.parent / "sample_data" / "session.h5"


def _columns(rng: np.random.Generator, n: int, b: int, zero_share: float):
    """B columns (n,) of random values, some None (zeros), some strided views."""
    out: list[np.ndarray | None] = []
    for k in range(b):
        if rng.random() < zero_share:
            out.append(None)
        elif k % 2:
            out.append(rng.normal(size=(n, 2))[:, 1])  # a strided view, as a push's force
        else:
            out.append(rng.normal(size=n))
    return out


def _plain(columns: list[np.ndarray | None], n: int) -> np.ndarray:
    """The (n, B) layout the rows stand for."""
    return np.stack([np.zeros(n) if c is None else c for c in columns], axis=1)


@pytest.mark.parametrize("n, block", [(1, 4), (7, 4), (8, 4), (100, 16), (33, 64)])
@pytest.mark.parametrize("zero_share", [0.0, 0.6, 1.0])
def test_row_blocks_give_the_layouts_rows_in_any_order(n: int, block: int,
                                                       zero_share: float) -> None:
    """Rows in tick order, backwards and at random equal the (n, B) layout's bit for bit
    (zeros where a column is None), a row is a (B,) float64 array, and the length is n."""
    rng = np.random.default_rng(n * 31 + block)
    cols = _columns(rng, n, 9, zero_share)
    plain = _plain(cols, n)
    rows = mc.RowBlocks(cols, n, block)
    assert len(rows) == n
    for order in (range(n), range(n - 1, -1, -1), rng.permutation(n)):
        for i in order:
            got = rows[int(i)]
            assert got.shape == (9,) and got.dtype == np.float64
            assert np.array_equal(got, plain[i]), f"row {i}"
            assert all(np.signbit(got) == np.signbit(plain[i]))


def test_row_blocks_refuse_rows_outside_the_series() -> None:
    rows = mc.RowBlocks([np.arange(5.0)], 5, 2)
    for i in (-1, 5):
        with pytest.raises(IndexError):
            rows[i]


def test_batch_loop_series_are_the_drawn_runs_values() -> None:
    """The robot's and hand's per-tick series in batch_loop are, row by row, each drawn
    run's own hand inputs and sensor noise (a push's plan zero), over a block boundary."""
    from rlfd_cli.files.session import read_session
    from rlfd_cli.files.task import task_from_text
    from rlfd_cli.sim.people import PatientStyle
    from rlfd_cli.sim.robot import RobotParameters
    from rlfd_cli.workflow.checking import CheckOptions, make_setup

    with read_session(SAMPLE) as reader:
        schedule = reader.model().schedule
        task = task_from_text(reader.task_text(), "sample")
    setup = make_setup(schedule, task, CheckOptions())
    table, style, params = setup.table, PatientStyle(), RobotParameters()
    n = mc.n_ticks(table, params)
    drawn = [mc.scenario_inputs(table, task, schedule.f_max, 3, k, style, params)
             for k in range(40)]
    kinds = {d[0].kind for d in drawn}
    assert "patient" in kinds and len(kinds) > 1
    robot, _, ticks, batch, _ = mc.batch_loop(table, setup.limits, None, drawn, style,
                                              schedule.f_max, params)
    assert ticks == n and batch == 40
    hand = robot.person
    series = (hand._x1, hand._x2, hand._v1, hand._v2, hand._w1, hand._w2,
              robot._noise1, robot._noise2)
    want = [[np.asarray(x) for x in (*mc.hand_inputs(person, push, n), *noise)]
            for push, person, noise, _ in drawn]
    for i in sorted({0, 1, mc.ROW_BLOCK - 1, mc.ROW_BLOCK, n // 2, n - 1} & set(range(n))):
        for c, s in enumerate(series):
            expect = np.array([w[c][i] if (c >= 4 or d[0].kind == "patient") else 0.0
                               for w, d in zip(want, drawn, strict=True)])
            assert np.array_equal(s[i], expect), f"series {c} row {i}"


def _slow(x: int) -> tuple[int, int, float]:
    time.sleep(1.0)
    return x * x, os.getpid(), time.monotonic()  # CLOCK_MONOTONIC: one clock for all


def test_meanwhile_runs_in_the_parent_while_the_workers_simulate() -> None:
    """``meanwhile`` runs once, in this process, after the jobs are handed out and before
    any of them has ended (an order of events, not a timing: the jobs wait 1 s first); the
    jobs' results are unchanged and come from other processes."""
    seen: list[tuple[int, float]] = []
    out = run_jobs(_slow, [(2,), (3,)], 2,
                   meanwhile=lambda: seen.append((os.getpid(), time.monotonic())))
    assert [r[0] for r in out] == [4, 9]
    assert all(r[1] != os.getpid() for r in out)
    assert len(seen) == 1 and seen[0][0] == os.getpid()
    assert seen[0][1] < min(r[2] for r in out)  # while the jobs were still running


def test_an_error_in_meanwhile_ends_the_batch_at_once() -> None:
    """An exception from ``meanwhile`` is raised without waiting for the jobs (the workers
    are killed), and no worker is left running."""
    import multiprocessing

    def fail() -> None:
        raise ValueError("does not verify")

    start = time.monotonic()
    with pytest.raises(ValueError, match="does not verify"):
        run_jobs(time.sleep, [(30,), (30,)], 2, meanwhile=fail)
    assert time.monotonic() - start < 10
    assert not multiprocessing.active_children()


@pytest.mark.parametrize("finish_in_flight", [False, True])
def test_a_stop_kills_the_jobs_in_flight_unless_they_are_to_finish(
        finish_in_flight: bool) -> None:
    """A stop (Ctrl-C, SIGTERM, SIGHUP: a KeyboardInterrupt in the parent) with
    ``finish_in_flight`` False (a check, whose runs a stop throws away) kills the workers and
    is raised at once, not after the 30 s jobs (review: SIGTERM took 25 s to end a check);
    with True (a batch of reports) the jobs in flight finish first, then it is raised."""
    import multiprocessing
    import signal

    from rlfd_cli import interrupts

    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGALRM, signal.SIGTERM)}
    interrupts.install()
    seconds = 30 if not finish_in_flight else 1
    start = time.monotonic()
    try:
        signal.setitimer(signal.ITIMER_REAL, 0.5)  # rlfd's SIGALRM handler: a retry of
        interrupts.pressed = True  # a pending stop, raised in rlfd's own code
        with pytest.raises(KeyboardInterrupt):
            run_jobs(time.sleep, [(seconds,), (seconds,), (seconds,)], 2,
                     finish_in_flight=finish_in_flight)
    finally:
        interrupts.finish()
        interrupts.pressed = False
        for s, handler in old.items():
            signal.signal(s, handler)
    elapsed = time.monotonic() - start
    assert elapsed < (10 if not finish_in_flight else 30), elapsed
    if finish_in_flight:
        assert elapsed >= 1.0  # the two jobs in flight ran to their end
    assert not multiprocessing.active_children()


@pytest.mark.parametrize("seed", range(6))
def test_envelope_counts_are_histogram2ds(seed: int) -> None:
    """The check's envelope equals np.histogram2d's counts over the workspace (its binning:
    cells closed on the left, the last one on both sides; NaN, inf and outside samples not
    counted) for float32 paths with samples on the edges, the cell boundaries and outside."""
    from types import SimpleNamespace

    from rlfd_cli.task.model import Workspace
    from rlfd_cli.workflow.checking import envelope

    rng = np.random.default_rng(seed)
    a1, a2 = rng.uniform(-0.2, 0.1, 2)
    b1, b2 = a1 + rng.uniform(0.05, 0.5), a2 + rng.uniform(0.05, 0.5)
    task = SimpleNamespace(workspace=Workspace(x1=(float(a1), float(b1)),
                                               x2=(float(a2), float(b2))))
    paths = np.stack([rng.uniform(a1 - 0.02, b1 + 0.02, (300, 40)),
                      rng.uniform(a2 - 0.02, b2 + 0.02, (300, 40))], axis=-1)
    n1, n2 = round((b1 - a1) / 1e-3), round((b2 - a2) / 1e-3)
    e1, e2 = np.linspace(a1, b1, n1 + 1), np.linspace(a2, b2, n2 + 1)
    paths[:60, 0, 0] = rng.choice(e1, 60)  # on cell boundaries, the first and last edge
    paths[:60, 1, 1] = rng.choice(e2, 60)
    paths[0, 2], paths[1, 2], paths[2, 2] = (a1, a2), (b1, b2), (b1, a2)
    paths[3, 3, 0], paths[4, 3, 1], paths[5, 3] = np.nan, np.inf, (-np.inf, np.nan)
    paths = paths.astype(np.float32)
    paths[6:9, 4] = np.nextafter(paths[6:9, 4], np.float32(np.inf))
    counts, extent = envelope(SimpleNamespace(paths=paths), task)
    pts = paths.reshape(-1, 2).astype(np.float64)
    pts = pts[np.isfinite(pts).all(axis=1)]
    want, _, _ = np.histogram2d(pts[:, 0], pts[:, 1], bins=(n1, n2),
                                range=[[a1, b1], [a2, b2]])
    assert counts.dtype == np.int32 and counts.shape == (n1, n2)
    assert np.array_equal(counts, want.astype(np.int32))
    assert extent == [a1, b1, a2, b2]


def test_cells_fall_back_to_searchsorted_on_uneven_edges() -> None:
    """Edges far from uniform (the guess is off by many cells) still give searchsorted's
    cells: the fallback is exercised, not assumed."""
    from rlfd_cli.workflow.checking import _cells

    edges = np.array([0.0, 0.001, 0.002, 0.003, 0.004, 1.0])
    x = np.array([-1.0, 0.0, 0.0005, 0.001, 0.0035, 0.5, 0.95, 1.0, 1.5, np.nan])
    m = edges.shape[0] - 1  # 0.5's guess, cell 2, is two cells off (cell 4)
    assert int(0.5 * m / edges[m]) == 2 and not edges[3] <= 0.5 < edges[4]
    want = np.searchsorted(edges, x, side="right") - 1
    want[x == 1.0] = 4
    want[np.isnan(x)] = -1  # NaN below every cell, never counted
    assert np.array_equal(_cells(x, edges), want)


@pytest.mark.parametrize("shape", [(0, 70), (1, 70), (2, 64), (1024, 500), (300, 63),
                                   (5, 1), (129, 65)])
def test_audit_running_sums_are_numpys_cumsum(shape: tuple[int, int]) -> None:
    """The audit's running sums (added row by row from 64 runs) equal np.cumsum along the
    ticks bit for bit, with large and small terms of both signs, inf and NaN."""
    from rlfd_cli.control.energy import cumsum_ticks

    rng = np.random.default_rng(shape[0] * 7 + shape[1])
    x = rng.normal(size=shape) * 10.0 ** rng.integers(-12, 3, size=shape)
    if x.size > 10:
        x.flat[3], x.flat[7], x.flat[9] = np.inf, -np.inf, np.nan
    want = np.cumsum(x, axis=0)
    got = cumsum_ticks(x)
    assert got.shape == want.shape and got.tobytes() == want.tobytes()
    strided = np.asfortranarray(x)  # any layout: numpy's own
    assert cumsum_ticks(strided).tobytes() == np.cumsum(strided, axis=0).tobytes()


def test_check_of_a_session_that_does_not_verify_fails_at_once(tmp_path: Path) -> None:
    """The session is verified while the workers simulate: a changed demonstration (which
    the check does not read) still ends `rlfd check` with exit 4 and the verification's
    message, and the file is left byte for byte as it was."""
    import shutil

    import h5py

    from conftest import run_cli

    path = tmp_path / "S.h5"
    shutil.copy(SAMPLE, path)
    with h5py.File(path, "r+") as h5:
        h5["demonstrations/demo_001/position"][5, 0] += 1e-3  # checksum no longer matches
    before = path.read_bytes()
    done = run_cli("check", path, "--runs", "40", "--workers", "2")
    assert done.returncode == 4, done.stdout + done.stderr
    assert "does not verify" in done.stderr and "Traceback" not in done.stderr
    assert path.read_bytes() == before
    assert not list(tmp_path.glob(".S.h5.*.tmp"))
