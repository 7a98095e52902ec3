"""ROS2 bag directories: public bags against their metadata.yaml and rosbags' reader."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from replay.readers import LogReadError, open_log, open_raw
from tests.conftest import real

BAGS = ["cdr_test_mcap", "cdr_test_sqlite3", "talker_mcap", "wbag_split_mcap"]


def metadata_counts(bag):
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return {
        t["topic_metadata"]["name"]: (t["topic_metadata"]["type"], t["message_count"])
        for t in info["topics_with_message_count"]
    }


def our_messages(bag):
    raw = open_raw(bag)
    msgs = []
    for b in raw.batches:
        topic = raw.connections[b.conn].topic
        msgs += [(topic, int(b.log_time[i]), b.payload(i)) for i in range(len(b))]
    return raw, msgs


@pytest.mark.parametrize("name", BAGS)
def test_counts_and_types_match_metadata(name):
    bag = real("ros2", name)
    raw, msgs = our_messages(bag)
    meta = metadata_counts(bag)
    counted = {}
    for topic, _, _ in msgs:
        counted[topic] = counted.get(topic, 0) + 1
    for topic, (_, n) in meta.items():
        assert counted.get(topic, 0) == n, topic
    assert {c.topic: c.msgtype for c in raw.connections.values()} == {t: v[0] for t, v in meta.items()}


@pytest.mark.parametrize("name", [b for b in BAGS if b != "talker_mcap"])
def test_payloads_match_rosbags(name):
    bag = real("ros2", name)
    _, mine = our_messages(bag)
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        ref = [(c.topic, t, bytes(d)) for c, t, d in reader.messages()]
    assert sorted(mine) == sorted(ref)


def test_talker_payloads_match_mcap_library():
    # rosbags 0.11 yields no messages at all for this bag (written by mcap's Go library),
    # although its metadata.yaml and mcap's own reader both count 20: mcap is the reference here.
    from mcap.reader import make_reader

    bag = real("ros2", "talker_mcap")
    _, mine = our_messages(bag)
    with open(bag / "talker.mcap", "rb") as f:
        ref = [(c.topic, m.log_time, bytes(m.data)) for _, c, m in make_reader(f).iter_messages()]
    assert len(ref) == 20 and sorted(mine) == sorted(ref)


def test_sqlite_and_mcap_copies_give_the_same_log():
    a = open_log(real("ros2", "cdr_test_mcap"))
    b = open_log(real("ros2", "cdr_test_sqlite3"))
    assert list(a.streams) == list(b.streams) == ["array_topic", "test_topic"]
    for k in a.streams:
        assert a[k].columns == b[k].columns
        np.testing.assert_array_equal(a[k].values, b[k].values)
        np.testing.assert_array_equal(a[k].t_ns, b[k].t_ns)


def test_split_bag_is_one_log_in_time_order():
    log = open_log(real("ros2", "wbag_split_mcap"))
    assert len(log.events) == sum(n for _, n in metadata_counts(real("ros2", "wbag_split_mcap")).values())
    times = [e.t_ns for e in log.events]
    assert times == sorted(times)


def test_wrong_serialisation_format_is_a_clear_error():
    bag = real("ros2", "wrong_rmw_test_mcap")
    with pytest.raises(LogReadError) as exc:
        open_log(bag)
    text = str(exc.value)
    assert "metadata.yaml" in text and "wrong_format" in text and "/array_topic" in text
    salvaged = open_log(bag, salvage=True)
    assert any("wrong_format" in w for w in salvaged.warnings)


def test_directory_without_metadata(tmp_path):
    bag = tmp_path / "bag"
    bag.mkdir()
    shutil.copy(real("ros2", "talker_mcap", "talker.mcap"), bag / "talker.mcap")
    (bag / "x.db3").write_bytes(b"SQLite format 3\x00")
    with pytest.raises(LogReadError, match="needs metadata.yaml"):
        open_log(bag)


def test_missing_definition_names_the_type(tmp_path):
    # an sqlite bag whose definitions table is emptied: test_msgs is in no typestore
    bag = tmp_path / "bag"
    shutil.copytree(real("ros2", "cdr_test_sqlite3"), bag)
    import sqlite3

    db = sqlite3.connect(bag / "cdr_test_0.db3")
    db.execute("DELETE FROM message_definitions")
    db.commit()
    db.close()
    log = open_log(bag)
    assert not log.streams
    assert any("test_msgs/msg/BasicTypes" in w for w in log.warnings)


def test_unsupported_metadata_version(tmp_path):
    bag = tmp_path / "bag"
    shutil.copytree(real("ros2", "talker_mcap"), bag)
    text = (bag / "metadata.yaml").read_text().replace("version: 4", "version: 42")
    (bag / "metadata.yaml").write_text(text)
    with pytest.raises(LogReadError, match="version 42"):
        open_log(bag)
