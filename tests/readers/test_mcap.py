"""Our MCAP reader against mcap's own reader, on public files and on files in every layout."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from rosbags.typesys import Stores, get_typestore

from replay.readers import LogReadError, open_log, open_raw
from replay.readers.mcap import read_mcap
from replay.readers.writers import write_mcap
from replay.testing.synthetic import comanipulation_like
from tests.conftest import real

ROS2 = get_typestore(Stores.ROS2_HUMBLE)
PUBLIC_MCAP = [
    ("cdr_test_mcap", "cdr_test_0.mcap"),
    ("talker_mcap", "talker.mcap"),
    *[("wbag_split_mcap", f"wbag_{i}.mcap") for i in range(5)],
]


def ours(path):
    """(topic, log_time, payload) of every message, via our container reader."""
    raw = read_mcap(path)
    out = []
    for b in raw.batches:
        topic = raw.connections[b.conn].topic
        out += [(topic, int(b.log_time[i]), b.payload(i)) for i in range(len(b))]
    return raw, sorted(out)


def theirs(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        msgs = sorted((c.topic, m.log_time, bytes(m.data)) for _, c, m in reader.iter_messages())
        summary = reader.get_summary()
    return summary, msgs


@pytest.mark.parametrize(("folder", "name"), PUBLIC_MCAP)
def test_public_mcap_matches_mcap_library(folder, name):
    path = real("ros2", folder, name)
    raw, mine = ours(path)
    summary, ref = theirs(path)
    assert mine == ref
    assert {c.topic: (c.msgtype, c.encoding) for c in raw.connections.values()} == {
        c.topic: (summary.schemas[c.schema_id].name, c.message_encoding) for c in summary.channels.values()
    }
    assert raw.indexed_counts == dict(summary.statistics.channel_message_counts)


def test_public_cdr_test_values_equal_rosbags_deserialiser():
    path = real("ros2", "cdr_test_mcap", "cdr_test_0.mcap")
    log = open_log(path)
    raw = read_mcap(path)
    for b in raw.batches:
        conn = raw.connections[b.conn]
        stream = log[conn.topic.lstrip("/")]
        for i in range(len(b)):
            msg = raw.typestore.deserialize_cdr(b.payload(i), conn.msgtype)
            if conn.msgtype == "test_msgs/msg/BasicTypes":
                row = dict(zip(stream.columns, stream.values[i], strict=True))
                assert row["float64_value"] == msg.float64_value
                assert row["int64_value"] == float(msg.int64_value)
                assert row["uint8_value"] == msg.uint8_value
                assert row["bool_value"] == float(msg.bool_value)
            else:
                cols = [c for c in stream.columns if c.startswith("float64_values[")]
                got = stream.values[i, [stream.columns.index(c) for c in cols]]
                np.testing.assert_array_equal(got, msg.float64_values)


def test_public_talker_strings_become_events():
    log = open_log(real("ros2", "talker_mcap", "talker.mcap"))
    texts = [e.data["data"] for e in log.events if e.kind == "/topic"]
    assert len(texts) == 10 and texts[0] == "Hello, world! 0"


def _write_raw(path, compression, chunked, payloads, encoding="cdr", schema=True):
    with open(path, "wb") as f:
        w = Writer(f, compression=compression, use_chunking=chunked, chunk_size=256)
        w.start(profile="ros2", library="test")
        if schema:
            text, _ = ROS2.generate_msgdef("geometry_msgs/msg/WrenchStamped", ros_version=2)
            sid = w.register_schema("geometry_msgs/msg/WrenchStamped", "ros2msg", text.encode())
        else:
            sid = 0
        ch = w.register_channel("/ft", encoding, sid)
        for i, p in enumerate(payloads):
            w.add_message(ch, log_time=1000 + i, data=p, publish_time=1000 + i)
        w.finish()


def _wrench_payloads(n):
    T = ROS2.types
    out = []
    for i in range(n):
        h = T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](1, i), "ft" * (i % 3))
        v = T["geometry_msgs/msg/Vector3"]
        msg = T["geometry_msgs/msg/WrenchStamped"](h, T["geometry_msgs/msg/Wrench"](v(i, 2, 3), v(4, 5, -i)))
        out.append(bytes(ROS2.serialize_cdr(msg, "geometry_msgs/msg/WrenchStamped")))
    return out


@pytest.mark.parametrize("compression", [CompressionType.NONE, CompressionType.LZ4, CompressionType.ZSTD])
@pytest.mark.parametrize("chunked", [True, False])
def test_every_layout_reads_the_same(tmp_path, compression, chunked):
    path = tmp_path / "w.mcap"
    _write_raw(path, compression, chunked, _wrench_payloads(50))
    log = open_log(path)
    s = log["ft"]
    assert s.columns == ("fx", "fy", "fz", "tx", "ty", "tz")
    np.testing.assert_array_equal(s.column("fx"), np.arange(50))
    np.testing.assert_array_equal(s.column("tz"), -np.arange(50))
    np.testing.assert_array_equal(s.t_ns, 1_000_000_000 + np.arange(50))  # header stamps, not log time
    assert s.frame == "" and any("frame changes" in w for w in log.warnings)


def test_json_channel_is_decoded(tmp_path):
    path = tmp_path / "j.mcap"
    payloads = [json.dumps({"force": {"x": i, "y": 0.5}, "note": "n"}).encode() for i in range(5)]
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("Force", "jsonschema", b"{}")
        ch = w.register_channel("/json", "json", sid)
        for i, p in enumerate(payloads):
            w.add_message(ch, log_time=i, data=p, publish_time=i)
        w.finish()
    s = open_log(path)["json"]
    assert s.columns == ("force.x", "force.y")
    np.testing.assert_array_equal(s.column("force.x"), np.arange(5))


def test_schemaless_channel_is_counted_not_decoded(tmp_path):
    path = tmp_path / "s.mcap"
    _write_raw(path, CompressionType.ZSTD, True, [b"\x01\x02"] * 3, encoding="raw", schema=False)
    info_log = open_log(path)
    assert "ft" not in info_log.streams
    assert any("counted, not decoded" in w for w in info_log.warnings)


def test_time_range_skips_chunks(written, long_log):
    t0 = long_log.start_ns
    raw = read_mcap(written, time_range=(t0, t0 + 100_000_000))
    n = sum(len(b) for b in raw.batches)
    assert 0 < n < sum(len(s) for s in long_log.streams.values()) / 2


# -- damage ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def long_log():
    return comanipulation_like(20.0, seed=3)  # several MCAP chunks


@pytest.fixture(scope="module")
def written(tmp_path_factory, long_log):
    path = tmp_path_factory.mktemp("mcap") / "ok.mcap"
    write_mcap(long_log, path)
    assert len(_chunk_offsets(path)) >= 3
    return path


def _chunk_offsets(path):
    with open(path, "rb") as f:
        return [ci.chunk_start_offset for ci in make_reader(f).get_summary().chunk_indexes]


def test_truncated_file_names_file_and_offset(tmp_path, written):
    data = written.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(LogReadError) as exc:
        open_log(cut)
    text = str(exc.value)
    assert str(cut) in text and "byte " in text and "truncated" in text


def test_truncated_file_salvages_a_prefix(tmp_path, written, long_log):
    data = written.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    log = open_log(cut, salvage=True)
    s, full = log["human/wrench"], long_log["human/wrench"]
    assert 0 < len(s) < len(full)
    np.testing.assert_array_equal(s.values, full.values[: len(s)])
    assert any("dropped" in w for w in log.warnings)


def test_bad_crc_is_reported(tmp_path, written):
    data = bytearray(written.read_bytes())
    off = _chunk_offsets(written)[0]
    # the chunk record: opcode, length, start, end, size, crc (at byte 9 + 24 of the record)
    data[off + 9 + 24] ^= 0xFF
    bad = tmp_path / "crc.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(LogReadError, match=f"chunk at byte {off}.*CRC"):
        open_log(bad)


def test_corrupt_chunk_is_reported(tmp_path, written):
    data = bytearray(written.read_bytes())
    off = _chunk_offsets(written)[1]
    for i in range(off + 80, off + 120):
        data[i] ^= 0x5A
    bad = tmp_path / "corrupt.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(LogReadError, match=f"chunk at byte {off}"):
        open_log(bad)


def test_empty_and_missing_and_wrong_magic(tmp_path):
    empty = tmp_path / "e.mcap"
    empty.write_bytes(b"")
    with pytest.raises(LogReadError, match="empty"):
        open_log(empty)
    with pytest.raises(LogReadError, match="no such file"):
        open_log(tmp_path / "missing.mcap")
    with pytest.raises(LogReadError, match="magic"):
        read_mcap_path = tmp_path / "m.mcap"
        read_mcap_path.write_bytes(b"\x89MCAX0\r\n" + b"\0" * 40)
        read_mcap(read_mcap_path)


def test_open_raw_detects_by_content_not_suffix(tmp_path, written):
    renamed = tmp_path / "really_mcap.bag"
    shutil.copy(written, renamed)
    assert open_raw(renamed).format == "mcap"


def test_payload_that_does_not_decode_names_the_topic(tmp_path):
    path = tmp_path / "p.mcap"
    payloads = _wrench_payloads(20)
    payloads[15] = payloads[15][:-10]  # cut short: the container is fine, the message is not
    _write_raw(path, CompressionType.ZSTD, True, payloads)
    with pytest.raises(LogReadError, match=r"topic /ft: message \d+: payload too short"):
        open_log(path)
    salvaged = open_log(path, salvage=True)  # that message alone is dropped, the ones after it kept
    np.testing.assert_array_equal(salvaged["ft"].column("fx"), np.delete(np.arange(20), 15))
    assert any("payload too short" in w and "dropped, the other" in w for w in salvaged.warnings)


def test_ros1msg_channels_in_mcap(tmp_path):
    ros1 = get_typestore(Stores.ROS1_NOETIC)
    T = ros1.types
    text, _ = ros1.generate_msgdef("geometry_msgs/msg/TwistStamped", ros_version=1)
    path = tmp_path / "r1.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros1", library="test")
        sid = w.register_schema("geometry_msgs/TwistStamped", "ros1msg", text.encode())
        ch = w.register_channel("/cmd", "ros1", sid)
        for i in range(5):
            h = T["std_msgs/msg/Header"](seq=i, stamp=T["builtin_interfaces/msg/Time"](2, i), frame_id="base")
            v = T["geometry_msgs/msg/Vector3"]
            msg = T["geometry_msgs/msg/TwistStamped"](
                h, T["geometry_msgs/msg/Twist"](v(i, 0, 0), v(0, 0, -i))
            )
            w.add_message(
                ch,
                log_time=i,
                data=bytes(ros1.serialize_ros1(msg, "geometry_msgs/msg/TwistStamped")),
                publish_time=i,
            )
        w.finish()
    s = open_log(path)["cmd"]
    assert s.columns == ("vx", "vy", "vz", "wx", "wy", "wz") and s.frame == "base"
    np.testing.assert_array_equal(s.column("vx"), np.arange(5))
    np.testing.assert_array_equal(s.column("wz"), -np.arange(5))
    np.testing.assert_array_equal(s.t_ns, 2_000_000_000 + np.arange(5))


def test_stamps_going_back_repeating_or_pausing_are_reported_not_changed(tmp_path):
    from replay.log import WRENCH_COLUMNS, Log, Stream

    t = np.array([0, 1, 2, 2, 1, 3, 4, 5, 6, 7, 8, 9, 60], dtype=np.int64) * 10_000_000 + 10**9
    s = Stream("w", t, np.arange(len(t) * 6, dtype=float).reshape(-1, 6), WRENCH_COLUMNS)
    path = tmp_path / "odd.mcap"
    write_mcap(Log.from_streams([s]), path)
    back = open_log(path, mapping=None)
    np.testing.assert_array_equal(back["w"].t_ns, t)  # kept as recorded
    text = " ".join(back.warnings)
    assert "go backwards (first at sample 4)" in text and "1 duplicate" in text and "gaps" in text


def test_windows_add_up_to_the_whole_log(tmp_path):
    from replay.log import concat_streams
    from replay.readers import iter_windows

    log = comanipulation_like(6.0, seed=2)
    path = tmp_path / "w.mcap"
    write_mcap(log, path)
    windows = list(iter_windows(path, 1.0))
    assert len(windows) >= 6
    for name in log.streams:
        joined = concat_streams([w.log[name] for w in windows])
        np.testing.assert_array_equal(joined.t_ns, log[name].t_ns)
        np.testing.assert_array_equal(joined.values, log[name].values)
