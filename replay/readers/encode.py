"""Canonical streams -> standard ROS messages, serialised (CDR for ROS2/MCAP, ROS1 for bags).

Each stream becomes one topic, ``/<stream name>``, of a standard type chosen by its
columns: a wrench, pose or twist stream is a ``...Stamped`` message, a joint stream a
``sensor_msgs/JointState``, anything else a ``std_msgs/Float64MultiArray`` whose dimension
labels are the column names. The header stamp is the sample time, the recorder's log time
too. What ROS types cannot hold (units, the exact stream names, events, label segments,
metadata) goes, as JSON, into one ``std_msgs/String`` on ``/hrc_replay/log``, so that
reading our own files back gives the same ``Log``.

The stamped types are serialised for all samples at once with numpy (header, then the
contiguous float64 fields); the tests check the bytes equal rosbags' own serialiser.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from rosbags.typesys.store import Typestore

from ..log import POSE_COLUMNS, TWIST_COLUMNS, WRENCH_COLUMNS, Log, Stream
from .assemble import META_TOPIC

STAMPED_TYPES = {
    WRENCH_COLUMNS: "geometry_msgs/msg/WrenchStamped",
    POSE_COLUMNS: "geometry_msgs/msg/PoseStamped",
    TWIST_COLUMNS: "geometry_msgs/msg/TwistStamped",
}
JOINT_STATE = "sensor_msgs/msg/JointState"
MULTI_ARRAY = "std_msgs/msg/Float64MultiArray"
STRING = "std_msgs/msg/String"


@dataclass
class Topic:
    """One stream ready to write: its topic, type, sample times and serialised payloads."""

    topic: str
    msgtype: str
    t_ns: np.ndarray  # the samples' own times (the header stamps of stamped types)
    payloads: list[bytes]

    @property
    def log_ns(self) -> np.ndarray:
        """The recorder's log time to write: never decreasing within a topic, so that readers,
        which order by log time, keep the samples in the order they were recorded. For stamped
        types a stamp that goes backwards survives in the header; a headerless type has only
        the log time, so it carries the sample's own time and such a stream is re-ordered on
        reading (with a warning)."""
        if self.msgtype in STAMPED_TYPES.values() or self.msgtype == JOINT_STATE:
            return np.maximum.accumulate(self.t_ns) if len(self.t_ns) else self.t_ns
        return self.t_ns


def msgtype_for(stream: Stream) -> str:
    if stream.columns in STAMPED_TYPES:
        return STAMPED_TYPES[stream.columns]
    if stream.name.endswith("joints") and stream.columns:
        return JOINT_STATE
    return MULTI_ARRAY


def _split_stamp(t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    sec = np.floor_divide(t_ns, 1_000_000_000)
    if sec.size and (sec.min() < np.iinfo(np.int32).min or sec.max() > np.iinfo(np.int32).max):
        raise ValueError("timestamps beyond the range a ROS header stamp can hold (int32 seconds)")
    return sec.astype("<i4"), (t_ns - sec * 1_000_000_000).astype("<u4")


def encode_stamped(t_ns: np.ndarray, frame: str, values: np.ndarray, fmt: str) -> list[bytes]:
    """Serialise ``Header`` + contiguous float64 values for every sample, in bulk.

    CDR: 4-byte encapsulation header, sec, nanosec, frame_id (length incl. NUL), padding
    to 8 bytes from the origin, the values. ROS1: seq, secs, nsecs, frame_id, values.
    """
    n, k = values.shape
    frame_b = frame.encode()
    sec, nsec = _split_stamp(np.asarray(t_ns, dtype=np.int64))
    if fmt == "cdr":
        strlen = len(frame_b) + 1
        head_len = 12 + strlen
        pad = (-head_len) % 8
        width = 4 + head_len + pad + 8 * k
        out = np.zeros((n, width), dtype=np.uint8)
        out[:, 1] = 1  # CDR little endian
        out[:, 4:8] = sec.view(np.uint8).reshape(n, 4)
        out[:, 8:12] = nsec.view(np.uint8).reshape(n, 4)
        out[:, 12:16] = np.frombuffer(np.uint32(strlen).tobytes(), np.uint8)
        out[:, 16 : 16 + len(frame_b)] = np.frombuffer(frame_b, np.uint8)
        start = 4 + head_len + pad
    elif fmt == "ros1":
        width = 16 + len(frame_b) + 8 * k
        out = np.zeros((n, width), dtype=np.uint8)
        out[:, 4:8] = sec.view(np.uint8).reshape(n, 4)
        out[:, 8:12] = nsec.view(np.uint8).reshape(n, 4)
        out[:, 12:16] = np.frombuffer(np.uint32(len(frame_b)).tobytes(), np.uint8)
        out[:, 16 : 16 + len(frame_b)] = np.frombuffer(frame_b, np.uint8)
        start = 16 + len(frame_b)
    else:
        raise ValueError(f"unknown serialisation {fmt!r}")
    out[:, start:] = np.ascontiguousarray(values, dtype="<f8").view(np.uint8).reshape(n, 8 * k)
    blob = out.tobytes()
    return [blob[i * width : (i + 1) * width] for i in range(n)]


def _serialiser(typestore: Typestore, fmt: str):
    return typestore.serialize_cdr if fmt == "cdr" else typestore.serialize_ros1


def _header(typestore: Typestore, t: int, frame: str):
    T = typestore.types
    sec, nsec = divmod(int(t), 1_000_000_000)
    if "seq" in dict(typestore.fielddefs["std_msgs/msg/Header"][1]):
        return T["std_msgs/msg/Header"](
            seq=0, stamp=T["builtin_interfaces/msg/Time"](sec, nsec), frame_id=frame
        )
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec, nsec), frame_id=frame)


def encode_stream(stream: Stream, typestore: Typestore, fmt: str) -> Topic:
    """One stream as a topic of standard messages serialised as ``fmt`` (``cdr`` or ``ros1``)."""
    msgtype = msgtype_for(stream)
    topic = "/" + stream.name
    if msgtype in STAMPED_TYPES.values():
        return Topic(
            topic, msgtype, stream.t_ns, encode_stamped(stream.t_ns, stream.frame, stream.values, fmt)
        )
    T = typestore.types
    ser = _serialiser(typestore, fmt)
    payloads = []
    if msgtype == JOINT_STATE:
        empty = np.empty(0, dtype=np.float64)
        for t, row in zip(stream.t_ns, stream.values, strict=True):
            msg = T[JOINT_STATE](
                _header(typestore, t, stream.frame), list(stream.columns), row.copy(), empty, empty
            )
            payloads.append(bytes(ser(msg, JOINT_STATE)))
    else:
        dims = [T["std_msgs/msg/MultiArrayDimension"](c, 1, 1) for c in stream.columns]
        layout = T["std_msgs/msg/MultiArrayLayout"](dims, 0)
        for row in stream.values:
            payloads.append(bytes(ser(T[MULTI_ARRAY](layout, row.copy()), MULTI_ARRAY)))
    return Topic(topic, msgtype, stream.t_ns, payloads)


def meta_json(log: Log) -> str:
    """The JSON our readers take back from ``/hrc_replay/log``."""
    return json.dumps(
        {
            "metadata": dict(log.metadata),
            "events": [e.to_json() for e in log.events],
            "segments": [s.to_json() for s in log.segments],
            "streams": {
                s.name: {"name": s.name, "columns": list(s.columns), "units": list(s.units), "frame": s.frame}
                for s in log.streams.values()
            },
        },
        sort_keys=True,
    )


def meta_topic(log: Log, typestore: Typestore, fmt: str, start_ns: int | None = None) -> Topic:
    """The one message on ``/hrc_replay/log``, stamped at the log's start time."""
    msg = typestore.types[STRING](meta_json(log))
    t0 = max((log.start_ns if start_ns is None else start_ns) or 0, 0)
    return Topic(
        META_TOPIC, STRING, np.array([t0], dtype=np.int64), [bytes(_serialiser(typestore, fmt)(msg, STRING))]
    )


def encode_log(log: Log, typestore: Typestore, fmt: str) -> Iterator[Topic]:
    """Every stream of ``log`` as a topic, then the metadata topic."""
    for stream in log.streams.values():
        yield encode_stream(stream, typestore, fmt)
    yield meta_topic(log, typestore, fmt)
