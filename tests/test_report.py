"""``rlfd report``: the per-session PDF and JSON, the batch (cohort) mode, and the guarantees
around them (sessions opened read-only, atomic outputs, safe re-runs and interruptions).

Expected values are recomputed from the session file with h5py and plain numpy, never with
the code under test. The one expensive input, a session with demonstrations, unassisted
trials, assisted runs and worst-case runs, is the bundled sample session plus
``rlfd assist --worst-case``, made once per module and only ever copied.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
import shutil
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import h5py
import numpy as np
import pytest
import yaml

from conftest import make_demos, run_cli, snapshot, write_demo_csvs, write_profile
from pdf_tools import pdf_page_texts, pdf_pages, render_pages

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_SESSION = ROOT / "sample_data" / "session.h5"


def _sample_trial_name(kind: str, n: int) -> str:
    """The sample session's name of trial n of ``kind`` (version 1: trial_<n> in both)."""
    with h5py.File(SAMPLE_SESSION, "r") as h5:
        legacy = h5.attrs["format_version"] == 1
    return f"{'trial' if legacy else {'demonstrations': 'demo', 'unassisted': 'alone'}[kind]}" \
        f"_{n:03d}"
PAPER_PROFILE = ROOT / "profiles" / "paper.yaml"
RUN_TABLE_TITLE = "Trials and runs"
VISITS_TITLE = "Assistance, progress over visits and reaching measures"
FIGURE_TITLES = ("Fig. 7 -", "Fig. 8 -", "Fig. 9 -", "Fig. 10 -")

# -- helpers ----------------------------------------------------------------------------------
def figure_title(text: str) -> str | None:
    """The figure number of a page ("7", ...) from its title line, or None (the title may
    not be the first line of the extracted text: axis labels can stand above it)."""
    m = re.search(r"^\s*Fig\. (\d+) - ", text, re.MULTILINE)
    return m[1] if m else None


def figure_numbers(path: Path) -> list[str]:
    """The figure number of each figure page, in page order ("7", "8", ...)."""
    return [n for n in map(figure_title, pdf_page_texts(path)) if n]


def temp_files(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob(".*.tmp"))


def visible_files(folder: Path) -> set[str]:
    return {p.name for p in folder.iterdir() if not p.name.startswith(".")}


def cli_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "RLFD_DEBUG"}
    env["MPLBACKEND"] = "Agg"
    return env


def text_attr(value) -> str:
    return value.decode("utf-8") if isinstance(value, bytes) else str(value)


def read_h5(path: Path) -> dict:
    """Everything the JSON is compared with, read with plain h5py (not rlfd's reader)."""
    out: dict = {}
    with h5py.File(path, "r") as h5:
        out["root"] = {k: text_attr(v) if isinstance(v, bytes | str) else v
                       for k, v in h5.attrs.items()}
        out["profile_attrs"] = dict(h5["profile"].attrs)
        out["task"] = yaml.safe_load(text_attr(h5["task/yaml"][()]))
        out["audit"] = [json.loads(text_attr(x)) for x in h5["audit"][()]]
        for kind in ("demonstrations", "unassisted"):
            out[kind] = {name: {"attrs": dict(g.attrs),
                                **{k: g[k][()] for k in ("t", "position", "force") if k in g}}
                         for name, g in sorted(h5[kind].items())}
        out["runs"] = {name: {"attrs": dict(g.attrs),
                              **{k: g[k][()] for k in ("t", "position", "force", "k_t", "k_n")}}
                       for name, g in sorted(h5["assistance"].items())}
        model = h5["model"]
        # the fit's attributes: on /model/gmm (documented), on /model in older sessions
        out["model"] = {"attrs": {**dict(model.attrs), **dict(model["gmm"].attrs)},
                        "K": int(model["gmm"].attrs["K"]),
                        "weights": model["gmm/weights"][()],
                        **{f"schedule_{k}": model[f"schedule/{k}"][()]
                           for k in ("t", "mu", "k_t", "k_n")}}
    return out


def make_small_session(path: Path, seed: int) -> Path:
    """A session of 3 short CSV demonstrations (no task, no model): cheap to report."""
    folder = path.parent / f"{path.stem}-csv"
    csvs = write_demo_csvs(folder, make_demos(3, duration=1.0, seed=seed))
    profile = write_profile(path.parent / f"{path.stem}-profile.yaml")
    args = ["record", path, "--profile", profile]
    for c in csvs:
        args += ["--from-csv", c]
    done = run_cli(*args)
    assert done.returncode == 0, done.stderr
    shutil.rmtree(folder)
    profile.unlink()
    return path


# -- fixtures ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def full_session(tmp_path_factory) -> Path:
    """Sample session (5 demonstrations, 2 unassisted, model, 2 assisted runs) + the 4
    worst-case runs. Tests copy it; only the report tests below read it in place."""
    folder = tmp_path_factory.mktemp("full")
    session = folder / "full.h5"
    shutil.copyfile(SAMPLE_SESSION, session)
    done = run_cli("assist", "--unchecked", session, "--worst-case", "--seed", "7")
    assert done.returncode in (0, 9), done.stderr  # 9: a run touched a wall
    return session


@pytest.fixture(scope="module")
def stored(full_session) -> dict:
    return read_h5(full_session)


@pytest.fixture(scope="module")
def report(full_session, tmp_path_factory) -> SimpleNamespace:
    """``rlfd report full.h5 --out OUT --json``, with the session folder snapshotted around."""
    out = tmp_path_factory.mktemp("report") / "out"
    before = snapshot(full_session.parent, ignore_locks=False)
    done = run_cli("report", full_session, "--out", out, "--json")
    after = snapshot(full_session.parent, ignore_locks=False)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    (row,) = result["sessions"]
    doc = json.loads(Path(row["report_json"]).read_text("utf-8"))
    return SimpleNamespace(out=out, row=row, doc=doc, pdf=Path(row["report_pdf"]),
                           before=before, after=after, result=result, stderr=done.stderr)


# -- 1. one session: the PDF ------------------------------------------------------------------
def test_report_writes_one_pdf_and_one_json_and_nothing_else(report):
    assert report.row["status"] == "ok" and report.row["error"] is None
    assert report.result["failed"] == 0
    assert "cohort_csv" not in report.result  # one session: no cohort files
    assert sorted(p.name for p in report.out.iterdir()) == ["full.json", "full.pdf"]
    assert report.row["report_json"] == str(report.out / "full.json")
    assert report.row["report_pdf"] == str(report.out / "full.pdf")


@pytest.mark.slow
def test_pdf_page_count_matches_the_code_and_the_layout(report, stored):
    """The PDF's page count = the count rlfd reports = the layout: the summary page, the
    assistance and progress page, the table of trials and runs (more pages when the rows do
    not fit), Fig. 7, Fig. 8, Fig. 9, and one Fig. 10 page per 4 worst-case runs."""
    pages = pdf_pages(report.pdf)
    assert pages == report.row["pages"]
    texts = pdf_page_texts(report.pdf)
    assert len(texts) == pages
    assert texts[0].lstrip().startswith("rlfd session report - patient P-0001")
    assert texts[1].lstrip().startswith(VISITS_TITLE)
    continued = 0
    while texts[2 + continued].lstrip().startswith(RUN_TABLE_TITLE):
        continued += 1
    # 13 rows (5 + 2 trials, 2 + 4 runs) fit on one table page (the table test below checks
    # that every row is on one of these pages)
    assert continued == 1
    worst = [n for n, r in stored["runs"].items() if text_attr(r["attrs"]["mode"]) ==
             "worst_case"]
    assert len(worst) == 4
    expected_titles = [*FIGURE_TITLES[:3], *[FIGURE_TITLES[3]] * math.ceil(len(worst) / 4)]
    figure_pages = texts[2 + continued:]
    assert len(figure_pages) == len(expected_titles)
    for text, title in zip(figure_pages, expected_titles, strict=True):
        # (on any line: pdftotext may order axis labels before the title)
        assert any(line.strip().startswith(title) for line in text.splitlines()), text[:200]
    assert pages == 2 + continued + 3 + math.ceil(len(worst) / 4)


@pytest.mark.slow
def test_pdf_table_has_one_row_per_trial_and_run(report, stored):
    texts = pdf_page_texts(report.pdf)
    table = "\n".join(t for t in texts if figure_title(t) is None)
    expected: dict[str, int] = {}
    for kind in ("demonstrations", "unassisted"):
        for name in stored[kind]:
            expected[name] = expected.get(name, 0) + 1
    for name in stored["runs"]:
        expected[name] = 1
    found = {name: len(re.findall(rf"\b{name}\b", table)) for name in expected}
    assert found == expected
    assert len(re.findall(r"worst case \([+-]\d+\.\d, [+-]\d+\.\d\) N", table)) == 4
    first = texts[0]
    assert "5 demonstrations, 2 patient alone, 2 assisted, 4 worst case" in first
    assert f"Model fit_001: K = {stored['model']['K']} Gaussians from 5 demonstrations" in first
    assert f"Session {stored['root']['session_id']}" in first


@pytest.mark.slow
def test_pdf_pages_render_and_are_not_blank(report, tmp_path):
    """Cheap guard that something is drawn: every page at 50 dpi has ink, and every figure
    page has coloured pixels (lines, ellipses, bands)."""
    images = render_pages(report.pdf, dpi=50)
    assert len(images) == report.row["pages"]
    texts = pdf_page_texts(report.pdf)
    for number, (rgb, text) in enumerate(zip(images, texts, strict=True), start=1):
        ink = float((rgb.min(axis=2) < 0.9).mean())
        assert ink > 0.01, f"page {number} is (nearly) blank: {ink:.4f} of pixels not white"
        if figure_title(text) is not None:
            colour = float(((rgb.max(axis=2) - rgb.min(axis=2)) > 0.25).mean())
            assert colour > 0.002, f"page {number}: no coloured curves ({colour:.4f})"


# -- 1. one session: the JSON -----------------------------------------------------------------
def test_json_lists_exactly_the_sessions_trials_and_runs(report, stored):
    doc = report.doc
    assert doc["report_format"] == "rlfd-report" and doc["report_version"] == 1
    assert [e["name"] for e in doc["demonstrations"]] == list(stored["demonstrations"])
    assert [e["name"] for e in doc["unassisted"]] == list(stored["unassisted"])
    runs = stored["runs"]
    patient = [n for n, r in runs.items() if text_attr(r["attrs"]["mode"]) == "patient"]
    worst = [n for n, r in runs.items() if text_attr(r["attrs"]["mode"]) == "worst_case"]
    assert (len(doc["demonstrations"]), len(doc["unassisted"]), len(patient), len(worst)) \
        == (5, 2, 2, 4)
    assert [e["name"] for e in doc["assisted"]] == patient
    assert [e["name"] for e in doc["worst_case"]] == worst
    for kind in ("demonstrations", "unassisted"):
        for entry in doc[kind]:
            attrs = stored[kind][entry["name"]]["attrs"]
            assert entry["outcome"]["success"] == bool(attrs["success"])
            assert entry["outcome"]["collisions"] == int(attrs["collisions"])
            assert entry["seed"] == int(attrs["seed"])
            assert entry["source"] == text_attr(attrs["source"])
    for entry in doc["assisted"] + doc["worst_case"]:
        attrs = runs[entry["name"]]["attrs"]
        assert entry["success"] == bool(attrs["success"])
        assert entry["collisions"] == int(attrs["collisions"])
        assert entry["fit_id"] == text_attr(attrs["fit_id"])
        assert entry["stop_reason"] == text_attr(attrs["stop_reason"])
        assert entry["final_distance_m"] == float(attrs["final_distance_m"])
        assert entry["collisions_by_gap"] == json.loads(attrs["collisions_by_gap_json"])
    for entry in doc["worst_case"]:
        stored_force = json.loads(runs[entry["name"]]["attrs"]["worst_case_force_tn_json"])
        assert entry["worst_case_force_tn"] == stored_force
        assert math.hypot(*stored_force) == pytest.approx(doc["profile"]["f_max"], rel=1e-12)


def test_json_session_profile_task_and_model_match_the_file(report, stored, full_session):
    doc = report.doc
    root = stored["root"]
    s = doc["session"]
    assert s["file"] == report.row["session_file"] == str(full_session)
    assert (s["session_id"], s["patient_id"], s["created_utc"]) == \
        (root["session_id"], root["patient_id"], root["created_utc"])
    assert s["audit_entries"] == len(stored["audit"])
    assert s["last_changed_utc"] == stored["audit"][-1]["utc"]
    paper = yaml.safe_load(PAPER_PROFILE.read_text("utf-8"))
    p = stored["profile_attrs"]
    for key in ("patient_id", "f_max", "k_max", "tau", "notes"):
        assert doc["profile"][key] == paper[key]
        assert doc["profile"][key] == (text_attr(p[key]) if key in ("patient_id", "notes")
                                       else float(p[key]))
    assert doc["task"]["task_id"] == stored["task"]["task_id"]
    assert doc["task"]["goal"]["position"] == stored["task"]["goal"]["position"]
    model = stored["model"]
    assert doc["model"]["K"] == model["K"] == model["weights"].shape[0]
    assert doc["model"]["fit_id"] == text_attr(model["attrs"]["fit_id"]) == "fit_001"
    assert doc["model"]["trials"] == json.loads(model["attrs"]["trials_json"])
    sched = doc["model"]["schedule"]
    assert sched["k_t_n_per_m"] == {"min": float(model["schedule_k_t"].min()),
                                    "max": float(model["schedule_k_t"].max())}
    assert sched["n_ticks"] == model["schedule_t"].shape[0]


def _expected_metrics(t, position, force, task, model, k_t=None, k_n=None) -> dict:
    """Metrics recomputed with plain numpy from the stored arrays."""
    a, b = np.array(task["start"]), np.array(task["goal"]["position"])
    length = float(np.sum(np.hypot(*np.diff(position, axis=0).T)))
    rel = t - t[0]
    mu = np.column_stack([np.interp(rel, model["schedule_t"], model["schedule_mu"][:, d])
                          for d in range(2)])
    dist = np.hypot(*(position - mu).T)
    out = {"duration_s": float(t[-1] - t[0]), "path_length_m": length,
           "path_length_ratio": length / float(np.hypot(*(b - a))),
           "rms_deviation_m": float(np.sqrt(np.mean(dist**2))),
           "max_deviation_m": float(dist.max()),
           "final_distance_m": float(np.hypot(*(position[-1] - b)))}
    if force is not None:
        magnitude = np.hypot(*force.T)
        out |= {"peak_force_n": float(magnitude.max()), "mean_force_n": float(magnitude.mean())}
    if k_t is not None:
        out |= {"mean_k_t_n_per_m": float(np.mean(k_t)), "mean_k_n_n_per_m": float(np.mean(k_n))}
    return out


@pytest.mark.parametrize("group, name", [
    ("assisted", "run_001"), ("assisted", "run_002"), ("worst_case", "run_004"),
    ("demonstrations", _sample_trial_name("demonstrations", 3)),
    ("unassisted", _sample_trial_name("unassisted", 2))])
def test_json_metrics_match_an_independent_recomputation(report, stored, group, name):
    (entry,) = [e for e in report.doc[group] if e["name"] == name]
    if group in ("assisted", "worst_case"):
        r = stored["runs"][name]
        expected = _expected_metrics(r["t"], r["position"], r["force"], stored["task"],
                                     stored["model"], r["k_t"], r["k_n"])
        final = entry["final_distance_m"]
    else:
        r = stored[group][name]
        expected = _expected_metrics(r["t"], r["position"], r.get("force"), stored["task"],
                                     stored["model"])
        final = entry["outcome"]["final_distance_m"]
        assert entry["metrics"]["mean_k_t_n_per_m"] is None
    got = {**entry["metrics"], "final_distance_m": final}
    for key, value in expected.items():
        assert got[key] == pytest.approx(value, rel=0, abs=1e-9), key


def test_json_group_summaries_agree_with_the_stored_outcomes(report, stored):
    comparison = report.doc["comparison"]
    runs = stored["runs"]
    for group, mode in (("assisted", "patient"), ("worst_case", "worst_case")):
        attrs = [r["attrs"] for r in runs.values() if text_attr(r["attrs"]["mode"]) == mode]
        summary = comparison[group]
        assert summary["n"] == len(attrs)
        assert summary["success_rate"] == pytest.approx(
            np.mean([bool(a["success"]) for a in attrs]), abs=1e-12)
        assert summary["mean_collisions"] == pytest.approx(
            np.mean([int(a["collisions"]) for a in attrs]), abs=1e-12)
    for group in ("demonstrations", "unassisted"):
        attrs = [t["attrs"] for t in stored[group].values()]
        assert comparison[group]["n"] == len(attrs)
        assert comparison[group]["success_rate"] == pytest.approx(
            np.mean([bool(a["success"]) for a in attrs]), abs=1e-12)
        path_lengths = [float(np.sum(np.hypot(*np.diff(t["position"], axis=0).T)))
                        for t in stored[group].values()]
        assert comparison[group]["metric_means"]["path_length_m"] == pytest.approx(
            np.mean(path_lengths), rel=0, abs=1e-9)


# -- 2. reports never modify the sessions they read -------------------------------------------
def test_report_leaves_the_session_folder_byte_for_byte_unchanged(report):
    """sha256 and mtime of every file, lock files included: a reader takes no lock."""
    assert report.after == report.before


@pytest.fixture
def read_only(full_session):
    """The session file 0444 and its folder 0555 for the test; yields whether the OS
    enforces it (root, or CAP_DAC_OVERRIDE, writes anyway)."""
    folder = full_session.parent
    modes = {p: stat.S_IMODE(p.stat().st_mode) for p in (full_session, folder)}
    full_session.chmod(0o444)
    folder.chmod(0o555)
    probe = folder / ".write-probe"
    try:
        try:
            probe.touch()
            enforced = False
            probe.unlink()
        except PermissionError:
            enforced = True
        yield enforced
    finally:
        folder.chmod(modes[folder])
        full_session.chmod(modes[full_session])


@pytest.mark.slow
def test_rerun_into_the_same_folder_with_a_read_only_session(report, full_session, read_only):
    """A second report into the same --out, with the session read-only: exit 0, the same
    files (no temp files left), JSON identical but for its time stamp, session unchanged.
    Under root chmod does not stop writes, so this part then only shows nothing was
    written; test_reporting_opens_the_session_read_only checks the open modes."""
    folder = full_session.parent
    before = snapshot(folder, ignore_locks=False)
    done = run_cli("report", full_session, "--out", report.out, "--json")
    assert done.returncode == 0, (read_only, done.stderr)
    assert snapshot(folder, ignore_locks=False) == before
    assert sorted(p.name for p in report.out.iterdir()) == ["full.json", "full.pdf"]
    assert temp_files(report.out) == [] and temp_files(folder) == []
    again = json.loads((report.out / "full.json").read_text("utf-8"))
    assert again["generated_utc"] >= report.doc["generated_utc"]
    assert {k: v for k, v in again.items() if k != "generated_utc"} == \
        {k: v for k, v in report.doc.items() if k != "generated_utc"}
    (row,) = json.loads(done.stdout)["sessions"]
    assert row["pages"] == report.row["pages"]


@pytest.mark.slow
def test_reporting_opens_the_session_read_only(full_session, tmp_path, monkeypatch):
    """In-process, so it holds even as root: every h5py open of the session is mode "r",
    and no Python-level open of anything in the session's folder asks for writing."""
    import builtins

    from rlfd_cli.report import cohort

    folder = full_session.parent.resolve()
    h5_modes: list[tuple[str, str]] = []
    writes: list[tuple[str, str]] = []
    real_file, real_open, real_os_open = h5py.File, builtins.open, os.open

    def inside(path) -> bool:
        try:
            return Path(os.fsdecode(path)).resolve().is_relative_to(folder)
        except (TypeError, ValueError):
            return False

    def file(name, mode="r", *args, **kwargs):
        h5_modes.append((str(name), mode))
        return real_file(name, mode, *args, **kwargs)

    def py_open(path, mode="r", *args, **kwargs):
        if inside(path) and set(mode) & set("wax+"):
            writes.append((str(path), mode))
        return real_open(path, mode, *args, **kwargs)

    def low_open(path, flags, *args, **kwargs):
        if inside(path) and flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_TRUNC):
            writes.append((str(path), f"flags {flags:#o}"))
        return real_os_open(path, flags, *args, **kwargs)

    monkeypatch.setattr(h5py, "File", file)
    monkeypatch.setattr(builtins, "open", py_open)
    monkeypatch.setattr(io, "open", py_open)
    monkeypatch.setattr(os, "open", low_open)
    before = snapshot(full_session.parent, ignore_locks=False)
    row = cohort.report_one(full_session, tmp_path, "full", json_only=True)
    monkeypatch.undo()
    assert row["status"] == "ok", row["error"]
    assert h5_modes and all(mode == "r" for _, mode in h5_modes), h5_modes
    assert writes == []
    assert snapshot(full_session.parent, ignore_locks=False) == before
    assert (tmp_path / "full.json").is_file()


# -- 3. the batch -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def batch(full_session, tmp_path_factory) -> SimpleNamespace:
    """Two good sessions (the full one, the sample one), a text file named *.h5 and a
    truncated copy, reported as one folder."""
    root = tmp_path_factory.mktemp("batch")
    inputs = root / "sessions"
    inputs.mkdir()
    shutil.copyfile(full_session, inputs / "full.h5")
    shutil.copyfile(SAMPLE_SESSION, inputs / "sample.h5")
    (inputs / "notes.h5").write_text("not a session, just notes\n", encoding="utf-8")
    data = SAMPLE_SESSION.read_bytes()
    (inputs / "truncated.h5").write_bytes(data[: len(data) // 2])
    before = snapshot(inputs, ignore_locks=False)
    out = root / "out"
    done = run_cli("report", inputs, "--out", out, "--json")
    return SimpleNamespace(inputs=inputs, out=out, done=done, before=before,
                           result=json.loads(done.stdout) if done.stdout else None)


@pytest.mark.slow
def test_batch_exit_code_and_rows(batch):
    assert batch.done.returncode == 6, batch.done.stderr
    assert "2 of 4 session(s) could not be reported" in batch.done.stderr
    rows = batch.result["sessions"]
    assert [Path(r["session_file"]).name for r in rows] == \
        ["full.h5", "notes.h5", "sample.h5", "truncated.h5"]
    assert [r["status"] for r in rows] == ["ok", "error", "ok", "error"]
    assert batch.result["failed"] == 2
    errors = {Path(r["session_file"]).name: r["error"] for r in rows if r["error"]}
    assert "not an HDF5 file" in errors["notes.h5"]
    assert "truncated" in errors["truncated.h5"]
    assert batch.result["cohort_csv"] == str(batch.out / "cohort.csv")
    assert batch.result["cohort_pdf"] == str(batch.out / "cohort.pdf")


@pytest.mark.slow
def test_batch_writes_one_complete_report_per_good_session_only(batch):
    assert visible_files(batch.out) == {"full.pdf", "full.json", "sample.pdf", "sample.json",
                                        "cohort.csv", "cohort.pdf"}
    assert temp_files(batch.out) == []
    expected = {"full": (5, 2, 2, 4), "sample": (5, 2, 2, 0)}
    rows = {Path(r["session_file"]).stem: r for r in batch.result["sessions"]}
    for stem, counts in expected.items():
        doc = json.loads((batch.out / f"{stem}.json").read_text("utf-8"))
        assert tuple(len(doc[k]) for k in ("demonstrations", "unassisted", "assisted",
                                           "worst_case")) == counts
        assert doc["session"]["file"] == rows[stem]["session_file"]
    for stem in expected:
        assert pdf_pages(batch.out / f"{stem}.pdf") == rows[stem]["pages"]
    # the sample has no worst-case runs, hence no Fig. 10 page
    assert figure_numbers(batch.out / "sample.pdf") == ["7", "8", "9"]
    assert figure_numbers(batch.out / "full.pdf") == ["7", "8", "9", "10"]


@pytest.mark.slow
def test_batch_cohort_csv_has_one_row_per_session(batch):
    with (batch.out / "cohort.csv").open(newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    assert [Path(r["session_file"]).name for r in rows] == \
        ["full.h5", "notes.h5", "sample.h5", "truncated.h5"]
    by_name = {Path(r["session_file"]).name: r for r in rows}
    for name in ("notes.h5", "truncated.h5"):
        assert by_name[name]["status"] == "error"
        assert by_name[name]["error"].startswith(str(batch.inputs / name))
        assert by_name[name]["report_pdf"] == by_name[name]["report_json"] == ""
    json_rows = {Path(r["session_file"]).name: r for r in batch.result["sessions"]}
    for name in ("notes.h5", "truncated.h5"):
        assert by_name[name]["error"] == json_rows[name]["error"]
    with h5py.File(batch.inputs / "full.h5", "r") as h5:
        session_id = text_attr(h5.attrs["session_id"])
        k = int(h5["model/gmm"].attrs["K"])
        worst = sum(int(g.attrs["collisions"]) for g in h5["assistance"].values()
                    if text_attr(g.attrs["mode"]) == "worst_case")
    full = by_name["full.h5"]
    assert (full["status"], full["session_id"], full["K"]) == ("ok", session_id, str(k))
    assert (full["n_demonstrations"], full["n_unassisted"], full["n_assisted"],
            full["n_worst_case"]) == ("5", "2", "2", "4")
    assert full["worst_case_collisions"] == str(worst)
    assert by_name["sample.h5"]["worst_case_collisions"] == ""


@pytest.mark.slow
def test_batch_cohort_pdf_lists_the_sessions_and_the_failures(batch):
    assert pdf_pages(batch.out / "cohort.pdf") >= 1
    text = "\n".join(pdf_page_texts(batch.out / "cohort.pdf"))
    assert "4 session(s): 0 safety check FAILED, 2 not checked, 2 could not be read" in text
    for name in ("full.h5", "sample.h5", "notes.h5", "truncated.h5"):
        assert name in text


@pytest.mark.slow
def test_batch_never_modifies_its_inputs(batch):
    assert snapshot(batch.inputs, ignore_locks=False) == batch.before


@pytest.fixture(scope="module")
def small_sessions(tmp_path_factory) -> SimpleNamespace:
    """Cheap sessions for the naming tests: same file name in two folders, plus others."""
    root = tmp_path_factory.mktemp("small")
    for sub in ("a", "b", "c", "d"):
        (root / sub).mkdir()
    a = make_small_session(root / "a" / "session.h5", seed=1)
    b = make_small_session(root / "b" / "session.h5", seed=2)
    c = root / "c" / "session-2.h5"
    shutil.copyfile(a, c)
    d = root / "d" / "cohort.h5"
    shutil.copyfile(b, d)
    broken = root / "d" / "broken.h5"
    broken.write_bytes(b"\x00" * 64)
    return SimpleNamespace(root=root, a=a, b=b, c=c, d=d, broken=broken)


@pytest.fixture(scope="module")
def json_only_batch(small_sessions, tmp_path_factory) -> SimpleNamespace:
    out = tmp_path_factory.mktemp("json-only") / "out"
    s = small_sessions
    done = run_cli("report", s.a, s.b, s.broken, "--out", out, "--json-only", "--json")
    return SimpleNamespace(out=out, done=done, result=json.loads(done.stdout))


def test_json_only_writes_no_pdf_and_its_json_output_parses(json_only_batch):
    b = json_only_batch
    assert b.done.returncode == 6, b.done.stderr
    assert [r["status"] for r in b.result["sessions"]] == ["ok", "ok", "error"]
    assert "cohort_pdf" not in b.result
    assert list(b.out.glob("*.pdf")) == []
    assert visible_files(b.out) == {"session.json", "session-2.json", "cohort.csv"}
    assert all(r["report_pdf"] is None and r["pages"] is None for r in b.result["sessions"])
    assert temp_files(b.out) == []


def test_same_file_name_in_two_folders_gets_two_outputs(json_only_batch, small_sessions):
    rows = json_only_batch.result["sessions"][:2]
    assert [r["report_json"] for r in rows] == [str(json_only_batch.out / "session.json"),
                                                str(json_only_batch.out / "session-2.json")]
    for row, source in zip(rows, (small_sessions.a, small_sessions.b), strict=True):
        doc = json.loads(Path(row["report_json"]).read_text("utf-8"))
        assert doc["session"]["file"] == str(source)
        with h5py.File(source, "r") as h5:
            assert doc["session"]["session_id"] == text_attr(h5.attrs["session_id"])
            first = h5["demonstrations/demo_001/position"][()]
        length = float(np.sum(np.hypot(*np.diff(first, axis=0).T)))
        assert doc["demonstrations"][0]["metrics"]["path_length_m"] == pytest.approx(
            length, rel=0, abs=1e-12)
    assert rows[0]["session_id"] != rows[1]["session_id"]


def test_a_session_given_twice_is_reported_once(small_sessions, tmp_path):
    """The same file twice, by another spelling (./), through a link or a hard link, or in
    its folder too: one report and one cohort row, the first name kept, and a warning that
    names each duplicate (it made session.json and session-2.json, two identical rows)."""
    s = small_sessions
    folder = tmp_path / "in"
    folder.mkdir()
    a = Path(shutil.copyfile(s.a, folder / "a.h5"))
    (folder / "link.h5").symlink_to(a)
    os.link(a, tmp_path / "hard.h5")
    out = tmp_path / "out"
    done = run_cli("report", a, a, f"{folder}/./a.h5", folder / "link.h5", tmp_path / "hard.h5",
                   s.b, folder, "--out", out, "--json-only", "--json")
    assert done.returncode == 0, done.stderr
    rows = json.loads(done.stdout)["sessions"]
    assert [r["session_file"] for r in rows] == [str(a), str(s.b)]
    assert visible_files(out) == {"a.json", "session.json", "cohort.csv"}
    with (out / "cohort.csv").open(newline="", encoding="utf-8") as handle:
        assert [r["session_file"] for r in csv.DictReader(handle)] == [str(a), str(s.b)]
    warnings = done.stderr.splitlines()
    assert warnings == [
        f"warning: {a}: given more than once; reported once, as {a}",
        f"warning: {a}: given more than once; reported once, as {a}",
        f"warning: {folder / 'link.h5'}: the same file as {a}; reported once, as {a}",
        f"warning: {tmp_path / 'hard.h5'}: the same file as {a}; reported once, as {a}",
        f"warning: {a}: given more than once; reported once, as {a}",
        f"warning: {folder / 'link.h5'}: the same file as {a}; reported once, as {a}",
    ]


@pytest.fixture(scope="module")
def name_clash_batch(small_sessions, tmp_path_factory) -> SimpleNamespace:
    """a/session.h5, b/session.h5, c/session-2.h5 and d/cohort.h5, with PDFs."""
    out = tmp_path_factory.mktemp("clash") / "out"
    s = small_sessions
    done = run_cli("report", s.a, s.b, s.c, s.d, "--out", out, "--json")
    assert done.returncode == 0, done.stderr
    return SimpleNamespace(out=out, done=done, rows=json.loads(done.stdout)["sessions"])


@pytest.mark.slow
def test_numbered_output_names_do_not_collide_with_real_names(name_clash_batch):
    jsons = [r["report_json"] for r in name_clash_batch.rows[:3]]
    assert len(set(jsons)) == 3, jsons


@pytest.mark.slow
def test_a_session_named_cohort_keeps_its_report(name_clash_batch):
    row = name_clash_batch.rows[3]
    assert Path(row["session_file"]).name == "cohort.h5"
    pdf = Path(row["report_pdf"])
    assert pdf_pages(pdf) == row["pages"]
    assert pdf_page_texts(pdf)[0].lstrip().startswith("rlfd session report")
    assert pdf_page_texts(name_clash_batch.out / "cohort.pdf")[0].lstrip().startswith(
        "rlfd cohort summary")


@pytest.mark.slow
def test_cohort_pdf_has_a_chart_and_tells_same_named_files_apart(name_clash_batch, tmp_path):
    pdf = name_clash_batch.out / "cohort.pdf"
    texts = pdf_page_texts(pdf)
    assert "session created (local time, UTC" in texts[0]  # the chart's time axis
    # what "failed" counts is said: safety checks that failed, sessions that could not be read
    assert re.search(r"4 session\(s\): \d+ safety check FAILED, \d+ not checked, 0 could "
                     r"not be read", " ".join(texts[0].split())), texts[0][:300]
    table = "\n".join(texts[1:])
    for name in ("a/session.h5", "b/session.h5", "session-2.h5", "cohort.h5"):
        assert name in table, name
    assert all("not a medical device" in t for t in texts)
    # a and b are unrelated sessions that share the bundled profile's patient id: two
    # patients (split by their --continue-from chains), each with a copy: a progress page each
    assert sum("Progress of patient P-0001:" in t for t in texts) == 1
    assert sum("Progress of patient P-0001 #2:" in t for t in texts) == 1


# -- 4. interrupting a batch ------------------------------------------------------------------
@pytest.fixture(scope="module")
def interrupted(full_session, tmp_path_factory) -> SimpleNamespace:
    """A 5-session batch (PDFs, 2 workers) sent SIGINT, like Ctrl-C to its whole process
    group, as soon as its first report file appears."""
    root = tmp_path_factory.mktemp("interrupt")
    inputs = root / "sessions"
    inputs.mkdir()
    for i in range(1, 6):
        shutil.copyfile(full_session, inputs / f"s{i}.h5")
    before = snapshot(inputs, ignore_locks=False)
    out = root / "out"
    proc = subprocess.Popen([sys.executable, "-m", "rlfd_cli", "report", str(inputs),
                             "--out", str(out), "--workers", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL, env=cli_env(), start_new_session=True)
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if out.is_dir() and any(p.suffix in (".json", ".pdf") for p in out.iterdir()
                                    if not p.name.startswith(".")):
                break
            time.sleep(0.01)
        at_signal = visible_files(out) if out.is_dir() else set()
        assert proc.poll() is None, "the batch finished before it could be interrupted"
        os.killpg(proc.pid, signal.SIGINT)
        t_signal = time.monotonic()
        stdout, stderr = proc.communicate(timeout=120)
        seconds = time.monotonic() - t_signal
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    return SimpleNamespace(inputs=inputs, out=out, before=before, at_signal=at_signal,
                           code=proc.returncode, stdout=stdout, stderr=stderr, seconds=seconds)


@pytest.mark.slow
def test_interrupted_batch_leaves_only_complete_files(interrupted, report):
    out = interrupted.out
    assert interrupted.code == 130, interrupted.stderr
    assert temp_files(out) == []
    files = visible_files(out)
    stems = {f"s{i}" for i in range(1, 6)}
    assert files <= {f"{s}.{ext}" for s in stems for ext in ("json", "pdf")} | \
        {"cohort.csv", "cohort.pdf"}
    assert not (stems <= {Path(f).stem for f in files if f.endswith(".pdf")}), \
        "every report was finished: the interruption came too late to test anything"
    for name in files:
        path = out / name
        if name == "cohort.pdf":
            assert pdf_pages(path) >= 1
        elif name.endswith(".pdf"):  # complete: as long as an uninterrupted report
            assert pdf_pages(path) == report.row["pages"], name
        elif name.endswith(".json"):
            doc = json.loads(path.read_text("utf-8"))
            assert doc["report_format"] == "rlfd-report"
            assert len(doc["worst_case"]) == len(report.doc["worst_case"]) == 4
        elif name.endswith(".csv"):
            with path.open(newline="", encoding="utf-8") as handle:
                assert len(list(csv.DictReader(handle))) == 5
    assert snapshot(interrupted.inputs, ignore_locks=False) == interrupted.before
    assert temp_files(interrupted.inputs) == []


@pytest.mark.slow
def test_interrupted_batch_says_so(interrupted):
    """And names the last report it finished (the workers' reports are noted as their
    results arrive, so the parent knows them)."""
    assert interrupted.code == 130
    assert "interrupted" in interrupted.stderr
    finished = {str(interrupted.out / f) for f in visible_files(interrupted.out)
                if f.endswith(".pdf") and f != "cohort.pdf"}
    assert finished, "no report was finished"
    named = re.search(r"kept: report (\S+?\.pdf)", interrupted.stderr)
    assert named is not None and named.group(1) in finished, interrupted.stderr


@pytest.mark.slow
def test_interrupted_batch_starts_no_new_session(interrupted):
    """Sessions are handed to the 2 workers in input order, so when SIGINT comes with k
    reports finished (k PDFs), only s1 .. s(k+2) can have been started."""
    finished = sum(1 for f in interrupted.at_signal if f.endswith(".pdf"))
    in_flight = {f"s{i}" for i in range(1, finished + 3)}
    reported = {Path(f).stem for f in visible_files(interrupted.out) if f.startswith("s")}
    started_later = sorted(reported - in_flight)
    assert started_later == [], (sorted(interrupted.at_signal), round(interrupted.seconds, 1))


# -- 5. what the report says: data origin, verdict, conditions, no contradictions ----------------
@pytest.mark.slow
def test_every_page_says_the_data_are_simulated_and_rlfd_is_not_a_medical_device(report):
    texts = pdf_page_texts(report.pdf)
    assert report.doc["data_origin"]["simulated"] is True
    for i, text in enumerate(texts, start=1):
        assert "SIMULATED DATA" in text, i
        assert "not a medical device" in text, i
        assert f"page {i} of {len(texts)}" in text, i
        assert not re.search(r"\bnan\b", text, re.IGNORECASE), i


@pytest.mark.slow
def test_page_one_verdict_counts_reaching_b_and_collisions_separately(report, stored):
    first = " ".join(pdf_page_texts(report.pdf)[0].split())
    runs = [r["attrs"] for r in stored["runs"].values()]
    patient = [a for a in runs if text_attr(a["mode"]) == "patient"]
    worst = [a for a in runs if text_attr(a["mode"]) == "worst_case"]
    m = re.search(r"Assisted: (\d+) of (\d+) runs reached B", first)
    assert m and (int(m[1]), int(m[2])) == (sum(bool(a["goal_reached"]) for a in patient),
                                            len(patient))
    collisions = sum(int(a["collisions"]) for a in worst)
    m = re.search(r"Worst case: the robot against a constant push of f_max = 10 N .*? in 4 "
                  r"directions; expected: no wall collision, and B need not be reached .*? "
                  r"Result: (no wall collision|(\d+) wall collisions?).*?; (\d+) of 4 ended "
                  r"within 10 mm of B", first)
    assert m, first[:1500]
    assert (collisions == 0) == (m[1] == "no wall collision")
    assert int(m[3]) == sum(bool(a["goal_reached"]) for a in worst)
    alone = [t["attrs"] for t in stored["unassisted"].values()]
    m = re.search(r"Patient alone: (\d+) of (\d+) trials reached B", first)
    assert m and (int(m[1]), int(m[2])) == (sum(bool(a["goal_reached"]) for a in alone),
                                            len(alone))
    assert "What the measures mean" in first and "3σ band" in first and "SPARC" in first


def test_json_groups_runs_by_condition(report, stored):
    doc = report.doc
    (condition,) = doc["conditions"]  # one fit, default safety settings
    assert condition["settings"]["fit_id"] == "fit_001"
    assert condition["settings"]["stiffness_rise_limit"] is None
    assert condition["runs"] == sorted(stored["runs"])
    assert all(e["condition"] == "A" for e in doc["assisted"] + doc["worst_case"])
    (by,) = doc["comparison_by_condition"]
    assert by["assisted"]["n"] == len(doc["assisted"])
    worst = by["worst_case"]
    assert worst["goal_reached_rate"] == pytest.approx(
        np.mean([e["goal_reached"] for e in doc["worst_case"]]))
    assert worst["collision_free_rate"] == pytest.approx(
        np.mean([e["collisions"] == 0 for e in doc["worst_case"]]))


def _run(name: str, fit: str, rise: float = 0.0) -> SimpleNamespace:
    return SimpleNamespace(name=name, attrs={"fit_id": fit, "limits": {
        "stiffness_rise_limit": rise, "max_speed": 0.5, "force_trip": 25.0, "k_max": 1800.0}})


def test_runs_of_other_fits_or_safety_settings_are_other_conditions():
    from rlfd_cli.report.verdict import distinguishing_labels
    from rlfd_cli.workflow.conditions import run_conditions
    from rlfd_cli.workflow.reporting import CONDITION_EXTRAS, CONDITION_LIMITS

    runs = [_run("run_001", "fit_002"), _run("run_002", "fit_003"),
            _run("run_003", "fit_003", 500.0), _run("run_004", "fit_002")]
    c = run_conditions(runs, CONDITION_LIMITS, CONDITION_EXTRAS)
    assert c.of_run == {"run_001": "A", "run_002": "B", "run_003": "C", "run_004": "A"}
    assert [x["runs"] for x in c.table] == [["run_001", "run_004"], ["run_002"], ["run_003"]]
    short = distinguishing_labels(c.table)
    assert short["C"] == "model fit_003; stiffness-rise limit 500 N/m/s"
    assert short["A"] == "model fit_002; no stiffness-rise limit"


def test_runs_made_before_the_wall_floor_are_another_condition():
    from rlfd_cli.report.verdict import distinguishing_labels
    from rlfd_cli.workflow.conditions import run_conditions
    from rlfd_cli.workflow.reporting import CONDITION_EXTRAS, CONDITION_LIMITS

    before = _run("run_001", "fit_002")  # no wall_floor_factor: made before the floor
    after = _run("run_002", "fit_002")
    after.attrs["wall_floor_factor"] = 1.0
    tuned = _run("run_003", "fit_002")
    tuned.attrs.update(wall_floor_factor=2.0, stiffness_floor_factor=2.0)
    c = run_conditions([before, after, tuned], CONDITION_LIMITS, CONDITION_EXTRAS)
    assert c.of_run == {"run_001": "A", "run_002": "B", "run_003": "C"}
    labels = {x["id"]: x["label"] for x in c.table}
    same = "model fit_002; no stiffness-rise limit; speed limit 0.5 m/s; force trip 25 N"
    assert labels["A"] == f"{same}; no wall floor"
    assert labels["B"] == f"{same}; wall floor k >= 1 f_max / clearance"
    assert labels["C"] == (f"{same}; stiffness floor 2 f_max / clearance (rlfd check --tune)")
    # the same floor, named once
    assert distinguishing_labels(c.table)["A"] == "no wall floor"


def test_verdict_never_calls_a_run_that_missed_b_a_success():
    from rlfd_cli.report.verdict import count_phrase, worst_case_phrase

    missed = {"success": False, "goal_reached": False, "collisions": 0,
              "final_distance_m": 0.021, "stop_reason": "none"}
    hit = {**missed, "goal_reached": True, "collisions": 2}
    assert count_phrase([missed, hit], "runs") == (
        "1 of 2 runs reached B; 1 of 2 without touching a wall (2 wall collisions in total)")
    text = worst_case_phrase([missed, missed], 0.01, 10.0)
    assert text == ("the robot against a constant push of f_max = 10 N (the patient's largest "
                    "force) in 2 directions; expected: no wall collision, and B need not be "
                    "reached (the push holds the handle off the path). Result: no wall "
                    "collision; 0 of 2 ended within 10 mm of B (final distance 21 mm)")


def test_run_table_drops_columns_that_are_the_same_on_every_row():
    from rlfd_cli.report.tables import run_table

    def entry(name: str, sparc: float) -> dict:
        return {"name": name, "success": True, "goal_reached": True, "collisions": 0,
                "final_distance_m": 0.005, "stop_reason": "none",
                "metrics": {"sparc": sparc, "peak_force_n": 10.0}}

    doc = {"demonstrations": [], "unassisted": [], "worst_case": [], "conditions": [{}],
           "assisted": [entry("run_001", -3.0), entry("run_002", -3.5)]}
    columns, rows = run_table(doc)
    assert columns == ["Trial / run", "Kind", "SPARC\n[-]"]
    assert rows == [["run_001", "assisted", "-3.00"], ["run_002", "assisted", "-3.50"]]


def test_cohort_names_tell_apart_files_of_the_same_name():
    from rlfd_cli.report.cohort import display_names

    paths = [Path("/x/a/session.h5"), Path("/x/b/session.h5"), Path("/y/other.h5")]
    assert display_names(paths) == ["a/session.h5", "b/session.h5", "other.h5"]


def test_collisions_are_marked_where_the_path_met_the_wall():
    from rlfd_cli.files.task import load_task
    from rlfd_cli.workflow.drawn import collision_points

    task = load_task(ROOT / "sample_data" / "task_two_gaps.yaml").task
    gap = task.gaps[0]
    centre = np.asarray(gap.centre)
    across = np.array([-np.sin(np.radians(gap.wall_angle_deg)),
                       np.cos(np.radians(gap.wall_angle_deg))])
    along = np.array([np.cos(np.radians(gap.wall_angle_deg)),
                      np.sin(np.radians(gap.wall_angle_deg))])
    hit_at = centre + along * (gap.width / 2 + 0.02)  # on the solid wall, beside the opening
    path = hit_at + np.linspace(-0.01, 0.01, 201)[:, None] * across
    points = collision_points(path, task)
    assert points.shape == (1, 2)
    assert np.hypot(*(points[0] - hit_at)) <= task.reach + 1e-4  # first within the reach


@pytest.mark.slow
def test_a_session_of_imported_trials_is_not_called_simulated(tmp_path):
    session = make_small_session(tmp_path / "imported.h5", seed=4)
    done = run_cli("report", session, "--out", tmp_path / "out", "--json")
    assert done.returncode == 0, done.stderr
    (row,) = json.loads(done.stdout)["sessions"]
    doc = json.loads(Path(row["report_json"]).read_text("utf-8"))
    assert doc["data_origin"]["simulated"] is False
    assert doc["data_origin"]["measured_trials"] == 3
    for text in pdf_page_texts(Path(row["report_pdf"])):
        assert "SIMULATED" not in text
        assert "Measured data" in text and "not a medical device" in text


def test_fig8_applied_stiffness_is_compared_at_the_phase_the_run_read():
    """A run on the progress reference at half the demonstrated pace reads the schedule at
    its phase s = t / 2: what it applied is the learnt k at s, not at t. Drawn against the
    phase, it matches the learnt curve (no "applied" line); drawn against its own time it
    would differ by the whole rise. A wall floor that raised k is drawn, and named."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    from rlfd_cli.files.records import RunRecord
    from rlfd_cli.report.schedule_figures import plot_stiffness
    from rlfd_cli.workflow.reporting import _keep_applied
    from sim_helpers import make_schedule

    n = 2001  # 2 s schedule: k_n rises from 300 to 1500 N/m over its second half
    k_n = np.where(np.arange(n) < 1000, 300.0, 1500.0)
    schedule = make_schedule(np.zeros((n, 2)), 0.0, 800.0, k_n)
    t = np.arange(2 * n) * 1e-3  # the run: 4 s at half pace
    j = np.minimum((np.arange(2 * n) // 2), n - 1)
    phase = j * 1e-3

    def run(name: str, k_n_run: np.ndarray, **attrs) -> RunRecord:
        arrays = {"t": t, "k_t": np.full(2 * n, 800.0), "k_n": k_n_run, "phase": phase}
        return RunRecord(name, arrays, {"fit_id": "fit_001", "limits": {}, **attrs})

    applied: list[dict] = []
    _keep_applied(applied, run("run_001", k_n[j], wall_floor_factor=1.0))
    raised = np.maximum(k_n[j], 900.0)  # the floor holds k_n >= 900 N/m
    _keep_applied(applied, run("run_002", raised, wall_floor_factor=2.0))
    assert [e["wall_floor"] for e in applied] == [1.0, 2.0]  # another floor: another entry
    assert applied[0]["t"].max() == pytest.approx(phase.max())  # read at the phase
    ax = Figure().add_subplot()
    assert plot_stiffness(ax, schedule, "n", applied) is True
    labels = [line.get_label() for line in ax.get_lines()]
    drawn = [x for x in labels if x.startswith("k_n applied")]
    assert drawn == ["k_n applied in the runs\n(wall floor 2)"]
    # the run at its own pace alone: nothing to draw, and the caption is told so
    assert plot_stiffness(Figure().add_subplot(), schedule, "n", applied[:1]) is False
    # a run under an older check's --tune floor of 0.5 got the wall floor 1 (floor_of): the
    # label names the floor it ran with, the larger
    old_tune = [{**applied[1], "floor_factor": 0.5, "wall_floor": 1.0}]
    ax = Figure().add_subplot()
    plot_stiffness(ax, schedule, "n", old_tune)
    assert [x.get_label() for x in ax.get_lines() if x.get_label().startswith("k_n applied")] \
        == ["k_n applied in the runs\n(wall floor 1)"]


@pytest.mark.parametrize("knot_every", [1, 40])
def test_fig8_corner_is_found_on_a_mean_that_turns_at_knots(knot_every):
    """A mean path east for 2 s, a quarter circle of 0.5 s, north for 2 s, at 50 mm/s:
    one corner of 90 degrees over the arc, whether the path is smooth (a knot every tick)
    or piecewise linear between knots 40 ms apart (as the aligned band's mean is), where
    the heading turns in steps at the knots and not at all between them."""
    from rlfd_cli.model.schedule import heading
    from rlfd_cli.report.schedule_figures import corners
    from sim_helpers import make_schedule

    dt, speed, radius = 1e-3, 0.05, 0.05 * 0.5 / (np.pi / 2)
    t = np.arange(4501) * dt
    s = speed * t  # arc length
    a, b = 2 * speed, 2 * speed + radius * np.pi / 2  # the arc's ends
    phi = np.clip((s - a) / radius, 0.0, np.pi / 2)
    x1 = np.where(s < a, s, a + radius * np.sin(phi))
    x2 = np.where(s < b, radius * (1 - np.cos(phi)), radius + (s - b))
    mu = np.column_stack([x1, x2])
    knots = np.arange(0, t.shape[0], knot_every)
    mu = np.column_stack([np.interp(t, t[knots], mu[knots, k]) for k in (0, 1)])
    found = corners(make_schedule(mu, heading(mu, dt), 1000.0, 1000.0))
    assert len(found) == 1
    (corner,) = found
    assert corner.turn_deg == pytest.approx(90.0, abs=6.0)
    assert 1.9 <= corner.start_s <= 2.1 and 2.4 <= corner.end_s <= 2.6
