"""Patient profiles: the strict YAML loader and the Profile model (library level).

The same cases run through the CLI in test_bad_inputs.py; here the exact messages are checked.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from conftest import CORPUS, VALID_PROFILE
from rlfd_cli.errors import ExitCode, InputError
from rlfd_cli.files.profile import Profile, load_profile
from rlfd_cli.files.yaml_input import MAX_YAML_BYTES

PROFILES = CORPUS / "profiles"


def write(tmp_path: Path, text: str | bytes, name: str = "p.yaml") -> Path:
    path = tmp_path / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text, encoding="utf-8")
    return path


def refused(path: Path) -> str:
    with pytest.raises(InputError) as info:
        load_profile(path)
    assert info.value.exit_code == ExitCode.INVALID_INPUT
    return str(info.value)


# -- valid profiles --------------------------------------------------------------------------
@pytest.mark.parametrize("name,expected", [
    ("paper.yaml", ("P-0001", 10.0, 1800.0, 0.15)),
    ("integers.yaml", ("child_07", 5.0, 1200.0, 1.0)),
    ("limits.yaml", ("A", 100.0, 10000.0, 0.005)),
    ("quoted.yaml", ("X-99_b", 2.5, 900.0, 2.0)),
])
def test_corpus_profiles_load(name, expected):
    loaded = load_profile(PROFILES / name)
    p = loaded.profile
    assert (p.patient_id, p.f_max, p.k_max, p.tau) == expected
    assert isinstance(p.f_max, float) or p.f_max == expected[1]
    assert loaded.text == (PROFILES / name).read_text(encoding="utf-8")
    assert loaded.source == str(PROFILES / name)


def test_bom_and_crlf_profile_loads(tmp_path):
    path = write(tmp_path, b"\xef\xbb\xbf" + VALID_PROFILE.replace("\n", "\r\n").encode())
    assert load_profile(path).profile.patient_id == "P-0001"


def test_profile_is_immutable(tmp_path):
    p = load_profile(write(tmp_path, VALID_PROFILE)).profile
    with pytest.raises(Exception):  # noqa: B017 - pydantic's frozen error type
        p.f_max = 20.0  # type: ignore[misc]


# -- the YAML layer --------------------------------------------------------------------------
def test_duplicate_key_names_both_lines(tmp_path):
    path = write(tmp_path, VALID_PROFILE + "k_max: 900.0\n")
    msg = refused(path)
    assert msg.startswith(f"{path}:5:")
    assert "duplicate key 'k_max'" in msg and "line 3" in msg


def test_nested_duplicate_key(tmp_path):
    path = write(tmp_path, VALID_PROFILE + "notes:\n  a: 1\n  a: 2\n")
    msg = refused(path)
    assert msg.startswith(f"{path}:7:") and "duplicate key 'a'" in msg


def test_anchor_and_alias_refused(tmp_path):
    path = write(tmp_path, "patient_id: &id P1\nf_max: 10.0\nk_max: 1800.0\ntau: 0.15\n"
                           "notes: *id\n")
    msg = refused(path)
    assert msg.startswith(f"{path}:1:") and "anchors" in msg


def test_alias_without_anchor_is_refused(tmp_path):
    path = write(tmp_path, VALID_PROFILE + "notes: *nothing\n")
    msg = refused(path)
    assert str(path) in msg


def test_billion_laughs_fails_fast(tmp_path):
    lines = ['a0: &a0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for i in range(1, 10):
        refs = ",".join([f"*a{i - 1}"] * 9)
        lines.append(f"a{i}: &a{i} [{refs}]")
    path = write(tmp_path, "\n".join(lines) + "\n")
    start = time.process_time()
    msg = refused(path)
    used = time.process_time() - start
    assert msg.startswith(f"{path}:1:") and "anchors" in msg
    # Expanding it would need ~10^9 nodes; refusing reads 10 short lines. The CPU bound is
    # generous (orders of magnitude above the real cost) so a loaded machine cannot trip it.
    assert used < 5.0


def test_merge_key_needs_alias_and_is_refused(tmp_path):
    path = write(tmp_path, "base: &b {f_max: 10.0}\n<<: *b\npatient_id: P1\n")
    assert "anchors" in refused(path)


@pytest.mark.parametrize("tagged", [
    "patient_id: !!python/object/apply:os.system ['true']",
    "patient_id: !!python/name:os.system",
    "f_max: !!float '10'",
    "patient_id: !custom P1",
])
def test_tags_refused(tmp_path, tagged):
    path = write(tmp_path, tagged + "\n")
    msg = refused(path)
    assert msg.startswith(f"{path}:1:") and "tags" in msg


def test_non_utf8_names_the_line(tmp_path):
    path = write(tmp_path, VALID_PROFILE.encode() + b"notes: caf\xe9\n")
    msg = refused(path)
    assert msg.startswith(f"{path}:5:") and "UTF-8" in msg


def test_nul_byte_refused(tmp_path):
    path = write(tmp_path, VALID_PROFILE.encode() + b"notes: a\x00b\n")
    assert "NUL" in refused(path)


def test_huge_file_refused_before_parsing(tmp_path):
    path = write(tmp_path, VALID_PROFILE + "#" * MAX_YAML_BYTES + "\n")
    msg = refused(path)
    assert msg.startswith(f"{path}:") and "too large" in msg


def test_file_at_the_size_limit_loads(tmp_path):
    pad = MAX_YAML_BYTES - len(VALID_PROFILE) - 1
    path = write(tmp_path, VALID_PROFILE + "#" * pad + "\n")
    assert path.stat().st_size == MAX_YAML_BYTES
    assert load_profile(path).profile.k_max == 1800.0


@pytest.mark.parametrize("text", ["", "# only a comment\n", "- 1\n- 2\n", "hello\n", "42\n",
                                  "null\n", "[patient_id, P1]\n"])
def test_non_mapping_documents(tmp_path, text):
    path = write(tmp_path, text)
    msg = refused(path)
    assert msg.startswith(f"{path}:1:") and "mapping" in msg


def test_two_documents_refused(tmp_path):
    path = write(tmp_path, VALID_PROFILE + "---\n" + VALID_PROFILE)
    msg = refused(path)
    assert msg.startswith(f"{path}:5:") and "malformed YAML" in msg


def test_malformed_yaml_names_the_line(tmp_path):
    path = write(tmp_path, "patient_id: P1\nf_max: [10.0\nk_max: 1800.0\n")
    msg = refused(path)
    assert msg.startswith(f"{path}:3:") and "malformed YAML" in msg


def test_missing_file_and_directory(tmp_path):
    assert "not found" in refused(tmp_path / "absent.yaml")
    assert "not a regular file" in refused(tmp_path)


@pytest.mark.parametrize("text", ["? [a, b]\n: 1\npatient_id: P1\n", "{a: 1}: 2\n"])
def test_unhashable_key_is_an_input_error(tmp_path, text):
    path = write(tmp_path, text)
    assert refused(path).startswith(f"{path}:1: ")


@pytest.mark.parametrize("opening,closing", [("[", "]"), ("{a: ", "}")])
def test_deeply_nested_document_is_an_input_error(tmp_path, opening, closing):
    path = write(tmp_path, "notes: " + opening * 500 + closing * 500 + "\n")
    assert refused(path).startswith(f"{path}:1: malformed YAML: nested more than")


# -- field validation: FILE:LINE: field ------------------------------------------------------
def profile_with(**fields: str) -> str:
    base = {"patient_id": "P-0001", "f_max": "10.0", "k_max": "1800.0", "tau": "0.15"}
    base.update(fields)
    return "".join(f"{k}: {v}\n" for k, v in base.items() if v is not None)


LINE = {"patient_id": 1, "f_max": 2, "k_max": 3, "tau": 4, "notes": 5}


@pytest.mark.parametrize("field,value,fragment", [
    ("f_max", '"10"', "valid number"),
    ("f_max", "ten", "valid number"),
    ("k_max", "true", "valid number"),
    ("tau", "no", "valid number"),          # YAML 1.1 boolean
    ("f_max", ".inf", "finite"),
    ("k_max", "-.inf", "finite"),
    ("tau", ".nan", "finite"),
    ("f_max", "0.0", "greater than or equal to 0.1"),
    ("f_max", "-1.0", "greater than or equal to 0.1"),
    ("f_max", "100.5", "less than or equal to 100"),
    ("k_max", "0", "greater than or equal to 1"),
    ("k_max", "10000.1", "less than or equal to 10000"),
    ("tau", "0.004", "greater than or equal to 0.005"),
    ("tau", "2.5", "less than or equal to 2"),
    ("f_max", "[10.0]", "valid number"),
    ("f_max", "{n: 10}", "valid number"),
    ("patient_id", "John Smith", "pseudonymous"),
    ("patient_id", '"P1 "', "pseudonymous"),
    ("patient_id", '"P1\\n"', "pseudonymous"),
    ("patient_id", '""', "pseudonymous"),
    ("patient_id", "x" * 65, "pseudonymous"),
    ("patient_id", "Jöns", "pseudonymous"),
    ("patient_id", "0012", 'put the text in quotes, patient_id: "..."'),  # read as 12.0
    ("patient_id", "12", "valid string"),
    ("patient_id", "true", 'put the text in quotes, patient_id: "..."'),
    ("notes", "5", 'put the text in quotes, notes: "..."'),
    ("notes", '"' + "n" * 2001 + '"', "at most 2000"),
])
def test_bad_field_value(tmp_path, field, value, fragment):
    path = write(tmp_path, profile_with(**{field: value}))
    msg = refused(path)
    assert msg.startswith(f"{path}:{LINE[field]}: {field}: "), msg
    assert fragment in msg
    assert "\n" not in msg  # one problem, one line


def test_unknown_key_names_its_line(tmp_path):
    path = write(tmp_path, VALID_PROFILE + "fmax: 12\n")
    msg = refused(path)
    assert msg == f"{path}:5: fmax: unknown field"


def test_missing_field(tmp_path):
    path = write(tmp_path, profile_with(tau=None))
    msg = refused(path)
    assert msg.startswith(f"{path}:") and "tau: required field is missing" in msg


def test_several_problems_one_line_each(tmp_path):
    path = write(tmp_path, profile_with(f_max="-1", tau=".inf"))
    with pytest.raises(InputError) as info:
        load_profile(path)
    messages = info.value.messages  # type: ignore[attr-defined]
    assert [m.split(": ", 2)[:2] for m in messages] == [[f"{path}:2", "f_max"],
                                                        [f"{path}:4", "tau"]]
    assert str(info.value).splitlines() == messages


def test_non_string_key_names_its_line(tmp_path):
    path = write(tmp_path, VALID_PROFILE + "1: x\n")
    assert refused(path).startswith(f"{path}:5:")


@pytest.mark.parametrize("escape", ["\\0", "\\x1b", "\\x07"])
def test_control_characters_in_notes_are_refused(tmp_path, escape):
    # NUL cannot be stored in an HDF5 attribute: refused at validation, not at `rlfd record`.
    path = write(tmp_path, profile_with(notes=f'"a{escape}b"'))
    msg = refused(path)
    assert msg.startswith(f"{path}:5: notes: ") and "control characters" in msg


def test_profile_model_directly():
    p = Profile(patient_id="P1", f_max=10.0, k_max=1800.0, tau=0.15)
    assert p.notes is None
    with pytest.raises(ValueError):
        Profile(patient_id="P1", f_max=True, k_max=1800.0, tau=0.15)
    with pytest.raises(ValueError):
        Profile(patient_id="P1", f_max=10.0, k_max=1800.0, tau=0.15, extra=1)
