"""A controller of one's own for the reaching logs: the robot heads for the object the hand is nearest.

    replay run fixtures/reaching/reaching-p01-t001.mcap -p examples/single_file/my_controller.py:make \
        -P gain=0.2 --out out/run-mine

(docs/extending.md walks through it.)
"""

import numpy as np

from replay.pipelines import Command, Intent, Pipeline


class NearestObject:
    """Intent: a softmax over the objects of minus their distance (m) to the hand, over ``scale``."""

    def __init__(self, scale=0.05):
        self.scale = scale

    def reset(self, ctx):
        self.goals = tuple(ctx.scenario["objects"])  # object id -> (x, y, z) m, world frame
        self.xyz = np.array([ctx.scenario["objects"][g][:3] for g in self.goals])

    def update(self, t_ns, obs):
        hand = obs.get("hand/pose")  # x y z qx qy qz qw, or None before the first sample
        if hand is None:
            return Intent(self.goals)
        score = -np.linalg.norm(self.xyz - hand[:3], axis=1) / self.scale
        p = np.exp(score - score.max())
        return Intent(self.goals, p / p.sum())


class GoToGoal:
    """A proportional law: twist = gain * (goal - end effector), capped at ``max_speed`` (m/s)."""

    def __init__(self, gain=1.0, max_speed=0.3):
        self.gain, self.max_speed = gain, max_speed

    def reset(self, ctx):
        self.objects = ctx.scenario["objects"]
        self.home = np.array(ctx.scenario.get("robot_home", (0.0, 0.45, 0.15)))

    def command(self, t_ns, obs, intent):
        if intent.goal is None:
            return Command(mode="wait")
        ee = obs.get("robot/ee_pose")  # absent in a recorded log: the robot is taken to be at home
        ee = self.home if ee is None else ee[:3]
        target = np.array(self.objects[intent.goal][:3], dtype=float)
        v = self.gain * (target - ee)
        speed = np.linalg.norm(v)
        if speed > self.max_speed:
            v = v * (self.max_speed / speed)
        return Command(np.concatenate([v, np.zeros(3)]), target, intent.goal, "reach")


def make(gain=1.0, scale=0.05, max_speed=0.3):
    """The pipeline: nearest-object intent, proportional controller (``-P gain=0.2``)."""
    return Pipeline(
        "my-controller",
        NearestObject(scale),
        GoToGoal(gain, max_speed),
        inputs=("hand/pose", "robot/ee_pose"),
        params={"gain": gain, "scale": scale, "max_speed": max_speed},
    )
