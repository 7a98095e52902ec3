"""The MCAP reader's faster paths give what the plain ones give (issue #22).

Chunks decompressed on worker threads come out in file order, as they do in the caller's thread;
streams sized beforehand from the file's counts equal streams joined from pieces, whatever the
count says; a file without statistics reads the same; a damaged chunk in the middle leaves every
other chunk's messages, in order; the fixed-layout decoder equals the general walk, field for
field and in the same order.
"""

from __future__ import annotations

import struct
from collections import defaultdict
from functools import partialmethod

import numpy as np
import pytest
from mcap import writer as mcap_writer
from mcap.reader import make_reader
from mcap.writer import CompressionType, IndexType

import replay.readers.columnar as columnar
import replay.readers.mcap as mcap_reader
from replay.bench import _values_mcap
from replay.readers import LogReadError, open_log, open_raw
from replay.readers.assemble import Assembler, _median
from replay.readers.columnar import StringColumn, decode_columns
from replay.readers.writers import write_mcap
from replay.testing.synthetic import comanipulation_like
from tests.readers.test_columnar import ROS1, ROS2, header  # one typestore each, as header() expects
from tests.readers.test_salvage import mcap_chunks

CHUNK = 1 << 16  # bytes per chunk: a 4 s log has about twenty


def _write(path, log, **writer_options):
    """``write_mcap`` with small chunks (and any other option of mcap's ``Writer``)."""
    options = {"chunk_size": CHUNK, **writer_options}
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(mcap_writer.Writer, "__init__", partialmethod(mcap_writer.Writer.__init__, **options))
        write_mcap(log, path)
    return path


@pytest.fixture(scope="module")
def log4():
    return comanipulation_like(4.0, seed=3)


@pytest.fixture(scope="module")
def small_chunks(tmp_path_factory, log4):
    path = _write(tmp_path_factory.mktemp("limit") / "chunks.mcap", log4)
    assert len(mcap_chunks(path)) >= 10
    return path


def _workers(monkeypatch, workers: int) -> None:
    """Make every read use ``workers`` decompression threads (0: the caller's thread)."""
    init = mcap_reader._Inflater.__init__

    def patched(self, chunks=None):
        init(self, chunks)
        self.workers, self.depth = workers, max(1, 2 * workers)

    monkeypatch.setattr(mcap_reader._Inflater, "__init__", patched)


def _batches(path, salvage=False):
    """Every batch as (topic, log times, payloads), in the order the reader hands them on."""
    raw = open_raw(path, salvage=salvage)
    out = [
        (raw.connections[b.conn].topic, b.log_time.tolist(), [b.payload(i) for i in range(len(b))])
        for b in raw.batches
    ]
    return out, raw.warnings


def _per_topic(batches):
    out = defaultdict(list)
    for topic, times, payloads in batches:
        out[topic] += list(zip(times, payloads, strict=True))
    return dict(out)


def _file_order(path, skip_chunk: int | None = None):
    """Per topic, (log time, payload) in recorded order, from mcap's reader, less one chunk."""
    out = defaultdict(list)
    for k, (_off, msgs) in enumerate(mcap_chunks(path)):
        if k != skip_chunk:
            for topic, t, data in msgs:
                out[topic].append((t, data))
    return dict(out)


def _same_logs(a, b):
    assert list(a.streams) == list(b.streams)
    for name in a.streams:
        s, o = a[name], b[name]
        assert s.values.dtype == o.values.dtype and s.t_ns.dtype == o.t_ns.dtype, name
        assert np.array_equal(s.t_ns, o.t_ns) and np.array_equal(s.values, o.values), name
        assert (s.columns, s.units, s.frame) == (o.columns, o.units, o.frame), name
    assert a.warnings == b.warnings and a.metadata == b.metadata and a.events == b.events


@pytest.mark.parametrize("compression", [CompressionType.ZSTD, CompressionType.LZ4, CompressionType.NONE])
def test_threads_hand_on_the_batches_of_one_thread_in_file_order(tmp_path, log4, monkeypatch, compression):
    path = _write(tmp_path / "c.mcap", log4, compression=compression)
    _workers(monkeypatch, 0)
    one, _ = _batches(path)
    logs = [open_log(path)]
    _workers(monkeypatch, 3)  # more threads than the chunks in flight need, on any machine
    threaded, _ = _batches(path)
    logs.append(open_log(path))
    assert threaded == one
    assert _per_topic(threaded) == _file_order(path)
    _same_logs(*logs)


def test_values_equal_mcaps_decoding_on_many_chunks(small_chunks):
    theirs = _values_mcap(small_chunks)
    log = open_log(small_chunks)
    for topic, values in theirs.items():
        ours = log[topic.lstrip("/")].values
        assert ours.dtype == np.float64 and np.array_equal(ours, values), topic


@pytest.mark.parametrize("count", ["as stated", "none", "half", "double", "one more"])
def test_streams_sized_by_the_counts_equal_streams_joined_from_pieces(small_chunks, count):
    """A wrong count costs a copy or pieces, never a different result."""
    raw = open_raw(small_chunks)
    assert sum(raw.expected_counts.values()) == sum(raw.indexed_counts.values()) > 0
    edit = {
        "as stated": lambda n: n,
        "none": lambda n: 0,
        "half": lambda n: n // 2,
        "double": lambda n: 2 * n,
        "one more": lambda n: n + 1,
    }[count]
    raw.expected_counts = {cid: edit(n) for cid, n in raw.expected_counts.items()}
    asm = Assembler(raw)
    for b in raw.batches:
        asm.add(b)
    sized = asm.finish()
    plain = open_raw(small_chunks)
    plain.expected_counts = {}
    asm = Assembler(plain)
    for b in plain.batches:
        asm.add(b)
    _same_logs(sized, asm.finish())
    for s in sized.streams.values():  # no stream keeps a larger buffer alive behind its arrays
        assert _alone(s.values) and _alone(s.t_ns), s.name


def _alone(a: np.ndarray) -> bool:
    """Whether ``a`` holds its own memory, or is a reshaped view of an array of just its size."""
    while a.base is not None:
        if not isinstance(a.base, np.ndarray) or a.base.nbytes != a.nbytes:
            return False
        a = a.base
    return True


@pytest.mark.parametrize(
    "options",
    [
        {"use_statistics": False},
        {
            "use_statistics": False,
            "index_types": IndexType.NONE,
            "use_summary_offsets": False,
            "repeat_schemas": False,
            "repeat_channels": False,
        },
    ],
    ids=["no statistics", "no summary or indexes"],
)
def test_a_file_without_counts_reads_the_same(tmp_path, log4, small_chunks, options):
    bare = _write(tmp_path / "bare.mcap", log4, **options)
    raw = open_raw(bare)
    assert raw.expected_counts == {}
    _same_logs(open_log(bare), open_log(small_chunks))


def _bad_chunk(tmp_path, path, k: int):
    off = mcap_chunks(path)[k][0]
    data = bytearray(path.read_bytes())
    for i in range(off + 80, off + 120):  # inside the compressed records: zstd fails
        data[i] ^= 0x5A
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    return bad, off


def test_a_damaged_chunk_in_the_middle_leaves_the_others_in_order(tmp_path, small_chunks, monkeypatch):
    k = len(mcap_chunks(small_chunks)) // 2
    bad, off = _bad_chunk(tmp_path, small_chunks, k)
    _workers(monkeypatch, 2)
    batches, warnings = _batches(bad, salvage=True)
    assert _per_topic(batches) == _file_order(small_chunks, skip_chunk=k)
    assert [w for w in warnings if f"chunk at byte {off} (chunk {k}," in w and "dropped the chunk" in w]
    # the whole log, sized by counts that the lost chunk makes too large
    lost = defaultdict(int)
    for topic, _t, _d in mcap_chunks(small_chunks)[k][1]:
        lost[topic] += 1
    whole, salvaged = open_log(small_chunks), open_log(bad, salvage=True)
    for name, s in whole.streams.items():
        assert len(salvaged[name]) == len(s) - lost["/" + name]
    with pytest.raises(LogReadError, match=f"chunk at byte {off}"):
        open_log(bad)


def test_a_damaged_record_after_good_chunks_is_what_the_error_names(tmp_path, small_chunks, monkeypatch):
    """Without salvage the first damage in file order is reported, whatever the threads had read."""
    chunks = mcap_chunks(small_chunks)
    off = chunks[len(chunks) // 2][0]
    data = bytearray(small_chunks.read_bytes())
    struct.pack_into("<Q", data, off + 1, len(data))  # the chunk's record runs past the end
    bad = tmp_path / "length.mcap"
    bad.write_bytes(bytes(data))
    _workers(monkeypatch, 2)
    with pytest.raises(LogReadError, match=f"byte {off}: record of"):
        open_log(bad)


def test_windows_are_sized_by_their_chunks_message_indexes(small_chunks):
    from replay.readers.mcap import _McapFile

    chunks = mcap_chunks(small_chunks)
    with open(small_chunks, "rb") as f:
        summary = make_reader(f).get_summary()
    topics = {c.topic: c.id for c in summary.channels.values()}
    index = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    span = (index[3].message_start_time, index[5].message_end_time + 1)
    mf = _McapFile(small_chunks, False, span)
    mf.read_summary()
    kept = {off for _s, _e, off in mf.chunk_ranges} - mf._skipped_chunks()
    want = defaultdict(int)
    for off, msgs in chunks:
        if off in kept:
            for topic, _t, _d in msgs:
                want[topic] += 1
    assert 3 <= len(kept) < len(chunks)
    got = mf.counts_in_range()
    assert got == {topics[t]: n for t, n in want.items()}
    raw = open_raw(small_chunks, time_range=span)
    assert raw.expected_counts == got
    assert sum(len(b) for b in raw.batches) == sum(got.values())


# -- the fixed-layout decoder against the general walk ------------------------------------------------


def _wrench(ts, i):
    T = ts.types
    v = T["geometry_msgs/msg/Vector3"]
    wrench = T["geometry_msgs/msg/Wrench"](v(i, -i, 0.5), v(1, 2, i))
    return T["geometry_msgs/msg/WrenchStamped"](header(ts, (i, 7), "world"), wrench)


def _joint_state(ts, names, stamp=(1, 2)):
    k = len(names)
    pos = np.arange(k, dtype=np.float64) + stamp[1]
    return ts.types["sensor_msgs/msg/JointState"](
        header(ts, stamp, "base"), list(names), pos, -pos, np.zeros(k)
    )


def _imu(ts, i):
    T = ts.types
    stamped = header(ts, (3, i), "imu")
    v = T["geometry_msgs/msg/Vector3"]
    cov = np.linspace(0, 1, 9) * i
    return T["sensor_msgs/msg/Imu"](
        stamped, T["geometry_msgs/msg/Quaternion"](0, 0, i, 1), cov, v(i, 2, 3), cov, v(-i, 0, 1), cov
    )


def _multi_array(ts, i):
    T = ts.types
    dim = T["std_msgs/msg/MultiArrayDimension"]
    layout = T["std_msgs/msg/MultiArrayLayout"]([dim("rows", 3, 3)], 0)
    return T["std_msgs/msg/Float64MultiArray"](layout, np.array([i, 2.5 * i, np.nan]))


def _buffer(payloads):
    """Payloads one after another at odd offsets in one buffer, as a chunk holds them."""
    blobs, starts, pos = [], [], 0
    for p in payloads:
        blobs += [b"\xee" * 3, p]
        starts.append(pos + 3)
        pos += 3 + len(p)
    buf = np.frombuffer(b"".join(blobs), dtype=np.uint8)
    return buf, np.array(starts, dtype=np.int64), np.array([len(p) for p in payloads], dtype=np.int64)


def _same_columns(fixed, general):
    assert list(fixed) == list(general)  # the same fields, in the same order
    for path, a in fixed.items():
        b = general[path]
        if isinstance(b, StringColumn):
            assert isinstance(a, StringColumn) and a.tolist() == b.tolist(), path
            assert a.is_constant() == b.is_constant(), path
        else:
            assert a.dtype == b.dtype and a.shape == b.shape, path
            assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), path


BATCHES = {
    "wrench": ("geometry_msgs/msg/WrenchStamped", _wrench),
    "joints": ("sensor_msgs/msg/JointState", lambda ts, i: _joint_state(ts, ["j1", "j2", "j3"], (1, i))),
    # one size, two layouts: the names' lengths differ between messages (the general walk decides)
    "joints, names moving": (
        "sensor_msgs/msg/JointState",
        lambda ts, i: _joint_state(ts, ["ab", "c"] if i % 2 else ["a", "bc"], (1, i)),
    ),
    "imu": ("sensor_msgs/msg/Imu", _imu),
    "multi-array": ("std_msgs/msg/Float64MultiArray", _multi_array),
}


@pytest.mark.parametrize("fmt", ["cdr", "ros1"])
@pytest.mark.parametrize("name", list(BATCHES))
def test_fixed_layout_equals_the_general_walk(monkeypatch, name, fmt):
    msgtype, make = BATCHES[name]
    ts = ROS1 if fmt == "ros1" else ROS2
    ser = ts.serialize_ros1 if fmt == "ros1" else ts.serialize_cdr
    payloads = [bytes(ser(make(ts, i), msgtype)) for i in range(9)]
    assert len(set(map(len, payloads))) == 1  # one size: the fixed path is tried
    buf, starts, sizes = _buffer(payloads)
    plans: dict = {}
    fixed = decode_columns(ts, msgtype, fmt, buf, starts, sizes, plans=plans)
    again = decode_columns(ts, msgtype, fmt, buf, starts, sizes, plans=plans)  # the remembered layout
    monkeypatch.setattr(columnar, "_decode_fixed", lambda *a, **k: None)
    general = decode_columns(ts, msgtype, fmt, buf, starts, sizes)
    _same_columns(fixed, general)
    _same_columns(again, general)
    assert bool(plans) == (name != "joints, names moving")


def test_a_remembered_layout_is_not_used_for_other_lengths():
    """Two batches of one size whose names split differently: the second is walked again."""
    msgtype = "sensor_msgs/msg/JointState"
    plans: dict = {}
    cols = []
    for names in (["ab", "c"], ["a", "bc"]):
        payloads = [bytes(ROS2.serialize_cdr(_joint_state(ROS2, names, (1, i)), msgtype)) for i in range(4)]
        buf, starts, sizes = _buffer(payloads)
        cols.append(decode_columns(ROS2, msgtype, "cdr", buf, starts, sizes, plans=plans))
    assert cols[0]["name[0]"].tolist() == ["ab"] * 4 and cols[1]["name[0]"].tolist() == ["a"] * 4
    assert cols[1]["name[1]"].tolist() == ["bc"] * 4
    np.testing.assert_array_equal(cols[1]["position"], cols[0]["position"])


@pytest.mark.parametrize("n", [10, 11, 1000, 1001])
def test_the_in_place_median_is_numpys(n):
    rng = np.random.default_rng(n)
    for a in (rng.integers(1, 50, n), rng.integers(1, 10**12, n), np.full(n, 7)):
        assert _median(a.copy()) == float(np.median(a))


def test_reads_share_compiled_types_not_stores(small_chunks):
    a, b = open_raw(small_chunks), open_raw(small_chunks)
    list(a.batches)
    list(b.batches)
    assert a.typestore is not b.typestore and a.typestore.fielddefs == b.typestore.fielddefs
    a.typestore.fielddefs["test_msgs/msg/Extra"] = ([], [])
    assert "test_msgs/msg/Extra" not in open_raw(small_chunks).typestore.fielddefs
