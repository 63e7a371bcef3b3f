"""The robot link (issue 21): the wire format, rlfd's watchdog against a scripted robot
socket, and assist/record over a real emulator process on a free loopback port.

Every emulator is started by the test itself (``--port 0``: the OS picks a free port, which
the emulator prints), bound to 127.0.0.1, and stopped with SIGINT; every wait is bounded.

The emulator runs in real time, so the runs through it are of a short task
(tests/robot_link_task.yaml: the bundled layout with a 2 s movement and wider gaps) and of a
session fitted to it once per module (``short_session``): about 4 s a run instead of the
bundled task's 12 s, through the same link, watchdog, faults and replay.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import zlib
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import run_cli
from rlfd_cli import cli
from rlfd_cli.files.session import read_session
from rlfd_cli.robot import protocol as p
from rlfd_cli.robot.interface import ProtectiveStopError
from rlfd_cli.robot.udp import LINK_TIMEOUT_S, UdpRobot

ROOT = Path(__file__).resolve().parents[1]
SESSION = ROOT / "sample_data" / "session.h5"
TASK = ROOT / "sample_data" / "task_two_gaps.yaml"
PROFILE = ROOT / "profiles" / "paper.yaml"
#: The short task the emulator's runs use (a run of about 4 s at 1 kHz in real time).
SHORT_TASK = Path(__file__).with_name("robot_link_task.yaml")


# -- 1. the wire format ---------------------------------------------------------------------
STATE = p.State(p.STATUS_ENABLED, 7, 6, 0.007, 0.1, 0.2, 1.5, -2.5, 3.0, -4.0)
COMMAND = p.Command(p.MODE_POSITION, 9, 7, 0.11, 0.21)


def test_datagrams_have_the_documented_sizes_and_round_trip():
    assert p.STATE_SIZE == 76 and p.COMMAND_SIZE == 44
    data = p.pack_state(STATE)
    assert len(data) == 76 and data[:4] == b"RLFS"
    # little-endian fields at the documented offsets, CRC32 of the rest at the end
    assert int.from_bytes(data[4:6], "little") == p.VERSION
    assert int.from_bytes(data[8:12], "little") == 7
    assert int.from_bytes(data[-4:], "little") == zlib.crc32(data[:-4])
    assert p.unpack_state(data) == STATE
    assert p.unpack_command(p.pack_command(COMMAND)) == COMMAND


@settings(max_examples=200, deadline=None)
@given(st.data())
def test_any_damaged_datagram_is_refused(data):
    good = p.pack_state(STATE) if data.draw(st.booleans()) else p.pack_command(COMMAND)
    unpack = p.unpack_state if good[:4] == b"RLFS" else p.unpack_command
    kind = data.draw(st.sampled_from(["flip", "short", "long"]))
    if kind == "flip":  # CRC32 detects every error burst up to 32 bits
        k = data.draw(st.integers(0, len(good) - 1))
        bad = good[:k] + bytes([good[k] ^ data.draw(st.integers(1, 255))]) + good[k + 1:]
    elif kind == "short":
        bad = good[:data.draw(st.integers(0, len(good) - 1))]
    else:
        bad = good + data.draw(st.binary(min_size=1, max_size=8))
    assert unpack(bad) is None


def test_other_version_magic_and_mode_are_refused():
    body = bytearray(p.pack_command(COMMAND)[:-4])
    body[4:6] = (p.VERSION + 1).to_bytes(2, "little")
    assert p.unpack_command(bytes(body) + zlib.crc32(body).to_bytes(4, "little")) is None
    assert p.unpack_state(p.pack_command(COMMAND)) is None  # a command is not a state
    assert p.unpack_command(p.pack_command(p.Command(99, 1, 1))) is None


@pytest.mark.parametrize("text", ["udp://127.0.0.1", "tcp://127.0.0.1:5", "udp://:5",
                                  "udp://h:0", "udp://h:70000", "udp://h:x"])
def test_bad_robot_addresses_are_refused(text):
    with pytest.raises(ValueError):
        p.parse_address(text)
    assert p.parse_address("udp://127.0.0.1:9870") == ("127.0.0.1", 9870)


# -- 2. rlfd's side against a scripted robot socket ------------------------------------------
class ScriptedRobot:
    """A UDP socket on loopback that plays the robot: sends states, reads commands."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(2.0)
        self.port = self.sock.getsockname()[1]
        self.peer = None

    def accept_start(self) -> p.Command:
        data, self.peer = self.sock.recvfrom(512)
        command = p.unpack_command(data)
        assert command is not None and command.mode == p.MODE_START
        return command

    def send(self, seq: int, status: int = p.STATUS_ENABLED, x=(0.1, 0.1), f=(0.0, 0.0),
             raw: bytes | None = None) -> None:
        data = raw if raw is not None else p.pack_state(
            p.State(status, seq, 0, seq * 1e-3, x[0], x[1], f[0], f[1], 0.0, 0.0))
        self.sock.sendto(data, self.peer)

    def commands(self) -> list[p.Command]:
        out = []
        self.sock.setblocking(False)
        with contextlib.suppress(BlockingIOError):
            while True:
                out.append(p.unpack_command(self.sock.recv(512)))
        self.sock.settimeout(2.0)
        return out


@pytest.fixture
def scripted():
    robot = ScriptedRobot()
    link = UdpRobot("127.0.0.1", robot.port, workspace=((0.0, 0.4), (0.0, 0.3)))
    yield robot, link
    link.sock.close()
    robot.sock.close()


def start(robot: ScriptedRobot, link: UdpRobot) -> None:
    import threading

    def answer() -> None:
        robot.accept_start()
        robot.send(0)

    thread = threading.Thread(target=answer)
    thread.start()
    link.start(3, 100)
    thread.join(5)


def test_duplicated_reordered_corrupt_short_and_foreign_datagrams_are_ignored_and_counted(
        scripted):
    robot, link = scripted
    start(robot, link)
    assert link.read()[:2] == (0.1, 0.1)
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stranger.bind(("127.0.0.1", 0))
    good = p.pack_state(p.State(p.STATUS_ENABLED, 5, 0, 0.005, 0.3, 0.2, 0.0, 0.0, 0, 0))
    stranger.sendto(p.pack_state(p.State(p.STATUS_ENABLED, 1, 0, 0, 9.0, 9.0, 0, 0, 0, 0)),
                    link.sock.getsockname())  # a valid datagram from another address
    robot.send(0)  # duplicate of the first
    robot.send(2, x=(0.12, 0.1))
    robot.send(1)  # reordered: older than 2
    robot.send(0, raw=good[:-1])  # short
    robot.send(0, raw=good[:10] + bytes([good[10] ^ 1]) + good[11:])  # corrupt
    robot.send(5, raw=good)  # 3 and 4 lost; 1 came after 2: never used, so dropped too
    assert link.read()[:2] == (0.12, 0.1)  # tick 1 (lost): the next state's reading held
    assert link.read()[:2] == (0.12, 0.1)  # tick 2
    assert [link.read()[:2] for _ in range(3)] == [(0.3, 0.2)] * 3  # ticks 3, 4 (lost), 5
    stats = link.link_stats()
    assert {k: stats[k] for k in ("duplicated", "reordered", "corrupt", "foreign",
                                  "dropped")} == {"duplicated": 1, "reordered": 1,
                                                  "corrupt": 2, "foreign": 1, "dropped": 3}
    stranger.close()


def test_commands_echo_the_state_they_answer_and_a_stop_commands_zero(scripted):
    robot, link = scripted
    start(robot, link)
    link.read()
    link.command(0.11, 0.12)
    link.tick()
    robot.send(1)
    link.read()
    link.stop()
    sent = [c for c in robot.commands() if c.mode != p.MODE_START]
    assert (sent[0].mode, sent[0].echo, sent[0].x1, sent[0].x2) == (p.MODE_POSITION, 0,
                                                                      0.11, 0.12)
    assert [c.mode for c in sent[1:]] == [p.MODE_ZERO] * 3
    assert all(c.echo == 1 for c in sent[1:])
    seqs = [c.seq for c in sent]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)  # a heartbeat counter


def test_silence_is_a_link_loss_after_the_timeout(scripted):
    robot, link = scripted
    start(robot, link)
    link.read()
    began = time.perf_counter()
    with pytest.raises(ProtectiveStopError) as stop:
        link.read()
    waited = time.perf_counter() - began
    assert stop.value.reason == "link_lost"
    assert LINK_TIMEOUT_S * 0.9 <= waited < LINK_TIMEOUT_S + 0.5


@pytest.mark.parametrize("jump", [52, 3000, 2**32 - 100])
def test_a_jump_in_the_robots_seq_beyond_the_timeout_is_a_link_loss(scripted, jump):
    """Ticks the robot's stream skipped would each be run at once on a held reading: a
    burst of commands moving the set-point up to 220 mm in one robot tick, stored as a
    successful run (and a seq near 2**32 broke the stored link statistics). More missing
    ticks than the 50 ms timeout holds (50: a jump of 51) stop the run; 50 do not."""
    robot, link = scripted
    start(robot, link)
    link.read()
    robot.send(51)  # 50 ticks lost: within the timeout, held as before
    for _ in range(51):
        link.read()
    robot.send(51 + jump)
    with pytest.raises(ProtectiveStopError) as stop:
        link.read()
    assert stop.value.reason == "link_lost"
    assert f"seq jumped from 51 to {51 + jump} ({jump - 1} ticks missing" in str(stop.value)
    assert link.link_stats()["dropped"] == 50


def test_a_stall_of_rlfd_itself_is_not_a_link_loss(scripted):
    """rlfd does not read for 3x the timeout while the robot goes on sending: what is queued
    is read first, so nothing is lost and no stop is raised."""
    robot, link = scripted
    start(robot, link)
    link.read()
    for seq in range(1, 151):
        robot.send(seq)
        time.sleep(0.001)
    time.sleep(LINK_TIMEOUT_S * 2)
    seen = [link.read() for _ in range(150)]
    assert len(seen) == 150 and link.link_stats()["dropped"] == 0


def test_time_rlfd_was_stalled_is_not_counted_as_the_robots_silence(scripted):
    """The whole machine stalls for twice the timeout (rlfd is not waiting, the robot sends
    nothing); the robot's next state comes 10 ms after rlfd resumes: no link loss."""
    import threading

    robot, link = scripted
    start(robot, link)
    link.read()
    time.sleep(LINK_TIMEOUT_S * 2)
    threading.Timer(0.01, robot.send, args=(1,)).start()
    assert link.read()[:2] == (0.1, 0.1)


@pytest.mark.parametrize(("status", "x", "f", "reason"), [
    (p.STATUS_ENABLED | p.STATUS_FAULT, (0.1, 0.1), (0, 0), "robot_fault"),
    (p.STATUS_ENABLED | p.STATUS_ESTOP, (0.1, 0.1), (0, 0), "robot_estop"),
    (0, (0.1, 0.1), (0, 0), "robot_fault"),
    (p.STATUS_ENABLED | p.STATUS_COMMAND_TIMEOUT, (0.1, 0.1), (0, 0), "robot_watchdog"),
    (p.STATUS_ENABLED, (0.5, 0.1), (0, 0), "position_outside_workspace"),
    (p.STATUS_ENABLED, (0.1, math.nan), (0, 0), "position_outside_workspace"),
])
def test_watchdog_stops_on_the_robots_bits_and_the_measured_position(scripted, status, x, f,
                                                                     reason):
    robot, link = scripted
    start(robot, link)
    link.read()
    robot.send(1, status=status, x=x, f=f)
    with pytest.raises(ProtectiveStopError) as stop:
        link.read()
    assert stop.value.reason == reason


def test_force_trip_is_the_watchdogs_when_no_controller_checks_it(scripted):
    robot, link = scripted
    link.force_trip = 20.0
    start(robot, link)
    link.read()
    robot.send(1, f=(15.0, 20.0))  # |F| = 25 N
    with pytest.raises(ProtectiveStopError) as stop:
        link.read()
    assert stop.value.reason == "force_trip"


def test_no_answer_to_start_is_a_link_error():
    from rlfd_cli.robot.udp import LinkError

    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    silent.bind(("127.0.0.1", 0))
    link = UdpRobot("127.0.0.1", silent.getsockname()[1])
    with pytest.raises(LinkError):
        link.start()
    link.sock.close()
    silent.close()


# -- 3. the emulator process -----------------------------------------------------------------
@contextlib.contextmanager
def emulator(*args: str, seed: int = 2, task: Path = SHORT_TASK):
    """``rlfd robot-emulator --port 0 ARGS`` in its own process; yields (process, url)."""
    env = {k: v for k, v in os.environ.items() if k != "RLFD_DEBUG"}
    proc = subprocess.Popen([sys.executable, "-m", "rlfd_cli", "robot-emulator", "--port",
                             "0", "--seed", str(seed), "--task", str(task), "--profile",
                             str(PROFILE), *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env,
                            stdin=subprocess.DEVNULL)
    try:
        line = proc.stdout.readline()  # the first line names the port (bounded below)
        assert "listening on udp://127.0.0.1:" in line, (line, proc.stderr.read()
                                                         if proc.poll() is not None else "")
        yield proc, line.split()[-1]
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGCONT)
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)
        proc.stdout.close()
        proc.stderr.close()


def rlfd(*args, capsys) -> tuple[int, str, str]:
    argv = [str(a) for a in args]
    if argv[0] == "assist":  # these models have no check: the safety gate is not under test
        argv.insert(1, "--unchecked")
    code = cli.run(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


def stored_run(path: Path, name: str = "run_003") -> tuple[dict, np.ndarray, dict]:
    with h5py.File(path, "r") as h5:
        g = h5["assistance"][name]
        attrs = {k: g.attrs[k] for k in g.attrs}
        link = json.loads(attrs.get("link_json", "{}"))
        return attrs, g["position"][()], link


def verify(path: Path, capsys) -> None:
    code, out, err = rlfd("inspect", path, "--verify", capsys=capsys)
    assert code == 0 and "verify    OK" in out, err


@pytest.fixture(scope="module")
def short_session(tmp_path_factory) -> Path:
    """A session of the short task, made once per module in-process: 5 simulated
    demonstrations, a fit, and two assisted runs simulated in process (run_001 and run_002:
    seed 7, runs 0 and 1, as in the sample session), so that a new run is run_003. Tests
    work on copies (``sessions``); nothing writes to this one."""
    path = tmp_path_factory.mktemp("robot-link") / "short.h5"
    for args in (("record", path, "--profile", PROFILE, "--task", SHORT_TASK, "--trials", "5",
                  "--seed", "1"), ("fit", path),
                 ("assist", "--unchecked", path, "--trials", "2", "--seed", "7")):
        done = run_cli(*args)
        assert done.returncode == 0, (args, done.stdout, done.stderr)
    return path


def run_length(path: Path) -> int:
    """Ticks of a whole assisted run of ``path``'s model (its stored run_001, in process)."""
    with h5py.File(path, "r") as h5:
        return int(h5["assistance"]["run_001"]["t"].shape[0])


@pytest.fixture
def sessions(tmp_path, short_session):
    a, b = tmp_path / "sim.h5", tmp_path / "link.h5"
    shutil.copy(short_session, a)
    shutil.copy(short_session, b)
    return a, b


@pytest.mark.slow  # a 4 s run at 1 kHz in real time
@pytest.mark.slow  # starts an emulator process: seconds in real time
def test_assisted_run_through_the_emulator_matches_the_in_process_simulator(sessions,
                                                                            capsys):
    sim, linked = sessions
    assert rlfd("assist", sim, "--trials", "1", "--seed", "2", "--json", capsys=capsys)[0] == 0
    with emulator() as (_, url):
        code, out, err = rlfd("assist", linked, "--trials", "1", "--seed", "2", "--robot",
                              url, "--json", capsys=capsys)
    assert code == 0, out + err
    a_attrs, a_pos, _ = stored_run(sim)
    b_attrs, b_pos, link = stored_run(linked)
    for key in ("success", "goal_reached", "collisions", "stop_reason"):
        assert a_attrs[key] == b_attrs[key], key
    assert np.hypot(*(a_pos[-1] - b_pos[-1])) <= 0.002
    assert b_attrs["backend"] == url and link["ticks"] == a_pos.shape[0]
    assert json.loads(out)["runs"][0]["label"] == f"patient at {url} run 0"  # not a seed
    with h5py.File(linked, "r") as h5:
        assert json.loads(h5["audit"][-1])["summary"].endswith(f"successful (at {url})")
    assert link["late_ticks"] <= 0.05 * link["ticks"], link
    assert {"period_p50_s", "period_p99_s", "period_p999_s", "max_period_s"} <= set(link)
    verify(linked, capsys)


@pytest.mark.slow  # a 4 s run at 1 kHz in real time
def test_lossy_link_drops_duplicates_reorders_and_corruption_are_survived_and_counted(
        sessions, capsys):
    _, linked = sessions
    with emulator("--drop", "0.1", "--duplicate", "0.05", "--reorder", "0.05", "--corrupt",
                  "0.05", "--short", "0.05") as (_, url):
        code, _, err = rlfd("assist", linked, "--trials", "1", "--seed", "2", "--robot", url,
                            capsys=capsys)
    assert code == 0, err
    attrs, _, link = stored_run(linked)
    assert attrs["stop_reason"] == "none" and attrs["success"]
    assert link["dropped"] > 0.05 * link["ticks"]
    assert link["duplicated"] > 0 and link["reordered"] > 0 and link["corrupt"] > 0
    verify(linked, capsys)


@pytest.mark.slow  # a 4 s run at 1 kHz in real time
@pytest.mark.parametrize("args", [("--delay-rate", "0.1", "--delay", "0.03"),
                                  ("--stall-at", "0.5", "--stall", "0.03")])
@pytest.mark.slow  # starts an emulator process: seconds in real time
def test_delays_and_stalls_of_30_ms_do_not_stop_the_run(sessions, capsys, args):
    """10 % of the states 30 ms late (overtaken: ignored and counted), or the robot's side
    stalled 30 ms (below the 50 ms timeout: not a link loss)."""
    _, linked = sessions
    with emulator(*args) as (_, url):
        code, out, err = rlfd("assist", linked, "--trials", "1", "--seed", "2", "--robot",
                              url, capsys=capsys)
    assert code == 0, out + err
    attrs, _, link = stored_run(linked)
    assert attrs["stop_reason"] == "none" and attrs["goal_reached"]
    if args[0] == "--delay-rate":
        assert link["reordered"] > 0.05 * link["ticks"]
    else:
        assert link["max_period_s"] >= 0.025
    verify(linked, capsys)


@pytest.mark.parametrize(("args", "reason"), [(("--fault-at", "0.5"), "robot_fault"),
                                              (("--estop-at", "0.5"), "robot_estop"),
                                              (("--stall-at", "0.5", "--stall", "0.5"),
                                               "link_lost")])
@pytest.mark.slow  # starts an emulator process: seconds in real time
def test_robot_faults_end_the_run_with_a_protective_stop_and_keep_it(sessions, capsys, args,
                                                                     reason):
    _, linked = sessions
    with emulator(*args) as (_, url):
        began = time.monotonic()
        code, out, err = rlfd("assist", linked, "--trials", "3", "--seed", "2", "--robot",
                              url, capsys=capsys)
        took = time.monotonic() - began
    assert code == 7, err
    assert f"protective stop: {reason}" in out and "run_003" in err
    assert took < 10  # ends promptly, and no further run is started after a stop
    with h5py.File(linked, "r") as h5:
        assert sorted(h5["assistance"]) == ["run_001", "run_002", "run_003"]  # 1 new
        g = h5["assistance"]["run_003"]
        assert g.attrs["stop_reason"] == reason
        assert 450 <= g["t"].shape[0] <= 560  # everything up to the stop tick
        events = json.loads(g.attrs["safety_events_json"])
        assert any(e["kind"] == "protective_stop" and e["reason"] == reason for e in events)
    verify(linked, capsys)


@pytest.mark.parametrize("how", ["kill", "sigstop"])
@pytest.mark.slow  # starts an emulator process: seconds in real time
def test_emulator_killed_or_stopped_is_a_link_loss(sessions, capsys, monkeypatch, how):
    import threading

    _, linked = sessions
    started = threading.Event()  # set when rlfd starts the run on the robot
    real_start = UdpRobot.start

    def start_and_tell(self, *args, **kwargs):
        real_start(self, *args, **kwargs)
        started.set()

    monkeypatch.setattr(UdpRobot, "start", start_and_tell)
    with emulator() as (proc, url):
        def strike() -> None:
            # well into the run, however long rlfd took to get there (a fixed delay from the
            # command's start struck before the run on a loaded machine)
            started.wait(60.0)
            time.sleep(1.0)
            proc.send_signal(signal.SIGKILL if how == "kill" else signal.SIGSTOP)

        threading.Thread(target=strike, daemon=True).start()
        code, out, err = rlfd("assist", linked, "--trials", "1", "--seed", "2", "--robot",
                              url, capsys=capsys)
    assert code == 7, err
    assert "protective stop: link_lost" in out
    attrs, pos, link = stored_run(linked)
    # stopped well into the run (struck 1 s in) and before its end
    assert attrs["stop_reason"] == "link_lost" and 100 < pos.shape[0] < run_length(linked)
    assert link["ticks"] == pos.shape[0]
    verify(linked, capsys)


@pytest.mark.slow  # starts an emulator process: seconds in real time
def test_emulator_zeroes_its_force_when_rlfd_goes_silent():
    """Start a run, hold the handle with position commands, then go silent: the actuator
    force u is zero and the command-timeout bit set within the documented 50 ms (+ a margin
    for this machine's scheduling: the emulator's watchdog runs on the wall clock, and on
    the shared 2-core machine under CI's load it fired 74 ms after the last command once,
    so 100 ms; a watchdog that never fires or waits far longer still fails), and stays so."""
    with emulator() as (_, url):
        host, port = p.parse_address(url)
        link = UdpRobot(host, port)
        link.start(0, 3000)
        for _ in range(300):
            x1, x2, _, _ = link.read()
            link.command(x1 + 0.01, x2)  # pull: the actuator works
            link.tick()
        assert link.last is not None and abs(link.last.u1) > 0.1
        silent_from = link.last.t
        states = []
        give_up = time.monotonic() + 5
        while time.monotonic() < give_up and len(states) < 200:
            link._silent = 0.0
            state = link._receive(1.0)
            if state is not None:
                link.last = state
                states.append(state)
        link.close()
    zeroed = [s for s in states if s.status & p.STATUS_COMMAND_TIMEOUT]
    assert zeroed, "the emulator never zeroed its output"
    first = zeroed[0]
    assert first.t - silent_from <= 0.05 + 0.1  # robot time: the timeout plus scheduling
    assert all(s.u1 == 0.0 and s.u2 == 0.0 for s in states if s.seq > first.seq)
    assert all(s.status & p.STATUS_COMMAND_TIMEOUT for s in states if s.seq >= first.seq)


@pytest.mark.slow  # starts an emulator process: seconds in real time
def test_emulator_binds_to_loopback_and_ignores_foreign_datagrams():
    with emulator() as (proc, url):
        host, port = p.parse_address(url)
        assert host == "127.0.0.1"
        stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        stranger.bind(("127.0.0.1", 0))
        link = UdpRobot(host, port)
        link.start(0, 2000)
        for i in range(200):
            link.read()
            link.tick()
            if i % 20 == 0:  # a stranger tries to command the robot
                stranger.sendto(p.pack_command(p.Command(p.MODE_POSITION, 10**6, 10**6,
                                                         0.3, 0.3)), (host, port))
        link.close()
        stranger.close()
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=15)
    assert "10 foreign datagrams ignored" in out


# -- 4. recording from the robot -------------------------------------------------------------
@pytest.mark.slow  # starts an emulator process: seconds in real time
def test_recorded_demonstration_from_the_emulator_matches_the_simulated_one(tmp_path, capsys):
    from rlfd_cli.sim.scenarios import simulate_demonstration

    session = tmp_path / "rec.h5"
    with emulator("--person", "therapist") as (_, url):
        code, out, err = rlfd("record", session, "--profile", PROFILE, "--task", SHORT_TASK,
                              "--trials", "1", "--robot", url, "--duration", "3",
                              capsys=capsys)
    assert code == 0, out + err
    from rlfd_cli.files.task import load_task

    alone = simulate_demonstration(load_task(SHORT_TASK).task, 2, 0)
    with h5py.File(session, "r") as h5:
        (name,) = list(h5["demonstrations"])
        g = h5["demonstrations"][name]
        position = g["position"][()]
        link = json.loads(g.attrs["link_json"])
        assert g.attrs["backend"] == url and g.attrs["stop_reason"] == "none"
        assert g.attrs["source"] == f"robot:{url}"
        last = json.loads(h5["audit"][-1])  # the audit names the robot, not a simulation
    assert last["summary"] == f"trial from {url} (run 0)", last["summary"]
    assert f"(demonstration, from {url}, run 0)" in out and "seed" not in out, out
    assert position.shape[0] == 3000 == link["ticks"]
    m = min(position.shape[0], alone.position.shape[0])
    assert np.max(np.hypot(*(position[:m] - alone.position[:m]).T)) <= 0.002
    verify(session, capsys)


@pytest.mark.slow  # starts an emulator process: seconds in real time
def test_a_fault_while_recording_keeps_the_trial_and_exits_7(tmp_path, capsys):
    session = tmp_path / "rec.h5"
    with emulator("--person", "therapist", "--fault-at", "0.5") as (_, url):
        code, out, err = rlfd("record", session, "--profile", PROFILE, "--task", SHORT_TASK,
                              "--trials", "2", "--robot", url, "--duration", "3",
                              capsys=capsys)
    assert code == 7 and "the robot reports a fault" in err, out + err
    with h5py.File(session, "r") as h5:
        (name,) = list(h5["demonstrations"])  # the second trial was not started
        g = h5["demonstrations"][name]
        assert g.attrs["stop_reason"] == "robot_fault"
        assert 450 <= g["t"].shape[0] <= 560
    verify(session, capsys)


def test_no_robot_at_the_address_writes_nothing_and_exits_7(tmp_path, capsys):
    session = tmp_path / "s.h5"
    shutil.copy(SESSION, session)
    before = session.read_bytes()
    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    silent.bind(("127.0.0.1", 0))
    url = f"udp://127.0.0.1:{silent.getsockname()[1]}"
    code, _, err = rlfd("assist", session, "--trials", "2", "--robot", url, capsys=capsys)
    silent.close()
    assert code == 7 and "no robot answered" in err and "nothing was run or written" in err
    assert session.read_bytes() == before


def test_robot_options_are_checked(tmp_path, capsys):
    code, _, err = rlfd("assist", SESSION, "--robot", "udp://nowhere", capsys=capsys)
    assert code == 2 and "--robot" in err
    code, _, err = rlfd("assist", SESSION, "--robot", "udp://no-such-host.invalid:5",
                        capsys=capsys)
    assert code == 2 and "cannot resolve" in err
    code, _, err = rlfd("record", tmp_path / "x.h5", "--task", TASK, "--duration", "3",
                        capsys=capsys)
    assert code == 2 and "--duration goes with --robot" in err
    assert not (tmp_path / "x.h5").exists()


# -- 5. replay ---------------------------------------------------------------------------------
@pytest.mark.slow  # starts an emulator process; a 4 s run at 1 kHz in real time
def test_replaying_a_stored_run_on_the_same_patient_retraces_its_path(tmp_path, capsys,
                                                                      short_session):
    """run_001 of the short session is seed 7, run 0, simulated in process: its commands
    sent to the emulator's seed-7 patient give back its measured path."""
    session = tmp_path / "s.h5"
    shutil.copy(short_session, session)
    before = session.read_bytes()
    with emulator(seed=7) as (_, url):
        code, out, err = rlfd("replay", session, "run_001", "--robot", url, "--json",
                              capsys=capsys)
    assert code == 0, out + err
    result = json.loads(out)
    with read_session(session) as reader:
        stored_ticks = reader.run("run_001").arrays["t"].shape[0]
    assert result["replayed_ticks"] == result["stored_ticks"] == stored_ticks
    assert result["max_deviation_m"] <= 0.002 and result["stop_reason"] == "none"
    assert session.read_bytes() == before  # only read


@pytest.mark.slow  # starts an emulator process: seconds in real time
def test_replay_stops_on_a_fault_and_names_an_unknown_run(tmp_path, capsys, short_session):
    session = tmp_path / "s.h5"
    shutil.copy(short_session, session)
    with emulator("--fault-at", "0.3", seed=7) as (_, url):
        code, out, err = rlfd("replay", session, "run_001", "--robot", url, capsys=capsys)
        assert code == 7 and "robot_fault" in err, out + err
        code, out, err = rlfd("replay", session, "run_009", "--robot", url, capsys=capsys)
        assert code == 2 and "run_009" in err


@pytest.mark.slow  # starts an emulator process: seconds in real time
def test_emulator_ends_on_sigterm_with_exit_0():
    with emulator() as (proc, _):
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=15)
        assert proc.returncode == 0 and "rlfd robot-emulator stopped" in out


@pytest.mark.slow  # two 4 s runs at 1 kHz in real time, through an emulator process
def test_a_run_measured_on_the_robot_is_kept_when_a_later_one_is_interrupted(
        sessions, capsys, monkeypatch):
    """assist --robot commits each run as it ends: a Ctrl-C during the second run kept only
    what was committed before the command, so the first run, measured on a person, was
    lost (exit 130, 'everything committed before is kept')."""
    import rlfd_cli.workflow.assisting as assisting

    _, linked = sessions
    real = assisting.assisted_over_link
    calls = []

    def second_interrupted(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(assisting, "assisted_over_link", second_interrupted)
    with emulator() as (_, url):
        code, _, err = rlfd("assist", linked, "--trials", "2", "--seed", "2", "--robot",
                              url, capsys=capsys)
    assert code == 130, err
    with h5py.File(linked, "r") as h5:
        assert sorted(h5["assistance"]) == ["run_001", "run_002", "run_003"]  # run 0 kept
        assert h5["assistance"]["run_003"].attrs["backend"] == url
        entries = [json.loads(e) for e in h5["audit"]]
    assert entries[-1]["summary"].startswith("1 patient run(s)")
    verify(linked, capsys)
