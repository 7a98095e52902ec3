"""Metrics of one's own: each a function of a ``Run``, decorated with ``@metric`` (the docstring is
its definition, printed in the report). Name one in ``--metrics`` by spec
(``examples/single_file/my_metrics.py:final_goal_belief``) or, with ``--plugin`` loading this file,
by its name or its family (``mine``)."""

import numpy as np

from replay.metrics import metric


@metric("final_goal_belief", "1", "mine", lower_is_better=False)
def final_goal_belief(run):
    """Mean probability the pipeline gave to the object the person finally went for, from their choice
    on: the last ``target`` or ``change_of_mind`` event of a log, else (closed loop) the first object
    the person took, chosen at the start; NaN without either."""
    events = run.world.events
    chosen = [(e.t_ns, e.data["object"]) for e in events if e.kind in ("target", "change_of_mind")]
    taken = [(0, e.data["object"]) for e in events if e.kind == "taken" and e.data.get("by") == "human"]
    goals = list(run.outputs.metadata.get("goals", []))
    t_ns, goal = chosen[-1] if chosen else taken[0] if taken else (0, None)
    if goal not in goals:
        return float("nan")
    probs = run.outputs["intent/probs"]
    column = probs.values[probs.t_ns >= t_ns, goals.index(goal)]
    return float(np.nanmean(column)) if np.isfinite(column).any() else float("nan")


@metric("mean_command_speed", "m/s", "mine", lower_is_better=True)
def mean_command_speed(run):
    """Mean norm of the commanded linear velocity (``command/twist`` vx, vy, vz) over the run's ticks."""
    v = run.outputs["command/twist"].values[:, :3]
    return float(np.linalg.norm(v, axis=1).mean())
