"""Checksummed HDF5 datasets and attributes: every dataset rlfd writes carries ``sha256``
and ``units``; every object is sealed (:mod:`rlfd_cli.files.sealing`).

A dataset's checksum covers its dtype, its shape and its bytes in little-endian C order
(strings: their UTF-8 bytes), so a bit flipped in the data, or in the metadata that says how
to read it, is detected on read. The attribute seal covers every attribute's name and value,
so a flipped k_max or f_max is detected too.
"""

from __future__ import annotations

import json
from typing import Any

import h5py
import numpy as np
from numpy.typing import NDArray

from rlfd_cli.errors import IntegrityError
from rlfd_cli.files.sealing import (
    MEMBERS,
    SEAL,
    array_digest,
    as_str,
    check_seal,
    plain,
    text_digest,
)

STRING = h5py.string_dtype("utf-8")
COMPRESS_FROM = 1024  # elements


def printable(value: Any) -> Any:
    """``value`` with every string made storable as UTF-8: bytes that are not UTF-8 (file
    names on POSIX, kept by Python as surrogates) become ``\\xNN`` escapes. Lists, tuples and
    dicts are converted throughout."""
    if isinstance(value, str):
        try:
            value.encode("utf-8")
            return value
        except UnicodeEncodeError:
            return value.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")
    if isinstance(value, list | tuple):
        return [printable(v) for v in value]
    if isinstance(value, dict):
        return {printable(k): printable(v) for k, v in value.items()}
    return value


def write_array(group: h5py.Group, name: str, data: Any, units: str, **attrs: Any) -> None:
    """Create ``group[name]`` from ``data`` (float64 unless integer/bool) with checksum."""
    array = np.asarray(data)
    if array.dtype.kind not in "iub":
        array = array.astype(np.float64)
    # Trajectories compress ~2-3x with shuffle + gzip; tiny arrays are not worth a chunk.
    packed = {"compression": "gzip", "compression_opts": 4, "shuffle": True} \
        if array.size >= COMPRESS_FROM else {}
    dataset = group.create_dataset(name, data=array, **packed)
    dataset.attrs["units"] = units
    dataset.attrs["sha256"] = array_digest(array)
    for key, value in attrs.items():
        dataset.attrs[key] = value


def write_text(group: h5py.Group, name: str, text: str, **attrs: Any) -> None:
    """Create a scalar UTF-8 string dataset with checksum."""
    text = printable(text)
    dataset = group.create_dataset(name, data=text, dtype=STRING)
    dataset.attrs["sha256"] = text_digest(text)
    for key, value in attrs.items():
        dataset.attrs[key] = value


def _dataset(group: h5py.Group, name: str,
             file_name: str) -> tuple[h5py.Dataset, dict[str, Any]]:
    try:
        item = group[name]
    except KeyError:
        raise IntegrityError(f"missing dataset {group.name}/{name}", path=file_name) from None
    except Exception as exc:  # h5py raises various errors on damaged structure
        raise IntegrityError(f"cannot read {group.name}/{name}: {exc}", path=file_name) from None
    if not isinstance(item, h5py.Dataset):
        raise IntegrityError(f"{item.name} is not a dataset", path=file_name)
    return item, check_seal(item, file_name)


def read_array(group: h5py.Group, name: str, file_name: str, *, shape_tail: tuple = (),
               ndim: int | None = None) -> NDArray:
    """Read and verify a numeric dataset; optionally check its trailing shape and rank."""
    dataset, attrs = _dataset(group, name, file_name)
    if dataset.dtype.kind not in "fiub":
        raise IntegrityError(f"{dataset.name} has dtype {dataset.dtype}, expected real numbers",
                             path=file_name)
    try:
        array = dataset[()]
    except Exception as exc:
        raise IntegrityError(f"cannot read {dataset.name}: {exc}", path=file_name) from None
    expected = attrs.get("sha256")
    if expected is None:
        raise IntegrityError(f"{dataset.name} has no checksum", path=file_name)
    if array_digest(array) != as_str(expected):
        raise IntegrityError(f"checksum mismatch in {dataset.name}: data is corrupt",
                             path=file_name)
    if ndim is not None and array.ndim != ndim:
        raise IntegrityError(f"{dataset.name} has shape {array.shape}, expected {ndim} dims",
                             path=file_name)
    if shape_tail and tuple(array.shape[-len(shape_tail):]) != shape_tail:
        raise IntegrityError(
            f"{dataset.name} has shape {array.shape}, expected (..., "
            f"{', '.join(map(str, shape_tail))})", path=file_name)
    return array


def read_text(group: h5py.Group, name: str, file_name: str) -> str:
    """Read and verify a scalar string dataset."""
    dataset, attrs = _dataset(group, name, file_name)
    if dataset.dtype.kind != "O" or dataset.shape != ():
        raise IntegrityError(f"{dataset.name} has dtype {dataset.dtype} and shape "
                             f"{dataset.shape}, expected one text string", path=file_name)
    try:
        value = dataset[()]
    except Exception as exc:
        raise IntegrityError(f"cannot read {dataset.name}: {exc}", path=file_name) from None
    text = as_str(value)
    if not isinstance(text, str):
        raise IntegrityError(f"{dataset.name} is not text", path=file_name)
    if text_digest(text) != as_str(attrs.get("sha256", "")):
        raise IntegrityError(f"checksum mismatch in {dataset.name}: data is corrupt",
                             path=file_name)
    return text


def check_object(item: h5py.HLObject, file_name: str, *, seal_only: bool = False) -> None:
    """Check one object as verify does: a group's seal, or a dataset's seal and checksum
    (``seal_only``: its seal alone, e.g. a dataset whose reader checks the rest)."""
    if seal_only or not isinstance(item, h5py.Dataset):
        check_seal(item, file_name)
        return
    base = item.name.rsplit("/", 1)[-1]
    read = read_array if item.dtype.kind in "fiub" else read_text
    read(item.parent, base, file_name)


def attrs_dict(obj: h5py.HLObject, file_name: str = "",
               raw: dict[str, Any] | None = None) -> dict[str, Any]:
    """Attributes as plain Python values (JSON-encoded ones decoded; the seal and a group's
    members digest left out).
    ``raw``: the attributes as :func:`check_seal` returned them (else they are read)."""
    out: dict[str, Any] = {}
    for key, value in (obj.attrs.items() if raw is None else raw.items()):
        if key in (SEAL, MEMBERS):
            continue
        value = plain(value)
        if key.endswith("_json") and isinstance(value, str):
            try:
                key, value = key[: -len("_json")], json.loads(value)
            except json.JSONDecodeError:
                raise IntegrityError(f"attribute {key} of {obj.name} is not JSON",
                                     path=file_name or None) from None
        out[key] = value
    return out


def require_attr(obj: h5py.HLObject, key: str, kind: type | tuple[type, ...],
                 file_name: str) -> Any:
    """An attribute that must exist and have a plain type (e.g. ``(int, float)``)."""
    if key not in obj.attrs:
        raise IntegrityError(f"{obj.name} has no attribute {key!r}", path=file_name)
    value = plain(obj.attrs[key])
    if isinstance(value, bool) and bool not in (kind if isinstance(kind, tuple) else (kind,)):
        value = None
    if not isinstance(value, kind):
        raise IntegrityError(f"attribute {key!r} of {obj.name} has the wrong type",
                             path=file_name)
    return value


def set_json_attr(obj: h5py.HLObject, key: str, value: Any) -> None:
    """Store a structured attribute as JSON text under ``<key>_json``."""
    obj.attrs[f"{key}_json"] = json.dumps(printable(value))


def set_attr(obj: h5py.HLObject, key: str, value: Any) -> None:
    """Store an attribute: dicts, lists and None as JSON under ``<key>_json``, anything else
    as itself (strings made storable as UTF-8)."""
    if isinstance(value, dict | list) or value is None:
        set_json_attr(obj, key, value)
    else:
        obj.attrs[key] = printable(value)
