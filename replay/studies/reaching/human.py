"""The reaching person: the population's styles, a trial's plan, and the closed-loop person.

Each synthetic participant draws their own reach duration, curvature, noise and changes of mind
from the participant seed (:func:`participant_style`), so trials of one person look alike. Positions
in m, world frame (origin at the table centre, x along the edge, y toward the robot, z up).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from replay.motion import reach_path
from replay.pipelines.base import Context, Observation

DEFAULT_OBJECTS = {"A": (-0.2, 0.0, 0.05), "B": (0.0, 0.0, 0.05), "C": (0.2, 0.0, 0.05)}
HAND_REST = (0.0, -0.35, 0.05)
ROBOT_HOME = (0.0, 0.45, 0.15)
GRASP_RADIUS = 0.02  # m: an object is taken when a hand or gripper comes this close
YIELD_M = 0.08  # m: the person turns to another object when the robot comes this close to theirs
#: the simulated partner's knobs (multipliers of the population's values), for a study's sensitivity grid
PARTNER = {
    "speed": "reach speed, a multiplier of the participant's drawn reach duration (0.7-1.3 s) inverted",
    "yield_distance": f"how near the robot may come to the object before the person turns ({YIELD_M} m x)",
}


def partner_knobs(partner: dict | None) -> dict[str, float]:
    """The knobs with their defaults filled in; an unknown knob is a ValueError naming the known ones."""
    given = dict(partner or {})
    unknown = sorted(set(given) - set(PARTNER))
    if unknown:
        raise ValueError(f"reaching has no partner knob {unknown[0]!r} (its knobs: {', '.join(PARTNER)})")
    return {k: float(given.get(k, 1.0)) for k in PARTNER}


@dataclass(frozen=True)
class Style:
    """How one synthetic participant reaches."""

    duration_s: float  # of one reach
    curvature: float  # m, lateral bow at mid-reach
    noise_m: float  # position noise (std, m)
    p_change: float  # probability of a change of mind in a trial


def participant_style(participant: int, seed: int = 0, speed: float = 1.0) -> Style:
    """The participant's style; ``speed`` (a partner knob) divides the drawn reach duration."""
    rng = np.random.default_rng([seed, participant, 0xBEEF])
    return Style(
        duration_s=float(rng.uniform(0.7, 1.3)) / speed,
        curvature=float(rng.uniform(-0.05, 0.05)),
        noise_m=float(rng.uniform(0.0005, 0.002)),
        p_change=float(rng.uniform(0.1, 0.4)),
    )


@dataclass(frozen=True)
class TrialPlan:
    target: str
    changed_to: str | None
    change_at_s: float
    start_s: float


def plan_trial(rng: np.random.Generator, style: Style, objects: dict) -> TrialPlan:
    ids = sorted(objects)
    target = ids[int(rng.integers(len(ids)))]
    changed = None
    if rng.random() < style.p_change and len(ids) > 1:
        others = [i for i in ids if i != target]
        changed = others[int(rng.integers(len(others)))]
    return TrialPlan(
        target, changed, float(rng.uniform(0.3, 0.6)) * style.duration_s, float(rng.uniform(0.3, 0.6))
    )


@dataclass(frozen=True)
class HandTarget:
    """The human's action: where the hand is at this tick (m, world frame)."""

    position: np.ndarray
    target: str | None


@dataclass
class ReachingHuman:
    """Reaches for a chosen object; turns to another when the robot gets within ``yield_m`` of it first."""

    participant: int = 1
    seed: int = 0
    yield_m: float = YIELD_M
    objects: dict = field(default_factory=lambda: dict(DEFAULT_OBJECTS))
    speed: float = 1.0  # the partner knob: a multiplier of the reach speed
    #: a fitted style instead of the participant's drawn one (a hand-over's person)
    style_given: Style | None = None
    #: a hand-over's reach in progress: target, the position it started from (m), its start (s)
    #: (target None: the person chooses, as in a closed loop's start)
    resume: tuple[str | None, tuple[float, float, float], float] | None = None

    def reset(self, ctx: Context) -> None:
        self.style = self.style_given or participant_style(self.participant, self.seed, self.speed)
        self.rng = ctx.rng
        if self.resume is not None:
            target, start, self.t_start = self.resume
            self.target = target or sorted(self.objects)[int(self.rng.integers(len(self.objects)))]
            self.start_pos = np.array(start, dtype=float)
        else:
            self.target = sorted(self.objects)[int(self.rng.integers(len(self.objects)))]
            self.start_pos = np.array(HAND_REST)
            self.t_start = None
        self.pos = self.start_pos.copy()

    def act(self, t_ns: int, obs: Observation) -> HandTarget:
        t = t_ns / 1e9
        if self.t_start is None:
            self.t_start = t + 0.3
        ee = obs.get("robot/ee_pose")
        goal = np.array(self.objects[self.target])
        if ee is not None and np.linalg.norm(ee[:3] - goal) < self.yield_m:
            others = [o for o in sorted(self.objects) if o != self.target]
            if others:  # the robot is about to take it: re-plan from where the hand is
                self.target = min(others, key=lambda o: np.linalg.norm(np.array(self.objects[o]) - self.pos))
                self.start_pos, self.t_start = self.pos.copy(), t
                goal = np.array(self.objects[self.target])
        self.pos = reach_path(
            np.array([t]), self.start_pos, goal, self.t_start, self.style.duration_s, self.style.curvature
        )[0]
        return HandTarget(self.pos.copy(), self.target)
