"""The synthetic participant of the co-transport study: guides a shared tray by force.

A trial's plan (``plan_trial``, drawn from participant, trial and seed) is a start pose of the
robot's grasp point and 2 to 4 reaches, each to a goal spot in the work area (x in
[-0.3, 0.3] m, y in [-0.4, 0.4] m, world frame) with a heading; a reach may start toward a
decoy spot and switch to its goal part-way (a change of mind). The trial's target list holds
every spot in the order the person adopts them, decoys included.

The person (``CotransportHuman.act``, called at the control rate) runs the plan: it adopts a
target (event ``target``), starts a minimum-jerk movement after a reaction delay, and RE-PLANS
it every ``replan_s`` from the state the tray is in (its observed position, velocity and
acceleration) to the target with the time left of the reach (Hoff & Arbib 1993; ``minjerk``).
A change of mind (events ``change_of_mind`` and ``target``) re-plans toward the new goal with a
new duration, so the movement bends instead of stopping. It waits until the grasp point is within
``REACH_M`` of the goal and slower than ``REACH_SPEED_M_S`` (event ``reached``), dwells there,
and after the last dwell says it is done. The action carries the current plan (its start time,
duration and quintic coefficients) and the arm's impedance; the world turns it into a force at
every 1 kHz physics step (``CotransportWorld``):
``F = B_ff v_d + K_h (x_d - x) + D_h (v_d - v)``, clipped at ``force_max_n``, through a 40 ms
muscle-activation lag (``world.TAU_MUSCLE_S``), plus AR(1) tremor.

Why re-planning matters: the desired point is not a clock-driven point the tray must be dragged
to. A partner that moves the tray along the person's intent leaves little to correct at the next
re-plan, and the force falls to the feed-forward; a partner that lags leaves the remaining
distance to be covered in less time, so the re-planned velocity, and the force, rise (up to the
limit); one that holds still makes the person push at the limit (tested).

Four force styles, one per participant (1 gentle, 2 firm, 3 jerky, 4 hesitant); each person's
values are the style's centre times a factor in [0.85, 1.15] drawn from (participant, seed).
The style centres are assumptions of this simulation (no study reports them), chosen before any
policy was compared; the re-planning interval's centre, 0.14 s, lies in the 100-200 ms of
visuomotor correction latencies (Franklin & Wolpert 2011 review them). ``partner`` knobs
(``PARTNER_KNOBS``) scale them for a sensitivity grid.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import NamedTuple

import numpy as np

from replay.log import Event
from replay.pipelines.base import Context, Observation

from .minjerk import quintic

REACH_M = 0.02  # the grasp point this close to the goal ...
REACH_SPEED_M_S = 0.05  # ... and this slow: the goal is reached
AREA_X = (-0.3, 0.3)  # m, the targets' work area (world frame)
AREA_Y = (-0.4, 0.4)
MIN_HOP_M = 0.15  # successive spots at least this far apart
YAW_MAX_RAD = 0.25  # goal headings in [-YAW_MAX_RAD, YAW_MAX_RAD]
STYLES = ("gentle", "firm", "jerky", "hesitant")
REPLAN_S = 0.14  # s: the re-planning interval's centre (100-200 ms correction latencies)
MIN_LEFT_S = 0.3  # s: a re-plan never asks for less time than this (half the shortest reach)
#: the partner knobs (multipliers of the population's values, 1.0 the default) -> what they scale
PARTNER_KNOBS = {
    "replan": "the person's re-planning interval (x 0.14 s centre; 100-200 ms correction latencies, "
    "Franklin & Wolpert 2011)",
    "stiffness": "the person's arm stiffness K_h about the re-planned point (x the style's N/m; "
    "assumed style centres 120-400 N/m)",
    "speed": "the person's mean reach speed (x the style's m/s; assumed centres 0.18-0.38 m/s)",
}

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
    replan_s: float = REPLAN_S  # s: the interval between re-plans from the observed state

    def to_json(self) -> dict:
        return asdict(self)


def check_partner(partner: dict[str, float] | None) -> dict[str, float]:
    """``partner`` (knob -> multiplier) checked: known knobs, finite positive values."""
    partner = dict(partner or {})
    for k, v in partner.items():
        if k not in PARTNER_KNOBS:
            raise ValueError(
                f"unknown cotransport partner knob {k!r}; allowed: {', '.join(sorted(PARTNER_KNOBS))}"
            )
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ValueError(f"cotransport partner knob {k!r} must be a positive multiplier, not {v!r}")
    return {k: float(v) for k, v in partner.items()}


def participant_params(
    participant: int, seed: int = 0, partner: dict[str, float] | None = None
) -> HumanParams:
    """Participant ``participant`` (1..4; others cycle through the styles) drawn from the seed;
    ``partner`` scales some of them (``PARTNER_KNOBS``; {} or None: the population's values)."""
    knobs = check_partner(partner)
    style = STYLES[(participant - 1) % len(STYLES)]
    rng = np.random.default_rng([seed, participant, 0xC07A])
    f = rng.uniform(0.85, 1.15, size=15).tolist()
    k, d, b, fm, v, tr, tt, dl, dw, pc = _CENTRES[style]
    k *= knobs.get("stiffness", 1.0)
    v *= knobs.get("speed", 1.0)
    return HumanParams(
        style, k * f[0], d * f[1], b * f[2], fm * f[3], v * f[4], tr * f[5], tt * f[6], dl * f[7],
        dw * f[8], min(0.9, pc * f[9]), 5.0 * f[10], 3.0 * f[11], 0.4 * f[12],
        (0.15 if style == "jerky" else 0.04) * f[13], REPLAN_S * knobs.get("replan", 1.0) * f[14],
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
    """The person's action for one control step: its target, its current plan of the desired
    point, its arm parameters, the events it caused, and whether it is done."""

    index: int  # the current target's index in the plan's targets
    tx: float  # that target's x, y (m, world frame)
    ty: float
    t0_ns: int  # when the plan was made (its time origin)
    dur_s: float  # its duration (s): after it, the desired point rests at its goal
    coef: tuple[float, ...]  # 18 quintic coefficients, c0..c5 each for x, y (m) and heading (rad)
    params: HumanParams
    events: tuple[Event, ...]
    done: bool


def min_jerk_duration(dist_m: float, speed_m_s: float) -> float:
    """A reach's duration (s): its distance over the mean speed, at least 0.6 s."""
    return max(0.6, dist_m / speed_m_s)


def rest_coef(pose: tuple[float, float, float]) -> tuple[float, ...]:
    """The coefficients of a desired point resting at ``pose`` (x, y in m, heading in rad)."""
    return (*pose, *(0.0,) * 15)


class CotransportHuman:
    """A synthetic participant (the ``HumanModel`` protocol) running one trial's plan."""

    #: the fields of the person's running state (``reset`` sets them; ``snapshot`` copies them)
    STATE = (
        "reach", "phase", "until", "switch_ns", "index", "end_ns", "next_plan", "t0", "dur", "coef", "seen",
    )  # fmt: skip

    def __init__(self, params: HumanParams, plan: TrialPlan, resume: dict | None = None) -> None:
        """``resume``: a running state (``snapshot``) that ``reset`` starts from instead of the
        trial's start, so a person continued from a recording (``handover``) keeps its plan;
        None (the default) starts the trial afresh."""
        self.params, self.plan = params, plan
        self.replan_ns = int(round(params.replan_s * 1e9))
        self.resume = resume

    def snapshot(self) -> dict:
        """The person's running state (a copy): what ``resume`` takes."""
        return {k: (list(v) if isinstance(v, list) else v) for k, v in vars(self).items() if k in self.STATE}

    def reset(self, ctx: Context) -> None:
        self._start()
        if self.resume is not None:
            vars(self).update({k: (list(v) if isinstance(v, list) else v) for k, v in self.resume.items()})

    def _start(self) -> None:
        self.reach = 0
        self.phase = "adopt"  # adopt -> wait -> move -> dwell -> adopt ... -> done
        self.until = 0  # ns: end of the current wait or dwell
        self.switch_ns = -1  # ns: the pending change of mind, -1 for none
        self.index = -1
        self.end_ns = 0  # ns: when the current movement is meant to end
        self.next_plan = 0  # ns: the next re-plan
        self.t0, self.dur, self.coef = 0, 1.0, rest_coef(self.plan.start)
        self.seen: list[tuple[int, np.ndarray]] = []  # the last three (t_ns, x y yaw) observed

    def _state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The observed pose, velocity and acceleration (backward differences of the observed
        poses at the control rate; zero until there are enough)."""
        (t2, p2) = self.seen[-1]
        v2 = a = np.zeros(3)
        if len(self.seen) >= 2:
            t1, p1 = self.seen[-2]
            v2 = (p2 - p1) / max((t2 - t1) * 1e-9, 1e-9)
            if len(self.seen) >= 3:
                t0, p0 = self.seen[-3]
                v1 = (p1 - p0) / max((t1 - t0) * 1e-9, 1e-9)
                a = (v2 - v1) / max((t2 - t1) * 1e-9, 1e-9)
        return p2, v2, a

    def _replan(self, t: int) -> None:
        """A minimum-jerk plan from the observed state to the current target in the time left."""
        p, v, a = self._state()
        gx, gy, ga = self.plan.targets[self.index]
        dur = max((self.end_ns - t) * 1e-9, MIN_LEFT_S)
        c = quintic(p, v, a, np.array([gx, gy, ga]), dur)
        self.t0, self.dur, self.coef = t, dur, tuple(c.reshape(-1).tolist())
        self.next_plan = t + self.replan_ns

    def _go(self, t: int) -> None:
        x, y, _ = self.seen[-1][1]
        gx, gy, _ = self.plan.targets[self.index]
        self.end_ns = t + int(
            round(min_jerk_duration(math.hypot(gx - x, gy - y), self.params.speed_m_s) * 1e9)
        )
        self._replan(t)

    def _adopt(self, t: int, index: int, events: list[Event]) -> None:
        self.index = index
        x, y, _ = self.plan.targets[index]
        events.append(Event(t, "target", {"index": index, "x": x, "y": y}))

    def act(self, t_ns: int, obs: Observation) -> HumanAction:
        pose = obs.values["robot/ee_pose"]
        x, y = float(pose[0]), float(pose[1])
        yaw = 2.0 * math.atan2(float(pose[5]), float(pose[6]))
        if not self.seen or t_ns > self.seen[-1][0]:
            self.seen = [*self.seen[-2:], (t_ns, np.array([x, y, yaw]))]
        _, v, _ = self._state()
        speed = math.hypot(v[0], v[1])
        events: list[Event] = []
        plan, targets = self.plan, self.plan.targets
        if self.phase == "adopt":
            r = plan.reaches[self.reach]
            self._adopt(t_ns, r.decoy if r.decoy >= 0 else r.goal, events)
            self.phase, self.until = "wait", t_ns + int(round(r.delay_s * 1e9))
        if self.phase == "wait" and t_ns >= self.until:
            r = plan.reaches[self.reach]
            self._go(t_ns)
            self.switch_ns = t_ns + int(round(r.switch * (self.end_ns - t_ns))) if r.decoy >= 0 else -1
            self.phase = "move"
        elif self.phase == "move":
            r = plan.reaches[self.reach]
            if self.switch_ns >= 0 and t_ns >= self.switch_ns:
                events.append(Event(t_ns, "change_of_mind", {"from": r.decoy, "to": r.goal}))
                self._adopt(t_ns, r.goal, events)
                self._go(t_ns)
                self.switch_ns = -1
            else:
                if self.switch_ns < 0:
                    gx, gy, _ = targets[r.goal]
                    if math.hypot(x - gx, y - gy) < REACH_M and speed < REACH_SPEED_M_S:
                        events.append(Event(t_ns, "reached", {"index": r.goal}))
                        self.phase, self.until = "dwell", t_ns + int(round(self.params.dwell_s * 1e9))
                if self.phase == "move" and t_ns >= self.next_plan:
                    self._replan(t_ns)
        elif self.phase == "dwell" and t_ns >= self.until:
            goal = targets[plan.reaches[self.reach].goal]
            self.t0, self.dur, self.coef = t_ns, 1.0, rest_coef(goal)  # the desired point rests there
            self.reach += 1
            if self.reach < len(plan.reaches):
                r = plan.reaches[self.reach]
                self._adopt(t_ns, r.decoy if r.decoy >= 0 else r.goal, events)
                self.phase, self.until = "wait", t_ns + int(round(r.delay_s * 1e9))
            else:
                self.phase = "done"
        tx, ty, _ = targets[self.index]
        return HumanAction(
            self.index, tx, ty, self.t0, self.dur, self.coef, self.params, tuple(events),
            self.phase == "done",
        )  # fmt: skip
