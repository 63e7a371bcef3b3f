"""Adversarial suite, round 2 (issue 12): the classes the first round's suites missed.

Uses the machinery of ``test_adversarial.py`` (each case in its own folder, one CLI
process under RLIMIT_AS and a timeout, the whole folder compared before and after, short
one-line messages, no raw exception names). The classes:

1. an output is the same file as an input (by name, symlink or hard link): exit 2, nothing
   written;
2. a sealed session whose values disagree (schedule vs profile vs the 1 ms control period):
   exit 4 naming the item, in every command (verify included);
3. links, virtual/external datasets, implausible declared sizes, odd attribute contents:
   exit 4 without following or reading them;
4. fit never commits a model it cannot read back; sub-microsecond time steps are refused;
   export round-trips bit for bit;
5. assist refuses before starting what would not fit in memory; chunked simulation gives the
   same runs;
6. batch and process faults (a killed worker, a killed parent, stale temporary files, hard
   links): separate tests below;
7. odd but legal option values, non-UTF-8 file names, warnings on stderr, exit 5 only for
   real write failures.

Sessions are tampered with as a third-party writer following docs/session-format.md would:
checksums and attribute seals are recomputed, so only the value checks can catch them.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import h5py
import numpy as np
import pytest

import test_adversarial as adv
from hardening_helpers import alive, children
from rlfd_cli.files.hdf5_data import STRING
from rlfd_cli.files.sealing import array_digest, seal, text_digest
from rlfd_cli.files.verification import verify_session
from test_adversarial import NEW_CSV, Case, Outcome, _s, rewrite, set_attr

pytestmark = pytest.mark.slow

HANG = 8.0  # s: inputs that used to hang (FIFO sources) must be refused well within this


# -- preparing files ---------------------------------------------------------------------------
def reseal(path: Path) -> None:
    """Reseal every object, as a writer that follows the format would."""
    with h5py.File(path, "r+") as h5:
        reseal_open(h5)


def reseal_open(h5: h5py.File) -> None:
    seal(h5)
    h5.visititems(lambda _, item: seal(item))


def tamper(edit) -> callable:
    """Apply ``edit(h5)`` to s.h5, then reseal everything (in the same open file: reopening
    it at once can fail on HDF5's file lock while the edit's objects are still alive)."""

    def prepare(folder: Path) -> None:
        with h5py.File(_s(folder), "r+") as h5:
            edit(h5)
            reseal_open(h5)

    return prepare


def put_array(h5: h5py.File, name: str, array: np.ndarray) -> None:
    """Replace dataset ``name`` with ``array`` (valid checksum, same units)."""
    old = h5[name]
    units = old.attrs.get("units", "")
    parent, base = old.parent, name.rsplit("/", 1)[-1]
    del parent[base]
    new = parent.create_dataset(base, data=array)
    new.attrs["units"] = units
    new.attrs["sha256"] = array_digest(np.asarray(array))


def scale_dataset(name: str, factor: float):
    return tamper(lambda h5: put_array(h5, name, h5[name][()] * factor))


def copy_as(name: str):
    def prepare(folder: Path) -> None:
        shutil.copyfile(_s(folder), folder / name)

    return prepare


def rename_to(name: str):
    def prepare(folder: Path) -> None:
        os.replace(_s(folder), folder / name)

    return prepare


def link_in(folder_name: str, link_name: str, *, hard: bool):
    def prepare(folder: Path) -> None:
        (folder / folder_name).mkdir(exist_ok=True)
        target = folder / folder_name / link_name
        if hard:
            os.link(_s(folder), target)
        else:
            target.symlink_to(Path("..") / "s.h5")

    return prepare


def rewrite_profile_yaml(group: str, old: str, new: str, attr: tuple[str, float] | None):
    """Change the profile YAML stored at ``group`` (and optionally one attribute)."""

    def edit(h5: h5py.File) -> None:
        text = h5[f"{group}/yaml"][()].decode()
        assert old in text, (old, text)
        text = text.replace(old, new)
        del h5[f"{group}/yaml"]
        ds = h5[group].create_dataset("yaml", data=text, dtype=STRING)
        ds.attrs["sha256"] = text_digest(text)
        if attr:
            h5[group].attrs[attr[0]] = attr[1]

    return tamper(edit)


def schedule_grid(step: float, *, dt_attr: float | None = None):
    def edit(h5: h5py.File) -> None:
        t = h5["model/schedule/t"][()]
        put_array(h5, "model/schedule/t", np.arange(t.shape[0]) * step)
        if dt_attr is not None:
            h5["model/schedule"].attrs["dt"] = dt_attr

    return tamper(edit)


def edit_audit(transform):
    """Rewrite the audit log with ``transform(entries)``, rechained and resealed."""

    def edit(h5: h5py.File) -> None:
        entries = [json.loads(x) for x in h5["audit"][()]]
        entries = transform(entries)
        lines, previous = [], ""
        for seq, entry in enumerate(entries):
            entry["seq"], entry["prev_sha256"] = seq, previous
            line = json.dumps(entry, sort_keys=True)
            previous = text_digest(line)
            lines.append(line)
        del h5["audit"]
        log = h5.create_dataset("audit", data=np.array(lines, dtype=object), dtype=STRING,
                                maxshape=(None,), chunks=(64,))
        log.attrs["sha256"] = text_digest("\n".join(lines))
        h5.attrs["audit_entries"] = len(lines)
        h5.attrs["audit_head_sha256"] = previous

    return tamper(edit)


def drop_field(entries: list[dict]) -> list[dict]:
    del entries[0]["user"]
    return entries


def add_external_link(target: str, *, fifo: bool = False):
    def prepare(folder: Path) -> None:
        if fifo:
            os.mkfifo(folder / target)
        else:
            shutil.copyfile(_s(folder), folder / target)
        with h5py.File(_s(folder), "r+") as h5:
            h5["demonstrations/demo_001/extra"] = h5py.ExternalLink(target, "/profile/yaml")
            reseal_open(h5)

    return prepare


def add_soft_link(h5: h5py.File) -> None:
    h5["demonstrations/demo_001/alias"] = h5py.SoftLink("/demonstrations/demo_001/t")


def add_virtual(source: str, *, fifo: bool):
    def prepare(folder: Path) -> None:
        if fifo:
            os.mkfifo(folder / source)
        else:
            with h5py.File(folder / source, "w") as other:
                other.create_dataset("data", data=np.zeros(10))
        with h5py.File(_s(folder), "r+") as h5:
            layout = h5py.VirtualLayout(shape=(10,), dtype="f8")
            layout[:] = h5py.VirtualSource(source, "data", shape=(10,))
            ds = h5["demonstrations/demo_001"].create_virtual_dataset("virtual", layout)
            ds.attrs["units"] = "s"
            ds.attrs["sha256"] = array_digest(np.zeros(10))
            reseal_open(h5)

    return prepare


def add_external_storage(folder: Path) -> None:
    (folder / "raw.bin").write_bytes(np.zeros(10).tobytes())
    with h5py.File(_s(folder), "r+") as h5:
        ds = h5["demonstrations/demo_001"].create_dataset(
            "raw", shape=(10,), dtype="<f8", external=[("raw.bin", 0, 80)])
        ds.attrs["units"] = "s"
        ds.attrs["sha256"] = array_digest(np.zeros(10))
        reseal_open(h5)


def add_unallocated(shape: tuple[int, ...], **kw):
    def edit(h5: h5py.File) -> None:
        ds = h5["demonstrations/demo_001"].create_dataset("declared", shape=shape,
                                                           dtype="f8", **kw)
        ds.attrs["units"] = "m"
        ds.attrs["sha256"] = "0" * 64

    return tamper(edit)


# -- the cases ---------------------------------------------------------------------------------
CMDS = {
    "inspect": ["inspect", "s.h5"],
    "verify": ["inspect", "s.h5", "--verify"],
    "assist": ["assist", "--unchecked", "s.h5", "--trials", "1"],
    "report": ["report", "s.h5", "--out", "out"],
    "fit": ["fit", "s.h5", "--k", "2"],
    "record": ["record", "s.h5", "--from-csv", "new.csv"],
}


def matrix(cls: str, id: str, commands: str, fragments: list[str], prepare, *,
           code: int = 4, timeout: float = adv.TIMEOUT, **kw) -> list[Case]:
    """One case per command; ``report`` lists the session as failed (exit 6)."""
    out = []
    lines = kw.pop("max_lines", None)
    for command in commands.split():
        out.append(Case(f"r2-{cls}-{id}-{command}", cls, list(CMDS[command]),
                        ["s.h5", *fragments], 6 if command == "report" else code,
                        files={"new.csv": NEW_CSV}, session=True, prepare=prepare,
                        timeout=timeout,
                        max_lines=lines or (4 if command == "verify" else 1), **kw))
    return out


def case(cls: str, id: str, argv: list[str], fragments: list[str], *, code: int = 2,
         **kw) -> Case:
    kw.setdefault("session", True)
    return Case(f"r2-{cls}-{id}", cls, argv, fragments, code, **kw)


SAME = "is the same file as the input"
EVERY = "inspect verify assist report"

CLASS1 = [  # outputs vs inputs: exit 2, nothing in the folder changes
    case("1-outputs", "report-json-named-session", ["report", "p.json", "--out", "."],
         ["p.json", SAME], prepare=rename_to("p.json")),
    case("1-outputs", "report-pdf-named-session", ["report", "p.pdf", "--out", "."],
         ["p.pdf", SAME], prepare=rename_to("p.pdf")),
    case("1-outputs", "report-json-only", ["report", "p.json", "--out", ".", "--json-only"],
         ["p.json", SAME], prepare=rename_to("p.json")),
    case("1-outputs", "report-cohort-csv-is-a-session",
         ["report", "cohort.csv", "s.h5", "--out", "."], ["cohort.csv", SAME],
         prepare=copy_as("cohort.csv")),
    case("1-outputs", "report-second-session-is-first-json",
         ["report", "s.h5", "s.json", "--out", "."], ["s.json", SAME],
         prepare=copy_as("s.json")),
    case("1-outputs", "report-output-symlink-to-session", ["report", "s.h5", "--out", "out"],
         ["out/s.pdf", SAME], prepare=link_in("out", "s.pdf", hard=False)),
    case("1-outputs", "report-output-hard-link-to-session",
         ["report", "s.h5", "--out", "out"], ["out/s.json", SAME],
         prepare=link_in("out", "s.json", hard=True)),
    case("1-outputs", "inspect-plot-figure-named-session",
         ["inspect", "fig8a_gmr_band.png", "--plot", "."], ["fig8a_gmr_band.png", SAME],
         prepare=rename_to("fig8a_gmr_band.png")),
    case("1-outputs", "inspect-plot-symlink-to-session", ["inspect", "s.h5", "--plot", "figs"],
         ["figs/fig7c_demonstrations_gmm.png", SAME],
         prepare=link_in("figs", "fig7c_demonstrations_gmm.png", hard=False)),
]

CLASS2 = [  # a sealed session cannot loosen the limits
    *matrix("2-limits", "schedule-grid-10ms", EVERY, ["/model/schedule/dt", "0.001"],
            schedule_grid(0.01, dt_attr=0.01)),
    *matrix("2-limits", "schedule-grid-10ms-dt-kept", EVERY, ["/model/schedule/t"],
            schedule_grid(0.01)),
    *matrix("2-limits", "schedule-k-max-1e9", EVERY, ["/model/schedule/k_max", "1800"],
            tamper(lambda h5: h5["model/schedule"].attrs.__setitem__("k_max", 1e9))),
    *matrix("2-limits", "schedule-f-max-1e6", EVERY, ["/model/schedule/f_max"],
            tamper(lambda h5: h5["model/schedule"].attrs.__setitem__("f_max", 1e6))),
    *matrix("2-limits", "schedule-tau", "assist verify", ["/model/schedule/tau"],
            tamper(lambda h5: h5["model/schedule"].attrs.__setitem__("tau", 0.01))),
    *matrix("2-limits", "k-n-above-k-max", EVERY, ["/model/schedule/k_n", "k_max"],
            scale_dataset("model/schedule/k_n", 50.0)),
    *matrix("2-limits", "k-t-not-from-sigma", "assist verify",
            ["/model/schedule/k_t", "sigma"], scale_dataset("model/schedule/k_t", 0.5)),
    *matrix("2-limits", "damping-not-tau-k", "assist verify", ["/model/schedule/c_t"],
            scale_dataset("model/schedule/c_t", 3.0)),
    *matrix("2-limits", "model-profile-k-max-out-of-bounds", "assist verify",
            ["k_max"], rewrite_profile_yaml("model/profile", "k_max: 1800.0",
                                            "k_max: 20000.0", ("k_max", 20000.0))),
    *matrix("2-limits", "profile-attr-disagrees-with-yaml", "assist verify report",
            ["f_max", "/profile"],
            tamper(lambda h5: h5["profile"].attrs.__setitem__("f_max", 50.0))),
    *matrix("2-limits", "model-profile-other-patient", "verify", ["patient"],
            rewrite_profile_yaml("model/profile", "patient_id: P-0001",
                                 "patient_id: P-0002", ("patient_id", "P-0002"))),
]

CLASS3 = [  # not self-contained, lying about size, odd attribute contents
    *matrix("3-files", "external-link-to-fifo", EVERY, ["external link"],
            add_external_link("pipe", fifo=True), timeout=HANG),
    *matrix("3-files", "external-link-to-sibling", "verify assist",
            ["external link"], add_external_link("sibling.h5")),
    *matrix("3-files", "soft-link", "verify assist", ["soft link"], tamper(add_soft_link)),
    *matrix("3-files", "virtual-dataset-fifo-source", EVERY, ["virtual dataset"],
            add_virtual("pipe", fifo=True), timeout=HANG),
    *matrix("3-files", "virtual-dataset-sibling-source", "verify", ["virtual dataset"],
            add_virtual("other.h5", fifo=False)),
    *matrix("3-files", "external-raw-storage", "verify inspect", ["external file"],
            add_external_storage),
    *matrix("3-files", "unallocated-3e8-values", "inspect verify", ["300000000"],
            add_unallocated((300_000_000,)), timeout=HANG),
    *matrix("3-files", "unallocated-chunked", "inspect verify", ["never written"],
            add_unallocated((2_000_000, 2), chunks=(4096, 2), compression="gzip"),
            timeout=HANG),
    *matrix("3-files", "trials-json-wrong-type", EVERY, ["'trials'", "/model/gmm"],
            tamper(lambda h5: h5["model/gmm"].attrs.__setitem__("trials_json", '{"a": 1}'))),
    *matrix("3-files", "bic-table-other-length", EVERY, ["BIC table"],
            tamper(lambda h5: h5["model/gmm"].attrs.__setitem__("bic", [1.0, 2.0, 3.0]))),
    *matrix("3-files", "audit-entry-missing-field", EVERY, ["audit entry 0", "'user'"],
            edit_audit(drop_field)),
    *matrix("3-files", "constant-time-grid", EVERY, ["/model/schedule/t"],
            schedule_grid(0.0)),
    *matrix("3-files", "reversed-time-grid", EVERY, ["/model/schedule/t"],
            schedule_grid(-0.001)),
    *matrix("3-files", "profile-f-max-1e308", EVERY, ["f_max"],
            rewrite_profile_yaml("profile", "f_max: 10.0", "f_max: 1.0e308",
                                 ("f_max", 1e308))),
    *matrix("3-files", "huge-run-index", EVERY, ["run_index", "/assistance/run_001"],
            set_attr("assistance/run_001", "run_index", 2**62)),
    *matrix("3-files", "safety-events-not-a-list", EVERY, ["safety_events"],
            set_attr("assistance/run_001", "safety_events_json", '{"kind": 1}')),
    *matrix("3-files", "collisions-is-text", EVERY, ["collisions"],
            set_attr("assistance/run_001", "collisions", "three")),
    *matrix("3-files", "unknown-stop-reason", EVERY, ["stop_reason"],
            set_attr("assistance/run_001", "stop_reason", "rm -rf")),
    *matrix("3-files", "n-samples-disagrees", EVERY, ["n_samples"],
            set_attr("demonstrations/demo_001", "n_samples", 7)),
    *matrix("3-files", "run-time-reversed", "verify assist report", ["/assistance/run_001/t"],
            rewrite("assistance/run_001/t", lambda t: t[::-1].copy())),
    *matrix("3-files", "audit-count-not-a-number", "verify assist", ["audit_entries"],
            tamper(lambda h5: h5.attrs.__setitem__("audit_entries", "five"))),
]


def huge_positions(h5: h5py.File) -> None:
    for name in h5["demonstrations"]:
        put_array(h5, f"demonstrations/{name}/position",
                  h5[f"demonstrations/{name}/position"][()] * 1e300)


TINY_STEP_CSV = "t,x1,x2\n" + "".join(
    f"{i * 5e-324!r},{0.01 * i!r},{0.002 * i!r}\n" for i in range(20))
EPOCH_CSV = "t,x1,x2\n" + "".join(
    f"{1765800000.0 + i * 0.001!r},{0.0001 * i!r},{0.00002 * i!r}\n" for i in range(50))


def no_source_paths(folder: Path, out: Outcome) -> None:
    """Warnings and errors on stderr: one clean line each, no source file paths."""
    lines = out.result.stderr.strip().splitlines()
    assert lines and all(ln.startswith(("warning: ", "error: ")) for ln in lines), lines
    assert not re.search(r"\.py:\d+", out.result.stderr), out.result.stderr


def export_round_trips(folder: Path, out: Outcome) -> None:
    """Exported epoch-clock times import back bit for bit (into a new session)."""
    assert out.result.returncode == 0, out.result.stderr
    again = adv.run_forked(["record", "again.h5", "--profile", str(adv.PAPER_PROFILE),
                            "--from-csv", "csv/demo_001.csv"], folder)
    assert again.returncode == 0, again.stderr
    with h5py.File(folder / "e.h5", "r") as a, h5py.File(folder / "again.h5", "r") as b:
        for key in ("t", "position"):
            np.testing.assert_array_equal(a[f"demonstrations/demo_001/{key}"][()],
                                          b[f"demonstrations/demo_001/{key}"][()])
    t = np.loadtxt(folder / "csv" / "demo_001.csv", delimiter=",", skiprows=1)[:, 0]
    assert (np.diff(t) > 0).all()


def record_epoch(folder: Path) -> None:
    done = adv.run_forked(["record", "e.h5", "--profile", str(adv.PAPER_PROFILE),
                           "--from-csv", "epoch.csv"], folder)
    assert done.returncode == 0, done.stderr


def audit_escapes_name(folder: Path, out: Outcome) -> None:
    assert out.result.returncode == 0, out.result.stderr
    with h5py.File(folder / "u.h5", "r") as h5:
        entry = json.loads(h5["audit"][0])
        source = h5["demonstrations/demo_001"].attrs["source"]
    assert any("\\xff" in a for a in entry["argv"]), entry["argv"]
    assert "\\xff" in (source.decode() if isinstance(source, bytes) else source)


def bad_name_csv(folder: Path) -> None:
    (folder / os.fsdecode(b"tr\xff\xfe.csv")).write_text(NEW_CSV)


def assisted_bad_name(folder: Path, out: Outcome) -> None:
    assert out.result.returncode in (0, 9), out.result.stderr  # 9: the run touched a wall
    with h5py.File(folder / os.fsdecode(b"s\xff.h5"), "r") as h5:
        entry = json.loads(h5["audit"][-1])
    assert entry["action"] == "assist" and "\\xff" in entry["argv"][2]


CLASS4 = [
    *matrix("4-fit", "positions-times-1e300", "fit", ["/demonstrations/", "beyond 5 m"],
            tamper(huge_positions), code=2, max_lines=1),  # refused before EM runs
    case("4-fit", "csv-time-step-5e-324", ["record", "n.h5", "--profile",
                                           str(adv.PAPER_PROFILE), "--from-csv", "tiny.csv"],
         ["tiny.csv:3", "time steps must be at least"], files={"tiny.csv": TINY_STEP_CSV},
         session=False),
    case("4-fit", "export-epoch-clock-round-trips", ["export", "e.h5", "--out", "csv"], [],
         kind="custom", files={"epoch.csv": EPOCH_CSV}, session=False, prepare=record_epoch,
         check=export_round_trips),
]

CLASS5 = [
    case("5-memory", "assist-1000-runs-over-budget",
         ["assist", "--unchecked", "s.h5", "--trials", "1000"],
         ["s.h5", "would need about", "--trials"], env={"RLFD_MEMORY_BUDGET_MB": "400"}),
    case("5-memory", "assist-1000-runs-under-rlimit-as",
         ["assist", "--unchecked", "s.h5", "--trials", "1000"],
         ["s.h5", "would need about"]),
]

OPTIONS = [("assist", "--seed", "18446744073709551617"), ("assist", "--seed", "-1"),
           ("record", "--seed", "18446744073709551617"), ("fit", "--seed", "4294967296"),
           ("fit", "--seed", "-5"), ("assist", "--force-trip", "inf"),
           ("assist", "--force-trip", "nan"), ("assist", "--stiffness-rise-limit", "inf"),
           ("assist", "--max-speed", "nan")]


def option_case(command: str, option: str, value: str) -> Case:
    argv = {"assist": ["assist", "--unchecked", "s.h5", "--trials", "1"], "fit": ["fit", "s.h5"],
            "record": ["record", "s.h5", "--task", str(adv.TWO_GAPS), "--trials", "1"]}
    slug = f"{command}{option}-{value}".replace("--", "-").replace(".", "")
    return case("7-values", slug, [*argv[command], option, value], [option])


CLASS7 = [
    *(option_case(*o) for o in OPTIONS),
    case("7-values", "csv-name-not-utf8", ["record", "u.h5", "--profile",
                                           str(adv.PAPER_PROFILE), "--from-csv",
                                           os.fsdecode(b"tr\xff\xfe.csv")], [],
         kind="custom", session=False, prepare=bad_name_csv, check=audit_escapes_name),
    case("7-values", "session-name-not-utf8",
         ["assist", os.fsdecode(b"s\xff.h5"), "--unchecked", "--trials", "1"], [], kind="custom",
         prepare=rename_to(os.fsdecode(b"s\xff.h5")), check=assisted_bad_name),
    case("7-values", "fit-warnings-are-one-line", ["fit", "s.h5", "--k", "2"], [],
         kind="custom", prepare=tamper(huge_positions), check=no_source_paths),
    case("7-values", "report-disk-full-fresh-matplotlib-cache",
         ["report", "s.h5", "--out", "out"], ["out/s.pdf", "cannot write"], code=5,
         fsize=lambda folder: 100_000, env={"MPLCONFIGDIR": "{folder}/mplcache"},
         prepare=lambda folder: (folder / "mplcache").mkdir()),
]

CASES = CLASS1 + CLASS2 + CLASS3 + CLASS4 + CLASS5 + CLASS7


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory):
    root = tmp_path_factory.mktemp("adversarial2")
    base = adv.make_base_session(root / "_base")
    # one after the other: each run is a child forked from this process (adv.run_forked)
    yield {c.id: adv.run_case(c, root, base) for c in CASES}


@pytest.mark.parametrize("case", [pytest.param(c, id=c.id) for c in CASES])
def test_adversarial_round2(case: Case, outcomes: dict[str, Outcome]):
    out = outcomes[case.id]
    adv.check_clean_exit(case, out.result)
    if case.kind == "fail":
        if case.id.startswith("r2-7-values-report-disk-full"):
            # the report's own folder is created (empty) before the write fails
            out.after = {k: v for k, v in out.after.items() if not k.startswith("mplcache")}
            out.before = {k: v for k, v in out.before.items() if not k.startswith("mplcache")}
        adv.check_refusal(case, out)
    else:
        case.check(out.folder, out)


def test_round2_corpus_is_counted():
    """Ids are unique and new; the count per class is printed (``pytest -s``)."""
    ids = [c.id for c in CASES]
    assert len(set(ids)) == len(ids)
    assert not set(ids) & {c.id for c in adv.CASES}
    counts = Counter(c.category for c in CASES)
    print("\nround-2 CLI cases per class:", dict(sorted(counts.items())),
          f"total {len(CASES)}")
    assert len(CASES) >= 100


# -- class 2/3, in process: one validity for readers, verify and writers ---------------------
def test_verify_reports_every_schedule_disagreement(tmp_path):
    """Several disagreements in one schedule are all named, in one verify run."""
    from rlfd_cli.files.session import read_session

    folder = tmp_path / "c"
    base = adv.make_base_session(folder)
    schedule_grid(0.01, dt_attr=0.01)(folder)
    with h5py.File(base, "r+") as h5:
        h5["model/schedule"].attrs["k_max"] = 1e9
    reseal(base)
    with read_session(base, structure=False) as reader:
        problems = verify_session(reader)
    text = " ".join(problems)
    for item in ("/model/schedule/dt", "/model/schedule/t", "/model/schedule/k_max"):
        assert item in text, problems


# -- class 5, in process: chunking gives the same runs ----------------------------------------
def test_chunked_assist_equals_side_by_side(tmp_path, monkeypatch):
    from rlfd_cli.workflow import assisting
    from rlfd_cli.workflow.assisting import AssistOptions, assist_session

    base = adv.make_base_session(tmp_path / "b")
    one, many = tmp_path / "one.h5", tmp_path / "many.h5"
    shutil.copyfile(base, one)
    shutil.copyfile(base, many)
    assist_session(many, AssistOptions(trials=4, seed=5, unchecked=True), ["test"])
    n_ticks = 12000
    monkeypatch.setattr(assisting, "CHUNK_BYTES", 2 * n_ticks * assisting.WORKING_BYTES_PER_TICK)
    assert assisting.runs_per_chunk(n_ticks, 4, True) == 2
    assert assisting.runs_per_chunk(n_ticks, 3, True) == 2  # balanced: 2 + 1
    # two chunks of 2
    assist_session(one, AssistOptions(trials=4, seed=5, unchecked=True), ["test"])
    with h5py.File(one, "r") as a, h5py.File(many, "r") as b:
        names = sorted(a["assistance"])
        assert names == sorted(b["assistance"]) and len(names) == 5
        for name in names[1:]:  # numpy's vector loops round the last bit by batch size
            for key in a[f"assistance/{name}"]:
                np.testing.assert_allclose(a[f"assistance/{name}/{key}"][()],
                                           b[f"assistance/{name}/{key}"][()],
                                           rtol=1e-12, atol=1e-12)
            for key in ("success", "collisions", "stop_reason", "run_index", "goal_reached"):
                assert a[f"assistance/{name}"].attrs[key] == b[f"assistance/{name}"].attrs[key]


def test_memory_estimate_refuses_before_anything_runs(tmp_path, monkeypatch):
    from rlfd_cli.errors import InputError
    from rlfd_cli.workflow import assisting

    path = tmp_path / "s.h5"
    path.write_bytes(b"x" * 1000)
    # 1001 s runs, 2 GiB: 200 MiB + n x 1.001e6 x 96 B stored + one run's
    # 1.001e6 x 480 B working set fits for n = 15 (2.132e9 B), not for 16 (2.228e9 B)
    monkeypatch.setattr(assisting, "budget_bytes", lambda: 2 * 2**30)
    assisting.check_memory(path, 1_001_000, 15, 1)
    with pytest.raises(InputError, match="--trials 15 or fewer"):
        assisting.check_memory(path, 1_001_000, 16, 1)
    monkeypatch.setattr(assisting, "budget_bytes", lambda: 300 * 2**20)
    with pytest.raises(InputError, match="too long for this machine"):
        assisting.check_memory(path, 1_001_000, 50, 1)
    assisting.check_memory(path, 12_000, 10, 10)  # a normal request passes
    # the session's size does not count: a commit never holds the session in memory
    monkeypatch.setattr(assisting, "budget_bytes", lambda: 2 * 2**30)
    with path.open("r+b") as handle:
        handle.truncate(3 * 2**30)  # sparse: 3 GiB, more than the whole budget
    assisting.check_memory(path, 1_001_000, 15, 1)


# -- class 6: batch and process faults --------------------------------------------------------
def _batch(folder: Path, n: int) -> Path:
    base = adv.make_base_session(folder / "_base")
    batch = folder / "batch"
    batch.mkdir()
    for i in range(n):
        shutil.copyfile(base, batch / f"s{i}.h5")
    return batch


def _start_report(folder: Path, *args: str) -> subprocess.Popen:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    env.pop("RLFD_DEBUG", None)
    return subprocess.Popen([sys.executable, "-m", "rlfd_cli", "report", *args], cwd=folder,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _worker_temp(out: Path, parent: int, timeout: float = 120) -> tuple[str, int]:
    """(stem, pid) of a worker's temporary PDF, as soon as one appears."""
    pattern = re.compile(r"\.(.+)\.pdf\.(\d+)\.tmp")
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if out.is_dir():
            for name in os.listdir(out):
                match = pattern.fullmatch(name)
                if match and int(match[2]) != parent:
                    return match[1], int(match[2])
        time.sleep(0.002)
    raise AssertionError("no worker started a report")


def test_killed_worker_fails_only_its_session(tmp_path):
    batch = _batch(tmp_path, 4)
    proc = _start_report(tmp_path, "batch", "--out", "out", "--workers", "2")
    stem, pid = _worker_temp(tmp_path / "out", proc.pid)
    os.kill(pid, signal.SIGKILL)  # as the OOM killer would
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 6, stderr
    failed = [ln for ln in stdout.splitlines() if ln.startswith("FAILED")]
    assert len(failed) == 1 and f"{stem}.h5" in failed[0], stdout
    assert "worker process" in failed[0] and "SIGKILL" in failed[0]
    assert not adv.RAW_EXCEPTION.search(stdout + stderr)
    made = set(os.listdir(tmp_path / "out"))
    others = {p.stem for p in batch.glob("*.h5")} - {stem}
    assert {f"{s}.pdf" for s in others} | {f"{s}.json" for s in others} <= made
    assert not [n for n in made if n.endswith(".tmp")], made  # the dead worker's copy too
    assert f"{stem}.pdf" not in made


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_workers_exit_with_their_parent(tmp_path, sig):
    _batch(tmp_path, 4)
    proc = _start_report(tmp_path, "batch", "--out", "out", "--workers", "2")
    _worker_temp(tmp_path / "out", proc.pid)
    workers = children(proc.pid)
    assert len(workers) >= 2, workers
    proc.send_signal(sig)
    proc.communicate(timeout=60)  # returns once nobody holds its pipes any more
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(alive(w) for w in workers):
        time.sleep(0.05)
    assert not [w for w in workers if alive(w)], "workers outlived their parent"


def test_stale_temporary_report_is_removed(tmp_path):
    base = adv.make_base_session(tmp_path / "b")
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    out = tmp_path / "out"
    out.mkdir()
    stale = out / f".s.pdf.{int(dead.stdout)}.tmp"
    stale.write_bytes(b"%PDF-1.4 half a report")
    other = out / ".s.pdf.1.tmp"  # pid 1 is alive: somebody else's copy is kept
    other.write_bytes(b"x")
    done = adv.run_forked(["report", str(base), "--out", "out"], tmp_path)
    assert done.returncode == 0, done.stderr
    assert not stale.exists() and other.exists()
    assert (out / "s.pdf").stat().st_size > 1000
    stale.write_bytes(b"%PDF-1.4 half a report")  # a --json-only run removes it too
    done = adv.run_forked(["report", str(base), "--out", "out", "--json-only"], tmp_path)
    assert done.returncode == 0, done.stderr
    assert not stale.exists()


@pytest.mark.parametrize("command", ["assist", "record", "fit"])
def test_hard_linked_session_is_refused_for_writing(tmp_path, command):
    base = adv.make_base_session(tmp_path / "b")
    twin = tmp_path / "b" / "twin.h5"
    os.link(base, twin)
    (tmp_path / "b" / "new.csv").write_text(NEW_CSV)
    before = adv.tree_state(tmp_path / "b")
    argv = {"assist": ["assist", "--unchecked", "twin.h5", "--trials", "1"],
            "record": ["record", "twin.h5", "--from-csv", "new.csv"],
            "fit": ["fit", "twin.h5", "--k", "2"]}[command]
    done = adv.run_forked(argv, tmp_path / "b")
    assert done.returncode == 2, done.stderr
    assert "hard links" in done.stderr and len(done.stderr.strip().splitlines()) == 1
    assert adv.tree_state(tmp_path / "b") == before


# -- class 7, in process: batch error rows and exit 5 -----------------------------------------
def test_drawing_failure_is_an_error_row_not_exit_5(tmp_path, monkeypatch):
    from rlfd_cli.report import cohort, pdf

    base = adv.make_base_session(tmp_path / "b")

    def broken(*args, **kwargs):
        raise KeyError("axes")

    monkeypatch.setattr(pdf, "write_pdf", broken)
    row = cohort.report_one(base, tmp_path, "s", False)
    assert row["status"] == "error" and "drawing" in row["error"]
    assert not adv.RAW_EXCEPTION.search(row["error"])
    assert not list(tmp_path.glob("s.*"))


def test_write_failure_behind_another_exception_is_exit_5(tmp_path, monkeypatch):
    import zlib

    from rlfd_cli.errors import StorageError
    from rlfd_cli.report import cohort, pdf

    base = adv.make_base_session(tmp_path / "b")

    def disk_full(*args, **kwargs):
        try:
            raise OSError(27, "File too large")
        except OSError:
            raise zlib.error("Error -2 while flushing") from None

    monkeypatch.setattr(pdf, "write_pdf", disk_full)
    with pytest.raises(StorageError, match="File too large"):
        cohort.report_one(base, tmp_path, "s", False)
