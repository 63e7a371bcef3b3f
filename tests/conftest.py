"""Shared helpers for the learning-pipeline tests: synthetic demonstrations, CSV and profile
writers, CLI runners (in-process, and in a real process) and a directory snapshot for
"nothing changed" checks."""

from __future__ import annotations

import contextlib
import fcntl
import functools
import hashlib
import importlib
import json
import logging
import operator
import os
import pkgutil
import shutil
import signal
import subprocess
import sys
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings

#: Hypothesis draws at random on every local run, so that new draws keep being explored; in
#: CI (the environment variable CI set, as .ci/run sets it) the "ci" profile draws the same
#: examples on every run (derandomize: a rare failing draw fails every CI run, or none,
#: never one in N), with no example database and no per-example deadline (a timing, which a
#: loaded machine would fail). A property's own @settings still set its example count.
settings.register_profile("ci", derandomize=True, database=None, deadline=None)
if os.environ.get("CI"):
    settings.load_profile("ci")

CORPUS = Path(__file__).parent / "corpus"
#: The suite never meets a seal key installed on this machine (``rlfd key init`` under the
#: user's config folder): sessions are plain-sealed unless a test names its own key file
#: (tests/test_files_keyed_seals.py). A path that does not exist; children inherit it.
os.environ["RLFD_SEAL_KEY_FILE"] = os.path.join(
    os.environ.get("TMPDIR", "/tmp"), f"rlfd-tests-{os.getpid()}-no-key", "seal.key")


def _checked_no_flush(fd: int) -> None:
    """os.fsync without the flush to disk: the descriptor is still checked (os.fstat raises
    OSError on a bad one, as fsync would)."""
    os.fstat(fd)


#: fsync makes a commit survive a power cut, which no test here causes or can see; on this
#: machine's disk it costs ~4 ms a call (far more while the other worker writes), two or
#: more per commit, thousands of commits. In the tests' own process (the in-process CLI runs
#: and library calls) the flush is skipped and the descriptor still checked; real processes
#: (run_cli_process, the hardening suites' children) keep real fsyncs, and so does this
#: process with RLFD_TEST_FSYNC=1.
if os.environ.get("RLFD_TEST_FSYNC") != "1":
    os.fsync = _checked_no_flush


def _cache_command_tree() -> None:
    """Build rlfd's click command tree once per test process, as a real process builds it
    once: typer rebuilds it from every command's type hints on each ``cli.run`` (~40 ms, the
    most of a short in-process run). Parsing a command line does not change the tree (click
    makes a new Context per run); ``cli.build_command.__wrapped__`` is the builder itself."""
    from rlfd_cli import cli

    if not hasattr(cli.build_command, "__wrapped__"):
        cli.build_command = functools.cache(cli.build_command)


_cache_command_tree()

#: Via points (m) of the synthetic reaching movement: a gentle S through a planar workspace.
VIA_POINTS = np.array([[0.00, 0.00], [0.08, 0.06], [0.16, 0.02], [0.24, 0.07], [0.30, 0.05]])

VALID_PROFILE = "patient_id: P-0001\nf_max: 10.0\nk_max: 1800.0\ntau: 0.15\n"


@dataclass(frozen=True)
class Demo:
    """One synthetic trial: t (N,) s from 0, position (N, 2) m, force (N, 2) N or None."""

    t: np.ndarray
    position: np.ndarray
    force: np.ndarray | None = None


def min_jerk(s: np.ndarray) -> np.ndarray:
    """Minimum-jerk time law 0 -> 1 (zero velocity and acceleration at both ends)."""
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def via_curve(u: np.ndarray, via: np.ndarray = VIA_POINTS) -> np.ndarray:
    """Smooth (C1, piecewise cubic Catmull-Rom) curve through the via points, u in [0, 1]."""
    n = via.shape[0] - 1
    padded = np.vstack([2 * via[0] - via[1], via, 2 * via[-1] - via[-2]])
    seg = np.clip((u * n).astype(int), 0, n - 1)
    s = (u * n - seg)[:, None]
    p0, p1, p2, p3 = padded[seg], padded[seg + 1], padded[seg + 2], padded[seg + 3]
    return 0.5 * ((2 * p1) + (-p0 + p2) * s + (2 * p0 - 5 * p1 + 4 * p2 - p3) * s**2
                  + (-p0 + 3 * p1 - 3 * p2 + p3) * s**3)


def make_demos(n_trials: int = 3, *, rate: float = 100.0, duration: float = 3.0,
               durations: list[float] | None = None, noise: float = 0.004, seed: int = 0,
               with_force: bool = False) -> list[Demo]:
    """Trials along the via-point curve with smooth trial-to-trial deviations of ``noise`` m
    (vanishing at start and goal), sampled at ``rate`` Hz. t is ``arange(N) / rate``."""
    rng = np.random.default_rng(seed)
    durations = durations or [duration] * n_trials
    demos = []
    for d in durations:
        n = round(d * rate) + 1
        t = np.arange(n) / rate
        u = min_jerk(t / t[-1])
        bump = np.sin(np.pi * u)[:, None]
        offset = noise * rng.standard_normal(2) * bump
        wobble = 0.25 * noise * rng.standard_normal(2) * np.sin(3 * np.pi * u)[:, None]
        position = via_curve(u) + offset + wobble
        force = None
        if with_force:
            force = np.column_stack([2.0 * np.sin(2 * np.pi * u), -1.0 * np.cos(np.pi * u)])
        demos.append(Demo(t, position, force))
    return demos


def write_csv(path: Path, demo: Demo, header: str | None = None) -> Path:
    """Write a trial CSV with shortest round-trip float text (so values read back exactly)."""
    columns = [demo.t, demo.position[:, 0], demo.position[:, 1]]
    names = ["t", "x1", "x2"]
    if demo.force is not None:
        columns += [demo.force[:, 0], demo.force[:, 1]]
        names += ["f1", "f2"]
    lines = [header or ",".join(names)]
    for row in zip(*(c.tolist() for c in columns), strict=True):
        lines.append(",".join(repr(v) for v in row))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def write_demo_csvs(folder: Path, demos: list[Demo], stem: str = "trial") -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    return [write_csv(folder / f"{stem}{i + 1}.csv", d) for i, d in enumerate(demos)]


def write_profile(path: Path, text: str = VALID_PROFILE) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


#: Module state that lives for one process, i.e. for one command: emptied before every
#: in-process run (tests/test_cli_harness.py checks that each one still exists). Every
#: module-level set, list and dict of rlfd_cli is also put back after the run as it was.
PER_PROCESS_STATE = (
    ("rlfd_cli.diagnostics", "_seen"),  # warnings already printed once
    ("rlfd_cli.files.identity", "_INPUTS"),  # files this command reads
    ("rlfd_cli.files.opening", "_STRUCTURE_CHECKED"),  # files found self-contained
    ("rlfd_cli.interrupts", "_WORKING_COPIES"),  # working copies to remove on Ctrl-C
    ("rlfd_cli.interrupts", "_COMMITTED"),  # what this command committed (the Ctrl-C note)
)
#: The loggers rlfd_cli.diagnostics configures.
LOGGERS = ("matplotlib", "PIL", "h5py", "fontTools")
#: CPython's warning filters when no -W option is given (what a fresh ``python -m`` has).
DEFAULT_WARNING_FILTERS = (("default", DeprecationWarning, "__main__"),
                           ("ignore", DeprecationWarning, ""),
                           ("ignore", PendingDeprecationWarning, ""),
                           ("ignore", ImportWarning, ""), ("ignore", ResourceWarning, ""))


def _clear_process_state() -> None:
    for module_name, name in PER_PROCESS_STATE:
        module = sys.modules.get(module_name)
        if module is not None and hasattr(module, name):
            getattr(module, name).clear()
    interrupts = sys.modules.get("rlfd_cli.interrupts")
    if interrupts is not None:
        interrupts.pressed = False


@functools.cache
def _import_all() -> None:
    """Import every module of rlfd_cli once, so that the state of each is on record before
    a run (a module first imported by a command would otherwise keep what that run put in
    it)."""
    import rlfd_cli

    for info in pkgutil.walk_packages(rlfd_cli.__path__, "rlfd_cli."):
        if info.name != "rlfd_cli.__main__":
            importlib.import_module(info.name)


def _module_containers() -> list[tuple[set | list | dict, set | list | dict]]:
    """(object, shallow copy) of every module-level set, list and dict of rlfd_cli, each
    object once: every module's ``__builtins__`` is the one builtins dict, and a container
    one module imports from another is the same object (copied and compared once, not once
    per module that names it: ~150 copies of the 157-item builtins dict were 9/10 of the
    harness's cost per run)."""
    _import_all()
    out, seen = [], set()
    for name, module in list(sys.modules.items()):
        if name == "rlfd_cli" or name.startswith("rlfd_cli."):
            for value in vars(module).values():
                if type(value) in (set, list, dict) and id(value) not in seen:
                    seen.add(id(value))
                    out.append((value, value.copy()))
    return out


def _same(value: set | list | dict, saved: set | list | dict) -> bool:
    """Whether a container still holds what it held, item by item by identity (its items may
    be numpy arrays, e.g. the model's scratch arrays, which ``==`` would compare by element)."""
    if isinstance(value, set):
        return value == saved
    if len(value) != len(saved):
        return False
    if isinstance(value, dict):  # (map/operator.is_: in C, as some caches hold 10^4 items)
        assert isinstance(saved, dict)
        return value.keys() == saved.keys() and all(
            map(operator.is_, value.values(), map(saved.__getitem__, value)))
    assert isinstance(saved, list)
    return all(map(operator.is_, value, saved))


def _restore(containers: list[tuple[set | list | dict, set | list | dict]]) -> None:
    for value, saved in containers:
        if _same(value, saved):
            continue
        value.clear()
        if isinstance(value, list):
            value.extend(saved)
        else:
            value.update(saved)


@contextlib.contextmanager
def _as_fresh_process(args: list[str], cwd: Path | None) -> Iterator[None]:
    """Run the body as ``python -m rlfd_cli ARGS`` would start, and undo what it changed
    in this process afterwards: cwd, environment, sys.argv, signal handlers and the alarm
    timer, sys.unraisablehook, warning filters and display, the loggers rlfd configures,
    rlfd's per-process state and verbosity, and matplotlib's open figures."""
    from rlfd_cli import console

    saved_env = dict(os.environ)
    saved_cwd = os.getcwd()
    saved_argv = sys.argv[:]
    saved_signals = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGALRM)}
    saved_hook = sys.unraisablehook
    saved_loggers = {name: (logging.getLogger(name).handlers[:], logging.getLogger(name).level,
                            logging.getLogger(name).propagate) for name in LOGGERS}
    containers = _module_containers()
    _clear_process_state()
    try:
        with warnings.catch_warnings():
            warnings.resetwarnings()
            for action, category, module in DEFAULT_WARNING_FILTERS:
                warnings.filterwarnings(action, category=category, module=module, append=True)
            if cwd is not None:
                os.chdir(cwd)
            main = Path(sys.modules["rlfd_cli"].__file__).with_name("__main__.py")
            sys.argv = [str(main), *args]
            yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        for sig, handler in saved_signals.items():
            signal.signal(sig, handler)
        sys.unraisablehook = saved_hook
        for name, (handlers, level, propagate) in saved_loggers.items():
            logger = logging.getLogger(name)
            logger.handlers[:] = handlers
            logger.setLevel(level)
            logger.propagate = propagate
        sys.argv = saved_argv
        os.chdir(saved_cwd)
        if os.environ != saved_env:
            os.environ.clear()
            os.environ.update(saved_env)
        console.set_verbosity(console.NORMAL)
        _restore(containers)
        interrupts = sys.modules.get("rlfd_cli.interrupts")
        if interrupts is not None:
            interrupts.pressed = False
        pyplot = sys.modules.get("matplotlib.pyplot")
        if pyplot is not None:
            pyplot.close("all")


def run_cli(*args: str | os.PathLike, cwd: Path | None = None,
            timeout: float | None = None) -> subprocess.CompletedProcess:
    """Run ``rlfd ARGS`` in this process, as ``python -m rlfd_cli ARGS`` would (stdin empty,
    RLFD_DEBUG unset, MPLBACKEND=Agg): the same entry point (``cli.invoke``) with its
    exit code, text stdout and stderr in a CompletedProcess. ``timeout`` is accepted for
    the subprocess variant's sake and not enforced here. For what needs a real process
    (signals, locks, kills, start-up, concurrency) use :func:`run_cli_process`."""
    from typer.testing import CliRunner

    from rlfd_cli import cli

    argv = [str(a) for a in args]
    with _as_fresh_process(argv, cwd), CliRunner().isolation(
            env={"RLFD_DEBUG": None, "MPLBACKEND": "Agg"}) as (out, err, _):
        try:
            code = cli.invoke(argv)
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
        stdout, stderr = out.getvalue(), err.getvalue()
    return subprocess.CompletedProcess(["rlfd", *argv], code, stdout.decode("utf-8", "replace"),
                                       stderr.decode("utf-8", "replace"))


def run_cli_process(*args: str | os.PathLike, cwd: Path | None = None,
                    timeout: float = 120) -> subprocess.CompletedProcess:
    """Run ``python -m rlfd_cli ARGS`` in a subprocess; text stdout/stderr captured."""
    env = {k: v for k, v in os.environ.items() if k != "RLFD_DEBUG"}
    env["MPLBACKEND"] = "Agg"
    return subprocess.run([sys.executable, "-m", "rlfd_cli", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout, env=env,
                          stdin=subprocess.DEVNULL)


def snapshot(folder: Path, *, ignore_locks: bool = True) -> dict[str, tuple[str, int]]:
    """sha256 and mtime (ns) of every file under ``folder`` (lock files optionally left out:
    a writer rewrites its ``.<session>.lock`` by design)."""
    out = {}
    for path in sorted(folder.rglob("*")):
        if not path.is_file():
            continue
        if ignore_locks and path.name.startswith(".") and path.name.endswith(".lock"):
            continue
        out[str(path.relative_to(folder))] = (hashlib.sha256(path.read_bytes()).hexdigest(),
                                              path.stat().st_mtime_ns)
    return out


def file_bytes(path: Path) -> bytes:
    return Path(path).read_bytes()


def flip_byte(path: Path, dataset: str, at: int = 9, mask: int = 0x10) -> None:
    """Flip bits of one byte inside ``dataset``'s stored data on disk (contiguous or the
    first chunk of a chunked/compressed dataset), found with h5py's low-level offsets."""
    import h5py

    with h5py.File(path, "r") as h5:
        dsid = h5[dataset].id
        offset = dsid.get_offset()
        size = dsid.get_storage_size()
        if offset is None:  # chunked: the first chunk's bytes
            info = dsid.get_chunk_info(0)
            offset, size = info.byte_offset, info.size
    assert offset is not None and size > 0
    at = min(at, size - 1)
    with Path(path).open("r+b") as handle:
        handle.seek(offset + at)
        byte = handle.read(1)[0]
        handle.seek(offset + at)
        handle.write(bytes([byte ^ mask]))


def corrupt_message(dataset: str) -> tuple[str, ...]:
    """The IntegrityError texts a damaged dataset may give: checksum mismatch for raw data,
    or a read failure when the damage breaks a compressed chunk."""
    return (f"checksum mismatch in /{dataset}", f"cannot read /{dataset}")


#: The bundled sample session (read only: tests copy it, :func:`sample_session`).
SAMPLE_SESSION = Path(__file__).resolve().parents[1] / "sample_data" / "session.h5"


@pytest.fixture
def sample_session(tmp_path: Path) -> Path:
    """``tmp_path``/s.h5, a copy of the bundled sample session, for a test that may write
    into it (check, assist and note do)."""
    return Path(shutil.copyfile(SAMPLE_SESSION, tmp_path / "s.h5"))


@pytest.fixture(scope="session")
def adversarial_base(tmp_path_factory) -> Path:
    """The adversarial corpora's shared session (adversarial_helpers.make_base_session: two
    simulated demonstrations, a fit, one assisted run), made once per test process. Cases and
    tests work on copies (adversarial_helpers.copy_base); nothing writes to this one."""
    from adversarial_helpers import make_base_session

    return make_base_session(tmp_path_factory.mktemp("adversarial-base") / "base")


#: Command lines :class:`SharedRuns` runs once -> the output folder each makes in its cwd.
SHARED_OUTPUTS = {("demo", "--out", "rlfd-demo"): "rlfd-demo"}


class SharedRuns:
    """``rlfd ARGS`` for command lines whose run depends on nothing in their folder and writes
    only its own output folder there (the demo: it reads its bundled defaults), run once per
    test run and shared by every xdist worker: the first caller runs it in-process (as
    :func:`run_cli`) in a fresh folder under a lock, and every caller gets that run's exit code,
    stdout and stderr and a copy of the output folder in its own ``cwd``. Any other command
    line, or a ``cwd`` that already holds the output folder, is run as :func:`run_cli` runs it.
    """

    def __init__(self, root: Path) -> None:
        self.root = root

    def __call__(self, *args: str | os.PathLike, cwd: Path) -> subprocess.CompletedProcess:
        argv = [str(a) for a in args]
        out = SHARED_OUTPUTS.get(tuple(argv))
        if out is None or (cwd / out).exists():
            return run_cli(*argv, cwd=cwd)
        folder, record = self.run_once(argv)
        code, stdout, stderr = json.loads(record.read_text("utf-8"))
        if (folder / out).exists():
            shutil.copytree(folder / out, cwd / out, symlinks=True)
        return subprocess.CompletedProcess(["rlfd", *argv], code, stdout, stderr)

    def run_once(self, argv: list[str]) -> tuple[Path, Path]:
        """(the folder the one run ran in, the JSON record of its exit code and output)."""
        key = hashlib.sha256("\0".join(argv).encode()).hexdigest()[:16]
        folder, record = self.root / key, self.root / f"{key}.json"
        with (self.root / f"{key}.lock").open("w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)  # another worker may be running it: wait
            if not record.exists():
                folder.mkdir()
                done = run_cli(*argv, cwd=folder)
                record.write_text(json.dumps([done.returncode, done.stdout, done.stderr]),
                                  "utf-8")
        return folder, record


@pytest.fixture(scope="session")
def shared_runs(tmp_path_factory) -> SharedRuns:
    """:class:`SharedRuns` in a folder all workers of this test run share (the parent of
    each worker's base temporary folder under xdist)."""
    base = tmp_path_factory.getbasetemp()
    root = (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "shared-runs"
    root.mkdir(exist_ok=True)
    return SharedRuns(root)


# -- the order the workers get the files in ---------------------------------------------------
#: Seconds each test file took, summed over its tests' setup, call and teardown (written by
#: ``RLFD_WRITE_FILE_SECONDS=1 pytest``, which measures the run it is part of). The files are
#: handed to the xdist workers longest first, so that no long file starts last while the
#: other worker has nothing left to do (with --dist loadfile a file runs wholly on one worker;
#: pyproject's addopts turns off xdist's own reordering by test count). A file the table does
#: not know comes last; a stale table costs only balance, never a test.
FILE_SECONDS = Path(__file__).with_name("file_seconds.json")
_seconds_seen: dict[str, float] = {}


def pytest_collection_modifyitems(config, items) -> None:
    known = json.loads(FILE_SECONDS.read_text("utf-8")) if FILE_SECONDS.exists() else {}
    items.sort(key=lambda item: -known.get(item.path.name, 0.0))  # stable: files stay whole


def pytest_runtest_logreport(report) -> None:
    name = report.nodeid.split("::", 1)[0].rsplit("/", 1)[-1]
    _seconds_seen[name] = _seconds_seen.get(name, 0.0) + report.duration


def pytest_sessionfinish(session) -> None:
    if os.environ.get("RLFD_WRITE_FILE_SECONDS") != "1" or hasattr(session.config, "workerinput"):
        return  # only the controller (or a run without xdist) has every file's reports
    table = {k: round(v, 1) for k, v in sorted(_seconds_seen.items(), key=lambda kv: -kv[1])}
    FILE_SECONDS.write_text(json.dumps(table, indent=0) + "\n", "utf-8")
