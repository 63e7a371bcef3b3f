"""The figure pages of the session report: Figs 7-10 of the paper, from one session."""

from __future__ import annotations

import math
import textwrap
from typing import Any

from rlfd_cli.report import mpl_setup  # noqa: F401  (first: see its docstring)

# isort: split
import matplotlib.pyplot as plt
import numpy as np

from rlfd_cli.files.records import RunRecord
from rlfd_cli.report.figures import (
    MM,
    PathStyle,
    label_plane,
    plot_demonstrations,
    plot_gmr_band,
    plot_paths,
    run_styles,
    task_legend_handles,
)
from rlfd_cli.report.placement import FOOTER_TOP, place_legend_below
from rlfd_cli.report.schedule_figures import (
    corner_peaks,
    corners,
    gap_times,
    mark_gap_times,
    normal_components,
    plot_sigma_and_stiffness,
    slow_peak,
)
from rlfd_cli.workflow.drawn import median_index, runs_to_draw, thin
from rlfd_cli.workflow.reporting import ReportData

PAGE = (11.69, 8.27)  # A4 landscape, inches
WORST_COLOURS = ("tab:blue", "tab:orange", "tab:cyan", "tab:brown")  # none is the mean's red


def gap_times_phrase(times: dict[str, float]) -> str:
    """"Dotted lines: t_C, t_D, when the mean path is in gaps C and D. " for the gaps drawn
    (empty when none is)."""
    if not times:
        return ""
    names = list(times)
    listed = names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]
    return (f"Dotted lines: {', '.join(f't_{g}' for g in names)}, when the mean path is in "
            f"gap{'s' if len(names) > 1 else ''} {listed}. ")

#: Figure fraction a caption line of 8 pt rises above its baseline (its cap height and a
#: little room): a legend above a caption whose first baseline is at y keeps above y + this.
CAPTION_RISE = 0.022


def _legend_below(fig: plt.Figure, ax, handles: list, floor: float,
                  ncols: tuple[int, ...] = (2, 3)) -> None:
    """The legend under ``ax``, above ``floor`` (the caption's or footer's top)."""
    place_legend_below(fig, ax, handles, floor, ncols=ncols)


def demonstration_page(data: ReportData) -> plt.Figure:
    fig = plt.figure(figsize=PAGE)
    parts = (["the task"] if data.task else []) + (["the patient alone"] if data.unassisted
                                                   else []) + ["the demonstrations"]
    parts += ["the GMM"] if data.model else []
    shown = ", ".join(parts[:-1]) + " and " + parts[-1] if len(parts) > 1 else parts[0]
    fig.suptitle(f"Fig. 7 - {shown[0].upper()}{shown[1:]}", fontsize=13, weight="bold")
    left_w = 0.27
    rows = [(0.55, 0.33), (0.10, 0.33)] if data.unassisted else [(0.30, 0.58)]
    if data.unassisted:
        ax = fig.add_axes((0.05, rows[0][0], left_w, rows[0][1]))
        paths = [tr.position for tr in data.unassisted]
        styles = run_styles([tr.name for tr in data.unassisted])
        handles = plot_paths(ax, paths, styles, data.task,
                             "(a) Patient alone (aims at B′)")
        ax.legend(handles=handles, fontsize=6, loc="upper left", bbox_to_anchor=(1.01, 1.0),
                  frameon=False)
        label_plane(ax, data.task)
    # Only trials made on the drawn task go over its walls (and have their collisions
    # marked); trials of unknown layout (CSV imports) were checked against it.
    demos = [tr for tr in data.demonstrations
             if data.task is None or data.demo_tasks.get(tr.name) in (None, data.task)]
    elsewhere = len(data.demonstrations) - len(demos)
    ax = fig.add_axes((0.05, rows[-1][0], left_w, rows[-1][1]))
    paths = [tr.position for tr in demos]
    letters = "abc" if data.unassisted else "-ab"  # no patient-alone panel: no gap in them
    handles = plot_paths(ax, paths, run_styles([tr.name for tr in demos]),
                         data.task, f"({letters[1]}) Demonstrations (therapist with patient)")
    ax.legend(handles=handles, fontsize=6, loc="upper left", bbox_to_anchor=(1.01, 1.0),
              frameon=False)
    label_plane(ax, data.task)
    ax = fig.add_axes((0.43, 0.20, 0.54, 0.68))
    handles = plot_demonstrations(ax, demos, data.model.gmm if data.model else None,
                                  title=f"({letters[2]}) GMM", task=data.task)
    _legend_below(fig, ax, handles, 0.07 + CAPTION_RISE, ncols=(3, 4, 5))
    label_plane(ax, data.task)
    if elsewhere and data.task is not None:
        note = (f"{elsewhere} of the {len(data.demonstrations)} demonstrations were made on "
                f"other layouts and are not drawn over this task's walls "
                f"({data.task.task_id}); the model learnt from all of them. Fig. 8 is drawn "
                "again on each layout assisted runs used.")
        for i, line in enumerate(textwrap.wrap(note, 60)):
            fig.text(0.05, 0.20 - 0.02 * i, line, fontsize=8)
    if data.model is not None:
        source = ("learnt from them" if data.model.attrs.get("band", "gmr") == "gmr" else
                  "taken from the aligned demonstrations themselves (not from these "
                  "components)")
        note = (f"({letters[2]}) Each ellipse spans 2 standard deviations (2σ) of one "
                "Gaussian, so that "
                f"neighbouring components stay apart; the 3σ band of the path {source} is in "
                "Fig. 8 (a).")
        for i, line in enumerate(textwrap.wrap(note, 120)):
            fig.text(0.43, 0.07 - 0.02 * i, line, fontsize=8)
    return fig


#: Figure fraction: the first baseline of Fig. 8's notes.
NOTES_TOP = 0.205


def schedule_page(data: ReportData) -> plt.Figure:
    model = data.model
    assert model is not None  # the page is drawn only for a session with a model
    schedule = model.schedule
    fig = plt.figure(figsize=PAGE)
    fig.suptitle("Fig. 8 - What was learnt: the mean path, its variability, the stiffness",
                 fontsize=13, weight="bold")
    ax = fig.add_axes((0.06, 0.34, 0.39, 0.54))
    handles = plot_gmr_band(ax, schedule, data.demonstrations, task=data.task)
    _legend_below(fig, ax, handles + task_legend_handles(data.task)[:1],
                  NOTES_TOP + CAPTION_RISE)
    label_plane(ax, data.task, (schedule, 3.0))
    times = gap_times(schedule, data.task) if data.task else {}
    fit = str(model.attrs.get("fit_id"))
    applied = [a for a in data.applied if a["fit_id"] == fit and a["layout"] == data.layout_name]
    drawn = False
    for col, (axis, title) in enumerate((("t", "(b) Tangential (along the path)"),
                                         ("n", "(c) Normal (across the path)"))):
        # (c)'s y labels and tick labels ("12.5") need the room between the two columns
        x = 0.53 + col * 0.265
        top = fig.add_axes((x, 0.63, 0.195, 0.25))
        bottom = fig.add_axes((x, 0.31, 0.195, 0.29), sharex=top)
        drawn = plot_sigma_and_stiffness(top, bottom, schedule, axis, title, applied) or drawn
        top.tick_params(labelbottom=False)
        mark_gap_times(top, times)
        mark_gap_times(bottom, times, label=False)
    notes = [
        "Top: σ, how much the demonstrations varied at each moment; bottom: the stiffness "
        "k = f_max / (3σ), capped at k_max, so the robot holds firmly where the therapist "
        "varied little. " + gap_times_phrase(times)
        + ("Black dashed: the stiffness the runs applied, where the safety layer changed it "
           "(a stiffness-rise limit starts each rise earlier, so k is already there when "
           "needed; the wall floor k >= f_max / clearance raises it where the path runs "
           "near a wall; it is never lower than the learnt k), drawn at the moment of the "
           "schedule each tick read (on the progress reference the phase the patient had "
           "reached, not the clock)." if drawn else
           "The runs applied the learnt stiffness (no safety-layer change to draw)."
           if applied else ""),
    ]
    spans = corners(schedule)
    if spans:
        where = ", ".join(f"t ≈ {(c.start_s + c.end_s) / 2:.1f} s ({c.turn_deg:.0f}°)"
                          for c in spans)
        text = (f"Grey: the mean path turns a corner ({where}). There the tangent and normal "
                "directions turn with the path, so spread that was across the path becomes "
                "along it and σ_t, σ_n change within a fraction of a second")
        if corner_peaks(schedule, spans):
            text += ("; short peaks of k_t there come from this turn of the frame"
                     + ("" if any(c.start_s <= t <= c.end_s for c in spans
                                  for t in times.values())
                        else ", not from a gap (no gap is passed during a corner)"))
        notes.append(text + ".")
    peak = slow_peak(schedule)
    if peak is not None:
        notes.append(
            f"At t ≈ {peak.t_s:.1f} s the mean path nearly stands still (speed "
            f"{peak.speed_m_per_s * MM:.0f} mm/s); the demonstrations are all at nearly the "
            f"same place then, so σ_t is small and k_t peaks ({peak.k_n_per_m:.0f} N/m).")
    y = NOTES_TOP
    for note in notes:
        for line in textwrap.wrap(note, 165):
            fig.text(0.05, y, line, fontsize=8)
            y -= 0.022
    return fig


def _median_by(runs: list[RunRecord], metric: dict[str, float | None]) -> int | None:
    return median_index([metric.get(r.name) for r in runs])


def assisted_page(data: ReportData, runs: list[RunRecord],
                  rms: dict[str, float | None]) -> plt.Figure:
    """Fig. 9: paths (many runs in one style, the median by RMS distance from the mean path
    marked), normal force and normal velocity. ``rms`` maps run name to its RMS distance
    from the mean path (m, ``rms_path_deviation_m``: the curve in space, whatever the pace).
    At most MAX_DRAWN_RUNS runs are drawn (runs_to_draw, spread by that distance); every
    run's collisions are marked."""
    assert data.model is not None  # the page is drawn only for a session with a model
    schedule = data.model.schedule
    fig = plt.figure(figsize=PAGE)
    fig.suptitle(f"Fig. 9 - Assisted runs ({len(runs)}): paths, normal force and normal "
                 "velocity", fontsize=13, weight="bold")
    collisions = ([r.arrays["collision_points"] for r in runs]
                  if all("collision_points" in r.arrays for r in runs) else None)
    total = len(runs)
    overall = _median_by(runs, rms)  # the median of all runs, drawn whatever is left out
    median_name = None if overall is None else runs[overall].name
    runs = [runs[i] for i in runs_to_draw([rms.get(r.name) for r in runs])]
    median = next((i for i, r in enumerate(runs) if r.name == median_name), None)
    labels = [f"{r.name} ({'success' if r.attrs.get('success') else 'failed'})" for r in runs]
    styles = run_styles(labels, median, total)
    ax = fig.add_axes((0.05, 0.24, 0.36, 0.64))
    handles = plot_paths(ax, [r.arrays["position"] for r in runs], styles, data.task,
                         "(a) Assisted paths", mean=schedule.mu, collisions=collisions)
    median_rms = None if median is None else rms.get(runs[median].name)
    said: list[str] = []  # the median's caption, in the left column under the legend
    if median_rms is not None and len(runs) >= 7:
        drawn = ("" if len(runs) == total else f" Drawn: {len(runs)} of {total} runs, "
                 "spread from the nearest to the farthest; collisions of all runs.")
        said = textwrap.wrap(f"Median run: the run with the median RMS distance from the "
                             f"mean path ({median_rms * MM:.1f} mm).{drawn}", 80)
    top = 0.042 + LEFT_LINE * max(len(said) - 1, 0)  # the caption's first baseline
    _legend_below(fig, ax, handles, top + CAPTION_RISE)
    label_plane(ax, data.task)
    for k, line in enumerate(said):
        fig.text(0.05, top - k * LEFT_LINE, line, fontsize=8)
    ax_f = fig.add_axes((0.50, 0.61, 0.46, 0.27))
    ax_v = fig.add_axes((0.50, 0.26, 0.46, 0.27), sharex=ax_f)
    measured = []  # (t, F_N, v_N) at full rate, for the caption's numbers
    for r, style in zip(runs, styles, strict=True):
        a = r.arrays
        if a["t"].shape[0] < 2:
            continue
        f_n, v_n = normal_components(a["t"], a["force"], a["position"], schedule)
        measured.append((a["t"], f_n, v_n))
        t, f_n, v_n = thin(a["t"], f_n, v_n)
        kwargs: dict[str, Any] = {"lw": max(0.6, style.lw * 0.7), "color": style.colour,
                                  "alpha": style.alpha, "zorder": style.zorder}
        ax_f.plot(t, f_n, **kwargs)
        ax_v.plot(t, v_n * MM, **kwargs)
    f_max = schedule.f_max
    for sign in (1, -1):
        ax_f.axhline(sign * f_max, color="0.3", ls=":", lw=1)
    ax_f.set_ylabel("F_N [N]")
    ax_f.set_title(f"(b) Patient's force across the path, F_N (dotted: ±f_max = {f_max:g} N)",
                   fontsize=10)
    ax_v.set_ylabel("v_N [mm/s]")
    ax_v.set_title("(c) Handle velocity across the path, v_N", fontsize=10)
    times = gap_times(schedule, data.task) if data.task else {}
    ax_v.set_xlabel("time [s]")  # shared with (b), whose labels would touch (c)'s title
    ax_f.tick_params(labelbottom=False)
    for ax in (ax_f, ax_v):
        ax.grid(True, alpha=0.3)
        mark_gap_times(ax, times)
    caption = [("Sign: F_N and v_N are positive to the left of the direction of travel "
                "(the path's normal is its tangent turned by +90°). Colours as in (a).")]
    caption += oscillation_notes(measured, schedule, runs[0].attrs)
    _right_caption(fig, caption, 0.165)
    return fig


#: Figure fraction between the baselines of the left column's 8 pt caption lines.
LEFT_LINE = 0.016


def _right_caption(fig: plt.Figure, caption: list[str], y: float) -> None:
    """The notes under (b)-(c), from baseline ``y`` down: at 7.5 pt, or at 6.5 pt on
    longer lines when that would run into the footer (FOOTER_TOP)."""
    def wrapped(chars: int) -> list[list[str]]:
        return [textwrap.wrap(text, chars) for text in caption]

    size, step, lines = 7.5, 0.017, wrapped(100)
    if y - step * (sum(map(len, lines)) - 1) - 0.004 * (len(lines) - 1) < FOOTER_TOP + 0.006:
        size, step, lines = 6.5, 0.0145, wrapped(116)
    for paragraph in lines:
        for line in paragraph:
            fig.text(0.50, y, line, fontsize=size)
            y -= step
        y -= 0.004


#: s: the moving average taken off v_N before its spectrum (its first zero is at 2 Hz):
#: a reach's own speed changes (gaps, corners) reach 1-2 Hz and would outweigh a tremor.
MOVEMENT_WINDOW_S = 0.5
#: Hz: oscillations below this are the movement, not a tremor or the controller ringing.
MIN_OSCILLATION_HZ = 2.0
#: s: v_N is cut into segments this long (half overlapping) and the median of their spectra
#: is taken, so that an oscillation lasting the whole run outweighs a short transient (a
#: gap's sudden turn has power at every frequency, but in one or two segments only).
SEGMENT_S = 2.0


def dominant_oscillation_hz(v: np.ndarray, dt: float) -> float | None:
    """The frequency (Hz) of the oscillation that lasts through ``v`` (n,) sampled every
    ``dt`` s: the movement taken off (a MOVEMENT_WINDOW_S moving average), the median over
    half-overlapping SEGMENT_S segments of their Hann-windowed spectra (zero-padded 8x, so
    the peak is placed finer than 1/SEGMENT_S), its peak at or above MIN_OSCILLATION_HZ.
    None when the record is shorter than three segments."""
    width = max(1, round(MOVEMENT_WINDOW_S / dt))
    seg = round(SEGMENT_S / dt)
    if v.shape[0] < 2 * width + 2 * seg or seg < 8:
        return None
    slow = np.convolve(v, np.ones(width) / width, mode="same")
    fast = (v - slow)[width:-width]  # the ends' average is one-sided
    starts = range(0, fast.shape[0] - seg + 1, seg // 2)
    window = np.hanning(seg)
    n_fft = 8 * seg
    spectra = [np.abs(np.fft.rfft((fast[i:i + seg] - np.mean(fast[i:i + seg])) * window,
                                  n_fft)) ** 2 for i in starts]
    power = np.median(np.array(spectra), axis=0)
    freq = np.fft.rfftfreq(n_fft, dt)
    band = freq >= MIN_OSCILLATION_HZ
    return float(freq[band][np.argmax(power[band])]) if band.any() else None


def oscillation_notes(measured: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
                      schedule: Any, attrs: dict[str, Any]) -> list[str]:
    """Why F_N sits at ±f_max and v_N oscillates, from the data drawn: the share of the
    time the patient's force is at its limit, the dominant frequency of v_N against the
    simulated patient's tremor band, and the controller's smallest damping ratio
    zeta = tau sqrt(k / m) / 2 (c = tau k, eq. 11; >= 1: it cannot ring)."""
    if not measured:
        return []
    notes = []
    f_max = schedule.f_max
    at_limit = float(np.mean(np.concatenate([np.abs(f) >= 0.95 * f_max
                                             for _, f, _ in measured])))
    if at_limit > 0.05:
        notes.append(f"F_N is at ±f_max {at_limit:.0%} of the time: the patient pushes as "
                     "hard as they can (their force is limited to f_max) and the robot holds "
                     "the handle near the mean path meanwhile, see (a).")
    t, _, v = max(measured, key=lambda m: m[0].shape[0])
    dt = float(np.median(np.diff(t)))
    if t.shape[0] > 256 and dt > 0:
        peak_hz = dominant_oscillation_hz(v, dt)
        if peak_hz is not None:
            peak = peak_hz
            robot = attrs.get("robot") or {}
            mass = float(robot.get("mass", 0.0) or 0.0)
            k_min = float(min(np.min(schedule.k_t), np.min(schedule.k_n)))
            text = f"v_N oscillates at about {peak:.1f} Hz"
            tremor = (attrs.get("person") or {}).get("tremor_hz")
            if tremor and len(tremor) == 2:  # judged as shown: 3.96 Hz reads "4.0", within
                inside = tremor[0] <= round(peak, 1) <= tremor[1]
                text += (f", {'within' if inside else 'outside'} the simulated patient's "
                         f"tremor band ({tremor[0]:g}-{tremor[1]:g} Hz)"
                         + (": the handle follows the patient's tremor" if inside else ""))
            if mass > 0 and k_min > 0:
                zeta = schedule.tau * math.sqrt(k_min / mass) / 2
                text += (f". The robot's impedance has a damping ratio of at least "
                         f"{zeta:.2f} (c = tau k, robot mass {mass:g} kg), "
                         + ("so the controller itself does not ring." if zeta >= 1 else
                            "below 1 where k is lowest: there the impedance alone is "
                            "underdamped and can overshoot."))
            notes.append(text if text.endswith(".") else text + ".")
    return notes


def worst_case_page(data: ReportData, runs: list[RunRecord], doc_entries: dict[str, dict],
                    tolerance_m: float | None) -> plt.Figure:
    """Fig. 10: paths under a constant force of f_max, collisions marked, each run's final
    distance to B and its share within the 3σ band as measured (no claim beyond them)."""
    fig = plt.figure(figsize=PAGE)
    f_max = data.model.schedule.f_max if data.model else float("nan")
    fig.suptitle(f"Fig. 10 - Worst case: a constant force of f_max = {f_max:g} N in four "
                 "directions", fontsize=13, weight="bold")
    ax = fig.add_axes((0.05, 0.20, 0.50, 0.68))
    colours = [WORST_COLOURS[i % len(WORST_COLOURS)] for i in range(len(runs))]
    styles = []
    for r, colour in zip(runs, colours, strict=True):
        f_t, f_n = r.attrs.get("worst_case_force_tn", (np.nan, np.nan))
        styles.append(PathStyle(f"{r.name}: F_T {f_t:+.2f} N, F_N {f_n:+.2f} N", colour,
                                lw=1.3))
    handles = plot_paths(ax, [r.arrays["position"] for r in runs], styles, data.task,
                         "Paths under a constant tangent-normal force (dots: where each "
                         "ended)", mean=data.model.schedule.mu if data.model else None,
                         end_markers=True,
                         collisions=[r.arrays["collision_points"] for r in runs]
                         if all("collision_points" in r.arrays for r in runs) else None)
    _legend_below(fig, ax, handles, FOOTER_TOP)
    label_plane(ax, data.task)
    notes = ("Each run replaces the patient by a constant force of magnitude f_max, the same "
             "in the tangent-normal frame all along (paper, Fig. 10). The stiffness "
             "k = f_max / (3σ) is chosen so that such a push holds the handle near the edge "
             "of the demonstrated 3σ band wherever k is below k_max; below is what happened. "
             "What matters is no wall collision: a push that never stops is not expected to "
             "let the handle settle at B.")
    y = 0.86
    for line in textwrap.wrap(notes, 58):
        fig.text(0.60, y, line, fontsize=9)
        y -= 0.03
    y -= 0.02
    goal = f"the {tolerance_m * MM:g} mm goal tolerance" if tolerance_m else "the goal"
    for r, colour in zip(runs, colours, strict=True):
        e = doc_entries.get(r.name, {})
        dist = r.attrs.get("final_distance_m")
        reached = bool(r.attrs.get("goal_reached"))
        n = int(r.attrs.get("collisions", 0))
        share = (e.get("metrics") or {}).get("share_within_3sigma_of_path")
        lines = [f"{r.name}: " + ("no wall collision" if n == 0 else
                                  f"{n} wall collision{'s' if n != 1 else ''}"),
                 ("   final distance to B: -" if dist is None or not np.isfinite(dist) else
                  f"   ended {dist * MM:.1f} mm from B: " + (f"within {goal}" if reached else
                  f"held off B by the push, as expected (outside {goal})"))]
        if share is not None:
            lines.append(f"   {share * 100:.0f}% of samples within the 3σ band")
        stop = r.attrs.get("stop_reason", "none")
        if stop != "none":
            lines.append(f"   protective stop: {stop.replace('_', ' ')}")
        for line in lines:
            fig.text(0.60, y, line, fontsize=9, color=colour if line == lines[0] else "0.1",
                     weight="bold" if line == lines[0] else "normal")
            y -= 0.028
        y -= 0.012
    return fig
