"""Recorded assembly logs (issue #7) in the form the assembly pipelines, metrics and views read.

A station records the hand (``geometry_msgs/Pose``), the workpieces and the robot's goal poses
(``geometry_msgs/PoseArray``, one pose per piece in piece order), the end-effector pose, the
constraints (an integer array: 1 robot, 2 human, 3 free) and the minimum human times (a float
array, s). Read with ``fixtures/assembly_mapping.toml`` (topics renamed to the recording's), the
reader gives ``task/workpieces`` and ``task/goal_poses`` with columns ``poses[i].position.x`` …
and the arrays as ``data[i]`` columns. ``from_recorded`` turns them into ``objects/<piece>/pose``
streams (pose columns), ``task/goal_poses`` with ``<piece>.<column>`` columns, ``task/constraints``
and ``task/min_times`` with one column per piece, and a ``scenario_description`` taken from the
first samples, so that ``run_open_loop(from_recorded(log), make_pipeline("assembly-hindsight"))``
works on it.
"""

from __future__ import annotations

import re

import numpy as np

from replay.log import POSE_COLUMNS, POSE_UNITS, Log, Stream

_POSE_FIELDS = ("position.x", "position.y", "position.z") + tuple(f"orientation.{a}" for a in "xyzw")


def _poses(s: Stream) -> np.ndarray:
    """(T, G, 7) poses from a PoseArray stream's ``poses[i].<field>`` columns."""
    idx = sorted({int(m.group(1)) for c in s.columns if (m := re.match(r"poses\[(\d+)\]\.", c))})
    cols = [s.columns.index(f"poses[{i}].{f}") for i in idx for f in _POSE_FIELDS]
    return s.values[:, cols].reshape(len(s), len(idx), 7)


def _array(s: Stream) -> np.ndarray:
    """(T, G) from a multi-array stream's ``data[i]`` columns (or its only columns)."""
    cols = [i for i, c in enumerate(s.columns) if re.fullmatch(r"data\[\d+\]", c)]
    return s.values[:, cols] if cols else s.values


def is_recorded(log: Log) -> bool:
    """Whether ``log`` holds a station's raw arrays (``task/workpieces`` as PoseArray columns),
    which ``from_recorded`` turns into the canonical streams."""
    wp = log.streams.get("task/workpieces")
    return wp is not None and any(c.startswith("poses[") for c in wp.columns)


def adopt(log: Log) -> Log | None:
    """``from_recorded(log)`` for a recorded station's log, None for any other (the scenario's
    ``from_recording`` hook)."""
    return from_recorded(log) if is_recorded(log) else None


def from_recorded(log: Log, pieces: tuple[str, ...] | None = None) -> Log:
    """``log`` with the station's arrays as canonical assembly streams (see the module docstring);
    ``pieces`` names the workpieces (default WP1, WP2, …). Streams already canonical are kept."""
    streams = dict(log.streams)
    desc = dict(log.metadata.get("scenario_description") or {})
    wp = streams.pop("task/workpieces", None)
    if wp is not None and any(c.startswith("poses[") for c in wp.columns):
        poses = _poses(wp)
        pieces = pieces or tuple(f"WP{i + 1}" for i in range(poses.shape[1]))
        for i, p in enumerate(pieces):
            streams[f"objects/{p}/pose"] = Stream(
                f"objects/{p}/pose", wp.t_ns, poses[:, i], POSE_COLUMNS, POSE_UNITS, wp.frame
            )
        desc.setdefault("objects", {p: poses[0, i, :3].tolist() for i, p in enumerate(pieces)})
    if pieces is None:
        pieces = tuple(desc.get("objects", {})) or None
    if pieces is None:
        raise ValueError("no workpieces: the log has neither task/workpieces nor objects/<id>/pose")
    goals = streams.get("task/goal_poses")
    if goals is not None and any(c.startswith("poses[") for c in goals.columns):
        g = _poses(goals)
        cols = tuple(f"{p}.{c}" for p in pieces for c in POSE_COLUMNS)
        streams["task/goal_poses"] = Stream(
            "task/goal_poses",
            goals.t_ns,
            g.reshape(len(goals), -1),
            cols,
            POSE_UNITS * len(pieces),
            goals.frame,
        )
        desc.setdefault("goal_poses", {p: g[0, i].tolist() for i, p in enumerate(pieces)})
    for name, unit, key in (
        ("task/constraints", "code", "constraints"),
        ("task/min_times", "s", "min_times"),
    ):
        s = streams.get(name)
        if s is None or s.columns == tuple(pieces):
            continue
        v = _array(s)
        if v.shape[1] != len(pieces):
            raise ValueError(f"{name} has {v.shape[1]} values per sample for {len(pieces)} workpieces")
        streams[name] = Stream(name, s.t_ns, v, tuple(pieces), (unit,) * len(pieces), s.frame)
        first = v[0].tolist()
        desc.setdefault(
            key,
            {
                p: (int(round(x)) if key == "constraints" else float(x))
                for p, x in zip(pieces, first, strict=True)
            },
        )
    meta = {**log.metadata, "scenario_description": desc}
    meta.setdefault("scenario", "assembly")
    return Log.from_streams(list(streams.values()), log.events, log.segments, meta)
