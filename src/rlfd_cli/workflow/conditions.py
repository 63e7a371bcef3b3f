"""What a report says about where its data came from and under which conditions runs were made.

*Data origin.* A trial's ``source`` attribute says how it entered the session:
``simulator:...`` (``rlfd record --task``) or ``csv:<file>`` (``rlfd record --from-csv``, a
measured recording). A trial or run with a ``backend`` attribute other than ``simulator``
was made over the robot link (``--robot udp://...``, docs/robot-link.md): it is counted as
measured, on whatever answered the link (a robot, or ``rlfd robot-emulator``, which rlfd
cannot tell apart). Every other run is the simulated robot with a simulated patient (or a
constant force).

*Conditions.* Runs are comparable only when they used the same model (``fit_id``) and the
same safety settings (stiffness-rise limit, speed limit, force trip, and a tank, handle or
``rlfd check --tune`` stiffness floor when a run has one; a disabled tank is no tank) on
the same layout (``layout``: a run of ``rlfd assist --task`` on another layout). Each
distinct combination is one condition, named A, B, C, ... in the order its first run was
made.
"""

from __future__ import annotations

import json
import string
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from rlfd_cli.files.records import RunRecord, TrialRecord

SIMULATED_BACKEND = "simulator"


def is_simulated_trial(trial: TrialRecord) -> bool:
    """True unless the trial was imported from a file (``source`` ``csv:...``) or recorded
    over the robot link (a ``backend`` other than the simulator)."""
    return (not str(trial.attrs.get("source", "")).startswith("csv:")
            and str(trial.attrs.get("backend", SIMULATED_BACKEND)) == SIMULATED_BACKEND)


def link_backends(records: Sequence[TrialRecord | RunRecord]) -> list[str]:
    """The robot links (``backend`` attributes other than the simulator) ``records`` used."""
    found = {str(r.attrs.get("backend")) for r in records
             if str(r.attrs.get("backend", SIMULATED_BACKEND)) != SIMULATED_BACKEND}
    return sorted(found)


def is_simulated_run(run: RunRecord) -> bool:
    return str(run.attrs.get("backend", SIMULATED_BACKEND)) == SIMULATED_BACKEND


def data_origin(trials: Sequence[TrialRecord], runs: Sequence[RunRecord]) -> dict[str, Any]:
    """Counts of simulated and measured trials and runs, and one sentence saying so."""
    sim_trials = sum(is_simulated_trial(t) for t in trials)
    sim_runs = sum(is_simulated_run(r) for r in runs)
    measured_trials, measured_runs = len(trials) - sim_trials, len(runs) - sim_runs
    everything_simulated = measured_trials == 0 and measured_runs == 0
    if everything_simulated:
        text = ("SIMULATED DATA: every trial and run here comes from rlfd's simulator "
                "(simulated therapist, patient and robot); no person was measured.")
    else:
        links = link_backends([*trials, *runs])
        over_link = sum(not is_simulated_trial(t) and not str(t.attrs.get("source", ""))
                        .startswith("csv:") for t in trials)
        imported = measured_trials - over_link
        parts = []
        if imported:
            parts.append(f"{imported} trial(s) imported from recordings (measured)")
        if over_link:
            parts.append(f"{over_link} trial(s) recorded over the robot link (measured)")
        if measured_runs:
            parts.append(f"{measured_runs} run(s) over the robot link (measured)")
        if sim_trials:
            parts.append(f"{sim_trials} trial(s) SIMULATED")
        if sim_runs:
            every = "all " if not measured_runs else ""
            parts.append(f"{every}{sim_runs} run(s) SIMULATED (simulated robot and patient)")
        head = "Measured data" if not (sim_trials or sim_runs) else "Mixed data"
        text = head + ": " + "; ".join(parts) + "."
        if links:
            text += (f" Robot link: {', '.join(links)} (a robot, or rlfd robot-emulator: "
                     "rlfd cannot tell which answered).")
    return {"simulated": everything_simulated, "simulated_trials": sim_trials,
            "measured_trials": measured_trials, "simulated_runs": sim_runs,
            "measured_runs": measured_runs, "statement": text}


def _setting(value: Any) -> Any:
    """A condition value in a comparable, JSON-able form (0, None or a disabled setting such
    as ``{"enabled": false, ...}``: off)."""
    if isinstance(value, dict) and value.get("enabled") is False:
        return None
    if isinstance(value, dict | list):
        return json.dumps(value, sort_keys=True)
    if isinstance(value, float) and value == 0.0:
        return None
    return value


@dataclass(frozen=True)
class Conditions:
    """The distinct conditions (``table``, JSON-able) and each run's condition id."""

    table: list[dict[str, Any]]
    of_run: dict[str, str]


def condition_key(run: RunRecord, limit_keys: Sequence[str],
                  extra_keys: Sequence[str]) -> dict[str, Any]:
    limits = run.attrs.get("limits") or {}
    key: dict[str, Any] = {"fit_id": run.attrs.get("fit_id")}
    for name in limit_keys:
        key[name] = _setting(limits.get(name))
    for name in extra_keys:  # present only when on: a run without it is the same condition
        value = _setting(run.attrs.get(name, limits.get(name)))
        if value is not None:
            key[name] = value
    return key


def condition_id(index: int) -> str:
    letters = string.ascii_uppercase
    return letters[index] if index < len(letters) else f"C{index + 1}"


def run_conditions(runs: Sequence[RunRecord], limit_keys: Sequence[str],
                   extra_keys: Sequence[str],
                   layout_names: dict[str, str] | None = None) -> Conditions:
    """Group runs by (fit, safety settings); conditions numbered in order of first use.
    ``layout_names``: how a label names each stored layout (e.g. its task id)."""
    table: list[dict[str, Any]] = []
    of_run: dict[str, str] = {}
    for run in runs:
        key = condition_key(run, limit_keys, extra_keys)
        match = next((c for c in table if c["settings"] == key), None)
        if match is None:
            match = {"id": condition_id(len(table)), "settings": key, "runs": []}
            table.append(match)
        match["runs"].append(run.name)
        of_run[run.name] = match["id"]
    for c in table:
        c["label"] = condition_label(c["settings"], layout_names)
    return Conditions(table, of_run)


def condition_label(settings: dict[str, Any],
                    layout_names: dict[str, str] | None = None) -> str:
    """Plain words for a condition, e.g. "model fit_002; stiffness-rise limit 500 N/m/s";
    a stored layout is named by ``layout_names`` when it has it there."""
    parts = [f"model {settings.get('fit_id')}"]
    rise = settings.get("stiffness_rise_limit")
    parts.append("no stiffness-rise limit" if rise is None
                 else f"stiffness-rise limit {rise:g} N/m/s")
    if settings.get("max_speed") is not None:
        parts.append(f"speed limit {settings['max_speed']:g} m/s")
    if settings.get("force_trip") is not None:
        parts.append(f"force trip {settings['force_trip']:g} N")
    for name in ("tank", "energy_tank", "handle", "stiffness_floor_factor"):
        if name in settings:
            parts.append(_extra_label(name, settings[name]))
    wall = settings.get("wall_floor_factor")
    if wall is None:  # a run made before rlfd applied the wall floor (it has no attribute)
        parts.append("no wall floor")
    elif wall != settings.get("stiffness_floor_factor"):  # else that part says it
        parts.append(f"wall floor k >= {wall:g} f_max / clearance")
    if "layout" in settings:  # rlfd assist --task: a layout other than the session's
        layout = settings["layout"]
        parts.append(f"on {(layout_names or {}).get(layout, layout)}")
    return "; ".join(parts)


def _extra_label(name: str, value: Any) -> str:
    """E.g. "energy tank 0.5 J" for a tank setting stored as JSON text."""
    if name in ("tank", "energy_tank") and isinstance(value, str):
        try:
            tank = json.loads(value)
        except ValueError:
            tank = None
        if isinstance(tank, dict) and isinstance(tank.get("t_max_j"), int | float):
            return f"energy tank {tank['t_max_j']:g} J"
    if name == "stiffness_floor_factor":
        return f"stiffness floor {value:g} f_max / clearance (rlfd check --tune)"
    return f"{name.replace('_', ' ')} {value}"
