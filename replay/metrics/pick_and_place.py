"""Pick-and-place metrics (issue #6): collisions, each agent's idle time, and the ASL's intent.

The world of a pick-and-place run (``run.world``: synthesised, recorded or re-simulated) has
``hand/pose`` and ``robot/ee_pose`` (m), the truth streams ``truth/human_target``,
``truth/robot_target`` (object index, −1 none) and ``truth/human_phase``, ``truth/robot_phase``
(index into ``PHASES``: 0 is waiting), and ``grasp`` events. Task completion time is the generic
``task_completion_time`` (``trial_start`` to ``trial_end``). These definitions are ours, written
for the quantities the study names; the metrics are the same whichever DNF preset drove the robot.

Collisions follow the study's description: a 5 cm-radius sphere at the hand controller and one at
the end-effector tip; they collide when the spheres overlap, centres closer than 10 cm. Idle time
is counted from the trial's start, as the study defines it (time an agent is inactive), so a
person's or robot's wait before its first move counts.
"""

from __future__ import annotations

import numpy as np

from ..run import Run
from .registry import metric
from .signals import held_at

FAMILY = "pick-and-place"
#: the spheres at the hand controller and at the end-effector tip: 5 cm radius each, so they
#: overlap when their centres are closer than 2 × 5 cm
SPHERE_RADIUS_M = 0.05
CONTACT_M = 2 * SPHERE_RADIUS_M
#: the person's phase (``truth/human_phase``, an index into ``human.PHASES``) → where a collision
#: happened: waiting or reaching (0, 1), holding still at the grasped object (2), carrying, placing
#: or going back (3, 4, 5)
PHASE_GROUP = {0: "reaching", 1: "reaching", 2: "grasped", 3: "returning", 4: "returning", 5: "returning"}


def _truth(run: Run, name: str) -> tuple[np.ndarray, np.ndarray] | None:
    s = run.world.streams.get(name)
    return (s.t_ns, s.values[:, 0]) if s is not None and len(s) else None


def _robot_target(run: Run, t_ns: np.ndarray) -> np.ndarray | None:
    """The robot's target at ``t_ns``: the world's truth, else the run's ``command/target_id``
    (open loop: what the pipeline would have chosen, beside the recorded hand)."""
    s = run.world.streams.get("truth/robot_target")
    if "command/target_id" in run.outputs and run.config.mode == "open":
        s = run.outputs["command/target_id"]
    if s is None or not len(s):
        return None
    return np.nan_to_num(held_at(s, t_ns)[:, 0], nan=-1.0)


def _contests(run: Run) -> dict[float, int] | None:
    """Each contested object (index) → the tick index of the first moment the two spheres
    overlapped while both agents went for it; None when the run lacks the streams."""
    log = run.world
    if "hand/pose" not in log or "robot/ee_pose" not in log:
        return None
    hand = log["hand/pose"]
    if _truth(run, "truth/human_target") is None:
        return None
    t = hand.t_ns
    ee = held_at(log["robot/ee_pose"], t)[:, :3]
    h_tgt = np.nan_to_num(held_at(log["truth/human_target"], t)[:, 0], nan=-1.0)
    r_tgt = _robot_target(run, t)
    if r_tgt is None:
        return None
    close = np.linalg.norm(hand.values[:, :3] - ee, axis=1) < CONTACT_M
    hit = np.flatnonzero(close & (h_tgt >= 0) & (h_tgt == r_tgt))
    first: dict[float, int] = {}
    for k in hit:
        first.setdefault(float(h_tgt[k]), int(k))
    return first


@metric("pp_collisions", "count", FAMILY, lower_is_better=True)
def pp_collisions(run: Run) -> float:
    """Collisions in the trial: the 5 cm-radius spheres at the hand and at the end-effector tip
    overlap (centres closer than 10 cm) while both agents go for the same object; a contested
    grasp counts once (the number of objects contested that way)."""
    first = _contests(run)
    return float("nan") if first is None else float(len(first))


def _collisions_in(run: Run, group: str) -> float:
    """The collisions whose first overlap fell in the person's phase ``group`` (``PHASE_GROUP``)."""
    first = _contests(run)
    phase = run.world.streams.get("truth/human_phase")
    if first is None or phase is None or not len(phase):
        return float("nan")
    t = run.world["hand/pose"].t_ns
    ph = held_at(phase, t)[:, 0]
    return float(sum(PHASE_GROUP.get(int(ph[k]), "reaching") == group for k in first.values()))


@metric("pp_collisions_reaching", "count", FAMILY, lower_is_better=True)
def pp_collisions_reaching(run: Run) -> float:
    """The collisions (``pp_collisions``) that began while the person was reaching (or had
    stopped on the way): the phase where the study credits anticipation."""
    return _collisions_in(run, "reaching")


@metric("pp_collisions_grasped", "count", FAMILY, lower_is_better=True)
def pp_collisions_grasped(run: Run) -> float:
    """The collisions that began while the person held still at the object, grasping it."""
    return _collisions_in(run, "grasped")


@metric("pp_collisions_returning", "count", FAMILY, lower_is_better=True)
def pp_collisions_returning(run: Run) -> float:
    """The collisions that began after the grasp: carrying, placing or going back."""
    return _collisions_in(run, "returning")


def _idle(run: Run, name: str) -> float:
    s = run.world.streams.get(name)
    if s is None or len(s) < 2:
        return float("nan")
    t, phase = s.t_ns, s.values[:, 0]
    ends = [e.t_ns for e in run.world.events if e.kind == "trial_end"]
    stop = ends[-1] if ends else int(t[-1])
    dt = np.diff(t, append=t[-1]) / 1e9
    # from the trial's start (the study's definition), also before the agent's first move
    waiting = (phase == 0) & (t < stop)
    return float(dt[waiting].sum())


@metric("pp_idle_time_human", "s", FAMILY, lower_is_better=True)
def pp_idle_time_human(run: Run) -> float:
    """Seconds the person was inactive (``truth/human_phase`` 0: before the first reach, waiting
    for the robot or the container, or with nothing left to take), from the trial's start to
    its end."""
    return _idle(run, "truth/human_phase")


@metric("pp_idle_time_robot", "s", FAMILY, lower_is_better=True)
def pp_idle_time_robot(run: Run) -> float:
    """Seconds the robot was inactive (``truth/robot_phase`` 0: no target, or the container
    busy), from the trial's start to its end."""
    return _idle(run, "truth/robot_phase")


def _reaches(run: Run) -> list[tuple[int, int, str]]:
    """(reach start, grasp time, object) of each object the person grasped."""
    chosen = sorted((e.t_ns, str(e.data.get("object", ""))) for e in run.world.events
                    if e.kind in ("target", "change_of_mind"))  # fmt: skip
    out = []
    for e in run.world.events:
        if e.kind == "grasp" and e.data.get("by") == "human":
            obj = str(e.data["object"])
            starts = [t for t, o in chosen if t <= e.t_ns and o == obj]
            if starts:
                out.append((starts[-1], e.t_ns, obj))
    return out


def _inferred(run: Run, start: int, stop: int, obj: str) -> tuple[np.ndarray, np.ndarray] | None:
    goals = list(run.outputs.metadata.get("goals", []))
    if "intent/goal" not in run.outputs or obj not in goals:
        return None
    s = run.outputs["intent/goal"]
    keep = (s.t_ns >= start) & (s.t_ns <= stop)
    return (s.t_ns[keep], s.values[keep, 0] == goals.index(obj)) if keep.any() else None


@metric("pp_intent_accuracy", "1", FAMILY, lower_is_better=False)
def pp_intent_accuracy(run: Run) -> float:
    """Fraction of the person's grasps at whose moment the ASL's inferred object (``intent/goal``)
    was the grasped object."""
    hits = []
    for start, stop, obj in _reaches(run):
        r = _inferred(run, start, stop, obj)
        if r is not None:
            hits.append(bool(r[1][-1]))
    return float(np.mean(hits)) if hits else float("nan")


@metric("pp_intent_lead_time", "s", FAMILY, lower_is_better=False)
def pp_intent_lead_time(run: Run) -> float:
    """Mean over the person's grasps of how long before the grasp the ASL's inferred object became
    the grasped object and stayed so (from the reach's start at most; 0 when wrong at the grasp)."""
    leads = []
    for start, stop, obj in _reaches(run):
        r = _inferred(run, start, stop, obj)
        if r is None:
            continue
        t, right = r
        wrong = np.flatnonzero(~right)
        if right[-1]:
            since = t[wrong[-1] + 1] if wrong.size else t[0]
            leads.append((stop - int(since)) / 1e9)
        else:
            leads.append(0.0)
    return float(np.mean(leads)) if leads else float("nan")
