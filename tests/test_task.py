"""Task files: the bundled sample, the model, and FILE:LINE: field errors for bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from rlfd_cli.errors import InputError
from rlfd_cli.files.task import LoadedTask, load_task, task_from_text
from rlfd_cli.task.model import Task

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "task_two_gaps.yaml"

#: A valid task, one field per line, so that each line number below is known.
BASE_LINES = [
    "task_id: t-1",  # 1
    "description: test task",  # 2
    "workspace:",  # 3
    "  x1: [0.0, 0.4]",  # 4
    "  x2: [0.0, 0.3]",  # 5
    "start: [0.05, 0.05]",  # 6
    "goal:",  # 7
    "  position: [0.3, 0.26]",  # 8
    "  tolerance: 0.01",  # 9
    "decoy: [0.36, 0.24]",  # 10
    "movement_time: 10.0",  # 11
    "handle_radius: 0.0",  # 12
    "gaps:",  # 13
    "  - name: C",  # 14
    "    centre: [0.13, 0.12]",  # 15
    "    width: 0.04",  # 16
    "    wall_angle_deg: 90.0",  # 17
    "    wall_length: 0.24",  # 18
    "  - name: D",  # 19
    "    centre: [0.3, 0.18]",  # 20
    "    width: 0.025",  # 21
    "    wall_angle_deg: 0.0",  # 22
    "    wall_length: 0.26",  # 23
]


def write(tmp_path: Path, lines: list[str], name: str = "task.yaml") -> Path:
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def with_line(line_no: int, text: str | None) -> list[str]:
    """BASE_LINES with line ``line_no`` (1-based) replaced by ``text`` (None: removed)."""
    lines = list(BASE_LINES)
    if text is None:
        del lines[line_no - 1]
    else:
        lines[line_no - 1] = text
    return lines


def load_error(path: Path) -> str:
    with pytest.raises(InputError) as info:
        load_task(path)
    return str(info.value)


# --- the sample and the model -------------------------------------------------------------


def test_sample_task_loads_with_the_documented_geometry() -> None:
    loaded = load_task(SAMPLE)
    assert isinstance(loaded, LoadedTask)
    assert loaded.source == str(SAMPLE)
    assert loaded.text == SAMPLE.read_text(encoding="utf-8")
    task = loaded.task
    assert task.task_id == "two-gaps"
    assert task.workspace.x1 == (0.0, 0.40) and task.workspace.x2 == (0.0, 0.30)
    assert task.start == (0.05, 0.05)
    assert task.goal.position == (0.30, 0.26) and task.goal.tolerance == 0.01
    assert task.decoy == (0.36, 0.24)
    assert task.movement_time == 10.0 and task.handle_radius == 0.005
    assert task.wall_thickness == 0.001 and task.reach == 0.0055
    assert task.gap_names == ("C", "D")
    c, d = task.gaps
    assert (c.centre, c.width, c.wall_angle_deg, c.wall_length) == ((0.13, 0.12), 0.04, 90.0, 0.24)
    assert (d.centre, d.width, d.wall_angle_deg, d.wall_length) == ((0.30, 0.18), 0.025, 0.0, 0.26)
    assert d.width < c.width
    assert task.description and "\n" not in task.description


def test_base_lines_are_valid() -> None:
    # Guards the error tests below: each of them breaks exactly one thing of a valid file.
    task = Task.model_validate(__import__("yaml").safe_load("\n".join(BASE_LINES)))
    assert task.gap_names == ("C", "D")


def test_numpy_accessors() -> None:
    task = load_task(SAMPLE).task
    np.testing.assert_array_equal(task.start_array, [0.05, 0.05])
    np.testing.assert_array_equal(task.goal_array, [0.30, 0.26])
    np.testing.assert_array_equal(task.decoy_array, [0.36, 0.24])
    np.testing.assert_array_equal(task.workspace.bounds, [[0.0, 0.4], [0.0, 0.3]])
    np.testing.assert_array_equal(task.gaps[1].centre_array, [0.30, 0.18])
    assert task.start_array.dtype == np.float64
    task.start_array[0] = 99.0  # a fresh copy each time: the model is not changed
    assert task.start == (0.05, 0.05)


def test_model_dump_is_plain_json_and_round_trips() -> None:
    task = load_task(SAMPLE).task
    dumped = task.model_dump()
    text = json.dumps(dumped)  # would raise for numpy arrays or other objects
    assert Task.model_validate(json.loads(text)) == task
    assert Task.model_validate(dumped) == task
    assert Task.model_validate_json(task.model_dump_json()) == task


def test_optional_fields_have_defaults(tmp_path: Path) -> None:
    lines = [line for i, line in enumerate(BASE_LINES, 1) if i not in (2, 12)]
    task = load_task(write(tmp_path, lines)).task
    assert task.description is None
    assert task.handle_radius == 0.0 and task.wall_thickness == 0.0 and task.reach == 0.0


def test_integers_are_accepted_for_lengths(tmp_path: Path) -> None:
    task = load_task(write(tmp_path, with_line(11, "movement_time: 10"))).task
    assert task.movement_time == 10.0


def test_the_model_is_frozen() -> None:
    task = load_task(SAMPLE).task
    with pytest.raises(ValidationError):
        task.movement_time = 5.0  # type: ignore[misc]
    with pytest.raises(ValidationError):
        task.gaps[0].width = 0.1  # type: ignore[misc]


def test_task_from_text_validates_a_snapshot() -> None:
    loaded = load_task(SAMPLE)
    assert task_from_text(loaded.text, loaded.source) == loaded.task


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("task_id: [unclosed\n", "malformed YAML"),
        ("- just\n- a list\n", "expected a YAML mapping"),
        ("\n".join(with_line(16, "    width: 0.30")), "gaps.0.width"),
        ("\n".join(with_line(6, "start: [0.5, 0.05]")), "start: (0.5, 0.05) m is outside"),
    ],
)
def test_task_from_text_errors_name_the_source(text: str, expected: str) -> None:
    with pytest.raises(InputError) as info:
        task_from_text(text, "session.h5:/task")
    message = str(info.value)
    assert message.startswith("session.h5:/task:")  # then the line, as for files
    assert expected in message


# --- one bad field at a time: FILE:LINE: field: what is wrong -------------------------------

BAD_FIELDS = [
    # (case id, line replaced, new text, line reported, field reported, words in the message)
    ("id-pattern", 1, "task_id: two gaps", 1, "task_id", "letters, digits"),
    ("id-type", 1, "task_id: 12", 1, "task_id", "valid string"),
    ("description-long", 2, "description: " + "x" * 2001, 2, "description", "2000"),
    ("workspace-order", 4, "  x1: [0.4, 0.0]", 4, "workspace.x1", "min must be smaller"),
    ("workspace-range", 5, "  x2: [0.0, 7.0]", 5, "workspace.x2.1", "less than or equal to 5"),
    ("workspace-length", 4, "  x1: [0.0, 0.2, 0.4]", 4, "workspace.x1", "not 3 items"),
    ("workspace-scalar", 4, "  x1: 0.4", 4, "workspace.x1", "list of 2 numbers"),
    ("workspace-nan", 5, "  x2: [0.0, .nan]", 5, "workspace.x2.1", "finite"),
    ("start-type", 6, "start: [0.05, abc]", 6, "start.1", "valid number"),
    ("start-bool", 6, "start: [true, 0.05]", 6, "start.0", "valid number"),
    ("start-inf", 6, "start: [.inf, 0.05]", 6, "start.0", "finite"),
    ("start-outside", 6, "start: [0.5, 0.05]", 6, "start", "(0.5, 0.05) m is outside"),
    ("goal-tolerance-zero", 9, "  tolerance: 0.0", 9, "goal.tolerance", "greater than 0"),
    ("goal-tolerance-large", 9, "  tolerance: 0.5", 9, "goal.tolerance", "less than or equal"),
    ("goal-tolerance-inf", 9, "  tolerance: .inf", 9, "goal.tolerance", "finite"),
    ("goal-outside", 8, "  position: [0.3, 0.5]", 7, "goal", "position (0.3, 0.5) m is outside"),
    ("goal-unknown-key", 9, "  tolerence: 0.01", 9, "goal.tolerence", "unknown field"),
    ("decoy-outside", 10, "decoy: [0.5, 0.24]", 10, "decoy", "outside the workspace"),
    ("decoy-missing", 10, None, 1, "decoy", "required field is missing"),
    ("time-short", 11, "movement_time: 0.5", 11, "movement_time", "greater than or equal"),
    ("time-long", 11, "movement_time: 121.0", 11, "movement_time", "less than or equal"),
    ("time-string", 11, "movement_time: ten", 11, "movement_time", "valid number"),
    ("time-nan", 11, "movement_time: .nan", 11, "movement_time", "finite"),
    ("radius-negative", 12, "handle_radius: -0.01", 12, "handle_radius", "greater than"),
    ("radius-large", 12, "handle_radius: 0.06", 12, "handle_radius", "less than or equal"),
    ("radius-vs-gap", 12, "handle_radius: 0.0125", 19, "gaps.1", "handle_radius 0.0125"),
    ("thickness-negative", 2, "wall_thickness: -0.001", 2, "wall_thickness", "greater than"),
    ("thickness-large", 2, "wall_thickness: 0.03", 2, "wall_thickness", "less than or equal"),
    # 2 x 5 mm + 16 mm > 25 mm: the disc does not fit between D's walls (one line more).
    ("thickness-vs-gap", 12, "handle_radius: 0.005\nwall_thickness: 0.016", 20, "gaps.1",
     "wall_thickness 0.016"),
    ("unknown-key", 12, "handel_radius: 0.0", 12, "handel_radius", "unknown field"),
    ("gap-name", 14, "  - name: C D", 14, "gaps.0.name", "letters, digits"),
    ("gap-centre-type", 15, "    centre: here", 15, "gaps.0.centre", "list of 2 numbers"),
    ("gap-width-zero", 16, "    width: 0.0", 16, "gaps.0.width", "greater than 0"),
    ("gap-width-wall", 16, "    width: 0.30", 16, "gaps.0.width", "smaller than wall_length"),
    ("gap-width-equal", 16, "    width: 0.24", 16, "gaps.0.width", "smaller than wall_length"),
    ("gap-unknown-key", 17, "    wall_angle: 90.0", 17, "gaps.0.wall_angle", "unknown field"),
    ("gap-angle-range", 17, "    wall_angle_deg: 400.0", 17, "gaps.0.wall_angle_deg", "360"),
    ("gap-angle-nan", 17, "    wall_angle_deg: .nan", 17, "gaps.0.wall_angle_deg", "finite"),
    ("gap-length-long", 18, "    wall_length: 3.0", 18, "gaps.0.wall_length", "equal to 2"),
    ("gap-duplicate", 19, "  - name: C", 13, "gaps", "'C' is used twice (gaps.0 and gaps.1)"),
    ("gap-outside", 20, "    centre: [0.3, 0.9]", 19, "gaps.1",
     "centre (0.3, 0.9) m of gap 'D' is outside"),
]


@pytest.mark.parametrize(
    ("line_no", "text", "line", "field", "words"),
    [case[1:] for case in BAD_FIELDS],
    ids=[case[0] for case in BAD_FIELDS],
)
def test_bad_field_is_reported_with_file_line_and_field(
    tmp_path: Path, line_no: int, text: str | None, line: int, field: str, words: str
) -> None:
    path = write(tmp_path, with_line(line_no, text), name="bad_task.yaml")
    message = load_error(path)
    entry = next((m for m in message.splitlines() if m.startswith(f"{path}:{line}: {field}: ")),
                 None)
    assert entry is not None, message
    assert words in entry


@pytest.mark.parametrize(
    ("text", "words"),
    [("gaps: []", "List should have at least 1 item"), ("gaps: C", "Input should be a valid list")],
)
def test_gaps_must_be_a_non_empty_list(tmp_path: Path, text: str, words: str) -> None:
    message = load_error(write(tmp_path, [*BASE_LINES[:12], text]))
    assert f"{tmp_path / 'task.yaml'}:13: gaps: {words}" in message


def test_too_many_gaps(tmp_path: Path) -> None:
    gap = BASE_LINES[13:18]
    lines = [*BASE_LINES[:13]]
    for index in range(11):
        lines += [gap[0].replace("C", f"G{index}"), *gap[1:]]
    message = load_error(write(tmp_path, lines))
    assert f"{tmp_path / 'task.yaml'}:13: gaps: List should have at most 10 items" in message


def test_every_problem_is_listed(tmp_path: Path) -> None:
    lines = with_line(11, "movement_time: 0.1")
    lines[8] = "  tolerance: -1.0"
    path = write(tmp_path, lines)
    with pytest.raises(InputError) as info:
        load_task(path)
    messages = info.value.messages  # type: ignore[attr-defined]
    assert [m.split(": ")[0:2] for m in messages] == [
        [f"{path}:9", "goal.tolerance"], [f"{path}:11", "movement_time"]
    ]


@pytest.mark.parametrize(
    ("line_no", "text", "line", "words"),
    [
        (6, "start: [0.05, 0.05", 7, "malformed YAML"),  # unclosed flow sequence
        (12, "start: [0.1, 0.1]", 12, "duplicate key 'start' (first on line 6)"),
        (5, "  x2: [0.0, 0.3]: 1", 5, "malformed YAML"),
    ],
)
def test_malformed_yaml_names_file_and_line(
    tmp_path: Path, line_no: int, text: str, line: int, words: str
) -> None:
    path = write(tmp_path, with_line(line_no, text), name="broken.yaml")
    message = load_error(path)
    assert message.startswith(f"{path}:{line}: ")
    assert words in message


def test_missing_and_non_mapping_files(tmp_path: Path) -> None:
    assert "task file not found" in load_error(tmp_path / "nope.yaml")
    path = write(tmp_path, ["- 1", "- 2"])
    assert load_error(path) == f"{path}:1: expected a YAML mapping of task fields"


def test_a_bad_workspace_does_not_also_flag_every_point_as_outside(tmp_path: Path) -> None:
    path = write(tmp_path, with_line(4, "  x1: [0.4, 0.0]"))
    with pytest.raises(InputError) as info:
        load_task(path)
    messages = info.value.messages  # type: ignore[attr-defined]
    assert len(messages) == 1 and messages[0].startswith(f"{path}:4: workspace.x1: ")


# --- every point the handle must reach, and every opening, inside the workspace ------------

WITH_RADIUS = "handle_radius: 0.005"
EDGE_CASES = [
    # (case id, {line: new text}, line reported, field reported, words in the message)
    ("start-on-edge", {6: "start: [0.0, 0.0]"}, 6, "start",
     "(0, 0) m is on the edge of the workspace"),
    ("start-on-edge-with-handle", {6: "start: [0.0, 0.0]", 12: WITH_RADIUS}, 6, "start",
     "on the edge of the workspace x1 [0, 0.4], x2 [0, 0.3] m: the handle (handle_radius "
     "0.005 m) must fit inside, at least 0.005 m from every edge"),
    ("start-within-the-handle", {6: "start: [0.003, 0.05]", 12: WITH_RADIUS}, 6, "start",
     "(0.003, 0.05) m is only 0.003 m inside the workspace"),
    ("goal-on-edge", {8: "  position: [0.4, 0.3]"}, 7, "goal",
     "position (0.4, 0.3) m is on the edge of the workspace"),
    ("goal-within-the-handle", {8: "  position: [0.3, 0.297]", 12: WITH_RADIUS}, 7, "goal",
     "position (0.3, 0.297) m is only 0.003 m inside"),
    ("decoy-on-edge", {10: "decoy: [0.4, 0.24]"}, 10, "decoy", "on the edge of the workspace"),
    ("decoy-within-the-handle", {10: "decoy: [0.398, 0.24]", 12: WITH_RADIUS}, 10, "decoy",
     "only 0.002 m inside"),
    ("gap-centre-on-edge", {20: "    centre: [0.4, 0.18]"}, 19, "gaps.1",
     "centre (0.4, 0.18) m of gap 'D' is on the edge of the workspace"),
    # D's opening is 25 mm wide along x1: centred 5 mm inside the edge, half of it is out.
    ("gap-opening-over-edge", {20: "    centre: [0.395, 0.18]"}, 19, "gaps.1",
     "end (0.4075, 0.18) m of the clear passage of gap 'D' (where the handle's centre can "
     "cross its opening, (0.3825, 0.18) to (0.4075, 0.18) m) is outside the workspace"),
    # With the handle (5 mm) the clear passage is 0.39 +- 7.5 mm: its end is 2.5 mm inside.
    ("gap-passage-within-the-handle", {20: "    centre: [0.39, 0.18]", 12: WITH_RADIUS}, 19,
     "gaps.1", "end (0.3975, 0.18) m of the clear passage of gap 'D'"),
    ("decoy-in-wall", {10: "decoy: [0.13, 0.05]"}, 13, "gaps",
     "the decoy (0.13, 0.05) m touches the wall of gap 'C'"),
    ("decoy-touching-wall-with-handle", {10: "decoy: [0.126, 0.05]", 12: WITH_RADIUS}, 13,
     "gaps", "the decoy (0.126, 0.05) m touches the wall of gap 'C'"),
]


@pytest.mark.parametrize(("changes", "line", "field", "words"),
                         [case[1:] for case in EDGE_CASES], ids=[c[0] for c in EDGE_CASES])
def test_points_and_openings_the_handle_must_reach_are_inside_the_workspace(
        tmp_path: Path, changes: dict[int, str], line: int, field: str, words: str) -> None:
    """A, B, B' and each gap's clear passage where the handle (a disc of handle_radius) fits
    in the workspace; B' not in a wall (as A and B)."""
    lines = list(BASE_LINES)
    for line_no, text in changes.items():
        lines[line_no - 1] = text
    path = write(tmp_path, lines, name="edge_task.yaml")
    message = load_error(path)
    entry = next((m for m in message.splitlines() if m.startswith(f"{path}:{line}: {field}: ")),
                 None)
    assert entry is not None, message
    assert words in entry, entry


def test_points_and_openings_exactly_a_handle_inside_are_accepted(tmp_path: Path) -> None:
    """The limit itself is allowed: the disc touches the edge from inside. A wall may reach
    past the workspace (D's runs to x1 = 0.43 in the sample); only its opening must be in."""
    lines = list(BASE_LINES)
    lines[11] = WITH_RADIUS
    lines[5] = "start: [0.005, 0.005]"
    lines[7] = "  position: [0.395, 0.295]"
    lines[9] = "decoy: [0.36, 0.295]"
    lines[19] = "    centre: [0.3875, 0.18]"  # passage 0.3875 + 7.5 mm = 0.395
    task = load_task(write(tmp_path, lines)).task
    assert task.start == (0.005, 0.005) and task.gaps[1].centre == (0.3875, 0.18)
    assert load_task(SAMPLE).task.gaps[1].centre == (0.30, 0.18)


def test_record_says_a_trial_left_the_workspace_instead_of_reached_b() -> None:
    """A trial that reached B and left the workspace on the way (success does not count
    leaving it) is not printed as a plain "reached B"."""
    from rlfd_cli.commands.record import trial_verdict
    from rlfd_cli.workflow.recording import RecordedTrial

    def trial(success: bool, left: bool, collisions: int = 0) -> RecordedTrial:
        return RecordedTrial("demo_001", "demonstrations", 0, 10.0, 10000, success,
                             collisions, 0.004, left)

    assert trial_verdict(trial(True, False)) == "reached B"
    assert trial_verdict(trial(True, True)) == "reached B but left the workspace"
    assert trial_verdict(trial(False, True, 2)) == (
        "left the workspace, 2 collision(s), 4 mm from B")
    assert trial_verdict(trial(False, False, 1)) == "1 collision(s), 4 mm from B"
