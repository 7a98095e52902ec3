"""A pick-and-place log continued in closed loop from a tick (``replay run LOG --closed-loop --from S``).

The world at the tick is the recording's (``PickAndPlaceWorld``'s state): the hand, the end
effector and the joints (m, world frame; rad), each object's position, who holds it (from the
``grasp`` and ``place`` events: the person, the robot, the container), and the robot's phase and
its timer (grasping for ``ROBOT_GRASP_S`` after its ``grasp`` event; placing for ``ROBOT_PLACE_S``
from the tick it reached the free container), and who is at the container. The recorded
``truth/robot_phase`` and ``truth/robot_target`` are used where the log has them, for the phases
that gate nothing.

The person continues from what the recording shows before the tick (``fit.read_trace`` on the
log up to the tick): the movement under way (a reach, a change of course, the carry, the return)
with its start, its goal and its duration fitted to the hand's path so far (the style's nominal
duration while less than a fifth of it has been seen); a grasp or a place under way with the
style's time for it from the tick it began; a hand stopped mid-reach for the robot (waiting for
it); what the person saw of the robot (``robot/ee_pose``, ``robot/gripper``) before the tick, and
whether the robot's heading for the object of this reach was already seen (decided on). Their
style is the fitted one (``reach_s``, ``grasp_s``, ``place_s``, ``p_change``, ``rule``,
``reaction_s``, ``watchfulness`` from ``replay fit-partner``), or, without a partner file, the
simulated participant the log's metadata names (with its partner knobs).

What the recording cannot tell is drawn from a generator seeded with the hand-over's seed: the
person's later choices, whether the reach under way will still change course, the durations of
later movements (±15 %) and the start delay when the person has not moved yet. So a hand-over
continues the recording exactly only until the person's next draw. A hand-over at the log's first
tick is the participant's trial from its start: without a partner file, the synthesised trial
itself (the same generator), so re-simulating a synthesised log from 0 s with the controller that
drove it gives it back.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace

import numpy as np

from replay.handover import HandOver
from replay.log import Event, Log

from .fit import FACTORS, Move, Trace, read_trace
from .human import PHASES, RULES, PickAndPlaceHuman, Resume, Style, check_partner, participant_style
from .scenario import (
    CONTAINER,
    HAND_REST,
    OBJECTS,
    PLACE_RADIUS,
    ROBOT_GRASP_S,
    ROBOT_HOME,
    ROBOT_PLACE_S,
    PickAndPlaceWorld,
    WorldState,
    session_trial,
    task_description,
)

#: the fraction of a movement that must have been seen for its fitted duration to be used
SEEN_FRACTION = 0.2
#: how much of what the person saw of the robot a hand-over carries (s): more than any reaction
SEEN_S = 1.0


def partner_style(log: Log, partner: Mapping[str, float] | None) -> Style | None:
    """The fitted style, its missing (or NaN) parameters from the log's simulated participant;
    None without a partner (the participant's own style)."""
    if partner is None:
        return None
    meta = log.metadata
    drawn = participant_style(
        int(meta.get("participant", 1) or 1),
        int(meta.get("seed", 0) or 0),
        check_partner(meta.get("partner")),
    )

    def value(name: str, default: float) -> float:
        v = float(partner.get(name, math.nan))
        return v if math.isfinite(v) else default

    rule = value("rule", math.nan)
    return Style(
        reach_s=value("reach_s", drawn.reach_s),
        p_change=value("p_change", drawn.p_change),
        grasp_s=value("grasp_s", drawn.grasp_s),
        place_s=value("place_s", drawn.place_s),
        rule=RULES[int(round(rule))] if math.isfinite(rule) and 0 <= round(rule) < len(RULES) else drawn.rule,
        reaction_s=value("reaction_s", drawn.reaction_s),
        watchfulness=min(1.0, value("watchfulness", drawn.watchfulness)),
    )


def _sample(log: Log, name: str, t_ns: int) -> np.ndarray | None:
    """A stream's last row stamped at or before ``t_ns``, or None."""
    s = log.streams.get(name)
    if s is None or not len(s):
        return None
    i = int(np.searchsorted(s.t_ns, t_ns, side="right")) - 1
    return np.asarray(s.values[max(i, 0)], dtype=float)


# -- the person ---------------------------------------------------------------------------------


def _duration(m: Move, a_now: float, nominal: float) -> float:
    """The movement's fitted duration once enough of it has been seen, else the nominal one."""
    if math.isfinite(m.duration) and (a_now - m.a0) >= SEEN_FRACTION * m.duration:
        return m.duration
    return nominal


def _next_tick(tr: Trace, a: float) -> float:
    """The first tick (act time, s) at or after ``a``, past the trace's end where need be."""
    k = int(np.searchsorted(tr.ts, a - 1e-9, side="left"))
    if k < len(tr.ts):
        return float(tr.ts[k])
    return float(tr.ts[-1]) + tr.dt * math.ceil((a - float(tr.ts[-1])) / tr.dt - 1e-6)


def _seen(tr: Trace, a_now: float, off: float) -> tuple[tuple[float, ...], tuple]:
    """What the person saw of the robot in the ``SEEN_S`` before the tick: times (s, the log's
    clock), end-effector positions (m) and whether the gripper was closed."""
    if tr.ee is None:
        return (), ()
    keep = (tr.ts <= a_now + 1e-9) & (tr.ts >= a_now - SEEN_S)
    holding = tr.holding if tr.holding is not None else np.zeros(len(tr.ts), dtype=bool)
    times = tuple(float(t) + off for t in tr.ts[keep])
    rows = tuple(
        (tuple(float(x) for x in p), bool(h)) for p, h in zip(tr.ee[keep], holding[keep], strict=True)
    )
    return times, rows


def person_resume(tr: Trace, style: Style, off: float, seed: int) -> Resume:
    """The person's state after their act at the tick before the hand-over (``Resume``), from the
    trial read up to the hand-over (``tr``; its times are s from the log's start, ``off`` the log's
    start in s on its clock)."""
    a_now = float(tr.ta[-1])  # the person's last act before the hand-over
    pos = tuple(float(x) for x in tr.hand[-1])
    seen_t, seen = _seen(tr, a_now, off)
    base = dict(pos=pos, t0=off, seen_t=seen_t, seen=seen, seed=seed, now=a_now + tr.dt + off)
    if not tr.moves:  # not moved yet: the start delay is drawn (at once if it is past)
        return Resume("wait", "", **base)
    m = tr.moves[-1]
    still = (pos, pos, a_now + off, 1.0)
    if m.kind in ("reach", "change"):
        if math.isfinite(m.stopped):  # stopped for the robot: waits for it to leave or take the object
            return Resume("wait", "", **base, move=(pos, pos, m.stopped + off, 1.0), yielding=m.target)
        dur = _duration(m, a_now, style.reach_s * FACTORS[m.kind])
        move = (tuple(m.start), tuple(m.goal), m.a0 + off, dur)
        arrived = _next_tick(tr, m.a0 + dur)
        if m.complete or arrived <= a_now + 1e-9:  # at the object, grasping (the grasp event, if any)
            until = (m.a_end if m.complete else arrived) + style.grasp_s
            if m.grasped and until <= a_now + 1e-9:  # over: the carry began at the last act, unseen yet
                carry = (pos, tuple(tr.container), a_now + off, style.reach_s * FACTORS["carry"])
                return Resume("carry", m.target, **base, move=carry)
            return Resume("grasp", m.target, **base, move=move, until=until + off)
        decided = any(
            tr.robot_goal(float(a), style.reaction_s) == m.target
            for a in tr.ta[(tr.ta >= m.a0 + tr.dt - 1e-9) & (tr.ta <= a_now + 1e-9)]
        )
        may_change = m.kind == "reach" and len(tr.present(m.a0)) >= 2
        return Resume(
            "reach",
            m.target,
            **base,
            move=move,
            decided=m.target if decided else "",
            reach_from=m.a0 + off if may_change else None,
        )
    if m.kind == "carry":
        dur = _duration(m, a_now, style.reach_s * FACTORS["carry"])
        move = (tuple(m.start), tuple(m.goal), m.a0 + off, dur)
        arrived = _next_tick(tr, m.a0 + dur)
        if arrived > a_now + 1e-9:
            return Resume("carry", m.target, **base, move=move)
        k = int(np.searchsorted(tr.ts, arrived - 1e-9))
        while tr.busy is not None and k < len(tr.ts) and tr.ts[k] <= a_now + 1e-9 and tr.busy[k] >= 0.5:
            k += 1
        if k >= len(tr.ts) or tr.ts[k] > a_now + 1e-9:  # at the container, waiting for the robot
            return Resume("wait", m.target, **base, move=move)
        return Resume("place", m.target, **base, move=move, until=float(tr.ts[k]) + style.place_s + off)
    dur = _duration(m, a_now, style.reach_s)  # the return to rest
    if _next_tick(tr, m.a0 + dur) <= a_now + 1e-9:
        return Resume("wait", "", **base, move=still)
    return Resume("return", "", **base, move=(tuple(m.start), tuple(m.goal), m.a0 + off, dur))


# -- the world ----------------------------------------------------------------------------------


def _holders(events: list[Event], ids: list[str]) -> dict[str, str]:
    """Who holds each object after ``events``: "", "human", "robot" or "container"."""
    holder = {k: "" for k in ids}
    for e in events:
        obj = str(e.data.get("object", ""))
        if obj in holder and e.kind == "grasp":
            holder[obj] = str(e.data.get("by", ""))
        elif obj in holder and e.kind == "place":
            holder[obj] = "container"
    return holder


def _robot(
    log: Log, t_ns: int, events: list[Event], holder: dict, human_placing: bool
) -> tuple[str, int, str]:
    """The robot's phase, its timer (ns) and who is at the container (``PickAndPlaceWorld.step``)."""
    truth = _sample(log, "truth/robot_phase", t_ns)
    free = PHASES[int(truth[0])] if truth is not None and 0 <= int(truth[0]) < len(PHASES) else "wait"
    if free in ("grasp", "place"):
        free = "carry" if any(h == "robot" for h in holder.values()) else "wait"
    placing = "human" if human_placing else ""
    if not any(h == "robot" for h in holder.values()):
        return free, 0, placing
    grasped = max(e.t_ns for e in events if e.kind == "grasp" and e.data.get("by") == "robot")
    if t_ns < grasped + int(ROBOT_GRASP_S * 1e9):
        return "grasp", grasped + int(ROBOT_GRASP_S * 1e9), placing
    ee = log.streams.get("robot/ee_pose")
    if ee is None:
        return "carry", 0, placing
    keep = (ee.t_ns > grasped) & (ee.t_ns <= t_ns)
    near = np.linalg.norm(ee.values[keep, :3] - np.array(CONTAINER), axis=1) < PLACE_RADIUS
    if not len(near) or not near[-1]:
        return "carry", 0, placing
    if human_placing:
        return "wait", 0, placing
    run = np.nonzero(~near)[0]
    arrived = int(ee.t_ns[keep][run[-1] + 1 if len(run) else 0])
    # it waited while the person placed: it began placing when the person's place ended
    began = max(
        [
            arrived,
            *(
                e.t_ns
                for e in events
                if e.kind == "place" and e.data.get("by") == "human" and e.t_ns >= arrived
            ),
        ]
    )
    return "place", began + int(ROBOT_PLACE_S * 1e9), "robot"


def world_state(
    log: Log, t_ns: int, ids: list[str], homes: dict, person: Resume | None, ik: bool
) -> WorldState:
    """The world's state at ``t_ns`` from the log's samples at or before it and its events."""
    events = [e for e in log.events if e.t_ns <= t_ns]
    holder = _holders(events, ids)
    phase = person.phase if person is not None else "wait"
    robot_phase, until, placing = _robot(log, t_ns, events, holder, phase == "place")
    hand = _sample(log, "hand/pose", t_ns)
    ee = _sample(log, "robot/ee_pose", t_ns)
    q = _sample(log, "robot/joints", t_ns)
    objects = {}
    for k in ids:
        pose = _sample(log, f"objects/{k}/pose", t_ns)
        objects[k] = pose[:3].copy() if pose is not None else np.asarray(homes[k], dtype=float)
    target = _sample(log, "truth/robot_target", t_ns)
    r_target = ids[int(target[0])] if target is not None and 0 <= int(target[0]) < len(ids) else ""
    return WorldState(
        t_ns,
        hand[:3].copy() if hand is not None else np.array(HAND_REST, dtype=float),
        ee[:3].copy() if ee is not None else np.array(ROBOT_HOME, dtype=float),
        q.copy() if (q is not None and ik) else np.zeros(7),
        objects,
        holder,
        robot_phase=robot_phase,
        robot_until=until,
        robot_target=r_target,
        human_phase=phase,
        human_target=person.target if person is not None else "",
        placing=placing,
        events=tuple(e for e in log.events if e.t_ns == t_ns),  # the recorder keeps those before
    )


def hand_over(log: Log, t_ns: int, partner: Mapping[str, float] | None, seed: int) -> HandOver:
    """The world's state and the person of ``log`` at tick ``t_ns`` (``Scenario.hand_over``)."""
    meta = dict(log.metadata)
    task = dict(meta.get("scenario_description") or task_description())
    homes = {k: tuple(float(x) for x in v) for k, v in (task.get("objects") or OBJECTS).items()}
    ids = sorted(homes)
    style = partner_style(log, partner)
    start = int(log.start_ns or t_ns)
    person = None
    if t_ns > start:
        tr = read_trace(str(meta.get("log_id", "the log")), log, until_ns=t_ns)
        drawn = participant_style(
            int(meta.get("participant", 1)), int(meta.get("seed", 0)), check_partner(meta.get("partner"))
        )
        person = person_resume(tr, style or drawn, tr.start_ns / 1e9, seed)
    trial, block = session_trial(meta)
    human = PickAndPlaceHuman(
        int(meta.get("participant", 1)),
        trial,
        int(meta.get("seed", 0)),
        homes,
        tuple(task.get("container", CONTAINER)),
        tuple(task.get("hand_rest", HAND_REST)),
        partner=meta.get("partner") or {},
        block=block,
        style_given=style,
        resume=person,
    )
    ik = "robot/joints" in log.streams
    world = PickAndPlaceWorld(ik=ik)
    state = world_state(log, t_ns, ids, homes, person, ik)
    if not ik:  # no joints recorded: the world's IK stays off, its joints at zero
        state = replace(state, q=np.zeros(7))
    return HandOver(world, human, task, state)


__all__ = ["hand_over", "partner_style", "person_resume", "world_state"]
