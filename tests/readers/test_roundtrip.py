"""read(write(log)) == log in every format; writing twice gives the same bytes; others open our files."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from replay.log import POSE_COLUMNS, WRENCH_COLUMNS, Event, Log, Segment, Stream
from replay.readers import open_log
from replay.readers.writers import FORMATS, write_log

SUFFIX = {"mcap": "x.mcap", "ros1": "x.bag", "ros2": "bag", "parquet": "x.parquet"}


def digest(path):
    files = sorted(path.rglob("*")) if path.is_dir() else [path]
    h = hashlib.sha256()
    for f in files:
        if f.is_file():
            h.update(f.name.encode())
            h.update(f.read_bytes())
    return h.hexdigest()


@pytest.mark.parametrize("fmt", FORMATS)
def test_round_trip_is_exact(tmp_path, small_log, fmt):
    path = tmp_path / SUFFIX[fmt]
    write_log(small_log, path, fmt)
    assert open_log(path) == small_log


@pytest.mark.parametrize("fmt", ["mcap", "ros1", "parquet"])
def test_writing_twice_gives_identical_bytes(tmp_path, small_log, fmt):
    a, b = tmp_path / "a" / SUFFIX[fmt], tmp_path / "b" / SUFFIX[fmt]
    write_log(small_log, a, fmt)
    write_log(small_log, b, fmt)
    assert digest(a) == digest(b)


def test_ros2_bag_twice_gives_identical_storage(tmp_path, small_log):
    a, b = tmp_path / "a" / "bag", tmp_path / "b" / "bag"  # the storage file is named after the folder
    write_log(small_log, a, "ros2")
    write_log(small_log, b, "ros2")
    assert digest(a) == digest(b)


def test_joints_and_other_streams_round_trip(tmp_path):
    t = np.arange(0, 50, dtype=np.int64) * 10_000_000 + 5
    log = Log.from_streams(
        [
            Stream(
                "robot/joints",
                t,
                np.random.default_rng(1).normal(size=(50, 7)),
                tuple(f"panda_joint{i}" for i in range(1, 8)),
                ("rad",) * 7,
                "base",
            ),
            Stream("robot/gripper", t[::5], np.linspace(0, 0.08, 10)[:, None], ("width",), ("m",)),
            Stream("empty/wrench", t[:0], np.zeros((0, 6)), WRENCH_COLUMNS, ("N",) * 6, "ft"),
        ],
        events=[Event(int(t[3]), "grasp", {"object": 2})],
        segments=[Segment(int(t[0]), int(t[-1]), "idle", "novice", 0.5, "unsure")],
        metadata={"participant": 4, "condition": "anticipatory"},
    )
    for fmt in FORMATS:
        path = tmp_path / fmt / SUFFIX[fmt]
        write_log(log, path, fmt)
        assert open_log(path) == log, fmt


def test_rosbags_and_mcap_open_what_we_write(tmp_path, small_log):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader

    write_log(small_log, tmp_path / "x.mcap", "mcap")
    with open(tmp_path / "x.mcap", "rb") as f:
        msgs = [
            m
            for _, c, _, m in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()
            if c.topic == "/human/wrench"
        ]
    assert msgs[10].wrench.force.x == small_log["human/wrench"].values[10, 0]
    for fmt in ("ros1", "ros2"):
        path = tmp_path / SUFFIX[fmt]
        write_log(small_log, path, fmt)
        with AnyReader([path]) as reader:
            conn = next(c for c in reader.connections if c.topic == "/object/pose")
            got = [reader.deserialize(d, conn.msgtype).pose.position.x for _, _, d in reader.messages([conn])]
        np.testing.assert_array_equal(got, small_log["object/pose"].column("x"))


def test_failed_write_leaves_existing_file_alone(tmp_path, small_log):
    path = tmp_path / "x.mcap"
    write_log(small_log, path, "mcap")
    before = path.read_bytes()
    bad = Log.from_streams([Stream("w", [2**63 - 1], np.zeros((1, 6)), WRENCH_COLUMNS)])
    with pytest.raises(ValueError):
        write_log(bad, path, "mcap")
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.mcap"]


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@settings(max_examples=15, deadline=None)
@given(
    fmt=st.sampled_from(["mcap", "ros1"]),
    n=st.integers(0, 30),
    start=st.integers(0, 10**18),
    frame=st.text(alphabet="abc_/", max_size=5),
    data=st.data(),
)
def test_random_pose_streams_round_trip(tmp_path_factory, fmt, n, start, frame, data):
    t = start + np.cumsum(
        np.array(data.draw(st.lists(st.integers(1, 10**9), min_size=n, max_size=n)), dtype=np.int64)
    )
    vals = np.array(
        data.draw(st.lists(st.lists(finite, min_size=7, max_size=7), min_size=n, max_size=n)),
        dtype=np.float64,
    ).reshape(n, 7)
    log = Log.from_streams([Stream("hand/pose", t, vals, POSE_COLUMNS, ("m",) * 3 + ("1",) * 4, frame)])
    path = tmp_path_factory.mktemp("rt") / SUFFIX[fmt]
    write_log(log, path, fmt)
    assert open_log(path) == log
