"""Seals: the digest over each object's attributes, and resealing what a commit touched.

Every object rlfd writes (the root, each group, each dataset) carries ``attrs_sha256``: the
sha256 of its other attributes (names, types, exact values, as sorted JSON). A dataset's
``sha256`` attribute (its data digest, :func:`array_digest`, :func:`text_digest`) is one of
those attributes, so the seal covers the data too. With a seal key
(:mod:`rlfd_cli.files.seal_key`) the seal is an HMAC-SHA256 under that key instead, stored as
``hmac-sha256:<key id>:<hex>`` (docs/session-format.md says what each mode protects against).

Every group (the root too) also carries ``members_sha256``, the digest of its members' names
(:func:`members_digest`), written when it is sealed: being one of its attributes, it is
under the seal, so a trial, run, check or model deleted, renamed or added outside rlfd is
found (:func:`members_problem`: by verify, by the writers, and by the readers wherever they
list a group's members), as an edited attribute is.
"""

from __future__ import annotations

import hashlib
import hmac
import json
from pathlib import Path
from typing import Any

import h5py
import numpy as np
from numpy.typing import NDArray

from rlfd_cli.errors import IntegrityError
from rlfd_cli.files.seal_key import KEYED_PREFIX, SealKey, active_key

SEAL = "attrs_sha256"
#: A group's digest of its members' names (sealed with its other attributes).
MEMBERS = "members_sha256"


def array_digest(array: NDArray) -> str:
    """sha256 (hex) of a numeric array: its dtype and shape, then its little-endian C-order
    bytes."""
    array = np.asarray(array)
    canonical = np.ascontiguousarray(array, dtype=array.dtype.newbyteorder("<"))
    head = f"{canonical.dtype.str}|{canonical.shape}|".encode()
    return hashlib.sha256(head + canonical.tobytes()).hexdigest()


def text_digest(text: str) -> str:
    """sha256 (hex) of a text's UTF-8 bytes."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def plain(value: Any) -> Any:
    """An attribute value as a plain Python value (bytes decoded, arrays as lists)."""
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    if hasattr(value, "tolist"):
        return value.tolist()
    return value


def as_str(value: Any) -> Any:
    return value.decode("utf-8") if isinstance(value, bytes) else value


def _canonical(raw: dict[str, Any]) -> bytes:
    items = sorted((key, type(value).__name__, plain(value))
                   for key, value in raw.items() if key != SEAL)
    return json.dumps(items, default=repr).encode("utf-8")


def digest_of(raw: dict[str, Any], key: SealKey | None = None) -> str:
    """The seal of attributes already read (``raw``: name -> value as h5py reads it): plain
    sha256 hex, or with ``key`` ``hmac-sha256:<key id>:<hex>``."""
    body = _canonical(raw)
    if key is None:
        return hashlib.sha256(body).hexdigest()
    mac = hmac.new(key.secret, body, hashlib.sha256).hexdigest()
    return f"{KEYED_PREFIX}{key.key_id}:{mac}"


def members_digest(group: h5py.Group, plus: str | None = None) -> str:
    """sha256 (hex) of a group's member names as stored (bytes), sorted, one per line
    (``plus``: as if it also held that one)."""
    names = _member_names(group)
    if plus is not None:
        names.append(plus.encode("utf-8", "surrogateescape"))
    return hashlib.sha256(b"\n".join(sorted(names))).hexdigest()


def _member_names(group: h5py.Group) -> list[bytes]:
    """The names of a group's links, as stored (one C-level pass, no object opened)."""
    found: list[bytes] = []
    group.id.links.iterate(lambda name: found.append(name))
    return found


def _set_members(obj: h5py.HLObject) -> None:
    """Store a group's :func:`members_digest` (where it is not already right)."""
    if isinstance(obj, h5py.Group):
        digest = members_digest(obj)
        if as_str(obj.attrs.get(MEMBERS)) != digest:
            obj.attrs[MEMBERS] = digest


def members_problem(group: h5py.Group, raw: dict[str, Any] | None = None,
                    names: tuple[str, ...] = ()) -> str | None:
    """Why a group's members are not those it was sealed with (None: they are, or it was
    sealed before groups recorded their members). ``raw``: its attributes as
    :func:`check_seal` returned them (else read); the seal itself is checked there.
    ``names``: members it may hold, each named when it alone is missing."""
    stored = (dict(group.attrs.items()) if raw is None else raw).get(MEMBERS)
    if stored is None or hmac.compare_digest(str(plain(stored)), members_digest(group)):
        return None
    for name in names:
        deleted = None if name in group else deleted_member(group, name)
        if deleted:
            return deleted
    count = len(_member_names(group))
    return (f"{group.name} holds other members than it was sealed with ({count} now): a "
            "trial, run, check or model was deleted, renamed or added outside rlfd")


def deleted_member(group: h5py.Group, name: str) -> str | None:
    """Why ``group`` holding no ``name`` is wrong: it was sealed with exactly its members and
    ``name`` (None: it was not, or it records no members)."""
    stored = group.attrs.get(MEMBERS)
    if stored is None or not hmac.compare_digest(str(plain(stored)),
                                                 members_digest(group, plus=name)):
        return None
    where = group.name.rstrip("/")
    return f"{where}/{name} was deleted outside rlfd (the group was sealed with it)"


def attrs_digest(obj: h5py.HLObject) -> str:
    """The seal ``obj``'s attributes should carry, under this installation's key (if any)."""
    return digest_of(dict(obj.attrs.items()), active_key())


def seal(obj: h5py.HLObject) -> None:
    """Store the attribute seal of ``obj`` (done for every object a commit touches), a
    group's members digest first."""
    _set_members(obj)
    obj.attrs[SEAL] = attrs_digest(obj)


def seal_problem(raw: dict[str, Any], name: str) -> str | None:
    """Why the attributes ``raw`` of object ``name`` do not match their seal (None: they do).
    A keyed seal needs this installation's key; with a key, a plain seal is refused."""
    stored = raw.get(SEAL)
    if stored is None:
        return f"{name} has no attribute checksum"
    stored = str(plain(stored))
    key = active_key()
    if stored.startswith(KEYED_PREFIX):
        key_id = stored[len(KEYED_PREFIX):].split(":", 1)[0]
        if key is None:
            return (f"{name} is sealed with a key (id {key_id[:16]}) and this installation "
                    "has none: the seal cannot be checked (rlfd key init, or set "
                    "RLFD_SEAL_KEY_FILE to the key that sealed it)")
        if key_id != key.key_id:
            return (f"{name} is sealed with another key (id {key_id[:16]}, this "
                    f"installation's is {key.key_id[:16]}): resealed without this key")
    elif key is not None:
        return (f"{name} is sealed with plain sha256, not with this installation's key: "
                "resealed by someone without the key (or made before it: see rlfd key)")
    if not hmac.compare_digest(stored, digest_of(raw, key)):
        return f"checksum mismatch in the attributes of {name}: metadata is corrupt"
    return None


def check_seal(obj: h5py.HLObject, file_name: str) -> dict[str, Any]:
    """Refuse an object whose attributes do not match their seal; return the attributes as
    read (name -> value as h5py reads it, the seal included), so that they are read once."""
    try:
        raw = dict(obj.attrs.items())
    except Exception as exc:  # damaged attribute storage
        raise IntegrityError(f"cannot read the attributes of {obj.name}: {exc}",
                             path=file_name) from None
    problem = seal_problem(raw, obj.name)
    if problem:
        raise IntegrityError(problem, path=file_name)
    return raw


def seal_subtree(group: h5py.Group) -> None:
    """Seal ``group`` and everything below it (e.g. a model just written, before it is read
    back with every reader check)."""
    seal(group)
    group.visititems(lambda _, item: seal(item))


def seal_all(h5: h5py.File) -> None:
    """Seal the attributes of every object (the root, groups, datasets)."""
    seal_subtree(h5)


def object_addresses(h5: h5py.File) -> dict[str, int]:
    """Every object below the root by name (a hard link's path), with its address in the
    file: one C-level walk over the groups' link tables, which reads no object header."""
    found: dict[str, int] = {}
    hard = h5py.h5l.TYPE_HARD

    def visit(name: bytes, info: Any) -> None:
        if info.type == hard:  # for other links, info.u is not an address
            found[name.decode("utf-8", "surrogateescape")] = int(info.u)

    h5.id.links.visit(visit, info=True)
    return found


def changed_names(before: dict[str, int], after: dict[str, int]) -> set[str]:
    """Names of the objects a change created or moved (a name whose address is new), from
    :func:`object_addresses` of the copy before and after the change."""
    return {name for name, addr in after.items() if before.get(name) != addr}


def seal_changed(h5: h5py.File, before: dict[str, int] | None = None,
                 original: Path | None = None, *,
                 after: dict[str, int] | None = None) -> int:
    """Seal what a change touched before it is committed; return the number of seals
    written. ``before`` is :func:`object_addresses` of the copy before the change (None:
    check every object, as :func:`seal_all` does, writing only seals that are wrong).
    ``original``, the session the copy was made from: an object that was already committed
    and whose seal is now wrong is checked there first, so a commit never reseals an object
    whose attributes were damaged before it (it would hide the damage). ``after``:
    :func:`object_addresses` of the copy now, when the caller has it.

    A session is append-only (docs/session-format.md, writing rules): committed objects are
    never deleted or edited, except that a group's counters (``last_run``, ...) advance when
    a member is added to it, and the root's and ``/audit``'s attributes change with every
    audit entry. So the objects whose attributes a change can alter are the objects it
    created or moved (a name whose address is new), the groups above them, the root and
    ``/audit``: only these are resealed (a seal already right is not written again), and a
    commit costs what it adds, not a walk of every attribute in the session."""
    written = 0
    committed = {addr: name for name, addr in (before or {}).items()}
    source: h5py.File | None = None

    def reseal(item: Any, old_name: str | None = None) -> None:
        """``old_name``: the object's name in ``original`` when it was committed there."""
        nonlocal written, source
        _set_members(item)
        digest = attrs_digest(item)
        if as_str(item.attrs.get(SEAL)) == digest:
            return
        if original is not None and old_name is not None:
            if source is None:
                source = h5py.File(original, "r", locking=False)
            check_seal(source[old_name], str(original))  # damaged before this change: refuse
        item.attrs[SEAL] = digest
        written += 1

    try:
        if before is None:
            reseal(h5)
            h5.visititems(lambda _, item: reseal(item))
            return written
        after = object_addresses(h5) if after is None else after
        touched = changed_names(before, after)
        parents = {name.rsplit("/", k)[0] for name in touched
                   for k in range(1, name.count("/") + 1)}
        for name in sorted(touched | parents | ({"audit"} & after.keys())):
            reseal(h5[name], committed.get(after[name]))
        reseal(h5, "/")
        return written
    finally:
        if source is not None:
            source.close()
