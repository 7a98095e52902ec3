"""Mapping files: topics renamed, sub-messages picked, frames, scales, clock offsets, time source."""

from __future__ import annotations

import numpy as np
import pytest
from mcap.writer import Writer
from rosbags.typesys import Stores, get_typestore

from replay.readers import LogReadError, load_mapping, open_log
from replay.readers.mapping_spec import mapping_from_dict

ROS2 = get_typestore(Stores.ROS2_HUMBLE)
T = ROS2.types


def _odometry_mcap(path, n=20):
    """A robot's odometry at 100 Hz whose header stamps run 0.5 s behind the log time."""
    text, _ = ROS2.generate_msgdef("nav_msgs/msg/Odometry", ros_version=2)
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2")
        sid = w.register_schema("nav_msgs/msg/Odometry", "ros2msg", text.encode())
        ch = w.register_channel("/base/odom", "cdr", sid)
        for i in range(n):
            log_t = 10_000_000_000 + i * 10_000_000
            sec, nsec = divmod(log_t - 500_000_000, 1_000_000_000)
            h = T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](sec, nsec), "odom")
            pose = T["geometry_msgs/msg/Pose"](
                T["geometry_msgs/msg/Point"](i * 1000.0, 0, 0), T["geometry_msgs/msg/Quaternion"](0, 0, 0, 1)
            )
            cov = np.zeros(36)
            twist = T["geometry_msgs/msg/Twist"](
                T["geometry_msgs/msg/Vector3"](1, 2, 3), T["geometry_msgs/msg/Vector3"](4, 5, 6)
            )
            msg = T["nav_msgs/msg/Odometry"](
                h,
                "base_link",
                T["geometry_msgs/msg/PoseWithCovariance"](pose, cov),
                T["geometry_msgs/msg/TwistWithCovariance"](twist, cov),
            )
            w.add_message(
                ch,
                log_time=log_t,
                data=bytes(ROS2.serialize_cdr(msg, "nav_msgs/msg/Odometry")),
                publish_time=log_t,
            )
        w.finish()


def test_default_mapping_of_odometry(tmp_path):
    path = tmp_path / "o.mcap"
    _odometry_mcap(path)
    s = open_log(path)["base/odom"]
    assert s.columns == ("x", "y", "z", "qx", "qy", "qz", "qw", "vx", "vy", "vz", "wx", "wy", "wz")
    assert s.frame == "odom"
    assert s.t_ns[0] == 9_500_000_000  # header stamp by default


def test_mapping_file_renames_picks_field_scales_and_shifts(tmp_path):
    path = tmp_path / "o.mcap"
    _odometry_mcap(path)
    toml = tmp_path / "map.toml"
    toml.write_text(
        'time = "header"\nclock_offset_s = 1.0\n'
        '[[stream]]\ntopic = "/base/odom"\nname = "robot/ee_pose"\nfield = "pose.pose"\n'
        'frame = "world"\nscale = 0.001\nclock_offset_s = 0.25\ntime = "log"\n'
    )
    spec = load_mapping(toml)
    log = open_log(path, mapping=spec)
    s = log["robot/ee_pose"]
    assert s.columns == ("x", "y", "z", "qx", "qy", "qz", "qw")  # a Pose found at the field path
    assert s.frame == "world"
    np.testing.assert_allclose(s.column("x"), np.arange(20) * 1.0)  # mm -> m
    assert s.t_ns[0] == 10_000_000_000 + 1_250_000_000  # log time + both offsets
    assert log.metadata["mapping"] == str(toml)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ('[[stream]]\ntopic = "/a"\nname = "x"\nfeild = "typo"\n', "unknown key 'feild'"),
        ('[[stream]]\nname = "x"\n', "exactly one of 'topic' or 'columns'"),
        ('time = "wall"\n', "time"),
        ("[[stream\n", "not valid TOML"),
    ],
)
def test_bad_mapping_files_say_what_is_wrong(tmp_path, text, match):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(LogReadError, match=match) as exc:
        load_mapping(p)
    assert str(p) in str(exc.value)


def test_mapping_for_columns_is_accepted():
    spec = mapping_from_dict(
        {
            "stream": [{"columns": ["Fx", "Fy"], "name": "human/wrench"}],
            "table": {"time_column": "t", "time_unit": "ms"},
        }
    )
    assert spec.streams[0].columns == ("Fx", "Fy") and spec.table.time_unit == "ms"
