"""Report speed-ups that must not change what is read or checked: each group's seal checked
once per reader (and still checked), stored snapshots validated once per process (never a
failing one), the history row from trials already read, the batch's largest-first order,
shapes added without growing data limits, and matplotlib without its set() docstrings."""

from __future__ import annotations

import collections
import inspect
import os
from pathlib import Path

import h5py
import numpy as np
import pytest

from rlfd_cli.errors import InputError, IntegrityError
from rlfd_cli.files import sealing
from rlfd_cli.files import session as session_module
from rlfd_cli.files.session import read_session
from rlfd_cli.files.spec import UNASSISTED
from rlfd_cli.files.task import task_from_text
from rlfd_cli.files.yaml_input import validate_text
from rlfd_cli.report import mpl_setup  # noqa: F401  (as the report modules import it)

ROOT = Path(__file__).resolve().parents[1]


def test_each_group_seal_is_checked_once_per_report(sample_session: Path, monkeypatch) -> None:
    from rlfd_cli.workflow.reporting import session_report

    checked: collections.Counter[str] = collections.Counter()
    real = sealing.check_seal

    def counting(obj, file_name):
        if isinstance(obj, h5py.Group):
            checked[obj.name] += 1
        return real(obj, file_name)

    monkeypatch.setattr(session_module, "check_seal", counting)
    session_report(sample_session, None, with_progress=True)
    with h5py.File(sample_session, "r") as h5:
        groups = {f"/{name}" for name, item in h5.items() if isinstance(item, h5py.Group)}
        trials = {item.name for kind in ("demonstrations", "unassisted", "assistance")
                  for item in h5[kind].values()}
    read = set(checked)
    assert trials <= read  # every trial and run group had its seal checked ...
    assert groups - {"/audit", "/model_history"} <= read
    assert max(checked.values()) == 1, checked.most_common(3)  # ... once


@pytest.mark.parametrize("where", ["unassisted/alone_002", "assistance/run_001", "model/gmm"])
def test_a_changed_group_attribute_is_still_refused(sample_session: Path, where: str) -> None:
    """The seal check is not skipped because a reader keeps what it read: an attribute
    changed without resealing is refused, whatever was read before it."""
    from rlfd_cli.workflow.reporting import session_report

    with h5py.File(sample_session, "r+") as h5:
        h5[where].attrs["tampered"] = 1  # not resealed
    with pytest.raises(IntegrityError, match="checksum mismatch in the attributes of "
                                             f"/{where}"):
        session_report(sample_session, None)


def test_a_reader_returns_fresh_attribute_dicts(sample_session: Path) -> None:
    with read_session(sample_session) as reader:
        first = reader.group_attrs("unassisted/alone_001")
        first["success"] = "changed by the caller"
        again = reader.group_attrs("unassisted/alone_001")
        assert again["success"] != "changed by the caller"
        root = reader.attrs
        root["session_id"] = "x"
        assert reader.attrs["session_id"] != "x"


def test_history_row_from_trials_already_read_equals_reading_them(sample_session: Path) -> None:
    from rlfd_cli.workflow.history import entry_of

    with read_session(sample_session) as reader:
        alone = reader.trials(UNASSISTED)
        assert alone  # the sample has trials alone
        assert entry_of(sample_session, reader, [], None, alone) == entry_of(sample_session,
                                                                           reader, [])


def test_a_snapshot_is_validated_once_and_a_failing_one_never_kept() -> None:
    text = (ROOT / "sample_data" / "task_two_gaps.yaml").read_text()
    a = task_from_text(text, "one.h5:/task/yaml")
    b = task_from_text(text, "other.h5:/demonstrations/demo_001/task_yaml")
    assert a is b and a == task_from_text(text + "\n", "x")  # same task, one validation
    bad = text.replace("task_id:", "task_idd:", 1)
    for source in ("first.h5:/task/yaml", "second.h5:/task/yaml"):
        with pytest.raises(InputError, match=source.replace(".", r"\.")):
            task_from_text(bad, source)  # each failure names its own source


def test_snapshot_cache_keeps_only_frozen_models() -> None:
    from pydantic import BaseModel

    class Loose(BaseModel):
        value: int

    first = validate_text(Loose, "value: 3\n", "a.yaml", what="test")
    assert validate_text(Loose, "value: 3\n", "a.yaml", what="test") is not first


def test_largest_sessions_first_and_ties_in_input_order(tmp_path: Path) -> None:
    from rlfd_cli.report.cohort import largest_first

    sizes = [5, 50, 5, 500, 0]
    paths = []
    for i, size in enumerate(sizes):
        path = tmp_path / f"s{i}.h5"
        path.write_bytes(b"x" * size)
        paths.append(path)
    paths.append(tmp_path / "missing.h5")
    assert largest_first(paths) == [3, 1, 0, 2, 4, 5]


def test_shapes_drawn_as_add_patch_draws_them_without_growing_limits() -> None:
    import matplotlib.pyplot as plt
    from matplotlib.patches import Ellipse, Polygon

    from rlfd_cli.report.figures import add_shape

    def draw(add) -> tuple[np.ndarray, np.ndarray]:
        fig, ax = plt.subplots(figsize=(3, 2), dpi=80)
        ax.plot([0, 1], [0, 1])
        add(ax, Polygon([[0.2, 0.2], [3.0, 0.5], [0.5, 0.9]], closed=True, color="tab:blue",
                        alpha=0.3, lw=0))
        add(ax, Ellipse((0.5, 0.5), 0.4, 0.2, angle=30, facecolor="none", edgecolor="k"))
        limits = np.array(ax.dataLim.bounds)
        ax.set_xlim(-0.1, 1.2)
        ax.set_ylim(-0.1, 1.1)
        fig.canvas.draw()
        image = np.asarray(fig.canvas.buffer_rgba()).copy()
        plt.close(fig)
        return image, limits

    shown, limits = draw(add_shape)
    expected, grown = draw(lambda ax, patch: ax.add_patch(patch))
    assert np.array_equal(shown, expected)
    assert np.allclose(limits, [0, 0, 1, 1]) and grown[2] > 2.5  # only add_patch grew them


def test_artists_keep_their_set_signature_without_the_docstrings() -> None:
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    parameters = inspect.signature(Line2D.set).parameters
    assert {"linewidth", "color", "alpha", "zorder"} <= set(parameters)
    fig, ax = plt.subplots()
    (line,) = ax.plot([0, 1], [0, 1])
    line.set(linewidth=3, color="red")
    assert line.get_linewidth() == 3 and line.get_color() == "red"
    plt.close(fig)


def test_trajectory_metrics_compute_the_speed_once_with_the_same_results(monkeypatch) -> None:
    """movement time and the reaching measures, given the speed trajectory_metrics computed,
    equal the same functions computing it themselves (on reaches with pauses and wiggles).
    (The tremor-free speed the movement's end also reads is another speed, of the low-passed
    positions: metrics.segment.tremor_free_speed.)"""
    import rlfd_cli.metrics as metrics
    from rlfd_cli.metrics import core, reaching, segment

    rng = np.random.default_rng(7)
    for _ in range(20):
        n = int(rng.integers(50, 400))
        t = np.cumsum(rng.uniform(0.5e-3, 2e-3, n))
        x = np.cumsum(rng.normal(0.0, 1e-3, (n, 2)) + rng.uniform(0, 2e-3, 2), axis=0)
        x[n // 3:n // 2] = x[n // 3]  # a pause
        goal = x[-1] + rng.normal(0, 0.01, 2)
        own = {"movement_time_s": segment.movement_time(t - t[0], x, goal=goal),
               **reaching.reaching_measures(t - t[0], x, goal)._asdict()}
        calls = []
        real = core.speed_profile

        def counted(*args, real=real, calls=calls):
            calls.append(1)
            return real(*args)

        for module in (core, reaching, metrics):
            monkeypatch.setattr(module, "speed_profile", counted)
        got = metrics.trajectory_metrics(t - t[0], x, start=x[0], goal=goal)
        monkeypatch.undo()
        assert len(calls) == 1
        assert {k: got[k] for k in own} == own


def test_report_start_up_does_not_build_the_set_docstrings() -> None:
    """In a fresh interpreter (a real process: matplotlib must not be imported yet), the
    report modules import matplotlib without listing every property in set()'s docstring."""
    import subprocess
    import sys

    code = ("import rlfd_cli.report.pdf, matplotlib.lines as L; "
            "print(len(L.Line2D.set.__doc__), 'dash_capstyle' in L.Line2D.set.__doc__)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True, env={**os.environ, "MPLBACKEND": "Agg"})
    size, lists_properties = done.stdout.split()
    assert int(size) < 1000 and lists_properties == "False", done.stdout
