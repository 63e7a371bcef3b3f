"""The rules an attribute's value may obey (type and range), and the check that applies a
table of them; the tables, per kind of group, are in :mod:`rlfd_cli.files.spec`.

Readers check a group's attributes against its schema before anyone uses them, so an odd but
sealed value (a JSON attribute of the wrong type, an audit entry missing a field, f_max 1e308,
a huge run index) is an integrity error naming the file and the item, never a crash deep in a
report. Keys not listed are allowed (newer writers may add some); listed keys must be valid,
and ``required`` ones present.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from rlfd_cli.errors import IntegrityError

Check = Callable[[Any], bool]

SEED_MAX = 2**63 - 1  # what an HDF5 int64 attribute holds (options bound new seeds lower)
INDEX_MAX = 10**9
COUNT_MAX = 10**9


class Rule:
    """A check of one value that can say what it accepts (the format document's rule)."""

    def __init__(self, check: Callable[[Any], bool], text: str) -> None:
        self._check = check
        self.text = text

    def __call__(self, value: Any) -> bool:
        return self._check(value)

    def __repr__(self) -> str:
        return self.text


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_real(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _g(x: float) -> str:
    if abs(x) >= 1e6 and float(x).is_integer() and x == 10 ** round(math.log10(abs(x))):
        return f"10^{round(math.log10(abs(x)))}"
    return f"{x:g}"


text = Rule(lambda v: isinstance(v, str), "text")
boolean = Rule(lambda v: isinstance(v, bool), "bool")


def integer(low: int, high: int) -> Rule:
    return Rule(lambda v: _is_int(v) and low <= v <= high,
                f"int in [{_g(low)}, {'2^63 - 1' if high == 2**63 - 1 else _g(high)}]")


def real(low: float, high: float, *, nan: bool = False) -> Rule:
    def check(v: Any) -> bool:
        if not _is_real(v):
            return False
        if math.isnan(v):
            return nan
        return low <= v <= high
    bounds = "> 0" if low == 1e-300 else f"in [{_g(low)}, {_g(high)}]"
    return Rule(check, f"number {bounds}" + (" or NaN" if nan else ""))


def one_of(*values: str) -> Rule:
    return Rule(lambda v: isinstance(v, str) and v in values,
                "one of " + ", ".join(f"`{v}`" for v in values))


def list_of(item: Check, length: int | None = None) -> Rule:
    return Rule(lambda v: (isinstance(v, list) and (length is None or len(v) == length)
                           and all(item(x) for x in v)),
                f"list of {length or ''}{' ' if length else ''}{getattr(item, 'text', '?')}")


def dict_of(value: Check) -> Rule:
    return Rule(lambda v: isinstance(v, dict) and all(
        isinstance(k, str) and value(x) for k, x in v.items()),
        f"object of {getattr(value, 'text', '?')}")


anything_json = Rule(lambda v: isinstance(v, dict), "JSON object")
event = Rule(lambda v: isinstance(v, dict) and isinstance(v.get("kind"), str),
             "object with a `kind`")


POSITIVE = real(1e-300, 1e300)
SEED = integer(0, SEED_MAX)
INDEX = integer(0, INDEX_MAX)
COUNT = integer(0, COUNT_MAX)
DISTANCE = real(0.0, 1e6, nan=True)

#: A run over the robot link (docs/robot-link.md): stored as link_json. Units: ticks and the
#: datagram counts are counts; max_period_s, the period_p*_s percentiles, late_threshold_s
#: and timeout_s are s; late_ticks counts ticks whose period exceeded late_threshold_s.
LINK = {"backend": text, "ticks": COUNT, "late_ticks": COUNT, "late_threshold_s": POSITIVE,
        "timeout_s": POSITIVE, "max_period_s": real(0.0, 1e7), "dropped": COUNT,
        "duplicated": COUNT, "reordered": COUNT, "corrupt": COUNT, "foreign": COUNT,
        "period_p50_s": real(0.0, 1e7), "period_p99_s": real(0.0, 1e7),
        "period_p999_s": real(0.0, 1e7)}


def _link_record(v: Any) -> bool:
    return isinstance(v, dict) and all(key not in v or _safe(check, v[key])
                                       for key, check in LINK.items())


#: A link_json attribute: a dict whose listed keys hold valid values (see LINK).
link_record = Rule(_link_record, "link record (LINK, docs/robot-link.md)")


#: Why a run ended: the controller's checks, and the link's watchdog (rlfd_cli.robot.udp).
STOP_REASONS = ("none", "force_trip", "force_missing", "command_outside_workspace",
                "link_lost", "robot_estop", "robot_fault", "robot_watchdog",
                "position_outside_workspace")


def check_attrs(attrs: dict[str, Any], schema: dict[str, Check], where: str, path: str,
                required: tuple[str, ...] = ()) -> None:
    """Raise IntegrityError naming ``where`` and the key when an attribute is invalid."""
    for key in required:
        if key not in attrs:
            raise IntegrityError(f"{where} has no attribute {key!r}", path=path)
    for key, check in schema.items():
        if key in attrs and not _safe(check, attrs[key]):
            raise IntegrityError(f"attribute {key!r} of {where} holds an invalid value "
                                 f"({_shown(attrs[key])})", path=path)


def _safe(check: Check, value: Any) -> bool:
    try:
        return bool(check(value))
    except Exception:
        return False


def _shown(value: Any) -> str:
    text_ = repr(value)
    return text_ if len(text_) <= 60 else text_[:57] + "..."
