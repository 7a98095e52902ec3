"""Bulk decoding of CDR (ROS2) and ROS1 payloads into numpy columns.

A message type is walked once per batch, not once per message: the position of each
field is an array over the batch's messages, strings and sequences advance it by the
lengths read from the payloads, and each numeric field is then gathered for all messages
at once. When every message has the same layout (same string lengths, same sequence
counts, the usual case for sensor streams) each field sits at one offset and a whole
batch is read with a single gather.

A sequence whose length differs between messages of one batch cannot be a column; the
decoder raises ``Ragged`` and the caller takes the generic path (rosbags' deserialiser,
message by message). The property tests show both paths give the same values.

Field paths are dotted (``wrench.force.x``); array elements are indexed (``position[2]``),
but an array of numbers stays one (N, k) column under its own path (``position``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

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

    def __len__(self) -> int:
        return int(self.starts.shape[0])

    def item(self, i: int) -> str:
        s = int(self.starts[i])
        return self.buf[s : s + int(self.lengths[i])].tobytes().decode("utf-8", errors="replace")

    def tolist(self) -> list[str]:
        return [self.item(i) for i in range(len(self))]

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
        chars = gather(self.buf, self.starts, width)
        return bool(np.all(chars == chars[0]))


Columns = dict[str, "np.ndarray | StringColumn"]


def gather(buf: np.ndarray, offsets: np.ndarray, width: int) -> np.ndarray:
    """Bytes ``buf[o : o + width]`` for every offset, as an (N, width) uint8 array.

    Indexing rows of a sliding-window view copies each row as one block, several times
    faster than an (N, width) index array, and needs no index memory.
    """
    n = offsets.shape[0]
    if n == 0 or width == 0:
        return np.empty((n, width), dtype=np.uint8)
    if width > buf.shape[0]:
        raise PayloadError(0, f"needs {width} bytes, the buffer holds {buf.shape[0]}")
    return np.lib.stride_tricks.sliding_window_view(buf, width)[offsets]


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
) -> Columns:
    """Decode a batch of ``msgtype`` payloads (``fmt`` is ``cdr`` or ``ros1``) into columns.

    Returns a mapping from field path to an (N,) array, an (N, k) array for arrays of
    numbers, or a ``StringColumn``. ``want`` limits which paths are gathered. Raises
    ``Ragged`` when the batch has no common layout and ``PayloadError`` for a damaged one.
    """
    starts = np.asarray(starts, dtype=np.int64)
    sizes = np.asarray(sizes, dtype=np.int64)
    n = starts.shape[0]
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
