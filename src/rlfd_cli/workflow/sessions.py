"""Opening sessions for writing with the right profile: shared by record, fit and assist."""

from __future__ import annotations

from rlfd_cli import console
from rlfd_cli.errors import InputError
from rlfd_cli.files.profile import LoadedProfile
from rlfd_cli.files.session import read_session
from rlfd_cli.files.session_store import SessionWriter


def check_profile_matches(writer: SessionWriter, loaded: LoadedProfile | None) -> None:
    """For an existing session, refuse a profile of another patient; warn if values differ."""
    if loaded is None or not writer.exists:
        return
    with read_session(writer.path) as session:
        stored, _, _ = session.profile()
    if stored.patient_id != loaded.profile.patient_id:
        raise InputError(
            f"patient_id: profile is for {loaded.profile.patient_id!r} but the session "
            f"{writer.path} belongs to {stored.patient_id!r}", path=loaded.source)
    if stored != loaded.profile:
        console.warn(f"{loaded.source} differs from the profile stored in {writer.path}; the "
                     "session keeps its own (use `rlfd fit --profile` to fit with new values)")


def patient_for_new_session(writer: SessionWriter, loaded: LoadedProfile | None) -> str | None:
    """The patient id a new session is created with (None when it already exists)."""
    if writer.exists:
        return None
    if loaded is None:
        raise InputError("session does not exist; to create it, give --profile PROFILE.yaml",
                         path=writer.path)
    return loaded.profile.patient_id
