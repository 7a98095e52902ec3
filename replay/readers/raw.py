"""What a container reader hands on: connections and batches of undecoded payloads.

Every binary format (MCAP, ROS1 bag, ROS2 bag) is read in two steps. The container
reader (``mcap``, ``rosbag1``, ``rosbag2``) finds the connections and the raw message
bytes; ``decode`` and ``mapping`` turn those into canonical streams. A batch keeps its
payloads where they already are (a decompressed chunk, say) and only lists where each
one starts, so that fixed-layout messages can be decoded in bulk with numpy.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from rosbags.typesys.store import Typestore


@dataclass(frozen=True)
class Connection:
    """One topic as stored: its id in the file, message type and serialisation.

    ``msgtype`` is in rosbags' form (``geometry_msgs/msg/WrenchStamped``) for ROS1 and ROS2
    types alike; ``encoding`` is ``cdr``, ``ros1``, ``json`` or ``""`` (schemaless bytes).
    """

    id: int
    topic: str
    msgtype: str
    encoding: str


@dataclass
class RawBatch:
    """Payloads of one connection: ``buf[starts[i] : starts[i] + sizes[i]]`` is message i."""

    conn: int
    log_time: np.ndarray  # (N,) int64 ns, the time the recorder received each message
    buf: np.ndarray  # (B,) uint8
    starts: np.ndarray  # (N,) int64
    sizes: np.ndarray  # (N,) int64
    #: the payloads already gathered, an (N, size) uint8 array (rows contiguous), where every
    #: message has one size and the container reader had to gather them anyway; else None
    rows: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.log_time.shape[0])

    def payload(self, i: int) -> bytes:
        s = int(self.starts[i])
        return self.buf[s : s + int(self.sizes[i])].tobytes()

    @staticmethod
    def from_payloads(conn: int, log_time: np.ndarray, payloads: list[bytes]) -> RawBatch:
        """A batch from separate byte strings (sqlite rows, say): joined once into one buffer."""
        sizes = np.fromiter((len(p) for p in payloads), dtype=np.int64, count=len(payloads))
        starts = np.zeros_like(sizes)
        if len(sizes) > 1:
            np.cumsum(sizes[:-1], out=starts[1:])
        buf = np.frombuffer(b"".join(payloads), dtype=np.uint8)
        return RawBatch(conn, np.asarray(log_time, dtype=np.int64), buf, starts, sizes)


@dataclass
class RawLog:
    """An opened container: its connections, their type definitions and a batch iterator.

    ``batches`` yields batches in the order the file stores them; a connection may appear
    in many batches. Reading stops at damage: when ``salvage`` was asked for, the reader
    appends a warning saying what was dropped and ends the iterator; otherwise it raises
    ``LogReadError``.
    """

    path: str
    format: str
    connections: dict[int, Connection]
    typestore: Typestore
    batches: Iterator[RawBatch]
    warnings: list[str] = field(default_factory=list)
    #: key-value records the container itself stores (MCAP metadata, bag custom data)
    metadata: dict[str, Any] = field(default_factory=dict)
    #: messages per connection as the container's index states, where it has one
    indexed_counts: dict[int, int] = field(default_factory=dict)
    #: messages per connection that ``batches`` will yield, where the container knows it beforehand
    #: (a whole MCAP file's statistics): the assembler sizes each stream's arrays by it. A count
    #: that turns out too small or too large costs memory or a copy, never a wrong result. Set it
    #: through ``holdable`` so that a damaged count allocates nothing the file cannot hold.
    expected_counts: dict[int, int] = field(default_factory=dict)


def holdable(counts: dict[int, int], data_bytes: int) -> dict[int, int]:
    """``counts`` (messages per connection, as a container states them) where the file's
    ``data_bytes`` could hold them, else none.

    Every message takes at least a byte of the file, even compressed (an MCAP message record
    is 31 bytes before compression; real recordings compress by 2 to 10). A larger sum is a
    damaged count: sizing the arrays by it would allocate what the file does not hold (a count
    of 10^11 asks for a TiB). Without counts the streams are gathered in pieces, which is as
    right and takes a copy more."""
    return dict(counts) if sum(counts.values()) <= data_bytes else {}
