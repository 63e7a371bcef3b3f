"""Layout families (rlfd_cli.task.variants, rlfd layouts, sample_data/layouts/) and sessions
whose trials were made on several layouts of one game (per-trial task, format_version 3)."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import CORPUS, run_cli, snapshot
from rlfd_cli.errors import InputError, IntegrityError
from rlfd_cli.files.profile import load_profile
from rlfd_cli.files.sealing import seal, text_digest
from rlfd_cli.files.session import read_session
from rlfd_cli.files.task import load_task, task_from_text, task_yaml
from rlfd_cli.files.verification import verify_session
from rlfd_cli.geometry import evaluate_path, passage_normal
from rlfd_cli.sim.scenarios import simulate_demonstration
from rlfd_cli.task.model import Task
from rlfd_cli.task.variants import (
    VariantRanges,
    make_variant,
    make_variants,
    path_directions,
)
from rlfd_cli.workflow.recording import record_simulated

ROOT = Path(__file__).resolve().parents[1]
TASK = ROOT / "sample_data" / "task_two_gaps.yaml"
LAYOUTS = ROOT / "sample_data" / "layouts"
PAPER = ROOT / "profiles" / "paper.yaml"
BASE = load_task(TASK).task


# -- variants -----------------------------------------------------------------------------
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), index=st.integers(1, 99))
def test_variants_are_valid_reproducible_and_stay_within_their_ranges(seed, index):
    ranges = VariantRanges(shift=0.02, rotate=10.0, resize=0.2)
    variant = make_variant(BASE, index, seed, ranges)
    task = variant.task
    assert variant == make_variant(BASE, index, seed, ranges)  # reproducible
    assert Task.model_validate(task.model_dump()) == task  # valid
    assert task.task_id == f"two-gaps-v{index:02d}" and task.gap_names == BASE.gap_names
    same = ("workspace", "start", "goal", "decoy", "movement_time", "handle_radius",
            "wall_thickness")
    assert all(getattr(task, key) == getattr(BASE, key) for key in same)
    for gap, old, change, along in zip(task.gaps, BASE.gaps, variant.changes,
                                       path_directions(BASE), strict=True):
        moved = gap.centre_array - old.centre_array
        across = np.array([-passage_normal(old)[1], passage_normal(old)[0]])
        assert abs(moved @ along) <= 0.02 + 1e-4 and abs(moved @ across) <= 0.02 + 1e-4
        assert abs(gap.wall_angle_deg - old.wall_angle_deg) <= 10.0 + 0.05
        assert abs(gap.width / old.width - 1) <= 0.2 + 0.1e-3 / old.width
        assert gap.wall_length == old.wall_length
        assert change.along_m == pytest.approx(float(moved @ along))
    assert task != BASE


def test_variants_differ_only_in_what_is_asked():
    only_turned = make_variants(BASE, 5, 3, VariantRanges(shift=0.0, rotate=20.0, resize=0.0))
    for variant in only_turned:
        for gap, old in zip(variant.task.gaps, BASE.gaps, strict=True):
            assert gap.centre == old.centre and gap.width == old.width
        assert any(g.wall_angle_deg != o.wall_angle_deg
                   for g, o in zip(variant.task.gaps, BASE.gaps, strict=True))
    # variant k does not depend on how many are made; different seeds differ
    assert make_variants(BASE, 2, 3)[1] == make_variants(BASE, 7, 3)[1]
    assert make_variant(BASE, 1, 3).task != make_variant(BASE, 1, 4).task
    tasks = [v.task for v in make_variants(BASE, 9, 3)]
    assert len({task_yaml(t) for t in tasks}) == 9


def test_impossible_or_out_of_bounds_ranges_are_refused(monkeypatch):
    from rlfd_cli.task import variants

    with pytest.raises(InputError, match="--shift must be in"):
        make_variant(BASE, 1, 0, VariantRanges(shift=0.2))
    with pytest.raises(InputError, match="all 0"):
        make_variant(BASE, 1, 0, VariantRanges(0.0, 0.0, 0.0))
    calls = []

    class Refusing:  # the Task model, refusing every draw (a range that leaves no layout)
        @staticmethod
        def model_validate(data):
            calls.append(data)
            return Task.model_validate({**data, "movement_time": 0.5})

    monkeypatch.setattr(variants, "Task", Refusing)
    with pytest.raises(InputError, match=r"no valid layout two-gaps-v01 in 500 draws .*"
                                         r"movement_time|greater than or equal to 1"):
        make_variant(BASE, 1, 0)
    assert len(calls) == variants.ATTEMPTS
    assert len({str(c["gaps"]) for c in calls}) == variants.ATTEMPTS  # drawn again each time


def test_the_task_model_refuses_walls_that_cross():
    data = BASE.model_dump()
    data["gaps"][1] = {**data["gaps"][1], "centre": (0.20, 0.18)}  # D's wall through C's
    with pytest.raises(ValueError, match="walls of gaps 'C' and 'D' cross or touch"):
        Task.model_validate(data)


def test_task_yaml_reads_back_exactly():
    for variant in make_variants(BASE, 3, 11):
        text = task_yaml(variant.task, "a header\nover two lines")
        assert text.startswith("# a header\n# over two lines\n")
        assert task_from_text(text, "x") == variant.task
    assert task_from_text(task_yaml(BASE), "x") == BASE


# -- rlfd layouts -------------------------------------------------------------------------
def test_layouts_cli_writes_json_refuses_overwrite_and_forces(tmp_path):
    out = tmp_path / "fam"
    done = run_cli("layouts", TASK, "--out", out, "--count", "3", "--seed", "5", "--json")
    assert done.returncode == 0, done.stderr
    doc = json.loads(done.stdout)
    files = [Path(layout["file"]) for layout in doc["layouts"]]
    assert [f.name for f in files] == [f"two-gaps-v0{k}.yaml" for k in (1, 2, 3)]
    assert doc["ranges"] == {"shift_m": 0.02, "rotate_deg": 10.0, "resize": 0.2}
    for layout, path in zip(doc["layouts"], files, strict=True):
        task = load_task(path).task
        assert task.task_id == layout["task_id"]
        assert [g["centre_m"] for g in layout["gaps"]] == [list(g.centre) for g in task.gaps]
    before = snapshot(out)
    again = run_cli("layouts", TASK, "--out", out, "--count", "3", "--seed", "6")
    assert again.returncode == 2 and "two-gaps-v01.yaml: already exists" in again.stderr
    assert "Traceback" not in again.stderr and snapshot(out) == before
    forced = run_cli("layouts", TASK, "--out", out, "--count", "2", "--seed", "6", "--force")
    assert forced.returncode == 0 and len(forced.stdout.splitlines()) == 2
    assert snapshot(out)["two-gaps-v03.yaml"] == before["two-gaps-v03.yaml"]
    assert snapshot(out)["two-gaps-v01.yaml"] != before["two-gaps-v01.yaml"]
    bad = run_cli("layouts", TASK, "--out", out, "--rotate", "90")
    assert bad.returncode == 2 and "--rotate" in bad.stderr
    help_text = run_cli("layouts", "--help").stdout
    assert "m: each gap's centre" in help_text and "deg:" in help_text


def test_layouts_cli_refuses_a_bad_task_naming_the_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(TASK.read_text().replace("width: 0.025", "width: 0.002"))
    done = run_cli("layouts", bad, "--out", tmp_path / "o")
    assert done.returncode == 2 and str(bad) in done.stderr and "width" in done.stderr
    assert not (tmp_path / "o").exists()


# -- the stored family ----------------------------------------------------------------------
def stored_layouts() -> list[Path]:
    return sorted(LAYOUTS.glob("*.yaml"))


def test_sample_layouts_are_what_the_documented_command_makes(tmp_path):
    assert (LAYOUTS / "two-gaps.yaml").read_bytes() == TASK.read_bytes()
    line = next(ln.strip() for ln in (LAYOUTS / "README.md").read_text().splitlines()
                if ln.strip().startswith("rlfd layouts"))
    args = shlex.split(line)[2:]
    out_at = args.index("--out")
    args[out_at + 1] = str(tmp_path)
    done = run_cli("layouts", *args, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    made = sorted(tmp_path.glob("*.yaml"))
    assert len(made) >= 9
    for path in made:
        assert path.read_bytes() == (LAYOUTS / path.name).read_bytes(), path.name
    assert {p.name for p in stored_layouts()} == {p.name for p in made} | {"two-gaps.yaml"}


def test_layouts_with_a_profile_name_the_gaps_too_narrow_for_it(tmp_path):
    """The documented family with the paper's profile (f_max 10 N, k_max 1800 N/m: a full
    push deflects the handle 10 / 1800 m = 5.56 mm at the stiffest): a gap whose clear
    half-opening (width / 2 - handle radius - half the wall) is below that is named on
    stderr and in --json; the files are written all the same (exit 0)."""
    line = next(ln.strip() for ln in (LAYOUTS / "README.md").read_text().splitlines()
                if ln.strip().startswith("rlfd layouts"))
    args = shlex.split(line)[2:]
    args[args.index("--out") + 1] = str(tmp_path)
    done = run_cli("layouts", *args, "--profile", PAPER, "--json", cwd=ROOT)
    assert done.returncode == 0, done.stderr
    doc = json.loads(done.stdout)
    assert doc["profile"] == str(PAPER)
    profile = load_profile(PAPER).profile
    deflection = profile.f_max / profile.k_max
    expected = {}
    for layout in doc["layouts"]:  # by hand, from the file written
        task = load_task(Path(layout["file"])).task
        for gap in task.gaps:
            margin = gap.width / 2 - task.handle_radius - task.wall_thickness / 2 - deflection
            assert layout["capacity"]["margin_m"][gap.name] == pytest.approx(margin, abs=1e-12)
            if margin < 0:
                expected.setdefault(layout["task_id"], []).append(gap.name)
        named = [p.split(":")[0].removeprefix("gap ") for p in layout["capacity"]["problems"]]
        assert named == expected.get(layout["task_id"], [])
    assert expected == {"two-gaps-v05": ["D"], "two-gaps-v09": ["D"]}  # 5.20, 5.30 mm
    warnings = [ln for ln in done.stderr.splitlines() if ln.startswith("warning:")]
    assert len(warnings) == 2 and all("5.56 mm even at k_max = 1800 N/m" in w
                                       for w in warnings)
    assert sorted(p.name for p in tmp_path.glob("*.yaml")) == sorted(
        Path(x["file"]).name for x in doc["layouts"])
    plain = run_cli("layouts", *args, "--force", "--json", cwd=ROOT)  # no profile: no word
    assert plain.returncode == 0 and "warning" not in plain.stderr
    assert json.loads(plain.stdout)["profile"] is None
    assert all("capacity" not in x for x in json.loads(plain.stdout)["layouts"])


@pytest.mark.parametrize("path", stored_layouts(), ids=lambda p: p.stem)
def test_the_simulated_therapist_demonstrates_every_stored_layout(path):
    """One simulated demonstration per layout: the robot's measured position (not the plan)
    reaches B through the gaps in order without touching a wall with the 5 mm handle."""
    task = load_task(path).task
    assert task.handle_radius == 0.005 and task.gap_names == BASE.gap_names
    log = simulate_demonstration(task, 0, 0)
    outcome = evaluate_path(log.position, task)
    assert outcome.success, (path.name, outcome)
    assert min(outcome.min_clearance.values()) > 0.0


# -- sessions on several layouts -------------------------------------------------------------
def record(session: Path, task: Path, *, trials: int = 1, unassisted: bool = False,
           profile: bool = False):
    return record_simulated(session, load_profile(PAPER) if profile else None, load_task(task),
                            trials=trials, seed=0, unassisted=unassisted, argv=["test"])


@pytest.fixture(scope="module")
def two_layouts(tmp_path_factory) -> Path:
    """Demonstrations on the sample task and on two-gaps-v02, a patient-alone trial on v01."""
    session = tmp_path_factory.mktemp("layouts") / "s.h5"
    record(session, TASK, profile=True)
    with h5py.File(session, "r") as h5:
        assert h5.attrs["format_version"] == 2  # one layout: still readable by older rlfd
    record(session, LAYOUTS / "two-gaps-v02.yaml", trials=2)
    record(session, LAYOUTS / "two-gaps-v01.yaml", unassisted=True)
    return session


@pytest.mark.slow
def test_trials_keep_the_layout_they_were_made_on(two_layouts):
    with read_session(two_layouts) as reader:
        assert reader.attrs["format_version"] == 3
        assert reader.task() == BASE
        tasks = {n: reader.trial_task(n).task_id for n in reader.trial_names()}
        assert tasks == {"demo_001": "two-gaps", "demo_002": "two-gaps-v02",
                         "demo_003": "two-gaps-v02"}
        assert reader.trial_task("alone_001", "unassisted") == load_task(
            LAYOUTS / "two-gaps-v01.yaml").task
        assert reader.trial_task_text("demo_002") == (LAYOUTS / "two-gaps-v02.yaml").read_text()
        layouts = reader.layouts()
        assert [(la.task_id, la.demonstrations, la.unassisted) for la in layouts] == [
            ("two-gaps", ("demo_001",), ()), ("two-gaps-v02", ("demo_002", "demo_003"), ()),
            ("two-gaps-v01", (), ("alone_001",))]
        assert verify_session(reader) == []
    doc = json.loads(run_cli("inspect", two_layouts, "--json").stdout)
    assert [(la["task_id"], len(la["demonstrations"])) for la in doc["layouts"]] == [
        ("two-gaps", 1), ("two-gaps-v02", 2), ("two-gaps-v01", 0)]
    assert [t["task_id"] for t in doc["trials"]] == ["two-gaps", "two-gaps-v02", "two-gaps-v02"]
    assert any("2 layouts" in w for w in doc["warnings"])
    text = run_cli("inspect", two_layouts).stdout
    assert "two-gaps-v02: 2 demonstration(s), 0 patient-alone" in text
    from rlfd_cli.workflow.reporting import session_report

    report, _ = session_report(two_layouts)  # each trial judged on its own layout
    assert [d["outcome"]["success"] for d in report["demonstrations"]] == [True] * 3
    with read_session(two_layouts) as reader:  # on /task, the v02 trials would not succeed
        assert not all(evaluate_path(reader.trial(n).position, BASE).success
                       for n in ("demo_002", "demo_003"))


def test_another_game_or_a_reused_task_id_is_refused(two_layouts, tmp_path):
    before = two_layouts.read_bytes()
    other = tmp_path / "other.yaml"
    other.write_text(TASK.read_text().replace("task_id: two-gaps", "task_id: three")
                     .replace("name: D", "name: E"))
    done = run_cli("record", two_layouts, "--task", other, "--trials", "1")
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert f"{other}: task 'three' has gaps C, E" in done.stderr and "another game" in done.stderr
    swapped = tmp_path / "swapped.yaml"
    swapped.write_text((LAYOUTS / "two-gaps-v02.yaml").read_text()
                       .replace('name: "D"', 'name: "X"').replace('name: "C"', 'name: "D"')
                       .replace('name: "X"', 'name: "C"'))
    with pytest.raises(InputError, match="in that order"):
        record(two_layouts, swapped)
    reused = tmp_path / "reused.yaml"
    reused.write_text((LAYOUTS / "two-gaps-v03.yaml").read_text()
                      .replace("two-gaps-v03", "two-gaps-v02"))
    with pytest.raises(InputError, match="'two-gaps-v02' is already in this session"):
        record(two_layouts, reused)
    assert two_layouts.read_bytes() == before  # nothing written


def _tampered(source: Path, tmp_path: Path, change) -> list[str]:
    copy = tmp_path / "t.h5"
    copy.write_bytes(source.read_bytes())
    with h5py.File(copy, "r+") as h5:
        change(h5)
    with read_session(copy, structure=False) as reader:
        return verify_session(reader)


def _rewrite_task(h5: h5py.File, where: str, text: str) -> None:
    """Replace a trial's task_yaml with ``text`` and reseal it (a deliberate edit)."""
    del h5[where]
    dataset = h5.create_dataset(where, data=text, dtype=h5py.string_dtype("utf-8"))
    dataset.attrs["sha256"] = text_digest(text)
    seal(dataset)


@pytest.mark.slow
def test_verify_catches_a_tampered_per_trial_task(two_layouts, tmp_path):
    where = "demonstrations/demo_002/task_yaml"
    v02 = (LAYOUTS / "two-gaps-v02.yaml").read_text()

    def flip(h5):  # new text, old checksum
        value = h5[where][()].decode()
        h5[where][()] = value.replace("0.0382", "0.0383")

    assert any(f"checksum mismatch in /{where}" in p for p in _tampered(two_layouts, tmp_path,
                                                                       flip))
    game = _tampered(two_layouts, tmp_path, lambda h5: _rewrite_task(
        h5, where, v02.replace('name: "D"', 'name: "E"')))
    assert any("not on a layout of /task's game" in p for p in game), game
    renamed = _tampered(two_layouts, tmp_path, lambda h5: _rewrite_task(
        h5, where, v02.replace('task_id: "two-gaps-v02"', 'task_id: "two-gaps-v07"')))
    assert any("attribute 'task_id' of /demonstrations/demo_002 is 'two-gaps-v02'" in p
               for p in renamed), renamed
    invalid = _tampered(two_layouts, tmp_path, lambda h5: _rewrite_task(
        h5, where, v02.replace("width: 0.0382", "width: 0.002")))
    assert any("the stored task is invalid" in p and "width" in p for p in invalid), invalid

    def downgrade(h5):
        h5.attrs["format_version"] = 2
        seal(h5)

    version = _tampered(two_layouts, tmp_path, downgrade)
    assert any("format_version is 2, not 3" in p for p in version), version
    done = run_cli("inspect", tmp_path / "t.h5", "--verify")
    assert done.returncode == 4 and "format_version is 2" in done.stderr


def test_older_sessions_read_every_trial_on_task(tmp_path):
    with read_session(ROOT / "sample_data" / "session.h5") as reader:  # version 2
        assert reader.attrs["format_version"] == 2
        [layout] = reader.layouts()
        assert layout.task_id == "two-gaps" and len(layout.demonstrations) == 5
        assert reader.trial_task("demo_001") == reader.task() == BASE
    v1 = tmp_path / "v1.h5"
    v1.write_bytes((CORPUS / "sessions" / "v1.h5").read_bytes())
    with read_session(v1) as reader:
        names = reader.trial_names()
        base = reader.task()
        assert all(reader.trial_task(n) == base for n in names)
        assert verify_session(reader) == []
    assert base is not None and base.gap_names == BASE.gap_names
    path = tmp_path / "v.yaml"
    path.write_text(task_yaml(make_variant(base, 1, 0).task))
    before = v1.read_bytes()
    with pytest.raises(InputError, match="version-1 session"):
        record(v1, path)
    assert v1.read_bytes() == before


def test_an_older_rlfd_refuses_a_multi_layout_session(two_layouts, monkeypatch):
    """What an rlfd that reads up to version 2 does with it: 'upgrade rlfd', exit 2."""
    from rlfd_cli.files import opening

    monkeypatch.setattr(opening, "FORMAT_VERSION", 2)
    with pytest.raises(InputError, match="format_version 3 was written by a newer rlfd"):
        opening.open_for_reading(two_layouts)


@pytest.mark.slow
def test_layouts_are_kept_by_continue_from(two_layouts, tmp_path):
    from rlfd_cli.workflow.adapting import continue_session

    session = tmp_path / "fitted.h5"
    session.write_bytes(two_layouts.read_bytes())
    done = run_cli("fit", session, "--trials", "demo_002,demo_003", "--k", "2")
    assert done.returncode == 0, done.stderr
    continue_session(tmp_path / "next.h5", session, ["test"])
    with read_session(tmp_path / "next.h5") as reader:
        assert reader.attrs["format_version"] == 3 and verify_session(reader) == []
        assert [la.task_id for la in reader.layouts()] == ["two-gaps", "two-gaps-v02"]


def test_integrity_error_for_two_trials_of_one_task_id_with_different_layouts(two_layouts,
                                                                            tmp_path):
    v03 = (LAYOUTS / "two-gaps-v03.yaml").read_text().replace("two-gaps-v03", "two-gaps-v02")
    problems = _tampered(two_layouts, tmp_path, lambda h5: _rewrite_task(
        h5, "demonstrations/demo_003/task_yaml", v03))
    assert any("differs from another trial's of that task_id" in p for p in problems), problems
    with read_session(tmp_path / "t.h5") as reader, pytest.raises(IntegrityError):
        reader.layouts()
