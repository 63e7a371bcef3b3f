"""``rlfd check``: the Monte Carlo's pieces against independent computations, and the
command end to end on a copy of the sample session (small run counts: the Monte Carlo in
tests is a handful of runs; the measured numbers are in the README and benchmarks)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import h5py
import numpy as np
import pytest
from scipy.stats import binomtest

from conftest import run_cli
from rlfd_cli.files.session import read_session
from rlfd_cli.files.task import task_from_text
from rlfd_cli.geometry import evaluate_path
from rlfd_cli.sim.montecarlo import first_passages, simulate_chunk
from rlfd_cli.sim.pushes import DIAGONALS, PATIENT_SHARE, Push, draw_push, push_force
from rlfd_cli.sim.scenarios import run_rng
from rlfd_cli.workflow.check_replay import replay_one
from rlfd_cli.workflow.checking import CheckOptions, make_setup, wilson

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data" / "session.h5"
F_MAX = 10.0


@pytest.fixture(scope="module")
def sample():
    with read_session(SAMPLE) as reader:
        schedule = reader.model().schedule
        task = task_from_text(reader.task_text(), "sample")
    return schedule, task


# -- statistics and scenarios ---------------------------------------------------------------
@pytest.mark.parametrize(("k", "n"), [(0, 1000), (1, 1000), (17, 200), (139, 1000), (50, 50),
                                      (3, 7)])
def test_wilson_interval_matches_scipy(k: int, n: int) -> None:
    expected = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    lo, hi = wilson(k, n)
    assert lo == pytest.approx(expected.low, abs=1e-12)
    assert hi == pytest.approx(expected.high, abs=1e-12)
    # No collision in n runs: the upper bound is z^2 / (n + z^2) (hand-derived).
    if k == 0:
        z2 = 1.959963984540054**2
        assert lo == 0.0 and hi == pytest.approx(z2 / (n + z2), rel=1e-12)


def test_pushes_are_reproducible_per_run_and_cover_the_circle() -> None:
    draws = [draw_push(run_rng(3, k), k, F_MAX, 10.0) for k in range(3000)]
    assert draws == [draw_push(run_rng(3, k), k, F_MAX, 10.0) for k in range(3000)]
    for k, (a, b) in enumerate(DIAGONALS):  # runs 0-3: the paper's worst case
        assert draws[k].kind == "diagonal" and draws[k].magnitude == F_MAX
        assert draws[k].direction == pytest.approx(math.atan2(b, a))
    rest = draws[4:]
    patients = sum(p.kind == "patient" for p in rest) / len(rest)
    assert abs(patients - PATIENT_SHARE) < 0.02
    pushes = [p for p in rest if p.kind != "patient"]
    mags = np.array([p.magnitude for p in pushes])
    assert np.all((mags > 0) & (mags <= F_MAX)) and abs(np.mean(mags == F_MAX) - 0.5) < 0.04
    octant = np.floor(np.array([p.direction for p in pushes]) / (np.pi / 4)).astype(int)
    assert np.all(np.bincount(octant, minlength=8) > 0.09 * len(pushes))  # all directions
    freqs = np.array([p.freq_hz for p in pushes if p.kind != "constant"])
    assert freqs.min() >= 0.2 and freqs.max() <= 5.0 and freqs.max() > 4 and freqs.min() < 0.3
    assert {p.kind for p in pushes} == {"constant", "square", "sine"}
    assert {p.frame for p in pushes} == {"tn", "world"}


@pytest.mark.parametrize("kind", ["constant", "square", "sine"])
def test_push_force_in_the_tn_frame_turns_with_the_path(kind: str) -> None:
    t = np.arange(5000) * 1e-3
    theta = 0.8 * t  # the path turns
    push = Push(kind, "tn", 7.0, 2.0, 1.3, 0.4, 1.0)
    f = push_force(push, theta, t, None, F_MAX)
    c, s = np.cos(theta), np.sin(theta)
    f_t = c * f[:, 0] + s * f[:, 1]
    f_n = c * f[:, 1] - s * f[:, 0]
    before = t < 1.0
    assert np.all(f[before] == 0)
    arg = 2 * np.pi * 1.3 * (t - 1.0) + 0.4
    wave = {"constant": np.ones_like(t), "sine": np.sin(arg),
            "square": np.where(np.sin(arg) >= 0, 1.0, -1.0)}[kind]
    np.testing.assert_allclose(f_t[~before], 7.0 * math.cos(2.0) * wave[~before], atol=1e-12)
    np.testing.assert_allclose(f_n[~before], 7.0 * math.sin(2.0) * wave[~before], atol=1e-12)
    world = push_force(Push(kind, "world", 7.0, 2.0, 1.3, 0.4, 1.0), theta, t, None, F_MAX)
    np.testing.assert_allclose(world[~before, 0], 7.0 * math.cos(2.0) * wave[~before],
                               atol=1e-12)
    shaken = push_force(Push(kind, "world", F_MAX, 2.0, 1.3, 0.4, 0.0), theta, t,
                        np.full((t.size, 2), 3.0), F_MAX)
    assert np.hypot(*shaken.T).max() <= F_MAX * (1 + 1e-12)  # the patient's maximum


def test_first_passages_agree_with_evaluate_path(sample) -> None:
    _, task = sample
    rng = np.random.default_rng(1)
    t = np.linspace(0, 1, 800)[:, None]
    start, end = np.array(task.start), np.array(task.goal.position)
    x1 = start[0] + (end[0] - start[0]) * t + rng.normal(0, 0.003, (800, 6)).cumsum(axis=0)
    x2 = start[1] + (end[1] - start[1]) * t ** 0.5 + rng.normal(0, 0.003, (800, 6)).cumsum(0)
    for gap in task.gaps:
        batch = first_passages(x1, x2, gap)
        for b in range(6):
            outcome = evaluate_path(np.column_stack([x1[:, b], x2[:, b]]), task)
            step = outcome.passage_index[gap.name]
            assert (step is None) == (not np.isfinite(batch[b]))
            if step is not None:
                assert math.floor(batch[b]) == step


@pytest.mark.slow
def test_side_by_side_runs_equal_the_same_runs_alone(sample) -> None:
    schedule, task = sample
    setup = make_setup(schedule, task, CheckOptions())
    patient = next(k for k in range(4, 200)
                   if draw_push(run_rng(0, k), k, F_MAX, task.movement_time).kind == "patient")
    indices = [0, 5, 6, patient]
    res = simulate_chunk(setup.table, setup.limits, task, schedule.f_max, 0, indices,
                         (schedule.sigma_t, schedule.sigma_n), side_by_side=True)
    assert res.pushes[-1].kind == "patient"
    for row, k in enumerate(indices):
        push, log, outcome = replay_one(setup, 0, k)
        assert push == res.pushes[row]
        got = [outcome.min_clearance[g] for g in task.gap_names]
        np.testing.assert_allclose(res.clearance[row], got, rtol=0, atol=1e-12)
        final = np.hypot(*(log.position[-1] - np.array(task.goal.position)))
        assert res.final_distance[row] == pytest.approx(final, abs=1e-9)


@pytest.mark.slow
def test_tank_runs_generate_no_net_energy(sample) -> None:
    from rlfd_cli.control.energy import TankSettings

    schedule, task = sample
    setup = make_setup(schedule, task, CheckOptions(tank=TankSettings(True, t_max=0.05)))
    res = simulate_chunk(setup.table, setup.limits, task, schedule.f_max, 2, [0, 1, 7, 8],
                         (schedule.sigma_t, schedule.sigma_n), setup.tank)
    assert np.all(res.audit["max_net_generated_j"] <= 1e-12)


# -- the command ----------------------------------------------------------------------------
@pytest.mark.slow
def test_check_end_to_end_json_exit_codes_inspect_and_replay(sample_session: Path) -> None:
    # Two simulation workers here, one below: the same runs, stored the same.
    proc = run_cli("check", sample_session, "--runs", "6", "--seed", "1", "--json",
                   "--workers", "2")
    doc = json.loads(proc.stdout)
    for key in ("runs", "collision_probability", "collision_ci95", "goal_rate",
                "min_clearance_m", "per_gap", "worst"):
        assert key in doc
    assert doc["runs"] == 6 and set(doc["min_clearance_m"]) == {"p0", "p1", "p50"}
    assert set(doc["per_gap"]) == {"C", "D"}
    lo, hi = doc["collision_ci95"]
    assert lo <= doc["collision_probability"] <= hi
    # Exit 0 exactly when it passed (no collision by default), else 7 with one line.
    assert proc.returncode == (0 if doc["collisions"] == 0 else 8)
    if proc.returncode:
        assert proc.stderr.count("\n") == 1 and "collided" in proc.stderr
    relaxed = run_cli("check", sample_session, "--runs", "6", "--seed", "1", "--workers", "1",
                      "--max-collision-probability", "1")
    assert relaxed.returncode == 0 and "PASSED" in relaxed.stdout
    with h5py.File(sample_session, "r") as h5:
        two, one = h5["checks/check_001"], h5["checks/check_002"]
        assert sorted(two) == sorted(one) and "clearance" in two
        for name in two:
            np.testing.assert_array_equal(two[name][()], one[name][()], err_msg=name)
    inspected = json.loads(run_cli("inspect", sample_session, "--json").stdout)
    assert inspected["latest_check"]["name"] == "check_002"
    assert inspected["latest_check"]["runs"] == 6
    assert "latest check check_002" in run_cli("inspect", sample_session).stdout
    worst = doc["worst"][0]
    replayed = json.loads(run_cli("check", sample_session, "--replay", str(worst["run_index"]),
                                  "--json").stdout)
    for gap, value in worst["min_clearance_m"].items():
        assert replayed["min_clearance_m"][gap] == pytest.approx(value, abs=1e-12)
    assert replayed["push"] == worst["push"]
    # the stored replay is a valid run for every reader (verify, inspect, report)
    verified = run_cli("inspect", sample_session, "--verify", "--json")
    assert verified.returncode == 0, verified.stderr
    runs = json.loads(verified.stdout)["assistance"]
    assert runs[-1]["name"] == replayed["run"] and runs[-1]["mode"] == "check_replay"
    with read_session(sample_session) as reader:  # it ran with the check's wall floor
        assert reader.run_attrs(replayed["run"])["wall_floor_factor"] == \
            doc["settings"]["wall_floor_factor"] == 1.0


@pytest.mark.slow
def test_assist_refuses_and_uses_the_checked_settings(sample_session: Path) -> None:
    refused = run_cli("assist", sample_session, "--trials", "1")
    assert refused.returncode == 8 and "refusing to assist" in refused.stderr
    unchecked = run_cli("assist", sample_session, "--trials", "1", "--unchecked")
    assert unchecked.returncode in (0, 7, 9) and "running unchecked" in unchecked.stderr
    passed = run_cli("check", sample_session, "--runs", "4", "--stiffness-rise-limit", "1000",
                     "--max-collision-probability", "1", "--workers", "1")
    assert passed.returncode == 0, passed.stderr
    used = run_cli("assist", sample_session, "--trials", "1", "--json")
    assert used.returncode in (0, 7, 9), used.stderr
    assert "stiffness-rise limit 1000 N/m/s" in used.stderr
    with read_session(sample_session) as reader:
        last = reader.run_attrs(reader.run_names()[-1])
    assert last["limits"]["stiffness_rise_limit"] == 1000.0
    assert set(last["min_clearance_m"]) == {"C", "D"} and "net_generated_j" in last["energy"]


@pytest.mark.slow
def test_tune_walks_the_ladder_and_records_what_passed(sample_session: Path) -> None:
    proc = run_cli("check", sample_session, "--runs", "4", "--tune", "--json", "--workers", "1")
    doc = json.loads(proc.stdout)
    tried = doc["tune"]["tried"]
    assert tried[0]["description"] == "none (the learnt schedule)"
    assert all(not t["passed"] for t in tried[:-1])  # stops at the first that passes
    assert proc.returncode == (0 if doc["tune"]["found"] else 8)
    with read_session(sample_session) as reader:
        attrs = reader.check_attrs(reader.check_names()[-1])
    assert attrs["tuned"] and attrs["tuning"] == tried[-1]["tuning"]


def test_help_states_the_units() -> None:
    flat = " ".join(run_cli("check", "--help").stdout.split())
    for fragment in ("[N]", "(m in --json and the session, shown in mm)", "[J]", "[N/m/s]",
                     "Exit 0 when it passes, 8"):
        assert fragment in flat


@pytest.mark.parametrize(("args", "words"), [
    (["--runs", "0"], "--runs"),
    (["--replay", "3"], "no check to replay"),
    (["--max-collision-probability", "2"], "--max-collision-probability"),
])
def test_bad_input_is_one_line_and_exit_2(sample_session: Path, args: list[str],
                                          words: str) -> None:
    proc = run_cli("check", sample_session, *args)
    assert proc.returncode == 2 and words in proc.stderr
    assert proc.stderr.strip().count("\n") == 0 and "Traceback" not in proc.stderr


@pytest.mark.slow
def test_a_check_counts_only_on_the_layout_it_checked(sample_session: Path) -> None:
    """A plain model's schedule is the same on every layout, so fit id and schedule digest
    alone took a check on the session's layout for one on another (found by the layout
    study: assist --require-check on a layout whose walls the check never saw)."""
    other = ROOT / "sample_data" / "layouts" / "two-gaps-v03.yaml"
    passed = run_cli("check", sample_session, "--runs", "4", "--stiffness-rise-limit", "1000",
                     "--max-collision-probability", "1", "--workers", "1")
    assert passed.returncode == 0, passed.stderr
    refused = run_cli("assist", sample_session, "--task", other, "--trials", "1")
    assert refused.returncode == 8, refused.stderr
    assert "no check on layout two-gaps-v03" in refused.stderr
    failed = run_cli("check", sample_session, "--task", other, "--runs", "4",
                     "--max-collision-probability", "0", "--workers", "1")
    assert failed.returncode == 8, failed.stderr
    own = run_cli("assist", sample_session, "--trials", "1")  # still passes here
    assert own.returncode in (0, 7, 9), own.stderr
    assert "refusing" not in own.stderr


@pytest.mark.slow
def test_replay_keeps_the_checks_force_trip(sample_session: Path) -> None:
    """A replay runs under the limits its check ran with (the stored ``limits``): a run the
    check's 9 N trip stopped stops again (it went on to B under the default 25 N trip), and
    comes as close to each wall as in the check, to within the one reading at the stop tick
    that the check's paths keep and a stored run does not (0.1 mm)."""
    done = run_cli("check", sample_session, "--runs", "7", "--seed", "3", "--force-trip", "9",
                   "--tank", "--workers", "1", "--max-collision-probability", "1")
    assert done.returncode == 0, done.stderr
    with h5py.File(sample_session, "r") as h5:
        check = h5["checks"][sorted(h5["checks"])[-1]]
        stopped = [int(i) for i, ok, hit in zip(check["run_index"][()], check["success"][()],
                                               check["collided"][()], strict=True)
                   if not ok and not hit]
        clearance = {int(i): row for i, row in zip(check["run_index"][()],
                                                   check["clearance"][()], strict=True)}
    assert stopped, "no run of this check was stopped by the trip"
    replayed = json.loads(run_cli("check", sample_session, "--replay", str(stopped[0]),
                                  "--json").stdout)
    assert replayed["goal_reached"] is False and replayed["collisions"] == 0
    for j, gap in enumerate(replayed["check_min_clearance_m"]):  # the task's gap order
        assert replayed["check_min_clearance_m"][gap] == pytest.approx(
            clearance[stopped[0]][j], abs=1e-12)
        assert replayed["min_clearance_m"][gap] == pytest.approx(clearance[stopped[0]][j],
                                                                 abs=1e-4)


def test_a_check_whose_runs_do_not_reach_b_warns(sample_session: Path) -> None:
    """A check can pass on collisions while its runs only stopped (a 0.1 N force trip stops
    every one at once): it says so, with the settings that assist would then use."""
    done = run_cli("check", sample_session, "--runs", "4", "--force-trip", "0.1",
                   "--workers", "1")
    assert done.returncode == 0 and "PASSED" in done.stdout, done.stderr
    assert "protective stops 4" in done.stdout
    assert "warning: " in done.stderr and "only 0% of the runs reached B" in done.stderr
    assert "force trip 0.1 N" in done.stderr
