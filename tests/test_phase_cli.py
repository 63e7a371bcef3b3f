"""``--reference`` and ``--patient-pace`` end to end on a copy of the sample session: what is
stored with runs and checks, a check counting only for its reference, and bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from conftest import run_cli
from rlfd_cli.control.phase import DEFAULT_REFERENCE, PHASE_LAW
from rlfd_cli.errors import InputError
from rlfd_cli.files.session import read_session
from rlfd_cli.model.schedule import schedule_digest
from rlfd_cli.workflow.assisting import AssistOptions, assist_session
from rlfd_cli.workflow.checking import CheckOptions, check_session
from rlfd_cli.workflow.gate import latest_check


def _run(path: Path, name: str):
    with read_session(path) as reader:
        record = reader.run(name)
    return record.attrs, record.arrays


@pytest.mark.slow
def test_assist_stores_reference_pace_and_phase(sample_session: Path) -> None:
    fast = assist_session(sample_session, AssistOptions(
        trials=1, reference="progress", patient_pace=1.3, unchecked=True), ["test"])
    clock = assist_session(sample_session, AssistOptions(
        trials=1, reference="clock", patient_pace=1.3, unchecked=True), ["test"])
    attrs, arrays = _run(sample_session, fast[0].name)
    assert attrs["reference"]["kind"] == "progress"
    assert attrs["reference"]["r_max"] == PHASE_LAW.r_max
    assert attrs["patient_pace"] == 1.3 and attrs["person"]["pace"] == 1.3
    phase = arrays["phase"]
    assert phase.shape == arrays["t"].shape
    assert np.all(np.diff(phase) >= 0)  # the phase never runs backwards
    # the target stored is the mean path at the phase, which led the clock for this patient
    assert phase[6000] > arrays["t"][6000] + 0.5
    attrs_c, arrays_c = _run(sample_session, clock[0].name)
    assert attrs_c["reference"] == {"kind": "clock"} and "phase" not in arrays_c
    # A progress run may last the lag band longer than a clock run (every run ends the same
    # on the clock): same schedule, same hold.
    assert arrays["t"].shape[0] >= arrays_c["t"].shape[0]


@pytest.mark.slow
def test_a_check_counts_only_for_its_reference(sample_session: Path) -> None:
    out = check_session(sample_session, CheckOptions(runs=4, reference="clock", workers=1,
                                                     max_collision_probability=1.0), ["test"])
    assert out.doc["settings"]["reference"] == {"kind": "clock"}
    with read_session(sample_session) as reader:
        model = reader.fitted_model()
        task = reader.task()
        stored = reader.check_attrs(out.name)
        assert stored["reference"] == {"kind": "clock"}
        digest = schedule_digest(model.schedule)
        found = latest_check(reader, digest, model.attrs["fit_id"], task, "clock")
        assert found is not None and found[0] == out.name and found[1]["passed"]
        assert latest_check(reader, digest, model.attrs["fit_id"], task, "progress") is None


def test_defaults_agree_everywhere() -> None:
    import inspect

    from rlfd_cli.commands.assist import assist
    from rlfd_cli.commands.check import check
    from rlfd_cli.commands.practise import practise

    assert AssistOptions().reference == CheckOptions().reference == DEFAULT_REFERENCE
    for command in (assist, check, practise):
        assert inspect.signature(command).parameters["reference"].default == DEFAULT_REFERENCE


@pytest.mark.parametrize(("options", "message"), [
    ({"reference": "wall"}, "--reference"),
    ({"patient_pace": 0.0}, "--patient-pace"),
    ({"patient_pace": float("nan")}, "--patient-pace"),
])
def test_bad_options_in_the_library_are_input_errors(options, message) -> None:
    with pytest.raises(InputError, match=message):
        AssistOptions(**options)


@pytest.mark.parametrize("args", [["--reference", "wall"], ["--patient-pace", "0"],
                                  ["--patient-pace", "nan"]])
def test_bad_options_on_the_command_line_exit_2(sample_session: Path, args) -> None:
    before = sample_session.read_bytes()
    result = run_cli("assist", sample_session, *args)
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert sample_session.read_bytes() == before  # nothing written


@pytest.mark.slow
def test_practise_runs_on_the_reference_it_is_given(sample_session: Path) -> None:
    from rlfd_cli.workflow.practising import practise_session

    result = practise_session(sample_session, 1, 0, 0, ["test"], reference="progress",
                              unchecked=True)
    attrs, arrays = _run(sample_session, result.runs[0]["name"])
    assert attrs["reference"]["kind"] == "progress"
    assert "phase" in arrays and np.all(np.diff(arrays["phase"]) >= 0)
    clock = practise_session(sample_session, 1, 0, 0, ["test"], reference="clock", unchecked=True)
    attrs, arrays = _run(sample_session, clock.runs[0]["name"])
    assert attrs["reference"] == {"kind": "clock"} and "phase" not in arrays
