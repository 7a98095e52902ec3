"""Tests of the ROS1 bag reader against public bags and rosbags' own reader.

The public bags (cruise-automation/rosbag.js fixtures, see shared/realdata/SOURCES.md) are
read by ``read_ros1`` and by ``rosbags.rosbag1.Reader``; both must agree on connections,
counts, log times and payload bytes. Small bags built here cover what the public ones do
not: messages outside chunks, unindexed bags, undefined connections, odd compressions.
"""

from __future__ import annotations

import bz2
import re
import struct
from collections import Counter, defaultdict
from pathlib import Path

import lz4.frame
import numpy as np
import pytest
from rosbags.rosbag1 import Reader, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from replay.readers import open_log
from replay.readers.columnar import decode_columns
from replay.readers.errors import LogReadError
from replay.readers.raw import RawLog
from replay.readers.rosbag1 import UNSORTED_WARNING, read_ros1, ros1_msgtype

REAL = Path(__file__).resolve().parents[2].parent / "shared" / "realdata"
ROS1 = REAL / "ros1"

BAGS = ["example.bag", "example-bz2.bag", "example-lz4.bag", "example-unsorted-chunks.bag", "no-messages.bag"]

Msg = tuple[int, str, int, bytes]  # (connection id, topic, log time ns, payload)


def real(name: str) -> Path:
    path = ROS1 / name
    if not path.exists():
        pytest.skip(f"public test bag {path} is not here (see shared/realdata/SOURCES.md)")
    return path


def ours(path: Path, salvage: bool = False) -> tuple[RawLog, list[Msg]]:
    """Every message read_ros1 gives, in the order the batches come."""
    log = read_ros1(path, salvage=salvage)
    msgs: list[Msg] = []
    for batch in log.batches:
        assert batch.buf.dtype == np.uint8 and batch.buf.ndim == 1
        assert batch.starts.dtype == np.int64 and batch.sizes.dtype == np.int64
        assert batch.log_time.dtype == np.int64
        assert len(batch.starts) == len(batch.sizes) == len(batch)
        assert np.all(batch.starts + batch.sizes <= batch.buf.shape[0])
        topic = log.connections[batch.conn].topic
        msgs += [(batch.conn, topic, int(batch.log_time[i]), batch.payload(i)) for i in range(len(batch))]
    return log, msgs


def theirs(path: Path) -> tuple[set[tuple[str, str]], Counter, list[tuple[str, int, bytes]]]:
    """rosbags' reading: (topic, type) pairs, index counts per topic, messages."""
    with Reader(path) as reader:
        kinds = {(c.topic, c.msgtype) for c in reader.connections}
        counts: Counter = Counter()
        for c in reader.connections:
            counts[c.topic] += c.msgcount
        msgs = [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]
    return kinds, counts, msgs


def per_connection(msgs: list[Msg]) -> dict[int, list[Msg]]:
    out: dict[int, list[Msg]] = defaultdict(list)
    for m in msgs:
        out[m[0]].append(m)
    return out


# ---- the public bags ----------------------------------------------------------------


@pytest.mark.parametrize("name", BAGS)
def test_real_bag_agrees_with_rosbags(name: str) -> None:
    path = real(name)
    log, msgs = ours(path)
    kinds, index_counts, ref = theirs(path)

    assert log.format == "ros1" and log.path == str(path)
    assert {(c.topic, c.msgtype) for c in log.connections.values()} == kinds
    assert all(c.encoding == "ros1" for c in log.connections.values())
    assert Counter(m[1] for m in msgs) == Counter(m[0] for m in ref)
    # log times, then payloads message by message, in one order both readers can give
    mine = sorted((topic, t, raw) for _, topic, t, raw in msgs)
    assert [m[:2] for m in mine] == sorted(m[:2] for m in ref)
    assert mine == sorted(ref)
    # what the chunk info records state matches rosbags' reading of the index
    indexed: Counter = Counter()
    for conn, n in log.indexed_counts.items():
        indexed[log.connections[conn].topic] += n
    assert +indexed == +index_counts


@pytest.mark.parametrize("name", ["example.bag", "example-bz2.bag", "example-lz4.bag"])
def test_real_bag_registers_every_type(name: str) -> None:
    log = read_ros1(real(name))
    for conn in log.connections.values():
        assert conn.msgtype in log.typestore.fielddefs, conn
    assert not log.warnings


def test_unsorted_chunks_warn_and_keep_file_order() -> None:
    log, msgs = ours(real("example-unsorted-chunks.bag"))
    times = [t for _, _, t, _ in msgs]
    assert times != sorted(times)  # batches come in file order
    assert sorted(times) == [1_000_000_000, 2_000_000_000, 3_000_000_000]
    assert UNSORTED_WARNING in log.warnings


def test_sorted_bag_has_no_order_warning() -> None:
    log, _ = ours(real("example.bag"))
    assert UNSORTED_WARNING not in log.warnings


def test_empty_file_says_it_is_empty() -> None:
    path = real("empty-file.bag")
    for salvage in (False, True):
        with pytest.raises(LogReadError, match="empty") as err:
            read_ros1(path, salvage=salvage)
        assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_no_messages_bag() -> None:
    path = real("no-messages.bag")
    log, msgs = ours(path)
    kinds, _, _ = theirs(path)
    assert msgs == []
    assert {(c.topic, c.msgtype) for c in log.connections.values()} == kinds
    assert log.indexed_counts == {} and log.warnings == []


def test_connections_without_messages(tmp_path: Path) -> None:
    path = tmp_path / "conns.bag"
    store = get_typestore(Stores.ROS1_NOETIC)
    with Writer(path) as writer:
        writer.add_connection("/wrench", "geometry_msgs/msg/WrenchStamped", typestore=store)
        writer.add_connection("/twist", "geometry_msgs/msg/Twist", typestore=store)
    log, msgs = ours(path)
    assert msgs == []
    assert {(c.topic, c.msgtype) for c in log.connections.values()} == {
        ("/wrench", "geometry_msgs/msg/WrenchStamped"),
        ("/twist", "geometry_msgs/msg/Twist"),
    }


# ---- decoding the payloads ------------------------------------------------------------


def reference_store(path: Path):
    """A typestore built from rosbags' reading of the bag's connections."""
    store = get_typestore(Stores.ROS1_NOETIC)
    with Reader(path) as reader:
        for c in reader.connections:
            types = get_types_from_msg(c.msgdef.data, c.msgtype)
            store.register({k: v for k, v in types.items() if k not in store.fielddefs})
        msgs = [(c.topic, c.msgtype, t, bytes(raw)) for c, t, raw in reader.messages()]
    return store, msgs


@pytest.mark.parametrize("name", ["example.bag", "example-lz4.bag"])
def test_decoded_values_match_rosbags(name: str) -> None:
    path = real(name)
    log, msgs = ours(path)
    store, ref = reference_store(path)
    by_topic = defaultdict(list)
    for _, topic, t, raw in sorted(msgs, key=lambda m: (m[1], m[2], m[3])):
        by_topic[topic].append((t, raw))
    ref_topic = defaultdict(list)
    for topic, msgtype, t, raw in sorted(ref, key=lambda m: (m[0], m[2], m[3])):
        ref_topic[topic].append((msgtype, t, raw))

    twists = [
        log.typestore.deserialize_ros1(raw, "geometry_msgs/msg/Twist")
        for _, raw in by_topic["/turtle1/cmd_vel"]
    ]
    expected = [store.deserialize_ros1(raw, msgtype) for msgtype, _, raw in ref_topic["/turtle1/cmd_vel"]]
    assert len(twists) == 357
    got = np.array(
        [[m.linear.x, m.linear.y, m.linear.z, m.angular.x, m.angular.y, m.angular.z] for m in twists]
    )
    want = np.array(
        [[m.linear.x, m.linear.y, m.linear.z, m.angular.x, m.angular.y, m.angular.z] for m in expected]
    )
    np.testing.assert_array_equal(got, want)
    # and independently of either typestore: a Twist is six little-endian float64
    raw6 = np.array([np.frombuffer(raw, "<f8") for _, raw in by_topic["/turtle1/cmd_vel"]])
    np.testing.assert_array_equal(got, raw6)
    assert np.any(got != 0)

    # turtlesim/Pose is not in the Noetic store: its definition comes from the bag
    poses = [
        log.typestore.deserialize_ros1(raw, "turtlesim/msg/Pose") for _, raw in by_topic["/turtle1/pose"]
    ]
    ref_poses = [store.deserialize_ros1(raw, t) for t, _, raw in ref_topic["/turtle1/pose"]]
    assert [(p.x, p.y, p.theta) for p in poses] == [(p.x, p.y, p.theta) for p in ref_poses]

    # tf/tfMessage nests Header and Transform: check frame names and translations
    tfs = [log.typestore.deserialize_ros1(raw, "tf/msg/tfMessage") for _, raw in by_topic["/tf"]]
    ref_tfs = [store.deserialize_ros1(raw, t) for t, _, raw in ref_topic["/tf"]]
    flat = [
        (x.header.frame_id, x.child_frame_id, x.transform.translation.x) for m in tfs for x in m.transforms
    ]
    ref_flat = [
        (x.header.frame_id, x.child_frame_id, x.transform.translation.x)
        for m in ref_tfs
        for x in m.transforms
    ]
    assert flat == ref_flat and flat


def test_batches_suit_the_bulk_decoder() -> None:
    log = read_ros1(real("example-bz2.bag"))
    twist_conns = {c.id for c in log.connections.values() if c.msgtype == "geometry_msgs/msg/Twist"}
    seen = 0
    for batch in log.batches:
        if batch.conn not in twist_conns:
            continue
        cols = decode_columns(
            log.typestore, "geometry_msgs/msg/Twist", "ros1", batch.buf, batch.starts, batch.sizes
        )
        for i in range(len(batch)):
            msg = log.typestore.deserialize_ros1(batch.payload(i), "geometry_msgs/msg/Twist")
            assert cols["linear.x"][i] == msg.linear.x and cols["angular.z"][i] == msg.angular.z
        seen += len(batch)
    assert seen == 357 + 208


# ---- damage ---------------------------------------------------------------------------

# example.bag: bag header to 4117, one uncompressed chunk to 752271, index data records,
# the index section (connections from 856695, chunk info from 868196) to 868400
CUTS = [4117, 4140, 4200, 100_000, 400_000, 752_271, 760_000, 860_000, 868_250, 868_399]


def assert_prefix_of(part: list[Msg], full: list[Msg]) -> None:
    """Per connection, the salvaged messages are the first ones of the full read."""
    got, want = per_connection(part), per_connection(full)
    for conn, msgs in got.items():
        assert msgs == want[conn][: len(msgs)], conn


@pytest.mark.parametrize("cut", CUTS)
def test_truncated_bag(tmp_path: Path, cut: int) -> None:
    src = real("example.bag").read_bytes()
    _, full = ours(real("example.bag"))
    path = tmp_path / "cut.bag"
    path.write_bytes(src[:cut])

    with pytest.raises(LogReadError) as err:
        ours(path)
    text = str(err.value)
    assert str(path) in text and re.search(r"byte \d+", text) and "\n" not in text

    log, part = ours(path, salvage=True)
    assert_prefix_of(part, full)
    assert any(re.search(r"byte \d+", w) and "dropped" in w for w in log.warnings), log.warnings
    if 10_000 < cut < 752_271:  # inside the uncompressed chunk: its whole records are kept
        assert 0 < len(part) < len(full)
    if cut >= 752_271:  # the chunk is whole: only index records are lost
        assert len(part) == len(full)


@pytest.mark.parametrize("name", ["example-bz2.bag", "example-lz4.bag"])
@pytest.mark.parametrize("frac", [0.3, 0.7, 0.999])
def test_truncated_compressed_bag(tmp_path: Path, name: str, frac: float) -> None:
    src = real(name).read_bytes()
    _, full = ours(real(name))
    path = tmp_path / name
    path.write_bytes(src[: int(len(src) * frac)])
    with pytest.raises(LogReadError, match=r"byte \d+"):
        ours(path)
    log, part = ours(path, salvage=True)
    assert_prefix_of(part, full)
    assert log.warnings


def test_header_damage_raises_even_when_salvaging(tmp_path: Path) -> None:
    src = real("example.bag").read_bytes()
    for name, data, pattern in [
        ("short.bag", src[:60], "byte 13"),
        ("magic.bag", b"#ROSBAG V1.2\n" + src[13:], "version 1.2"),
        ("other.bag", b"PK\x03\x04" + src[4:], "not a ROS1 bag"),
    ]:
        path = tmp_path / name
        path.write_bytes(data)
        for salvage in (False, True):
            with pytest.raises(LogReadError, match=pattern):
                read_ros1(path, salvage=salvage)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(LogReadError, match="no such file"):
        read_ros1(tmp_path / "nothing.bag")


def test_corrupt_bz2_chunk(tmp_path: Path) -> None:
    src = bytearray(real("example-bz2.bag").read_bytes())
    src[100_000:100_016] = bytes(b ^ 0xFF for b in src[100_000:100_016])  # inside the chunk's data
    path = tmp_path / "corrupt.bag"
    path.write_bytes(bytes(src))
    with pytest.raises(LogReadError, match="chunk at byte 4117") as err:
        ours(path)
    assert str(path) in str(err.value)
    log, part = ours(path, salvage=True)
    assert part == []  # its only chunk is dropped whole: nothing in it can be trusted
    assert any("chunk at byte 4117" in w and "dropped" in w for w in log.warnings)


# ---- small bags built here --------------------------------------------------------------


def u32(v: int) -> bytes:
    return struct.pack("<I", v)


def fields(**kv: bytes) -> bytes:
    return b"".join(u32(len(k) + 1 + len(v)) + k.encode() + b"=" + v for k, v in kv.items())


def record(header: bytes, data: bytes = b"") -> bytes:
    return u32(len(header)) + header + u32(len(data)) + data


def bag_header(index_pos: int = 0) -> bytes:
    return record(
        fields(op=b"\x03", index_pos=struct.pack("<Q", index_pos), conn_count=u32(0), chunk_count=u32(0)),
        b" " * 64,
    )


def connection(conn: int, topic: str, rostype: str, msgdef: str) -> bytes:
    data = fields(
        topic=topic.encode(), type=rostype.encode(), md5sum=b"*", message_definition=msgdef.encode()
    )
    return record(fields(op=b"\x07", conn=u32(conn), topic=topic.encode()), data)


def message(conn: int, t_ns: int, payload: bytes) -> bytes:
    time = struct.pack("<II", t_ns // 1_000_000_000, t_ns % 1_000_000_000)
    return record(fields(op=b"\x02", conn=u32(conn), time=time), payload)


def chunk(records: bytes, compression: str = "none") -> bytes:
    if compression == "bz2":
        data = bz2.compress(records)
    elif compression == "lz4":
        data = lz4.frame.compress(records)
    else:
        data = records
    return record(fields(op=b"\x05", compression=compression.encode(), size=u32(len(records))), data)


def ros1_string(text: str) -> bytes:
    return u32(len(text)) + text.encode()


MAGIC = b"#ROSBAG V2.0\n"
STRING_DEF = "string data\n"


def test_messages_outside_chunks(tmp_path: Path) -> None:
    path = tmp_path / "loose.bag"
    body = connection(0, "/chat", "std_msgs/String", STRING_DEF)
    body += b"".join(message(0, 10**9 + i, ros1_string(f"hello {i}")) for i in range(5))
    path.write_bytes(MAGIC + bag_header() + body)
    log, msgs = ours(path)
    assert log.connections[0].msgtype == "std_msgs/msg/String"
    assert [t for _, _, t, _ in msgs] == [10**9 + i for i in range(5)]
    texts = [log.typestore.deserialize_ros1(raw, "std_msgs/msg/String").data for *_, raw in msgs]
    assert texts == [f"hello {i}" for i in range(5)]


@pytest.mark.parametrize("compression", ["none", "bz2", "lz4"])
def test_unindexed_bag_finds_connections_in_chunks(tmp_path: Path, compression: str) -> None:
    path = tmp_path / "unindexed.bag"
    inner = connection(3, "/chat", "std_msgs/String", STRING_DEF)
    inner += b"".join(message(3, 5 * 10**9 + i, ros1_string("x" * i)) for i in range(4))
    inner2 = connection(4, "/other", "std_msgs/String", STRING_DEF) + message(4, 6 * 10**9, ros1_string("y"))
    inner2 += message(3, 6 * 10**9 + 1, ros1_string("z"))
    path.write_bytes(MAGIC + bag_header(0) + chunk(inner, compression) + chunk(inner2, compression))
    log = read_ros1(path)
    assert log.connections == {}  # nothing known before the walk: there is no index
    batches = list(log.batches)
    assert sorted(log.connections) == [3, 4]
    assert [(b.conn, len(b)) for b in batches] == [(3, 4), (4, 1), (3, 1)]
    assert log.indexed_counts == {} and log.warnings == []


def test_undefined_connection(tmp_path: Path) -> None:
    path = tmp_path / "undefined.bag"
    inner = connection(0, "/chat", "std_msgs/String", STRING_DEF)
    inner += (
        message(0, 1, ros1_string("a")) + message(0, 2, ros1_string("b")) + message(7, 3, ros1_string("c"))
    )
    path.write_bytes(MAGIC + bag_header() + chunk(inner))
    with pytest.raises(LogReadError, match=r"chunk at byte \d+, record 4: message for connection 7"):
        ours(path)
    log, msgs = ours(path, salvage=True)
    assert [t for _, _, t, _ in msgs] == [1, 2]
    assert any("connection 7" in w for w in log.warnings)


def test_unknown_compression(tmp_path: Path) -> None:
    path = tmp_path / "zstd.bag"
    inner = connection(0, "/chat", "std_msgs/String", STRING_DEF) + message(0, 1, ros1_string("a"))
    raw = chunk(inner).replace(b"compression=none", b"compression=zstd")
    path.write_bytes(MAGIC + bag_header() + raw)
    with pytest.raises(LogReadError, match="unknown chunk compression 'zstd'"):
        ours(path)


def test_conflicting_definition_keeps_the_store_one(tmp_path: Path) -> None:
    path = tmp_path / "clash.bag"
    body = connection(0, "/chat", "std_msgs/String", "int32 data\n") + message(0, 1, ros1_string("a"))
    path.write_bytes(MAGIC + bag_header() + chunk(body))
    log, msgs = ours(path)
    assert len(msgs) == 1
    assert any("std_msgs/msg/String" in w for w in log.warnings)
    assert log.typestore.deserialize_ros1(msgs[0][3], "std_msgs/msg/String").data == "a"


@pytest.mark.parametrize(
    "compression",
    [None, Writer.CompressionFormat.BZ2, Writer.CompressionFormat.LZ4],
    ids=["none", "bz2", "lz4"],
)
def test_many_chunks_written_by_rosbags(tmp_path: Path, compression) -> None:
    path = tmp_path / "many.bag"
    store = get_typestore(Stores.ROS1_NOETIC)
    Wrench = store.types["geometry_msgs/msg/Wrench"]
    Vector3 = store.types["geometry_msgs/msg/Vector3"]
    writer = Writer(path)
    if compression is not None:
        writer.set_compression(compression)
    writer.chunk_threshold = 2000  # many small chunks
    with writer:
        a = writer.add_connection("/ft", "geometry_msgs/msg/Wrench", typestore=store)
        b = writer.add_connection("/chat", "std_msgs/msg/String", typestore=store)
        for i in range(600):
            msg = Wrench(Vector3(i, 2.0 * i, -i), Vector3(0.5, 0.25, i / 7))
            writer.write(a, 10**9 + i * 1000, store.serialize_ros1(msg, "geometry_msgs/msg/Wrench"))
            if i % 3 == 0:
                text = store.types["std_msgs/msg/String"](f"n{i}")
                writer.write(b, 10**9 + i * 1000 + 1, store.serialize_ros1(text, "std_msgs/msg/String"))
    log, msgs = ours(path)
    _, index_counts, ref = theirs(path)
    assert sorted((topic, t, raw) for _, topic, t, raw in msgs) == sorted(ref)
    assert {log.connections[c].topic: n for c, n in log.indexed_counts.items()} == dict(index_counts)
    assert UNSORTED_WARNING not in log.warnings
    with Reader(path) as reader:
        assert len(reader.chunk_infos) > 10  # the walk went through many chunks
    fx = [
        log.typestore.deserialize_ros1(raw, "geometry_msgs/msg/Wrench").force.x
        for _, topic, _, raw in msgs
        if topic == "/ft"
    ]
    assert fx == [float(i) for i in range(600)]


def test_msgtype_form() -> None:
    assert ros1_msgtype("geometry_msgs/WrenchStamped") == "geometry_msgs/msg/WrenchStamped"
    assert ros1_msgtype("geometry_msgs/msg/WrenchStamped") == "geometry_msgs/msg/WrenchStamped"


def test_a_definition_that_clashes_with_noetic_is_named_and_the_rest_is_kept(tmp_path: Path) -> None:
    # the bag's Point has no z: decoding keeps rosbags' Point and says so; its own Thing is added
    msgdef = (
        "geometry_msgs/Point p\nfloat64 w\n" + "=" * 80 + "\nMSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\n"
    )
    path = tmp_path / "clash.bag"
    with Writer(path) as writer:
        conn = writer.add_connection("/thing", "my_pkg/msg/Thing", msgdef=msgdef, md5sum="0" * 32)
        for i in range(3):
            writer.write(conn, 10**9 * (i + 1), struct.pack("<4d", i, 2.0 * i, 3.0 * i, 0.5))
    for _ in range(2):  # the second read takes the definitions parsed and compiled by the first
        log = open_log(path)
        assert [w for w in log.warnings if "differs" in w] == [
            "connection 0 (/thing): the bag's definition of geometry_msgs/msg/Point differs from "
            "rosbags' ROS1 Noetic one; decoding uses rosbags' definition"
        ]
        (stream,) = log.streams.values()
        assert stream.values.shape == (3, 4)
        np.testing.assert_array_equal(stream.values[:, 2], [0.0, 3.0, 6.0])
        np.testing.assert_array_equal(stream.values[:, 3], 0.5)
