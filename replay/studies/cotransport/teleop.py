"""The demonstrator: a teleoperator driving the robot, with its own intent and latency.

In the study the demonstrations were made by a person teleoperating the robot while the
participant guided the tray; the teleoperator knows the task (which spot the tray goes to) but
sees the participant's choice, and feels the participant's push, only after a human reaction
time. This controller is that teleoperator (``Teleoperator``, the ``Controller`` protocol):

- its goal is the participant's current target (``truth/human_target``) as it was
  ``latency_s`` ago (150-250 ms, the range of human simple reaction times to a visual or haptic
  cue that issue #17 names; the demonstrations draw it per trial);
- it moves the robot's reference along its OWN minimum-jerk plan to that goal, re-planned from the
  reference's current state whenever the goal it knows changes (Hoff & Arbib 1993), at its own
  mean speed ``speed_m_s`` (0.3 m/s, assumed: inside the participants' 0.18-0.38 m/s);
- it yields to the push it feels through the wrist sensor (``robot/wrench`` fx fy), ``latency_s``
  late, by its pace along its own path: the plan's clock runs at ``1 + F_along / compliance``
  (clipped to [0, 2]), F_along the felt push along the plan's direction, so a push ahead hurries
  it and a pull back holds it (``compliance`` 10 N doubles its pace, assumed); 0 turns the
  yielding off. Its path stays its own: a push sideways only moves the tray as far as the robot's
  impedance lets it.

The robot follows ``Command.target`` by its impedance (``world.K_IMP``, ``B_IMP``), as in
closed loop, so a demonstration is exactly the closed loop with this controller. With
``latency_s = 0``, ``compliance = 0`` and the participant's own speed it is an oracle of the
participant's intent, a robot that leads well (``tests/studies/cotransport``).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from replay.pipelines.base import Command, Context, Intent, Observation

from .minjerk import evaluate, quintic

TARGET, WRENCH, POSE = "truth/human_target", "robot/wrench", "robot/ee_pose"
LATENCY_S = (0.15, 0.25)  # s: the teleoperator's reaction time, drawn per demonstration
SPEED_M_S = 0.3  # m/s: its own mean reach speed (assumed)
COMPLIANCE = 10.0  # N: the felt push along its path that doubles its pace (assumed)
MIN_DUR_S = 0.6  # s: its shortest movement (as the participants')


class Teleoperator:
    """A teleoperator's reference for the robot (see the module docstring)."""

    def __init__(self, latency_s: float = 0.2, speed_m_s: float = SPEED_M_S, compliance: float = COMPLIANCE):
        if latency_s < 0 or speed_m_s <= 0 or compliance < 0:
            raise ValueError(
                f"teleoperator: latency_s >= 0, speed_m_s > 0, compliance >= 0 "
                f"(got {latency_s}, {speed_m_s}, {compliance})"
            )
        self.latency_s, self.speed, self.compliance = float(latency_s), float(speed_m_s), float(compliance)

    def reset(self, ctx: Context) -> None:
        self.dt = ctx.dt_ns * 1e-9
        self.lag = int(round(self.latency_s / self.dt))  # ticks
        self.seen: deque[tuple[np.ndarray | None, np.ndarray]] = deque(maxlen=self.lag + 1)
        self.goal: np.ndarray | None = None
        self.coef: np.ndarray | None = None
        self.t_plan = 0.0  # s since the plan was made
        self.dur = 1.0
        self.rate = 1.0  # the plan clock's pace
        self.rest: np.ndarray | None = None  # the reference before any plan

    def command(self, t_ns: int, obs: Observation, intent: Intent) -> Command:
        v = obs.values
        pose = v.get(POSE)
        if pose is None:
            return Command()
        if self.rest is None:
            self.rest = np.asarray(pose[:3], dtype=np.float64).copy()
        tgt = v.get(TARGET)
        f = v.get(WRENCH)
        self.seen.append((None if tgt is None else np.asarray(tgt[:2], dtype=np.float64),
                          np.zeros(2) if f is None else np.asarray(f[:2], dtype=np.float64)))  # fmt: skip
        # what it saw latency_s ago (the oldest kept); nothing in its first latency_s
        known, felt = self.seen[0] if len(self.seen) > self.lag else (None, np.zeros(2))
        ref, vel = self._reference()
        if known is not None and (self.goal is None or not np.array_equal(known, self.goal)):
            # the old plan's acceleration, on the old plan's clock, before the new one replaces it
            acc = (
                np.zeros(2)
                if self.coef is None
                else evaluate(self.coef, self.dur, self.t_plan)[2] * self.rate**2
            )
            self.goal = known.copy()
            self.dur = max(MIN_DUR_S, math.hypot(*(known - ref)) / self.speed)
            self.coef, self.t_plan = quintic(ref, vel, acc, known, self.dur), 0.0
        if self.compliance > 0 and self.coef is not None:
            along = self.goal - self.coef[0]
            n = math.hypot(*along)
            push = float(felt @ along) / n if n > 1e-9 else 0.0
            self.rate = min(2.0, max(0.0, 1.0 + push / self.compliance))
        self.t_plan += self.dt * self.rate
        ref, _ = self._reference()
        return Command(target=np.array([ref[0], ref[1], self.rest[2]]))

    def _reference(self) -> tuple[np.ndarray, np.ndarray]:
        """The reference now: its plan's point and its velocity (m, m/s, the pace included)."""
        assert self.rest is not None
        if self.coef is None:
            return self.rest[:2].copy(), np.zeros(2)
        p, vp, _ = evaluate(self.coef, self.dur, self.t_plan)
        return p, vp * self.rate
