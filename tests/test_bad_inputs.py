"""A corpus of bad inputs run through the CLI: profiles, CSVs and sessions.

Each case gets its own folder (built from a shared valid session and valid CSVs), runs one
``rlfd ...`` with that folder as working directory, and must:

* exit with the documented code (2 invalid input, 3 in use, 4 integrity, 5 I/O);
* print a short message on stderr naming the file (and the line/field where there is one),
  with no traceback and no "internal error";
* print nothing on stdout;
* leave every file in the folder as it was (bytes and mtime) and create no new file (a
  writer's ``.<session>.lock`` is the documented exception).

A module fixture runs every case once, in-process (conftest.run_cli, one after the other),
except the cases where this process holds the session's lock, which run as real processes;
each case is still its own test.
"""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import pytest

from conftest import (
    VALID_PROFILE,
    flip_byte,
    make_demos,
    run_cli,
    run_cli_process,
    snapshot,
    write_csv,
    write_profile,
)
from rlfd_cli.files.profile import load_profile
from rlfd_cli.files.session_store import SessionWriter
from rlfd_cli.model.pipeline import FitOptions
from rlfd_cli.workflow.fitting import fit_session
from rlfd_cli.workflow.importing import import_csv_trials

SAMPLE_TASK = Path(__file__).resolve().parents[1] / "sample_data" / "task_two_gaps.yaml"
GOOD_ROWS = [f"{i / 100!r},{0.01 * i!r},{-0.002 * i!r}" for i in range(12)]  # file lines 2..13


def csv_text(header: str = "t,x1,x2", rows: list[str] | None = None) -> str:
    return "\n".join([header, *(GOOD_ROWS if rows is None else rows)]) + "\n"


def row_replaced(index: int, row: str) -> str:
    rows = list(GOOD_ROWS)
    rows[index] = row
    return csv_text(rows=rows)


def profile_with(**fields: str | None) -> str:
    base = {"patient_id": "P-0001", "f_max": "10.0", "k_max": "1800.0", "tau": "0.15"}
    base.update(fields)
    return "".join(f"{k}: {v}\n" for k, v in base.items() if v is not None)


BILLION_LAUGHS = "\n".join(
    ['a0: &a0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    + [f"a{i}: &a{i} [{','.join([f'*a{i - 1}'] * 9)}]" for i in range(1, 10)]) + "\n"


@dataclass
class Case:
    """argv uses names relative to the case folder; "S" is the session copy s.h5."""

    id: str
    argv: list[str]
    fragments: list[str]
    code: int = 2
    files: dict[str, str | bytes] = field(default_factory=dict)
    session: bool = False  # copy the shared fitted session to s.h5
    prepare: Callable[[Path], None] | None = None
    hold_lock: bool = False
    max_lines: int = 1
    xfail: str | None = None


def profile_case(id: str, content: str | bytes, fragments: list[str], **kw) -> Case:
    return Case(id, ["profile", "validate", "bad.yaml"], ["bad.yaml", *fragments],
                files={"bad.yaml": content}, max_lines=2, **kw)


def csv_case(id: str, content: str | bytes, fragments: list[str], **kw) -> Case:
    """Import the bad CSV into a new session: refused, and no session is created."""
    return Case(id, ["record", "new.h5", "--profile", "profile.yaml", "--from-csv", "bad.csv"],
                ["bad.csv", *fragments], files={"bad.csv": content, "profile.yaml":
                                                VALID_PROFILE}, **kw)


def flip_dataset_byte(dataset: str) -> Callable[[Path], None]:
    def prepare(folder: Path) -> None:
        flip_byte(folder / "s.h5", dataset, at=11, mask=0x04)
    return prepare


def edit_audit(folder: Path) -> None:
    import json

    from rlfd_cli.files.sealing import text_digest
    with h5py.File(folder / "s.h5", "r+") as h5:
        log = h5["audit"]
        entry = json.loads(log[0].decode())
        entry["user"] = "someone-else"
        log[0] = json.dumps(entry, sort_keys=True)
        log.attrs["sha256"] = text_digest("\n".join(x.decode() for x in log[()]))


def set_root_attr(key: str, value) -> Callable[[Path], None]:
    def prepare(folder: Path) -> None:
        with h5py.File(folder / "s.h5", "r+") as h5:
            h5.attrs[key] = value
    return prepare


def truncate_session(folder: Path) -> None:
    path = folder / "s.h5"
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 3])


def other_hdf5(folder: Path) -> None:
    with h5py.File(folder / "other.h5", "w") as h5:
        h5.attrs["format"] = "matlab-7.3"
        h5.create_dataset("x", data=[1, 2, 3])


NUMERIC = [0.01 * i for i in range(12)]

CASES: list[Case] = [
    # -- profiles (rlfd profile validate) ---------------------------------------------------
    profile_case("profile-duplicate-key", VALID_PROFILE + "tau: 0.2\n",
                 ["bad.yaml:5:", "duplicate key 'tau'"]),
    profile_case("profile-anchor-alias", profile_with(notes="&n hello") + "x: *n\n",
                 ["bad.yaml:5:", "anchors"]),
    profile_case("profile-billion-laughs", BILLION_LAUGHS, ["bad.yaml:1:", "anchors"]),
    profile_case("profile-python-tag", "patient_id: !!python/object/apply:os.system ['true']\n",
                 ["bad.yaml:1:", "tags"]),
    profile_case("profile-non-utf8", VALID_PROFILE.encode() + b"notes: \xff\xfe\n",
                 ["bad.yaml:5:", "UTF-8"]),
    profile_case("profile-huge", VALID_PROFILE + "#" * 70_000 + "\n", ["too large"]),
    profile_case("profile-empty", "", ["bad.yaml:1:", "mapping"]),
    profile_case("profile-list-document", "- patient_id\n- P1\n", ["bad.yaml:1:", "mapping"]),
    profile_case("profile-string-number", profile_with(f_max='"10"'),
                 ["bad.yaml:2: f_max:", "valid number"]),
    profile_case("profile-boolean-number", profile_with(k_max="yes"),
                 ["bad.yaml:3: k_max:", "valid number"]),
    profile_case("profile-infinite", profile_with(k_max=".inf"), ["bad.yaml:3: k_max:",
                                                                  "finite"]),
    profile_case("profile-nan", profile_with(tau=".nan"), ["bad.yaml:4: tau:", "finite"]),
    profile_case("profile-f-max-too-large", profile_with(f_max="500.0"),
                 ["bad.yaml:2: f_max:", "100"]),
    profile_case("profile-tau-too-small", profile_with(tau="0.001"), ["bad.yaml:4: tau:"]),
    profile_case("profile-negative-k-max", profile_with(k_max="-1800.0"),
                 ["bad.yaml:3: k_max:", "greater than or equal to 1"]),
    profile_case("profile-unknown-key", VALID_PROFILE + "damping: 3\n",
                 ["bad.yaml:5: damping: unknown field"]),
    profile_case("profile-patient-name", profile_with(patient_id="Jane Doe"),
                 ["bad.yaml:1: patient_id:", "Jane Doe"]),
    profile_case("profile-missing-field", profile_with(k_max=None),
                 ["k_max: required field is missing"]),
    profile_case("profile-malformed", "patient_id: P1\nf_max: {10.0\n", ["malformed YAML"]),
    profile_case("profile-two-documents", VALID_PROFILE + "---\n" + VALID_PROFILE,
                 ["bad.yaml:5:", "malformed YAML"]),
    Case("profile-missing-file", ["profile", "validate", "absent.yaml"],
         ["absent.yaml", "not found"], max_lines=2),
    profile_case("profile-unhashable-key", "? [a, b]\n: 1\n", ["bad.yaml:1:"]),
    profile_case("profile-deep-nesting", "notes: " + "[" * 500 + "]" * 500 + "\n",
                 ["bad.yaml", "malformed YAML"]),
    Case("record-bad-profile", ["record", "new.h5", "--profile", "bad.yaml", "--from-csv",
                                "good.csv"], ["bad.yaml:2: f_max:"],
         files={"bad.yaml": profile_with(f_max="-1.0"), "good.csv": csv_text()}),
    Case("record-nul-in-notes", ["record", "new.h5", "--profile", "nul.yaml", "--from-csv",
                                 "good.csv"], ["nul.yaml:5: notes:", "control characters"],
         files={"nul.yaml": profile_with(notes='"a\\0b"'), "good.csv": csv_text()}),
    Case("fit-bad-profile", ["fit", "S", "--k", "2", "--profile", "bad.yaml"],
         ["bad.yaml:4: tau:"], files={"bad.yaml": profile_with(tau="9")}, session=True),
    # -- CSVs (rlfd record --from-csv) --------------------------------------------------------
    csv_case("csv-header-only", "t,x1,x2\n", ["only 0 samples"]),
    csv_case("csv-empty-file", "", ["empty file"]),
    csv_case("csv-missing-column", csv_text("t,x1"), ["bad.csv:1:", "missing column 'x2'"]),
    csv_case("csv-unknown-column", csv_text("t,x1,x2,z"), ["bad.csv:1:", "unknown column 'z'"]),
    csv_case("csv-duplicate-column", csv_text("t,x1,x2,t"), ["bad.csv:1:", "'t' appears twice"]),
    csv_case("csv-f1-without-f2", csv_text("t,x1,x2,f1"), ["bad.csv:1:", "f1 and f2"]),
    csv_case("csv-non-numeric", row_replaced(3, "0.03,0.03,oops"),
             ["bad.csv:5:", "column x2", "'oops' is not a number"]),
    csv_case("csv-empty-cell", row_replaced(5, "0.05,,0.0"), ["bad.csv:7:", "column x1",
                                                              "(empty)"]),
    csv_case("csv-nan", row_replaced(2, "0.02,NaN,0.0"), ["bad.csv:4:", "column x1",
                                                          "not finite"]),
    csv_case("csv-inf", row_replaced(9, "inf,0.0,0.0"), ["bad.csv:11:", "column t",
                                                         "not finite"]),
    csv_case("csv-time-not-increasing", row_replaced(8, "0.07,0.0,0.0"),
             ["bad.csv:10:", "column t", "increase strictly"]),
    csv_case("csv-too-few-samples", csv_text(rows=GOOD_ROWS[:4]), ["only 4 samples"]),
    csv_case("csv-wrong-field-count", row_replaced(6, "0.06,0.1,0.2,0.3"),
             ["bad.csv:8:", "4 values but the header has 3 columns"]),
    csv_case("csv-millimetres", csv_text(rows=[f"{i / 100!r},{12.0 * i!r},{35.0!r}"
                                               for i in range(12)]),
             ["bad.csv:13:", "column x1", "give --units with --task", "in mm x1 spans"]),
    csv_case("csv-non-utf8", csv_text().encode().replace(b"0.05,", b"0.05\xa0,"),
             ["bad.csv:7:", "UTF-8"]),
    Case("csv-missing-file", ["record", "new.h5", "--profile", "profile.yaml", "--from-csv",
                              "absent.csv"], ["absent.csv", "not found"],
         files={"profile.yaml": VALID_PROFILE}),
    Case("csv-one-bad-among-good", ["record", "S", "--from-csv", "new1.csv", "--from-csv",
                                    "bad.csv"], ["bad.csv:3:", "column t"],
         files={"new1.csv": csv_text(rows=[f"{i / 50!r},0.0,0.0" for i in range(12)]),
                "bad.csv": row_replaced(1, "x,0.0,0.0")}, session=True),
    Case("csv-same-file-twice", ["record", "new.h5", "--profile", "profile.yaml",
                                 "--from-csv", "a.csv", "--from-csv", "a.csv"],
         ["a.csv", "same content"], files={"a.csv": csv_text(), "profile.yaml": VALID_PROFILE}),
    Case("csv-already-recorded", ["record", "S", "--from-csv", "trial1.csv"],
         ["trial1.csv", "already recorded", "demo_001"], session=True),
    csv_case("csv-digit-grouping", row_replaced(4, "0.04,0_5,0.0"), ["not a number"]),
    csv_case("csv-numbers-first-row", "\n".join(GOOD_ROWS) + "\n",
             ["bad.csv:1:", "the first row must be a header"]),
    csv_case("csv-semicolon-header-comma-rows", csv_text("t;x1;x2"),
             ["bad.csv:2:", "header separates columns with ';', this row with ','"]),
    csv_case("csv-two-delimiters-in-header", csv_text("t;x1,x2"),
             ["bad.csv:1:", "both ',' and ';' appear"]),
    csv_case("csv-decimal-commas-in-comma-file",
             csv_text(rows=[r.replace(".", ",") for r in GOOD_ROWS]),
             ["bad.csv:2:", "decimal commas?"]),
    csv_case("csv-mixed-decimal-marks", csv_text("t;x1;x2", [
        r.replace(",", ";").replace(".", ",") if i < 3 else r.replace(",", ";")
        for i, r in enumerate(GOOD_ROWS)]), ["bad.csv:5: column t:", "decimal point"]),
    Case("csv-bad-columns-option", ["record", "new.h5", "--profile", "profile.yaml",
                                    "--from-csv", "good.csv", "--columns", "time=z"],
         ["--columns: 'time=z'"], files={"good.csv": csv_text(), "profile.yaml": VALID_PROFILE}),
    Case("csv-columns-not-in-header", ["record", "new.h5", "--profile", "profile.yaml",
                                       "--from-csv", "good.csv", "--columns", "time=t"],
         ["good.csv:1:", "no column 'time'"],
         files={"good.csv": csv_text(), "profile.yaml": VALID_PROFILE}),
    Case("csv-bad-units-option", ["record", "new.h5", "--profile", "profile.yaml",
                                  "--from-csv", "good.csv", "--units", "inches"],
         ["'--units': 'inches' is not one of m, cm, mm"],
         files={"good.csv": csv_text(), "profile.yaml": VALID_PROFILE}),
    Case("csv-strict-far-from-start", ["record", "new.h5", "--profile", "profile.yaml",
                                       "--from-csv", "good.csv", "--task", "task.yaml",
                                       "--strict"],
         ["good.csv: starts at", "71 mm from the start A", "refused (--strict)"],
         files={"good.csv": csv_text(), "profile.yaml": VALID_PROFILE,
                "task.yaml": SAMPLE_TASK.read_text("utf-8")}),
    # -- sessions --------------------------------------------------------------------------
    Case("session-not-hdf5", ["inspect", "notes.h5"], ["notes.h5", "not an HDF5 file"],
         files={"notes.h5": "this is a text file\n"}),
    Case("session-empty-file", ["inspect", "empty.h5"], ["empty.h5", "an empty file"],
         files={"empty.h5": b""}),
    Case("session-other-format", ["inspect", "other.h5"], ["other.h5", "format is 'matlab-7.3'"],
         prepare=other_hdf5),
    Case("session-newer-version", ["inspect", "S"], ["s.h5", "format_version 4", "newer"],
         session=True, prepare=set_root_attr("format_version", 4)),
    Case("session-no-format", ["inspect", "S"], ["s.h5", "'format' attribute"], session=True,
         prepare=lambda f: _del_root_attr(f, "format")),
    Case("session-missing", ["inspect", "none.h5"], ["none.h5", "not found"]),
    Case("session-is-directory", ["inspect", "dir.h5"], ["dir.h5", "not a regular file"],
         prepare=lambda f: (f / "dir.h5").mkdir()),
    Case("session-truncated", ["inspect", "S"], ["s.h5", "damaged HDF5"], code=4,
         session=True, prepare=truncate_session),
    Case("session-corrupt-trial-verify", ["inspect", "S", "--verify"],
         ["s.h5", "/demonstrations/demo_002/position"], code=4,
         session=True, prepare=flip_dataset_byte("demonstrations/demo_002/position"),
         max_lines=2),
    Case("session-corrupt-schedule-inspect", ["inspect", "S"],
         ["s.h5", "/model/schedule/sigma"], code=4, session=True,
         prepare=flip_dataset_byte("model/schedule/sigma")),
    Case("session-corrupt-trial-fit", ["fit", "S", "--k", "1"],
         ["s.h5", "/demonstrations/demo_001/t"], code=4, session=True,
         prepare=flip_dataset_byte("demonstrations/demo_001/t")),
    Case("session-edited-audit", ["inspect", "S", "--verify"], ["s.h5", "hash chain"],
         code=4, session=True, prepare=edit_audit, max_lines=3),  # seal and chain
    Case("session-in-use-record", ["record", "S", "--from-csv", "new.csv"],
         ["s.h5", "in use by another rlfd process"], code=3, session=True, hold_lock=True,
         files={"new.csv": csv_text(rows=[f"{i / 50!r},0.0,0.0" for i in range(12)])}),
    Case("session-in-use-fit", ["fit", "S", "--k", "1"], ["s.h5", "in use"], code=3,
         session=True, hold_lock=True),
    Case("record-into-text-file", ["record", "notes.h5", "--from-csv", "good.csv"],
         ["notes.h5", "not an rlfd session"],
         files={"notes.h5": "not a session\n", "good.csv": csv_text()}),
    Case("record-into-foreign-hdf5", ["record", "other.h5", "--profile", "profile.yaml",
                                      "--from-csv", "good.csv"], ["other.h5", "format is"],
         files={"profile.yaml": VALID_PROFILE, "good.csv": csv_text()}, prepare=other_hdf5),
    Case("record-new-session-without-profile", ["record", "new.h5", "--from-csv", "good.csv"],
         ["new.h5", "--profile"], files={"good.csv": csv_text()}),
    Case("record-other-patient", ["record", "S", "--profile", "other.yaml", "--from-csv",
                                  "new.csv"], ["other.yaml", "patient_id", "P-0002"],
         files={"other.yaml": profile_with(patient_id="P-0002"),
                "new.csv": csv_text(rows=[f"{i / 50!r},0.0,0.0" for i in range(12)])},
         session=True),
    Case("fit-other-patient", ["fit", "S", "--profile", "other.yaml"],
         ["other.yaml", "patient_id"], files={"other.yaml": profile_with(patient_id="P-0009")},
         session=True),
    Case("fit-missing-session", ["fit", "none.h5"], ["none.h5", "not found"]),
    Case("fit-one-trial", ["fit", "one.h5"], ["one.h5", "at least 2"],
         prepare=lambda f: _one_trial_session(f / "one.h5")),
    Case("fit-too-few-samples-for-k-range", ["fit", "short.h5"], ["short.h5"],
         prepare=lambda f: _short_session(f / "short.h5"), max_lines=2),  # + a warning
    Case("fit-bad-k-range", ["fit", "S", "--k-range", "9:3"], ["--k-range", "9:3"],
         session=True),
    Case("fit-k-zero", ["fit", "S", "--k", "0"], ["--k"], session=True),
    Case("record-unwritable-folder", ["record", "/sys/rlfd-test-session.h5", "--profile",
                                      "profile.yaml", "--from-csv", "good.csv"],
         ["/sys", "cannot write"], code=5,
         files={"profile.yaml": VALID_PROFILE, "good.csv": csv_text()}),
    Case("record-missing-folder", ["record", "no/such/dir/s.h5", "--profile", "profile.yaml",
                                   "--from-csv", "good.csv"], ["no/such/dir", "does not exist"],
         files={"profile.yaml": VALID_PROFILE, "good.csv": csv_text()}),
    Case("inspect-plot-into-a-file", ["inspect", "S", "--plot", "profile.yaml"],
         ["profile.yaml", "cannot create the folder", "in the way"], code=2, session=True,
         files={"profile.yaml": VALID_PROFILE}),
]


def _del_root_attr(folder: Path, key: str) -> None:
    with h5py.File(folder / "s.h5", "r+") as h5:
        del h5.attrs[key]


def _one_trial_session(path: Path) -> None:
    (path.parent / "p.yaml").write_text(VALID_PROFILE)
    (path.parent / "t.csv").write_text(csv_text())
    import_csv_trials(path, [path.parent / "t.csv"], load_profile(path.parent / "p.yaml"),
                      ["rlfd"])


def _short_session(path: Path) -> None:
    """Two 12-sample trials at 100 Hz: 3 fit samples each at the default 25 Hz."""
    (path.parent / "p.yaml").write_text(VALID_PROFILE)
    csvs = []
    for j in range(2):
        csv = path.parent / f"short{j}.csv"
        csv.write_text(csv_text(rows=[f"{i / 100!r},{0.01 * i + 0.001 * j!r},0.0"
                                      for i in range(12)]))
        csvs.append(csv)
    import_csv_trials(path, csvs, load_profile(path.parent / "p.yaml"), ["rlfd"])


@dataclass
class Outcome:
    proc: subprocess.CompletedProcess
    before: dict
    after: dict
    folder: Path


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory) -> dict[str, Outcome]:
    root = tmp_path_factory.mktemp("bad_inputs")
    base = root / "_base"
    base.mkdir()
    profile = load_profile(write_profile(base / "profile.yaml"))
    csvs = [write_csv(base / f"trial{i + 1}.csv", d)
            for i, d in enumerate(make_demos(3, duration=1.0, seed=6))]
    session = base / "s.h5"
    import_csv_trials(session, csvs, profile, ["rlfd", "record"])
    fit_session(session, None, FitOptions(k=2), ["rlfd", "fit"])

    prepared = {}
    for case in CASES:
        folder = root / case.id
        folder.mkdir()
        if case.session:
            shutil.copy2(session, folder / "s.h5")
            for csv in csvs:
                shutil.copy2(csv, folder / csv.name)
        for name, content in case.files.items():
            target = folder / name
            if isinstance(content, bytes):
                target.write_bytes(content)
            else:
                target.write_text(content, encoding="utf-8")
        if case.prepare:
            case.prepare(folder)
        argv = ["s.h5" if a == "S" else a for a in case.argv]
        prepared[case.id] = (folder, argv, snapshot(folder, ignore_locks=False))

    locks = []
    for case in CASES:
        if case.hold_lock:
            writer = SessionWriter(prepared[case.id][0] / "s.h5", ["test", "holder"])
            writer.__enter__()
            locks.append(writer)
            folder, argv, _ = prepared[case.id]
            prepared[case.id] = (folder, argv, snapshot(folder, ignore_locks=False))
    try:
        held = {case.id for case in CASES if case.hold_lock}
        procs = {cid: (run_cli_process if cid in held else run_cli)(*argv, cwd=folder)
                 for cid, (folder, argv, _) in prepared.items()}
    finally:
        for writer in locks:
            writer.__exit__(None, None, None)
    return {cid: Outcome(procs[cid], before, snapshot(folder, ignore_locks=False), folder)
            for cid, (folder, _, before) in prepared.items()}


def _is_lock(name: str) -> bool:
    return name.startswith(".") and name.endswith(".lock")


def _params():
    for case in CASES:
        marks = [pytest.mark.xfail(strict=True, reason=case.xfail)] if case.xfail else []
        yield pytest.param(case, id=case.id, marks=marks)


def test_corpus_is_large_enough():
    assert len(CASES) >= 40
    assert len({c.id for c in CASES}) == len(CASES)


@pytest.mark.parametrize("case", list(_params()))
def test_bad_input(case: Case, outcomes: dict[str, Outcome]):
    out = outcomes[case.id]
    proc = out.proc
    assert "Traceback" not in proc.stderr, proc.stderr
    assert "internal error" not in proc.stderr, proc.stderr
    assert proc.returncode == case.code, proc.stderr
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert 1 <= len(lines) <= case.max_lines, proc.stderr
    assert lines[-1].startswith("error: ") or lines[0].startswith("error: ")
    for fragment in case.fragments:
        assert fragment in proc.stderr, (fragment, proc.stderr)
    # Nothing changed: same files, same bytes, same mtimes; only lock files may appear.
    before = {k: v for k, v in out.before.items() if not _is_lock(Path(k).name)}
    after = {k: v for k, v in out.after.items() if not _is_lock(Path(k).name)}
    assert after == before
    new = set(out.after) - set(out.before)
    assert all(_is_lock(Path(n).name) for n in new), new

