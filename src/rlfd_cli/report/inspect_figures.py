"""The PNGs of ``rlfd inspect --plot`` (Figs 7c, 8a, 8b-c), from the report's figures."""

from __future__ import annotations

from pathlib import Path

from rlfd_cli.report import mpl_setup  # noqa: F401  (first: see its docstring)

# isort: split
import matplotlib.pyplot as plt

from rlfd_cli.files.atomic import atomic_path, output_folder
from rlfd_cli.files.identity import refuse_if_input
from rlfd_cli.files.session import SessionReader
from rlfd_cli.report.figures import label_plane, plot_demonstrations, plot_gmr_band
from rlfd_cli.report.schedule_figures import plot_sigma_and_stiffness


def save_figure(fig: plt.Figure, path: Path) -> Path:
    """Write a PNG atomically (temp file + rename) and close the figure."""
    try:
        with atomic_path(path) as temp:
            fig.savefig(temp, format="png", dpi=120)
    finally:
        plt.close(fig)
    return path


def write_session_figures(reader: SessionReader, folder: Path) -> list[Path]:
    """The PNGs of ``rlfd inspect --plot``; figures that need a model are skipped without."""
    refuse_if_input(folder)  # --plot naming the session itself (or a link to it): exit 2
    output_folder(folder)
    trials = reader.trials()
    model = reader.model() if reader.has_model() else None
    written = []
    fig, ax = plt.subplots(figsize=(8, 6))
    handles = plot_demonstrations(ax, trials, model.gmm if model else None)
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1), fontsize=7)
    fig.subplots_adjust(left=0.1, right=0.75, bottom=0.09, top=0.93)
    written.append(save_figure(fig, folder / "fig7c_demonstrations_gmm.png"))
    if model is not None:
        fig, ax = plt.subplots(figsize=(9, 5.5))
        handles = plot_gmr_band(ax, model.schedule, trials)
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1), fontsize=7)
        fig.subplots_adjust(left=0.08, right=0.76, bottom=0.1, top=0.93)
        label_plane(ax, None, (model.schedule, 3.0))  # the times, once the box is final
        written.append(save_figure(fig, folder / "fig8a_gmr_band.png"))
        fig, axes = plt.subplots(2, 2, figsize=(11, 6), sharex=True)
        # the axes' boxes first: the corner labels are placed by their size on the page
        fig.subplots_adjust(left=0.07, right=0.98, bottom=0.09, top=0.94, hspace=0.15,
                            wspace=0.25)
        for col, axis in enumerate(("t", "n")):
            name = {"t": "(b) Tangential", "n": "(c) Normal"}[axis]
            plot_sigma_and_stiffness(axes[0, col], axes[1, col], model.schedule, axis, name)
        written.append(save_figure(fig, folder / "fig8bc_sigma_stiffness.png"))
    return written
