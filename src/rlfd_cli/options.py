"""Typer options built from the one bounds table (:mod:`rlfd_cli.bounds`) and the options
several commands share (``--tank``, ``--tank-max``, ``--reference``).

:func:`bounded` makes a typer option whose callback refuses what
:func:`rlfd_cli.bounds.problem` refuses, in the library's words, and whose help states the
range. :func:`goes_with` is the one check of options that another one makes meaningless
(given on the command line, not left at their default): a usage error, never ignored.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Annotated, Any

import typer

from rlfd_cli.bounds import BOUNDS, bound_of, choice_problem, choices_of, problem
from rlfd_cli.errors import InputError


def bounded(command: str, flag: str, **kwargs: Any) -> Any:
    """``typer.Option(flag, ...)`` whose callback refuses what :func:`problem` refuses (out of
    the :data:`BOUNDS` range, NaN, infinities: exit 2) in the library's words; the range is
    added to the help text. (typer's own min/max are not used: its words differ from the
    library's, and it does not name NaN.)"""
    b = bound_of(command, flag)

    def refuse_out_of_bounds(value: Any) -> Any:
        found = problem(command, flag, value)
        if found is not None:
            raise typer.BadParameter(found)
        return value

    refuse_out_of_bounds.bound = b  # type: ignore[attr-defined]
    unit = "" if b.unit == "1" else f" {b.unit}"
    kwargs["help"] = (kwargs.get("help") or "").rstrip() + \
        f" Range: {_number(b.kind(b.lo))} to {_number(b.kind(b.hi))}{unit}."
    return typer.Option(flag, callback=refuse_out_of_bounds, **kwargs)


def _number(value: float) -> str:
    """A bound as help prints it: an integer in full (a seed's 4294967295, not 4.29497e+09),
    a float in the shortest form."""
    return str(value) if isinstance(value, int) else f"{value:g}"


def chosen(command: str, flag: str, **kwargs: Any) -> Any:
    """``typer.Option(flag, ...)`` taking one of the names of ``flag`` in
    :data:`rlfd_cli.bounds.CHOICES`: the metavar lists them, and its callback refuses any
    other value (exit 2) in the library's words (:func:`rlfd_cli.bounds.choose`)."""
    names = choices_of(command, flag)

    def refuse_unknown_name(value: Any) -> Any:
        if value is None:
            return None
        found = choice_problem(command, flag, value)
        if found is not None:
            raise typer.BadParameter(found)
        return str(value)

    refuse_unknown_name.choices = names  # type: ignore[attr-defined]
    kwargs.setdefault("metavar", "|".join(member.value for member in names))
    return typer.Option(flag, callback=refuse_unknown_name, **kwargs)


def given(ctx: typer.Context, names: Iterable[str]) -> list[str]:
    """The options among the parameters ``names`` (e.g. "tank_max") that the user gave, on
    the command line or through the environment, as their flags ("--tank-max"), in order;
    an option left at its default is not given, whatever its value."""
    flags = {param.name: max((o for o in param.opts if o.startswith("--")), key=len,
                             default=param.opts[0]) for param in ctx.command.params}
    out = []
    for name in names:
        source = ctx.get_parameter_source(name)
        if source is not None and source.name not in ("DEFAULT", "DEFAULT_MAP"):
            out.append(flags[name])
    return out


def goes_with(ctx: typer.Context, names: Iterable[str], where: str) -> None:
    """Refuse (exit 2) the options among ``names`` the user gave (:func:`given`), which
    the command as given would ignore: "--trials and --seed go with --task (...)", the
    options named and ``where`` saying which option they need (or which one drops them)."""
    flags = given(ctx, names)
    if flags:
        verb = "goes" if len(flags) == 1 else "go"
        raise InputError(f"{', '.join(flags[:-1]) + ' and ' if len(flags) > 1 else ''}"
                         f"{flags[-1]} {verb} with {where}")


def finite(value: float | None) -> float | None:
    """Typer callback: refuse NaN and infinities (None means "not given")."""
    if value is not None and not math.isfinite(value):
        raise typer.BadParameter("NaN is not a number" if math.isnan(value)
                                 else f"{value} is not a finite number")
    return value


#: ``--tank`` and ``--tank-max`` of ``rlfd assist`` and ``rlfd check`` (one definition).
TankFlag = Annotated[bool, typer.Option(
    "--tank", help="Energy tank (Ferraguti et al. 2013): stiffness rises only as far as the "
    "energy stored by the dampers allows.")]
TankMax = Annotated[float, bounded("", "--tank-max", metavar="J",
                                   help="Energy tank capacity [J].")]


#: ``--reference`` of every command that runs the controller (assist, check, practise).
ReferenceOption = Annotated[str, chosen(
    "", "--reference",
    help="Where the controller reads its schedule: 'progress' at the phase the measured "
    "handle has reached along the mean path (rate 0.5-3x the demonstrated pace, within "
    "+-35% of the duration of the clock; docs/method.md), 'clock' at the elapsed time "
    "(the paper's TNVIC).")]
#: Bounds of ``rlfd assist --patient-pace`` (x the demonstrated pace), from the table.
PACE_RANGE = (BOUNDS["--patient-pace"].lo, BOUNDS["--patient-pace"].hi)
