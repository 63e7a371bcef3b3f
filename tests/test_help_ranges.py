"""Issue 22 item 5 (no unreadable numbers in output): an integer option's range is printed in
full in ``--help`` (a seed's 4294967295, not 4.29497e+09), a float's in the shortest form."""

from __future__ import annotations

from rlfd_cli import bounds
from rlfd_cli.cli import build_command


def _options():
    root = build_command()
    for name, command in root.commands.items():
        for param in command.params:
            bound = getattr(getattr(param, "callback", None), "bound", None)
            if bound is not None:
                yield name, param, bound


def test_integer_ranges_are_printed_in_full():
    seen = 0
    for name, param, bound in _options():
        if bound.kind is int:
            seen += 1
            text = " ".join((param.help or "").split())
            assert f"Range: {int(bound.lo)} to {int(bound.hi)}" in text, (name, param.opts)
            assert "e+" not in text, (name, param.opts, text)
    assert seen >= 10


def test_the_seed_bound_is_the_full_32_bit_range():
    root = build_command()
    param = next(p for p in root.commands["practise"].params if "--seed" in p.opts)
    assert "Range: 0 to 4294967295." in " ".join((param.help or "").split())
    assert bounds.bound_of("practise", "--seed").hi == 2**32 - 1
