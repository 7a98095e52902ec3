"""Salvage keeps everything readable: damaged chunks are skipped, cut chunks give their readable
part, damaged sqlite3 files give what sqlite can still read, and ``replay recover`` writes it out.

The damaged files are made here from logs our writers write (with small chunks, so a file has
many) and from the public recordings; each test checks the exact messages kept and lost.
"""

from __future__ import annotations

import re
import shutil
import sqlite3
import struct
from collections import Counter
from functools import partialmethod
from pathlib import Path

import numpy as np
import pytest
from mcap import writer as mcap_writer
from mcap.reader import breakup_chunk, make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer
from rosbags.rosbag1 import Reader as Ros1Reader
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.typesys import Stores, get_typestore
from typer.testing import CliRunner

from replay.cli import app
from replay.readers import LogReadError, open_log, open_raw
from replay.readers.writers import write_mcap, write_ros1, write_ros2
from replay.testing.synthetic import comanipulation_like
from tests.conftest import real

CHUNK = 1 << 16  # bytes per chunk in the files written here: a 4 s log has several


# -- helpers -------------------------------------------------------------------------------


def messages(path, salvage=False):
    """(topic, log_time, payload) of every message via our container reader, and its warnings."""
    raw = open_raw(path, salvage=salvage)
    out = []
    for b in raw.batches:
        topic = raw.connections[b.conn].topic
        out += [(topic, int(b.log_time[i]), b.payload(i)) for i in range(len(b))]
    return Counter(out), raw.warnings


def mcap_chunks(path):
    """Per chunk of an MCAP file: (offset, its messages in recorded order), via mcap's own reader."""
    out = []
    with open(path, "rb") as f:
        channels = {c.id: c.topic for c in make_reader(f).get_summary().channels.values()}
        f.seek(0)
        pos = 8
        for rec in StreamReader(f, skip_magic=False, emit_chunks=True).records:
            if isinstance(rec, Chunk):
                msgs = [r for r in breakup_chunk(rec) if isinstance(r, Message)]
                out.append((pos, [(channels[m.channel_id], m.log_time, bytes(m.data)) for m in msgs]))
            pos = f.tell()
    return out


def chunk_offsets(path):
    with open(path, "rb") as f:
        return [c.chunk_start_offset for c in make_reader(f).get_summary().chunk_indexes]


def footer_summary_start(data: bytes) -> int:
    return struct.unpack_from("<Q", data, len(data) - 8 - 29 + 9)[0]


def one_line_error(path):
    with pytest.raises(LogReadError) as exc:
        open_log(path)
    text = str(exc.value)
    assert "\n" not in text and str(path) in text
    return text


def lost_in(warnings) -> int:
    return sum(int(n) for w in warnings for n in re.findall(r"(\d+) (?:messages|rows) lost", w))


# -- MCAP ------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def log4():
    return comanipulation_like(4.0, seed=5)


@pytest.fixture(scope="module")
def mcap_ok(tmp_path_factory, log4):
    path = tmp_path_factory.mktemp("salvage") / "ok.mcap"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(
            mcap_writer.Writer, "__init__", partialmethod(mcap_writer.Writer.__init__, chunk_size=CHUNK)
        )
        write_mcap(log4, path)
    chunks = mcap_chunks(path)
    assert len(chunks) >= 5 and [c[0] for c in chunks] == chunk_offsets(path)
    return path, chunks


def _damaged(tmp_path, src: Path, name: str, edit) -> Path:
    data = bytearray(src.read_bytes())
    edit(data)
    out = tmp_path / name
    out.write_bytes(bytes(data))
    return out


def _flip(data: bytearray, start: int, n: int) -> None:
    for i in range(start, start + n):
        data[i] ^= 0x5A


def _bad_mcap(tmp_path, mcap_ok, kind: str, k: int = 2) -> tuple[Path, int]:
    path, chunks = mcap_ok
    off = chunks[k][0]

    def edit(d: bytearray) -> None:
        if kind in ("data", "data+summary"):
            _flip(d, off + 80, 40)  # inside the compressed records: zstd fails
        if kind == "crc":
            d[off + 9 + 24] ^= 0xFF
        if kind in ("length", "length+summary"):
            struct.pack_into("<Q", d, off + 1, 12345)  # the chunk's record length
        if kind.endswith("+summary"):
            s = footer_summary_start(bytes(d))
            d[s + 1 : s + 9] = b"\xff" * 8  # the first summary record's length: the summary is ignored

    return _damaged(tmp_path, path, f"{kind}.mcap", edit), k


@pytest.mark.parametrize(
    "kind, k",
    [("data", 2), ("crc", 2), ("length", 2), ("length+summary", 2), ("data+summary", 2)]
    # the first chunk holds the only other copy of the schema and channel records
    + [("length+summary", 0), ("data+summary", 0)],
)
def test_mcap_one_damaged_chunk_keeps_all_the_others(tmp_path, mcap_ok, kind, k):
    """Whatever the damage (records, CRC, record length; summary intact or not), only that chunk goes."""
    bad, k = _bad_mcap(tmp_path, mcap_ok, kind, k)
    _, chunks = mcap_ok
    want = Counter(m for i, (_, msgs) in enumerate(chunks) if i != k for m in msgs)
    got, warnings = messages(bad, salvage=True)
    assert got == want
    chunk_warnings = [w for w in warnings if f"chunk at byte {chunks[k][0]} (chunk {k}, log time" in w]
    assert len(chunk_warnings) == 1, warnings
    assert f"{len(chunks[k][1])} messages lost" in chunk_warnings[0]
    if kind == "crc":
        assert "CRC" in chunk_warnings[0]
    if kind == "length":
        assert "found by the chunk index" in chunk_warnings[0]
    if kind == "length+summary":
        assert "found by a scan" in chunk_warnings[0]
    if kind.endswith("summary"):
        assert any("the summary is ignored" in w for w in warnings)
        assert any("schema and channel records found whole in the damaged summary" in w for w in warnings)


@pytest.mark.parametrize("kind", ["data", "crc", "length", "length+summary"])
def test_mcap_damage_without_salvage_is_one_line_error(tmp_path, mcap_ok, kind):
    bad, _ = _bad_mcap(tmp_path, mcap_ok, kind)
    assert re.search(r"byte \d+", one_line_error(bad))


def test_mcap_first_and_last_chunks_damaged(tmp_path, mcap_ok):
    path, chunks = mcap_ok
    last = len(chunks) - 1

    def edit(d):
        _flip(d, chunks[0][0] + 200, 40)
        _flip(d, chunks[last][0] + 200, 40)

    bad = _damaged(tmp_path, path, "ends.mcap", edit)
    # the channels are declared in the first chunk: the summary still declares them
    got, warnings = messages(bad, salvage=True)
    assert got == Counter(m for _, msgs in chunks[1:last] for m in msgs)
    assert lost_in(warnings) == len(chunks[0][1]) + len(chunks[last][1])


@pytest.mark.parametrize("compression", [CompressionType.ZSTD, CompressionType.LZ4, CompressionType.NONE])
@pytest.mark.parametrize("frac", [0.5, 0.9])
def test_mcap_cut_inside_its_only_chunk_keeps_the_messages_before_the_cut(tmp_path, compression, frac):
    store = get_typestore(Stores.ROS2_HUMBLE)
    T = store.types
    path = tmp_path / "one.mcap"
    with open(path, "wb") as f:
        w = Writer(f, compression=compression, chunk_size=1 << 30)  # one chunk
        w.start(profile="ros2", library="test")
        text, _ = store.generate_msgdef("geometry_msgs/msg/Vector3Stamped", ros_version=2)
        sid = w.register_schema("geometry_msgs/msg/Vector3Stamped", "ros2msg", text.encode())
        ch = w.register_channel("/v", "cdr", sid)
        rng = np.random.default_rng(1)
        for i in range(20000):
            h = T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](1, i), "f")
            msg = T["geometry_msgs/msg/Vector3Stamped"](
                h, T["geometry_msgs/msg/Vector3"](*rng.normal(size=3))
            )
            data = store.serialize_cdr(msg, "geometry_msgs/msg/Vector3Stamped")
            w.add_message(ch, log_time=1000 + i, data=bytes(data), publish_time=1000 + i)
        w.finish()
    [(off, chunk_msgs)] = mcap_chunks(path)
    length = _record_length(path, off)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: off + int((9 + length) * frac)])
    got, warnings = messages(cut, salvage=True)
    n = sum(got.values())
    assert 0 < n < len(chunk_msgs)
    assert got == Counter(chunk_msgs[:n])  # exactly the first messages, whole
    assert any(f"kept the {n} whole messages" in w for w in warnings), warnings
    assert "truncated" in one_line_error(cut)


def _record_length(path, off):
    with open(path, "rb") as f:
        f.seek(off + 1)
        return struct.unpack("<Q", f.read(8))[0]


def test_public_mcap_cut_inside_its_chunk(tmp_path):
    src = real("ros2", "wbag_split_mcap", "wbag_0.mcap")
    [(off, chunk_msgs)] = mcap_chunks(src)
    cut = tmp_path / "wbag_cut.mcap"
    cut.write_bytes(src.read_bytes()[: off + int(_record_length(src, off) * 0.9)])
    got, warnings = messages(cut, salvage=True)
    n = sum(got.values())
    assert 0 < n < len(chunk_msgs)
    assert got == Counter(chunk_msgs[:n])
    assert "truncated" in one_line_error(cut)


def test_public_mcap_crc_mismatch_is_dropped_and_counted(tmp_path):
    src = real("ros2", "talker_mcap", "talker.mcap")
    [(off, chunk_msgs)] = mcap_chunks(src)
    bad = _damaged(
        tmp_path, src, "talker_crc.mcap", lambda d: d.__setitem__(off + 9 + 24, d[off + 9 + 24] ^ 1)
    )
    got, warnings = messages(bad, salvage=True)
    assert sum(got.values()) == 0
    assert any("CRC" in w and f"{len(chunk_msgs)} messages lost" in w for w in warnings), warnings
    assert "CRC" in one_line_error(bad)


# -- ROS1 ------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def bag_ok(tmp_path_factory, log4):
    path = tmp_path_factory.mktemp("salvage") / "ok.bag"
    init = Ros1Writer.__init__

    def small_chunks(self, p):
        init(self, p)
        self.chunk_threshold = CHUNK

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(Ros1Writer, "__init__", small_chunks)
        write_ros1(log4, path)
    return path, ros1_chunks(path)


def ros1_chunks(path):
    """Per chunk (at least five): (position, Counter of its (topic, time) pairs), via rosbags'
    reader of the index."""
    chunks = ros1_chunks_any(path)
    assert len(chunks) >= 5
    return chunks


def _pairs(counter):
    out = Counter()
    for (t, ts, _), n in counter.items():
        out[(t, ts)] += n
    return out


def _bag_data_start(data: bytes, pos: int) -> int:
    (hlen,) = struct.unpack_from("<I", data, pos)
    return pos + 4 + hlen + 4


@pytest.mark.parametrize("kind", ["lz4", "header", "header+index"])
def test_ros1_one_damaged_chunk_keeps_all_the_others(tmp_path, bag_ok, kind):
    path, chunks = bag_ok
    k = 2
    pos, lost = chunks[k]
    src = path.read_bytes()

    def edit(d):
        if kind == "lz4":
            d[_bag_data_start(src, pos) : _bag_data_start(src, pos) + 4] = b"\0\0\0\0"  # the lz4 frame magic
        else:
            struct.pack_into("<I", d, pos, 999)  # the chunk's header length
        if kind == "header+index":
            (index_pos,) = struct.unpack_from("<Q", src, src.index(b"index_pos=") + 10)
            d[index_pos : index_pos + 16] = b"\xee" * 16

    bad = _damaged(tmp_path, path, f"{kind}.bag", edit)
    full, _ = messages(path)
    got, warnings = messages(bad, salvage=True)
    assert not got - full  # nothing made up
    want = Counter()
    for i, (_, c) in enumerate(chunks):
        if i != k:
            want += c
    assert _pairs(got) == want
    w = [w for w in warnings if f"chunk at byte {pos} (chunk {k}" in w]
    assert len(w) == 1 and f"{sum(lost.values())} messages lost" in w[0], warnings
    if kind != "header+index":
        assert "log time" in w[0]
    assert re.search(r"byte \d+", one_line_error(bad))


def test_ros1_chunk_whose_records_do_not_parse(tmp_path, log4):
    """An uncompressed chunk with a broken record: its messages before it are kept, the next chunks too."""
    store = get_typestore(Stores.ROS1_NOETIC)
    path = tmp_path / "plain.bag"
    w = Ros1Writer(path)
    w.chunk_threshold = 4000
    with w:
        c = w.add_connection("/n", "std_msgs/msg/Float64", typestore=store)
        for i in range(1000):
            w.write(
                c,
                10**9 + i,
                store.serialize_ros1(store.types["std_msgs/msg/Float64"](i), "std_msgs/msg/Float64"),
            )
    src = path.read_bytes()
    chunks = ros1_chunks(path)
    pos, in_chunk = chunks[3]
    # the 10th record of the chunk: a message record's header length made huge
    at = _bag_data_start(src, pos)
    for _ in range(9):
        (hlen,) = struct.unpack_from("<I", src, at)
        (dlen,) = struct.unpack_from("<I", src, at + 4 + hlen)
        at += 8 + hlen + dlen
    bad = _damaged(tmp_path, path, "records.bag", lambda d: struct.pack_into("<I", d, at, 10**6))
    full, _ = messages(path)
    got, warnings = messages(bad, salvage=True)
    assert not got - full
    n_chunk = sum(in_chunk.values())
    assert sum(full.values()) - sum(got.values()) == n_chunk - 9
    assert any(f"chunk at byte {pos} (chunk 3" in w and f"{n_chunk - 9} messages lost" in w for w in warnings)
    assert re.search(r"chunk at byte \d+", one_line_error(bad))


def test_ros1_cut_inside_its_only_chunk_keeps_the_messages_before_the_cut(tmp_path):
    log = comanipulation_like(1.0, seed=2)
    path = tmp_path / "one.bag"
    write_ros1(log, path)
    [(pos, in_chunk)] = ros1_chunks_any(path)
    src = path.read_bytes()
    data_start = _bag_data_start(src, pos)
    (hlen,) = struct.unpack_from("<I", src, pos)
    (dlen,) = struct.unpack_from("<I", src, pos + 4 + hlen)
    cut = tmp_path / "cut.bag"
    cut.write_bytes(src[: data_start + int(dlen * 0.9)])
    full, _ = messages(path)
    got, warnings = messages(cut, salvage=True)
    n = sum(got.values())
    assert 0 < n < sum(in_chunk.values())
    assert not got - full
    # whole messages, the first ones in recorded order: per topic, a prefix of the full read
    for topic in {t for t, _, _ in got}:
        mine = sorted(ts for (t, ts, _), c in got.items() if t == topic for _ in range(c))
        theirs = sorted(ts for (t, ts, _), c in full.items() if t == topic for _ in range(c))
        assert mine == theirs[: len(mine)]
    assert any(f"kept the {n} whole messages" in w for w in warnings), warnings
    assert "truncated" in one_line_error(cut)


def ros1_chunks_any(path):
    """Per chunk: (position, Counter of its (topic, time) pairs), via rosbags' reader of the index."""
    with Ros1Reader(path) as r:
        topics = {c.id: c.topic for c in r.connections}
        per: dict[int, Counter] = {c.pos: Counter() for c in r.chunk_infos}
        for cid, entries in r.indexes.items():
            for e in entries:
                per[e.chunk_pos][(topics[cid], e.time)] += 1
    return sorted(per.items())


def test_public_bag_with_damaged_chunk_is_counted_from_its_index(tmp_path):
    """example-bz2.bag's only chunk, its bz2 stream garbled at the start: dropped, counted exactly."""
    src = real("ros1", "example-bz2.bag")
    [(pos, in_chunk)] = ros1_chunks_any(src)
    data = src.read_bytes()
    start = _bag_data_start(data, pos)
    bad = _damaged(tmp_path, src, "bz2.bag", lambda d: _flip(d, start, 8))
    got, warnings = messages(bad, salvage=True)
    assert sum(got.values()) == 0
    assert any(f"{sum(in_chunk.values())} messages lost" in w for w in warnings), warnings


# -- ROS2 sqlite3 ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def sqlite_ok(tmp_path_factory, log4):
    path = tmp_path_factory.mktemp("salvage") / "bag"
    write_ros2(log4, path, storage="sqlite3")
    return path


@pytest.mark.parametrize("page_frac", [0.3, 0.7])
def test_sqlite_damaged_page_keeps_what_sqlite_can_read(tmp_path, sqlite_ok, page_frac):
    bad = tmp_path / "bag"
    shutil.copytree(sqlite_ok, bad)
    db = next(bad.glob("*.db3"))
    data = bytearray(db.read_bytes())
    page = int(len(data) // 4096 * page_frac)
    data[page * 4096 : (page + 1) * 4096] = b"\xa5" * 4096
    db.write_bytes(bytes(data))
    full, _ = messages(sqlite_ok)
    got, warnings = messages(bad, salvage=True)
    assert not got - full
    lost = sum(full.values()) - sum(got.values())
    assert 0 < lost < sum(full.values()) / 10
    assert lost_in(warnings) == lost, warnings
    # the rows on both sides of the damaged page are kept
    assert max(t for _, t, _ in got) == max(t for _, t, _ in full)
    assert min(t for _, t, _ in got) == min(t for _, t, _ in full)
    with sqlite3.connect(db) as con:  # the file really is damaged for sqlite
        with pytest.raises(sqlite3.DatabaseError):
            con.execute("SELECT count(data) FROM messages").fetchall()
    assert "sqlite3" in one_line_error(bad)


def test_sqlite_unreadable_messages_root_ends_within_what_the_file_could_hold(tmp_path, monkeypatch):
    """Every query fails where the messages table's root page is damaged, and with its index's
    root damaged too not even its range of ids is known: the search for readable ids then
    spends about two queries per id the file could hold (a row needs at least a 2-byte cell
    pointer), not its whole budget, and keeps nothing."""
    from replay.readers import rosbag2

    bad = tmp_path / "bag"
    write_ros2(comanipulation_like(0.05, seed=5), bad, storage="sqlite3")
    db = next(bad.glob("*.db3"))
    with sqlite3.connect(db) as con:
        roots = con.execute("SELECT rootpage FROM sqlite_master WHERE tbl_name = 'messages'").fetchall()
        (page,) = con.execute("PRAGMA page_size").fetchone()
    assert len(roots) == 2  # the table and its index on timestamps
    data = bytearray(db.read_bytes())
    for (root,) in roots:
        data[(root - 1) * page : root * page] = b"\xa5" * page
    db.write_bytes(bytes(data))
    queries = []
    connect = sqlite3.connect

    def counting(*args, **kwargs):
        con = connect(*args, **kwargs)
        con.set_trace_callback(lambda sql: queries.append(sql) if "BETWEEN" in sql else None)
        return con

    monkeypatch.setattr(rosbag2.sqlite3, "connect", counting)
    got, warnings = messages(bad, salvage=True)
    assert not got
    assert any("kept 0 rows" in w for w in warnings), warnings
    assert any("an unknown number of rows lost" in w for w in warnings), warnings
    # the budget, then each range still waiting tried once (at most 62 halvings of 1 to 2^62)
    assert 1000 < len(queries) <= len(data) + 256 + 64 < rosbag2._SALVAGE_QUERIES


# -- replay recover ----------------------------------------------------------------------------


def _same_streams(a, b):
    assert set(a.streams) == set(b.streams)
    for name in a.streams:
        np.testing.assert_array_equal(a[name].t_ns, b[name].t_ns)
        np.testing.assert_array_equal(a[name].values, b[name].values)


def _recover(src, dst, *extra):
    result = CliRunner().invoke(app, ["recover", str(src), str(dst), *extra])
    return result.exit_code, result.output


@pytest.mark.parametrize(
    ("which", "out_name"),
    [("mcap", "rec.mcap"), ("bag", "rec.mcap"), ("bag", "rec.bag"), ("sqlite", "rec.mcap")],
)
def test_recover_writes_a_clean_log_of_exactly_the_salvaged_messages(
    tmp_path, mcap_ok, bag_ok, sqlite_ok, which, out_name
):
    if which == "mcap":
        bad, _ = _bad_mcap(tmp_path, mcap_ok, "length+summary")
    elif which == "sqlite":
        bad = tmp_path / "bag"
        shutil.copytree(sqlite_ok, bad)
        db = next(bad.glob("*.db3"))
        data = bytearray(db.read_bytes())
        page = len(data) // 4096 // 2
        data[page * 4096 : (page + 1) * 4096] = b"\xa5" * 4096
        db.write_bytes(bytes(data))
    else:
        path, chunks = bag_ok
        src = path.read_bytes()
        start = _bag_data_start(src, chunks[1][0])
        bad = _damaged(tmp_path, path, "bad.bag", lambda d: d.__setitem__(slice(start, start + 4), b"\0" * 4))
    salvaged = open_log(bad, salvage=True)
    out = tmp_path / out_name
    code, output = _recover(bad, out)
    assert code == 0, output
    assert re.search(r"lost: .*(messages|rows) lost", output) and f"wrote {out}" in output
    raw = open_raw(out)
    for _ in raw.batches:
        pass
    assert raw.warnings == []  # a whole, indexed file
    again = open_log(out)
    assert not [w for w in again.warnings if re.search(r"byte \d+|lost|dropped|truncated", w)]
    _same_streams(again, salvaged)
    if out.suffix == ".mcap":
        with open(out, "rb") as f:
            summary = make_reader(f).get_summary()
        assert summary is not None and summary.chunk_indexes and summary.statistics.message_count > 0


def test_recover_refuses_to_overwrite_its_input(tmp_path, mcap_ok):
    bad, _ = _bad_mcap(tmp_path, mcap_ok, "data")
    before = bad.read_bytes()
    code, output = _recover(bad, bad)
    assert code == 2 and "overwrite" in output and len(output.strip().splitlines()) == 1
    assert bad.read_bytes() == before


def test_recover_of_unreadable_input_is_one_line_exit_2(tmp_path):
    junk = tmp_path / "x.mcap"
    junk.write_bytes(bytes(range(256)) * 4)
    code, output = _recover(junk, tmp_path / "out.mcap")
    assert code == 2 and len(output.strip().splitlines()) == 1 and str(junk) in output
    assert not (tmp_path / "out.mcap").exists()


def test_mcap_message_index_with_a_huge_offset_falls_back_to_walking_the_chunk(tmp_path, mcap_ok):
    """An index entry's offset of 2**63 or more once became a negative numpy index (IndexError)."""
    path, chunks = mcap_ok
    off = chunks[1][0]
    at = off + 9 + _record_length(path, off)  # the chunk's first message index record
    assert path.read_bytes()[at] == 0x07
    # opcode, length, channel u16, records length u32, then (log time u64, offset u64) entries
    bad = _damaged(tmp_path, path, "index.mcap", lambda d: d.__setitem__(at + 15 + 15, 0xF0))
    for salvage in (False, True):
        got, _ = messages(bad, salvage=salvage)
        assert got == Counter(m for _, msgs in chunks for m in msgs)


@pytest.mark.parametrize("fmt", ["bag", "mcap"])
def test_a_payload_that_does_not_decode_drops_that_message_alone(tmp_path, fmt):
    """A garbled message (its array length far beyond the payload: a flipped byte in a chunk whose
    compression has no checksum) is dropped with a warning; every message after it is kept."""
    store = get_typestore(Stores.ROS1_NOETIC if fmt == "bag" else Stores.ROS2_HUMBLE)
    msgtype = "std_msgs/msg/Float64MultiArray"
    Array, Layout = store.types[msgtype], store.types["std_msgs/msg/MultiArrayLayout"]
    path = tmp_path / f"garbled.{fmt}"
    payloads = [
        (store.serialize_ros1 if fmt == "bag" else store.serialize_cdr)(
            Array(layout=Layout(dim=[], data_offset=0), data=np.array([i, 0.5, 0.25])), msgtype
        )
        for i in range(100)
    ]
    if fmt == "bag":
        with Ros1Writer(path) as w:
            c = w.add_connection("/a", msgtype, typestore=store)
            for i, p in enumerate(payloads):
                w.write(c, 10**9 + i * 10**7, p)
    else:
        with path.open("wb") as f:  # without CRCs, as a recorder may write: nothing catches the flip
            mw = Writer(f, compression=CompressionType.NONE, enable_crcs=False)
            mw.start()
            rule = "=" * 80 + "\n"
            text = "std_msgs/MultiArrayLayout layout\nfloat64[] data\n" + rule
            text += "MSG: std_msgs/MultiArrayLayout\nstd_msgs/MultiArrayDimension[] dim\nuint32 data_offset\n"
            text += rule + "MSG: std_msgs/MultiArrayDimension\nstring label\nuint32 size\nuint32 stride\n"
            sid = mw.register_schema("std_msgs/msg/Float64MultiArray", "ros2msg", text.encode())
            cid = mw.register_channel("/a", "cdr", sid)
            for i, p in enumerate(payloads):
                mw.add_message(cid, 10**9 + i * 10**7, bytes(p), 10**9 + i * 10**7)
            mw.finish()
    data = bytearray(path.read_bytes())
    target = bytes(payloads[40])
    at = data.index(target)
    n_at = target.rindex(struct.pack("<I", 3), 0, len(target) - 3 * 8)  # the float64[] length field
    struct.pack_into("<I", data, at + n_at, 0x7FFFFFF0)
    bad = tmp_path / f"bad.{fmt}"
    bad.write_bytes(bytes(data))
    with pytest.raises(LogReadError, match="/a"):
        open_log(bad)
    log = open_log(bad, salvage=True)
    values = log.streams["a"].values
    assert values.shape[0] == 99 and 40 not in set(values[:, 0].astype(int))
    assert set(values[:, 0].astype(int)) == set(range(100)) - {40}
    warned = [w for w in log.warnings if "1 of" in w and "do not decode" in w]
    assert len(warned) == 1 and f"log time {10**9 + 40 * 10**7} ns" in warned[0] and "\n" not in warned[0]
