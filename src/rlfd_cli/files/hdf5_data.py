"""Checksummed HDF5: every dataset rlfd writes carries ``sha256`` and ``units``, and every
group and dataset an ``attrs_sha256`` over its other attributes.

A dataset's checksum covers its dtype, its shape and its bytes in little-endian C order
(strings: their UTF-8 bytes), so a bit flipped in the data, or in the metadata that says how
to read it, is detected on read. The attribute seal covers every attribute's name and value,
so a flipped k_max or f_max is detected too.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

import h5py
import numpy as np
from numpy.typing import NDArray

from rlfd_cli.errors import IntegrityError

STRING = h5py.string_dtype("utf-8")
COMPRESS_FROM = 1024  # elements


SEAL = "attrs_sha256"


def array_digest(array: NDArray) -> str:
    """sha256 (hex) of a numeric array: its dtype and shape, then its little-endian C-order
    bytes."""
    array = np.asarray(array)
    canonical = np.ascontiguousarray(array, dtype=array.dtype.newbyteorder("<"))
    head = f"{canonical.dtype.str}|{canonical.shape}|".encode()
    return hashlib.sha256(head + canonical.tobytes()).hexdigest()


def _plain(value: Any) -> Any:
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    if hasattr(value, "tolist"):
        return value.tolist()
    return value


def attrs_digest(obj: h5py.HLObject) -> str:
    """sha256 (hex) of an object's attributes other than the seal itself (names, values and
    their types; floats exactly)."""
    return _digest_of(dict(obj.attrs.items()))


def _digest_of(raw: dict[str, Any]) -> str:
    """:func:`attrs_digest` of attributes already read (``raw``: name -> value as h5py
    reads it)."""
    items = sorted((key, type(value).__name__, _plain(value))
                   for key, value in raw.items() if key != SEAL)
    return hashlib.sha256(json.dumps(items, default=repr).encode("utf-8")).hexdigest()


def seal(obj: h5py.HLObject) -> None:
    """Store the attribute seal of ``obj`` (done for every object at each commit)."""
    obj.attrs[SEAL] = attrs_digest(obj)


def check_seal(obj: h5py.HLObject, file_name: str) -> dict[str, Any]:
    """Refuse an object whose attributes do not match their seal; return the attributes as
    read (name -> value as h5py reads it, the seal included), so that they are read once."""
    try:
        raw = dict(obj.attrs.items())
        actual = _digest_of(raw)
    except Exception as exc:  # damaged attribute storage
        raise IntegrityError(f"cannot read the attributes of {obj.name}: {exc}",
                             path=file_name) from None
    stored = raw.get(SEAL)
    if stored is None:
        raise IntegrityError(f"{obj.name} has no attribute checksum", path=file_name)
    if _as_str(stored) != actual:
        raise IntegrityError(f"checksum mismatch in the attributes of {obj.name}: metadata "
                             "is corrupt", path=file_name)
    return raw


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


def text_digest(text: str) -> str:
    """sha256 (hex) of a text's UTF-8 bytes."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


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
    if array_digest(array) != _as_str(expected):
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
    text = _as_str(value)
    if not isinstance(text, str):
        raise IntegrityError(f"{dataset.name} is not text", path=file_name)
    if text_digest(text) != _as_str(attrs.get("sha256", "")):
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


def _as_str(value: Any) -> Any:
    return value.decode("utf-8") if isinstance(value, bytes) else value


def attrs_dict(obj: h5py.HLObject, file_name: str = "",
               raw: dict[str, Any] | None = None) -> dict[str, Any]:
    """Attributes as plain Python values (JSON-encoded ones decoded; the seal left out).
    ``raw``: the attributes as :func:`check_seal` returned them (else they are read)."""
    out: dict[str, Any] = {}
    for key, value in (obj.attrs.items() if raw is None else raw.items()):
        if key == SEAL:
            continue
        value = _plain(value)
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
    value = _plain(obj.attrs[key])
    if isinstance(value, bool) and bool not in (kind if isinstance(kind, tuple) else (kind,)):
        value = None
    if not isinstance(value, kind):
        raise IntegrityError(f"attribute {key!r} of {obj.name} has the wrong type",
                             path=file_name)
    return value


def set_json_attr(obj: h5py.HLObject, key: str, value: Any) -> None:
    """Store a structured attribute as JSON text under ``<key>_json``."""
    obj.attrs[f"{key}_json"] = json.dumps(printable(value))
