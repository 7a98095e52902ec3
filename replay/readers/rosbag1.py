"""Reader for ROS1 bag files (format 2.0) at the container level.

A bag is ``#ROSBAG V2.0\\n`` followed by records. Each record is a header (a u32 length,
then fields ``u32 length + name=value``) and data (a u32 length, then bytes). The records
this reader knows are the bag header (op 0x03), chunks (0x05, holding connection and
message records, compressed with ``none``, ``bz2`` or ``lz4`` frames), connections (0x07),
message data (0x02), index data (0x04) and chunk info (0x06).

The file is walked from the start, one record at a time with ordinary reads, so only one
chunk is held in memory at once. The index section at the end is read at open when the
bag header points to it, for the connections and the per-connection message counts it
states, but the walk never depends on it: an unindexed bag (``index_pos`` 0, a recording
that was cut short) reads the same way, its connections appearing in
``RawLog.connections`` as the walk meets them.

Each chunk becomes one ``RawBatch`` per connection whose ``buf`` is the decompressed
chunk itself; messages stored outside chunks are gathered into batches of their own.
"""

from __future__ import annotations

import bz2
import os
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

import lz4.frame
import numpy as np
from rosbags.typesys.store import Typestore

from .columnar import gather
from .errors import Damaged, LogReadError
from .raw import Connection, RawBatch, RawLog
from .typestores import add_over, base_store

MAGIC = b"#ROSBAG V2.0\n"

OP_MSG_DATA = 0x02
OP_BAG_HEADER = 0x03
OP_INDEX_DATA = 0x04
OP_CHUNK = 0x05
OP_CHUNK_INFO = 0x06
OP_CONNECTION = 0x07

UNSORTED_WARNING = "chunks are not in time order; messages are ordered by log time"

#: a record header's fields: name -> (start, end) of the value in the header's buffer
Fields = dict[bytes, tuple[int, int]]

_U32 = struct.Struct("<I")
_NS = 1_000_000_000
#: a message data header with exactly op, conn and time: 8 + 13 + 17 bytes in any order
_MSG_HEADER_LEN = 38
#: compressed bytes fed to a decompressor per call, so output before a damaged block survives
_INFLATE_STEP = 1 << 18
_INFLATE_OUT = 1 << 24  # bytes of output at most per decompress call
#: payload bytes of unchunked messages gathered before they are handed on as batches
_LOOSE_FLUSH_BYTES = 1 << 22
#: bytes read at a time when salvage scans for the next valid record
_SCAN_WINDOW = 1 << 20


def read_ros1(path: str | Path, salvage: bool = False) -> RawLog:
    """Open a ROS1 bag (format 2.0): its connections, type definitions and a lazy batch iterator.

    Problems with the file as a whole (missing, empty, not a v2.0 bag, unreadable bag
    header) raise ``LogReadError`` here. Damage found while iterating ``batches`` raises
    ``LogReadError`` too, unless ``salvage`` is set: then the iterator yields everything
    readable before the damage, appends a warning to ``RawLog.warnings`` saying where and
    what was dropped, and ends.
    """
    bag = _Bag(path, salvage)
    bag.open()
    return bag.log


def ros1_msgtype(name: str) -> str:
    """``geometry_msgs/Twist`` -> ``geometry_msgs/msg/Twist`` (rosbags' form); others unchanged."""
    parts = name.split("/")
    if len(parts) == 2 and all(parts):
        return f"{parts[0]}/msg/{parts[1]}"
    return name


def _find_all(data: bytes, key: bytes, end: int) -> Iterator[int]:
    at = data.find(key, 0, end)
    while at >= 0:
        yield at
        at = data.find(key, at + 1, end)


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def _fields(buf: bytes, start: int, end: int) -> Fields:
    """Header fields in ``buf[start:end]`` as name -> (value start, value end)."""
    out: Fields = {}
    p = start
    while p < end:
        if p + 4 > end:
            raise ValueError("a field length runs past the end of the record header")
        (n,) = _U32.unpack_from(buf, p)
        p += 4
        q = p + n
        if q > end:
            raise ValueError(f"a field of {n} bytes runs past the end of the record header")
        eq = buf.find(b"=", p, q)
        if eq < 0:
            raise ValueError("a header field has no '='")
        out[bytes(buf[p:eq])] = (eq + 1, q)
        p = q
    return out


def _value(buf: bytes, fields: Fields, name: bytes, size: int | None = None) -> bytes:
    """A field's value; ``ValueError`` when it is missing or (with ``size``) not that long."""
    span = fields.get(name)
    if span is None:
        raise ValueError(f"the record header has no '{name.decode()}' field")
    value = bytes(buf[span[0] : span[1]])
    if size is not None and len(value) != size:
        raise ValueError(f"the '{name.decode()}' field has {len(value)} bytes, not {size}")
    return value


def _u32(buf: bytes, fields: Fields, name: bytes) -> int:
    return _U32.unpack(_value(buf, fields, name, 4))[0]


def _inflate(compression: str, data: bytes, size: int) -> tuple[bytes, str | None]:
    """Decompress a chunk: (the bytes recovered, None or what went wrong).

    The data is fed in pieces and output is capped at the size the chunk header states, so
    a damaged stream still gives what came before the damage and a corrupt size cannot
    make us allocate without bound.
    """
    if compression == "none":
        if len(data) != size:
            return data[:size], f"the chunk holds {len(data)} bytes but its header says {size}"
        return data, None
    if compression == "bz2":
        dec: bz2.BZ2Decompressor | lz4.frame.LZ4FrameDecompressor = bz2.BZ2Decompressor()
    elif compression == "lz4":
        dec = lz4.frame.LZ4FrameDecompressor()
    else:  # the caller checks the name first
        raise AssertionError(compression)
    out: list[bytes] = []
    got = 0
    view = memoryview(data)
    try:
        for off in range(0, max(len(data), 1), _INFLATE_STEP):
            piece: bytes | memoryview = view[off : off + _INFLATE_STEP]
            while True:
                # capped per call: lz4 allocates max_length up front, and a damaged header's size
                # must not become one allocation of gigabytes
                part = dec.decompress(piece, max_length=min(size - got + 1, _INFLATE_OUT))
                piece = b""
                out.append(part)
                got += len(part)
                if got > size:
                    problem = f"the chunk decompresses to more than the {size} bytes its header says"
                    return b"".join(out)[:size], problem
                if dec.eof or dec.needs_input:
                    break
            if dec.eof:
                break
    except (OSError, RuntimeError, ValueError, EOFError) as e:
        return b"".join(out), f"{compression} decompression failed: {_one_line(e)}"
    except MemoryError:
        return b"".join(out), f"the chunk does not fit in memory decompressed (its header says {size} bytes)"
    raw = b"".join(out)
    if not dec.eof:
        return raw, f"the {compression} stream ends early ({len(data)} compressed bytes)"
    if got != size:
        return raw, f"the chunk decompresses to {got} bytes but its header says {size}"
    return raw, None


def _layout(
    data: bytes, pos: int, c_at: int, t_at: int
) -> tuple[struct.Struct, tuple[int, int, int], tuple[bytes, bytes, bytes], int]:
    """How to read message records laid out like the one at ``pos`` with one unpack.

    ``c_at`` and ``t_at`` are where its conn and time values sit, from the record's start.
    Everything else in the record up to the data (header length, field lengths and names,
    the op byte) is fixed: the struct returns those spans as bytes, to compare with this
    record's, then conn, and the data length last; the time is skipped. Returns the
    struct, the indices of the (up to three, padded by repeating) fixed spans in its
    result, their expected bytes and the index of conn.
    """
    end = _U32.unpack_from(data, pos)[0] + 4  # where the header ends and the data length starts
    codes: list[str] = []
    spans: list[tuple[int, bytes]] = []  # (index in the unpacked tuple, expected bytes)
    ic = items = at = 0
    for off, size, code in sorted([(c_at, 4, "I"), (t_at, 8, "8x")]) + [(end, 4, "I")]:
        if off > at:
            spans.append((items, data[pos + at : pos + off]))
            codes.append(f"{off - at}s")
            items += 1
        if off == c_at:
            ic = items
        codes.append(code)
        items += code == "I"  # "8x" yields nothing
        at = off + size
    fmt = "<" + "".join(codes)
    spans += [spans[0]] * (3 - len(spans))
    (i0, f0), (i1, f1), (i2, f2) = spans
    return struct.Struct(fmt), (i0, i1, i2), (f0, f1, f2), ic


class _Bag:
    """State of one opened bag, shared by the open step and the lazy walk."""

    def __init__(self, path: str | Path, salvage: bool) -> None:
        self.path = path
        self.salvage = salvage
        self.size = 0
        self.first_record = len(MAGIC)  # where the walk starts: the bag header record
        self.index_pos = 0
        self.index_read = False
        self.log = RawLog(
            path=str(path),
            format="ros1",
            connections={},
            typestore=base_store(ros1=True),
            batches=iter(()),
        )
        self.defs_seen: set[tuple[str, str]] = set()
        self.unknown_ops: set[tuple[str, int]] = set()
        self.chunk_end_max: int | None = None  # latest log time of the chunks read so far
        self.warned_unsorted = False
        # messages stored outside chunks: conn -> (times, payloads), and their total bytes
        self.loose: dict[int, tuple[list[int], list[bytes]]] = {}
        self.loose_bytes = 0
        # salvage: chunk position -> (start ns, end ns, messages) from the index section's chunk infos
        self.chunk_infos: dict[int, tuple[int, int, int]] = {}
        self.chunk_no = -1  # the ordinal of the last chunk the walk met, for warnings

    # ---- opening: the file as a whole ----------------------------------------------

    def open(self) -> None:
        try:
            f = open(self.path, "rb")  # closed below; the walk opens the file again
        except FileNotFoundError:
            raise LogReadError(self.path, "", "no such file") from None
        except IsADirectoryError:
            raise LogReadError(self.path, "", "is a directory, not a bag file") from None
        except OSError as e:
            raise LogReadError(self.path, "", f"cannot open the file: {_one_line(e.strerror or e)}") from None
        with f:
            self.size = os.fstat(f.fileno()).st_size
            if self.size == 0:
                raise LogReadError(self.path, "", "the file is empty (0 bytes)")
            magic = f.read(len(MAGIC))
            if magic != MAGIC:
                raise LogReadError(self.path, "byte 0", self._magic_problem(magic))
            try:
                self._read_bag_header(f)
            except Damaged as d:
                raise LogReadError(self.path, d.place, d.problem) from None
            if self.first_record <= self.index_pos < self.size:
                self._read_index(f)
        self.log.batches = self._batches()

    def _magic_problem(self, magic: bytes) -> str:
        if magic.startswith(b"#ROSBAG V") and b"\n" in magic:
            version = magic[len(b"#ROSBAG V") : magic.index(b"\n")].decode("ascii", "replace")
            return f"ROS bag format version {version} is not supported, only 2.0"
        if MAGIC.startswith(magic):
            return f"the file is too short to be a ROS bag ({self.size} bytes)"
        return "not a ROS1 bag: the file does not start with '#ROSBAG V2.0'"

    def _read_bag_header(self, f: BinaryIO) -> None:
        pos = len(MAGIC)
        op, header, fields, data_pos, dlen = self._record(f, pos)
        place = f"byte {pos}"
        if op != OP_BAG_HEADER:
            raise Damaged(place, f"the first record is not a bag header (op 0x{op:02x})")
        try:
            (self.index_pos,) = struct.unpack("<Q", _value(header, fields, b"index_pos", 8))
        except ValueError as e:
            raise Damaged(place, f"bad bag header: {e}") from None
        # the header's data is padding, written so the header can be rewritten in place
        self.first_record = data_pos + dlen

    def _read_index(self, f: BinaryIO) -> None:
        """Connections and message counts from the index section, where the header says it is.

        Anything odd there ends this early read quietly: the walk reaches the same records
        and reports damage where it finds it.
        """
        counts: dict[int, int] = {}
        pos = self.index_pos
        try:
            while pos < self.size:
                op, header, fields, data_pos, dlen = self._record(f, pos)
                if op not in (OP_CONNECTION, OP_CHUNK_INFO):
                    return
                f.seek(data_pos)
                data = f.read(dlen)
                if op == OP_CONNECTION:
                    self._connection(header, fields, data, f"byte {pos}")
                else:
                    pairs = self._chunk_info_counts(header, fields, data)
                    for conn, n in pairs:
                        counts[conn] = counts.get(conn, 0) + n
                    if self.salvage:
                        try:
                            self._note_chunk_info(header, fields, pairs)
                        except (ValueError, struct.error):
                            pass  # the chunk's time range and count are then unknown
                pos = data_pos + dlen
        except (Damaged, ValueError, struct.error):
            return
        finally:
            # what was read before any damage is what the index states
            self.log.indexed_counts.update(counts)
        self.index_read = True

    def _note_chunk_info(self, header: bytes, fields: Fields, pairs: list[tuple[int, int]]) -> None:
        (chunk_pos,) = struct.unpack("<Q", _value(header, fields, b"chunk_pos", 8))
        s0, n0 = struct.unpack("<II", _value(header, fields, b"start_time", 8))
        s1, n1 = struct.unpack("<II", _value(header, fields, b"end_time", 8))
        self.chunk_infos[chunk_pos] = (s0 * _NS + n0, s1 * _NS + n1, sum(n for _, n in pairs))

    @staticmethod
    def _chunk_info_counts(header: bytes, fields: Fields, data: bytes) -> list[tuple[int, int]]:
        count = _u32(header, fields, b"count")
        if len(data) != 8 * count:
            raise ValueError(f"chunk info lists {count} connections in {len(data)} bytes")
        return list(struct.iter_unpack("<II", data))

    # ---- records in the file --------------------------------------------------------

    def _record(self, f: BinaryIO, pos: int) -> tuple[int, bytes, Fields, int, int]:
        """The record at ``pos``: (op, header bytes, its fields, data position, data length)."""
        place = f"byte {pos}"
        left = self.size - pos
        f.seek(pos)
        if left < 4:
            raise Damaged(place, "record truncated: the file ends inside its header length")
        (hlen,) = _U32.unpack(f.read(4))
        if hlen + 8 > left:
            problem = f"record truncated: a {hlen}-byte header does not fit in the {left} bytes left"
            raise Damaged(place, problem)
        header = f.read(hlen)
        (dlen,) = _U32.unpack(f.read(4))
        data_pos = pos + 8 + hlen
        try:
            fields = _fields(header, 0, hlen)
        except ValueError as e:
            raise Damaged(place, f"bad record header: {e}") from None
        try:
            op = _value(header, fields, b"op", 1)[0]
        except ValueError as e:
            raise Damaged(place, f"bad record header: {e}") from None
        if dlen > self.size - data_pos and op != OP_CHUNK:
            # a cut chunk may still be salvaged in part; other records are dropped whole
            left = self.size - data_pos
            raise Damaged(
                place, f"record truncated: its {dlen} data bytes run past the end of the file ({left} left)"
            )
        return op, header, fields, data_pos, dlen

    def _connection(self, header: bytes, fields: Fields, data: bytes, place: str) -> None:
        """Register a connection record (once per id) and its message definition."""
        try:
            conn = _u32(header, fields, b"conn")
            if conn in self.log.connections:
                return
            topic = _value(header, fields, b"topic").decode("utf-8", "replace")
            info = _fields(data, 0, len(data))
            rostype = _value(data, info, b"type").decode("utf-8", "replace")
            msgdef = _value(data, info, b"message_definition").decode("utf-8", "replace")
        except ValueError as e:
            raise Damaged(place, f"bad connection record: {e}") from None
        msgtype = ros1_msgtype(rostype)
        self.log.connections[conn] = Connection(conn, topic, msgtype, "ros1")
        self._register(msgtype, msgdef, f"connection {conn} ({topic})")

    def _register(self, msgtype: str, msgdef: str, who: str) -> None:
        if (msgtype, msgdef) in self.defs_seen:
            return
        self.defs_seen.add((msgtype, msgdef))
        store: Typestore = self.log.typestore
        if not msgdef.strip():
            if msgtype not in store.fielddefs:
                self.log.warnings.append(f"{who}: the bag gives no definition of {msgtype}")
            return
        try:
            clashes = add_over(store, msgtype, msgdef)
        except MemoryError:
            raise
        except Exception as e:  # rosbags' parser and compiler raise several kinds on bad text
            self.log.warnings.append(f"{who}: cannot parse the definition of {msgtype}: {_one_line(e)}")
            return
        for name in clashes:
            self.log.warnings.append(
                f"{who}: the bag's definition of {name} differs from rosbags' ROS1 Noetic one;"
                " decoding uses rosbags' definition"
            )

    # ---- the walk -------------------------------------------------------------------

    def _batches(self) -> Iterator[RawBatch]:
        try:
            with open(self.path, "rb") as f:
                yield from self._walk(f)
        except Damaged as d:
            if not self.salvage:
                raise LogReadError(self.path, d.place, d.problem) from None
            self.log.warnings.append(f"{d.place}: {d.problem}; dropped the rest of the file")
        except OSError as e:
            problem = f"read error: {_one_line(e.strerror or e)}"
            if not self.salvage:
                raise LogReadError(self.path, "", problem) from None
            self.log.warnings.append(f"{problem}; dropped the rest of the file")

    def _walk(self, f: BinaryIO) -> Iterator[RawBatch]:
        pos = self.first_record
        try:
            while pos < self.size:
                try:
                    op, header, fields, data_pos, dlen = self._record(f, pos)
                except Damaged as d:
                    if not self.salvage:
                        raise
                    nxt = self._resync(f, pos, d)
                    if nxt is None:
                        raise
                    pos = nxt
                    continue
                if op == OP_MSG_DATA:
                    self._loose_message(header, fields, f.read(dlen), f"byte {pos}")
                    if self.loose_bytes >= _LOOSE_FLUSH_BYTES:
                        yield from self._flush_loose()
                elif op == OP_CHUNK:
                    yield from self._flush_loose()
                    self.chunk_no += 1
                    if self.salvage and data_pos + dlen <= self.size:
                        yield from self._chunk_or_skip(f, header, fields, pos, data_pos, dlen)
                    else:
                        yield from self._chunk(f, header, fields, pos, data_pos, dlen)
                elif op == OP_CONNECTION:
                    self._connection(header, fields, f.read(dlen), f"byte {pos}")
                elif op == OP_CHUNK_INFO and not self.index_read:
                    try:
                        pairs = self._chunk_info_counts(header, fields, f.read(dlen))
                    except ValueError as e:
                        raise Damaged(f"byte {pos}", f"bad chunk info record: {e}") from None
                    for conn, n in pairs:
                        self.log.indexed_counts[conn] = self.log.indexed_counts.get(conn, 0) + n
                elif op not in (OP_INDEX_DATA, OP_CHUNK_INFO):
                    self._unknown_op(op, f"byte {pos}", "")
                pos = data_pos + dlen
            if self.index_pos > self.size:
                raise Damaged(
                    f"byte {self.size}",
                    f"the file ends before byte {self.index_pos}, where the bag header says the index"
                    " starts: the file is truncated",
                )
        except Damaged:
            if self.salvage:  # complete messages read before the damage are still good
                yield from self._flush_loose()
            raise
        yield from self._flush_loose()

    # ---- salvage: skipping damaged chunks ----------------------------------------------

    def _chunk_name(self, pos: int) -> str:
        info = self.chunk_infos.get(pos)
        span = f", log time {info[0]} to {info[1]} ns" if info else ""
        return f"chunk at byte {pos} (chunk {self.chunk_no}{span})"

    def _lost(self, f: BinaryIO, pos: int, after: int, kept: int) -> str:
        """How many messages of the chunk at ``pos`` were lost: from the index section's chunk info,
        else from the index data records at ``after`` (they follow a chunk)."""
        info = self.chunk_infos.get(pos)
        total = info[2] if info else self._count_index_data(f, after)
        if total is None:
            return "its messages lost (count unknown)" if not kept else "the rest lost (count unknown)"
        return f"{max(total - kept, 0)} messages lost"

    def _count_index_data(self, f: BinaryIO, pos: int) -> int | None:
        total = None
        try:
            while pos < self.size:
                op, header, fields, data_pos, dlen = self._record(f, pos)
                if op != OP_INDEX_DATA:
                    break
                total = (total or 0) + _u32(header, fields, b"count")
                pos = data_pos + dlen
        except (Damaged, ValueError, struct.error):
            pass
        return total

    def _chunk_or_skip(
        self, f: BinaryIO, header: bytes, fields: Fields, pos: int, data_pos: int, dlen: int
    ) -> Iterator[RawBatch]:
        """Salvage: a whole chunk that does not decompress or parse is skipped; the walk goes on."""
        kept = 0
        try:
            for batch in self._chunk(f, header, fields, pos, data_pos, dlen):
                kept += len(batch)
                yield batch
        except Damaged as d:
            problem = d.problem.removesuffix("; dropped this chunk")
            if d.place != f"chunk at byte {pos}":
                problem = f"{d.place}: {problem}"
            kept_text = f"kept its first {kept} messages, " if kept else "dropped the chunk, "
            lost = self._lost(f, pos, data_pos + dlen, kept)
            self.log.warnings.append(f"{self._chunk_name(pos)}: {problem}; {kept_text}{lost}")
        f.seek(data_pos + dlen)

    def _resync(self, f: BinaryIO, pos: int, d: Damaged) -> int | None:
        """Salvage at a record that does not parse: the position of the next chunk (from the index
        section's chunk infos, else by scanning), with a warning; None where there is none."""
        later = [p for p in self.chunk_infos if p > pos]
        nxt, how = (min(later), "the index") if later else (self._scan(f, pos + 1), "a scan")
        if nxt is None:
            return None
        what = f"{d.place}: {d.problem}"
        info, listed = self.chunk_infos.get(pos), self._count_index_data(f, nxt)
        if info is not None or listed is not None:  # a chunk's header: its index data follows it
            self.chunk_no += 1
            lost = info[2] if info is not None else listed
            what = f"{self._chunk_name(pos)}: {d.problem}; dropped the chunk, {lost} messages lost"
        self.log.warnings.append(
            f"{what}; skipped {nxt - pos} bytes to the next valid record at byte {nxt} (found by {how})"
        )
        return nxt

    def _scan(self, f: BinaryIO, start: int) -> int | None:
        """The next position from ``start`` where a well-formed chunk or index data record starts."""
        pos = start
        keys = (b"\x04\x00\x00\x00op=\x05", b"\x04\x00\x00\x00op=\x04")
        while pos < self.size:
            f.seek(pos)
            win = f.read(_SCAN_WINDOW + 512)
            hits = sorted(h for k in keys for h in _find_all(win, k, _SCAN_WINDOW))
            for h in hits:
                # the op field may come after others: try each header start up to 256 bytes before it
                for hs in range(h, max(h - 256, 4) - 1, -1):
                    (hlen,) = _U32.unpack_from(win, hs - 4)
                    if hs + hlen < h + 8 or hs + hlen + 4 > len(win):
                        continue
                    try:
                        op, _hdr, _fields_, data_pos, dlen = self._record(f, pos + hs - 4)
                    except Damaged:
                        continue
                    if op in (OP_CHUNK, OP_INDEX_DATA) and data_pos + dlen <= self.size:
                        return pos + hs - 4
            pos += _SCAN_WINDOW
        return None

    def _unknown_op(self, op: int, place: str, where: str) -> None:
        if (where, op) not in self.unknown_ops:
            self.unknown_ops.add((where, op))
            self.log.warnings.append(f"{place}: skipped a record with unknown op 0x{op:02x}{where}")

    def _loose_message(self, header: bytes, fields: Fields, data: bytes, place: str) -> None:
        try:
            conn = _u32(header, fields, b"conn")
            secs, nsecs = struct.unpack("<II", _value(header, fields, b"time", 8))
        except ValueError as e:
            raise Damaged(place, f"bad message record: {e}") from None
        if conn not in self.log.connections:
            raise Damaged(place, f"message for connection {conn}, which is not defined before it")
        times, payloads = self.loose.setdefault(conn, ([], []))
        times.append(secs * _NS + nsecs)
        payloads.append(data)
        self.loose_bytes += len(data)

    def _flush_loose(self) -> Iterator[RawBatch]:
        loose, self.loose, self.loose_bytes = self.loose, {}, 0
        for conn, (times, payloads) in loose.items():
            yield RawBatch.from_payloads(conn, np.array(times, dtype=np.int64), payloads)

    def _chunk(
        self, f: BinaryIO, header: bytes, fields: Fields, pos: int, data_pos: int, dlen: int
    ) -> Iterator[RawBatch]:
        place = f"chunk at byte {pos}"
        try:
            compression = _value(header, fields, b"compression").decode("ascii", "replace")
            size = _u32(header, fields, b"size")
        except ValueError as e:
            raise Damaged(place, f"bad chunk header: {e}") from None
        if compression not in ("none", "bz2", "lz4"):
            raise Damaged(place, f"unknown chunk compression '{compression}' (known: none, bz2, lz4)")
        have = min(dlen, self.size - data_pos)
        data, problem = _inflate(compression, f.read(have), size)
        if have < dlen:
            problem = f"chunk truncated: the file ends {dlen - have} bytes before the chunk's end"
        if problem is not None and not self.salvage:
            raise Damaged(place, problem)
        if problem is not None and have == dlen and compression != "none":
            # the compressed bytes are all there but wrong: what they decoded to before the
            # error was detected is not checked by any CRC yet, so none of it is trusted
            raise Damaged(place, f"{problem}; dropped this chunk")
        batches, damage = self._split(data, place)
        if problem is not None and damage is not None and damage.problem.startswith("record truncated"):
            damage = None  # a partial chunk ends mid-record: the chunk's problem says why
        if damage is not None and not self.salvage:
            raise damage
        self._check_order(batches)
        yield from batches
        if damage is not None:
            raise damage
        if problem is not None:
            kept = sum(len(b) for b in batches)
            raise Damaged(place, f"{problem}; kept the {kept} whole messages before the damage")

    def _check_order(self, batches: list[RawBatch]) -> None:
        if not batches:
            return
        lo = min(int(b.log_time.min()) for b in batches)
        hi = max(int(b.log_time.max()) for b in batches)
        if self.chunk_end_max is not None and lo < self.chunk_end_max and not self.warned_unsorted:
            self.warned_unsorted = True
            self.log.warnings.append(UNSORTED_WARNING)
        self.chunk_end_max = hi if self.chunk_end_max is None else max(self.chunk_end_max, hi)

    def _split(self, data: bytes, place: str) -> tuple[list[RawBatch], Damaged | None]:
        """The messages of a decompressed chunk as one batch per connection, and any damage.

        This loop is the reader's hot path, so it does as little per record as it can. Once
        one message header has been parsed, the next ones usually have the same layout: one
        ``unpack_from`` then gives its fixed bytes (lengths and field names, compared with
        the learnt ones), the connection id and the data length. Times are read for the whole
        chunk at once afterwards, from the offsets noted here. Anything else (connection
        records, other layouts, damage) takes the slow path, which parses field by field.
        """
        n = len(data)
        unpack = _U32.unpack_from
        known = self.log.connections
        found: list[int] = []  # (conn, time offset, payload start, payload size) per message
        note = found.extend
        others = 0  # records that are not messages, to number records in messages
        # the learnt layout (see _layout); until there is one, pos + fixed <= n never holds
        fixed = n + 1
        layout = _U32.unpack_from
        i0 = i1 = i2 = ic = t_at = 0
        f0 = f1 = f2 = b""
        pos = 0
        damage: Damaged | None = None
        while pos < n:
            if pos + fixed <= n:
                r = layout(data, pos)
                if r[i0] == f0 and r[i1] == f1 and r[i2] == f2:
                    conn = r[ic]
                    dlen = r[-1]
                    ds = pos + fixed
                    if ds + dlen <= n and conn in known:
                        note((conn, pos + t_at, ds, dlen))
                        pos = ds + dlen
                        continue
                    # damage: the slow path below says what it is
            rec = len(found) // 4 + others + 1
            where = f"{place}, record {rec}"
            if pos + 4 > n:
                damage = Damaged(where, "record truncated inside its header length")
                break
            (hlen,) = unpack(data, pos)
            hs = pos + 4
            he = hs + hlen
            if he + 4 > n:
                damage = Damaged(where, "record truncated inside its header")
                break
            (dlen,) = unpack(data, he)
            ds = he + 4
            de = ds + dlen
            if de > n:
                damage = Damaged(where, "record truncated inside its data")
                break
            try:
                fields = _fields(data, hs, he)
                op = _value(data, fields, b"op", 1)[0]
                if op == OP_MSG_DATA:
                    conn = _u32(data, fields, b"conn")
                    t0, t1 = fields.get(b"time", (0, 0))
                    if t1 - t0 != 8:
                        raise ValueError("the 'time' field is missing or not 8 bytes")
                elif op == OP_CONNECTION:
                    header = data[hs:he]
                    self._connection(header, _fields(header, 0, hlen), data[ds:de], where)
            except ValueError as e:
                damage = Damaged(where, f"bad record header: {e}")
                break
            except Damaged as d:
                damage = d
                break
            if op == OP_MSG_DATA:
                if conn not in known:
                    damage = Damaged(where, f"message for connection {conn}, which is not defined before it")
                    break
                note((conn, t0, ds, dlen))
                if hlen == _MSG_HEADER_LEN and len(fields) == 3:
                    t_at = t0 - pos
                    unpacker, (i0, i1, i2), (f0, f1, f2), ic = _layout(
                        data, pos, fields[b"conn"][0] - pos, t_at
                    )
                    layout = unpacker.unpack_from
                    fixed = 8 + hlen
            else:
                others += 1
                if op != OP_CONNECTION:
                    self._unknown_op(op, where, " inside a chunk")
            pos = de
        return self._group(data, found), damage

    @staticmethod
    def _group(data: bytes, found: list[int]) -> list[RawBatch]:
        """Batches from ``_split``'s flat list of (conn, time offset, start, size) per message."""
        if not found:
            return []
        buf = np.frombuffer(data, dtype=np.uint8)
        table = np.array(found, dtype=np.int64).reshape(-1, 4)
        c, st, sz = table[:, 0], table[:, 2].copy(), table[:, 3].copy()
        stamp = gather(buf, table[:, 1], 8).view("<u4")
        times = stamp[:, 0].astype(np.int64) * _NS + stamp[:, 1].astype(np.int64)
        if (c == c[0]).all():
            return [RawBatch(int(c[0]), times, buf, st, sz)]
        order = np.argsort(c, kind="stable")
        sc = c[order]
        groups = np.split(order, np.flatnonzero(sc[1:] != sc[:-1]) + 1)
        groups.sort(key=lambda g: int(g[0]))  # connections in the order the chunk first has them
        return [RawBatch(int(c[g[0]]), times[g], buf, st[g], sz[g]) for g in groups]
