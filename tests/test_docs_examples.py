"""The docs agree with the tool (issue 22 item 9): every example command of README.md and
docs/ runs as written, and their exit codes and units are the code's.

Examples are the fenced blocks whose info string holds the word ``example`` (```` ```sh
example ````; GitHub still highlights them as sh). They are read from the markdown here, so
a doc edit is tested as it is written. Each block runs in a fresh folder holding *copies* of
profiles/, sample_data/ and docs/examples/ (so the tracked files cannot change, and that is
checked), one command after another, in-process (``conftest.run_cli``) except a
background ``&`` command, which gets its own process. A command line that --help shows
too (the demo's) runs once for both tests (``conftest.SharedRuns``). The blocks use a small
shell subset, and anything else fails the test rather than being skipped:

- ``NAME=value`` and ``$NAME``/``${NAME}``; ``for X in a b c; do`` ... ``done``;
- ``cp SRC DST`` and ``mkdir -p DIR``; ``cmd1 && cmd2``; a trailing ``\\`` continues a line;
- ``# comments``. A comment holding ``[exit N]`` (or ``[exit N or M]``) names the exit codes
  the command may give; without one it must exit 0;
- the install and test steps of the set-up block (``python3 -m venv``, ``. .venv/...``,
  ``pip install``, ``pytest``) are not run here: .ci/run runs them on a clean checkout.
"""

from __future__ import annotations

import hashlib
import re
import shlex
import shutil
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest

from conftest import run_cli

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
#: Steps of the set-up block that install or test rather than use rlfd (run by .ci/run).
SETUP_STEPS = ("python3 -m venv ", ". .venv/bin/activate", "pip install ", "pytest")
#: The tracked folders the examples read (copied into each block's folder).
EXAMPLE_FILES = ("profiles", "sample_data", "docs/examples")
#: Shell syntax the examples may not use (each would be a word of its own).
OPERATORS = {"|", ";", "<", ">", ">>", "2>", "&>", "||"}


@dataclass(frozen=True)
class Block:
    """One fenced block: its file, first line number (1-based), info words and lines."""

    path: Path
    line: int
    info: tuple[str, ...]
    lines: tuple[str, ...]

    @property
    def name(self) -> str:
        return f"{self.path.relative_to(ROOT)}:{self.line}"


def fenced_blocks(path: Path) -> list[Block]:
    """Every ``` fenced block of a markdown file."""
    blocks, inside, start, info, body = [], False, 0, (), []
    for number, text in enumerate(path.read_text("utf-8").splitlines(), 1):
        if text.startswith("```"):
            if inside:
                blocks.append(Block(path, start, info, tuple(body)))
                inside = False
            else:
                inside, start, info, body = True, number, tuple(text[3:].split()), []
        elif inside:
            body.append(text)
    assert not inside, f"{path}: unclosed fenced block from line {start}"
    return blocks


def example_blocks() -> list[Block]:
    return [b for doc in DOCS for b in fenced_blocks(doc) if "example" in b.info]


def logical_lines(block: Block) -> list[tuple[str, str]]:
    """(command, comment) per logical line: continuations joined, comments split off."""
    out, pending = [], ""
    for text in block.lines:
        joined = pending + text
        if joined.rstrip().endswith("\\"):
            pending = joined.rstrip()[:-1] + " "
            continue
        pending = ""
        command, comment = _split_comment(joined)
        if command.strip() or comment.strip():
            out.append((command.strip(), comment.strip()))
    assert not pending, f"{block.name}: a line ends in a continuation"
    return out


def _split_comment(text: str) -> tuple[str, str]:
    """Split at the first ``#`` outside quotes that starts a word."""
    quote = None
    for i, ch in enumerate(text):
        if quote:
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or text[i - 1].isspace()):
            return text[:i], text[i + 1:]
    return text, ""


def allowed_codes(comment: str) -> set[int]:
    found = re.search(r"\[exit (\d+(?: or \d+)*)\]", comment)
    return {0} if found is None else {int(c) for c in found.group(1).split(" or ")}


class Shell:
    """Runs an example block's commands in ``cwd`` (the subset the module docstring lists)."""

    def __init__(self, cwd: Path, block: Block,
                 runner: Callable[..., subprocess.CompletedProcess] | None = None) -> None:
        self.cwd, self.block, self.names = cwd, block, {}
        self.runner = runner or run_cli
        self.background: list[subprocess.Popen] = []
        self.ran: list[str] = []

    def expand(self, text: str) -> str:
        def value(match: re.Match) -> str:
            name = match.group(1) or match.group(2)
            assert name in self.names, f"{self.block.name}: ${name} is not set"
            return self.names[name]

        return re.sub(r"\$\{(\w+)\}|\$(\w+)", value, text)

    def run_block(self) -> None:
        lines = logical_lines(self.block)
        i = 0
        while i < len(lines):
            command, comment = lines[i]
            loop = re.fullmatch(r"for (\w+) in (.+); do", command)
            if loop:
                end = next(j for j in range(i + 1, len(lines)) if lines[j][0] == "done")
                for word in shlex.split(self.expand(loop.group(2))):
                    self.names[loop.group(1)] = word
                    for inner, inner_comment in lines[i + 1:end]:
                        self.run_line(inner, inner_comment)
                i = end + 1
                continue
            self.run_line(command, comment)
            i += 1

    def run_line(self, command: str, comment: str) -> None:
        if not command:
            return
        assign = re.fullmatch(r"(\w+)=(\S+)", command)
        if assign:
            self.names[assign.group(1)] = self.expand(assign.group(2))
            return
        for step in command.split(" && "):
            self.run_step(step.strip(), comment)

    def run_step(self, step: str, comment: str) -> None:
        if step.startswith(SETUP_STEPS):
            return
        background = step.endswith(" &")
        words = shlex.split(self.expand(step.removesuffix(" &")))
        assert not set(words) & OPERATORS and "`" not in step, f"{step}: unsupported syntax"
        where = f"{self.block.name}: {step}"
        if words[:2] == ["mkdir", "-p"]:
            for folder in words[2:]:
                (self.cwd / folder).mkdir(parents=True, exist_ok=True)
            return
        if words[0] == "cp" and len(words) == 3:
            shutil.copyfile(self.cwd / words[1], self.cwd / words[2])
            return
        assert words[0] == "rlfd", f"{where}: not a command these examples may use"
        self.ran.append(" ".join(words))
        if background:
            self.start(words[1:], where)
            return
        done = self.runner(*words[1:], cwd=self.cwd)
        assert done.returncode in allowed_codes(comment), (
            where, done.returncode, done.stdout[-1500:], done.stderr[-2500:])

    def start(self, args: list[str], where: str) -> None:
        """A background rlfd (the robot emulator) in its own process, up before the next
        command: it prints its address once it listens."""
        proc = subprocess.Popen([sys.executable, "-m", "rlfd_cli", *args], cwd=self.cwd,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                stdin=subprocess.DEVNULL)
        self.background.append(proc)
        first = proc.stdout.readline() if proc.stdout else ""
        assert proc.poll() is None, f"{where}: exited at once: {first}"

    def close(self) -> None:
        for proc in self.background:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def tracked_snapshot() -> dict[str, str]:
    out = {}
    for folder in EXAMPLE_FILES:
        for path in sorted((ROOT / folder).rglob("*")):
            if path.is_file():
                out[str(path.relative_to(ROOT))] = hashlib.sha256(path.read_bytes()).hexdigest()
    return out


def is_slow(block: Block) -> bool:
    """A block that simulates more than one short command (record, check, assist, demo...)."""
    heavy = ("record", "check", "assist", "practise", "demo", "fit", "report", "replay",
             "robot-emulator")
    commands = [c for c, _ in logical_lines(block) if c.startswith("rlfd ") or "&& rlfd" in c]
    return any(c.split("rlfd ", 1)[1].split()[0] in heavy for c in commands)


def _params():
    out = []
    for block in example_blocks():
        marks = [pytest.mark.slow] if is_slow(block) else []
        out.append(pytest.param(block, id=block.name, marks=marks))
    return out


# -- every example runs ----------------------------------------------------------------------------
@pytest.mark.parametrize("block", _params())
def test_the_example_block_runs_as_written(block, tmp_path, shared_runs):
    for folder in EXAMPLE_FILES:
        shutil.copytree(ROOT / folder, tmp_path / folder)
    before = tracked_snapshot()
    shell = Shell(tmp_path, block, shared_runs)
    try:
        shell.run_block()
    finally:
        shell.close()
    assert shell.ran, f"{block.name}: an example block with no rlfd command"
    assert tracked_snapshot() == before


def test_every_block_with_an_rlfd_command_is_an_example():
    """A block that shows an rlfd command is marked ``example`` and so runs above; a block
    with none (a table, a file's layout) needs no mark."""
    unmarked = [b.name for doc in DOCS for b in fenced_blocks(doc) if "example" not in b.info
                and any(re.search(r"(^|&& )rlfd ", line.strip()) for line in b.lines)]
    assert unmarked == []


def test_the_examples_cover_every_command_the_docs_name():
    """Each rlfd subcommand that the README's workflow names has an example that runs it."""
    ran = {c.split("rlfd ", 1)[1].split()[0] for b in example_blocks()
           for c, _ in logical_lines(b) if "rlfd " in c}
    from rlfd_cli.cli import EXAMPLES

    commands = {name.split()[0] for name in EXAMPLES}
    assert commands <= ran | {"demo"} and "demo" in ran, commands - ran


def test_the_runner_refuses_what_it_cannot_run(tmp_path):
    block = Block(ROOT / "README.md", 1, ("sh", "example"), ("ls sample_data",))
    with pytest.raises(AssertionError, match="not a command"):
        Shell(tmp_path, block).run_block()
    block = Block(ROOT / "README.md", 1, ("sh", "example"), ("rlfd inspect $S",))
    with pytest.raises(AssertionError, match=r"\$S is not set"):
        Shell(tmp_path, block).run_block()


def test_the_runner_checks_exit_codes(tmp_path):
    block = Block(ROOT / "README.md", 1, ("sh", "example"), ("rlfd inspect nope.h5",))
    with pytest.raises(AssertionError):
        Shell(tmp_path, block).run_block()
    block = Block(ROOT / "README.md", 1, ("sh", "example"),
                  ("rlfd inspect nope.h5    # [exit 2]",))
    Shell(tmp_path, block).run_block()


# -- exit codes and units in the docs are the code's ----------------------------------------------
#: Words one of which the text around "exit N" must hold, per code whose meaning depends on
#: the command (the code's own table: errors.ExitCode and its comments).
EXIT_WORDS = {7: ("stop", "link", "robot", "final position"),
              8: ("check", "gate", "refuse"),
              9: ("wall", "collid", "touch")}
EXIT_MENTION = re.compile(r"\bexit(?: code)?(?:s)?(?: is)? (\d+)((?:(?:,| or| and|, else)"
                          r" \d+)*)")


def exit_mentions(text: str) -> list[tuple[int, str]]:
    """(code, the text around it) for every "exit N" (and "exit 0, else 8", "exit 2 or 3")."""
    out = []
    for match in EXIT_MENTION.finditer(text):
        codes = [match.group(1), *re.findall(r"\d+", match.group(2))]
        around = text[max(0, match.start() - 160):match.end() + 80].lower()
        out.extend((int(code), around) for code in codes)
    return out


def help_texts() -> dict[str, str]:
    from rlfd_cli.cli import EXAMPLES

    names = [*EXAMPLES, "replay", "robot-emulator"]
    return {name: run_cli(*name.split(), "--help").stdout for name in names}


def test_every_exit_code_the_docs_and_help_name_is_the_codes_and_means_it():
    from rlfd_cli.errors import ExitCode

    texts = {str(doc.relative_to(ROOT)): doc.read_text("utf-8") for doc in DOCS}
    texts.update({f"rlfd {name} --help": text for name, text in help_texts().items()})
    wrong = []
    for where, text in texts.items():
        flat = " ".join(text.split())
        for code, around in exit_mentions(flat):
            if code not in set(ExitCode):
                wrong.append((where, code, "no such exit code", around))
            elif code in EXIT_WORDS and not any(w in around for w in EXIT_WORDS[code]):
                wrong.append((where, code, f"not said of {EXIT_WORDS[code]}", around))
    assert wrong == []


def test_the_mention_finder_reads_the_forms_the_docs_use():
    assert [c for c, _ in exit_mentions("(exit 0, else 8: fails) exit 2 or 3")] == [0, 8, 2, 3]
    assert [c for c, _ in exit_mentions("The exit code is 7 when")] == [7]
    # the old json-output.md row (exit 7 for a failed check) is caught
    assert not any(w in exit_mentions("`passed` ... max_collision_probability (exit 0, else 7)")
                   [1][1] for w in EXIT_WORDS[7])


def test_the_readme_exit_table_is_the_codes_table():
    from rlfd_cli.errors import ExitCode

    table = (ROOT / "README.md").read_text("utf-8").split("## Exit codes")[1].split("\n## ")[0]
    rows = [int(m) for m in re.findall(r"^\| (\d+) \|", table, flags=re.M)]
    assert rows == sorted(int(c) for c in ExitCode)


@pytest.mark.slow
def test_check_help_says_the_clearance_units_its_output_and_json_use(tmp_path):
    """--help: m in --json and the session, shown in mm; the text output is in mm and the
    JSON's clearances are the same numbers in m."""
    import json

    shown = " ".join(run_cli("check", "--help").stdout.split())
    assert "clearance percentiles (m in --json and the session, shown in mm)" in shown
    session = tmp_path / "S.h5"
    shutil.copyfile(ROOT / "sample_data" / "session.h5", session)
    text = run_cli("check", session, "--runs", "12", "--seed", "3", "--workers", "1")
    assert text.returncode in (0, 8), text.stderr
    line = next(ln for ln in text.stdout.splitlines() if ln.strip().startswith("clearance"))
    p0_mm = float(re.search(r"p0 (-?[\d.]+) mm", line).group(1))
    doc = json.loads(run_cli("check", session, "--runs", "12", "--seed", "3", "--workers", "1",
                             "--json").stdout)
    assert doc["min_clearance_m"]["p0"] * 1000 == pytest.approx(p0_mm, abs=0.006)
