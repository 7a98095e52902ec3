"""Rerun recordings (``.rrd``) of logs and runs, with a default viewer layout.

Everything is on one timeline, ``log_time``: the log's own int64 ns stamps, as timestamps.
Streams are sent column-wise (one ``send_columns`` per entity), never one call per sample.

Entity layout of ``log_to_rrd``:

- ``world/<pose stream>``: ``Transform3D`` per sample (x y z, quaternion xyzw) and static axes,
  for every stream with the canonical pose columns (``world/object/pose``, ``world/hand/pose``...).
- ``world/<wrench stream>``: ``Arrows3D``, the force at ``FORCE_SCALE`` m per N, drawn from the
  position of the stream's pose (``human/wrench``: ``hand/pose`` else ``object/pose`` else the
  grasp ``robot/ee_pose``;
  ``robot/wrench``: ``robot/ee_pose`` else ``object/pose``; else the origin). The force is drawn
  with its components as logged (sensor frame taken as world-aligned).
- ``world/robot/ee``: end-effector ``Transform3D`` from forward kinematics of ``robot/joints``, when
  a robot is named (argument, or ``metadata["robot"]`` one of panda/ur5/kinova) and
  ``replay.kinematics`` imports; the robot base is taken as the world origin.
- ``plots/<stream>/<column>``: ``Scalars`` for every column of every non-pose stream.
- ``events``: ``TextLog``, one row per event: ``"<kind> <data as JSON>"``.
- ``labels/<annotator or 'labels'>``: ``TextLog`` ``"<label> start"`` / ``"<label> end"`` at segment bounds;
  ``labels/<annotator>/active``: ``Scalars``, index of the active label in sorted label names
  (-1 for none), as a step.

With a ``Run`` (its ``outputs`` log), in addition:

- ``run/intent/<goal>``: ``Scalars``, ``intent/probs`` per goal.
- ``world/run/target``: ``Points3D``, ``command/target`` (no point while it is NaN).
- ``world/run/twist``: ``Arrows3D``, the linear part of ``command/twist`` times ``TWIST_SCALE`` s,
  drawn from the robot end effector (``robot/ee_pose``, FK, else ``object/pose``, else the origin).
- ``run/debug/<name>``: ``Tensor`` per tick, for debug streams wider than ``MAX_SERIES_COLUMNS``.
- ``run/plots/<stream>/<column>``: ``Scalars`` for every other output column.
- ``run/events``: ``TextLog`` of the run's events (intent and target changes).
- each scenario's own entities and views, from its view hook (``ViewHook``, entry-point group
  ``hrc_replay.views``): ``view_hooks()`` lists them, and each draws only on its own logs.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

from ..atomic import atomic_path
from ..log import POSE_COLUMNS, POSE_UNITS, WRENCH_COLUMNS, Event, Log, Segment, Stream
from ..plugins import Registry, instance_of
from ..run import Run

APPLICATION_ID = "hrc-replay"
TIMELINE = "log_time"
#: metres of arrow per newton of force (20 N, a firm push, is a 0.2 m arrow)
FORCE_SCALE = 0.01
#: seconds of motion an arrow of ``command/twist`` shows (its length is the velocity times this)
TWIST_SCALE = 1.0
#: length (m) of the axes drawn at each pose
AXIS_LENGTH = 0.1
#: debug streams wider than this are logged as one tensor per tick rather than as series
MAX_SERIES_COLUMNS = 16
ROBOTS = ("panda", "ur5", "kinova")
#: where each wrench is applied: the first of these pose streams the log has
WRENCH_ORIGINS = {
    "human/wrench": ("hand/pose", "object/pose", "robot/ee_pose"),  # last: co-transport's grasp
    "robot/wrench": ("robot/ee_pose", "object/pose"),
}
#: the studies' colours: the human's force blue, the robot's red
COLORS = {"human/wrench": (31, 119, 180), "robot/wrench": (214, 39, 40)}


def time_index(t_ns: np.ndarray) -> list[rr.TimeColumn]:
    # TimeColumn reads plain numbers as seconds; datetime64[ns] carries the int64 ns exactly
    return [rr.TimeColumn(TIMELINE, timestamp=np.asarray(t_ns, dtype=np.int64).astype("datetime64[ns]"))]


def entity_path(prefix: str, leaf: str) -> str:
    # column, goal and annotator names may hold characters entity paths reserve ("dnf[0]", spaces)
    return f"{prefix}/{rr.escape_entity_path_part(leaf)}"


def _is_pose(s: Stream) -> bool:
    return s.columns == POSE_COLUMNS


def _held_positions(pose: Stream | None, t_ns: np.ndarray) -> np.ndarray:
    """(N, 3) position of ``pose`` at each of ``t_ns`` (latest sample at or before; the first before it)."""
    if pose is None or not len(pose):
        return np.zeros((len(t_ns), 3))
    i = np.searchsorted(pose.t_ns, t_ns, side="right") - 1
    return pose.values[np.clip(i, 0, len(pose) - 1), :3]


def _send_series(rec: rr.RecordingStream, prefix: str, s: Stream) -> None:
    index = time_index(s.t_ns)
    for j, (col, unit) in enumerate(zip(s.columns, s.units, strict=True)):
        path = entity_path(prefix, col)
        # static series style: the legend names the column and its unit
        rec.log(path, rr.SeriesLines(names=f"{col} [{unit}]" if unit else col), static=True)
        rec.send_columns(path, index, rr.Scalars.columns(scalars=s.values[:, j]), strict=True)


def _send_pose(rec: rr.RecordingStream, path: str, s: Stream) -> None:
    # a NaN transform is invalid in rerun: leave gaps as gaps (the last pose stays shown)
    ok = np.isfinite(s.values).all(axis=1)
    v = s.values[ok]
    rec.log(path, rr.TransformAxes3D(axis_length=AXIS_LENGTH), static=True)
    columns = rr.Transform3D.columns(translation=v[:, :3], quaternion=v[:, 3:7])
    rec.send_columns(path, time_index(s.t_ns[ok]), columns, strict=True)


def _send_arrows(
    rec: rr.RecordingStream, path: str, t_ns: np.ndarray, vectors: np.ndarray, origins: np.ndarray, color=None
) -> None:
    columns = rr.Arrows3D.columns(vectors=vectors, origins=origins)
    rec.send_columns(path, time_index(t_ns), columns, strict=True)
    if color is not None:
        rec.log(path, rr.Arrows3D.from_fields(colors=[color]), static=True)


def send_text(rec: rr.RecordingStream, path: str, t_ns: Sequence[int], texts: Sequence[str]) -> None:
    if not len(texts):
        return
    order = np.argsort(np.asarray(t_ns, dtype=np.int64), kind="stable")
    t = np.asarray(t_ns, dtype=np.int64)[order]
    columns = rr.TextLog.columns(text=[texts[i] for i in order], level=["INFO"] * len(texts))
    rec.send_columns(path, time_index(t), columns, strict=True)


def _send_events(rec: rr.RecordingStream, path: str, events: Sequence[Event]) -> None:
    texts = [f"{e.kind} {json.dumps(dict(e.data), sort_keys=True)}" if e.data else e.kind for e in events]
    send_text(rec, path, [e.t_ns for e in events], texts)


def _send_labels(rec: rr.RecordingStream, segments: Sequence[Segment]) -> None:
    for annotator in sorted({s.annotator for s in segments}):
        segs = sorted((s for s in segments if s.annotator == annotator), key=lambda s: s.start_ns)
        prefix = entity_path("labels", annotator or "labels")
        times = [t for s in segs for t in (s.start_ns, s.end_ns)]
        send_text(rec, prefix, times, [f"{s.label} {edge}" for s in segs for edge in ("start", "end")])
        names = sorted({s.label for s in segs})
        change: dict[int, float] = {}
        for s in segs:  # an end drops to -1 unless a segment starts there; the latest start wins
            change.setdefault(s.end_ns, -1.0)
            change[s.start_ns] = float(names.index(s.label))
        t = np.array(sorted(change), dtype=np.int64)
        v = np.array([change[k] for k in t])
        # a step, not a ramp: hold each value until 1 ns before the next change
        t, v = np.concatenate([t, t[1:] - 1]), np.concatenate([v, v[:-1]])
        order = np.argsort(t, kind="stable")
        path = f"{prefix}/active"
        legend = "active (" + ", ".join(f"{i}={n}" for i, n in enumerate(names)) + ")"
        rec.log(path, rr.SeriesLines(names=legend), static=True)
        rec.send_columns(path, time_index(t[order]), rr.Scalars.columns(scalars=v[order]), strict=True)


def _tensor_column(values: np.ndarray) -> rr.ComponentColumn:
    # Tensor.columns refuses a batch of tensors ("Tensors do not support batches"), so the
    # column is assembled from one arrow row per tick
    rows = [rr.components.TensorDataBatch(row).as_arrow_array() for row in values]
    return rr.ComponentColumn(
        rr.Tensor.descriptor_data(), rr.components.TensorDataBatch(pa.concat_arrays(rows))
    )


def _fk_pose(log: Log, robot: str | None) -> Stream | None:
    """End-effector poses from ``robot/joints`` by forward kinematics, or None where that is not possible."""
    meta = log.metadata.get("robot")
    name = robot or (meta if meta in ROBOTS else None)
    if name is None or "robot/joints" not in log:
        return None
    try:
        from ..kinematics import load_robot
    except ImportError:  # kinematics needs pinocchio; a recording without the moving robot is still useful
        return None
    model = load_robot(name)
    joints = log["robot/joints"]
    names = list(model.joint_names)
    if set(names) <= set(joints.columns):
        q = joints.values[:, [joints.columns.index(n) for n in names]]
    elif joints.values.shape[1] == len(names):  # unnamed columns: take them in the robot's order
        q = joints.values
    else:
        return None
    poses = np.full((len(joints), 7), np.nan)
    ok = np.isfinite(q).all(axis=1)
    if ok.any():
        poses[ok] = model.fk(q[ok])
    return Stream("robot/ee_pose", joints.t_ns, poses, POSE_COLUMNS, POSE_UNITS, "world")


def _send_run(rec: rr.RecordingStream, run: Run, anchors: dict[str, Stream]) -> None:
    for name, s in run.outputs.streams.items():
        if name == "intent/probs":
            _send_series(rec, "run/intent", s)
        elif name == "command/target":
            ok = np.isfinite(s.values[:, :3]).all(axis=1)
            # an empty row while there is no target, so that the last target does not linger
            points = rr.Points3D.columns(positions=s.values[ok, :3]).partition(ok.astype(np.int32))
            rec.send_columns("world/run/target", time_index(s.t_ns), points, strict=True)
        elif name.startswith("debug/") and len(s.columns) > MAX_SERIES_COLUMNS:
            rec.send_columns(
                entity_path("run/debug", name[len("debug/") :]),
                time_index(s.t_ns),
                [_tensor_column(s.values)],
                strict=True,
            )
        else:
            if name == "command/twist":
                origin = next((anchors[p] for p in ("robot/ee_pose", "object/pose") if p in anchors), None)
                origins = _held_positions(origin, s.t_ns)
                _send_arrows(rec, "world/run/twist", s.t_ns, s.values[:, :3] * TWIST_SCALE, origins)
            _send_series(rec, f"run/plots/{name}", s)
    _send_events(rec, "run/events", run.outputs.events)


def _no_views(log: Log, run: Run | None) -> list:
    return []


@dataclass(frozen=True)
class ViewHook:
    """A scenario's additions to a recording. ``send(rec, log, run)`` logs its entities and
    ``views(log, run)`` gives its blueprint views; both do nothing for a log that is not theirs.
    Registered in the group ``hrc_replay.views`` (an entry point or spec naming a ``ViewHook``)."""

    name: str
    send: Callable[[rr.RecordingStream, Log, Run | None], None]
    views: Callable[[Log, Run | None], list] = _no_views


VIEWS: Registry[ViewHook] = Registry("views", "view hook", None, instance_of(ViewHook))  # ours: entry points


def view_hooks() -> dict[str, ViewHook]:
    """Every registered view hook by name (ours and installed entry points)."""
    return VIEWS.items()


def log_to_rrd(
    log: Log,
    path: str | Path,
    run: Run | None = None,
    recording_id: str | None = None,
    robot: str | None = None,
    extra: Callable[[rr.RecordingStream], None] | None = None,
) -> Path:
    """Write ``log`` (and ``run``'s outputs) as a rerun recording at ``path``; returns the path.

    ``extra`` is called with the open recording after the labels, to add more entities
    (``replay.labeling.views`` adds suggestions and disagreements there).

    The recording id defaults to the log's ``log_id`` (with the run's pipeline and seed), so
    the same log gives the same recording; the file's own chunk and row ids still differ.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:  # written whole, then renamed: a killed writer leaves the old file
        _write_rrd(log, tmp, run, recording_id, robot, extra)
    return path


def _write_rrd(
    log: Log,
    path: Path,
    run: Run | None,
    recording_id: str | None,
    robot: str | None,
    extra: Callable[[rr.RecordingStream], None] | None,
) -> None:
    log_id = str(log.metadata.get("log_id") or "log")
    if recording_id is None:
        recording_id = log_id if run is None else f"{log_id}-{run.config.pipeline}-{run.config.seed}"
    # no automatic properties: they hold the wall-clock start; ours come from the log
    rec = rr.RecordingStream(application_id=APPLICATION_ID, recording_id=recording_id, send_properties=False)
    # our timeline shares its name with rerun's own wall-clock one: never let rerun fill it
    rec.set_log_time_enabled(False)
    rec.save(path, default_blueprint=blueprint_for(log, run))
    rec.send_recording_name(log_id)
    if log.start_ns is not None:
        rec.send_recording_start_time_nanos(log.start_ns)

    anchors = {n: s for n, s in log.streams.items() if _is_pose(s)}
    for name, s in anchors.items():
        _send_pose(rec, f"world/{name}", s)
    fk = _fk_pose(log, robot)
    if fk is not None:
        _send_pose(rec, "world/robot/ee", fk)
        anchors.setdefault("robot/ee_pose", fk)  # the FK end effector stands in for a logged one
    for name, s in log.streams.items():
        if _is_pose(s):
            continue
        if s.columns == WRENCH_COLUMNS:
            origin = next(
                (anchors[p] for p in WRENCH_ORIGINS.get(name, ("object/pose",)) if p in anchors), None
            )
            force = s.values[:, :3] * FORCE_SCALE
            _send_arrows(
                rec, f"world/{name}", s.t_ns, force, _held_positions(origin, s.t_ns), COLORS.get(name)
            )
        _send_series(rec, f"plots/{name}", s)
    _send_events(rec, "events", log.events)
    _send_labels(rec, log.segments)
    if extra is not None:
        extra(rec)
    if run is not None:
        _send_run(rec, run, anchors)
    for hook in view_hooks().values():  # each scenario's own entities; a hook ignores other logs
        hook.send(rec, log, run)
    rec.flush()
    rec.disconnect()  # closes the file


def run_to_rrd(run: Run, path: str | Path, robot: str | None = None) -> Path:
    """A run's recording: its world log with its outputs (``log_to_rrd(run.world, path, run=run)``)."""
    return log_to_rrd(run.world, path, run=run, robot=robot)


def blueprint_for(log: Log, run: Run | None = None) -> rrb.Blueprint:
    """The default layout: the 3-D world, a plot per wrench stream (joints, labels, intents), text logs."""
    plots = [
        rrb.TimeSeriesView(origin=f"/plots/{n}", name=n)
        for n, s in log.streams.items()
        if s.columns == WRENCH_COLUMNS
    ]
    if "robot/joints" in log:
        plots.append(rrb.TimeSeriesView(origin="/plots/robot/joints", name="robot/joints"))
    if log.segments:
        plots.append(rrb.TimeSeriesView(origin="/labels", name="labels"))
    if run is not None:
        plots.append(rrb.TimeSeriesView(origin="/run/intent", name="intent"))
    for hook in view_hooks().values():
        plots += hook.views(log, run)
    text = rrb.TextLogView(
        origin="/", contents=["/events", "/labels/**", "/run/events"], name="events & labels"
    )
    left = rrb.Vertical(rrb.Spatial3DView(origin="/world", name="world"), text, row_shares=[3, 1])
    layout = rrb.Horizontal(left, rrb.Vertical(*plots), column_shares=[3, 2]) if plots else left
    return rrb.Blueprint(layout, rrb.TimePanel(timeline=TIMELINE), collapse_panels=False)
