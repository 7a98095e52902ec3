"""Generic metrics every study can report: timing, idle time, proximity, force, motion.

The world a metric reads is ``run.world``: the replayed log (open loop) or the re-simulated
world (closed loop). The hand is ``hand/pose``, the robot's end effector ``robot/ee_pose``,
the human's applied wrench ``human/wrench`` (all canonical streams, SI units).
"""

from __future__ import annotations

import numpy as np

from ..run import Run
from .registry import metric
from .signals import derivative, held_at, positions, smoothed, speeds

IDLE_SPEED = 0.02  # m/s: slower than this, a hand or end effector counts as idle
END_EVENTS = ("trial_end", "taken")


def _span_s(run: Run) -> tuple[int, int] | None:
    log = run.world
    start, end = log.start_ns, log.end_ns
    if start is None:
        return None
    begin = [e.t_ns for e in log.events if e.kind == "trial_start"]
    return (begin[0] if begin else start), end


@metric("task_completion_time", "s", "timing", lower_is_better=True)
def task_completion_time(run: Run) -> float:
    """Seconds from the trial's start (its ``trial_start`` event, else the log's first sample) to its
    end: the last ``trial_end`` event, else the first ``taken`` event by the human, else the last sample."""
    span = _span_s(run)
    if span is None:
        return float("nan")
    start, end = span
    ends = [e.t_ns for e in run.world.events if e.kind == "trial_end"]
    taken = [e.t_ns for e in run.world.events if e.kind == "taken" and e.data.get("by") == "human"]
    stop = ends[-1] if ends else (taken[0] if taken else end)
    return (stop - start) / 1e9


def _idle(run: Run, stream: str) -> float:
    p = positions(run.world, stream)
    if p is None or len(p) < 2:
        return float("nan")
    dt, v = speeds(smoothed(p))
    return float(dt[v < IDLE_SPEED].sum())


@metric("idle_time_human", "s", "timing", lower_is_better=True)
def idle_time_human(run: Run) -> float:
    """Seconds during which the hand (``hand/pose``, low-pass filtered at 6 Hz) moved slower than 0.02 m/s."""
    return _idle(run, "hand/pose")


@metric("idle_time_robot", "s", "timing", lower_is_better=True)
def idle_time_robot(run: Run) -> float:
    """Seconds during which the end effector (``robot/ee_pose``, low-pass filtered at 6 Hz) moved slower
    than 0.02 m/s."""
    return _idle(run, "robot/ee_pose")


def _hand_robot_distance(run: Run) -> np.ndarray | None:
    hand, ee = positions(run.world, "hand/pose"), positions(run.world, "robot/ee_pose")
    if hand is None or ee is None:
        return None
    at = held_at(ee, hand.t_ns)  # the robot's last known position at each hand sample
    ok = np.isfinite(at).all(axis=1)
    if not ok.any():
        return None
    return np.linalg.norm(hand.values[ok] - at[ok], axis=1)


@metric("min_hand_robot_distance", "m", "proximity", lower_is_better=False)
def min_hand_robot_distance(run: Run) -> float:
    """Smallest distance between the hand and the end effector, at the hand's samples (robot held)."""
    d = _hand_robot_distance(run)
    return float(d.min()) if d is not None else float("nan")


@metric("mean_hand_robot_distance", "m", "proximity", lower_is_better=False)
def mean_hand_robot_distance(run: Run) -> float:
    """Mean distance between the hand and the end effector over the hand's samples (robot held)."""
    d = _hand_robot_distance(run)
    return float(d.mean()) if d is not None else float("nan")


def _force_norm(run: Run) -> np.ndarray | None:
    w = run.world.streams.get("human/wrench")
    if w is None or len(w) == 0:
        return None
    f = w.values[:, [w.columns.index(c) for c in ("fx", "fy", "fz")]]
    return np.linalg.norm(f, axis=1)


@metric("mean_interaction_force", "N", "force", lower_is_better=True)
def mean_interaction_force(run: Run) -> float:
    """Time-weighted mean of the norm of the human's applied force (``human/wrench`` fx fy fz)."""
    w, f = run.world.streams.get("human/wrench"), _force_norm(run)
    if f is None:
        return float("nan")
    if len(f) == 1:
        return float(f[0])
    dt = np.diff(w.t_ns).astype(float)
    # trapezoidal average: samples at uneven rates weigh by the time they cover
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * dt) / np.sum(dt)) if dt.sum() > 0 else float(f.mean())


@metric("peak_interaction_force", "N", "force", lower_is_better=True)
def peak_interaction_force(run: Run) -> float:
    """Largest norm of the human's applied force (``human/wrench`` fx fy fz)."""
    f = _force_norm(run)
    return float(f.max()) if f is not None else float("nan")


def _path_length(run: Run, stream: str) -> float:
    p = positions(run.world, stream)
    if p is None:
        return float("nan")
    return float(np.linalg.norm(np.diff(smoothed(p).values, axis=0), axis=1).sum())


@metric("hand_path_length", "m", "motion", lower_is_better=True)
def hand_path_length(run: Run) -> float:
    """Length of the hand's path: the sum of distances between consecutive ``hand/pose`` samples,
    low-pass filtered at 6 Hz so that sensor noise does not lengthen it."""
    return _path_length(run, "hand/pose")


@metric("robot_path_length", "m", "motion", lower_is_better=True)
def robot_path_length(run: Run) -> float:
    """Length of the end effector's path: the sum of distances between consecutive ``robot/ee_pose``
    samples, low-pass filtered at 6 Hz."""
    return _path_length(run, "robot/ee_pose")


@metric("hand_rms_jerk", "m/s^3", "motion", lower_is_better=True)
def hand_rms_jerk(run: Run) -> float:
    """Root mean square of the norm of the hand's jerk: the third time derivative of its position
    (low-pass filtered at 6 Hz), by repeated central differences on the samples' own times."""
    p = positions(run.world, "hand/pose")
    if p is None or len(p) < 4:
        return float("nan")
    p = smoothed(p)
    t = (p.t_ns - p.t_ns[0]) / 1e9
    j = derivative(p.values, t, 3)
    return float(np.sqrt(np.mean(np.sum(j * j, axis=1))))
