"""Page 1 of the session report leads with the safety verdict: passed / failed / not run,
read back from the PDF's text (pypdf), with the numbers of the check that gave it; and the
JSON carries the same verdict. Also the therapist's note (rlfd note) on page 2."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from conftest import run_cli
from pdf_tools import pdf_page_texts, pdf_page_texts_drawn

ROOT = Path(__file__).resolve().parents[1]


def _one_line(text: str) -> str:
    return re.sub(r"\s+", " ", text)


def _report(sample_session: Path, out: Path) -> tuple[list[str], dict]:
    done = run_cli("report", sample_session, "--out", out)
    assert done.returncode == 0, done.stderr
    pages = pdf_page_texts(out / f"{sample_session.stem}.pdf")
    doc = json.loads((out / f"{sample_session.stem}.json").read_text())
    return [_one_line(p) for p in pages], doc


def _check(sample_session: Path, *args: str) -> tuple[int, dict]:
    done = run_cli("check", sample_session, "--runs", "40", "--workers", "1", "--json", *args)
    return done.returncode, json.loads(done.stdout)


@pytest.mark.slow
def test_page_one_says_the_check_was_not_run(sample_session: Path, tmp_path: Path) -> None:
    pages, doc = _report(sample_session, tmp_path / "out")
    first = pages[0]
    assert "SAFETY CHECK NOT RUN" in first
    assert "rlfd check was never run on this session" in first
    assert "PASSED" not in first and "FAILED" not in first
    assert doc["safety_check"]["status"] == "not_checked"
    # the verdict comes before the outcomes of the runs
    assert first.index("SAFETY CHECK") < first.index("What the runs and trials did")


@pytest.mark.slow
def test_page_one_says_the_check_failed_with_its_numbers(sample_session: Path, tmp_path: Path,
                                                         ) -> None:
    # The sample's model passes as learnt with its 5 mm handle; with a 10.5 mm handle on the
    # same layout (2 mm of clearance left at D) the learnt schedule collides.
    task = (ROOT / "sample_data" / "task_two_gaps.yaml").read_text()
    big = tmp_path / "big-handle.yaml"
    big.write_text(task.replace("handle_radius: 0.005", "handle_radius: 0.0105"))
    assert big.read_text() != task
    code, check = _check(sample_session, "--task", str(big))
    assert code != 0 and check["passed"] is False
    pages, doc = _report(sample_session, tmp_path / "out")
    first = pages[0]
    assert "SAFETY CHECK FAILED" in first and "PASSED" not in first
    n, k = check["runs"], check["collisions"]
    lo, hi = check["collision_ci95"]
    assert f"{k} of {n} simulated runs" in first
    assert f"collision probability {100 * k / n:.1f} %" in first
    assert f"95 % Wilson interval {100 * lo:.1f} % to {100 * hi:.1f} %" in first
    assert "On layout two-gaps" in first
    assert doc["safety_check"]["status"] == "failed"
    assert doc["safety_check"]["collisions"] == k


@pytest.mark.slow
def test_page_one_says_the_check_passed(sample_session: Path, tmp_path: Path) -> None:
    code, check = _check(sample_session, "--max-collision-probability", "1")
    assert code == 0 and check["passed"] is True
    pages, doc = _report(sample_session, tmp_path / "out")
    first = pages[0]
    assert "SAFETY CHECK PASSED" in first and "FAILED" not in first
    assert f"{check['collisions']} of {check['runs']} simulated runs" in first
    assert "allowed at most 100.0 %" in first
    assert doc["safety_check"]["status"] == "passed"
    # whose force each number is, and what the worst case is expected to do
    assert "patient's force" in first
    # a note added afterwards is printed on page 2 with who wrote it and when
    done = run_cli("note", sample_session, "Tired after run 2; pain 2/10.")
    assert done.returncode == 0, done.stderr
    pages, doc = _report(sample_session, tmp_path / "again")
    assert "Tired after run 2; pain 2/10." in pages[1]
    assert doc["notes"][-1]["text"] == "Tired after run 2; pain 2/10."
    assert re.search(r"\d{4}-\d\d-\d\d \d\d:\d\d [+-]\d\d:\d\d", pages[1])  # local + offset


def test_note_refuses_bad_text(sample_session: Path) -> None:
    before = sample_session.read_bytes()
    for text in ("", "   ", "a" * 2001, "bell\x07"):
        done = run_cli("note", sample_session, text)
        assert done.returncode == 2, (text, done.stderr)
        assert done.stderr.startswith("error: ") and "Traceback" not in done.stderr
    assert sample_session.read_bytes() == before  # nothing written


@pytest.mark.slow
def test_a_note_in_any_script_is_reported(sample_session: Path, tmp_path: Path) -> None:
    """Characters no font of the report has (CJK, emoji, math letters, outside the Basic
    Multilingual Plane too) are drawn as matplotlib's missing-glyph box, and the PDF's text
    and the JSON keep them exactly; the report does not fail (it did: exit 6)."""
    text = "Ünïcode – ✓ 日本 🙂 𝛼 σ"
    done = run_cli("note", sample_session, text)
    assert done.returncode == 0, done.stderr
    pages, doc = _report(sample_session, tmp_path / "out")
    assert text in pages[1]
    assert doc["notes"][-1]["text"] == text


@pytest.mark.slow
def test_every_note_is_in_the_pdf_newest_first(sample_session: Path, tmp_path: Path) -> None:
    """Notes that do not fit on page 2 go on notes pages after it, all of them, newest first
    (page 2 used to draw the last 8 and stop at the page's bottom: a 2000-character note ran
    off it and the newest notes were left out); a note's own line breaks are kept."""
    long_note = " ".join(f"w{i:03d}" for i in range(399))  # 1995 characters
    texts = [long_note, *(f"short note {i}" for i in range(1, 11)), "line one\nline two"]
    for text in texts:
        done = run_cli("note", sample_session, text)
        assert done.returncode == 0, done.stderr
    _, doc = _report(sample_session, tmp_path / "out")
    assert [n["text"] for n in doc["notes"][-len(texts):]] == texts
    pages = pdf_page_texts_drawn(tmp_path / "out" / f"{sample_session.stem}.pdf")
    assert "on the notes page after this one" in pages[1]
    notes = [p for p in pages if p.startswith("Therapist's notes (newest first)")]
    assert notes, "no notes page"
    joined = " ".join(notes)
    for i in range(399):
        assert f"w{i:03d}" in joined
    order = [joined.index(f"short note {i} ") for i in range(10, 0, -1)]
    assert order == sorted(order)  # newest first
    assert joined.index("line one line two") < order[0]


def test_note_takes_ordinary_text_as_written(sample_session: Path) -> None:
    """Bulleted notes (a leading "-") are text, not options; a Windows line break is one
    line break and a leading byte-order mark is dropped; the joiners, marks and soft hyphen
    of ordinary writing are kept; a directional override is refused, naming the session."""
    from rlfd_cli.files.session import read_session

    cases = {"- tired after run 2\n- mild spasm": "- tired after run 2\n- mild spasm",
             "-5° wrist extension": "-5° wrist extension",
             "pasted\r\nfrom Windows": "pasted\nfrom Windows",
             "\ufeffafter a BOM": "after a BOM",
             "می\u200cخواهم; 👩\u200d⚕️; re\u00adport; \u200fשלום": None}
    for given, stored in cases.items():
        done = run_cli("note", sample_session, given, "--json")
        assert done.returncode == 0, (given, done.stderr)
        assert json.loads(done.stdout)["text"] == (given if stored is None else stored)
    with read_session(sample_session) as reader:
        kept = [e["details"]["text"] for e in reader.audit() if e["action"] == "note"]
    assert kept[-len(cases):] == [given if stored is None else stored
                                  for given, stored in cases.items()]
    refused = run_cli("note", sample_session, "evil \u202e txt")
    assert refused.returncode == 2
    assert refused.stderr.startswith(f"error: {sample_session}: the note holds a directional "
                                     "override (U+202E")


@pytest.mark.slow
def test_dollar_signs_are_text_not_mathtext(tmp_path: Path) -> None:
    """A "$" in a note or a session's file name is printed as written in the session's PDF
    and the cohort's: matplotlib's mathtext turned "Paid $20 parking and $5 coffee" into
    "Paid 20*parkingand*5 coffee" and "S_$x^2$" into "S_x²"."""
    import shutil

    from conftest import SAMPLE_SESSION

    odd = Path(shutil.copyfile(SAMPLE_SESSION, tmp_path / "S_$x^2$.h5"))
    plain = Path(shutil.copyfile(SAMPLE_SESSION, tmp_path / "plain.h5"))
    note = "Paid $20 parking and $5 coffee"
    assert run_cli("note", odd, note).returncode == 0
    done = run_cli("report", odd, plain, "--out", tmp_path / "out")
    assert done.returncode == 0, done.stderr
    pages = [_one_line(p) for p in pdf_page_texts(tmp_path / "out" / "S_$x^2$.pdf")]
    assert "S_$x^2$" in pages[0]
    assert note in pages[1]
    cohort = " ".join(_one_line(p) for p in pdf_page_texts(tmp_path / "out" / "cohort.pdf"))
    assert "S_$x^2$" in cohort


def test_the_gaps_are_counted_from_the_layout_not_assumed_two():
    """A three-gap layout's report said "through both gaps" and captioned only t_C, t_D."""
    from rlfd_cli.report.figure_pages import gap_times_phrase
    from rlfd_cli.report.verdict import count_phrase

    def run(gaps: str) -> dict:
        return {"success": True, "goal_reached": True, "collisions": 0,
                "collisions_by_gap": dict.fromkeys(gaps, 0)}

    assert count_phrase([run("CD")] * 3, "runs") == \
        "3 of 3 runs reached B through both gaps without touching a wall"
    assert count_phrase([run("CED")] * 2, "runs") == \
        "2 of 2 runs reached B through all 3 gaps without touching a wall"
    assert count_phrase([run("C")], "runs") == \
        "1 of 1 runs reached B through the gap without touching a wall"
    assert gap_times_phrase({"C": 2.8, "E": 5.0, "D": 8.0}) == \
        "Dotted lines: t_C, t_E, t_D, when the mean path is in gaps C, E and D. "
    assert gap_times_phrase({}) == ""


def test_fig7_letters_its_panels_and_caption_alike_without_patient_alone_trials(tmp_path):
    """Without patient-alone trials Fig. 7 has two panels, (a) and (b); the caption that
    explains the GMM's ellipses said (c)."""
    from conftest import run_cli
    from pdf_tools import pdf_page_texts

    root = Path(__file__).resolve().parents[1]
    session = tmp_path / "s.h5"
    for args in (("record", session, "--profile", root / "profiles" / "paper.yaml", "--task",
                  root / "sample_data" / "task_two_gaps.yaml", "--trials", "3", "-q"),
                 ("fit", session, "--k", "2", "-q"),
                 ("report", session, "--out", tmp_path / "rep", "-q")):
        done = run_cli(*args)
        assert done.returncode == 0, done.stderr
    fig7 = next(t for t in pdf_page_texts(tmp_path / "rep" / "s.pdf") if "Fig. 7" in t)
    text = " ".join(fig7.split())
    assert "(a) Demonstrations" in text and "(b) GMM" in text, text[:400]
    assert "(b) Each ellipse spans" in text and "(c)" not in text, text[:600]
