"""The pick-and-place person fitted to recorded trials (``replay fit-partner LOGS``).

The recording is read on the person's own clock: the hand's sample at time σ is where the
simulated person put it when it acted at σ − Δt (one tick, Δt, earlier; the world records the
action at the next tick), and an event the person caused (``target``, ``change_of_mind``,
``grasp`` and ``place`` by the human) at E is their decision at E − Δt. Times below are these
*act times*, s from the log's first sample; positions are m in the world frame.

Per trial, the hand's path is cut into movements at the person's events: a reach from each
``target`` event, a new reach from each ``change_of_mind``, the carry from the hand's first motion
after its ``grasp`` to the container (5 cm above it), a return to rest after the last ``place``
(or once the target has been taken and nothing is left). Each movement is a minimum-jerk
movement from where the hand was to its goal (``human.PickAndPlaceHuman``, Flash & Hogan 1985);
its duration is fitted by least squares (``scipy.optimize.least_squares``) to the hand's
positions, and the carry's start with it. Per participant (:func:`fit`):

- ``reach_s`` (s): the mean over completed movements of duration / nominal factor (1 a reach,
  0.8 a change of course, 1.1 a carry); the person's ±15 % per movement averages out;
- ``grasp_s`` (s): from the reach's end (the ``grasp`` event) to the carry's start, less half a
  tick (the person moves on at the first tick after the grasp time);
- ``place_s`` (s): from the place's start (the carry's end, or the tick ``container/busy`` clears)
  to the ``place`` event, less half a tick;
- ``reaction_s`` (s) and ``watchfulness``: from what the robot seemed to head for
  (``human.perceived_goal`` on ``robot/ee_pose`` and ``robot/gripper``). A change of course is a
  *yield* when the robot's seen goal switched to the object the hand was going for a whole number
  k of ticks before it (k Δt in the 0.05–0.5 s a reaction can take), or on the reach's first tick;
  its reaction is (k − ½) Δt. ``watchfulness`` is the proportion of the reaches during which the
  robot was seen (with the fitted reaction) heading for their object that ended in a yield (a
  change of course, or the hand stopping mid-reach);
- ``p_change``: the other changes of course, as a proportion of the reaches begun with another
  object still on the table;
- ``rule``: the index into ``human.RULES`` of the choice rule most likely under the person's
  model (the rule's pick with probability 0.75 + 0.25/n, any of the n candidates 0.25/n; the
  ``random`` rule 1/n), over the choices with two or more objects on the table; a category, so
  its ``se`` is NaN.

Not identifiable from a recording, left to the population: the spread of the movement durations
(±15 %, one draw per movement), the start delay (one draw per trial), the quarter of choices off
the rule (``P_OFF_RULE``), and whether the person left the robot its object when choosing (a
choice made without the robot's object looks the same). Pick-and-place records no force, so no
force style is fitted. Yields are few (2 to 10 in ten trials), so ``reaction_s`` and
``watchfulness`` rest on few events: NaN (the population value) where there are none; without
``robot/ee_pose`` no change of course can be told to be a yield, and all count toward ``p_change``.
A stop, an arrival and the carry's first motion are read as the hand standing exactly still
(``STILL_M``), as the synthetic hand does; a recording with sensor noise needs its hand smoothed
first, or its stops (yields with nothing else left) go unseen.

Quality, per participant: the residual RMS of the movement fits (m); and each trial predicted
from the others' parameters: its movements' durations (s, mean |error|), its paths drawn with
those durations from their own starts (m, RMS), and its grasp and place times (s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from replay.log import Log
from replay.motion import min_jerk
from replay.partner_fit import Estimate, FitError, mean_estimate, proportion_estimate

from .human import P_OFF_RULE, PRESENT_M, RULES, VELOCITY_WINDOW_S, perceived_goal
from .scenario import CONTAINER, HAND_REST, OBJECTS

#: the hand's goal at the container: 5 cm above it (``PickAndPlaceHuman``)
CONTAINER_LIFT_M = 0.05
#: nominal duration of each kind of movement, in reach durations (``PickAndPlaceHuman``)
FACTORS = {"reach": 1.0, "change": 0.8, "carry": 1.1, "return": 1.0}
#: a hand that moved less than this (m) in a tick stands still: a recording with sensor noise never
#: does, so its stops and the carry's start are not seen that way (the carry's start is then fitted)
STILL_M = 1e-9
#: the reaction times (s) a yield is searched for: wider than the population's 0.15-0.25 s
REACTION_RANGE_S = (0.05, 0.5)
#: the population's mean reaction (s), used to pick among several candidate switches
REACTION_MEAN_S = 0.2
DURATION_BOUNDS_S = (0.1, 5.0)


@dataclass
class Move:
    """One movement of the hand: its kind (``FACTORS``), what it went for, its start (act time,
    s), start and goal positions (m), the act time of its last sample (s), whether it reached its
    goal (and whether the person's grasp event ended it), and, fitted, its duration (s) and
    residuals (m, (N, 3))."""

    kind: str
    target: str
    a0: float
    start: np.ndarray
    goal: np.ndarray
    a_end: float = math.nan
    complete: bool = False
    grasped: bool = False  # a reach that ended in the person's grasp event
    stopped: float = math.nan  # act time the hand stopped mid-reach (a yield with nothing else left)
    duration: float = math.nan
    residuals: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))


@dataclass
class Trace:
    """One trial as the fit reads it (act times s from the log's first sample; m, world frame).

    ``hand`` is indexed by act time ``ta`` (= sample time − Δt); the world's observations
    (``ee``, ``holding``, ``poses``, ``busy``) by sample time ``ts``, which is also the act time at
    which the person saw them."""

    path: str
    start_ns: int
    dt: float
    ts: np.ndarray
    ta: np.ndarray
    hand: np.ndarray
    events: list[tuple[float, str, dict]]
    homes: dict[str, np.ndarray]
    container: np.ndarray
    rest: np.ndarray
    ee: np.ndarray | None
    holding: np.ndarray | None
    poses: dict[str, np.ndarray]
    busy: np.ndarray | None
    grasped_at: dict[str, float] = field(default_factory=dict)  # s, each object's first grasp event
    moves: list[Move] = field(default_factory=list)
    grasps: list[tuple[float, float]] = field(default_factory=list)  # (reach end, carry start)
    places: list[tuple[float, float]] = field(default_factory=list)  # (place start, place end)
    choices: list[tuple[float, str, list[str], np.ndarray]] = field(default_factory=list)
    changes: list[tuple[float, str, str, float]] = field(default_factory=list)  # a, from, to, reach a0

    def at(self, a: float) -> int:
        """Index into the observations of the last sample at or before act time ``a``."""
        return int(np.searchsorted(self.ts, a + 1e-9, side="right")) - 1

    def hand_at(self, a: float) -> np.ndarray:
        """Where the person put the hand at act time ``a`` (the last act at or before it)."""
        i = int(np.searchsorted(self.ta, a + 1e-9, side="right")) - 1
        return self.hand[max(i, 0)]

    def present(self, a: float) -> list[str]:
        """The objects on the table (within ``PRESENT_M`` of their place) as seen at act time ``a``;
        an object without a pose stream is on the table until its first ``grasp`` event."""
        k = self.at(a)
        out = []
        for o in sorted(self.homes):
            p = self.poses.get(o)
            if p is None:
                if self.grasped_at.get(o, math.inf) > a + 1e-9:
                    out.append(o)
            elif k < 0 or np.linalg.norm(p[k] - self.homes[o]) < PRESENT_M:
                out.append(o)
        return out

    def robot_goal(self, a: float, reaction: float, present: list[str] | None = None) -> str:
        """What the person at act time ``a`` takes the robot to head for, seeing it ``reaction`` s
        late (``PickAndPlaceHuman._watch``); "" without ``robot/ee_pose``."""
        if self.ee is None:
            return ""
        then = a - reaction
        i = int(np.searchsorted(self.ts, then, side="right")) - 1
        j = int(np.searchsorted(self.ts, then - VELOCITY_WINDOW_S, side="right")) - 1
        if i < 0 or j < 0 or i == j or self.ts[i] > a:
            return ""
        cand = {o: self.homes[o] for o in (self.present(a) if present is None else present)}
        holding = bool(self.holding[i]) if self.holding is not None else False
        return perceived_goal(self.ee[i], self.ee[j], float(self.ts[i] - self.ts[j]), holding, cand)


# -- reading a log ------------------------------------------------------------------------------


def _positions(log: Log, name: str, ts_ns: np.ndarray) -> np.ndarray | None:
    """A stream's first three columns at the sample times ``ts_ns`` (its last sample at or before
    each, zero-order hold), or None without it."""
    s = log.streams.get(name)
    if s is None or not len(s):
        return None
    idx = np.clip(np.searchsorted(s.t_ns, ts_ns, side="right") - 1, 0, None)
    return np.asarray(s.values[idx], dtype=float)


def _task(log: Log) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """The objects' places, the container and the hand's rest (m, world frame), from the log's
    scenario description, else the study's layout."""
    task = dict(log.metadata.get("scenario_description") or {})
    homes = {k: np.asarray(v, dtype=float) for k, v in (task.get("objects") or OBJECTS).items()}
    container = np.asarray(task.get("container", CONTAINER), dtype=float)
    rest = np.asarray(task.get("hand_rest", HAND_REST), dtype=float)
    return homes, container, rest


def read_trace(path: str, log: Log, until_ns: int | None = None) -> Trace:
    """A trial's recording up to (and with) the sample at ``until_ns`` (None: all of it), cut into
    movements (``Trace.moves``). A log without ``hand/pose`` or without the person's events raises
    ``FitError``."""
    hand = log.streams.get("hand/pose")
    if hand is None or len(hand) < 3:
        raise FitError(path, "no hand/pose stream (the pick-and-place fit needs the hand's path)")
    kinds = {e.kind for e in log.events}
    if not kinds & {"target", "change_of_mind"}:
        raise FitError(path, "no target event (the fit needs the person's choices: target, grasp, place)")
    start = int(hand.t_ns[0])
    end = int(hand.t_ns[-1]) if until_ns is None else int(until_ns)
    keep = hand.t_ns <= end
    ts_ns = hand.t_ns[keep]
    dt = float(np.median(np.diff(hand.t_ns))) / 1e9
    ts = (ts_ns - start) / 1e9
    homes, container, rest = _task(log)
    ee = _positions(log, "robot/ee_pose", ts_ns)
    grip = _positions(log, "robot/gripper", ts_ns)
    busy = _positions(log, "container/busy", ts_ns)
    poses = {o: p for o in homes if (p := _positions(log, f"objects/{o}/pose", ts_ns)) is not None}
    human_kinds = {"target", "change_of_mind", "grasp", "place"}
    events = [
        ((e.t_ns - start) / 1e9 - dt, e.kind, dict(e.data))
        for e in log.events
        if e.kind in human_kinds
        and e.t_ns <= end
        and (e.kind in ("target", "change_of_mind") or e.data.get("by") == "human")
    ]
    trace = Trace(
        path,
        start,
        dt,
        ts,
        ts - dt,
        np.asarray(hand.values[keep, :3], dtype=float),
        sorted(events, key=lambda e: (e[0], e[1] != "place")),
        homes,
        container + np.array([0.0, 0.0, CONTAINER_LIFT_M]),
        rest,
        None if ee is None else ee[:, :3],
        None if grip is None else grip[:, 0] > 0.5,
        {o: p[:, :3] for o, p in poses.items()},
        None if busy is None else busy[:, 0],
    )
    for e in sorted(log.events, key=lambda e: e.t_ns):
        obj = str(e.data.get("object", ""))
        if e.kind == "grasp" and e.t_ns <= end and obj not in trace.grasped_at:
            trace.grasped_at[obj] = (e.t_ns - start) / 1e9
    _segment(trace)
    return trace


# -- movements ----------------------------------------------------------------------------------


def _samples(tr: Trace, a0: float, a1: float) -> tuple[np.ndarray, np.ndarray]:
    """The hand's act times and positions in [a0, a1]."""
    keep = (tr.ta >= a0 - 1e-9) & (tr.ta <= a1 + 1e-9)
    return tr.ta[keep], tr.hand[keep]


def _path(a: np.ndarray, start: np.ndarray, goal: np.ndarray, a0: float, duration: float) -> np.ndarray:
    """Minimum-jerk positions (N, 3) at act times ``a`` of a movement begun at ``a0``."""
    return start + min_jerk((a - a0) / max(duration, 1e-3))[:, None] * (goal - start)


def _fit_duration(tr: Trace, m: Move, free_start: bool = False) -> None:
    """Least-squares duration (and, for a carry, start) of movement ``m`` from its samples."""
    a, pos = _samples(tr, m.a0, m.a_end)
    if len(a) < 3 or np.linalg.norm(m.goal - m.start) < 1e-3:
        return
    if free_start:

        def residual(x: np.ndarray) -> np.ndarray:
            return (_path(a, m.start, m.goal, x[0], x[1]) - pos).ravel()

        guess = [m.a0, 1.0]
        lo, hi = [m.a0 - tr.dt, DURATION_BOUNDS_S[0]], [m.a0 + 2 * tr.dt + 1e-6, DURATION_BOUNDS_S[1]]
        res = least_squares(residual, guess, bounds=(lo, hi), x_scale=[0.02, 0.1])
        # the person begins a movement at a tick: snap the start to it and fit the duration alone
        m.a0 = float(tr.ta[int(np.argmin(np.abs(tr.ta - float(res.x[0]))))])
        _fit_duration(tr, m)
        return
    else:

        def residual(x: np.ndarray) -> np.ndarray:
            return (_path(a, m.start, m.goal, m.a0, x[0]) - pos).ravel()

        res = least_squares(
            residual, [1.0], bounds=([DURATION_BOUNDS_S[0]], [DURATION_BOUNDS_S[1]]), x_scale=[0.1]
        )
    m.duration = float(res.x[-1])
    m.residuals = res.fun.reshape(-1, 3)


def _first_motion(tr: Trace, a0: float, a1: float) -> float:
    """The act time a movement begun in [a0, a1) began: the hand first moves one tick after it."""
    a, pos = _samples(tr, a0, a1)
    if len(a) < 2:
        return math.nan
    moved = np.nonzero(np.linalg.norm(np.diff(pos, axis=0), axis=1) > STILL_M)[0]
    return float(a[moved[0]]) if len(moved) else math.nan  # a[i + 1] moved: it began at a[i]


def _stop(tr: Trace, m: Move, a1: float) -> float:
    """The act time the hand stopped mid-movement (stood still one tick before reaching its goal),
    or NaN."""
    a, pos = _samples(tr, m.a0, a1)
    if len(a) < 2:
        return math.nan
    still = np.linalg.norm(np.diff(pos, axis=0), axis=1) <= STILL_M
    away = np.linalg.norm(pos[1:] - m.goal, axis=1) > 1e-4
    hit = np.nonzero(still & away)[0]
    return float(a[hit[0] + 1]) if len(hit) else math.nan


def _taken(tr: Trace, obj: str, a0: float, a1: float) -> float:
    """The first act time in (a0, a1] the person sees ``obj`` gone from its place, or NaN."""
    p = tr.poses.get(obj)
    if p is None:
        return math.nan
    keep = (tr.ts > a0 + 1e-9) & (tr.ts <= a1 + 1e-9)
    gone = np.nonzero(keep & (np.linalg.norm(p - tr.homes[obj], axis=1) >= PRESENT_M))[0]
    return float(tr.ts[gone[0]]) if len(gone) else math.nan


def _close(tr: Trace, m: Move, a_end: float) -> None:
    """End movement ``m`` at act time ``a_end`` (its last sample) and fit its duration."""
    m.a_end = a_end
    if m.kind in ("reach", "change"):
        m.stopped = _stop(tr, m, a_end)
        if math.isfinite(m.stopped):
            m.a_end = m.stopped - tr.dt
    _fit_duration(tr, m, free_start=m.kind == "carry")


def _arrival(tr: Trace, m: Move, a1: float) -> float:
    """The first act time in [m.a0, a1] the hand was at the movement's goal, or NaN."""
    a, pos = _samples(tr, m.a0, a1)
    at = np.nonzero(np.linalg.norm(pos - m.goal, axis=1) <= STILL_M)[0]
    return float(a[at[0]]) if len(at) else math.nan


def _heading(tr: Trace, began: float, a1: float, obj: str) -> Move:
    """The movement begun at ``began`` without an event: toward the container (the person thought
    they held the object the robot had) or back to rest, whichever the hand heads for by ``a1``."""
    start, end = tr.hand_at(began), tr.hand_at(a1)
    d = end - start

    def cos(goal: np.ndarray) -> float:
        g = goal - start
        return float(d @ g) / max(float(np.linalg.norm(d) * np.linalg.norm(g)), 1e-12)

    if cos(tr.container) > cos(tr.rest):
        return Move("carry", obj, began, start, tr.container)
    return Move("return", "", began, start, tr.rest)


def _end_reach(tr: Trace, m: Move, a1: float, moves: list[Move]) -> Move:
    """Close reach ``m`` with no grasp event before act time ``a1`` (the next event's, or the
    trace's end): the hand arrived and moved on (to the container, or back), or it was still on
    its way, or its object was taken with nothing else left (back to rest). The movement under way
    at ``a1``."""
    arrived = _arrival(tr, m, a1)
    if math.isfinite(arrived):
        m.complete = True
        _close(tr, m, arrived)
        began = _first_motion(tr, arrived, a1)
        if not math.isfinite(began):
            return m
        nxt = _heading(tr, began, a1, m.target)
        moves.append(nxt)
        return nxt
    gone = _taken(tr, m.target, m.a0, a1)
    if math.isfinite(gone):  # taken by the robot with nothing else left: back to rest
        _close(tr, m, gone - tr.dt)
        nxt = Move("return", "", gone, tr.hand_at(gone), tr.rest)
        moves.append(nxt)
        return nxt
    return m


def _segment(tr: Trace) -> None:
    """Cut the hand's path into movements at the person's events (module docstring)."""
    last = float(tr.ta[-1])
    moves: list[Move] = []
    carries: list[tuple[float, Move]] = []  # (reach end, carry): the carry's start is fitted
    current: Move | None = None
    for i, (a, kind, data) in enumerate(tr.events):
        obj = str(data.get("object", ""))
        if kind in ("target", "change_of_mind") and obj in tr.homes:
            if current is not None and current.kind in ("reach", "change") and not current.complete:
                if kind == "target":  # a change of course interrupts the reach; a new target follows one
                    current = _end_reach(tr, current, a - tr.dt, moves)
            if current is not None and not current.complete and not math.isfinite(current.a_end):
                _close(tr, current, a - tr.dt)
            cand = [o for o in tr.present(a) if o != (data.get("from") if kind == "change_of_mind" else None)]
            if kind == "change_of_mind":
                tr.changes.append(
                    (a, str(data.get("from", "")), obj, current.a0 if current is not None else a)
                )
            tr.choices.append((a, obj, cand, tr.hand_at(a - tr.dt)))
            current = Move(
                "change" if kind == "change_of_mind" else "reach", obj, a, tr.hand_at(a), tr.homes[obj]
            )
            moves.append(current)
        elif kind == "grasp" and current is not None and current.target == obj:
            current.complete = current.grasped = True
            _close(tr, current, a)
            began = _first_motion(tr, a, last)
            if math.isfinite(began):
                current = Move("carry", obj, began, tr.hand_at(began), tr.container)
                moves.append(current)
                carries.append((a, current))
        elif kind == "place" and current is not None and current.kind == "carry":
            _close(tr, current, a)
            current.complete = True
            tr.places.append((_place_start(tr, current), a))
            nxt = tr.events[i + 1] if i + 1 < len(tr.events) else None
            if nxt is None or nxt[0] > a + 1e-9 or nxt[1] != "target":
                current = Move("return", "", a, tr.hand_at(a), tr.rest)
                moves.append(current)
    if current is not None and current.kind in ("reach", "change") and not current.complete:
        current = _end_reach(tr, current, last, moves)
    if current is not None and not (current.complete and math.isfinite(current.a_end)):
        _close(tr, current, last)
    tr.moves = moves
    tr.grasps = [(a, m.a0) for a, m in carries]


def _place_start(tr: Trace, carry: Move) -> float:
    """The act time the place began: the first tick at or after the carry's end at which the
    container was free (``container/busy`` < 0.5)."""
    done = carry.a0 + carry.duration
    k = int(np.searchsorted(tr.ts, done - 1e-9, side="left"))
    if tr.busy is not None:
        while k < len(tr.ts) and tr.busy[k] >= 0.5:
            k += 1
    return float(tr.ts[min(k, len(tr.ts) - 1)])


# -- the robot as the person saw it -------------------------------------------------------------


def _reaction_ticks(tr: Trace) -> range:
    lo, hi = REACTION_RANGE_S
    return range(max(1, math.ceil(lo / tr.dt)), math.ceil(hi / tr.dt) + 1)


def yield_reaction(tr: Trace, a: float, obj: str, a0: float) -> float | None:
    """Whether a change of course at act time ``a`` away from ``obj`` (on a reach begun at
    ``a0``) was a yield to the robot: its reaction (s) when the robot's seen goal switched to
    ``obj`` k ticks before; NaN for a yield on the reach's first tick (the robot was already
    heading there: no reaction to time); None for a change of the person's own."""
    present = tr.present(a)
    if obj not in present:
        return None
    ks = list(_reaction_ticks(tr))
    # the seen goal with the last sample k ticks back: a reaction in ((k - 1) dt, k dt]
    seen = {k: tr.robot_goal(a, (k - 0.5) * tr.dt, present) == obj for k in [*ks, ks[-1] + 1]}
    if a - a0 <= tr.dt + 1e-9 and any(seen.values()):
        return math.nan
    switches = [k for k in ks if seen[k] and not seen[k + 1]]
    if not switches:
        return None
    k = min(switches, key=lambda k: abs((k - 0.5) * tr.dt - REACTION_MEAN_S))
    return (k - 0.5) * tr.dt


def opportunities(tr: Trace, reaction: float) -> list[tuple[Move, float, bool]]:
    """Each reach during which the person (seeing ``reaction`` s late) saw the robot head for its
    object: the reach, the act time, and whether the person yielded (a yield-like change of course
    within a tick of it, or the hand stopping there)."""
    yields = {round(a / tr.dt) for a, frm, _, a0 in tr.changes if yield_reaction(tr, a, frm, a0) is not None}
    out = []
    moves = tr.moves
    for i, m in enumerate(moves):
        if m.kind not in ("reach", "change"):
            continue
        nxt = moves[i + 1].a0 if i + 1 < len(moves) and moves[i + 1].kind in ("reach", "change") else m.a_end
        end = m.stopped if math.isfinite(m.stopped) else nxt
        for a in tr.ta[(tr.ta >= m.a0 + tr.dt - 1e-9) & (tr.ta <= end + 1e-9)]:
            if tr.robot_goal(float(a), reaction) == m.target:
                k = round(float(a) / tr.dt)
                hit = bool({k - 1, k, k + 1} & yields) or (
                    math.isfinite(m.stopped) and abs(m.stopped - a) <= tr.dt
                )
                out.append((m, float(a), hit))
                break
    return out


# -- choices ------------------------------------------------------------------------------------


def rule_loglik(tr: Trace, rule: str) -> float:
    """The log-likelihood of the trial's informative choices (two or more candidates) under a
    choice rule (module docstring)."""
    ll = 0.0
    for _, chosen, cand, pos in tr.choices:
        if len(cand) < 2 or chosen not in cand:
            continue
        n = len(cand)
        if rule == "random":
            ll += math.log(1.0 / n)
            continue
        if rule == "left-first":
            pick = min(cand, key=lambda k: tr.homes[k][1])
        elif rule == "right-first":
            pick = max(cand, key=lambda k: tr.homes[k][1])
        else:
            pick = min(cand, key=lambda k: float(np.linalg.norm(tr.homes[k] - pos)))
        ll += math.log((1 - P_OFF_RULE) * (chosen == pick) + P_OFF_RULE / n)
    return ll


# -- per trial and per participant --------------------------------------------------------------


@dataclass(frozen=True)
class TrialFit:
    """One trial's values: per-movement durations in reach units, grasp and place times (s),
    reactions (s), the change counts, and the residuals (m)."""

    trace: Trace
    reach_units: list[float]
    grasp: list[float]
    place: list[float]
    reactions: list[float]
    own_changes: int
    reaches_with_choice: int
    residuals: np.ndarray


def fit_trial(path: str, log: Log) -> TrialFit:
    """One trial's movements, times and changes of course (``read_trace``)."""
    tr = read_trace(path, log)
    done = [m for m in tr.moves if m.complete and math.isfinite(m.duration)]
    reactions, own = [], 0
    for a, frm, _, a0 in tr.changes:
        r = yield_reaction(tr, a, frm, a0)
        if r is None:
            own += 1
        elif math.isfinite(r):
            reactions.append(r)
    for m in tr.moves:  # a hand stopped mid-reach: a yield with nothing else to take
        if math.isfinite(m.stopped):
            r = yield_reaction(tr, m.stopped, m.target, m.a0)
            if r is not None and math.isfinite(r):
                reactions.append(r)
    began = sum(1 for m in tr.moves if m.kind == "reach" and len(tr.present(m.a0)) >= 2)
    fitted = [m.residuals for m in tr.moves if len(m.residuals)]
    return TrialFit(
        tr,
        [m.duration / FACTORS[m.kind] for m in done],
        [c - g - tr.dt / 2 for g, c in tr.grasps if c - g > 0],
        [e - s - tr.dt / 2 for s, e in tr.places if e - s > 0],
        reactions,
        own,
        began,
        np.concatenate(fitted) if fitted else np.zeros((0, 3)),
    )


def _mean(values: list[float]) -> float:
    return float(np.mean(values)) if values else math.nan


def _ticked(e: Estimate, dt: float) -> Estimate:
    """A time measured in whole ticks: the same each trial when the person's time is, so its
    standard error is at least that of the tick's rounding (uniform over a tick: dt/√12)."""
    if e.n == 0:
        return e
    se = e.se if math.isfinite(e.se) else 0.0
    return Estimate(e.value, max(se, dt / math.sqrt(12)), e.n)


def _params(trials: list[TrialFit]) -> dict[str, Estimate]:
    """The participant's parameters from their trials' values (module docstring)."""
    dt = trials[0].trace.dt if trials else 0.0
    began = sum(t.reaches_with_choice for t in trials)
    flat = lambda name: [v for t in trials for v in getattr(t, name)]  # noqa: E731
    params = {
        "reach_s": mean_estimate(flat("reach_units")),
        "grasp_s": _ticked(mean_estimate(flat("grasp")), dt),
        "place_s": _ticked(mean_estimate(flat("place")), dt),
        "p_change": proportion_estimate(min(sum(t.own_changes for t in trials), began), began),
    }
    reactions = flat("reactions")
    params["reaction_s"] = _ticked(mean_estimate(reactions), dt)
    reaction = params["reaction_s"].value if reactions else REACTION_MEAN_S
    seen = [bool(hit) for t in trials for _, _, hit in opportunities(t.trace, reaction)]
    params["watchfulness"] = proportion_estimate(sum(seen), len(seen))
    scores = [sum(rule_loglik(t.trace, r) for t in trials) for r in RULES]
    informative = sum(1 for t in trials for *_, cand, _ in t.trace.choices if len(cand) >= 2)
    best = int(np.argmax(scores)) if informative else -1
    params["rule"] = Estimate(float(best) if best >= 0 else math.nan, math.nan, informative)
    return params


def _rms(r: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(r**2, axis=1)))) if len(r) else math.nan


def _heldout(trials: list[TrialFit]) -> dict[str, float]:
    """Each trial predicted from the others: durations, paths, grasp and place times."""
    dur, path, grasp, place = [], [], [], []
    for i, t in enumerate(trials):
        others = _params(trials[:i] + trials[i + 1 :])
        reach = others["reach_s"].value
        for m in t.trace.moves:
            if not (m.complete and math.isfinite(m.duration) and math.isfinite(reach)):
                continue
            pred = reach * FACTORS[m.kind]
            dur.append(abs(pred - m.duration))
            a, pos = _samples(t.trace, m.a0, m.a_end)
            path.append(_rms(_path(a, m.start, m.goal, m.a0, pred) - pos))
        grasp += [abs(others["grasp_s"].value - g) for g in t.grasp if math.isfinite(others["grasp_s"].value)]
        place += [abs(others["place_s"].value - p) for p in t.place if math.isfinite(others["place_s"].value)]
    return {
        "heldout_duration_abs_err_s": _mean(dur),
        "heldout_path_rms_m": _mean(path),
        "heldout_grasp_abs_err_s": _mean(grasp),
        "heldout_place_abs_err_s": _mean(place),
    }


def fit(trials: list[tuple[str, Log]]) -> tuple[dict[str, Estimate], dict[str, float]]:
    """One participant's pick-and-place style from their trials (``Scenario.fit_partner``)."""
    fitted = [fit_trial(path, log) for path, log in trials]
    params = _params(fitted)
    residuals = np.concatenate([t.residuals for t in fitted])
    quality = {
        "residual_rms_m": _rms(residuals),
        "movements_fitted": float(sum(len(t.reach_units) for t in fitted)),
        "yields": float(sum(len(t.reactions) for t in fitted)),
    }
    if len(fitted) > 1:
        quality.update(_heldout(fitted))
    return params, quality


__all__ = ["FACTORS", "Move", "Trace", "TrialFit", "fit", "fit_trial", "read_trace", "yield_reaction"]
