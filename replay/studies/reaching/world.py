"""The reaching world in closed loop: objects on a table, a hand moved by the person, an end
effector moved by the commanded twist; whoever comes within ``GRASP_RADIUS`` of an object first
takes it (m, world frame)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from replay.log import EPOCH_NS, POSE_COLUMNS, POSE_UNITS, Event
from replay.pipelines.base import Command, Context, Observation

from .human import DEFAULT_OBJECTS, GRASP_RADIUS, HAND_REST, ROBOT_HOME, HandTarget


@dataclass(frozen=True)
class WorldState:
    """A copyable value: time, hand and end-effector positions (m), objects still on the table."""

    t_ns: int
    hand: tuple[float, float, float]
    ee: tuple[float, float, float]
    remaining: tuple[str, ...]
    taken_by: tuple[tuple[str, str], ...] = ()  # (object, "human" | "robot")
    events: tuple[Event, ...] = ()


class ReachingWorld:
    """Objects on a table, a hand moved by the human model, an end effector moved by the twist."""

    columns = {
        "hand/pose": (POSE_COLUMNS, POSE_UNITS, "world"),
        "robot/ee_pose": (POSE_COLUMNS, POSE_UNITS, "world"),
    }

    def __init__(self, objects: dict | None = None, noise_m: float = 0.0) -> None:
        self.objects = dict(objects or DEFAULT_OBJECTS)
        self.noise_m = noise_m

    def reset(self, ctx: Context) -> WorldState:
        self.rng = ctx.rng
        return WorldState(EPOCH_NS, HAND_REST, ROBOT_HOME, tuple(sorted(self.objects)))

    def observe(self, state: WorldState) -> Observation:
        q = [0.0, 0.0, 0.0, 1.0]
        hand = np.array([*state.hand, *q])
        if self.noise_m:
            hand[:3] += self.rng.normal(0, self.noise_m, 3)
        values = {"hand/pose": hand, "robot/ee_pose": np.array([*state.ee, *q])}
        return Observation(state.t_ns, values, {k: state.t_ns for k in values})

    def step(self, state: WorldState, command: Command, human: HandTarget, dt_ns: int) -> WorldState:
        ee = np.array(state.ee) + command.twist[:3] * (dt_ns / 1e9)
        hand = np.asarray(human.position, dtype=float)
        remaining, taken, events = list(state.remaining), list(state.taken_by), list(state.events)
        t = state.t_ns + dt_ns
        for who, p in (("robot", ee), ("human", hand)):  # the robot's grasp is checked first
            for oid in list(remaining):
                if np.linalg.norm(p - np.array(self.objects[oid])) < GRASP_RADIUS:
                    remaining.remove(oid)
                    taken.append((oid, who))
                    events.append(Event(t, "taken", {"object": oid, "by": who}))
        return replace(
            state,
            t_ns=t,
            hand=tuple(hand),
            ee=tuple(ee),
            remaining=tuple(remaining),
            taken_by=tuple(taken),
            events=tuple(events),
        )

    def done(self, state: WorldState) -> bool:
        return any(who == "human" for _, who in state.taken_by) or not state.remaining

    def events(self, state: WorldState) -> tuple[Event, ...]:
        return state.events
