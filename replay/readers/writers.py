"""Writers: a ``Log`` to MCAP (ROS2 profile), ROS1 bag, ROS2 bag or Parquet.

The container formats are written by their own well-kept libraries (``mcap``'s writer,
rosbags' bag writers) so that rosbags, Foxglove and rerun open the result; the messages
come from ``encode``. Every writer writes to a temporary path beside the target and moves
it into place only when complete, so a failed write never leaves half a file or clobbers
an existing one.
"""

from __future__ import annotations

import heapq
import os
import shutil
import tempfile
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path

from rosbags.typesys import Stores, get_typestore

from ..log import Log
from .encode import Topic, encode_log

FORMATS = ("mcap", "ros1", "ros2", "parquet")


@contextmanager
def _atomic(target: Path, directory: bool = False):
    """Yield a temporary path next to ``target``; move it over ``target`` on success."""
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp_dir = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    tmp = tmp_dir / target.name
    try:
        yield tmp
        if directory and target.exists():
            shutil.rmtree(target) if target.is_dir() else target.unlink()
        os.replace(tmp, target)
    finally:
        shutil.rmtree(tmp_dir, ignore_errors=True)


def _in_time_order(topics: list[Topic]):
    """(log time, topic index, payload) over all topics, merged by time (stable by topic)."""
    def one(i: int, t: Topic):
        return ((int(ts), i, p) for ts, p in zip(t.t_ns, t.payloads, strict=True))

    return heapq.merge(*(one(i, t) for i, t in enumerate(topics)), key=lambda x: (x[0], x[1]))


def write_mcap(log: Log, path: str | Path) -> None:
    """MCAP, ROS2 profile: ``ros2msg`` schemas, CDR messages, zstd chunks, full summary."""
    from mcap.writer import Writer

    typestore = get_typestore(Stores.ROS2_HUMBLE)
    topics = list(encode_log(log, typestore, "cdr"))
    target = Path(path)
    with _atomic(target) as tmp, open(tmp, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="hrc-replay")
        schema_ids: dict[str, int] = {}
        channels = []
        for t in topics:
            if t.msgtype not in schema_ids:
                text, _ = typestore.generate_msgdef(t.msgtype, ros_version=2)
                schema_ids[t.msgtype] = w.register_schema(t.msgtype, "ros2msg", text.encode())
            channels.append(w.register_channel(t.topic, "cdr", schema_ids[t.msgtype]))
        for ts, i, payload in _in_time_order(topics):
            w.add_message(channels[i], log_time=ts, data=payload, publish_time=ts)
        w.finish()


def write_ros1(log: Log, path: str | Path) -> None:
    """ROS1 bag v2.0 with lz4 chunks."""
    from rosbags.rosbag1 import Writer

    typestore = get_typestore(Stores.ROS1_NOETIC)
    topics = list(encode_log(log, typestore, "ros1"))
    target = Path(path)
    with _atomic(target) as tmp:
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
    with _atomic(target, directory=True) as tmp:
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
