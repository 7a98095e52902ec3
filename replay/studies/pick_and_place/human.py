"""The pick-and-place study's synthetic participant: which object next, how the hand moves.

A participant draws, from the participant seed, a reach duration, a probability of changing
their mind mid-reach, grasp and place durations, and a choice rule (left to right, right to left,
nearest first, or at random; a quarter of the choices are random whatever the rule). Each
movement's duration varies by ±15 %. Reaches and carries are minimum-jerk movements (Flash & Hogan
1985); a change of mind starts a new minimum-jerk reach from where the hand is. When the robot
takes the object the hand is going for, the person turns to another one. A trial's own choices
come from a generator seeded with (seed, participant, trial).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from replay.motion import min_jerk
from replay.pipelines.base import Context, Observation

PHASES = ("wait", "reach", "grasp", "carry", "place", "return")
RULES = ("left-first", "right-first", "nearest-first", "random")
PRESENT_M = 0.03
P_OFF_RULE = 0.25  # chance that a choice ignores the participant's rule


@dataclass(frozen=True)
class Style:
    reach_s: float
    p_change: float
    grasp_s: float
    place_s: float
    rule: str


def participant_style(participant: int, seed: int = 0) -> Style:
    rng = np.random.default_rng([seed, participant, 0xACE])
    return Style(
        reach_s=float(rng.uniform(0.8, 1.2)),
        p_change=float(rng.uniform(0.05, 0.3)),
        grasp_s=float(rng.uniform(0.3, 0.5)),
        place_s=float(rng.uniform(0.3, 0.5)),
        rule=RULES[int(rng.integers(len(RULES)))],
    )


@dataclass(frozen=True)
class HandAction:
    """Where the hand is (m, world frame), what it is going for (object id or ""), its phase."""

    position: np.ndarray
    target: str
    phase: str


class PickAndPlaceHuman:
    """Picks the objects one after another and places them in the container."""

    def __init__(
        self,
        participant: int,
        trial: int,
        seed: int,
        objects: dict,
        container: tuple,
        rest: tuple,
    ) -> None:
        self.participant, self.trial, self.seed = participant, trial, seed
        self.objects = {k: np.asarray(v, dtype=float) for k, v in sorted(objects.items())}
        self.container = np.asarray(container, dtype=float) + np.array([0.0, 0.0, 0.05])
        self.rest = np.asarray(rest, dtype=float)

    def reset(self, ctx: Context) -> None:
        self.style = participant_style(self.participant, self.seed)
        self.rng = np.random.default_rng([self.seed, self.participant, self.trial])
        self.pos = self.rest.copy()
        self.phase, self.target = "wait", ""
        self.t0 = None
        self.start_delay = float(self.rng.uniform(0.3, 0.6))
        self.move: tuple[np.ndarray, np.ndarray, float, float] | None = None  # start, goal, t0, T
        self.change_at: float | None = None
        self.until = 0.0

    # -- helpers --------------------------------------------------------------------------

    def _present(self, obs: Observation) -> list[str]:
        out = []
        for k, home in self.objects.items():
            pose = obs.get(f"objects/{k}/pose")
            if pose is None or np.linalg.norm(pose[:3] - home) < PRESENT_M:
                out.append(k)
        return out

    def _choose(self, present: list[str], exclude: str = "") -> str:
        cand = [k for k in present if k != exclude]
        if not cand:
            return ""
        rule = self.style.rule
        if self.rng.random() < P_OFF_RULE:  # people do not always follow their habit
            rule = "random"
        if rule == "left-first":
            return min(cand, key=lambda k: self.objects[k][1])
        if rule == "right-first":
            return max(cand, key=lambda k: self.objects[k][1])
        if rule == "nearest-first":
            return min(cand, key=lambda k: float(np.linalg.norm(self.objects[k] - self.pos)))
        return cand[int(self.rng.integers(len(cand)))]

    def _go(self, t: float, goal: np.ndarray, duration: float) -> None:
        duration *= float(self.rng.uniform(0.85, 1.15))  # no two movements take the same time
        self.move = (self.pos.copy(), np.asarray(goal, dtype=float), t, duration)

    def _moved(self, t: float) -> float:
        start, goal, t0, dur = self.move
        s = float(min_jerk(np.array([(t - t0) / dur]))[0])
        self.pos = start + s * (goal - start)
        return (t - t0) / dur

    def _reach(self, t: float, target: str) -> None:
        self.phase, self.target = "reach", target
        self._go(t, self.objects[target], self.style.reach_s)
        self.change_at = None
        if self.rng.random() < self.style.p_change:
            self.change_at = t + float(self.rng.uniform(0.3, 0.6)) * self.style.reach_s

    def _next(self, t: float, obs: Observation) -> None:
        target = self._choose(self._present(obs))
        if target:
            self._reach(t, target)
        else:
            self.phase, self.target = "return", ""
            self._go(t, self.rest, self.style.reach_s)

    # -- the protocol ---------------------------------------------------------------------

    def act(self, t_ns: int, obs: Observation) -> HandAction:
        t = t_ns / 1e9
        if self.t0 is None:
            self.t0 = t
        present = self._present(obs)
        if self.phase == "wait" and self.move is None:
            if t - self.t0 >= self.start_delay:
                self._next(t, obs)
        elif self.phase == "reach":
            if self.target not in present:  # taken by the robot: turn to another
                self._next(t, obs)
            elif self.change_at is not None and t >= self.change_at:
                other = self._choose(present, exclude=self.target)
                self.change_at = None
                if other:
                    self.target = other
                    self._go(t, self.objects[other], 0.8 * self.style.reach_s)
            if self.phase == "reach" and self._moved(t) >= 1.0:
                self.phase, self.until = "grasp", t + self.style.grasp_s
        elif self.phase == "grasp":
            if t >= self.until:
                pose = obs.get(f"objects/{self.target}/pose")
                held = pose is not None and np.linalg.norm(pose[:3] - self.pos) < PRESENT_M
                if held:
                    self.phase = "carry"
                    self._go(t, self.container, 1.1 * self.style.reach_s)
                else:
                    self._next(t, obs)
        elif self.phase == "carry":
            if self._moved(t) >= 1.0:
                busy = obs.get("container/busy")
                if busy is not None and busy[0] > 0.5:
                    self.phase = "wait"  # the robot is placing: wait for it
                else:
                    self.phase, self.until = "place", t + self.style.place_s
        elif self.phase == "wait" and self.target:  # waiting at the container
            busy = obs.get("container/busy")
            if busy is None or busy[0] < 0.5:
                self.phase, self.until = "place", t + self.style.place_s
        elif self.phase == "place":
            if t >= self.until:
                self.target = ""
                self._next(t, obs)
        elif self.phase == "return":
            if present:
                self._next(t, obs)
            elif self._moved(t) >= 1.0:
                self.phase, self.move = "wait", (self.pos, self.pos, t, 1.0)
        return HandAction(self.pos.copy(), self.target, self.phase)
