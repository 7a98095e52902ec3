"""rerun entities of the assembly study (issue #7), added by ``replay.viz.log_to_rrd``.

- ``world/workpieces``: ``Boxes3D`` at the pieces, coloured per tick by their constraint state:
  red under a robot constraint, blue under a human constraint, green free, grey once both the
  human's task and the photo are done. The state is the run's ``debug/constraints`` (the
  precedence algorithm's, with freed constraints) when there is a run, else the log's
  ``task/constraints``; done-ness comes from ``task/human_done`` and ``task/robot_done``.
- ``assembly/goal_probs``: ``BarChart`` of the belief (``intent/probs``) per tick, one bar per piece.
- ``world/run/goal``: the robot's chosen goal pose (``command/target``) as a wireframe box; the
  twist and the hand are the generic ``world/run/twist`` and ``world/hand/pose``.
- ``assembly/events``: ``TextLog`` of work starts, tasks done, same-piece waits and the robot's
  goal changes.
"""

from __future__ import annotations

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from replay.log import Log, Stream
from replay.run import Run
from replay.viz import ViewHook, send_text, time_index

STATE_COLORS = {1: (214, 39, 40), 2: (31, 119, 180), 3: (44, 160, 44)}
DONE_COLOR = (150, 150, 150)
PIECE_HALF = (0.04, 0.03, 0.01)  # m: half the size a workpiece is drawn at


def is_assembly(log: Log) -> bool:
    return log.metadata.get("scenario") == "assembly" or "task/constraints" in log


def _held(s: Stream | None, t_ns: np.ndarray, width: int, fill: float) -> np.ndarray:
    if s is None or not len(s):
        return np.full((len(t_ns), width), fill)
    i = np.searchsorted(s.t_ns, t_ns, side="right") - 1
    out = s.values[np.clip(i, 0, len(s) - 1)]
    out[i < 0] = fill
    return out


def piece_colors(state: np.ndarray, done: np.ndarray) -> np.ndarray:
    """(T, G, 3) colours from constraint codes (T, G) and both-done flags (T, G)."""
    out = np.zeros((*state.shape, 3), dtype=np.uint8)
    for code, color in STATE_COLORS.items():
        out[np.round(state) == code] = color
    out[done] = DONE_COLOR
    return out


def _bars_column(values: np.ndarray) -> rr.ComponentColumn:
    # as viz.tensor_column: BarChart.columns takes no batch of tensors, so one arrow row per tick
    import pyarrow as pa

    rows = [rr.components.TensorDataBatch(row).as_arrow_array() for row in values]
    return rr.ComponentColumn(
        rr.BarChart.descriptor_values(), rr.components.TensorDataBatch(pa.concat_arrays(rows))
    )


def send_assembly(rec: rr.RecordingStream, log: Log, run: Run | None) -> None:
    """Everything above; a no-op for other scenarios."""

    if not is_assembly(log) or "task/constraints" not in log:
        return
    cons = log["task/constraints"]
    pieces = cons.columns
    desc = dict(log.metadata.get("scenario_description", {}) or {})
    objects = desc.get("objects", {})
    centers = [
        objects[p][:3] if p in objects else log[f"objects/{p}/pose"].values[0, :3].tolist()
        for p in pieces
        if p in objects or f"objects/{p}/pose" in log
    ]
    if len(centers) != len(pieces):
        return
    state_src = run.outputs.streams.get("debug/constraints") if run is not None else None
    if state_src is None or state_src.values.shape[1] != len(pieces):
        state_src = cons
    t = np.unique(np.concatenate([state_src.t_ns, *(log[n].t_ns for n in ("task/human_done",) if n in log)]))
    state = _held(state_src, t, len(pieces), 3.0)
    done = (_held(log.streams.get("task/human_done"), t, len(pieces), 0.0) > 0.5) & (
        _held(log.streams.get("task/robot_done"), t, len(pieces), 0.0) > 0.5
    )
    colors = piece_colors(state, done).reshape(-1, 3)
    n, g = len(t), len(pieces)
    boxes = rr.Boxes3D.columns(
        centers=np.tile(np.asarray(centers, dtype=float), (n, 1)),
        half_sizes=[PIECE_HALF] * (n * g),
        colors=colors,
        labels=list(pieces) * n,
    ).partition([g] * n)
    rec.send_columns("world/workpieces", time_index(t), boxes, strict=True)
    texts = [
        (e.t_ns, f"{e.kind} {e.data.get('object', '')} ({e.data.get('by', '')})")
        for e in log.events
        if e.kind in ("work_start", "done")
    ]
    # one agent per piece: the station made one wait at a piece the other held
    texts += [
        (e.t_ns, f"same piece {e.data.get('object', '')} ({e.data.get('blocked', '')} waits)")
        for e in log.events
        if e.kind == "same_piece"
    ]
    texts.sort(key=lambda x: x[0])
    if run is None:
        send_text(rec, "assembly/events", [a for a, _ in texts], [b for _, b in texts])
        return
    texts += [
        (e.t_ns, f"robot goal {e.data.get('target') or 'none'}")
        for e in run.outputs.events
        if e.kind == "target_change"
    ]
    texts.sort(key=lambda x: x[0])
    send_text(rec, "assembly/events", [a for a, _ in texts], [b for _, b in texts])
    probs = run.outputs.streams.get("intent/probs")
    if probs is not None and len(probs):
        rec.send_columns(
            "assembly/goal_probs",
            time_index(probs.t_ns),
            [_bars_column(np.nan_to_num(probs.values))],
            strict=True,
        )
    target = run.outputs.streams.get("command/target")
    if target is not None:
        ok = np.isfinite(target.values[:, :3]).all(axis=1)
        goals = rr.Boxes3D.columns(
            centers=target.values[ok, :3], half_sizes=[(0.03, 0.03, 0.03)] * int(ok.sum())
        )
        rec.send_columns(
            "world/run/goal", time_index(target.t_ns), goals.partition(ok.astype(np.int32)), strict=True
        )
        rec.log(
            "world/run/goal",
            rr.Boxes3D.from_fields(colors=[STATE_COLORS[1]], fill_mode="MajorWireframe"),
            static=True,
        )


def views(log: Log, run: Run | None) -> list:
    """The blueprint's extra views: the belief as bars and the assembly's events."""
    if not is_assembly(log):
        return []
    out = [rrb.TextLogView(origin="/assembly/events", name="assembly events")]
    if run is not None:
        out.insert(0, rrb.BarChartView(origin="/assembly/goal_probs", name="goal probabilities"))
    return out


#: the study's view hook (entry point ``hrc_replay.views``)
VIEW = ViewHook("assembly", send_assembly, views)
