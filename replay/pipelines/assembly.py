"""Assembly with precedence constraints (issue #7): MaxEnt goal inference, the precedence-constraint
algorithm, hindsight optimisation (QMDP) and a fixed-sequence baseline.

Goal inference (``MaxEntIntent``): maximum-entropy inverse optimal control with a Euclidean
cost, P(g | ξ_{S→Q}) ∝ exp(β(‖S − g‖ − ‖Q − g‖)) P(g). The issue writes the formula with β = 1
(1/m); over a reach that moves the odds by less than e^0.4, so we scale it by ``beta`` (default
``BETA`` = 60 /m, from the station's 12 cm row: the smallest round value at which the noise-free
belief of the piece the hand works on passes the 0.9 threshold on every piece; ``beta=1`` is the
formula as written). It is updated incrementally in log space (each tick adds
β(‖Q_prev − g‖ − ‖Q − g‖), which telescopes to the batch formula) and normalised; every
probability is then capped at ``cap`` (0.99) and the rest shared in proportion, so that no goal
becomes impossible to leave.

Precedence (``Precedence``): the robot's possible goals are the pieces that are not under a
robot constraint (code 1) and not yet photographed. The study's timer: a piece's timer starts
when its probability exceeds ``threshold`` (0.9) and accumulates the recorded time over the
piece's visits; when it stops (the person has left the piece: the probability at or below
``release``, 0.5, for ``dwell_s``, 0.5 s) with the recorded time at the piece's minimum human
time or more, the piece's robot constraint becomes free (code 3). The hysteresis keeps 2 cm
hand-tracking noise from stopping or restarting a timer. ``timer="issue-7"`` is the earlier
reading (free during the work once one uninterrupted run reaches the minimum, restart on any
dip). Robot stop: the robot stays idle when no goal is possible, or when the only possible one is
the piece the human is working on (the one whose timer runs).

Hindsight optimisation (``HindsightController``): for each possible robot goal r and human goal
g, Q(r, g) = V(r) + conflict·[r = g], where V is the value-to-go of the Huber-like distance cost
(quadratic near the goal, linear far away; ``value_to_go``) of translation plus
``rot_weight`` × rotation, and the conflict term is the cost of arriving where the human is
working (``conflict``, cost units); QMDP takes the goal minimising E_g[Q(r, g)] under the
belief. Cost constants as in personalrobotics/ada_assistance_policy: translation L 2.25,
δ 0.07 m, c 0.2; rotation L 0.20, δ π/32 rad, c 0.01; total = translation + 0.07 × rotation.
The twist heads for the chosen goal pose: a proportional law on position and orientation,
capped at ``max_speed`` (m/s) and ``max_turn`` (rad/s), both scaled down near the hand
(``speed_scale``: 0 at ``slow_near`` = 0.05 m of hand-to-end-effector distance, full at
``slow_far`` = 0.25 m; speed and separation monitoring, ISO/TS 15066). The study credits its
algorithm with a lower general robot speed without giving a rule; we apply the same slowing to
both algorithms.

Baseline (``FixedSequenceController``): the shortest-path order over the goals from the robot's
home (all orders tried) among those that do not start on a robot-constrained piece (the study
does not give its order; starting on one would make the robot wait from t = 0 by construction),
ignoring the hand, waiting at a robot-constrained piece's turn until the human has finished it
(``task/human_done``: the station's completion signal); slowed near the hand as above.

Streams read: ``hand/pose``, ``robot/ee_pose``, ``task/robot_done`` (without it the controllers
track their own photos by the station's rule, ``PHOTO_S`` within ``HOVER_M``/``HOVER_RAD``),
``task/human_done`` and,
when the scenario description lacks them, ``task/constraints``, ``task/min_times`` and
``task/goal_poses``. Debug streams: ``constraints`` (the state per piece: 1, 2 or 3),
``timers`` (s), ``possible`` (0/1) and ``expected_cost``.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np

from .base import Command, Context, Intent, Observation, Pipeline
from .registry import register

HAND, EE = "hand/pose", "robot/ee_pose"
ROBOT_DONE, HUMAN_DONE = "task/robot_done", "task/human_done"
CONSTRAINTS, MIN_TIMES, GOAL_POSES = "task/constraints", "task/min_times", "task/goal_poses"
ROBOT_C, HUMAN_C, FREE_C = 1, 2, 3
INPUTS = (HAND, EE, ROBOT_DONE, HUMAN_DONE, CONSTRAINTS, MIN_TIMES, GOAL_POSES)
#: (L, delta, c) of the Huber-like cost, translation (m) and rotation (rad), and the rotation weight
TRANSLATION = (2.25, 0.07, 0.2)
ROTATION = (0.20, math.pi / 32, 0.01)
ROT_WEIGHT = 0.07
#: 1/m: MaxEnt's rationality scale (ours, from the station's geometry): with it the noise-free
#: belief of the piece the hand works on exceeds the 0.9 threshold on every piece of the 12 cm row
#: (at 40 /m it does not on the middle pieces WP2, WP3); the issue's formula is beta = 1
BETA = 60.0
#: the station's photo rule (``replay.studies.assembly.scenario`` uses the same): this long this close
PHOTO_S, HOVER_M, HOVER_RAD = 1.0, 0.02, 0.25


# -- MaxEnt goal inference --------------------------------------------------------------------


def maxent_batch(
    start: np.ndarray, hand: np.ndarray, goals: np.ndarray, beta: float, prior: np.ndarray
) -> np.ndarray:
    """The batch formula: P(g | ξ_{S→Q}) ∝ exp(β(‖S − g‖ − ‖Q − g‖)) P(g), (G,), uncapped."""
    logp = beta * (np.linalg.norm(start - goals, axis=1) - np.linalg.norm(hand - goals, axis=1)) + np.log(
        prior
    )
    p = np.exp(logp - logp.max())
    return p / p.sum()


def cap_probs(p: np.ndarray, cap: float) -> np.ndarray:
    """``p`` with every value at most ``cap``, the excess shared by the others in proportion."""
    if cap >= 1.0 or p.max() <= cap or len(p) < 2:
        return p
    i = int(np.argmax(p))
    rest = p.sum() - p[i]
    out = p * ((1.0 - cap) / rest) if rest > 0 else np.full_like(p, (1.0 - cap) / (len(p) - 1))
    out[i] = cap
    return out


def _dist(p: np.ndarray, points: np.ndarray) -> np.ndarray:
    d = points - p
    return np.sqrt((d * d).sum(axis=1))


def maxent_step(
    logp: np.ndarray, prev: np.ndarray, hand: np.ndarray, goals: np.ndarray, beta: float, cap: float
) -> np.ndarray:
    """One incremental update in log space: add β(‖Q_prev − g‖ − ‖Q − g‖), normalise, cap."""
    logp = logp + beta * (_dist(prev, goals) - _dist(hand, goals))
    logp = logp - logp.max()
    p = np.exp(logp)
    p = cap_probs(p / p.sum(), cap)
    return np.log(np.maximum(p, 1e-300))


class MaxEntIntent:
    """The belief over the pieces as the human's goals; a uniform prior at the first hand sample.

    Each tick is ``maxent_step`` on the distances, written out on Python floats: for four goals
    that is several times faster than numpy on arrays of four (a closed-loop tick is the unit)."""

    def __init__(self, beta: float = BETA, cap: float = 0.99) -> None:
        self.beta, self.cap = beta, cap

    def reset(self, ctx: Context) -> None:
        objs = ctx.scenario.get("objects", {})
        if not objs:
            raise ValueError("the assembly pipelines need the workpieces (objects/<id>/pose or metadata)")
        self.goals = tuple(objs)
        self.points = [tuple(float(x) for x in objs[g][:3]) for g in self.goals]
        self.logp = [-math.log(len(self.goals))] * len(self.goals)
        self.prev: list[float] | None = None  # distances of the previous hand sample to the goals

    def update(self, t_ns: int, obs: Observation) -> Intent:
        hand = obs.get(HAND)
        if hand is None:
            return Intent(self.goals)
        hx, hy, hz = float(hand[0]), float(hand[1]), float(hand[2])
        dist = [math.sqrt((x - hx) ** 2 + (y - hy) ** 2 + (z - hz) ** 2) for x, y, z in self.points]
        if self.prev is not None:
            b = self.beta
            logp = [lp + b * (d0 - d1) for lp, d0, d1 in zip(self.logp, self.prev, dist, strict=True)]
            top = max(logp)
            e = [math.exp(v - top) for v in logp]
            total = sum(e)
            p = [v / total for v in e]
            i = max(range(len(p)), key=p.__getitem__)
            if self.cap < 1.0 and p[i] > self.cap and len(p) > 1:
                rest = 1.0 - p[i]
                share = (1.0 - self.cap) / rest if rest > 0 else 0.0
                p = [
                    self.cap if k == i else (v * share if rest > 0 else (1.0 - self.cap) / (len(p) - 1))
                    for k, v in enumerate(p)
                ]
            self.logp = [math.log(max(v, 1e-300)) for v in p]
        self.prev = dist
        return Intent(self.goals, np.exp(np.array(self.logp)))


# -- the precedence-constraint algorithm ------------------------------------------------------


#: The timer's hysteresis, robust to centimetre hand-tracking noise (Kinect-class, 2 cm per axis),
#: under which the belief of the piece the hand rests on flickers around 0.9 (with beta 60 /m it is
#: above 0.9 on 40-60 % of the ticks and at or below 0.5 on 4-8 %, in runs of one or two ticks): a
#: timer starts above ``threshold`` (0.9) and stops only once the probability has stayed at or
#: below ``RELEASE`` for ``DWELL_S``; a person who leaves the piece takes a reach (0.8 s or more),
#: during which it falls to near 0 (ours)
RELEASE, DWELL_S = 0.5, 0.5
#: the timer readings ``assembly-hindsight`` offers: the study's (accumulate, free when the timer
#: stops, hysteresis) and issue #7's (free during the work, restart on any dip), kept to compare
TIMERS = ("study", "issue-7")


class Precedence:
    """Constraint state, timers and the robot's possible goals, tick by tick.

    The study's timer semantics: a piece's timer starts when its probability exceeds
    ``threshold``; the recorded time is accumulated over the piece's visits; when the timer stops
    (the person leaves the piece: the probability at or below ``release`` for ``dwell_s``) with the
    recorded time at the piece's minimum human time or more, its robot constraint becomes free. A
    dip shorter than ``dwell_s`` neither stops nor restarts the timer (its ticks count as recorded).
    ``release=threshold, dwell_s=0, accumulate=False, free_on_stop=False`` is issue #7's reading:
    free as soon as one uninterrupted run above the threshold reaches the minimum time, restart on
    any dip."""

    def __init__(
        self,
        constraints: np.ndarray,
        min_times: np.ndarray,
        threshold: float = 0.9,
        dwell_s: float = DWELL_S,
        release: float = RELEASE,
        accumulate: bool = True,
        free_on_stop: bool = True,
    ) -> None:
        self.state = np.asarray(constraints, dtype=float).copy()
        self.min_times = np.asarray(min_times, dtype=float)
        self.threshold, self.dwell_s, self.release = threshold, dwell_s, min(release, threshold)
        self.accumulate, self.free_on_stop = accumulate, free_on_stop
        n = len(self.state)
        self.since = [math.nan] * n  # s: when each running timer started, NaN when stopped
        self.last_held = [math.nan] * n  # s: the running timer's last tick above ``release``
        self.recorded = [0.0] * n  # s: time accumulated by stopped timers

    def _free(self, k: int, total: float) -> None:
        if self.state[k] == ROBOT_C and total >= self.min_times[k] - 1e-9:
            self.state[k] = FREE_C

    def update(self, t_s: float, probs: np.ndarray, robot_done: np.ndarray) -> tuple[np.ndarray, int]:
        """(possible goals as a bool mask, the piece the human is working on or -1)."""
        working = -1
        possible = []
        for k, (p, done) in enumerate(
            zip(np.asarray(probs).tolist(), np.asarray(robot_done).tolist(), strict=True)
        ):
            running = not math.isnan(self.since[k])
            if p > self.threshold or (running and p > self.release):
                if not running:
                    self.since[k] = t_s
                self.last_held[k] = t_s
                if not self.free_on_stop:
                    self._free(k, self.recorded[k] + t_s - self.since[k])
            elif running and t_s - self.last_held[k] >= self.dwell_s - 1e-9:
                # the timer stops: the person has left the piece
                run = self.last_held[k] - self.since[k]
                self.recorded[k] = self.recorded[k] + run if self.accumulate else 0.0
                self.since[k] = math.nan
                if self.free_on_stop:
                    self._free(k, self.recorded[k] if self.accumulate else run)
            if not math.isnan(self.since[k]) and working < 0:
                working = k
            possible.append(self.state[k] != ROBOT_C and done < 0.5)
        return np.array(possible), working

    def timers(self, t_s: float) -> np.ndarray:
        """The recorded time per piece (s): stopped timers' sum plus the running one's."""
        return np.array(
            [r + (0.0 if math.isnan(s) else t_s - s) for r, s in zip(self.recorded, self.since, strict=True)]
        )


def robot_stops(possible: np.ndarray, working: int) -> bool:
    """The robot-stop rule: no possible goal, or only the one the human is working on."""
    n = int(np.count_nonzero(possible))
    return n == 0 or (n == 1 and working >= 0 and bool(possible[working]))


# -- costs and hindsight optimisation ---------------------------------------------------------


def huber_cost(d, L: float, delta: float, c: float):
    """Cost per unit time at distance ``d``: c + (L/δ)·d for d ≤ δ, else L + c."""
    d = np.asarray(d, dtype=float)
    return np.where(d <= delta, c + (L / delta) * d, L + c)


def value_to_go(d, L: float, delta: float, c: float):
    """Its value-to-go: (L/2δ)·d² + c·d for d ≤ δ, else (L + c)·d − L·δ/2 (continuous at δ)."""
    d = np.asarray(d, dtype=float)
    return np.where(d <= delta, (L / (2 * delta)) * d * d + c * d, (L + c) * d - L * delta / 2)


def quat_mul(a, b) -> tuple[float, float, float, float]:
    """Hamilton product of quaternions (x, y, z, w)."""
    ax, ay, az, aw = (float(v) for v in a)
    bx, by, bz, bw = (float(v) for v in b)
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def rotation_error(goal_q: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Rotation vector (rad, world axes) that turns orientation ``q`` into ``goal_q``."""
    x, y, z, w = quat_mul(goal_q, (-float(q[0]), -float(q[1]), -float(q[2]), float(q[3])))
    if w < 0:
        x, y, z, w = -x, -y, -z, -w
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return np.zeros(3)
    k = 2.0 * math.atan2(s, w) / s
    return np.array([x * k, y * k, z * k])


def _vtg(d: float, L: float, delta: float, c: float) -> float:
    """``value_to_go`` on one float."""
    return (L / (2 * delta)) * d * d + c * d if d <= delta else (L + c) * d - L * delta / 2


def goal_values(ee: np.ndarray, goals: np.ndarray, rot_weight: float = ROT_WEIGHT) -> np.ndarray:
    """V(r) per goal pose (G, 7) from the end-effector pose (7,): translation + weight × rotation."""
    ex, ey, ez, qx, qy, qz, qw = (float(v) for v in ee[:7])
    out = []
    for gx, gy, gz, ax, ay, az, aw in goals.tolist():
        dt = math.sqrt((gx - ex) ** 2 + (gy - ey) ** 2 + (gz - ez) ** 2)
        dr = 2.0 * math.acos(min(1.0, abs(ax * qx + ay * qy + az * qz + aw * qw)))
        out.append(_vtg(dt, *TRANSLATION) + rot_weight * _vtg(dr, *ROTATION))
    return np.array(out)


def expected_costs(values: np.ndarray, probs: np.ndarray, conflict: float) -> np.ndarray:
    """QMDP: E_g[Q(r, g)] = Σ_g P(g)(V(r) + conflict·[r = g]) = V(r) + conflict·P(r), per robot goal r."""
    q = values[:, None] + conflict * np.eye(len(values))  # Q[r, g]
    return q @ probs


def twist_to(goal: np.ndarray, ee: np.ndarray, gain: float, max_speed: float, max_turn: float) -> np.ndarray:
    """A proportional twist toward a goal pose, capped in speed (m/s) and turn rate (rad/s)."""
    v = [gain * (float(goal[k]) - float(ee[k])) for k in range(3)]
    w = [gain * x for x in rotation_error(goal[3:], ee[3:]).tolist()]
    out = []
    for x, top in ((v, max_speed), (w, max_turn)):
        n = math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])
        k = top / n if n > top else 1.0
        out += [x[0] * k, x[1] * k, x[2] * k]
    return np.array(out)


#: m: proximity slowing, the same safety rule for both algorithms: the speed caps scale linearly
#: from 0 at ``SLOW_NEAR`` to full at ``SLOW_FAR`` of hand-to-end-effector distance. The form is
#: speed and separation monitoring (ISO/TS 15066:2016); the distances are ours (the study credits
#: its algorithm with a lower general robot speed and gives no rule; issue #18)
SLOW_NEAR, SLOW_FAR = 0.05, 0.25


def speed_scale(hand: np.ndarray | None, ee: np.ndarray, near: float, far: float) -> float:
    """The factor (0 to 1) on the robot's speed caps at the observed hand-to-end-effector distance;
    1 without a hand sample or with ``far <= near`` (no slowing)."""
    if hand is None or far <= near:
        return 1.0
    d = math.sqrt(sum((float(hand[i]) - float(ee[i])) ** 2 for i in range(3)))
    return min(1.0, max(0.0, (d - near) / (far - near)))


class _Task:
    """What both controllers read from the scenario (or, failing that, from the log's streams)."""

    slow_near, slow_far = SLOW_NEAR, SLOW_FAR

    def _twist(self, goal: np.ndarray, ee: np.ndarray, obs: Observation) -> np.ndarray:
        """The capped proportional twist toward ``goal``, slowed near the observed hand."""
        k = speed_scale(obs.get(HAND), ee, self.slow_near, self.slow_far)
        return twist_to(goal, ee, self.gain, self.max_speed * k, self.max_turn * k)

    def reset(self, ctx: Context) -> None:
        sc = ctx.scenario
        self.goals = tuple(sc.get("objects", {}))
        self.home = np.array(sc.get("robot_home", (0.0, 0.4, 0.45)), dtype=float)[:3]
        self.goal_poses = self._table(sc.get("goal_poses"))
        self.constraints = self._table(sc.get("constraints"))
        self.min_times = self._table(sc.get("min_times"))

        self._hover_since = [math.nan] * len(self.goals)
        self._photos = np.zeros(len(self.goals))

    def robot_done(self, t_ns: int, obs: Observation, ee: np.ndarray) -> np.ndarray:
        """The photos taken so far: ``task/robot_done`` when the log has it, else tracked here from
        the observed end effector by the station's rule (``PHOTO_S`` within ``HOVER_M`` and
        ``HOVER_RAD`` of a goal pose), as a recorded log without a done-state needs."""
        d = obs.get(ROBOT_DONE)
        if d is not None:
            return np.asarray(d)
        t_s = t_ns / 1e9
        for k, g in enumerate(self.goal_poses.tolist()):
            dist = math.sqrt(sum((g[i] - float(ee[i])) ** 2 for i in range(3)))
            dot = abs(sum(g[3 + i] * float(ee[3 + i]) for i in range(4)))
            if dist < HOVER_M and 2.0 * math.acos(min(1.0, dot)) < HOVER_RAD and not self._photos[k]:
                if math.isnan(self._hover_since[k]):
                    self._hover_since[k] = t_s
                if t_s - self._hover_since[k] >= PHOTO_S - 1e-9:
                    self._photos[k] = 1.0
            else:
                self._hover_since[k] = math.nan
        return self._photos.copy()

    def _table(self, d: Any) -> np.ndarray | None:
        if not d:
            return None
        return np.array([d[g] for g in self.goals], dtype=float)

    def fill(self, obs: Observation) -> bool:
        """Take what the description lacked from the streams; False while something is missing."""
        n = len(self.goals)
        if self.goal_poses is None and obs.get(GOAL_POSES) is not None:
            self.goal_poses = np.asarray(obs.get(GOAL_POSES), dtype=float).reshape(n, 7)
        if self.constraints is None and obs.get(CONSTRAINTS) is not None:
            self.constraints = np.asarray(obs.get(CONSTRAINTS), dtype=float).copy()
        if self.min_times is None and obs.get(MIN_TIMES) is not None:
            self.min_times = np.asarray(obs.get(MIN_TIMES), dtype=float).copy()
        return self.goal_poses is not None and self.constraints is not None and self.min_times is not None


def _idle(debug: dict) -> Command:
    return Command(np.zeros(6), np.full(3, np.nan), "", "idle", debug)


class HindsightController(_Task):
    """Precedence constraints + QMDP over the belief; ``ignore_constraints`` makes every piece
    possible and drops the stop rule (a deliberately broken robot, for tests)."""

    def __init__(
        self,
        threshold: float = 0.9,
        conflict: float = 5.0,
        gain: float = 1.5,
        max_speed: float = 0.15,
        max_turn: float = 0.6,
        ignore_constraints: bool = False,
        dwell_s: float = DWELL_S,
        slow_near: float = SLOW_NEAR,
        slow_far: float = SLOW_FAR,
        release: float = RELEASE,
        timer: str = "study",
    ) -> None:
        if timer not in TIMERS:
            raise ValueError(f"unknown timer {timer!r}; known: {', '.join(TIMERS)}")
        self.threshold, self.conflict, self.gain, self.release = threshold, conflict, gain, release
        self.timer = timer
        self.max_speed, self.max_turn, self.ignore_constraints = max_speed, max_turn, ignore_constraints
        self.dwell_s, self.slow_near, self.slow_far = dwell_s, slow_near, slow_far

    def reset(self, ctx: Context) -> None:
        super().reset(ctx)
        self.prec: Precedence | None = None

    def command(self, t_ns: int, obs: Observation, intent: Intent) -> Command:
        ee = obs.get(EE)
        if ee is None or not self.fill(obs):
            return _idle({})
        if self.prec is None:
            if self.timer == "issue-7":
                self.prec = Precedence(
                    self.constraints, self.min_times, self.threshold, 0.0, self.threshold, False, False
                )
            else:
                self.prec = Precedence(
                    self.constraints, self.min_times, self.threshold, self.dwell_s, self.release
                )
        n = len(self.goals)
        done = self.robot_done(t_ns, obs, ee)
        probs = intent.probs if len(intent.probs) == n else np.full(n, 1.0 / n)
        t_s = t_ns / 1e9
        possible, working = self.prec.update(t_s, probs, done)
        if self.ignore_constraints:
            possible = done < 0.5
        exp = expected_costs(goal_values(ee, self.goal_poses), probs, self.conflict)
        debug = {
            "constraints": self.prec.state.copy(),
            "timers": self.prec.timers(t_s),
            "possible": possible.astype(float),
            "expected_cost": np.where(possible, exp, np.nan),
        }
        stop = not possible.any() if self.ignore_constraints else robot_stops(possible, working)
        if stop:
            return _idle(debug)
        r = int(np.argmin(np.where(possible, exp, np.inf)))
        goal = self.goal_poses[r]
        return Command(self._twist(goal, ee, obs), goal[:3].copy(), self.goals[r], "photo", debug)


def shortest_order(
    home: np.ndarray, points: np.ndarray, not_first: np.ndarray | None = None
) -> tuple[int, ...]:
    """The visiting order of ``points`` (G, 3) from ``home`` with the shortest path (ties: first),
    among the orders whose first point is not one where ``not_first`` (G,) is true."""
    best, best_len = None, math.inf
    for perm in itertools.permutations(range(len(points))):
        if not_first is not None and len(perm) and bool(not_first[perm[0]]) and not all(not_first):
            continue
        length, at = 0.0, home
        for i in perm:
            length += float(np.linalg.norm(points[i] - at))
            at = points[i]
        if length < best_len - 1e-12:
            best, best_len = perm, length
    return tuple(best or ())


class FixedSequenceController(_Task):
    """The predefined order: the shortest path from the robot's home that does not start on a
    robot-constrained piece (the study does not give its order; one starting on a piece the human
    must finish first would make the robot wait from t = 0 by construction); a robot-constrained
    piece waits for the human's completion. Slowed near the hand as the hindsight robot is."""

    def __init__(
        self,
        gain: float = 1.5,
        max_speed: float = 0.15,
        max_turn: float = 0.6,
        slow_near: float = SLOW_NEAR,
        slow_far: float = SLOW_FAR,
    ) -> None:
        self.gain, self.max_speed, self.max_turn = gain, max_speed, max_turn
        self.slow_near, self.slow_far = slow_near, slow_far

    def reset(self, ctx: Context) -> None:
        super().reset(ctx)
        self.order: tuple[int, ...] | None = None

    def command(self, t_ns: int, obs: Observation, intent: Intent) -> Command:
        ee = obs.get(EE)
        if ee is None or not self.fill(obs):
            return _idle({})
        if self.order is None:
            self.order = shortest_order(self.home, self.goal_poses[:, :3], self.constraints == ROBOT_C)
        n = len(self.goals)
        done = self.robot_done(t_ns, obs, ee)
        hdone = obs.get(HUMAN_DONE)
        hdone = np.zeros(n) if hdone is None else np.asarray(hdone)
        state = np.where((self.constraints == ROBOT_C) & (hdone > 0.5), FREE_C, self.constraints)
        debug = {
            "constraints": state.astype(float),
            "possible": ((state != ROBOT_C) & (done < 0.5)).astype(float),
        }
        nxt = next((i for i in self.order if done[i] < 0.5), None)
        if nxt is None or state[nxt] == ROBOT_C:
            return _idle(debug)  # finished, or waiting for the human at this piece's turn
        goal = self.goal_poses[nxt]
        return Command(self._twist(goal, ee, obs), goal[:3].copy(), self.goals[nxt], "photo", debug)


@register(
    "assembly-hindsight",
    INPUTS,
    "MaxEnt goal belief, precedence constraints, hindsight (QMDP) goal and twist",
)
def assembly_hindsight(
    beta: float = BETA,
    cap: float = 0.99,
    threshold: float = 0.9,
    conflict: float = 5.0,
    gain: float = 1.5,
    max_speed: float = 0.15,
    max_turn: float = 0.6,
    ignore_constraints: bool = False,
    dwell_s: float = DWELL_S,
    release: float = RELEASE,
    slow_near: float = SLOW_NEAR,
    slow_far: float = SLOW_FAR,
    timer: str = "study",
) -> Pipeline:
    params = dict(
        beta=beta,
        cap=cap,
        threshold=threshold,
        conflict=conflict,
        gain=gain,
        max_speed=max_speed,
        max_turn=max_turn,
        dwell_s=dwell_s,
        release=release,
        slow_near=slow_near,
        slow_far=slow_far,
    )
    if timer != "study":
        params["timer"] = timer
    if ignore_constraints:
        params["ignore_constraints"] = True
    ctl = HindsightController(
        threshold,
        conflict,
        gain,
        max_speed,
        max_turn,
        bool(ignore_constraints),
        dwell_s,
        slow_near,
        slow_far,
        release,
        timer,
    )
    return Pipeline("assembly-hindsight", MaxEntIntent(beta, cap), ctl, params=params)  # inputs: registered


@register(
    "assembly-fixed-sequence", INPUTS, "shortest-path order, ignores the hand, waits on robot constraints"
)
def assembly_fixed_sequence(
    beta: float = BETA,
    cap: float = 0.99,
    gain: float = 1.5,
    max_speed: float = 0.15,
    max_turn: float = 0.6,
    slow_near: float = SLOW_NEAR,
    slow_far: float = SLOW_FAR,
) -> Pipeline:
    # the belief is computed and recorded only for comparison; the controller never reads it
    params = dict(
        beta=beta,
        cap=cap,
        gain=gain,
        max_speed=max_speed,
        max_turn=max_turn,
        slow_near=slow_near,
        slow_far=slow_far,
    )
    ctl = FixedSequenceController(gain, max_speed, max_turn, slow_near, slow_far)
    return Pipeline(
        "assembly-fixed-sequence", MaxEntIntent(beta, cap), ctl, params=params
    )  # inputs: registered
