"""The ``rlfd`` command line: the root app, its subcommands, and the one place errors are
turned into messages and exit codes (see :mod:`rlfd_cli.errors`).

Command modules import numpy, scikit-learn and matplotlib inside their functions, so that
``rlfd --help`` stays fast.
"""

from __future__ import annotations

import contextlib
import copy
import errno
import os
import sys
import traceback
from typing import Annotated

import typer

from rlfd_cli import __version__, console, interrupts
from rlfd_cli.commands import (
    adapt,
    assist,
    check,
    demo,
    export,
    fit,
    history,
    inspect,
    key,
    layouts,
    note,
    practise,
    profile,
    record,
    replay,
    report,
    robot_emulator,
)
from rlfd_cli.errors import ExitCode, OutputError, RlfdError

HELP = """Robot learning from demonstration for rehabilitation.

A therapist and a patient demonstrate a reaching task a few times; rlfd learns the mean path
and its variability (GMM/GMR) and the assistance schedule of a tangential-normal varying
impedance controller (TNVIC). Units are SI throughout: s, m, N, N/m, N*s/m.

Workflow: rlfd record -> rlfd fit -> rlfd assist -> rlfd report (rlfd inspect at any
step).
"""

#: -h and --help on every command.
HELP_OPTION_NAMES = ["-h", "--help"]

app = typer.Typer(
    name="rlfd",
    help=HELP,
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    context_settings={"help_option_names": HELP_OPTION_NAMES},
)


def _version(value: bool) -> None:
    if value:
        console.out(f"rlfd {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                          help="Print the version and exit.")] = False,
) -> None:
    """Robot learning from demonstration for rehabilitation."""


#: The examples that end each command's --help. They run as written from the repository
#: root (on the bundled profile, task and sample session) and in this order, each using
#: what the ones before made; tests/test_cli_guidance.py runs every one.
EXAMPLES: dict[str, list[str]] = {
    "profile validate": ["rlfd profile validate profiles/paper.yaml"],
    "record": ["rlfd record S.h5 --profile profiles/paper.yaml "
               "--task sample_data/task_two_gaps.yaml --trials 5",
               "rlfd record S.h5 --task sample_data/task_two_gaps.yaml --unassisted "
               "--trials 3"],
    "fit": ["rlfd fit S.h5"],
    "check": ["rlfd check S.h5 --runs 300 --tune",
              "rlfd check S.h5 --replay 0 --json"],
    "assist": ["rlfd assist S.h5 --trials 3 --seed 2",
               "rlfd assist S.h5 --worst-case --stiffness-rise-limit 500"],
    "inspect": ["rlfd inspect S.h5", "rlfd inspect sample_data/session.h5 --json"],
    "report": ["rlfd report S.h5 --out reports/",
               "rlfd report S.h5 sample_data/session.h5 --out cohort/"],
    "export": ["rlfd export S.h5 --out csv/",
               "rlfd export S.h5 --assisted --out runs/ --measures --json"],
    "practise": ["rlfd practise S.h5 --trials 4 --probes 1 --seed 3"],
    "adapt": ["rlfd adapt S.h5"],
    "history": ["rlfd history S.h5 sample_data/session.h5 --json"],
    "note": ['rlfd note S.h5 "Good session, tired after run 3."'],
    "demo": ["rlfd demo --out rlfd-demo"],
    "layouts": ["rlfd layouts sample_data/task_two_gaps.yaml --out layouts/ --count 3 --seed 1",
                "rlfd layouts sample_data/task_two_gaps.yaml --out layouts/ --count 3 "
                "--seed 2 --shift 0.01 --rotate 20 --force --json"],
}


def epilog(name: str) -> str:
    """The --help epilog of a command: its examples (click keeps "\b" blocks as written)."""
    return "\b\nExamples (from the repository root):\n" + "\n".join(
        f"  {line}" for line in EXAMPLES[name])


profile_app = typer.Typer(help="Check patient profiles (F_max, k_max, tau).",
                          no_args_is_help=True)
profile_app.command("validate", epilog=epilog("profile validate"))(profile.validate)
app.add_typer(profile_app, name="profile")
key_app = typer.Typer(help="This installation's seal key (HMAC-SHA256 seals). " + key.KEY_HELP,
                      no_args_is_help=True)
#: Not in EXAMPLES: those run as a test, and these change the user's configuration.
key_app.command("init", epilog="\b\nExample:\n  rlfd key init")(key.init)
key_app.command("show", epilog="\b\nExample:\n  rlfd key show")(key.show)
key_app.command("seal", epilog="\b\nExample:\n  rlfd key seal S.h5")(key.seal)
app.add_typer(key_app, name="key")
for _name, _function in (("record", record.record), ("fit", fit.fit),
                         ("inspect", inspect.inspect), ("assist", assist.assist),
                         ("check", check.check),
                         ("report", report.report), ("demo", demo.demo),
                         ("export", export.export), ("practise", practise.practise),
                         ("adapt", adapt.adapt), ("history", history.history),
                         ("note", note.note),
                         ("layouts", layouts.layouts)):
    # A note may begin with "-" (a bulleted list, "-5° extension"): as text, not an option.
    app.command(_name, epilog=epilog(_name), context_settings=(
        {"ignore_unknown_options": True} if _name == "note" else None))(_function)
#: Runs until SIGINT/SIGTERM, so its example is not in EXAMPLES (they run as a test).
app.command("robot-emulator", epilog="\b\nExample (then connect with --robot "
            "udp://127.0.0.1:9870):\n  rlfd robot-emulator --port 9870 --seed 2")(
    robot_emulator.robot_emulator)
app.command("replay", epilog="\b\nExample (with rlfd robot-emulator --port 9870 --seed 2 "
            "running):\n  rlfd replay S.h5 run_003 --robot udp://127.0.0.1:9870")(
    replay.replay)


def _set_quiet(ctx, param, value: bool) -> None:
    if value:
        console.set_verbosity(console.QUIET)


def _set_verbose(ctx, param, value: bool) -> None:
    if value:
        console.set_verbosity(console.VERBOSE)


def _shared(
    quiet: Annotated[bool, typer.Option("-q", "--quiet", callback=_set_quiet, expose_value=False,
                                        help="Print only data, warnings and errors (no progress).")
                     ] = False,
    verbose: Annotated[bool, typer.Option("-v", "--verbose", callback=_set_verbose,
                                          expose_value=False,
                                          help="Print more about each step (to stderr).")
                       ] = False,
    debug: Annotated[bool, typer.Option("--debug", expose_value=False,
                                        help="Show Python tracebacks on errors.")] = False,
) -> None:
    """Holds the options every command shares (see shared_options)."""


def shared_options() -> list:
    """-q/--quiet, -v/--verbose and --debug, for every command (and the root), so they work
    before or after the subcommand; made once, copied for each command."""
    holder = typer.Typer(add_completion=False)
    holder.command()(_shared)
    return list(typer.main.get_command(holder).params)


def _flags_off_when_absent(command) -> None:
    """Give flags that default to None (--help, --install-completion, --show-completion)
    the default False: typer checks an absent flag's None through a pydantic adapter, which
    would load pydantic for every ``rlfd CMD --help``; False means the same to them."""
    helper = command.get_help_option(typer.Context(command,
                                                   help_option_names=HELP_OPTION_NAMES))
    params = [*command.params, helper]
    for param in params:
        if param is not None and getattr(param, "is_flag", False) and param.default is None:
            param.default = False


def build_command():
    """The click command tree of ``rlfd``, with the shared options on every command."""
    root = typer.main.get_command(app)
    shared = shared_options()

    def walk(command) -> None:
        names = {name for p in command.params for name in p.opts}
        for option in shared:
            if not set(option.opts) & names:
                command.params.append(copy.copy(option))
        _flags_off_when_absent(command)
        for sub in getattr(command, "commands", {}).values():
            walk(sub)

    walk(root)
    return root


def main(argv: list[str] | None = None) -> None:
    """Entry point: run the CLI and exit with the documented code."""
    try:
        code = invoke(sys.argv[1:] if argv is None else list(argv))
    except KeyboardInterrupt:  # a Ctrl-C in the instant between the command's end and finish()
        interrupts.finish()
        code = _interrupted()
    if code in (ExitCode.INTERRUPTED, ExitCode.TERMINATED, ExitCode.HUNG_UP):
        # CPython re-raises SIGINT at exit once a KeyboardInterrupt escaped an exec() (even
        # one rlfd caught); leave without that finalisation so the exit status is 130 (143,
        # 129 for SIGTERM, SIGHUP).
        for stream in (sys.stdout, sys.stderr):  # a closed terminal (SIGHUP) cannot take
            with contextlib.suppress(OSError, ValueError):  # them: the code still stands
                stream.flush()
        os._exit(code)
    sys.exit(code)


def invoke(args: list[str]) -> int:
    """What one ``rlfd ARGS`` does before exiting: install the Ctrl-C handling and the
    one-line warnings, run the command, return its exit code (tests call this in-process)."""
    debug = "--debug" in args or os.environ.get("RLFD_DEBUG") == "1"
    from rlfd_cli import diagnostics

    interrupts.install()
    diagnostics.install(debug=debug)  # warnings and library logs: one clean line each
    try:
        return run(args, debug=debug)
    finally:
        interrupts.finish()  # over: a late Ctrl-C (or a retry timer) must not disturb the exit


def run(args: list[str], *, debug: bool = False) -> int:
    """Run the CLI on ``args``; return the exit code instead of exiting."""
    console.COMMAND_LINE[:] = ["rlfd", *args]
    console.set_verbosity(console.NORMAL)
    try:
        command = build_command()
        result = command.main(args=args, prog_name="rlfd", standalone_mode=False)
        console.flush_out()  # output the buffer held back fails here, as the command's error
        if result == ExitCode.INTERRUPTED:  # typer turns KeyboardInterrupt into Exit(130)
            return _interrupted()
        return int(result) if isinstance(result, int) else ExitCode.OK
    except (typer.Abort, KeyboardInterrupt):
        return _interrupted()
    except SystemExit as exc:  # shell completion and --install-completion end this way
        return int(exc.code or 0) if not isinstance(exc.code, str) else ExitCode.INVALID_INPUT
    except typer.TyperException as exc:  # usage errors (typer bundles its own click)
        ctx = getattr(exc, "ctx", None)
        if type(exc).__name__ == "NoArgsIsHelpError":  # bare `rlfd`: the help, as --help
            sys.stderr.write(exc.format_message() + "\n")
        else:
            hint = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
            sys.stderr.write(f"error: {exc.format_message()}{hint}\n")
        return int(exc.exit_code)
    except OutputError as exc:
        return run_output_error(exc, debug)
    except RlfdError as exc:
        if debug:
            traceback.print_exc()
        sys.stderr.write(f"error: {exc}\n")
        return int(exc.exit_code)
    except BrokenPipeError:
        # The reader of our stdout went away (e.g. `| head`); stop quietly.
        _drop_stdout()
        return ExitCode.OK
    except OSError as exc:
        if _only_prints(args):  # the help or the version: stdout is all it writes
            return run_output_error(OutputError(exc), debug)
        if exc.errno != errno.ENAMETOOLONG:  # not the user's input: handled below
            return _internal(exc, debug)
        name = os.path.basename(os.fsdecode(exc.filename or "")) or "?"
        short = name if len(name) <= 40 else f"{name[:24]}…{name[-8:]}"
        sys.stderr.write(f"error: {short}: the file name is too long for the file system "
                         f"({len(os.fsencode(name))} bytes)\n")
        return int(ExitCode.INVALID_INPUT)
    except Exception as exc:
        return _internal(exc, debug)


def run_output_error(exc: OutputError, debug: bool) -> int:
    """stdout refused the output: one line saying what was committed, exit 5."""
    if debug:
        traceback.print_exception(exc.cause)
    _drop_stdout()  # what stdout would not take is dropped: the exit flush cannot fail
    sys.stderr.write(f"error: {exc}; {_changes_made()}\n")
    return int(exc.exit_code)


def _only_prints(args: list[str]) -> bool:
    """Whether ``rlfd ARGS`` only prints a help or the version (click writes them itself,
    not through console, so a refusing stdout surfaces as a bare OSError)."""
    options = args[:args.index("--")] if "--" in args else args  # after it: plain values
    return not args or any(a in ("--help", "-h", "--version") for a in options)


def _drop_stdout() -> None:
    """Point stdout at the null device: what it still holds goes nowhere, and the flush at
    exit cannot fail (a real descriptor only; a test's in-memory stdout is left)."""
    with contextlib.suppress(OSError, ValueError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)


def _changes_made() -> str:
    """What a command whose output was lost had already done, so that nobody runs it again
    (a second note, a second set of runs) only because its output did not arrive."""
    changes = interrupts.committed_changes()
    if not changes:
        return "nothing was committed or written"
    if len(changes) == 1:
        return f"the change was committed and is kept ({changes[0]}): do not run it again"
    return (f"its {len(changes)} changes were committed and are kept (the last: "
            f"{changes[-1]}): do not run it again")


def _internal(exc: Exception, debug: bool) -> int:
    """An exception rlfd did not expect: one line (a Ctrl-C that surfaced as another
    error is an interruption), the traceback only with --debug."""
    if interrupts.caused_by_ctrl_c(exc):
        return _interrupted()
    if debug:
        traceback.print_exc()
    sys.stderr.write(
        f"internal error: {type(exc).__name__}: {exc}\n"
        "This is a bug in rlfd; run again with --debug for the traceback and report it.\n")
    return int(ExitCode.INTERNAL)


def _interrupted() -> int:
    """The message and exit code of a stop signal (Ctrl-C, SIGTERM, SIGHUP): 128 + its
    number. A closed terminal may no longer take the message; the exit code stays."""
    interrupts.finish()  # stopping: a second Ctrl-C must not cut the message short
    with contextlib.suppress(OSError):
        sys.stderr.write(f"\n{interrupts.stopped_by()}: stopped cleanly; "
                         f"{interrupts.kept_note()}, nothing half-written\n")
    return 128 + int(interrupts.stop_signal())
