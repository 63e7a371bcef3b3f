"""Issue 19, class "option overflows": one bounds table, the same refusal from the CLI and the
library.

The earlier suites tried a few values on a few options (test_adversarial_round2.option_case);
``check --seed`` and ``practise --seed`` had no upper bound and ``check
--stiffness-rise-limit`` no finiteness check, because each command wrote its own bounds. Here
every numeric option of every command (walked from the click tree, so a new option is covered
as soon as it exists) must take its range from :data:`rlfd_cli.bounds.BOUNDS`, and each
gets the values just outside its range, NaN, +inf, -inf and 2**64; each is refused with
exit 2, one line, no traceback, and nothing runs. The library entry points refuse the same
values with the same words.
"""

from __future__ import annotations

import math

import pytest

from rlfd_cli import bounds
from rlfd_cli.cli import build_command, run
from rlfd_cli.errors import InputError


def _numeric_options() -> list[tuple[str, str, type]]:
    found = []
    root = build_command()

    def walk(command, path: str) -> None:
        for param in command.params:
            descriptor = getattr(param, "type_descriptor", None)
            kind = getattr(descriptor, "annotation", None)
            text = str(kind)
            if "bool" not in text and ("int" in text or "float" in text):
                found.append((path, param.opts[0], float if "float" in text else int))
        for name, sub in getattr(command, "commands", {}).items():
            walk(sub, f"{path} {name}".strip())

    walk(root, "")
    return found


NUMERIC = _numeric_options()


def test_every_numeric_option_takes_its_range_from_the_table():
    assert len(NUMERIC) >= 30, NUMERIC
    root = build_command()
    for command, flag, kind in NUMERIC:
        bound = bounds.bound_of(command, flag)
        param = next(p for p in root.commands[command].params if flag in p.opts)
        assert bound.kind is kind, (command, flag)
        assert getattr(param.callback, "bound", None) is bound, (command, flag)
        assert f"Range: {bound.kind(bound.lo):g} to" in (param.help or ""), (command, flag)


def _bad_values(bound: bounds.Bound) -> list[str]:
    step = 1 if bound.kind is int else max(1e-6, 1e-3 * (bound.hi - bound.lo))
    values = [bound.lo - step, bound.hi + step, 2**64, 99999999999999999999999]
    text = [str(bound.kind(v)) if bound.kind is int else repr(float(v)) for v in values]
    if bound.kind is float:
        text += ["nan", "inf", "-inf", "NaN"]
    return text


CASES = [(c, f, v) for c, f, _ in NUMERIC for v in _bad_values(bounds.bound_of(c, f))]


@pytest.mark.parametrize("command, flag, value", CASES,
                         ids=[f"{c}{f}={v}" for c, f, v in CASES])
def test_cli_refuses_out_of_range_and_non_finite(tmp_path, capsys, command, flag, value):
    code = run([*command.split(), str(tmp_path / "missing.h5"), f"{flag}={value}"]
               if command not in ("demo",) else [command, f"{flag}={value}"])
    err = capsys.readouterr().err
    assert code == 2, (command, flag, value, err)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and flag in lines[0], err
    assert "Traceback" not in err
    assert not (tmp_path / "missing.h5").exists()
    if value.lower() == "nan":
        assert "NaN" in lines[0], err


def _library_cases():
    from rlfd_cli.workflow.assisting import AssistOptions
    from rlfd_cli.workflow.checking import CheckOptions

    return [("check", "--seed", lambda v: CheckOptions(seed=v)),
            ("check", "--runs", lambda v: CheckOptions(runs=v)),
            ("check", "--max-speed", lambda v: CheckOptions(max_speed=v)),
            ("check", "--force-trip", lambda v: CheckOptions(force_trip=v)),
            ("assist", "--seed", lambda v: AssistOptions(seed=v)),
            ("assist", "--stiffness-rise-limit",
             lambda v: AssistOptions(stiffness_rise_limit=v))]


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, 2**64, -1, 1e30])
def test_library_refuses_what_the_cli_refuses_with_the_same_words(value, capsys):
    for command, flag, make in _library_cases():
        with pytest.raises(InputError) as info:
            make(value)
        message = str(info.value)
        assert message.startswith(f"invalid value for {flag}: "), message
        words = message.removeprefix(f"invalid value for {flag}: ")
        assert words == bounds.problem(command, flag, value)
        cli_text = str(value) if isinstance(value, int) else repr(value)
        code = run([command, "missing.h5", f"{flag}={cli_text}"])
        err = capsys.readouterr().err
        assert code == 2, err
        if bounds.bound_of(command, flag).kind is float or isinstance(value, int):
            assert words in err, (words, err)  # the same words from the CLI
        else:  # an int option given "nan": the CLI cannot parse it as an integer
            assert "valid integer" in err, err


def test_seed_range_is_the_one_every_seed_goes_into():
    for command in ("record", "fit", "assist", "check", "practise", "demo", "layouts"):
        assert bounds.problem(command, "--seed", 2**32 - 1) is None
        assert bounds.problem(command, "--seed", 2**32) is not None
        assert bounds.problem(command, "--seed", -1) is not None


def _choice_options() -> list[tuple[str, str, object]]:
    """(command, flag, param) of every option whose metavar lists names (NAME|NAME...)."""
    found = []
    root = build_command()
    for name, command in root.commands.items():
        for param in command.params:
            if "|" in (param.metavar or ""):
                found.append((name, param.opts[0], param))
    return found


CHOICE_OPTIONS = _choice_options()


def test_every_named_choice_comes_from_one_enum_in_the_table():
    """A metavar such as cv|bic is written from the Enum of :data:`bounds.CHOICES`, whose
    callback refuses other names; no command keeps its own list."""
    assert {(c, f) for c, f, _ in CHOICE_OPTIONS} >= {
        ("fit", "--k-rule"), ("fit", "--time-alignment"), ("fit", "--ends"),
        ("assist", "--reference"), ("check", "--reference"), ("practise", "--reference"),
        ("record", "--units")}
    for command, flag, param in CHOICE_OPTIONS:
        names = bounds.choices_of(command, flag)
        assert getattr(param.callback, "choices", None) is names, (command, flag)
        assert param.metavar == "|".join(member.value for member in names), (command, flag)


@pytest.mark.parametrize("command, flag, param", CHOICE_OPTIONS,
                         ids=[f"{c} {f}" for c, f, _ in CHOICE_OPTIONS])
def test_cli_refuses_an_unknown_name_with_the_librarys_words(tmp_path, capsys, command, flag,
                                                              param):
    names = bounds.choices_of(command, flag)
    first = next(iter(names)).value
    for bad in ("nope", first.upper(), f"{first} ", ""):
        code = run([command, str(tmp_path / "missing.h5"), flag, bad])
        err = capsys.readouterr().err
        assert code == 2, (bad, err)
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert len(lines) == 1 and bounds.choice_problem(command, flag, bad) in lines[0], err
        assert not (tmp_path / "missing.h5").exists()


def test_library_refuses_an_unknown_name_with_the_same_words():
    from rlfd_cli.files.csv_trials import read_trial_csv
    from rlfd_cli.model.pipeline import FitOptions
    from rlfd_cli.workflow.assisting import AssistOptions
    from rlfd_cli.workflow.checking import CheckOptions

    cases = [("fit", "--k-rule", lambda v: FitOptions(k_rule=v)),
             ("fit", "--time-alignment", lambda v: FitOptions(time_alignment=v)),
             ("fit", "--ends", lambda v: FitOptions(ends=v)),
             ("assist", "--reference", lambda v: AssistOptions(reference=v)),
             ("check", "--reference", lambda v: CheckOptions(reference=v)),
             ("record", "--units", lambda v: read_trial_csv("absent.csv", units=v))]
    for command, flag, make in cases:
        for bad in ("nope", None, 3):
            with pytest.raises(InputError) as info:
                make(bad)
            assert str(info.value) == \
                f"invalid value for {flag}: {bounds.choice_problem(command, flag, bad)}"
            assert info.value.exit_code == 2
        for member in bounds.choices_of(command, flag):
            if command != "record":
                made = make(member)  # an Enum member is taken, and stored as its plain name
                field = {"--k-rule": "k_rule", "--time-alignment": "time_alignment",
                         "--ends": "ends", "--reference": "reference"}[flag]
                assert type(getattr(made, field)) is str
