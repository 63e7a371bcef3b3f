"""Issue 20 item 1: verify is driven by the layout table too. Every dataset the table lists is
checked, from its metadata, against the rank, fixed trailing sizes and kind (text or numbers)
the table documents; a dataset the table does not list is allowed (a newer writer may add
some). The readers' checks caught a wrong shape only for what the commands read; the rest (a
check's per-run arrays, the warps, the adaptation record) were checksummed and never shaped."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from rlfd_cli.files import layout_match, spec
from rlfd_cli.files.hdf5_data import STRING
from rlfd_cli.files.sealing import array_digest, seal
from rlfd_cli.files.session import read_session
from rlfd_cli.files.verification import verify_session

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "session.h5"


def _documented_shape(data: spec.Data) -> tuple[int, ...]:
    """A shape the entry documents: its free sizes 4, its fixed trailing sizes as given."""
    free = data.rank - len(data.tail)
    return (4,) * free + data.tail


ENTRIES = [(g.key, d) for g in spec.GROUPS for d in g.data]


@pytest.mark.parametrize("group, data", ENTRIES, ids=[f"{g}/{d.name}" for g, d in ENTRIES])
def test_each_entry_accepts_what_it_documents_and_nothing_else(group, data):
    if data.text:
        assert layout_match.data_problem(data, (), "O") is None
        assert "text scalar" in (layout_match.data_problem(data, (3,), "O") or "")
        assert "text scalar" in (layout_match.data_problem(data, (), "f") or "")
        return
    shape = _documented_shape(data)
    assert layout_match.data_problem(data, shape, "f") is None
    assert layout_match.data_problem(data, shape, "i") is None
    assert "should have shape" in (layout_match.data_problem(data, (*shape, 1), "f") or "")
    if shape:
        assert "should have shape" in (layout_match.data_problem(data, shape[:-1], "f") or "")
    if data.tail:
        wrong = (*shape[:-1], data.tail[-1] + 1)
        assert "should have shape" in (layout_match.data_problem(data, wrong, "f") or "")
    assert "should be numbers" in (layout_match.data_problem(data, shape, "O") or "")
    assert "should be numbers" in (layout_match.data_problem(data, None, "f") or "")


def test_documented_ranks_read_from_the_shape_text():
    by_name = {d.name: d for d in spec.RUN.data}
    assert by_name["position"].rank == 2 and by_name["t"].rank == 1
    assert spec.TPGMM_GROUP.dataset("covariances").rank == 4
    assert spec.PROFILE.dataset("yaml").rank == 0


@pytest.mark.parametrize("path, name", [
    ("demonstrations/demo_001/position", "position"),
    ("unassisted/alone_012/t", "t"),
    ("demonstrations/trial_001/force", "force"),
    ("assistance/run_007/phase", "phase"),
    ("model/schedule/sigma", "sigma"),
    ("model_history/fit_003/gmm/means", "means"),
    ("model/tpgmm/means", "means"),
    ("layouts/layout_002/schedule/k_n", "k_n"),
    ("checks/check_004/clearance", "clearance"),
    ("model/warps/demo_003", "<trial>"),
    ("simulated_patient/state_12", "state_<n>"),
    ("model/profile/yaml", "yaml"),
])
def test_paths_find_their_entry(path, name):
    entry = layout_match.dataset_entry(path)
    assert entry is not None and entry.name == name
    assert layout_match.dataset_entry(f"{path}/extra") is None


def test_unlisted_paths_have_no_entry():
    for path in ("audit", "notes/n1", "model/something_new", "assistance/run_001/new_series",
                 "assistancex/run_001/t", "model_history/fit_x/gmm/means"):
        assert layout_match.dataset_entry(path) is None, path


def _replace(h5: h5py.File, name: str, array: np.ndarray) -> None:
    """Replace dataset ``name`` by ``array`` with a valid checksum, and reseal everything, as
    a writer that follows the format but not the layout would."""
    old = h5[name]
    attrs = dict(old.attrs)
    parent, base = old.parent, name.rsplit("/", 1)[-1]
    del parent[base]
    if array.dtype.kind == "O":
        new = parent.create_dataset(base, data=array, dtype=STRING)
    else:
        new = parent.create_dataset(base, data=array)
    new.attrs["units"] = attrs.get("units", "")
    new.attrs["sha256"] = array_digest(np.asarray(array))
    seal(h5)
    h5.visititems(lambda _, item: seal(item))


@pytest.fixture(scope="module")
def sample_copy(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("layout") / "s.h5"
    shutil.copyfile(SAMPLE, path)
    return path


def test_the_sample_session_agrees_with_the_table(sample_copy):
    with h5py.File(sample_copy, "r") as h5:
        listed: list[str] = []

        def visit(name, item):
            if isinstance(item, h5py.Dataset) and layout_match.dataset_entry(name) is not None:
                listed.append(name)
                assert layout_match.layout_problem(name, item.shape, item.dtype.kind) is None, name
        h5.visititems(visit)
    assert len(listed) >= 60


@pytest.mark.parametrize("name, make, by_table", [
    ("model/warps/demo_001", lambda a: a[:, :1], True),  # no reader shapes it
    ("demonstrations/demo_002/position", lambda a: a.reshape(-1), False),  # its reader does
    ("model/schedule/sigma", lambda a: a[:, :, 0], False),
    ("model/gmm/means", lambda a: np.concatenate([a, a[:, :1]], axis=1), False),
    ("assistance/run_001/k_t", lambda a: a[:, None], True),  # its reader does not
    ("profile/yaml", lambda a: np.arange(3.0), False),
])
def test_verify_names_a_dataset_whose_shape_disagrees(tmp_path, sample_copy, name, make,
                                                      by_table):
    path = tmp_path / "s.h5"
    shutil.copyfile(sample_copy, path)
    with h5py.File(path, "r+") as h5:
        _replace(h5, name, np.asarray(make(h5[name][()])))
    with read_session(path, structure=False) as reader:
        problems = verify_session(reader)
    assert any(f"/{name}" in p for p in problems), problems
    wanted = re.compile(rf"/{re.escape(name)} should (have shape|be)")
    assert any(wanted.search(p) for p in problems) is by_table, problems
