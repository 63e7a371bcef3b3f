"""What ``rlfd inspect`` shows: one summary document, printed as text or JSON.

The JSON keys are documented in docs/json-output.md; numbers are SI, and a key's suffix names
its unit where it is not obvious (``_s``, ``_hz``, ``_m``, ``_n_per_m``).
"""

from __future__ import annotations

from typing import Any, TypeGuard

import numpy as np

from rlfd_cli.console import range_text
from rlfd_cli.files.records import StoredModel
from rlfd_cli.files.session import SessionReader
from rlfd_cli.files.spec import DEMONSTRATIONS, UNASSISTED
from rlfd_cli.model.interface import of_stored
from rlfd_cli.model.schedule import Schedule
from rlfd_cli.workflow.session_warnings import session_warnings


def _range(values: np.ndarray) -> dict[str, float]:
    return {"min": float(np.min(values)), "max": float(np.max(values))}


def capped_share(k: np.ndarray, k_max: float) -> float:
    """Share of the time grid (0..1) where the stiffness sits at the k_max cap."""
    return float(np.mean(k >= k_max * (1.0 - 1e-12)))


def schedule_summary(schedule: Schedule) -> dict[str, Any]:
    """Time span, sigma and k ranges, and the share of time at k_max, for one schedule."""
    return {
        "t_start_s": float(schedule.t[0]),
        "t_end_s": float(schedule.t[-1]),
        "n_ticks": int(schedule.t.shape[0]),
        "dt_s": schedule.dt,
        "sigma_t_m": _range(schedule.sigma_t),
        "sigma_n_m": _range(schedule.sigma_n),
        "k_t_n_per_m": _range(schedule.k_t),
        "k_n_n_per_m": _range(schedule.k_n),
        "share_at_k_max": {"t": capped_share(schedule.k_t, schedule.k_max),
                           "n": capped_share(schedule.k_n, schedule.k_max)},
        "f_max_n": schedule.f_max,
        "k_max_n_per_m": schedule.k_max,
        "tau_s": schedule.tau,
    }


def selection_table(sel: Any, cv: dict[str, list] | None = None) -> list[dict[str, Any]]:
    """One row per candidate K: BIC, and with held-out scores their mean and standard error
    over the left-out demonstrations (nats per sample) and the mean held-out coverage."""
    if cv is None and getattr(sel, "cv_mean", None) is not None:
        cv = {"cv_k": sel.k_values.tolist(), "cv_mean": sel.cv_mean.tolist(),
              "cv_se": sel.cv_se.tolist(), "heldout_coverage": sel.coverage.tolist()}
    rows = []
    for k, b in zip(sel.k_values, sel.bic, strict=True):
        row: dict[str, Any] = {"K": int(k), "bic": float(b)}
        if cv and int(k) in cv["cv_k"]:
            j = cv["cv_k"].index(int(k))
            row.update({"heldout_score": float(cv["cv_mean"][j]),
                        "heldout_score_se": float(cv["cv_se"][j]),
                        "heldout_coverage": float(np.mean(cv["heldout_coverage"][j]))})
        rows.append(row)
    return rows


def heldout_coverage(sel: Any, trials: list[str] | None = None,
                     cv: dict[str, list] | None = None) -> dict[str, Any] | None:
    """At the chosen K: per left-out demonstration, the share of its samples inside the
    3-sigma ellipse of the model fitted without it; their mean and minimum. None without
    held-out scores (one demonstration)."""
    if cv is None:
        if getattr(sel, "coverage", None) is None:
            return None
        cv = {"cv_k": sel.k_values.tolist(), "heldout_coverage": sel.coverage.tolist()}
    if int(sel.chosen) not in cv["cv_k"]:
        return None
    shares = [float(v) for v in cv["heldout_coverage"][cv["cv_k"].index(int(sel.chosen))]]
    return {"K": int(sel.chosen), "band": "3 sigma (Mahalanobis distance <= 3)",
            "per_trial": per_trial(shares, trials),
            "mean": float(np.mean(shares)), "min": float(np.min(shares))}


def per_trial(shares: list[float], trials: list[str] | None) -> dict[str, float]:
    """Per-demonstration values by name (#1, #2, ... when the names do not match)."""
    names = trials if trials and len(trials) == len(shares) else [
        f"#{i + 1}" for i in range(len(shares))]
    return dict(zip(names, shares, strict=True))


def model_summary(model: StoredModel) -> dict[str, Any]:
    """K, the K-selection table and the rule, the held-out coverage, the fit's inputs, and
    the schedule summary."""
    sel = model.selection
    attrs = model.attrs
    cv = None
    if "cv_k" in attrs:
        cv = {key: list(attrs[key]) for key in ("cv_k", "cv_mean", "cv_se",
                                                 "heldout_coverage")}
        cv["cv_k"] = [int(k) for k in cv["cv_k"]]
    return {
        "fit_id": attrs.get("fit_id"),
        "created_utc": attrs.get("created_utc"),
        "K": model.gmm.n_components,
        "k_rule": sel.rule,
        "k_rule_name": attrs.get("k_rule_name"),
        "bic": selection_table(sel, cv),
        "heldout_coverage": heldout_coverage(sel, list(attrs.get("trials", [])), cv)
        if cv else None,
        "flagged": attrs.get("flagged", []),
        "trials": attrs.get("trials", []),
        "seed": attrs.get("seed"),
        "fit_rate_hz": attrs.get("fit_rate_hz"),
        "time_alignment": attrs.get("time_alignment"),
        "t_canonical_s": attrs.get("t_canonical"),
        "warps": attrs.get("warps"),
        "band": band_summary(str(attrs.get("band", "gmr")), attrs.get("band_kernel_width_s"),
                             attrs.get("band_heldout_coverage"), list(attrs.get("trials", []))),
        "n_samples": attrs.get("n_samples"),
        "n_fit_samples": attrs.get("n_fit_samples"),
        "schedule": schedule_summary(model.schedule),
        **model_kind(model),
    }


def format_warps(doc: dict[str, Any]) -> list[str]:
    """The time alignment's per-demonstration warp ranges as text lines (none without)."""
    warps = doc.get("warps")
    if not warps:
        return []
    lines = [f"time warps onto the canonical {float(doc['t_canonical_s']):.2f} s "
             "(local pace, canonical s per s; largest shift from a uniform rescaling)"]
    for name, w in warps.items():
        mark = "  EXTREME" if w.get("extreme") else ""
        lines.append(f"  {name}: pace {w['rate_min']:.2f}x..{w['rate_max']:.2f}x, shift "
                     f"{w['shift_max_s']:.2f} s{mark}")
    return lines


def model_kind(model: StoredModel) -> dict[str, Any]:
    """``kind`` (plain or task-parameterised) and, for the latter, its frames and the
    layouts (task ids) of the demonstrations it was fitted on."""
    return of_stored(model).describe()


def _trial_entry(reader: SessionReader, kind: str, name: str,
                 on_layout: dict[tuple[str, str], str]) -> dict[str, Any]:
    trial = reader.trial(name, kind)
    return {
        "name": name,
        "duration_s": trial.duration,
        "n_samples": int(trial.t.shape[0]),
        "sample_rate_hz": trial.sample_rate_hz,
        "source": trial.attrs.get("source"),
        "recorded_utc": trial.attrs.get("recorded_utc"),
        "has_force": trial.force is not None,
        "task_id": on_layout.get((kind, name)),
    }


def layouts_summary(reader: SessionReader) -> list[dict[str, Any]]:
    """Per layout the trials were made on (/task's first): its task_id, whether it is
    /task, and the names of the demonstrations and patient-alone trials made on it."""
    base = reader.task()
    return [{"task_id": layout.task_id, "is_session_task": layout.task == base,
             "demonstrations": list(layout.demonstrations),
             "unassisted": list(layout.unassisted)} for layout in reader.layouts()]


def session_summary(reader: SessionReader) -> dict[str, Any]:
    """Everything ``rlfd inspect`` reports about a session (reads and verifies what it uses)."""
    attrs = reader.attrs
    profile, _, profile_attrs = reader.profile()
    layouts = layouts_summary(reader)
    on_layout = {(kind, name): layout["task_id"] for layout in layouts
                 for kind in (DEMONSTRATIONS, UNASSISTED) for name in layout[kind]}
    trials = [_trial_entry(reader, DEMONSTRATIONS, n, on_layout)
              for n in reader.trial_names(DEMONSTRATIONS)]
    unassisted = [_trial_entry(reader, UNASSISTED, n, on_layout)
                  for n in reader.trial_names(UNASSISTED)]
    model = reader.model() if reader.has_model() else None
    runs = [{"name": n, **_run_outcome(reader.run_attrs(n))} for n in reader.run_names()]
    from rlfd_cli.workflow.layout_schedules import layout_summary, stored_layouts

    run_layouts = [layout_summary(layout, [r["name"] for r in runs if r.get("layout") == name])
                   for name, layout in stored_layouts(reader).items()]
    checks = reader.check_names()
    latest_check = None
    if checks:
        check_attrs = reader.check_attrs(checks[-1])
        latest_check = {"name": checks[-1], "recorded_utc": check_attrs.get("recorded_utc"),
                        **(check_attrs.get("summary") or {})}
    audit = reader.audit()
    doc: dict[str, Any] = {
        "file": reader.path,
        "format": attrs.get("format"),
        "format_version": attrs.get("format_version"),
        "session_id": attrs.get("session_id"),
        "patient_id": attrs.get("patient_id"),
        "created_utc": attrs.get("created_utc"),
        "rlfd_version": attrs.get("rlfd_version"),
        "profile": {**profile.model_dump(), "source": profile_attrs.get("source")},
        "trials": trials,
        "unassisted": unassisted,
        "layouts": layouts,
        "model": model_summary(model) if model else None,
        "model_history": [h.rsplit("/", 1)[-1] for h in reader.model_history()],
        "assistance": runs,
        "run_layouts": run_layouts,
        "latest_check": latest_check,
        "audit": [{k: e.get(k) for k in ("seq", "utc", "action", "summary", "argv",
                                          "rlfd_version", "user")} for e in audit],
    }
    from rlfd_cli.workflow.adapting import adaptation_summary

    doc["adaptation"] = adaptation_summary(reader)
    doc["warnings"] = session_warnings(doc, model)
    return doc


def _run_outcome(attrs: dict[str, Any]) -> dict[str, Any]:
    keys = ("mode", "success", "collisions", "stop_reason", "goal_reached", "seed",
            "fit_id", "worst_case_force_tn", "min_clearance_m", "energy", "task_id")
    out = {k: attrs[k] for k in keys if k in attrs}
    out["layout"] = attrs.get("layout")  # None: the session's /task
    return out


def _fmt_range(r: dict[str, float], scale: float, unit: str, digits: int = 1) -> str:
    return range_text(r["min"] * scale, r["max"] * scale, unit, digits)


def format_schedule(s: dict[str, Any]) -> list[str]:
    share = s["share_at_k_max"]
    return [
        f"  time span      {s['t_start_s']:.3f} .. {s['t_end_s']:.3f} s "
        f"({s['n_ticks']} ticks at {1 / s['dt_s']:.0f} Hz)",
        f"  sigma_t        {_fmt_range(s['sigma_t_m'], 1000, 'mm', 2)}",
        f"  sigma_n        {_fmt_range(s['sigma_n_m'], 1000, 'mm', 2)}",
        f"  k_t            {_fmt_range(s['k_t_n_per_m'], 1, 'N/m', 0)}",
        f"  k_n            {_fmt_range(s['k_n_n_per_m'], 1, 'N/m', 0)}",
        f"  at k_max       tangential {share['t']:.0%} of the time, normal {share['n']:.0%} "
        f"(k_max {s['k_max_n_per_m']:g} N/m)",
    ]


def format_bic(model: dict[str, Any]) -> list[str]:
    """The K table (BIC, held-out score +- SE, held-out coverage), the rule, the coverage."""
    held = any("heldout_score" in row for row in model["bic"])
    lines = ["  K     BIC" + ("          held-out score (nats/sample)  coverage" if held else "")]
    for row in model["bic"]:
        mark = "  <- chosen" if row["K"] == model["K"] else ""
        cv = ""
        if "heldout_score" in row:
            cv = (f"  {row['heldout_score']:9.3f} +- {row['heldout_score_se']:.3f}"
                  f"          {row['heldout_coverage']:6.1%}")
        lines.append(f"  {row['K']:<4d}  {row['bic']:12.1f}{cv}{mark}")
    lines.append(f"  rule: {model['k_rule']}")
    cov = model.get("heldout_coverage")
    if cov:
        per = ", ".join(f"{name} {share:.0%}" for name, share in cov["per_trial"].items())
        lines.append(f"  held-out coverage (K = {cov['K']}, the GMM's 3-sigma band): mean "
                     f"{cov['mean']:.1%}, min {cov['min']:.1%} ({per})")
    for flagged in model.get("flagged") or []:
        name = flagged["trial"] if isinstance(flagged, dict) else flagged
        lines.append(f"  flagged: {name} (held-out score far below the others)")
    return lines


def format_run(run: dict[str, Any]) -> str:
    """One line per assisted run: name, mode, verdict, collisions, goal, stop, seed, model."""
    verdict = "success" if run.get("success") else "failed"
    mode = run.get("mode", "?")
    if run.get("worst_case_force_tn"):
        f_t, f_n = run["worst_case_force_tn"]
        mode = f"worst case (F_T {f_t:+.1f} N, F_N {f_n:+.1f} N)"
    stop = run.get("stop_reason", "none")
    return (f"{run['name']}  {mode:<34} {verdict:<8} collisions {run.get('collisions', 0)}, "
            f"goal {'reached' if run.get('goal_reached') else 'missed'}"
            + ("" if stop == "none" else f", protective stop: {stop}")
            + format_clearance(run.get("min_clearance_m"))
            + f"  (seed {run.get('seed')}, {run.get('fit_id')}"
            + (f", on {run['layout']}" if run.get("layout") else "") + ")")


def format_clearance(clearance: dict[str, float] | None) -> str:
    """``, clearance C 7.8 mm, D -4.6 mm``: the handle's smallest clearance to each wall."""
    if not clearance:
        return ""
    return ", clearance " + ", ".join(f"{gap} {value * 1000:.1f} mm"
                                      for gap, value in clearance.items())


def settings_phrase(settings: dict[str, Any] | None) -> str:
    """The settings a check was made with, in words with units."""
    if not settings:
        return "settings not stored"
    from rlfd_cli.control.tuning import Tuning

    limits = settings.get("limits") or {}
    tank = settings.get("tank") or {}
    tuning = Tuning.from_attrs(settings.get("tuning"))
    rise = limits.get("stiffness_rise_limit")
    if not tuning.stiffness_rise_limit and _finite_number(rise) and rise > 0:  # 0: none
        tuning = Tuning(float(limits["stiffness_rise_limit"]), tuning.floor_factor)
    wall = settings.get("wall_floor_factor")
    floor = ("the wall floor k >= f_max / clearance" if _finite_number(wall)
             else "no wall floor")
    parts = [tuning.describe() + f", {floor}" if tuning.stiffness_rise_limit
             or tuning.floor_factor else f"the learnt schedule (no stiffness-rise limit, {floor})",
             f"energy tank {tank.get('t_max_j', 0):g} J" if tank.get("enabled")
             else "energy tank off"]
    if _finite_number(limits.get("max_speed")):
        parts.append(f"speed limit {limits['max_speed']:g} m/s")
    if _finite_number(limits.get("force_trip")):
        parts.append(f"protective stop above {limits['force_trip']:g} N of patient's force")
    return ", ".join(parts)


def _finite_number(value: Any) -> TypeGuard[float]:
    return isinstance(value, int | float) and not isinstance(value, bool) and \
        value == value and abs(value) != float("inf")


def format_check(doc: dict[str, Any]) -> str:
    """The text form of a check's result (``rlfd check``, ``rlfd inspect``)."""
    lo, hi = doc["collision_ci95"]
    clear = doc["min_clearance_m"]
    lines = [
        f"  {doc['runs']} runs (seed {doc['seed']}): {doc['collisions']} collided, "
        f"probability {doc['collision_probability']:.4f} (95% CI {lo:.4f} .. {hi:.4f})"
        f" -> {'PASSED' if doc['passed'] else 'FAILED'} (limit "
        f"{doc['max_collision_probability']:g})",
        "  per gap        " + ", ".join(f"{g} {p:.4f}" for g, p in doc["per_gap"].items()),
        f"  goal reached   {doc['goal_rate']:.1%} of runs; success {doc['success_rate']:.1%}"
        f"; protective stops {doc.get('protective_stops', 0)}",
        f"  clearance      p0 {clear['p0'] * 1000:.2f} mm, p1 {clear['p1'] * 1000:.2f} mm, "
        f"p50 {clear['p50'] * 1000:.2f} mm",
        f"  deviation      max {doc['max_deviation_sigma']:.2f} sigma (measured on the robot);"
        f" {doc['max_deviation_sigma_below_k_max']:.2f} sigma where k < k_max",
        f"  freedom        mean k {doc['freedom']['mean_k_n_per_m']:.0f} N/m, RMS deviation "
        f"{doc['freedom']['rms_deviation_m'] * 1000:.2f} mm",
    ]
    e = doc["energy"]
    lines.append(f"  energy         max net generated {e['max_net_generated_j']:.4f} J "
                 f"({e['runs_generating_net_energy']} runs > 0), injected by k' mean "
                 f"{e['mean_injected_j']:.3f} J (max {e['max_injected_j']:.3f})")
    st = doc["stability"]
    share = st.get("violation_share", {})
    lines.append(f"  stability      Kronander-Billard k'/k < {st['bound_per_s']:.2f} 1/s: "
                 f"violated {share.get('t', 0):.1%} (T), {share.get('n', 0):.1%} (N) of "
                 "the time")
    lines.append(f"  settings       {settings_phrase(doc.get('settings'))}")
    for w in doc.get("worst", [])[:5]:
        clear_w = ", ".join(f"{g} {v * 1000:.2f} mm" for g, v in w["min_clearance_m"].items())
        lines.append(f"  worst run {w['run_index']:<5d} {w['description']}: {clear_w}"
                     f"{' COLLIDED' if w['collided'] else ''}")
    if "tune" in doc:
        lines.append("  tune           " + ("found" if doc["tune"]["found"] else "NOT found"))
        for t in doc["tune"]["tried"]:
            lo, hi = t["collision_ci95"]
            lines.append(f"    {t['description']}: {t['collision_probability']:.4f} "
                         f"({lo:.4f} .. {hi:.4f}), mean k "
                         f"{t['freedom']['mean_k_n_per_m']:.0f} N/m, RMS deviation "
                         f"{t['freedom']['rms_deviation_m'] * 1000:.2f} mm")
    return "\n".join(lines)


def band_summary(method: str, width_s: float | None, coverage: Any,
                 trials: list[str]) -> dict[str, Any]:
    """Where the mean path and band came from ("gmr" or "aligned"), the aligned band's kernel
    width (s) and held-out coverage per demonstration (None for GMR's: the K table's)."""
    return {"method": method, "kernel_width_s": None if width_s is None else float(width_s),
            "heldout_coverage": None if coverage is None else
            per_trial([float(v) for v in coverage], trials)}


def band_line(band: dict[str, Any]) -> str:
    """:func:`band_summary` in one line."""
    if band["method"] != "aligned":
        return "band: GMR of the GMM (eq. 3); its held-out coverage is the K table's"
    per = band.get("heldout_coverage") or {}
    return (f"band: the aligned demonstrations' own mean and covariance, smoothed over "
            f"{float(band['kernel_width_s'] or 0.0):g} s of canonical time (chosen on held-out "
            "demonstrations)" + (f"; held-out coverage (3-sigma band): mean "
                                 f"{np.mean(list(per.values())):.1%}, min {min(per.values()):.1%}"
                                 " (" + ", ".join(f"{name} {share:.0%}" for name, share in
                                                  per.items()) + ")" if per else ""))


def format_summary(doc: dict[str, Any]) -> str:
    """The text form of :func:`session_summary`."""
    p = doc["profile"]
    lines = [
        f"session   {doc['file']}",
        f"  id {doc['session_id']}, patient {doc['patient_id']}, created {doc['created_utc']}"
        f" with rlfd {doc['rlfd_version']} (format {doc['format_version']})",
        f"profile   f_max {p['f_max']:g} N, k_max {p['k_max']:g} N/m, tau {p['tau']:g} s"
        f"  [{p.get('source')}]",
    ]
    for title, entries in (("demonstrations", doc["trials"]), ("unassisted", doc["unassisted"])):
        if not entries and title == "unassisted":
            continue
        lines.append(f"{title} ({len(entries)})")
        several = len(doc.get("layouts", [])) > 1
        for t in entries:
            force = "" if t["has_force"] else ", no force"
            on = f"  on {t['task_id']}" if several and t.get("task_id") else ""
            lines.append(f"  {t['name']}  {t['duration_s']:6.2f} s  {t['n_samples']:6d} samples"
                         f"  {t['sample_rate_hz']:6.0f} Hz  {t['source']}{force}{on}")
    if doc.get("layouts"):
        lines.append(f"layouts ({len(doc['layouts'])})")
        for layout in doc["layouts"]:
            first = " (the session's task)" if layout["is_session_task"] else ""
            lines.append(f"  {layout['task_id']}{first}: {len(layout['demonstrations'])} "
                         f"demonstration(s), {len(layout['unassisted'])} patient-alone")
    model = doc["model"]
    if model:
        lines.append(f"model     {model['fit_id']} (K = {model['K']}, fitted "
                     f"{model['created_utc']} on {len(model['trials'])} trial(s), "
                     f"time {model['time_alignment']})")
        if model.get("kind") == "task-parameterised":
            lines.append(f"  task-parameterised over {len(model['frames'])} frames "
                         f"({', '.join(model['frames'])}); /model/schedule is its "
                         "reproduction on the session's task")
        lines += format_bic(model)
        lines += format_warps(model)
        lines.append(band_line(model["band"]))
        lines.append("schedule")
        lines += format_schedule(model["schedule"])
        if doc["model_history"]:
            lines.append(f"  earlier models: {', '.join(doc['model_history'])}")
        if doc.get("adaptation"):
            from rlfd_cli.workflow.adapting import format_adaptation

            lines.append(format_adaptation(doc["adaptation"]))
    if doc["assistance"]:
        lines.append(f"assistance ({len(doc['assistance'])} runs)")
        for run in doc["assistance"]:
            lines.append("  " + format_run(run))
    for layout in doc.get("run_layouts") or []:
        lines.append(f"layout    {layout['name']}: task {layout['task_id']} "
                     f"({layout['task_source']}), model {layout['fit_id']}, schedule "
                     f"{layout['schedule_source']}; runs {', '.join(layout['runs']) or 'none'}")
    if doc.get("latest_check"):
        check = doc["latest_check"]
        lines.append(f"latest check {check['name']} ({check.get('fit_id')}, "
                     f"{check.get('recorded_utc')})")
        if "collision_ci95" in check:
            lines.append(format_check(check))
    lines.append(f"audit log ({len(doc['audit'])} entries)")
    for entry in doc["audit"]:
        lines.append(f"  {entry['seq']:3d} {entry['utc']}  {entry['user']}  {entry['action']}: "
                     f"{entry['summary']}")
    if "verify" in doc:
        v = doc["verify"]
        state = "OK" if v["ok"] else f"{len(v['problems'])} problem(s)"
        lines.append(f"verify    {state}: {v['datasets_checked']} datasets checksummed, "
                     "audit chain checked")
        lines += [f"  {problem}" for problem in v["problems"]]
    if doc["warnings"]:
        lines.append("warnings")
        lines += [f"  - {w}" for w in doc["warnings"]]
    return "\n".join(lines)
