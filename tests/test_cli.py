"""The command line, run in-process as ``rlfd`` runs it (conftest.run_cli): help, version,
record -> fit -> inspect, profile validate, and usage errors."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import (
    CORPUS,
    SAMPLE_SESSION,
    make_demos,
    run_cli,
    write_demo_csvs,
    write_profile,
)
from rlfd_cli import __version__

#: What each command's help must mention: the units of its options and arguments.
UNITS_IN_HELP = {
    "": ["s, m, N, N/m"],
    "record": ["s, m, N"],
    "fit": ["Hz", "N/m", "f_max N", "tau s"],
    "inspect": ["N/m", "sigma in m"],
    "profile": [],
    "profile validate": ["[N]", "[N/m]", "[s]"],
}


def commands_in(help_text: str) -> list[str]:
    section = help_text.split("Commands:", 1)[1]
    return [m.group(1) for m in re.finditer(r"^\s{2}(\w+)\s", section, re.M)]


def test_root_help_and_every_subcommand_help():
    root = run_cli("--help")
    assert root.returncode == 0 and root.stderr == ""
    assert "Usage: rlfd" in root.stdout
    commands = commands_in(root.stdout)
    assert {"record", "fit", "inspect", "profile"} <= set(commands)
    helps = {"": root.stdout}
    for name in commands:
        proc = run_cli(*name.split(), "--help")
        assert proc.returncode == 0, (name, proc.stderr)
        assert f"Usage: rlfd {name}" in proc.stdout
        helps[name] = proc.stdout
        for sub in commands_in(proc.stdout) if "Commands:" in proc.stdout else []:
            full = f"{name} {sub}"
            p = run_cli(*full.split(), "-h")
            assert p.returncode == 0, (full, p.stderr)
            helps[full] = p.stdout
    for name, fragments in UNITS_IN_HELP.items():
        flat = " ".join(helps[name].split())  # help text is wrapped
        for fragment in fragments:
            assert fragment in flat, (name, fragment)


def test_version():
    proc = run_cli("--version")
    assert proc.returncode == 0
    assert proc.stdout.strip() == f"rlfd {__version__}"


@pytest.fixture(scope="module")
def workflow(tmp_path_factory):
    """record (two commands) -> fit, through the CLI; returns the folder and the outputs."""
    folder = tmp_path_factory.mktemp("cli")
    profile = write_profile(folder / "profile.yaml")
    csvs = write_demo_csvs(folder, make_demos(3, duration=2.0, noise=0.004, seed=2))
    session = folder / "s.h5"
    rec1 = run_cli("record", session, "--profile", profile, "--from-csv", csvs[0],
                   "--from-csv", csvs[1])
    rec2 = run_cli("record", session, "--from-csv", csvs[2], "--json")
    fit = run_cli("fit", session, "--k-range", "1:5", "--json")
    return {"folder": folder, "session": session, "csvs": csvs, "rec1": rec1, "rec2": rec2,
            "fit": fit}


def test_record_output(workflow):
    rec1, rec2 = workflow["rec1"], workflow["rec2"]
    assert rec1.returncode == 0, rec1.stderr
    lines = rec1.stdout.strip().splitlines()
    assert len(lines) == 2
    assert lines[0].startswith(f"{workflow['session']}: demo_001 <- trial1.csv: 201 samples")
    assert "demo_002 <- trial2.csv" in lines[1] and "100 Hz" in lines[1]
    assert rec2.returncode == 0, rec2.stderr
    doc = json.loads(rec2.stdout)
    assert doc["session"] == str(workflow["session"])
    (trial,) = doc["trials"]
    assert trial["name"] == "demo_003" and trial["n_samples"] == 201
    assert trial["duration"] == pytest.approx(2.0)
    assert trial["sample_rate_hz"] == pytest.approx(100.0)


def test_fit_json(workflow):
    fit = workflow["fit"]
    assert fit.returncode == 0, fit.stderr
    doc = json.loads(fit.stdout)
    assert doc["fit_id"] == "fit_001"
    assert doc["trials"] == ["demo_001", "demo_002", "demo_003"]
    assert [row["K"] for row in doc["bic"]] == [1, 2, 3, 4, 5]
    assert 1 <= doc["K"] <= 5
    assert doc["n_samples"] == 603 and doc["n_fit_samples"] == 3 * 51
    s = doc["schedule"]
    assert s["t_start_s"] == 0.0 and s["t_end_s"] == pytest.approx(2.0)
    assert s["n_ticks"] == 2001 and s["dt_s"] == pytest.approx(1e-3)
    assert s["k_max_n_per_m"] == 1800.0 and s["f_max_n"] == 10.0 and s["tau_s"] == 0.15
    for axis in ("t", "n"):
        k = s[f"k_{axis}_n_per_m"]
        sigma = s[f"sigma_{axis}_m"]
        assert 0 < k["min"] <= k["max"] <= 1800.0 * (1 + 1e-12)
        # eq. 8 links the extremes: k_min = min(f_max / (3 sigma_max), k_max).
        assert k["min"] == pytest.approx(min(10.0 / (3 * sigma["max"]), 1800.0), rel=1e-9)
        assert 0.0 <= s["share_at_k_max"][axis] <= 1.0


def test_inspect_text(workflow):
    proc = run_cli("inspect", workflow["session"], "--verify")
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert f"session   {workflow['session']}" in out
    assert "patient P-0001" in out
    assert "f_max 10 N, k_max 1800 N/m, tau 0.15 s" in out
    assert "demonstrations (3)" in out
    assert "model     fit_001" in out and "<- chosen" in out
    assert "audit log (3 entries)" in out
    assert re.search(r"verify    OK: \d+ datasets checksummed", out)


def test_inspect_json_and_plots(workflow):
    plots = workflow["folder"] / "figures"
    before = workflow["session"].read_bytes()
    proc = run_cli("inspect", workflow["session"], "--json", "--plot", plots)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    for key in ("file", "format", "format_version", "session_id", "patient_id", "created_utc",
                "rlfd_version", "profile", "trials", "unassisted", "model", "model_history",
                "assistance", "audit", "warnings", "figures"):
        assert key in doc, key
    assert doc["format"] == "rlfd-session" and doc["format_version"] == 2
    assert doc["patient_id"] == "P-0001" and doc["rlfd_version"] == __version__
    assert doc["profile"]["k_max"] == 1800.0
    assert [t["name"] for t in doc["trials"]] == ["demo_001", "demo_002", "demo_003"]
    for t in doc["trials"]:
        assert t["duration_s"] == pytest.approx(2.0) and t["n_samples"] == 201
        assert t["has_force"] is False and t["source"].startswith("csv:trial")
    model = doc["model"]
    for key in ("fit_id", "created_utc", "K", "k_rule", "bic", "trials", "seed", "fit_rate_hz",
                "time_alignment", "n_samples", "n_fit_samples", "schedule"):
        assert key in model, key
    assert model["time_alignment"] == "dtw" and model["fit_rate_hz"] == 25.0
    assert [e["action"] for e in doc["audit"]] == ["record", "record", "fit"]
    audit = doc["audit"][0]
    assert audit["argv"][:2] == ["rlfd", "record"] and audit["utc"].endswith("Z")
    assert doc["model_history"] == []
    files = sorted(Path(f).name for f in doc["figures"])
    assert files == ["fig7c_demonstrations_gmm.png", "fig8a_gmr_band.png",
                     "fig8bc_sigma_stiffness.png"]
    for f in doc["figures"]:
        data = Path(f).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    assert sorted(p.name for p in plots.iterdir()) == files  # no temp files left
    assert workflow["session"].read_bytes() == before  # inspect never modifies


def test_no_low_rate_warning_at_100_hz(workflow):
    proc = run_cli("inspect", workflow["session"], "--json")
    warnings = json.loads(proc.stdout)["warnings"]
    assert not any("below 100 Hz" in w for w in warnings), warnings


def test_profile_validate_corpus():
    files = sorted((CORPUS / "profiles").glob("*.yaml"))
    proc = run_cli("profile", "validate", *files)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.count(": valid (patient ") == len(files)
    proc = run_cli("profile", "validate", "--json", *files)
    doc = json.loads(proc.stdout)
    assert [r["valid"] for r in doc["results"]] == [True] * len(files)
    assert doc["results"][0]["profile"]["patient_id"] == "child_07"


def test_profile_validate_mixed(tmp_path):
    good = write_profile(tmp_path / "good.yaml")
    bad = write_profile(tmp_path / "bad.yaml", "patient_id: P1\nf_max: -3.0\nk_max: 1800.0\n"
                        "tau: 0.15\n")
    proc = run_cli("profile", "validate", good, bad, "--json")
    assert proc.returncode == 2
    doc = json.loads(proc.stdout)
    assert [r["valid"] for r in doc["results"]] == [True, False]
    assert doc["results"][1]["errors"][0].startswith(f"{bad}:2: f_max: ")
    assert "1 of 2 profile(s) invalid" in proc.stderr


@pytest.mark.parametrize("args,fragment", [
    (["fit", "S", "--k-range", "5:2"], "--k-range"),
    (["fit", "S", "--k-range", "one:two"], "--k-range"),
    (["fit", "S", "--k-range", "0:3"], "--k-range"),
    (["fit", "S", "--time-alignment", "sideways"], "--time-alignment"),
    (["record", "S"], "--from-csv"),
])
def test_option_value_errors_exit_2(tmp_path, args, fragment):
    args = [str(tmp_path / "s.h5") if a == "S" else a for a in args]
    proc = run_cli(*args)
    assert proc.returncode == 2, proc.stderr
    assert fragment in proc.stderr and "Traceback" not in proc.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("args", [
    ["fit"],                                  # missing argument
    ["fit", "S", "--k", "0"],                 # out of range
    ["fit", "S", "--fit-rate", "fast"],       # not a number
    ["fit", "S", "--bogus"],                  # unknown option
    ["frobnicate"],                           # unknown command
    ["inspect", "S", "--json", "extra"],      # extra argument
])
def test_usage_errors_exit_2(tmp_path, args):
    args = [str(tmp_path / "s.h5") if a == "S" else a for a in args]
    proc = run_cli(*args)
    assert "internal error" not in proc.stderr
    assert proc.returncode == 2


def test_no_arguments_shows_help():
    proc = run_cli()
    assert "internal error" not in proc.stderr
    assert proc.returncode in (0, 2)
    assert "Usage: rlfd" in proc.stdout + proc.stderr


def test_ctrl_c_surfacing_as_another_exception_is_an_interrupt(monkeypatch, capsys):
    """A KeyboardInterrupt raised inside a C extension's callback (h5py's FastRLock.__exit__)
    comes out as SystemError chained to it: exit 130 with the clean message, not 'internal
    error' (seen once in the Ctrl-C suite under load)."""
    from rlfd_cli import cli as cli_module

    class Command:
        def main(self, **kwargs):
            try:
                raise KeyboardInterrupt
            except KeyboardInterrupt:
                raise SystemError("<cyfunction FastRLock.__exit__> returned a result with an "
                                  "exception set") from None

    class Broken:
        def main(self, **kwargs):
            raise SystemError("a real bug")

    monkeypatch.setattr(cli_module, "build_command", lambda: Command())
    assert cli_module.run(["record"]) == 130
    assert "interrupted: stopped cleanly" in capsys.readouterr().err
    monkeypatch.setattr(cli_module, "build_command", lambda: Broken())
    assert cli_module.run(["record"]) == 1
    assert "internal error: SystemError: a real bug" in capsys.readouterr().err


def _rlfd_to(stdout, *args, unbuffered: bool) -> subprocess.CompletedProcess:
    """``python -m rlfd_cli ARGS`` in a real process with stdout on ``stdout``."""
    env = {k: v for k, v in os.environ.items() if k not in ("RLFD_DEBUG", "PYTHONUNBUFFERED")}
    env["MPLBACKEND"] = "Agg"
    if unbuffered:
        env["PYTHONUNBUFFERED"] = "1"
    return subprocess.run([sys.executable, "-m", "rlfd_cli", *map(str, args)], stdout=stdout,
                          stderr=subprocess.PIPE, text=True, timeout=120,
                          stdin=subprocess.DEVNULL, env=env)


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
@pytest.mark.parametrize("unbuffered", [False, True])
def test_output_stdout_refuses_is_exit_5_and_says_what_was_committed(tmp_path, unbuffered):
    """stdout on a full disk (/dev/full): exit 5 with one line, not "internal error" (nor
    Python's exit 120 when the buffer held the output back); a command that committed a
    change says so, so the user does not add the note twice."""
    session = tmp_path / "s.h5"
    shutil.copy(SAMPLE_SESSION, session)
    with open("/dev/full", "w") as full:
        noted = _rlfd_to(full, "note", session, "full disk", unbuffered=unbuffered)
        looked = _rlfd_to(full, "inspect", session, "--json", unbuffered=unbuffered)
    for proc in (noted, looked):
        assert proc.returncode == 5, proc.stderr
        lines = proc.stderr.splitlines()
        assert len(lines) == 1 and lines[0].startswith(
            "error: cannot write the output to stdout: disk full"), proc.stderr
    assert "the change was committed and is kept (" in noted.stderr
    assert "do not run it again" in noted.stderr
    assert "nothing was committed or written" in looked.stderr
    audit = json.loads(run_cli("inspect", session, "--json").stdout)["audit"]
    assert [e["summary"] for e in audit if e["action"] == "note"] == ["full disk"]
    with open("/dev/full", "w") as full:  # files written, not a session: said too
        laid = _rlfd_to(full, "layouts", SAMPLE_SESSION.with_name("task_two_gaps.yaml"), "--out",
                        tmp_path / "lay", "--count", "2", "--json", unbuffered=unbuffered)
    assert laid.returncode == 5 and "the change was committed and is kept (2 layout " \
        f"file(s) in {tmp_path / 'lay'}): do not run it again" in laid.stderr, laid.stderr


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
@pytest.mark.parametrize("args", [["--help"], ["report", "-h"], ["--version"]])
def test_a_help_or_version_stdout_refuses_is_exit_5_not_a_bug(args):
    """click writes the help and the version itself (not through console): a refusing
    stdout is still the one-line exit 5, not "internal error"."""
    with open("/dev/full", "w") as full:
        proc = _rlfd_to(full, *args, unbuffered=False)
    assert proc.returncode == 5, proc.stderr
    assert proc.stderr.splitlines() == ["error: cannot write the output to stdout: disk full "
                                        "(or file size limit reached); nothing was "
                                        "committed or written"]


def test_a_reader_that_goes_away_is_still_a_quiet_exit_0(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "rlfd_cli", "inspect", SAMPLE_SESSION, "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.read(5)
    proc.stdout.close()  # as `| head -c 5` does
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 0, err
    assert err == ""


#: Options the command as given would have ignored (exit 0, the option dropped): each a
#: usage error now, naming both options. (argv, the words of the one-line error)
IGNORED_OPTIONS = [
    (["record", "NEW", "-p", "PROFILE", "--from-csv", "CSV", "--trials", "7"],
     "--trials goes with --task (simulated or recorded trials), not --from-csv"),
    (["record", "NEW", "-p", "PROFILE", "--from-csv", "CSV", "--seed", "9"],
     "--seed goes with --task (simulated or recorded trials), not --from-csv"),
    (["record", "NEW", "-p", "PROFILE", "--from-csv", "CSV", "--seed", "0", "--trials", "5"],
     "--trials and --seed go with --task"),  # given, even at their defaults
    (["record", "NEW", "--continue-from", "S", "--trials", "3"],
     "--trials goes with --task (trials recorded on it), not --continue-from alone"),
    (["assist", "S", "--worst-case", "--trials", "5"],
     "--trials goes with the simulated patient, not --worst-case"),
    (["assist", "S", "--worst-case", "--patient-pace", "2"],
     "--patient-pace goes with the simulated patient, not --worst-case"),
    (["assist", "S", "--tank-max", "5"], "--tank-max goes with --tank"),
    (["check", "S", "--tank-max", "5"], "--tank-max goes with --tank"),
    (["check", "S", "--replay", "1", "--runs", "50", "--tune"],
     "--runs and --tune go with a new check, not --replay"),
    (["check", "S", "--replay", "1", "--seed", "3", "--max-speed", "0.2", "--workers", "1"],
     "--seed, --max-speed and --workers go with a new check, not --replay"),
]


@pytest.mark.parametrize(("argv", "words"), IGNORED_OPTIONS, ids=[
    "record-csv-trials", "record-csv-seed", "record-csv-defaults-given",
    "record-continue-trials", "assist-worst-case-trials", "assist-worst-case-pace",
    "assist-tank-max", "check-tank-max", "check-replay-runs-tune", "check-replay-settings"])
def test_an_option_the_command_would_ignore_is_a_usage_error(tmp_path, argv, words):
    from conftest import snapshot

    session = Path(shutil.copyfile(SAMPLE_SESSION, tmp_path / "s.h5"))
    names = {"S": session, "NEW": tmp_path / "new.h5",
             "PROFILE": write_profile(tmp_path / "p.yaml"),
             "CSV": write_demo_csvs(tmp_path, make_demos(1, duration=2.0, seed=3))[0]}
    before = snapshot(tmp_path)
    proc = run_cli(*[names.get(a, a) for a in argv])
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith("error: "), proc.stderr
    assert words in proc.stderr, proc.stderr
    assert snapshot(tmp_path) == before and not (tmp_path / "new.h5").exists()


def test_tank_max_with_tank_and_worst_case_alone_still_run(tmp_path):
    """What goes together still does: --tank-max with --tank, --worst-case on its own."""
    session = Path(shutil.copyfile(SAMPLE_SESSION, tmp_path / "s.h5"))
    done = run_cli("assist", session, "--worst-case", "--tank", "--tank-max", "0.6",
                   "--unchecked", "--json")
    assert done.returncode in (0, 7, 9), done.stderr
    assert len(json.loads(done.stdout)["runs"]) == 4


def test_verify_json_prints_the_problems_when_the_session_does_not_verify(tmp_path):
    """docs/json-output.md documents verify.ok false with its problems; stdout was empty."""
    import h5py

    session = tmp_path / "s.h5"
    shutil.copy(SAMPLE_SESSION, session)
    with h5py.File(session, "r+") as h5:
        h5["profile"].attrs["f_max"] = 99.0  # under the seal: an integrity problem
    done = run_cli("inspect", session, "--verify", "--json")
    assert done.returncode == 4, done.stderr
    doc = json.loads(done.stdout)
    assert doc["file"] == str(session) and doc["verify"]["ok"] is False
    assert doc["verify"]["problems"] and all(str(session) not in p
                                             for p in doc["verify"]["problems"])
    assert done.stderr.startswith("error: ")


def test_a_note_that_is_not_utf8_is_called_so(tmp_path):
    import os

    session = tmp_path / "s.h5"
    shutil.copy(SAMPLE_SESSION, session)
    done = run_cli("note", session, os.fsdecode(b"\xff\xfe bad"))
    assert done.returncode == 2 and "the note is not valid UTF-8 (byte 0xFF)" in done.stderr


def test_only_a_help_or_version_before_dash_dash_counts_as_printing_only():
    """After ``--`` a "--help" is a value (a note's text), not the help: a failure of that
    command is not taken for stdout refusing the help."""
    from rlfd_cli.cli import _only_prints

    assert _only_prints(["--help"]) and _only_prints(["report", "-h"]) and _only_prints([])
    assert not _only_prints(["note", "s.h5", "--", "--help"])
