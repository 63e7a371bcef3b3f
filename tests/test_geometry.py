"""Task geometry: hand-made cases with hand-derived answers, and properties.

Most hand-made cases use the gap ``G``: a vertical wall (``wall_angle_deg`` 90) through
(0.5, 0.5) of length 0.5 with an opening 0.25 wide. So the wall is x1 = 0.5, x2 in
[0.25, 0.75]; the opening is x2 in (0.375, 0.625); the solid pieces are x2 in
[0.25, 0.375] and [0.625, 0.75]. These numbers are exact in binary floating point, so the
edge cases below are exactly on the edges.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from rlfd_cli.files.task import load_task
from rlfd_cli.geometry import (
    PathOutcome,
    collision_episodes,
    count_episodes,
    crossings,
    evaluate_path,
    inside_workspace,
    min_clearance_batch,
    opening_segment,
    passage_normal,
    segment_distance,
    segments_distance,
    swept_distance,
    to_gap_frame,
    unit_vector,
    wall_contact,
    wall_direction,
    wall_distance,
    wall_pieces,
    wall_segment,
)
from rlfd_cli.task.model import Gap, Task

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "task_two_gaps.yaml"
UNIT_SQUARE = {"x1": [0.0, 1.0], "x2": [0.0, 1.0]}
RADIUS = 0.015625  # 2**-6 m, so that distances below are exact


def gap_data(name: str = "G", centre: tuple[float, float] = (0.5, 0.5), width: float = 0.25,
             angle: float = 90.0, length: float = 0.5) -> dict[str, Any]:
    return {"name": name, "centre": list(centre), "width": width, "wall_angle_deg": angle,
            "wall_length": length}


def make_gap(**kwargs: Any) -> Gap:
    return Gap.model_validate(gap_data(**kwargs))


def make_task(*gaps: dict[str, Any], radius: float = 0.0, goal: tuple[float, float] = (0.875, 0.5),
              tolerance: float = 0.0625, workspace: dict[str, Any] = UNIT_SQUARE,
              start: tuple[float, float] = (0.125, 0.5)) -> Task:
    return Task.model_validate({
        "task_id": "test", "workspace": workspace, "start": list(start),
        "goal": {"position": list(goal), "tolerance": tolerance}, "decoy": list(goal),
        "movement_time": 10.0, "handle_radius": radius, "gaps": list(gaps or [gap_data()]),
    })


def run(points: list[tuple[float, float]], task: Task | None = None) -> PathOutcome:
    return evaluate_path(np.array(points, dtype=float), task or make_task())


G = make_gap()


# --- the parts of a gap -------------------------------------------------------------------


def test_parts_of_a_vertical_gap() -> None:
    np.testing.assert_array_equal(wall_direction(G), [0.0, 1.0])
    np.testing.assert_array_equal(passage_normal(G), [-1.0, 0.0])
    np.testing.assert_array_equal(wall_segment(G), [[0.5, 0.25], [0.5, 0.75]])
    np.testing.assert_array_equal(opening_segment(G), [[0.5, 0.375], [0.5, 0.625]])
    np.testing.assert_array_equal(
        wall_pieces(G), [[[0.5, 0.25], [0.5, 0.375]], [[0.5, 0.625], [0.5, 0.75]]]
    )
    assert wall_pieces(G).shape == (2, 2, 2)


def test_parts_of_a_horizontal_gap() -> None:
    gap = make_gap(angle=0.0)
    np.testing.assert_array_equal(passage_normal(gap), [0.0, 1.0])
    np.testing.assert_array_equal(
        wall_pieces(gap), [[[0.25, 0.5], [0.375, 0.5]], [[0.625, 0.5], [0.75, 0.5]]]
    )


@pytest.mark.parametrize(("angle", "expected"), [
    (0, (1, 0)), (90, (0, 1)), (180, (-1, 0)), (270, (0, -1)), (-90, (0, -1)),
    (360, (1, 0)), (-360, (1, 0)), (450.0, (0, 1)),
])
def test_unit_vector_is_exact_for_right_angles(angle: float, expected: tuple[int, int]) -> None:
    np.testing.assert_array_equal(unit_vector(angle), expected)


def test_parts_of_a_rotated_gap() -> None:
    gap = make_gap(centre=(0.45, 0.4), width=0.1, angle=37.0, length=0.4)
    u = np.array([math.cos(math.radians(37)), math.sin(math.radians(37))])
    np.testing.assert_allclose(wall_direction(gap), u)
    normal = passage_normal(gap)
    assert abs(normal @ u) < 1e-15 and abs(np.hypot(*normal) - 1) < 1e-15
    assert u[0] * normal[1] - u[1] * normal[0] > 0  # u turned by +90 degrees
    pieces = wall_pieces(gap)
    np.testing.assert_allclose(pieces[0], [gap.centre_array - 0.2 * u, gap.centre_array - 0.05 * u])
    np.testing.assert_allclose(pieces[1], [gap.centre_array + 0.05 * u, gap.centre_array + 0.2 * u])
    np.testing.assert_allclose(opening_segment(gap), [pieces[0][1], pieces[1][0]])


# --- crossings and collisions, by hand ----------------------------------------------------


def test_path_through_the_opening_passes_without_collision() -> None:
    path = [(0.25, 0.5), (0.75, 0.5)]
    outcome = run(path)
    assert outcome.passed == {"G": True} and outcome.passage_index == {"G": 0}
    assert outcome.collisions == 0 and outcome.collisions_by_gap == {"G": 0}
    np.testing.assert_array_equal(crossings(path, opening_segment(G), closed=False), [0])


@pytest.mark.parametrize(("x2", "piece"), [(0.3, 0), (0.7, 1), (0.25, 0), (0.75, 1)])
def test_path_hitting_a_wall_piece(x2: float, piece: int) -> None:
    # 0.25 and 0.75 are the wall's end points: the pieces are closed, so these hit.
    path = [(0.25, x2), (0.4, x2), (0.6, x2), (0.75, x2)]
    outcome = run(path)
    assert outcome.collisions == 1 and outcome.passed == {"G": False}
    assert outcome.passage_index == {"G": None}
    np.testing.assert_array_equal(crossings(path, wall_pieces(G)[piece]), [1])
    assert crossings(path, wall_pieces(G)[1 - piece]).size == 0
    samples, steps = wall_contact(path, G)
    assert not samples.any()
    np.testing.assert_array_equal(steps, [False, True, False])


@pytest.mark.parametrize("path", [
    [(0.25, 0.5), (0.25, 0.875), (0.75, 0.875), (0.75, 0.5)],  # around the top end
    [(0.25, 0.5), (0.25, 0.125), (0.75, 0.125), (0.75, 0.5)],  # around the bottom end
    [(0.25, 0.76), (0.75, 0.76)],  # 1 cm beyond the top end
    [(0.25, 0.6), (0.75, 1.0)],  # a diagonal crossing the wall line at x2 = 0.8
])
def test_path_around_the_end_of_the_wall(path: list[tuple[float, float]]) -> None:
    outcome = run(path)
    assert outcome.collisions == 0 and outcome.passed == {"G": False}


@pytest.mark.parametrize("edge", [0.375, 0.625])
def test_crossing_exactly_at_an_opening_edge_hits_the_wall(edge: float) -> None:
    path = [(0.25, edge), (0.75, edge)]
    outcome = run(path)
    assert outcome.collisions == 1 and outcome.passed == {"G": False}
    assert crossings(path, opening_segment(G), closed=False).size == 0
    np.testing.assert_array_equal(crossings(path, opening_segment(G), closed=True), [0])
    inside = edge + (0.001 if edge < 0.5 else -0.001)
    outcome = run([(0.25, inside), (0.75, inside)])
    assert outcome.collisions == 0 and outcome.passed == {"G": True}


def test_a_sample_on_the_opening_line_passes_once_at_the_step_leaving_it() -> None:
    outcome = run([(0.25, 0.5), (0.5, 0.5), (0.75, 0.5)])
    assert outcome.passed == {"G": True} and outcome.passage_index == {"G": 1}
    outcome = run([(0.75, 0.5), (0.5, 0.5), (0.5, 0.55), (0.25, 0.5)])  # along the line
    assert outcome.passage_index == {"G": 2}


@pytest.mark.parametrize("x1", [0.25, 0.75])
def test_touching_the_opening_line_and_going_back_is_no_passage(x1: float) -> None:
    path = [(x1, 0.5), (0.5, 0.5), (x1, 0.55)]
    assert run(path).passed == {"G": False}
    assert crossings(path, opening_segment(G), closed=True).size == 0


@pytest.mark.parametrize("x1", [0.25, 0.75])
def test_touching_a_wall_piece_from_either_side_is_one_collision(x1: float) -> None:
    outcome = run([(x1, 0.3), (0.5, 0.3), (x1, 0.2)])
    assert outcome.collisions == 1 and outcome.passed == {"G": False}


def test_sliding_along_a_wall_piece_is_one_collision() -> None:
    path = [(0.25, 0.3), (0.5, 0.26), (0.5, 0.3), (0.5, 0.37), (0.25, 0.37)]
    samples, steps = wall_contact(path, G)
    np.testing.assert_array_equal(samples, [False, True, True, True, False])
    # The swept segments to and from the wall reach it at their ends: in contact too.
    np.testing.assert_array_equal(steps, [True, True, True, True])
    assert run(path).collisions == 1
    assert collision_episodes(path, G) == 1


def test_wiggling_across_a_wall_twice_is_two_collisions() -> None:
    wiggle = [(0.25, 0.3), (0.75, 0.3), (0.75, 0.32), (0.25, 0.32)]
    np.testing.assert_array_equal(wall_contact(wiggle, G)[1], [True, False, True])
    assert run(wiggle).collisions == 2
    thrice = [*wiggle, (0.25, 0.34), (0.75, 0.34)]
    assert run(thrice).collisions == 3
    # Through and straight back: the point handle was clear of the wall at the sample between.
    assert run([(0.25, 0.3), (0.75, 0.3), (0.25, 0.32)]).collisions == 2


def test_through_and_back_while_touching_is_one_collision() -> None:
    # A disc handle whose sample beyond the wall still touches it never left the wall.
    path = [(0.25, 0.3), (0.51, 0.3), (0.25, 0.32)]
    samples, steps = wall_contact(path, G, RADIUS)
    np.testing.assert_array_equal(samples, [False, True, False])
    np.testing.assert_array_equal(steps, [True, True])
    assert evaluate_path(np.array(path), make_task(radius=RADIUS)).collisions == 1
    assert run(path).collisions == 2


def test_collisions_are_counted_per_gap() -> None:
    task = make_task(gap_data("C", centre=(0.25, 0.5)), gap_data("D", centre=(0.75, 0.5)))
    # Through C's lower piece, back through C's opening (a passage: the direction does not
    # matter), through it again, then through D's upper piece.
    path = [(0.125, 0.3), (0.375, 0.3), (0.375, 0.5), (0.125, 0.5), (0.375, 0.5),
            (0.625, 0.7), (0.875, 0.7)]
    outcome = run(path, task)
    assert outcome.collisions_by_gap == {"C": 1, "D": 1} and outcome.collisions == 2
    assert outcome.passed == {"C": True, "D": False}
    assert outcome.passage_index == {"C": 2, "D": None}


@pytest.mark.parametrize(("flags", "episodes"), [
    ([], 0), ([False], 0), ([True], 1), ([True, True, True], 1), ([False, True, False], 1),
    ([True, False, True], 2), ([False, True, True, False, True, False, False, True], 3),
])
def test_count_episodes(flags: list[bool], episodes: int) -> None:
    assert count_episodes(np.array(flags, dtype=bool)) == episodes


# --- rotated gaps: paths built in the gap's frame -----------------------------------------

ROTATED = gap_data(centre=(0.45, 0.4), width=0.1, angle=37.0, length=0.4)


def to_world(frame_points: list[tuple[float, float]], gap: Gap) -> np.ndarray:
    """Points given as (s, n) in the gap's frame, in the plane."""
    sn = np.array(frame_points, dtype=float)
    return gap.centre_array + sn[:, :1] * wall_direction(gap) + sn[:, 1:] * passage_normal(gap)


@pytest.mark.parametrize(("s", "passed", "collisions"), [
    (0.0, True, 0), (0.03, True, 0), (-0.049, True, 0),  # the opening is |s| < 0.05
    (0.051, False, 1), (0.15, False, 1), (-0.19, False, 1),  # the pieces 0.05 <= |s| <= 0.2
    (0.21, False, 0), (-0.3, False, 0),  # beyond the ends
])
@pytest.mark.parametrize("direction", [1, -1])
def test_rotated_gap(s: float, passed: bool, collisions: int, direction: int) -> None:
    task = make_task(ROTATED)
    gap = task.gaps[0]
    path = to_world([(s, -0.1 * direction), (s, -0.02 * direction), (s, 0.1 * direction)], gap)
    np.testing.assert_allclose(to_gap_frame(path, gap)[:, 0], s, atol=1e-14)
    outcome = evaluate_path(path, task)
    assert outcome.passed == {"G": passed} and outcome.collisions == collisions
    assert outcome.passage_index == {"G": 1 if passed else None}
    piece = 1 if s > 0 else 0
    expected = [1] if collisions else []
    np.testing.assert_array_equal(crossings(path, wall_pieces(gap)[piece]), expected)


def test_rotated_gap_with_a_handle_radius() -> None:
    task = make_task(ROTATED, radius=0.02)
    gap = task.gaps[0]
    # Along the wall 1 cm in front of piece 1, never crossing the wall line.
    along = to_world([(0.3, 0.01), *((s, 0.01) for s in np.linspace(0.2, 0.06, 8)), (0.0, 0.1)],
                     gap)
    assert crossings(along, wall_segment(gap)).size == 0
    assert evaluate_path(along, task).collisions == 1
    assert evaluate_path(along, make_task(ROTATED)).collisions == 0  # a point handle


# --- handle radius ------------------------------------------------------------------------



@pytest.mark.parametrize(("x1", "collisions"), [
    (0.49, 1),  # 1 cm in front of the lower piece: closer than the radius
    (0.5 - RADIUS, 0),  # exactly one radius away: touching is not contact (distance < r)
    (0.5 - RADIUS + 1e-6, 1),
    (0.45, 0),
])
def test_handle_radius_contact_without_crossing(x1: float, collisions: int) -> None:
    path = [(0.25, 0.3), *((x1, y) for y in np.linspace(0.28, 0.36, 9)), (0.25, 0.36)]
    task = make_task(radius=RADIUS)
    assert crossings(path, wall_segment(task.gaps[0])).size == 0
    outcome = evaluate_path(np.array(path), task)
    assert outcome.collisions == collisions and outcome.passed == {"G": False}
    assert run(path).collisions == 0  # the same path with a point handle


def test_handle_radius_passage_needs_clearance() -> None:
    task = make_task(radius=RADIUS)
    x1 = np.linspace(0.25, 0.75, 51)  # steps of 1 cm, a sample on the wall line
    centred = np.column_stack([x1, np.full_like(x1, 0.5)])
    outcome = evaluate_path(centred, task)
    assert outcome.passed == {"G": True} and outcome.collisions == 0
    near_edge = np.column_stack([x1, np.full_like(x1, 0.385)])  # 1 cm from the edge 0.375
    outcome = evaluate_path(near_edge, task)
    assert outcome.passed == {"G": True} and outcome.collisions == 1
    around_end = np.column_stack([x1, np.full_like(x1, 0.76)])  # 1 cm from the end 0.75
    outcome = evaluate_path(around_end, task)
    assert outcome.passed == {"G": False} and outcome.collisions == 1


# --- swept steps, clearance, wall thickness ---------------------------------------------


def test_a_step_past_the_edge_of_the_opening_collides_although_its_samples_are_clear() -> None:
    # One step from (0.45, 0.35) to (0.55, 0.40): both ends are 0.05 m / 0.0559 m from the
    # wall, but the swept segment passes the opening's edge (0.5, 0.375) at 0 m: it crosses
    # the line x1 = 0.5 at x2 = 0.375 exactly, on the solid piece (the edge is solid).
    path = [(0.45, 0.35), (0.55, 0.40)]
    assert wall_distance(path, G).min() > 2 * RADIUS
    assert swept_distance(path, G)[0] == 0.0
    task = make_task(radius=RADIUS)
    assert evaluate_path(np.array(path), task).collisions == 1
    # Shifted up by 1 cm the step crosses in the opening, and passes the edge at the distance
    # of the point (0.5, 0.375) from the line: |dx2 * 0.05 - 0.1 * 0.035| / sqrt(0.0125).
    shifted = [(0.45, 0.36), (0.55, 0.41)]
    expected = abs(0.1 * (0.375 - 0.36) - 0.05 * (0.5 - 0.45)) / math.hypot(0.1, 0.05)
    assert swept_distance(shifted, G)[0] == pytest.approx(expected, rel=1e-12)
    assert evaluate_path(np.array(shifted), task).min_clearance["G"] == pytest.approx(
        expected - RADIUS, rel=1e-12)


def test_swept_distance_is_the_minimum_over_the_step() -> None:
    rng = np.random.default_rng(9)
    path = rng.uniform(0.2, 0.8, (400, 2))
    swept = swept_distance(path, G)
    u = np.linspace(0.0, 1.0, 2001)[:, None, None]
    dense = path[:-1] + u * (path[1:] - path[:-1])  # (2001, 399, 2)
    brute = wall_distance(dense.reshape(-1, 2), G).reshape(2001, -1).min(axis=0)
    assert np.all(swept <= brute + 1e-15)  # exact minimum is never above a sampled one
    assert np.allclose(swept, brute, atol=2e-4)  # sampling at 1/2000 of a <1 m step


def test_wall_thickness_adds_half_its_thickness_to_the_reach() -> None:
    data = make_task(radius=RADIUS).model_dump()
    thick = Task.model_validate({**data, "wall_thickness": RADIUS})
    assert thick.reach == 1.5 * RADIUS
    path = [(0.25, 0.3), *((0.45, y) for y in np.linspace(0.28, 0.36, 9)), (0.25, 0.36)]
    thin_out, thick_out = (evaluate_path(np.array(path), t) for t in (make_task(radius=RADIUS),
                                                                      thick))
    assert thin_out.min_clearance["G"] == pytest.approx(0.05 - RADIUS, abs=1e-15)
    assert thick_out.min_clearance["G"] == pytest.approx(0.05 - 1.5 * RADIUS, abs=1e-15)
    assert thin_out.collisions == 0 and thick_out.collisions == 0
    closer = [(0.25, 0.3), *((0.48, y) for y in np.linspace(0.28, 0.36, 9)), (0.25, 0.36)]
    assert evaluate_path(np.array(closer), thick).collisions == 1  # 0.02 < 0.0234375
    assert evaluate_path(np.array(closer), make_task(radius=RADIUS)).collisions == 0


def test_batch_clearance_equals_one_path_at_a_time() -> None:
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 1.0, 300)[:, None]
    x1 = 0.2 + 0.6 * t + rng.normal(0, 0.002, (300, 5)).cumsum(axis=0)
    x2 = 0.5 + rng.normal(0, 0.01, (1, 5)) + rng.normal(0, 0.002, (300, 5)).cumsum(axis=0)
    task = make_task(radius=RADIUS)
    batch = min_clearance_batch(x1, x2, task.gaps[0], task.reach)
    one = [evaluate_path(np.column_stack([x1[:, b], x2[:, b]]), task).min_clearance["G"]
           for b in range(5)]
    np.testing.assert_allclose(batch, one, rtol=0, atol=1e-15)


def test_wall_distance_by_hand() -> None:
    points = [(0.5, 0.5), (0.5, 0.3), (0.4, 0.3), (0.5, 0.8), (0.2, 0.9), (0.5, 0.45)]
    expected = [0.125, 0.0, 0.1, 0.05, math.hypot(0.3, 0.15), 0.075]
    np.testing.assert_allclose(wall_distance(points, G), expected, atol=1e-15)
    pieces = wall_pieces(G)
    both = np.minimum(segment_distance(points, pieces[0]), segment_distance(points, pieces[1]))
    np.testing.assert_allclose(both, expected, atol=1e-15)


# --- goal, workspace, order ---------------------------------------------------------------


@pytest.mark.parametrize(("final", "reached", "distance"), [
    ((0.875, 0.5), True, 0.0),
    ((0.9, 0.52), True, math.hypot(0.025, 0.02)),
    ((0.9375, 0.5), True, 0.0625),  # exactly the tolerance: reached
    ((0.875, 0.57), False, 0.07),
    ((0.5, 0.5), False, 0.375),
])
def test_goal_reached(final: tuple[float, float], reached: bool, distance: float) -> None:
    outcome = run([(0.125, 0.5), (0.5, 0.5), final])
    assert outcome.goal_reached is reached
    assert outcome.final_distance == pytest.approx(distance, abs=1e-15)
    assert outcome.success is reached  # passed G, no collision


def test_only_the_final_sample_counts_for_the_goal() -> None:
    outcome = run([(0.125, 0.5), (0.5, 0.5), (0.875, 0.5), (0.5, 0.5)])
    assert not outcome.goal_reached and not outcome.success


def test_inside_workspace() -> None:
    task = make_task()
    points = [(0.0, 0.0), (1.0, 1.0), (0.5, 0.5), (-0.01, 0.5), (0.5, 1.01), (1.5, -1.0)]
    np.testing.assert_array_equal(inside_workspace(points, task.workspace),
                                  [True, True, True, False, False, False])


def test_left_workspace() -> None:
    assert not run([(0.125, 0.5), (1.0, 0.5), (0.875, 0.5)]).left_workspace  # on the boundary
    outcome = run([(0.125, 0.5), (1.01, 0.5), (0.875, 0.5)])
    assert outcome.left_workspace
    assert outcome.success  # reported, not counted against success


TWO_GAPS = (gap_data("C", centre=(0.25, 0.5)), gap_data("D", centre=(0.75, 0.5)))
STRAIGHT = [(0.125 + 0.125 * i, 0.5) for i in range(7)]  # x1 0.125 ... 0.875


def test_passages_in_the_listed_order_succeed() -> None:
    outcome = run(STRAIGHT, make_task(*TWO_GAPS))
    assert outcome.passage_index == {"C": 1, "D": 5}  # steps leaving x1 = 0.25 and 0.75
    assert outcome.passed_in_order and outcome.success


def test_passages_in_the_wrong_order_fail() -> None:
    outcome = run(STRAIGHT, make_task(*reversed(TWO_GAPS)))
    assert outcome.passed == {"D": True, "C": True}
    assert not outcome.passed_in_order and not outcome.success


def test_a_gap_not_passed_fails() -> None:
    # Through C, then around the top end of D's wall (x2 from 0.25 to 0.75).
    path = [(0.125, 0.5), (0.5, 0.5), (0.5, 0.875), (0.875, 0.875), (0.875, 0.5)]
    outcome = run(path, make_task(*TWO_GAPS))
    assert outcome.passed == {"C": True, "D": False} and outcome.collisions == 0
    assert outcome.goal_reached and not outcome.passed_in_order and not outcome.success


def test_order_within_one_step() -> None:
    path = [(0.125, 0.5), (0.875, 0.5)]  # one step through both openings
    outcome = run(path, make_task(*TWO_GAPS))
    assert outcome.passage_index == {"C": 0, "D": 0} and outcome.success
    assert not run(path, make_task(*reversed(TWO_GAPS))).passed_in_order


def test_the_first_passage_decides_the_order() -> None:
    # Through D (from the right), back round to the start, through C, then D again.
    path = [(0.875, 0.5), (0.625, 0.5), (0.625, 0.875), (0.125, 0.875), (0.125, 0.5),
            (0.875, 0.5)]
    outcome = run(path, make_task(*TWO_GAPS))
    assert outcome.passage_index == {"C": 4, "D": 0}
    assert outcome.collisions == 0 and outcome.goal_reached and not outcome.success


def test_a_collision_fails_an_otherwise_good_path() -> None:
    path = [(0.125, 0.3), (0.375, 0.3), (0.125, 0.5), *STRAIGHT]  # through C's lower piece first
    outcome = run(path, make_task(*TWO_GAPS))
    assert outcome.collisions == 1 and outcome.passed_in_order and not outcome.success


@pytest.mark.parametrize("bad", [np.zeros((0, 2)), np.zeros(3), np.zeros((3, 3)),
                                 np.array([[0.1, np.nan], [0.2, 0.2]]),
                                 np.array([[0.1, np.inf], [0.2, 0.2]])])
def test_invalid_paths_are_refused(bad: np.ndarray) -> None:
    with pytest.raises(ValueError, match="path"):
        evaluate_path(bad, make_task())
    with pytest.raises(ValueError, match="path"):
        crossings(bad, wall_segment(G))


def test_degenerate_segment_is_refused() -> None:
    with pytest.raises(ValueError, match="zero length"):
        crossings([(0.0, 0.0), (1.0, 1.0)], [[0.5, 0.5], [0.5, 0.5]])


def test_single_sample_path() -> None:
    assert run([(0.875, 0.5)]).goal_reached
    assert run([(0.5, 0.3)]).collisions == 1  # on the wall
    assert run([(0.5, 0.3)]).passed == {"G": False}


def test_outcome_is_plain_data() -> None:
    import dataclasses
    import json

    outcome = run(STRAIGHT, make_task(*TWO_GAPS))
    data = dataclasses.asdict(outcome)
    assert json.loads(json.dumps(data)) == data
    assert type(data["final_distance"]) is float and type(data["collisions"]) is int


# --- the sample task ----------------------------------------------------------------------

SAMPLE_POLYLINE = [(0.05, 0.05), (0.10, 0.11), (0.13, 0.12), (0.20, 0.13), (0.28, 0.14),
                   (0.30, 0.18), (0.30, 0.22), (0.30, 0.26)]


def resample(polyline: list[tuple[float, float]], n: int) -> np.ndarray:
    """``n`` samples evenly spaced along a polyline (by arc length)."""
    points = np.array(polyline)
    arc = np.r_[0.0, np.cumsum(np.hypot(*np.diff(points, axis=0).T))]
    at = np.linspace(0.0, arc[-1], n)
    return np.column_stack([np.interp(at, arc, points[:, 0]), np.interp(at, arc, points[:, 1])])


def test_sample_straight_line_to_the_decoy_hits_wall_d() -> None:
    task = load_task(SAMPLE).task
    for path in (np.array([task.start_array, task.decoy_array]),
                 np.linspace(task.start_array, task.decoy_array, 20_000)):
        outcome = evaluate_path(path, task)
        assert outcome.collisions_by_gap["D"] == 1
        # It also clips the lower piece of C, 1 mm below the opening (x2 = 0.099 at x1 = 0.13).
        assert outcome.collisions_by_gap["C"] == 1
        assert not outcome.goal_reached and not outcome.success


def test_sample_straight_line_to_the_goal_hits_wall_d() -> None:
    task = load_task(SAMPLE).task
    outcome = evaluate_path(np.array([task.start_array, task.goal_array]), task)
    assert outcome.passed["C"] and outcome.collisions_by_gap == {"C": 0, "D": 1}


@pytest.mark.parametrize("n", [None, 20_000])
def test_sample_polyline_passes_both_gaps_and_reaches_b(n: int | None) -> None:
    task = load_task(SAMPLE).task
    path = np.array(SAMPLE_POLYLINE) if n is None else resample(SAMPLE_POLYLINE, n)
    outcome = evaluate_path(path, task)
    assert outcome.collisions == 0 and outcome.passed == {"C": True, "D": True}
    assert outcome.passed_in_order and outcome.goal_reached and not outcome.left_workspace
    assert outcome.success
    if n is None:
        # Vertices 2 and 5 lie on the openings' centres: passage at the steps leaving them.
        assert outcome.passage_index == {"C": 2, "D": 5}
    else:
        assert min(wall_distance(path, gap).min() for gap in task.gaps) > 0.011


# --- properties ---------------------------------------------------------------------------


def orientation(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
    return float((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))


coordinate = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)
point = st.tuples(coordinate, coordinate)


@pytest.mark.slow
@settings(max_examples=300, deadline=None)
@given(path=st.lists(point, min_size=2, max_size=20), seg=st.tuples(point, point))
def test_crossings_match_a_loop_of_orientation_tests(
    path: list[tuple[float, float]], seg: tuple[tuple[float, float], tuple[float, float]]
) -> None:
    p, (a, b) = np.array(path), np.array(seg)
    assume(np.hypot(*(b - a)) > 1e-3)
    expected = []
    for i in range(len(p) - 1):
        o = [orientation(a, b, p[i]), orientation(a, b, p[i + 1]),
             orientation(p[i], p[i + 1], a), orientation(p[i], p[i + 1], b)]
        assume(min(abs(v) for v in o) > 1e-9)  # general position: no touching
        if o[0] * o[1] < 0 and o[2] * o[3] < 0:
            expected.append(i)
    np.testing.assert_array_equal(crossings(p, seg), expected)
    np.testing.assert_array_equal(crossings(p, seg, closed=False), expected)


@settings(max_examples=200, deadline=None)
@given(points=st.lists(point, min_size=1, max_size=10), seg=st.tuples(point, point))
def test_segment_distance_is_the_minimum_over_the_segment(
    points: list[tuple[float, float]], seg: tuple[tuple[float, float], tuple[float, float]]
) -> None:
    a, b = np.array(seg)
    along = a + np.linspace(0.0, 1.0, 2001)[:, None] * (b - a)
    p = np.array(points)
    brute = np.hypot(*(p[:, None, :] - along[None, :, :]).transpose(2, 0, 1)).min(axis=1)
    distance = segment_distance(p, seg)
    assert np.all(distance <= brute + 1e-12)
    assert np.all(distance >= brute - np.hypot(*(b - a)) / 2000 - 1e-12)


@st.composite
def scenes(draw: st.DrawFn) -> tuple[Task, np.ndarray]:
    """A task with 1-3 random gaps (workspace [-5, 5]^2) and a random path near them."""
    gaps = []
    for index in range(draw(st.integers(1, 3))):
        length = draw(st.floats(0.1, 1.5))
        gaps.append(gap_data(
            f"G{index}", centre=draw(point), width=length * draw(st.floats(0.1, 0.9)),
            angle=draw(st.floats(-180.0, 180.0)), length=length,
        ))
    radius = draw(st.sampled_from([0.0, 0.0, 0.01, 0.03]))
    radius = min(radius, 0.4 * min(g["width"] for g in gaps))
    try:
        task = make_task(*gaps, radius=radius, goal=draw(point),
                         tolerance=draw(st.floats(0.01, 0.1)), start=(0.0, 0.0),
                         workspace={"x1": [-5.0, 5.0], "x2": [-5.0, 5.0]})
    except ValidationError:  # goal at the start, or an end on a wall: not a valid task
        assume(False)
    ends = np.array([task.start, task.goal.position])
    # Ends must stay clear of walls after a rigid motion too (rounding moves them ~1e-16),
    # and so must the walls of different gaps (the task model refuses walls that touch).
    assume(all(wall_distance(ends, gap).min() > 1e-9 + radius for gap in task.gaps))
    walls = [wall_segment(gap) for gap in task.gaps]
    assume(all(segments_distance(a, b) > 1e-9 for i, a in enumerate(walls)
               for b in walls[i + 1:]))
    path = draw(st.lists(st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5)),
                         min_size=2, max_size=25))
    return task, np.array(path)


def well_conditioned(path: np.ndarray, task: Task, eps: float = 1e-7) -> bool:
    """No sample within ``eps`` of a wall line, no crossing within ``eps`` of an edge or end,
    no distance within ``eps`` of the radius, final distance not within ``eps`` of the
    tolerance: the outcome cannot be changed by rounding."""
    for gap in task.gaps:
        s, n = to_gap_frame(path, gap).T
        if np.any(np.abs(n) < eps):
            return False
        k = np.flatnonzero(np.sign(n[1:]) != np.sign(n[:-1]))
        along = np.abs(s[k] + n[k] / (n[k] - n[k + 1]) * (s[k + 1] - s[k]))
        if np.any(np.abs(along - gap.width / 2) < eps):
            return False
        if np.any(np.abs(along - gap.wall_length / 2) < eps):
            return False
        if task.handle_radius and np.any(
            np.abs(wall_distance(path, gap) - task.handle_radius) < eps
        ):
            return False
    return abs(np.hypot(*(path[-1] - task.goal_array)) - task.goal.tolerance) > eps


def moved(task: Task, theta_deg: float, shift: np.ndarray, flip: bool) -> Task:
    """The task turned by ``theta_deg`` about the origin and shifted; ``flip`` writes every
    wall angle as the opposite direction (the same wall)."""
    rotation = np.array([[math.cos(math.radians(theta_deg)), -math.sin(math.radians(theta_deg))],
                         [math.sin(math.radians(theta_deg)), math.cos(math.radians(theta_deg))]])

    def place(p: tuple[float, float]) -> list[float]:
        return (rotation @ np.array(p) + shift).tolist()

    data = task.model_dump()
    data["start"], data["decoy"] = place(task.start), place(task.decoy)
    data["goal"]["position"] = place(task.goal.position)
    for gap in data["gaps"]:
        gap["centre"] = place(gap["centre"])
        angle = gap["wall_angle_deg"] + theta_deg + (180.0 if flip else 0.0)
        gap["wall_angle_deg"] = angle - 360.0 if angle > 360.0 else angle
    return Task.model_validate(data)


@settings(max_examples=300, deadline=None)
@given(scene=scenes(), theta=st.floats(-90.0, 90.0), shift=st.tuples(coordinate, coordinate),
       flip=st.booleans())
@pytest.mark.slow
def test_outcome_is_invariant_under_a_rigid_motion(
    scene: tuple[Task, np.ndarray], theta: float, shift: tuple[float, float], flip: bool
) -> None:
    task, path = scene
    assume(well_conditioned(path, task))
    outcome = evaluate_path(path, task)
    passages = [i for i in outcome.passage_index.values() if i is not None]
    assume(len(set(passages)) == len(passages))  # no two first passages in the same step
    rotation = np.array([[math.cos(math.radians(theta)), -math.sin(math.radians(theta))],
                         [math.sin(math.radians(theta)), math.cos(math.radians(theta))]])
    moved_path = path @ rotation.T + np.array(shift)
    other = evaluate_path(moved_path, moved(task, theta, np.array(shift), flip))
    assert other.collisions_by_gap == outcome.collisions_by_gap
    assert other.passed == outcome.passed
    assert other.passage_index == outcome.passage_index
    assert other.passed_in_order == outcome.passed_in_order
    assert other.goal_reached == outcome.goal_reached
    assert other.success == outcome.success
    assert other.final_distance == pytest.approx(outcome.final_distance, abs=1e-12)
    assert not other.left_workspace and not outcome.left_workspace


@pytest.mark.slow
@settings(max_examples=200, deadline=None)
@given(scene=scenes())
def test_collisions_and_passages_do_not_depend_on_the_direction_of_travel(
    scene: tuple[Task, np.ndarray],
) -> None:
    task, path = scene
    assume(well_conditioned(path, task))  # sliding along a wall line is direction-dependent
    forward, backward = evaluate_path(path, task), evaluate_path(path[::-1], task)
    assert backward.collisions_by_gap == forward.collisions_by_gap
    assert backward.passed == forward.passed


@settings(max_examples=100, deadline=None)
@given(scene=scenes(), repeat=st.integers(2, 4))
def test_repeating_samples_changes_nothing(scene: tuple[Task, np.ndarray], repeat: int) -> None:
    # A robot at rest logs the same position many times: it must not add collisions.
    task, path = scene
    slow = np.repeat(path, repeat, axis=0)
    outcome, other = evaluate_path(path, task), evaluate_path(slow, task)
    assert other.collisions_by_gap == outcome.collisions_by_gap
    assert other.passed == outcome.passed and other.success == outcome.success


def test_the_collision_points_drawn_are_the_collisions_counted():
    """Fig. 7 marks where each collision began; its legend counted 8 where the outcome said
    10 (it measured contact with the handle's radius, not the reach, and split episodes
    its own way). One episode definition now gives both."""
    from rlfd_cli.workflow.drawn import collision_points

    task = load_task(SAMPLE).task
    rng = np.random.default_rng(7)
    for _ in range(40):  # wandering paths that graze, cross and touch the walls
        steps = rng.normal(0.0, 0.004, size=(600, 2)) + np.array([0.0004, 0.0003])
        path = np.cumsum(steps, axis=0) + task.start
        counted = evaluate_path(path, task).collisions
        assert collision_points(path, task).shape == (counted, 2)
