"""Intent metrics: how well a pipeline's belief tracked the person's goal, and whether the robot
headed for the same object (a conflict). For scenarios whose logs name the true goal (events
``target`` / ``change_of_mind`` in recorded or synthesised logs, ``taken`` in re-simulated ones).
"""

from __future__ import annotations

import numpy as np

from ..run import Run
from .registry import metric


def true_goal(run: Run) -> tuple[str | None, int | None]:
    """The person's final goal and when it was chosen: the last ``target``/``change_of_mind``
    event, else the first object the human took (chosen at the run's start)."""
    # events naming an object only: co-transport's ``target`` events name a spot (index, x, y)
    chosen = [e for e in run.world.events if e.kind in ("target", "change_of_mind") and "object" in e.data]
    if chosen:
        return str(chosen[-1].data["object"]), chosen[-1].t_ns
    taken = [e for e in run.world.events if e.kind == "taken" and e.data.get("by") == "human"]
    if taken and "intent/goal" in run.outputs:
        return str(taken[0].data["object"]), int(run.outputs["intent/goal"].t_ns[0])
    return None, None


def _after_choice(run: Run, stream: str):
    goals = list(run.outputs.metadata.get("goals", []))
    final, t_choice = true_goal(run)
    if final is None or final not in goals or stream not in run.outputs:
        return None
    s = run.outputs[stream]
    after = s.t_ns >= t_choice
    if not after.any():
        return None
    return s.t_ns[after], s.values[after, 0] == goals.index(final), t_choice


@metric("goal_accuracy", "1", "intent", lower_is_better=False)
def goal_accuracy(run: Run) -> float:
    """Fraction of ticks, from the person's final choice on, at which the predicted goal
    (``intent/goal``) was that choice."""
    r = _after_choice(run, "intent/goal")
    return float(r[1].mean()) if r else float("nan")


@metric("time_to_settle", "s", "intent", lower_is_better=True)
def time_to_settle(run: Run) -> float:
    """Seconds from the person's final choice until the predicted goal is that choice and stays so
    (to the end of the run; the whole span when it never settles)."""
    r = _after_choice(run, "intent/goal")
    if not r:
        return float("nan")
    t, right, t_choice = r
    wrong = np.flatnonzero(~right)
    if not wrong.size:
        return 0.0
    settle = t[wrong[-1] + 1] if wrong[-1] + 1 < len(t) else t[-1]
    return (int(settle) - int(t_choice)) / 1e9


@metric("conflict_fraction", "1", "intent", lower_is_better=True)
def conflict_fraction(run: Run) -> float:
    """Fraction of ticks, from the person's final choice on, at which the robot headed for the
    person's object (``command/target_id``)."""
    r = _after_choice(run, "command/target_id")
    return float(r[1].mean()) if r else float("nan")
