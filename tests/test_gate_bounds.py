"""Issue 19, class "option overflows": one bounds table, the same refusal from the CLI and the
library.

The earlier suites tried a few values on a few options (test_adversarial_inputs.option_case);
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
