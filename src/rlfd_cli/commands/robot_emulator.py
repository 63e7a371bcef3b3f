"""``rlfd robot-emulator``: the simulated robot and person behind the UDP link."""

from __future__ import annotations

import signal
import sys
from pathlib import Path
from typing import Annotated

import typer

from rlfd_cli import console
from rlfd_cli.options import bounded


def _rate(name: str, what: str) -> object:
    return bounded("robot-emulator", name, metavar="P",
                   help=f"Fault injection: probability that a state datagram is {what}.")


def robot_emulator(
    port: Annotated[int, bounded("robot-emulator", "--port", metavar="P",
                                      help="UDP port to listen on (0: any free port; the "
                                      "port is printed).")],
    host: Annotated[str, typer.Option("--host", metavar="ADDR",
                                      help="Address to bind (loopback unless told "
                                      "otherwise).")] = "127.0.0.1",
    seed: Annotated[int, bounded("robot-emulator", "--seed", metavar="S",
                                      help="Seed of the simulated person (run k of seed S "
                                      "as in the in-process simulator).")] = 0,
    person: Annotated[str, typer.Option("--person", metavar="WHO",
                                        help="Who holds the handle: patient (assist, "
                                        "practise) or therapist (record).")] = "patient",
    task: Annotated[Path | None, typer.Option("--task", metavar="TASK.yaml",
                                              help="The task the person aims at (lengths "
                                              "m). Default: the bundled task.")] = None,
    profile: Annotated[Path | None, typer.Option("--profile", metavar="PROFILE.yaml",
                                                 help="The patient's profile (f_max N). "
                                                 "Default: the bundled profile.")] = None,
    drop: Annotated[float, _rate("--drop", "dropped")] = 0.0,
    delay_rate: Annotated[float, _rate("--delay-rate", "delayed by --delay")] = 0.0,
    delay: Annotated[float, bounded("robot-emulator", "--delay", metavar="S",
                                         help="Delay of a delayed datagram [s].")] = 0.03,
    duplicate: Annotated[float, _rate("--duplicate", "sent twice")] = 0.0,
    reorder: Annotated[float, _rate("--reorder", "swapped with the next")] = 0.0,
    corrupt: Annotated[float, _rate("--corrupt", "corrupted (one byte flipped)")] = 0.0,
    short: Annotated[float, _rate("--short", "cut short")] = 0.0,
    realtime: Annotated[bool, typer.Option("--realtime/--no-realtime",
                                           help="Run at real-time priority (SCHED_FIFO) "
                                           "where permitted.")] = True,
    stall_at: Annotated[float | None, bounded("robot-emulator", "--stall-at", metavar="S",
                                            help="Stall the robot at this robot time of "
                                            "each run [s] ...")] = None,
    stall: Annotated[float, bounded("robot-emulator", "--stall", metavar="S",
                                         help="... for this long [s].")] = 0.0,
    fault_at: Annotated[float | None, bounded("robot-emulator", "--fault-at", metavar="S",
                                            help="Set the fault bit from this robot time "
                                            "of each run on [s].")] = None,
    estop_at: Annotated[float | None, bounded("robot-emulator", "--estop-at", metavar="S",
                                            help="Press the e-stop at this robot time of "
                                            "each run [s].")] = None,
) -> None:
    """Run the simulated robot and person behind the rlfd robot link until SIGINT/SIGTERM.

    The wire protocol (UDP, 1 kHz, set-point commands, status bits, timeouts) is in
    docs/robot-link.md. The emulator zeroes its actuator force when rlfd's commands stop
    for 50 ms. Other programs connect with --robot udp://HOST:PORT.
    """
    from rlfd_cli.errors import InputError
    from rlfd_cli.files.profile import load_profile
    from rlfd_cli.files.task import load_task
    from rlfd_cli.robot.timing import set_realtime
    from rlfd_cli.sim.emulator import Emulator, Faults, robot_factory

    if person not in ("patient", "therapist"):
        raise InputError(f"--person: {person!r} is not patient or therapist")
    bundled = Path(__file__).resolve().parents[1] / "bundled"
    loaded_task = load_task(task or bundled / "task.yaml").task
    f_max = load_profile(profile or bundled / "profile.yaml").profile.f_max
    faults = Faults(drop=drop, delay=delay_rate, delay_s=delay, duplicate=duplicate,
                    reorder=reorder, corrupt=corrupt, short=short,
                    stall_at_s=-1.0 if stall_at is None else stall_at, stall_s=stall,
                    fault_at_s=-1.0 if fault_at is None else fault_at,
                    estop_at_s=-1.0 if estop_at is None else estop_at)
    try:
        emulator = Emulator(host, port, robot_factory(person, loaded_task, f_max, seed),
                            seed=seed, faults=faults)
    except OSError as exc:
        raise InputError(f"--host/--port: cannot bind udp://{host}:{port}: "
                         f"{exc.strerror or exc}") from None

    def finish(signum: int, frame: object) -> None:
        emulator.running = False

    if realtime and not set_realtime():
        console.note("real-time scheduling (SCHED_FIFO) is not permitted here: the "
                     "emulator runs at normal priority and misses more deadlines")
    signal.signal(signal.SIGINT, finish)
    signal.signal(signal.SIGTERM, finish)
    bound_host, bound_port = emulator.address[:2]
    console.out(f"rlfd robot-emulator listening on udp://{bound_host}:{bound_port}")
    sys.stdout.flush()  # a test or script waiting for the port reads it now
    emulator.serve()
    c = emulator.counters
    console.out(f"rlfd robot-emulator stopped: {c.runs} run(s), {c.sent} datagrams sent, "
                f"{c.late_commands} late commands, {c.overruns} overruns, {c.corrupt} "
                f"corrupt and {c.foreign} foreign datagrams ignored")
