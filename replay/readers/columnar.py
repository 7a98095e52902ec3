"""Bulk decoding of CDR (ROS2) and ROS1 payloads into numpy columns.

A message type is walked once per batch, not once per message: the position of each
field is an array over the batch's messages, strings and sequences advance it by the
lengths read from the payloads, and each numeric field is then gathered for all messages
at once. When every message has the same layout (same string lengths, same sequence
counts, the usual case for sensor streams) each field sits at one offset and a whole
batch is read with a single gather.

Payloads of one size (the usual case again) take a shorter path: the batch's payloads are
gathered once into an (N, size) block, the type is walked once with plain integers, every
string length and sequence count is checked to be the same in every row of the block, and
the fields are then strided views of the block through a numpy structured dtype: nothing is
copied per field. A batch that fails a check is decoded by the general walk above.

A sequence whose length differs between messages of one batch cannot be a column; the
decoder raises ``Ragged`` and the caller takes the generic path (rosbags' deserialiser,
message by message). The property tests show both paths give the same values.

Field paths are dotted (``wrench.force.x``); array elements are indexed (``position[2]``),
but an array of numbers stays one (N, k) column under its own path (``position``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from rosbags.typesys.store import Typestore

# rosbags' node kinds in Typestore.fielddefs
_BASE, _NAME, _ARRAY, _SEQUENCE = 1, 2, 3, 4

_PRIMITIVES: dict[str, np.dtype] = {
    "bool": np.dtype("u1"),
    "byte": np.dtype("u1"),
    "char": np.dtype("u1"),
    "uint8": np.dtype("u1"),
    "int8": np.dtype("i1"),
    "uint16": np.dtype("<u2"),
    "int16": np.dtype("<i2"),
    "uint32": np.dtype("<u4"),
    "int32": np.dtype("<i4"),
    "float32": np.dtype("<f4"),
    "uint64": np.dtype("<u8"),
    "int64": np.dtype("<i8"),
    "float64": np.dtype("<f8"),
}

#: CDR encapsulation headers we decode: plain CDR, little endian (ROS2's default)
_CDR_LE = (0x00, 0x01)


class Ragged(Exception):
    """The batch has no common layout (or uses a feature the bulk path does not cover)."""


class PayloadError(Exception):
    """A payload is shorter than its type requires: the message is damaged."""

    def __init__(self, index: int, problem: str) -> None:
        self.index = index
        super().__init__(f"message {index}: {problem}")


@dataclass
class StringColumn:
    """Strings of a batch, decoded only when asked for (most are never needed)."""

    buf: np.ndarray
    starts: np.ndarray  # absolute offsets of the first character
    lengths: np.ndarray  # number of characters, terminator excluded
    #: the same strings as an (N, width) strided view, where they all have one length and sit at
    #: one offset of equal-sized rows (the fixed-layout path): compared without a gather
    rows: np.ndarray | None = field(default=None, compare=False, repr=False)

    def __len__(self) -> int:
        return int(self.starts.shape[0])

    def item(self, i: int) -> str:
        s = int(self.starts[i])
        return self.buf[s : s + int(self.lengths[i])].tobytes().decode("utf-8", errors="replace")

    def tolist(self) -> list[str]:
        # one memoryview and plain ints: a tenth of the cost of item() per string
        mv = memoryview(np.ascontiguousarray(self.buf))
        ends = (self.starts + self.lengths).tolist()
        return [str(mv[s:e], "utf-8", "replace") for s, e in zip(self.starts.tolist(), ends, strict=True)]

    def is_constant(self) -> bool:
        """True when every string equals the first (checked in bulk)."""
        n = len(self)
        if n <= 1:
            return True
        if np.any(self.lengths != self.lengths[0]):
            return False
        width = int(self.lengths[0])
        if width == 0:
            return True
        if self.rows is not None:
            return constant_rows(self.rows)
        chars = gather(self.buf, self.starts, width)
        return bool(np.all(chars == chars[0]))


Columns = dict[str, "np.ndarray | StringColumn"]


def constant_rows(rows: np.ndarray) -> bool:
    """Whether every row of an (N, w) uint8 array whose rows are contiguous equals the first.

    Compared as 8-, 4-, 2- and 1-byte integers, one strided column at a time: several times
    faster than comparing the (N, w) bytes, and no (N, w) result is made."""
    w = rows.shape[1]
    at = 0
    while at < w:
        k = 8 if w - at >= 8 else 4 if w - at >= 4 else 2 if w - at >= 2 else 1
        col = rows[:, at : at + k].view(f"<u{k}")[:, 0]
        if np.any(col != col[0]):
            return False
        at += k
    return True


def gather(buf: np.ndarray, offsets: np.ndarray, width: int) -> np.ndarray:
    """Bytes ``buf[o : o + width]`` for every offset, as an (N, width) uint8 array.

    The buffer is viewed as overlapping ``width``-byte items, one starting at every byte, and
    indexed: each row is then copied as one item, several times faster than an (N, width)
    index array or the rows of a sliding-window view, and no index memory is needed.
    """
    n = offsets.shape[0]
    if n == 0 or width == 0:
        return np.empty((n, width), dtype=np.uint8)
    if width > buf.shape[0]:
        raise PayloadError(0, f"needs {width} bytes, the buffer holds {buf.shape[0]}")
    buf = np.ascontiguousarray(buf, dtype=np.uint8)
    items = np.ndarray((buf.shape[0] - width + 1,), dtype=f"V{width}", buffer=buf, strides=(1,))
    return items[offsets].view(np.uint8).reshape(n, width)


@dataclass
class _Leaf:
    pos: np.ndarray  # (N,) offset from the origin
    dtype: np.dtype
    count: int  # 0: a scalar field; k: an array of k values


@dataclass
class _StrLeaf:
    pos: np.ndarray
    length: np.ndarray


class _Walker:
    """One pass over a type's fields, tracking each message's read position."""

    def __init__(
        self, typestore: Typestore, fmt: str, buf: np.ndarray, origin: np.ndarray, limit: np.ndarray
    ):
        self.defs = typestore.fielddefs
        self.cdr = fmt == "cdr"
        self.buf = buf
        self.origin = origin
        self.limit = limit  # bytes available after the origin, per message
        self.leaves: dict[str, _Leaf | _StrLeaf] = {}

    def align(self, pos: np.ndarray, size: int) -> np.ndarray:
        if not self.cdr or size == 1:
            return pos
        return (pos + (size - 1)) & ~(size - 1)

    def check(self, end: np.ndarray, what: str) -> None:
        bad = np.flatnonzero(end > self.limit)
        if bad.size:
            raise PayloadError(int(bad[0]), f"payload too short for {what}")

    def read_u32(self, pos: np.ndarray, what: str) -> np.ndarray:
        pos = self.align(pos, 4)
        self.check(pos + 4, what)
        return gather(self.buf, self.origin + pos, 4).view("<u4").reshape(-1).astype(np.int64)

    def walk(self, typename: str, pos: np.ndarray, prefix: str) -> np.ndarray:
        try:
            fields = self.defs[typename][1]
        except KeyError:
            raise Ragged(f"no definition of {typename}") from None
        for name, (kind, desc) in fields:
            path = prefix + name
            if kind == _NAME:
                pos = self.walk(desc, pos, path + ".")
            elif kind == _BASE:
                pos = self.base(desc[0], pos, path)
            elif kind == _ARRAY:
                pos = self.array(desc[0], int(desc[1]), pos, path)
            elif kind == _SEQUENCE:
                counts = self.read_u32(pos, f"the length of {path}")
                pos = self.align(pos, 4) + 4
                if np.any(counts != counts[0]):
                    raise Ragged(f"{path} has different lengths in one batch")
                pos = self.array(desc[0], int(counts[0]) if counts.size else 0, pos, path)
            else:  # pragma: no cover - rosbags knows no other kinds
                raise Ragged(f"unknown field kind {kind}")
        return pos

    def base(self, typ: str, pos: np.ndarray, path: str) -> np.ndarray:
        if typ == "string":
            n = self.read_u32(pos, f"the length of {path}")
            pos = self.align(pos, 4) + 4
            self.check(pos + n, path)
            # CDR counts the terminating NUL, ROS1 does not
            chars = np.maximum(n - 1, 0) if self.cdr else n
            self.leaves[path] = _StrLeaf(pos, chars)
            return pos + n
        dtype = _PRIMITIVES.get(typ)
        if dtype is None:
            raise Ragged(f"{path}: type {typ} is not decoded in bulk")
        pos = self.align(pos, dtype.itemsize)
        self.check(pos + dtype.itemsize, path)
        self.leaves[path] = _Leaf(pos, dtype, 0)
        return pos + dtype.itemsize

    def array(self, sub: tuple, count: int, pos: np.ndarray, path: str) -> np.ndarray:
        kind, desc = sub
        if kind == _BASE and desc[0] in _PRIMITIVES:
            dtype = _PRIMITIVES[desc[0]]
            if count:
                # an empty sequence writes no padding; a non-empty one aligns its first element
                pos = self.align(pos, dtype.itemsize)
            self.check(pos + dtype.itemsize * count, path)
            self.leaves[path] = _Leaf(pos, dtype, max(count, 0) or -1)
            return pos + dtype.itemsize * count
        for i in range(count):
            if kind == _BASE:
                pos = self.base(desc[0], pos, f"{path}[{i}]")
            elif kind == _NAME:
                pos = self.walk(desc, pos, f"{path}[{i}].")
            else:
                raise Ragged(f"{path}: nested arrays are not decoded in bulk")
        return pos


def decode_columns(
    typestore: Typestore,
    msgtype: str,
    fmt: str,
    buf: np.ndarray,
    starts: np.ndarray,
    sizes: np.ndarray,
    want: Callable[[str], bool] | None = None,
    rows: np.ndarray | None = None,
    plans: dict | None = None,
) -> Columns:
    """Decode a batch of ``msgtype`` payloads (``fmt`` is ``cdr`` or ``ros1``) into columns.

    Returns a mapping from field path to an (N,) array, an (N, k) array for arrays of
    numbers, or a ``StringColumn``. ``want`` limits which paths are gathered. Raises
    ``Ragged`` when the batch has no common layout and ``PayloadError`` for a damaged one.
    Columns may be read-only views of the payloads. ``rows`` (the payloads, already gathered
    as an (N, size) array, ``RawBatch.rows``) and ``plans`` (a dict the caller keeps for one
    read, where fixed layouts are remembered) only save work.
    """
    starts = np.asarray(starts, dtype=np.int64)
    sizes = np.asarray(sizes, dtype=np.int64)
    n = starts.shape[0]
    if n and fmt in ("cdr", "ros1"):
        size = int(sizes[0])
        if size >= 4 and np.all(sizes == size):
            cols = _decode_fixed(typestore, msgtype, fmt, buf, starts, size, want, rows, plans)
            if cols is not None:
                return cols
    if fmt == "cdr":
        if n and np.any(sizes < 4):
            raise PayloadError(int(np.flatnonzero(sizes < 4)[0]), "payload shorter than the CDR header")
        head = gather(buf, starts, 2)
        if n and (np.any(head[:, 0] != _CDR_LE[0]) or np.any(head[:, 1] != _CDR_LE[1])):
            raise Ragged("not little-endian plain CDR")
        origin, limit = starts + 4, sizes - 4
    elif fmt == "ros1":
        origin, limit = starts, sizes
    else:
        raise Ragged(f"serialisation {fmt!r} is not decoded in bulk")
    walker = _Walker(typestore, fmt, buf, origin, limit)
    walker.walk(msgtype, np.zeros(n, dtype=np.int64), "")
    leaves = {p: leaf for p, leaf in walker.leaves.items() if want is None or want(p)}
    return _gather_leaves(buf, origin, leaves, n)


def _gather_leaves(buf: np.ndarray, origin: np.ndarray, leaves: dict, n: int) -> Columns:
    out: Columns = {}
    uniform = {}
    for path, leaf in leaves.items():
        if isinstance(leaf, _StrLeaf):
            out[path] = StringColumn(buf, origin + leaf.pos, leaf.length)
        elif n and np.all(leaf.pos == leaf.pos[0]):
            uniform[path] = leaf
        else:
            out[path] = _gather_leaf(buf, origin + leaf.pos, leaf, n)
    if uniform:
        # every message has these fields at the same offsets: one gather for the whole span
        lo = min(int(lf.pos[0]) for lf in uniform.values())
        hi = max(int(lf.pos[0]) + _width(lf) for lf in uniform.values())
        block = gather(buf, origin + lo, hi - lo)
        for path, lf in uniform.items():
            a = int(lf.pos[0]) - lo
            out[path] = _view(block[:, a : a + _width(lf)], lf, n)
    return out


def _width(leaf: _Leaf) -> int:
    """Bytes the field takes: one value, k values, or none for an empty sequence."""
    return leaf.dtype.itemsize * (1 if leaf.count == 0 else max(leaf.count, 0))


def _gather_leaf(buf: np.ndarray, offsets: np.ndarray, leaf: _Leaf, n: int) -> np.ndarray:
    return _view(gather(buf, offsets, _width(leaf)), leaf, n)


def _view(raw: np.ndarray, leaf: _Leaf, n: int) -> np.ndarray:
    if leaf.count < 0:  # an empty sequence in every message
        return np.empty((n, 0), dtype=leaf.dtype)
    values = np.ascontiguousarray(raw).view(leaf.dtype)
    return values.reshape(n) if leaf.count == 0 else values.reshape(n, leaf.count)


class _Unfixed(Exception):
    """The batch does not have one layout the fixed path can read; the general walk decides."""


class _FixedWalker:
    """The general walk for a batch of equal-sized payloads, with one position for all of them.

    ``block`` is the (N, size) payloads. Each string length and sequence count is read from
    the first row and checked against every row; any difference (or a field past the end)
    raises ``_Unfixed``. Positions are relative to ``origin`` (after the CDR header).
    """

    def __init__(self, defs: dict, cdr: bool, block: np.ndarray, origin: int) -> None:
        self.defs = defs
        self.cdr = cdr
        self.block = block
        self.origin = origin
        self.limit = block.shape[1] - origin
        self.leaves: dict[str, tuple] = {}  # path -> ("num", pos, dtype, count) | ("str", pos, length)
        self.checks: list[tuple[int, bytes]] = []  # every length read: (offset in the row, its bytes)

    def align(self, pos: int, size: int) -> int:
        if not self.cdr or size == 1:
            return pos
        return (pos + (size - 1)) & ~(size - 1)

    def need(self, end: int) -> None:
        if end > self.limit:
            raise _Unfixed

    def read_u32(self, pos: int) -> int:
        """The u32 at ``pos`` (already aligned), the same in every row."""
        self.need(pos + 4)
        a = self.origin + pos
        col = self.block[:, a : a + 4]
        if not constant_rows(col):
            raise _Unfixed
        value = col[0].tobytes()
        self.checks.append((a, value))
        return int.from_bytes(value, "little")

    def walk(self, typename: str, pos: int, prefix: str) -> int:
        fields = self.defs.get(typename)
        if fields is None:
            raise _Unfixed
        for name, (kind, desc) in fields[1]:
            path = prefix + name
            if kind == _NAME:
                pos = self.walk(desc, pos, path + ".")
            elif kind == _BASE:
                pos = self.base(desc[0], pos, path)
            elif kind == _ARRAY:
                pos = self.array(desc[0], int(desc[1]), pos, path)
            elif kind == _SEQUENCE:
                pos = self.align(pos, 4)
                count = self.read_u32(pos)
                pos = self.array(desc[0], count, pos + 4, path)
            else:  # pragma: no cover - rosbags knows no other kinds
                raise _Unfixed
        return pos

    def base(self, typ: str, pos: int, path: str) -> int:
        if typ == "string":
            pos = self.align(pos, 4)
            n = self.read_u32(pos)
            pos += 4
            self.need(pos + n)
            # CDR counts the terminating NUL, ROS1 does not
            self.leaves[path] = ("str", pos, max(n - 1, 0) if self.cdr else n)
            return pos + n
        dtype = _PRIMITIVES.get(typ)
        if dtype is None:
            raise _Unfixed
        pos = self.align(pos, dtype.itemsize)
        self.need(pos + dtype.itemsize)
        self.leaves[path] = ("num", pos, dtype, 0)
        return pos + dtype.itemsize

    def array(self, sub: tuple, count: int, pos: int, path: str) -> int:
        kind, desc = sub
        if kind == _BASE and desc[0] in _PRIMITIVES:
            dtype = _PRIMITIVES[desc[0]]
            if count:
                # an empty sequence writes no padding; a non-empty one aligns its first element
                pos = self.align(pos, dtype.itemsize)
            self.need(pos + dtype.itemsize * count)
            self.leaves[path] = ("num", pos, dtype, count or -1)
            return pos + dtype.itemsize * count
        for i in range(count):
            if kind == _BASE:
                pos = self.base(desc[0], pos, f"{path}[{i}]")
            elif kind == _NAME:
                pos = self.walk(desc, pos, f"{path}[{i}].")
            else:
                raise _Unfixed
        return pos


@dataclass(frozen=True)
class _Plan:
    """A fixed layout, found by walking a type once for one payload size: the string lengths and
    sequence counts a batch must have (``checks``: offset in the payload, its four bytes), and the
    columns (``items``, in output order: path, ``str`` / ``empty`` / ``num``, offset, width or
    dtype) with ``record``, the structured dtype of the numeric ones."""

    checks: tuple[tuple[int, bytes], ...]
    items: tuple[tuple[str, str, int, object], ...]
    record: np.dtype | None


def _plan(
    typestore: Typestore, msgtype: str, cdr: bool, block: np.ndarray, origin: int, want
) -> _Plan | None:
    walker = _FixedWalker(typestore.fielddefs, cdr, block, origin)
    try:
        walker.walk(msgtype, 0, "")
    except _Unfixed:
        return None
    kept = {p: leaf for p, leaf in walker.leaves.items() if want is None or want(p)}
    # the general walk's order: strings first, then the numeric fields, each in field order
    items = [(p, "str", origin + leaf[1], leaf[2]) for p, leaf in kept.items() if leaf[0] == "str"]
    names, formats, offsets = [], [], []
    for path, leaf in kept.items():
        if leaf[0] == "str":
            continue
        _, pos, dtype, count = leaf
        if count < 0:  # an empty sequence in every message
            items.append((path, "empty", 0, dtype))
            continue
        items.append((path, "num", origin + pos, None))
        names.append(path)
        formats.append(dtype if count == 0 else (dtype, (count,)))
        offsets.append(origin + pos)
    size = block.shape[1]
    record = (
        np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": size})
        if names
        else None
    )
    return _Plan(tuple(walker.checks), tuple(items), record)


def _fits(plan: _Plan, block: np.ndarray) -> bool:
    """Whether every row of ``block`` has the plan's string lengths and sequence counts: then a
    walk would find the plan's layout again (each count read sits where the ones before put it)."""
    for a, value in plan.checks:
        col = block[:, a : a + 4]
        if col[0].tobytes() != value or not constant_rows(col):
            return False
    return True


def _decode_fixed(
    typestore: Typestore,
    msgtype: str,
    fmt: str,
    buf: np.ndarray,
    starts: np.ndarray,
    size: int,
    want: Callable[[str], bool] | None,
    rows: np.ndarray | None = None,
    plans: dict | None = None,
) -> Columns | None:
    """Columns of a batch of ``size``-byte payloads that share one layout, or None when they do not
    (or a check fails: the general walk then gives the result or the error).

    ``rows``: the payloads already gathered as an (N, size) array (rows contiguous); ``plans``: a
    cache of layouts, kept by the caller across the batches of one read."""
    n = starts.shape[0]
    if rows is not None and rows.shape == (n, size) and rows.strides[1] == 1:
        block = rows
    else:
        if int(starts.min()) < 0 or int(starts.max()) + size > buf.shape[0]:
            return None
        block = gather(buf, starts, size)  # (N, size): the only copy of the payloads
    origin = 0
    if fmt == "cdr":
        if np.any(block[:, 0] != _CDR_LE[0]) or np.any(block[:, 1] != _CDR_LE[1]):
            return None
        origin = 4
    key = (id(typestore), msgtype, fmt, size, want)
    plan = plans.get(key) if plans is not None else None
    if plan is None or not _fits(plan, block):
        plan = _plan(typestore, msgtype, fmt == "cdr", block, origin, want)
        if plan is None:
            return None
        if plans is not None:
            plans[key] = plan
    # one record per row: each numeric field is a strided view of the block, in its own dtype
    rec = block.view(plan.record)[:, 0] if plan.record is not None else None
    out: Columns = {}
    for path, kind, a, extra in plan.items:
        if kind == "num":
            out[path] = rec[path]
        elif kind == "str":
            out[path] = StringColumn(
                buf, starts + a, np.full(n, extra, dtype=np.int64), block[:, a : a + extra]
            )
        else:
            out[path] = np.empty((n, 0), dtype=extra)
    return out
