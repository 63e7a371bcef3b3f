"""The machinery of the adversarial corpora (tests/test_adversarial_*.py, one file per class
of attack: structure, seals, audit, values, filesystem, inputs, processes).

Every case builds its own folder (from one real session made by ``rlfd record/fit/assist``,
built once per test process: conftest's ``adversarial_base``), runs the CLI there in one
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
right. Cases that reveal a bug are strict xfails whose reason says expected vs actual. Cases
repeating one of test_bad_inputs.py's inputs say so in ``overlaps`` and are not counted as new.

Sessions are tampered with as a third-party writer following docs/session-format.md would
(:func:`tamper`, :func:`set_attr`, :func:`rewrite`): checksums and attribute seals are
recomputed, so only the value checks can catch them.

Each case's process is forked from the test process (:func:`run_forked`: its own pid, session,
limits and descriptors, the state of a fresh ``python -m rlfd_cli``, but no interpreter start-up
and imports, which cost about a second each), one after the other from each file's module
fixture (:func:`corpus_outcomes`); a permission case's child drops the DAC capabilities from
its own sets (capset(2)) and from the bounding set. What must be a real interpreter (the
10-million-row CSV whose peak RSS is judged) runs as ``python -m rlfd_cli`` (:func:`run_limited`).
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import gc
import hashlib
import json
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
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np
import pytest

from conftest import VALID_PROFILE, _import_all, flip_byte
from rlfd_cli.files.hdf5_data import STRING
from rlfd_cli.files.sealing import array_digest, seal, text_digest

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
            for cap in _DAC_CAPS:  # what an exec could regain
                _LIBC.prctl(_PR_CAPBSET_DROP, cap, 0, 0, 0)
            _drop_own_caps(_DAC_CAPS)  # what this process has now (a fork, no exec)

    return preexec


_CAP_VERSION_3 = 0x20080522  # _LINUX_CAPABILITY_VERSION_3: two 32-bit words per set


class _CapHeader(ctypes.Structure):
    _fields_ = [("version", ctypes.c_uint32), ("pid", ctypes.c_int)]


class _CapData(ctypes.Structure):
    _fields_ = [("effective", ctypes.c_uint32), ("permitted", ctypes.c_uint32),
                ("inheritable", ctypes.c_uint32)]


def _drop_own_caps(caps: tuple[int, ...]) -> None:
    """Clear ``caps`` (each < 32) from this process's effective, permitted and inheritable
    sets (capget/capset(2)), so that mode bits apply to it from now on; OSError if refused."""
    header, data = _CapHeader(_CAP_VERSION_3, 0), (_CapData * 2)()
    if _LIBC.capget(ctypes.byref(header), data) != 0:
        raise OSError(ctypes.get_errno(), "capget")
    mask = ~sum(1 << cap for cap in caps) & 0xFFFFFFFF
    data[0].effective &= mask
    data[0].permitted &= mask
    data[0].inheritable &= mask
    if _LIBC.capset(ctypes.byref(header), data) != 0:
        raise OSError(ctypes.get_errno(), "capset")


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
    from rlfd_cli import cli

    cli.build_command()  # conftest caches the command tree: built once here, not per child
    sys.stdout.flush()
    sys.stderr.flush()
    start = time.monotonic()
    # The objects that exist before the fork are frozen (kept out of every collection) in
    # the child: its collections, and the one at its end that stands for a real exit's, see
    # only what the command made. Walking pytest's whole heap instead cost ~85 ms a child
    # (the collection, and a copy of every page it touched) of ~110 ms for `rlfd --version`.
    gc.freeze()
    pid = os.fork()
    if pid != 0:
        gc.unfreeze()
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
    category: str  # "sessions", "yaml", "csv", or the class (corpus_case, command_matrix)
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
    #: folders the environment points the run at (a cache): a refusal may change them
    scratch: tuple[str, ...] = ()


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


def copy_base(base: Path, folder: Path) -> Path:
    """A copy of the shared session (conftest's ``adversarial_base``) as ``folder``/s.h5;
    ``folder`` is made."""
    folder.mkdir(parents=True)
    return Path(shutil.copy2(base, folder / "s.h5"))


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
    result = run_forked(
        case.argv,
        folder,
        timeout=case.timeout,
        fsize=case.fsize(folder) if case.fsize else None,
        drop_caps=case.drop_caps,
        env_extra={k: v.replace("{folder}", str(folder)) for k, v in case.env.items()},
    )
    return Outcome(result, before, tree_state(folder), folder)


def corpus_outcomes(cases: list[Case], base: Path, root: Path) -> Iterator[dict[str, Outcome]]:
    """Run every case (one after the other: each run is a child forked from this process,
    :func:`run_forked`) in its own folder under ``root``, from a copy of ``base``; yields
    {case id: outcome}, then makes the folders writable again for pytest to remove."""
    try:
        yield {c.id: run_case(c, root, base) for c in cases
               if CAN_ENFORCE_PERMISSIONS or not c.drop_caps}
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
    before = {k: v for k, v in out.before.items() if not k.startswith(case.scratch)}
    after = {k: v for k, v in out.after.items() if not k.startswith(case.scratch)}
    assert after == before, _changes(Outcome(out.result, before, after, out.folder))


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


def corpus_params(cases: list[Case]) -> list:
    """One pytest param per case, id the case's id (strict xfail where it names a bug)."""
    out = []
    for case in cases:
        marks = [pytest.mark.xfail(strict=True, reason=case.xfail)] if case.xfail else []
        if case.drop_caps and not CAN_ENFORCE_PERMISSIONS:
            marks.append(
                pytest.mark.skip(
                    reason="root without CAP_SETPCAP: mode bits cannot be made to apply"
                )
            )
        out.append(pytest.param(case, id=case.id, marks=marks))
    return out


def check_case(case: Case, out: Outcome) -> None:
    """What the module docstring requires of one case's run."""
    check_clean_exit(case, out.result)
    if case.kind == "fail":
        check_refusal(case, out)
    elif case.kind == "ok":
        check_accepted(case, out)
    else:
        assert case.check is not None
        case.check(out.folder, out)


def check_durations(cases: list[Case], outcomes: dict[str, Outcome]) -> None:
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
    bounds = {c.id: c.timeout for c in cases}
    for seconds, _, cid in rows:
        assert seconds <= bounds[cid] + 5, cid


# -- preparing files ---------------------------------------------------------------------------
def reseal(path: Path) -> None:
    """Reseal every object, as a writer that follows the format would."""
    with h5py.File(path, "r+") as h5:
        reseal_open(h5)


def reseal_open(h5: h5py.File) -> None:
    seal(h5)
    h5.visititems(lambda _, item: seal(item))


def tamper(edit) -> callable:
    """Apply ``edit(h5)`` to s.h5, then reseal everything (in the same open file: reopening
    it at once can fail on HDF5's file lock while the edit's objects are still alive)."""

    def prepare(folder: Path) -> None:
        with h5py.File(_s(folder), "r+") as h5:
            edit(h5)
            reseal_open(h5)

    return prepare


def put_array(h5: h5py.File, name: str, array: np.ndarray) -> None:
    """Replace dataset ``name`` with ``array`` (valid checksum, same units)."""
    old = h5[name]
    units = old.attrs.get("units", "")
    parent, base = old.parent, name.rsplit("/", 1)[-1]
    del parent[base]
    new = parent.create_dataset(base, data=array)
    new.attrs["units"] = units
    new.attrs["sha256"] = array_digest(np.asarray(array))


def scale_dataset(name: str, factor: float):
    return tamper(lambda h5: put_array(h5, name, h5[name][()] * factor))


def copy_as(name: str):
    def prepare(folder: Path) -> None:
        shutil.copyfile(_s(folder), folder / name)

    return prepare


def rename_to(name: str):
    def prepare(folder: Path) -> None:
        os.replace(_s(folder), folder / name)

    return prepare


def link_in(folder_name: str, link_name: str, *, hard: bool):
    def prepare(folder: Path) -> None:
        (folder / folder_name).mkdir(exist_ok=True)
        target = folder / folder_name / link_name
        if hard:
            os.link(_s(folder), target)
        else:
            target.symlink_to(Path("..") / "s.h5")

    return prepare


def rewrite_profile_yaml(group: str, old: str, new: str, attr: tuple[str, float] | None):
    """Change the profile YAML stored at ``group`` (and optionally one attribute)."""

    def edit(h5: h5py.File) -> None:
        text = h5[f"{group}/yaml"][()].decode()
        assert old in text, (old, text)
        text = text.replace(old, new)
        del h5[f"{group}/yaml"]
        ds = h5[group].create_dataset("yaml", data=text, dtype=STRING)
        ds.attrs["sha256"] = text_digest(text)
        if attr:
            h5[group].attrs[attr[0]] = attr[1]

    return tamper(edit)


def schedule_grid(step: float, *, dt_attr: float | None = None):
    def edit(h5: h5py.File) -> None:
        t = h5["model/schedule/t"][()]
        put_array(h5, "model/schedule/t", np.arange(t.shape[0]) * step)
        if dt_attr is not None:
            h5["model/schedule"].attrs["dt"] = dt_attr

    return tamper(edit)


def edit_audit(transform):
    """Rewrite the audit log with ``transform(entries)``, rechained and resealed."""

    def edit(h5: h5py.File) -> None:
        entries = [json.loads(x) for x in h5["audit"][()]]
        entries = transform(entries)
        lines, previous = [], ""
        for seq, entry in enumerate(entries):
            entry["seq"], entry["prev_sha256"] = seq, previous
            line = json.dumps(entry, sort_keys=True)
            previous = text_digest(line)
            lines.append(line)
        del h5["audit"]
        log = h5.create_dataset("audit", data=np.array(lines, dtype=object), dtype=STRING,
                                maxshape=(None,), chunks=(64,))
        log.attrs["sha256"] = text_digest("\n".join(lines))
        h5.attrs["audit_entries"] = len(lines)
        h5.attrs["audit_head_sha256"] = previous

    return tamper(edit)


def drop_field(entries: list[dict]) -> list[dict]:
    del entries[0]["user"]
    return entries


def add_external_link(target: str, *, fifo: bool = False):
    def prepare(folder: Path) -> None:
        if fifo:
            os.mkfifo(folder / target)
        else:
            shutil.copyfile(_s(folder), folder / target)
        with h5py.File(_s(folder), "r+") as h5:
            h5["demonstrations/demo_001/extra"] = h5py.ExternalLink(target, "/profile/yaml")
            reseal_open(h5)

    return prepare


def add_soft_link(h5: h5py.File) -> None:
    h5["demonstrations/demo_001/alias"] = h5py.SoftLink("/demonstrations/demo_001/t")


def add_virtual(source: str, *, fifo: bool):
    def prepare(folder: Path) -> None:
        if fifo:
            os.mkfifo(folder / source)
        else:
            with h5py.File(folder / source, "w") as other:
                other.create_dataset("data", data=np.zeros(10))
        with h5py.File(_s(folder), "r+") as h5:
            layout = h5py.VirtualLayout(shape=(10,), dtype="f8")
            layout[:] = h5py.VirtualSource(source, "data", shape=(10,))
            ds = h5["demonstrations/demo_001"].create_virtual_dataset("virtual", layout)
            ds.attrs["units"] = "s"
            ds.attrs["sha256"] = array_digest(np.zeros(10))
            reseal_open(h5)

    return prepare


def add_external_storage(folder: Path) -> None:
    (folder / "raw.bin").write_bytes(np.zeros(10).tobytes())
    with h5py.File(_s(folder), "r+") as h5:
        ds = h5["demonstrations/demo_001"].create_dataset(
            "raw", shape=(10,), dtype="<f8", external=[("raw.bin", 0, 80)])
        ds.attrs["units"] = "s"
        ds.attrs["sha256"] = array_digest(np.zeros(10))
        reseal_open(h5)


def add_unallocated(shape: tuple[int, ...], **kw):
    def edit(h5: h5py.File) -> None:
        ds = h5["demonstrations/demo_001"].create_dataset("declared", shape=shape,
                                                           dtype="f8", **kw)
        ds.attrs["units"] = "m"
        ds.attrs["sha256"] = "0" * 64

    return tamper(edit)


# -- the cases ---------------------------------------------------------------------------------
CMDS = {
    "inspect": ["inspect", "s.h5"],
    "verify": ["inspect", "s.h5", "--verify"],
    "assist": ["assist", "--unchecked", "s.h5", "--trials", "1"],
    "report": ["report", "s.h5", "--out", "out"],
    "fit": ["fit", "s.h5", "--k", "2"],
    "record": ["record", "s.h5", "--from-csv", "new.csv"],
}


def command_matrix(cls: str, id: str, commands: str, fragments: list[str], prepare, *,
           code: int = 4, timeout: float = TIMEOUT, **kw) -> list[Case]:
    """One case per command; ``report`` lists the session as failed (exit 6)."""
    out = []
    lines = kw.pop("max_lines", None)
    for command in commands.split():
        out.append(Case(f"{cls}-{id}-{command}", cls, list(CMDS[command]),
                        ["s.h5", *fragments], 6 if command == "report" else code,
                        files={"new.csv": NEW_CSV}, session=True, prepare=prepare,
                        timeout=timeout,
                        max_lines=lines or (4 if command == "verify" else 1), **kw))
    return out


def corpus_case(cls: str, id: str, argv: list[str], fragments: list[str], *, code: int = 2,
         **kw) -> Case:
    kw.setdefault("session", True)
    return Case(f"{cls}-{id}", cls, argv, fragments, code, **kw)



SAME = "is the same file as the input"
EVERY = "inspect verify assist report"
#: s: inputs that used to hang (FIFO sources) must be refused well within this
SOURCE_HANG = 8.0

