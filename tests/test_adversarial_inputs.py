"""Adversarial corpus, class "inputs": what a user hands in: profiles and task files (YAML), CSVs
(including the 10-million-row one), option values at and beyond their types' limits.

Run and judged by tests/adversarial_helpers.py (its docstring says what every case must show);
the corpus-wide counts are in tests/test_adversarial_corpus.py.
"""

from __future__ import annotations

import gzip
from collections.abc import Iterator
from pathlib import Path

import h5py
import numpy as np
import pytest

from adversarial_helpers import (
    BILLION_LAUGHS,
    GOOD_ROWS,
    HANG,
    PAPER_PROFILE,
    QUICK,
    TIMEOUT,
    TWO_GAPS,
    Case,
    MiB,
    Outcome,
    check_case,
    check_clean_exit,
    check_durations,
    chmod,
    corpus_case,
    corpus_outcomes,
    corpus_params,
    csv_case,
    csv_text,
    expect_f_max_ten,
    expect_good_rows,
    expect_valid_profile,
    make_dir,
    make_fifo,
    make_symlink,
    profile_case,
    profile_with,
    rows_with,
    run_forked,
    run_limited,
    sparse,
    task_case,
    tree_state,
    write_big,
)
from conftest import VALID_PROFILE

pytestmark = pytest.mark.slow


TINY_STEP_CSV = "t,x1,x2\n" + "".join(
    f"{i * 5e-324!r},{0.01 * i!r},{0.002 * i!r}\n" for i in range(20))
EPOCH_CSV = "t,x1,x2\n" + "".join(
    f"{1765800000.0 + i * 0.001!r},{0.0001 * i!r},{0.00002 * i!r}\n" for i in range(50))


def export_round_trips(folder: Path, out: Outcome) -> None:
    """Exported epoch-clock times import back bit for bit (into a new session)."""
    assert out.result.returncode == 0, out.result.stderr
    again = run_forked(["record", "again.h5", "--profile", str(PAPER_PROFILE),
                            "--from-csv", "csv/demo_001.csv"], folder)
    assert again.returncode == 0, again.stderr
    with h5py.File(folder / "e.h5", "r") as a, h5py.File(folder / "again.h5", "r") as b:
        for key in ("t", "position"):
            np.testing.assert_array_equal(a[f"demonstrations/demo_001/{key}"][()],
                                          b[f"demonstrations/demo_001/{key}"][()])
    t = np.loadtxt(folder / "csv" / "demo_001.csv", delimiter=",", skiprows=1)[:, 0]
    assert (np.diff(t) > 0).all()


def record_epoch(folder: Path) -> None:
    done = run_forked(["record", "e.h5", "--profile", str(PAPER_PROFILE),
                           "--from-csv", "epoch.csv"], folder)
    assert done.returncode == 0, done.stderr


OPTIONS = [("assist", "--seed", "18446744073709551617"), ("assist", "--seed", "-1"),
           ("record", "--seed", "18446744073709551617"), ("fit", "--seed", "4294967296"),
           ("fit", "--seed", "-5"), ("assist", "--force-trip", "inf"),
           ("assist", "--force-trip", "nan"), ("assist", "--stiffness-rise-limit", "inf"),
           ("assist", "--max-speed", "nan")]


def option_case(command: str, option: str, value: str) -> Case:
    argv = {"assist": ["assist", "--unchecked", "s.h5", "--trials", "1"], "fit": ["fit", "s.h5"],
            "record": ["record", "s.h5", "--task", str(TWO_GAPS), "--trials", "1"]}
    slug = f"{command}{option}-{value}".replace("--", "-").replace(".", "")
    return corpus_case("inputs", slug, [*argv[command], option, value], [option])


CASES: list[Case] = [
    # == profiles (rlfd profile validate) ========================================================
    profile_case("profile-scalar-number", "42\n", ["bad.yaml:1:", "mapping"]),
    profile_case("profile-null-document", "~\n", ["bad.yaml:1:", "mapping"]),
    profile_case("profile-comment-only", "# f_max: 10.0\n", ["bad.yaml:1:", "mapping"]),
    profile_case("profile-utf16-bom", VALID_PROFILE.encode("utf-16"), ["bad.yaml:1:", "UTF-8"]),
    profile_case("profile-raw-nul-byte", VALID_PROFILE.encode() + b"notes: a\x00b\n", ["NUL"]),
    profile_case(
        "profile-10-mb",
        None,
        ["too large"],
        overlaps="profile-huge",
        prepare=write_big("bad.yaml", VALID_PROFILE.encode() + b"notes: ", b"x", 10 * MiB),
    ),
    profile_case(
        "profile-sparse-8-gb",
        None,
        ["too large"],
        prepare=sparse("bad.yaml", 8 << 30),
        timeout=QUICK,
    ),
    profile_case(
        "profile-python-name-tag",
        "patient_id: !!python/name:os.system ''\nf_max: 10.0\nk_max: 1800.0\ntau: 0.15\n",
        ["bad.yaml:1:", "tags"],
    ),
    profile_case(
        "profile-binary-tag", profile_with(notes="!!binary aGVsbG8="), ["bad.yaml:5:", "tags"]
    ),
    profile_case("profile-merge-key", VALID_PROFILE + "<<: {tau: 0.2}\n", ["bad.yaml:5:", "merge"]),
    profile_case(
        "profile-patient-id-number",
        profile_with(patient_id="1234"),
        ["bad.yaml:1: patient_id:", "valid string"],
    ),
    profile_case(
        "profile-f-max-list", profile_with(f_max="[10.0]"), ["bad.yaml:2: f_max:", "valid number"]
    ),
    profile_case("profile-tau-empty", profile_with(tau=""), ["bad.yaml:4: tau:", "valid number"]),
    profile_case(
        "profile-f-max-zero",
        profile_with(f_max="0.0"),
        ["bad.yaml:2: f_max:", "greater than or equal to 0.1"],
    ),
    profile_case(
        "profile-k-max-overflows", profile_with(k_max="1.0e+400"), ["bad.yaml:3: k_max:", "finite"]
    ),
    # YAML 1.2 core schema: 15e-2 is a number (rlfd reads YAML scalars as YAML 1.2 does).
    profile_case(
        "profile-bare-exponent-accepted",
        profile_with(tau="15e-2"),
        [],
        kind="ok",
        check=expect_valid_profile,
    ),
    profile_case(
        # YAML 1.2 core schema: 1.8e3 is the number 1800.
        "profile-exponent-without-sign-accepted",
        profile_with(k_max="1.8e3"),
        [],
        kind="ok",
        check=expect_valid_profile,
    ),
    profile_case(
        # YAML 1.2 core schema: 010 is decimal 10 (never YAML 1.1's octal 8).
        "profile-f-max-leading-zero-accepted",
        profile_with(f_max="010"),
        [],
        kind="ok",
        check=expect_f_max_ten,
    ),
    profile_case(
        "profile-k-max-sexagesimal",
        profile_with(k_max="1:30"),
        ["bad.yaml:3: k_max:"],
    ),
    profile_case(
        "profile-notes-5000-chars", profile_with(notes="x" * 5000), ["bad.yaml:5: notes:", "2000"]
    ),
    profile_case(
        "profile-unknown-key-1000-chars",
        VALID_PROFILE + "k" * 1000 + ": 1\n",
        ["bad.yaml:5:", "unknown field"],
    ),
    profile_case(
        "profile-5000-unknown-keys",
        "".join(f"k{i}: {i}\n" for i in range(5000)),
        ["unknown field"],
        max_lines=25,
    ),
    profile_case(
        "profile-boolean-key",
        VALID_PROFILE + "yes: 2\n",
        ["bad.yaml:5:"],
    ),
    profile_case(
        "profile-integer-key", VALID_PROFILE + "1: 2\n", ["bad.yaml:5:", "Keys should be strings"]
    ),
    profile_case(
        "profile-deep-block-nesting",
        "notes:\n" + "".join(" " * i + f"k{i}:\n" for i in range(1, 300)) + " " * 300 + "v: 1\n",
        ["bad.yaml", "notes"],
        max_lines=6,
    ),
    profile_case(
        "profile-deep-flow-nesting",
        "notes: " + "[" * 30000 + "]" * 30000 + "\n",
        ["bad.yaml:1:", "nested"],
        timeout=HANG,
        heavy=True,
    ),
    profile_case(
        "profile-tab-indentation",
        "patient_id: P-0001\n\tf_max: 10.0\n",
        ["bad.yaml:2:", "malformed YAML"],
    ),
    profile_case(
        "profile-is-directory", None, ["not a regular file"], prepare=make_dir("bad.yaml")
    ),
    profile_case(
        "profile-is-fifo",
        None,
        ["not a regular file"],
        prepare=make_fifo("bad.yaml"),
        timeout=QUICK,
    ),
    profile_case(
        "profile-symlink-loop",
        None,
        ["symbolic links"],
        prepare=make_symlink("bad.yaml", "bad.yaml"),
    ),
    Case(
        "profile-unreadable",
        "yaml",
        ["profile", "validate", "bad.yaml"],
        ["bad.yaml", "not readable"],
        files={"bad.yaml": VALID_PROFILE},
        prepare=chmod("bad.yaml", 0o000),
        drop_caps=True,
    ),
    profile_case(
        "profile-utf8-bom-accepted",
        b"\xef\xbb\xbf" + VALID_PROFILE.encode(),
        [],
        kind="ok",
        check=expect_valid_profile,
    ),
    profile_case(
        "profile-crlf-accepted",
        VALID_PROFILE.replace("\n", "\r\n"),
        [],
        kind="ok",
        check=expect_valid_profile,
    ),
    # == task files (rlfd record --task, rlfd assist --task) =====================================
    # (the first six go through the same strict loader as profiles: listed as overlaps)
    task_case(
        "task-malformed",
        "task_id: two-gaps\nworkspace: {x1: [0.0, 0.4]\n",
        ["malformed YAML"],
        overlaps="profile-malformed",
    ),
    task_case(
        "task-list-document",
        "- task_id: two-gaps\n",
        ["task.yaml:1:", "mapping"],
        overlaps="profile-list-document",
    ),
    task_case(
        "task-duplicate-key",
        None,
        ["duplicate key 'start'"],
        prepare=lambda f: _task(f, extra="start: [0.06, 0.06]\n"),
        overlaps="profile-duplicate-key",
    ),
    task_case(
        "task-billion-laughs",
        BILLION_LAUGHS,
        ["task.yaml:1:"],
        any_of=["anchors", "aliases"],
        overlaps="profile-billion-laughs",
    ),
    task_case(
        "task-python-tag",
        "task_id: !!python/object/apply:os.system ['true']\n",
        ["task.yaml:1:", "tags"],
        overlaps="profile-python-tag",
    ),
    task_case(
        "task-utf16",
        None,
        ["task.yaml:1:", "UTF-8"],
        prepare=lambda f: (f / "task.yaml").write_bytes(TWO_GAPS.read_text().encode("utf-16")),
    ),
    task_case(
        "task-10-mb",
        None,
        ["too large"],
        prepare=write_big("task.yaml", b"task_id: t\n# ", b"x", 10 * MiB),
        overlaps="profile-huge",
    ),
    task_case(
        "task-duplicate-gap-names",
        None,
        ["gap name 'C' is used twice"],
        prepare=lambda f: _task(f, {"name: D": "name: C"}),
    ),
    task_case(
        "task-gap-outside-workspace",
        None,
        ["gaps.0", "outside the workspace"],
        prepare=lambda f: _task(f, {"centre: [0.13, 0.12]": "centre: [0.53, 0.12]"}),
    ),
    task_case(
        "task-start-outside-workspace",
        None,
        ["start:", "outside the workspace"],
        prepare=lambda f: _task(f, {"start: [0.05, 0.05]": "start: [-0.05, 0.05]"}),
    ),
    task_case(
        "task-goal-outside-workspace",
        None,
        ["goal:", "outside the workspace"],
        prepare=lambda f: _task(f, {"position: [0.30, 0.26]": "position: [0.30, 0.36]"}),
    ),
    task_case(
        "task-workspace-reversed",
        None,
        ["workspace.x1", "min must be smaller"],
        prepare=lambda f: _task(f, {"x1: [0.0, 0.40]": "x1: [0.40, 0.0]"}),
    ),
    task_case(
        "task-width-not-below-wall",
        None,
        ["gaps.0.width", "wall_length"],
        prepare=lambda f: _task(f, {"width: 0.040": "width: 0.30"}),
    ),
    task_case(
        "task-gap-unknown-key",
        None,
        ["gaps.1.colour: unknown field"],
        prepare=lambda f: _task(f, extra="    colour: red\n"),
    ),
    task_case(
        "task-no-gaps",
        None,
        ["gaps", "at least 1"],
        prepare=lambda f: _task(f, cut_gaps="gaps: []\n"),
    ),
    task_case(
        "task-eleven-gaps",
        None,
        ["gaps", "at most 10"],
        prepare=lambda f: _task(
            f,
            cut_gaps="gaps:\n"
            + "".join(
                f"  - {{name: G{i}, centre: [0.13, 0.12], width: 0.04, wall_angle_deg: 90.0, "
                "wall_length: 0.24}\n"
                for i in range(11)
            ),
        ),
    ),
    task_case(
        "task-nan-coordinate",
        None,
        ["decoy", "finite"],
        prepare=lambda f: _task(f, {"decoy: [0.36, 0.24]": "decoy: [.nan, 0.24]"}),
    ),
    task_case(
        "task-deep-nesting",
        "description: " + "{a: " * 3000 + "1" + "}" * 3000 + "\n",
        ["task.yaml:1:", "nested"],
    ),
    task_case(
        "task-wall-through-start",
        None,
        ["task.yaml", "start"],
        prepare=lambda f: _task(f, {"centre: [0.13, 0.12]": "centre: [0.05, 0.12]"}),
    ),
    task_case(
        "task-goal-equals-start",
        None,
        ["task.yaml", "goal"],
        prepare=lambda f: _task(f, {"position: [0.30, 0.26]": "position: [0.05, 0.05]"}),
    ),
    Case(
        "task-invalid-for-assist",
        "yaml",
        ["assist", "--unchecked", "s.h5", "--task", "task.yaml"],
        ["task.yaml", "gaps: required field is missing"],
        session=True,
        max_lines=6,
        files={"task.yaml": "task_id: x\n"},
    ),
    # == CSVs (rlfd record S --profile P --from-csv F) ===========================================
    csv_case(
        "csv-header-trailing-comma", csv_text("t,x1,x2,"), ["bad.csv:1:", "unknown column ''"]
    ),
    # Quoted names and numbers are read since round 8 (tests/test_csv.py); an unbalanced
    # quote is not.
    csv_case(
        "csv-unbalanced-quote-header", csv_text('"t,"x1","x2"'),
        ["bad.csv:1:", "quotes must open and close"],
    ),
    csv_case(
        "csv-unbalanced-quote-values",
        csv_text(rows=[",".join(f'"{v}' for v in r.split(",")) for r in GOOD_ROWS]),
        ["bad.csv:2:", "quotes must open and close"],
    ),
    # ';' and tab delimiters are read (issue 10); see the "-accepted" cases below
    csv_case(
        "csv-semicolon-header-tab-rows",
        csv_text("t;x1;x2", [r.replace(",", "\t") for r in GOOD_ROWS]),
        ["bad.csv:2:", "this row with tab"],
    ),
    csv_case("csv-cr-only-line-endings", csv_text(nl="\r"),
             ["bad.csv:1:", "carriage return alone"]),
    csv_case(
        "csv-utf16-bom", csv_text().encode("utf-16"), ["bad.csv:1:"], any_of=["UTF-8", "NUL bytes"]
    ),
    csv_case(
        "csv-nul-in-row",
        csv_text(rows=rows_with(4, GOOD_ROWS[4] + "\x00")),
        ["bad.csv:6:", "NUL bytes"],
    ),
    csv_case(
        "csv-all-nul-bytes",
        b"\x00" * 4096,
        ["bad.csv:1:"],
    ),
    csv_case(
        "csv-hex-float",
        csv_text(rows=rows_with(3, "0x1p-3,0.0,0.0")),
        ["bad.csv:5:", "column t", "'0x1p-3' is not a number"],
    ),
    csv_case(
        "csv-overflow-to-infinity",
        csv_text(rows=rows_with(3, "0.03,1e309,0.0")),
        ["bad.csv:5:", "column x1", "not finite"],
    ),
    csv_case(
        "csv-position-1e308",
        csv_text(rows=rows_with(3, "0.03,1e308,0.0")),
        ["bad.csv:5:", "column x1", "outside"],
    ),
    csv_case(
        "csv-time-decreases-at-end",
        csv_text(rows=[*GOOD_ROWS[:-1], "0.05,0.0,0.0"]),
        ["bad.csv:13:", "column t", "increase strictly"],
    ),
    csv_case(
        "csv-blank-lines-keep-line-numbers",
        csv_text(
            rows=[*GOOD_ROWS[:3], "", "  ", "", *GOOD_ROWS[3:8], "0.01,0.0,0.0", *GOOD_ROWS[9:]]
        ),
        ["bad.csv:13:", "column t", "increase strictly"],
    ),
    csv_case("csv-whitespace-rows-only", csv_text(rows=["   ", "\t", " "] * 4), ["only 0 samples"]),
    csv_case(
        "csv-row-of-commas",
        csv_text(rows=rows_with(3, ",,")),
        ["bad.csv:5:", "column t", "(empty)"],
    ),
    csv_case(
        "csv-100-kb-field",
        csv_text(rows=rows_with(3, "0.03," + "9" * 100_000 + "x,0")),
        ["bad.csv:5:", "line longer than"],
    ),
    csv_case(
        "csv-100-kb-column-name",
        csv_text("t,x1,x2," + "y" * 100_000),
        ["bad.csv:1:", "line longer than"],
    ),
    csv_case(
        "csv-time-in-milliseconds",
        csv_text(rows=[f"{10 * i},{0.01 * i!r},0.0" for i in range(12)]),
        ["column t", "milliseconds"],
    ),
    csv_case(
        "csv-lasts-20-minutes",
        csv_text(rows=[f"{0.4 * i!r},0.0,0.0" for i in range(3000)]),
        ["column t", "longer than 1000 s"],
    ),
    csv_case(
        "csv-force-out-of-range",
        csv_text("t,x1,x2,f1,f2", [r + ",5000.0,0.0" for r in GOOD_ROWS]),
        ["bad.csv:2:", "column f1", "outside"],
    ),
    csv_case(
        "csv-bom-in-a-row",
        csv_text(rows=rows_with(3, "\ufeff" + GOOD_ROWS[3])),
        ["bad.csv:5:", "column t", "not a number"],
    ),
    csv_case(
        "csv-gzip-compressed",
        None,
        ["bad.csv:1:"],
        any_of=["UTF-8", "NUL bytes"],
        prepare=lambda f: (f / "bad.csv").write_bytes(_gzip(csv_text().encode())),
    ),
    csv_case("csv-excel-sep-line", "sep=,\n" + csv_text(), ["bad.csv:1:", "sep="]),
    csv_case(
        "csv-no-header",
        csv_text(GOOD_ROWS[0], GOOD_ROWS[1:]),
        ["bad.csv:1:", "the first row must be a header"],
    ),
    csv_case(
        "csv-units-in-values",
        csv_text(rows=rows_with(3, "0.03,0.1m,0.0")),
        ["bad.csv:5:", "'0.1m' is not a number"],
    ),
    Case(
        "csv-session-file-given",
        "csv",
        ["record", "new.h5", "--profile", "profile.yaml", "--from-csv", "s.h5"],
        ["s.h5:1:", "UTF-8"],
        files={"profile.yaml": VALID_PROFILE},
        session=True,
    ),
    csv_case("csv-is-directory", None, ["not a regular file"], prepare=make_dir("bad.csv")),
    csv_case(
        "csv-is-fifo", None, ["not a regular file"], prepare=make_fifo("bad.csv"), timeout=QUICK
    ),
    csv_case(
        "csv-symlink-loop",
        None,
        ["symbolic links"],
        prepare=make_symlink("bad.csv", "bad.csv"),
    ),
    Case(
        "csv-unreadable",
        "csv",
        ["record", "new.h5", "--profile", "profile.yaml", "--from-csv", "bad.csv"],
        ["bad.csv", "not readable"],
        files={"profile.yaml": VALID_PROFILE, "bad.csv": csv_text()},
        prepare=chmod("bad.csv", 0o000),
        drop_caps=True,
    ),
    csv_case(
        "csv-sparse-300-mb",
        None,
        ["too large", "limit 268435456"],
        prepare=sparse("bad.csv", 300 * MiB),
        timeout=QUICK,
    ),
    csv_case(
        "csv-120-mb-header-of-commas",
        None,
        ["bad.csv:1:"],
        heavy=True,
        prepare=write_big("bad.csv", b"t,x1,x2", b",", 120 * MiB, b"\n0,0,0\n"),
    ),
    csv_case(
        "csv-300000-duplicate-columns",
        None,
        ["bad.csv:1:", "line longer than"],
        prepare=write_big("bad.csv", b"t,x1,x2", b",t", 600_000, b"\n0,0,0\n"),
        timeout=HANG,
        heavy=True,
    ),
    csv_case(
        "csv-crlf-accepted",
        csv_text(nl="\r\n"),
        [],
        kind="ok",
        check=expect_good_rows,
        creates=frozenset({"new.h5"}),
    ),
    csv_case(
        "csv-semicolons-accepted",
        csv_text("t;x1;x2", [r.replace(",", ";") for r in GOOD_ROWS]),
        [],
        kind="ok",
        check=expect_good_rows,
        creates=frozenset({"new.h5"}),
    ),
    csv_case(
        "csv-tabs-decimal-commas-accepted",
        csv_text("t\tx1\tx2", [r.replace(",", "\t").replace(".", ",") for r in GOOD_ROWS]),
        [],
        kind="ok",
        check=expect_good_rows,
        creates=frozenset({"new.h5"}),
    ),
    csv_case(
        "csv-utf8-bom-accepted",
        b"\xef\xbb\xbf" + csv_text().encode(),
        [],
        kind="ok",
        check=expect_good_rows,
        creates=frozenset({"new.h5"}),
    ),
    csv_case(
        "csv-scientific-and-signs-accepted",
        csv_text(rows=[f"{i}e-2,+{i}E-2,-{2 * i}e-3" for i in range(12)]),
        [],
        kind="ok",
        check=expect_good_rows,
        creates=frozenset({"new.h5"}),
    ),
    csv_case(
        "csv-reordered-upper-case-columns-accepted",
        csv_text(
            " X2 , T ,X1",
            [",".join([r.split(",")[2], r.split(",")[0], r.split(",")[1]]) for r in GOOD_ROWS],
        ),
        [],
        kind="ok",
        check=expect_good_rows,
        creates=frozenset({"new.h5"}),
    ),
    # == fit never commits what it cannot read back; time steps; export round trip ===============
    corpus_case("inputs", "csv-time-step-5e-324", ["record", "n.h5", "--profile",
                                                  str(PAPER_PROFILE), "--from-csv", "tiny.csv"],
                ["tiny.csv:3", "time steps must be at least"], files={"tiny.csv": TINY_STEP_CSV},
                session=False),
    corpus_case("inputs", "export-epoch-clock-round-trips", ["export", "e.h5", "--out", "csv"], [],
                kind="custom", files={"epoch.csv": EPOCH_CSV}, session=False, prepare=record_epoch,
                check=export_round_trips),
    # == odd but legal values: option values, non-UTF-8 names, warnings, a full disk =============
    *(option_case(*o) for o in OPTIONS),
]


def _gzip(data: bytes) -> bytes:
    return gzip.compress(data, mtime=0)



def _task(
    folder: Path,
    replace: dict[str, str] | None = None,
    *,
    extra: str = "",
    cut_gaps: str | None = None,
) -> None:
    """task.yaml: the two-gap sample task with text replaced (each exactly once), lines
    appended, or its gaps list swapped."""
    text = TWO_GAPS.read_text()
    for old, new in (replace or {}).items():
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    if cut_gaps is not None:
        text = text[: text.index("gaps:")] + cut_gaps
    (folder / "task.yaml").write_text(text + extra, encoding="utf-8")



@pytest.fixture(scope="module")
def outcomes(adversarial_base: Path, tmp_path_factory) -> Iterator[dict[str, Outcome]]:
    yield from corpus_outcomes(CASES, adversarial_base, tmp_path_factory.mktemp("inputs"))


@pytest.mark.parametrize("case", corpus_params(CASES))
def test_inputs(case: Case, outcomes: dict[str, Outcome]):
    check_case(case, outcomes[case.id])


def test_inputs_runs_are_bounded(outcomes: dict[str, Outcome]):
    check_durations(CASES, outcomes)


# -- the 10-million-row CSV ----------------------------------------------------------------------
BIG_ROWS = 10_000_000


@pytest.fixture(scope="session")
def ten_million_row_csv(tmp_path_factory) -> Path:
    """~230 MB, under the 256 MiB size limit: 1.1 million distinct rows (time increasing),
    then a repeated 100000-row block up to 10 million rows."""
    path = tmp_path_factory.mktemp("big_csv") / "big.csv"
    head = 1_100_000
    with path.open("wb") as handle:
        handle.write(b"t,x1,x2\n")
        handle.write("".join(f"{i * 1e-4:.4f},0.1000,0.2000\n" for i in range(head)).encode())
        block = "".join(f"{(head + i) * 1e-4:.4f},0.1000,0.2000\n" for i in range(100_000)).encode()
        for _ in range((BIG_ROWS - head) // 100_000):
            handle.write(block)
    return path


@pytest.mark.slow
def test_ten_million_rows_are_refused_streaming(ten_million_row_csv: Path, tmp_path: Path):
    folder = tmp_path / "case"
    folder.mkdir()
    (folder / "profile.yaml").write_text(VALID_PROFILE)
    big_before = tree_state(ten_million_row_csv.parent)
    before = tree_state(folder)
    result = run_limited(
        ["record", "new.h5", "--profile", "profile.yaml", "--from-csv", str(ten_million_row_csv)],
        folder,
        timeout=TIMEOUT,
    )
    case = Case("csv-10-million-rows", "csv", [], timeout=TIMEOUT)
    check_clean_exit(case, result)
    assert result.returncode == 2, result.stderr
    assert result.stdout == ""
    assert "big.csv:1000002:" in result.stderr
    assert "more than 1000000 samples" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert result.seconds < TIMEOUT
    assert result.max_rss_mb < 800, f"peak RSS {result.max_rss_mb:.0f} MB: not streaming"
    assert tree_state(folder) == before  # no session, nothing but the lock file
    assert tree_state(ten_million_row_csv.parent) == big_before
