"""One patient run's numbers for ``rlfd history`` and a report's progress over visits
(:func:`run_row`), and the mean path the run is measured against, found as the report finds
it (:func:`mean_path`), so the history's distance from the mean path is the report's.

Split from workflow.history (which re-exports :func:`run_row` and RUN_ROW_COLUMNS) to keep
that module within the 500-line cap.
"""

from __future__ import annotations

from types import EllipsisType
from typing import Any

import numpy as np

from rlfd_cli.control.phase import read_indices
from rlfd_cli.files.adaptation_store import read_adaptation
from rlfd_cli.files.layout_store import layout_names, read_layout
from rlfd_cli.files.records import RunRecord, StoredModel
from rlfd_cli.files.session import SessionReader
from rlfd_cli.metrics import path_deviation


def _where(reader: SessionReader, fit_id: str,
           models: dict[str, StoredModel] | None) -> tuple[str | None, Any]:
    """Where the model ``fit_id`` is stored ("model", "model_history/<fit_id>", or None)
    and a reader of it (from ``models`` when read already, else from ``reader``)."""
    def stored(where: str) -> StoredModel:
        return models[where] if models is not None and where in models else reader.model(where)

    if reader.has_model() and str(stored("model").attrs.get("fit_id")) == fit_id:
        return "model", stored
    if f"model_history/{fit_id}" in reader.model_history():
        return f"model_history/{fit_id}", stored
    return None, stored


def _learnt_k_n(reader: SessionReader, fit_id: str, cache: dict,
                models: dict[str, StoredModel] | None = None) -> np.ndarray | None:
    """The learnt (fitted) k_n of the model a run used: its adaptation's upper bound, or
    the model's own schedule when it was not adapted. ``models``: the session's models
    already read, by where they are stored ("model", "model_history/<fit_id>"); without
    it they are read here."""
    if fit_id in cache:
        return cache[fit_id]
    where, stored = _where(reader, fit_id, models)
    value = None
    if where is not None:
        record = read_adaptation(reader, where)
        value = (record.arrays["k_n_learnt"] if record is not None
                 else stored(where).schedule.k_n)
    cache[fit_id] = value
    return value


def mean_path(reader: SessionReader, attrs: dict[str, Any], cache: dict,
              models: dict[str, StoredModel] | None = None) -> np.ndarray | None:
    """The mean path mu (m, 2) m a run (its ``attrs``) is measured against, as
    workflow.reporting.session_report measures it: on a stored layout with a reproduced
    schedule, that schedule's; else the schedule of the layout's model (a run on a stored
    layout) or of the run's fit, the current model's when that fit is not stored; None
    without a model. Cached in ``cache`` per layout and fit."""
    layout, fit = attrs.get("layout"), str(attrs.get("fit_id"))
    key = f"mean path: {layout}: {fit}"
    if key in cache:
        return cache[key]
    value = None
    if layout and layout in layout_names(reader.h5):
        found = read_layout(reader, str(layout))
        if found.schedule is not None:
            value = found.schedule.mu
        fit = found.fit_id
    if value is None:
        where, stored = _where(reader, fit, models)
        if where is None and reader.has_model():
            where = "model"
        value = None if where is None else stored(where).schedule.mu
    cache[key] = value
    return value


def path_rms(position: np.ndarray, mu: np.ndarray | None) -> float | None:
    """RMS distance (m) of ``position`` (n, 2) m from the mean path ``mu``
    (metrics.path_deviation, as the report's ``rms_path_deviation_m``); None without mu,
    off the plane or for fewer than 2 samples (the report has no metrics then)."""
    if mu is None or position.ndim != 2 or position.shape[1] != 2 or position.shape[0] < 2:
        return None
    return path_deviation(position, mu).rms_m


#: The arrays of a run that run_row computes with (SessionReader.run_columns).
RUN_ROW_COLUMNS = ("t", "position", "target", "force", "k_n", "phase")


def run_row(run: RunRecord, reader: SessionReader, cache: dict,
            models: dict[str, StoredModel] | None = None,
            path: float | EllipsisType | None = ...) -> dict[str, Any]:
    """The history's numbers of one patient run (its full-rate RUN_ROW_COLUMNS): success,
    collisions, RMS deviation from the target its controller read (m, ``rms``), RMS
    distance from the mean path (m, ``path_rms``: ``path`` when the caller has it, the
    report's metric, else computed against :func:`mean_path`), peak |force| (N), mean k_n
    (N/m) and its share of the learnt k_n where each tick read it (the assistance level).
    ``models``: as for _learnt_k_n."""
    a = run.arrays
    k_n = a["k_n"]
    learnt = _learnt_k_n(reader, str(run.attrs.get("fit_id")), cache, models)
    share = None
    if learnt is not None and k_n.shape[0]:  # the learnt k_n where each tick read
        dt = float(a["t"][1] - a["t"][0]) if a["t"].shape[0] > 1 else 1e-3
        idx = read_indices(k_n.shape[0], learnt.shape[0], dt, a.get("phase"))
        share = float(np.mean(k_n) / np.mean(learnt[idx]))
    deviation = np.hypot(*(a["position"] - a["target"]).T)
    if path is ...:
        path = path_rms(a["position"], mean_path(reader, run.attrs, cache, models))
    return {"success": bool(run.attrs.get("success")),
            "collisions": int(run.attrs.get("collisions", 0)),
            "rms": float(np.sqrt(np.mean(deviation ** 2))) if deviation.size else None,
            "path_rms": path,
            "peak_force": float(np.max(np.hypot(*a["force"].T))) if deviation.size else None,
            "k_n": float(np.mean(k_n)) if k_n.size else None, "share": share}
