"""CSV and Parquet logs: conventions, mapping, errors, and the writers' round trips."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from replay.log import POSE_COLUMNS, POSE_UNITS, WRENCH_COLUMNS, WRENCH_UNITS, Event, Log, Segment, Stream
from replay.readers import tabular
from replay.readers.errors import LogReadError
from replay.readers.mapping_spec import load_mapping
from replay.readers.tabular import read_table, write_csv, write_parquet


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


def _nan_with_payload() -> float:
    return float(np.array([0x7FF0_0000_0000_0123], dtype=np.uint64).view(np.float64)[0])


def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def _rich_log() -> Log:
    """Several rates, NaN (with a payload) and -0.0, a zero-sample stream, a zero-column one,
    events with data, segments and metadata."""
    t_fast = np.arange(0, 50_000_000, 1_000_000, dtype=np.int64)  # 1 kHz
    wrench = np.random.default_rng(1).normal(size=(len(t_fast), 6))
    wrench[3, 2] = np.nan
    wrench[4, 0] = -0.0
    wrench[5, 5] = _nan_with_payload()
    pose = np.tile([0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 1.0], (5, 1))
    return Log.from_streams(
        [
            Stream("human/wrench", t_fast, wrench, WRENCH_COLUMNS, WRENCH_UNITS, "ft_link"),
            Stream("hand/pose", np.arange(5) * 10_000_000 + 3, pose, POSE_COLUMNS, POSE_UNITS, "world"),
            Stream("robot/joints", np.zeros(0, np.int64), np.zeros((0, 7)), tuple(f"q{i}" for i in range(7))),
            Stream("marker", np.array([7, 7, 9]), np.zeros((3, 0)), ()),
            Stream("gripper", np.array([-5, 2, 1]), np.array([1.5, np.nan, 2.5]), ("width",), ("m",)),
        ],
        events=[
            Event(20_000_000, "target", {"id": 3, "xyz": [0.1, 0.2, 0.3], "note": "größer"}),
            Event(1, "start"),
        ],
        segments=[
            Segment(0, 30_000_000, "reach", "ann1", 0.75, "first"),
            Segment(30_000_000, 50_000_000, "idle"),
        ],
        metadata={
            "log_id": "L7",
            "participant": 4,
            "source": "/data/trial7.mcap",
            "nested": {"a": [1, None]},
        },
    )


# --------------------------------------------------------------------------- Parquet


def test_parquet_round_trip_is_exact(tmp_path: Path) -> None:
    log = _rich_log()
    path = tmp_path / "log.parquet"
    write_parquet(log, path)
    back = read_table(path)
    assert back == log
    for name, s in log.streams.items():
        b = back[name]
        # bit for bit: the NaN payload and the sign of -0.0 survive, which == does not check
        assert np.array_equal(_bits(b.values), _bits(s.values))
        assert b.t_ns.dtype == np.int64 and b.values.shape == s.values.shape
    # the stored provenance wins over the Parquet path: metadata comes back exactly
    assert back.metadata["source"] == "/data/trial7.mcap"


def test_parquet_is_byte_identical_when_written_twice(tmp_path: Path) -> None:
    write_parquet(_rich_log(), tmp_path / "a.parquet")
    write_parquet(_rich_log(), tmp_path / "b.parquet")
    write_parquet(_rich_log(), tmp_path / "a.parquet")  # overwriting gives the same bytes too
    assert (tmp_path / "a.parquet").read_bytes() == (tmp_path / "b.parquet").read_bytes()


def test_parquet_long_layout_is_readable_by_others(tmp_path: Path) -> None:
    path = tmp_path / "log.parquet"
    write_parquet(_rich_log(), path)
    table = pq.read_table(path)
    assert table.column_names == ["stream", "t_ns", *[f"c{j}" for j in range(7)]]
    assert table.schema.field("t_ns").type == pa.int64()
    assert "hrc_replay" in {k.decode() for k in table.schema.metadata}
    df = table.to_pandas()
    grip = df[df["stream"] == "gripper"]
    assert grip["t_ns"].tolist() == [-5, 2, 1]
    assert grip["c1"].isna().all()  # columns a stream does not have are null


def test_parquet_is_detected_by_content_not_suffix(tmp_path: Path) -> None:
    log = _rich_log()
    write_parquet(log, tmp_path / "log.csv")
    assert read_table(tmp_path / "log.csv") == log
    csv = _write(tmp_path, "table.parquet", "time,x1\n0.5,1\n")
    assert read_table(csv)["x1"].t_ns.tolist() == [500_000_000]


def test_failed_write_leaves_old_file_and_no_temporary(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "log.parquet"
    write_parquet(_rich_log(), path)
    before = path.read_bytes()

    bad = Log.from_streams([], events=[Event(0, "x", {"obj": object()})])
    with pytest.raises(TypeError):
        write_parquet(bad, path)

    def broken(table: pa.Table, where: object, **kw: object) -> None:
        Path(str(where)).write_bytes(b"PAR1 half a file")
        raise OSError("disk full")

    monkeypatch.setattr(tabular.pq, "write_table", broken)
    with pytest.raises(OSError, match="disk full"):
        write_parquet(Log.from_streams([]), path)
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["log.parquet"]


def test_truncated_parquet_names_the_footer(tmp_path: Path) -> None:
    path = tmp_path / "log.parquet"
    write_parquet(_rich_log(), path)
    data = path.read_bytes()
    for size in (len(data) - 1, len(data) // 2, 6):
        path.write_bytes(data[:size])
        for salvage in (False, True):  # without its footer nothing in the file can be found
            with pytest.raises(LogReadError) as err:
                read_table(path, salvage=salvage)
            assert err.value.place == "footer" or err.value.place.startswith("byte ")
            assert err.value.path == str(path)


def test_foreign_parquet_uses_conventions(tmp_path: Path) -> None:
    path = tmp_path / "foreign.parquet"
    df = pd.DataFrame(
        {
            "time": [0.0, 0.001, 0.002],
            "Fx": [1, 2, 3],
            "Fy": 0.0,
            "Fz": 0.0,
            "Tx": 0.0,
            "Ty": 0.0,
            "Tz": 0.5,
            "label": ["a", "b", "c"],
        }
    )
    df.to_parquet(path)
    log = read_table(path)
    assert list(log.streams) == ["wrench"]
    assert log["wrench"].t_ns.tolist() == [0, 1_000_000, 2_000_000]  # round(t * 1e9)
    assert log["wrench"].column("fx").tolist() == [1.0, 2.0, 3.0]
    assert log.metadata["source"] == str(path)
    assert any("'label'" in w for w in log.warnings)


# --------------------------------------------------------------------------- CSV round trip


def test_csv_round_trip_of_values(tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    raw = rng.integers(0, 2**64, size=(40, 3), dtype=np.uint64).view(np.float64)
    raw[~np.isfinite(raw)] = 1.0
    raw[0, 0], raw[1, 1], raw[2, 2] = -0.0, 5e-324, np.nan  # one NaN in a sample that has values
    log = Log.from_streams(
        [
            Stream("human/wrench", np.arange(10) * 3, rng.normal(size=(10, 6)), WRENCH_COLUMNS, WRENCH_UNITS),
            Stream("objects/cup/3d", np.arange(40) * 7 + 1, raw, ("a", "b", "c")),
            Stream("clicks", [5, 5, 5, 12], [1.0, 2.0, 3.0, 4.0], ("n",)),  # repeated timestamps
            Stream("empty", np.zeros(0), np.zeros((0, 2)), ("u", "v")),
        ]
    )
    path = tmp_path / "wide.csv"
    write_csv(log, path)
    back = read_table(path)
    assert list(back.streams) == list(log.streams)
    for name, s in log.streams.items():
        b = back[name]
        assert b.columns == s.columns
        assert b.t_ns.tolist() == s.t_ns.tolist()
        assert np.array_equal(_bits(b.values), _bits(s.values)), name
    assert back["human/wrench"].units == WRENCH_UNITS  # canonical column sets get SI units back
    assert path.read_text().splitlines()[0].startswith('"t_ns","clicks:n"')


# --------------------------------------------------------------------------- conventions


def test_wrench_columns_with_time_in_seconds(tmp_path: Path) -> None:
    path = _write(
        tmp_path,
        "w.csv",
        "time,Fx,Fy,Fz,Tx,Ty,Tz\n0.001,1.5,-2,3e2,0.25,0,-0.0\n1700000000.123456789,1,2,3,4,5,6\n",
    )
    log = read_table(path)
    assert list(log.streams) == ["wrench"]
    w = log["wrench"]
    assert w.columns == WRENCH_COLUMNS and w.units == WRENCH_UNITS
    # digits converted exactly: float arithmetic would be off by tens of ns for the second one
    assert w.t_ns.tolist() == [1_000_000, 1_700_000_000_123_456_789]
    assert w.values.tolist() == [[1.5, -2.0, 300.0, 0.25, 0.0, -0.0], [1, 2, 3, 4, 5, 6]]
    assert log.metadata == {"source": str(path)}


@pytest.mark.parametrize(
    ("header", "cell", "ns"),
    [
        ("t_ns", "123456789012", 123456789012),
        ("time_ms", "1.5", 1_500_000),
        ("time_us", "-2", -2000),
        ("TIMESTAMP", "2.0000000005", 2_000_000_000),
        ("t", "1e-3", 1_000_000),
    ],
)
def test_time_column_names_and_units(tmp_path: Path, header: str, cell: str, ns: int) -> None:
    log = read_table(_write(tmp_path, "t.csv", f"{header},value\n{cell},1\n"))
    assert log["value"].t_ns.tolist() == [ns]


def test_prefixed_wrenches_and_torque_names(tmp_path: Path) -> None:
    cols = [f"{who}_{c}" for who in ("human", "robot") for c in ("Fx", "Fy", "Fz", "Mx", "My", "Mz")]
    rows = [[0.0, *range(12)], [0.5, *range(100, 112)]]
    text = ",".join(["t", *cols]) + "\n" + "\n".join(",".join(map(str, r)) for r in rows) + "\n"
    log = read_table(_write(tmp_path, "hr.csv", text))
    assert list(log.streams) == ["human/wrench", "robot/wrench"]
    assert log["human/wrench"].columns == WRENCH_COLUMNS
    assert log["robot/wrench"].values.tolist() == [[6, 7, 8, 9, 10, 11], [106, 107, 108, 109, 110, 111]]
    assert log["robot/wrench"].t_ns.tolist() == [0, 500_000_000]


def test_pose_and_twist_columns(tmp_path: Path) -> None:
    text = (
        "time,hand_x,hand_y,hand_z,hand_qx,hand_qy,hand_qz,hand_qw,vx,vy,vz,wx,wy,wz,hand_extra\n"
        "0,1,2,3,0,0,0,1,0.1,0.2,0.3,0,0,1,9\n"
    )
    log = read_table(_write(tmp_path, "p.csv", text))
    assert list(log.streams) == ["hand/pose", "hand_extra", "twist"]
    assert log["hand/pose"].columns == POSE_COLUMNS and log["hand/pose"].units == POSE_UNITS
    assert log["hand/pose"].values.tolist() == [[1, 2, 3, 0, 0, 0, 1]]
    assert log["twist"].units == ("m/s",) * 3 + ("rad/s",) * 3
    assert log["hand_extra"].columns == ("hand_extra",)


def test_spaced_header_iso_times_and_pandas_index(tmp_path: Path) -> None:
    text = ",timestamp, Fx, Fy, Fz, Tx, Ty, Tz\n0,2024-01-01T00:00:00.5,1,2,3,4,5,6\n"
    log = read_table(_write(tmp_path, "s.csv", text))
    assert list(log.streams) == ["wrench"]
    assert log["wrench"].t_ns.tolist() == [1_704_067_200_500_000_000]  # naive ISO time is UTC
    assert list(log.warnings) == ["column 1 has no name; skipped"]


def test_incomplete_set_stays_single_columns(tmp_path: Path) -> None:
    log = read_table(_write(tmp_path, "f.csv", "time,Fx,Fy,Fz\n0,1,2,3\n"))
    assert list(log.streams) == ["Fx", "Fy", "Fz"]


def test_wide_csv_of_several_rates_drops_empty_rows(tmp_path: Path) -> None:
    text = "t_ns,fast:a,slow:b,slow:c\n0,1,10,\n1,2,,\n2,3,,NaN\n3,4,11,nan\n"
    log = read_table(_write(tmp_path, "rates.csv", text))
    assert log["fast"].t_ns.tolist() == [0, 1, 2, 3]
    assert log["slow"].t_ns.tolist() == [0, 3]
    assert np.array_equal(log["slow"].values, [[10, np.nan], [11, np.nan]], equal_nan=True)


def test_text_column_is_skipped_with_a_warning(tmp_path: Path) -> None:
    log = read_table(_write(tmp_path, "n.csv", "time,a,note\n0,1,\n1,2,started\n"))
    assert list(log.streams) == ["a"]
    assert list(log.warnings) == ["column 'note' holds text ('started' in row 3); skipped"]


def test_header_without_rows_gives_empty_streams(tmp_path: Path) -> None:
    log = read_table(_write(tmp_path, "h.csv", "time,Fx,Fy,Fz,Tx,Ty,Tz,extra\n"))
    assert list(log.streams) == ["extra", "wrench"]
    assert len(log["wrench"]) == 0 and log["wrench"].values.shape == (0, 6)


# --------------------------------------------------------------------------- mapping and rate


def test_mapping_renames_scales_and_offsets(tmp_path: Path) -> None:
    toml = tmp_path / "map.toml"
    toml.write_text(
        "clock_offset_s = 1.0\n"
        '[table]\ntime_column = "stamp"\ntime_unit = "ms"\n'
        '[[stream]]\ncolumns = ["f1", "f2", "f3", "m1", "m2", "m3"]\nname = "human/wrench"\n'
        'scale = 0.5\nclock_offset_s = 0.25\nframe = "ft_link"\n'
        '[[stream]]\ncolumns = ["px", "py"]\nname = "hand/xy"\nunits = ["mm", "mm"]\n'
        '[[stream]]\ntopic = "/ignored/for/tables"\nname = "whatever"\n',
        encoding="utf-8",
    )
    mapping = load_mapping(toml)
    csv = _write(tmp_path, "m.csv", "stamp,f1,f2,f3,m1,m2,m3,px,py,Fx\n10,2,4,6,8,10,12,1,2,7\n")
    log = read_table(csv, mapping)
    assert list(log.streams) == ["Fx", "hand/xy", "human/wrench"]
    w = log["human/wrench"]
    assert w.columns == WRENCH_COLUMNS and w.units == WRENCH_UNITS and w.frame == "ft_link"
    assert w.values.tolist() == [[1, 2, 3, 4, 5, 6]]
    assert w.t_ns.tolist() == [10_000_000 + 1_250_000_000]  # the mapping's offset plus the entry's
    xy = log["hand/xy"]
    assert xy.columns == ("px", "py") and xy.units == ("mm", "mm") and xy.t_ns.tolist() == [1_010_000_000]
    assert log["Fx"].t_ns.tolist() == [1_010_000_000]  # the mapping's offset applies to every stream
    assert log.metadata["mapping"] == str(toml)


def test_mapping_naming_a_missing_column(tmp_path: Path) -> None:
    toml = tmp_path / "map.toml"
    toml.write_text('[[stream]]\ncolumns = ["nope"]\nname = "x"\n', encoding="utf-8")
    with pytest.raises(LogReadError, match="no free column 'nope'"):
        read_table(_write(tmp_path, "a.csv", "time,a\n0,1\n"), load_mapping(toml))


def test_rate_without_time_column(tmp_path: Path) -> None:
    csv = _write(tmp_path, "r.csv", "a\n1\n2\n3\n4\n")
    assert read_table(csv, rate_hz=3.0)["a"].t_ns.tolist() == [0, 333_333_333, 666_666_667, 1_000_000_000]
    toml = tmp_path / "rate.toml"
    toml.write_text("[table]\nrate_hz = 1000.0\n", encoding="utf-8")
    assert read_table(csv, load_mapping(toml))["a"].t_ns.tolist() == [0, 1_000_000, 2_000_000, 3_000_000]
    assert read_table(csv, load_mapping(toml), rate_hz=1.0)["a"].t_ns[-1] == 3_000_000_000  # argument wins
    with pytest.raises(LogReadError, match="no time column .* and no rate"):
        read_table(csv)


# --------------------------------------------------------------------------- errors and salvage

_BAD = "time,Fx,Fy,Fz,Tx,Ty,Tz\n0,1,2,3,4,5,6\n1,1,2,3,4,5,6\n2,1,abc,3,4,5,6\n3,1,2,3,4,5,6\n"


def test_non_numeric_cell_is_named_by_row_and_column(tmp_path: Path) -> None:
    path = _write(tmp_path, "bad.csv", _BAD)
    with pytest.raises(LogReadError) as err:
        read_table(path)
    # header is row 1, so the third data row is row 4
    assert str(err.value) == f"{path}: row 4, column Fy: not a number: 'abc'"
    assert err.value.place == "row 4, column Fy"


def test_salvage_keeps_rows_before_the_bad_one(tmp_path: Path) -> None:
    log = read_table(_write(tmp_path, "bad.csv", _BAD), salvage=True)
    assert log["wrench"].t_ns.tolist() == [0, 1_000_000_000]
    assert list(log.warnings) == [
        "row 4, column Fy: not a number: 'abc'; kept 2 rows, dropped 2 from there on"
    ]


def test_bad_time_cell(tmp_path: Path) -> None:
    path = _write(tmp_path, "t.csv", "time,a\n0,1\n,2\n")
    with pytest.raises(LogReadError, match=r"row 3, column time: no time"):
        read_table(path)


def test_truncated_last_row(tmp_path: Path) -> None:
    path = _write(tmp_path, "cut.csv", "time,a,b\n0,1,2\n1,3,4\n2,5")
    with pytest.raises(LogReadError) as err:
        read_table(path)
    assert err.value.place == "row 4"
    log = read_table(path, salvage=True)
    assert log["a"].values.ravel().tolist() == [1.0, 3.0]
    assert list(log.warnings) == [
        "row 4: 2 fields where the header has 3; kept 2 rows, dropped 1 from there on"
    ]


def test_empty_and_missing_files(tmp_path: Path) -> None:
    empty = _write(tmp_path, "empty.csv", "")
    with pytest.raises(LogReadError, match="file is empty"):
        read_table(empty)
    with pytest.raises(LogReadError, match="no header row"):
        read_table(_write(tmp_path, "blank.csv", "\n\n"))
    with pytest.raises(LogReadError, match="file not found") as err:
        read_table(tmp_path / "nowhere.csv")
    assert err.value.path == str(tmp_path / "nowhere.csv")


def test_duplicate_header(tmp_path: Path) -> None:
    with pytest.raises(LogReadError, match="column 'a' appears more than once"):
        read_table(_write(tmp_path, "d.csv", "time,a,a\n0,1,2\n"))


# --------------------------------------------------------------------------- property

_names = st.text("abcdefghij/_", min_size=1, max_size=8)
_floats = st.floats(allow_nan=True, allow_infinity=True, width=64)


@st.composite
def _logs(draw: st.DrawFn) -> Log:
    streams = []
    for name in draw(st.lists(_names, max_size=4, unique=True)):
        n = draw(st.integers(0, 6))
        width = draw(st.integers(0, 4))
        t = draw(st.lists(st.integers(-(2**62), 2**62), min_size=n, max_size=n))
        flat = draw(st.lists(_floats, min_size=n * width, max_size=n * width))
        values = np.array(flat, dtype=np.float64).reshape(n, width)
        columns = tuple(f"c{i}" for i in range(width))
        units = tuple(draw(st.sampled_from(["", "N", "m/s"])) for _ in range(width))
        streams.append(Stream(name, t, values, columns, units, draw(st.sampled_from(["", "world"]))))
    events = [
        Event(t, k, {"v": v})
        for t, k, v in draw(
            st.lists(
                st.tuples(st.integers(-(2**40), 2**40), _names, st.integers() | st.text(max_size=5)),
                max_size=3,
            )
        )
    ]
    segments = [
        Segment(a, a + 5, lab) for a, lab in draw(st.lists(st.tuples(st.integers(0, 99), _names), max_size=3))
    ]
    return Log.from_streams(streams, events, segments, {"trial": draw(st.integers(0, 9))})


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(log=_logs())
def test_parquet_round_trip_property(tmp_path: Path, log: Log) -> None:
    path = tmp_path / "p.parquet"
    write_parquet(log, path)
    back = read_table(path)
    assert back == log
    for name, s in log.streams.items():
        assert np.array_equal(_bits(back[name].values), _bits(s.values))
