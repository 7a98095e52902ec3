"""Co-transport metrics (issue #8): how well a chunking policy follows the demonstrator, and how
well it collaborates with the person.

Open loop (a policy replayed over a held-out demonstration): the policy's ``command/target`` at
tick ``t_i`` is the position it wants the grasp point to reach one tick later, so its error is
the distance to the demonstrator's ``robot/ee_pose`` at ``t_{i+1}`` (m, world frame; the pose
zero-order held). ``position_errors`` gives that series; the four ``ct_position_error*`` metrics
summarise it. In closed loop the robot follows its own targets, so the same distance measures
tracking, not imitation: these metrics are NaN there.

Closed loop (a policy re-simulated against the human model): ``ct_collab_ratio``, the share of
the person's pushing time during which the object moves along the push. In open loop the object
moves as the demonstrator moved it, whatever the policy says, so it is NaN there
(``collab_ratio(log)`` still computes it for any log, a demonstration included).

The generic ``task_completion_time`` (``trial_start`` to ``trial_end``) and the co-manipulation
``human_force`` (mean ‖F_xy‖ of ``human/wrench`` over the trial) read the streams and events a
co-transport world has, so they are not repeated here.
"""

from __future__ import annotations

import numpy as np

from ..log import Log
from ..run import Run
from .registry import metric
from .signals import held_at, positions

FAMILY = "cotransport"
PUSH_N = 1.0  # N: a horizontal force above this counts as the person pushing
MOVING_M_S = 0.01  # m/s: a horizontal speed above this counts as the object moving


def position_errors(run: Run) -> np.ndarray:
    """Per tick i with a finite target: ‖command/target(t_i) − robot/ee_pose(t_{i+1})‖ (m), the
    pose zero-order held at the next tick; empty when the run has no target or the log no pose.
    The last tick has no next tick and is left out."""
    target = run.outputs.streams.get("command/target")
    ee = positions(run.world, "robot/ee_pose")
    if target is None or ee is None or len(target) < 2:
        return np.zeros(0)
    reached = held_at(ee, target.t_ns[1:])
    diff = target.values[:-1, :3] - reached
    ok = np.isfinite(diff).all(axis=1)
    return np.linalg.norm(diff[ok], axis=1)


def cumulative_slope(errors: np.ndarray) -> float:
    """Least-squares slope (m per executed step) of the cumulative error C_k = e_0 + … + e_k
    against the step index k; NaN under two steps. A constant error e gives slope e."""
    if len(errors) < 2:
        return float("nan")
    k = np.arange(len(errors), dtype=float)
    return float(np.polyfit(k, np.cumsum(errors), 1)[0])


def _open_errors(run: Run) -> np.ndarray | None:
    if run.config.mode == "closed":
        return None
    e = position_errors(run)
    return e if len(e) else None


@metric("ct_position_error", "m", FAMILY, lower_is_better=True)
def ct_position_error(run: Run) -> float:
    """Open loop: mean over control ticks of the distance between the policy's target at tick t_i
    (``command/target``) and the demonstrated end-effector position at t_{i+1} (``robot/ee_pose``,
    zero-order hold), the study's average instantaneous position error (NaN in closed loop)."""
    e = _open_errors(run)
    return float(e.mean()) if e is not None else float("nan")


@metric("ct_position_error_sd", "m", FAMILY, lower_is_better=True)
def ct_position_error_sd(run: Run) -> float:
    """Open loop: standard deviation (population, ddof 0) over control ticks of the instantaneous
    position error of ``ct_position_error`` (NaN in closed loop)."""
    e = _open_errors(run)
    return float(e.std()) if e is not None else float("nan")


@metric("ct_position_error_range", "m", FAMILY, lower_is_better=True)
def ct_position_error_range(run: Run) -> float:
    """Open loop: largest minus smallest instantaneous position error of ``ct_position_error`` over
    the control ticks (NaN in closed loop)."""
    e = _open_errors(run)
    return float(e.max() - e.min()) if e is not None else float("nan")


@metric("ct_cumulative_error_slope", "m/step", FAMILY, lower_is_better=True)
def ct_cumulative_error_slope(run: Run) -> float:
    """Open loop: least-squares slope of the cumulative instantaneous position error against the
    index of the executed step (one step per control tick), in m per step: how fast error piles up
    over a demonstration (NaN in closed loop)."""
    e = _open_errors(run)
    return cumulative_slope(e) if e is not None else float("nan")


def collab_ratio(log: Log) -> float:
    """The collaborative time ratio (%) of a log, from ``trial_start`` to ``trial_end``.

    At each ``robot/ee_pose`` sample (the grasp point on the object) the object's velocity is the
    forward difference to the next sample, in the horizontal plane; the person's force is
    ``human/wrench`` fx, fy zero-order held at the sample. Among samples where ‖F_xy‖ > 1 N, the
    share where the speed exceeds 0.01 m/s and the angle between velocity and force is below 90°
    (v · F > 0). NaN without the streams or when the person never pushes."""
    ee, w = positions(log, "robot/ee_pose"), log.streams.get("human/wrench")
    if ee is None or w is None or not len(w) or len(ee) < 2:
        return float("nan")
    starts = [e.t_ns for e in log.events if e.kind == "trial_start"]
    ends = [e.t_ns for e in log.events if e.kind == "trial_end"]
    ee = ee.between(starts[0] if starts else int(ee.t_ns[0]), (ends[-1] if ends else int(ee.t_ns[-1])) + 1)
    if len(ee) < 2:
        return float("nan")
    dt = np.diff(ee.t_ns) / 1e9
    ok = dt > 0
    vel = np.diff(ee.values[:, :2], axis=0)[ok] / dt[ok, None]
    force = held_at(w, ee.t_ns[:-1][ok])[:, [w.columns.index("fx"), w.columns.index("fy")]]
    pushing = np.isfinite(force).all(axis=1) & (np.linalg.norm(np.nan_to_num(force), axis=1) > PUSH_N)
    if not pushing.any():
        return float("nan")
    v, f = vel[pushing], force[pushing]
    along = (np.linalg.norm(v, axis=1) > MOVING_M_S) & ((v * f).sum(axis=1) > 0)
    return 100.0 * float(along.mean())


@metric("ct_collab_ratio", "%", FAMILY, lower_is_better=False)
def ct_collab_ratio(run: Run) -> float:
    """Closed loop: the effective collaborative time ratio, the share of the ticks at which the
    person pushes (‖F_xy‖ of ``human/wrench`` > 1 N) where the object (``robot/ee_pose``, velocity
    by forward difference to the next tick) moves faster than 0.01 m/s at an angle below 90° to the
    force, from ``trial_start`` to ``trial_end`` (NaN in open loop, where the recorded demonstrator
    moved the object)."""
    if run.config.mode != "closed":
        return float("nan")
    return collab_ratio(run.world)
