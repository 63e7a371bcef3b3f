"""The installation's seal key (optional): HMAC-SHA256 seals that only its holder can make.

The key file holds 32 random bytes as 64 hex digits and one newline. It lives at
``$RLFD_SEAL_KEY_FILE`` when that is set, else ``$XDG_CONFIG_HOME/rlfd/seal.key`` (default
``~/.config/rlfd/seal.key``). ``rlfd key init`` creates it with mode 0600 (its folder 0700);
a key file that others can read or write (any group or other permission bit), that is not a
regular file, or that does not hold a key is refused (exit 2) rather than used, since a key
others can read protects nothing. Without a key file every seal is plain sha256 (today's
behaviour).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import secrets
import stat
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from rlfd_cli.errors import InputError, StorageError

ENV = "RLFD_SEAL_KEY_FILE"
KEYED_PREFIX = "hmac-sha256:"
KEY_BYTES = 32


@dataclass(frozen=True)
class SealKey:
    """A seal key: the secret bytes and its public id (sha256 of the secret, hex, 16)."""

    secret: bytes
    key_id: str
    path: str


def key_path() -> Path:
    """Where this installation's key file is (it need not exist)."""
    given = os.environ.get(ENV)
    if given:
        return Path(given)
    config = os.environ.get("XDG_CONFIG_HOME")
    if not config:
        try:
            config = str(Path.home() / ".config")
        except (RuntimeError, KeyError):  # no home folder known: the key must be named
            return Path("/nonexistent/rlfd-seal-key (set RLFD_SEAL_KEY_FILE)")
    return Path(config) / "rlfd" / "seal.key"


_CACHE: dict[tuple, SealKey] = {}
#: Set inside :func:`plain_seals` (rlfd key seal checks a session's plain seals first).
_PLAIN = [False]


@contextlib.contextmanager
def plain_seals() -> Iterator[None]:
    """Within the block, seals are made and checked as plain sha256 whatever key exists."""
    _PLAIN[0] = True
    try:
        yield
    finally:
        _PLAIN[0] = False


def active_key() -> SealKey | None:
    """The installation's key, or None when there is no key file. A key file that others
    may read or write, or that holds no key, is refused (InputError naming it)."""
    if _PLAIN[0]:
        return None
    path = key_path()
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise InputError(f"cannot read the seal key file: {exc.strerror}", path=path) from None
    ident = (str(path), st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_mode)
    found = _CACHE.get(ident)
    if found is not None:
        return found
    if not stat.S_ISREG(st.st_mode):
        raise InputError("the seal key file is not a regular file", path=path)
    if st.st_mode & 0o077:
        who = " and ".join(w for w, bits in (("its group", 0o070), ("others", 0o007))
                           if st.st_mode & bits)
        raise InputError(f"the seal key file has mode {stat.S_IMODE(st.st_mode):04o}: {who} "
                         "may read or change it, so it is not used; make it 0600 "
                         f"(chmod 600 {path})", path=path)
    try:
        text = path.read_text(encoding="ascii").strip()
        secret = bytes.fromhex(text)
    except (OSError, UnicodeDecodeError, ValueError):
        raise InputError("the seal key file does not hold a key (64 hex digits): create "
                         "one with rlfd key init", path=path) from None
    if len(secret) != KEY_BYTES:
        raise InputError("the seal key file does not hold a key (64 hex digits): create "
                         "one with rlfd key init", path=path)
    key = SealKey(secret, hashlib.sha256(secret).hexdigest()[:16], str(path))
    _CACHE.clear()
    _CACHE[ident] = key
    return key


def create_key() -> SealKey:
    """Create a new key file (mode 0600, its folder 0700 when created); an existing key is
    never replaced (exit 2: sessions sealed with it could no longer be checked)."""
    path = key_path()
    if path.exists() or path.is_symlink():
        raise InputError("a seal key file already exists; it is never replaced (sessions "
                         "sealed with it could no longer be checked)", path=path)
    try:
        path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600)
        try:
            os.write(fd, (secrets.token_bytes(KEY_BYTES).hex() + "\n").encode("ascii"))
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError as exc:
        raise StorageError(f"cannot create the seal key file: {exc.strerror}",
                           path=path) from None
    key = active_key()
    if key is None:
        raise StorageError("the seal key file vanished as it was created", path=path)
    return key
