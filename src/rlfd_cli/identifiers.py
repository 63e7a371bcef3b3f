"""Patterns for identifiers and free text in profiles and tasks (checked by pydantic)."""

#: Identifiers (patient ids, task and gap names): no spaces, so no "First Last" names.
ID_PATTERN = r"^[A-Za-z0-9_-]{1,64}$"
#: Free text without control characters (NUL cannot be stored in an HDF5 attribute).
PLAIN_TEXT = r"^[^\x00-\x08\x0b\x0c\x0e-\x1f\x7f]*$"
