"""Trial CSV import (library level): valid files read back exactly; every problem is refused
with a message naming the file and, where there is one, the line and column."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from conftest import Demo, make_demos, write_csv
from rlfd_cli.errors import ExitCode, InputError
from rlfd_cli.files.csv_trials import MIN_SAMPLES, parse_columns, read_trial_csv, trial_csv_text

GOOD_ROWS = [f"{i / 100!r},{0.01 * i!r},{-0.002 * i!r}" for i in range(12)]  # lines 2..13


def csv_text(header: str = "t,x1,x2", rows: list[str] | None = None) -> str:
    return "\n".join([header, *(GOOD_ROWS if rows is None else rows)]) + "\n"


def write(tmp_path: Path, content: str | bytes, name: str = "trial.csv") -> Path:
    path = tmp_path / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8")
    return path


def refused(path: Path) -> str:
    with pytest.raises(InputError) as info:
        read_trial_csv(path)
    assert info.value.exit_code == ExitCode.INVALID_INPUT
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(str(path))
    return message


def with_row(index: int, row: str) -> list[str]:
    rows = list(GOOD_ROWS)
    rows[index] = row
    return rows


# -- valid files -----------------------------------------------------------------------------
def test_round_trip_exact(tmp_path):
    demo = make_demos(1, duration=0.5)[0]
    path = write_csv(tmp_path / "a.csv", demo)
    trial = read_trial_csv(path)
    np.testing.assert_array_equal(trial.t, demo.t)
    np.testing.assert_array_equal(trial.position, demo.position)
    assert trial.force is None
    assert trial.source == "a.csv"
    assert trial.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    assert trial.sample_rate_hz == pytest.approx(100.0, rel=1e-9)


def test_round_trip_with_force(tmp_path):
    demo = make_demos(1, duration=0.3, with_force=True)[0]
    trial = read_trial_csv(write_csv(tmp_path / "f.csv", demo))
    np.testing.assert_array_equal(trial.force, demo.force)


def test_columns_in_any_order_case_and_spaces(tmp_path):
    rows = [f" {0.02 * i!r} , {i / 100!r},{0.001 * i!r} ,0.5,-0.5" for i in range(12)]
    trial = read_trial_csv(write(tmp_path, csv_text("X2 , T,x1,F2,f1", rows)))
    np.testing.assert_array_equal(trial.t, [i / 100 for i in range(12)])
    np.testing.assert_array_equal(trial.position[:, 0], [0.001 * i for i in range(12)])
    np.testing.assert_array_equal(trial.position[:, 1], [0.02 * i for i in range(12)])
    np.testing.assert_array_equal(trial.force, np.tile([-0.5, 0.5], (12, 1)))


def test_bom_crlf_and_blank_lines_accepted(tmp_path):
    text = "\ufeff" + csv_text().replace("\n", "\r\n") + "\r\n\r\n"
    text = text.replace(GOOD_ROWS[3] + "\r\n", GOOD_ROWS[3] + "\r\n\r\n")
    trial = read_trial_csv(write(tmp_path, text))
    assert trial.t.shape == (12,)


def test_exactly_min_samples(tmp_path):
    trial = read_trial_csv(write(tmp_path, csv_text(rows=GOOD_ROWS[:MIN_SAMPLES])))
    assert trial.t.shape == (MIN_SAMPLES,)


def test_corpus_trial_loads():
    from conftest import CORPUS

    trial = read_trial_csv(CORPUS / "trials" / "with_force.csv")
    assert trial.t.shape == (12,) and trial.force is not None


# -- refused files ---------------------------------------------------------------------------
@pytest.mark.parametrize("content,where,fragment", [
    ("", None, "empty file"),
    ("t,x1,x2\n", None, "only 0 samples"),
    (csv_text(rows=GOOD_ROWS[:MIN_SAMPLES - 1]), None, f"only {MIN_SAMPLES - 1} samples"),
    (csv_text("t,x1"), 1, "missing column 'x2'"),
    (csv_text("x1,x2"), 1, "missing column 't'"),
    (csv_text("t,x1,x2,y"), 1, "unknown column 'y'"),
    (csv_text("t,x1,x2,"), 1, "unknown column ''"),
    (csv_text("t;x1;x2"), 2, "the header separates columns with ';', this row with ','"),
    (csv_text("t,x1,x2,x1"), 1, "'x1' appears twice"),
    (csv_text("t,x1,x2,f1"), 1, "f1 and f2 must be given together"),
    (csv_text("t,x1,x2,f2"), 1, "f1 and f2 must be given together"),
    (csv_text(rows=with_row(4, "0.04,abc,0.0")), 6, "column x1: 'abc' is not a number"),
    (csv_text(rows=with_row(4, "0.04,,0.0")), 6, "column x1: '(empty)' is not a number"),
    (csv_text(rows=with_row(4, "0.04,0.0,")), 6, "column x2: '(empty)' is not a number"),
    (csv_text(rows=with_row(4, '0.04,"0.1x",0.0')), 6, "column x1: '0.1x' is not a number"),
    (csv_text(rows=with_row(4, "0.04,0.1,nan")), 6, "column x2: 'nan' is not finite"),
    (csv_text(rows=with_row(4, "0.04,inf,0.0")), 6, "column x1: 'inf' is not finite"),
    (csv_text(rows=with_row(4, "0.04,-Infinity,0.0")), 6, "not finite"),
    (csv_text(rows=with_row(4, "0.04,1e400,0.0")), 6, "not finite"),
    (csv_text(rows=with_row(4, "0.04,0.1")), 6, "2 values but the header has 3 columns"),
    (csv_text(rows=with_row(4, "0.04,0.1,0.0,0.0")), 6, "4 values"),
    (csv_text(rows=with_row(6, "0.05,0.1,0.0")), 8, "column t: time must increase strictly"),
    (csv_text(rows=with_row(6, "0.01,0.1,0.0")), 8, "t = 0.01 s after 0.05 s"),
    (csv_text(rows=with_row(7, "0.07,120.0,0.0")), 9, "column x1: 120 m is outside +-5 m"),
    (csv_text(rows=with_row(7, "0.07,0.0,-350")), 9, "if the file is in cm or mm"),
])
def test_refused(tmp_path, content, where, fragment):
    path = write(tmp_path, content)
    message = refused(path)
    prefix = f"{path}:{where}: " if where else f"{path}: "
    assert message.startswith(prefix), message
    assert fragment in message


def test_millimetre_recording_refused(tmp_path):
    demo = make_demos(1, duration=0.5)[0]
    mm = Demo(demo.t, demo.position * 1000.0)
    message = refused(write_csv(tmp_path / "mm.csv", mm))
    assert "if the file is in cm or mm, give --units with --task" in message


def test_force_out_of_range_refused(tmp_path):
    rows = [f"{i / 100!r},0.0,0.0,0.0,{'5000' if i == 3 else '1.0'}" for i in range(12)]
    message = refused(write(tmp_path, csv_text("t,x1,x2,f1,f2", rows)))
    assert message.startswith(f"{tmp_path / 'trial.csv'}:5: column f2:")


def test_non_utf8_names_the_line(tmp_path):
    content = csv_text().encode().replace(GOOD_ROWS[2].encode(),
                                          GOOD_ROWS[2].encode() + b"\xff")
    message = refused(write(tmp_path, content))
    assert message.startswith(f"{tmp_path / 'trial.csv'}:4: ") and "UTF-8" in message


def test_non_utf8_header(tmp_path):
    message = refused(write(tmp_path, b"t,x\xe91,x2\n" + "\n".join(GOOD_ROWS).encode()))
    assert message.startswith(f"{tmp_path / 'trial.csv'}:1: ")


def test_line_numbers_count_blank_lines(tmp_path):
    rows = list(GOOD_ROWS)
    rows.insert(2, "")
    rows.insert(2, "")
    rows[8] = "0.0,0.1,0.0"  # the 7th sample, on line 10 because of the two blank lines
    message = refused(write(tmp_path, csv_text(rows=rows)))
    assert message.startswith(f"{tmp_path / 'trial.csv'}:10: column t:")


def test_missing_file_and_directory(tmp_path):
    assert "not found" in refused(tmp_path / "absent.csv")
    assert "not a regular file" in refused(tmp_path)


def test_binary_file_refused(tmp_path):
    message = refused(write(tmp_path, b"\x89HDF\r\n\x1a\n" + bytes(range(256)) * 4))
    assert "UTF-8" in message or "column" in message


def test_underscore_digit_grouping_is_not_a_number(tmp_path):
    message = refused(write(tmp_path, csv_text(rows=with_row(4, "0.04,0_5,0.0"))))
    assert "not a number" in message


def test_millisecond_time_column_refused(tmp_path):
    demo = make_demos(1, duration=3.0)[0]
    message = refused(write_csv(tmp_path / "ms.csv", Demo(demo.t * 1000.0, demo.position)))
    assert "column t" in message


# -- delimiters, decimal commas, units, column names ----------------------------------------
def rows_with(delimiter: str, decimal: str = ".") -> list[str]:
    return [delimiter.join(v.replace(".", decimal) for v in row.split(","))
            for row in GOOD_ROWS]


def semi_comma_with(index: int, row: str) -> list[str]:
    rows = rows_with(";", ",")
    rows[index] = row
    return rows


def good_values() -> np.ndarray:
    return np.array([[float(v) for v in row.split(",")] for row in GOOD_ROWS])


@pytest.mark.parametrize("delimiter,decimal", [(";", "."), (";", ","), ("\t", "."),
                                               ("\t", ",")])
def test_semicolon_and_tab_with_either_decimal_mark(tmp_path, delimiter, decimal):
    header = delimiter.join(["t", "x1", "x2"])
    trial = read_trial_csv(write(tmp_path, csv_text(header, rows_with(delimiter, decimal))))
    expected = good_values()
    np.testing.assert_array_equal(trial.t, expected[:, 0])  # exact: same float text
    np.testing.assert_array_equal(trial.position, expected[:, 1:])
    assert trial.reading["delimiter"] == ("tab" if delimiter == "\t" else delimiter)
    assert trial.reading["decimal"] == decimal


def test_decimal_comma_with_exponent_and_sign(tmp_path):
    rows = [f"{i / 100!r};-{i},5e-3;+0,25".replace(".", ",") for i in range(12)]
    trial = read_trial_csv(write(tmp_path, csv_text("t;x1;x2", rows)))
    np.testing.assert_array_equal(trial.position[:, 0], [-float(f"{i}.5e-3") for i in range(12)])
    np.testing.assert_array_equal(trial.position[:, 1], np.full(12, 0.25))


@pytest.mark.parametrize("content,where,fragment", [
    # decimal commas in a comma-separated file cannot be told from the delimiter
    (csv_text(rows=[r.replace(".", ",") for r in GOOD_ROWS]), 2,
     "decimal commas? with decimal commas, separate the columns with ';' or a tab"),
    # quoted, they are one cell each, but still not numbers in a ','-file: the same hint
    (csv_text(rows=[",".join(f'"{v}"' for v in r.replace(",", ";").replace(".", ",")
                             .split(";")) for r in GOOD_ROWS]), 2,
     "column t: '0,0' is not a number (a decimal comma? with decimal commas, separate the "
     "columns with ';' or a tab)"),
    # one file, two decimal marks: ambiguous
    (csv_text("t;x1;x2", rows_with(";", ",")[:5] + rows_with(";", ".")[5:]), 7,
     "column t: '0.05' has a decimal point but line 2 a decimal comma"),
    (csv_text("t;x1;x2", semi_comma_with(3, "0,03;1.234,5;0")), 5,
     "column x1: '1.234,5' is not a number"),
    (csv_text("t;x1;x2", semi_comma_with(3, "0,03;1,2,3;0")), 5,
     "column x1: '1,2,3' is not a number"),
    (csv_text("t;x1;x2", semi_comma_with(3, "0,03;0,1")), 5,
     "2 values but the header has 3 columns"),
    (csv_text("t,x1;x2"), 1, "both ',' and ';' appear"),
    (csv_text("t\tx1;x2"), 1, "both ';' and tab appear"),
    (csv_text("t,x1,x2", rows_with(";")), 2, "the header separates columns with ',', this row "
                                              "with ';'"),
    (csv_text("t;x1;x2", rows_with("\t")), 2, "this row with tab"),
    # a file without its header
    (csv_text(GOOD_ROWS[0], GOOD_ROWS[1:]), 1, "the first row must be a header"),
    (csv_text("0,0;0,01;-0,002", rows_with(";", ",")), 1, "the first row must be a header"),
    (csv_text("0\t1\t2", rows_with("\t")), 1, "but it holds numbers"),
    (csv_text("time,x,y"), 1, "unknown column 'time' (allowed: t,x1,x2 and optionally f1,f2; "
                              "map other names with --columns"),
])
def test_refused_formats(tmp_path, content, where, fragment):
    path = write(tmp_path, content)
    message = refused(path)
    assert message.startswith(f"{path}:{where}: "), message
    assert fragment in message, message


@pytest.mark.parametrize("units,divisor", [("mm", 1000.0), ("cm", 100.0), ("m", 1.0)])
def test_units_scale_positions_only(tmp_path, units, divisor):
    rows = [f"{i / 100!r},{12.5 * i!r},{-3.0 * i!r},0.5,-0.5" for i in range(12)]
    trial = read_trial_csv(write(tmp_path, csv_text("t,x1,x2,f1,f2", rows)) if units != "m"
                           else write(tmp_path, csv_text("t,x1,x2,f1,f2", [
                               f"{i / 100!r},{0.0125 * i!r},{-0.003 * i!r},0.5,-0.5"
                               for i in range(12)])), units=units)
    scale = 12.5 / divisor if units != "m" else 0.0125
    np.testing.assert_allclose(trial.position[:, 0], scale * np.arange(12), rtol=1e-15)
    np.testing.assert_array_equal(trial.t, [i / 100 for i in range(12)])
    np.testing.assert_array_equal(trial.force, np.tile([0.5, -0.5], (12, 1)))  # N, unscaled
    assert trial.reading["units"] == units


def test_millimetres_hint_names_units_option(tmp_path):
    demo = make_demos(1, duration=0.5)[0]
    path = write_csv(tmp_path / "mm.csv", Demo(demo.t, demo.position * 1000.0))
    assert "give --units with --task" in refused(path)  # mm (or cm): the task decides
    trial = read_trial_csv(path, units="mm")  # the same file, read in mm
    np.testing.assert_allclose(trial.position, demo.position, rtol=1e-14, atol=1e-17)


def test_too_large_even_in_the_given_units(tmp_path):
    rows = [f"{i / 100!r},{700.0 * i!r},0" for i in range(12)]
    with pytest.raises(InputError, match=r"column x1: 77 m is outside \+-5 m \(read in cm"):
        read_trial_csv(write(tmp_path, csv_text(rows=rows)), units="cm")


def test_unknown_units_refused_before_reading(tmp_path):
    with pytest.raises(InputError,
                       match=r"^invalid value for --units: 'inch' is not one of m, cm, mm$"):
        read_trial_csv(tmp_path / "absent.csv", units="inch")


def test_columns_mapping_renames_and_ignores(tmp_path):
    rows = [f"{i},{i / 100!r},{0.01 * i!r},{-0.002 * i!r},label {i}" for i in range(12)]
    path = write(tmp_path, csv_text("Sample,Time,X,Y,Comment", rows))
    mapping = parse_columns("time=t, X=x1,y = x2,sample=-,comment=-")
    trial = read_trial_csv(path, columns=mapping)
    expected = good_values()
    np.testing.assert_array_equal(trial.t, expected[:, 0])
    np.testing.assert_array_equal(trial.position, expected[:, 1:])
    assert trial.force is None
    assert trial.reading["columns"] == {"time": "t", "x": "x1", "y": "x2", "sample": "-",
                                        "comment": "-"}


def refused_with(path: Path, columns: str) -> str:
    with pytest.raises(InputError) as info:
        read_trial_csv(path, columns=parse_columns(columns))
    return str(info.value)


def test_columns_mapping_problems_name_the_header(tmp_path):
    path = write(tmp_path, csv_text("time,x1,x2"))
    message = refused_with(path, "stamp=t")
    assert message.startswith(f"{path}:1: header: no column 'stamp' (named in --columns)")
    assert "'time,x1,x2'" in message
    rows = [f"{r},0.0" for r in GOOD_ROWS]
    two = write(tmp_path, csv_text("time,t,x1,x2", rows), "two.csv")
    assert "column 't' appears twice" in refused_with(two, "time=t")
    assert "missing column 't'" in refused_with(path, "time=-")


@pytest.mark.parametrize("text,fragment", [
    ("time", "'time' is not NAME=COLUMN"),
    ("time=", "'time=' is not NAME=COLUMN"),
    ("=t", "'=t' is not NAME=COLUMN"),
    ("time=z", "COLUMN one of t, x1, x2, f1, f2, -"),
    ("time=t,", "'' is not NAME=COLUMN"),
    ("time=t,TIME=x1", "the file column 'time' is mapped twice"),
    ("a=x1,b=x1", "two file columns are mapped to 'x1'"),
])
def test_parse_columns_refuses(text, fragment):
    with pytest.raises(InputError) as info:
        parse_columns(text)
    message = str(info.value)
    assert message.startswith("--columns: ") and fragment in message, message
    assert info.value.exit_code == ExitCode.INVALID_INPUT


def test_export_text_round_trips_through_every_reading(tmp_path):
    """The export format is a comma file: it reads back bit for bit, whatever --columns says
    about names it already has."""
    demo = make_demos(1, duration=0.4, with_force=True)[0]
    text = trial_csv_text(demo.t + 1.7e9, demo.position, demo.force)  # an epoch clock
    trial = read_trial_csv(write(tmp_path, text), columns=parse_columns("t=t,x1=x1"))
    np.testing.assert_array_equal(trial.t, demo.t + 1.7e9)
    np.testing.assert_array_equal(trial.position, demo.position)
    np.testing.assert_array_equal(trial.force, demo.force)


def test_an_unnamed_index_column_is_left_out_with_an_empty_name(tmp_path):
    """pandas' to_csv writes its index first, under an empty header name: refused with how to
    leave it out, and --columns '=-' does (an empty name maps to nothing else)."""
    rows = [f"{i},{r}" for i, r in enumerate(GOOD_ROWS)]
    path = write(tmp_path, csv_text(",t,x1,x2", rows))
    with pytest.raises(InputError) as info:
        read_trial_csv(path)
    assert "unknown column ''" in str(info.value) and "--columns '=-'" in str(info.value)
    trial = read_trial_csv(path, columns=parse_columns("=-"))
    expected = good_values()
    np.testing.assert_array_equal(trial.t, expected[:, 0])
    np.testing.assert_array_equal(trial.position, expected[:, 1:])
    with pytest.raises(InputError, match="is not NAME=COLUMN"):
        parse_columns("=x1")


def test_quoted_names_and_numbers_as_spreadsheets_write_them(tmp_path):
    """A header whose names hold the delimiter, quoted (Excel, R's write.csv), maps with
    --columns quoting the name the same way; quoted numbers read as numbers; the delimiter
    is the one outside the quotes (a ';' file with "x, mm" is not "both ',' and ';'")."""
    expected = good_values()
    rows = [f'"{float(t)!r}",{float(x)!r},{float(y)!r},"ok, {i}"'
            for i, (t, x, y) in enumerate(expected)]
    path = write(tmp_path, csv_text('"time, s","x, m","y, m",note', rows))
    trial = read_trial_csv(path, columns=parse_columns(
        '"time, s"=t, "x, m"=x1,"y, m"=x2,note=-'))
    np.testing.assert_array_equal(trial.t, expected[:, 0])
    np.testing.assert_array_equal(trial.position, expected[:, 1:])
    semi = write(tmp_path, csv_text('"t";"x, m";"x2"', [r.replace(",", ";")
                                                       for r in GOOD_ROWS]), "semi.csv")
    trial = read_trial_csv(semi, columns=parse_columns('"x, m"=x1'))
    np.testing.assert_array_equal(trial.position, expected[:, 1:])
    assert trial.reading["delimiter"] == ";"


def test_a_wide_export_reads_with_its_extra_columns_left_out(tmp_path):
    """A lab system's export of 200 columns (rows of about 2 kB) is a trial once --columns
    leaves the extra ones out."""
    extra = [f"channel_{k}" for k in range(197)]
    rows = [",".join([r, *(f"{0.123456789 * k!r}" for k in range(197))]) for r in GOOD_ROWS]
    assert len(rows[-1]) > 2000
    path = write(tmp_path, csv_text(",".join(["t", "x1", "x2", *extra]), rows))
    trial = read_trial_csv(path, columns=parse_columns(",".join(f"{n}=-" for n in extra)))
    np.testing.assert_array_equal(trial.position, good_values()[:, 1:])


@pytest.mark.parametrize("content,where,fragment", [
    # 'CSV (Macintosh)': every line ends in a bare carriage return
    ("t,x1,x2\r" + "\r".join(GOOD_ROWS) + "\r", 1, "carriage return alone"),
    # a stray carriage return inside a quoted row
    (csv_text(rows=with_row(4, '0.04,"0.1\r",0.0')), 6, "carriage return alone"),
    # an unbalanced quote is refused, not read up to the end of the line
    (csv_text(rows=with_row(4, '0.04,0.1,"0.0')), 6, "quotes must open and close"),
    (csv_text('"t,x1,x2'), 1, "quotes must open and close"),
    # a first row of quoted numbers is still a file without its header
    (csv_text('"0.0","0.05","0.05"'), 1, "the first row must be a header"),
])
def test_refused_quotes_and_line_endings(tmp_path, content, where, fragment):
    """Found by review: these raised csv.Error (exit 1, "internal error") or were misread."""
    path = write(tmp_path, content)
    message = refused(path)
    assert message.startswith(f"{path}:{where}: "), message
    assert fragment in message, message


def test_columns_quoting_and_empty(tmp_path):
    assert parse_columns('"a=b"=t, x=x1') == {"a=b": "t", "x": "x1"}  # a name holding '='
    for text in ("", " ", '"a\nb"=t'):
        with pytest.raises(InputError) as info:
            parse_columns(text)
        assert str(info.value).startswith("--columns: ")


# -- the shortest time step: 1 us, as written in decimal ----------------------------------
def _micro_steps(start: float, step: float, n: int = 300, fmt: str = "{!r}") -> str:
    rows = [f"{fmt.format(start + i * step)},{0.05 + 1e-5 * i!r},0.05" for i in range(n)]
    return csv_text(rows=rows)


@pytest.mark.parametrize(("start", "fmt"), [
    (0.0, "{!r}"),  # i * 1e-6 as Python writes it: 0.00024599999999999996 after 0.000245
    (0.0, "{:.6f}"),
    (500.0, "{:.6f}"),  # a lab clock's offset: 500.000246 after 500.000245
    (999.0, "{:.6f}"),
])
def test_steps_of_exactly_one_microsecond_are_accepted(tmp_path, start, fmt):
    """The documented limit, 1 us, holds for steps written as 1 us: each time is read to
    the nearest float64, so their differences fall a few ulps short of 1e-6 s (refused at
    row 248: "samples 1e-06 s apart ... must be at least 1e-06 s")."""
    trial = read_trial_csv(write(tmp_path, _micro_steps(start, 1e-6, fmt=fmt)))
    assert trial.t.shape[0] == 300
    assert trial.sample_rate_hz == pytest.approx(1e6, rel=1e-6)


@pytest.mark.parametrize(("step", "words"), [
    (0.999e-6, "samples 9.99e-07 s apart"),
    (0.95e-6, "samples 9.5e-07 s apart"),
])
def test_steps_below_one_microsecond_are_refused_in_plain_numbers(tmp_path, step, words):
    message = refused(write(tmp_path, _micro_steps(0.0, step)))
    assert words in message and "at least 1e-06 s (sampling at most 1 MHz)" in message
    assert "np." not in message and "float64" not in message


def test_time_step_messages_show_numbers_as_written_not_numpy_reprs(tmp_path):
    """Times that differ past :g's 6 digits are shown with the digits that tell them apart."""
    rows = [f"{100 + i * 1e-3:.7f},0.05,0.05" for i in range(12)]
    rows[6] = "100.0049999,0.05,0.05"  # before 100.005: not increasing
    message = refused(write(tmp_path, csv_text(rows=rows)))
    assert "t = 100.0049999 s after 100.005 s" in message, message
    rows[6] = "100.0050005,0.05,0.05"  # 0.5 us after 100.005
    message = refused(write(tmp_path, csv_text(rows=rows)))
    assert "(t = 100.0050005 s after 100.005 s)" in message, message
    assert "np." not in message


def test_a_trial_at_one_microsecond_is_stored_and_read_back(tmp_path):
    """The session's reader applies the same bound as the import (files.session reads
    csv_trials.MIN_TIME_STEP): what is imported verifies."""
    from conftest import run_cli, write_profile

    path = write(tmp_path, _micro_steps(0.0, 1e-6))
    session = tmp_path / "s.h5"
    done = run_cli("record", session, "-p", write_profile(tmp_path / "p.yaml"),
                   "--from-csv", path)
    assert done.returncode == 0, done.stderr
    verified = run_cli("inspect", session, "--verify")
    assert verified.returncode == 0, verified.stderr
