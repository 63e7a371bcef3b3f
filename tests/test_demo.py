"""``rlfd demo``: the whole workflow on the bundled defaults, run once through the command
line; what it prints is checked against what it stored. The run is the --help and README
example as written, ``rlfd demo --out rlfd-demo`` (seed 0), shared with those tests
(conftest.SharedRuns)."""

from __future__ import annotations

import json
import re
from importlib import resources
from pathlib import Path
from types import SimpleNamespace

import h5py
import numpy as np
import pytest

from conftest import run_cli, snapshot
from pdf_tools import pdf_page_texts

pytestmark = pytest.mark.slow

SEED = 3  # of the runs other than the shared one
EXAMPLE = ("demo", "--out", "rlfd-demo")


def bundled(name: str) -> str:
    return resources.files("rlfd_cli").joinpath("bundled", name).read_text("utf-8")


def text_attr(value) -> str:
    return value.decode("utf-8") if isinstance(value, bytes) else str(value)


def line(stdout: str, label: str) -> str:
    """The summary line starting with ``label`` (two-space indent), without the label."""
    (match,) = [ln for ln in stdout.splitlines() if ln.startswith(f"  {label} ")]
    return match[len(label) + 2:].strip()


@pytest.fixture(scope="module")
def demo(shared_runs) -> SimpleNamespace:
    """The shared run: ``folder`` where it wrote (read only here), ``shown`` that folder as
    the command line named it (relative to ``cwd``, as the demo prints it)."""
    cwd, record = shared_runs.run_once(list(EXAMPLE))
    code, stdout, stderr = json.loads(record.read_text("utf-8"))
    assert code == 0, stderr
    done = SimpleNamespace(stdout=stdout, stderr=stderr)
    shown = Path(EXAMPLE[2])
    folder = cwd / shown
    stored: dict = {}
    with h5py.File(folder / "session.h5", "r") as h5:
        for kind in ("demonstrations", "unassisted"):
            stored[kind] = [dict(g.attrs) for _, g in sorted(h5[kind].items())]
        stored["runs"] = [dict(g.attrs) for _, g in sorted(h5["assistance"].items())]
        stored["K"] = int(h5["model/gmm"].attrs["K"])
        stored["k_t"] = h5["model/schedule/k_t"][()]
        stored["k_n"] = h5["model/schedule/k_n"][()]
        stored["checks"] = [dict(g.attrs) for _, g in sorted(h5["checks"].items())]
    return SimpleNamespace(folder=folder, shown=shown, cwd=cwd, stdout=done.stdout,
                           stderr=done.stderr, stored=stored)


def test_demo_creates_everything_in_its_folder(demo):
    names = {p.name for p in demo.folder.iterdir() if not p.name.startswith(".")}
    assert names == {"session.h5", "session.pdf", "session.json", "profile.yaml", "task.yaml"}
    assert list(demo.folder.glob(".*.tmp")) == []
    assert (demo.folder / "profile.yaml").read_text("utf-8") == bundled("profile.yaml")
    assert (demo.folder / "task.yaml").read_text("utf-8") == bundled("task.yaml")


def test_demo_prints_where_everything_went(demo):
    out = demo.stdout
    assert out.splitlines()[0] == f"rlfd demo (seed 0) in {demo.shown}/"
    assert line(out, "session") == str(demo.shown / "session.h5")
    assert line(out, "report") == str(demo.shown / "session.pdf")
    assert line(out, "metrics") == str(demo.shown / "session.json")
    assert f"Next: rlfd inspect {demo.shown / 'session.h5'}" in out
    for path in ("session", "report", "metrics"):
        assert (demo.cwd / line(out, path)).is_file()
    steps = dict(re.findall(r"(record|fit|assist|report) (\d+\.\d) s", line(out, "time")))
    assert set(steps) == {"record", "fit", "assist", "report"}


def test_demo_summary_numbers_match_the_session(demo):
    s, out = demo.stored, demo.stdout
    demos = s["demonstrations"]
    m = re.fullmatch(r"(\d+) simulated \(therapist \+ patient\), (\d+) reached B through both "
                     r"gaps", line(out, "demonstrations"))
    assert m, line(out, "demonstrations")
    assert (int(m[1]), int(m[2])) == (len(demos), sum(bool(a["success"]) for a in demos))
    assert len(demos) == 5
    alone = s["unassisted"]
    m = re.fullmatch(r"(\d+) trials, (\d+) successful, (\d+) wall collisions \(aims at B', "
                     r"not B\)", line(out, "patient alone"))
    assert m, line(out, "patient alone")
    assert (int(m[1]), int(m[2]), int(m[3])) == (
        len(alone), sum(bool(a["success"]) for a in alone),
        sum(int(a["collisions"]) for a in alone))
    assert len(alone) == 3
    m = re.fullmatch(r"K = (\d+); stiffness k_t (\d+)(?: \.\. (\d+))? N/m(?: throughout)?, "
                     r"k_n (\d+)(?: \.\. (\d+))? N/m(?: throughout)?", line(out, "model"))
    assert m, line(out, "model")
    assert int(m[1]) == s["K"]
    printed = [int(v) if v is not None else None for v in m.groups()[1:]]
    for (low, high), axis in zip((printed[:2], printed[2:]), ("k_t", "k_n"), strict=True):
        k = s[axis]
        # one value ("... throughout") exactly when min and max print the same
        assert (high is None) == (round(float(k.min())) == round(float(k.max())))
        assert [low, high if high is not None else low] == [round(float(k.min())),
                                                            round(float(k.max()))]
    patient = [a for a in s["runs"] if text_attr(a["mode"]) == "patient"]
    worst = [a for a in s["runs"] if text_attr(a["mode"]) == "worst_case"]
    assert (len(patient), len(worst)) == (3, 4)
    m = re.fullmatch(r"(\d+) of (\d+) runs reached B with no collision", line(out, "assisted"))
    assert m, line(out, "assisted")
    assert (int(m[1]), int(m[2])) == (sum(bool(a["success"]) for a in patient), len(patient))
    found = re.findall(r"F_T=([+-]\d+\.\d\d) N, F_N=([+-]\d+\.\d\d) N: (\d+)",
                       line(out, "worst case"))
    expected = []
    for a in worst:
        f_t, f_n = json.loads(a["worst_case_force_tn_json"])
        expected.append((f"{f_t:+.2f}", f"{f_n:+.2f}", str(int(a["collisions"]))))
    assert found == expected


def test_demo_checks_the_model_as_learnt_without_tuning(demo):
    """Issue 18: the demo's check is ``rlfd check`` with its defaults (the learnt settings,
    no --tune ladder) and its verdict is the stored one."""
    (check,) = demo.stored["checks"]
    assert json.loads(text_attr(check["tuning_json"])) == {
        "stiffness_rise_limit_n_per_m_s": None, "floor_factor": None}
    assert not bool(check["tuned"])
    m = re.fullmatch(r"(passed|FAILED) as learnt \(no tuning\): (\d+) collision\(s\) in "
                     r"(\d+) runs", line(demo.stdout, "safety check"))
    assert m, line(demo.stdout, "safety check")
    assert (m[1] == "passed") == bool(check["passed"])
    assert int(m[3]) == int(check["runs"]) == 300
    assert "tune" not in demo.stderr.lower()


def test_demo_report_matches_the_session(demo):
    doc = json.loads((demo.folder / "session.json").read_text("utf-8"))
    assert doc["session"]["file"] == str(demo.shown / "session.h5")
    assert [len(doc[k]) for k in ("demonstrations", "unassisted", "assisted", "worst_case")] \
        == [5, 3, 3, 4]
    assert doc["model"]["K"] == demo.stored["K"]
    assert [e["success"] for e in doc["assisted"]] == \
        [bool(a["success"]) for a in demo.stored["runs"] if text_attr(a["mode"]) == "patient"]
    np.testing.assert_equal(doc["model"]["schedule"]["k_n_n_per_m"]["max"],
                            float(demo.stored["k_n"].max()))
    firsts = [page.strip().splitlines()[0]
              for page in pdf_page_texts(demo.folder / "session.pdf") if page.strip()]
    assert firsts[0].startswith("rlfd session report - patient P-0001")
    figures = [re.match(r"Fig\. (\d+) - ", f)[1] for f in firsts if f.startswith("Fig.")]
    assert figures == ["7", "8", "9", "10"]


def test_a_second_demo_into_the_same_folder_refuses_and_touches_nothing(demo):
    before = snapshot(demo.folder, ignore_locks=False)
    done = run_cli("demo", "--out", demo.folder, "--seed", SEED)
    assert done.returncode == 2, done.stderr
    assert "exists already" in done.stderr and str(demo.folder / "session.h5") in done.stderr
    assert done.stdout == ""
    assert snapshot(demo.folder, ignore_locks=False) == before


def test_demo_refuses_a_folder_whose_profile_differs_from_the_default(tmp_path):
    (tmp_path / "profile.yaml").write_text(bundled("profile.yaml").replace("10.0", "12.0"),
                                           encoding="utf-8")
    before = snapshot(tmp_path, ignore_locks=False)
    done = run_cli("demo", "--out", tmp_path)
    assert done.returncode == 2, done.stderr
    assert "differs from the bundled default" in done.stderr
    assert snapshot(tmp_path, ignore_locks=False) == before


def test_demo_prints_each_step_to_stderr_and_says_what_to_open_first(demo):
    steps = re.findall(r"^\[(\d)/7\] (.+) \.\.\.$", demo.stderr, re.MULTILINE)
    assert [int(n) for n, _ in steps] == [1, 2, 3, 4, 5, 6, 7], demo.stderr
    assert "checking the model's safety" in steps[3][1]
    assert "writing the report" in steps[-1][1]
    assert len(re.findall(r"^      .+ \(\d+\.\d s\)$", demo.stderr, re.MULTILINE)) == 7
    assert f"Open first: {demo.shown / 'session.pdf'} (page 1 is the verdict" in demo.stdout
    total = float(re.match(r"(\d+\.\d) s in all", line(demo.stdout, "time"))[1])
    parts = [float(x) for x in re.findall(r"(?:record|fit|check|assist|report) (\d+\.\d) s",
                                          line(demo.stdout, "time"))]
    assert total >= sum(parts) - 0.5  # the total is the whole command, steps included


def test_quiet_demo_prints_no_steps(tmp_path):
    done = run_cli("demo", "--out", tmp_path / "q", "--seed", SEED, "-q", timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""
    assert "Open first:" in done.stdout
