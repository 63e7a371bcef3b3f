"""``rlfd note``: a therapist's note added to a session as one audited commit.

The note is an audit entry of action ``note`` (its text in ``details.text``), so it carries
who wrote it, when and on which host, and it is covered by the audit log's hash chain like
every other change; ``rlfd report`` prints the notes on page 2.
"""

from __future__ import annotations

import unicodedata
from pathlib import Path
from typing import Any

from rlfd_cli.errors import InputError
from rlfd_cli.files.session_store import SessionWriter

#: Longest note (characters): a paragraph, not a document.
MAX_NOTE_CHARS = 2000


#: Format characters that belong to ordinary text, kept in a note: the soft hyphen, the
#: zero-width space, non-joiner and joiner (Persian and Indic spelling, emoji sequences),
#: the word joiner, the left-to-right, right-to-left and Arabic letter marks, the
#: directional isolates, and the tag characters of subdivision flag emoji. The embeddings
#: and overrides (U+202A-U+202E) are refused: they make text display in another order than
#: the one it is stored and read in.
TEXT_FORMAT_CHARACTERS = frozenset(
    [0x00AD, 0x061C, 0x200B, 0x200C, 0x200D, 0x200E, 0x200F, 0x2060,
     *range(0x2066, 0x206A), *range(0xE0020, 0xE0080)])


def clean_note(text: str) -> str:
    """The note's text: line breaks made "\\n" (a note pasted from Windows has "\\r\\n"), a
    leading byte-order mark dropped, stripped; refused (exit 2) when empty, too long or
    holding a control character other than line breaks and tabs (or a format character
    that is not part of ordinary text: TEXT_FORMAT_CHARACTERS)."""
    text = text.replace("\r\n", "\n").replace("\r", "\n").lstrip("\ufeff").strip()
    if not text:
        raise InputError("the note is empty: give its text in quotes")
    if len(text) > MAX_NOTE_CHARS:
        raise InputError(f"the note has {len(text)} characters, at most {MAX_NOTE_CHARS}")
    for c in text:
        category = unicodedata.category(c)
        if (category == "Cf" and ord(c) in TEXT_FORMAT_CHARACTERS) or c in "\n\t":
            continue
        if 0xDC80 <= ord(c) <= 0xDCFF:  # a byte the command line could not decode
            raise InputError(f"the note is not valid UTF-8 (byte 0x{ord(c) - 0xDC00:02X}): "
                             "write it in UTF-8, as the terminal normally does")
        if category in ("Cc", "Cf", "Cs", "Co"):
            what = ("a directional override" if 0x202A <= ord(c) <= 0x202E else
                    "a control character")
            name = unicodedata.name(c, "")
            raise InputError(f"the note holds {what} (U+{ord(c):04X}"
                             f"{', ' + name if name else ''})")
    return text


def add_note(session: Path, text: str, argv: list[str]) -> dict[str, Any]:
    """Append the note to ``session`` (one atomic commit with its audit entry)."""
    try:
        text = clean_note(text)
    except InputError as exc:  # name the session the note was for
        raise InputError(exc.message, path=session) from None
    first = text.splitlines()[0]
    more = len(first) > 80 or len(text) > len(first)
    summary = f"{first[:80]}{'...' if more else ''}"  # inspect shows "note: " + it
    with SessionWriter(session, argv, must_exist=True) as writer, \
            writer.change("note", summary, details={"text": text}):
        pass  # the commit is the audit entry itself
    return {"session": str(session), "text": text, "characters": len(text)}
