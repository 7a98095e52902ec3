"""The assembly study's synthetic participant: a person who watches the robot (issue #18).

World frame as in ``scenario`` (x along the table, y toward the robot, z up; m, s). Each tick the
person moves the hand (minimum-jerk reaches, ``replay.motion.reach_path``) to a piece, works on it
for its duration (at least the minimum time) and picks the next piece in a preferred order. What
the person knows of the robot comes only from what a person at the station can perceive:

- **The robot's motion, late.** The camera's position is seen ``reaction_s`` late (a visual
  reaction delay, 150-250 ms drawn per participant; Welford 1980, *Reaction Times*, puts simple and
  choice visual reaction times in that range). From two delayed samples the person infers the
  robot's goal piece: the one the camera hovers over, else the one it moves toward
  (``robot_goal``).
- **The sound on a completed photo.** The study's station plays a sound when the robot finishes a
  task. A person who uses it knows the photo ``reaction_s`` after it; one who does not discovers
  it when the camera is seen to leave the piece, or at the latest ``LOOK_S`` after it.
- **Joint attention.** Co-actors represent and monitor a partner's actions (Sebanz, Bekkering &
  Knoblich 2006, "Joint action: bodies and minds moving together"). Here that is how often the
  person watches: at each choice of a piece (and during the reach to it) the person watches with
  probability ``watchfulness``; watching, the person skips a piece the robot heads for, choosing
  the next one of the preferred order, or waits where the hand is when none is left. Each heard
  photo is used with the same probability.

Without watching, the person goes to the piece and, when the robot's camera is over it, is
blocked there by the station (one agent per piece) until the robot leaves.

``watchfulness`` has a population spread (uniform 0.4-1.0, ours: the joint-action literature says
people monitor partners, not how often; the sensitivity grid varies it). The hand is tracked with
per-participant noise around 2 cm per axis (log-normal, median 2 cm, log-sd 0.25): Kinect-class
skeleton tracking; Khoshelham & Elberink 2012 ("Accuracy and resolution of Kinect depth data for
indoor mapping applications") measure depth errors from a few mm at 1 m to about 4 cm at 5 m.

Partner overrides (``partner``, the sensitivity grid's knobs) multiply the drawn values:
``reaction`` (the delay), ``watchfulness`` (clipped to [0, 1]) and ``tracking_noise``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from replay.motion import reach_path
from replay.pipelines.base import Context, Observation

ROBOT, HUMAN, FREE = 1, 2, 3  # constraint codes
REACHING, WORKING, WAITING, FINISHED, BEFORE_START = 0, 1, 2, 3, 4  # ``human/phase`` codes
HAND_REST = (0.0, -0.35, 0.05)  # m: where the hand starts and ends
HAND_OFFSET = (0.0, -0.03, 0.03)  # m: the hand's working position relative to a piece
START_S = 0.5  # s: the hand's start delay after ``trial_start`` (not idle: the trial's count-in)
#: m: the camera this close to a piece's goal pose is "at" the piece (the world photographs within
#: 2 cm; 5 cm is where a person sees it arriving)
AT_PIECE_M = 0.05
#: the camera is "heading for" a goal when its delayed velocity points within acos(0.8) = 37 deg
#: of it and it moves faster than ``SEEN_MOVING`` m/s (ours: a visibly moving arm)
HEADING_COS, SEEN_MOVING = 0.8, 0.02
#: s: without the sound a photo is noticed at the latest this long after it (ours: a glance at
#: the station; varied through ``watchfulness``, which sets how often the sound is used)
LOOK_S = 2.0
#: a reach re-chosen only in its first half: past it the person commits (ours)
COMMIT = 0.5
#: the partner knobs a study's sensitivity grid may set (multipliers of the drawn value)
PARTNER_KNOBS = {
    "reaction": "multiplies the participant's visual reaction delay (150-250 ms; Welford 1980)",
    "watchfulness": "multiplies the probability of watching the robot and using its sound "
    "(population 0.4-1.0, ours; Sebanz et al. 2006 for monitoring a partner), clipped to [0, 1]",
    "tracking_noise": "multiplies the hand-tracking noise (median 2 cm per axis, Kinect-class; "
    "Khoshelham & Elberink 2012)",
}


@dataclass(frozen=True)
class Participant:
    """One synthetic person (times s, lengths m)."""

    order: tuple[str, ...]  # preferred order of the pieces
    reach_s: float  # duration of one reach
    slowness: tuple[float, ...]  # task duration / minimum time, per piece in ``order``
    curvature: float  # the reach path's sideways bulge (``reach_path``)
    noise_m: float  # hand-tracking noise, standard deviation per axis
    reaction_s: float = 0.2  # visual reaction delay
    watchfulness: float = 1.0  # probability of watching the robot at a choice / using a sound


def check_partner(partner: dict | None) -> dict[str, float]:
    """``partner`` as floats; ValueError naming an unknown knob and the allowed ones."""
    out = {}
    for k, v in (partner or {}).items():
        if k not in PARTNER_KNOBS:
            raise ValueError(f"unknown assembly partner knob {k!r}; allowed: {', '.join(PARTNER_KNOBS)}")
        out[k] = float(v)
    return out


def participant(
    number: int,
    seed: int = 0,
    pieces: tuple[str, ...] = ("WP1", "WP2", "WP3", "WP4"),
    partner: dict | None = None,
) -> Participant:
    """The person ``number`` of the study seeded ``seed``, with ``partner``'s multipliers applied.

    The first draws (order, reach, slowness, curvature) are those of issue #7's participant, so a
    participant's order and speeds are unchanged; noise, reaction and watchfulness follow."""
    knobs = check_partner(partner)
    rng = np.random.default_rng([seed, number, 0xA55E])
    order = tuple(pieces[i] for i in rng.permutation(len(pieces)))
    reach_s = float(rng.uniform(0.8, 1.4))
    slowness = tuple(float(x) for x in rng.uniform(1.05, 1.5, len(pieces)))
    curvature = float(rng.uniform(-0.03, 0.03))
    rng.uniform()  # issue #7's noise draw (1 mm, never used), kept so later draws stay put
    noise = 0.02 * math.exp(0.25 * float(rng.standard_normal()))
    reaction = float(rng.uniform(0.15, 0.25))
    watch = float(rng.uniform(0.4, 1.0))
    return Participant(
        order,
        reach_s,
        slowness,
        curvature,
        noise * knobs.get("tracking_noise", 1.0),
        reaction * knobs.get("reaction", 1.0),
        min(1.0, max(0.0, watch * knobs.get("watchfulness", 1.0))),
    )


@dataclass(frozen=True)
class Resume:
    """An ``AssemblyHuman`` mid-trial, as a hand-over rebuilds it from a recording: what the person
    has done and is doing after their act at the tick before the hand-over (times s on the run's
    clock, positions m in the world frame; see ``AssemblyHuman.reset`` for each field)."""

    done: tuple[str, ...]
    pos: tuple[float, float, float]
    current: str | None
    from_pos: tuple[float, float, float]
    t_reach: float
    t_work: float | None
    t0: float
    t_home: float | None
    watching: bool | None
    rechosen: bool
    photo_at: tuple[float, ...]  # per piece of the task, NaN: no photo seen yet
    known_at: tuple[float, ...]
    heard: tuple[bool, ...]
    seen: tuple[tuple[float, tuple[float, float, float]], ...] = ()  # the camera as seen: (t, xyz)


@dataclass(frozen=True)
class HandAction:
    """The human's action at a tick: hand position (m), phase, a piece started or finished, and the
    piece the person waits at because the robot's camera is over it (``blocked``)."""

    position: np.ndarray
    phase: int
    started: str = ""
    finished: str = ""
    blocked: str = ""


class _Delayed:
    """The robot's camera position as the person sees it: ``delay_s`` late, linearly interpolated
    between the ticks' true samples."""

    def __init__(self, delay_s: float) -> None:
        self.delay_s = delay_s
        self.t: list[float] = []
        self.p: list[tuple[float, float, float]] = []

    def add(self, t_s: float, xyz: tuple[float, float, float]) -> None:
        self.t.append(t_s)
        self.p.append(xyz)
        if len(self.t) > 16:  # keep a second or so at 10 Hz
            del self.t[0], self.p[0]

    def at(self, t_s: float) -> np.ndarray | None:
        if not self.t or t_s < self.t[0]:
            return None
        for k in range(len(self.t) - 1, -1, -1):
            if self.t[k] <= t_s:
                if k == len(self.t) - 1:
                    return np.array(self.p[k])
                w = (t_s - self.t[k]) / (self.t[k + 1] - self.t[k])
                return (1 - w) * np.array(self.p[k]) + w * np.array(self.p[k + 1])
        return None


def robot_goal(now: np.ndarray, before: np.ndarray, dt_s: float, goals: np.ndarray, open_: list[bool]) -> int:
    """The piece (index) the person infers the robot is after from two camera positions ``dt_s``
    apart (m, world): the open piece whose goal pose is within ``AT_PIECE_M``, else the open piece
    the velocity points at (within acos(``HEADING_COS``)), else -1."""
    d = np.linalg.norm(goals - now, axis=1)
    near = [k for k in range(len(goals)) if open_[k] and d[k] < AT_PIECE_M]
    if near:
        return min(near, key=lambda k: d[k])
    v = (now - before) / dt_s
    speed = float(np.linalg.norm(v))
    if speed < SEEN_MOVING:
        return -1
    best, best_cos = -1, HEADING_COS
    for k in range(len(goals)):
        if open_[k] and d[k] > 1e-9:
            c = float(np.dot(v, goals[k] - now)) / (speed * d[k])
            if c > best_cos:
                best, best_cos = k, c
    return best


class AssemblyHuman:
    """Works through the pieces in the participant's preferred order, watching the robot (see the
    module docstring); never starts a human-constrained piece before knowing its photo is done."""

    def __init__(
        self, person: Participant, task: dict, start_s: float = START_S, resume: Resume | None = None
    ) -> None:
        self.person, self.task, self.start_s = person, task, start_s
        #: a hand-over's person: the state to continue from (None: start the trial afresh)
        self.resume = resume

    def reset(self, ctx: Context) -> None:
        self.pieces = tuple(self.task["objects"])
        self.goals = np.array([self.task["goal_poses"][g][:3] for g in self.pieces], dtype=float)
        self.durations = {
            g: self.task["min_times"][g] * s
            for g, s in zip(self.person.order, self.person.slowness, strict=True)
        }
        # the person's own draws (watching, hearing): one seed from the run's generator, so the
        # world's noise draws do not depend on how often the person decides
        self.rng = np.random.default_rng(int(ctx.rng.integers(2**63)))
        self.seen = _Delayed(self.person.reaction_s)
        self.done: list[str] = []
        self.pos = np.array(HAND_REST)
        self.current: str | None = None
        self.from_pos, self.t_reach, self.t_work = self.pos.copy(), 0.0, None
        self.t0: float | None = None
        self.t_home: float | None = None
        self.watching: bool | None = None  # this choice's draw; None between choices
        self.rechosen = False
        self.photo_at = [math.nan] * len(self.pieces)  # s: when the photo happened (robot_done)
        self.known_at = [math.nan] * len(self.pieces)  # s: when the person knows it
        self.heard = [False] * len(self.pieces)
        if self.resume is not None:
            self._resume(self.resume)

    def _resume(self, r: Resume) -> None:
        """Continue from a hand-over's state (after the generator draw above, as a fresh start)."""
        self.done = list(r.done)
        self.pos = np.array(r.pos, dtype=float)
        self.current = r.current
        self.from_pos, self.t_reach, self.t_work = np.array(r.from_pos, dtype=float), r.t_reach, r.t_work
        self.t0, self.t_home, self.watching, self.rechosen = r.t0, r.t_home, r.watching, r.rechosen
        self.photo_at, self.known_at, self.heard = list(r.photo_at), list(r.known_at), list(r.heard)
        for t, xyz in r.seen:
            self.seen.add(t, xyz)

    # -- perception ---------------------------------------------------------------------------

    def _perceive(self, t: float, obs: Observation) -> None:
        ee = obs.get("robot/ee_pose")
        if ee is not None:
            self.seen.add(t, (float(ee[0]), float(ee[1]), float(ee[2])))
        rd = obs.get("task/robot_done")
        if rd is None:
            return
        for k, v in enumerate(np.asarray(rd).tolist()):
            if v > 0.5 and math.isnan(self.photo_at[k]):
                self.photo_at[k] = t
                # the sound: used (known a reaction later) with the participant's probability
                self.heard[k] = bool(self.rng.random() < self.person.watchfulness)
                self.known_at[k] = t + self.person.reaction_s if self.heard[k] else t + LOOK_S
        # an unheard photo is known once the camera is seen leaving the piece after it
        pending = [
            k
            for k in range(len(self.pieces))
            if not self.heard[k] and not math.isnan(self.photo_at[k]) and self.known_at[k] > t
        ]
        if not pending:
            return
        seen_t = t - self.person.reaction_s
        cam = self.seen.at(seen_t)
        if cam is None:
            return
        for k in pending:
            if seen_t > self.photo_at[k] and float(np.linalg.norm(cam - self.goals[k])) > AT_PIECE_M:
                self.known_at[k] = t

    def _knows_photo(self, k: int, t: float) -> bool:
        return not math.isnan(self.known_at[k]) and t >= self.known_at[k] - 1e-9

    def _robot_target(self, t: float) -> int:
        """The piece the person sees the robot going for (-1: none), from the delayed view."""
        tau = self.person.reaction_s
        now, before = self.seen.at(t - tau), self.seen.at(t - tau - 0.2)
        if now is None or before is None:
            return -1
        open_ = [not self._knows_photo(k, t) for k in range(len(self.pieces))]
        return robot_goal(now, before, 0.2, self.goals, open_)

    # -- choice -------------------------------------------------------------------------------

    def _available(self, t: float) -> list[str]:
        """Pieces the person may do now, in preferred order."""
        out = []
        for g in self.person.order:
            k = self.pieces.index(g)
            if g in self.done:
                continue
            if self.task["constraints"][g] == HUMAN and not self._knows_photo(k, t):
                continue
            out.append(g)
        return out

    def _choose(self, t: float, avoid: str = "") -> str | None:
        options = [g for g in self._available(t) if g != avoid]
        if self.watching is None:
            self.watching = bool(self.rng.random() < self.person.watchfulness)
        if self.watching:
            r = self._robot_target(t)
            if r >= 0:
                options = [g for g in options if g != self.pieces[r]]
        return options[0] if options else None

    def act(self, t_ns: int, obs: Observation) -> HandAction:
        t = t_ns / 1e9
        if self.t0 is None:
            self.t0 = t + self.start_s
        self._perceive(t, obs)
        if t < self.t0:
            return HandAction(self.pos.copy(), BEFORE_START)
        started = finished = ""
        if (
            self.current is not None
            and self.t_work is not None
            and t - self.t_work >= self.durations[self.current]
        ):
            finished = self.current
            self.done.append(self.current)
            self.current, self.t_work, self.watching = None, None, None
        if self.current is None:
            if len(self.done) == len(self.pieces):
                # all done: the hand withdraws to its rest position and stays there
                if self.t_home is None:
                    self.from_pos, self.t_home = self.pos.copy(), t
                self.pos = reach_path(
                    np.array([t]), self.from_pos, np.array(HAND_REST), self.t_home, self.person.reach_s, 0.0
                )[0]
                return HandAction(self.pos.copy(), FINISHED, finished=finished)
            nxt = self._choose(t)
            if nxt is None:
                return HandAction(self.pos.copy(), WAITING, finished=finished)
            self.current, self.from_pos, self.t_reach, self.rechosen = nxt, self.pos.copy(), t, False
        goal = np.array(self.task["objects"][self.current]) + HAND_OFFSET
        if self.t_work is None:
            into = t - self.t_reach
            if self.watching and not self.rechosen and into < COMMIT * self.person.reach_s:
                r = self._robot_target(t)
                if r >= 0 and self.pieces[r] == self.current:
                    # the robot heads for this piece: re-choose from here, or wait here
                    self.rechosen = True
                    other = self._choose(t, avoid=self.current)
                    self.from_pos, self.t_reach = self.pos.copy(), t
                    if other is None:
                        self.current = None
                        return HandAction(self.pos.copy(), WAITING, finished=finished)
                    self.current = other
                    goal = np.array(self.task["objects"][other]) + HAND_OFFSET
                    into = 0.0
            self.pos = reach_path(
                np.array([t]), self.from_pos, goal, self.t_reach, self.person.reach_s, self.person.curvature
            )[0]
            if into < self.person.reach_s:
                return HandAction(self.pos.copy(), REACHING, finished=finished)
            occupied = obs.get("task/occupancy")
            k = self.pieces.index(self.current)
            if occupied is not None and occupied[k] == 1:
                # the robot's camera is over the piece: the station lets one agent work on it
                return HandAction(self.pos.copy(), WAITING, finished=finished, blocked=self.current)
            self.t_work, started = t, self.current
        return HandAction(self.pos.copy(), WORKING, started, finished)
