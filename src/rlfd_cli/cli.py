"""The ``rlfd`` command line: the root app, its subcommands, and the one place errors are
turned into messages and exit codes (see :mod:`rlfd_cli.errors`).

Command modules import numpy, scikit-learn and matplotlib inside their functions, so that
``rlfd --help`` stays fast.
"""

from __future__ import annotations

import os
import signal
import sys
import traceback
from typing import Annotated

import typer

from rlfd_cli import __version__, console
from rlfd_cli.commands import (
    adapt,
    assist,
    demo,
    export,
    fit,
    history,
    inspect,
    practise,
    profile,
    record,
    report,
)
from rlfd_cli.errors import ExitCode, RlfdError

HELP = """Robot learning from demonstration for rehabilitation.

A therapist and a patient demonstrate a reaching task a few times; rlfd learns the mean path
and its variability (GMM/GMR) and the assistance schedule of a tangential-normal varying
impedance controller (TNVIC). Units are SI throughout: s, m, N, N/m, N*s/m.

Workflow: rlfd record -> rlfd fit -> rlfd assist -> rlfd report (rlfd inspect at any
step).
"""

app = typer.Typer(
    name="rlfd",
    help=HELP,
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _version(value: bool) -> None:
    if value:
        sys.stdout.write(f"rlfd {__version__}\n")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                          help="Print the version and exit.")] = False,
    debug: Annotated[bool, typer.Option("--debug",
                                        help="Show Python tracebacks on errors.")] = False,
) -> None:
    """Robot learning from demonstration for rehabilitation."""


profile_app = typer.Typer(help="Check patient profiles (F_max, k_max, tau).",
                          no_args_is_help=True)
profile_app.command("validate")(profile.validate)
app.add_typer(profile_app, name="profile")
app.command("record")(record.record)
app.command("fit")(fit.fit)
app.command("inspect")(inspect.inspect)
app.command("assist")(assist.assist)
app.command("report")(report.report)
app.command("demo")(demo.demo)
app.command("export")(export.export)
app.command("adapt")(adapt.adapt)
app.command("history")(history.history)
app.command("practise")(practise.practise)


def main(argv: list[str] | None = None) -> None:
    """Entry point: run the CLI and exit with the documented code."""
    args = sys.argv[1:] if argv is None else list(argv)
    debug = "--debug" in args or os.environ.get("RLFD_DEBUG") == "1"
    from rlfd_cli import interrupts

    interrupts.install()
    code = run(args, debug=debug)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # finished: a late Ctrl-C must not disturb exit
    if code == ExitCode.INTERRUPTED:
        # CPython re-raises SIGINT at exit once a KeyboardInterrupt escaped an exec() (even
        # one rlfd caught); leave without that finalisation so the exit status is 130.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


def run(args: list[str], *, debug: bool = False) -> int:
    """Run the CLI on ``args``; return the exit code instead of exiting."""
    console.COMMAND_LINE[:] = ["rlfd", *args]
    try:
        command = typer.main.get_command(app)
        result = command.main(args=args, prog_name="rlfd", standalone_mode=False)
        if result == ExitCode.INTERRUPTED:  # typer turns KeyboardInterrupt into Exit(130)
            return _interrupted()
        return int(result) if isinstance(result, int) else ExitCode.OK
    except (typer.Abort, KeyboardInterrupt):
        return _interrupted()
    except typer.TyperException as exc:  # usage errors (typer bundles its own click)
        ctx = getattr(exc, "ctx", None)
        if type(exc).__name__ == "NoArgsIsHelpError":  # bare `rlfd`: the help, as --help
            sys.stderr.write(exc.format_message() + "\n")
        else:
            hint = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
            sys.stderr.write(f"error: {exc.format_message()}{hint}\n")
        return int(exc.exit_code)
    except RlfdError as exc:
        if debug:
            traceback.print_exc()
        sys.stderr.write(f"error: {exc}\n")
        return int(exc.exit_code)
    except BrokenPipeError:
        # The reader of our stdout went away (e.g. `| head`); stop quietly.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return ExitCode.OK
    except Exception as exc:
        if debug:
            traceback.print_exc()
        sys.stderr.write(
            f"internal error: {type(exc).__name__}: {exc}\n"
            "This is a bug in rlfd; run again with --debug for the traceback and report it.\n")
        return int(ExitCode.INTERNAL)


def _interrupted() -> int:
    sys.stderr.write("\ninterrupted: stopped cleanly; everything committed before is kept, "
                     "nothing half-written\n")
    return int(ExitCode.INTERRUPTED)
