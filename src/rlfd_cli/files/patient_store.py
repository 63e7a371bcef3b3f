"""``/simulated_patient/state_<n>``: the learning patient's state, one JSON text per
``rlfd practise`` (the newest is the patient's current state)."""

from __future__ import annotations

import json
from typing import Any

import h5py

from rlfd_cli.errors import IntegrityError
from rlfd_cli.files.hdf5_data import read_text, write_text
from rlfd_cli.files.naming import next_name, numbered_names
from rlfd_cli.files.sealing import check_seal
from rlfd_cli.files.session import SessionReader
from rlfd_cli.files.spec import SIMULATED_PATIENT


def latest_state(reader: SessionReader) -> tuple[dict[str, Any], dict[str, Any]] | None:
    """(state JSON, parameters JSON) of the newest /simulated_patient/state_<n>, or None."""
    h5, path = reader.h5, reader.path
    if SIMULATED_PATIENT not in h5:
        return None
    group = h5[SIMULATED_PATIENT]
    check_seal(group, path)
    names = numbered_names(group, "state")
    if not names:
        return None
    try:
        doc = json.loads(read_text(group, names[-1], path))
        return doc["after"], doc["parameters"]
    except (ValueError, KeyError, TypeError):
        raise IntegrityError(f"/{SIMULATED_PATIENT}/{names[-1]} is not a learning-patient "
                             "state", path=path) from None


def add_state(h5: h5py.File, doc: dict[str, Any]) -> str:
    """Append the state document ``doc`` as the next state_<n>; returns its name."""
    group = h5.require_group(SIMULATED_PATIENT)
    name = next_name(group, "state")
    write_text(group, name, json.dumps(doc))
    return name
