"""experiments/adaptation_study.py on a tiny study: reproducible, resumable from its saved
state with the same result, and its outputs written."""

from __future__ import annotations

import argparse
import csv
import importlib.util
import json
import shutil
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def study_module():
    spec = importlib.util.spec_from_file_location("adaptation_study",
                                                  ROOT / "experiments" / "adaptation_study.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    model = module.therapist_model(1)
    module.therapist_model = lambda seed: model  # fit once for the whole module
    return module


def args(out: Path, sessions: int, resume: bool = False,
         reference: str = "progress") -> argparse.Namespace:
    return argparse.Namespace(out=out, patients=2, sessions=sessions, practice=1, probes=1,
                              seed=5, demo_seed=1, resume=resume, reference=reference)


def rows(path: Path) -> list[dict[str, str]]:
    with path.open() as handle:
        return list(csv.DictReader(handle))


@pytest.fixture(scope="module")
def first_session(study_module, tmp_path_factory) -> tuple[Path, dict]:
    """(folder, result) of a one-session study on the default reference (progress), run once:
    the reference test reads it, the resume test resumes a copy of it."""
    out = tmp_path_factory.mktemp("study") / "progress"
    result = study_module.run_study(args(out, 1, reference="progress"),
                                    study_module.LearningParameters(), out, "progress")
    return out, result


def test_a_resumed_study_gives_the_same_rows_as_one_run(study_module, first_session, tmp_path):
    base = study_module.LearningParameters()
    whole = tmp_path / "whole"
    study_module.run_study(args(whole, 2), base, whole, "whole")
    split = tmp_path / "split"  # session 1 of the same study (args(split, 1)), then resumed
    shutil.copytree(first_session[0], split)
    study_module.run_study(args(split, 2, resume=True), base, split, "resumed")
    assert rows(whole / "patients.csv") == rows(split / "patients.csv")
    table = rows(whole / "sessions.csv")
    assert {r["arm"] for r in table} == {"fixed", "adaptive", "none"}
    assert [r["session"] for r in table if r["arm"] == "fixed"] == ["1", "2"]
    for r in table:
        assert 0.0 <= float(r["practice_success"]) <= 1.0
        level = float(r["assistance_level"])
        assert {"fixed": level == 1.0, "none": level == 0.0,
                "adaptive": 0.0 < level <= 1.0}[r["arm"]]
        if r["arm"] == "none":
            assert float(r["robot_force_n"]) == 0.0
    summary = json.loads((whole / "summary.json").read_text())
    assert set(summary["summary"]) == {"fixed", "adaptive", "none"}
    assert (whole / "progress.png").stat().st_size > 1000
    state = json.loads((whole / "state.json").read_text())
    assert state["next_session"] == 2 and len(state["states"]["adaptive"]) == 2


@pytest.mark.parametrize("reference", ["clock", "progress"])
def test_the_study_runs_on_either_reference_and_says_which(study_module, tmp_path, reference,
                                                          first_session):
    """--reference: the controller reads the schedule at the clock or at the hand's phase;
    the fixed arm's mean robot force is the tunnel's force at the index each tick read."""
    if reference == "progress":  # the module's one-session study
        out, result = first_session
    else:
        out = tmp_path / reference
        result = study_module.run_study(args(out, 1, reference=reference),
                                        study_module.LearningParameters(), out, reference)
    assert result["reference"] == reference
    assert json.loads((out / "summary.json").read_text())["reference"] == reference
    fixed = [r for r in rows(out / "sessions.csv") if r["arm"] == "fixed"]
    assert len(fixed) == 1 and float(fixed[0]["robot_force_n"]) > 0.0
