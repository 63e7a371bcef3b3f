"""The session file's layout (format ``rlfd-session``): one table of its groups, datasets
and attributes, with dtype, shape, units, whether each is required, and the rule a reader
applies to it.

Everything that needs the layout takes it from here: the writers (the units of what they
store), the readers (:func:`check_group_attrs`, the shapes of :class:`Data`), ``verify``
(which datasets the content checks read: :func:`content_pattern`) and the tables of
docs/session-format.md (:mod:`rlfd_cli.files.spec_doc` generates them; a test keeps the
committed document equal to them). A rule that needs more than one value (a schedule against
its profile, a check against its datasets) is written in the reader named in ``doc``.
Attributes stored as JSON text are named ``<name>_json`` on disk (``json=True``); readers
decode them and drop the suffix. Unknown attributes are allowed (newer writers may add
some); listed ones must be valid, and required ones present.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace

from rlfd_cli.files.attr_schema import (
    COUNT,
    DISTANCE,
    INDEX,
    POSITIVE,
    SEED,
    STOP_REASONS,
    Check,
    anything_json,
    boolean,
    check_attrs,
    dict_of,
    event,
    integer,
    link_record,
    list_of,
    one_of,
    real,
    text,
)

FORMAT = "rlfd-session"
#: The newest version this rlfd reads and writes. 3: some trial was made on a layout other
#: than /task's (a session becomes version 3 when such a trial is recorded); 2: trials named
#: per kind (demo_001, alone_001); 1: trial_001 in both groups (still read, and appended to
#: in its own naming: rlfd_cli.files.naming.trial_stem).
FORMAT_VERSION = 3
#: The version of a new session: 2 until it holds trials on several layouts, so that an rlfd
#: reading up to version 2 still reads every single-layout session.
CREATED_VERSION = 2
MULTI_LAYOUT_VERSION = 3

DEMONSTRATIONS = "demonstrations"
UNASSISTED = "unassisted"
ASSISTANCE = "assistance"
CHECKS = "checks"
LAYOUTS = "layouts"
TRIAL_GROUPS = (DEMONSTRATIONS, UNASSISTED)
#: Trial names per kind from format version 2 on (demo_001, alone_001; runs are run_001).
TRIAL_STEMS = {DEMONSTRATIONS: "demo", UNASSISTED: "alone"}
#: Version 1 named both kinds trial_001, ...: still read, and used when appending to one.
LEGACY_TRIAL_STEM = "trial"
#: Per-trial task snapshot (dataset in the trial's group).
TRIAL_TASK = "task_yaml"
WARPS = "warps"
TPGMM = "tpgmm"
ADAPTATION = "adaptation"
SIMULATED_PATIENT = "simulated_patient"
#: What the root may hold (each group or dataset documented below).
TOP_LEVEL = ("profile", "task", DEMONSTRATIONS, UNASSISTED, "model", "model_history",
             ASSISTANCE, CHECKS, LAYOUTS, SIMULATED_PATIENT, "audit")
#: A layout's schedule_source: its own reproduced schedule, or the (plain) model's.
REPRODUCED = "reproduced"
MODEL_SCHEDULE = "model"


@dataclass(frozen=True)
class Attr:
    """One attribute: its rule (None: described, not checked by the attribute schema),
    type and units as documented, whether required, stored as JSON."""

    name: str
    check: Check | None
    kind: str
    units: str = ""
    doc: str = ""
    required: bool = False
    json: bool = False

    @property
    def stored(self) -> str:
        return f"{self.name}_json" if self.json else self.name


@dataclass(frozen=True)
class Data:
    """One dataset: shape (as documented), units, the trailing shape and rank readers check,
    whether optional, text, and read (so checksummed) by the content checks of verify."""

    name: str
    shape: str
    units: str
    doc: str = ""
    tail: tuple[int, ...] = ()
    ndim: int | None = None
    optional: bool = False
    text: bool = False
    read: bool = True

    @property
    def rank(self) -> int:
        """The number of dimensions ``shape`` documents ("() text": 0, "(N, 2)": 2)."""
        inside = self.shape[self.shape.index("(") + 1:self.shape.index(")")]
        return len([part for part in inside.split(",") if part.strip()])


@dataclass(frozen=True)
class Group:
    """A kind of group: where it lives (``names``: regexes of its paths without the leading
    /, for the content checks), its attributes and datasets."""

    key: str
    where: str
    names: tuple[str, ...]
    doc: str
    attrs: tuple[Attr, ...] = ()
    data: tuple[Data, ...] = ()

    def checks(self) -> dict[str, Check]:
        """Attribute name (as read) -> rule, for :func:`check_attrs`."""
        return {a.name: a.check for a in self.attrs if a.check is not None}

    def required(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.attrs if a.required)

    def units(self, *, optional: bool = True) -> dict[str, str]:
        """Dataset name -> units, in stored order (numeric datasets; ``optional``: those
        stored only when present too)."""
        return {d.name: d.units for d in self.data
                if not d.text and (optional or not d.optional)}

    def dataset(self, name: str) -> Data:
        for d in self.data:
            if d.name == name:
                return d
        raise KeyError(f"{self.key} has no dataset {name!r}")

    def unit(self, name: str) -> str:
        return self.dataset(name).units

    def attr_units(self) -> dict[str, str]:
        """Attribute name -> units, for the attributes that have units (``units_json``)."""
        return {a.name: a.units for a in self.attrs if a.units and a.units != "1"}


def _t(name: str, doc: str = "", **kw: object) -> Attr:
    return Attr(name, text, "str", doc=doc, **kw)  # type: ignore[arg-type]


def _free(name: str, kind: str, doc: str = "", **kw: object) -> Attr:
    return Attr(name, None, kind, doc=doc, **kw)  # type: ignore[arg-type]


_MODEL = r"(model|model_history/fit_\d+)"
_NO_CHECK = "checked on opening (rlfd_cli.files.opening.check_format)"

ROOT = Group("root", "/", ("",), "the session", (
    _free("format", "str", f'always "{FORMAT}"; other values are refused; ' + _NO_CHECK,
          required=True),
    _free("format_version", "int", f"2 for new sessions, {MULTI_LAYOUT_VERSION} once a trial "
          "or run is on a layout other than /task's; 1 is still read; a newer version is "
          'refused with "upgrade rlfd"; ' + _NO_CHECK, required=True),
    _t("session_id", "random UUID (hex), assigned at creation"),
    _t("patient_id", "the profile's pseudonymous patient code"),
    _t("created_utc", "ISO 8601, e.g. 2026-12-13T01:54:51.104Z"),
    _t("rlfd_version", "version that created the file; the audit log records every writer"),
    Attr("audit_entries", COUNT, "int", doc="number of entries in /audit"),
    _t("audit_head_sha256", "sha256 of the last audit entry"),
    _free("continued_from_session_id", "str", "rlfd record --continue-from: the session "
          "continued"),
    _free("continued_from_file", "str", "and its file name"),
))

_PROFILE_LIMITS = (
    Attr("f_max", POSITIVE, "float", "N", "maximum patient force"),
    Attr("k_max", POSITIVE, "float", "N/m", "stiffness cap"),
    Attr("tau", POSITIVE, "float", "s", "damping time constant, c = tau k"),
)
PROFILE = Group("profile", "/profile, /<model>/profile", ("profile", _MODEL + "/profile"),
                "a profile snapshot: the YAML and what it says", (
    _t("patient_id"), *_PROFILE_LIMITS, _t("notes"), _t("source", "the file it came from"),
    Attr("units", anything_json, "json", doc="units of the limits", json=True),
), (Data("yaml", "() text", "", "the profile file as it was read", text=True),))

TASK = Group("task", "/task", ("task",), "the session's (first) task", (
    _free("task_id", "str"), _free("source", "str", "the file it came from"),
), (Data("yaml", "() text", "", "the task file as it was read", text=True),))

OUTCOME = (
    Attr("success", boolean, "bool", doc="goal reached, no gap collision, gaps in order"),
    Attr("collisions", COUNT, "int"),
    Attr("collisions_by_gap", dict_of(COUNT), "json", json=True),
    Attr("passed", dict_of(boolean), "json", json=True),
    Attr("passed_in_order", boolean, "bool"),
    Attr("goal_reached", boolean, "bool"),
    Attr("final_distance_m", DISTANCE, "float", "m", "distance of the final position to B"),
    Attr("left_workspace", boolean, "bool"),
)
_STOP = Attr("stop_reason", one_of(*STOP_REASONS), "str", doc="why the run or trial stopped")
_LINK = (Attr("backend", text, "str", doc="the robot back end (udp://HOST:PORT)"),
         Attr("link", link_record, "json", doc="the link's timing (docs/robot-link.md)",
              json=True))
_SEEDED = (Attr("seed", SEED, "int", doc="[0, 2^63 - 1]"),
           Attr("run_index", INDEX, "int", doc="draws from default_rng([seed, run_index])"))

TRIAL = Group("trial", "/demonstrations/demo_<n>, /unassisted/alone_<n>",
              (r"demonstrations/(trial|demo)_\d+", r"unassisted/(trial|alone)_\d+"),
              "a demonstration or a trial of the patient alone", (
    _STOP, *_LINK, _t("source", "csv:<file>, simulator:..., robot:..."), _t("recorded_utc"),
    Attr("n_samples", integer(2, 10**8), "int", doc="the length of t"),
    Attr("sample_rate_hz", real(1e-6, 1e7), "float", "Hz", "1 / median step of t"),
    *_SEEDED, _t("task_id", "of the layout, equal to its task_yaml's"), _t("task_source"),
    Attr("person", anything_json, "json", json=True),
    Attr("robot", anything_json, "json", json=True),
    _t("source_sha256", "CSV imports: the digest of the file's bytes"), _t("kind"),
    Attr("units", anything_json, "json", json=True),
    _free("csv_reading", "json", "CSV imports: how the file was read", json=True),
    _free("import_warnings", "json", "CSV imports: the checks' warnings", json=True),
    *OUTCOME,
), (
    Data("t", "(N,)", "s", "time since the recording's start (learning uses t - t[0])",
         ndim=1),
    Data("position", "(N, 2)", "m", "columns x1, x2", tail=(2,), ndim=2),
    Data("force", "(N, 2)", "N", "world frame, the person's force on the handle (when known)",
         tail=(2,), ndim=2, optional=True),
    Data(TRIAL_TASK, "() text", "", "simulated trials: the task of the layout it was made on",
         optional=True, text=True),
))

MODEL = Group("model", "/model, /model_history/fit_<n>", (_MODEL,), "a fitted model", (
    Attr("fit_id", text, "str", doc="fit_001, ...", required=True), _t("created_utc"),
    _free("continued_from_session_id", "str"),
))

_K = integer(1, 10**4)
GMM = Group("gmm", "/<model>/gmm", (_MODEL + "/gmm",), "the GMM over (t, x1, x2)", (
    Attr("K", _K, "int", doc="the number of components", required=True),
    Attr("bic_k", list_of(_K), "list", doc="the K-selection table's K", required=True),
    Attr("bic", list_of(real(-math.inf, math.inf)), "list", doc="BIC per K", required=True),
    Attr("k_rule", text, "str", doc="the rule in words", required=True),
    _t("columns", '"t,x1,x2"'), Attr("trials", list_of(text), "json", json=True),
    Attr("seed", SEED, "int"), Attr("fit_rate_hz", POSITIVE, "float", "Hz"),
    _t("time_alignment", "dtw, raw or normalised"),
    Attr("band", one_of("gmr", "aligned"), "str",
         doc="where the mean path and band came from: GMR's or the aligned "
         "demonstrations' (absent: gmr)"),
    Attr("band_kernel_width_s", real(0.0, 1e3), "float", "s",
         doc="with band aligned: the smoothing width chosen"),
    Attr("band_heldout_coverage", list_of(real(0.0, 1.0)), "json", json=True,
         doc="with band aligned: per demonstration (in trials' order), the share of its "
         "instants inside the 3-sigma band built without it"),
    Attr("k", integer(-1, 10**4), "int", doc="-1 when chosen by the rule"),
    Attr("k_range", list_of(_K, 2), "json", json=True),
    Attr("k_gain_fraction", real(0.0, 1.0), "float"),
    Attr("t_end", real(0.0, 1e7), "float", "s"), Attr("n_samples", COUNT, "int"),
    Attr("n_fit_samples", COUNT, "int"), Attr("t_canonical", real(0.0, 1e7), "float", "s"),
), (
    Data("weights", "(K,)", "1", ndim=1),
    Data("means", "(K, 3)", "s, m, m", "columns t, x1, x2", tail=(3,), ndim=2),
    Data("covariances", "(K, 3, 3)", "s^2, s*m, m^2", tail=(3, 3), ndim=3),
))

SCHEDULE = Group("schedule", "/<model>/schedule, /layouts/layout_<n>/schedule",
                 (_MODEL + "/schedule", r"layouts/layout_\d+/schedule"),
                 "the TNVIC schedule, 1 kHz from 0 (rules: files.schedule_store)", (
    Attr("dt", POSITIVE, "float", "s", "the control period, 0.001", required=True),
    *(Attr(a.name, a.check, a.kind, a.units, "equal to the model's profile's", True)
      for a in _PROFILE_LIMITS),
), (
    Data("t", "(n,)", "s", "the control grid", ndim=1),
    Data("mu", "(n, 2)", "m", "the mean path: GMR's, eq. 3 (band aligned: the aligned "
         "demonstrations' mean)", tail=(2,)),
    Data("sigma", "(n, 2, 2)", "m^2", "GMR covariance, eq. 3, including the spread of "
         "component means (band aligned: the demonstrations' own, smoothed)", tail=(2, 2)),
    Data("theta", "(n,)", "rad", "direction of the mean path, eq. 6 (atan2, continuous), "
         "turning at most 3 degrees a tick"),
    Data("sigma_t", "(n,)", "m", "eqs 9-10, the spread the stored k is eq. 8 of (at most "
         "eqs 9-10 where the 1 %-of-k_max-a-tick bound raised k)"),
    Data("sigma_n", "(n,)", "m", "the same, normal axis"),
    Data("k_t", "(n,)", "N/m", "eq. 8: min(f_max / 3 sigma, k_max)"),
    Data("k_n", "(n,)", "N/m", "eq. 8"),
    Data("c_t", "(n,)", "N*s/m", "eq. 11: tau k"), Data("c_n", "(n,)", "N*s/m", "eq. 11"),
))

WARPS_GROUP = Group("warps", "/<model>/warps", (_MODEL + "/" + WARPS,),
                    "time_alignment dtw: each fitted trial's time warp", (
    _free("t_canonical", "float", "the canonical duration", units="s"),
), (Data("<trial>", "(k, 2)", "s, s", "knots (t, tau), strictly increasing", tail=(2,),
         read=False),))

FRAME_UNITS = "s, frame units (m; a gap frame's y2 in opening widths)"
TPGMM_GROUP = Group("tpgmm", "/<model>/tpgmm", (_MODEL + "/" + TPGMM,),
                    "a task-parameterised model (rules: files.tpgmm_store)", (
    Attr("K", _K, "int", required=True), Attr("P", integer(3, 100), "int", required=True),
    _t("columns", '"t,y1,y2"'),
    Attr("frame_names", list_of(text), "json", json=True, required=True),
    Attr("frames", anything_json, "json", doc="how the frames are built", json=True),
    Attr("frames_version", integer(0, 10**6), "int", required=True),
    _t("fusion"), Attr("t_end", real(1e-3, 1e7), "float", "s", required=True),
    Attr("ends", one_of("blend", "pad", "none"), "str", doc="the --ends method",
         required=True),
    Attr("blend_s", real(1e-6, 1e3), "float", "s", required=True),
    Attr("frame_ends", anything_json, "json", json=True, required=True),
    Attr("demonstration_layouts", dict_of(text), "json", json=True),
    Attr("units", anything_json, "json", json=True),
), (
    Data("weights", "(K,)", "1", ndim=1),
    Data("means", "(K, P, 3)", FRAME_UNITS, "columns t, y1, y2", ndim=3),
    Data("covariances", "(K, P, 3, 3)", f"squares and products of: {FRAME_UNITS}", ndim=4),
))

ADAPTATION_GROUP = Group("adaptation", "/<model>/adaptation", (_MODEL + "/" + ADAPTATION,),
                         "rlfd adapt: what changed and why", (
    _free("base_fit_id", "str"), _free("adapted_from_fit_id", "str"),
    _free("session_id", "str"), _free("k_floor_n_per_m", "float", units="N/m"),
    _free("success_rate", "float"), _free("target_success", "float"),
    _free("n_runs", "int"), _free("runs", "json", json=True),
    _free("law", "json", json=True), _free("reason", "str"),
    _free("units", "json", json=True),
), (
    Data("window_centre_s", "(m,)", "s", "centres of the stretches", ndim=1, read=False),
    *(Data(n, "(m,)", "1", d, ndim=1, read=False) for n, d in (
        ("z_t", "error per stretch, 95% quantile of |e| / 3 sigma (-1: no run reached it)"),
        ("z_n", ""), ("previous_scale_t", "scales the runs were made with"),
        ("previous_scale_n", ""), ("scale_t", "new scales, in [0, 1]"), ("scale_n", ""))),
    Data("k_t_learnt", "(n,)", "N/m", "the fitted stiffness, the upper bound", ndim=1,
         read=False),
    Data("k_n_learnt", "(n,)", "N/m", "", ndim=1, read=False),
))

RUN = Group("run", "/assistance/run_<n>", (r"assistance/run_\d+",),
            "a closed-loop TNVIC run", (
    Attr("mode", one_of("patient", "worst_case", "check_replay", "replay"), "str",
         required=True), replace(_STOP, required=True), *_LINK,
    Attr("stop_time_s", real(-1.0, 1e7), "float", "s", "-1 when there was none"),
    Attr("safety_events", list_of(event), "json", json=True),
    Attr("worst_case_force_tn", list_of(real(-1e4, 1e4), 2), "list", "N"),
    _SEEDED[0], replace(_SEEDED[1], required=True),
    Attr("fit_id", text, "str", doc="the model used", required=True),
    _t("task_id"), _t("task_source"), *_PROFILE_LIMITS,
    Attr("hold_time_s", real(0.0, 1e6), "float", "s"),
    Attr("limits", anything_json, "json", json=True),
    Attr("robot", anything_json, "json", json=True),
    Attr("person", anything_json, "json", json=True),
    Attr("side_by_side", boolean, "bool"), _t("recorded_utc"),
    _t("layout", "a run on another layout: its /layouts group"),
    Attr("reference", anything_json, "json", doc="clock, or progress and its phase law",
         json=True),
    Attr("patient_pace", real(1e-3, 1e3), "float", "1", "x the demonstrated pace"),
    Attr("wall_floor_factor", real(1.0, 10.0), "float", "1",
         "the table's wall floor k >= factor f_max / clearance; absent: a run made before "
         "rlfd applied it (no floor)"),
    _free("min_clearance_m", "json", "per gap", units="m", json=True),
    _free("energy", "json", "the energy audit", units="J", json=True),
    _free("tank", "json", json=True),
    _free("gate", "str", "checked, or unchecked"), _free("gate_check", "str"),
    _free("gate_reason", "str"),
    replace(OUTCOME[0], required=True), *OUTCOME[1:],
), (
    Data("t", "(n,)", "s", "tick times (1 kHz) up to the end of the run or its stop"),
    Data("position", "(n, 2)", "m", "handle position read at each tick", tail=(2,)),
    Data("command", "(n, 2)", "m", "desired position sent to the robot (eq. 12)", tail=(2,)),
    Data("target", "(n, 2)", "m", "the target the controller read: mu(t), or mu(s) at the "
         "phase on --reference progress", tail=(2,)),
    Data("force", "(n, 2)", "N", "measured force, world frame", tail=(2,)),
    Data("deviation", "(n, 2)", "m", "impedance deviation (xi_T, xi_N)", tail=(2,)),
    Data("k_t", "(n,)", "N/m", "stiffness applied (after the safety layer; with the energy "
         "tank, what the tank allowed)"), Data("k_n", "(n,)", "N/m", "the same, normal axis"),
    Data("tank_energy", "(n,)", "J", "only with the energy tank (--tank): its level per tick",
         optional=True),
    Data("phase", "(n,)", "s", "only on --reference progress: the phase s each tick read the "
         "schedule at", optional=True),
))

LAYOUT = Group("layout", "/layouts/layout_<n>", (r"layouts/layout_\d+",),
               "another layout runs were made on (rules: files.layout_store)", (
    Attr("fit_id", text, "str", doc="the model", required=True), _t("task_id"),
    _t("task_source"), Attr("schedule_source", one_of(REPRODUCED, MODEL_SCHEDULE), "str",
                            required=True), _t("created_utc"),
), (Data("task", "() text", "", "the task YAML as it was read", text=True),))

def _c(name: str, shape: str, units: str, doc: str = "") -> Data:
    return Data(name, shape, units, doc, read=False)


CHECK = Group("check", "/checks/check_<n>", (r"checks/check_\d+",),
              "a Monte Carlo safety check: N runs, G gaps (in task order), W worst runs "
              "(rules: files.validity.check_problems)", (
    _free("fit_id", "str", "the model checked"),
    _free("schedule_sha256", "str", "and its schedule (a check counts for that model only)"),
    _free("seed", "int"), _free("runs", "int", "N"), _free("passed", "bool"),
    _free("tuned", "bool"), _free("tuning", "json", json=True), _free("tank", "json", json=True),
    _free("reference", "json", "as a run's; absent: the clock", json=True),
    _free("limits", "json", "the settings the gate compares a run with", json=True),
    _free("handle_radius_m", "float", units="m"), _free("task_source", "str"),
    _free("task_yaml", "str", "the task checked, with its handle"),
    _free("gap_names", "json", json=True), _free("push_kinds", "json", json=True),
    _free("push_frames", "json", json=True),
    _free("envelope_extent_m", "json", "[x1_lo, x1_hi, x2_lo, x2_hi]", units="m", json=True),
    _free("summary", "json", "the rlfd check --json document", json=True),
    _free("recorded_utc", "str"),
), (
    _c("run_index", "(N,)", "1", "run k draws from default_rng([seed, k])"),
    _c("clearance", "(N, G)", "m", "smallest clearance to each wall (negative: collision)"),
    _c("passage_step", "(N, G)", "1",
       "first passage through each opening (tick + fraction; inf: never)"),
    _c("final_distance", "(N,)", "m", "distance of the final position to B"),
    _c("collided", "(N,)", "1", "booleans per run"), _c("success", "(N,)", "1"),
    _c("deviation_sigma", "(N,)", "1",
       "largest deviation of the measured position from mu in sigma units (both TN axes)"),
    _c("deviation_sigma_below_k_max", "(N,)", "1", "the same where k < k_max"),
    _c("mean_k", "(N,)", "N/m", "mean applied stiffness"),
    _c("rms_deviation", "(N,)", "m", "RMS deviation from mu(t)"),
    _c("rms_path_deviation", "(N,)", "m", "RMS distance to the mean path in space"),
    _c("push_kind", "(N,)", "1", "index into the attribute push_kinds"),
    _c("push_frame", "(N,)", "1", "index into the attribute push_frames"),
    _c("push_magnitude", "(N,)", "N"), _c("push_direction", "(N,)", "rad"),
    _c("push_freq", "(N,)", "Hz"), _c("push_onset", "(N,)", "s"),
    _c("envelope_counts", "(nx1, nx2)", "1", "path samples (every 10 ms) per 1 mm cell"),
    _c("worst_paths", "(W, m, 2)", "m", "the worst runs' paths, every 10 ms"),
    *(_c(f"energy_{k}", "(N,)", "J", "the energy audit per run" if k == "injected" else "")
      for k in ("injected", "released", "dissipated", "rotation", "net_generated",
                "max_net_generated")),
))

SIMULATED = Group("simulated_patient", "/simulated_patient",
                  (SIMULATED_PATIENT,), "rlfd practise: the learning patient's states", (),
                  (Data("state_<n>", "() text", "", "JSON: before, after, parameters, ...",
                        text=True, read=False),))

AUDIT_ENTRY = Group("audit_entry", "/audit (each entry)", (), "one JSON object per commit", (
    Attr("seq", COUNT, "int", required=True), _t("utc", required=True),
    _t("action", "record, fit, assist, adapt, ...", required=True),
    _t("summary", required=True), Attr("argv", list_of(text), "list", required=True),
    _t("rlfd_version", required=True), _t("user", "the OS user", required=True),
    _t("host", required=True), Attr("pid", integer(0, 2**63 - 1), "int", required=True),
    Attr("details", anything_json, "dict", required=True),
    _t("prev_sha256", "sha256 of the previous entry's text", required=True),
))

GROUPS = (ROOT, PROFILE, TASK, TRIAL, MODEL, GMM, SCHEDULE, WARPS_GROUP, TPGMM_GROUP,
          ADAPTATION_GROUP, RUN, LAYOUT, CHECK, SIMULATED, AUDIT_ENTRY)

SCHEDULE_UNITS = SCHEDULE.units()
RUN_UNITS = RUN.units(optional=False)
OPTIONAL_RUN_UNITS = {d.name: d.units for d in RUN.data if d.optional}


def check_group_attrs(group: Group, attrs: dict, where: str, path: str) -> None:
    """The attributes ``attrs`` (as read) of a ``group`` at ``where`` obey its rules."""
    check_attrs(attrs, group.checks(), where, path, group.required())


def content_pattern() -> re.Pattern[str]:
    """The datasets (paths without the leading /) the content checks read with the reader's
    checks (so verify leaves their seal and checksum to those)."""
    parts = []
    for g in GROUPS:
        names = [re.escape(d.name) for d in g.data if d.read]
        if names and g.names != ("",):
            parts.append(f"({'|'.join(g.names)})/({'|'.join(names)})")
    return re.compile("|".join(parts))


CONTENT_READ = content_pattern()
