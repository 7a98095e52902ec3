"""Writers: a ``Log`` to MCAP (ROS2 profile), ROS1 bag, ROS2 bag or Parquet.

The container formats are written by their own well-kept libraries (``mcap``'s writer,
rosbags' bag writers) so that rosbags, Foxglove and rerun open the result; the messages
come from ``encode``. Every writer writes to a temporary path beside the target and moves
it into place only when complete, so a failed write never leaves half a file or clobbers
an existing one.
"""

from __future__ import annotations

import heapq
import json
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_typestore

from ..atomic import atomic_path
from ..log import Log, Stream
from .encode import Topic, encode_log, encode_stream, meta_topic

FORMATS = ("mcap", "ros1", "ros2", "parquet")


def _in_time_order(topics: list[Topic]):
    """(log time, topic index, payload) over all topics, merged by log time (ties by topic).

    Each topic keeps its own order: the merge key is the running maximum of its log times,
    which is what heapq.merge needs (sorted inputs) even when a headerless stream's times
    go backwards."""

    def one(i: int, t: Topic):
        log = t.log_ns
        key = np.maximum.accumulate(log) if len(log) else log
        return ((int(k), i, int(ts), p) for k, ts, p in zip(key, log, t.payloads, strict=True))

    merged = heapq.merge(*(one(i, t) for i, t in enumerate(topics)), key=lambda x: (x[0], x[1]))
    return ((ts, i, p) for _, i, ts, p in merged)


class McapWriter:
    """Write a log to MCAP piece by piece (a long log, window by window), atomically.

    ``write`` takes the streams of one time window; windows must come in time order, and
    each stream's topic is declared when first seen. The log's events, segments and
    metadata are given up front and written, with the streams' descriptions, on close.
    """

    def __init__(self, path: str | Path, events=(), segments=(), metadata=None) -> None:
        from mcap.writer import Writer

        self.typestore = get_typestore(Stores.ROS2_HUMBLE)
        self._header = Log({}, tuple(events), tuple(segments), dict(metadata or {}))
        self._atomic = atomic_path(Path(path))
        self._tmp = self._atomic.__enter__()
        self._file = open(self._tmp, "wb")  # noqa: SIM115 - closed in close()
        self._w = Writer(self._file)
        self._w.start(profile="ros2", library="hrc-replay")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._streams: dict[str, Stream] = {}  # the first piece of each, for its description
        self._start: int | None = None

    def _channel(self, topic: str, msgtype: str) -> int:
        if topic not in self._channels:
            if msgtype not in self._schemas:
                text, _ = self.typestore.generate_msgdef(msgtype, ros_version=2)
                self._schemas[msgtype] = self._w.register_schema(msgtype, "ros2msg", text.encode())
            self._channels[topic] = self._w.register_channel(topic, "cdr", self._schemas[msgtype])
        return self._channels[topic]

    def write(self, streams: Iterable[Stream]) -> None:
        streams = list(streams)
        for s in streams:
            self._streams.setdefault(s.name, s)
            if len(s):
                t0 = int(s.t_ns[0])
                self._start = t0 if self._start is None else min(self._start, t0)
        topics = [encode_stream(s, self.typestore, "cdr") for s in streams]
        channels = [self._channel(t.topic, t.msgtype) for t in topics]
        add = self._w.add_message
        for ts, i, payload in _in_time_order(topics):
            add(channels[i], log_time=ts, data=payload, publish_time=ts)

    def write_json(
        self, topic: str, schema_name: str, schema: dict, messages: Iterable[tuple[int, dict]]
    ) -> None:
        """Messages of a JSON channel (``json`` encoding, ``jsonschema`` schema) at their log times (ns)."""
        if topic not in self._channels:
            text = json.dumps(schema, sort_keys=True).encode()
            sid = self._w.register_schema(schema_name, "jsonschema", text)
            self._channels[topic] = self._w.register_channel(topic, "json", sid)
        for t, msg in messages:
            data = json.dumps(msg, sort_keys=True).encode()
            self._w.add_message(self._channels[topic], log_time=t, data=data, publish_time=t)

    def close(self) -> None:
        whole = self._header.replace(streams={k: s.between(0, 0) for k, s in self._streams.items()})
        meta = meta_topic(whole, self.typestore, "cdr", start_ns=self._start)
        ch = self._channel(meta.topic, meta.msgtype)
        self._w.add_message(
            ch, log_time=int(meta.t_ns[0]), data=meta.payloads[0], publish_time=int(meta.t_ns[0])
        )
        self._w.finish()
        self._file.close()
        self._atomic.__exit__(None, None, None)

    def __enter__(self) -> McapWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:  # drop the temporary file; the target stays as it was
            self._file.close()
            self._atomic.__exit__(exc_type, exc, tb)


def write_mcap(log: Log, path: str | Path) -> None:
    """MCAP, ROS2 profile: ``ros2msg`` schemas, CDR messages, zstd chunks, full summary."""
    with McapWriter(path, log.events, log.segments, log.metadata) as w:
        w.write(log.streams.values())


def write_ros1(log: Log, path: str | Path) -> None:
    """ROS1 bag v2.0 with lz4 chunks."""
    from rosbags.rosbag1 import Writer

    typestore = get_typestore(Stores.ROS1_NOETIC)
    topics = list(encode_log(log, typestore, "ros1"))
    target = Path(path)
    with atomic_path(target) as tmp:
        w = Writer(tmp)
        w.set_compression(Writer.CompressionFormat.LZ4)
        with w:
            conns = [w.add_connection(t.topic, t.msgtype, typestore=typestore) for t in topics]
            for ts, i, payload in _in_time_order(topics):
                w.write(conns[i], ts, payload)


def write_ros2(log: Log, path: str | Path, storage: str = "mcap") -> None:
    """ROS2 bag directory (metadata.yaml version 9) with ``mcap`` or ``sqlite3`` storage."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    typestore = get_typestore(Stores.ROS2_HUMBLE)
    topics = list(encode_log(log, typestore, "cdr"))
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    target = Path(path)
    with atomic_path(target, directory=True) as tmp:
        with Writer(tmp, version=9, storage_plugin=plugin) as w:
            conns = [w.add_connection(t.topic, t.msgtype, typestore=typestore) for t in topics]
            for ts, i, payload in _in_time_order(topics):
                w.write(conns[i], ts, payload)


def write_parquet(log: Log, path: str | Path) -> None:
    """Parquet, lossless (see ``tabular``)."""
    from .tabular import write_parquet as write

    write(log, path)


WRITERS: dict[str, Callable[[Log, str | Path], None]] = {
    "mcap": write_mcap,
    "ros1": write_ros1,
    "ros2": write_ros2,
    "parquet": write_parquet,
}


def write_log(log: Log, path: str | Path, fmt: str | None = None) -> None:
    """Write ``log`` in ``fmt`` (default: from the suffix: .mcap, .bag, .parquet, else a ROS2 bag dir)."""
    fmt = fmt or format_from_suffix(path)
    if fmt not in WRITERS:
        raise ValueError(f"unknown output format {fmt!r}; choose one of {', '.join(FORMATS)}")
    WRITERS[fmt](log, path)


def format_from_suffix(path: str | Path) -> str:
    suffix = Path(path).suffix.lower()
    return {".mcap": "mcap", ".bag": "ros1", ".parquet": "parquet", ".pq": "parquet"}.get(suffix, "ros2")
