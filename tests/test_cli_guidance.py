"""The CLI guides a new user: shared -q/-v/--debug, shell completion, the --help examples
(each one run as written), assist's tally and exit code, export of runs, report's exit code
for a missing file. Commands run in-process (conftest.run_cli); shell completion, which
reads its request from the environment of a fresh process, runs in a real one."""

from __future__ import annotations

import csv
import json
import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import run_cli

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data" / "session.h5"
COMMANDS = [["record"], ["fit"], ["inspect"], ["assist"], ["check"], ["report"], ["demo"],
            ["export"], ["practise"], ["adapt"], ["history"], ["note"], ["layouts"],
            ["profile", "validate"]]


def env(**extra: str) -> dict[str, str]:
    out = {k: v for k, v in os.environ.items() if k != "RLFD_DEBUG"}
    out["MPLBACKEND"] = "Agg"
    out.update(extra)
    return out


def rlfd(*args, cwd: Path | None = None, **extra: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rlfd_cli", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=300, env=env(**extra),
                          stdin=subprocess.DEVNULL)


# -- shared options -----------------------------------------------------------------------------
@pytest.mark.parametrize("command", COMMANDS, ids=" ".join)
def test_every_command_has_quiet_verbose_debug_and_ends_with_examples(command):
    done = run_cli(*command, "--help")
    assert done.returncode == 0, done.stderr
    for option in ("-q, --quiet", "-v, --verbose", "--debug"):
        assert option in done.stdout, (command, option)
    tail = done.stdout.rstrip().splitlines()
    start = max(i for i, line in enumerate(tail) if line.strip().startswith("Examples"))
    examples = [line.strip() for line in tail[start + 1:]]
    assert examples and all(e.startswith("rlfd " + " ".join(command)) for e in examples), tail


def test_debug_after_the_subcommand_shows_the_traceback():
    done = run_cli("inspect", "no-such.h5", "--debug")
    assert done.returncode == 2
    assert "Traceback" in done.stderr
    assert done.stderr.rstrip().splitlines()[-1] == "error: no-such.h5: session file not found"
    plain = run_cli("inspect", "no-such.h5")
    assert plain.returncode == 2 and "Traceback" not in plain.stderr


@pytest.mark.slow
def test_quiet_and_verbose_before_or_after_the_subcommand(tmp_path):
    session = tmp_path / "S.h5"
    shutil.copyfile(SAMPLE, session)
    verbose = run_cli("assist", "--unchecked", session, "--trials", "1", "-v")
    assert verbose.returncode in (0, 9), verbose.stderr
    assert "safety event(s) stored with the run" in verbose.stderr
    quiet = run_cli("-q", "assist", "--unchecked", session, "--trials", "1")
    assert quiet.returncode in (0, 9), quiet.stderr
    # -q drops progress, not warnings (the sample model has no passing rlfd check)
    lines = quiet.stderr.splitlines()
    assert lines[0].startswith("warning: running unchecked (--unchecked): model fit_001 has "
                               "no check"), lines
    assert lines[1:] == [] if quiet.returncode == 0 else lines[1].startswith("error:")
    assert "reached B" in quiet.stdout  # data still goes to stdout


# -- the examples of --help run as written --------------------------------------------------------
@pytest.mark.slow
def test_every_help_example_runs_on_the_bundled_files(tmp_path, shared_runs):
    """In a fresh folder holding the repository's profiles/ and sample_data/ (read-only
    links), every example line of every command, in the order cli.EXAMPLES lists them,
    split as a shell splits it (the lines use no other shell feature). The demo's line is
    the README's too: it runs once for both (conftest.SharedRuns)."""
    from rlfd_cli.cli import EXAMPLES

    for name in ("profiles", "sample_data"):
        (tmp_path / name).symlink_to(ROOT / name)
    before = {p: p.stat().st_mtime_ns for p in (ROOT / "sample_data").iterdir()}
    shown = {" ".join(c): run_cli(*c, "--help").stdout for c in COMMANDS}
    for command, lines in EXAMPLES.items():
        for line in lines:
            assert line in shown[command], (command, line)
            words = shlex.split(line)
            assert words[0] == "rlfd" and not set(line) & set("|&;<>$`*?"), line
            done = shared_runs(*words[1:], cwd=tmp_path)
            assert done.returncode == 0, (line, done.stderr[-2000:])
    assert {p: p.stat().st_mtime_ns for p in (ROOT / "sample_data").iterdir()} == before
    assert (tmp_path / "reports" / "S.pdf").is_file()
    assert (tmp_path / "rlfd-demo" / "session.pdf").is_file()


# -- shell completion -----------------------------------------------------------------------------
@pytest.mark.parametrize("shell, marker", [("bash", "complete -o default -F"),
                                           ("zsh", "compdef")])
def test_show_completion_prints_a_script_for_the_shell(shell, marker):
    done = rlfd("--show-completion", shell, _TYPER_COMPLETE_TEST_DISABLE_SHELL_DETECTION="1")
    assert done.returncode == 0, done.stderr
    assert "_RLFD_COMPLETE" in done.stdout and marker in done.stdout


def test_bash_completion_completes_commands_and_options():
    done = rlfd(_RLFD_COMPLETE="complete_bash", COMP_WORDS="rlfd as", COMP_CWORD="1")
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["assist"]
    done = rlfd(_RLFD_COMPLETE="complete_bash", COMP_WORDS="rlfd assist --stiff",
                COMP_CWORD="2")
    assert done.stdout.split() == ["--stiffness-rise-limit"]


def test_zsh_completion_completes_commands():
    done = rlfd(_RLFD_COMPLETE="complete_zsh", _TYPER_COMPLETE_ARGS="rlfd rep")
    assert done.returncode == 0, done.stderr
    assert '"report"' in done.stdout and '"record"' not in done.stdout


@pytest.mark.parametrize("shell, rc_file", [("bash", ".bashrc"), ("zsh", ".zshrc")])
def test_install_completion_writes_into_the_users_shell_start_up(tmp_path, shell, rc_file):
    done = rlfd("--install-completion", shell, HOME=str(tmp_path),
                _TYPER_COMPLETE_TEST_DISABLE_SHELL_DETECTION="1")
    assert done.returncode == 0, done.stderr
    assert f"{shell} completion installed" in done.stdout
    assert (tmp_path / rc_file).is_file()
    written = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert any("_RLFD_COMPLETE" in p.read_text("utf-8") for p in written)


# -- assist: the tally and the exit code ---------------------------------------------------------
@pytest.mark.slow
def test_assist_ends_with_a_tally(tmp_path):
    session = tmp_path / "S.h5"
    shutil.copyfile(SAMPLE, session)
    done = run_cli("assist", "--unchecked", session, "--trials", "2", "--seed", "4")
    assert done.returncode in (0, 9), done.stderr
    lines = done.stdout.strip().splitlines()
    runs = lines[:-1]
    reached = sum("goal reached" in ln for ln in runs)
    collisions = sum(int(ln.split("collisions ")[1].split(",")[0]) for ln in runs)
    assert lines[-1] == (f"{session}: {reached}/2 reached B, {collisions} collision"
                         f"{'s' if collisions != 1 else ''}")
    doc = json.loads(run_cli("assist", "--unchecked", session, "--trials", "1", "--json").stdout)
    assert doc["tally"]["runs"] == 1 == len(doc["runs"])
    assert doc["tally"]["reached_b"] == sum(r["goal_reached"] for r in doc["runs"])


def test_a_protective_stop_gives_exit_7_and_no_nan(tmp_path):
    session = tmp_path / "S.h5"
    shutil.copyfile(SAMPLE, session)
    done = run_cli("assist", "--unchecked", session, "--trials", "1", "--force-trip", "3")
    assert done.returncode == 7, done.stderr
    assert "protective stop: force_trip" in done.stdout
    assert "1 protective stop(s)" in done.stdout.splitlines()[-1]
    assert "nan" not in done.stdout.lower()
    assert done.stderr.strip().splitlines()[-1].startswith(f"error: {session}: protective stop")
    inspect = json.loads(run_cli("inspect", session, "--json").stdout)
    assert inspect["assistance"][-1]["stop_reason"] == "force_trip"  # stored all the same


def test_readme_lists_every_exit_code():
    from rlfd_cli.errors import ExitCode

    readme = (ROOT / "README.md").read_text("utf-8")
    table = readme.split("## Exit codes")[1].split("\n## ")[0]
    for code in ExitCode:
        assert f"| {int(code)} |" in table, code


# -- export of runs, and --json ------------------------------------------------------------------
def test_export_assisted_runs_as_csv_that_record_reads_back(tmp_path):
    out = tmp_path / "runs"
    done = run_cli("export", SAMPLE, "--assisted", "--out", out, "--json")
    assert done.returncode == 0, done.stderr
    doc = json.loads(done.stdout)
    assert doc["kind"] == "assisted" and len(doc["files"]) >= 1
    import h5py

    with h5py.File(SAMPLE, "r") as h5:
        runs = sorted(h5["assistance"])
        first = h5[f"assistance/{runs[0]}"]
        t, position = first["t"][()], first["position"][()]
    assert [f["name"] for f in doc["files"]] == runs
    with open(doc["files"][0]["file"], newline="", encoding="utf-8") as handle:
        rows = list(csv.reader(handle))
    assert rows[0] == ["t", "x1", "x2", "f1", "f2"]
    values = np.array(rows[1:], dtype=float)
    np.testing.assert_allclose(values[:, 0], t, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(values[:, 1:3], position, rtol=1e-9, atol=1e-12)
    profile = tmp_path / "p.yaml"
    profile.write_text("patient_id: P-0001\nf_max: 10.0\nk_max: 1800.0\ntau: 0.15\n")
    again = run_cli("record", tmp_path / "back.h5", "--profile", profile, "--from-csv",
                    doc["files"][0]["file"])
    assert again.returncode == 0, again.stderr


def test_export_refuses_both_kinds_at_once(tmp_path):
    done = run_cli("export", SAMPLE, "--assisted", "--unassisted", "--out", tmp_path / "x")
    assert done.returncode == 2
    assert "at most one of --unassisted and --assisted" in done.stderr


# -- report: a missing file is a usage error -----------------------------------------------------
def test_report_of_a_missing_file_exits_2_and_writes_nothing(tmp_path):
    out = tmp_path / "out"
    done = run_cli("report", tmp_path / "nope.h5", SAMPLE, "--out", out)
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip() == f"error: {tmp_path / 'nope.h5'}: session file not found; " \
                                  "nothing reported"
    assert not out.exists() or not any(out.iterdir())
