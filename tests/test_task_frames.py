"""Task frames of the TP-GMM (rlfd_cli.task.frames): axes, orientation, scaling, equivariance,
compatibility and the stored description."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rlfd_cli.task.frames import TaskFrames, check_compatible, frames_description, task_frames
from rlfd_cli.task.model import Task


def layout(*, angle_c: float = 90.0, angle_d: float = 0.0, width_d: float = 0.025,
           shift_d: tuple[float, float] = (0.0, 0.0), rotate_deg: float = 0.0,
           offset: tuple[float, float] = (0.0, 0.0), gaps: int = 2) -> Task:
    """The bundled two-gap layout (A, C, D, B), optionally with D moved or resized and the
    whole layout rotated about the origin by rotate_deg and then translated by offset."""
    th = np.deg2rad(rotate_deg)
    rot = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])

    def place(p: tuple[float, float]) -> tuple[float, float]:
        q = rot @ np.asarray(p, dtype=float) + np.asarray(offset)
        return float(q[0]), float(q[1])

    d = (0.30 + shift_d[0], 0.18 + shift_d[1])
    spec = [{"name": "C", "centre": place((0.13, 0.12)), "width": 0.04,
             "wall_angle_deg": angle_c + rotate_deg, "wall_length": 0.24},
            {"name": "D", "centre": place(d), "width": width_d,
             "wall_angle_deg": angle_d + rotate_deg, "wall_length": 0.26}]
    if gaps == 1:
        spec = spec[:1]
    return Task.model_validate({
        "task_id": "frames-test", "workspace": {"x1": [-1.0, 1.0], "x2": [-1.0, 1.0]},
        "start": place((0.05, 0.05)), "goal": {"position": place((0.30, 0.26)),
                                               "tolerance": 0.01},
        "decoy": place((0.36, 0.24)), "movement_time": 10.0, "handle_radius": 0.005,
        "wall_thickness": 0.001, "gaps": spec}, strict=False)


def test_frames_of_the_two_gap_layout_by_hand():
    f = task_frames(layout())
    assert f.names == ("start", "gap:C", "gap:D", "goal")
    np.testing.assert_allclose(f.b, [[0.05, 0.05], [0.13, 0.12], [0.30, 0.18], [0.30, 0.26]])
    e = np.array([0.08, 0.07]) / np.hypot(0.08, 0.07)  # A -> C
    np.testing.assert_allclose(f.A[0], np.column_stack([e, [-e[1], e[0]]]), atol=1e-15)
    # C: vertical wall, travelled along +x1 (A -> D); along the wall in units of 0.04 m.
    np.testing.assert_allclose(f.A[1], [[1.0, 0.0], [0.0, 0.04]], atol=1e-15)
    # D: horizontal wall, travelled along +x2 (C -> B); turned +90 degrees: -x1, 0.025 m.
    np.testing.assert_allclose(f.A[2], [[0.0, -0.025], [1.0, 0.0]], atol=1e-15)
    # goal: from D toward B is +x2.
    np.testing.assert_allclose(f.A[3], [[0.0, -1.0], [1.0, 0.0]], atol=1e-15)
    assert np.all(np.linalg.det(f.A) > 0)  # all right-handed


def test_a_wall_given_the_other_way_round_gives_the_same_frames():
    a = task_frames(layout())
    b = task_frames(layout(angle_c=270.0, angle_d=180.0))
    np.testing.assert_allclose(b.A, a.A, atol=1e-12)
    np.testing.assert_allclose(b.b, a.b, atol=1e-15)


@pytest.mark.parametrize("width", [0.02, 0.025, 0.05])
def test_gap_frame_measures_along_the_wall_in_opening_widths(width):
    f = task_frames(layout(width_d=width))
    # A quarter of the opening from the centre along the wall, 1 cm past it.
    u = np.array([-1.0, 0.0])  # D's axis 2 direction
    point = np.array([0.30, 0.18]) + 0.25 * width * u + 0.01 * np.array([0.0, 1.0])
    y = f.to_frame(point[None])[2, 0]
    np.testing.assert_allclose(y, [0.01, 0.25], atol=1e-12)
    np.testing.assert_allclose(f.from_frame(f.to_frame(point[None]))[:, 0],
                               np.tile(point, (4, 1)), atol=1e-15)


@settings(max_examples=25, deadline=None)
@given(st.floats(-180, 180), st.floats(-0.3, 0.3), st.floats(-0.3, 0.3))
def test_frames_rotate_and_translate_with_the_layout(angle, dx, dy):
    base = task_frames(layout())
    moved = task_frames(layout(rotate_deg=angle, offset=(dx, dy)))
    th = np.deg2rad(angle)
    rot = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    np.testing.assert_allclose(moved.A, rot[None] @ base.A, atol=1e-12)
    np.testing.assert_allclose(moved.b, base.b @ rot.T + [dx, dy], atol=1e-12)
    # hence frame coordinates of a point carried along are unchanged
    p = np.array([[0.2, 0.1], [0.31, 0.2]])
    np.testing.assert_allclose(moved.to_frame(p @ rot.T + [dx, dy]), base.to_frame(p),
                               atol=1e-9)


def test_check_compatible_explains_other_layouts():
    ref = task_frames(layout())
    check_compatible(ref, task_frames(layout(shift_d=(0.02, 0.0))), "the task")  # no error
    check_compatible(ref.names, task_frames(layout()), "the task")
    with pytest.raises(ValueError, match=r"new\.yaml has frames \(start, gap:C, goal\).*"
                                         r"1 gap\(s\) instead of the model's 2"):
        check_compatible(ref, task_frames(layout(gaps=1)), "new.yaml")
    renamed = TaskFrames(("start", "gap:C", "gap:E", "goal"), ref.A, ref.b)
    with pytest.raises(ValueError, match="other gap names or another passing order"):
        check_compatible(ref, renamed, "new.yaml")


def test_frames_description_is_json_and_names_every_kind_of_frame():
    desc = frames_description()
    text = json.dumps(desc)
    assert json.loads(text) == desc
    assert set(desc["frames"]) == {"start", "gap:<name>", "goal"}
    assert "width" in desc["frames"]["gap:<name>"]["axis_2"]
    assert isinstance(desc["version"], int)
