"""Assembly metrics (issue #7): idle time of robot and human as shares of the task, and
precedence-constraint violations.

The world of an assembly run (``replay.studies.assembly.scenario``) has ``robot/activity`` (0 idle,
1 moving, 2 photographing), ``human/phase`` (0 reaching, 1 working, 2 waiting, 3 finished, 4 before
the hand's start, not idle),
``task/constraints`` (1 robot, 2 human, 3 free, one column per piece) and the events
``trial_start``, ``work_start`` / ``done`` (``object``, ``by``), ``same_piece`` (``object``,
``blocked``: the agent the station made wait because the other held the piece) and ``trial_end``. The total
time and the hand–end-effector distances are the generic ``task_completion_time``,
``mean_hand_robot_distance`` and ``min_hand_robot_distance``.
"""

from __future__ import annotations

import numpy as np

from ..run import Run
from .registry import metric

FAMILY = "assembly"
ROBOT_C, HUMAN_C = 1, 2


def _share(run: Run, name: str, idle: tuple[int, ...]) -> float:
    """Percentage of the trial's samples of ``name`` whose code is one of ``idle``."""
    s = run.world.streams.get(name)
    if s is None or not len(s):
        return float("nan")
    ev = run.world.events
    start = min((e.t_ns for e in ev if e.kind == "trial_start"), default=int(s.t_ns[0]))
    end = max((e.t_ns for e in ev if e.kind == "trial_end"), default=int(s.t_ns[-1]))
    part = s.between(start, end)  # [start, end): the state during each tick before the end
    if not len(part):
        return float("nan")
    return 100.0 * float(np.isin(np.round(part.values[:, 0]), idle).mean())


@metric("robot_idle_pct", "%", FAMILY, lower_is_better=True)
def robot_idle_pct(run: Run) -> float:
    """Share of the task time (``trial_start`` to ``trial_end``) during which the robot neither moved
    nor photographed (``robot/activity`` 0: waiting on a constraint, stopped, or finished)."""
    return _share(run, "robot/activity", (0,))


@metric("human_idle_pct", "%", FAMILY, lower_is_better=True)
def human_idle_pct(run: Run) -> float:
    """Share of the task time during which the human neither reached nor worked (``human/phase`` 2,
    waiting for the robot, or 3, finished while the robot still works); the hand's start delay
    (phase 4) is not idle."""
    return _share(run, "human/phase", (2, 3))


def violations(run: Run) -> list[str]:
    """The precedence violations of a run, in time order: a robot ``done`` on a robot-constrained
    piece before the human's ``done`` there, a human ``work_start`` on a human-constrained piece
    before the robot's ``done`` there, and a robot ``done`` on a piece while the human works on it
    (one agent per piece)."""
    s = run.world.streams.get("task/constraints")
    if s is None or not len(s):
        desc = run.world.metadata.get("scenario_description", {}) or {}
        codes = {k: int(v) for k, v in (desc.get("constraints") or {}).items()}
    else:
        codes = {c: int(round(v)) for c, v in zip(s.columns, s.values[0], strict=True)}
    if not codes:
        return []
    done: set[tuple[str, str]] = set()
    working: set[str] = set()
    out = []
    for e in sorted(run.world.events, key=lambda e: e.t_ns):
        obj, by = str(e.data.get("object", "")), str(e.data.get("by", ""))
        if e.kind == "work_start" and by == "human":
            working.add(obj)
        if e.kind == "done" and by == "human":
            working.discard(obj)
        if e.kind == "done" and by == "robot" and obj in working:
            out.append(f"robot photographed {obj} while the human worked on it")
        if e.kind == "done" and by == "robot" and codes.get(obj) == ROBOT_C and (obj, "human") not in done:
            out.append(f"robot photographed {obj} before the human finished it")
        if (
            e.kind == "work_start"
            and by == "human"
            and codes.get(obj) == HUMAN_C
            and (obj, "robot") not in done
        ):
            out.append(f"human started {obj} before the robot photographed it")
        if e.kind == "done":
            done.add((obj, by))
    return out


@metric("constraint_violations", "count", FAMILY, lower_is_better=True)
def constraint_violations(run: Run) -> float:
    """Number of precedence violations: the robot photographing a robot-constrained piece before the
    human finished it, or the human starting a human-constrained piece before its photo (NaN for a
    run without constraints)."""
    has = "task/constraints" in run.world.streams or (
        run.world.metadata.get("scenario_description") or {}
    ).get("constraints")
    return float(len(violations(run))) if has else float("nan")


@metric("same_piece_conflicts", "count", FAMILY, lower_is_better=True)
def same_piece_conflicts(run: Run) -> float:
    """Times an agent came to a piece the other held and the station made it wait (``same_piece``
    events: the human at a piece under the robot's camera, the camera over the piece the human
    works on); NaN for a run whose world has no ``trial_start`` (a recording without events)."""
    ev = run.world.events
    if not any(e.kind == "trial_start" for e in ev):
        return float("nan")
    return float(sum(1 for e in ev if e.kind == "same_piece"))
