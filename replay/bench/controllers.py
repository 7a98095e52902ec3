"""The controllers the engine benchmark replays step by step, written as a user would write them.

``null_pipeline`` does nothing (it returns the same belief and command every tick): what it costs
is the engine's own overhead per tick. ``proportional_pipeline`` is a short user's controller: it
reads the person's force at each tick and commands a proportional end-effector velocity, making a
fresh ``Intent`` and ``Command`` each time, as the protocols' examples do.
"""

from __future__ import annotations

import numpy as np

from ..pipelines.base import Command, Context, Intent, Observation, Pipeline
from ..pipelines.baselines import Still

FORCE = "human/wrench"


class _NoBelief:
    def reset(self, ctx: Context) -> None:
        pass

    def update(self, t_ns: int, obs: Observation) -> Intent:
        return Intent()


class _Proportional:
    """Twist = ``gain`` (m/s per N) times the person's force in the plane, capped at ``max_speed``."""

    def __init__(self, gain: float = 0.01, max_speed: float = 0.25):
        self.gain, self.max_speed = gain, max_speed

    def reset(self, ctx: Context) -> None:
        pass

    def command(self, t_ns: int, obs: Observation, intent: Intent) -> Command:
        force = obs.get(FORCE)
        twist = np.zeros(6)
        if force is not None:
            v = self.gain * force[:2]
            speed = float(np.hypot(v[0], v[1]))
            if speed > self.max_speed:
                v = v * (self.max_speed / speed)
            twist[:2] = v
        return Command(twist=twist)


def null_pipeline() -> Pipeline:
    still = Still()  # the pipeline `still` reading the force stream
    return Pipeline("bench-null", still, still, (FORCE,))


def proportional_pipeline(gain: float = 0.01, max_speed: float = 0.25) -> Pipeline:
    return Pipeline("bench-proportional", _NoBelief(), _Proportional(gain, max_speed), (FORCE,))
