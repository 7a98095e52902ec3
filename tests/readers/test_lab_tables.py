"""Tables from lab software: title lines, ``;`` / tabs, decimal commas, units after the names,
time in ms, comment lines; the ``[table]`` keys; and files that are not UTF-8 text."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from replay.log import WRENCH_COLUMNS, WRENCH_UNITS
from replay.readers.errors import LogReadError
from replay.readers.mapping_spec import load_mapping, mapping_from_dict
from replay.readers.tabular import read_table

LAB = Path(__file__).resolve().parents[2] / "fixtures" / "lab_tables"
FT = LAB / "ft_semicolon_title.csv"  # a title line, ';', decimal commas, "Fx (N)", "Time (ms)"
POSE = LAB / "pose_tabs_comments.tsv"  # tabs, '#' comments, "x (mm)", "angle (deg)"

# what a careful reader gets from the fixture's text, by hand: ms -> ns is a shift of six digits
FT_T_NS = [0, 500_000, 1_250_000, 2_001_000, 1_000_000_123_456]
FT_FX = [-0.624923, -0.674599, -0.802388, -0.586414, 0.1]
FT_TZ = [0.123375, 0.185078, 0.153030, 0.167856, 0.6]


def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def _one_line(err: pytest.ExceptionInfo[LogReadError], path: Path) -> str:
    msg = str(err.value)
    assert "\n" not in msg and "\r" not in msg
    assert msg.startswith(str(path))
    return msg


def _mapping(tmp_path: Path, text: str):
    p = tmp_path / "map.toml"
    p.write_text(text, encoding="utf-8")
    return load_mapping(p)


# --------------------------------------------------------------------------- reading exports


def _check_ft(s) -> None:
    assert s.columns == WRENCH_COLUMNS and s.units == WRENCH_UNITS
    assert s.t_ns.dtype == np.int64 and s.t_ns.tolist() == FT_T_NS
    assert s.column("fx").tolist() == FT_FX  # == on floats: the doubles nearest the decimal text
    assert s.column("tz").tolist() == FT_TZ


def test_semicolon_export_with_title_and_decimal_commas_is_sniffed() -> None:
    log = read_table(FT)
    assert list(log.streams) == ["wrench"]  # "Fx (N)" .. "Mz (N·m)" without their units
    _check_ft(log["wrench"])
    assert log.warnings == ("1 line above the header skipped (a title; [table] skip_rows sets this)",)


def test_semicolon_export_with_the_fixture_mapping() -> None:
    log = read_table(FT, mapping=load_mapping(LAB / "ft_semicolon_title.toml"))
    assert list(log.streams) == ["human/wrench"]
    _check_ft(log["human/wrench"])
    assert log.warnings == ()  # skip_rows given: nothing was guessed


def test_mapping_columns_match_with_or_without_the_unit(tmp_path: Path) -> None:
    spec = mapping_from_dict(
        {"stream": [{"columns": ["Fx", "Fy (N)", "fz", "Mx", "My", "Mz (N·m)"], "name": "robot/wrench"}]}
    )
    _check_ft(read_table(FT, mapping=spec)["robot/wrench"])


def test_time_in_ms_far_from_zero_is_exact(tmp_path: Path) -> None:
    # 9007199254740993 ns is 2**53 + 1: a float64 detour would give ...992
    p = _write(tmp_path, "t.csv", "Zeit-Export\nTime (ms);v\n9007199254,740993;1,5\n9007199254,741;2\n")
    s = read_table(p)["v"]
    assert s.t_ns.tolist() == [9_007_199_254_740_993, 9_007_199_254_741_000]
    assert s.values[:, 0].tolist() == [1.5, 2.0]


def test_every_cell_a_decimal_comma_is_not_read_as_commas(tmp_path: Path) -> None:
    # split at ',' every data line has the same 5 fields too, but no header line then does
    p = _write(tmp_path, "c.csv", "Title\nTime (ms);a;b\n0,000;1,5;2,5\n0,001;1,25;2,75\n")
    log = read_table(p)
    assert log["a"].t_ns.tolist() == [0, 1_000] and log["a"].values[:, 0].tolist() == [1.5, 1.25]
    assert log["b"].values[:, 0].tolist() == [2.5, 2.75]


def test_unit_suffix_sets_the_time_unit(tmp_path: Path) -> None:
    p = _write(tmp_path, "t.csv", "t (us),a\n1,1\n2.5,2\n")
    assert read_table(p)["a"].t_ns.tolist() == [1_000, 2_500]
    # the mapping's time_unit wins over the header's
    spec = mapping_from_dict({"table": {"time_column": "t", "time_unit": "ms"}})
    assert read_table(p, mapping=spec)["a"].t_ns.tolist() == [1_000_000, 2_500_000]


def test_tabs_comments_mm_and_degrees() -> None:
    log = read_table(POSE, mapping=mapping_from_dict({"table": {"comment": "#"}}))
    assert log.warnings == ()
    assert sorted(log.streams) == ["angle", "x", "y", "z"]
    assert log["x"].t_ns.tolist() == [0, 10_000_000, 20_000_000]
    # mm -> m shifts the decimal point of the text: the doubles nearest 0.0125 .. 1.001
    assert log["x"].values[:, 0].tolist() == [0.0125, 0.0126, 0.0127]
    assert log["z"].values[:, 0].tolist() == [1.0, 1.0005, 1.001]
    assert log["x"].units == ("m",) and log["angle"].units == ("rad",)
    assert log["angle"].values[:, 0].tolist() == [math.radians(90), math.radians(45), math.radians(-180)]


def test_mm_to_m_is_exact_where_dividing_a_double_is_not(tmp_path: Path) -> None:
    assert 15455.507 / 1000 != 15.455507  # what a naive conversion gets
    p = _write(tmp_path, "x.csv", "time;x (mm)\n0;15455,507\n1;15455507e-3\n")
    assert read_table(p)["x"].values[:, 0].tolist() == [15.455507, 15.455507]


def test_tab_delimited_without_a_mapping(tmp_path: Path) -> None:
    p = _write(tmp_path, "w.txt", "time\tFx\tFy\tFz\tTx\tTy\tTz\n0.5\t1\t2\t3\t4\t5\t6\n")
    s = read_table(p)["wrench"]
    assert s.t_ns.tolist() == [500_000_000] and s.values.tolist() == [[1, 2, 3, 4, 5, 6]]


def test_pipe_delimited_and_explicit_keys(tmp_path: Path) -> None:
    p = _write(tmp_path, "p.csv", "Run 7\n\nsecond title\ntime|a\n1|2,5\n")
    spec = mapping_from_dict({"table": {"skip_rows": 3, "delimiter": "|", "decimal": ","}})
    s = read_table(p, mapping=spec)["a"]
    assert s.t_ns.tolist() == [1_000_000_000] and s.values[:, 0].tolist() == [2.5]
    # sniffed the same way, with the two title lines noted
    log = read_table(p)
    assert log["a"].values[:, 0].tolist() == [2.5]
    assert log.warnings == ("2 lines above the header skipped (a title; [table] skip_rows sets this)",)


def test_unknown_unit_is_stripped_with_a_warning(tmp_path: Path) -> None:
    p = _write(tmp_path, "u.csv", "time,F (lbf)\n0,1\n")
    log = read_table(p)
    assert log["F"].units == ("",) and log["F"].values[:, 0].tolist() == [1.0]
    assert log.warnings == (
        "column 'F (lbf)': unit 'lbf' is not one we know; values kept as they are, no unit",
    )


def test_rows_are_numbered_with_the_title_and_comment_lines(tmp_path: Path) -> None:
    p = _write(tmp_path, "b.csv", "Export 1\ntime;a\n# note\n0;1\n1;x\n")
    with pytest.raises(LogReadError) as err:
        read_table(p, mapping=mapping_from_dict({"table": {"comment": "#"}}))
    assert _one_line(err, p).endswith("row 5, column a: not a number: 'x'")


def test_utf16_export_reads(tmp_path: Path) -> None:
    p = tmp_path / "w.csv"
    p.write_bytes("time;Fx (N)\n0;1,25\n".encode("utf-16"))
    assert read_table(p)["Fx"].values[:, 0].tolist() == [1.25]


# --------------------------------------------------------------------------- mapping keys


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ('[table]\ndelimeter = ";"\n', r"\[table\]: unknown key 'delimeter' \(did you mean 'delimiter'\?"),
        ('[table]\nskip_rows = "1"\n', r"\[table\] skip_rows: must be a whole number >= 0, not '1'"),
        ("[table]\nskip_rows = -1\n", r"\[table\] skip_rows: must be a whole number"),
        ('[table]\ndelimiter = ";;"\n', r"\[table\] delimiter: must be one character"),
        ("[table]\ndelimiter = 59\n", r"\[table\] delimiter: must be a string, not 59"),
        ('[table]\ndecimal = ";"\n', r"\[table\] decimal: must be one of \['.', ','\], not ';'"),
        ('[table]\ndelimiter = ","\ndecimal = ","\n', r"\[table\] delimiter: ',' is also the decimal mark"),
        ('[table]\ncomment = ";"\ndelimiter = ";"\n', r"\[table\] comment: ';' is also the delimiter"),
        ('[table]\ntime_unit = "min"\n', r"\[table\] time_unit: must be one of"),
        ("[table]\nrate_hz = 0\n", r"\[table\] rate_hz: must be a positive number"),
        ("table = 3\n", r"\[table\]: must be a table of keys"),
    ],
)
def test_bad_table_keys_are_one_line_errors_naming_the_key(tmp_path: Path, text: str, match: str) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(LogReadError, match=match) as err:
        load_mapping(p)
    _one_line(err, p)


def test_new_keys_are_kept() -> None:
    spec = mapping_from_dict({"table": {"skip_rows": 2, "delimiter": "\t", "decimal": ",", "comment": "%"}})
    t = spec.table
    assert (t.skip_rows, t.delimiter, t.decimal, t.comment, t.time_unit) == (2, "\t", ",", "%", None)


# --------------------------------------------------------------------------- hints


def test_wrong_delimiter_says_which_key(tmp_path: Path) -> None:
    spec = _mapping(tmp_path, '[table]\ndelimiter = ","\n')
    with pytest.raises(LogReadError) as err:
        read_table(FT, mapping=spec)
    msg = _one_line(err, FT)
    assert msg.endswith("""1 column found; the delimiter looks like ';' — set [table] delimiter = ";\"""")


def test_wrong_delimiter_with_mapped_columns_says_which_key(tmp_path: Path) -> None:
    spec = mapping_from_dict(
        {"stream": [{"columns": ["Fx"], "name": "f"}], "table": {"delimiter": "\t", "rate_hz": 100.0}}
    )
    with pytest.raises(LogReadError, match=r"no free column 'Fx'.*set \[table\] delimiter = \";\""):
        read_table(FT, mapping=spec)


def test_header_below_says_skip_rows(tmp_path: Path) -> None:
    with pytest.raises(LogReadError) as err:
        read_table(FT, mapping=mapping_from_dict({"table": {"skip_rows": 0}}))
    assert _one_line(err, FT).endswith("line 2 looks like the header — set [table] skip_rows = 1")


def test_decimal_comma_says_decimal(tmp_path: Path) -> None:
    with pytest.raises(LogReadError) as err:
        read_table(FT, mapping=mapping_from_dict({"table": {"decimal": "."}}))
    msg = _one_line(err, FT)
    assert msg.endswith(
        """row 3, column Fx: not a number: '-0,624923'; decimal commas? set [table] decimal = ",\""""
    )


def test_comment_line_says_comment() -> None:
    with pytest.raises(LogReadError) as err:
        read_table(POSE)  # the two '#' lines on top pass for a title, "# pause" does not
    assert _one_line(err, POSE).endswith(
        """row 6: 1 fields where the header has 5; a comment line? set [table] comment = "#\""""
    )


def test_skip_rows_past_the_end(tmp_path: Path) -> None:
    p = _write(tmp_path, "s.csv", "time,a\n0,1\n")
    with pytest.raises(LogReadError, match=r"\[table\] skip_rows: skips every line"):
        read_table(p, mapping=mapping_from_dict({"table": {"skip_rows": 5}}))


# --------------------------------------------------------------------------- not text, not UTF-8


def test_latin1_file_is_a_one_line_error_without_its_bytes(tmp_path: Path) -> None:
    p = tmp_path / "latin1.csv"
    p.write_bytes("time;Temperatur (°C)\n0;1\n".encode("latin-1"))
    with pytest.raises(LogReadError) as err:
        read_table(p)
    msg = _one_line(err, p)
    assert "line 1, byte 18 of the line: not UTF-8 text" in msg
    assert "\\x" not in msg and "\xb0" not in msg


@pytest.mark.parametrize("name", ["x.bag", "x.csv", "x.parquet"])
def test_binary_file_is_never_parsed_as_csv(
    tmp_path: Path, name: str, capfd: pytest.CaptureFixture[str]
) -> None:
    p = tmp_path / name
    p.write_bytes(b"\x89\x00" + os.urandom(4000))
    with pytest.raises(LogReadError) as err:
        read_table(p)
    assert _one_line(err, p) == f"{p}: not a text table: the first KiB holds NUL bytes (a binary file?)"
    q = tmp_path / ("c" + name)
    q.write_bytes(bytes(range(1, 32)) * 40)  # control characters, no NUL
    with pytest.raises(LogReadError, match="not a text table: the first KiB holds control characters"):
        read_table(q)
    assert capfd.readouterr().err == ""


def test_parse_errors_are_one_line_and_quiet(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    p = _write(tmp_path, "q.csv", 'time,a\n0,1\n1,"2\n3,4\n')  # a quote never closed
    with pytest.raises(LogReadError) as err:
        read_table(p)
    # the quote runs to the end of the file: its cell is not a number, shown escaped on one line
    assert _one_line(err, p).endswith("row 3, column a: not a number: '2\\n3,4\\n'")
    assert capfd.readouterr().err == ""


def test_invalid_utf8_deep_in_the_file_names_its_line(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    # valid UTF-8 in the first KiB, a damaged byte far below: pyarrow never sees it
    rows = "".join(f"{i},{i}\n" for i in range(500))
    p = tmp_path / "late.csv"
    p.write_bytes(b"time,a\n" + rows.encode() + b"500,\xff\xfe\n")
    with pytest.raises(LogReadError) as err:
        read_table(p)
    assert "line 502, byte 5 of the line: not UTF-8 text" in _one_line(err, p)
    assert capfd.readouterr().err == ""


_STREAM = '{"name": "a", "rows": 1, "columns": ["x"], "units": [""], "frame": ""}'


@pytest.mark.parametrize(
    ("meta", "problem"),
    [
        (b"[1]", "'list' object has no attribute 'get'"),
        (b"null", "'NoneType' object has no attribute 'get'"),
        (b'{"layout": "hrc-replay/long", "version": 1, "streams": [1]}', "'int' object is not subscriptable"),
        (
            b'{"layout": "hrc-replay/long", "version": 1, "streams": [%s], "metadata": {}, "events": [],'
            b' "segments": [{"a": 1}]}' % _STREAM.encode(),
            "a label segment needs 'start_ns'",
        ),
    ],
)
def test_our_parquet_metadata_of_the_wrong_shape_is_an_error(
    tmp_path: Path, meta: bytes, problem: str
) -> None:
    p = tmp_path / "m.parquet"
    table = pa.table({"stream": ["a"], "t_ns": [1], "c0": [1.0]})
    pq.write_table(table.replace_schema_metadata({"hrc_replay": meta}), p)
    with pytest.raises(LogReadError) as err:
        read_table(p)
    assert _one_line(err, p) == f"{p}: key-value metadata 'hrc_replay': not readable: {problem}"
