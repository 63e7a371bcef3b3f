"""experiments/layout_study.py on a tiny study (one held-out layout, one training layout, two
demonstrations, two patients): the rows, arms and totals are there and the measured numbers
are sane. Nothing here asserts the study's conclusions."""

from __future__ import annotations

import importlib.util
import io
import math
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from rlfd_cli.files.profile import load_profile
from rlfd_cli.files.task import load_task

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
LAYOUTS = ROOT / "sample_data" / "layouts"


@pytest.fixture(scope="module")
def study() -> ModuleType:
    spec = importlib.util.spec_from_file_location("layout_study",
                                                  ROOT / "experiments" / "layout_study.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["layout_study"] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_mean_passing_measures_the_offset_along_the_wall(study):
    task = load_task(LAYOUTS / "two-gaps.yaml").task
    gap_c = task.gaps[0]  # vertical wall at x1 = 0.13, opening centred at x2 = 0.12
    mu = np.column_stack([np.linspace(0.05, 0.2, 301), np.full(301, 0.127)])
    passing = study.mean_passing(mu, task)["C"]
    assert passing["offset_mm"] == pytest.approx(7.0, abs=1e-9)
    assert passing["margin_mm"] == pytest.approx(
        1000 * (gap_c.width / 2 - task.reach) - 7.0, abs=1e-9)
    assert passing["on_wall"] == 1
    assert study.mean_passing(mu, task)["D"] is None  # never reaches D's wall line


def test_offsets_and_range_of_a_layout_against_the_demonstrated_ones(study):
    base = load_task(LAYOUTS / "two-gaps.yaml").task
    v01 = load_task(LAYOUTS / "two-gaps-v01.yaml").task
    own = study.layout_offsets(base, base)
    assert all(abs(v) < 1e-9 for gap in own.values() for v in gap.values())
    offsets = study.layout_offsets(v01, base)  # its description: D moved +15.3 mm along
    assert offsets["D"]["along_path_mm"] == pytest.approx(15.3, abs=0.1)
    assert study.beyond_range(offsets, [offsets])["C"]["centre_mm"] == 0.0
    assert study.describe_beyond(study.beyond_range(offsets, [own])) != "inside"


def test_a_tiny_study_has_every_arm_with_sane_numbers(study):
    family = [load_task(LAYOUTS / f) for f in ("two-gaps.yaml", "two-gaps-v01.yaml")]
    settings = study.Settings(demos_per_layout=2, train_layouts=1, patients=1, seed=3,
                              tune_runs=0, k_rule="bic", k=2, clock_too=True)
    result = study.run_study(family, [], family[0], load_profile(ROOT / "profiles" /
                                                                 "paper.yaml"),
                             settings, only={"two-gaps-v01"}, log=io.StringIO())
    (row,) = result["rows"]
    assert row["layout"] == "two-gaps-v01" and row["train_layouts"] == ["two-gaps"]
    assert set(row["arms"]) == set(study.ARMS)
    assert row["arms"]["tpgmm"]["reproduced_for_layout"]
    assert not row["arms"]["plain-orig"]["reproduced_for_layout"]
    for arm in row["arms"].values():
        assert set(arm["runs_passing"]) == {"C", "D"}
        runs = arm["as_learnt"]
        assert runs["n"] == 1 and 0 <= runs["success"] <= 1 and 0 <= runs["touching"] <= 1
        assert runs["success"] + runs["touching"] <= 1
        clock = arm["clock"]  # --clock-too: the same patient on the paper's clock reference
        assert clock["n"] == 1 and clock["success"] + clock["touching"] <= 1
        assert arm["K"] == 2
        for passing in arm["mean_passing"].values():
            assert passing is None or (math.isfinite(passing["offset_mm"])
                                       and abs(passing["offset_mm"]) < 300)
    assert result["totals"]["family"]["tpgmm"]["as_learnt"]["n"] == 1
    assert result["totals"]["family"]["tpgmm"]["clock"]["n"] == 1
    assert "two-gaps-v01" in study.table(result)
