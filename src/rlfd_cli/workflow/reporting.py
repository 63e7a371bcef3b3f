"""What a session report says: every metric of every trial and run, as one JSON document.

``session_report`` opens the session read-only and returns (document, data): the document is
what ``rlfd report`` writes as JSON (keys in docs/json-output.md); the data holds the arrays
the PDF's figures need.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from rlfd_cli import __version__
from rlfd_cli.files.audit import utc_now
from rlfd_cli.files.layout_store import StoredLayout
from rlfd_cli.files.records import RunRecord, StoredModel, TrialRecord
from rlfd_cli.files.session import SessionReader, read_session
from rlfd_cli.files.spec import DEMONSTRATIONS, UNASSISTED
from rlfd_cli.files.task import task_from_text
from rlfd_cli.geometry import evaluate_path
from rlfd_cli.model.interface import of_stored
from rlfd_cli.task.model import Task
from rlfd_cli.workflow import drawn as drawn_series
from rlfd_cli.workflow.conditions import data_origin, run_conditions
from rlfd_cli.workflow.drawn import collision_points, runs_to_draw, thin
from rlfd_cli.workflow.history import dose, entry_of
from rlfd_cli.workflow.layout_schedules import layout_summary, stored_layouts
from rlfd_cli.workflow.movement import movement_metrics
from rlfd_cli.workflow.outcomes import outcome_attrs
from rlfd_cli.workflow.run_rows import RUN_ROW_COLUMNS, run_row
from rlfd_cli.workflow.safety_verdict import safety_verdict
from rlfd_cli.workflow.summary import model_summary

REPORT_FORMAT = "rlfd-report"
REPORT_VERSION = 1
RUN_OUTCOME_KEYS = ("mode", "seed", "run_index", "fit_id", "success", "collisions",
                    "collisions_by_gap", "passed", "passed_in_order", "goal_reached",
                    "final_distance_m", "left_workspace", "stop_reason", "stop_time_s",
                    "worst_case_force_tn", "safety_events")
#: Safety settings of a run that define its condition with the fit (``limits`` attribute);
#: ``k_max`` and the workspace come with the model and the task.
CONDITION_LIMITS = ("stiffness_rise_limit", "max_speed", "force_trip")
#: Run attributes that, when a run has them, are part of its condition too (an energy tank,
#: a handle other than the default, the wall floor: runs made before it have none).
CONDITION_EXTRAS = ("tank", "energy_tank", "handle", "stiffness_floor_factor",
                    "wall_floor_factor", "layout")


#: The arrays of a run that the report's figures draw (Figs. 9 and 10: paths, normal force
#: and velocity); a report keeps only these of each run once its metrics are computed,
#: thinned to what a figure draws (workflow.drawn.thin), so its memory does not grow with
#: the runs' length, and where it collided, found at full rate.
DRAWN_RUN_ARRAYS = ("t", "position", "force")
#: The arrays of a run the report computes with (SessionReader.run_columns): the drawn ones
#: and the applied stiffness (its metrics and Fig. 8's applied k).
REPORT_RUN_COLUMNS = (*DRAWN_RUN_ARRAYS, "k_t", "k_n")


def load_check(reader: SessionReader) -> dict[str, Any] | None:
    """The latest check of a session for the report: summary (attrs), envelope counts
    (nx1, nx2), its extent [x1_lo, x1_hi, x2_lo, x2_hi] m, worst paths (W, m, 2) m; or None."""
    names = reader.check_names()
    if not names:
        return None
    attrs = reader.check_attrs(names[-1])
    arrays = reader.check_arrays(names[-1], ["envelope_counts", "worst_paths"])
    text = attrs.get("task_yaml")  # the layout the check ran on (None: the session's /task)
    task = task_from_text(text, f"{reader.path}:/checks/{names[-1]}") if text else None
    return {"name": names[-1], "summary": {"fit_id": attrs.get("fit_id"),
                                           "task_id": attrs.get("task_id"),
                                           **(attrs.get("summary") or {})},
            "extent_m": attrs.get("envelope_extent_m"), "task": task, **arrays}


def drawn_run(run: RunRecord, task: Task | None, keep: bool = True) -> RunRecord:
    """``run`` with ``collision_points`` (k, 2) m, the start of each wall contact found on
    the full-rate path, and (``keep``) the thinned DRAWN_RUN_ARRAYS."""
    arrays: dict[str, np.ndarray] = {}
    if keep:
        arrays = dict(zip(DRAWN_RUN_ARRAYS, thin(*(run.arrays[k] for k in DRAWN_RUN_ARRAYS)),
                          strict=True))
        arrays = {k: np.ascontiguousarray(v) for k, v in arrays.items()}  # no view of the full
    arrays["collision_points"] = collision_points(run.arrays["position"], task)
    return replace(run, arrays=arrays)


def _draw_chosen(reader: SessionReader, data: ReportData, entries: list[dict[str, Any]],
                 ) -> None:
    """Give the patient runs Fig. 9 draws (runs_to_draw, per condition, as the figure
    picks them) their thinned arrays, read again; every other patient run keeps only its
    collision points. So a report holds the drawn series of at most MAX_DRAWN_RUNS runs
    per condition, whatever the session holds. The runs are picked by their RMS distance
    from the mean path (``rms_path_deviation_m``), as report.pdf.figure_pages hands it to
    Fig. 9: the typical and the worst runs are those far from the path, not those at
    another pace (the clock-time ``rms_deviation_m`` ranks runs by their pace under the
    progress reference)."""
    groups: dict[Any, list[int]] = {}
    for i, (entry, run) in enumerate(zip(entries, data.runs, strict=True)):
        if run.attrs.get("mode") == "patient":
            groups.setdefault(entry["condition"], []).append(i)
    for members in groups.values():
        rms = [(entries[i].get("metrics") or {}).get("rms_path_deviation_m") for i in members]
        for k in runs_to_draw(rms):
            i = members[k]
            run = data.runs[i]
            if "position" not in run.arrays:
                full = reader.run_columns(run.name, DRAWN_RUN_ARRAYS)
                drawn = dict(zip(DRAWN_RUN_ARRAYS,
                                 thin(*(full.arrays[k] for k in DRAWN_RUN_ARRAYS)), strict=True))
                data.runs[i] = replace(run, arrays={
                    **{k: np.ascontiguousarray(v) for k, v in drawn.items()},
                    "collision_points": run.arrays["collision_points"]})


@dataclass
class ReportData:
    """Arrays for the figures: trials, runs, the current model and the task (or None)."""

    demonstrations: list[TrialRecord]
    unassisted: list[TrialRecord]
    runs: list[RunRecord]  # each with the arrays in DRAWN_RUN_ARRAYS only
    model: StoredModel | None
    models: dict[str, StoredModel] = field(default_factory=dict)
    task: Task | None = None
    check: dict[str, Any] | None = None  # the latest rlfd check (report.check_figure)
    #: Layouts other than /task that runs were made on (rlfd assist --task), by name.
    layouts: dict[str, StoredLayout] = field(default_factory=dict)
    #: The task each demonstration was recorded on (None: unknown, e.g. a CSV import).
    demo_tasks: dict[str, Task | None] = field(default_factory=dict)
    #: The stiffness the runs applied (after the safety layer's cap and rise limit, and a
    #: check's floor), thinned for drawing: one entry per model, limits and layout, with
    #: ``fit_id``, ``layout``, ``rise_limit`` (N/m/s or None), ``t`` s, ``k_t``, ``k_n`` N/m.
    applied: list[dict[str, Any]] = field(default_factory=list)
    #: The layout this data is seen on (None: the session's /task; see on_layout).
    layout_name: str | None = None

    def on_layout(self, name: str | None) -> ReportData:
        """This data as seen on layout ``name`` (None: the session's /task): its task, and
        the model (of the layout's fit) with the schedule its runs used; demonstrations
        recorded on that layout only (none when it was never demonstrated on)."""
        if name is None or name not in self.layouts:
            return self
        layout = self.layouts[name]
        model = self.models.get(layout.fit_id, self.model)
        if model is not None and layout.schedule is not None:
            model = replace(model, schedule=layout.schedule)
        demos = [tr for tr in self.demonstrations
                 if self.demo_tasks.get(tr.name) == layout.task]
        return replace(self, model=model, task=layout.task, demonstrations=demos,
                       layout_name=name)


def _trial_entry(trial: TrialRecord, task: Task | None, model: StoredModel | None) -> dict:
    outcome = outcome_attrs(evaluate_path(trial.position, task)) if task else None
    return {"name": trial.name, "source": trial.attrs.get("source"),
            "task_id": None if task is None else task.task_id,
            "recorded_utc": trial.attrs.get("recorded_utc"),
            "seed": trial.attrs.get("seed"), "outcome": outcome,
            "metrics": movement_metrics(trial.t, trial.position, trial.force, task, model)}


def _run_entry(run: RunRecord, task: Task | None, model: StoredModel | None) -> dict:
    a = run.arrays
    entry = {"name": run.name, **{k: run.attrs[k] for k in RUN_OUTCOME_KEYS if k in run.attrs}}
    entry["layout"] = run.attrs.get("layout")  # None: the session's /task
    entry["metrics"] = movement_metrics(a["t"], a["position"], a["force"], task, model,
                                a["k_t"], a["k_n"])
    return entry


def _keep_applied(applied: list[dict[str, Any]], run: RunRecord,
                  reader: SessionReader | None = None) -> None:
    """Add ``run``'s applied stiffness, thinned, unless a run of its model, limits, floors and
    layout is there; against its stored phase (on the progress reference) or its time."""
    a = run.attrs
    limits = a.get("limits") or {}
    key = (str(a.get("fit_id")), str(sorted(limits.items())), a.get("stiffness_floor_factor"),
           a.get("wall_floor_factor"), a.get("layout"))
    if run.arrays["t"].shape[0] < 2 or any(e["key"] == key for e in applied):
        return
    t, phase = run.arrays["t"], run.arrays.get("phase")
    if phase is None and reader is not None:  # read only for the runs kept (a few)
        phase = reader.run_columns(run.name, ("phase",)).arrays.get("phase")
    t, k_t, k_n = thin(t - t[0] if phase is None else phase, run.arrays["k_t"], run.arrays["k_n"])
    rise = limits.get("stiffness_rise_limit")
    applied.append({"key": key, "fit_id": key[0], "layout": a.get("layout"),
                    "rise_limit": float(rise) if rise else None,
                    "floor_factor": a.get("stiffness_floor_factor"),
                    "wall_floor": a.get("wall_floor_factor"),
                    "t": t, "k_t": k_t, "k_n": k_n})


def _group_summary(entries: list[dict[str, Any]]) -> dict[str, Any] | None:
    """Success rate and mean metrics over a group of trials or runs (None when empty)."""
    if not entries:
        return None
    outcomes = [e.get("outcome") or e for e in entries]
    known = [o for o in outcomes if "success" in o]

    def mean(key: str) -> float | None:
        values = [e["metrics"].get(key) for e in entries if e["metrics"].get(key) is not None]
        return float(np.mean(values)) if values else None

    def rate(test) -> float | None:
        return float(np.mean([bool(test(o)) for o in known])) if known else None

    return {
        "n": len(entries),
        "success_rate": rate(lambda o: o["success"]),
        "goal_reached_rate": rate(lambda o: o.get("goal_reached")),
        "collision_free_rate": rate(lambda o: o.get("collisions", 0) == 0),
        "total_collisions": sum(int(o.get("collisions", 0)) for o in known) if known else None,
        "protective_stops": sum(o.get("stop_reason", "none") not in ("none", None)
                                for o in outcomes),
        "mean_collisions": (float(np.mean([o["collisions"] for o in known])) if known
                            else None),
        "mean_final_distance_m": (float(np.mean([o["final_distance_m"] for o in known]))
                                  if known else None),
        "metric_means": {key: mean(key) for key in entries[0]["metrics"]},
    }


def model_on(model: StoredModel | None, layout: Task | None, session_task: Task | None,
             cache: dict[str, StoredModel]) -> StoredModel | None:
    """The model as it assists on ``layout``: a task-parameterised model's schedule
    reproduced there (a trial on another layout is measured against that); otherwise the
    model as stored."""
    if model is None or layout is None or layout == session_task or model.profile is None \
            or not of_stored(model).layout_dependent:
        return model
    key = layout.model_dump_json()  # one reproduction per layout (``cache``: per report)
    if key not in cache:
        try:
            cache[key] = replace(model, schedule=of_stored(model).schedule_on(
                layout, model.profile, what=f"layout {layout.task_id}"))
        except ValueError:  # another game: judged against the stored schedule
            cache[key] = model
    return cache[key]


def _models(reader: SessionReader) -> dict[str, StoredModel]:
    """Every model of the session, each read once, by where it is stored ("model",
    "model_history/<fit_id>")."""
    out = {"model": reader.model()} if reader.has_model() else {}
    for where in reader.model_history():
        out[where] = reader.model(where)
    return out


def therapist_notes(audit: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The notes ``rlfd note`` added (audit entries of action ``note``), oldest first."""
    return [{"utc": e.get("utc"), "user": e.get("user"),
             "text": (e.get("details") or {}).get("text", e.get("summary"))}
            for e in audit if e.get("action") == "note"]


def reaching_summary(entries: list[dict[str, Any]]) -> dict[str, Any] | None:
    """Per reaching measure (workflow.history.REACHING): mean, SD (ddof 1) and n over the
    entries that have it; None for no entries."""
    from rlfd_cli.workflow.history import reaching_values

    if not entries:
        return None
    out: dict[str, Any] = {}
    for key, values in reaching_values(entries).items():
        out[key] = {"mean": float(np.mean(values)) if values else None,
                    "sd": float(np.std(values, ddof=1)) if len(values) > 1 else None,
                    "n": len(values)}
    return out


def assistance_now(model: StoredModel | None, reader: SessionReader,
                   runs: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The assistance level of this visit: the current schedule's stiffness (N/m), its share
    of the learnt one when adapted, and the mean stiffness the assisted runs applied."""
    from rlfd_cli.workflow.adapting import adaptation_summary
    from rlfd_cli.workflow.history import stiffness_schedule

    if model is None:
        return None
    adapted = adaptation_summary(reader)
    applied = [r["metrics"].get("mean_k_n_n_per_m") for r in runs
               if (r.get("metrics") or {}).get("mean_k_n_n_per_m") is not None]
    return {"fit_id": model.attrs.get("fit_id"), "schedule": stiffness_schedule(model.schedule),
            "adapted": adapted is not None,
            "share_of_learnt": None if adapted is None else adapted["stiffness_share_of_learnt"],
            "applied_k_n_mean": float(np.mean(applied)) if applied else None}


def progress(path: Path, doc: dict[str, Any], history: Path | None) -> dict[str, Any]:
    """Progress over visits (``rlfd report --history DIR``, or the sessions beside the file):
    the previous visit's assistance, schedule and dose against this one's, the change of
    each reaching measure with its MDC95, and one trend row per visit (oldest first)."""
    from rlfd_cli.workflow.history import (
        BUNDLED_PATIENT_ID,
        earlier_visits,
        reaching_changes,
        reaching_values,
        visit_measures,
    )

    found, skipped, copies, how = earlier_visits(path, doc["session"], history)
    out: dict[str, Any] = {"searched": how, "skipped_files": skipped, "copies": copies,
                           "visits": len(found) + 1,
                           "previous": None, "changes": {}, "trend": []}
    if doc["session"].get("patient_id") == BUNDLED_PATIENT_ID and found:
        out["caution"] = (f"patient id {BUNDLED_PATIENT_ID} is the bundled profile's: "
                          "sessions of different people may share it")
    visits = [visit_measures(Path(h["file"])) for h in found]
    now = {"assisted": reaching_values(doc["assisted"]),
           "unassisted": reaching_values(doc["unassisted"])}
    for v in visits:
        out["trend"].append(_trend_row(v, v["reaching"]))
    out["trend"].append(_trend_row({**doc["session"], **(doc.get("history_row") or {}),
                                    "file": doc["session"]["file"]}, now))
    if visits:
        last = visits[-1]
        out["previous"] = {k: last.get(k) for k in (
            "file", "session_id", "created_utc", "assistance_level",
            "assisted_mean_k_n_n_per_m", "assisted_success_rate", "unassisted_success_rate",
            "model_fit_id", "model_adapted", "schedule", "dose", "run_fit_ids", "layouts")}
        base = (doc.get("task") or {}).get("task_id")
        named = {la["name"]: la["task_id"] for la in doc.get("run_layouts") or []}
        here = sorted({str(named.get(r.get("layout"), base) if r.get("layout") else base)
                       for r in doc["assisted"] if r.get("mode") == "patient"} |
                      {str(t.get("task_id")) for t in doc["unassisted"]})
        if last.get("layouts") and here and last["layouts"] != here:
            out["layout_differs"] = (
                f"the previous visit's runs were on layout {', '.join(last['layouts'])}, "
                f"this one's on {', '.join(here)}: the reaching measures depend on the "
                "layout, so they are not compared")
        else:
            out["changes"] = {group: reaching_changes(last["reaching"][group], now[group])
                              for group in ("assisted", "unassisted")}
    return out


def _trend_row(visit: dict[str, Any],
               reaching: dict[str, dict[str, list[float]]]) -> dict[str, Any]:
    return {"file": visit.get("file"), "created_utc": visit.get("created_utc"),
            "assisted_success_rate": visit.get("assisted_success_rate"),
            "unassisted_success_rate": visit.get("unassisted_success_rate"),
            "assistance_level": visit.get("assistance_level"),
            "assisted_mean_k_n_n_per_m": visit.get("assisted_mean_k_n_n_per_m"),
            "reaching_means": {group: {k: (float(np.mean(v)) if v else None)
                                       for k, v in values.items()}
                               for group, values in reaching.items()}}


def session_report(path: str | Path, history: Path | None = None, *,
                   with_progress: bool = False) -> tuple[dict[str, Any], ReportData]:
    """Read a session (read-only) and compute every metric; see the module docstring.
    ``with_progress``: also compare with the patient's earlier visits (``progress``), found
    in ``history`` or, when it is None, beside the file."""
    with read_session(path) as reader:
        attrs = reader.attrs
        profile, _, profile_attrs = reader.profile()
        task_text = reader.task_text()
        task = task_from_text(task_text, f"{path}:/task/yaml") if task_text else None
        stored = _models(reader)
        model = stored.get("model")
        models = {str(m.attrs["fit_id"]) if where == "model" else where.rsplit("/", 1)[-1]: m
                  for where, m in stored.items()}  # by fit id (a stored older fit wins)
        data = ReportData(reader.trials(DEMONSTRATIONS), reader.trials(UNASSISTED), [],
                          model, models, task, load_check(reader), stored_layouts(reader))
        # each trial is judged on the layout it was made on (its own task, else /task)
        on = {(kind, tr.name): reader.trial_task(tr.name, kind)
              for kind, trials in ((DEMONSTRATIONS, data.demonstrations),
                                   (UNASSISTED, data.unassisted)) for tr in trials}
        data.demo_tasks = {tr.name: on[DEMONSTRATIONS, tr.name] for tr in data.demonstrations}
        # One run in memory at a time: its metrics are computed as it is read, and the
        # figures keep only the arrays they draw (a report of 1000 runs held all 13 columns)
        runs = []
        history_runs: list[dict[str, Any]] = []  # rlfd history's rows, from the same read
        learnt_cache: dict[str, Any] = {}
        columns = REPORT_RUN_COLUMNS + (RUN_ROW_COLUMNS if with_progress else ())
        names = reader.run_names()
        # a few runs: each keeps its drawn series; many: only those Fig. 9 draws (below)
        keep_all = len(names) <= drawn_series.MAX_DRAWN_RUNS
        for name in names:  # each run against the task and schedule it used
            run = reader.run_columns(name, columns)
            seen = data.on_layout(run.attrs.get("layout"))
            fit = str(run.attrs.get("fit_id"))
            used = seen.model if run.attrs.get("layout") in data.layouts else models.get(
                fit, model)
            runs.append(_run_entry(run, seen.task or task, used))
            if with_progress and run.attrs.get("mode") == "patient":  # (the path distance:
                on_path = runs[-1]["metrics"].get("rms_path_deviation_m")  # the report's)
                history_runs.append(run_row(run, reader, learnt_cache, stored, on_path))
            _keep_applied(data.applied, run, reader)
            data.runs.append(drawn_run(run, seen.task or task,
                                       keep_all or run.attrs.get("mode") != "patient"))
        conditions = run_conditions(data.runs, CONDITION_LIMITS, CONDITION_EXTRAS, {
            name: f"layout {layout.task.task_id} ({name})"
            for name, layout in data.layouts.items()})
        for entry, run in zip(runs, data.runs, strict=True):
            entry["condition"] = conditions.of_run[run.name]
        if not keep_all:
            _draw_chosen(reader, data, runs)
        audit = reader.audit()
        history_row = (entry_of(Path(path), reader, history_runs, model, data.unassisted)
                       if with_progress else None)
        verdict = safety_verdict(reader, model)
        patient_runs_now = [r for r in runs if r.get("mode") == "patient"]
        assistance = assistance_now(model, reader, patient_runs_now)
    cache: dict[str, StoredModel] = {}
    demos = [_trial_entry(tr, on[DEMONSTRATIONS, tr.name],
                          model_on(model, on[DEMONSTRATIONS, tr.name], task, cache))
             for tr in data.demonstrations]
    alone = [_trial_entry(tr, on[UNASSISTED, tr.name],
                          model_on(model, on[UNASSISTED, tr.name], task, cache))
             for tr in data.unassisted]
    patient_runs = [r for r in runs if r.get("mode") == "patient"]
    worst = [r for r in runs if r.get("mode") == "worst_case"]
    doc: dict[str, Any] = {
        "report_format": REPORT_FORMAT,
        "report_version": REPORT_VERSION,
        "generated_utc": utc_now(),
        "generated_by": f"rlfd {__version__}",
        "session": {
            "file": str(path), "session_id": attrs.get("session_id"),
            "patient_id": attrs.get("patient_id"), "created_utc": attrs.get("created_utc"),
            "last_changed_utc": audit[-1]["utc"] if audit else None,
            "rlfd_version": attrs.get("rlfd_version"), "format_version":
                attrs.get("format_version"), "audit_entries": len(audit),
            "continued_from_session_id": attrs.get("continued_from_session_id"),
        },
        "data_origin": data_origin(data.demonstrations + data.unassisted, data.runs),
        "profile": {**profile.model_dump(), "source": profile_attrs.get("source")},
        "task": task.model_dump() if task else None,
        "run_layouts": [layout_summary(layout, [r.name for r in data.runs
                                                if r.attrs.get("layout") == name])
                        for name, layout in data.layouts.items()],
        "conditions": conditions.table,
        "model": model_summary(model) if model else None,
        "demonstrations": demos,
        "unassisted": alone,
        "assisted": patient_runs,
        "worst_case": worst,
        "comparison": {"demonstrations": _group_summary(demos),
                       "unassisted": _group_summary(alone),
                       "assisted": _group_summary(patient_runs),
                       "worst_case": _group_summary(worst)},
        "comparison_by_condition": [
            {"condition": c["id"],
             "assisted": _group_summary([r for r in patient_runs if r["condition"] == c["id"]]),
             "worst_case": _group_summary([r for r in worst if r["condition"] == c["id"]])}
            for c in conditions.table],
        "latest_check": ({"name": data.check["name"], **data.check["summary"]}
                         if data.check else None),
        "safety_check": verdict,
        # gate's run attribute (workflow.gate.Decision.attrs): gate = "unchecked"
        "unchecked_runs": [r.name for r in data.runs if r.attrs.get("gate") == "unchecked"
                           or r.attrs.get("unchecked") is True],
        "reaching": {"assisted": reaching_summary(patient_runs),
                     "unassisted": reaching_summary(alone),
                     "demonstrations": reaching_summary(demos)},
        "assistance": assistance,
        "dose": dose(patient_runs, alone),
        "notes": therapist_notes(audit),
    }
    if with_progress:
        doc["history_row"] = history_row  # as rlfd history counts them (workflow.history)
        doc["progress"] = progress(Path(path), doc, history)
        doc.pop("history_row")
    return doc, data
