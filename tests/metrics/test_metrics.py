"""Each metric on hand-made runs whose answer is known."""

from __future__ import annotations

import math

import numpy as np
import pytest

from replay.log import POSE_COLUMNS, WRENCH_COLUMNS, Event, Log, Segment, Stream
from replay.metrics import COLUMNS, evaluate, get_metric, metric, metrics, write_metrics
from replay.run import Run, RunConfig

HZ = 100


def pose_stream(name, t_s, xyz):
    xyz = np.asarray(xyz, dtype=float)
    q = np.tile([0.0, 0.0, 0.0, 1.0], (len(t_s), 1))
    return Stream(name, np.round(np.asarray(t_s) * 1e9).astype(np.int64), np.hstack([xyz, q]), POSE_COLUMNS)


def run_of(*streams, events=(), segments=(), meta=None):
    world = Log.from_streams(streams, events, segments, meta or {"log_id": "x", "participant": 1, "trial": 2})
    return Run(RunConfig("p", 3, 100.0), Log({}), world)


def value(name, run):
    return get_metric(name)(run)


def test_path_length_of_a_straight_line():
    t = np.arange(0, 2, 1 / HZ)
    run = run_of(pose_stream("hand/pose", t, np.c_[0.1 * t, 0 * t, 0 * t]))
    assert value("hand_path_length", run) == pytest.approx(0.1 * t[-1], rel=1e-6)


def test_idle_time_counts_the_still_second():
    t = np.arange(0, 2, 1 / HZ)
    x = np.where(t < 1, 0.0, 0.1 * (t - 1))
    run = run_of(pose_stream("hand/pose", t, np.c_[x, 0 * t, 0 * t]))
    assert value("idle_time_human", run) == pytest.approx(1.0, abs=0.1)
    assert math.isnan(value("idle_time_robot", run))  # no robot in this log: not applicable


def test_jerk_of_a_minimum_jerk_reach_matches_the_formula():
    T, D, hz = 2.0, 0.4, 1000
    t = np.arange(0, T + 1 / hz, 1 / hz)
    tau = t / T
    x = D * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
    # analytic jerk D/T^3 (60 - 360 tau + 360 tau^2); its RMS over the reach, by fine quadrature
    fine = np.linspace(0, 1, 200_001)
    expected = D / T**3 * math.sqrt(np.mean((60 - 360 * fine + 360 * fine**2) ** 2))
    run = run_of(pose_stream("hand/pose", t, np.c_[x, 0 * t, 0 * t]))
    assert value("hand_rms_jerk", run) == pytest.approx(expected, rel=0.05)


def test_hand_robot_distance_uses_the_held_robot_position():
    t = np.arange(0, 1.0, 0.1)
    hand = pose_stream("hand/pose", t, np.zeros((len(t), 3)))
    ee_x = np.linspace(1.0, 0.2, len(t))
    ee = pose_stream("robot/ee_pose", t, np.c_[ee_x, 0 * t, 0 * t])
    run = run_of(hand, ee)
    assert value("min_hand_robot_distance", run) == pytest.approx(0.2)
    assert value("mean_hand_robot_distance", run) == pytest.approx(ee_x.mean())


def test_interaction_force_mean_is_time_weighted_and_peak_is_the_max():
    t = np.array([0, 1, 2, 4]) * 1_000_000_000
    f = np.array([[3, 4, 0, 9, 9, 9], [3, 4, 0, 0, 0, 0], [6, 8, 0, 0, 0, 0], [6, 8, 0, 0, 0, 0]], float)
    run = run_of(Stream("human/wrench", t, f, WRENCH_COLUMNS))
    # norms 5, 5, 10, 10 over 1, 1, 2 s (trapezoids): (5 + 7.5 + 20) / 4
    assert value("mean_interaction_force", run) == pytest.approx(32.5 / 4)
    assert value("peak_interaction_force", run) == 10.0


def test_task_completion_time_from_events():
    t = np.arange(0, 3, 0.01)
    hand = pose_stream("hand/pose", t, np.zeros((len(t), 3)))
    ev = [Event(500_000_000, "trial_start"), Event(2_250_000_000, "trial_end")]
    assert value("task_completion_time", run_of(hand, events=ev)) == pytest.approx(1.75)
    taken = [Event(1_000_000_000, "taken", {"by": "robot"}), Event(1_500_000_000, "taken", {"by": "human"})]
    assert value("task_completion_time", run_of(hand, events=taken)) == pytest.approx(1.5)
    assert value("task_completion_time", run_of(hand)) == pytest.approx(t[-1])


def test_rows_per_trial_segment_and_window():
    t = np.arange(0, 2, 1 / HZ)
    hand = pose_stream("hand/pose", t, np.c_[0.1 * t, 0 * t, 0 * t])
    segs = [Segment(0, 1_000_000_000, "WH", "expert"), Segment(1_000_000_000, 2_000_000_000, "CD", "expert")]
    run = run_of(hand, segments=segs)
    rows = evaluate(run, ["hand_path_length"])
    assert rows == [
        {
            "log_id": "x",
            "scenario": "",
            "participant": 1,
            "trial": 2,
            "condition": "",
            "pipeline": "p",
            "seed": 3,
            "metric": "hand_path_length",
            "value": rows[0]["value"],
            "unit": "m",
        }
    ]
    per_seg = evaluate(run, ["hand_path_length"], per="segment")
    assert [r["segment"] for r in per_seg] == ["WH", "CD"]
    assert per_seg[0]["value"] == pytest.approx(0.099, rel=1e-3)  # 100 samples, 99 steps of 1 mm
    windows = evaluate(run, ["hand_path_length"], per="window", window_s=0.5)
    assert [r["window"] for r in windows] == [0, 1, 2, 3]
    assert [r["start_s"] for r in windows] == [0.0, 0.5, 1.0, 1.5]
    with pytest.raises(ValueError, match="window_s"):
        evaluate(run, per="window")


def test_registry_has_units_families_directions_and_definitions():
    ms = metrics()
    assert {
        "task_completion_time",
        "idle_time_human",
        "idle_time_robot",
        "min_hand_robot_distance",
        "mean_hand_robot_distance",
        "mean_interaction_force",
        "peak_interaction_force",
        "hand_path_length",
        "robot_path_length",
        "hand_rms_jerk",
    } <= set(ms)
    for m in ms.values():
        assert m.unit and m.family and len(m.definition) > 20
    assert ms["min_hand_robot_distance"].direction == "higher is better"
    with pytest.raises(ValueError, match="registered twice"):
        metric("hand_path_length", "m", "motion", True)(lambda run: 0.0)
    with pytest.raises(ValueError, match="unknown metric"):
        get_metric("happiness")


def test_metrics_files_are_deterministic(tmp_path):
    t = np.arange(0, 1, 1 / HZ)
    rows = evaluate(run_of(pose_stream("hand/pose", t, np.c_[t, t, t])))
    a = write_metrics(rows, tmp_path / "a")
    b = write_metrics(rows, tmp_path / "b")
    assert a[0].read_bytes() == b[0].read_bytes() and a[1].read_bytes() == b[1].read_bytes()
    import pandas as pd

    df = pd.read_parquet(a[0])
    assert list(df.columns) == COLUMNS and len(df) == len(metrics())
