"""The co-manipulation world (issue #5): the box, the sensors, the display, the ground truth.

World. The box (30 x 25 x 10 cm, 2.5 kg) moves in the horizontal plane at a fixed height;
the robot holds it rigidly through its wrist F/T sensor, so the box moves as the robot's
velocity servo makes it: at each control tick (every 8 ms from the trial's start) the servo
ramps the box's velocity linearly from where it is to the commanded twist over one control
period (constant acceleration within the period; the robot's admittance,
``replay.pipelines.admittance``, turns forces into that twist). The box's long side lies along
x with the human's handle at +15 cm and the robot's at -15 cm, both 5 cm above the centre; its
orientation is held. ``WorldState`` is a value (a NamedTuple): copy it to branch a run.

Sensors (``observe``), world frame, torques about the box centre, each with a per-trial
offset (after taring) and white noise (``FORCE_NOISE_N``, ``TORQUE_NOISE_NM``) from the trial's
generator:

- ``human/wrench``: the handle sensor, the wrench the human applies (``tau = r x f`` with the
  handle's lever arm ``r``, plus the human's wrist yaw torque);
- ``robot/wrench``: the robot's wrist sensor, the wrench the box exerts on the robot through
  the grasp. Newton for the box, ``m a = F_H + F_(robot on box)``, gives the reading
  ``F_H - m a``: the human's push transmitted through the box less the box's inertia (the
  robot's payload setting compensates the box's weight, so its z reads the human's lift
  share). The box does not rotate, so the torque about its centre of the wrench on the robot
  is the human's. The robot's own active force (its admittance's attractive field) is not a
  force anyone measures: it is the pipeline's ``command/wrench``.

``object/pose`` and ``object/twist`` are exact (the robot's kinematics). ``task/target`` is
the displayed target (x y z and its index in the sorted location names, -1 for none);
``truth/pattern`` the ground truth (index into PATTERNS, -1 before the human has a target).

Display rules (``step``). A sub-task shows its targets in order; a target that is not the last
vanishes when the box is within 10 cm of it (30 cm when the next one is an intermediate
target ``X_1``) and the next appears; the sub-task ends after 3 s inside the last target's
parking zone (5 cm), and the next sub-task's first target appears. The trial ends after the
last sub-task, or at the time limit. Events: ``trial_start``, ``target_shown`` and
``target_vanished`` (data: target, subtask, x, y in m, radius_m of the parking zone),
``parking_entered``, ``parking_left``, ``subtask_end``, ``trial_end`` (data: reason).

Ground truth (``pattern_truth``), from the human model's state and the robot's command:
WH when the robot has no target (it follows) or the two targets agree (within ``AGREE_M``);
otherwise CP while the box is inside the parking zone of the human's target (``PARK_M``: the
human parks and holds the box against a robot that wants to go on; at rest the two forces
cancel, whatever the robot's direction); when the targets lie in the same direction, seen
from where the box was when the human adopted its target (angle below 20 degrees, both at
least ``NEAR_M`` away from there): CP once the box is within ``NEAR_M`` of the nearer one
along that line (the braking phase, and beyond) and WH before; CD otherwise. (A literal "CD
otherwise" for aligned targets far away would call two partners pushing the same way a
conflict, so that phase is WH.) ``step`` computes it, since it sees both the human's action and
the robot's command; it is observed at the next tick.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from replay.log import (
    EPOCH_NS,
    POSE_COLUMNS,
    POSE_UNITS,
    TWIST_COLUMNS,
    TWIST_UNITS,
    WRENCH_COLUMNS,
    WRENCH_UNITS,
    Event,
    Segment,
)
from replay.pipelines.base import Command, Context, Observation

from .human import HumanAction
from .layout import PATTERNS, Layout, Scenario

CONTROL_HZ = 125.0
MAX_S = 91.0  # s: a closed loop's bound, past the longest time limit (the world ends trials itself)
CONTROL_DT_NS = 8_000_000
PHYSICS_DT_NS = 1_000_000  # synthesize's sub-step (the F/T sensors' 1 kHz)
FORCE_NOISE_N = 0.1  # F/T sensor noise std (N)
TORQUE_NOISE_NM = 0.005  # (N·m)
FORCE_OFFSET_N = 0.1  # std of the per-trial offset left after taring (N)
TORQUE_OFFSET_NM = 0.003
AGREE_M = 0.08  # the two targets agree this close (m)
NEAR_M = 0.10  # the braking phase: this close to the nearer target (m)
PARK_M = 0.05  # the human parks: this close to its target (m, the parking zone's radius)
ALIGNED_COS = math.cos(math.radians(20.0))
TRUTH_NONE = -1
WORKSPACE_MARGIN_M = 0.05  # the robot stops the box this far outside its workspace rectangle

TARGET_COLUMNS = (("x", "y", "z", "id"), ("m", "m", "m", "index"), "world")
COLUMNS = {
    "human/wrench": (WRENCH_COLUMNS, WRENCH_UNITS, "world"),
    "robot/wrench": (WRENCH_COLUMNS, WRENCH_UNITS, "world"),
    "object/pose": (POSE_COLUMNS, POSE_UNITS, "world"),
    "object/twist": (TWIST_COLUMNS, TWIST_UNITS, "world"),
    "task/target": TARGET_COLUMNS,
    "truth/pattern": (("pattern",), ("index",), ""),
}


def pattern_truth(
    hx: float, hy: float, ox: float, oy: float, rx: float, ry: float, x: float, y: float
) -> int:
    """Ground truth for a human target (hx, hy) adopted at (ox, oy), a robot target (rx, ry)
    (NaN: none) and the box at (x, y); see the module text."""
    if rx != rx:  # NaN: the robot has no target of its own
        return 0
    if math.hypot(hx - rx, hy - ry) <= AGREE_M:
        return 0
    if math.hypot(x - hx, y - hy) <= PARK_M:  # the human parks, the robot wants to go on
        return 2
    hdx, hdy, rdx, rdy = hx - ox, hy - oy, rx - ox, ry - oy
    dh, dr = math.hypot(hdx, hdy), math.hypot(rdx, rdy)
    if min(dh, dr) >= NEAR_M and (hdx * rdx + hdy * rdy) >= ALIGNED_COS * dh * dr:
        ux, uy, near = (hdx / dh, hdy / dh, dh) if dh <= dr else (rdx / dr, rdy / dr, dr)
        along = (x - ox) * ux + (y - oy) * uy
        return 2 if along >= near - NEAR_M else 0
    return 1


def truth_segments(t_ns: np.ndarray, pattern: np.ndarray, dt_ns: int = CONTROL_DT_NS) -> list[Segment]:
    """Ground-truth segments (annotator "ground-truth") from a per-tick pattern series: one
    segment per run of equal patterns, ending where the next begins (-1 runs are left out)."""
    t_ns = np.asarray(t_ns, dtype=np.int64)
    idx = np.asarray(pattern).reshape(-1).astype(np.int64)
    if not len(idx):
        return []
    starts = np.flatnonzero(np.diff(idx, prepend=idx[0] - 1) != 0)
    ends = np.append(t_ns[starts[1:]], t_ns[-1] + dt_ns)
    return [
        Segment(int(t_ns[s]), int(e), PATTERNS[idx[s]], "ground-truth")
        for s, e in zip(starts, ends, strict=True)
        if idx[s] >= 0
    ]


class WorldState(NamedTuple):
    """A copyable value: time, the box (m, m/s), the applied forces, the display's progress."""

    t_ns: int
    x: float
    y: float
    vx: float  # the box's velocity (m/s)
    vy: float
    fh: tuple[float, float, float, float]  # the human's fx fy fz (N) and wrist tz (N·m)
    fr: tuple[float, float]  # the robot's active F_R as commanded (N; not sensed, kept for views)
    subtask: int
    shown: int  # index of the displayed target within the sub-task
    zone_since_ns: int  # when the box entered the final parking zone, -1 outside
    truth: int
    finished: bool
    events: tuple[Event, ...] = ()
    ax: float = 0.0  # the box's acceleration over the current control period (m/s^2)
    ay: float = 0.0


class ComanipWorld:
    """The co-manipulation task in closed loop (the engine's ``World`` protocol)."""

    columns = COLUMNS

    def __init__(self, layout: Layout, scenario: Scenario, t0_ns: int | None = None) -> None:
        # t0_ns: the trial's start (ns; the control ticks count from it): a hand-over's log's first
        # sample; None: ``EPOCH_NS``, where ``synthesize`` and a closed loop start
        self.layout, self.scenario = layout, scenario
        self.t0_ns = t0_ns
        locs = layout.locations[scenario.phase]
        self.names = tuple(sorted(locs))
        self.xyz = [tuple(float(c) for c in locs[n]) for n in self.names]
        self.start = locs["S"]
        self.subtasks = [[self.names.index(n) for n in st] for st in scenario.subtasks]
        # the radius at which each displayed target vanishes (None: it is the sub-task's last)
        self.switch = [
            [layout.switch_radius(st[i + 1]) if i + 1 < len(st) else None for i in range(len(st))]
            for st in scenario.subtasks
        ]
        self.time_limit_ns = int(layout.time_limit_s[scenario.phase] * 1e9)
        self.hold_ns = int(round(layout.hold_s * 1e9))
        x0, x1, y0, y1 = layout.workspace
        m = WORKSPACE_MARGIN_M
        self.limits = (x0 - m, x1 + m, y0 - m, y1 + m)
        h, lh = layout.handle_offset_m, layout.handle_height_m
        self.lever_h = (h, 0.0, lh)  # the handles relative to the centre (m, the box's yaw is 0)
        self.lever_r = (-h, 0.0, lh)
        self.z = layout.z_m
        self.mass = layout.box_mass_kg

    # -- the protocol ---------------------------------------------------------------------

    def reset(self, ctx: Context) -> WorldState:
        # this trial's own generator: the run's generator mixed with the trial and participant,
        # so two trials of one scenario under one run seed (Ts trials t and t + 5) differ
        meta = ctx.metadata or {}
        base = int(ctx.rng.integers(2**62))
        self.rng = np.random.default_rng(
            [base, int(meta.get("trial", 0)), int(meta.get("participant", 0)), 3]
        )
        sig = [FORCE_OFFSET_N] * 3 + [TORQUE_OFFSET_NM] * 3
        self.offset = (self.rng.standard_normal(12) * np.array(sig * 2)).tolist()
        self._sigma = np.array(([FORCE_NOISE_N] * 3 + [TORQUE_NOISE_NM] * 3) * 2)
        self._noise: list[list[float]] = []
        self._k = 0
        self.t0 = EPOCH_NS if self.t0_ns is None else int(self.t0_ns)
        first = self.subtasks[0][0]
        ev = (
            Event(self.t0, "trial_start", {"scenario_id": self.scenario.id}),
            Event(self.t0, "target_shown", self._data(first, 0)),
        )
        return WorldState(
            self.t0, self.start[0], self.start[1], 0.0, 0.0, (0.0, 0.0, 0.0, 0.0), (0.0, 0.0), 0, 0, -1,
            TRUTH_NONE, False, ev,
        )  # fmt: skip

    def sense(self, s: WorldState) -> tuple[list[float], list[float]]:
        """The two F/T sensors' readings (fx fy fz tx ty tz each), with noise and offsets."""
        if self._k >= len(self._noise):
            self._noise = (self.rng.standard_normal((256, 12)) * self._sigma).tolist()
            self._k = 0
        w = self._noise[self._k]
        self._k += 1
        o = self.offset
        fx, fy, fz, tzw = s.fh
        rx, ry, rz = self.lever_h
        human = [
            fx + o[0] + w[0],
            fy + o[1] + w[1],
            fz + o[2] + w[2],
            ry * fz - rz * fy + o[3] + w[3],
            rz * fx - rx * fz + o[4] + w[4],
            rx * fy - ry * fx + tzw + o[5] + w[5],
        ]
        # the wrist sensor: the box on the robot, F_H - m a (weight compensated); torque about
        # the centre equal to the human's (the box does not rotate)
        m = self.mass
        robot = [
            fx - m * s.ax + o[6] + w[6],
            fy - m * s.ay + o[7] + w[7],
            fz + o[8] + w[8],
            human[3] - o[3] - w[3] + o[9] + w[9],
            human[4] - o[4] - w[4] + o[10] + w[10],
            human[5] - o[5] - w[5] + o[11] + w[11],
        ]
        return human, robot

    def shown_target(self, s: WorldState) -> int:
        if s.finished:
            return -1
        return self.subtasks[s.subtask][s.shown]

    def observation(self, s: WorldState, human: list[float], robot: list[float]) -> Observation:
        shown = self.shown_target(s)
        tgt = [*self.xyz[shown], float(shown)] if shown >= 0 else [math.nan] * 3 + [-1.0]
        # one array for every stream, each stream's values a view of it (numpy's cost is per array)
        row = np.array(
            human + robot + [s.x, s.y, self.z, 0.0, 0.0, 0.0, 1.0, s.vx, s.vy, 0.0, 0.0, 0.0, 0.0]
            + tgt + [float(s.truth)]
        )  # fmt: skip
        values = {
            "human/wrench": row[0:6],
            "object/pose": row[12:19],
            "object/twist": row[19:25],
            "robot/wrench": row[6:12],
            "task/target": row[25:29],
            "truth/pattern": row[29:30],
        }
        t = s.t_ns
        return Observation(t, values, dict.fromkeys(values, t))

    def observe(self, state: WorldState) -> Observation:
        return self.observation(state, *self.sense(state))

    def step(self, s: WorldState, command: Command, human: HumanAction, dt_ns: int) -> WorldState:
        tw, tg, wr = command.twist, command.target, command.wrench
        dt = dt_ns * 1e-9
        vx, vy, ax, ay = s.vx, s.vy, s.ax, s.ay
        period = CONTROL_DT_NS * 1e-9
        if (s.t_ns - self.t0) % CONTROL_DT_NS == 0:  # a control tick: the servo's new ramp
            ax, ay = (float(tw[0]) - vx) / period, (float(tw[1]) - vy) / period
        x = s.x + vx * dt + 0.5 * ax * dt * dt
        y = s.y + vy * dt + 0.5 * ay * dt * dt
        vx, vy = vx + ax * dt, vy + ay * dt
        x0, x1, y0, y1 = self.limits
        if not x0 <= x <= x1:  # the robot stops at its workspace limit
            x, vx, ax = min(x1, max(x0, x)), 0.0, 0.0
        if not y0 <= y <= y1:
            y, vy, ay = min(y1, max(y0, y)), 0.0, 0.0
        t = s.t_ns + dt_ns
        if human.target >= 0:
            hx, hy = self.xyz[human.target][0], self.xyz[human.target][1]
            truth = pattern_truth(hx, hy, human.origin_x, human.origin_y, float(tg[0]), float(tg[1]), x, y)
        else:
            truth = TRUTH_NONE
        subtask, shown, since, finished, events = s.subtask, s.shown, s.zone_since_ns, s.finished, s.events
        if not finished:
            cur = self.subtasks[subtask]
            tx, ty = self.xyz[cur[shown]][0], self.xyz[cur[shown]][1]
            d = math.hypot(x - tx, y - ty)
            radius = self.switch[subtask][shown]
            if radius is not None:
                if d < radius:
                    events = events + self._switch(t, subtask, cur[shown], cur[shown + 1])
                    shown += 1
            elif d <= self.layout.parking_radius_m:
                if since < 0:
                    since = t
                    events = events + (Event(t, "parking_entered", self._data(cur[shown], subtask)),)
                elif t - since >= self.hold_ns:
                    events = events + (
                        Event(t, "subtask_end", self._data(cur[shown], subtask)),
                        Event(t, "target_vanished", self._data(cur[shown], subtask)),
                    )
                    since = -1
                    if subtask + 1 < len(self.subtasks):
                        subtask, shown = subtask + 1, 0
                        first = self.subtasks[subtask][0]
                        events = events + (Event(t, "target_shown", self._data(first, subtask)),)
                    else:
                        finished = True
                        events = events + (Event(t, "trial_end", {"reason": "done"}),)
            elif since >= 0:
                since = -1
                events = events + (Event(t, "parking_left", self._data(cur[shown], subtask)),)
            if not finished and t - self.t0 >= self.time_limit_ns:
                finished = True
                events = events + (Event(t, "trial_end", {"reason": "time_limit"}),)
        return WorldState(
            t, x, y, vx, vy, (human.fx, human.fy, human.fz, human.tz), (float(wr[0]), float(wr[1])),
            subtask, shown, since, truth, finished, events, ax, ay,
        )  # fmt: skip

    def done(self, state: WorldState) -> bool:
        return state.finished

    def events(self, state: WorldState) -> tuple[Event, ...]:
        return state.events

    # -- helpers ----------------------------------------------------------------------------

    def _data(self, target: int, subtask: int) -> dict[str, Any]:
        x, y, _ = self.xyz[target]
        return {
            "target": self.names[target],
            "subtask": subtask,
            "x": x,
            "y": y,
            "radius_m": self.layout.parking_radius_m,
        }

    def _switch(self, t: int, subtask: int, old: int, new: int) -> tuple[Event, ...]:
        return (
            Event(t, "target_vanished", self._data(old, subtask)),
            Event(t, "target_shown", self._data(new, subtask)),
        )
