"""Co-manipulation metrics on hand-made runs whose answers are known."""

from __future__ import annotations

import numpy as np
import pytest

from replay.log import POSE_COLUMNS, TWIST_COLUMNS, WRENCH_COLUMNS, Event, Log, Stream
from replay.metrics import metrics
from replay.run import Run, RunConfig

S = 1_000_000_000
T = np.arange(0, 10 * S + 1, 10_000_000, dtype=np.int64)  # 10 s at 100 Hz


def box_path() -> np.ndarray:
    """x: still for 1 s, 0 → 0.5 m in 4 s, overshoot to 0.6 m at 5.5 s, back to 0.5 m at 6 s, stay."""
    x = np.interp(T / S, [0, 1, 5, 5.5, 6, 10], [0, 0, 0.5, 0.6, 0.5, 0.5])
    pose = np.zeros((len(T), 7))
    pose[:, 0], pose[:, 6] = x, 1.0
    return pose


def make_run(truth: np.ndarray | None = None, pred: np.ndarray | None = None, raw=None) -> Run:
    wrench = np.zeros((len(T), 6))
    wrench[:, 0], wrench[:, 1], wrench[:, 2] = 4.0, 3.0, 12.0  # the vertical part is left out
    pose = box_path()
    vel = np.zeros((len(T), 6))
    vel[:, 0] = np.gradient(pose[:, 0], T / S)
    streams = [
        Stream("human/wrench", T, wrench, WRENCH_COLUMNS),
        Stream("object/pose", T, pose, POSE_COLUMNS),
        Stream("object/twist", T, vel, TWIST_COLUMNS),
    ]
    if truth is not None:
        streams.append(Stream("truth/pattern", T, truth.astype(float)[:, None], ("index",)))
    events = [
        Event(0, "trial_start", {}),
        Event(0, "target_shown", {"target": "A", "x": 0.3, "y": 0.0}),
        Event(2 * S, "target_shown", {"target": "B", "x": 0.5, "y": 0.0, "radius_m": 0.05}),
        Event(10 * S, "trial_end", {}),
    ]
    world = Log.from_streams(streams, events, metadata={"log_id": "hand-made", "scenario": "comanipulation"})
    outs = []
    for name, v in (("debug/pattern", pred), ("debug/pattern_raw", raw)):
        if v is not None:
            outs.append(Stream(name, T, v.astype(float)[:, None], ("pattern[0]",)))
    return Run(RunConfig("comanip-test", 0, 100.0, "closed"), Log.from_streams(outs), world)


def m(name: str, run: Run) -> float:
    return metrics()[name](run)


def test_effort_metrics():
    run = make_run()
    assert m("human_force", run) == pytest.approx(5.0)  # |(4, 3)|, fz left out
    # speed 0.125 m/s for 4 s, 0.2 m/s for 1 s; mean over 10 s (central differences blur the corners)
    assert m("object_velocity", run) == pytest.approx((0.125 * 4 + 0.2 * 1) / 10, abs=3e-3)
    assert m("human_power", run) == pytest.approx(4.0 * m("object_velocity", run), rel=1e-6)  # |F_x v_x|


def test_parking_metrics():
    run = make_run()
    # inside the 5 cm zone around 0.5 m from x = 0.45 (3.6 s), out beyond 0.55 (5.25 s), back at 5.75 s
    assert m("settling_time", run) == pytest.approx(5.75, abs=0.011)
    assert m("overshoots", run) == 1.0
    assert m("rise_time", run) == pytest.approx(3.2, abs=0.011)  # 10 % at 1.4 s, 90 % at 4.6 s
    assert m("parking_error", run) == pytest.approx(0.0, abs=1e-12)


def test_parking_metrics_are_taken_per_sub_task():
    run = make_run()
    # a second sub-task from 6 s: the target moves to x = 0.2 m, never reached (the box stays at 0.5)
    events = (
        *[e for e in run.world.events if e.kind != "trial_end"],
        Event(6 * S, "subtask_end", {"subtask": 0}),
        Event(6 * S, "target_shown", {"target": "C", "x": 0.2, "y": 0.0, "subtask": 1}),
        Event(10 * S, "trial_end", {}),
    )
    two = Run(run.config, run.outputs, run.world.replace(events=events))
    assert m("parking_error", two) == pytest.approx((0.0 + 0.3) / 2)
    assert m("settling_time", two) == pytest.approx((5.75 + 4.0) / 2, abs=0.011)  # never settles: 4 s


def test_parking_metrics_need_a_target():
    run = make_run()
    world = run.world.replace(events=tuple(e for e in run.world.events if e.kind != "target_shown"))
    assert np.isnan(m("settling_time", Run(run.config, run.outputs, world)))


def test_pattern_metrics():
    truth = np.zeros(len(T), dtype=int)
    truth[300:500] = 1  # a CD from 3 s to 5 s
    truth[700:800] = 2  # a CP from 7 s to 8 s, never detected
    pred = np.zeros(len(T), dtype=int)
    pred[350:500] = 1  # detected 0.5 s late
    raw = pred.copy()
    raw[::10] = 2  # the raw classifier flickers
    run = make_run(truth, pred, raw)
    assert m("pattern_accuracy", run) == pytest.approx((len(T) - 50 - 100) / len(T))
    assert m("pattern_accuracy_raw", run) < m("pattern_accuracy", run)
    # 0.5 s for the CD; the CP is missed and counts with its duration up to its last tick (0.99 s)
    assert m("detection_latency", run) == pytest.approx((0.5 + 0.99) / 2)
    confused = pred.copy()
    confused[700:760] = 1  # 60 of the 100 CP ticks taken for CD
    assert m("pattern_cd_cp_confusion", make_run(truth, confused)) == pytest.approx(60 / 300)
    assert m("pattern_cd_cp_confusion", run) == 0.0
    assert np.isnan(m("pattern_accuracy", make_run()))
    none = make_run(truth, np.full(len(T), -1), np.full(len(T), -1))  # a mode without a classifier
    assert np.isnan(m("pattern_accuracy", none)) and np.isnan(m("detection_latency", none))


def test_cp_damping_share_beside_the_true_cp_share():
    """The robot brakes (damping above b_a) on 3 s of the 10 s with a truth, the person parks (CP)
    on 1 s: 30 % against 10 %; before the truth starts (-1) nothing counts."""
    truth = np.where(T < 1 * S, -1, np.where(T >= 9 * S, 2, 0))
    damping = np.full(len(T), 60.0)
    damping[(T >= 4 * S) & (T < 7 * S)] = 150.0  # ramping toward b_cp: above b_a
    run = make_run(truth)
    outs = Log.from_streams([Stream("debug/damping", T, damping[:, None], ("damping[0]",))])
    run = Run(RunConfig("comanip-test", 0, 100.0, "closed", {"b_a": 60.0}), outs, run.world)
    n = int((T >= 1 * S).sum())
    assert m("cp_damping_share", run) == pytest.approx(int(((T >= 4 * S) & (T < 7 * S)).sum()) / n)
    assert m("true_cp_share", run) == pytest.approx(int((T >= 9 * S).sum()) / n)
    # a robot rendering more damping by its own setting does not count as braking for CP
    stiff = Run(RunConfig("comanip-test", 0, 100.0, "closed", {"b_a": 150.0}), outs, run.world)
    assert m("cp_damping_share", stiff) == 0.0
    assert np.isnan(m("cp_damping_share", make_run(truth)))  # no damping stream: not applicable
