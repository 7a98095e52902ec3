"""rerun entities of the co-transport study (issue #8), added by ``replay.viz.log_to_rrd``.

With a run of a chunking policy (``act``, ``act-force``, ``afc``; their ``debug/plan`` is the
active chunk, 50 positions × x y z in m, world frame, row-major):

- ``world/run/plan``: ``LineStrips3D``, at each re-plan (a tick where the chunk changes) the new
  chunk as one strip that starts at the end effector (``robot/ee_pose`` at that tick) and runs
  through the 50 predicted positions; it stays shown until the next re-plan.
- ``world/run/plan_points``: ``Points3D``, the chunk's positions at the same re-plans.
- ``world/run/future_force``: ``Arrows3D`` (AFC only, ``debug/future_force``: 50 frames × 6 in
  N), the predicted force of each future frame drawn at that frame's predicted position,
  ``FORCE_SCALE`` m per N, at each re-plan.
- ``cotransport/force/predicted/<fx|fy|fz>`` and ``cotransport/force/measured/<fx|fy|fz>``:
  ``Scalars`` on the control ticks, the force the active chunk predicted for the next frame
  (row j of the chunk, j ticks after its re-plan) and the measured ``robot/wrench`` (the wrist
  sensor the policy reads and predicts; ``human/wrench`` for a log without one) at that next
  frame, so the prediction can be read against what came.

The person's force itself is the generic ``world/human/wrench`` arrow, drawn at the grasp
(``robot/ee_pose``) when the log has neither a hand nor an object pose.
"""

from __future__ import annotations

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from replay.log import Log, Stream
from replay.run import Run
from replay.viz import FORCE_SCALE, ViewHook, entity_path, time_index

PLAN_COLOR = (214, 39, 40)  # the robot's red
FUTURE_FORCE_COLOR = (255, 127, 14)
PREDICTED, MEASURED = "cotransport/force/predicted", "cotransport/force/measured"


def is_cotransport(log: Log, run: Run | None = None) -> bool:
    plan = run.outputs.streams.get("debug/plan") if run is not None else None
    # a chunk of x y z positions, or a co-transport log
    return log.metadata.get("scenario") == "cotransport" or (
        plan is not None and plan.values.shape[1] >= 3 and plan.values.shape[1] % 3 == 0
    )


def replans(plan: Stream) -> np.ndarray:
    """Indices of the ticks at which ``debug/plan`` holds a new chunk: the first finite row and
    every row that differs from the one before."""
    v = plan.values
    finite = np.isfinite(v).all(axis=1)
    prev = np.vstack([np.full((1, v.shape[1]), np.nan), v[:-1]])
    changed = ~np.isclose(v, prev, rtol=0.0, atol=0.0, equal_nan=False).all(axis=1)
    return np.flatnonzero(finite & changed)


def _held(s: Stream | None, t_ns: np.ndarray, cols: int) -> np.ndarray:
    if s is None or not len(s):
        return np.full((len(t_ns), cols), np.nan)
    i = np.searchsorted(s.t_ns, t_ns, side="right") - 1
    out = s.values[np.clip(i, 0, len(s) - 1), :cols].astype(float)
    out[i < 0] = s.values[0, :cols]  # before the first sample: the first (as viz draws anchors)
    return out


def _send_scalars(rec: rr.RecordingStream, prefix: str, t_ns: np.ndarray, values: np.ndarray) -> None:

    for j, col in enumerate(("fx", "fy", "fz")):
        path = entity_path(prefix, col)
        rec.log(path, rr.SeriesLines(names=f"{col} [N]"), static=True)
        rec.send_columns(path, time_index(t_ns), rr.Scalars.columns(scalars=values[:, j]), strict=True)


def send_cotransport(rec: rr.RecordingStream, log: Log, run: Run | None) -> None:
    """Everything above; a no-op without a run that carries a chunk."""

    if run is None or "debug/plan" not in run.outputs or not is_cotransport(log, run):
        return
    plan = run.outputs["debug/plan"]
    chunks = plan.values.reshape(len(plan), -1, 3)
    at = replans(plan)
    if not len(at):
        return
    t = plan.t_ns[at]
    ee = _held(log.streams.get("robot/ee_pose"), t, 3)
    strips = [
        np.vstack([e[None], c]) if np.isfinite(e).all() else c for e, c in zip(ee, chunks[at], strict=True)
    ]
    rec.log("world/run/plan", rr.LineStrips3D.from_fields(colors=[PLAN_COLOR], radii=[0.002]), static=True)
    rec.send_columns("world/run/plan", time_index(t), rr.LineStrips3D.columns(strips=strips), strict=True)
    n = chunks.shape[1]
    points = rr.Points3D.columns(positions=chunks[at].reshape(-1, 3)).partition([n] * len(at))
    rec.send_columns("world/run/plan_points", time_index(t), points, strict=True)
    rec.log("world/run/plan_points", rr.Points3D.from_fields(colors=[PLAN_COLOR], radii=[0.004]), static=True)
    future = run.outputs.streams.get("debug/future_force")
    if future is None or future.values.shape[1] != 6 * n:
        return
    forces = future.values.reshape(len(future), n, 6)
    arrows = rr.Arrows3D.columns(
        vectors=forces[at, :, :3].reshape(-1, 3) * FORCE_SCALE, origins=chunks[at].reshape(-1, 3)
    ).partition([n] * len(at))
    rec.send_columns("world/run/future_force", time_index(t), arrows, strict=True)
    rec.log("world/run/future_force", rr.Arrows3D.from_fields(colors=[FUTURE_FORCE_COLOR]), static=True)
    # the prediction for the next frame: row j of the chunk made j ticks ago
    since = (
        np.arange(len(plan))
        - at[np.clip(np.searchsorted(at, np.arange(len(plan)), side="right") - 1, 0, None)]
    )
    ok = (np.arange(len(plan)) >= at[0]) & (since < n) & np.isfinite(forces[:, 0, 0])
    rows = np.flatnonzero(ok)
    predicted = forces[rows, since[rows], :3]
    _send_scalars(rec, PREDICTED, plan.t_ns[rows], predicted)
    wrench = log.streams.get("robot/wrench") or log.streams.get("human/wrench")
    if wrench is not None and len(wrench):
        dt = int(np.median(np.diff(plan.t_ns))) if len(plan) > 1 else 0
        _send_scalars(rec, MEASURED, plan.t_ns[rows], _held(wrench, plan.t_ns[rows] + dt, 3))


def views(log: Log, run: Run | None) -> list:
    """The blueprint's extra view: the predicted force beside the measured one (runs of AFC)."""
    if run is None or "debug/future_force" not in run.outputs or not is_cotransport(log, run):
        return []
    return [rrb.TimeSeriesView(origin="/cotransport/force", name="force: predicted next frame vs measured")]


#: the study's view hook (entry point ``hrc_replay.views``)
VIEW = ViewHook("cotransport", send_cotransport, views)
