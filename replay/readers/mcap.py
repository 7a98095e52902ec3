"""MCAP container reader: records, chunks and message indexes, read without per-message objects.

The data section is walked record by record with plain ``read`` calls (memory stays at a
few chunks). A chunk is read, decompressed (none / zstd / lz4 frame) and its CRC checked on a
worker thread while the walk goes on (``_Inflater``; the results are taken in file order, so
the output does not depend on the threads); the message index records that follow it give
every message's offset inside the chunk, so a chunk's messages are located with numpy alone,
and a channel's records of one size are gathered in one go. Chunks without indexes, or
holding channels not declared yet, are walked record by record. Schemas become typestore
definitions (``ros2msg``, ``ros2idl``, ``ros1msg``); channels become connections.

The summary section is used for its statistics (``indexed_counts``, and ``expected_counts``
for a whole read, which sizes the streams' arrays beforehand) and its chunk index (with
``time_range``: which chunks to read and how many messages they hold); damage is reported
with the byte offset of the record where it was found.
"""

from __future__ import annotations

import io
import os
import struct
import threading
import zlib
from collections import deque
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .columnar import constant_rows, gather
from .errors import Damaged, LogReadError
from .raw import Connection, RawBatch, RawLog, holdable
from .typestores import TypeCollector, ros2_name

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_STATISTICS, OP_METADATA, OP_DATA_END = 0x07, 0x08, 0x0B, 0x0C, 0x0F

_ENCODINGS = {"cdr": "cdr", "ros1": "ros1", "json": "json"}
_INDEX_ENTRY = np.dtype([("t", "<u8"), ("o", "<u8")])
#: a message record after its opcode: length u64, channel u16, sequence u32, log time u64, ...
_MESSAGE_HEAD = np.dtype(
    {"names": ["length", "log_time"], "formats": ["<u8", "<u8"], "offsets": [0, 14], "itemsize": 22}
)
_LOOSE_BATCH = 65536  # messages outside chunks are handed on in batches of this size
_SALVAGE_STEP = 1 << 16  # compressed bytes fed at a time when a cut chunk is salvaged
_SCAN_WINDOW = 1 << 20  # bytes read at a time when scanning for the next valid record
_COMPRESSIONS = (b"", b"zstd", b"lz4")
_MAX_WORKERS = 4  # threads decompressing chunks beside the walk, at most
_PREAD = hasattr(os, "pread")


class _Buf:
    """Little-endian field reader over one record's content; errors name the record."""

    def __init__(self, data: bytes | memoryview, place: str) -> None:
        self.d = data
        self.i = 0
        self.place = place

    def need(self, n: int) -> None:
        if self.i + n > len(self.d):
            raise Damaged(self.place, "record content ends early")

    def u16(self) -> int:
        self.need(2)
        (v,) = struct.unpack_from("<H", self.d, self.i)
        self.i += 2
        return v

    def u32(self) -> int:
        self.need(4)
        (v,) = struct.unpack_from("<I", self.d, self.i)
        self.i += 4
        return v

    def u64(self) -> int:
        self.need(8)
        (v,) = struct.unpack_from("<Q", self.d, self.i)
        self.i += 8
        return v

    def raw(self, n: int) -> bytes:
        self.need(n)
        v = bytes(self.d[self.i : self.i + n])
        self.i += n
        return v

    def string(self) -> str:
        return self.raw(self.u32()).decode("utf-8", errors="replace")

    def str_map(self) -> dict[str, str]:
        end = self.u32() + self.i
        out = {}
        while self.i < end:
            k = self.string()
            out[k] = self.string()
        return out


_LOCAL = threading.local()


def _zstd():
    """This thread's zstd decompressor: made once, not once a chunk (a one-shot ``decompress``
    starts each frame afresh, after an error too; one object is not shared between threads)."""
    d = getattr(_LOCAL, "zstd", None)
    if d is None:
        import zstandard

        d = _LOCAL.zstd = zstandard.ZstdDecompressor()
    return d


def _decompress(compression: str, data: bytes, size: int, place: str) -> bytes:
    try:
        if compression == "":
            out = data
        elif compression == "zstd":
            out = _zstd().decompress(data, max_output_size=size)
        elif compression == "lz4":
            import lz4.frame

            out = lz4.frame.decompress(data)
        else:
            raise Damaged(place, f"unknown chunk compression {compression!r}")
    except Damaged:
        raise
    except Exception as exc:  # the codecs raise their own error types
        raise Damaged(place, f"chunk does not decompress ({compression}): {exc}") from None
    if len(out) != size:
        raise Damaged(place, f"chunk decompresses to {len(out)} bytes, its record says {size}")
    return out


def _decompress_prefix(compression: str, data: bytes, size: int) -> bytes:
    """What a cut-short chunk's compressed bytes give, decompressed as a stream.

    Fed in pieces so that the output before a damaged or missing block survives; at most
    ``size`` bytes (the chunk's stated uncompressed size) are kept.
    """
    if compression == "":
        return bytes(data[:size])
    if compression == "zstd":
        import zstandard

        dec = zstandard.ZstdDecompressor().decompressobj()
    elif compression == "lz4":
        import lz4.frame

        dec = lz4.frame.LZ4FrameDecompressor()
    else:
        return b""
    out: list[bytes] = []
    got = 0
    view = memoryview(data)
    try:
        for off in range(0, len(data), _SALVAGE_STEP):
            part = dec.decompress(bytes(view[off : off + _SALVAGE_STEP]))
            out.append(part)
            got += len(part)
            if got >= size:
                break
    except Exception:  # the codecs raise their own error types; keep what came before
        pass
    return b"".join(out)[:size]


def _chunk_header(body: bytes | memoryview, place: str) -> tuple[int, int, int, int, str, int, int]:
    """(start, end, uncompressed size, crc, compression, records start, records length) of a chunk."""
    b = _Buf(body, place)
    start, end, size, crc = b.u64(), b.u64(), b.u64(), b.u32()
    compression = b.string()
    n = b.u64()
    return start, end, size, crc, compression, b.i, n


def _inflate(body: bytes, place: str) -> bytes:
    """A chunk record's content -> its records, decompressed, the CRC checked (``Damaged`` if not).

    Runs on a worker thread: zstandard, lz4 and zlib.crc32 let go of the GIL on large buffers."""
    b = _Buf(body, place)
    b.u64(), b.u64()
    size, crc = b.u64(), b.u32()
    compression = b.string()
    n = b.u64()
    b.need(n)
    data = _decompress(compression, memoryview(body)[b.i : b.i + n], size, place)
    if crc and zlib.crc32(data) != crc:
        raise Damaged(place, "CRC of the decompressed chunk does not match (corrupt chunk)")
    return data


def _read_inflate(fd: int, at: int, length: int, place: str) -> bytes:
    """``_inflate`` of the chunk record content of ``length`` bytes at byte ``at`` of the open file
    ``fd``, read there (``os.pread`` leaves the walk's file position alone)."""
    body = os.pread(fd, length, at)
    if len(body) != length:
        raise Damaged(place, "the file ends inside the chunk (changed while read?)")
    return _inflate(body, place)


@dataclass
class _Pending:
    """A chunk the walk has met: its reading and decompression under way, its message indexes as
    they come."""

    pos: int
    no: int  # its ordinal in the file, for warnings
    data: Future
    indexes: list[bytes] = field(default_factory=list)


class _Inflater:
    """Runs ``_inflate`` on a few threads (made on first use, for one read), or in the caller's
    thread where the machine has one core or the file one chunk (``chunks``, from the chunk index;
    None: not known). ``depth``: chunks read ahead of the one handed on.

    One core is left to the walk and the decoding, which run in the caller's thread: on two
    cores one worker keeps up with them, and a second one would only compete with them."""

    def __init__(self, chunks: int | None = None) -> None:
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
        self.workers = max(0, min(cores - 1, _MAX_WORKERS))
        if chunks is not None and chunks < 2:  # nothing to overlap: no thread is worth starting
            self.workers = 0
        self.depth = max(1, 2 * self.workers)
        self.pool: ThreadPoolExecutor | None = None

    def submit(self, fn, *args) -> Future:
        if self.workers:
            if self.pool is None:
                self.pool = ThreadPoolExecutor(self.workers, thread_name_prefix="mcap-inflate")
            return self.pool.submit(fn, *args)
        done: Future = Future()
        try:
            done.set_result(fn(*args))
        except Exception as exc:  # handed on with the chunk, as a worker's would be
            done.set_exception(exc)
        return done

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)
            self.pool = None


class _McapFile:
    def __init__(self, path: Path, salvage: bool, time_range: tuple[int, int] | None) -> None:
        self.path = path
        self.salvage = salvage
        self.time_range = time_range
        self.size = path.stat().st_size
        self.f: io.BufferedReader  # open only while the summary or the data section is read
        self.types = TypeCollector(ros1=False)
        self.schemas: dict[int, tuple[str, str, str]] = {}
        self.connections: dict[int, Connection] = {}
        self.channel_schema: dict[int, int] = {}
        self.warnings: list[str] = []
        self.metadata: dict[str, dict[str, str]] = {}
        self.counts: dict[int, int] = {}
        self.chunk_ranges: list[tuple[int, int, int]] = []  # (start_ns, end_ns, offset) from the index
        #: chunk offset -> (channel, offset) of its message index records, from the chunk index
        self.chunk_indexes: dict[int, list[tuple[int, int]]] = {}
        self.chunk_no = -1  # the ordinal of the last chunk the walk met, for warnings

    # -- records ---------------------------------------------------------------------
    def record_at(self, pos: int) -> tuple[int, int]:
        if not 0 <= pos < self.size:  # an offset from a damaged index (a u64: seek refuses 2^63)
            raise Damaged(f"byte {pos}", f"a record offset past the end of the file at byte {self.size}")
        self.f.seek(pos)
        head = self.f.read(9)
        if len(head) < 9:
            raise Damaged(f"byte {pos}", "file ends inside a record header (truncated file?)")
        op, length = struct.unpack("<BQ", head)
        if op == 0:
            raise Damaged(f"byte {pos}", "invalid record opcode 0x00 (corrupt data)")
        if pos + 9 + length > self.size:
            raise Damaged(
                f"byte {pos}",
                f"record of {length} bytes runs past the end of the file at byte {self.size} "
                "(truncated file?)",
            )
        return op, length

    def content(self, length: int) -> bytes:
        return self.f.read(length)

    def schema(self, b: _Buf) -> None:
        sid = b.u16()
        name, encoding = b.string(), b.string()
        data = b.raw(b.u32())
        self.schemas[sid] = (name, encoding, data.decode("utf-8", errors="replace"))
        if encoding in ("ros2msg", "ros1msg"):
            self.types.add_msgdef(name, data.decode("utf-8", errors="replace"))
        elif encoding == "ros2idl":
            self.types.add_msgdef(name, data.decode("utf-8", errors="replace"), fmt="idl")

    def channel(self, b: _Buf) -> None:
        cid, sid = b.u16(), b.u16()
        topic, msg_enc = b.string(), b.string()
        name = self.schemas.get(sid, ("", "", ""))[0]
        self.connections[cid] = Connection(
            cid, topic, ros2_name(name) if name else "", _ENCODINGS.get(msg_enc, "")
        )
        self.channel_schema[cid] = sid

    # -- summary ---------------------------------------------------------------------
    def read_summary(self) -> None:
        if self.size < len(MAGIC) * 2 + 29:
            return
        with open(self.path, "rb") as self.f:
            self._summary()

    def _summary(self) -> None:
        self.f.seek(self.size - len(MAGIC) - 29)
        tail = self.f.read(29 + len(MAGIC))
        if tail[-8:] != MAGIC or tail[0] != OP_FOOTER:
            self.warnings.append("no footer at the end of the file (truncated?); read without the summary")
            return
        summary_start = struct.unpack_from("<Q", tail, 9)[0]
        if summary_start == 0:
            return
        pos, end = summary_start, self.size - len(MAGIC) - 29
        try:
            while pos < end:
                op, length = self.record_at(pos)
                b = _Buf(self.content(length), f"summary record at byte {pos}")
                if op == OP_SCHEMA:
                    self.schema(b)
                elif op == OP_CHANNEL:
                    self.channel(b)
                elif op == OP_STATISTICS:
                    b.i = 8 + 2 + 4 + 4 + 4 + 4 + 8 + 8
                    end_map = b.u32() + b.i
                    while b.i < end_map:
                        cid = b.u16()
                        self.counts[cid] = b.u64()
                elif op == OP_CHUNK_INDEX:
                    start_t, end_t, offset = b.u64(), b.u64(), b.u64()
                    self.chunk_ranges.append((start_t, end_t, offset))
                    # where its message indexes are: to count what a damaged chunk loses, and what
                    # the chunks of a time range hold
                    b.u64()
                    end_map = b.u32() + b.i
                    idx = []
                    while b.i < end_map:
                        idx.append((b.u16(), b.u64()))
                    self.chunk_indexes[offset] = idx
                pos += 9 + length
        except Damaged as exc:
            self.warnings.append(f"{exc.place}: {exc.problem}; the summary is ignored")
            self.counts.clear()
            self.chunk_ranges.clear()
            self.chunk_indexes.clear()
            if self.salvage:
                self._rescue_definitions(pos + 1, end)

    def counts_in_range(self) -> dict[int, int]:
        """Messages per channel in the chunks that ``time_range`` keeps, from their message index
        records (located by the chunk index); empty where any of them cannot be read as one."""
        counts: dict[int, int] = {}
        skip = self._skipped_chunks()
        try:
            with open(self.path, "rb") as f:
                for _s, _e, offset in self.chunk_ranges:
                    if offset in skip:
                        continue
                    if offset not in self.chunk_indexes:
                        return {}
                    for cid, at in self.chunk_indexes[offset]:
                        f.seek(at)
                        head = f.read(15)
                        if len(head) < 15:
                            return {}
                        op, length, channel, nbytes = struct.unpack("<BQHI", head)
                        if op != OP_MESSAGE_INDEX or channel != cid or nbytes != length - 6 or nbytes % 16:
                            return {}
                        counts[cid] = counts.get(cid, 0) + nbytes // 16
        except OSError:
            return {}
        return counts

    def _rescue_definitions(self, start: int, end: int) -> None:
        """Salvage after a damaged summary record: the schema and channel records still whole in the
        rest of the summary, found by a scan. A writer puts each definition in the first chunk that
        uses it too, but when that chunk is damaged as well, these are the only copies left, and
        without them every later message is on an undeclared channel."""
        self.f.seek(start)
        data = self.f.read(max(0, end - start))
        found, i = 0, 0
        while i + 9 <= len(data):
            at = min((j for j in (data.find(b"\x03", i), data.find(b"\x04", i)) if j >= 0), default=-1)
            if at < 0 or at + 9 > len(data):
                break
            op, length = struct.unpack_from("<BQ", data, at)
            body = data[at + 9 : at + 9 + length] if at + 9 + length <= len(data) else b""
            if body and self._whole_definition(op, body):
                b = _Buf(body, f"summary record at byte {start + at}")
                (self.schema if op == OP_SCHEMA else self.channel)(b)
                found += 1
                i = at + 9 + length
            else:
                i = at + 1
        if found:
            self.warnings.append(
                f"kept {found} schema and channel records found whole in the damaged summary"
            )

    def _whole_definition(self, op: int, body: bytes) -> bool:
        """Whether ``body`` parses as exactly one schema (op 0x03) or channel (0x04) record, with
        text fields that are UTF-8, an id not yet defined and nothing left over."""
        b = _Buf(body, "")
        try:
            ident = b.u16()
            if op == OP_CHANNEL:
                b.u16()
            texts = [b.raw(b.u32()) for _ in range(2)]
            b.raw(b.u32())  # a schema's data, a channel's metadata map
            if b.i != len(body) or not texts[0]:
                return False
            for t in texts:
                t.decode("utf-8")
        except (Damaged, UnicodeDecodeError):
            return False
        return ident not in (self.schemas if op == OP_SCHEMA else self.connections)

    # -- data section ----------------------------------------------------------------
    def batches(self) -> Iterator[RawBatch]:
        with open(self.path, "rb") as self.f:
            try:
                yield from self._walk()
            except Damaged as exc:
                if not self.salvage:
                    raise LogReadError(self.path, exc.place, exc.problem) from None
                self.warnings.append(f"{exc.place}: {exc.problem}; dropped everything from there on")

    def _walk(self) -> Iterator[RawBatch]:
        inflater = _Inflater(len(self.chunk_ranges) if self.chunk_ranges else None)
        try:
            yield from self._records(inflater)
        finally:
            inflater.close()

    def _records(self, inflater: _Inflater) -> Iterator[RawBatch]:
        """The records of the data section, in file order.

        A chunk is handed to ``inflater`` (read, decompressed and its CRC checked on a worker
        thread) as soon as the walk meets it, and its messages are handed on once
        ``inflater.depth`` later chunks have been met, or before any record outside chunks,
        damage, or the end: the batches come in file order whatever the threads do, and only
        reading and decompression run beside the walk (every schema, channel, batch and warning
        is made here, in order).
        """
        pos = len(MAGIC)
        pending: deque[_Pending] = deque()  # chunks read, oldest first, not yet handed on
        current: _Pending | None = None  # the chunk whose message indexes are being read
        loose: dict[int, tuple[list, list]] = {}
        skip = self._skipped_chunks()
        in_flight = inflater.depth
        while pos < self.size:
            try:
                op, length = self.record_at(pos)
                if self.salvage:
                    self._check_record(pos, op, length)
            except Damaged as exc:
                while pending and (self.salvage or pending[0] is not current):
                    yield from self._hand_on(pending.popleft())  # what came before, in order
                current = None
                if not self.salvage:  # the chunk right before it is not read: this damage is reported
                    raise
                nxt = yield from self._after_damage(pos, exc)
                if nxt is None:
                    break
                pos = nxt
                continue
            if op == OP_MESSAGE_INDEX:
                if current is not None:
                    current.indexes.append(self.content(length))
                pos += 9 + length
                continue
            current = None
            if op in (OP_DATA_END, OP_FOOTER):
                break
            if op == OP_CHUNK:
                self.chunk_no += 1
                if pos not in skip:
                    place = f"chunk at byte {pos}"
                    if _PREAD:  # read on the worker too: the walk goes on to the message indexes
                        job = inflater.submit(_read_inflate, self.f.fileno(), pos + 9, length, place)
                    else:
                        job = inflater.submit(_inflate, self.content(length), place)
                    current = _Pending(pos, self.chunk_no, job)
                    pending.append(current)
                pos += 9 + length
                while len(pending) > in_flight and pending[0] is not current:  # its indexes follow
                    yield from self._hand_on(pending.popleft())
                continue
            while pending:  # a record outside chunks: the chunks before it first
                yield from self._hand_on(pending.popleft())
            self.f.seek(pos + 9)  # handing on may have read elsewhere in the file
            body = self.content(length)
            b = _Buf(body, f"record at byte {pos}")
            try:
                if op == OP_SCHEMA:
                    self.schema(b)
                elif op == OP_CHANNEL:
                    self.channel(b)
                elif op == OP_METADATA:
                    name = b.string()
                    self.metadata[name] = b.str_map()
                elif op == OP_MESSAGE:
                    cid, _seq, log_time = b.u16(), b.u32(), b.u64()
                    if cid not in self.connections:
                        raise Damaged(
                            f"record at byte {pos}", f"message on channel {cid}, which is not declared"
                        )
                    ts, ps = loose.setdefault(cid, ([], []))
                    ts.append(log_time)
                    ps.append(body[22:])
                    if len(ts) >= _LOOSE_BATCH:
                        yield RawBatch.from_payloads(cid, np.array(ts, dtype=np.int64), ps)
                        loose[cid] = ([], [])
            except Damaged as exc:
                if not self.salvage:
                    raise
                self.warnings.append(f"{exc.place}: {exc.problem}; skipped this record")
            pos += 9 + length
        while pending:
            yield from self._hand_on(pending.popleft())
        for cid, (ts, ps) in loose.items():
            if ts:
                yield RawBatch.from_payloads(cid, np.array(ts, dtype=np.int64), ps)

    # -- salvage ---------------------------------------------------------------------
    def _check_record(self, pos: int, op: int, length: int) -> None:
        """Salvage: a record whose opcode is unknown, or a chunk whose length does not hold exactly its
        fields, is damage (a wrong length would send the walk into the middle of other data)."""
        if op > OP_DATA_END + 1:
            raise Damaged(f"byte {pos}", f"unknown record opcode 0x{op:02x} (corrupt data?)")
        if op != OP_CHUNK:
            return
        head = self.f.read(49)
        self.f.seek(pos + 9)
        if len(head) >= 40:
            (clen,) = struct.unpack_from("<I", head, 28)
            if clen <= 4 and len(head) >= 40 + clen:
                (n,) = struct.unpack_from("<Q", head, 32 + clen)
                if 40 + clen + n == length:
                    return
        raise Damaged(f"chunk at byte {pos}", "the chunk's length does not match its fields (corrupt header)")

    def _chunk_name(self, pos: int, body: bytes | None, no: int | None = None) -> str:
        """``chunk at byte 4096 (chunk 3, log time a to b ns)``; times from the index, else its header.

        ``no``: the chunk's ordinal, when the walk has gone past it (default: the last chunk met)."""
        times = next(((s, e) for s, e, off in self.chunk_ranges if off == pos), None)
        if times is None and body is None:
            self.f.seek(pos + 9)
            body = self.f.read(16)
        if times is None and len(body) >= 16:
            times = struct.unpack_from("<QQ", body, 0)
        span = f", log time {times[0]} to {times[1]} ns" if times else ""
        return f"chunk at byte {pos} (chunk {self.chunk_no if no is None else no}{span})"

    @staticmethod
    def _indexed_count(indexes: list[bytes]) -> int | None:
        """How many messages a chunk's message index records list, or None where they are unusable."""
        if not indexes:
            return None
        n = 0
        for rec in indexes:
            if len(rec) < 6:
                return None
            _cid, nbytes = struct.unpack_from("<HI", rec, 0)
            if nbytes != len(rec) - 6 or nbytes % 16:
                return None
            n += nbytes // 16
        return n

    def _lost_in(self, pos: int, indexes: list[bytes]) -> int | None:
        """The message count of the chunk at ``pos``: its message index records, else the summary's."""
        lost = self._indexed_count(indexes)
        if lost is None and pos in self.chunk_indexes:
            recs = []
            try:
                for _cid, off in self.chunk_indexes[pos]:
                    op, length = self.record_at(off)
                    if op != OP_MESSAGE_INDEX:
                        return None
                    recs.append(self.content(length))
            except Damaged:
                return None
            lost = self._indexed_count(recs)
        return lost

    def _hand_on(self, chunk: _Pending) -> Iterator[RawBatch]:
        """A chunk's batches, once its decompression is done. Salvage: none, and a warning, when it
        fails its CRC, does not decompress or its records cannot be read."""
        if not self.salvage:
            yield from self._chunk(chunk.pos, chunk.data.result(), chunk.indexes)
            return
        try:
            batches = list(self._chunk(chunk.pos, chunk.data.result(), chunk.indexes))
        except Damaged as exc:
            lost = self._lost_in(chunk.pos, chunk.indexes)
            count = f"{lost} messages lost" if lost is not None else "its messages lost (count unknown)"
            name = self._chunk_name(chunk.pos, None, chunk.no)
            self.warnings.append(f"{name}: {exc.problem}; dropped the chunk, {count}")
            return
        yield from batches

    def _after_damage(self, pos: int, exc: Damaged) -> Iterator[RawBatch]:
        """Salvage at a record that cannot be read: the readable part of a cut chunk, then where to go on.

        Returns (as the generator's value) the offset of the next valid record, or None when
        reading ends here.
        """
        self.f.seek(pos)
        head = self.f.read(9)
        footer_ok = self._has_footer()
        is_chunk = len(head) == 9 and head[0] == OP_CHUNK
        if is_chunk:
            self.chunk_no += 1
        if is_chunk and not footer_ok:
            yield from self._cut_chunk(pos)
            return None
        nxt = self._next_chunk_from_index(pos)
        how = "the chunk index"
        if nxt is None:
            nxt = self._scan_for_record(pos + 1)
            how = "a scan"
        if nxt is None:
            self.warnings.append(f"{exc.place}: {exc.problem}; dropped everything from there on")
            return None
        what = f"{exc.place}: {exc.problem};"
        if is_chunk:
            lost = self._lost_in(pos, [])
            if lost is None:
                lost = self._count_indexes_at(nxt)
            count = f"{lost} messages lost" if lost is not None else "its messages lost (count unknown)"
            what = f"{self._chunk_name(pos, None)}: {exc.problem}; dropped the chunk, {count};"
        self.warnings.append(
            f"{what} skipped {nxt - pos} bytes to the next valid record at byte {nxt} (found by {how})"
        )
        return nxt

    def _has_footer(self) -> bool:
        if self.size < len(MAGIC) * 2 + 29:
            return False
        self.f.seek(self.size - len(MAGIC) - 29)
        tail = self.f.read(29 + len(MAGIC))
        return tail[-8:] == MAGIC and tail[0] == OP_FOOTER

    def _next_chunk_from_index(self, pos: int) -> int | None:
        later = [off for _s, _e, off in self.chunk_ranges if off > pos]
        return min(later) if later else None

    def _scan_for_record(self, start: int) -> int | None:
        """The offset of the next byte from ``start`` where a well-formed chunk record starts, or None.

        A candidate must be an opcode 0x06 whose length holds exactly its header fields and
        records and ends inside the file; its CRC is checked when it is read.
        """
        pos = start
        while pos < self.size:
            self.f.seek(pos)
            win = self.f.read(_SCAN_WINDOW + 64)
            if len(win) < 9:
                return None
            at = self._candidate(win, 0)
            while at >= 0:
                if self._plausible(win, at, pos):
                    return pos + at
                at = self._candidate(win, at + 1)
            pos += _SCAN_WINDOW
        return None

    @staticmethod
    def _candidate(win: bytes, at: int) -> int:
        """The next byte from ``at`` that is a chunk or message index opcode, or -1."""
        a, b = win.find(b"\x06", at, _SCAN_WINDOW), win.find(b"\x07", at, _SCAN_WINDOW)
        return b if a < 0 else a if b < 0 else min(a, b)

    def _plausible(self, win: bytes, at: int, base: int) -> bool:
        """Whether ``win[at:]`` starts a well-formed chunk or message index record."""
        unpack = struct.unpack_from
        if at + 15 > len(win):
            return False
        op, length = unpack("<BQ", win, at)
        if base + at + 9 + length > self.size:
            return False
        if op == OP_MESSAGE_INDEX:
            _cid, nbytes = unpack("<HI", win, at + 9)
            if nbytes != length - 6 or nbytes % 16:
                return False
            nxt = at + 9 + length  # a message index is followed by another, a chunk or the data end
            return nxt < len(win) and win[nxt] in (OP_MESSAGE_INDEX, OP_CHUNK, OP_DATA_END)
        if at + 49 > len(win):
            return False
        start, end, _size, _crc, clen = unpack("<QQQII", win, at + 9)
        c_at = at + 41
        return (
            start <= end
            and clen <= 4
            and c_at + clen + 8 <= len(win)
            and win[c_at : c_at + clen] in _COMPRESSIONS
            and 40 + clen + unpack("<Q", win, c_at + clen)[0] == length
        )

    def _count_indexes_at(self, pos: int) -> int | None:
        """Messages listed by the message index records that start at ``pos``, or None if none do."""
        recs = []
        try:
            while pos < self.size:
                op, length = self.record_at(pos)
                if op != OP_MESSAGE_INDEX:
                    break
                recs.append(self.content(length))
                pos += 9 + length
        except Damaged:
            pass
        return self._indexed_count(recs)

    def _cut_chunk(self, pos: int) -> Iterator[RawBatch]:
        """The whole messages at the start of a chunk that the end of the file cuts short."""
        self.f.seek(pos + 9)
        body = self.f.read()
        name = self._chunk_name(pos, body)
        try:
            _s, _e, size, _crc, compression, at, _n = _chunk_header(body, f"chunk at byte {pos}")
            data = _decompress_prefix(compression, body[at:], size)
            found = self._scan_chunk(data, f"chunk at byte {pos}", partial=True)
            buf = np.frombuffer(data, dtype=np.uint8)
            batches = [self._batch(cid, buf, offsets, name) for cid, offsets in found]
        except Damaged as exc:
            self.warnings.append(
                f"{name}: the file ends inside it (truncated file?) and {exc.problem};"
                " dropped it and everything after it"
            )
            return
        kept = sum(len(b) for b in batches)
        self.warnings.append(
            f"{name}: the file ends inside it (truncated file?); kept the {kept} whole messages of its"
            " readable part, dropped the rest of the file"
        )
        yield from batches

    def _skipped_chunks(self) -> set[int]:
        if self.time_range is None or not self.chunk_ranges:
            return set()
        t0, t1 = self.time_range
        return {off for start, end, off in self.chunk_ranges if end < t0 or start >= t1}

    def _chunk(self, pos: int, data: bytes, indexes: list[bytes]) -> Iterator[RawBatch]:
        """The batches of a chunk's decompressed records (``_inflate``)."""
        place = f"chunk at byte {pos}"
        buf = np.frombuffer(data, dtype=np.uint8)
        located = self._from_indexes(indexes, buf, place)
        if located is None:
            located = self._scan_chunk(data, place)
        for cid, offsets in located:
            yield self._batch(cid, buf, offsets, place)

    def _from_indexes(self, indexes: list[bytes], buf: np.ndarray, place: str):
        """Message offsets per channel from the chunk's message index records, or None."""
        if not indexes:
            return None
        out = []
        for rec in indexes:
            if len(rec) < 6:
                return None
            cid, nbytes = struct.unpack_from("<HI", rec, 0)
            if cid not in self.connections or nbytes != len(rec) - 6 or nbytes % 16:
                return None  # channel declared inside the chunk, or an odd index: walk instead
            entries = np.frombuffer(rec, dtype=_INDEX_ENTRY, offset=6)
            offsets = entries["o"].astype(np.int64)
            if np.any(offsets[1:] < offsets[:-1]):  # recorded order, not index order
                offsets = np.sort(offsets, kind="stable")
            if offsets.size and (
                offsets[0] < 0 or offsets[-1] + 31 > buf.size or np.any(buf[offsets] != OP_MESSAGE)
            ):
                return None
            out.append((cid, offsets))
        return out

    def _scan_chunk(self, data: bytes, place: str, partial: bool = False) -> list[tuple[int, np.ndarray]]:
        """Walk a chunk's records one by one (no usable message index).

        ``partial``: the chunk was cut short; its last, incomplete record ends the walk.
        """
        found: dict[int, list[int]] = {}
        pos, end = 0, len(data)
        unpack = struct.unpack_from
        while pos < end:
            if pos + 9 > end:
                if partial:
                    break
                raise Damaged(f"{place}, byte {pos} of its records", "record header cut off")
            op, length = unpack("<BQ", data, pos)
            if pos + 9 + length > end:
                if partial:
                    break
                raise Damaged(f"{place}, byte {pos} of its records", "record runs past the end of the chunk")
            if op == OP_MESSAGE:
                (cid,) = unpack("<H", data, pos + 9)
                lst = found.get(cid)
                if lst is None:
                    if cid not in self.connections:
                        raise Damaged(
                            f"{place}, byte {pos} of its records", f"message on undeclared channel {cid}"
                        )
                    lst = found[cid] = []
                lst.append(pos)
            elif op == OP_SCHEMA:
                self.schema(_Buf(memoryview(data)[pos + 9 : pos + 9 + length], place))
            elif op == OP_CHANNEL:
                self.channel(_Buf(memoryview(data)[pos + 9 : pos + 9 + length], place))
            pos += 9 + length
        return [(cid, np.asarray(offs, dtype=np.int64)) for cid, offs in found.items()]

    def _batch(self, cid: int, buf: np.ndarray, offsets: np.ndarray, place: str) -> RawBatch:
        # message record: opcode u8, length u64, channel u16, sequence u32, log_time u64, publish u64, data
        same = _same_size(buf, offsets)
        if same is not None:
            return RawBatch(cid, same[0], buf, offsets + 31, same[1], rows=same[2])
        head = gather(buf, offsets + 1, 22).view(_MESSAGE_HEAD).reshape(-1)
        lengths = head["length"].astype(np.int64)
        log_time = head["log_time"].astype(np.int64)
        if np.any(lengths < 22) or np.any(offsets + 9 + lengths > buf.size):
            raise Damaged(place, f"a message record of channel {cid} is too short or runs past the chunk")
        return RawBatch(cid, log_time, buf, offsets + 31, lengths - 22)


def _same_size(buf: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(log times, payload sizes, payload rows) of message records that all have the first one's
    length, gathered whole in one go; None when they do not (the caller checks each record)."""
    n = offsets.shape[0]
    if n == 0 or int(offsets[0]) < 0 or int(offsets[0]) + 9 > buf.shape[0]:
        return None
    (length,) = struct.unpack_from("<Q", buf, int(offsets[0]) + 1)
    width = 9 + length
    # records of one chunk do not overlap: n of them fill at most the chunk (this bounds the gather)
    if length < 22 or n * width > buf.shape[0] or int(offsets.max()) + width > buf.shape[0]:
        return None
    records = gather(buf, offsets, width)
    if not constant_rows(records[:, 1:9]):
        return None
    log_time = records[:, 1:23].view(_MESSAGE_HEAD)[:, 0]["log_time"].astype(np.int64)
    return log_time, np.full(n, length - 22, dtype=np.int64), records[:, 31:]


def read_mcap(path: str | Path, salvage: bool = False, time_range: tuple[int, int] | None = None) -> RawLog:
    """Open an MCAP file. ``time_range`` (ns, [start, end)) skips chunks entirely outside it."""
    p = Path(path)
    try:
        with open(p, "rb") as f:
            magic = f.read(len(MAGIC))
    except OSError as exc:
        raise LogReadError(p, "", exc.strerror or str(exc)) from None
    if len(magic) == 0:
        raise LogReadError(p, "byte 0", "the file is empty")
    if magic != MAGIC:
        raise LogReadError(p, "byte 0", "not an MCAP file (wrong magic bytes)")
    mf = _McapFile(p, salvage, time_range)
    mf.read_summary()
    batches = mf.batches()
    # schemas and channels may be declared anywhere before their messages; the typestore is
    # completed lazily, when the first batch needs it, via this small wrapper.
    raw = RawLog(str(p), "mcap", mf.connections, mf.types.store, iter(()), mf.warnings, {}, mf.counts)
    # what the batches will bring, to size the streams' arrays: every message (the statistics), or
    # those of the chunks a time range keeps (their message indexes)
    counts = dict(mf.counts) if time_range is None else mf.counts_in_range()
    raw.expected_counts = holdable(counts, mf.size)

    def run() -> Iterator[RawBatch]:
        known: set[str] = set()
        for batch in batches:
            msgtypes = {c.msgtype for c in mf.connections.values() if c.msgtype}
            if msgtypes - known:
                mf.types.ros1 = any(c.encoding == "ros1" for c in mf.connections.values())
                raw.typestore = mf.types.finish(msgtypes)
                known = msgtypes
            yield batch
        raw.metadata.update(mf.metadata)
        raw.warnings[:] = list(dict.fromkeys(mf.warnings + mf.types.warnings))

    raw.batches = run()
    return raw
