"""What the labelling page shows of one log: its panels, its top-view frames, its bounds.

Each log is read once when the server starts (``open_log``) and kept: streams are immutable
arrays, so requests from several threads read them without locks. Times on the page are
seconds from the log's start (``origin_ns``, its first sample or event); label segments stay
absolute int64 ns.

The top view draws the box as a rectangle centred on ``object/pose`` and each force from its
agent's handle, in the box frame. Size and handles come from the first of: the log's
``metadata["box_size_m"]`` (length, width, m) and ``["human_handle_m"]`` / ``["robot_handle_m"]``
(x, y in the box frame, m); its ``scenario_description["box"]`` (``size_m``, and
``handle_offset_m`` along x: the human at +offset, the robot at -offset, as in the
co-manipulation layout); else that layout's box, 0.30 x 0.25 m with handles at +-0.15 m.
The scenario description's ``objects`` (parking locations) and ``workspace`` are drawn too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..log import Log, Stream
from .envelope import envelope
from .schema import LabelSet, get_label_set, label_sets

POSE = "object/pose"
HUMAN, ROBOT = "human/wrench", "robot/wrench"
#: first present is drawn as the robot's goal (x, y in m, world frame)
GOAL_STREAMS = ("command/target", "robot/goal", "robot/target", "command/goal", "goal/pose")
#: first present is plotted as the box's velocity
VELOCITY_STREAMS = ("object/twist", "robot/cmd_twist", "command/twist")
DEFAULT_BOX_M = (0.30, 0.25)  # the co-manipulation layout's box (replay/studies/comanipulation/layout.toml)
DEFAULT_HANDLE_M = 0.15


@dataclass(frozen=True)
class Panel:
    """One plot of the page: some columns of one stream."""

    stream: str
    columns: tuple[str, ...]


def parse_stream_option(text: str) -> Panel:
    """``NAME`` (every column) or ``NAME:col,col`` from ``--stream``; columns checked later."""
    name, _, cols = text.partition(":")
    if not name:
        raise ValueError(f"--stream {text!r}: no stream name")
    return Panel(name, tuple(c for c in cols.split(",") if c))


def default_panels(log: Log, extra: list[Panel]) -> list[Panel]:
    """Forces fx, fy of both wrenches and the box's vx, vy, then ``extra`` (which may widen one)."""
    panels = {n: Panel(n, ("fx", "fy")) for n in (HUMAN, ROBOT) if n in log}
    vel = next((n for n in VELOCITY_STREAMS if n in log), None)
    if vel is not None:
        panels[vel] = Panel(vel, tuple(c for c in ("vx", "vy") if c in log[vel].columns))
    for p in extra:
        if p.stream not in log:
            raise ValueError(
                f"--stream {p.stream}: the log has no such stream (it has {', '.join(log.streams)})"
            )
        cols = p.columns or log[p.stream].columns
        unknown = [c for c in cols if c not in log[p.stream].columns]
        if unknown:
            raise ValueError(
                f"--stream {p.stream}: no column {unknown[0]!r} (it has {log[p.stream].columns})"
            )
        panels[p.stream] = Panel(p.stream, tuple(cols))
    return [p for p in panels.values() if p.columns]


def _yaw(q: np.ndarray) -> float:
    qx, qy, qz, qw = (float(x) for x in q)
    return math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))


def _held(s: Stream, t_ns: int) -> np.ndarray | None:
    """The latest sample at or before ``t_ns`` (the first one before the stream starts)."""
    if not len(s):
        return None
    i = int(np.searchsorted(s.t_ns, t_ns, side="right")) - 1
    return s.values[max(i, 0)]


def _has_xy(s: Stream) -> bool:
    return "x" in s.columns and "y" in s.columns


def _xy(s: Stream) -> np.ndarray:
    """(N, 2) the x and y columns of a pose or point stream (m)."""
    return s.values[:, [s.columns.index("x"), s.columns.index("y")]]


def _num(x: float) -> float | None:
    return None if not math.isfinite(x) else float(x)


@dataclass
class LogView:
    index: int
    path: Path
    log: Log
    log_id: str
    label_set: LabelSet
    panels: list[Panel]
    origin_ns: int = field(init=False)
    end_ns: int = field(init=False)

    def __post_init__(self) -> None:
        if self.log.start_ns is None:
            raise ValueError(f"{self.path}: the log is empty")
        self.origin_ns, self.end_ns = int(self.log.start_ns), int(self.log.end_ns)
        self.goal = next((n for n in GOAL_STREAMS if n in self.log and _has_xy(self.log[n])), None)
        meta = self.log.metadata
        task = meta.get("scenario_description") if isinstance(meta.get("scenario_description"), dict) else {}
        box = task.get("box") if isinstance(task.get("box"), dict) else {}
        size = meta.get("box_size_m", box.get("size_m", DEFAULT_BOX_M))
        self.box = (float(size[0]), float(size[1]))
        offset = float(box.get("handle_offset_m", DEFAULT_HANDLE_M))
        self.handles = {
            "human": [float(v) for v in meta.get("human_handle_m", (offset, 0.0))[:2]],
            "robot": [float(v) for v in meta.get("robot_handle_m", (-offset, 0.0))[:2]],
        }
        objects = task.get("objects") if isinstance(task.get("objects"), dict) else {}
        self.places = {str(k): [float(v[0]), float(v[1])] for k, v in objects.items() if len(v) >= 2}
        ws = task.get("workspace") if isinstance(task.get("workspace"), dict) else {}
        self.workspace = (
            [float(x) for x in ws["x_m"][:2]] + [float(y) for y in ws["y_m"][:2]]
            if "x_m" in ws and "y_m" in ws
            else None
        )

    def ns(self, t_s: float) -> int:
        """Page time (s from the start) to log time (ns)."""
        return self.origin_ns + int(round(t_s * 1e9))

    def _bounds(self) -> dict | None:
        names = [n for n in (POSE, self.goal) if n is not None and n in self.log and _has_xy(self.log[n])]
        xy = [_xy(self.log[n]) for n in names]
        xy += [np.array(list(self.places.values()))] if self.places else []
        if self.workspace is not None:
            x0, x1, y0, y1 = self.workspace
            xy.append(np.array([[x0, y0], [x1, y1]]))
        xy = [a[np.isfinite(a).all(axis=1)] for a in xy if len(a)]
        if not xy or not sum(len(a) for a in xy):
            return None
        pts = np.concatenate(xy)
        pad = max(self.box) * 0.75
        lo, hi = pts.min(axis=0) - pad, pts.max(axis=0) + pad
        return {"xmin": float(lo[0]), "ymin": float(lo[1]), "xmax": float(hi[0]), "ymax": float(hi[1])}

    def meta(self) -> dict:
        def stream_json(s: Stream) -> dict:
            return {"name": s.name, "columns": list(s.columns), "units": list(s.units), "count": len(s)}

        return {
            "index": self.index,
            "file": self.path.name,
            "log_id": self.log_id,
            "origin_ns": str(self.origin_ns),  # a string: int64 ns do not fit a JavaScript number
            "duration_s": (self.end_ns - self.origin_ns) / 1e9,
            "label_set": self.label_set.to_json(),
            "panels": [
                {
                    "stream": p.stream,
                    "columns": list(p.columns),
                    "units": [
                        self.log[p.stream].units[self.log[p.stream].columns.index(c)] for c in p.columns
                    ],
                }
                for p in self.panels
            ],
            "streams": [stream_json(s) for s in self.log.streams.values()],
            # segments stored in the log itself (ground truth of synthetic logs), shown read-only
            "log_segments": [
                {
                    "start_rel_ns": s.start_ns - self.origin_ns,
                    "end_rel_ns": s.end_ns - self.origin_ns,
                    "label": s.label,
                    "annotator": s.annotator,
                }
                for s in self.log.segments
            ],
            "top_view": {
                "pose": POSE if POSE in self.log else None,
                "human": HUMAN if HUMAN in self.log else None,
                "robot": ROBOT if ROBOT in self.log else None,
                "goal": self.goal,
                "box_m": list(self.box),
                "handles_m": self.handles,
                "places": self.places,
                "workspace": self.workspace,
                "bounds": self._bounds(),
            },
        }

    def envelope_json(self, stream: str, columns: list[str] | None, t0_s: float, t1_s: float, n: int) -> dict:
        """``/envelope``: times in s from the start; NaN becomes null."""
        if stream not in self.log:
            raise KeyError(f"no stream {stream!r} in log {self.index}")
        s = self.log[stream]
        cols = columns or list(s.columns)
        for c in cols:
            if c not in s.columns:
                raise ValueError(f"stream {stream!r} has no column {c!r} (it has {', '.join(s.columns)})")
        idx = [s.columns.index(c) for c in cols]
        t0, t1 = self.ns(t0_s), self.ns(t1_s)
        env = envelope(s.t_ns, s.values, t0, t1, n, idx)

        def lists(a: np.ndarray) -> list[list[float | None]]:
            a = np.round(a, 6)
            return [[None if x != x else x for x in col] for col in a.T.tolist()]  # x != x: NaN

        out = {
            "stream": stream,
            "columns": cols,
            "units": [s.units[i] for i in idx],
            "t0": t0_s,
            "t1": t1_s,
            "mode": "full" if env.full else "envelope",
            "count": env.count,
            "t": np.round((env.t_ns - self.origin_ns) / 1e9, 9).tolist(),  # to the ns: short JSON
            "bucket_s": env.bucket_ns / 1e9,
            "min": lists(env.lo),
        }
        if not env.full:
            out["max"] = lists(env.hi)
        return out

    def frame(self, t_s: float) -> dict:
        """``/frame``: the box (x, y m, yaw rad), forces (fx, fy N) and the goal at one time."""
        t = self.ns(t_s)
        out: dict = {"t": t_s, "box": None, "human": None, "robot": None, "goal": None}
        if POSE in self.log and _has_xy(pose := self.log[POSE]) and (p := _held(pose, t)) is not None:
            x, y = p[pose.columns.index("x")], p[pose.columns.index("y")]
            yaw = _yaw(p[3:7]) if pose.columns[3:7] == ("qx", "qy", "qz", "qw") else 0.0
            out["box"] = {"x": _num(x), "y": _num(y), "yaw": _num(yaw)}
        for who, name in (("human", HUMAN), ("robot", ROBOT)):
            if name in self.log and (w := _held(self.log[name], t)) is not None:
                out[who] = {"fx": _num(w[0]), "fy": _num(w[1])}
        if self.goal is not None and (g := _held(goal := self.log[self.goal], t)) is not None:
            x, y = g[goal.columns.index("x")], g[goal.columns.index("y")]
            yaw = _yaw(g[3:7]) if goal.columns[3:7] == ("qx", "qy", "qz", "qw") else 0.0
            if math.isfinite(x) and math.isfinite(y):  # NaN: no goal at this time
                out["goal"] = {"x": float(x), "y": float(y), "yaw": _num(yaw)}
        return out


def label_set_for(log: Log, fallback: str) -> LabelSet:
    """The label set named by the log's ``scenario`` when there is one, else ``fallback``."""
    name = str(log.metadata.get("scenario", ""))
    known = label_sets()
    return known[name] if name in known else get_label_set(fallback)
