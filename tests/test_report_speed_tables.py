"""A table's cells share one clip path (the table axes' patch, which each axes text would
get a copy of) and, like every axes text, are not clipped when drawn."""

from __future__ import annotations

from rlfd_cli.report import mpl_setup  # noqa: F401  (as the report modules import it)

# isort: split
import matplotlib.pyplot as plt

from rlfd_cli.report.tables import draw_table


def test_cells_share_the_axes_clip_path_and_are_not_clipped() -> None:
    fig = plt.figure(figsize=(8, 4))
    try:
        draw_table(fig, 0.05, 0.9, 0.9, ["A", "B"], [["1", "2"], ["3", "4"]], [1, 1])
        (ax,) = fig.axes
        clips = {id(t._clippath) for t in ax.texts}
        assert len(ax.texts) == 6 and len(clips) == 1
        (clip,) = {t._clippath for t in ax.texts}
        assert clip._patch is ax.patch  # what Axes.text would have clipped each one to
        assert not any(t.get_clip_on() for t in ax.texts)
    finally:
        plt.close(fig)
