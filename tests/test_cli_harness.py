"""The in-process CLI runner (conftest.run_cli) behaves as a fresh ``python -m rlfd_cli``
and leaves nothing behind: cwd, environment, signal handlers, warning filters, loggers and
rlfd's per-process state are as they were, so one test's command cannot change another's."""

from __future__ import annotations

import importlib
import logging
import os
import signal
import sys
import warnings
from pathlib import Path

import pytest

from conftest import LOGGERS, PER_PROCESS_STATE, VALID_PROFILE, run_cli, run_cli_process


def _state() -> dict:
    return {
        "cwd": os.getcwd(), "env": dict(os.environ), "argv": sys.argv[:],
        "signals": {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGALRM)},
        "timer": signal.getitimer(signal.ITIMER_REAL), "hook": sys.unraisablehook,
        "filters": list(warnings.filters), "showwarning": warnings.showwarning,
        "loggers": {n: (logging.getLogger(n).handlers[:], logging.getLogger(n).level,
                        logging.getLogger(n).propagate) for n in LOGGERS},
    }


def test_per_process_state_named_in_conftest_exists():
    for module_name, name in PER_PROCESS_STATE:
        assert hasattr(importlib.import_module(module_name), name), (module_name, name)


def test_a_run_changes_nothing_in_this_process(tmp_path):
    profile = tmp_path / "p.yaml"
    profile.write_text(VALID_PROFILE, encoding="utf-8")
    from rlfd_cli.files import identity

    before, inputs = _state(), identity.registered_inputs()
    done = run_cli("-v", "profile", "validate", "p.yaml", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "valid (patient P-0001" in done.stdout
    assert _state() == before
    from rlfd_cli import console

    assert console.VERBOSITY == console.NORMAL
    assert identity.registered_inputs() == inputs


@pytest.mark.slow
def test_output_exit_code_and_errors_match_a_real_process(tmp_path):
    (tmp_path / "bad.yaml").write_text("patient_id: P-1\nf_max: -1\n", encoding="utf-8")
    for args in (["--version"], ["profile", "validate", "bad.yaml"], ["fit", "missing.h5"],
                 ["fit", "--k", "0", "x.h5"], ["no-such-command"]):
        inside, real = run_cli(*args, cwd=tmp_path), run_cli_process(*args, cwd=tmp_path)
        assert (inside.returncode, inside.stdout, inside.stderr) == (
            real.returncode, real.stdout, real.stderr), args


def test_warnings_print_as_in_a_fresh_process_whatever_pytest_filters(monkeypatch):
    """pytest turns RuntimeWarning into errors here; the command still sees Python's
    default filters, so a warning prints as rlfd's one line and each run prints it anew."""
    from rlfd_cli import cli

    def warn_twice(args, *, debug=False):
        warnings.warn("overflow in something", RuntimeWarning, stacklevel=1)
        warnings.warn("overflow in something", RuntimeWarning, stacklevel=1)
        return 0

    monkeypatch.setattr(cli, "run", warn_twice)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        for _ in range(2):
            done = run_cli("anything")
            assert (done.returncode, done.stderr) == (0, "warning: overflow in something\n")


def test_the_working_directory_is_restored_when_the_command_fails(tmp_path, monkeypatch):
    from rlfd_cli import cli

    def boom(args, *, debug=False):
        assert Path.cwd() == tmp_path
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "run", boom)
    before = _state()
    with pytest.raises(KeyboardInterrupt):
        run_cli("anything", cwd=tmp_path)
    assert _state() == before


def test_module_state_a_command_changes_is_put_back(monkeypatch, tmp_path):
    """Registries are empty when the command starts, whatever this process registered, and
    every module-level container is as before once it ends."""
    from rlfd_cli import cli, console
    from rlfd_cli.files import identity

    mine = tmp_path / "mine.csv"
    mine.write_text("t\n", encoding="utf-8")
    identity.register_input(mine)
    inputs = identity.registered_inputs()
    seen = {}

    def command(args, *, debug=False):
        seen["inputs"] = identity.registered_inputs()
        identity.register_input(tmp_path)
        console.COMMAND_LINE[:] = ["rlfd", "changed"]
        return 0

    monkeypatch.setattr(cli, "run", command)
    line = console.COMMAND_LINE[:]
    try:
        assert run_cli("anything").returncode == 0
        assert seen["inputs"] == {}
        assert identity.registered_inputs() == inputs
        assert line == console.COMMAND_LINE
    finally:
        identity._INPUTS.pop(identity.file_id(mine), None)


def test_hypothesis_draws_the_same_examples_in_ci_and_at_random_elsewhere():
    """conftest: with CI set (.ci/run exports CI=1) hypothesis runs the derandomised "ci"
    profile, so a rare failing draw cannot fail one CI run in N; without it, the default
    profile's random draws."""
    from hypothesis import settings

    ci = settings.get_profile("ci")
    assert ci.derandomize and ci.database is None and ci.deadline is None
    assert settings.default.derandomize == bool(os.environ.get("CI"))

