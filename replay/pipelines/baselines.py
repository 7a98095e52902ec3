"""Baseline pipelines: ``nearest-goal`` and ``complementary-goal``.

Intent (both): the human's goal is the object the hand is near and moving toward. Each
object ``i`` at distance ``d_i`` (m) from the hand, approached at ``a_i`` (m/s, the hand's
velocity along the direction to the object, estimated over ``lag_s``), scores
``-d_i / length_scale + a_i / speed_scale``; the belief is the softmax of the scores.

Controllers: ``nearest-goal`` sends the robot to the object the human is predicted to take
(to hold or hand it over); ``complementary-goal`` sends it to the nearest object the human
is not predicted to take (probability below ``free_below`` and not the most probable one).
The twist is a proportional law on the end-effector position, capped at ``max_speed``.

Every formula is written once, on arrays with a leading tick axis or without, so the
step-by-step and vectorised paths compute the same numbers operation by operation.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .base import Command, CommandBlock, Context, Intent, Observation, ObservationBlock, Pipeline
from .registry import register

HAND, ROBOT = "hand/pose", "robot/ee_pose"
DEFAULT_ROBOT_HOME = (0.0, 0.45, 0.15)  # m, world frame: the robot's side of the table


def _norm3(v: np.ndarray) -> np.ndarray:
    return np.sqrt(v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1] + v[..., 2] * v[..., 2])


# Reductions over the short goal axis are written as loops over goals: numpy's own reduce is
# slow along a short last axis, and a loop gives the same order of operations on both paths.
def _max_last(x: np.ndarray) -> np.ndarray:
    out = x[..., 0]
    for g in range(1, x.shape[-1]):
        out = np.maximum(out, x[..., g])
    return out


def _arg_best(x: np.ndarray, larger: bool) -> np.ndarray:
    """First index of the largest (or smallest) value along the last axis, like argmax/argmin."""
    idx = np.zeros(x.shape[:-1], dtype=np.int64)
    best = x[..., 0]
    for g in range(1, x.shape[-1]):
        better = x[..., g] > best if larger else x[..., g] < best
        idx = np.where(better, g, idx)
        best = np.where(better, x[..., g], best)
    return idx


def goal_belief(
    hand: np.ndarray,
    hand_lag: np.ndarray,
    lag_s: float,
    objects: np.ndarray,
    length_scale: float,
    speed_scale: float,
) -> tuple[np.ndarray, np.ndarray]:
    """(probs, approach speeds), each (..., G), from hand positions (..., 3) and objects (G, 3).

    Computed goal by goal on the coordinates (each a scalar on the step path, a contiguous
    (T,) array on the vectorised one), so both paths do the same operations in the same order.
    """
    h = [np.array(hand[..., k]) for k in range(3)]  # a contiguous copy (0-d stays 0-d)
    v = [(h[k] - hand_lag[..., k]) / lag_s for k in range(3)]
    scores, approach = [], []
    for ox, oy, oz in objects:
        dx, dy, dz = ox - h[0], oy - h[1], oz - h[2]
        d = np.maximum(np.sqrt(dx * dx + dy * dy + dz * dz), 1e-9)
        a = (v[0] * dx + v[1] * dy + v[2] * dz) / d
        approach.append(a)
        scores.append(-d / length_scale + a / speed_scale)
    top = scores[0]
    for sc in scores[1:]:
        top = np.maximum(top, sc)
    e = [np.exp(sc - top) for sc in scores]
    total = e[0]
    for x in e[1:]:
        total = total + x
    return np.stack([x / total for x in e], axis=-1), np.stack(approach, axis=-1)


def robot_target(
    probs: np.ndarray, ee: np.ndarray, objects: np.ndarray, complementary: bool, free_below: float
) -> np.ndarray:
    """Index of the object the robot heads for (..., ), -1 for none."""
    human = _arg_best(probs, larger=True)
    if not complementary:
        return human
    e = [np.array(ee[..., k]) for k in range(3)]
    best = np.full(np.shape(human), np.inf)
    idx = np.full(np.shape(human), -1, dtype=np.int64)
    for g, (ox, oy, oz) in enumerate(objects):
        dx, dy, dz = ox - e[0], oy - e[1], oz - e[2]
        dist = np.sqrt(dx * dx + dy * dy + dz * dz)
        better = (probs[..., g] < free_below) & (human != g) & (dist < best)
        idx = np.where(better, g, idx)
        best = np.where(better, dist, best)
    return idx


def p_twist(target: np.ndarray, ee: np.ndarray, gain: float, max_speed: float) -> np.ndarray:
    """Linear velocity ``gain * (target - ee)`` capped at ``max_speed`` (m/s), as a 6-D twist."""
    v = gain * (target - ee)
    speed = _norm3(v)
    scale = np.where(speed > max_speed, max_speed / np.maximum(speed, 1e-12), 1.0)
    lin = v * scale[..., None]
    return np.concatenate([lin, np.zeros_like(lin)], axis=-1)


class NearestGoalIntent:
    """Step-by-step intent model; parameters in the constructor, state after ``reset``."""

    def __init__(self, lag_s: float = 0.1, length_scale: float = 0.1, speed_scale: float = 0.2) -> None:
        self.lag_s, self.length_scale, self.speed_scale = lag_s, length_scale, speed_scale

    def reset(self, ctx: Context) -> None:
        objs = ctx.scenario.get("objects", {})
        if not objs:
            raise ValueError("the scenario names no objects (objects/<id>/pose streams or metadata)")
        self.goals = tuple(objs)
        self.objects = np.array([objs[g][:3] for g in self.goals], dtype=np.float64)
        self.lag = max(1, int(round(self.lag_s * 1e9 / ctx.dt_ns)))
        self.lag_time_s = self.lag * ctx.dt_ns / 1e9  # the lag actually used, whole ticks
        self.history: list[np.ndarray] = []

    def update(self, t_ns: int, obs: Observation) -> Intent:
        hand = obs.get(HAND)
        if hand is None:
            return Intent(self.goals)
        self.history.append(hand[:3])
        lagged = self.history[max(0, len(self.history) - 1 - self.lag)]
        probs, approach = goal_belief(
            hand[:3], lagged, self.lag_time_s, self.objects, self.length_scale, self.speed_scale
        )
        return Intent(self.goals, probs, {"approach_speed": approach})


class GoalController:
    """Head for the predicted goal (``complementary=False``) or the nearest free object."""

    def __init__(
        self, complementary: bool, gain: float = 2.0, max_speed: float = 0.3, free_below: float = 0.5
    ) -> None:
        self.complementary, self.gain, self.max_speed, self.free_below = (
            complementary,
            gain,
            max_speed,
            free_below,
        )

    def reset(self, ctx: Context) -> None:
        objs = ctx.scenario.get("objects", {})
        self.goals = tuple(objs)
        self.objects = np.array([objs[g][:3] for g in self.goals], dtype=np.float64)
        self.home = np.array(ctx.scenario.get("robot_home", DEFAULT_ROBOT_HOME), dtype=np.float64)

    def command(self, t_ns: int, obs: Observation, intent: Intent) -> Command:
        ee = obs.get(ROBOT)
        ee = self.home if ee is None else ee[:3]
        if not len(intent.probs):
            return Command()
        idx = int(robot_target(intent.probs, ee, self.objects, self.complementary, self.free_below))
        if idx < 0:
            return Command(target_id="", mode="hold")
        target = self.objects[idx]
        return Command(
            p_twist(target, ee, self.gain, self.max_speed), target.copy(), self.goals[idx], "reach"
        )


class GoalPipeline(Pipeline):
    """A baseline pipeline, with a vectorised path over all ticks that equals the step path."""

    def batch(self, block: ObservationBlock, ctx: Context) -> CommandBlock:
        it, ctl = self.intent, self.controller
        n = len(block.ticks)
        hand = block.values.get(HAND)
        g = len(it.goals)
        out = CommandBlock(
            np.full((n, g), np.nan),
            np.zeros((n, 6)),
            np.full((n, 3), np.nan),
            np.full(n, -1.0),
            debug={"approach_speed": np.full((n, g), np.nan)},
        )
        valid = np.flatnonzero(block.stamp_ns[HAND] >= 0) if hand is not None else np.empty(0, int)
        if not valid.size:
            out.debug = {}
            return out
        i0 = int(valid[0])  # from the first hand sample on, every tick holds one
        rows = slice(i0, n)
        lagged = hand[np.maximum(i0, np.arange(i0, n) - it.lag), :3]
        probs, approach = goal_belief(
            hand[rows, :3], lagged, it.lag_time_s, it.objects, it.length_scale, it.speed_scale
        )
        ee = block.values.get(ROBOT)
        ee_rows = np.broadcast_to(ctl.home, (n - i0, 3)).copy()
        if ee is not None:
            seen = block.stamp_ns[ROBOT][rows] >= 0
            ee_rows[seen] = ee[rows, :3][seen]
        idx = robot_target(probs, ee_rows, ctl.objects, ctl.complementary, ctl.free_below)
        has = (idx >= 0)[:, None]
        target = np.where(has, ctl.objects[np.maximum(idx, 0)], np.nan)
        # no target: aim at where the end effector is, which commands exactly zero velocity
        out.twist[rows] = p_twist(np.where(has, target, ee_rows), ee_rows, ctl.gain, ctl.max_speed)
        out.probs[rows], out.target[rows] = probs, target
        out.target_id[rows] = idx
        out.debug["approach_speed"][rows] = approach
        return out


def _pipeline(
    name: str,
    complementary: bool,
    lag_s: float,
    length_scale: float,
    speed_scale: float,
    gain: float,
    max_speed: float,
    free_below: float,
) -> GoalPipeline:
    params = {
        "lag_s": lag_s,
        "length_scale": length_scale,
        "speed_scale": speed_scale,
        "gain": gain,
        "max_speed": max_speed,
        "free_below": free_below,
    }
    return GoalPipeline(
        name,
        NearestGoalIntent(lag_s, length_scale, speed_scale),
        GoalController(complementary, gain, max_speed, free_below),
        params=params,  # the streams it reads: declared once, where it is registered
    )


@register(
    "nearest-goal", (HAND, ROBOT), "goal = the object the hand is near and moving toward; robot goes there"
)
def nearest_goal(
    lag_s: float = 0.1,
    length_scale: float = 0.1,
    speed_scale: float = 0.2,
    gain: float = 2.0,
    max_speed: float = 0.3,
    free_below: float = 0.5,
) -> GoalPipeline:
    return _pipeline("nearest-goal", False, lag_s, length_scale, speed_scale, gain, max_speed, free_below)


@register(
    "complementary-goal",
    (HAND, ROBOT),
    "robot heads for the nearest object the human is not predicted to take",
)
def complementary_goal(
    lag_s: float = 0.1,
    length_scale: float = 0.1,
    speed_scale: float = 0.2,
    gain: float = 2.0,
    max_speed: float = 0.3,
    free_below: float = 0.5,
) -> GoalPipeline:
    return _pipeline(
        "complementary-goal", True, lag_s, length_scale, speed_scale, gain, max_speed, free_below
    )


__all__: Sequence[str] = ["nearest_goal", "complementary_goal", "goal_belief", "robot_target", "p_twist"]


class Still:
    """No belief, and a zero command at every tick: both halves of a pipeline that does nothing."""

    def reset(self, ctx: Context) -> None:
        self.intent, self.cmd = Intent(), Command()

    def update(self, t_ns: int, obs: Observation) -> Intent:
        return self.intent

    def command(self, t_ns: int, obs: Observation, intent: Intent) -> Command:
        return self.cmd


@register(
    "still", (HAND,), "the robot holds still (zero twist, no belief): a recording's robot where it had none"
)
def still() -> Pipeline:
    part = Still()
    return Pipeline("still", part, part, (HAND,))
