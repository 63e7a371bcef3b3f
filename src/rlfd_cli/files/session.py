"""Reading a session (format ``rlfd-session``; its layout is :mod:`rlfd_cli.files.spec`,
described in docs/session-format.md): every dataset read is checksum-verified, every group
read has its seal checked, and stored values are checked for sense.

Writing is :mod:`rlfd_cli.files.writer` (what is stored) and
:mod:`rlfd_cli.files.session_store` (locking and atomic commits); ``inspect --verify`` is
:mod:`rlfd_cli.files.verification`.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import h5py
import numpy as np
from numpy.typing import NDArray

from rlfd_cli.errors import InputError, IntegrityError, RlfdError
from rlfd_cli.files.audit import read_audit
from rlfd_cli.files.csv_trials import DOCUMENTED_MIN_TIME_STEP, MIN_TIME_STEP
from rlfd_cli.files.hdf5_data import attrs_dict, read_array, read_text
from rlfd_cli.files.naming import numbered_names, trial_stem
from rlfd_cli.files.opening import open_for_reading
from rlfd_cli.files.profile import Profile
from rlfd_cli.files.records import Layout, RunRecord, StoredModel, TrialRecord
from rlfd_cli.files.schedule_store import check_schedule, finite, read_schedule
from rlfd_cli.files.sealing import (
    check_seal,
    deleted_member,
    members_problem,
    seal_subtree,
)
from rlfd_cli.files.spec import (
    ASSISTANCE,
    CHECKS,
    DEMONSTRATIONS,
    GMM,
    LEGACY_TRIAL_STEM,
    MODEL,
    MULTI_LAYOUT_VERSION,
    OPTIONAL_RUN_UNITS,
    PROFILE,
    ROOT,
    RUN,
    RUN_UNITS,
    TPGMM,
    TRIAL,
    TRIAL_GROUPS,
    TRIAL_STEMS,
    TRIAL_TASK,
    UNASSISTED,
    WARPS,
    Group,
    check_group_attrs,
)
from rlfd_cli.files.task import task_from_text
from rlfd_cli.files.tpgmm_store import read_tpgmm
from rlfd_cli.files.yaml_input import validate_text
from rlfd_cli.model.gmm import GaussianMixture, KSelection
from rlfd_cli.task.model import Task


def _read(group: h5py.Group, kind: Group, name: str, path: str, *,
          checked: bool = True) -> NDArray:
    """Dataset ``name`` of ``group`` (a ``kind`` group), checksummed, with the trailing shape
    and rank the spec gives it and (``checked``) finite."""
    data = kind.dataset(name)
    array = read_array(group, name, path, shape_tail=data.tail, ndim=data.ndim)
    return finite(array, f"{group.name}/{name}", path) if checked else array


# -- reading ----------------------------------------------------------------------------------
def _guarded(method: Callable[..., Any]) -> Callable[..., Any]:
    """Report damage found while reading (HDF5 errors, missing items, garbled attributes)
    as an IntegrityError naming the file, instead of an internal error."""

    @functools.wraps(method)
    def wrapper(self: SessionReader, *args: Any, **kwargs: Any) -> Any:
        try:
            return method(self, *args, **kwargs)
        except RlfdError:
            raise
        except (KeyError, ValueError, TypeError, OSError, RuntimeError, IndexError) as exc:
            detail = str(exc).strip("'\"")[:200] or "an item is missing"
            raise IntegrityError(f"damaged or incomplete session: {detail}",
                                 path=self.path) from None

    return wrapper

class SessionReader:
    """Read access to an open session; every dataset read is checksum-verified, every group
    read has its attribute seal checked, and stored values are checked for sense."""

    def __init__(self, h5: h5py.File, path: str | Path) -> None:
        self.h5 = h5
        self.path = str(path)
        self.datasets_checked = 0
        #: Each group read so far, by name, with its attributes as read when its seal was
        #: checked: a group's attributes are read and its seal checked once per reader (the
        #: file is open read-only, or, for a write's read-back, no longer written to).
        self._sealed: dict[str, tuple[h5py.Group, dict[str, Any]]] = {}
        self._root: dict[str, Any] | None = None

    @property
    @_guarded
    def attrs(self) -> dict[str, Any]:
        if self._root is None:
            attrs = attrs_dict(self.h5, self.path)
            check_group_attrs(ROOT, attrs, "/", self.path)
            self._root = attrs
        return dict(self._root)

    @_guarded
    def profile(self) -> tuple[Profile, str, dict[str, Any]]:
        """(profile, YAML text, attrs) of the session's profile snapshot."""
        if "profile" not in self.h5:
            raise IntegrityError("has no /profile (the profile snapshot is missing)",
                                 path=self.path)
        group = self._group("profile")
        text = read_text(group, "yaml", self.path)
        profile = _profile_from(group, text, self.path)
        attrs = self._group_attrs("profile")
        _check_profile_attrs(profile, attrs, group.name, self.path)
        root_patient = self.h5.attrs.get("patient_id")
        root_patient = root_patient.decode() if isinstance(root_patient, bytes) else root_patient
        if root_patient != profile.patient_id:
            raise IntegrityError(f"/profile is for patient {profile.patient_id!r} but the "
                                 f"session for {str(root_patient)[:40]!r}", path=self.path)
        return profile, text, attrs

    @_guarded
    def task_text(self) -> str | None:
        if "task" not in self.h5:
            return None
        return read_text(self._group("task"), "yaml", self.path)

    @_guarded
    def task(self) -> Task | None:
        """The session's (first) task, /task, validated; None when it has none."""
        text = self.task_text()
        return None if text is None else self._parsed(text, "/task/yaml")

    @_guarded
    def trial_task_text(self, name: str, kind: str = DEMONSTRATIONS) -> str | None:
        """The YAML of the layout trial ``name`` was made on: its own ``task_yaml`` or, for
        a trial without one (sessions before per-trial tasks, CSV imports), /task's; None
        when neither exists. Checksum-verified."""
        group = self._group(f"{kind}/{name}")
        if TRIAL_TASK in group:
            return read_text(group, TRIAL_TASK, self.path)
        return self.task_text()

    @_guarded
    def trial_task(self, name: str, kind: str = DEMONSTRATIONS) -> Task | None:
        """The validated task of trial ``name`` (see :meth:`trial_task_text`); its
        ``task_id`` must equal the trial's ``task_id`` attribute when it has one."""
        group = self._group(f"{kind}/{name}")
        own = TRIAL_TASK in group
        text = self.trial_task_text(name, kind)
        if text is None:
            return None
        task = self._parsed(text, f"{group.name}/{TRIAL_TASK}" if own else "/task/yaml")
        attrs = self._group_attrs(f"{kind}/{name}")
        check_group_attrs(TRIAL, attrs, group.name, self.path)
        stored = attrs.get("task_id")
        if stored is not None and stored != task.task_id:
            where = f"{group.name}/{TRIAL_TASK}" if own else "/task/yaml"
            raise IntegrityError(f"attribute 'task_id' of {group.name} is {stored!r} but "
                                 f"{where} is task {task.task_id!r}", path=self.path)
        if own and attrs.get("task_id") is None:
            raise IntegrityError(f"{group.name} has a {TRIAL_TASK} but no attribute "
                                 "'task_id'", path=self.path)
        return task

    def layouts(self) -> list[Layout]:
        """The layouts the trials were made on, in order of first use (/task's first when a
        trial uses it), each with its trials. Trials without any task (CSV imports into a
        session without /task) are in none. Checked: every layout has /task's gap names in
        its order (one game); a task_id names one layout; a session with trials on a layout
        other than /task's has format version >= 3."""
        base = self.task()
        found: dict[str, tuple[Task, str, dict[str, list[str]]]] = {}
        for kind in TRIAL_GROUPS:
            for name in self.trial_names(kind):
                task = self.trial_task(name, kind)
                if task is None:
                    continue
                if base is not None and task.gap_names != base.gap_names:
                    raise IntegrityError(
                        f"/{kind}/{name} was made on task {task.task_id!r} (gaps "
                        f"{', '.join(task.gap_names)}), not on a layout of /task's game (gaps "
                        f"{', '.join(base.gap_names)})", path=self.path)
                text = self.trial_task_text(name, kind) or ""
                known = found.get(task.task_id)
                if known is None:
                    known = found[task.task_id] = (task, text, {k: [] for k in TRIAL_GROUPS})
                elif known[0] != task:
                    raise IntegrityError(f"/{kind}/{name} was made on a task {task.task_id!r} "
                                         "that differs from another trial's of that task_id",
                                         path=self.path)
                known[2][kind].append(name)
        if base is not None:
            others = [i for i, (task, _, _) in found.items() if task != base]
            version = self.attrs.get("format_version")
            if others and isinstance(version, int) and version < MULTI_LAYOUT_VERSION:
                raise IntegrityError(f"holds trials on layouts other than /task's "
                                     f"({', '.join(others)}) but its format_version is "
                                     f"{version}, not {MULTI_LAYOUT_VERSION}", path=self.path)
        order = sorted(found, key=lambda i: (base is None or found[i][0] != base))
        return [Layout(i, found[i][0], found[i][1], tuple(found[i][2][DEMONSTRATIONS]),
                       tuple(found[i][2][UNASSISTED])) for i in order]

    def _parsed(self, text: str, where: str) -> Task:
        """``text`` validated as a task (cached per text); a stored task that does not
        validate is an integrity error naming ``where``."""
        cache = self.__dict__.setdefault("_tasks", {})
        if text not in cache:
            try:
                cache[text] = task_from_text(text, f"{self.path}:{where}")
            except InputError as exc:
                first = str(exc).splitlines()[0]
                raise IntegrityError(f"the stored task is invalid: {first}") from None
        return cache[text]

    @_guarded
    def trial_names(self, kind: str = DEMONSTRATIONS) -> list[str]:
        """The trials of ``kind`` as stored: ``trial_<n>`` (version 1), then ``demo_<n>`` or
        ``alone_<n>`` (version 2), each in numeric order."""
        group = self._listed(kind)
        if group is None:
            return []
        return [*numbered_names(group, LEGACY_TRIAL_STEM),
                *numbered_names(group, TRIAL_STEMS[kind])]

    @_guarded
    def trial_draws(self, kind: str = DEMONSTRATIONS) -> dict[str, tuple[Any, int]]:
        """(seed, run_index) of each stored trial of ``kind``, as its attributes say (None
        and -1 when absent): which draws of the simulator the session holds already."""
        if kind not in self.h5:
            return {}
        group = self.h5[kind]
        return {name: (group[name].attrs.get("seed"), int(group[name].attrs.get(
            "run_index", -1))) for name in numbered_names(group, trial_stem(self.h5, kind))}

    @_guarded
    def trial(self, name: str, kind: str = DEMONSTRATIONS) -> TrialRecord:
        group = self._group(f"{kind}/{name}")
        where = f"{group.name}"
        t = _read(group, TRIAL, "t", self.path)
        position = _read(group, TRIAL, "position", self.path)
        force = _read(group, TRIAL, "force", self.path) if "force" in group else None
        if position.shape[0] != t.shape[0] or (force is not None and force.shape[0] != t.shape[0]):
            raise IntegrityError(f"{where}: datasets have different lengths", path=self.path)
        if t.shape[0] < 2 or not (np.diff(t) >= MIN_TIME_STEP).all():
            raise IntegrityError(f"{where}/t is not strictly increasing in steps of at least "
                                 f"{DOCUMENTED_MIN_TIME_STEP:g} s", path=self.path)
        attrs = self._group_attrs(f"{kind}/{name}")
        check_group_attrs(TRIAL, attrs, where, self.path)
        if "n_samples" in attrs and attrs["n_samples"] != t.shape[0]:
            raise IntegrityError(f"attribute 'n_samples' of {where} says {attrs['n_samples']} "
                                 f"but {where}/t holds {t.shape[0]}", path=self.path)
        return TrialRecord(name, kind, t, position, force, attrs)

    def trials(self, kind: str = DEMONSTRATIONS) -> list[TrialRecord]:
        return [self.trial(name, kind) for name in self.trial_names(kind)]

    @_guarded
    def has_model(self) -> bool:
        return "model" in self.h5

    @_guarded
    def warps(self, where: str = "model") -> dict[str, NDArray[np.float64]] | None:
        """The stored warps of a model's demonstrations, name -> (k, 2) knots (t, tau) s,
        each column strictly increasing (checked); None for a model fitted without."""
        if WARPS not in self._group(where):
            return None
        group = self._group(f"{where}/{WARPS}")
        out = {}
        for name in sorted(group):
            knots = finite(read_array(group, name, self.path, shape_tail=(2,)),
                           f"{group.name}/{name}", self.path)
            if knots.shape[0] < 2 or (np.diff(knots, axis=0) <= 0).any():
                raise IntegrityError(f"{group.name}/{name}: warp knots are not strictly "
                                     "increasing", path=self.path)
            out[name] = knots
        return out

    def fitted_model(self) -> StoredModel:
        """The current model, for commands that need one (assist, check, adapt, practise);
        an input error when the session has none yet."""
        if not self.has_model():
            raise InputError("no model in the session yet: run rlfd fit first",
                             path=self.path)
        return self.model()

    @_guarded
    def model(self, where: str = "model") -> StoredModel:
        group = self._group(where)
        g = self._group(f"{where}/gmm")
        weights = _read(g, GMM, "weights", self.path)
        k = weights.shape[0]
        means = _read(g, GMM, "means", self.path)
        covariances = _read(g, GMM, "covariances", self.path)
        if means.shape[0] != k or covariances.shape[0] != k or k < 1:
            raise IntegrityError(f"{g.name}: weights, means, covariances disagree on K",
                                 path=self.path)
        if (weights < 0).any() or not np.isclose(weights.sum(), 1.0, atol=1e-6) or (
                covariances[:, 0, 0] <= 0).any():
            raise IntegrityError(f"{g.name}: weights or time variances are not valid",
                                 path=self.path)
        gmm_attrs = self._group_attrs(f"{where}/gmm")
        check_group_attrs(GMM, gmm_attrs, g.name, self.path)
        if len(gmm_attrs["bic_k"]) != len(gmm_attrs["bic"]) or not gmm_attrs["bic_k"]:
            raise IntegrityError(f"{g.name}: the BIC table has {len(gmm_attrs['bic_k'])} K "
                                 f"values but {len(gmm_attrs['bic'])} BIC values",
                                 path=self.path)
        if gmm_attrs["K"] != k:
            raise IntegrityError(f"{g.name}: attribute K is {gmm_attrs['K']} but the model has "
                                 f"{k} components", path=self.path)
        selection = KSelection(np.asarray(gmm_attrs["bic_k"]),
                               np.asarray(gmm_attrs["bic"], dtype=float),
                               int(gmm_attrs["K"]), str(gmm_attrs["k_rule"]))
        s = self._group(f"{where}/schedule")
        schedule, dt = read_schedule(s, self.path)
        profile_group = self._group(f"{where}/profile")
        profile_text = read_text(profile_group, "yaml", self.path)
        profile = _profile_from(profile_group, profile_text, self.path)
        _check_profile_attrs(profile, self._group_attrs(f"{where}/profile"),
                             profile_group.name, self.path)
        check_schedule(schedule, dt, profile, s.name, self.path, adapted="adaptation" in group)
        model_attrs = self._group_attrs(where)
        check_group_attrs(MODEL, model_attrs, group.name, self.path)
        gmm = GaussianMixture(weights, means, covariances)
        tpgmm = None
        if TPGMM in group:  # its reproduction on /task must be the GMM and schedule above
            tpgmm = read_tpgmm(self._group(f"{where}/{TPGMM}"), self.path, self.task_text(),
                               where, gmm, schedule, profile)
        return StoredModel(gmm, selection, schedule, {**gmm_attrs, **model_attrs},
                           profile_text, profile, tpgmm)

    @_guarded
    def model_history(self) -> list[str]:
        group = self._listed("model_history")
        return [] if group is None else [f"model_history/{n}"
                                         for n in numbered_names(group, "fit")]

    @_guarded
    def run_names(self) -> list[str]:
        group = self._listed(ASSISTANCE)
        return [] if group is None else numbered_names(group, "run")

    @_guarded
    def run_attrs(self, name: str) -> dict[str, Any]:
        return self._run_attrs(*self._sealed_group(f"{ASSISTANCE}/{name}"))

    def _run_attrs(self, group: h5py.Group,
                   raw: dict[str, Any] | None = None) -> dict[str, Any]:
        attrs = attrs_dict(group, self.path, raw)
        check_group_attrs(RUN, attrs, group.name, self.path)
        return attrs

    def run(self, name: str) -> RunRecord:
        """Run ``name`` with every dataset it stores, each verified (see run_columns)."""
        return self._run_arrays(name, (*RUN_UNITS, *OPTIONAL_RUN_UNITS))

    def run_columns(self, name: str, keys: tuple[str, ...]) -> RunRecord:
        """Run ``name`` with only the datasets in ``keys`` (names of RUN_UNITS, and of
        OPTIONAL_RUN_UNITS, read when stored), verified as :meth:`run` verifies them: the
        group's seal and attributes, each dataset's checksum, rank and trailing shape, equal
        lengths, and ``t`` (always read) strictly increasing. What is not read is not
        verified: a report reads only the arrays it computes with."""
        unknown = [k for k in keys if k not in RUN_UNITS and k not in OPTIONAL_RUN_UNITS]
        if unknown:  # a caller's mistake, not a damaged file
            raise ValueError(f"not a run dataset: {', '.join(unknown)}")
        return self._run_arrays(name, keys)

    @_guarded
    def _run_arrays(self, name: str, keys: tuple[str, ...]) -> RunRecord:
        group, raw = self._sealed_group(f"{ASSISTANCE}/{name}")  # attributes read once
        wanted = dict.fromkeys(["t", *(k for k in keys if k in RUN_UNITS or k in group)])
        arrays = {key: _read(group, RUN, key, self.path, checked=False) for key in wanted}
        n = arrays["t"].shape[0]
        if any(a.shape[0] != n for a in arrays.values()):
            raise IntegrityError(f"{group.name}: datasets have different lengths",
                                 path=self.path)
        if n > 1 and not (np.diff(arrays["t"]) > 0).all():
            raise IntegrityError(f"{group.name}/t is not strictly increasing", path=self.path)
        return RunRecord(name, arrays, self._run_attrs(group, raw))

    @_guarded
    def check_names(self) -> list[str]:
        group = self._listed(CHECKS)
        return [] if group is None else numbered_names(group, "check")

    @_guarded
    def check_attrs(self, name: str) -> dict[str, Any]:
        return self._group_attrs(f"{CHECKS}/{name}")

    @_guarded
    def check_arrays(self, name: str, keys: list[str] | None = None) -> dict[str, NDArray]:
        """Datasets of /checks/<name> (all, or those in ``keys``), checksum-verified."""
        group = self._group(f"{CHECKS}/{name}")
        wanted = [k for k in group if isinstance(group[k], h5py.Dataset)] if keys is None \
            else keys
        return {key: read_array(group, key, self.path) for key in wanted}

    @_guarded
    def audit(self) -> list[dict[str, Any]]:
        return read_audit(self.h5, self.path)

    @_guarded
    def group_attrs(self, name: str) -> dict[str, Any]:
        """The attributes of group ``name`` (its seal checked), as plain values."""
        return self._group_attrs(name)

    def _group_attrs(self, name: str) -> dict[str, Any]:
        """The attributes of group ``name`` as plain values, from the read that checked its
        seal (a new dict on each call)."""
        group, raw = self._sealed_group(name)
        return attrs_dict(group, self.path, raw)

    def _group(self, name: str) -> h5py.Group:
        return self._sealed_group(name)[0]

    def _listed(self, name: str) -> h5py.Group | None:
        """The top-level group ``name`` whose members a caller lists, after checking that its
        members are those it was sealed with; None: the session has none (and the root was
        not sealed with it). A trial, run or check deleted or renamed outside rlfd, or the
        whole group deleted, is refused."""
        if name not in self.h5:  # never made, or deleted: the root's members say which
            problem = deleted_member(self.h5, name)
            if problem:
                raise IntegrityError(problem, path=self.path)
            return None
        group, raw = self._sealed_group(name)
        self._refuse_members(group, raw)
        return group

    def _refuse_members(self, group: h5py.Group, raw: dict[str, Any] | None) -> None:
        problem = members_problem(group, raw)
        if problem:
            raise IntegrityError(problem, path=self.path)

    def _sealed_group(self, name: str) -> tuple[h5py.Group, dict[str, Any]]:
        """The group ``name``, its seal checked, and its attributes as read for that (read
        once per reader: see ``_sealed``)."""
        known = self._sealed.get(name)
        if known is not None:
            return known
        try:
            item = self.h5[name]
        except KeyError:
            raise IntegrityError(f"missing group /{name}", path=self.path) from None
        except Exception as exc:
            raise IntegrityError(f"cannot read /{name}: {exc}", path=self.path) from None
        if not isinstance(item, h5py.Group):
            raise IntegrityError(f"/{name} is not a group", path=self.path)
        known = self._sealed[name] = (item, check_seal(item, self.path))
        return known

def _check_profile_attrs(profile: Profile, attrs: dict[str, Any], where: str,
                         path: str) -> None:
    """The attributes of a profile group must say what its (validated) YAML says."""
    check_group_attrs(PROFILE, attrs, where, path)
    for key in ("patient_id", "f_max", "k_max", "tau"):
        if key in attrs and attrs[key] != getattr(profile, key):
            stored, said = attrs[key], getattr(profile, key)
            shown = (stored if isinstance(stored, str) else repr(float(stored))
                     if isinstance(stored, int | float | np.number) else repr(stored))
            raise IntegrityError(f"attribute {key!r} of {where} is {shown} but its "
                                 f"yaml says {said}", path=path)

def _profile_from(group: h5py.Group, text: str, path: str) -> Profile:
    try:
        return validate_text(Profile, text, f"{path}:{group.name}/yaml", what="profile")
    except InputError as exc:
        first = str(exc).splitlines()[0]
        raise IntegrityError(f"the stored profile is invalid: {first}") from None

@contextmanager
def read_session(path: str | Path, *, structure: bool = True) -> Iterator[SessionReader]:
    """Open a session read-only (never modifies it) for the duration of the block; with
    ``structure`` false the structure checks are left to :meth:`SessionReader.verify`."""
    h5 = open_for_reading(path, structure=structure)
    try:
        yield SessionReader(h5, path)
    finally:
        h5.close()

def read_back_model(h5: h5py.File, path: str | Path, where: str = "model") -> StoredModel:
    """Read a model just written into an uncommitted copy, with every reader check (the
    commit reseals anyway; sealing here lets the seal checks pass)."""
    seal_subtree(h5[where])
    return SessionReader(h5, path).model(where)
