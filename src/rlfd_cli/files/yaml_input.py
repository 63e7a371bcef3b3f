"""Strict, safe loading of small YAML documents (profiles, task files) with line numbers.

Only plain data is accepted: ``yaml.SafeLoader`` (no Python objects), no explicit tags, no
anchors or aliases (which also rules out "billion laughs" expansion), no duplicate keys, a
size limit, a nesting limit, strict UTF-8. Scalars resolve as in YAML 1.2's core schema, not
1.1's: ``010`` is not octal 8, ``1:30`` is not 90, ``yes`` is not a boolean, and ``1e-2`` is a
number. Validation errors from pydantic are reported as ``FILE:LINE: field: what is wrong``.
"""

from __future__ import annotations

import contextlib
import re
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ValidationError

from rlfd_cli.errors import InputError
from rlfd_cli.files.identity import register_input
from rlfd_cli.identifiers import ID_PATTERN, PLAIN_TEXT

#: Profiles and task files are a few hundred bytes; anything this big is not one.
MAX_YAML_BYTES = 64 * 1024
#: Task files nest 3 levels; PyYAML's parser slows down badly on deep flow nesting.
MAX_FLOW_DEPTH = 32
#: At most this many problems are listed for one file.
MAX_MESSAGES = 10

Model = TypeVar("Model", bound=BaseModel)
Location = tuple[str | int, ...]


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader that refuses duplicate mapping keys."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: dict[Any, int] = {}
        for key_node, _ in node.value:
            if not isinstance(key_node, yaml.ScalarNode):
                raise yaml.constructor.ConstructorError(
                    None, None, "mapping keys must be plain names", key_node.start_mark)
            key = self.construct_object(key_node, deep=True)
            line = key_node.start_mark.line + 1
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r} (first on line {seen[key]})",
                    key_node.start_mark,
                )
            seen[key] = line
        return super().construct_mapping(node, deep=deep)


# YAML 1.2 core schema for implicit scalars (PyYAML implements YAML 1.1's).
_BOOL, _INT, _FLOAT = ("tag:yaml.org,2002:bool", "tag:yaml.org,2002:int",
                       "tag:yaml.org,2002:float")
_StrictLoader.yaml_implicit_resolvers = {
    first: [(tag, rx) for tag, rx in resolvers if tag not in (_BOOL, _INT, _FLOAT)]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
_StrictLoader.add_implicit_resolver(
    _BOOL, re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"), list("tTfF"))
_StrictLoader.add_implicit_resolver(
    _INT, re.compile(r"^[-+]?(?:0|[1-9][0-9]*)$"), list("-+0123456789"))
_StrictLoader.add_implicit_resolver(
    _FLOAT, re.compile(r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
                       r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$"),
    list("-+0123456789."))


def _check_flow_depth(text: str, path: Path) -> None:
    """Refuse deeply nested flow collections ([[[...]]]) before PyYAML parses them."""
    depth = line = 0
    quote = ""
    comment = False
    for char in text:
        if char == "\n":
            line += 1
            comment = False
        elif comment:
            continue
        elif quote:
            if char == quote:
                quote = ""
        elif char in "\"'":
            quote = char
        elif char == "#":
            comment = True
        elif char in "[{":
            depth += 1
            if depth > MAX_FLOW_DEPTH:
                raise InputError(f"malformed YAML: nested more than {MAX_FLOW_DEPTH} levels "
                                 "deep", path=path, line=line + 1)
        elif char in "]}":
            depth = max(depth - 1, 0)


def read_text(path: Path, *, max_bytes: int, what: str) -> str:
    """The file's text, refusing missing, oversized, binary and non-UTF-8 files."""
    register_input(path)
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise InputError(f"{what} file not found", path=path) from None
    except OSError as exc:
        raise InputError(f"cannot read {what} file: {exc.strerror}", path=path) from None
    if not path.is_file():
        raise InputError(f"not a regular file (expected a {what} file)", path=path)
    if size > max_bytes:
        raise InputError(
            f"{size} bytes is too large for a {what} file (limit {max_bytes})", path=path
        )
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read {what} file: {exc.strerror}", path=path) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise InputError(f"not valid UTF-8 (byte {exc.start})", path=path, line=line) from None
    if "\x00" in text:
        raise InputError("contains NUL bytes: not a text file", path=path)
    return text


def _check_events(text: str, path: Path) -> None:
    """Refuse anchors, aliases and explicit tags before anything is constructed."""
    for event in yaml.parse(text, Loader=yaml.SafeLoader):
        line = event.start_mark.line + 1
        if isinstance(event, yaml.AliasEvent):
            raise InputError(
                f"YAML aliases (*{event.anchor}) are not allowed", path=path, line=line
            )
        anchor = getattr(event, "anchor", None)
        if anchor is not None:
            raise InputError(f"YAML anchors (&{anchor}) are not allowed", path=path, line=line)
        tag = getattr(event, "tag", None)  # None unless the document wrote a tag
        if tag is not None:
            raise InputError(f"YAML tags ({tag}) are not allowed", path=path, line=line)


def _key_lines(node: yaml.Node, prefix: Location, out: dict[Location, int]) -> None:
    """Map every location (key path) in the document to its 1-based line."""
    out.setdefault(prefix, node.start_mark.line + 1)
    if isinstance(node, yaml.MappingNode):
        for key_node, value_node in node.value:
            key = key_node.value
            line = key_node.start_mark.line + 1
            out[(*prefix, key)] = line
            if key_node.tag.endswith(":int"):  # pydantic reports `1:` as the int 1
                with contextlib.suppress(ValueError):
                    out[(*prefix, int(key))] = line
            _key_lines(value_node, (*prefix, key), out)
    elif isinstance(node, yaml.SequenceNode):
        for index, item in enumerate(node.value):
            out[(*prefix, index)] = item.start_mark.line + 1
            _key_lines(item, (*prefix, index), out)


def load_mapping(path: Path, *, what: str) -> tuple[str, dict[str, Any], dict[Location, int]]:
    """Read ``path`` as one YAML mapping: (text, data, line of each key path)."""
    text = read_text(path, max_bytes=MAX_YAML_BYTES, what=what)
    return parse_mapping(text, path, what=what)


def parse_mapping(text: str, path: Path | str, *, what: str,
                  ) -> tuple[str, dict[str, Any], dict[Location, int]]:
    """Parse YAML text as one mapping with the same rules as :func:`load_mapping`."""
    path = Path(path)
    try:
        _check_flow_depth(text, path)
        _check_events(text, path)
        loader = _StrictLoader(text)
        try:
            node = loader.get_single_node()
            data = None if node is None else loader.construct_document(node)
        finally:
            loader.dispose()
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = None if mark is None else mark.line + 1
        problem = exc.problem or exc.context or "malformed YAML"
        raise InputError(f"malformed YAML: {problem}", path=path, line=line) from None
    except yaml.YAMLError as exc:
        raise InputError(f"malformed YAML: {exc}", path=path) from None
    except RecursionError:
        raise InputError("malformed YAML: nested too deeply", path=path) from None
    if not isinstance(data, dict) or node is None:
        raise InputError(f"expected a YAML mapping of {what} fields", path=path, line=1)
    lines: dict[Location, int] = {}
    _key_lines(node, (), lines)
    return text, data, lines



_FRIENDLY = {
    "extra_forbidden": "unknown field",
    "missing": "required field is missing",
}
_PATTERN_MESSAGES = {
    ID_PATTERN: "must contain only letters, digits, '-' and '_' (1 to 64)",
    PLAIN_TEXT: "must not contain control characters",
}
#: Fields where a pattern mismatch also gets a hint about why.
_PATTERN_HINTS = {"patient_id": " (a pseudonymous code, never a name)"}
_SHOW = 60


def _shorten(text: str) -> str:
    return text if len(text) <= _SHOW else text[: _SHOW - 3] + "..."


def validation_messages(
    exc: ValidationError, path: Path, lines: dict[Location, int]
) -> list[str]:
    """One ``FILE:LINE: field: what is wrong`` line per pydantic error."""
    messages = []
    for error in exc.errors(include_url=False):
        loc = tuple(error["loc"])
        line = None
        for cut in range(len(loc), -1, -1):  # the deepest location the document has
            line = lines.get(loc[:cut])
            if line is not None:
                break
        field = _shorten(".".join(str(part) for part in loc) or "(document)")
        msg = _FRIENDLY.get(error["type"], error["msg"])
        if error["type"] == "string_pattern_mismatch":
            msg = _PATTERN_MESSAGES.get(str(error.get("ctx", {}).get("pattern")), msg)
            msg += _PATTERN_HINTS.get(str(loc[-1]) if loc else "", "")
        value = error.get("input")
        if error["type"] == "string_type" and isinstance(value, int | float | bool):
            # YAML read the text as a number or boolean (0001 as 1.0): what it shows was
            # not what was written, so say how to write text instead
            msg += (" (YAML read it as a number or true/false: put the text in quotes, "
                    f'{loc[-1] if loc else "field"}: "...")')
        elif error["type"] not in ("missing", "extra_forbidden") and isinstance(
            value, str | int | float | bool
        ):
            msg += f" (got {_shorten(repr(value))})"
        messages.append(f"{path}:{line or 1}: {field}: {msg}")
    if len(messages) > MAX_MESSAGES:
        more = len(messages) - MAX_MESSAGES
        messages = [*messages[:MAX_MESSAGES], f"{path}: ... and {more} more problem(s)"]
    return messages


def validate(model: type[Model], data: dict[str, Any], path: Path,
             lines: dict[Location, int]) -> Model:
    """``model.model_validate(data)``, errors re-raised as one InputError (all lines)."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        messages = validation_messages(exc, path, lines)
        error = InputError("\n".join(messages))
        error.messages = messages  # type: ignore[attr-defined]
        raise error from None


#: Snapshots already validated, by (model, text, what), for frozen models only: a session
#: stores the same task and profile texts in several places (each trial's layout, each
#: model's profile) and the sessions of a batch share them, so each text is parsed and
#: validated once per process. The result does not depend on ``source`` (it only names the
#: text in errors, and a text that fails is never kept). At most SNAPSHOT_CACHE entries.
_SNAPSHOTS: dict[tuple[type[BaseModel], str, str], BaseModel] = {}
SNAPSHOT_CACHE = 64


def validate_text(model: type[Model], text: str, source: str, *, what: str) -> Model:
    """Parse and validate a stored YAML snapshot (same rules as a file); ``source`` names it
    in messages, e.g. ``session.h5:/task/yaml``."""
    key = (model, text, what)
    frozen = bool(model.model_config.get("frozen"))
    if frozen and key in _SNAPSHOTS:
        return _SNAPSHOTS[key]  # type: ignore[return-value]  # stored for this model
    _, data, lines = parse_mapping(text, source, what=what)
    try:
        result = validate(model, data, Path(source), lines)
    except InputError as exc:  # a stored snapshot: its first problem, on one line
        messages = getattr(exc, "messages", [str(exc)])
        more = f" (and {len(messages) - 1} more problem(s))" if len(messages) > 1 else ""
        raise InputError(messages[0] + more) from None
    if frozen:
        if len(_SNAPSHOTS) >= SNAPSHOT_CACHE:
            del _SNAPSHOTS[next(iter(_SNAPSHOTS))]  # the oldest
        _SNAPSHOTS[key] = result
    return result
