"""Adversarial corpus, class "values": values behind valid seals (resealed as a third-party writer
would): attributes of the wrong type, NaN, schedules and profiles that would loosen the limits.

Run and judged by tests/adversarial_helpers.py (its docstring says what every case must show);
the corpus-wide counts are in tests/test_adversarial_corpus.py.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import h5py
import numpy as np
import pytest

from adversarial_helpers import (
    BILLION_LAUGHS,
    EVERY,
    HANG,
    Case,
    Outcome,
    check_case,
    check_durations,
    command_matrix,
    copy_base,
    corpus_case,
    corpus_outcomes,
    corpus_params,
    del_attr,
    profile_with,
    put_array,
    reseal,
    rewrite,
    rewrite_profile_yaml,
    scale_dataset,
    schedule_grid,
    session_case,
    set_attr,
    tamper,
)
from rlfd_cli.files.verification import verify_session

pytestmark = pytest.mark.slow


def huge_positions(h5: h5py.File) -> None:
    for name in h5["demonstrations"]:
        put_array(h5, f"demonstrations/{name}/position",
                  h5[f"demonstrations/{name}/position"][()] * 1e300)


def no_source_paths(folder: Path, out: Outcome) -> None:
    """Warnings and errors on stderr: one clean line each, no source file paths."""
    lines = out.result.stderr.strip().splitlines()
    assert lines and all(ln.startswith(("warning: ", "error: ")) for ln in lines), lines
    assert not re.search(r"\.py:\d+", out.result.stderr), out.result.stderr


CASES: list[Case] = [
    # == sessions: other shapes or dtypes behind a valid checksum ================================
    session_case(
        "session-t-nan",
        "fit",
        ["/demonstrations/demo_001/t"],
        prepare=rewrite(
            "demonstrations/demo_001/t", lambda a: np.where(np.arange(a.size) == 5, np.nan, a)
        ),
    ),
    session_case(
        "session-schedule-k-t-nan",
        "assist",
        ["/model/schedule/k_t"],
        prepare=rewrite("model/schedule/k_t", lambda a: a * np.nan),
    ),
    session_case(
        "session-profile-text-invalid",
        "inspect",
        ["/profile/yaml", "f_max"],
        prepare=rewrite("profile/yaml", lambda a: profile_with(f_max="500.0")),
    ),
    session_case(
        "session-profile-text-billion-laughs",
        "inspect",
        ["/profile/yaml"],
        prepare=rewrite("profile/yaml", lambda a: BILLION_LAUGHS),
        timeout=HANG,
        heavy=True,
    ),
    session_case(
        "session-task-text-invalid",
        "assist",
        ["task"],
        (2, 4),
        prepare=rewrite("task/yaml", lambda a: "task_id: x\n"),
    ),
    # == sessions: attributes ====================================================================
    session_case(
        "session-schedule-f-max-missing",
        "inspect",
        ["/model/schedule", "f_max"],
        prepare=del_attr("model/schedule", "f_max"),
    ),
    session_case(
        "session-schedule-f-max-text",
        "assist",
        ["/model/schedule", "f_max"],
        prepare=set_attr("model/schedule", "f_max", "ten"),
    ),
    session_case(
        "session-gmm-bic-missing",
        "inspect",
        ["/model/gmm", "bic_k"],
        prepare=del_attr("model/gmm", "bic_k"),
    ),
    session_case(
        "session-model-fit-id-missing",
        "report",
        ["/model", "fit_id"],
        prepare=del_attr("model", "fit_id"),
    ),
    session_case(
        "session-run-events-not-json",
        "inspect",
        ["/assistance/run_001", "safety_events"],
        prepare=set_attr("assistance/run_001", "safety_events_json", "{not json"),
    ),
    session_case(
        "session-trial-units-not-json",
        "export",
        ["/demonstrations/demo_001", "units"],
        prepare=set_attr("demonstrations/demo_001", "units_json", "{oops"),
    ),
    session_case(
        "session-trial-counter-text",
        "record",
        ["/demonstrations", "last_demo"],
        prepare=set_attr("demonstrations", "last_demo", "abc"),
    ),
    session_case(
        "session-format-two-values",
        "inspect",
        ["format"],
        2,
        prepare=set_attr("/", "format", np.array([b"rlfd-session", b"x"])),
    ),
    session_case(
        "session-format-integer",
        "fit",
        ["not an rlfd session", "not text"],
        2,
        prepare=set_attr("/", "format", 7),
    ),
    session_case(
        "session-format-version-text",
        "record",
        ["format_version", "not an integer"],
        2,
        prepare=set_attr("/", "format_version", "1"),
    ),
    session_case(
        "session-format-version-negative",
        "inspect",
        ["format_version"],
        2,
        prepare=set_attr("/", "format_version", -3),
    ),
    # == a sealed session cannot loosen the limits (values resealed as a writer would) ===========
    *command_matrix("values", "schedule-grid-10ms", EVERY, ["/model/schedule/dt", "0.001"],
                    schedule_grid(0.01, dt_attr=0.01)),
    *command_matrix("values", "schedule-grid-10ms-dt-kept", EVERY, ["/model/schedule/t"],
                    schedule_grid(0.01)),
    *command_matrix("values", "schedule-k-max-1e9", EVERY, ["/model/schedule/k_max", "1800"],
                    tamper(lambda h5: h5["model/schedule"].attrs.__setitem__("k_max", 1e9))),
    *command_matrix("values", "schedule-f-max-1e6", EVERY, ["/model/schedule/f_max"],
                    tamper(lambda h5: h5["model/schedule"].attrs.__setitem__("f_max", 1e6))),
    *command_matrix("values", "schedule-tau", "assist verify", ["/model/schedule/tau"],
                    tamper(lambda h5: h5["model/schedule"].attrs.__setitem__("tau", 0.01))),
    *command_matrix("values", "k-n-above-k-max", EVERY, ["/model/schedule/k_n", "k_max"],
                    scale_dataset("model/schedule/k_n", 50.0)),
    *command_matrix("values", "k-t-not-from-sigma", "assist verify",
                    ["/model/schedule/k_t", "sigma"], scale_dataset("model/schedule/k_t", 0.5)),
    *command_matrix("values", "damping-not-tau-k", "assist verify", ["/model/schedule/c_t"],
                    scale_dataset("model/schedule/c_t", 3.0)),
    *command_matrix("values", "model-profile-k-max-out-of-bounds", "assist verify",
                    ["k_max"], rewrite_profile_yaml("model/profile", "k_max: 1800.0",
                                                    "k_max: 20000.0", ("k_max", 20000.0))),
    *command_matrix("values", "profile-attr-disagrees-with-yaml", "assist verify report",
                    ["f_max", "/profile"],
                    tamper(lambda h5: h5["profile"].attrs.__setitem__("f_max", 50.0))),
    *command_matrix("values", "model-profile-other-patient", "verify", ["patient"],
                    rewrite_profile_yaml("model/profile", "patient_id: P-0001",
                                         "patient_id: P-0002", ("patient_id", "P-0002"))),
    # == not self-contained, lying about its size, odd attribute contents ========================
    *command_matrix("values", "trials-json-wrong-type", EVERY, ["'trials'", "/model/gmm"],
                    tamper(lambda h5: h5["model/gmm"].attrs.__setitem__("trials_json",
                                                                        '{"a": 1}'))),
    *command_matrix("values", "bic-table-other-length", EVERY, ["BIC table"],
                    tamper(lambda h5: h5["model/gmm"].attrs.__setitem__("bic", [1.0, 2.0, 3.0]))),
    *command_matrix("values", "constant-time-grid", EVERY, ["/model/schedule/t"],
                    schedule_grid(0.0)),
    *command_matrix("values", "reversed-time-grid", EVERY, ["/model/schedule/t"],
                    schedule_grid(-0.001)),
    *command_matrix("values", "profile-f-max-1e308", EVERY, ["f_max"],
                    rewrite_profile_yaml("profile", "f_max: 10.0", "f_max: 1.0e308",
                                         ("f_max", 1e308))),
    *command_matrix("values", "huge-run-index", EVERY, ["run_index", "/assistance/run_001"],
                    set_attr("assistance/run_001", "run_index", 2**62)),
    *command_matrix("values", "safety-events-not-a-list", EVERY, ["safety_events"],
                    set_attr("assistance/run_001", "safety_events_json", '{"kind": 1}')),
    *command_matrix("values", "collisions-is-text", EVERY, ["collisions"],
                    set_attr("assistance/run_001", "collisions", "three")),
    *command_matrix("values", "unknown-stop-reason", EVERY, ["stop_reason"],
                    set_attr("assistance/run_001", "stop_reason", "rm -rf")),
    *command_matrix("values", "n-samples-disagrees", EVERY, ["n_samples"],
                    set_attr("demonstrations/demo_001", "n_samples", 7)),
    *command_matrix("values", "run-time-reversed", "verify assist report",
                    ["/assistance/run_001/t"],
                    rewrite("assistance/run_001/t", lambda t: t[::-1].copy())),
    # == fit never commits what it cannot read back; time steps; export round trip ===============
    *command_matrix("values", "positions-times-1e300", "fit", ["/demonstrations/", "beyond 5 m"],
                    tamper(huge_positions), code=2, max_lines=1),  # refused before EM runs,
    # == odd but legal values: option values, non-UTF-8 names, warnings, a full disk =============
    corpus_case("values", "fit-warnings-are-one-line", ["fit", "s.h5", "--k", "2"], [],
                kind="custom", prepare=tamper(huge_positions), check=no_source_paths),
]


@pytest.fixture(scope="module")
def outcomes(adversarial_base: Path, tmp_path_factory) -> Iterator[dict[str, Outcome]]:
    yield from corpus_outcomes(CASES, adversarial_base, tmp_path_factory.mktemp("values"))


@pytest.mark.parametrize("case", corpus_params(CASES))
def test_values(case: Case, outcomes: dict[str, Outcome]):
    check_case(case, outcomes[case.id])


def test_values_runs_are_bounded(outcomes: dict[str, Outcome]):
    check_durations(CASES, outcomes)


# -- in process: one validity for readers, verify and writers ---------------------
def test_verify_reports_every_schedule_disagreement(adversarial_base, tmp_path):
    """Several disagreements in one schedule are all named, in one verify run."""
    from rlfd_cli.files.session import read_session

    folder = tmp_path / "c"
    base = copy_base(adversarial_base, folder)
    schedule_grid(0.01, dt_attr=0.01)(folder)
    with h5py.File(base, "r+") as h5:
        h5["model/schedule"].attrs["k_max"] = 1e9
    reseal(base)
    with read_session(base, structure=False) as reader:
        problems = verify_session(reader)
    text = " ".join(problems)
    for item in ("/model/schedule/dt", "/model/schedule/t", "/model/schedule/k_max"):
        assert item in text, problems
