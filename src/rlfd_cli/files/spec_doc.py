"""docs/session-format.md's layout tables, generated from :mod:`rlfd_cli.files.spec`.

``python -m rlfd_cli.files.spec_doc`` prints the tables; ``--write FILE`` replaces the block
between the markers in FILE; ``--check FILE`` exits 1 when FILE's block differs (a test
runs that check, so the committed document always says what the code enforces).
"""

from __future__ import annotations

import sys
from pathlib import Path

from rlfd_cli.files.spec import GROUPS, Group

BEGIN = "<!-- BEGIN GENERATED: python -m rlfd_cli.files.spec_doc --write docs/session-format.md -->"
END = "<!-- END GENERATED -->"


def _cell(text: str) -> str:
    return text.replace("|", "\\|") if text else ""


def group_tables(group: Group) -> str:
    """The markdown of one group: its datasets and attributes."""
    out = [f"### `{group.where}`", "", group.doc[0].upper() + group.doc[1:] + ".", ""]
    if group.data:
        out += ["| dataset | shape | units | checked | meaning |", "|---|---|---|---|---|"]
        for d in group.data:
            tail = f"(..., {', '.join(map(str, d.tail))})" if d.tail else ""
            checks = ", ".join(x for x in ("sha256", tail, f"{d.ndim} dims" if d.ndim else "",
                                           "optional" if d.optional else "") if x)
            out.append(f"| `{d.name}` | {d.shape} | {_cell(d.units) or '-'} | {checks} | "
                       f"{_cell(d.doc)} |")
        out.append("")
    if group.attrs:
        out += ["| attribute | rule | units | required | meaning |", "|---|---|---|---|---|"]
        for a in group.attrs:
            rule = getattr(a.check, "text", "checked") if a.check else f"{a.kind} (described)"
            out.append(f"| `{a.stored}` | {_cell(rule)} | {_cell(a.units) or '-'} | "
                       f"{'yes' if a.required else ''} | {_cell(a.doc)} |")
        out.append("")
    return "\n".join(out)


def generated() -> str:
    """The whole generated block, markers included."""
    intro = ("Generated from `rlfd_cli.files.spec`, the one table the writers, the readers' "
             "checks and `inspect --verify` use. *rule*: what a reader accepts (an attribute "
             "marked *described* is documented here and checked, if at all, by the rule named "
             "in its group's description); *checked*: what a reader checks of a dataset "
             "besides its `sha256`. Attributes named `*_json` hold JSON text.")
    body = "\n".join(group_tables(g) for g in GROUPS)
    return f"{BEGIN}\n\n{intro}\n\n{body}\n{END}"


def replace_block(document: str) -> str:
    """``document`` with its generated block replaced (ValueError when it has none)."""
    start, end = document.find(BEGIN), document.find(END)
    if start < 0 or end < start:
        raise ValueError("the document has no generated block (its markers are missing)")
    return document[:start] + generated() + document[end + len(END):]


def main(argv: list[str]) -> int:
    if not argv:
        print(generated())
        return 0
    if len(argv) != 2 or argv[0] not in ("--write", "--check"):
        print("usage: python -m rlfd_cli.files.spec_doc [--write FILE | --check FILE]",
              file=sys.stderr)
        return 2
    path = Path(argv[1])
    current = path.read_text(encoding="utf-8")
    wanted = replace_block(current)
    if argv[0] == "--check":
        return 0 if wanted == current else 1
    path.write_text(wanted, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
