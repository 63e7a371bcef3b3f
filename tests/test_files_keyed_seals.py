"""Keyed seals (issue 19 item 3): with this installation's key every seal is HMAC-SHA256
under it, and a session resealed by anyone without the key (plain sha256, or another key)
fails verification, exit 4 naming the object; without a key, plain seals as before."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import stat
from pathlib import Path

import h5py
import pytest

from conftest import run_cli
from rlfd_cli.errors import ExitCode
from rlfd_cli.files.seal_key import ENV, SealKey
from rlfd_cli.files.sealing import SEAL, array_digest, digest_of

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "session.h5"


@pytest.fixture
def key_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A key created with rlfd key init, at a path named by RLFD_SEAL_KEY_FILE."""
    path = tmp_path / "config" / "rlfd" / "seal.key"
    monkeypatch.setenv(ENV, str(path))
    done = run_cli("key", "init", "--json")
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["key_file"] == str(path)
    return path


@pytest.fixture
def keyed(key_file: Path, tmp_path: Path) -> Path:
    """The sample session, brought under the key with rlfd key seal."""
    session = tmp_path / "s.h5"
    shutil.copyfile(SAMPLE, session)
    done = run_cli("key", "seal", session)
    assert done.returncode == 0, done.stderr
    return session


def _verify(session: Path):
    return run_cli("inspect", session, "--verify")


def test_key_init_makes_a_private_key_and_never_replaces_it(key_file: Path) -> None:
    assert stat.S_IMODE(key_file.stat().st_mode) == 0o600
    assert len(bytes.fromhex(key_file.read_text().strip())) == 32
    before = key_file.read_bytes()
    again = run_cli("key", "init")
    assert again.returncode == ExitCode.INVALID_INPUT and "never replaced" in again.stderr
    assert key_file.read_bytes() == before


def test_a_keyed_session_verifies_with_its_key_and_its_seals_say_so(keyed: Path) -> None:
    assert _verify(keyed).returncode == 0
    with h5py.File(keyed, "r") as h5:
        seals = [str(h5.attrs[SEAL])] + [str(h5[n].attrs[SEAL]) for n in ("profile", "audit")]
    assert all(s.startswith("hmac-sha256:") for s in seals)


def _edit(session: Path, name: str, key: SealKey | None) -> None:
    """Change object ``name`` (an attribute, or a dataset's data with its sha256) and reseal
    it and the root as someone with rlfd's code but without the installation's key would:
    with plain sha256 (``key`` None) or with another key."""
    with h5py.File(session, "r+") as h5:
        item = h5[name] if name != "/" else h5
        if isinstance(item, h5py.Dataset):
            data = item[()] + 1e-6
            del h5[name]
            h5[name] = data
            item = h5[name]
            item.attrs["units"] = "m"
            item.attrs["sha256"] = array_digest(data)
        else:
            item.attrs["notes" if name == "profile" else "rlfd_version"] = "edited"
        for obj in {id(item): item, id(item.parent): item.parent, id(h5): h5}.values():
            obj.attrs[SEAL] = digest_of(dict(obj.attrs.items()), key)


#: One object of each kind (the root, a group, a dataset's data); the fast tier tries one.
EDITED = ["profile", *(pytest.param(n, marks=pytest.mark.slow)
                       for n in ("/", "demonstrations/demo_001/position"))]


@pytest.mark.parametrize("name", EDITED)
def test_resealed_with_plain_sha256_is_refused_naming_the_object(keyed: Path,
                                                                  name: str) -> None:
    _edit(keyed, name, None)
    done = _verify(keyed)
    assert done.returncode == ExitCode.INTEGRITY, done.stderr
    assert "sealed with plain sha256" in done.stderr and "without the key" in done.stderr


@pytest.mark.parametrize("name", EDITED)
def test_resealed_with_another_key_is_refused(keyed: Path, name: str) -> None:
    other = b"\x01" * 32
    _edit(keyed, name, SealKey(other, hashlib.sha256(other).hexdigest()[:16], "other"))
    done = _verify(keyed)
    assert done.returncode == ExitCode.INTEGRITY, done.stderr
    assert "sealed with another key" in done.stderr


def test_a_forged_keyed_seal_with_the_right_key_id_is_refused(keyed: Path,
                                                               key_file: Path) -> None:
    """The key id is public: a seal naming it, made without the secret, does not match."""
    key_id = hashlib.sha256(bytes.fromhex(key_file.read_text())).hexdigest()[:16]
    with h5py.File(keyed, "r+") as h5:
        h5["profile"].attrs["notes"] = "edited"
        h5["profile"].attrs[SEAL] = f"hmac-sha256:{key_id}:" + "0" * 64
    done = _verify(keyed)
    assert done.returncode == ExitCode.INTEGRITY and "/profile" in done.stderr


def test_a_keyed_session_without_the_key_is_refused(keyed: Path, tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(ENV, str(tmp_path / "no-such-key"))
    for args in (("inspect", keyed, "--verify"), ("inspect", keyed), ("fit", keyed)):
        done = run_cli(*args)
        assert done.returncode == ExitCode.INTEGRITY, (args, done.stderr)
        assert "sealed with a key" in done.stderr and "has none" in done.stderr


@pytest.mark.parametrize("mode", [0o644, *(pytest.param(m, marks=pytest.mark.slow)
                                           for m in (0o640, 0o604, 0o660))])
def test_a_key_file_others_may_read_or_write_is_refused(keyed: Path, key_file: Path,
                                                        mode: int) -> None:
    os.chmod(key_file, mode)
    done = _verify(keyed)
    assert done.returncode == ExitCode.INVALID_INPUT, done.stderr
    assert str(key_file) in done.stderr and "chmod 600" in done.stderr


def test_a_key_file_that_holds_no_key_is_refused(keyed: Path, key_file: Path) -> None:
    key_file.write_text("not a key\n")
    done = _verify(keyed)
    assert done.returncode == ExitCode.INVALID_INPUT and "does not hold a key" in done.stderr


def test_with_a_key_a_plain_session_is_refused_until_sealed(key_file: Path,
                                                            tmp_path: Path) -> None:
    session = tmp_path / "plain.h5"
    shutil.copyfile(SAMPLE, session)
    done = _verify(session)
    assert done.returncode == ExitCode.INTEGRITY and "rlfd key" in done.stderr
    assert run_cli("key", "seal", session).returncode == 0
    assert _verify(session).returncode == 0
    again = run_cli("key", "seal", session)
    assert again.returncode == ExitCode.INVALID_INPUT and "already sealed" in again.stderr


def test_key_seal_refuses_a_plain_session_that_does_not_verify(key_file: Path,
                                                               tmp_path: Path) -> None:
    session = tmp_path / "bad.h5"
    shutil.copyfile(SAMPLE, session)
    with h5py.File(session, "r+") as h5:
        h5["profile"].attrs["notes"] = "edited, not resealed"
    before = session.read_bytes()
    done = run_cli("key", "seal", session)
    assert done.returncode == ExitCode.INTEGRITY and "/profile" in done.stderr
    assert session.read_bytes() == before


def test_writers_seal_new_objects_with_the_key(keyed: Path) -> None:
    done = run_cli("note", keyed, "keyed note")
    assert done.returncode == 0, done.stderr
    assert _verify(keyed).returncode == 0
    with h5py.File(keyed, "r") as h5:
        assert str(h5["audit"].attrs[SEAL]).startswith("hmac-sha256:")


def test_without_a_key_seals_are_plain_as_before(tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """Today's behaviour: plain sha256 stops accidents (a flipped value) but a person who
    reseals with rlfd's code is not stopped."""
    monkeypatch.setenv(ENV, str(tmp_path / "no-such-key"))
    session = tmp_path / "s.h5"
    shutil.copyfile(SAMPLE, session)
    with h5py.File(session, "r+") as h5:
        h5["profile"].attrs["notes"] = "edited"
    assert _verify(session).returncode == ExitCode.INTEGRITY  # an accident: caught
    _edit(session, "profile", None)
    assert _verify(session).returncode == 0  # resealed on purpose: not caught


def test_key_show_names_the_file_and_id_never_the_key(tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "k" / "seal.key"
    monkeypatch.setenv(ENV, str(path))
    none = run_cli("key", "show", "--json")
    assert none.returncode == 0 and json.loads(none.stdout) == {"key_file": str(path),
                                                                "key_id": None}
    assert run_cli("key", "init").returncode == 0
    shown = run_cli("key", "show")
    secret = path.read_text().strip()
    assert shown.returncode == 0 and str(path) in shown.stdout
    assert hashlib.sha256(bytes.fromhex(secret)).hexdigest()[:16] in shown.stdout
    assert secret not in shown.stdout
