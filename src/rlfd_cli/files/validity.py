"""What a valid session is, in one place: every item read through the reader's own checks.

``rlfd inspect --verify``, every writer before its first change (``record``, ``fit``,
``assist``) and, item by item, ``report`` and ``inspect`` apply the same checks, so a file
one of them accepts is accepted by all, and one any of them refuses is reported by verify.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from rlfd_cli.errors import RlfdError

if TYPE_CHECKING:
    from rlfd_cli.files.session import SessionReader


def read_by_content_checks(name: str) -> bool:
    """True for a dataset (path without the leading /) that :func:`content_problems` reads,
    and so checksums; verify then leaves its checksum to that pass."""
    return _READ.fullmatch(name) is not None


def _read_pattern() -> re.Pattern[str]:
    from rlfd_cli.files.session import RUN_UNITS, SCHEDULE_UNITS
    from rlfd_cli.files.tpgmm_store import TPGMM_DATASETS

    model = r"(model|model_history/fit_\d+)"
    return re.compile("|".join([
        r"(profile|task)/yaml",
        r"(demonstrations/(trial|demo)|unassisted/(trial|alone))_\d+/(t|position|force|"
        r"task_yaml)",
        model + r"/gmm/(weights|means|covariances)",
        model + r"/profile/yaml",
        model + "/schedule/(" + "|".join(SCHEDULE_UNITS) + ")",
        model + "/tpgmm/(" + "|".join(TPGMM_DATASETS) + ")",
        r"layouts/layout_\d+/task",
        r"layouts/layout_\d+/schedule/(" + "|".join(SCHEDULE_UNITS) + ")",
        r"assistance/run_\d+/(" + "|".join(RUN_UNITS) + ")",
    ]))


class _Lazy:
    def fullmatch(self, name: str) -> re.Match[str] | None:
        global _READ
        _READ = _read_pattern()
        return _READ.fullmatch(name)


_READ: Any = _Lazy()


def content_problems(reader: SessionReader) -> list[str]:
    """Every item the commands would refuse (empty when all of them read)."""
    from rlfd_cli.files.session import TRIAL_GROUPS

    problems: list[str] = []

    def attempt(read: Callable[[], Any]) -> Any:
        try:
            return read()
        except RlfdError as exc:
            if str(exc) not in problems:
                problems.append(str(exc))
            return None

    attempt(lambda: reader.attrs)
    profile = attempt(reader.profile)
    attempt(reader.task)
    tasks_read = True
    for kind in TRIAL_GROUPS:
        for name in attempt(lambda k=kind: reader.trial_names(k)) or []:
            attempt(lambda n=name, k=kind: reader.trial(n, k))
            tasks_read &= attempt(lambda n=name, k=kind: reader.trial_task(n, k) or True) \
                is not None
    if tasks_read:  # one game, one layout per task_id, the version that says so
        attempt(reader.layouts)
    wheres = (["model"] if attempt(reader.has_model) else []) + (
        attempt(reader.model_history) or [])
    for where in wheres:
        model = attempt(lambda w=where: reader.model(w))
        if model is not None and profile is not None and model.profile is not None \
                and model.profile.patient_id != profile[0].patient_id:
            problems.append(f"{reader.path}: /{where}/profile is for patient "
                            f"{model.profile.patient_id!r}, the session for "
                            f"{profile[0].patient_id!r}")
    for name in attempt(reader.run_names) or []:
        attempt(lambda n=name: reader.run(n))
    from rlfd_cli.files.layout_store import layout_problems

    for problem in layout_problems(reader):
        if problem not in problems:
            problems.append(problem)
    attempt(reader.audit)
    return problems
