"""A reaching log continued in closed loop from a tick (``replay run LOG --closed-loop --from S``).

The world at the tick comes from the log: the hand's and the end effector's last positions (m,
world frame; the robot at its home where the log has no ``robot/ee_pose``), and the objects not yet
``taken``. The person continues toward the object the recording's events name: the last
``change_of_mind`` at or before the tick, else the ``target`` event (the recorded choice). A log
without such events is inferred from the hand's way so far (the object best in line with it from
the rest position); a hand still at rest then leaves the choice to the person model, drawn from the
run's seed. Their style is the fitted one (``duration_s``,
``curvature``, ``noise_m``, ``p_change`` from ``replay fit-partner``), or, without a partner file, the
simulated participant the log's metadata names.

A reach under way at the tick is continued, not restarted: its onset is found from how far along
the line from the rest position to the target the hand has come (the minimum-jerk profile inverted
with the style's duration), so position and speed carry on smoothly. After a change of mind the
person re-plans from where the hand is (the closed-loop person's own way of re-planning). A hand
still at rest starts at the ``target`` event's time, or at the tick if that is past.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from replay.engine import scenario_from_log
from replay.handover import HandOver
from replay.log import Log
from replay.motion import min_jerk

from .fit import REST_S
from .human import HAND_REST, ROBOT_HOME, YIELD_M, ReachingHuman, Style, participant_style, partner_knobs
from .world import ReachingWorld, WorldState

MOVED_M = 0.01  # m from rest: a reach is under way


def _last(log: Log, name: str, t_ns: int, default: tuple[float, float, float]) -> np.ndarray:
    """A stream's last position (m) stamped at or before ``t_ns``, else ``default``."""
    s = log.streams.get(name)
    if s is None or not len(s):
        return np.array(default, dtype=float)
    i = int(np.searchsorted(s.t_ns, t_ns, side="right")) - 1
    return np.asarray(s.values[max(i, 0), :3], dtype=float)


def _style(log: Log, partner: Mapping[str, float] | None) -> Style:
    """The fitted style, its missing parameters from the log's simulated participant."""
    meta = log.metadata
    knobs = partner_knobs(meta.get("partner"))
    drawn = participant_style(
        int(meta.get("participant", 1) or 1), int(meta.get("seed", 0) or 0), knobs["speed"]
    )
    if partner is None:
        return drawn
    return Style(
        float(partner.get("duration_s", drawn.duration_s)),
        float(partner.get("curvature", drawn.curvature)),
        float(partner.get("noise_m", drawn.noise_m)),
        float(partner.get("p_change", drawn.p_change)),
    )


def _onset(hand: np.ndarray, rest: np.ndarray, goal: np.ndarray, t_s: float, duration: float) -> float:
    """The start (s) of a minimum-jerk reach from ``rest`` to ``goal`` that is at ``hand`` at ``t_s``:
    the profile's progress along the line inverted by bisection (it is monotone)."""
    d = goal - rest
    progress = float(np.clip(np.dot(hand - rest, d) / max(np.dot(d, d), 1e-12), 0.0, 1.0))
    lo, hi = 0.0, 1.0
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if min_jerk(np.array([mid]))[0] < progress else (lo, mid)
    return t_s - 0.5 * (lo + hi) * duration


def _heading(objects: dict, rest: np.ndarray, hand: np.ndarray, moved: bool) -> str | None:
    """Where no event names the target: the object best in line with the hand's way from its rest
    position (cosine of the angle), once it has moved; None while it rests."""
    if not moved:
        return None
    way = hand - rest

    def cosine(k: str) -> float:
        d = np.array(objects[k]) - rest
        return float(np.dot(way, d) / max(np.linalg.norm(way) * np.linalg.norm(d), 1e-12))

    return max(sorted(objects), key=cosine)


def hand_over(log: Log, t_ns: int, partner: Mapping[str, float] | None, seed: int) -> HandOver:
    """The world's state and the person of ``log`` at tick ``t_ns`` (``Scenario.hand_over``)."""
    task = scenario_from_log(log)
    task.setdefault("robot_home", list(ROBOT_HOME))
    objects = {k: tuple(float(x) for x in v) for k, v in task["objects"].items()}
    if not objects:
        raise ValueError("the log has no objects (objects/<id>/pose or its scenario description)")
    style = _style(log, partner)
    before = [e for e in log.events if e.t_ns <= t_ns]
    taken = [(str(e.data["object"]), str(e.data.get("by", ""))) for e in before if e.kind == "taken"]
    remaining = tuple(sorted(o for o in objects if o not in {k for k, _ in taken}))
    hand = _last(log, "hand/pose", t_ns, HAND_REST)
    ee = _last(log, "robot/ee_pose", t_ns, tuple(task["robot_home"]))
    state = WorldState(t_ns, tuple(hand), tuple(ee), remaining, tuple(taken))

    choices = [e for e in log.events if e.kind in ("target", "change_of_mind") and "object" in e.data]
    changed = [e for e in choices if e.kind == "change_of_mind" and e.t_ns <= t_ns]
    chosen = changed[-1] if changed else next((e for e in choices if e.kind == "target"), None)
    if chosen is not None and str(chosen.data["object"]) not in objects:
        raise ValueError(f"the target event names object {chosen.data['object']!r}, not in the log")
    hand_log = log.streams.get("hand/pose")
    first = int(hand_log.t_ns[0]) if hand_log is not None and len(hand_log) else t_ns
    early = hand_log.values[hand_log.t_ns < first + int(REST_S * 1e9), :3] if hand_log is not None else []
    rest = np.median(early, axis=0) if len(early) else np.array(HAND_REST)
    t_s = t_ns / 1e9
    moved = bool(np.linalg.norm(hand - rest) > MOVED_M)
    target = str(chosen.data["object"]) if chosen is not None else _heading(objects, rest, hand, moved)
    if target is None:  # at rest, and no event says what they will reach for: the person chooses
        resume = (None, tuple(hand), t_s + 0.3)  # and starts as the closed loop's person does
    elif changed:  # a second movement was superposed: re-plan from where the hand is
        resume = (target, tuple(hand), t_s)
    elif moved:
        resume = (target, tuple(rest), _onset(hand, rest, np.array(objects[target]), t_s, style.duration_s))
    else:
        resume = (target, tuple(hand), max(t_s, chosen.t_ns / 1e9) if chosen is not None else t_s)
    knobs = partner_knobs(log.metadata.get("partner"))
    human = ReachingHuman(
        int(log.metadata.get("participant", 1) or 1),
        seed,
        yield_m=YIELD_M * knobs["yield_distance"],
        objects=dict(objects),
        style_given=style,
        resume=resume,
    )
    return HandOver(ReachingWorld(objects, noise_m=style.noise_m), human, task, state)


__all__ = ["hand_over"]
