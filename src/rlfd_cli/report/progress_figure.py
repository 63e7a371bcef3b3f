"""A patient's progress over sessions: one figure per patient for the cohort report.

:func:`progress_figures` takes cohort rows (the dicts of ``report.cohort.cohort_row``: keys
``patient_id``, ``created_utc``, ``status``, ``assisted_success_rate``,
``unassisted_success_rate``, ``assisted_mean_collisions``,
``assisted_mean_rms_path_deviation_mm``, ``assisted_mean_k_n_n_per_m``), groups them by
patient, orders each patient's sessions by creation time and draws three panels: success
(assisted and alone), the RMS distance from the mean path [mm] (the curve in space, whatever
the pace; not the clock-time ``assisted_mean_rms_deviation_mm``, which a run on the path at
another pace inflates) with collisions per run, and the mean normal stiffness [N/m] (the
assistance level). Patients with a single session get no figure. :func:`history_rows` turns
``rlfd history`` entries into the same rows.

To add the pages to the cohort PDF: ``figures += progress_figures(rows)`` in
``write_cohort_pdf`` before ``save_pages``.
"""

from __future__ import annotations

from typing import Any

from rlfd_cli.report import mpl_setup  # noqa: F401  (first: see its docstring)

# isort: split
import matplotlib.pyplot as plt

from rlfd_cli.report.pdf import PAGE
from rlfd_cli.report.verdict import local_time


def _by_patient(rows: list[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    """Readable rows by patient (report.cohort_chart.patient_keys), each in time order."""
    from rlfd_cli.report.cohort_chart import patient_keys

    groups: dict[str, list[dict[str, Any]]] = {}
    for row, key in zip(rows, patient_keys(rows), strict=True):
        if row.get("status", "ok") != "ok" or not row.get("patient_id"):
            continue
        groups.setdefault(key, []).append(row)
    return {pid: sorted(group, key=lambda r: (str(r.get("created_utc")),
                                              str(r.get("session_file"))))
            for pid, group in sorted(groups.items())}


def _series(rows: list[dict[str, Any]], key: str, scale: float = 1.0):
    xs, ys = [], []
    for i, row in enumerate(rows, 1):
        if row.get(key) is not None:
            xs.append(i)
            ys.append(row[key] * scale)
    return xs, ys


def progress_figure(patient_id: str, rows: list[dict[str, Any]]) -> plt.Figure:
    """One page for one patient's sessions (rows in time order)."""
    fig, axes = plt.subplots(3, 1, figsize=PAGE, sharex=True)
    ax = axes[0]
    for key, label in (("assisted_success_rate", "assisted"),
                       ("unassisted_success_rate", "alone")):
        xs, ys = _series(rows, key, 100.0)
        ax.plot(xs, ys, marker="o", label=label)
    ax.set_ylabel("success [%]")
    ax.set_ylim(-5, 105)
    ax.legend(fontsize=8)
    ax = axes[1]
    xs, ys = _series(rows, "assisted_mean_rms_path_deviation_mm")
    ax.plot(xs, ys, marker="o", color="tab:purple",
            label="RMS distance from the mean path (assisted)")
    ax.set_ylabel("RMS distance from\nthe mean path [mm]")
    twin = ax.twinx()
    xs, ys = _series(rows, "assisted_mean_collisions")
    twin.bar(xs, ys, alpha=0.3, color="tab:red", label="collisions per run")
    twin.set_ylabel("collisions per run")
    ax = axes[2]
    xs, ys = _series(rows, "assisted_mean_k_n_n_per_m")
    ax.plot(xs, ys, marker="o", color="tab:green")
    ax.set_ylabel("mean k_n [N/m]")
    ax.set_xlabel("session (in time order)")
    ax.set_xticks(range(1, len(rows) + 1))
    for a in axes:
        a.grid(alpha=0.3)
    fig.suptitle(f"Progress of patient {patient_id}: {len(rows)} sessions, "
                 f"{local_time(rows[0].get('created_utc'), seconds=False)} to "
                 f"{local_time(rows[-1].get('created_utc'), seconds=False)}", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    fig.set_layout_engine(None)  # placed once: else savefig draws the page twice to re-place
    return fig


def progress_figures(rows: list[dict[str, Any]]) -> list[plt.Figure]:
    """One progress page per patient with two or more readable sessions."""
    return [progress_figure(pid, group) for pid, group in _by_patient(rows).items()
            if len(group) >= 2]


def history_rows(sessions: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """``rlfd history`` session entries as cohort-style rows for :func:`progress_figures`."""
    out = []
    for s in sessions:
        rms, on_path = s.get("assisted_rms_deviation_m"), s.get("assisted_rms_path_deviation_m")
        out.append({"patient_id": s.get("patient_id"), "created_utc": s.get("created_utc"),
                    "session_file": s.get("file"), "status": "ok",
                    "assisted_success_rate": s.get("assisted_success_rate"),
                    "unassisted_success_rate": s.get("unassisted_success_rate"),
                    "assisted_mean_collisions": s.get("assisted_mean_collisions"),
                    "assisted_mean_rms_deviation_mm": None if rms is None else rms * 1000,
                    "assisted_mean_rms_path_deviation_mm":
                        None if on_path is None else on_path * 1000,
                    "assisted_mean_k_n_n_per_m": s.get("assisted_mean_k_n_n_per_m")})
    return out
