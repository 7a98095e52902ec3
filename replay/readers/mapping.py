"""Message type -> canonical columns: the default mapping, and applying a mapping file.

Decoded messages arrive as columns keyed by field path (``wrench.force.x``, see
``columnar``). For the message types the studies record the default mapping picks the
fields of a canonical stream kind and names them; any other numeric type keeps every
numeric field under its own path. ``mapping_spec.MappingSpec`` can rename the stream,
pick a sub-message, override the frame, scale the values and shift the clock.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..log import POSE_COLUMNS, POSE_UNITS, TWIST_COLUMNS, TWIST_UNITS, WRENCH_COLUMNS, WRENCH_UNITS

_XYZ = ("x", "y", "z")
WRENCH_FIELDS = tuple(f"force.{a}" for a in _XYZ) + tuple(f"torque.{a}" for a in _XYZ)
POSE_FIELDS = tuple(f"position.{a}" for a in _XYZ) + tuple(f"orientation.{a}" for a in (*_XYZ, "w"))
TWIST_FIELDS = tuple(f"linear.{a}" for a in _XYZ) + tuple(f"angular.{a}" for a in _XYZ)
TRANSFORM_FIELDS = tuple(f"translation.{a}" for a in _XYZ) + tuple(f"rotation.{a}" for a in (*_XYZ, "w"))


@dataclass(frozen=True)
class Kind:
    """A canonical stream kind: which fields (relative to a prefix) become which columns."""

    fields: tuple[str, ...]
    columns: tuple[str, ...]
    units: tuple[str, ...]


WRENCH = Kind(WRENCH_FIELDS, WRENCH_COLUMNS, WRENCH_UNITS)
POSE = Kind(POSE_FIELDS, POSE_COLUMNS, POSE_UNITS)
TWIST = Kind(TWIST_FIELDS, TWIST_COLUMNS, TWIST_UNITS)
TRANSFORM = Kind(TRANSFORM_FIELDS, POSE_COLUMNS, POSE_UNITS)
ODOMETRY = Kind(
    tuple(f"pose.pose.{f}" for f in POSE_FIELDS) + tuple(f"twist.twist.{f}" for f in TWIST_FIELDS),
    POSE_COLUMNS + TWIST_COLUMNS,
    POSE_UNITS + TWIST_UNITS,
)
IMU = Kind(
    tuple(f"orientation.{a}" for a in (*_XYZ, "w"))
    + tuple(f"angular_velocity.{a}" for a in _XYZ)
    + tuple(f"linear_acceleration.{a}" for a in _XYZ),
    ("qx", "qy", "qz", "qw", "wx", "wy", "wz", "ax", "ay", "az"),
    ("1", "1", "1", "1", "rad/s", "rad/s", "rad/s", "m/s^2", "m/s^2", "m/s^2"),
)
SCALAR = Kind(("data",), ("value",), ("",))

#: msgtype -> (field prefix, kind). Types with a header take their time from header.stamp.
DEFAULT_TYPES: dict[str, tuple[str, Kind]] = {
    "geometry_msgs/msg/Wrench": ("", WRENCH),
    "geometry_msgs/msg/WrenchStamped": ("wrench.", WRENCH),
    "geometry_msgs/msg/Pose": ("", POSE),
    "geometry_msgs/msg/PoseStamped": ("pose.", POSE),
    "geometry_msgs/msg/PoseWithCovariance": ("pose.", POSE),
    "geometry_msgs/msg/PoseWithCovarianceStamped": ("pose.pose.", POSE),
    "geometry_msgs/msg/Twist": ("", TWIST),
    "geometry_msgs/msg/TwistStamped": ("twist.", TWIST),
    "geometry_msgs/msg/Transform": ("", TRANSFORM),
    "geometry_msgs/msg/TransformStamped": ("transform.", TRANSFORM),
    "nav_msgs/msg/Odometry": ("", ODOMETRY),
    "sensor_msgs/msg/Imu": ("", IMU),
    "std_msgs/msg/Float64": ("", SCALAR),
    "std_msgs/msg/Float32": ("", SCALAR),
}

#: Types whose fields, found at any sub-path named by a mapping's ``field``, map to a kind.
SUBTYPE_KINDS: dict[str, Kind] = {
    "geometry_msgs/msg/Wrench": WRENCH,
    "geometry_msgs/msg/Pose": POSE,
    "geometry_msgs/msg/Twist": TWIST,
    "geometry_msgs/msg/Transform": TRANSFORM,
}

TF_TYPES = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")
JOINT_STATE = "sensor_msgs/msg/JointState"
MULTI_ARRAY = "std_msgs/msg/Float64MultiArray"

_STAMP = ("header.stamp.sec", "header.stamp.nanosec")


def stamp_ns(cols: dict, prefix: str = "header.") -> np.ndarray | None:
    """Header stamps (sec, nanosec) as int64 ns, or None when the message has no header."""
    sec, nsec = cols.get(prefix + "stamp.sec"), cols.get(prefix + "stamp.nanosec")
    if sec is None or nsec is None:
        return None
    return sec.astype(np.int64) * 1_000_000_000 + nsec.astype(np.int64)


def numeric_columns(cols: dict, prefix: str = "") -> tuple[list[str], np.ndarray]:
    """Every numeric field below ``prefix`` (header excluded) as named columns, in field order."""
    names: list[str] = []
    parts: list[np.ndarray] = []
    for path, col in cols.items():
        if not isinstance(col, np.ndarray) or not path.startswith(prefix) or path.startswith("header."):
            continue
        rel = path[len(prefix) :]
        if col.ndim == 1:
            names.append(rel)
            parts.append(col.astype(np.float64)[:, None])
        elif col.shape[1]:
            names.extend(f"{rel}[{i}]" for i in range(col.shape[1]))
            parts.append(col.astype(np.float64))
    n = next((len(c) for c in cols.values()), 0)
    values = np.concatenate(parts, axis=1) if parts else np.empty((n, 0))
    return names, values


def kind_values(cols: dict, prefix: str, kind: Kind) -> np.ndarray:
    """The (N, C) float64 values of ``kind``'s fields below ``prefix``."""
    return np.stack([np.asarray(cols[prefix + f], dtype=np.float64) for f in kind.fields], axis=1)


def wanted_paths(msgtype: str, field: str = ""):
    """A filter for ``decode_columns``: the paths the default mapping will use (None: all)."""
    if field:
        return None
    entry = DEFAULT_TYPES.get(msgtype)
    if entry is None:
        return None
    prefix, kind = entry
    keep = {prefix + f for f in kind.fields} | set(_STAMP) | {"header.frame_id"}
    return keep.__contains__
