"""Adversarial files through the CLI: damaged sessions, hostile YAML, malformed CSVs.

Issue "Hardening", part 2. Complements ``test_bad_inputs.py`` (cases repeating one of its
inputs say so in ``overlaps`` and are not counted as new). Every case builds its own folder
(from one real session made by ``rlfd record/fit/assist``), runs the CLI there in one
process of its own and, for a refused input, requires:

* the documented exit code (2 invalid input, 4 integrity, 5 I/O failure; ``rlfd report``
  reports a session it cannot read with 6, listing the error on stdout);
* a short message on stderr (few lines, none longer than :data:`MAX_LINE` characters) naming
  the file and what is wrong; no traceback, no "internal error", no raw Python exception name;
* no file in the folder changed or created: bytes, mtime, mode, symlinks (writers' lock files
  ``.<session>.lock`` are the documented exception);
* bounded time and memory: each process runs under ``RLIMIT_AS`` (1.5 GiB for a fresh one)
  with a timeout (60 s; 5 s for the three small inputs that were seen to hang); durations and
  peak RSS are kept.

Some cases need the OS to refuse things: permission cases run the CLI without
CAP_DAC_OVERRIDE/CAP_DAC_READ_SEARCH/CAP_FOWNER when the tests run as root (so mode bits apply
to root too); a full disk is simulated with ``RLIMIT_FSIZE`` just above the session's size and
SIGXFSZ ignored, so writes fail with EFBIG.

A few inputs are deliberately *accepted* (``kind="ok"``): CSVs with CRLF line endings or a
UTF-8 BOM (what Excel on Windows writes), scientific notation and explicit signs, columns in
another order or upper case; profiles with a BOM or CRLF. Those check that the stored data are
right. Cases that reveal a bug are strict xfails whose reason says expected vs actual.

Each case's process is forked from the test process (:func:`run_forked`: its own pid, session,
limits and descriptors, the state of a fresh ``python -m rlfd_cli``, but no interpreter start-up
and imports, which cost about a second each), one after the other from one module fixture;
the 10-million-row CSV, whose peak RSS is judged, is a separate test on a session-scoped
generated file, run as ``python -m rlfd_cli`` itself (:func:`run_limited`).
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import gzip
import hashlib
import os
import re
import resource
import shutil
import signal
import stat
import struct
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np
import pytest

from conftest import VALID_PROFILE, _import_all, flip_byte
from rlfd_cli.files.hdf5_data import STRING
from rlfd_cli.files.sealing import array_digest, seal, text_digest

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
PAPER_PROFILE = REPO / "profiles" / "paper.yaml"
TWO_GAPS = REPO / "sample_data" / "task_two_gaps.yaml"

AS_LIMIT = 1536 * 2**20  # RLIMIT_AS of every CLI run: a memory blow-up fails the case
TIMEOUT = 60.0  # s, default bound of one CLI run
QUICK = 10.0  # s, bound where the input is small (FIFOs, sparse files)
HANG = 5.0  # s, bound for the small inputs seen to hang (strict xfails)
MAX_LINE = 400  # characters: longer message lines are not "short"
IS_ROOT = os.geteuid() == 0

MiB = 2**20

# -- running the CLI under limits ---------------------------------------------------------------
_LIBC = ctypes.CDLL(None, use_errno=True)
_PR_CAPBSET_DROP = 24
_DAC_CAPS = (1, 2, 3)  # CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH, CAP_FOWNER


def _has_capability(bit: int) -> bool:
    with contextlib.suppress(OSError):
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("CapEff:"):
                return bool(int(line.split()[1], 16) >> bit & 1)
    return False


#: Root can make mode bits apply to its children only by dropping capabilities (CAP_SETPCAP).
CAN_ENFORCE_PERMISSIONS = not IS_ROOT or _has_capability(8)


@dataclass
class Result:
    returncode: int
    stdout: str
    stderr: str
    seconds: float
    max_rss_mb: float
    timed_out: bool


def _preexec(fsize: int | None, drop_caps: bool,
             as_limit: int = AS_LIMIT) -> Callable[[], None]:
    hard = resource.getrlimit(resource.RLIMIT_AS)[1]
    limit = as_limit if hard == resource.RLIM_INFINITY else min(as_limit, hard)

    def preexec() -> None:  # runs in the child between fork and exec: keep it minimal
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
        if fsize is not None:
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit: EFBIG
            resource.setrlimit(resource.RLIMIT_FSIZE, (fsize, fsize))
        if drop_caps and IS_ROOT:
            for cap in _DAC_CAPS:
                _LIBC.prctl(_PR_CAPBSET_DROP, cap, 0, 0, 0)

    return preexec


def run_limited(
    argv: list[str],
    cwd: Path,
    *,
    timeout: float = TIMEOUT,
    fsize: int | None = None,
    drop_caps: bool = False,
    env_extra: dict[str, str] | None = None,
) -> Result:
    """``python -m rlfd_cli ARGV`` in ``cwd`` under RLIMIT_AS (and optionally RLIMIT_FSIZE
    or without DAC capabilities); killed after ``timeout`` s. Peak RSS from wait4."""
    env = {k: v for k, v in os.environ.items() if k != "RLFD_DEBUG"}
    env["MPLBACKEND"] = "Agg"
    env.update(env_extra or {})
    start = time.monotonic()
    proc = subprocess.Popen(
        [sys.executable, "-m", "rlfd_cli", *argv],
        cwd=cwd,
        env=env,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
        preexec_fn=_preexec(fsize, drop_caps),
    )
    streams: dict[str, bytes] = {}

    def drain(name: str, stream) -> None:
        streams[name] = stream.read()
        stream.close()

    readers = [
        threading.Thread(target=drain, args=("out", proc.stdout)),
        threading.Thread(target=drain, args=("err", proc.stderr)),
    ]
    for reader in readers:
        reader.start()
    timed_out = False
    while True:
        pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
        if pid:
            break
        if time.monotonic() - start > timeout:
            timed_out = True
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            pid, status, usage = os.wait4(proc.pid, 0)
            break
        time.sleep(0.01)
    seconds = time.monotonic() - start
    proc.returncode = os.waitstatus_to_exitcode(status)  # reaped here, not by Popen
    for reader in readers:
        reader.join(timeout=10)
    return Result(
        proc.returncode,
        streams.get("out", b"").decode("utf-8", "replace"),
        streams.get("err", b"").decode("utf-8", "replace"),
        seconds,
        usage.ru_maxrss / 1024,
        timed_out,
    )


#: A fresh ``python -m rlfd_cli inspect --verify`` peaks at about 190 MB of address space
#: here; a forked child starts with this process's, so it gets the headroom a fresh one has.
FORK_HEADROOM = AS_LIMIT - 256 * MiB


@functools.cache
def _fresh_stdio(env: tuple[tuple[str, str], ...]) -> list[tuple[str, str]]:
    """(encoding, errors) of stdin, stdout and stderr of a fresh interpreter on pipes."""
    done = subprocess.run(
        [sys.executable, "-c", "import sys; print(*(f'{s.encoding} {s.errors}' for s in "
         "(sys.stdin, sys.stdout, sys.stderr)), sep='\\n')"],
        env=dict(env), capture_output=True, text=True, stdin=subprocess.PIPE, check=True)
    return [tuple(line.split()) for line in done.stdout.splitlines()]


def _child(argv: list[str], cwd: Path, fsize: int | None, drop_caps: bool,
           env: dict[str, str], out: Path, err: Path) -> int:
    """In a forked child: become what ``python -m rlfd_cli ARGV`` would be (own session, stdin
    empty, stdout/stderr to files, the environment ``env``, the limits), then run the CLI."""
    import io

    from conftest import _as_fresh_process
    from rlfd_cli import cli

    os.setsid()
    os.dup2(os.open(os.devnull, os.O_RDONLY), 0)
    os.dup2(os.open(out, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644), 1)
    os.dup2(os.open(err, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644), 2)
    sys.stdin, sys.stdout, sys.stderr = (
        io.TextIOWrapper(io.FileIO(fd, "r" if fd == 0 else "w", closefd=False),
                         encoding=encoding, errors=errors, line_buffering=fd == 2)
        for fd, (encoding, errors) in enumerate(_fresh_stdio(tuple(sorted(env.items())))))
    os.environ.clear()
    os.environ.update(env)
    vsz = int(Path("/proc/self/statm").read_text().split()[0]) * resource.getpagesize()
    _preexec(fsize, drop_caps, as_limit=vsz + FORK_HEADROOM)()
    with _as_fresh_process(argv, cwd):
        code = cli.invoke(argv)
        import gc

        gc.collect()  # what a real exit would finalise prints its "Exception ignored" now
    sys.stdout.flush()
    sys.stderr.flush()
    return code


def run_forked(
    argv: list[str],
    cwd: Path,
    *,
    timeout: float = TIMEOUT,
    fsize: int | None = None,
    drop_caps: bool = False,
    env_extra: dict[str, str] | None = None,
) -> Result:
    """:func:`run_limited` without the interpreter's start-up and imports: the CLI runs in a
    child forked from this process (its own pid, session, limits and file descriptors, what
    a fresh process has of rlfd's state), killed after ``timeout`` s. Only call it with no
    other thread of this process at work (a fork copies just the calling thread)."""
    env = {k: v for k, v in os.environ.items() if k != "RLFD_DEBUG"}
    env["MPLBACKEND"] = "Agg"
    env.update(env_extra or {})
    out, err = cwd.parent / f".{cwd.name}.stdout", cwd.parent / f".{cwd.name}.stderr"
    _fresh_stdio(tuple(sorted(env.items())))
    _import_all()  # what the child's fresh-process reset walks, imported once out here
    sys.stdout.flush()
    sys.stderr.flush()
    start = time.monotonic()
    pid = os.fork()
    if pid == 0:  # the child never returns into pytest
        code = 1
        try:
            code = _child(argv, cwd, fsize, drop_caps, env, out, err)
        except BaseException:  # anything at all: printed on the child's stderr, exit 1
            import traceback

            with contextlib.suppress(BaseException):
                traceback.print_exc()
                sys.stderr.flush()
        finally:
            os._exit(code)
    timed_out = False
    while True:
        done, status, usage = os.wait4(pid, os.WNOHANG)
        if done:
            break
        if time.monotonic() - start > timeout:
            timed_out = True
            with contextlib.suppress(ProcessLookupError):
                os.killpg(pid, signal.SIGKILL)
            done, status, usage = os.wait4(pid, 0)
            break
        time.sleep(0.002)
    seconds = time.monotonic() - start
    texts = [path.read_bytes().decode("utf-8", "replace") if path.exists() else ""
             for path in (out, err)]
    return Result(os.waitstatus_to_exitcode(status), texts[0], texts[1], seconds,
                  usage.ru_maxrss / 1024, timed_out)


# -- folder state: bytes, mtime, mode, symlinks --------------------------------------------------
_HEAD = 1 * MiB


def _digest(path: Path, size: int) -> str:
    """sha256 of the file; for files over 32 MiB, of its first and last MiB (with size and
    mtime also compared, that still catches any rewrite)."""
    h = hashlib.sha256()
    with path.open("rb") as handle:
        if size <= 32 * MiB:
            h.update(handle.read())
        else:
            h.update(handle.read(_HEAD))
            handle.seek(size - _HEAD)
            h.update(handle.read())
    return h.hexdigest()


def _is_lock(name: str) -> bool:
    return name.startswith(".") and name.endswith(".lock")


def tree_state(folder: Path) -> dict[str, tuple]:
    """Every entry under ``folder`` but directories and writers' lock files."""
    out: dict[str, tuple] = {}

    def walk(directory: Path) -> None:
        with os.scandir(directory) as entries:
            for entry in entries:
                path = Path(entry.path)
                rel = str(path.relative_to(folder))
                if _is_lock(entry.name):
                    continue
                if entry.is_symlink():
                    out[rel] = ("link", os.readlink(path))
                    continue
                st = entry.stat(follow_symlinks=False)
                if stat.S_ISDIR(st.st_mode):
                    walk(path)
                elif stat.S_ISREG(st.st_mode):
                    try:
                        digest = _digest(path, st.st_size)
                    except PermissionError:
                        digest = "unreadable"
                    out[rel] = (
                        "file",
                        digest,
                        st.st_size,
                        st.st_mtime_ns,
                        stat.S_IMODE(st.st_mode),
                    )
                else:
                    out[rel] = ("special", stat.S_IFMT(st.st_mode), st.st_mtime_ns)

    walk(folder)
    return out


# -- the cases -----------------------------------------------------------------------------------
@dataclass
class Case:
    """One adversarial input and what the CLI must do with it.

    ``argv`` uses names relative to the case folder (the session copy is ``s.h5``). ``kind``:
    "fail" (refused as described above), "ok" (accepted; ``check`` looks at the result) or
    "custom" (no traceback, then only ``check``).
    """

    id: str
    category: str  # "sessions", "yaml" (profiles and task files), "csv"
    argv: list[str]
    fragments: list[str] = field(default_factory=list)
    code: int | tuple[int, ...] = 2
    files: dict[str, str | bytes] = field(default_factory=dict)
    session: bool = False  # copy the shared session to s.h5
    prepare: Callable[[Path], None] | None = None
    any_of: list[str] = field(default_factory=list)  # at least one must appear
    max_lines: int = 1
    kind: str = "fail"
    check: Callable[[Path, Outcome], None] | None = None
    creates: frozenset[str] = frozenset()  # files an accepted input may create
    timeout: float = TIMEOUT
    fsize: Callable[[Path], int] | None = None
    drop_caps: bool = False
    overlaps: str | None = None  # id of the test_bad_inputs.py case with the same input
    xfail: str | None = None
    heavy: bool = False  # a long run (kept for the record; the corpus runs one by one)
    env: dict[str, str] = field(default_factory=dict)  # extra environment of the CLI run


@dataclass
class Outcome:
    result: Result
    before: dict
    after: dict
    folder: Path


NEW_CSV = "t,x1,x2\n" + "".join(f"{i / 50!r},{0.004 * i!r},{0.002 * i!r}\n" for i in range(20))
GOOD_ROWS = [f"{i / 100!r},{0.01 * i!r},{-0.002 * i!r}" for i in range(12)]  # file lines 2-13


def csv_text(header: str = "t,x1,x2", rows: list[str] | None = None, nl: str = "\n") -> str:
    return nl.join([header, *(GOOD_ROWS if rows is None else rows)]) + nl


def rows_with(index: int, row: str) -> list[str]:
    rows = list(GOOD_ROWS)
    rows[index] = row
    return rows


def profile_with(**fields: str | None) -> str:
    base = {"patient_id": "P-0001", "f_max": "10.0", "k_max": "1800.0", "tau": "0.15"}
    base.update(fields)
    return "".join(f"{k}: {v}\n" for k, v in base.items() if v is not None)


BILLION_LAUGHS = (
    "\n".join(
        ['a0: &a0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
        + [f"a{i}: &a{i} [{','.join([f'*a{i - 1}'] * 9)}]" for i in range(1, 10)]
    )
    + "\n"
)

CMD = {
    "inspect": ["inspect", "S"],
    "verify": ["inspect", "S", "--verify"],
    "fit": ["fit", "S", "--k", "2"],
    "assist": ["assist", "--unchecked", "S", "--trials", "1"],
    "record": ["record", "S", "--from-csv", "new.csv"],
    "report": ["report", "S", "--out", "out"],
    "export": ["export", "S", "--out", "out"],
}


def session_case(
    id: str,
    command: str,
    fragments: list[str],
    code: int | tuple[int, ...] = 4,
    *,
    name: str = "s.h5",
    named: bool = True,
    **kw,
) -> Case:
    """A session case run with one of CMD's commands (the message must name the session
    unless ``named`` is false); ``report`` lists a session it cannot read with exit code 6
    (documented), so that replaces the code."""
    argv = [name if a == "S" else a for a in CMD[command]]
    files = {"new.csv": NEW_CSV, **kw.pop("files", {})}
    kw.setdefault("session", True)
    return Case(
        f"{id}-{command}",
        "sessions",
        argv,
        [name, *fragments] if named else fragments,
        6 if command == "report" else code,
        files=files,
        **kw,
    )


def matrix(
    id: str,
    commands: str,
    fragments: list[str],
    code: int | tuple[int, ...] = 4,
    xfails: dict[str, str] | None = None,
    **kw,
) -> list[Case]:
    return [
        session_case(id, cmd, fragments, code, xfail=(xfails or {}).get(cmd), **kw)
        for cmd in commands.split()
    ]


def profile_case(id: str, content: str | bytes | None, fragments: list[str], **kw) -> Case:
    files = {} if content is None else {"bad.yaml": content}
    kw.setdefault("max_lines", 2)  # the problem, then "error: 1 of 1 profile(s) invalid"
    return Case(
        id, "yaml", ["profile", "validate", "bad.yaml"], ["bad.yaml", *fragments], files=files, **kw
    )


def task_case(id: str, content: str | bytes | None, fragments: list[str], **kw) -> Case:
    files = {"profile.yaml": VALID_PROFILE}
    if content is not None:
        files["task.yaml"] = content
    return Case(
        id,
        "yaml",
        ["record", "new.h5", "--profile", "profile.yaml", "--task", "task.yaml", "--trials", "1"],
        ["task.yaml", *fragments],
        files=files,
        **kw,
    )


def csv_case(id: str, content: str | bytes | None, fragments: list[str], **kw) -> Case:
    files = {"profile.yaml": VALID_PROFILE}
    if content is not None:
        files["bad.csv"] = content
    return Case(
        id,
        "csv",
        ["record", "new.h5", "--profile", "profile.yaml", "--from-csv", "bad.csv"],
        ["bad.csv", *fragments],
        files=files,
        **kw,
    )


# -- preparing damaged sessions ------------------------------------------------------------------
def _s(folder: Path) -> Path:
    return folder / "s.h5"


def truncate(length: Callable[[int], int]) -> Callable[[Path], None]:
    def prepare(folder: Path) -> None:
        data = _s(folder).read_bytes()
        _s(folder).write_bytes(data[: length(len(data))])

    return prepare


def flip_at(offset: Callable[[Path], int], mask: int) -> Callable[[Path], None]:
    """Flip bits of the byte at ``offset(path)`` of s.h5."""

    def prepare(folder: Path) -> None:
        path = _s(folder)
        at = offset(path)
        data = bytearray(path.read_bytes())
        data[at] ^= mask
        path.write_bytes(bytes(data))

    return prepare


def clear_lowest_set_bit_at(offset: Callable[[Path], int]) -> Callable[[Path], None]:
    """Clear the lowest set bit of the byte at ``offset(path)`` of s.h5: a stored EOF that
    comes out *smaller* than the file whatever the file's size (flipping bit 0 would make
    it larger for an even-sized file, a truncation HDF5 itself refuses)."""

    def prepare(folder: Path) -> None:
        path = _s(folder)
        at = offset(path)
        data = bytearray(path.read_bytes())
        data[at] &= data[at] - 1
        path.write_bytes(bytes(data))

    return prepare


def flip_dataset(dataset: str, at: int = 11, mask: int = 0x04) -> Callable[[Path], None]:
    def prepare(folder: Path) -> None:
        flip_byte(_s(folder), dataset, at=at, mask=mask)

    return prepare


def flip_text(dataset: str, needle: str, mask: int = 0x01) -> Callable[[Path], None]:
    """Flip a bit of the first byte of ``needle`` inside the stored text of ``dataset`` (a
    variable-length string, kept in the HDF5 global heap), at every copy of that text."""

    def prepare(folder: Path) -> None:
        path = _s(folder)
        with h5py.File(path, "r") as h5:
            value = h5[dataset][()]
        if isinstance(value, np.ndarray):  # the audit log: one entry per element
            value = value[0]
        text = value if isinstance(value, bytes) else str(value).encode()
        data = bytearray(path.read_bytes())
        starts = [m.start() for m in re.finditer(re.escape(text), data)]
        assert starts, dataset
        for start in starts:
            data[start + text.index(needle.encode())] ^= mask
        path.write_bytes(bytes(data))

    return prepare


def delete(*names: str) -> Callable[[Path], None]:
    def prepare(folder: Path) -> None:
        with h5py.File(_s(folder), "r+") as h5:
            for name in names:
                del h5[name]

    return prepare


def rewrite(name: str, transform: Callable[[np.ndarray], object]) -> Callable[[Path], None]:
    """Replace a dataset by ``transform(old)`` with a valid checksum, the old attributes and
    a valid attribute seal: another shape, dtype or content that no checksum can catch."""

    def prepare(folder: Path) -> None:
        with h5py.File(_s(folder), "r+") as h5:
            old = h5[name]
            attrs = dict(old.attrs)
            value = transform(old[()])
            parent, base = old.parent, name.rsplit("/", 1)[-1]
            del parent[base]
            if isinstance(value, str):
                new = parent.create_dataset(base, data=value, dtype=STRING)
                attrs["sha256"] = text_digest(value)
            else:
                array = np.asarray(value)
                new = parent.create_dataset(base, data=array)
                attrs["sha256"] = array_digest(array)
            for key, v in attrs.items():
                new.attrs[key] = v
            seal(new)

    return prepare


def set_attr(obj: str, key: str, value: object) -> Callable[[Path], None]:
    """Set an attribute and reseal the object, as a tool that writes rlfd's attribute seal
    (but wrong values) would: what is tested is the check of the value itself."""

    def prepare(folder: Path) -> None:
        with h5py.File(_s(folder), "r+") as h5:
            h5[obj].attrs[key] = value
            seal(h5[obj])

    return prepare


def del_attr(obj: str, key: str) -> Callable[[Path], None]:
    def prepare(folder: Path) -> None:
        with h5py.File(_s(folder), "r+") as h5:
            del h5[obj].attrs[key]
            seal(h5[obj])

    return prepare


def chain(*steps: Callable[[Path], None]) -> Callable[[Path], None]:
    def prepare(folder: Path) -> None:
        for step in steps:
            step(folder)

    return prepare


# HDF5 metadata, located on disk (rlfd writes version-0 superblocks and version-1 object
# headers, h5py's default): offsets of superblock fields, object header messages, attributes.
SB_VERSION, SB_SIZEOF_OFFSETS, SB_EOF, SB_ROOT_HEADER = 8, 13, 40, 64
MSG_DATASPACE, MSG_DATATYPE, MSG_FILTERS, MSG_ATTRIBUTE = 0x01, 0x03, 0x0B, 0x0C
MSG_CONTINUATION, MSG_SYMBOL_TABLE = 0x10, 0x11


def header_address(path: Path, obj: str) -> int:
    with h5py.File(path, "r") as h5:
        return h5py.h5o.get_info(h5[obj].id).addr


def object_messages(data: bytes, address: int) -> list[tuple[int, int, int]]:
    """(type, data offset, size) of every message of a version-1 object header."""
    assert data[address] == 1, "expected a version-1 object header"
    size = struct.unpack_from("<I", data, address + 8)[0]
    blocks, out = [(address + 16, size)], []
    while blocks:
        offset, size = blocks.pop(0)
        end = offset + size
        while offset + 8 <= end:
            kind, length = struct.unpack_from("<HH", data, offset)
            out.append((kind, offset + 8, length))
            if kind == MSG_CONTINUATION:
                blocks.append(struct.unpack_from("<QQ", data, offset + 8))
            offset += 8 + length
    return out


def message_offset(obj: str, kind: int, plus: int = 0) -> Callable[[Path], int]:
    def offset(path: Path) -> int:
        found = [
            off
            for k, off, _ in object_messages(path.read_bytes(), header_address(path, obj))
            if k == kind
        ]
        assert found, (obj, kind)
        return found[0] + plus

    return offset


def _pad8(n: int) -> int:
    return (n + 7) // 8 * 8


def attribute_offset(obj: str, name: str, plus: int = 0) -> Callable[[Path], int]:
    """File offset of the stored value of attribute ``name`` of ``obj`` (+ ``plus``)."""

    def offset(path: Path) -> int:
        data = path.read_bytes()
        for kind, off, _ in object_messages(data, header_address(path, obj)):
            if kind != MSG_ATTRIBUTE:
                continue
            version = data[off]
            name_size, type_size, space_size = struct.unpack_from("<HHH", data, off + 2)
            p = off + 8
            if version == 1:
                found = data[p : p + name_size - 1].decode()
                p += _pad8(name_size) + _pad8(type_size) + _pad8(space_size)
            else:
                p += 1 if version == 3 else 0
                found = data[p : p + name_size - 1].decode()
                p += name_size + type_size + space_size
            if found == name:
                return p + plus
        raise KeyError(f"{obj}: attribute {name}")

    return offset


# -- other preparations --------------------------------------------------------------------------
def make_symlink(name: str, target: str) -> Callable[[Path], None]:
    def prepare(folder: Path) -> None:
        (folder / name).symlink_to(target)

    return prepare


def make_fifo(name: str) -> Callable[[Path], None]:
    def prepare(folder: Path) -> None:
        os.mkfifo(folder / name)

    return prepare


def make_dir(name: str) -> Callable[[Path], None]:
    def prepare(folder: Path) -> None:
        (folder / name).mkdir()

    return prepare


def chmod(name: str, mode: int) -> Callable[[Path], None]:
    def prepare(folder: Path) -> None:
        os.chmod(folder / name, mode)

    return prepare


def sparse(name: str, size: int) -> Callable[[Path], None]:
    def prepare(folder: Path) -> None:
        with (folder / name).open("wb") as handle:
            handle.truncate(size)

    return prepare


def write_big(
    name: str, head: bytes, unit: bytes, total: int, tail: bytes = b"\n"
) -> Callable[[Path], None]:
    """``head``, then ``unit`` repeated to ``total`` bytes, then ``tail``."""

    def prepare(folder: Path) -> None:
        left, per_write = total // len(unit), max(1, MiB // len(unit))
        with (folder / name).open("wb") as handle:
            handle.write(head)
            while left:
                n = min(left, per_write)
                handle.write(unit * n)
                left -= n
            handle.write(tail)

    return prepare


def netcdf_stub(folder: Path) -> None:
    with h5py.File(folder / "other.h5", "w") as h5:
        h5.attrs["_NCProperties"] = "version=2,netcdf=4.9.2,hdf5=1.14.0"
        h5.create_dataset("temperature", data=np.arange(4.0))


def rlfd_stub(folder: Path) -> None:
    with h5py.File(_s(folder), "w") as h5:
        h5.attrs["format"] = "rlfd-session"
        h5.attrs["format_version"] = 1


def symlinked_session(folder: Path) -> None:
    (folder / "real").mkdir()
    _s(folder).rename(folder / "real" / "s.h5")
    _s(folder).symlink_to("real/s.h5")


def read_only_folder(folder: Path) -> None:
    (folder.parent / f"{folder.name}-out").mkdir()
    os.chmod(folder, 0o555)


def lock_symlink(folder: Path) -> None:
    (folder / "victim.txt").write_text("a file the lock must never touch\n")
    (folder / ".s.h5.lock").symlink_to("victim.txt")


def with_size_limit(extra: int) -> Callable[[Path], int]:
    return lambda folder: _s(folder).stat().st_size + extra


# -- checks of accepted inputs -------------------------------------------------------------------
def stored_trial(folder: Path, name: str = "new.h5") -> tuple[np.ndarray, np.ndarray]:
    with h5py.File(folder / name, "r") as h5:
        group = h5["demonstrations/demo_001"]
        return group["t"][()], group["position"][()]


def expect_good_rows(folder: Path, out: Outcome) -> None:
    t, position = stored_trial(folder)
    i = np.arange(12)
    np.testing.assert_allclose(t, i / 100, rtol=0, atol=1e-15)
    np.testing.assert_allclose(
        position, np.column_stack([0.01 * i, -0.002 * i]), rtol=0, atol=1e-15
    )


def expect_valid_profile(folder: Path, out: Outcome) -> None:
    assert (
        "bad.yaml: valid (patient P-0001: f_max 10 N, k_max 1800 N/m, tau 0.15 s)"
        in out.result.stdout
    )


def expect_f_max_ten(folder: Path, out: Outcome) -> None:
    """The profile validated with f_max read as decimal 10 N (not YAML 1.1's octal 8)."""
    expect_valid_profile(folder, out)


def expect_unchanged_and_output(folder: Path, out: Outcome) -> None:
    assert out.before == out.after
    assert out.result.stdout.strip()


def expect_exported_elsewhere(folder: Path, out: Outcome) -> None:
    expect_unchanged_and_output(folder, out)
    outside = folder.parent / f"{folder.name}-out"
    assert sorted(p.name for p in outside.iterdir()) == ["demo_001.csv", "demo_002.csv"]


def expect_link_kept_and_target_updated(folder: Path, out: Outcome) -> None:
    assert out.result.returncode == 0, out.result.stderr
    assert _s(folder).is_symlink(), "s.h5 was a symlink and is now a regular file"
    with h5py.File(folder / "real" / "s.h5", "r") as h5:
        assert "demo_003" in h5["demonstrations"], "the link's target was not updated"


def expect_victim_untouched(folder: Path, out: Outcome) -> None:
    assert (folder / "victim.txt").read_text() == "a file the lock must never touch\n", (
        "the lock file's symlink target was truncated and overwritten"
    )
    assert out.result.returncode in (0, 2, 5), out.result.stderr


# -- the corpus ----------------------------------------------------------------------------------
TRUNCATED = "damaged HDF5 file"
CORRUPT = ["checksum mismatch", "cannot read"]  # raw data: checksum; compressed chunk: read
SWAPPED = "checksum mismatch in the attributes"  # a swapped dataset: its attribute seal

CASES: list[Case] = [
    # == sessions: not an HDF5 session at all ==================================================
    *matrix(
        "session-empty-file",
        "verify fit record report",
        ["an empty file"],
        2,
        session=False,
        files={"s.h5": b""},
    ),
    *matrix(
        "session-text-file",
        "fit export",
        ["not an HDF5 file"],
        2,
        session=False,
        files={"s.h5": "patient_id,trial\nP-0001,1\n"},
    ),
    *matrix(
        "session-truncated-by-1-byte",
        "inspect fit record report export",
        [TRUNCATED],
        prepare=truncate(lambda n: n - 1),
    ),
    session_case("session-signature-only", "verify", [TRUNCATED], prepare=truncate(lambda n: 8)),
    session_case("session-superblock-only", "verify", [TRUNCATED], prepare=truncate(lambda n: 96)),
    session_case("session-truncated-4096", "verify", [TRUNCATED], prepare=truncate(lambda n: 4096)),
    session_case(
        "session-truncated-half", "export", [TRUNCATED], prepare=truncate(lambda n: n // 2)
    ),
    *matrix(
        "session-newer-version",
        "fit record export report",
        ["format_version 7", "newer"],
        2,
        prepare=set_attr("/", "format_version", 7),
    ),
    *matrix(
        "session-no-format",
        "fit record",
        ["'format' attribute"],
        2,
        prepare=del_attr("/", "format"),
    ),
    *matrix(
        "session-foreign-format",
        "assist export",
        ["format is 'something-else'"],
        2,
        prepare=set_attr("/", "format", "something-else"),
    ),
    session_case(
        "session-netcdf4-file",
        "inspect",
        ["'format' attribute"],
        2,
        session=False,
        name="other.h5",
        prepare=netcdf_stub,
    ),
    session_case(
        "session-format-attrs-only", "inspect", ["has no attribute checksum"], prepare=rlfd_stub
    ),
    *matrix(
        "session-is-directory",
        "fit record",
        ["not a regular file"],
        2,
        session=False,
        prepare=make_dir("s.h5"),
    ),
    Case(
        "session-is-directory-report",
        "sessions",
        ["report", "s.h5", "--out", "out"],
        ["s.h5"],
        prepare=make_dir("s.h5"),
    ),
    *matrix(
        "session-symlink-loop",
        "inspect fit",
        [],
        2,
        session=False,
        prepare=make_symlink("s.h5", "s.h5"),
    ),
    Case(
        "session-symlink-loop-record",
        "sessions",
        ["record", "s.h5", "--profile", "profile.yaml", "--from-csv", "new.csv"],
        ["s.h5"],
        files={"profile.yaml": VALID_PROFILE, "new.csv": NEW_CSV},
        prepare=make_symlink("s.h5", "s.h5"),
    ),
    Case(
        "session-is-fifo-inspect",
        "sessions",
        ["inspect", "s.h5"],
        ["s.h5", "not a regular file"],
        prepare=make_fifo("s.h5"),
        timeout=QUICK,
    ),
    Case(
        "session-is-fifo-record",
        "sessions",
        ["record", "s.h5", "--profile", "profile.yaml", "--from-csv", "new.csv"],
        ["s.h5", "not a regular file"],
        files={"profile.yaml": VALID_PROFILE, "new.csv": NEW_CSV},
        prepare=make_fifo("s.h5"),
        timeout=QUICK,
    ),
    # == sessions: bits flipped in stored data (checksums must catch them) ======================
    session_case(
        "session-flip-trial-force",
        "verify",
        ["/demonstrations/demo_001/force"],
        any_of=CORRUPT,
        prepare=flip_dataset("demonstrations/demo_001/force"),
        max_lines=2,
    ),
    session_case(
        "session-flip-profile-text",
        "fit",
        ["checksum mismatch in /profile/yaml"],
        prepare=flip_text("profile/yaml", "1800"),
    ),
    session_case(
        "session-flip-gmm-means",
        "assist",
        ["/model/gmm/means"],
        any_of=CORRUPT,
        prepare=flip_dataset("model/gmm/means", at=3, mask=0x40),
    ),
    session_case(
        "session-flip-schedule-k-t",
        "assist",
        ["/model/schedule/k_t"],
        any_of=CORRUPT,
        prepare=flip_dataset("model/schedule/k_t"),
    ),
    session_case(
        "session-flip-task-text",
        "assist",
        ["checksum mismatch in /task/yaml"],
        prepare=flip_text("task/yaml", "0.40"),
    ),
    session_case(
        "session-flip-run-force",
        "report",
        ["/assistance/run_001/force"],
        any_of=CORRUPT,
        prepare=flip_dataset("assistance/run_001/force"),
    ),
    session_case(
        "session-flip-trial-t",
        "export",
        ["/demonstrations/demo_002/t"],
        any_of=CORRUPT,
        prepare=flip_dataset("demonstrations/demo_002/t"),
    ),
    session_case(
        "session-flip-audit-entry",
        "verify",
        ["/audit"],
        prepare=flip_text("audit", '"action"', mask=0x02),
        max_lines=2,
    ),
    session_case(
        "session-checksum-attribute-edited",
        "verify",
        ["checksum mismatch", "/demonstrations/demo_001/position"],
        prepare=set_attr("demonstrations/demo_001/position", "sha256", "0" * 64),
        max_lines=2,
    ),
    session_case(
        "session-flip-trial-record",
        "record",
        ["/demonstrations/demo_001/t"],
        any_of=CORRUPT,
        prepare=flip_dataset("demonstrations/demo_001/t"),
    ),
    # == sessions: bits flipped in HDF5 metadata ==================================================
    session_case(
        "session-flip-superblock-version",
        "inspect",
        [TRUNCATED],
        prepare=flip_at(lambda p: SB_VERSION, 0x01),
    ),
    session_case(
        "session-flip-superblock-offset-size",
        "fit",
        [TRUNCATED],
        prepare=flip_at(lambda p: SB_SIZEOF_OFFSETS, 0x04),
    ),
    session_case(
        "session-flip-superblock-eof",
        "record",
        [TRUNCATED],
        prepare=flip_at(lambda p: SB_EOF + 6, 0x01),
    ),
    session_case(
        "session-flip-superblock-root-address",
        "export",
        [TRUNCATED],
        prepare=flip_at(lambda p: SB_ROOT_HEADER, 0x02),
    ),
    session_case(
        "session-flip-superblock-eof-low-bit",
        "verify",
        ["integrity problem"],
        prepare=clear_lowest_set_bit_at(lambda p: SB_EOF),
        max_lines=2,
    ),
    session_case(
        "session-flip-root-btree",
        "inspect",
        [],
        any_of=["missing group /profile", "B-tree"],
        prepare=flip_at(message_offset("/", MSG_SYMBOL_TABLE, 1), 0x10),
    ),
    *matrix(
        "session-flip-root-btree",
        "verify assist",
        ["B-tree"],
        4,
        prepare=flip_at(message_offset("/", MSG_SYMBOL_TABLE, 1), 0x10),
        max_lines=4,  # verify lists every problem it finds
    ),
    session_case(
        "session-flip-root-btree",
        "export",
        ["B-tree"],
        4,
        prepare=flip_at(message_offset("/", MSG_SYMBOL_TABLE, 1), 0x10),
    ),
    session_case(
        "session-flip-gmm-attribute-heap",
        "inspect",
        ["/model/gmm"],
        prepare=flip_at(attribute_offset("model/gmm", "k_rule", 5), 0x10),
    ),
    session_case(
        "session-flip-format-attribute-heap",
        "inspect",
        ["root attributes"],
        prepare=flip_at(attribute_offset("/", "format", 5), 0x01),
    ),
    session_case(
        "session-flip-dataspace-dims",
        "inspect",
        ["/demonstrations/demo_001/t"],
        prepare=flip_at(message_offset("demonstrations/demo_001/t", MSG_DATASPACE, 8 + 4), 0x01),
    ),
    session_case(
        "session-flip-message-type",
        "fit",
        ["/demonstrations/demo_001/t"],
        prepare=flip_at(message_offset("demonstrations/demo_001/t", MSG_DATASPACE, -8), 0x02),
    ),
    session_case(
        "session-flip-filter-pipeline",
        "export",
        ["/demonstrations/demo_001/t", "cannot read"],
        prepare=flip_at(message_offset("demonstrations/demo_001/t", MSG_FILTERS, 8), 0x01),
    ),
    session_case(
        "session-flip-datatype-class",
        "verify",
        ["/demonstrations/demo_001/t"],
        prepare=flip_at(message_offset("demonstrations/demo_001/t", MSG_DATATYPE), 0x01),
        max_lines=2,
    ),
    session_case(
        "session-flip-schedule-k-max-attribute",
        "verify",
        ["/model/schedule"],
        prepare=flip_at(attribute_offset("model/schedule", "k_max", 6), 0x20),
        max_lines=2,
    ),
    session_case(
        "session-flip-schedule-f-max-attribute",
        "assist",
        ["/model/schedule"],
        prepare=flip_at(attribute_offset("model/schedule", "f_max", 6), 0x10),
    ),
    # == sessions: missing groups and datasets ================================================
    *matrix("session-no-profile", "fit report", ["has no /profile"], prepare=delete("profile")),
    session_case(
        "session-no-profile",
        "record",
        ["/profile"],
        4,
        prepare=delete("profile"),
    ),
    Case(
        "session-no-profile-record-with-profile",
        "sessions",
        ["record", "s.h5", "--profile", "profile.yaml", "--from-csv", "new.csv"],
        ["s.h5", "has no /profile"],
        4,
        session=True,
        prepare=delete("profile"),
        files={"profile.yaml": VALID_PROFILE, "new.csv": NEW_CSV},
    ),
    *matrix(
        "session-no-trial-t",
        "inspect fit export",
        ["missing dataset /demonstrations/demo_001/t"],
        prepare=delete("demonstrations/demo_001/t"),
    ),
    *matrix(
        "session-no-schedule-k-t",
        "assist verify",
        ["missing dataset /model/schedule/k_t"],
        prepare=delete("model/schedule/k_t"),
    ),
    session_case(
        "session-no-gmm", "inspect", ["missing group /model/gmm"], prepare=delete("model/gmm")
    ),
    session_case(
        "session-no-model-profile",
        "assist",
        ["missing group /model/profile"],
        prepare=delete("model/profile"),
    ),
    session_case(
        "session-no-demonstrations",
        "fit",
        ["0 demonstration(s)"],
        2,
        prepare=delete("demonstrations"),
    ),
    session_case(
        "session-no-audit",
        "verify",
        ["/audit"],
        max_lines=2,
        prepare=delete("audit"),
    ),
    session_case(
        "session-no-task",
        "assist",
        ["s.h5"],
        2,
        prepare=delete("task"),
    ),
    # == sessions: other shapes or dtypes behind a valid checksum =============================
    session_case(
        "session-position-three-columns",
        "fit",
        ["/demonstrations/demo_001/position"],
        any_of=["(..., 2)", SWAPPED],
        prepare=rewrite("demonstrations/demo_001/position", lambda a: np.hstack([a, a[:, :1]])),
    ),
    session_case(
        "session-t-two-columns",
        "export",
        ["/demonstrations/demo_001/t"],
        any_of=["expected 1 dims", SWAPPED],
        prepare=rewrite("demonstrations/demo_001/t", lambda a: np.column_stack([a, a])),
    ),
    session_case(
        "session-t-is-text",
        "inspect",
        ["/demonstrations/demo_001/t"],
        any_of=["expected", SWAPPED],
        prepare=rewrite("demonstrations/demo_001/t", lambda a: "0.0,0.001"),
    ),
    session_case(
        "session-t-complex",
        "verify",
        ["/demonstrations/demo_001/t", "complex128"],
        prepare=rewrite("demonstrations/demo_001/t", lambda a: a.astype(complex)),
        max_lines=2,
    ),
    session_case(
        "session-t-scalar",
        "fit",
        ["/demonstrations/demo_001/t"],
        any_of=["shape ()", SWAPPED],
        prepare=rewrite("demonstrations/demo_001/t", lambda a: a[0]),
    ),
    session_case(
        "session-t-one-short",
        "export",
        ["/demonstrations/demo_001"],
        any_of=["different lengths", SWAPPED],
        prepare=rewrite("demonstrations/demo_001/t", lambda a: a[:-1]),
    ),
    session_case(
        "session-schedule-k-t-short",
        "assist",
        ["/model/schedule"],
        any_of=["different lengths", SWAPPED],
        prepare=rewrite("model/schedule/k_t", lambda a: a[:-5]),
    ),
    session_case(
        "session-schedule-sigma-3x3",
        "assist",
        ["/model/schedule/sigma"],
        any_of=["(..., 2, 2)", SWAPPED],
        prepare=rewrite("model/schedule/sigma", lambda a: np.zeros((a.shape[0], 3, 3))),
    ),
    session_case(
        "session-gmm-weights-2d",
        "inspect",
        ["/model/gmm/weights"],
        any_of=["expected 1 dims", SWAPPED],
        prepare=rewrite("model/gmm/weights", lambda a: a[None, :]),
    ),
    session_case(
        "session-profile-text-is-numbers",
        "fit",
        ["/profile/yaml"],
        any_of=["not text", "expected one text string", SWAPPED],
        prepare=rewrite("profile/yaml", lambda a: np.array([1.0, 2.0])),
    ),
    session_case(
        "session-profile-group-is-dataset",
        "inspect",
        ["/profile is not a group"],
        prepare=chain(delete("profile"), lambda f: _create(f, "profile", [1, 2, 3])),
    ),
    session_case(
        "session-t-nan",
        "fit",
        ["/demonstrations/demo_001/t"],
        prepare=rewrite(
            "demonstrations/demo_001/t", lambda a: np.where(np.arange(a.size) == 5, np.nan, a)
        ),
    ),
    session_case(
        "session-schedule-k-t-nan",
        "assist",
        ["/model/schedule/k_t"],
        prepare=rewrite("model/schedule/k_t", lambda a: a * np.nan),
    ),
    session_case(
        "session-profile-text-invalid",
        "inspect",
        ["/profile/yaml", "f_max"],
        prepare=rewrite("profile/yaml", lambda a: profile_with(f_max="500.0")),
    ),
    session_case(
        "session-profile-text-billion-laughs",
        "inspect",
        ["/profile/yaml"],
        prepare=rewrite("profile/yaml", lambda a: BILLION_LAUGHS),
        timeout=HANG,
        heavy=True,
    ),
    session_case(
        "session-task-text-invalid",
        "assist",
        ["task"],
        (2, 4),
        prepare=rewrite("task/yaml", lambda a: "task_id: x\n"),
    ),
    # == sessions: attributes =================================================================
    session_case(
        "session-schedule-f-max-missing",
        "inspect",
        ["/model/schedule", "f_max"],
        prepare=del_attr("model/schedule", "f_max"),
    ),
    session_case(
        "session-schedule-f-max-text",
        "assist",
        ["/model/schedule", "f_max"],
        prepare=set_attr("model/schedule", "f_max", "ten"),
    ),
    session_case(
        "session-gmm-bic-missing",
        "inspect",
        ["/model/gmm", "bic_k"],
        prepare=del_attr("model/gmm", "bic_k"),
    ),
    session_case(
        "session-model-fit-id-missing",
        "report",
        ["/model", "fit_id"],
        prepare=del_attr("model", "fit_id"),
    ),
    session_case(
        "session-run-events-not-json",
        "inspect",
        ["/assistance/run_001", "safety_events"],
        prepare=set_attr("assistance/run_001", "safety_events_json", "{not json"),
    ),
    session_case(
        "session-trial-units-not-json",
        "export",
        ["/demonstrations/demo_001", "units"],
        prepare=set_attr("demonstrations/demo_001", "units_json", "{oops"),
    ),
    session_case(
        "session-trial-counter-text",
        "record",
        ["/demonstrations", "last_demo"],
        prepare=set_attr("demonstrations", "last_demo", "abc"),
    ),
    session_case(
        "session-format-two-values",
        "inspect",
        ["format"],
        2,
        prepare=set_attr("/", "format", np.array([b"rlfd-session", b"x"])),
    ),
    session_case(
        "session-format-integer",
        "fit",
        ["not an rlfd session", "not text"],
        2,
        prepare=set_attr("/", "format", 7),
    ),
    session_case(
        "session-format-version-text",
        "record",
        ["format_version", "not an integer"],
        2,
        prepare=set_attr("/", "format_version", "1"),
    ),
    session_case(
        "session-format-version-negative",
        "inspect",
        ["format_version"],
        2,
        prepare=set_attr("/", "format_version", -3),
    ),
    # == sessions: read-only file and folder, unreadable file ===================================
    *matrix(
        "session-read-only-file",
        "record assist",
        ["s.h5"],
        (2, 5),
        prepare=chmod("s.h5", 0o444),
        drop_caps=True,
    ),
    Case(
        "session-read-only-file-reads-verify",
        "sessions",
        ["inspect", "s.h5", "--verify"],
        session=True,
        prepare=chmod("s.h5", 0o444),
        drop_caps=True,
        kind="ok",
        check=expect_unchanged_and_output,
    ),
    *matrix(
        "session-read-only-folder",
        "record fit assist",
        ["cannot write in this folder", "Permission denied"],
        5,
        named=False,
        prepare=read_only_folder,
        drop_caps=True,
    ),
    *[
        Case(
            f"session-read-only-folder-reads-{name}",
            "sessions",
            argv,
            session=True,
            prepare=read_only_folder,
            drop_caps=True,
            kind="ok",
            check=check,
        )
        for name, argv, check in [
            ("inspect", ["inspect", "s.h5"], expect_unchanged_and_output),
            ("verify", ["inspect", "s.h5", "--verify"], expect_unchanged_and_output),
            (
                "export",
                ["export", "s.h5", "--out", "../session-read-only-folder-reads-export-out"],
                expect_exported_elsewhere,
            ),
            (
                "report",
                [
                    "report",
                    "s.h5",
                    "--json-only",
                    "--out",
                    "../session-read-only-folder-reads-report-out",
                ],
                expect_unchanged_and_output,
            ),
        ]
    ],
    Case(
        "session-report-into-read-only-folder",
        "sessions",
        ["report", "s.h5", "--json-only", "--out", "ro"],
        ["ro", "Permission denied"],
        5,
        session=True,
        prepare=chain(make_dir("ro"), chmod("ro", 0o555)),
        drop_caps=True,
        max_lines=2,
    ),
    Case(
        "session-export-into-read-only-folder",
        "sessions",
        ["export", "s.h5", "--out", "ro"],
        ["ro", "Permission denied"],
        5,
        session=True,
        prepare=chain(make_dir("ro"), chmod("ro", 0o555)),
        drop_caps=True,
    ),
    Case(
        "session-unreadable-file",
        "sessions",
        ["inspect", "s.h5"],
        ["s.h5", "not readable"],
        session=True,
        prepare=chmod("s.h5", 0o000),
        drop_caps=True,
    ),
    # == sessions: a full disk (RLIMIT_FSIZE just above the file; SIGXFSZ ignored: EFBIG) ======
    *[
        session_case(
            "session-disk-full",
            cmd,
            ["disk full", "unchanged"],
            5,
            fsize=with_size_limit(512),
            max_lines=2,
        )
        for cmd in ("record", "assist")
    ],
    Case(
        "session-disk-full-new-session",
        "sessions",
        ["record", "new.h5", "--profile", "profile.yaml", "--from-csv", "new.csv"],
        ["new.h5", "disk full"],
        5,
        files={"profile.yaml": VALID_PROFILE, "new.csv": NEW_CSV},
        fsize=lambda folder: 2048,
    ),
    session_case(
        "session-disk-full",
        "export",
        ["out/demo_001.csv", "File too large"],
        5,
        named=False,
        fsize=lambda folder: 100_000,
    ),
    Case(
        "session-disk-full-report-pdf",
        "sessions",
        ["report", "s.h5", "--out", "out"],
        ["out", "disk full"],
        5,
        session=True,
        fsize=lambda folder: 20_000,
        max_lines=2,
    ),
    # == sessions: symlinks and lock files =====================================================
    Case(
        "session-through-symlink-record",
        "sessions",
        ["record", "s.h5", "--from-csv", "new.csv"],
        files={"new.csv": NEW_CSV},
        session=True,
        prepare=symlinked_session,
        kind="custom",
        check=expect_link_kept_and_target_updated,
    ),
    Case(
        "session-lock-is-symlink",
        "sessions",
        ["record", "s.h5", "--from-csv", "new.csv"],
        files={"new.csv": NEW_CSV},
        session=True,
        prepare=lock_symlink,
        kind="custom",
        check=expect_victim_untouched,
    ),
    Case(
        "session-lock-is-directory",
        "sessions",
        ["record", "s.h5", "--from-csv", "new.csv"],
        ["cannot write", "Is a directory"],
        5,
        files={"new.csv": NEW_CSV},
        session=True,
        prepare=make_dir(".s.h5.lock"),
    ),
    # == profiles (rlfd profile validate) =======================================================
    profile_case("profile-scalar-number", "42\n", ["bad.yaml:1:", "mapping"]),
    profile_case("profile-null-document", "~\n", ["bad.yaml:1:", "mapping"]),
    profile_case("profile-comment-only", "# f_max: 10.0\n", ["bad.yaml:1:", "mapping"]),
    profile_case("profile-utf16-bom", VALID_PROFILE.encode("utf-16"), ["bad.yaml:1:", "UTF-8"]),
    profile_case("profile-raw-nul-byte", VALID_PROFILE.encode() + b"notes: a\x00b\n", ["NUL"]),
    profile_case(
        "profile-10-mb",
        None,
        ["too large"],
        overlaps="profile-huge",
        prepare=write_big("bad.yaml", VALID_PROFILE.encode() + b"notes: ", b"x", 10 * MiB),
    ),
    profile_case(
        "profile-sparse-8-gb",
        None,
        ["too large"],
        prepare=sparse("bad.yaml", 8 << 30),
        timeout=QUICK,
    ),
    profile_case(
        "profile-python-name-tag",
        "patient_id: !!python/name:os.system ''\nf_max: 10.0\nk_max: 1800.0\ntau: 0.15\n",
        ["bad.yaml:1:", "tags"],
    ),
    profile_case(
        "profile-binary-tag", profile_with(notes="!!binary aGVsbG8="), ["bad.yaml:5:", "tags"]
    ),
    profile_case("profile-merge-key", VALID_PROFILE + "<<: {tau: 0.2}\n", ["bad.yaml:5:", "merge"]),
    profile_case(
        "profile-patient-id-number",
        profile_with(patient_id="1234"),
        ["bad.yaml:1: patient_id:", "valid string"],
    ),
    profile_case(
        "profile-f-max-list", profile_with(f_max="[10.0]"), ["bad.yaml:2: f_max:", "valid number"]
    ),
    profile_case("profile-tau-empty", profile_with(tau=""), ["bad.yaml:4: tau:", "valid number"]),
    profile_case(
        "profile-f-max-zero",
        profile_with(f_max="0.0"),
        ["bad.yaml:2: f_max:", "greater than or equal to 0.1"],
    ),
    profile_case(
        "profile-k-max-overflows", profile_with(k_max="1.0e+400"), ["bad.yaml:3: k_max:", "finite"]
    ),
    # YAML 1.2 core schema: 15e-2 is a number (rlfd reads YAML scalars as YAML 1.2 does).
    profile_case(
        "profile-bare-exponent-accepted",
        profile_with(tau="15e-2"),
        [],
        kind="ok",
        check=expect_valid_profile,
    ),
    profile_case(
        # YAML 1.2 core schema: 1.8e3 is the number 1800.
        "profile-exponent-without-sign-accepted",
        profile_with(k_max="1.8e3"),
        [],
        kind="ok",
        check=expect_valid_profile,
    ),
    profile_case(
        # YAML 1.2 core schema: 010 is decimal 10 (never YAML 1.1's octal 8).
        "profile-f-max-leading-zero-accepted",
        profile_with(f_max="010"),
        [],
        kind="ok",
        check=expect_f_max_ten,
    ),
    profile_case(
        "profile-k-max-sexagesimal",
        profile_with(k_max="1:30"),
        ["bad.yaml:3: k_max:"],
    ),
    profile_case(
        "profile-notes-5000-chars", profile_with(notes="x" * 5000), ["bad.yaml:5: notes:", "2000"]
    ),
    profile_case(
        "profile-unknown-key-1000-chars",
        VALID_PROFILE + "k" * 1000 + ": 1\n",
        ["bad.yaml:5:", "unknown field"],
    ),
    profile_case(
        "profile-5000-unknown-keys",
        "".join(f"k{i}: {i}\n" for i in range(5000)),
        ["unknown field"],
        max_lines=25,
    ),
    profile_case(
        "profile-boolean-key",
        VALID_PROFILE + "yes: 2\n",
        ["bad.yaml:5:"],
    ),
    profile_case(
        "profile-integer-key", VALID_PROFILE + "1: 2\n", ["bad.yaml:5:", "Keys should be strings"]
    ),
    profile_case(
        "profile-deep-block-nesting",
        "notes:\n" + "".join(" " * i + f"k{i}:\n" for i in range(1, 300)) + " " * 300 + "v: 1\n",
        ["bad.yaml", "notes"],
        max_lines=6,
    ),
    profile_case(
        "profile-deep-flow-nesting",
        "notes: " + "[" * 30000 + "]" * 30000 + "\n",
        ["bad.yaml:1:", "nested"],
        timeout=HANG,
        heavy=True,
    ),
    profile_case(
        "profile-tab-indentation",
        "patient_id: P-0001\n\tf_max: 10.0\n",
        ["bad.yaml:2:", "malformed YAML"],
    ),
    profile_case(
        "profile-is-directory", None, ["not a regular file"], prepare=make_dir("bad.yaml")
    ),
    profile_case(
        "profile-is-fifo",
        None,
        ["not a regular file"],
        prepare=make_fifo("bad.yaml"),
        timeout=QUICK,
    ),
    profile_case(
        "profile-symlink-loop",
        None,
        ["symbolic links"],
        prepare=make_symlink("bad.yaml", "bad.yaml"),
    ),
    Case(
        "profile-unreadable",
        "yaml",
        ["profile", "validate", "bad.yaml"],
        ["bad.yaml", "not readable"],
        files={"bad.yaml": VALID_PROFILE},
        prepare=chmod("bad.yaml", 0o000),
        drop_caps=True,
    ),
    profile_case(
        "profile-utf8-bom-accepted",
        b"\xef\xbb\xbf" + VALID_PROFILE.encode(),
        [],
        kind="ok",
        check=expect_valid_profile,
    ),
    profile_case(
        "profile-crlf-accepted",
        VALID_PROFILE.replace("\n", "\r\n"),
        [],
        kind="ok",
        check=expect_valid_profile,
    ),
    # == task files (rlfd record --task, rlfd assist --task) ====================================
    # (the first six go through the same strict loader as profiles: listed as overlaps)
    task_case(
        "task-malformed",
        "task_id: two-gaps\nworkspace: {x1: [0.0, 0.4]\n",
        ["malformed YAML"],
        overlaps="profile-malformed",
    ),
    task_case(
        "task-list-document",
        "- task_id: two-gaps\n",
        ["task.yaml:1:", "mapping"],
        overlaps="profile-list-document",
    ),
    task_case(
        "task-duplicate-key",
        None,
        ["duplicate key 'start'"],
        prepare=lambda f: _task(f, extra="start: [0.06, 0.06]\n"),
        overlaps="profile-duplicate-key",
    ),
    task_case(
        "task-billion-laughs",
        BILLION_LAUGHS,
        ["task.yaml:1:"],
        any_of=["anchors", "aliases"],
        overlaps="profile-billion-laughs",
    ),
    task_case(
        "task-python-tag",
        "task_id: !!python/object/apply:os.system ['true']\n",
        ["task.yaml:1:", "tags"],
        overlaps="profile-python-tag",
    ),
    task_case(
        "task-utf16",
        None,
        ["task.yaml:1:", "UTF-8"],
        prepare=lambda f: (f / "task.yaml").write_bytes(TWO_GAPS.read_text().encode("utf-16")),
    ),
    task_case(
        "task-10-mb",
        None,
        ["too large"],
        prepare=write_big("task.yaml", b"task_id: t\n# ", b"x", 10 * MiB),
        overlaps="profile-huge",
    ),
    task_case(
        "task-duplicate-gap-names",
        None,
        ["gap name 'C' is used twice"],
        prepare=lambda f: _task(f, {"name: D": "name: C"}),
    ),
    task_case(
        "task-gap-outside-workspace",
        None,
        ["gaps.0", "outside the workspace"],
        prepare=lambda f: _task(f, {"centre: [0.13, 0.12]": "centre: [0.53, 0.12]"}),
    ),
    task_case(
        "task-start-outside-workspace",
        None,
        ["start:", "outside the workspace"],
        prepare=lambda f: _task(f, {"start: [0.05, 0.05]": "start: [-0.05, 0.05]"}),
    ),
    task_case(
        "task-goal-outside-workspace",
        None,
        ["goal:", "outside the workspace"],
        prepare=lambda f: _task(f, {"position: [0.30, 0.26]": "position: [0.30, 0.36]"}),
    ),
    task_case(
        "task-workspace-reversed",
        None,
        ["workspace.x1", "min must be smaller"],
        prepare=lambda f: _task(f, {"x1: [0.0, 0.40]": "x1: [0.40, 0.0]"}),
    ),
    task_case(
        "task-width-not-below-wall",
        None,
        ["gaps.0.width", "wall_length"],
        prepare=lambda f: _task(f, {"width: 0.040": "width: 0.30"}),
    ),
    task_case(
        "task-gap-unknown-key",
        None,
        ["gaps.1.colour: unknown field"],
        prepare=lambda f: _task(f, extra="    colour: red\n"),
    ),
    task_case(
        "task-no-gaps",
        None,
        ["gaps", "at least 1"],
        prepare=lambda f: _task(f, cut_gaps="gaps: []\n"),
    ),
    task_case(
        "task-eleven-gaps",
        None,
        ["gaps", "at most 10"],
        prepare=lambda f: _task(
            f,
            cut_gaps="gaps:\n"
            + "".join(
                f"  - {{name: G{i}, centre: [0.13, 0.12], width: 0.04, wall_angle_deg: 90.0, "
                "wall_length: 0.24}\n"
                for i in range(11)
            ),
        ),
    ),
    task_case(
        "task-nan-coordinate",
        None,
        ["decoy", "finite"],
        prepare=lambda f: _task(f, {"decoy: [0.36, 0.24]": "decoy: [.nan, 0.24]"}),
    ),
    task_case(
        "task-deep-nesting",
        "description: " + "{a: " * 3000 + "1" + "}" * 3000 + "\n",
        ["task.yaml:1:", "nested"],
    ),
    task_case(
        "task-wall-through-start",
        None,
        ["task.yaml", "start"],
        prepare=lambda f: _task(f, {"centre: [0.13, 0.12]": "centre: [0.05, 0.12]"}),
    ),
    task_case(
        "task-goal-equals-start",
        None,
        ["task.yaml", "goal"],
        prepare=lambda f: _task(f, {"position: [0.30, 0.26]": "position: [0.05, 0.05]"}),
    ),
    Case(
        "task-invalid-for-assist",
        "yaml",
        ["assist", "--unchecked", "s.h5", "--task", "task.yaml"],
        ["task.yaml", "gaps: required field is missing"],
        session=True,
        max_lines=6,
        files={"task.yaml": "task_id: x\n"},
    ),
    # == CSVs (rlfd record S --profile P --from-csv F) ==========================================
    csv_case(
        "csv-header-trailing-comma", csv_text("t,x1,x2,"), ["bad.csv:1:", "unknown column ''"]
    ),
    csv_case(
        "csv-quoted-header", csv_text('"t","x1","x2"'), ["bad.csv:1:", "unknown column '\"t\"'"]
    ),
    csv_case(
        "csv-quoted-values",
        csv_text(rows=[",".join(f'"{v}"' for v in r.split(",")) for r in GOOD_ROWS]),
        ["bad.csv:2:", "column t", "not a number"],
    ),
    # ';' and tab delimiters are read (issue 10); see the "-accepted" cases below
    csv_case(
        "csv-semicolon-header-tab-rows",
        csv_text("t;x1;x2", [r.replace(",", "\t") for r in GOOD_ROWS]),
        ["bad.csv:2:", "this row with tab"],
    ),
    csv_case("csv-cr-only-line-endings", csv_text(nl="\r"), ["bad.csv:1:", "unknown column"]),
    csv_case(
        "csv-utf16-bom", csv_text().encode("utf-16"), ["bad.csv:1:"], any_of=["UTF-8", "NUL bytes"]
    ),
    csv_case(
        "csv-nul-in-row",
        csv_text(rows=rows_with(4, GOOD_ROWS[4] + "\x00")),
        ["bad.csv:6:", "NUL bytes"],
    ),
    csv_case(
        "csv-all-nul-bytes",
        b"\x00" * 4096,
        ["bad.csv:1:"],
    ),
    csv_case(
        "csv-hex-float",
        csv_text(rows=rows_with(3, "0x1p-3,0.0,0.0")),
        ["bad.csv:5:", "column t", "'0x1p-3' is not a number"],
    ),
    csv_case(
        "csv-overflow-to-infinity",
        csv_text(rows=rows_with(3, "0.03,1e309,0.0")),
        ["bad.csv:5:", "column x1", "not finite"],
    ),
    csv_case(
        "csv-position-1e308",
        csv_text(rows=rows_with(3, "0.03,1e308,0.0")),
        ["bad.csv:5:", "column x1", "outside"],
    ),
    csv_case(
        "csv-time-decreases-at-end",
        csv_text(rows=[*GOOD_ROWS[:-1], "0.05,0.0,0.0"]),
        ["bad.csv:13:", "column t", "increase strictly"],
    ),
    csv_case(
        "csv-blank-lines-keep-line-numbers",
        csv_text(
            rows=[*GOOD_ROWS[:3], "", "  ", "", *GOOD_ROWS[3:8], "0.01,0.0,0.0", *GOOD_ROWS[9:]]
        ),
        ["bad.csv:13:", "column t", "increase strictly"],
    ),
    csv_case("csv-whitespace-rows-only", csv_text(rows=["   ", "\t", " "] * 4), ["only 0 samples"]),
    csv_case(
        "csv-row-of-commas",
        csv_text(rows=rows_with(3, ",,")),
        ["bad.csv:5:", "column t", "(empty)"],
    ),
    csv_case(
        "csv-100-kb-field",
        csv_text(rows=rows_with(3, "0.03," + "9" * 100_000 + "x,0")),
        ["bad.csv:5:", "line longer than"],
    ),
    csv_case(
        "csv-100-kb-column-name",
        csv_text("t,x1,x2," + "y" * 100_000),
        ["bad.csv:1:", "line longer than"],
    ),
    csv_case(
        "csv-time-in-milliseconds",
        csv_text(rows=[f"{10 * i},{0.01 * i!r},0.0" for i in range(12)]),
        ["column t", "milliseconds"],
    ),
    csv_case(
        "csv-lasts-20-minutes",
        csv_text(rows=[f"{0.4 * i!r},0.0,0.0" for i in range(3000)]),
        ["column t", "longer than 1000 s"],
    ),
    csv_case(
        "csv-force-out-of-range",
        csv_text("t,x1,x2,f1,f2", [r + ",5000.0,0.0" for r in GOOD_ROWS]),
        ["bad.csv:2:", "column f1", "outside"],
    ),
    csv_case(
        "csv-bom-in-a-row",
        csv_text(rows=rows_with(3, "\ufeff" + GOOD_ROWS[3])),
        ["bad.csv:5:", "column t", "not a number"],
    ),
    csv_case(
        "csv-gzip-compressed",
        None,
        ["bad.csv:1:"],
        any_of=["UTF-8", "NUL bytes"],
        prepare=lambda f: (f / "bad.csv").write_bytes(_gzip(csv_text().encode())),
    ),
    csv_case("csv-excel-sep-line", "sep=,\n" + csv_text(), ["bad.csv:1:", "sep="]),
    csv_case(
        "csv-no-header",
        csv_text(GOOD_ROWS[0], GOOD_ROWS[1:]),
        ["bad.csv:1:", "the first row must be a header"],
    ),
    csv_case(
        "csv-units-in-values",
        csv_text(rows=rows_with(3, "0.03,0.1m,0.0")),
        ["bad.csv:5:", "'0.1m' is not a number"],
    ),
    Case(
        "csv-session-file-given",
        "csv",
        ["record", "new.h5", "--profile", "profile.yaml", "--from-csv", "s.h5"],
        ["s.h5:1:", "UTF-8"],
        files={"profile.yaml": VALID_PROFILE},
        session=True,
    ),
    csv_case("csv-is-directory", None, ["not a regular file"], prepare=make_dir("bad.csv")),
    csv_case(
        "csv-is-fifo", None, ["not a regular file"], prepare=make_fifo("bad.csv"), timeout=QUICK
    ),
    csv_case(
        "csv-symlink-loop",
        None,
        ["symbolic links"],
        prepare=make_symlink("bad.csv", "bad.csv"),
    ),
    Case(
        "csv-unreadable",
        "csv",
        ["record", "new.h5", "--profile", "profile.yaml", "--from-csv", "bad.csv"],
        ["bad.csv", "not readable"],
        files={"profile.yaml": VALID_PROFILE, "bad.csv": csv_text()},
        prepare=chmod("bad.csv", 0o000),
        drop_caps=True,
    ),
    csv_case(
        "csv-sparse-300-mb",
        None,
        ["too large", "limit 268435456"],
        prepare=sparse("bad.csv", 300 * MiB),
        timeout=QUICK,
    ),
    csv_case(
        "csv-120-mb-header-of-commas",
        None,
        ["bad.csv:1:"],
        heavy=True,
        prepare=write_big("bad.csv", b"t,x1,x2", b",", 120 * MiB, b"\n0,0,0\n"),
    ),
    csv_case(
        "csv-300000-duplicate-columns",
        None,
        ["bad.csv:1:", "line longer than"],
        prepare=write_big("bad.csv", b"t,x1,x2", b",t", 600_000, b"\n0,0,0\n"),
        timeout=HANG,
        heavy=True,
    ),
    csv_case(
        "csv-crlf-accepted",
        csv_text(nl="\r\n"),
        [],
        kind="ok",
        check=expect_good_rows,
        creates=frozenset({"new.h5"}),
    ),
    csv_case(
        "csv-semicolons-accepted",
        csv_text("t;x1;x2", [r.replace(",", ";") for r in GOOD_ROWS]),
        [],
        kind="ok",
        check=expect_good_rows,
        creates=frozenset({"new.h5"}),
    ),
    csv_case(
        "csv-tabs-decimal-commas-accepted",
        csv_text("t\tx1\tx2", [r.replace(",", "\t").replace(".", ",") for r in GOOD_ROWS]),
        [],
        kind="ok",
        check=expect_good_rows,
        creates=frozenset({"new.h5"}),
    ),
    csv_case(
        "csv-utf8-bom-accepted",
        b"\xef\xbb\xbf" + csv_text().encode(),
        [],
        kind="ok",
        check=expect_good_rows,
        creates=frozenset({"new.h5"}),
    ),
    csv_case(
        "csv-scientific-and-signs-accepted",
        csv_text(rows=[f"{i}e-2,+{i}E-2,-{2 * i}e-3" for i in range(12)]),
        [],
        kind="ok",
        check=expect_good_rows,
        creates=frozenset({"new.h5"}),
    ),
    csv_case(
        "csv-reordered-upper-case-columns-accepted",
        csv_text(
            " X2 , T ,X1",
            [",".join([r.split(",")[2], r.split(",")[0], r.split(",")[1]]) for r in GOOD_ROWS],
        ),
        [],
        kind="ok",
        check=expect_good_rows,
        creates=frozenset({"new.h5"}),
    ),
]


def _create(folder: Path, name: str, data: object) -> None:
    with h5py.File(_s(folder), "r+") as h5:
        h5.create_dataset(name, data=data)


def _gzip(data: bytes) -> bytes:
    return gzip.compress(data, mtime=0)


def _task(
    folder: Path,
    replace: dict[str, str] | None = None,
    *,
    extra: str = "",
    cut_gaps: str | None = None,
) -> None:
    """task.yaml: the two-gap sample task with text replaced (each exactly once), lines
    appended, or its gaps list swapped."""
    text = TWO_GAPS.read_text()
    for old, new in (replace or {}).items():
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    if cut_gaps is not None:
        text = text[: text.index("gaps:")] + cut_gaps
    (folder / "task.yaml").write_text(text + extra, encoding="utf-8")


# -- running the corpus --------------------------------------------------------------------------
def make_base_session(folder: Path) -> Path:
    """The shared session: 2 simulated demonstrations, a fit (K = 2) and one assisted run."""
    folder.mkdir()
    steps = [
        [
            "record",
            "s.h5",
            "--profile",
            str(PAPER_PROFILE),
            "--task",
            str(TWO_GAPS),
            "--trials",
            "2",
        ],
        ["fit", "s.h5", "--k", "2"],
        ["assist", "--unchecked", "s.h5", "--trials", "1"],
    ]
    for argv in steps:
        result = run_forked(argv, folder)
        # assist exits 9 when a run touched a wall (the run is stored all the same)
        assert result.returncode in ((0, 9) if argv[0] == "assist" else (0,)), \
            (argv, result.stderr)
    return folder / "s.h5"


def _writable_again(root: Path) -> None:
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames:
            path = Path(dirpath, name)
            if not path.is_symlink():
                os.chmod(path, 0o755)
        for name in filenames:
            path = Path(dirpath, name)
            if not path.is_symlink() and path.is_file():
                os.chmod(path, 0o644)


def run_case(case: Case, root: Path, base: Path) -> Outcome:
    """Build the case's folder, snapshot it, run the CLI, snapshot it again."""
    folder = root / case.id
    folder.mkdir()
    if case.session:
        shutil.copy2(base, folder / "s.h5")
    for name, content in case.files.items():
        data = content if isinstance(content, bytes) else content.encode("utf-8")
        (folder / name).write_bytes(data)
    if case.prepare:
        case.prepare(folder)
    before = tree_state(folder)
    # Capabilities are dropped from the bounding set, which only an exec applies.
    runner = run_limited if case.drop_caps else run_forked
    result = runner(
        case.argv,
        folder,
        timeout=case.timeout,
        fsize=case.fsize(folder) if case.fsize else None,
        drop_caps=case.drop_caps,
        env_extra={k: v.replace("{folder}", str(folder)) for k, v in case.env.items()},
    )
    return Outcome(result, before, tree_state(folder), folder)


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory):
    root = tmp_path_factory.mktemp("adversarial")
    try:
        base = make_base_session(root / "_base")
        cases = [c for c in CASES if CAN_ENFORCE_PERMISSIONS or not c.drop_caps]
        # one after the other: each run is a child forked from this process (run_forked)
        yield {c.id: run_case(c, root, base) for c in cases}
    finally:
        _writable_again(root)


# -- the checks ----------------------------------------------------------------------------------
RAW_EXCEPTION = re.compile(
    r"\b(KeyError|ValueError|TypeError|OSError|RuntimeError|JSONDecodeError|AttributeError|"
    r"IndexError|MemoryError|OverflowError|ZeroDivisionError|UnicodeDecodeError|"
    r"RecursionError|ValidationError)\b"
)


def check_clean_exit(case: Case, result: Result) -> None:
    """No hang, no signal, no traceback, no internal error."""
    assert not result.timed_out, f"no answer within {case.timeout:g} s"
    assert result.returncode >= 0, f"killed by signal {-result.returncode}: {result.stderr}"
    text = result.stdout + result.stderr
    for bad in ("Traceback", "internal error", "Exception ignored"):
        assert bad not in text, text[-3000:]
    assert result.max_rss_mb < AS_LIMIT / MiB


def check_refusal(case: Case, out: Outcome) -> None:
    result = out.result
    text = result.stdout + result.stderr
    codes = case.code if isinstance(case.code, tuple) else (case.code,)
    assert result.returncode in codes, (result.returncode, result.stderr[-2000:])
    assert not RAW_EXCEPTION.search(text), text[-2000:]
    if case.argv[0] != "report":  # report lists the sessions it could not read on stdout
        assert result.stdout == "", result.stdout[-2000:]
    lines = result.stderr.strip().splitlines()
    assert 1 <= len(lines) <= case.max_lines, f"{len(lines)} lines: {result.stderr[:3000]}"
    assert lines[0].startswith("error: ") or lines[-1].startswith("error: "), result.stderr
    longest = max(len(line) for line in text.splitlines())
    assert longest <= MAX_LINE, f"a {longest}-character line: {text[:500]}..."
    for fragment in case.fragments:
        assert fragment in text, (fragment, text)
    if case.any_of:
        assert any(f in text for f in case.any_of), (case.any_of, text)
    assert out.after == out.before, _changes(out)


def _changes(out: Outcome) -> str:
    keys = sorted(set(out.before) | set(out.after))
    return "; ".join(
        f"{k}: {out.before.get(k)} -> {out.after.get(k)}"
        for k in keys
        if out.before.get(k) != out.after.get(k)
    )


def check_accepted(case: Case, out: Outcome) -> None:
    result = out.result
    assert result.returncode == 0, result.stderr
    changed = {k for k in set(out.before) | set(out.after) if out.before.get(k) != out.after.get(k)}
    assert changed <= set(case.creates), _changes(out)
    if case.check:
        case.check(out.folder, out)


def _params():
    for case in CASES:
        marks = [pytest.mark.xfail(strict=True, reason=case.xfail)] if case.xfail else []
        if case.drop_caps and not CAN_ENFORCE_PERMISSIONS:
            marks.append(
                pytest.mark.skip(
                    reason="root without CAP_SETPCAP: mode bits cannot be made to apply"
                )
            )
        yield pytest.param(case, id=case.id, marks=marks)


@pytest.mark.parametrize("case", list(_params()))
def test_adversarial(case: Case, outcomes: dict[str, Outcome]):
    out = outcomes[case.id]
    check_clean_exit(case, out.result)
    if case.kind == "fail":
        check_refusal(case, out)
    elif case.kind == "ok":
        check_accepted(case, out)
    else:
        assert case.check is not None
        case.check(out.folder, out)


def test_corpus_is_new_and_large_enough():
    import test_bad_inputs

    ids = [c.id for c in CASES]
    assert len(set(ids)) == len(ids), [i for i, n in Counter(ids).items() if n > 1]
    corpus = {c.id for c in test_bad_inputs.CASES}
    assert not set(ids) & corpus
    assert all(c.overlaps in corpus for c in CASES if c.overlaps)
    new = Counter(c.category for c in CASES if c.kind == "fail" and not c.overlaps)
    assert sum(new.values()) >= 60, new
    assert set(new) == {"sessions", "yaml", "csv"}


def test_durations_and_memory_are_recorded(outcomes: dict[str, Outcome]):
    """Every run finished within its bound and the address-space limit; prints the slowest
    and the biggest (``pytest -s`` shows them)."""
    rows = sorted(
        ((o.result.seconds, o.result.max_rss_mb, cid) for cid, o in outcomes.items()), reverse=True
    )
    lines = [f"{s:6.2f} s {m:7.1f} MB  {cid}" for s, m, cid in rows[:10]]
    biggest = max(rows, key=lambda r: r[1])
    lines.append(
        f"peak RSS {biggest[1]:.0f} MB ({biggest[2]}); total {sum(r[0] for r in rows):.0f}"
        f" s of CLI time over {len(rows)} runs"
    )
    print("\n" + "\n".join(lines))
    for seconds, _, cid in rows:
        case = next(c for c in CASES if c.id == cid)
        assert seconds <= case.timeout + 5, cid


# -- the 10-million-row CSV ----------------------------------------------------------------------
BIG_ROWS = 10_000_000


@pytest.fixture(scope="session")
def ten_million_row_csv(tmp_path_factory) -> Path:
    """~230 MB, under the 256 MiB size limit: 1.1 million distinct rows (time increasing),
    then a repeated 100000-row block up to 10 million rows."""
    path = tmp_path_factory.mktemp("big_csv") / "big.csv"
    head = 1_100_000
    with path.open("wb") as handle:
        handle.write(b"t,x1,x2\n")
        handle.write("".join(f"{i * 1e-4:.4f},0.1000,0.2000\n" for i in range(head)).encode())
        block = "".join(f"{(head + i) * 1e-4:.4f},0.1000,0.2000\n" for i in range(100_000)).encode()
        for _ in range((BIG_ROWS - head) // 100_000):
            handle.write(block)
    return path


@pytest.mark.slow
def test_ten_million_rows_are_refused_streaming(ten_million_row_csv: Path, tmp_path: Path):
    folder = tmp_path / "case"
    folder.mkdir()
    (folder / "profile.yaml").write_text(VALID_PROFILE)
    big_before = tree_state(ten_million_row_csv.parent)
    before = tree_state(folder)
    result = run_limited(
        ["record", "new.h5", "--profile", "profile.yaml", "--from-csv", str(ten_million_row_csv)],
        folder,
        timeout=TIMEOUT,
    )
    case = Case("csv-10-million-rows", "csv", [], timeout=TIMEOUT)
    check_clean_exit(case, result)
    assert result.returncode == 2, result.stderr
    assert result.stdout == ""
    assert "big.csv:1000002:" in result.stderr
    assert "more than 1000000 samples" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert result.seconds < TIMEOUT
    assert result.max_rss_mb < 800, f"peak RSS {result.max_rss_mb:.0f} MB: not streaming"
    assert tree_state(folder) == before  # no session, nothing but the lock file
    assert tree_state(ten_million_row_csv.parent) == big_before
