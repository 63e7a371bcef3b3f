"""``/<model>/adaptation``: what ``rlfd adapt`` changed in a model and why (its layout is
:data:`rlfd_cli.files.spec.ADAPTATION_GROUP`)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import h5py
import numpy as np

from rlfd_cli.errors import IntegrityError
from rlfd_cli.files.hdf5_data import attrs_dict, read_array, write_array
from rlfd_cli.files.sealing import check_seal
from rlfd_cli.files.session import SessionReader
from rlfd_cli.files.spec import ADAPTATION, ADAPTATION_GROUP

#: The arrays an adaptation record must hold, finite.
REQUIRED = ("k_t_learnt", "k_n_learnt", "scale_t", "scale_n", "window_centre_s")


@dataclass(frozen=True)
class StoredAdaptation:
    """/model/adaptation as read: arrays by name and attributes."""

    arrays: dict[str, np.ndarray]
    attrs: dict[str, Any]


def read_adaptation(reader: SessionReader, where: str = "model") -> StoredAdaptation | None:
    """The adaptation record of a stored model, or None for a model as fitted."""
    name = f"{where}/{ADAPTATION}"
    if name not in reader.h5:
        return None
    group = reader.h5[name]
    check_seal(group, reader.path)
    arrays = {key: read_array(group, key, reader.path, ndim=1) for key in group}
    for key in REQUIRED:
        if key not in arrays or not np.isfinite(arrays[key]).all():
            raise IntegrityError(f"/{name}/{key} is missing or not finite", path=reader.path)
    return StoredAdaptation(arrays, attrs_dict(group, reader.path))


def write_adaptation(h5: h5py.File, arrays: dict[str, np.ndarray], attrs: dict[str, Any],
                     runs: list[str], law: dict[str, Any]) -> None:
    """Store /model/adaptation: ``arrays`` by the spec's dataset names (NaN stored as -1:
    no run reached that stretch), ``attrs`` as they are, the runs used and the law."""
    group = h5["model"].create_group(ADAPTATION)
    for data in ADAPTATION_GROUP.data:
        write_array(group, data.name, np.nan_to_num(arrays[data.name], nan=-1.0), data.units)
    for key, value in attrs.items():
        group.attrs[key] = value
    group.attrs["runs_json"] = json.dumps(runs)
    group.attrs["law_json"] = json.dumps(law)
    group.attrs["units_json"] = json.dumps({"window_centre_s": "s", "k_t_learnt": "N/m",
                                            "k_n_learnt": "N/m", "k_floor_n_per_m": "N/m",
                                            "z_t": "1 (|error| / 3 sigma; -1: no data)"})
