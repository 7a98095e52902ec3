"""The bulk decoder and encoder agree with rosbags' own (de)serialisers, value for value."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rosbags.typesys import Stores, get_typestore

from replay.readers.columnar import PayloadError, Ragged, decode_columns
from replay.readers.encode import encode_stamped
from replay.readers.generic import flatten_messages
from replay.readers.raw import RawBatch

ROS2 = get_typestore(Stores.ROS2_HUMBLE)
ROS1 = get_typestore(Stores.ROS1_NOETIC)

floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
frames = st.text(alphabet="abcdefghijklmnopqrstuvwxyz_/0123456789", max_size=12)
stamps = st.tuples(st.integers(0, 2**31 - 1), st.integers(0, 999_999_999))


def header(ts, stamp, frame):
    T = ts.types
    time = T["builtin_interfaces/msg/Time"](*stamp)
    if ts is ROS1:
        return T["std_msgs/msg/Header"](seq=0, stamp=time, frame_id=frame)
    return T["std_msgs/msg/Header"](stamp=time, frame_id=frame)


def vec(ts, v):
    return ts.types["geometry_msgs/msg/Vector3"](*v)


def make_msg(ts, kind, stamp, frame, v):
    T = ts.types
    if kind == "geometry_msgs/msg/WrenchStamped":
        return T[kind](
            header(ts, stamp, frame), T["geometry_msgs/msg/Wrench"](vec(ts, v[:3]), vec(ts, v[3:6]))
        )
    if kind == "geometry_msgs/msg/TwistStamped":
        return T[kind](
            header(ts, stamp, frame), T["geometry_msgs/msg/Twist"](vec(ts, v[:3]), vec(ts, v[3:6]))
        )
    if kind == "geometry_msgs/msg/PoseStamped":
        pose = T["geometry_msgs/msg/Pose"](
            T["geometry_msgs/msg/Point"](*v[:3]), T["geometry_msgs/msg/Quaternion"](*v[3:7])
        )
        return T[kind](header(ts, stamp, frame), pose)
    if kind == "sensor_msgs/msg/Imu":
        cov = np.asarray(v[:9], dtype=np.float64)
        return T[kind](
            header(ts, stamp, frame),
            T["geometry_msgs/msg/Quaternion"](*v[:4]),
            cov,
            vec(ts, v[4:7]),
            cov,
            vec(ts, v[7:10]),
            cov,
        )
    raise AssertionError(kind)


def batch(payloads, pad):
    """Payloads at odd offsets inside one buffer, as a chunk holds them."""
    blobs, starts, pos = [], [], 0
    for p, k in zip(payloads, pad, strict=True):
        blobs.append(b"\xee" * k)
        pos += k
        starts.append(pos)
        blobs.append(p)
        pos += len(p)
    buf = np.frombuffer(b"".join(blobs), dtype=np.uint8)
    return buf, np.array(starts, dtype=np.int64), np.array([len(p) for p in payloads], dtype=np.int64)


def columns_equal(bulk, ref):
    assert set(ref) <= set(bulk) or set(bulk) <= set(ref)
    for path in set(bulk) & set(ref):
        a, b = bulk[path], ref[path]
        if hasattr(a, "tolist") and not isinstance(a, np.ndarray):
            assert a.tolist() == b.tolist(), path
        else:
            np.testing.assert_array_equal(np.asarray(a, dtype=np.float64), b, err_msg=path)


KINDS = [
    "geometry_msgs/msg/WrenchStamped",
    "geometry_msgs/msg/TwistStamped",
    "geometry_msgs/msg/PoseStamped",
    "sensor_msgs/msg/Imu",
]


@settings(max_examples=60, deadline=None)
@given(
    kind=st.sampled_from(KINDS),
    ros1=st.booleans(),
    msgs=st.lists(
        st.tuples(stamps, frames, st.lists(floats, min_size=10, max_size=10), st.integers(0, 7)),
        min_size=1,
        max_size=12,
    ),
)
def test_bulk_decode_equals_rosbags(kind, ros1, msgs):
    ts, fmt = (ROS1, "ros1") if ros1 else (ROS2, "cdr")
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    de = ts.deserialize_ros1 if ros1 else ts.deserialize_cdr
    payloads = [bytes(ser(make_msg(ts, kind, s, f, v), kind)) for s, f, v, _ in msgs]
    buf, starts, sizes = batch(payloads, [p for *_, p in msgs])
    bulk = decode_columns(ts, kind, fmt, buf, starts, sizes)
    ref = flatten_messages([de(p, kind) for p in payloads])
    columns_equal(bulk, ref)


@settings(max_examples=40, deadline=None)
@given(
    names=st.lists(frames, min_size=0, max_size=6),
    rows=st.lists(st.tuples(stamps, st.booleans(), st.booleans()), min_size=1, max_size=8),
    data=st.data(),
)
def test_bulk_decode_joint_state_fixed_joint_list(names, rows, data):
    T = ROS2.types
    n = len(names)
    # every message has the same joints; velocity and effort are present or empty for all
    vel_on, eff_on = rows[0][1], rows[0][2]
    msgs = []
    for stamp, _, _ in rows:
        pos = np.array(data.draw(st.lists(floats, min_size=n, max_size=n)), dtype=np.float64)
        with np.errstate(over="ignore"):  # huge drawn values may overflow to inf: fine here
            vel = pos * 2 if vel_on else np.empty(0)
            eff = pos - 1 if eff_on else np.empty(0)
        msgs.append(T["sensor_msgs/msg/JointState"](header(ROS2, stamp, "base"), names, pos, vel, eff))
    payloads = [bytes(ROS2.serialize_cdr(m, "sensor_msgs/msg/JointState")) for m in msgs]
    buf, starts, sizes = batch(payloads, [3] * len(payloads))
    bulk = decode_columns(ROS2, "sensor_msgs/msg/JointState", "cdr", buf, starts, sizes)
    ref = flatten_messages([ROS2.deserialize_cdr(p, "sensor_msgs/msg/JointState") for p in payloads])
    columns_equal(bulk, ref)
    np.testing.assert_array_equal(bulk["position"], np.stack([m.position for m in msgs]))


def test_changing_sequence_length_is_ragged():
    T = ROS2.types
    msgs = [
        T["sensor_msgs/msg/JointState"](
            header(ROS2, (0, 0), ""), ["a"] * k, np.ones(k), np.empty(0), np.empty(0)
        )
        for k in (1, 2)
    ]
    buf, starts, sizes = batch(
        [bytes(ROS2.serialize_cdr(m, "sensor_msgs/msg/JointState")) for m in msgs], [0, 0]
    )
    with pytest.raises(Ragged):
        decode_columns(ROS2, "sensor_msgs/msg/JointState", "cdr", buf, starts, sizes)


def test_short_payload_is_reported_with_its_index():
    kind = "geometry_msgs/msg/WrenchStamped"
    good = bytes(ROS2.serialize_cdr(make_msg(ROS2, kind, (1, 2), "f", [1.0] * 10), kind))
    buf, starts, sizes = batch([good, good[:-8]], [0, 0])
    with pytest.raises(PayloadError, match="message 1"):
        decode_columns(ROS2, kind, "cdr", buf, starts, sizes)


@settings(max_examples=40, deadline=None)
@given(
    kind=st.sampled_from(
        ["geometry_msgs/msg/WrenchStamped", "geometry_msgs/msg/TwistStamped", "geometry_msgs/msg/PoseStamped"]
    ),
    ros1=st.booleans(),
    frame=frames,
    rows=st.lists(
        st.tuples(
            st.integers(0, (2**31 - 1) * 10**9 + 999_999_999), st.lists(floats, min_size=7, max_size=7)
        ),
        min_size=1,
        max_size=6,
    ),
)
def test_bulk_encode_equals_rosbags_bytes(kind, ros1, frame, rows):
    ts, fmt = (ROS1, "ros1") if ros1 else (ROS2, "cdr")
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    k = 7 if kind.endswith("PoseStamped") else 6
    t = np.array([r[0] for r in rows], dtype=np.int64)
    values = np.array([r[1][:k] for r in rows], dtype=np.float64)
    ours = encode_stamped(t, frame, values, fmt)
    for ti, v, mine in zip(t, values, ours, strict=True):
        sec, nsec = divmod(int(ti), 1_000_000_000)
        ref = bytes(ser(make_msg(ts, kind, (sec, nsec), frame, list(v) + [0.0] * 4), kind))
        assert mine == ref


def test_raw_batch_from_payloads_locates_each():
    b = RawBatch.from_payloads(0, np.array([1, 2, 3]), [b"ab", b"", b"cde"])
    assert [b.payload(i) for i in range(3)] == [b"ab", b"", b"cde"]


def test_encode_refuses_stamps_a_header_cannot_hold():
    with pytest.raises(ValueError, match="int32 seconds"):
        encode_stamped(np.array([2**31 * 10**9]), "f", np.zeros((1, 6)), "cdr")
