"""Co-transport metrics on hand-made runs whose answers are known."""

from __future__ import annotations

import math

import numpy as np
import pytest

from replay.log import POSE_COLUMNS, WRENCH_COLUMNS, Event, Log, Stream
from replay.metrics import evaluate, metrics
from replay.metrics.cotransport import collab_ratio, cumulative_slope, position_errors
from replay.run import Run, RunConfig

S = 1_000_000_000
TICK = 20_000_000  # 50 Hz
T = np.arange(0, 4 * S + 1, TICK, dtype=np.int64)  # 4 s of control ticks


def pose(t_ns: np.ndarray, xyz: np.ndarray) -> Stream:
    q = np.tile([0.0, 0.0, 0.0, 1.0], (len(t_ns), 1))
    return Stream("robot/ee_pose", t_ns, np.hstack([xyz, q]), POSE_COLUMNS)


def demo_path(t_ns: np.ndarray) -> np.ndarray:
    """The grasp point moves along x at 0.1 m/s, y a slow sine, z fixed (m)."""
    s = t_ns / S
    return np.c_[0.1 * s, 0.05 * np.sin(s), np.full(len(s), 0.8)]


def open_run(targets: np.ndarray, ticks: np.ndarray = T, mode: str = "open") -> Run:
    t100 = np.arange(0, 4 * S + 1, 10_000_000, dtype=np.int64)  # the demo's pose at 100 Hz
    world = Log.from_streams([pose(t100, demo_path(t100))], metadata={"log_id": "demo"})
    out = Log.from_streams([Stream("command/target", ticks, targets, ("x", "y", "z"), ("m",) * 3, "world")])
    return Run(RunConfig("act", 0, 50.0, mode), out, world)


def m(name: str, run: Run) -> float:
    return metrics()[name](run)


def test_a_target_always_one_centimetre_off_has_error_0_01_and_no_spread():
    target = demo_path(T + TICK) + [0.0, 0.01, 0.0]  # where the robot will be next tick, 1 cm to the left
    run = open_run(target)
    assert m("ct_position_error", run) == pytest.approx(0.01, abs=1e-12)
    assert m("ct_position_error_sd", run) == pytest.approx(0.0, abs=1e-12)
    assert m("ct_position_error_range", run) == pytest.approx(0.0, abs=1e-12)
    assert m("ct_cumulative_error_slope", run) == pytest.approx(0.01, abs=1e-9)  # m per step
    assert len(position_errors(run)) == len(T) - 1  # the last tick has no next tick


def test_the_target_is_compared_with_the_pose_one_tick_later_not_the_same_tick():
    run = open_run(demo_path(T))  # the target is where the robot is now: 0.1 m/s x 20 ms behind
    e = position_errors(run)
    # the distance covered in one tick: 20 ms at 0.1 to 0.112 m/s (x plus the sine's y)
    assert 0.1 * 0.02 <= e.min() and e.max() <= np.hypot(0.1, 0.05) * 0.02 + 1e-12


def test_growing_error_spread_range_and_slope():
    off = np.linspace(0.0, 0.04, len(T))  # 0 → 4 cm along z
    target = demo_path(T + TICK) + np.c_[0 * off, 0 * off, off]
    e = off[:-1]
    run = open_run(target)
    assert m("ct_position_error", run) == pytest.approx(e.mean())
    assert m("ct_position_error_sd", run) == pytest.approx(e.std())
    assert m("ct_position_error_range", run) == pytest.approx(e.max())
    # the cumulative error bends upward: its slope is above the mean error
    assert m("ct_cumulative_error_slope", run) > m("ct_position_error", run)


def test_ticks_without_a_plan_are_left_out():
    target = demo_path(T + TICK) + [0.02, 0.0, 0.0]
    target[:25] = np.nan  # the first half second: no chunk yet
    run = open_run(target)
    assert len(position_errors(run)) == len(T) - 1 - 25
    assert m("ct_position_error", run) == pytest.approx(0.02)


def test_cumulative_slope_of_a_constant_and_of_too_little():
    assert cumulative_slope(np.full(7, 0.3)) == pytest.approx(0.3)
    assert math.isnan(cumulative_slope(np.array([0.1])))


def test_open_loop_metrics_are_nan_in_closed_loop_and_without_targets():
    target = demo_path(T + TICK)
    closed = open_run(target, mode="closed")
    for name in (
        "ct_position_error",
        "ct_position_error_sd",
        "ct_position_error_range",
        "ct_cumulative_error_slope",
    ):
        assert math.isnan(m(name, closed)), name
        assert math.isnan(m(name, open_run(np.full((len(T), 3), np.nan)))), name


def push_run(velocity_xy: tuple[float, float], force_xy: tuple[float, float], mode: str = "closed") -> Run:
    """A closed-loop world: the object moves at a constant horizontal velocity, the person pushes
    with a constant force, from ``trial_start`` at 0.5 s to ``trial_end`` at 3.5 s."""
    s = T / S
    xyz = np.c_[velocity_xy[0] * s, velocity_xy[1] * s, np.full(len(s), 0.8)]
    w = np.zeros((len(T), 6))
    w[:, 0], w[:, 1], w[:, 2] = force_xy[0], force_xy[1], -9.0  # the vertical part never counts
    events = [Event(S // 2, "trial_start", {}), Event(7 * S // 2, "trial_end", {})]
    world = Log.from_streams(
        [pose(T, xyz), Stream("human/wrench", T, w, WRENCH_COLUMNS)], events, metadata={"log_id": "w"}
    )
    return Run(RunConfig("afc", 0, 50.0, mode), Log({}), world)


def test_collab_ratio_aligned_opposite_perpendicular_and_still():
    assert m("ct_collab_ratio", push_run((0.1, 0.0), (5.0, 0.0))) == pytest.approx(100.0)
    assert m("ct_collab_ratio", push_run((0.1, 0.0), (-5.0, 0.0))) == pytest.approx(0.0)
    assert m("ct_collab_ratio", push_run((0.1, 0.1), (5.0, 0.5))) == pytest.approx(100.0)  # 39°
    assert m("ct_collab_ratio", push_run((0.0, 0.1), (5.0, 0.0))) == pytest.approx(0.0)  # 90°: not below
    assert m("ct_collab_ratio", push_run((0.005, 0.0), (5.0, 0.0))) == pytest.approx(0.0)  # too slow
    # the person never pushes more than 1 N: the ratio is not defined
    assert math.isnan(m("ct_collab_ratio", push_run((0.1, 0.0), (0.5, 0.5))))


def test_collab_ratio_counts_only_pushing_ticks_in_the_trial():
    run = push_run((0.1, 0.0), (5.0, 0.0))
    w = run.world["human/wrench"].values.copy()
    s = T / S
    w[(s >= 1.0) & (s < 2.0), 0] *= -1  # a second of pushing against the motion
    w[(s >= 2.0) & (s < 2.5), :2] = 0.0  # half a second of no push at all: not counted
    w[s < 0.5, 0] = -5.0  # before the trial: not counted
    wrench = Stream("human/wrench", T, w, WRENCH_COLUMNS)
    world = run.world.replace(streams={**run.world.streams, "human/wrench": wrench})
    # trial 0.5 s .. 3.5 s: 150 ticks, of which 25 do not push, 50 push against, 75 along
    assert collab_ratio(world) == pytest.approx(100.0 * 75 / 125)
    # in open loop the demonstrator moved the object: not applicable
    assert math.isnan(m("ct_collab_ratio", push_run((0.1, 0.0), (5.0, 0.0), mode="open")))


def test_generic_effort_and_time_metrics_read_a_cotransport_world():
    run = push_run((0.1, 0.0), (3.0, 4.0))
    assert m("human_force", run) == pytest.approx(5.0)  # ‖(3, 4)‖, fz left out
    assert m("task_completion_time", run) == pytest.approx(3.0)


def test_registered_with_units_directions_and_rows():
    ms = metrics("cotransport")
    assert set(ms) == {
        "ct_position_error",
        "ct_position_error_sd",
        "ct_position_error_range",
        "ct_cumulative_error_slope",
        "ct_collab_ratio",
    }
    assert ms["ct_collab_ratio"].direction == "higher is better" and ms["ct_collab_ratio"].unit == "%"
    assert all(
        ms[n].lower_is_better and ms[n].unit == "m" for n in ("ct_position_error", "ct_position_error_sd")
    )
    rows = evaluate(push_run((0.1, 0.0), (5.0, 0.0)), ["ct_collab_ratio"])
    assert rows[0]["value"] == pytest.approx(100.0) and rows[0]["unit"] == "%"


def test_intent_metrics_are_not_applicable_to_spot_targets():
    # co-transport's ``target`` events name a spot (index, x, y), not an object: no true goal
    run = push_run((0.1, 0.0), (5.0, 0.0))
    world = run.world.replace(
        events=(*run.world.events, Event(S, "target", {"index": 0, "x": 0.1, "y": 0.2}))
    )
    spot = Run(run.config, run.outputs, world)
    assert all(math.isnan(m(name, spot)) for name in metrics("intent"))
