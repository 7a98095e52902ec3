"""The synthetic participant of the co-transport study: guides a shared tray by force.

A trial's plan (``plan_trial``, drawn from participant, trial and seed) is a start pose of the
robot's grasp point and 2 to 4 reaches, each to a goal spot in the work area (x in
[-0.3, 0.3] m, y in [-0.4, 0.4] m, world frame) with a heading; a reach may start toward a
decoy spot and switch to its goal part-way (a change of mind). The trial's target list holds
every spot in the order the person adopts them, decoys included.

The person (``CotransportHuman.act``, called at the control rate) runs the plan: it adopts a
target (event ``target``), starts a minimum-jerk movement of its desired point after a reaction
delay, superposes a second minimum-jerk movement from the decoy to the goal at a change of
mind (Flash & Henis 1991, so the movement bends instead of stopping; events
``change_of_mind`` and ``target``), waits until the grasp point is within ``REACH_M`` of the
goal and slower than ``REACH_SPEED_M_S`` (event ``reached``), dwells there, and after the last
dwell says it is done. The action carries the desired trajectory and the arm's impedance; the
world turns it into a force at every 1 kHz physics step (``CotransportWorld``):
``F = B_ff v_d + K_h (x_d - x) + D_h (v_d - v)``, clipped at ``force_max_n``, plus AR(1) tremor.

Four force styles, one per participant (1 gentle, 2 firm, 3 jerky, 4 hesitant); each person's
values are the style's centre times a factor in [0.85, 1.15] drawn from (participant, seed).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import NamedTuple

import numpy as np

from replay.log import Event
from replay.pipelines.base import Context, Observation

REACH_M = 0.02  # the grasp point this close to the goal ...
REACH_SPEED_M_S = 0.05  # ... and this slow: the goal is reached
AREA_X = (-0.3, 0.3)  # m, the targets' work area (world frame)
AREA_Y = (-0.4, 0.4)
MIN_HOP_M = 0.15  # successive spots at least this far apart
YAW_MAX_RAD = 0.25  # goal headings in [-YAW_MAX_RAD, YAW_MAX_RAD]
STYLES = ("gentle", "firm", "jerky", "hesitant")

# style centres: K_h N/m, D_h N·s/m, B_ff N·s/m, force limit N, mean reach speed m/s, tremor N,
# tremor time constant s, reaction delay s, dwell s, change-of-mind probability
_CENTRES = {
    "gentle": (120.0, 18.0, 20.0, 18.0, 0.22, 0.3, 0.05, 0.20, 0.5, 0.30),
    "firm": (400.0, 35.0, 28.0, 45.0, 0.38, 0.5, 0.05, 0.15, 0.3, 0.30),
    "jerky": (260.0, 8.0, 25.0, 35.0, 0.32, 1.6, 0.03, 0.18, 0.4, 0.35),
    "hesitant": (150.0, 20.0, 17.0, 22.0, 0.18, 0.4, 0.06, 0.50, 0.8, 0.50),
}


@dataclass(frozen=True)
class HumanParams:
    style: str
    stiffness: float  # K_h, N/m: the arm's stiffness about the desired point
    damping: float  # D_h, N·s/m
    feedforward: float  # B_ff, N·s/m: the person's model of the robot's damping
    force_max_n: float  # the planar force limit (N)
    speed_m_s: float  # mean speed of a reach (distance / duration)
    tremor_n: float  # std of the AR(1) force tremor on fx, fy (half of it on fz), N
    tremor_tau_s: float  # its time constant (s)
    delay_s: float  # reaction delay before a reach starts (s)
    dwell_s: float  # time spent at a reached goal (s)
    p_change: float  # probability that a reach starts toward a decoy
    lift_n: float  # upward force: the person's share of holding the tray (N)
    wrist_k: float  # wrist yaw stiffness about the desired heading (N·m/rad)
    wrist_d: float  # wrist yaw damping (N·m·s/rad)
    wrist_tremor_nm: float  # yaw torque tremor std (N·m)

    def to_json(self) -> dict:
        return asdict(self)


def participant_params(participant: int, seed: int = 0) -> HumanParams:
    """Participant ``participant`` (1..4; others cycle through the styles) drawn from the seed."""
    style = STYLES[(participant - 1) % len(STYLES)]
    rng = np.random.default_rng([seed, participant, 0xC07A])
    f = rng.uniform(0.85, 1.15, size=14).tolist()
    k, d, b, fm, v, tr, tt, dl, dw, pc = _CENTRES[style]
    return HumanParams(
        style, k * f[0], d * f[1], b * f[2], fm * f[3], v * f[4], tr * f[5], tt * f[6], dl * f[7],
        dw * f[8], min(0.9, pc * f[9]), 5.0 * f[10], 3.0 * f[11], 0.4 * f[12],
        (0.15 if style == "jerky" else 0.04) * f[13],
    )  # fmt: skip


class Reach(NamedTuple):
    goal: int  # index of the goal in the plan's targets
    decoy: int  # index of the decoy the reach starts toward, -1 for none
    switch: float  # the fraction of the decoy movement after which the person switches
    delay_s: float  # this reach's reaction delay (s)


@dataclass(frozen=True)
class TrialPlan:
    start: tuple[float, float, float]  # the grasp point's start x, y (m) and heading (rad)
    targets: tuple[tuple[float, float, float], ...]  # spots x, y (m) and heading (rad)
    reaches: tuple[Reach, ...]

    def to_json(self) -> dict:
        return {
            "start": list(self.start),
            "targets": [list(t) for t in self.targets],
            "reaches": [r._asdict() for r in self.reaches],
        }


def _spot(rng: np.random.Generator, away: list[tuple[float, float]]) -> tuple[float, float]:
    for _ in range(200):  # rejection: far enough from the given points
        x, y = float(rng.uniform(*AREA_X)), float(rng.uniform(*AREA_Y))
        if all(math.hypot(x - a, y - b) >= MIN_HOP_M for a, b in away):
            return x, y
    return x, y


def plan_trial(params: HumanParams, participant: int, trial: int, seed: int = 0) -> TrialPlan:
    """A trial's plan, drawn from (participant, trial, seed) and the participant's style."""
    rng = np.random.default_rng([seed, participant, trial, 0x7A1])
    sx, sy = _spot(rng, [])
    start = (sx, sy, 0.0)
    targets: list[tuple[float, float, float]] = []
    reaches: list[Reach] = []
    here = (sx, sy)
    for _ in range(int(rng.integers(2, 5))):
        gx, gy = _spot(rng, [here])
        decoy = -1
        if rng.random() < params.p_change:
            dx, dy = _spot(rng, [here, (gx, gy)])
            targets.append((dx, dy, float(rng.uniform(-YAW_MAX_RAD, YAW_MAX_RAD))))
            decoy = len(targets) - 1
        targets.append((gx, gy, float(rng.uniform(-YAW_MAX_RAD, YAW_MAX_RAD))))
        delay = params.delay_s * float(rng.uniform(0.8, 1.25))
        reaches.append(Reach(len(targets) - 1, decoy, float(rng.uniform(0.3, 0.6)), delay))
        here = (gx, gy)
    return TrialPlan(start, tuple(targets), tuple(reaches))


class HumanAction(NamedTuple):
    """The person's action for one control step: its target, its desired trajectory (a base pose
    plus minimum-jerk parts), its arm parameters, the events it caused, and whether it is done."""

    index: int  # the current target's index in the plan's targets
    tx: float  # that target's x, y (m, world frame)
    ty: float
    base: tuple[float, float, float]  # x, y (m), heading (rad) of the desired point before parts
    parts: tuple[tuple[int, float, float, float, float], ...]  # (t0_ns, duration s, dx, dy, dyaw)
    params: HumanParams
    events: tuple[Event, ...]
    done: bool


def min_jerk_duration(dist_m: float, speed_m_s: float) -> float:
    """A reach's duration (s): its distance over the mean speed, at least 0.6 s."""
    return max(0.6, dist_m / speed_m_s)


class CotransportHuman:
    """A synthetic participant (the ``HumanModel`` protocol) running one trial's plan."""

    def __init__(self, params: HumanParams, plan: TrialPlan) -> None:
        self.params, self.plan = params, plan

    def reset(self, ctx: Context) -> None:
        self.reach = 0
        self.phase = "adopt"  # adopt -> wait -> move -> dwell -> adopt ... -> done
        self.until = 0  # ns: end of the current wait or dwell
        self.switch_ns = -1  # ns: the pending change of mind, -1 for none
        self.index = -1
        self.base = self.plan.start
        self.parts: list[tuple[int, float, float, float, float]] = []
        self.prev: tuple[int, float, float] | None = None  # (t_ns, x, y) of the last call

    def _go(self, t: int, frm: tuple[float, ...], to: tuple[float, ...]) -> float:
        dx, dy, da = to[0] - frm[0], to[1] - frm[1], to[2] - frm[2]
        dur = min_jerk_duration(math.hypot(dx, dy), self.params.speed_m_s)
        self.parts.append((t, dur, dx, dy, da))
        return dur

    def _adopt(self, t: int, index: int, events: list[Event]) -> None:
        self.index = index
        x, y, _ = self.plan.targets[index]
        events.append(Event(t, "target", {"index": index, "x": x, "y": y}))

    def act(self, t_ns: int, obs: Observation) -> HumanAction:
        pose = obs.values["robot/ee_pose"]
        x, y = float(pose[0]), float(pose[1])
        speed = 0.0
        if self.prev is not None and t_ns > self.prev[0]:
            speed = math.hypot(x - self.prev[1], y - self.prev[2]) / ((t_ns - self.prev[0]) * 1e-9)
        self.prev = (t_ns, x, y)
        events: list[Event] = []
        plan, targets = self.plan, self.plan.targets
        if self.phase == "adopt":
            r = plan.reaches[self.reach]
            self._adopt(t_ns, r.decoy if r.decoy >= 0 else r.goal, events)
            self.phase, self.until = "wait", t_ns + int(round(r.delay_s * 1e9))
        if self.phase == "wait" and t_ns >= self.until:
            r = plan.reaches[self.reach]
            dur = self._go(t_ns, self.base, targets[self.index])
            self.switch_ns = t_ns + int(round(r.switch * dur * 1e9)) if r.decoy >= 0 else -1
            self.phase = "move"
        elif self.phase == "move":
            r = plan.reaches[self.reach]
            if self.switch_ns >= 0 and t_ns >= self.switch_ns:
                events.append(Event(t_ns, "change_of_mind", {"from": r.decoy, "to": r.goal}))
                self._adopt(t_ns, r.goal, events)
                self._go(t_ns, targets[r.decoy], targets[r.goal])
                self.switch_ns = -1
            elif self.switch_ns < 0:
                gx, gy, _ = targets[r.goal]
                if math.hypot(x - gx, y - gy) < REACH_M and speed < REACH_SPEED_M_S:
                    events.append(Event(t_ns, "reached", {"index": r.goal}))
                    self.phase, self.until = "dwell", t_ns + int(round(self.params.dwell_s * 1e9))
        elif self.phase == "dwell" and t_ns >= self.until:
            self.base = targets[plan.reaches[self.reach].goal]  # the desired point rests there
            self.parts = []
            self.reach += 1
            if self.reach < len(plan.reaches):
                r = plan.reaches[self.reach]
                self._adopt(t_ns, r.decoy if r.decoy >= 0 else r.goal, events)
                self.phase, self.until = "wait", t_ns + int(round(r.delay_s * 1e9))
            else:
                self.phase = "done"
        tx, ty, _ = targets[self.index]
        return HumanAction(
            self.index, tx, ty, self.base, tuple(self.parts), self.params, tuple(events),
            self.phase == "done",
        )  # fmt: skip
