"""The pick-and-place study's synthetic participant: which object next, how the hand moves, and
how the person watches the robot.

A participant draws, from the participant seed, a reach duration, a probability of changing
their mind mid-reach, grasp and place durations, and a choice rule (left to right, right to left,
nearest first, or at random; a quarter of the choices are random whatever the rule). Each
movement's duration varies by ±15 %. Reaches and carries are minimum-jerk movements (Flash & Hogan
1985); a change of mind starts a new minimum-jerk reach from where the hand is. When the robot
takes the object the hand is going for, the person turns to another one.

Watching the robot (``perceived_goal``). People monitor a partner's actions and predict their
goals in a joint task (Sebanz, Bekkering & Knoblich 2006). The participant sees the end effector
``reaction_s`` late, a delay drawn per participant from 150–250 ms, the range of simple visual
reaction times of adults (Welford 1980, about 200 ms on average), and takes the robot's goal to
be the object still on the table that its velocity points at (within ``HEADING_COS``, at more
than ``MIN_SPEED``; none while the gripper holds something: it is carrying). When the robot
heads for the object the person is reaching for, the person yields with probability
``watchfulness`` (drawn once per reach): turns to another object, or, with none left, stops and
waits until the robot heads elsewhere or has taken it. Choosing the next object, a person avoids
the one the robot heads for with the same probability. How watchful people are in this task is
not published: ``watchfulness`` is drawn per participant uniformly from 0.3–0.9, our assumption
(most people adapt to a partner, not always), which the study's sensitivity grid varies. Neither
parameter was set from any result of the compared conditions.

Randomness. A trial's own choices come from a generator seeded with (seed, participant, trial),
and with the condition block as well from the second block on (``block``: the same trial number
under another condition is another draw). The style is the participant's in every block.
``partner`` multiplies the population's settings (``PARTNER_KNOBS``) for a sensitivity grid.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np

from replay.motion import min_jerk
from replay.pipelines.base import Context, Observation

PHASES = ("wait", "reach", "grasp", "carry", "place", "return")
RULES = ("left-first", "right-first", "nearest-first", "random")
PRESENT_M = 0.03
P_OFF_RULE = 0.25  # chance that a choice ignores the participant's rule
#: simple visual reaction time (s), drawn per participant (Welford 1980: about 0.2 s in adults)
REACTION_S = (0.15, 0.25)
#: probability of yielding to the robot, drawn per participant: our assumption (see the docstring)
WATCHFULNESS = (0.3, 0.9)
#: the robot "heads for" an object when its velocity is within ~14° of the direction to it (the
#: objects, 12.5 cm apart, are ~16° apart seen from the robot's home) ...
HEADING_COS = 0.97
#: ... and it moves faster than this (m/s); velocity from its positions ``VELOCITY_WINDOW_S`` apart
MIN_SPEED = 0.05
VELOCITY_WINDOW_S = 0.1
#: the partner knobs of a sensitivity grid: multipliers of the population values (1 = default)
PARTNER_KNOBS = {
    "reaction": "multiplies the participant's delay in seeing the robot's motion (1: 150-250 ms "
    "drawn per participant, simple visual reaction times, Welford 1980)",
    "watchfulness": "multiplies the probability that the participant yields when seeing the robot "
    "head for their object (1: 0.3-0.9 drawn per participant, our assumption; capped at 1; "
    "monitoring a partner: Sebanz et al. 2006)",
}


def check_partner(partner: dict[str, float] | None) -> dict[str, float]:
    """The partner overrides as plain floats ({} for None); unknown knobs and negative values raise."""
    out = {}
    for k, v in dict(partner or {}).items():
        if k not in PARTNER_KNOBS:
            raise ValueError(f"unknown pick-and-place partner knob {k!r}; known: {', '.join(PARTNER_KNOBS)}")
        if not float(v) >= 0.0:
            raise ValueError(f"partner knob {k!r} must be a multiplier >= 0, not {v!r}")
        out[k] = float(v)
    return out


@dataclass(frozen=True)
class Style:
    """One participant's habits: durations (s), probabilities (per reach), the choice rule."""

    reach_s: float
    p_change: float
    grasp_s: float
    place_s: float
    rule: str
    reaction_s: float = 0.2
    watchfulness: float = 0.6


def participant_style(participant: int, seed: int = 0, partner: dict[str, float] | None = None) -> Style:
    """The participant's style from their own generator; ``partner`` multiplies ``reaction_s`` and
    ``watchfulness`` (capped at 1). The watching parameters are drawn after the older ones, so
    those are what they were."""
    knobs = check_partner(partner)
    rng = np.random.default_rng([seed, participant, 0xACE])
    style = dict(
        reach_s=float(rng.uniform(0.8, 1.2)),
        p_change=float(rng.uniform(0.05, 0.3)),
        grasp_s=float(rng.uniform(0.3, 0.5)),
        place_s=float(rng.uniform(0.3, 0.5)),
        rule=RULES[int(rng.integers(len(RULES)))],
    )
    reaction = float(rng.uniform(*REACTION_S)) * knobs.get("reaction", 1.0)
    watch = min(1.0, float(rng.uniform(*WATCHFULNESS)) * knobs.get("watchfulness", 1.0))
    return Style(**style, reaction_s=reaction, watchfulness=watch)


def perceived_goal(
    ee_then: np.ndarray, ee_before: np.ndarray, dt_s: float, holding: bool, objects: dict[str, np.ndarray]
) -> str:
    """The object (id, or "") the robot seems to head for: its end effector moved from
    ``ee_before`` to ``ee_then`` (m, world frame) in ``dt_s``; ``objects`` are the candidates."""
    if holding or dt_s <= 0 or not objects:
        return ""
    v = (np.asarray(ee_then) - np.asarray(ee_before)) / dt_s
    speed = float(np.linalg.norm(v))
    if speed < MIN_SPEED:
        return ""
    best, best_cos = "", HEADING_COS
    for k, pos in objects.items():
        to = np.asarray(pos) - np.asarray(ee_then)
        n = float(np.linalg.norm(to))
        cos = 1.0 if n < 1e-6 else float(v @ to) / (speed * n)
        if cos > best_cos:
            best, best_cos = k, cos
    return best


@dataclass(frozen=True)
class Resume:
    """A hand-over's person in the middle of a trial: what ``PickAndPlaceHuman`` would hold after
    its act at the tick before the hand-over (rebuilt from a recording by
    ``replay.studies.pick_and_place.handover``). Times are s on the log's clock, positions m in
    the world frame.

    ``move`` is the movement under way: its start and goal positions, its start time and duration;
    ``until`` ends a grasp or a place; ``seen`` is what the person saw of the robot before the
    hand-over (times, end-effector positions, whether the gripper was closed); ``seed`` seeds the
    choices the recording cannot tell (the generator is not the recorded person's).
    ``reach_from``: the start (s) of a reach that has not changed course by ``now`` (the hand-over
    tick, s); whether and when it will is drawn as for a new reach, a change already due dropped."""

    phase: str
    target: str
    pos: tuple[float, float, float]
    t0: float
    start_delay: float | None = None  # None: drawn as at a trial's start
    move: tuple[tuple[float, ...], tuple[float, ...], float, float] | None = None
    until: float = 0.0
    change_at: float | None = None
    seen_t: tuple[float, ...] = ()
    seen: tuple[tuple[tuple[float, float, float], bool], ...] = ()
    decided: str = ""
    yielding: str = ""
    seed: int = 0
    now: float = 0.0
    reach_from: float | None = None


#: salt of a hand-over person's generator, so it is not any synthesised trial's
HAND_OVER_SALT = 0x4A4D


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
        partner: dict[str, float] | None = None,
        block: int = 0,
        style_given: Style | None = None,
        resume: Resume | None = None,
    ) -> None:
        self.participant, self.trial, self.seed = participant, trial, seed
        self.partner, self.block = check_partner(partner), int(block)
        #: a fitted style instead of the participant's drawn one (a hand-over's person; None: drawn)
        self.style_given = style_given
        #: a hand-over's person mid-trial (None: the trial starts afresh, today's behaviour)
        self.resume = resume
        self.objects = {k: np.asarray(v, dtype=float) for k, v in sorted(objects.items())}
        self.container = np.asarray(container, dtype=float) + np.array([0.0, 0.0, 0.05])
        self.rest = np.asarray(rest, dtype=float)

    def reset(self, ctx: Context) -> None:
        self.style = self.style_given or participant_style(self.participant, self.seed, self.partner)
        key = [self.seed, self.participant, self.trial] + ([self.block] if self.block else [])
        if self.resume is not None:  # what the recording cannot tell comes from another generator
            key = [*key, HAND_OVER_SALT, int(self.resume.seed)]
        self.rng = np.random.default_rng(key)
        self.pos = self.rest.copy()
        self.phase, self.target = "wait", ""
        self.t0 = None
        self.start_delay = float(self.rng.uniform(0.3, 0.6))
        self.move: tuple[np.ndarray, np.ndarray, float, float] | None = None  # start, goal, t0, T
        self.change_at: float | None = None
        self.until = 0.0
        self.seen_t: list[float] = []  # what the person has seen of the robot: times (s) ...
        self.seen: list[tuple[np.ndarray, bool]] = []  # ... end-effector position (m), holding
        self.robot_goal = ""  # the object the robot seems to head for, as seen reaction_s late
        self.decided = ""  # the object of this reach whose conflict the person has decided on
        self.yielding = ""  # the object the person waits for the robot to leave or take
        if self.resume is not None:
            self._resume(self.resume)

    def _resume(self, r: Resume) -> None:
        """Take up a recorded trial where the hand-over found it (``Resume``)."""
        self.pos = np.asarray(r.pos, dtype=float)
        self.phase, self.target, self.t0, self.until = r.phase, r.target, float(r.t0), float(r.until)
        if r.start_delay is not None:
            self.start_delay = float(r.start_delay)
        if r.move is not None:
            start, goal, t0, dur = r.move
            self.move = (np.asarray(start, dtype=float), np.asarray(goal, dtype=float), float(t0), float(dur))
        self.change_at = r.change_at
        if r.reach_from is not None and self.rng.random() < self.style.p_change:
            at = r.reach_from + float(self.rng.uniform(0.3, 0.6)) * self.style.reach_s
            self.change_at = at if at >= r.now else None
        self.seen_t = [float(t) for t in r.seen_t]
        self.seen = [(np.asarray(p, dtype=float), bool(h)) for p, h in r.seen]
        self.decided, self.yielding = r.decided, r.yielding

    # -- helpers --------------------------------------------------------------------------

    def _present(self, obs: Observation) -> list[str]:
        out = []
        for k, home in self.objects.items():
            pose = obs.get(f"objects/{k}/pose")
            if pose is None or np.linalg.norm(pose[:3] - home) < PRESENT_M:
                out.append(k)
        return out

    def _watch(self, t: float, obs: Observation, present: list[str]) -> None:
        """Record the robot's end effector and update ``robot_goal`` from what was seen
        ``reaction_s`` ago."""
        ee, grip = obs.get("robot/ee_pose"), obs.get("robot/gripper")
        if ee is None:
            return
        self.seen_t.append(t)
        self.seen.append((np.asarray(ee[:3], dtype=float), grip is not None and grip[0] > 0.5))
        then = t - self.style.reaction_s
        i = bisect.bisect_right(self.seen_t, then) - 1
        j = bisect.bisect_right(self.seen_t, then - VELOCITY_WINDOW_S) - 1
        if i < 0 or j < 0 or i == j:
            self.robot_goal = ""
            return
        cand = {k: self.objects[k] for k in present}
        (e1, holding), (e0, _) = self.seen[i], self.seen[j]
        self.robot_goal = perceived_goal(e1, e0, self.seen_t[i] - self.seen_t[j], holding, cand)

    def _yields(self) -> bool:
        """One draw: does the person yield this time? (No draw for a person who never does, so
        such a person's trials are those of a person who ignores the robot.)"""
        if self.style.watchfulness <= 0.0:
            return False
        return bool(self.rng.random() < self.style.watchfulness)

    def _choose(self, present: list[str], exclude: str = "") -> str:
        cand = [k for k in present if k != exclude]
        if not cand:
            return ""
        if self.robot_goal in cand and len(cand) > 1 and self._yields():
            cand.remove(self.robot_goal)  # leave the robot the object it is going for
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
        self.phase, self.target, self.decided = "reach", target, ""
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
        self._watch(t, obs, present)
        if self.yielding:
            self._wait_for_robot(t, obs, present)
        elif self.phase == "reach" and self._conflict(t, present):
            pass  # yielded: turned to another object or stopped
        elif self.phase == "wait" and self.move is None:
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

    def _conflict(self, t: float, present: list[str]) -> bool:
        """The robot seems to head for the object of this reach: decide once whether to yield;
        True when the person yielded (another reach begun, or stopped to wait)."""
        if self.robot_goal != self.target or self.decided == self.target or self.target not in present:
            return False
        self.decided = self.target
        if not self._yields():
            return False
        others = [k for k in present if k != self.target]
        if others:
            other = self._choose(others)
            self.target, self.decided, self.change_at = other, "", None
            self._go(t, self.objects[other], 0.8 * self.style.reach_s)
            self._moved(t)
        else:  # nothing else to take: stop where the hand is and wait
            self.yielding, self.phase, self.target = self.target, "wait", ""
            self.move = (self.pos.copy(), self.pos.copy(), t, 1.0)
        return True

    def _wait_for_robot(self, t: float, obs: Observation, present: list[str]) -> None:
        """Waiting for the robot: go on once it has taken the object or heads elsewhere."""
        obj = self.yielding
        if obj not in present:
            self.yielding = ""
            self._next(t, obs)
        elif self.robot_goal != obj:
            self.yielding = ""
            self._reach(t, obj)
            self.decided = obj  # seen once: the person does not stop for it again on this reach
