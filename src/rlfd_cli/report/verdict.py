"""The plain-language lines of a report: the verdict on page 1 and the notes that explain the
measures a reader would question. Pure text from the report document (no drawing), so the
words can be tested against the numbers.

Every sentence states only what the data show: reaching B and touching a wall are separate
measures and are counted separately.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any, TypeGuard

from rlfd_cli.workflow.summary import settings_phrase

MM = 1000.0


def local_time(utc: Any, seconds: bool = True) -> str:
    """An ISO 8601 UTC time stamp ("...Z") in the local time zone with its offset, e.g.
    "2026-12-20 20:07:52 +01:00"; "unknown" when there is none or it does not parse."""
    if not isinstance(utc, str) or not utc:
        return "unknown"
    try:
        when = datetime.fromisoformat(utc.replace("Z", "+00:00")).astimezone()
    except ValueError:
        return utc
    offset = when.strftime("%z")
    return when.strftime("%Y-%m-%d %H:%M" + (":%S" if seconds else "")) + \
        f" {offset[:3]}:{offset[3:]}"


def _pct(p: Any) -> str:
    return f"{100 * p:.1f} %" if _finite(p) else "-"


def allowed_phrase(limit: Any) -> str:
    """The check's limit on the collision probability in words: "none allowed" for 0 (no
    run may touch a wall), else "allowed at most 1.0 %"."""
    return "none allowed" if _finite(limit) and limit == 0 else f"allowed at most {_pct(limit)}"


def safety_verdict_lines(doc: dict[str, Any]) -> tuple[str, str, list[str]]:
    """(headline, colour, detail lines) of page 1's safety verdict: whether the current
    model passed rlfd check, on which layout, how many runs, the collision probability with
    its 95 % Wilson interval, and the settings."""
    v = doc.get("safety_check") or {"status": "not_checked", "reason": "no check stored"}
    lines: list[str] = []
    if v["status"] == "not_checked":
        head, colour = "SAFETY CHECK NOT RUN for the current model", "darkorange"
        lines.append(f"{v.get('reason', 'no check')}: nothing says yet that this model's "
                     "assistance keeps the handle off the walls (run rlfd check SESSION).")
    else:
        passed = v["status"] == "passed"
        head = ("SAFETY CHECK PASSED" if passed else "SAFETY CHECK FAILED") + \
            f" ({v.get('check')}, model {v.get('current_fit_id')})"
        colour = "forestgreen" if passed else "firebrick"
        lo, hi = (v.get("collision_ci95") or [None, None])[:2]
        lines.append(
            f"On layout {v.get('layout') or 'of the session'}: {v.get('collisions')} of "
            f"{v.get('runs')} simulated runs (patients and pushes, seed {v.get('seed')}) "
            f"touched a wall: collision probability {_pct(v.get('collision_probability'))} "
            f"(95 % Wilson interval {_pct(lo)} to {_pct(hi)}); "
            f"{allowed_phrase(v.get('max_collision_probability'))}.")
        lines.append(f"Settings: {settings_phrase(v.get('settings'))}.")
        if v.get("not_undone_by"):
            lines.append(f"The later {v['not_undone_by']} passed with settings as loose as "
                         "these (fewer runs, another seed or a looser limit): a later pass "
                         "does not undo a failure, and rlfd assist refuses these settings.")
        others = [c for c in v.get("by_layout") or [] if c["check"] != v.get("check")]
        if others:
            lines.append("Other layouts: " + "; ".join(
                f"{c['status']} on {c['layout']} ({c['check']}: {c['collisions']} of "
                f"{c['runs']} runs collided)" for c in others) + ".")
        beyond = v.get("capacity_problems") or []
        if not passed and beyond:
            lines.append("Do not use this model's assistance: no safety setting can make it "
                         f"pass (rlfd check --tune cannot either): {beyond[0]}.")
        elif not passed:
            lines.append("Do not use this model's assistance as it is: rlfd check --tune "
                         "looks for safety settings that pass.")
    unchecked = doc.get("unchecked_runs") or []
    if unchecked:
        lines.append(f"{len(unchecked)} run(s) here were made with --unchecked, without a "
                     "passing check.")
    return head, colour, lines


def _outcome(entry: dict[str, Any]) -> dict[str, Any]:
    return entry.get("outcome") or entry


def _stopped(o: dict[str, Any]) -> bool:
    return o.get("stop_reason", "none") not in ("none", None)


def _finite(value: Any) -> TypeGuard[float]:
    return isinstance(value, int | float) and value == value and abs(value) != float("inf")


def gaps_phrase(outcomes: list[dict[str, Any]]) -> str:
    """'both gaps', 'all 3 gaps', 'the gap' or 'every gap': by the gaps the outcomes name."""
    n = max((len(o.get("collisions_by_gap") or {}) for o in outcomes), default=0)
    return {0: "every gap", 1: "the gap", 2: "both gaps"}.get(n, f"all {n} gaps")


def count_phrase(entries: list[dict[str, Any]], noun: str) -> str:
    """'3 of 3 runs reached B through both gaps without touching a wall' and the like (the
    number of gaps the layout's outcomes name)."""
    outcomes = [_outcome(e) for e in entries if "success" in _outcome(e)]
    n = len(outcomes)
    if n == 0:
        return f"{len(entries)} {noun}, no task to judge them on (imported without a task)"
    success = sum(bool(o["success"]) for o in outcomes)
    reached = sum(bool(o.get("goal_reached")) for o in outcomes)
    clean = sum(int(o.get("collisions", 0)) == 0 for o in outcomes)
    collisions = sum(int(o.get("collisions", 0)) for o in outcomes)
    stops = sum(_stopped(o) for o in outcomes)
    if success == n:
        text = f"{n} of {n} {noun} reached B through {gaps_phrase(outcomes)} without " \
            "touching a wall"
    else:
        text = (f"{reached} of {n} {noun} reached B; {clean} of {n} without touching a wall "
                f"({collisions} wall collision{'s' if collisions != 1 else ''} in total)")
        if success and success != min(reached, clean):
            text += f"; {success} did both and passed the gaps in order"
    if stops:
        text += f"; {stops} ended with a protective stop"
    return text


def distance_range(entries: list[dict[str, Any]]) -> str | None:
    distances = [_outcome(e).get("final_distance_m") for e in entries]
    values = [v * MM for v in distances if _finite(v)]
    if not values:
        return None
    lo, hi = min(values), max(values)
    return f"{lo:.0f} mm" if round(lo) == round(hi) else f"{lo:.0f}-{hi:.0f} mm"


def worst_case_phrase(entries: list[dict[str, Any]], tolerance_m: float | None,
                      f_max: float, explain: bool = True) -> str:
    """What the worst-case runs did; ``explain``: first say what is expected of them."""
    n = len(entries)
    collisions = sum(int(e.get("collisions", 0)) for e in entries)
    hit = sum(int(e.get("collisions", 0)) > 0 for e in entries)
    reached = sum(bool(e.get("goal_reached")) for e in entries)
    text = ((f"the robot against a constant push of f_max = {f_max:g} N (the patient's "
             f"largest force) in {n} direction{'s' if n != 1 else ''}; expected: no wall "
             "collision, and B need not be reached (the push holds the handle off the "
             "path). Result: ") if explain else
            f"constant push of f_max = {f_max:g} N in {n} direction{'s' if n != 1 else ''}: ")
    text += ("no wall collision" if collisions == 0
             else f"{collisions} wall collision{'s' if collisions != 1 else ''} "
                  f"(in {hit} of {n} runs)")
    far = distance_range(entries)
    goal = f"within {tolerance_m * MM:.0f} mm of B" if tolerance_m else "at B"
    text += f"; {reached} of {n} ended {goal}"
    if far is not None:
        text += f" (final distance {far})"
    stops = sum(_stopped(e) for e in entries)
    if stops:
        text += f"; {stops} ended with a protective stop"
    return text


def distinguishing_labels(conditions: list[dict[str, Any]]) -> dict[str, str]:
    """Per condition id, only the parts of its label that not every condition shares."""
    parts = {c["id"]: c["label"].split("; ") for c in conditions}
    common = set.intersection(*(set(p) for p in parts.values())) if parts else set()
    return {cid: "; ".join(x for x in p if x not in common) or "; ".join(p)
            for cid, p in parts.items()}


def verdict_lines(doc: dict[str, Any]) -> list[str]:
    """One sentence per group (and per condition when runs were made under several)."""
    lines = []
    conditions = doc.get("conditions") or []
    several = len(conditions) > 1
    tolerance = (doc.get("task") or {}).get("goal", {}).get("tolerance")
    f_max = doc["profile"]["f_max"]
    short = distinguishing_labels(conditions)
    for c in conditions if doc["assisted"] or doc["worst_case"] else []:
        tag = f" ({c['id']}: {short[c['id']]})" if several else ""
        runs = [e for e in doc["assisted"] if e.get("condition") == c["id"]]
        worst = [e for e in doc["worst_case"] if e.get("condition") == c["id"]]
        if runs:
            lines.append(f"Assisted{tag}: {count_phrase(runs, 'runs')}{_force(runs)}.")
        if worst:
            first = not any(line.startswith("Worst case") for line in lines)
            lines.append(f"Worst case{tag}: "
                         f"{worst_case_phrase(worst, tolerance, f_max, explain=first)}.")
    if doc["unassisted"]:
        lines.append(f"Patient alone: {count_phrase(doc['unassisted'], 'trials')}.")
    if doc["demonstrations"]:
        lines.append(f"Demonstrations (therapist with patient): "
                     f"{count_phrase(doc['demonstrations'], 'trials')}.")
    if not doc["assisted"] and not doc["worst_case"]:
        lines.append("No assisted runs yet (rlfd fit, then rlfd assist)." if doc["model"]
                     else "No model fitted yet (rlfd fit), so no assisted runs.")
    return lines


def _force(entries: list[dict[str, Any]]) -> str:
    """'; patient's force at the handle: mean 4.1 N, peak 10.2 N' over runs that have it."""
    means = [e["metrics"]["mean_force_n"] for e in entries
             if _finite((e.get("metrics") or {}).get("mean_force_n"))]
    peaks = [e["metrics"]["peak_force_n"] for e in entries
             if _finite((e.get("metrics") or {}).get("peak_force_n"))]
    if not means or not peaks:
        return ""
    return (f"; the patient's force on the handle: mean {sum(means) / len(means):.1f} N, "
            f"peak {max(peaks):.1f} N")


def _mean(summary: dict[str, Any] | None, key: str) -> float | None:
    if not summary:
        return None
    value = summary.get(key, summary.get("metric_means", {}).get(key))
    return value if _finite(value) else None


def measure_notes(doc: dict[str, Any]) -> list[str]:
    """What the questioned measures mean, with the numbers of this session where they
    explain a surprising value."""
    c = doc["comparison"]
    notes = [
        "Reached B: the movement ended within the goal tolerance of B. Wall collision: the "
        "handle touched a wall. They are counted separately; success needs both (B reached, "
        "no collision) and the gaps passed in order.",
    ]
    band = ("Within the 3σ band: the share of samples within 3 standard deviations of the "
            "mean path, across it (the band of Fig. 8a), whatever their timing. The stiffness is "
            "k = f_max / (3σ), so a patient pushing with the full f_max is held at the edge "
            "of the band: the share falls the harder the patient pushes, even on a run "
            "without any collision.")
    assisted = c.get("assisted")
    mean_force = _mean(assisted, "mean_force_n")
    share = _mean(assisted, "share_within_3sigma_of_path")
    if mean_force is not None and share is not None:
        band += (f" Here the assisted patient pushed on the handle with {mean_force:.1f} N "
                 f"on average (the patient's force; f_max {doc['profile']['f_max']:g} N), "
                 f"and {share * 100:.0f}% of the samples were inside.")
    notes.append(band)
    sparc = ("SPARC: smoothness of the speed profile (spectral arc length); closer to 0 is "
             "smoother. It rates the shape of the speed curve only, not where the hand went.")
    alone, demos = _mean(c.get("unassisted"), "sparc"), _mean(c.get("demonstrations"), "sparc")
    if alone is not None and demos is not None and alone > demos:
        sparc += (f" Here the patient alone ({alone:.2f}) rates smoother than the "
                  f"demonstrations ({demos:.2f}): one direct push (towards B′) has a simpler "
                  "speed curve than a movement that slows down for each gap.")
    notes.append(sparc)
    return notes
