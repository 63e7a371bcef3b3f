"""The check's fast paths (issue 18's speed work) against straightforward references on
small cases: bit for bit wherever only the order or grouping of the work changed."""

from __future__ import annotations

import numpy as np
import pytest

from rlfd_cli import polyline
from rlfd_cli.control import energy
from rlfd_cli.geometry import min_clearance_batch, swept_distance
from rlfd_cli.sim import montecarlo as mc
from rlfd_cli.task.model import Gap


def _gap(rng: np.random.Generator, centre: tuple[float, float]) -> Gap:
    width = float(rng.uniform(0.01, 0.05))
    return Gap(name="g", centre=centre, wall_angle_deg=float(rng.uniform(-180, 180)),
               wall_length=float(width + rng.uniform(0.02, 0.2)), width=width)


def _wander(rng: np.random.Generator, n: int, b: int, centre: tuple[float, float],
            step: float) -> tuple[np.ndarray, np.ndarray]:
    """B random walks (n, B) m that start 5 cm from ``centre`` and drift through it."""
    start = np.asarray(centre) + rng.normal(0.0, 0.05, (b, 2))
    drift = (np.asarray(centre) - start) * 2.0 / n
    walk = np.cumsum(rng.normal(0.0, step, (n, b, 2)), axis=0) + drift[None] * np.arange(n)[
        :, None, None]
    path = start[None] + walk
    return path[..., 0].copy(), path[..., 1].copy()


def _walls_plain(x1, x2, gaps, reach):
    """Every BLOCK of every run in time order, passages rounded as stored ((step within the
    block + fraction) + block start)."""
    n, b = x1.shape
    clearance = np.full((b, len(gaps)), np.inf)
    passage = np.full((b, len(gaps)), np.inf)
    for a in range(0, n, mc.BLOCK):
        end = min(a + mc.BLOCK + 1, n)
        if end - a < 2:
            continue
        for j, gap in enumerate(gaps):
            part = min_clearance_batch(x1[a:end], x2[a:end], gap, reach)
            clearance[:, j] = np.minimum(clearance[:, j], part)
            found = mc.first_passages(x1[a:end], x2[a:end], gap) + a
            passage[:, j] = np.where(np.isfinite(passage[:, j]), passage[:, j], found)
    return clearance, passage


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("n", [5, mc.WALL_BLOCK, 2 * mc.BLOCK + 1, 9 * mc.WALL_BLOCK + 77])
def test_wall_box_bounds_give_every_blocks_result_on_turned_walls(seed: int, n: int) -> None:
    """Walls at any angle, random walks through, along and into them (some with NaN
    samples), lengths that end a block on a single sample or mid-block: the box-bounded
    scoring equals scoring every block, and the clearance equals the smallest swept
    distance of each path, step by step, less the reach."""
    rng = np.random.default_rng(seed)
    gaps = [_gap(rng, (0.2, 0.2)), _gap(rng, (0.23, 0.18))]
    x1, x2 = _wander(rng, n, 16, (0.2, 0.2), 4e-4)
    x1[:, 0] = gaps[0].centre[0]  # one run along a vertical line through the first centre
    if n > 12:
        x2[n // 3: n // 3 + 4, 1] = np.nan  # one run with missing samples
    reach = 0.006
    clearance = np.full((16, 2), np.inf)
    passage = np.full((16, 2), np.inf)
    mc._walls(x1, x2, gaps, reach, clearance, passage)
    ref_c, ref_p = _walls_plain(x1, x2, gaps, reach)
    assert np.array_equal(clearance, ref_c, equal_nan=True)
    assert np.array_equal(passage, ref_p, equal_nan=True)
    for j, gap in enumerate(gaps):
        for b in range(16):
            path = np.column_stack([x1[:, b], x2[:, b]])
            if not np.isfinite(path).all():
                continue
            steps = swept_distance(path, gap)
            assert clearance[b, j] == pytest.approx(steps.min() - reach, abs=1e-15)
    if n > mc.BLOCK:  # the case is not vacuous: walls met and openings passed
        assert (clearance < 0).any() and np.isfinite(passage).any()


def test_block_boxes_are_each_blocks_extrema_with_the_next_first_sample() -> None:
    rng = np.random.default_rng(4)
    for n in (1, 7, 8, 9, 33):
        x = rng.normal(size=(n, 3))
        x[n // 2, 1] = np.nan
        lo, hi = mc._block_boxes(x, 8)
        assert lo.shape == hi.shape == (-(-n // 8), 3)
        for k, a in enumerate(range(0, n, 8)):
            part = x[a:min(a + 9, n)]
            assert np.array_equal(lo[k], part.min(axis=0), equal_nan=True)
            assert np.array_equal(hi[k], part.max(axis=0), equal_nan=True)


def test_first_passage_rounding_is_the_stored_one() -> None:
    """A passage found from any start is rounded as (step - b + fraction) + b, b the step's
    BLOCK boundary: what scoring from that boundary gives."""
    rng = np.random.default_rng(5)
    gap = _gap(rng, (0.0, 0.0))
    u = mc.wall_direction(gap)
    normal = np.array([-u[1], u[0]])
    n = 3 * mc.BLOCK
    s = np.linspace(-0.05, 0.05, n)
    pts = s[:, None] * normal + 1e-3 * rng.normal(size=(n, 1)) * u  # straight through
    x1, x2 = pts[:, :1].repeat(2, axis=1), pts[:, 1:].repeat(2, axis=1)
    whole = mc.first_passages(x1, x2, gap)
    step = int(whole[0])
    assert step > mc.BLOCK  # the crossing lies beyond the first block
    base = step - step % mc.BLOCK
    for start in (0, base, step - 3, base - 100):
        got = mc.first_passages(x1[start:], x2[start:], gap, start)
        ref = mc.first_passages(x1[base:], x2[base:], gap) + base
        assert np.array_equal(got, ref)


def _audit_inputs(kind: str, rng: np.random.Generator):
    n, b, m = 700, 6, 300
    e = np.cumsum(rng.normal(0.0, 1e-4, (n, b, 2)), axis=0)
    theta = np.cumsum(rng.normal(0.0, 0.01, m))
    k_t = 500.0 + 400.0 * np.sin(np.arange(m) / 40.0) ** 2
    k_n = 1500.0 - 300.0 * np.cos(np.arange(m) / 25.0) ** 2
    kw: dict = {}
    if kind == "progress":
        kw["index"] = np.sort(rng.integers(0, m, (n, b)), axis=0)
    elif kind == "clock":
        kw["index"] = np.minimum(np.arange(n), m - 1)[:, None]
    else:  # the tank: applied stiffness logged per run, with a coupling term
        kw["index"] = np.sort(rng.integers(0, m, (n, b)), axis=0)
        k_t = 800.0 + rng.uniform(0.0, 50.0, (n, b))
        k_n = 1200.0 + rng.uniform(0.0, 50.0, (n, b))
        kw["k_tn"] = rng.normal(0.0, 5.0, (n, b))
    return e, theta, k_t, k_n, kw


@pytest.mark.parametrize("kind", ["clock", "progress", "tank"])
@pytest.mark.parametrize("block", [1024, 100, 7])
def test_audit_pieces_and_logged_components_equal_the_whole_block_audit(
        kind: str, block: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """The audit computed from (e1, e2) in cache-sized pieces equals the audit from the
    stacked e with one piece per block (the straightforward computation), bit for bit; and
    its net energy equals a per-tick sum written out by hand."""
    e, theta, k_t, k_n, kw = _audit_inputs(kind, np.random.default_rng(6))
    fast = energy.energy_audit((e[..., 0].copy(), e[..., 1].copy()), theta, k_t, k_n, 0.15,
                               1e-3, block=block, **kw)
    monkeypatch.setattr(energy, "AUDIT_PIECE", 10**9)
    whole = energy.energy_audit(e, theta, k_t, k_n, 0.15, 1e-3, block=block, **kw)
    for name in ("injected", "released", "dissipated", "rotation", "net_generated",
                 "max_net_generated"):
        assert np.array_equal(getattr(fast, name), getattr(whole, name)), name
    # Independent: I + Rot = 1/2 e_{i-1}^T (K_w,i - K_w,i-1) e_{i-1}, per tick by hand.
    idx = np.broadcast_to(kw["index"].reshape(e.shape[0], -1), e.shape[:2])
    th = theta[idx]
    kt = k_t if k_t.ndim == 2 else k_t[idx]
    kn = k_n if k_n.ndim == 2 else k_n[idx]
    ktn = kw.get("k_tn", np.zeros_like(kt))
    c, s = np.cos(th), np.sin(th)
    kw11 = c * c * kt + s * s * kn - 2 * c * s * ktn
    kw22 = s * s * kt + c * c * kn + 2 * c * s * ktn
    kw12 = c * s * (kt - kn) + (c * c - s * s) * ktn
    prev = np.concatenate([np.zeros_like(e[:1]), e[:-1]])
    d11, d12, d22 = (np.diff(k, axis=0, prepend=k[:1]) for k in (kw11, kw12, kw22))
    gained = 0.5 * (d11 * prev[..., 0] ** 2 + 2 * d12 * prev[..., 0] * prev[..., 1]
                    + d22 * prev[..., 1] ** 2)
    assert np.allclose(fast.injected - fast.released + fast.rotation, gained.sum(axis=0),
                       rtol=1e-9, atol=1e-15)


def test_score_pieces_equal_one_piece_per_block(monkeypatch: pytest.MonkeyPatch) -> None:
    """The deviation maxima and the path distance in pieces give the scores of whole
    blocks, bit for bit (a short simulated batch on the sample task, both references)."""
    from rlfd_cli.control.phase import PHASE_LAW
    from rlfd_cli.control.safety import SafetyLimits
    from rlfd_cli.control.tnvic import control_table
    from rlfd_cli.files.task import load_task
    from rlfd_cli.robot.loop import BatchPaths
    from sim_helpers import SAMPLE_TASK, make_schedule

    task = load_task(SAMPLE_TASK).task
    rng = np.random.default_rng(7)
    n, b = 2600, 5
    t = np.arange(n) * 1e-3
    mu = np.column_stack([0.1 + 0.1 * t, 0.1 + 0.02 * np.sin(2 * t)])
    theta = np.arctan2(np.gradient(mu[:, 1]), np.gradient(mu[:, 0]))
    sched = make_schedule(mu, theta, 600.0 + 300 * np.sin(t) ** 2, 1500.0)
    for law in (None, PHASE_LAW):
        table = control_table(sched, SafetyLimits(k_max=1800.0), law)
        x1 = mu[:, :1] + np.cumsum(rng.normal(0.0, 1e-4, (n, b)), axis=0)
        x2 = mu[:, 1:] + np.cumsum(rng.normal(0.0, 1e-4, (n, b)), axis=0)
        state = {"e1": x1 - mu[:, :1], "e2": x2 - mu[:, 1:]}
        if law is not None:
            state["j"] = np.clip(np.arange(n)[:, None] + rng.integers(-40, 40, (n, b)), 0,
                                 n - 1).astype(float)
        paths = BatchPaths(x1, x2, state, np.full(b, n), ["none"] * b)
        sigma = (sched.sigma_t, sched.sigma_n)
        fast = mc.score(paths, table, sigma, task, 1800.0, False)
        with monkeypatch.context() as m:
            m.setattr(mc, "PIECE", mc.BLOCK)
            m.setattr(mc, "path_distance", lambda *a, _f=mc.path_distance: _f(*a, block=10**6))
            whole = mc.score(paths, table, sigma, task, 1800.0, False)
        for key, value in fast.items():
            if key == "audit":
                for name, v in value.items():
                    assert np.array_equal(v, whole[key][name]), name
            else:
                assert np.array_equal(value, whole[key], equal_nan=True), key


def test_small_pages_restores_numpys_setting() -> None:
    setter = np._core.multiarray._set_madvise_hugepage
    before = setter(True)
    try:
        with mc.small_pages():
            assert setter(False) is False  # inside: off
        assert setter(True) is True  # restored
    finally:
        setter(before)


def _moving_table(reference: str, force_trip: float = 15.0):
    from rlfd_cli.control.phase import phase_law
    from rlfd_cli.control.tnvic import control_table
    from sim_helpers import limits, make_schedule

    n = 900
    t = np.arange(n) * 1e-3
    mu = np.column_stack([0.1 + 0.1 * t, 0.1 + 0.03 * np.sin(4 * t)])
    theta = np.arctan2(np.gradient(mu[:, 1]), np.gradient(mu[:, 0]))
    sched = make_schedule(mu, theta, 500.0 + 900 * np.sin(3 * t) ** 2, 1400.0)
    lim = limits(force_trip=force_trip)
    return mu, lim, control_table(sched, lim, phase_law(reference))


def _pushes(rng: np.random.Generator, m: int, b: int) -> np.ndarray:
    """Forces (m, B, 2) N: noise, run 1 tripping 15 N at tick 400, run 3 at tick 650."""
    push = rng.normal(0.0, 3.0, (m, b, 2))
    push[400:, 1] = 30.0
    push[650:, 3] = -25.0
    return push


@pytest.mark.parametrize("reference", ["clock", "progress"])
@pytest.mark.parametrize("tank", [False, True])
def test_batch_controller_with_stops_equals_each_run_alone(reference: str, tank: bool) -> None:
    """The controller (its constants as 0-d arrays on the array path, the loop's one-count
    stop test, the tank's K_a in the TN frame once per tick) on B runs side by side, two of
    them tripping the force limit at different ticks, commands and logs bit for bit what
    each run does alone on Python floats (an ideal robot: no libm function in the loop)."""
    from rlfd_cli.control.energy import TankSettings, make_controller
    from rlfd_cli.robot.loop import logged_state, run_assisted, run_assisted_batch
    from rlfd_cli.tickmath import ArrayOps
    from sim_helpers import FakeRobot

    mu, lim, table = _moving_table(reference)
    settings = TankSettings(enabled=tank)
    b, m = 4, 1100
    rng = np.random.default_rng(8)
    push = _pushes(rng, m, b)
    state = logged_state(table, settings)
    together = run_assisted_batch(FakeRobot(push, mu[0]), make_controller(
        table, lim, settings, ops=ArrayOps, batch=b), m, b, state)
    stops = []
    for k in range(b):
        alone = run_assisted(FakeRobot(push[:, k], mu[0]), make_controller(table, lim, settings),
                             m, state)
        got = together[k]
        stops.append(alone.stop_reason)
        assert (got.stop_reason, got.stop_time) == (alone.stop_reason, alone.stop_time)
        for key in ("t", "position", "command", "force", "e"):
            assert np.array_equal(getattr(got, key), getattr(alone, key)), (k, key)
        for key in state:
            assert np.array_equal(got.extra[key], alone.extra[key]), (k, key)
    assert stops[1] != "none" and stops[3] != "none" and stops[0] == stops[2] == "none"


@pytest.mark.parametrize("reference", ["clock", "progress"])
def test_batch_robot_with_stops_follows_each_run_alone(reference: str) -> None:
    """The simulated robot and hand (constants as 0-d arrays on the array path) on B runs
    side by side stop at the same ticks as each run alone on floats and follow it bit for
    bit (both paths take numpy's tanh: rlfd_cli.tickmath)."""
    from rlfd_cli.control.energy import TankSettings, make_controller
    from rlfd_cli.robot.loop import run_assisted, run_assisted_batch
    from rlfd_cli.sim.people import ImpedanceHand
    from rlfd_cli.sim.robot import RobotParameters, simulated_robot
    from rlfd_cli.tickmath import ArrayOps

    mu, lim, table = _moving_table(reference)
    b, m = 4, 1100
    rng = np.random.default_rng(9)
    plan = mu[np.minimum(np.arange(m), mu.shape[0] - 1)][:, None, :] + rng.normal(
        0, 2e-3, (1, b, 2))
    vel = np.gradient(plan, 1e-3, axis=0)
    push = _pushes(rng, m, b)
    stiff, damp = np.array([300.0, 0.0, 150.0, 0.0]), np.array([15.0, 0.0, 8.0, 0.0])
    noise = rng.normal(0.0, 0.05, (2, m, b))
    params = RobotParameters()

    def robot(cols):
        one = isinstance(cols, int)
        pick = (lambda a: a[:, cols].tolist()) if one else (lambda a: a)
        hand = ImpedanceHand((pick(plan[..., 0]), pick(plan[..., 1]), pick(vel[..., 0]),
                              pick(vel[..., 1])), (pick(push[..., 0]), pick(push[..., 1])),
                             float(stiff[cols]) if one else stiff,
                             float(damp[cols]) if one else damp, 40.0,
                             *(() if one else (ArrayOps,)))
        begin = (float(plan[0, cols, 0]), float(plan[0, cols, 1])) if one else \
            (plan[0, :, 0].copy(), plan[0, :, 1].copy())
        return simulated_robot(params, hand, begin, (noise[0][:, cols], noise[1][:, cols]))

    together = run_assisted_batch(robot(slice(None)), make_controller(
        table, lim, TankSettings(), ops=ArrayOps, batch=b), m, b)
    stops = []
    for k in range(b):
        alone = run_assisted(robot(k), make_controller(table, lim, TankSettings()), m)
        got = together[k]
        stops.append(alone.stop_reason)
        assert got.stop_reason == alone.stop_reason and got.t.shape == alone.t.shape
        for key in ("position", "command", "force", "e"):
            np.testing.assert_allclose(getattr(got, key), getattr(alone, key), rtol=1e-9,
                                       atol=1e-12, err_msg=f"run {k} {key}")
    assert stops[1] != "none" and stops[3] != "none" and stops[0] == stops[2] == "none"


@pytest.mark.parametrize("reference", ["clock", "progress"])
def test_per_run_stiffness_is_read_through_the_gathered_table(reference: str) -> None:
    """PerRunTNVIC (practise: each run its own k_t, k_n) on the progress reference, where
    the table is gathered once per tick, commands what each run's own TNVIC does alone on
    floats, bit for bit (the gather once read the shared table's 1/k for every run)."""
    from rlfd_cli.control.phase import phase_law
    from rlfd_cli.control.tnvic import TNVIC, control_table
    from rlfd_cli.sim.practice import PerRunTNVIC
    from sim_helpers import limits, make_schedule

    n, b = 500, 3
    t = np.arange(n) * 1e-3
    mu = np.column_stack([0.1 + 0.2 * t, 0.1 + 0.05 * np.sin(3 * t)])
    theta = np.arctan2(np.gradient(mu[:, 1]), np.gradient(mu[:, 0]))
    k_t = np.column_stack([np.full(n, 800.0), 200.0 + 300 * t, np.full(n, 1500.0)])
    k_n = np.column_stack([np.full(n, 1200.0), np.full(n, 300.0), 900.0 + 500 * t])
    lim = limits()
    law = phase_law(reference)
    shared = control_table(make_schedule(mu, theta, 800.0, 1200.0), lim, law)
    batch = PerRunTNVIC(shared, lim, k_t, k_n)
    alone = [TNVIC(control_table(make_schedule(mu, theta, k_t[:, k], k_n[:, k]), lim, law),
                   lim) for k in range(b)]
    rng = np.random.default_rng(10)
    hand = mu[None] + rng.normal(0.0, 2e-3, (b, n, 2))
    force = rng.normal(0.0, 4.0, (b, n, 2))
    for i in range(n):
        got = batch.step(hand[:, i, 0], hand[:, i, 1], force[:, i, 0], force[:, i, 1])
        for k, ctrl in enumerate(alone):
            one = ctrl.step(*(float(v) for v in (hand[k, i, 0], hand[k, i, 1],
                                                  force[k, i, 0], force[k, i, 1])))
            assert (got[0][k], got[1][k], batch.e1[k]) == (one[0], one[1], ctrl.e1)


@pytest.mark.parametrize("nv", [1, 5, 16, 17, 443])
def test_nearest_vertex_is_the_brute_force_first_argmin(nv: int) -> None:
    """Chunk-bounded nearest vertices equal the brute-force argmin (first of equals) on a
    path that rests (repeated vertices: exact ties), points on vertices, between them and
    far off; and the path distance built on them equals the brute-force one."""
    rng = np.random.default_rng(11)
    s = np.linspace(0.0, 1.0, nv)
    v = np.column_stack([0.1 + 0.3 * s, 0.1 + 0.1 * np.sin(5 * s)])
    v[: nv // 4] = v[0]  # at rest at the start: ties
    v[-(nv // 5 or 1):] = v[-1]
    p = np.vstack([v[rng.integers(0, nv, 40)],  # on vertices
                   v[rng.integers(0, nv, 200)] + rng.normal(0.0, 3e-3, (200, 2)),
                   rng.uniform(-1.0, 1.0, (60, 2)),  # anywhere
                   v[:1].repeat(5, axis=0) + np.array([1e-3, 0.0])])  # off a rest
    d2 = (p[:, :1] - v[None, :, 0]) ** 2 + (p[:, 1:] - v[None, :, 1]) ** 2
    brute = np.argmin(d2, axis=1)
    for chunk in (1, 3, 16, 64):
        assert np.array_equal(polyline.nearest_vertex(p, v, chunk), brute), chunk
    if nv >= 2:
        mu = np.repeat(v, 25, axis=0)[: 25 * (nv - 1) + 1]  # mu[::25] gives v back
        got = polyline.path_distance(p[:, 0], p[:, 1], mu)
        k = brute
        best = np.sqrt(d2[np.arange(k.shape[0]), k])
        last = nv - 1
        for lo, hi in ((np.maximum(k - 1, 0), k), (k, np.minimum(k + 1, last))):
            a0, seg = v[lo], v[hi] - v[lo]
            length2 = np.einsum("ij,ij->i", seg, seg)
            u = np.einsum("ij,ij->i", p - a0, seg) / np.where(length2 > 0, length2, 1.0)
            foot = a0 + np.clip(u, 0.0, 1.0)[:, None] * seg
            best = np.minimum(best, np.hypot(*(p - foot).T))
        assert np.array_equal(got, best)
