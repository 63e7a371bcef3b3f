"""rlfd's Python API for scripts: the same functions and typed results the CLI's commands call
(docs/api.md). SI units throughout (s, m, N, N/m, N*s/m).

Each name is imported on first use (PEP 562), so ``import rlfd_cli.api`` stays light and a
script pays only for what it uses. A writer (record, fit, check, assist, note) commits to the
session under its lock, audited with ``argv`` as the command line, exactly as the CLI does.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

#: Public name -> "module:attribute" it is the same object as.
_WHERE = {
    # inputs
    "load_profile": "rlfd_cli.files.profile:load_profile",
    "load_task": "rlfd_cli.files.task:load_task",
    "LoadedProfile": "rlfd_cli.files.profile:LoadedProfile",
    "LoadedTask": "rlfd_cli.files.task:LoadedTask",
    # reading a session
    "read_session": "rlfd_cli.files.session:read_session",
    "SessionReader": "rlfd_cli.files.session:SessionReader",
    "Schedule": "rlfd_cli.model.schedule:Schedule",
    "TrajectoryModel": "rlfd_cli.model.interface:TrajectoryModel",
    "model_of": "rlfd_cli.model.interface:of_stored",
    # the workflow
    "record_simulated": "rlfd_cli.workflow.recording:record_simulated",
    "RecordedTrial": "rlfd_cli.workflow.recording:RecordedTrial",
    "FitOptions": "rlfd_cli.model.pipeline:FitOptions",
    "fit_session": "rlfd_cli.workflow.fitting:fit_session",
    "FitReport": "rlfd_cli.workflow.fitting:FitReport",
    "CheckOptions": "rlfd_cli.workflow.checking:CheckOptions",
    "check_session": "rlfd_cli.workflow.checking:check_session",
    "CheckOutcome": "rlfd_cli.workflow.checking:CheckOutcome",
    "AssistOptions": "rlfd_cli.workflow.assisting:AssistOptions",
    "assist_session": "rlfd_cli.workflow.assisting:assist_session",
    "RunSummary": "rlfd_cli.workflow.assisting:RunSummary",
    "TankSettings": "rlfd_cli.control.energy:TankSettings",
    "session_report": "rlfd_cli.workflow.reporting:session_report",
    "write_pdf": "rlfd_cli.report.pdf:write_pdf",
    # errors (each maps to one exit code of the CLI, rlfd_cli.errors)
    "RlfdError": "rlfd_cli.errors:RlfdError",
    "InputError": "rlfd_cli.errors:InputError",
}

__all__ = [
    "AssistOptions",
    "CheckOptions",
    "CheckOutcome",
    "FitOptions",
    "FitReport",
    "InputError",
    "LoadedProfile",
    "LoadedTask",
    "RecordedTrial",
    "RlfdError",
    "RunSummary",
    "Schedule",
    "SessionReader",
    "TankSettings",
    "TrajectoryModel",
    "assist_session",
    "check_session",
    "fit_session",
    "load_profile",
    "load_task",
    "model_of",
    "read_session",
    "record_simulated",
    "session_report",
    "write_pdf",
]  # the names of _WHERE (a test keeps them equal)

if TYPE_CHECKING:  # for type checkers and editors; at run time names load on first use
    from rlfd_cli.control.energy import TankSettings
    from rlfd_cli.errors import InputError, RlfdError
    from rlfd_cli.files.profile import LoadedProfile, load_profile
    from rlfd_cli.files.session import SessionReader, read_session
    from rlfd_cli.files.task import LoadedTask, load_task
    from rlfd_cli.model.interface import TrajectoryModel
    from rlfd_cli.model.interface import of_stored as model_of
    from rlfd_cli.model.pipeline import FitOptions
    from rlfd_cli.model.schedule import Schedule
    from rlfd_cli.report.pdf import write_pdf
    from rlfd_cli.workflow.assisting import AssistOptions, RunSummary, assist_session
    from rlfd_cli.workflow.checking import CheckOptions, CheckOutcome, check_session
    from rlfd_cli.workflow.fitting import FitReport, fit_session
    from rlfd_cli.workflow.recording import RecordedTrial, record_simulated
    from rlfd_cli.workflow.reporting import session_report


def __getattr__(name: str) -> Any:
    """Import ``name`` from the module that defines it, once."""
    try:
        module, attribute = _WHERE[name].split(":")
    except KeyError:
        raise AttributeError(f"module 'rlfd_cli.api' has no attribute {name!r}") from None
    value = getattr(import_module(module), attribute)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
